"""One simulated RS00: the motor's side of the private protocol, as the manual describes it.

`SimMotor.handle(frame, now_s)` answers one request and returns the frames the
motor sends back, each with the delay after which it leaves the motor. The
plant is not in here: the unit feeds the shaft state in (`observe`), hands the
motor's torque law to the plant (`law_terms`, run by the plant at its own
fixed rate, never once per host tick) and lets time pass (`step`:
temperature, canTimeout, active reports, faults). That keeps this object
deterministic and testable without a bus or a clock.

What is modelled: the MIT law `t = Kd (v_set - v) + Kp (p_set - p) + t_ff`
(p the multi-turn mechanical position) clamped to the model's torque and
`limit_torque` and to a linear torque-speed line through the no-load speed;
only run_mode 0 (operation control) moves the shaft, other run modes are
stored but apply no torque. Type-2 replies carry mode, latched fault bits,
temperature and uint16 quantisation; parameter reads and writes; canTimeout
(20000 = 1 s) dropping the motor to reset mode; set zero; enable and stop
(with clear-fault); active reporting every 10 ms as type 24.

Timing of a reply: it reports the shaft as it is when the request arrives
(position and velocity before the new command has acted), and the torque the
motor applies from that instant on, i.e. the new command's law evaluated on
that state. The command's effect on the motion shows in the next reply: one
tick of delay, as on hardware.

What the torque field means. A real RS00 reports the torque its q-axis
current makes (the manual's "current torque", Kt·iq), not a torque sensor's
reading: its current loop holds iq at the law's value, so the field is the
law's torque after the firmware's limits. The model reports exactly that. It
reflects the wire's tension where the motor holds the wire: at rest (or at
constant speed) the shaft balances, Kt·iq = r·T + friction, so a wire that
pulls harder than the command back-drives the motor until the tension falls
or the law (Kd·(v_set − v) with Kd > 0, Kp·(p_set − p)) answers with more
torque, which the field then shows. Above that, a transient in which the
wire's tension exceeds r⁻¹·Kt·iq is the rotor's inertia being accelerated
(I·dω/dt = Kt·iq − r·T): on hardware and here it shows in the reported
velocity, not in the torque field. The simulator's ground truth gives the true
tension beside it.

Power-up. The RS00's absolute encoder is single-turn: at power-up `mechPos`
is the shaft angle inside one turn ([-π, π) with zero_sta = 1, [0, 2π) with
zero_sta = 0), counted in turns only from then on (`power_up`,
`power_cycle`). A wire drive winds many turns, so lengths are absolute only
through the runtime's calibration, which records θ0 each session.

Assumed where the manual gives no number: the over-temperature threshold
(`OVERTEMPERATURE_C`) and the thermal time constant.

Fault hooks for tests live in `SimMotor.faults` (`firmware_faults.FaultHooks`).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from dwd_sim.firmware_faults import Corruption, FaultHooks, corrupt
from dwd_sim.plant import mit_torque
from runtime.motors import protocol as p
from runtime.motors.ranges import (
    CAN_TIMEOUT_TICKS_PER_S,
    PARAMS_BY_NAME,
    ParamValueType,
    params_for,
    ranges_for,
)
from runtime.motors.turns import wrap_angle

log = logging.getLogger(__name__)

_RUN_MODE = PARAMS_BY_NAME["run_mode"].index
_LIMIT_TORQUE = PARAMS_BY_NAME["limit_torque"].index
_CAN_TIMEOUT = PARAMS_BY_NAME["canTimeout"].index

AMBIENT_C = 25.0
OVERTEMPERATURE_C = 145.0
THERMAL_TAU_S = 120.0
THERMAL_RISE_AT_RATED_C = 45.0  # steady-state winding rise at rated torque
RATED_TORQUE_NM = 5.0
NO_LOAD_SPEED_RAD_S = 33.0  # 315 rpm
VBUS_V = 48.0
ACTIVE_REPORT_PERIOD_S = 0.010

#: Which type-21 fault-word bits accompany a type-2 fault bit.
_WORD_FOR_BIT = {
    p.FeedbackFault.UNDERVOLTAGE: p.FaultWord.UNDERVOLTAGE,
    p.FeedbackFault.PHASE_OVERCURRENT: p.FaultWord.PHASE_A_OVERCURRENT,
    p.FeedbackFault.OVERTEMPERATURE: p.FaultWord.OVERTEMPERATURE,
    p.FeedbackFault.STALL_OVERLOAD: p.FaultWord.STALL_OVERLOAD,
    p.FeedbackFault.UNCALIBRATED: p.FaultWord.ENCODER_UNCALIBRATED,
}

#: (delay in seconds after which the frame leaves the motor, frame)
Outgoing = tuple[float, p.Frame]


class SimMotor:
    """The firmware of one RS00 on the bus."""

    def __init__(
        self,
        can_id: int,
        rng: np.random.Generator,
        *,
        host_id: int = 0xFD,
        model: str = "RS00",
        velocity_noise_rad_s: float = 0.0,
        zero_sta: int = 1,
    ) -> None:
        self.can_id = can_id
        self.host_id = host_id  # learnt from every request that carries it
        self.ranges = ranges_for(model)
        self.param_table = {q.index: q for q in params_for(model).values()}  # by index
        self.rng = rng
        self.velocity_noise_rad_s = velocity_noise_rad_s
        self.faults = FaultHooks()
        self.uid = int(rng.integers(0, 2**63))
        self.mode = p.MotorMode.RESET
        self.latched = p.NO_FAULTS
        self.fault_word = p.FaultWord(0)
        table = params_for(model)
        self.params: dict[int, ParamValueType] = {
            table[name].index: table[name].clamp(v)
            for name, v in (
                ("run_mode", 0),
                ("iq_ref", 0.0),
                ("spd_ref", 0.0),
                ("limit_torque", self.ranges.torque_nm),
                ("loc_ref", 0.0),
                ("limit_spd", 2.0),
                ("limit_cur", 16.0),
                ("loc_kp", 30.0),
                ("canTimeout", 0),
            )
        }
        self.saved_params = dict(self.params)
        if zero_sta not in (0, 1):
            raise ValueError(f"zero_sta must be 0 or 1, got {zero_sta}")
        self.zero_sta = zero_sta
        self.zero_offset_rad = 0.0  # shaft angle at mechPos = 0 this session (multi-turn)
        self.stored_zero_rad = 0.0  # the zero as saved in flash: one turn is all it can hold
        self.shaft_rad = 0.0
        self.velocity_rad_s = 0.0
        self.command = _ZERO_COMMAND
        self.commanded = False  # a type-1 arrived since the unit last advanced
        self.torque_nm = 0.0  # the law's torque at the last observed state
        self._law: tuple[float, float, float, float] | None = None  # cached law_terms
        self.thermal_c = AMBIENT_C + float(rng.normal(0.0, 0.3))
        self.external_thermal = False  # True once the plant reports temperatures itself
        self.last_rx_s = 0.0
        self.active_report = False
        self._next_report_s = 0.0
        self._noise_block: list[float] = []
        self._can_timeout_s = 0.0
        self._last_due_s = 0.0  # when the last frame this motor sent is due at the host

    # ------------------------------------------------------------------ state seen from outside

    @property
    def mech_pos_rad(self) -> float:
        """Position from the mechanical zero (parameter mechPos), turns counted since power-up."""
        return self.shaft_rad - self.zero_offset_rad

    def power_up(self) -> None:
        """Boot: mechPos starts inside one turn of the stored zero; turns before are unknown."""
        x = self.shaft_rad - self.stored_zero_rad
        two_pi = 2.0 * math.pi
        inside = (x + math.pi) % two_pi - math.pi if self.zero_sta else x % two_pi
        self.zero_offset_rad = self.shaft_rad - inside

    def power_cycle(self) -> None:
        """Power off and on: RAM parameters back to the saved ones, reset mode, turns forgotten."""
        self.params = dict(self.saved_params)
        self._can_timeout_s = int(self.params[_CAN_TIMEOUT]) / CAN_TIMEOUT_TICKS_PER_S
        self.mode = p.MotorMode.RESET
        self.latched, self.fault_word = p.NO_FAULTS, p.FaultWord(0)
        self.command = _ZERO_COMMAND
        self.active_report = False
        self._law = None
        self.power_up()

    @property
    def temperature_c(self) -> float:
        """Reported temperature: the thermal model's, unless the overheat hook pins it."""
        if self.faults.overheat:
            return max(self.thermal_c, OVERTEMPERATURE_C + 5.0)
        return self.thermal_c + self.faults.temperature_offset_c

    @property
    def can_timeout_s(self) -> float:
        """The canTimeout parameter in seconds (0: off)."""
        return self._can_timeout_s

    def observe(self, shaft_rad: float, velocity_rad_s: float) -> None:
        """The plant's shaft state (multi-turn angle, velocity) after it moved."""
        self.shaft_rad = shaft_rad
        self.velocity_rad_s = velocity_rad_s

    def law_terms(self) -> tuple[float, float, float, float]:
        """The law as `t = t0 − kp·θ − kd·ω` on the plant's shaft angle θ, and its limit.

        The position set-point and the zero offset fold into t0, so the plant
        needs neither. A motor that is not running in run_mode 0 applies nothing.
        """
        if self._law is None:
            if self.mode is not p.MotorMode.RUN or self.params[_RUN_MODE] != 0:
                self._law = (0.0, 0.0, 0.0, 0.0)
            else:
                c = self.command
                t0 = (c.torque_nm + c.kp * (c.position_rad + self.zero_offset_rad)
                      + c.kd * c.velocity_rad_s)
                limit = min(self.ranges.torque_nm, float(self.params[_LIMIT_TORQUE]))
                self._law = (t0, c.kp, c.kd, limit)
        return self._law

    def output_torque_nm(self) -> float:
        """The torque the motor applies at the observed state under its present law."""
        t0, kp, kd, limit = self.law_terms()
        self.torque_nm = mit_torque(t0, kp, kd, limit, self.ranges.torque_nm,
                                    NO_LOAD_SPEED_RAD_S, self.shaft_rad, self.velocity_rad_s)
        return self.torque_nm

    # ------------------------------------------------------------------ the bus side

    def handle(self, frame: p.Frame, now_s: float) -> list[Outgoing]:
        """Answer one frame addressed to this motor; malformed ones are ignored, as on hardware."""
        try:
            req = p.decode_request(frame, self.ranges)
        except p.MalformedFrame:
            log.debug("motor %d ignores malformed frame 0x%08X", self.can_id, frame.arbitration_id)
            return []
        self.last_rx_s = now_s
        out = self._absorb_injected() if self.faults.injected else []
        if type(req) is p.OperationControl:
            self.command = req
            self.commanded = True
            self._law = None
            self.output_torque_nm()  # the reply reports the torque of the new command
            out.append(self.status())
            return self._send(out, now_s)
        self.host_id = req.host_id
        if isinstance(req, p.GetDeviceId):
            out.append(p.device_id_reply(self.can_id, self.uid))
        elif isinstance(req, p.ReadParam):
            out.append(self._read(req.index))
        else:
            self._apply(req, now_s)
            out.append(self.status())
        return self._send(out, now_s)

    def _apply(self, req: p.Request, now_s: float) -> None:
        self._law = None
        if isinstance(req, p.Enable):
            if not self.latched:
                self.mode = p.MotorMode.RUN
            self.command = _ZERO_COMMAND
        elif isinstance(req, p.Stop):
            self.mode = p.MotorMode.RESET
            self.command = _ZERO_COMMAND
            if req.clear_fault:
                self.latched, self.fault_word = p.NO_FAULTS, p.FaultWord(0)
        elif isinstance(req, p.SetZero):
            self.zero_offset_rad = self.shaft_rad
        elif isinstance(req, p.WriteParam):
            param = self.param_table.get(req.index)
            if param is not None and not param.read_only:
                value = req.value
                assert value is not None
                self.params[req.index] = param.clamp(value)
                if req.index == _CAN_TIMEOUT:
                    self._can_timeout_s = int(self.params[_CAN_TIMEOUT]) / CAN_TIMEOUT_TICKS_PER_S
        elif isinstance(req, p.SaveParams):
            self.saved_params = dict(self.params)
            self.stored_zero_rad = self.zero_offset_rad
        elif isinstance(req, p.ActiveReport):
            self.active_report = req.enabled
            self._next_report_s = now_s + ACTIVE_REPORT_PERIOD_S

    def _read(self, index: int) -> p.Frame:
        param = self.param_table.get(index)
        if param is None:
            return p.read_param_reply(self.can_id, self.host_id, index, bytes(4), ok=False)
        if param.name == "mechPos":
            value: ParamValueType = self.mech_pos_rad
        elif param.name == "mechVel":
            value = self.velocity_rad_s
        elif param.name == "VBUS":
            value = VBUS_V + float(self.rng.normal(0.0, 0.05))
        else:
            value = self.params[index]
        return p.read_param_reply(self.can_id, self.host_id, index, param.encode(value))

    def status(self, comm_type: int = p.CommType.FEEDBACK) -> p.Frame:
        """The type-2 layout: wrapped angle, velocity, torque, temperature, mode, faults."""
        v = self.velocity_rad_s
        if self.velocity_noise_rad_s:
            v += self._noise()
        return p.feedback(
            self.can_id,
            self.host_id,
            self.ranges,
            angle_rad=wrap_angle(self.mech_pos_rad + self.faults.angle_offset_rad),
            velocity_rad_s=v,
            torque_nm=self.torque_nm,
            temperature_c=self.temperature_c,
            mode=self.mode,
            faults=self.latched,
            comm_type=comm_type,
        )

    def _noise(self) -> float:
        """Velocity noise drawn in blocks: a numpy call per frame costs more than the frame."""
        if not self._noise_block:
            block = self.rng.normal(0.0, self.velocity_noise_rad_s, 256)
            self._noise_block = block.tolist()[::-1]
        return self._noise_block.pop()

    # ------------------------------------------------------------------ time passing

    def step(self, dt_s: float, now_s: float) -> list[Outgoing]:
        """Let `dt_s` pass (the unit calls this after the plant moved): heat, watchdog, reports."""
        if not self.external_thermal:
            load = self.torque_nm / RATED_TORQUE_NM
            rise = THERMAL_RISE_AT_RATED_C * load * load
            self.thermal_c += (AMBIENT_C + rise - self.thermal_c) * min(1.0, dt_s / THERMAL_TAU_S)
        out = self._absorb_injected() if self.faults.injected else []
        if self.faults.overheat or self.thermal_c > OVERTEMPERATURE_C:
            out += self._latch(p.FeedbackFault.OVERTEMPERATURE)
        timeout_s = self._can_timeout_s
        if timeout_s and self.mode is p.MotorMode.RUN and now_s - self.last_rx_s > timeout_s:
            log.info("motor %d: canTimeout (%.3f s) expired, reset mode", self.can_id, timeout_s)
            self.mode = p.MotorMode.RESET
            self.command = _ZERO_COMMAND
            self._law = None
        if self.active_report and now_s >= self._next_report_s:
            self._next_report_s = now_s + ACTIVE_REPORT_PERIOD_S
            report_type = (p.CommType.FEEDBACK if self.faults.old_firmware_reports
                           else p.CommType.ACTIVE_REPORT)
            out.append(self.status(report_type))
        if self.faults.report_fault_word:
            word, self.faults.report_fault_word = self.faults.report_fault_word, 0
            out.append(p.fault_report(self.can_id, self.host_id, word))
        return self._send(out, now_s) if out else []

    def _absorb_injected(self) -> list[p.Frame]:
        injected, self.faults.injected = self.faults.injected, p.NO_FAULTS
        return self._latch(injected) if injected else []

    def _latch(self, bits: p.FeedbackFault) -> list[p.Frame]:
        """Latch new fault bits: the motor drops to reset and reports them (type 21)."""
        new = bits & ~self.latched
        if not new:
            return []
        self.latched |= new
        self._law = None
        self.mode = p.MotorMode.RESET
        self.command = _ZERO_COMMAND
        self.torque_nm = 0.0
        word = p.FaultWord(0)
        for bit, w in _WORD_FOR_BIT.items():
            if bit in new:
                word |= w
        self.fault_word |= word
        log.info("motor %d: fault %s latched", self.can_id, new)
        return [p.fault_report(self.can_id, self.host_id, int(self.fault_word))] if word else []

    def _send(self, frames: list[p.Frame], now_s: float) -> list[Outgoing]:
        """The frames with their delays; a motor's frames leave in the order it sent them, so
        a frame is never due before one the motor sent earlier (even when the delay drops)."""
        hooks = self.faults
        if hooks.stop_replying:
            return []
        if hooks.corrupt_next is not None and frames:
            frames[0] = corrupt(frames[0], Corruption(hooks.corrupt_next))
            hooks.corrupt_next = None
        delay = max(hooks.reply_delay_s, self._last_due_s - now_s)
        self._last_due_s = now_s + delay
        if len(frames) == 1:
            return [(delay, frames[0])]
        return [(delay, f) for f in frames]


_ZERO_COMMAND = p.OperationControl(0, 0.0, 0.0, 0.0, 0.0, 0.0)
