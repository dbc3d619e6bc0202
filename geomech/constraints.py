"""Nonholonomic constraints as rows of ``A(q)``, built from a model's frames.

A constraint is linear in the velocity: ``A(q) qdot = 0`` with ``A`` a ``(c, n)`` matrix whose
rows are one-forms on ``Q``. Each constraint type below turns a description (a frame, an axis,
a wheel radius, or a user's casadi expression) into named rows, written in the symbol
``robot.q`` of a :class:`~geomech.model.RobotModel`.
"""

from __future__ import annotations

import abc
import warnings

import casadi as ca
import numpy as np

from .checks import as_vector, casadi_message, positive_real
from .errors import ConstraintError, GeomechInputError, GeomechWarning
from .model import RobotModel, skew

_NAMED_AXES = {
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "-z": (0.0, 0.0, -1.0),
}


def _positive_number(value, name):
    return positive_real(value, name, ConstraintError)


def _unit(axis, name):
    if isinstance(axis, str):
        if axis not in _NAMED_AXES:
            raise ConstraintError(f"{name} must be one of {sorted(_NAMED_AXES)} or a 3-vector, got {axis!r}")
        axis = _NAMED_AXES[axis]
    if isinstance(axis, (list, tuple, np.ndarray)):
        try:
            a = as_vector(axis, None, name)
        except GeomechInputError as exc:
            raise ConstraintError(f"{exc}; give one of {sorted(_NAMED_AXES)} or three numbers") from None
    else:
        raise ConstraintError(f"{name} must be one of {sorted(_NAMED_AXES)} or a 3-vector of numbers, got {axis!r}")
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-12:
        raise ConstraintError(f"{name} must be a non-zero finite 3-vector, got {axis!r}")
    return a / np.linalg.norm(a)


class Constraint(abc.ABC):
    """Base class: ``rows(robot)`` returns ``(names, A_rows)`` with ``A_rows`` an SX ``(r, n)``
    (velocity rows); ``holonomic(robot)`` returns ``(names, g)`` with ``g`` an SX ``(h,)`` in
    ``robot.q`` (configuration rows ``g(q) = 0``; none by default)."""

    @abc.abstractmethod
    def rows(self, robot: RobotModel):
        """Implemented by every subclass."""

    def holonomic(self, robot: RobotModel):
        """``(names, g)``: the holonomic rows ``g(q) = 0`` of this constraint, ``(h,)`` SX."""
        return [], ca.SX.zeros(0, 1)


class KnifeEdge(Constraint):
    """A knife edge: the velocity of frame ``frame``'s origin along ``axis`` (in that frame) vanishes.

    Row: ``a^T J_lin^LOCAL(q)`` with ``a`` the unit axis, ``(1, n)``. For the Chaplygin sleigh with
    the blade frame's x axis forward, ``axis="-y"`` gives the paper's row
    ``(sin th, -cos th, 0)``.
    """

    def __init__(self, frame: str, axis="y", name: str | None = None):
        if not isinstance(frame, str):
            raise ConstraintError(f"KnifeEdge frame must be a frame name (a string), got {frame!r}")
        self.frame = frame
        self.axis = _unit(axis, "KnifeEdge axis")
        self.name = name or f"knife_edge[{frame}]"

    def rows(self, robot):
        J = robot.frame_jacobian_expr(self.frame, "local")
        return [self.name], ca.DM(self.axis).T @ J[:3, :]


