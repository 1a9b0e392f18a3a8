"""Opening a session: recorder, bus, motor-unit driver, robot, loop, session; closed in reverse.

`RunOptions` (from `dwd run`'s options, shared by the demo and the benches)
and `open_session`, an ExitStack in resource order: whatever happens, every
module goes FREE, every motor gets zero torque and then stop, and the CAN log
is closed whole.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from runtime.control.stability import DEFAULT_RATE_HZ
from runtime.core.errors import ConfigError
from runtime.core.notes import NoteSink
from runtime.model.catalog import Catalog
from runtime.motors.bus import open_bus
from runtime.motors.bus_time import BITRATE, max_rate_hz
from runtime.motors.config import MotorUnitConfig
from runtime.motors.driver import MotorUnitDriver
from runtime.recording import Recorder, timestamped_path
from runtime.robot.attached import Settings
from runtime.robot.robot import Robot
from runtime.session.recording import SessionRecorder
from runtime.session.session import Session

SIM_BUSES = ("sim", "sim-realtime")
INPROC_BUSES = ("sim-inproc", "sim-inproc-realtime")  # the simulator in this process (tests)
LOCKSTEP_BUSES = ("sim", "sim-inproc")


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
                         "carries about 850 four-motor ticks a second: a rate above what it "
                         "carries for the motor-unit's motors is refused with the figure)")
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
    sim = args.bus in SIM_BUSES + INPROC_BUSES
    if args.sim_config is not None and not sim:
        raise ConfigError(f"--sim-config is for the simulator; --bus {args.bus} is hardware")
    if args.sim_config is not None and not args.sim_config.is_file():
        raise ConfigError(f"--sim-config {args.sim_config}: no such file")
    unit = Catalog(args.generated).motor_unit().unit
    assert unit is not None
    check_bus_rate(args.rate, unit)  # the operator's rate (a lock-step study may go beyond)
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
    sim = opts.bus in SIM_BUSES + INPROC_BUSES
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
        session = Session(bus, driver, robot, catalog, sinks, rate_hz=opts.rate_hz,
                          realtime=opts.bus not in LOCKSTEP_BUSES, seed=opts.seed)
        if rec is not None:
            recorder = SessionRecorder(rec, session, truth_every=1 if not session.loop.realtime
                                       else max(1, round(opts.rate_hz / 100)))
            recorder.attach_to(session)
            session.recording = recorder
            stack.callback(recorder.close)
        stack.callback(session.close)
        yield session


def check_bus_rate(rate_hz: float, unit: MotorUnitConfig) -> None:
    """Refuse a rate one bus cannot carry: every motor's command and reply, every tick."""
    typical_hz, worst_hz = max_rate_hz([(m.can_id, m.ranges) for m in unit.motors],
                                       unit.host_id)
    if rate_hz > typical_hz:
        raise ConfigError(
            f"--rate {rate_hz:g} Hz: one {BITRATE / 1e6:g} Mbit/s CAN bus carries at most "
            f"{typical_hz:.0f} ticks a second for the motor-unit's {len(unit.motors)} motors "
            f"(a command and its reply each, with bit stuffing; {worst_hz:.0f} at the worst "
            f"stuffing); use --rate {int(typical_hz // 50 * 50)} or less")


def _open_recorder(opts: RunOptions) -> Recorder | None:
    if opts.record is None:
        return None
    opts.record.parent.mkdir(parents=True, exist_ok=True)
    # lock-step: simulated time may wait for the writer; real time: the loop never waits
    return Recorder.open(opts.record, recording_name=opts.record.stem,
                         wait_when_behind=opts.bus in LOCKSTEP_BUSES)


def recording_lines(opts: RunOptions, done: bool) -> str | None:
    """What the CLI says about the recording at the start and at the end of a session."""
    if opts.record is None:
        return None
    if not done:
        return f"recording to {opts.record}"
    return f"recorded {opts.record}; open it with: dwd view {opts.record}"


