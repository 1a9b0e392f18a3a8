"""Decoding a CAN trace of the motor-unit: per-motor counts, faults, torques, and the ticks.

Every frame is decoded with `runtime.motors.protocol`. Its direction comes from
its content, not from the log (a candump `.log` written by `candump` itself
has none): a frame whose destination byte is the host is a motor's answer,
one addressed to a motor id is a request. Each request that expects an
answer (types 0, 1, 3, 4, 6, 17, 18, 22) waits for the motor's answer; RS00
frames carry no sequence number, so answers are taken in order, oldest
waiting request first. A request still waiting when another of its type goes
to the same motor was never answered: a *missing* reply (the driver, which
sends the next command only after a tick's deadline, reported the same). An
answer when nothing waits is *late* (the driver reads it at the start of the
next tick: a LateReply). An answer slower than the deadline by the trace's
timestamps is *slow*: meaningful on a real bus, mere host scheduling on a
lock-step simulator's trace. A tick is one operation-control command per
motor: a second command to a motor starts the next tick.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import can
import numpy as np

from runtime.motors import protocol as p
from runtime.motors.config import MotorUnitConfig

#: request types the motor answers (type 7, set CAN id, is left out: it changes the id)
_ANSWERED = {p.CommType.GET_ID, p.CommType.OPERATION_CONTROL, p.CommType.ENABLE,
             p.CommType.STOP, p.CommType.SET_ZERO, p.CommType.READ_PARAM,
             p.CommType.WRITE_PARAM, p.CommType.SAVE}
_ANSWERS = {p.CommType.GET_ID, p.CommType.FEEDBACK, p.CommType.READ_PARAM}


@dataclass(slots=True)
class MotorTrace:
    """What one motor did in the trace."""

    name: str
    can_id: int
    frames: int = 0
    commands: int = 0  # type-1 operation control
    replies: int = 0  # answers to requests (types 0, 2, 17)
    missing: int = 0
    late: int = 0
    slow: int = 0
    fault_frames: int = 0  # type-2 answers with fault bits set
    fault_reports: int = 0  # type-21 frames
    faults: set[str] = field(default_factory=set)
    torque_cmd: list[float] = field(default_factory=lambda: [math.inf, -math.inf])
    torque_meas: list[float] = field(default_factory=lambda: [math.inf, -math.inf])
    latencies_s: list[float] = field(default_factory=list)
    waiting: deque[tuple[float, int]] = field(default_factory=deque)  # (time, type) of requests
    # a type-24 request (active reporting on/off): whether firmware answers it is not
    # documented, so one type-2 answer after it is taken as its reply, and none is not missing
    report_request: bool = False

    def summary(self) -> dict[str, object]:
        lat = self.latencies_s
        return {
            "motor": self.name, "can_id": self.can_id, "frames": self.frames,
            "commands": self.commands, "replies": self.replies, "missing": self.missing,
            "late": self.late, "slow": self.slow, "fault_frames": self.fault_frames,
            "fault_reports": self.fault_reports, "faults": sorted(self.faults),
            "torque_cmd_min_nm": _finite(self.torque_cmd[0]),
            "torque_cmd_max_nm": _finite(self.torque_cmd[1]),
            "torque_meas_min_nm": _finite(self.torque_meas[0]),
            "torque_meas_max_nm": _finite(self.torque_meas[1]),
            "latency_ms_median": round(statistics.median(lat) * 1e3, 3) if lat else None,
            "latency_ms_max": round(max(lat) * 1e3, 3) if lat else None,
        }


@dataclass(frozen=True, slots=True)
class Tick:
    """One tick of the trace: commanded torque and the answer's values per motor (NaN: none)."""

    t_s: float
    torque_cmd: np.ndarray
    torque_meas: np.ndarray
    angle: np.ndarray
    velocity: np.ndarray
    temperature: np.ndarray


@dataclass(frozen=True, slots=True)
class Note:
    """Something a person debugging the session wants in the log: a fault, a missing reply."""

    t_s: float
    text: str
    level: str


