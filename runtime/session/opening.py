"""Opening a session: recorder, bus, motor-unit driver, robot, loop, session; closed in reverse.

`RunOptions` (from `dwd run`'s options, shared by the demo and the benches)
and `open_session`, an ExitStack in resource order: whatever happens, every
module goes FREE, every motor gets zero torque and then stop, and the CAN log
is closed whole.
"""

from __future__ import annotations

import argparse
import contextlib
import math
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
from runtime.recording.context import run_properties
from runtime.robot.attached import Settings
from runtime.robot.robot import Robot
from runtime.session.recording import SessionRecorder
from runtime.session.session import Session

#: the recording keeps one row per ceil(rate / this) ticks (10 ms): ≤ 15 MB per simulated
#: minute at 500 Hz with an arm and an end-effector (tests/test_recording_size.py)
DEFAULT_RECORD_HZ = 100.0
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
    as_built: int | str | None = None  # simulated robot: a seed, "none" (exact), None (config's)
    record_hz: float = DEFAULT_RECORD_HZ  # at most this many rows a second in the .rrd
    identified: Path = Path("identified")  # identified module instances (`identify`)

    @property
    def record_every(self) -> int:
        """Ticks per recorded row (1: every tick)."""
        return max(1, math.ceil(self.rate_hz / self.record_hz - 1e-9))


#: the share of a period a tick waits for the motors' replies (the rest is the host's)
REPLY_WINDOW = 0.8


def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--bus", default="sim-realtime", metavar="BUS",
                    help="sim (simulator, lock-step clock), sim-realtime (simulator at "
                         "wall-clock speed; the default when no hardware is named), "
                         "virtual:CHANNEL, or a python-can INTERFACE:CHANNEL for the robot "
                         "(socketcan:can0, pcan:PCAN_USBBUS1, slcan:/dev/ttyACM0)")
    ap.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                    help=f"control rate (default {DEFAULT_RATE_HZ:g} Hz; one 1 Mbit/s bus "
                         "carries about 680 four-motor ticks a second with the replies in "
                         "the tick: a rate above what it carries for the motor-unit's "
                         "motors is refused with the figure)")
    ap.add_argument("--can-log", type=Path, metavar="FILE",
                    help="write every CAN frame (.log candump, .blf, .asc)")
    ap.add_argument("--sim-config", type=Path, metavar="FILE",
                    help="simulator settings overriding dwd_sim/default_sim.yaml key by key")
    ap.add_argument("--seed", type=int, default=0, help="simulator seed (lock-step runs are "
                                                        "deterministic for a seed)")
    add_as_built_arguments(ap)
    ap.add_argument("--generated", type=Path, default=Path("generated"),
                    help="generated modules folder (default: generated)")
    ap.add_argument("--identified", type=Path, default=Path("identified"), metavar="DIR",
                    help="where `identify` keeps each module instance's fit and `attach "
                         "--instance` reads it (default: identified)")
    rec = ap.add_mutually_exclusive_group()
    rec.add_argument("--record", type=Path, metavar="FILE.rrd",
                     help="record the session there (default: a new logs/session-<time>.rrd)")
    rec.add_argument("--no-record", action="store_true", help="do not record the session")
    ap.add_argument("--record-hz", type=float, default=DEFAULT_RECORD_HZ, metavar="HZ",
                    help=f"rows per second in the recording (default {DEFAULT_RECORD_HZ:g}: "
                         "one per ceil(rate/HZ) ticks, the loop's worst tick kept; give the "
                         "control rate to record every tick)")


def add_as_built_arguments(ap: argparse.ArgumentParser) -> None:
    """`--as-built SEED` / `--exact-model`: which simulated robot (every command that opens one)."""
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--as-built", type=int, metavar="SEED", dest="as_built",
                   help="the simulated robot as built to tolerances, this one of them "
                        "(default: the sim config's as_built.seed if it names one, else the "
                        "--seed's robot; the controller knows none of it)")
    g.add_argument("--exact-model", action="store_true",
                   help="the simulated robot is exactly its description (model-error studies)")


