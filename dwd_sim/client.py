"""The `dwd-sim` python-can interface: the host's end of the socket to `dwd sim serve`.

`can.Bus(interface="dwd-sim-inproc", channel=SOCKET_PATH)` connects to a running
server; the runtime opens it by name (`open_bus("sim")` starts the server as a
child process first, `runtime.motors.sim_process`), exactly as it opens
`socketcan:can0`. What a tick sends is buffered and goes out as one message
when the driver first reads (one batched exchange a tick); replies come back
as the server's bus delivers them.

Lock-step (`answers_at_once`): each message is answered at once with every
frame due, and nothing can arrive while the caller waits, so a read that finds
nothing returns at once. Real time: a read waits on the socket for up to its
timeout.

The simulated robot dying is a `can.CanOperationError` naming it and its exit
code, on every read and send from then on (the driver makes it a bus error,
and the host frees every module, as for an adapter that fails).

Hands (`bus.world`), fault hooks (`bus.unit.motors[id].faults.X = v`,
`bus.unit.power_cycle`, ...) and the adapter's own faults (`bus.adapter_faults`,
`bus.inject`, played here, at the adapter) are the in-process bus's, the first
two as calls over the socket's second connection.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import can

from dwd_sim import sim_wire as w


@dataclass(slots=True)
class AdapterFaults:
    """Faults of the CAN adapter rather than of a motor: `bus.adapter_faults.recv_error = ...`.

    recv_error: the next `recv` raises `can.CanOperationError` with this text, once (as
        socketcan's "Network is down", pcan's receive-queue overrun or bus-off do).
    failed_sends: the next this many `send`s raise `can.CanOperationError` with
        `send_error` (a full transmit queue, an unplugged cable); nothing reaches the motors.
    """

    recv_error: str | None = None
    failed_sends: int = 0
    send_error: str = "Transmit buffer full"


class SimClientBus(can.BusABC):
    """A python-can bus whose far end is `dwd sim serve` on `channel` (its socket path)."""

    def __init__(self, channel: str = "motor_unit",
                 can_filters: can.typechecking.CanFilters | None = None, *,
                 socket_path: str | None = None, process: Any = None, **kwargs: Any) -> None:
        self.channel_name = str(channel)
        self.socket_path = str(socket_path or channel)
        #: the child process behind this bus, ended with it (`sim_process.SimProcess`)
        self.process = process
        self._dead: str | None = None
        self._bus = self._connect(w.ROLE_BUS)
        self._hands = self._connect(w.ROLE_HANDS)
        self._hands_lock = threading.Lock()
        info = self._call("server", "info")
        self.tick_s = float(info["tick_s"])
        self.clock = "lockstep" if process is None or process.clock == "lockstep" else "realtime"
        self.answers_at_once = self.clock == "lockstep"
        self.adapter_faults = AdapterFaults()
        self._injected: deque[can.Message] = deque()
        self._rx: deque[tuple[float, int, bytes]] = deque()  # (due, id, data), in bus order
        self._tx = bytearray(w.MAX_MESSAGE)
        self._tx[0] = w.FRAMES
        self._tx_n = 0
        self._rx_buf = bytearray(w.MAX_MESSAGE)
        self.world = RemoteWorld(self) if process is None or process.world else None
        self.unit = RemoteUnit(self)
        self.channel_info = f"dwd-sim {self.channel_name} over {self.socket_path} ({self.clock})"
        super().__init__(channel, can_filters=can_filters, **kwargs)

    def _connect(self, role: bytes) -> socket.socket:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            sock.connect(self.socket_path)
            sock.send(role)
        except OSError as e:
            sock.close()
            raise can.CanInitializationError(
                f"dwd-sim: cannot reach the simulated robot at {self.socket_path}: {e}") from e
        return sock

    # ------------------------------------------------------------------ the simulated robot

    def _gone(self, why: str) -> can.CanOperationError:
        if self._dead is None:
            who = "the simulated robot (dwd sim serve)"
            if self.process is not None:
                who = self.process.describe()
            self._dead = f"{who} is gone ({why})"
        return can.CanOperationError(self._dead)

    def _call(self, target: str, name: str, *args: Any) -> Any:
        if self._dead is not None:
            raise can.CanOperationError(self._dead)
        with self._hands_lock:
            try:
                return w.call(self._hands, target, name, *args)
            except w.PeerGone as e:
                raise self._gone(str(e)) from None

    @property
    def gone(self) -> str | None:
        """Why the simulated robot cannot answer any more (None while it runs)."""
        return self._dead

    # ------------------------------------------------------------------ python-can

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            raise can.CanOperationError("dwd-sim bus is shut down")
        if self._dead is not None:
            raise can.CanOperationError(self._dead)
        faults = self.adapter_faults
        if faults.failed_sends > 0:
            faults.failed_sends -= 1
            raise can.CanOperationError(faults.send_error)
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return  # nothing a motor reads
        if self._tx_n == w.MAX_FRAMES:
            self._flush()
        data = msg.data
        w.FRAME.pack_into(self._tx, 1 + self._tx_n * w.FRAME.size, msg.arbitration_id,
                          len(data), bytes(data), time.monotonic())  # when it was sent
        self._tx_n += 1

    def _flush(self) -> None:
        """Send what this tick sent as one message; lock-step: take its answer."""
        n, self._tx_n = self._tx_n, 0
        try:
            self._bus.send(memoryview(self._tx)[:1 + n * w.FRAME.size])
        except OSError as e:
            raise self._gone(str(e)) from None
        if self.answers_at_once:
            self._read(None)

    def _read(self, timeout: float | None) -> bool:
        """Wait up to `timeout` (None: for good) for one message from the robot; False: none."""
        if timeout is not None:
            ready, _, _ = select.select((self._bus,), (), (), max(timeout, 0.0))
            if not ready:
                return False
        try:
            n = self._bus.recv_into(self._rx_buf)
        except OSError as e:
            raise self._gone(str(e)) from None
        if n == 0:
            raise self._gone("end of file")
        self._rx.extend(w.unpack_frames(self._rx_buf, n))
        return True

    def _drain(self) -> None:
        """Take in every message already here, one system call each (and one to find none)."""
        sock, buf, rx = self._bus, self._rx_buf, self._rx
        while True:
            try:
                n = sock.recv_into(buf, 0, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
            except OSError as e:
                raise self._gone(str(e)) from None
            if n == 0:
                raise self._gone("end of file")
            rx.extend(w.unpack_frames(buf, n))

    def _message(self, frame: tuple[float, int, bytes]) -> can.Message:
        return can.Message(timestamp=time.time(), arbitration_id=frame[1], data=frame[2],
                           is_extended_id=True, channel=self.channel_name, check=False)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame through the simulated bus, filtered here (python-can's recv(0)
        would stop at the first frame filtered out). Real time: each frame is handed out
        once its last bit is through (its `due`); lock-step: what is due, at once."""
        error, self.adapter_faults.recv_error = self.adapter_faults.recv_error, None
        if error is not None:
            raise can.CanOperationError(error)
        if self._injected:
            return self._injected.popleft(), True
        if self._dead is not None:
            raise can.CanOperationError(self._dead)
        if self._tx_n:
            self._flush()
        rx = self._rx
        if self.answers_at_once:
            while rx:
                msg = self._message(rx.popleft())
                if self._matches_filters(msg):
                    return msg, True
            return None, True
        clock = time.monotonic
        deadline = None if timeout is None else clock() + timeout
        while True:
            now = clock()
            self._drain()  # take in whatever has come
            while rx and rx[0][0] <= now:
                msg = self._message(rx.popleft())
                if self._matches_filters(msg):
                    return msg, True
            wait = None if deadline is None else deadline - now
            if rx:
                wait = rx[0][0] - now if wait is None else min(wait, rx[0][0] - now)
            if wait is not None and wait <= 0.0:
                return None, True
            if not self._read(wait):  # nothing more came in time: the next due, or the end
                if not rx or (deadline is not None and clock() >= deadline):
                    return None, True
                time.sleep(max(0.0, min(rx[0][0], deadline or rx[0][0]) - clock()))

    def inject(self, msg: can.Message) -> None:
        """Deliver `msg` to the host before any other frame (an adapter's error frame)."""
        self._injected.append(msg)

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        if self._dead is None:
            try:
                if self._tx_n:
                    self._flush()
                self._call("server", "quit")
            except can.CanError:
                pass
        for sock in (self._bus, self._hands):
            sock.close()
        if self.process is not None:
            self.process.end()


