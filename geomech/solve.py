"""``solve(bvp, method, h, solver)``: the two-point problem by the direct method or by shooting.

Both solvers take the same :class:`~geomech.shooting.BoundaryValueProblem` and return a
:class:`~geomech.solution.Solution`; the start and the goal are checked against the system's
limits before any work.

- ``"direct"``: the transcription of :mod:`geomech.transcription` (the chart midpoint map; every
  bound of ``system.limits`` is a bound of the NLP).
- ``"shooting"``: :func:`geomech.shoot`. Input bounds enter the Pontryagin Hamiltonian as the
  saturated control, smoothed (:mod:`geomech.saturation`); the smoothing's ``eps`` goes to
  ``SMOOTHING`` and shooting starts from the costates of the bounded direct solution (the
  multipliers of its fixed start, which are the lifted midpoint's costates of the hard-bounded
  problem, docs/math.md section 13), so that Newton starts within ``O(eps)`` of the root; if that
  fails, from the same costates through the ladder ``SMOOTHING_LADDER``, each solve warm-started
  from the last. State bounds (joint speeds, steering angles) have no closed-form Pontryagin
  control: shooting refuses a system that has them. On a configuration manifold ``N = {g = 0}``
  (holonomic constraints) shooting starts from the direct solution's costates too, unless ``p0``
  is given: the transcription is the same discrete problem (its optimality conditions are the
  lifted midpoint's), so they are the root itself (the RC car's turn at h = 0.1: no iteration;
  from zero 58 iterations and a continuation in ``T``). Multiple shooting (``segments > 1``)
  starts its segment states from the direct solution too, wherever a direct warm start is taken
  (here and for input bounds): ``(q, y)`` at the segment starts from its trajectory, the costates
  carried from its ``p0`` by the flow (:mod:`geomech.shooting.seeding`); on the interpolation
  from start to goal with costates ``p0`` it did not converge (the RC car's turn in 4 segments:
  residual 2.0 after 60 iterations; seeded, 2 iterations).
- ``"auto"``: direct when the system has state bounds (one may be active), shooting otherwise;
  the message says which ran and why.
"""

from __future__ import annotations

import time

import numpy as np

from .checks import positive_real
from .control import OptimalControlProblem
from .errors import GeomechInputError
from .shooting import BoundaryValueProblem, shoot
from .transcription import _free_configuration, solve_direct

__all__ = ["solve", "SOLVERS", "SMOOTHING", "SMOOTHING_LADDER"]

SOLVERS = ("auto", "direct", "shooting")
#: the final eps of the smoothed saturation (relative to each input's half range): the inputs are
#: within eps / 2 of the clipped ones at the switches, O(eps^2) away from them
SMOOTHING = 1e-4
#: the eps tried in turn when shooting at SMOOTHING from the direct solution's costates fails
SMOOTHING_LADDER = (1.0, 0.3, 0.1, 0.03, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4)


def _check_ends(bvp):
    system = bvp.system
    nq = system.nq
    limits = system.limits
    limits.check_state(bvp.start[:nq], system.velocity(bvp.start[:nq], bvp.start[nq:]), "start")
    q_goal, v_goal = bvp.goal[:nq], system.velocity(bvp.goal[:nq], bvp.goal[nq:])
    limits.check_state(
        np.where(_free_configuration(bvp), 0.0, q_goal), np.where(bvp.free_velocities, 0.0, v_goal), "goal"
    )


def _state_bounds(system):
    return [b.describe() for b in system.limits.bounds if b.kind != "control"]


