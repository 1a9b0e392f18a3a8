"""The recorder: what the loop records is in the .rrd, row for row, whatever ends the session."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from runtime.core.errors import ConfigError
from runtime.recording import Recorder, paths, timestamped_path
from runtime.recording.bench import bench_recorder, bench_writer_apis
from tests.conftest import ROOT
from tests.recording_session import record_session
from tests.rrd_read import (
    EXPECTED_VIEWS,
    blueprint_views,
    read_components,
    read_rows,
    read_scalars,
    read_series,
    values_at,
)
from tests.test_runtime_boundary import FORBIDDEN

pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a killed writer


def wait_dead(pid: int) -> None:
    """Until the killed child has exited, every thread of it (its pipes are closed then).

    `waitid(WNOWAIT)` leaves it to be reaped by its Popen; no time limit is assumed.
    """
    os.waitid(os.P_PID, pid, os.WEXITED | os.WNOWAIT)


@pytest.fixture(scope="module")
def session(generated, tmp_path_factory):
    return record_session(tmp_path_factory.mktemp("rec") / "session.rrd", generated, 2.0)


def test_every_column_covers_every_tick(session):
    """Each column's kept rows run from the first tick to the last (a run of equal values
    keeps its ends); the per-plot series and the low-rate entities are there."""
    series = read_series(session.path)
    missing = [p for p in session.scalar_paths if p not in series]
    assert missing == []
    last = (session.ticks - 1) / 500
    for p in session.scalar_paths:
        t, _ = series[p]
        assert t[0] == 0.0 and t[-1] == pytest.approx(last, abs=1e-9), p
        assert len(t) <= session.ticks and len(set(t.tolist())) == len(t), p
    expected = {*(f"{paths.joint('rigid_arm', q)}/{f}" for q in ("shoulder", "elbow")
                  for f in (*paths.JOINT_FIELDS, *paths.ERROR_FIELDS)),
                *(f"{paths.wire('parallel_gripper', 'w_close')}/{f}" for f in paths.WIRE_FIELDS),
                *(f"{paths.motor(m)}/{f}" for m in session.motors for f in paths.MOTOR_FIELDS),
                "/rigid_arm/estimator/residual", "/rigid_arm/qp/qp_ok", "/loop/tick_us",
                "/parallel_gripper/joints/close/units/jaw_left_j0"}
    assert expected <= set(session.scalar_paths)
    rows = read_rows(session.path)
    assert rows[paths.LOG] >= 5 and rows["/rigid_arm/state"] == 4 and rows[paths.PHASES] == 1
    assert all(rows[d] == rows[session.drawings[0]] > 30 for d in session.drawings)
    # the columns of one plot are one entity of the file, with its instances named
    assert rows["/rigid_arm/joints/shoulder/q"] <= session.ticks
    assert "/rigid_arm/joints/shoulder/q_hat" not in rows


def test_recorded_motor_torques_are_the_commanded_ones(session):
    series = read_series(session.path)["/motors/m1/torque_cmd"]
    ticks = np.arange(session.ticks) / 500
    np.testing.assert_allclose(values_at(series, ticks), session.torque_cmd[:, 0], atol=1e-12)
    zero = np.flatnonzero(session.torque_cmd[:, 0] == 0.0)
    assert len(zero) > 100 and len(series[0]) < session.ticks - len(zero) + 10  # runs thinned


def test_the_error_series_are_the_differences_they_name(session):
    s = read_series(session.path)
    for q in ("shoulder", "elbow"):
        j = paths.joint("rigid_arm", q)
        t = s[f"{j}/q_hat"][0]
        est = values_at(s[f"{j}/qhat_minus_q"], t)
        np.testing.assert_allclose(est, values_at(s[f"{j}/q_hat"], t)
                                   - values_at(s[f"{j}/q_true"], t), atol=1e-12)
        track = values_at(s[f"{j}/qref_minus_qhat"], t)
        np.testing.assert_allclose(track, values_at(s[f"{j}/q_ref"], t)
                                   - values_at(s[f"{j}/q_hat"], t), atol=1e-12)
    w = paths.wire("rigid_arm", "w_a")
    t = s[f"{w}/dl_meas"][0]
    np.testing.assert_allclose(values_at(s[f"{w}/residual"], t), values_at(s[f"{w}/dl_meas"], t)
                               - values_at(s[f"{w}/H_qhat"], t), atol=1e-12)


def test_every_view_names_its_unit_and_the_series_their_colours(session):
    views = blueprint_views(session.path)
    assert views >= EXPECTED_VIEWS, EXPECTED_VIEWS - views
    plots = [name for kind, name, _ in views if kind == "TimeSeries"]
    unitless = [n for n in plots if "(" not in n and "iterations" not in n]
    assert unitless == []
    names = dict(read_components(session.path, "/rigid_arm/joints/shoulder/q",
                                 "SeriesLines:names"))[None]
    colors = dict(read_components(session.path, "/rigid_arm/joints/shoulder/q",
                                  "SeriesLines:colors"))[None]
    assert names == ["q_ref", "q̂", "q (sim)"]
    assert len(set(colors)) == 3  # reference, estimate and truth apart
    units = dict(read_components(session.path, "/parallel_gripper/joints/close/units",
                                 "SeriesLines:colors"))[None]
    assert not set(units) & set(colors)  # the units in a colour of their own


def test_blocks_come_and_go_with_their_modules(tmp_path):
    path = tmp_path / "attach.rrd"
    with Recorder.open(path) as rec:
        base = rec.scalars("loop", ["k"])
        late = early = None
        for k in range(3000):
            if k == 0:
                early = rec.scalars("early/joints", ["a/q_hat", "b/q_hat"])
            if k == 1000:
                early.retire()
                late = rec.scalars("late", ["x", "y", "z"])  # reuses early's columns
            if k < 1000:
                early.row[:] = (k, -k)
            else:
                late.set((k, 2 * k, 3 * k))
            base.row[0] = k
            rec.end_tick(k * 1e-3)
        with pytest.raises(ValueError, match="retired already"):
            early.retire()
        with pytest.raises(ValueError, match="already recorded"):
            rec.scalars("late", ["x"])
    rows = {p: len(t) for p, (t, _) in read_series(path).items()}
    assert (rows["/loop/k"], rows["/early/joints/a/q_hat"], rows["/late/z"]) == (3000, 1000, 2000)
    b = read_scalars(path, "/early/joints/b/q_hat")
    z = read_scalars(path, "/late/z")
    assert all(b[t] == -round(t * 1e3) for t in b) and max(b) == pytest.approx(0.999)
    assert all(z[t] == 3 * round(t * 1e3) for t in z) and min(z) == pytest.approx(1.0)


def test_one_row_per_group_of_ticks_keeps_the_last_tick_and_the_groups_extremes(tmp_path):
    """`every` = 5: the loop fills a whole row only when `records_next` says so; the row is
    the group's last tick, and the MAX/MIN columns hold the worst over the five ticks."""
    path = tmp_path / "every.rrd"
    with Recorder.open(path, every=5) as rec:
        loop = rec.scalars("loop", ["tick_us", "tick"])
        est = rec.scalars("est", ["converged", "residual"])
        asked = []
        for k in range(50):
            asked.append(rec.records_next)
            loop.row[:] = (1000.0 if k == 12 else k, k)
            est.row[:] = (0.0 if k == 31 else 1.0, k / 10)
            rec.end_tick(k * 1e-3)
    assert asked == [k % 5 == 4 for k in range(50)]
    tick, tick_us = read_scalars(path, "/loop/tick"), read_scalars(path, "/loop/tick_us")
    assert sorted(tick.values()) == list(range(4, 50, 5))  # the last tick of each group
    times = sorted(tick)
    assert tick_us[times[2]] == 1000.0 and tick_us[times[1]] == 9.0  # ticks 10-14: the worst
    assert times == pytest.approx([k * 1e-3 for k in range(4, 50, 5)])
    conv = read_scalars(path, "/est/converged")
    assert min(conv.values()) == 0.0 and conv[times[6]] == 0.0  # tick 31 is in the 7th group
    resid = read_scalars(path, "/est/residual")
    assert resid[times[0]] == pytest.approx(0.4)  # a SAMPLE column: the group's last tick


