"""The fault-injection suite's scenarios: one per fault reaction, each with its injection.

A scenario injects one fault into a running simulated robot (an arm and an
end-effector in CONTROL) through the simulator's fault hooks, reached by duck
typing on the bus object, as the session reaches `bus.world`: the runtime
never imports the simulator. Hooks used: `bus.unit.motors[can_id].faults`
(stop_replying, set_fault_bit, report_fault_word, overheat,
temperature_offset_c, angle_offset_rad), `bus.unit.power_cycle`,
`bus.adapter_faults` (recv_error, failed_sends), `bus.inject(msg)`, and the
world's hands (`load_joint`, `release`, `slip_wire`, `break_wire`,
`repair_wire`).

`victim` says whom the fault concerns: "arm", "ee" (the end-effector), "all"
or "none" (a fault of the recording); `expect` the monitor's answer
(`runtime.robot.safety.Answer.kind`), or "warning" for a reaction that only warns,
"loop" for an exception in the loop, "recording" for the recorder failing.
`clear` undoes the fault so that the robot can be made ready again (the soak).
"""

from __future__ import annotations

import math
import os
import resource
import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from runtime.motors.events import TickResult
from runtime.motors.protocol import FeedbackFault
from runtime.robot.attached import AttachedModule
from runtime.session.session import Session

#: a type-21 fault-word bit without a type-2 counterpart (the manual lists 8 and 9 as such)
REPORT_ONLY_BIT = 1 << 8
SLIP_M = 0.02  # a wire's anchor sliding 20 mm
HOT_C = 70.0  # the reported winding temperature raised by this (ambient 25 °C + 70)
DISK_LEFT_BYTES = 64 * 1024  # what the full disk still takes after the fault


class InjectedFault(RuntimeError):
    """The exception the loop-exception scenario raises inside a tick."""


@dataclass
class Context:
    """A running session with its arm and end-effector, and the simulator's hooks."""

    session: Session
    arm: AttachedModule
    ee: AttachedModule
    problems: list[str] = field(default_factory=list)  # what a scenario's own checks found
    figures: dict[str, float] = field(default_factory=dict)
    wire: str = ""  # the wire a wire fault was put on (to clear it again)

    @property
    def sim(self) -> Any:
        """The simulated bus itself (under a CAN-logging wrapper, if any)."""
        return getattr(self.session.bus, "wrapped", self.session.bus)

    def module(self, victim: str) -> AttachedModule:
        return self.arm if victim == "arm" else self.ee

    def can_id(self, victim: str) -> int:
        """The CAN id of the victim module's first motor."""
        m = self.module(victim)
        return self.session.robot.unit.motors[m.wiring.motor_index[0]].can_id

    def hooks(self, victim: str) -> Any:
        return self.sim.unit.motors[self.can_id(victim)].faults

    def motor_name(self, victim: str) -> str:
        return self.module(victim).motor_names[0]


Action = Callable[[Context], None]


@dataclass(frozen=True)
class Scenario:
    name: str
    victim: str  # arm | ee | all
    expect: str  # Answer.kind ("a|b": either), "warning" or "loop"
    doc: str
    inject: Action
    clear: Action | None = None
    prepare: Action | None = None  # before the injection (e.g. a pose to fault from)
    motors_restart: bool = False  # the fault latched in the motor: restart it to recover

    @property
    def frees(self) -> bool:
        return self.expect not in ("warning", "recording")


def _set(victim: str, **values: Any) -> Action:
    def act(c: Context) -> None:
        hooks = c.hooks(victim)
        for key, value in values.items():
            setattr(hooks, key, value)
    return act


def _fault_bit(victim: str) -> Action:
    return lambda c: c.hooks(victim).set_fault_bit(FeedbackFault.STALL_OVERLOAD)


def _power_cycle(victim: str) -> Action:
    return lambda c: c.sim.unit.power_cycle([c.can_id(victim)])


def _bus_off(c: Context) -> None:
    c.sim.inject(can.Message(arbitration_id=0x040, is_extended_id=False, is_error_frame=True,
                             data=bytes(8)))


def _network_down(c: Context) -> None:
    c.sim.adapter_faults.recv_error = "Network is down"


def _send_fails(c: Context) -> None:
    c.sim.adapter_faults.failed_sends = len(c.session.robot.unit.motors)


def _loaded_wire(c: Context) -> str:
    """The arm's most tensioned wire: a slack wire at f_min slips or breaks unseen (its
    motor's torque is inside the friction band), a loaded one shows at once."""
    f = c.arm.control.out.f_ref_n
    i = max(range(len(f)), key=lambda k: float(f[k]))
    c.figures["faulted_wire_tension_n"] = float(f[i])
    return c.arm.body.wires[i].name


