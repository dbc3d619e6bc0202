"""The outcome of a solver of the two-point problem: one type for the direct method and shooting.

:class:`Solution` is what :func:`geomech.solve` returns, whichever solver ran, and what
:func:`geomech.shoot` returns (:class:`~geomech.shooting.ShootingResult` is one). Every solution
has ``success``, ``message``, ``solver``, ``method``, ``h``, ``trajectory`` (on the grid ``t``),
``u`` (the inputs at the times ``t_u``), ``cost``, ``residual`` (the goal's miss), ``iterations``,
``seconds``, and, computed here from the trajectory and the inputs against ``system.limits``,
``max_bound_violation`` and ``active_bounds``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

__all__ = ["Solution", "TranscriptionSolution"]

#: relative distance to a bound within which the bound counts as active
ACTIVE_TOLERANCE = 1e-6


class Solution:
    """The common interface (see the module docstring). Subclasses provide the attributes;
    this class derives the bounds' diagnostics and the controls at any time."""

    solver = ""

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t if self.trajectory is not None else np.zeros(0)

    def control(self, t) -> np.ndarray:
        """The inputs at times ``t`` (scalar -> ``(m,)``, array ``(K,)`` -> ``(K, m)``): linear
        interpolation between the samples ``u`` at ``t_u`` (constant beyond them)."""
        u, grid = np.asarray(self.u), np.asarray(self.t_u)
        tt = np.asarray(t, dtype=float)
        return np.stack([np.interp(tt, grid, u[:, j]) for j in range(u.shape[1])], axis=-1)

    def _velocities(self) -> np.ndarray:
        system = self.bvp.system
        cache = system.__dict__.setdefault("_solution_cache", {})
        if "v" not in cache:
            cache["v"] = ca.Function("v", [system.robot.q, system.y], [system.distribution.rho @ system.y])
        traj = self.trajectory
        return np.array(cache["v"].map(traj.q.shape[0])(traj.q.T, traj.y.T)).T

    def _bounds(self):
        if "_bound_report" not in self.__dict__:
            limits = self.bvp.system.limits
            if self.trajectory is None or not limits:
                report = (0.0, [])
            else:
                q, v, u = self.trajectory.q, self._velocities(), np.asarray(self.u)
                report = (limits.violations(q, v, u)[1], limits.active(q, v, u, ACTIVE_TOLERANCE))
            self.__dict__["_bound_report"] = report
        return self.__dict__["_bound_report"]

    @property
    def max_bound_violation(self) -> float:
        """The largest amount by which the trajectory's nodes and the inputs break a bound of
        ``system.limits`` (0 inside them)."""
        return self._bounds()[0]

    @property
    def active_bounds(self) -> list:
        """Descriptions of the bounds the solution reaches (within ``ACTIVE_TOLERANCE`` relative)."""
        return self._bounds()[1]


@dataclass(eq=False)
class TranscriptionSolution(Solution):
    """A solution of the direct method (:mod:`geomech.transcription`).

    ``trajectory``: the forced midpoint run of the solved inputs, a
    :class:`~geomech.simulate.SimulatedTrajectory` of ``(q, y)``; ``u`` ``(M, m)``: the inputs held
    over each step, sampled at the step midpoints ``t_u``; ``cost``: ``h sum_j C(q_mid, y_mid, u_j)``;
    ``p0``: the initial costates ``(mu, p_y)(0)`` from IPOPT's multipliers (the lifted midpoint's:
    a warm start for shooting); ``build_seconds``: building the NLP, included in ``seconds``;
    ``outputs``: the files written by :func:`geomech.problem.solve_problem`.
    """

    bvp: object
    method: str
    h: float
    success: bool
    message: str
    trajectory: object
    u: np.ndarray
    cost: float
    residual: float
    iterations: int
    seconds: float
    p0: np.ndarray
    build_seconds: float = 0.0
    extra: dict = field(default_factory=dict, repr=False)
    outputs: dict = field(default_factory=dict, repr=False)

    solver = "direct"

    @property
    def t_u(self) -> np.ndarray:
        t = self.trajectory.t
        return 0.5 * (t[:-1] + t[1:])

    def control(self, t) -> np.ndarray:
        """The input held over the step that holds ``t`` (scalar -> ``(m,)``, ``(K,)`` -> ``(K, m)``)."""
        grid = self.trajectory.t
        j = np.clip(np.searchsorted(grid, np.asarray(t, dtype=float), side="right") - 1, 0, self.u.shape[0] - 1)
        return self.u[j]

    def __repr__(self):
        return (
            f"TranscriptionSolution({self.method}, h={self.h:g}, success={self.success}, cost={self.cost:.6g}, "
            f"residual={self.residual:.2e}, max_bound_violation={self.max_bound_violation:.2e}, "
            f"iterations={self.iterations}, seconds={self.seconds:.3f})"
        )
