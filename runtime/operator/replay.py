"""`dwd replay FILE [--record OUT.rrd]`: what the motors said in a CAN trace.

Reads a trace (`.log` candump, `.blf`, `.asc`, anything python-can's
LogReader reads), decodes every frame with the project's protocol module and
prints a per-motor summary: frames, commands, replies, missing, late and
slow replies, faults, min/max commanded and measured torque, reply latency. With
`--record` it writes the decoded motor signals (/motors/{motor}/…, one row
per tick, on the timeline `trace_time`) and the faults and missing replies
(/log) as an `.rrd` for `dwd view`. This is how a lab debugs a session on
the real robot.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import can

from runtime.core.errors import ConfigError
from runtime.model.module import CompiledModule
from runtime.motors.can_trace import Note, Tick, TraceDecoder
from runtime.motors.config import MotorUnitConfig
from runtime.recording import Recorder
from runtime.recording.signals import MotorBlocks

#: what python-can's LogReader reads (by extension)
READABLE = (".log", ".blf", ".asc", ".csv", ".trc", ".mf4", ".db")


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("file", type=Path, help="CAN trace: .log (candump), .blf, .asc, …")
    ap.add_argument("--record", type=Path, metavar="OUT.rrd",
                    help="write the decoded motor signals as a rerun recording")
    ap.add_argument("--generated", type=Path, default=Path("generated"),
                    help="generated folder with motor_unit/ (CAN ids, host id, models)")
    ap.add_argument("--deadline-ms", type=float, default=1.8,
                    help="a reply slower than this is counted slow (default: the driver's 1.8 ms)")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")


def motor_unit(generated: Path) -> MotorUnitConfig:
    with CompiledModule.load(generated / "motor_unit") as mu:
        if mu.unit is None:
            raise ConfigError(f"{generated / 'motor_unit'}: not a motor-unit module")
        return mu.unit


def messages(path: Path) -> Iterator[can.Message]:
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    suffixes = [x.lower() for x in path.suffixes]
    kind = suffixes[-2] if suffixes[-1:] == [".gz"] and len(suffixes) > 1 else path.suffix.lower()
    if kind not in READABLE:
        raise ConfigError(f"{path}: unknown trace format {kind or '(none)'!r}; use a .log, .blf "
                          "or .asc trace")
    try:
        reader = can.LogReader(str(path))
    except (ValueError, OSError, can.CanError, struct.error) as e:
        raise ConfigError(f"{path}: unreadable trace ({e})") from None
    try:
        yield from reader
    except (ValueError, OSError, can.CanError, struct.error) as e:
        raise ConfigError(f"{path}: unreadable trace ({e})") from None
    finally:
        reader.stop()


def replay(path: Path, config: MotorUnitConfig, deadline_s: float,
           record: Path | None) -> TraceDecoder:
    dec = TraceDecoder(config, deadline_s)
    if record is None:
        for msg in messages(path):
            for _ in dec.feed(msg):
                pass
        return dec
    with Recorder.open(record, recording_name=f"replay of {path.name}", timeline="trace_time",
                       wait_when_behind=True) as rec:
        names = [m.name for m in config.motors]
        blocks = MotorBlocks.open(rec, names)
        rec.layout([], names)
        rec.event(0.0, f"replay of {path.name}")

        def use(item: Tick | Note) -> None:
            if isinstance(item, Note):
                rec.event(item.t_s, item.text, item.level)
                return
            blocks.torque_cmd.set(item.torque_cmd)
            blocks.torque_meas.set(item.torque_meas)
            blocks.angle.set(item.angle)
            blocks.velocity.set(item.velocity)
            blocks.temperature.set(item.temperature)
            rec.end_tick(item.t_s)

        for msg in messages(path):
            for item in dec.feed(msg):
                use(item)
        for item in dec.finish():
            use(item)
    return dec


def print_summary(summary: dict, out: TextIO | None = None) -> None:
    out = out or sys.stdout
    print(f"{summary['frames']} frames over {summary['duration_s']:.3f} s; "
          f"{summary['unknown_frames']} from unknown ids, {summary['malformed_frames']} "
          "malformed", file=out)
    head = (f"{'motor':6s} {'id':>3s} {'frames':>7s} {'cmds':>7s} {'replies':>7s} "
            f"{'missing':>7s} {'late':>5s} {'slow':>5s} {'torque cmd Nm':>17s} "
            f"{'torque meas Nm':>17s} {'latency ms':>13s}  faults")
    print(head, file=out)

    def span(lo: float | None, hi: float | None) -> str:
        return "-" if lo is None else f"{lo:+.3f}..{hi:+.3f}"

    for m in summary["motors"]:
        lat = "-" if m["latency_ms_median"] is None else (
            f"{m['latency_ms_median']:.3f}/{m['latency_ms_max']:.3f}")
        faults = ", ".join(m["faults"]) or "none"
        if m["fault_reports"]:
            faults += f" ({m['fault_reports']} type-21 reports)"
        print(f"{m['motor']:6s} {m['can_id']:3d} {m['frames']:7d} {m['commands']:7d} "
              f"{m['replies']:7d} {m['missing']:7d} {m['late']:5d} {m['slow']:5d} "
              f"{span(m['torque_cmd_min_nm'], m['torque_cmd_max_nm']):>17s} "
              f"{span(m['torque_meas_min_nm'], m['torque_meas_max_nm']):>17s} "
              f"{lat:>13s}  {faults}", file=out)


def run(args: argparse.Namespace) -> int:
    """The `dwd replay` command; bad input raises DwdError (the CLI makes it one line)."""
    if args.deadline_ms <= 0:
        raise ConfigError(f"--deadline-ms {args.deadline_ms}: must be positive")
    config = motor_unit(args.generated)
    dec = replay(args.file, config, args.deadline_ms / 1e3, args.record)
    summary = dec.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary)
        if args.record:
            print(f"wrote {args.record}")
    return 0
