"""One run of `dwd bench tracking`: one arm, one rate, one simulator set-up, in its own session.

Through the runtime the operator uses (attach, wait engaged, calibrate, wait
settled, control — the command table and the state machine), in lock-step
with the simulator; the truth is read every few ticks by a loop observer.
A job is a plain dict so that it crosses into a worker process (`--jobs`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from dwd_lab.tracking import GRID_ORDER, TrackingLog, grid_targets
from runtime.control.trajectory import PEAK_SPEED_FACTOR
from runtime.core.errors import ConfigError, DwdError, RefusedCommand
from runtime.operator.commands import execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session

RIGID, CONTINUUM = "rigid_arm", "continuum_arm"
SAMPLE_HZ = 100.0  # the truth is read every round(rate / this) ticks (every tick up to 100 Hz)
# The simulator's radius growth (one 1 mm wire diameter per layer of ten wraps on the 10 mm
# pulley: d²/(2π·w)), for the estimator's growth term when a run switches it on
GROWTH_M_PER_RAD = 0.001 ** 2 / (2 * np.pi * 0.010)
ESTIMATORS = ("declared", "stiff", "stretch", "growth", "stretch+growth")


def estimator_model(body: Any, which: str) -> dict | None:
    """`ControlStep.set_estimator_model` arguments for a named variant; None: the declared."""
    if which == "declared":
        return None
    stretch = body.control.wire_stretch
    if "stretch" in which and stretch is None:
        raise ConfigError(f"--estimator {which}: the description declares no wire_stretch "
                          "(control.estimator.wire_stretch) to model")
    out: dict = {"axial_stiffness_n": None, "extra_length_m": 0.0,
                 "radius_growth_m_per_rad": GROWTH_M_PER_RAD if "growth" in which else 0.0}
    if "stretch" in which:
        out.update(axial_stiffness_n=stretch.axial_stiffness_n,
                   extra_length_m=stretch.extra_length_m)
    return out


def _ready(s: Any, arm: str, estimator: str, identify: bool = False) -> tuple[Any, str | None]:
    """The arm in CONTROL; with `identify`, identified after calibrating (`identify <arm>`):
    returns the module and what identify said (None: not asked)."""
    for line in (f"attach {arm}", f"wait engaged {arm} 60"):
        execute(s, line)
    m = s.robot.get(arm)
    model = estimator_model(m.body, estimator)
    if model is not None:  # before calibrating: l0 depends on it
        s.at_boundary(lambda: m.control.set_estimator_model(**model))
    for line in (f"calibrate {arm}", f"wait settled {arm} 15"):
        execute(s, line)
    said = None
    if identify:
        try:
            said = execute(s, f"identify {arm}")
        except RefusedCommand as exc:  # a module it does not apply to: run on the description
            said = f"refused: {exc}"
    execute(s, f"control {arm}")
    return m, said


class UnitTruth:
    """A module with more joints than masters (the continuum arm: seven units share each
    bending master) is estimated under the equal-angle assumption, q̂ for every unit. Against
    the units' own truth: each unit's angle against q̂ (what the estimate is worth unit by
    unit) and against its master's true mean (how far the assumption itself is off)."""

    def __init__(self, rev: np.ndarray) -> None:
        self.rev = rev
        self.vs_qhat = self.vs_mean = 0.0
        self.n = 0
        self._of: np.ndarray | None = None  # per revolute unit, its master (the names' order)
        self._keep: np.ndarray | None = None

    def add(self, truth: Any, q_hat: np.ndarray) -> None:
        if self._keep is None:
            master = np.asarray(truth.names.joint_master)
            self._keep = self.rev[master]
            self._of = master[self._keep]
        if len(self._of) <= np.count_nonzero(self.rev):  # a joint per master: nothing to add
            return
        unit = np.asarray(truth.joint_as_master)[self._keep]
        self.vs_qhat += float(np.sum((unit - q_hat[self._of]) ** 2))
        self.vs_mean += float(np.sum((unit - np.asarray(truth.q_master)[self._of]) ** 2))
        self.n += len(self._of)

    def figures(self) -> dict:
        return {"units_vs_qhat": round(float(np.sqrt(self.vs_qhat / self.n)), 4),
                "units_vs_equal_angle": round(float(np.sqrt(self.vs_mean / self.n)), 4)}


