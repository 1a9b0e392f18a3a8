"""RobStride RS00 motors over python-can: pure protocol, model ranges, turn counting, driver.

Layers, each usable alone:
- `protocol` (vocabulary in `frame`): frames ⇄ typed values, no I/O (encoders, `decode_request`,
  `decode_reply`); `ranges`: the per-model range table and the parameter tables.
- `turns`: multi-turn position from the ±4π angle.
- `config`: `MotorUnitConfig.from_params(manifest["params"])`.
- `driver`: `MotorUnitDriver(bus, config)`, one `tick(commands) -> TickResult` per
  control tick, on `requests` (set-up, parameter reads and writes); `events`: the
  commands, feedback and events a tick uses; `ledger`: which request a reply answers;
  `bus_errors`: error frames as events, the receive filter; `motor_state`: per motor.
- `bus`: `open_bus("sim" | "sim-realtime" | "sim-inproc" | "virtual:CH" | "socketcan:can0",
  can_log)`; `sim_process`: `dwd sim serve` as the child behind "sim"; `bus_time`: a
  frame's bits with stuffing and the rate one bus carries; `tick_codec`: the tick's frames.

The driver works in raw motor coordinates; each motor's `sign` rides along in
the config for the control step to apply.
"""

from runtime.motors.bus import open_bus
from runtime.motors.config import MotorConfig, MotorUnitConfig, example_params
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import (
    BusError,
    BusErrorKind,
    DriveMode,
    Event,
    FaultBits,
    FaultReport,
    LateReply,
    MissingReply,
    ModeChanged,
    MotorCommand,
    MotorFeedback,
    SendFailed,
    TickResult,
    UnknownId,
)

__all__ = [
    "BusError",
    "BusErrorKind",
    "DriveMode",
    "Event",
    "FaultBits",
    "FaultReport",
    "LateReply",
    "MissingReply",
    "ModeChanged",
    "MotorCommand",
    "MotorConfig",
    "MotorFeedback",
    "MotorUnitConfig",
    "MotorUnitDriver",
    "SendFailed",
    "TickResult",
    "UnknownId",
    "example_params",
    "open_bus",
]
