"""A module's identified values: fitted from an excitation, used by the estimator, stored.

What is fitted (`runtime.robot.ident_fit`, per wire, from its motor's angle and
torque only): the wire's compliance over the free length the estimator models,
reported as its EA, and its friction band a + b·T. The estimator uses the EA
(`compliance` = 1/EA, a runtime input of the generated step): it changes l0 at
calibration (the wires' stretch under the calibration tension) and the stretch
it takes off every measured length. The band is reported and kept for the
tension limits; the estimator has no friction term.

A fit is kept only when it explains the excitation better than the
description does (`KEEP_BELOW` of the nominal residual). It is stored as YAML
under `<folder>/<module>/<instance>.yaml`, the instance being the operator's
name for one physical module; `attach <module> --instance ID` uses it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from runtime.control.control_step import ControlStep
from runtime.core.errors import ConfigError
from runtime.model.params import BodyParams
from runtime.model.wiring import Wiring
from runtime.robot.excitation import ExcitationPlan
from runtime.robot.ident_corners import fit_corners
from runtime.robot.ident_fit import WireFit, fit_wire
from runtime.robot.ident_lengths import free_lengths_m, lengths_m

SCHEMA = 1
KEEP_BELOW = 0.9  # a fit is kept when its residual is below this share of the nominal one
FIT_HZ = 100.0  # the samples are averaged to this rate before the fit
CORNER_RMS_UM = 300.0  # the moment arms' correction must leave the corners within this
ARM_SHARE = 0.2  # and stay below this share of the largest moment arm at the calibration pose
INSTANCE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


@dataclass(frozen=True)
class WireValues:
    name: str
    ea_n: float
    ea_sigma_n: float
    band_n: float  # the band's constant part: a
    band_sigma_n: float
    band_per_n: float  # its share of the tension: b
    band_per_sigma: float
    band_ab_cov: float  # covariance of a and b (N): they trade off along the tension range
    band_at_cal_n: float  # a + b·T at the calibration tension
    l0_shift_mm: float  # how far l0 moves with this EA (the calibration's stretch)
    l0_sigma_mm: float
    rms_fit_um: float
    rms_nominal_um: float


@dataclass(frozen=True)
class Identification:
    module: str
    instance: str | None
    wires: tuple[WireValues, ...]
    samples: int
    #: wires × masters: the correction of each wire's moment arms (m/rad or m/m) the corners
    #: of the joint range show (`runtime.robot.ident_corners`); None: not fitted or not kept
    moment_arm: np.ndarray | None = None
    moment_arm_sigma: np.ndarray | None = None
    corner_rms_um: float = math.nan  # the corners' length error left with the correction
    corner_rms_nominal_um: float = math.nan  # and with the description's moment arms

    def __eq__(self, other: object) -> bool:  # arrays inside: compare by value
        return isinstance(other, Identification) and self.properties() == other.properties()

    @property
    def rms_fit_um(self) -> float:
        return math.sqrt(sum(w.rms_fit_um ** 2 for w in self.wires) / len(self.wires))

    @property
    def rms_nominal_um(self) -> float:
        return math.sqrt(sum(w.rms_nominal_um ** 2 for w in self.wires) / len(self.wires))

    @property
    def better(self) -> bool:
        return self.rms_fit_um < KEEP_BELOW * self.rms_nominal_um

    def ea_n(self) -> np.ndarray:
        return np.array([w.ea_n for w in self.wires])

    def band_sigma_n(self, wire: int, tension_n: float) -> float:
        """The standard deviation of wire `wire`'s band a + b·T at this tension."""
        w = self.wires[wire]
        var = (w.band_sigma_n ** 2 + tension_n ** 2 * w.band_per_sigma ** 2
               + 2 * tension_n * w.band_ab_cov)
        return math.sqrt(max(var, 0.0))

    def lines(self) -> list[str]:
        ratio = self.rms_nominal_um / max(self.rms_fit_um, 1e-9)
        out = [f"{self.module}: identified from {self.samples} samples: residual "
               f"{self.rms_fit_um:.1f} µm (the description's model: "
               f"{self.rms_nominal_um:.1f} µm, {ratio:.1f}× larger)"]
        for k, w in enumerate(self.wires):
            arms = "" if self.moment_arm is None else "; moment arms " + ", ".join(
                f"{1e3 * v:+.2f} ± {1e3 * sd:.2f}" for v, sd in zip(
                    self.moment_arm[k], self.moment_arm_sigma[k], strict=True)) + " mm/rad"
            out.append(f"  {w.name}: EA {w.ea_n:.0f} ± {w.ea_sigma_n:.0f} N; friction band "
                       f"{w.band_n:.2f} ± {w.band_sigma_n:.2f} N + {w.band_per_n:.4f} ± "
                       f"{w.band_per_sigma:.4f} × T (±{w.band_at_cal_n:.1f} N at the "
                       f"calibration tension); l0 {w.l0_shift_mm:+.3f} ± "
                       f"{w.l0_sigma_mm:.3f} mm{arms}")
        if not math.isnan(self.corner_rms_nominal_um):
            out.append(f"  corners of the joint range: length error {self.corner_rms_um:.0f} µm "
                       f"with the moment arms corrected, {self.corner_rms_nominal_um:.0f} µm "
                       "without" + ("" if self.moment_arm is not None else
                                    f" (not kept: the module must rest in every corner, and the "
                                    f"correction leave them within {CORNER_RMS_UM:g} "
                                    f"µm, below {KEEP_BELOW:.0%} of the error without, with "
                                    f"every arm within {ARM_SHARE:.0%} of the description's; "
                                    "the description's moment arms stay)"))
        return out

    def properties(self) -> dict[str, Any]:
        """Flat values for the session recording's properties."""
        out: dict[str, Any] = {"instance": self.instance or "", "samples": self.samples,
                               "rms_fit_um": round(self.rms_fit_um, 3),
                               "rms_nominal_um": round(self.rms_nominal_um, 3)}
        for w in self.wires:
            for key in ("ea_n", "ea_sigma_n", "band_n", "band_sigma_n", "band_per_n",
                        "band_per_sigma", "l0_shift_mm", "l0_sigma_mm"):
                out[f"{w.name}.{key}"] = float(getattr(w, key))
        if self.moment_arm is not None and self.moment_arm_sigma is not None:
            for k, w in enumerate(self.wires):
                out[f"{w.name}.moment_arm_m"] = [float(v) for v in self.moment_arm[k]]
                out[f"{w.name}.moment_arm_sigma_m"] = [float(v) for v in
                                                       self.moment_arm_sigma[k]]
        out["corner_rms_um"] = float(self.corner_rms_um)
        out["corner_rms_nominal_um"] = float(self.corner_rms_nominal_um)
        return out

    # ------------------------------------------------------------------ storage

    def save(self, folder: Path) -> Path:
        if self.instance is None:
            raise ConfigError("identification: no instance id to store it under")
        path = stored_path(folder, self.module, self.instance)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc: dict[str, Any] = {
            "schema": SCHEMA, "module": self.module, "instance": self.instance,
            "samples": self.samples,
            "wires": {w.name: {k: float(v) for k, v in vars_of(w).items() if k != "name"}
                      for w in self.wires},
            "corner_rms_um": float(self.corner_rms_um),
            "corner_rms_nominal_um": float(self.corner_rms_nominal_um)}
        if self.moment_arm is not None and self.moment_arm_sigma is not None:
            doc["moment_arm_m"] = {w.name: [float(v) for v in row] for w, row in
                                   zip(self.wires, self.moment_arm, strict=True)}
            doc["moment_arm_sigma_m"] = {w.name: [float(v) for v in row] for w, row in
                                         zip(self.wires, self.moment_arm_sigma, strict=True)}
        path.write_text("# dwd identify: the as-built values of one physical module\n"
                        + yaml.safe_dump(doc, sort_keys=False))
        return path

    @classmethod
    def load(cls, path: Path, body: BodyParams, module: str) -> Identification:
        """Read and check a stored identification; ConfigError naming the file and the key."""
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise ConfigError(f"{path}: cannot read it ({e.__class__.__name__}); run identify "
                              "again or remove the file") from None
        where = f"{path}"
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            raise ConfigError(f"{where}: not a dwd identification (schema {SCHEMA}); run "
                              "identify again or remove the file")
        if doc.get("module") != module:
            raise ConfigError(f"{where}: identifies {doc.get('module')!r}, not {module}")
        wires = doc.get("wires")
        names = [w.name for w in body.wires]
        if not isinstance(wires, dict) or list(wires) != names:
            raise ConfigError(f"{where}: wires must be {names}, got "
                              f"{list(wires) if isinstance(wires, dict) else wires!r}")
        out = []
        for n in names:
            w = wires[n]
            keys = [k for k in WireValues.__dataclass_fields__ if k != "name"]
            if not isinstance(w, dict) or any(
                    not isinstance(w.get(k), int | float) or isinstance(w.get(k), bool)
                    or not math.isfinite(w[k]) for k in keys):
                raise ConfigError(f"{where}: wires.{n} needs finite numbers {', '.join(keys)}")
            if not w["ea_n"] > 0:
                raise ConfigError(f"{where}: wires.{n}.ea_n must be > 0, got {w['ea_n']}")
            out.append(WireValues(n, **{k: float(w[k]) for k in keys}))
        arms = [_matrix(doc.get(key), names, len(body.masters), f"{where}: {key}")
                for key in ("moment_arm_m", "moment_arm_sigma_m")]
        corner = [doc.get(k, math.nan) for k in ("corner_rms_um", "corner_rms_nominal_um")]
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in corner):
            raise ConfigError(f"{where}: corner_rms_um and corner_rms_nominal_um must be numbers")
        return cls(module, str(doc.get("instance")), tuple(out), int(doc.get("samples", 0)),
                   arms[0], arms[1], float(corner[0]), float(corner[1]))


