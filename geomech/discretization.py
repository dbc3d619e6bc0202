"""Discretization maps on ``D`` (paper sections II.B and V).

A discretization map on a manifold ``X`` is ``R_d(x, xdot) = (R1, R2)`` with
``R_d(x, 0) = (x, x)`` and ``dR2/dxdot - dR1/dxdot = I`` at ``xdot = 0``. Here ``X = D``.

Every map here is *global*: one map on ``D``, written in whatever coordinates the integrator
computes in. The integrators compute in the retraction chart ``psi(w) = c (+) w`` at the step's
initial configuration ``c`` (``(nq,)``), with adapted coordinates ``xi = (w, y)`` of size
``N = nv + k``; every map returns a casadi Function
``(c (nq,), xi (N,), xidot (N,)) -> (R1 (N,), R2 (N,))``, the map in those chart coordinates,
from which the cotangent lift (:mod:`geomech.integrators.lifted`) builds the integrator by AD.
Because the map is one global map and the cotangent lift is coordinate-free, the discrete flow
does not depend on the chart it is computed in, and it is exactly symplectic on ``T*D``. (Running
a *chart's own* delta-map, ``w - delta wdot``, in the chart at the current point would give a
different map at every step: its flow is symplectic only up to ``O(h^(p+1))`` on a Lie group.)

On ``R^n`` the chart is ``c + w`` and every formula below reduces to its coordinate form.
"""

from __future__ import annotations

import abc

import casadi as ca

from .errors import GeomechInputError
from .hamel import directional_derivative


def _delta(delta):
    delta = float(delta)
    if not 0.0 <= delta <= 1.0:
        raise GeomechInputError(f"delta must lie in [0, 1], got {delta}")
    return delta


class DiscretizationMap(abc.ABC):
    """Base class. ``function(system)`` returns the casadi Function
    ``(q, xi, xidot) -> (R1, R2)``; ``key()`` identifies the map (class and every parameter), so
    that caches of kernels built from it are never shared with another map."""

    name = "map"

    def __init__(self, delta: float = 0.5):
        self.delta = _delta(delta)

    def function(self, system) -> ca.Function:
        q = ca.SX.sym("q", system.nq)
        xi, xidot = ca.SX.sym("xi", system.N), ca.SX.sym("xidot", system.N)
        R1, R2 = self.expressions(system, q, xi, xidot)
        return ca.Function(self.name, [q, xi, xidot], [R1, R2], ["q", "xi", "xidot"], ["R1", "R2"])

    @abc.abstractmethod
    def expressions(self, system, q, xi, xidot):
        """Implemented by every subclass: ``(R1, R2)`` in the chart at ``q``."""

    def at_base(self, system) -> ca.Function:
        """``(c, y, xidot) -> (R1, R2, dR1/dxi, dR1/dxidot, dR2/dxi, dR2/dxidot)`` in the chart
        centred at the base point ``c`` (``xi = (0, y)``), where the lifted integrator needs them
        (:mod:`geomech.integrators.lifted`). By AD of :meth:`expressions` at ``s = 0``; a map may
        give closed forms."""
        nq, nv, k, N = system.nq, system.n, system.k, system.N
        c, s, y, b = ca.SX.sym("c", nq), ca.SX.sym("s", nv), ca.SX.sym("y", k), ca.SX.sym("b", N)
        a = ca.vertcat(s, y)
        R1, R2 = self.function(system)(c, a, b)
        outs = [R1, R2, ca.jacobian(R1, a), ca.jacobian(R1, b), ca.jacobian(R2, a), ca.jacobian(R2, b)]
        return ca.Function(f"{self.name}_base", [c, y, b], [ca.substitute(o, s, ca.DM.zeros(nv)) for o in outs])

    def key(self):
        """The map's identity: its class and parameters (``vars(self)``)."""
        return (
            type(self).__module__,
            type(self).__qualname__,
            tuple(sorted((k, repr(v)) for k, v in vars(self).items())),
        )

    def __repr__(self):
        return f"{type(self).__name__}(delta={self.delta})"