ONE_ARM = [{"name": "a", "kind": "arm", "masters": ["q"], "wires": ["w"], "motors": ["m1"],
            "units": ["rad"]}]


def test_a_killed_writer_leaves_a_readable_file_and_the_loop_goes_on(tmp_path, caplog):
    """...and its first blueprint beside it (x.rbl), which `dwd view` opens with it."""
    path = tmp_path / "killed.rrd"
    with caplog.at_level(logging.WARNING), Recorder.open(path) as rec:
        rec.layout(ONE_ARM, ["m1"])
        block = rec.scalars("x", ["v"])
        for k in range(500):
            block.row[0] = k
            rec.end_tick(k * 1e-3)
        assert rec.sync()
        written = rec.stats.handed_ticks
        os.kill(rec.writer_pid, signal.SIGKILL)
        wait_dead(rec.writer_pid)
        for k in range(500, 1500):
            block.row[0] = k
            rec.end_tick(k * 1e-3)
        rec.event(1.5, "after the writer died")
    assert written == 500 and rec.stats.writer_died
    assert len([r for r in caplog.records if "writer process stopped" in r.message]) == 1
    got = read_scalars(path, "/x/v")
    assert sorted(got.values()) == list(range(500))
    spare = paths.first_blueprint_file(path)
    assert ("TimeSeries", "q (rad)", "/a/joints/q") in blueprint_views(spare)