def _matrix(raw: Any, wires: list[str], nq: int, where: str) -> np.ndarray | None:
    """{wire: [one number per master]} as wires × masters (None when absent)."""
    if raw is None:
        return None
    ok = isinstance(raw, dict) and list(raw) == wires and all(
        isinstance(v, list) and len(v) == nq and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            for x in v) for v in raw.values())
    if not ok:
        raise ConfigError(f"{where} must give each of {wires} {nq} finite numbers")
    return np.array([raw[w] for w in wires], dtype=float)


def vars_of(w: WireValues) -> dict[str, Any]:
    return {k: getattr(w, k) for k in WireValues.__dataclass_fields__}


def check_instance(instance: str) -> str:
    if not INSTANCE.fullmatch(instance):
        raise ConfigError(f"instance id {instance!r}: use letters, digits, '_', '-' or '.' "
                          "(up to 64, starting with a letter or digit)")
    return instance


def stored_path(folder: Path, module: str, instance: str) -> Path:
    return Path(folder) / module / f"{check_instance(instance)}.yaml"


def fit(step: ControlStep, wiring: Wiring, t_s: np.ndarray, theta_rad: np.ndarray,
        torque_nm: np.ndarray, plan: ExcitationPlan, instance: str | None) -> Identification:
    """Every wire's fit from the excitation's samples (ticks × wires, raw motor units).

    Phase 1 (each wire cycled on the calibration stops): EA and friction band, the samples
    averaged to `FIT_HZ` (the ramps take seconds; the average takes the encoder's steps and
    the velocity noise out), the jackknife's blocks its cycles. Phase 2 (the corners of the
    joint range): the moment arms' correction, kept if it explains the corners better."""
    phase1 = t_s < plan.corners_from_s
    ident = _fit_wires(step, wiring, t_s[phase1], theta_rad[phase1], torque_nm[phase1],
                       plan.cycles_s, instance)
    if not plan.corners:
        return ident
    w = ident.wires
    c = fit_corners(step, wiring, t_s, theta_rad, plan, 1.0 / ident.ea_n(),
                    np.array([x.band_n for x in w]), np.array([x.band_per_n for x in w]))
    (G0,) = step.module["G"](step.body.calibration.q0)
    # kept only where it explains the corners better, leaves them within CORNER_RMS_UM and
    # stays a correction (a module stopped short of a corner would fit nonsense arms)
    keep = (c.still and c.rms_um < KEEP_BELOW * c.rms_nominal_um and c.rms_um < CORNER_RMS_UM
            and float(np.abs(c.moment_arm).max()) <= ARM_SHARE * float(np.abs(G0).max()))
    return dataclasses.replace(ident, moment_arm=c.moment_arm if keep else None,
                               moment_arm_sigma=c.sigma if keep else None,
                               corner_rms_um=c.rms_um, corner_rms_nominal_um=c.rms_nominal_um)


