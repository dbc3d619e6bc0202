"""Nonholonomic constraints as rows of ``A(q)``, built from a model's frames.

A constraint is linear in the velocity: ``A(q) qdot = 0`` with ``A`` a ``(c, n)`` matrix whose
rows are one-forms on ``Q``. Each constraint type below turns a description (a frame, an axis,
a wheel radius, or a user's casadi expression) into named rows, written in the symbol
``robot.q`` of a :class:`~geomech.model.RobotModel`.
"""

from __future__ import annotations

import abc

import casadi as ca
import numpy as np

from .errors import ConstraintError, GeomechInputError
from .model import RobotModel, skew

_NAMED_AXES = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}


def _unit(axis, name):
    if isinstance(axis, str):
        if axis not in _NAMED_AXES:
            raise ConstraintError(f"{name} must be one of {sorted(_NAMED_AXES)} or a 3-vector, got {axis!r}")
        axis = _NAMED_AXES[axis]
    a = np.asarray(axis, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-12:
        raise ConstraintError(f"{name} must be a non-zero finite 3-vector, got {axis!r}")
    return a / np.linalg.norm(a)


class Constraint(abc.ABC):
    """Base class: ``rows(robot)`` returns ``(names, A_rows)`` with ``A_rows`` an SX ``(r, n)``."""

    @abc.abstractmethod
    def rows(self, robot: RobotModel):
        """Implemented by every subclass."""


class KnifeEdge(Constraint):
    """A knife edge: the velocity of frame ``frame``'s origin along ``axis`` (in that frame) vanishes.

    Row: ``a^T J_lin^LOCAL(q)`` with ``a`` the unit axis, ``(1, n)``. For the Chaplygin sleigh with
    the blade frame's x axis forward, ``axis="-y"`` gives the paper's row
    ``(sin th, -cos th, 0)``.
    """

    def __init__(self, frame: str, axis="y", name: str | None = None):
        self.frame = frame
        self.axis = _unit(axis, "KnifeEdge axis")
        self.name = name or f"knife_edge[{frame}]"

    def rows(self, robot):
        J = robot.frame_jacobian_expr(self.frame, "local")
        return [self.name], ca.DM(self.axis).T @ J[:3, :]


class RollingWheel(Constraint):
    """A wheel of radius ``radius`` rolling without slipping on a plane.

    ``frame`` is the wheel centre, ``axle`` the wheel's axis in that frame, ``normal`` the
    ground's unit normal in the world. The contact point is ``c = o - r e`` with
    ``e = unit(n - (n.a) a)``, ``a`` the axle in the world; the material point of the wheel at
    ``c`` has velocity ``v_o + w x (c - o)``. The rows are its two components along an
    orthonormal basis ``(t1, t2)`` of the ground plane, ``(2, n)``. (The normal component is the
    derivative of the holonomic contact-height constraint, not a nonholonomic one.)
    """

    def __init__(self, frame: str, radius: float, axle="y", normal=(0.0, 0.0, 1.0), name: str | None = None):
        self.frame = frame
        if not np.isfinite(radius) or radius <= 0:
            raise ConstraintError(f"RollingWheel radius must be a positive number, got {radius!r}")
        self.radius = float(radius)
        self.axle = _unit(axle, "RollingWheel axle")
        self.normal = _unit(normal, "RollingWheel normal")
        self.name = name or f"rolling[{frame}]"

    def rows(self, robot):
        X = robot.frame_placement_expr(self.frame)
        J = robot.frame_jacobian_expr(self.frame, "local_world_aligned")
        n = ca.DM(self.normal)
        a = X.R @ ca.DM(self.axle)
        e = n - ca.dot(n, a) * a
        e = e / ca.norm_2(e)
        # v_contact = v_o + w x (-r e) = v_o + r [e]x w
        Jc = J[:3, :] + self.radius * skew(e) @ J[3:, :]
        t1 = np.cross(self.normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(t1) < 1e-6:
            t1 = np.cross(self.normal, [0.0, 1.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(self.normal, t1)
        rows = ca.vertcat(ca.DM(t1).T @ Jc, ca.DM(t2).T @ Jc)
        return [f"{self.name}.t1", f"{self.name}.t2"], rows


class LinearConstraint(Constraint):
    """A user-given ``A(q)``: a callable taking the ``(n,)`` casadi symbol ``q`` and returning an
    ``(r, n)`` casadi expression (or nested lists of them), written with casadi operations."""

    def __init__(self, function, name: str = "A"):
        if not callable(function):
            raise ConstraintError(f"LinearConstraint needs a callable q -> A(q), got {function!r}")
        self.function = function
        self.name = name

    def rows(self, robot):
        A = as_sx_matrix(self.function(robot.q), f"LinearConstraint {self.name!r}")
        if A.shape == (robot.n, 1):  # a single row given as a column
            A = A.T
        if A.shape[1] != robot.n:
            raise ConstraintError(
                f"LinearConstraint {self.name!r} returned shape {A.shape}; A(q) must have n = {robot.n} columns")
        return [f"{self.name}[{i}]" for i in range(A.shape[0])], A


def as_sx_matrix(value, what: str) -> ca.SX:
    """Coerce a casadi expression or nested lists of them into an SX matrix (else ValueError)."""
    if isinstance(value, (ca.SX, ca.DM)):
        return ca.SX(value)
    if isinstance(value, ca.MX):
        raise GeomechInputError(f"{what}: write it with casadi SX operations on the given symbol, not MX")
    if isinstance(value, np.ndarray) and value.dtype != object:
        return ca.SX(ca.DM(value))
    try:
        rows = [row if isinstance(row, (list, tuple, np.ndarray)) else [row] for row in value]
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])
    except (TypeError, NotImplementedError, RuntimeError) as exc:
        raise GeomechInputError(f"{what}: could not read the returned value as a matrix ({exc})") from None


def constraints_from_spec(entries, where: str = "constraints") -> list[Constraint]:
    """Constraints from plain data (e.g. a TOML file's ``[[constraint]]`` tables)::

        {"type": "knife_edge", "frame": "blade", "axis": "-y"}
        {"type": "rolling", "frame": "wheel", "radius": 0.5, "axle": "y", "normal": [0, 0, 1]}

    Errors name the entry and the field.
    """
    if not isinstance(entries, list) or not entries:
        raise ConstraintError(f"{where}: expected a non-empty list of constraint tables")
    out = []
    for i, entry in enumerate(entries):
        label = f"{where}[{i}]"
        if not isinstance(entry, dict):
            raise ConstraintError(f"{label}: expected a table with a 'type' field, got {entry!r}")
        kind = entry.get("type")
        fields = dict(entry)
        fields.pop("type", None)
        allowed = {"knife_edge": {"frame", "axis", "name"},
                   "rolling": {"frame", "radius", "axle", "normal", "name"}}
        if kind not in allowed:
            raise ConstraintError(f"{label}.type: must be 'knife_edge' or 'rolling', got {kind!r}")
        unknown = set(fields) - allowed[kind]
        if unknown:
            raise ConstraintError(f"{label}: unknown field(s) {sorted(unknown)} for type {kind!r}")
        if not isinstance(fields.get("frame"), str):
            raise ConstraintError(f"{label}.frame: the name of a frame of the model is required")
        try:
            if kind == "knife_edge":
                out.append(KnifeEdge(**fields))
            else:
                if "radius" not in fields:
                    raise ConstraintError(f"{label}.radius: required for a rolling constraint")
                out.append(RollingWheel(**fields))
        except ConstraintError as exc:
            raise ConstraintError(f"{label}: {exc}") from None
    return out
