"""Small exact solvers, written as CasADi expressions so they generate to plain C.

Box-constrained convex QPs here have at most four variables (wires of a module,
or its master joints), so the exact optimum is found by enumerating every
active set (free / at lower / at upper: 3ⁿ ≤ 81 faces), solving the free part
of each, and keeping the best feasible candidate. With a positive definite
Hessian the optimum lies on exactly one face, where it is the unconstrained
minimiser of that face, so the enumeration cannot miss it; a separate KKT test
reports whether the answer is right, independent of how it was found.
"""

from __future__ import annotations

import itertools

import casadi as ca

BIG = 1e300  # objective of "no candidate yet"


def box_qp(P: ca.SX, c: ca.SX, lo: ca.SX, hi: ca.SX, feas_tol: ca.SX) -> ca.SX:
    """argmin ½xᵀPx + cᵀx s.t. lo ≤ x ≤ hi, for a small dense positive definite P."""
    n = P.size1()
    best_x = ca.SX(lo)
    best_obj = ca.SX(BIG)
    for pattern in itertools.product((0, 1, 2), repeat=n):
        free = [i for i in range(n) if pattern[i] == 0]
        fixed = [i for i in range(n) if pattern[i] != 0]
        x = [lo[i] if pattern[i] == 1 else hi[i] for i in range(n)]
        feasible = ca.SX(1)
        if free:
            rhs = -ca.vertcat(*[c[i] + sum((P[i, j] * x[j] for j in fixed), ca.SX(0))
                                for i in free])
            sol = solve_spd(P[free, free], rhs)
            for k, i in enumerate(free):
                x[i] = sol[k]
                feasible = ca.logic_and(feasible, ca.logic_and(x[i] >= lo[i] - feas_tol,
                                                               x[i] <= hi[i] + feas_tol))
        xv = ca.vertcat(*x)
        obj = 0.5 * ca.dot(xv, P @ xv) + ca.dot(c, xv)
        better = ca.logic_and(feasible, obj < best_obj)
        best_x = ca.if_else(better, xv, best_x)
        best_obj = ca.if_else(better, obj, best_obj)
    return ca.fmin(ca.fmax(best_x, lo), hi)


def box_qp_kkt_ok(P: ca.SX, c: ca.SX, lo: ca.SX, hi: ca.SX, x: ca.SX, tol: ca.SX) -> ca.SX:
    """1 when x satisfies the KKT conditions of the box QP within `tol`, else 0.

    Bounds hold exactly; where x sits at a bound the gradient may only push
    outwards; elsewhere the gradient vanishes. Checked independently of the solver.
    """
    g = P @ x + c
    ok = ca.SX(1)
    for i in range(P.size1()):
        at_lo = x[i] <= lo[i] + tol
        at_hi = x[i] >= hi[i] - tol
        inside = ca.logic_and(x[i] >= lo[i], x[i] <= hi[i])
        gscale = tol * (1 + ca.fabs(c[i]) + ca.norm_1(P[i, :]) * (ca.fabs(x[i]) + 1))
        stationary = ca.logic_or(ca.logic_or(ca.logic_and(at_lo, g[i] >= -gscale),
                                             ca.logic_and(at_hi, g[i] <= gscale)),
                                 ca.fabs(g[i]) <= gscale)
        ok = ca.logic_and(ok, ca.logic_and(inside, stationary))
    return ok


def solve_spd(A: ca.SX, b: ca.SX) -> ca.SX:
    """Solve A x = b for a small symmetric positive definite A by an unrolled Cholesky."""
    n = A.size1()
    L = [[ca.SX(0)] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))
            L[i][j] = ca.sqrt(s) if i == j else s / L[j][j]
    y = [ca.SX(0)] * n
    for i in range(n):
        y[i] = (b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i]
    x = [ca.SX(0)] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))) / L[i][i]
    return ca.vertcat(*x)
