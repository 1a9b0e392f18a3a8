"""Loading a generated module: manifest checks, then ctypes bindings driven by the manifest.

A `CompiledModule` is immutable once loaded (library, dimensions, parameters);
what changes while running lives in a separate state object. Each generated
function gets preallocated numpy buffers and pointer arrays, so a call copies
its inputs into place and crosses into C once, with no allocation.
"""

from __future__ import annotations

import _ctypes
import ctypes
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from runtime.errors import StaleModuleError

SCHEMA_VERSION = 1
_REBUILD = "run `make generate`"
_real_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_longlong)


class GeneratedFunction:
    """One CasADi-generated C function with its own work memory and I/O buffers."""

    def __init__(self, lib: ctypes.CDLL, name: str, signature: dict, entry: str | None = None):
        """Bind `name` (sizes from `<name>_work`); `entry`: another symbol, same signature."""
        self.name = entry or name
        self.input_names = tuple(io["name"] for io in signature["inputs"])
        self.output_names = tuple(io["name"] for io in signature["outputs"])
        self.inputs = tuple(_buffer(io["shape"]) for io in signature["inputs"])
        self.outputs = tuple(_buffer(io["shape"]) for io in signature["outputs"])
        try:
            self._fn = getattr(lib, entry or name)
            work = getattr(lib, f"{name}_work")
        except AttributeError:
            raise StaleModuleError(
                f"library lacks function '{name}' named in its manifest; {_REBUILD}"
            ) from None
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work.argtypes = [_int_p] * 4
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(s) for s in sizes]) != 0:
            raise StaleModuleError(f"{name}_work failed; {_REBUILD}")
        n_arg, n_res, n_iw, n_w = (s.value for s in sizes)
        if n_arg < len(self.inputs) or n_res < len(self.outputs):
            raise StaleModuleError(
                f"'{name}' has fewer arguments than its manifest says; {_REBUILD}"
            )
        self._arg = (_real_p * n_arg)(*[b.ctypes.data_as(_real_p) for b in self.inputs])
        self._res = (_real_p * n_res)(*[b.ctypes.data_as(_real_p) for b in self.outputs])
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1), dtype=np.float64)
        # No argtypes: the arguments are prebuilt ctypes objects, so a call skips
        # ctypes' per-argument conversion (about 1.5 µs of a 3 µs call).
        self._fn.restype = ctypes.c_int
        mem = 0
        checkout = getattr(lib, f"{name}_checkout", None)
        if checkout is not None:
            checkout.restype = ctypes.c_int
            mem = checkout()
        self._call_args = (
            self._arg,
            self._res,
            ctypes.c_void_p(self._iw.ctypes.data),
            ctypes.c_void_p(self._w.ctypes.data),
            ctypes.c_int(mem),
        )
        self._incref = getattr(lib, f"{name}_incref", None)
        self._decref = getattr(lib, f"{name}_decref", None)
        if self._incref is not None:
            self._incref()

    def __call__(self, *args: Any) -> tuple[np.ndarray, ...]:
        """Copy inputs in, call C, return the output buffers (views: copy to keep them)."""
        if len(args) != len(self.inputs):
            raise TypeError(
                f"{self.name} takes {len(self.inputs)} inputs "
                f"({', '.join(self.input_names)}), got {len(args)}"
            )
        for buf, value in zip(self.inputs, args, strict=True):
            buf[...] = value
        self.call()
        return self.outputs

    def input(self, name: str) -> np.ndarray:
        """The preallocated buffer of one input: write into it, then `call()`."""
        return self.inputs[self.input_names.index(name)]

    def output(self, name: str) -> np.ndarray:
        return self.outputs[self.output_names.index(name)]

    def call(self) -> None:
        """Run on whatever the input buffers hold (the per-tick path: no copies, no checks)."""
        if self._fn(*self._call_args) != 0:
            raise FloatingPointError(f"generated function {self.name} reported failure")

    def release(self) -> None:
        if self._decref is not None:
            self._decref()
            self._decref = None


