"""The symplectic integrator induced by a discretization map (paper Prop. 4; docs/math.md section 5).

Cotangent lift: ``R^{T*}(xi, pi, xidot, pidot) = (xi0, p0; xi1, p1)`` with
``(xi0, xi1) = R_d(xi, xidot)`` and ``(-p0, p1)`` solving ``DR_d^T (-p0; p1) = (pidot; pi)``.
The integrator sets ``xidot = h dH/dpi(xi, pi)``, ``pidot = -h dH/dxi(xi, pi)``. Given
``z0 = (xi0, p0)`` it solves for ``w = (xi, pi, p1)`` (``3N`` unknowns)::

    R1(xi, xidot) = xi0
    -(dR1/dxi)^T p0 + (dR2/dxi)^T p1 = -h dH/dxi(xi, pi)
    -(dR1/dxidot)^T p0 + (dR2/dxidot)^T p1 = pi

with the Jacobians of ``R_d`` at ``(xi, xidot)``, then ``xi1 = R2(xi, xidot)``: ``(xi1, p1)``
``(2N,)``. On ``R^n`` and the delta map this is ``xi = xi0 + delta (xi1 - xi0)``,
``pi = (1 - delta) p1 + delta p0``: implicit midpoint (delta = 1/2) and the two symplectic
Euler methods (delta = 0, 1). Any new discretization map gives a new integrator, no algebra.

The maps of :mod:`geomech.discretization` are global maps of ``D``; the cotangent lift does not
depend on the coordinates it is computed in, so the step is the same symplectic map of ``T*D``
in any chart. :meth:`LiftedIntegrator._kernels` computes it in the chart of the retraction
``psi(s) = q (+) s`` centred at the unknown base point ``q = q_0 (+) w`` (cheap there, see its
docstring) and returns the state ``z1 = (q_1, y_1, mu_1, p_y1)`` ``(nz,)``. (Running a chart's
*own* delta map in the chart at the current point instead would not be symplectic on a Lie
group: the chart would move with the state; docs/math.md section 8.)
"""

from __future__ import annotations

import casadi as ca

from ..discretization import DiscretizationMap
from .base import Integrator, make_kernel


