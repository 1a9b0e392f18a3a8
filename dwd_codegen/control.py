"""The control method of the paper as CasADi functions: estimator, velocity, follower, tension QP,
and the fused `step` of one tick.

Conventions (motor coordinates are raw: what the RS00 reports):
- wire length from the motor: `l = −r · sign · θ` (sign: the motor's winding direction);
- calibration: `l0 = −r · sign · θ0 − H(q0)`, so `l − l0 = H(q)` at the calibration pose;
- joint torque from tensions: `τ = −Gᵀ f`; motor torque `T = sign · r · f`.
"""

from __future__ import annotations

import casadi as ca

from dwd_codegen.model import WireModel
from dwd_codegen.solvers import box_qp, box_qp_kkt_ok

MU0 = 1e-9        # initial Levenberg-Marquardt damping, relative to trace(GᵀG)/n
QP_FEAS_TOL = 1e-9  # N: how far a free candidate may overshoot a bound before it is refused
KKT_TOL = 1e-9


def estimator(model: WireModel, max_iter: int) -> ca.Function:
    """min ‖l − l0 − H(q̂)‖² s.t. q_lo ≤ q̂ ≤ q_hi, by box-constrained Levenberg-Marquardt.

    Each iteration solves its box-constrained step exactly; the loop stops (the
    remaining iterations are skipped in C) once a step is shorter than `tol`.
    """
    nq, nw = model.q.numel(), model.lengths.numel()
    h_fn = ca.Function("H_", [model.q], [model.lengths])
    hg_fn = ca.Function("HG_", [model.q], [model.lengths, model.jacobian])  # one kinematics pass
    # state: q, mu, done, iterations, cost, then the constant y = l − l0, lo, hi, tol
    ns = nq + 4 + nw + 2 * nq + 1
    s = ca.SX.sym("s", ns)
    q, mu, iters, cost = s[:nq], s[nq], s[nq + 2], s[nq + 3]
    off = nq + 4
    y, lo, hi, tol = s[off:off + nw], s[off + nw:off + nw + nq], \
        s[off + nw + nq:off + nw + 2 * nq], s[ns - 1]
    h_q, G = hg_fn(q)
    r = y - h_q
    JtJ = G.T @ G
    scale = ca.trace(JtJ) / nq + 1e-30
    d = box_qp(JtJ + mu * scale * ca.SX.eye(nq), -(G.T @ r), lo - q, hi - q,
               ca.SX(1e-15))
    q_try = ca.fmin(ca.fmax(q + d, lo), hi)
    r_try = y - h_fn(q_try)
    cost_try = ca.dot(r_try, r_try)
    accept = cost_try <= cost * (1 + 1e-12) + 1e-300  # rounding-level ties count as descent
    # a short step means stationarity only while the damping is negligible (d ≈ Gauss-Newton);
    # after rejected steps a heavily damped d is short without q̂ being optimal
    done = ca.logic_and(ca.norm_inf(d) <= tol, mu <= 1e-3)
    s_next = ca.vertcat(
        ca.if_else(accept, q_try, q),
        ca.if_else(accept, ca.fmax(mu / 3, 1e-15), ca.fmin(mu * 8, 1e8)),
        done, iters + 1, ca.if_else(accept, cost_try, cost), s[off:])
    iterate = ca.Function("est_iter", [s], [ca.cse(s_next)])
    skip = ca.Function("est_skip", [s], [s])
    switch = ca.Function.conditional("est_switch", [iterate], skip)
    S = ca.MX.sym("S", ns)
    loop = ca.Function("est_loop", [S], [switch(S[nq + 1], S)]).fold(max_iter)

    l, l0, q_prev = ca.MX.sym("l", nw), ca.MX.sym("l0", nw), ca.MX.sym("q_prev", nq)
    q_lo, q_hi, tol_in = ca.MX.sym("q_lo", nq), ca.MX.sym("q_hi", nq), ca.MX.sym("tol")
    q0 = ca.fmin(ca.fmax(q_prev, q_lo), q_hi)
    y_in = l - l0
    r0 = y_in - h_fn(q0)
    s0 = ca.vertcat(q0, MU0, 0, 0, ca.dot(r0, r0), y_in, q_lo, q_hi, tol_in)
    s_end = loop(s0)
    return ca.Function(
        "estimator", [l, l0, q_prev, q_lo, q_hi, tol_in],
        [s_end[:nq], ca.sqrt(s_end[nq + 3]), s_end[nq + 2], s_end[nq + 1]],
        ["l", "l0", "q_prev", "q_lo", "q_hi", "tol"],
        ["q_hat", "residual", "iterations", "converged"])


