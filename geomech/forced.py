"""The forced integrator of a method: Hamel's equations with given inputs, no costates.

A discretization map ``R_d = (R1, R2)`` defines a one-step method for any vector field ``X`` on
its manifold (paper section II.B): given ``xi_0``, solve ``R1(xi, h X(xi)) = xi_0`` for the base
point ``xi`` and step to ``xi_1 = R2(xi, h X(xi))``. On ``D``, with ``xi = (w, y)`` in the retraction
chart at ``c = q_k`` and the input ``u`` held over the step, the vector field is Hamel's::

    X(w, y) = (wdot, ydot) = (Jr(c, w)^-1 rho(q) y,  F(q, y) + B(q) u),    q = c (+) w      (N,)

(on a configuration manifold ``N = {g = 0}`` the chart is ``N``'s, ``q = psi_c(w)``, ``w`` of
size ``n = nv - h``, and ``wdot`` solves ``dpsi/dw wdot = rho y``)
and the step solves the ``N`` equations ``R1(c, xi, h X(xi)) = (0, y_k)`` for ``xi`` and sets
``(w_1, y_1) = R2(c, xi, h X(xi))``, ``q_k+1 = c (+) w_1``. For the chart midpoint map this is::

    w = h rho(q_mid) y_mid,   y_k+1 = y_k + h (F + B u)(q_mid, y_mid),   q_k+1 = q_k (+) w
    q_mid = q_k (+) w/2,      y_mid = (y_k + y_k+1)/2

(``Jr(w/2)^-1 w = w``: the motion runs along one one-parameter subgroup), so that the discrete
constraint ``phi_d = A~(w/2) w = h A(q_mid) rho(q_mid) y_mid`` vanishes to round-off. It is the
``(q, y)`` part of the lifted midpoint integrator with the control given instead of optimal.
Runge-Kutta methods run on ``X`` in the chart at ``q_k`` (Munthe-Kaas); compositions compose.

Each method becomes a list of kernels ``(kernel, fraction)``: a kernel with ``nw`` unknowns is
``r(w; x0, u, h) = 0`` (Newton, exact Jacobian by AD) followed by ``x1 = out(w; x0, u, h)``,
``x = (q, y)`` ``(nq + k,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import integrators
from .discretization import DiscretizationMap
from .errors import GeomechInputError
from .integrators.base import NEWTON_FLOOR, NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure

__all__ = ["ForcedKernel", "forced_kernels", "forced_step", "chart_vector_field"]


@dataclass
class ForcedKernel:
    """``guess(x0, u, h) -> w``, ``newton(w, x0, u, h) -> (r, dr/dw)``, ``output(w, x0, u, h) -> x1``."""

    nw: int
    guess: ca.Function
    newton: ca.Function
    output: ca.Function


def chart_vector_field(system):
    """casadi Function ``(c, w, y, u) -> (wdot (nv,), ydot (k,))``: Hamel's vector field with the
    inputs ``u`` in the chart ``q = c (+) w`` (see the module docstring)."""
    cache = system.__dict__.setdefault("_forced_cache", {})
    if "field" not in cache:
        space, q = system.space, system.robot.q
        c, w = ca.SX.sym("c", system.nq), ca.SX.sym("w", system.n)
        psi = _chart(system, c, w)
        v = ca.substitute(system.distribution.rho, q, psi) @ system.y
        if system.h:  # the chart of N: dpsi/dw (nv, n) has full rank and v is tangent to N
            T = system.chart.tangent_fn(c, w)
            wdot = ca.solve(T.T @ T, T.T @ v)
        elif space.vector_space:
            wdot = v
        else:
            wdot = space.jr_inverse_expr(ca.DM(space.neutral()), w) @ v
        ydot = ca.substitute(system.F + system.B @ system.u, q, psi)
        cache["field"] = ca.Function("X_forced", [c, w, system.y, system.u], [wdot, ydot])
    return cache["field"]


def _chart(system, c, w):
    """The configuration ``psi_c(w)`` of the chart coordinates ``w`` ``(n,)`` at ``c``: ``c + w``,
    ``c (+) w`` on a Lie group, the chart of ``N = {g = 0}`` (:mod:`geomech.manifold`)."""
    if system.h:
        return system.chart.psi_fn(c, w)
    return c + w if system.space.vector_space else system.space.integrate_expr(c, w)


def _kernel(system, nw, build):
    nq, k, m = system.nq, system.k, system.m
    w, x0, u, h = ca.SX.sym("w", nw), ca.SX.sym("x0", nq + k), ca.SX.sym("u", m), ca.SX.sym("h")
    guess, r, x1 = build(w, x0, u, h)
    return ForcedKernel(nw, ca.Function("guess", [x0, u, h], [guess]),
                        ca.Function("newton", [w, x0, u, h], [r, ca.jacobian(r, w)]),
                        ca.Function("output", [w, x0, u, h], [x1]))


def _recentre(system, c, w1, y1):
    return ca.vertcat(_chart(system, c, w1), y1)


def _map_kernel(system, dmap: DiscretizationMap):
    nq, nv, N = system.nq, system.n, system.N
    R = dmap.function(system)
    X = chart_vector_field(system)
    delta = dmap.delta

    def build(xi, x0, u, h):
        c, y0 = x0[:nq], x0[nq:]
        xidot = h * ca.vertcat(*X(c, xi[:nv], xi[nv:], u))
        R1, R2 = R(c, xi, xidot)
        f0 = ca.vertcat(*X(c, ca.DM.zeros(nv), y0, u))
        guess = ca.vertcat(ca.DM.zeros(nv), y0) + delta * h * f0
        return guess, R1 - ca.vertcat(ca.DM.zeros(nv), y0), _recentre(system, c, R2[:nv], R2[nv:])

    return _kernel(system, N, build)


def _runge_kutta_kernel(system, tableau):
    nq, nv, N = system.nq, system.n, system.N
    X = chart_vector_field(system)
    A, b, s = tableau.A, tableau.b, tableau.stages
    f = lambda c, x, u: ca.vertcat(*X(c, x[:nv], x[nv:], u))  # noqa: E731

    def stages(c, x0, K, h):
        return [x0 + h * sum((A[i, j] * K[j] for j in range(len(K)) if A[i, j] != 0), ca.DM.zeros(N))
                for i in range(s)]

    def build(W, x, u, h):
        c = x[:nq]
        x0 = ca.vertcat(ca.DM.zeros(nv), x[nq:])
        if tableau.explicit:
            K = []
            for i in range(s):
                K.append(f(c, x0 + h * sum((A[i, j] * K[j] for j in range(i) if A[i, j] != 0), ca.DM.zeros(N)), u))
            r, guess = W, W
        else:
            K = [W[i * N:(i + 1) * N] for i in range(s)]
            r = ca.vertcat(*[K[i] - f(c, xi, u) for i, xi in enumerate(stages(c, x0, K, h))])
            guess = ca.vertcat(*[f(c, x0, u)] * s)
        x1 = x0 + h * sum((b[i] * K[i] for i in range(s) if b[i] != 0), ca.DM.zeros(N))
        return guess, r, _recentre(system, c, x1[:nv], x1[nv:])

    return _kernel(system, 0 if tableau.explicit else s * N, build)


def forced_kernels(system, method):
    """``[(ForcedKernel, fraction), ...]`` of a registered method (or an Integrator) for the
    forced equations of ``system`` (cached on the system): the lifted maps use their
    discretization map, Runge-Kutta methods their tableau, compositions their parts."""
    integrator = integrators.get(method)
    cache = system.__dict__.setdefault("_forced_cache", {})
    key = ("kernels", integrator.cache_key())
    if key not in cache:
        cache[key] = _kernels_of(system, integrator)
    return cache[key]


def _kernels_of(system, integrator):
    if isinstance(integrator, integrators.LiftedIntegrator):
        return [(_map_kernel(system, integrator.discretization_map), 1.0)]
    if isinstance(integrator, integrators.RungeKutta):
        return [(_runge_kutta_kernel(system, integrator.tableau), 1.0)]
    if isinstance(integrator, integrators.Composition):
        return [(kernel, w * fraction) for method, w in integrator.steps
                for kernel, fraction in _kernels_of(system, method)]
    raise GeomechInputError(f"method {integrator.name!r} ({type(integrator).__name__}) has no forced form: "
                            "simulate takes the lifted maps, Runge-Kutta methods and their compositions")


def _solve(kernel, x0, u, h, tol, max_iter, w=None):
    """Newton on one kernel: ``(w, iterations)``; converged when ``|r|_inf <= tol max(1, |x0|)``
    or the residual stalls below ``NEWTON_FLOOR max(1, |x0|)`` (round-off). Raises NewtonFailure."""
    if kernel.nw == 0:
        return np.zeros(0), 0
    scale = max(1.0, float(np.max(np.abs(x0))))
    w = np.array(kernel.guess(x0, u, h)).ravel() if w is None else w
    previous = np.inf
    for it in range(max_iter + 1):
        r, J = kernel.newton(w, x0, u, h)
        r = np.array(r).ravel()
        rn = float(np.max(np.abs(r)))
        if not np.isfinite(rn):
            raise NewtonFailure(rn, it)
        if rn <= tol * scale or (rn <= NEWTON_FLOOR * scale and rn > 0.5 * previous):
            return w, it
        if it == max_iter:
            break
        try:
            w = w - np.linalg.solve(np.array(J), r)
        except np.linalg.LinAlgError:
            raise NewtonFailure(rn, it) from None
        previous = rn
    raise NewtonFailure(rn, max_iter)


def forced_step(kernels, x0, u, h, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER):
    """One step from ``x0 = (q_k, y_k)`` ``(nq + k,)`` with the input ``u`` ``(m,)`` held:
    ``(x1 (nq + k,), Newton iterations)``. Raises NewtonFailure."""
    x = np.asarray(x0, dtype=float)
    total = 0
    for kernel, fraction in kernels:
        w, its = _solve(kernel, x, u, fraction * h, tol, max_iter)
        x = np.array(kernel.output(w, x, u, fraction * h)).ravel()
        total += its
    return x, total
