"""Nonholonomic (Hamel) equations in adapted coordinates, generic in the basis.

With ``e_A`` the columns of ``rho(q)``, ``l(q, y) = 1/2 y^T G_D(q) y - V(q)``, the bracket
``[X, Y]^i = X^j d_j Y^i - Y^j d_j X^i`` and the structure functions
``c_AB^C = (Pi(q) [e_A, e_B])^C``, Hamel's equations read::

    qdot = rho(q) y
    d/dt (dl/dy^A) = c_BA^C (dl/dy^C) y^B + rho_A^i dl/dq^i   (+ forces in the basis)

Since ``dl/dy = G_D y``, ``d/dt (G_D y) = (dG_D[rho y]) y + G_D ydot`` and so::

    ydot = F(q, y) + B(q) u,
    F    = G_D^{-1} ( c_BA^C (G_D y)_C y^B + rho^T dl/dq - (dG_D[rho y]) y )     (k,)

Nothing is assumed of ``G_D`` (not constant) or of ``c`` (not zero). ``B = I`` is the paper's
convention (the control enters ``ydot`` directly); forces in the basis give ``B = G_D^{-1}``.
"""

from __future__ import annotations

import casadi as ca


def directional_derivative(expr: ca.SX, x: ca.SX, v) -> ca.SX:
    """``d expr(x) [v]``, of the same shape as ``expr``."""
    return ca.reshape(ca.jacobian(ca.vec(expr), x) @ v, expr.shape[0], expr.shape[1])


def structure_functions(q: ca.SX, rho: ca.SX, Pi: ca.SX):
    """``c[A][B]`` = the ``(k,)`` SX vector ``c_AB^C = (Pi [e_A, e_B])^C``."""
    k = rho.shape[1]
    d_rho = [ca.jacobian(rho[:, a], q) for a in range(k)]
    c = [[None] * k for _ in range(k)]
    for a in range(k):
        for b in range(k):
            bracket = d_rho[b] @ rho[:, a] - d_rho[a] @ rho[:, b]
            c[a][b] = Pi @ bracket
    return c


def hamel_drift(q: ca.SX, y: ca.SX, rho: ca.SX, Pi: ca.SX, G_D: ca.SX, V: ca.SX) -> ca.SX:
    """The ``(k,)`` drift ``F(q, y)`` of Hamel's equations (see the module docstring)."""
    k = rho.shape[1]
    qdot = rho @ y
    p = G_D @ y
    lag = 0.5 * ca.dot(y, p) - V
    c = structure_functions(q, rho, Pi)
    bracket_term = ca.vertcat(*[
        sum((y[b] * ca.dot(c[b][a], p) for b in range(k)), ca.SX(0)) for a in range(k)])
    rhs = bracket_term + rho.T @ ca.gradient(lag, q) - directional_derivative(G_D, q, qdot) @ y
    return ca.solve(G_D, rhs)
