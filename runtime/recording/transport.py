"""What passes between the control process and the recorder's writer process.

Two pipes and one shared memory file. The command pipe carries framed
messages (`kind`, length, payload); the return pipe carries one byte per
block slot the writer has finished reading (plus a first `READY` byte, and a
`FLUSHED` byte answering each `FLUSH`: everything before it is in the file). Tick
data never crosses a pipe in the default `shm` transport: blocks are written
in place into slots of a memfd both processes map, and a hand-off is a
13-byte message naming the slot. The `pipe` transport sends the block's bytes
instead (kept so the two can be measured side by side).

The control side writes without ever blocking: bytes the pipe cannot take now
wait in an outbox and go out on a later hand-off.
"""

from __future__ import annotations

import errno
import mmap
import os
import pickle
import struct
from enum import IntEnum
from typing import Any

import numpy as np

HEADER = struct.Struct("<BI")  # kind, payload length
BLOCK_REF = struct.Struct("<IIII")  # slot, schema version, rows, width
BLOCK_INLINE = struct.Struct("<III")  # schema version, rows, width; then times, then data
READY = 0xFF
FLUSHED = 0xFE  # slots are numbered below this


class Kind(IntEnum):
    SCHEMA = 1  # pickled (version, ((column, entity path), ...))
    BLOCK = 2  # BLOCK_REF: the rows are in a shared slot
    BLOCK_BYTES = 3  # BLOCK_INLINE + float64 times + float64 rows
    ITEMS = 4  # pickled list of low-rate items (events, states, 3D drawings, clears,
    #            properties, documents)
    LAYOUT = 5  # pickled layout dict: the blueprint to send
    FLUSH = 6  # no payload: write what is held back and answer FLUSHED


def frame(kind: Kind, payload: bytes) -> bytes:
    return HEADER.pack(kind, len(payload)) + payload


def pickled(kind: Kind, obj: Any) -> bytes:
    return frame(kind, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


class SlotFile:
    """`slots` blocks of `rows` ticks × `columns` float64, plus their times, in one memfd.

    Slot k holds times at `[k]` of `times` and rows at `data(k, width)` (a
    `rows × width` view laid out with the block's own width, so a block is
    contiguous whatever the column count).
    """

    def __init__(self, fd: int, slots: int, rows: int, columns: int) -> None:
        self.fd, self.slots, self.rows, self.columns = fd, slots, rows, columns
        size = self.size(slots, rows, columns)
        self._map = mmap.mmap(fd, size)
        n_times = slots * rows
        self.times = np.frombuffer(self._map, np.float64, n_times).reshape(slots, rows)
        self._data = np.frombuffer(self._map, np.float64, slots * rows * columns, n_times * 8)
        self._data = self._data.reshape(slots, rows * columns)

    @staticmethod
    def size(slots: int, rows: int, columns: int) -> int:
        return slots * rows * (columns + 1) * 8

    @classmethod
    def create(cls, slots: int, rows: int, columns: int) -> SlotFile:
        fd = os.memfd_create("dwd-recorder", 0)  # not inherited unless passed on purpose
        os.ftruncate(fd, cls.size(slots, rows, columns))
        return cls(fd, slots, rows, columns)

    def data(self, slot: int, width: int) -> np.ndarray:
        return self._data[slot, : self.rows * width].reshape(self.rows, width)

    def close(self) -> None:
        """Unmap and close; views handed out must be dropped first."""
        del self.times, self._data
        self._map.close()
        os.close(self.fd)


class Outbox:
    """Bytes for a non-blocking pipe: what the pipe cannot take now waits here."""

    def __init__(self, fd: int, limit_bytes: int) -> None:
        os.set_blocking(fd, False)
        self.fd, self.limit_bytes = fd, limit_bytes
        self._pending = bytearray()
        self.broken = False

    @property
    def pending(self) -> int:
        return len(self._pending)

    def put(self, data: bytes) -> bool:
        """Queue and try to send; False if the outbox is over its limit (the caller drops)."""
        if self.broken:
            return False
        if self._pending and len(self._pending) + len(data) > self.limit_bytes:
            self.pump()
            if len(self._pending) + len(data) > self.limit_bytes:
                return False
        self._pending += data
        self.pump()
        return not self.broken

    def pump(self) -> None:
        """Send what the pipe takes now; a closed reader marks the outbox broken."""
        while self._pending and not self.broken:
            try:
                sent = os.write(self.fd, self._pending)
            except BlockingIOError:
                return
            except BrokenPipeError:
                self.broken = True
                return
            del self._pending[:sent]

    def drain(self) -> None:
        """Send everything, blocking (close time, never in a tick)."""
        os.set_blocking(self.fd, True)
        try:
            while self._pending and not self.broken:
                try:
                    sent = os.write(self.fd, self._pending)
                except BrokenPipeError:
                    self.broken = True
                    return
                del self._pending[:sent]
        finally:
            os.set_blocking(self.fd, False)


def read_available(fd: int) -> bytes | None:
    """What a non-blocking pipe holds now (b"" if nothing), or None once the writer closed it."""
    out = bytearray()
    while True:
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            return bytes(out)
        except OSError as e:
            if e.errno == errno.EINTR:
                continue
            raise
        if not chunk:
            return None if not out else bytes(out)
        out += chunk
