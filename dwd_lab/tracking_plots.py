"""PNG plots of `dwd bench tracking`: q_ref, q̂ and q against time (as the paper's figure),
each RMSE and the overshoot against the control rate, the model-error study, and a sweep's
error per robot as built, with and without identification.

matplotlib is a development dependency; the robot computer never needs it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

ZOOM_S = 12.0  # the right-hand panels: the first seconds of the run, where the moves show
LABELS = (("q_vs_qhat", "q vs q̂"), ("qref_vs_qhat", "q_ref vs q̂"), ("qref_vs_q", "q_ref vs q"))


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise SystemExit("dwd bench tracking --plot needs matplotlib: pip install matplotlib "
                         "(it is in the project's dev extra)") from None
    return plt


def write_plots(runs: list[dict], folder: Path,
                study: list[tuple[str, dict]] | None = None) -> list[Path]:
    plt = _pyplot()
    folder.mkdir(parents=True, exist_ok=True)
    rigid = [r for r in runs if "paper_measure" in r]
    sweep = len({(str(r.get("as_built")), bool(r.get("identify"))) for r in rigid}) > 1
    written = [_time_series(plt, run, folder, sweep) for run in runs if run.get("series")]
    if study is not None:
        written.append(_study(plt, study, folder))
    elif sweep:
        written.append(_per_robot(plt, rigid, folder))
    elif len(runs) > 1:
        written.append(_versus_rate(plt, runs, folder))
    return written


def _per_robot(plt: Any, runs: list[dict], folder: Path) -> Path:
    """Per robot as built, per rate: the paper's measure (target vs q after each hold) and
    q vs q̂, with and without identification."""
    rates = sorted({r["rate_hz"] for r in runs}, reverse=True)
    robots = sorted({str(r["as_built"]) for r in runs})
    fig, axes = plt.subplots(1, len(rates), figsize=(6.5 * len(rates), 5.4), squeeze=False)
    x = np.arange(len(robots))
    bars = [("target_vs_q", False, "target vs q, description", "tab:red", None),
            ("target_vs_q", True, "target vs q, identified", "tab:red", "//"),
            ("q_vs_qhat", False, "q vs q̂, description", "tab:blue", None),
            ("q_vs_qhat", True, "q vs q̂, identified", "tab:blue", "//")]
    for ax, rate in zip(axes[0], rates, strict=True):
        for j, (key, ident, label, color, hatch) in enumerate(bars):
            by = {str(r["as_built"]): r["paper_measure"]["after_hold"][key] for r in runs
                  if r["rate_hz"] == rate and bool(r.get("identify")) == ident}
            if not by:
                continue
            ax.bar(x + (j - 1.5) * 0.2, [by.get(k, np.nan) for k in robots], width=0.2,
                   color=color, alpha=0.55 if ident else 0.9, hatch=hatch, label=label)
        lines = (((0.04, "--", "aim at 500 Hz, identified: target vs q"),
                  (0.02, ":", "aim at 500 Hz, identified: q vs q̂")) if rate >= 500 else
                 ((0.177, "--", "paper: target vs q"), (0.087, ":", "paper: q vs q̂")))
        for level, style, what in lines:
            ax.axhline(level, ls=style, lw=1.0, color="k", label=what)
        n = next(r["targets"] for r in runs if r["rate_hz"] == rate)
        ax.set_title(f"rigid arm at {rate:g} Hz, {n} grid targets", fontsize=9)
        ax.set_xticks(x, [f"robot {k}" for k in robots])
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].set_ylabel("RMSE after each hold [rad]")
    for ax in axes[0]:
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
    fig.suptitle("robots as built, without and with identification", fontsize=11)
    fig.tight_layout()
    path = folder / "tracking_per_robot.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _time_series(plt: Any, run: dict, folder: Path, sweep: bool = False) -> Path:
    """Joint 1 and joint 2 (q_ref, q̂, q), then the errors, whole run and its first seconds."""
    series = {k: np.array(v) for k, v in run["series"].items()}
    t = series["t"] - series["t"][0]
    fig, axes = plt.subplots(3, 2, figsize=(13, 8), sharex="col", sharey="row",
                             gridspec_kw={"width_ratios": [3, 1], "height_ratios": [2, 2, 1.3]})
    zoom = t <= ZOOM_S
    for col, keep in ((0, slice(None)), (1, zoom)):
        for k in range(2):
            ax = axes[k, col]
            for key, style, label in (("q_ref", "k--", "q_ref"), ("q_hat", "b-", "q̂"),
                                      ("q", "r-", "q (truth)")):
                ax.plot(t[keep], series[key][keep, k], style, lw=0.7, label=label)
        ax = axes[2, col]
        for k, color in ((0, "tab:red"), (1, "tab:orange")):
            ax.plot(t[keep], 1e3 * (series["q_ref"] - series["q"])[keep, k], "-", color=color,
                    lw=0.6, label=f"q_ref − q, joint {k + 1}")
            ax.plot(t[keep], 1e3 * (series["q"] - series["q_hat"])[keep, k], ":", color=color,
                    lw=0.8, label=f"q − q̂, joint {k + 1}")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    for k in range(2):
        axes[k, 0].set_ylabel(f"joint {k + 1} [rad]")
    axes[2, 0].set_ylabel("error [mrad]")
    axes[0, 0].legend(loc="upper right", ncol=3)
    axes[2, 0].legend(loc="upper right", ncol=4, fontsize=7)
    axes[2, 0].set_xlabel("time in CONTROL [s]")
    axes[2, 1].set_xlabel(f"the first {ZOOM_S:g} s")
    r = run["rmse"]
    fig.suptitle(f"rigid arm, {run['targets']} grid targets at {run['rate_hz']:g} Hz: RMSE "
                 f"q vs q̂ {r['q_vs_qhat']}, q_ref vs q̂ {r['qref_vs_qhat']}, q_ref vs q "
                 f"{r['qref_vs_q']} rad (paper at ~50 Hz: 0.087, 0.145, 0.177)")
    fig.tight_layout()
    which = (f"_robot{run.get('as_built')}".replace(" ", "_")
             + ("_identified" if run.get("identify") else "")) if sweep else ""
    path = folder / f"tracking_{run['rate_hz']:g}hz{which}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _versus_rate(plt: Any, runs: list[dict], folder: Path) -> Path:
    runs = sorted(runs, key=lambda r: r["rate_hz"])
    rates = [r["rate_hz"] for r in runs]
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for key, label in LABELS:
        line, = ax.plot(rates, [r["rmse"][key] for r in runs], "o-", label=f"RMSE {label}")
        ax.axhline(runs[0]["paper"][key], ls=":", lw=1.0, color=line.get_color())
    ax.plot(rates, [r["overshoot"]["rad"]["mean"] for r in runs], "s--",
            label="overshoot (mean per target)")
    ax.plot(rates, [r["settled"]["error_rad"]["mean"] for r in runs], "^--",
            label="settled error (mean)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(rates, [f"{r:g}" for r in rates])
    ax.set_xlabel("control rate [Hz]")
    ax.set_ylabel("[rad]")
    ax.set_title("rigid arm, 225 targets (dotted: the paper's RMSEs at ~50 Hz)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = folder / "tracking_vs_rate.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _study(plt: Any, study: list[tuple[str, dict]], folder: Path) -> Path:
    names = [name for name, _ in study]
    y = np.arange(len(names))
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.45 * len(names) + 1.5), sharey=True)
    for ax, pick, title in ((axes[0], lambda run: run, "rigid arm"),
                            (axes[1], lambda run: run.get("continuum"), "continuum arm")):
        for j, (key, label) in enumerate(LABELS):
            values = [(pick(run) or {}).get("rmse", {}).get(key, np.nan) for _, run in study]
            ax.barh(y + (j - 1) * 0.27, values, height=0.27, label=label)
        ax.set_title(f"{title}: RMSE [rad]")
        ax.grid(alpha=0.3, axis="x")
    axes[0].set_yticks(y, names)
    axes[0].invert_yaxis()
    axes[1].legend(fontsize=8)
    rate = next(run["rate_hz"] for _, run in study if "rate_hz" in run)
    fig.suptitle(f"model-error study at {rate:g} Hz: each realism term of the simulator off")
    fig.tight_layout()
    path = folder / "tracking_model_errors.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
