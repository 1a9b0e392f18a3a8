"""The control method of the paper as CasADi functions: estimator, velocity, inertia, follower,
tension QP, integrator, and the fused `step` of one tick.

Conventions (motor coordinates are raw: what the RS00 reports):
- wire length from the motor: `l = −r · sign · θ` (sign: the motor's winding direction),
  less `g/2 · (θ − θ0)²` when the winding radius grows by g per radian (`measured_lengths`);
- calibration: `l0 = −r · sign · θ0 − L(q0)`, so `l − l0 = L(q)` at the calibration pose,
  L the wire lengths under the calibration tension (`loaded_lengths`; H(q) for stiff wires);
- joint torque from tensions: `τ = −Gᵀ f`; motor torque `T = sign · r · f`.
"""

from __future__ import annotations

import casadi as ca

from dwd_codegen.model import WireModel
from dwd_codegen.solvers import box_qp, box_qp_kkt_ok
from runtime.control.rest_poses import REST_OFFSET, UNMET_SHARE

MU0 = 1e-9        # initial Levenberg-Marquardt damping, relative to trace(GᵀG)/n
QP_FEAS_TOL = 1e-9  # N: how far a free candidate may overshoot a bound before it is refused
KKT_TOL = 1e-9
# Rounding of one evaluation of H(q), in ulp of its largest entry: a sum of a few segment
# norms, each a handful of flops. Cost differences below what it implies are noise.
COST_NOISE_ULPS = 16
EPS = 2.220446049250313e-16
# τ_ref unmet by more than this share, and more than the torque that moves the pose by
# REST_OFFSET against the loop's stiffness M·ω², counts as saturation: the rest test's bound
# (runtime/control/rest_poses.py), so a pose that passes it runs with its integral action
SAT_FRACTION = UNMET_SHARE
SAT_FLOOR = 1e-12


def loaded_lengths(model: WireModel) -> ca.Function:
    """What the motors measure, l − l0, with the wires stretched by `strain` = f/EA.

    A motor counts unstretched wire. Its wire spans the module's path H(q) plus
    `l_extra` outside it (relay to the pulley, Bowden cable); stretched by ε it
    needs (H + l_extra)/(1 + ε) of wire for that, so at a fixed pose more
    tension winds wire in: l − l0 = (H + l_extra)/(1 + ε) − l_extra, H(q) at ε = 0.
    """
    nw = model.lengths.numel()
    strain, extra = ca.SX.sym("strain", nw), ca.SX.sym("l_extra", nw)
    l_rel = (model.lengths + extra) / (1 + strain) - extra
    return ca.Function("loaded_lengths", [model.q, strain, extra], [l_rel],
                       ["q", "strain", "l_extra"], ["l"])


def inertia(model: WireModel) -> ca.Function:
    """M(q) in master coordinates: the links, plus every rotor as the wires drive it.

    A motor turns θ = −l/(r·sign), so its rotor (J at the output shaft) adds
    ½ J θ̇ᵀθ̇ = ½ q̇ᵀ (J/r²) GᵀG q̇ to the kinetic energy.
    """
    rotor, radius = ca.SX.sym("rotor_inertia"), ca.SX.sym("radius")
    G = model.jacobian
    m = model.inertia + rotor / radius ** 2 * (G.T @ G)
    return ca.Function("inertia", [model.q, rotor, radius], [ca.densify(m)],
                       ["q", "rotor_inertia", "radius"], ["M"])


def _slices(**sizes: int) -> dict[str, slice]:
    """Consecutive slices of one vector, by name, in the order given."""
    out, start = {}, 0
    for name, n in sizes.items():
        out[name] = slice(start, start + n)
        start += n
    return out


