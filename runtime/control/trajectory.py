"""Minimum-jerk moves of q_ref: a target is reached along a smooth path, never by a step.

A step of q_ref asks the PD law for a torque spike the wires cannot deliver
(the QP saturates, the integrator winds). The minimum-jerk profile
`s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` starts and ends at rest; its peak speed is
1.875·Δ/T, so the duration follows from the per-master speed limit.
"""

from __future__ import annotations

import numpy as np

PEAK_SPEED_FACTOR = 1.875  # max of ds/dτ for the minimum-jerk profile
MIN_DURATION_S = 0.05


class MinJerkMove:
    """q_ref(t), dq_ref(t) from `start` to `goal` over `duration_s`, written into buffers."""

    __slots__ = ("_delta", "duration_s", "goal", "start", "t0_s")

    def __init__(self, start: np.ndarray, goal: np.ndarray, t0_s: float, duration_s: float):
        self.start = np.array(start, dtype=float)
        self.goal = np.array(goal, dtype=float)
        self._delta = self.goal - self.start
        self.t0_s = t0_s
        self.duration_s = max(float(duration_s), MIN_DURATION_S)

    @classmethod
    def at_speed(cls, start: np.ndarray, goal: np.ndarray, t0_s: float,
                 max_speed: np.ndarray) -> MinJerkMove:
        """The shortest move whose peak speed stays within `max_speed` on every master."""
        delta = np.abs(np.asarray(goal, dtype=float) - np.asarray(start, dtype=float))
        duration = float(np.max(PEAK_SPEED_FACTOR * delta / np.maximum(max_speed, 1e-12)))
        return cls(start, goal, t0_s, duration)

    def done(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s

    def write(self, t_s: float, q_ref: np.ndarray, dq_ref: np.ndarray) -> None:
        """Set q_ref and dq_ref in place for time `t_s` (held at the goal after the end)."""
        tau = (t_s - self.t0_s) / self.duration_s
        if tau >= 1.0:
            q_ref[:] = self.goal
            dq_ref[:] = 0.0
            return
        tau = max(tau, 0.0)
        t2 = tau * tau
        s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
        ds = t2 * (30.0 - 60.0 * tau + 30.0 * t2) / self.duration_s
        np.multiply(self._delta, s, out=q_ref)
        q_ref += self.start
        np.multiply(self._delta, ds, out=dq_ref)
