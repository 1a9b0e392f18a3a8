"""The soak: the demo scenario over and over in one lock-step session, with random faults.

`Soak.run(minutes)` executes the shipped scenario's lines (the console's own
commands) in a loop until that much simulated time has passed. An injector
(a tick observer) puts a random fault on the robot every `every_s` (uniform
in [0.5, 1.5]·every_s) of simulated time, chosen among those that fit what is
attached at that moment; it checks that the fault was answered (the modules it
concerns FREE within `ANSWER_S`), then takes the fault away again. Between
lines the runner makes the robot whole: motors that latched a fault are
restarted, freed modules are attached, calibrated and controlled again, and the
line the fault interrupted is tried once more; what cannot be recovered so
restarts the scenario from its first line with nothing attached.

The simulator is reached only through the bus object (`dwd_lab.fault_scenarios`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dwd_lab.fault_scenarios import BY_NAME, Context
from runtime.core.errors import DwdError
from runtime.motors.events import TickResult
from runtime.motors.protocol import MotorMode
from runtime.operator.commands import execute
from runtime.robot.attached import AttachedModule
from runtime.robot.states import State
from runtime.session.session import Session

log = logging.getLogger(__name__)

ANSWER_S = 2.0  # a fault must be answered within this much simulated time
RETRIES = 3  # a line a fault interrupted is tried again after each recovery, this often
CLEAR_AFTER_S = 0.1  # the fault is taken away this long after it was injected and answered
#: faults the soak draws from: (scenario, whom: "module" or "all"); those that need a pose
#: prepared first (over-tension, saturation) or end the recording are left to the suite
FAULTS = (("silent_arm_motor", "module"), ("fault_bit", "module"), ("fault_report", "module"),
          ("overheat_cutout", "module"), ("hot_motor", "module"), ("motor_reset", "module"),
          ("lost_turn", "module"), ("wire_slip", "module"), ("wire_break", "module"),
          ("bus_off", "all"), ("network_down", "all"), ("send_failed", "all"))
_WIRE_FAULTS = ("wire_slip", "wire_break")  # on an arm's wire
_NEEDS_CONTROL = ("lost_turn", "wire_slip", "wire_break")  # seen by the estimator only


@dataclass
class Injected:
    name: str
    victims: tuple[str, ...]
    t_s: float
    tick: int
    answered_tick: int | None = None  # -1: not answered in time, or void


@dataclass
class SoakFigures:
    injected: int = 0
    answered: int = 0
    void: int = 0  # injected, but the script freed or detached the module before the answer
    unanswered: list[str] = field(default_factory=list)
    ticks_to_free_max: int = 0
    by_fault: dict[str, int] = field(default_factory=dict)
    passes_finished: int = 0
    restarts: int = 0  # scenario restarted from its first line after a failed recovery
    recoveries: int = 0  # modules made ready again after a fault
    lines: int = 0


class Injector:
    """A tick observer that injects, watches and clears the faults."""

    def __init__(self, soak: Soak, every_s: float, rng: np.random.Generator) -> None:
        self.soak, self.every_s, self.rng = soak, every_s, rng
        self._paused = True
        self.interrupt = False  # a fault was answered during the line in hand
        self.current: Injected | None = None
        self.next_s = 0.0
        self._answers0 = 0
        self._clear: Callable[[Context], None] | None = None
        self._ctx: Context | None = None

    @property
    def paused(self) -> bool:
        return self._paused

    @paused.setter
    def paused(self, value: bool) -> None:
        """Paused while the robot is made ready; the next fault comes a while after."""
        if self._paused and not value:  # the interval runs from the end of the pause
            self._schedule(self.soak.session.loop.t_s)
        self._paused = value

    def __call__(self, t_s: float, result: TickResult) -> None:
        if self.current is not None:
            self._watch(self.current, t_s)
        elif not self.paused and t_s >= self.next_s:
            self._inject(t_s)

    def _schedule(self, t_s: float) -> None:
        self.next_s = t_s + self.every_s * float(self.rng.uniform(0.5, 1.5))

    def _inject(self, t_s: float) -> None:
        s = self.soak.session
        live = [m for m in s.robot.modules if m.state is not State.FREE]
        control = [m for m in live if m.state is State.CONTROL]
        pools = {name: (live if whom == "all" else control if name in _NEEDS_CONTROL else live)
                 for name, whom in FAULTS}
        pools = {n: [m for m in p if n not in _WIRE_FAULTS or m.body.kind == "arm"]
                 for n, p in pools.items()}
        choices = [n for n, p in pools.items() if p]
        if not choices:
            self._schedule(t_s)
            return
        name = choices[int(self.rng.integers(len(choices)))]
        sc = BY_NAME[name]
        pool = pools[name]
        target = pool[int(self.rng.integers(len(pool)))]
        victims = tuple(m.name for m in live) if sc.victim == "all" else (target.name,)
        ctx = self.soak.context(target, sc.victim)
        self._answers0 = len(s.loop.safety.answers)
        sc.inject(ctx)
        self.current = Injected(name, victims, t_s, s.loop.ticks)
        f = self.soak.figures
        f.injected += 1
        f.by_fault[name] = f.by_fault.get(name, 0) + 1
        self._clear, self._ctx = sc.clear, ctx
        self.soak.restart_needed |= sc.motors_restart

    def _watch(self, c: Injected, t_s: float) -> None:
        s, f = self.soak.session, self.soak.figures
        if c.answered_tick is None:
            answers = list(s.loop.safety.answers)[self._answers0:]
            by = {a.module: a for a in answers}
            on = {m.name: m for m in s.robot.modules}
            if all(v in by for v in c.victims):
                c.answered_tick = s.loop.ticks
                self.interrupt = True
                f.answered += 1
                f.ticks_to_free_max = max(f.ticks_to_free_max,
                                          max(by[v].ticks_to_free for v in c.victims))
            elif any(v not in on or (on[v].state is State.FREE and v not in by)
                     for v in c.victims):  # the operator freed or detached it first
                c.answered_tick = -1
                f.injected -= 1
                f.void += 1
            elif t_s - c.t_s > ANSWER_S:
                f.unanswered.append(f"{c.name} at {c.t_s:.1f} s on {', '.join(c.victims)}")
                c.answered_tick = -1
        if c.answered_tick is not None and t_s - c.t_s > CLEAR_AFTER_S:
            if self._clear is not None and self._ctx is not None:
                self._clear(self._ctx)
            self.soak.faulted |= set(c.victims)
            self.current = None
            self._schedule(t_s)


class Soak:
    """One lock-step session running the scenario's lines in a loop, faults injected."""

    def __init__(self, session: Session, lines: list[tuple[int, str]], *, every_s: float,
                 seed: int) -> None:
        self.session, self.lines = session, lines
        self.figures = SoakFigures()
        self.restart_needed = False
        self.faulted: set[str] = set()  # modules freed by a fault, not yet made ready again
        self.recovered: set[str] = set()  # modules made ready again in this pass
        self.injector = Injector(self, every_s, np.random.default_rng(seed + 1))
        session.loop.observers.append(self.injector)
        # a wait the script is in ends when a fault has been answered, so the robot is made
        # ready again at once instead of after the wait's whole timeout
        self._wait_until = session.wait_until
        session.wait_until = self._wait_or_fault  # type: ignore[method-assign]

    def _wait_or_fault(self, condition: Callable[[], bool], timeout_s: float, what: str
                       ) -> bool:
        inj = self.injector
        if inj.paused:
            return self._wait_until(condition, timeout_s, what)
        done = self._wait_until(lambda: condition() or inj.interrupt, timeout_s, what)
        return done and not inj.interrupt

    def context(self, target: AttachedModule, victim: str) -> Context:
        """A scenario context in which `target` plays the scenario's victim (its actions act
        on `c.arm` or `c.ee`), the other role whatever else is attached."""
        others = [m for m in self.session.robot.modules if m is not target]
        other = others[0] if others else target
        if victim == "ee":
            return Context(self.session, other, target)
        return Context(self.session, target, other)

    def run(self, minutes: float, progress: Callable[[str], None] | None = None) -> SoakFigures:
        s = self.session
        end_s = 60.0 * minutes
        self.injector.next_s = s.loop.t_s + self.injector.every_s
        while s.loop.t_s < end_s:
            self._one_pass(end_s)
            if progress is not None:
                f = self.figures
                progress(f"  t = {s.loop.t_s:6.1f} s: {f.passes_finished} passes, "
                         f"{f.injected} faults injected, {f.answered} answered")
        self.injector.paused = True
        if self.injector.current is not None:  # let the last fault be answered
            self._wait_until(lambda: self.injector.current is None, 2 * ANSWER_S, "cleared")
        return self.figures

    def _one_pass(self, end_s: float) -> None:
        s = self.session
        self.injector.paused = False
        for _, line in self.lines:
            if s.loop.t_s >= end_s:
                return
            if self._done_by_recovery(line):
                continue
            self.figures.lines += 1
            self.injector.interrupt = False
            try:
                execute(s, line)
            except DwdError as exc:
                log.info("soak: %r failed (%s)", line, exc)
                if not any(self._recover() and self._retry(line) for _ in range(RETRIES)):
                    self._start_over()
                    return
                continue
            if not self._recover():
                self._start_over()
                return
        self.figures.passes_finished += 1
        self._start_over(counted=False)

    def _done_by_recovery(self, line: str) -> bool:
        """attach, calibrate or control of a module a recovery already brought to CONTROL."""
        words = line.split()
        if len(words) < 2 or words[0] not in ("attach", "calibrate", "control") or (
                words[1] not in self.recovered):
            return False
        m = next((x for x in self.session.robot.modules if x.name == words[1]), None)
        return m is not None and m.state is State.CONTROL

    def _retry(self, line: str) -> bool:
        if self._done_by_recovery(line):
            return True
        try:
            execute(self.session, line)
        except DwdError as exc:
            log.info("soak: %r failed again (%s)", line, exc)
            return False
        return True

    def _recover(self) -> bool:
        """Wait until the fault in hand was answered and cleared, then make the modules it
        freed ready again. False if that fails (the pass restarts)."""
        s = self.session
        inj = self.injector
        if inj.current is not None:
            self._wait_until(lambda: inj.current is None, 2 * ANSWER_S, "cleared")
        inj.interrupt = False
        freed = [m for m in s.robot.modules if m.state is State.FREE and m.name in self.faulted]
        self.faulted.clear()
        if not freed and not self._motors_down() and not self.restart_needed:
            return True
        inj.paused = True
        try:
            self._restart_motors()
            for m in sorted(freed, key=lambda m: m.body.kind != "arm"):
                for line in (f"attach {m.name}", f"wait engaged {m.name} 40",
                             f"calibrate {m.name}", f"wait settled {m.name} 15",
                             f"control {m.name}"):
                    execute(s, line)
                self.figures.recoveries += 1
                self.recovered.add(m.name)
        except DwdError as exc:
            log.warning("soak: recovery failed (%s); the scenario starts over", exc)
            return False
        finally:
            inj.paused = False
        return True

    def _motors_down(self) -> list[str]:
        last = self.session.loop.last
        if last is None:
            return []
        return [f.name for f in last.feedback if f.mode is not MotorMode.RUN or f.faults]

    def _restart_motors(self) -> None:
        s = self.session
        down = self._motors_down()
        if down or self.restart_needed:
            s.at_boundary(lambda: s.driver.restart(down or [m.name for m in
                                                             s.robot.unit.motors]))
            self.restart_needed = False
            s.wait_ticks(2)

    def _start_over(self, counted: bool = True) -> None:
        """Nothing attached, every motor up: the scenario can start from its first line."""
        s = self.session
        inj = self.injector
        inj.paused = True
        if inj.current is not None:
            self._wait_until(lambda: inj.current is None, 2 * ANSWER_S, "cleared")
        inj.interrupt = False
        self.faulted.clear()
        self.recovered.clear()
        if counted:
            self.figures.restarts += 1
        s.at_boundary(lambda: s.robot.free_all(s.loop.t_s, s.note, "soak: start over"))
        for m in sorted(s.robot.modules, key=lambda m: m.body.kind == "arm"):
            s.detach(m.name)
        if s.world is not None:
            s.world.release()
        self._restart_motors()
        inj.paused = False


def read_lines(path: Path) -> list[tuple[int, str]]:
    from runtime.operator.script import read_script

    return read_script(path)
