"""Which motor drives each wire of an attached module, its winding sign, and the tension limits.

An arm's wires sit in motor-arm detacher slots; an end-effector's single wire
runs through the arm's Bowden cable, i.e. through the arm's `ee_mount.wire_slot`.
The motor-unit's manifest maps slots to motors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.errors import ConfigError


@dataclass(frozen=True)
class Wiring:
    motor_index: tuple[int, ...]  # index into the motor-unit's motor list, per wire
    sign: np.ndarray  # winding direction of that motor, per wire
    radius_m: float
    f_min_n: np.ndarray
    f_max_n: np.ndarray


def resolve_wiring(motor_unit: dict, module: dict, ee_slot: int | None = None) -> Wiring:
    """Wire → motor for `module` (manifest params) on `motor_unit` (manifest params).

    `ee_slot` is the carrying arm's `ee_mount.wire_slot` when `module` is an end-effector.
    """
    slot_motor = {s["slot"]: s["motor"] for s in motor_unit["slots"]}
    motors = [m["name"] for m in motor_unit["motors"]]
    indices = []
    for wire in module["wires"]:
        slot = wire["slot"] if wire["slot"] is not None else ee_slot
        if slot is None:
            raise ConfigError(
                f"wire '{wire['name']}' has no slot: attach the end-effector to "
                "an arm (its ee_mount.wire_slot carries the wire)"
            )
        motor = slot_motor.get(slot)
        if motor is None:
            raise ConfigError(f"wire '{wire['name']}' sits in slot {slot}, which has no motor")
        indices.append(motors.index(motor))
    sign = np.array([motor_unit["motors"][i]["sign"] for i in indices], dtype=float)
    lim = module.get("tension_limit_n") or motor_unit["tension_limit_n"]
    f_min = max(lim["min"], motor_unit["tension_limit_n"]["min"])
    f_max = min(lim["max"], motor_unit["tension_limit_n"]["max"])
    n = len(indices)
    return Wiring(
        tuple(indices),
        sign,
        float(motor_unit["winding_radius_m"]),
        np.full(n, f_min),
        np.full(n, f_max),
    )
