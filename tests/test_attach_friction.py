"""ATTACH on a robot with more friction than the paper's: the feel speed pays it back.

A first-order motor under the ATTACH law (Kd about the set speed, Coulomb
friction τ_f): free, it turns at v_cmd − τ_f/Kd; engaged, it stalls. At twice
the paper's friction the unboosted free speed sits just above the stall
threshold, where velocity noise called features engaged that had not caught.
"""

from __future__ import annotations

import numpy as np
import pytest

from runtime.robot.engagement import Attaching, AttachSettings

TICK_S = 0.002


def _spin(friction_nm: float, engage_at_s: float | None, seconds: float) -> tuple[Attaching,
                                                                                 list[float]]:
    settings = AttachSettings()
    sign = np.array([1.0, -1.0])
    a = Attaching(("m1", "m2"), sign, 0.016, np.array([5.0, 5.0]), 0.0, settings)
    speeds = []
    for k in range(round(seconds / TICK_S)):
        t = k * TICK_S
        omega = np.zeros(2)
        for i in range(2):
            if engage_at_s is not None and t >= engage_at_s:
                continue  # engaged: the taut wire stalls the motor
            v_cmd = a.command(i).velocity_rad_s
            free = max(abs(v_cmd) - friction_nm / settings.kd_nm_s_rad, 0.0)
            omega[i] = np.sign(v_cmd) * free
        speeds.append(abs(float(omega[0])))
        a.update(t, omega)
    return a, speeds


@pytest.mark.parametrize("friction_nm", [0.03, 0.065, 0.075])  # the paper's, 2.2×, 2.5×
def test_a_free_motor_is_not_taken_for_engaged_and_feels_at_the_set_speed(friction_nm):
    a, speeds = _spin(friction_nm, None, 5.0)
    assert not any(t is not None for t in a.engaged_at)
    assert np.mean(speeds[-100:]) == pytest.approx(AttachSettings().speed_rad_s, rel=0.05)


@pytest.mark.parametrize("friction_nm", [0.0, 0.03, 0.065])
def test_a_stall_is_still_an_engagement(friction_nm):
    a, _ = _spin(friction_nm, 1.0, 1.5)
    assert a.all_engaged
    s = AttachSettings()
    assert all(1.0 + s.stall_s <= t <= 1.0 + s.stall_s + 2 * TICK_S for t in a.engaged_at)
