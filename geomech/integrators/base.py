"""The integrator interface: a step is a pure function built from casadi kernels.

An :class:`Integrator` declares ``order``, ``symplectic``, ``implicit`` and ``symmetric`` and,
for an optimal control problem, builds a list of :class:`Kernel` s with step fractions: one
kernel for a plain method, several for a composition. A kernel with ``nw`` unknowns ``w`` is
the implicit system ``r(w; z0, h) = 0`` (solved by Newton with the exact Jacobian from AD)
followed by the explicit output ``z1 = out(w; z0, h)``; an explicit kernel has ``nw = 0``.
Newton's linear systems are solved with ``dr/dw`` expanded into one SX function for small
kernels and matrix-free for large ones (:meth:`Kernel.linearize`, ``EXPAND_LIMIT``,
:mod:`geomech.integrators.matrix_free`).

:func:`newton_step` is the reference Python path (one casadi call per Newton iteration);
:func:`step_jacobian` is the derivative ``dz1/dz0`` of a whole step by the implicit function
theorem, used by the symplecticity checks and by shooting.
"""

from __future__ import annotations

import abc
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import GeomechWarning, out_of_memory, symbolic_memory
from .matrix_free import MatrixFreeNewton, chord_matrix, jacobian_by_directions

#: residual tolerance of Newton, relative to max(1, |z0|_inf)
NEWTON_TOL = 1e-15
#: above this (relative) residual a stagnating Newton iteration is a failure, below it round-off
NEWTON_FLOOR = 1e-9
NEWTON_MAX_ITER = 50
#: a Newton iteration from the predictor whose step sizes shrink by less than this factor,
#: ``|dw_(j+1)| / |dw_j| > CONTRACTION_LIMIT`` (see :func:`solve_unknowns`), marks a suspect step
CONTRACTION_LIMIT = 0.5
#: a chord iteration (compiled path) takes a stalled residual for round-off only after some
#: iteration contracted it by this factor or more (see :func:`converged`)
CHORD_STALL = 0.1
#: a kernel whose Newton Jacobian, expanded into one SX function, would have more than this many
#: casadi instructions (estimated as ``nw`` times the residual's; measured, the expanded Jacobian
#: has about half that) solves Newton's linear systems matrix-free (:meth:`Kernel.linearize`).
#: Serial chains of revolute links (bench/trees.py, midpoint): 20 links (nw = 120, 4.7e6)
#: expanded, 40 links (nw = 240, 3.5e7; expanded, 1.8e7 instructions built in 8 s and 1.7 GB)
#: matrix-free
EXPAND_LIMIT = 20_000_000


def converged(residual, previous, drop=1.0, tol=NEWTON_TOL, floor=NEWTON_FLOOR, chord=False) -> bool:
    """Newton's stopping rule, the one the Python loop and the compiled driver (its C
    ``gm_converged``, checked against this function on a grid of values by the tests) apply to
    each iterate. ``residual`` is ``|r_j|_inf / max(1, |z0|_inf)``, ``previous`` the same of the
    iterate before (``inf`` for the first), ``drop`` the smallest ratio ``|r_(i+1)| / |r_i|`` of
    the iteration so far (1 before any), ``chord`` whether the iteration matrix is fixed::

        |r_j| <= tol   or   (|r_j| <= floor  and  |r_j| > |r_(j-1)| / 2  [and drop <= CHORD_STALL])

    A residual below ``floor`` that stops halving is round-off; for the chord (bracket) only if
    some iteration contracted by ``CHORD_STALL`` or more: a chord that contracts slowly all along
    is not yet converged. A NaN residual never converges."""
    if residual <= tol:
        return True
    if residual <= floor and residual > 0.5 * previous:
        return drop <= CHORD_STALL if chord else True
    return False


def suspect_steps(method: str, t, contraction) -> np.ndarray:
    """The steps ``i`` (ints, ``(S,)``) whose Newton contraction ``contraction[i]`` (``(M,)``, see
    :func:`step_with_contraction`) exceeds ``CONTRACTION_LIMIT``; if there are any, one
    :class:`~geomech.errors.GeomechWarning` names the first, its time ``t[i]`` (``t`` the
    ``(M+1,)`` grid) and their number."""
    contraction = np.asarray(contraction, dtype=float)
    suspect = np.flatnonzero(contraction > CONTRACTION_LIMIT)
    if suspect.size:
        i = int(suspect[0])
        warnings.warn(
            f"{method}: {suspect.size} of {contraction.size} steps are suspect, the first at step {i} "
            f"(t = {t[i]:.6g}, h = {t[i + 1] - t[i]:.3g}): Newton's steps from the predictor did not shrink "
            f"fast (ratio |dw_j+1| / |dw_j| = {contraction[i]:.3g} > {CONTRACTION_LIMIT:g}), so the root found "
            "may not be the step's continuation from h = 0 but a distant one; they are listed in "
            "trajectory.suspect_steps; use a smaller h",
            GeomechWarning,
            stacklevel=3,
        )
    return suspect


