"""The data side of one attached module's control: its own binding of the generated `step`.

The CompiledModule stays immutable; this object holds what changes while the
module runs (l0 and θ0 from calibration, q̂, the integrator, the last two
ticks' tensions) in the input buffers of its own `Binding` of `step`, so one tick
writes three small arrays, crosses into C once, and feeds q̂, the integrator
and the tensions back in place. Two ControlSteps of one module share nothing;
after the module is unloaded `tick` raises `ModuleUnloaded` rather than
calling into a closed library.

It is made for one control period: the gains it writes are the module's
declared response at that period (`runtime.control.gains`), and it refuses a period
at which they would be unstable (`runtime.control.stability`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.control.gains import LoopGains, constant_inputs, loop_gains
from runtime.control.stability import StabilityReport, check_rate
from runtime.core.errors import ConfigError, RefusedCommand
from runtime.model.module import Binding, CompiledModule
from runtime.model.wiring import Wiring


@dataclass(frozen=True)
class StepOutputs:
    """Views of the step's output buffers: valid until the next tick (copy to keep)."""

    T_ref_nm: np.ndarray
    q_hat: np.ndarray
    dq_hat: np.ndarray
    f_ref_n: np.ndarray
    tau_ref: np.ndarray
    integ: np.ndarray
    residual_m: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    tau_unmet: np.ndarray
    qp_ok: np.ndarray
    integ_held: np.ndarray  # per master: 1 where the integrator held (saturation, tension mode)
    f_applied_next: np.ndarray  # the tension the next tick's angles are measured under
    omega_ref: np.ndarray  # per wire: the motor's velocity set-point (raw rad/s, planned motion)
    kd_ref: np.ndarray  # per wire: the motor's Kd about it (0 in tension mode)


