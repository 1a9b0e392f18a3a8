"""What the fault reactions measure: wire tension from the motors' feedback, poses beyond limits.

Pure arithmetic over one tick's feedback and a module's control state; the
monitor (`runtime.robot.safety`) decides what a value means.

Tension. An RS00 reports the torque of its current (Kt·iq), which in torque
mode is what was commanded, so `torque / r` never shows a wire pulled harder
than the motor pulls back. The wire's tension shows in the rotor's motion: the
rotor (inertia J at the output shaft, `rotor_inertia_kg_m2`) obeys
`J·dω/dt = τ − sign·r·f`, so `f = sign·(τ − J·dω/dt)/r`. The torque that acted
between two replies is the one the earlier reply reported (a reply reports the
torque its command makes from then on), and dω/dt is the difference of the two
replies' velocities over the time between them. The gearbox's friction is in
τ's share too (a few newtons on the 16 mm pulley), well inside any margin.

A wire's tension the motor did not apply. The estimator stretches each wire by
the tension its motor applies now, but a wire keeps its old stretch until the
rotor (most of a gripper's inertia) has turned: for about 20 ms after a step
the lengths are off by the stretch between the two tensions (a gripper opened
from its top level: 1.5-2.7 mm on a 1 mm limit). And a wire gone slack (a load
pushed the module faster than its motor winds in) is snapped taut by the rotor's
momentum: 45-50 N for a few ticks under a 10 N command, 1.5 mm. `StepStretch`
keeps, over the last `tension_step_s`, the tensions applied and those the rotors'
motion shows (`TensionEstimate`: it under-reads a step by up to a third, the
reply's latency mixing two torques into one interval, so it does not replace
the applied ones), and the checks allow the stretch between the extremes of
those and the one applied now (docs/safety.md).

Limits. The estimator holds q̂ inside the joint ranges, so a pose no joint
can take (a wire that slipped, a turn count lost) shows as q̂ pinned at a
limit with wire lengths left unexplained. One Gauss-Newton step from q̂ on
the measured lengths says where the wires put the pose: beyond the limit by
more than a margin, the lengths are wrong.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from runtime.control.control_step import ControlStep
from runtime.motors.events import MotorFeedback

_PINNED = 1e-6  # q̂ within this share of a master's range of a limit sits on it


class TensionEstimate:
    """Per motor of the unit: the wire tension its last two replies imply (motor coordinates).

    `update` once per tick with the whole unit's feedback; `pull_n[i]` is
    (τ − J·dω/dt)/r in the motor's own direction (multiply by the wire's sign),
    NaN when either reply is missing.
    """

    def __init__(self, n_motors: int, radius_m: float, rotor_inertia_kg_m2: float | None
                 ) -> None:
        self.radius_m = radius_m
        self.inertia = rotor_inertia_kg_m2 or 0.0  # None: an old manifest, the torque share only
        self.pull_n = [math.nan] * n_motors  # plain floats: read a few at a time, every tick
        self._omega = [0.0] * n_motors
        self._torque = [0.0] * n_motors
        self._fresh = [False] * n_motors
        self._t_s: float | None = None

    def update(self, t_s: float, feedback: Sequence[MotorFeedback]) -> None:
        dt = None if self._t_s is None else t_s - self._t_s
        self._t_s = t_s
        j, r = self.inertia, self.radius_m
        for i, fb in enumerate(feedback):
            if fb.fresh and self._fresh[i] and dt is not None and dt > 0.0:
                accel = (fb.velocity_rad_s - self._omega[i]) / dt
                self.pull_n[i] = (self._torque[i] - j * accel) / r
            else:
                self.pull_n[i] = math.nan
            self._fresh[i] = fb.fresh
            if fb.fresh:
                self._omega[i], self._torque[i] = fb.velocity_rad_s, fb.torque_nm


class StepStretch:
    """One module's wire tensions over the last few ticks (applied, and shown by the rotors'
    motion), and the stretch they allow."""

    def __init__(self, n_wires: int, ticks: int) -> None:
        self._f = np.full((2 * max(1, ticks), n_wires), np.nan)
        self._k = 0

    def add(self, applied: np.ndarray, pulled: list[float]) -> None:
        """Once per tick the module stepped: the tensions its wires were measured under, and
        what the rotors' motion says they pulled (NaN: a reply missing)."""
        self._f[self._k] = applied
        self._f[self._k + 1] = pulled
        self._k = (self._k + 2) % len(self._f)

    def extremes(self, applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per wire, the least and the greatest tension over the window (and applied now)."""
        lo = np.fmin(np.nanmin(self._f, axis=0, initial=np.inf), applied)
        hi = np.fmax(np.nanmax(self._f, axis=0, initial=-np.inf), applied)
        return lo, hi

    def allowance_m(self, control: ControlStep) -> float:
        """How far the lengths at q̂ move between the tensions applied now and the window's
        extremes (the 2-norm, as the estimator's residual)."""
        q, applied = control.out.q_hat, control.step.input("f_applied")
        now = control.lengths(q, applied)
        return max(float(np.linalg.norm(control.lengths(q, f) - now))
                   for f in self.extremes(applied))


def beyond_limits(control: ControlStep, theta: np.ndarray,
                  steps: StepStretch | None = None) -> np.ndarray | None:
    """Per master, how far past its range (as a share of the range) the wires put the pose.

    None when q̂ sits on no limit (then it explains the lengths as well as any
    pose can). One Gauss-Newton step from q̂ on the measured lengths, with G by
    central differences of the module's own length function. With `steps`, the
    least of the reaches under the tensions applied now and the window's extremes
    (three times the work: the monitor asks only when the applied ones go past).
    """
    out = control.out
    lo, hi = control.q_lo, control.q_hi
    span = hi - lo
    q = out.q_hat
    pinned = (q - lo <= _PINNED * span) | (hi - q <= _PINNED * span)
    if not pinned.any():
        return None
    step = control.step
    applied = step.input("f_applied")
    turned = theta - step.input("theta0")
    l_meas = (-control.wiring.radius_m * control.wiring.sign * theta
              - 0.5 * float(step.input("growth")[0]) * turned * turned)
    tensions = [applied] if steps is None else [applied, *steps.extremes(applied)]
    return np.min([_past(control, q, l_meas, f, lo, hi, span) for f in tensions], axis=0)


def _past(control: ControlStep, q: np.ndarray, l_meas: np.ndarray, f: np.ndarray,
          lo: np.ndarray, hi: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Per master, the share of its range the Gauss-Newton step under tensions f lands past."""
    residual = l_meas - control.l0 - control.lengths(q, f)
    eps = 1e-6 * span
    G = np.empty((len(residual), len(q)))
    for k in range(len(q)):
        dq = np.zeros(len(q))
        dq[k] = eps[k]
        G[:, k] = (control.lengths(q + dq, f) - control.lengths(q - dq, f)) / (2 * eps[k])
    delta = np.linalg.lstsq(G, residual, rcond=None)[0]
    reach = q + delta
    past = np.maximum(lo - reach, reach - hi)
    return np.maximum(past, 0.0) / span
