"""Ground truth: what really happened in the simulated world, for recording and benchmarks.

Never for the controller. Arrays with a public name mapping, in the orders the
generated modules' manifests use, so a recorder or a benchmark can put truth
beside estimate without knowing MuJoCo's names:

- motors in motor-unit manifest order (`Truth.motors`): true shaft angle
  (multi-turn, before quantisation and latency), velocity, the torque the motor
  applied in the last physics step, winding temperature;
- Wire Detach Unit paths (`Truth.paths`, "s0".."s5" and "ee"): tension through
  the pulley, wire wound since attach, feature engaged;
- per attached module (`Truth.modules[name]`, a `ModuleTruth`): every joint
  in `params.joint_names` order, each joint in its master's coordinate
  ((value − offset) / ratio, the equal-angle check), the masters as the mean
  of their joints in that coordinate, and per wire in manifest order its
  tension, H(q) of the true pose and whether its path to the motor is engaged;
- objects: position (world frame) and whether the gripper holds it.

`TruthIndex` resolves every id once per composition; `read` is then a handful
of numpy gathers (`dwd sim characterise` reports its cost per call).
`points(module)` (dearer: call it at display rates) gives the true 3×n
positions of the generated `points` function's points, same order and frame.

Positions (joints, H, object positions, points) are the current state;
tensions, torques and contacts are what MuJoCo computed at the start of the
last physics step (0.5 ms old by default).
"""

from __future__ import annotations

import mujoco
import numpy as np

from dwd_sim.assembly import ARM, EE, Layout, ModuleFiles
from dwd_sim.scene import HeldIndex
from dwd_sim.truth_types import ModuleNames, ModuleTruth, Truth
from dwd_sim.wire_paths import WirePaths


class _ModuleIndex:
    """Ids of one module's joints, wires and points in the composed model."""

    def __init__(self, model: mujoco.MjModel, files: ModuleFiles, prefix: str, layout: Layout,
                 paths: WirePaths, motor_of_slot: dict[int, str | None]) -> None:
        params = files.params
        joints = tuple(params["joint_names"])
        adr, master, ratio, offset = [], [], [], []
        for j in joints:
            adr.append(model.jnt_qposadr[model.joint(prefix + j).id])
            index, r, o = model.numeric(prefix + "dwd/joint/" + j).data
            master.append(int(index))
            ratio.append(r)
            offset.append(o)
        masters = tuple(m["name"] for m in params["masters"])
        wires = tuple(w["name"] for w in params["wires"])
        wired = {paths.module_wire[k]: k for k in range(len(paths.wired))}
        self.wire_row = np.array([wired[prefix + w] for w in wires], dtype=int)
        self.wire_path_index = paths.wired[self.wire_row]
        wire_path = tuple(paths.names[i] for i in self.wire_path_index)
        if prefix == ARM:
            motor = tuple(motor_of_slot.get(int(w["slot"])) for w in params["wires"])
        else:
            bowden = layout.paths[paths.bowden] if paths.bowden is not None else None
            motor = (None if bowden is None else bowden.motor,) * len(wires)
        self.names = ModuleNames(files.name, files.kind, masters, joints, tuple(master), wires,
                                 wire_path, motor, tuple(params["point_names"]))
        self.qpos_adr = np.array(adr, dtype=int)
        self.master = np.array(master, dtype=int)
        self.ratio, self.offset = np.array(ratio), np.array(offset)
        self.count = np.bincount(self.master, minlength=len(masters)).astype(float)
        # the features a wire's path crosses on its way to the motor (an end-effector's: two)
        via = [paths.bowden if p == "ee" else i for p, i in zip(
            wire_path, self.wire_path_index.tolist(), strict=True)]
        self.feature_paths = (self.wire_path_index, np.array(via, dtype=int))
        self.base = model.body(prefix + "base").id
        body, site = [], []  # a point is a link origin (a body) or a routing point (a site)
        for name in params["point_names"]:
            owner, rest = name.split(".", 1)
            if rest == "origin":
                body.append(model.body(prefix + owner).id)
                site.append(-1)
            else:
                b, k = rest.split(".")
                body.append(-1)
                site.append(model.site(f"{prefix}{owner}_{b}_{k}").id)
        self.is_body = np.array(body) >= 0
        self.point_body = np.maximum(body, 0)
        self.point_site = np.maximum(site, 0)

    def read(self, data: mujoco.MjData, tension: np.ndarray, length: np.ndarray,
             path_engaged: np.ndarray) -> ModuleTruth:
        """This module's truth; `length` is H of every wired path (WirePaths.wired order)."""
        q = data.qpos[self.qpos_adr]
        as_master = (q - self.offset) / self.ratio
        q_master = np.bincount(self.master, weights=as_master,
                               minlength=len(self.count)) / self.count
        own, via = self.feature_paths
        return ModuleTruth(self.names, q_master, q, as_master, tension[own],
                           length[self.wire_row], path_engaged[own] & path_engaged[via])

    def points(self, data: mujoco.MjData) -> np.ndarray:
        """3 × n, in the module's frame (its `base` body), as the generated `points`."""
        world = np.where(self.is_body[:, None], data.xpos[self.point_body],
                         data.site_xpos[self.point_site])
        rot = data.xmat[self.base].reshape(3, 3)
        return rot.T @ (world - data.xpos[self.base]).T