def velocity(model: WireModel) -> ca.Function:
    """dq̂ = argmin ‖G dq − dl‖² (lightly regularised where G loses rank).

    Takes G rather than q̂: the step computes G(q̂) once for this and the QP.
    """
    nq, nw = model.q.numel(), model.lengths.numel()
    dl = ca.SX.sym("dl", nw)
    G = ca.SX.sym("G", nw, nq)
    JtJ = G.T @ G
    reg = 1e-12 * (ca.trace(JtJ) / nq + 1e-30)
    dq = ca.solve(JtJ + reg * ca.SX.eye(nq), G.T @ dl)
    return ca.Function("velocity", [G, dl], [dq], ["G", "dl"], ["dq_hat"])


def follower(model: WireModel) -> ca.Function:
    """τ_ref = Kp e + Kd ė + Ki∫e + τ_gravity(q̂) + τ_elastic(q̂), with a clamped integrator.

    The integrator holds Ki∫e in torque units and is clamped to ±i_limit
    (anti-windup); τ_elastic(q̂) is the paper's K_elastic q̂ for springs and bands
    whose rest is not at zero.
    """
    nq = model.q.numel()
    sym = {n: ca.SX.sym(n, nq) for n in ("q_ref", "dq_ref", "dq_hat", "integ", "kp", "kd", "ki",
                                         "i_limit")}
    dt = ca.SX.sym("dt")
    hold = ca.SX.sym("hold")  # 1: freeze the integrator (tension mode, saturation)
    e = sym["q_ref"] - model.q
    integ = sym["integ"] + ca.if_else(hold, 0, 1) * sym["ki"] * e * dt
    integ = ca.fmin(ca.fmax(integ, -sym["i_limit"]), sym["i_limit"])
    tau = (sym["kp"] * e + sym["kd"] * (sym["dq_ref"] - sym["dq_hat"]) + integ
           + model.tau_gravity + model.tau_elastic)
    names = ["q_hat", "q_ref", "dq_ref", "dq_hat", "integ", "kp", "kd", "ki", "i_limit", "dt",
             "hold"]
    inputs = [model.q] + [sym[n] for n in names[1:9]] + [dt, hold]
    return ca.Function("follower", inputs, [tau, integ], names, ["tau_ref", "integ_next"])


def tension_qp(model: WireModel) -> ca.Function:
    """min ‖f‖² + (τ_ref + Gᵀf)ᵀ Λ (τ_ref + Gᵀf) s.t. f_min ≤ f ≤ f_max, solved exactly."""
    nq, nw = model.q.numel(), model.lengths.numel()
    G = ca.SX.sym("G", nw, nq)
    tau = ca.SX.sym("tau_ref", nq)
    lam = ca.SX.sym("lam", nq)
    f_min, f_max = ca.SX.sym("f_min", nw), ca.SX.sym("f_max", nw)
    GL = G @ ca.diag(lam)
    P = 2 * (ca.SX.eye(nw) + GL @ G.T)
    c = 2 * (GL @ tau)
    f = box_qp(P, c, f_min, f_max, ca.SX(QP_FEAS_TOL))
    ok = box_qp_kkt_ok(P, c, f_min, f_max, f, ca.SX(KKT_TOL))
    return ca.Function("tension_qp", [G, tau, lam, f_min, f_max],
                       [f, tau + G.T @ f, ok],
                       ["G", "tau_ref", "lam", "f_min", "f_max"],
                       ["f_ref", "tau_unmet", "qp_ok"])


STEP_INPUTS = ("theta", "omega", "l0", "q_prev", "q_ref", "dq_ref", "integ", "dt",
               "kp", "kd", "ki", "i_limit", "lam", "q_lo", "q_hi", "tol", "f_min", "f_max",
               "radius", "sign", "tension_mode", "f_cmd")
