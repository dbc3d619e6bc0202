"""The time loops: ``integrate(ocp, z0, T, h, method) -> Trajectory`` and ``integrate_batch``.

Each dispatches by the backend vocabulary of :mod:`geomech.arguments` to the compiled runner of
:mod:`geomech.compiled` or to the Python reference loop here (one casadi call per Newton
iteration, :func:`geomech.integrators.base.step_with_contraction` per step).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import arguments, compiled, integrators
from .arguments import MAX_STEPS, MAX_TRAJECTORY_BYTES, check_newton_options, check_progress, time_grid
from .checks import positive_integer
from .control import OptimalControlProblem
from .errors import GeomechInputError, NewtonConvergenceError, SolverError
from .integrators.base import (
    NEWTON_MAX_ITER,
    NEWTON_TOL,
    Integrator,
    NewtonFailure,
    step_with_contraction,
    suspect_steps,
)
from .system import NonholonomicSystem
from .trajectory import Trajectory

__all__ = [
    "integrate",
    "integrate_batch",
    "check_arguments",
    "time_grid",
    "check_newton_options",
    "suspect_steps",
    "MAX_STEPS",
    "MAX_TRAJECTORY_BYTES",
]

#: the backend names (:mod:`geomech.arguments`)
BACKENDS = arguments.BACKENDS


def check_arguments(ocp, method, progress=None) -> Integrator:
    """The integrator of ``method`` after checking the arguments of :func:`integrate` that are not
    numbers: ``ocp`` an OptimalControlProblem, ``method`` a registered name or an Integrator,
    ``progress`` None or a callable."""
    if not isinstance(ocp, OptimalControlProblem):
        hint = (
            ": wrap the system in an optimal control problem, gm.OptimalControlProblem(system, cost)"
            if isinstance(ocp, NonholonomicSystem)
            else ""
        )
        raise GeomechInputError(f"ocp must be an OptimalControlProblem, got {type(ocp).__name__}{hint}")
    if not isinstance(method, (str, Integrator)):
        raise GeomechInputError(
            f"method must be a method name ({', '.join(integrators.available())}) or an Integrator, got {method!r}"
        )
    check_progress(progress)
    return integrators.get(method)


def integrate(
    ocp,
    z0,
    T,
    h,
    method="midpoint",
    *,
    tol: float = NEWTON_TOL,
    max_iter: int = NEWTON_MAX_ITER,
    progress=None,
    backend: str = "auto",
) -> Trajectory:
    """Integrate Hamilton's equations of ``ocp`` from ``z0`` ``(nz,)`` over ``[0, T]`` with step ``h``.

    ``method``: a registered name (``geomech.integrators.available()``) or an Integrator.
    ``tol``, ``max_iter``: Newton's relative residual tolerance and iteration cap for implicit
    steps; a step that does not converge raises :class:`NewtonConvergenceError` naming the step,
    the time and the residual. ``progress``: optional callable ``(steps_done, steps_total)``.
    ``backend`` (:mod:`geomech.arguments`): ``"auto"`` (default) runs the compiled path of
    :mod:`geomech.compiled` where it applies (an SX Hamiltonian: costs quadratic in ``u``) and
    pays, and this Python loop elsewhere; on a cold cache it never waits for a compiler: the run
    starts on the Python loop and switches to the compiled library when a background compile,
    started only if the run is long enough to repay it, is ready. ``"compiled"`` insists on the
    compiled path, compiling first; ``"python"`` is the reference loop, one casadi call per
    Newton iteration.

    Every argument is checked before any work (and before any compilation): a
    :class:`~geomech.errors.GeomechInputError` names the one that is wrong. ``T = 0`` gives a
    trajectory of one sample and no steps.

    Suspect steps: a step whose Newton iteration from the method's predictor does not contract,
    ``|dw_1| / |dw_0| > CONTRACTION_LIMIT`` (see
    :func:`geomech.integrators.base.step_with_contraction`), is outside the region where the
    predictor's linearisation is valid and may have converged to a root that is not the
    continuation of the step from ``h = 0`` (a distant root, a wrong trajectory). Such steps are
    recorded in ``Trajectory.suspect_steps`` and counted in ``metrics()``; one
    :class:`~geomech.errors.GeomechWarning` per run names the first (step and time). The cure
    is a smaller ``h``.
    """
    name = arguments.backend(backend, "integrate")
    integrator = check_arguments(ocp, method, progress)
    t = time_grid(T, h, ocp.nz)
    tol, max_iter = check_newton_options(tol, max_iter)
    z = ocp.check_state(z0)
    if name == "compiled" or (name == "auto" and compiled.applies(ocp, integrator)):
        return compiled.integrate_compiled(
            ocp, z, t[-1], h, integrator, tol=tol, max_iter=max_iter, progress=progress, backend=name
        )
    start = time.perf_counter()
    Z, iterations, contraction = python_loop(ocp, integrator, t, z, tol, max_iter, progress)
    return Trajectory(
        ocp,
        t,
        Z,
        integrator.name,
        iterations,
        time.perf_counter() - start,
        suspect_steps=suspect_steps(integrator.name, t, contraction),
    )


def integrate_batch(
    ocp,
    Z0,
    T,
    h,
    method="midpoint",
    *,
    threads: int = 2,
    tol: float = NEWTON_TOL,
    max_iter: int = NEWTON_MAX_ITER,
    newton: str = "auto",
    backend: str = "auto",
) -> list[Trajectory]:
    """Integrate ``B`` initial conditions ``Z0`` ``(B, nz)`` on ``threads`` threads: a list of ``B``
    :class:`Trajectory` s on the same time grid, each equal to ``integrate(ocp, Z0[b], ...)`` with
    the same backend (:mod:`geomech.arguments`): ``"auto"`` (default) uses a cached library, and
    on a cold cache runs the trajectories on the Python loop while a background compile, started
    once the Python seconds of the whole batch still to run repay it, gets ready; ``"compiled"``
    compiles first; ``"python"`` runs the reference loop. ``newton`` is the compiled iteration's
    variant (:func:`geomech.compiled.integrate_compiled`). ``seconds`` of each is the wall time
    of the batch.
    """
    name = arguments.backend(backend, "integrate_batch")
    integrator = check_arguments(ocp, method)
    threads = positive_integer(threads, "threads")
    raw = np.asarray(Z0)
    if raw.dtype.kind not in "iuf":
        raise GeomechInputError(f"Z0 must be a (B, nz) array of real numbers, got dtype {raw.dtype}")
    Z0 = raw.astype(float)
    if Z0.ndim != 2 or Z0.shape[1] != ocp.nz:
        raise GeomechInputError(f"Z0 must have shape (B, nz) = (B, {ocp.nz}), got shape {Z0.shape}")
    t = time_grid(T, h, ocp.nz)
    tol, max_iter = check_newton_options(tol, max_iter)
    starts = [ocp.check_state(z, f"Z0[{b}]") for b, z in enumerate(Z0)]
    start = time.perf_counter()
    if name == "compiled" or (name == "auto" and compiled.applies(ocp, integrator)):
        results = compiled.run_batch(ocp, integrator, t, starts, tol, max_iter, newton, name, threads)
    else:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            results = list(pool.map(lambda z: python_loop(ocp, integrator, t, z, tol, max_iter), starts))
    seconds = time.perf_counter() - start
    return [
        Trajectory(ocp, t, Z, integrator.name, its, seconds, suspect_steps=suspect_steps(integrator.name, t, theta))
        for Z, its, theta in results
    ]


def python_loop(ocp, integrator, t, z, tol, max_iter, progress=None):
    """The reference loop over the grid ``t`` ``(M+1,)`` from ``z`` ``(nz,)``: ``(Z (M+1, nz),
    iterations (M,), contraction (M,))``, the arguments already checked. Raises
    :class:`NewtonConvergenceError` naming the step that does not converge,
    :class:`SolverError` for a non-finite state or a metric ``G_D`` that is not finite."""
    steps = t.size - 1
    Z = np.empty((steps + 1, z.size))
    Z[0] = z
    iterations = np.zeros(steps, dtype=int)
    contraction = np.zeros(steps)
    report = max(1, steps // 100)
    for i in range(steps):
        hi = t[i + 1] - t[i]
        try:
            Z[i + 1], iterations[i], contraction[i] = step_with_contraction(integrator, ocp, Z[i], hi, tol, max_iter)
        except NewtonFailure as failure:
            raise NewtonConvergenceError(
                f"{integrator.name}: Newton did not converge at step {i} (t = {t[i]:.6g}, h = {hi:.3g}): "
                f"residual {failure.residual:.3e} after {failure.iterations} iterations; try a smaller h "
                "or a larger max_iter",
                step=i,
                time=float(t[i]),
                residual=failure.residual,
                iterations=failure.iterations,
            ) from None
        if not np.all(np.isfinite(Z[i + 1])):
            raise SolverError(
                f"{integrator.name}: non-finite state at step {i + 1} (t = {t[i + 1]:.6g}); try a smaller h"
            )
        if progress is not None and ((i + 1) % report == 0 or i + 1 == steps):
            progress(i + 1, steps)
    try:
        ocp.system.distribution.check_along(Z[:, : ocp.nq], t)
    except np.linalg.LinAlgError:
        raise SolverError(
            f"{integrator.name}: the metric G_D of D is not finite along the trajectory "
            f"(states up to {np.abs(Z).max():.3g}); try a smaller h or a smaller state"
        ) from None
    return Z, iterations, contraction
