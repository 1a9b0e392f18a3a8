"""The simulated motor-unit, and the `dwd-sim-inproc` python-can interface that runs it in
the caller's process (`dwd sim serve` runs the same `SimUnit` in a process of its own,
behind the `dwd-sim` interface: `dwd_sim.server`, `dwd_sim.client`).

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

Clocks:
- "lockstep": simulated time moves only with the traffic. Each request is
  answered at once; the plant advances by `tick_s` as soon as every enabled
  motor (every motor, if none is enabled) has had a type-1 command since the
  last advance, so one driver tick is one simulated tick. A frame delayed
  (`reply_delay_s`) is delivered once simulated time has reached it. Nothing
  can arrive while the caller waits, so `recv` never blocks. The same seed
  gives the same frames, bit for bit.

  The one-tick delay: a reply leaves when its request arrives, before the
  plant advances, so it reports the shaft before that command has acted (and
  the torque the command makes from then on). What a command does shows in
  the reply to the next tick's command, exactly as on hardware, where the
  reply leaves within microseconds and the motion takes the period to happen.
  A controller that reads a tick's replies and then commands sees the state
  one period old plus `motor.feedback_latency_s`.

The motors' own loops do not run at the host's rate: each advance hands the
plant every motor's MIT law (`plant.MitLaw`), which the plant evaluates at its
own fixed rate (the MuJoCo plant: every physics step). The host's period only
decides how much simulated time passes between a command and the next read.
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
from collections.abc import Callable, Iterable
from typing import Any

import can
import numpy as np

from dwd_sim.client import AdapterFaults
from dwd_sim.firmware import NO_LOAD_SPEED_RAD_S, Outgoing, SimMotor
from dwd_sim.plant import MitLaw, MotorPlant, PlantFactory, registered_plant
from dwd_sim.simple_load import SimpleLoadParams
from dwd_sim.world import SimWorld
from runtime.motors import protocol as p

log = logging.getLogger(__name__)

CLOCKS = ("lockstep", "realtime")
_OPERATION_CONTROL = int(p.CommType.OPERATION_CONTROL)
THERMAL_READ_S = 0.01  # how often the unit takes a heat-modelling plant's winding temperatures
def plant_factory_named(plant: str | None, sim_config: Any, generated: str,
                        channel: str = "motor_unit") -> PlantFactory | None:
    """The plant factory a bus asked for by name (None: the unit's default, SimpleLoad)."""
    if plant is None:
        return registered_plant(channel)
    if plant == "simple":
        return SimpleLoadParams().factory()
    if plant == "mujoco":
        from dwd_sim.mujoco_plant import plant_factory  # mujoco only when asked for

        return plant_factory(config=sim_config, generated=generated)
    raise ValueError(f"dwd-sim plant must be 'mujoco' or 'simple', got {plant!r}")


class SimUnit:
    """The simulated motor-unit: one `SimMotor` per CAN id, one plant, one simulated clock.

    Thread-safe: every entry point takes `lock`. Frames the motors send go to
    `emit(delay_s, frame)`, which the bus (or the threaded server) schedules.
    """

    def __init__(
        self,
        motor_ids: Iterable[int] = (1, 2, 3, 4),
        *,
        host_id: int = 0xFD,
        model: str = "RS00",
        seed: int = 0,
        tick_s: float = 0.002,
        plant_factory: PlantFactory | None = None,
        lockstep: bool = True,
        velocity_noise_rad_s: float | None = None,
        emit: Callable[[float, p.Frame], None] | None = None,
    ) -> None:
        self.motor_ids = tuple(int(i) for i in motor_ids)
        if not self.motor_ids or len(set(self.motor_ids)) != len(self.motor_ids):
            raise ValueError(f"motor_ids must be distinct CAN ids, got {self.motor_ids}")
        if not tick_s > 0.0:
            raise ValueError(f"tick_s must be positive, got {tick_s}")
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
        motor_seeds = np.random.SeedSequence(int(streams[0].integers(2**32)))
        factory = plant_factory or SimpleLoadParams().factory()
        self.plant: MotorPlant = factory(self.motor_ids, streams[1])
        if velocity_noise_rad_s is None:  # the plant's sim config decides, else 2 mrad/s
            velocity_noise_rad_s = float(getattr(self.plant, "velocity_noise_rad_s", 0.002))
        self.motors: dict[int, SimMotor] = {
            cid: SimMotor(
                cid,
                np.random.default_rng(s),
                host_id=host_id,
                model=model,
                velocity_noise_rad_s=velocity_noise_rad_s,
            )
            for cid, s in zip(self.motor_ids, motor_seeds.spawn(len(self.motor_ids)), strict=True)
        }
        self.tick_s = tick_s
        self.lockstep = lockstep
        self.time_s = 0.0
        self.ticks = 0
        self.lock = threading.RLock()  # the firmware: motors, their frames, the clock
        self.plant_lock = threading.RLock()  # the plant (taken inside `lock`, never around it)
        self._emit = emit or (lambda delay_s, frame: None)
        self._ordered = tuple(self.motors[c] for c in self.motor_ids)
        self._temperatures: Callable[[], np.ndarray] | None = getattr(
            self.plant, "motor_temperature_c", None
        )
        self._thermal_read_s = 0.0
        self._peak = tuple(m.ranges.torque_nm for m in self._ordered)
        self._no_load = (NO_LOAD_SPEED_RAD_S,) * len(self._ordered)
        self._observe(self._read(0.0))
        for m in self._ordered:
            m.power_up()

    def power_cycle(self, can_ids: Iterable[int] | None = None) -> None:
        """Switch motors off and on (all by default): they boot with single-turn mechPos."""
        with self.lock:
            for cid in self.motor_ids if can_ids is None else can_ids:
                self.motors[cid].power_cycle()

    def receive(self, frame: p.Frame) -> None:
        """A frame arrives from the host; frames for other ids go unanswered."""
        with self.lock:
            motor = self.motors.get(frame.arbitration_id & 0xFF)
            if motor is None:
                return
            out = motor.handle(frame, self.time_s)
            if out:
                self._send(out)
            if (
                self.lockstep
                and (frame.arbitration_id >> 24) & 0x1F == _OPERATION_CONTROL
                and self._batch_complete()
            ):
                self._advance(self.tick_s)

    def _batch_complete(self) -> bool:
        """Every enabled motor (every motor, if none is enabled) was commanded since the advance."""
        any_enabled = False
        for m in self._ordered:
            if m.mode is p.MotorMode.RUN:
                if not m.commanded:
                    return False
                any_enabled = True
        return any_enabled or all(m.commanded for m in self._ordered)

    def advance(self, dt_s: float) -> None:
        """Let `dt_s` of simulated time pass (the real-time clock calls this every tick).

        The plant moves under `plant_lock` only, so the firmware (under `lock`) answers
        frames meanwhile from the shaft's last reading, as a motor does while its load moves;
        a hand rebuilding the plant (attach, detach) holds `plant_lock` alone, too.
        """
        with self.lock:
            law = self._law()
        with self.plant_lock:
            reading = self._move(law, dt_s)
        with self.lock:
            self._moved(dt_s, reading)

    def run_for(self, duration_s: float) -> None:
        """Let time pass in whole ticks with no commands, e.g. to let canTimeout fire."""
        for _ in range(max(1, round(duration_s / self.tick_s))):
            self.advance(self.tick_s)

    def _advance(self, dt_s: float) -> None:
        """Lock-step: the same, with `lock` held throughout (called from `receive`)."""
        law = self._law()
        with self.plant_lock:
            reading = self._move(law, dt_s)
        self._moved(dt_s, reading)

    def _law(self) -> MitLaw:
        t0, kp, kd, limit = zip(*(m.law_terms() for m in self._ordered), strict=True)
        return MitLaw(t0, kp, kd, limit, self._peak, self._no_load)

    def _move(self, law: MitLaw, dt_s: float) -> tuple:
        self.plant.apply_law(law)
        self.plant.advance(dt_s)
        return self._read(self.time_s + dt_s)

    def _moved(self, dt_s: float, reading: tuple) -> None:
        self.time_s += dt_s
        self.ticks += 1
        self._observe(reading)
        for m in self._ordered:
            m.commanded = False
            if not m.external_thermal:
                m.output_torque_nm()  # the firmware's own heat model needs the torque
            self._send(m.step(dt_s, self.time_s))

    def _read(self, time_s: float) -> tuple:
        """What the motors sense of the plant now (call under `plant_lock`)."""
        angles, velocities = self.plant.motor_state()
        temperatures = None
        # the plant models heat: it overrides the firmware's (its time constant is minutes,
        # so reading it every THERMAL_READ_S of simulated time is plenty)
        if self._temperatures is not None and time_s >= self._thermal_read_s:
            self._thermal_read_s = time_s + THERMAL_READ_S
            temperatures = self._temperatures().tolist()
        return angles.tolist(), velocities.tolist(), temperatures

    def _observe(self, reading: tuple) -> None:
        angles, velocities, temperatures = reading
        for m, a, v in zip(self._ordered, angles, velocities, strict=True):
            m.observe(a, v)
        if temperatures is not None:
            for m, t in zip(self._ordered, temperatures, strict=True):
                m.thermal_c = t
                m.external_thermal = True

    def _send(self, out: list[Outgoing]) -> None:
        for delay_s, frame in out:
            self._emit(delay_s, frame)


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
        generated: str = "generated",
        velocity_noise_rad_s: float | None = None,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"dwd-sim clock must be one of {CLOCKS}, got {clock!r}")
        if plant_factory is None:
            plant_factory = plant_factory_named(plant, sim_config, generated, str(channel))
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
