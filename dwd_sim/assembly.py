"""Composing the simulated robot: the motor-unit, with whatever arm and end-effector are on it.

The world is rebuilt as an MjSpec at every attach or detach: the motor-unit
(one rotor hinge per motor), an arm fragment attached at the motor-arm
detacher, a gripper fragment attached at the arm's `ee_mount` site, and the
Wire Detach Units between them. The plant copies the state over by element
name, so the part that stays attached carries on where it was.

A Wire Detach Unit path is a slide joint `x` (wire wound onto its pulley since
attach, m), a spatial tendon from a site that the slide moves (so the tendon
is `const + x + H(q)`, H the module's own wire length) through the module's
routing sites, and the wire on that tendon: elastic and pull-only (a general
actuator with force `-k (L - L_free) - c L̇` clamped to `[-break, 0]`, no push,
zero when slack; the plant keeps `k = EA / free length` as the pose changes),
or, with `wire.axial_stiffness_n: null`, inextensible (an upper length limit
on the tendon: a rope that goes slack and stretches a fortieth or less of
the real wire, the give of a constraint that stays calm).

An engaged convex-concave feature is a mechanical lock with a little play: a
fixed tendon across it (`x − g(θ)` between a pulley and its motor's rotor,
`x_ee − x_bowden` across the arm-ee detacher) with a band of `backlash_rad`
(at the pulley radius) and hard unilateral limits at both ends (impedance
0.995, a time constant of two physics steps: about 2e6 N/m at 1 kHz, 30 times
the wire): near-rigid at either face, free inside the play. Until it engages
the band is open and the motor turns freely. `g` winds with radius growth and
is re-linearised by the plant every update period (`couplings.Couplings`).
The Bowden cable's inner wire is part of the end-effector wire's free length.

A motor is a general actuator on its rotor: the firmware's MIT law as
`t0 − kp·θ − kd·ω` (gain 1 on ctrl = t0, affine bias −kp, −kd), limited to
the firmware's torque: MuJoCo evaluates it every physics step and integrates
its damping implicitly (`plant.MitLaw`).

The fragment's ideal tension motors and its tendons are left out: the wire
tendon runs through the same routing sites, so the module's H(q) is the wire
tendon's length minus its spool segment (`spool_offset_m + x`, exactly).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dwd_sim.sim_config import SimConfig
from runtime.core.errors import ConfigError, StaleModuleError

WIRE_BREAK_N = 1000.0  # paper: Vectran wire tensile strength
ARM, EE = "arm/", "ee/"
SPOOL_MASS_KG = 1e-3   # bodies carrying a dof need a mass; the armature carries the inertia
CONTYPE_WORLD = 1
# MuJoCo's maximum impedance: a constraint as hard as the solver allows. Used for dry
# friction that sticks (MuJoCo's default 0.9 lets a slowly loaded pulley creep at a fraction
# of its friction, which hides the paper's ±16 N hysteresis), the engaged features and the
# inextensible wire. Their time constant is two physics steps, the least that stays stable.
HARD_SOLIMP = [0.9999, 0.9999, 0.001, 0.5, 2.0]
# An engaged feature: as stiff as stays calm at a 1 kHz physics step under the stiff wire on the
# continuum arm's light units, about 2e6 N/m at the pulley (0.23 mm at 450 N; at 0.999 the
# units chatter at 250-450 N on one wire). Its time constant is two physics steps.
FEATURE_SOLIMP = [0.995, 0.995, 0.001, 0.5, 2.0]
# The arm-ee feature joins two light pulleys (no rotor behind it), which halves its stiffness
# at the same impedance; 0.999 gives it about the motor-arm features' 2e6 N/m (0.1 mm at 450 N).
ARM_EE_SOLIMP = [0.999, 0.999, 0.001, 0.5, 2.0]
# An inextensible wire is a tendon length limit (impedance 0.999): under the discrete integrator
# the row is implicit and stays calm on the continuum arm's light units; it stretches a fortieth
# (continuum arm) to a hundred-and-fortieth (multi-finger gripper) of the real wire.
ROPE_SOLIMP = [0.999, 0.999, 0.001, 0.5, 2.0]
OPEN_BAND_M = 1.0e6  # a feature's band before it engages: never reached


@dataclass(frozen=True)
class ModuleFiles:
    """A generated module as the simulator sees it: manifest and MuJoCo fragment, no library."""

    name: str
    kind: str
    folder: Path
    manifest: dict

    @classmethod
    def read(cls, generated: Path, name: str) -> ModuleFiles:
        folder = Path(generated) / name
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
        except (OSError, ValueError) as exc:
            raise StaleModuleError(f"{folder}: no readable manifest ({exc}); run `make generate`"
                                   ) from None
        xml = manifest.get("mjcf")
        if manifest.get("kind") != "motor_unit" and (not xml or not (folder / xml).is_file()):
            raise StaleModuleError(f"{folder}: no MuJoCo fragment in the manifest; "
                                   "run `make generate`")
        return cls(manifest["module"], manifest["kind"], folder, manifest)

    @property
    def params(self) -> dict:
        return self.manifest["params"]

    @property
    def xml(self) -> Path:
        return self.folder / self.manifest["mjcf"]


@dataclass(frozen=True)
class WirePath:
    """One Wire Detach Unit path of the composed world (names are MuJoCo element names)."""

    name: str                 # "s0".."s5" (motor-arm slots) or "ee" (arm-ee detacher)
    spool_joint: str
    motor: str | None         # rotor driving it when engaged (motor-arm paths)
    wire: str | None          # wire tendon (and actuator, if elastic); None: Bowden slot alone
    module_wire: str | None   # the module's wire ("arm/w_a"), whose H(q) this tendon carries
    outside_length_m: float   # free wire outside the module's routing: relay (+ Bowden)
    spool_offset_m: float     # first segment's length at x = 0


@dataclass
class Layout:
    """What `compose` built, by name; ids are resolved by the plant against the model."""

    arm: ModuleFiles | None
    ee: ModuleFiles | None
    motors: tuple[str, ...]
    signs: dict[str, int]
    paths: list[WirePath] = field(default_factory=list)
    # equality name -> (kind "motor_arm" | "arm_ee", drive joint, path name)
    couplings: dict[str, tuple[str, str, str]] = field(default_factory=dict)
    objects: tuple[str, ...] = ()
    module_joints: tuple[str, ...] = ()

    def path(self, name: str) -> WirePath:
        return next(p for p in self.paths if p.name == name)


def rest_model(module: ModuleFiles) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The fragment alone at qpos0: routing-site positions in its base frame, tendon lengths.

    `mj_fwdPosition`, not `mj_kinematics`: the latter leaves every tendon length at 0.
    """
    model = mujoco.MjModel.from_xml_path(str(module.xml))
    data = mujoco.MjData(model)
    mujoco.mj_fwdPosition(model, data)
    return model, data


