"""Shared fixtures: the project's generated modules, built once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
MORPHOLOGIES = ROOT / "morphologies"
GENERATED = ROOT / "generated"


def _described(kinds: tuple[str, ...]) -> tuple[str, ...]:
    """Module names in morphologies/ of these kinds: a user's new module is covered too."""
    out = []
    for path in sorted(MORPHOLOGIES.glob("*.yaml")):
        data = yaml.safe_load(path.read_text())
        if isinstance(data, dict) and data.get("kind") in kinds:
            out.append(str(data["name"]))
    return tuple(out)


BODY_MODULES = _described(("arm", "end_effector"))
ARMS = _described(("arm",))
END_EFFECTORS = _described(("end_effector",))


def ee_slot_for(compiled: dict, name: str) -> int | None:
    """The slot an end-effector's wire reaches its motor through: the first arm's Bowden slot."""
    if compiled[name].kind != "end_effector":
        return None
    return compiled[ARMS[0]].body.ee_mount.wire_slot


@pytest.fixture(scope="session")
def generated() -> Path:
    """Run the build step (a no-op when up to date) and return the generated folder.

    Under pytest-xdist every worker runs it; a lock file lets one build at a time."""
    import fcntl

    from dwd_codegen.cli import main

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        with open(ROOT / ".pytest-generate.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            assert main(["generate"]) == 0
    finally:
        os.chdir(cwd)
    return GENERATED


def scratch_project(folder: Path, names: tuple[str, ...]) -> Path:
    """A project in `folder` with these modules' YAML and their build, copied from what
    `make generate` built (a test of the build itself rebuilds in it)."""
    import shutil

    (folder / "morphologies").mkdir(parents=True)
    for name in names:
        shutil.copy(MORPHOLOGIES / f"{name}.yaml", folder / "morphologies")
        shutil.copytree(GENERATED / name, folder / "generated" / name)
    return folder


@pytest.fixture(scope="session")
def specs() -> dict:
    from dwd_codegen.spec import load

    return {name: load(MORPHOLOGIES / f"{name}.yaml") for name in BODY_MODULES}


@pytest.fixture(scope="session")
def compiled(generated):
    """Every generated module loaded once: name → CompiledModule (motor_unit included)."""
    from runtime.model.module import CompiledModule

    mods = {name: CompiledModule.load(generated / name)
            for name in ("motor_unit", *BODY_MODULES)}
    yield mods
    for m in mods.values():
        m.close()


@pytest.fixture(scope="session")
def shared_robot(generated):
    """One lock-step session for the closed-loop tests (tests/shared_robot.py)."""
    from tests.shared_robot import SharedRobot

    robot = SharedRobot(GENERATED)
    yield robot
    robot.close()
