"""Discretization maps on ``D`` (paper sections II.B and V).

A discretization map on a manifold ``X`` is ``R_d(x, xdot) = (R1, R2)`` with
``R_d(x, 0) = (x, x)`` and ``dR2/dxdot - dR1/dxdot = I`` at ``xdot = 0``. Here ``X = D`` in
adapted coordinates ``xi = (q, y)`` of size ``N = n + k``; every map returns a casadi Function
``(xi (N,), xidot (N,)) -> (R1 (N,), R2 (N,))`` built for a given system, from which the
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
    """Base class. ``function(system)`` returns the casadi Function ``(xi, xidot) -> (R1, R2)``."""

    name = "map"

    def __init__(self, delta: float = 0.5):
        self.delta = _delta(delta)

    def function(self, system) -> ca.Function:
        xi, xidot = ca.SX.sym("xi", system.N), ca.SX.sym("xidot", system.N)
        R1, R2 = self.expressions(system, xi, xidot)
        return ca.Function(self.name, [xi, xidot], [R1, R2], ["xi", "xidot"], ["R1", "R2"])

    @abc.abstractmethod
    def expressions(self, system, xi, xidot):
        """Implemented by every subclass."""

    def __repr__(self):
        return f"{type(self).__name__}(delta={self.delta})"


class ChartMap(DiscretizationMap):
    """The delta-map on the adapted chart of ``D`` (the paper's ``R_U``)::

        R1 = xi - delta xidot,    R2 = xi + (1 - delta) xidot          (N,), (N,)

    ``delta = 1/2``: midpoint; ``0``: initial point; ``1``: final point.
    """

    name = "chart"

    def expressions(self, system, xi, xidot):
        return xi - self.delta * xidot, xi + (1 - self.delta) * xidot


class ProjectedMap(DiscretizationMap):
    """The global projected map ``R_{D,d} = (P x P) o R_d o T i_D`` with ``R_d`` the delta-map
    on ``TQ``, generic in the basis::

        v    = rho(q) y                         vdot = (d rho(q)[qdot]) y + rho(q) ydot
        q0   = q - delta qdot                   y0   = Pi(q0) (v - delta vdot)
        q1   = q + (1 - delta) qdot             y1   = Pi(q1) (v + (1 - delta) vdot)
        R1   = (q0, y0),  R2 = (q1, y1)         (N,), (N,)

    It is not the chart map in general (for the sleigh ``Pi(q0) rho(q)`` has the entry
    ``cos(th0 - th)``), although the paper states that the two coincide for the sleigh.
    """

    name = "projected"

    def expressions(self, system, xi, xidot):
        n = system.n
        q_sym = system.robot.q
        rho, Pi = system.distribution.rho, system.distribution.Pi
        Pi_fn = ca.Function("Pi", [q_sym], [Pi])
        y, qdot, ydot = ca.SX.sym("y", system.k), ca.SX.sym("qdot", n), ca.SX.sym("ydot", system.k)
        v = rho @ y
        vdot = directional_derivative(rho, q_sym, qdot) @ y + rho @ ydot
        d = self.delta
        q0, q1 = q_sym - d * qdot, q_sym + (1 - d) * qdot
        y0, y1 = Pi_fn(q0) @ (v - d * vdot), Pi_fn(q1) @ (v + (1 - d) * vdot)
        fn = ca.Function("R_D", [q_sym, y, qdot, ydot], [ca.vertcat(q0, y0), ca.vertcat(q1, y1)])
        return fn(xi[:n], xi[n:], xidot[:n], xidot[n:])
