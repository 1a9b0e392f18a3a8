"""The operator's commands: one table that the console, its help and completion, and scripts share.

Every command parses its own words and either returns a reply line or raises
`RefusedCommand` (the request is not allowed now: the state is unchanged) or
`UsageError` (the line itself is wrong). Anything that touches a module runs
at a tick boundary through `Session.at_boundary`.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from runtime.core.errors import DwdError, RefusedCommand
from runtime.core.notes import Level
from runtime.robot.attached import AttachedModule
from runtime.robot.states import Request, State
from runtime.session.session import Session

_LEVEL = re.compile(r"L\d+")
MAX_WORD = 64  # the longest word a command line may hold (module names are at most 64)


class UsageError(DwdError):
    """A command line that cannot be read: unknown command, wrong arguments."""


class WaitTimeout(DwdError):
    """A `wait` whose condition did not come true in time (a script then fails)."""


class Quit(Exception):
    """The operator asked to leave."""


@dataclass(frozen=True)
class Command:
    name: str
    usage: str
    help: str
    run: Callable[[Session, list[str]], str]
    completes: str = ""  # "module" (attached or generated), "state" after a module


def _number(word: str, what: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise UsageError(f"{what} must be a number, got {word!r}") from None
    if not math.isfinite(value):
        raise UsageError(f"{what} must be a finite number, got {word!r}")
    return value


def _module(s: Session, args: list[str], kind: str, what: str) -> tuple[
        AttachedModule, list[str]]:
    """The module the first word names, else the attached arm / end-effector (`kind`)."""
    if args and not _is_number(args[0]) and not _LEVEL.fullmatch(args[0]):
        name = args[0]
        return s.at_boundary(lambda: s.robot.get(name)), args[1:]
    default = s.at_boundary(lambda: s.robot.arm if kind == "arm" else s.robot.ee)
    if default is None:
        role = "an arm" if kind == "arm" else "an end-effector"
        raise RefusedCommand(f"{what}: no module named and {role} is not attached")
    return default, args


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def _one_module(args: list[str], usage: str) -> str:
    if len(args) != 1:
        raise UsageError(f"usage: {usage}")
    return args[0]


# ---------------------------------------------------------------------- the commands

def do_status(s: Session, args: list[str]) -> str:
    if args:
        raise UsageError("usage: status")

    def read() -> str:
        f = s.loop.figures()
        lines = [f"loop: {f.rate_hz:g} Hz set, {f.achieved_hz:.1f} Hz achieved, "
                 f"t = {s.loop.t_s:.3f} s, {f.ticks} ticks, {f.overruns} overruns, tick "
                 f"{f.tick_us_median:.0f} µs median / {f.tick_us_p99:.0f} p99 / "
                 f"{f.tick_us_max:.0f} max, jitter {f.period_jitter_us:.0f} µs"]
        last = s.loop.last
        if last is not None:
            lines.append("motors: " + "  ".join(
                f"{fb.name} {fb.torque_nm:+.2f} N m {fb.temperature_c:.0f} °C"
                f"{'' if fb.fresh else ' (no reply)'}" for fb in last.feedback))
        mods = s.robot.modules
        lines += [m.status() for m in mods] or ["no module attached"]
        return "\n".join(lines)

    return s.at_boundary(read)


def do_modules(s: Session, args: list[str]) -> str:
    if args:
        raise UsageError("usage: modules")
    rows = [f"{e.name:22s} {e.kind:13s} {e.status}" for e in s.catalog.entries()
            if e.kind != "motor_unit"]
    return "\n".join(rows) or "no generated modules; run `make generate`"


def do_attach(s: Session, args: list[str]) -> str:
    return s.attach(_one_module(args, "attach <module>"))


def do_detach(s: Session, args: list[str]) -> str:
    return s.detach(_one_module(args, "detach <module>"))


def _request(req: Request, usage: str) -> Callable[[Session, list[str]], str]:
    def run(s: Session, args: list[str]) -> str:
        force = "--force" in args
        words = [a for a in args if a != "--force"]
        if force and req is not Request.CALIBRATE:
            raise UsageError(f"usage: {usage}")
        name = _one_module(words, usage)

        def apply() -> str:
            m = s.robot.get(name)
            m.request(req, s.loop.t_s, s.note, force=force)
            return f"{name}: {m.state}"

        return s.at_boundary(apply)

    return run


def do_free(s: Session, args: list[str]) -> str:
    if len(args) > 1:
        raise UsageError("usage: free [<module>]")
    if args:
        return _request(Request.FREE, "free [<module>]")(s, args)

    def apply() -> str:
        s.robot.free_all(s.loop.t_s, s.note, "operator: free")
        return "every module FREE"

    return s.at_boundary(apply)


def do_target(s: Session, args: list[str]) -> str:
    if "random" in args:
        return _random_target(s, [a for a in args if a != "random"])
    duration = None
    if "--duration" in args:
        k = args.index("--duration")
        if k + 1 >= len(args):
            raise UsageError("--duration needs seconds")
        duration = _number(args[k + 1], "--duration")
        if duration <= 0:
            raise UsageError("--duration must be > 0 s")
        args = args[:k] + args[k + 2:]
    m, rest = _module(s, args, "arm", "target")
    n = len(m.body.masters)
    if len(rest) != n:
        names = " ".join(f"<{x.name}>" for x in m.body.masters)
        raise UsageError(f"usage: target [{m.name}] {names} [--duration S] ({n} values, got "
                         f"{len(rest)})")
    q = np.array([_number(w, m.body.masters[i].name) for i, w in enumerate(rest)])
    took = s.at_boundary(lambda: m.target(q, s.loop.t_s, duration))
    goal = ", ".join(f"{x.name} {v:g}" for x, v in zip(m.body.masters, q, strict=True))
    return f"{m.name}: moving to {goal} in {took:.2f} s"


def _random_target(s: Session, args: list[str]) -> str:
    """A target drawn from the session's seeded stream, inside the central 80 % of each range."""
    m, rest = _module(s, args, "arm", "target random")
    if rest:
        raise UsageError("usage: target random [<module>]")
    lo, hi = m.body.q_lo, m.body.q_hi
    q = lo + (0.1 + 0.8 * s.rng.random(len(lo))) * (hi - lo)
    return do_target(s, [m.name, *(f"{v:.6f}" for v in q)])


