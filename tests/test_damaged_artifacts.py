"""Damaged build artifacts: `dwd modules` (and so attach) refuses each with one line, never crashes.

Each damage is checked in a subprocess, because before the checks existed
some of them killed the process (SIGBUS on a truncated library, a heap abort
on a shape that was too small).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.core.errors import StaleModuleError
from runtime.model.module import CompiledModule
from tests.conftest import ROOT, scratch_project

GRIPPER = "parallel_gripper"  # the quickest module to build


@pytest.fixture(scope="module")
def built(tmp_path_factory, generated) -> Path:
    """A scratch project with the motor-unit and the parallel gripper as `make generate`
    built them."""
    return scratch_project(tmp_path_factory.mktemp("built"), ("motor_unit", GRIPPER))


@pytest.fixture
def project(built: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "project"
    shutil.copytree(built, copy)
    return copy


def dwd_modules(project: Path) -> dict[str, str]:
    """Run `dwd modules` in its own process: module name → its line; it must exit cleanly."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", "from runtime.cli import main; "
                           "raise SystemExit(main(['modules']))"], cwd=project,
                          capture_output=True, text=True, env=env)
    assert proc.returncode in (0, 2), f"killed by signal {-proc.returncode}: {proc.stderr}"
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    return {line.split()[0]: line for line in proc.stdout.splitlines()}


def refused(project: Path, reason: str, only_it: bool = True) -> None:
    lines = dwd_modules(project)
    assert "REFUSED" in lines[GRIPPER] and reason in lines[GRIPPER], lines[GRIPPER]
    if only_it:
        assert " ok " in lines["motor_unit"]  # the undamaged module still loads


def folder(project: Path) -> Path:
    return project / "generated" / GRIPPER


def edit_manifest(project: Path, change: Callable[[dict], object]) -> None:
    """Apply `change` to the manifest in place (its return value is ignored)."""
    path = folder(project) / "manifest.json"
    manifest = json.loads(path.read_text())
    change(manifest)
    path.write_text(json.dumps(manifest))


def library(project: Path) -> Path:
    return folder(project) / json.loads((folder(project) / "manifest.json").read_text())["library"]


def test_the_undamaged_build_loads(project):
    lines = dwd_modules(project)
    assert " ok " in lines[GRIPPER] and " ok " in lines["motor_unit"]


def test_a_half_truncated_library_is_refused_before_dlopen(project):
    lib = library(project)
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2])
    refused(project, "damaged")


def test_a_library_with_100_bytes_zeroed_is_refused(project):
    lib = library(project)
    data = bytearray(lib.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 100] = bytes(100)
    lib.write_bytes(bytes(data))
    refused(project, "damaged")


def test_a_function_shape_that_differs_from_the_librarys_own_is_refused(project):
    def shrink(m: dict) -> None:
        m["functions"]["points"]["outputs"][0]["shape"] = [1, 1]
    edit_manifest(project, shrink)
    refused(project, "'points' output 0 is 3x")


def test_a_function_with_an_output_missing_from_the_manifest_is_refused(project):
    edit_manifest(project, lambda m: m["functions"]["step"]["outputs"].pop())
    refused(project, "outputs but its manifest lists")


def test_a_manifest_that_is_a_json_list_is_refused(project):
    path = folder(project) / "manifest.json"
    path.write_text(json.dumps([json.loads(path.read_text())]))
    refused(project, "manifest is a JSON list")


def test_a_manifest_without_params_is_refused(project):
    edit_manifest(project, lambda m: m.pop("params"))
    refused(project, "params")


def test_an_arm_or_end_effector_without_a_library_is_refused(project):
    edit_manifest(project, lambda m: m.update(library=None))
    refused(project, "needs a library")


@pytest.mark.parametrize("name", ["../../../libevil.so", "/usr/lib/libm.so.6"])
def test_a_library_outside_the_module_folder_is_refused(project, name):
    edit_manifest(project, lambda m: m.update(library=name))
    refused(project, "is not libparallel_gripper-<hash>.so in this folder")


def test_a_wrong_generator_sha256_is_refused(project):
    edit_manifest(project, lambda m: m.update(generator_sha256="0" * 64))
    refused(project, "generator_sha256 does not match")


def test_a_module_built_by_another_generator_is_stale_when_its_sources_are_beside(project):
    shutil.copytree(ROOT / "dwd_codegen", project / "dwd_codegen",
                    ignore=shutil.ignore_patterns("__pycache__"))
    assert " ok " in dwd_modules(project)[GRIPPER]  # the very generator that built it
    build = project / "dwd_codegen" / "build.py"
    build.write_text(build.read_text() + "\n# edited\n")
    refused(project, "the generator (dwd_codegen/) changed", only_it=False)


# ----------------------------------------------------------------------------- fuzzed manifests

_JUNK = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(allow_nan=True),
                  st.text(max_size=5), st.lists(st.integers(0, 3), max_size=3),
                  st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _paths(node: object, path: tuple = ()) -> list[tuple]:
    """Every key path of a JSON document, containers included."""
    out = [path]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*path, i))
    return out


@pytest.mark.parametrize("module", ["motor_unit", GRIPPER])
def test_any_one_corrupted_manifest_value_is_a_refusal_or_a_load(built, tmp_path, module):
    """One value anywhere in the manifest replaced by junk: a load, or one StaleModuleError."""
    source = built / "generated" / module
    original = json.loads((source / "manifest.json").read_text())
    paths = [p for p in _paths(original) if p]

    @settings(max_examples=150, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.sampled_from(paths), _JUNK)
    def check(path: tuple, junk: object) -> None:
        manifest = json.loads(json.dumps(original))
        node = manifest
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = junk
        target = tmp_path / module
        if not target.exists():
            shutil.copytree(source, target)
        (target / "manifest.json").write_text(json.dumps(manifest))
        try:
            CompiledModule.load(target, sources=built).close()
        except StaleModuleError as exc:
            assert "\n" not in str(exc) and "make generate" in str(exc)

    check()
