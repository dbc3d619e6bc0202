"""The two-point boundary value problem on ``D`` that shooting (and :mod:`geomech.direct`) solve."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..checks import as_vector, positive_real
from ..control import OptimalControlProblem
from ..errors import ConstraintError, GeomechInputError

__all__ = ["BoundaryValueProblem"]


class BoundaryValueProblem:
    """The two-point boundary value problem on ``D``: rest or motion at ``start`` to ``goal``.

    Parameters
    ----------
    ocp : OptimalControlProblem
    start, goal
        Points of ``D``: an ``(nq + k,)`` array ``(q, y)``; a pair ``(q, y)``; or a mapping with
        ``"q"`` (``(nq,)``, Pinocchio's configuration: write angles with
        ``system.configuration``) and exactly one of ``"y"`` (``(k,)``, adapted coordinates) and
        ``"qdot"`` (``(nv,)``, projected onto ``D`` when within the tolerance of
        :meth:`~geomech.system.NonholonomicSystem.adapted_velocity`, refused farther away).
    T : float
        Horizon, finite and ``> 0``.
    free : joint names, or ``"all but the base"``
        Joints whose final configuration is free (say, the wheel angles of a mobile base: the
        goal is the base's pose, not where the wheels end up): their goal entries are ignored and
        the transversality condition ``mu(T) = 0`` (their costate components) replaces them.
        ``"all but the base"`` frees every joint but a planar base's.

    Attributes ``start``, ``goal`` ``(nq + k,)`` (q then y), ``T``, ``ocp``, ``system``, ``free``
    (joint names), ``free_velocities`` ``(nv,)`` (the mask of their velocity entries), ``scale``.
    """

    def __init__(self, ocp: OptimalControlProblem, start, goal, T, free=()):
        if not isinstance(ocp, OptimalControlProblem):
            raise GeomechInputError(f"ocp must be an OptimalControlProblem, got {type(ocp).__name__}")
        T = positive_real(T, "T", what=" (the horizon)")
        self.ocp = ocp
        self.system = ocp.system
        self.start = _point(ocp, start, "start")
        self.goal = _point(ocp, goal, "goal")
        self.T = float(T)
        self.free = _free_joints(ocp.system, free)
        mask = np.zeros(ocp.nv, dtype=bool)
        for joint in ocp.system.robot.joints:
            if joint.name in self.free:
                mask[joint.idx_v : joint.idx_v + joint.nv] = True
        self.free_velocities = mask
        for a in (self.start, self.goal, mask):
            a.setflags(write=False)

    @property
    def scale(self) -> float:
        """``max(1, max |start|, max |goal|)``: the size of the problem's numbers, against which
        shooting's residual tolerance is relative (:mod:`geomech.shooting.tolerances`)."""
        return max(1.0, float(np.abs(self.start).max()), float(np.abs(self.goal).max()))

    def __repr__(self):
        return (
            f"BoundaryValueProblem({self.system.name!r}, start={np.round(self.start, 6).tolist()}, "
            f"goal={np.round(self.goal, 6).tolist()}, T={self.T:g})"
        )


def _free_joints(system, free):
    """The tuple of joint names of ``free`` (checked), see :class:`BoundaryValueProblem`."""
    names = [j.name for j in system.robot.joints]
    if isinstance(free, str):
        if free != "all but the base":
            raise GeomechInputError(f"free must be a list of joint names or 'all but the base', got {free!r}")
        if not system.has_planar_base:
            raise GeomechInputError(
                "free='all but the base' needs a planar base (a planar root joint, or x, y, theta joints)"
            )
        base = system.base_joints
        return tuple(n for n in names if n not in base)
    try:
        free = tuple(free)
    except TypeError:
        raise GeomechInputError(f"free must be a list of joint names, got {free!r}") from None
    unknown = [f for f in free if f not in names]
    if unknown:
        raise GeomechInputError(f"free: {unknown} are not joints of '{system.name}'; its joints are {names}")
    return free


def _point(ocp, value, name) -> np.ndarray:
    """A point ``(q, y)`` of ``D`` as an ``(nq + k,)`` array, from any of the accepted forms."""
    n, k = ocp.nq, ocp.k
    if isinstance(value, Mapping):
        unknown = set(value) - {"q", "y", "qdot"}
        if unknown:
            raise GeomechInputError(f"{name}: unknown keys {sorted(unknown)}; give q and y (or q and qdot)")
        if "q" not in value:
            raise GeomechInputError(f"{name}: the configuration q is missing")
        if ("y" in value) == ("qdot" in value):
            raise GeomechInputError(f"{name}: give the velocity exactly once, as y (adapted coordinates) or qdot")
        q = ocp.system.space.check(value["q"], f"{name}.q")
        if "y" in value:
            y = as_vector(value["y"], k, f"{name}.y")
        else:
            qdot = as_vector(value["qdot"], ocp.nv, f"{name}.qdot")
            try:
                y = ocp.system.adapted_velocity(q, qdot)
            except ConstraintError as error:
                raise ConstraintError(f"{name}: {error}") from None
    elif isinstance(value, (tuple, list)) and len(value) == 2 and all(np.ndim(v) == 1 for v in value):
        q, y = ocp.system.space.check(value[0], f"{name}.q"), as_vector(value[1], k, f"{name}.y")
    else:
        xi = as_vector(value, n + k, f"{name} (q then y)")
        q, y = ocp.system.space.check(xi[:n], f"{name}.q"), xi[n:]
    try:
        q = ocp.system.project_configuration(q)  # on N = {g = 0}: reported when near, refused when far
        ocp.system.check_state(q, y)
    except GeomechInputError as error:
        raise type(error)(f"{name}: {error}") from None
    return np.concatenate([q, y])
