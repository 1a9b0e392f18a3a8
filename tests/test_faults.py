"""The fault-injection suite: one scenario per fault reaction, on the simulator in lock-step.

Every scenario (`dwd_lab.fault_scenarios`) runs in a fresh session with an arm
and an end-effector in CONTROL and is checked by `dwd_lab.fault_suite`: the
modules the fault concerns FREE within 3 ticks of its first sign, zero torque
to their motors from the next tick on in the `--can-log` trace and stop last,
no exception escaped, the other module kept running in CONTROL. Every module
in morphologies/ is also faulted once (its motor falls silent).

The fast suite runs one scenario per reaction class (the first of each `expect`
in `SCENARIOS`; the missing reply's class by the every-module test below), the
others are `-m slow`: each scenario is a whole session of its own.
"""

from __future__ import annotations

import pytest

from dwd_lab.bench_faults import default_modules
from dwd_lab.fault_scenarios import SCENARIOS
from dwd_lab.fault_suite import MAX_TICKS_TO_FREE, run_scenario
from runtime.model.module import CompiledModule
from tests.conftest import ARMS, BODY_MODULES, GENERATED

pytestmark = pytest.mark.usefixtures("generated")


@pytest.fixture(scope="module")
def pair(generated) -> tuple[str, str]:
    return default_modules(generated)


def _survived(o) -> None:
    assert o.survived, f"{o.name}: " + "; ".join(o.problems)


#: reaction classes the fast suite answers in the every-module test instead
BY_EVERY_MODULE = {"missing_reply"}


def _one_per_reaction() -> list:
    """Every scenario; the first of each reaction class fast, the rest `-m slow`."""
    first: dict[str, str] = {}
    for sc in SCENARIOS:
        first.setdefault(sc.expect, sc.name)
    fast = {name for expect, name in first.items() if expect not in BY_EVERY_MODULE}
    return [pytest.param(sc, id=sc.name, marks=() if sc.name in fast else pytest.mark.slow)
            for sc in SCENARIOS]


def test_every_reaction_class_has_a_fast_scenario():
    classes = {sc.expect for sc in SCENARIOS}
    fast = {p.values[0].expect for p in _one_per_reaction() if not p.marks}
    assert fast | BY_EVERY_MODULE == classes and classes >= BY_EVERY_MODULE


@pytest.mark.parametrize("scenario", _one_per_reaction())
def test_a_fault_is_answered_within_three_ticks_with_zero_torque(scenario, pair, tmp_path):
    arm, ee = pair
    o = run_scenario(scenario, arm, ee, generated=GENERATED, workdir=tmp_path)
    _survived(o)
    if scenario.frees:
        assert o.ticks_to_free is not None and 1 <= o.ticks_to_free <= MAX_TICKS_TO_FREE
        assert o.answered or scenario.expect == "loop"
    else:
        assert o.ticks_to_free is None  # a warning frees nothing (the suite fails any free)
        assert len(o.answered) <= 1     # at most the one warning a recorder fault gives
    if scenario.name == "host_silent":  # the motors' own canTimeout, set at start-up
        with CompiledModule.load(GENERATED / "motor_unit") as unit:
            timeout_s = unit.unit.can_timeout_ms / 1000
        assert abs(o.figures["motors_off_after_s"] - timeout_s) <= 0.005


@pytest.mark.parametrize("module", BODY_MODULES)
def test_every_module_is_freed_when_its_motor_falls_silent(module, pair, tmp_path):
    """The recording's check (every tick and the FREE in the file) once, for the first
    module: a recorded session costs about twice an unrecorded one."""
    arm, ee = pair
    record = module == BODY_MODULES[0]
    if module in ARMS:
        o = run_scenario("silent_arm_motor", module, ee, generated=GENERATED, workdir=tmp_path,
                         record=record)
    else:
        o = run_scenario("silent_ee_motor", arm, module, generated=GENERATED, workdir=tmp_path,
                         record=record)
    _survived(o)
    assert o.ticks_to_free == 3  # missing_reply_ticks: the third silent tick frees it
    assert module in o.answered[0]


def test_every_motor_silent_together_frees_only_after_bus_silence_s(pair):
    """A stall of the whole bus (a USB adapter's latency spike, a descheduled host, the
    simulator held up on a busy machine) is not one motor's fault: every motor silent for
    less than `bus_silence_s` frees nothing; silent longer, every module goes FREE then, in
    exactly that many ticks. One motor silent alone still frees at `missing_reply_ticks`
    (the tests above)."""
    import math

    from dwd_lab.fault_suite import fault_sim_config, ready
    from runtime.robot.states import State
    from runtime.session.opening import RunOptions, open_session

    arm, ee = pair
    opts = RunOptions(bus="sim", generated=GENERATED, sim_config=fault_sim_config())
    with open_session(opts, []) as s:
        ready(s, arm)
        ready(s, ee)
        period, safety = s.loop.period_s, s.loop.safety
        limit = math.ceil(s.robot.unit.safety.bus_silence_s / period - 1e-9)
        assert limit > s.robot.unit.safety.missing_reply_ticks
        faults = [m.faults for m in s.bus.unit.motors.values()]

        def silent(on: bool) -> None:
            for f in faults:
                f.stop_replying = on

        answers0 = len(safety.answers)
        silent(True)
        s.advance((limit - 2) * period)
        silent(False)
        s.advance(0.2)
        modules = [s.robot.get(arm), s.robot.get(ee)]
        assert [m.state for m in modules] == [State.CONTROL] * 2
        assert len(safety.answers) == answers0
        silent(True)
        s.advance((limit + 3) * period)
        assert [m.state for m in modules] == [State.FREE] * 2
        freed = list(safety.answers)[answers0:]
        assert {a.kind for a in freed} == {"missing_reply"}
        assert {a.ticks_to_free for a in freed} == {limit}