def as_built_from(args: argparse.Namespace, sim: bool = True) -> int | str | None:
    """The robot `--as-built` / `--exact-model` chose (None: the sim config's)."""
    which = "none" if getattr(args, "exact_model", False) else getattr(args, "as_built", None)
    if which is not None and not sim:
        flag = "--exact-model" if which == "none" else "--as-built"
        raise ConfigError(f"{flag} is for the simulator; --bus {args.bus} is hardware")
    if isinstance(which, int) and not 0 <= which < 2 ** 32:
        raise ConfigError(f"--as-built {which}: use a seed in 0..{2 ** 32 - 1}")
    return which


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
    if not args.record_hz > 0:
        raise ConfigError(f"--record-hz {args.record_hz:g}: give a rate > 0 Hz")
    return RunOptions(args.bus, float(args.rate), args.can_log, args.sim_config,
                      args.generated, args.seed, record,
                      record_hz=float(args.record_hz), as_built=as_built_from(args, sim),
                      identified=args.identified)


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
        if opts.as_built is not None:
            extra["as_built"] = opts.as_built
    with contextlib.ExitStack() as stack:
        rec = _open_recorder(opts)
        if rec is not None:
            stack.callback(rec.close)
        bus = open_bus(opts.bus, can_log=opts.can_log, **extra)
        stack.callback(bus.shutdown)
        # the unit's own deadline, but never most of a period: a tick that waits longer
        # than that for a silent motor would hold up every other module
        driver = MotorUnitDriver(bus, unit, reply_deadline_s=min(unit.reply_deadline_s,
                                                                 REPLY_WINDOW * period))
        driver.start()
        stack.callback(driver.close)
        robot = Robot(unit, period, settings)
        session = Session(bus, driver, robot, catalog, sinks, rate_hz=opts.rate_hz,
                          realtime=opts.bus not in LOCKSTEP_BUSES, seed=opts.seed,
                          identified=opts.identified)
        if rec is not None:
            context = run_properties(seed=opts.seed, rate_hz=opts.rate_hz, bus=opts.bus,
                                     realtime=session.loop.realtime,
                                     sim_config_file=str(opts.sim_config or ""),
                                     record_every=opts.record_every)
            recorder = SessionRecorder(rec, session, context=context)
            recorder.attach_to(session)
            session.recording = recorder
            stack.callback(recorder.close)
        stack.callback(session.close)
        yield session


def check_bus_rate(rate_hz: float, unit: MotorUnitConfig) -> None:
    """Refuse a rate one bus cannot carry: every motor's command and reply, every tick, the
    replies within the part of the period a tick waits for them (`REPLY_WINDOW`). Bus time
    only: the host's receive path comes on top, so the limit is a bound, not a promise."""
    typical_hz, worst_hz = max_rate_hz([(m.can_id, m.ranges) for m in unit.motors],
                                       unit.host_id)
    limit_hz = REPLY_WINDOW * typical_hz
    if rate_hz > limit_hz:
        raise ConfigError(
            f"--rate {rate_hz:g} Hz: the motor-unit's {len(unit.motors)} motors' commands and "
            f"replies take {1e3 / typical_hz:.2f} ms of one {BITRATE / 1e6:g} Mbit/s CAN bus a "
            f"tick (bit stuffing included; {1e3 / worst_hz:.2f} ms at the worst), and a tick "
            f"waits at most {100 * REPLY_WINDOW:.0f} % of its period for the replies: the bus "
            f"carries at most {limit_hz:.0f} ticks a second; use --rate "
            f"{int(limit_hz // 50 * 50)} or less")


def _open_recorder(opts: RunOptions) -> Recorder | None:
    if opts.record is None:
        return None
    opts.record.parent.mkdir(parents=True, exist_ok=True)
    # lock-step: simulated time may wait for the writer; real time: the loop never waits
    return Recorder.open(opts.record, recording_name=opts.record.stem,
                         wait_when_behind=opts.bus in LOCKSTEP_BUSES, every=opts.record_every)


def recording_lines(opts: RunOptions, done: bool) -> str | None:
    """What the CLI says about the recording at the start and at the end of a session."""
    if opts.record is None:
        return None
    if not done:
        return f"recording to {opts.record}"
    return f"recorded {opts.record}; open it with: dwd view {opts.record}"