class RollingWheel(Constraint):
    """A wheel rolling without slipping on a plane, in the wheel's own frame.

    ``frame`` is the wheel centre (usually the wheel link), ``axle`` the wheel's axis in that
    frame, ``normal`` the ground's unit normal in the world, ``radius`` the wheel radius. With
    ``a`` the axle in the world, the contact point is ``c = o - r e``, ``e = unit(n - (n.a) a)``,
    and the material point of the wheel at ``c`` has velocity ``v_c = v_o + w x (c - o)``. The two
    rows (``(2, nv)``) are its components along the wheel's forward direction ``unit(a x n)`` and
    its sideways direction ``unit(a - (a.n) n)`` (the axle on the ground): so two wheels on one
    axle repeat exactly one row, the sideways one, at every configuration. (The normal
    component is the derivative of the holonomic contact-height constraint, not a nonholonomic
    one.)

    ``axle=None`` takes the axis of the revolute / continuous joint that moves ``frame``
    (expressed in ``frame``); a given ``axle`` that disagrees with it gets a
    :class:`GeomechWarning`. ``radius=None`` takes the radius of the link's collision cylinder
    in the URDF (an error naming the link when it has none). ``rows="both"`` (default) or
    ``"forward"`` (rolling only, no sideways row: the wheels of a skid-steer base, see
    :class:`SkidSteer`).

    ``ground_contact=True`` adds the holonomic row that the wheel touches the ground plane
    ``n . x = ground_height``: the height of the same contact point ``c``,
    ``g(q) = n . o - r sqrt(1 - (n . a)^2) - ground_height`` (``n . e = sqrt(1 - (n . a)^2)``).
    Its derivative along any motion is the normal component of the velocity of the wheel's
    material point at ``c``: the rolling rows and this row are the three components of that
    velocity. A wheel that can tilt (a bicycle, a disk on a free-flyer root) needs it; a wheel
    whose height the joints already fix (a planar base) must not have it (its row would vanish).
    """

    def __init__(
        self,
        frame: str,
        radius=None,
        axle=None,
        normal=(0.0, 0.0, 1.0),
        name: str | None = None,
        rows: str = "both",
        ground_contact: bool = False,
        ground_height: float = 0.0,
    ):
        if not isinstance(frame, str):
            raise ConstraintError(f"RollingWheel frame must be a frame name (a string), got {frame!r}")
        self.frame = frame
        self.radius = None if radius is None else _positive_number(radius, "RollingWheel radius")
        self.axle = None if axle is None else _unit(axle, "RollingWheel axle")
        self.normal = _unit(normal, "RollingWheel normal")
        if not isinstance(rows, str) or rows not in ("both", "forward"):
            raise ConstraintError(f"RollingWheel rows must be 'both' or 'forward', got {rows!r}")
        self.which = rows
        self.name = name or f"rolling[{frame}]"
        if not isinstance(ground_contact, (bool, np.bool_)):
            raise ConstraintError(f"RollingWheel ground_contact must be True or False, got {ground_contact!r}")
        self.ground_contact = bool(ground_contact)
        try:
            self.ground_height = float(ground_height)
        except (TypeError, ValueError):
            self.ground_height = float("nan")
        if isinstance(ground_height, (bool, np.bool_)) or not np.isfinite(self.ground_height):
            raise ConstraintError(f"RollingWheel ground_height must be a finite number, got {ground_height!r}")

    def wheel_axle(self, robot) -> np.ndarray:
        """The axle in the wheel frame: the given one, or the axis of the joint that moves it."""
        joint = robot.frame_joint(self.frame)
        joint_axle = None
        if joint is not None and joint.kind in ("revolute", "continuous"):
            placement = robot.model.frames[robot.frame_id(self.frame)].placement
            joint_axle = np.asarray(placement.rotation).T @ joint.axis
        if self.axle is None:
            locked = robot.frame_locked_joint(self.frame)
            if joint_axle is None and locked is not None:
                raise ConstraintError(
                    f"{self.name}: the joint '{locked}' that spins wheel '{self.frame}' is locked (lock=...), so the "
                    "wheel cannot turn on it: unlock it, or give axle=... (in the frame) for a wheel that does not spin"
                )
            if joint_axle is None:
                kind = "no joint" if joint is None else f"a {joint.kind} joint"
                raise ConstraintError(
                    f"{self.name}: frame '{self.frame}' is moved by {kind}, not a revolute or continuous "
                    "joint, so its axle cannot be taken from the joint: give axle=... (in the frame)"
                )
            return joint_axle
        if joint_axle is not None and abs(float(joint_axle @ self.axle)) < 1 - 1e-6:
            warnings.warn(
                f"{self.name}: the given axle {self.axle.tolist()} differs from the axis "
                f"{np.round(joint_axle, 6).tolist()} of joint '{joint.name}' that spins the wheel "
                "(axle=None takes the joint's)",
                GeomechWarning,
                stacklevel=4,
            )
        return self.axle

    def wheel_radius(self, robot) -> float:
        """The given radius, or the link's collision cylinder in the URDF."""
        if self.radius is not None:
            return self.radius
        return collision_cylinder_radius(robot, self.frame, self.name)

    def rows(self, robot):
        V = self.contact_velocity_rows(robot)
        names = [f"{self.name}.forward"] + ([f"{self.name}.sideways"] if self.which == "both" else [])
        return names, V[: len(names), :]

    def contact_velocity_rows(self, robot):
        """``(3, nv)``: the velocity of the wheel's material point at the contact, along the
        forward direction, the sideways direction and the ground normal (the last row is the
        derivative of :meth:`holonomic`'s contact height). Everything in the wheel's own frame:
        the local Jacobian and the ground normal seen from the wheel, ``R^T n`` (a mobile base's
        heading then cancels structurally); ``v_c = v_o + w x (-r e) = v_o + r [e]x w``."""
        r = self.wheel_radius(robot)
        X = robot.frame_placement_expr(self.frame)
        J = robot.frame_jacobian_expr(self.frame, "local")
        n = X.R.T @ ca.DM(self.normal)
        a = ca.DM(self.wheel_axle(robot))
        e = n - ca.dot(n, a) * a
        e = e / ca.norm_2(e)
        Jc = J[:3, :] + r * skew(e) @ J[3:, :]
        forward = ca.cross(a, n) / ca.norm_2(ca.cross(a, n))
        sideways = (a - ca.dot(a, n) * n) / ca.norm_2(a - ca.dot(a, n) * n)
        return ca.vertcat(forward.T @ Jc, sideways.T @ Jc, n.T @ Jc)

    def holonomic(self, robot):
        if not self.ground_contact:
            return [], ca.SX.zeros(0, 1)
        r = self.wheel_radius(robot)
        X = robot.frame_placement_expr(self.frame)
        n = ca.DM(self.normal)
        a = X.R @ ca.DM(self.wheel_axle(robot))
        height = ca.dot(n, X.p) - r * ca.sqrt(1 - ca.dot(n, a) ** 2) - self.ground_height
        return [f"{self.name}.contact_height"], height


