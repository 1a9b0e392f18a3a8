"""Opening a CAN bus from a one-word spec, optionally logging every frame.

The runtime never imports the simulator: "sim" opens the `dwd-sim` python-can
interface by name through the `can.interface` entry points, exactly as
"socketcan:can0" opens a real adapter. `can_log` wraps whichever bus was opened
so that every frame sent and received goes through python-can's `Logger`
(candump `.log`, Vector `.blf` or `.asc`, chosen by the file's extension).

This module is also the protocol's edge: `Frame` ⇄ `can.Message`.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any

import can

from runtime.core.errors import BusFault, ConfigError
from runtime.motors.bus_time import BITRATE
from runtime.motors.protocol import Frame
from runtime.motors.sim_process import SimProcess

log = logging.getLogger(__name__)

#: The simulated motor-unit's channel when a spec does not name one.
SIM_CHANNEL = "motor_unit"
#: Log formats `--can-log` accepts, by extension.
LOG_SUFFIXES = (".log", ".blf", ".asc")

#: The simulated robot in its own process (`dwd sim serve`), and in this one (tests, benches).
SIM_SPECS = {"sim": "lockstep", "sim-realtime": "realtime"}
INPROC_SPECS = {"sim-inproc": "lockstep", "sim-inproc-realtime": "realtime"}
_SPEC_HELP = ("sim, sim-realtime, sim-inproc, sim-inproc-realtime, virtual:CHANNEL or "
              "INTERFACE:CHANNEL (e.g. socketcan:can0)")


def frame_to_message(frame: Frame) -> can.Message:
    """Our frame as the extended data frame python-can sends."""
    return can.Message(
        arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=True, check=False
    )


def message_to_frame(msg: can.Message) -> Frame | None:
    """A received message as a frame, or None if it cannot be a RobStride frame at all."""
    if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id or msg.is_fd:
        return None
    return Frame(msg.arbitration_id, bytes(msg.data))


def open_bus(spec: str, can_log: Path | None = None, **sim_options: Any) -> can.BusABC:
    """Open the bus named by `spec`; `sim_options` go to the dwd-sim interface only.

    spec: "sim" (the simulated robot, `dwd sim serve`, as a child process with a
    lock-step clock), "sim-realtime" (the same, paced to the wall clock),
    "sim-inproc" / "sim-inproc-realtime" (the simulated unit inside this process:
    tests and the firmware's benches reach its internals), "virtual:CHANNEL"
    (python-can's in-process bus, e.g. with `dwd_sim.threaded.ThreadedFirmware` on
    the far end) or "INTERFACE:CHANNEL" for a real adapter ("socketcan:can0").
    """
    if can_log is not None:
        check_log_path(can_log)
    process = None
    if spec in SIM_SPECS:
        process = SimProcess.start(clock=SIM_SPECS[spec], **{"plant": "simple", **sim_options})
        kwargs = {"interface": "dwd-sim", "channel": SIM_CHANNEL, "socket_path": process.socket,
                  "process": process, "ignore_config": True}
    else:
        kwargs = _bus_kwargs(spec, sim_options)
    try:
        bus = can.Bus(**kwargs)
    except BaseException as e:
        if process is not None:
            process.end()
        if isinstance(e, can.CanInterfaceNotImplementedError | ImportError):
            raise ConfigError(f"cannot open CAN bus {spec!r}: {e}") from e
        if isinstance(e, can.CanError | OSError | ValueError | TypeError):
            raise BusFault(f"cannot open CAN bus {spec!r}: {e}") from e
        raise
    if can_log is None:
        return bus
    try:
        return LoggingBus(bus, can_log, channel=str(kwargs["channel"]))
    except BaseException:
        bus.shutdown()
        raise


def check_log_path(path: Path) -> None:
    """Reject a log file python-can would not write in a format we mean."""
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise ConfigError(
            f"--can-log {path.name}: unknown log format {path.suffix or '(none)'!r}; "
            f"use one of {', '.join(LOG_SUFFIXES)}"
        )


def _bus_kwargs(spec: str, sim_options: dict[str, Any]) -> dict[str, Any]:
    if spec in INPROC_SPECS:
        options = {"channel": SIM_CHANNEL, "clock": INPROC_SPECS[spec], **sim_options}
        return {"interface": "dwd-sim-inproc", "ignore_config": True, **options}
    if sim_options:
        raise ConfigError(f"simulator options {sorted(sim_options)} given for bus {spec!r}")
    interface, sep, channel = spec.partition(":")
    if not sep or not interface or not channel:
        raise ConfigError(f"bus {spec!r} is not {_SPEC_HELP}")
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise ConfigError(f"bus {spec!r}: unknown python-can interface {interface!r} ({known})")
    if interface == "virtual":
        return {"interface": "virtual", "channel": channel, "ignore_config": True}
    return {"interface": interface, "channel": channel, "bitrate": BITRATE}


class LoggingBus(can.BusABC):
    """Wraps a bus and writes every frame sent and received through `can.Logger`.

    Blocking, filtering and timeouts stay the wrapped bus's own (a lock-step
    simulator answers at once, a real adapter waits), so `recv` delegates
    instead of looping in `BusABC.recv`. Closing the wrapper closes the log
    (a `.blf` is only valid once closed) and then the wrapped bus.

    Frames are logged with `channel` (the bus's channel name, e.g. "can0"):
    sent frames carry none of their own, and a log whose frames name the
    wrong channel cannot be replayed against the right bus.
    """

    def __init__(self, wrapped: can.BusABC, log_path: Path, *, channel: str | None = None,
                 **kwargs: Any) -> None:
        channel = channel or getattr(wrapped, "channel_name", None) or getattr(
            wrapped, "channel", None)
        if not isinstance(channel, str | int) or channel == "":
            raise ConfigError(f"--can-log {log_path.name}: cannot tell the bus's channel name; "
                              "pass channel= to LoggingBus")
        self.channel_name = str(channel)
        self.wrapped = wrapped
        self._lock = threading.Lock()
        self._forward_filters = False  # BusABC.__init__ must not reset the wrapped bus's filters
        self._writer = can.Logger(str(log_path))
        self.channel_info = f"{wrapped.channel_info} (logged to {log_path.name})"
        #: a simulated bus's world (the operator's hands), passed through; None on hardware
        self.world = getattr(wrapped, "world", None)
        #: a lock-step simulator answers at once (the driver then never waits for a frame)
        self.answers_at_once = bool(getattr(wrapped, "answers_at_once", False))
        super().__init__(channel=None, **kwargs)
        self._forward_filters = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.wrapped.send(msg, timeout)
        logged = can.Message(
            timestamp=msg.timestamp or time.time(),
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            dlc=msg.dlc,
            data=msg.data,
            is_rx=False,
            channel=self.channel_name if msg.channel is None else msg.channel,
            check=False,
        )
        self._write(logged)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.wrapped.recv(timeout)
        if msg is not None:
            if msg.channel is None:
                msg.channel = self.channel_name
            self._write(msg)
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        if self._forward_filters:
            self.wrapped.set_filters(filters)

    def _write(self, msg: can.Message) -> None:
        with self._lock:
            self._writer.on_message_received(msg)

    @property
    def state(self) -> can.BusState:
        return self.wrapped.state

    @property
    def gone(self) -> str | None:
        """A simulated robot that died, as the wrapped bus says (None: running, or hardware)."""
        return getattr(self.wrapped, "gone", None)

    @property
    def sim_cpu_s(self) -> float | None:
        """A simulated bus's own CPU time on the caller's thread (None on hardware)."""
        return getattr(self.wrapped, "sim_cpu_s", None)

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        try:
            with self._lock:
                self._writer.stop()
        finally:
            self.wrapped.shutdown()