def solve(bvp, method="midpoint", h=0.05, solver="auto", *, backend="auto", guess=None, ipopt_options=None, **shooting):
    """Solve ``bvp`` (a :class:`~geomech.shooting.BoundaryValueProblem`) with step ``h``.

    ``method``: the discretization (``"midpoint"``, the chart midpoint map, for the direct
    method; any registered integrator for shooting). ``solver``: ``"auto"``, ``"direct"`` or
    ``"shooting"`` (see the module docstring). ``guess``: a trajectory or a solution to start the
    direct method from; for shooting, a solution (or a trajectory with costates) to start from
    (:func:`geomech.shoot`'s ``guess``), in place of the direct warm start. ``ipopt_options``: the direct method's IPOPT options. Other keyword
    arguments go to :func:`geomech.shoot` (``segments``, ``p0``, ``tol``, ``max_iter``, ...).
    ``backend``: ``"auto"``, ``"compiled"`` or ``"python"`` (:mod:`geomech.arguments`), for either
    solver. Returns a :class:`~geomech.solution.Solution` whose ``solver`` says which ran.
    """
    if not isinstance(bvp, BoundaryValueProblem):
        raise GeomechInputError(f"bvp must be a BoundaryValueProblem, got {type(bvp).__name__}")
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise GeomechInputError(f"solver must be one of {SOLVERS}, got {solver!r}")
    h = positive_real(h, "h", what=" (the step)")
    system = bvp.system
    _check_ends(bvp)
    states = _state_bounds(system)
    why = ""
    if solver == "auto":
        solver = "direct" if states else "shooting"
        why = (
            f"solver 'auto' ran the direct method: the state bounds {states} may be active; "
            if states
            else "solver 'auto' ran shooting (no state bounds); "
        )
    if solver == "direct":
        if shooting:
            raise GeomechInputError(f"{sorted(shooting)} are options of shooting, not of the direct method")
        if method not in ("midpoint", "chart-midpoint"):
            raise GeomechInputError(
                f"the direct method transcribes with the chart midpoint map (method='midpoint'); "
                f"method={method!r} is for solver='shooting'"
            )
        result = solve_direct(bvp, h, guess=guess, ipopt_options=ipopt_options, backend=backend)
    else:
        if states:
            raise GeomechInputError(
                f"shooting cannot hold the state bounds {states} (the Pontryagin control has no closed form on a "
                "boundary arc): use solver='direct' (or 'auto'), or remove them (limits={name: None})"
            )
        if ipopt_options is not None:
            raise GeomechInputError("ipopt_options are options of the direct method; shooting takes p0 and guess")
        result = _shoot(bvp, method, h, {**shooting, "backend": backend, "guess": guess})
    result.message = f"{why}{result.message}"
    return result


def _shoot(bvp, method, h, options):
    """Shooting, with the input bounds through the smoothed saturation (module docstring)."""
    system, ocp = bvp.system, bvp.ocp
    clock = time.perf_counter()
    seeded = options.get("segments", 1) != 1  # multiple shooting: the segment states from the warm start
    if not system.limits.of("control"):
        if not system.h or options.get("p0") is not None or options.get("guess") is not None:
            return shoot(bvp, method, h, **options)
        warm = solve_direct(bvp, h, backend=options["backend"])
        result = shoot(
            bvp,
            method,
            h,
            **{**options, "p0": warm.p0 if warm.success else None, "guess": warm if warm.success and seeded else None},
        )
        result.message += (
            f"; started from the {'states and ' if seeded else ''}costates of the direct solution"
            if warm.success
            else f"; started from p0 = 0 (the direct solve failed: {warm.message})"
        )
        result.seconds = time.perf_counter() - clock
        return result
    if options.get("p0") is None and options.get("guess") is None:
        warm = solve_direct(bvp, h, backend=options["backend"])
        seeded = seeded and warm.success
        options = {**options, "p0": warm.p0, "guess": warm if seeded else None}
        start = (
            f"the {'states and ' if seeded else ''}costates of the bounded direct solution"
            if warm.success
            else "the costates of a failed direct solve"
        )
    else:
        start = "the given p0" if options.get("guess") is None else "the given guess"
    weights = np.diag(ocp.weights)

    def at(eps, p0, guess):
        smoothed = OptimalControlProblem(system, weights=weights, bound_smoothing=eps)
        problem = BoundaryValueProblem(smoothed, bvp.start, bvp.goal, bvp.T, bvp.free)
        return shoot(problem, method, h, **{**options, "p0": p0, "guess": guess})

    result = at(SMOOTHING, options["p0"], options["guess"])
    route = f"eps = {SMOOTHING:g} from {start}"
    if not result.success:
        p0, guess, steps = options["p0"], options["guess"], 0
        for eps in SMOOTHING_LADDER:
            attempt = at(eps, p0, guess)
            steps += 1
            if attempt.success:
                p0, result = attempt.p0, attempt
                guess = attempt if guess is not None else None  # the last solution's segment states
        route = (
            f"the continuation eps = {SMOOTHING_LADDER[0]:g} ... {SMOOTHING_LADDER[-1]:g} ({steps} solves) from {start}"
        )
        if result.success and result.bvp.ocp.bound_smoothing != SMOOTHING:
            result.success = False
            result.message = (
                f"FAILED: the continuation stopped at eps = {result.bvp.ocp.bound_smoothing:g}; {result.message}"
            )
    result.message = f"{result.message}; inputs saturated, smoothed by {route}"
    result.seconds = time.perf_counter() - clock
    return result
