"""Generate, compile and describe one module: C source, hashed shared library, manifest.json.

A module is rebuilt only when its YAML or the generator itself changed (the
manifest records both hashes). The library's file name carries the hash of its
C source, because dlopen hands back the old image for a path it loaded before.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from dwd_codegen.control import FEEDBACK, STEP_INPUTS, STEP_OUTPUTS
from dwd_codegen.errors import BuildError
from dwd_codegen.functions import module_functions
from dwd_codegen.manifest_params import module_params, motor_unit_params
from dwd_codegen.mjcf import write_fragment
from dwd_codegen.model import build
from dwd_codegen.spec import MotorUnitSpec, Spec
from runtime.core import provenance

#: 2: the manifest records the library's sha256 and the generator's parts
SCHEMA_VERSION = 2
# -Bsymbolic: calls inside the library bind to its own symbols. Without it the
# `step` that `step_feedback` calls resolves to glibc's regexp `step()` first.
CFLAGS = ("-O3", "-shared", "-fPIC", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY",
          "-fno-math-errno", "-Wl,-Bsymbolic")
_C_INT, _C_REAL, _INT_BYTES, _REAL_BYTES = "long long int", "double", 8, 8


def generator_parts() -> dict:
    """What the generator is: its own sources' hash, CasADi's version, the compiler flags."""
    return {"sources_sha256": provenance.sources_sha256(Path(__file__).parent),
            "casadi_version": ca.__version__, "cflags": list(CFLAGS)}


def generator_sha256() -> str:
    """The generator's identity, as recorded in every manifest (`runtime.core.provenance`)."""
    parts = generator_parts()
    return provenance.generator_sha256(parts["sources_sha256"], parts["casadi_version"],
                                       parts["cflags"])


@dataclass(frozen=True)
class Pending:
    """A module whose C source is written and whose library still has to be compiled."""

    spec: Spec
    folder: Path
    source: Path | None
    library: Path | None
    manifest: dict
    codegen_s: float  # model + C generation time


def is_current(spec: Spec, folder: Path, generator: str) -> bool:
    path = folder / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if (manifest.get("schema") != SCHEMA_VERSION
            or manifest.get("yaml", {}).get("sha256") != spec.yaml_sha256
            or manifest.get("generator_sha256") != generator):
        return False
    lib = manifest.get("library")
    return lib is None or (folder / lib).is_file()


def _signature(f: ca.Function) -> dict:
    def io(n: int, name, sparsity) -> list[dict]:
        return [{"name": name(i), "shape": [sparsity(i).size1(), sparsity(i).size2()]}
                for i in range(n)]
    return {"inputs": io(f.n_in(), f.name_in, f.sparsity_in),
            "outputs": io(f.n_out(), f.name_out, f.sparsity_out)}


def _abi_footer(module: str) -> str:
    """Extra exported symbols the loader checks against the manifest (sizes, identity)."""
    return (
        "\n/* dwd: ABI sizes and identity, checked by the runtime loader */\n"
        "CASADI_SYMBOL_EXPORT int dwd_int_bytes(void) { return (int)sizeof(casadi_int); }\n"
        "CASADI_SYMBOL_EXPORT int dwd_real_bytes(void) { return (int)sizeof(casadi_real); }\n"
        f'CASADI_SYMBOL_EXPORT const char* dwd_module(void) {{ return "{module}"; }}\n')


def _feedback_footer(step_fn: ca.Function) -> str:
    """`step_feedback`: `step`, then q̂, the integrator and f_ref copied into next tick's inputs.

    Doing the copy in C saves the runtime numpy copies per tick; the pointer
    arrays are the caller's own writable buffers.
    """
    lines = ["\n/* dwd: step with its state fed back in place, for the runtime's tick */",
             "CASADI_SYMBOL_EXPORT int step_feedback(const casadi_real** arg, casadi_real** res, "
             "casadi_int* iw, casadi_real* w, int mem) {",
             "  casadi_int i;",
             "  int rc = step(arg, res, iw, w, mem);",
             "  if (rc) return rc;"]
    for out_name, in_name in FEEDBACK.items():
        res_k, arg_k = STEP_OUTPUTS.index(out_name), STEP_INPUTS.index(in_name)
        n = step_fn.numel_out(res_k)
        if n != step_fn.numel_in(arg_k):
            raise BuildError(f"step feedback {out_name} -> {in_name}: {n} values into "
                             f"{step_fn.numel_in(arg_k)}")
        lines.append(f"  for (i = 0; i < {n}; ++i) "
                     f"((casadi_real*)arg[{arg_k}])[i] = res[{res_k}][i];")
    lines += ["  return 0;", "}", ""]
    return "\n".join(lines)


