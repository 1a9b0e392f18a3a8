"""The Wire Detach Unit paths of one composed world: tension, H, wire stiffness, WDU friction.

Index arrays are resolved once per composition; each method is a few numpy
operations, because the plant calls them every update period.

Stiffness: a wire is a spring of EA over its *free* length, the relay segment
plus the module's routing H(q) (plus the Bowden cable's inner wire for an
end-effector); the wound part is clamped on the pulley and does not stretch.
As the pose changes H, the plant re-sets k = EA / (outside + H(q)).

Friction: each pulley a path runs over (a Wire Detach Unit) resists with
`friction_n + friction_per_tension · T` (the paper's ±16 N band). Where a
pulley is engaged, the friction is carried by whatever it is locked to (the
motor's rotor, through the pulley radius), because MuJoCo's dry friction
sticks better on the heavy rotor than on the light pulley: the creep speed
of a regularised friction scales with the inverse inertia of its dof.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dwd_sim.as_built import ea_scale, friction_scale, wire_name
from dwd_sim.assembly import Layout
from dwd_sim.couplings import Couplings
from dwd_sim.sim_config import SimConfig

_LIMIT_TENDON = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)


class WirePaths:
    """Every path of a layout (index order = `layout.paths`); `wired` are those with a wire."""

    def __init__(self, cfg: SimConfig, model: mujoco.MjModel, layout: Layout) -> None:
        self.cfg = cfg
        paths = layout.paths
        self.names = tuple(p.name for p in paths)
        self.index = {name: i for i, name in enumerate(self.names)}
        self.spool_q = np.array([model.joint(p.spool_joint).qposadr[0] for p in paths], dtype=int)
        self.spool_v = np.array([model.joint(p.spool_joint).dofadr[0] for p in paths], dtype=int)
        self.wired = np.array([i for i, p in enumerate(paths) if p.wire is not None], dtype=int)
        self.tendon = np.array([model.tendon(paths[i].wire).id for i in self.wired], dtype=int)
        self.rigid = cfg.wire.axial_stiffness_n is None
        self.act = np.array([] if self.rigid else [model.actuator(paths[i].wire).id
                                                   for i in self.wired], dtype=int)
        self.offset = np.array([paths[i].spool_offset_m for i in self.wired])
        self.outside = np.array([paths[i].outside_length_m for i in self.wired])
        self.module_wire = tuple(paths[i].module_wire for i in self.wired)
        # as built (dwd_sim.as_built): each wire's EA, each unit's and gearbox's friction
        ea = cfg.wire.axial_stiffness_n or 0.0
        self.ea_n = [ea * ea_scale(cfg, wire_name(layout, w)) for w in self.module_wire]
        self._fric_scale = [friction_scale(cfg, f"wdu/{n}") for n in self.names]
        self.bowden = next((i for i, p in enumerate(paths) if p.wire is None), None)
        self.ee = self.index.get("ee")
        self.free_m = np.zeros(len(self.wired))  # the wire's unstretched extent of `L`
        self._row_of_tendon = np.full(model.ntendon, -1, dtype=int)
        self._row_of_tendon[self.tendon] = np.arange(len(self.tendon))
        self._routes: tuple[int, list[tuple[int, int, float, float]]] | None = None
        rotor_dofs = {int(model.jnt_dofadr[model.joint(f"rotor_{m}").id]) for m in layout.motors}
        self._fric_dofs = sorted(set(self.spool_v.tolist()) | rotor_dofs)
        gearbox = {int(model.jnt_dofadr[model.joint(f"rotor_{m}").id]):
                   cfg.motor.coulomb_nm * friction_scale(cfg, f"gearbox/{m}")
                   for m in layout.motors}
        self._fric_base = [gearbox.get(d, 0.0) for d in self._fric_dofs]
        # views into MuJoCo's arrays and plain-int indices: the hot loops below touch a handful
        # of entries, where Python floats beat numpy's per-call overhead
        self._frictionloss = model.dof_frictionloss
        self._biasprm = model.actuator_biasprm
        acts = self.act.tolist() if not self.rigid else [-1] * len(self.wired)
        self._wire_act = list(zip(self.wired.tolist(), acts, strict=True))
        self._hot = list(zip(self.tendon.tolist(), acts, self.spool_q[self.wired].tolist(),
                             self.offset.tolist(), self.outside.tolist(), strict=True))

    # ------------------------------------------------------------------ geometry

    def tendon_length(self, data: mujoco.MjData) -> np.ndarray:
        """The wired paths' tendons: `offset + x + H(q)`."""
        return data.ten_length[self.tendon]

    def module_length(self, data: mujoco.MjData) -> np.ndarray:
        """H(q) of every wired path, from MuJoCo's own tendon kinematics (true pose)."""
        return data.ten_length[self.tendon] - self.offset - data.qpos[self.spool_q[self.wired]]

    def free_length(self, data: mujoco.MjData) -> np.ndarray:
        """The free wire each wired path stretches over: outside + H(q)."""
        return self.outside + self.module_length(data)

    # ------------------------------------------------------------------ forces

    def tension(self, data: mujoco.MjData, bowden_carries: bool) -> np.ndarray:
        """Tension through every path's pulley (N); the Bowden path carries the gripper's."""
        return np.array(self.tension_list(data, bowden_carries))

    def tension_list(self, data: mujoco.MjData, bowden_carries: bool) -> list[float]:
        """`tension` as plain floats (the plant's every-period friction update)."""
        if not self.rigid:
            out = [0.0] * len(self.names)
            force = data.actuator_force
            for i, a in self._wire_act:
                out[i] = -force[a]
            if self.bowden is not None and self.ee is not None and bowden_carries:
                out[self.bowden] = out[self.ee]
            return out
        return self._rigid_tension(data, bowden_carries).tolist()

    def _rigid_tension(self, data: mujoco.MjData, bowden_carries: bool) -> np.ndarray:
        """An inextensible wire's tension is the force of its tendon's length limit."""
        out = np.zeros(len(self.names))
        n = data.nefc
        rows = np.nonzero(data.efc_type[:n] == _LIMIT_TENDON)[0]
        which = self._row_of_tendon[data.efc_id[rows]]
        keep = which >= 0
        out[self.wired[which[keep]]] = data.efc_force[rows[keep]]
        if self.bowden is not None and self.ee is not None and bowden_carries:
            out[self.bowden] = out[self.ee]
        return out

    def set_free(self, model: mujoco.MjModel, free_m: np.ndarray) -> None:
        """Set each wire's unstretched length (an inextensible wire: its tendon's upper limit)."""
        self.free_m[:] = free_m
        if self.rigid:
            model.tendon_range[self.tendon, 0] = 0.0
            model.tendon_range[self.tendon, 1] = free_m

    def refresh_stiffness(self, data: mujoco.MjData) -> None:
        """k = EA / free length at the present pose, as `-k (L - free) - k·t·L̇`."""
        if self.rigid:
            return
        ea, loss = self.ea_n, self.cfg.wire.loss_time_s
        length, qpos, prm, free = data.ten_length, data.qpos, self._biasprm, self.free_m
        for k, (t, a, q, offset, outside) in enumerate(self._hot):
            stiffness = ea[k] / (outside + length[t] - offset - qpos[q])
            prm[a, 0] = stiffness * free[k]
            prm[a, 1] = -stiffness
            prm[a, 2] = -stiffness * loss

    def refresh_friction(self, model: mujoco.MjModel, data: mujoco.MjData,
                         couplings: Couplings, layout: Layout, tension: list[float]) -> None:
        """Each pulley's friction at its tension, on the dof its pulley is locked to."""
        if self._routes is None or self._routes[0] != couplings.version:
            self._routes = self._route(model, couplings, layout)
        f0, mu = self.cfg.wdu.friction_n, self.cfg.wdu.friction_per_tension
        qpos, total = data.qpos, list(self._fric_base)
        for (where, q, c1, c2), t, scale in zip(self._routes[1], tension, self._fric_scale,
                                                strict=True):
            f = (f0 + mu * t) * scale
            if q >= 0:  # locked to a rotor: a torque through the winding radius now
                f *= abs(c1 + 2.0 * c2 * qpos[q])
            total[where] += f
        out = self._frictionloss
        for where, value in zip(self._fric_dofs, total, strict=True):
            out[where] = value

    def _route(self, model: mujoco.MjModel, couplings: Couplings,
               layout: Layout) -> tuple[int, list[tuple[int, int, float, float]]]:
        """Per path: (index into the friction dofs, and for a rotor its qpos and winding curve)."""
        where = {d: k for k, d in enumerate(self._fric_dofs)}
        routes = []
        for name in self.names:
            root = name
            if name == "ee" and couplings.engaged("engage_ee") and self.bowden is not None:
                root = self.names[self.bowden]  # locked to the Bowden pulley: follow the chain
            coupling = f"engage_{root}"
            if root != "ee" and couplings.engaged(coupling):
                rotor = model.joint(layout.couplings[coupling][1])
                q, c1, c2 = couplings.winding_curve(root)
                routes.append((where[int(rotor.dofadr[0])], q, c1, c2))
            else:
                routes.append((where[int(self.spool_v[self.index[root]])], -1, 0.0, 0.0))
        return couplings.version, routes