class NewtonFailure(Exception):
    """Raised by a kernel solve; :func:`geomech.integrate` turns it into a NewtonConvergenceError."""

    def __init__(self, residual, iterations):
        super().__init__(f"residual {residual:.3e} after {iterations} iterations")
        self.residual = residual
        self.iterations = iterations


@dataclass
class Kernel:
    """One (implicit or explicit) step kernel, built for one problem.

    ``newton(w, z0, h) -> (r (nw,), dr/dw (nw, nw))``; ``guess(z0, h) -> w (nw,)``;
    ``output(w, z0, h) -> z1 (2N,)``. For ``nw = 0`` the ``w`` argument is an empty vector.
    ``build(w, z0, h) -> (w_guess, r, z1)`` writes the same step as casadi expressions of any
    symbols, for compiled paths.
    """

    nw: int
    guess: ca.Function
    output: ca.Function
    residual: ca.Function
    build: object = field(repr=False, default=None)
    _sens: ca.Function | None = field(default=None, repr=False)
    _newton: ca.Function | None = field(default=None, repr=False)
    _free: MatrixFreeNewton | bool | None = field(default=None, repr=False)  # False: expanded; None: undecided

    @property
    def matrix_free(self) -> bool:
        """Whether Newton's linear systems are solved without expanding ``dr/dw`` (decided at the
        first :meth:`linearize`): a kernel written by ``build`` whose residual is an SX function
        (the problems with a quadratic cost) and whose expanded Jacobian is estimated above
        ``EXPAND_LIMIT`` instructions (``nw`` times the residual's), unless its residual cannot
        be written in MX."""
        if self._free is not None:
            return self._free is not False
        return (
            self.build is not None
            and self.residual.is_a("SXFunction")
            and self.nw * self.residual.n_instructions() > EXPAND_LIMIT
        )

    def linearize(self, w, z0, h):
        """``(r, solve)`` at the iterate ``w`` ``(nw,)``: the residual ``r`` ``(nw,)`` and
        ``solve(b) = (dr/dw)^-1 b`` ``(nw,)``; numpy's LinAlgError for a singular ``dr/dw``.
        Small kernels: ``dr/dw`` from :attr:`newton` (one expanded SX function), by LU; large
        ones (:attr:`matrix_free`): GMRES on ``dr/dw`` products
        (:class:`~geomech.integrators.matrix_free.MatrixFreeNewton`)."""
        if self._free is None:
            try:
                self._free = self.matrix_free and MatrixFreeNewton(self.build, self.nw, self.residual)
            except (TypeError, NotImplementedError, RuntimeError) as exc:  # a kernel written for SX only
                if out_of_memory(exc):
                    raise
                self._free = False
        if self._free is False:
            r, J = self.newton(w, z0, h)
            J = np.array(J)
            return np.array(r).ravel(), lambda b: np.linalg.solve(J, b)
        return np.array(self.residual(w, z0, h)).ravel(), self._free.solver(w, z0, h)

    def chord_matrix(self):
        """``(w, z0, M)``: :func:`~geomech.integrators.matrix_free.chord_matrix` of the kernel,
        ``M = dr/dw`` at ``h = 0`` in the SX symbols ``w`` and ``z0``."""
        return chord_matrix(self.build, self.nw, self.residual)

    @property
    def newton(self) -> ca.Function:
        """``(w, z0, h) -> (r, dr/dw)``, built on first use (the compiled path never needs it,
        and the Jacobian is most of a kernel's building time)."""
        if self._newton is None:
            args = self.residual.sx_in() if self.residual.is_a("SXFunction") else self.residual.mx_in()
            r = self.residual(*args)
            self._newton = ca.Function("newton", args, [r, ca.jacobian(r, args[0])])
        return self._newton

    def sensitivities(self) -> ca.Function:
        """``(w, z0, h) -> (dr/dw, dr/dz0, dz1/dw, dz1/dz0)``; for a :attr:`matrix_free` kernel
        by :func:`~geomech.integrators.matrix_free.jacobian_by_directions` of the kernel written
        in MX (the functions it calls differentiated one direction at a time)."""
        if self._sens is None:
            w, z0, h = (ca.MX.sym(s, *self.residual.size_in(i)) for i, s in enumerate(("w", "z0", "h")))
            if self.matrix_free:
                _, r, z1 = self.build(w, z0, h)
                whole, nw = jacobian_by_directions(ca.vertcat(r, z1), ca.vertcat(w, z0)), self.nw
                blocks = [whole[:nw, :nw], whole[:nw, nw:], whole[nw:, :nw], whole[nw:, nw:]]
            else:
                r, z1 = self.residual(w, z0, h), self.output(w, z0, h)
                blocks = [ca.jacobian(r, w), ca.jacobian(r, z0), ca.jacobian(z1, w), ca.jacobian(z1, z0)]
            self._sens = ca.Function("sens", [w, z0, h], blocks)
        return self._sens


