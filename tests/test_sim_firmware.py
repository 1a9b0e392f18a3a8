"""Simulated RS00 firmware, the simulated unit's clocks, and the dwd-sim python-can interface."""

from __future__ import annotations

import math
import time

import can
import numpy as np
import pytest

from dwd_sim.can_interface import SimBus
from dwd_sim.firmware import OVERTEMPERATURE_C, Corruption, SimMotor
from dwd_sim.plant import MitLaw, register_plant
from dwd_sim.sim_unit import SimUnit
from dwd_sim.simple_load import SimpleLoadParams
from runtime.motors import protocol as p
from runtime.motors.ranges import PARAMS_BY_NAME, ranges_for
from runtime.motors.turns import wrap_angle

RS00 = ranges_for("RS00")
HOST = 0xFD


def motor(can_id: int = 1) -> SimMotor:
    return SimMotor(can_id, np.random.default_rng(0), host_id=HOST)


def reply(m: SimMotor, frame: p.Frame, now_s: float = 0.0) -> p.Frame:
    """The single frame the motor answers with."""
    out = m.handle(frame, now_s)
    assert len(out) == 1, out
    delay_s, answer = out[0]
    assert delay_s == 0.0
    return answer


def status(m: SimMotor, frame: p.Frame, now_s: float = 0.0) -> p.Feedback:
    fb = p.decode_reply(reply(m, frame, now_s), RS00)
    assert isinstance(fb, p.Feedback)
    return fb


def read(m: SimMotor, name: str) -> float:
    value = p.decode_reply(reply(m, p.read_param(m.can_id, HOST, PARAMS_BY_NAME[name].index)), RS00)
    assert isinstance(value, p.ParamValue) and value.ok
    assert value.value is not None
    return value.value


def write(m: SimMotor, name: str, value: float) -> p.Feedback:
    return status(m, p.write_param(m.can_id, HOST, PARAMS_BY_NAME[name], value))


# ----------------------------------------------------------------------------- one motor


def test_enable_and_stop_set_the_mode() -> None:
    m = motor()
    assert status(m, p.enable(1, HOST)).mode is p.MotorMode.RUN
    assert status(m, p.stop(1, HOST)).mode is p.MotorMode.RESET


def test_mit_law_with_quantised_command() -> None:
    m = motor()
    m.observe(shaft_rad=1.0, velocity_rad_s=2.0)
    status(m, p.enable(1, HOST))
    frame = p.operation_control(
        1, RS00, position_rad=1.5, velocity_rad_s=3.0, kp=4.0, kd=0.5, torque_nm=0.25
    )
    fb = status(m, frame)
    c = p.decode_request(frame, RS00)  # the firmware only ever sees the quantised values
    expected = c.kd * (c.velocity_rad_s - 2.0) + c.kp * (c.position_rad - 1.0) + c.torque_nm
    assert m.torque_nm == pytest.approx(expected)
    assert expected == pytest.approx(0.5 * 1.0 + 4.0 * 0.5 + 0.25, abs=0.01)
    assert fb.torque_nm == pytest.approx(expected, abs=RS00.lsb("torque"))


def test_torque_is_clamped_to_the_model_and_to_limit_torque() -> None:
    m = motor()
    m.observe(0.0, 0.0)
    status(m, p.enable(1, HOST))
    status(m, p.operation_control(1, RS00, position_rad=10.0, kp=500.0))
    assert m.torque_nm == 14.0
    write(m, "limit_torque", 3.0)
    m.observe(0.0, 0.0)
    assert m.output_torque_nm() == pytest.approx(3.0)


def test_torque_speed_line_caps_torque_along_the_motion() -> None:
    m = motor()
    m.observe(0.0, 30.0)
    status(m, p.enable(1, HOST))
    status(m, p.operation_control(1, RS00, torque_nm=14.0))
    assert m.torque_nm == pytest.approx(14.0 * (1 - 30.0 / 33.0), rel=1e-3)
    status(m, p.operation_control(1, RS00, torque_nm=-14.0))  # braking is not capped
    assert m.torque_nm == pytest.approx(-14.0, abs=RS00.lsb("torque"))


def test_no_torque_in_reset_mode_or_other_run_modes() -> None:
    m = motor()
    m.observe(0.0, 0.0)
    status(m, p.operation_control(1, RS00, torque_nm=5.0))
    assert m.torque_nm == 0.0
    write(m, "run_mode", 2)
    status(m, p.enable(1, HOST))
    status(m, p.operation_control(1, RS00, torque_nm=5.0))
    assert m.torque_nm == 0.0


