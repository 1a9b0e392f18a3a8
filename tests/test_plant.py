"""The MuJoCo plant behind dwd-sim: physics the controller cannot see, checked from outside.

Each test drives the plant as the firmware does (torques in, shaft states out)
and judges it by ground truth: wire tensions, joint angles, object positions.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dwd_sim.mujoco_plant import MujocoPlant, plant_factory
from dwd_sim.sim_config import SimConfig
from runtime.core.errors import ConfigError, RefusedCommand
from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS
from tests.plant_helpers import IDS, RADIUS, SIGN, TICK, engaged, make, path, run


@pytest.fixture(scope="module")
def cfg() -> SimConfig:
    # the plant against its description: the exact model (as built: test_sim_as_built.py)
    return SimConfig.load(None, "none")


def attach_speed(plant: MujocoPlant, speed_rad_s: float, seconds: float) -> list[float]:
    """ATTACH as the driver does it: low-gain velocity control in the winding direction."""
    times = []
    for _ in range(round(seconds / TICK)):
        _, velocity = plant.motor_state()
        plant.apply_torques(0.2 * (SIGN * speed_rad_s - velocity))
        plant.advance(TICK)
        times.append(plant.data.time)
        if plant.couplings.all_engaged:
            break
    return times


def test_slack_wire_has_zero_tension_and_never_pushes(generated, cfg):
    plant = make(generated, cfg)
    run(plant, [0, 0, 0, 0], 0.3)
    assert not plant.truth().path_tension_n.any()  # hangs slack
    plant.engage_all()
    forces = []
    run(plant, [30, 0, 0, 0], 0.5)
    assert path(plant.truth(), "s0") > 20.0
    for _ in range(600):  # now pay wire out: the motor unwinds, the wire must go slack
        plant.apply_torques(SIGN * RADIUS * np.array([-15.0, 0, 0, 0]))
        plant.advance(TICK)
        forces.append(plant.data.actuator_force[plant.model.actuator("wire_s0").id])
    assert max(forces) <= 0.0  # a wire never pushes
    assert path(plant.truth(), "s0") == 0.0
    assert path(plant.truth(), "s0", "path_wound_m") < -0.01  # paid out past the taut length


def test_radius_grows_as_wire_winds(cfg):
    """A layer of ten wraps adds one wire diameter: 0.1 mm per turn with the paper's pulley."""
    from dwd_sim.engagement import pulley_angle, winding_polycoef

    g = cfg.wire.growth_m_per_rad
    assert g * 2 * math.pi == pytest.approx(cfg.wire.diameter_m ** 2 / cfg.wire.pulley_width_m)
    c0, c1, c2 = winding_polycoef(RADIUS, g, -1, 3.0, 0.01)
    x = lambda theta: c0 + c1 * theta + c2 * theta ** 2  # noqa: E731
    assert x(3.0) == pytest.approx(0.01, abs=1e-15)  # engaging does not jump
    ten_turns = x(3.0 - 20 * math.pi) - x(3.0)  # sign −1: negative motor turns wind
    assert ten_turns > 10 * 2 * math.pi * RADIUS  # more than at a constant radius
    phi = pulley_angle(RADIUS, g, 0.01)
    assert RADIUS * phi + 0.5 * g * phi ** 2 == pytest.approx(0.01, rel=1e-12)


def test_same_seed_same_run_and_another_seed_differs(generated, cfg):
    def trace(seed):
        plant = make(generated, cfg, ee="parallel_gripper", seed=seed)
        attach_speed(plant, 3.0, 0.4)
        angles = []
        for k in range(300):
            plant.apply_torques(SIGN * RADIUS * (10 + 5 * math.sin(k * 0.02)))
            plant.advance(TICK)
            angles.append(plant.motor_state()[0])
        truth = plant.truth()
        return (np.array(angles), truth.module("rigid_arm").q_joint.tolist(),
                truth.path_tension_n.tolist())

    a, b, c = trace(7), trace(7), trace(8)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and a[2] == b[2]
    assert not np.array_equal(a[0], c[0])


