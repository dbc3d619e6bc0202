"""A nonholonomic mechanical system: a Pinocchio model, its constraints, a basis of ``D`` and
the Hamel equations, with a numeric API that reads like the mathematics."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from .constraints import as_sx_matrix
from .distribution import Distribution, assemble_constraints
from .errors import ConstraintError, GeomechInputError
from .hamel import hamel_drift
from .model import RobotModel, as_vector

def input_matrix_expr(input_matrix, q, k) -> ca.SX:
    """``B(q)`` ``(k, m)`` from a callable ``q -> B(q)`` written with casadi operations."""
    B = as_sx_matrix(input_matrix(q), "input_matrix")
    if B.shape[0] != k:
        raise GeomechInputError(f"input_matrix must have k = {k} rows, got shape {B.shape}")
    return B


#: number of random configurations at which constraints and bases are checked on construction
N_SAMPLES = 8


class NonholonomicSystem:
    """``Q`` with metric ``M(q)``, constraints ``A(q) qdot = 0``, basis ``rho(q)`` of ``D``.

    Parameters
    ----------
    robot : RobotModel or pinocchio.Model
    constraints : list of Constraint
        Knife edges, rolling wheels, generic ``A(q)``. Dependent rows are dropped (and
        named in a :class:`~geomech.errors.GeomechWarning`) unless ``on_redundant="error"``.
    basis : callable or None
        ``q -> rho(q)`` written with casadi operations, ``(n, k)``; None builds one
        automatically (a local basis; a clear error where it degenerates).
    input_matrix : callable or None
        ``q -> B(q)``, ``(k, m)``; default ``I_k`` (the paper's convention).
    name, coordinate_names, velocity_names, trail_frame : optional labels; ``trail_frame`` is
        the frame whose path replays draw.

    Dimensions: ``n`` (``Q``), ``c`` (independent constraints), ``k = n - c`` (rank of ``D``),
    ``N = n + k`` (``D``), ``m`` (controls).
    """

    def __init__(self, robot, constraints, basis=None, *, input_matrix=None, name=None,
                 coordinate_names=None, velocity_names=None, trail_frame=None,
                 on_redundant="warn", basis_reference=None, seed=0):
        if isinstance(robot, pin.Model):
            robot = RobotModel(robot)
        if not isinstance(robot, RobotModel):
            raise GeomechInputError(f"robot must be a RobotModel or pinocchio.Model, got {type(robot).__name__}")
        self.robot = robot
        self.name = name or robot.model.name or "system"
        rng = np.random.default_rng(seed)
        samples = [robot.random_configuration(rng) for _ in range(N_SAMPLES)]
        self.constraint_names, A = assemble_constraints(robot, constraints, samples, on_redundant)
        self.distribution = Distribution(robot, A, basis, samples, basis_reference)
        self.n, self.c, self.k = robot.n, self.distribution.c, self.distribution.k
        self.N = self.n + self.k
        if trail_frame is not None:
            robot.frame_id(trail_frame)
        self.trail_frame = trail_frame
        self.coordinate_names = list(coordinate_names or robot.joint_names)
        self.velocity_names = list(velocity_names or [f"y{i + 1}" for i in range(self.k)])

        q, d = robot.q, self.distribution
        self.y = ca.SX.sym("y", self.k)
        self.F = hamel_drift(q, self.y, d.rho, d.Pi, d.G_D, robot.V)
        self.B = ca.SX.eye(self.k) if input_matrix is None else input_matrix_expr(input_matrix, q, self.k)
        self.m = self.B.shape[1]
        self.u = ca.SX.sym("u", self.m)
        self.energy_expr = 0.5 * ca.dot(self.y, d.G_D @ self.y) + robot.V
        self._hamel_fn = ca.Function("hamel", [q, self.y, self.u], [self.F + self.B @ self.u])
        self._energy_fn = ca.Function("energy", [q, self.y], [self.energy_expr])

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path, constraints, basis=None, gravity=True, **kwargs) -> "NonholonomicSystem":
        """Build from a URDF file (see :class:`NonholonomicSystem` for the other arguments)."""
        return cls(RobotModel.from_urdf(path, gravity=gravity), constraints, basis, **kwargs)

    # -- numeric API ------------------------------------------------------------------
    def _q(self, q):
        return as_vector(q, self.n, "q")

    def _y(self, y):
        return as_vector(y, self.k, "y")

    def mass_matrix(self, q) -> np.ndarray:
        """``(n, n)`` mass matrix ``M(q)``."""
        return self.robot.mass_matrix(q)

    def constraint_matrix(self, q) -> np.ndarray:
        """``(c, n)`` constraint matrix ``A(q)``."""
        return self.distribution.evaluate(self._q(q))[0]

    def basis(self, q) -> np.ndarray:
        """``(n, k)`` basis ``rho(q)`` of ``D_q``."""
        return self.distribution.evaluate(self._q(q))[1]

    def coefficient_map(self, q) -> np.ndarray:
        """``(k, n)`` coefficient map ``Pi(q)`` of the ``M``-orthogonal projector."""
        return self.distribution.evaluate(self._q(q))[2]

    def projector(self, q) -> np.ndarray:
        """``(n, n)`` ``M``-orthogonal projector ``P(q)`` onto ``D_q``."""
        return self.distribution.evaluate(self._q(q))[3]

    def constrained_metric(self, q) -> np.ndarray:
        """``(k, k)`` metric ``G_D = rho^T M rho`` on ``D`` in the basis."""
        return self.distribution.evaluate(self._q(q))[4]

    def hamel(self, q, y, u=None) -> np.ndarray:
        """``(k,)`` ``ydot = F(q, y) + B(q) u`` (``u = 0`` by default)."""
        u = np.zeros(self.m) if u is None else as_vector(u, self.m, "u")
        return np.array(self._hamel_fn(self._q(q), self._y(y), u)).ravel()

    def velocity(self, q, y) -> np.ndarray:
        """``(n,)`` ``qdot = rho(q) y``."""
        return self.basis(q) @ self._y(y)

    def energy(self, q, y) -> float:
        """Mechanical energy ``1/2 y^T G_D y + V(q)``."""
        return float(self._energy_fn(self._q(q), self._y(y)))

    def potential(self, q) -> float:
        """Gravity potential ``V(q)``."""
        return self.robot.potential(q)

    def adapted_velocity(self, q, qdot, tol: float = 1e-9) -> np.ndarray:
        """``(k,)`` ``y = Pi(q) qdot`` for ``qdot`` in ``D_q``; raises if ``A(q) qdot != 0``."""
        q = self._q(q)
        qdot = as_vector(qdot, self.n, "qdot")
        A, _, Pi, _, _ = self.distribution.evaluate(q)
        residual = np.abs(A @ qdot).max() if A.size else 0.0
        if residual > tol * max(1.0, np.abs(qdot).max()):
            raise ConstraintError(
                f"qdot = {qdot.tolist()} is not in D at q = {q.tolist()}: max |A(q) qdot| = "
                f"{residual:.3e}; give a velocity that satisfies the constraints "
                f"({', '.join(self.constraint_names)})")
        return Pi @ qdot

    def check_state(self, q, y):
        """Validate a point ``(q, y)`` of ``D``: shapes, finiteness, a non-degenerate basis."""
        q, y = self._q(q), self._y(y)
        self.distribution.evaluate(q)
        return q, y

    def __repr__(self):
        return (f"NonholonomicSystem({self.name!r}, n={self.n}, k={self.k}, "
                f"constraints={self.constraint_names})")
