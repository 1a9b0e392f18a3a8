"""Motor-unit driver against the simulated firmware: set-up, ticks, turns, events, shut-down."""

from __future__ import annotations

import json
import math
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dwd_sim import bench_bus
from dwd_sim.can_interface import SimBus
from dwd_sim.simple_load import SimpleLoadParams
from dwd_sim.threaded import ThreadedFirmware
from runtime.core.errors import BusFault, ConfigError, MisuseError
from runtime.motors import events as ev
from runtime.motors import protocol as p
from runtime.motors.bus import LoggingBus, open_bus
from runtime.motors.config import MotorUnitConfig, example_params
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import DriveMode, MotorCommand
from runtime.motors.ranges import ranges_for
from runtime.motors.turns import WRAP_PERIOD_RAD, TurnCounter, unwrap, wrap_angle

RS00 = ranges_for("RS00")
CONFIG = MotorUnitConfig.from_params(example_params())
FREE_SPINNING = SimpleLoadParams(wire_stiffness_nm_rad=0.0).factory()


@contextmanager
def running(
    config: MotorUnitConfig = CONFIG, **sim: object
) -> Iterator[tuple[SimBus, MotorUnitDriver]]:
    with open_bus("sim-inproc", **sim) as bus, MotorUnitDriver(bus, config) as driver:
        assert isinstance(bus, SimBus)
        yield bus, driver


def torques(*values: float) -> list[MotorCommand]:
    return [MotorCommand(v) for v in values]


# ----------------------------------------------------------------------------- configuration


