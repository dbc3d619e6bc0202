"""Runge-Kutta methods from validated Butcher tableaus, for comparison.

For ``zdot = f(z)`` (``f = X_H``, ``z`` of size ``2N``) with tableau ``(A (s, s), b (s,), c (s,))``::

    K_i = f(z0 + h sum_j a_ij K_j),   i = 1..s        (explicit if A is strictly lower triangular)
    z1  = z0 + h sum_i b_i K_i

Implicit tableaus (Gauss-Legendre) are solved for the ``s * 2N`` stage values ``K`` by Newton
with the exact Jacobian from AD, from the predictor ``K_i = f(z0)``. The method runs in the
canonical coordinates ``x`` ``(2N,)`` of the retraction chart at the step's initial
configuration (``f`` the chart vector field, ``x0 = (0, y, mu, p_y)``) and then recentres (see
:mod:`geomech.integrators.lifted`): on a Lie group this is a Runge-Kutta-Munthe-Kaas method, of
the same order; on ``R^n`` it is the method itself. Since the chart moves with the state, a
Gauss-Legendre method is exactly symplectic only where the charts at different centres are
translates of one another: on products of ``R`` and ``SO(2)``, and on a configuration manifold
``N = {g = 0}`` of such a product (measured on a sleigh held to a curved terrain by a holonomic
row, ``Q = R^4`` or ``R^3 x SO(2)``: gauss1 and gauss2 below 5e-16 at h = 0.2, 0.1, 0.05). On a
non-abelian group its step is symplectic up to ``O(h^(2s+1))`` (measured: gauss2 on the SE(2)
sleigh, ``|J^T Omega J - Omega|`` = 3.6e-9 at h = 0.1, 1.3e-10 at h = 0.05; on a disk rolling on
the ground, ``N`` in ``SE(3)``, gauss1 / gauss2 / gauss3 fall by 7.2 / 30.6 / 127 from h = 0.1 to
0.05), which :meth:`RungeKutta.symplectic_on` declares. The lifted discretization maps are global
maps and stay exactly symplectic on every space. Gauss-Legendre with ``s`` stages has order
``2s`` and is symplectic (it preserves quadratic invariants).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import GeomechInputError
from .base import Integrator, make_kernel


def _order_conditions(A, b, c):
    """Residuals of the order conditions up to order 4 (the 8 rooted trees), by order."""
    e = np.ones_like(b)
    return {
        1: [b @ e - 1],
        2: [b @ c - 1 / 2],
        3: [b @ c**2 - 1 / 3, b @ A @ c - 1 / 6],
        4: [b @ c**3 - 1 / 4, b @ (c * (A @ c)) - 1 / 8, b @ A @ c**2 - 1 / 12, b @ A @ A @ c - 1 / 24],
    }


@dataclass(frozen=True)
class ButcherTableau:
    """A validated Butcher tableau: ``A (s, s)``, ``b (s,)``, ``c (s,)`` and its declared order.

    Validation: shapes, ``A 1 = c`` (row sums), the order conditions of every rooted tree up to
    ``min(order, 4)``, and the quadrature conditions ``b . c^(j-1) = 1/j`` for ``j <= order``.
    """

    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int

    def __post_init__(self):
        A, b, c = (np.asarray(x, dtype=float) for x in (self.A, self.b, self.c))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)
        s = b.size
        if A.shape != (s, s) or c.shape != (s,):
            raise GeomechInputError(f"Butcher tableau shapes A {A.shape}, b {b.shape}, c {c.shape} do not match")
        tol = 1e-12
        if np.abs(A.sum(axis=1) - c).max() > tol:
            raise GeomechInputError(f"Butcher tableau rows of A must sum to c: {A.sum(axis=1)} != {c}")
        conditions = _order_conditions(A, b, c)
        for p in range(1, min(self.order, 4) + 1):
            bad = max(abs(x) for x in conditions[p])
            if bad > tol:
                raise GeomechInputError(f"Butcher tableau fails an order-{p} condition (residual {bad:.2e})")
        for j in range(1, self.order + 1):
            if abs(b @ c ** (j - 1) - 1 / j) > 1e-11:
                raise GeomechInputError(f"Butcher tableau fails the quadrature condition B({j})")

    @property
    def stages(self) -> int:
        return self.b.size

    @property
    def explicit(self) -> bool:
        return bool(np.all(np.triu(self.A) == 0))


def gauss_legendre(s: int) -> ButcherTableau:
    """The ``s``-stage Gauss-Legendre tableau (order ``2s``): ``c`` the roots of the shifted
    Legendre polynomial, ``A`` from the collocation conditions ``sum_j a_ij c_j^(k-1) = c_i^k / k``
    (``k = 1..s``), ``b`` from ``sum_j b_j c_j^(k-1) = 1 / k``."""
    if not isinstance(s, (int, np.integer)) or s < 1:
        raise GeomechInputError(f"Gauss-Legendre needs a positive integer number of stages, got {s!r}")
    x, _ = np.polynomial.legendre.leggauss(s)
    c = (x + 1) / 2
    V = np.vander(c, s, increasing=True).T  # V[k, j] = c_j^k
    k = np.arange(1, s + 1)
    b = np.linalg.solve(V, 1 / k)
    A = np.linalg.solve(V, (c[None, :] ** k[:, None] / k[:, None])).T
    tableau = ButcherTableau(A, b, c, order=2 * s)
    # the simplifying assumption C(s) of collocation methods, checked on the result
    for kk in range(1, s + 1):
        if np.abs(A @ c ** (kk - 1) - c**kk / kk).max() > 1e-11:
            raise GeomechInputError(f"Gauss-Legendre tableau with s = {s} is inaccurate (C({kk}) fails)")
    return tableau


RK2_MIDPOINT = ButcherTableau([[0, 0], [0.5, 0]], [0, 1], [0, 0.5], order=2)
HEUN = ButcherTableau([[0, 0], [1, 0]], [0.5, 0.5], [0, 1], order=2)
RK4 = ButcherTableau(
    [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
    [1 / 6, 1 / 3, 1 / 3, 1 / 6],
    [0, 0.5, 0.5, 1],
    order=4,
)


class RungeKutta(Integrator):
    """A Runge-Kutta method for Hamilton's equations (see the module docstring)."""

    def __init__(self, tableau: ButcherTableau, name: str, symplectic=False, symmetric=False, description=""):
        self.tableau = tableau
        self.name = name
        self.order = tableau.order
        self.implicit = not tableau.explicit
        self.symplectic = symplectic
        self.symmetric = symmetric
        self.description = description

    def cache_key(self):
        t = self.tableau
        return ("rk", t.A.tobytes(), t.b.tobytes())

    def symplectic_on(self, system) -> bool:
        """A symplectic tableau (Gauss-Legendre) run in the chart at the step's initial point is
        exactly symplectic when the charts at any two centres differ by a translation of their
        coordinates (Runge-Kutta methods commute with translations, so every step is then the
        method in one global chart): on an abelian configuration space, a product of ``R`` and
        ``SO(2)`` (``c (+) w = c exp(w)`` and ``exp`` adds angles). That holds on a configuration
        manifold ``N = {g = 0}`` of such a space too, holonomic rows or not: its chart
        ``psi_c(u) = c (+) (E_I u + E_D s(u))`` has the coordinates ``E_I^T difference(c', psi_c(u))
        = u + E_I^T difference(c', c)`` at another centre ``c'`` (a graph over the independent
        coordinates; the split is piecewise constant in the centre, so each step is the method in
        one graph chart). On ``SE(2)``, ``SO(3)``, ``SE(3)`` factors the transition is not a
        translation and the defect is ``O(h^(2s+1))`` (module docstring). ``system``: a
        NonholonomicSystem or its ConfigurationSpace."""
        return self.symplectic and getattr(system, "space", system).abelian

    def _kernels(self, ocp):
        X_H = ocp.chart_vector_field_fn
        A, b = self.tableau.A, self.tableau.b
        s, N2 = self.tableau.stages, 2 * ocp.N

        if not self.implicit:

            def build(w, z0, h):
                q0, x0 = ocp.chart_point(z0)
                K = []
                for i in range(s):
                    xi = x0 + h * sum((A[i, j] * K[j] for j in range(i) if A[i, j] != 0), ca.DM.zeros(N2))
                    K.append(X_H(q0, xi))
                x1 = x0 + h * sum((b[i] * K[i] for i in range(s) if b[i] != 0), ca.DM.zeros(N2))
                return w, w, ocp.recentre_fn(q0, x1)

            return [(make_kernel(ocp.symbol, ocp.nz, 0, build), 1.0)]

        def build(w, z0, h):
            q0, x0 = ocp.chart_point(z0)
            K = [w[i * N2 : (i + 1) * N2] for i in range(s)]
            r = []
            for i in range(s):
                xi = x0 + h * sum((A[i, j] * K[j] for j in range(s)), ca.DM.zeros(N2))
                r.append(K[i] - X_H(q0, xi))
            x1 = x0 + h * sum((b[i] * K[i] for i in range(s)), ca.DM.zeros(N2))
            f0 = X_H(q0, x0)
            return ca.vertcat(*[f0] * s), ca.vertcat(*r), ocp.recentre_fn(q0, x1)

        return [(make_kernel(ocp.symbol, ocp.nz, s * N2, build), 1.0)]
