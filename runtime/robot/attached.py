"""One attached module at run time: its state machine, its control state and what it commands.

An `AttachedModule` owns the data side of a loaded module (a `ControlStep`
with its own buffers), the paper's state (FREE, ATTACH, CALIBRATE, CONTROL)
and the phase that state is in (feeling for features, settling, a move, a
grasp). Each tick it takes its motors' feedback and sets one command per
wire. Nothing here talks to the bus or prints: the robot gathers and
scatters, the loop decides when, notes go to whoever listens.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from runtime.control.control_step import ControlStep
from runtime.control.trajectory import MinJerkMove, shaped_move
from runtime.core.errors import RefusedCommand
from runtime.core.notes import Level, Note, NoteSink
from runtime.model.module import CompiledModule
from runtime.model.wiring import Wiring
from runtime.motors.config import MotorUnitConfig
from runtime.motors.events import FREE, MotorCommand, MotorFeedback
from runtime.robot.calibration import CalibrateSettings, Calibrating
from runtime.robot.engagement import Attaching, AttachSettings
from runtime.robot.grasp import GraspWatch
from runtime.robot.states import Request, State, next_state, refusal


@dataclass(frozen=True, slots=True)
class Settings:
    """How the runtime runs every module's states (one per `dwd run`)."""

    attach: AttachSettings = field(default_factory=AttachSettings)
    calibrate: CalibrateSettings = field(default_factory=CalibrateSettings)
    stall_speed: float = 0.05  # a closing has stalled below this fraction of the range per s
    stall_s: float = 0.3
    #: CALIBRATE → CONTROL: the tensions pass from the calibration's to the controller's over
    #: this long (dropping 160 N to 20 N at once jerks the arm and unloads 2 mm of wire stretch).
    #: In 0.3 s the rigid arm swings off its stops faster than a wire wound in at its minimum
    #: can follow against twice the paper's friction: robot 0's w_a went slack (true tension 0)
    #: for 0.4 s; over 1 s it stays taut (1.7 N at the least).
    blend_s: float = 1.0
    #: A grasp closes in tension mode; without damping the rotor (about 4 kg through a 16 mm
    #: pulley) runs into the object and the impact is locked into the wire by the friction
    #: band (robot 0's parallel gripper stalled at 38 N for 30 N commanded: 0.3 mm of
    #: stretch the estimator does not see, 0.6 mm of jaw width). The motor's own Kd about zero
    #: speed slows the closing to a creep (a few rad/s) and leaves the stall's tension alone.
    grasp_kd_nm_s_rad: float = 0.1