FEEDBACK = {"q_hat": "q_prev", "integ_next": "integ"}  # step_feedback copies these in C
STEP_OUTPUTS = ("T_ref", "q_hat", "dq_hat", "f_ref", "tau_ref", "integ_next", "residual",
                "converged", "iterations", "tau_unmet", "qp_ok")


def step(model: WireModel, est: ca.Function, vel: ca.Function, fol: ca.Function,
         qp: ca.Function) -> ca.Function:
    """One tick: motor angles → q̂ → dq̂ → τ_ref → f_ref → motor torques, fused for one C call.

    In tension mode (end-effectors) the commanded tension `f_cmd`, clamped to the
    limits, replaces the QP's answer; the estimator still reports the opening.
    """
    nq, nw = model.q.numel(), model.lengths.numel()
    sizes = {"theta": nw, "omega": nw, "l0": nw, "q_prev": nq, "q_ref": nq, "dq_ref": nq,
             "integ": nq, "dt": 1, "kp": nq, "kd": nq, "ki": nq, "i_limit": nq, "lam": nq,
             "q_lo": nq, "q_hi": nq, "tol": 1, "f_min": nw, "f_max": nw, "radius": 1,
             "sign": nw, "tension_mode": 1, "f_cmd": nw}
    x = {n: ca.MX.sym(n, sizes[n]) for n in STEP_INPUTS}
    q_hat, residual, iterations, converged = est(
        -x["radius"] * x["sign"] * x["theta"], x["l0"], x["q_prev"], x["q_lo"], x["q_hi"],
        x["tol"])
    post = _after_estimate(model, vel, fol, qp, sizes)
    post_in = [q_hat] + [x[n] for n in POST_INPUTS[1:]]
    T_ref, dq_hat, f_ref, tau_ref, integ, tau_unmet, qp_ok = post(*post_in)
    outputs = [T_ref, q_hat, dq_hat, f_ref, tau_ref, integ, residual, converged, iterations,
               tau_unmet, qp_ok]
    return ca.Function("step", [x[n] for n in STEP_INPUTS], outputs, list(STEP_INPUTS),
                       list(STEP_OUTPUTS))


POST_INPUTS = ("q_hat", "omega", "q_ref", "dq_ref", "integ", "dt", "kp", "kd", "ki", "i_limit",
               "lam", "f_min", "f_max", "radius", "sign", "tension_mode", "f_cmd")


def _after_estimate(model: WireModel, vel: ca.Function, fol: ca.Function, qp: ca.Function,
                    sizes: dict[str, int]) -> ca.Function:
    """Velocity, follower, QP and motor torques as one SX function sharing one kinematics pass.

    The same functions the tests check one by one, inlined and with common
    subexpressions merged, so G(q̂), τ_gravity and τ_elastic cost one pass.
    """
    x = {n: ca.SX.sym(n, sizes.get(n, model.q.numel())) for n in POST_INPUTS[1:]}
    q = model.q
    r, sign, mode = x["radius"], x["sign"], x["tension_mode"]
    G = model.jacobian
    dq_hat = vel(G, -r * sign * x["omega"])
    tau_ref, integ = fol(q, x["q_ref"], x["dq_ref"], dq_hat, x["integ"], x["kp"], x["kd"],
                         x["ki"], x["i_limit"], x["dt"], mode)
    f_qp, _, qp_ok = qp(G, tau_ref, x["lam"], x["f_min"], x["f_max"])
    f_cmd = ca.fmin(ca.fmax(x["f_cmd"], x["f_min"]), x["f_max"])
    f_ref = ca.if_else(mode, f_cmd, f_qp)
    outputs = [sign * r * f_ref, dq_hat, f_ref, tau_ref, integ, tau_ref + G.T @ f_ref,
               ca.if_else(mode, 1, qp_ok)]
    return ca.Function("step_post", [q] + [x[n] for n in POST_INPUTS[1:]],
                       [ca.cse(o) for o in outputs])


def control_functions(model: WireModel, max_iter: int) -> list[ca.Function]:
    est, vel, fol, qp = estimator(model, max_iter), velocity(model), follower(model), \
        tension_qp(model)
    return [est, vel, fol, qp, step(model, est, vel, fol, qp)]