def _fragment(module: ModuleFiles, cfg: SimConfig | None = None) -> mujoco.MjSpec:
    """The fragment without its ideal tension motors and its tendons.

    The plant's wire tendon runs through the same routing sites, so H(q) is
    its length minus the spool segment; keeping the fragment's tendons as
    well would only double the tendon kinematics of every step. The joint stops
    keep the fragment's impedance: harder, the continuum units' 40 g chatter on
    their stops under a stiff wire (a finger preloaded by its band sinks 0.006
    rad into its stop at this one).
    """
    child = mujoco.MjSpec.from_file(str(module.xml))
    for element in [*child.actuators, *child.tendons]:
        child.delete(element)
    if cfg is not None and module.name in cfg.enforce_assumed:
        _enforce_assumed(child)
    return child


def _enforce_assumed(child: mujoco.MjSpec) -> None:
    """Tie every joint to its master's first joint, as `coupling: rigid` does (`sim config:
    joints.enforce_assumed`): the estimator's equal-angle assumption made true, to within
    the constraint's softness (about 1 mrad between the continuum arm's units bent by
    60 N of wire-tension difference, against 15 mrad free). Stiffer goes unstable at 1 kHz."""
    leaders: dict[int, tuple[str, float, float]] = {}
    coupled = {e.name for e in child.equalities}
    for numeric in child.numerics:
        if not numeric.name.startswith("dwd/joint/"):
            continue
        joint = numeric.name.removeprefix("dwd/joint/")
        master, ratio, offset = (float(numeric.data[k]) for k in range(3))
        leader = leaders.setdefault(int(master), (joint, ratio, offset))
        if leader[0] == joint or f"couple_{joint}" in coupled:
            continue
        c1 = ratio / leader[1]
        eq = child.add_equality(name=f"couple_{joint}", type=mujoco.mjtEq.mjEQ_JOINT,
                                objtype=mujoco.mjtObj.mjOBJ_JOINT, name1=joint,
                                name2=leader[0])
        eq.data[:5] = [offset - c1 * leader[2], c1, 0.0, 0.0, 0.0]
        eq.solref, eq.solimp = [0.004, 1.0], [0.99, 0.999, 0.001, 0.5, 2.0]