def test_feedback_wraps_the_angle_and_quantises() -> None:
    m = motor()
    m.observe(shaft_rad=30.0, velocity_rad_s=-4.0)
    fb = status(m, p.enable(1, HOST))
    assert fb.angle_rad == pytest.approx(wrap_angle(30.0), abs=RS00.lsb("position"))
    assert fb.angle_rad == pytest.approx(30.0 - 8 * math.pi, abs=RS00.lsb("position"))
    assert fb.velocity_rad_s == pytest.approx(-4.0, abs=RS00.lsb("velocity"))
    assert fb.temperature_c == pytest.approx(m.temperature_c, abs=0.1)
    assert read(m, "mechPos") == pytest.approx(30.0, rel=1e-6)  # multi-turn, unwrapped


def test_parameter_reads_and_writes() -> None:
    m = motor()
    assert read(m, "loc_kp") == 30.0
    assert read(m, "VBUS") == pytest.approx(48.0, abs=0.5)
    write(m, "canTimeout", 4000)
    assert read(m, "canTimeout") == 4000
    assert m.can_timeout_s == pytest.approx(0.2)
    write(m, "limit_spd", 99.0)
    assert read(m, "limit_spd") == 33.0  # clamped to the parameter's range
    m.observe(2.0, 0.0)
    write(m, "mechPos", 0.0)  # read-only: ignored
    assert read(m, "mechPos") == pytest.approx(2.0)
    refused = p.decode_reply(reply(m, p.read_param(1, HOST, 0x7FFF)), RS00)
    assert isinstance(refused, p.ParamValue) and not refused.ok


def test_save_keeps_a_copy_of_the_parameters() -> None:
    m = motor()
    write(m, "loc_kp", 12.0)
    assert m.saved_params[PARAMS_BY_NAME["loc_kp"].index] == 30.0
    status(m, p.save_params(1, HOST))
    assert m.saved_params[PARAMS_BY_NAME["loc_kp"].index] == 12.0


def test_set_zero_moves_the_mechanical_zero() -> None:
    m = motor()
    m.observe(5.0, 0.0)
    fb = status(m, p.set_zero(1, HOST))
    assert fb.angle_rad == pytest.approx(0.0, abs=RS00.lsb("position"))
    m.observe(6.0, 0.0)
    assert read(m, "mechPos") == pytest.approx(1.0)


def test_get_device_id_answers_with_the_uid() -> None:
    m = motor(9)
    answer = reply(m, p.get_device_id(9, HOST))
    assert answer.arbitration_id == (9 << 8) | 0xFE
    assert p.decode_reply(answer, RS00) == p.DeviceId(9, m.uid)


def test_can_timeout_drops_to_reset_and_commands_feed_it() -> None:
    m = motor()
    write(m, "canTimeout", 2000)  # 0.1 s
    status(m, p.enable(1, HOST), now_s=0.0)
    m.step(0.05, now_s=0.08)
    assert m.mode is p.MotorMode.RUN
    status(m, p.operation_control(1, RS00, torque_nm=1.0), now_s=0.09)
    m.step(0.05, now_s=0.18)
    assert m.mode is p.MotorMode.RUN
    m.step(0.05, now_s=0.20)
    assert m.mode is p.MotorMode.RESET
    assert m.command.torque_nm == 0.0


def test_without_can_timeout_the_motor_stays_enabled() -> None:
    m = motor()
    status(m, p.enable(1, HOST))
    m.step(10.0, now_s=10.0)
    assert m.mode is p.MotorMode.RUN


def test_injected_fault_latches_reports_and_needs_clearing() -> None:
    m = motor()
    status(m, p.enable(1, HOST))
    m.faults.set_fault_bit(p.FeedbackFault.UNDERVOLTAGE)
    out = [f for _, f in m.handle(p.operation_control(1, RS00, torque_nm=2.0), 0.0)]
    report, fb = (p.decode_reply(f, RS00) for f in out)
    assert isinstance(report, p.FaultReport) and report.fault_word == p.FaultWord.UNDERVOLTAGE
    assert isinstance(fb, p.Feedback)
    assert fb.faults == p.FeedbackFault.UNDERVOLTAGE and fb.mode is p.MotorMode.RESET
    assert status(m, p.enable(1, HOST)).mode is p.MotorMode.RESET  # refused while latched
    assert status(m, p.stop(1, HOST)).faults == p.FeedbackFault.UNDERVOLTAGE
    assert not status(m, p.stop(1, HOST, clear_fault=True)).faults
    assert status(m, p.enable(1, HOST)).mode is p.MotorMode.RUN


