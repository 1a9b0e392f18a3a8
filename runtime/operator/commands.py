"""The operator's commands: one table that the console, its help and completion, and scripts share.

Every command parses its own words and either returns a reply line or raises
`RefusedCommand` (the request is not allowed now: the state is unchanged) or
`UsageError` (the line itself is wrong). Anything that touches a module runs
at a tick boundary through `Session.at_boundary`. The motion commands (target,
grasp, open, width) are in `runtime.operator.commands_motion`; `wait` in
`runtime.operator.commands_wait`.
"""

from __future__ import annotations

import textwrap

from runtime.core.errors import DwdError, RefusedCommand
from runtime.core.notes import Level
from runtime.model.catalog import BODY_KINDS
from runtime.operator.command_table import (
    COMMANDS,
    Command,
    Quit,
    UsageError,
    WaitTimeout,
    Watch,
    WrongArgs,
    command,
    pick,
)
from runtime.robot.attached import AttachedModule
from runtime.robot.states import Request, State
from runtime.session.session import Session

__all__ = ["COMMANDS", "Command", "Quit", "UsageError", "WaitTimeout", "Watch", "execute",
           "status_lines"]

MAX_WORD = 64  # the longest word a command line may hold (module names are at most 64)


def _no_args(args: list[str]) -> None:
    if args:
        raise WrongArgs


def _one(args: list[str]) -> str:
    if len(args) != 1:
        raise WrongArgs
    return args[0]


# ---------------------------------------------------------------------- reading

def status_lines(s: Session, only: str | None = None) -> list[str]:
    """The status block (read at a tick boundary): the loop, the motors, each module."""
    def read() -> list[str]:
        lines = [] if only else [_loop_line(s)]
        last = s.loop.last
        if last is not None and not only:
            lines.append("motors: " + "  ".join(
                f"{fb.name} {fb.torque_nm:+.2f} N m {fb.temperature_c:.0f} °C"
                f"{'' if fb.fresh else ' (no reply)'}" for fb in last.feedback))
        mods = [s.robot.get(only)] if only else s.robot.modules
        lines += [m.status() for m in mods] or ["no module attached"]
        return lines

    lines = s.at_boundary(read)
    warned = s.repeats.summary()
    if warned and not only:
        lines += ["warnings:", *(f"  {w}" for w in warned)]
    return lines


def _loop_line(s: Session) -> str:
    f = s.loop.figures()
    if not s.loop.realtime:  # lock-step: the wall clock says nothing about the robot
        return (f"loop: lock-step at {f.rate_hz:g} Hz, simulated t = {s.loop.t_s:.3f} s, "
                f"{s.loop.ticks} ticks, tick compute {f.tick_us_median:.0f} µs median")
    return (f"loop: {f.rate_hz:g} Hz set, {f.achieved_hz:.1f} Hz achieved, "
            f"t = {s.loop.t_s:.3f} s, {f.ticks} ticks, {f.overruns} overruns, tick "
            f"{f.tick_us_median:.0f} µs median / {f.tick_us_p99:.0f} p99 / "
            f"{f.tick_us_max:.0f} max, jitter {f.period_jitter_us:.0f} µs")


@command("help [<command>]", "this list, or one command's usage, what it does and an example",
         "help calibrate")
def do_help(s: Session, args: list[str]) -> str:
    if len(args) > 1:
        raise WrongArgs
    if args:
        c = COMMANDS.get(args[0])
        if c is None:
            raise UsageError(f"no command {args[0]!r}; commands: {', '.join(COMMANDS)}")
        return "\n".join([f"usage: {c.usage}", *_wrap(c.help), f"example: {c.example}"])
    return "\n".join(f"{c.usage}\n" + "\n".join(_wrap(c.help)) for c in COMMANDS.values()) + (
        "\nhelp <command> shows its example")


def _wrap(text: str) -> list[str]:
    return textwrap.wrap(text, 88, initial_indent="    ", subsequent_indent="    ")


@command("status", "per module: state, q̂, q_ref, tensions, engagement; motors; the loop "
         "(real time: rate and timing; lock-step: simulated time and ticks); warnings that "
         "repeated, with their counts", "status")
def do_status(s: Session, args: list[str]) -> str:
    _no_args(args)
    return "\n".join(status_lines(s))


@command("watch [<module>]", "the status block (or one module's line), redrawn in place "
         "until a key is pressed; console only", "watch parallel_gripper", "module")
def do_watch(s: Session, args: list[str]) -> str:
    if len(args) > 1:
        raise WrongArgs
    name = args[0] if args else None
    if name is not None:
        s.at_boundary(lambda: s.robot.get(name))  # refused now if it is not attached
    raise Watch(name)


@command("modules", "the generated modules that can be attached, whether each loads, and "
         "which are on the robot", "modules")
def do_modules(s: Session, args: list[str]) -> str:
    _no_args(args)
    on = s.at_boundary(lambda: {m.name: m.state for m in s.robot.modules})
    rows = [f"{e.name:22s} {e.kind:13s} {e.status}"
            + (f"  (attached, {on[e.name]})" if e.name in on else "")
            for e in s.catalog.entries() if e.kind in BODY_KINDS]
    return "\n".join(rows) or "no generated arm or end-effector; run `make generate`"


