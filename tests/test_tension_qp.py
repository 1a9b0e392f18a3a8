"""The exact box QP for wire tensions against scipy's BVLS on the stacked least-squares form."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from tests.conftest import BODY_MODULES

#: instances against BVLS: 1,000 in the fast suite, 10,000 under `-m slow` (same seed, a superset)
COUNTS = [pytest.param(1_000, id="1000"),
          pytest.param(10_000, id="10000", marks=pytest.mark.slow)]


def reference(G, tau, lam, f_min, f_max):
    """min ‖f‖² + ‖Λ^½(τ + Gᵀf)‖² as a bounded linear least-squares problem."""
    nw = G.shape[0]
    s = np.sqrt(lam)
    A = np.vstack([np.eye(nw), s[:, None] * G.T])
    b = np.concatenate([np.zeros(nw), -s * tau])
    res = lsq_linear(A, b, bounds=(f_min, f_max), method="bvls", tol=1e-14, lsmr_tol=None,
                     max_iter=1000)  # the default (a few sweeps) can stop short at large Λ
    assert res.status > 0, res.message
    return res.x


def random_instance(rng, nw, nq):
    G = rng.normal(0, 0.03, (nw, nq))
    kind = rng.integers(4)
    if kind == 1:  # near-singular: two wires with almost the same moment arms
        G[1] = G[0] * (1 + 1e-9 * rng.normal())
    elif kind == 2:  # a wire that barely acts
        G[rng.integers(nw)] *= 1e-9
    tau = rng.normal(0, 3.0, nq) * (10 ** rng.uniform(-2, 1.5))  # many instances saturate
    lam = 10 ** rng.uniform(2, 8, nq)
    f_min = rng.uniform(0, 20, nw)
    f_max = f_min + rng.uniform(1, 450, nw)
    return G, tau, lam, f_min, f_max


def objective(G, tau, lam, f):
    u = tau + G.T @ f
    return f @ f + u @ (lam * u)


@pytest.fixture(scope="module")
def rigid_qp(generated):
    from runtime.model.module import CompiledModule

    with CompiledModule.load(generated / "rigid_arm") as m:
        yield m["tension_qp"]


@pytest.mark.parametrize("n_instances", COUNTS)
def test_generated_qp_matches_bvls_on_random_instances(rigid_qp, n_instances):
    rng = np.random.default_rng(2024)
    active = 0
    for _ in range(n_instances):
        G, tau, lam, f_min, f_max = random_instance(rng, 3, 2)
        f, unmet, ok = (np.array(o, copy=True) for o in rigid_qp(G, tau, lam, f_min, f_max))
        f_ref = reference(G, tau, lam, f_min, f_max)
        assert np.all(f >= f_min) and np.all(f <= f_max)
        assert np.allclose(unmet, tau + G.T @ f)
        err = np.abs(f - f_ref).max()
        assert err <= 1e-6, (G, tau, lam, f_min, f_max, f, f_ref)
        assert ok[0] == 1.0, (G, tau, lam, f_min, f_max, f, f_ref)
        active += np.any(np.isclose(f_ref, f_min) | np.isclose(f_ref, f_max))
    assert active > n_instances // 4  # the set really exercises active bounds


def symbolic_qp(nw, nq):
    from dwd_codegen.solvers import box_qp, box_qp_kkt_ok

    G, tau, lam = ca.SX.sym("G", nw, nq), ca.SX.sym("t", nq), ca.SX.sym("l", nq)
    lo, hi, f_in = ca.SX.sym("lo", nw), ca.SX.sym("hi", nw), ca.SX.sym("f", nw)
    P = 2 * (ca.SX.eye(nw) + G @ ca.diag(lam) @ G.T)
    c = 2 * (G @ ca.diag(lam) @ tau)
    solve = ca.Function("qp", [G, tau, lam, lo, hi], [box_qp(P, c, lo, hi, ca.SX(1e-9))])
    kkt = ca.Function("kkt", [G, tau, lam, lo, hi, f_in],
                      [box_qp_kkt_ok(P, c, lo, hi, f_in, ca.SX(1e-9))])
    return solve, kkt


def test_four_wire_qp_matches_bvls():
    solve, kkt = symbolic_qp(4, 3)
    rng = np.random.default_rng(5)
    for _ in range(1500):
        G, tau, lam, f_min, f_max = random_instance(rng, 4, 3)
        f = np.array(solve(G, tau, lam, f_min, f_max)).ravel()
        f_ref = reference(G, tau, lam, f_min, f_max)
        assert np.abs(f - f_ref).max() <= 1e-6
        assert float(kkt(G, tau, lam, f_min, f_max, f)) == 1.0


def test_kkt_check_rejects_wrong_answers():
    """The `qp_ok` flag is an independent test: it must refuse tensions that are not optimal."""
    _, kkt = symbolic_qp(3, 2)
    rng = np.random.default_rng(9)
    refused = 0
    for _ in range(500):
        G, tau, lam, f_min, f_max = random_instance(rng, 3, 2)
        f_ref = reference(G, tau, lam, f_min, f_max)
        wrong = np.clip(f_ref + rng.normal(0, 1.0, 3), f_min, f_max)
        if objective(G, tau, lam, wrong) > objective(G, tau, lam, f_ref) * (1 + 1e-6) + 1e-6:
            refused += float(kkt(G, tau, lam, f_min, f_max, wrong)) == 0.0
            assert float(kkt(G, tau, lam, f_min, f_max, wrong)) == 0.0
        below = f_ref.copy()
        below[0] = f_min[0] - 1.0  # below the minimum tension: never acceptable
        assert float(kkt(G, tau, lam, f_min, f_max, below)) == 0.0
    assert refused > 400


@pytest.mark.parametrize("name", BODY_MODULES)
def test_shipped_lambda_leaves_under_1_percent_of_a_deliverable_torque_unmet(name, compiled):
    """With every wire free the QP leaves (I + GᵀGΛ)⁻¹ τ unmet: ≤ 1 % over the whole range.

    The integrator's saturation test (5 % unmet) relies on this margin.
    """
    module = compiled[name]
    lam = module.body.control.lam
    lo, hi = module.body.q_lo, module.body.q_hi
    nq = len(lo)
    worst = 0.0
    for q in lo + (hi - lo) * np.random.default_rng(6).random((2000, nq)):
        G = module["G"](q)[0].copy().reshape(module.n_wires, nq, order="F")
        worst = max(worst, np.linalg.norm(np.linalg.inv(np.eye(nq) + G.T @ G @ np.diag(lam)), 2))
    assert worst <= 0.01, worst
