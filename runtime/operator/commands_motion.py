"""The motion commands: target (an arm's joints), grasp, open and width (an end-effector's).

Each states its refusals in what the operator typed: a target in the masters'
own units, a grasp in newtons, a width in the jaws' metres (and millimetres).
Without a module name, target means the arm and the others the end-effector
(or the only module attached).
"""

from __future__ import annotations

import numpy as np

from runtime.core.errors import RefusedCommand
from runtime.operator.command_table import LEVEL, Picked, WrongArgs, command, number, pick
from runtime.robot.attached import AttachedModule
from runtime.session.session import Session


def _arm_first(m: AttachedModule) -> int:
    return 2 if m.body.kind == "arm" else 1


def _end_effector(m: AttachedModule) -> int:
    return 2 if m.body.kind == "end_effector" else 0


def _ee(s: Session, args: list[str], what: str) -> Picked:
    return pick(s, args, what, _end_effector, "the end-effector", "an end-effector")


@command("target [<module>] <q...>|random [--duration S]", "move q_ref to the target along a "
         "minimum-jerk path (the arm by default; refused outside the limits; random: a seeded "
         "target inside the range)", "target 0.3 0.2 --duration 2", "module")
def do_target(s: Session, args: list[str]) -> str:
    duration = None
    if "--duration" in args:
        k = args.index("--duration")
        if k + 1 >= len(args):
            raise WrongArgs("--duration needs seconds")
        duration = number(args[k + 1], "--duration")
        if duration <= 0:
            raise WrongArgs("--duration must be > 0 s")
        args = args[:k] + args[k + 2:]
    draw = "random" in args
    p = pick(s, [a for a in args if a != "random"], "target", _arm_first, "the arm",
             "a module")
    m, rest = p.module, p.rest
    n = len(m.body.masters)
    if draw:
        if rest:
            raise WrongArgs("random takes no values")
        lo, hi = m.body.q_lo, m.body.q_hi  # inside the central 80 % of each range
        q = lo + (0.1 + 0.8 * s.rng.random(n)) * (hi - lo)
    else:
        if len(rest) != n:
            names = " ".join(f"<{x.name}>" for x in m.body.masters)
            raise WrongArgs(f"{m.name} takes {names}: {n} values, got {len(rest)}")
        q = np.array([number(w, m.body.masters[i].name) for i, w in enumerate(rest)])
    took = s.at_boundary(lambda: m.target(q, s.loop.t_s, duration))
    goal = ", ".join(f"{x.name} {v:g}" for x, v in zip(m.body.masters, q, strict=True))
    return p.said(f"{m.name}: moving to {goal} in {took:.2f} s")


@command("grasp [<module>] <N | L1..Ln>", "close by a wire tension in newtons or a named "
         "level (the end-effector by default)", "grasp L2", "module")
def do_grasp(s: Session, args: list[str]) -> str:
    p = _ee(s, args, "grasp")
    m = p.module
    levels = m.body.control.tension_levels_n
    if len(p.rest) != 1:
        raise WrongArgs(f"{m.name}: a tension in N, or L1..L{len(levels)}")
    word = p.rest[0]
    if LEVEL.fullmatch(word):
        k = int(word[1:])
        if not 1 <= k <= len(levels):
            raise RefusedCommand(f"{m.name}: tension levels are L1..L{len(levels)} "
                                 f"({', '.join(f'{v:g} N' for v in levels)})")
        tension = levels[k - 1]
    else:
        tension = number(word, "grasp tension (N)")
    s.at_boundary(lambda: m.grasp_at(tension, s.loop.t_s))
    return p.said(f"{m.name}: closing at {tension:g} N")


@command("open [<module>]", "open the end-effector (back to its calibration pose)", "open",
         "module")
def do_open(s: Session, args: list[str]) -> str:
    p = _ee(s, args, "open")
    if p.rest:
        raise WrongArgs
    m = p.module
    if m.body.kind != "end_effector":
        raise RefusedCommand(f"{m.name} is an arm; open is for end-effectors")
    took = s.at_boundary(lambda: m.target(m.body.calibration.q0, s.loop.t_s))
    return p.said(f"{m.name}: opening ({took:.2f} s)")


@command("width [<module>] <metres>", "parallel gripper: the jaws' opening in metres; when "
         "they stop, a note says the width they reached (and why, if short)", "width 0.03",
         "module")
def do_width(s: Session, args: list[str]) -> str:
    p = _ee(s, args, "width")
    m = p.module
    if len(p.rest) != 1:
        raise WrongArgs
    c = m.body.control
    if c.width_open_m is None:
        raise RefusedCommand(f"{m.name} has no width mode (modes: {', '.join(c.modes)})")
    word = p.rest[0]
    width = number(word, "width (m)")
    lo, hi = sorted(c.width_open_m + c.width_per_master * np.array([m.body.q_lo[0],
                                                                    m.body.q_hi[0]]))
    if not lo <= width <= hi:
        raise RefusedCommand(f"{m.name}: width {word} m ({width * 1000:g} mm) is outside the "
                             f"jaws' {lo * 1000:.1f}..{hi * 1000:.1f} mm; width takes metres "
                             f"({lo:g}..{hi:g})")
    took = s.at_boundary(lambda: m.target_width(width, s.loop.t_s))
    return p.said(f"{m.name}: to {width * 1000:.1f} mm in {took:.2f} s")
