"""Bounded inputs in the Pontryagin Hamiltonian: the saturated control and its smoothing.

For the cost ``1/2 u^T W u`` with ``W`` diagonal and box bounds ``lo <= u <= hi``, the maximiser of
``p_y^T B u - C(u)`` over the box is, per input, the clipped unconstrained one: with
``s = W^-1 B^T p_y``, ``u*_i = clip(s_i, lo_i, hi_i)``. Its Hamiltonian is ``C^1`` but not ``C^2`` at
the switches ``s_i = lo_i, hi_i``, where Newton-type shooting loses its convergence. geomech smooths
the clip: with the centre ``c = (lo + hi)/2``, the half-width ``r = (hi - lo)/2`` and
``z = (s - c)/r``::

    u*_eps = c + r phi_eps(z),    phi_eps(z) = (sqrt((z + 1)^2 + eps^2) - sqrt((z - 1)^2 + eps^2)) / 2

strictly increasing, strictly inside ``(lo, hi)``, ``phi_0 = clip(z, -1, 1)``; ``phi_eps(z) - z`` is
``O(eps^2)`` away from the switches and ``O(eps)`` at them. The Hamiltonian's input part is the
integral of ``u*_eps`` in ``sigma = B^T p_y`` (so that ``dH/dp_y = B u*_eps`` exactly)::

    H_u = W (c^2/2 + r c z + r^2 Phi_eps(z)),      Phi_eps(z) = (G(z + 1) - G(z - 1))/2 - 1/2,
    G(a) = (a sqrt(a^2 + eps^2) + eps^2 asinh(a / eps)) / 2

which is ``1/2 W s^2`` between the switches as ``eps -> 0``: the smoothed problem is the
convex-conjugate one of a cost that tends to ``1/2 u^T W u`` with the bounds as barriers. Unbounded
inputs keep ``u*_i = s_i``, ``H_u = 1/2 W s_i^2``. Shooting follows ``eps -> 0`` by continuation
(:func:`geomech.solve`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["saturated_control"]


def _phi(z, eps):
    return 0.5 * (ca.sqrt((z + 1) ** 2 + eps**2) - ca.sqrt((z - 1) ** 2 + eps**2))


def _Phi(z, eps):
    G = lambda a: 0.5 * (a * ca.sqrt(a**2 + eps**2) + eps**2 * ca.asinh(a / eps))  # noqa: E731
    return 0.5 * (G(z + 1) - G(z - 1)) - 0.5


def saturated_control(sigma, weights, lower, upper, eps):
    """``(u* (m,), H_u)`` for ``sigma = B^T p_y`` (SX ``(m,)``), the diagonal ``weights`` ``(m,)``,
    bounds ``lower``/``upper`` ``(m,)`` (``+-inf`` where unbounded) and ``eps > 0``."""
    u, H = [], ca.SX(0)
    for i in range(sigma.shape[0]):
        W, s = float(weights[i]), sigma[i] / float(weights[i])
        if np.isfinite(lower[i]) and np.isfinite(upper[i]):
            c, r = 0.5 * (lower[i] + upper[i]), 0.5 * (upper[i] - lower[i])
            z = (s - c) / r
            u.append(c + r * _phi(z, eps))
            H += W * (0.5 * c * c + r * c * z + r * r * _Phi(z, eps))
        else:
            u.append(s)
            H += 0.5 * W * s * s
    return ca.vertcat(*u), H
