"""The fused generated `step` against the same tick composed from the symbolic functions."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tests.conftest import BODY_MODULES, ee_slot_for


@pytest.fixture(scope="module")
def loaded(compiled):
    return compiled["motor_unit"], compiled


def control_step(loaded, name, period_s=0.002):
    from runtime.control.control_step import ControlStep
    from runtime.model.wiring import resolve_wiring

    mu, mods = loaded
    module = mods[name]
    return ControlStep(module, resolve_wiring(mu.unit, module.body, ee_slot_for(mods, name)),
                       period_s=period_s)


def composed_tick(sym, x, offsets):
    """The tick written out in Python from the symbolic CasADi functions.

    `offsets`: per master the pose offset of the integrator's floor (REST_OFFSET)."""
    r, sign, g = x["radius"], x["sign"], x["growth"]
    turned = x["theta"] - x["theta0"]
    l = -r * sign * x["theta"] - 0.5 * g * turned ** 2
    dl = -(r * sign + g * turned) * x["omega"]
    strain = x["compliance"] * x["f_applied"]
    q_hat, residual, iterations, converged = sym["estimator"](
        l, x["l0"], x["q_prev"], x["q_lo"], x["q_hi"], x["tol"], strain, x["l_extra"])
    G = np.array(sym["G"](q_hat))
    dq_hat = sym["velocity"](np.diag(1 / (1 + strain)) @ G, dl)
    M = sym["inertia"](q_hat, x["rotor_inertia"], r)
    tau, step = sym["follower"](q_hat, x["q_ref"], x["dq_ref"], dq_hat, x["integ"], M,
                                x["omega_n"], x["zeta"], x["ki"], x["dt"])
    f_qp, _, ok = sym["tension_qp"](G, tau, x["lam"], x["f_min"], x["f_max"])
    f_cmd = np.clip(x["f_cmd"], x["f_min"], x["f_max"])
    f = f_cmd if x["tension_mode"] else np.array(f_qp).ravel()
    unmet = np.array(tau).ravel() + G.T @ f
    floor = offsets * np.diag(np.array(M)) * np.asarray(x["omega_n"]) ** 2  # the rest floor
    integ, held = sym["integrator"](x["integ"], step, tau, unmet, x["i_limit"],
                                    x["tension_mode"], floor)
    # the motor's set-point: the wire speed of q̇_ref + ω/(2ζ)·e, wound at r·sign + g·(θ − θ0)
    dq_set = x["dq_ref"] + x["omega_n"] / (2 * x["zeta"]) * (x["q_ref"] - np.array(q_hat).ravel())
    omega_ref = -(G @ dq_set) / (1 + strain) / (r * sign + g * turned)
    kd_ref = np.full(len(f), float(x["kd_motor"][0]))
    if x["tension_mode"]:
        omega_ref, kd_ref = np.zeros(len(f)), np.zeros(len(f))
    return {"T_ref": sign * r * f, "q_hat": q_hat, "dq_hat": dq_hat, "f_ref": f,
            "tau_ref": tau, "integ_next": integ, "residual": residual, "converged": converged,
            "iterations": iterations, "tau_unmet": unmet, "qp_ok": 1.0 if x["tension_mode"]
            else ok, "integ_held": held, "f_applied_next": x["f_sent"], "omega_ref": omega_ref,
            "kd_ref": kd_ref}


