"""The control thread's side of a recording: preallocated rows in, blocks out, never a wait.

A `Recorder` owns one `.rrd` through a writer process of its own (a fresh interpreter:
`python -m runtime.recording.writer`). Per tick the loop fills `ScalarBlock.row`s and
calls `end_tick(t_s)`; one tick in `every` (the last of its group, with the group's
extremes) is copied into a block slot shared with the writer. About every `block_s` of
wall time, or when the slot is full, the slot goes to the writer with a 13-byte message;
it copies the rows out, gives the slot back and writes each second of the timeline as one
column per entity.

If the writer falls behind and no slot is free, ticks are dropped, counted and
reported in one warning when it catches up (what was handed over is kept). If the
writer dies, the loop goes on: one warning, and the file keeps everything up to the
last block it wrote. `close()` hands over the rest and waits for the writer to finish
the file; it also runs on leaving `with`, at interpreter exit and on SIGTERM.
"""

from __future__ import annotations

import logging
import os
import select
import subprocess
import time
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from runtime.core.errors import ConfigError
from runtime.recording import lifecycle
from runtime.recording import transport as tp
from runtime.recording.batches import Extremes
from runtime.recording.columns import ColumnTable, ScalarBlock, flat_view
from runtime.recording.items import ItemsMixin
from runtime.recording.layout import RecordingLayout
from runtime.recording.stats import RecorderStats
from runtime.recording.writer_process import RecorderError, check_new_rrd, start_writer

__all__ = ["Recorder", "RecorderError", "RecorderStats"]

log = logging.getLogger(__name__)

TRANSPORTS = ("shm", "pipe")


