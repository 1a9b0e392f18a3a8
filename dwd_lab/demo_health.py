"""What a healthy robot shows in the demo: each module's estimator residual and true wire tensions.

The safety limits are derived from these (issue 19): the residual limit of a
module (`safety.max_residual_m` in its YAML) from the largest residual a
healthy as-built robot shows in CONTROL, and the minimum tensions from the
true tension of every wire (the simulator's truth, not the commanded one),
which must stay taut across the friction band. `dwd demo --as-built N --json`
reports them under `health`, per module, over every CONTROL tick of the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from runtime.robot.states import State

TENSION_EVERY = 5  # ticks between two reads of the true tensions (100 Hz at 500 Hz)
SLACK_N = 0.5  # a wire under this true tension is slack (its length no longer tells the pose)
SLACK_TIMES = 20  # the first this many slack samples' times are kept (where it happened)


@dataclass
class ModuleHealth:
    residual_m: list[float] = field(default_factory=list)  # every checked tick's residual
    tension_min_n: dict[str, float] = field(default_factory=dict)  # per wire, true tension
    tension_samples: int = 0
    slack_samples: dict[str, int] = field(default_factory=dict)
    slack_at_s: dict[str, list[float]] = field(default_factory=dict)  # the first few, sim time

    def figures(self) -> dict[str, Any]:
        out: dict[str, Any] = {"checked_ticks": len(self.residual_m)}
        if self.residual_m:
            r = np.asarray(self.residual_m)
            out["residual_mm"] = {"median": round(1e3 * float(np.median(r)), 3),
                                  "p99": round(1e3 * float(np.percentile(r, 99)), 3),
                                  "max": round(1e3 * float(r.max()), 3)}
        if self.tension_samples:
            out["true_tension_min_n"] = {w: round(v, 2) for w, v in self.tension_min_n.items()}
            out["slack_share"] = {w: round(n / self.tension_samples, 4)
                                  for w, n in self.slack_samples.items()}
            if any(self.slack_at_s.values()):
                out["slack_at_s"] = {w: v for w, v in self.slack_at_s.items() if v}
        return out


class Health:
    """Observes every tick (after the grader): residuals each tick, true tensions every few."""

    def __init__(self) -> None:
        self.modules: dict[str, ModuleHealth] = {}
        self._tick = 0

    def observe(self, session: Any, truth: Any | None) -> None:
        """This tick's modules in CONTROL; `truth` if the grader read it this tick."""
        self._tick += 1
        # the residual wherever the safety monitor checks it (CONTROL and a finished
        # calibration's hold), the tensions in CONTROL (where the QP's lower bound holds)
        checked = [m for m in session.robot.modules if m.stepped and (
            m.state is State.CONTROL or m.calibrated)]
        for m in checked:
            self.modules.setdefault(m.name, ModuleHealth()).residual_m.append(
                float(m.control.out.residual_m[0]))
        live = [m for m in checked if m.state is State.CONTROL]
        if not live:
            return
        if truth is None and self._tick % TENSION_EVERY:
            return
        truth = truth if truth is not None else session.world.truth()
        for m in live:
            t = truth.modules.get(m.name)
            if t is None:
                continue
            h = self.modules[m.name]
            h.tension_samples += 1
            for w, f in zip(t.names.wires, t.wire_tension_n.tolist(), strict=True):
                h.tension_min_n[w] = min(h.tension_min_n.get(w, math.inf), float(f))
                h.slack_samples[w] = h.slack_samples.get(w, 0) + (f < SLACK_N)
                at = h.slack_at_s.setdefault(w, [])
                if f < SLACK_N and len(at) < SLACK_TIMES:
                    at.append(round(float(truth.time_s), 3))

    def figures(self) -> dict[str, Any]:
        return {name: h.figures() for name, h in self.modules.items()}
