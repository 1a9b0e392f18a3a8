"""The motor-unit driver: set-up, one batched exchange per tick, and a safe shut-down.

Works on any `can.BusABC` (a real adapter, python-can's `virtual`, or `dwd-sim`).
A tick screens its commands, reads what is left from the last tick, sends one
type-1 frame to every motor, then reads until every motor has answered this
tick's command or the reply deadline has passed. What goes wrong on the bus
comes back as an event in the `TickResult`, never as an exception inside the
loop; what the caller got wrong (a closed driver, a NaN command) raises
`MisuseError` before anything is sent or read.

Which request a reply answers is counted (`ledger.ReplyLedger`): every
request gets exactly one reply, in order, so a reply that arrives after the
next command went out is a LateReply, not this tick's feedback.

Coordinates: the driver works in raw motor coordinates. The `sign` of each
motor is carried in `MotorConfig` but not applied here: the control step maps
wire directions to motor directions in one place, and a driver that flipped
signs would make CAN logs and the motor's own parameters (mechPos) disagree
with what the driver reports.

Commands per state of the paper's state machine: CONTROL and CALIBRATE send a
pure torque (Kp = Kd = 0), ATTACH a low-gain velocity command (Kp = 0, Kd > 0,
a velocity set-point), FREE all zeros. Kp is always 0: the host closes every
position loop itself, through the wire model. Torque is clamped per motor at
`MotorConfig.torque_limit_nm` = min(peak, the model's range, f_max · r), and
`limit_torque` is written to the same value, so the wire's tension limit
holds even against a wrong command.

The driver does not own the bus: close the bus after the driver. It sets the
bus's receive filters for its start-up and restores them on close.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import can

from runtime.core.errors import ConfigError, MisuseError
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.bus import frame_to_message
from runtime.motors.bus_errors import classify, host_filters
from runtime.motors.config import MotorUnitConfig
from runtime.motors.events import MotorCommand
from runtime.motors.ledger import PROBE_AFTER
from runtime.motors.motor_state import MotorState, feedback_of
from runtime.motors.requests import FEEDBACK, READ, MotorUnitRequests

log = logging.getLogger(__name__)

#: Frames a tick reads before sending (left from the last tick) and after its deadline, at most.
_MAX_STALE_FRAMES = 64
_MAX_OVERTIME_FRAMES = 16
#: How long the stop waits for a motor's reply before its next frame (a reply takes < 1 ms).
STOP_REPLY_WAIT_S = 0.005
_CLOSING = -1_000_000  # the ledger tag of the shut-down frames


class MotorUnitDriver(MotorUnitRequests):
    """Drives the motor-unit's motors over one bus; a context manager that starts and stops them.

    `with MotorUnitDriver(bus, config) as unit: result = unit.tick(commands)`.
    On leaving the block, normally or by an exception, every motor gets zero
    torque and then stop (type 4).
    """

    def __init__(
        self,
        bus: can.BusABC,
        config: MotorUnitConfig,
        *,
        reply_deadline_s: float | None = None,
        setup_timeout_s: float = 0.1,
        setup_attempts: int = 3,
    ) -> None:
        """`reply_deadline_s`: None takes the motor-unit's own (`config.reply_deadline_s`)."""
        super().__init__(bus, config, setup_timeout_s=setup_timeout_s,
                         setup_attempts=setup_attempts)
        self.reply_deadline_s = config.reply_deadline_s if reply_deadline_s is None else (
            reply_deadline_s)
        self._filters_before: object = None
        self._started = False

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> MotorUnitDriver:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def start(self, *, clear_faults: bool = False) -> None:
        """Filter, active reporting off, stop, run mode 0, limits, canTimeout, turns, enable.

        Raises BusFault naming the motors that did not answer or came up faulted;
        in that case every motor has been sent zero torque and stop already.
        """
        if self._closed:
            raise MisuseError("this motor-unit driver was closed; make a new one")
        if self._started:
            return
        self._started = True
        try:
            self._setup(clear_faults)
        except BaseException:
            self.close()
            raise

    def _setup(self, clear_faults: bool) -> None:
        self._filters_before = self.bus.filters
        try:
            self.bus.set_filters(host_filters(self._host))
        except (can.CanError, OSError, NotImplementedError) as e:
            log.warning("receive filters not set (%s); frames are filtered in Python", e)
        self._reporting_off()
        self._bring_up(self._motors, clear_faults)
        log.info("motor-unit enabled: %s", ", ".join(m.cfg.name for m in self._motors))

    def restart(self, names: Sequence[str]) -> None:
        """Set up these motors again between ticks, as `start` does, clearing their faults.

        For a motor that latched a fault or dropped out of run mode (its canTimeout, a power
        cycle that also lost its RAM parameters and its turns): stop with clear-fault, run
        mode, limits and canTimeout written again (to every motor: they are the same),
        turns re-seeded from mechPos, enable. Only while no module drives them (FREE): the
        requests wait for replies. Raises BusFault naming a motor that stays faulted.
        """
        if not self._started or self._closed:
            raise MisuseError("restart: the motor-unit driver is not running")
        motors = [m for m in self._motors if m.cfg.name in names]
        unknown = sorted(set(names) - {m.cfg.name for m in motors})
        if unknown:
            raise ConfigError(f"restart: no motor named {', '.join(unknown)}")
        self._bring_up(motors, clear_faults=True)
        log.info("restarted %s", ", ".join(names))

    def close(self) -> None:
        """Zero torque, then stop, to every motor, each only once the motor has answered what
        it was sent before (a few ms at most); safe to call twice, never raises on the bus."""
        if self._closed:
            return
        self._closed = True
        if not self._started:
            return
        gone = getattr(self.bus, "gone", None)
        if gone:  # a simulated robot that died: nobody to stop, nothing to send
            log.info("motor-unit not stopped: %s", gone)
            return
        host = self._host
        self._settle(STOP_REPLY_WAIT_S)  # the last tick's replies still on their way
        for make in (
            lambda m: p.operation_control(m.cfg.can_id, m.cfg.ranges),
            lambda m: p.stop(m.cfg.can_id, host),
        ):
            for m in self._motors:
                try:
                    self.bus.send(frame_to_message(make(m)))
                except (can.CanError, OSError) as e:
                    log.error("shut-down frame to %s not sent: %s", m.cfg.name, e)
                    continue
                m.ledger.sent(_CLOSING, FEEDBACK)
            self._settle(STOP_REPLY_WAIT_S)
        try:
            self.bus.set_filters(self._filters_before)
        except (can.CanError, OSError, NotImplementedError) as e:
            log.warning("receive filters not restored: %s", e)
        log.info("motor-unit stopped")

    def __del__(self) -> None:
        if getattr(self, "_started", False) and not getattr(self, "_closed", True):
            log.warning("MotorUnitDriver was not closed: motors may still be enabled")

    # ------------------------------------------------------------------ the tick

    def tick_torques(
        self, torques_nm: Sequence[float], deadline_s: float | None = None
    ) -> ev.TickResult:
        """A tick of pure torque commands (CONTROL, CALIBRATE)."""
        return self.tick([MotorCommand(float(t)) for t in torques_nm], deadline_s)

    def tick(
        self, commands: Sequence[MotorCommand], deadline_s: float | None = None
    ) -> ev.TickResult:
        """Send one command per motor (config order), then collect each motor's reply to it.

        Commands are screened first: a bad one raises MisuseError with nothing
        read or sent, so no report waiting on the bus is lost.
        """
        if not self._started or self._closed:
            raise MisuseError("the motor-unit driver is not running (start() it first; a "
                              "closed driver cannot restart)")
        motors = self._motors
        if len(commands) != len(motors):
            raise MisuseError(f"{len(commands)} commands for {len(motors)} motors")
        for m, c in zip(motors, commands, strict=True):
            if not math.isfinite(c.torque_nm + c.velocity_rad_s + c.kd_nm_s_rad):
                raise MisuseError(f"non-finite command {c} for motor {m.cfg.name}; nothing sent")
        tick = self.stats.ticks
        events: list[ev.Event] = []
        dropped_before = self.stats.dropped_frames
        self._read_left_over(tick, events)
        for m in motors:
            if m.ledger.owed:
                self.stats.lost_replies += m.ledger.forgive_silence(tick)
        self._send_commands(tick, commands, events)
        self._collect(tick, events, self.reply_deadline_s if deadline_s is None else deadline_s)
        self.stats.ticks += 1
        return ev.TickResult(
            tuple(self._result(m, events) for m in motors),
            tuple(events),
            self.stats.dropped_frames - dropped_before,
        )

    def _read_left_over(self, tick: int, events: list[ev.Event]) -> None:
        recv = self.bus.recv
        for _ in range(_MAX_STALE_FRAMES):
            try:
                msg = recv(0.0)
            except (can.CanError, OSError) as e:
                self._bus_error(ev.BusError(ev.BusErrorKind.RECEIVE_FAILED, str(e)), tick, events)
                return
            if msg is None:
                return
            self._handle(msg, tick, events)

    def _send_commands(self, tick: int, commands: Sequence[MotorCommand],
                       events: list[ev.Event]) -> None:
        send = self.bus.send
        for m, c in zip(self._motors, commands, strict=True):
            limit = m.cfg.torque_limit_nm
            torque = -limit if c.torque_nm < -limit else limit if c.torque_nm > limit else (
                c.torque_nm)
            msg = m.message
            msg.arbitration_id, msg.data = m.encoder.encode(c.velocity_rad_s, c.kd_nm_s_rad,
                                                            torque)
            m.replied = m.late_data = False
            try:
                send(msg)
            except (can.CanError, OSError) as e:
                self.stats.send_failures += 1
                events.append(ev.SendFailed(m.cfg.name, m.cfg.can_id, str(e)))
                m.awaiting = False
                continue
            m.awaiting = True
            ledger = m.ledger
            ledger.sent(tick, FEEDBACK)
            if ledger.late_streak >= PROBE_AFTER:
                ledger.late_streak = 0
                self._probe(m, tick)

    def _probe(self, m: MotorState, tick: int) -> None:
        """Every reply late for a while: a lost reply and a slow bus look alike to counting.
        A read's reply (type 17) comes after the replies to every earlier request, so it shows
        which of the owed replies will never come."""
        try:
            self.bus.send(frame_to_message(p.read_param(m.cfg.can_id, self._host,
                                                        m.params["mechPos"].index)))
        except (can.CanError, OSError) as e:
            log.warning("resynchronising read to %s not sent: %s", m.cfg.name, e)
            return
        m.ledger.sent(tick, READ)
        self.stats.probes += 1

    def _collect(self, tick: int, events: list[ev.Event], deadline_s: float) -> None:
        waiting = sum(m.awaiting for m in self._motors)
        deadline = time.perf_counter() + deadline_s
        # Past the deadline, frames already buffered still count: they arrived in time even if
        # this thread was descheduled meanwhile. A bounded number, so a babbling bus cannot hold
        # the tick.
        overtime_frames = _MAX_OVERTIME_FRAMES
        recv = self.bus.recv
        at_once = self._at_once
        while waiting:
            remaining = 0.0 if at_once else deadline - time.perf_counter()
            if remaining <= 0.0:
                if not overtime_frames:
                    return
                overtime_frames -= 1
                remaining = 0.0
            try:
                msg = recv(remaining)
            except (can.CanError, OSError) as e:
                self._bus_error(ev.BusError(ev.BusErrorKind.RECEIVE_FAILED, str(e)), tick, events)
                return
            if msg is None:
                if remaining <= 0.0 or at_once:
                    return
                continue  # an interface may come back empty before its timeout: read on
            if self._handle(msg, tick, events):
                waiting -= 1

    def _result(self, m: MotorState, events: list[ev.Event]) -> ev.MotorFeedback:
        assert m.feedback is not None  # set by start()
        if m.replied:
            m.stale_ticks = 0
            return m.feedback
        if m.awaiting:  # sent but unanswered (a failed send is already a SendFailed event)
            m.awaiting = False
            self.stats.missing_replies += 1
            missing = self.stats.by_motor_missing
            missing[m.cfg.can_id] = missing.get(m.cfg.can_id, 0) + 1
            events.append(ev.MissingReply(m.cfg.name, m.cfg.can_id))
        # a late reply still says the motor is alive: its values are one tick old
        m.stale_ticks = 1 if m.late_data else m.stale_ticks + 1
        return m.feedback._replace(fresh=False, age_ticks=m.stale_ticks)

    def _handle(self, msg: can.Message, tick: int, events: list[ev.Event]) -> bool:
        """Account for one received frame; True if it was a motor's reply to this tick."""
        if msg.is_error_frame:
            self._bus_error(classify(msg), tick, events)
            return False
        m = self._sender(msg, tick, events)
        if m is None:
            return False
        ctype = (msg.arbitration_id >> 24) & 0x1F
        if ctype == p.CommType.FEEDBACK or ctype == p.CommType.ACTIVE_REPORT:
            try:
                fb = p.decode_feedback(msg, m.cfg.ranges)
            except p.MalformedFrame:
                self.stats.dropped_frames += 1
                if ctype == p.CommType.FEEDBACK:
                    m.ledger.answer(FEEDBACK)  # a reply, if a damaged one
                return False
            position = m.counter.update(fb.angle_rad)
            if fb.faults != m.faults:
                events.append(ev.FaultBits(m.cfg.name, m.cfg.can_id, fb.faults, m.faults))
                m.faults = fb.faults
            if fb.mode != m.mode:
                events.append(ev.ModeChanged(m.cfg.name, m.cfg.can_id, fb.mode, m.mode))
                m.mode = fb.mode
            if ctype == p.CommType.ACTIVE_REPORT:
                m.feedback = feedback_of(m, fb, position)
                return False
            owed, lost = m.ledger.answer(FEEDBACK)
            self.stats.lost_replies += lost
            if owed is not None and owed.tag == tick and m.awaiting:
                m.feedback = feedback_of(m, fb, position)
                m.awaiting, m.replied = False, True
                m.ledger.late_streak = 0
                return True
            self.stats.late_replies += 1
            m.ledger.late_streak += 1
            events.append(ev.LateReply(m.cfg.name, m.cfg.can_id))
            if owed is not None:  # it answers one of ours: the motor as it was a tick ago
                m.feedback = feedback_of(m, fb, position)
                m.late_data = True
            return False
        if ctype == p.CommType.READ_PARAM:  # a probe's or a finished read's reply
            owed, lost = m.ledger.answer(READ)
            self.stats.lost_replies += lost
            if owed is None:  # it answers no read of ours: a stranger
                self.stats.unknown_frames += 1
                events.append(ev.UnknownId(msg.arbitration_id))
            return False
        if ctype == p.CommType.FAULT_REPORT:
            report = p.decode_reply(msg, m.cfg.ranges)
            assert isinstance(report, p.FaultReport)
            self.stats.fault_reports += 1
            events.append(
                ev.FaultReport(m.cfg.name, m.cfg.can_id, report.fault_word, report.warning_word)
            )
            return False
        self.stats.unknown_frames += 1
        events.append(ev.UnknownId(msg.arbitration_id))
        return False