class TruthIndex:
    """Everything `Truth` reads, resolved for one composed model."""

    def __init__(self, model: mujoco.MjModel, layout: Layout, paths: WirePaths,
                 motor_unit: ModuleFiles) -> None:
        self.layout, self.paths = layout, paths
        self.motors = layout.motors  # manifest order
        self.rotor_q = np.array([model.joint(f"rotor_{n}").qposadr[0] for n in self.motors])
        self.rotor_v = np.array([model.joint(f"rotor_{n}").dofadr[0] for n in self.motors])
        self.motor_act = np.array([model.actuator(f"motor_{n}").id for n in self.motors])
        slots = {int(s["slot"]): s["motor"] for s in motor_unit.params["slots"]}
        self.modules: dict[str, _ModuleIndex] = {}
        for files, prefix in ((layout.arm, ARM), (layout.ee, EE)):
            if files is not None:
                self.modules[files.name] = _ModuleIndex(model, files, prefix, layout, paths,
                                                        slots)
        self.objects = layout.objects
        self.object_body = np.array([model.body(f"object_{n}").id for n in self.objects],
                                    dtype=int)
        self.path_feature = [f"engage_{p}" for p in paths.names]
        self.held = HeldIndex(model, self.objects)
        self._segments(model)

    def _segments(self, model: mujoco.MjModel) -> None:
        """Each wired path's module part as (site, site, 1/divisor) segments, for H(q) now.

        The wire tendon is `spool site → routing sites`, pulleys opening branches; its
        first segment is the spool's (`offset + x`), the rest is the module's H.
        """
        first, second, weight, owner = [], [], [], []
        for k, t in enumerate(self.paths.tendon):
            previous, divisor, skip = None, 1.0, True
            for w in range(model.tendon_adr[t], model.tendon_adr[t] + model.tendon_num[t]):
                if model.wrap_type[w] == mujoco.mjtWrap.mjWRAP_PULLEY:
                    previous, divisor = None, float(model.wrap_prm[w])
                    continue
                site = int(model.wrap_objid[w])
                if previous is not None:
                    if skip:
                        skip = False
                    else:
                        first.append(previous)
                        second.append(site)
                        weight.append(1.0 / divisor)
                        owner.append(k)
                previous = site
        self._seg_ends = np.array([second, first], dtype=int)  # one gather for both ends
        self._seg_w, self._seg_owner = np.array(weight), np.array(owner, dtype=int)

    def module_length(self, data: mujoco.MjData) -> np.ndarray:
        """H(q) of every wired path from the site positions (needs `mj_kinematics` only)."""
        ends = data.site_xpos[self._seg_ends]
        d = ends[0] - ends[1]
        seg = np.sqrt((d * d).sum(axis=1)) * self._seg_w
        return np.bincount(self._seg_owner, weights=seg, minlength=len(self.paths.tendon))

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, tension: np.ndarray,
             engaged: dict[str, bool], temperature_c: np.ndarray) -> Truth:
        """Truth now; `temperature_c` in manifest motor order."""
        h = self.module_length(data)
        path_engaged = np.array([engaged.get(f, False) for f in self.path_feature], dtype=bool)
        modules = {name: ix.read(data, tension, h, path_engaged)
                   for name, ix in self.modules.items()}
        return Truth(
            float(data.time), self.motors, data.qpos[self.rotor_q], data.qvel[self.rotor_v],
            data.actuator_force[self.motor_act], temperature_c, self.paths.names, tension,
            data.qpos[self.paths.spool_q], path_engaged, modules, self.objects,
            data.xpos[self.object_body], self.held.held(data))

    def points(self, data: mujoco.MjData, module: str) -> np.ndarray:
        try:
            ix = self.modules[module]
        except KeyError:
            raise KeyError(f"{module} is not attached (attached: {sorted(self.modules)})") from None
        return ix.points(data)
