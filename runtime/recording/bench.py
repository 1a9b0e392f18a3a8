"""What recording costs the control thread: `bench_recorder()`, `python -m runtime.recording.bench`.

A paced loop (default 1 kHz for 3 s) records `scalars` columns in blocks of
`per_block` (as a loop records q̂, tensions or motor torques from one array
each: half the blocks filled through `row`, half copied from a `source`),
plus an event every second and a 3D drawing at 30 Hz. Timed per tick:
filling every block's row and `end_tick` — everything the loop adds for the
recording. Both transports run in the same call, one after the other, so
their figures are side by side: `shm` (block slots in shared memory, the
default) and `pipe` (the block's bytes through the command pipe). Each run
also counts dropped ticks (the target is none) and the writer's CPU time.

`baseline_realtime` is the same paced loop making the same assignments into
plain arrays without a recorder: the part of the figures that is this
machine's cost of any work right after a sleep.

Two clocks, as the loop has: `realtime` sleeps to each 1 ms period (on this
kind of machine any work right after a sleep runs 2-4× slower than in a hot
loop, recording or not), `lockstep` runs the same ticks back to back (with
`wait_when_behind`, as a lock-step loop records).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from runtime.recording.recorder import TRANSPORTS, Recorder


def _writer_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a live process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _run(path: Path, transport: str, scalars: int, per_block: int, rate_hz: float,
         seconds: float, paced: bool) -> dict[str, float | None]:
    n_blocks = -(-scalars // per_block)
    sizes = [min(per_block, scalars - i * per_block) for i in range(n_blocks)]
    sources = [np.linspace(0.0, 1.0, n) for n in sizes]
    ticks = round(rate_hz * seconds)
    period = 1.0 / rate_hz
    costs = np.empty(ticks)
    handoff = np.zeros(ticks, dtype=bool)
    points = np.zeros((3, 20))
    strips = (("links", tuple(range(8))), ("w_a", tuple(range(8, 20))))
    with Recorder.open(path, transport=transport, recording_name=f"bench {transport}",
                       wait_when_behind=not paced) as rec:
        half = len(sizes) // 2  # half filled by the loop through `row`, half from a source
        filled = [rec.scalars(f"bench/b{i}", [f"s{j}" for j in range(n)])
                  for i, n in enumerate(sizes[:half])]
        for i, (n, src) in enumerate(zip(sizes[half:], sources[half:], strict=True)):
            rec.scalars(f"bench/b{half + i}", [f"s{j}" for j in range(n)], source=src)
        pairs = [(b.row, src) for b, src in zip(filled, sources, strict=False)]
        cpu0 = _writer_cpu_s(rec.writer_pid)
        clock = time.perf_counter
        next_t = clock()
        for k in range(ticks):
            t_s = k * period
            for src in sources:  # the loop's own work: new values each tick (not timed)
                src += 1e-3
            if k % 33 == 0:
                rec.points3d(t_s, "/world/bench/estimate", points, strips)
            if k % 1000 == 0:
                rec.event(t_s, f"tick {k}")
            blocks_before = rec.stats.blocks
            t0 = clock()
            for row, src in pairs:
                row[...] = src
            rec.end_tick(t_s)
            costs[k] = clock() - t0
            handoff[k] = rec.stats.blocks != blocks_before
            next_t += period
            wait = next_t - clock()
            if paced and wait > 0:
                time.sleep(wait)
        cpu1 = _writer_cpu_s(rec.writer_pid)
    stats = rec.stats
    us = costs * 1e6
    key = f"{transport}_{'realtime' if paced else 'lockstep'}"
    out = {
        f"{key}_tick_us_median": round(float(np.median(us)), 2),
        f"{key}_tick_us_p99": round(float(np.percentile(us, 99)), 2),
        f"{key}_tick_us_max": round(float(us.max()), 1),
        f"{key}_handoff_tick_us_median": round(float(np.median(us[handoff])), 1)
        if handoff.any() else None,
        f"{key}_dropped_ticks": stats.dropped_ticks,
        f"{key}_blocks": stats.blocks,
    }
    if paced:
        out[f"{key}_writer_cpu_ms_per_block"] = round((cpu1 - cpu0) * 1e3 / max(stats.blocks, 1),
                                                      2)
    return out


def _baseline(scalars: int, per_block: int, rate_hz: float, seconds: float) -> dict[str, float]:
    """The same paced loop and assignments into plain arrays, no recorder: what sleeping costs."""
    n_blocks = -(-scalars // per_block)
    sizes = [min(per_block, scalars - i * per_block) for i in range(n_blocks)]
    pairs = [(np.zeros(n), np.linspace(0.0, 1.0, n)) for n in sizes]
    ticks, period, clock = round(rate_hz * seconds), 1.0 / rate_hz, time.perf_counter
    costs = np.empty(ticks)
    next_t = clock()
    for k in range(ticks):
        t0 = clock()
        for row, src in pairs:
            row[...] = src
        costs[k] = clock() - t0
        next_t += period
        wait = next_t - clock()
        if wait > 0:
            time.sleep(wait)
    return {"baseline_realtime_tick_us_median": round(float(np.median(costs * 1e6)), 2)}


SCALAR_META = {"rerun:kind": "data", "rerun:archetype": "rerun.archetypes.Scalars",
               "rerun:component": "Scalars:scalars",
               "rerun:component_type": "rerun.components.Scalar"}


def bench_writer_apis(entities: int = 100, rows: int = 100, blocks: int = 50
                      ) -> dict[str, float]:
    """CPU ms per block for one record batch of every entity and for per-entity send_columns
    (the writer's way, once per second of the timeline)."""
    import pyarrow as pa
    import rerun as rr

    rng = np.random.default_rng(0)
    out = {}
    with tempfile.TemporaryDirectory(prefix="dwd-bench-writer-") as tmp:
        for way in ("record_batch", "send_columns"):
            rec = rr.RecordingStream("dwd-bench", recording_id=f"bench-{way}")
            rec.save(Path(tmp) / f"{way}.rrd")
            paths = [f"/bench/e{e}" for e in range(entities)]
            fields = [pa.field("t", pa.duration("ns"),
                               metadata={"rerun:kind": "index", "rerun:index_name": "t"})]
            fields += [pa.field(f"c{e}", pa.float64(), metadata={**SCALAR_META,
                                                                 "rerun:entity_path": p})
                       for e, p in enumerate(paths)]
            schema = pa.schema(fields)
            cpu0 = time.process_time()
            for b in range(blocks):
                t = (np.arange(rows) + b * rows) * 1e-3
                data = rng.random((entities, rows))
                if way == "record_batch":
                    ns = np.round(t * 1e9).astype(np.int64).view("timedelta64[ns]")
                    arrays = [pa.array(ns, pa.duration("ns")), *(pa.array(c) for c in data)]
                    rec.send_record_batch(pa.RecordBatch.from_arrays(arrays, schema=schema))
                else:
                    index = [rr.TimeColumn("t", duration=t)]
                    for path, c in zip(paths, data, strict=True):
                        rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(
                            scalars=c))
                rec.flush()
            out[f"writer_{way}_cpu_ms_per_block"] = round(
                (time.process_time() - cpu0) * 1e3 / blocks, 2)
            rec.disconnect()
    return out