def test_overheat_latches_overtemperature_until_it_cools() -> None:
    m = motor()
    status(m, p.enable(1, HOST))
    m.faults.overheat = True
    ((_, report_frame),) = m.step(0.002, 0.002)
    report = p.decode_reply(report_frame, RS00)
    assert report.fault_word == p.FaultWord.OVERTEMPERATURE
    fb = status(m, p.operation_control(1, RS00), now_s=0.002)
    assert fb.temperature_c > OVERTEMPERATURE_C
    assert fb.faults == p.FeedbackFault.OVERTEMPERATURE and fb.mode is p.MotorMode.RESET
    status(m, p.stop(1, HOST, clear_fault=True), now_s=0.002)
    m.step(0.002, 0.004)
    assert m.latched == p.FeedbackFault.OVERTEMPERATURE  # still hot: latched again
    m.faults.overheat = False
    status(m, p.stop(1, HOST, clear_fault=True), now_s=0.004)
    m.step(0.002, 0.006)
    assert not m.latched


def test_active_reporting_every_10_ms_as_type_24() -> None:
    m = motor()
    status(m, p.active_report(1, HOST, enabled=True), now_s=0.0)
    reports = []
    for k in range(1, 51):
        reports += m.step(0.001, now_s=k * 0.001)
    assert len(reports) == 5
    assert all(f.comm_type == p.CommType.ACTIVE_REPORT for _, f in reports)
    status(m, p.active_report(1, HOST, enabled=False), now_s=0.05)
    assert not any(m.step(0.001, now_s=0.05 + k * 0.001) for k in range(1, 30))


def test_hooks_silence_delay_and_corrupt() -> None:
    m = motor()
    m.faults.stop_replying = True
    assert m.handle(p.enable(1, HOST), 0.0) == []
    assert m.mode is p.MotorMode.RUN  # it obeyed all the same
    m.faults.stop_replying = False
    m.faults.reply_delay_s = 0.004
    assert m.handle(p.enable(1, HOST), 0.0)[0][0] == 0.004
    m.faults.reply_delay_s = 0.0
    # frames leave in order: one sent 1 ms later still waits for the delayed one
    assert m.handle(p.enable(1, HOST), 0.001)[0][0] == pytest.approx(0.003)
    now = 0.01
    m.faults.corrupt_next = Corruption.SHORT
    assert len(reply(m, p.enable(1, HOST), now).data) == 7
    assert m.faults.corrupt_next is None
    assert len(reply(m, p.enable(1, HOST), now).data) == 8
    m.faults.corrupt_next = Corruption.WRONG_HOST
    assert reply(m, p.enable(1, HOST), now).dest != HOST
    m.faults.corrupt_next = Corruption.UNKNOWN_MOTOR
    assert (reply(m, p.enable(1, HOST), now).arbitration_id >> 8) & 0xFF == 0x7E


def test_malformed_requests_get_no_answer() -> None:
    m = motor()
    assert m.handle(p.Frame(0x0300FD01, bytes(5)), 0.0) == []
    assert m.handle(p.Frame(0x0600FD01, bytes(8)), 0.0) == []  # set zero without byte0 = 1
    assert m.mode is p.MotorMode.RESET


def test_host_id_is_learnt_from_requests() -> None:
    m = motor()
    assert reply(m, p.enable(1, 0x22)).dest == 0x22
    assert reply(m, p.operation_control(1, RS00)).dest == 0x22  # type 1 carries no host id


# ----------------------------------------------------------------------------- the unit and clocks


def test_lockstep_advances_once_every_enabled_motor_was_commanded() -> None:
    unit = SimUnit((1, 2, 3), seed=1)
    for cid in (1, 2):
        unit.receive(p.enable(cid, HOST))
    unit.receive(p.operation_control(1, RS00))
    unit.receive(p.operation_control(3, RS00))  # not enabled: does not count
    assert unit.ticks == 0
    unit.receive(p.operation_control(2, RS00))
    assert unit.ticks == 1 and unit.time_s == pytest.approx(0.002)


def test_lockstep_without_enabled_motors_advances_after_all_were_commanded() -> None:
    unit = SimUnit((1, 2), seed=1, tick_s=0.01)
    unit.receive(p.operation_control(1, RS00))
    assert unit.ticks == 0
    unit.receive(p.operation_control(2, RS00))
    assert unit.time_s == pytest.approx(0.01)


def test_the_plant_moves_under_torque() -> None:
    unit = SimUnit((1,), seed=2, plant_factory=SimpleLoadParams(wire_stiffness_nm_rad=0).factory())
    unit.receive(p.enable(1, HOST))
    start = unit.motors[1].mech_pos_rad
    for _ in range(100):
        unit.receive(p.operation_control(1, RS00, torque_nm=1.0))
    m = unit.motors[1]
    assert m.velocity_rad_s > 5.0 and m.mech_pos_rad > start + 1.0
    assert unit.time_s == pytest.approx(0.2)


def test_wire_spring_holds_the_motor_against_torque() -> None:
    params = SimpleLoadParams(wire_stiffness_nm_rad=0.5, initial_angle_spread_rad=0.0)
    unit = SimUnit((1,), seed=2, plant_factory=params.factory(), tick_s=0.005)
    unit.receive(p.enable(1, HOST))
    for _ in range(4000):  # 20 s: friction lets it settle
        unit.receive(p.operation_control(1, RS00, torque_nm=1.0))
    assert unit.motors[1].shaft_rad == pytest.approx(1.0 / 0.5, abs=0.1)


