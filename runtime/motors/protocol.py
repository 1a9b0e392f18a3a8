"""RobStride private CAN protocol as pure functions: values ⇄ frames, no I/O.

Every frame is a 29-bit identifier (bits 28-24 communication type, 23-8 "data
area 2", 7-0 destination) and eight data bytes; the field vocabulary (`Frame`,
`CommType`, `MotorMode`, the fault flags) lives in `frame` and is re-exported
here. Encoders build a `Frame`;
decoders turn a `Frame` into a typed request (host → motor) or reply
(motor → host). `Frame` is our own value type: it becomes a `can.Message` only
at the bus edge (`runtime.motors.bus`), so this module can be tested, fuzzed and
reused by the simulated firmware without a bus.

Scaled quantities (`frame.float_to_uint`, re-exported) use the manual's formulas exactly: encode
`u = int((clamp(x) - min) * 65535 / (max - min))` (truncating: the round-trip
error is below one LSB and never positive), decode `x = u * (max - min) / 65535
+ min`. Out-of-range values (±inf too) are clamped, as the motor would saturate
them; NaN raises ValueError, since sending it would hide a bug upstream.

Values built on every tick (`Frame`, `OperationControl`, `Feedback`) are
NamedTuples: a frozen dataclass costs ~2.5 µs to build and a tick builds a dozen.
Decoders take any `FrameLike` (a `Frame`, or a received `can.Message` as it is)
and raise `MalformedFrame` (a ValueError) for a frame that cannot be what it
claims to be; the driver catches it, drops the frame and counts it.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import NamedTuple

from runtime.motors.frame import (
    NO_FAULTS,
    CommType,
    FaultWord,
    FeedbackFault,
    Frame,
    FrameLike,
    MalformedFrame,
    MotorMode,
    float_to_uint,
    make_id,
)
from runtime.motors.frame import flag_names as flag_names  # re-exported with the vocabulary
from runtime.motors.frame import uint_to_float as uint_to_float
from runtime.motors.ranges import (
    PARAMS_BY_INDEX,
    ModelRanges,
    Param,
    ParamValueType,
    decode_value,
)

#: Destination byte of a type-0 reply (the manual's fixed value, not the host id).
DEVICE_ID_REPLY_DEST = 0xFE

_SAVE_MAGIC = bytes(range(1, 9))
_REPORT_MAGIC = bytes(range(1, 7))
_U16 = struct.Struct(">HHHH")
_PARAM = struct.Struct("<HH4s")
_WORDS = struct.Struct("<II")


# ----------------------------------------------------------------------------- requests


@dataclass(frozen=True, slots=True)
class Addressed:
    """A request that says only who it is for and who sent it (equal only to its own type)."""

    motor_id: int
    host_id: int


class GetDeviceId(Addressed):
    __slots__ = ()


class Enable(Addressed):
    __slots__ = ()


class SetZero(Addressed):
    __slots__ = ()


class SaveParams(Addressed):
    __slots__ = ()


@dataclass(frozen=True, slots=True)
class Stop(Addressed):
    clear_fault: bool


@dataclass(frozen=True, slots=True)
class ReadParam(Addressed):
    index: int


@dataclass(frozen=True, slots=True)
class WriteParam(Addressed):
    index: int
    raw: bytes

    @property
    def value(self) -> ParamValueType | None:
        """The value as the parameter's type, or None for an unknown index."""
        param = PARAMS_BY_INDEX.get(self.index)
        return None if param is None else decode_value(param, self.raw)


@dataclass(frozen=True, slots=True)
class ActiveReport(Addressed):
    enabled: bool


class OperationControl(NamedTuple):
    """Type 1: the motor runs `t = kd (v_set - v) + kp (p_set - p) + t_ff`."""

    motor_id: int
    position_rad: float
    velocity_rad_s: float
    kp: float
    kd: float
    torque_nm: float


Request = (
    GetDeviceId
    | OperationControl
    | Enable
    | Stop
    | SetZero
    | ReadParam
    | WriteParam
    | SaveParams
    | ActiveReport
)


def get_device_id(motor_id: int, host_id: int) -> Frame:
    return Frame(make_id(CommType.GET_ID, host_id, motor_id), bytes(8))


def operation_control(
    motor_id: int,
    ranges: ModelRanges,
    *,
    position_rad: float = 0.0,
    velocity_rad_s: float = 0.0,
    kp: float = 0.0,
    kd: float = 0.0,
    torque_nm: float = 0.0,
) -> Frame:
    """Type 1; the feed-forward torque rides in identifier bits 23-8."""
    r = ranges
    data = _U16.pack(
        float_to_uint(position_rad, -r.position_rad, r.position_rad),
        float_to_uint(velocity_rad_s, -r.velocity_rad_s, r.velocity_rad_s),
        float_to_uint(kp, 0.0, r.kp_max),
        float_to_uint(kd, 0.0, r.kd_max),
    )
    t_u = float_to_uint(torque_nm, -r.torque_nm, r.torque_nm)
    return Frame(make_id(CommType.OPERATION_CONTROL, t_u, motor_id), data)


