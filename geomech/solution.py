"""The outcome of a solver of the two-point problem: one type for the direct method and shooting."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Solution"]


@dataclass(eq=False)
class Solution:
    """A solution of a :class:`~geomech.shooting.BoundaryValueProblem` (``success = False`` comes
    with the best iterate found and a message that says why).

    Attributes
    ----------
    bvp, solver (``"direct"`` or ``"shooting"``), method (the discretization), h (the step)
    success, message
    trajectory : the discrete solution on the grid ``t`` ``(M+1,)`` (a
        :class:`~geomech.simulate.SimulatedTrajectory` of ``(q, y)`` for the direct method).
    u : ``(M, m)`` the inputs held over each step (physical units with actuators), at the step
        midpoints ``t_u`` ``(M,)``.
    cost : the discrete cost, ``h sum_j C(q_mid, y_mid, u_j)``.
    residual : inf-norm of ``(difference(q_goal, q(T)), y(T) - y_goal)`` of the trajectory.
    max_bound_violation : the largest amount by which the trajectory (nodes) and inputs break a
        bound of ``system.limits`` (0 inside them); active_bounds : the bounds the solution
        reaches (within 1e-6 relative), described.
    iterations, seconds : the solver's iterations and wall time (``build_seconds``: setting up
        the problem, included in ``seconds``).
    """

    bvp: object
    solver: str
    method: str
    h: float
    success: bool
    message: str
    trajectory: object
    u: np.ndarray
    cost: float
    residual: float
    max_bound_violation: float
    iterations: int
    seconds: float
    build_seconds: float = 0.0
    active_bounds: list = field(default_factory=list)
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t

    @property
    def t_u(self) -> np.ndarray:
        """``(M,)`` the step midpoints, where ``u`` is plotted and interpolated."""
        t = self.trajectory.t
        return 0.5 * (t[:-1] + t[1:])

    def control(self, t) -> np.ndarray:
        """The inputs at times ``t`` (scalar -> ``(m,)``, array ``(K,)`` -> ``(K, m)``): the input of
        the step that holds ``t``."""
        grid = self.trajectory.t
        tt = np.asarray(t, dtype=float)
        j = np.clip(np.searchsorted(grid, tt, side="right") - 1, 0, self.u.shape[0] - 1)
        return self.u[j]

    def __repr__(self):
        return (f"Solution({self.solver}, {self.method}, h={self.h:g}, success={self.success}, "
                f"cost={self.cost:.6g}, residual={self.residual:.2e}, "
                f"max_bound_violation={self.max_bound_violation:.2e}, iterations={self.iterations}, "
                f"seconds={self.seconds:.3f})")
