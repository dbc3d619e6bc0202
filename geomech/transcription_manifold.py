r"""The direct method's step on a configuration manifold ``N = {g = 0}`` (:mod:`geomech.manifold`).

On ``N`` the transcription (:mod:`geomech.transcription`) is the forced chart midpoint map of ``N``
itself (:mod:`geomech.forced`): the unknowns of step ``j`` are the map's base point
``xi_j = (b_j, y_mid,j)`` ``(n + k,)``, ``b_j`` the coordinates of the step's midpoint
``m_j = psi_{q_j}(b_j)`` in the chart of ``N`` at ``q_j``, and its equations are the forced kernel's::

    R1(q_j; xi_j, h X(xi_j, u_j)) - (0, y_j) = 0                               (n + k)
    q_j+1 - psi_{q_j}(R2_b) = 0,   y_j+1 - R2_y = 0                           (nq), (k)

with ``X`` Hamel's field in the chart at ``q_j``: ``q_j = psi_m(-a/2)`` and ``q_j+1 = psi_m(a/2)``,
``a = h E_I^T rho(m) y_mid``, ``y_j+1 = y_j + h (F + B u_j)(m, y_mid)``. Every node is a value of
the chart ``psi`` of ``N`` (its Newton iterations unrolled), so ``g(q_j)`` is at round-off at every
iterate that satisfies the equations, not only at the solution, and ``phi_d`` vanishes there as
for the midpoint integrator; the solution's replay (:func:`geomech.simulate` with the solved
inputs) is the same map, so it reproduces the NLP's states to round-off. (The ambient step of ``Q``
does not keep ``g``: on the RC car's turn its nodes end 2.1e-7 off ``N``; with ``g(q_j) = 0`` added
as constraints only the inputs would be left to hold it, a different problem from the dynamics
on ``N``.)

The goal residual is ``E_I^T difference(q_goal, q_M)``, the coordinates of ``q_M`` in the chart of
``N`` at the goal (``n`` entries: the goal's independent velocity coordinates; free joints' left
out), as shooting's (:mod:`geomech.shooting.residual`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .forced import forced_kernels

__all__ = ["ManifoldSteps"]


class ManifoldSteps:
    """The pieces of the transcription on ``N`` for ``system`` (``system.h > 0``): the step, the
    midpoint, the goal residual, and guesses on ``N``."""

    def __init__(self, system):
        self.system = system
        self.chart = system.chart
        self.n, self.k, self.nq = system.n, system.k, system.nq
        #: rows of the per-step unknowns xi = (b, y_mid)
        self.rows = system.n + system.k

    def step_function(self, ocp):
        """``(q0, y0, xi, u, q1, y1, h) -> (equations (n + k + nq + k,), cost)`` (SX), the cost the
        midpoint rule ``h C(m, y_mid, u)`` at ``m = psi_q0(b)``."""
        system, nq, k = self.system, self.nq, self.k
        ((kernel, _),) = forced_kernels(system, "midpoint")
        q0, y0, xi, u, q1, y1, h = (
            ca.SX.sym(s, n)
            for s, n in (("q0", nq), ("y0", k), ("xi", self.rows), ("u", system.m), ("q1", nq), ("y1", k), ("h", 1))
        )
        x0 = ca.vertcat(q0, y0)
        r = kernel.newton(xi, x0, u, h)[0]
        out = kernel.output(xi, x0, u, h)
        equations = ca.vertcat(r, q1 - out[:nq], y1 - out[nq:])
        cost = h * ocp.cost_fn(self.chart.psi_fn(q0, xi[: self.n]), xi[self.n :], u)
        return ca.Function("step_on_N", [q0, y0, xi, u, q1, y1, h], [equations, cost])

    def midpoint_fn(self):
        """``(q (nq,), xi (n + k,)) -> (m (nq,), y_mid (k,))``: the step's midpoint on ``N``."""
        q, xi = ca.SX.sym("q", self.nq), ca.SX.sym("xi", self.rows)
        return ca.Function("midpoint_on_N", [q, xi], [self.chart.psi_fn(q, xi[: self.n]), xi[self.n :]])

    def kept_goal_entries(self, bvp):
        """Indices ``(<= n,)`` of the goal chart's coordinates that the goal fixes: its independent
        velocity coordinates (``E_I`` at the goal) but those of free joints."""
        E_I = np.array(self.chart.split_fn(bvp.goal[: self.nq])[0])
        free = bvp.free_velocities[np.argmax(E_I, axis=0)]
        return np.flatnonzero(~free)

    def goal_miss(self, q_goal, q):
        """``E_I^T difference(q_goal, q)`` ``(n,)`` (expressions or numbers)."""
        return self.chart.coordinates_fn(q_goal, q)

    def project(self, q):
        """``q`` ``(nq,)`` projected onto ``N`` (Gauss-Newton; a guess, so not refused when far)."""
        return self.system.manifold._newton(np.asarray(q, float))[0]

    def unknowns_between(self, Q, Y):
        """The per-step unknowns ``xi_j = (b_j, y_mid,j)`` ``(M, n + k)`` between the node states
        ``Q`` ``(M+1, nq)`` (on ``N``) and ``Y`` ``(M+1, k)``: ``b_j`` half the chart coordinates of
        ``q_j+1`` at ``q_j``, ``y_mid`` the mean (the map's base point to first order)."""
        b = np.array([self.chart.coordinates(Q[j], Q[j + 1]) / 2 for j in range(Q.shape[0] - 1)])
        return np.hstack([b.reshape(-1, self.n), 0.5 * (Y[:-1] + Y[1:])])

    def start_tangent(self, q0) -> np.ndarray:
        """``dpsi_q0(u)/du`` at ``u = 0`` ``(nq, n)``: the derivative of the chart of ``N`` at the
        start, which maps the multipliers of the fixed ``q_0`` to the costate ``mu`` ``(n,)``."""
        if getattr(self, "_tangent_fn", None) is None:
            q, u = ca.SX.sym("q", self.nq), ca.SX.sym("u", self.n)
            T = ca.substitute(ca.jacobian(self.chart.psi_fn(q, u), u), u, ca.DM.zeros(self.n))
            self._tangent_fn = ca.Function("dpsi0", [q], [T])
        return np.array(self._tangent_fn(q0))