def _buffer(shape: Sequence[int]) -> np.ndarray:
    rows, cols = shape
    if cols == 1:
        return np.zeros(rows)
    return np.zeros((rows, cols), order="F")  # CasADi stores dense matrices column-major


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class CompiledModule:
    """A loaded module: its manifest parameters and its bound generated functions."""

    name: str
    kind: str
    folder: Path
    manifest: MappingProxyType
    functions: MappingProxyType = field(repr=False)
    _lib: ctypes.CDLL | None = field(repr=False, default=None)

    @property
    def params(self) -> dict:
        return self.manifest["params"]

    @property
    def n_masters(self) -> int:
        return len(self.params.get("masters", ()))

    @property
    def n_wires(self) -> int:
        return len(self.params.get("wires", ()))

    def __getitem__(self, name: str) -> GeneratedFunction:
        try:
            return self.functions[name]
        except KeyError:
            raise KeyError(
                f"module {self.name} has no generated function '{name}'; it has "
                f"{sorted(self.functions)}"
            ) from None

    @classmethod
    def load(cls, folder: str | Path, sources: str | Path | None = None) -> CompiledModule:
        """Open `generated/<module>/`, refusing stale, foreign or damaged builds.

        `sources` is the project folder the manifest's YAML path is relative to
        (default: two levels above the module folder); if the YAML is there and
        its hash differs from the manifest's, the build is stale.
        """
        folder = Path(folder)
        manifest = read_manifest(folder)
        check_current(folder, manifest, Path(sources) if sources else folder.parent.parent)
        lib = None
        functions: dict[str, GeneratedFunction] = {}
        if manifest.get("library"):
            lib = _open_library(folder, manifest)
            functions = {
                name: GeneratedFunction(lib, name, sig)
                for name, sig in manifest["functions"].items()
            }
            if manifest.get("step_feedback"):  # step + state fed back in C (the tick's path)
                functions["step_feedback"] = GeneratedFunction(
                    lib, "step", manifest["functions"]["step"], entry="step_feedback")
        return cls(
            manifest["module"],
            manifest["kind"],
            folder,
            MappingProxyType(manifest),
            MappingProxyType(functions),
            lib,
        )

    def close(self) -> None:
        """Release the generated functions and unload the library (safe twice)."""
        for fn in self.functions.values():
            fn.release()
        lib = self._lib
        if lib is not None:
            object.__setattr__(self, "_lib", None)
            object.__setattr__(self, "functions", MappingProxyType({}))
            _ctypes.dlclose(lib._handle)

    def __enter__(self) -> CompiledModule:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_manifest(folder: Path) -> dict:
    path = folder / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise StaleModuleError(
            f"{path}: no manifest; the module was never generated: {_REBUILD}"
        ) from None
    except (OSError, ValueError) as exc:
        raise StaleModuleError(f"{path}: unreadable manifest ({exc}); {_REBUILD}") from None
    if manifest.get("schema") != SCHEMA_VERSION:
        raise StaleModuleError(
            f"{path}: manifest schema {manifest.get('schema')} but this "
            f"runtime reads schema {SCHEMA_VERSION}; {_REBUILD}"
        )
    return manifest


def check_current(folder: Path, manifest: dict, sources: Path) -> None:
    yaml_info = manifest.get("yaml", {})
    yaml_path = sources / yaml_info.get("file", "")
    if (
        yaml_info.get("file")
        and yaml_path.is_file()
        and (file_sha256(yaml_path) != yaml_info.get("sha256"))
    ):
        raise StaleModuleError(
            f"{folder}: stale: {yaml_info['file']} changed since this module "
            f"was generated; {_REBUILD}"
        )
    abi = manifest.get("abi", {})
    if abi.get("int_bytes") != ctypes.sizeof(ctypes.c_longlong) or abi.get(
        "real_bytes"
    ) != ctypes.sizeof(ctypes.c_double):
        raise StaleModuleError(
            f"{folder}: foreign build (int {abi.get('int_bytes')} B, real "
            f"{abi.get('real_bytes')} B; this runtime needs 8 B and 8 B); "
            f"{_REBUILD}"
        )


def _open_library(folder: Path, manifest: dict) -> ctypes.CDLL:
    path = folder / manifest["library"]
    if not path.is_file():
        raise StaleModuleError(f"{path}: library named in the manifest is missing; {_REBUILD}")
    try:
        lib = ctypes.CDLL(str(path.resolve()))
    except OSError as exc:
        raise StaleModuleError(f"{path}: cannot load ({exc}); {_REBUILD}") from None
    try:
        int_bytes, real_bytes = lib.dwd_int_bytes(), lib.dwd_real_bytes()
        lib.dwd_module.restype = ctypes.c_char_p
        module = lib.dwd_module().decode()
    except AttributeError:
        raise StaleModuleError(f"{path}: not a dwd module library; {_REBUILD}") from None
    abi = manifest["abi"]
    if (int_bytes, real_bytes) != (abi["int_bytes"], abi["real_bytes"]):
        raise StaleModuleError(
            f"{path}: foreign library (int {int_bytes} B, real {real_bytes} B "
            f"but the manifest says {abi['int_bytes']} B, "
            f"{abi['real_bytes']} B); {_REBUILD}"
        )
    if module != manifest["module"]:
        raise StaleModuleError(
            f"{path}: library of module '{module}', manifest of '{manifest['module']}'; {_REBUILD}"
        )
    return lib
