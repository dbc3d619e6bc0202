"""The one time loop: ``integrate(ocp, z0, T, h, method) -> Trajectory``."""

from __future__ import annotations

import time

import numpy as np

from . import integrators
from .errors import GeomechInputError, NewtonConvergenceError, SolverError
from .integrators.base import NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure
from .trajectory import Trajectory


#: the most steps :func:`time_grid` makes: larger grids are refused up front (``T / h`` steps)
MAX_STEPS = 10_000_000
#: the most bytes a trajectory on the grid may take, ``(steps + 1) * state_size * 8``, where
#: :func:`time_grid` is given the state size
MAX_TRAJECTORY_BYTES = 2 * 1024 ** 3


def time_grid(T, h, state_size=None) -> np.ndarray:
    """``(N+1,)`` times ``0, h, 2h, ..., T``; the last step is shortened if ``T / h`` is not whole.

    Refused up front (GeomechInputError naming the step count and the memory): grids of more
    than :data:`MAX_STEPS` steps and, if ``state_size`` (the number of floats per sample, e.g.
    ``ocp.nz``) is given, trajectories of more than :data:`MAX_TRAJECTORY_BYTES`.
    """
    for name, value in (("T", T), ("h", h)):
        if not np.isscalar(value) or not np.isfinite(value):
            raise GeomechInputError(f"{name} must be a finite number, got {value!r}")
    if h <= 0:
        raise GeomechInputError(f"the step h must be positive, got h = {h}")
    if T < 0:
        raise GeomechInputError(f"the final time T must be >= 0, got T = {T}")
    if state_size is not None and (isinstance(state_size, bool) or not isinstance(state_size, (int, np.integer))
                                   or state_size < 1):
        raise GeomechInputError(f"state_size must be a positive integer, got {state_size!r}")
    ratio = float(T) / float(h)  # inf, not an exception, for a subnormal h
    count = f"{ratio:.3g}" if np.isfinite(ratio) else "more than 1e308"
    if ratio - 1e-9 > MAX_STEPS:
        raise GeomechInputError(
            f"T = {T:g} with h = {h:g} is {count} steps, more than geomech.integrate.MAX_STEPS = "
            f"{MAX_STEPS:,}" + (f" (a trajectory of {(ratio + 1) * state_size * 8 / 1e9:.3g} GB)"
                                 if state_size and np.isfinite(ratio) else "")
            + "; use a larger h or a shorter T")
    if state_size is not None and (ratio + 1) * state_size * 8 > MAX_TRAJECTORY_BYTES:
        raise GeomechInputError(
            f"T = {T:g} with h = {h:g} is {ratio:.3g} steps, a trajectory of {(ratio + 1) * state_size * 8 / 1e9:.3g} "
            f"GB ({state_size} floats per sample), more than geomech.integrate.MAX_TRAJECTORY_BYTES = "
            f"{MAX_TRAJECTORY_BYTES / 1e9:.3g} GB; use a larger h or a shorter T")
    steps = int(np.ceil(ratio - 1e-9))
    t = np.minimum(np.arange(steps + 1) * float(h), float(T))
    if steps:
        t[-1] = float(T)
    return t


BACKENDS = ("auto", "compiled", "python")


def check_newton_options(tol, max_iter):
    """Newton's tolerance must be positive and its iteration cap at least 1."""
    if not (np.isfinite(tol) and tol > 0) or int(max_iter) < 1:
        raise GeomechInputError(f"tol must be positive and max_iter >= 1, got tol = {tol}, max_iter = {max_iter}")


def integrate(ocp, z0, T, h, method="midpoint", *, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER,
              progress=None, backend="auto") -> Trajectory:
    """Integrate Hamilton's equations of ``ocp`` from ``z0`` ``(2N,)`` over ``[0, T]`` with step ``h``.

    ``method``: a registered name (``geomech.integrators.available()``) or an Integrator.
    ``tol``, ``max_iter``: Newton's relative residual tolerance and iteration cap for implicit
    steps; a step that does not converge raises :class:`NewtonConvergenceError` naming the step,
    the time and the residual. ``progress``: optional callable ``(steps_done, steps_total)``.
    ``backend``: ``"auto"`` (default) runs the compiled path of :mod:`geomech.compiled` where it
    applies (an SX Hamiltonian: costs quadratic in ``u``) and this Python loop elsewhere;
    ``"compiled"`` insists on it; ``"python"`` is the reference loop, one casadi call per
    Newton iteration.
    """
    if backend not in BACKENDS:
        raise GeomechInputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend != "python":
        from . import compiled  # lazy: geomech.compiled imports time_grid from this module

        if backend == "compiled" or compiled.applies(ocp, method):
            return compiled.integrate_compiled(ocp, z0, T, h, method, tol=tol, max_iter=max_iter,
                                               progress=progress)
    integrator = integrators.get(method)
    z = ocp.check_state(z0)
    t = time_grid(T, h)
    check_newton_options(tol, max_iter)
    steps = t.size - 1
    Z = np.empty((steps + 1, z.size))
    Z[0] = z
    iterations = np.zeros(steps, dtype=int)
    start = time.perf_counter()
    report = max(1, steps // 100)
    for i in range(steps):
        hi = t[i + 1] - t[i]
        try:
            Z[i + 1], iterations[i] = integrators.step(integrator, ocp, Z[i], hi, tol, max_iter)
        except NewtonFailure as failure:
            raise NewtonConvergenceError(
                f"{integrator.name}: Newton did not converge at step {i} (t = {t[i]:.6g}, h = {hi:.3g}): "
                f"residual {failure.residual:.3e} after {failure.iterations} iterations; try a smaller h "
                "or a larger max_iter", step=i, time=float(t[i]), residual=failure.residual,
                iterations=failure.iterations) from None
        if not np.all(np.isfinite(Z[i + 1])):
            raise SolverError(f"{integrator.name}: non-finite state at step {i + 1} (t = {t[i + 1]:.6g}); "
                              "try a smaller h")
        if progress is not None and ((i + 1) % report == 0 or i + 1 == steps):
            progress(i + 1, steps)
    seconds = time.perf_counter() - start
    ocp.system.distribution.check_along(Z[:, :ocp.nq], t)
    return Trajectory(ocp, t, Z, integrator.name, iterations, seconds)
