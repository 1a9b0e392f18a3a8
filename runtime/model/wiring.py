"""Which motor drives each wire of an attached module, its winding sign, and the tension limits.

An arm's wires sit in motor-arm detacher slots; an end-effector's single wire
runs through the arm's Bowden cable, i.e. through the arm's `ee_mount.wire_slot`.
The motor-unit's manifest maps slots to motors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.core.errors import ConfigError
from runtime.model.params import BodyParams
from runtime.motors.config import MotorUnitConfig


@dataclass(frozen=True)
class Wiring:
    motor_index: tuple[int, ...]  # index into the motor-unit's motor list, per wire
    sign: np.ndarray  # winding direction of that motor, per wire
    radius_m: float
    f_min_n: np.ndarray
    f_max_n: np.ndarray
    rotor_inertia_kg_m2: float | None = None  # each motor's rotor at the output shaft
    unit_f_max_n: float | None = None  # the motor-unit's own maximum (a module's may be lower)


def resolve_wiring(unit: MotorUnitConfig, body: BodyParams, ee_slot: int | None = None
                   ) -> Wiring:
    """Wire → motor for a body module on the motor-unit.

    `ee_slot` is the carrying arm's `ee_mount.wire_slot` when `body` is an end-effector.
    """
    indices = []
    for wire in body.wires:
        slot = wire.slot if wire.slot is not None else ee_slot
        if slot is None:
            raise ConfigError(
                f"wire '{wire.name}' has no slot: attach the end-effector to "
                "an arm (its ee_mount.wire_slot carries the wire)"
            )
        motor = unit.motor_of_slot(slot)
        if motor is None:
            raise ConfigError(f"wire '{wire.name}' sits in slot {slot}, which has no motor")
        indices.append(motor)
    sign = np.array([unit.motors[i].sign for i in indices], dtype=float)
    f_min, f_max = unit.tension_min_n, unit.tension_max_n
    if body.tension_limit_n is not None:
        f_min = max(f_min, body.tension_limit_n[0])
        f_max = min(f_max, body.tension_limit_n[1])
    n = len(indices)
    return Wiring(tuple(indices), sign, unit.winding_radius_m, np.full(n, f_min),
                  np.full(n, f_max), unit.rotor_inertia_kg_m2, unit.tension_max_n)
