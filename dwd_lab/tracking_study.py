"""The studies of `dwd bench tracking`: the control rate, and the model errors.

The model-error study runs the experiment once with the simulator's default
realism and once with each realism term switched off (a sim config in
`studies/model_errors/`, each usable alone as `--sim-config`), then with the
estimator's own model terms changed (wire stretch off; radius growth on). What
a term costs is how much better the run is without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dwd_lab.tracking_run import CONTINUUM, RIGID
from runtime.core.errors import ConfigError

STUDY_DIR = Path("studies/model_errors")


@dataclass(frozen=True)
class Variant:
    name: str
    sim_config: str | None  # a file in STUDY_DIR, None: the default realism
    estimator: str = "declared"
    arms: tuple[str, ...] = (RIGID, CONTINUUM)


MODEL_ERRORS = (
    Variant("default realism", None),
    Variant("no WDU friction", "no_wdu_friction.yaml"),
    Variant("no gearbox friction", "no_gearbox_friction.yaml"),
    Variant("inextensible wire (estimator: stiff)", "inextensible_wire.yaml", "stiff"),
    Variant("no radius growth", "no_radius_growth.yaml"),
    Variant("exact encoder", "exact_encoder.yaml"),
    Variant("no feedback latency", "no_latency.yaml"),
    Variant("no velocity noise", "no_velocity_noise.yaml"),
    Variant("no backlash", "no_backlash.yaml"),
    Variant("equal angles (units tied)", "equal_angles.yaml", arms=(CONTINUUM,)),
    Variant("all of these off (est.: stiff)", "ideal.yaml", "stiff"),
    Variant("estimator: stiff wires", None, "stiff"),
    Variant("estimator: + radius growth", None, "stretch+growth"),
)


def study_jobs(base: dict, folder: Path = STUDY_DIR) -> list[tuple[str, dict]]:
    """(variant name, job) for every variant and arm; ConfigError if a file is missing."""
    out = []
    for v in MODEL_ERRORS:
        sim = None
        if v.sim_config is not None:
            path = folder / v.sim_config
            if not path.is_file():
                raise ConfigError(f"{path}: missing (the model-error study's sim configs are in "
                                  f"{folder}/; run from the project folder)")
            sim = path
        for arm in v.arms:
            if arm == CONTINUUM and not base["random"]:
                continue
            out.append((v.name, {**base, "arm": arm, "sim_config": sim,
                                 "estimator": v.estimator, "series": False}))
    return out


def model_error_table(named: list[tuple[str, dict]]) -> list[str]:
    """One line per variant: the rigid arm's RMSEs and settled error, the continuum arm's."""
    rows: dict[str, dict] = {}
    for name, run in named:
        rows.setdefault(name, {})[run["module"]] = run
    head = (f"{'variant':36s} {'rigid: q-q̂':>11s} {'qref-q̂':>8s} {'qref-q':>8s} "
            f"{'settled':>8s} {'overshoot':>9s} | {'continuum: q-q̂':>15s} {'qref-q':>8s}")
    lines = [head, "-" * len(head)]
    for name, by_arm in rows.items():
        r, c = by_arm.get(RIGID), by_arm.get(CONTINUUM)
        if r is None:
            left = " " * 48
        elif "failed" in r:
            left = f"{'FAILED (below)':>48s}"
        else:
            left = (f"{r['rmse']['q_vs_qhat']:11.4f} {r['rmse']['qref_vs_qhat']:8.4f} "
                    f"{r['rmse']['qref_vs_q']:8.4f} {_num(r['settled']['error_rad']['mean']):>8s} "
                    f"{_num(r['overshoot']['rad']['mean']):>9s}")
        if c is None:
            right = ""
        elif "failed" in c:
            right = f"{'FAILED (below)':>24s}"
        else:
            right = f"{c['rmse']['q_vs_qhat']:15.4f} {c['rmse']['qref_vs_q']:8.4f}"
        lines.append(f"{name:36s} {left} | {right}")
    return lines


def rate_table(runs: list[dict]) -> list[str]:
    """The rate study: one line per rate (rigid arm), each RMSE, overshoot and settled error."""
    head = (f"{'rate Hz':>7s} {'bw Hz':>6s} {'q-q̂':>7s} {'qref-q̂':>7s} {'qref-q':>7s} "
            f"{'settled':>8s} {'overshoot':>9s} {'t_settle':>8s} {'never':>5s} "
            f"{'continuum q-q̂':>14s} {'qref-q':>7s}")
    lines = [head, "-" * len(head)]
    for run in sorted(runs, key=lambda r: r["rate_hz"]):
        r, c = run["rmse"], run.get("continuum")
        s = run["settled"]
        lines.append(
            f"{run['rate_hz']:7g} {run['bandwidth_hz'][0]:6.3g} {r['q_vs_qhat']:7.4f} "
            f"{r['qref_vs_qhat']:7.4f} {r['qref_vs_q']:7.4f} {_num(s['error_rad']['mean']):>8s} "
            f"{_num(run['overshoot']['rad']['mean']):>9s} {_num(s['time_s']['median']):>8s} "
            f"{s['never']:5d}" + ("" if c is None else
                                  f" {c['rmse']['q_vs_qhat']:14.4f} {c['rmse']['qref_vs_q']:7.4f}"))
    return lines


def _num(v: float | None) -> str:
    return "never" if v is None else f"{v:.4f}"
