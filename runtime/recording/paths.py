"""Entity paths of a dwd recording: the one place the loop, the writer and the blueprint agree on.

A person looking for a signal finds it where the robot has it:
`/{module}/joints/{master}/{q_ref,q_hat,q_true}` (and `.../units/{joint}` for
each physical joint reduced to its master), the errors
`/{module}/joints/{master}/{qhat_minus_q,qref_minus_qhat}`,
`/{module}/wires/{wire}/{f_ref,f_meas,dl_meas,H_qhat,residual}`,
`/motors/{motor}/{torque_cmd,torque_meas,angle,velocity,temperature}`,
`/{module}/estimator/…`, `/{module}/qp/…`, `/{module}/state`, `/log`,
`/phases`, `/loop/{tick_us,period_us,tick}` and the 3D drawings
`/world/{module}/estimate` and `/world/{module}/truth`.

Those are the recorder's column names. In the file, the columns that are drawn
in one plot share one entity, one value each per row (`series`): e.g.
`/{module}/joints/{master}/q` holds q_ref, q̂ and q, and `.../error` both
errors — a row's time and id are stored once for all of them, which is most
of what a scalar costs in a rerun file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

JOINT_FIELDS = ("q_ref", "q_hat", "q_true")
ERROR_FIELDS = ("qhat_minus_q", "qref_minus_qhat")  # q̂ − q (simulation), q_ref − q̂
WIRE_FIELDS = ("f_ref", "f_meas", "dl_meas", "H_qhat", "residual")  # residual: l − l0 − H(q̂)
MOTOR_FIELDS = ("torque_cmd", "torque_meas", "angle", "velocity", "temperature")
ESTIMATOR_FIELDS = ("residual", "iterations", "converged")
QP_FIELDS = ("tau_unmet", "qp_ok")
LOOP_FIELDS = ("tick_us", "period_us", "tick")  # tick: the loop tick's index (0, 1, …)
LOG = "/log"
PHASES = "/phases"
LOOP = "/loop"
MOTORS = "/motors"
WORLD = "/world"


def first_blueprint_file(recording: str | Path) -> Path:
    """Where a recording's first blueprint waits while the file is written (`x.rrd` →
    `x.rbl`). A finished file holds its last blueprint only (the viewer activates whichever
    blueprint store comes last in a file, and `rerun rrd optimize` reorders stores), so the
    first one stays outside it: a file cut short opens on it (`dwd view` passes it along),
    and it is removed once the file is finished."""
    return Path(recording).with_suffix(".rbl")


def entity(*parts: str) -> str:
    """`/a/b/c` from its parts; parts may hold slashes, empty parts are dropped."""
    names = [p for part in parts for p in str(part).split("/") if p]
    if not names:
        raise ValueError("an entity path needs at least one name")
    return "/" + "/".join(names)


def joint(module: str, master: str) -> str:
    return entity(module, "joints", master)


def unit(module: str, master: str, joint_name: str) -> str:
    """A physical joint's value reduced to its master's coordinate (e.g. one continuum unit)."""
    return entity(module, "joints", master, "units", joint_name)


def wire(module: str, wire_name: str) -> str:
    return entity(module, "wires", wire_name)


def motor(name: str) -> str:
    return entity(MOTORS, name)


def estimator(module: str) -> str:
    return entity(module, "estimator")


def qp(module: str) -> str:
    return entity(module, "qp")


def state(module: str) -> str:
    return entity(module, "state")


def drawing(module: str, truth: bool = False) -> str:
    """The 3D drawing of a module's links and wires: from q̂, or the simulator's truth."""
    return entity(WORLD, module, "truth" if truth else "estimate")


def across(parents: Sequence[str], field: str) -> tuple[str, ...]:
    """One field under several parents: the columns of a block filled from one array."""
    return tuple(entity(p, field) for p in parents)


#: column leaf -> the series (entity) it is drawn in, beside its parent's other leaves
SERIES = {"q_ref": "q", "q_hat": "q", "q_true": "q",
          "qhat_minus_q": "error", "qref_minus_qhat": "error",
          "f_ref": "tension", "f_meas": "tension", "dl_meas": "length", "H_qhat": "length",
          "torque_cmd": "torque", "torque_meas": "torque",
          "tick_us": "timing", "period_us": "timing"}


def series(column: str) -> tuple[str, str]:
    """(entity in the file, instance name) of a recorder column: `…/shoulder/q_hat` is
    instance q_hat of `…/shoulder/q`; `…/close/units/jaw_left_j0` is one of
    `…/close/units`; a leaf with no series of its own is an entity alone."""
    parent, _, leaf = column.rpartition("/")
    if parent.rsplit("/", 1)[-1] == "units":
        return parent, leaf
    group = SERIES.get(leaf)
    return (f"{parent}/{group}", leaf) if group else (column, leaf)