def do_phase(s: Session, args: list[str]) -> str:
    if not args:
        raise UsageError("usage: phase <title...>")
    title = " ".join(args)
    s.at_boundary(lambda: s.say("robot", "phase", f"phase: {title}"))
    return f"phase: {title}"


def do_place(s: Session, args: list[str]) -> str:
    if args != ["objects"]:
        raise UsageError("usage: place objects")
    if s.world is None:
        raise RefusedCommand("place: this bus has no simulated world; put objects in reach "
                             "by hand")
    s.world.place_objects()
    s.at_boundary(lambda: s.say("robot", "placed", "the objects were put in the gripper's "
                                "reach"))
    return "objects placed in the gripper's reach"


def do_grasp(s: Session, args: list[str]) -> str:
    m, rest = _module(s, args, "end_effector", "grasp")
    if len(rest) != 1:
        n = len(m.body.control.tension_levels_n)
        raise UsageError(f"usage: grasp [{m.name}] <N | L1..L{n}>")
    word = rest[0]
    levels = m.body.control.tension_levels_n
    if _LEVEL.fullmatch(word):
        k = int(word[1:])
        if not 1 <= k <= len(levels):
            raise RefusedCommand(f"{m.name}: tension levels are L1..L{len(levels)} "
                                 f"({', '.join(f'{v:g} N' for v in levels)})")
        tension = levels[k - 1]
    else:
        tension = _number(word, "grasp tension (N)")
    s.at_boundary(lambda: m.grasp_at(tension, s.loop.t_s))
    return f"{m.name}: closing at {tension:g} N"


def do_open(s: Session, args: list[str]) -> str:
    m, rest = _module(s, args, "end_effector", "open")
    if rest:
        raise UsageError("usage: open [<module>]")
    if m.body.kind != "end_effector":
        raise RefusedCommand(f"{m.name} is an arm; open is for end-effectors")
    took = s.at_boundary(lambda: m.target(m.body.calibration.q0, s.loop.t_s))
    return f"{m.name}: opening ({took:.2f} s)"


def do_width(s: Session, args: list[str]) -> str:
    m, rest = _module(s, args, "end_effector", "width")
    if len(rest) != 1:
        raise UsageError("usage: width [<module>] <metres>")
    c = m.body.control
    if c.width_open_m is None:
        raise RefusedCommand(f"{m.name} has no width mode (modes: {', '.join(c.modes)})")
    width = _number(rest[0], "width (m)")
    q = np.array([(width - c.width_open_m) / c.width_per_master])
    took = s.at_boundary(lambda: m.target(q, s.loop.t_s))
    return f"{m.name}: to {width * 1000:.1f} mm in {took:.2f} s"


