"""What `dwd check` and `make generate` verify, file by file: one bad file spoils no other.

Per body module, in the order things depend on each other: the motors behind
its slots (read even from a file whose schema is wrong, so the real blocker
comes first), its keys, the motor-unit's limits, actuation, the calibration
hold, and — with the motor-unit known — the checks attach makes on the robot
(`runtime.control.stability`: every rest pose held, the loop stable) at the default
rate or the rates asked for. A motor-unit with problems fails every module
that depends on it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from dwd_codegen.errors import Problem, SpecError
from runtime.control.stability import DEFAULT_RATE_HZ

# Messages about what everything else in a file depends on: reported first within a file
_FIRST = ("slot ", "unknown master", "unknown motor", "unknown link", "unknown parent")


def shown(path: Path) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(path) if rel.startswith("..") else rel


@dataclass
class Checked:
    """What the checks found: the usable specs, each bad file's problems, report lines."""

    specs: list = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # modules with no motor-unit to check

    @property
    def bad_files(self) -> list[str]:
        return list(dict.fromkeys(p.file for p in self.problems))


def check_files(paths: list[Path], motor_unit: Path | None = None,
                rates_hz: list[float] | None = None, loop: bool = True,
                loop_for: set[str] | None = None, actuation: bool = True) -> Checked:
    """Check every file; `loop`: run attach's checks (at `rates_hz`, default the runtime's).

    `loop_for`: only the modules of these names get attach's checks (the others were
    checked when they were built); None: all. `actuation`: False checks the keys only.
    """
    from dwd_codegen import spec as spec_mod

    out = Checked()
    loaded: dict[str, object] = {}
    raw_problems: dict[str, list[Problem]] = {}
    extra = [motor_unit] if motor_unit and motor_unit.resolve() not in {
        p.resolve() for p in paths} else []
    for path in [*paths, *extra]:
        try:
            loaded[shown(path)] = spec_mod.load(shown(path))
        except SpecError as exc:
            raw_problems[shown(path)] = exc.problems
    explicit = _explicit_unit(motor_unit, loaded, out.problems)
    units = _units_by_folder(loaded, raw_problems, out.problems, explicit)
    for path in paths:
        source = shown(path)
        folder = path.resolve().parent
        unit = explicit if motor_unit else units.get(folder)
        spec = loaded.get(source)
        if source in raw_problems:
            first = _slots_of_raw(path, unit) if isinstance(unit, spec_mod.MotorUnitSpec) else []
            out.problems += _ordered(first + [p for p in raw_problems[source]
                                              if (p.path, p.message) not in
                                              {(f.path, f.message) for f in first}])
            continue
        if isinstance(spec, spec_mod.MotorUnitSpec):
            if spec is not explicit or motor_unit in paths:
                out.specs.append(spec)
            continue
        if unit is False and motor_unit:
            continue  # --motor-unit's own problem says why: this module waits for it
        if unit is False:
            out.problems.append(Problem(source, "(motor-unit)", "the motor_unit.yaml beside it "
                                        "has problems (above); fix it first"))
            continue
        problems = _module_problems(spec, unit, actuation)
        if not problems and loop and isinstance(unit, spec_mod.MotorUnitSpec) and (
                loop_for is None or spec.name in loop_for):
            lines, problems = _attach_checks(spec, unit, loaded, rates_hz)
            out.lines += lines
        if problems:
            out.problems += _ordered(problems)
            continue
        if unit is None and not motor_unit:
            out.skipped.append(source)
        out.specs.append(spec)
    out.problems += _same_names(out.specs)
    bad = set(out.bad_files)
    out.specs = [s for s in out.specs if s.source not in bad]
    return out


def _module_problems(spec, unit, actuation: bool = True) -> list[Problem]:
    from dwd_codegen import spec as spec_mod
    from dwd_codegen.actuation import check_actuation
    from dwd_codegen.calibration_check import check_calibration
    from dwd_codegen.checks import check_against_motor_unit
    from dwd_codegen.model import build

    problems: list[Problem] = []
    if isinstance(unit, spec_mod.MotorUnitSpec):
        problems += check_against_motor_unit(spec, unit)
    if not actuation:
        return problems
    model = build(spec)
    problems += check_actuation(spec, model)
    if problems:
        return problems  # a master no wire moves cannot be calibrated or held either
    return problems + check_calibration(spec, model, unit or None)


