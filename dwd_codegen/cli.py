"""`python -m dwd_codegen generate|check|bench`: the build step, run by `make generate`.

Problems in descriptions are printed one per line (file: key path: what to do)
with exit code 2; progress is printed per module.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from dwd_codegen.errors import CodegenError, Problem, SpecError
from runtime.core.errors import DwdError

DEFAULT_SOURCES = Path("morphologies")
DEFAULT_OUT = Path("generated")


def _shown(path: Path) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(path) if rel.startswith("..") else rel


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
    """Load every file, cross-check modules against the motor-unit; raise with all problems.

    The motor-unit is `motor_unit` if given, else the one among `paths` or the
    `motor_unit.yaml` in a module's own folder; modules with none are appended
    to `skipped` (their motor-unit cross-checks did not run).
    """
    from dwd_codegen import spec as spec_mod
    from dwd_codegen.checks import check_against_motor_unit

    specs, problems = [], []
    extra = [motor_unit] if motor_unit and motor_unit.resolve() not in {
        p.resolve() for p in paths} else []
    for path in [*paths, *extra]:
        try:
            specs.append(spec_mod.load(_shown(path)))
        except SpecError as exc:
            problems += exc.problems
    explicit = None
    if motor_unit:
        explicit = next((s for s in specs if s.source == _shown(motor_unit)), None)
        if isinstance(explicit, spec_mod.MotorUnitSpec):
            specs = [s for s in specs if s is not explicit]
        elif explicit is not None:
            problems.append(Problem(_shown(motor_unit), "kind", "--motor-unit needs a "
                                    f"motor_unit description, this is kind {explicit.kind}",
                                    explicit.line_of("kind")))
    problems += _same_names(specs)
    units = _units_by_folder(specs, problems)
    for s in specs:
        if not isinstance(s, spec_mod.ModuleSpec):
            continue
        mu = explicit or units.get(Path(s.source).resolve().parent)
        if isinstance(mu, spec_mod.MotorUnitSpec):
            problems += check_against_motor_unit(s, mu)
        elif mu is None and skipped is not None and not motor_unit:
            skipped.append(s.source)
        if actuation:
            from dwd_codegen.actuation import check_actuation
            from dwd_codegen.calibration_check import check_calibration
            from dwd_codegen.model import build

            problems += check_actuation(s, build(s))
            problems += check_calibration(s, build(s), mu)
    if problems:
        raise SpecError(problems)
    return specs


def _same_names(specs: list) -> list[Problem]:
    """Two descriptions of one name would build into the same generated/<name>/."""
    first: dict[str, object] = {}
    problems = []
    for s in specs:
        if s.name in first:
            problems.append(Problem(s.source, "name", f"module '{s.name}' is also described by "
                                    f"{first[s.name].source}; each description needs its own "
                                    f"name (it names generated/{s.name}/)", s.line_of("name")))
        else:
            first[s.name] = s
    return problems


def _units_by_folder(specs: list, problems: list[Problem]) -> dict:
    """folder → its motor-unit (from `specs`, else its motor_unit.yaml; False: unreadable)."""
    from dwd_codegen import spec as spec_mod

    units: dict = {}
    for s in specs:
        if isinstance(s, spec_mod.MotorUnitSpec):
            folder = Path(s.source).resolve().parent
            if folder in units:
                problems.append(Problem(s.source, "kind", "a second motor-unit in this folder "
                                        f"(also {units[folder].source}); keep one, or check "
                                        "modules with --motor-unit FILE", s.line_of("kind")))
            else:
                units[folder] = s
    for s in specs:
        folder = Path(s.source).resolve().parent
        beside = folder / "motor_unit.yaml"
        if folder in units or not beside.is_file():
            continue
        if any(Path(t.source).resolve() == beside.resolve() for t in specs):
            continue  # that file is a body module; reported by its own checks
        try:
            units[folder] = spec_mod.load(_shown(beside))
        except SpecError as exc:
            units[folder] = False
            if not any(p.file == _shown(beside) for p in problems):
                problems += exc.problems
    return units


_SKIPPED = ("motor-unit cross-checks skipped: no motor_unit.yaml beside it; give "
            "--motor-unit FILE")


def cmd_check(args: argparse.Namespace) -> int:
    paths = _files(args.files)
    skipped: list[str] = []
    specs = load_all(paths, actuation=True, motor_unit=args.motor_unit, skipped=skipped)
    if args.rate:
        from dwd_codegen.rate_check import check_rates

        bad = [r for r in args.rate if not 0 < r <= 10000]
        if bad:
            raise SpecError([Problem("--rate", "(option)", f"{bad[0]:g} Hz is not a control "
                                     "rate; give the loop's rate in Hz, e.g. --rate 500")])
        lines, problems = check_rates(specs, args.rate)
        if problems:
            raise SpecError(problems)
        for line in lines:
            print(line)
    for path in paths:
        note = f" ({_SKIPPED})" if _shown(path) in skipped else ""
        print(f"{_shown(path)}: ok{note}")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from dwd_codegen import build as b

    t0 = time.perf_counter()
    skipped: list[str] = []
    specs = sorted(load_all(_files(args.files), actuation=True, motor_unit=args.motor_unit,
                            skipped=skipped), key=b.spec_kind_order)
    for source in skipped:
        print(f"{source}: note: {_SKIPPED}", file=sys.stderr)
    generator = b.generator_sha256()
    out = Path(args.out)
    pending, current = [], 0
    for spec in specs:
        folder = out / spec.name
        if not args.force and b.is_current(spec, folder, generator):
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
    return 0


def _report(item, b) -> None:
    p, started = item
    gcc_s = b.finish(p, started)
    if p.manifest["library"]:
        print(f"{p.spec.name}: built {p.manifest['library']} (CasADi {p.codegen_s:.1f} s, "
              f"gcc {gcc_s:.1f} s)", flush=True)
    else:
        print(f"{p.spec.name}: wrote manifest ({p.codegen_s:.1f} s)", flush=True)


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
                   help="also refuse modules whose gains are unstable at this control rate "
                        "(repeatable); needs the motor-unit file among the files")
    c.set_defaults(func=cmd_check)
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
