"""Every module's loop is stable from 50 Hz to 1 kHz, by a closed-loop model built here.

Independent of runtime/control/stability.py except for the idea: the plant's inertia is
MuJoCo's mass matrix of the generated fragment plus the rotors, its stiffness
and the controller's derivatives are CasADi's exact Jacobians of the symbolic
model and `step` (fed what ControlStep wrote into its binding), scipy
discretises, and the torque computed from tick k's reply acts from tick k+1.
"""

from __future__ import annotations

import dataclasses
import re

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm

from tests.conftest import BODY_MODULES, ee_slot_for

mujoco = pytest.importorskip("mujoco")

RATES = (50, 100, 250, 500, 1000)


@pytest.fixture(scope="module")
def symbolic(specs):
    from dwd_codegen.functions import module_functions
    from dwd_codegen.model import build

    out = {}
    for name in BODY_MODULES:
        model = build(specs[name])
        fns = {f.name(): f for f in module_functions(specs[name], model)}
        q = model.q
        f = ca.SX.sym("f", model.lengths.numel())
        restoring = model.jacobian.T @ f + model.tau_gravity + model.tau_elastic
        fns["stiffness"] = ca.Function("K", [q, f], [ca.jacobian(restoring, q)])
        fns["step_jacobian"] = fns["step"].jacobian()
        out[name] = fns
    return out


def _declares_stretch(name):
    """The description models wire stretch, so it says what its wires' EA is."""
    import yaml

    from tests.conftest import MORPHOLOGIES

    for path in MORPHOLOGIES.glob("*.yaml"):
        data = yaml.safe_load(path.read_text())
        if isinstance(data, dict) and data.get("name") == name:
            estimator = (data.get("control") or {}).get("estimator") or {}
            return isinstance(estimator, dict) and "wire_stretch" in estimator
    return False


def wiring_of(compiled, name):
    from runtime.model.wiring import resolve_wiring

    return resolve_wiring(compiled["motor_unit"].unit, compiled[name].body,
                          ee_slot_for(compiled, name))


def mujoco_plant(generated, module, q):
    """Links' M and joint damping in master coordinates, from the MJCF fragment."""
    from tests.test_inertia import fragment, to_masters

    model, data = fragment(generated, module.name)
    J = to_masters(model, data, module, q)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return J.T @ full @ J, J.T @ np.diag(model.dof_damping) @ J