class SkidSteer(Constraint):
    """The kinematic skid-steer model of a base with fixed wheels: the base frame does not slip
    sideways (a knife edge at ``base_frame`` along its ``lateral`` axis, default ``y``), and each
    wheel in ``wheel_frames`` rolls forward without slipping (the forward row of a
    :class:`RollingWheel`; its sideways slip is what skid steering is). Four wheels on a planar
    base leave ``k = 2`` (forward speed and yaw rate); four plain RollingWheels would leave only
    straight motion. ``radius`` / ``axle``: one value for every wheel, or None (from the URDF
    and the joints)."""

    def __init__(
        self,
        base_frame: str,
        wheel_frames,
        radius=None,
        axle=None,
        lateral="y",
        normal=(0.0, 0.0, 1.0),
        name: str = "skid_steer",
    ):
        if isinstance(wheel_frames, str) or not wheel_frames:
            raise ConstraintError(
                f"SkidSteer wheel_frames must be a non-empty list of frame names, got {wheel_frames!r}"
            )
        self.base = KnifeEdge(base_frame, axis=lateral, name=f"{name}.no_side_slip[{base_frame}]")
        self.wheels = [
            RollingWheel(f, radius=radius, axle=axle, normal=normal, rows="forward", name=f"{name}.rolling[{f}]")
            for f in wheel_frames
        ]

    def rows(self, robot):
        names, rows = [], []
        for con in [self.base] + self.wheels:
            row_names, A = con.rows(robot)
            names += row_names
            rows.append(A)
        return names, ca.vertcat(*rows)


