"""Objects to grasp: where they stand, and whether the gripper holds one.

Each object is a free body on a pedestal (a mocap column). It is placed where the
gripper's `grasp` site would be with the arm at the object's configured pose
(the master values in the sim config, mapped to every physical joint through
the fragment's `dwd/joint/*` data) and the gripper open, so grasp, lift and
release can be shown from a known start. An object without a pose for the
attached arm is parked on the floor out of reach.

Held means the object moves with the gripper: it touches at least two of the
gripper's geoms and nothing else (not its pedestal, not the floor).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from dwd_sim.assembly import ARM, EE
from dwd_sim.sim_config import ObjectSim
from runtime.core.errors import ConfigError

PEDESTAL_HALF_HEIGHT_M = 1.0  # as built in assembly._add_object
PARK = np.array([0.4, 0.4])


def _text(model: mujoco.MjModel, name: str) -> str:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        raise ConfigError(f"the simulated model lacks custom text '{name}'; run `make generate`")
    adr, size = model.text_adr[i], model.text_size[i]
    return bytes(model.text_data[adr:adr + size]).split(b"\0", 1)[0].decode()


def arm_pose_qpos(model: mujoco.MjModel, qpos: np.ndarray, arm: str,
                  pose: dict[str, float]) -> None:
    """Write an arm pose given by master values into `qpos` (every unit, ratio and offset)."""
    masters = _text(model, ARM + "dwd/masters").split()
    unknown = sorted(set(pose) - set(masters))
    if unknown or len(pose) != len(masters):
        raise ConfigError(f"sim config: an object pose for {arm} needs exactly the masters "
                          f"{masters}; got {sorted(pose)}")
    values = [float(pose[name]) for name in masters]
    for j in range(model.njnt):
        name = model.joint(j).name
        if not name.startswith(ARM):
            continue
        index, ratio, offset = model.numeric(ARM + "dwd/joint/" + name[len(ARM):]).data
        qpos[model.jnt_qposadr[j]] = ratio * values[int(index)] + offset


def place_objects(model: mujoco.MjModel, data: mujoco.MjData, objects: Sequence[ObjectSim],
                  arm: str | None, ee: str | None) -> None:
    """Set each object's free joint (at rest) and move its pedestal under it."""
    scratch = mujoco.MjData(model)
    for k, obj in enumerate(objects):
        pose = obj.at.get(arm) if arm is not None and ee is not None else None
        half_height = obj.size_m[2] if obj.shape == "box" else obj.size_m[1]
        if pose is None:
            where = np.array([PARK[0] + 0.1 * k, PARK[1], half_height])
            pedestal_top = -1.0  # out of the way, under the floor
        else:
            scratch.qpos[:] = model.qpos0
            arm_pose_qpos(model, scratch.qpos, arm, pose)
            mujoco.mj_kinematics(model, scratch)
            where = scratch.site_xpos[model.site(EE + "grasp").id].copy()
            pedestal_top = where[2] - half_height
        joint = model.joint(f"object_{obj.name}")
        q, v = joint.qposadr[0], joint.dofadr[0]
        data.qpos[q:q + 7] = [*where, 1.0, 0.0, 0.0, 0.0]
        data.qvel[v:v + 6] = 0.0
        mocap = model.body_mocapid[model.body(f"pedestal_{obj.name}").id]
        data.mocap_pos[mocap] = [where[0], where[1], pedestal_top - PEDESTAL_HALF_HEIGHT_M]
    mujoco.mj_forward(model, data)


class HeldIndex:
    """Which bodies are the gripper's and which are the objects', for `held` at every read."""

    def __init__(self, model: mujoco.MjModel, objects: Sequence[str]) -> None:
        self.objects = tuple(objects)
        self.grip = {b for b in range(model.nbody) if model.body(b).name.startswith(EE)}
        self.body = [model.body(f"object_{n}").id for n in self.objects]
        self.geom_body = model.geom_bodyid

    def held(self, data: mujoco.MjData) -> np.ndarray:
        """Per object: touching at least two gripper geoms and nothing that is not the gripper.

        A loop over the contacts in plain Python: there are a few dozen at most, and
        numpy's per-call cost would exceed the work.
        """
        n = data.ncon
        if n == 0 or not self.body:
            return np.zeros(len(self.objects), dtype=bool)
        geom = data.contact.geom[:n]
        touching: dict[int, set[int]] = {b: set() for b in self.body}
        other: set[int] = set()
        grip = self.grip
        for (g1, g2), (b1, b2) in zip(geom.tolist(), self.geom_body[geom].tolist(), strict=True):
            for mine, partner, partner_body in ((b1, g2, b2), (b2, g1, b1)):
                if mine in touching:
                    if partner_body in grip:
                        touching[mine].add(partner)
                    else:
                        other.add(mine)
        return np.array([len(touching[b]) >= 2 and b not in other for b in self.body])


def held_objects(model: mujoco.MjModel, data: mujoco.MjData,
                 objects: Sequence[str]) -> dict[str, bool]:
    """Per object: touching at least two gripper geoms and nothing that is not the gripper."""
    index = HeldIndex(model, objects)
    return dict(zip(index.objects, index.held(data).tolist(), strict=True))
