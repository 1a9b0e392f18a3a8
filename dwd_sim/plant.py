"""The hook between simulated motor firmware and whatever the motors drive.

The firmware decides *which* torque law each motor runs (its MIT command, its
limits, its mode and faults); a plant runs that law on the shaft's own state
at its own fixed rate and turns the torque into motion. The host's period only
decides how long a law holds before the next command replaces it: a real
RS00 closes its loops internally at kHz rates, whatever the bus does, so a
50 Hz host must not turn the motor's velocity loop into a 50 Hz one.

`MitLaw` is that law for every motor, `t = t0 − kp·θ − kd·ω` clamped to
`±limit` and, while driving along the motion, to the torque-speed line
`peak·(1 − |ω|/no_load)`, with θ the plant's shaft angle (the firmware folds
its position set-point and zero offset into `t0`). `SimpleLoad` evaluates it
every sub-step; the MuJoCo plant hands it to MuJoCo as the rotor actuator, so
it is evaluated every physics step with its damping integrated implicitly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True, slots=True)
class MitLaw:
    """The torque law of every motor until the next command (one entry per motor, in order).

    Plain tuples of floats: the unit builds one per host tick and a plant
    compares it with the last one, which for four motors beats numpy's overhead.
    """

    t0_nm: tuple[float, ...]      # constant part: t_ff + kp·(p_set + zero offset) + kd·v_set
    kp_nm_rad: tuple[float, ...]
    kd_nm_s_rad: tuple[float, ...]
    limit_nm: tuple[float, ...]   # |t| ≤ limit (0 for a motor that is not running)
    peak_nm: tuple[float, ...]    # the torque-speed line: peak at standstill ...
    no_load_rad_s: tuple[float, ...]  # ... falling to zero at the no-load speed

    @classmethod
    def torques(cls, torque_nm: Sequence[float], peak_nm: float = 14.0,
                no_load_rad_s: float = 33.0) -> MitLaw:
        """Pure torque commands (Kp = Kd = 0), for tests and benchmarks that bypass the firmware."""
        t = tuple(float(x) for x in torque_nm)
        n = len(t)
        return cls(t, (0.0,) * n, (0.0,) * n, (peak_nm,) * n, (peak_nm,) * n,
                   (no_load_rad_s,) * n)

    def torque(self, angle_rad: np.ndarray, velocity_rad_s: np.ndarray) -> np.ndarray:
        """The torque each motor applies at this shaft state (the firmware's own formula)."""
        return np.array([mit_torque(*terms, a, v) for *terms, a, v in zip(
            self.t0_nm, self.kp_nm_rad, self.kd_nm_s_rad, self.limit_nm, self.peak_nm,
            self.no_load_rad_s, np.asarray(angle_rad, float).tolist(),
            np.asarray(velocity_rad_s, float).tolist(), strict=True)])


def mit_torque(t0: float, kp: float, kd: float, limit: float, peak: float, no_load: float,
               angle_rad: float, velocity_rad_s: float) -> float:
    """`MitLaw.torque` for one motor in plain floats (the firmware's reply, `SimpleLoad`)."""
    t = t0 - kp * angle_rad - kd * velocity_rad_s
    t = -limit if t < -limit else limit if t > limit else t
    if t * velocity_rad_s > 0.0:
        cap = peak * max(0.0, 1.0 - abs(velocity_rad_s) / no_load)
        t = min(t, cap) if t > 0.0 else max(t, -cap)
    return t


@runtime_checkable
class MotorPlant(Protocol):
    """What the motors drive. Arrays are indexed like the unit's `motor_ids`."""

    def motor_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Shaft angle (rad, multi-turn, never wrapped) and velocity (rad/s) of every motor.

        Return copies: the firmware keeps them across `advance`.
        """
        ...

    def apply_law(self, law: MitLaw) -> None:
        """The torque law to run, at the plant's own rate, during the next `advance`."""
        ...

    def advance(self, dt_s: float) -> None:
        """Integrate the plant by `dt_s` seconds of simulated time."""
        ...


# Optional: a plant that models heat may also define
#     def motor_temperature_c(self) -> np.ndarray: ...   # winding temperature per motor, °C
# and the firmware then reports (and faults on) it instead of its own thermal model;
# a plant may also carry `velocity_noise_rad_s` (its sim config's), which the unit then uses.


#: Makes a plant for the given CAN ids; the generator is the unit's seeded stream for the
#: plant (initial state, noise), so the same seed gives the same run.
PlantFactory = Callable[[tuple[int, ...], np.random.Generator], MotorPlant]

_PLANTS: dict[str, PlantFactory] = {}


def register_plant(channel: str, factory: PlantFactory | None) -> None:
    """Make every in-process SimBus opened on `channel` drive the plant `factory` builds
    (None: forget it). `SimBus(plant_factory=...)` overrides it for one bus. The registry
    lives here, beside the hook, so the plants and the bus both import it and not each other.
    """
    if factory is None:
        _PLANTS.pop(channel, None)
    else:
        _PLANTS[channel] = factory


def registered_plant(channel: str) -> PlantFactory | None:
    """The factory registered for `channel`, if any."""
    return _PLANTS.get(channel)