def _fit_wires(step: ControlStep, wiring: Wiring, t_s: np.ndarray, theta_rad: np.ndarray,
               torque_nm: np.ndarray, cycles_s: np.ndarray, instance: str | None
               ) -> Identification:
    body = step.body
    r, sign = wiring.radius_m, np.asarray(wiring.sign, float)
    length = free_lengths_m(step)
    nominal = np.asarray(step.step.input("compliance"), float) * length  # m per N
    k = max(1, round(1.0 / (FIT_HZ * float(np.median(np.diff(t_s))))))
    n = len(t_s) // k * k
    t_s, theta_rad, torque_nm = (a[:n].reshape(n // k, k, *a.shape[1:]).mean(axis=1)
                                 for a in (t_s, theta_rad, torque_nm))
    f_in = torque_nm / (sign * r)
    x = -sign * r * (theta_rad - theta_rad[0])
    blocks = np.searchsorted(cycles_s, t_s, side="right")
    fits: list[WireFit] = [fit_wire(x[:, i], f_in[:, i], float(nominal[i]), blocks)
                           for i in range(len(body.wires))]
    compliance = np.array([f.values["compliance_m_per_n"] for f in fits]) / length
    cal = body.calibration
    before = lengths_m(step, cal.q0, cal.tension_n)
    after = lengths_m(step, cal.q0, cal.tension_n, compliance)
    wires = []
    for i, (w, f) in enumerate(zip(body.wires, fits, strict=True)):
        C, sC = f.values["compliance_m_per_n"], f.sigma["compliance_m_per_n"]
        a, b = f.values["band_n"], f.values["band_per_n"]
        ea, s_ea = length[i] / C, length[i] * sC / C ** 2
        strain = float(cal.tension_n[i]) / ea  # l0 = −r·sign·θ0 − L/(1 + f/EA) + …
        s_l0 = length[i] * strain / ea / (1 + strain) ** 2 * s_ea
        wires.append(WireValues(
            w.name, ea_n=ea, ea_sigma_n=s_ea, band_n=a,
            band_sigma_n=f.sigma["band_n"], band_per_n=b, band_per_sigma=f.sigma["band_per_n"],
            band_ab_cov=float(f.cov[2, 3]),
            band_at_cal_n=f.band_at(float(cal.tension_n[i]))[0],
            l0_shift_mm=-1e3 * float(after[i] - before[i]), l0_sigma_mm=1e3 * s_l0,
            rms_fit_um=1e6 * f.rms_fit_m, rms_nominal_um=1e6 * f.rms_nominal_m))
    return Identification(step.module.name, instance, tuple(wires), fits[0].samples)


def apply(step: ControlStep, ident: Identification) -> None:
    """The estimator takes each wire's identified EA and moment arms (recalibrate for l0 to
    follow the EA)."""
    step.step.input("compliance")[...] = 1.0 / ident.ea_n()
    step.set_moment_arms(ident.moment_arm)