def run_targets(opts: RunOptions, arm: str, targets: np.ndarray | None, n_random: int,
                hold_s: float, keep_series: bool, estimator: str = "declared",
                identify: bool = False) -> dict:
    """Visit the targets (or `n_random` seeded ones) and measure against the truth."""
    wall0 = time.perf_counter()
    every = max(1, round(opts.rate_hz / SAMPLE_HZ))
    with open_session(opts, []) as s:
        if s.world is None:
            raise DwdError("dwd bench tracking needs the simulator (it reads the truth)")
        m, identified = _ready(s, arm, estimator, identify)
        rev = np.array([x.type == "revolute" for x in m.body.masters])
        log = TrackingLog(int(rev.sum()))
        log.keep_series = keep_series
        prismatic: list[float] = []
        residual: list[float] = []
        ticks, truth_next = [0], [None]
        units = UnitTruth(rev)

        def observe(t_s: float, result: Any) -> None:
            # In lock-step the plant advances once a tick's commands are all in, so the truth
            # read after tick k's exchange is the instant t_k + dt that tick k+1's replies, q̂
            # and q_ref describe: it is kept and paired with them.
            if m.state is not State.CONTROL or not m.stepped:
                truth_next[0] = None
                return
            ticks[0] += 1
            residual.append(float(m.control.out.residual_m[0]))
            truth = truth_next[0]
            if truth is not None:
                q_true, q_hat = truth.q_master, m.control.out.q_hat
                log.sample(t_s, m.control.q_ref[rev], q_hat[rev], q_true[rev])
                if not rev.all():
                    prismatic.append(float(np.max(np.abs(q_true[~rev] - q_hat[~rev]))))
                units.add(truth, q_hat)
            truth_next[0] = None if (ticks[0] + 1) % every else s.world.truth().modules[arm]

        s.loop.observers.append(observe)
        lo, hi = m.body.q_lo, m.body.q_hi
        if targets is None:
            targets = lo + (0.1 + 0.8 * s.rng.random((n_random, len(lo)))) * (hi - lo)
        moves = []
        for goal in targets:
            start = m.control.q_ref.copy()
            took = s.at_boundary(lambda g=goal: m.target(np.asarray(g), s.loop.t_s))
            moves.append(took)
            log.new_target(start[rev], np.asarray(goal)[rev], s.loop.t_s, took)
            s.advance(took + hold_s)
            if m.state is not State.CONTROL:
                raise DwdError(f"{arm} left CONTROL during the run (state {m.state}); see the "
                               "notes of `dwd run` with the same options")
        sim_s = s.loop.t_s
        gains = m.control.gains
        robot = s.world.as_built()
    out = {"module": arm, "rate_hz": opts.rate_hz, "seed": opts.seed,
           "sim_config": None if opts.sim_config is None else str(opts.sim_config),
           "as_built": "exact model" if robot is None else robot,
           "estimator": estimator, "identify": identify, "identified": identified,
           "targets": len(targets),
           "order": GRID_ORDER.format(n=round(np.sqrt(len(targets)))) if n_random == 0
           else f"{n_random} random targets, uniform in the middle 80 % of every range "
                f"(seed {opts.seed})",
           "move": {"profile": "minimum jerk, peak speed max_speed per master "
                               f"(duration {PEAK_SPEED_FACTOR}·|Δq|/max_speed, largest "
                               "over the masters)",
                    "max_speed": [round(float(v), 4) for v in m.body.control.max_speed],
                    "duration_s": {"mean": round(float(np.mean(moves)), 3),
                                   "min": round(float(np.min(moves)), 3),
                                   "max": round(float(np.max(moves)), 3)}},
           "hold_s": hold_s, "sampled_every_ticks": every,
           "bandwidth_hz": [round(float(b), 3) for b in gains.bandwidth_hz],
           "motor_kd_nm_s_rad": gains.motor_kd_nm_s_rad,
           "rmse": log.rmse(), "paper_measure": log.paper_measure(), **log.per_target(),
           "residual_mm": {k: round(1e3 * float(np.percentile(residual, p)), 3) for k, p in
                           (("median", 50), ("p99", 99), ("max", 100))} if residual else None,
           "samples": log.samples,
           "sim_s": round(sim_s, 1), "wall_s": round(time.perf_counter() - wall0, 1)}
    if prismatic:
        out["prismatic_error_mm_max"] = round(1000 * max(prismatic), 2)
    if units.n:
        out["units"] = units.figures()
    if keep_series:
        out["series"] = {k: np.array(v).tolist() for k, v in log.series.items()}
    return out


def run_job(job: dict) -> dict:
    """One process's work: the rigid arm's grid or the continuum arm's random targets."""
    opts = RunOptions(bus="sim", rate_hz=job["rate"], generated=Path(job["generated"]),
                      seed=job["seed"], sim_config=job["sim_config"],
                      as_built=job.get("as_built"))
    if job["arm"] == RIGID:
        targets = grid(opts, job["steps"])
        return run_targets(opts, RIGID, targets, 0, job["hold"], job["series"],
                           job["estimator"], job.get("identify", False))
    return run_targets(opts, job["arm"], None, job["random"], job["hold"], False,
                       job["estimator"], job.get("identify", False))


def guarded_job(job: dict) -> dict:
    """A job that fails (the module freed, not settled, a bad configuration) is a row that says
    why, not the end of the whole bench: the jobs already finished keep their figures."""
    from runtime.core.errors import DwdError

    try:
        return run_job(job)
    except DwdError as exc:
        return {"module": job["arm"], "rate_hz": job["rate"], "failed": str(exc)}


def grid(opts: RunOptions, steps: int) -> np.ndarray:
    from runtime.model.catalog import Catalog

    with Catalog(opts.generated).load(RIGID) as mod:
        body = mod.body
        assert body is not None
        return grid_targets(body.q_lo, body.q_hi, steps)
