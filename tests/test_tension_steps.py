"""A tension step is no fault: an end-effector closed on nothing at its top level, then opened.

Opening drops the wire's tension from the top level to the minimum in one tick.
The motor reports the torque it now applies, but the wire is still stretched by
the old tension until the rotor has turned (its inertia is most of the jaws'),
so for a few ticks the lengths the estimator explains with the new tension are
short by the stretch between the two: 1.4-1.5 mm on the parallel gripper from
60 N, over its 1 mm limit, and it went FREE (on the description and as built).
The monitor now allows the stretch the rotors' motion shows
(`runtime/robot/safety_checks.py`), so the step passes and a real slip, which
moves no rotor that way, does not (tests/test_faults.py).

Measured on the simulator's truth: the module stays in CONTROL and its jaws
(every master) come back out of the closed end of their range.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwd_lab.bench_faults import default_modules
from dwd_lab.fault_suite import fault_sim_config
from runtime.operator.commands import execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from tests.conftest import END_EFFECTORS, GENERATED
from tests.shared_robot import make_ready

pytestmark = pytest.mark.usefixtures("generated")


@pytest.mark.parametrize("robot", [0, "none"], ids=["as_built_0", "exact"])
@pytest.mark.parametrize("ee", END_EFFECTORS)
def test_closing_on_nothing_and_opening_is_no_fault(ee, robot):
    arm, _ = default_modules(GENERATED)
    notes: list = []
    opts = RunOptions(bus="sim", generated=GENERATED, sim_config=fault_sim_config(),
                      as_built=robot)
    with open_session(opts, [notes.append]) as s:
        make_ready(s, arm)
        make_ready(s, ee)
        m = s.robot.get(ee)
        levels = m.body.control.tension_levels_n
        execute(s, f"grasp {ee} L{len(levels)}")
        s.advance(1.5)
        closed = s.world.truth().modules[ee].q_master.copy()
        execute(s, f"open {ee}")
        s.advance(1.0)
        faults = [n.text for n in notes if n.kind == "fault"]
        assert m.state is State.CONTROL and not faults, faults
        opened = s.world.truth().modules[ee].q_master
        span = m.body.q_hi - m.body.q_lo
        # the grasp closed it well into its range, the opening took it back out by half of that
        assert ((closed - m.body.q_lo) > 0.5 * span).all(), closed
        assert ((closed - opened) > 0.5 * (closed - m.body.q_lo)).all(), (closed, opened)


def test_the_window_forgets_a_step_after_its_ticks_and_ignores_missing_pulls():
    from runtime.robot.safety_checks import StepStretch

    w = StepStretch(n_wires=2, ticks=3)
    now = np.array([10.0, 5.0])
    w.add(np.array([60.0, 5.0]), [float("nan"), 4.0])  # the step's tick; a reply missing
    lo, hi = w.extremes(now)
    assert list(lo) == [10.0, 4.0] and list(hi) == [60.0, 5.0]
    for _ in range(3):
        w.add(now, [12.0, 5.0])
    lo, hi = w.extremes(now)  # three ticks on: the 60 N is gone, the pulls stay
    assert list(lo) == [10.0, 5.0] and list(hi) == [12.0, 5.0]