def _wire_path(model: mujoco.MjModel, tendon: str) -> list[tuple[str, float]]:
    """The fragment tendon's wraps in order: ("site", name) or ("pulley", divisor)."""
    t = model.tendon(tendon).id
    out = []
    for k in range(model.tendon_adr[t], model.tendon_adr[t] + model.tendon_num[t]):
        if model.wrap_type[k] == mujoco.mjtWrap.mjWRAP_PULLEY:
            out.append(("pulley", float(model.wrap_prm[k])))
        else:
            out.append(("site", mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE,
                                                  model.wrap_objid[k])))
    return out


def _offset(cfg: SimConfig) -> float:
    return cfg.wire.wound_at_attach_m + cfg.wire.relay_length_m


def _add_spool(cfg: SimConfig, radius_m: float, parent: mujoco.MjsBody, name: str,
               first_site_pos: np.ndarray) -> str:
    """A pulley's wound length as a slide joint whose site sits above the wire's first point.

    The site starts `wound_at_attach + relay` above it, so even a fully unwound
    pulley (the slide's lower limit) leaves the first segment `relay` long and
    the tendon stays `const + x + H`.
    """
    w = cfg.wire
    pos = first_site_pos + np.array([0.0, 0.0, _offset(cfg)])
    body = parent.add_body(name=f"wdu_{name}", pos=list(pos), gravcomp=1.0)  # a wheel: no weight
    body.mass, body.inertia, body.explicitinertial = SPOOL_MASS_KG, [1e-8] * 3, True
    joint = f"wdu_{name}"
    body.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                   armature=cfg.wdu.pulley_inertia_kg_m2 / radius_m ** 2,
                   frictionloss=cfg.wdu.friction_n, solimp_friction=HARD_SOLIMP,
                   solref_friction=_hard_solref(cfg),
                   limited=True, range=[-w.wound_at_attach_m, w.capacity_m - w.wound_at_attach_m])
    body.add_site(name=f"{joint}_site", size=[0.002, 0, 0])
    return joint


def _hard_solref(cfg: SimConfig) -> list[float]:
    return [2.0 * cfg.timestep_s, 1.0]


def _add_wire(spec: mujoco.MjSpec, cfg: SimConfig, name: str, spool_joint: str,
              wraps: list[tuple[str, float]], prefix: str) -> str:
    """The wire: spool site, then the module's routing (pulley branches included)."""
    tendon = spec.add_tendon(name=f"wire_{name}", width=0.0008, rgba=[0.9, 0.6, 0.1, 1])
    tendon.wrap_site(f"{spool_joint}_site")
    if wraps[0][0] == "pulley":  # branches: the motor wire runs to the common pulley first
        tendon.wrap_site(prefix + wraps[1][1])
    for kind, value in wraps:
        if kind == "pulley":
            tendon.wrap_pulley(value)
        else:
            tendon.wrap_site(prefix + value)
    if cfg.wire.axial_stiffness_n is None:  # inextensible: the free length is set once compiled
        tendon.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        tendon.range = [0.0, OPEN_BAND_M]
        tendon.solref_limit, tendon.solimp_limit = _hard_solref(cfg), ROPE_SOLIMP
        return f"wire_{name}"
    gain, bias = [0.0] * 10, [0.0] * 10  # stiffness and rest length are set once compiled
    spec.add_actuator(name=f"wire_{name}", trntype=mujoco.mjtTrn.mjTRN_TENDON,
                      target=f"wire_{name}", gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=gain,
                      biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=bias,
                      forcelimited=True, forcerange=[-WIRE_BREAK_N, 0.0])
    return f"wire_{name}"


