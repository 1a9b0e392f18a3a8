"""A typed view of a body module's manifest `params` (arms and end-effectors).

The runtime never indexes the raw manifest dict: `BodyParams.from_params`
reads and checks it once at load, as `MotorUnitConfig.from_params` does for
the motor-unit, because a manifest can be edited, stale or foreign and these
numbers drive real motors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from runtime.core.errors import StaleModuleError
from runtime.core.safety_settings import MODULE_KEYS, read_safety

_REBUILD = "run `make generate`"


@dataclass(frozen=True, slots=True)
class MasterParams:
    name: str
    type: str  # revolute | prismatic
    lo: float
    hi: float

    @property
    def unit(self) -> str:
        return "rad" if self.type == "revolute" else "m"


@dataclass(frozen=True, slots=True)
class WireParams:
    name: str
    slot: int | None  # motor-arm detacher slot (arms); None: through the arm's ee_mount


@dataclass(frozen=True, slots=True)
class EeMount:
    link: str
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float]
    wire_slot: int  # the motor-arm slot whose motor drives the end-effector's wire


@dataclass(frozen=True, slots=True)
class CalibrationParams:
    method: str  # joint_limit | gravity
    q0: np.ndarray  # master pose the module settles to
    tension_n: np.ndarray  # per wire: the tension each wire holds while settling
    settle_s: float


@dataclass(frozen=True, slots=True)
class WireStretchParams:
    axial_stiffness_n: float  # EA of the wire
    extra_length_m: float  # wire under tension outside the module's path (relay, Bowden)


@dataclass(frozen=True, slots=True)
class ControlParams:
    """The module's declared control: a closed-loop response per master, not Kp/Kd numbers.

    `runtime.control.gains.loop_gains` turns it into what the step runs at one control period.
    """

    bandwidth_hz: np.ndarray  # per master: closed-loop natural frequency wanted
    damping_ratio: np.ndarray
    integral_time_s: np.ndarray  # per master, inf: no integral action
    min_ticks_per_cycle: float  # the bandwidth never exceeds rate / this
    motor_kd_nm_s_rad: float  # CONTROL: each motor's MIT Kd about the planned wire speed
    i_limit: np.ndarray
    lam: np.ndarray
    estimator_tol: np.ndarray  # per master, rad or m
    estimator_max_iter: int
    wire_stretch: WireStretchParams | None  # None: the estimator takes wires as inextensible
    radius_growth_m_per_rad: float  # 0: constant winding radius
    modes: tuple[str, ...]
    tension_levels_n: tuple[float, ...]
    width_open_m: float | None  # jaw width at master 0 = 0 (width mode), None: no width mode
    width_per_master: float
    max_speed: np.ndarray  # per master, rad/s or m/s: how fast a target move goes


@dataclass(frozen=True, slots=True)
class BodyParams:
    """Everything the runtime needs of an arm or end-effector, typed."""

    kind: str
    masters: tuple[MasterParams, ...]
    wires: tuple[WireParams, ...]
    ee_mount: EeMount | None
    tension_limit_n: tuple[float, float] | None  # narrows the motor-unit's limits
    calibration: CalibrationParams
    control: ControlParams
    point_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    links: tuple[tuple[str, str], ...]  # (link, parent)
    #: the module's own fault thresholds (its YAML's `safety:`), over the motor-unit's
    safety: tuple[tuple[str, float], ...] = ()

    @property
    def master_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.masters)

    @property
    def q_lo(self) -> np.ndarray:
        return np.array([m.lo for m in self.masters])

    @property
    def q_hi(self) -> np.ndarray:
        return np.array([m.hi for m in self.masters])

    @classmethod
    def from_params(cls, params: Any, kind: str, where: str = "manifest") -> BodyParams:
        """Read and check a body module's `params`; raises StaleModuleError naming the key."""
        r = _Read(params, f"{where}: params")
        masters = tuple(_master(m, f"{r.where}.masters[{i}]")
                        for i, m in enumerate(r.list("masters", nonempty=True)))
        nq = len(masters)
        wires = tuple(_wire(w, kind, f"{r.where}.wires[{i}]")
                      for i, w in enumerate(r.list("wires", nonempty=True)))
        nw = len(wires)
        mount = r.opt("ee_mount")
        ee_mount = None
        if mount is not None:
            m = _Read(mount, f"{r.where}.ee_mount")
            ee_mount = EeMount(m.str("link"), m.vec("pos", 3), m.vec("rpy", 3),
                               m.int("wire_slot", 0, 5))
        if kind == "arm" and ee_mount is None:
            r.fail("ee_mount", "an arm needs its ee_mount (where the end-effector sits)")
        limit = r.opt("tension_limit_n")
        tension = None
        if limit is not None:
            t = _Read(limit, f"{r.where}.tension_limit_n")
            tension = (t.num("min", 0.0), t.num("max", 0.0))
        c = _Read(r.get("calibration"), f"{r.where}.calibration")
        cal_tension = c.get("tension_n")
        if isinstance(cal_tension, int | float) and not isinstance(cal_tension, bool):
            cal_tension = [cal_tension] * nw  # older manifests: one tension for every wire
        calibration = CalibrationParams(
            c.str("method", ("joint_limit", "gravity")), c.arr("q0", nq),
            _Read({"tension_n": cal_tension}, c.where).arr("tension_n", nw, lo=0.0),
            c.num("settle_s", 0.0))
        k = _Read(r.get("control"), f"{r.where}.control")
        control = _control(k, nq, masters)
        return cls(kind, masters, wires, ee_mount, tension, calibration, control,
                   tuple(r.names("point_names")), tuple(r.names("joint_names")),
                   tuple((x.str("name"), x.str("parent")) for x in (
                       _Read(link, f"{r.where}.links[{i}]")
                       for i, link in enumerate(r.list("links")))),
                   tuple(read_safety(r.opt("safety"), MODULE_KEYS, r.where, StaleModuleError,
                                     f"; {_REBUILD}").items()))


