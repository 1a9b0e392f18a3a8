"""Run one fault scenario on the simulator and check how the robot answered it.

Each run: a fresh lock-step session with `--can-log`, an arm and an
end-effector made ready through the console's commands (attach, wait engaged,
calibrate, wait settled, control), the scenario's injection, then ticks until
the fault is answered and `AFTER_S` more. What is checked:

- the victim modules reached FREE within `MAX_TICKS_TO_FREE` ticks of the
  fault's first sign (the monitor's `Answer`);
- in the CAN trace (read back with python-can's LogReader, decoded with
  `runtime.motors.protocol`), every type-1 command to the victims' motors
  from the tick after FREE on was zero torque (Kd and velocity zero too), and
  the last frame to every motor was stop;
- no exception escaped (the loop-exception scenario: the one it injected
  reached the caller, and the robot was made safe);
- the other module kept running: in CONTROL, stepping and converged on every
  tick after the injection.

A tick's index is the same everywhere: the loop's tick count, the monitor's
and the n-th type-1 frame to a motor (one per motor per tick; a send that
failed is not in the trace and is counted out).
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import can

from dwd_lab.fault_readback import read_back
from dwd_lab.fault_scenarios import BY_NAME, Context, InjectedFault, Scenario
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.events import TickResult
from runtime.operator.commands import execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from runtime.session.session import Session

MAX_TICKS_TO_FREE = 3  # the figure
ANSWER_S = 2.0  # the longest a fault may take to be answered (sim time)
AFTER_S = 0.3  # ticks after the answer: the other module keeps running, zeros keep going out
RECORDER_S = 1.0  # sim time run on after the recorder noticed its writer had gone
NOTICE_S = 60.0  # sim time within which it must notice (a full disk: the writer's flush
#                  times out after 5 s of wall time)
KEPT_SLACK_TICKS = 1024  # a failed writer loses at most the block it held (block_rows)
SIM_CONFIG = "fault_sim.yaml"  # features that engage within a sixth of a turn: quick set-ups


def ready(s: Session, name: str) -> None:
    """attach → wait engaged → calibrate → wait settled → control, through the commands."""
    for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}",
                 f"wait settled {name} 15", f"control {name}"):
        execute(s, line)


@dataclass
class Tracker:
    """A tick observer: how the modules that must keep running ran, failed sends, drops."""

    session: Session
    watched: list[str]  # modules that must stay in CONTROL, stepping and converged
    ticks: int = 0
    ok: dict[str, int] = field(default_factory=dict)
    failed_sends: dict[str, list[int]] = field(default_factory=dict)  # motor -> ticks
    dropped: int = 0

    def __call__(self, t_s: float, result: TickResult) -> None:
        self.ticks += 1
        self.dropped += result.dropped_frames
        tick = self.session.loop.ticks
        for e in result.events:
            if isinstance(e, ev.SendFailed):
                self.failed_sends.setdefault(e.name, []).append(tick)
        for m in self.session.robot.modules:
            if m.name in self.watched and m.state is State.CONTROL and m.stepped and (
                    m.control.out.converged[0] == 1.0):
                self.ok[m.name] = self.ok.get(m.name, 0) + 1

    def check(self, out: Outcome) -> None:
        for name in self.watched:
            if self.ok.get(name, 0) != self.ticks:
                out.fail(f"{name} ran in CONTROL on {self.ok.get(name, 0)} of the "
                         f"{self.ticks} ticks after the injection")


@dataclass
class Outcome:
    """One scenario's figures (`survived` is every check at once)."""

    name: str
    doc: str
    expect: str
    survived: bool = False
    ticks_to_free: int | None = None  # from the fault's first sign to FREE, both counted
    ticks_from_injection: int | None = None
    frames_dropped: int = 0
    answered: list[str] = field(default_factory=list)  # "module: reason"
    figures: dict[str, float] = field(default_factory=dict)  # a scenario's own measurements
    recorded_ticks: int | None = None  # rows the .rrd read back holds (None: not recorded)
    problems: list[str] = field(default_factory=list)

    def fail(self, why: str) -> None:
        self.problems.append(why)


def fault_sim_config() -> Path:
    with resources.as_file(resources.files("dwd_lab.scenarios") / SIM_CONFIG) as path:
        return Path(path)


@dataclass
class Expected:
    """What the CAN trace must show: zeros from a tick on, per motor (name -> tick)."""

    zero_from: dict[str, int] = field(default_factory=dict)
    motors: dict[int, tuple[str, object]] = field(default_factory=dict)  # can id -> name, ranges
    failed_sends: dict[str, list[int]] = field(default_factory=dict)
    observed: list[int] = field(default_factory=lambda: [0])  # ticks the recorder observed
    partial_from: int | None = None  # the recorder failed after this many ticks: a prefix
    logged: list[str] = field(default_factory=list)  # what the text log must hold

    def zeros(self, victims: list, tick: int) -> None:
        """The victims' motors carry zero torque from the tick after `tick` on."""
        for v in victims:
            for name in v.motor_names:
                self.zero_from[name] = min(self.zero_from.get(name, tick + 1), tick + 1)


