"""`dwd bench loop`: the real-time loop with an arm and an end-effector in CONTROL, moving.

For each rate: open `sim-realtime` (the simulated robot, `dwd sim serve`, in
its own process, reached as the `dwd-sim` CAN interface; or `--bus` a real
one, e.g. `socketcan:can0` on the robot), attach, engage and calibrate the first arm and
end-effector of `generated/` through the operator's commands, then measure
`--seconds` of the loop while the arm moves between two poses and the
gripper opens and closes. Figures per rate: achieved rate, overrun ratio, and
the tick's compute time (driver exchange, both control steps, bookkeeping;
median and p99), first without recording, then with the session recorded as `dwd
run` records it (the recorder's cost is the difference). Engagement and
calibration are not timed. A rate the bus cannot carry for the motor-unit's
motors is not run: its row says what the bus carries and why.

Every row also gives the loop thread's CPU time per tick beside the whole
process's (recorder, truth reader and python-can threads included) and the
machine's load average: on a shared machine the wall-clock figures (achieved
rate, overruns) suffer first, the thread's CPU time least.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from runtime.core.errors import ConfigError, DwdError
from runtime.core.notes import Note
from runtime.model.catalog import Catalog
from runtime.operator.commands import execute
from runtime.recording import Recorder
from runtime.session.opening import (
    RunOptions,
    add_as_built_arguments,
    as_built_from,
    check_bus_rate,
    open_session,
)
from runtime.session.recording import SessionRecorder

RATES_HZ = (500.0, 650.0, 800.0, 1000.0)  # 650: about the most one bus carries


def _pick(catalog: Catalog) -> tuple[str, str]:
    kinds: dict[str, list[str]] = {}
    for e in catalog.entries():
        kinds.setdefault(e.kind, []).append(e.name)
    preferred = [n for n in kinds.get("arm", []) if n == "rigid_arm"] + kinds.get("arm", [])
    ees = kinds.get("end_effector", [])
    if not preferred or not ees:
        raise DwdError("dwd bench loop needs a generated arm and end-effector; run "
                       "`make generate`")
    return preferred[0], ees[-1] if "parallel_gripper" not in ees else "parallel_gripper"


def _measure(s: Any, seconds: float, arm: str, ee: str, poses: list) -> dict:
    s.at_boundary(s.loop.reset_figures)
    cpu0 = time.process_time()
    for k in range(max(1, int(seconds))):
        execute(s, "target " + " ".join(f"{v:.5f}" for v in poses[k % 2]))
        execute(s, f"open {ee}" if k % 2 else f"grasp {ee} L1")
        s.advance(1.0)
    f = s.at_boundary(s.loop.figures)
    process_us = (time.process_time() - cpu0) * 1e6 / max(f.ticks, 1)
    return {"achieved_hz": round(f.achieved_hz, 1),
            "overrun_ratio": round(f.overruns / max(f.ticks, 1), 4),
            "tick_us_median": round(f.tick_us_median, 1), "tick_us_p99": round(f.tick_us_p99, 1),
            "tick_us_max": round(f.tick_us_max, 1), "ticks": f.ticks,
            "period_jitter_us": round(f.period_jitter_us, 1),
            "wall_us_median": round(f.wall_us_median, 1),
            "process_cpu_us_per_tick": round(process_us, 1),
            "load_average_1min": round(os.getloadavg()[0], 2)}


def run_rate(rate_hz: float, seconds: float, generated: Path, arm: str, ee: str,
             log: bool, record_dir: Path | None, bus: str = "sim-realtime",
             as_built: int | str | None = None) -> list[dict]:
    """One set-up at `rate_hz`, measured without recording, then (record_dir) with it."""
    opts = RunOptions(bus=bus, rate_hz=rate_hz, generated=generated, as_built=as_built)
    unit = Catalog(generated).motor_unit().unit
    assert unit is not None
    try:
        check_bus_rate(rate_hz, unit)
    except ConfigError as e:
        if log:
            print(f"{rate_hz:6.0f} Hz: not run: {e}", file=sys.stderr, flush=True)
        return [{"rate_hz": rate_hz, "recording": False, "achieved_hz": None,
                 "refused": str(e).removeprefix(f"--rate {rate_hz:g} Hz: ")}]
    runs: list[dict] = []
    freed: list[str] = []  # why a module left CONTROL (or ATTACH) meanwhile: said with the row

    def sink(n: Note) -> None:
        if n.kind in ("state", "fault") and "-> FREE" in n.text and "shut-down" not in n.text:
            freed.append(n.text)
            print(f"{rate_hz:6.0f} Hz: {n.line()}", file=sys.stderr, flush=True)
    try:
        _measure_rate(opts, rate_hz, seconds, arm, ee, record_dir, runs, sink)
    except DwdError as e:  # a module freed mid-run: the finished rows stay, this one says why
        runs.append({"rate_hz": rate_hz, "recording": len(runs) > 0, "achieved_hz": None,
                     "failed": f"{e}" + (f" ({freed[-1]})" if freed else "")})
    if log:
        for r in runs:
            if r["achieved_hz"] is None:
                print(f"{rate_hz:6.0f} Hz: failed: {r['failed']}", file=sys.stderr, flush=True)
                continue
            print(f"{rate_hz:6.0f} Hz{' recorded' if r['recording'] else '         '}: "
                  f"achieved {r['achieved_hz']} Hz, overruns {100 * r['overrun_ratio']:.2f} %, "
                  f"tick {r['tick_us_median']} µs median, {r['tick_us_p99']} µs p99",
                  file=sys.stderr, flush=True)
    return runs


def _measure_rate(opts: RunOptions, rate_hz: float, seconds: float, arm: str, ee: str,
                  record_dir: Path | None, runs: list[dict], sink: Any) -> None:
    with open_session(opts, [sink]) as s:
        s.start_thread()
        for name in (arm, ee):
            for line in (f"attach {name}", f"wait engaged {name} 60", f"calibrate {name}",
                         f"wait settled {name} 20", f"control {name}"):
                execute(s, line)
        a = s.robot.get(arm)
        lo, hi = a.body.q_lo, a.body.q_hi
        poses = [lo + 0.3 * (hi - lo), lo + 0.7 * (hi - lo)]
        runs.append({"rate_hz": rate_hz, "recording": False,
                     **_measure(s, seconds, arm, ee, poses)})
        if record_dir is not None:
            rec = Recorder.open(record_dir / f"bench-loop-{rate_hz:g}hz.rrd",
                                every=opts.record_every)  # as `dwd run` records
            recorder = SessionRecorder(rec, s)
            s.at_boundary(lambda: recorder.attach_to(s))
            try:
                runs.append({"rate_hz": rate_hz, "recording": True,
                             **_measure(s, seconds, arm, ee, poses),
                             "dropped_ticks": rec.stats.dropped_ticks})
            finally:
                s.at_boundary(lambda: (s.loop.observers.remove(recorder.observe),
                                       s.sinks.remove(recorder.note)))
                recorder.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dwd bench loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--seconds", type=float, default=10.0, help="measured seconds per rate")
    ap.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES_HZ),
                    help="comma-separated control rates (default 500,650,800,1000)")
    ap.add_argument("--bus", default="sim-realtime",
                    help="the bus (default sim-realtime; on the robot socketcan:can0)")
    ap.add_argument("--generated", type=Path, default=Path("generated"))
    ap.add_argument("--no-record", action="store_true",
                    help="skip the second measurement with the session recorded")
    add_as_built_arguments(ap)
    args = ap.parse_args(argv)
    try:
        rates = [float(r) for r in args.rates.split(",")]
    except ValueError:
        ap.error(f"--rates {args.rates!r}: give numbers like 500,1000")
    arm, ee = _pick(Catalog(args.generated))
    if not args.json:
        print(f"timing the real-time loop with {arm} + {ee} in CONTROL "
              f"({args.seconds:g} s per rate, after attach and calibration) ...",
              file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="dwd-bench-loop-") as tmp:
        record_dir = None if args.no_record else Path(tmp)
        runs = [run for r in rates for run in run_rate(r, args.seconds, args.generated, arm,
                                                        ee, not args.json, record_dir,
                                                        args.bus, as_built_from(args))]
    failed = any("failed" in r for r in runs)
    if args.json:
        print(json.dumps({"modules": [arm, ee], "runs": runs}, indent=1))
        return 1 if failed else 0
    print(f"{'rate Hz':>8s} {'recorded':>9s} {'achieved':>9s} {'overruns':>9s} "
          f"{'tick µs median':>15s} {'p99':>7s} {'max':>8s}")
    for r in runs:
        if r["achieved_hz"] is None:
            print(f"{r['rate_hz']:8.0f}  " + (f"not run: {r['refused']}" if "refused" in r
                                             else f"failed: {r['failed']}"))
            continue
        print(f"{r['rate_hz']:8.0f} {'yes' if r['recording'] else 'no':>9s} "
              f"{r['achieved_hz']:9.1f} {100 * r['overrun_ratio']:8.2f}% "
              f"{r['tick_us_median']:15.1f} {r['tick_us_p99']:7.1f} {r['tick_us_max']:8.0f}"
              f"   process CPU {r['process_cpu_us_per_tick']:.0f} µs/tick, load "
              f"{r['load_average_1min']:g}")
    return 1 if failed or not all(np.isfinite(r["tick_us_median"]) for r in runs
                                  if r["achieved_hz"]) else 0
