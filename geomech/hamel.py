"""Nonholonomic (Hamel) equations in adapted coordinates, generic in the basis.

With ``e_A`` the columns of ``rho(q)``, ``l(q, y) = 1/2 y^T G_D(q) y - V(q)``, the bracket
``[X, Y]^i = X^j d_j Y^i - Y^j d_j X^i`` and the structure functions
``c_AB^C = (Pi(q) [e_A, e_B])^C``, Hamel's equations read::

    qdot = rho(q) y
    d/dt (dl/dy^A) = c_BA^C (dl/dy^C) y^B + rho_A^i dl/dq^i   (+ forces in the basis)

They are the Lagrange-d'Alembert principle written in the basis: with ``L(q, v) = 1/2 v^T M v - V``
and ``v = rho y``, the left side minus the right side is ``rho^T ID(q, v, vdot)``, where
``ID(q, v, vdot) = M vdot + C(q, v) v + dV/dq`` (the Euler-Lagrange, on a Lie group the
Euler-Poincare, expression of ``L``) is the inverse dynamics that Pinocchio's ``rnea`` computes:
the structure functions are what ``d/dt`` of ``rho`` leaves of ``d/dt dL/dv`` once projected by
``rho^T``. With ``vdot = rho ydot + (d/dt rho(q)) y``::

    ydot = F(q, y) + B(q) u,
    F    = -G_D^{-1} rho^T ID(q, rho y, (d rho [T(q) rho y]) y)      (k,)

(``T(q)`` maps a velocity to the rate of the coordinates ``q``: ``I`` on ``R^n``). Nothing is
assumed of ``G_D`` (not constant) or of ``c`` (not zero). ``B = I`` is the paper's convention (the
control enters ``ydot`` directly); forces in the basis give ``B = G_D^{-1}``.

Size of the expressions: ``ID`` by the recursive Newton-Euler algorithm grows linearly with the
number of joints (where derivatives of ``G_D`` grow with its ``k^2`` entries), ``d rho [.]`` is one
forward sweep (``jtimes``, where a full Jacobian would be ``nv`` times larger), and ``G_D^{-1}`` is
applied by a symbolic ``LDL^T`` factorisation (``G_D`` is positive definite), about ``k^3 / 3``
nodes against ``3 k^3`` for casadi's generic QR-based ``solve``.
"""

from __future__ import annotations

import casadi as ca

from .errors import symbolic_memory


def directional_derivative(expr: ca.SX, x: ca.SX, v) -> ca.SX:
    """``d expr(x) [v]``, of the same shape as ``expr`` (one forward sweep, ``jtimes``)."""
    v = ca.reshape(v, x.numel(), 1) if isinstance(v, (ca.SX, ca.DM)) else ca.DM(v).reshape((x.numel(), 1))
    return ca.reshape(ca.jtimes(ca.vec(expr), x, v), expr.shape[0], expr.shape[1])


def spd_solver(G: ca.SX):
    """``b -> G^{-1} b`` for a symmetric positive definite SX ``G`` ``(k, k)``: one symbolic
    ``LDL^T`` factorisation (no pivoting, which positive definiteness allows; an approximate
    minimum degree ordering keeps a sparse ``G`` sparse), shared by every right-hand side."""
    if G.shape[0] == 0:
        return lambda b: ca.SX(b)
    upper = ca.triu(G)
    D, LT, p = ca.ldl(upper + ca.triu(G, False).T, True)
    return lambda b: ca.ldl_solve(ca.SX(b), D, LT, p)


def hamel_drift(q: ca.SX, y: ca.SX, rho: ca.SX, Pi: ca.SX, G_D: ca.SX, V: ca.SX) -> ca.SX:
    """The ``(k,)`` drift of Hamel's equations as written above, in any coordinates ``q`` ``(n,)``
    in which ``rho`` ``(n, k)``, ``Pi`` ``(k, n)``, ``G_D`` ``(k, k)`` and ``V`` are expressions (a
    chart's, for example): the coordinate formula that :func:`newton_euler_drift` is checked against.
    The bracket term is ``(Pi^T p) . [v, e_A]`` with ``p = G_D y``, ``v = rho y`` and
    ``[v, e_A] = d e_A [v] - d v [e_A]`` (``y`` held fixed)."""
    v = rho @ y
    p = G_D @ y
    lag = 0.5 * ca.dot(y, p) - V
    Pp = Pi.T @ p
    bracket_term = directional_derivative(rho, q, v).T @ Pp - rho.T @ ca.jtimes(v, q, Pp, True)
    rhs = bracket_term + rho.T @ ca.gradient(lag, q) - directional_derivative(G_D @ y, q, v)
    return spd_solver(G_D)(rhs)


@symbolic_memory("building Hamel's equations of the system")
def newton_euler_drift(q: ca.SX, y: ca.SX, rho: ca.SX, tangent: ca.SX, G_D: ca.SX, inverse_dynamics) -> ca.SX:
    """The ``(k,)`` drift ``F(q, y) = -G_D^{-1} rho^T ID(q, v, rhodot y)`` (see the module
    docstring): ``rho`` ``(nv, k)`` and ``G_D`` ``(k, k)`` expressions in ``q`` ``(nq,)``,
    ``tangent`` the ``(nq, nv)`` map ``T(q)`` from a velocity to the rate of ``q``,
    ``inverse_dynamics(v, a)`` the ``(nv,)`` joint forces ``ID(q, v, a)``."""
    v = rho @ y
    rho_rate_y = directional_derivative(rho, q, tangent @ v) @ y  # (d/dt rho(q)) y, (nv,)
    return -spd_solver(G_D)(rho.T @ inverse_dynamics(v, rho_rate_y))