def test_a_finished_file_holds_one_blueprint_the_last_layouts(tmp_path):
    """The viewer shows the last blueprint store in a file and `rerun rrd optimize` reorders
    stores: so a finished file has exactly one, for every module attached, and no spare."""
    from rerun.chunk import RrdReader

    path = tmp_path / "finished.rrd"
    with Recorder.open(path) as rec:
        rec.layout(ONE_ARM, ["m1"])
        rec.end_tick(0.0)
        assert rec.sync() and paths.first_blueprint_file(path).is_file()
        rec.layout([*ONE_ARM, {**ONE_ARM[0], "name": "b", "kind": "end_effector"}], ["m1"])
        rec.end_tick(1e-3)
    assert len(list(RrdReader(path).blueprints())) == 1
    origins = {origin for _, _, origin in blueprint_views(path)}
    assert {"/a/joints/q", "/b/joints/q"} <= origins
    assert not paths.first_blueprint_file(path).exists()


def test_a_stalled_writer_costs_ticks_not_waits(tmp_path, caplog):
    path = tmp_path / "stalled.rrd"
    with caplog.at_level(logging.WARNING), \
            Recorder.open(path, slots=2, block_rows=10, block_s=60.0) as rec:
        block = rec.scalars("x", ["v"])
        os.kill(rec.writer_pid, signal.SIGSTOP)
        try:
            for k in range(100):
                block.row[0] = k
                rec.end_tick(k * 1e-3)
        finally:
            os.kill(rec.writer_pid, signal.SIGCONT)
        assert rec.stats.dropped_ticks == 100 - 20  # both slots with the writer, rest dropped
        assert rec.sync()
        for k in range(100, 110):
            block.row[0] = k
            rec.end_tick(k * 1e-3)
    assert any("fell behind" in r.message and "t=0.020 s" in r.message for r in caplog.records)
    got = read_scalars(path, "/x/v")
    assert sorted(got.values()) == [*range(20), *range(100, 110)]


def test_transports_write_the_same_rows(tmp_path):
    for transport in ("shm", "pipe"):
        with Recorder.open(tmp_path / f"{transport}.rrd", transport=transport,
                           block_rows=64) as rec:
            b = rec.scalars("j", ["a", "b"])
            for k in range(1000):
                b.set((k, k * k))
                rec.end_tick(k * 1e-3)
    a = read_scalars(tmp_path / "shm.rrd", "/j/b")
    assert a == read_scalars(tmp_path / "pipe.rrd", "/j/b") and len(a) == 1000