class RemoteWorld:
    """`dwd_sim.world.SimWorld`'s methods, each a call to the simulated robot's process.

    Real time: the truth is read off the caller's thread. A reader thread fetches it every
    `TRUTH_PERIOD_S` once it is first asked for, and `truth()` returns the latest (its
    `time_s` says which instant), so the loop never waits for the plant's lock or the
    socket; after a hand changed the world, the next `truth()` reads afresh. The true
    points of a module (`points(name)`, the recorder's 3D truth) are fetched by the same
    thread once asked for, every `POINTS_PERIOD_S`. Lock-step: each is a call, of this very
    instant.
    """

    CALLS = frozenset({"attached", "attach", "detach", "place_objects", "object_width",
                       "pull", "load_joint", "release", "slip_wire", "break_wire",
                       "repair_wire", "config", "as_built"})
    TRUTH_PERIOD_S = 0.01
    POINTS_PERIOD_S = 1.0 / 30.0

    def __init__(self, bus: SimClientBus) -> None:
        self._bus = bus
        self._latest: Any = None
        self._points: dict[str, Any] = {}  # real time: the latest true points per module
        self._changes = 0  # hands that changed the world: a truth read before one is stale
        self._reader: threading.Thread | None = None

    def __getattr__(self, name: str) -> Any:
        if name not in self.CALLS:
            raise AttributeError(name)

        def call(*args: Any) -> Any:
            self._changes += 1
            self._latest = None
            self._points = {}
            return self._bus._call("world", name, *args)
        return call

    def points(self, module: str) -> Any:
        """True 3×n points of `module` (`SimWorld.points`); real time: the reader's latest."""
        bus = self._bus
        if bus.answers_at_once:
            return bus._call("world", "points", module)
        self._start_reader()
        latest = self._points.get(module)
        if latest is None:
            latest = self._points[module] = bus._call("world", "points", module)
        return latest

    def _start_reader(self) -> None:
        if self._reader is None:
            self._reader = threading.Thread(target=self._read, name="dwd-sim-truth",
                                            daemon=True)
            self._reader.start()

    def truth(self) -> Any:
        """The simulator's ground truth (`dwd_sim.truth_types.Truth`)."""
        bus = self._bus
        if bus.answers_at_once:
            return bus._call("world", "truth")
        self._start_reader()
        latest = self._latest
        if latest is None:
            latest = self._latest = bus._call("world", "truth")
        return latest

    def _read(self) -> None:
        bus = self._bus
        points_due = 0.0
        while not bus._is_shutdown and bus.gone is None:
            changes = self._changes
            try:
                truth = bus._call("world", "truth")
            except Exception:  # the robot went away or the bus closed: the loop will say so
                return
            points = {}
            if self._points and time.monotonic() >= points_due:
                points_due = time.monotonic() + self.POINTS_PERIOD_S
                for m in list(self._points):
                    try:
                        points[m] = bus._call("world", "points", m)
                    except can.CanError:
                        return
                    except Exception:  # detached meanwhile: the next ask says so itself
                        self._points.pop(m, None)
            if changes == self._changes:
                self._latest = truth
                self._points.update(points)
            time.sleep(self.TRUTH_PERIOD_S)


