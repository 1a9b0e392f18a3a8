"""`dwd run`: open the bus, start the motor-unit, and run the operator's console or a script.

Everything that holds a resource is closed in reverse order whatever happens:
on `quit`, Ctrl-C, SIGTERM, a refused script line or an exception in the
loop, every module goes FREE, every motor gets zero torque and then stop, and
the CAN log is closed whole. Exit codes: 0 quit or a finished script, 2 a
refused or malformed script line (or bad arguments), 130 Ctrl-C, 143 SIGTERM,
1 the control loop failed.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from runtime.control.stability import DEFAULT_RATE_HZ
from runtime.core.errors import ConfigError, DwdError
from runtime.core.notes import Note, NoteSink
from runtime.model.catalog import Catalog
from runtime.motors.bus import open_bus
from runtime.motors.driver import MotorUnitDriver
from runtime.recording import Recorder, timestamped_path
from runtime.robot.attached import Settings
from runtime.robot.robot import Robot
from runtime.session.loop import ControlLoop
from runtime.session.recording import SessionRecorder
from runtime.session.session import Session

SIM_BUSES = ("sim", "sim-realtime")


class Terminated(Exception):
    """The process was asked to stop (SIGTERM)."""


@dataclass(frozen=True)
class RunOptions:
    bus: str = "sim-realtime"
    rate_hz: float = DEFAULT_RATE_HZ
    can_log: Path | None = None
    sim_config: Path | None = None
    generated: Path = Path("generated")
    seed: int = 0
    record: Path | None = None  # the session's .rrd (None: not recorded)


def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--bus", default="sim-realtime", metavar="BUS",
                    help="sim (simulator, lock-step clock), sim-realtime (simulator at "
                         "wall-clock speed; the default when no hardware is named), "
                         "virtual:CHANNEL, or a python-can INTERFACE:CHANNEL for the robot "
                         "(socketcan:can0, pcan:PCAN_USBBUS1, slcan:/dev/ttyACM0)")
    ap.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                    help=f"control rate (default {DEFAULT_RATE_HZ:g} Hz; one 1 Mbit/s bus "
                         "carries at most about 780-950 four-motor ticks per second)")
    ap.add_argument("--can-log", type=Path, metavar="FILE",
                    help="write every CAN frame (.log candump, .blf, .asc)")
    ap.add_argument("--sim-config", type=Path, metavar="FILE",
                    help="simulator settings overriding dwd_sim/default_sim.yaml key by key")
    ap.add_argument("--seed", type=int, default=0, help="simulator seed (lock-step runs are "
                                                        "deterministic for a seed)")
    ap.add_argument("--generated", type=Path, default=Path("generated"),
                    help="generated modules folder (default: generated)")
    rec = ap.add_mutually_exclusive_group()
    rec.add_argument("--record", type=Path, metavar="FILE.rrd",
                     help="record the session there (default: a new logs/session-<time>.rrd)")
    rec.add_argument("--no-record", action="store_true", help="do not record the session")


def options_from(args: argparse.Namespace) -> RunOptions:
    if not 1.0 <= args.rate <= 2000.0:
        raise ConfigError(f"--rate {args.rate:g}: use 1..2000 Hz (500 is the default)")
    sim = args.bus in SIM_BUSES
    if args.sim_config is not None and not sim:
        raise ConfigError(f"--sim-config is for the simulator; --bus {args.bus} is hardware")
    if args.sim_config is not None and not args.sim_config.is_file():
        raise ConfigError(f"--sim-config {args.sim_config}: no such file")
    record = None if args.no_record else (args.record or timestamped_path("logs"))
    return RunOptions(args.bus, float(args.rate), args.can_log, args.sim_config,
                      args.generated, args.seed, record)


@contextlib.contextmanager
def open_session(opts: RunOptions, sinks: list[NoteSink],
                 settings: Settings | None = None) -> Iterator[Session]:
    """Recorder → bus → driver → robot → loop → session; closed in reverse, whatever happens.

    The recorder's writer process starts first: it takes a second or two, and once the
    motors are enabled the loop must follow at once — a host silent for longer than the
    motors' canTimeout finds them dropped to reset mode.
    """
    catalog = Catalog(opts.generated)
    unit_module = catalog.motor_unit()
    unit = unit_module.unit
    assert unit is not None
    period = 1.0 / opts.rate_hz
    sim = opts.bus in SIM_BUSES
    extra = {}
    if sim:
        extra = {"plant": "mujoco", "generated": str(opts.generated), "tick_s": period,
                 "seed": opts.seed, "motor_ids": tuple(m.can_id for m in unit.motors),
                 "host_id": unit.host_id}
        if opts.sim_config is not None:
            extra["sim_config"] = str(opts.sim_config)
    with contextlib.ExitStack() as stack:
        rec = _open_recorder(opts)
        if rec is not None:
            stack.callback(rec.close)
        bus = open_bus(opts.bus, can_log=opts.can_log, **extra)
        stack.callback(bus.shutdown)
        # the unit's own deadline, but never most of a period: a tick that waits longer
        # than that for a silent motor would hold up every other module
        driver = MotorUnitDriver(bus, unit, reply_deadline_s=min(unit.reply_deadline_s,
                                                                 0.8 * period))
        driver.start()
        stack.callback(driver.close)
        robot = Robot(unit, period, settings)
        loop = ControlLoop(driver, robot, opts.rate_hz, realtime=opts.bus != "sim",
                           notes=lambda n: None)
        session = Session(bus, driver, robot, loop, catalog, sinks, opts.seed)
        if rec is not None:
            recorder = SessionRecorder(rec, session, truth_every=1 if opts.bus == "sim" else max(
                1, round(opts.rate_hz / 100)))
            recorder.attach_to(session)
            session.recording = recorder
            stack.callback(recorder.close)
        stack.callback(session.close)
        yield session


def _open_recorder(opts: RunOptions) -> Recorder | None:
    if opts.record is None:
        return None
    opts.record.parent.mkdir(parents=True, exist_ok=True)
    # lock-step: simulated time may wait for the writer; real time: the loop never waits
    return Recorder.open(opts.record, recording_name=opts.record.stem,
                         wait_when_behind=opts.bus == "sim")


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """SIGTERM raises `Terminated` in the main thread, so the same clean-up as Ctrl-C runs."""
    def handler(signum: int, frame: object) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def recording_lines(opts: RunOptions, done: bool) -> str | None:
    """What the CLI says about the recording at the start and at the end of a session."""
    if opts.record is None:
        return None
    if not done:
        return f"recording to {opts.record}"
    return f"recorded {opts.record}; open it with: dwd view {opts.record}"


def print_note(n: Note) -> None:
    print(n.line(), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="dwd run",
        description="The operator's program: attach modules, calibrate, control, detach. "
                    "Without --script, an interactive console (type help).",
        epilog="example: dwd run --bus sim-realtime, then: attach rigid_arm; wait engaged "
               "rigid_arm; calibrate rigid_arm; wait settled rigid_arm; control rigid_arm; "
               "target 0.3 0.2")
    add_run_arguments(ap)
    ap.add_argument("--script", type=Path, metavar="FILE",
                    help="run these commands (one a line, # comments) instead of the console")
    args = ap.parse_args(argv)
    from runtime.operator.console import run_console
    from runtime.operator.script import run_script

    try:
        opts = options_from(args)
        if args.script is not None and not args.script.is_file():
            raise ConfigError(f"--script {args.script}: no such file")
        with terminate_on_sigterm():
            if args.script is not None:
                return run_script(opts, args.script)
            return run_console(opts)
    except Terminated:
        print("dwd run: terminated; every module FREE, motors stopped", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("dwd run: interrupted; every module FREE, motors stopped", file=sys.stderr)
        return 130
    except DwdError as exc:
        print(f"dwd run: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # the loop raised: the session has freed and stopped everything
        print(f"dwd run: the control loop failed: {exc!r}; every module FREE, motors stopped",
              file=sys.stderr)
        return 1