@pytest.mark.parametrize("name", BODY_MODULES)
def test_step_matches_the_composed_symbolic_tick(name, loaded, specs):
    from dwd_codegen.functions import module_functions
    from dwd_codegen.model import build
    from runtime.control.rest_poses import REST_OFFSET

    sym = {f.name(): f for f in module_functions(specs[name], build(specs[name]))}
    offsets = np.array([REST_OFFSET[m.type] for m in specs[name].masters])
    step = control_step(loaded, name)
    fn = step.module["step"]
    params = step.step  # what ControlStep wrote into its binding: gains, limits, wiring
    rng = np.random.default_rng(4)
    lo, hi = step.q_lo.copy(), step.q_hi.copy()
    for k in range(60):
        q = lo + (hi - lo) * rng.random(len(lo))
        x = {n: np.array(params.input(n), copy=True) for n in fn.input_names}
        x["l0"] = rng.normal(0, 0.05, len(x["l0"]))
        l = step.module["H"](q)[0] + x["l0"] + rng.normal(0, 1e-4, len(x["l0"]))
        x["theta"] = -l / (x["radius"] * x["sign"])
        x["omega"] = rng.normal(0, 3, len(x["omega"]))
        x["q_prev"] = np.clip(q + rng.normal(0, 0.02, len(q)), lo, hi)
        x["q_ref"] = lo + (hi - lo) * rng.random(len(lo))
        x["dq_ref"] = rng.normal(0, 0.3, len(q))
        x["integ"] = rng.normal(0, 0.5, len(q)) * x["i_limit"]
        x["dt"] = np.array([0.002])
        x["tension_mode"] = np.array([float(k % 4 == 3)])
        x["f_cmd"] = rng.uniform(0, 500, len(x["f_cmd"]))
        x["f_applied"] = rng.uniform(5, 450, len(x["f_applied"]))
        x["f_sent"] = rng.uniform(5, 450, len(x["f_sent"]))
        x["theta0"] = x["theta"] + rng.normal(0, 3, len(x["theta"]))
        x["kd_motor"] = np.array([rng.uniform(0.0, 1.0)])
        if k % 3 == 1:  # the estimator's model terms, on
            x["compliance"] = np.full(len(x["l0"]), 1 / 28000)
            x["l_extra"] = np.full(len(x["l0"]), 0.05)
            x["growth"] = np.array([1.6e-5])
        got = dict(zip(fn.output_names, (np.array(o, copy=True) for o in fn(*x.values())),
                       strict=True))
        want = composed_tick(sym, x, offsets)
        for key, value in want.items():
            value = np.array(ca.DM(value)).ravel() if not np.isscalar(value) else np.array(
                [value])
            scale = max(np.abs(value).max(), 1.0)
            assert np.abs(got[key].ravel() - value).max() <= 1e-9 * scale, (name, key, k)
        assert np.all(got["f_ref"] >= x["f_min"]) and np.all(got["f_ref"] <= x["f_max"])


def test_calibration_makes_q_hat_the_calibration_pose(loaded):
    step = control_step(loaded, "rigid_arm")
    theta0 = np.array([3.0, -12.0, 40.0])  # many turns already wound: any offset works
    step.calibrate(theta0)
    out = step.tick(theta0, np.zeros(3), 0.002)
    assert np.allclose(out.q_hat, step.body.calibration.q0, atol=1e-10)
    assert out.converged[0] == 1.0


def test_tracking_error_produces_torque_towards_the_target(loaded):
    """q̂ at the lower stop, q_ref 0.2 rad above: the shoulder is driven up, within the limits."""
    step = control_step(loaded, "rigid_arm")
    step.calibrate(np.zeros(3))
    step.q_ref[:] = [-np.pi / 4 + 0.2, -0.6]
    out = step.tick(np.zeros(3), np.zeros(3), 0.002)
    assert out.tau_ref[0] > 0
    assert out.qp_ok[0] == 1.0
    # −Gᵀf delivers most of the asked torque
    assert abs(out.tau_unmet[0]) < 0.1 * abs(out.tau_ref[0])
    assert np.allclose(out.T_ref_nm, step.wiring.sign * step.wiring.radius_m * out.f_ref_n)


def motor_angles(step, q):
    """The raw motor angles at which the estimator reads pose q (stiff wires)."""
    return -(step.lengths(q) + step.l0) / (step.wiring.radius_m * step.wiring.sign)


