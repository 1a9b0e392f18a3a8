"""The ground truth's plain types: arrays with their name mapping, and nothing of MuJoCo.

`dwd sim serve` reads the truth in its own process and sends these to the host over
the bus's socket (pickled), so the host can hold them without importing the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class ModuleNames:
    """The name mapping of one attached module's truth arrays (fixed while it is attached)."""

    name: str
    kind: str                      # arm | end_effector
    masters: tuple[str, ...]
    joints: tuple[str, ...]        # params.joint_names
    joint_master: tuple[int, ...]  # index into `masters` of each joint
    wires: tuple[str, ...]         # params.wires order
    wire_path: tuple[str, ...]     # the detacher path each wire runs through ("s1", "ee")
    wire_motor: tuple[str | None, ...]  # the motor-unit motor that drives it
    points: tuple[str, ...]        # params.point_names (for `points(module)`)


@dataclass(frozen=True, slots=True)
class ModuleTruth:
    names: ModuleNames
    q_master: np.ndarray           # per master: mean of its joints' `joint_as_master`
    q_joint: np.ndarray            # per joint, its own coordinate
    joint_as_master: np.ndarray    # per joint: (value − offset) / ratio
    wire_tension_n: np.ndarray
    wire_length_m: np.ndarray      # H(q) of the true pose
    engaged: np.ndarray            # per wire: every feature from the motor to it engaged


@dataclass(frozen=True, slots=True)
class Truth:
    time_s: float
    motors: tuple[str, ...]
    motor_angle_rad: np.ndarray
    motor_velocity_rad_s: np.ndarray
    motor_torque_nm: np.ndarray
    motor_temperature_c: np.ndarray
    paths: tuple[str, ...]
    path_tension_n: np.ndarray
    path_wound_m: np.ndarray
    path_engaged: np.ndarray
    modules: dict[str, ModuleTruth]
    objects: tuple[str, ...]
    object_pos_m: np.ndarray       # (n, 3), world frame
    held: np.ndarray               # bool per object

    def module(self, name: str) -> ModuleTruth:
        try:
            return self.modules[name]
        except KeyError:
            raise KeyError(f"{name} is not attached (attached: {sorted(self.modules)})") from None


__all__ = ["ModuleNames", "ModuleTruth", "Truth"]
