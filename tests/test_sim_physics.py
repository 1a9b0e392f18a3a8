"""The simulator's physics, each measured as a test bench measures it (issue: simulator physics).

Feature travel under load, wire stretch against F·L/EA, the friction band at a
slow and a fast ramp, ATTACH at every host rate, the calibration pose, and the
motor's reported torque against the true tension. Modules come from the
morphologies folder.
"""

from __future__ import annotations

import dataclasses
import math

import can
import numpy as np
import pytest

from dwd_sim import measure
from dwd_sim.assembly import ModuleFiles
from dwd_sim.mujoco_plant import plant_factory
from dwd_sim.sim_config import SimConfig
from runtime.motors.config import MotorUnitConfig
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import DriveMode, MotorCommand
from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS

BOWDEN_M = 0.55  # given explicitly, so the expected free length needs nothing from the plant


@pytest.fixture(scope="module")
def cfg() -> SimConfig:
    # the plant against its description: the exact model (as built: test_sim_as_built.py)
    return SimConfig.load({"wire": {"bowden_length_m": BOWDEN_M}}, "none")


def _paths(generated) -> list[tuple[str, int, str | None]]:
    """(module, wire index, the arm it needs or None) for every wire of every module."""
    out = []
    for module in BODY_MODULES:
        files = ModuleFiles.read(generated, module)
        arm = ARMS[0] if files.kind == "end_effector" else None
        out += [(module, w, arm) for w in range(len(files.params["wires"]))]
    return out


def _stop_arm(specs) -> tuple[str, int]:
    """An arm calibrated on its stops and its wire that holds it there (the strongest)."""
    for arm in ARMS:
        cal = specs[arm].calibration
        if cal.method == "joint_limit":
            return arm, int(np.argmax(cal.tension_n))
    pytest.skip("no arm calibrates against its joint limits")


@pytest.mark.parametrize("module", BODY_MODULES)
def test_an_engaged_feature_is_a_rigid_lock(generated, cfg, module):
    """Motor-to-pulley travel from slack to 450 N: under 0.5 mm plus the declared play."""
    files = ModuleFiles.read(generated, module)
    arm = ARMS[0] if files.kind == "end_effector" else None
    r_mm = MotorUnitConfig.from_params(ModuleFiles.read(generated, "motor_unit").params
                                       ).winding_radius_m * 1e3
    play_mm = (cfg.arm_ee if arm else cfg.motor_arm).backlash_rad * r_mm
    for wire in range(len(files.params["wires"])):
        travel, tension = measure.feature_travel_mm(cfg, generated, module, wire, arm)
        assert tension > 400.0, (module, wire, tension)
        assert travel < 0.5 + play_mm, (module, wire, travel)


@pytest.mark.parametrize("backlash", [0.005, 0.0])
def test_the_feature_has_its_declared_play(generated, backlash):
    """The motor turned back, its wire slack: it turns through the play before the pulley."""
    cfg = SimConfig.load({"engage": {"motor_arm": {"backlash_rad": backlash}},
                          "wire": {"slack_at_attach_m": 0.02}}, "none")
    for arm in ARMS:
        assert measure.feature_play_rad(cfg, generated, arm) == pytest.approx(backlash, abs=5e-4)


@pytest.mark.parametrize("module,wire,arm", [pytest.param(*p, id=f"{p[0]}-{p[1]}")
                                             for p in _paths(measure.Path("generated"))])
def test_wire_stretch_is_f_l_over_ea_of_the_real_path(generated, cfg, module, wire, arm):
    """Between 10 N and 110 N: relay + the path's H(q) + (an end-effector's) Bowden."""
    s = measure.wire_stretch(cfg, generated, module, wire, arm=arm)
    outside = cfg.wire.relay_length_m + (BOWDEN_M if arm else 0.0)
    assert s.tension_n[1] - s.tension_n[0] > 80.0
    assert s.ratio(cfg.wire.axial_stiffness_n, outside) == pytest.approx(1.0, rel=0.05)


