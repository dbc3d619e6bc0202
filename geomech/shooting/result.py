"""The outcome of :func:`geomech.shooting.shoot`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..solution import Solution
from ..trajectory import Trajectory
from .problem import BoundaryValueProblem

__all__ = ["ShootingResult"]


@dataclass(eq=False)
class ShootingResult(Solution):
    """The outcome of :func:`shoot`; ``success = False`` comes with the best iterate found. A
    :class:`~geomech.solution.Solution` (``solver = "shooting"``; ``u`` at the nodes ``t_u = t``).

    Attributes
    ----------
    success, message
    p0 : (N,) costates ``(mu, p_y)`` at ``t = 0`` (``N = nv + k``).
    trajectory : Trajectory or None
        The discrete extremal ``z = (q, y, p_q, p_y)`` on the whole grid (multiple shooting:
        the segments joined); None if even the best iterate's flow could not be computed.
    t : (M+1,) times;  u : (M+1, m) optimal control ``u*(z_k)``;  costates : (M+1, N).
    cost : ``int_0^T C dt`` by the trapezoidal rule on the grid (nan without a trajectory).
    residual : inf-norm of the residual (boundary and, for ``segments > 1``, continuity).
    boundary_residual : (N,) ``(difference(q_goal, q(T)), y(T) - y_goal)`` of the trajectory.
    iterations : Levenberg-Marquardt iterations in all (accepted and rejected trial steps).
    evaluations : flows (with Jacobian) computed;  perturbations : perturbations applied;
    continuation_steps : solves of the continuation in T (0 if not needed).
    tolerance : the residual bound ``success`` was judged against, ``max(tol s, 1e-9 max(1,
        max |z|))`` (:mod:`geomech.shooting.tolerances`; nan without a trajectory).
    history : inf-norm of the residual after each accepted step.
    outputs : files written by :func:`geomech.problem.solve_problem` (name -> path or note).
    """

    bvp: BoundaryValueProblem
    success: bool
    message: str
    p0: np.ndarray
    trajectory: Trajectory | None
    residual: float
    boundary_residual: np.ndarray
    iterations: int
    evaluations: int
    method: str
    h: float
    segments: int
    perturbations: int = 0
    continuation_steps: int = 0
    seconds: float = 0.0
    tolerance: float = float("nan")
    history: list = field(default_factory=list, repr=False)
    outputs: dict = field(default_factory=dict, repr=False)

    solver = "shooting"

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t if self.trajectory is not None else np.zeros(0)

    @property
    def t_u(self) -> np.ndarray:
        return self.t

    @property
    def u(self) -> np.ndarray:
        """``(M+1, m)`` optimal control at the grid times."""
        if self.trajectory is None:
            return np.zeros((0, self.bvp.ocp.m))
        return self.trajectory.controls()

    @property
    def costates(self) -> np.ndarray:
        """``(M+1, N)`` costates ``(p_q, p_y)`` at the grid times."""
        if self.trajectory is None:
            return np.zeros((0, self.bvp.ocp.N))
        ocp = self.bvp.ocp
        return self.trajectory.z[:, ocp.nq + ocp.k :]

    @property
    def cost(self) -> float:
        return self.trajectory.cost() if self.trajectory is not None else float("nan")

    def control(self, t) -> np.ndarray:
        """``u*`` at times ``t`` (scalar -> ``(m,)``, array ``(K,)`` -> ``(K, m)``), linear
        interpolation between grid times."""
        u, grid = self.u, self.t
        tt = np.asarray(t, dtype=float)
        out = np.stack([np.interp(tt, grid, u[:, j]) for j in range(u.shape[1])], axis=-1)
        return out
