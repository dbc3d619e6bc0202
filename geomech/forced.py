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
``x = (q, y)`` ``(nq + k,)``, each written once by its ``build(w, x0, u, h) -> (w_guess, r, x1)``.

The compiled path (:mod:`geomech.compiled.forced`) runs the same builds: :class:`ForcedProblem`
and :class:`ForcedMethod` present the forced equations as a problem and a method of the
compiled machinery, with the kernels' argument ``z = (x, u)`` ``(nq + k + m,)`` (the input held
over the step rides after the state, and each kernel passes it on unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import integrators
from .discretization import DiscretizationMap
from .errors import GeomechInputError, symbolic_memory
from .integrators.base import NEWTON_MAX_ITER, NEWTON_TOL, Integrator, NewtonFailure, converged, make_kernel

__all__ = [
    "ForcedKernel",
    "ForcedMethod",
    "ForcedProblem",
    "forced_kernels",
    "forced_problem",
    "forced_step",
    "chart_vector_field",
]


@dataclass
class ForcedKernel:
    """``guess(x0, u, h) -> w``, ``newton(w, x0, u, h) -> (r, dr/dw)``, ``output(w, x0, u, h) -> x1``,
    all made from ``build(w, x0, u, h) -> (w_guess, r, x1)`` (casadi expressions of any symbols)."""

    nw: int
    guess: ca.Function
    newton: ca.Function
    output: ca.Function
    build: object = None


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
    return ForcedKernel(
        nw,
        ca.Function("guess", [x0, u, h], [guess]),
        ca.Function("newton", [w, x0, u, h], [r, ca.jacobian(r, w)]),
        ca.Function("output", [w, x0, u, h], [x1]),
        build,
    )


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
        return [x0 + h * sum((A[i, j] * K[j] for j in range(len(K)) if A[i, j] != 0), ca.DM.zeros(N)) for i in range(s)]

    def build(W, x, u, h):
        c = x[:nq]
        x0 = ca.vertcat(ca.DM.zeros(nv), x[nq:])
        if tableau.explicit:
            K = []
            for i in range(s):
                K.append(f(c, x0 + h * sum((A[i, j] * K[j] for j in range(i) if A[i, j] != 0), ca.DM.zeros(N)), u))
            r, guess = W, W
        else:
            K = [W[i * N : (i + 1) * N] for i in range(s)]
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
        with symbolic_memory(f"building the forced kernels of {integrator.name}", system.nv):
            cache[key] = _kernels_of(system, integrator)
    return cache[key]


def _kernels_of(system, integrator):
    if isinstance(integrator, integrators.LiftedIntegrator):
        return [(_map_kernel(system, integrator.discretization_map), 1.0)]
    if isinstance(integrator, integrators.RungeKutta):
        return [(_runge_kutta_kernel(system, integrator.tableau), 1.0)]
    if isinstance(integrator, integrators.Composition):
        return [
            (kernel, w * fraction) for method, w in integrator.steps for kernel, fraction in _kernels_of(system, method)
        ]
    raise GeomechInputError(
        f"method {integrator.name!r} ({type(integrator).__name__}) has no forced form: "
        "simulate takes the lifted maps, Runge-Kutta methods and their compositions"
    )


def _solve(kernel, x0, u, h, tol, max_iter, w=None):
    """Newton on one kernel: ``(w, iterations)``, stopped by
    :func:`~geomech.integrators.base.converged` on ``|r|_inf / max(1, |x0|_inf)`` (the state's
    size, not the input's). Raises NewtonFailure."""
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
        if converged(rn / scale, previous, tol=tol):
            return w, it
        if it == max_iter:
            break
        try:
            w = w - np.linalg.solve(np.array(J), r)
        except np.linalg.LinAlgError:
            raise NewtonFailure(rn, it) from None
        previous = rn / scale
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


class ForcedProblem:
    """The forced equations of ``system`` as the compiled path sees a problem: states
    ``x = (q, y)`` (``nz = nq + k``), inputs ``u`` (``nu = m``) held over each step and carried
    after the state in the kernels' argument ``z = (x, u)``; ``symbol`` SX, ``vector_field_fn``
    the forced field of :func:`chart_vector_field` (its size sizes the compile estimate).
    Made once per system (:func:`forced_problem`), so the compiled path's caches live as long."""

    symbol = ca.SX

    def __init__(self, system):
        self.system = system
        self.nq, self.k, self.m = system.nq, system.k, system.m
        self.nz, self.nu = system.nq + system.k, system.m
        self.vector_field_fn = chart_vector_field(system)


def forced_problem(system) -> ForcedProblem:
    """The :class:`ForcedProblem` of ``system`` (cached on the system)."""
    cache = system.__dict__.setdefault("_forced_cache", {})
    if "problem" not in cache:
        cache["problem"] = ForcedProblem(system)
    return cache["problem"]


class ForcedMethod(Integrator):
    """The forced form of a registered method as a method of the compiled path: its kernels on a
    :class:`ForcedProblem` are :class:`~geomech.integrators.base.Kernel` s of ``z = (x, u)``
    (``(nq + k + m,)``) whose output is ``(x1, u)``, made from the same builds as
    :func:`forced_kernels`. The declarations are the method's."""

    def __init__(self, method):
        self.method = integrators.get(method)
        self.name = f"forced {self.method.name}"
        for name in ("order", "symplectic", "implicit", "symmetric"):
            setattr(self, name, getattr(self.method, name))

    def cache_key(self):
        return ("forced",) + tuple(self.method.cache_key())

    def _kernels(self, problem):
        nx = problem.nz

        def carried(build):
            def build_z(w, z, h):
                guess, r, x1 = build(w, z[:nx], z[nx:], h)
                return guess, r, ca.vertcat(x1, z[nx:])

            return build_z

        return [
            (make_kernel(problem.symbol, nx + problem.nu, kernel.nw, carried(kernel.build)), fraction)
            for kernel, fraction in forced_kernels(problem.system, self.method)
        ]