@pytest.mark.parametrize("module", BODY_MODULES)
def test_an_inextensible_wire_hardly_stretches(generated, cfg, module):
    """Wire stretch switched off: a twentieth of the real wire's at most (a constraint's give)."""
    # (the rope's impedance: see dwd_sim/assembly.py ROPE_SOLIMP)
    rope = SimConfig.load({"wire": {"axial_stiffness_n": None, "bowden_length_m": BOWDEN_M}},
                          "none")
    arm = ARMS[0] if module in END_EFFECTORS else None
    s = measure.wire_stretch(rope, generated, module, 0, arm=arm)
    assert s.tension_n[1] - s.tension_n[0] > 80.0  # the rope still pulls
    outside = cfg.wire.relay_length_m + (BOWDEN_M if arm else 0.0)
    assert abs(s.ratio(cfg.wire.axial_stiffness_n, outside)) < 1 / 20


def test_the_friction_band_is_the_papers_at_a_slow_and_a_fast_ramp(generated, specs):
    """The paper: ±16 N over a 0 → 450 → 0 N cycle of 60 s; the same at 6 s."""
    arm, wire = _stop_arm(specs)
    cfg = SimConfig.load(None, "none")
    slow = measure.friction_band_n(cfg, generated, arm, wire, 60.0)
    fast = measure.friction_band_n(cfg, generated, arm, wire, 6.0)
    assert slow == pytest.approx(16.0, abs=3.0)
    assert fast == pytest.approx(16.0, abs=3.0)
    assert abs(slow - fast) < 1.0  # a property of the unit, not of the speed


def test_without_wdu_and_gearbox_friction_there_is_no_band(generated, specs):
    arm, wire = _stop_arm(specs)
    cfg = SimConfig.load({"wdu": {"friction_n": 0, "friction_per_tension": 0},
                          "motor": {"coulomb_nm": 0}}, "none")
    assert abs(measure.friction_band_n(cfg, generated, arm, wire, 6.0)) < 1.0


@pytest.mark.parametrize("rate_hz", [50, pytest.param(100, marks=pytest.mark.slow), 500,
                                     pytest.param(1000, marks=pytest.mark.slow)])
def test_attach_engages_at_every_host_rate(generated, rate_hz):
    """The firmware's velocity loop runs at its own rate: a 50 Hz host cannot unsettle it."""
    cfg = dataclasses.replace(SimConfig.load(None, "none"), objects=())
    arm = ARMS[0]
    factory = plant_factory(arm=arm, config=cfg, generated=generated)
    speed = 2.0
    with can.Bus(interface="dwd-sim-inproc", channel=f"attach-{rate_hz}", clock="lockstep", seed=2,
                 tick_s=1.0 / rate_hz, plant_factory=factory, ignore_config=True) as bus:
        plant = bus.unit.plant
        unit = MotorUnitConfig.from_params(plant.motor_unit.params)
        commands = [MotorCommand.for_mode(DriveMode.ATTACH, velocity_rad_s=m.sign * speed)
                    for m in unit.motors]
        fastest = 0.0
        with MotorUnitDriver(bus, unit) as driver:
            while not plant.couplings.all_engaged and bus.unit.time_s < 12.0:
                result = driver.tick(commands)
                fastest = max(fastest, float(np.abs(result.velocities_rad_s()).max()))
        assert plant.couplings.all_engaged, f"{rate_hz} Hz: not engaged after 12 s"
        assert fastest < 1.2 * speed  # the velocity loop held: no run-away to the no-load speed


@pytest.mark.parametrize("module", BODY_MODULES)
def test_calibration_ends_at_q0(generated, specs, module):
    """Every module from the pose it was attached in; one on its stops also from elsewhere."""
    cfg = SimConfig.load(None, "none")
    arm = ARMS[0] if module in END_EFFECTORS else None
    tol = np.array([0.01 if m.type == "revolute" else 0.0005 for m in specs[module].masters])
    assert np.all(measure.calibration_error(cfg, generated, module, arm, None) < tol)
    on_stops = all(q in (m.lo, m.hi) for m, q in zip(specs[module].masters,
                                                     specs[module].calibration.q0, strict=True))
    displaced = measure.calibration_error(cfg, generated, module, arm, 30.0)
    # at a gravity pose the Wire Detach Units' friction leaves a dead band about it
    assert np.all(displaced < (1.0 if on_stops else 2.0) * tol), displaced


