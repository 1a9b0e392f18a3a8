"""The simulated robot as built: the plant perturbed away from its description, seeded.

A lab's robot is built to tolerances; the estimator is built from the
description. This module draws, for one robot (`as_built.seed`), how far each
part of the plant is off its description, within the tolerances of the sim
config's `as_built:` section (sourced in `default_sim.yaml`), and offers them
to the few places the plant is assembled:

- the module fragments (`perturb_fragment`): routing points (the winding
  point, the wire's first point at the detacher, too), link lengths, joint
  offsets (both stops of a joint turned together: the calibration pose),
  masses, centres of mass;
- the Wire Detach Unit paths: each pulley's winding radius (`radius_m`), its
  friction band and each gearbox's dry friction (`friction_scale`), each
  wire's EA (`ea_scale`) and its length at attach (`length_offset_m`);
- the whole robot (`effective`): the feedback latency, the radius growth.

Every draw is uniform within ± its tolerance (a range for the friction scale
and the latency) and depends only on (seed, what is drawn, its name): the same
robot whichever modules are attached and in whatever order. `as_built: none`
(or `--exact-model`) is the description itself, for studies. The runtime
never sees any of it: it reads only the generated manifests.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from runtime.core.errors import ConfigError

if TYPE_CHECKING:
    import mujoco

    from dwd_sim.sim_config import SimConfig

SCALARS = ("routing_point_m", "link_length", "joint_offset", "winding_radius", "radius_growth",
           "mass", "com", "wire_ea", "wire_length_m")
RANGES = ("friction_scale", "feedback_latency_s")
_MAX = {"routing_point_m": 0.01, "link_length": 0.2, "joint_offset": 0.2,
        "winding_radius": 0.2, "radius_growth": 0.9, "mass": 0.9, "com": 0.9, "wire_ea": 0.9,
        "wire_length_m": 0.02, "friction_scale": 10.0, "feedback_latency_s": 0.1}


@dataclass(frozen=True, slots=True)
class AsBuiltSpec:
    """One robot's seed and the tolerances its parts are drawn within."""

    seed: int
    routing_point_m: float       # every routing point, the length of its displacement
    link_length: float           # share of each link's offset from its parent
    joint_offset: float          # share of each joint's range, both stops together
    winding_radius: float        # share of each pulley's radius
    radius_growth: float         # share of the radius growth per radian (wraps per layer)
    mass: float                  # share of each link's mass (its inertia with it)
    com: float                   # share of each link's centre-of-mass distance, per axis
    wire_ea: float               # share of each wire's EA
    wire_length_m: float         # each wire's length at attach
    friction_scale: tuple[float, float]      # × each WDU's band and each gearbox's friction
    feedback_latency_s: tuple[float, float]  # the motors' sampling-to-reply latency
    applied: bool = False        # `effective` has put the whole-robot draws into the config


def parse_as_built(raw: Any) -> AsBuiltSpec | None:
    """The sim config's `as_built` section (None, "none" or false: the exact model)."""
    if raw is None or raw is False or (isinstance(raw, str) and raw.lower() == "none"):
        return None
    if not isinstance(raw, Mapping):
        raise ConfigError(f"sim config: as_built must be a mapping or none, got {raw!r}")
    seed = raw.get("seed")
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 32:
        raise ConfigError(f"sim config: as_built.seed must be an integer in [0, 2^32) or null "
                          f"(the exact model), got {seed!r}")
    values: dict[str, Any] = {}
    for key in SCALARS:
        v = raw.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= _MAX[key]:
            raise ConfigError(f"sim config: as_built.{key} must be a number in "
                              f"[0, {_MAX[key]}], got {v!r}")
        values[key] = float(v)
    for key in RANGES:
        v = raw.get(key)
        if (not isinstance(v, list) or len(v) != 2
                or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
                or not 0 <= v[0] <= v[1] <= _MAX[key]):
            raise ConfigError(f"sim config: as_built.{key} must be [low, high] with "
                              f"0 <= low <= high <= {_MAX[key]}, got {v!r}")
        values[key] = (float(v[0]), float(v[1]))
    return AsBuiltSpec(seed=seed, **values)


