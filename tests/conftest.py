"""Shared fixtures: the project's generated modules, built once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MORPHOLOGIES = ROOT / "morphologies"
GENERATED = ROOT / "generated"
BODY_MODULES = ("rigid_arm", "continuum_arm", "parallel_gripper", "multi_finger_gripper")


@pytest.fixture(scope="session")
def generated() -> Path:
    """Run the build step (a no-op when up to date) and return the generated folder."""
    from dwd_codegen.cli import main

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        assert main(["generate"]) == 0
    finally:
        os.chdir(cwd)
    return GENERATED


@pytest.fixture(scope="session")
def specs() -> dict:
    from dwd_codegen.spec import load

    return {name: load(MORPHOLOGIES / f"{name}.yaml") for name in BODY_MODULES}


@pytest.fixture(scope="session")
def compiled(generated):
    """Every generated module loaded once: name → CompiledModule (motor_unit included)."""
    from runtime.module import CompiledModule

    mods = {name: CompiledModule.load(generated / name)
            for name in ("motor_unit", *BODY_MODULES)}
    yield mods
    for m in mods.values():
        m.close()