def _slip(c: Context) -> None:
    c.wire = _loaded_wire(c)
    c.session.world.slip_wire(c.arm.name, c.wire, SLIP_M)


def _unslip(c: Context) -> None:
    c.session.world.slip_wire(c.arm.name, c.wire, -SLIP_M)


def _break(c: Context) -> None:
    c.wire = _loaded_wire(c)
    c.session.world.break_wire(c.arm.name, c.wire)


def _repair(c: Context) -> None:
    c.session.world.repair_wire(c.arm.name, c.wire)


def _mid_range(c: Context) -> None:
    """The end-effector to the middle of its first master's range, settled."""
    m = c.ee
    q = (m.body.q_lo + m.body.q_hi) / 2
    c.session.at_boundary(lambda: m.target(q, c.session.loop.t_s))
    c.session.wait_until(lambda: m.settled, 5.0, "settled")


def joint_load(c: Context, m: AttachedModule, stretch: bool, wire_force_n: float) -> None:
    """Load every joint of `m`'s first master: `stretch` pulls against its wires (the
    direction no wire tension resists less), else pushes the way the wires pull.

    The load is the master torque that puts `wire_force_n` on the wire most
    engaged with master 0 (G from the module's own length function at q̂),
    shared by its joints; for a finger gripper each joint takes it whole.
    """
    q = m.control.out.q_hat.copy()
    span = m.body.q_hi[0] - m.body.q_lo[0]
    eps = np.zeros(len(q))
    eps[0] = 1e-5 * span
    g = (m.control.lengths(q + eps) - m.control.lengths(q - eps)) / (2 * eps[0])
    k = int(np.abs(g).argmax())
    # tensions act as τ = −Gᵀf: a load along +G[k] is what wire k must pull against
    load = float(np.sign(g[k])) * wire_force_n * abs(float(g[k])) * (1 if stretch else -1)
    truth = c.session.world.truth().modules[m.name]
    joints = [j for j, master in zip(truth.names.joints, truth.names.joint_master,
                                     strict=True) if master == 0]
    for j in joints:
        c.session.world.load_joint(m.name, j, load)


def _overtension(c: Context) -> None:
    f = float(c.ee.wiring.f_max_n[0]) + c.session.loop.safety.watch(c.ee).settings.\
        overtension_margin_n
    joint_load(c, c.ee, stretch=True, wire_force_n=3.0 * f)


def _saturate(c: Context) -> None:
    """Push the end-effector the way its wire pulls: a pull-only wire cannot hold it back."""
    joint_load(c, c.ee, stretch=False, wire_force_n=float(c.ee.wiring.f_max_n[0]))


def _release(c: Context) -> None:
    c.session.world.release()


def _writer(c: Context) -> Any:
    rec = c.session.recording
    if rec is None:
        raise RuntimeError("this scenario needs a recorded session")
    return rec.rec


def _kill_writer(c: Context) -> None:
    """The recorder's writer process dies (killed, out of memory)."""
    rec = _writer(c)
    c.figures["ticks_before_fault"] = float(rec.stats.ticks)
    os.kill(rec.writer_pid, signal.SIGKILL)


def _fill_disk(c: Context) -> None:
    """The disk fills up: the writer may grow the file by a few blocks more, then it cannot
    (a file-size limit on the writer process: its next write past it ends it mid-block)."""
    rec = _writer(c)
    c.figures["ticks_before_fault"] = float(rec.stats.ticks)
    size = rec.path.stat().st_size if rec.path.exists() else 0
    limit = size + DISK_LEFT_BYTES
    resource.prlimit(rec.writer_pid, resource.RLIMIT_FSIZE, (limit, limit))


def _host_goes_silent(c: Context) -> None:
    """The host stops sending (it died): the motors' canTimeout must take them out alone.

    Simulated time passes with no traffic at all, in the unit's own ticks, until every
    motor is in reset mode applying nothing; then the host comes back (the next tick).
    """
    unit = c.sim.unit
    timeout_s = c.session.robot.unit.can_timeout_ms / 1000.0
    motors = list(unit.motors.values())
    applying = [m for m in motors if any(m.law_terms()[:3])]
    if not applying:
        c.problems.append("no motor was applying torque before the host went silent")
    waited = 0.0
    while waited < 3.0 * timeout_s + 0.1:
        unit.advance(unit.tick_s)
        waited += unit.tick_s
        if all(not any(m.law_terms()[:3]) and m.mode.name == "RESET" for m in motors):
            break
    c.figures["motors_off_after_s"] = round(waited, 4)
    if waited > timeout_s + 2 * unit.tick_s + 1e-9:
        c.problems.append(f"the motors were still applying torque {waited:.3f} s after the "
                          f"host went silent (canTimeout {timeout_s:g} s)")
    elif waited < timeout_s - 2 * unit.tick_s:
        c.problems.append(f"the motors dropped out after {waited:.3f} s, before their "
                          f"canTimeout of {timeout_s:g} s")