def reference_loop(fns, generated, module, wiring, control, q, elastic=None):
    """Closed-loop map about rest at q, or None where the wires cannot hold q.

    `elastic`: (EA, wire loss time s, motor viscous N m s/rad) for wires that
    stretch and rotors that ring on them; None: stiff wires, rotors in M(q).
    """
    nq, nw = len(q), module.n_wires
    x = {n: np.array(control.step.input(n), dtype=float) for n in control.step.input_names}
    x["dt"] = np.array([control.gains.period_s])  # what the loop passes every tick
    motor = 1.0 / (wiring.sign * wiring.radius_m)
    f = np.array(module.body.calibration.tension_n, dtype=float)
    for _ in range(4):
        l = np.array(fns["loaded_lengths"](q, x["compliance"] * f, x["l_extra"])).ravel()
        x.update(theta=-l * motor, theta0=-l * motor, omega=np.zeros(nw), l0=np.zeros(nw),
                 q_prev=q, q_ref=q, dq_ref=np.zeros(nq), integ=np.zeros(nq), f_applied=f, f_sent=f,
                 tension_mode=np.zeros(1))
        rest = fns["step"].call(x)
        f = np.array(rest["f_ref"]).ravel()
    tau, unmet = np.array(rest["tau_ref"]).ravel(), np.array(rest["tau_unmet"]).ravel()
    if np.any(np.abs(unmet) > 0.05 * np.abs(tau) + 1e-9):
        return None
    jac = fns["step_jacobian"].call({**x, **{f"out_{n}": rest[n] for n in rest}})

    def d(out, wrt):
        return np.array(jac[f"jac_{out}_{wrt}"])

    kd = np.array(rest["kd_ref"]).ravel()  # the motors' own damping about their set-points
    plant = rigid_plant if elastic is None else elastic_plant
    Ad, Bd, C_th, C_om, D_th = plant(fns, generated, module, wiring, x, q, f, elastic, kd)
    n = Ad.shape[0]
    rows = []
    for out in ("T_ref", "omega_ref", "integ_next"):  # angles of tick k: measured under T_{k−1}
        rows.append((d(out, "theta") @ C_th + d(out, "omega") @ C_om, d(out, "integ"),
                     d(out, "f_sent") @ np.diag(motor),
                     d(out, "theta") @ D_th + d(out, "f_applied") @ np.diag(motor)))
    # z = [x, ∫, T_k, v_k, T_{k−1}]: the motor applies T_k + Kd·v_k over the tick
    Z = np.zeros((n + nq + 3 * nw, n + nq + 3 * nw))
    iI, iu = slice(n, n + nq), slice(n + nq, n + nq + nw)
    iv, ip = slice(n + nq + nw, n + nq + 2 * nw), slice(n + nq + 2 * nw, None)
    Z[:n, :n], Z[:n, iu], Z[:n, iv] = Ad, Bd, Bd @ np.diag(kd)
    (Tx, Ti, Tf, Tp), (Vx, Vi, Vf, Vp), (Ix, Ii, If, Ip) = rows
    dead = x["i_limit"] == 0  # clamped to ±0: always zero (AD's derivative of the tie is 1)
    for m in (Ix, Ii, If, Ip):
        m[dead] = 0.0
    Z[iI, :n], Z[iI, iI], Z[iI, iu], Z[iI, ip] = Ix, Ii, If, Ip
    Z[iu, :n], Z[iu, iI], Z[iu, iu], Z[iu, ip] = Tx, Ti, Tf, Tp
    Z[iv, :n], Z[iv, iI], Z[iv, iu], Z[iv, ip] = Vx, Vi, Vf, Vp
    Z[ip, iu] = np.eye(nw)
    return Z


def rigid_plant(fns, generated, module, wiring, x, q, f, _, kd):
    """x = [q, q̇]; the rotors ride in M(q); θ from the (modelled) stretched wire.

    A motor's damping −Kd·θ̇ with θ̇ = −G q̇/((1 + ε)·sign·r) pulls its wire with
    Kd·G q̇/((1 + ε) r²): on the joints −Gᵀ of that.
    """
    nq, nw = len(q), module.n_wires
    motor = 1.0 / (wiring.sign * wiring.radius_m)
    M_links, D = mujoco_plant(generated, module, q)
    G = np.array(fns["G"](q)).reshape(nw, nq)
    M = M_links + wiring.rotor_inertia_kg_m2 / wiring.radius_m ** 2 * G.T @ G
    K = np.array(fns["stiffness"](q, f))
    h = np.array(fns["H"](q)).ravel()
    strain = x["compliance"] * f
    D = D + G.T @ np.diag(kd / (1 + strain)) @ G / wiring.radius_m ** 2
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((nq, nq)), np.eye(nq)], [-Minv @ K, -Minv @ D]])
    B = np.vstack([np.zeros((nq, nw)), -Minv @ G.T @ np.diag(motor)])
    Ad, Bd = discretise(A, B, x["dt"][0])
    C_th = np.hstack([-np.diag(motor / (1 + strain)) @ G, np.zeros((nw, nq))])
    D_th = np.diag(motor * x["compliance"] * (h + x["l_extra"]) / (1 + strain) ** 2 * motor)
    C_om = np.hstack([np.zeros((nw, nq)), -np.diag(motor) @ G])
    return Ad, Bd, C_th, C_om, D_th


