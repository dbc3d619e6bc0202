"""The tolerances of shooting, in one table that every use reads.

==================  ========  ===================================================================
name                value     what it bounds
==================  ========  ===================================================================
``shoot``           1e-11     default ``tol`` of :func:`geomech.shooting.shoot`: the inf-norm of
                              the residual (boundary and continuity) at which the solve stops
``primitives``      1e-10     default ``tol`` of a motion primitive's solves
                              (:mod:`geomech.primitives`)
``integrated``      1e-9      success: the trajectory of the solution (integrated anew, or the
                              compiled run the solver evaluated) misses the goal by at most
                              ``max(tol, integrated * max(1, max |z|))``: the round-off of the
                              flow, which grows with the size of the state
``continuation``    1e-9      the intermediate horizons of the continuation in ``T`` are solved
                              to ``max(tol, continuation)`` (only the last, ``T`` itself, to
                              ``tol``)
``stationary``      1e-10     Levenberg-Marquardt's stationary point of ``|r|^2`` that is no
                              root: ``|J^T r| <= stationary |J| |r|``
``negligible_step`` 1e-15     a rejected step with ``|dx| <= negligible_step (|x| + 1e-15)``
                              counts as a stall
==================  ========  ===================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TOLERANCES", "Tolerances"]


@dataclass(frozen=True)
class Tolerances:
    """Shooting's tolerances (see the module docstring for what each bounds)."""

    shoot: float = 1e-11
    primitives: float = 1e-10
    integrated: float = 1e-9
    continuation: float = 1e-9
    stationary: float = 1e-10
    negligible_step: float = 1e-15


#: the one table of shooting's tolerances
TOLERANCES = Tolerances()
