"""`dwd demo`: the paper's whole reconfiguration scenario on the simulator, start to finish.

It runs the shipped script `scenarios/paper_demo.dwd` (the console's own
format) and grades each of its phases against the simulator's truth, which it
reads through the simulated bus's `world` (never the controller's way in):
tracking RMSE of q̂ and of q_ref against the true joints reduced to the master
coordinates (and, for an underactuated arm, of each unit against the
equal-angle assumption), the width the estimator reads when a closing stalls
against the object's true width, whether the object stayed held while lifted,
and every path's engagement time. Exit code 0 only when every phase is ok; a
failed phase frees everything and says why.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dwd_lab.demo_health import Health
from runtime.core.errors import ConfigError, DwdError
from runtime.core.exits import run_verb
from runtime.core.notes import Note
from runtime.motors.events import TickResult
from runtime.operator.script import ScriptFailed, read_script, run_lines
from runtime.robot.states import State
from runtime.session.opening import RunOptions, add_run_arguments, open_session, options_from
from runtime.session.session import Session

SCENARIO = "paper_demo.dwd"
WIDTH_TOLERANCE_M = 0.002  # the figure: the width read within 2 mm of the true one
LIFTED_M = 0.02  # an object this far above where the phase found it counts as lifted
#: A contact test flickers for a tick when a finger slides on the object; a slip lets go for
#: good. Let go longer than this, while lifted and grasped, is a slip.
LET_GO_S = 0.05


@dataclass
class Tracking:
    """Squared errors over the CONTROL ticks of one module in one phase (revolute masters)."""

    n: int = 0
    q_qhat: float = 0.0
    qref_q: float = 0.0
    qref_qhat: float = 0.0
    unit: float = 0.0  # each physical joint against its master's (equal-angle) value
    n_unit: int = 0

    def rmse(self, total: float, n: int) -> float:
        return math.sqrt(total / n) if n else float("nan")


@dataclass
class Phase:
    title: str
    kind: str
    obj: str | None
    t0_s: float
    wall0_s: float
    sim_s: float = 0.0
    wall_s: float = 0.0
    ok: bool = True
    reason: str = ""
    figures: dict[str, Any] = field(default_factory=dict)
    tracking: dict[str, Tracking] = field(default_factory=dict)
    start_height: float | None = None
    max_rise_m: float = 0.0
    lifted_ticks: int = 0
    held_lifted_ticks: int = 0
    let_go_since: float | None = None
    longest_let_go_s: float = 0.0

    @classmethod
    def parse(cls, title: str, t0_s: float) -> Phase:
        head, _, rest = title.partition(":")
        words = head.split()
        kind = words[0] if words else "other"
        return cls(rest.strip() or title, kind, words[1] if len(words) > 1 else None, t0_s,
                   time.perf_counter())


class Grader:
    """Follows the script's phases (notes) and the truth (ticks), and grades each phase."""

    def __init__(self) -> None:
        self.phases: list[Phase] = []
        self.session: Session | None = None
        self._truth: Any = None
        self.health = Health()  # residuals and true tensions of every module in CONTROL
        self.robot: int | None = None  # the simulator's as-built seed (None: the exact model)

    @property
    def current(self) -> Phase | None:
        return self.phases[-1] if self.phases else None

    # a NoteSink: called at tick boundaries, on the loop's side
    def __call__(self, note: Note) -> None:
        if note.kind == "phase":
            self._close(note.t_s)
            self._truth = None
            self.phases.append(Phase.parse(note.text.removeprefix("phase: "), note.t_s))
            return
        p = self.current
        if p is None:
            return
        if note.kind == "engaged":
            p.figures.setdefault("engaged_s", {})[note.text.split()[1]] = float(
                note.text.split()[-2])
        elif note.kind == "grasp" and self.session is not None:
            m = self.session.robot.get(note.module)
            if m.body.control.width_open_m is not None:
                p.figures["width_read_mm"] = round(m.control.width_m() * 1000, 2)
        elif note.kind == "fault" and p.ok:
            p.ok, p.reason = False, note.text  # a fault or timeout sent a module to FREE

    # a TickObserver
    def observe(self, t_s: float, result: TickResult) -> None:
        p, s = self.current, self.session
        if p is None or s is None or s.world is None:
            return
        if p.kind not in ("track", "lift"):
            self.health.observe(s, None)
            return
        truth, self._truth = self._truth, s.world.truth()  # lock-step: read after the plant
        self.health.observe(s, self._truth)
        if truth is None:                                  # moved on: pair it a tick later
            return
        if p.kind == "track":
            for m in s.robot.modules:
                if m.state is State.CONTROL and m.stepped and m.name in truth.modules:
                    self._track(p, m, truth.modules[m.name])
        elif p.obj is not None:
            ee = s.robot.ee
            self._lift(p, truth, grasping=ee is not None and ee.grasp is not None)

    def _track(self, p: Phase, m: Any, t: Any) -> None:
        rev = np.array([x.type == "revolute" for x in m.body.masters])
        q_true = np.asarray(t.q_master)[rev]
        q_hat, q_ref = m.control.out.q_hat[rev], m.control.q_ref[rev]
        acc = p.tracking.setdefault(m.name, Tracking())
        acc.n += len(q_true)
        acc.q_qhat += float(np.sum((q_true - q_hat) ** 2))
        acc.qref_q += float(np.sum((q_ref - q_true) ** 2))
        acc.qref_qhat += float(np.sum((q_ref - q_hat) ** 2))
        units = np.asarray(t.joint_as_master)
        masters = np.asarray(t.names.joint_master)
        keep = rev[masters]
        if np.count_nonzero(keep) > np.count_nonzero(rev):  # more joints than masters
            acc.unit += float(np.sum((units[keep] - np.asarray(t.q_master)[masters[keep]]) ** 2))
            acc.n_unit += int(np.count_nonzero(keep))

    def _lift(self, p: Phase, truth: Any, grasping: bool) -> None:
        """Held while lifted: counted only while the gripper is closing on it (not once the
        phase's `open` has let it go, mid-air for the cylinder)."""
        k = truth.objects.index(p.obj)
        height = float(truth.object_pos_m[k][2])
        if p.start_height is None:
            p.start_height = height
        rise = height - p.start_height
        p.max_rise_m = max(p.max_rise_m, rise)
        if rise > LIFTED_M and grasping:
            p.lifted_ticks += 1
            held = bool(truth.held[k])
            p.held_lifted_ticks += held
            t = float(truth.time_s)
            if held:
                p.let_go_since = None
            else:
                p.let_go_since = t if p.let_go_since is None else p.let_go_since
                p.longest_let_go_s = max(p.longest_let_go_s, t - p.let_go_since)

    def _close(self, t_s: float) -> None:
        p = self.current
        if p is None:
            return
        p.sim_s = round(t_s - p.t0_s, 3)
        p.wall_s = round(time.perf_counter() - p.wall0_s, 3)
        for name, acc in p.tracking.items():
            fig = {"rmse_q_vs_qhat_rad": round(acc.rmse(acc.q_qhat, acc.n), 4),
                   "rmse_qref_vs_q_rad": round(acc.rmse(acc.qref_q, acc.n), 4),
                   "rmse_qref_vs_qhat_rad": round(acc.rmse(acc.qref_qhat, acc.n), 4)}
            if acc.n_unit:
                fig["rmse_units_vs_equal_angle_rad"] = round(acc.rmse(acc.unit, acc.n_unit), 4)
            p.figures[name] = fig
        if p.kind == "track" and not p.tracking and p.ok:
            p.ok, p.reason = False, "no CONTROL ticks were graded"
        if p.kind == "close" and p.obj is not None and self.session is not None:
            true_mm = 1000 * self.session.world.object_width(p.obj)
            p.figures["width_true_mm"] = round(true_mm, 2)
            read = p.figures.get("width_read_mm")
            if read is None:
                p.ok, p.reason = False, p.reason or "the closing never stalled"
            elif abs(read - true_mm) > 1000 * WIDTH_TOLERANCE_M:
                p.ok, p.reason = False, p.reason or (
                    f"width read {read:.1f} mm, true {true_mm:.1f} mm")
        if p.kind == "lift" and p.obj is not None:
            p.figures["lifted_mm"] = round(1000 * p.max_rise_m, 1)
            held = p.held_lifted_ticks / p.lifted_ticks if p.lifted_ticks else 0.0
            p.figures["held_while_lifted"] = round(held, 4)
            p.figures["longest_let_go_ms"] = round(1000 * p.longest_let_go_s, 1)
            if p.ok and (not p.lifted_ticks or p.longest_let_go_s > LET_GO_S):
                p.ok, p.reason = False, (f"{p.obj} not lifted" if not p.lifted_ticks else
                                         f"{p.obj} slipped: let go for "
                                         f"{1000 * p.longest_let_go_s:.0f} ms while lifted")

    def finish(self, t_s: float) -> None:
        self._close(t_s)


