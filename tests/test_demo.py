"""`dwd demo`: the paper's whole scenario passes, graded by the simulator's truth; a broken
phase fails it with the reason, exit code 1, and leaves the robot FREE."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from tests.conftest import GENERATED, ROOT
from tests.rrd_read import blueprint_views, read_components

pytestmark = pytest.mark.usefixtures("generated")

SHIPPED = Path(str(resources.files("dwd_lab.scenarios") / "paper_demo.dwd"))


def demo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "runtime", "demo", "--generated",
                           str(GENERATED), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow  # minutes; every phase of it is a fast test of its own (docs/testing.md)
def test_the_whole_scenario_passes_every_phase(tmp_path):
    rrd = tmp_path / "demo.rrd"
    proc = demo("--json", "--record", str(rrd))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr
    out = json.loads(proc.stdout)
    assert out["rrd"] == str(rrd) and rrd.stat().st_size > 0
    phases = out["phases"]
    assert all(p["ok"] for p in phases), [p for p in phases if not p["ok"]]
    kinds = [p["kind"] for p in phases]
    assert kinds.count("attach") == 2 and kinds.count("track") == 2
    close = next(p for p in phases if p["kind"] == "close")
    assert abs(close["width_read_mm"] - close["width_true_mm"]) <= 2.0
    for lift in (p for p in phases if p["kind"] == "lift"):
        assert lift["lifted_mm"] > 20 and lift["longest_let_go_ms"] <= 50
    track = [p for p in phases if p["kind"] == "track"]
    for p in track:
        (figures,) = [v for v in p.values() if isinstance(v, dict)]
        assert figures["rmse_q_vs_qhat_rad"] < 0.087  # better than the paper's estimate
    assert all(p["sim_s"] > 0 and p["wall_s"] > 0 for p in phases)
    # each module's limit was derived as twice the largest healthy residual of robots 0-4 as
    # built (docs/safety.md): the default robot uses at most half of it
    assert out["as_built"] == 0  # the default robot: robot 0 as built (AS_BUILT_BY_DEFAULT)
    for name, h in out["health"].items():
        manifest = json.loads((GENERATED / name / "manifest.json").read_text())
        limit_mm = 1000 * manifest["params"].get("safety", {}).get("max_residual_m", 0.005)
        assert 0 <= h["residual_mm"]["max"] <= limit_mm / 2, (name, h["residual_mm"], limit_mm)
    # the recording holds the graded table, the phases as a timeline, and says so
    (doc,) = [v for _, v in read_components(rrd, "/documents/demo", "TextDocument:text")]
    table = doc[0]
    assert all(f"| {p['name']} |" in table for p in phases) and "**NO**" not in table
    titles = [v[0] for _, v in read_components(rrd, "/phases", "StateChange:state")]
    assert [t.partition(":")[2].strip() for t in titles] == [p["name"] for p in phases]
    assert ("TextDocument", "demo", "/documents/demo") in blueprint_views(rrd)
    print(f"demo recording: {rrd.stat().st_size / 1e6:.1f} MB for "
          f"{sum(p['sim_s'] for p in phases):.1f} simulated s")


def test_a_broken_phase_fails_the_demo_with_its_reason_and_frees_the_robot(tmp_path):
    text = SHIPPED.read_text().replace("target random\n", "target 9 9\n", 1)
    script = tmp_path / "broken.dwd"
    script.write_text(text)
    line = 1 + text.splitlines().index("target 9 9")
    proc = demo("--script", str(script), "--no-record")
    assert proc.returncode == 1
    assert "Traceback" not in proc.stdout + proc.stderr
    failed = [row for row in proc.stdout.splitlines() if " NO " in row]
    assert len(failed) == 1 and "track 10 random" in failed[0]
    assert f"broken.dwd:{line}: " in failed[0] and "outside" in failed[0]
    assert "-> FREE (demo phase failed)" in proc.stdout
    later = proc.stdout.split("-> FREE (demo phase failed)")[1]
    assert "paper_demo" not in later and "broken.dwd:" not in later.split("phase ")[0]
