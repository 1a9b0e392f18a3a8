"""`dwd bench tracking`: its figures from known samples, its input checks, a short real run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dwd_lab.tracking import TrackingLog, grid_targets
from tests.conftest import BODY_MODULES, GENERATED, ROOT


def test_the_grid_is_the_papers_and_visits_neighbours():
    lo, hi = np.array([-np.pi / 4, -0.6]), np.array([np.pi / 4, np.pi / 4])
    g = grid_targets(lo, hi, 15)
    assert g.shape == (225, 2)
    step = (hi - lo) / 15
    for k in range(2):
        assert np.allclose(np.unique(g[:, k]), lo[k] + step[k] * (np.arange(15) + 0.5))
    jumps = np.abs(np.diff(g, axis=0)) / step
    assert np.all(np.isclose(jumps.sum(axis=1), 1.0))  # one division on one joint at a time


def test_figures_from_known_samples():
    """A target reached along 0.5 s, overshooting by 0.02 rad and settling back: each figure
    as computed by hand; an estimate off by a constant gives that constant as RMSE."""
    log = TrackingLog(1, band_rad=0.01)
    log.new_target(np.array([0.0]), np.array([1.0]), 0.0, 0.5)
    t = np.arange(0, 1.5, 0.01)
    q = np.where(t < 0.5, 2 * t, 1.0 + 0.02 * np.exp(-(t - 0.5) / 0.1))
    for tk, qk in zip(t, q, strict=True):
        ref = min(2 * tk, 1.0)
        log.sample(float(tk), np.array([ref]), np.array([qk + 0.003]), np.array([qk]))
    rmse = log.rmse()
    assert rmse["q_vs_qhat"] == pytest.approx(0.003, abs=1e-6)
    want = np.sqrt(np.mean((np.minimum(2 * t, 1.0) - q) ** 2))
    assert rmse["qref_vs_q"] == pytest.approx(want, abs=1e-4)
    f = log.per_target()
    assert f["overshoot"]["rad"]["max"] == pytest.approx(0.02, abs=1e-4)
    hold = t[t >= 0.5]
    tail = q[t >= 0.5][int(len(hold) * 0.8):]
    assert f["settled"]["error_rad"]["mean"] == pytest.approx(np.mean(tail - 1.0), abs=1e-4)
    # within 0.01 of the goal once 0.02·exp(−τ/0.1) < 0.01: τ = 0.1·ln 2 ≈ 0.069 s
    assert f["settled"]["time_s"]["max"] == pytest.approx(0.07, abs=0.011)
    assert f["settled"]["never"] == 0


def test_a_target_that_never_gets_into_the_band_is_counted():
    log = TrackingLog(1, band_rad=0.01)
    log.new_target(np.array([0.0]), np.array([1.0]), 0.0, 0.1)
    for tk in np.arange(0, 0.6, 0.01):
        log.sample(float(tk), np.array([1.0]), np.array([0.9]), np.array([0.9]))
    f = log.per_target()
    assert f["settled"]["never"] == 1 and f["settled"]["time_s"]["max"] is None
    assert f["settled"]["error_rad"]["mean"] == pytest.approx(0.1)


def test_the_papers_measure_from_known_samples():
    """Two targets held off their goals by known amounts: the target-vs-q and target-vs-q̂
    RMSE over the targets at the end of each hold and over the hold, by hand."""
    log = TrackingLog(1)
    holds = [(1.0, 0.95, 0.97), (0.5, 0.53, 0.52)]  # goal, q in the hold, q̂ in the hold
    t = 0.0
    for goal, q, qh in holds:
        log.new_target(np.array([0.0]), np.array([goal]), t, 0.2)
        for k in range(40):  # 0.2 s moving (q far off, not counted), then 0.2 s held
            moving = k < 20
            log.sample(t, np.array([goal]), np.array([0.0 if moving else qh]),
                       np.array([0.0 if moving else q]))
            t += 0.01
    pm = log.paper_measure()
    e_q = np.array([q - g for g, q, _ in holds])
    e_qh = np.array([qh - g for g, _, qh in holds])
    for key in ("after_hold", "over_hold"):
        assert pm[key]["target_vs_q"] == pytest.approx(np.sqrt(np.mean(e_q ** 2)), abs=1e-4)
        assert pm[key]["target_vs_qhat"] == pytest.approx(np.sqrt(np.mean(e_qh ** 2)), abs=1e-4)
        assert pm[key]["q_vs_qhat"] == pytest.approx(np.sqrt(np.mean((e_q - e_qh) ** 2)),
                                                     abs=1e-4)
    assert pm["over_hold"]["target_vs_q_max"] == pytest.approx(0.05, abs=1e-4)


@pytest.mark.parametrize(("args", "words"), [
    (["--rates", "50,fast"], "--rates"),
    (["--as-built", "0-x"], "--as-built"),
    (["--rates", "5000"], "rates must be"),
    (["--hold", "0"], "--hold must be"),
    (["--sim-config", "no_such_file.yaml"], "no such file"),
    (["--study", "model-errors", "--rates", "50,100"], "--study sets"),
    (["--estimator", "magic"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(args, words, capsys):
    from dwd_lab.bench_tracking import main

    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dwd bench tracking: ") and words in err[0], err


def test_every_study_sim_config_loads_and_switches_something_off():
    from dwd_lab.tracking_study import MODEL_ERRORS, STUDY_DIR, study_jobs
    from dwd_sim.sim_config import SimConfig

    default = SimConfig.load()
    files = [v.sim_config for v in MODEL_ERRORS if v.sim_config]
    assert sorted(files) == sorted(p.name for p in (ROOT / STUDY_DIR).glob("*.yaml"))
    for name in files:
        assert SimConfig.load(ROOT / STUDY_DIR / name) != default, name
    jobs = study_jobs({"random": 5, "rate": 500.0}, ROOT / STUDY_DIR)
    assert {job["arm"] for _, job in jobs} == {"rigid_arm", "continuum_arm"}


def test_the_estimator_variants(compiled):
    from dwd_lab.tracking_run import GROWTH_M_PER_RAD, estimator_model
    from runtime.core.errors import ConfigError

    body = compiled["rigid_arm"].body
    assert estimator_model(body, "declared") is None
    assert estimator_model(body, "stiff") == {"axial_stiffness_n": None, "extra_length_m": 0.0,
                                              "radius_growth_m_per_rad": 0.0}
    both = estimator_model(body, "stretch+growth")
    assert both["axial_stiffness_n"] == body.control.wire_stretch.axial_stiffness_n
    assert both["radius_growth_m_per_rad"] == pytest.approx(1.59e-5, rel=0.01)
    assert both["radius_growth_m_per_rad"] == GROWTH_M_PER_RAD
    stiff = [n for n in BODY_MODULES if compiled[n].body.control.wire_stretch is None]
    for name in stiff:  # nothing to model: refused, not silently stiff
        with pytest.raises(ConfigError, match="declares no wire_stretch"):
            estimator_model(compiled[name].body, "stretch")


def test_a_short_run_gives_the_issues_json(capsys, generated):
    """4 grid targets and 2 continuum targets at 100 Hz, one process: the schema, the paper's
    table beside it, and tracking inside the paper's figures on the as-built robot 0."""
    from dwd_lab.bench_tracking import main

    assert main(["--json", "--rate", "100", "--steps", "2", "--continuum", "2", "--hold",
                 "0.4", "--jobs", "1", "--as-built", "0", "--generated", str(GENERATED)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rate_hz"] == 100 and doc["targets"] == 4
    assert set(doc["rmse"]) == {"q_vs_qhat", "qref_vs_qhat", "qref_vs_q"}
    assert doc["paper"] == {"q_vs_qhat": 0.087, "qref_vs_qhat": 0.145, "qref_vs_q": 0.177}
    for key in ("settled", "overshoot", "order", "move", "hold_s"):
        assert key in doc
    # robot 0 as built: within the paper's figures, not a matched model's
    assert doc["as_built"] == 0
    assert all(0 < v < doc["paper"][k] for k, v in doc["rmse"].items()), doc["rmse"]
    pm = doc["paper_measure"]
    assert set(pm) == {"after_hold", "over_hold"}
    assert 0 < pm["after_hold"]["target_vs_q"] < doc["paper"]["qref_vs_q"]
    assert 0 <= doc["residual_mm"]["median"] <= doc["residual_mm"]["max"] < 5.0
    assert doc["settled"]["error_rad"]["mean"] < 0.1
    c = doc["continuum"]
    assert c["module"] == "continuum_arm" and c["targets"] == 2
    assert 0 < c["rmse"]["q_vs_qhat"] < 0.05 and 0 < c["rmse"]["qref_vs_q"] < 0.1
    # against its units' truth: each unit's error to q̂ is its master's plus how unequal the
    # units are (the cross term sums to zero over a master's units), so never below the latter
    u = c["units"]
    assert 0 < u["units_vs_equal_angle"] <= u["units_vs_qhat"] + 1e-4, u


def test_a_failed_study_variant_is_a_row_and_exit_1(monkeypatch, capsys):
    """A variant whose run fails (the module freed) says so in its row and on stderr; the
    other variants' figures are still printed and the study exits 1."""
    from dwd_lab import bench_tracking, tracking_run
    from runtime.core.errors import DwdError

    def fake_run(job):
        if job["sim_config"] is not None and "no_backlash" in str(job["sim_config"]):
            raise DwdError("wait settled rigid_arm: not settled after 15 s (state FREE)")
        rmse = {"q_vs_qhat": 0.001, "qref_vs_qhat": 0.002, "qref_vs_q": 0.003}
        return {"module": job["arm"], "rate_hz": job["rate"], "wall_s": 0.0, "rmse": rmse,
                "settled": {"error_rad": {"mean": 0.001}}, "overshoot": {"rad": {"mean": 0.0}}}

    monkeypatch.setattr(tracking_run, "run_job", fake_run)
    assert bench_tracking.main(["--study", "model-errors", "--jobs", "1",
                                "--generated", str(GENERATED)]) == 1
    out, err = capsys.readouterr()
    rows = {line.split("  ")[0]: line for line in out.splitlines()}
    assert "FAILED" in rows["no backlash"] and "FAILED" not in rows["default realism"]
    assert "0.0030" in rows["default realism"]
    assert "no backlash, rigid_arm: wait settled rigid_arm: not settled" in err


def test_a_failed_rate_job_is_a_row_and_the_finished_ones_are_printed(monkeypatch, capsys):
    """A rate study whose continuum job fails: the rigid arm's figures at every rate are still
    printed (and in the JSON), the failure is a row that says why, and the bench exits 1."""
    from dwd_lab import bench_tracking, tracking_run
    from runtime.core.errors import DwdError

    def fake_run(job):
        if job["arm"] != tracking_run.RIGID:
            raise DwdError("wait settled continuum_arm: not settled after 12 s (state FREE)")
        rmse = {"q_vs_qhat": 0.001, "qref_vs_qhat": 0.002, "qref_vs_q": 0.003}
        return {"module": job["arm"], "rate_hz": job["rate"], "wall_s": 0.0, "rmse": rmse,
                "targets": 4, "order": "grid", "hold_s": 1.0, "sim_s": 1.0,
                "bandwidth_hz": [4.0], "motor_kd_nm_s_rad": 0.4, "error": True}

    monkeypatch.setattr(tracking_run, "run_job", fake_run)
    argv = ["--rates", "50,500", "--continuum", "1", "--jobs", "1", "--json",
            "--generated", str(GENERATED)]
    assert bench_tracking.main(argv) == 1
    out, err = capsys.readouterr()
    runs = json.loads(out)["runs"]
    assert [r["rate_hz"] for r in runs] == [50.0, 500.0]
    assert all(r["rmse"]["qref_vs_q"] == 0.003 for r in runs)
    assert all("not settled" in r["continuum"]["failed"] for r in runs)
    assert "continuum_arm: wait settled continuum_arm: not settled" in err


def test_a_sweep_with_and_without_identification_is_a_job_each_and_a_plot(monkeypatch, capsys,
                                                                          tmp_path):
    """`--as-built 0,1 --identify both`: every robot with and without identification (the
    continuum arm once per robot: identification refuses it), one row each, and the plot of
    the error per robot."""
    from dwd_lab import bench_tracking, tracking_run

    jobs = []

    def fake_run(job):
        jobs.append(job)
        err = 0.004 if job["identify"] else 0.04
        pm = {"target_vs_q": err, "q_vs_qhat": err / 2}
        return {"module": job["arm"], "rate_hz": job["rate"], "wall_s": 0.0, "targets": 4,
                "as_built": job["as_built"], "identify": job["identify"],
                "rmse": {"q_vs_qhat": err, "qref_vs_qhat": err, "qref_vs_q": err},
                "paper_measure": {"after_hold": pm, "over_hold": pm}}

    monkeypatch.setattr(tracking_run, "run_job", fake_run)
    argv = ["--as-built", "0,1", "--identify", "both", "--continuum", "1", "--jobs", "1",
            "--json", "--plot", str(tmp_path), "--generated", str(GENERATED)]
    assert bench_tracking.main(argv) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [(r["as_built"], r["identify"]) for r in runs] == [(0, False), (0, True),
                                                             (1, False), (1, True)]
    assert [("continuum" in r) for r in runs] == [True, False, True, False]
    assert sorted((j["arm"], j["as_built"], j["identify"]) for j in jobs) == sorted(
        [("rigid_arm", s, i) for s in (0, 1) for i in (False, True)]
        + [("continuum_arm", s, False) for s in (0, 1)])
    assert (tmp_path / "tracking_per_robot.png").stat().st_size > 10_000
