"""A nonholonomic mechanical system: a Pinocchio model, its constraints, a basis of ``D`` and
the Hamel equations, with a numeric API that reads like the mathematics."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pinocchio as pin

from .actuators import actuation
from .checks import as_vector
from .constraints import Constraint, as_sx_matrix, call_user
from .distribution import Distribution, assemble_constraints
from .errors import ConstraintError, GeomechInputError, GeomechWarning, symbolic_memory
from .hamel import newton_euler_drift
from .limits import build_limits
from .manifold import CONFIGURATION_TOLERANCE, ConfigurationManifold, holonomic_rows
from .model import RobotModel, mass_range


def input_matrix_expr(input_matrix, q, k) -> ca.SX:
    """``B(q)`` ``(k, m)`` from a callable ``q -> B(q)`` written with casadi operations."""
    if not callable(input_matrix):
        raise GeomechInputError(
            f"input_matrix must be a callable q -> B(q) (a (k, m) casadi expression), got {input_matrix!r}"
        )
    B = as_sx_matrix(call_user(input_matrix, q, "input_matrix"), "input_matrix")
    if B.shape[0] != k or B.shape[1] < 1:
        raise GeomechInputError(f"input_matrix must have k = {k} rows and at least one column, got shape {B.shape}")
    return B


def inputs(robot, distribution, input_matrix, actuators, limits):
    """``(B (k, m), S (m, nv) or None, actuators, input names, Limits)`` of a system: from the
    actuators (physical units), from ``input_matrix``, or ``B = I_k`` (the paper's convention)."""
    q, k = robot.q, distribution.k
    if actuators is not None and input_matrix is not None:
        raise GeomechInputError(
            "give either actuators= (physical inputs: B = G_D^-1 rho^T S^T) or input_matrix= "
            "(B(q) in the basis), not both"
        )
    if actuators is not None:
        names, S, B = actuation(robot, distribution, actuators)
        actuators = tuple(actuators) if isinstance(actuators, (list, tuple)) else (actuators,)
    else:
        B = ca.SX.eye(k) if input_matrix is None else input_matrix_expr(input_matrix, q, k)
        S, actuators, names = None, (), [f"u{i + 1}" for i in range(B.shape[1])]
    spec = ("urdf" if actuators else None) if isinstance(limits, str) and limits == "default" else limits
    return B, S, actuators, names, build_limits(robot, actuators, spec, B.shape[1])


#: number of random configurations at which constraints and bases are checked on construction
N_SAMPLES = 8
#: a singular M is blamed on the scaling (not on a massless motion) when the heaviest body is more
#: than MASS_SPREAD times the lightest or heavier than MASS_LIMIT kg
MASS_SPREAD, MASS_LIMIT = 1e8, 1e12
#: a base whose velocity in every unit vector of D (Euclidean) is below this cannot move (URDF
#: numbers such as rpy = 1.5708 leave ~1e-6 where it is exactly 0)
MOBILITY_TOLERANCE = 1e-4
#: relative distance (kinetic metric) of a velocity to D below which it is projected onto D
VELOCITY_TOLERANCE = 1e-4


class NonholonomicSystem:
    """``Q`` with metric ``M(q)``, constraints ``A(q) v = 0``, basis ``rho(q)`` of ``D``.

    Parameters
    ----------
    robot : RobotModel or pinocchio.Model
    constraints : list of Constraint
        Knife edges, rolling wheels, skid steer, generic ``A(q)``; an empty list is a holonomic
        system (``D = TQ``). Dependent rows are dropped (and named in a
        :class:`~geomech.errors.GeomechWarning`) unless ``on_redundant="error"``.
    basis : callable or None
        ``q -> rho(q)``: given the ``(nq,)`` casadi symbol ``q``, an ``(nv, k)`` expression
        written with casadi operations; None builds one automatically (a local basis; a clear
        error where it degenerates).
    input_matrix : callable or None
        ``q -> B(q)``, ``(k, m)``; default ``I_k`` (the paper's convention). The system is its
        only owner: Hamel's equations and every optimal control problem of the system use it.
    actuators : list of :class:`~geomech.actuators.JointTorque` / :class:`~geomech.actuators.FrameForce`
        The physical inputs instead of ``input_matrix``: ``u`` in N and N m, entering as
        ``B = G_D^-1 rho^T S^T`` (:mod:`geomech.actuators`), the same motion whatever the basis.
    limits : ``"urdf"``, None or a mapping
        Bounds on the inputs, joint velocities and joint positions (:mod:`geomech.limits`):
        default the URDF's where the system has actuators, none otherwise; a mapping changes them
        per joint or actuator name (``{"steer": (-0.5, 0.5)}``); None: no bounds.
    name, coordinate_names, velocity_names, trail_frame : optional labels; ``trail_frame`` is
        the frame whose path replays draw.

    Holonomic constraints (:class:`~geomech.constraints.HolonomicConstraint`, a
    :class:`~geomech.constraints.RollingWheel` with ``ground_contact=True``,
    :class:`~geomech.constraints.AckermannSteering`) make the configuration manifold
    ``N = {g = 0}`` (:attr:`manifold`, a :class:`~geomech.manifold.ConfigurationManifold`): their
    differentials ``dg`` are the first rows of ``A`` (named in ``constraint_names``), so that ``D``
    lies in the tangent space of ``N``, and every rank check runs at configurations on ``N``.

    Dimensions: ``nq`` (a configuration ``q``, Pinocchio's), ``nv`` (a velocity ``v``), ``h``
    (independent holonomic rows), ``n = nv - h`` (the dimension of ``N``, of its chart
    coordinates; ``n == nv`` without holonomic rows), ``c`` (independent rows of ``A``, the ``h``
    differentials included), ``k = nv - c`` (rank of ``D``), ``N = n + k`` (the dimension of
    ``D``), ``m`` (controls). Every array named ``q`` has ``nq`` entries; ``qdot`` is Pinocchio's
    ``v`` and has ``nv``.
    """

    def __init__(
        self,
        robot,
        constraints,
        basis=None,
        *,
        input_matrix=None,
        actuators=None,
        limits="default",
        name=None,
        coordinate_names=None,
        velocity_names=None,
        trail_frame=None,
        on_redundant="warn",
        basis_reference=None,
        seed=0,
    ):
        if isinstance(robot, pin.Model):
            robot = RobotModel(robot)
        if not isinstance(robot, RobotModel):
            raise GeomechInputError(f"robot must be a RobotModel or pinocchio.Model, got {type(robot).__name__}")
        self.robot = robot
        self.space = robot.space
        self.name = name or robot.model.name or "system"
        rng = np.random.default_rng(seed)
        samples = [robot.random_configuration(rng) for _ in range(N_SAMPLES)]
        _check_mass_matrix(robot, samples)
        # holonomic rows g(q) = 0: the configuration manifold N; every later check runs on N
        listed = [constraints] if isinstance(constraints, Constraint) else constraints
        names = []
        if isinstance(listed, (list, tuple)) and all(isinstance(con, Constraint) for con in listed):
            names, g = holonomic_rows(robot, listed)
        self.manifold, leading = None, None
        if names:
            if on_redundant not in ("warn", "drop", "error"):
                raise ConstraintError(f"on_redundant must be 'warn', 'drop' or 'error', got {on_redundant!r}")
            self.manifold = ConfigurationManifold(robot, names, g, samples, on_redundant, basis_reference, rng)
            samples = self.manifold.samples
            leading = (self.manifold.names, self.manifold.dg)
            basis_reference = self.manifold.reference
        self.constraint_names, A = assemble_constraints(robot, constraints, samples, on_redundant, leading)
        self._base = _planar_base(robot)
        self._check_mobility(A, samples, constraints)
        self.distribution = Distribution(robot, A, basis, samples, basis_reference)
        self.nq, self.nv = robot.nq, robot.nv
        #: h holonomic rows; n = nv - h, the dimension of N (of the chart coordinates)
        self.h = 0 if self.manifold is None else self.manifold.h
        self.n, self.c, self.k = robot.nv - self.h, self.distribution.c, self.distribution.k
        self.N = self.n + self.k
        if trail_frame is not None:
            robot.frame_id(trail_frame)
        self.trail_frame = trail_frame
        self.coordinate_names = list(coordinate_names or _coordinate_names(robot))
        self.velocity_names = list(velocity_names or [f"y{i + 1}" for i in range(self.k)])

        q, d = robot.q, self.distribution
        self.y = ca.SX.sym("y", self.k)
        tangent = ca.SX.eye(self.nv) if self.space.vector_space else self.space.tangent_expr(q)
        self.F = newton_euler_drift(q, self.y, d.rho, tangent, d.G_D, robot.inverse_dynamics_expr)
        self.B, self.S, self.actuators, self.input_names, self.limits = inputs(
            robot, d, input_matrix, actuators, limits
        )
        self.m = self.B.shape[1]
        _check_input_matrix(self.B, q, samples)
        self.u = ca.SX.sym("u", self.m)
        self.energy_expr = 0.5 * ca.dot(self.y, d.G_D @ self.y) + robot.V
        with symbolic_memory("building the system's casadi Functions", self.nv):
            self._hamel_fn = ca.Function("hamel", [q, self.y, self.u], [self.F + self.B @ self.u])
            self._energy_fn = ca.Function("energy", [q, self.y], [self.energy_expr])
            # the work rate of the inputs, d/dt energy = y^T G_D B u (= v^T S^T u with actuators)
            self._power_fn = ca.Function("power", [q, self.y, self.u], [ca.dot(d.G_D @ self.y, self.B @ self.u)])

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_urdf(
        cls, path, constraints, basis=None, *, root_joint=None, package_dirs=None, lock=None, gravity=True, **kwargs
    ) -> "NonholonomicSystem":
        """Build from a URDF file: ``root_joint`` (None, ``"planar"``, ``"free-flyer"`` or a
        Pinocchio joint model), ``package_dirs`` and ``lock`` as in
        :meth:`RobotModel.from_urdf` (no mesh file is needed); the other arguments as for
        :class:`NonholonomicSystem`."""
        robot = RobotModel.from_urdf(path, gravity=gravity, root_joint=root_joint, package_dirs=package_dirs, lock=lock)
        return cls(robot, constraints, basis, **kwargs)

    def _check_mobility(self, A, samples, constraints):
        """With a planar base, a D that cannot move the base at all is almost surely a modelling
        error (four fixed wheels that all roll and do not slip, a car with two independent
        steering hinges): say so. Read from ``ker A(q)`` at the samples, before any basis is
        built (an automatic basis of such a D degenerates, and its BasisError would hide why)."""
        if self._base is None or A.shape[0] >= self.robot.nv:
            return
        base = slice(self._base[1], self._base[1] + 3)
        fn = ca.Function("A", [self.robot.q], [A])
        kernels = [_kernel(np.array(fn(q))) for q in samples]
        if max(float(np.abs(N[base]).max(initial=0.0)) for N in kernels) <= MOBILITY_TOLERANCE:
            raise ConstraintError(
                f"the constraints {self.constraint_names} leave the planar base of '{self.name}' unable to "
                "move (D holds only joint motions): for fixed wheels that skid when turning use "
                "gm.SkidSteer(base_frame, wheel_frames); for a car with two steering hinges couple them with "
                "gm.AckermannSteering(left_hinge, right_hinge), or model it as its bicycle equivalent (README, "
                "'Your robot from its URDF')"
            )
        wheels = [
            c
            for c in (constraints if isinstance(constraints, (list, tuple)) else [constraints])
            if type(c).__name__ == "RollingWheel"
        ]
        base_rank = max(_rank(N[base], MOBILITY_TOLERANCE) for N in kernels)
        if len(wheels) >= 3 and self.robot.nv - A.shape[0] == 1 and base_rank == 1:
            warnings.warn(
                f"{len(wheels)} rolling wheels that may not slip sideways leave the base of '{self.name}' only "
                "straight-line motion (its yaw rate is fixed by the rest): if the robot turns by skidding, "
                "model it with gm.SkidSteer(base_frame, wheel_frames)",
                GeomechWarning,
                stacklevel=3,
            )

    # -- the configuration manifold N = {g = 0} -------------------------------------------------
    @property
    def chart(self):
        """The chart of ``N`` (a :class:`~geomech.manifold.ManifoldChart`, built on first use):
        ``psi_c(u)`` ``(n,) -> (nq,)`` centred at any ``c`` on ``N``, its tangent and costate maps."""
        if self.__dict__.get("_manifold_chart") is None:
            from .manifold import ManifoldChart

            self.__dict__["_manifold_chart"] = ManifoldChart(self)
        return self.__dict__["_manifold_chart"]

    @property
    def map_chart(self):
        """The chart of ``N`` with ``MAP_ITERATIONS`` Newton iterations, for the end points of the
        discretization maps (:func:`geomech.discretization._retract`): a map is used through the
        coordinates of its end points in the chart at its base point, which that chart gives exactly
        whatever the iterations, so that fewer make the same kind of map (one global, symmetric map
        of ``N``), cheaper to differentiate."""
        if self.__dict__.get("_map_chart") is None:
            from .manifold import MAP_ITERATIONS, ManifoldChart

            self.__dict__["_map_chart"] = ManifoldChart(self, MAP_ITERATIONS)
        return self.__dict__["_map_chart"]

    def configuration_residual(self, q) -> np.ndarray:
        """``g(q)`` ``(h,)``: the holonomic rows at ``q`` (empty without holonomic constraints)."""
        q = self._q(q)
        return np.zeros(0) if self.manifold is None else self.manifold.residual(q)

    def project_configuration(self, q, tol: float = CONFIGURATION_TOLERANCE) -> np.ndarray:
        """``q`` ``(nq,)`` projected onto ``N = {g = 0}`` (Gauss-Newton with minimum-norm steps in
        velocity coordinates). Farther than ``tol`` (m, rad) it is refused, naming the distance;
        a projection farther than ``1e-9`` is reported as a GeomechWarning. Without holonomic
        constraints ``q`` itself."""
        q = self._q(q)
        return q if self.manifold is None else self.manifold.project(q, tol=tol)[0]

    # -- the configuration space ----------------------------------------------------------
    def neutral(self) -> np.ndarray:
        """Pinocchio's neutral configuration ``(nq,)``."""
        return self.space.neutral()

    def integrate(self, q, v) -> np.ndarray:
        """``q (+) v`` ``(nq,)``: Pinocchio's ``integrate`` (``q`` ``(nq,)``, ``v`` ``(nv,)``)."""
        return self.space.integrate(self._q(q), as_vector(v, self.nv, "v"))

    def difference(self, q0, q1) -> np.ndarray:
        """``log(q0^-1 q1)`` ``(nv,)``: Pinocchio's ``difference``, the ``v`` with ``q0 (+) v = q1``."""
        return self.space.difference(self._q(q0, "q0"), self._q(q1, "q1"))

    def random_configuration(self, seed=None) -> np.ndarray:
        """A random configuration ``(nq,)`` (``seed``: an int or a numpy Generator)."""
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        return self.robot.random_configuration(rng)

    def configuration(self, values) -> np.ndarray:
        """Pinocchio's ``q`` ``(nq,)`` from either ``nq`` values (checked: unit complex numbers
        and quaternions normalised) or, when ``nq != nv``, ``nv`` coordinates with angles: a
        value for each prismatic / revolute joint, the angle of a continuous joint, ``(x, y,
        th)`` of a planar joint, a rotation vector for a spherical joint, position and rotation
        vector for a free-flyer."""
        values = as_vector(values, None, "configuration values")
        if values.size == self.nv and self.nv != self.nq:
            return self.space.from_coordinates(values)
        return self._q(values)

    @property
    def has_planar_base(self) -> bool:
        """Whether the model's root moves in the plane: a planar root joint, or prismatic x,
        prismatic y and revolute z joints in a chain (the sleigh's ``q = (x, y, theta)``)."""
        return self._base is not None

    @property
    def base_kind(self) -> str | None:
        """How the planar base is written: ``"planar"`` (a planar root joint, SE(2): its velocity
        ``(vx, vy, omega)`` is in the base's own frame), ``"xy_theta"`` (prismatic x, prismatic y
        and revolute z joints: ``(xdot, ydot, thetadot)`` in the world frame) or None (no planar
        base). Ask this, not ``nq == nv``: a model with one continuous rotor beside an x, y, theta
        chain has ``nq != nv`` and still a world-frame base velocity."""
        return None if self._base is None else self._base[0]

    @property
    def base_velocity_in_world(self) -> bool:
        """Whether the base's velocity coordinates are world-frame rates (``"xy_theta"``); raises
        if there is no planar base."""
        return self._require_base()[0] == "xy_theta"

    @property
    def base_joints(self) -> tuple:
        """Names of the joints that make the planar base (the planar root, or the x, y, theta
        joints); raises if there is none."""
        kind, _, _ = self._require_base()
        joints = self.robot.joints[:1] if kind == "planar" else self.robot.joints[:3]
        return tuple(j.name for j in joints)

    def pose(self, q) -> np.ndarray:
        """``(x, y, yaw)`` of the planar base at ``q`` ``(nq,)``."""
        kind, _, iq = self._require_base()
        q = self._q(q)
        if kind == "planar":
            return np.array([q[iq], q[iq + 1], np.arctan2(q[iq + 3], q[iq + 2])])
        return np.array([q[iq], q[iq + 1], q[iq + 2]])

    def configuration_at_pose(self, x, y, yaw, rest=None) -> np.ndarray:
        """``q`` ``(nq,)`` with the planar base at ``(x, y, yaw)`` and the other joints as in
        ``rest`` (``(nq,)``; default neutral)."""
        kind, _, iq = self._require_base()
        q = self.neutral() if rest is None else self._q(rest, "rest").copy()
        x, y, yaw = (float(v) for v in (x, y, yaw))
        q[iq : iq + (4 if kind == "planar" else 3)] = (
            [x, y, np.cos(yaw), np.sin(yaw)] if kind == "planar" else [x, y, yaw]
        )
        return q

    def velocity_from_base(self, q, vx, vy=0.0, omega=0.0) -> np.ndarray:
        """``qdot`` ``(nv,)`` in ``D_q`` that moves the planar base with the twist ``(vx, vy, omega)``:
        the forward and leftward speed of the base frame (m/s, along its own x and y axes) and the
        yaw rate (rad/s), whatever the base's coordinates (:attr:`base_kind`). The other velocities
        (wheel and steering rates) are solved from the constraints ``A(q) qdot = 0`` by least
        squares; joints the constraints leave free get the least-norm rates (0 for an arm). A
        result within ``VELOCITY_TOLERANCE`` of ``D`` (URDF numbers such as ``rpy = 1.5708``
        leave ~1e-6) is projected onto it; farther, the twist is not a motion of ``D`` (a
        differential drive cannot move sideways: ``vy = 0``) and a ConstraintError names the rows
        it breaks. ``adapted_velocity(q, qdot)`` gives ``y``; ``ocp.state(q, qdot=...)`` a state."""
        kind, iv, iq = self._require_base()
        q = self._q(q)
        twist = as_vector([vx, vy, omega], 3, "the base twist (vx, vy, omega)")
        rates = twist.copy()
        if kind == "xy_theta":  # world-frame rates of x and y
            c, s = np.cos(q[iq + 2]), np.sin(q[iq + 2])
            rates[:2] = [c * twist[0] - s * twist[1], s * twist[0] + c * twist[1]]
        A, _, _, P, _ = self.distribution.evaluate(q)
        base = np.arange(iv, iv + 3)
        rest = np.setdiff1d(np.arange(self.nv), base)
        qdot = np.zeros(self.nv)
        qdot[base] = rates
        if A.size and rest.size:
            qdot[rest] = np.linalg.lstsq(A[:, rest], -A[:, base] @ qdot[base], rcond=None)[0]
        M = self.robot.mass_matrix(q)
        off = qdot - P @ qdot
        size, distance = (float(np.sqrt(max(x @ M @ x, 0.0))) for x in (qdot, off))
        if distance > VELOCITY_TOLERANCE * max(size, 1e-300) and distance > 1e-14:
            broken = A @ qdot
            worst = [self.constraint_names[i] for i in np.argsort(-np.abs(broken))[:3] if abs(broken[i]) > 1e-12]
            raise ConstraintError(
                f"the base twist (vx, vy, omega) = {tuple(float(t) for t in twist)} is not a motion of D at q = "
                f"{np.round(q, 6).tolist()}: no wheel or joint rates satisfy the constraints {worst} with it "
                f"(relative distance to D {distance / max(size, 1e-300):.2e}); a base on fixed wheels cannot "
                "move sideways (vy = 0)"
            )
        return P @ qdot

    def _require_base(self):
        if self._base is None:
            raise GeomechInputError(
                f"'{self.name}' has no planar base (a planar root joint, or x, y, theta joints): "
                "build it with root_joint='planar'"
            )
        return self._base

    # -- numeric API ------------------------------------------------------------------
    def _q(self, q, name="q"):
        return self.space.check(q, name)

    def _y(self, y):
        return as_vector(y, self.k, "y")

    def mass_matrix(self, q) -> np.ndarray:
        """``(nv, nv)`` mass matrix ``M(q)``."""
        return self.robot.mass_matrix(q)

    def constraint_matrix(self, q) -> np.ndarray:
        """``(c, nv)`` constraint matrix ``A(q)``."""
        return self.distribution.evaluate(self._q(q))[0]

    def basis(self, q) -> np.ndarray:
        """``(nv, k)`` basis ``rho(q)`` of ``D_q``."""
        return self.distribution.evaluate(self._q(q))[1]

    def coefficient_map(self, q) -> np.ndarray:
        """``(k, nv)`` coefficient map ``Pi(q)`` of the ``M``-orthogonal projector."""
        return self.distribution.evaluate(self._q(q))[2]

    def projector(self, q) -> np.ndarray:
        """``(nv, nv)`` ``M``-orthogonal projector ``P(q)`` onto ``D_q``."""
        return self.distribution.evaluate(self._q(q))[3]

    def constrained_metric(self, q) -> np.ndarray:
        """``(k, k)`` metric ``G_D = rho^T M rho`` on ``D`` in the basis."""
        return self.distribution.evaluate(self._q(q))[4]

    def hamel(self, q, y, u=None) -> np.ndarray:
        """``(k,)`` ``ydot = F(q, y) + B(q) u`` (``u = 0`` by default)."""
        u = np.zeros(self.m) if u is None else as_vector(u, self.m, "u")
        return np.array(self._hamel_fn(self._q(q), self._y(y), u)).ravel()

    def velocity(self, q, y) -> np.ndarray:
        """``(nv,)`` ``v = rho(q) y``."""
        return self.basis(q) @ self._y(y)

    def energy(self, q, y) -> float:
        """Mechanical energy ``1/2 y^T G_D y + V(q)``."""
        return float(self._energy_fn(self._q(q), self._y(y)))

    def power(self, q, y, u) -> float:
        """The power of the inputs ``u`` ``(m,)`` at ``(q, y)``: ``y^T G_D B u`` (W with actuators:
        ``v^T S^T u``); free of the drift, ``d/dt energy = power``."""
        return float(self._power_fn(self._q(q), self._y(y), as_vector(u, self.m, "u")))

    def input_matrix(self, q) -> np.ndarray:
        """``(k, m)`` ``B(q)``: how the inputs enter ``ydot``."""
        if getattr(self, "_B_fn", None) is None:
            self._B_fn = ca.Function("B", [self.robot.q], [self.B])
        return np.array(self._B_fn(self._q(q)))

    def potential(self, q) -> float:
        """Gravity potential ``V(q)``."""
        return self.robot.potential(q)

    def project_velocity(self, q, qdot) -> np.ndarray:
        """``P(q) qdot`` ``(nv,)``: the ``M``-orthogonal projection of a velocity onto ``D_q``."""
        return self.projector(q) @ as_vector(qdot, self.nv, "qdot")

    def adapted_velocity(self, q, qdot, tol: float = VELOCITY_TOLERANCE) -> np.ndarray:
        """``(k,)`` ``y = Pi(q) qdot`` for a velocity ``qdot`` ``(nv,)`` in ``D_q``, or within
        ``tol`` of it: relative to ``|qdot|``, ``|qdot - P qdot|_M / |qdot|_M <= tol`` (then
        ``y = Pi qdot`` is the adapted velocity of the projection ``P qdot``; URDF numbers such
        as ``rpy = 1.57`` put hand-made velocities ``1e-6`` off ``D``). Farther away it raises,
        saying how far and how to project (:meth:`project_velocity`)."""
        q = self._q(q)
        qdot = as_vector(qdot, self.nv, "qdot")
        A, _, Pi, P, _ = self.distribution.evaluate(q)
        M = self.robot.mass_matrix(q)
        off = qdot - P @ qdot
        size = float(np.sqrt(max(qdot @ M @ qdot, 0.0)))
        distance = float(np.sqrt(max(off @ M @ off, 0.0)))
        if distance > tol * max(size, 1e-300) and distance > 1e-14:
            residual = np.abs(A @ qdot).max() if A.size else 0.0
            raise ConstraintError(
                f"qdot = {qdot.tolist()} is not in D at q = {q.tolist()}: its distance to D is "
                f"{distance:.3e} ({distance / max(size, 1e-300):.2e} of |qdot|, in the kinetic metric; "
                f"max |A(q) qdot| = {residual:.3e}), above the tolerance {tol:g}; give a velocity that "
                f"satisfies the constraints ({', '.join(self.constraint_names)}), or project it with "
                "system.project_velocity(q, qdot)"
            )
        if distance > 1e-9 * size:
            warnings.warn(
                f"qdot is {distance / max(size, 1e-300):.2e} (relative) off D; using its projection P(q) qdot",
                GeomechWarning,
                stacklevel=3,
            )
        return Pi @ qdot

    def check_state(self, q, y):
        """Validate a point ``(q, y)`` of ``D``: shapes, finiteness, entries at most
        ``control.MAX_STATE_MAGNITUDE`` in magnitude (as every state of an optimal control
        problem), normalised unit complex numbers / quaternions, a non-degenerate basis."""
        from .control import _bounded  # the owner of the magnitude rule (control imports this module)

        q, y = _bounded(self._q(q), "q"), _bounded(self._y(y), "y")
        self.distribution.evaluate(q)
        return q, y

    def __repr__(self):
        return (
            f"NonholonomicSystem({self.name!r}, nq={self.nq}, nv={self.nv}, k={self.k}, "
            f"constraints={self.constraint_names})"
        )


def _coordinate_names(robot):
    """One name per entry of ``q`` ``(nq,)``: the joint's name, with a suffix for multi-entry joints."""
    suffixes = {
        "continuous": ("cos", "sin"),
        "planar": ("x", "y", "cos", "sin"),
        "spherical": ("qx", "qy", "qz", "qw"),
        "free_flyer": ("x", "y", "z", "qx", "qy", "qz", "qw"),
    }
    names = []
    for j in robot.joints:
        names += [j.name] if j.nq == 1 else [f"{j.name}.{s}" for s in suffixes[j.kind]]
    return names


def _planar_base(robot):
    """``(kind, idx_v, idx_q)`` of a planar base, or None: a planar joint on the world with an
    upright placement, or prismatic x, y and revolute z joints in a chain from the world with
    identity placements."""
    joints, model = robot.joints, robot.model
    if not joints:
        return None
    upright = lambda i: np.allclose(np.asarray(model.jointPlacements[i].rotation), np.eye(3))  # noqa: E731
    j0 = joints[0]
    if j0.kind == "planar" and model.parents[1] == 0 and upright(1):
        return ("planar", j0.idx_v, j0.idx_q)
    if len(joints) >= 3 and [j.kind for j in joints[:3]] == ["prismatic", "prismatic", "revolute"]:
        axes_ok = all(np.allclose(j.axis, e) for j, e in zip(joints[:3], np.eye(3)[[0, 1, 2]]))
        chain = [model.parents[i] for i in (1, 2, 3)] == [0, 1, 2]
        fixed = all(upright(i) and np.allclose(model.jointPlacements[i].translation, 0) for i in (1, 2, 3))
        if axes_ok and chain and fixed:
            return ("xy_theta", j0.idx_v, j0.idx_q)
    return None


def _rank(block, tol=1e-9) -> int:
    s = np.linalg.svd(block, compute_uv=False) if block.size else np.zeros(0)
    return int(np.sum(s > tol * max(1.0, s[0]))) if s.size else 0


def _kernel(A) -> np.ndarray:
    """An orthonormal basis ``(nv, nv - rank A)`` of ``ker A`` (numbers)."""
    if A.shape[0] == 0:
        return np.eye(A.shape[1])
    return np.linalg.svd(A)[2][_rank(A) :].T


def _check_mass_matrix(robot, samples):
    """``M(q)`` finite and positive definite at the sampled configurations, else say why: a joint
    whose motion carries no inertia (named), or inertias out of range / badly scaled (the
    heaviest and lightest bodies named), which make ``M`` numerically singular."""
    model = robot.model
    masses = [float(model.inertias[i].mass) for i in range(1, model.njoints) if model.inertias[i].mass > 0]
    spread = max(masses) / min(masses) if masses else 1.0
    for q in samples:
        M = robot.mass_matrix(q)
        if not np.all(np.isfinite(M)):
            raise GeomechInputError(
                f"the mass matrix of '{model.name}' is not finite at q = {np.round(q, 6).tolist()}: its inertias "
                f"are out of the floating-point range ({mass_range(model)}); give masses and inertias in SI units"
            )
        eig, vec = np.linalg.eigh(0.5 * (M + M.T))
        if eig[0] <= 1e-12 * max(1.0, eig[-1]):
            worst = int(np.argmax(np.abs(vec[:, 0])))
            joint = next(j for j in robot.joints if j.idx_v <= worst < j.idx_v + j.nv)
            if eig[0] > 0 and (spread > MASS_SPREAD or max(masses, default=0.0) > MASS_LIMIT):
                raise GeomechInputError(
                    f"the mass matrix of '{model.name}' is numerically singular: its eigenvalues range from "
                    f"{eig[0]:.3e} to {eig[-1]:.3e} (condition {eig[-1] / eig[0]:.1e}) because the inertias are out "
                    f"of range or badly scaled ({mass_range(model)}); give masses and inertias in SI units (at "
                    f"most {MASS_LIMIT:.0e} kg, within a factor {MASS_SPREAD:.0e} of each other)"
                )
            raise GeomechInputError(
                f"the mass matrix of '{model.name}' is not positive definite (smallest eigenvalue "
                f"{eig[0]:.3e}): a motion of joint '{joint.name}' carries no inertia; give the links it moves "
                "positive masses and inertias in the URDF (a link with a missing or invalid <inertial> is "
                "massless)"
            )


def _check_input_matrix(B, q, samples):
    fn = ca.Function("B", [q], [B])
    for qs in samples:
        values = np.array(fn(qs))
        if not np.all(np.isfinite(values)):
            raise GeomechInputError(
                f"input_matrix has non-finite entries at q = {np.round(qs, 6).tolist()}: {values.tolist()}"
            )
