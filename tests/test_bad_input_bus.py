"""Bad input that is not a console line: a module before its time, a damaged or stale
module, a malformed script, garbage on the CAN bus. One clear line each, nothing changes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import can
import pytest

from dwd_lab.bench_faults import default_modules
from dwd_lab.fault_suite import fault_sim_config
from runtime.core.errors import DwdError
from runtime.operator.commands import execute
from runtime.operator.script import ScriptFailed, read_script, run_lines
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS, GENERATED, MORPHOLOGIES
from tests.test_bad_input import refusal_of, snapshot

pytestmark = pytest.mark.usefixtures("generated")


def _session(generated: Path = GENERATED, notes: list | None = None):
    return open_session(RunOptions(bus="sim", generated=generated,
                                   sim_config=fault_sim_config()),
                        [notes.append] if notes is not None else [])


def _one_line_refusal(s, line: str, words: str) -> None:
    before = snapshot(s)
    with pytest.raises(DwdError) as caught:
        execute(s, line)
    text = str(caught.value)
    assert words in text and "\n" not in text and len(text) <= 400, text
    assert snapshot(s) == before


# ---------------------------------------------------------------------- before its time

@pytest.mark.parametrize("ee", END_EFFECTORS)
def test_an_end_effector_without_an_arm_is_refused(ee):
    with _session() as s:
        _one_line_refusal(s, f"attach {ee}", "attach an arm first")
        assert s.robot.modules == () and s.world.attached() == (None, None)


@pytest.mark.parametrize("arm", ARMS)
def test_control_or_a_target_before_calibrate_is_refused(arm):
    with _session() as s:
        execute(s, f"attach {arm}")
        for line, words in ((f"control {arm}", "CONTROL needs a finished CALIBRATE (state "
                                               "ATTACH)"),
                            (f"calibrate {arm}", f"wait engaged {arm}"),
                            (f"target {arm} random", "target needs CONTROL (state ATTACH)")):
            _one_line_refusal(s, line, words)
        execute(s, f"wait engaged {arm} 40")
        execute(s, f"calibrate {arm}")
        _one_line_refusal(s, f"control {arm}", "calibration still settling")
        assert s.robot.get(arm).state is State.CALIBRATE


# ---------------------------------------------------------------------- damaged modules

def _project(tmp_path: Path, damage) -> Path:
    """A copy of the project's generated/ (and morphologies/ beside it), every body module
    damaged by `damage(folder, manifest)`."""
    root = tmp_path / "project"
    shutil.copytree(GENERATED, root / "generated",
                    ignore=shutil.ignore_patterns("*.c", "README*"))
    shutil.copytree(MORPHOLOGIES, root / "morphologies")
    for name in BODY_MODULES:
        folder = root / "generated" / name
        damage(root, folder, json.loads((folder / "manifest.json").read_text()))
    return root / "generated"


def _stale_yaml(root, folder, manifest) -> None:  # the YAML edited after make generate
    yaml = root / "morphologies" / f"{folder.name}.yaml"
    yaml.write_text(yaml.read_text() + "\n# edited after make generate\n")


def _corrupt_library(root, folder, manifest) -> None:
    lib = folder / manifest["library"]
    data = bytearray(lib.read_bytes())
    data[len(data) // 2: len(data) // 2 + 100] = bytes(100)
    lib.write_bytes(bytes(data))


def _manifest_not_json(root, folder, manifest) -> None:
    (folder / "manifest.json").write_text("{ not json")


def _foreign_generator(root, folder, manifest) -> None:
    manifest["generator_sha256"] = "0" * 64
    (folder / "manifest.json").write_text(json.dumps(manifest))


@pytest.mark.parametrize(("damage", "words"), [
    (_stale_yaml, "stale"), (_corrupt_library, "sha256"), (_manifest_not_json, "manifest"),
    (_foreign_generator, "generator_sha256 does not match")], ids=lambda x: getattr(
        x, "__name__", str(x)))
def test_a_stale_or_damaged_module_is_refused_at_attach(tmp_path, damage, words):
    generated = _project(tmp_path, damage)
    with _session(generated) as s:
        for name in BODY_MODULES:
            _one_line_refusal(s, f"attach {name}", words)
            assert "make generate" in refusal_of(s, f"attach {name}")
        assert s.robot.modules == () and s.world.attached() == (None, None)
        s.advance(0.05)  # the loop runs on


# ---------------------------------------------------------------------- scripts

@pytest.mark.parametrize(("text", "words"), [
    ("attach a b\n", "usage: attach [<module>]"),
    ("wait 0.1\nfrobnicate\n", "unknown command 'frobnicate'"),
    ("target 1 2 3 4 5 6 7\n", "target: no module is attached"),
    ("watch\n", "watch is for the console"),
])
def test_a_malformed_script_line_stops_the_script_at_its_line(tmp_path, text, words):
    path = tmp_path / "bad.dwd"
    path.write_text("# a comment\n\n" + text)
    lines = read_script(path)
    with _session() as s:
        with pytest.raises(ScriptFailed) as caught:
            run_lines(s, path, lines, echo=lambda line: None)
        where = f"{path}:{2 + len(text.splitlines())}: "
        assert str(caught.value).startswith(where) and words in str(caught.value)
        assert "\n" not in str(caught.value)
        assert s.robot.modules == ()


def test_a_script_that_is_not_text_is_one_line(tmp_path):
    path = tmp_path / "binary.dwd"
    path.write_bytes(b"\xff\xfe\x00attach\x80\n")
    with pytest.raises(ScriptFailed, match="cannot read the script") as caught:
        read_script(path)
    assert "\n" not in str(caught.value)


# ---------------------------------------------------------------------- the CAN bus

def _garbage(host: int, motor: int) -> list[tuple[str, can.Message]]:
    ext = dict(is_extended_id=True)
    return [
        ("an unknown motor id", can.Message(arbitration_id=(2 << 24) | (0x55 << 8) | host,
                                            data=bytes(8), **ext)),
        ("a short frame from a motor", can.Message(arbitration_id=(2 << 24) | (motor << 8)
                                                   | host, data=bytes(5), **ext)),
        ("a type the host never asks for", can.Message(
            arbitration_id=(0x1E << 24) | (motor << 8) | host, data=bytes(8), **ext)),
        ("a standard-id data frame", can.Message(arbitration_id=0x123, data=b"\x01\x02",
                                                 is_extended_id=False)),
        ("a remote frame", can.Message(arbitration_id=(2 << 24) | (motor << 8) | host,
                                       is_remote_frame=True, **ext)),
        ("an empty frame", can.Message(arbitration_id=(2 << 24) | (motor << 8) | host,
                                       data=b"", **ext)),
        ("a parameter reply nobody asked for", can.Message(
            arbitration_id=(17 << 24) | (motor << 8) | host, data=bytes(8), **ext)),
        ("random bytes to another host", can.Message(
            arbitration_id=(2 << 24) | (motor << 8) | 0x01, data=bytes(range(8)), **ext)),
    ]


def test_garbage_frames_on_the_bus_are_noted_and_change_nothing(generated, shared_robot):
    arm = default_modules(generated)[0]
    s = shared_robot.ready(arm)
    first = len(shared_robot.notes)
    notes = shared_robot.notes  # from `first` on: this test's
    sim = getattr(s.bus, "wrapped", s.bus)
    unit = s.robot.unit
    m = s.robot.get(arm)
    for what, msg in _garbage(unit.host_id, unit.motors[m.wiring.motor_index[0]].can_id):
        s.advance(1.1)  # the stray-frame note is at most once a second
        before = snapshot(s)[1:]
        q_ref = m.control.q_ref.copy()
        seen = len(notes)
        sim.inject(msg)
        s.advance(0.05)
        assert snapshot(s)[1:] == before, what
        assert (m.control.q_ref == q_ref).all() and m.state is State.CONTROL, what
        assert m.control.out.converged[0] == 1.0, what
        said = [n for n in notes[seen:] if n.kind == "stray_frames"]
        filtered = msg.arbitration_id & 0xFF != unit.host_id and msg.is_extended_id
        assert filtered or len(said) == 1, (what, [n.text for n in notes[seen:]])
        assert all("\n" not in n.text for n in said)
    assert not [n for n in notes[first:] if n.kind == "fault"]