class AttachedModule:
    """A module on the robot: state machine, control state and per-wire commands."""

    def __init__(self, module: CompiledModule, wiring: Wiring, unit: MotorUnitConfig,
                 settings: Settings, period_s: float) -> None:
        """RefusedCommand if the module's declared gains are unstable at this control period."""
        body = module.body
        if body is None:
            raise RefusedCommand(f"{module.name} is a {module.kind}; only arms and "
                                 "end-effectors attach")
        self.name = module.name
        self.module = module
        self.body = body
        self.wiring = wiring
        self.settings = settings
        self.control = ControlStep(module, wiring, period_s=period_s)
        self.motor_names = tuple(unit.motors[i].name for i in wiring.motor_index)
        # An arm's Bowden path (ee_mount.wire_slot) engages at the motor-arm detacher too: its
        # motor turns along during the arm's ATTACH, so that an end-effector attached later
        # only waits for the arm-ee feature (paper: ~1 s). No wire loads it yet, so its catch
        # cannot be felt here; the end-effector's ATTACH detects the whole path.
        mount = body.ee_mount
        self.bowden_motor = None if mount is None else unit.motor_of_slot(mount.wire_slot)
        self._bowden_turn = FREE
        if self.bowden_motor is not None:
            a = settings.attach
            self._bowden_turn = MotorCommand(0.0, unit.motors[self.bowden_motor].sign *
                                             a.speed_rad_s, a.kd_nm_s_rad)
        self.state = State.FREE
        self.calibrated = False
        self.attaching: Attaching | None = None
        self.calibrating: Calibrating | None = None
        self.move: MinJerkMove | None = None
        self.grasp: GraspWatch | None = None
        self.width_goal_m: float | None = None  # a `width` under way: say what it reached
        self.stepped = False  # the control step ran this tick (its outputs are current)
        n = len(wiring.motor_index)
        self.commands: list[MotorCommand] = [FREE] * n
        self._cal_torque = [float(t) for t in
                            wiring.sign * wiring.radius_m * body.calibration.tension_n]
        self._idx = wiring.motor_index
        self._theta = np.zeros(n)
        self._omega = np.zeros(n)
        span = body.q_hi - body.q_lo
        self._still = settings.stall_speed * span
        self._still_list = self._still.tolist()
        self._still_since: float | None = None  # CONTROL: no move and q̂ still since then
        self._t_s = 0.0
        self._blend_until = -1.0  # CONTROL entered from a held calibration: blend until then
        self._cal_f = [float(f) for f in body.calibration.tension_n]

    @property
    def engaged(self) -> bool:
        """Every path has engaged (in this ATTACH) or the module got past ATTACH."""
        if self.state is State.ATTACH:
            return self.attaching is not None and self.attaching.all_engaged
        return self.state in (State.CALIBRATE, State.CONTROL)

    @property
    def holding_calibration(self) -> bool:
        """In CALIBRATE with the calibration finished: ready for CONTROL, or to be excited."""
        return self.state is State.CALIBRATE and self.calibrated

    @property
    def settled(self) -> bool:
        """Calibration finished, or in CONTROL: no move under way and the estimate is still."""
        if self.state is State.CALIBRATE:
            return self.calibrated
        if self.state is State.CONTROL:
            return self._still_since is not None and (
                self._t_s - self._still_since >= self.settings.stall_s)
        return False

    def bowden_command(self) -> MotorCommand:
        """What the arm's Bowden motor does while no end-effector is on: turn during ATTACH."""
        a = self.attaching
        if self.state is State.ATTACH and a is not None and not a.all_engaged:
            return self._bowden_turn
        return FREE

    # ------------------------------------------------------------------ requests

    def request(self, req: Request, t_s: float, notes: NoteSink, *, force: bool = False,
                reason: str = "", fault: bool = False) -> None:
        """Apply a state request at a tick boundary; raises RefusedCommand, state unchanged."""
        why = refusal(self.name, self.state, req, calibrated=self.calibrated)
        if why:
            raise RefusedCommand(why)
        if (req is Request.CALIBRATE and self.state is State.ATTACH and not force
                and self.attaching is not None and not self.attaching.all_engaged):
            raise RefusedCommand(
                f"{self.name}: paths not engaged yet ({', '.join(self.attaching.waiting())}); "
                f"wait engaged {self.name}, or calibrate {self.name} --force")
        before, self.state = self.state, next_state(self.state, req)
        self.attaching = self.calibrating = self.move = self.grasp = None
        self.width_goal_m = None
        self.stepped = False
        self._still_since = None
        if self.state is State.FREE:
            self.commands[:] = [FREE] * len(self.commands)
        elif self.state is State.ATTACH:
            self.attaching = Attaching(self.motor_names, self.wiring.sign, self.wiring.radius_m,
                                       self.wiring.f_min_n, t_s, self.settings.attach)
        elif self.state is State.CALIBRATE:
            self.calibrated = False
            self.calibrating = Calibrating(t_s, self.body.calibration.settle_s,
                                           self.settings.calibrate)
            self.commands[:] = [MotorCommand(t) for t in self._cal_torque]
        elif self.state is State.CONTROL:
            step = self.control
            step.command_tension(None)
            step.reset(step.q_hat_last.copy())  # hold where the estimate is: q_ref = q̂, no integral
            self._blend_until = t_s + self.settings.blend_s
        why = f" ({reason})" if reason else ""
        notes(Note(t_s, self.name, "fault" if fault else "state",
                   f"{self.name}: {before} -> {self.state}{why}",
                   Level.ERROR if fault else Level.INFO))

    def target(self, q: np.ndarray, t_s: float, duration_s: float | None = None) -> float:
        """Move q_ref to `q` along a minimum-jerk path, no faster than the description's
        `max_speed` (`shaped_move`); returns its duration. CONTROL only."""
        self._need_control("target")
        lo, hi = self.body.q_lo, self.body.q_hi
        bad = [f"{m.name}={v:g} {m.unit} outside [{m.lo:g}, {m.hi:g}]"
               for m, v in zip(self.body.masters, q, strict=True)
               if not np.isfinite(v) or not m.lo <= v <= m.hi]
        if bad:
            raise RefusedCommand(f"{self.name}: target refused: {'; '.join(bad)}")
        step = self.control
        step.command_tension(None)
        self.move = shaped_move(step.q_ref.copy(), np.clip(q, lo, hi), t_s,
                                self.body.control.max_speed, duration_s)
        self.grasp = None
        self.width_goal_m = None
        self._still_since = None
        return self.move.duration_s

    def target_width(self, width_m: float, t_s: float) -> float:
        """Width mode (parallel gripper): move the jaws to `width_m` apart; once they stop, a
        note says the width they reached and, if short, why. Returns the move's duration."""
        declared = self.body.control
        if declared.width_open_m is None:
            raise RefusedCommand(f"{self.name} has no width mode "
                                 f"(modes: {', '.join(declared.modes)})")
        took = self.target(np.array([(width_m - declared.width_open_m)
                                     / declared.width_per_master]), t_s)
        self.width_goal_m = width_m
        return took

    def grasp_at(self, tension_n: float, t_s: float) -> None:
        """Close by a wire tension (end-effectors): tension mode; a stall is reported."""
        self._need_control("grasp")
        if self.body.kind != "end_effector":
            raise RefusedCommand(f"{self.name} is an arm; grasp, open and width are for "
                                 "end-effectors")
        lo, hi = float(self.wiring.f_min_n[0]), float(self.wiring.f_max_n[0])
        if not (np.isfinite(tension_n) and lo <= tension_n <= hi):
            raise RefusedCommand(f"{self.name}: grasp tension {tension_n:g} N outside its "
                                 f"limits [{lo:g}, {hi:g}] N")
        self.move = None
        self.width_goal_m = None
        self.control.command_tension(tension_n)
        self.grasp = GraspWatch(t_s, self._still)
        self._still_since = None

    def _need_control(self, what: str) -> None:
        if self.state is not State.CONTROL:
            raise RefusedCommand(f"{self.name}: {what} needs CONTROL (state {self.state}); "
                                 f"run control {self.name}")

    # ------------------------------------------------------------------ the tick

    def tick(self, t_s: float, dt_s: float, feedback: Sequence[MotorFeedback],
             notes: NoteSink) -> None:
        """Take this tick's motor feedback (whole unit, raw) and set the next commands."""
        self._theta[:] = [feedback[i].position_rad for i in self._idx]
        self._omega[:] = [feedback[i].velocity_rad_s for i in self._idx]
        self.stepped = False
        self._t_s = t_s
        state = self.state
        if state is State.FREE:
            return
        if state is State.ATTACH:
            self._tick_attach(t_s, notes)
        elif state is State.CALIBRATE:
            self._tick_calibrate(t_s, dt_s, notes)
        else:
            self._tick_control(t_s, dt_s, notes)

    def _tick_attach(self, t_s: float, notes: NoteSink) -> None:
        a = self.attaching
        assert a is not None
        caught = a.update(t_s, self._omega)
        for i in caught:
            notes(Note(t_s, self.name, "engaged",
                       f"{self.name}: {self.motor_names[i]} engaged after "
                       f"{a.engaged_at[i]:.2f} s"))
        if caught and a.all_engaged:
            notes(Note(t_s, self.name, "engaged_all",
                       f"{self.name}: every path engaged; holding "
                       f"{self.wiring.f_min_n[0]:g} N; calibrate {self.name} next"))
        if a.timed_out(t_s):
            self.request(Request.FREE, t_s, notes, fault=True, reason=(
                f"ATTACH timed out after {a.settings.timeout_s:g} s; not engaged: "
                f"{', '.join(a.waiting())}"))
            return
        for i in range(len(self.commands)):
            self.commands[i] = a.command(i)

    def _tick_calibrate(self, t_s: float, dt_s: float, notes: NoteSink) -> None:
        cal = self.calibrating
        assert cal is not None
        if not cal.done:
            if cal.update(t_s, self._omega):
                self.control.calibrate(self._theta)
                self.control.command_tension(self.body.calibration.tension_n)
                self.calibrated = True
                notes(Note(t_s, self.name, "calibrated",
                           f"{self.name}: calibrated after {t_s - cal.t0_s:.2f} s at q0 = "
                           f"{_fmt(self.body.calibration.q0)}; control {self.name} next"))
                self._hold_calibration(dt_s)  # outputs current from this tick on
            elif cal.timed_out(t_s):
                self.request(Request.FREE, t_s, notes, fault=True, reason=(
                    f"CALIBRATE did not settle within {cal.settings.timeout_s:g} s"))
            return
        self._hold_calibration(dt_s)

    def _hold_calibration(self, dt_s: float) -> None:
        """Settled: keep the YAML's tensions as they are (they may lie below the control
        minimum, as a gripper's opening band needs) and estimate, so q̂ can be seen at q0."""
        self._step(dt_s)
        self.commands[:] = [MotorCommand(t) for t in self._cal_torque]
        self.control.sent(self._cal_f)

    def _tick_control(self, t_s: float, dt_s: float, notes: NoteSink) -> None:
        step = self.control
        if self.move is not None:
            self.move.write(t_s, step.q_ref, step.dq_ref)
            if self.move.done(t_s):
                self.move = None
        self._step(dt_s)
        g = self.grasp
        if g is not None and g.update(t_s, step.out.dq_hat, self.settings.stall_s):
            notes(Note(t_s, self.name, "grasp", self._closed_text()))
        still = self.move is None and (g is None or g.reported) and all(
            abs(v) < lim for v, lim in zip(step.out.dq_hat.tolist(), self._still_list, strict=True))
        if not still:
            self._still_since = None
        elif self._still_since is None:
            self._still_since = t_s
        if self.width_goal_m is not None and self.settled:
            notes(Note(t_s, self.name, "width", width_reached(self, self.width_goal_m)))
            self.width_goal_m = None

    def _step(self, dt_s: float) -> None:
        out = self.control.tick(self._theta, self._omega, dt_s)  # ControlStep copies them in
        self.stepped = True
        torques = out.T_ref_nm.tolist()
        if self._t_s < self._blend_until:
            torques = self._blend(out.f_ref_n.tolist())
        # the MIT command: the torque, and the motor's own damping about the planned speed
        kds = out.kd_ref.tolist()
        if self.grasp is not None:  # a grasp: tension mode, damped about zero speed
            kds = [self.settings.grasp_kd_nm_s_rad] * len(kds)
        for i, (t, v, kd) in enumerate(zip(torques, out.omega_ref.tolist(), kds, strict=True)):
            self.commands[i] = MotorCommand(t, v, kd)

    def _blend(self, f_ref: list[float]) -> list[float]:
        """Bumpless transfer from the calibration tensions to the controller's: the torques."""
        a = 1.0 - (self._blend_until - self._t_s) / self.settings.blend_s
        f = [(1.0 - a) * f_cal + a * f_ctl for f_cal, f_ctl in zip(self._cal_f, f_ref, strict=True)]
        self.control.sent(f)
        w = self.wiring
        return [float(s) * w.radius_m * x for s, x in zip(w.sign, f, strict=True)]

    def _closed_text(self) -> str:
        if self.body.control.width_open_m is not None:
            return (f"{self.name}: closing stalled; the jaws read "
                    f"{self.control.width_m() * 1000:.1f} mm apart")
        return f"{self.name}: closing stalled at {_fmt(self.control.out.q_hat)}"

    # ------------------------------------------------------------------ reading

    def status(self) -> str:
        step, out = self.control, self.control.out
        parts = [f"{self.name:22s} {self.state:9s}"]
        if self.state is State.ATTACH and self.attaching is not None:
            a = self.attaching
            done = [f"{n} ({t:.1f} s)" for n, t in zip(self.motor_names, a.engaged_at,
                                                       strict=True) if t is not None]
            parts.append(f"{self._t_s - a.t0_s:.0f} s: turning {', '.join(a.waiting()) or '-'}"
                         f"; engaged {', '.join(done) or '-'}")
        elif self.state is State.CALIBRATE and not self.calibrated:
            parts.append("settling")
        if self.stepped or self.state is State.CONTROL:
            parts.append(f"q̂ {_fmt(out.q_hat)}  q_ref {_fmt(step.q_ref)}  "
                         f"f_ref {_fmt(out.f_ref_n, '.1f')} N  converged "
                         f"{int(out.converged[0])}")
        if self.body.control.width_open_m is not None and (
                self.stepped or self.state is State.CONTROL):
            parts.append(f"jaws {step.width_m() * 1000:.1f} mm")
        if self.move is not None:
            parts.append("moving")
        return "  ".join(parts)