def collision_cylinder_radius(robot, link: str, what: str) -> float:
    """The radius of the collision cylinder of ``link`` in the robot's URDF (read from the XML,
    so no mesh file is needed); a ConstraintError naming the link if there is none."""
    import xml.etree.ElementTree as ET

    if robot.urdf_path is None:
        raise ConstraintError(
            f"{what}: radius=None needs a URDF with a collision cylinder on link "
            f"'{link}'; this model has no URDF: give radius=..."
        )
    try:
        root = ET.parse(robot.urdf_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ConstraintError(f"{what}: cannot read '{robot.urdf_path}' for the wheel radius ({exc})") from None
    for element in root.iter("link"):
        if element.get("name") != link:
            continue
        radii = [c.get("radius") for c in element.iterfind("collision/geometry/cylinder")]
        if len(radii) == 1:
            try:
                radius = float(radii[0])
            except (TypeError, ValueError):
                raise ConstraintError(
                    f"{what}: link '{link}' has a collision cylinder radius {radii[0]!r}, not a number; give radius=..."
                ) from None
            return _positive_number(radius, f"{what}: the collision cylinder radius of link '{link}'")
        reason = "no collision cylinder" if not radii else f"{len(radii)} collision cylinders"
        raise ConstraintError(f"{what}: link '{link}' of '{robot.urdf_path.name}' has {reason}; give radius=...")
    joint = next((j for j in root.iter("joint") if j.get("name") == link), None)
    if joint is not None and joint.find("child") is not None:
        child = joint.find("child").get("link")
        raise ConstraintError(
            f"{what}: '{link}' is a joint of '{robot.urdf_path.name}', not a link: a wheel is "
            f"named by its link, here '{child}' (the joint's child): RollingWheel('{child}')"
        )
    raise ConstraintError(
        f"{what}: '{robot.urdf_path.name}' has no link named '{link}' (the wheel frame) to "
        "read the radius from; give radius=..."
    )


class LinearConstraint(Constraint):
    """A user-given ``A(q)``: a callable taking the ``(nq,)`` casadi symbol ``q`` (Pinocchio's
    configuration) and returning an ``(r, nv)`` casadi expression (or nested lists of them), written
    with casadi operations: each row acts on the velocity ``v``."""

    def __init__(self, function, name: str = "A"):
        if not callable(function):
            raise ConstraintError(f"LinearConstraint needs a callable q -> A(q), got {function!r}")
        self.function = function
        self.name = name

    def rows(self, robot):
        what = f"LinearConstraint {self.name!r}"
        A = as_sx_matrix(call_user(self.function, robot.q, what), what)
        if A.shape == (robot.nv, 1) and robot.nv > 1:  # a single row given as a column
            A = A.T
        if A.shape[1] != robot.nv:
            raise ConstraintError(
                f"LinearConstraint {self.name!r} returned shape {A.shape}; A(q) must have nv = {robot.nv} columns"
            )
        return [f"{self.name}[{i}]" for i in range(A.shape[0])], A


class HolonomicConstraint(Constraint):
    """A user-given holonomic constraint ``g(q) = 0``: a callable taking the ``(nq,)`` casadi
    symbol ``q`` (Pinocchio's configuration) and returning an ``(h,)`` casadi expression of ``q``
    alone (or a list of them), written with casadi operations. The configuration space becomes
    ``N = {g = 0}`` and ``D`` lies in the kernel of its differential ``dg`` (``(h, nv)``, w.r.t.
    the velocity ``v``: the derivative of ``g(q (+) w)`` at ``w = 0``). A velocity constraint
    ``A(q) v = 0`` is a :class:`LinearConstraint`, not this."""

    def __init__(self, function, name: str = "g"):
        if not callable(function):
            raise ConstraintError(f"HolonomicConstraint needs a callable q -> g(q), got {function!r}")
        if not isinstance(name, str):
            raise ConstraintError(f"HolonomicConstraint name must be a string, got {name!r}")
        self.function = function
        self.name = name

    def rows(self, robot):
        return [], ca.SX.zeros(0, robot.nv)

    def holonomic(self, robot):
        what = f"HolonomicConstraint {self.name!r}"
        g = as_sx_matrix(call_user(self.function, robot.q, what), what)
        if g.shape[0] == 1 and g.shape[1] > 1:
            g = g.T
        if g.shape[1] != 1 or g.shape[0] == 0:
            hint = (
                f": an ({g.shape[0]}, nv) matrix is a velocity constraint A(q) v = 0, give it as gm.LinearConstraint"
                if g.shape[1] == robot.nv
                else ""
            )
            raise ConstraintError(
                f"{what} returned shape {g.shape}; g(q) must be a vector (h,) of expressions of q{hint}"
            )
        free = [str(v) for v in ca.symvar(g) if not ca.depends_on(robot.q, v)]
        if free:
            raise ConstraintError(
                f"{what} depends on symbols other than the configuration q: {', '.join(free)}; "
                "a holonomic constraint is g(q) = 0 (a constraint on velocities is a "
                "gm.LinearConstraint)"
            )
        names = [self.name] if g.shape[0] == 1 else [f"{self.name}[{i}]" for i in range(g.shape[0])]
        return names, g


class AckermannSteering(Constraint):
    """The Ackermann linkage of a car's two steering hinges: the wheels' axles meet at one point
    on the rear axle's line, ``cot(delta_r) - cot(delta_l) = track / wheelbase``, written in the
    form regular at ``delta = 0``::

        g(q) = wheelbase sin(delta_l - delta_r) - track sin(delta_l) sin(delta_r) = 0    (1,)

    (multiply by ``sin delta_l sin delta_r``). ``delta`` is the steering angle about the ground
    normal, positive to the left: the joint's angle times the sign of its axis along the normal
    (read from the URDF at the neutral configuration; an axis that is not along the normal is
    refused). ``left_joint``, ``right_joint``: two revolute or continuous joints. ``track``: the
    distance between the two hinges, ``wheelbase``: from their midpoint back to the rear axle,
    both in the ground plane; None reads them from the model (the rear axle is the midpoint of
    the other revolute/continuous joints with axles across the base, behind the hinges; the base's
    x axis is forward, its y axis left).
    """

    def __init__(
        self,
        left_joint: str,
        right_joint: str,
        wheelbase=None,
        track=None,
        normal=(0.0, 0.0, 1.0),
        name: str = "ackermann",
    ):
        for label, joint in (("left_joint", left_joint), ("right_joint", right_joint)):
            if not isinstance(joint, str):
                raise ConstraintError(f"AckermannSteering {label} must be a joint name (a string), got {joint!r}")
        if left_joint == right_joint:
            raise ConstraintError(f"AckermannSteering needs two different joints, got {left_joint!r} twice")
        self.left, self.right = left_joint, right_joint
        self.wheelbase = None if wheelbase is None else _positive_number(wheelbase, "AckermannSteering wheelbase")
        self.track = None if track is None else _positive_number(track, "AckermannSteering track")
        self.normal = _unit(normal, "AckermannSteering normal")
        self.name = name

    def rows(self, robot):
        return [], ca.SX.zeros(0, robot.nv)

    def _joint(self, robot, name):
        if not robot.model.existJointName(name):
            raise ConstraintError(f"{self.name}: no joint named {name!r}; the model's joints are {robot.joint_names}")
        joint = robot.joints[robot.model.getJointId(name) - 1]
        if joint.kind not in ("revolute", "continuous"):
            raise ConstraintError(
                f"{self.name}: joint {name!r} is a {joint.kind} joint; an Ackermann pair must be "
                "two revolute or continuous (steering) joints"
            )
        return joint

    def geometry(self, robot):
        """``(wheelbase, track, sign_l, sign_r)``: given, or read from the model at its neutral
        configuration (see the class docstring)."""
        q0 = robot.space.neutral()
        place = ca.Function(
            "joints", [robot.q], [ca.horzcat(*[ca.vertcat(X.p, ca.vec(X.R)) for X in robot._joints[1:]])]
        )
        P = np.array(place(q0))
        n = self.normal

        def world(joint):
            column = P[:, robot.model.getJointId(joint.name) - 1]
            return column[:3], column[3:].reshape(3, 3, order="F")

        left, right = self._joint(robot, self.left), self._joint(robot, self.right)
        signs = []
        for joint in (left, right):
            axis = world(joint)[1] @ joint.axis
            if abs(axis @ n) < 1 - 1e-6:
                raise ConstraintError(
                    f"{self.name}: the axis of steering joint {joint.name!r} is "
                    f"{np.round(axis, 6).tolist()} in the world at the neutral configuration, not "
                    f"along the ground normal {n.tolist()}"
                )
            signs.append(float(np.sign(axis @ n)))
        p_l, p_r = world(left)[0], world(right)[0]
        base_R = P[3:, 0].reshape(3, 3, order="F") if robot.joints else np.eye(3)
        forward, lateral = base_R[:, 0] - (base_R[:, 0] @ n) * n, base_R[:, 1] - (base_R[:, 1] @ n) * n
        forward, lateral = forward / np.linalg.norm(forward), lateral / np.linalg.norm(lateral)
        if (p_l - p_r) @ lateral <= 0:
            raise ConstraintError(
                f"{self.name}: left_joint {self.left!r} is not to the left of right_joint "
                f"{self.right!r} (the base's y axis is left): swap them"
            )
        track = self.track if self.track is not None else float(np.linalg.norm((p_l - p_r) - ((p_l - p_r) @ n) * n))
        wheelbase = self.wheelbase
        if wheelbase is None:
            steering = {left.name, right.name}
            rear = []
            for j, joint in enumerate(robot.joints):
                if (
                    joint.kind not in ("revolute", "continuous")
                    or joint.name in steering
                    or _descends(robot.model, j + 1, [robot.model.getJointId(s) for s in steering])
                ):
                    continue
                p, R = world(joint)
                if abs((R @ joint.axis) @ lateral) > 1 - 1e-6 and (p - (p_l + p_r) / 2) @ forward < -1e-9:
                    rear.append(p)
            if not rear:
                raise ConstraintError(
                    f"{self.name}: no rear axle found (revolute or continuous joints with axles "
                    "across the base, behind the steering joints): give wheelbase=..."
                )
            wheelbase = float(((p_l + p_r) / 2 - np.mean(rear, axis=0)) @ forward)
        return wheelbase, track, signs[0], signs[1]

    def holonomic(self, robot):
        L, t, s_l, s_r = self.geometry(robot)

        def sin_cos(joint, sign):
            qj = robot.q[joint.idx_q : joint.idx_q + joint.nq]
            if joint.kind == "revolute":
                return sign * ca.sin(qj[0]), ca.cos(qj[0])
            return sign * qj[1], qj[0]

        sl, cl = sin_cos(self._joint(robot, self.left), s_l)
        sr, cr = sin_cos(self._joint(robot, self.right), s_r)
        return [f"{self.name}[{self.left},{self.right}]"], L * (sl * cr - cl * sr) - t * sl * sr


def _descends(model, joint_id, ancestors) -> bool:
    """Whether joint ``joint_id`` is moved by one of the joints ``ancestors``."""
    i = model.parents[joint_id]
    while i > 0:
        if i in ancestors:
            return True
        i = model.parents[i]
    return False


def call_user(function, q, what: str):
    """``function(q)`` for a user's callable, its exceptions turned into one GeomechInputError
    naming ``what`` (casadi's own multi-line text is cut to its first line)."""
    try:
        return function(q)
    except Exception as exc:  # a user's code: whatever it raised, say where and what
        raise GeomechInputError(
            f"{what}: calling it with the ({q.numel()},) configuration symbol q raised "
            f"{type(exc).__name__}: {casadi_message(exc)}"
        ) from None


def as_sx_matrix(value, what: str) -> ca.SX:
    """Coerce a casadi expression or nested lists of them into an SX matrix (else ValueError)."""
    if isinstance(value, (ca.SX, ca.DM)):
        return ca.SX(value)
    if isinstance(value, ca.MX):
        raise GeomechInputError(f"{what}: write it with casadi SX operations on the given symbol, not MX")
    if isinstance(value, (str, bytes)) or value is None:
        raise GeomechInputError(f"{what}: returned {value!r}, not a matrix of casadi expressions")
    if isinstance(value, np.ndarray) and value.dtype != object:
        return ca.SX(ca.DM(value))
    try:
        rows = [row if isinstance(row, (list, tuple, np.ndarray)) else [row] for row in value]
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])
    except (TypeError, NotImplementedError, RuntimeError, ValueError) as exc:
        raise GeomechInputError(
            f"{what}: could not read the returned value as a matrix ({casadi_message(exc)})"
        ) from None