def prepare(spec: Spec, folder: Path, generator: str, yaml_rel: str) -> Pending:
    """Build the model, write the C source and the manifest draft (no compiling yet)."""
    started = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    manifest = {
        "schema": SCHEMA_VERSION, "module": spec.name, "kind": spec.kind,
        "yaml": {"file": yaml_rel, "sha256": spec.yaml_sha256},
        "generator_sha256": generator, "generator": generator_parts(),
        "casadi_version": ca.__version__,
        "abi": {"int_bytes": _INT_BYTES, "real_bytes": _REAL_BYTES,
                "casadi_int": _C_INT, "casadi_real": _C_REAL},
        "library": None, "library_sha256": None, "c_source": None, "functions": {},
    }
    if isinstance(spec, MotorUnitSpec):
        manifest["params"] = motor_unit_params(spec)
        return Pending(spec, folder, None, None, manifest, time.perf_counter() - started)
    model = build(spec)  # the description was validated, actuation included (dwd_codegen.checking)
    functions = module_functions(spec, model)
    cg = ca.CodeGenerator(f"{spec.name}.c", {"casadi_int": _C_INT, "casadi_real": _C_REAL,
                                             "with_header": False, "verbose": False})
    for f in functions:
        cg.add(f)
    tmp = folder / f"{spec.name}.c"
    cg.generate(str(folder) + "/")
    step_fn = next(f for f in functions if f.name() == "step")
    text = tmp.read_text() + _abi_footer(spec.name) + _feedback_footer(step_fn)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    source = folder / f"{spec.name}-{digest}.c"
    tmp.unlink()
    source.write_text(text)
    library = folder / f"lib{spec.name}-{digest}.so"
    # MuJoCo fragment for the simulator is written here (dwd_codegen/mjcf.py)
    fragment = write_fragment(spec, folder)
    manifest["mjcf"] = fragment
    manifest["extra_files"] = [fragment]
    manifest["step_feedback"] = dict(FEEDBACK)
    manifest.update(library=library.name, c_source=source.name,
                    functions={f.name(): _signature(f) for f in functions},
                    params=module_params(spec, model))
    return Pending(spec, folder, source, library, manifest, time.perf_counter() - started)


def compile_start(p: Pending) -> tuple[subprocess.Popen | None, float]:
    if p.source is None:
        return None, time.perf_counter()
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        raise BuildError("no C compiler found: install gcc (the build step needs it; the robot "
                         "computer does not)")
    cmd = [compiler, *CFLAGS, "-o", str(p.library) + ".tmp", str(p.source), "-lm"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, time.perf_counter()


def finish(p: Pending, started: tuple[subprocess.Popen | None, float]) -> float:
    """Wait for the compiler, move the library into place, write the manifest, prune old files.

    Returns the compiler's wall time.
    """
    proc, t0 = started
    if proc is not None:
        out, _ = proc.communicate()
        if proc.returncode != 0:
            raise BuildError(f"{p.spec.name}: gcc failed on {p.source.name}:\n{out.strip()}")
        Path(str(p.library) + ".tmp").replace(p.library)
        p.manifest["library_sha256"] = provenance.file_sha256(p.library)  # checked before dlopen
    keep = {"manifest.json", p.manifest["library"], p.manifest["c_source"]} | {
        name for name in p.manifest.get("extra_files", [])}
    for old in p.folder.iterdir():
        if old.is_file() and old.name not in keep and (old.suffix in (".so", ".c", ".tmp")):
            old.unlink()
    (p.folder / "manifest.json.tmp").write_text(json.dumps(p.manifest, indent=1))
    (p.folder / "manifest.json.tmp").replace(p.folder / "manifest.json")
    return time.perf_counter() - t0


def spec_kind_order(spec: Spec) -> int:
    """Motor-unit first, so its manifest exists before the modules that use it."""
    return 0 if isinstance(spec, MotorUnitSpec) else 1
