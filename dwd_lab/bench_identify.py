"""`dwd bench identify`: what `identify` recovers of as-built robots, against the simulator's draws.

For each robot (`--as-built SEEDS`) and each arm in the generated folder that
identification applies to (calibrated on its joint stops): attach, calibrate,
`identify` through the operator's commands in lock-step, then compare each
wire's fitted EA and friction band with what the simulator drew for that robot
(`dwd_sim.as_built`, as `dwd sim characterise` reports it): the wire's EA, and
the band a + b·T its Wire Detach Unit and gearbox hold back (a = the unit's
constant part + the gearbox's dry friction through the winding radius, b = the
unit's share of the tension). Each difference is also given in the fit's
standard deviations.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from dwd_sim import as_built
from dwd_sim.sim_config import SimConfig
from runtime.core.errors import DwdError, RefusedCommand
from runtime.model.catalog import Catalog
from runtime.operator.commands import execute
from runtime.robot.excitation import plan
from runtime.robot.identification import Identification, stored_path
from runtime.session.opening import RunOptions, open_session

PROG = "dwd bench identify"


def applicable_arms(generated: Path) -> list[str]:
    """The generated arms identification applies to (its plan exists)."""
    from runtime.model.wiring import resolve_wiring

    cat = Catalog(generated)
    unit = cat.motor_unit().unit
    out = []
    for name, kind in cat.kinds().items():
        if kind != "arm":
            continue
        with cat.load(name) as m:
            try:
                plan(m, resolve_wiring(unit, m.body))
            except RefusedCommand:
                continue
        out.append(name)
    return out


def truth(seed: int, arm: str, generated: Path) -> dict[str, dict[str, float]]:
    """Per wire, the simulator's drawn EA and friction band for this robot."""
    cfg = SimConfig.load(None, seed)
    cat = Catalog(generated)
    unit_params = cat.motor_unit().manifest["params"]
    unit = cat.motor_unit().unit
    r0 = float(unit_params["winding_radius_m"])
    with cat.load(arm) as m:
        wires = [(w.name, w.slot) for w in m.body.wires]
    out = {}
    for name, slot in wires:
        path = f"s{slot}"
        motor = unit.motors[unit.motor_of_slot(slot)].name
        s_wdu = as_built.friction_scale(cfg, f"wdu/{path}")
        s_gear = as_built.friction_scale(cfg, f"gearbox/{motor}")
        radius = as_built.radius_m(cfg, r0, path)
        out[name] = {"ea_n": cfg.wire.axial_stiffness_n * as_built.ea_scale(cfg, f"{arm}/{name}"),
                     "band_n": cfg.wdu.friction_n * s_wdu + cfg.motor.coulomb_nm * s_gear
                     / radius,
                     "band_per_n": cfg.wdu.friction_per_tension * s_wdu}
    return out


def run(seed: int, arm: str, generated: Path, rate_hz: float = 500.0) -> dict[str, Any]:
    """One robot: identify the arm through the operator's commands; fit beside the truth."""
    with tempfile.TemporaryDirectory(prefix="dwd-identify-") as folder:
        opts = RunOptions(bus="sim", rate_hz=rate_hz, generated=generated, as_built=seed,
                          identified=Path(folder))
        with open_session(opts, []) as s:
            for line in (f"attach {arm}", f"wait engaged {arm} 60", f"calibrate {arm}",
                         f"wait settled {arm} 15"):
                execute(s, line)
            said = execute(s, f"identify {arm} robot-{seed}")
            body = s.robot.get(arm).body
            ident = Identification.load(stored_path(Path(folder), arm, f"robot-{seed}"), body,
                                        arm)
    true = truth(seed, arm, generated)
    rows = {}
    for w in ident.wires:
        t = true[w.name]
        fit = {"ea_n": (w.ea_n, w.ea_sigma_n), "band_n": (w.band_n, w.band_sigma_n),
               "band_per_n": (w.band_per_n, w.band_per_sigma)}
        rows[w.name] = {k: {"fit": v, "sigma": sd, "true": t[k],
                            "z": (v - t[k]) / sd if sd > 0 else None}
                        for k, (v, sd) in fit.items()}
    return {"seed": seed, "arm": arm, "said": said, "rms_fit_um": ident.rms_fit_um,
            "rms_nominal_um": ident.rms_nominal_um, "wires": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("--as-built", default="0-2", metavar="SEEDS", help="robots: 0-4 or 0,3 "
                                                                        "(default 0-2)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--generated", type=Path, default=Path("generated"))
    args = ap.parse_args(argv)
    try:
        seeds = as_built.parse_seeds(args.as_built)
    except ValueError:
        print(f"{PROG}: --as-built {args.as_built!r}: give seeds like 0-4 or 0,3", file=sys.stderr)
        return 2
    try:
        arms = applicable_arms(args.generated)
        results = [run(seed, arm, args.generated) for seed in seeds for arm in arms]
    except DwdError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    print(f"{'robot':>5s} {'arm':10s} {'wire':5s} {'EA fit ± σ':>16s} {'EA drawn':>9s} "
          f"{'band a fit ± σ':>16s} {'a drawn':>8s} {'b fit ± σ':>18s} {'b drawn':>8s}")
    for r in results:
        for w, v in r["wires"].items():
            e, a, b = v["ea_n"], v["band_n"], v["band_per_n"]
            print(f"{r['seed']:5d} {r['arm']:10s} {w:5s} {e['fit']:8.0f} ± {e['sigma']:5.0f} "
                  f"{e['true']:9.0f} {a['fit']:8.2f} ± {a['sigma']:5.2f} {a['true']:8.2f} "
                  f"{b['fit']:9.4f} ± {b['sigma']:6.4f} {b['true']:8.4f}")
        print(f"{'':5s} {r['arm']:10s} residual {r['rms_fit_um']:.1f} µm fitted, "
              f"{r['rms_nominal_um']:.1f} µm with the description's values")
    return 0
