"""Do a module's declared calibration tensions hold it at q0? A static check, run by `dwd check`.

At q0, with the declared tension f on every wire, gravity and the springs and
bands, the generalised force on the masters is `Q = −Gᵀf − τ_gravity − τ_elastic`
(gravity along −z of the module's frame, as the generated model has it):

- A master whose q0 is at a limit (a `joint_limit` pose) must be pressed into
  that stop on arrival. The Wire Detach Units' friction is taken against it:
  while the module moves toward its stops, a wire that shortens is wound in and
  arrives with its tension minus the friction, one that lengthens is paid out
  and pulls with its tension plus the friction. The stop must still get
  `STOP_MARGIN` of the forces involved.
- A master inside its range (a `gravity` pose) must be a stable equilibrium:
  with `K = −∂Q/∂q` over those masters (the others held at their stops), the
  module settles `K⁻¹Q` away from q0, which must stay under half the
  simulator's calibration tolerance (0.005 rad, 0.25 mm).

A failed stop names the master, the forces on it, and the wire whose tension
would fix it with the least tension it needs (the others as declared).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from dwd_codegen import yaml_lines
from dwd_codegen.errors import Problem
from dwd_codegen.model import WireModel
from dwd_codegen.spec import ModuleSpec, MotorUnitSpec, Spec

# The Wire Detach Unit's friction per unit it runs over, `F0 + μ·T`, and the motor's own
# gearbox friction through the winding radius: the paper's ±16 N band over 0-450-0 N, as the
# simulator models it (dwd_sim/default_sim.yaml, wdu.* and motor.coulomb_nm; a test keeps
# them equal). An arm's wire runs over one unit, an end-effector's over two.
WDU_FRICTION_N = 0.5
WDU_FRICTION_PER_N = 0.0605
MOTOR_FRICTION_NM = 0.03
DEFAULT_RADIUS_M = 0.016
STOP_MARGIN = 0.05      # of the largest force on the master
SETTLE_TOL = {"revolute": 0.005, "prismatic": 0.00025}


def check_calibration(spec: ModuleSpec, model: WireModel,
                      motor_unit: Spec | None = None) -> list[Problem]:
    """Problems with `calibration` (empty: the declared tensions hold the module at q0).

    `motor_unit`: the motor-unit description beside it, for its winding radius (if any).
    """
    cal = spec.calibration
    q0, f = np.array(cal.q0, dtype=float), np.array(cal.tension_n, dtype=float)
    if len(q0) != len(spec.masters) or len(f) != len(spec.wires):
        return []  # malformed: reported by the spec checks already
    radius = (motor_unit.winding_radius_m if isinstance(motor_unit, MotorUnitSpec)
              else DEFAULT_RADIUS_M)
    units = 1 if spec.kind == "arm" else 2

    def friction(tension: np.ndarray) -> np.ndarray:
        return units * (WDU_FRICTION_N + WDU_FRICTION_PER_N * tension) + MOTOR_FRICTION_NM / radius

    g_mat, gravity, elastic, stiffness = _at(model, q0, f)
    lo = np.array([m.lo for m in spec.masters])
    hi = np.array([m.hi for m in spec.masters])
    tol = 1e-9 * (hi - lo)
    side = np.where(np.abs(q0 - lo) <= tol, -1.0, np.where(np.abs(q0 - hi) <= tol, 1.0, 0.0))
    others = -gravity - elastic  # generalised force of gravity and the springs
    problems: list[Problem] = []
    if side.any():
        problems += _stops(spec, g_mat, others, f, friction, side, _limits(spec, motor_unit))
    interior = side == 0.0
    if interior.any():
        problems += _equilibrium(spec, stiffness, -g_mat.T @ f + others, interior, lo, hi)
    return [_located(spec, p) for p in problems]


def _at(model: WireModel, q0: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, ...]:
    """G, τ_gravity, τ_elastic and K = −∂Q/∂q at q0 under tensions f."""
    tension = ca.SX.sym("f", model.lengths.numel())
    q_force = -model.jacobian.T @ tension - model.tau_gravity - model.tau_elastic
    fn = ca.Function("calibration", [model.q, tension],
                     [model.jacobian, model.tau_gravity, model.tau_elastic,
                      -ca.jacobian(q_force, model.q)])
    g_mat, gravity, elastic, stiffness = (np.array(v, dtype=float) for v in fn(q0, f))
    return g_mat, gravity.ravel(), elastic.ravel(), stiffness


def _limits(spec: ModuleSpec, motor_unit: Spec | None) -> tuple[float, float]:
    """The module's own tension limits (the motor-unit's where it gives none)."""
    unit_lo, unit_hi = ((motor_unit.tension_min_n, motor_unit.tension_max_n)
                        if isinstance(motor_unit, MotorUnitSpec) else (5.0, 450.0))
    return (spec.tension_min_n if spec.tension_min_n is not None else unit_lo,
            spec.tension_max_n if spec.tension_max_n is not None else unit_hi)


def _stops(spec: ModuleSpec, g_mat: np.ndarray, others: np.ndarray, f: np.ndarray,
           friction: Callable[[np.ndarray], np.ndarray], side: np.ndarray,
           limits: tuple[float, float]) -> list[Problem]:
    approach = g_mat @ side  # each wire's length change as the module moves toward its stops
    sense = np.sign(approach)  # −1: wound in (arrives with less), +1: paid out (pulls with more)

    def by_wires(tension: np.ndarray) -> np.ndarray:
        """Per master: the wires' force into its stop as the module arrives there."""
        arriving = np.maximum(tension + sense * friction(tension), 0.0)
        return side * (-g_mat.T @ arriving)

    at_stop = side != 0

    def need(tension: np.ndarray) -> np.ndarray:
        return STOP_MARGIN * (np.abs(g_mat).T @ tension + np.abs(others))

    def holds(tension: np.ndarray) -> bool:
        return bool(np.all((by_wires(tension) + side * others - need(tension))[at_stop] >= 0))

    if holds(f):
        return []
    fix = _fix(spec, holds, f, sense, limits)
    wires, rest, needed = by_wires(f), side * others, need(f)
    problems = []
    for j in np.nonzero(at_stop)[0]:
        if wires[j] + rest[j] >= needed[j]:
            continue
        m = spec.masters[j]
        unit = "N m" if m.type == "revolute" else "N"
        problems.append(Problem(
            spec.source, "calibration.tension_n",
            f"the declared tensions do not hold master '{m.name}' on its "
            f"{'lower' if side[j] < 0 else 'upper'} stop at q0: arriving there (the Wire Detach "
            f"Units' friction against the motion) the wires press it with {wires[j]:.3g} {unit}, "
            f"gravity and springs with {rest[j]:.3g} {unit}, and it needs {needed[j]:.2g} {unit} "
            f"to stay; {fix}"))
    return problems


