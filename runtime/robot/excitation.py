"""The identification's excitation: each wire's tension cycled while the module rests on its stops.

A module calibrated against its joint limits (`calibration.method: joint_limit`)
rests at a pose fixed by contact, and one wire (the calibration's strongest)
pushes every master into its stop. Cycling a wire's tension there moves its
motor only by the wire's stretch and the friction's play, which is what
`runtime.robot.ident_fit` fits. When another wire's tension rises, the holding
wire rises with it, by enough (×`MARGIN`, from G(q0)) that the net torque
still pushes every master into its stop: the pose does not move.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from runtime.core.errors import RefusedCommand
from runtime.model.module import CompiledModule
from runtime.model.wiring import Wiring
from runtime.motors.events import MotorFeedback

MARGIN = 1.5  # the holding wire's rise over what just keeps the stops loaded
HOLD_RISE_N = 150.0  # the holding wire's own cycle
OTHER_RISE_N = 80.0  # every other wire's cycle
RAMP_S = 1.5  # each rise and each fall: slow enough to be quasi-static (the fit assumes it)
CYCLES = 2
LIMIT_SHARE = 0.8  # of each wire's maximum tension, never exceeded
AT_STOP = 1e-9  # q0 this close to a limit counts as on the stop
# phase 2: the torque that presses each master into a corner's stop. On the way there the
# units' friction holds back every wire's tension by its band (5-15 N, up to 0.7 N m on a
# master at 2× the paper's friction) and the masses are ±15 % off the description's: 1 N m
# left the rigid arm short of its corners on robot 0, 3 N m reaches them
PUSH_NM = 3.0
CORNER_MIN_N = 10.0  # above the tension minimum, every wire, in a corner
MOVE_S = 2.5  # from one corner to the next, the tensions ramped
REST_S = 3.0  # resting in a corner
CORNER_KD = 0.15  # N m s/rad: the motors' damping on the way (0.4 took 6 s over the range)
AVERAGE_S = 0.6  # the end of the rest that is averaged
WIDEN = 0.1  # the estimator's bounds while excited: each range's share beyond both stops


@dataclass(frozen=True)
class Corner:
    """A corner of the joint range the second phase pushes the module into, and when it rests."""

    side: np.ndarray  # per master: −1 on its lower stop, +1 on its upper
    q: np.ndarray  # the pose the description gives it
    tension_n: np.ndarray
    rest_s: tuple[float, float]  # the samples averaged there (from, to)


@dataclass(frozen=True)
class ExcitationPlan:
    """Knots of the per-wire tension: piecewise linear in time from the calibration tension.

    Phase 1 (until `corners_from_s`) cycles each wire on the calibration stops; phase 2 pushes
    the module into every other corner of its joint range in turn (`corners`), the motors
    damping the way there (`kd_nm_s_rad`), and back onto the calibration stops."""

    hold: int  # the wire that holds the module on its stops
    times_s: np.ndarray  # knots, from 0
    tension_n: np.ndarray  # knots × wires
    corners_from_s: float = math.inf
    corners: tuple[Corner, ...] = ()
    kd_nm_s_rad: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def cycles_s(self) -> np.ndarray:
        """When each cycle of phase 1 (a rise and its fall) starts: the jackknife's blocks."""
        return self.times_s[(self.times_s < self.corners_from_s - RAMP_S / 2)][:-1:2]

    def at(self, t_s: float) -> np.ndarray:
        return np.array([np.interp(t_s, self.times_s, self.tension_n[:, i])
                         for i in range(self.tension_n.shape[1])])


