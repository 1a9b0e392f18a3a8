"""The generated estimator: exact on noise-free data, bounded, and the same optimum as IPOPT."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tests.conftest import BODY_MODULES


@pytest.fixture(scope="module")
def modules(compiled):
    return compiled


def limits(module):
    masters = module.params["masters"]
    return np.array([m["lo"] for m in masters]), np.array([m["hi"] for m in masters])


def estimate(module, l, q_prev, strain=None, l_extra=None):
    lo, hi = limits(module)
    zero = np.zeros_like(l)
    out = module["estimator"](l, zero, q_prev, lo, hi, module.params["control"]["estimator_tol"],
                              zero if strain is None else strain,
                              zero if l_extra is None else l_extra)
    return [np.array(o, copy=True) for o in out]


@pytest.mark.parametrize("name", BODY_MODULES)
def test_noise_free_poses_are_recovered(name, modules):
    module = modules[name]
    lo, hi = limits(module)
    q0 = np.array(module.params["calibration"]["q0"])
    rng = np.random.default_rng(3)
    for k in range(400):
        q = lo + (hi - lo) * rng.random(len(lo))
        l = module["H"](q)[0].copy()
        # warm start 0.05 rad away (scaled by the range for prismatic masters), or from q0
        away = rng.choice([-1.0, 1.0], len(q)) * 0.05 * np.where(
            np.array([m["type"] for m in module.params["masters"]]) == "revolute", 1.0, (hi - lo))
        start = np.clip(q + away, lo, hi) if k % 2 else q0
        q_hat, residual, iterations, converged = estimate(module, l, start)
        assert converged[0] == 1.0, (q, start, q_hat, iterations)
        assert np.abs(q_hat - q).max() <= 1e-8, (q, start, q_hat)
        assert residual[0] <= 1e-9


@pytest.mark.parametrize("name", BODY_MODULES)
def test_targets_beyond_a_limit_return_the_bound(name, specs, modules):
    from dwd_codegen.model import build

    model = build(specs[name])
    h_sym = ca.Function("H", [model.q], [model.lengths])
    module = modules[name]
    lo, hi = limits(module)
    for j in range(len(lo)):
        for side, bound in ((-1, lo[j]), (1, hi[j])):
            q = (lo + hi) / 2
            q[j] = bound + side * 0.1 * (hi[j] - lo[j])  # 10 % of the range beyond the stop
            l = np.array(h_sym(q)).ravel()
            q_hat, _, _, converged = estimate(module, l, (lo + hi) / 2)
            assert converged[0] == 1.0
            assert q_hat[j] == pytest.approx(bound, abs=1e-12)
            assert np.all(q_hat >= lo) and np.all(q_hat <= hi)


def ipopt_estimate(model, lo, hi, l, q_start):
    q = model.q
    r = l - model.lengths
    solver = ca.nlpsol("est", "ipopt", {"x": q, "f": ca.dot(r, r)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.tol": 1e-14, "ipopt.acceptable_tol": 1e-14,
                        "ipopt.max_iter": 500})
    sol = solver(x0=q_start, lbx=lo, ubx=hi)
    assert solver.stats()["success"]
    return np.array(sol["x"]).ravel()


@pytest.mark.parametrize("name", BODY_MODULES)
def test_same_optimum_as_ipopt_on_noisy_and_out_of_range_targets(name, specs, modules):
    from dwd_codegen.model import build

    model = build(specs[name])
    module = modules[name]
    lo, hi = limits(module)
    h_sym = ca.Function("H", [model.q], [model.lengths])
    rng = np.random.default_rng(11)
    for _ in range(25):
        q = lo - 0.05 * (hi - lo) + 1.1 * (hi - lo) * rng.random(len(lo))
        l = np.array(h_sym(q)).ravel() + rng.normal(0, 2e-4, module.n_wires)  # 0.2 mm noise
        start = (lo + hi) / 2
        q_hat, _, _, converged = estimate(module, l, start)
        q_ref = ipopt_estimate(model, lo, hi, l, start)
        assert converged[0] == 1.0
        assert np.abs(q_hat - q_ref).max() <= 1e-7, (q, q_hat, q_ref)


def test_iteration_count_is_bounded_and_reported(modules):
    module = modules["rigid_arm"]
    lo, _ = limits(module)
    q = np.array([0.5, 0.6])
    l = module["H"](q)[0].copy()
    _, _, iterations, converged = estimate(module, l, q)
    assert converged[0] == 1.0 and iterations[0] == 1.0  # already there: one check, done
    _, _, iterations, _ = estimate(module, l, lo)
    assert 1 < iterations[0] <= module.params["control"]["estimator_max_iter"]


def test_a_failed_estimate_is_flagged_not_hidden(generated):
    """A tolerance no step can meet (negative) makes it stop at max_iter, flagged unconverged."""
    from runtime.model.module import CompiledModule

    with CompiledModule.load(generated / "continuum_arm") as module:
        lo, hi = limits(module)
        q = (lo + hi) / 3
        l = module["H"](q)[0].copy() + np.array([1e-4, -1e-4, 3e-4])
        out = module["estimator"](l, np.zeros(3), lo, lo, hi, np.full(3, -1.0), np.zeros(3),
                                  np.zeros(3))
        assert out[3][0] == 0.0
        assert out[2][0] == module.params["control"]["estimator_max_iter"]


def kkt_violation(module, l, q_hat, strain, l_extra) -> np.ndarray:
    """Per master: how far q̂ is from first-order optimality, in units of its tolerance.

    Independent of how the estimator got there: the gradient of the cost at q̂
    must vanish where q̂ is inside the range and point outwards at a limit.
    """
    lo, hi = limits(module)
    tol = np.asarray(module.params["control"]["estimator_tol"])
    nq = len(lo)
    h = module["H"](q_hat)[0].copy()
    G = module["G"](q_hat)[0].copy().reshape(module.n_wires, nq, order="F")
    s = 1 / (1 + strain)
    r = l + strain * s * l_extra - s * h
    Gs = s[:, None] * G
    grad = -2 * Gs.T @ r
    curvature = 2 * np.diag(Gs.T @ Gs)  # gradient change per unit step of each master
    at_lo, at_hi = q_hat <= lo, q_hat >= hi
    bad = np.where(at_lo, np.maximum(-grad, 0), np.where(at_hi, np.maximum(grad, 0),
                                                          np.abs(grad)))
    return bad / (curvature * tol + 1e-300)


@pytest.mark.parametrize("poses", [1000, pytest.param(10_000, marks=pytest.mark.slow)])
@pytest.mark.parametrize("tighter", [1.0, 1e-3])
@pytest.mark.parametrize("name", BODY_MODULES)
def test_no_false_non_convergence_on_noisy_poses(name, tighter, poses, modules):
    """Noise 1e-6-1e-4 m on l (the encoder's own scale), warm-started as on the robot;
    1,000 poses by default, 10,000 (the same 1,000 first) under -m slow.

    Every estimate must say converged, and be optimal by an independent
    first-order check (to within 10 steps of the tolerance). Also at a tolerance
    1000× tighter than shipped (1e-12 of the range), where a cost test that takes
    rounding for ascent stalled on 8 % of the rigid arm's poses. Prints the
    median and maximum iteration counts.
    """
    module = modules[name]
    lo, hi = limits(module)
    rng = np.random.default_rng(17)
    est = module["estimator"].bind()
    tol = tighter * np.asarray(module.params["control"]["estimator_tol"])
    zero = np.zeros(module.n_wires)
    iterations, worst = [], 0.0
    for k in range(poses):
        q = lo + (hi - lo) * rng.random(len(lo))
        noise = 10 ** rng.uniform(-6, -4)
        l = module["H"](q)[0] + rng.normal(0, noise, module.n_wires)
        start = np.clip(q + rng.normal(0, 0.01, len(q)) * (hi - lo), lo, hi)
        q_hat, _, its, converged = est(l, zero, start, lo, hi, tol, zero, zero)
        assert converged[0] == 1.0, (k, q, start, noise, q_hat.copy(), its[0])
        iterations.append(its[0])
        worst = max(worst, kkt_violation(module, l, q_hat, zero, zero).max() / tighter)
    assert worst <= 10.0, worst
    print(f"{name} (tol × {tighter:g}): {poses} noisy poses, iterations median "
          f"{np.median(iterations):.0f}, max {max(iterations):.0f}, worst first-order error "
          f"{worst:.2g} × tol")


@pytest.mark.parametrize("name", BODY_MODULES)
def test_wire_stretch_model_recovers_the_pose_the_stiff_model_misses(name, modules):
    """Wires stretched by f/EA: with the strain modelled q̂ is exact.

    The motor counts unstretched wire: a wire of unstretched length u spans
    u·(1 + f/EA) of path, here H(q) + L_extra, so l = (H + L_extra)/(1 + f/EA) − L_extra.
    """
    module = modules[name]
    lo, hi = limits(module)
    rng = np.random.default_rng(23)
    ea, extra = 28000.0, np.full(module.n_wires, 0.05)
    misses = 0.0
    for _ in range(200):
        q = lo + (hi - lo) * rng.random(len(lo))
        f = rng.uniform(5.0, 150.0, module.n_wires)
        h = module["H"](q)[0].copy()
        l = (h + extra) / (1 + f / ea) - extra  # Hooke's law, written out here
        q_hat, _, _, converged = estimate(module, l, q, strain=f / ea, l_extra=extra)
        assert converged[0] == 1.0
        assert np.abs(q_hat - q).max() <= 1e-8 * max(1.0, np.abs(hi - lo).max())
        stiff, _, _, _ = estimate(module, l, q)
        misses = max(misses, (np.abs(stiff - q) / (hi - lo)).max())
    assert misses > 1e-4  # the term is not negligible: the stiff model is off by this much


# A user's module, not shipped: three masters (yaw, shoulder, elbow) and four wires, whose
# residual lives in a 1-dimensional space. With the default tolerance it must converge.
ARM3 = """\
name: arm3
kind: arm
masters:
  - {name: yaw, type: revolute, range: [-0.6, 0.6]}
  - {name: shoulder, type: revolute, range: [-0.6, 0.6]}
  - {name: elbow, type: revolute, range: [-0.5, 0.8]}
links:
  - name: link0
    parent: base
    pos: [0, 0, -0.05]
    joints:
      - {master: yaw, type: revolute, axis: [0, 0, 1]}
    mass: {kg: 0.1}
  - name: link1
    parent: link0
    pos: [0, 0, -0.03]
    joints:
      - {master: shoulder, type: revolute, axis: [0, 1, 0]}
    mass: {kg: 0.4, com: [0, 0, -0.12]}
  - name: link2
    parent: link1
    pos: [0, 0, -0.25]
    joints:
      - {master: elbow, type: revolute, axis: [0, 1, 0]}
    mass: {kg: 0.3, com: [0, 0, -0.1]}
wires:
  - name: w0
    slot: 0
    path:
      - {link: base, pos: [0.0478, 0.0148, 0]}
      - {link: link0, pos: [0.0028, 0.0399, 0.0]}
      - {link: link1, pos: [0.0021, 0.0299, -0.02]}
      - {link: link1, pos: [-0.0184, 0.0169, -0.23]}
      - {link: link2, pos: [-0.0184, 0.0169, -0.1]}
  - name: w1
    slot: 1
    path:
      - {link: base, pos: [-0.0162, 0.0473, 0]}
      - {link: link0, pos: [-0.0400, 0.0017, 0.0]}
      - {link: link1, pos: [-0.0300, 0.0012, -0.02]}
      - {link: link1, pos: [-0.0147, 0.0202, -0.23]}
      - {link: link2, pos: [-0.0147, 0.0202, -0.1]}
  - name: w2
    slot: 2
    path:
      - {link: base, pos: [-0.0483, -0.0128, 0]}
      - {link: link0, pos: [-0.0045, -0.0397, 0.0]}
      - {link: link1, pos: [-0.0034, -0.0298, -0.02]}
      - {link: link1, pos: [0.0177, -0.0176, -0.23]}
      - {link: link2, pos: [0.0177, -0.0176, -0.1]}
  - name: w3
    slot: 3
    path:
      - {link: base, pos: [0.0142, -0.0479, 0]}
      - {link: link0, pos: [0.0399, -0.0033, 0.0]}
      - {link: link1, pos: [0.0299, -0.0025, -0.02]}
      - {link: link1, pos: [0.0139, -0.0208, -0.23]}
      - {link: link2, pos: [0.0139, -0.0208, -0.1]}
ee_mount: {link: link2, pos: [0, 0, -0.2], wire_slot: 4}
calibration:
  method: joint_limit
  q0: {yaw: 0.0, shoulder: -0.6, elbow: -0.5}
  tension_n: 5
control:
  bandwidth_hz: 2.0
  lambda: 1.0e7
"""


def test_default_tolerance_converges_on_a_three_master_four_wire_arm(tmp_path):
    from dwd_codegen.control import estimator
    from dwd_codegen.model import build
    from dwd_codegen.spec import load

    path = tmp_path / "arm3.yaml"
    path.write_text(ARM3)
    spec = load(path)
    model = build(spec)
    est = estimator(model, spec.control.est_max_iter)
    h_sym = ca.Function("H", [model.q], [model.lengths])
    lo = np.array([m.lo for m in spec.masters])
    hi = np.array([m.hi for m in spec.masters])
    tol = np.array(spec.control.estimator_tol(tuple(hi - lo)))
    zero = np.zeros(4)
    rng = np.random.default_rng(31)
    for k in range(300):
        inside = k % 4 != 0
        q = lo + (hi - lo) * (rng.random(3) if inside else -0.05 + 1.1 * rng.random(3))
        l = np.array(h_sym(q)).ravel() + rng.normal(0, 10 ** rng.uniform(-6, np.log10(2e-4)), 4)
        start = (lo + hi) / 2
        q_hat, _, _, converged = (np.array(v).ravel() for v in est(l, zero, start, lo, hi, tol,
                                                                    zero, zero))
        assert converged[0] == 1.0, (q, l)
        if k < 25:
            assert np.abs(q_hat - ipopt_estimate(model, lo, hi, l, start)).max() <= 1e-7