def test_integrator_is_clamped(loaded):
    """A small error the wires can deliver: the integrator winds up to ±i_limit and stops there."""
    step = control_step(loaded, "rigid_arm")
    step.calibrate(np.zeros(3))
    q = np.array([0.1, 0.2])
    e = np.array([0.05, -0.05])
    step.q_ref[:] = q + e
    theta = motor_angles(step, q)
    for _ in range(3000):
        out = step.tick(theta, np.zeros(3), 0.01)
    assert np.array_equal(out.integ_held, [0.0, 0.0])
    (M,) = step.module["inertia"](q, step.wiring.rotor_inertia_kg_m2, step.wiring.radius_m)
    direction = np.sign(M @ e)  # the integral gain is M ω²/T_i: M couples the joints
    assert np.allclose(out.integ, direction * step.body.control.i_limit)


def test_integrator_holds_while_the_torque_goes_unmet(loaded):
    """Asked to leave the lower stop by a whole range, the tensions saturate: ∫ does not wind up.

    Conditional integration: while the QP leaves the asked torque unmet (here at
    the 450 N limit), the integrator holds; once the error is small enough to
    be delivered, it integrates again.
    """
    step = control_step(loaded, "rigid_arm")
    step.calibrate(np.zeros(3))
    q0 = step.body.calibration.q0
    step.q_ref[:] = step.q_hi
    theta = motor_angles(step, q0)
    for _ in range(500):
        out = step.tick(theta, np.zeros(3), 0.01)
        assert np.all(np.abs(out.tau_unmet) > 0.05 * np.abs(out.tau_ref))  # saturated
        assert np.array_equal(out.integ_held, [1.0, 1.0])
    assert np.array_equal(out.integ, [0.0, 0.0])
    assert np.any(out.f_ref_n == step.wiring.f_max_n)
    step.q_ref[:] = q0 + np.array([0.02, 0.02])  # now a deliverable error: it integrates
    out = step.tick(theta, np.zeros(3), 0.01)
    assert np.array_equal(out.integ_held, [0.0, 0.0]) and np.all(out.integ > 0)


def test_a_saturated_integrator_still_unwinds(loaded):
    """Hold only blocks steps that push further into saturation; steps back are taken."""
    integrator = loaded[1]["rigid_arm"]["integrator"]
    integ, limit = np.array([1.5, -1.5]), np.array([2.0, 2.0])
    tau, unmet = np.array([3.0, -3.0]), np.array([1.0, -1.0])  # a third unmet, both ways
    winding = np.array([0.1, -0.1])
    nxt, held = integrator(integ, winding, tau, unmet, limit, 0.0, np.zeros(2))
    assert np.array_equal(held, [1.0, 1.0]) and np.array_equal(nxt, integ)
    nxt, held = integrator(integ, -winding, tau, unmet, limit, 0.0, np.zeros(2))
    assert np.array_equal(held, [0.0, 0.0]) and np.allclose(nxt, integ - winding)
    nxt, held = integrator(integ, winding, tau, 0.01 * unmet, limit, 0.0,
                             np.zeros(2))  # 0.3 %: delivered
    assert np.array_equal(held, [0.0, 0.0]) and np.allclose(nxt, integ + winding)
    nxt, held = integrator(integ, -winding, tau, 0.01 * unmet, limit, 1.0,
                             np.zeros(2))  # tension mode
    assert np.array_equal(held, [1.0, 1.0]) and np.array_equal(nxt, integ)


def test_gripper_tension_mode_commands_the_clamped_tension(loaded):
    step = control_step(loaded, "parallel_gripper")
    step.calibrate(np.zeros(1))
    step.command_tension(1000.0)
    out = step.tick(np.zeros(1), np.zeros(1), 0.002)
    assert out.f_ref_n[0] == step.wiring.f_max_n[0]
    assert out.T_ref_nm[0] == pytest.approx(step.wiring.sign[0] * 0.016 * out.f_ref_n[0])