def test_lock_step_bus_is_deterministic_for_a_seed(generated, cfg):
    """Through dwd-sim's unit: the same seed and frames give the same replies, bit for bit."""
    from dwd_sim.sim_unit import SimUnit
    from runtime.motors import protocol as p
    from runtime.motors.ranges import ranges_for

    def replies(seed):
        out = []
        unit = SimUnit(IDS, seed=seed, tick_s=TICK, emit=lambda _, frame: out.append(frame),
                       plant_factory=plant_factory(arm="rigid_arm", end_effector="parallel_gripper",
                                                   config=cfg, generated=generated))
        for cid in IDS:
            unit.receive(p.enable(cid, 0xFD))
        for k in range(400):  # ATTACH: velocity commands in the winding direction
            for cid, sign in zip(IDS, SIGN, strict=True):
                unit.receive(p.operation_control(cid, ranges_for("RS00"), kd=0.2,
                                                 velocity_rad_s=float(sign) * (2.0 + k * 0.01)))
        return [(f.arbitration_id, bytes(f.data)) for f in out], unit.plant.truth()

    (a, truth_a), (b, truth_b), (c, _) = replies(11), replies(11), replies(12)
    assert a == b
    np.testing.assert_array_equal(truth_a.module("rigid_arm").q_joint,
                                  truth_b.module("rigid_arm").q_joint)
    np.testing.assert_array_equal(truth_a.path_engaged, truth_b.path_engaged)
    assert a != c


def test_attach_and_detach_keep_what_stays(generated, cfg):
    plant = make(generated, cfg)
    plant.engage_all()
    run(plant, [25, 5, 5, 0], 1.0)
    arm_before = plant.truth().module("rigid_arm").q_joint.copy()
    assert abs(arm_before[0]) > 0.05  # it moved
    mujoco.mj_forward(plant.model, plant.data)  # the wire forces at this very state
    plant._refresh()  # (MuJoCo's are a step old, and so is the stiffness)
    mujoco.mj_forward(plant.model, plant.data)
    tension_before = plant.wire_tension_n()[:3]
    with pytest.raises(RefusedCommand):
        plant.attach("continuum_arm")
    plant.attach("parallel_gripper")
    truth = plant.truth()
    np.testing.assert_array_equal(truth.module("rigid_arm").q_joint, arm_before)  # exactly
    assert set(truth.modules) == {"rigid_arm", "parallel_gripper"}
    np.testing.assert_allclose(plant.wire_tension_n()[:3], tension_before, atol=1e-6)
    assert all(engaged(truth, f"s{s}") for s in range(4))
    assert not engaged(truth, "ee")  # the new detacher path starts unengaged
    plant.detach("end_effector")
    assert set(plant.truth().modules) == {"rigid_arm"}
    plant.detach("arm")
    truth = plant.truth()
    assert truth.modules == {} and truth.paths == ()
    with pytest.raises(RefusedCommand):
        plant.attach("parallel_gripper")  # needs an arm to mount on
    velocity = truth.motor_velocity_rad_s.copy()
    run(plant, [5, 5, 5, 5], 0.1)  # nothing attached: each rotor spins up on its own inertia
    gained = SIGN * (plant.truth().motor_velocity_rad_s - velocity)
    assert gained.min() > 0.5 * (5 * RADIUS - 0.03) / cfg.motor.rotor_inertia_kg_m2 * 0.1 * 0.5


