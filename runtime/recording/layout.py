"""What the default blueprint is built from: the attached modules and the motors."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class ModuleLayout:
    name: str
    kind: str  # arm | end_effector
    masters: tuple[str, ...]
    wires: tuple[str, ...]
    motors: tuple[str, ...] = ()  # the motors that drive this module's wires (tab shows them)
    units: tuple[str, ...] = ()  # per master: rad or m (rad when not given)

    def unit(self, k: int) -> str:
        return self.units[k] if k < len(self.units) else "rad"


@dataclass(frozen=True, slots=True)
class RecordingLayout:
    modules: tuple[ModuleLayout, ...]
    motors: tuple[str, ...]

    @classmethod
    def build(cls, modules: Sequence[Mapping[str, Any]], motors: Sequence[str]) -> RecordingLayout:
        """From plain mappings {name, kind, masters, wires[, motors, units]}; raises
        ValueError naming the module and key that is wrong."""
        out = []
        for i, m in enumerate(modules):
            where = f"layout modules[{i}]"
            if not isinstance(m, Mapping):
                raise ValueError(f"{where}: must be a mapping, got {type(m).__name__}")
            missing = [k for k in ("name", "kind", "masters", "wires") if k not in m]
            if missing:
                raise ValueError(f"{where}: missing {', '.join(missing)}")
            out.append(ModuleLayout(
                _name(m["name"], f"{where}.name"), _name(m["kind"], f"{where}.kind"),
                _names(m["masters"], f"{where}.masters"), _names(m["wires"], f"{where}.wires"),
                _names(m.get("motors", ()), f"{where}.motors"),
                _units(m.get("units", ()), f"{where}.units")))
        names = [m.name for m in out]
        if len(set(names)) != len(names):
            raise ValueError(f"layout: module names repeat: {names}")
        return cls(tuple(out), _names(motors, "layout motors"))


def _name(v: Any, where: str) -> str:
    if not isinstance(v, str) or not v or "/" in v:
        raise ValueError(f"{where}: must be a non-empty name without '/', got {v!r}")
    return v


def _names(v: Any, where: str) -> tuple[str, ...]:
    if isinstance(v, str) or not isinstance(v, Sequence):
        raise ValueError(f"{where}: must be a list of names, got {v!r}")
    return tuple(_name(x, f"{where}[{i}]") for i, x in enumerate(v))


def _units(v: Any, where: str) -> tuple[str, ...]:
    units = _names(v, where)
    bad = [u for u in units if u not in ("rad", "m")]
    if bad:
        raise ValueError(f"{where}: a master's unit is rad or m, got {bad}")
    return units
