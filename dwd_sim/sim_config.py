"""The simulator's configuration: `default_sim.yaml`, overridden key by key by `--sim-config`.

Every imperfection the plant models has a key, a default and a source
(documented in `default_sim.yaml`). A user file names only what it changes;
unknown keys, wrong types and impossible values are refused with the key path,
because a typo that silently keeps the default would make a run lie.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from dwd_sim.as_built import AsBuiltSpec, parse_as_built
from runtime.core.errors import ConfigError

DEFAULT_FILE = Path(__file__).with_name("default_sim.yaml")
# The default simulated robot is as built (issue 19): robot N for a run's `--seed N` (robot 0
# by default), so no figure is a matched-model figure by accident. `--exact-model` (or a sim
# config with `as_built: none`) is the description itself, for studies and for the tests of
# the simulator's physics against its own parameters.
AS_BUILT_BY_DEFAULT = True


@dataclass(frozen=True, slots=True)
class Thermal:
    ambient_c: float
    torque_constant_nm_a: float
    winding_resistance_ohm: float
    thermal_resistance_k_w: float
    time_constant_s: float


@dataclass(frozen=True, slots=True)
class MotorSim:
    rotor_inertia_kg_m2: float
    viscous_nm_s_rad: float
    coulomb_nm: float
    torque_limit_nm: float | None
    encoder_counts_per_rev: int | None  # None: the plant reports exact angles
    feedback_latency_s: float
    velocity_noise_rad_s: float
    initial_angle_spread_rad: float
    thermal: Thermal


@dataclass(frozen=True, slots=True)
class WireSim:
    axial_stiffness_n: float | None  # EA; None: an inextensible wire
    loss_time_s: float
    diameter_m: float
    pulley_width_m: float
    radius_growth: bool
    wound_at_attach_m: float
    capacity_m: float
    relay_length_m: float
    slack_at_attach_m: float
    bowden_length_m: float | None

    @property
    def growth_m_per_rad(self) -> float:
        """Radius growth per radian wound: one wire diameter per layer of width/diameter wraps."""
        if not self.radius_growth:
            return 0.0
        return self.diameter_m ** 2 / (2.0 * math.pi * self.pulley_width_m)


@dataclass(frozen=True, slots=True)
class WduSim:
    friction_n: float
    friction_per_tension: float
    pulley_inertia_kg_m2: float


@dataclass(frozen=True, slots=True)
class FeatureSim:
    lobes: int
    capture_speed_rad_s: float
    backlash_rad: float


@dataclass(frozen=True, slots=True)
class ObjectSim:
    name: str
    shape: str  # box (half sizes x y z) | cylinder (radius, half height)
    size_m: tuple[float, ...]
    mass_kg: float
    friction: float
    at: Mapping[str, Mapping[str, float]]  # arm module -> master -> value


@dataclass(frozen=True, slots=True)
class SimConfig:
    timestep_s: float
    update_period_s: float  # whole physics steps: how often the plant refreshes its slow terms
    integrator: str
    cone: str
    mount_height_m: float
    motor: MotorSim
    wire: WireSim
    wdu: WduSim
    motor_arm: FeatureSim
    arm_ee: FeatureSim
    objects: tuple[ObjectSim, ...]
    replace_objects_on_attach: bool
    enforce_assumed: tuple[str, ...] = ()  # modules whose `assumed` couplings the plant enforces
    as_built: AsBuiltSpec | None = None  # the robot as built (dwd_sim.as_built); None: exact

    @classmethod
    def load(cls, override: str | Path | Mapping | None = None,
             as_built: int | str | None = None, run_seed: int | None = None) -> SimConfig:
        """The defaults, with `override` (a YAML file or a mapping) merged over them key by key.

        `as_built`: a robot seed (`--as-built SEED`), "none" (`--exact-model`), or None:
        the override's `as_built.seed` if it names one, else (with AS_BUILT_BY_DEFAULT)
        `run_seed` (a run's `--seed`: robot N for seed N) if given, else the default file's
        (0); without AS_BUILT_BY_DEFAULT, the exact model.
        """
        raw = _read(DEFAULT_FILE)
        extra: Any = {}
        if override is not None:
            extra = override if isinstance(override, Mapping) else _read(Path(override))
            where = "sim config" if isinstance(override, Mapping) else str(override)
            raw = merge(raw, extra, where)
        named = not isinstance(extra.get("as_built", {}), Mapping) or "seed" in extra.get(
            "as_built", {})
        if as_built is None and not named:
            if not AS_BUILT_BY_DEFAULT and "as_built" not in extra:
                as_built = "none"
            elif run_seed is not None:
                as_built = run_seed
        if as_built is not None:
            section = raw.get("as_built")
            base = section if isinstance(section, Mapping) else _read(DEFAULT_FILE)["as_built"]
            raw["as_built"] = "none" if as_built == "none" else {**base, "seed": int(as_built)}
        return _build(raw)


def as_built_robot(cfg: SimConfig, which: int | str | None) -> SimConfig:
    """`cfg` with another robot: a seed, "none" (the exact model) or None (unchanged)."""
    if which is None:
        return cfg
    if cfg.as_built is not None and cfg.as_built.applied:
        raise ValueError("as_built_robot: this config is a plant's own (as built already)")
    if which == "none":
        return dataclasses.replace(cfg, as_built=None)
    spec = cfg.as_built or SimConfig.load().as_built
    assert spec is not None  # the default file builds seed 0
    return dataclasses.replace(cfg, as_built=dataclasses.replace(spec, seed=int(which),
                                                                 applied=False))


def _read(path: Path) -> dict:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the sim config: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sim settings at the top")
    return data


def merge(base: Mapping, extra: Mapping, where: str, path: str = "") -> dict:
    """`base` with `extra` laid over it; a key `base` lacks is an error (a typo, most likely).

    `objects` may gain new entries (new objects to place); elsewhere the default
    file defines every key there is.
    """
    out = dict(base)
    for key, value in extra.items():
        here = f"{path}.{key}" if path else str(key)
        if key not in base:
            if path == "objects" or (path.startswith("objects.") and path.count(".") == 2):
                out[key] = value
                continue
            known = ", ".join(sorted(map(str, base)))
            raise ConfigError(f"{where}: unknown key '{here}'; known here: {known}")
        if isinstance(base[key], Mapping) and isinstance(value, Mapping):
            out[key] = merge(base[key], value, where, here)
        else:
            out[key] = value
    return out


class _Keys:
    """Typed reads from one mapping, every error naming its key path."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, Mapping):
            raise ConfigError(f"sim config: {path or 'top'} must be a mapping")
        self.data, self.path = data, path

    def _at(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def sub(self, key: str) -> _Keys:
        return _Keys(self.data.get(key), self._at(key))

    def num(self, key: str, lo: float = 0.0, hi: float = math.inf, *, open_lo: bool = False,
            optional: bool = False) -> float | None:
        value = self.data.get(key)
        if value is None and optional:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            raise ConfigError(f"sim config: {self._at(key)} must be a number, got {value!r}")
        if value < lo or (open_lo and value == lo) or value > hi:
            low = f"> {lo}" if open_lo else f">= {lo}"
            raise ConfigError(f"sim config: {self._at(key)} = {value} must be {low} and <= {hi}")
        return float(value)

    def pos(self, key: str, hi: float = math.inf) -> float:
        value = self.num(key, 0.0, hi, open_lo=True)
        assert value is not None
        return value

    def nonneg(self, key: str, hi: float = math.inf) -> float:
        value = self.num(key, 0.0, hi)
        assert value is not None
        return value

    def integer(self, key: str, lo: int, hi: int) -> int:
        value = self.data.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ConfigError(f"sim config: {self._at(key)} must be an integer in [{lo}, {hi}], "
                              f"got {value!r}")
        return value

    def flag(self, key: str) -> bool:
        value = self.data.get(key)
        if not isinstance(value, bool):
            raise ConfigError(f"sim config: {self._at(key)} must be true or false, got {value!r}")
        return value

    def choice(self, key: str, options: tuple[str, ...]) -> str:
        value = self.data.get(key)
        if value not in options:
            raise ConfigError(f"sim config: {self._at(key)} must be one of {options}, "
                              f"got {value!r}")
        return value


def _build(raw: dict) -> SimConfig:
    top = _Keys(raw, "")
    ph, mo, wi, wd, en = (top.sub(k) for k in ("physics", "motor", "wire", "wdu", "engage"))
    th = mo.sub("thermal")
    timestep = ph.pos("timestep_s", 0.001)  # the issue: physics at ≥ 1 kHz
    update = ph.pos("update_period_s", 0.01)
    steps = round(update / timestep)
    if steps < 1 or abs(steps * timestep - update) > 1e-9:
        raise ConfigError(f"sim config: physics.update_period_s = {update} must be a whole "
                          f"number of physics steps ({timestep} s)")
    counts = mo.data.get("encoder_counts_per_rev")
    motor = MotorSim(
        mo.pos("rotor_inertia_kg_m2"), mo.nonneg("viscous_nm_s_rad"), mo.nonneg("coulomb_nm"),
        mo.num("torque_limit_nm", 0.0, open_lo=True, optional=True),
        None if counts is None else mo.integer("encoder_counts_per_rev", 1, 2**31),
        mo.nonneg("feedback_latency_s", 0.1), mo.nonneg("velocity_noise_rad_s", 10.0),
        mo.nonneg("initial_angle_spread_rad"),
        Thermal(_required(th.num("ambient_c", -50.0, 200.0)), th.pos("torque_constant_nm_a"),
                th.nonneg("winding_resistance_ohm"), th.pos("thermal_resistance_k_w"),
                th.pos("time_constant_s")))
    wire = WireSim(
        wi.num("axial_stiffness_n", 0.0, open_lo=True, optional=True),
        wi.nonneg("loss_time_s"), wi.pos("diameter_m", 0.01), wi.pos("pulley_width_m"),
        wi.flag("radius_growth"), wi.nonneg("wound_at_attach_m"), wi.pos("capacity_m"),
        wi.pos("relay_length_m"), wi.nonneg("slack_at_attach_m"),
        wi.num("bowden_length_m", 0.0, open_lo=True, optional=True))
    if wire.wound_at_attach_m >= wire.capacity_m:
        raise ConfigError("sim config: wire.wound_at_attach_m must be below wire.capacity_m")
    wdu = WduSim(wd.nonneg("friction_n"), wd.nonneg("friction_per_tension", 1.0),
                 wd.pos("pulley_inertia_kg_m2"))
    features = []
    for key in ("motor_arm", "arm_ee"):
        f = en.sub(key)
        features.append(FeatureSim(f.integer("lobes", 1, 64), f.pos("capture_speed_rad_s"),
                                   f.nonneg("backlash_rad", 0.2)))
    ob = top.sub("objects")
    replace = ob.data.get("replace_on_attach", True)
    if not isinstance(replace, bool):
        raise ConfigError("sim config: objects.replace_on_attach must be true or false")
    objects = tuple(_object(name, ob.sub(name)) for name in ob.data if name != "replace_on_attach"
                    and ob.data[name] is not None)
    integrator = ph.choice("integrator",
                           ("euler", "implicitfast", "implicit", "discrete", "RK4"))
    enforce = top.sub("joints").data.get("enforce_assumed")
    if not (isinstance(enforce, list) and all(isinstance(n, str) and n for n in enforce)):
        raise ConfigError("sim config: joints.enforce_assumed must be a list of module names, "
                          f"got {enforce!r}")
    return SimConfig(timestep, steps * timestep, integrator,
                     ph.choice("cone", ("pyramidal", "elliptic")), ph.pos("mount_height_m"),
                     motor, wire, wdu, features[0], features[1], objects, replace,
                     tuple(enforce), parse_as_built(raw.get("as_built")))


def _required(value: float | None) -> float:
    assert value is not None  # only optional=True reads return None
    return value


def _object(name: str, o: _Keys) -> ObjectSim:
    shape = o.choice("shape", ("box", "cylinder"))
    size = o.data.get("size_m")
    n = 3 if shape == "box" else 2
    if (not isinstance(size, list) or len(size) != n
            or not all(isinstance(v, int | float) and v > 0 for v in size)):
        raise ConfigError(f"sim config: objects.{name}.size_m must be {n} positive numbers "
                          f"({'half sizes' if n == 3 else 'radius, half height'})")
    at = o.data.get("at") or {}
    if not isinstance(at, Mapping) or not all(isinstance(v, Mapping) for v in at.values()):
        raise ConfigError(f"sim config: objects.{name}.at must map arm module -> master -> value")
    return ObjectSim(name, shape, tuple(float(v) for v in size), o.pos("mass_kg"),
                     o.pos("friction"), {k: dict(v) for k, v in at.items()})
