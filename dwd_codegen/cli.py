"""`python -m dwd_codegen generate|check|bench`: the build step, run by `make generate`.

Problems in descriptions are printed one per line (file: key path: what to do)
with exit code 2; progress is printed per module.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from dwd_codegen.checking import Checked, check_files, shown
from dwd_codegen.errors import CodegenError, Problem, SpecError
from runtime.core.errors import DwdError

DEFAULT_SOURCES = Path("morphologies")
DEFAULT_OUT = Path("generated")


_shown = shown


def _files(paths: list[str]) -> list[Path]:
    if paths:
        return [Path(p) for p in paths]
    files = sorted(DEFAULT_SOURCES.glob("*.yaml"))
    if not files:
        raise SpecError([Problem(str(DEFAULT_SOURCES), "(folder)",
                                 "no *.yaml module descriptions found; run from the project "
                                 "top folder or name the files")])
    return files


def load_all(paths: list[Path], actuation: bool, motor_unit: Path | None = None,
             skipped: list[str] | None = None) -> list:
    """Every description's static checks (no attach checks); SpecError with all problems."""
    checked = check_files(paths, motor_unit, loop=False, actuation=actuation)
    if skipped is not None:
        skipped += checked.skipped
    if checked.problems:
        raise SpecError(checked.problems)
    return checked.specs


_SKIPPED = ("motor-unit cross-checks skipped: no motor_unit.yaml beside it; give "
            "--motor-unit FILE")


def _rates(args: argparse.Namespace) -> list[float] | None:
    if not getattr(args, "rate", None):
        return None
    bad = [r for r in args.rate if not 0 < r <= 10000]
    if bad:
        raise SpecError([Problem("--rate", "(option)", f"{bad[0]:g} Hz is not a control "
                                 "rate; give the loop's rate in Hz, e.g. --rate 500")])
    return args.rate


def _print_problems(checked: Checked) -> None:
    for p in checked.problems:
        print(p, file=sys.stderr)


def cmd_check(args: argparse.Namespace) -> int:
    paths = _files(args.files)
    checked = check_files(paths, args.motor_unit, _rates(args))
    for line in checked.lines:
        print(line)
    bad = set(checked.bad_files)
    for path in paths:
        if _shown(path) in bad:
            continue
        note = f" ({_SKIPPED})" if _shown(path) in checked.skipped else ""
        print(f"{_shown(path)}: ok{note}")
    _print_problems(checked)
    return 2 if checked.problems else 0


def cmd_generate(args: argparse.Namespace) -> int:
    """Build every module that passes the checks; report each one that does not (exit 2)."""
    from dwd_codegen import build as b

    t0 = time.perf_counter()
    paths = _files(args.files)
    generator = b.generator_sha256()
    out = Path(args.out)
    first = check_files(paths, args.motor_unit, loop=False)
    stale = {s.name for s in first.specs if args.force or not b.is_current(
        s, out / s.name, generator)}
    checked = check_files(paths, args.motor_unit, loop=True, loop_for=stale)
    specs = sorted(checked.specs, key=b.spec_kind_order)
    for source in checked.skipped:
        print(f"{source}: note: {_SKIPPED}", file=sys.stderr)
    pending, current = [], 0
    for spec in specs:
        folder = out / spec.name
        if spec.name not in stale:
            print(f"{spec.name}: up to date", flush=True)
            current += 1
            continue
        print(f"{spec.name}: generating C ...", flush=True)
        pending.append(b.prepare(spec, folder, generator, _shown(Path(spec.source))))
    running: list = []
    for p in pending:  # compile two at a time: this is a 2-core machine
        running.append((p, b.compile_start(p)))
        if len(running) >= args.jobs:
            _report(running.pop(0), b)
    while running:
        _report(running.pop(0), b)
    print(f"generated {len(pending)} module(s), {current} up to date, in "
          f"{time.perf_counter() - t0:.1f} s -> {_shown(out)}/", flush=True)
    if checked.problems:
        _print_problems(checked)
        print(f"not generated: {', '.join(checked.bad_files)} (its problems on stderr); "
              "the others were", flush=True)
        return 2
    return 0


