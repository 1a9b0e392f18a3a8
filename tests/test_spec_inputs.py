"""Bad input files: names, encodings, duplicate keys, sizes and limits, cascades, cross-file checks.

Each case is one line `file:line: key.path: what is wrong; what to do`, exit
code 2, and nothing written.
"""

from __future__ import annotations

import copy
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from dwd_codegen import limits
from dwd_codegen.cli import load_all
from dwd_codegen.errors import SpecError
from tests.conftest import MORPHOLOGIES, ROOT
from tests.test_spec_checks import only, original, problems_of


def codegen(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "dwd_codegen", *args], cwd=cwd,
                          capture_output=True, text=True, env=env)


def one_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def line_text(path: Path, problem: str) -> str:
    """The text of the file line a problem names."""
    number = int(re.match(r"[^:]+:(\d+): ", problem).group(1))
    return path.read_text(errors="replace").splitlines()[number - 1]


def write(tmp_path: Path, name: str, data: dict | str) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


# ----------------------------------------------------------------------------- names


@pytest.mark.parametrize("name", ["my-arm", "../../escaped", "9lives", "int", "a b"])
def test_a_module_name_must_be_an_identifier_and_generate_writes_nothing(tmp_path, name):
    project = tmp_path / "project"
    (project / "morphologies").mkdir(parents=True)
    shutil.copy(MORPHOLOGIES / "motor_unit.yaml", project / "morphologies")
    d = original("parallel_gripper")
    d["name"] = name
    path = write(project / "morphologies", "gripper", d)
    problem = one_line(codegen(project, "generate"))
    assert problem.startswith("morphologies/gripper.yaml:") and ": name: " in problem
    assert "name" in line_text(project / "morphologies/gripper.yaml", problem)
    built = project / "generated"  # only the valid motor-unit is: nothing of the bad module
    assert not built.exists() or sorted(p.name for p in built.iterdir()) == ["motor_unit"]
    assert not (tmp_path / "escaped").exists()
    assert path.is_file()


def test_every_name_in_a_description_is_an_identifier(tmp_path):
    d = original("rigid_arm")
    d["wires"][1]["name"] = "w b"
    only(problems_of(tmp_path, "rigid_arm", d), "wires[1].name", "not a usable name")


def test_two_files_with_the_same_module_name_are_refused(tmp_path):
    for name in ("motor_unit", "parallel_gripper"):
        shutil.copy(MORPHOLOGIES / f"{name}.yaml", tmp_path)
    shutil.copy(MORPHOLOGIES / "parallel_gripper.yaml", tmp_path / "gripper_copy.yaml")
    with pytest.raises(SpecError) as info:
        load_all(sorted(tmp_path.glob("*.yaml")), actuation=False)
    (problem,) = info.value.lines()
    assert f"{tmp_path}/parallel_gripper.yaml:" in problem and ": name: " in problem
    assert "also described by" in problem and "gripper_copy.yaml" in problem


# ----------------------------------------------------------------------------- file level


def test_a_key_written_twice_is_refused_with_both_lines(tmp_path):
    text = (MORPHOLOGIES / "rigid_arm.yaml").read_text().replace(
        "  damping_ratio:", "  damping_ratio: 1.0\n  damping_ratio:", 1)
    lines = problems_of(tmp_path, "rigid_arm", text)
    assert len(lines) == 1 and ": control.damping_ratio: key written twice (first on line " in (
        lines[0])
    first = int(re.search(r"first on line (\d+)", lines[0]).group(1))
    assert text.splitlines()[first - 1].strip() == "damping_ratio: 1.0"
    assert line_text(tmp_path / "rigid_arm.yaml", lines[0]).strip().startswith(
        "damping_ratio: 0.9")


@pytest.mark.parametrize(("content", "words", "line"), [
    (b"", "the file is empty", 1),
    (b"# only a comment\n", "the file is empty", 1),
    (b"# a list\n- name: x\n", "expected a mapping at the top", 2),
    (b"just text\n", "expected a mapping at the top", 1),
    (b"name: gripper\nkind: arm\ndescription: caf\xe9\n", "byte 0xE9 is not UTF-8", 3),
    (b"name: gripper\nkind: arm\ndescription: a\x00b\n", "is not allowed in YAML", 3),
    (b"name: " + b"[" * 5000, "YAML", 1),
])
def test_unreadable_files_are_one_line_with_its_line_number(tmp_path, content, words, line):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    problem = one_line(codegen(tmp_path, "check", "bad.yaml"))
    assert problem.startswith(f"bad.yaml:{line}: ") and words in problem, problem


