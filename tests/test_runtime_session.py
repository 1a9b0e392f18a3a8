"""The robot's program on the simulator in lock-step: attach, engage, calibrate, control, detach.

Closed loop through everything the operator uses (the command table, the
session, the state machine, the driver on the `dwd-sim` bus and the MuJoCo
plant), every arm and end-effector in morphologies/. The arms attach at the
shipped simulator's features (the paper's ATTACH); the end-effectors ride on
the shared, already ready arm (tests/shared_robot.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from dwd_lab.fault_suite import fault_sim_config
from runtime.core.errors import RefusedCommand
from runtime.operator.commands import UsageError, execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, END_EFFECTORS, GENERATED

pytestmark = pytest.mark.usefixtures("generated")


def _ready(session, name: str) -> None:
    """attach → wait engaged → calibrate → wait settled → control, through the commands."""
    for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}",
                 f"wait settled {name} 12", f"control {name}"):
        execute(session, line)
    assert session.robot.get(name).state is State.CONTROL


@pytest.fixture
def session():
    notes = []
    with open_session(RunOptions(bus="sim", generated=GENERATED), [notes.append]) as s:
        s.notes_seen = notes
        yield s


@pytest.fixture
def quick_session():
    """A fresh session on features that engage within a twelfth of a turn (not ATTACH's test)."""
    with open_session(RunOptions(bus="sim", generated=GENERATED,
                                 sim_config=fault_sim_config()), []) as s:
        yield s


@pytest.mark.parametrize("arm", ARMS)
def test_every_arm_reaches_its_target(arm, session):
    _ready(session, arm)
    m = session.robot.get(arm)
    engaged = [n for n in session.notes_seen if n.kind == "engaged" and n.module == arm]
    assert sorted(n.text.split()[1] for n in engaged) == sorted(m.motor_names)
    lo, hi = m.body.q_lo, m.body.q_hi
    goal = lo + 0.65 * (hi - lo)
    execute(session, "target " + " ".join(f"{v:.6f}" for v in goal))
    execute(session, f"wait settled {arm} 10")
    session.advance(1.0)
    # 5 % of each range, or 1 mm on a slide (the continuum arm's 8 mm extension: 0.43 mm off)
    tol = np.array([0.05 * (h - low) if x.type == "revolute" else max(0.05 * (h - low), 0.001)
                    for x, low, h in zip(m.body.masters, lo, hi, strict=True)])
    err = np.abs(m.control.out.q_hat - goal)
    assert np.all(err < tol), (m.control.out.q_hat, goal)
    assert m.control.out.converged[0] == 1.0


@pytest.mark.parametrize("ee", END_EFFECTORS)
def test_an_end_effector_is_driven_through_the_arms_bowden_slot(ee, shared_robot):
    arm = ARMS[0]
    session = shared_robot.ready(arm, ee)
    a, e = session.robot.get(arm), session.robot.get(ee)
    motor = session.robot.unit.motor_of_slot(a.body.ee_mount.wire_slot)
    assert e.wiring.motor_index == (motor,)
    tension = float(e.wiring.f_min_n[0]) + 10.0
    execute(session, f"grasp {ee} {tension}")
    session.advance(e.settings.blend_s + 0.2)  # past CALIBRATE -> CONTROL's blend of tensions
    sign, r = e.wiring.sign[0], e.wiring.radius_m
    assert session.robot.commands[motor].torque_nm == pytest.approx(sign * r * tension)
    assert motor not in a.wiring.motor_index


def test_refusals_leave_the_state_unchanged(quick_session):
    session = quick_session
    arm, other = ARMS[0], ARMS[-1]
    ee = END_EFFECTORS[0]
    cases = [
        (f"attach {ee}", "attach an arm first"),
        ("attach no_such_module", "make generate"),
        (f"control {arm}", "not attached"),
    ]
    for line, words in cases:
        with pytest.raises(RefusedCommand, match=words):
            execute(session, line)
    execute(session, f"attach {arm}")
    with pytest.raises(RefusedCommand, match="CONTROL needs a finished CALIBRATE"):
        execute(session, f"control {arm}")
    with pytest.raises(RefusedCommand, match=f"wait engaged {arm}"):
        execute(session, f"calibrate {arm}")  # not engaged yet
    with pytest.raises(RefusedCommand, match=f"detach {arm} first"):
        execute(session, f"attach {other}")
    assert session.robot.get(arm).state is State.ATTACH
    execute(session, f"wait engaged {arm} 40")
    execute(session, f"calibrate {arm}")
    execute(session, f"wait settled {arm} 12")
    execute(session, f"control {arm}")
    m = session.robot.get(arm)
    before = m.control.q_ref.copy()
    outside = m.body.q_hi + 0.1
    for line, error, words in (
            ("target " + " ".join(map(str, outside)), RefusedCommand, "outside"),
            ("target nan " + " ".join(["0"] * (len(outside) - 1)), UsageError, "finite"),
            ("target 0", UsageError, "values"),
            ("frobnicate", UsageError, "unknown command"),
            (f"grasp {arm} 10", RefusedCommand, "end-effectors")):
        with pytest.raises(error, match=words):
            execute(session, line)
    assert np.array_equal(m.control.q_ref, before) and m.state is State.CONTROL
    execute(session, f"attach {ee}")
    with pytest.raises(RefusedCommand, match=f"carries {ee}; detach {ee} first"):
        execute(session, f"detach {arm}")


def test_detach_frees_then_unloads_and_the_library_refuses_calls(quick_session):
    session = quick_session
    arm = ARMS[0]
    execute(session, f"attach {arm}")
    m = session.robot.get(arm)
    execute(session, f"detach {arm}")
    assert m.module.closed and session.robot.arm is None
    assert session.world.attached() == (None, None)
    assert all(c.torque_nm == 0.0 and c.velocity_rad_s == 0.0 for c in session.robot.commands)
    with pytest.raises(RefusedCommand, match="not attached"):
        execute(session, f"calibrate {arm}")
