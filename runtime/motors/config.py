"""The motor-unit's configuration, read from the `params` of its generated manifest.

The generator validated the YAML already; this checks again at the boundary
because a manifest can be edited, stale or foreign, and a wrong CAN id or
torque limit here drives real motors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from runtime.core.errors import ConfigError
from runtime.core.safety_settings import UNIT_KEYS, SafetySettings, read_safety, settings_from
from runtime.motors.ranges import CAN_TIMEOUT_TICKS_PER_S, ModelRanges, ranges_for


@dataclass(frozen=True, slots=True)
class MotorConfig:
    name: str
    can_id: int
    sign: int  # +1 or -1: winding direction, applied by the control step, not by the driver
    model: str
    ranges: ModelRanges
    #: the most torque the driver commands: min(unit peak, the model's range, f_max · r), so
    #: the wire's tension limit holds even if the control step asked for more
    torque_limit_nm: float = 0.0


@dataclass(frozen=True, slots=True)
class MotorUnitConfig:
    """The motor-unit's part of its generated manifest (`params`)."""

    host_id: int
    motors: tuple[MotorConfig, ...]
    can_timeout_ms: int
    torque_peak_nm: float
    torque_rated_nm: float
    winding_radius_m: float = 0.016
    tension_min_n: float = 5.0
    tension_max_n: float = 450.0
    #: motor-arm detacher slot -> index into `motors` (None: a spare slot, no motor behind it)
    slots: tuple[tuple[int, int | None], ...] = ()
    #: how long a tick waits for every motor's reply after the last command went out
    #: (the motor-unit's `reply_deadline_ms`; see dwd_codegen/motor_unit_spec.py for the default)
    reply_deadline_s: float = 0.003
    #: rotor and gear at the output shaft (kg m²); None in manifests built before it existed
    rotor_inertia_kg_m2: float | None = None
    #: the fault reactions' thresholds for the whole robot (motor_unit.yaml `safety:`)
    safety: SafetySettings = field(default_factory=SafetySettings)

    def motor_of_slot(self, slot: int) -> int | None:
        """Index of the motor behind a detacher slot, or None."""
        return dict(self.slots).get(slot)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> MotorUnitConfig:
        """Read and check the manifest's `params`; keys other than ours are ignored."""
        if not isinstance(params, Mapping):
            raise ConfigError(f"motor_unit params: must be a mapping, got {type(params).__name__}")
        host_id = _int(params, "host_id", 0, 0xFD)
        raw_motors = params.get("motors")
        if not isinstance(raw_motors, list) or not raw_motors:
            raise ConfigError("motor_unit params: 'motors' must be a non-empty list")
        motors = tuple(_motor(m, i) for i, m in enumerate(raw_motors))
        for key in ("name", "can_id"):
            values = [getattr(m, key) for m in motors]
            dupes = sorted({str(v) for v in values if values.count(v) > 1})
            if dupes:
                raise ConfigError(f"motor_unit params: duplicate motor {key} {', '.join(dupes)}")
        if host_id in [m.can_id for m in motors]:
            raise ConfigError(f"motor_unit params: host_id {host_id} is also a motor's can_id")
        max_ms = 0xFFFFFFFF * 1000 // CAN_TIMEOUT_TICKS_PER_S
        can_timeout_ms = _int(params, "can_timeout_ms", 0, max_ms)
        peak = _float(params, "torque_peak_nm")
        rated = _float(params, "torque_rated_nm")
        weakest = min(m.ranges.torque_nm for m in motors)
        if not 0.0 < rated <= peak <= weakest:
            raise ConfigError(
                f"motor_unit params: need 0 < torque_rated_nm ({rated}) <= torque_peak_nm "
                f"({peak}) <= the models' torque range ({weakest})"
            )
        radius = _float(params, "winding_radius_m") if "winding_radius_m" in params else 0.016
        if not 0.0 < radius < 0.2:
            raise ConfigError(f"motor_unit params: winding_radius_m {radius} m is not a pulley")
        limits = params.get("tension_limit_n") or {"min": 5.0, "max": 450.0}
        if not isinstance(limits, Mapping):
            raise ConfigError("motor_unit params: 'tension_limit_n' must be {min, max}")
        f_min, f_max = _float(limits, "min"), _float(limits, "max")
        if not 0.0 <= f_min < f_max:
            raise ConfigError(f"motor_unit params: need 0 <= tension min ({f_min}) < max "
                              f"({f_max})")
        index = {m.name: i for i, m in enumerate(motors)}
        raw_slots = params.get("slots") or []
        if not isinstance(raw_slots, list):
            raise ConfigError("motor_unit params: 'slots' must be a list of {slot, motor}")
        slots = []
        for k, entry in enumerate(raw_slots):
            if not isinstance(entry, Mapping):
                raise ConfigError(f"motor_unit params.slots[{k}]: must be {{slot, motor}}")
            slot, motor = _int(entry, "slot", 0, 5, f".slots[{k}]"), entry.get("motor")
            if motor is not None and (not isinstance(motor, str) or motor not in index):
                raise ConfigError(f"motor_unit params.slots[{k}]: unknown motor {motor!r:.40}")
            slots.append((slot, None if motor is None else index[motor]))
        deadline_ms = _float(params, "reply_deadline_ms")
        if not 0.0 < deadline_ms <= 1000.0:
            raise ConfigError(f"motor_unit params: reply_deadline_ms {deadline_ms} is not a "
                              "deadline (0 < ms <= 1000)")
        wire_torque = f_max * radius  # the torque at which the wire reaches its tension limit
        motors = tuple(replace(m, torque_limit_nm=min(peak, m.ranges.torque_nm, wire_torque))
                       for m in motors)
        rotor = None
        if "rotor_inertia_kg_m2" in params:
            rotor = _float(params, "rotor_inertia_kg_m2")
            if not 0.0 < rotor < 1.0:
                raise ConfigError(f"motor_unit params: rotor_inertia_kg_m2 {rotor} kg m² is "
                                  "not a motor's rotor")
        safety = settings_from(read_safety(params.get("safety"), UNIT_KEYS,
                                           "motor_unit params"))
        return cls(host_id, motors, can_timeout_ms, peak, rated, radius, f_min, f_max,
                   tuple(slots), deadline_ms / 1000.0, rotor, safety)


