"""`dwd sim characterise`: the simulated robot's physics, measured as on a test bench.

Every figure comes from a bench procedure in `dwd_sim.measure` (the same the
tests assert), over every module in the generated folder:

- feature travel: motor-to-pulley travel across each engaged feature, slack to 450 N;
- wire stretch: measured over the change of F·L/EA between 10 N and 110 N, per path,
  with L the free wire (relay + the path's H(q) + an end-effector's Bowden);
- the friction band: the input-output loop's half-width over the paper's 0-450-0 N cycle,
  at 6 s and at 60 s (the paper's), on an arm held on its stops by its calibration wire;
- ATTACH: seconds until the motor-arm detacher's, then the arm-ee detacher's, features
  catch at 0.5 rad/s through the driver (one seed: each alignment is random);
- calibration: |q − q0| per master after each module's own calibration, from the pose it
  was attached in and after being pulled off it by 30 N on its first wire;
- the real-time factor of both assemblies and the ground truth's cost per call.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from dwd_sim import as_built, measure
from dwd_sim.assembly import ModuleFiles
from dwd_sim.bench_sim import assemblies, generated_modules
from dwd_sim.bench_sim import run as bench_run
from dwd_sim.mujoco_plant import MujocoPlant
from dwd_sim.sim_config import SimConfig


def _stop_arm(generated: Path, arms: list[str]) -> tuple[str, int]:
    """An arm calibrated on its stops and the wire holding it there (the friction bench)."""
    for arm in arms:
        cal = ModuleFiles.read(generated, arm).params["calibration"]
        if cal["method"] == "joint_limit":
            return arm, int(np.argmax(cal["tension_n"]))
    return arms[0], 0


def _truth_cost_us(cfg: SimConfig, generated: Path, arm: str, ee: str | None) -> dict:
    """Wall-clock µs per `truth()` (every tick) and per `points()` (display rate)."""
    ids = tuple(int(m["can_id"]) for m in ModuleFiles.read(generated, "motor_unit").params[
        "motors"])
    plant = MujocoPlant.create(cfg, generated, ids, np.random.default_rng(0), arm=arm,
                               end_effector=ee)
    plant.engage_all()
    n = 2000
    start = time.perf_counter()
    for _ in range(n):
        plant.data.time += 1e-3  # a new instant every call, as in a running loop
        plant.truth()
    truth = (time.perf_counter() - start) / n * 1e6
    start = time.perf_counter()
    for _ in range(n // 4):
        plant.data.time += 1e-3
        plant.points(arm)
    return {"truth": round(truth, 1), "points": round((time.perf_counter() - start) / (n // 4)
                                                      * 1e6, 1)}


def characterise(cfg: SimConfig, generated: Path) -> dict:
    """Every figure, keyed as `--json` prints them."""
    arms, ees = generated_modules(generated)
    carried = [(m, None) for m in arms] + [(e, arms[0]) for e in ees]
    travel, stretch = {}, {}
    for module, arm in carried:
        files = ModuleFiles.read(generated, module)
        outside = measure.outside_length_m(cfg, generated, module, arm)
        for w, wire in enumerate(files.params["wires"]):
            key = f"{module}/{wire['name']}"
            travel[key] = round(measure.feature_travel_mm(cfg, generated, module, w, arm)[0], 4)
            s = measure.wire_stretch(cfg, generated, module, w, arm=arm)
            stretch[key] = (None if cfg.wire.axial_stiffness_n is None else round(s.ratio(
                cfg.wire.axial_stiffness_n * as_built.ea_scale(cfg, key), outside), 4))
    bench_arm, bench_wire = _stop_arm(generated, arms)
    band = {f"ramp_{int(c)}s": round(measure.friction_band_n(cfg, generated, bench_arm,
                                                             bench_wire, c), 2)
            for c in (6.0, 60.0)}
    engage = {"motor_arm": measure.engage_time_s(cfg, generated, arms[0]),
              "arm_ee": measure.engage_time_s(cfg, generated, arms[0], ees[0]) if ees
              else math.nan}
    calibration, displaced = {}, {}
    for module, arm in carried:
        masters = [m["name"] for m in ModuleFiles.read(generated, module).params["masters"]]
        for out, pull in ((calibration, None), (displaced, 30.0)):
            err = measure.calibration_error(cfg, generated, module, arm, pull)
            out[module] = {m: float(f"{e:.3g}") for m, e in zip(masters, err, strict=True)}
    pairs = assemblies(generated)
    rtf = {f"{a}+{e}": bench_run(a, e, 2.0, cfg, generated)["realtime_factor"] for a, e in pairs}
    cost = {f"{a}+{e}": _truth_cost_us(cfg, generated, a, e) for a, e in pairs}
    bench_wire_name = ModuleFiles.read(generated, bench_arm).params["wires"][bench_wire]["name"]
    fragments = {m: ModuleFiles.read(generated, m).xml for m, _ in carried}
    return {
        "as_built": as_built.describe(cfg, ModuleFiles.read(generated, "motor_unit").params,
                                      fragments),
        "feature_travel_mm_at_450n": max(travel.values()),
        "feature_travel_mm_by_path": travel,
        "wire_stretch_ratio": stretch,
        "friction_band_n": band,
        "friction_bench": f"{bench_arm}/{bench_wire_name}",
        "engage_s": {k: round(v, 2) for k, v in engage.items()},
        "engage_modules": {"motor_arm": arms[0],
                           "arm_ee": f"{arms[0]}+{ees[0]}" if ees else None},
        "calibration_error": calibration,
        "calibration_error_after_30n_pull": displaced,
        "realtime_factor": rtf,
        "truth_us_per_call": cost,
        "backlash_rad": {"motor_arm": cfg.motor_arm.backlash_rad,
                         "arm_ee": cfg.arm_ee.backlash_rad},
    }


def _print(r: dict) -> None:
    _print_as_built(r["as_built"])
    print(f"feature travel at 450 N: max {r['feature_travel_mm_at_450n']:.4f} mm "
          f"(target < 0.5 mm + play; play {r['backlash_rad']['motor_arm']} rad)")
    for key, value in r["feature_travel_mm_by_path"].items():
        print(f"  {key:34s} {value:.4f} mm")
    print("wire stretch / (change of F·L/EA), L = relay + H(q) (+ Bowden)   (target 1 ± 0.05)")
    for key, value in r["wire_stretch_ratio"].items():
        print(f"  {key:34s} {'inextensible' if value is None else f'{value:.4f}'}")
    band = r["friction_band_n"]
    print(f"friction band on {r['friction_bench']}: ±{band['ramp_6s']:.2f} N at a 6 s cycle, "
          f"±{band['ramp_60s']:.2f} N at 60 s   (paper: ±16 N)")
    e = r["engage_s"]
    print(f"ATTACH at 0.5 rad/s: motor-arm {e['motor_arm']:.2f} s "
          f"({r['engage_modules']['motor_arm']}), arm-ee {e['arm_ee']:.2f} s "
          "(paper: ~10 s and ~1 s; one seed)")
    print("calibration |q - q0| per master (rad or m): as attached / after a 30 N pull")
    for module, err in r["calibration_error"].items():
        pulled = r["calibration_error_after_30n_pull"][module]
        print(f"  {module:22s} " + ", ".join(f"{m} {v:.2g} / {pulled[m]:.2g}"
                                             for m, v in err.items()))
    for key, value in r["realtime_factor"].items():
        cost = r["truth_us_per_call"][key]
        print(f"{key}: {value:.2f}x real time (firmware + plant, 1 kHz ticks); truth "
              f"{cost['truth']:.1f} us per call, points {cost['points']:.1f} us")


def _print_as_built(b: dict | None) -> None:
    if b is None:
        print("the exact model: the simulated robot is its description (--exact-model)")
        return
    print(f"as built, robot {b['seed']} (the estimator knows none of it): feedback latency "
          f"{1e3 * b['feedback_latency_s']:.2f} ms, radius growth "
          f"{b['radius_growth_m_per_rad']:.3g} m/rad")
    print("  winding radius mm: " + ", ".join(f"{p} {1e3 * v:.3f}" for p, v in
                                             b["winding_radius_m"].items()))
    print("  friction × the description's: WDU " + ", ".join(
        f"{p} {v:.2f}" for p, v in b["wdu_friction_scale"].items()) + "; gearbox " + ", ".join(
        f"{m} {v:.2f}" for m, v in b["gearbox_friction_scale"].items()))
    for module, m in b["modules"].items():
        shifts = [math.hypot(*v) for v in m["routing_point_shift_mm"].values()]
        print(f"  {module}: wire EA N " + ", ".join(f"{w} {v}" for w, v in m["wire_ea_n"].items())
              + "; length at attach mm " + ", ".join(
                  f"{w} {v:+.2f}" for w, v in m["wire_length_offset_mm"].items()))
        print(f"    routing points moved up to {max(shifts, default=0):.2f} mm; joints "
              "offset " + ", ".join(f"{j} {v:+.4g}" for j, v in m["joint_offset"].items())
              + "; links " + ", ".join(f"{k} ×{v['length_scale']:.4f} length ×"
                                      f"{v['mass_scale']:.3f} mass" for k, v in m["link"].items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dwd sim characterise",
                                 description="Measure the simulated robot's physics as on a test "
                                             "bench (about a minute).")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--sim-config", type=Path, help="sim YAML overriding the defaults key by key")
    ap.add_argument("--generated", type=Path, default=Path("generated"),
                    help="generated modules folder (default: generated)")
    as_built.add_arguments(ap)
    args = ap.parse_args(argv)
    cfg = SimConfig.load(args.sim_config, as_built.chosen(args))
    result = characterise(cfg, args.generated)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        _print(result)
    return 0