def test_the_reported_torque_is_the_motors_and_the_tension_shows_in_feedback(generated):
    """Steady: torque/r is the wire's tension within the friction; a 100 ↔ 450 N step: the
    wire overshoots the command, and torque minus the rotor's inertial torque shows it."""
    cfg = dataclasses.replace(SimConfig.load(None, "none"), objects=())
    arm = ARMS[-1]
    factory = plant_factory(arm=arm, config=cfg, generated=generated)
    tick = 0.002
    with can.Bus(interface="dwd-sim-inproc", channel="torque-truth", clock="lockstep", seed=1,
                 tick_s=tick, plant_factory=factory, ignore_config=True) as bus:
        plant = bus.unit.plant
        plant.engage_all()
        unit = MotorUnitConfig.from_params(plant.motor_unit.params)
        sign = np.array([m.sign for m in unit.motors], dtype=float)
        r = unit.winding_radius_m
        wires = plant.truth().module(arm).names
        motors = [next(k for k, m in enumerate(unit.motors) if m.name == n)
                  for n in wires.wire_motor]
        paths = [plant.truth().paths.index(p) for p in wires.wire_path]
        with MotorUnitDriver(bus, unit) as driver:
            steady = np.zeros(4)
            steady[motors] = 40.0
            for _ in range(round(1.5 / tick)):
                result = driver.tick_torques(list(sign * r * steady))
            truth = plant.truth()
            reported = sign[motors] * result.torques_nm()[motors] / r
            band = (cfg.wdu.friction_n + cfg.wdu.friction_per_tension * 40.0
                    + cfg.motor.coulomb_nm / r)
            np.testing.assert_allclose(truth.path_tension_n[paths], reported, atol=band + 0.5)

            k, inertia = motors[0], cfg.motor.rotor_inertia_kg_m2
            true_peak = est_peak = -math.inf
            last = None
            for n in range(round(0.6 / tick)):
                steady[k] = 450.0 if (n * tick) % 0.2 < 0.1 else 100.0
                result = driver.tick_torques(list(sign * r * steady))
                fb = result.feedback[k]
                if last is not None:  # the reply's shaft: one tick before its command acts
                    accel = (fb.velocity_rad_s - last.velocity_rad_s) / tick
                    est = sign[k] * (last.torque_nm - inertia * accel) / r
                    est_peak = max(est_peak, est)
                last = fb
                true_peak = max(true_peak, plant.truth().path_tension_n[paths[0]])
                assert sign[k] * fb.torque_nm / r <= 450.0 + 0.1  # Kt·iq: the command, capped
        assert true_peak > 480.0  # the rotor's inertia overshoots the step on a stiff wire
        assert est_peak == pytest.approx(true_peak, abs=40.0)  # ... and feedback sees it


# ----------------------------------------------------------------------------- realism switches


def _winding(generated, cfg: SimConfig, turns: float) -> tuple[float, float]:
    """Wound length and the motor's winding angle after turning the arm's unloaded Bowden
    pulley (no end-effector: nothing pulls on it) this many turns at 20 rad/s."""
    b = measure.Bench(dataclasses.replace(cfg, objects=()), generated, ARMS[0])
    p = b.plant
    p.engage_all()
    unit = b.unit
    bowden = p.paths.names[p.paths.bowden]
    motor = next(k for k, m in enumerate(unit.motors) if m.name == p.layout.path(bowden).motor)
    start_x = float(p.data.qpos[p.paths.spool_q[p.paths.bowden]])
    start_theta = float(p.truth().motor_angle_rad[motor])
    while b.sign[motor] * (p.truth().motor_angle_rad[motor] - start_theta) < turns * 2 * math.pi:
        _, velocity = p.motor_state()
        torque = np.zeros(4)
        torque[motor] = 0.3 * (b.sign[motor] * 20.0 - velocity[motor])
        p.apply_torques(torque)
        p.advance(measure.TICK_S)
    return (float(p.data.qpos[p.paths.spool_q[p.paths.bowden]]) - start_x,
            b.sign[motor] * (float(p.truth().motor_angle_rad[motor]) - start_theta))


