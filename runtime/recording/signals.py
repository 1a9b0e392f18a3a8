"""The standard blocks of a module, the motors and the loop, under the entity paths of `paths`.

One block per array the loop has (q̂ over the masters, f_ref over the wires,
one motor quantity over the motors…), so a tick fills each with one
assignment, or names the array as the block's `source` once. Retire a
module's blocks when it is detached.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from runtime.recording import paths
from runtime.recording.columns import ScalarBlock
from runtime.recording.recorder import Recorder


def _retire_all(obj: Any) -> None:
    for f in fields(obj):
        block = getattr(obj, f.name)
        if isinstance(block, ScalarBlock):
            block.retire()


@dataclass(frozen=True, slots=True)
class ModuleBlocks:
    """Per master: q_ref, q_hat, q_ref − q̂ (and q_true, q̂ − q, units in simulation); per
    wire: f_ref, f_meas, dl_meas, H_qhat, residual; the estimator's residual, iterations,
    converged; the QP's tau_unmet, qp_ok."""

    q_ref: ScalarBlock
    q_hat: ScalarBlock
    qref_minus_qhat: ScalarBlock
    f_ref: ScalarBlock
    f_meas: ScalarBlock
    dl_meas: ScalarBlock
    H_qhat: ScalarBlock
    residual: ScalarBlock
    estimator: ScalarBlock
    qp: ScalarBlock
    q_true: ScalarBlock | None = None
    qhat_minus_q: ScalarBlock | None = None
    units: ScalarBlock | None = None  # every physical joint, in its master's coordinate

    @classmethod
    def open(cls, rec: Recorder, module: str, masters: Sequence[str], wires: Sequence[str], *,
             truth: bool = False, units: Mapping[str, Sequence[str]] | None = None
             ) -> ModuleBlocks:
        """`units` maps a master to its physical joints (recorded when `truth`)."""
        joints = [paths.joint(module, q) for q in masters]
        lines = [paths.wire(module, w) for w in wires]
        unit_names = [f"{q}/units/{j}" for q, js in (units or {}).items() for j in js]
        return cls(
            q_ref=rec.scalars("/", paths.across(joints, "q_ref")),
            q_hat=rec.scalars("/", paths.across(joints, "q_hat")),
            qref_minus_qhat=rec.scalars("/", paths.across(joints, "qref_minus_qhat")),
            f_ref=rec.scalars("/", paths.across(lines, "f_ref")),
            f_meas=rec.scalars("/", paths.across(lines, "f_meas")),
            dl_meas=rec.scalars("/", paths.across(lines, "dl_meas")),
            H_qhat=rec.scalars("/", paths.across(lines, "H_qhat")),
            residual=rec.scalars("/", paths.across(lines, "residual")),
            estimator=rec.scalars(paths.estimator(module), paths.ESTIMATOR_FIELDS),
            qp=rec.scalars(paths.qp(module), paths.QP_FIELDS),
            q_true=rec.scalars("/", paths.across(joints, "q_true")) if truth else None,
            qhat_minus_q=rec.scalars("/", paths.across(joints, "qhat_minus_q"))
            if truth else None,
            units=rec.scalars(paths.entity(module, "joints"), unit_names)
            if truth and unit_names else None,
        )

    def retire(self) -> None:
        _retire_all(self)


@dataclass(frozen=True, slots=True)
class MotorBlocks:
    """One block per motor quantity, across the motors in the config's order."""

    torque_cmd: ScalarBlock
    torque_meas: ScalarBlock
    angle: ScalarBlock
    velocity: ScalarBlock
    temperature: ScalarBlock

    @classmethod
    def open(cls, rec: Recorder, motors: Sequence[str]) -> MotorBlocks:
        names = [paths.motor(m) for m in motors]
        return cls(*(rec.scalars("/", paths.across(names, f)) for f in paths.MOTOR_FIELDS))

    def retire(self) -> None:
        _retire_all(self)


def loop_block(rec: Recorder) -> ScalarBlock:
    """/loop/tick_us (what the tick took), /loop/period_us (time since the last tick) and
    /loop/tick (its index)."""
    return rec.scalars(paths.LOOP, paths.LOOP_FIELDS)
