"""Actuators: how physical inputs (forces in N, torques in N m) enter Hamel's equations.

An actuator of size ``u`` (a number, in SI units) does the generalized force ``tau = s(q)^T u``,
``s(q)`` a ``(1, nv)`` row paired with Pinocchio's velocity ``v`` (its power is ``u s(q) v``):

- :class:`JointTorque` on a one-degree-of-freedom joint ``j`` (prismatic: a force; revolute or
  continuous: a torque, between the joint's parent and child links): the unit row ``e_j^T`` on
  the joint's velocity index;
- :class:`FrameForce` of size ``u`` along the unit axis ``a`` fixed in frame ``f``, applied at
  ``f``'s origin (a thruster; the propulsion of an axle): the row ``a^T J_lin,f^LOCAL(q)``, the
  linear part of the frame's Jacobian in its own axes (the velocity of the frame's origin in the
  frame's axes, per unit of ``v``).

Stacked, the rows make ``S(q)`` ``(m, nv)`` and ``tau = S^T u``. Projected on ``D`` with the basis
``rho`` (``v = rho y``), Lagrange-d'Alembert gives ``d/dt (G_D y) = ... + rho^T tau``, so::

    ydot = F(q, y) + B(q) u,     B(q) = G_D^-1 rho^T S^T        (k, m)

and ``u`` is the same physical input whatever the basis (docs/math.md, "Actuators").
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .checks import real_number
from .constraints import _NAMED_AXES
from .errors import GeomechInputError

__all__ = ["Actuator", "JointTorque", "FrameForce", "actuation"]


def _limit(limit, owner):
    """``None``, or ``(lower, upper)`` floats from a number ``L > 0`` (``(-L, L)``) or a pair
    ``lower < upper`` (finite); else a GeomechInputError naming ``owner``."""
    if limit is None:
        return None
    if isinstance(limit, (tuple, list, np.ndarray)):
        values = list(limit)
        if len(values) != 2:
            raise GeomechInputError(
                f"{owner}: limit must be a number L > 0 (|u| <= L) or a pair (lower, upper), got {limit!r}"
            )
        lower, upper = (real_number(v, f"{owner} limit") for v in values)
        if not (np.isfinite(lower) and np.isfinite(upper)):
            raise GeomechInputError(f"{owner}: limit must be finite, got {limit!r}")
        if not lower < upper:
            raise GeomechInputError(f"{owner}: limit (lower, upper) needs lower < upper, got {limit!r}")
        return float(lower), float(upper)
    try:
        value = real_number(limit, f"{owner} limit")
    except GeomechInputError:
        raise GeomechInputError(
            f"{owner}: limit must be None, a number L > 0 (|u| <= L) or a pair (lower, upper), got {limit!r}"
        ) from None
    if not (np.isfinite(value) and value > 0):
        raise GeomechInputError(
            f"{owner}: limit must be a finite number > 0 (|u| <= limit), got {limit!r}; for no limit leave it None"
        )
    return -float(value), float(value)


class Actuator:
    """Base class: a physical input with a name, a row ``s(q)`` ``(1, nv)`` of ``S(q)``, a unit,
    and an optional limit ``(lower, upper)``."""

    unit = ""

    def row(self, robot) -> ca.SX:
        """The ``(1, nv)`` row ``s(q)`` in ``robot.q``."""
        raise NotImplementedError

    def model_limit(self, robot):
        """The limit the robot description gives (None: none)."""
        return None

    def resolved_limit(self, robot):
        """``(lower, upper)`` or None: the actuator's own limit, else the model's."""
        return self.limit if self.limit is not None else self.model_limit(robot)

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r}, limit={self.limit})"


class JointTorque(Actuator):
    """A torque (revolute, continuous joint, N m) or force (prismatic joint, N) on the joint's own
    coordinate, acting between the joint's parent and child links: row ``e_j^T``.

    ``joint``: the name of a one-degree-of-freedom joint. ``limit``: None takes the URDF's
    ``<limit effort=...>`` (none if the URDF gives none); a number ``L > 0`` means ``|u| <= L``;
    a pair ``(lower, upper)`` an asymmetric box. ``name`` defaults to ``"<joint>_torque"``
    (``"<joint>_force"`` for a prismatic joint, once the model is known).
    """

    def __init__(self, joint: str, limit=None, name: str | None = None):
        if not isinstance(joint, str):
            raise GeomechInputError(f"JointTorque: joint must be a joint name (a string), got {joint!r}")
        self.joint = joint
        self.limit = _limit(limit, f"JointTorque({joint!r})")
        self._name = name

    @property
    def name(self):
        return self._name or f"{self.joint}_torque"

    def _joint(self, robot):
        names = [j.name for j in robot.joints]
        if self.joint not in names:
            raise GeomechInputError(
                f"JointTorque: no joint named {self.joint!r} in '{robot.model.name}'; its joints are {names}"
            )
        joint = robot.joints[names.index(self.joint)]
        if joint.nv != 1:
            raise GeomechInputError(
                f"JointTorque({self.joint!r}): the joint is {joint.kind} with nv = {joint.nv}; a joint torque acts on "
                "a one-degree-of-freedom joint (prismatic, revolute, continuous); for a force on a body use "
                "gm.FrameForce(frame, axis)"
            )
        return joint

    def bind(self, robot):
        """Check the joint and fix the unit (N for a prismatic joint, N m otherwise)."""
        joint = self._joint(robot)
        self.unit = "N" if joint.kind == "prismatic" else "N m"
        if self._name is None and joint.kind == "prismatic":
            self._name = f"{self.joint}_force"
        return self

    def row(self, robot):
        joint = self._joint(robot)
        s = ca.SX.zeros(1, robot.nv)
        s[0, joint.idx_v] = 1
        return s

    def model_limit(self, robot):
        from .limits import model_value  # the one reader of the URDF's numbers

        effort = model_value(robot.model.effortLimit, self._joint(robot).idx_v)
        return None if effort is None else (-effort, effort)


class FrameForce(Actuator):
    """A force (N) at the origin of frame ``frame`` along ``axis``, a direction fixed in that frame
    (``"x"``, ``"-y"``, ... or three numbers, normalised): row ``a^T J_lin^LOCAL(q)``.

    ``limit``: None (unbounded: a URDF has no limits on frames), a number ``L > 0`` (``|u| <= L``)
    or a pair ``(lower, upper)``. ``name`` defaults to ``"<frame>_force"``.
    """

    unit = "N"

    def __init__(self, frame: str, axis="x", limit=None, name: str | None = None):
        if not isinstance(frame, str):
            raise GeomechInputError(f"FrameForce: frame must be a frame name (a string), got {frame!r}")
        self.frame = frame
        self.axis = _axis(axis, f"FrameForce({frame!r}) axis")
        self.limit = _limit(limit, f"FrameForce({frame!r})")
        self._name = name

    @property
    def name(self):
        return self._name or f"{self.frame}_force"

    def bind(self, robot):
        robot.frame_id(self.frame)
        if robot.frame_joint(self.frame) is None:
            raise GeomechInputError(
                f"FrameForce({self.frame!r}): the frame is fixed to the world, so a force on it "
                "moves nothing; put it on a frame of a moving body"
            )
        return self

    def row(self, robot):
        J = robot.frame_jacobian_expr(self.frame, "local")
        return ca.DM(self.axis).T @ J[:3, :]


def _axis(axis, name):
    if isinstance(axis, str):
        if axis not in _NAMED_AXES:
            raise GeomechInputError(f"{name} must be one of {sorted(_NAMED_AXES)} or three numbers, got {axis!r}")
        return np.array(_NAMED_AXES[axis], dtype=float)
    try:
        a = np.asarray(axis, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise GeomechInputError(f"{name} must be one of {sorted(_NAMED_AXES)} or three numbers, got {axis!r}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise GeomechInputError(f"{name} must be three finite numbers, got {axis!r}")
    if np.linalg.norm(a) < 1e-12:
        raise GeomechInputError(f"{name} has zero length ({axis!r}): give the direction of the force")
    return a / np.linalg.norm(a)


def actuation(robot, distribution, actuators):
    """The actuators' names, ``S(q)`` ``(m, nv)`` and ``B(q) = G_D^-1 rho^T S^T`` ``(k, m)`` as SX
    in ``robot.q``. Refuses an empty list, duplicate names, and objects that are not actuators."""
    if isinstance(actuators, Actuator):
        actuators = [actuators]
    if not isinstance(actuators, (list, tuple)) or not actuators:
        raise GeomechInputError(
            f"actuators must be a non-empty list of gm.JointTorque / gm.FrameForce, got {actuators!r}"
        )
    for a in actuators:
        if not isinstance(a, Actuator):
            raise GeomechInputError(f"actuators must be gm.JointTorque or gm.FrameForce objects, got {a!r}")
        a.bind(robot)
    names = [a.name for a in actuators]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise GeomechInputError(
            f"actuators: the names {repeated} are used twice; give each actuator its own "
            "name= (two forces on one frame need two names)"
        )
    S = ca.vertcat(*[a.row(robot) for a in actuators])
    d = distribution
    B = ca.solve(d.G_D, d.rho.T @ S.T)
    return names, S, B


def actuators_from_spec(entries, where: str = "actuator") -> list:
    """Actuators from plain data (a TOML file's ``[[actuator]]`` tables)::

        {"type": "joint_torque", "joint": "steer", "limit": 50}              # limit optional
        {"type": "frame_force", "frame": "rear_axle", "axis": "x", "limit": 300}

    ``limit``: a number ``L > 0`` or ``[lower, upper]``; ``name`` optional. Errors name the entry
    and the field."""
    if not isinstance(entries, list):
        raise GeomechInputError(f"{where}: expected a list of actuator tables, got {entries!r}")
    allowed = {
        "joint_torque": (JointTorque, {"joint"}, {"limit", "name"}),
        "frame_force": (FrameForce, {"frame"}, {"axis", "limit", "name"}),
    }
    out = []
    for i, entry in enumerate(entries):
        label = f"{where}[{i}]"
        if not isinstance(entry, dict):
            raise GeomechInputError(f"{label}: expected a table with a 'type' field, got {entry!r}")
        fields = dict(entry)
        kind = fields.pop("type", None)
        if kind not in allowed:
            raise GeomechInputError(f"{label}.type: must be one of {sorted(allowed)}, got {kind!r}")
        builder, required, optional = allowed[kind]
        unknown = set(fields) - required - optional
        if unknown:
            raise GeomechInputError(f"{label}: unknown field(s) {sorted(unknown)} for type {kind!r}")
        for key in sorted(required - set(fields)):
            raise GeomechInputError(f"{label}.{key}: required for a {kind} actuator")
        if isinstance(fields.get("limit"), bool):
            raise GeomechInputError(f"{label}.limit: must be a number or [lower, upper], got {fields['limit']!r}")
        try:
            out.append(builder(**fields))
        except GeomechInputError as exc:
            raise GeomechInputError(f"{label}: {exc}") from None
    return out
