"""From a module's declared response to what its generated `step` runs with at one period.

A description declares per master a bandwidth (closed-loop natural frequency),
a damping ratio and an integral time; the step turns them into torques with
the module's inertia at q̂ (Kp = M ω², Kd = 2ζω M, Ki = M ω²/T_i), so the
loop's response does not depend on the module, the pose or the rate — as
long as the rate can carry it. One tick of delay costs phase ω·dt, so the
bandwidth is capped to `rate / min_ticks_per_cycle`: a loop at 50 Hz runs
softer than one at 500 Hz instead of going unstable. `runtime.control.stability`
checks the result.

The motors add damping of their own in CONTROL (`motor_kd_nm_s_rad`, the
RS00's MIT Kd about the planned wire speed, evaluated by the motor at its own
rate): it damps the rotors ringing on the elastic wires where the host, a
tick late, cannot, and in master coordinates adds `Kd/r² GᵀG` to the
response's damping. It does not depend on the rate either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from runtime.core.errors import ConfigError, StaleModuleError
from runtime.model.params import BodyParams
from runtime.model.wiring import Wiring

MAX_MOTOR_KD = 5.0  # N m s/rad: the smallest MIT Kd range of the RobStride models (RS00)


@dataclass(frozen=True, slots=True)
class LoopGains:
    """The response one module's step runs with at one control period."""

    period_s: float
    wanted_hz: np.ndarray  # per master, before the cap: the declared (or retuned) bandwidth
    bandwidth_hz: np.ndarray  # per master, after the cap
    zeta: np.ndarray
    ki_per_s: np.ndarray  # 1/T_i, 0: no integral action
    capped: np.ndarray  # per master: the period lowered the declared bandwidth
    min_ticks_per_cycle: float  # the cap: bandwidth ≤ rate / this
    motor_kd_nm_s_rad: float = 0.0  # each motor's own damping about the planned wire speed

    @property
    def omega_n(self) -> np.ndarray:
        return 2 * np.pi * self.bandwidth_hz

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.period_s


def loop_gains(body: BodyParams, period_s: float, bandwidth_hz: np.ndarray | None = None,
               damping_ratio: np.ndarray | None = None,
               integral_time_s: np.ndarray | None = None,
               min_ticks_per_cycle: float | None = None,
               motor_kd_nm_s_rad: float | None = None) -> LoopGains:
    """The declared response (or the one given) at `period_s`, bandwidth capped by the rate."""
    if not (isinstance(period_s, int | float) and math.isfinite(period_s) and period_s > 0):
        raise ConfigError(f"control period must be a positive number of seconds, got "
                          f"{period_s!r}")
    c = body.control
    nq = len(body.masters)
    wanted = _per_master(c.bandwidth_hz if bandwidth_hz is None else bandwidth_hz, nq,
                         "bandwidth_hz")
    zeta = _per_master(c.damping_ratio if damping_ratio is None else damping_ratio, nq,
                       "damping_ratio")
    t_i = _per_master(c.integral_time_s if integral_time_s is None else integral_time_s, nq,
                      "integral_time_s")
    ticks = c.min_ticks_per_cycle if min_ticks_per_cycle is None else float(min_ticks_per_cycle)
    if not ticks >= 2.0:
        raise ConfigError(f"min_ticks_per_cycle must be ≥ 2 (Nyquist), got {ticks}")
    kd = c.motor_kd_nm_s_rad if motor_kd_nm_s_rad is None else float(motor_kd_nm_s_rad)
    if not 0.0 <= kd <= MAX_MOTOR_KD:
        raise ConfigError(f"motor_kd_nm_s_rad must be in [0, {MAX_MOTOR_KD:g}] N m s/rad (the "
                          f"RobStride motors' MIT Kd range), got {kd}")
    cap = 1.0 / (period_s * ticks)
    used = np.minimum(wanted, cap)
    return LoopGains(float(period_s), _frozen(wanted), _frozen(used), _frozen(zeta),
                     _frozen(1.0 / t_i), _frozen(wanted > cap), ticks, kd)


def constant_inputs(body: BodyParams, wiring: Wiring, gains: LoopGains) -> dict[str, object]:
    """Every input of `step` that stays fixed while the module runs at these gains."""
    c = body.control
    nw = len(body.wires)
    stretch = c.wire_stretch
    if wiring.rotor_inertia_kg_m2 is None:
        raise StaleModuleError("the motor-unit manifest has no rotor_inertia_kg_m2 (the "
                               "control step needs the rotors' inertia); run `make generate`")
    return {
        "omega_n": gains.omega_n,
        "zeta": gains.zeta,
        "ki": gains.ki_per_s,
        "i_limit": c.i_limit,
        "lam": c.lam,
        "q_lo": body.q_lo,
        "q_hi": body.q_hi,
        "tol": c.estimator_tol,
        "f_min": wiring.f_min_n,
        "f_max": wiring.f_max_n,
        "radius": wiring.radius_m,
        "sign": wiring.sign,
        "rotor_inertia": wiring.rotor_inertia_kg_m2,
        "compliance": np.zeros(nw) if stretch is None else np.full(
            nw, 1.0 / stretch.axial_stiffness_n),
        "l_extra": np.zeros(nw) if stretch is None else np.full(nw, stretch.extra_length_m),
        "growth": c.radius_growth_m_per_rad,
        "kd_motor": gains.motor_kd_nm_s_rad,
    }


def _per_master(value: np.ndarray | float, nq: int, what: str) -> np.ndarray:
    out = np.broadcast_to(np.asarray(value, dtype=float), (nq,)).copy()
    if not np.all(out > 0):
        raise ConfigError(f"{what} must be > 0 for every master, got {out.tolist()}")
    return out


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.flags.writeable = False
    return a
