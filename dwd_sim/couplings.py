"""The convex-concave couplings of the attached paths, kept across every recomposition.

A coupling is an open feature band built by `assembly.compose` (a fixed
tendon across the feature with hard limits far away); this object decides
when each one engages (`engagement.Feature`), closes its band around the state
at that moment (the drive's face in contact, `backlash_rad` of play behind
it), keeps the motor-arm bands' winding curve linear over each update period,
and re-applies the engaged bands to every newly compiled world, so attaching a
gripper does not let go of the arm.

Motor-arm band: `x − g(θ) ∈ [lo, hi]`, g the wound length of an engaged pulley
(`engagement.winding_polycoef`, quadratic with radius growth), kept as the
fixed tendon `x − g'(θk)·θ` with the range shifted by `g(θk) − g'(θk)·θk`, θk
the rotor angle at the start of the period (the error over one period is
g''·Δθ²/2, nanometres). Arm-ee band: `x_ee − x_bowden ∈ [lo, hi]`, linear.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import mujoco
import numpy as np

from dwd_sim.as_built import radius_m
from dwd_sim.assembly import OPEN_BAND_M, Layout
from dwd_sim.engagement import Feature, pulley_angle, winding_polycoef
from dwd_sim.sim_config import SimConfig

log = logging.getLogger(__name__)

RELINEARISE_RAD = 0.05


@dataclass(frozen=True, slots=True)
class Band:
    """An engaged feature's band (motor-arm: of x − g(θ), with g's coefficients)."""

    kind: str  # motor_arm | arm_ee
    lo_m: float
    hi_m: float
    coef: tuple[float, float, float] = (0.0, 0.0, 0.0)  # g(θ) = c0 + c1·θ + c2·θ²


class Couplings:
    """Every coupling's feature and, once engaged, its band."""

    def __init__(self, cfg: SimConfig, radius: float, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self.radius_m = radius  # the description's; each path's as built: as_built.radius_m
        self.features: dict[str, Feature] = {}
        self.bands: dict[str, Band] = {}
        self.all_engaged = False
        self.version = 0  # counts engagements and recompositions (who routes friction watches it)
        self._linear = _Linear.empty()
        self._wrap_prm = self._tendon_range = np.zeros((0, 2))
        self._at: list[float] = []

    def engaged(self, name: str) -> bool:
        feature = self.features.get(name)
        return feature is not None and feature.engaged

    def sync(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout) -> None:
        """Forget removed couplings, re-engage kept ones, draw alignments for new ones."""
        self.features = {k: v for k, v in self.features.items() if k in layout.couplings}
        self.bands = {k: v for k, v in self.bands.items() if k in layout.couplings}
        for name, (kind, _, _) in layout.couplings.items():
            if name in self.features:
                continue
            spec = self.cfg.motor_arm if kind == "motor_arm" else self.cfg.arm_ee
            rel, _ = self.relative(model, data, layout, name)
            self.features[name] = Feature.draw(name, spec.lobes, spec.capture_speed_rad_s, rel,
                                               self.rng)
        self.all_engaged = all(f.engaged for f in self.features.values())
        self._apply(model, data, layout)

    def relative(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
                 name: str) -> tuple[float, float]:
        """Drive minus driven angle of a coupling (rad, winding-positive) and its rate (rad/s).

        Motor-arm: the motor's winding angle against its pulley's (from the wound
        length). Arm-ee: the Bowden pulley against the gripper's, both from wire travel.
        """
        kind, drive, path = layout.couplings[name]
        spool = model.joint(layout.path(path).spool_joint)
        x, xd = data.qpos[spool.qposadr[0]], data.qvel[spool.dofadr[0]]
        j = model.joint(drive)
        q, qd = data.qpos[j.qposadr[0]], data.qvel[j.dofadr[0]]
        r, g = radius_m(self.cfg, self.radius_m, path), self.cfg.wire.growth_m_per_rad
        if kind == "motor_arm":
            sign = layout.signs[drive.removeprefix("rotor_")]
            phi = pulley_angle(r, g, x)
            return sign * q - phi, sign * qd - xd / (r + g * phi)
        return (q - x) / r, (qd - xd) / r

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout) -> None:
        """Engage every coupling whose feature caught since the last check."""
        if self.all_engaged:
            return
        for name, feature in self.features.items():
            if feature.engaged:
                continue
            rel, rate = self.relative(model, data, layout, name)
            if feature.update(rel, rate, float(data.time)):
                self.engage(model, data, layout, name, rate)
                log.info("sim: %s engaged at t=%.3f s", name, data.time)
        self.all_engaged = all(f.engaged for f in self.features.values())

    def engage_all(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
                   names: tuple[str, ...] | None = None) -> None:
        """Engage every (or each named) feature now, drive face touching."""
        unknown = sorted(set(names or ()) - set(self.features))
        if unknown:
            raise KeyError(f"no coupling {unknown}; couplings are {sorted(self.features)}")
        for name, feature in self.features.items():
            if not feature.engaged and (names is None or name in names):
                feature.engaged, feature.caught_at_s = True, float(data.time)
                self.engage(model, data, layout, name, 0.0)
        self.all_engaged = all(f.engaged for f in self.features.values())

    def engage(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
               name: str, rate_rad_s: float) -> None:
        """Close the band at the current state: the drive's face touching, the play behind it.

        A drive turning ahead (rate ≥ 0, winding) shortens the tendon, so its face
        is the band's lower end; a drive falling back touches the upper end.
        """
        kind, drive, path = layout.couplings[name]
        x = float(data.qpos[model.joint(layout.path(path).spool_joint).qposadr[0]])
        q = float(data.qpos[model.joint(drive).qposadr[0]])
        if kind == "motor_arm":
            sign = layout.signs[drive.removeprefix("rotor_")]
            coef = winding_polycoef(radius_m(self.cfg, self.radius_m, path),
                                    self.cfg.wire.growth_m_per_rad, sign, q, x)
            at, play = 0.0, self.cfg.motor_arm.backlash_rad * abs(coef[1] + 2 * coef[2] * q)
        else:
            coef = (0.0, 0.0, 0.0)
            at, play = x - q, self.cfg.arm_ee.backlash_rad * radius_m(self.cfg, self.radius_m,
                                                                        path)
        lo, hi = (at, at + play) if rate_rad_s >= 0.0 else (at - play, at)
        self.bands[name] = Band(kind, lo, hi, coef)
        self._apply(model, data, layout)

    def relinearise(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Keep every engaged motor-arm band on its winding curve for the next period.

        A band is moved only once its rotor has turned RELINEARISE_RAD from where it
        was last linearised: the curve's error there is c2·Δθ², about 1e-8 m.
        """
        qpos, wrap, ranges, at = data.qpos, self._wrap_prm, self._tendon_range, self._at
        for k, (tendon, adr, q, c0, c1, c2, lo, hi) in enumerate(self._linear.rows):
            theta = qpos[q]
            if abs(theta - at[k]) < RELINEARISE_RAD:
                continue
            at[k] = theta
            shift = c0 - c2 * theta * theta
            wrap[adr] = -(c1 + 2.0 * c2 * theta)
            ranges[tendon, 0] = lo + shift
            ranges[tendon, 1] = hi + shift

    def winding_curve(self, path: str) -> tuple[int, float, float]:
        """An engaged motor-arm path's rotor qpos index and g's c1, c2 (dx/dθ = c1 + 2·c2·θ)."""
        return self._linear.by_path[path]

    def _apply(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout) -> None:
        """Write every band into this model (open bands stay open), linearised at this state."""
        self.version += 1
        for name in layout.couplings:
            band = self.bands.get(name)
            t = model.tendon(name).id
            model.tendon_range[t] = (-OPEN_BAND_M, OPEN_BAND_M) if band is None else (
                band.lo_m, band.hi_m)
        self._linear = _Linear.of(model, layout, self.bands)
        self._wrap_prm, self._tendon_range = model.wrap_prm, model.tendon_range
        self._at = [float("inf")] * len(self._linear.rows)  # rotor angle of each linearisation
        self.relinearise(model, data)


@dataclass(frozen=True)
class _Linear:
    """The engaged motor-arm bands as plain numbers, for a cheap update every period.

    rows: (tendon id, wrap_prm index of the rotor's coefficient, rotor qpos index,
    c0, c1, c2, lo, hi); by_path: path → (rotor qpos index, c1, c2).
    """

    rows: tuple[tuple, ...]
    by_path: dict[str, tuple[int, float, float]]

    @classmethod
    def empty(cls) -> _Linear:
        return cls((), {})

    @classmethod
    def of(cls, model: mujoco.MjModel, layout: Layout, bands: dict[str, Band]) -> _Linear:
        rows, by_path = [], {}
        for name, b in bands.items():
            if b.kind != "motor_arm":
                continue
            tendon = model.tendon(name).id
            q = int(model.joint(layout.couplings[name][1]).qposadr[0])
            c0, c1, c2 = (float(c) for c in b.coef)
            rows.append((tendon, int(model.tendon_adr[tendon]) + 1, q, c0, c1, c2, b.lo_m,
                         b.hi_m))
            by_path[layout.couplings[name][2]] = (q, c1, c2)
        return cls(tuple(rows), by_path)
