"""The build step (hash-named libraries, no needless rebuilds) and the runtime loader's refusals."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runtime.core.errors import StaleModuleError
from runtime.model.module import CompiledModule
from tests.conftest import ROOT, scratch_project


def generate(project: Path, *files: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "dwd_codegen", "generate", *files],
                          cwd=project, capture_output=True, text=True, env=env)


@pytest.fixture
def project(tmp_path: Path, generated) -> Path:
    """A scratch project with the motor-unit and the parallel gripper as `make generate`
    built them (test_unchanged_modules_are_not_rebuilt: the copy is current)."""
    return scratch_project(tmp_path, ("motor_unit", "parallel_gripper"))


def test_manifest_describes_the_build(project):
    manifest = json.loads((project / "generated/parallel_gripper/manifest.json").read_text())
    assert manifest["schema"] == 2
    assert manifest["abi"] == {"int_bytes": 8, "real_bytes": 8, "casadi_int": "long long int",
                               "casadi_real": "double"}
    assert manifest["casadi_version"]
    assert manifest["functions"]["G"] == {"inputs": [{"name": "q", "shape": [1, 1]}],
                                          "outputs": [{"name": "G", "shape": [1, 1]}]}
    assert manifest["params"]["calibration"]["method"] == "joint_limit"
    lib = manifest["library"]
    assert lib.startswith("libparallel_gripper-") and (project / "generated/parallel_gripper" /
                                                        lib).is_file()
    library = (project / "generated/parallel_gripper" / lib).read_bytes()
    assert manifest["library_sha256"] == hashlib.sha256(library).hexdigest()
    assert set(manifest["generator"]) == {"sources_sha256", "casadi_version", "cflags"}
    mu = json.loads((project / "generated/motor_unit/manifest.json").read_text())["params"]
    assert [m["can_id"] for m in mu["motors"]] == [1, 2, 3, 4] and mu["host_id"] == 0xFD


def test_unchanged_modules_are_not_rebuilt(project):
    folder = project / "generated/parallel_gripper"
    before = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    proc = generate(project)
    assert proc.returncode == 0
    assert "parallel_gripper: up to date" in proc.stdout
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == before


def test_changed_yaml_gives_a_new_library_name_and_a_stale_refusal(project):
    yaml_path = project / "morphologies/parallel_gripper.yaml"
    old_lib = json.loads((project / "generated/parallel_gripper/manifest.json").read_text())[
        "library"]
    yaml_path.write_text(yaml_path.read_text().replace("pos: [0.055, 0, -0.05]",
                                                       "pos: [0.060, 0, -0.05]"))
    with pytest.raises(StaleModuleError, match=r"changed since.*make generate"):
        CompiledModule.load(project / "generated/parallel_gripper")
    assert generate(project).returncode == 0
    manifest = json.loads((project / "generated/parallel_gripper/manifest.json").read_text())
    assert manifest["library"] != old_lib
    assert not (project / "generated/parallel_gripper" / old_lib).exists()
    with CompiledModule.load(project / "generated/parallel_gripper") as m:
        # detacher → bearing (0.06, 0, −0.05) → left jaw at x = −0.045 + close
        expected = np.hypot(0.060, 0.05) + (0.060 + 0.045 - 0.01)
        assert m["H"](np.array([0.01]))[0][0] == pytest.approx(expected, abs=1e-12)


def test_foreign_abi_is_refused(project):
    path = project / "generated/parallel_gripper/manifest.json"
    manifest = json.loads(path.read_text())
    manifest["abi"]["int_bytes"] = 4
    path.write_text(json.dumps(manifest))
    with pytest.raises(StaleModuleError, match=r"foreign build.*make generate"):
        CompiledModule.load(path.parent)


def test_missing_library_and_manifest_are_refused(project):
    folder = project / "generated/parallel_gripper"
    manifest = json.loads((folder / "manifest.json").read_text())
    (folder / manifest["library"]).unlink()
    with pytest.raises(StaleModuleError, match="missing"):
        CompiledModule.load(folder)
    with pytest.raises(StaleModuleError, match="never generated"):
        CompiledModule.load(project / "generated/rigid_arm")


def test_other_schema_is_refused(project):
    path = project / "generated/parallel_gripper/manifest.json"
    manifest = json.loads(path.read_text())
    manifest["schema"] = 99
    path.write_text(json.dumps(manifest))
    with pytest.raises(StaleModuleError, match="schema 99"):
        CompiledModule.load(path.parent)


def test_dwd_modules_reports_a_stale_module_in_one_line(project):
    yaml_path = project / "morphologies/parallel_gripper.yaml"
    yaml_path.write_text(yaml_path.read_text() + "\n# edited\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", "from runtime.cli import main; "
                           "raise SystemExit(main(['modules']))"], cwd=project,
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    line = next(x for x in proc.stdout.splitlines() if x.startswith("parallel_gripper"))
    assert "REFUSED" in line and "make generate" in line


def test_bound_calls_reuse_their_buffers_and_direct_calls_do_not(generated):
    with CompiledModule.load(generated / "rigid_arm") as m:
        h = m["H"].bind()
        first = h(np.array([0.1, 0.2]))[0]
        second = h(np.array([0.0, 0.0]))[0]
        assert first is second  # the same preallocated output buffer
        with pytest.raises(TypeError, match="takes 1 inputs"):
            h(np.zeros(2), np.zeros(2))
        a, b = m["H"](np.array([0.1, 0.2]))[0], m["H"](np.array([0.0, 0.0]))[0]
        assert a is not b and not np.array_equal(a, b)  # the module itself holds no buffers


def test_closing_twice_is_safe(generated):
    m = CompiledModule.load(generated / "rigid_arm")
    m.close()
    m.close()
    assert not m.functions


def test_no_generated_files_are_tracked_by_git():
    tracked = subprocess.run(["git", "ls-files", "generated"], cwd=ROOT, capture_output=True,
                             text=True).stdout.split()
    assert tracked in ([], ["generated/README.md"])