def elastic_plant(fns, generated, module, wiring, x, q, f, elastic, kd):
    """x = [q, q̇, y, ẏ]: links on wire springs EA/(extra + H), each wire wound by a rotor.

    y is the wire the motor paid out (−r·sign·θ); the wire pulls with
    k (H(q) − y) + c (G q̇ − ẏ) on the link (−Gᵀ·) and on the rotor, which the
    motor torque drives: m_r ÿ = f_wire − T/(sign·r) − b ẏ, b the gearbox's drag
    and the motor's own Kd over r².
    """
    ea, loss_s, viscous = elastic
    nq, nw = len(q), module.n_wires
    r = wiring.radius_m
    motor = 1.0 / (wiring.sign * r)
    m_r = wiring.rotor_inertia_kg_m2 / r ** 2
    M, D = mujoco_plant(generated, module, q)
    G = np.array(fns["G"](q)).reshape(nw, nq)
    K = np.array(fns["stiffness"](q, f))
    h = np.array(fns["H"](q)).ravel()
    k = ea / (x["l_extra"] + h)
    c = k * loss_s
    n = 2 * nq + 2 * nw
    iq, iv, iy, iyd = (slice(0, nq), slice(nq, 2 * nq), slice(2 * nq, 2 * nq + nw),
                       slice(2 * nq + nw, n))
    wire = np.zeros((nw, n))  # δf_wire as a function of the state
    wire[:, iq], wire[:, iv] = np.diag(k) @ G, np.diag(c) @ G
    wire[:, iy], wire[:, iyd] = -np.diag(k), -np.diag(c)
    Minv = np.linalg.inv(M)
    A, B = np.zeros((n, n)), np.zeros((n, nw))
    A[iq, iv] = np.eye(nq)
    A[iv] = -Minv @ G.T @ wire
    A[iv, iq] -= Minv @ K
    A[iv, iv] -= Minv @ D
    A[iy, iyd] = np.eye(nw)
    A[iyd] = wire / m_r
    A[iyd, iyd] -= np.diag((viscous + kd) / r ** 2 / m_r)
    B[iyd] = -np.diag(motor) / m_r
    Ad, Bd = discretise(A, B, x["dt"][0])
    C_th, C_om = np.zeros((nw, n)), np.zeros((nw, n))
    C_th[:, iy], C_om[:, iyd] = -np.diag(motor), -np.diag(motor)
    return Ad, Bd, C_th, C_om, np.zeros((nw, nw))  # the stretch is in the state, not a term


def discretise(A, B, dt):
    n, m = B.shape
    E = scipy_expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


def rest_poses(module, n=6, seed=0):
    lo, hi = module.body.q_lo, module.body.q_hi
    inner = np.random.default_rng(seed).uniform(0.03, 0.97, (n, len(lo)))
    return [(lo + hi) / 2, *(lo + (hi - lo) * inner)]


def as_checked(module):
    """The runtime's plant: the description's EA with no wire loss or gear drag, or stiff."""
    stretch = module.body.control.wire_stretch
    return None if stretch is None else (stretch.axial_stiffness_n, 0.0, 0.0)


