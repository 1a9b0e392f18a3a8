"""The motors' own damping in CONTROL: the MIT command's velocity set-point and Kd.

The step outputs, per wire, the motor speed of the planned motion (corrected
towards it) and the Kd the motor damps deviations from it with; the CONTROL
state sends them with the torque. Checked on the simulator against what the
motors actually do, and in the description's validation.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwd_lab.fault_suite import fault_sim_config
from runtime.operator.commands import execute
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, END_EFFECTORS, GENERATED
from tests.shared_robot import make_ready
from tests.test_spec_checks import only, original, problems_of

pytestmark = pytest.mark.usefixtures("generated")


@pytest.mark.parametrize("arm", ARMS)
def test_the_set_point_is_the_speed_the_motors_then_turn_at(arm, compiled):
    """During a move every wire's motor turns at about the commanded set-point, sign and
    size; the command carries the description's Kd; held still, the set-point is ~0."""
    kd = compiled[arm].body.control.motor_kd_nm_s_rad
    if kd == 0.0:  # the set-point is then only sent, never acted on
        pytest.skip(f"{arm}: control.motor_kd_nm_s_rad is 0 (no motor-side damping)")
    with open_session(RunOptions(bus="sim", generated=GENERATED,
                                 sim_config=fault_sim_config()), []) as s:
        make_ready(s, arm)  # its own robot: the move starts from the calibration pose
        _move_and_watch(s, s.robot.get(arm), kd)


def _move_and_watch(s, m, kd: float) -> None:
    arm = m.name
    idx = list(m.wiring.motor_index)
    sent, turned = [], []

    def observe(t_s, result):
        if m.move is not None:
            sent.append([s.robot.commands[i].velocity_rad_s for i in idx])
            turned.append([result.feedback[i].velocity_rad_s for i in idx])
            assert all(s.robot.commands[i].kd_nm_s_rad == kd for i in idx)

    s.loop.observers.append(observe)
    lo, hi = m.body.q_lo, m.body.q_hi
    execute(s, "target " + " ".join(f"{v:.6f}" for v in lo + 0.7 * (hi - lo)))
    execute(s, f"wait settled {arm} 10")
    s.advance(0.5)
    sent_a, turned_a = np.array(sent[:-2]), np.array(turned[2:])  # sent next tick, seen after
    moving = np.abs(sent_a) > 0.2 * np.abs(sent_a).max(axis=0)
    assert moving.sum() > 20
    assert np.corrcoef(sent_a[moving], turned_a[moving])[0, 1] > 0.9
    ratio = np.median(turned_a[moving] / sent_a[moving])
    assert 0.7 < ratio < 1.3, ratio
    held = [s.robot.commands[i].velocity_rad_s for i in idx]
    assert np.max(np.abs(held)) < 0.05 * np.abs(sent_a).max()


@pytest.mark.parametrize("ee", END_EFFECTORS)
def test_a_grasp_sends_the_tension_damped_about_zero_speed(ee, shared_robot):
    """Tension mode plans no motion (velocity 0); a grasp's motor damps about standing still
    (`grasp_kd_nm_s_rad`), so the closing creeps onto the object instead of ramming it."""
    s = shared_robot.ready(ARMS[0], ee)
    e = s.robot.get(ee)
    execute(s, f"grasp {ee} {float(e.wiring.f_min_n[0]) + 10.0}")
    s.advance(0.2)
    c = s.robot.commands[e.wiring.motor_index[0]]
    assert (c.velocity_rad_s, c.kd_nm_s_rad) == (0.0, e.settings.grasp_kd_nm_s_rad)
    assert e.settings.grasp_kd_nm_s_rad > 0


def test_retune_refuses_a_kd_beyond_the_motors_range(compiled):
    from runtime.control.control_step import ControlStep
    from runtime.core.errors import ConfigError
    from runtime.model.wiring import resolve_wiring

    module = compiled["rigid_arm"]
    step = ControlStep(module, resolve_wiring(compiled["motor_unit"].unit, module.body),
                       period_s=0.002)
    with pytest.raises(ConfigError, match="motor_kd_nm_s_rad must be in"):
        step.retune(motor_kd_nm_s_rad=6.0)
    assert step.step.input("kd_motor")[0] == module.body.control.motor_kd_nm_s_rad


@pytest.mark.parametrize("value", [-0.1, 6.0, "lots"])
def test_a_motor_kd_outside_the_rs00_range_is_one_line(tmp_path, value):
    d = original("rigid_arm")
    d["control"]["motor_kd_nm_s_rad"] = value
    only(problems_of(tmp_path, "rigid_arm", d), "control.motor_kd_nm_s_rad",
         "expected a number" if isinstance(value, str) else "must be")
