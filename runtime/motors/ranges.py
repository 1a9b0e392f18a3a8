"""Value ranges of the RobStride private protocol: per model, and per parameter.

Type-1 commands and type-2 feedback carry position, velocity, torque and the
gains as uint16 spread linearly over a model-specific range. Host and motor must
agree on the range or every torque is scaled wrongly, so the table lives in one
place. The numbers come from the RSxx user manuals, not from the vendor Python
SDK: the SDK lists RS00 as ±50 rad/s and ±17 Nm, which contradicts the RS00
manual (±33 rad/s, ±14 Nm) and decodes the motor's torque wrongly.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from enum import StrEnum

from runtime.core.errors import ConfigError

#: Position span of type-1 and type-2 frames for every model: ±4π rad.
POSITION_LIMIT_RAD = 4.0 * math.pi


@dataclass(frozen=True, slots=True)
class ModelRanges:
    """Symmetric limits (±) of one model; gains run from 0 to their maximum."""

    model: str
    velocity_rad_s: float
    torque_nm: float
    kp_max: float
    kd_max: float
    position_rad: float = POSITION_LIMIT_RAD

    def lsb(self, quantity: str) -> float:
        """One uint16 step of a quantity ("position", "velocity", "torque", "kp", "kd")."""
        span = {
            "position": 2.0 * self.position_rad,
            "velocity": 2.0 * self.velocity_rad_s,
            "torque": 2.0 * self.torque_nm,
            "kp": self.kp_max,
            "kd": self.kd_max,
        }[quantity]
        return span / 65535.0


#: The manual's table, by model name.
MODEL_RANGES: dict[str, ModelRanges] = {
    r.model: r
    for r in (
        ModelRanges("RS00", velocity_rad_s=33.0, torque_nm=14.0, kp_max=500.0, kd_max=5.0),
        ModelRanges("RS01", velocity_rad_s=44.0, torque_nm=17.0, kp_max=500.0, kd_max=5.0),
        ModelRanges("RS02", velocity_rad_s=44.0, torque_nm=17.0, kp_max=500.0, kd_max=5.0),
        ModelRanges("RS03", velocity_rad_s=20.0, torque_nm=60.0, kp_max=5000.0, kd_max=100.0),
        ModelRanges("RS04", velocity_rad_s=15.0, torque_nm=120.0, kp_max=5000.0, kd_max=100.0),
        ModelRanges("RS05", velocity_rad_s=50.0, torque_nm=5.5, kp_max=500.0, kd_max=5.0),
        ModelRanges("RS06", velocity_rad_s=50.0, torque_nm=36.0, kp_max=5000.0, kd_max=100.0),
    )
}


def ranges_for(model: str) -> ModelRanges:
    """The ranges of `model`, or a ConfigError naming the models we know."""
    try:
        return MODEL_RANGES[model]
    except KeyError:
        known = ", ".join(MODEL_RANGES)
        raise ConfigError(f"unknown RobStride model {model!r} (known: {known})") from None


# ----------------------------------------------------------------------------- parameters


class ParamKind(StrEnum):
    """How a parameter's value sits in data bytes 4-7 (little-endian)."""

    U8 = "u8"
    U32 = "u32"
    F32 = "f32"


ParamValueType = int | float


@dataclass(frozen=True, slots=True)
class Param:
    """One entry of the parameter table read and written by types 17 and 18."""

    index: int
    name: str
    kind: ParamKind
    minimum: float
    maximum: float
    read_only: bool = False

    def clamp(self, value: float) -> ParamValueType:
        """The value as the motor would store it: clamped, integral for integer kinds."""
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: cannot store non-finite value {value!r}")
        clamped = min(max(value, self.minimum), self.maximum)
        return clamped if self.kind is ParamKind.F32 else int(clamped)

    def encode(self, value: float) -> bytes:
        """Data bytes 4-7 for `value`."""
        v = self.clamp(value)
        if self.kind is ParamKind.F32:
            return struct.pack("<f", v)
        if self.kind is ParamKind.U8:
            return struct.pack("<B3x", v)
        return struct.pack("<I", v)


def decode_value(param: Param, raw: bytes) -> ParamValueType:
    """Data bytes 4-7 as the parameter's type."""
    if param.kind is ParamKind.F32:
        return struct.unpack("<f", raw)[0]
    if param.kind is ParamKind.U8:
        return raw[0]
    return struct.unpack("<I", raw)[0]


#: canTimeout counts in these units: 20000 = 1 s.
CAN_TIMEOUT_TICKS_PER_S = 20000

#: RS00 parameters [M 4.1.x]; loc_kp comes from the manual's example frame (30.0 by default).
PARAMS: tuple[Param, ...] = (
    Param(0x7005, "run_mode", ParamKind.U8, 0, 5),
    Param(0x7006, "iq_ref", ParamKind.F32, -16.0, 16.0),
    Param(0x700A, "spd_ref", ParamKind.F32, -33.0, 33.0),
    Param(0x700B, "limit_torque", ParamKind.F32, 0.0, 14.0),
    Param(0x7016, "loc_ref", ParamKind.F32, -math.inf, math.inf),
    Param(0x7017, "limit_spd", ParamKind.F32, 0.0, 33.0),
    Param(0x7018, "limit_cur", ParamKind.F32, 0.0, 16.0),
    Param(0x7019, "mechPos", ParamKind.F32, -math.inf, math.inf, read_only=True),
    Param(0x701B, "mechVel", ParamKind.F32, -math.inf, math.inf, read_only=True),
    Param(0x701C, "VBUS", ParamKind.F32, 0.0, math.inf, read_only=True),
    Param(0x701E, "loc_kp", ParamKind.F32, 0.0, 500.0),
    Param(0x7028, "canTimeout", ParamKind.U32, 0, 0xFFFFFFFF),
)
PARAMS_BY_INDEX: dict[int, Param] = {p.index: p for p in PARAMS}
PARAMS_BY_NAME: dict[str, Param] = {p.name: p for p in PARAMS}

#: Parameters whose range is the model's torque or velocity range (`MODEL_RANGES`).
_TORQUE_PARAMS = ("limit_torque",)
_SPEED_PARAMS = ("spd_ref", "limit_spd")
#: Current ranges are the RS00 manual's; the other manuals' are not in this table, so for
#: them the host leaves current parameters unchecked and the motor clamps them itself.
_CURRENT_PARAMS = ("iq_ref", "limit_cur")


def params_for(model: str) -> dict[str, Param]:
    """The parameter table of one model, by name: torque and speed ranges follow the model."""
    r = ranges_for(model)
    table = {}
    for param in PARAMS:
        if param.name in _TORQUE_PARAMS:
            param = replace(param, maximum=r.torque_nm)
        elif param.name in _SPEED_PARAMS:
            param = replace(param, minimum=max(param.minimum, -r.velocity_rad_s),
                            maximum=r.velocity_rad_s)
        elif param.name in _CURRENT_PARAMS and model != "RS00":
            param = replace(param, minimum=-math.inf, maximum=math.inf)
        table[param.name] = param
    return table
