"""Tracking figures of a run against the simulator's truth: the paper's three RMSEs and more.

The paper's table (Experiment, Rigid Arm Tracking Performance) gives, over a
whole run of 225 grid targets, the RMSE of q against q̂, of q_ref against q̂
and of q_ref against q, with q measured externally. Here q is the
simulator's truth reduced to the master coordinates, sampled every few ticks
(`TrackingLog.sample`). A whole-run RMSE mixes moving and holding, so per
target also:

- the settled error: mean |q − goal| over the last 20 % of the hold (every
  master and sample);
- the overshoot: how far q went past the goal along the move, largest over
  the masters that moved;
- the time to settle: from the end of the move (q_ref at the goal) until q
  stays within `band_rad` of the goal on every master; a target whose q is
  still outside the band at the end of its hold never settled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PAPER = {"q_vs_qhat": 0.087, "qref_vs_qhat": 0.145, "qref_vs_q": 0.177}
SETTLED_FRACTION = 0.2
BAND_RAD = 0.01  # settled: within this of the goal on every master (0.57°)


@dataclass
class TargetRecord:
    """One target: when it was commanded, its move's end, and the samples of move and hold."""

    goal: np.ndarray
    start: np.ndarray
    t0_s: float
    move_end_s: float
    t: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)


class TrackingLog:
    """Accumulates samples (the revolute masters) and per-target records."""

    def __init__(self, masters: int, band_rad: float = BAND_RAD) -> None:
        self.n = masters
        self.band = band_rad
        self._sq = {"q_vs_qhat": 0.0, "qref_vs_qhat": 0.0, "qref_vs_q": 0.0}
        self._count = 0
        self.targets: list[TargetRecord] = []
        self.series: dict[str, list] = {"t": [], "q_ref": [], "q_hat": [], "q": []}
        self.keep_series = False

    def new_target(self, start: np.ndarray, goal: np.ndarray, t_s: float,
                   move_s: float) -> None:
        self.targets.append(TargetRecord(np.array(goal), np.array(start), t_s, t_s + move_s))

    def sample(self, t_s: float, q_ref: np.ndarray, q_hat: np.ndarray, q: np.ndarray) -> None:
        self._sq["q_vs_qhat"] += float(np.sum((q - q_hat) ** 2))
        self._sq["qref_vs_qhat"] += float(np.sum((q_ref - q_hat) ** 2))
        self._sq["qref_vs_q"] += float(np.sum((q_ref - q) ** 2))
        self._count += len(q)
        if self.targets:
            rec = self.targets[-1]
            rec.t.append(t_s)
            rec.q.append(q.copy())
        if self.keep_series:
            for k, v in (("t", t_s), ("q_ref", q_ref.copy()), ("q_hat", q_hat.copy()),
                         ("q", q.copy())):
                self.series[k].append(v)

    @property
    def samples(self) -> int:
        return self._count // max(self.n, 1)

    def rmse(self) -> dict[str, float]:
        n = max(self._count, 1)
        return {k: round(float(np.sqrt(v / n)), 4) for k, v in self._sq.items()}

    def per_target(self) -> dict[str, dict]:
        """`settled` (error, time) and `overshoot` over the targets, summarised."""
        error, overshoot, settle = [], [], []
        for rec in self.targets:
            t, q = np.array(rec.t), np.array(rec.q)
            hold = t >= rec.move_end_s
            if hold.sum() < 2:
                continue
            t_hold, q_hold = t[hold], q[hold]
            tail = q_hold[int(len(q_hold) * (1 - SETTLED_FRACTION)):]
            error.append(float(np.mean(np.abs(tail - rec.goal))))
            step = rec.goal - rec.start
            past = (q - rec.goal) * np.sign(step)  # > 0: beyond the goal along the move
            moved = np.abs(step) > 1e-9
            overshoot.append(float(np.where(moved, past, 0.0).max(initial=0.0)))
            outside = np.nonzero(np.any(np.abs(q_hold - rec.goal) > self.band, axis=1))[0]
            if len(outside) == 0:
                settle.append(0.0)
            elif outside[-1] < len(q_hold) - 1:
                settle.append(float(t_hold[outside[-1] + 1] - rec.move_end_s))
            else:
                settle.append(float("inf"))  # still outside the band when the hold ended
        time = _summary(settle)
        return {"settled": {"error_rad": _summary(error), "time_s": time,
                            "never": int(np.count_nonzero(~np.isfinite(settle))),
                            "band_rad": self.band, "tail_of_hold": SETTLED_FRACTION},
                "overshoot": {"rad": _summary(overshoot)}}


def _summary(values: list[float]) -> dict[str, float | None]:
    """mean over the finite values; median and max of all (inf: never); None if empty."""
    if not values:
        return {"mean": None, "median": None, "max": None}
    a = np.array(values)
    finite = a[np.isfinite(a)]

    def r(v: float) -> float | None:
        return round(float(v), 4) if np.isfinite(v) else None  # JSON has no inf

    return {"mean": r(finite.mean()) if len(finite) else None, "median": r(np.median(a)),
            "max": r(a.max())}


def grid_targets(lo: np.ndarray, hi: np.ndarray, steps: int = 15) -> np.ndarray:
    """`steps` × `steps` targets at the centres of equal divisions of the first two ranges,
    visited row by row, every other row backwards (so consecutive targets are neighbours)."""
    axes = [lo[k] + (np.arange(steps) + 0.5) * (hi[k] - lo[k]) / steps for k in range(2)]
    rows = []
    for i, a in enumerate(axes[0]):
        cols = axes[1] if i % 2 == 0 else axes[1][::-1]
        rows += [[a, b] for b in cols]
    return np.array(rows)


GRID_ORDER = ("centres of {n} equal divisions of each joint's range; joint 1 row by row, "
              "joint 2 along each row, every other row backwards (consecutive targets are "
              "neighbours)")