def test_radius_growth_winds_more_per_turn_and_switches_off(generated):
    r = MotorUnitConfig.from_params(ModuleFiles.read(generated, "motor_unit").params
                                    ).winding_radius_m
    grown, angle = _winding(generated, SimConfig.load(None, "none"), 5.0)
    assert grown > r * angle * 1.001  # the layers: more wire per turn as it winds
    cfg = SimConfig.load({"wire": {"radius_growth": False}}, "none")
    flat, angle = _winding(generated, cfg, 5.0)
    # an unloaded pulley floats anywhere inside the feature's play
    assert abs(flat - r * angle) <= cfg.motor_arm.backlash_rad * r + 2e-6


@pytest.mark.parametrize("counts,latency", [(None, 0.0), (163840, 0.0005)])
def test_quantisation_and_latency_switch_off(generated, counts, latency):
    cfg = SimConfig.load({"motor": {"encoder_counts_per_rev": counts,
                                    "feedback_latency_s": latency}}, "none")
    b = measure.Bench(cfg, generated, ARMS[0])
    states = []
    for _ in range(20):
        b.plant.apply_torques(np.full(4, 1.0))
        b.plant.advance(measure.TICK_S)
        states.append(b.plant.truth().motor_angle_rad.copy())
    angle, _ = b.plant.motor_state()
    if counts is None:
        np.testing.assert_array_equal(angle, states[-1])  # exact and current
    else:
        step = 2 * math.pi / counts
        np.testing.assert_allclose(angle / step, np.round(angle / step), atol=1e-6)
        assert np.all(angle < states[-1] - 10 * step)  # sampled before the tick's end


# ----------------------------------------------------------------------------- the command


def test_characterise_refuses_a_bad_sim_config_in_one_line(tmp_path):
    import subprocess
    import sys

    from tests.conftest import ROOT

    bad = tmp_path / "sim.yaml"
    bad.write_text("wire: {stifness_n: 1}\n")
    for extra in (["--sim-config", str(bad)], ["--sim-config", str(tmp_path / "none.yaml")]):
        run = subprocess.run([sys.executable, "-m", "dwd_sim", "characterise", *extra],
                             cwd=ROOT, capture_output=True, text=True)
        assert run.returncode == 2 and "Traceback" not in run.stderr
        (line,) = run.stderr.strip().splitlines()
        assert line.startswith("dwd sim characterise: ")


@pytest.mark.slow
def test_characterise_json_has_every_figure(generated):
    import json
    import subprocess
    import sys

    from tests.conftest import ROOT

    run = subprocess.run([sys.executable, "-m", "dwd_sim", "characterise", "--json",
                          "--generated", str(generated)], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    r = json.loads(run.stdout)
    assert r["feature_travel_mm_at_450n"] < 0.5
    assert all(v == pytest.approx(1.0, rel=0.05) for v in r["wire_stretch_ratio"].values())
    assert set(r["wire_stretch_ratio"]) == {f"{m}/{w['name']}" for m in BODY_MODULES
                                            for w in ModuleFiles.read(generated, m).params[
                                                "wires"]}
    assert all(abs(v - 16.0) <= 3.0 for v in r["friction_band_n"].values())
    assert set(r["friction_band_n"]) == {"ramp_6s", "ramp_60s"}
    assert set(r["engage_s"]) == {"motor_arm", "arm_ee"}
    assert set(r["calibration_error"]) == set(BODY_MODULES)
    assert r["realtime_factor"] and r["truth_us_per_call"]