def test_a_file_larger_than_any_description_is_refused_unread(tmp_path):
    path = tmp_path / "huge.yaml"
    with path.open("w") as f:
        f.write("name: huge\nkind: arm\nlinks:\n")
        for i in range(limits.MAX_FILE_BYTES // 40):
            f.write(f"  - {{name: l{i}, parent: base, pos: [0, 0, 0.01]}}\n")
    problem = one_line(codegen(tmp_path, "check", "huge.yaml"))
    assert f"at most {limits.MAX_FILE_BYTES} bytes" in problem


# ----------------------------------------------------------------------------- limits


def test_more_links_than_any_module_has(tmp_path):
    d = original("rigid_arm")
    d["links"] += [{"name": f"x{i}", "parent": "base", "pos": [0, 0, 0.01]}
                   for i in range(limits.MAX_LINKS)]
    lines = problems_of(tmp_path, "rigid_arm", d)
    assert len(lines) == 1, lines
    only(lines, "links", f"{limits.MAX_LINKS + 2} links; at most {limits.MAX_LINKS}")


@pytest.mark.parametrize(("where", "value"), [("pos", [0.0, 1000.0, 0.0]),
                                               ("com", [0.0, 0.0, -3.0])])
def test_a_kilometre_link_is_refused(tmp_path, where, value):
    d = original("rigid_arm")
    target = d["links"][1] if where == "pos" else d["links"][1]["mass"]
    target[where] = value
    path = "links[1].pos" if where == "pos" else "links[1].mass.com"
    only(problems_of(tmp_path, "rigid_arm", d), path, f"more than {limits.MAX_OFFSET_M} m")


def test_a_routing_point_beyond_the_limit_is_refused(tmp_path):
    d = original("rigid_arm")
    d["wires"][0]["path"][1]["pos"] = [5.0, 0.0, 0.0]
    only(problems_of(tmp_path, "rigid_arm", d), "wires[0].path[1].pos", "no module the")


def test_a_motor_unit_has_at_most_four_motors(tmp_path):
    d = original("motor_unit")
    d["motors"].append({"name": "m5", "can_id": 5, "sign": 1, "model": "RS00"})
    d["motor_arm_detacher"]["slots"][4]["motor"] = "m5"
    lines = problems_of(tmp_path, "motor_unit", d)
    assert len(lines) == 1, lines
    only(lines, "motors", "5 motors; at most 4")


def test_tension_beyond_the_wire_strength_is_refused(tmp_path):
    d = original("motor_unit")
    d["tension_limit_n"]["max"] = 5000.0
    only(problems_of(tmp_path, "motor_unit", d), "tension_limit_n.max",
         f"must be ≤ {limits.WIRE_STRENGTH_N}")


def test_a_peak_torque_the_motor_model_cannot_give(tmp_path):
    d = original("motor_unit")
    d["torque_limit_nm"]["peak"] = 20.0
    only(problems_of(tmp_path, "motor_unit", d), "torque_limit_nm.peak", "beyond the RS00's ±14")


def test_a_moving_link_without_a_mass_fails_check_not_only_generate(tmp_path):
    d = original("rigid_arm")
    del d["links"][1]["mass"]
    only(problems_of(tmp_path, "rigid_arm", d), "links[1].mass", "a moving link needs a mass")


def test_a_wire_that_moves_nothing_is_named(tmp_path):
    d = original("rigid_arm")
    d["wires"].append({"name": "w_idle", "slot": 4, "path": [{"link": "base", "pos": [0, 0, 0]},
                                                             {"link": "base", "pos": [0, 0, .1]}]})
    d["calibration"]["tension_n"]["w_idle"] = 5.0
    lines = problems_of(tmp_path, "rigid_arm", d)
    only(lines, "wires[3]", "wire 'w_idle' moves no master joint")


# ----------------------------------------------------------------------------- one cause, one line


@pytest.mark.parametrize(("edit", "path", "words"), [
    (lambda d: d["wires"][0].pop("name"), "wires[0].name", "missing required key"),
    (lambda d: d.update(masters=5), "masters", "expected a list"),
    (lambda d: d["masters"].extend({"name": f"x{k}", "type": "revolute", "range": [-1, 1]}
                                   for k in range(3)), "masters", "5 masters; at most 4"),
    (lambda d: d["links"][0].update(name=7), "links[0].name", "expected a non-empty string"),
])
def test_one_cause_gives_one_line(tmp_path, edit, path, words):
    d = original("rigid_arm")
    edit(d)
    lines = problems_of(tmp_path, "rigid_arm", d)
    assert len(lines) == 1, lines
    only(lines, path, words)


# ------------------------------------------------------------------- against the motor-unit


def test_cross_checks_against_the_motor_unit_name_the_line(tmp_path):
    d = original("rigid_arm")
    d["wires"][2]["slot"] = 5
    (problem,) = problems_of(tmp_path, "rigid_arm", d)
    assert ": wires[2].slot: slot 5 has no motor" in problem
    assert "slot" in line_text(tmp_path / "rigid_arm.yaml", problem)


def test_check_outside_morphologies_says_the_cross_checks_were_skipped(tmp_path):
    d = original("rigid_arm")
    d["wires"][2]["slot"] = 5  # no motor behind slot 5
    write(tmp_path, "my_arm", d)
    proc = codegen(tmp_path, "check", "my_arm.yaml")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ("my_arm.yaml: ok (motor-unit cross-checks skipped: no "
                                   "motor_unit.yaml beside it; give --motor-unit FILE)")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    dwd = subprocess.run([sys.executable, "-c", "from runtime.cli import main; raise SystemExit("
                          "main(['check', 'my_arm.yaml', '--motor-unit', "
                          f"{str(MORPHOLOGIES / 'motor_unit.yaml')!r}]))"],
                         cwd=tmp_path, capture_output=True, text=True, env=env)
    problem = one_line(dwd)  # `dwd check` passes --motor-unit to the generator's check
    assert problem.startswith("my_arm.yaml:") and ": wires[2].slot: slot 5 has no motor" in problem


def test_motor_unit_option_must_name_a_motor_unit(tmp_path):
    write(tmp_path, "my_arm", original("rigid_arm"))
    problem = one_line(codegen(tmp_path, "check", "my_arm.yaml", "--motor-unit", "my_arm.yaml"))
    assert "--motor-unit needs a motor_unit description, this is kind arm" in problem


# ----------------------------------------------------------------------------- fuzzed descriptions

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_JUNK = [None, True, 0, -1, 10**30, 1e9, -0.0, float("nan"), "", "x", "pi/0", "1e999", "base",
         [], [1], [0, 0, 0], [1e6, 0, 0], [[1]], {}, {"a": 1}, {"kg": 1}]


def _key_paths(node: object, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _key_paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _key_paths(v, (*path, i))
    return out


def _fuzz(tmp_path: Path, examples: int, actuation: bool) -> None:
    """Replace one value (or delete one key) of a shipped description: SpecError lines or ok."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    names = sorted(p.stem for p in MORPHOLOGIES.glob("*.yaml"))
    originals = {n: original(n) for n in names}
    shutil.copy(MORPHOLOGIES / "motor_unit.yaml", tmp_path / "motor_unit.yaml")

    @settings(max_examples=examples, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.sampled_from(names), st.data())
    def check(name: str, data: st.DataObject) -> None:
        d = copy.deepcopy(originals[name])
        path = data.draw(st.sampled_from([p for p in _key_paths(d) if p]))
        node = d
        for key in path[:-1]:
            node = node[key]
        if isinstance(node, dict) and data.draw(st.booleans()):
            del node[path[-1]]
        else:
            node[path[-1]] = data.draw(st.sampled_from(_JUNK))
        target = tmp_path / ("unit.yaml" if name == "motor_unit" else f"{name}.yaml")
        target.write_text(yaml.dump(d, Dumper=_DUMPER, sort_keys=False))
        try:
            load_all([target], actuation=actuation)
        except SpecError as exc:
            assert exc.lines() and all("\n" not in line for line in exc.lines())

    check()


def test_no_single_bad_value_crashes_validation(tmp_path):
    _fuzz(tmp_path, examples=200, actuation=False)


@pytest.mark.slow
def test_no_single_bad_value_crashes_validation_with_the_actuation_check(tmp_path):
    _fuzz(tmp_path, examples=300, actuation=True)