def _control(k: _Read, nq: int, masters: tuple[MasterParams, ...]) -> ControlParams:
    width = k.opt("width")
    w = _Read(width, f"{k.where}.width") if width is not None else None
    speed = k.opt("max_speed")
    stretch = k.opt("wire_stretch")
    s = _Read(stretch, f"{k.where}.wire_stretch") if stretch is not None else None
    integral = k.get("integral_time_s")
    ok = isinstance(integral, list) and len(integral) == nq and all(
        v is None or (isinstance(v, int | float) and not isinstance(v, bool)
                      and math.isfinite(v) and v > 0) for v in integral)
    if not ok:
        k.fail("integral_time_s", f"must be {nq} times > 0 s or null (none), got {integral!r}")
    t_i = np.array([math.inf if v is None else float(v) for v in integral])
    t_i.flags.writeable = False
    return ControlParams(
        k.arr("bandwidth_hz", nq, lo=1e-9), k.arr("damping_ratio", nq, lo=1e-9), t_i,
        k.num("min_ticks_per_cycle", 2.0), k.num("motor_kd_nm_s_rad", 0.0),
        k.arr("i_limit", nq, lo=0.0),
        k.arr("lambda", nq, lo=0.0), k.arr("estimator_tol", nq),
        k.int("estimator_max_iter", 1, 1_000_000),
        None if s is None else WireStretchParams(s.num("axial_stiffness_n", 1e-9),
                                                 s.num("extra_length_m", 0.0)),
        k.num("radius_growth_m_per_rad", 0.0),
        tuple(k.names("modes")), tuple(k.arr("tension_levels_n", None, lo=0.0).tolist()),
        None if w is None else w.num("open_m", 0.0),
        0.0 if w is None else w.num("per_master"),
        _Read({"max_speed": speed}, k.where).arr("max_speed", nq, lo=0.0)
        if speed is not None else _default_speed(masters))


def _default_speed(masters: Sequence[MasterParams]) -> np.ndarray:
    """Half a range per second: a whole-range move takes 2 s at peak (≈ 3.75 s min-jerk)."""
    return np.array([0.5 * (m.hi - m.lo) for m in masters])


def _master(raw: Any, where: str) -> MasterParams:
    m = _Read(raw, where)
    lo, hi = m.num("lo"), m.num("hi")
    if not lo < hi:
        m.fail("lo", f"range [{lo}, {hi}] is empty or inverted")
    return MasterParams(m.str("name"), m.str("type", ("revolute", "prismatic")), lo, hi)


def _wire(raw: Any, kind: str, where: str) -> WireParams:
    w = _Read(raw, where)
    slot = w.opt("slot")
    if slot is not None:
        slot = w.int("slot", 0, 5)
    elif kind == "arm":
        w.fail("slot", "an arm's wire needs a motor-arm detacher slot")
    return WireParams(w.str("name"), slot)


class _Read:
    """Typed reads from one manifest mapping; every failure names the key and says rebuild."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, Mapping):
            raise StaleModuleError(f"{where}: must be a mapping, got "
                                   f"{type(data).__name__}; {_REBUILD}")
        self.data, self.where = data, where

    def fail(self, key: str, what: str) -> None:
        raise StaleModuleError(f"{self.where}.{key}: {what}; {_REBUILD}")

    def get(self, key: str) -> Any:
        if key not in self.data:
            self.fail(key, "missing")
        return self.data[key]

    def opt(self, key: str) -> Any:
        return self.data.get(key)

    def num(self, key: str, lo: float = -math.inf) -> float:
        v = self.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (
                v < lo):
            self.fail(key, f"must be a finite number ≥ {lo}, got {v!r:.60}")
        return float(v)

    def int(self, key: str, lo: int, hi: int) -> int:
        v = self.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            self.fail(key, f"must be an integer in {lo}..{hi}, got {v!r:.60}")
        return int(v)

    def str(self, key: str, choices: tuple[str, ...] | None = None) -> str:
        v = self.get(key)
        if not isinstance(v, str) or not v or (choices and v not in choices):
            self.fail(key, f"must be {'one of ' + str(choices) if choices else 'a name'}, "
                           f"got {v!r:.60}")
        return v

    def list(self, key: str, nonempty: bool = False) -> list:
        v = self.get(key)
        if not isinstance(v, list) or (nonempty and not v):
            self.fail(key, f"must be a {'non-empty ' if nonempty else ''}list, got {v!r:.60}")
        return v

    def names(self, key: str) -> list[str]:
        v = self.list(key)
        if not all(isinstance(x, str) and x for x in v):
            self.fail(key, f"must be a list of names, got {v!r:.60}")
        return v

    def arr(self, key: str, n: int | None, lo: float = -math.inf) -> np.ndarray:
        """`n` finite numbers ≥ lo (any number of them if n is None)."""
        v = self.get(key)
        ok = isinstance(v, list) and (n is None or len(v) == n) and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            and x >= lo for x in v)
        if not ok:
            self.fail(key, f"must be {'' if n is None else n} finite numbers ≥ {lo}, "
                           f"got {v!r:.60}")
        out = np.array(v, dtype=float)
        out.flags.writeable = False
        return out

    def vec(self, key: str, n: int) -> tuple[float, ...]:
        return tuple(self.arr(key, n).tolist())
