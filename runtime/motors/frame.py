"""The RobStride frame: identifier layout, communication types, mode and fault fields.

The vocabulary `protocol` encodes and decodes with (and re-exports): a 29-bit
identifier is bits 28-24 communication type, 23-8 "data area 2" (host id,
torque or status, by type), 7-0 destination; data is eight bytes. Also the
manual's uint16 scaling of a value over its range, and `MalformedFrame`.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag
from typing import NamedTuple, Protocol


class CommType(IntEnum):
    """Communication type, identifier bits 28-24."""

    GET_ID = 0
    OPERATION_CONTROL = 1
    FEEDBACK = 2
    ENABLE = 3
    STOP = 4
    SET_ZERO = 6
    READ_PARAM = 17
    WRITE_PARAM = 18
    FAULT_REPORT = 21
    SAVE = 22
    ACTIVE_REPORT = 24


class MotorMode(IntEnum):
    """Mode field of a type-2 reply (identifier bits 23-22)."""

    RESET = 0
    CALIBRATION = 1
    RUN = 2


class FeedbackFault(IntFlag):
    """Fault field of a type-2 reply: identifier bits 21-16, here shifted to bit 0."""

    UNDERVOLTAGE = 1 << 0
    PHASE_OVERCURRENT = 1 << 1
    OVERTEMPERATURE = 1 << 2
    MAGNETIC_ENCODER = 1 << 3
    STALL_OVERLOAD = 1 << 4
    UNCALIBRATED = 1 << 5


class FaultWord(IntFlag):
    """Fault word of a type-21 report (data bytes 0-3, little-endian)."""

    OVERTEMPERATURE = 1 << 0
    DRIVER_CHIP = 1 << 1
    UNDERVOLTAGE = 1 << 2
    OVERVOLTAGE = 1 << 3
    PHASE_B_OVERCURRENT = 1 << 4
    PHASE_C_OVERCURRENT = 1 << 5
    ENCODER_UNCALIBRATED = 1 << 7
    HARDWARE_IDENTIFICATION = 1 << 8
    POSITION_INIT = 1 << 9
    STALL_OVERLOAD = 1 << 14
    PHASE_A_OVERCURRENT = 1 << 16


NO_FAULTS = FeedbackFault(0)


def flag_names(flags: FeedbackFault | FaultWord) -> str:
    """`A|B` for the set bits, unknown bits as `bit12`; `none` only when no bit is set."""
    known = [f.name or "?" for f in type(flags) if f in flags]
    rest = int(flags) & ~sum(int(f) for f in type(flags))
    known += [f"bit{i}" for i in range(rest.bit_length()) if rest >> i & 1]
    return "|".join(known) or "none"


class Frame(NamedTuple):
    """One extended CAN data frame as the protocol sees it."""

    arbitration_id: int
    data: bytes

    @property
    def comm_type(self) -> int:
        return (self.arbitration_id >> 24) & 0x1F

    @property
    def area2(self) -> int:
        return (self.arbitration_id >> 8) & 0xFFFF

    @property
    def dest(self) -> int:
        return self.arbitration_id & 0xFF


class FrameLike(Protocol):
    """Anything with an identifier and data: a `Frame`, or a received `can.Message` as it is."""

    @property
    def arbitration_id(self) -> int: ...

    @property
    def data(self) -> bytes | bytearray: ...


def make_id(comm_type: int, area2: int, dest: int) -> int:
    """The 29-bit identifier from its three fields."""
    return ((comm_type & 0x1F) << 24) | ((area2 & 0xFFFF) << 8) | (dest & 0xFF)


class MalformedFrame(ValueError):
    """A frame that cannot be decoded; the driver drops and counts it."""


def float_to_uint(x: float, lo: float, hi: float) -> int:
    """The manual's encoder: clamp to [lo, hi] (±inf saturate), then truncate onto 0..65535."""
    if x < lo:
        x = lo
    elif x > hi:
        x = hi
    elif x != x:  # NaN: no meaningful frame exists
        raise ValueError("cannot encode NaN")
    u = int((x - lo) * 65535.0 / (hi - lo))
    return u if u < 0xFFFF else 0xFFFF


def uint_to_float(u: int, lo: float, hi: float) -> float:
    """The manual's decoder of a uint16 spread over [lo, hi]."""
    return u * (hi - lo) / 65535.0 + lo
