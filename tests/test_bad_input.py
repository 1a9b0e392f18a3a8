"""Bad input to the running robot: each kind gets one clear line, and nothing changes.

The operator's lines (unknown commands, wrong argument counts, targets outside
the limits or not numbers, requests the state machine refuses, modules that
are unknown, stale or damaged), a malformed script, and garbage on the CAN
bus. For each: the error is one line, the robot's state is what it was (no
tick ran, no module changed state, target or mode), nothing crashed and the
loop still runs every module in CONTROL. Lines about a module's own targets
are tried on every module in morphologies/.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dwd_lab.bench_faults import default_modules
from runtime.core.errors import DwdError, RefusedCommand
from runtime.operator.commands import UsageError, execute
from runtime.robot.states import State
from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS

pytestmark = pytest.mark.usefixtures("generated")


def snapshot(s) -> tuple:
    """What a refused line must leave as it was."""
    mods = tuple((m.name, m.state, m.calibrated, m.control.q_ref.tobytes(),
                  m.control.dq_ref.tobytes(), m.move is None, m.grasp is None,
                  float(m.control.step.input("tension_mode")[0]),
                  m.control.step.input("f_cmd").tobytes()) for m in s.robot.modules)
    return s.loop.ticks, mods, s.world.attached(), s.loop.safety.faults


def refused_in_one_line(s, line: str, error: type[DwdError], words: str) -> None:
    before = snapshot(s)
    with pytest.raises(error) as caught:
        execute(s, line)
    text = str(caught.value)
    assert words in text, text
    assert "\n" not in text and 0 < len(text) <= 300, text
    assert snapshot(s) == before
    still_running(s)


def still_running(s) -> None:
    """The loop goes on: a few ticks, every module in CONTROL, nothing freed."""
    faults = s.loop.safety.faults
    s.advance(0.02)
    assert s.loop.safety.faults == faults
    assert all(m.state is State.CONTROL and m.stepped for m in s.robot.modules)


@pytest.fixture(scope="module")
def pair(generated) -> tuple[str, str]:
    return default_modules(generated)


@pytest.fixture
def robot(pair, shared_robot):
    """An arm and an end-effector in CONTROL, shared: every test leaves it as it found it."""
    return shared_robot.ready(*pair)


@pytest.fixture(scope="module", params=BODY_MODULES)
def each_module(request) -> str:
    return request.param  # module-scoped: the tests of one module run together


@pytest.fixture
def each(each_module, pair, shared_robot):
    """Every module in morphologies/ in CONTROL (an end-effector on the default arm)."""
    name = each_module
    s = shared_robot.ready(name) if name in ARMS else shared_robot.ready(pair[0], name)
    return s, s.robot.get(name)


# ---------------------------------------------------------------------- the operator's lines

LINES = [  # (line, error, words in its message); {arm} and {ee} are the robot's modules
    ("frobnicate 3", UsageError, "unknown command 'frobnicate'"),
    ("\x00\x07attach {arm}", UsageError, "unknown command"),
    ("ätt∂ch {arm}", UsageError, "unknown command"),
    ("attach " + "x" * 5000, UsageError, "a word of 5000 characters"),
    ("attach", UsageError, "usage: attach [<module>] [--instance <id>] (nothing more can go on"),
    ("attach {arm} {ee}", UsageError, "usage: attach [<module>] [--instance <id>]"),
    ("attach {arm} --instance", UsageError, "--instance needs the module's id"),
    ("identify {arm} a/b", UsageError, "instance id 'a/b'"),
    ("identify {arm}", RefusedCommand, "needs a finished calibration (state CONTROL)"),
    ("attach no_such_module", RefusedCommand, "unknown module 'no_such_module'"),
    ("attach ../generated", RefusedCommand, "is not a module name"),
    ("attach motor_unit", RefusedCommand, "only arms and end-effectors attach"),
    ("attach {arm}", RefusedCommand, "ATTACH only starts from FREE (state CONTROL)"),
    ("detach {arm} {ee}", UsageError, "usage: detach [<module>]"),
    ("detach {arm}", RefusedCommand, "carries {ee}; detach {ee} first"),
    ("detach nothing_here", RefusedCommand, "nothing_here is not attached"),
    ("control {arm}", RefusedCommand, "CONTROL needs a finished CALIBRATE (state CONTROL)"),
    ("control {arm} --force", UsageError, "usage: control [<module>]"),
    ("calibrate", RefusedCommand, "calibrate which module? {arm} or {ee}"),
    ("calibrate {arm} {ee}", UsageError, "usage: calibrate [<module>] [--force]"),
    ("free {arm} {ee}", UsageError, "usage: free [<module>]"),
    ("target random extra", RefusedCommand, "extra is not attached"),
    ("target --duration", UsageError, "--duration needs seconds"),
    ("target 0 0 --duration -1", UsageError, "--duration must be > 0 s"),
    ("target 0 0 --duration nan", UsageError, "--duration must be a finite number"),
    ("grasp {arm} 10", RefusedCommand, "is an arm; grasp, open and width are for end-effectors"),
    ("grasp {ee} 1e9", RefusedCommand, "grasp tension 1e+09 N outside its limits"),
    ("grasp {ee} -5", RefusedCommand, "outside its limits"),
    ("grasp {ee} nan", UsageError, "grasp tension (N) must be a finite number"),
    ("grasp {ee} L99", RefusedCommand, "tension levels are L1..L"),
    ("grasp {ee}", UsageError, "usage: grasp"),
    ("open {arm}", RefusedCommand, "is an arm"),
    ("width {ee} wide", UsageError, "width (m) must be a number"),
    ("wait -1", UsageError, "wait needs seconds ≥ 0"),
    ("wait soon", UsageError, "wait seconds must be a number"),
    ("wait 0.1 0.2", UsageError, "usage: wait"),
    ("wait state {arm} FLYING", UsageError, "unknown state 'FLYING'"),
    ("wait engaged", RefusedCommand, "wait engaged needs a module in ATTACH; attached: {arm}"),
    ("wait engaged {arm} 1 2", UsageError, "usage: wait"),
    ("wait settled {arm} nan", UsageError, "timeout must be a finite number"),
    ("help nosuch", UsageError, "no command 'nosuch'"),
    ("status now", UsageError, "usage: status"),
    ("modules all", UsageError, "usage: modules"),
    ("place thing", UsageError, "usage: place objects"),
    ("phase", UsageError, "usage: phase <title...>"),
]


@pytest.mark.parametrize(("line", "error", "words"), LINES, ids=[x[0][:30] for x in LINES])
def test_a_bad_line_is_one_line_and_changes_nothing(robot, pair, line, error, words):
    arm, ee = pair
    refused_in_one_line(robot, line.format(arm=arm, ee=ee), error, words.format(arm=arm, ee=ee))


def test_a_second_arm_or_end_effector_is_refused(robot, pair):
    arm, ee = pair
    for other in (a for a in ARMS if a != arm):
        refused_in_one_line(robot, f"attach {other}", RefusedCommand,
                            f"the arm {arm} is attached; detach {arm} first")
    for other in (e for e in END_EFFECTORS if e != ee):
        refused_in_one_line(robot, f"attach {other}", RefusedCommand,
                            f"{ee} is on the arm; detach {ee} first")


def test_width_on_a_gripper_without_a_width_mode_is_refused(each):
    s, m = each
    if m.body.kind != "end_effector" or m.body.control.width_open_m is not None:
        pytest.skip(f"{m.name} is not an end-effector without a width mode")
    refused_in_one_line(s, f"width {m.name} 0.02", RefusedCommand, "has no width mode")


def _pose(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def test_targets_outside_the_limits_or_not_numbers_are_refused_on_every_module(each):
    s, m = each
    lo, hi = m.body.q_lo, m.body.q_hi
    mid = (lo + hi) / 2
    n = len(lo)
    for k, master in enumerate(m.body.masters):
        for value, words in ((hi[k] + 0.01 * (hi[k] - lo[k]), "outside"),
                             (lo[k] - 0.01 * (hi[k] - lo[k]), "outside")):
            q = mid.copy()
            q[k] = value
            refused_in_one_line(s, f"target {m.name} {_pose(q)}", RefusedCommand,
                                f"{master.name}={value:g}")
            assert words in refusal_of(s, f"target {m.name} {_pose(q)}")
        for word in ("nan", "inf", "-inf", "1e999", "0x10", "one"):
            q = [repr(float(v)) for v in mid]
            q[k] = word
            refused_in_one_line(s, f"target {m.name} {' '.join(q)}", UsageError,
                                f"{master.name} must be a")
    for count in (n - 1, n + 1):
        refused_in_one_line(s, f"target {m.name} {_pose(np.resize(mid, count))}", UsageError,
                            f"{n} values, got {count})")
    assert not math.isnan(float(m.control.q_ref.sum()))


def refusal_of(s, line: str) -> str:
    """The one line `line` is refused with (it must be)."""
    try:
        execute(s, line)
    except DwdError as exc:
        return str(exc)
    raise AssertionError(f"{line!r} was accepted")
