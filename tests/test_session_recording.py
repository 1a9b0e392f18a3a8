"""A lock-step session recorded through the runtime: every entity, one row per tick, the blueprint.

Read back with rerun's own reader (tests/rrd_read.py), not with anything the
recorder wrote itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from runtime.operator.commands import execute
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, END_EFFECTORS, GENERATED
from tests.rrd_read import blueprint_views, read_rows, read_scalars

pytestmark = pytest.mark.usefixtures("generated")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """An arm and an end-effector attached, calibrated, moved; then the end-effector detached."""
    path = tmp_path_factory.mktemp("rec") / "session.rrd"
    arm, ee = ARMS[0], END_EFFECTORS[0]
    with open_session(RunOptions(bus="sim", generated=GENERATED, record=path), []) as s:
        for name in (arm, ee):
            for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}",
                         f"wait settled {name} 15", f"control {name}"):
                execute(s, line)
        execute(s, "target random")
        execute(s, f"wait settled {arm} 10")
        execute(s, f"detach {ee}")
        s.advance(0.2)
        masters = {arm: s.robot.get(arm).body.master_names}
        ticks = s.loop.ticks + 1  # and the zero-torque tick of closing the session
    return path, arm, ee, masters, ticks


def test_every_entity_has_a_row_per_tick(recorded):
    path, arm, ee, masters, ticks = recorded
    rows = read_rows(path)
    assert rows["/loop/tick_us"] == ticks
    for motor in ("m1", "m2", "m3", "m4"):
        for field in ("torque_cmd", "torque_meas", "angle", "velocity", "temperature"):
            assert rows[f"/motors/{motor}/{field}"] == ticks
    arm_rows = rows[f"/{arm}/joints/{masters[arm][0]}/q_ref"]
    assert 0 < arm_rows <= ticks
    for q in masters[arm]:
        for field in ("q_ref", "q_hat", "q_true"):
            assert rows[f"/{arm}/joints/{q}/{field}"] == arm_rows
    for field in ("residual", "iterations", "converged"):
        assert rows[f"/{arm}/estimator/{field}"] == arm_rows
    wires = [k for k in rows if k.startswith(f"/{arm}/wires/") and k.endswith("/f_ref")]
    assert wires and all(rows[w.replace("f_ref", f)] == arm_rows for w in wires
                         for f in ("f_meas", "dl_meas", "H_qhat"))
    ee_rows = [v for k, v in rows.items() if k.startswith(f"/{ee}/joints/")]
    assert ee_rows and max(ee_rows) < arm_rows  # its blocks were retired at detach
    assert rows[f"/world/{arm}/estimate"] > 10 and rows[f"/world/{arm}/truth"] > 10
    assert rows[f"/{arm}/state"] >= 4 and rows["/log"] >= 10


def test_the_truth_is_recorded_beside_the_estimate(recorded):
    path, arm, _, masters, _ = recorded
    q = masters[arm][0]
    true = read_scalars(path, f"/{arm}/joints/{q}/q_true")
    est = read_scalars(path, f"/{arm}/joints/{q}/q_hat")
    both = [t for t in est if t in true and np.isfinite(est[t])]
    assert len(both) > 100
    err = np.array([est[t] - true[t] for t in both])
    assert np.sqrt(np.mean(err ** 2)) < 0.05  # the estimate follows the truth


def test_the_blueprint_has_a_tab_for_every_module_attached(recorded):
    path, arm, ee, masters, _ = recorded
    views = blueprint_views(path)
    origins = {origin for _, _, origin in views}
    assert f"/{arm}/joints/{masters[arm][0]}" in origins
    assert any(o.startswith(f"/{ee}/") for o in origins)  # kept after its detach
    assert {"/log", "/world"} <= origins
