"""Is a module's control loop stable at a control period? Refuse the rate if it is not.

First every pose the module must hold is tested (`runtime.control.rest_poses`): one it
cannot hold is refused with the physical reason, since no gain changes that.
Only then the loop is the cause, and "gains unstable" is said. The loop is the
one the runtime runs, linearised about rest at poses over the module's range
(the centre, the calibration pose, each master's ends, the corners it can
hold): the generated
`step` itself by central differences (estimator, velocity, inertia-scaled PID,
tension QP with the limits active there, integrator, the motors' own damping),
a plant with the generated link inertia, the rotors, the stiffness of
gravity, springs and the wire tensions and the joints' damping
(`runtime.control.loop_plants`), a zero-order hold, and one tick of delay: the torque
computed from tick k's reply goes out at tick k+1. The loop is stable when
every eigenvalue of the closed-loop map lies inside the unit circle.

Where the description gives its wires' EA (`control.estimator.wire_stretch`)
the plant's wires are springs and its rotors ring on them, the mode that
limits a wire drive's bandwidth; otherwise the wires are stiff and the rotors
ride in M(q). `evaluate` is any evaluator of the module's functions by name:
the generated library here, CasADi's on the build machine
(`python -m dwd_codegen check --rate HZ`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.control.gains import LoopGains, loop_gains
from runtime.control.loop_plants import RestPoint, elastic_plant, rigid_plant
from runtime.control.rest_poses import (
    Evaluate,
    Rest,
    diagnose,
    failing,
    required_poses,
    rest_at,
    rest_poses,
)
from runtime.core.errors import RefusedCommand
from runtime.model.module import CompiledModule
from runtime.model.params import BodyParams
from runtime.model.wiring import Wiring

DEFAULT_RATE_HZ = 500.0  # the loop's rate unless `--rate` says otherwise
MAX_RATE_HZ = 1000.0  # about what one 1 Mbit/s bus carries for four motors
STABLE_BELOW = 1.0 - 1e-9  # a spectral radius this close to 1 is not asymptotically stable
KD_CANDIDATES = (0.1, 0.2, 0.4, 0.8, 1.6, 3.2)  # N m s/rad a refusal tries (RS00: ≤ 5)


@dataclass(frozen=True)
class StabilityReport:
    """The worst pose of the closed loop at one period."""

    module: str
    rate_hz: float
    spectral_radius: float
    worst_q: np.ndarray
    bandwidth_hz: np.ndarray  # what the step runs with (after the rate's cap)
    poses: int  # rest poses checked
    unreachable: int  # corners the tension limits cannot hold (no rest there to be stable about)

    @property
    def stable(self) -> bool:
        return self.spectral_radius < STABLE_BELOW


def check_rate(module: CompiledModule, wiring: Wiring, period_s: float,
               gains: LoopGains | None = None) -> StabilityReport:
    """The loop of `module` at `period_s` (declared gains unless given); refused if unstable."""
    body = module.body
    assert body is not None, "ControlStep refuses a module without a body before this"
    return check_loop(generated_evaluator(module), module.name, body, wiring,
                      gains or loop_gains(body, period_s))


def check_loop(evaluate: Evaluate, name: str, body: BodyParams, wiring: Wiring,
               gains: LoopGains) -> StabilityReport:
    """Refused first where a rest pose cannot be held (no gain changes that), then if unstable."""
    bad = failing(evaluate, body, wiring, gains, required_poses(body))
    if bad:
        raise RefusedCommand(diagnose(evaluate, name, body, wiring, gains, bad))
    report = closed_loop(evaluate, name, body, wiring, gains)
    if not report.stable:
        raise RefusedCommand(refusal(evaluate, name, body, wiring, gains, report))
    return report


def closed_loop(evaluate: Evaluate, name: str, body: BodyParams, wiring: Wiring,
                gains: LoopGains) -> StabilityReport:
    worst, worst_q, checked, skipped = -1.0, body.calibration.q0, 0, 0
    for q in rest_poses(body):
        rest = rest_at(evaluate, body, wiring, gains, q)
        z = loop_matrix(evaluate, body, wiring, gains, rest) if rest.holds else None
        if z is None:
            skipped += 1
            continue
        checked += 1
        rho = float(np.max(np.abs(np.linalg.eigvals(z))))
        if not np.isfinite(rho):
            rho = np.inf
        if rho > worst:
            worst, worst_q = rho, q
    if not checked:  # nothing could be checked: that is no evidence of stability
        worst = np.inf
    return StabilityReport(name, gains.rate_hz, worst, worst_q, gains.bandwidth_hz, checked,
                           skipped)


def refusal(evaluate: Evaluate, name: str, body: BodyParams, wiring: Wiring, gains: LoopGains,
            report: StabilityReport) -> str:
    """One line: where it is unstable, and the lowest rate or highest bandwidth that is not."""
    def stable(g: LoopGains) -> bool:
        return closed_loop(evaluate, name, body, wiring, g).stable

    def at(period_s: float, bandwidth: np.ndarray, kd: float | None = None) -> LoopGains:
        return loop_gains(body, period_s, bandwidth, gains.zeta, _t_i(gains),
                          gains.min_ticks_per_cycle,
                          gains.motor_kd_nm_s_rad if kd is None else kd)

    rate = next((r for r in _rates_above(gains.rate_hz) if stable(at(1.0 / r, gains.wanted_hz))),
                None)
    lo, hi = 0.0, 1.0  # bisect the fraction of today's bandwidth that is still stable
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(at(gains.period_s, mid * gains.bandwidth_hz)) else (lo, mid)
    where = ", ".join(f"{v:.3g}" for v in report.worst_q)
    head = (f"{name}: gains unstable at {gains.rate_hz:g} Hz (|z| = "
            f"{report.spectral_radius:.4g} at q = [{where}])")
    options = []
    if rate is not None:
        options.append(f"use ≥ {rate:g} Hz")
    if lo > 0.0:  # 10 % inside the boundary, rounded down: a suggestion that holds
        bw = ", ".join(f"{_round_down(v):g}" for v in 0.9 * lo * gains.bandwidth_hz)
        options.append(f"lower the bandwidth to ≤ [{bw}] Hz (now "
                       f"[{', '.join(f'{v:.3g}' for v in gains.bandwidth_hz)}] Hz)")
    if body.control.wire_stretch is not None:  # the rotors ring on the wires: damp them
        kd = next((k for k in KD_CANDIDATES if k > gains.motor_kd_nm_s_rad
                   and stable(at(gains.period_s, gains.bandwidth_hz, k))), None)
        if kd is not None:
            options.append(f"raise the motors' own damping motor_kd_nm_s_rad to {kd:g} "
                           f"N m s/rad (now {gains.motor_kd_nm_s_rad:g})")
    if not options:
        return (f"{head}; no rate up to {MAX_RATE_HZ:g} Hz, no lower bandwidth and no "
                "motor_kd_nm_s_rad makes it stable: check damping_ratio and integral_time_s")
    return f"{head}; " + " or ".join(options)


def _round_down(x: float) -> float:
    """x to two significant digits, never up."""
    scale = 10.0 ** (np.floor(np.log10(x)) - 1)
    return float(np.floor(x / scale) * scale)


def _t_i(gains: LoopGains) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(gains.ki_per_s > 0, 1.0 / np.maximum(gains.ki_per_s, 1e-300), np.inf)


def _rates_above(rate_hz: float) -> list[float]:
    """Candidate rates, 10 % apart and rounded up to 5 Hz, to MAX_RATE_HZ."""
    out, r = [], rate_hz
    while r < MAX_RATE_HZ:
        r = min(MAX_RATE_HZ, max(r * 1.1, r + 5.0))
        out.append(float(np.ceil(r / 5.0) * 5.0))
    return out


def loop_matrix(evaluate: Evaluate, body: BodyParams, wiring: Wiring, gains: LoopGains,
                rest: Rest) -> np.ndarray:
    """The closed loop's map z_k → z_{k+1} about rest at q, z = [δx, δ∫, δT_k, δv_k, δT_{k−1}].

    δx is the plant's state (`runtime.control.loop_plants`): elastic wires where the
    description gives their EA (`control.estimator.wire_stretch`), stiff ones
    otherwise. `rest` is the step at rest at q (`runtime.control.rest_poses`), a pose the
    tension limits hold: where they do not, the loop is saturated, not linear.

    T_k is the motor torque applied over [t_k, t_{k+1}): computed at tick k−1.
    The angles sampled at t_k were measured under T_{k−1}: it stretches the wires
    (when the description models stretch) and is the step's `f_applied`.
    """
    nq, nw = len(body.masters), len(body.wires)
    r, sgn = wiring.radius_m, wiring.sign
    motor = 1.0 / (sgn * r)  # f = T / (sign·r); θ = −l / (sign·r)
    q, x, f = rest.q, rest.x, rest.f
    comp = np.asarray(x["compliance"], float)
    extra = np.asarray(x["l_extra"], float)

    def d_step(key: str, delta: float) -> list[np.ndarray]:
        """∂T_ref, ∂omega_ref and ∂integ_next by x[key], by central differences."""
        base = np.array(x[key], dtype=float)
        d = [np.zeros((nw, base.size)), np.zeros((nw, base.size)), np.zeros((nq, base.size))]
        for j in range(base.size):
            outs = []
            for sgn_j in (1.0, -1.0):
                pert = base.copy()
                pert[j] += sgn_j * delta
                out = evaluate("step", {**x, key: pert})
                outs.append([_vec(out[n]) for n in ("T_ref", "omega_ref", "integ_next")])
            for k in range(3):
                d[k][:, j] = (outs[0][k] - outs[1][k]) / (2 * delta)
        return d

    by_theta, by_omega = d_step("theta", 1e-4), d_step("omega", 1e-3)
    by_integ, by_f = d_step("integ", 1e-3), d_step("f_applied", 1e-2)
    kd = _vec(rest.out["kd_ref"])
    point = RestPoint(
        q, f, _mat(evaluate("G", {"q": q})["G"], nq), _vec(evaluate("H", {"q": q})["l"]),
        _stiffness(evaluate, q, f, body), _mat(evaluate("damping", {"q": q})["D"], nq), r, sgn,
        float(x["rotor_inertia"]), comp, extra, kd)
    m_links = _mat(evaluate("inertia", {"q": q, "rotor_inertia": 0.0, "radius": r})["M"], nq)
    stretch = body.control.wire_stretch
    if stretch is None:
        ad, bd, c_th, c_om, d_th = rigid_plant(point, m_links, gains.period_s)
    else:
        ad, bd, c_th, c_om, d_th = elastic_plant(point, m_links, gains.period_s,
                                                 stretch.axial_stiffness_n)
    # z = [δx, δ∫, δT_k, δv_k, δT_{k−1}]: the motor applies T_k + Kd·v_k (its damping about
    # the set-point v_k is in the plant); the angles of tick k were measured under T_{k−1}
    n = len(ad)
    ii, it = slice(n, n + nq), slice(n + nq, n + nq + nw)
    iv, ip = slice(n + nq + nw, n + nq + 2 * nw), slice(n + nq + 2 * nw, n + nq + 3 * nw)
    z = np.zeros((n + nq + 3 * nw,) * 2)
    z[:n, :n], z[:n, it], z[:n, iv] = ad, bd, bd @ np.diag(kd)
    for rows, k in ((it, 0), (iv, 1), (ii, 2)):
        z[rows, :n] = by_theta[k] @ c_th + by_omega[k] @ c_om
        z[rows, ii] = by_integ[k]
        z[rows, ip] = by_theta[k] @ d_th + by_f[k] @ np.diag(motor)
    z[ip, it] = np.eye(nw)
    return z


def _stiffness(evaluate: Evaluate, q: np.ndarray, f: np.ndarray, body: BodyParams) -> np.ndarray:
    """∂/∂q (Gᵀf + τ_gravity + τ_elastic) at fixed tensions: the plant's restoring stiffness."""
    nq = len(q)
    span = body.q_hi - body.q_lo

    def torque(qq: np.ndarray) -> np.ndarray:
        G = _mat(evaluate("G", {"q": qq})["G"], nq)
        return (G.T @ f + _vec(evaluate("tau_gravity", {"q": qq})["tau"])
                + _vec(evaluate("tau_elastic", {"q": qq})["tau"]))

    k = np.zeros((nq, nq))
    for j in range(nq):
        dq = np.zeros(nq)
        dq[j] = 1e-6 * span[j]
        k[:, j] = (torque(q + dq) - torque(q - dq)) / (2 * dq[j])
    return k


def generated_evaluator(module: CompiledModule) -> Evaluate:
    """Call the module's generated functions by name with inputs by name (own bindings)."""
    bindings: dict = {}

    def evaluate(name: str, inputs: dict) -> dict:
        b = bindings.get(name)
        if b is None:
            b = bindings[name] = module[name].bind()
        for key in b.input_names:
            b.input(key)[...] = inputs[key]
        b.call()
        return {key: b.output(key).copy() for key in b.output_names}

    return evaluate


def _vec(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=float).ravel()


def _mat(a: np.ndarray, cols: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, cols, order="F") if a.ndim == 1 else a