def _table(grader: Grader, rrd: str | None) -> str:
    rows = [f"{'phase':62s} {'sim s':>7s} {'wall s':>7s}  ok  figures"]
    for p in grader.phases:
        figs = ", ".join(f"{k} {v}" for k, v in _flat(p.figures))
        why = f"  FAILED: {p.reason}" if not p.ok else ""
        rows.append(f"{p.title[:62]:62s} {p.sim_s:7.1f} {p.wall_s:7.1f}  "
                    f"{'yes' if p.ok else 'NO ':3s} {figs}{why}")
    for name, h in grader.health.figures().items():  # what the safety limits are derived from
        rows.append(f"healthy {name}: " + ", ".join(f"{k} {v}" for k, v in _flat(h)))
    if rrd:
        rows += [f"recording: {rrd}", f"open it with: dwd view {rrd}"]
    return "\n".join(rows)


def markdown_table(grader: Grader) -> str:
    """The graded phases as a markdown table: the document the recording keeps."""
    rows = ["# dwd demo: graded phases", "",
            "| phase | sim s | wall s | ok | figures |", "| --- | ---: | ---: | --- | --- |"]
    for p in grader.phases:
        figs = ", ".join(f"{k} {v}" for k, v in _flat(p.figures)) or "–"
        ok = "yes" if p.ok else f"**NO**: {p.reason}"
        row = [p.title, f"{p.sim_s:.1f}", f"{p.wall_s:.1f}", ok, figs]
        rows.append("| " + " | ".join(c.replace("|", "\\|").replace("\n", " ") for c in row)
                    + " |")
    return "\n".join(rows) + "\n"


