"""The operator's command table: each command's usage, help and example written once.

The console's `help`, its completion, the usage line of a malformed command and
scripts all read this one table. A command that takes a module may leave it
out: `pick` then chooses the only attached module that fits and says so.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

from runtime.core.errors import DwdError, RefusedCommand
from runtime.robot.attached import AttachedModule
from runtime.session.session import Session

LEVEL = re.compile(r"L\d+")


class UsageError(DwdError):
    """A command line that cannot be read: unknown command, wrong arguments."""


class WaitTimeout(DwdError):
    """A `wait` whose condition did not come true in time (a script then fails)."""


class Quit(Exception):
    """The operator asked to leave."""


class Watch(Exception):
    """`watch`: the console redraws the status block until a key (a script cannot)."""

    def __init__(self, module: str | None) -> None:
        super().__init__(module)
        self.module = module


class WrongArgs(Exception):
    """Raised by a command whose words do not fit its usage; `execute` quotes the usage."""

    def __init__(self, detail: str = "") -> None:
        super().__init__(detail)
        self.detail = detail


Run = Callable[[Session, list[str]], str]


@dataclass(frozen=True)
class Command:
    name: str
    usage: str  # starts with the name: `calibrate [<module>] [--force]`
    help: str
    example: str
    run: Run
    completes: str = ""  # "module": attached modules; "attach": modules that can go on now

    def usage_error(self, detail: str = "") -> UsageError:
        return UsageError(f"usage: {self.usage}" + (f" ({detail})" if detail else ""))


COMMANDS: dict[str, Command] = {}


def command(usage: str, help: str, example: str, completes: str = "") -> Callable[[Run], Run]:
    """Put a `do_<name>` function in the table (in the order they are defined)."""
    def register(run: Run) -> Run:
        name = usage.split()[0]
        COMMANDS[name] = Command(name, usage, help, example, run, completes)
        return run

    return register


def number(word: str, what: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise UsageError(f"{what} must be a number, got {word!r}") from None
    if not math.isfinite(value):
        raise UsageError(f"{what} must be a finite number, got {word!r}")
    return value


def is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def names_a_module(word: str) -> bool:
    """A first word that is not a value (number, tension level, option) names a module."""
    return not (is_number(word) or LEVEL.fullmatch(word) or word.startswith("--"))


#: how well an attached module fits a command left without a module: 2 the natural next
#: step (the engaged module for calibrate, the arm for target), 1 allowed, 0 not
Fit = Callable[[AttachedModule], int]


@dataclass(frozen=True)
class Picked:
    module: AttachedModule
    rest: list[str]
    chosen: str  # "" when the operator named it, else why this one

    def said(self, reply: str) -> str:
        """The reply, and which module was chosen (and why) when none was named."""
        if not self.chosen:
            return reply
        name = self.module.name
        return f"{reply} ({'' if reply.startswith(name) else name + ': '}{self.chosen})"


def pick(s: Session, args: list[str], what: str, fit: Fit, because: str, wants: str
         ) -> Picked:
    """The module the first word names, else the only attached module that fits best.

    `because` says why the chosen one fits, `wants` what would. Refused, saying why, when
    none fits or several fit equally: the operator names one."""
    if args and names_a_module(args[0]):
        name = args[0]
        return Picked(s.at_boundary(lambda: s.robot.get(name)), args[1:], "")
    mods = s.at_boundary(lambda: [(m, fit(m)) for m in s.robot.modules])
    if not mods:
        raise RefusedCommand(f"{what}: no module is attached; attach one first")
    best = max(rank for _, rank in mods)
    top = [m for m, rank in mods if rank == best and rank > 0]
    if len(top) == 1:
        why = "the only module attached" if len(mods) == 1 else because
        return Picked(top[0], args, why)
    if not top:
        on = ", ".join(f"{m.name} ({m.state})" for m, _ in mods)
        raise RefusedCommand(f"{what} needs {wants}; attached: {on}")
    names = " or ".join(m.name for m in top)
    raise RefusedCommand(f"{what} which module? {names}; e.g. {what} {top[0].name}")