@lru_cache(maxsize=65536)
def _draw(seed: int, key: str) -> float:
    """Uniform in [−1, 1], fixed by (seed, key) alone (64 bits of its SHA-256)."""
    digest = hashlib.sha256(f"{seed}/{key}".encode()).digest()
    return int.from_bytes(digest[:8], "little") / 2.0 ** 63 - 1.0


def _within(spec: AsBuiltSpec, key: str, span: tuple[float, float]) -> float:
    lo, hi = span
    return lo + (hi - lo) * 0.5 * (1.0 + _draw(spec.seed, key))


# --------------------------------------------------------------------- per part

def radius_m(cfg: SimConfig, nominal_m: float, path: str) -> float:
    """The winding radius of the motor-unit's pulley of path `path` ("s0".."s5", "ee")."""
    s = cfg.as_built
    return nominal_m if s is None else nominal_m * (1.0 + s.winding_radius
                                                    * _draw(s.seed, f"radius/{path}"))


def friction_scale(cfg: SimConfig, what: str) -> float:
    """× the friction of one Wire Detach Unit ("wdu/s0") or one gearbox ("gearbox/m1")."""
    s = cfg.as_built
    return 1.0 if s is None else _within(s, f"friction/{what}", s.friction_scale)


def ea_scale(cfg: SimConfig, wire: str) -> float:
    """× the EA of a module's wire ("rigid_arm/w_a", `wire_name`)."""
    s = cfg.as_built
    return 1.0 if s is None else 1.0 + s.wire_ea * _draw(s.seed, f"ea/{wire}")


def length_offset_m(cfg: SimConfig, wire: str) -> float:
    """How much longer (m) a module's wire ("rigid_arm/w_a") is at attach than described."""
    s = cfg.as_built
    return 0.0 if s is None else s.wire_length_m * _draw(s.seed, f"length/{wire}")


def wire_name(layout: Any, element: str | None) -> str:
    """"rigid_arm/w_a" for the plant's element "arm/w_a" (`assembly.Layout`'s modules)."""
    if element is None:
        return ""
    where, _, wire = element.partition("/")
    module = layout.arm if where == "arm" else layout.ee
    return f"{module.name}/{wire}"


def effective(cfg: SimConfig) -> SimConfig:
    """The whole-robot draws put into the config: feedback latency and radius growth."""
    s = cfg.as_built
    if s is None or s.applied:
        return cfg
    latency = _within(s, "latency", s.feedback_latency_s)
    growth = 1.0 + s.radius_growth * _draw(s.seed, "growth")
    # growth per radian = d²/(2π·w): fewer wraps per layer (a narrower effective width) grow faster
    wire = dataclasses.replace(cfg.wire, pulley_width_m=cfg.wire.pulley_width_m / growth)
    motor = dataclasses.replace(cfg.motor, feedback_latency_s=latency)
    return dataclasses.replace(cfg, wire=wire, motor=motor,
                               as_built=dataclasses.replace(s, applied=True))


# --------------------------------------------------------------------- geometry

def is_routing_site(name: str) -> bool:
    """A wire's routing point (`dwd_codegen.mjcf.site_name`: "<wire>_b<branch>_p<point>")."""
    head, _, point = name.rpartition("_p")
    return bool(head) and point.isdigit() and "_b" in head


def site_shift_m(cfg: SimConfig, module: str, site: str) -> np.ndarray:
    """A routing point's displacement in its link's frame, up to the tolerance in length."""
    s = cfg.as_built
    if s is None:
        return np.zeros(3)
    v = np.array([_draw(s.seed, f"site/{module}/{site}/{a}") for a in "xyz"])
    return s.routing_point_m * v / max(1.0, float(np.linalg.norm(v)))


def perturb_fragment(spec: mujoco.MjSpec, module: str, cfg: SimConfig | None) -> mujoco.MjSpec:
    """This module's fragment (before it is attached) moved to the as-built robot's geometry."""
    s = None if cfg is None else cfg.as_built
    if s is None:
        return spec
    for site in spec.sites:
        if is_routing_site(site.name):
            site.pos = np.asarray(site.pos) + site_shift_m(cfg, module, site.name)
    for body in spec.bodies:
        name = body.name
        if not name or name in ("world", "base"):
            continue
        key = f"{module}/{name}"
        body.pos = np.asarray(body.pos) * (1.0 + s.link_length * _draw(s.seed, f"link/{key}"))
        if body.mass > 0.0:
            scale = 1.0 + s.mass * _draw(s.seed, f"mass/{key}")
            body.mass = body.mass * scale
            body.inertia = np.asarray(body.inertia) * scale
            ipos = np.asarray(body.ipos)
            reach = float(np.linalg.norm(ipos))
            body.ipos = ipos + s.com * reach * np.array([_draw(s.seed, f"com/{key}/{a}")
                                                         for a in "xyz"])
    for joint in spec.joints:
        lo, hi = (float(v) for v in joint.range)
        if not joint.name or not math.isfinite(hi - lo) or hi <= lo:
            continue
        shift = _joint_shift(s, module, joint.name, lo, hi)
        joint.range = [lo + shift, hi + shift]
    return spec