def plan(module: CompiledModule, wiring: Wiring) -> ExcitationPlan:
    """The excitation for this module, or RefusedCommand saying why it has none."""
    body = module.body
    assert body is not None
    cal = body.calibration
    name = module.name
    if cal.method != "joint_limit":
        raise RefusedCommand(
            f"identify {name}: it calibrates by {cal.method}, not against its joint limits; "
            "identification needs the pose fixed on the stops (see docs/identification.md)")
    side = np.where(np.abs(cal.q0 - body.q_lo) <= AT_STOP, -1.0,
                    np.where(np.abs(cal.q0 - body.q_hi) <= AT_STOP, 1.0, 0.0))
    if not np.all(side):
        free = [m.name for m, s in zip(body.masters, side, strict=True) if s == 0.0]
        raise RefusedCommand(f"identify {name}: q0 leaves {', '.join(free)} off its stops")
    (G,) = module["G"](cal.q0)  # wires × masters: τ = −Gᵀ f
    push = -G * side  # per wire and master: > 0 pushes that master into its stop
    hold = int(np.argmax(cal.tension_n))
    if not np.all(push[hold] > 0.0):
        raise RefusedCommand(f"identify {name}: its calibration wire "
                             f"{body.wires[hold].name} does not push every master into its "
                             "stop; the pose would move under the excitation")
    f_cal = np.asarray(cal.tension_n, float)
    f_top = LIMIT_SHARE * np.asarray(wiring.f_max_n, float)
    knots = [f_cal.copy()]
    for i in range(len(f_cal)):
        rise = np.zeros(len(f_cal))
        if i == hold:
            rise[hold] = HOLD_RISE_N
        else:
            rise[i] = OTHER_RISE_N
            # what wire i pulls out of a stop, the holding wire pushes back in, × MARGIN
            rise[hold] = MARGIN * OTHER_RISE_N * float(np.max(np.maximum(-push[i], 0.0)
                                                              / push[hold]))
        room = np.min(np.where(rise > 0, (f_top - f_cal) / np.where(rise > 0, rise, 1), np.inf))
        rise *= min(1.0, float(room))
        for _ in range(CYCLES):
            knots += [f_cal + rise, f_cal.copy()]
    times = list(np.arange(len(knots)) * RAMP_S)
    knots.append(f_cal.copy())
    times.append(times[-1] + RAMP_S / 3)
    start = t = times[-1]
    corners: list[Corner] = []
    more_t: list[float] = []
    more_f: list[np.ndarray] = []
    for c in _corners(side):
        q_c = np.where(c < 0, body.q_lo, body.q_hi)
        f_c = corner_tensions(module, wiring, q_c, c)
        if f_c is None:  # the wires cannot press it there: phase 1 alone
            corners = []
            break
        more_t += [t + MOVE_S, t + MOVE_S + REST_S]
        more_f += [f_c, f_c]
        t += MOVE_S + REST_S
        corners.append(Corner(c, q_c, f_c, (t - AVERAGE_S, t)))
    if corners:
        times += [*more_t, t + MOVE_S, t + MOVE_S + REST_S]
        knots += [*more_f, f_cal.copy(), f_cal.copy()]
    return ExcitationPlan(hold, np.array(times), np.vstack(knots), start if corners else math.inf,
                          tuple(corners), CORNER_KD)


def _corners(side: np.ndarray) -> list[np.ndarray]:
    """Every other corner of the joint box, each one master's stop away from the last."""
    n = len(side)
    gray = [k ^ (k >> 1) for k in range(1, 2 ** n)]  # one stop changes at a time
    return [np.where([(g >> j) & 1 for j in range(n)], -side, side).astype(float) for g in gray]


def corner_tensions(module: CompiledModule, wiring: Wiring, q: np.ndarray,
                    side: np.ndarray) -> np.ndarray | None:
    """The least tensions (≥ the minimum + a margin) that press every master into the corner's
    stop by at least PUSH_NM (against gravity as the description has it); None if the wires
    cannot. A small QP, solved by trying every active set (a few wires, a few masters)."""
    (G,) = module["G"](q)
    (tau_g,) = module["tau_gravity"](q)
    A = -(G * side).T  # masters × wires: the torque into each stop per newton
    b = np.full(len(side), PUSH_NM) + side * tau_g
    lo = np.asarray(wiring.f_min_n, float) + CORNER_MIN_N
    hi = LIMIT_SHARE * np.asarray(wiring.f_max_n, float)
    nq, nw = A.shape
    best = None
    for tight in itertools.product((False, True), repeat=nq):
        for floor in itertools.product((False, True), repeat=nw):
            t, fl = np.array(tight), np.array(floor)
            f = lo.copy()
            if t.any() and (~fl).any():
                rhs = b[t] - A[np.ix_(t, fl)] @ lo[fl]
                f[~fl] = np.linalg.lstsq(A[np.ix_(t, ~fl)], rhs, rcond=None)[0]
            ok = (np.all(A @ f >= b - 1e-9) and np.all(f >= lo - 1e-9)
                  and np.all(f <= hi))
            if ok and (best is None or f @ f < best @ best):
                best = f
    return best


@dataclass
class Excitation:
    """One excitation under way: the tension it asks for now, and what the motors said."""

    plan: ExcitationPlan
    t0_s: float
    motor_index: tuple[int, ...]
    t_s: list[float] = field(default_factory=list)
    theta_rad: list[list[float]] = field(default_factory=list)
    torque_nm: list[list[float]] = field(default_factory=list)
    finished: bool = False  # the robot has let it go (done, or the module left CALIBRATE)
    bounds: tuple[np.ndarray, np.ndarray] | None = None  # the estimator's, while widened

    def done(self, t_s: float) -> bool:
        return t_s - self.t0_s >= self.plan.duration_s

    def tension(self, t_s: float) -> np.ndarray:
        return self.plan.at(t_s - self.t0_s)

    def kd_nm_s_rad(self, t_s: float) -> float:
        return self.plan.kd_nm_s_rad if t_s - self.t0_s >= self.plan.corners_from_s else 0.0

    def record(self, t_s: float, feedback: Sequence[MotorFeedback]) -> None:
        """This tick's angles and torques of the module's motors (raw)."""
        if self.done(t_s):
            return
        self.t_s.append(t_s - self.t0_s)
        self.theta_rad.append([feedback[i].position_rad for i in self.motor_index])
        self.torque_nm.append([feedback[i].torque_nm for i in self.motor_index])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.t_s), np.array(self.theta_rad), np.array(self.torque_nm)