def attachable_now(s: Session) -> list[str]:
    """The generated modules that could go on the robot as it is (an arm first, then one
    end-effector on it): what `attach` completes and defaults to."""
    arm, ee, on = s.at_boundary(lambda: (s.robot.arm, s.robot.ee,
                                         {m.name for m in s.robot.modules}))
    want = () if ee is not None else ("end_effector",) if arm is not None else ("arm",)
    return [n for n, kind in s.catalog.kinds().items() if kind in want and n not in on]


@command("attach [<module>] [--instance <id>]", "load the module's library and start ATTACH "
         "(turn its motors until every feature engages); without a name, the only module that "
         "can go on now; --instance: this physical module's id, whose identification (see "
         "identify) the estimator then uses", "attach rigid_arm --instance arm-07", "attach")
def do_attach(s: Session, args: list[str]) -> str:
    instance = None
    if "--instance" in args:
        k = args.index("--instance")
        if k + 1 >= len(args):
            raise WrongArgs("--instance needs the module's id")
        instance = args[k + 1]
        args = args[:k] + args[k + 2:]
    if len(args) > 1:
        raise WrongArgs
    if args:
        return s.attach(args[0], instance)
    can = attachable_now(s)
    if len(can) != 1:
        raise WrongArgs(f"name one of {', '.join(can)}" if can else
                        "nothing more can go on: detach a module first")
    return s.attach(can[0], instance) + f" ({can[0]}: the only module that can go on now)"


@command("detach [<module>]", "FREE (zero tension), then unload it; an end-effector comes off "
         "before its arm", "detach parallel_gripper", "module")
def do_detach(s: Session, args: list[str]) -> str:
    if len(args) > 1:
        raise WrongArgs
    p = pick(s, args, "detach", lambda m: 2 if m is s.robot.ee or s.robot.ee is None else 0,
             "the outermost module", "a module")
    return p.said(s.detach(p.module.name))


def _calibrate_fit(m: AttachedModule) -> int:
    if m.state is State.ATTACH:
        return 2 if m.engaged else 1
    return 1


def _control_fit(m: AttachedModule) -> int:
    return 2 if m.holding_calibration else 0


def _request(s: Session, req: Request, args: list[str], force: bool, fit, because: str,
             wants: str) -> str:
    p = pick(s, args, req.value, fit, because, wants)
    if p.rest:
        raise WrongArgs

    def apply() -> str:
        p.module.request(req, s.loop.t_s, s.note, force=force)
        return f"{p.module.name}: {p.module.state}"

    return p.said(s.at_boundary(apply))


@command("calibrate [<module>] [--force]", "hold the calibration tensions until it settles, "
         "then record θ0 and l0 (--force: before every path engaged)", "calibrate rigid_arm",
         "module")
def do_calibrate(s: Session, args: list[str]) -> str:
    words = [a for a in args if a != "--force"]
    return _request(s, Request.CALIBRATE, words, len(words) < len(args), _calibrate_fit,
                    "the only module engaged and waiting to calibrate", "a module")


@command("control [<module>]", "track targets (only after a finished CALIBRATE)",
         "control rigid_arm", "module")
def do_control(s: Session, args: list[str]) -> str:
    if len(args) > 1 or "--force" in args:
        raise WrongArgs
    return _request(s, Request.CONTROL, args, False, _control_fit,
                    "the only module calibrated and waiting for control",
                    "a calibrated module (state CALIBRATE, settled)")


@command("free [<module>]", "zero tension: one module, or every module", "free", "module")
def do_free(s: Session, args: list[str]) -> str:
    if len(args) > 1:
        raise WrongArgs
    if args:
        return _request(s, Request.FREE, args, False, lambda m: 1, "", "a module")

    def apply() -> str:
        s.robot.free_all(s.loop.t_s, s.note, "operator: free")
        return "every module FREE"

    return s.at_boundary(apply)


# the motion commands and wait, in the table after the states' (help lists them so)
from runtime.operator import (  # noqa: E402, F401
    commands_identify,
    commands_motion,
    commands_wait,
)


@command("phase <title...>", "mark the start of a phase of a session (logs, the demo's table)",
         "phase pick and place")
def do_phase(s: Session, args: list[str]) -> str:
    if not args:
        raise WrongArgs
    title = " ".join(args)
    s.at_boundary(lambda: s.say("robot", "phase", f"phase: {title}"))
    return f"phase: {title}"


@command("place objects", "simulator: the operator's hands put the objects in the gripper's "
         "reach", "place objects")
def do_place(s: Session, args: list[str]) -> str:
    if args != ["objects"]:
        raise WrongArgs
    if s.world is None:
        raise RefusedCommand("place: this bus has no simulated world; put objects in reach "
                             "by hand")
    s.world.place_objects()
    s.at_boundary(lambda: s.say("robot", "placed", "the objects were put in the gripper's "
                                "reach"))
    return "objects placed in the gripper's reach"


@command("quit", "every module FREE, motors stopped, logs closed", "quit")
def do_quit(s: Session, args: list[str]) -> str:
    raise Quit


# ---------------------------------------------------------------------- one line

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
        try:
            return cmd.run(s, words[1:])
        except WrongArgs as exc:
            raise cmd.usage_error(exc.detail) from None
    except DwdError as exc:
        why = f"refused: {text}: {exc}"
        s.at_boundary(lambda: s.say("operator", "refused", why, Level.WARN))
        raise


#: Commands that only read: not worth a line in the session's log each time.
_QUIET = {"help", "status", "modules", "watch"}