def _retract(system, c, w, wdot, fractions):
    """For the point ``q = c (+) w`` and the chart velocity ``wdot`` (body velocity
    ``v = Jr(w) wdot``): ``q (+) (f v)`` for each ``f`` of ``fractions``, in the chart at ``c``,
    with ``q`` and ``v``. The chart coordinates of ``c exp(w) exp(f v)`` are
    ``log(exp(w) exp(f v))``, whatever ``c``: they are computed at the neutral configuration, so
    that ``c`` does not enter the expressions. On ``R^n``: ``w + f wdot``.

    On a configuration manifold ``N = {g = 0}`` (:mod:`geomech.manifold`) the same map moves along
    the chart of ``N`` at ``q``: ``q = psi_c(w)``, ``v = dpsi/dw wdot``, the end points are
    ``psi_q(f E_I^T v)`` and their coordinates in the chart at ``c`` are
    ``E_I^T difference(c, psi_q(f E_I^T v))``; ``v`` is the velocity ``(nv,)``. These charts are
    ``system.map_chart`` (one Newton iteration): the integrators use the map at its base point,
    ``w = 0``, where that chart's derivatives are exact to third order and the end points'
    coordinates ``f E_I^T v`` exact whatever the iterations, so the map is one global symmetric
    map of ``N`` (the integrators' end points are then put on ``N`` by the full chart)."""
    space = system.space
    if system.h:
        chart = system.map_chart
        q, v = chart.psi_fn(c, w), chart.tangent_fn(c, w) @ wdot
        E_I = chart.split_fn(q)[0]
        ends = [chart.coordinates_fn(c, chart.psi_fn(q, f * (E_I.T @ v))) for f in fractions]
        return ends, q, v
    if space.vector_space:
        return [w + f * wdot for f in fractions], c + w, wdot
    e = ca.DM(space.neutral())
    v = space.jr_expr(e, w) @ wdot
    moved = space.integrate_expr(e, w)
    ends = [space.difference_expr(e, space.integrate_expr(moved, f * v)) for f in fractions]
    return ends, space.integrate_expr(c, w), v


class ChartMap(DiscretizationMap):
    """The delta-map of the adapted coordinates of ``D`` (the paper's ``R_U``): on ``R^n``::

        R1 = xi - delta xidot,    R2 = xi + (1 - delta) xidot          (N,), (N,)

    and on a Lie group the same map written globally, ``q`` moved along the group's
    one-parameter subgroup of its body velocity ``v`` (Pinocchio's ``integrate``)::

        R1 = (q (+) (-delta v), y - delta ydot),   R2 = (q (+) (1 - delta) v, y + (1 - delta) ydot)

    ``delta = 1/2``: midpoint; ``0``: initial point; ``1``: final point.
    """

    name = "chart"

    def expressions(self, system, q, xi, xidot):
        nv, d = system.n, self.delta
        (w0, w1), _, _ = _retract(system, q, xi[:nv], xidot[:nv], (-d, 1 - d))
        y, ydot = xi[nv:], xidot[nv:]
        return ca.vertcat(w0, y - d * ydot), ca.vertcat(w1, y + (1 - d) * ydot)

    def at_base(self, system) -> ca.Function:
        """Closed forms at the base point (``s = 0``, ``v = sdot``): ``R1 = (-delta v, y - delta
        ydot)``, ``R2 = ((1 - delta) v, y + (1 - delta) ydot)``, and with ``L = d(Jr(s) v)/ds`` at
        ``s = 0`` (half the group's ``ad_v``)::

            dR1_s/ds = Jr(delta v)^-1 - delta L,      dR2_s/ds = Jr(-(1 - delta) v)^-1 + (1 - delta) L

        (``d log(exp(s) exp(b))/ds = Jr(-b)^-1`` at ``s = 0``); the ``y`` blocks are those of the
        delta map. On ``R^n``: the delta map's constant Jacobians."""
        space = system.space
        if space.vector_space or system.h:  # on N by AD of the expressions
            return super().at_base(system)
        nq, nv, k, N, d = system.nq, system.nv, system.k, system.N, self.delta
        c, y, b = ca.SX.sym("c", nq), ca.SX.sym("y", k), ca.SX.sym("b", N)
        v, ydot = b[:nv], b[nv:]
        e = ca.DM(space.neutral())
        s = ca.SX.sym("s", nv)
        L = ca.substitute(ca.jacobian(space.jr_expr(e, s) @ v, s), s, ca.DM.zeros(nv))
        I_k = ca.SX.eye(k)
        R1 = ca.vertcat(-d * v, y - d * ydot)
        R2 = ca.vertcat((1 - d) * v, y + (1 - d) * ydot)
        R1_x = ca.diagcat(space.jr_inverse_expr(e, d * v) - d * L, I_k)
        R2_x = ca.diagcat(space.jr_inverse_expr(e, -(1 - d) * v) + (1 - d) * L, I_k)
        R1_v = -d * ca.SX.eye(N)
        R2_v = (1 - d) * ca.SX.eye(N)
        return ca.Function(f"{self.name}_base", [c, y, b], [R1, R2, R1_x, R1_v, R2_x, R2_v])