def run_scenario(scenario: Scenario | str, arm: str, ee: str, *, generated: Path,
                 workdir: Path | None = None, seed: int = 0, rate_hz: float = 500.0,
                 record: bool = True, as_built: int | str | None = None) -> Outcome:
    """Inject one fault into a ready arm + end-effector and check the answer (see above)."""
    sc = BY_NAME[scenario] if isinstance(scenario, str) else scenario
    out = Outcome(sc.name, sc.doc, sc.expect)
    with tempfile.TemporaryDirectory(prefix="dwd-fault-") as tmp:
        folder = Path(workdir or tmp)
        log = folder / f"{sc.name}.log"
        rrd = folder / f"{sc.name}.rrd" if record else None
        opts = RunOptions(bus="sim", rate_hz=rate_hz, can_log=log, generated=generated,
                          seed=seed, sim_config=fault_sim_config(), record=rrd,
                          as_built=as_built)
        expected = Expected()
        try:
            _run(sc, opts, arm, ee, out, expected)
        except Exception as exc:  # a scenario whose exception escaped did not survive
            out.fail(f"exception escaped: {exc!r}")
        if log.is_file() and expected.motors:
            check_trace(log, expected, out)
        if rrd is not None:
            check_recording(rrd, expected, out)
    out.survived = not out.problems
    return out


def _run(sc: Scenario, opts: RunOptions, arm: str, ee: str, out: Outcome,
         expected: Expected) -> None:
    with open_session(opts, []) as s:
        s.loop.observers.append(lambda t_s, r: expected.observed.__setitem__(
            0, expected.observed[0] + 1))  # beside the recorder's own: every tick it saw
        ready(s, arm)
        ready(s, ee)
        c = Context(s, s.robot.get(arm), s.robot.get(ee))
        expected.motors = {m.can_id: (m.name, m.ranges) for m in s.robot.unit.motors}
        if sc.prepare is not None:
            sc.prepare(c)
        s.advance(0.1)
        victims = {"all": [c.arm, c.ee], "none": []}.get(sc.victim) or [c.module(sc.victim)]
        other = None if sc.victim in ("all", "none") else (
            c.ee if sc.victim == "arm" else c.arm)
        watched = [c.arm.name, c.ee.name] if sc.victim == "none" else (
            [other.name] if other is not None and sc.frees else [])
        tracker = Tracker(s, watched)
        s.loop.observers.append(tracker)
        safety = s.loop.safety
        assert safety is not None
        t0, answers0, warnings0 = s.loop.ticks, len(safety.answers), safety.warnings
        sc.inject(c)
        out.problems += c.problems
        out.figures = c.figures
        try:
            if sc.expect == "loop":
                _loop_exception(s, victims, t0, out, expected)
            elif sc.expect == "recording":
                _recording_fault(s, tracker, answers0, out, expected)
            else:
                _answered(s, sc, victims, other, tracker, t0, answers0, warnings0, out,
                          expected)
        finally:
            expected.failed_sends = tracker.failed_sends
            out.frames_dropped = tracker.dropped


def _answered(s: Session, sc: Scenario, victims: list, other, tracker: Tracker, t0: int,
              answers0: int, warnings0: int, out: Outcome, expected: Expected) -> None:
    safety = s.loop.safety
    assert safety is not None
    done = (lambda: all(v.state is State.FREE for v in victims)) if sc.frees else (
        lambda: safety.warnings > warnings0)
    if not s.wait_until(done, ANSWER_S, "answered"):
        out.fail(f"not answered within {ANSWER_S:g} s")
    s.advance(AFTER_S)
    answers = list(safety.answers)[answers0:]
    out.answered = [f"{a.module}: {a.reason}" for a in answers]
    expected.logged += [a.reason for a in answers] or (
        ["τ_ref"] if not sc.frees else [])  # cannot meet it, or the module does not follow
    if not sc.frees:
        if answers:
            out.fail(f"a warning-only fault freed {', '.join(a.module for a in answers)}")
        return
    for v in victims:
        a = next((a for a in answers if a.module == v.name), None)
        if a is None:
            out.fail(f"{v.name} was not freed by the monitor")
            continue
        if a.kind not in sc.expect.split("|"):
            out.fail(f"{v.name} freed as {a.kind}, expected {sc.expect}")
        expected.zeros([v], a.freed_tick)
        out.ticks_to_free = max(out.ticks_to_free or 0, a.ticks_to_free)
        out.ticks_from_injection = max(out.ticks_from_injection or 0, a.freed_tick - t0 + 1)
        if a.ticks_to_free > MAX_TICKS_TO_FREE:
            out.fail(f"{v.name} took {a.ticks_to_free} ticks to FREE (at most "
                     f"{MAX_TICKS_TO_FREE})")
    for a in answers:
        if a.module not in {v.name for v in victims}:
            out.fail(f"{a.module} was freed too ({a.reason})")
    tracker.check(out)


