"""Can a module rest at a pose? The test `dwd check` and attach both make, and why it fails.

A module must hold its centre, its calibration pose and each master near both
ends of its range (the others at their centres): `required_poses`. Corners,
where several masters are at an end at once, are checked for stability where
they can be held and otherwise only counted: a module's reach need not be a box.

At rest (q̂ = q_ref = q, nothing moving) the generated `step` asks the tension
QP for the torque that holds q against gravity and the springs. The QP trades
unmet torque against ‖f‖² (weight `lambda`) within the tension limits, so a
little is always left unmet. A pose is a rest pose when what is left is at most
UNMET_SHARE of the rest torque or the torque that moves the pose by REST_OFFSET
against the loop's stiffness M(q)·ω² — whichever is larger. The second term is
the absolute floor that makes the test right where the rest torque is zero
(a yaw axis, a balanced pose): there a relative share alone refuses the QP's
regularisation itself.

Where a pose fails, `diagnose` says in the description's terms which master
is short, by how much, which wires sit at a limit or how much the springs
ask, and which change would make the pose hold (a `lambda`, a tension limit,
a narrower range), each value verified by running the test again with it.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from runtime.control.gains import LoopGains, constant_inputs
from runtime.model.params import BodyParams
from runtime.model.wiring import Wiring

Evaluate = Callable[[str, dict], dict]
UNMET_SHARE = 0.05  # of the rest torque (the step's integrator holds there: SAT_FRACTION)
REST_OFFSET = {"revolute": 0.005, "prismatic": 0.00025}  # rad, m: a quarter of the tracking
INSET = 0.05  # corner poses sit this fraction of the range inside the limits
NO_ARM_M = 1e-3  # a wire with a moment arm below this (m, or 1 for prismatic) does not act


@dataclass(frozen=True)
class Rest:
    """The step at rest at q: its inputs there, its outputs, and what the test allows."""

    q: np.ndarray
    x: dict  # the step's inputs at rest
    out: dict  # the step's outputs there
    f: np.ndarray  # the tensions that hold q (and stretch the wires by as much)
    allowed: np.ndarray  # per master: the unmet torque the test accepts

    @property
    def tau(self) -> np.ndarray:
        return _vec(self.out["tau_ref"])

    @property
    def unmet(self) -> np.ndarray:
        return _vec(self.out["tau_unmet"])

    @property
    def holds(self) -> bool:
        return bool(np.all(np.abs(self.unmet) <= self.allowed))


def required_poses(body: BodyParams) -> list[np.ndarray]:
    """Poses a module must hold: the centre, the calibration pose, and each master near either
    end of its range with the others at their centres (inset from the limits)."""
    lo, hi = body.q_lo, body.q_hi
    inner_lo, inner_hi = lo + INSET * (hi - lo), hi - INSET * (hi - lo)
    centre = (lo + hi) / 2
    poses = [centre, np.clip(body.calibration.q0, inner_lo, inner_hi)]
    for j in range(len(lo)):
        for end in (inner_lo[j], inner_hi[j]):
            p = centre.copy()
            p[j] = end
            poses.append(p)
    return poses


def corner_poses(body: BodyParams) -> list[np.ndarray]:
    """Every corner, inset: where several masters are at an end at once. A module's reach need
    not be a box (a continuum arm cannot bend far while fully extended), so these may fail."""
    lo, hi = body.q_lo, body.q_hi
    inner_lo, inner_hi = lo + INSET * (hi - lo), hi - INSET * (hi - lo)
    if len(lo) == 1:
        return []  # its corners are the required poses
    return [np.where(np.array(c) == 1, inner_hi, inner_lo)
            for c in itertools.product((0, 1), repeat=len(lo))]


def rest_poses(body: BodyParams) -> list[np.ndarray]:
    """The poses the stability check linearises about: the required ones, then the corners."""
    return required_poses(body) + corner_poses(body)


def rest_at(evaluate: Evaluate, body: BodyParams, wiring: Wiring, gains: LoopGains,
            q: np.ndarray, lam: np.ndarray | None = None) -> Rest:
    """The step at rest at q (the declared `lambda` unless given)."""
    nq, nw = len(body.masters), len(body.wires)
    motor = 1.0 / (wiring.sign * wiring.radius_m)  # θ = −l / (sign·r)
    const = constant_inputs(body, wiring, gains)
    if lam is not None:
        const["lam"] = lam
    comp, extra = np.asarray(const["compliance"], float), np.asarray(const["l_extra"], float)
    f = np.array(body.calibration.tension_n, dtype=float)
    x: dict = {**const, "omega": np.zeros(nw), "l0": np.zeros(nw), "q_prev": q, "q_ref": q,
               "dq_ref": np.zeros(nq), "integ": np.zeros(nq), "dt": gains.period_s,
               "tension_mode": 0.0, "f_cmd": wiring.f_min_n}
    for _ in range(3):  # rest: the tensions that hold q, and the stretch they cause
        h = _vec(evaluate("loaded_lengths", {"q": q, "strain": comp * f, "l_extra": extra})["l"])
        x.update(theta=-h * motor, theta0=-h * motor, f_applied=f, f_sent=f)
        out = evaluate("step", x)
        f = _vec(out["f_ref"])
    m = _mat(evaluate("inertia", {"q": q, "rotor_inertia": const["rotor_inertia"],
                                  "radius": wiring.radius_m})["M"], nq)
    offset = np.array([REST_OFFSET[master.type] for master in body.masters])
    floor = offset * np.diag(m) * np.asarray(gains.omega_n) ** 2
    allowed = UNMET_SHARE * np.abs(_vec(out["tau_ref"])) + floor + 1e-12
    return Rest(np.asarray(q, dtype=float), x, out, f, allowed)


def failing(evaluate: Evaluate, body: BodyParams, wiring: Wiring, gains: LoopGains,
            poses: list[np.ndarray], lam: np.ndarray | None = None) -> list[Rest]:
    return [r for r in (rest_at(evaluate, body, wiring, gains, q, lam) for q in poses)
            if not r.holds]


def diagnose(evaluate: Evaluate, name: str, body: BodyParams, wiring: Wiring,
             gains: LoopGains, bad: list[Rest]) -> str:
    """One line: the worst pose that cannot be held, by what, by how much, and what would do."""
    worst = max(bad, key=lambda r: float(np.max(np.abs(r.unmet) / r.allowed)))
    j = int(np.argmax(np.abs(worst.unmet) / worst.allowed))
    master = body.masters[j]
    unit = "N m" if master.type == "revolute" else "N"
    pose = ", ".join(f"{m.name} {v:.3g}" for m, v in zip(body.masters, worst.q, strict=True))
    why = _cause(evaluate, body, wiring, worst, j, unit)
    head = (f"{name}: cannot rest at [{pose}]: the tension limits leave "
            f"{abs(worst.unmet[j]):.3g} {unit} of {master.name}'s {abs(worst.tau[j]):.3g} {unit} "
            f"unmet (at most {worst.allowed[j]:.2g} {unit} may be; {why})")
    poses = [r.q for r in bad]
    fixes = _fixes(evaluate, body, wiring, gains, poses, j)
    spring = float(_vec(evaluate("tau_elastic", {"q": worst.q})["tau"])[j])
    short = abs(worst.unmet[j]) - worst.allowed[j]
    if abs(spring) > short and spring * worst.tau[j] > 0:  # the springs ask what goes unmet
        fixes.append(f"softer or less preloaded springs on {master.name} (at most "
                     f"{abs(spring) - short:.3g} {unit} there, now {abs(spring):.3g} {unit})")
    if not fixes:
        return f"{head}; no lambda, tension limit or narrower range found that holds it"
    return f"{head}; " + " or ".join(fixes)


def _cause(evaluate: Evaluate, body: BodyParams, wiring: Wiring, rest: Rest, j: int,
           unit: str) -> str:
    """The wires at a limit, the wire that cannot reach, or the spring that asks too much."""
    f, q = rest.f, rest.q
    g = _mat(evaluate("G", {"q": q})["G"], len(body.masters))
    parts = []
    top = [w.name for w, v, hi in zip(body.wires, f, wiring.f_max_n, strict=True)
           if v >= hi - 1e-6]
    bottom = [w.name for w, v, lo, arm in zip(body.wires, f, wiring.f_min_n, g[:, j],
                                              strict=True)
              if v <= lo + 1e-6 and arm * rest.unmet[j] > 0]  # pulls the way it is short
    if top:
        parts.append(f"{', '.join(top)} at the {wiring.f_max_n[0]:g} N maximum")
    if bottom:
        parts.append(f"{', '.join(bottom)} at the {wiring.f_min_n[0]:g} N minimum pull the "
                     "wrong way")
    reach = -g[:, j] * rest.unmet[j]  # > 0: this wire pulls toward the torque still missing
    if not np.any(reach > 0):
        parts.append(f"no wire pulls {body.masters[j].name} that way there")
    elif float(np.max(np.abs(g[:, j]))) < NO_ARM_M:
        parts.append(f"the largest moment arm about {body.masters[j].name} is "
                     f"{1000 * float(np.max(np.abs(g[:, j]))):.2g} mm: move a routing point "
                     "off the axis")
    spring = _vec(evaluate("tau_elastic", {"q": q})["tau"])[j]
    gravity = _vec(evaluate("tau_gravity", {"q": q})["tau"])[j]
    if abs(spring) > 1e-9:
        parts.append(f"the springs ask {abs(spring):.3g} {unit}")
    if abs(gravity) > 1e-9:
        parts.append(f"gravity {abs(gravity):.3g} {unit}")
    if not top and not bottom and np.any(reach > 0):
        parts.append("the QP's lambda weighs the torque too little against the tensions")
    return ", ".join(parts)


def _fixes(evaluate: Evaluate, body: BodyParams, wiring: Wiring, gains: LoopGains,
           poses: list[np.ndarray], j: int) -> list[str]:
    """Changes that make every failing pose hold, each checked by the test itself."""
    def holds(w: Wiring = wiring, lam: np.ndarray | None = None,
              at: list[np.ndarray] = poses) -> bool:
        return not failing(evaluate, body, w, gains, at, lam)

    out = []
    lam = np.asarray(body.control.lam, dtype=float)
    factor = next((k for k in 10.0 ** np.arange(0.5, 6.01, 0.5) if holds(lam=lam * k)), None)
    if factor is not None:
        value = _round_up(float(np.max(lam)) * factor)
        if holds(lam=np.full_like(lam, value)):
            out.append(f"raise control.lambda to {value:g} (now {_fmt(lam)})")
    top = wiring.f_max_n[0]
    ceiling = wiring.unit_f_max_n or top  # a module's maximum may rise to the motor-unit's
    if ceiling > top and holds(replace(wiring, f_max_n=np.full_like(wiring.f_max_n, ceiling))):
        lo, hi = top, ceiling  # bisect the least maximum that holds
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if holds(replace(wiring, f_max_n=np.full_like(
                wiring.f_max_n, mid))) else (mid, hi)
        out.append(f"raise tension_limit_n.max to ≥ {np.ceil(hi):g} N (now {top:g} N; "
                   f"the motor-unit allows {ceiling:g} N)")
    narrowed = _narrowed(body, poses, j, lambda at: holds(at=at))
    if narrowed is not None:
        m = body.masters[j]
        out.append(f"narrow {m.name}'s range to [{narrowed[0]:.3g}, {narrowed[1]:.3g}] "
                   f"(now [{body.q_lo[j]:.3g}, {body.q_hi[j]:.3g}])")
    return out


def _narrowed(body: BodyParams, poses: list[np.ndarray], j: int,
              holds: Callable[[list[np.ndarray]], bool]) -> tuple[float, float] | None:
    """Master j's range shrunk toward its centre until the failing poses, moved in, hold."""
    lo, hi = float(body.q_lo[j]), float(body.q_hi[j])
    centre = 0.5 * (lo + hi)

    def moved(s: float) -> list[np.ndarray]:
        out = []
        for q in poses:
            p = q.copy()
            p[j] = centre + s * (q[j] - centre)
            out.append(p)
        return out

    if not holds(moved(0.0)):
        return None
    good, bad = 0.0, 1.0
    for _ in range(12):
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if holds(moved(mid)) else (good, mid)
    if good < 0.05:
        return None
    half = 0.5 * (hi - lo) * good  # the inset corner scales with the range it sits in
    return centre - half, centre + half


def _round_up(x: float) -> float:
    """x to two significant digits, never down."""
    scale = 10.0 ** (np.floor(np.log10(x)) - 1)
    return float(np.ceil(x / scale) * scale)


def _fmt(a: np.ndarray) -> str:
    vals = sorted({float(v) for v in a})
    return ", ".join(f"{v:g}" for v in vals)


def _vec(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=float).ravel()


def _mat(a: np.ndarray, cols: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, cols, order="F") if a.ndim == 1 else a
