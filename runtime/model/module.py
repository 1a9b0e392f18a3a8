"""Loading a generated module: manifest checks, then ctypes bindings driven by the manifest.

Model and data, as MuJoCo's mjModel/mjData: a `CompiledModule` is immutable
once loaded (library, signatures, typed parameters). Each user of a function
`bind()`s it and gets a `Binding` with its own preallocated numpy buffers,
work memory and pointer arrays, so a call writes its inputs in place and
crosses into C once, with no allocation. Two bindings share nothing; after
the module is closed every binding refuses to run (`ModuleUnloaded`) instead
of calling into unmapped code.
"""

from __future__ import annotations

import _ctypes
import ctypes
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from runtime.core.errors import ConfigError, DwdError, StaleModuleError
from runtime.core.provenance import file_sha256
from runtime.model.manifest import REBUILD as _REBUILD
from runtime.model.manifest import check_current, read_manifest
from runtime.model.params import BodyParams
from runtime.motors.config import MotorUnitConfig

_real_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_longlong)


class _Library:
    """The dlopen handle of one module library, shared by its functions and their bindings.

    Every bound call checks `open` first, so a call after unload raises a
    one-line error instead of jumping into unmapped memory.
    """

    __slots__ = ("cdll", "name", "open")

    def __init__(self, cdll: ctypes.CDLL, name: str) -> None:
        self.cdll, self.name, self.open = cdll, name, True

    def close(self) -> None:
        if self.open:
            self.open = False
            _ctypes.dlclose(self.cdll._handle)


class ModuleUnloaded(DwdError):
    """A call into a module whose library was unloaded (it was detached)."""


class GeneratedFunction:
    """One CasADi-generated C function as the library has it: signature and entry point.

    Immutable and shared by everything that uses the module. `bind()` gives a
    `Binding` with its own buffers and work memory (one per module state);
    calling the function directly binds afresh and returns copies (tests,
    calibration — not the per-tick path).
    """

    def __init__(self, lib: _Library, name: str, signature: dict, entry: str | None = None):
        """Bind `name` (sizes from `<name>_work`); `entry`: another symbol, same signature."""
        self.name = entry or name
        self._lib = lib
        self.input_names = tuple(io["name"] for io in signature["inputs"])
        self.output_names = tuple(io["name"] for io in signature["outputs"])
        self.input_shapes = tuple(tuple(io["shape"]) for io in signature["inputs"])
        self.output_shapes = tuple(tuple(io["shape"]) for io in signature["outputs"])
        cdll = lib.cdll
        try:
            self._fn = getattr(cdll, entry or name)
            work = getattr(cdll, f"{name}_work")
        except AttributeError:
            raise StaleModuleError(
                f"library lacks function '{name}' named in its manifest; {_REBUILD}"
            ) from None
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work.argtypes = [_int_p] * 4
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(s) for s in sizes]) != 0:
            raise StaleModuleError(f"{name}_work failed; {_REBUILD}")
        self.n_arg, self.n_res, self.n_iw, self.n_w = (s.value for s in sizes)
        if self.n_arg < len(self.input_names) or self.n_res < len(self.output_names):
            raise StaleModuleError(
                f"'{name}' has fewer arguments than its manifest says; {_REBUILD}"
            )
        _check_signature(lib, name, self.input_shapes, self.output_shapes)
        # No argtypes: the arguments are prebuilt ctypes objects, so a call skips
        # ctypes' per-argument conversion (about 1.5 µs of a 3 µs call).
        self._fn.restype = ctypes.c_int
        self._checkout = getattr(cdll, f"{name}_checkout", None)
        self._release = getattr(cdll, f"{name}_release", None)
        if self._checkout is not None:
            self._checkout.restype = ctypes.c_int
        self._incref = getattr(cdll, f"{name}_incref", None)
        self._decref = getattr(cdll, f"{name}_decref", None)
        if self._incref is not None:
            self._incref()

    def bind(self) -> Binding:
        """Fresh buffers, work memory and pointer arrays for one user of this function."""
        if not self._lib.open:
            raise ModuleUnloaded(f"{self._lib.name}: cannot bind {self.name}: the module was "
                                 "unloaded (detached); attach it again")
        return Binding(self)

    def __call__(self, *args: Any) -> tuple[np.ndarray, ...]:
        """Evaluate once on fresh buffers; the outputs are the caller's to keep."""
        return self.bind()(*args)

    def release(self) -> None:
        if self._decref is not None and self._lib.open:
            self._decref()
        self._decref = None