@pytest.mark.parametrize("name", BODY_MODULES)
def test_every_module_is_stable_from_50_hz_to_1_khz(name, compiled, generated, symbolic):
    """|z| < 1 at every rate and rest pose; the runtime's own check agrees to 1e-6
    (elastic wires where the description gives their EA, stiff ones otherwise)."""
    from runtime.control.control_step import ControlStep
    from runtime.control.rest_poses import rest_at
    from runtime.control.stability import generated_evaluator, loop_matrix

    module = compiled[name]
    wiring = wiring_of(compiled, name)
    evaluate = generated_evaluator(module)
    for rate in RATES:
        control = ControlStep(module, wiring, period_s=1.0 / rate)  # refuses if unstable
        checked = 0
        for q in rest_poses(module):
            Z = reference_loop(symbolic[name], generated, module, wiring, control, q,
                               as_checked(module))
            if Z is None:
                continue
            checked += 1
            rho = np.max(np.abs(np.linalg.eigvals(Z)))
            assert rho < 1.0, (name, rate, q, rho)
            rest = rest_at(evaluate, module.body, wiring, control.gains, q)
            ours = loop_matrix(evaluate, module.body, wiring, control.gains, rest)
            rho_ours = np.max(np.abs(np.linalg.eigvals(ours)))
            assert rho_ours == pytest.approx(rho, abs=1e-6), (name, rate, q)
        assert checked >= 3, (name, rate)
        assert control.stability.stable and control.stability.poses >= 3
        print(f"{name} at {rate} Hz (bandwidth {control.gains.bandwidth_hz[0]:.3g} Hz, motor "
              f"Kd {control.gains.motor_kd_nm_s_rad:g}): |z| ≤ "
              f"{control.stability.spectral_radius:.4f}")


STRETCHY = tuple(n for n in BODY_MODULES if _declares_stretch(n))


@pytest.mark.parametrize("name", STRETCHY)
def test_shipped_gains_hold_with_the_simulators_wire_loss_and_gear_drag(name, compiled,
                                                                       generated, symbolic):
    """The simulator's wires lose energy and its gears drag, which the runtime's check
    leaves out (it cannot know them): the loop it accepted stays stable with them too."""
    from dwd_sim.sim_config import SimConfig
    from runtime.control.control_step import ControlStep

    sim = SimConfig.load()
    module = compiled[name]
    wiring = wiring_of(compiled, name)
    ea = module.body.control.wire_stretch.axial_stiffness_n
    elastic = (ea, sim.wire.loss_time_s, sim.motor.viscous_nm_s_rad)
    for rate in RATES:
        control = ControlStep(module, wiring, period_s=1.0 / rate)
        radii = [np.max(np.abs(np.linalg.eigvals(Z))) for Z in (
            reference_loop(symbolic[name], generated, module, wiring, control, q, elastic)
            for q in rest_poses(module)) if Z is not None]
        print(f"{name} on lossy elastic wires at {rate} Hz: |z| ≤ {max(radii):.6f}")
        assert len(radii) >= 3 and max(radii) < 1.0, (name, rate, max(radii))


def test_pure_torque_commands_leave_the_rotors_ringing_on_the_wires(compiled, generated,
                                                                   symbolic):
    """The rigid arm without the motors' damping (Kd 0: torque only, as before): the
    stiff-wire model calls its 4 Hz stable at 500 Hz, the elastic one (and the runtime's
    check) refuses it; the declared Kd makes the same response stable."""
    from runtime.control.control_step import ControlStep
    from runtime.core.errors import RefusedCommand

    module = compiled["rigid_arm"]
    wiring = wiring_of(compiled, "rigid_arm")
    control = ControlStep(module, wiring, period_s=1 / 500)
    assert control.gains.motor_kd_nm_s_rad > 0 and control.gains.bandwidth_hz[0] == 4.0
    kd = control.step.input("kd_motor")
    kd[...] = 0.0  # torque only, for the reference models (the runtime's check refuses it)
    poses = [q for q in rest_poses(module)]
    stiff = [reference_loop(symbolic["rigid_arm"], generated, module, wiring, control, q)
             for q in poses]
    elastic = [reference_loop(symbolic["rigid_arm"], generated, module, wiring, control, q,
                              as_checked(module)) for q in poses]
    rho = [max(np.max(np.abs(np.linalg.eigvals(Z))) for Z in zs if Z is not None)
           for zs in (stiff, elastic)]
    assert rho[0] < 1.0 < rho[1], rho
    with pytest.raises(RefusedCommand, match="motor_kd_nm_s_rad"):
        control.retune(motor_kd_nm_s_rad=0.0)
    assert control.gains.motor_kd_nm_s_rad > 0  # refused: unchanged


