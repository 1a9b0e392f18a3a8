"""Wire lengths for the identification's fit, computed beside the loop, never in its buffers."""

from __future__ import annotations

import numpy as np

from runtime.control.control_step import ControlStep


def lengths_m(step: ControlStep, q: np.ndarray, f_n: np.ndarray | None = None,
              compliance: np.ndarray | None = None) -> np.ndarray:
    """`ControlStep.lengths` with a compliance of one's own, through a binding of one's own:
    the fit runs beside the loop (the console's thread), which uses the step's buffers."""
    extra = np.array(step.step.input("l_extra"), dtype=float)
    c = np.array(step.step.input("compliance"), dtype=float) if compliance is None else compliance
    strain = np.zeros(len(extra)) if f_n is None else c * f_n
    return step.module["loaded_lengths"](q, strain, extra)[0].copy()


def free_lengths_m(step: ControlStep) -> np.ndarray:
    """Per wire, the free length the estimator stretches: H(q0) + the length outside the path."""
    q0 = step.body.calibration.q0
    return lengths_m(step, q0) + np.array(step.step.input("l_extra"), dtype=float)
