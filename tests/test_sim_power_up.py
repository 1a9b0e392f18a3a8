"""Power-up and the motor's own loop: single-turn mechPos, power cycles, rate independence."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from dwd_sim.can_interface import SimBus
from dwd_sim.firmware import SimMotor
from dwd_sim.sim_unit import SimUnit
from dwd_sim.simple_load import SimpleLoadParams
from runtime.motors import protocol as p
from tests.test_sim_firmware import HOST, RS00, read, status, write


def _unit_at(angles: list[float], **kwargs) -> SimUnit:
    """A unit whose shafts sit at these multi-turn angles when the motors power up."""
    from dwd_sim.simple_load import SimpleLoad

    def factory(motor_ids, rng):
        return SimpleLoad(SimpleLoadParams(wire_stiffness_nm_rad=0.0), np.array(angles))

    return SimUnit(tuple(range(1, len(angles) + 1)), plant_factory=factory, **kwargs)


def test_mech_pos_is_single_turn_at_power_up_then_counts_turns() -> None:
    angles = [41.0, -20.0, 3.0, 100.0]
    unit = _unit_at(angles)
    for cid, angle in zip((1, 2, 3, 4), angles, strict=True):
        m = unit.motors[cid]
        assert -math.pi <= read(m, "mechPos") < math.pi  # zero_sta = 1
        assert math.remainder(read(m, "mechPos") - angle, 2 * math.pi) == pytest.approx(0.0,
                                                                                        abs=1e-5)
    m = unit.motors[1]
    start = read(m, "mechPos")
    unit.plant.angle_rad[0] += 4 * math.pi  # two turns while powered: counted
    unit.advance(0.002)
    assert read(m, "mechPos") == pytest.approx(start + 4 * math.pi, abs=1e-4)


def test_zero_sta_0_reports_power_up_position_in_one_positive_turn() -> None:
    m = SimMotor(1, np.random.default_rng(0), host_id=HOST, zero_sta=0)
    m.observe(-20.0, 0.0)
    m.power_up()
    assert 0.0 <= read(m, "mechPos") < 2 * math.pi
    assert math.remainder(read(m, "mechPos") + 20.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-5)


def test_a_power_cycle_forgets_turns_ram_parameters_and_the_enable() -> None:
    unit = _unit_at([0.5])
    m = unit.motors[1]
    status(m, p.enable(1, HOST))
    write(m, "loc_kp", 12.0)  # RAM only: lost at power-off
    status(m, p.set_zero(1, HOST))
    status(m, p.save_params(1, HOST))  # the zero and loc_kp = 12 go to flash
    write(m, "loc_kp", 7.0)
    unit.plant.angle_rad[0] += 6 * math.pi + 0.25  # three turns and a bit
    unit.advance(0.002)
    assert read(m, "mechPos") == pytest.approx(6 * math.pi + 0.25, abs=1e-4)
    unit.power_cycle()
    assert m.mode is p.MotorMode.RESET
    assert read(m, "loc_kp") == 12.0
    assert read(m, "mechPos") == pytest.approx(0.25, abs=1e-4)  # within one turn of the zero


def test_after_a_power_cycle_the_driver_is_whole_turns_off_the_shaft() -> None:
    """The runtime's calibration (θ0 each session) is what makes wire lengths absolute."""
    from runtime.motors.config import MotorUnitConfig, example_params
    from runtime.motors.driver import MotorUnitDriver

    angles = [41.0, -20.0, 3.0, 100.0]

    def factory(motor_ids, rng):
        from dwd_sim.simple_load import SimpleLoad

        return SimpleLoad(SimpleLoadParams(wire_stiffness_nm_rad=0.0), np.array(angles))

    config = MotorUnitConfig.from_params(example_params())
    with SimBus("power-up", plant_factory=factory) as bus, MotorUnitDriver(bus, config) as driver:
        result = driver.tick_torques([0.0] * 4)
        for fb, angle in zip(result.feedback, angles, strict=True):
            assert abs(fb.position_rad) < math.pi + 0.01  # what the motor knows: one turn
            off = (angle - fb.position_rad) / (2 * math.pi)
            assert off == pytest.approx(round(off), abs=1e-3)  # ... whole turns from the truth
        assert any(round((a - f.position_rad) / (2 * math.pi)) for a, f in
                   zip(angles, result.feedback, strict=True))


def test_the_velocity_noise_comes_from_the_plants_sim_config(generated) -> None:
    with can.Bus(interface="dwd-sim-inproc", channel="noise", plant="mujoco",
                 generated=str(generated), sim_config={"motor": {"velocity_noise_rad_s": 0.0}},
                 ignore_config=True) as bus:
        assert all(m.velocity_noise_rad_s == 0.0 for m in bus.unit.motors.values())
    with can.Bus(interface="dwd-sim-inproc", channel="noise2", plant="mujoco",
                 generated=str(generated), velocity_noise_rad_s=0.01, ignore_config=True) as bus:
        assert all(m.velocity_noise_rad_s == 0.01 for m in bus.unit.motors.values())


def test_the_law_runs_at_the_plants_rate_whatever_the_tick() -> None:
    """Kd·dt/J = 4 at a 20 ms tick: a law held per tick diverges; the motor's own loop does not."""
    speeds = []
    for tick in (0.02, 0.001):
        unit = _unit_at([0.0], tick_s=tick)
        unit.receive(p.enable(1, HOST))
        for _ in range(round(1.0 / tick)):
            unit.receive(p.operation_control(1, RS00, velocity_rad_s=2.0, kd=4.0))
        speeds.append(unit.motors[1].velocity_rad_s)
    assert speeds[0] == pytest.approx(speeds[1], rel=1e-3)
    assert speeds[0] == pytest.approx((4.0 * 2.0 - 0.05) / (4.0 + 0.01), rel=0.02)