def _joint_shift(s: AsBuiltSpec, module: str, joint: str, lo: float, hi: float) -> float:
    """Both stops' shift (rad or m): a share of the joint's range."""
    return s.joint_offset * (float(hi) - float(lo)) * _draw(s.seed, f"joint/{module}/{joint}")


# --------------------------------------------------------------------- command line

def add_arguments(ap: Any) -> None:
    """`--as-built SEED` / `--exact-model` on the simulator's own commands."""
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--as-built", type=int, metavar="SEED", dest="as_built",
                   help="the simulated robot as built, this seed of it (default: the sim "
                        "config's, 0)")
    g.add_argument("--exact-model", action="store_true",
                   help="the simulated robot exactly its description (studies)")


def parse_seeds(text: str) -> list[int]:
    """Robot seeds from `0-4`, `0,3` or `0,2-4`; ValueError if it is not such a list."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        seeds += list(range(int(lo), int(hi or lo) + 1))
    return seeds


def chosen(args: Any) -> int | str | None:
    """What `add_arguments` parsed: a seed, "none" (exact) or None (the config's)."""
    return "none" if args.exact_model else args.as_built


# --------------------------------------------------------------------- report

def describe(cfg: SimConfig, motor_unit: Mapping, modules: Mapping[str, Any]) -> dict | None:
    """The as-built robot's values (None: the exact model), for `dwd sim characterise`.

    `motor_unit`: its manifest params; `modules`: name -> path of its MuJoCo fragment.
    """
    import mujoco

    s = cfg.as_built
    if s is None:
        return None
    built = effective(cfg)
    r0 = float(motor_unit["winding_radius_m"])
    slots = [f"s{int(x['slot'])}" for x in motor_unit["slots"]] + ["ee"]
    out: dict = {
        "seed": s.seed,
        "feedback_latency_s": round(built.motor.feedback_latency_s, 6),
        "radius_growth_m_per_rad": float(f"{built.wire.growth_m_per_rad:.4g}"),
        "winding_radius_m": {p: round(radius_m(cfg, r0, p), 6) for p in slots},
        "wdu_friction_scale": {p: round(friction_scale(cfg, f"wdu/{p}"), 3) for p in slots},
        "gearbox_friction_scale": {m["name"]: round(friction_scale(cfg, f"gearbox/{m['name']}"),
                                                    3) for m in motor_unit["motors"]},
        "modules": {}}
    ea = cfg.wire.axial_stiffness_n
    for name, xml in modules.items():
        spec = mujoco.MjSpec.from_file(str(xml))
        wires = sorted({t.name for t in spec.tendons})
        out["modules"][name] = {
            "wire_ea_n": {w: None if ea is None else round(ea * ea_scale(cfg, f"{name}/{w}"))
                          for w in wires},
            "wire_length_offset_mm": {w: round(1e3 * length_offset_m(cfg, f"{name}/{w}"), 3)
                                      for w in wires},
            "routing_point_shift_mm": {
                site.name: [round(1e3 * v, 3) for v in site_shift_m(cfg, name, site.name)]
                for site in spec.sites if is_routing_site(site.name)},
            "link": {b.name: {"length_scale": round(1 + s.link_length * _draw(
                s.seed, f"link/{name}/{b.name}"), 4), "mass_scale": round(1 + s.mass * _draw(
                    s.seed, f"mass/{name}/{b.name}"), 4)}
                for b in spec.bodies if b.name and b.name not in ("world", "base")},
            "joint_offset": {j.name: float(f"{_joint_shift(s, name, j.name, *j.range):.4g}")
                             for j in spec.joints if j.name}}
    return out
