"""The generated modules the robot can load, read from `generated/` when they are asked for.

Nothing is cached: a module generated while `dwd run` is running (a new YAML
and `make generate` in another terminal) can be attached at once, and a
module regenerated since it was last attached loads its new library (the
library file name carries the content hash, so dlopen cannot hand back the
old image).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from runtime.core.errors import DwdError, RefusedCommand, StaleModuleError
from runtime.model.module import CompiledModule

BODY_KINDS = ("arm", "end_effector")  # what attaches (the motor-unit is the robot's own)


@dataclass(frozen=True, slots=True)
class Entry:
    name: str
    kind: str
    status: str  # "ok" or the one-line reason it would be refused


class Catalog:
    """`generated/` as the operator sees it: names, kinds, whether each would load."""

    def __init__(self, generated: Path) -> None:
        self.generated = Path(generated)

    def names(self) -> list[str]:
        if not self.generated.is_dir():
            return []
        return sorted(p.name for p in self.generated.iterdir()
                      if (p / "manifest.json").is_file())

    def kinds(self) -> dict[str, str]:
        """name -> kind (arm, end_effector, motor_unit) from the manifests, nothing loaded."""
        return {name: _kind(self.generated / name) for name in self.names()}

    def entries(self) -> list[Entry]:
        """Every generated module with its kind and whether it loads now (loads each once)."""
        out = []
        for name in self.names():
            kind = _kind(self.generated / name)
            try:
                with CompiledModule.load(self.generated / name):
                    status = "ok"
            except DwdError as exc:
                status = f"REFUSED {exc}"
            out.append(Entry(name, kind, status))
        return out

    def load(self, name: str) -> CompiledModule:
        """Load `name` now; unknown or stale modules are refused with what to do."""
        if not name.isidentifier():
            raise RefusedCommand(f"{name!r} is not a module name")
        folder = self.generated / name
        if not (folder / "manifest.json").is_file():
            known = ", ".join(n for n, kind in self.kinds().items() if kind in BODY_KINDS)
            raise RefusedCommand(f"unknown module {name!r} (can be attached: {known or 'none'});"
                                 " describe it in morphologies/ and run `make generate`")
        try:
            return CompiledModule.load(folder)
        except StaleModuleError as exc:
            raise RefusedCommand(f"cannot load {name}: {exc}") from None

    def motor_unit(self) -> CompiledModule:
        try:
            return CompiledModule.load(self.generated / "motor_unit")
        except StaleModuleError as exc:
            raise StaleModuleError(f"the motor-unit: {exc}") from None


def _kind(folder: Path) -> str:
    try:
        return str(json.loads((folder / "manifest.json").read_text()).get("kind", "?"))
    except (OSError, ValueError, AttributeError):
        return "?"