def bench_recorder(scalars: int = 100, per_block: int = 5, rate_hz: float = 1000.0,
                   seconds: float = 3.0, transports: tuple[str, ...] = TRANSPORTS
                   ) -> dict[str, float | None]:
    """Per-tick recording cost (µs) and drops for each transport, measured in one run."""
    figures: dict[str, float | None] = {"scalars": scalars, "per_block": per_block,
                                 "rate_hz": rate_hz, "ticks": round(rate_hz * seconds)}
    figures.update(_baseline(scalars, per_block, rate_hz, seconds))
    with tempfile.TemporaryDirectory(prefix="dwd-bench-rec-") as tmp:
        for paced in (True, False):
            for transport in transports:
                name = f"{transport}-{'realtime' if paced else 'lockstep'}.rrd"
                figures.update(_run(Path(tmp) / name, transport, scalars, per_block, rate_hz,
                                    seconds, paced))
    return figures


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runtime.recording.bench",
                                 description="what recording costs the control thread per tick")
    ap.add_argument("--scalars", type=int, default=100)
    ap.add_argument("--per-block", type=int, default=5, help="columns filled by one assignment")
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--writer-apis", action="store_true",
                    help="also time the writer's record batches against send_columns")
    args = ap.parse_args(argv)
    if args.scalars < 1 or args.per_block < 1 or args.rate_hz <= 0 or args.seconds <= 0:
        print("python -m runtime.recording.bench: --scalars, --per-block, --rate-hz and "
              "--seconds must be positive", file=sys.stderr)
        return 2
    figures = bench_recorder(args.scalars, args.per_block, args.rate_hz, args.seconds)
    if args.writer_apis:
        figures.update(bench_writer_apis(args.scalars))
    if args.json:
        print(json.dumps(figures))
    else:
        for k, v in figures.items():
            print(f"{k:32s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