class TraceDecoder:
    """Feed it a trace's messages in order; it yields ticks and notes and keeps the counts."""

    def __init__(self, config: MotorUnitConfig, deadline_s: float = 0.0018) -> None:
        self.config, self.deadline_s = config, deadline_s
        self.motors = [MotorTrace(m.name, m.can_id) for m in config.motors]
        self._by_id = {m.can_id: (i, cfg) for i, (m, cfg) in
                       enumerate(zip(self.motors, config.motors, strict=True))}
        self.frames = self.unknown = self.malformed = 0
        self.t_first: float | None = None
        self.t_last = 0.0
        self._tick: dict[str, np.ndarray] | None = None
        self._tick_t = 0.0

    def feed(self, msg: can.Message) -> Iterator[Tick | Note]:
        self.frames += 1
        if self.t_first is None:
            self.t_first = msg.timestamp
        t = msg.timestamp - self.t_first
        self.t_last = t
        aid = msg.arbitration_id
        if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id or len(
                msg.data) != 8:
            self.malformed += 1
            return
        ctype, dest = (aid >> 24) & 0x1F, aid & 0xFF
        if dest == self.config.host_id or (ctype == p.CommType.GET_ID
                                           and dest == p.DEVICE_ID_REPLY_DEST):
            yield from self._answer(t, ctype, (aid >> 8) & 0xFF, msg)
        elif dest in self._by_id:
            yield from self._request(t, ctype, dest, msg)
        else:
            self.unknown += 1

    def finish(self) -> Iterator[Tick]:
        if self._tick is not None:
            yield self._emit()

    def _request(self, t: float, ctype: int, dest: int, msg: can.Message) -> Iterator[Tick | Note]:
        i, cfg = self._by_id[dest]
        m = self.motors[i]
        m.frames += 1
        try:
            req = p.decode_request(msg, cfg.ranges)
        except p.MalformedFrame:
            self.malformed += 1
            return
        if ctype == p.CommType.ACTIVE_REPORT:
            m.report_request = True
        if ctype in _ANSWERED:
            for earlier in [w for w in m.waiting if w[1] == ctype]:
                m.waiting.remove(earlier)
                m.missing += 1
                yield Note(t, f"{m.name}: no reply to the type-{ctype} request at "
                              f"t={earlier[0]:.4f} s", "WARN")
            m.waiting.append((t, ctype))
        if isinstance(req, p.OperationControl):
            m.commands += 1
            _extend(m.torque_cmd, req.torque_nm)
            if self._tick is not None and not math.isnan(self._tick["torque_cmd"][i]):
                yield self._emit()
            if self._tick is None:
                self._tick = {k: np.full(len(self.motors), np.nan) for k in Tick.__slots__[1:]}
                self._tick_t = t
            self._tick["torque_cmd"][i] = req.torque_nm

    def _answer(self, t: float, ctype: int, motor: int, msg: can.Message
                ) -> Iterator[Tick | Note]:
        if motor not in self._by_id:
            self.unknown += 1
            return
        i, cfg = self._by_id[motor]
        m = self.motors[i]
        m.frames += 1
        try:
            reply = p.decode_reply(msg, cfg.ranges)
        except p.MalformedFrame:
            self.malformed += 1
            return
        if isinstance(reply, p.FaultReport):
            m.fault_reports += 1
            names = _names(reply.fault_word)
            m.faults.update(names)
            yield Note(t, f"{m.name}: fault report {'|'.join(names) or 'none'}", "ERROR")
            return
        if isinstance(reply, p.Feedback):
            _extend(m.torque_meas, reply.torque_nm)
            if reply.faults:
                m.fault_frames += 1
                if not (set(_names(reply.faults)) <= m.faults):
                    yield Note(t, f"{m.name}: fault bits {'|'.join(_names(reply.faults))}",
                               "ERROR")
                m.faults.update(_names(reply.faults))
            tick = self._tick
            if tick is not None and not math.isnan(tick["torque_cmd"][i]) and ctype == 2:
                tick["torque_meas"][i] = reply.torque_nm
                tick["angle"][i] = reply.angle_rad
                tick["velocity"][i] = reply.velocity_rad_s
                tick["temperature"][i] = reply.temperature_c
        if ctype not in _ANSWERS:
            return  # an active report (type 24) answers nothing
        m.replies += 1
        if not m.waiting and m.report_request:
            m.report_request = False  # the answer to the type-24 request
            return
        if not m.waiting:
            m.late += 1
            yield Note(t, f"{m.name}: a reply that answers no waiting request (late)", "WARN")
            return
        latency = t - m.waiting.popleft()[0]
        m.latencies_s.append(latency)
        if latency > self.deadline_s:
            m.slow += 1

    def _emit(self) -> Tick:
        assert self._tick is not None
        tick = Tick(self._tick_t, **self._tick)
        self._tick = None
        return tick

    def summary(self) -> dict[str, object]:
        return {"frames": self.frames, "duration_s": round(self.t_last, 6),
                "unknown_frames": self.unknown, "malformed_frames": self.malformed,
                "motors": [m.summary() for m in self.motors]}


def decode(messages: Iterable[can.Message], config: MotorUnitConfig,
           deadline_s: float = 0.0018) -> tuple[TraceDecoder, list[Tick | Note]]:
    """The whole trace at once (tests; `dwd replay` streams instead)."""
    dec = TraceDecoder(config, deadline_s)
    out: list[Tick | Note] = []
    for msg in messages:
        out += dec.feed(msg)
    out += dec.finish()
    return dec, out


def _extend(bounds: list[float], x: float) -> None:
    bounds[0] = min(bounds[0], x)
    bounds[1] = max(bounds[1], x)


def _finite(x: float) -> float | None:
    return round(x, 4) if math.isfinite(x) else None


def _names(flags: p.FeedbackFault | p.FaultWord) -> list[str]:
    return [f.name or "?" for f in type(flags) if f in flags]