def enable(motor_id: int, host_id: int) -> Frame:
    return Frame(make_id(CommType.ENABLE, host_id, motor_id), bytes(8))


def stop(motor_id: int, host_id: int, *, clear_fault: bool = False) -> Frame:
    """Type 4; byte 0 = 1 also clears latched faults."""
    data = bytes([1 if clear_fault else 0]) + bytes(7)
    return Frame(make_id(CommType.STOP, host_id, motor_id), data)


def set_zero(motor_id: int, host_id: int) -> Frame:
    return Frame(make_id(CommType.SET_ZERO, host_id, motor_id), bytes([1]) + bytes(7))


def read_param(motor_id: int, host_id: int, index: int) -> Frame:
    return Frame(make_id(CommType.READ_PARAM, host_id, motor_id), _PARAM.pack(index, 0, bytes(4)))


def write_param(motor_id: int, host_id: int, param: Param, value: float) -> Frame:
    """Type 18, RAM only (type 22 saves); the value is clamped to the parameter's range."""
    data = _PARAM.pack(param.index, 0, param.encode(value))
    return Frame(make_id(CommType.WRITE_PARAM, host_id, motor_id), data)


def save_params(motor_id: int, host_id: int) -> Frame:
    return Frame(make_id(CommType.SAVE, host_id, motor_id), _SAVE_MAGIC)


def active_report(motor_id: int, host_id: int, *, enabled: bool) -> Frame:
    data = _REPORT_MAGIC + bytes([1 if enabled else 0, 0])
    return Frame(make_id(CommType.ACTIVE_REPORT, host_id, motor_id), data)


def decode_request(frame: FrameLike, ranges: ModelRanges) -> Request:
    """A host → motor frame as a typed request (what the firmware receives)."""
    aid, data = frame.arbitration_id, frame.data
    if len(data) != 8:
        raise MalformedFrame(f"frame 0x{aid:08X} has {len(data)} bytes")
    ctype, area2, motor = (aid >> 24) & 0x1F, (aid >> 8) & 0xFFFF, aid & 0xFF
    host = area2 & 0xFF
    if ctype == 1:  # operation control, the firmware's hot path: uint_to_float inlined
        r = ranges
        p_max, v_max, t_max = r.position_rad, r.velocity_rad_s, r.torque_nm
        p_u, v_u, kp_u, kd_u = _U16.unpack(data)
        return OperationControl(
            motor,
            p_u * (p_max + p_max) / 65535.0 - p_max,
            v_u * (v_max + v_max) / 65535.0 - v_max,
            kp_u * r.kp_max / 65535.0,
            kd_u * r.kd_max / 65535.0,
            area2 * (t_max + t_max) / 65535.0 - t_max,
        )
    if ctype == CommType.GET_ID:
        return GetDeviceId(motor, host)
    if ctype == CommType.ENABLE:
        return Enable(motor, host)
    if ctype == CommType.STOP:
        return Stop(motor, host, data[0] == 1)
    if ctype == CommType.SET_ZERO:
        if data[0] != 1:
            raise MalformedFrame("set-zero request without byte0 = 1")
        return SetZero(motor, host)
    if ctype == CommType.READ_PARAM:
        return ReadParam(motor, host, _PARAM.unpack(data)[0])
    if ctype == CommType.WRITE_PARAM:
        index, _, raw = _PARAM.unpack(data)
        return WriteParam(motor, host, index, raw)
    if ctype == CommType.SAVE:
        if data != _SAVE_MAGIC:
            raise MalformedFrame("save request without the 01..08 pattern")
        return SaveParams(motor, host)
    if ctype == CommType.ACTIVE_REPORT:
        if data[:6] != _REPORT_MAGIC or data[6] > 1:
            raise MalformedFrame("active-report request without the 01..06 pattern")
        return ActiveReport(motor, host, data[6] == 1)
    raise MalformedFrame(f"no request of communication type {ctype}")


# ----------------------------------------------------------------------------- replies


@dataclass(frozen=True, slots=True)
class DeviceId:
    motor_id: int
    uid: int


class Feedback(NamedTuple):
    """Type 2 (or a type-24 active report in the same layout)."""

    motor_id: int
    host_id: int
    angle_rad: float
    velocity_rad_s: float
    torque_nm: float
    temperature_c: float
    mode: MotorMode
    faults: FeedbackFault
    comm_type: int = CommType.FEEDBACK


@dataclass(frozen=True, slots=True)
class ParamValue:
    """Type-17 reply; `ok` is False when the motor refused the read."""

    motor_id: int
    host_id: int
    index: int
    raw: bytes
    ok: bool

    @property
    def value(self) -> ParamValueType | None:
        param = PARAMS_BY_INDEX.get(self.index)
        return None if param is None or not self.ok else decode_value(param, self.raw)


