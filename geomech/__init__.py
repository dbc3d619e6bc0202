"""geomech: optimal control of nonholonomic mechanical systems with geometric integrators.

The data flow: Pinocchio model -> :class:`NonholonomicSystem` (metric, constraints, basis of D,
Hamel equations) -> :class:`OptimalControlProblem` (Pontryagin Hamiltonian on T*D) ->
discretization maps -> integrators -> :class:`Trajectory` -> figures, replays, shooting.
"""

from . import constraints, integrators, models, primitives, tracking, viz
from .actuators import FrameForce, JointTorque
from .constraints import AckermannSteering, HolonomicConstraint, KnifeEdge, LinearConstraint, RollingWheel, SkidSteer
from .control import OptimalControlProblem
from .discretization import ChartMap, DiscretizationMap, ProjectedMap
from .errors import (
    BasisError,
    ConstraintError,
    CostError,
    GeomechInputError,
    GeomechWarning,
    ModelFileError,
    ModelTooLargeError,
    NewtonConvergenceError,
    SolverError,
    UnsupportedJointError,
)
from .integrate import integrate, integrate_batch
from .linearize import Linearization, linearize
from .model import RobotModel
from .shooting import BoundaryValueProblem, ShootingResult, shoot
from .simulate import SimulatedTrajectory, simulate
from .solution import Solution
from .solve import solve
from .system import NonholonomicSystem
from .tracking import MPC, lqr
from .trajectory import Trajectory

__version__ = "0.1.0"