class ProjectedMap(DiscretizationMap):
    """The global projected map ``R_{D,d} = (P x P) o R_d o T i_D`` with ``R_d`` the delta-map
    on ``TQ`` (the tangent bundle trivialised by body velocities on a Lie group), generic in the
    basis. With ``V = rho(q) y`` the velocity of the point of ``D`` and
    ``Vdot = (d rho(q)[v]) y + rho(q) ydot``::

        q0 = q (+) (-delta v),        y0 = Pi(q0) (V - delta Vdot)
        q1 = q (+) (1 - delta) v,     y1 = Pi(q1) (V + (1 - delta) Vdot)
        R1 = (q0, y0),  R2 = (q1, y1)                   (N,), (N,)

    (``v`` the velocity of ``q``; on ``R^n``: ``q0 = q - delta qdot``, ``q1 = q + (1 - delta) qdot``).
    It is not the chart map in general (for the sleigh ``Pi(q0) rho(q)`` has the entry
    ``cos(th0 - th)``), although the paper states that the two coincide for the sleigh.
    """

    name = "projected"

    def expressions(self, system, q, xi, xidot):
        nv, k, d = system.n, system.k, self.delta
        dist, space = system.distribution, system.space
        configuration = system.robot.q
        rho_fn = ca.Function("rho", [configuration], [dist.rho])
        Pi_fn = ca.Function("Pi", [configuration], [dist.Pi])
        c, w, y, wdot, ydot = (
            ca.SX.sym("c", system.nq),
            ca.SX.sym("w", nv),
            ca.SX.sym("y", k),
            ca.SX.sym("wdot", nv),
            ca.SX.sym("ydot", k),
        )
        (w0, w1), base, v = _retract(system, c, w, wdot, (-d, 1 - d))
        rho_w = rho_fn(base)
        V = rho_w @ y
        Vdot = directional_derivative(rho_w, w, wdot) @ y + rho_w @ ydot
        if system.h:
            q0, q1 = system.chart.psi_fn(c, w0), system.chart.psi_fn(c, w1)
        else:
            q0 = space.integrate_expr(c, w0) if not space.vector_space else c + w0
            q1 = space.integrate_expr(c, w1) if not space.vector_space else c + w1
        y0, y1 = Pi_fn(q0) @ (V - d * Vdot), Pi_fn(q1) @ (V + (1 - d) * Vdot)
        fn = ca.Function("R_D", [c, w, y, wdot, ydot], [ca.vertcat(w0, y0), ca.vertcat(w1, y1)])
        return fn(q, xi[:nv], xi[nv:], xidot[:nv], xidot[nv:])