def estimator(model: WireModel, max_iter: int) -> ca.Function:
    """min ‖l − l0 − L(q̂)‖² s.t. q_lo ≤ q̂ ≤ q_hi, by box-constrained Levenberg-Marquardt.

    L(q) = (H(q) + l_extra)/(1 + strain) − l_extra (`loaded_lengths`; H with strain 0).
    Each iteration solves its box-constrained step exactly; the loop stops (the
    remaining iterations are skipped in C) once every |step| ≤ `tol` (per master).
    A step counts as descent unless it raises the cost by more than the rounding
    of evaluating it: near the optimum of a noisy measurement the true decrease of
    a Gauss-Newton step is far below that rounding, and refusing such steps on
    noise stalled the iteration short of `tol` and flagged a good estimate.
    """
    nq, nw = model.q.numel(), model.lengths.numel()
    h_fn = ca.Function("H_", [model.q], [model.lengths])
    hg_fn = ca.Function("HG_", [model.q], [model.lengths, model.jacobian])  # one kinematics pass
    # the iteration's state, one vector for `fold`: what changes, then the constants from y on
    at = _slices(q=nq, mu=1, done=1, iterations=1, cost=1, y=nw, scale=nw, lo=nq, hi=nq, tol=nq)
    ns = at["tol"].stop
    s = ca.SX.sym("s", ns)
    q, mu, iters, cost = s[at["q"]], s[at["mu"]], s[at["iterations"]], s[at["cost"]]
    y, scale_w = s[at["y"]], s[at["scale"]]
    lo, hi, tol = s[at["lo"]], s[at["hi"]], s[at["tol"]]
    h_q, G = hg_fn(q)
    h_q, G = scale_w * h_q, ca.diag(scale_w) @ G
    r = y - h_q
    JtJ = G.T @ G
    damp = ca.trace(JtJ) / nq + 1e-30
    d = box_qp(JtJ + mu * damp * ca.SX.eye(nq), -(G.T @ r), lo - q, hi - q, ca.SX(1e-15))
    q_try = ca.fmin(ca.fmax(q + d, lo), hi)
    r_try = y - scale_w * h_fn(q_try)
    cost_try = ca.dot(r_try, r_try)
    delta = COST_NOISE_ULPS * EPS * ca.norm_inf(h_q)  # rounding of one H evaluation
    noise = 2 * (2 * ca.sqrt(nw * cost) * delta + nw * delta ** 2)
    accept = cost_try <= cost + noise
    # a short step means stationarity only while the damping is negligible (d ≈ Gauss-Newton);
    # after rejected steps a heavily damped d is short without q̂ being optimal
    done = ca.logic_and(ca.mmax(ca.fabs(d) - tol) <= 0, mu <= 1e-3)
    s_next = ca.vertcat(
        ca.if_else(accept, q_try, q),
        ca.if_else(accept, ca.fmax(mu / 3, 1e-15), ca.fmin(mu * 8, 1e8)),
        done, iters + 1, ca.if_else(accept, cost_try, cost), s[at["y"].start:])
    iterate = ca.Function("est_iter", [s], [ca.cse(s_next)])
    skip = ca.Function("est_skip", [s], [s])
    switch = ca.Function.conditional("est_switch", [iterate], skip)
    S = ca.MX.sym("S", ns)
    loop = ca.Function("est_loop", [S], [switch(S[at["done"]], S)]).fold(max_iter)

    l, l0, q_prev = ca.MX.sym("l", nw), ca.MX.sym("l0", nw), ca.MX.sym("q_prev", nq)
    q_lo, q_hi, tol_in = ca.MX.sym("q_lo", nq), ca.MX.sym("q_hi", nq), ca.MX.sym("tol", nq)
    strain, extra = ca.MX.sym("strain", nw), ca.MX.sym("l_extra", nw)
    q0 = ca.fmin(ca.fmax(q_prev, q_lo), q_hi)
    y_in = l - l0 + strain / (1 + strain) * extra
    r0 = y_in - h_fn(q0) / (1 + strain)
    start = {"q": q0, "mu": MU0, "done": 0, "iterations": 0, "cost": ca.dot(r0, r0), "y": y_in,
             "scale": 1 / (1 + strain), "lo": q_lo, "hi": q_hi, "tol": tol_in}
    assert list(start) == list(at)
    s_end = loop(ca.vertcat(*start.values()))
    return ca.Function(
        "estimator", [l, l0, q_prev, q_lo, q_hi, tol_in, strain, extra],
        [s_end[at["q"]], ca.sqrt(s_end[at["cost"]]), s_end[at["iterations"]], s_end[at["done"]]],
        ["l", "l0", "q_prev", "q_lo", "q_hi", "tol", "strain", "l_extra"],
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
    """τ_ref = M(q̂)(ω²e + 2ζω ė) + ∫ + τ_gravity(q̂) + τ_elastic(q̂), and the integrator's step.

    The paper's PID with its gains taken from the module's inertia M (links and
    rotors, at q̂): Kp = M ω², Kd = 2ζω M, Ki = M ω²/T_i (`ki` = 1/T_i). With
    exact compensation every master then follows q̈ = ω²e + 2ζω ė + …: the
    declared response, the same on every module and pose. The integrator holds
    Ki∫e in torque units; `integ_step` is this tick's increment, which
    `integrator` adds unless the torque goes unmet. τ_elastic(q̂) is the paper's
    K_elastic q̂ for springs and bands whose rest is not at zero.
    """
    nq = model.q.numel()
    sym = {n: ca.SX.sym(n, nq) for n in ("q_ref", "dq_ref", "dq_hat", "integ", "omega_n", "zeta",
                                         "ki")}
    M, dt = ca.SX.sym("M", nq, nq), ca.SX.sym("dt")
    w = sym["omega_n"]
    e = sym["q_ref"] - model.q
    tau = (M @ (w * w * e + 2 * sym["zeta"] * w * (sym["dq_ref"] - sym["dq_hat"])) + sym["integ"]
           + model.tau_gravity + model.tau_elastic)
    step = dt * (M @ (sym["ki"] * w * w * e))
    inputs = {"q_hat": model.q, "q_ref": sym["q_ref"], "dq_ref": sym["dq_ref"],
              "dq_hat": sym["dq_hat"], "integ": sym["integ"], "M": M, "omega_n": w,
              "zeta": sym["zeta"], "ki": sym["ki"], "dt": dt}
    return ca.Function("follower", list(inputs.values()), [tau, step], list(inputs),
                       ["tau_ref", "integ_step"])


def integrator(model: WireModel) -> ca.Function:
    """Conditional integration: add the step unless it would wind up a torque that goes unmet.

    A master's integrator holds while the QP leaves more than SAT_FRACTION of its
    τ_ref, and more than `unmet_floor`, unmet (tension limits) in the direction the
    step would push, and in tension mode (`hold`); it is clamped to ±i_limit either way.
    """
    nq = model.q.numel()
    integ, step, tau, unmet, limit, floor = (ca.SX.sym(n, nq) for n in (
        "integ", "integ_step", "tau_ref", "tau_unmet", "i_limit", "unmet_floor"))
    hold = ca.SX.sym("hold")
    saturated = ca.logic_and(ca.fabs(unmet) > SAT_FRACTION * ca.fabs(tau) + floor + SAT_FLOOR,
                             unmet * step > 0)
    held = ca.logic_or(hold, saturated)
    nxt = ca.fmin(ca.fmax(integ + ca.if_else(held, 0, step), -limit), limit)
    return ca.Function("integrator", [integ, step, tau, unmet, limit, hold, floor], [nxt, held],
                       ["integ", "integ_step", "tau_ref", "tau_unmet", "i_limit", "hold",
                        "unmet_floor"], ["integ_next", "held"])


def motor_damping(model: WireModel) -> ca.Function:
    """The motors' own damping in CONTROL: the RS00's MIT law t = Kd·(v_set − v) + t_ff.

    v_set is the motor speed that moves the module along the plan and back onto
    it: the wire speed L̇ = G(q̂) q̇_set/(1 + ε) of q̇_set = q̇_ref + ω/(2ζ)·e,
    wound at l̇ = −(r·sign + g·(θ − θ0))·θ̇ (`wind`). The motor, at its own
    rate, damps the deviation from that motion (above all the rotors ringing
    on the elastic wires), not the motion itself. In master coordinates its
    damping is D = Kd/r² GᵀG (/(1 + ε)), so the loop becomes
    M ë + (2ζωM + D) ė + (ω²M + ω/(2ζ)·D) e = 0: with D = 0 the declared
    response; however large D, its slow pole stays at about ω/(2ζ) instead of
    creeping to ω²M/D (the correction term's purpose). In tension mode the
    motor applies the tension alone (Kd 0).
    """
    nq, nw = model.q.numel(), model.lengths.numel()
    G = ca.SX.sym("G", nw, nq)
    dq_ref, e = ca.SX.sym("dq_ref", nq), ca.SX.sym("e", nq)
    w, zeta = ca.SX.sym("omega_n", nq), ca.SX.sym("zeta", nq)
    strain, wind = ca.SX.sym("strain", nw), ca.SX.sym("wind", nw)
    kd, mode = ca.SX.sym("kd_motor"), ca.SX.sym("tension_mode")
    dl = (G @ (dq_ref + w / (2 * zeta) * e)) / (1 + strain)
    omega = ca.if_else(mode, ca.SX.zeros(nw), -dl / wind)
    kd_out = ca.if_else(mode, ca.SX.zeros(nw), kd * ca.SX.ones(nw))
    names = ["G", "dq_ref", "e", "omega_n", "zeta", "strain", "wind", "kd_motor", "tension_mode"]
    return ca.Function("motor_damping", [G, dq_ref, e, w, zeta, strain, wind, kd, mode],
                       [omega, kd_out], names, ["omega_ref", "kd_ref"])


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


STEP_INPUTS = ("theta", "omega", "l0", "theta0", "q_prev", "q_ref", "dq_ref", "integ",
               "f_applied", "f_sent", "dt", "omega_n", "zeta", "ki", "i_limit", "lam", "q_lo",
               "q_hi", "tol", "f_min", "f_max", "radius", "sign", "rotor_inertia", "compliance",
               "l_extra", "growth", "tension_mode", "f_cmd", "kd_motor")
# step_feedback copies these outputs into next tick's inputs, in C
# f_ref goes out at the next tick and acts until the one after: the angles a tick reads were
# measured under the tension sent the tick before, computed two ticks back
FEEDBACK = {"q_hat": "q_prev", "integ_next": "integ", "f_applied_next": "f_applied",
            "f_ref": "f_sent"}
STEP_OUTPUTS = ("T_ref", "q_hat", "dq_hat", "f_ref", "tau_ref", "integ_next", "residual",
                "converged", "iterations", "tau_unmet", "qp_ok", "integ_held", "f_applied_next",
                "omega_ref", "kd_ref")


def step_sizes(nq: int, nw: int) -> dict[str, int]:
    """Length of every input of `step`: per master, per wire or one."""
    per_wire = {"theta", "omega", "l0", "theta0", "f_applied", "f_sent", "f_min", "f_max", "sign",
                "compliance", "l_extra", "f_cmd"}
    one = {"dt", "radius", "rotor_inertia", "growth", "tension_mode", "kd_motor"}
    return {n: nw if n in per_wire else 1 if n in one else nq for n in STEP_INPUTS}


Sym = ca.SX | ca.MX


def measured_lengths(theta: Sym, omega: Sym, theta0: Sym, radius: Sym, sign: Sym,
                     growth: Sym) -> tuple[Sym, Sym, Sym]:
    """l and dl/dt from the motor angles, with the winding radius growing as wire winds on.

    The pulley winds x = r·φ + g·φ²/2 since calibration (φ = sign·(θ − θ0)), so
    l = −r·sign·θ − g/2·(θ − θ0)² and dl/dt = −(r·sign + g·(θ − θ0))·ω; with
    g = 0 the paper's l = −r θ. Also the winding rate `wind` = −dl/dθ per wire.
    Works on SX and MX alike.
    """
    turned = theta - theta0
    l = -radius * sign * theta - 0.5 * growth * turned * turned
    wind = radius * sign + growth * turned
    return l, -wind * omega, wind


def step(model: WireModel, fns: dict[str, ca.Function], offsets: list[float]) -> ca.Function:
    """One tick: motor angles → q̂ → dq̂ → τ_ref → f_ref → motor torques, fused for one C call.

    In tension mode (end-effectors) the commanded tension `f_cmd`, clamped to the
    limits, replaces the QP's answer; the estimator still reports the opening.
    The wire strain the estimator models is `compliance` (1/EA, 0: inextensible)
    times `f_applied`, the tension acting while the angles were measured: the one
    sent at the previous tick (`f_sent`), computed the tick before that.
    `omega_ref` and `kd_ref` complete each motor's MIT command (`motor_damping`).
    """
    nq, nw = model.q.numel(), model.lengths.numel()
    sizes = step_sizes(nq, nw)
    x = {n: ca.MX.sym(n, sizes[n]) for n in STEP_INPUTS}
    l, dl, wind = measured_lengths(x["theta"], x["omega"], x["theta0"], x["radius"], x["sign"],
                                   x["growth"])
    strain = x["compliance"] * x["f_applied"]
    est = fns["estimator"](l=l, l0=x["l0"], q_prev=x["q_prev"], q_lo=x["q_lo"], q_hi=x["q_hi"],
                           tol=x["tol"], strain=strain, l_extra=x["l_extra"])
    post = _after_estimate(model, fns, sizes, offsets)
    measured = {"q_hat": est["q_hat"], "dl": dl, "strain": strain, "wind": wind}
    after = post(**{n: measured[n] if n in measured else x[n] for n in POST_INPUTS})
    out = {**after, "q_hat": est["q_hat"], "residual": est["residual"],
           "converged": est["converged"], "iterations": est["iterations"],
           "f_applied_next": x["f_sent"]}
    assert set(out) == set(STEP_OUTPUTS)
    return ca.Function("step", [x[n] for n in STEP_INPUTS], [out[n] for n in STEP_OUTPUTS],
                       list(STEP_INPUTS), list(STEP_OUTPUTS))


POST_INPUTS = ("q_hat", "dl", "strain", "wind", "q_ref", "dq_ref", "integ", "dt", "omega_n",
               "zeta", "ki", "i_limit", "lam", "f_min", "f_max", "radius", "sign",
               "rotor_inertia", "tension_mode", "f_cmd", "kd_motor")


def _after_estimate(model: WireModel, fns: dict[str, ca.Function],
                    sizes: dict[str, int], offsets: list[float]) -> ca.Function:
    """Velocity, inertia, follower, QP, integrator, torques and motor damping as one SX function.

    The same functions the tests check one by one, inlined and with common
    subexpressions merged, so G(q̂), M(q̂), τ_gravity and τ_elastic cost one pass.
    """
    sizes = {**sizes, "dl": sizes["theta"], "strain": sizes["theta"], "wind": sizes["theta"]}
    x = {n: ca.SX.sym(n, sizes[n]) for n in POST_INPUTS[1:]}
    q = model.q
    r, sign, mode = x["radius"], x["sign"], x["tension_mode"]
    G = model.jacobian
    dq_hat = fns["velocity"](G=ca.diag(1 / (1 + x["strain"])) @ G, dl=x["dl"])["dq_hat"]
    M = fns["inertia"](q=q, rotor_inertia=x["rotor_inertia"], radius=r)["M"]
    follow = fns["follower"](q_hat=q, q_ref=x["q_ref"], dq_ref=x["dq_ref"], dq_hat=dq_hat,
                             integ=x["integ"], M=M, omega_n=x["omega_n"], zeta=x["zeta"],
                             ki=x["ki"], dt=x["dt"])
    tau_ref = follow["tau_ref"]
    qp = fns["tension_qp"](G=G, tau_ref=tau_ref, lam=x["lam"], f_min=x["f_min"],
                           f_max=x["f_max"])
    f_cmd = ca.fmin(ca.fmax(x["f_cmd"], x["f_min"]), x["f_max"])
    f_ref = ca.if_else(mode, f_cmd, qp["f_ref"])
    unmet = tau_ref + G.T @ f_ref
    floor = ca.DM(offsets) * ca.diag(M) * x["omega_n"] ** 2  # the rest test's floor
    integ = fns["integrator"](integ=x["integ"], integ_step=follow["integ_step"],
                              tau_ref=tau_ref, tau_unmet=unmet, i_limit=x["i_limit"], hold=mode,
                              unmet_floor=floor)
    damping = fns["motor_damping"](G=G, dq_ref=x["dq_ref"], e=x["q_ref"] - q,
                                   omega_n=x["omega_n"], zeta=x["zeta"], strain=x["strain"],
                                   wind=x["wind"], kd_motor=x["kd_motor"], tension_mode=mode)
    outputs = {"T_ref": sign * r * f_ref, "dq_hat": dq_hat, "f_ref": f_ref, "tau_ref": tau_ref,
               "integ_next": integ["integ_next"], "tau_unmet": unmet,
               "qp_ok": ca.if_else(mode, 1, qp["qp_ok"]), "integ_held": integ["held"],
               "omega_ref": damping["omega_ref"], "kd_ref": damping["kd_ref"]}
    return ca.Function("step_post", [q] + [x[n] for n in POST_INPUTS[1:]],
                       [ca.cse(o) for o in outputs.values()], list(POST_INPUTS), list(outputs))


def control_functions(model: WireModel, max_iter: int,
                      joint_types: tuple[str, ...]) -> list[ca.Function]:
    """`joint_types`: each master's (revolute | prismatic), for the integrator's floor."""
    fns = {f.name(): f for f in (loaded_lengths(model), inertia(model),
                                 estimator(model, max_iter), velocity(model), follower(model),
                                 tension_qp(model), integrator(model), motor_damping(model))}
    return [*fns.values(), step(model, fns, [REST_OFFSET[t] for t in joint_types])]
