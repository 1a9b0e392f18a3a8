"""The driver reports what the bus really did: stale replies, receive errors, odd frames,
error frames, filters, active reports, fault words, the wire's torque limit, per-model
ranges, misuse."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import can
import pytest

from dwd_codegen.manifest_params import motor_unit_params
from dwd_codegen.motor_unit_spec import DEFAULT_REPLY_DEADLINE_MS
from dwd_codegen.spec import load
from dwd_sim.can_interface import SimBus
from dwd_sim.firmware import Corruption
from dwd_sim.simple_load import SimpleLoadParams
from dwd_sim.threaded import ThreadedFirmware
from runtime.core.errors import ConfigError, MisuseError, RefusedCommand
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.bus import open_bus
from runtime.motors.bus_errors import host_filters
from runtime.motors.config import MotorUnitConfig, example_params
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import BusErrorKind, MotorCommand
from runtime.motors.ledger import PROBE_AFTER, SILENT_TICKS
from runtime.motors.ranges import ranges_for
from tests.conftest import MORPHOLOGIES

RS00 = ranges_for("RS00")
CONFIG = MotorUnitConfig.from_params(example_params())
FREE_SPINNING = SimpleLoadParams(wire_stiffness_nm_rad=0.0).factory()


@contextmanager
def running(config: MotorUnitConfig = CONFIG,
            **sim: Any) -> Iterator[tuple[SimBus, MotorUnitDriver]]:
    with open_bus("sim-inproc", **sim) as bus, MotorUnitDriver(bus, config) as driver:
        assert isinstance(bus, SimBus)
        yield bus, driver


def torques(*values: float) -> list[MotorCommand]:
    return [MotorCommand(v) for v in values]


def events_of(result: ev.TickResult, kind: type) -> list:
    return [e for e in result.events if isinstance(e, kind)]


# ----------------------------------------------------------------------------- stale replies


def test_replies_delayed_beyond_the_next_command_are_never_taken_as_fresh() -> None:
    """3 ms of reply delay at a 2 ms tick: every reply describes the previous command."""
    with running() as (bus, driver):
        bus.unit.motors[3].faults.reply_delay_s = 0.003
        for k in range(30):
            result = driver.tick(torques(0, 0, 0.1 * (k + 1), 0))
            assert not result.feedback[2].fresh, k
            assert ev.MissingReply("m3", 3) in result.events
            if k:
                assert ev.LateReply("m3", 3) in result.events
            assert all(f.fresh for i, f in enumerate(result.feedback) if i != 2)
        assert driver.stats.late_replies == 29


def test_after_a_lost_reply_the_driver_resynchronises() -> None:
    """A reply lost without a trace makes the next ones look a tick late; a read resyncs."""
    with running() as (bus, driver):
        bus.unit.motors[4].faults.corrupt_next = Corruption.UNKNOWN_MOTOR  # m4's reply is gone
        results = [driver.tick(torques(0, 0, 0, 1.0)) for _ in range(PROBE_AFTER + 3)]
        assert not results[0].feedback[3].fresh
        assert driver.stats.probes >= 1 and driver.stats.lost_replies >= 1
        assert results[-1].all_fresh and not results[-1].events
        assert results[-1].feedback[3].torque_nm == pytest.approx(1.0, abs=RS00.lsb("torque"))


def test_after_a_lost_reply_the_late_ones_still_carry_the_motor_a_tick_old() -> None:
    """Until the ledger resynchronises, replies are late but alive: never more than a tick old."""
    with running() as (bus, driver):
        driver.tick(torques(0, 0, 0, 0.5))
        bus.unit.motors[4].faults.stop_replying = True
        assert driver.tick(torques(0, 0, 0, 1.0)).feedback[3].age_ticks == 1
        bus.unit.motors[4].faults.stop_replying = False
        seen = []
        for k in range(PROBE_AFTER + 3):
            fb = driver.tick(torques(0, 0, 0, 1.5 + k)).feedback[3]
            assert fb.fresh or fb.age_ticks == 1, (k, fb)
            seen.append(fb.torque_nm)
        assert seen[0] == pytest.approx(1.5, abs=RS00.lsb("torque"))  # the values move on
        assert seen[-1] == pytest.approx(1.5 + PROBE_AFTER + 2, abs=RS00.lsb("torque"))


def test_a_motor_silent_for_whole_ticks_is_forgiven_what_it_owes() -> None:
    with running() as (bus, driver):
        bus.unit.motors[1].faults.stop_replying = True
        for _ in range(SILENT_TICKS):
            assert ev.MissingReply("m1", 1) in driver.tick(torques(0, 0, 0, 0)).events
        bus.unit.motors[1].faults.stop_replying = False
        assert driver.tick(torques(0, 0, 0, 0)).all_fresh


# ----------------------------------------------------------------------------- receive side


def test_a_receive_error_inside_the_tick_is_an_event() -> None:
    with running() as (bus, driver):
        bus.adapter_faults.recv_error = "Network is down"
        result = driver.tick(torques(0, 0, 0, 0))
        assert ev.BusError(BusErrorKind.RECEIVE_FAILED, "Network is down") in result.events
        assert driver.stats.bus_errors == 1
        assert driver.tick(torques(0, 0, 0, 0)).all_fresh


def test_a_refused_tick_loses_no_fault_report() -> None:
    """The commands are screened before anything is read: a type-21 report waiting stays."""
    with running() as (bus, driver):
        bus.unit.motors[2].faults.report_fault_word = int(p.FaultWord.STALL_OVERLOAD)
        bus.unit.run_for(0.002)  # the motor sends its report between two ticks
        with pytest.raises(MisuseError, match="m1"):
            driver.tick(torques(float("nan"), 0, 0, 0))
        result = driver.tick(torques(0, 0, 0, 0))
        assert ev.FaultReport("m2", 2, p.FaultWord.STALL_OVERLOAD, 0) in result.events


class _ReturnsAtOnce(can.BusABC):
    """A bus whose `recv` returns None at once when nothing is there, whatever the timeout.

    pcan's receive returns early on BUSLIGHT / BUSHEAVY; python-can 4.6's
    `BusABC.recv` retries until the timeout, but an interface (or a wrapper
    such as `LoggingBus`) that overrides `recv` need not.
    """

    def __init__(self, wrapped: can.BusABC) -> None:
        self.wrapped = wrapped
        super().__init__(channel=None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.wrapped.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.wrapped.recv(0.0)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.wrapped.recv(0.0), False


def test_an_empty_receive_before_the_deadline_does_not_end_the_tick() -> None:
    channel = f"dwd-test-{uuid.uuid4().hex[:8]}"
    with (
        ThreadedFirmware(channel, plant_factory=FREE_SPINNING),
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as virtual,
        _ReturnsAtOnce(virtual) as bus,
        MotorUnitDriver(bus, CONFIG, reply_deadline_s=0.5) as driver,
    ):
        for _ in range(20):
            result = driver.tick_torques([1.0, 0.0, 0.0, 0.0])
            assert result.all_fresh, result.events


def test_the_receive_filter_is_set_at_start_and_restored_at_close() -> None:
    with open_bus("sim-inproc") as bus:
        assert bus.filters is None
        with MotorUnitDriver(bus, CONFIG):
            assert bus.filters == host_filters(0xFD)
        assert bus.filters is None


@pytest.mark.parametrize(("aid", "byte1", "kind"), [
    (0x040, 0x00, BusErrorKind.BUS_OFF),
    (0x004, 0x10, BusErrorKind.ERROR_PASSIVE),
    (0x004, 0x20, BusErrorKind.ERROR_PASSIVE),
    (0x004, 0x01, BusErrorKind.RX_OVERFLOW),
    (0x088, 0x00, BusErrorKind.ERROR_FRAME),
])
def test_error_frames_are_events(aid: int, byte1: int, kind: BusErrorKind) -> None:
    with running() as (bus, driver):
        bus.inject(can.Message(arbitration_id=aid, is_error_frame=True, is_extended_id=False,
                               data=bytes([0, byte1, 0, 0, 0, 0, 0, 0])))
        result = driver.tick(torques(0, 0, 0, 0))
        (error,) = events_of(result, ev.BusError)
        assert error.kind is kind and f"0x{aid:03X}" in error.detail
        assert result.all_fresh


def test_error_frames_pass_the_filter_on_a_software_filtered_bus() -> None:
    """python-can's virtual bus filters in Python: error frames must still reach the driver."""
    channel = f"dwd-test-{uuid.uuid4().hex[:8]}"
    with (
        ThreadedFirmware(channel, plant_factory=FREE_SPINNING),
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as bus,
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as adapter,
        MotorUnitDriver(bus, CONFIG, reply_deadline_s=0.5) as driver,
    ):
        adapter.send(can.Message(arbitration_id=0x040, is_error_frame=True,
                                 is_extended_id=False, data=bytes(8)))
        events = [e for _ in range(3) for e in driver.tick_torques([0.0] * 4).events]
        assert [e.kind for e in events if isinstance(e, ev.BusError)] == [BusErrorKind.BUS_OFF]


