"""What a generated module was built from, as hashes both the build and the loader compute.

The build records the generator's parts in the manifest (`generator`:
sources hash, CasADi version, compiler flags) and their combined hash
(`generator_sha256`), which decides whether a module must be rebuilt. The
loader, which must not import the generator, recomputes the combination from
the recorded parts (a manifest whose hash does not match what it records was
edited or damaged) and, when the generator's sources sit beside the generated
folder as in a source checkout, their hash too (a module built by another
generator is stale).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

#: The generator package, relative to the project folder.
GENERATOR_PACKAGE = "dwd_codegen"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sources_sha256(package: Path) -> str:
    """Hash of a package's Python sources: every `*.py` file's name and bytes, in name order."""
    h = hashlib.sha256()
    for path in sorted(package.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def generator_sha256(sources: str, casadi_version: str, cflags: Sequence[str]) -> str:
    """The generator's identity: its sources, the CasADi that generated the C, the C flags."""
    h = hashlib.sha256()
    for part in (sources, casadi_version, " ".join(cflags)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()
