"""How each kind of signal looks, chosen by its entity's last name (writer side).

One colour for each role in every view: references (and commands) grey,
estimates (q̂, H(q̂) and what judges them) blue, the simulator's truth
orange, measurements (the motors' replies) green; the physical units of an
underactuated master in a purple of their own; flags and counts apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import rerun as rr

GREY = (140, 140, 140)
BLUE = (31, 119, 180)
ORANGE = (255, 127, 14)
GREEN = (44, 160, 44)
RED = (214, 39, 40)
PURPLE = (148, 103, 189)
BROWN = (140, 86, 75)
UNIT = (*PURPLE, 110)  # one physical joint of a master, many at once: translucent

REFERENCE, ESTIMATE, TRUTH, MEASURED = GREY, BLUE, ORANGE, GREEN

#: leaf name -> (legend name, colour, line width)
_SERIES = {
    "q_ref": ("q_ref", REFERENCE, 2.0),
    "q_hat": ("q̂", ESTIMATE, 3.0),  # under the thinner truth, still visible where they agree
    "q_true": ("q (sim)", TRUTH, 1.5),
    "qhat_minus_q": ("q̂ − q", ESTIMATE, 1.5),
    "qref_minus_qhat": ("q_ref − q̂", REFERENCE, 1.5),
    "f_ref": ("f_ref", REFERENCE, 2.0),
    "f_meas": ("f measured", MEASURED, 1.5),
    "dl_meas": ("l − l0 measured", MEASURED, 2.0),
    "H_qhat": ("H(q̂)", ESTIMATE, 1.5),
    "residual": ("residual", ESTIMATE, 1.5),
    "torque_cmd": ("commanded", REFERENCE, 2.0),
    "torque_meas": ("measured", MEASURED, 1.5),
    "angle": ("angle", MEASURED, 1.5),
    "velocity": ("velocity", MEASURED, 1.5),
    "temperature": ("temperature", MEASURED, 1.5),
    "iterations": ("iterations", PURPLE, 1.5),
    "converged": ("converged", GREEN, 1.5),
    "tau_unmet": ("unmet torque", RED, 1.5),
    "qp_ok": ("qp_ok", GREEN, 1.5),
    "tick_us": ("tick", ESTIMATE, 1.0),
    "period_us": ("period", REFERENCE, 1.0),
}


def series_style(entity: str, instances: Sequence[str]) -> rr.SeriesLines:
    """Legend names, colours and widths of an entity's instances (recorder column leaves)."""
    units = entity.rstrip("/").endswith("/units")
    names, colors, widths = [], [], []
    for leaf in instances:
        name, color, width = (leaf, UNIT, 1.0) if units else _SERIES.get(leaf, (leaf, BROWN,
                                                                                 1.5))
        names.append(name)
        colors.append(color)
        widths.append(width)
    return rr.SeriesLines(names=names, colors=colors, widths=widths)


@dataclass(frozen=True, slots=True)
class DrawingStyle:
    color: tuple[int, ...]
    link_color: tuple[int, ...]
    point_radius: float = 0.004
    link_radius: float = 0.005
    wire_radius: float = 0.0015


def drawing_style(path: str) -> DrawingStyle:
    """Blue for the estimate (from q̂), orange for the simulator's truth."""
    if path.rstrip("/").endswith("/truth"):
        return DrawingStyle((*ORANGE, 200), (*ORANGE, 140))
    return DrawingStyle((*BLUE, 255), (*BLUE, 180))