WIDTH_TOL_M = 0.5e-3  # a width this close to the one asked for is reached


def width_reached(m: AttachedModule, asked_m: float) -> str:
    """What a `width` reached, in the jaws' millimetres, and why it stopped short: the
    wire at a tension limit (the band wins below the minimum, the motor's limit above)
    or the jaws stopped with the wire in range (something between them)."""
    got = m.control.width_m()
    said = f"{m.name}: the jaws are {got * 1000:.1f} mm apart"
    if abs(got - asked_m) <= WIDTH_TOL_M:
        return f"{said} (asked {asked_m * 1000:.1f} mm)"
    f = float(m.control.out.f_ref_n[0])
    lo, hi = float(m.wiring.f_min_n[0]), float(m.wiring.f_max_n[0])
    wider = "wider" if got > asked_m else "narrower"
    short = (f"{said}, {abs(got - asked_m) * 1000:.1f} mm {wider} than the "
             f"{asked_m * 1000:.1f} mm asked")
    if f >= hi - 0.01 * (hi - lo):
        why = f"the wire is at its {hi:g} N limit"
    elif f <= lo + 0.01 * (hi - lo):
        why = (f"the wire is at its {lo:g} N minimum: the band cannot open them further "
               "against the friction along the wire's path")
    elif got > asked_m:
        why = (f"they stopped with the wire at {f:.1f} N, inside its {lo:g}..{hi:g} N: the "
               "friction along the wire's path holds them (or something is between them)")
    else:
        why = (f"they stopped with the wire at {f:.1f} N: the band's pull does not beat the "
               "wire's tension and the friction along its path")
    return f"{short}: {why}"


def _fmt(values: np.ndarray, spec: str = ".4f") -> str:
    return "[" + ", ".join(format(float(v), spec) for v in values) + "]"
