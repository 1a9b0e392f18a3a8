"""Attach's checks (rest poses, stability) run by `dwd check` and `make generate` before generating.

The same check the runtime makes at attach (`runtime.control.stability`), fed the
module's CasADi functions instead of its generated library, and the same
typed parameters the manifest will carry, so a description is refused here
for exactly the rates the robot would refuse.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from dwd_codegen import yaml_lines
from dwd_codegen.errors import Problem
from dwd_codegen.functions import module_functions
from dwd_codegen.manifest_params import module_params, motor_unit_params
from dwd_codegen.model import build
from dwd_codegen.spec import ModuleSpec, MotorUnitSpec
from runtime.control.gains import loop_gains
from runtime.control.stability import Evaluate, check_loop
from runtime.core.errors import RefusedCommand
from runtime.model.params import BodyParams
from runtime.model.wiring import resolve_wiring
from runtime.motors.config import MotorUnitConfig


def casadi_evaluator(spec: ModuleSpec) -> Evaluate:
    fns = {f.name(): f for f in module_functions(spec, build(spec))}

    def evaluate(name: str, inputs: dict) -> dict:
        f = fns[name]
        out = f.call({k: ca.DM(np.asarray(inputs[k], dtype=float)) for k in f.name_in()})
        return {k: np.array(v) for k, v in out.items()}

    return evaluate


def check_module_rates(spec: ModuleSpec, unit_spec: MotorUnitSpec, ee_slot: int,
                       rates_hz: list[float]) -> tuple[list[str], list[Problem]]:
    """One report line per rate the module passes, and a Problem for every rate refused."""
    unit = MotorUnitConfig.from_params(motor_unit_params(unit_spec))
    body = BodyParams.from_params(module_params(spec, build(spec)), spec.kind, spec.source)
    wiring = resolve_wiring(unit, body, ee_slot if spec.kind == "end_effector" else None)
    evaluate = casadi_evaluator(spec)
    lines: list[str] = []
    problems: list[Problem] = []
    for rate in rates_hz:
        gains = loop_gains(body, 1.0 / rate)
        try:
            report = check_loop(evaluate, spec.name, body, wiring, gains)
        except RefusedCommand as exc:
            problems.append(Problem(spec.source, "control", str(exc),
                                    _control_line(spec.source)))
            continue
        capped = " (capped by the rate)" if np.any(gains.capped) else ""
        out_of_reach = f" ({report.unreachable} corners out of reach)" if report.unreachable else ""
        lines.append(f"{spec.name}: stable at {rate:g} Hz: |z| ≤ "
                     f"{report.spectral_radius:.4f} over {report.poses} rest poses"
                     f"{out_of_reach}, "
                     f"bandwidth [{', '.join(f'{b:.3g}' for b in gains.bandwidth_hz)}] Hz"
                     f"{capped}")
    return lines, problems


def _control_line(source: str) -> int | None:
    try:
        return yaml_lines.line_of(yaml_lines.load(Path(source).read_bytes()), "control")
    except (OSError, ValueError):
        return None