def _feature(spec: mujoco.MjSpec, cfg: SimConfig, name: str, driven: str, drive: str,
             drive_coef: float, solimp: list[float]) -> None:
    """An open feature: the fixed tendon `driven + drive_coef·drive`, its band set at engagement."""
    tendon = spec.add_tendon(name=name)
    tendon.wrap_joint(driven, 1.0)
    tendon.wrap_joint(drive, drive_coef)
    tendon.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    tendon.range = [-OPEN_BAND_M, OPEN_BAND_M]
    tendon.solref_limit, tendon.solimp_limit = _hard_solref(cfg), solimp


def compose(cfg: SimConfig, motor_unit: ModuleFiles, arm: ModuleFiles | None,
            ee: ModuleFiles | None) -> tuple[mujoco.MjModel, Layout]:
    """Build and compile the world for this assembly (an end-effector needs an arm)."""
    if ee is not None and arm is None:
        raise ConfigError("an end-effector mounts on an arm's arm-ee detacher; attach an arm")
    mu = motor_unit.params
    radius = float(mu["winding_radius_m"])
    limit = cfg.motor.torque_limit_nm or float(mu["torque_peak_nm"])
    spec = mujoco.MjSpec()
    spec.modelname = "dwd_sim"
    spec.compiler.degree = False
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
                              "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                              "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
                              "discrete": mujoco.mjtIntegrator.mjINT_DISCRETE,
                              "RK4": mujoco.mjtIntegrator.mjINT_RK4}[cfg.integrator]
    if cfg.cone == "elliptic":
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0  # firm grasps: friction as stiff as normal contact
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1],
                            contype=CONTYPE_WORLD, conaffinity=CONTYPE_WORLD)
    unit = spec.worldbody.add_body(name="motor_unit", pos=[0, 0, cfg.mount_height_m])
    detacher = unit.add_site(name="motor_arm_detacher", size=[0.01, 0, 0])
    motors = tuple(m["name"] for m in mu["motors"])
    layout = Layout(arm, ee, motors, {m["name"]: int(m["sign"]) for m in mu["motors"]})
    for i, name in enumerate(motors):
        angle = 2 * math.pi * i / len(motors)
        body = unit.add_body(name=f"rotor_{name}",
                             pos=[0.06 * math.cos(angle), 0.06 * math.sin(angle), 0.05])
        body.mass, body.inertia, body.explicitinertial = SPOOL_MASS_KG, [1e-8] * 3, True
        body.add_joint(name=f"rotor_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                       armature=cfg.motor.rotor_inertia_kg_m2, damping=cfg.motor.viscous_nm_s_rad,
                       frictionloss=cfg.motor.coulomb_nm, solimp_friction=HARD_SOLIMP,
                       solref_friction=_hard_solref(cfg))
        spec.add_actuator(name=f"motor_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          target=f"rotor_{name}", gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                          gainprm=[1.0] + [0.0] * 9, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                          biasprm=[0.0] * 10, ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                          forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                          forcerange=[-limit, limit])
    slot_motor = {int(s["slot"]): s["motor"] for s in mu["slots"]}
    if arm is not None:
        _attach_arm(spec, cfg, radius, unit, detacher, arm, slot_motor, layout)
    if ee is not None:
        _attach_ee(spec, cfg, radius, ee, layout)
    layout.objects = tuple(o.name for o in cfg.objects)
    for k, obj in enumerate(cfg.objects):
        _add_object(spec, obj, k)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ConfigError(f"the simulated assembly does not compile: {exc}") from None
    layout.module_joints = tuple(
        model.joint(j).name for j in range(model.njnt)
        if model.joint(j).name.startswith((ARM, EE)))
    return model, layout


def _attach_arm(spec, cfg, radius, unit, detacher, arm, slot_motor, layout) -> None:
    if arm.kind != "arm":
        raise ConfigError(f"{arm.name} is a {arm.kind}, not an arm")
    rest, rest_data = rest_model(arm)
    spec.attach(_fragment(arm, cfg), prefix=ARM, site=detacher)
    for wire in arm.params["wires"]:
        slot = int(wire["slot"])
        wraps = _wire_path(rest, wire["name"])
        first = rest_data.site_xpos[rest.site(wraps[0][1]).id].copy()
        joint = _add_spool(cfg, radius, unit, f"s{slot}", first)
        tendon = _add_wire(spec, cfg, f"s{slot}", joint, wraps, ARM)
        _motor_coupling(spec, cfg, radius, layout, slot_motor, slot, joint)
        layout.paths.append(WirePath(f"s{slot}", joint, slot_motor.get(slot), tendon,
                                     ARM + wire["name"], cfg.wire.relay_length_m, _offset(cfg)))
    mount = arm.params["ee_mount"]
    slot = int(mount["wire_slot"])
    joint = _add_spool(cfg, radius, unit, f"s{slot}", np.zeros(3))
    _motor_coupling(spec, cfg, radius, layout, slot_motor, slot, joint)
    layout.paths.append(WirePath(f"s{slot}", joint, slot_motor.get(slot), None, None,
                                 cfg.wire.relay_length_m + bowden_length_m(cfg, rest, rest_data),
                                 _offset(cfg)))


def bowden_length_m(cfg: SimConfig, rest: mujoco.MjModel, rest_data: mujoco.MjData) -> float:
    """The arm's Bowden cable: as configured, else 1.2 × detacher-to-ee_mount at rest."""
    if cfg.wire.bowden_length_m is not None:
        return cfg.wire.bowden_length_m
    return 1.2 * float(np.linalg.norm(rest_data.site_xpos[rest.site("ee_mount").id]))


def _motor_coupling(spec, cfg, radius, layout: Layout, slot_motor: dict, slot: int,
                    joint: str) -> None:
    motor = slot_motor.get(slot)
    if motor is None:
        raise ConfigError(f"slot {slot} of the motor-arm detacher has no motor behind it")
    _feature(spec, cfg, f"engage_s{slot}", joint, f"rotor_{motor}",
             -layout.signs[motor] * radius, FEATURE_SOLIMP)
    layout.couplings[f"engage_s{slot}"] = ("motor_arm", f"rotor_{motor}", f"s{slot}")


def _attach_ee(spec, cfg, radius, ee: ModuleFiles, layout: Layout) -> None:
    if ee.kind != "end_effector":
        raise ConfigError(f"{ee.name} is a {ee.kind}, not an end-effector")
    rest, rest_data = rest_model(ee)
    spec.attach(_fragment(ee, cfg), prefix=EE, site=spec.site(ARM + "ee_mount"))
    (wire,) = ee.params["wires"]
    wraps = _wire_path(rest, wire["name"])
    first_site = wraps[1][1] if wraps[0][0] == "pulley" else wraps[0][1]
    first = rest_data.site_xpos[rest.site(first_site).id].copy()
    joint = _add_spool(cfg, radius, spec.body(EE + "base"), "ee", first)
    tendon = _add_wire(spec, cfg, "ee", joint, wraps, EE)
    bowden = next(p for p in layout.paths if p.wire is None)
    _feature(spec, cfg, "engage_ee", joint, bowden.spool_joint, -1.0, ARM_EE_SOLIMP)
    layout.couplings["engage_ee"] = ("arm_ee", bowden.spool_joint, "ee")
    layout.paths.append(WirePath("ee", joint, None, tendon, EE + wire["name"],
                                 bowden.outside_length_m, _offset(cfg)))


def _add_object(spec: mujoco.MjSpec, obj, k: int) -> None:
    """A free body on its own pedestal: a mocap column (static, but the plant can move it)."""
    body = spec.worldbody.add_body(name=f"object_{obj.name}", pos=[0.4 + 0.1 * k, 0.4, 0.1])
    body.add_freejoint(name=f"object_{obj.name}")
    shape = mujoco.mjtGeom.mjGEOM_BOX if obj.shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
    size = list(obj.size_m) + [0.0] * (3 - len(obj.size_m))
    body.add_geom(name=f"object_{obj.name}", type=shape, size=size, mass=obj.mass_kg,
                  friction=[obj.friction, 0.01, 0.001], condim=4, contype=CONTYPE_WORLD,
                  conaffinity=CONTYPE_WORLD, rgba=[0.8, 0.4, 0.2, 1])
    footprint = 0.7 * min(obj.size_m[:2]) if obj.shape == "box" else 0.7 * obj.size_m[0]
    pedestal = spec.worldbody.add_body(name=f"pedestal_{obj.name}", mocap=True,
                                       pos=[0.4 + 0.1 * k, 0.4, -2.0])
    pedestal.add_geom(name=f"pedestal_{obj.name}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[footprint, footprint, 1.0], contype=CONTYPE_WORLD,
                      conaffinity=CONTYPE_WORLD, rgba=[0.5, 0.5, 0.5, 1])
