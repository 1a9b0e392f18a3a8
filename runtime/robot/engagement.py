"""ATTACH: turn each of a module's motors slowly until its convex-concave feature engages.

The paper's ATTACH state turns the motor-side features by low-gain velocity
control (Kp = 0, Kd > 0, a velocity set-point in the winding direction) while
the operator pushes the module on. A free motor turns at nearly the set
speed; when its feature catches the pulley, the path's wire is wound taut and
the low-gain loop stalls: the speed drops and the measured torque rises to
about Kd·v_set. That stall, held for `stall_s`, is the engagement. From then
on the motor holds a low tension (never keeps winding) until the operator
calibrates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.motors.events import ATTACH_KD_NM_S_RAD, MotorCommand


@dataclass(frozen=True, slots=True)
class AttachSettings:
    speed_rad_s: float = 0.5  # motor speed while feeling for the feature (paper: ~10 s, 6 paths)
    kd_nm_s_rad: float = ATTACH_KD_NM_S_RAD  # stall torque Kd·v = 0.1 N m, ≈ 6 N on the wire
    stall_fraction: float = 0.3  # engaged: slower than this fraction of the set speed ...
    stall_s: float = 0.1  # ... for this long
    ignore_s: float = 0.3  # spin-up: no decision in the first moments
    timeout_s: float = 30.0


class Attaching:
    """Per-motor engagement of one module's paths, and the commands that feel for them."""

    def __init__(self, motor_names: tuple[str, ...], sign: np.ndarray, radius_m: float,
                 hold_n: np.ndarray, t0_s: float, settings: AttachSettings) -> None:
        self.names = motor_names
        self.settings = settings
        self.t0_s = t0_s
        self.engaged_at: list[float | None] = [None] * len(motor_names)
        self._slow_since: list[float | None] = [None] * len(motor_names)
        v, kd = settings.speed_rad_s, settings.kd_nm_s_rad
        self._turn = [MotorCommand(0.0, float(s) * v, kd) for s in sign]
        self._hold = [MotorCommand(float(s * radius_m * f)) for s, f in
                      zip(sign, hold_n, strict=True)]
        self._sign = sign

    @property
    def all_engaged(self) -> bool:
        return all(t is not None for t in self.engaged_at)

    def waiting(self) -> list[str]:
        return [n for n, t in zip(self.names, self.engaged_at, strict=True) if t is None]

    def timed_out(self, t_s: float) -> bool:
        return not self.all_engaged and t_s - self.t0_s > self.settings.timeout_s

    def update(self, t_s: float, omega: np.ndarray) -> list[int]:
        """Feed this tick's motor speeds; returns the indices that engaged just now."""
        s = self.settings
        if t_s - self.t0_s < s.ignore_s:
            return []
        caught = []
        for i, w in enumerate(omega):
            if self.engaged_at[i] is not None:
                continue
            if self._sign[i] * w < s.stall_fraction * s.speed_rad_s:
                since = self._slow_since[i]
                if since is None:
                    self._slow_since[i] = t_s
                elif t_s - since >= s.stall_s:
                    self.engaged_at[i] = t_s - self.t0_s
                    caught.append(i)
            else:
                self._slow_since[i] = None
        return caught

    def command(self, i: int) -> MotorCommand:
        return self._hold[i] if self.engaged_at[i] is not None else self._turn[i]
