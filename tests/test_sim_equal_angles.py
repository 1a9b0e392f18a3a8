"""The simulator's switch for the continuum arm's equal-angle assumption (model-error study)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.plant_helpers import make, run

pytest.importorskip("mujoco")


def _spread_under_a_pull(generated, enforce):
    """Per master, max − min over the joints of one master after a sideways pull."""
    from dwd_sim.sim_config import SimConfig

    plant = make(generated, SimConfig.load({"joints": {"enforce_assumed": enforce}}),
                 arm="continuum_arm")
    plant.engage_all()
    run(plant, [30, 30, 30, 30], 1.0)
    run(plant, [80, 20, 30, 30], 1.5)
    t = plant.truth().module("continuum_arm")
    joints = np.array(t.joint_as_master)
    master_of = np.array(t.names.joint_master)
    per = np.stack([joints[master_of == m] for m in range(len(t.q_master))], axis=1)
    return per.max(axis=0) - per.min(axis=0), np.asarray(t.q_master)


def test_enforced_units_bend_alike_and_free_ones_do_not(generated):
    free, q_free = _spread_under_a_pull(generated, [])
    tied, q_tied = _spread_under_a_pull(generated, ["continuum_arm"])
    bent = int(np.argmax(np.abs(q_free)))
    assert abs(q_free[bent]) > 0.05  # the pull bends the arm
    assert free[bent] > 0.005  # free units share the bend unequally
    assert tied[bent] < 0.2 * free[bent], (free, tied)
    assert np.allclose(q_tied, q_free, atol=0.03)  # the same pull, about the same bend


def test_a_bad_enforce_list_is_refused_with_its_key():
    from dwd_sim.sim_config import SimConfig
    from runtime.core.errors import ConfigError

    with pytest.raises(ConfigError, match=r"joints\.enforce_assumed must be a list"):
        SimConfig.load({"joints": {"enforce_assumed": "continuum_arm"}})
