"""`dwd migrate FILE…`: rewrite keys an earlier schema had, computing the new values from the old.

- `control.kp`, `kd`, `ki` (torques per error, rate-dependent in effect) become
  the response they gave at the calibration pose: with M(q0) the module's
  inertia there (links and rotors, J/r² GᵀG), Kp = M ω², Kd = 2ζω M and
  Ki = Kp/T_i give `bandwidth_hz` = ω/2π, `damping_ratio` and `integral_time_s`.
- `control.estimator.tol` (absolute, rad or m) becomes `rel_tol`, a fraction of
  each master's range: the tightest of tol/range over the masters.

The file is edited line by line, so comments and layout stay; each change is
reported, and so is anything it could not carry over (then it exits 2).
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from dwd_codegen.errors import Problem, SpecError

_GAIN = re.compile(r"^(?P<indent>\s+)(?P<key>kp|kd|ki):\s*(?P<value>[^#\n]*?)\s*(?P<note>#.*)?$")
_TOL_BLOCK = re.compile(r"^(?P<indent>\s+)tol:\s*(?P<value>[^#\s]+)\s*(?P<note>#.*)?$")
_EST_FLOW = re.compile(r"^(?P<indent>\s+)estimator:\s*(?P<value>\{[^#]*\})\s*(?P<note>#.*)?$")
DEFAULT_ROTOR_KG_M2, DEFAULT_RADIUS_M = 1.0e-3, 0.016  # the shipped motor-unit's
MIN_REL_TOL, MAX_REL_TOL = 1e-12, 1e-3  # what rel_tol accepts (dwd_codegen/spec_control.py)


@dataclass
class Migration:
    text: str
    notes: list[str] = field(default_factory=list)
    left: list[str] = field(default_factory=list)  # what could not be carried over
    rel_tol: str = "1.0e-9"  # the estimator's new tolerance, once computed


def migrate_file(path: Path, motor_unit: Path | None = None) -> Migration:
    """The file's text with the replaced keys rewritten (not written back here)."""
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if re.match(r"^control:\s*(#.*)?$", line)),
                 None)
    if start is None:
        return Migration(text)
    end = next((i for i in range(start + 1, len(lines))
                if lines[i].strip() and not lines[i].startswith((" ", "\t", "#"))), len(lines))
    gains: dict[str, object] = {}
    gain_at, indent, tol = None, "  ", None
    out = Migration("")
    kept: list[str] = []
    for i, line in enumerate(lines):
        if not start < i < end:
            kept.append(line)
            continue
        m = _GAIN.match(line)
        if m and len(m["indent"]) == _indent_of(lines, start):
            gains[m["key"]] = yaml.safe_load(m["value"]) if m["value"] else None
            if gain_at is None:
                gain_at, indent = len(kept), m["indent"]
            continue
        m = _EST_FLOW.match(line)
        if m:
            est = yaml.safe_load(m["value"]) or {}
            if isinstance(est, dict) and "tol" in est:
                tol = est.pop("tol")
                est["rel_tol"] = "REL_TOL"
                body = ", ".join(f"{k}: {v}" for k, v in est.items())
                note = f"  {m['note']}" if m["note"] else ""
                kept.append(f"{m['indent']}estimator: {{{body}}}{note}\n")
                continue
        m = _TOL_BLOCK.match(line)
        if m and len(m["indent"]) > _indent_of(lines, start):
            tol = yaml.safe_load(m["value"])
            kept.append(f"{m['indent']}rel_tol: REL_TOL\n")
            continue
        kept.append(line)
    if gain_at is not None:
        kept[gain_at:gain_at] = [f"{indent}bandwidth_hz: 1.0\n"]
    draft = "".join(kept)
    spec = _load_draft(path, draft.replace("REL_TOL", "1.0e-9"))
    if spec is None:
        out.text = draft.replace("REL_TOL", "1.0e-9")
        out.left.append("the rest of the file has problems of its own (shown by dwd check), so "
                        "the new values could not be computed: fix those and migrate again")
        return out
    if gain_at is not None:
        _gains(out, spec, gains, path, motor_unit, indent, kept, gain_at)
    if tol is not None:
        _tolerance(out, spec, tol)
    out.text = "".join(kept).replace("REL_TOL", out.rel_tol)
    return out


def _indent_of(lines: list[str], start: int) -> int:
    """The indentation of the control section's own keys."""
    for line in lines[start + 1:]:
        if line.strip() and not line.lstrip().startswith("#"):
            return len(line) - len(line.lstrip())
    return 2