def constraints_from_spec(entries, where: str = "constraints") -> list[Constraint]:
    """Constraints from plain data (e.g. a TOML file's ``[[constraint]]`` tables)::

        {"type": "knife_edge", "frame": "blade", "axis": "-y"}
        {"type": "rolling", "frame": "wheel", "radius": 0.5, "axle": "y", "normal": [0, 0, 1]}
        {"type": "skid_steer", "base_frame": "base_link", "wheel_frames": ["w1", "w2", "w3", "w4"]}

    ``radius`` and ``axle`` of a rolling wheel are optional (from the URDF's collision cylinder
    and the wheel's joint). Numbers must be numbers (not strings or booleans), axes a name
    (``"x"``, ``"-y"``, ...) or three numbers. An empty list is a holonomic system. Errors name
    the entry and the field.
    """
    if not isinstance(entries, list):
        raise ConstraintError(f"{where}: expected a list of constraint tables, got {entries!r}")
    allowed = {
        "knife_edge": ({"frame"}, {"axis", "name"}),
        "rolling": ({"frame"}, {"radius", "axle", "normal", "name"}),
        "skid_steer": ({"base_frame", "wheel_frames"}, {"radius", "axle", "lateral", "normal", "name"}),
    }
    builders = {"knife_edge": KnifeEdge, "rolling": RollingWheel, "skid_steer": SkidSteer}
    out = []
    for i, entry in enumerate(entries):
        label = f"{where}[{i}]"
        if not isinstance(entry, dict):
            raise ConstraintError(f"{label}: expected a table with a 'type' field, got {entry!r}")
        kind = entry.get("type")
        fields = dict(entry)
        fields.pop("type", None)
        if kind not in allowed:
            raise ConstraintError(f"{label}.type: must be one of {sorted(allowed)}, got {kind!r}")
        required, optional = allowed[kind]
        unknown = set(fields) - required - optional
        if unknown:
            raise ConstraintError(f"{label}: unknown field(s) {sorted(unknown)} for type {kind!r}")
        for key in sorted(required - set(fields)):
            raise ConstraintError(f"{label}.{key}: required for a {kind} constraint")
        for key in ("frame", "base_frame", "name", "lateral" if isinstance(fields.get("lateral"), str) else ""):
            if key in fields and not isinstance(fields[key], str):
                raise ConstraintError(f"{label}.{key}: must be a string, got {fields[key]!r}")
        if "wheel_frames" in fields and (
            not isinstance(fields["wheel_frames"], list) or not all(isinstance(f, str) for f in fields["wheel_frames"])
        ):
            raise ConstraintError(
                f"{label}.wheel_frames: must be a list of frame names, got {fields['wheel_frames']!r}"
            )
        try:
            out.append(builders[kind](**fields))
        except ConstraintError as exc:
            raise ConstraintError(f"{label}: {exc}") from None
    return out