def test_a_change_compiled_ahead_is_the_change_compiled_in_place(generated, cfg):
    """`build_for` compiles the next assembly before the hand takes the plant's lock; put on
    with it, the plant runs exactly as one that compiled the change itself (a refused change
    compiles nothing and is refused by the change, as before)."""
    a, b = make(generated, cfg), make(generated, cfg)
    for p in (a, b):
        p.engage_all()
        run(p, [25, 5, 5, 0], 0.2)
    assert a.build_for("attach", "continuum_arm") is None  # an arm is on already
    assert a.build_for("detach", "parallel_gripper") is None  # not attached
    a.attach("parallel_gripper", a.build_for("attach", "parallel_gripper"))
    b.attach("parallel_gripper")
    for p in (a, b):
        run(p, [25, 5, 5, 10], 0.2)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    a.detach("end_effector", a.build_for("detach", "parallel_gripper"))
    b.detach("end_effector")
    for p in (a, b):
        run(p, [25, 5, 5, 0], 0.2)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    stale = a.build_for("detach", "rigid_arm")
    a.attach("parallel_gripper")  # the world changed since: the stale build is not used
    a.detach("end_effector", stale)
    assert set(a.truth().modules) == {"rigid_arm"}


@pytest.mark.parametrize("module", BODY_MODULES)
def test_plant_wire_length_is_the_modules_h(generated, cfg, compiled, module):
    """Composed, loaded and moved, the plant's wires still measure exactly the module's H.

    Against the module's own fragment set to the true joints (every module), and
    against the generated H where the joints agree with their masters.
    """
    ee = compiled[module].kind == "end_effector"
    plant = make(generated, cfg, arm=ARMS[0] if ee else module, ee=module if ee else None)
    plant.engage_all()
    run(plant, [20, 8, 12, 15], 0.8)
    truth = plant.truth().module(module)
    assert truth.names.wires == tuple(w.name for w in compiled[module].body.wires)
    assert truth.names.joints == compiled[module].body.joint_names
    assert np.all(truth.wire_tension_n > 0)
    alone = mujoco.MjModel.from_xml_path(str(generated / module / f"{module}.xml"))
    data = mujoco.MjData(alone)
    for name, value in zip(truth.names.joints, truth.q_joint, strict=True):
        data.qpos[alone.joint(name).qposadr[0]] = value
    mujoco.mj_fwdPosition(alone, data)
    own = [data.ten_length[alone.tendon(w).id] for w in truth.names.wires]
    np.testing.assert_allclose(truth.wire_length_m, own, atol=1e-9)
    (q_joint,) = compiled[module]["joints"](truth.q_master)
    if np.allclose(q_joint, truth.q_joint, atol=1e-9):
        (h,) = compiled[module]["H"](truth.q_master)
        np.testing.assert_allclose(truth.wire_length_m, h, atol=1e-9)


def _has_free_slaves(spec) -> bool:
    """A master that moves several joints only by the estimator's assumption (not a linkage)."""
    count: dict[str, int] = {}
    for link in spec.links:
        for joint in link.joints:
            if joint.coupling == "assumed":
                count[joint.master] = count.get(joint.master, 0) + 1
    return any(n > 1 for n in count.values())


@pytest.mark.parametrize("module", BODY_MODULES)
def test_joints_that_share_a_master_move_on_their_own(generated, cfg, specs, module):
    """The estimator's equal-angle assumption is a model error: the joints do not agree."""
    if not _has_free_slaves(specs[module]):
        pytest.skip(f"{module}: every master moves one joint (or a rigid linkage)")
    ee = specs[module].kind == "end_effector"
    plant = make(generated, cfg, arm=ARMS[0] if ee else module, ee=module if ee else None)
    plant.engage_all()
    run(plant, [40, 5, 5, 30], 1.0)
    truth = plant.truth().module(module)
    spread = [np.ptp(truth.joint_as_master[np.array(truth.names.joint_master) == k])
              for k in range(len(truth.names.masters))]
    assert max(spread) > 0.05 * max(np.abs(truth.q_master).max(), 1e-3)


