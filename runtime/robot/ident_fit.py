"""The identification's fit: each wire's stretch and friction band from its motor's angle, torque.

The module rests on its joint stops (its calibration pose q0, fixed by contact)
while the excitation (`runtime.robot.excitation`) cycles each wire's tension.
At a fixed pose the only things that turn a motor are the wire stretching and
the friction between the motor and the wire, so each wire is fitted alone:

- the motor holds the wire at `f_in` = reported torque / (sign·r);
- the Wire Detach Unit (and the gearbox) hold back a band F(T) = a + b·T, so the
  wire's tension T lags f_in like a play (Coulomb friction, quasi-static):
  T_k = clip(T_(k−1), (f_in − a)/(1 + b), (f_in + a)/(1 − b));
- the wire paid out x = −sign·r·(θ − θ_start) = c − C·T, C its compliance (m/N)
  over the free length the estimator models (relay + H(q0)): EA = L/C.

For fixed (a, b) the fit is linear in (c, C); (a, b) are found by Gauss-Newton
(Levenberg-Marquardt) from a coarse grid. The covariance is the residual's
variance × (JᵀJ)⁻¹, inflated for the residual's correlation from sample to
sample (an AR(1) estimate): the samples of a slow ramp are not independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

PARAMS = ("c_m", "compliance_m_per_n", "band_n", "band_per_n")
_GRID_A = (0.0, 1.0, 2.5, 5.0, 10.0)
_GRID_B = (0.0, 0.03, 0.06, 0.1, 0.15)
_B_MAX = 0.5


@dataclass(frozen=True, slots=True)
class WireFit:
    """One wire's fitted values, their standard deviations and how well each model fits."""

    values: dict[str, float]  # PARAMS
    sigma: dict[str, float]
    cov: np.ndarray  # PARAMS × PARAMS: the fit's covariance plus the jackknife's
    rms_fit_m: float  # residual of the fitted model
    rms_nominal_m: float  # residual of the nominal model (its EA, no friction; offset fitted)
    samples: int
    correlation: float  # lag-1 correlation of the residual (the covariance is inflated by it)

    def band_at(self, tension_n: float) -> tuple[float, float]:
        """The friction band a + b·T at this wire tension, and its standard deviation."""
        g = np.array([0.0, 0.0, 1.0, tension_n])
        return (self.values["band_n"] + self.values["band_per_n"] * tension_n,
                math.sqrt(max(float(g @ self.cov @ g), 0.0)))


def play(f_in: np.ndarray, a: float, b: float) -> np.ndarray:
    """The wire's tension behind a band a + b·T of Coulomb friction (quasi-static)."""
    lo = (f_in - a) / (1.0 + b)
    hi = (f_in + a) / (1.0 - b)
    out = np.empty_like(f_in)
    t = float(f_in[0])
    for k, (low, high) in enumerate(zip(lo.tolist(), hi.tolist(), strict=True)):
        t = low if t < low else high if t > high else t
        out[k] = t
    return out