class Recorder(ItemsMixin):
    """One `.rrd` and its writer process; use `Recorder.open(path, …)` as a context manager."""

    def __init__(self, path: Path, *, proc: subprocess.Popen, cmd_fd: int, ret_fd: int,
                 slots: tp.SlotFile | None, rows: int, columns: int, transport: str,
                 block_s: float, max_items: int, wait_when_behind: bool = False,
                 every: int = 1) -> None:
        self.path = path
        self.stats = RecorderStats()
        self.transport = transport
        self._proc, self._cmd_fd, self._ret_fd = proc, cmd_fd, ret_fd
        self._outbox = tp.Outbox(cmd_fd, limit_bytes=64 << 20)
        self._shared = slots
        self._local = None if slots is not None else tp.SlotFile.create(1, rows, columns)
        self._slotfile = slots if slots is not None else self._local
        self._free: deque[int] = deque(range(self._slotfile.slots))
        self._rows, self._block_s, self._max_items = rows, block_s, max_items
        self._wait = wait_when_behind
        self._table = ColumnTable(columns)
        self._pulls: list[tuple[np.ndarray, np.ndarray]] = []  # (block row, source) per tick
        self._extremes = Extremes(every)
        self._last_t_s = 0.0
        self._items: deque[tuple] = deque()
        self._strips_sent: dict[str, object] = {}
        self._sent_version = -1
        self._slot = -1
        self._n = -1  # rows in the current slot; -1: no slot (dropping, dead or closed)
        self._drop_from: float | None = None
        self._dead = self._closing = self._closed = False
        self._flushed = 0  # FLUSHED answers received
        self._acquire()
        lifecycle.register(self)

    @classmethod
    def open(cls, path: str | Path, *, application_id: str = "dwd",
             recording_name: str | None = None, timeline: str = "sim_time",
             block_s: float = 0.1, block_rows: int = 1024, max_columns: int = 512,
             slots: int = 16, transport: str = "shm", wait_when_behind: bool = False,
             max_items: int = 20_000, start_timeout_s: float = 30.0,
             every: int = 1, optimize: bool = True) -> Recorder:
        """Start the writer on a new `.rrd` (refused if the file exists: nothing is overwritten).

        A block is handed over every `block_s` of wall time or `block_rows` rows.
        `wait_when_behind=True` (lock-step only): with every slot at the writer the tick waits
        for one instead of dropping. `every` = k: one row per k ticks, the k-th's with the
        group's extremes (`batches.Extremes`; `records_next` says when to fill a whole row).
        `optimize`: rerun's compaction when the file is finished.
        """
        path = Path(path)
        check_new_rrd(path)
        if transport not in TRANSPORTS:
            raise ConfigError(f"recorder transport {transport!r}: use one of {TRANSPORTS}")
        if not (0 < slots < tp.FLUSHED and block_rows > 0 and max_columns > 0 and block_s > 0):
            raise ConfigError("recorder: need 0 < slots < 254, block_rows > 0, max_columns > 0, "
                              "block_s > 0")
        shared = tp.SlotFile.create(slots, block_rows, max_columns) if transport == "shm" else None
        try:
            writer = start_writer(path, application_id=application_id,
                                  recording_name=recording_name or path.stem, timeline=timeline,
                                  shared=shared, start_timeout_s=start_timeout_s,
                                  optimize=optimize)
        except BaseException:
            if shared:
                shared.close()
            raise
        log.info("recording to %s", path)
        return cls(path, proc=writer.proc, cmd_fd=writer.cmd_fd, ret_fd=writer.ret_fd,
                   slots=shared, rows=block_rows, columns=max_columns, transport=transport,
                   block_s=block_s, max_items=max_items, wait_when_behind=wait_when_behind,
                   every=every)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def scalars(self, prefix: str, names: Sequence[str],
                source: np.ndarray | None = None) -> ScalarBlock:
        """Columns `{prefix}/{name}` recorded every tick from now on (call between ticks).

        Fill `block.row` each tick, or give `source`: an array the loop's own
        code rewrites in place each tick (e.g. a step output), copied by
        `end_tick` — then the loop has nothing to do for these columns.
        """
        if source is not None:
            source = flat_view(source, len(names), prefix)
        self._end_group()
        self._flush_block()
        start, paths = self._table.allocate(prefix, names)
        block = ScalarBlock(paths, start, self._table.current[start : start + len(paths)],
                            self._retire)
        if source is not None:
            self._pulls.append((block.row, source))
        self._restart_block()
        return block

    def _retire(self, block: ScalarBlock) -> None:
        if not self._table.owns(block.start, block.paths):
            raise ValueError(f"{block!r} was retired already")
        self._end_group()
        self._flush_block()
        self._table.release(block.start)
        self._pulls = [(row, src) for row, src in self._pulls if row is not block.row]
        block.row = np.full(len(block.paths), np.nan)  # writes to a dead handle go nowhere
        self._restart_block()

    every = property(lambda self: self._extremes.every, doc="ticks per recorded row")

    @property
    def records_next(self) -> bool:
        """Whether the next `end_tick` writes a row; on the others only MAX/MIN columns count."""
        return self._extremes.records_next

    def end_tick(self, t_s: float, *, _last: bool = False) -> None:
        """This tick's rows are complete; `t_s` is its time on the timeline (seconds)."""
        if not _last:
            self.stats.ticks += 1
            self._last_t_s = t_s
            for row, src in self._pulls:
                row[...] = src
        table = self._table
        if not self._extremes.take(table.current, table.version, table.schema, _last):
            return
        n = self._n
        if n < 0:
            if not self._no_slot(t_s):
                return
            n = 0
        self._times[n] = t_s
        self._data[n] = self._src
        n += 1
        self._n = n
        if n == self._rows or time.perf_counter() >= self._due:
            self._hand_off()

    def _end_group(self) -> None:  # folded ticks no row holds yet: theirs now (columns change)
        if self._extremes.open_group and not self._dead and not self._closed:
            self.end_tick(self._last_t_s, _last=True)

    def layout(self, modules: Sequence[Mapping[str, Any]], motors: Sequence[str]) -> None:
        """The default blueprint from the attached modules and the motors (send again on change)."""
        built = RecordingLayout.build(modules, motors)
        if not self._usable():
            return
        if not self._outbox.put(tp.pickled(tp.Kind.LAYOUT, built)):
            log.warning("recorder: layout not sent (the writer is behind)")

    def close(self, timeout_s: float = 60.0) -> None:
        """Hand over everything, let the writer finish the file, wait for it (safe twice)."""
        if self._closing:
            return
        self._closing = True
        lifecycle.unregister(self)
        try:
            self._end_group()
            if not self._dead:  # the rest as a last block
                self._send_items()
                if self._n > 0 and self._width > 0:
                    self._send_block()
                self._outbox.drain()
                if self._outbox.broken:
                    self._writer_gone()
        finally:
            self._closed = True
            os.close(self._cmd_fd)  # end of stream: the writer finishes the file and exits
            try:
                code = self._proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                code = None
                log.warning("recorder: the writer is still finishing %s after %.0f s; it goes "
                            "on by itself", self.path, timeout_s)
            os.close(self._ret_fd)
            self._n = -1
            self._data = self._times = self._src = None
            self._slotfile.close()
        s = self.stats
        if code not in (0, None) and not s.writer_died:
            log.warning("recorder: the writer exited with code %s; %s may be incomplete",
                        code, self.path)
        if s.dropped_ticks or s.dropped_items:
            log.warning("recorder: %d of %d ticks and %d events were not recorded in %s",
                        s.dropped_ticks, s.ticks, s.dropped_items, self.path)
        log.info("recording closed: %s (%d ticks in %d blocks)", self.path, s.handed_ticks,
                 s.blocks)

    def sync(self, timeout_s: float = 30.0) -> bool:
        """Wait until every block handed over is in the file (shm transport; not in a tick).

        True when it is; False on timeout or when the writer is gone.
        """
        if self._shared is None:
            raise ValueError("sync() needs the shm transport (the pipe transport has no acks)")
        self._flush_block()
        self._send_items()
        want = self._flushed + 1
        if not self._outbox.put(tp.frame(tp.Kind.FLUSH, b"")):
            return False
        self._outbox.drain()
        deadline = time.monotonic() + timeout_s
        held = 1 if self._slot >= 0 else 0
        while self._usable() and (self._flushed < want
                                  or len(self._free) + held < self._slotfile.slots):
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            select.select([self._ret_fd], [], [], min(left, 0.5))
            self._collect()
        return self._usable()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def writer_pid(self) -> int:
        return self._proc.pid

    def _usable(self) -> bool:
        return not (self._dead or self._closed)

    def _acquire(self) -> bool:
        """Take a free slot for the next block; False (and no slot) if none is free."""
        if not self._free:
            self._collect()
            while self._wait and not self._free and self._usable():
                select.select([self._ret_fd], [], [], 0.5)  # lock-step: wait for a slot
                self._collect()
        if not self._free or not self._usable():
            self._n = -1
            return False
        self._slot = self._free.popleft()
        self._restart_block()
        return True

    def _restart_block(self) -> None:
        """Views of the held, empty slot for the current column layout."""
        if self._slot < 0 or not self._usable():
            self._n = -1
            return
        width = self._table.width
        self._width, self._version = width, self._table.version
        self._data = self._slotfile.data(self._slot, width)
        self._times = self._slotfile.times[self._slot]
        self._src = self._table.current[:width]
        self._n = 0
        self._due = time.perf_counter() + self._block_s

    def _flush_block(self) -> None:
        if self._n > 0:
            self._hand_off()

    def _hand_off(self) -> None:
        self._send_items()
        sent = self._n > 0 and self._width > 0 and self._usable() and self._send_block()
        if sent and self._shared is not None:
            self._slot = -1  # in flight: the writer gives it back when it has read it
        self._collect()
        if self._slot >= 0:
            self._restart_block()  # pipe transport, nothing to send, or a failed send: reuse
        else:
            self._acquire()

    def _send_block(self) -> bool:
        """Hand the held slot's rows to the writer; False if they had to be dropped."""
        n = self._n
        ok = True
        if self._version != self._sent_version:
            ok = self._outbox.put(
                tp.pickled(tp.Kind.SCHEMA, (self._version, self._table.schema())))
            if ok:
                self._sent_version = self._version
        if self._shared is not None:
            msg = tp.frame(tp.Kind.BLOCK,
                           tp.BLOCK_REF.pack(self._slot, self._version, n, self._width))
        else:
            head = tp.BLOCK_INLINE.pack(self._version, n, self._width)
            msg = tp.frame(tp.Kind.BLOCK_BYTES,
                           head + self._times[:n].tobytes() + self._data[:n].tobytes())
        if ok and self._outbox.put(msg):
            self.stats.blocks += 1
            self.stats.handed_ticks += n
            return True
        self.stats.dropped_ticks += n
        self._check_writer()
        if self._usable():
            log.warning("recorder: %d ticks dropped: the pipe to the writer is full", n)
        return False

    def _send_items(self) -> None:
        if not self._items:
            return
        q, items = self._items, []
        while q:
            items.append(q.popleft())
        if not self._usable() or not self._outbox.put(tp.pickled(tp.Kind.ITEMS, items)):
            self.stats.dropped_items += len(items)

    def _item(self, item: tuple) -> None:
        if not self._usable():
            return
        if len(self._items) >= self._max_items:
            self.stats.dropped_items += 1
            return
        self._items.append(item)

    def _collect(self) -> None:
        """Take back the slots the writer has finished; notice when it is gone."""
        got = tp.read_available(self._ret_fd) if not self._closed else b""
        if got is None:
            self._writer_gone()
            return
        if tp.FLUSHED in got:
            self._flushed += got.count(tp.FLUSHED)
            got = got.replace(bytes([tp.FLUSHED]), b"")
        if self._shared is not None:
            self._free.extend(got)
        self._outbox.pump()
        if self._outbox.broken:
            self._writer_gone()

    def _check_writer(self) -> None:
        if not self._dead and (self._outbox.broken or self._proc.poll() is not None):
            self._writer_gone()

    def _writer_gone(self) -> None:
        if self._dead:
            return
        self._dead = True
        self.stats.writer_died = True
        self._n = -1
        log.warning("recorder: the writer process stopped (exit code %s); recording ends "
                    "here, the loop goes on; %s keeps what was written before",
                    self._proc.poll(), self.path)

    def _no_slot(self, t_s: float) -> bool:
        """No slot held at a tick: True if one is free again (this tick is recorded)."""
        if not self._usable():
            if self._dead:
                self.stats.dropped_ticks += self._extremes.every
            return False
        if self._drop_from is None:
            self._drop_from = t_s
        if not self._acquire():
            self.stats.dropped_ticks += self._extremes.every
            return False
        log.warning("recorder: the writer fell behind; ticks from t=%.3f s to before t=%.3f s "
                    "were not recorded (%d dropped so far)", self._drop_from, t_s,
                    self.stats.dropped_ticks)
        self._drop_from = None
        return True

