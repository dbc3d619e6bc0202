"""The tolerances of shooting, in one table that every use reads.

A shooting residual (``difference(q_goal, q(T))``, ``y(T) - y_goal``, and for multiple shooting
the continuity gaps) is compared with its tolerance relative to the problem's scale
``s = max(1, max |start|, max |goal|)`` (:attr:`BoundaryValueProblem.scale
<geomech.shooting.problem.BoundaryValueProblem.scale>`): the solve stops at ``|r| <= tol s``.
Round-off in the flow is relative to the size of the numbers it carries, so a goal 1e6 m away
is met to the same relative accuracy as one 1 m away; for a problem of size up to 1 (the test
maneuvers) ``s = 1`` and the tolerance is absolute, as it always was.

==================  ========  ===================================================================
name                value     what it bounds
==================  ========  ===================================================================
``shoot``           1e-11     default ``tol`` of :func:`geomech.shooting.shoot`: the solve stops
                              at ``|r|_inf <= tol s``
``primitives``      1e-10     default ``tol`` of a motion primitive's solves
                              (:mod:`geomech.primitives`)
``largest``         1e-3      the largest ``tol`` accepted: a residual of 0.1 % of the problem's
                              scale; a larger one is refused, not small against the problem
                              (``tol = 1`` would stop at once, wherever the solve starts)
``smallest``        2.2e-15   the smallest ``tol`` accepted, ten times the double-precision
                              round-off ``eps``: a smaller one is below what the residual can
                              resolve and is refused
``integrated``      1e-9      success: the trajectory of the solution (integrated anew, or the
                              compiled run the solver evaluated) misses the goal by at most
                              ``max(tol s, integrated max(1, max |z|))``: the round-off of the
                              flow, which grows with the size of the state
``continuation``    1e-9      the intermediate horizons of the continuation in ``T`` are solved
                              to ``max(tol, continuation) s`` (only the last, ``T`` itself, to
                              ``tol s``)
``stationary``      1e-10     Levenberg-Marquardt's stationary point of ``|r|^2`` that is no
                              root: ``|J^T r| <= stationary |J| |r|``
``negligible_step`` 1e-15     a rejected step with ``|dx| <= negligible_step (|x| + 1e-15)``
                              counts as a stall
``column_spread``   1e2       a problem is badly scaled where the columns of the shooting
                              Jacobian at the initial guess differ in norm by more than this
                              factor (a horizon far from 1 in the problem's units: the costates
                              scale as ``T^-3`` and ``T^-2``); its failed direct solve is
                              retried with the unknowns scaled by those norms
==================  ========  ===================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import positive_real
from ..errors import GeomechInputError

__all__ = ["TOLERANCES", "Tolerances", "check_tolerance", "residual_tolerances"]


@dataclass(frozen=True)
class Tolerances:
    """Shooting's tolerances (see the module docstring for what each bounds)."""

    shoot: float = 1e-11
    primitives: float = 1e-10
    largest: float = 1e-3
    smallest: float = 10 * float(np.finfo(float).eps)
    integrated: float = 1e-9
    continuation: float = 1e-9
    stationary: float = 1e-10
    negligible_step: float = 1e-15
    column_spread: float = 1e2


#: the one table of shooting's tolerances
TOLERANCES = Tolerances()


def check_tolerance(tol, name: str = "tol") -> float:
    """``tol`` as a float if it is a residual tolerance shooting can meet and that means something:
    finite, in ``[TOLERANCES.smallest, TOLERANCES.largest]`` (relative to the problem's scale);
    else a GeomechInputError naming ``name`` and the bound."""
    tol = positive_real(tol, name)
    if tol > TOLERANCES.largest:
        raise GeomechInputError(
            f"{name} = {tol:g} is not small against the problem's scale (the residual is measured relative to "
            f"max(1, |start|, |goal|)): a solve would stop at once, near wherever it starts; give {name} <= "
            f"{TOLERANCES.largest:g} (the goal met to 0.1 %)"
        )
    if tol < TOLERANCES.smallest:
        raise GeomechInputError(
            f"{name} = {tol:g} is below the round-off of the residual (double precision resolves "
            f"{np.finfo(float).eps:.1e} of the problem's scale, and the flow adds to it): no solve can meet it; "
            f"give {name} >= {TOLERANCES.smallest:.1e}"
        )
    return tol


def residual_tolerances(tol, scale) -> tuple[float, float]:
    """``(tol s, max(tol, TOLERANCES.continuation) s)``: the absolute residual tolerances of the
    solve and of the continuation's intermediate horizons for a problem of scale ``s``."""
    return tol * scale, max(tol, TOLERANCES.continuation) * scale