def _int(d: Mapping[str, Any], key: str, lo: int, hi: int, where: str = "") -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ConfigError(f"motor_unit params{where}: {key!r} must be an integer in {lo}..{hi}")
    return v


def _float(d: Mapping[str, Any], key: str) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"motor_unit params: {key!r} must be a finite number, got {v!r:.40}")
    return float(v)


def _motor(m: Any, i: int) -> MotorConfig:
    where = f".motors[{i}]"
    if not isinstance(m, Mapping):
        raise ConfigError(f"motor_unit params{where}: must be a mapping, got {m!r:.40}")
    name = m.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"motor_unit params{where}: 'name' must be a non-empty string")
    can_id = _int(m, "can_id", 1, 0x7F, where)
    sign = m.get("sign")
    if sign not in (1, -1) or isinstance(sign, bool):
        raise ConfigError(f"motor_unit params{where}: 'sign' must be 1 or -1, got {sign!r:.40}")
    model = m.get("model")
    if not isinstance(model, str):
        raise ConfigError(f"motor_unit params{where}: 'model' must be a string like 'RS00'")
    return MotorConfig(name, can_id, int(sign), model, ranges_for(model))


def example_params(**overrides: Any) -> dict[str, Any]:
    """The `params` that morphologies/motor_unit.yaml yields, for tests and the simulator."""
    params: dict[str, Any] = {
        "host_id": 0xFD,
        "motors": [
            {"name": "m1", "can_id": 1, "sign": 1, "model": "RS00"},
            {"name": "m2", "can_id": 2, "sign": -1, "model": "RS00"},
            {"name": "m3", "can_id": 3, "sign": 1, "model": "RS00"},
            {"name": "m4", "can_id": 4, "sign": -1, "model": "RS00"},
        ],
        "can_timeout_ms": 200,
        "torque_peak_nm": 14.0,
        "torque_rated_nm": 5.0,
        "winding_radius_m": 0.016,
        "tension_limit_n": {"min": 5.0, "max": 450.0},
        "reply_deadline_ms": 3.0,
        "rotor_inertia_kg_m2": 1e-3,
        "slots": [{"slot": 0, "motor": "m1"}, {"slot": 1, "motor": "m2"},
                  {"slot": 2, "motor": "m3"}, {"slot": 3, "motor": "m4"},
                  {"slot": 4, "motor": None}, {"slot": 5, "motor": None}],
        "safety": asdict(SafetySettings()),  # the YAML states the defaults
    }
    params.update(overrides)
    return params
