"""`dwd bench soak [--minutes M]`: the demo scenario looped under random faults, for leaks.

One lock-step session on the simulator, recorded, runs the shipped scenario
(`dwd_lab/scenarios/paper_demo.dwd`) over and over for M minutes of simulated
time (with the fault suite's simulator settings, `fault_sim.yaml`: features that
engage within a twelfth of a turn, so a first ATTACH is not longer than the
time between two faults) while `dwd_lab.soak` injects a random fault every few seconds and makes
the robot whole again after each. Measured: the process's resident memory and
open file descriptors at the start, once warm (after the first minute of
simulated time, when every module has been loaded once) and at the end; every
injected fault answered (its modules FREE within 2 s, the largest number of
ticks from its first sign); the recording read back whole (a row for every
tick the session observed, nothing dropped). Exit code 0 only if no fault went
unanswered, nothing was lost and RSS grew by at most 5 % once warm.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

from dwd_lab.fault_readback import read_back
from dwd_lab.fault_suite import fault_sim_config
from dwd_lab.soak import Soak, read_lines
from runtime.core.errors import DwdError
from runtime.session.opening import RunOptions, open_session

SCENARIO = "paper_demo.dwd"
WARM_S = 60.0  # simulated seconds before the warm figures are taken
MAX_RSS_GROWTH = 0.05


def rss_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def open_files() -> int:
    return len(os.listdir("/proc/self/fd"))


def soak(minutes: float, every_s: float, seed: int, generated: Path, rrd: Path,
         progress=None) -> dict:
    with resources.as_file(resources.files("dwd_lab.scenarios") / SCENARIO) as script:
        lines = read_lines(Path(script))
    figures: dict = {"minutes": minutes, "every_s": every_s, "seed": seed}
    start = {"rss_kb": rss_kb(), "open_files": open_files()}
    observed = [0]
    warm: dict = {}
    wall0 = time.perf_counter()
    opts = RunOptions(bus="sim", generated=generated, seed=seed, record=rrd,
                      sim_config=fault_sim_config())
    with open_session(opts, []) as s:
        def count(t_s: float, result: object) -> None:
            observed[0] += 1
            if not warm and t_s >= WARM_S:
                warm.update(rss_kb=rss_kb(), open_files=open_files(), t_s=round(t_s, 1))

        s.loop.observers.append(count)
        opened = {"rss_kb": rss_kb(), "open_files": open_files()}
        run = Soak(s, lines, every_s=every_s, seed=seed).run(minutes, progress)
        end = {"rss_kb": rss_kb(), "open_files": open_files()}
        figures["sim_s"] = round(s.loop.t_s, 1)
        figures["ticks"] = s.loop.ticks
        rec = s.recording.rec if s.recording is not None else None
    closed = {"rss_kb": rss_kb(), "open_files": open_files()}
    figures["wall_s"] = round(time.perf_counter() - wall0, 1)
    stats = rec.stats if rec is not None else None
    back = read_back(rrd)
    figures.update(
        start=start, opened=opened, warm=warm or end, end=end, after_close=closed,
        rss_growth=round((end["rss_kb"] - (warm or end)["rss_kb"]) / (warm or end)["rss_kb"],
                         4),
        injected=run.injected, answered=run.answered, unanswered=run.unanswered,
        void=run.void, ticks_to_free_max=run.ticks_to_free_max, by_fault=run.by_fault,
        passes_finished=run.passes_finished, restarts=run.restarts,
        recoveries=run.recoveries, lines=run.lines,
        recording={"ticks_observed": observed[0], "ticks_read_back": back.ticks,
                   "dropped_ticks": None if stats is None else stats.dropped_ticks,
                   "writer_died": None if stats is None else stats.writer_died,
                   "read_error": back.error, "bytes": rrd.stat().st_size if rrd.exists()
                   else 0})
    r = figures["recording"]
    figures["ok"] = (not run.unanswered and figures["rss_growth"] <= MAX_RSS_GROWTH
                     and r["read_error"] is None and r["ticks_read_back"] == observed[0]
                     and not r["dropped_ticks"] and not r["writer_died"]
                     and closed["open_files"] <= start["open_files"])
    return figures


def report(f: dict) -> str:
    w, e = f["warm"], f["end"]
    r = f["recording"]
    return "\n".join([
        f"soak: {f['sim_s']:.0f} s of lock-step time ({f['ticks']} ticks) in {f['wall_s']:.0f} "
        f"s wall, seed {f['seed']}: {f['passes_finished']} whole passes of the demo, "
        f"{f['lines']} lines, {f['restarts']} restarts from the top, {f['recoveries']} "
        "modules made ready again",
        f"faults: {f['injected']} injected (one every ~{f['every_s']:g} s), {f['answered']} "
        f"answered, {len(f['unanswered'])} unanswered, the slowest FREE "
        f"{f['ticks_to_free_max']} tick(s) after its first sign; by kind: "
        + ", ".join(f"{k} {v}" for k, v in sorted(f["by_fault"].items())),
        f"memory: RSS {f['start']['rss_kb'] / 1024:.1f} MB at start, {w['rss_kb'] / 1024:.1f} "
        f"MB warm (t = {w.get('t_s', '-')} s), {e['rss_kb'] / 1024:.1f} MB at the end: "
        f"{100 * f['rss_growth']:+.2f} % (at most {100 * MAX_RSS_GROWTH:g} %)",
        f"open files: {f['start']['open_files']} at start, {w['open_files']} warm, "
        f"{e['open_files']} at the end, {f['after_close']['open_files']} after closing",
        f"recording: {r['ticks_read_back']} of {r['ticks_observed']} ticks read back, "
        f"{r['dropped_ticks']} dropped, writer {'died' if r['writer_died'] else 'alive'}, "
        f"{r['bytes'] / 1e6:.0f} MB" + (f"; READ ERROR {r['read_error']}" if r["read_error"]
                                        else ""),
        *(f"UNANSWERED: {u}" for u in f["unanswered"]),
        "ok" if f["ok"] else "FAILED"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dwd bench soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0,
                    help="simulated (lock-step) minutes to run (default 10)")
    ap.add_argument("--every", type=float, default=8.0, metavar="S",
                    help="mean simulated seconds between faults (default 8)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--generated", type=Path, default=Path("generated"))
    ap.add_argument("--record", type=Path, metavar="FILE.rrd",
                    help="keep the recording there (default: a temporary file, deleted)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not 0.0 < args.minutes <= 24 * 60 or not args.every > 0.0:
        print("dwd bench soak: --minutes must be in (0, 1440] and --every > 0",
              file=sys.stderr)
        return 2
    progress = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        with tempfile.TemporaryDirectory(prefix="dwd-soak-") as tmp:
            rrd = args.record or Path(tmp) / "soak.rrd"
            f = soak(args.minutes, args.every, args.seed, args.generated, rrd, progress)
    except DwdError as exc:
        print(f"dwd bench soak: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(f, indent=1) if args.json else report(f))
    return 0 if f["ok"] else 1