def _attach_checks(spec, unit, loaded: dict, rates_hz: list[float] | None
                   ) -> tuple[list[str], list[Problem]]:
    from dwd_codegen.rate_check import check_module_rates

    arms = [s for s in loaded.values() if getattr(s, "kind", None) == "arm"
            and s.ee_mount is not None]
    ee_slot = arms[0].ee_mount.wire_slot if arms else next(
        s for s, motor in unit.slots if motor is not None)
    return check_module_rates(spec, unit, ee_slot, rates_hz or [DEFAULT_RATE_HZ])


def _explicit_unit(motor_unit: Path | None, loaded: dict, problems: list[Problem]):
    from dwd_codegen import spec as spec_mod

    if not motor_unit:
        return None
    found = loaded.get(shown(motor_unit))
    if found is None:
        return False
    if not isinstance(found, spec_mod.MotorUnitSpec):
        problems.append(Problem(shown(motor_unit), "kind", "--motor-unit needs a motor_unit "
                                f"description, this is kind {found.kind}",
                                found.line_of("kind")))
        return False
    return found


def _units_by_folder(loaded: dict, raw_problems: dict, problems: list[Problem],
                     explicit) -> dict:
    """folder → its motor-unit (a loaded one, else its motor_unit.yaml; False: unreadable)."""
    from dwd_codegen import spec as spec_mod

    units: dict = {}
    for source, s in loaded.items():
        if isinstance(s, spec_mod.MotorUnitSpec) and s is not explicit:
            folder = Path(source).resolve().parent
            if folder in units:
                problems.append(Problem(source, "kind", "a second motor-unit in this folder "
                                        f"(also {units[folder].source}); keep one, or check "
                                        "modules with --motor-unit FILE", s.line_of("kind")))
            else:
                units[folder] = s
    for source in [*loaded, *raw_problems]:
        folder = Path(source).resolve().parent
        beside = folder / "motor_unit.yaml"
        if folder in units or not beside.is_file():
            continue
        if shown(beside) in raw_problems:
            units[folder] = False  # reported as that file's own problems
            continue
        if shown(beside) in loaded:
            continue  # a body module named motor_unit.yaml: reported by its own checks
        try:
            units[folder] = spec_mod.load(shown(beside))
        except SpecError as exc:
            units[folder] = False
            problems += exc.problems
    return units


def _slots_of_raw(path: Path, unit) -> list[Problem]:
    """Slots without a motor, read from a file whose keys have problems of their own."""
    from dwd_codegen import reading, yaml_lines

    try:
        _, data = reading.read(path, shown(path))
    except SpecError:
        return []
    if not isinstance(data, dict):
        return []
    found = []
    wires = data.get("wires")
    for i, w in enumerate(wires if isinstance(wires, list) else []):
        if isinstance(w, dict) and isinstance(w.get("slot"), int):
            found.append((f"wires[{i}].slot", w["slot"]))
    mount = data.get("ee_mount")
    if isinstance(mount, dict) and isinstance(mount.get("wire_slot"), int):
        found.append(("ee_mount.wire_slot", mount["wire_slot"]))
    driven = sorted(s for s, m in unit.slots if m is not None)
    return [Problem(shown(path), where, f"slot {slot} has no motor in {unit.source}; driven "
                    f"slots are {driven}", yaml_lines.line_of(data, where))
            for where, slot in found if unit.motor_of_slot(slot) is None]


def _ordered(problems: list[Problem]) -> list[Problem]:
    """What the rest depends on (a missing motor, slot, master or link) first, else as found."""
    return sorted(problems, key=lambda p: not p.message.startswith(_FIRST))


def _same_names(specs: list) -> list[Problem]:
    """Two descriptions of one name would build into the same generated/<name>/."""
    first: dict[str, object] = {}
    problems = []
    for s in specs:
        if s.name in first:
            problems.append(Problem(s.source, "name", f"module '{s.name}' is also described by "
                                    f"{first[s.name].source}; each description needs its own "
                                    f"name (it names generated/{s.name}/)", s.line_of("name")))
        else:
            first[s.name] = s
    return problems
