"""What goes over the socket between `dwd sim serve` and the `dwd-sim` interface.

One AF_UNIX SOCK_SEQPACKET socket (message boundaries kept, a dead peer seen as
end of file), two connections to it, each announced by its first byte:

- the bus (`ROLE_BUS`): frames only, packed with one precompiled struct. The
  host sends `FRAMES` + every frame of its tick in one message; the simulated
  robot answers with `FRAMES` messages of what the motors send. In lock-step
  exactly one answer per message (possibly empty: what is due now). In real
  time each frame carries when its last bit is through on the simulated bus
  (`time.monotonic()`, one clock for both processes on one machine): the robot
  sends a tick's replies together as soon as they are made, and the host's end
  hands each one out at that time, so no process wakes once per frame.
- the hands (`ROLE_HANDS`): the operator's hands in the world, the truth, and
  the fault hooks, as pickled `(target, name, args)` calls answered by
  `(True, value)` or `(False, exception)`, one at a time. A separate connection,
  so the loop's frames never wait behind a truth reading and a hand never
  reads a frame meant for the loop.
"""

from __future__ import annotations

import pickle
import socket
import struct
from typing import Any

ROLE_BUS = b"B"
ROLE_HANDS = b"H"
FRAMES = 0x46  # b"F"
#: arbitration id (29 bits, extended), length, eight data bytes, when it is through (s,
#: monotonic; 0: at once)
FRAME = struct.Struct("<IB8sd")
MAX_FRAMES = 256  # per message
MAX_MESSAGE = 1 + FRAME.size * MAX_FRAMES
MAX_CALL = 1 << 22  # a pickled truth with every module attached is ~10 kB


class PeerGone(ConnectionError):
    """The other end of the socket closed or died."""


def pack_frames(frames: list[tuple[float, int, bytes]]) -> bytes:
    """A `FRAMES` message of (due, arbitration id, data) frames."""
    out = bytearray(1 + FRAME.size * len(frames))
    out[0] = FRAMES
    pack_into, size = FRAME.pack_into, FRAME.size
    for k, (due, arb, data) in enumerate(frames):
        pack_into(out, 1 + k * size, arb, len(data), data, due)
    return bytes(out)


def unpack_frames(buf: bytes | memoryview, n_bytes: int) -> list[tuple[float, int, bytes]]:
    """(due, arbitration id, data) of every frame in a `FRAMES` message of `n_bytes`."""
    if n_bytes < 1 or buf[0] != FRAMES or (n_bytes - 1) % FRAME.size:
        raise ValueError(f"not a frames message ({n_bytes} bytes)")
    return [(due, arb, data[:dlc])
            for arb, dlc, data, due in FRAME.iter_unpack(bytes(buf[1:n_bytes]))]


def call(sock: socket.socket, target: str, name: str, *args: Any) -> Any:
    """One call on the hands connection; the far end's exception is raised here."""
    try:
        sock.sendall(pickle.dumps((target, name, args), protocol=pickle.HIGHEST_PROTOCOL))
        reply = sock.recv(MAX_CALL)
    except OSError as e:
        raise PeerGone(str(e)) from e
    if not reply:
        raise PeerGone("end of file")
    ok, value = pickle.loads(reply)
    if ok:
        return value
    raise value


def answer(sock: socket.socket, ok: bool, value: Any) -> None:
    try:
        data = pickle.dumps((ok, value), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as e:  # an exception or value that cannot travel: say what it was
        data = pickle.dumps((False, RuntimeError(f"{type(value).__name__}: {value} ({e})")))
    sock.sendall(data)
