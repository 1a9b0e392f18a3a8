"""The recorder's writer process: `python -m runtime.recording.writer` (started by `Recorder`).

It owns the `.rrd`. Blocks of ticks arrive as slots of shared memory (or as
bytes); their rows are copied out (the slot goes back at once) and held until
a whole second of the timeline is in (`batches`), then sent as one column per
entity (`send_columns`: one chunk of ~1 s each) and flushed to the file, so
a kill of this process loses at most the last second; `FLUSH` (the control
side's `sync`) writes what is held. Events, states and 3D drawings are logged
one by one (they come at a few per tick at most) and batched by rerun. The
stream ends at end of file on the command pipe: then the file is finished
(footer and all, and the session's last blueprint: a tab for every module
attached in it), optimized by rerun's own `rerun rrd optimize` (chunks merged
to a few hundred rows each, the blueprint first, so a viewer opens on it at
once; written beside it, then renamed over it, so a reader sees the whole file
either way) and the process exits. While the file is written, the first
layout's blueprint waits beside it (`paths.first_blueprint_file`) for a file
cut short; it is removed once the file is finished.

It ignores Ctrl-C (the control process closes it); SIGTERM makes it finish
the file with what it has received and exit.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import os
import pickle
import signal
import subprocess
import sys
import uuid
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import rerun as rr

from runtime.recording import paths
from runtime.recording import transport as tp
from runtime.recording.batches import WindowBuffer, thin
from runtime.recording.blueprint import blueprint, state_configuration
from runtime.recording.layout import RecordingLayout
from runtime.recording.style import drawing_style, series_style

log = logging.getLogger("dwd.recorder.writer")

#: the timeline span of one chunk per entity
WINDOW_S = 1.0
#: the order of a series' instances (the rest by name): the same in every layout
ORDER = {leaf: k for k, leaf in enumerate(paths.SERIES)}

#: a block's flush takes milliseconds; one that takes this long is a sink that stopped
FLUSH_TIMEOUT_S = 5.0


class _Stop(Exception):
    """SIGTERM: finish the file with what was received."""


@dataclass(frozen=True, slots=True)
class _Series:
    entity: str
    rows: np.ndarray  # its columns' rows in the schema's column block
    instances: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class _Schema:
    columns: np.ndarray  # column index of each live recorder column
    series: tuple[_Series, ...]


class Writer:
    """Turns the control side's messages into rerun calls on one recording stream."""

    def __init__(self, rec: rr.RecordingStream, timeline: str, slots: tp.SlotFile | None,
                 ret_fd: int, path: str | None = None, application_id: str = "dwd") -> None:
        self.rec, self.timeline, self.slots, self.ret_fd = rec, timeline, slots, ret_fd
        self.path, self.application_id = path, application_id
        self.first_blueprint: Path | None = None  # the file beside it, once written
        self._first_tried = False
        self._sizes = [0, 0]  # the file's size after the last two blocks
        self._schemas: dict[int, _Schema] = {}
        self._held: tuple[_Schema, WindowBuffer] | None = None
        self._styled: dict[str, tuple[str, ...]] = {}
        self._strips: dict[str, tuple] = {}
        self._drawn: dict[str, list] = {}
        self._documents: list[str] = []
        self._last_layout: RecordingLayout | None = None
        self._states: set[str] = set()

    def handle(self, kind: int, payload: bytes) -> None:
        if kind == tp.Kind.BLOCK:
            slot, version, n, width = tp.BLOCK_REF.unpack(payload)
            assert self.slots is not None
            data = self.slots.data(slot, width)[:n]
            times = self.slots.times[slot][:n]
            self._block(version, times, data, lambda: os.write(self.ret_fd, bytes([slot])))
        elif kind == tp.Kind.BLOCK_BYTES:
            version, n, width = tp.BLOCK_INLINE.unpack_from(payload)
            at = tp.BLOCK_INLINE.size
            times = np.frombuffer(payload, np.float64, n, at)
            data = np.frombuffer(payload, np.float64, n * width, at + 8 * n).reshape(n, width)
            self._block(version, times, data, lambda: None)
        elif kind == tp.Kind.SCHEMA:
            version, columns = pickle.loads(payload)
            self._schema(version, columns)
        elif kind == tp.Kind.ITEMS:
            for item in pickle.loads(payload):
                self._item(item)
        elif kind == tp.Kind.LAYOUT:
            self._layout(pickle.loads(payload))
            self.rec.flush()
        elif kind == tp.Kind.FLUSH:
            self.write_held()
            os.write(self.ret_fd, bytes([tp.FLUSHED]))
        else:
            raise ValueError(f"unknown message kind {kind}")

    def _schema(self, version: int, columns: tuple[tuple[int, str], ...]) -> None:
        grouped: dict[str, list[tuple[int, str]]] = {}
        for k, (_, path) in enumerate(columns):
            entity, instance = paths.series(path)
            grouped.setdefault(entity, []).append((k, instance))
        for g in grouped.values():  # a fixed order, wherever the columns were allocated
            g.sort(key=lambda x: (ORDER.get(x[1], len(ORDER)), x[1]))
        series = tuple(_Series(e, np.array([k for k, _ in g], dtype=np.intp),
                               tuple(i for _, i in g)) for e, g in grouped.items())
        self._schemas[version] = _Schema(np.array([c for c, _ in columns], dtype=np.intp),
                                         series)
        for s in series:
            if self._styled.get(s.entity) != s.instances:
                self._styled[s.entity] = s.instances
                self.rec.log(s.entity, series_style(s.entity, s.instances),
                             rr.AnyValues(dwd_columns=list(s.instances)), static=True)

    def _block(self, version: int, times: np.ndarray, data: np.ndarray, release: Any) -> None:
        schema = self._schemas[version]
        if self._held is not None and self._held[0] is not schema:
            self.write_held()  # the columns changed: what the old layout holds goes first
        if self._held is None:
            self._held = (schema, WindowBuffer(len(schema.columns), WINDOW_S))
        columns = data.T[schema.columns]  # a copy: one contiguous row per entity
        ns = np.round(times * 1e9).astype(np.int64)  # a copy of the time array, too
        release()  # copied out: the slot goes back (and says so)
        buffer = self._held[1]
        buffer.add(ns, columns)
        self._send(schema, buffer.complete())

    def write_held(self) -> None:
        """Send every row held back (a layout change, FLUSH, the end of the stream)."""
        if self._held is not None:
            schema, buffer = self._held
            self._held = None
            self._send(schema, buffer.drain())

    def _send(self, schema: _Schema, windows: Any) -> None:
        sent = False
        for ns, columns in windows:
            times = ns.view("timedelta64[ns]")
            for s in schema.series:
                values = columns[s.rows]  # instances × rows
                keep = np.logical_or.reduce([thin(v) for v in values])
                kept = values[:, keep].T  # rows × instances
                self.rec.send_columns(
                    s.entity, indexes=[rr.TimeColumn(self.timeline, duration=times[keep])],
                    columns=rr.Scalars.columns(scalars=kept.ravel()).partition(
                        np.full(len(kept), len(s.instances))))
            sent = True
        if not sent:
            return
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as e:  # the file sink stopped after a failed write, or hangs
            self._give_up(str(e))
        self._check_written()

    def _check_written(self) -> None:
        """A flushed block always grows the file. rerun's file sink only logs a failed write
        (disk full, a file-size limit) and drops the rest, leaving a torn last frame that
        makes the whole file unreadable: so when a block did not grow the file, cut it back
        to the end of the block before the last one that did (every write after a torn one
        fails, so that one is whole) and stop, which the control side sees at once."""
        if self.path is None:
            return
        size = os.path.getsize(self.path)
        if size > self._sizes[-1]:
            self._sizes = [self._sizes[-1], size]
            return
        self._give_up("a flushed block did not reach the file")

    def _give_up(self, why: str) -> None:
        keep = self._sizes[0]
        if self.path is not None:
            with open(self.path, "r+b") as f:
                f.truncate(keep)
        log.error("cannot write %s (%s; disk full?): the file ends at %d bytes, its last "
                  "whole block; the recording stops here", self.path, why, keep)
        os._exit(3)  # rerun's own shut-down would try to write again

    def _item(self, item: tuple) -> None:
        what, t_s, path = item[0], item[1], item[2]
        self.rec.set_time(self.timeline, duration=t_s)
        if what == "log":
            self.rec.log(path, rr.TextLog(item[3], level=item[4]))
        elif what == "state":
            if path not in self._states:
                self._states.add(path)
                self.rec.log(path, state_configuration(), static=True)
            self.rec.log(path, rr.StateChange(state=item[3]))
        elif what == "phase":  # free titles: no fixed configuration, rerun's own colours
            self.rec.log(path, rr.StateChange(state=item[3]))
        elif what == "points":
            points, strips = item[3].T, item[4]
            if strips is not None:
                self._strips[path] = strips
            self._drawing(path, points, self._strips.get(path, ()))
        elif what == "clear":
            self.rec.log(path, rr.Clear(recursive=item[3]))
        elif what == "document":
            self.rec.log(path, rr.TextDocument(item[3], media_type=rr.MediaType.MARKDOWN))
            if path not in self._documents:  # a tab of its own
                self._documents.append(path)
                if self._last_layout is not None:
                    self._layout(self._last_layout)
        elif what == "property":
            self.rec.send_property(path, rr.AnyValues(**item[3]))

    def _drawing(self, path: str, points: np.ndarray, strips: tuple) -> None:
        """Line strips only (their corners are the points), colours and radii once (static):
        a row holds the positions alone."""
        drawn = [(name, idx) for name, idx in strips if len(idx) >= 2]
        if self._drawn.get(path) != drawn:
            self._drawn[path] = drawn
            style = drawing_style(path)
            links = [name == "links" for name, _ in drawn]
            self.rec.log(path, rr.LineStrips3D.from_fields(
                colors=[style.link_color if k else style.color for k in links],
                radii=[style.link_radius if k else style.wire_radius for k in links]),
                static=True)
        if drawn:
            self.rec.log(path, rr.LineStrips3D.from_fields(
                strips=[points[list(idx)] for _, idx in drawn]))

    def _layout(self, layout: RecordingLayout) -> None:
        """The first layout's blueprint at once, beside the file (a file cut short still
        opens on it); the last one goes into the file when it is finished: every blueprint
        is a store of its own that the viewer loads whole (nine of them made up half the
        demo's file), and of two in one file the viewer shows whichever comes last."""
        if self._last_layout is None:
            self.rec.log(paths.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if self.path is not None and layout.modules and not self._first_tried:
            self._first_tried = True
            first = paths.first_blueprint_file(self.path)
            try:
                self._blueprint(layout).save(self.application_id, first)
                self.first_blueprint = first
            except Exception as e:  # the recording itself goes on; only the spare is lost
                log.warning("cannot write %s (%s): a file cut short will open without its "
                            "blueprint", first, e)
        self._last_layout = layout

    def _blueprint(self, layout: RecordingLayout) -> Any:
        return blueprint(layout, self.timeline, tuple(self._documents))

    def finish_blueprint(self) -> None:
        """The session's last layout (every module attached in it) and its documents, into
        the file as it is finished: the file's one blueprint."""
        if self._last_layout is not None:
            self.rec.send_blueprint(self._blueprint(self._last_layout), make_active=True,
                                    make_default=True)

    def drop_first_blueprint(self) -> None:
        """The file is finished with its own blueprint: the spare beside it goes."""
        if self.first_blueprint is not None:
            self.first_blueprint.unlink(missing_ok=True)
            self.first_blueprint = None


def rerun_exe() -> str | None:
    """The rerun binary of the installed rerun-sdk (the version that wrote the file)."""
    spec = importlib.util.find_spec("rerun_cli")
    exe = Path(spec.origin).parent / "rerun" if spec and spec.origin else None
    return str(exe) if exe is not None and exe.is_file() else None


def optimize(path: str, timeout_s: float = 600.0) -> bool:
    """`rerun rrd optimize` the finished file in place; on any failure the file stays as
    written (one warning). True when it was optimized."""
    exe = rerun_exe()
    tmp = f"{path}.optimizing.rrd"
    why = "the rerun binary is not installed"
    if exe is not None:
        env = {**os.environ, "RUST_LOG": "warn"}
        try:
            done = subprocess.run([exe, "rrd", "optimize", path, "-o", tmp], env=env,
                                  capture_output=True, text=True, timeout=timeout_s)
        except (OSError, subprocess.TimeoutExpired) as e:
            why = f"{type(e).__name__}: {e}"
        else:
            if done.returncode == 0 and os.path.isfile(tmp) and os.path.getsize(tmp) > 0:
                os.replace(tmp, path)
                return True
            why = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
    if os.path.exists(tmp):
        os.remove(tmp)
    log.warning("%s is whole but not optimized (%s): it opens more slowly", path, why)
    return False


def read_messages(stream: BinaryIO) -> Any:
    """(kind, payload) until end of file; a torn last message (the sender died) ends it too."""
    while True:
        head = stream.read(tp.HEADER.size)
        if len(head) < tp.HEADER.size:
            return
        kind, n = tp.HEADER.unpack(head)
        payload = stream.read(n)
        if len(payload) < n:
            log.warning("the control process stopped mid-message; the file ends before it")
            return
        yield kind, payload


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m runtime.recording.writer",
                                 description="the recorder's writer process (started by "
                                             "runtime.recording.Recorder, not by hand)")
    ap.add_argument("--path", required=True)
    ap.add_argument("--cmd-fd", type=int, required=True)
    ap.add_argument("--ret-fd", type=int, required=True)
    ap.add_argument("--application-id", default="dwd")
    ap.add_argument("--recording-name", default="")
    ap.add_argument("--timeline", default="sim_time")
    ap.add_argument("--no-optimize", action="store_true")
    ap.add_argument("--shm-fd", type=int)
    ap.add_argument("--slots", type=int, default=0)
    ap.add_argument("--rows", type=int, default=0)
    ap.add_argument("--columns", type=int, default=0)
    return ap