@dataclass(frozen=True, slots=True)
class FaultReport:
    motor_id: int
    host_id: int
    fault_word: FaultWord
    warning_word: int


Reply = DeviceId | Feedback | ParamValue | FaultReport


def device_id_reply(motor_id: int, uid: int) -> Frame:
    return Frame(
        make_id(CommType.GET_ID, motor_id, DEVICE_ID_REPLY_DEST),
        uid.to_bytes(8, "little"),
    )


def feedback(
    motor_id: int,
    host_id: int,
    ranges: ModelRanges,
    *,
    angle_rad: float,
    velocity_rad_s: float,
    torque_nm: float,
    temperature_c: float,
    mode: MotorMode = MotorMode.RUN,
    faults: FeedbackFault = NO_FAULTS,
    comm_type: int = CommType.FEEDBACK,
) -> Frame:
    """Type-2 layout; the angle must already be wrapped into ±4π (it is clamped)."""
    r = ranges
    temp_u = min(max(int(temperature_c * 10.0), 0), 0xFFFF) if math.isfinite(temperature_c) else 0
    data = _U16.pack(
        float_to_uint(angle_rad, -r.position_rad, r.position_rad),
        float_to_uint(velocity_rad_s, -r.velocity_rad_s, r.velocity_rad_s),
        float_to_uint(torque_nm, -r.torque_nm, r.torque_nm),
        temp_u,
    )
    area2 = ((int(mode) & 0x3) << 14) | ((int(faults) & 0x3F) << 8) | motor_id
    return Frame(make_id(comm_type, area2, host_id), data)


def read_param_reply(
    motor_id: int, host_id: int, index: int, raw: bytes, *, ok: bool = True
) -> Frame:
    """Type 17 back to the host; identifier bits 23-16 are 0 for success, 1 for failure."""
    area2 = ((0 if ok else 1) << 8) | motor_id
    return Frame(make_id(CommType.READ_PARAM, area2, host_id), _PARAM.pack(index, 0, raw))


def fault_report(motor_id: int, host_id: int, fault_word: int, warning_word: int = 0) -> Frame:
    return Frame(
        make_id(CommType.FAULT_REPORT, motor_id, host_id), _WORDS.pack(fault_word, warning_word)
    )


_MODES = tuple(MotorMode)
_FAULTS = tuple(FeedbackFault(i) for i in range(64))


def decode_feedback(frame: FrameLike, ranges: ModelRanges) -> Feedback:
    """The type-2 layout (used by types 2 and 24); the hot path of every tick."""
    aid, data = frame.arbitration_id, frame.data
    if len(data) != 8:
        raise MalformedFrame(f"frame 0x{aid:08X} has {len(data)} bytes")
    mode = (aid >> 22) & 0x3
    if mode == 3:
        raise MalformedFrame("type-2 frame with mode field 3")
    p_max, v_max, t_max = ranges.position_rad, ranges.velocity_rad_s, ranges.torque_nm
    a_u, v_u, t_u, temp_u = _U16.unpack(data)
    return Feedback(  # uint_to_float inlined: this runs four times a tick
        (aid >> 8) & 0xFF,
        aid & 0xFF,
        a_u * (p_max + p_max) / 65535.0 - p_max,
        v_u * (v_max + v_max) / 65535.0 - v_max,
        t_u * (t_max + t_max) / 65535.0 - t_max,
        temp_u / 10.0,
        _MODES[mode],
        _FAULTS[(aid >> 16) & 0x3F],
        (aid >> 24) & 0x1F,
    )


def decode_reply(frame: FrameLike, ranges: ModelRanges) -> Reply:
    """A motor → host frame as a typed reply (what the driver receives)."""
    aid, data = frame.arbitration_id, bytes(frame.data)
    if len(data) != 8:
        raise MalformedFrame(f"frame 0x{aid:08X} has {len(data)} bytes")
    ctype, motor, host = (aid >> 24) & 0x1F, (aid >> 8) & 0xFF, aid & 0xFF
    if ctype in (CommType.FEEDBACK, CommType.ACTIVE_REPORT):
        return decode_feedback(frame, ranges)
    if ctype == CommType.GET_ID:
        return DeviceId(motor, int.from_bytes(data, "little"))
    if ctype == CommType.READ_PARAM:
        status = (aid >> 16) & 0xFF
        if status > 1:
            raise MalformedFrame(f"read-parameter reply with status {status}")
        index, _, raw = _PARAM.unpack(data)
        return ParamValue(motor, host, index, raw, status == 0)
    if ctype == CommType.FAULT_REPORT:
        fault_word, warning_word = _WORDS.unpack(data)
        return FaultReport(motor, host, FaultWord(fault_word), warning_word)
    raise MalformedFrame(f"no reply of communication type {ctype}")

