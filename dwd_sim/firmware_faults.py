"""The faults a test switches on in a simulated RS00 (`SimMotor.faults`), and how a frame
is corrupted on request."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from runtime.motors import protocol as p


class Corruption(StrEnum):
    """Ways `FaultHooks.corrupt_next` mangles the motor's next frame."""

    SHORT = "short"  # one data byte missing
    WRONG_HOST = "wrong_host"  # destination byte is not the host
    UNKNOWN_MOTOR = "unknown_motor"  # claims to come from CAN id 0x7E


@dataclass(slots=True)
class FaultHooks:
    """Faults a test switches on: `bus.unit.motors[can_id].faults.stop_replying = True`.

    stop_replying: the motor still obeys but sends nothing (a dead transmitter).
    reply_delay_s: every frame leaves this much later (late replies).
    corrupt_next: the next frame is corrupted once, then this resets to None.
    overheat: the reported temperature is pinned above firmware.OVERTEMPERATURE_C, which
        latches the over-temperature fault (and a type-21 report) on the next step.
    set_fault_bit(bit): latch a type-2 fault bit on the next request or step.
    report_fault_word: a type-21 report with this raw fault word on the next step
        (bits without a type-2 counterpart, such as 8 and 9), then reset to 0.
    old_firmware_reports: active reports go out as type 2, as old firmware sends them.
    angle_offset_rad: added to the angle the motor reports (an encoder glitch, a lost turn:
        the shaft does not move, its reading jumps).
    temperature_offset_c: added to the reported temperature (a winding hotter than the
        model's), below the firmware's own cut-out unless it reaches OVERTEMPERATURE_C.

    `corrupt_next` also takes the Corruption's value as a string ("short"): the
    runtime's fault suite sets hooks by duck typing, without importing the simulator.
    """

    stop_replying: bool = False
    reply_delay_s: float = 0.0
    corrupt_next: Corruption | None = None
    overheat: bool = False
    injected: p.FeedbackFault = p.NO_FAULTS
    report_fault_word: int = 0
    old_firmware_reports: bool = False
    angle_offset_rad: float = 0.0
    temperature_offset_c: float = 0.0

    def set_fault_bit(self, fault: p.FeedbackFault) -> None:
        self.injected |= fault


def corrupt(frame: p.Frame, how: Corruption) -> p.Frame:
    """`frame` mangled as `how` says (a short frame, a wrong host, a foreign motor)."""
    aid = frame.arbitration_id
    if how is Corruption.SHORT:
        return p.Frame(aid, frame.data[:7])
    if how is Corruption.WRONG_HOST:
        return p.Frame(aid ^ 0x01, frame.data)
    return p.Frame((aid & ~0xFF00) | (0x7E << 8), frame.data)