# ----------------------------------------------------------------------------- odd frames


def test_malformed_frames_are_dropped_and_counted() -> None:
    with running() as (bus, driver):
        bus.unit.motors[2].faults.corrupt_next = Corruption.SHORT
        result = driver.tick(torques(0, 0, 0, 0))
        assert result.dropped_frames == 1 and driver.stats.dropped_frames == 1
        assert result.events == (ev.MissingReply("m2", 2),)
        assert driver.tick(torques(0, 0, 0, 0)).all_fresh  # the damaged reply paid its debt


def test_frames_for_another_host_are_filtered_out_by_the_bus() -> None:
    with running() as (bus, driver):
        bus.unit.motors[2].faults.corrupt_next = Corruption.WRONG_HOST
        result = driver.tick(torques(0, 0, 0, 0))
        assert result.dropped_frames == 0 and result.events == (ev.MissingReply("m2", 2),)


def test_a_frame_from_an_unknown_id_is_an_event() -> None:
    with running() as (bus, driver):
        bus.unit.motors[4].faults.corrupt_next = Corruption.UNKNOWN_MOTOR
        result = driver.tick(torques(0, 0, 0, 0))
        unknown = [e for e in result.events if isinstance(e, ev.UnknownId)]
        assert len(unknown) == 1 and (unknown[0].arbitration_id >> 8) & 0xFF == 0x7E
        assert ev.MissingReply("m4", 4) in result.events
        assert result.dropped_frames == 0


