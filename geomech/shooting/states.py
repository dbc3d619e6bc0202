r"""The states of multiple shooting's segment starts in local coordinates.

A state ``z = (q, y, mu, p_y)`` ``(nz,)`` is written around a reference configuration ``qbar``
as ``x = (d, y, mu, p_y)`` ``(2N,)`` with ``q = qbar (+) d``; ``[z' - z]`` is the local difference
``(difference(q, q'), y' - y, mu' - mu, p_y' - p_y)`` ``(2N,)``. The group's ``(+)`` and
``difference`` and their derivatives are the configuration space's
(:meth:`geomech.space.ConfigurationSpace.integrate_derivative`,
:meth:`~geomech.space.ConfigurationSpace.difference_derivatives`): this module only stacks them
with the identity on ``(y, mu, p_y)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SegmentStates"]


class SegmentStates:
    """Local coordinates of the states of one optimal control problem ``ocp``."""

    def __init__(self, ocp):
        self.space = ocp.system.space
        self.nq, self.nv, self.nz, self.N = ocp.nq, ocp.nv, ocp.nz, ocp.N

    def state(self, q_ref, local) -> np.ndarray:
        """The state ``(q_ref (+) d, y, mu, p_y)`` ``(nz,)`` of local coordinates ``(d, y, mu, p_y)``."""
        return np.concatenate([self.space.integrate(q_ref, local[:self.nv]), local[self.nv:]])

    def state_derivative(self, q_ref, local) -> np.ndarray:
        """``d state / d local`` ``(nz, 2N)``."""
        D = np.zeros((self.nz, 2 * self.N))
        D[:self.nq, :self.nv] = self.space.integrate_derivative(q_ref, local[:self.nv])[1]
        D[self.nq:, self.nv:] = np.eye(self.nz - self.nq)
        return D

    def local(self, q_ref, z) -> np.ndarray:
        """The local coordinates ``(difference(q_ref, q), y, mu, p_y)`` ``(2N,)`` of a state."""
        return np.concatenate([self.space.difference(q_ref, z[:self.nq]), z[self.nq:]])

    def local_difference(self, za, zb):
        """``[zb - za]`` ``(2N,)`` and its derivatives in ``za`` and ``zb`` ``(2N, nz)``."""
        d, d_a, d_b = self.space.difference_derivatives(za[:self.nq], zb[:self.nq])
        rest = self.nz - self.nq
        A, B = np.zeros((2 * self.N, self.nz)), np.zeros((2 * self.N, self.nz))
        A[:self.nv, :self.nq], B[:self.nv, :self.nq] = d_a, d_b
        A[self.nv:, self.nq:], B[self.nv:, self.nq:] = -np.eye(rest), np.eye(rest)
        return np.concatenate([d, zb[self.nq:] - za[self.nq:]]), A, B