class Binding:
    """A function's own input/output buffers and work memory: the data side of one call site.

    The per-tick path writes the input buffers in place and calls `call()`:
    no copies, no allocation, one check that the library is still loaded.
    """

    def __init__(self, fn: GeneratedFunction) -> None:
        self.function = fn
        self.name = fn.name
        self.input_names, self.output_names = fn.input_names, fn.output_names
        self.inputs = tuple(_buffer(s) for s in fn.input_shapes)
        self.outputs = tuple(_buffer(s) for s in fn.output_shapes)
        self._lib = fn._lib
        self._arg = (_real_p * fn.n_arg)(*[b.ctypes.data_as(_real_p) for b in self.inputs])
        self._res = (_real_p * fn.n_res)(*[b.ctypes.data_as(_real_p) for b in self.outputs])
        self._iw = np.zeros(max(fn.n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(fn.n_w, 1), dtype=np.float64)
        self._mem = fn._checkout() if fn._checkout is not None else 0
        self._fn = fn._fn
        self._call_args = (
            self._arg,
            self._res,
            ctypes.c_void_p(self._iw.ctypes.data),
            ctypes.c_void_p(self._w.ctypes.data),
            ctypes.c_int(self._mem),
        )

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
        """Run on whatever the input buffers hold (the per-tick path: no copies)."""
        if not self._lib.open:
            raise ModuleUnloaded(f"{self._lib.name}: {self.name} called after the module was "
                                 "unloaded (detached); attach it again")
        if self._fn(*self._call_args) != 0:
            raise GeneratedCallFailed(f"{self._lib.name}: generated function {self.name} "
                                      "reported failure")

    def __del__(self) -> None:
        release = self.function._release
        if release is not None and self._lib.open:
            release(self._mem)


class GeneratedCallFailed(DwdError):
    """A generated function returned non-zero (CasADi reports no reason)."""


def _buffer(shape: Sequence[int]) -> np.ndarray:
    rows, cols = shape
    if cols == 1:
        return np.zeros(rows)
    return np.zeros((rows, cols), order="F")  # CasADi stores dense matrices column-major


@dataclass(frozen=True)
class CompiledModule:
    """A loaded module: its manifest, typed parameters and generated functions (the model).

    Immutable: nothing here changes while the module runs. What does (l0, q̂,
    the integrator, the state) lives in a `ControlStep` made from it, with
    buffers of its own. `close()` unloads the library; every binding made from
    it then refuses to run.
    """

    name: str
    kind: str
    folder: Path
    manifest: MappingProxyType
    functions: MappingProxyType = field(repr=False)
    body: BodyParams | None = field(repr=False, default=None)  # arms and end-effectors
    unit: MotorUnitConfig | None = field(repr=False, default=None)  # the motor-unit
    _lib: _Library | None = field(repr=False, default=None)

    @property
    def params(self) -> dict:
        """The manifest's raw `params` (the simulator and tools; the runtime uses `body`)."""
        return self.manifest["params"]

    @property
    def n_masters(self) -> int:
        return 0 if self.body is None else len(self.body.masters)

    @property
    def n_wires(self) -> int:
        return 0 if self.body is None else len(self.body.wires)

    @property
    def closed(self) -> bool:
        return self._lib is None or not self._lib.open

    def __getitem__(self, name: str) -> GeneratedFunction:
        try:
            return self.functions[name]
        except KeyError:
            state = "it was unloaded" if self._lib is not None and not self._lib.open else (
                f"it has {sorted(self.functions)}")
            raise KeyError(f"module {self.name} has no generated function '{name}'; "
                           f"{state}") from None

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
        kind = manifest.get("kind")
        where = str(folder / "manifest.json")
        body = unit = None
        if kind == "motor_unit":
            try:
                unit = MotorUnitConfig.from_params(manifest.get("params") or {})
            except ConfigError as exc:
                raise StaleModuleError(f"{where}: {exc}; {_REBUILD}") from None
        elif kind in ("arm", "end_effector"):
            body = BodyParams.from_params(manifest.get("params"), kind, where)
            if not manifest.get("library"):
                raise StaleModuleError(f"{where}: a {kind} needs a library and the manifest "
                                       f"names none; {_REBUILD}")
        else:
            raise StaleModuleError(f"{where}: unknown module kind {kind!r}; {_REBUILD}")
        lib = None
        functions: dict[str, GeneratedFunction] = {}
        if manifest.get("library"):
            lib = _Library(_open_library(folder, manifest), str(manifest["module"]))
            try:
                functions = {
                    name: GeneratedFunction(lib, name, sig)
                    for name, sig in manifest["functions"].items()
                }
                if manifest.get("step_feedback"):  # step + state fed back in C (the tick's path)
                    functions["step_feedback"] = GeneratedFunction(
                        lib, "step", manifest["functions"]["step"], entry="step_feedback")
            except BaseException:
                lib.close()
                raise
        return cls(
            manifest["module"],
            kind,
            folder,
            MappingProxyType(manifest),
            MappingProxyType(functions),
            body,
            unit,
            lib,
        )

    def close(self) -> None:
        """Release the generated functions and unload the library (safe twice).

        Bindings made from this module stay as Python objects but refuse to
        call into the unloaded code (`ModuleUnloaded`).
        """
        lib = self._lib
        if lib is None or not lib.open:
            return
        for fn in self.functions.values():
            fn.release()
        object.__setattr__(self, "functions", MappingProxyType({}))
        lib.close()

    def __enter__(self) -> CompiledModule:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_library(folder: Path, manifest: Mapping[str, Any]) -> ctypes.CDLL:
    """dlopen the library, only once its bytes are the ones the build recorded.

    A truncated or overwritten library must never reach dlopen: the dynamic
    loader maps it and faults (SIGBUS) on the missing pages, killing the process.
    """
    path = folder / manifest["library"]
    if not path.is_file():
        raise StaleModuleError(f"{path}: library named in the manifest is missing; {_REBUILD}")
    try:
        digest = file_sha256(path)
    except OSError as exc:
        raise StaleModuleError(f"{path}: cannot read ({exc.strerror}); {_REBUILD}") from None
    if digest != manifest["library_sha256"]:
        raise StaleModuleError(f"{path}: damaged: its sha256 is not the one the build recorded "
                               f"(truncated or overwritten); {_REBUILD}")
    try:
        # PyDLL: calls keep the GIL. A step takes microseconds; releasing the GIL for it
        # means waiting up to a switch interval (5 ms) to get it back from any busy thread.
        lib = ctypes.PyDLL(str(path.resolve()))
    except OSError as exc:
        raise StaleModuleError(f"{path}: cannot load ({exc}); {_REBUILD}") from None
    try:
        _check_library(path, lib, manifest)
    except BaseException:
        _ctypes.dlclose(lib._handle)
        raise
    return lib


def _check_library(path: Path, lib: ctypes.CDLL, manifest: Mapping[str, Any]) -> None:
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


def _check_signature(lib: _Library, name: str, inputs: Sequence[tuple[int, ...]],
                     outputs: Sequence[tuple[int, ...]]) -> None:
    """The manifest's shapes must be the library's own (`<name>_sparsity_in/out`), dense.

    The bindings allocate buffers from the manifest's shapes; a shape smaller
    than the C code writes would corrupt memory on the first call.
    """
    cdll = lib.cdll
    for side, shapes in (("in", inputs), ("out", outputs)):
        try:
            count = getattr(cdll, f"{name}_n_{side}")
            sparsity = getattr(cdll, f"{name}_sparsity_{side}")
        except AttributeError:
            raise StaleModuleError(f"{lib.name}: '{name}' has no {name}_sparsity_{side}; "
                                   f"{_REBUILD}") from None
        count.restype, count.argtypes = ctypes.c_longlong, []
        sparsity.restype, sparsity.argtypes = _int_p, [ctypes.c_longlong]
        n = count()
        if n != len(shapes):
            raise StaleModuleError(f"{lib.name}: '{name}' has {n} {side}puts but its manifest "
                                   f"lists {len(shapes)}; {_REBUILD}")
        for i, shape in enumerate(shapes):
            sp = sparsity(i)
            if not sp:
                raise StaleModuleError(f"{lib.name}: '{name}' gives no sparsity for {side}put "
                                       f"{i}; {_REBUILD}")
            rows, cols, dense = sp[0], sp[1], sp[2]
            if (rows, cols) != tuple(shape) or dense != 1:
                what = f"{rows}x{cols}" + ("" if dense == 1 else " sparse")
                raise StaleModuleError(f"{lib.name}: '{name}' {side}put {i} is {what} in the "
                                       f"library but {shape[0]}x{shape[1]} dense in the "
                                       f"manifest; {_REBUILD}")
