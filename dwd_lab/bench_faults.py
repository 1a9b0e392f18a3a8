"""`dwd bench faults`: every fault scenario on the simulator, one table (or JSON).

Each scenario (`dwd_lab.fault_scenarios`) runs in a fresh lock-step session
with an arm and an end-effector in CONTROL, injects its fault and checks the
answer (`dwd_lab.fault_suite`): the modules it concerns FREE within 3 ticks of
the fault's first sign, zero torque commanded to their motors from the next
tick on (read back from the `--can-log` trace), nothing raised that should
not have, the other module still in CONTROL. Exit code 0 only if every
scenario survived.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from dwd_lab.fault_scenarios import SCENARIOS
from dwd_lab.fault_suite import MAX_TICKS_TO_FREE, Outcome, run_scenario
from runtime.core.errors import ConfigError, DwdError
from runtime.model.catalog import Catalog

PREFERRED = ("rigid_arm", "parallel_gripper")  # the paper's first pair, the quickest set-up


def default_modules(generated: Path) -> tuple[str, str]:
    """An arm and an end-effector from generated/: the paper's first pair where present."""
    entries = Catalog(generated).entries()
    pick = {}
    for kind, preferred in (("arm", PREFERRED[0]), ("end_effector", PREFERRED[1])):
        names = [e.name for e in entries if e.kind == kind and e.status == "ok"]
        if not names:
            raise ConfigError(f"{generated}/: no loadable {kind.replace('_', '-')}; run "
                              "`make generate`")
        pick[kind] = preferred if preferred in names else names[0]
    return pick["arm"], pick["end_effector"]


def table(outcomes: list[Outcome]) -> str:
    rows = [f"{'scenario':18s} {'reaction':14s} {'survived':8s} {'ticks to FREE':>13s} "
            f"{'from injection':>14s} {'frames dropped':>14s}  answer"]
    for o in outcomes:
        t = "-" if o.ticks_to_free is None else str(o.ticks_to_free)
        i = "-" if o.ticks_from_injection is None else str(o.ticks_from_injection)
        said = "; ".join(o.problems) if o.problems else (o.answered[0] if o.answered else "")
        rows.append(f"{o.name:18s} {o.expect:14s} {'yes' if o.survived else 'NO':8s} {t:>13s} "
                    f"{i:>14s} {o.frames_dropped:>14d}  {said[:110]}")
    frees = [o for o in outcomes if o.ticks_to_free is not None]
    worst = max((o.ticks_to_free or 0 for o in frees), default=0)
    rows.append(f"{sum(o.survived for o in outcomes)}/{len(outcomes)} survived; "
                f"{len(frees)} freed, the slowest in {worst} tick(s) of the first sign "
                f"(at most {MAX_TICKS_TO_FREE})")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dwd bench faults", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--only", action="append", metavar="NAME",
                    choices=[s.name for s in SCENARIOS], help="run only this scenario "
                    "(repeatable)")
    ap.add_argument("--arm", help="the arm to fault (default: rigid_arm, else the first)")
    ap.add_argument("--end-effector", help="the end-effector (default: parallel_gripper, ...)")
    ap.add_argument("--generated", type=Path, default=Path("generated"))
    ap.add_argument("--rate", type=float, default=500.0, metavar="HZ")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        arm, ee = default_modules(args.generated)
        arm, ee = args.arm or arm, args.end_effector or ee
        chosen = [s for s in SCENARIOS if not args.only or s.name in args.only]
        outcomes = []
        for sc in chosen:
            t0 = time.perf_counter()
            try:
                o = run_scenario(sc, arm, ee, generated=args.generated, seed=args.seed,
                                 rate_hz=args.rate)
            except DwdError as exc:  # a scenario that could not run is a row that says why
                o = Outcome(sc.name, sc.doc, sc.expect)
                o.fail(f"did not run: {exc}")
            if not args.json:
                print(f"  {sc.name}: {'survived' if o.survived else 'FAILED'} "
                      f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
            outcomes.append(o)
    except DwdError as exc:
        print(f"dwd bench faults: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"arm": arm, "end_effector": ee, "rate_hz": args.rate,
                          "scenarios": [
                              {"name": o.name, "reaction": o.expect, "doc": o.doc,
                               "survived": o.survived, "ticks_to_free": o.ticks_to_free,
                               "ticks_from_injection": o.ticks_from_injection,
                               "frames_dropped": o.frames_dropped, "answers": o.answered,
                               "problems": o.problems, **o.figures}
                              for o in outcomes]}, indent=1))
    else:
        print(f"fault scenarios on {arm} + {ee} at {args.rate:g} Hz (lock-step simulator)")
        print(table(outcomes))
    return 0 if all(o.survived for o in outcomes) else 1