def make_kernel(symbol, nz: int, nw: int, build) -> Kernel:
    """Build a kernel from ``build(w, z0, h) -> (w_guess, r, z1)`` written with casadi ops.

    ``symbol`` is ``casadi.SX`` or ``casadi.MX`` (the problem's), ``nz`` the state size
    (``ocp.nz``: ``z = (q, y, mu, p_y)``).
    """
    w, z0, h = symbol.sym("w", nw), symbol.sym("z0", nz), symbol.sym("h")
    w_guess, r, z1 = build(w, z0, h)
    guess = ca.Function("guess", [z0, h], [w_guess])
    residual = ca.Function("residual", [w, z0, h], [r])
    output = ca.Function("output", [w, z0, h], [z1])
    return Kernel(nw, guess, output, residual, build)


class Integrator(abc.ABC):
    """A one-step method for Hamilton's equations of an :class:`OptimalControlProblem`.

    Subclasses set ``name``, ``order``, ``symplectic``, ``implicit``, ``symmetric`` and
    implement ``_kernels(ocp) -> [(Kernel, fraction), ...]``: the step of size ``h`` applies
    each kernel in turn with step ``fraction * h``.
    """

    name = "integrator"
    order = 1
    symplectic = False
    implicit = False
    symmetric = False
    description = ""

    def kernels(self, ocp):
        """The kernels of this method for ``ocp`` (cached on the problem)."""
        cache = ocp.__dict__.setdefault("_kernel_cache", {})
        key = self.cache_key()
        if key not in cache:
            with symbolic_memory(f"building the kernels of {self.name}", getattr(ocp, "nv", None)):
                cache[key] = self._kernels(ocp)
        return cache[key]

    def cache_key(self):
        return (type(self).__name__, self.name, repr(self))

    def symplectic_on(self, system) -> bool:
        """Whether the step is exactly symplectic on the phase space of ``system`` (a
        :class:`~geomech.system.NonholonomicSystem`, with or without holonomic rows, or its
        :class:`~geomech.space.ConfigurationSpace`); ``symplectic`` is the declaration for
        ``R^n``. The lifted maps are global maps (of ``D``, on ``Q`` or on ``N = {g = 0}``) and stay
        symplectic on every space; a Runge-Kutta method runs in the chart at the current point
        (Munthe-Kaas) and is symplectic where those charts are translates of one another, on a
        product of ``R`` and ``SO(2)`` (:meth:`RungeKutta.symplectic_on`)."""
        return self.symplectic

    @abc.abstractmethod
    def _kernels(self, ocp):
        """Implemented by every subclass."""

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r} order={self.order}>"


def newton_solve(kernel: Kernel, z0: np.ndarray, h: float, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER):
    """Solve one kernel by Newton from its predictor; return ``(z1, iterations)``."""
    z1, its, _ = _newton_output(kernel, z0, h, tol, max_iter)
    return z1, its


def _newton_output(kernel, z0, h, tol, max_iter):
    w, its, theta = _newton(kernel, z0, h, tol, max_iter)
    return np.array(kernel.output(w, z0, h)).ravel(), its, theta


def solve_unknowns(kernel: Kernel, z0: np.ndarray, h: float, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER):
    """The unknowns ``w`` of a kernel by Newton from its predictor: ``(w (nw,), iterations)``.

    Converged by :func:`converged` on ``|r|_inf / max(1, |z0|_inf)``: below ``tol``, or
    stopped halving below ``NEWTON_FLOOR`` (round-off reached). Raises
    :class:`NewtonFailure` (residual, iterations) otherwise.
    """
    w, its, _ = _newton(kernel, z0, h, tol, max_iter)
    return w, its


