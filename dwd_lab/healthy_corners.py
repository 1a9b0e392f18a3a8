"""An arm's healthy residual and true tensions at the corners of its range, on one robot as built.

`python -m dwd_lab.healthy_corners SEED [ARM]` (lock-step, 500 Hz): attach,
calibrate, control, then visit every corner of the revolute masters' ranges
(1/30 of each range from the stops, as far as the paper's 225-target grid
reaches; other masters mid-range) and the middle, a second's hold each. Prints
`dwd demo`'s `health` figures for the arm as JSON, with the true tensions right
after the calibration and the times (s after CONTROL began) of slack samples.
docs/safety.md uses it beside the demo for the residual limits.
"""

from __future__ import annotations

import itertools
import json
import sys

import numpy as np

from dwd_lab.demo_health import SLACK_N, Health
from runtime.operator.commands import execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session

EDGE = (1 / 30, 29 / 30)


def run(seed: int, arm: str = "rigid_arm") -> dict:
    opts = RunOptions(bus="sim", rate_hz=500.0, as_built=seed)
    health, faults, slack = Health(), [], []
    with open_session(opts, [lambda n: faults.append(n.line()) if n.kind == "fault"
                             else None]) as s:
        for line in (f"attach {arm}", f"wait engaged {arm} 40", f"calibrate {arm}",
                     f"wait settled {arm} 15"):
            execute(s, line)
        calibrated = [round(float(x), 2) for x in s.world.truth().modules[arm].wire_tension_n]
        execute(s, f"control {arm}")
        t0 = s.loop.t_s

        def observe(t_s: float, result: object) -> None:
            truth = s.world.truth()
            health.observe(s, truth)
            t = truth.modules[arm]
            slack.extend((round(t_s - t0, 3), w) for w, f in zip(
                t.names.wires, t.wire_tension_n.tolist(), strict=True) if f < SLACK_N)

        s.loop.observers.append(observe)
        m = s.robot.get(arm)
        lo, hi = m.body.q_lo, m.body.q_hi
        rev = [x.type == "revolute" for x in m.body.masters]
        corners = list(itertools.product(*[EDGE if r else (0.5,) for r in rev]))
        for c in [*corners, tuple(0.5 for _ in rev)]:
            q = lo + np.array(c) * (hi - lo)
            took = s.at_boundary(lambda q=q: m.target(q, s.loop.t_s))
            s.advance(took + 1.0)
            if m.state is not State.CONTROL:
                break
    return {"seed": seed, "arm": arm, "faults": faults, "health": health.figures(),
            "calibrated_true_tension_n": calibrated, "slack_at_s": slack[:40]}


if __name__ == "__main__":
    print(json.dumps(run(int(sys.argv[1]), *sys.argv[2:3])))