class RecordingPlant:
    def __init__(self, n: int) -> None:
        self.applied: list[list[float]] = []
        self.angles = np.zeros(n)

    def motor_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.angles.copy(), np.zeros_like(self.angles)

    def apply_law(self, law: MitLaw) -> None:
        self.applied.append(list(law.torque(self.angles, np.zeros_like(self.angles))))

    def advance(self, dt_s: float) -> None:
        self.angles += 1.0

    def motor_temperature_c(self) -> np.ndarray:
        return 60.0 + self.angles


def test_a_registered_plant_drives_the_bus_on_its_channel() -> None:
    plants: list[RecordingPlant] = []

    def factory(motor_ids, rng):
        plants.append(RecordingPlant(len(motor_ids)))
        return plants[-1]

    register_plant("plant-test", factory)
    try:
        with can.Bus(interface="dwd-sim-inproc", channel="plant-test", motor_ids=(1, 2)) as bus:
            for cid in (1, 2):
                bus.send(
                    can.Message(
                        arbitration_id=p.enable(cid, HOST).arbitration_id,
                        data=bytes(8),
                        is_extended_id=True,
                    )
                )
            for cid in (1, 2):
                f = p.operation_control(cid, RS00, torque_nm=2.0)
                bus.send(
                    can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=True)
                )
            assert bus.unit.motors[2].mech_pos_rad == 1.0
            fb = p.decode_reply(p.Frame(*_last_reply(bus)), RS00)
            assert fb.temperature_c == pytest.approx(60.0, abs=0.1)  # the plant's, not ~25 °C
    finally:
        register_plant("plant-test", None)
    assert len(plants) == 1
    assert plants[0].applied[-1] == pytest.approx([2.0, 2.0], abs=RS00.lsb("torque"))


def _last_reply(bus: SimBus) -> tuple[int, bytes]:
    last = None
    while (msg := bus.recv(0.0)) is not None:
        last = msg
    assert last is not None
    return last.arbitration_id, bytes(last.data)


def _run(seed: int) -> list[tuple[int, bytes]]:
    frames = []
    with SimBus("det", seed=seed) as bus:
        for cid in (1, 2, 3, 4):
            bus.send(
                can.Message(
                    arbitration_id=p.enable(cid, HOST).arbitration_id,
                    data=bytes(8),
                    is_extended_id=True,
                )
            )
        for k in range(200):
            for cid in (1, 2, 3, 4):
                f = p.operation_control(cid, RS00, torque_nm=math.sin(k * 0.05 + cid))
                bus.send(
                    can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=True)
                )
        while (msg := bus.recv(0.0)) is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
    return frames


def test_lockstep_same_seed_same_frames_bit_for_bit() -> None:
    first, again, other = _run(7), _run(7), _run(8)
    assert len(first) == 4 + 800
    assert first == again
    assert first != other


def test_entry_point_opens_a_sim_bus() -> None:
    with can.Bus(interface="dwd-sim-inproc", channel="ep", seed=3, tick_s=0.001) as bus:
        assert isinstance(bus, SimBus)
        assert bus.unit.tick_s == 0.001 and tuple(bus.unit.motors) == (1, 2, 3, 4)
    with pytest.raises(ValueError):
        SimBus("bad", clock="sometimes")


def test_lockstep_delivers_a_delayed_reply_once_time_reaches_it() -> None:
    with SimBus("delay", motor_ids=(1,)) as bus:
        bus.unit.motors[1].faults.reply_delay_s = 0.003
        enable = p.enable(1, HOST)
        bus.send(
            can.Message(arbitration_id=enable.arbitration_id, data=bytes(8), is_extended_id=True)
        )
        assert bus.recv(1.0) is None  # not due yet; lock-step never waits
        bus.unit.run_for(0.004)
        msg = bus.recv(0.0)
        assert msg is not None and (msg.arbitration_id >> 24) == 2


def test_realtime_clock_follows_the_wall_clock() -> None:
    with SimBus("rt", clock="realtime", tick_s=0.002) as bus:
        time.sleep(0.05)
        assert bus.unit.ticks > 0  # the clock thread advanced the plant on its own
        enable = p.enable(1, HOST)
        bus.send(
            can.Message(arbitration_id=enable.arbitration_id, data=bytes(8), is_extended_id=True)
        )
        msg = bus.recv(1.0)
        assert msg is not None and (msg.arbitration_id >> 8) & 0xFF == 1
    ticks = bus.unit.ticks
    time.sleep(0.02)
    assert bus.unit.ticks == ticks  # shut down: the clock thread stopped