def _newton(kernel, z0, h, tol, max_iter):
    """:func:`solve_unknowns` and the contraction ``theta`` of the iteration: the largest ratio
    ``|dw_(j+1)|_inf / |dw_j|_inf`` of successive Newton steps among the steps ``dw_j`` larger
    than ``NEWTON_FLOOR * max(1, |z0|_inf)`` (smaller ones are round-off); 0 if there are none.

    Why it flags a distant root: with ``omega`` the affine-covariant Lipschitz constant of the
    Jacobian (Deuflhard, Newton Methods for Nonlinear Problems, 2004, chapter 2), Newton's
    steps obey ``|dw_1| <= omega |dw_0|^2 / 2``, so ``theta >= |dw_1| / |dw_0|`` is a lower
    bound of ``h_0 / 2``, ``h_0 = omega |dw_0|``. The Newton-Kantorovich theorem certifies a
    unique root near the predictor, the one Newton converges to, only for ``h_0 <= 1/2``;
    ``theta > 1/2`` means ``h_0 > 1``: the predictor is not known to lie in the basin of the
    root that continues the step from ``h = 0``, and the root found may be another one. A
    resolved step contracts fast: ``theta ~ omega |dw_0|`` vanishes with ``h`` (``|dw_0|`` is
    the predictor's error, ``O(h^2)`` for these first-order predictors). Implicit Runge-Kutta
    codes watch the same ratio to reject steps (Hairer and Wanner, Solving ODEs II, section
    IV.8). Measured on the paper's sleigh, ``T = 20``: midpoint at ``h = 0.05``,
    ``theta < 1e-4`` at every step; at ``h = 3`` the step at ``t = 9``, where ``H`` jumps
    from 0.005 to -6.8, has ``theta = 1.27``.
    """
    if kernel.nw == 0:
        return np.zeros(0), 0, 0.0
    scale = max(1.0, float(np.max(np.abs(z0))))
    w = np.array(kernel.guess(z0, h)).ravel()
    previous = np.inf
    last_step, theta = 0.0, 0.0
    for it in range(max_iter + 1):
        r, solve = kernel.linearize(w, z0, h)
        rn = float(np.max(np.abs(r)))
        if not np.isfinite(rn):
            raise NewtonFailure(rn, it)
        if converged(rn / scale, previous, tol=tol):
            return w, it, theta
        if it == max_iter:
            break
        try:
            dw = solve(r)
        except np.linalg.LinAlgError:
            raise NewtonFailure(rn, it) from None
        size = float(np.max(np.abs(dw)))
        if last_step > NEWTON_FLOOR * scale:
            theta = max(theta, size / last_step)
        last_step = size
        w = w - dw
        previous = rn / scale
    raise NewtonFailure(rn, max_iter)


def step(integrator: Integrator, ocp, z0, h, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER):
    """One step of ``integrator`` of size ``h`` from ``z0`` ``(nz,)``: ``(z1 (nz,), iterations)``."""
    z1, total, _ = step_with_contraction(integrator, ocp, z0, h, tol, max_iter)
    return z1, total


def step_with_contraction(integrator: Integrator, ocp, z0, h, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER):
    """:func:`step` and the Newton contraction of the step: ``(z1 (nz,), iterations, theta)``,
    ``theta`` the largest contraction ratio of its kernels' Newton iterations (see
    :func:`_newton`; 0 for an explicit method). ``theta > CONTRACTION_LIMIT`` marks a step whose
    root may not be the continuation of the step from ``h = 0``."""
    z = np.asarray(z0, dtype=float)
    total, theta = 0, 0.0
    with symbolic_memory(
        f"building Newton's derivatives of {integrator.name}'s kernels or taking its steps", getattr(ocp, "nv", None)
    ):
        for kernel, fraction in integrator.kernels(ocp):
            z, its, th = _newton_output(kernel, z, fraction * h, tol, max_iter)
            total += its
            theta = max(theta, th)
    return z, total, theta


