"""The MuJoCo fragments against the generated wire model: the independent check of H and G.

MuJoCo computes tendon lengths from its own kinematics (bodies, joints,
sites, pulley branches), so agreement at random poses means both models
describe the same robot. Every physical joint is set to ratio·master + offset
(for the continuum arm: equal-angle poses), as the estimator assumes.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from tests.conftest import BODY_MODULES

N_POSES = 1000


@pytest.fixture(scope="module")
def loaded(compiled):
    return compiled


def _model(generated, name: str) -> mujoco.MjModel:
    import json

    manifest = json.loads((generated / name / "manifest.json").read_text())
    assert manifest["mjcf"] == f"{name}.xml"
    assert manifest["mjcf"] in manifest["extra_files"]
    return mujoco.MjModel.from_xml_path(str(generated / name / manifest["mjcf"]))


def _joint_map(spec, model: mujoco.MjModel) -> list[tuple[int, int, float, float]]:
    """(qpos address, master index, ratio, offset) of every physical joint, from the spec."""
    index = {m.name: i for i, m in enumerate(spec.masters)}
    rows = []
    for link in spec.links:
        for j in link.joints:
            adr = model.jnt_qposadr[model.joint(j.name).id]
            rows.append((adr, index[j.master], j.ratio, j.offset))
    return rows


def _ten_j(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo keeps the tendon Jacobian sparse (structure in the model); densify it."""
    dense = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(dense, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr,
                            model.ten_J_colind)
    return dense


def _poses(spec, n: int, seed: int) -> np.ndarray:
    lo = np.array([m.lo for m in spec.masters])
    hi = np.array([m.hi for m in spec.masters])
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, len(lo)))


@pytest.mark.parametrize("name", BODY_MODULES)
def test_tendon_length_and_jacobian_match_generated(name, generated, loaded, specs):
    spec, module = specs[name], loaded[name]
    model = _model(generated, name)
    data = mujoco.MjData(model)
    rows = _joint_map(spec, model)
    assert model.nq == model.nv == len(rows), "every physical joint is its own MuJoCo dof"
    h_fn, g_fn = module["H"], module["G"]
    worst_h = worst_g = 0.0
    for q in _poses(spec, N_POSES, seed=sum(map(ord, name))):
        for adr, master, ratio, offset in rows:
            data.qpos[adr] = ratio * q[master] + offset
        mujoco.mj_fwdPosition(model, data)
        (h,) = h_fn(q)
        (g,) = g_fn(q)
        g = np.asarray(g).reshape(module.n_wires, module.n_masters)
        g_mj = np.zeros_like(g)
        ten_j = _ten_j(model, data)
        for adr, master, ratio, _ in rows:  # chain rule: dL/dq_master = Σ dL/dqpos · ratio
            g_mj[:, master] += ten_j[:, adr] * ratio
        worst_h = max(worst_h, float(np.abs(data.ten_length - h).max()))
        worst_g = max(worst_g, float(np.abs(g_mj - g).max()))
    assert worst_h <= 1e-9, f"{name}: |ten_length - H| up to {worst_h:.3g} m"
    assert worst_g <= 1e-7, f"{name}: |ten_J - G| up to {worst_g:.3g}"


@pytest.mark.parametrize("name", BODY_MODULES)
def test_fragment_joints_follow_the_description(name, generated, specs):
    """Ranges, springs, damping and masses reach MuJoCo in radians and SI units."""
    spec = specs[name]
    model = _model(generated, name)
    masters = {m.name: m for m in spec.masters}
    for link in spec.links:
        body = model.body(link.name)
        assert body.mass[0] == pytest.approx(link.mass_kg)
        np.testing.assert_allclose(body.ipos, link.com, atol=1e-12)
        for j in link.joints:
            jm = model.joint(j.name)
            m = masters[j.master]
            lo, hi = sorted((j.ratio * m.lo + j.offset, j.ratio * m.hi + j.offset))
            np.testing.assert_allclose(jm.range, [lo, hi], atol=1e-12)  # radians, not degrees
            assert jm.limited[0] == 1
            assert model.dof_damping[jm.dofadr[0]] == pytest.approx(j.damping)
            stiffness = j.spring.stiffness if j.spring else 0.0
            assert jm.stiffness[0] == pytest.approx(stiffness)
            if j.spring:
                assert model.qpos_spring[jm.qposadr[0]] == pytest.approx(j.spring.rest)
            numeric = model.numeric(f"dwd/joint/{j.name}").data
            assert list(numeric) == [list(masters).index(j.master), j.ratio, j.offset]
    # every wire is pull-only: control never below zero, force applied as −ctrl along the tendon
    for w in spec.wires:
        act = model.actuator(w.name)
        assert act.ctrlrange[0] == 0.0 and act.ctrlrange[1] > 0.0
        assert act.gear[0] == -1.0


def test_rigid_coupling_is_an_equality_and_assumed_is_not(generated, specs):
    """The parallel gripper's rack ties the jaws; continuum units and fingers move alone."""
    gripper = _model(generated, "parallel_gripper")
    assert gripper.neq == 1
    assert gripper.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert gripper.joint(gripper.eq_obj1id[0]).name == "jaw_right_j0"
    assert gripper.joint(gripper.eq_obj2id[0]).name == "jaw_left_j0"
    np.testing.assert_allclose(gripper.eq_data[0, :5], [0, 1, 0, 0, 0])
    for name in ("continuum_arm", "multi_finger_gripper", "rigid_arm"):
        assert _model(generated, name).neq == 0, name
    continuum = _model(generated, "continuum_arm")
    assert continuum.njnt == 21  # seven units × (pitch, yaw, extension), all independent


def test_pulley_branches_divide_by_divisor(generated):
    """One finger closing alone shortens the common wire by a third of its own branch."""
    model = _model(generated, "multi_finger_gripper")
    data = mujoco.MjData(model)
    mujoco.mj_fwdPosition(model, data)
    rest = data.ten_length[0]
    branch = model.tendon_adr[0]
    kinds = model.wrap_type[branch:branch + model.tendon_num[0]]
    assert list(kinds).count(mujoco.mjtWrap.mjWRAP_PULLEY) == 3
    assert kinds[0] == mujoco.mjtWrap.mjWRAP_PULLEY
    np.testing.assert_allclose(model.wrap_prm[branch + np.flatnonzero(
        kinds == mujoco.mjtWrap.mjWRAP_PULLEY)], 3.0)
    data.qpos[model.joint("f0_p0_j0").qposadr[0]] = 0.5
    mujoco.mj_fwdPosition(model, data)
    one = rest - data.ten_length[0]
    for f in (1, 2):
        data.qpos[model.joint(f"f{f}_p0_j0").qposadr[0]] = 0.5
    mujoco.mj_fwdPosition(model, data)
    three = rest - data.ten_length[0]
    assert one > 1e-4
    assert three == pytest.approx(3 * one, rel=1e-3)  # symmetric to the YAML's 6 digits


def test_fragment_is_deterministic(specs):
    from dwd_codegen.mjcf import fragment_xml

    for spec in specs.values():
        text = fragment_xml(spec)
        assert text == fragment_xml(spec)
        assert Path(spec.source).resolve().parent.as_posix() not in text  # no machine paths
