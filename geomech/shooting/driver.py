"""The shooting driver: :func:`shoot` checks its arguments, runs the direct solve and, if that
fails, the continuation in ``T``, and judges the solution's trajectory."""

from __future__ import annotations

import time

import numpy as np

from .. import arguments
from ..arguments import check_newton_options
from ..checks import as_vector, positive_integer, positive_real
from ..errors import GeomechInputError
from ..integrate import check_arguments
from ..integrators.base import NEWTON_MAX_ITER, NEWTON_TOL
from .continuation import Horizons
from .continuation import continuation as continue_in_T
from .problem import BoundaryValueProblem
from .residual import assemble
from .result import ShootingResult
from .seeding import segment_states
from .solver import ColumnScaled, column_norms, inf_norm, levenberg_marquardt
from .tolerances import TOLERANCES, check_tolerance, residual_tolerances

__all__ = ["shoot"]


def shoot(
    bvp: BoundaryValueProblem,
    method="midpoint",
    h=0.05,
    segments: int = 1,
    p0=None,
    *,
    tol: float = TOLERANCES.shoot,
    max_iter: int = 100,
    continuation: bool = True,
    max_perturbations: int = 4,
    newton_tol=NEWTON_TOL,
    newton_max_iter=NEWTON_MAX_ITER,
    backend: str = "auto",
    guess=None,
) -> ShootingResult:
    """Solve ``bvp`` by single (``segments = 1``) or multiple shooting with ``method`` and step ``h``.

    Parameters
    ----------
    bvp : BoundaryValueProblem
    method : a registered integrator name or an Integrator (default ``"midpoint"``).
    h : step of the grid ``time_grid(T, h)``.
    segments : number of shooting segments, ``1 <= segments <= steps``.
    p0 : ``(N,)`` guess of ``(mu, p_y)(0)``; default zero. ``"direct"``: the multipliers of a
        coarse trapezoidal collocation solve (:func:`geomech.direct.initial_costates`, about 0.1
        s), which leads shooting to one optimum of a maneuver between mirror-image optima
        without perturbations. For multiple shooting the segment states start with ``(q, y)``
        on the interpolation from start to goal (``(+)`` and ``difference``) and costates ``p0``,
        unless ``guess`` is given.
    tol : the inf-norm of the residual, relative to the problem's scale ``bvp.scale`` (``max(1,
        |start|, |goal|)``), at which the solve stops (default ``TOLERANCES.shoot``, 1e-11); in
        ``[2.2e-15, 1e-3]`` (:mod:`geomech.shooting.tolerances`).
    max_iter : Levenberg-Marquardt iterations of the direct solve; a badly scaled problem's
        retry gets ``max_iter`` more, the continuation in ``T`` ``3 max_iter`` more in all.
    continuation : try the continuation in ``T`` when the direct solve fails.
    max_perturbations : deterministic perturbations allowed per solve (see the module text).
    newton_tol, newton_max_iter : tolerance and cap of Newton inside implicit steps.
    backend : how the flow and its Jacobian are computed, in the one vocabulary of
        :mod:`geomech.arguments`. ``"auto"`` (default): by the compiled flow
        (:func:`geomech.compiled.flow_compiled`, one C call per segment) when its library is in
        memory or in the cache; else it is compiled in the background while the Python step
        Jacobians are used, and the solve switches to it when it is loaded. The compile starts
        once the Python step Jacobians of the problem and method have taken a quarter of its
        estimated compile time (see :func:`geomech.compiled.flow_compiled`). ``"compiled"``:
        compile first (and wait). ``"python"``: the Python step Jacobians only. The paths agree
        to round-off (the tests check 1e-12). The old names ``"adaptive"`` and ``"c"`` are
        accepted with a DeprecationWarning until the next release.
    guess : a solution or trajectory of ``bvp`` to start from (:mod:`geomech.shooting.seeding`):
        a shooting solution or a trajectory with costates (``z = (q, y, mu, p_y)``), or the direct
        method's solution (its ``p0`` and its ``(q, y)``; the costates at the segment starts are
        carried from ``p0`` by the flow). Multiple shooting's segment states start from it
        instead of the interpolation; ``p0``, where given, is still the start's costates, else
        the guess's.

    Returns
    -------
    ShootingResult
        Never raises for a failure to converge or a flow that breaks down: ``success = False``
        with the best iterate, its residual and a message. Bad input raises
        :class:`~geomech.errors.GeomechInputError`.
    """
    if not isinstance(bvp, BoundaryValueProblem):
        raise GeomechInputError(f"bvp must be a BoundaryValueProblem, got {type(bvp).__name__}")
    integrator = check_arguments(bvp.ocp, method)
    h, tol = positive_real(h, "h"), check_tolerance(tol)
    segments, max_iter = positive_integer(segments, "segments"), positive_integer(max_iter, "max_iter")
    max_perturbations = positive_integer(max_perturbations, "max_perturbations", low=0)
    if not isinstance(continuation, (bool, np.bool_)):
        raise GeomechInputError(f"continuation must be True or False, got {continuation!r}")
    newton_tol, newton_max_iter = check_newton_options(newton_tol, newton_max_iter, ("newton_tol", "newton_max_iter"))
    backend = arguments.backend(backend, "shoot")
    N = bvp.ocp.N
    clock = time.perf_counter()
    warm = ""
    if isinstance(p0, str):
        if p0 != "direct":
            raise GeomechInputError(f"p0 must be an (N,) = ({N},) array of costates, None or 'direct', got {p0!r}")
        from ..direct import initial_costates

        p0, _ = initial_costates(bvp)
        warm = "p0 from a coarse direct solve; " if p0 is not None else "p0 = 0 (the coarse direct solve failed); "
    p0 = p0 if p0 is None else as_vector(p0, N, "p0")
    horizons = Horizons(bvp, integrator, float(h), int(segments), newton_tol, newton_max_iter, backend)
    problem = horizons(1.0)
    if guess is None:
        p0 = np.zeros(N) if p0 is None else p0
        x0 = problem.unknowns(p0)
    else:
        W0, note = segment_states(problem, guess, p0)
        p0 = as_vector(W0[0, -N:], N, "the guess's p0")
        x0 = problem.unknowns(p0, W0)
        warm += f"{note}; "
    absolute, loose = residual_tolerances(tol, bvp.scale)

    solve = levenberg_marquardt(problem, x0, absolute, max_iter, max_perturbations)
    spent = {"iterations": solve.iterations, "evaluations": solve.evaluations, "perturbations": solve.perturbations}
    history, message, steps = list(solve.history), solve.status, 0

    def fall_back(sub, success, failure):
        """Count the fallback solve ``sub``; if it converged, it is the solve (message ``success``)."""
        nonlocal solve, message
        for key in spent:
            spent[key] += getattr(sub, key)
        if sub.converged:
            message = f"{success}; the direct solve had {message}"
            history.extend(sub.history)
            solve = sub
        else:
            message = f"{message}; {failure}"

    spread = _column_spread(solve.first_jacobian)
    if not solve.converged and spread > TOLERANCES.column_spread:
        d = column_norms(solve.first_jacobian)
        scaled = levenberg_marquardt(ColumnScaled(problem, d), d * x0, absolute, max_iter, max_perturbations)
        scaled.x = scaled.x / d
        why = f"the columns of the shooting Jacobian span a factor {spread:.2g}: a badly scaled problem"
        fall_back(
            scaled,
            f"converged with the unknowns scaled by those columns ({why})",
            f"with the unknowns scaled ({why}) {scaled.status}",
        )
    if not solve.converged and continuation:
        cont = continue_in_T(horizons, x0, absolute, loose, max_iter, max_perturbations, 3 * max_iter)
        steps = cont.steps
        fall_back(cont, cont.status, cont.status)

    def result(**outcome) -> ShootingResult:
        """The result with what every outcome reports: the budget spent and the settings."""
        return ShootingResult(
            bvp=bvp,
            iterations=spent["iterations"],
            evaluations=spent["evaluations"],
            method=integrator.name,
            h=float(h),
            segments=int(segments),
            perturbations=spent["perturbations"],
            continuation_steps=steps,
            seconds=time.perf_counter() - clock,
            history=history,
            **outcome,
        )

    if solve.r is None:  # the flow of the initial guess itself failed, nothing better was found
        return result(
            success=False,
            message=f"FAILED: {message}",
            p0=p0,
            trajectory=None,
            residual=float("inf"),
            boundary_residual=np.full(N, np.nan),
        )
    W = problem.initial_states(solve.x)
    trajectory, residual, boundary = assemble(problem, W, newton_tol, newton_max_iter, problem.run_of(solve.x))
    bound = absolute
    if trajectory is None:  # cannot happen for an iterate whose flow was computed; kept as a check
        success, message = False, f"{message}; {residual}"
        residual, boundary = inf_norm(solve.r), np.full(N, np.nan)
    else:
        # the trajectory is integrated anew (the reference loop): it may miss by the round-off of
        # the flow, which grows with the size of the state, not by more
        bound = max(absolute, TOLERANCES.integrated * max(1.0, float(np.abs(trajectory.z).max())))
        success = bool(solve.converged and residual <= bound)
        if solve.converged and not success:
            message = f"{message}; but the integrated trajectory misses by {residual:.2e}"
        if not success:
            message += _failure_notes(bvp, trajectory, residual, tol)
    return result(
        success=success,
        message=f"{'success' if success else 'FAILED'}: {warm}{message}",
        p0=W[0, -N:].copy(),
        trajectory=trajectory,
        residual=float(residual),
        boundary_residual=boundary,
        tolerance=float(bound),
    )


