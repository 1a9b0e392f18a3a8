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


@dataclass(frozen=True)
class ExcitationPlan:
    """Knots of the per-wire tension: piecewise linear in time from the calibration tension."""

    hold: int  # the wire that holds the module on its stops
    times_s: np.ndarray  # knots, from 0
    tension_n: np.ndarray  # knots × wires

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def cycles_s(self) -> np.ndarray:
        """When each cycle (a rise and its fall) starts: the fit's jackknife blocks."""
        return self.times_s[:-2:2]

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
    times = np.arange(len(knots)) * RAMP_S
    return ExcitationPlan(hold, np.append(times, times[-1] + RAMP_S / 3),
                          np.vstack([*knots, f_cal]))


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

    def done(self, t_s: float) -> bool:
        return t_s - self.t0_s >= self.plan.duration_s

    def tension(self, t_s: float) -> np.ndarray:
        return self.plan.at(t_s - self.t0_s)

    def record(self, t_s: float, feedback: Sequence[MotorFeedback]) -> None:
        """This tick's angles and torques of the module's motors (raw)."""
        if self.done(t_s):
            return
        self.t_s.append(t_s - self.t0_s)
        self.theta_rad.append([feedback[i].position_rad for i in self.motor_index])
        self.torque_nm.append([feedback[i].torque_nm for i in self.motor_index])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.t_s), np.array(self.theta_rad), np.array(self.torque_nm)
