"""The simulated motor-unit: its motors' firmware, one plant and one simulated clock.

Apart from the python-can interfaces that reach it (`can_interface.SimBus` in the
caller's process, `server.SimServer` in a process of its own, `threaded.ThreadedFirmware`
on a `virtual` channel): each decides how frames travel, this how the motors answer and
when the plant moves.

Clocks:
- "lockstep": simulated time moves only with the traffic. Each request is
  answered at once; the plant advances by `tick_s` as soon as every enabled
  motor (every motor, if none is enabled) has had a type-1 command since the
  last advance, so one driver tick is one simulated tick.

  The one-tick delay: a reply leaves when its request arrives, before the
  plant advances, so it reports the shaft before that command has acted (and
  the torque the command makes from then on). What a command does shows in
  the reply to the next tick's command, exactly as on hardware, where the
  reply leaves within microseconds and the motion takes the period to happen.
  A controller that reads a tick's replies and then commands sees the state
  one period old plus `motor.feedback_latency_s`.
- "realtime": the interface's own clock calls `advance(tick_s)` every `tick_s` of
  wall-clock time.

The motors' own loops do not run at the host's rate: each advance hands the
plant every motor's MIT law (`plant.MitLaw`), which the plant evaluates at its
own fixed rate (the MuJoCo plant: every physics step). The host's period only
decides how much simulated time passes between a command and the next read.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from dwd_sim.firmware import NO_LOAD_SPEED_RAD_S, Outgoing, SimMotor
from dwd_sim.plant import MitLaw, MotorPlant, PlantFactory, registered_plant
from dwd_sim.simple_load import SimpleLoadParams
from runtime.motors import protocol as p

CLOCKS = ("lockstep", "realtime")
_OPERATION_CONTROL = int(p.CommType.OPERATION_CONTROL)
THERMAL_READ_S = 0.01  # how often the unit takes a heat-modelling plant's winding temperatures


def plant_factory_named(plant: str | None, sim_config: Any, generated: str,
                        channel: str = "motor_unit", as_built: int | str | None = None,
                        seed: int | None = None) -> PlantFactory | None:
    """The plant factory a bus asked for by name (None: the unit's default, SimpleLoad)."""
    if plant is None:
        return registered_plant(channel)
    if plant == "simple":
        return SimpleLoadParams().factory()
    if plant == "mujoco":
        from dwd_sim.mujoco_plant import plant_factory  # mujoco only when asked for

        return plant_factory(config=sim_config, generated=generated, as_built=as_built,
                             run_seed=seed)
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
