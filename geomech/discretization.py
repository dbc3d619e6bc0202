"""Discretization maps on ``D`` (paper sections II.B and V).

A discretization map on a manifold ``X`` is ``R_d(x, xdot) = (R1, R2)`` with
``R_d(x, 0) = (x, x)`` and ``dR2/dxdot - dR1/dxdot = I`` at ``xdot = 0``. Here ``X = D`` in
adapted coordinates ``xi = (w, y)`` of size ``N = nv + k``, ``w`` the coordinates of the
retraction chart ``q (+) w`` at a configuration ``q`` (``(nq,)``; on ``R^n``, ``q + w``: then
``xi`` is ``(q, y)`` up to the shift by ``q``). Every map returns a casadi Function
``(q (nq,), xi (N,), xidot (N,)) -> (R1 (N,), R2 (N,))`` built for a given system, from which the
cotangent lift (:mod:`geomech.integrators.lifted`) builds a symplectic integrator by AD.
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

    def key(self):
        """The map's identity: its class and parameters (``vars(self)``)."""
        return (type(self).__module__, type(self).__qualname__,
                tuple(sorted((k, repr(v)) for k, v in vars(self).items())))

    def __repr__(self):
        return f"{type(self).__name__}(delta={self.delta})"


class ChartMap(DiscretizationMap):
    """The delta-map on the adapted chart of ``D`` (the paper's ``R_U``)::

        R1 = xi - delta xidot,    R2 = xi + (1 - delta) xidot          (N,), (N,)

    ``delta = 1/2``: midpoint; ``0``: initial point; ``1``: final point.
    """

    name = "chart"

    def expressions(self, system, q, xi, xidot):
        return xi - self.delta * xidot, xi + (1 - self.delta) * xidot


class ProjectedMap(DiscretizationMap):
    """The global projected map ``R_{D,d} = (P x P) o R_d o T i_D`` with ``R_d`` the delta-map
    on ``TQ`` (in the chart ``w`` at ``q``, with the chart's basis ``rho~`` and coefficient map
    ``Pi~``, see :class:`~geomech.distribution.Chart`), generic in the basis::

        v    = rho~(w) y                        vdot = (d rho~(w)[wdot]) y + rho~(w) ydot
        w0   = w - delta wdot                   y0   = Pi~(w0) (v - delta vdot)
        w1   = w + (1 - delta) wdot             y1   = Pi~(w1) (v + (1 - delta) vdot)
        R1   = (w0, y0),  R2 = (w1, y1)         (N,), (N,)

    It is not the chart map in general (for the sleigh ``Pi(q0) rho(q)`` has the entry
    ``cos(th0 - th)``), although the paper states that the two coincide for the sleigh.
    """

    name = "projected"

    def expressions(self, system, q, xi, xidot):
        nv = system.nv
        chart = system.chart
        rho = chart.rho
        Pi_fn = ca.Function("Pi", [chart.q, chart.w], [chart.Pi])
        w, y, wdot, ydot = (ca.SX.sym("w", nv), ca.SX.sym("y", system.k), ca.SX.sym("wdot", nv),
                            ca.SX.sym("ydot", system.k))
        rho_w = ca.substitute(rho, chart.w, w)
        v = rho_w @ y
        vdot = directional_derivative(rho_w, w, wdot) @ y + rho_w @ ydot
        d = self.delta
        w0, w1 = w - d * wdot, w + (1 - d) * wdot
        y0, y1 = Pi_fn(chart.q, w0) @ (v - d * vdot), Pi_fn(chart.q, w1) @ (v + (1 - d) * vdot)
        fn = ca.Function("R_D", [chart.q, w, y, wdot, ydot], [ca.vertcat(w0, y0), ca.vertcat(w1, y1)])
        return fn(q, xi[:nv], xi[nv:], xidot[:nv], xidot[nv:])
