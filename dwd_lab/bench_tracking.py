"""`dwd bench tracking`: the paper's rigid-arm tracking experiment, on the simulator, at any rate.

Through the runtime the operator uses (attach, engage, calibrate against the
joint limits, control), in lock-step with the simulator's default realism
(or `--sim-config`): the 225 grid targets of the paper (joint 1 and joint 2
ranges each divided into 15 steps, centres of the divisions, row by row,
every other row backwards), each reached along a minimum-jerk move at the
description's `max_speed` and held for `--hold` seconds. The three RMSEs
over the whole run are printed beside the paper's, with the settled error,
the overshoot and the time to settle (`dwd_lab.tracking`). Then the continuum
arm: `--continuum` random targets, q̂ and q_ref against its truth reduced to
the masters. Every arm, rate and variant is an independent process
(`--jobs`). `--rates` is the rate study, `--study model-errors` the
model-error study (`dwd_lab.tracking_study`).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import NoReturn

from dwd_lab.tracking import PAPER
from dwd_lab.tracking_run import CONTINUUM, ESTIMATORS, RIGID, guarded_job
from dwd_lab.tracking_study import model_error_table, rate_table, study_jobs
from dwd_sim.as_built import parse_seeds
from runtime.core.errors import DwdError

PROG = "dwd bench tracking"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # bad input: one line, exit 2
        print(f"{PROG}: {message}", file=sys.stderr)
        raise SystemExit(2)


def _arguments() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--rate", type=float, default=500.0, help="control rate (default 500 Hz)")
    ap.add_argument("--rates", help="several rates, e.g. 50,100,250,500,1000 (the rate study)")
    ap.add_argument("--study", choices=("model-errors",),
                    help="each realism term off in turn, and the estimator's terms (at --rate)")
    ap.add_argument("--seed", type=int, default=0, help="simulator and random-target seed")
    ap.add_argument("--sim-config", type=Path, help="simulator settings (e.g. a realism term "
                                                    "switched off: studies/model_errors/)")
    robot = ap.add_mutually_exclusive_group()
    robot.add_argument("--as-built", metavar="SEEDS",
                       help="the simulated robot(s) as built: a seed, or several (0,1,2 or 0-4: "
                            "a sweep, every seed × rate × arm a job; default: the sim config's)")
    robot.add_argument("--exact-model", action="store_true",
                       help="the simulated robot exactly its description (studies only)")
    ap.add_argument("--estimator", choices=ESTIMATORS, default="declared",
                    help="the estimator's model terms: as the description declares them "
                         "(default), stiff wires, or with wire stretch / radius growth")
    ap.add_argument("--identify", nargs="?", const="yes", default="no",
                    choices=("no", "yes", "both"),
                    help="identify the rigid arm after calibrating (`identify <arm>`: its "
                         "wires' EA, friction and moment arms; docs/identification.md); "
                         "`--identify both`: every job with and without")
    ap.add_argument("--hold", type=float, default=0.5, help="hold time per target (s)")
    ap.add_argument("--steps", type=int, default=15, help="grid steps per joint (paper: 15)")
    ap.add_argument("--continuum", type=int, default=50, help="random continuum-arm targets "
                                                             "(0: skip the continuum arm)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--ray", metavar="ADDRESS",
                    help="run the jobs on a Ray cluster instead (`local`: start one here, "
                         "`auto` or ray://HOST:PORT: an existing one); needs the ray extra "
                         "(`make venv-ray`)")
    ap.add_argument("--plot", type=Path, metavar="DIR", help="write PNG plots there "
                                                              "(needs matplotlib)")
    ap.add_argument("--generated", type=Path, default=Path("generated"))
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = _arguments()
    args = ap.parse_args(argv)
    try:
        rates = [float(x) for x in args.rates.split(",")] if args.rates else [args.rate]
    except ValueError:
        ap.error(f"--rates {args.rates!r}: give numbers like 50,100,500")
    if any(not 1.0 <= r <= 2000.0 for r in rates):
        ap.error("rates must be 1..2000 Hz")
    if args.hold <= 0 or not 1 <= args.steps <= 50 or args.continuum < 0 or args.jobs < 1:
        ap.error("--hold must be > 0 s, --steps 1..50, --continuum ≥ 0, --jobs ≥ 1")
    if args.study and (args.rates or args.sim_config or args.estimator != "declared"):
        ap.error("--study sets the sim config and the estimator itself, at one --rate")
    if args.sim_config is not None and not args.sim_config.is_file():
        ap.error(f"--sim-config {args.sim_config}: no such file")
    robots = _robots(ap, args)
    if args.study and len(robots) > 1:
        ap.error("--study runs one robot; give one --as-built seed")
    base = {"generated": str(args.generated), "seed": args.seed, "steps": args.steps,
            "hold": args.hold, "random": args.continuum, "estimator": args.estimator,
            "sim_config": args.sim_config, "series": args.plot is not None}
    idents = {"no": [False], "yes": [True], "both": [False, True]}[args.identify]
    try:
        if args.study:
            named = study_jobs({**base, "rate": args.rate, "as_built": robots[0]})
        else:
            sweep = len(robots) > 1 or len(idents) > 1
            # identification applies to the rigid arm (the continuum arm calibrates by gravity:
            # `identify` refuses it), so the continuum arm runs once per robot and rate
            named = [(_name(r, robot, sweep, ident), {**base, "rate": r, "arm": arm,
                                                      "as_built": robot, "identify": ident})
                     for robot in robots for r in rates for ident in idents
                     for arm in (RIGID, CONTINUUM)
                     if arm == RIGID or (args.continuum and not ident)]
        if not args.json:
            print(f"{PROG}: {len(named)} run(s) in {min(args.jobs, len(named))} process(es) "
                  "...", file=sys.stderr, flush=True)
        jobs = [job for _, job in named]
        if args.ray:
            from dwd_lab.tracking_ray import run_on_ray

            results = run_on_ray(jobs, args.ray, guarded_job, _done)
        else:
            results = _run_all(jobs, args.jobs, guarded_job)
    except DwdError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    named_runs = [(name, run) for (name, _), run in zip(named, results, strict=True)]
    return _report(args, named_runs)


def _robots(ap: argparse.ArgumentParser, args: argparse.Namespace) -> list[int | str | None]:
    """The simulated robots asked for: seeds, "none" (the exact model) or [None] (the config's)."""
    if args.exact_model:
        return ["none"]
    if args.as_built is None:
        return [None]
    try:
        seeds = parse_seeds(args.as_built)
    except ValueError:
        ap.error(f"--as-built {args.as_built!r}: give seeds like 0, 0,1,2 or 0-4")
    if not seeds or any(not 0 <= x < 2 ** 32 for x in seeds) or len(seeds) > 1000:
        ap.error(f"--as-built {args.as_built!r}: 1-1000 seeds in 0..2^32-1")
    return seeds


def _name(rate: float, robot: int | str | None, sweep: bool, identified: bool) -> str:
    if not sweep:
        return str(rate)
    return f"{rate:g} Hz, robot {robot}" + (", identified" if identified else "")


def _run_all(jobs: list[dict], n: int, work: Callable[[dict], dict]) -> list[dict]:
    """Every job, in `n` processes; each finished one reported on stderr (the study is long)."""
    if len(jobs) == 1 or n <= 1:
        return [_done(work(j), k, len(jobs)) for k, j in enumerate(jobs)]
    ctx = multiprocessing.get_context("spawn")
    order = sorted(range(len(jobs)), key=lambda k: jobs[k]["arm"] != CONTINUUM)  # long first
    done: dict[int, dict] = {}
    with ProcessPoolExecutor(min(n, len(jobs)), mp_context=ctx) as pool:
        futures = {pool.submit(work, jobs[k]): k for k in order}
        for future in as_completed(futures):
            k = futures[future]
            try:
                run = future.result()
            except Exception as exc:  # a worker that died: its row says so, with the traceback
                traceback.print_exception(exc, file=sys.stderr)
                run = {"module": jobs[k]["arm"], "rate_hz": jobs[k]["rate"],
                       "failed": f"the job's process failed: {type(exc).__name__}: {exc}"}
            done[k] = _done(run, len(done), len(jobs))
    return [done[k] for k in range(len(jobs))]


def _done(run: dict, k: int, n: int) -> dict:
    what = run.get("failed") or (f"{run['wall_s']:g} s wall" if "wall_s" in run else "done")
    print(f"{PROG}: [{k + 1}/{n}] {run['module']} at {run.get('rate_hz', '?')} Hz: {what}",
          file=sys.stderr, flush=True)
    return run


def _merged(named_runs: list[tuple[str, dict]]) -> list[tuple[str, dict]]:
    """Per name, the rigid arm's run with the continuum arm's nested and the paper's table."""
    out: dict[str, dict] = {}
    for name, run in named_runs:
        slot = out.setdefault(name, {})
        if run["module"] == RIGID:
            slot.update({**run, "paper": dict(PAPER)})
        else:
            slot["continuum"] = run
    return list(out.items())


def _report(args: argparse.Namespace, named_runs: list[tuple[str, dict]]) -> int:
    merged = _merged(named_runs)
    runs = [run for _, run in merged]
    if args.plot is not None:
        from dwd_lab.tracking_plots import write_plots

        for path in write_plots(runs, args.plot, study=merged if args.study else None):
            print(f"wrote {path}", file=sys.stderr)
    for run in runs:
        run.pop("series", None)
    if args.json:
        if args.study:
            doc: dict = {"study": args.study, "rate_hz": args.rate,
                         "runs": [{"variant": name, **run} for name, run in merged]}
            print(json.dumps(doc, indent=1))
            return _failed(named_runs)
        else:
            doc = runs[0] if len(runs) == 1 and not args.rates else {"runs": runs}
        print(json.dumps(doc, indent=1))
        return _failed(named_runs)
    if args.study:
        print(f"\nmodel-error study at {args.rate:g} Hz (RMSE and settled error in rad; "
              "each row one realism term off, or the estimator changed):")
        print("\n".join(model_error_table(named_runs)))
        return _failed(named_runs)
    for run in runs:
        _print(run)
    finished = [run for run in runs if "rmse" in run]
    if len(runs) > 1 and finished:
        print(f"\nrate study (rigid arm, {finished[0]['targets']} grid targets; continuum arm, "
              f"{args.continuum} random targets):")
        print("\n".join(rate_table(finished)))
    return _failed(named_runs)


def _failed(named_runs: list[tuple[str, dict]]) -> int:
    """Exit 1 when a job failed, each named on stderr (the finished ones are printed)."""
    bad = [(name, run) for name, run in named_runs if "failed" in run]
    for name, run in bad:
        print(f"{PROG}: {name}, {run['module']}: {run['failed']}", file=sys.stderr)
    return 1 if bad else 0


def _print(run: dict) -> None:
    if "failed" in run:
        print(f"\n{run['module']} at {run.get('rate_hz', '?'):g} Hz: FAILED: {run['failed']}")
    c = run.get("continuum")
    if c and "failed" in c:
        print(f"\n{c['module']} at {c.get('rate_hz', '?'):g} Hz: FAILED: {c['failed']}")
    if "rmse" not in run:  # failed, or the continuum arm alone (a study variant)
        return
    r, p = run["rmse"], run["paper"]
    mv = run["move"]
    print(f"\nrigid_arm at {run['rate_hz']:g} Hz (bandwidth {run['bandwidth_hz'][0]:g} Hz, "
          f"motor Kd {run['motor_kd_nm_s_rad']:g} N m s/rad), {run['targets']} targets: "
          f"{run['order']}")
    print(f"  each target: a {mv['profile']}, {mv['duration_s']['min']:g}-"
          f"{mv['duration_s']['max']:g} s (mean {mv['duration_s']['mean']:g} s), then held "
          f"{run['hold_s']:g} s; {run['sim_s']:g} s simulated, {run['wall_s']:g} s wall")
    if run.get("identified"):
        print("  " + run["identified"].replace("\n", "\n  "))
    pm = run.get("paper_measure")
    if pm:
        print("  the paper's measure: the target against q and q̂ in the control state, RMSE "
              "over the targets [rad]")
        print(f"  {'':14s} {'after hold':>10s} {'over hold':>10s} {'(max)':>8s} {'paper':>8s}")
        for key, label, paper in (("target_vs_q", "target vs q", "qref_vs_q"),
                                  ("target_vs_qhat", "target vs q̂", "qref_vs_qhat"),
                                  ("q_vs_qhat", "q vs q̂", "q_vs_qhat")):
            a, o = pm["after_hold"], pm["over_hold"]
            print(f"  {label:14s} {a[key]:10.4f} {o[key]:10.4f} {o[key + '_max']:8.4f} "
                  f"{p[paper]:8.3f}")
    print("  path following over the whole run, moves included (ours), RMSE [rad]:")
    for key, label in (("q_vs_qhat", "q vs q̂"), ("qref_vs_qhat", "q_ref vs q̂"),
                       ("qref_vs_q", "q_ref vs q")):
        print(f"  {label:14s} {r[key]:8.4f}")
    res = run.get("residual_mm")
    if res:
        print(f"  estimator residual in CONTROL: median {res['median']} p99 {res['p99']} max "
              f"{res['max']} mm (the safety limit's healthy share; robot {run.get('as_built')})")
    s, o = run["settled"], run["overshoot"]["rad"]
    e, t = s["error_rad"], s["time_s"]
    print(f"  settled error (last {s['tail_of_hold']:.0%} of each hold) mean {e['mean']} "
          f"median {e['median']} max {e['max']} rad")
    print(f"  overshoot past the goal: mean {o['mean']} median {o['median']} max {o['max']} rad")
    print(f"  time to settle within {s['band_rad']:g} rad after the move: median {t['median']}"
          f" max {t['max']} s ({s['never']} of {run['targets']} never within the hold)")
    if c and "failed" not in c:
        print(f"  continuum arm, {c['order']}: RMSE q vs q̂ {c['rmse']['q_vs_qhat']}, q_ref vs "
              f"q̂ {c['rmse']['qref_vs_qhat']}, q_ref vs q {c['rmse']['qref_vs_q']} rad (bending "
              f"masters), extension |q − q̂| ≤ {c.get('prismatic_error_mm_max')} mm; "
              f"{c['wall_s']:g} s wall")
        u = c.get("units")
        if u:
            print(f"  continuum arm against its units' truth: each unit vs q̂ {u['units_vs_qhat']}"
                  f" rad, each unit vs its master's true mean (the equal-angle assumption) "
                  f"{u['units_vs_equal_angle']} rad")