LOOP_SCRIPT = """
import os, signal, sys
import numpy as np
from runtime.recording import Recorder
how, path = sys.argv[1], sys.argv[2]
rec = Recorder.open(path)
block = rec.scalars("x", ["v"])
with rec:
    for k in range(100000):
        block.row[0] = k
        rec.end_tick(k * 1e-3)
        if k == 1234:
            if how == "exception":
                raise RuntimeError("the loop failed")
            os.kill(os.getpid(), signal.SIGTERM if how == "sigterm" else signal.SIGINT)
"""


@pytest.mark.parametrize(("how", "code"), [("exception", 1), ("sigterm", -signal.SIGTERM),
                                           ("ctrl-c", -signal.SIGINT)])
def test_an_ended_loop_leaves_every_tick_in_the_file(tmp_path, how, code):
    path = tmp_path / f"{how}.rrd"
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(LOOP_SCRIPT), how, str(path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == code, proc.stderr
    assert ("KeyboardInterrupt" in proc.stderr) == (how == "ctrl-c")
    got = read_scalars(path, "/x/v")
    assert sorted(got.values()) == list(range(1235))  # the tick that ended the loop too


def test_the_writer_process_imports_no_generator_or_simulator(tmp_path):
    code = ("import sys, runtime.recording.writer\n"
            f"print([m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}])")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stderr
    with Recorder.open(tmp_path / "x.rrd") as rec:  # and it is started as a fresh interpreter
        argv = Path(f"/proc/{rec.writer_pid}/cmdline").read_bytes().split(b"\0")
        assert argv[1:3] == [b"-m", b"runtime.recording.writer"]


def test_bad_paths_and_arguments_are_refused(tmp_path):
    (tmp_path / "old.rrd").write_bytes(b"keep me")
    with pytest.raises(ConfigError, match="exists"):
        Recorder.open(tmp_path / "old.rrd")
    assert (tmp_path / "old.rrd").read_bytes() == b"keep me"
    with pytest.raises(ConfigError, match=r"end in \.rrd"):
        Recorder.open(tmp_path / "x.txt")
    with Recorder.open(tmp_path / "new.rrd") as rec:
        with pytest.raises(ValueError, match="log level"):
            rec.event(0.0, "x", "LOUD")
        with pytest.raises(ValueError, match="3×N"):
            rec.points3d(0.0, "/world/a/estimate", np.zeros((2, 4)))
        with pytest.raises(ValueError, match="source must be"):
            rec.scalars("a", ["x", "y"], source=np.zeros(3))
        with pytest.raises(ValueError, match=r"layout modules\[0\]: missing wires"):
            rec.layout([{"name": "a", "kind": "arm", "masters": ["q"]}], [])
    rec.close()  # twice is fine


def test_bench_recorder_reports_figures_per_transport_and_clock():
    figures = bench_recorder(scalars=20, per_block=5, seconds=0.2)
    assert figures["baseline_realtime_tick_us_median"] > 0
    for key in ("shm_realtime", "pipe_realtime", "shm_lockstep", "pipe_lockstep"):
        assert figures[f"{key}_tick_us_median"] > 0
        assert figures[f"{key}_dropped_ticks"] == 0


def test_bench_writer_apis_times_both_ways_of_sending_a_block():
    figures = bench_writer_apis(entities=5, rows=10, blocks=3)
    assert set(figures) == {"writer_record_batch_cpu_ms_per_block",
                            "writer_send_columns_cpu_ms_per_block"}
    assert all(v > 0 for v in figures.values())


def test_timestamped_paths_never_name_an_existing_recording(tmp_path):
    first = timestamped_path(tmp_path, "run")
    assert first.parent == tmp_path and first.suffix == ".rrd" and first.stem.startswith("run-")
    first.write_bytes(b"")
    second = timestamped_path(tmp_path, "run")
    assert second != first and not second.exists()

