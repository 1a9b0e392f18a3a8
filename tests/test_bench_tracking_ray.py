"""`dwd bench tracking --ray local`: the sweep's jobs on a Ray started here give what the same
jobs give in this machine's processes (lock-step: a job's figures are fixed by its seeds).

Needs the ray extra (`make test-ray` installs it and requires it; elsewhere it is skipped).
A remote cluster (`ray://HOST:PORT`) is not tested: this machine has none.
"""

from __future__ import annotations

import json
import os

import pytest

from dwd_lab import bench_tracking

pytestmark = [pytest.mark.ray, pytest.mark.usefixtures("generated")]



@pytest.fixture(autouse=True)
def _ray_installed() -> None:
    """Asked for only when a test here runs (`-m ray`), not when the fast suite collects."""
    if os.environ.get("DWD_REQUIRE_RAY"):
        import ray  # noqa: F401  (make test-ray: a missing extra is a failure, not a skip)
    else:
        pytest.importorskip("ray", reason="the ray extra is not installed (make test-ray)")

SWEEP = ["--as-built", "0,1", "--steps", "2", "--hold", "0.3", "--continuum", "0", "--json"]


def _runs(capsys, *extra: str) -> list[dict]:
    assert bench_tracking.main([*SWEEP, *extra]) == 0
    return json.loads(capsys.readouterr().out)["runs"]


def test_a_sweep_on_ray_gives_what_processes_give(capsys):
    on_ray = _runs(capsys, "--ray", "local")
    here = _runs(capsys, "--jobs", "2")
    assert [r["as_built"] for r in on_ray] == [r["as_built"] for r in here] == [0, 1]
    for a, b in zip(on_ray, here, strict=True):
        assert a["paper_measure"] == b["paper_measure"] and a["rmse"] == b["rmse"]
        assert a["paper_measure"]["after_hold"]["target_vs_q"] > 0  # a robot as built


def test_no_cluster_to_join_is_one_line_and_exit_2(capsys):
    """`--ray auto` joins the cluster `ray start` runs on this machine: there is none."""
    assert bench_tracking.main([*SWEEP, "--ray", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ray auto: cannot connect" in err[0], err
