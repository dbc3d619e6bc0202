r"""The states of multiple shooting's segment starts in local coordinates.

A state ``z = (q, y, mu, p_y)`` ``(nz,)`` is written around a reference configuration ``qbar``
as ``x = (d, y, mu, p_y)`` ``(2N,)`` with ``q = qbar (+) d``; ``[z' - z]`` is the local difference
``(difference(q, q'), y' - y, mu' - mu, p_y' - p_y)`` ``(2N,)``. The group's ``(+)`` and
``difference`` and their derivatives are the configuration space's
(:meth:`geomech.space.ConfigurationSpace.integrate_derivative`,
:meth:`~geomech.space.ConfigurationSpace.difference_derivatives`), on a configuration manifold
``N = {g = 0}`` those of its chart (``d`` of size ``n = nv - h``): this module only stacks them
with the identity on ``(y, mu, p_y)``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["SegmentStates"]


class _ManifoldMaps:
    """``(+)``, ``difference`` and their derivatives for the chart of a configuration manifold
    ``N = {g = 0}`` (:mod:`geomech.manifold`): ``q_ref (+) d`` is ``psi_q_ref(d)`` and
    ``difference(qa, qb)`` the coordinates ``E_I^T difference(qa, qb)`` of ``qb`` in the chart at ``qa``
    (``d`` ``(n,)``)."""

    def __init__(self, system):
        chart = system.chart
        c, u = ca.SX.sym("c", system.nq), ca.SX.sym("u", system.n)
        qa, qb = ca.SX.sym("qa", system.nq), ca.SX.sym("qb", system.nq)
        psi = chart.psi_fn(c, u)
        d = chart.coordinates_fn(qa, qb)
        self._psi = ca.Function("psi", [c, u], [psi, ca.jacobian(psi, u)])
        self._difference = ca.Function("coordinates", [qa, qb], [d, ca.jacobian(d, qa), ca.jacobian(d, qb)])

    def integrate(self, q, d):
        return np.array(self._psi(q, d)[0]).ravel()

    def integrate_derivative(self, q, d):
        value, D = self._psi(q, d)
        return np.array(value).ravel(), np.array(D)

    def difference(self, qa, qb):
        return np.array(self._difference(qa, qb)[0]).ravel()

    def difference_derivatives(self, qa, qb):
        d, d_a, d_b = self._difference(qa, qb)
        return np.array(d).ravel(), np.array(d_a), np.array(d_b)


def configuration_maps(system):
    """The ``(+)``/``difference`` maps of the chart coordinates of ``system``: its configuration
    space's, or on a configuration manifold ``N`` its chart's (cached on the system)."""
    if not system.h:
        return system.space
    if system.__dict__.get("_shooting_maps") is None:
        system.__dict__["_shooting_maps"] = _ManifoldMaps(system)
    return system.__dict__["_shooting_maps"]


class SegmentStates:
    """Local coordinates of the states of one optimal control problem ``ocp``."""

    def __init__(self, ocp):
        self.space = configuration_maps(ocp.system)
        self.nq, self.nv, self.nz, self.N = ocp.nq, ocp.n, ocp.nz, ocp.N

    def state(self, q_ref, local) -> np.ndarray:
        """The state ``(q_ref (+) d, y, mu, p_y)`` ``(nz,)`` of local coordinates ``(d, y, mu, p_y)``."""
        return np.concatenate([self.space.integrate(q_ref, local[: self.nv]), local[self.nv :]])

    def state_derivative(self, q_ref, local) -> np.ndarray:
        """``d state / d local`` ``(nz, 2N)``."""
        D = np.zeros((self.nz, 2 * self.N))
        D[: self.nq, : self.nv] = self.space.integrate_derivative(q_ref, local[: self.nv])[1]
        D[self.nq :, self.nv :] = np.eye(self.nz - self.nq)
        return D

    def local(self, q_ref, z) -> np.ndarray:
        """The local coordinates ``(difference(q_ref, q), y, mu, p_y)`` ``(2N,)`` of a state."""
        return np.concatenate([self.space.difference(q_ref, z[: self.nq]), z[self.nq :]])

    def local_difference(self, za, zb):
        """``[zb - za]`` ``(2N,)`` and its derivatives in ``za`` and ``zb`` ``(2N, nz)``."""
        d, d_a, d_b = self.space.difference_derivatives(za[: self.nq], zb[: self.nq])
        rest = self.nz - self.nq
        A, B = np.zeros((2 * self.N, self.nz)), np.zeros((2 * self.N, self.nz))
        A[: self.nv, : self.nq], B[: self.nv, : self.nq] = d_a, d_b
        A[self.nv :, self.nq :], B[self.nv :, self.nq :] = -np.eye(rest), np.eye(rest)
        return np.concatenate([d, zb[self.nq :] - za[self.nq :]]), A, B
