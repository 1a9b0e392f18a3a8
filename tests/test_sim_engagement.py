"""Convex-concave features: free until they catch, engagement times, a band closed in place."""

from __future__ import annotations

import numpy as np
import pytest

from dwd_sim.engagement import Feature
from dwd_sim.sim_config import SimConfig
from tests.plant_helpers import SIGN, TICK, make, path, run


@pytest.fixture(scope="module")
def cfg() -> SimConfig:
    return SimConfig.load(None, "none")


def test_motors_turn_freely_until_the_features_engage(generated, cfg):
    plant = make(generated, cfg, seed=3)
    before = plant.truth()
    angle_to_go = {name: f.angle_to_alignment(f.origin_rad)[0]
                   for name, f in plant.couplings.features.items()}
    run(plant, [20, 20, 20, 0], 0.05)  # torque before ATTACH: the rotors spin, nothing else
    after = plant.truth()
    assert np.abs(after.motor_velocity_rad_s[:3]).min() > 0.5
    assert all(path(after, s) == 0.0 for s in ("s0", "s1", "s2"))
    assert np.abs(after.path_wound_m[:3] - before.path_wound_m[:3]).max() < 1e-6
    assert not after.path_engaged.any()

    # ATTACH one motor at a time (an engaged motor keeps winding and drags the other wires):
    # each catches once it has turned through its own random angle to alignment
    steady = (0.2 * 2.0 - cfg.motor.coulomb_nm) / (0.2 + cfg.motor.viscous_nm_s_rad)
    for index, name in reversed(list(enumerate(("engage_s0", "engage_s1", "engage_s2",
                                                "engage_s3")))):
        plant = make(generated, cfg, seed=3)  # same seed: the same alignments
        start = plant.truth().motor_angle_rad[index]
        mask = np.eye(4)[index]
        for _ in range(4000):
            _, velocity = plant.motor_state()
            plant.apply_torques(mask * 0.2 * (SIGN * 2.0 - velocity))
            plant.advance(TICK)
            if plant.couplings.engaged(name):
                break
        feature = plant.couplings.features[name]
        assert feature.caught_at_s == pytest.approx(angle_to_go[name] / steady, abs=0.02)
        turned = SIGN[index] * (plant.truth().motor_angle_rad[index] - start)
        assert turned == pytest.approx(angle_to_go[name], abs=0.02)
        assert plant.truth().path_engaged.sum() == 1
    run(plant, [20, 20, 20, 0], 0.2)  # only s0 engaged: only m1 tensions its wire
    truth = plant.truth()
    assert path(truth, "s0") > 5.0  # of the 20 N: the friction of a pulley dragging the arm
    # the arm drags the other wires out of their free pulleys: only their friction holds them
    held = cfg.wdu.friction_n + cfg.wdu.friction_per_tension * 5 + 1
    assert max(path(truth, "s1"), path(truth, "s2")) < held
    assert np.abs(truth.motor_velocity_rad_s[1:3]).min() > 10.0  # spinning free


def test_engagement_time_defaults_match_the_paper(cfg):
    """At ATTACH speed 0.5 rad/s: ~10 s for the four motor-arm paths, ~1 s for the arm-ee one."""
    rng = np.random.default_rng(0)
    four, one = [], []
    for _ in range(4000):
        paths = [Feature.draw("m", cfg.motor_arm.lobes, 3.0, 0.0, rng) for _ in range(4)]
        four.append(max(f.angle_to_alignment(0.0)[0] for f in paths) / 0.5)
        ee = Feature.draw("e", cfg.arm_ee.lobes, 3.0, 0.0, rng)
        one.append(ee.angle_to_alignment(0.0)[0] / 0.5)
    assert 8.0 < np.mean(four) < 12.0
    assert 0.7 < np.mean(one) < 1.4


def test_a_feature_turned_too_fast_rides_over():
    f = Feature.draw("x", 6, capture_speed_rad_s=1.0, relative_rad=0.0,
                     rng=np.random.default_rng(1))
    ahead, _ = f.angle_to_alignment(0.0)
    assert not f.update(ahead + 1e-3, 5.0, 0.1)  # crossed at 5 rad/s: no catch
    assert not f.engaged
    assert f.update(ahead + f.period_rad + 2e-3, 0.5, 0.2)  # next alignment, slowly: caught
    assert f.engaged and f.caught_at_s == 0.2


def test_a_feature_engaged_between_update_periods_closes_where_it_is(generated, cfg):
    """The band is linearised at the state it engages in: no jump, whatever the instant."""
    plant = make(generated, cfg)
    run(plant, [0, 0, 0, 0], 0.001)  # one tick: mid-way through a 2 ms update period
    before = plant.truth().motor_angle_rad.copy()
    plant.engage_all()
    run(plant, [0, 0, 0, 0], 0.001)
    m, d = plant.model, plant.data
    for name in plant.layout.couplings:
        t = m.tendon(name).id
        lo, hi = m.tendon_range[t]
        assert lo - 1e-6 <= d.ten_length[t] <= hi + 1e-6, name
    np.testing.assert_allclose(plant.truth().motor_angle_rad, before, atol=1e-3)