class LiftedIntegrator(Integrator):
    """Symplectic integrator from the cotangent lift of ``discretization_map``.

    ``order``: 2 for a symmetric map (``delta = 1/2``), else 1 (pass ``order=`` to override).
    """

    symplectic = True
    implicit = True

    def __init__(self, discretization_map: DiscretizationMap, name=None, order=None, description=""):
        self.discretization_map = discretization_map
        delta = discretization_map.delta
        self.symmetric = delta == 0.5
        self.order = order if order is not None else (2 if self.symmetric else 1)
        self.name = name or f"{discretization_map.name}-lift-{delta:g}"
        self.description = description

    def cache_key(self):
        return ("lifted", self.discretization_map.key())

    def _kernels(self, ocp):
        """The kernel, computed in the chart centred at the unknown base point.

        The map is global, so its cotangent lift may be computed in any chart. The chart at the
        base point ``q = q_0 (+) w`` (``w`` ``(nv,)`` one of the unknowns) makes it cheap: there
        the base point is ``xi = (0, y)``, the map and its Jacobians are needed at ``s = 0`` only
        (where the group's compositions fold to constants), the initial configuration
        ``q_0 = q exp(-w)`` has the coordinates ``-w``, and the initial costate, a covector at
        ``q_0``, has the coordinates ``p0 = (Jr(-w)^T mu_0, p_y0)``. Unknowns
        ``(w, y, pi, p1)`` ``(3N,)``; equations as in the module docstring with ``xi0 = (-w, y_0)``;
        the step ends at ``q_1 = q (+) s_1``, ``(s_1, y_1) = R2``, ``mu_1 = Jr(s_1)^-T p1_s``.
        On ``R^n`` this is the coordinate formula (``q = q_0 + w`` the base point).
        """
        N, nv = ocp.N, ocp.n
        space = ocp.system.space
        at_base = self.discretization_map.at_base(ocp.system)
        dH = ocp.chart_gradient_fn
        X_H = ocp.chart_vector_field_fn
        delta = self.discretization_map.delta
        if ocp.system.h:
            return [(make_kernel(ocp.symbol, ocp.nz, 3 * N, self._manifold_build(ocp, at_base)), 1.0)]
        if space.vector_space:
            moved = lambda q0, w: q0 + w  # noqa: E731
            jr_t = lambda w, p: p  # noqa: E731
            jr_inv_t = lambda w, p: p  # noqa: E731
        else:
            e = ca.DM(space.neutral())
            moved = space.integrate_expr
            jr_t = lambda w, p: space.jr_expr(e, w).T @ p  # noqa: E731
            jr_inv_t = lambda w, p: space.jr_inverse_expr(e, w).T @ p  # noqa: E731

        def build(unknowns, z0, h):
            w, y, pi, p1 = unknowns[:nv], unknowns[nv:N], unknowns[N : 2 * N], unknowns[2 * N :]
            q0, x0 = ocp.chart_point(z0)
            y0, mu0, py0 = x0[nv:N], x0[N : N + nv], x0[N + nv :]
            q = moved(q0, w)
            p0 = ca.vertcat(jr_t(-w, mu0), py0)
            dH_dxi, dH_dpi = dH(q, ca.vertcat(ca.DM.zeros(nv), y, pi))
            xidot = h * dH_dpi
            R1, R2, R1_x, R1_v, R2_x, R2_v = at_base(q, y, xidot)
            r = ca.vertcat(
                R1 - ca.vertcat(-w, y0), -R1_x.T @ p0 + R2_x.T @ p1 + h * dH_dxi, -R1_v.T @ p0 + R2_v.T @ p1 - pi
            )
            # the predictor: one explicit Euler step of the chart flow at q_0, with the initial
            # costate written in the chart at the predicted base point (Jr(-w)^T mu_0): the
            # costates pi and p1 are coordinates there, and mu_0 itself is O(h |mu|) away from them
            # on a Lie group, an error that made the chord start one order of h farther from the
            # root on SE(2) than on R^3
            f = X_H(q0, x0)
            w_guess = delta * h * f[:nv]
            p0_guess = ca.vertcat(jr_t(-w_guess, mu0), py0)
            guess = ca.vertcat(w_guess, y0 + delta * h * f[nv:N], p0_guess + delta * h * f[N:], p0_guess + h * f[N:])
            s1 = R2[:nv]
            z1 = ca.vertcat(moved(q, s1), R2[nv:], jr_inv_t(s1, p1[:nv]), p1[nv:])
            return guess, r, z1

        return [(make_kernel(ocp.symbol, ocp.nz, 3 * N, build), 1.0)]

    def _manifold_build(self, ocp, at_base):
        """The kernel on a configuration manifold ``N = {g = 0}`` (:mod:`geomech.manifold`), in the
        chart of ``N`` centred at the unknown base point ``q = psi_q0(w)``: the initial
        configuration has the coordinates ``u_0 = E_I^T difference(q, q_0)`` there and the initial
        costate ``p0 = T(u_0)^-T mu_0`` (``mu = T^T p`` is the chart's costate map); the step ends
        at ``q_1 = psi_q(s_1)``, ``mu_1 = T(s_1)^T p1``. On a Lie group without holonomic rows these
        are the formulas of :meth:`_kernels` (``u_0 = -w``, ``T = Jr^-1``)."""
        N, n = ocp.N, ocp.n
        chart = ocp.system.chart
        dH = ocp.base_gradient_fn  # the gradient at the chart's centre, w = 0 (see control.py)
        delta = self.discretization_map.delta

        def initial(q, q0, mu0):
            u0 = chart.coordinates_fn(q, q0)
            return u0, ca.solve(chart.costate_fn(q, u0).T, mu0)

        def build(unknowns, z0, h):
            w, y, pi, p1 = unknowns[:n], unknowns[n:N], unknowns[N : 2 * N], unknowns[2 * N :]
            q0, x0 = ocp.chart_point(z0)
            y0, mu0, py0 = x0[n:N], x0[N : N + n], x0[N + n :]
            q = chart.psi_fn(q0, w)
            u0, p0_u = initial(q, q0, mu0)
            p0 = ca.vertcat(p0_u, py0)
            dH_dxi, dH_dpi = dH(q, ca.vertcat(ca.DM.zeros(n), y, pi))
            xidot = h * dH_dpi
            R1, R2, R1_x, R1_v, R2_x, R2_v = at_base(q, y, xidot)
            r = ca.vertcat(
                R1 - ca.vertcat(u0, y0), -R1_x.T @ p0 + R2_x.T @ p1 + h * dH_dxi, -R1_v.T @ p0 + R2_v.T @ p1 - pi
            )
            dxi, dpi = dH(q0, x0)
            f = ca.vertcat(dpi, -dxi)
            w_guess = delta * h * f[:n]
            p0_guess = ca.vertcat(initial(chart.psi_fn(q0, w_guess), q0, mu0)[1], py0)
            guess = ca.vertcat(w_guess, y0 + delta * h * f[n:N], p0_guess + delta * h * f[N:], p0_guess + h * f[N:])
            s1 = R2[:n]
            z1 = ca.vertcat(chart.psi_fn(q, s1), R2[n:], chart.costate_fn(q, s1).T @ p1[:n], p1[n:])
            return guess, r, z1

        return build