def test_stalled_gripper_reports_the_object_width(loaded):
    """Jaws stopped 30 mm apart by an object: the estimate reads 30 mm, whatever was asked.

    (Rigid wire here: the stretch term has tests of its own.)"""
    step = control_step(loaded, "parallel_gripper")
    step.set_estimator_model(axial_stiffness_n=None)
    step.calibrate(np.zeros(1))
    c = step.body.control
    closed = min(-c.width_open_m / c.width_per_master, step.q_hi[0])
    step.q_ref[0] = closed  # asked to close fully (what `width 0` plans to)
    q_obj = (0.030 - c.width_open_m) / c.width_per_master
    l = step.module["H"](np.array([q_obj]))[0] + step.l0
    theta = -l / (step.wiring.radius_m * step.wiring.sign)
    for _ in range(3):
        step.tick(theta, np.zeros(1), 0.002)
    assert step.width_m() == pytest.approx(0.030, abs=1e-9)


def test_tick_feeds_the_estimate_and_integrator_back_in_c(loaded):
    step = control_step(loaded, "continuum_arm")
    step.calibrate(np.zeros(3))
    fb = step.step
    step.q_ref[:] = [0.1, -0.05, -0.002]
    rng = np.random.default_rng(1)
    for _ in range(5):
        sent_before = fb.input("f_sent").copy()
        out = step.tick(rng.normal(0, 0.5, 3), np.zeros(3), 0.002)
        assert np.array_equal(fb.input("q_prev"), out.q_hat)
        assert np.array_equal(fb.input("integ"), out.integ)
        assert np.array_equal(fb.input("f_sent"), out.f_ref_n)  # goes out at the next tick
        assert np.array_equal(fb.input("f_applied"), sent_before)  # acts while it reads
        assert np.any(out.integ != 0)


def test_radius_growth_term_follows_the_winding_law(loaded):
    """θ from the simulator's winding law (radius r + g·φ): with g modelled, q̂ is exact."""
    from dwd_sim.engagement import pulley_angle

    step = control_step(loaded, "rigid_arm")
    g = 1.6e-5  # one 1 mm wire diameter per layer of ten wraps
    w = step.wiring
    theta0 = np.array([3.0, -8.0, 20.0])
    q0, q = step.body.calibration.q0, np.array([0.5, 0.6])
    wound = step.lengths(q0) - step.lengths(q)  # wire each pulley took in since calibration
    phi = np.array([pulley_angle(w.radius_m, g, x) for x in wound])
    theta = theta0 + w.sign * phi
    for growth, exact in ((g, True), (0.0, False)):
        step.set_estimator_model(radius_growth_m_per_rad=growth)
        step.calibrate(theta0)
        step.reset(q)
        out = step.tick(theta, np.zeros(3), 0.002)
        error = np.abs(out.q_hat - q).max()
        assert (error <= 1e-9) if exact else (error > 1e-5), (growth, error)


def test_wire_stretch_is_modelled_with_the_tension_the_angles_were_read_under(loaded):
    """Calibrated under its tension, then ticked on wires stretched by the step's own f_ref."""
    step = control_step(loaded, "rigid_arm")
    step.set_estimator_model(axial_stiffness_n=28000.0, extra_length_m=0.05)
    ea, extra = 28000.0, 0.05
    w, cal = step.wiring, step.body.calibration

    def angles(q, f, l0):
        h = step.module["H"](q)[0].copy()
        l = (h + extra) / (1 + f / ea) - extra  # a stretched wire needs less of itself
        return -(l + l0) / (w.radius_m * w.sign)

    theta0 = angles(cal.q0, cal.tension_n, np.zeros(3))
    l0 = step.calibrate(theta0)
    first = step.tick(theta0, np.zeros(3), 0.002)
    assert np.allclose(first.q_hat, cal.q0, atol=1e-10)
    q = np.array([0.2, 0.3])
    step.reset(q)
    step.q_ref[:] = q + 0.05
    sent = [cal.tension_n, first.f_ref_n.copy()]  # f_ref of each tick: goes out at the next
    for _ in range(4):
        out = step.tick(angles(q, sent[-2], l0), np.zeros(3), 0.002)
        assert np.abs(out.q_hat - q).max() <= 1e-9
        sent.append(out.f_ref_n.copy())
    assert not np.allclose(sent[-1], sent[-2])  # the tensions really changed tick to tick