def test_a_refused_send_is_an_event_not_an_exception() -> None:
    with running() as (bus, driver):
        send = bus.send

        def flaky(msg: can.Message, timeout: float | None = None) -> None:
            if msg.arbitration_id & 0xFF == 2:
                raise can.CanOperationError("transmit buffer full")
            send(msg, timeout)

        bus.send = flaky
        result = driver.tick(torques(0, 0, 0, 0))
        assert result.events == (ev.SendFailed("m2", 2, "transmit buffer full"),)
        assert not result.feedback[1].fresh and result.feedback[0].fresh
        bus.send = send


# ----------------------------------------------------------------------------- set-up


def test_active_reporting_is_switched_off_at_set_up() -> None:
    """Old firmware sends its active reports as type 2: left on, they would pass for replies."""
    with open_bus("sim-inproc") as bus:
        for motor in bus.unit.motors.values():
            motor.active_report = True
            motor.faults.old_firmware_reports = True
        with MotorUnitDriver(bus, CONFIG) as driver:
            assert not any(m.active_report for m in bus.unit.motors.values())
            for _ in range(50):  # 100 ms: ten report periods
                result = driver.tick(torques(0, 0, 0, 0))
                assert result.all_fresh and not result.events


def test_the_fault_word_names_hardware_identification_and_position_init() -> None:
    with running() as (bus, driver):
        bus.unit.motors[1].faults.report_fault_word = (1 << 8) | (1 << 9) | (1 << 12)
        bus.unit.run_for(0.002)
        (report,) = events_of(driver.tick(torques(0, 0, 0, 0)), ev.FaultReport)
        word = report.fault_word
        assert p.FaultWord.HARDWARE_IDENTIFICATION in word and p.FaultWord.POSITION_INIT in word
        assert p.flag_names(word) == "HARDWARE_IDENTIFICATION|POSITION_INIT|bit12"
        assert p.flag_names(p.FaultWord(0)) == "none"


