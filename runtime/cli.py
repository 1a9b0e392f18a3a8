"""`dwd`: the operator's command line.

Verbs that need the generator or CasADi (`generate`, `check`, `bench compute`)
run `python -m dwd_codegen …`, and the simulator's own benchmarks run
`python -m dwd_sim …`, in a subprocess, so this process — the robot's
runtime — never imports casadi, dwd_codegen, mujoco or dwd_sim.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from runtime.core.errors import DwdError
from runtime.core.exits import run_verb

GENERATED = Path("generated")


def _tool(package: str, args: list[str]) -> int:
    try:
        return subprocess.call([sys.executable, "-m", package, *args])
    except KeyboardInterrupt:
        return 130


def _codegen(args: list[str]) -> int:
    return _tool("dwd_codegen", args)


def _motor_unit(args: argparse.Namespace) -> list[str]:
    return ["--motor-unit", args.motor_unit] if args.motor_unit else []


def cmd_generate(args: argparse.Namespace) -> int:
    extra = ["--force"] if args.force else []
    return _codegen(["generate", *extra, *_motor_unit(args), "--out", args.out, *args.files])


def cmd_check(args: argparse.Namespace) -> int:
    rates = [f"--rate={r:g}" for r in args.rate or ()]
    return _codegen(["check", *_motor_unit(args), *rates, *args.files])


def cmd_new(args: argparse.Namespace) -> int:
    return _codegen(["new", args.kind, args.name, "--folder", args.folder])


def cmd_migrate(args: argparse.Namespace) -> int:
    extra = ["--dry-run"] if args.dry_run else []
    return _codegen(["migrate", *extra, *_motor_unit(args), *args.files])


def cmd_modules(args: argparse.Namespace) -> int:
    """List generated modules and whether each loads (current, stale, foreign)."""
    from runtime.model.module import CompiledModule

    root = Path(args.out)
    folders = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    if not folders:
        raise DwdError(f"{root}/: no generated modules; run `make generate`")
    bad = 0
    for folder in folders:
        try:
            with CompiledModule.load(folder) as m:
                dims = (
                    f"{m.n_masters} masters, {m.n_wires} wires, {len(m.functions)} functions"
                    if m.functions
                    else "parameters only"
                )
                print(f"{m.name:22s} {m.kind:13s} ok     {dims}")
        except DwdError as exc:
            bad += 1
            print(f"{folder.name:22s} {'':13s} REFUSED {exc}")
    return 2 if bad else 0


def cmd_bench(args: argparse.Namespace) -> int:
    rest = list(args.rest)
    if args.what == "compute":
        return _codegen(["bench", "compute", *rest])
    if args.what == "loop":
        from dwd_lab.bench_loop import main as bench_loop

        return bench_loop(rest)
    if args.what == "tracking":
        from dwd_lab.bench_tracking import main as bench_tracking

        return bench_tracking(rest)
    if args.what == "faults":
        from dwd_lab.bench_faults import main as bench_faults

        return bench_faults(rest)
    if args.what == "identify":
        from dwd_lab.bench_identify import main as bench_identify

        return bench_identify(rest)
    if args.what == "soak":
        from dwd_lab.bench_soak import main as bench_soak

        return bench_soak(rest)
    return _tool("dwd_sim", ["bench", args.what, *rest])  # bus, sim: the simulator's own


def cmd_run(args: argparse.Namespace) -> int:
    from runtime.operator.run import main as run_main

    return run_main(args.rest)


def cmd_demo(args: argparse.Namespace) -> int:
    from dwd_lab.demo import main as demo_main

    return demo_main(args.rest)


def cmd_sim(args: argparse.Namespace) -> int:
    return _tool("dwd_sim", [args.what, *args.rest])


_MOTOR_UNIT_HELP = ("the motor-unit to check modules against (default: motor_unit.yaml "
                    "beside each module)")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="dwd",
        description="Detachable Wire Drive control stack: build modules from YAML, "
        "load them on the robot, benchmark them.",
        epilog="typical use: `dwd check morphologies/my_arm.yaml`, then `make generate` "
        "(= dwd generate), then `dwd modules` to see what the robot can load. "
        "Bad input prints one line and exits with code 2.",
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    g = sub.add_parser("generate", help="validate morphologies/*.yaml and build generated/")
    g.add_argument("files", nargs="*", help="YAML files (default: morphologies/*.yaml)")
    g.add_argument("--out", default=str(GENERATED), help="output folder (default: generated)")
    g.add_argument("--force", action="store_true", help="rebuild even if up to date")
    g.add_argument("--motor-unit", metavar="FILE", help=_MOTOR_UNIT_HELP)
    g.set_defaults(func=cmd_generate)
    c = sub.add_parser("check", help="validate module descriptions without generating")
    c.add_argument("files", nargs="*", help="YAML files (default: morphologies/*.yaml)")
    c.add_argument("--motor-unit", metavar="FILE", help=_MOTOR_UNIT_HELP)
    c.add_argument("--rate", type=float, action="append", metavar="HZ",
                   help="run attach's checks (rest poses, stability) at this control rate "
                        "instead of the default 500 Hz (repeatable)")
    c.set_defaults(func=cmd_check)
    n = sub.add_parser("new", help="write a commented module description to start from")
    n.add_argument("kind", choices=("arm", "end_effector"))
    n.add_argument("name", help="the module's name (the file is FOLDER/NAME.yaml)")
    n.add_argument("--folder", default="morphologies",
                   help="where to write it (default: morphologies)")
    n.set_defaults(func=cmd_new)
    mg = sub.add_parser("migrate", help="rewrite an earlier schema's keys (kp/kd/ki, "
                        "estimator.tol), computing the new values")
    mg.add_argument("files", nargs="*", help="YAML files to rewrite in place")
    mg.add_argument("--motor-unit", metavar="FILE", help="for the rotors' inertia (default: "
                    "motor_unit.yaml beside each file)")
    mg.add_argument("--dry-run", action="store_true", help="report, do not write")
    mg.set_defaults(func=cmd_migrate)
    m = sub.add_parser("modules", help="list generated modules and whether they load")
    m.add_argument("--out", default=str(GENERATED), help="generated folder (default: generated)")
    m.set_defaults(func=cmd_modules)
    b = sub.add_parser(
        "bench",
        help="benchmarks: compute (generated step vs CasADi VM), bus (one CAN tick), "
        "sim (simulator real-time factor), loop (the real-time control loop), tracking (the "
        "paper's 225-target experiment against the simulator's truth), faults (every fault "
        "reaction on the simulator), soak (the demo looped under random faults), identify (what "
        "`identify` recovers of as-built robots)",
    )
    b.add_argument("what", choices=("compute", "bus", "sim", "loop", "tracking", "faults",
                                    "soak", "identify"))
    b.add_argument("rest", nargs=argparse.REMAINDER, help="options of that benchmark (--json, …)")
    b.set_defaults(func=cmd_bench)
    r = sub.add_parser("run", help="the operator's console (or --script FILE): attach, "
                                   "calibrate, control, detach; `dwd run --help` for options",
                       add_help=False)
    r.add_argument("rest", nargs=argparse.REMAINDER)
    r.set_defaults(func=cmd_run)
    d = sub.add_parser("demo", help="the paper's whole reconfiguration scenario on the "
                                    "simulator, graded against its truth", add_help=False)
    d.add_argument("rest", nargs=argparse.REMAINDER)
    d.set_defaults(func=cmd_demo)
    s = sub.add_parser("sim", help="the simulator: characterise (measure its physics as on a "
                                   "test bench), serve (the simulated robot in its own process, "
                                   "as --bus sim starts it)")
    s.add_argument("what", choices=("characterise", "serve"))
    s.add_argument("rest", nargs=argparse.REMAINDER, help="options (--json, --sim-config FILE)")
    s.set_defaults(func=cmd_sim)
    from runtime.operator import replay, viewer

    v = sub.add_parser("view", help="open a recording (.rrd) in the rerun viewer; --web serves "
                                    "it on 127.0.0.1")
    viewer.add_arguments(v)
    v.set_defaults(func=viewer.run)
    r = sub.add_parser("replay", help="decode a CAN trace: per-motor summary, or --record an .rrd")
    replay.add_arguments(r)
    r.set_defaults(func=replay.run)
    return ap


#: verbs with their own argument parser: everything after the verb is theirs
OWN_PARSER = {"run": cmd_run, "demo": cmd_demo}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in OWN_PARSER:
        return OWN_PARSER[argv[0]](argparse.Namespace(command=argv[0], rest=argv[1:]))
    args = parser().parse_args(argv)
    return run_verb(f"dwd {args.command}", lambda: args.func(args))
