"""A lock-step session recorded through the runtime: every signal, what it means, the context.

Read back with rerun's own reader (tests/rrd_read.py), not with anything the
recorder wrote itself.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from dwd_lab.fault_suite import fault_sim_config  # quick ATTACH: not this file's subject
from runtime.operator.commands import execute
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, END_EFFECTORS, GENERATED
from tests.rrd_read import (
    blueprint_views,
    read_components,
    read_properties,
    read_rows,
    read_series,
    values_at,
    view_contents,
)

pytestmark = pytest.mark.usefixtures("generated")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """An arm and an end-effector attached, calibrated, moved; then the end-effector detached
    (on features that engage quickly: the recording, not ATTACH, is what is tested).

    Every tick recorded (record_hz = the rate), so values can be checked tick by tick."""
    path = tmp_path_factory.mktemp("rec") / "session.rrd"
    arm, ee = ARMS[0], END_EFFECTORS[0]
    times: dict[str, float] = {}
    with open_session(RunOptions(bus="sim", generated=GENERATED, record=path, seed=5,
                                 record_hz=500.0, sim_config=fault_sim_config()), []) as s:
        execute(s, "phase attach: both")
        for name in (arm, ee):
            for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}"):
                execute(s, line)
            times[f"{name} calibrating"] = s.loop.t_s
            for line in (f"wait settled {name} 15", f"control {name}"):
                execute(s, line)
            times[f"{name} control"] = s.loop.t_s
        execute(s, "phase track: one target")
        execute(s, "target random")
        execute(s, f"wait settled {arm} 10")
        times["detach"] = s.loop.t_s
        execute(s, f"detach {ee}")
        s.advance(0.2)
        masters = {m.name: m.body.master_names for m in s.robot.modules}
        masters[ee] = ()
        ticks = s.loop.ticks + 1  # and the zero-torque tick of closing the session
        config = s.world.config()
    return path, arm, ee, masters, ticks, times, config


def test_every_signal_covers_the_session(recorded):
    path, arm, _, masters, ticks, *_ = recorded
    series = read_series(path)
    assert len(series["/loop/tick_us"][0]) == ticks  # it changes every tick
    for motor in ("m1", "m2", "m3", "m4"):
        for field in ("torque_cmd", "torque_meas", "angle", "velocity", "temperature"):
            assert f"/motors/{motor}/{field}" in series
    for q in masters[arm]:
        for field in ("q_ref", "q_hat", "q_true", "qhat_minus_q", "qref_minus_qhat"):
            assert f"/{arm}/joints/{q}/{field}" in series
    wires = [k for k in series if k.startswith(f"/{arm}/wires/") and k.endswith("/f_ref")]
    assert wires and all(w.replace("f_ref", f) in series for w in wires
                         for f in ("f_meas", "dl_meas", "H_qhat", "residual"))
    rows = read_rows(path)
    assert rows[f"/world/{arm}/estimate"] > 10 and rows[f"/world/{arm}/truth"] > 10
    assert rows[f"/{arm}/state"] >= 4 and rows["/log"] >= 10 and rows["/phases"] == 2


def test_the_truth_is_recorded_beside_the_estimate_and_their_error(recorded):
    path, arm, _, masters, *_ = recorded
    s = read_series(path)
    q = masters[arm][0]
    j = f"/{arm}/joints/{q}"
    t = s[f"{j}/q_hat"][0]
    est, true = values_at(s[f"{j}/q_hat"], t), values_at(s[f"{j}/q_true"], t)
    both = np.isfinite(est) & np.isfinite(true)
    assert both.sum() > 100
    assert np.sqrt(np.mean((est - true)[both] ** 2)) < 0.05  # the estimate follows the truth
    np.testing.assert_allclose(values_at(s[f"{j}/qhat_minus_q"], t)[both],
                               (est - true)[both], atol=1e-12)


def test_values_are_nan_where_they_mean_nothing(recorded):
    path, arm, _, masters, _, times, _ = recorded
    s = read_series(path)
    j = f"/{arm}/joints/{masters[arm][0]}"
    ref = s[f"{j}/q_ref"]
    before = ref[0] < times[f"{arm} control"] - 1e-6
    assert before.any() and np.isnan(ref[1][before]).all()  # no q_ref before CONTROL
    after = (ref[0] > times[f"{arm} control"] + 0.01) & (ref[0] < times["detach"])
    assert after.any() and np.isfinite(ref[1][after]).all()
    assert np.isnan(ref[1][-1])  # the session's close sent it FREE
    track = values_at(s[f"{j}/qref_minus_qhat"], ref[0][before])
    assert np.isnan(track).all()
    dl = next(v for k, v in s.items() if k.startswith(f"/{arm}/wires/") and
              k.endswith("/dl_meas"))
    early = dl[0] < times[f"{arm} calibrating"]
    assert early.any() and np.isnan(dl[1][early]).all()  # l0 not set yet
    assert np.isfinite(dl[1][dl[0] > times[f"{arm} control"]]).all()


def test_the_3d_truth_is_drawn_in_every_state_and_a_detached_module_cleared(recorded):
    path, arm, ee, _, _, times, _ = recorded
    truth = read_components(path, f"/world/{arm}/truth", "LineStrips3D:strips")
    assert min(t for t, _ in truth if t is not None) < times[f"{arm} calibrating"]  # ATTACH
    drawn = sorted(t for t, _ in truth if t is not None)
    gaps = np.diff(drawn)
    assert gaps.min() >= 1 / 30 - 1e-9 and gaps.max() < 0.05  # ≤ 30 Hz, and never stops
    cleared = read_components(path, f"/world/{ee}/truth", "Clear:is_recursive")
    assert [(t >= times["detach"], v) for t, v in cleared] == [(True, [False])]
    estimate = read_components(path, f"/world/{ee}/estimate", "Clear:is_recursive")
    assert estimate and all(t >= times["detach"] for t, _ in estimate[-1:])
    ee_drawn = [t for t, _ in read_components(path, f"/world/{ee}/truth",
                                              "LineStrips3D:strips") if t is not None]
    assert ee_drawn and max(ee_drawn) <= min(t for t, _ in cleared)
    states = [v for _, v in read_components(path, f"/{ee}/state", "StateChange:state")]
    assert states[-1] == ["DETACHED"]


def test_the_recording_says_how_it_was_made(recorded):
    path, arm, ee, *_, config = recorded
    props = read_properties(path)
    dwd = props["dwd"]
    assert dwd["seed"] == 5 and dwd["rate_hz"] == 500.0 and dwd["bus"] == "sim"
    assert dwd["record_every_ticks"] == 1 and dwd["dwd_version"] == "0.1.0"
    assert dwd["git_describe"] and not dwd["git_describe"].startswith("unknown")
    sim = props["sim"]
    assert json.loads(sim["config_json"]) == json.loads(json.dumps(config, default=str))
    assert sim["config_sha256"] == hashlib.sha256(sim["config_json"].encode()).hexdigest()
    libs = props["libraries"]
    for name in (arm, ee):
        manifest = json.loads((GENERATED / name / "manifest.json").read_text())
        assert libs[f"{name}_library_sha256"] == manifest["library_sha256"]
        lib = GENERATED / name / manifest["library"]
        assert hashlib.sha256(lib.read_bytes()).hexdigest() == manifest["library_sha256"]
    phases = [v for _, v in read_components(path, "/phases", "StateChange:state")]
    assert phases == [["attach: both"], ["track: one target"]]


def test_the_blueprint_has_a_tab_for_every_module_attached(recorded):
    path, arm, ee, masters, *_ = recorded
    views = blueprint_views(path)
    origins = {origin for _, _, origin in views}
    assert f"/{arm}/joints/{masters[arm][0]}" in origins
    assert any(o.startswith(f"/{ee}/") for o in origins)  # kept after its detach
    assert {"/log", "/world"} <= origins
    timeline = view_contents(path, "phases and states")
    assert {"/phases", f"/{arm}/state", f"/{ee}/state"} <= set(timeline), timeline


def test_the_file_holds_the_sessions_last_blueprint_only(recorded):
    """Each blueprint is a store the viewer loads whole (one as modules came made half a
    demo's file), and the viewer shows the one that comes last: one, the session's last."""
    from rerun.chunk import RrdReader

    from runtime.recording import paths

    path, *_ = recorded
    assert len(list(RrdReader(path).blueprints())) == 1
    assert not paths.first_blueprint_file(path).exists()