def test_encoder_is_quantised_and_late(generated, cfg):
    plant = make(generated, cfg, arm=None)
    states = []
    for _ in range(20):
        plant.apply_torques(np.full(4, 1.0))
        plant.advance(TICK)
        states.append(plant.data.qpos[plant.rotors.qpos_adr].copy())
    angle, _ = plant.motor_state()
    step = 2 * math.pi / cfg.motor.encoder_counts_per_rev
    np.testing.assert_allclose(angle / step, np.round(angle / step), atol=1e-6)
    # 0.5 ms late at a 1 ms tick: strictly between the last two true states
    assert np.all((angle - states[-2]) > 10 * step) and np.all((states[-1] - angle) > 10 * step)


def test_grasp_lift_and_release_the_box(generated, cfg):
    plant = make(generated, cfg, ee="parallel_gripper")
    plant.engage_all()
    run(plant, [0, 0, 0, 0], 0.3)
    box = plant.truth().objects.index("box")
    start = plant.truth().object_pos_m[box]
    run(plant, [0, 0, 0, 40], 0.8)  # close on the box, still on its pedestal
    assert not plant.truth().held[box]  # touching the pedestal too
    run(plant, [40, 0, 0, 40], 1.5)  # w_a swings the arm up: the box comes along
    truth = plant.truth()
    grasp = plant.data.site_xpos[plant.model.site("ee/grasp").id]
    assert truth.held[box]
    assert truth.object_pos_m[box, 2] > start[2] + 0.1
    assert np.linalg.norm(truth.object_pos_m[box] - grasp) < 0.03
    run(plant, [40, 0, 0, 0], 0.8)  # open: it drops
    truth = plant.truth()
    assert not truth.held[box]
    assert truth.object_pos_m[box, 2] < start[2]


@pytest.mark.parametrize("arm,ee", [(a, e) for a in ARMS for e in END_EFFECTORS])
def test_objects_stand_in_reach_untouched(generated, cfg, arm, ee):
    """The box waits in the open gripper at rest; the cylinder stands clear of it."""
    plant = make(generated, cfg, arm=arm, ee=ee)
    start = plant.truth().object_pos_m
    run(plant, [0, 0, 0, 0], 0.4)
    truth = plant.truth()
    np.testing.assert_allclose(truth.object_pos_m, start, atol=1e-3)
    grasp = plant.data.site_xpos[plant.model.site("ee/grasp").id]
    box = truth.objects.index("box")
    assert np.linalg.norm(truth.object_pos_m[box] - grasp) < 5e-3  # the stops give a little
    assert not truth.held.any()


def test_three_fingers_grasp_and_the_continuum_arm_lifts(generated, cfg):
    plant = make(generated, cfg, arm="continuum_arm", ee="multi_finger_gripper")
    plant.engage_all()
    run(plant, [0, 0, 0, 60], 1.0)  # close the fingers on the box at the rest pose
    box = plant.truth().objects.index("box")
    start = plant.truth().object_pos_m[box]
    for k in range(1000):  # all three wires, over a second: the units compress, the hand rises
        run(plant, [5 + 75 * k / 1000] * 3 + [60], TICK)  # (a step would shake the box out)
    run(plant, [80, 80, 80, 60], 0.3)
    truth = plant.truth()
    assert truth.held[box]
    assert truth.object_pos_m[box, 2] > start[2] + 0.03
    grasp = plant.data.site_xpos[plant.model.site("ee/grasp").id]
    assert np.linalg.norm(truth.object_pos_m[box] - grasp) < 0.03


def test_winding_heats_with_current(generated, cfg):
    """I²R heating: a stalled motor at rated torque warms its winding toward ~50 K over minutes."""
    plant = make(generated, cfg)
    plant.engage_all()
    th = cfg.motor.thermal
    torque = np.array([0.0, -5.0, 0.0, 0.0])  # m2 winds w_b: the arm against its stops holds it
    seconds = 10.0
    for _ in range(round(seconds / 0.01)):
        plant.apply_torques(torque)
        plant.advance(0.01)
    assert abs(plant.truth().motor_velocity_rad_s[1]) < 0.05  # stalled: all of it is current
    rise = (5.0 / th.torque_constant_nm_a) ** 2 * th.winding_resistance_ohm * (
        th.thermal_resistance_k_w)
    expected = rise * (1 - math.exp(-seconds / th.time_constant_s))
    temperature = plant.motor_temperature_c()
    assert temperature[1] - th.ambient_c == pytest.approx(expected, rel=0.05)
    assert np.abs(temperature[[0, 2, 3]] - th.ambient_c).max() < 0.05 * expected


