"""`dwd new arm|end_effector NAME`: a commented description that passes `dwd check` and attaches.

The first step of adding a morphology: a working module to edit, rather than
a blank page. The templates are the tests' own modules (tests/data/modules/
one_dof_arm.yaml and hook.yaml; a test keeps them equal), so what they claim is
what the tests verify.
"""

from __future__ import annotations

import re
from pathlib import Path

from dwd_codegen.errors import Problem, SpecError

TEMPLATES = Path(__file__).resolve().parent / "templates"
KINDS = ("arm", "end_effector")


def template(kind: str) -> str:
    return (TEMPLATES / f"{kind}.yaml").read_text()


def write_new(kind: str, name: str, folder: Path) -> Path:
    """Write folder/NAME.yaml from the template; SpecError if the name or the file is wrong."""
    where = f"dwd new {kind} {name}"
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise SpecError([Problem(where, "NAME", f"'{name}' is not a module name: letters, "
                                 "digits and _, not starting with a digit (it names "
                                 "generated/<name>/ and C symbols)")])
    path = folder / f"{name}.yaml"
    if path.exists():
        raise SpecError([Problem(str(path), "(file)", "already exists; choose another NAME "
                                 "or remove the file")])
    if not folder.is_dir():
        raise SpecError([Problem(str(folder), "(folder)", "no such folder; run from the "
                                 "project's top folder or give --folder")])
    path.write_text(template(kind).replace("NAME", name))
    return path
