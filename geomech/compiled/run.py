"""The compiled runs: :func:`integrate_compiled` returns the same
:class:`~geomech.trajectory.Trajectory` as the Python reference loop of
:func:`geomech.integrate`, and :func:`run_batch` runs many initial conditions on threads
(ctypes releases the GIL; each trajectory computed exactly as by :func:`integrate_compiled`).

A step the library does not converge in ``max_iter`` iterations, or whose state is not finite,
is redone by the Python reference (which raises :class:`~geomech.errors.NewtonConvergenceError`
naming the step, time and residual, or :class:`~geomech.errors.SolverError`), and the compiled
run goes on from the next step. With ``newton="auto"`` many such steps switch the rest of the
run to ``newton="newton"``. The basis check along the run is the reference's where the
driver's cheap bound does not clear every state.

Only problems whose Hamiltonian is an SX expression (``ocp.symbol is casadi.SX``: the costs
quadratic in ``u``) are compiled; :func:`applies` says whether a problem and method qualify.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np

from .. import arguments, integrators
from ..arguments import check_newton_options, time_grid
from ..distribution import DEGENERACY_CONDITION
from ..errors import GeomechInputError, NewtonConvergenceError, SolverError
from ..integrators.base import NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure, step_with_contraction, suspect_steps
from ..trajectory import Trajectory
from . import settings
from .build import CompiledC
from .first_use import _first_use
from .kernels import basis_condition
from .settings import _LOCK, _configuration_size, _state_size
from .source import method_source


def applies(ocp, method) -> bool:
    """Whether the compiled path can run ``method`` on ``ocp`` (an SX Hamiltonian)."""
    integrators.get(method)
    return getattr(ocp, "symbol", None) is ca.SX


def integrate_compiled(
    ocp,
    z0,
    T,
    h,
    method="midpoint",
    *,
    tol=NEWTON_TOL,
    max_iter=NEWTON_MAX_ITER,
    progress=None,
    newton="auto",
    backend="compiled",
) -> Trajectory:
    """:func:`geomech.integrate` by the compiled path: same arguments, same :class:`Trajectory`,
    same errors (see the module docstring).

    ``newton``: ``"auto"`` (chord, switching to Newton if the chord fails often), ``"chord"`` or
    ``"newton"``. ``backend`` (:mod:`geomech.arguments`): ``"compiled"`` (default: compile
    first, or load the cached library; :class:`CompilerUnavailable` without a compiler) or
    ``"auto"`` (a cached library if there is one, else the Python loop, compiling in the
    background once the run is long enough to repay it: see the module docstring).
    ``newton_iterations`` of the result counts the iterations of the compiled iteration (chord
    iterations for the chord), and the reference's for steps the reference did.
    """
    backend = _backend(backend, "integrate_compiled")
    integrator, z, t = _check(ocp, z0, T, h, method, tol, max_iter, newton)
    start = time.perf_counter()
    runner = _Run(ocp, integrator, t, tol, int(max_iter), newton, backend, progress)
    Z, iterations, contraction = runner.run(z)
    return Trajectory(
        ocp,
        t,
        Z,
        integrator.name,
        iterations,
        time.perf_counter() - start,
        suspect_steps=suspect_steps(integrator.name, t, contraction),
    )


def run_batch(ocp, integrator, t, starts, tol, max_iter, newton, backend, threads) -> list:
    """The compiled runs of :func:`geomech.integrate_batch` (arguments checked there): one run of
    ``integrator`` on the grid ``t`` from each state of ``starts`` on ``threads`` threads, each
    computed exactly as by :func:`integrate_compiled`; ``[(Z, iterations, contraction), ...]``.
    ``backend="compiled"`` compiles before the threads start; ``"auto"`` applies the first-use
    rule to the whole batch: the Python seconds it weighs against the compile are those of every
    step still to run, in this trajectory and in the ones not started."""
    backend = _backend(backend, "run_batch")
    integrator = _check_method(ocp, integrator, newton)
    runner = _Run(ocp, integrator, t, tol, int(max_iter), newton, backend, None)
    if backend == "compiled":
        runner.prepare()  # compile once, before the threads start
    runner.queued = len(starts) * runner.hs.size

    def one(z0):
        with _LOCK:
            runner.queued -= runner.hs.size
        return runner.run(z0)

    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(one, starts))


def _backend(value, where) -> str:
    """The backend of the compiled runner (:data:`BACKENDS`), by :func:`geomech.arguments.backend`."""
    name = arguments.backend(value, where, stacklevel=3)
    if name not in settings.BACKENDS:
        raise GeomechInputError(
            f"{where} runs the compiled path (backend 'auto' or 'compiled'); for the Python "
            "reference loop use geomech.integrate(..., backend='python')"
        )
    return name


def _check(ocp, z0, T, h, method, tol, max_iter, newton):
    integrator = _check_method(ocp, method, newton)
    z = None if z0 is None else ocp.check_state(z0)
    t = time_grid(T, h, _state_size(ocp))
    check_newton_options(tol, max_iter)
    return integrator, z, t


def _check_method(ocp, method, newton):
    integrator = integrators.get(method)
    if not applies(ocp, integrator):
        raise GeomechInputError(
            "the compiled path needs a Hamiltonian written in casadi SX (a cost quadratic in u); "
            "this problem's is MX: use geomech.integrate(..., backend='python')"
        )
    if newton not in settings.NEWTON_MODES:
        raise GeomechInputError(f"newton must be one of {settings.NEWTON_MODES}, got {newton!r}")
    return integrator


class _Run:
    """A run of one method on one time grid; ``run(z0)`` is thread-safe once prepared (without
    inputs).

    The forced equations (:mod:`geomech.compiled.forced`) add ``inputs`` ``U`` ``(M, nu)``
    (C-contiguous, the input held over each step), ``controller(i, Z)`` (fills ``U[i]`` from
    the state ``Z[i]`` before step ``i``: the run then goes one step per C call), their own
    ``reference(z, i) -> (z1, iterations, contraction)`` step and the ``label`` their errors
    start with."""

    def __init__(
        self,
        ocp,
        integrator,
        t,
        tol,
        max_iter,
        newton,
        backend,
        progress,
        inputs=None,
        controller=None,
        reference=None,
        label=None,
    ):
        self.ocp, self.integrator, self.t = ocp, integrator, t
        self.tol, self.max_iter, self.progress = tol, max_iter, progress
        self.mode = "chord" if newton in ("auto", "chord") else "newton"
        self.escalate = newton == "auto"
        self.backend = backend
        self.hs = np.diff(t)
        self.queued = 0  # steps of other runs still to come (a batch), for the first-use rule
        self.inputs, self.controller = inputs, controller
        self.reference = reference or self._reference_step
        self.label = label or integrator.name

    def prepare(self):
        return compiled_method(self.ocp, self.integrator, self.mode)

    def _method(self, mode, remaining, step_seconds):
        if self.backend == "auto":
            return _first_use(self.ocp, self.integrator, mode).method(remaining + self.queued, step_seconds)
        return compiled_method(self.ocp, self.integrator, mode)

    def run(self, z0):
        steps = self.hs.size
        Z = np.empty((steps + 1, z0.size))
        Z[0] = z0
        iterations = np.zeros(steps, dtype=int)
        # Newton contraction of the steps the reference did (suspect steps, see geomech.integrate);
        # 0 for the compiled ones: the chord gives up on a step that contracts by less than
        # CHORD_SLOW, and the reference redoes it, so a distant root is caught there
        contraction = np.zeros(steps)
        ratio = np.full(steps, np.nan)  # det(G_D) / trace(G_D)^k at Z[1:], where the compiled run gives it
        mode, fallbacks, i, warm = self.mode, 0, 0, False
        chunk = steps if self.progress is None else max(1, steps // 100)
        python_steps, python_seconds = 0, 0.0  # Python steps after the first (a warm-up) and their seconds
        U = self.inputs
        while i < steps:
            if self.controller is not None:
                self.controller(i, Z)
            method = self._method(mode, steps - i, python_seconds / python_steps if python_steps >= 2 else None)
            if method is None:  # first use: the Python reference until the library is ready
                start = time.perf_counter()
                Z[i + 1], iterations[i], contraction[i] = self.reference(Z[i], i)
                if not np.all(np.isfinite(Z[i + 1])):
                    self._non_finite(i + 1)
                seconds = time.perf_counter() - start
                if warm:
                    python_steps, python_seconds = python_steps + 1, python_seconds + seconds
                warm = True
                _first_use(self.ocp, self.integrator, mode).python_seconds += seconds
                i += 1
                if self.progress is not None and (i % chunk == 0 or i == steps):
                    self.progress(i, steps)
                continue
            n = 1 if self.controller is not None else min(chunk - i % chunk, steps - i)
            done = method.run(
                Z[i : i + n + 1],
                self.hs[i : i + n],
                self.tol,
                self.max_iter,
                iterations[i : i + n],
                ratio[i : i + n],
                U=None if U is None else U[i : i + n],
            )
            i += done
            if done < n:  # step i did not converge, or its state is not finite: redo it by the reference
                if not np.all(np.isfinite(Z[i + 1])) and method.last_converged:
                    self._non_finite(i + 1)
                Z[i + 1], iterations[i], contraction[i] = self.reference(Z[i], i)
                if not np.all(np.isfinite(Z[i + 1])):
                    self._non_finite(i + 1)
                ratio[i] = basis_condition(self.ocp, Z[i + 1])
                i += 1
                fallbacks += 1
                if self.escalate and mode == "chord" and fallbacks > max(10, settings.ESCALATE_FRACTION * i):
                    mode = "newton"
            if self.progress is not None and (i % chunk == 0 or i == steps):
                self.progress(i, steps)
        # the reference's check that the basis does not degenerate along the trajectory: exact
        # (an SVD per state) unless the cheap bound 1 / cond(G_D) >= det(G_D) / trace(G_D)^k clears every state
        if not np.all(ratio > 1.0 / DEGENERACY_CONDITION):
            self.ocp.system.distribution.check_along(Z[:, : _configuration_size(self.ocp)], self.t)
        return Z, iterations, contraction

    def _reference_step(self, z, i):
        hi = self.hs[i]
        try:
            return step_with_contraction(self.integrator, self.ocp, z, hi, self.tol, self.max_iter)
        except NewtonFailure as failure:
            raise _newton_failure(self.integrator, i, float(self.t[i]), hi, failure) from None

    def _non_finite(self, i):
        raise SolverError(f"{self.label}: non-finite state at step {i} (t = {self.t[i]:.6g}); try a smaller h")


def _newton_failure(integrator, i, t, h, failure) -> NewtonConvergenceError:
    """The reference's error for step ``i`` (at time ``t``, size ``h``) whose Newton failed."""
    return NewtonConvergenceError(
        f"{integrator.name}: Newton did not converge at step {i} (t = {t:.6g}, h = {h:.3g}): "
        f"residual {failure.residual:.3e} after {failure.iterations} iterations; try a smaller h "
        "or a larger max_iter",
        step=i,
        time=t,
        residual=failure.residual,
        iterations=failure.iterations,
    )


def compiled_method(ocp, integrator, mode="chord", *, jacobian=False) -> "CompiledC":
    """The compiled form of ``integrator`` on ``ocp`` (cached on the problem): a loaded
    :class:`CompiledC`. Compiles (or waits for a compile running in the background) if the
    library is in no cache; :class:`CompilerUnavailable` without a working C compiler.
    ``jacobian=True``: the library that also chains the step Jacobians (:func:`flow_compiled`)."""
    integrator = integrators.get(integrator)
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    key = (integrator.cache_key(), mode, jacobian)
    with _LOCK:
        if key in cache:
            return cache[key]
    method = method_source(ocp, integrator, mode, jacobian).compiled(block=True)
    with _LOCK:
        return cache.setdefault(key, method)