def _column_spread(J) -> float:
    """The ratio of the largest to the smallest nonzero column norm of ``J`` (1 without ``J``)."""
    if J is None or not J.size:
        return 1.0
    norms = np.linalg.norm(J, axis=0)
    seen = norms[norms > 1e-12 * norms.max()] if norms.max() > 0 else norms[:0]
    return float(seen.max() / seen.min()) if seen.size else 1.0


def _failure_notes(bvp, trajectory, residual, tol) -> str:
    """What a failed solve's message adds: a best residual at the round-off of the flow (``tol``
    too small for this problem), and fixed goals of continuous joints that the trajectory turned
    more than half a turn (taken modulo 2 pi: the residual jumps by 2 pi there)."""
    notes = ""
    if residual <= 1e3 * tol * bvp.scale and residual <= 1e-11 * bvp.scale:
        notes += (
            f"; the best residual {residual:.1e} is at the round-off of this problem's flow: tol = {tol:g} "
            f"is below what it resolves here (try tol = {10 ** np.ceil(np.log10(residual / bvp.scale)):.0e})"
        )
    system = bvp.system
    turned = []
    for joint in system.robot.joints:
        if joint.kind != "continuous" or joint.name in bvp.free:
            continue
        c, s = trajectory.q[:, joint.idx_q], trajectory.q[:, joint.idx_q + 1]
        angle = np.unwrap(np.arctan2(s, c))
        if np.abs(angle - angle[0]).max() > np.pi:
            turned.append(joint.name)
    if turned:
        notes += (
            f"; the goal fixes continuous joints {turned} modulo 2 pi (an angle on a circle has no turn count) "
            f"and the best trajectory turns them more than half a turn, where the residual jumps by 2 pi: if "
            f"their final angles do not matter, free them (free = {turned}, or 'all but the base')"
        )
    return notes