def _stop(signum: int, frame: Any) -> None:
    raise _Stop


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(format="dwd recorder (writer): %(message)s", level=logging.WARNING)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop)
    # ordinary priority: niced, this process starved on a busy machine (at load 11 on two
    # cores it fell 990 of 3851 ticks behind) and dropped rows
    slots = (tp.SlotFile(args.shm_fd, args.slots, args.rows, args.columns)
             if args.shm_fd is not None else None)
    # the writer flushes once per window of the timeline: rerun's batcher is not to cut the
    # low-rate items (3D, log) into chunks of its own by wall time (a chunk costs ~1 kB)
    batching = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=3600),
                                     flush_num_bytes=64 << 20, flush_num_rows=1 << 20)
    rec = rr.RecordingStream(args.application_id, recording_id=uuid.uuid4(),
                             batcher_config=batching)
    try:
        rec.save(args.path)
    except Exception as e:
        log.error("cannot write %s: %s", args.path, e)
        return 2
    if args.recording_name:
        rec.send_recording_name(args.recording_name)
    os.write(args.ret_fd, bytes([tp.READY]))
    writer = Writer(rec, args.timeline, slots, args.ret_fd, args.path, args.application_id)
    try:
        with os.fdopen(args.cmd_fd, "rb", buffering=1 << 20) as stream:
            for kind, payload in read_messages(stream):
                writer.handle(kind, payload)
    except _Stop:
        log.warning("SIGTERM: finishing %s with what was received", args.path)
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # let the file be finished
        finished = False
        try:
            writer.write_held()
            writer.finish_blueprint()
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            finished = True
        except RuntimeError as e:
            writer._give_up(str(e))
        rec.disconnect()
    if not args.no_optimize:
        optimize(args.path)
    if finished:
        writer.drop_first_blueprint()
    return 0


if __name__ == "__main__":
    sys.exit(main())