def test_slow_rates_cap_the_bandwidth_and_fast_ones_do_not(compiled):
    from runtime.control.gains import loop_gains

    body = compiled["rigid_arm"].body
    slow, fast = loop_gains(body, 1 / 50), loop_gains(body, 1 / 1000)
    assert np.all(slow.capped) and np.allclose(slow.bandwidth_hz,
                                               50 / body.control.min_ticks_per_cycle)
    assert not np.any(fast.capped) and np.array_equal(fast.bandwidth_hz, body.control.bandwidth_hz)


def test_a_rate_too_slow_for_the_gains_is_refused_with_rates_that_work(compiled):
    """Without a sensible cap (2 ticks per cycle) 5 Hz at 50 Hz is unstable: refused, one line,
    naming a rate and a bandwidth that the same check then accepts."""
    from runtime.control.control_step import ControlStep
    from runtime.control.gains import loop_gains
    from runtime.control.stability import check_loop, generated_evaluator
    from runtime.core.errors import RefusedCommand

    module = compiled["rigid_arm"]
    wiring = wiring_of(compiled, "rigid_arm")
    control = dataclasses.replace(module.body.control, min_ticks_per_cycle=2.0,
                                  bandwidth_hz=np.full(2, 5.0))
    body = dataclasses.replace(module.body, control=control)
    loose = dataclasses.replace(module, body=body)  # shares the library: never closed here
    with pytest.raises(RefusedCommand) as refused:
        ControlStep(loose, wiring, period_s=1 / 50)
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith("rigid_arm: gains unstable at 50 Hz (|z| = ")
    rate = float(re.search(r"use ≥ ([\d.]+) Hz", message).group(1))
    bandwidth = [float(v) for v in re.search(r"bandwidth to ≤ \[([^\]]+)\]", message)
                 .group(1).split(",")]
    evaluate = generated_evaluator(module)
    assert check_loop(evaluate, "rigid_arm", body, wiring, loop_gains(body, 1 / rate)).stable
    assert check_loop(evaluate, "rigid_arm", body, wiring,
                      loop_gains(body, 1 / 50, np.array(bandwidth))).stable
    assert 50 < rate <= 1000


def test_expm_matches_scipy():
    from runtime.control.loop_plants import expm

    rng = np.random.default_rng(3)
    for scale in (1e-3, 0.1, 1.0, 30.0):
        a = rng.normal(0, scale, (9, 9))
        want = scipy_expm(a)
        assert np.abs(expm(a) - want).max() <= 1e-10 * max(1.0, np.abs(want).max())


def test_dwd_check_rate_refuses_with_one_line_naming_the_file(tmp_path, capsys):
    from dwd_codegen.cli import main
    from tests.conftest import MORPHOLOGIES

    (tmp_path / "motor_unit.yaml").write_text((MORPHOLOGIES / "motor_unit.yaml").read_text())
    text = (MORPHOLOGIES / "rigid_arm.yaml").read_text()
    text, n_ticks = re.subn(r"min_ticks_per_cycle: [\d.]+", "min_ticks_per_cycle: 2", text)
    text, n_bw = re.subn(r"bandwidth_hz: [\d.]+", "bandwidth_hz: 5.0", text)
    assert n_ticks == 1 and n_bw == 1
    arm = tmp_path / "rigid_arm.yaml"
    arm.write_text(text)
    files = [str(tmp_path / "motor_unit.yaml"), str(arm)]
    assert main(["check", "--rate", "50", *files]) == 2  # not at 50 Hz...
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"{arm}:")
    assert ": control: rigid_arm: gains unstable at 50 Hz" in err[0]
    assert "use ≥ " in err[0]
    assert main(["check", "--rate", "500", *files]) == 0  # ...but valid, and stable at 500
    assert "rigid_arm: stable at 500 Hz" in capsys.readouterr().out