def _raise_in_tick(c: Context) -> None:
    def observer(t_s: float, result: TickResult) -> None:
        c.session.loop.observers.remove(observer)
        raise InjectedFault("an exception raised inside a tick (injected)")
    c.session.loop.observers.append(observer)


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("silent_arm_motor", "arm", "missing_reply",
             "an arm motor stops replying (dead transmitter)", _set("arm", stop_replying=True),
             _set("arm", stop_replying=False)),
    Scenario("silent_ee_motor", "ee", "missing_reply",
             "the end-effector's motor stops replying", _set("ee", stop_replying=True),
             _set("ee", stop_replying=False)),
    Scenario("fault_bit", "arm", "fault_bits", "an arm motor latches stall overload",
             _fault_bit("arm"), motors_restart=True),
    Scenario("fault_report", "ee", "fault_report",
             "a type-21 report with a fault bit the type-2 reply cannot carry",
             _set("ee", report_fault_word=REPORT_ONLY_BIT)),
    Scenario("overheat_cutout", "ee", "temperature",
             "the end-effector's motor overheats past its firmware's cut-out (the host's "
             "lower limit answers first)",
             _set("ee", overheat=True), _set("ee", overheat=False), motors_restart=True),
    Scenario("hot_motor", "arm", "temperature",
             f"an arm motor reports {HOT_C:g} K above its model: over the host's limit, "
             "below the firmware's", _set("arm", temperature_offset_c=HOT_C),
             _set("arm", temperature_offset_c=0.0)),
    Scenario("motor_reset", "arm", "motor_mode",
             "an arm motor power-cycles (brown-out): reset mode, RAM parameters and turns lost",
             _power_cycle("arm"), motors_restart=True),
    # The yank (a step of 3·f_max) reaches the rotor as a two-tick spike of the measured pull
    # (278, 717 N; true 845 N) under the discrete integrator, then the rotor spins up past
    # 50 rad/s and the differentiated speed under-reads it, so the three-tick over-tension
    # streak may not form: the limits check frees it instead (11 ticks from the injection).
    Scenario("overtension", "ee", "overtension|limits",
             "a hand pulls the end-effector open: its wire well over f_max", _overtension,
             _release, prepare=_mid_range),
    Scenario("wire_slip", "arm", "estimator|limits",
             f"the anchor of the arm's most loaded wire slides {SLIP_M * 1000:g} mm", _slip,
             _unslip),
    Scenario("wire_break", "arm", "estimator|limits", "the arm's most loaded wire breaks", _break,
             _repair),
    Scenario("lost_turn", "ee", "limits",
             "the end-effector motor's reading jumps a turn (encoder glitch): a pose beyond "
             "the joint limits", _set("ee", angle_offset_rad=2 * math.pi),
             _set("ee", angle_offset_rad=0.0)),
    Scenario("bus_off", "all", "bus_error", "the CAN controller goes bus-off (error frame)",
             _bus_off),
    Scenario("network_down", "all", "bus_error", "the adapter's recv fails (network down)",
             _network_down),
    Scenario("send_failed", "all", "bus_error", "a tick's sends fail (transmit buffer full)",
             _send_fails),
    Scenario("loop_exception", "all", "loop", "an exception inside a tick", _raise_in_tick),
    Scenario("host_silent", "all", "motor_mode",
             "the host stops sending (dies): every motor's canTimeout takes it out by itself; "
             "the host, back, frees everything", _host_goes_silent, motors_restart=True),
    Scenario("recorder_killed", "none", "recording",
             "the recorder's writer process is killed: control goes on, one warning, the file "
             "keeps what was written", _kill_writer),
    Scenario("disk_full", "none", "recording",
             "the disk fills up under the recording: control goes on, one warning, the file "
             "reads back up to where it stopped", _fill_disk),
    Scenario("saturation", "ee", "warning",
             "a load pushes the end-effector the way its wire pulls: the QP cannot hold it",
             _saturate, _release, prepare=_mid_range),
)
BY_NAME = {s.name: s for s in SCENARIOS}
