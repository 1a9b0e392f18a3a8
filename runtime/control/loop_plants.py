"""The plant side of the stability check: a module linearised about rest, as the motors see it.

Two models, both continuous-time and discretised with a zero-order hold over
one control period:

- `rigid_plant`: stiff wires, the rotors riding in M(q) (`J/r² GᵀG`), state
  [δq, δq̇]. The motors' own damping (MIT Kd about the planned wire speed)
  acts on the joints as `Kd/r² GᵀG/(1 + ε)`.
- `elastic_plant`: each wire a spring EA/(l_extra + H(q)) between the module
  and its rotor (J/r² of mass on the wire), state [δq, δq̇, δy, δẏ] with y the
  wire the motor has paid out (what it measures, −r·sign·θ). The rotors ring
  on the wires (about 19 Hz on the rigid arm); the motors' Kd damps them
  where they are, at the motor's own rate. The wire's internal loss and the
  gearbox's drag are not known to the runtime and left out (both damp).

Every function returns (Ad, Bd, C_θ, C_ω, D_θ): the discrete plant for the
four motor torques held over the period, the motor angles and velocities it
reports, and the angles' dependence on the torque applied while they were
measured (the stretch the estimator models, in the rigid model only: in the
elastic one the stretch is part of the state).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Evaluate = Callable[[str, dict], dict]
Plant = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class RestPoint:
    """What both models need at one rest pose."""

    q: np.ndarray
    f_n: np.ndarray  # the tensions that hold it
    G: np.ndarray  # nw × nq
    h: np.ndarray  # H(q)
    K: np.ndarray  # ∂/∂q (Gᵀf + τ_gravity + τ_elastic) at fixed f
    D: np.ndarray  # joint damping
    radius_m: float
    sign: np.ndarray
    rotor_inertia: float
    compliance: np.ndarray  # 1/EA the estimator models, per wire (0: stiff)
    l_extra: np.ndarray
    kd_motor: np.ndarray  # per wire, the motors' own Kd in this state (0 in tension mode)

    @property
    def motor(self) -> np.ndarray:
        return 1.0 / (self.sign * self.radius_m)  # f = T·motor, θ = −l·motor


def rigid_plant(p: RestPoint, m_links: np.ndarray, dt: float) -> Plant:
    """x = [δq, δq̇]; θ read from the (modelled) stretched wire."""
    nw, nq = p.G.shape
    motor, strain = p.motor, p.compliance * p.f_n
    M = m_links + p.rotor_inertia / p.radius_m ** 2 * p.G.T @ p.G
    d_motor = p.G.T @ np.diag(p.kd_motor / p.radius_m ** 2 / (1 + strain)) @ p.G
    m_inv = np.linalg.inv(M)
    a = np.zeros((2 * nq, 2 * nq))
    a[:nq, nq:] = np.eye(nq)
    a[nq:, :nq] = -m_inv @ p.K
    a[nq:, nq:] = -m_inv @ (p.D + d_motor)
    b = np.vstack([np.zeros((nq, nw)), -m_inv @ p.G.T @ np.diag(motor)])
    ad, bd = zoh(a, b, dt)
    # l = (H + extra)/(1 + c·f) − extra: ∂l/∂q = G/(1 + c·f), ∂l/∂f = −c·(H + extra)/(1 + c·f)²
    c_th = np.hstack([-np.diag(motor / (1 + strain)) @ p.G, np.zeros((nw, nq))])
    d_th = np.diag(motor * p.compliance * (p.h + p.l_extra) / (1 + strain) ** 2 * motor)
    c_om = np.hstack([np.zeros((nw, nq)), -np.diag(motor) @ p.G])
    return ad, bd, c_th, c_om, d_th


def elastic_plant(p: RestPoint, m_links: np.ndarray, dt: float,
                  axial_stiffness_n: float) -> Plant:
    """x = [δq, δq̇, δy, δẏ]: links on wire springs, each wire wound by a rotor.

    The wire pulls with k·(G δq − δy) on the link (−Gᵀ·) and on the rotor, which
    the motor torque drives: m_r ÿ = δf_wire − δT·motor − (Kd/r²) ẏ.
    """
    nw, nq = p.G.shape
    motor = p.motor
    m_r = p.rotor_inertia / p.radius_m ** 2
    k = axial_stiffness_n / (p.l_extra + p.h)
    n = 2 * nq + 2 * nw
    iq, iv = slice(0, nq), slice(nq, 2 * nq)
    iy, iyd = slice(2 * nq, 2 * nq + nw), slice(2 * nq + nw, n)
    wire = np.zeros((nw, n))  # δf_wire as a function of the state
    wire[:, iq], wire[:, iy] = np.diag(k) @ p.G, -np.diag(k)
    m_inv = np.linalg.inv(m_links)
    a, b = np.zeros((n, n)), np.zeros((n, nw))
    a[iq, iv] = np.eye(nq)
    a[iv] = -m_inv @ p.G.T @ wire
    a[iv, iq] -= m_inv @ p.K
    a[iv, iv] -= m_inv @ p.D
    a[iy, iyd] = np.eye(nw)
    a[iyd] = wire / m_r
    a[iyd, iyd] -= np.diag(p.kd_motor / p.radius_m ** 2 / m_r)
    b[iyd] = -np.diag(motor) / m_r
    ad, bd = zoh(a, b, dt)
    c_th, c_om = np.zeros((nw, n)), np.zeros((nw, n))
    c_th[:, iy], c_om[:, iyd] = -np.diag(motor), -np.diag(motor)
    return ad, bd, c_th, c_om, np.zeros((nw, nw))


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ẋ = a x + b u with u held over dt."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    e = expm(aug * dt)
    return e[:n, :n], e[:n, n:]


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring a degree-16 Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.25))) if norm > 0.25 else 0)
    x = a / 2.0 ** squarings
    out, term = np.eye(len(a)), np.eye(len(a))
    for k in range(1, 17):
        term = term @ x / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out
