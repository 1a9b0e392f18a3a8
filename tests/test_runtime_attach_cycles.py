"""Attach-time loading: a module generated while the runtime runs can be attached at once,
a regenerated one loads its new library, and many attach/detach cycles leak nothing."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from runtime.operator.commands import execute
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, END_EFFECTORS, GENERATED, MORPHOLOGIES, ROOT

pytestmark = pytest.mark.usefixtures("generated")


def _generate(project: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "dwd_codegen", "generate"], cwd=project,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow  # two builds (CasADi, gcc) while a session runs; a build: test_build_and_loader
def test_a_module_generated_while_running_attaches_without_a_restart(tmp_path):
    project = tmp_path / "lab"
    shutil.copytree(MORPHOLOGIES, project / "morphologies")
    shutil.copytree(GENERATED, project / "generated")
    arm, ee = ARMS[0], END_EFFECTORS[0]
    with open_session(RunOptions(bus="sim", generated=project / "generated"), []) as s:
        execute(s, f"attach {arm}")
        text = (MORPHOLOGIES / f"{ee}.yaml").read_text()
        new = (project / "morphologies" / "my_gripper.yaml")
        new.write_text(text.replace(f"name: {ee}", "name: my_gripper"))
        _generate(project)  # "make generate in another terminal"
        assert "my_gripper" in s.catalog.names()
        execute(s, "attach my_gripper")
        first = s.robot.get("my_gripper").module.manifest["library"]
        execute(s, "detach my_gripper")
        # a heavier first link: a new model, new C source, a new library name
        new.write_text(re.sub(r"kg: ([0-9.]+)", lambda m: f"kg: {float(m[1]) * 1.5:g}",
                              new.read_text(), count=1))
        _generate(project)
        execute(s, "attach my_gripper")
        second = s.robot.get("my_gripper").module
        assert second.manifest["library"] != first
        assert not (project / "generated" / "my_gripper" / first).exists()
        execute(s, "detach my_gripper")


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


@pytest.mark.slow  # a soak; loading and unloading alone: test_module_state's fifty cycles
def test_fifty_attach_detach_cycles_leak_no_files_or_memory():
    arm = ARMS[0]
    with open_session(RunOptions(bus="sim", generated=GENERATED), []) as s:
        for _ in range(5):  # warm caches first
            execute(s, f"attach {arm}")
            s.advance(0.02)
            execute(s, f"detach {arm}")
        fds, rss = _fds(), _rss_kb()
        for _ in range(50):
            execute(s, f"attach {arm}")
            s.advance(0.02)
            execute(s, f"detach {arm}")
        grown = _rss_kb() - rss
        print(f"50 attach/detach cycles: RSS {rss} kB -> {rss + grown} kB, fds {fds} -> "
              f"{_fds()}")
        assert _fds() <= fds
        assert grown < 0.05 * rss  # flat: MuJoCo recompiles the world each time
