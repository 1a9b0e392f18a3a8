"""The recorder's writer process: `python -m runtime.recording.writer` (started by `Recorder`).

It owns the `.rrd`. Blocks of ticks arrive as slots of shared memory (or as
bytes); each becomes one Arrow record batch — every column of the block, one
entity each, on the recording's timeline — sent with one call and flushed to
the file, so a kill of this process loses at most the block in hand. Events,
states and 3D drawings are logged one by one (they come at a few per tick at
most). The stream ends at end of file on the command pipe: then the file is
finished (footer and all) and the process exits.

It ignores Ctrl-C (the control process closes it); SIGTERM makes it finish
the file with what it has received and exit.
"""

from __future__ import annotations

import argparse
import logging
import os
import pickle
import signal
import sys
import uuid
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa
import rerun as rr

from runtime.recording import paths
from runtime.recording import transport as tp
from runtime.recording.blueprint import blueprint, state_configuration
from runtime.recording.layout import RecordingLayout
from runtime.recording.style import drawing_style, series_style

log = logging.getLogger("dwd.recorder.writer")

SCALAR_META = {"rerun:kind": "data", "rerun:archetype": "rerun.archetypes.Scalars",
                "rerun:component": "Scalars:scalars",
                "rerun:component_type": "rerun.components.Scalar"}


#: a block's flush takes milliseconds; one that takes this long is a sink that stopped
FLUSH_TIMEOUT_S = 5.0


class _Stop(Exception):
    """SIGTERM: finish the file with what was received."""


@dataclass(frozen=True, slots=True)
class _Schema:
    columns: np.ndarray  # column index of each live entity
    arrow: pa.Schema


class Writer:
    """Turns the control side's messages into rerun calls on one recording stream."""

    def __init__(self, rec: rr.RecordingStream, timeline: str, slots: tp.SlotFile | None,
                 ret_fd: int, path: str | None = None) -> None:
        self.rec, self.timeline, self.slots, self.ret_fd = rec, timeline, slots, ret_fd
        self.path = path
        self._sizes = [0, 0]  # the file's size after the last two blocks
        self._schemas: dict[int, _Schema] = {}
        self._styled: set[str] = set()
        self._strips: dict[str, tuple] = {}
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
        else:
            raise ValueError(f"unknown message kind {kind}")

    def _schema(self, version: int, columns: tuple[tuple[int, str], ...]) -> None:
        fields = [pa.field(self.timeline, pa.duration("ns"),
                           metadata={"rerun:kind": "index", "rerun:index_name": self.timeline})]
        fields += [pa.field(f"c{c}", pa.float64(), metadata={**SCALAR_META,
                                                             "rerun:entity_path": path})
                   for c, path in columns]
        self._schemas[version] = _Schema(np.array([c for c, _ in columns], dtype=np.intp),
                                         pa.schema(fields))
        for _, path in columns:
            if path not in self._styled:
                self._styled.add(path)
                style = series_style(path)
                if style is not None:
                    self.rec.log(path, style, static=True)

    def _block(self, version: int, times: np.ndarray, data: np.ndarray, release: Any) -> None:
        schema = self._schemas[version]
        columns = data.T[schema.columns]  # a copy: one contiguous row per entity
        ns = np.round(times * 1e9).astype(np.int64)  # a copy of the time array, too
        arrays = [pa.array(ns.view("timedelta64[ns]"), pa.duration("ns"))]
        arrays += [pa.array(c) for c in columns]
        self.rec.send_record_batch(pa.RecordBatch.from_arrays(arrays, schema=schema.arrow))
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as e:  # the file sink stopped after a failed write, or hangs
            self._give_up(str(e))
        self._check_written()
        release()  # the block is in the file: its slot goes back (and says so)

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
        elif what == "points":
            points, strips = item[3].T, item[4]
            if strips is not None:
                self._strips[path] = strips
            self._drawing(path, points, self._strips.get(path, ()))

    def _drawing(self, path: str, points: np.ndarray, strips: tuple) -> None:
        style = drawing_style(path)
        lines = [points[list(idx)] for _, idx in strips if len(idx) >= 2]
        kinds = [name for name, idx in strips if len(idx) >= 2]
        parts: list[Any] = [rr.Points3D(points, radii=style.point_radius, colors=style.color)]
        if lines:
            parts.append(rr.LineStrips3D(
                lines, colors=[style.link_color if k == "links" else style.color for k in kinds],
                radii=[style.link_radius if k == "links" else style.wire_radius for k in kinds]))
        self.rec.log(path, *parts)

    def _layout(self, layout: RecordingLayout) -> None:
        self.rec.log(paths.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.send_blueprint(blueprint(layout, self.timeline), make_active=True,
                                make_default=True)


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
    os.nice(10)  # the control loop wins the CPU; this one only has to keep up on average
    slots = (tp.SlotFile(args.shm_fd, args.slots, args.rows, args.columns)
             if args.shm_fd is not None else None)
    rec = rr.RecordingStream(args.application_id, recording_id=uuid.uuid4())
    try:
        rec.save(args.path)
    except Exception as e:
        log.error("cannot write %s: %s", args.path, e)
        return 2
    if args.recording_name:
        rec.send_recording_name(args.recording_name)
    os.write(args.ret_fd, bytes([tp.READY]))
    writer = Writer(rec, args.timeline, slots, args.ret_fd, args.path)
    try:
        with os.fdopen(args.cmd_fd, "rb", buffering=1 << 20) as stream:
            for kind, payload in read_messages(stream):
                writer.handle(kind, payload)
    except _Stop:
        log.warning("SIGTERM: finishing %s with what was received", args.path)
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # let the file be finished
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as e:
            writer._give_up(str(e))
        rec.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