def _load_draft(path: Path, text: str):
    from dwd_codegen import spec as spec_mod

    with tempfile.TemporaryDirectory() as folder:
        draft = Path(folder) / path.name
        draft.write_text(text)
        try:
            return spec_mod.load(draft)
        except SpecError:
            return None


def _gains(out: Migration, spec, gains: dict, path: Path, motor_unit: Path | None,
           indent: str, kept: list[str], at: int) -> None:
    import casadi as ca

    from dwd_codegen.control import inertia
    from dwd_codegen.model import build

    names = [m.name for m in spec.masters]
    if gains.get("kp") is None:
        out.left.append("control.kd/ki without kp: no stiffness to find the bandwidth from; "
                        "give bandwidth_hz yourself (Hz, per master)")
        return
    kp, kd = _per_master(gains["kp"], names), _per_master(gains.get("kd", 0.0), names)
    ki = _per_master(gains.get("ki", 0.0), names)
    rotor, radius = _rotors(path, motor_unit)
    m = np.array(inertia(build(spec))(ca.DM(spec.calibration.q0), rotor, radius))
    m_jj = np.diag(m)
    omega = np.sqrt(kp / m_jj)
    zeta = kd / (2 * omega * m_jj)
    lines = [f"{indent}bandwidth_hz: {_value(omega / (2 * np.pi), names)}\n"]
    if np.any(kd > 0):
        if np.any(zeta > 10):
            out.left.append(f"damping_ratio {_value(zeta, names)} from kd is above 10; "
                            "clamped to 10")
            zeta = np.minimum(zeta, 10.0)
        lines.append(f"{indent}damping_ratio: {_value(zeta, names)}\n")
    else:
        out.left.append("no kd: damping_ratio left at its default 1.0")
    if np.any(ki > 0):
        t_i = np.where(ki > 0, kp / np.maximum(ki, 1e-300), np.nan)
        if np.any(ki <= 0):
            out.left.append("ki was 0 on some masters: integral_time_s cannot say 'none' per "
                            "master; those masters got the others' largest T_i")
            t_i = np.where(np.isnan(t_i), np.nanmax(t_i), t_i)
        lines.append(f"{indent}integral_time_s: {_value(t_i, names)}\n")
    kept[at:at + 1] = lines
    out.notes.append(
        f"control.kp/kd/ki -> {', '.join(s.strip() for s in lines)} (from M(q0) = "
        f"[{', '.join(f'{v:.3g}' for v in m_jj)}], links and rotors at J = {rotor:g} kg m², "
        f"r = {radius:g} m)")


def _tolerance(out: Migration, spec, tol: object) -> None:
    spans = np.array([m.hi - m.lo for m in spec.masters])
    rel = float(np.min(float(tol) / spans))
    clamped = min(MAX_REL_TOL, max(MIN_REL_TOL, rel))
    note = "" if clamped == rel else f" (clamped from {rel:.3g} to rel_tol's range)"
    out.rel_tol = f"{clamped:.2e}"  # YAML reads a float only with its dot: 1.00e-09
    out.notes.append(f"control.estimator.tol {tol} -> rel_tol {clamped:.3g}, the tightest "
                     f"tol/range over the masters{note}")


def _rotors(path: Path, motor_unit: Path | None) -> tuple[float, float]:
    from dwd_codegen import spec as spec_mod

    unit = motor_unit or path.parent / "motor_unit.yaml"
    try:
        mu = spec_mod.load(unit)
    except SpecError:
        return DEFAULT_ROTOR_KG_M2, DEFAULT_RADIUS_M
    if isinstance(mu, spec_mod.MotorUnitSpec) and mu.rotor_inertia_kg_m2:
        return mu.rotor_inertia_kg_m2, mu.winding_radius_m
    return DEFAULT_ROTOR_KG_M2, DEFAULT_RADIUS_M


def _per_master(value: object, names: list[str]) -> np.ndarray:
    if isinstance(value, dict):
        return np.array([float(value.get(n, 0.0)) for n in names])
    return np.full(len(names), float(value or 0.0))


def _value(values: np.ndarray, names: list[str]) -> str:
    rounded = [float(f"{v:.3g}") for v in values]
    if len(set(rounded)) == 1:
        return f"{rounded[0]:g}"
    return "{" + ", ".join(f"{n}: {v:g}" for n, v in zip(names, rounded, strict=True)) + "}"


def problems_left(path: Path, migration: Migration) -> list[Problem]:
    return [Problem(str(path), "(migrate)", text) for text in migration.left]
