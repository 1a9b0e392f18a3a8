"""Requests outside the tick: each motor gets one, its reply is awaited, silent ones retried.

Set-up, parameter reads and writes and set-zero use this; `MotorUnitDriver`
adds the tick on top. Every request is written into the motor's
`ReplyLedger`, so a straggling reply to one request is never taken for the
reply to the next.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence

import can

from runtime.core.errors import BusFault, ConfigError, MisuseError
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.bus import frame_to_message
from runtime.motors.bus_errors import classify, loses_frames
from runtime.motors.config import MotorUnitConfig
from runtime.motors.motor_state import MotorState, feedback_of
from runtime.motors.ranges import CAN_TIMEOUT_TICKS_PER_S, ParamValueType

log = logging.getLogger(__name__)

FEEDBACK = int(p.CommType.FEEDBACK)
#: How long set-up listens for stray frames after switching active reporting off, and how many.
QUIET_S = 0.02
STRAY_FRAMES = 64
READ = int(p.CommType.READ_PARAM)


class MotorUnitRequests:
    """The motors of one unit on one bus, and the request/reply exchanges outside the tick."""

    def __init__(self, bus: can.BusABC, config: MotorUnitConfig, *, setup_timeout_s: float,
                 setup_attempts: int) -> None:
        self.bus = bus
        self.config = config
        self.setup_timeout_s = setup_timeout_s
        self.setup_attempts = setup_attempts
        self.stats = ev.DriverStats()
        self._motors = tuple(MotorState(m) for m in config.motors)
        self._by_id = {m.cfg.can_id: m for m in self._motors}
        self._host = config.host_id
        self._stage = 0  # requests here are tagged -1, -2, ...; the tick's by their tick number
        self._closed = False
        #: a lock-step simulator: every frame that will come has come, so a read that finds
        #: nothing returns at once instead of waiting out its timeout
        self._at_once = bool(getattr(bus, "answers_at_once", False))

    # ------------------------------------------------------------------ requests outside the loop

    def read_param(self, name: str) -> dict[str, ParamValueType]:
        """Read one parameter from every motor, by motor name."""
        index = self._motors[0].param(name).index
        host = self._host
        replies = self._request_all(
            lambda m: p.read_param(m.cfg.can_id, host, index),
            f"read {name}",
            lambda r: isinstance(r, p.ParamValue) and r.index == index,
            reply_type=READ,
        )
        values: dict[str, ParamValueType] = {}
        for m in self._motors:
            reply = replies[m.cfg.can_id]
            assert isinstance(reply, p.ParamValue)
            if reply.value is None:
                raise BusFault(f"{m.cfg.name} (CAN id {m.cfg.can_id}) refused to read {name}")
            values[m.cfg.name] = reply.value
        return values

    def write_param(self, name: str, value: float | Mapping[str, float]) -> None:
        """Write one parameter (RAM only) to every motor: one value, or one per motor name.

        A value outside the motor model's range is refused (ConfigError), not
        clamped: the motor would store something other than what was asked.
        """
        values = {m.cfg.name: value for m in self._motors} if not isinstance(value, Mapping) else (
            dict(value))
        for m in self._motors:
            param, v = m.param(name), values.get(m.cfg.name)
            if v is None:
                raise ConfigError(f"write {name}: no value for motor {m.cfg.name}")
            if param.read_only or not param.minimum <= v <= param.maximum:
                raise ConfigError(f"write {name} = {v} to {m.cfg.name} ({m.cfg.model}): "
                                  f"{'read-only' if param.read_only else 'outside'} "
                                  f"{param.minimum}..{param.maximum}")
        host = self._host
        self._request_all(
            lambda m: p.write_param(m.cfg.can_id, host, m.param(name), values[m.cfg.name]),
            f"write {name}")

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
        m.feedback = feedback_of(m, reply, m.counter.update(reply.angle_rad))

    def _request_all(
        self,
        build: Callable[[MotorState], p.Frame],
        what: str,
        accept: Callable[[p.Reply], bool] | None = None,
        motors: Sequence[MotorState] | None = None,
        reply_type: int = FEEDBACK,
    ) -> dict[int, p.Reply]:
        """Send a request to each motor and wait for its reply, retrying the silent ones."""
        if self._closed:
            raise MisuseError(f"{what}: the motor-unit driver is closed")
        accept = accept or (lambda r: isinstance(r, p.Feedback) and r.comm_type == 2)
        motors = self._motors if motors is None else motors
        self._stage -= 1
        stage = self._stage
        replies: dict[int, p.Reply] = {}
        try:
            for _ in range(self.setup_attempts):
                silent = [m for m in motors if m.cfg.can_id not in replies]
                if not silent:
                    break
                for m in silent:
                    try:
                        self.bus.send(frame_to_message(build(m)))
                    except (can.CanError, OSError) as e:
                        raise BusFault(f"cannot send {what} to {m.cfg.name}: {e}") from e
                    m.ledger.sent(stage, reply_type)
                self._await(stage, accept, replies, len(motors), what)
        finally:
            for m in motors:
                m.ledger.drop_tag(stage)  # replies to retries, if they come, answer nothing
        silent = [m for m in motors if m.cfg.can_id not in replies]
        if silent:
            names = ", ".join(f"{m.cfg.name} (CAN id {m.cfg.can_id})" for m in silent)
            raise BusFault(
                f"no reply to {what} from {names} after {self.setup_attempts} tries of "
                f"{self.setup_timeout_s * 1000:.0f} ms: check power, wiring, bitrate and CAN ids"
            )
        return replies

    def _await(self, stage: int, accept: Callable[[p.Reply], bool], replies: dict[int, p.Reply],
               wanted: int, what: str) -> None:
        deadline = time.perf_counter() + self.setup_timeout_s
        while len(replies) < wanted:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                return
            try:
                msg = self.bus.recv(0.0 if self._at_once else remaining)
            except (can.CanError, OSError) as e:
                raise BusFault(f"receive failed during {what}: {e}") from e
            if msg is not None:
                self._setup_reply(msg, stage, accept, replies)
            elif self._at_once:
                return

    def _setup_reply(self, msg: can.Message, stage: int, accept: Callable[[p.Reply], bool],
                     replies: dict[int, p.Reply]) -> None:
        events: list[ev.Event] = []
        if msg.is_error_frame:
            self._bus_error(classify(msg), self.stats.ticks, events)
        before_next_tick = self.stats.ticks - 1  # heard before the next tick starts
        m = None if msg.is_error_frame else self._sender(msg, before_next_tick, events)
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
            log.warning("%s reports faults %s", m.cfg.name, p.flag_names(reply.fault_word))
            return
        if isinstance(reply, p.Feedback) and reply.comm_type != FEEDBACK:
            return  # an active report answers nothing
        reply_type = READ if isinstance(reply, p.ParamValue) else FEEDBACK
        owed, lost = m.ledger.answer(reply_type)
        self.stats.lost_replies += lost
        if owed is not None and owed.tag == stage and accept(reply):
            replies.setdefault(m.cfg.can_id, reply)

    def _drain_quietly(self, most: int, quiet_s: float) -> None:
        """Read and drop up to `most` frames, until none arrives for `quiet_s`."""
        for _ in range(most):
            try:
                msg = self.bus.recv(0.0 if self._at_once else quiet_s)
            except (can.CanError, OSError):
                return
            if msg is None:
                return

    def _bring_up(self, motors: Sequence[MotorState], clear_faults: bool) -> None:
        """The motors' bring-up, at start and on restart: stop (clearing faults if asked), run
        mode 0, limits and canTimeout (written to every motor: they are the same), turns
        seeded from mechPos, enable; each request awaits its replies."""
        host, cfg = self._host, self.config
        self._request_all(lambda m: p.stop(m.cfg.can_id, host, clear_fault=clear_faults),
                          "stop and clear faults" if clear_faults else "stop", motors=motors)
        self.write_param("run_mode", 0)
        self.write_param("limit_torque", {m.cfg.name: m.cfg.torque_limit_nm for m in self._motors})
        self.write_param("canTimeout", cfg.can_timeout_ms * CAN_TIMEOUT_TICKS_PER_S // 1000)
        mech_pos = self.read_param("mechPos")
        replies = self._request_all(lambda m: p.enable(m.cfg.can_id, host), "enable",
                                    motors=motors)
        bad = []
        for m in motors:
            fb = replies[m.cfg.can_id]
            assert isinstance(fb, p.Feedback)
            m.counter.reset()
            position = m.counter.seed(fb.angle_rad, float(mech_pos[m.cfg.name]))
            m.mode, m.faults = fb.mode, fb.faults
            m.feedback = feedback_of(m, fb, position)
            m.stale_ticks = 0
            if fb.mode is not p.MotorMode.RUN or fb.faults:
                bad.append(f"{m.cfg.name} (CAN id {m.cfg.can_id}): mode {fb.mode.name}, "
                           f"faults {p.flag_names(fb.faults)}")
            m.ledger.write_off()  # set-up is over: stray replies from here on answer nothing
        if bad:
            raise BusFault("motors did not enable: " + "; ".join(bad))

    def _reporting_off(self) -> None:
        """Active reporting (type 24) off: on old firmware its reports arrive as type 2 and
        would look like replies. Whether the motor answers this is not documented, so nothing
        is awaited; what arrives while the bus goes quiet is dropped."""
        for m in self._motors:
            try:
                self.bus.send(frame_to_message(p.active_report(m.cfg.can_id, self._host,
                                                               enabled=False)))
            except (can.CanError, OSError) as e:
                raise BusFault(f"cannot send active-report-off to {m.cfg.name}: {e}") from e
        self._drain_quietly(STRAY_FRAMES, QUIET_S)

    def _settle(self, wait_s: float) -> None:
        """Read until no motor owes a reply, waiting `wait_s` at most (a silent one is not
        waited for longer; frames already in count past it); what arrives is only counted."""
        deadline = time.perf_counter() + wait_s
        motors, by_id, host = self._motors, self._by_id, self._host
        for _ in range(STRAY_FRAMES):
            if not any(m.ledger.owed for m in motors):
                return
            remaining = deadline - time.perf_counter()
            timeout = 0.0 if self._at_once or remaining <= 0.0 else remaining
            try:
                msg = self.bus.recv(timeout)
            except (can.CanError, OSError):
                return
            if msg is None:
                if timeout == 0.0:
                    return
                continue
            aid = msg.arbitration_id
            m = by_id.get((aid >> 8) & 0xFF) if (aid & 0xFF) == host else None
            ctype = (aid >> 24) & 0x1F
            if m is not None and ctype in (FEEDBACK, READ):
                m.ledger.answer(ctype)

    def _sender(self, msg: can.Message, tick: int, events: list[ev.Event]) -> MotorState | None:
        """The motor that sent a frame to this host; drops (and counts) malformed frames and
        reports strangers. A damaged reply from a known motor still pays what it owes."""
        aid = msg.arbitration_id
        if msg.is_remote_frame or not msg.is_extended_id or (
            (aid & 0xFF) != self._host
            and not ((aid >> 24) == p.CommType.GET_ID and aid & 0xFF == p.DEVICE_ID_REPLY_DEST)
        ):
            self.stats.dropped_frames += 1
            return None
        m = self._by_id.get((aid >> 8) & 0xFF)
        if m is None:
            self.stats.unknown_frames += 1
            events.append(ev.UnknownId(aid))
            return None
        m.ledger.heard_tick = tick
        if len(msg.data) != 8:
            self.stats.dropped_frames += 1
            ctype = (aid >> 24) & 0x1F
            if ctype in (FEEDBACK, READ):
                self.stats.lost_replies += m.ledger.answer(ctype)[1]
            return None
        return m

    def _bus_error(self, error: ev.BusError, tick: int, events: list[ev.Event]) -> None:
        self.stats.bus_errors += 1
        events.append(error)
        if loses_frames(error):
            for m in self._motors:  # replies may be gone; this tick's may still come
                self.stats.lost_replies += m.ledger.write_off(keep_tag=tick)

