"""RobStride protocol: the manual's example frames, round trips of every type, quantisation."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from runtime.motors import protocol as p
from runtime.motors.ranges import MODEL_RANGES, PARAMS, PARAMS_BY_NAME, ParamKind, ranges_for

RS00 = ranges_for("RS00")
ids = st.integers(0, 0xFF)
models = st.sampled_from(sorted(MODEL_RANGES))


def frac(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


# ----------------------------------------------------------------------------- the manual


def test_manual_read_loc_kp_request() -> None:
    frame = p.read_param(0x7F, 0xFD, PARAMS_BY_NAME["loc_kp"].index)
    assert frame.arbitration_id == 0x1100FD7F
    assert frame.data == bytes.fromhex("1E 70 00 00 00 00 00 00")


def test_manual_read_loc_kp_reply_is_30() -> None:
    reply = p.decode_reply(p.Frame(0x11007FFD, bytes.fromhex("1E7000000000F041")), RS00)
    assert reply == p.ParamValue(0x7F, 0xFD, 0x701E, bytes.fromhex("0000F041"), ok=True)
    assert reply.value == 30.0


def test_range_table_is_the_manuals_not_the_sdks() -> None:
    table = {
        name: (r.velocity_rad_s, r.torque_nm, r.kp_max, r.kd_max)
        for name, r in MODEL_RANGES.items()
    }
    assert table == {
        "RS00": (33, 14, 500, 5),
        "RS01": (44, 17, 500, 5),
        "RS02": (44, 17, 500, 5),
        "RS03": (20, 60, 5000, 100),
        "RS04": (15, 120, 5000, 100),
        "RS05": (50, 5.5, 500, 5),
        "RS06": (50, 36, 5000, 100),
    }
    assert all(r.position_rad == pytest.approx(4 * math.pi) for r in MODEL_RANGES.values())


def test_manual_quantisation_formula_truncates() -> None:
    assert p.float_to_uint(-14.0, -14.0, 14.0) == 0
    assert p.float_to_uint(14.0, -14.0, 14.0) == 0xFFFF
    assert p.float_to_uint(0.0, -14.0, 14.0) == 32767  # int(32767.5)
    assert p.uint_to_float(32767, -14.0, 14.0) == pytest.approx(-14.0 + 32767 * 28 / 65535)


@pytest.mark.parametrize("model", sorted(MODEL_RANGES))
def test_decoders_use_the_manual_formula_exactly(model: str) -> None:
    r = ranges_for(model)
    for u in range(0, 0x10000, 97):
        data = struct.pack(">HHHH", u, u, u, 0)
        fb = p.decode_feedback(p.Frame((2 << 24) | (1 << 8) | 0xFD, data), r)
        cmd = p.decode_request(p.Frame((1 << 24) | (u << 8) | 1, data[:6] + data[:2]), r)
        assert (
            fb.angle_rad == cmd.position_rad == p.uint_to_float(u, -r.position_rad, r.position_rad)
        )
        assert fb.velocity_rad_s == p.uint_to_float(u, -r.velocity_rad_s, r.velocity_rad_s)
        assert fb.torque_nm == cmd.torque_nm == p.uint_to_float(u, -r.torque_nm, r.torque_nm)
        assert cmd.kp == p.uint_to_float(u, 0.0, r.kp_max)
        assert cmd.kd == p.uint_to_float(u, 0.0, r.kd_max)


def test_encode_clamps_and_refuses_nan() -> None:
    assert p.float_to_uint(99.0, -14.0, 14.0) == 0xFFFF
    assert p.float_to_uint(-math.inf, -14.0, 14.0) == 0
    with pytest.raises(ValueError):
        p.float_to_uint(math.nan, -14.0, 14.0)
    frame = p.operation_control(1, RS00, torque_nm=50.0, kd=-1.0, velocity_rad_s=-1e9)
    cmd = p.decode_request(frame, RS00)
    assert (cmd.torque_nm, cmd.kd, cmd.velocity_rad_s) == (14.0, 0.0, -33.0)


# ----------------------------------------------------------------------------- type 1 and 2


@given(models, ids, st.data())
def test_operation_control_round_trip_within_one_lsb(model: str, motor: int, data) -> None:
    r = ranges_for(model)
    values = {
        "position_rad": data.draw(frac(-r.position_rad, r.position_rad)),
        "velocity_rad_s": data.draw(frac(-r.velocity_rad_s, r.velocity_rad_s)),
        "kp": data.draw(frac(0.0, r.kp_max)),
        "kd": data.draw(frac(0.0, r.kd_max)),
        "torque_nm": data.draw(frac(-r.torque_nm, r.torque_nm)),
    }
    frame = p.operation_control(motor, r, **values)
    assert frame.comm_type == p.CommType.OPERATION_CONTROL and frame.dest == motor
    cmd = p.decode_request(frame, r)
    assert isinstance(cmd, p.OperationControl) and cmd.motor_id == motor
    for name, quantity in [
        ("position_rad", "position"),
        ("velocity_rad_s", "velocity"),
        ("kp", "kp"),
        ("kd", "kd"),
        ("torque_nm", "torque"),
    ]:
        error = getattr(cmd, name) - values[name]
        assert -r.lsb(quantity) * (1 + 1e-9) <= error <= 1e-9, name  # truncation: never above


def test_torque_rides_in_identifier_bits_23_to_8() -> None:
    frame = p.operation_control(0x05, RS00, torque_nm=14.0)
    assert frame.arbitration_id == 0x01FFFF05
    assert struct.unpack(">HHHH", frame.data) == (32767, 32767, 0, 0)


@given(
    models,
    ids,
    ids,
    st.sampled_from(list(p.MotorMode)),
    st.integers(0, 0x3F),
    st.sampled_from([p.CommType.FEEDBACK, p.CommType.ACTIVE_REPORT]),
    st.data(),
)
def test_feedback_round_trip(model, motor, host, mode, fault_bits, comm_type, data) -> None:
    r = ranges_for(model)
    angle = data.draw(frac(-r.position_rad, r.position_rad))
    velocity = data.draw(frac(-r.velocity_rad_s, r.velocity_rad_s))
    torque = data.draw(frac(-r.torque_nm, r.torque_nm))
    temperature = data.draw(frac(0.0, 200.0))
    frame = p.feedback(
        motor,
        host,
        r,
        angle_rad=angle,
        velocity_rad_s=velocity,
        torque_nm=torque,
        temperature_c=temperature,
        mode=mode,
        faults=p.FeedbackFault(fault_bits),
        comm_type=comm_type,
    )
    fb = p.decode_reply(frame, r)
    assert isinstance(fb, p.Feedback)
    assert (fb.motor_id, fb.host_id, fb.mode, fb.faults, fb.comm_type) == (
        motor,
        host,
        mode,
        p.FeedbackFault(fault_bits),
        comm_type,
    )
    assert abs(fb.angle_rad - angle) <= r.lsb("position") * (1 + 1e-9)
    assert abs(fb.velocity_rad_s - velocity) <= r.lsb("velocity") * (1 + 1e-9)
    assert abs(fb.torque_nm - torque) <= r.lsb("torque") * (1 + 1e-9)
    assert -0.1 - 1e-9 <= fb.temperature_c - temperature <= 1e-9


def test_mode_and_fault_bits_come_from_the_identifier() -> None:
    aid = (2 << 24) | (2 << 22) | (0b000101 << 16) | (0x7F << 8) | 0xFD
    fb = p.decode_feedback(p.Frame(aid, bytes.fromhex("8000800080000113")), RS00)
    assert fb.mode is p.MotorMode.RUN
    assert fb.faults == p.FeedbackFault.UNDERVOLTAGE | p.FeedbackFault.OVERTEMPERATURE
    assert (fb.motor_id, fb.host_id) == (0x7F, 0xFD)
    assert fb.temperature_c == pytest.approx(27.5)  # 0x0113 = 275
    assert fb.angle_rad == pytest.approx(p.uint_to_float(0x8000, -4 * math.pi, 4 * math.pi))
    calibrating = p.decode_feedback(p.Frame((2 << 24) | (1 << 22) | 0x01FD, bytes(8)), RS00)
    assert calibrating.mode is p.MotorMode.CALIBRATION and not calibrating.faults


# ----------------------------------------------------------------------------- the other types


@given(ids, ids, st.booleans())
def test_simple_requests_round_trip(motor: int, host: int, flag: bool) -> None:
    cases = [
        (p.get_device_id(motor, host), p.GetDeviceId(motor, host), 0),
        (p.enable(motor, host), p.Enable(motor, host), 3),
        (p.stop(motor, host, clear_fault=flag), p.Stop(motor, host, flag), 4),
        (p.set_zero(motor, host), p.SetZero(motor, host), 6),
        (p.save_params(motor, host), p.SaveParams(motor, host), 22),
        (p.active_report(motor, host, enabled=flag), p.ActiveReport(motor, host, flag), 24),
    ]
    for frame, expected, comm_type in cases:
        assert frame.comm_type == comm_type and frame.dest == motor and frame.area2 == host
        assert len(frame.data) == 8
        decoded = p.decode_request(frame, RS00)
        assert type(decoded) is type(expected) and decoded == expected


def test_fixed_data_patterns_from_the_manual() -> None:
    assert p.stop(1, 0xFD, clear_fault=True).data == bytes([1, 0, 0, 0, 0, 0, 0, 0])
    assert p.set_zero(1, 0xFD).data == bytes([1, 0, 0, 0, 0, 0, 0, 0])
    assert p.save_params(1, 0xFD).data == bytes([1, 2, 3, 4, 5, 6, 7, 8])
    assert p.active_report(1, 0xFD, enabled=True).data == bytes([1, 2, 3, 4, 5, 6, 1, 0])


@given(ids, ids, st.sampled_from(PARAMS), st.data())
def test_parameter_write_and_read_round_trip(motor: int, host: int, param, data) -> None:
    if param.kind is ParamKind.F32:
        lo, hi = max(param.minimum, -1e6), min(param.maximum, 1e6)
        value = data.draw(frac(lo, hi))
    else:
        value = data.draw(st.integers(int(param.minimum), int(param.maximum)))
    request = p.decode_request(p.write_param(motor, host, param, value), RS00)
    assert isinstance(request, p.WriteParam) and request.index == param.index
    assert request.value == pytest.approx(value, rel=1e-6)
    read = p.decode_request(p.read_param(motor, host, param.index), RS00)
    assert read == p.ReadParam(motor, host, param.index)
    reply = p.decode_reply(p.read_param_reply(motor, host, param.index, request.raw), RS00)
    assert isinstance(reply, p.ParamValue) and reply.ok and reply.value == request.value


def test_parameter_layouts() -> None:
    run_mode = p.write_param(1, 0xFD, PARAMS_BY_NAME["run_mode"], 5)
    assert run_mode.data == bytes.fromhex("0570 0000 05000000")
    timeout = p.write_param(1, 0xFD, PARAMS_BY_NAME["canTimeout"], 20000)
    assert timeout.data == bytes.fromhex("2870 0000 204E0000")
    clamped = p.decode_request(p.write_param(1, 0xFD, PARAMS_BY_NAME["limit_torque"], 99), RS00)
    assert clamped.value == 14.0


def test_refused_read_reply() -> None:
    frame = p.read_param_reply(3, 0xFD, 0x1234, bytes(4), ok=False)
    assert frame.arbitration_id == 0x11010300 | 0xFD
    reply = p.decode_reply(frame, RS00)
    assert isinstance(reply, p.ParamValue) and not reply.ok and reply.value is None


@given(ids, st.integers(0, 2**64 - 1))
def test_device_id_reply(motor: int, uid: int) -> None:
    frame = p.device_id_reply(motor, uid)
    assert frame.arbitration_id == (motor << 8) | 0xFE
    assert p.decode_reply(frame, RS00) == p.DeviceId(motor, uid)


@given(ids, ids, st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1))
def test_fault_report_round_trip(motor: int, host: int, word: int, warning: int) -> None:
    frame = p.fault_report(motor, host, word, warning)
    assert frame.comm_type == 21 and frame.dest == host
    reply = p.decode_reply(frame, RS00)
    assert reply == p.FaultReport(motor, host, p.FaultWord(word), warning)


def test_fault_word_bits() -> None:
    word = p.decode_reply(p.fault_report(1, 0xFD, (1 << 0) | (1 << 7) | (1 << 16)), RS00)
    assert word.fault_word == (
        p.FaultWord.OVERTEMPERATURE
        | p.FaultWord.ENCODER_UNCALIBRATED
        | p.FaultWord.PHASE_A_OVERCURRENT
    )


# ----------------------------------------------------------------------------- malformed


@pytest.mark.parametrize(
    "frame",
    [
        p.Frame(0x0200FD01, bytes(7)),  # short
        p.Frame(0x0200FD01, bytes(9)),  # long
        p.Frame((2 << 24) | (3 << 22) | 0x01FD, bytes(8)),  # mode field 3
        p.Frame(0x1C0001FD, bytes(8)),  # type 28: not a reply we know
        p.Frame(0x1102_01FD, bytes(8)),  # read reply with status 2
    ],
)
def test_malformed_replies_raise(frame: p.Frame) -> None:
    with pytest.raises(p.MalformedFrame):
        p.decode_reply(frame, RS00)


@pytest.mark.parametrize(
    "frame",
    [
        p.Frame(0x0100FD01, bytes(7)),
        p.Frame(0x0600FD01, bytes(8)),  # set zero without byte0 = 1
        p.Frame(0x1600FD01, bytes(8)),  # save without the pattern
        p.Frame(0x1800FD01, bytes([1, 2, 3, 4, 5, 6, 2, 0])),  # report flag 2
        p.Frame(0x0200FD01, bytes(8)),  # type 2 is not a request
    ],
)
def test_malformed_requests_raise(frame: p.Frame) -> None:
    with pytest.raises(p.MalformedFrame):
        p.decode_request(frame, RS00)


@given(v=st.floats(allow_nan=False), kd=st.floats(allow_nan=False),
       t=st.floats(allow_nan=False), model=st.sampled_from(sorted(MODEL_RANGES)))
def test_the_tick_encoder_is_operation_control_bit_for_bit(v, kd, t, model):
    from runtime.motors.tick_codec import CommandEncoder

    r = ranges_for(model)
    frame = p.operation_control(7, r, velocity_rad_s=v, kd=kd, torque_nm=t)
    assert CommandEncoder(7, r).encode(v, kd, t) == (frame.arbitration_id, frame.data)
