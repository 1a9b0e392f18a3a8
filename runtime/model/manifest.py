"""A generated module's `manifest.json`, read and checked before its library is touched.

A manifest can be stale, foreign, edited or damaged; every key the loader
relies on is checked for its type here, so a bad one is one line naming the
key (`StaleModuleError`, "run `make generate`"), never a Python traceback.
What is checked against the outside world: the YAML's hash when the
description is beside the generated folder, the generator's (see
`runtime.core.provenance`), the ABI sizes of this machine.
"""

from __future__ import annotations

import ctypes
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from runtime.core import provenance
from runtime.core.errors import StaleModuleError

SCHEMA_VERSION = 2
REBUILD = "run `make generate`"
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_SHA256 = re.compile(r"[0-9a-f]{64}")
#: Largest input or output the runtime binds a buffer for (the biggest is a few hundred).
_MAX_ELEMENTS = 1 << 16


def read_manifest(folder: Path) -> dict:
    """The manifest of `generated/<module>/`, with every key the loader uses type-checked."""
    path = folder / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise StaleModuleError(f"{path}: no manifest; the module was never generated: "
                               f"{REBUILD}") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise StaleModuleError(f"{path}: unreadable manifest ({exc}); {REBUILD}") from None
    if not isinstance(manifest, dict):
        raise StaleModuleError(f"{path}: manifest is a JSON {type(manifest).__name__}, not an "
                               f"object; {REBUILD}")
    if manifest.get("schema") != SCHEMA_VERSION:
        raise StaleModuleError(f"{path}: manifest schema {manifest.get('schema')!r} but this "
                               f"runtime reads schema {SCHEMA_VERSION}; {REBUILD}")
    _check_shape(manifest, str(path))
    return manifest


def _check_shape(m: dict, where: str) -> None:
    def bad(key: str, what: str) -> StaleModuleError:
        return StaleModuleError(f"{where}: {key}: {what}; {REBUILD}")

    def need(value: Any, kind: type | tuple[type, ...], key: str) -> Any:
        if not isinstance(value, kind) or isinstance(value, bool):
            raise bad(key, f"expected {_kind(kind)}, got {_brief(value)}")
        return value

    module = need(m.get("module"), str, "module")
    if not _NAME.fullmatch(module):
        raise bad("module", f"{module!r} is not a module name")
    need(m.get("kind"), str, "kind")
    yaml_info = need(m.get("yaml"), dict, "yaml")
    need(yaml_info.get("file"), str, "yaml.file")
    need(yaml_info.get("sha256"), str, "yaml.sha256")
    need(m.get("generator_sha256"), str, "generator_sha256")
    gen = need(m.get("generator"), dict, "generator")
    need(gen.get("sources_sha256"), str, "generator.sources_sha256")
    need(gen.get("casadi_version"), str, "generator.casadi_version")
    flags = need(gen.get("cflags"), list, "generator.cflags")
    if not all(isinstance(f, str) for f in flags):
        raise bad("generator.cflags", "expected a list of strings")
    abi = need(m.get("abi"), dict, "abi")
    need(abi.get("int_bytes"), int, "abi.int_bytes")
    need(abi.get("real_bytes"), int, "abi.real_bytes")
    need(m.get("params"), dict, "params")
    library = m.get("library")
    if library is None:
        return
    need(library, str, "library")
    if not re.fullmatch(rf"lib{re.escape(module)}-[0-9a-f]{{16}}\.so", library):
        raise bad("library", f"{library!r} is not lib{module}-<hash>.so in this folder")
    if not _SHA256.fullmatch(need(m.get("library_sha256"), str, "library_sha256")):
        raise bad("library_sha256", "expected 64 hex digits")
    for name, sig in need(m.get("functions"), dict, "functions").items():
        if not _NAME.fullmatch(name):
            raise bad("functions", f"{name!r} is not a function name")
        need(sig, dict, f"functions.{name}")
        for side in ("inputs", "outputs"):
            for k, io in enumerate(need(sig.get(side), list, f"functions.{name}.{side}")):
                key = f"functions.{name}.{side}[{k}]"
                need(io, dict, key)
                need(io.get("name"), str, f"{key}.name")
                shape = need(io.get("shape"), list, f"{key}.shape")
                if (len(shape) != 2 or not all(isinstance(n, int) and not isinstance(n, bool)
                                               and n >= 0 for n in shape)
                        or shape[0] * shape[1] > _MAX_ELEMENTS):
                    raise bad(f"{key}.shape", f"expected [rows, columns], got {_brief(shape)}")
    feedback = m.get("step_feedback")
    if feedback is not None:
        need(feedback, dict, "step_feedback")
        if "step" not in m["functions"]:
            raise bad("step_feedback", "given without a 'step' function")


def check_current(folder: Path, manifest: Mapping[str, Any], sources: Path) -> None:
    """Refuse a build whose YAML or generator changed (when beside it) or whose ABI is foreign."""
    yaml_info = manifest["yaml"]
    yaml_path = sources / yaml_info["file"]
    if yaml_path.is_file() and provenance.file_sha256(yaml_path) != yaml_info["sha256"]:
        raise StaleModuleError(f"{folder}: stale: {yaml_info['file']} changed since this module "
                               f"was generated; {REBUILD}")
    gen = manifest["generator"]
    recorded = provenance.generator_sha256(gen["sources_sha256"], gen["casadi_version"],
                                           gen["cflags"])
    if recorded != manifest["generator_sha256"]:
        raise StaleModuleError(f"{folder}: generator_sha256 does not match the generator the "
                               f"manifest records (edited or damaged manifest); {REBUILD}")
    package = sources / provenance.GENERATOR_PACKAGE
    if package.is_dir() and provenance.sources_sha256(package) != gen["sources_sha256"]:
        raise StaleModuleError(f"{folder}: stale: the generator ({provenance.GENERATOR_PACKAGE}/)"
                               f" changed since this module was generated; {REBUILD}")
    abi = manifest["abi"]
    if (abi["int_bytes"], abi["real_bytes"]) != (ctypes.sizeof(ctypes.c_longlong),
                                                 ctypes.sizeof(ctypes.c_double)):
        raise StaleModuleError(f"{folder}: foreign build (int {abi['int_bytes']} B, real "
                               f"{abi['real_bytes']} B; this runtime needs 8 B and 8 B); "
                               f"{REBUILD}")


def _kind(kind: type | tuple[type, ...]) -> str:
    names = {dict: "an object", list: "a list", str: "a string", int: "an integer"}
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def _brief(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, str | int | float | type(None)) else (
        f"a {type(value).__name__}")
    return text if len(text) <= 40 else text[:37] + "..."