def step_jacobian(integrator: Integrator, ocp, z0, h, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER, iterations=False):
    """``(z1, dz1/dz0)`` of one step, ``(nz,)`` and ``(nz, nz)``, by the implicit function theorem:
    ``dz1/dz0 = dout/dz0 - dout/dw (dr/dw)^{-1} dr/dz0`` per kernel, chained over the kernels.

    The derivative is taken in the coordinates ``z`` themselves (the step extended off the
    manifold by its formula); :func:`tangent_jacobian` turns it into one between velocity
    coordinates of the states, and :func:`canonical_jacobian` into one between canonical charts.
    ``iterations=True`` returns ``(z1, dz1/dz0, Newton iterations)``."""
    z = np.asarray(z0, dtype=float)
    Jac = np.eye(z.size)
    total = 0
    with symbolic_memory(
        f"building the derivatives of {integrator.name}'s kernels or taking its steps with their Jacobians",
        getattr(ocp, "nv", None),
    ):
        for kernel, fraction in integrator.kernels(ocp):
            hk = fraction * h
            w, its = solve_unknowns(kernel, z, hk, tol, max_iter)
            total += its
            z1 = np.array(kernel.output(w, z, hk)).ravel()
            rw, rz, ow, oz = (np.array(v) for v in kernel.sensitivities()(w, z, hk))
            D = oz - ow @ np.linalg.solve(rw, rz) if kernel.nw else oz
            Jac = D @ Jac
            z = z1
    return (z, Jac, total) if iterations else (z, Jac)


def _embedding(ocp, z):
    """``E(z)`` ``(nz, 2N)``: the derivative of ``(q (+) d, y, mu, p_y)`` in ``(d, y, mu, p_y)``
    at ``d = 0`` (on a configuration manifold ``N``: of ``(psi_q(d), y, mu, p_y)``, ``d`` ``(n,)``), and
    ``E^+(z)`` ``(2N, nz)``, its left inverse ``(E^T E)^-1 E^T``."""
    cache = ocp.__dict__.setdefault("_kernel_cache", {})
    if "embedding" not in cache:
        space = ocp.system.space
        q = ca.SX.sym("q", ocp.nq)
        if ocp.system.h:
            d = ca.SX.sym("d", ocp.n)
            T = ca.substitute(ca.jacobian(ocp.system.chart.psi_fn(q, d), d), d, ca.DM.zeros(ocp.n))
        else:
            T = space.tangent_expr(q) if not space.vector_space else ca.SX.eye(ocp.nq)
        cache["embedding"] = ca.Function("T", [q], [T, ca.solve(T.T @ T, T.T)])
    T, T_plus = (np.array(v) for v in cache["embedding"](z[: ocp.nq]))
    rest = ocp.nz - ocp.nq
    E = np.block([[T, np.zeros((ocp.nq, rest))], [np.zeros((rest, ocp.n)), np.eye(rest)]])
    E_plus = np.block([[T_plus, np.zeros((ocp.n, rest))], [np.zeros((rest, ocp.nq)), np.eye(rest)]])
    return E, E_plus


def tangent_jacobian(ocp, z0, z1, jacobian):
    """``E^+(z1) J E(z0)`` ``(2N, 2N)``: a Jacobian ``J = dz1/dz0`` ``(nz, nz)`` in the velocity
    coordinates ``z = (q (+) d, y, mu, p_y)`` of ``(d, y, mu, p_y)`` around ``z0`` and ``z1``
    (on ``R^n`` it is ``J``)."""
    return _embedding(ocp, z1)[1] @ jacobian @ _embedding(ocp, z0)[0]


def canonical_jacobian(ocp, z0, z1, jacobian):
    """``J`` ``(nz, nz)`` written between the canonical coordinates ``x = (w, y, p_w, p_y)`` of
    the retraction charts at ``q(z0)`` and at ``q(z1)`` ``(2N, 2N)``: the chart map
    ``x -> (q (+) w, y, Jr(q, w)^-T p_w, p_y)`` (:attr:`OptimalControlProblem.recentre_fn`)
    before, its inverse after. A symplectic step gives ``J~^T Omega J~ = Omega``."""
    cache = ocp.__dict__.setdefault("_kernel_cache", {})
    if "chart_derivative" not in cache:
        q, x = ca.SX.sym("q", ocp.nq), ca.SX.sym("x", 2 * ocp.N)
        cache["chart_derivative"] = ca.Function("dchart", [q, x], [ca.jacobian(ocp.recentre_fn(q, x), x)])
    chart = cache["chart_derivative"]
    C0 = np.array(chart(*ocp.chart_point(z0)))
    C1 = np.array(chart(*ocp.chart_point(z1)))
    E_plus = _embedding(ocp, z1)[1]
    return np.linalg.solve(E_plus @ C1, E_plus @ jacobian @ C0)
