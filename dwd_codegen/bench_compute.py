"""`dwd bench compute`: µs per control step, generated C through ctypes vs CasADi's VM.

Both run in the same process on the same tick sequence: a slow random walk of
the true pose inside the joint range, turned into motor angles through the
generated H, so the estimator works warm-started as it does on the robot.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from dwd_codegen.functions import module_functions
from dwd_codegen.model import build
from dwd_codegen.spec import load
from runtime.control.control_step import ControlStep
from runtime.model.module import CompiledModule
from runtime.model.wiring import resolve_wiring

PERIOD_S = 0.002  # the default 500 Hz loop


def generated_body_modules(generated: Path) -> list[str]:
    """Every arm and end-effector in `generated/`, arms first: a user's new module is timed too."""
    found = []
    for manifest in sorted(generated.glob("*/manifest.json")):
        kind = json.loads(manifest.read_text()).get("kind")
        if kind in ("arm", "end_effector"):
            found.append((kind != "arm", manifest.parent.name))
    return [name for _, name in sorted(found)]


def ee_slot(generated: Path) -> int:
    """The Bowden slot of the first generated arm: where an end-effector's wire is driven."""
    arm = next(n for n in generated_body_modules(generated)
               if json.loads((generated / n / "manifest.json").read_text())["kind"] == "arm")
    return int(json.loads((generated / arm / "manifest.json").read_text())
               ["params"]["ee_mount"]["wire_slot"])


def motor_angles(step: ControlStep, poses: np.ndarray) -> np.ndarray:
    h = step.module["H"]
    w = step.wiring
    return np.array([-(h(q)[0] + step.l0) / (w.radius_m * w.sign) for q in poses])


def trajectory(step: ControlStep, n: int, seed: int) -> np.ndarray:
    lo, hi = step.q_lo.copy(), step.q_hi.copy()
    rng = np.random.default_rng(seed)
    q = (lo + hi) / 2
    out = np.empty((n, len(lo)))
    for k in range(n):
        q = np.clip(q + rng.normal(0, 2e-3, len(lo)) * (hi - lo), lo, hi)
        out[k] = q
    return out


def bench_module(name: str, generated: Path, morphologies: Path, n_calls: int,
                 n_vm: int) -> dict:
    mu = CompiledModule.load(generated / "motor_unit")
    module = CompiledModule.load(generated / name)
    slot = ee_slot(generated) if module.kind == "end_effector" else None
    step = ControlStep(module, resolve_wiring(mu.unit, module.body, slot), period_s=PERIOD_S)
    step.calibrate(np.zeros(module.n_wires))
    poses = trajectory(step, n_calls, seed=1)
    thetas = motor_angles(step, poses)
    omega = np.zeros(module.n_wires)
    step.reset(poses[0])
    spec = load(morphologies / f"{name}.yaml")
    symbolic = {f.name(): f for f in module_functions(spec, build(spec))}["step"]
    fn = step.step
    args = {n: ca.DM(np.array(fn.input(n), dtype=float)) for n in fn.input_names}
    clock = time.perf_counter_ns
    times, vm = np.empty(n_calls), np.empty(n_vm)
    # interleaved rounds, so both see the same moments of a shared, noisy machine
    rounds = 20
    for r in range(rounds):
        for k in range(r * n_calls // rounds, (r + 1) * n_calls // rounds):
            step.q_ref[...] = poses[max(k - 5, 0)]
            t0 = clock()
            step.tick(thetas[k], omega, PERIOD_S)
            times[k] = clock() - t0
        for k in range(r * n_vm // rounds, (r + 1) * n_vm // rounds):
            args["theta"] = ca.DM(thetas[k])
            args["q_ref"] = ca.DM(poses[max(k - 5, 0)])
            t0 = clock()
            result = symbolic.call(args)
            vm[k] = clock() - t0
            args["q_prev"] = result["q_hat"]
            args["integ"] = result["integ_next"]
    converged = float(step.out.converged[0])
    module.close()
    mu.close()
    med, p99, vm_med = (float(np.median(times)) / 1e3, float(np.percentile(times, 99)) / 1e3,
                        float(np.median(vm)) / 1e3)
    return {"step_us_median": round(med, 3), "step_us_p99": round(p99, 3),
            "vm_us_median": round(vm_med, 2), "ratio": round(vm_med / med, 1),
            "calls": n_calls, "vm_calls": n_vm, "last_converged": converged}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dwd bench compute",
                                 description="µs per generated control step (ctypes) and per "
                                             "CasADi-VM step, side by side, per module.")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--calls", type=int, default=20000, help="ctypes calls per module")
    ap.add_argument("--vm-calls", type=int, default=2000, help="CasADi VM calls per module")
    ap.add_argument("--generated", default="generated", help="generated folder")
    ap.add_argument("--morphologies", default="morphologies", help="YAML folder")
    ap.add_argument("modules", nargs="*", help="modules to time (default: every generated arm "
                    "and end-effector)")
    args = ap.parse_args(argv)
    args.modules = args.modules or generated_body_modules(Path(args.generated))
    results = {}
    for name in args.modules:
        if not args.json:
            print(f"{name}: timing {args.calls} ctypes + {args.vm_calls} VM steps ...",
                  file=sys.stderr, flush=True)
        results[name] = bench_module(name, Path(args.generated), Path(args.morphologies),
                                     args.calls, args.vm_calls)
    if args.json:
        print(json.dumps({"modules": results}, indent=1))
        return 0
    print(f"{'module':22s} {'step µs median':>15s} {'p99':>8s} {'CasADi VM µs':>13s} "
          f"{'ratio':>7s}")
    for name, r in results.items():
        print(f"{name:22s} {r['step_us_median']:15.2f} {r['step_us_p99']:8.2f} "
              f"{r['vm_us_median']:13.1f} {r['ratio']:7.1f}")
    return 0
