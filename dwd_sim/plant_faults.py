"""Fault hooks of the physical robot: loads a hand puts on it, a wire that slips or breaks.

For the fault-injection suite (`dwd bench faults`, tests/test_faults*.py);
the operator's side is `bus.world` (`SimWorld.pull`, `load_joint`, `release`,
`slip_wire`, `break_wire`, `repair_wire`). Nothing here is seen by the
controller except through what the motors then report:

- a load: an external force (and torque) on a module's link, at its centre of
  mass, in world coordinates (MuJoCo's `xfrc_applied`), or a generalised force
  on one of its joints (`qfrc_applied`: N m on a hinge, N on a slide). It
  stays until released, across attaches;
- a slip: the wire's unstretched length grows by `metres` (its anchor slid;
  negative: it shortened), at once;
- a break: the wire goes slack for good (its unstretched length becomes far
  longer than any path), until `repair` ties it again at its present length
  with a fresh wire's slack.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from runtime.core.errors import RefusedCommand

BROKEN_EXTRA_M = 1.0e3  # a broken wire's unstretched length beyond its path: never taut again


@dataclass
class PlantFaults:
    """The loads in force, by MuJoCo element name (they are re-applied to every new world)."""

    body_loads: dict[str, np.ndarray] = field(default_factory=dict)  # body -> 6 (force, torque)
    joint_loads: dict[str, float] = field(default_factory=dict)  # joint -> generalised force

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write the loads into `data` (after a recomposition, or when they change)."""
        data.xfrc_applied[:] = 0.0
        data.qfrc_applied[:] = 0.0
        for body, wrench in self.body_loads.items():
            try:
                data.xfrc_applied[model.body(body).id] = wrench
            except KeyError:
                continue  # its module is off the robot now
        for joint, value in self.joint_loads.items():
            try:
                data.qfrc_applied[model.joint(joint).dofadr[0]] = value
            except KeyError:
                continue

    def release(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.body_loads.clear()
        self.joint_loads.clear()
        self.apply(model, data)


def element(prefixes: dict[str, str], module: str, name: str, what: str,
            model: mujoco.MjModel, kind: mujoco.mjtObj) -> str:
    """The world's name of a module's link or joint ("arm/link2"); refused if not there."""
    prefix = prefixes.get(module)
    if prefix is None:
        on = ", ".join(prefixes) or "nothing"
        raise RefusedCommand(f"{module} is not on the simulated robot (attached: {on})")
    full = prefix + name
    if mujoco.mj_name2id(model, kind, full) < 0:
        raise RefusedCommand(f"{module} has no {what} {name!r}")
    return full


def _prefixes(plant) -> dict[str, str]:
    from dwd_sim.assembly import ARM, EE

    out = {}
    if plant.arm is not None:
        out[plant.arm] = ARM
    if plant.end_effector is not None:
        out[plant.end_effector] = EE
    return out


def pull(plant, module: str, link: str, force_n, torque_nm=(0.0, 0.0, 0.0)) -> None:
    """A hand pulls on a module's link: force (N) and torque (N m) in world coordinates."""
    body = element(_prefixes(plant), module, link, "link", plant.model, mujoco.mjtObj.mjOBJ_BODY)
    wrench = np.concatenate([np.asarray(force_n, float), np.asarray(torque_nm, float)])
    if wrench.shape != (6,) or not np.isfinite(wrench).all():
        raise ValueError(f"pull: force and torque must be 3 finite numbers each, got {wrench}")
    plant.faults.body_loads[body] = wrench
    plant.faults.apply(plant.model, plant.data)


def load_joint(plant, module: str, joint: str, value: float) -> None:
    """A generalised force on one of a module's joints (N m on a hinge, N on a slide)."""
    name = element(_prefixes(plant), module, joint, "joint", plant.model,
                   mujoco.mjtObj.mjOBJ_JOINT)
    if not np.isfinite(value):
        raise ValueError(f"load_joint: {value} is not a force")
    plant.faults.joint_loads[name] = float(value)
    plant.faults.apply(plant.model, plant.data)


def _wire_path(plant, module: str, wire: str) -> tuple[int, str]:
    """(index among the wired paths, path name) of a module's wire."""
    prefix = _prefixes(plant).get(module)
    if prefix is None:
        raise RefusedCommand(f"{module} is not on the simulated robot")
    paths = plant.paths
    try:
        k = paths.module_wire.index(prefix + wire)
    except ValueError:
        raise RefusedCommand(f"{module} has no wire {wire!r}") from None
    return k, paths.names[paths.wired[k]]


def _set_free(plant, name: str, free_m: float) -> None:
    plant._free[name] = free_m
    paths = plant.paths
    paths.set_free(plant.model, np.array([plant._free[paths.names[i]] for i in paths.wired]))


def slip(plant, module: str, wire: str, metres: float) -> None:
    """The wire's anchor slides: its unstretched length grows by `metres` (negative: shrinks)."""
    _, name = _wire_path(plant, module, wire)
    _set_free(plant, name, plant._free[name] + float(metres))


def break_wire(plant, module: str, wire: str) -> None:
    """The wire parts: slack for good, whatever the motor winds, until `repair`."""
    _, name = _wire_path(plant, module, wire)
    _set_free(plant, name, plant._free[name] + BROKEN_EXTRA_M)


def repair(plant, module: str, wire: str) -> None:
    """A new wire, tied at the present path length with a fresh wire's slack."""
    k, name = _wire_path(plant, module, wire)
    length = float(plant.paths.tendon_length(plant.data)[k])
    _set_free(plant, name, length + plant.cfg.wire.slack_at_attach_m)