# ----------------------------------------------------------------------------- torque limits


def test_torque_is_clamped_where_the_wire_reaches_its_tension_limit() -> None:
    config = MotorUnitConfig.from_params(example_params(winding_radius_m=0.01,
                                                        tension_limit_n={"min": 5, "max": 300}))
    assert [m.torque_limit_nm for m in config.motors] == [pytest.approx(3.0)] * 4
    with running(config) as (bus, driver):
        driver.tick_torques([10.0, -10.0, 2.0, 0.0])
        got = [bus.unit.motors[c].command.torque_nm for c in (1, 2, 3)]
        assert got == [pytest.approx(v, abs=RS00.lsb("torque")) for v in (3.0, -3.0, 2.0)]
        assert all(m.params[0x700B] == pytest.approx(3.0) for m in bus.unit.motors.values())


def test_an_rs03_unit_gets_its_own_torque_limit() -> None:
    params = example_params(torque_peak_nm=40.0, winding_radius_m=0.05,
                            tension_limit_n={"min": 5.0, "max": 900.0})
    for m in params["motors"]:
        m["model"] = "RS03"
    config = MotorUnitConfig.from_params(params)
    assert [m.torque_limit_nm for m in config.motors] == [40.0] * 4  # min(40, 60, 900 · 0.05)
    with running(config, model="RS03") as (bus, driver):
        assert all(m.params[0x700B] == pytest.approx(40.0) for m in bus.unit.motors.values())
        driver.tick_torques([50.0, 0.0, 0.0, 0.0])
        assert bus.unit.motors[1].command.torque_nm == pytest.approx(
            40.0, abs=ranges_for("RS03").lsb("torque"))


def test_a_parameter_outside_the_models_range_is_refused_not_clamped() -> None:
    with running() as (_, driver):
        with pytest.raises(ConfigError, match=r"limit_torque = 20.0 to m1 \(RS00\): outside"):
            driver.write_param("limit_torque", 20.0)
        with pytest.raises(ConfigError, match="read-only"):
            driver.write_param("mechPos", 1.0)


# ----------------------------------------------------------------------------- misuse


def test_programming_misuse_is_not_an_operator_refusal() -> None:
    with running() as (_, driver):
        pass
    for call in (lambda: driver.tick(torques(0, 0, 0, 0)), driver.start,
                 lambda: driver.read_param("VBUS")):
        with pytest.raises(MisuseError) as info:
            call()
        assert not isinstance(info.value, RefusedCommand)


# ----------------------------------------------------------------------------- reply deadline


def test_the_reply_deadline_is_a_motor_unit_setting(tmp_path, compiled) -> None:
    """YAML `reply_deadline_ms` → manifest → MotorUnitConfig → the driver's deadline."""
    shipped = load(MORPHOLOGIES / "motor_unit.yaml").reply_deadline_ms
    assert compiled["motor_unit"].unit.reply_deadline_s == pytest.approx(shipped / 1000.0)
    assert compiled["motor_unit"].params == example_params()  # what tests and the sim use
    lines = (MORPHOLOGIES / "motor_unit.yaml").read_text().splitlines(keepends=True)
    text = "".join(line for line in lines if not line.startswith("reply_deadline_ms"))
    (tmp_path / "motor_unit.yaml").write_text(text)
    assert load(tmp_path / "motor_unit.yaml").reply_deadline_ms == DEFAULT_REPLY_DEADLINE_MS
    (tmp_path / "motor_unit.yaml").write_text(text + "reply_deadline_ms: 3.5\n")
    config = MotorUnitConfig.from_params(motor_unit_params(load(tmp_path / "motor_unit.yaml")))
    assert config.reply_deadline_s == pytest.approx(0.0035)
    with open_bus("sim-inproc") as bus:
        assert MotorUnitDriver(bus, config).reply_deadline_s == pytest.approx(0.0035)
        assert MotorUnitDriver(bus, config, reply_deadline_s=0.5).reply_deadline_s == 0.5