def do_wait(s: Session, args: list[str]) -> str:
    if len(args) == 1 and args[0] not in ("engaged", "settled", "state"):
        seconds = _number(args[0], "wait seconds")
        if seconds < 0:
            raise UsageError("wait needs seconds ≥ 0")
        s.advance(seconds)
        return f"waited {seconds:g} s"
    if not args or args[0] not in ("engaged", "settled", "state"):
        raise UsageError("usage: wait <s> | wait engaged <module> [timeout_s] | "
                         "wait settled <module> [timeout_s] | wait state <module> <STATE> "
                         "[timeout_s]")
    what, rest = args[0], args[1:]
    need = 2 if what == "state" else 1
    if len(rest) not in (need, need + 1):
        raise UsageError(f"usage: wait {what} <module>{' <STATE>' if what == 'state' else ''} "
                         "[timeout_s]")
    name = rest[0]
    timeout = _number(rest[need], "timeout") if len(rest) > need else (
        {"engaged": 35.0, "settled": 15.0, "state": 30.0}[what])
    m = s.at_boundary(lambda: s.robot.get(name))
    if what == "state":
        try:
            want = State(rest[1].upper())
        except ValueError:
            raise UsageError(f"unknown state {rest[1]!r}; states are "
                             f"{', '.join(x.value for x in State)}") from None
        cond = lambda: m.state is want  # noqa: E731
    elif what == "engaged":
        cond = lambda: m.engaged  # noqa: E731
    else:
        cond = lambda: m.settled  # noqa: E731
    started = s.at_boundary(lambda: s.loop.t_s)
    if not s.wait_until(cond, timeout, what):
        state = s.at_boundary(lambda: m.state)
        raise WaitTimeout(f"wait {what} {name}: not {what} after {timeout:g} s (state {state})")
    return f"{name}: {what} after {s.at_boundary(lambda: s.loop.t_s) - started:.2f} s"


def do_quit(s: Session, args: list[str]) -> str:
    raise Quit


def do_help(s: Session, args: list[str]) -> str:
    if args:
        c = COMMANDS.get(args[0])
        if c is None:
            raise UsageError(f"no command {args[0]!r}; commands: {', '.join(COMMANDS)}")
        return f"{c.usage}\n  {c.help}"
    return "\n".join(f"{c.usage}\n" + textwrap.fill(c.help, 88, initial_indent="    ",
                                                   subsequent_indent="    ")
                     for c in COMMANDS.values())


COMMANDS: dict[str, Command] = {c.name: c for c in (
    Command("help", "help [<command>]", "this list, or one command's usage", do_help),
    Command("status", "status", "per module: state, q̂, q_ref, tensions, engagement; motors; "
            "the loop's rate and timing", do_status),
    Command("modules", "modules", "the generated modules and whether each loads", do_modules),
    Command("attach", "attach <module>", "load the module's library and start ATTACH (turn "
            "its motors until every feature engages)", do_attach, "module"),
    Command("detach", "detach <module>", "FREE (zero tension), then unload it", do_detach,
            "module"),
    Command("calibrate", "calibrate <module> [--force]", "hold the calibration tensions until "
            "it settles, then record θ0 and l0 (--force: before every path engaged)",
            _request(Request.CALIBRATE, "calibrate <module> [--force]"), "module"),
    Command("control", "control <module>", "track targets (only after a finished CALIBRATE)",
            _request(Request.CONTROL, "control <module>"), "module"),
    Command("free", "free [<module>]", "zero tension: one module, or every module", do_free,
            "module"),
    Command("target", "target [<module>] <q...>|random [--duration S]", "move q_ref to the "
            "target along a minimum-jerk path (the arm by default; refused outside the limits; "
            "random: a seeded target inside the range)", do_target, "module"),
    Command("grasp", "grasp [<module>] <N | L1..Ln>", "close by a wire tension or a named "
            "level (the end-effector by default)", do_grasp, "module"),
    Command("open", "open [<module>]", "open the end-effector (back to its calibration pose)",
            do_open, "module"),
    Command("width", "width [<module>] <m>", "parallel gripper: jaw width in metres", do_width,
            "module"),
    Command("wait", "wait <s> | wait engaged|settled <module> [timeout] | wait state <module> "
            "<STATE> [timeout]", "wait for time or a condition; a timeout fails a script",
            do_wait, "module"),
    Command("phase", "phase <title...>", "mark the start of a phase of a session (logs, "
            "the demo's table)", do_phase),
    Command("place", "place objects", "simulator: the operator's hands put the objects in "
            "the gripper's reach", do_place),
    Command("quit", "quit", "every module FREE, motors stopped, logs closed", do_quit),
)}


def execute(s: Session, line: str) -> str | None:
    """Run one command line ('#' starts a comment); None for a blank line."""
    words = line.split("#", 1)[0].split()
    if not words:
        return None
    text = " ".join(words)
    if len(text) > 120:  # the session's log keeps a line, not a page
        text = text[:120] + "…"
    if words[0] not in _QUIET:
        s.at_boundary(lambda: s.say("operator", "command", f"> {text}"))
    try:
        long = next((w for w in words if len(w) > MAX_WORD), None)
        if long is not None:  # bounds every reply that quotes a word back
            raise UsageError(f"a word of {len(long)} characters ({long[:20]!r}…); names and "
                             f"numbers are at most {MAX_WORD}")
        cmd = COMMANDS.get(words[0])
        if cmd is None:
            raise UsageError(f"unknown command {words[0]!r}; type help (commands: "
                             f"{', '.join(COMMANDS)})")
        return cmd.run(s, words[1:])
    except DwdError as exc:
        why = f"refused: {text}: {exc}"
        s.at_boundary(lambda: s.say("operator", "refused", why, Level.WARN))
        raise


#: Commands that only read: not worth a line in the session's log each time.
_QUIET = {"help", "status", "modules"}