def _report(item, b) -> None:
    p, started = item
    gcc_s = b.finish(p, started)
    if p.manifest["library"]:
        print(f"{p.spec.name}: built {p.manifest['library']} (CasADi {p.codegen_s:.1f} s, "
              f"gcc {gcc_s:.1f} s)", flush=True)
    else:
        print(f"{p.spec.name}: wrote manifest ({p.codegen_s:.1f} s)", flush=True)


def cmd_new(args: argparse.Namespace) -> int:
    from dwd_codegen.new_module import write_new

    path = write_new(args.kind, args.name, Path(args.folder))
    beside = "" if (path.parent / "motor_unit.yaml").is_file() else (
        " (no motor_unit.yaml beside it: give --motor-unit FILE to check)")
    print(f"wrote {_shown(path)}{beside}; next: dwd check {_shown(path)}, edit, check again, "
          "then make generate")
    return 0


def cmd_migrate(args: argparse.Namespace) -> int:
    from dwd_codegen.migrate import migrate_file, problems_left

    if not args.files:
        raise SpecError([Problem("dwd migrate", "FILE", "name the descriptions to rewrite")])
    left = []
    for path in map(Path, args.files):
        if not path.is_file():
            raise SpecError([Problem(str(path), "(file)", "no such file")])
        m = migrate_file(path, args.motor_unit)
        if m.text != path.read_text() and not args.dry_run:
            path.write_text(m.text)
        for note in m.notes:
            print(f"{_shown(path)}: {note}")
        if not m.notes:
            print(f"{_shown(path)}: nothing to migrate")
        left += problems_left(Path(_shown(path)), m)
    for p in left:
        print(p, file=sys.stderr)
    return 2 if left else 0


def cmd_bench(args: argparse.Namespace) -> int:
    from dwd_codegen.bench_compute import main as bench_main

    return bench_main(args.rest)


_MOTOR_UNIT_HELP = ("the motor-unit description to check modules against (default: "
                    "motor_unit.yaml beside each module)")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m dwd_codegen",
        description="Build step of dwd: module descriptions (YAML) -> CasADi -> C -> "
                    "generated/<module>/ (shared library + manifest.json).")
    sub = ap.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="validate and build modules that changed")
    g.add_argument("files", nargs="*", help="YAML files (default: morphologies/*.yaml)")
    g.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: generated)")
    g.add_argument("--force", action="store_true", help="rebuild even if up to date")
    g.add_argument("--jobs", type=int, default=2, help="parallel compiler runs (default 2)")
    g.add_argument("--motor-unit", type=Path, help=_MOTOR_UNIT_HELP)
    g.set_defaults(func=cmd_generate)
    c = sub.add_parser("check", help="validate descriptions without generating")
    c.add_argument("files", nargs="*", help="YAML files (default: morphologies/*.yaml)")
    c.add_argument("--motor-unit", type=Path, help=_MOTOR_UNIT_HELP)
    c.add_argument("--rate", type=float, action="append", metavar="HZ",
                   help="check attach's rest poses and stability at this control rate "
                        "instead of the default 500 Hz (repeatable)")
    c.set_defaults(func=cmd_check)
    n = sub.add_parser("new", help="write a commented description that passes check")
    n.add_argument("kind", choices=("arm", "end_effector"))
    n.add_argument("name", help="the module's name (the file is FOLDER/NAME.yaml)")
    n.add_argument("--folder", default=str(DEFAULT_SOURCES),
                   help="where to write it (default: morphologies)")
    n.set_defaults(func=cmd_new)
    mig = sub.add_parser("migrate", help="rewrite keys of an earlier schema (kp/kd/ki, tol)")
    mig.add_argument("files", nargs="*", help="YAML files to rewrite in place")
    mig.add_argument("--motor-unit", type=Path, help="for the rotors' inertia (default: "
                     "motor_unit.yaml beside each file)")
    mig.add_argument("--dry-run", action="store_true", help="report, do not write")
    mig.set_defaults(func=cmd_migrate)
    bench = sub.add_parser("bench", help="benchmarks that need CasADi (compute)")
    bench.add_argument("what", choices=("compute",))
    bench.add_argument("rest", nargs=argparse.REMAINDER)
    bench.set_defaults(func=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except CodegenError as exc:
        for line in exc.lines():
            print(line, file=sys.stderr)
        return 2
    except DwdError as exc:  # a runtime refusal met while benchmarking generated modules
        print(f"python -m dwd_codegen {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
