"""`wait`: for loop time, or until a module is engaged, settled or in a state.

In a script a `wait` that times out fails the script; on the console it is a
refusal that says the state the module is in.
"""

from __future__ import annotations

from runtime.operator.command_table import (
    UsageError,
    WaitTimeout,
    WrongArgs,
    command,
    names_a_module,
    number,
    pick,
)
from runtime.robot.attached import AttachedModule
from runtime.robot.states import State
from runtime.session.session import Session

CONDITIONS = ("engaged", "settled", "state")
TIMEOUT_S = {"engaged": 35.0, "settled": 15.0, "state": 30.0}

_FIT = {  # without a module: the one that is waiting for this condition
    "engaged": (lambda m: 2 if m.state is State.ATTACH else 0, "the only module in ATTACH",
                "a module in ATTACH"),
    "settled": (lambda m: 2 if m.state in (State.CALIBRATE, State.CONTROL) else 0,
                "the only module calibrating or in control",
                "a module in CALIBRATE or CONTROL"),
    "state": (lambda m: 1, "", "a module"),
}


@command("wait <s> | wait engaged|settled [<module>] [timeout_s] | wait state [<module>] "
         "<STATE> [timeout_s]", "wait for loop time or a condition; a timeout fails a script",
         "wait engaged rigid_arm 40", "module")
def do_wait(s: Session, args: list[str]) -> str:
    if len(args) == 1 and args[0] not in CONDITIONS:
        seconds = number(args[0], "wait seconds")
        if seconds < 0:
            raise WrongArgs("wait needs seconds ≥ 0")
        s.advance(seconds)
        return f"waited {seconds:g} s"
    if not args or args[0] not in CONDITIONS:
        raise WrongArgs
    what, rest = args[0], args[1:]
    fit, because, wants = _FIT[what]
    # `wait state CONTROL` leaves the module out: a state's name is not a module's
    named = bool(rest) and names_a_module(rest[0]) and not (
        what == "state" and _is_state(rest[0]) and not _is_attached(s, rest[0]))
    p = pick(s, rest if named else [], f"wait {what}", fit, because, wants)
    rest = p.rest if named else rest
    need = 1 if what == "state" else 0
    if len(rest) not in (need, need + 1):
        raise WrongArgs
    timeout = number(rest[need], "timeout") if len(rest) > need else TIMEOUT_S[what]
    m = p.module
    cond = _condition(m, what, rest[0] if need else "")
    started = s.at_boundary(lambda: s.loop.t_s)
    if what != "state" and s.at_boundary(lambda: m.state is not State.FREE):
        # a fault (or the operator) freeing the module ends the wait: it cannot come true
        met = cond
        cond = lambda: met() or m.state is State.FREE  # noqa: E731
    met_in_time = s.wait_until(cond, timeout, what)
    if met_in_time and s.at_boundary(lambda: m.state is State.FREE):
        raise WaitTimeout(f"wait {what} {m.name}: it went FREE after "
                          f"{s.at_boundary(lambda: s.loop.t_s) - started:.2f} s (the note "
                          f"above says why); attach {m.name} to try again")
    if not met_in_time:
        state = s.at_boundary(lambda: m.state)
        raise WaitTimeout(f"wait {what} {m.name}: not {what} after {timeout:g} s "
                          f"(state {state})")
    return p.said(f"{m.name}: {what} after {s.at_boundary(lambda: s.loop.t_s) - started:.2f} s")


def _condition(m: AttachedModule, what: str, state_word: str):
    if what == "state":
        if not _is_state(state_word):
            raise UsageError(f"unknown state {state_word!r}; states are "
                            f"{', '.join(x.value for x in State)}")
        want = State(state_word.upper())
        return lambda: m.state is want
    if what == "engaged":
        return lambda: m.engaged
    return lambda: m.settled


def _is_state(word: str) -> bool:
    return word.upper() in State.__members__


def _is_attached(s: Session, name: str) -> bool:
    return s.at_boundary(lambda: any(m.name == name for m in s.robot.modules))
