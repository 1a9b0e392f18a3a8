"""The identification's second phase: each wire's moment arms, from the corners of the joint range.

Pressed into a corner of its joint range (every master on a stop), the module
rests at a pose known relative to the calibration pose: the stops' distance is
the joint's range, whatever the joint offset that moves both stops together.
There each wire's measured length change since calibration, less the stretch
the identified EA gives at the tensions held (the wire's tension taken on the
side of its friction band that its motion there left it on), is the as-built
H(q_c) − H(q0). What the description's H misses of it, per wire, is fitted as a
constant correction of its moment arms D (m per rad, or m per m):

    l − l0 = L(q) + D·(q − q0)

with 2^n − 1 corners for n masters (3 for two): n values per wire from 2^n − 1
differences. This is where routing points, link lengths and the winding radius
show in the motors' data; a correction linear in q is what three corners can
separate (a curvature would need more poses than the stops give).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from runtime.control.control_step import ControlStep
from runtime.model.wiring import Wiring
from runtime.robot.excitation import ExcitationPlan
from runtime.robot.ident_lengths import lengths_m

STILL_UM = 30.0  # a wire moving more than this over a corner's window: not at rest there


@dataclass(frozen=True)
class CornerFit:
    moment_arm: np.ndarray  # wires × masters: D
    sigma: np.ndarray  # wires × masters
    rms_um: float  # what D leaves unexplained at the corners (µm)
    rms_nominal_um: float  # the description's error at the corners (µm)
    returned_um: float  # back on the calibration stops: the largest length change since θ0
    still: bool  # every wire at rest through every corner's averaged window (± STILL_UM)


def fit_corners(step: ControlStep, wiring: Wiring, t_s: np.ndarray, theta_rad: np.ndarray,
                plan: ExcitationPlan, compliance: np.ndarray, band_n: np.ndarray,
                band_per_n: np.ndarray) -> CornerFit:
    """D from the rests in every corner (samples: ticks × wires, raw; the excitation's time)."""
    body = step.body
    cal = body.calibration
    r, sign = wiring.radius_m, np.asarray(wiring.sign, float)
    theta0 = np.asarray(step.step.input("theta0"), float)
    x = -sign * r * (theta_rad - theta0)  # wire paid out since calibration, per tick
    extra = np.array(step.step.input("l_extra"), dtype=float)

    def lengths(q: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
        return lengths_m(step, q, f, compliance)

    ref = lengths(cal.q0, cal.tension_n)
    dq, err, noise, still = [], [], [], True
    before = plan.corners_from_s
    for c in plan.corners:
        rest = (t_s >= c.rest_s[0]) & (t_s <= c.rest_s[1])
        came = (t_s >= before) & (t_s < c.rest_s[0])
        before = c.rest_s[1]
        x_c = x[rest].mean(axis=0)
        still = still and bool(np.all(np.ptp(x[rest], axis=0) <= 1e-6 * STILL_UM))
        moved = x_c - x[came][0] if came.any() else np.zeros_like(x_c)
        f = c.tension_n
        # paid out: the module pulled the wire from the motor, its tension above the motor's
        t_wire = np.where(moved > 0, (f + band_n) / (1 - band_per_n),
                          (f - band_n) / (1 + band_per_n))
        err.append(x_c - (lengths(c.q, t_wire) - ref))
        dq.append(c.q - cal.q0)
        # the tension within its band is not known better than its half-width / √3
        noise.append(compliance * (lengths(c.q) + extra)
                     * (band_n + band_per_n * f) / math.sqrt(3))
    dq_m, err_m, noise_m = np.array(dq), np.array(err), np.array(noise)
    D = np.linalg.lstsq(dq_m, err_m, rcond=None)[0].T  # wires × masters
    res = err_m - dq_m @ D.T
    dof = max(len(dq_m) - dq_m.shape[1], 1)
    inv = np.linalg.inv(dq_m.T @ dq_m)
    var = np.maximum(np.sum(res ** 2, axis=0) / dof, np.mean(noise_m ** 2, axis=0))
    sigma = np.sqrt(np.outer(var, np.diag(inv)))
    back = np.abs(x[t_s >= plan.duration_s - 0.5]).max() if len(x) else math.nan
    return CornerFit(D, sigma, 1e6 * float(np.sqrt(np.mean(res ** 2))),
                     1e6 * float(np.sqrt(np.mean(err_m ** 2))), 1e6 * float(back), still)
