"""Generated C against the symbolic CasADi functions it came from, and G against H."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import BODY_MODULES

#: inputs per function: a hundred by default, a thousand (the same hundred first) under -m slow
SAMPLES = [100, pytest.param(1000, marks=pytest.mark.slow)]


def random_poses(spec, n: int, seed: int) -> np.ndarray:
    lo = np.array([m.lo for m in spec.masters])
    hi = np.array([m.hi for m in spec.masters])
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, len(lo)))


@pytest.fixture(scope="module")
def loaded(compiled):
    return compiled


def random_inputs(module, fn, spec, n: int, seed: int) -> list[dict]:
    """Inputs inside the limits for any generated function, drawn by input name."""
    rng = np.random.default_rng(seed)
    lo = np.array([m.lo for m in spec.masters])
    hi = np.array([m.hi for m in spec.masters])
    control = module.params["control"]
    samples = []
    for q in random_poses(spec, n, seed):
        h = module["H"](q)[0].copy()
        G = module["G"](q)[0].copy()
        near = np.clip(q + rng.normal(0, 0.03, len(q)) * (hi - lo), lo, hi)
        nq, nw = len(q), len(h)
        a = rng.normal(0, 1, (nq, nq))
        by_name = {
            "q": q, "q_hat": q, "q_prev": near, "q_ref": lo + (hi - lo) * rng.random(nq),
            "q_lo": lo, "q_hi": hi, "l": h + rng.normal(0, 1e-4, nw),
            "l0": rng.normal(0, 0.02, nw), "tol": control["estimator_tol"],
            "dl": rng.normal(0, 0.05, nw), "G": G, "dq_ref": rng.normal(0, 0.5, nq),
            "dq_hat": rng.normal(0, 0.5, nq), "integ": rng.normal(0, 0.3, nq),
            "integ_step": rng.normal(0, 0.01, nq), "tau_unmet": rng.normal(0, 0.3, nq),
            "M": a @ a.T + nq * np.eye(nq), "omega_n": rng.uniform(1, 60, nq),
            "zeta": rng.uniform(0.3, 1.5, nq), "ki": rng.uniform(0, 2, nq),
            "i_limit": np.abs(rng.normal(0, 0.5, nq)), "lam": control["lambda"], "dt": 0.002,
            "hold": float(rng.integers(2)), "tension_mode": float(rng.integers(2)),
            "tau_ref": rng.normal(0, 2.0, nq), "f_min": np.full(nw, 5.0),
            "f_max": np.full(nw, 450.0), "f_cmd": rng.uniform(0, 500, nw),
            "f_applied": rng.uniform(5, 450, nw), "f_sent": rng.uniform(5, 450, nw),
            "radius": 0.016,
            "sign": rng.choice([-1.0, 1.0], nw), "omega": rng.normal(0, 5, nw),
            "rotor_inertia": 1e-3, "strain": rng.uniform(0, 0.02, nw),
            "compliance": np.full(nw, rng.choice([0.0, 1 / 28000])),
            "l_extra": rng.uniform(0, 0.6, nw), "growth": rng.choice([0.0, 1.6e-5]),
            "theta0": rng.normal(0, 20, nw),
        }
        by_name["e"] = by_name["q_ref"] - q
        by_name["unmet_floor"] = np.abs(rng.normal(0, 0.05, nq))  # the integrator's rest floor
        by_name["kd_motor"] = rng.uniform(0, 1)
        by_name["wind"] = by_name["sign"] * (by_name["radius"] + rng.uniform(0, 1e-3, nw))
        by_name["theta"] = -(h + by_name["l0"]) / (by_name["radius"] * by_name["sign"])
        samples.append({k: by_name[k] for k in fn.name_in()})
    return samples


@pytest.mark.parametrize("n_samples", SAMPLES)
@pytest.mark.parametrize("name", BODY_MODULES)
def test_every_generated_function_matches_symbolic(name, n_samples, loaded, specs):
    """`n_samples` inputs per function; the difference ≤ 1e-12 of the value's size."""
    from dwd_codegen.functions import module_functions
    from dwd_codegen.model import build

    spec = specs[name]
    module = loaded[name]
    symbolic = module_functions(spec, build(spec))
    assert {f.name() for f in symbolic} | {"step_feedback"} == set(module.functions)
    for f in symbolic:
        inputs = random_inputs(module, f, spec, n_samples, seed=len(f.name()))
        batch = f.map(n_samples)
        stacked = [np.hstack([np.asarray(x[name], dtype=float).reshape(
            f.size1_in(i), f.size2_in(i), order="F") for x in inputs])
            for i, name in enumerate(f.name_in())]
        expected = batch(*stacked)
        expected = expected if isinstance(expected, list | tuple) else [expected]
        gen = module[f.name()]
        for k, x in enumerate(inputs):
            got = gen(*[x[n] for n in f.name_in()])
            for o, (g, e) in enumerate(zip(got, expected, strict=True)):
                rows, cols = f.size1_out(o), f.size2_out(o)
                want = np.array(e[:, k * cols:(k + 1) * cols]).reshape(rows, cols)
                g = np.asarray(g).reshape(rows, cols, order="F")
                scale = max(np.abs(want).max(), 1e-3)
                assert np.abs(g - want).max() <= 1e-12 * scale, (f.name(), f.name_out(o), x)


@pytest.mark.parametrize("name", BODY_MODULES)
def test_tendon_jacobian_is_derivative_of_lengths(name, loaded, specs):
    module = loaded[name]
    h_fn, g_fn = module["H"], module["G"]
    step = 1e-6
    for q in random_poses(specs[name], 200, seed=7):
        G = g_fn(q)[0].copy().reshape(module.n_wires, len(q), order="F")
        fd = np.zeros_like(G)
        for j in range(len(q)):
            dq = np.zeros_like(q)
            dq[j] = step
            fd[:, j] = (h_fn(q + dq)[0].copy() - h_fn(q - dq)[0].copy()) / (2 * step)
        assert np.allclose(G, fd, rtol=1e-6, atol=1e-8), (q, G, fd)


def test_gravity_torque_is_derivative_of_potential_sign(loaded, specs):
    """Lifting the rigid arm's elbow towards +x/−x costs energy: τ_g(q) ≈ −τ_g(−q) by symmetry."""
    g = loaded["rigid_arm"]["tau_gravity"]
    t_pos = g(np.array([0.3, 0.2]))[0].copy()
    t_neg = g(np.array([-0.3, -0.2]))[0].copy()
    assert np.allclose(t_pos, -t_neg, atol=1e-12)
    assert t_pos[0] > 0  # holding the arm out at +q needs a positive shoulder torque