class ControlStep:
    """One module's compiled control step with its parameters written for one control period."""

    def __init__(self, module: CompiledModule, wiring: Wiring, *, period_s: float):
        """Bind the step for a loop running every `period_s`; RefusedCommand if unstable there."""
        if module.body is None:
            raise ConfigError(f"{module.name} is a {module.kind}: only arms and end-effectors "
                              "have a control step")
        self.module = module
        self.body = body = module.body
        self.wiring = wiring
        # step_feedback: the generated step that also copies its state back in C
        self._fn = fn = module["step_feedback"].bind()
        self._h = module["loaded_lengths"].bind()
        self.theta, self.omega = fn.input("theta"), fn.input("omega")
        self.q_ref, self.dq_ref = fn.input("q_ref"), fn.input("dq_ref")
        self._dt, self._l0, self._theta0 = fn.input("dt"), fn.input("l0"), fn.input("theta0")
        self._q_prev, self._integ = fn.input("q_prev"), fn.input("integ")
        self._f_applied, self._f_sent = fn.input("f_applied"), fn.input("f_sent")
        self._mode, self._f_cmd = fn.input("tension_mode"), fn.input("f_cmd")
        self.out = StepOutputs(*fn.outputs)
        self._call = fn.call
        self._moment_arm: np.ndarray | None = None  # identified: wires × masters
        self._l0_cal = np.zeros(len(body.wires))  # l0 as calibrated (the correction rides on it)
        self.gains: LoopGains
        self.stability: StabilityReport
        self._apply(loop_gains(body, period_s))
        self._f_cmd[...] = wiring.f_min_n
        self._f_applied[...] = self._f_sent[...] = body.calibration.tension_n
        self.reset(body.calibration.q0)

    def _apply(self, gains: LoopGains) -> None:
        report = check_rate(self.module, self.wiring, gains.period_s, gains=gains)
        for name, value in constant_inputs(self.body, self.wiring, gains).items():
            self._fn.input(name)[...] = value
        self.gains, self.stability = gains, report

    @property
    def step(self) -> Binding:
        """This state's binding of the generated step (its input buffers are the state)."""
        return self._fn

    def lengths(self, q: np.ndarray, f_n: np.ndarray | None = None) -> np.ndarray:
        """What the motors measure as l − l0 at pose q under tensions f (stiff wires: H(q))."""
        strain = np.zeros(len(self.body.wires)) if f_n is None else (
            self._fn.input("compliance") * f_n)
        return self._h(q, strain, self._fn.input("l_extra"))[0].copy()

    @property
    def q_lo(self) -> np.ndarray:
        return self._fn.input("q_lo")

    @property
    def q_hi(self) -> np.ndarray:
        return self._fn.input("q_hi")

    def retune(self, bandwidth_hz: np.ndarray | float | None = None,
               damping_ratio: np.ndarray | float | None = None,
               integral_time_s: np.ndarray | float | None = None,
               min_ticks_per_cycle: float | None = None,
               motor_kd_nm_s_rad: float | None = None) -> LoopGains:
        """Run with another response (the declared one where None); refused if unstable.

        For experiments (a rate study): the description's values are the defaults,
        and the stability check still refuses what would be unstable.
        """
        self._apply(loop_gains(self.body, self.gains.period_s, bandwidth_hz, damping_ratio,
                               integral_time_s, min_ticks_per_cycle, motor_kd_nm_s_rad))
        return self.gains

    def set_estimator_model(self, axial_stiffness_n: float | None = None,
                            extra_length_m: float = 0.0,
                            radius_growth_m_per_rad: float = 0.0) -> None:
        """Model wire stretch (EA, free length outside the path) and radius growth, or not.

        None/0 switch a term off; the description's `control.estimator` terms are the
        defaults. Takes effect at the next calibration (l0 depends on it).
        """
        nw = len(self.body.wires)
        fn = self._fn
        fn.input("compliance")[...] = 0.0 if axial_stiffness_n is None else (
            1.0 / axial_stiffness_n)
        fn.input("l_extra")[...] = np.full(nw, extra_length_m)
        fn.input("growth")[...] = radius_growth_m_per_rad

    def reset(self, q_hat: np.ndarray) -> None:
        """Start estimation from `q_hat` with an empty integrator."""
        self._q_prev[...] = q_hat
        self._integ[...] = 0.0
        self.q_ref[...] = q_hat
        self.dq_ref[...] = 0.0

    def calibrate(self, theta0: np.ndarray) -> np.ndarray:
        """Record l0 = −r·sign·θ0 − L(q0), the module resting at q0 under its calibration tension.

        L is H(q0) for stiff wires; with wire stretch modelled, the wires' length
        under `calibration.tension_n`. θ0 is also where the radius growth starts.
        """
        cal = self.body.calibration
        self._theta0[...] = theta0
        self._f_applied[...] = self._f_sent[...] = cal.tension_n
        self._l0[...] = (-self.wiring.radius_m * self.wiring.sign * theta0
                         - self.lengths(cal.q0, cal.tension_n))
        self._l0_cal[...] = self._l0
        self.reset(cal.q0)
        return self._l0.copy()

    def set_moment_arms(self, correction: np.ndarray | None) -> None:
        """An identified correction D (wires × masters) of the wires' moment arms, or None.

        The estimator then fits l − l0 = L(q) + D·(q − q0). The generated step takes l0 as an
        input, so each tick writes l0 + D·(q̂_prev − q0) there: exact at rest, one tick behind
        while moving (|G⁺D| is a few per cent: 2 µrad at 1 rad/s and 500 Hz)."""
        self._moment_arm = None if correction is None else np.array(correction, dtype=float)

    def sent(self, f_n: np.ndarray | list[float]) -> None:
        """The tension actually sent this tick, when the runtime sent other than f_ref (a held
        calibration, a blend into CONTROL): the stretch model reads the next angles under it."""
        self._f_sent[...] = f_n

    @property
    def q_hat_last(self) -> np.ndarray:
        """The latest estimate (the warm start of the next tick; q0 right after calibrate)."""
        return self._q_prev

    @property
    def l0(self) -> np.ndarray:
        return self._l0

    @property
    def tension_mode(self) -> bool:
        """Tensions are commanded (a grasp, the calibration's hold): q_ref is not followed."""
        return bool(self._mode.reshape(-1)[0])

    def command_tension(self, f_cmd_n: np.ndarray | float | None) -> None:
        """Tension mode with this wire tension (clamped to the limits); None: position mode."""
        if f_cmd_n is None:
            self._mode[...] = 0.0
        else:
            self._mode[...] = 1.0
            self._f_cmd[...] = f_cmd_n

    def width_m(self) -> float:
        """The opening the estimator sees: a stalled closing gives the grasped object's width."""
        c = self.body.control
        if c.width_open_m is None:
            raise RefusedCommand(f"{self.module.name} has no width mode")
        return c.width_open_m + c.width_per_master * float(self.out.q_hat[0])

    def tick(self, theta: np.ndarray, omega: np.ndarray, dt: float) -> StepOutputs:
        """Run one control step on raw motor angles/velocities; q_ref/dq_ref as set."""
        self.theta[:] = theta
        self.omega[:] = omega
        self._dt[0] = dt
        if self._moment_arm is not None:
            self._l0[...] = self._l0_cal + self._moment_arm @ (self._q_prev
                                                               - self.body.calibration.q0)
        self._call()  # also q_prev ← q̂, integ ← integ_next, f_applied ← f_sent ← f_ref, in C
        return self.out
