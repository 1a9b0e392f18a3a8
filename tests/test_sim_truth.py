"""Ground truth: arrays in the manifests' orders that match the generated functions exactly."""

from __future__ import annotations

import numpy as np
import pytest

from dwd_sim.assembly import ARM, EE
from dwd_sim.mujoco_plant import MujocoPlant
from dwd_sim.sim_config import SimConfig
from tests.conftest import ARMS, BODY_MODULES

IDS = (1, 2, 3, 4)


def _plant(generated, compiled, module: str) -> tuple[MujocoPlant, str]:
    ee = compiled[module].kind == "end_effector"
    plant = MujocoPlant.create(SimConfig.load(), generated, IDS, np.random.default_rng(0),
                               arm=ARMS[0] if ee else module, end_effector=module if ee else None)
    return plant, EE if ee else ARM


@pytest.mark.parametrize("module", BODY_MODULES)
def test_truth_at_a_pose_is_what_the_generated_functions_give(generated, compiled, module):
    """Joints set where the masters put them: masters, H and points exactly the generated."""
    plant, prefix = _plant(generated, compiled, module)
    body = compiled[module].body
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = body.q_lo + (body.q_hi - body.q_lo) * rng.random(len(body.masters))
        (q_joint,) = compiled[module]["joints"](q)
        for name, value in zip(body.joint_names, q_joint, strict=True):
            plant.data.qpos[plant.model.joint(prefix + name).qposadr[0]] = value
        plant.data.time += 1.0  # the positions are brought up to date per instant
        truth = plant.truth().module(module)
        np.testing.assert_allclose(truth.q_master, q, atol=1e-12)
        np.testing.assert_allclose(truth.q_joint, q_joint, atol=1e-12)
        np.testing.assert_allclose(truth.joint_as_master, q[list(truth.names.joint_master)],
                                   atol=1e-12)
        (h,) = compiled[module]["H"](q)
        np.testing.assert_allclose(truth.wire_length_m, h, atol=1e-9)
        (points,) = compiled[module]["points"](q)
        np.testing.assert_allclose(plant.points(module), points, atol=1e-9)


@pytest.mark.parametrize("module", BODY_MODULES)
def test_truth_names_follow_the_manifests(generated, compiled, module):
    plant, _ = _plant(generated, compiled, module)
    truth = plant.truth()
    names = truth.module(module).names
    body = compiled[module].body
    unit = compiled["motor_unit"].unit
    assert truth.motors == tuple(m.name for m in unit.motors)
    assert names.masters == body.master_names and names.joints == body.joint_names
    assert names.wires == tuple(w.name for w in body.wires)
    assert names.points == body.point_names
    slot = {w.name: w.slot for w in body.wires}
    for wire, path, motor in zip(names.wires, names.wire_path, names.wire_motor, strict=True):
        if slot[wire] is None:  # an end-effector's wire: through the arm's Bowden slot
            arm = compiled[ARMS[0]].body.ee_mount.wire_slot
            assert path == "ee" and motor == unit.motors[unit.motor_of_slot(arm)].name
        else:
            assert path == f"s{slot[wire]}" and motor == unit.motors[unit.motor_of_slot(
                slot[wire])].name
    assert not truth.module(module).engaged.any()
    plant.engage_all()
    assert plant.truth().module(module).engaged.all()
    with pytest.raises(KeyError, match="not attached"):
        truth.module("no_such_module")


def test_truth_through_the_bus_world(generated):
    import can

    with can.Bus(interface="dwd-sim-inproc", channel="truth-world", plant="mujoco",
                 generated=str(generated), ignore_config=True) as bus:
        assert bus.world.truth().modules == {}
        bus.world.attach(ARMS[0])
        truth = bus.world.truth()
        assert set(truth.modules) == {ARMS[0]}
        assert bus.world.points(ARMS[0]).shape == (3, len(truth.module(ARMS[0]).names.points))
        plant = bus.unit.plant
        for k, name in enumerate(truth.objects):
            np.testing.assert_allclose(truth.object_pos_m[k],
                                       plant.data.xpos[plant.model.body(f"object_{name}").id])
        assert truth.held.dtype == bool and truth.held.shape == (len(truth.objects),)
        np.testing.assert_array_equal(truth.motor_angle_rad,
                                      plant.data.qpos[plant.truth_index.rotor_q])


def test_the_world_reads_the_truth_once_per_instant(generated):
    """Two readers at one instant share one read; a step or a hand's change reads anew."""
    import can

    with can.Bus(interface="dwd-sim-inproc", channel="truth-once", plant="mujoco",
                 generated=str(generated), ignore_config=True) as bus:
        world, plant = bus.world, bus.unit.plant
        world.attach(ARMS[0])
        first = world.truth()
        assert world.truth() is first
        plant.advance(0.002)
        stepped = world.truth()
        assert stepped is not first and set(stepped.modules) == {ARMS[0]}
        world.slip_wire(ARMS[0], compiled_wire(generated), 0.01)
        assert world.truth() is not stepped


def compiled_wire(generated) -> str:
    from runtime.model.module import CompiledModule

    with CompiledModule.load(generated / ARMS[0]) as m:
        return m.body.wires[0].name