def _fix(spec: ModuleSpec, holds: Callable[[np.ndarray], bool], f: np.ndarray,
         sense: np.ndarray, limits: tuple[float, float]) -> str:
    """The one wire whose tension, raised or lowered within the module's limits, holds every
    stop with the least change.

    A wire wound in on the way to the stops keeps at least the module's minimum (it
    arrives with less); one paid out arrives with more and may calibrate below it.
    """
    lo_n, hi_n = limits
    best: tuple[float, str] | None = None
    for w, wire in enumerate(spec.wires):
        floor = lo_n if sense[w] <= 0 else 0.1
        for target in (hi_n, floor):
            if (target - f[w]) * (1 if target == hi_n else -1) <= 0:
                continue  # already at that end
            trial = f.copy()
            trial[w] = target
            if not holds(trial):
                continue
            good, bad = target, f[w]
            for _ in range(60):  # bisection between the declared (fails) and the target (holds)
                trial[w] = 0.5 * (good + bad)
                good, bad = (trial[w], bad) if holds(trial) else (good, trial[w])
            raise_it = good > f[w]
            value = min(hi_n, np.ceil(good)) if raise_it else max(floor, np.floor(10 * good) / 10)
            below = (f" (below the {lo_n:g} N minimum: it is paid out and arrives taut)"
                     if not raise_it and value < lo_n else "")
            text = (f"{'raise' if raise_it else 'lower'} calibration.tension_n {wire.name} to "
                    f"{'at least' if raise_it else 'at most'} {value:g} N (declared {f[w]:g} N)"
                    f"{below}")
            change = abs(np.log(good / f[w]))
            if best is None or change < best[0]:
                best = (change, text)
    if best is None:
        return (f"no single wire's tension within the module's limits [{lo_n:g}, {hi_n:g}] N "
                "holds it there: change q0, the springs or the routing")
    return best[1]


def _equilibrium(spec: ModuleSpec, stiffness: np.ndarray, q_force: np.ndarray,
                 interior: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[Problem]:
    k = stiffness[np.ix_(interior, interior)]
    names = [m.name for m, inside in zip(spec.masters, interior, strict=True) if inside]
    if np.any(np.linalg.eigvalsh(0.5 * (k + k.T)) <= 0):
        stops = "; ".join(f"{spec.masters[j].name} at {lo[j]:g} or {hi[j]:g}"
                          for j in np.nonzero(interior)[0])
        k_text = ", ".join(f"{v:.3g}" for v in np.diag(k))
        if spec.calibration.method == "joint_limit":
            advice = (f"method joint_limit needs q0 on a stop ({stops}), pressed there by the "
                      "tensions, or tensions light enough that gravity and springs hold it")
        else:
            advice = (f"put q0 on a stop ({stops}) and calibrate against it (method: "
                      "joint_limit), or lighten the tensions")
        return [Problem(spec.source, "calibration.q0",
                        f"q0 is not a stable rest pose for {', '.join(names)}: gravity, springs "
                        "and the declared tensions do not pull the module back to it when moved "
                        f"(restoring stiffness {k_text} N m/rad, needs > 0); {advice}")]
    offset = np.linalg.solve(k, np.asarray(q_force).ravel()[interior])
    problems = []
    masters = [m for m, inside in zip(spec.masters, interior, strict=True) if inside]
    for m, d in zip(masters, offset, strict=True):
        if abs(d) > SETTLE_TOL[m.type]:
            unit = "rad" if m.type == "revolute" else "m"
            problems.append(Problem(
                spec.source, f"calibration.q0.{m.name}",
                f"with the declared tensions the module settles {d:+.3g} {unit} from q0 in "
                f"'{m.name}' (tolerance {SETTLE_TOL[m.type]:g} {unit}): gravity, springs and "
                "wires do not balance at q0; give q0 the pose they settle at, or tensions "
                "that balance there"))
    return problems


def _located(spec: ModuleSpec, problem: Problem) -> Problem:
    try:
        data = yaml_lines.load(Path(spec.source).read_bytes())
    except (OSError, ValueError):
        return problem
    return Problem(problem.file, problem.path, problem.message,
                   yaml_lines.line_of(data, problem.path))