def _flat(figures: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in figures.items():
        if isinstance(v, dict):
            out += _flat(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out


def run_demo(opts: RunOptions, script: Path, echo: bool = True) -> tuple[int, Grader]:
    grader = Grader()
    lines = read_script(script)
    printer = (lambda n: print(n.line(), flush=True)) if echo else (lambda n: None)
    say = (lambda text: print(text, flush=True)) if echo else (lambda text: None)
    code = 0
    with open_session(opts, [grader, printer]) as s:
        if s.world is None:
            raise DwdError("dwd demo needs the simulator (its grading reads the truth)")
        grader.session = s
        grader.robot = s.world.as_built()
        s.loop.observers.append(grader.observe)
        if opts.bus != "sim":
            s.start_thread()
        try:
            run_lines(s, script, lines, echo=say)
        except ScriptFailed as exc:
            p = grader.current
            if p is not None:
                p.ok, p.reason = False, str(exc)
            s.at_boundary(lambda: s.robot.free_all(s.loop.t_s, s.note, "demo phase failed"))
            code = 1
        grader.finish(s.at_boundary(lambda: s.loop.t_s))
        if s.recording is not None:  # the table, in the recording it grades
            s.recording.document("demo", markdown_table(grader))
    if code == 0 and not all(p.ok for p in grader.phases):
        code = 1
    return code, grader


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="dwd demo", description="The paper's reconfiguration scenario on the simulator: "
        "rigid arm, parallel gripper, three-finger gripper, continuum arm; graded against "
        "the simulator's truth.")
    add_run_arguments(ap)
    ap.set_defaults(bus="sim")
    ap.add_argument("--realtime", action="store_true",
                    help="run at wall-clock speed (sim-realtime) instead of lock-step")
    ap.add_argument("--json", action="store_true", help="print the phases as JSON at the end")
    ap.add_argument("--script", type=Path, help="another scenario file (default: the shipped "
                                                "paper scenario)")
    args = ap.parse_args(argv)
    if args.realtime:
        args.bus = "sim-realtime"
    def body() -> int:
        if args.bus not in ("sim", "sim-realtime"):
            raise ConfigError("runs on the simulator only (--bus sim or --realtime)")
        opts = options_from(args)
        with resources.as_file(resources.files("dwd_lab.scenarios") / SCENARIO) as shipped:
            code, grader = run_demo(opts, args.script or shipped, echo=not args.json)
        rrd = str(opts.record) if opts.record is not None else None
        if args.json:
            robot = "none" if grader.robot is None else grader.robot
            print(json.dumps({"rrd": rrd, "seed": args.seed, "as_built": robot,
                              "health": grader.health.figures(), "phases": [
                {"name": p.title, "kind": p.kind, "ok": p.ok, "sim_s": p.sim_s,
                 "wall_s": p.wall_s, "reason": p.reason, **p.figures}
                for p in grader.phases]}, indent=1))
        else:
            print(_table(grader, rrd))
        return code

    return run_verb("dwd demo", body, robot=True)