def _linear(x_m: np.ndarray, tension: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(c, C) of x = c − C·T by least squares, and the residual."""
    A = np.column_stack([np.ones_like(tension), -tension])
    coef, *_ = np.linalg.lstsq(A, x_m, rcond=None)
    return coef, x_m - A @ coef


def fit_wire(x_m: np.ndarray, f_in_n: np.ndarray, nominal_compliance_m_per_n: float,
             blocks: np.ndarray | None = None) -> WireFit:
    """Fit one wire's (c, C, a, b) to its paid-out wire `x_m` under motor tension `f_in_n`.

    `blocks` (an index per sample: the excitation's cycles) adds a delete-one-block
    jackknife to the uncertainty: how much the values move when one cycle is left
    out, which the covariance alone misses where the model is not exactly the plant's.
    """
    x_m, f_in_n = np.asarray(x_m, float), np.asarray(f_in_n, float)
    n = len(x_m)
    if n < 20 or float(np.ptp(f_in_n)) <= 0.0:
        raise ValueError(f"{n} samples over a {float(np.ptp(f_in_n)):.1f} N tension range: "
                         "nothing to fit")
    values, cov, rms, rho = _fit(x_m, f_in_n)
    if blocks is not None and len(np.unique(blocks)) >= 3:
        ids = np.unique(blocks)
        # the play needs its whole input: a left-out cycle still drives it, it is not counted
        jack = np.array([[_fit(x_m, f_in_n, blocks != k)[0][p] for p in PARAMS] for k in ids])
        d = jack - jack.mean(axis=0)
        cov = cov + (len(ids) - 1) / len(ids) * (d.T @ d)
    sd = dict(zip(PARAMS, np.sqrt(np.maximum(np.diag(cov), 0.0)).tolist(), strict=True))
    _, r_nom = _offset_only(x_m, f_in_n, nominal_compliance_m_per_n)
    return WireFit(values, sd, cov, rms, math.sqrt(float(r_nom @ r_nom) / n), n, rho)


def _fit(x_m: np.ndarray, f_in_n: np.ndarray, keep: np.ndarray | None = None
         ) -> tuple[dict[str, float], np.ndarray, float, float]:
    """Values, covariance, residual RMS and its lag-1 correlation; `keep`: the samples the
    residual counts (the play still runs through all of them)."""
    n = len(x_m) if keep is None else int(keep.sum())
    sel = slice(None) if keep is None else keep

    def rss(a: float, b: float) -> float:
        _, r = _linear(x_m[sel], play(f_in_n, a, b)[sel])
        return float(r @ r)

    a, b = min(((a, b) for a in _GRID_A for b in _GRID_B),
               key=lambda ab: rss(*ab))
    mu = 1e-3
    cost = rss(a, b)
    for _ in range(40):
        J, r, _ = _jacobian(x_m, f_in_n, a, b, sel)
        g = J[:, 2:].T @ r
        H = J[:, 2:].T @ J[:, 2:]
        step = np.linalg.solve(H + mu * np.diag(np.diag(H) + 1e-30), g)
        a_try, b_try = max(a + step[0], 0.0), min(max(b + step[1], 0.0), _B_MAX - 1e-6)
        c_try = rss(a_try, b_try)
        if c_try < cost:
            done = abs(a_try - a) < 1e-4 and abs(b_try - b) < 1e-7
            a, b, cost, mu = a_try, b_try, c_try, mu / 3
            if done:
                break
        else:
            mu *= 8
            if mu > 1e8:
                break
    J, r, coef = _jacobian(x_m, f_in_n, a, b, sel)
    rho = _lag1(r)
    inflate = (1.0 + rho) / (1.0 - rho) if rho > 0 else 1.0
    s2 = float(r @ r) / max(n - len(PARAMS), 1) * inflate
    scale = np.linalg.norm(J, axis=0) + 1e-300  # columns span 1e-5..1e2: invert scaled
    Js = J / scale
    cov = s2 * np.linalg.inv(Js.T @ Js) / np.outer(scale, scale)
    values = dict(zip(PARAMS, (float(coef[0]), float(coef[1]), float(a), float(b)),
                      strict=True))
    return values, cov, math.sqrt(float(r @ r) / n), rho


def _offset_only(x_m: np.ndarray, f_in: np.ndarray, compliance: float
                 ) -> tuple[float, np.ndarray]:
    """The nominal model: the description's compliance, no friction; only the offset fitted."""
    pred = -compliance * f_in
    c = float(np.mean(x_m - pred))
    return c, x_m - pred - c


def _jacobian(x_m: np.ndarray, f_in: np.ndarray, a: float, b: float, sel: Any = slice(None)
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """d(model)/d(c, C, a, b) at the best (c, C) for (a, b), the residual (x − model) and
    that (c, C), over the samples `sel`. (a, b) by central differences of the play
    (piecewise smooth)."""
    t = play(f_in, a, b)
    coef, r = _linear(x_m[sel], t[sel])
    C = coef[1]
    da, db = 1e-3 * max(1.0, a), 1e-5
    dt_da = (play(f_in, a + da, b) - play(f_in, max(a - da, 0.0), b)) / (a + da - max(a - da,
                                                                                        0.0))
    b_lo = max(b - db, 0.0)
    dt_db = (play(f_in, a, b + db) - play(f_in, a, b_lo)) / (b + db - b_lo)
    J = np.column_stack([np.ones_like(t), -t, -C * dt_da, -C * dt_db])[sel]
    return J, r, coef


def _lag1(r: np.ndarray) -> float:
    r = r - r.mean()
    den = float(r @ r)
    if den <= 0.0 or len(r) < 3:
        return 0.0
    return float(np.clip((r[1:] @ r[:-1]) / den, 0.0, 0.99))
