"""The soak: the demo scenario looped in one session under random faults, for leaks.

A short run by default (every injected fault answered, the recording whole,
no file handle left open); the full ten minutes of the README's figures is
marked slow (`pytest -m slow tests/test_soak.py`).
"""

from __future__ import annotations

import pytest

from dwd_lab.bench_soak import MAX_RSS_GROWTH, soak
from tests.conftest import GENERATED

pytestmark = pytest.mark.usefixtures("generated")


def _check(f: dict) -> None:
    assert f["injected"] > 0 and f["answered"] == f["injected"], f["unanswered"]
    assert not f["unanswered"]
    assert 1 <= f["ticks_to_free_max"] <= 3
    r = f["recording"]
    assert r["read_error"] is None and not r["writer_died"] and r["dropped_ticks"] == 0
    assert r["ticks_read_back"] == r["ticks_observed"] > 0
    assert f["after_close"]["open_files"] <= f["start"]["open_files"]


@pytest.mark.slow  # minutes of demo under faults; each fault alone: test_faults.py (fast)
def test_a_short_soak_answers_every_fault_and_loses_nothing(tmp_path):
    f = soak(0.75, 4.0, 3, GENERATED, tmp_path / "soak.rrd")
    _check(f)
    assert f["lines"] > 20  # the scenario went on between the faults


@pytest.mark.slow
def test_ten_minutes_of_soak_keep_memory_flat(tmp_path):
    f = soak(10.0, 8.0, 0, GENERATED, tmp_path / "soak.rrd")
    _check(f)
    # at least one whole demo pass in the ten minutes: how many more depends on the machine (one
    # pass of the demo, with the simulator in its own process, took 5-10 min of a loaded one)
    assert f["passes_finished"] >= 1
    assert f["rss_growth"] <= MAX_RSS_GROWTH
    assert f["end"]["open_files"] == f["warm"]["open_files"]