def _recording_fault(s: Session, tracker: Tracker, answers0: int, out: Outcome,
                     expected: Expected) -> None:
    """The recorder fails: control goes on untouched, the operator gets one warning."""
    warnings = _Warnings()
    logging.getLogger("runtime").addHandler(warnings)
    rec = s.recording.rec
    try:
        s.wait_until(lambda: rec.stats.writer_died, NOTICE_S, "the writer gone")
        s.advance(RECORDER_S)
    finally:
        logging.getLogger("runtime").removeHandler(warnings)
    safety = s.loop.safety
    assert safety is not None
    if list(safety.answers)[answers0:]:
        out.fail("a recorder fault freed a module")
    tracker.check(out)
    died = rec.stats.writer_died
    if not died:
        out.fail("the recorder did not notice its writer had gone")
    said = [r for r in warnings.records if "recorder" in r]
    if len(said) != 1:
        out.fail(f"{len(said)} recorder warnings while running (one expected): {said}")
    out.answered = said
    expected.partial_from = int(out.figures.get("ticks_before_fault", 0))


class _Warnings(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record.getMessage())


def _loop_exception(s: Session, victims: list, t0: int, out: Outcome,
                    expected: Expected) -> None:
    """The injected exception must reach the caller with the robot already safe."""
    try:
        s.advance(ANSWER_S)
    except InjectedFault:
        pass
    else:
        out.fail("the injected exception did not reach the caller")
        return
    if not isinstance(s.failure, InjectedFault):
        out.fail(f"the session did not record the loop's failure ({s.failure!r})")
    if not all(v.state is State.FREE for v in victims):
        out.fail("not every module FREE after the loop failed")
    expected.logged.append("control loop stopped")
    raised = s.loop.ticks  # the tick that raised: counted after its observers, so not yet
    out.ticks_to_free = 1
    out.ticks_from_injection = raised - t0 + 1
    expected.zeros(victims, raised)


def check_trace(log: Path, expected: Expected, out: Outcome) -> None:
    """Zero commands to the freed motors from their tick on; stop the last frame to each."""
    commands: dict[str, list[tuple[float, float, float]]] = {
        name: [] for name, _ in expected.motors.values()}
    last: dict[str, str] = {}
    for msg in can.LogReader(str(log)):
        aid = msg.arbitration_id
        if msg.is_error_frame or not msg.is_extended_id or aid & 0xFF not in expected.motors:
            continue  # an error frame, or a reply (addressed to the host)
        name, ranges = expected.motors[aid & 0xFF]
        ctype = (aid >> 24) & 0x1F
        if ctype == p.CommType.OPERATION_CONTROL:
            r = p.decode_request(msg, ranges)
            commands[name].append((r.torque_nm, r.velocity_rad_s, r.kd))
            last[name] = "command"
        elif ctype == p.CommType.STOP:
            last[name] = "stop"
    for name, sent in commands.items():
        if last.get(name) != "stop":
            out.fail(f"the last frame to {name} was not stop ({last.get(name)})")
        tick = expected.zero_from.get(name)
        if tick is None:
            continue
        failed = sum(1 for t in expected.failed_sends.get(name, ()) if t < tick)
        after = sent[tick - failed:]  # the n-th type-1 frame to a motor is tick n
        if not after:
            out.fail(f"no command to {name} after it was freed")
        bad = [k for k, (t, v, kd) in enumerate(after) if abs(t) > 1e-3 or abs(v) > 1e-2
               or kd > 0.0]
        if bad:
            out.fail(f"{name}: {len(bad)} non-zero commands after FREE (first "
                     f"{after[bad[0]]} at tick {tick + bad[0]})")


def check_recording(rrd: Path, expected: Expected, out: Outcome) -> None:
    """The `.rrd` reads back whole: a row for every tick observed, the fault in the text log."""
    back = read_back(rrd)
    out.recorded_ticks = back.ticks
    if back.error is not None:
        out.fail(f"the recording does not read back: {back.error}")
        return
    if expected.partial_from is not None:  # what was written before the fault is kept
        kept = expected.partial_from - KEPT_SLACK_TICKS
        if not kept <= back.ticks <= expected.observed[0]:
            out.fail(f"the recording kept {back.ticks} ticks; the writer had been handed "
                     f"about {expected.partial_from} before it failed")
        out.figures["recorded_ticks"] = float(back.ticks)
    elif back.ticks != expected.observed[0]:
        out.fail(f"the recording holds {back.ticks} of the {expected.observed[0]} ticks")
    for text in expected.logged:
        if not back.logged(text):
            out.fail(f"the text log lacks {text!r}")


def scenarios_for(names: list[str] | None) -> list[Scenario]:
    from dwd_lab.fault_scenarios import SCENARIOS

    return [BY_NAME[n] for n in names] if names else list(SCENARIOS)


__all__ = ["Outcome", "check_trace", "ready", "run_scenario", "scenarios_for"]
