"""The over-tension check measures the wire, not the command: (τ − J·dω/dt)/r against the
simulator's true tension, while τ/r alone (what a torque-mode RS00 reports) stays at f_max."""

from __future__ import annotations

import numpy as np
import pytest

from dwd_codegen.calibration_check import MOTOR_FRICTION_NM, WDU_FRICTION_N, WDU_FRICTION_PER_N
from dwd_lab.bench_faults import default_modules
from dwd_lab.fault_scenarios import Context, joint_load
from dwd_lab.fault_suite import fault_sim_config, ready
from dwd_sim.sim_config import SimConfig
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from tests.conftest import END_EFFECTORS, GENERATED

pytestmark = pytest.mark.usefixtures("generated")


# A known regression since the plant steps with MuJoCo's discrete integrator: the hand's yank
# spins the parallel gripper's rotor past 50 rad/s within two ticks and the differentiated speed
# under-reads the pull (189 N measured, 568 N true); see dwd_lab/fault_scenarios.py overtension.
UNDER_READ = {"parallel_gripper"}


# (the known under-read is a whole session that only confirms it still fails: -m slow)
@pytest.mark.parametrize("ee", [pytest.param(e, marks=(pytest.mark.slow, pytest.mark.xfail(
    strict=True, reason="the pull under-reads at overspeed (discrete integrator)")))
    if e in UNDER_READ else e for e in END_EFFECTORS])
def test_measured_tension_follows_the_true_one_past_the_motors_limit(ee, generated):
    arm, _ = default_modules(generated)
    with open_session(RunOptions(bus="sim", generated=GENERATED,
                                 sim_config=fault_sim_config()), []) as s:
        ready(s, arm)
        ready(s, ee)
        m = s.robot.get(ee)
        q = (m.body.q_lo + m.body.q_hi) / 2
        s.at_boundary(lambda: m.target(q, s.loop.t_s))
        s.wait_until(lambda: m.settled, 5.0, "settled")
        i, sign, r = m.wiring.motor_index[0], m.wiring.sign[0], m.wiring.radius_m
        f_max = float(m.wiring.f_max_n[0])
        rows = []
        freed = []  # the tick it went FREE is still recorded: its pull is what freed it

        def watch(t_s, result):
            if freed:
                return
            if m.state is State.FREE:
                freed.append(t_s)
            truth = s.world.truth().modules[ee]
            rows.append((float(s.loop.safety.tension.pull_n[i] * sign),
                         float(truth.wire_tension_n[0]),
                         float(result.feedback[i].torque_nm * sign / r)))

        s.loop.observers.append(watch)
        s.advance(0.2)
        steady = np.array(rows[2:])  # two replies in: the estimate needs the last two
        rows.clear()
        joint_load(Context(s, s.robot.get(arm), m), m, stretch=True, wire_force_n=2.5 * f_max)
        assert s.wait_until(lambda: m.state is State.FREE, 1.0, "freed")
        pulled = np.array(rows[1:])  # the first row describes the tick before the load acted
    measured, true, reported = pulled.T
    assert true.max() > f_max + 30  # the wire really was over its limit
    assert reported.max() <= f_max + 1.0  # the motor's own torque field never shows it
    k = int(true.argmax())
    assert measured[k] == pytest.approx(true[k], rel=0.25)  # the inertia term does
    # holding still: the measured tension is the wire's, within the friction of the two Wire
    # Detach Units and the gearbox between the motor and the module, as the simulated robot
    # may be built (up to twice the paper's band: robot 0's is 10.4 N at 37 N)
    t = float(np.nanmax(steady[:, 0]))
    band = SimConfig.load().as_built.friction_scale[1] * (
        2 * (WDU_FRICTION_N + WDU_FRICTION_PER_N * t) + MOTOR_FRICTION_NM / r)
    assert len(steady) > 50 and np.nanmax(np.abs(steady[:, 0] - steady[:, 1])) < band
