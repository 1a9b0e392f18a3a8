"""What the driver keeps per motor between ticks: turns, last feedback, mode, faults, ledger."""

from __future__ import annotations

from dataclasses import dataclass, field

import can

from runtime.core.errors import ConfigError
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.config import MotorConfig
from runtime.motors.ledger import ReplyLedger
from runtime.motors.ranges import Param, params_for
from runtime.motors.tick_codec import CommandEncoder
from runtime.motors.turns import TurnCounter


@dataclass(slots=True)
class MotorState:
    """One motor as the driver sees it."""

    cfg: MotorConfig
    counter: TurnCounter = field(default_factory=TurnCounter)
    feedback: ev.MotorFeedback | None = None  # set by start()
    mode: p.MotorMode = p.MotorMode.RESET
    faults: p.FeedbackFault = p.NO_FAULTS
    ledger: ReplyLedger = field(default_factory=ReplyLedger)
    awaiting: bool = False  # this tick's command went out and its reply has not come
    replied: bool = False  # this tick's reply came
    late_data: bool = False  # a late reply came this tick: its values, one tick old, are kept
    stale_ticks: int = 0
    params: dict[str, Param] = field(default_factory=dict)  # this model's parameter table
    encoder: CommandEncoder = field(init=False)  # the tick's type-1 frames, precompiled
    message: can.Message = field(init=False)  # the tick's command, reused (sends copy it)

    def __post_init__(self) -> None:
        self.params = params_for(self.cfg.model)
        self.encoder = CommandEncoder(self.cfg.can_id, self.cfg.ranges)
        self.message = can.Message(arbitration_id=0, data=bytes(8), is_extended_id=True,
                                   check=False)

    def param(self, name: str) -> Param:
        try:
            return self.params[name]
        except KeyError:
            raise ConfigError(
                f"unknown motor parameter {name!r} ({', '.join(self.params)})"
            ) from None


def feedback_of(m: MotorState, fb: p.Feedback, position_rad: float) -> ev.MotorFeedback:
    return ev.MotorFeedback(
        m.cfg.name,
        m.cfg.can_id,
        position_rad,
        fb.angle_rad,
        fb.velocity_rad_s,
        fb.torque_nm,
        fb.temperature_c,
        fb.mode,
        fb.faults,
    )
