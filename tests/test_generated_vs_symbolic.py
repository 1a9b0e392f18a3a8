"""Generated C against the symbolic CasADi functions it came from, and G against H."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import BODY_MODULES

N_SAMPLES = 1000


def random_poses(spec, n: int, seed: int) -> np.ndarray:
    lo = np.array([m.lo for m in spec.masters])
    hi = np.array([m.hi for m in spec.masters])
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, len(lo)))


@pytest.fixture(scope="module")
def loaded(generated):
    from runtime.module import CompiledModule

    mods = {name: CompiledModule.load(generated / name) for name in BODY_MODULES}
    yield mods
    for m in mods.values():
        m.close()


@pytest.mark.parametrize("name", BODY_MODULES)
def test_every_generated_function_matches_symbolic(name, loaded, specs):
    from dwd_codegen.functions import module_functions
    from dwd_codegen.model import build

    spec = specs[name]
    poses = random_poses(spec, N_SAMPLES, seed=hash(name) % 2**32)
    symbolic = {f.name(): f for f in module_functions(spec, build(spec))}
    module = loaded[name]
    assert set(symbolic) <= set(module.functions)
    for fname, f in symbolic.items():
        if f.name_in() != ["q"]:
            continue  # functions of more than q are checked in their own tests
        expected = f.map(N_SAMPLES)(poses.T)
        expected = expected if isinstance(expected, list | tuple) else [expected]
        for k, q in enumerate(poses):
            got = module[fname](q)
            for o, (g, e) in enumerate(zip(got, expected, strict=True)):
                rows = f.size1_out(o)
                cols = f.size2_out(o)
                want = np.array(e[:, k * cols:(k + 1) * cols]).reshape(rows, cols)
                g = np.asarray(g).reshape(rows, cols)
                scale = max(np.abs(want).max(), 1e-3)
                assert np.abs(g - want).max() <= 1e-12 * scale, (fname, q)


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
