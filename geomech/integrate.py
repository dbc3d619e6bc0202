"""The one time loop: ``integrate(ocp, z0, T, h, method) -> Trajectory``."""

from __future__ import annotations

import time
import warnings

import numpy as np

from . import integrators
from .checks import positive_integer, real_number  # noqa: F401  (used by compiled.py, shooting.py too)
from .control import OptimalControlProblem
from .errors import GeomechInputError, GeomechWarning, NewtonConvergenceError, SolverError
from .integrators.base import CONTRACTION_LIMIT, NEWTON_MAX_ITER, NEWTON_TOL, Integrator, NewtonFailure, \
    step_with_contraction
from .system import NonholonomicSystem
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
    T, h = real_number(T, "T"), real_number(h, "h")
    for name, value in (("T", T), ("h", h)):
        if not np.isfinite(value):
            raise GeomechInputError(f"{name} must be a finite number, got {name} = {value!r}")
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


def suspect_steps(method: str, t, contraction) -> np.ndarray:
    """The steps ``i`` (ints, ``(S,)``) whose Newton contraction ``contraction[i]`` (``(M,)``, see
    :func:`geomech.integrators.base.step_with_contraction`) exceeds ``CONTRACTION_LIMIT``; if
    there are any, one :class:`GeomechWarning` names the first, its time ``t[i]`` (``t`` the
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
            "trajectory.suspect_steps; use a smaller h", GeomechWarning, stacklevel=3)
    return suspect


def check_newton_options(tol, max_iter, names=("tol", "max_iter")):
    """Newton's tolerance must be a finite real number > 0 and its iteration cap an integer >= 1
    (GeomechInputError naming ``names`` otherwise); returns ``(tol, max_iter)`` as float, int."""
    value = real_number(tol, names[0])
    if not (np.isfinite(value) and value > 0):
        raise GeomechInputError(f"{names[0]} must be a finite number > 0 (Newton's relative residual "
                                f"tolerance), got {names[0]} = {tol!r}")
    return value, positive_integer(max_iter, names[1])


def check_arguments(ocp, method, progress=None, backend="auto") -> Integrator:
    """The integrator of ``method`` after checking the arguments of :func:`integrate` that are not
    numbers: ``ocp`` an OptimalControlProblem, ``method`` a registered name or an Integrator,
    ``progress`` None or a callable, ``backend`` one of :data:`BACKENDS`."""
    if not isinstance(ocp, OptimalControlProblem):
        hint = (": wrap the system in an optimal control problem, gm.OptimalControlProblem(system, cost)"
                if isinstance(ocp, NonholonomicSystem) else "")
        raise GeomechInputError(f"ocp must be an OptimalControlProblem, got {type(ocp).__name__}{hint}")
    if not isinstance(method, (str, Integrator)):
        raise GeomechInputError(f"method must be a method name ({', '.join(integrators.available())}) or an "
                                f"Integrator, got {method!r}")
    if progress is not None and not callable(progress):
        raise GeomechInputError(f"progress must be a callable (steps_done, steps_total) or None, got {progress!r}")
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise GeomechInputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return integrators.get(method)


def integrate(ocp, z0, T, h, method="midpoint", *, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER,
              progress=None, backend="auto") -> Trajectory:
    """Integrate Hamilton's equations of ``ocp`` from ``z0`` ``(nz,)`` over ``[0, T]`` with step ``h``.

    ``method``: a registered name (``geomech.integrators.available()``) or an Integrator.
    ``tol``, ``max_iter``: Newton's relative residual tolerance and iteration cap for implicit
    steps; a step that does not converge raises :class:`NewtonConvergenceError` naming the step,
    the time and the residual. ``progress``: optional callable ``(steps_done, steps_total)``.
    ``backend``: ``"auto"`` (default) runs the compiled path of :mod:`geomech.compiled` where it
    applies (an SX Hamiltonian: costs quadratic in ``u``) and this Python loop elsewhere; on a
    cold cache it never waits for a compiler: the run starts on the Python loop and switches to
    the compiled library when a background compile, started only if the run is long enough to
    repay it, is ready (``backend="adaptive"`` of :func:`geomech.compiled.integrate_compiled`).
    ``"compiled"`` insists on the compiled path, compiling first; ``"python"`` is the reference
    loop, one casadi call per Newton iteration.

    Every argument is checked before any work (and before any compilation): a
    :class:`~geomech.errors.GeomechInputError` names the one that is wrong. ``T = 0`` gives a
    trajectory of one sample and no steps.

    Suspect steps (this Python loop): a step whose Newton iteration from the method's
    predictor does not contract, ``|dw_1| / |dw_0| > CONTRACTION_LIMIT`` (see
    :func:`geomech.integrators.base.step_with_contraction`), is outside the region where the
    predictor's linearisation is valid and may have converged to a root that is not the
    continuation of the step from ``h = 0`` (a distant root, a wrong trajectory). Such steps are
    recorded in ``Trajectory.suspect_steps`` and counted in ``metrics()``; one
    :class:`~geomech.errors.GeomechWarning` per run names the first (step and time). The cure
    is a smaller ``h``.
    """
    integrator = check_arguments(ocp, method, progress, backend)
    t = time_grid(T, h, ocp.nz)
    tol, max_iter = check_newton_options(tol, max_iter)
    z = ocp.check_state(z0)
    if backend != "python":
        from . import compiled  # lazy: geomech.compiled imports time_grid from this module

        if backend == "compiled" or compiled.applies(ocp, integrator):
            # "auto": a cached library, else the Python loop while a compile that pays runs beside it
            return compiled.integrate_compiled(ocp, z, t[-1], h, integrator, tol=tol, max_iter=max_iter,
                                               progress=progress,
                                               backend="auto" if backend == "compiled" else "adaptive")
    steps = t.size - 1
    Z = np.empty((steps + 1, z.size))
    Z[0] = z
    iterations = np.zeros(steps, dtype=int)
    contraction = np.zeros(steps)
    start = time.perf_counter()
    report = max(1, steps // 100)
    for i in range(steps):
        hi = t[i + 1] - t[i]
        try:
            Z[i + 1], iterations[i], contraction[i] = step_with_contraction(integrator, ocp, Z[i], hi, tol,
                                                                            max_iter)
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
    try:
        ocp.system.distribution.check_along(Z[:, :ocp.nq], t)
    except np.linalg.LinAlgError:
        raise SolverError(f"{integrator.name}: the metric G_D of D is not finite along the trajectory "
                          f"(states up to {np.abs(Z).max():.3g}); try a smaller h or a smaller state") from None
    suspect = suspect_steps(integrator.name, t, contraction)
    return Trajectory(ocp, t, Z, integrator.name, iterations, seconds, suspect_steps=suspect)