@pytest.mark.slow
def test_real_time_clock_keeps_up_and_reports_its_lag(generated, cfg):
    import time

    import can

    factory = plant_factory(arm="rigid_arm", config=cfg, generated=generated)
    with can.Bus(interface="dwd-sim-inproc", channel="test-plant-rt", clock="realtime",
                 tick_s=0.002, plant_factory=factory, ignore_config=True) as bus:
        time.sleep(1.0)
        lag = bus.unit.plant.realtime_lag_s()
        simulated = bus.unit.time_s
    assert 0.8 < simulated < 1.1
    assert abs(lag) < 0.1


def test_sim_config_overrides_key_by_key(tmp_path):
    override = tmp_path / "sim.yaml"
    override.write_text("wdu: {friction_n: 16.0, friction_per_tension: 0.0}\n"
                        "motor: {thermal: {ambient_c: 40.0}}\n")
    cfg = SimConfig.load(override)
    assert cfg.wdu.friction_n == 16.0 and cfg.motor.thermal.ambient_c == 40.0
    assert cfg.wdu.pulley_inertia_kg_m2 == SimConfig.load().wdu.pulley_inertia_kg_m2
    override.write_text("wire: {stifness_n: 1.0}\n")
    with pytest.raises(ConfigError, match=r"wire\.stifness_n"):
        SimConfig.load(override)
    with pytest.raises(ConfigError, match="timestep_s"):
        SimConfig.load({"physics": {"timestep_s": 0.002}})  # physics must run at ≥ 1 kHz
    with pytest.raises(ConfigError, match="update_period_s"):
        SimConfig.load({"physics": {"update_period_s": 0.0007}})  # whole physics steps
    with pytest.raises(ConfigError, match="radius_growth"):
        SimConfig.load({"wire": {"radius_growth": "no"}})


def test_plant_behind_dwd_sim_with_the_driver(generated, cfg):
    """Plugged into SimBus, the driver sees the plant's motors: same angles, turned by torque."""
    import can

    from dwd_sim.assembly import ModuleFiles
    from runtime.motors.config import MotorUnitConfig
    from runtime.motors.driver import MotorUnitDriver

    unit = MotorUnitConfig.from_params(ModuleFiles.read(generated, "motor_unit").params)
    factory = plant_factory(arm="rigid_arm", config=cfg, generated=generated)
    with can.Bus(interface="dwd-sim-inproc", channel="test-plant", clock="lockstep", seed=4,
                 tick_s=TICK, plant_factory=factory, ignore_config=True) as bus:
        plant = bus.unit.plant
        assert isinstance(plant, MujocoPlant)
        plant.engage_all()
        with MotorUnitDriver(bus, unit) as driver:
            torque = SIGN * RADIUS * np.array([15.0, 15.0, 15.0, 0.0])  # s3 drives nothing
            for _ in range(300):
                # a reply reports the shaft before its command acts, as the encoder saw it
                # (quantised, feedback_latency_s earlier), in the frame's uint16
                encoder, _ = plant.motor_state()
                result = driver.tick_torques(torque.tolist())
            truth = plant.truth()
            assert truth.motors == tuple(m.name for m in unit.motors)
            lsb = unit.motors[0].ranges.lsb("position")
            for fb, angle in zip(result.feedback, encoder, strict=True):
                assert fb.position_rad == pytest.approx(angle, abs=lsb)
            assert truth.path_tension_n[:3].min() > 8.0
            assert bus.unit.time_s == pytest.approx(plant.data.time)
