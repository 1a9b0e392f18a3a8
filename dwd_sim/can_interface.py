"""The `dwd-sim-inproc` python-can interface: the simulated motor-unit in the caller's process.

`dwd sim serve` runs the same `sim_unit.SimUnit` in a process of its own, behind the
`dwd-sim` interface (`dwd_sim.server`, `dwd_sim.client`).

`can.Bus(interface="dwd-sim-inproc", channel="motor_unit", clock="lockstep", seed=0,
tick_s=0.002, motor_ids=(1, 2, 3, 4), host_id=253)` opens a `SimBus`; the
runtime finds it through the `can.interface` entry point and cannot tell it
from an adapter. `bus.unit` is the `SimUnit` behind it, for tests and the
simulator (fault hooks: `bus.unit.motors[can_id].faults`).

The plant behind it: `plant_factory=` (one bus), else `plant="mujoco"` (the
MuJoCo plant, built from `generated=` with `sim_config=`), else a factory
registered for the channel, else `plant="simple"` (`SimpleLoad`). With the
MuJoCo plant, `bus.world` (`dwd_sim.world.SimWorld`) is what the operator's
hands do in the simulated world: attach and detach modules, place objects,
read the ground truth.

Clocks (what each means for the unit: `dwd_sim.sim_unit`):
- "lockstep": each request is answered at once inside `send`, and a frame
  delayed (`reply_delay_s`) is delivered once simulated time has reached it.
  Nothing can arrive while the caller waits, so `recv` never blocks. The same
  seed gives the same frames, bit for bit.
- "realtime": a thread advances the plant every `tick_s` of wall-clock time;
  replies leave after their delay in wall-clock time and `recv` blocks as on
  hardware.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import can

from dwd_sim.client import AdapterFaults
from dwd_sim.plant import PlantFactory
from dwd_sim.sim_unit import CLOCKS, SimUnit, plant_factory_named
from dwd_sim.world import SimWorld
from runtime.motors import protocol as p

log = logging.getLogger(__name__)


class SimBus(can.BusABC):
    """python-can bus whose far end is a `SimUnit` (see the module docstring for the clocks).

    `bus.adapter_faults` and `bus.inject(msg)` (a frame such as an error frame, delivered
    before anything else) play what a real adapter reports.
    """

    def __init__(
        self,
        channel: str = "motor_unit",
        can_filters: can.typechecking.CanFilters | None = None,
        *,
        clock: str = "lockstep",
        seed: int = 0,
        tick_s: float = 0.002,
        motor_ids: Iterable[int] = (1, 2, 3, 4),
        host_id: int = 0xFD,
        model: str = "RS00",
        plant_factory: PlantFactory | None = None,
        plant: str | None = None,
        sim_config: Any = None,
        as_built: int | str | None = None,
        generated: str = "generated",
        velocity_noise_rad_s: float | None = None,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"dwd-sim clock must be one of {CLOCKS}, got {clock!r}")
        if plant_factory is None:
            plant_factory = plant_factory_named(plant, sim_config, generated, str(channel),
                                                as_built, seed)
        self.channel_name = str(channel)
        self.clock = clock
        #: real-time clock only: how far simulated time trails the wall clock now, and the
        #: wall-clock time given up so far when it fell more than 0.1 s behind
        self.realtime_lag_s = 0.0
        self.realtime_dropped_s = 0.0
        self._send_cpu_s = 0.0
        self.receive_own_messages = receive_own_messages
        self._lockstep = clock == "lockstep"
        self.answers_at_once = self._lockstep
        self._queue: list[tuple[float, int, p.Frame]] = []  # (due, order, frame)
        self._ready: deque[p.Frame] = deque()  # lock-step frames due at once: no heap needed
        self._injected: deque[can.Message] = deque()
        self.adapter_faults = AdapterFaults()
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self.unit = SimUnit(
            motor_ids,
            host_id=host_id,
            model=model,
            seed=seed,
            tick_s=tick_s,
            plant_factory=plant_factory,
            lockstep=self._lockstep,
            velocity_noise_rad_s=velocity_noise_rad_s,
            emit=self._schedule,
        )
        self.channel_info = f"dwd-sim {self.channel_name} ({clock}, seed {seed})"
        #: the operator's hands in the simulated world (None: a plant without modules)
        self.world = SimWorld(self.unit) if hasattr(self.unit.plant, "attach") else None
        super().__init__(channel, can_filters=can_filters, **kwargs)
        self._stop = threading.Event()
        self._pacer: threading.Thread | None = None
        if not self._lockstep:
            self._pacer = threading.Thread(target=self._pace, name="dwd-sim-clock", daemon=True)
            self._pacer.start()

    def _schedule(self, delay_s: float, frame: p.Frame) -> None:
        if self._lockstep:
            # a frame due now may skip the heap only if nothing is waiting in it: the ready
            # frames then precede every heap frame, and recv can serve them first in order
            if delay_s == 0.0 and not self._queue:
                self._ready.append(frame)
            else:
                due_s = self.unit.time_s + delay_s
                heapq.heappush(self._queue, (due_s, next(self._seq), frame))
            return
        due_s = time.monotonic() + delay_s
        with self._cond:
            heapq.heappush(self._queue, (due_s, next(self._seq), frame))
            self._cond.notify_all()

    def _message(self, frame: p.Frame) -> can.Message:
        return can.Message(
            timestamp=time.time(),
            arbitration_id=frame.arbitration_id,
            data=frame.data,
            channel=self.channel_name,
        )

    @property
    def sim_cpu_s(self) -> float:
        """CPU time the simulated robot spent on its callers' threads: the motors inside
        `send` (firmware and, in lock-step, the plant) and the world's truth readings. It is
        not the host's work, so a loop can leave it out of its own tick time."""
        return self._send_cpu_s + (self.world.cpu_s if self.world is not None else 0.0)

    def inject(self, msg: can.Message) -> None:
        """Deliver `msg` to the host before any other frame (receive filters apply)."""
        with self._cond:
            self._injected.append(msg)
            self._cond.notify_all()

    def _adapter_fault(self) -> None:
        error, self.adapter_faults.recv_error = self.adapter_faults.recv_error, None
        if error is not None:
            raise can.CanOperationError(error)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            raise can.CanOperationError("dwd-sim bus is shut down")
        faults = self.adapter_faults
        if faults.failed_sends > 0:
            faults.failed_sends -= 1
            raise can.CanOperationError(faults.send_error)
        if self.receive_own_messages:
            self._schedule(0.0, p.Frame(msg.arbitration_id, bytes(msg.data)))
        if msg.is_extended_id and not msg.is_remote_frame and not msg.is_error_frame:
            started = time.thread_time()
            self.unit.receive(p.Frame(msg.arbitration_id, bytes(msg.data)))
            self._send_cpu_s += time.thread_time() - started

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame due. In lock-step, a due frame or None at once: a lock-step bus
        belongs to one thread, nothing else can make a frame due while its caller waits
        (`answers_at_once` tells the driver so)."""
        self._adapter_fault()
        if self._lockstep:  # filtered here: python-can's recv(0) would stop at the first miss
            while True:
                if self._injected:
                    msg = self._injected.popleft()
                elif self._ready:
                    msg = self._message(self._ready.popleft())
                elif self._queue and self._queue[0][0] <= self.unit.time_s:
                    msg = self._message(heapq.heappop(self._queue)[2])
                else:
                    return None, True
                if self._matches_filters(msg):
                    return msg, True
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._is_shutdown:
                if self._injected:
                    return self._injected.popleft(), False
                now = time.monotonic()
                if self._queue and self._queue[0][0] <= now:
                    return self._message(heapq.heappop(self._queue)[2]), False
                wait = self._queue[0][0] - now if self._queue else None
                if deadline is not None:
                    left = deadline - now
                    if left <= 0.0:
                        break
                    wait = left if wait is None else min(wait, left)
                self._cond.wait(wait)
        return None, False

    def _pace(self) -> None:
        """The real-time clock: one `tick_s` advance per `tick_s` of wall-clock time."""
        tick_s = self.unit.tick_s
        next_s = time.monotonic() + tick_s
        while not self._stop.is_set():
            delay = next_s - time.monotonic()
            if delay > 0.0 and self._stop.wait(delay):
                break
            self.unit.advance(tick_s)
            next_s += tick_s
            behind = time.monotonic() - next_s
            self.realtime_lag_s = max(behind, 0.0)
            if behind > 0.1:
                self.realtime_dropped_s += behind
                log.warning("dwd-sim real-time clock fell %.3f s behind the wall clock "
                            "(%.3f s dropped so far); simulated time now lags", behind,
                            self.realtime_dropped_s)
                next_s = time.monotonic() + tick_s

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._pacer is not None and self._pacer is not threading.current_thread():
            self._pacer.join(timeout=1.0)
