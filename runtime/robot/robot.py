"""The motor-unit plus what is attached to it: at most one arm, at most one end-effector.

The arm sits on the motor-arm detacher (its wires in detacher slots → motors);
the end-effector sits on the arm's arm-ee detacher, and its one wire reaches
its motor through the arm's Bowden cable, i.e. through the arm's
`ee_mount.wire_slot`. Each tick the robot gathers every module's motor angles
and velocities by its wiring, lets each module set its commands, and scatters
them back; a motor that drives nothing gets zero torque.
"""

from __future__ import annotations

from collections.abc import Sequence

from runtime.core.errors import RefusedCommand
from runtime.core.notes import NoteSink
from runtime.model.module import CompiledModule
from runtime.model.wiring import resolve_wiring
from runtime.motors.config import MotorUnitConfig
from runtime.motors.events import FREE, MotorCommand, MotorFeedback
from runtime.robot.attached import AttachedModule, Settings
from runtime.robot.excitation import WIDEN, Excitation
from runtime.robot.states import Request, State


class Robot:
    """Attached modules by role, and the unit's command list (config motor order)."""

    def __init__(self, unit: MotorUnitConfig, period_s: float,
                 settings: Settings | None = None) -> None:
        self.unit = unit
        self.period_s = period_s  # the loop's: every module's gains are made for it
        self.settings = settings or Settings()
        self.arm: AttachedModule | None = None
        self.ee: AttachedModule | None = None
        self.commands: list[MotorCommand] = [FREE] * len(unit.motors)
        #: identification under way, by module: its tensions replace the calibration's hold
        self.excitations: dict[str, Excitation] = {}

    @property
    def modules(self) -> tuple[AttachedModule, ...]:
        return tuple(m for m in (self.arm, self.ee) if m is not None)

    def get(self, name: str) -> AttachedModule:
        for m in self.modules:
            if m.name == name:
                return m
        on = ", ".join(m.name for m in self.modules) or "nothing"
        raise RefusedCommand(f"{name} is not attached (attached: {on})")

    def check_attach(self, module: CompiledModule) -> None:
        """Refuse, with the reason, what cannot go on now (before anything is loaded or moved)."""
        if module.kind == "arm":
            if self.arm is not None:
                raise RefusedCommand(f"cannot attach {module.name}: the arm {self.arm.name} is "
                                     f"attached; detach {self.arm.name} first")
        elif module.kind == "end_effector":
            if self.arm is None:
                raise RefusedCommand(f"cannot attach {module.name}: an end-effector mounts on an "
                                     "arm's arm-ee detacher; attach an arm first")
            if self.ee is not None:
                raise RefusedCommand(f"cannot attach {module.name}: {self.ee.name} is on the "
                                     f"arm; detach {self.ee.name} first")
        else:
            raise RefusedCommand(f"cannot attach {module.name}: it is a {module.kind}; only "
                                 "arms and end-effectors attach")

    def attach(self, module: CompiledModule) -> AttachedModule:
        """Put a loaded module on the robot (in FREE); the caller then requests ATTACH."""
        self.check_attach(module)
        slot = None
        if module.kind == "end_effector":
            assert self.arm is not None and self.arm.body.ee_mount is not None
            slot = self.arm.body.ee_mount.wire_slot
        wiring = resolve_wiring(self.unit, module.body, slot)
        busy = {i for m in self.modules for i in m.wiring.motor_index}
        clash = sorted(self.unit.motors[i].name for i in wiring.motor_index if i in busy)
        if clash:
            raise RefusedCommand(f"cannot attach {module.name}: motor(s) {', '.join(clash)} "
                                 "already drive another module's wires")
        attached = AttachedModule(module, wiring, self.unit, self.settings, self.period_s)
        if module.kind == "arm":
            self.arm = attached
        else:
            self.ee = attached
        return attached

    def check_detach(self, name: str) -> AttachedModule:
        m = self.get(name)
        if m is self.arm and self.ee is not None:
            raise RefusedCommand(f"cannot detach {name}: it carries {self.ee.name}; detach "
                                 f"{self.ee.name} first")
        return m

    def remove(self, name: str) -> AttachedModule:
        """Take a module off (it must be FREE already): its motors get zero torque."""
        m = self.check_detach(name)
        if m is self.arm:
            self.arm = None
        else:
            self.ee = None
        for i in m.wiring.motor_index:
            self.commands[i] = FREE
        return m

    def tick(self, t_s: float, dt_s: float, feedback: Sequence[MotorFeedback],
             notes: NoteSink) -> None:
        """Every module sets its commands from this tick's feedback; scatter them to motors."""
        for m in (self.arm, self.ee):
            if m is not None:
                m.tick(t_s, dt_s, feedback, notes)
                if self.excitations:
                    self._excite(m, t_s, feedback)
                self.scatter(m)

    def _excite(self, m: AttachedModule, t_s: float, feedback: Sequence[MotorFeedback]) -> None:
        """A module under identification: record its motors, set the excitation's tensions.
        Any state change (a fault, the operator) ends it: only a held calibration is excited."""
        x = self.excitations.get(m.name)
        if x is None:
            return
        c = m.control
        if not m.holding_calibration or x.done(t_s):
            self.end_excitation(m)
            return
        if x.bounds is None:
            # pressed onto its stops, the module is where its stops are as built, not where the
            # description puts them: the estimate may go past them meanwhile (the residual is
            # still watched), so the limit check does not take the model's error for a slip
            x.bounds = (c.q_lo.copy(), c.q_hi.copy())
            span = c.q_hi - c.q_lo
            c.q_lo[...], c.q_hi[...] = c.q_lo - WIDEN * span, c.q_hi + WIDEN * span
        x.record(t_s, feedback)
        f = x.tension(t_s)
        w = m.wiring
        kd = x.kd_nm_s_rad(t_s)  # phase 2: the motors damp the way from corner to corner
        m.commands[:] = [MotorCommand(float(s * w.radius_m * v), 0.0, kd)
                         for s, v in zip(w.sign, f, strict=True)]
        m.control.sent(f)

    def end_excitation(self, m: AttachedModule) -> None:
        """Let `m`'s excitation go (done, or stopped): the estimator's bounds as they were."""
        x = self.excitations.pop(m.name, None)
        if x is None:
            return
        x.finished = True
        if x.bounds is not None:
            m.control.q_lo[...], m.control.q_hi[...] = x.bounds

    def scatter(self, m: AttachedModule) -> None:
        """Write a module's commands to its motors (and an arm's Bowden motor while bare)."""
        cmds = self.commands
        for i, c in zip(m.wiring.motor_index, m.commands, strict=True):
            cmds[i] = c
        if m is self.arm and self.ee is None and m.bowden_motor is not None:
            cmds[m.bowden_motor] = m.bowden_command()

    def free_all(self, t_s: float, notes: NoteSink, reason: str) -> None:
        """Every module to FREE and every motor to zero torque (faults, shut-down)."""
        for m in self.modules:
            if m.state is not State.FREE:
                m.request(Request.FREE, t_s, notes, reason=reason)
        self.commands[:] = [FREE] * len(self.commands)
