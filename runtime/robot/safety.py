"""Fail safe: every fault the running robot can see sends the affected modules to FREE.

Checked every tick, between the motors' feedback and the next commands, so a
module freed here sends zero torque on the very next exchange. Thresholds are
`SafetySettings` (motor_unit.yaml `safety:`, a module's own `safety:` over it):

- a motor with no reply for `missing_reply_ticks` ticks in a row (every motor
  silent together: for `bus_silence_s`, the bus's or this computer's stall), reporting a
  fault (type-2 fault bits, a type-21 report), out of run mode (reset after its
  canTimeout, a brown-out, a latched fault) or hotter than `max_temperature_c`:
  every module using it;
- a wire's measured tension (τ − J·dω/dt)/r (`runtime.robot.safety_checks`) above
  the module's f_max by `overtension_margin_n` for `overtension_ticks`: that module;
- the estimator not converged, or its residual above `max_residual_m` (wire
  lengths no pose explains: a wire slipped or broke), for `estimator_ticks`:
  that module;
- q̂ pinned at a joint limit while the wires put the pose beyond it by more
  than `limit_margin` of the range (a pose no joint can take): that module.
  Both allow the stretch of the tensions of the last `tension_step_s` (a step,
  a slack wire snapped taut; `runtime.robot.safety_checks`);
- a bus error that loses frames or stops the bus (bus-off, error-passive, a
  receive overflow, `recv` failing, a send that failed): every module. The
  driver goes on sending every tick (zero torque), and the operator is told
  when the bus answers again. A plain error frame (the controller retransmits
  the frame) is a warning, counted: what it costs shows as missing replies;
- the QP leaving more than `saturation_unmet` of τ_ref unmet for
  `saturation_warn_s` (position mode): a warning, counted; so is q̂ staying
  more than `stall_share` of a range from a q_ref at rest that long, not closing
  in, while the QP meets τ_ref (a load holds the module, or a wire is slack: the motors'
  data shows nothing else of it).

The monitor only decides; the modules' own state machines do the freeing (and
say why), so a fault is exactly a FREE request with a reason. Each answer is
kept in `answers` with the tick its symptom first showed and the tick the
module went FREE (the fault suite's figure).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from runtime.core.notes import Level, Note, NoteSink
from runtime.core.safety_settings import SafetySettings, settings_from
from runtime.motors import events as ev
from runtime.motors.events import TickResult
from runtime.motors.protocol import MotorMode
from runtime.robot.attached import AttachedModule
from runtime.robot.robot import Robot
from runtime.robot.safety_checks import StepStretch, TensionEstimate, beyond_limits
from runtime.robot.states import Request, State

log = logging.getLogger(__name__)

#: bus errors after which every module goes FREE (a plain error frame only warns)
FREEING_BUS_ERRORS = (ev.BusErrorKind.BUS_OFF, ev.BusErrorKind.ERROR_PASSIVE,
                      ev.BusErrorKind.RX_OVERFLOW, ev.BusErrorKind.RECEIVE_FAILED)
#: the limit check looks only where the residual is above this share of max_residual_m
LIMIT_CHECK_FROM = 0.1
ANSWERS_KEPT = 1000
STRAY_NOTE_S = 1.0  # stray frames are noted at most this often


@dataclass(frozen=True, slots=True)
class Answer:
    """One fault answered: which module went FREE, why, and when (the monitor's tick count)."""

    kind: str  # missing_reply, fault_bits, fault_report, motor_mode, temperature, overtension,
    #            estimator, limits, bus_error
    module: str
    reason: str
    seen_tick: int  # the first tick whose feedback showed the symptom
    freed_tick: int  # the tick the module went FREE: the next commands to its motors are zero
    t_s: float

    @property
    def ticks_to_free(self) -> int:
        """Ticks from the first sign to FREE, both counted (1: freed in the tick it showed)."""
        return self.freed_tick - self.seen_tick + 1


@dataclass
class _Streak:
    """Consecutive ticks a module's check has failed, and when it started."""

    n: int = 0
    since: int = 0

    def hit(self, tick: int) -> int:
        if self.n == 0:
            self.since = tick
        self.n += 1
        return self.n

    def clear(self) -> None:
        self.n = 0


@dataclass
class _ModuleWatch:
    settings: SafetySettings
    overtension: _Streak = field(default_factory=_Streak)
    estimator: _Streak = field(default_factory=_Streak)
    saturated_since: float | None = None
    stalled_since: float | None = None
    stalled_off: float = 0.0  # q̂'s distance from q_ref (share of the range) when it began
    #: per wire (motor index, sign, f_max) as plain numbers: the per-tick check is a few
    #: floats, where numpy's per-call overhead would cost more than the arithmetic
    wires: tuple[tuple[int, float, float], ...] = ()
    steps: StepStretch | None = None  # the wires' tensions lately (the stretch they allow)


class SafetyMonitor:
    """Per-tick fault checks for one robot; `faults` counts the modules it freed."""

    def __init__(self, robot: Robot, notes: NoteSink, settings: SafetySettings | None = None
                 ) -> None:
        self.robot, self.notes = robot, notes
        unit = robot.unit
        self.settings = settings or unit.safety
        self.tension = TensionEstimate(len(unit.motors), unit.winding_radius_m,
                                       unit.rotor_inertia_kg_m2)
        self.tick = -1  # ticks checked so far, minus one: the current tick's index
        self.faults = 0  # modules sent to FREE by a fault
        self.warnings = 0  # saturation warnings and error frames
        self.answers: deque[Answer] = deque(maxlen=ANSWERS_KEPT)
        self._watch: dict[int, _ModuleWatch] = {}
        self._bus_down_since: int | None = None
        self.strays = 0  # frames dropped or ignored, as noted to the operator
        self._stray = [0, 0]  # malformed, unknown since the last note
        self._stray_noted_s = -STRAY_NOTE_S

    def watch(self, m: AttachedModule) -> _ModuleWatch:
        """The module's counters and its settings (the motor-unit's, its own `safety:` over)."""
        w = self._watch.get(id(m))
        if w is None:
            if len(self._watch) > 16:  # modules come and go: keep those attached now
                on = {id(x) for x in self.robot.modules}
                self._watch = {k: v for k, v in self._watch.items() if k in on}
            wiring = m.wiring
            settings = settings_from(dict(m.body.safety), self.settings)
            w = self._watch[id(m)] = _ModuleWatch(
                settings,
                wires=tuple((int(i), float(sg), float(f)) for i, sg, f in
                            zip(wiring.motor_index, wiring.sign, wiring.f_max_n, strict=True)),
                steps=StepStretch(len(wiring.motor_index), math.ceil(
                    settings.tension_step_s / self.robot.period_s - 1e-9)))
        return w

    # ------------------------------------------------------------------ motors and bus

    def check_feedback(self, t_s: float, result: TickResult) -> None:
        """Before the modules step: the motors' and the bus's faults."""
        self.tick += 1
        self.tension.update(t_s, result.feedback)
        self._bus(t_s, result)
        s, robot, tick = self.settings, self.robot, self.tick
        bad: dict[int, tuple[str, str, int]] = {}  # motor index -> (kind, why, first tick)
        silent_ticks = s.missing_reply_ticks
        if not any(fb.fresh for fb in result.feedback):  # the whole bus quiet, not one motor
            silent_ticks = max(silent_ticks, math.ceil(s.bus_silence_s / robot.period_s - 1e-9))
        for i, fb in enumerate(result.feedback):
            if not fb.fresh:
                # age counts ticks with no reply at all: a late reply (after a lost one, until
                # the driver's ledger resynchronises) still shows the motor alive, a tick old
                if fb.age_ticks >= silent_ticks:
                    bad[i] = ("missing_reply", f"no reply for {fb.age_ticks} ticks",
                              tick - fb.age_ticks + 1)
            elif fb.faults:  # the motor's own cut-out (it reports in the same reply)
                bad[i] = ("fault_bits", f"fault bits {fb.faults!r}", tick)
            elif fb.mode is not MotorMode.RUN:
                bad[i] = ("motor_mode", f"left run mode ({fb.mode.name}: its canTimeout "
                                        "fired, or it was reset)", tick)
            elif fb.temperature_c > s.max_temperature_c:
                bad[i] = ("temperature", f"{fb.temperature_c:.0f} °C over the "
                                         f"{s.max_temperature_c:g} °C limit", tick)
        for e in result.events:
            if isinstance(e, ev.FaultReport) and e.fault_word:
                bad.setdefault(self._index(e.can_id), ("fault_report",
                                                       f"fault report {e.fault_word!r}", tick))
        for i, (kind, why, since) in bad.items():
            name = robot.unit.motors[i].name
            for m in robot.modules:
                if i in self._motors_of(m):
                    self._free(m, t_s, kind, f"motor {name}: {why}", since)

    def _motors_of(self, m: AttachedModule) -> tuple[int, ...]:
        """The motors a module commands: its wires', and a bare arm's Bowden motor."""
        if m is self.robot.arm and self.robot.ee is None and m.bowden_motor is not None:
            return (*m.wiring.motor_index, m.bowden_motor)
        return m.wiring.motor_index

    def _index(self, can_id: int) -> int:
        return next(i for i, m in enumerate(self.robot.unit.motors) if m.can_id == can_id)

    def _bus(self, t_s: float, result: TickResult) -> None:
        freeing = next((e for e in result.events if isinstance(e, ev.SendFailed) or (
            isinstance(e, ev.BusError) and e.kind in FREEING_BUS_ERRORS)), None)
        if freeing is not None:
            if self._bus_down_since is None:
                self._bus_down_since = self.tick
                self.notes(Note(t_s, "bus", "bus_error",
                                f"bus: {_describe(freeing)}; every module FREE, the driver "
                                "keeps sending zero torque every tick", Level.ERROR))
            for m in self.robot.modules:
                self._free(m, t_s, "bus_error", f"bus error: {_describe(freeing)}", self.tick)
            return
        for e in result.events:
            if isinstance(e, ev.BusError):  # a plain error frame: retransmitted, lost nothing
                self.warnings += 1
                self.notes(Note(t_s, "bus", "bus_warning", f"bus: {_describe(e)}", Level.WARN))
        self._strangers(t_s, result)
        if self._bus_down_since is not None and result.all_fresh:
            down = self.tick - self._bus_down_since
            self._bus_down_since = None
            self.notes(Note(t_s, "bus", "bus_back",
                            f"bus: every motor answers again ({down} ticks after the error); "
                            "attach the modules again to resume", Level.WARN))

    def _strangers(self, t_s: float, result: TickResult) -> None:
        """Frames that are not a motor's reply (malformed, an unknown id, a type we never ask
        for) are dropped by the driver; the operator hears of them, at most once a second."""
        unknown = sum(isinstance(e, ev.UnknownId) for e in result.events)
        if unknown or result.dropped_frames:
            self._stray[0] += result.dropped_frames
            self._stray[1] += unknown
        if self._stray == [0, 0] or t_s < self._stray_noted_s + STRAY_NOTE_S:
            return
        dropped, unknown = self._stray
        self._stray, self._stray_noted_s = [0, 0], t_s
        self.strays += dropped + unknown
        self.notes(Note(t_s, "bus", "stray_frames",
                        f"bus: {dropped} malformed frame(s) dropped, {unknown} from unknown ids "
                        "or of unexpected types ignored; control goes on", Level.WARN))

    # ------------------------------------------------------------------ modules

    def check_modules(self, t_s: float, result: TickResult) -> None:
        """After the modules stepped: tension, estimator, limits and saturation."""
        for m in self.robot.modules:
            if m.state is State.FREE:
                continue
            w = self.watch(m)
            self._overtension(m, w, t_s)
            if m.stepped and (m.state is State.CONTROL or m.calibrated):
                pull = self.tension.pull_n
                w.steps.add(m.control.step.input("f_applied"),
                            [max(pull[i] * sign, 0.0) for i, sign, _ in w.wires])
                if self._estimator(m, w, t_s) or self._limits(m, w, t_s, result):
                    continue
                if m.state is State.CONTROL:
                    self._saturation(m, w, t_s)

    def _overtension(self, m: AttachedModule, w: _ModuleWatch, t_s: float) -> None:
        s, pull = w.settings, self.tension.pull_n
        k, over = -1, -math.inf
        for i, (motor, sign, f_max) in enumerate(w.wires):
            v = pull[motor] * sign - f_max
            if v > over:  # NaN (a reply missing) never is
                k, over = i, v
        if k < 0:  # every reply missing: nothing measured, hold the count
            return
        if not over > s.overtension_margin_n:
            w.overtension.clear()
            return
        if w.overtension.hit(self.tick) >= s.overtension_ticks:
            f_max = w.wires[k][2]
            self._free(m, t_s, "overtension",
                       f"wire {m.body.wires[k].name} ({m.motor_names[k]}): measured "
                       f"{over + f_max:.0f} N over its {f_max:g} N limit for "
                       f"{w.overtension.n} ticks", w.overtension.since)

    def _estimator(self, m: AttachedModule, w: _ModuleWatch, t_s: float) -> bool:
        s, out = w.settings, m.control.out
        residual = float(out.residual_m[0])
        # the step allowance costs a few length evaluations: only past the limit itself
        if out.converged[0] == 1.0 and (residual <= s.max_residual_m or residual <= (
                s.max_residual_m + w.steps.allowance_m(m.control))):
            w.estimator.clear()
            return False
        if w.estimator.hit(self.tick) < s.estimator_ticks:
            return False
        what = (f"wire lengths no pose explains (residual {1000 * residual:.1f} mm > "
                f"{1000 * s.max_residual_m:g} mm: a wire slipped or broke?)"
                if residual > s.max_residual_m else "the estimator did not converge")
        self._free(m, t_s, "estimator", f"{what} for {w.estimator.n} ticks", w.estimator.since)
        return True

    def _limits(self, m: AttachedModule, w: _ModuleWatch, t_s: float, result: TickResult
                ) -> bool:
        s = w.settings
        if float(m.control.out.residual_m[0]) <= LIMIT_CHECK_FROM * s.max_residual_m:
            return False
        theta = np.array([result.feedback[i].position_rad for i in m.wiring.motor_index])
        past = beyond_limits(m.control, theta)
        if past is not None and past.max() > s.limit_margin:  # unless a step's stretch explains it
            past = beyond_limits(m.control, theta, w.steps)
        if past is None or not past.max() > s.limit_margin:
            return False
        k = int(past.argmax())
        master = m.body.masters[k]
        self._free(m, t_s, "limits",
                   f"q̂ held at {master.name}'s limit while the wires put it "
                   f"{past[k] * (master.hi - master.lo):.3g} {master.unit} beyond (margin "
                   f"{100 * s.limit_margin:g} % of the range): a wire slipped or a turn count "
                   "was lost?", self.tick)
        return True

    def _saturation(self, m: AttachedModule, w: _ModuleWatch, t_s: float) -> None:
        s, c = w.settings, m.control
        if c.step.input("tension_mode")[0] == 1.0:
            w.saturated_since = w.stalled_since = None
            return
        unmet = max(abs(x) for x in c.out.tau_unmet.tolist())  # floats: a few masters a tick
        if unmet <= s.saturation_unmet:
            w.saturated_since = None
        elif w.saturated_since is None:
            w.saturated_since = t_s
        elif t_s - w.saturated_since >= s.saturation_warn_s:
            self._warn(m, t_s, f"the tensions cannot meet τ_ref (unmet {unmet:.2f}) for "
                               f"{s.saturation_warn_s:g} s")
            w.saturated_since = t_s  # warn again after another interval
        still = w.saturated_since is None and not c.dq_ref.any()  # q_ref has arrived
        off = np.abs(c.q_ref - c.out.q_hat) / (c.q_hi - c.q_lo) if still else None
        worst = 0.0 if off is None else float(off.max())  # moving: not measured, no stall
        if not worst > s.stall_share:
            w.stalled_since = None
        elif w.stalled_since is None or worst < w.stalled_off - s.stall_share / 2:
            w.stalled_since, w.stalled_off = t_s, worst  # (again) while it still closes in
        elif t_s - w.stalled_since >= s.saturation_warn_s:
            k = int(off.argmax())
            master = m.body.masters[k]
            self._warn(m, t_s, f"q̂ stays {off[k] * (master.hi - master.lo):.3g} {master.unit} "
                               f"from q_ref on {master.name} for {s.saturation_warn_s:g} s while "
                               "the tensions meet τ_ref: a load holds it, or a wire is slack")
            w.stalled_since = t_s

    def _warn(self, m: AttachedModule, t_s: float, what: str) -> None:
        self.warnings += 1
        self.notes(Note(t_s, m.name, "saturated", f"{m.name}: {what}", Level.WARN))

    # ------------------------------------------------------------------ freeing

    def _free(self, m: AttachedModule, t_s: float, kind: str, why: str, since: int) -> None:
        if m.state is State.FREE:
            return
        self.faults += 1
        m.request(Request.FREE, t_s, self.notes, reason=why, fault=True)
        self.robot.scatter(m)
        self.answers.append(Answer(kind, m.name, why, since, self.tick, t_s))
        w = self.watch(m)
        w.overtension.clear()
        w.estimator.clear()
        w.saturated_since = w.stalled_since = None


def _describe(e: object) -> str:
    if isinstance(e, ev.SendFailed):
        return f"a send to {e.name} failed ({e.error})"
    if isinstance(e, ev.BusError):
        return f"{e.kind}: {e.detail}"
    return type(e).__name__