class RemoteUnit:
    """The fault hooks of `sim_unit.SimUnit`, as calls: `motors[id].faults.x = v` etc."""

    def __init__(self, bus: SimClientBus) -> None:
        self._bus = bus
        self._motors: dict[int, RemoteMotor] = {}

    @property
    def tick_s(self) -> float:
        return self._bus.tick_s

    @property
    def motors(self) -> dict[int, RemoteMotor]:
        if not self._motors:
            for cid in self._bus._call("server", "info")["motor_ids"]:
                self._motors[cid] = RemoteMotor(self._bus, cid)
        return self._motors

    def power_cycle(self, can_ids: Any = None) -> None:
        self._bus._call("unit", "power_cycle", None if can_ids is None else list(can_ids))

    def advance(self, dt_s: float) -> None:
        self._bus._call("unit", "advance", dt_s)

    def run_for(self, duration_s: float) -> None:
        self._bus._call("unit", "run_for", duration_s)


class RemoteMotor:
    def __init__(self, bus: SimClientBus, can_id: int) -> None:
        self._bus, self.can_id = bus, can_id
        self.faults = RemoteFaults(bus, can_id)

    @property
    def mode(self) -> Any:
        return self._bus._call("motor", "mode", self.can_id)

    def law_terms(self) -> Any:
        return self._bus._call("motor", "law_terms", self.can_id)


class RemoteFaults:
    """Setting an attribute sets the motor's fault hook; a method call calls it."""

    def __init__(self, bus: SimClientBus, can_id: int) -> None:
        object.__setattr__(self, "_target", (bus, can_id))

    def __setattr__(self, key: str, value: Any) -> None:
        bus, cid = self._target
        bus._call("motor", "set_fault", cid, key, value)

    def __getattr__(self, name: str) -> Any:
        bus, cid = object.__getattribute__(self, "_target")
        return lambda *args: bus._call("motor", "fault_call", cid, name, *args)
