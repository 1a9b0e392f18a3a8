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


def estimate(module, l, q_prev):
    lo, hi = limits(module)
    out = module["estimator"](l, np.zeros_like(l), q_prev, lo, hi,
                              module.params["control"]["estimator_tol"])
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
    from runtime.module import CompiledModule

    with CompiledModule.load(generated / "continuum_arm") as module:
        lo, hi = limits(module)
        q = (lo + hi) / 3
        l = module["H"](q)[0].copy() + np.array([1e-4, -1e-4, 3e-4])
        out = module["estimator"](l, np.zeros(3), lo, lo, hi, -1.0)
        assert out[3][0] == 0.0
        assert out[2][0] == module.params["control"]["estimator_max_iter"]
