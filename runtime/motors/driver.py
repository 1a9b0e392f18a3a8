"""The motor-unit driver: set-up, one batched exchange per tick, and a safe shut-down.

Works on any `can.BusABC` (a real adapter, python-can's `virtual`, or `dwd-sim`).
A tick sends one type-1 frame to every motor, then collects exactly one reply
per motor until a deadline; whatever goes wrong on the bus comes back as an
event in the `TickResult`, never as an exception inside the loop.

Coordinates: the driver works in raw motor coordinates. The `sign` of each
motor is carried in `MotorConfig` but not applied here: the control step maps
wire directions to motor directions in one place, and a driver that flipped
signs would make CAN logs and the motor's own parameters (mechPos) disagree
with what the driver reports.

Commands per state of the paper's state machine: CONTROL and CALIBRATE send a
pure torque (Kp = Kd = 0), ATTACH a low-gain velocity command (Kp = 0, Kd > 0,
a velocity set-point), FREE all zeros. Kp is always 0: the host closes every
position loop itself, through the wire model.

The driver does not own the bus: close the bus after the driver.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can

from runtime.errors import BusFault, ConfigError, RefusedCommand
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.bus import frame_to_message
from runtime.motors.config import MotorConfig, MotorUnitConfig
from runtime.motors.events import MotorCommand
from runtime.motors.ranges import CAN_TIMEOUT_TICKS_PER_S, PARAMS_BY_NAME, Param, ParamValueType
from runtime.motors.turns import TurnCounter

log = logging.getLogger(__name__)

#: Default reply deadline, for the 500 Hz loop: 8 frames need up to 1.28 ms on a 1 Mbit/s bus.
REPLY_DEADLINE_S = 0.0018
#: Frames a tick reads before sending (left from the last tick) and after its deadline, at most.
_MAX_STALE_FRAMES = 64
_MAX_OVERTIME_FRAMES = 16


@dataclass(slots=True)
class _Motor:
    """What the driver keeps per motor between ticks."""

    cfg: MotorConfig
    counter: TurnCounter = field(default_factory=TurnCounter)
    feedback: ev.MotorFeedback | None = None  # set by start()
    mode: p.MotorMode = p.MotorMode.RESET
    faults: p.FeedbackFault = p.NO_FAULTS
    awaiting: bool = False  # a command went out this tick and its reply has not come
    replied: bool = False  # this tick's reply came
    stale_ticks: int = 0


class MotorUnitDriver:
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
        reply_deadline_s: float = REPLY_DEADLINE_S,
        setup_timeout_s: float = 0.1,
        setup_attempts: int = 3,
    ) -> None:
        self.bus = bus
        self.config = config
        self.reply_deadline_s = reply_deadline_s
        self.setup_timeout_s = setup_timeout_s
        self.setup_attempts = setup_attempts
        self.stats = ev.DriverStats()
        self._motors = tuple(_Motor(m) for m in config.motors)
        self._by_id = {m.cfg.can_id: m for m in self._motors}
        self._host = config.host_id
        self._started = False
        self._closed = False

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> MotorUnitDriver:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def start(self, *, clear_faults: bool = False) -> None:
        """Stop, set run mode 0 (MIT), torque limit and canTimeout, seed turns, enable.

        Raises BusFault naming the motors that did not answer or came up faulted;
        in that case every motor has been sent zero torque and stop already.
        """
        if self._started:
            return
        if self._closed:
            raise RefusedCommand("this driver was closed; make a new one")
        self._started = True
        try:
            self._setup(clear_faults)
        except BaseException:
            self.close()
            raise

    def _setup(self, clear_faults: bool) -> None:
        cfg, host = self.config, self._host
        self._request_all(lambda m: p.stop(m.cfg.can_id, host, clear_fault=clear_faults), "stop")
        writes = {
            "run_mode": 0,
            "limit_torque": cfg.torque_peak_nm,
            "canTimeout": cfg.can_timeout_ms * CAN_TIMEOUT_TICKS_PER_S // 1000,
        }
        for name, value in writes.items():
            self.write_param(name, value)
        mech_pos = self.read_param("mechPos")
        replies = self._request_all(lambda m: p.enable(m.cfg.can_id, host), "enable")
        bad = []
        for m in self._motors:
            fb = replies[m.cfg.can_id]
            assert isinstance(fb, p.Feedback)
            position = m.counter.seed(fb.angle_rad, float(mech_pos[m.cfg.name]))
            m.mode, m.faults = fb.mode, fb.faults
            m.feedback = _feedback(m, fb, position)
            if fb.mode is not p.MotorMode.RUN or fb.faults:
                bad.append(
                    f"{m.cfg.name} (CAN id {m.cfg.can_id}): mode {fb.mode.name}, "
                    f"faults {_names(fb.faults)}"
                )
        if bad:
            raise BusFault("motors did not enable: " + "; ".join(bad))
        log.info("motor-unit enabled: %s", ", ".join(m.cfg.name for m in self._motors))

    def close(self) -> None:
        """Zero torque, then stop, to every motor; safe to call twice, never raises on the bus."""
        if self._closed:
            return
        self._closed = True
        if not self._started:
            return
        host = self._host
        for make in (
            lambda m: p.operation_control(m.cfg.can_id, m.cfg.ranges),
            lambda m: p.stop(m.cfg.can_id, host),
        ):
            for m in self._motors:
                try:
                    self.bus.send(frame_to_message(make(m)))
                except (can.CanError, OSError) as e:
                    log.error("shut-down frame to %s not sent: %s", m.cfg.name, e)
        self._drain_quietly(2 * len(self._motors))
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
        """Send one command per motor (config order), then collect one reply each.

        Frames left over from the previous tick are read first and reported as
        LateReply; the command torque is clamped to the unit's peak torque.
        """
        if not self._started or self._closed:
            raise RefusedCommand("the motor-unit driver is not running (start() it first)")
        motors = self._motors
        if len(commands) != len(motors):
            raise ValueError(f"{len(commands)} commands for {len(motors)} motors")
        events: list[ev.Event] = []
        dropped_before = self.stats.dropped_frames
        recv, send = self.bus.recv, self.bus.send
        for _ in range(_MAX_STALE_FRAMES):
            msg = recv(0.0)
            if msg is None:
                break
            self._handle(msg, events)
        for m, c in zip(motors, commands, strict=True):
            if not math.isfinite(c.torque_nm + c.velocity_rad_s + c.kd_nm_s_rad):
                raise RefusedCommand(f"non-finite command {c} for motor {m.cfg.name}")
        peak = self.config.torque_peak_nm
        for m, c in zip(motors, commands, strict=True):
            torque = c.torque_nm
            torque = -peak if torque < -peak else peak if torque > peak else torque
            frame = p.operation_control(
                m.cfg.can_id,
                m.cfg.ranges,
                velocity_rad_s=c.velocity_rad_s,
                kd=c.kd_nm_s_rad,
                torque_nm=torque,
            )
            m.replied = False
            try:
                send(frame_to_message(frame))
            except (can.CanError, OSError) as e:
                self.stats.send_failures += 1
                events.append(ev.SendFailed(m.cfg.name, m.cfg.can_id, str(e)))
                m.awaiting = False
            else:
                m.awaiting = True
        waiting = sum(m.awaiting for m in motors)
        deadline = time.perf_counter() + (
            self.reply_deadline_s if deadline_s is None else deadline_s
        )
        # Past the deadline, frames already buffered still count: they arrived in time even if
        # this thread was descheduled meanwhile. A bounded number, so a babbling bus cannot hold
        # the tick.
        overtime_frames = _MAX_OVERTIME_FRAMES
        while waiting:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                if not overtime_frames:
                    break
                overtime_frames -= 1
                remaining = 0.0
            msg = recv(remaining)
            if msg is None:
                break
            if self._handle(msg, events):
                waiting -= 1
        self.stats.ticks += 1
        return ev.TickResult(
            tuple(self._result(m, events) for m in motors),
            tuple(events),
            self.stats.dropped_frames - dropped_before,
        )

    def _result(self, m: _Motor, events: list[ev.Event]) -> ev.MotorFeedback:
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
        m.stale_ticks += 1
        return m.feedback._replace(fresh=False, age_ticks=m.stale_ticks)

    def _handle(self, msg: can.Message, events: list[ev.Event]) -> bool:
        """Account for one received frame; True if it was an awaited reply."""
        m = self._check(msg, events)
        if m is None:
            return False
        ctype = (msg.arbitration_id >> 24) & 0x1F
        if ctype == p.CommType.FEEDBACK or ctype == p.CommType.ACTIVE_REPORT:
            try:
                fb = p.decode_feedback(msg, m.cfg.ranges)
            except p.MalformedFrame:
                self.stats.dropped_frames += 1
                return False
            position = m.counter.update(fb.angle_rad)
            if ctype == p.CommType.FEEDBACK and not m.awaiting:
                self.stats.late_replies += 1
                events.append(ev.LateReply(m.cfg.name, m.cfg.can_id))
                return False
            if fb.faults != m.faults:
                events.append(ev.FaultBits(m.cfg.name, m.cfg.can_id, fb.faults, m.faults))
                m.faults = fb.faults
            if fb.mode != m.mode:
                events.append(ev.ModeChanged(m.cfg.name, m.cfg.can_id, fb.mode, m.mode))
                m.mode = fb.mode
            m.feedback = _feedback(m, fb, position)
            if ctype == p.CommType.FEEDBACK:
                m.awaiting, m.replied = False, True
                return True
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

    def _check(self, msg: can.Message, events: list[ev.Event]) -> _Motor | None:
        """Drop (and count) malformed frames, report strangers, else the sending motor."""
        aid = msg.arbitration_id
        if (
            msg.is_error_frame
            or msg.is_remote_frame
            or not msg.is_extended_id
            or len(msg.data) != 8
            or (
                (aid & 0xFF) != self._host
                and not ((aid >> 24) == p.CommType.GET_ID and aid & 0xFF == p.DEVICE_ID_REPLY_DEST)
            )
        ):
            self.stats.dropped_frames += 1
            return None
        m = self._by_id.get((aid >> 8) & 0xFF)
        if m is None:
            self.stats.unknown_frames += 1
            events.append(ev.UnknownId(aid))
        return m

    # ------------------------------------------------------------------ requests outside the loop

    def read_param(self, name: str) -> dict[str, ParamValueType]:
        """Read one parameter from every motor, by motor name."""
        param = _param(name)
        host = self._host
        replies = self._request_all(
            lambda m: p.read_param(m.cfg.can_id, host, param.index),
            f"read {name}",
            lambda r: isinstance(r, p.ParamValue) and r.index == param.index,
        )
        values: dict[str, ParamValueType] = {}
        for m in self._motors:
            reply = replies[m.cfg.can_id]
            assert isinstance(reply, p.ParamValue)
            if reply.value is None:
                raise BusFault(f"{m.cfg.name} (CAN id {m.cfg.can_id}) refused to read {name}")
            values[m.cfg.name] = reply.value
        return values

    def write_param(self, name: str, value: float) -> None:
        """Write one parameter (RAM only) to every motor."""
        param = _param(name)
        host = self._host
        self._request_all(
            lambda m: p.write_param(m.cfg.can_id, host, param, value), f"write {name}"
        )

    def set_zero(self, name: str) -> None:
        """Make the motor's current position its zero (type 6); its turn count restarts."""
        m = next((m for m in self._motors if m.cfg.name == name), None)
        if m is None:
            raise ConfigError(f"no motor named {name!r}")
        reply = self._request_all(
            lambda m: p.set_zero(m.cfg.can_id, self._host), "set zero", motors=(m,)
        )[m.cfg.can_id]
        assert isinstance(reply, p.Feedback)
        m.counter.reset()
        m.feedback = _feedback(m, reply, m.counter.update(reply.angle_rad))

    def _request_all(
        self,
        build: Callable[[_Motor], p.Frame],
        what: str,
        accept: Callable[[p.Reply], bool] | None = None,
        motors: Sequence[_Motor] | None = None,
    ) -> dict[int, p.Reply]:
        """Send a request to each motor and wait for its reply, retrying the silent ones."""
        if self._closed:
            raise RefusedCommand("the motor-unit driver is closed")
        accept = accept or (lambda r: isinstance(r, p.Feedback) and r.comm_type == 2)
        motors = self._motors if motors is None else motors
        replies: dict[int, p.Reply] = {}
        for _ in range(self.setup_attempts):
            silent = [m for m in motors if m.cfg.can_id not in replies]
            if not silent:
                break
            for m in silent:
                try:
                    self.bus.send(frame_to_message(build(m)))
                except (can.CanError, OSError) as e:
                    raise BusFault(f"cannot send {what} to {m.cfg.name}: {e}") from e
            deadline = time.perf_counter() + self.setup_timeout_s
            while len(replies) < len(motors):
                remaining = deadline - time.perf_counter()
                msg = self.bus.recv(remaining) if remaining > 0 else None
                if msg is None:
                    break
                self._collect_setup_reply(msg, accept, replies)
        silent = [m for m in motors if m.cfg.can_id not in replies]
        if silent:
            names = ", ".join(f"{m.cfg.name} (CAN id {m.cfg.can_id})" for m in silent)
            raise BusFault(
                f"no reply to {what} from {names} after {self.setup_attempts} tries of "
                f"{self.setup_timeout_s * 1000:.0f} ms: check power, wiring, bitrate and CAN ids"
            )
        return replies

    def _collect_setup_reply(
        self, msg: can.Message, accept: Callable[[p.Reply], bool], replies: dict[int, p.Reply]
    ) -> None:
        events: list[ev.Event] = []
        m = self._check(msg, events)
        for e in events:
            log.warning("during set-up: %s", e)
        if m is None:
            return
        try:
            reply = p.decode_reply(msg, m.cfg.ranges)
        except p.MalformedFrame:
            self.stats.dropped_frames += 1
            return
        if isinstance(reply, p.FaultReport):
            log.warning("%s reports faults %s", m.cfg.name, _names(reply.fault_word))
        elif accept(reply):
            replies.setdefault(m.cfg.can_id, reply)

    def _drain_quietly(self, expected: int) -> None:
        deadline = time.perf_counter() + 0.05
        for _ in range(expected):
            remaining = deadline - time.perf_counter()
            try:
                msg = self.bus.recv(remaining) if remaining > 0 else None
            except (can.CanError, OSError):
                return
            if msg is None:
                return


def _feedback(m: _Motor, fb: p.Feedback, position_rad: float) -> ev.MotorFeedback:
    return ev.MotorFeedback(
        m.cfg.name,
        m.cfg.can_id,
        position_rad,
        fb.angle_rad,
        fb.velocity_rad_s,
        fb.torque_nm,
        fb.temperature_c,
        fb.mode,
        fb.faults,
    )


def _param(name: str) -> Param:
    try:
        return PARAMS_BY_NAME[name]
    except KeyError:
        raise ConfigError(
            f"unknown motor parameter {name!r} ({', '.join(PARAMS_BY_NAME)})"
        ) from None


def _names(flags: p.FeedbackFault | p.FaultWord) -> str:
    return "|".join(f.name or "?" for f in type(flags) if f in flags) or "none"