def test_config_from_params() -> None:
    assert CONFIG.host_id == 0xFD and CONFIG.can_timeout_ms == 200
    assert [(m.name, m.can_id, m.sign) for m in CONFIG.motors] == [
        ("m1", 1, 1),
        ("m2", 2, -1),
        ("m3", 3, 1),
        ("m4", 4, -1),
    ]
    assert CONFIG.motors[0].ranges is RS00
    assert (CONFIG.torque_peak_nm, CONFIG.torque_rated_nm) == (14.0, 5.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"host_id": True}, "host_id"),
        ({"host_id": 300}, "host_id"),
        ({"motors": []}, "motors"),
        ({"can_timeout_ms": -1}, "can_timeout_ms"),
        ({"torque_peak_nm": 20.0}, "torque range"),
        ({"torque_rated_nm": 15.0}, "torque_rated_nm"),
        ({"torque_peak_nm": "14"}, "torque_peak_nm"),
        ({"host_id": 1}, "also a motor"),
    ],
)
def test_config_rejects_bad_unit_values(change: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        MotorUnitConfig.from_params(example_params(**change))


@pytest.mark.parametrize(
    ("motor", "message"),
    [
        ({"sign": 0}, "sign"),
        ({"can_id": 0}, "can_id"),
        ({"model": "RS99"}, "RS99"),
        ({"name": ""}, "name"),
        ({"can_id": 2}, "duplicate motor can_id 2"),
        ({"name": "m2"}, "duplicate motor name m2"),
    ],
)
def test_config_rejects_bad_motors(motor: dict, message: str) -> None:
    params = example_params()
    params["motors"][0].update(motor)
    with pytest.raises(ConfigError, match=message):
        MotorUnitConfig.from_params(params)


# ----------------------------------------------------------------------------- turns


@given(
    st.floats(-1000.0, 1000.0),
    st.lists(st.floats(-0.99 * math.pi * 4, 0.99 * math.pi * 4), min_size=1, max_size=200),
)
def test_turn_counter_follows_any_walk_with_steps_below_half_a_wrap(start, steps) -> None:
    truth = start + np.cumsum([0.0, *steps])
    counter = TurnCounter()
    counter.seed(wrap_angle(truth[0]), reference_rad=truth[0])
    positions = [counter.position_rad] + [counter.update(wrap_angle(x)) for x in truth[1:]]
    assert np.allclose(positions, truth, atol=1e-6 * (1 + abs(truth).max()))
    offset = unwrap([wrap_angle(x) for x in truth]) - truth  # offline: whole wraps off, constant
    tol = 1e-6 * (1 + abs(truth).max())
    assert np.allclose(offset, offset[0], atol=tol)
    assert abs(offset[0] - round(offset[0] / WRAP_PERIOD_RAD) * WRAP_PERIOD_RAD) < tol


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_turn_counter_at_full_speed_through_100_wraps_with_quantisation(direction: float) -> None:
    step = direction * RS00.velocity_rad_s * 0.002  # 33 rad/s at 500 Hz
    n = int(100 * WRAP_PERIOD_RAD / abs(step))
    counter = TurnCounter()
    lo, hi = -RS00.position_rad, RS00.position_rad
    for k in range(n):
        true = 0.3 + k * step
        angle = p.uint_to_float(p.float_to_uint(wrap_angle(true), lo, hi), lo, hi)
        position = counter.update(angle)
        assert abs(position - true) <= 2 * RS00.lsb("position") + 1e-9, k
    assert abs(counter.wraps) >= 100


# ----------------------------------------------------------------------------- set-up and shut-down


def test_start_configures_every_motor() -> None:
    with running() as (bus, driver):
        for cid, m in bus.unit.motors.items():
            assert m.mode is p.MotorMode.RUN, cid
            assert m.params[0x7005] == 0  # run_mode: operation control
            # limit_torque: the wire's 450 N on the 16 mm winding radius, below the 14 N m peak
            assert m.params[0x700B] == pytest.approx(450.0 * 0.016, rel=1e-6)
            assert m.can_timeout_s == pytest.approx(0.2)
        assert driver.read_param("VBUS")["m3"] == pytest.approx(48.0, abs=0.5)


def test_start_seeds_turns_from_mech_pos() -> None:
    with open_bus("sim-inproc", seed=5) as bus:
        bus.unit.plant.angle_rad[1] = 41.0  # m2 is many turns out, beyond the ±4π window
        bus.unit.advance(0.002)
        with MotorUnitDriver(bus, CONFIG) as driver:
            result = driver.tick(torques(0, 0, 0, 0))
            assert result.feedback[1].position_rad == pytest.approx(41.0, abs=0.01)
            assert abs(result.feedback[1].angle_rad) < 4 * math.pi


def test_close_sends_zero_torque_then_stop_also_on_exceptions() -> None:
    sent: list[can.Message] = []
    with pytest.raises(ZeroDivisionError), running() as (bus, driver):
        send = bus.send
        bus.send = lambda msg, timeout=None: (sent.append(msg), send(msg, timeout))[1]
        driver.tick(torques(5, 5, 5, 5))
        1 / 0  # noqa: B018
    last = [
        (m.arbitration_id >> 24, m.arbitration_id & 0xFF, m.arbitration_id >> 8 & 0xFFFF)
        for m in sent[-8:]
    ]
    zero_u16 = p.float_to_uint(0.0, -14.0, 14.0)
    assert last[:4] == [(1, cid, zero_u16) for cid in (1, 2, 3, 4)]
    assert [(t, cid) for t, cid, _ in last[4:]] == [(4, cid) for cid in (1, 2, 3, 4)]
    assert all(m.mode is p.MotorMode.RESET for m in bus.unit.motors.values())


def test_close_is_safe_twice_and_ends_ticking() -> None:
    with running() as (_, driver):
        pass
    driver.close()
    with pytest.raises(MisuseError, match="not running"):
        driver.tick(torques(0, 0, 0, 0))
    with pytest.raises(MisuseError, match="closed"):
        driver.start()


def test_a_silent_motor_fails_start_and_the_others_are_stopped() -> None:
    with open_bus("sim-inproc") as bus:
        bus.unit.motors[4].faults.stop_replying = True
        driver = MotorUnitDriver(bus, CONFIG, setup_timeout_s=0.01)
        with pytest.raises(BusFault, match=r"m4 \(CAN id 4\)"):
            driver.start()
        assert all(m.mode is p.MotorMode.RESET for m in bus.unit.motors.values())
        driver.close()


def test_a_faulted_motor_fails_start_unless_faults_are_cleared() -> None:
    with open_bus("sim-inproc") as bus:
        bus.unit.motors[2].faults.set_fault_bit(p.FeedbackFault.UNCALIBRATED)
        with pytest.raises(BusFault, match=r"m2 \(CAN id 2\): mode RESET, faults UNCALIBRATED"):
            MotorUnitDriver(bus, CONFIG).start()
        assert bus.unit.motors[2].latched == p.FeedbackFault.UNCALIBRATED
        driver = MotorUnitDriver(bus, CONFIG)
        driver.start(clear_faults=True)
        assert driver.tick(torques(0, 0, 0, 0)).feedback[1].mode is p.MotorMode.RUN
        driver.close()


# ----------------------------------------------------------------------------- ticks


def test_tick_sends_the_commands_of_each_state() -> None:
    with running() as (bus, driver):
        commands = [
            MotorCommand.for_mode(DriveMode.CONTROL, torque_nm=2.5),
            MotorCommand.for_mode(DriveMode.CALIBRATE, torque_nm=-1.0, velocity_rad_s=9.0),
            MotorCommand.for_mode(DriveMode.ATTACH, velocity_rad_s=3.0, kd_nm_s_rad=0.4),
            MotorCommand.for_mode(DriveMode.FREE, torque_nm=7.0),
        ]
        result = driver.tick(commands)
        got = {cid: m.command for cid, m in bus.unit.motors.items()}
        assert got[1].torque_nm == pytest.approx(2.5, abs=RS00.lsb("torque"))
        assert got[2].velocity_rad_s == pytest.approx(0.0, abs=RS00.lsb("velocity"))
        assert got[3].kd == pytest.approx(0.4, abs=RS00.lsb("kd"))
        assert got[3].velocity_rad_s == pytest.approx(3.0, abs=RS00.lsb("velocity"))
        assert got[3].torque_nm == pytest.approx(0.0, abs=RS00.lsb("torque"))
        assert got[4].torque_nm == pytest.approx(0.0, abs=RS00.lsb("torque"))
        assert all(c.kp == 0.0 for c in got.values())
        assert result.all_fresh and not result.events and result.dropped_frames == 0
        assert [f.name for f in result.feedback] == ["m1", "m2", "m3", "m4"]
        assert result.torques_nm()[0] == pytest.approx(2.5, abs=RS00.lsb("torque"))


def test_attach_needs_damping_and_ticks_refuse_nonsense() -> None:
    with pytest.raises(ValueError, match="Kd > 0"):
        MotorCommand.for_mode(DriveMode.ATTACH, velocity_rad_s=1.0, kd_nm_s_rad=0.0)
    with running() as (bus, driver):
        before = bus.unit.ticks
        with pytest.raises(MisuseError, match="m3"):
            driver.tick(torques(0, 0, math.nan, 0))
        with pytest.raises(MisuseError, match="3 commands for 4 motors"):
            driver.tick(torques(0, 0, 0))
        assert bus.unit.ticks == before  # nothing went out


def test_torque_is_clamped_to_the_units_peak() -> None:
    config = MotorUnitConfig.from_params(example_params(torque_peak_nm=6.0))
    with running(config) as (bus, driver):
        driver.tick_torques([20.0, -20.0, 1.0, 0.0])
        assert bus.unit.motors[1].command.torque_nm == pytest.approx(6.0, abs=RS00.lsb("torque"))
        assert bus.unit.motors[2].command.torque_nm == pytest.approx(-6.0, abs=RS00.lsb("torque"))
        assert bus.unit.motors[1].params[0x700B] == pytest.approx(6.0)  # and in the motor


def test_position_is_continuous_through_many_wraps_at_full_speed() -> None:
    with running(plant_factory=FREE_SPINNING, tick_s=0.005) as (bus, driver):
        positions, truth = [], []
        for torque in (14.0, -14.0):
            for _ in range(1600):  # 8 s each way, most of it at the no-load speed
                result = driver.tick_torques([torque, -torque, 0.0, 0.0])
                positions.append([f.position_rad for f in result.feedback[:2]])
                truth.append([bus.unit.motors[c].mech_pos_rad for c in (1, 2)])
        positions, truth = np.array(positions), np.array(truth)
        assert result.feedback[0].velocity_rad_s == pytest.approx(-32, abs=1.5)
        # the reply precedes the tick's advance: compare with the position one tick earlier
        error = positions[1:] - truth[:-1]
        assert np.abs(error).max() <= 2 * RS00.lsb("position")
        assert np.ptp(positions[:, 0]) > 9 * WRAP_PERIOD_RAD  # ten wraps, forty turns
        assert abs(positions[-1, 0] - positions[0, 0]) < 2 * WRAP_PERIOD_RAD  # back again


def test_a_silent_motor_is_a_missing_reply_event() -> None:
    with running() as (bus, driver):
        good = driver.tick(torques(0, 0, 0, 0)).feedback[1]
        bus.unit.motors[2].faults.stop_replying = True
        result = driver.tick(torques(0, 0, 0, 0))
        assert result.events == (ev.MissingReply("m2", 2),)
        assert not result.feedback[1].fresh and result.feedback[1].age_ticks == 1
        assert result.feedback[1].position_rad == good.position_rad
        assert result.feedback[0].fresh
        assert driver.tick(torques(0, 0, 0, 0)).feedback[1].age_ticks == 2
        bus.unit.motors[2].faults.stop_replying = False
        assert driver.tick(torques(0, 0, 0, 0)).all_fresh
        assert driver.stats.missing_replies == 2 and driver.stats.by_motor_missing == {2: 2}


def test_a_late_reply_is_reported_and_not_taken_for_the_next_tick() -> None:
    with running() as (bus, driver):
        bus.unit.motors[3].faults.reply_delay_s = 0.003  # more than one 2 ms tick
        assert driver.tick(torques(0, 0, 1, 0)).events == (ev.MissingReply("m3", 3),)
        bus.unit.motors[3].faults.reply_delay_s = 0.0
        result = driver.tick(torques(0, 0, 2, 0))  # the 1 N m reply arrives, then the 2 N m one
        assert result.events == (ev.LateReply("m3", 3),) and result.all_fresh
        assert result.feedback[2].torque_nm == pytest.approx(2.0, abs=RS00.lsb("torque"))
        result = driver.tick(torques(0, 0, 2, 0))
        assert result.all_fresh and not result.events
        assert driver.stats.late_replies == 1


def test_fault_bits_and_fault_reports_are_events() -> None:
    with running() as (bus, driver):
        bus.unit.motors[3].faults.set_fault_bit(p.FeedbackFault.STALL_OVERLOAD)
        result = driver.tick(torques(1, 1, 1, 1))
        assert set(result.events) == {
            ev.FaultReport("m3", 3, p.FaultWord.STALL_OVERLOAD, 0),
            ev.FaultBits("m3", 3, p.FeedbackFault.STALL_OVERLOAD, p.NO_FAULTS),
            ev.ModeChanged("m3", 3, p.MotorMode.RESET, p.MotorMode.RUN),
        }
        assert result.feedback[2].faults == p.FeedbackFault.STALL_OVERLOAD
        assert driver.tick(torques(1, 1, 1, 1)).events == ()  # reported once, on the change


def test_overheat_shows_as_temperature_fault_and_report() -> None:
    with running() as (bus, driver):
        bus.unit.motors[1].faults.overheat = True
        events = [e for _ in range(2) for e in driver.tick(torques(0, 0, 0, 0)).events]
        assert ev.FaultReport("m1", 1, p.FaultWord.OVERTEMPERATURE, 0) in events
        assert ev.FaultBits("m1", 1, p.FeedbackFault.OVERTEMPERATURE, p.NO_FAULTS) in events
        assert driver.tick(torques(0, 0, 0, 0)).feedback[0].temperature_c > 145.0


def test_can_timeout_drops_motors_to_reset_when_the_host_goes_quiet() -> None:
    with running() as (bus, driver):
        driver.tick(torques(1, 1, 1, 1))
        bus.unit.run_for(0.3)  # the host is silent for longer than canTimeout (0.2 s)
        result = driver.tick(torques(1, 1, 1, 1))
        assert {e for e in result.events if isinstance(e, ev.ModeChanged)} == {
            ev.ModeChanged(m.name, m.can_id, p.MotorMode.RESET, p.MotorMode.RUN)
            for m in CONFIG.motors
        }
        assert all(m.torque_nm == 0.0 for m in bus.unit.motors.values())


def test_without_can_timeout_the_motors_stay_enabled() -> None:
    config = MotorUnitConfig.from_params(example_params(can_timeout_ms=0))
    with running(config) as (bus, driver):
        bus.unit.run_for(0.5)
        result = driver.tick(torques(1, 1, 1, 1))
        assert not result.events
        assert all(f.mode is p.MotorMode.RUN for f in result.feedback)


def test_set_zero_restarts_the_turn_count() -> None:
    with running(plant_factory=FREE_SPINNING) as (bus, driver):
        for _ in range(300):
            driver.tick_torques([14.0, 0, 0, 0])
        driver.set_zero("m1")
        result = driver.tick_torques([0.0, 0, 0, 0])
        assert abs(result.feedback[0].position_rad) < 0.2
        assert bus.unit.motors[1].mech_pos_rad == pytest.approx(
            result.feedback[0].position_rad, abs=0.2
        )


# ----------------------------------------------------------------------------- buses and logs


def test_open_bus_specs() -> None:
    with open_bus("sim-inproc-realtime", tick_s=0.01) as bus:
        assert isinstance(bus, SimBus) and bus.clock == "realtime"
    with open_bus(f"virtual:{uuid.uuid4().hex}") as bus:
        assert type(bus).__name__ == "VirtualBus"
    for spec, message in [
        ("can0", "is not sim"),
        ("nosuch:can0", "unknown python-can interface"),
        ("virtual:", "is not sim"),
    ]:
        with pytest.raises(ConfigError, match=message):
            open_bus(spec)
    with pytest.raises(ConfigError, match="simulator options"):
        open_bus("virtual:x", seed=1)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_can_log_records_every_frame_sent_and_received(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"bus{suffix}"
    with open_bus("sim-inproc", can_log=path) as bus:
        assert isinstance(bus, LoggingBus)
        with MotorUnitDriver(bus, CONFIG) as driver:
            for _ in range(10):
                driver.tick(torques(1, 2, 3, 4))
    frames = list(can.LogReader(str(path)))
    ticks = [f for f in frames if f.arbitration_id >> 24 == 1]
    replies = [f for f in frames if f.arbitration_id >> 24 == 2 and f.arbitration_id & 0xFF == 0xFD]
    assert len(ticks) == 4 * 10 + 4  # ten ticks and the zero-torque of close()
    # every request of set-up, ticks and close got its type-2 reply (reads answer type 17)
    requests = (1, 3, 4, 18, 24)  # the simulated firmware answers active-report-off too
    assert len(replies) == len([f for f in frames if f.arbitration_id >> 24 in requests])
    read_replies = [
        f for f in frames if f.arbitration_id >> 24 == 17 and f.arbitration_id & 0xFF == 0xFD
    ]
    assert {(f.arbitration_id >> 8) & 0xFF for f in read_replies} == {1, 2, 3, 4}  # mechPos


def test_can_log_rejects_unknown_formats(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\.txt"):
        open_bus("sim-inproc", can_log=tmp_path / "bus.txt")


def test_driver_against_the_firmware_on_its_own_thread() -> None:
    channel = f"dwd-test-{uuid.uuid4().hex[:8]}"
    with (
        ThreadedFirmware(channel, plant_factory=FREE_SPINNING) as firmware,
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as bus,
        MotorUnitDriver(bus, CONFIG, reply_deadline_s=0.5) as driver,
    ):
        for _ in range(100):
            result = driver.tick_torques([2.0, -2.0, 0.0, 0.0])
            assert result.all_fresh, result.events
        assert result.feedback[0].velocity_rad_s > 5.0 and result.feedback[1].velocity_rad_s < -5.0
        firmware.unit.motors[3].faults.stop_replying = True
        result = driver.tick_torques([0.0] * 4, deadline_s=0.05)
        assert result.events == (ev.MissingReply("m3", 3),)
    assert all(m.mode is p.MotorMode.RESET for m in firmware.unit.motors.values())


def test_driver_over_the_realtime_simulator() -> None:
    with (
        open_bus("sim-inproc-realtime", plant_factory=FREE_SPINNING) as bus,
        MotorUnitDriver(bus, CONFIG, reply_deadline_s=0.5) as driver,
    ):
        for _ in range(20):
            result = driver.tick_torques([3.0, 0.0, 0.0, 0.0])
            assert result.all_fresh, result.events
        assert bus.clock == "realtime" and not bus.unit.lockstep


def test_bench_bus_prints_the_figures_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_bus.main(["--json", "--ticks", "20", "--warmup", "5"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert set(figures) == {
        "lockstep_tick_us_median",
        "lockstep_tick_us_p99",
        "threaded_tick_us_median",
        "threaded_tick_us_p99",
        "reply_deadline_ms",
        "reply_deadline_margin_ms",
    }
    assert all(v > 0 for k, v in figures.items() if k != "reply_deadline_margin_ms")
    assert figures["reply_deadline_margin_ms"] == pytest.approx(
        bench_bus.deadline_margin_ms(figures["reply_deadline_ms"],
                                     figures["threaded_tick_us_median"]), abs=0.01)
