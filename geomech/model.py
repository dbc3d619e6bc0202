"""A Pinocchio model translated into casadi expressions.

The PyPI ``pin`` wheels do not ship ``pinocchio.casadi``, so geomech builds the symbolic
kinematics itself: joint transforms, placements, forward kinematics of frames, frame Jacobians,
the joint-space mass matrix ``M(q)`` and the gravity potential ``V(q)``. Pinocchio's numeric
algorithms (``crba``, ``computePotentialEnergy``, ``updateFramePlacements``,
``getFrameJacobian``) are the reference these expressions are tested against.

Supported joints: ``PX, PY, PZ, RX, RY, RZ`` and the unaligned prismatic / revolute joints
(all with ``nq == nv == 1``, so ``Q`` is a vector space in these coordinates). Every other joint
type (planar, free-flyer, spherical, unbounded revolute, ...) is refused by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .errors import GeomechInputError, ModelFileError, UnsupportedJointError

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
_REFERENCE_FRAMES = ("local", "world", "local_world_aligned")


def skew(v):
    """The 3x3 matrix ``[v]x`` with ``[v]x w = v x w`` (casadi or numpy input)."""
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]),
        ca.horzcat(v[2], 0, -v[0]),
        ca.horzcat(-v[1], v[0], 0),
    )


def _rotation(axis, angle):
    """Rodrigues' rotation by ``angle`` (SX) about the unit ``axis`` (numpy (3,))."""
    K = ca.DM(skew(axis))
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def _joint_motion(joint, name):
    """('revolute' | 'prismatic', unit axis) of a supported 1-DoF joint, or raise."""
    kind = joint.shortname()
    if kind in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic", _AXES[kind[-1]]
    if kind in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "revolute", _AXES[kind[-1]]
    if kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        axis = np.asarray(joint.extract().axis, dtype=float).reshape(3)
        axis = axis / np.linalg.norm(axis)
        return ("revolute" if "Revolute" in kind else "prismatic"), axis
    raise UnsupportedJointError(
        f"joint '{name}' has type {kind} (nq = {joint.nq}, nv = {joint.nv}), which geomech does "
        "not support yet; supported: prismatic and revolute joints with one coordinate "
        "(PX, PY, PZ, RX, RY, RZ, PrismaticUnaligned, RevoluteUnaligned). In a URDF, write a "
        "'continuous' joint as 'revolute' with wide limits."
    )


def _se3(placement):
    return ca.DM(placement.rotation), ca.DM(placement.translation)


@dataclass(frozen=True)
class _Placement:
    R: ca.SX  # (3, 3) rotation, world <- local
    p: ca.SX  # (3,) origin in world


class RobotModel:
    """Symbolic kinematics and dynamics of a Pinocchio model with 1-DoF joints.

    Parameters
    ----------
    model : pinocchio.Model
        The kinematic tree with its inertias and frames. It is copied.
    urdf_path : str or Path, optional
        The URDF the model was built from; used for the visual geometry of replays.
    gravity : bool
        Include the potential ``V(q)`` of ``model.gravity`` (default True).

    Attributes
    ----------
    n : int
        ``nv`` (== ``nq``), the dimension of ``Q``.
    q : casadi.SX
        The ``(n,)`` configuration symbol every expression is written in.
    M : casadi.SX
        The ``(n, n)`` mass matrix expression.
    V : casadi.SX
        The potential energy expression.
    """

    def __init__(self, model: pin.Model, urdf_path=None, gravity: bool = True):
        self.model = model.copy()
        self.urdf_path = None if urdf_path is None else Path(urdf_path)
        self._visual_model = None
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        self._motions = [_joint_motion(self.model.joints[i], self.model.names[i])
                         for i in range(1, self.model.njoints)]
        self.n = self.model.nv  # == nq: every supported joint has one coordinate
        self.q = ca.SX.sym("q", self.n)
        self._joints = self._forward_kinematics(self.q)
        self.M = self._mass_matrix()
        self.V = self._potential() if gravity else ca.SX(0)
        self._mass_fn = ca.Function("M", [self.q], [self.M])
        self._potential_fn = ca.Function("V", [self.q], [self.V])
        self._frame_fns = {}

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path, gravity: bool = True) -> "RobotModel":
        """Load a URDF with Pinocchio (``buildModelFromUrdf``) and translate it."""
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"URDF file not found: '{path}' (give the path of an existing .urdf file)")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as exc:
            raise ModelFileError(f"could not parse URDF '{path}': {exc}") from None
        return cls(model, urdf_path=path, gravity=gravity)

    def _forward_kinematics(self, q):
        """World placements of every joint frame (index 1..njoints-1), as SX."""
        placements = [_Placement(ca.SX.eye(3), ca.SX.zeros(3))]
        for i in range(1, self.model.njoints):
            parent = placements[self.model.parents[i]]
            Rj, pj = _se3(self.model.jointPlacements[i])
            kind, axis = self._motions[i - 1]
            qi = q[self.model.joints[i].idx_q]
            if kind == "revolute":
                Rm, pm = _rotation(axis, qi), ca.SX.zeros(3)
            else:
                Rm, pm = ca.SX.eye(3), ca.DM(axis) * qi
            R_local = Rj @ Rm
            p_local = pj + Rj @ pm
            placements.append(_Placement(parent.R @ R_local, parent.p + parent.R @ p_local))
        return placements

    def _mass_matrix(self):
        """The composite-rigid-body recursion (Featherstone's CRBA) in world-frame spatial
        vectors at the origin, ``(v_O, omega)``::

            s_i   = (p_i x a_i, a_i) (revolute about the world axis a_i through p_i),  (a_i, 0) (prismatic)
            I_b   = [[m 1, -m [c]x], [m [c]x, I_c - m [c]x [c]x]]   (body b, centre of mass c, world frame)
            I^c_j = sum of I_b over the subtree of joint j
            M_ij  = s_i^T I^c_j s_j   for i = j or i an ancestor of j (and symmetric), else 0

        (Much smaller expressions than ``sum_i J_i^T I_i J_i``, which matters for long chains.)
        """
        model, n = self.model, self.n
        twists = [None] * model.njoints
        composite = [ca.SX.zeros(6, 6) for _ in range(model.njoints)]
        for i in range(1, model.njoints):
            X = self._joints[i]
            kind, axis = self._motions[i - 1]
            a = X.R @ ca.DM(axis)
            twists[i] = ca.vertcat(ca.cross(X.p, a), a) if kind == "revolute" else ca.vertcat(a, ca.SX.zeros(3))
            inertia = model.inertias[i]
            if inertia.mass == 0 and np.allclose(inertia.inertia, 0):
                continue
            m = inertia.mass
            Cx = skew(X.p + X.R @ ca.DM(np.asarray(inertia.lever)))
            I_c = X.R @ ca.DM(np.asarray(inertia.inertia)) @ X.R.T
            composite[i] = ca.vertcat(ca.horzcat(m * ca.SX.eye(3), -m * Cx),
                                      ca.horzcat(m * Cx, I_c - m * (Cx @ Cx)))
        for i in range(model.njoints - 1, 0, -1):
            if model.parents[i] > 0:
                composite[model.parents[i]] += composite[i]
        M = ca.SX.zeros(n, n)
        for j in range(1, model.njoints):
            f = composite[j] @ twists[j]
            i, col = j, model.joints[j].idx_v
            while i > 0:
                row = model.joints[i].idx_v
                M[row, col] = M[col, row] = ca.dot(twists[i], f)
                i = model.parents[i]
        return M

    def _potential(self):
        g = ca.DM(np.asarray(self.model.gravity.linear))
        V = ca.SX(0)
        for i in range(1, self.model.njoints):
            inertia = self.model.inertias[i]
            if inertia.mass == 0:
                continue
            X = self._joints[i]
            com = X.p + X.R @ ca.DM(np.asarray(inertia.lever))
            V -= inertia.mass * ca.dot(g, com)
        return V

    def _world_aligned_jacobian(self, X):
        """(6, n) Jacobian (linear; angular) of a placement's origin, world-aligned axes."""
        Jlin = ca.jacobian(X.p, self.q)
        cols = []
        for j in range(self.n):
            dR = ca.jacobian(ca.vec(X.R), self.q[j]).reshape((3, 3))
            W = dR @ X.R.T  # skew(omega_j)
            cols.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
        Jang = ca.horzcat(*cols) if cols else ca.SX.zeros(3, 0)
        return Jlin, Jang

    # -- frames -------------------------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """Index of the frame ``name`` in the Pinocchio model (raise if unknown)."""
        if not isinstance(name, str) or not self.model.existFrame(name):
            names = sorted({f.name for f in self.model.frames})
            raise GeomechInputError(f"unknown frame name {name!r}; the model's frames are {names}")
        return self.model.getFrameId(name)

    def frame_placement_expr(self, name: str):
        """Symbolic world placement ``(R (3,3), p (3,))`` of frame ``name``."""
        f = self.model.frames[self.frame_id(name)]
        X = self._joints[f.parentJoint]
        Rf, pf = _se3(f.placement)
        return _Placement(X.R @ Rf, X.p + X.R @ pf)

    def frame_jacobian_expr(self, name: str, reference: str = "local"):
        """Symbolic ``(6, n)`` frame Jacobian (linear; angular), as Pinocchio's ``getFrameJacobian``.

        ``reference``: ``"local"``, ``"world"`` or ``"local_world_aligned"`` (Pinocchio's
        ``ReferenceFrame`` of the same names).
        """
        if reference not in _REFERENCE_FRAMES:
            raise GeomechInputError(f"reference must be one of {_REFERENCE_FRAMES}, got {reference!r}")
        X = self.frame_placement_expr(name)
        Jlin, Jang = self._world_aligned_jacobian(X)
        if reference == "local":
            return ca.vertcat(X.R.T @ Jlin, X.R.T @ Jang)
        if reference == "world":
            return ca.vertcat(Jlin + skew(X.p) @ Jang, Jang)
        return ca.vertcat(Jlin, Jang)

    def _frame_fn(self, name, reference):
        key = (name, reference)
        if key not in self._frame_fns:
            X = self.frame_placement_expr(name)
            J = self.frame_jacobian_expr(name, reference)
            self._frame_fns[key] = ca.Function(f"frame_{name}", [self.q], [X.R, X.p, J])
        return self._frame_fns[key]

    # -- numeric evaluation --------------------------------------------------------------
    def check_configuration(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a float ``(n,)`` array, or a ValueError naming what is wrong."""
        return as_vector(q, self.n, name)

    def mass_matrix(self, q) -> np.ndarray:
        """``(n, n)`` joint-space mass matrix ``M(q)``."""
        return np.array(self._mass_fn(self.check_configuration(q)))

    def potential(self, q) -> float:
        """Gravity potential ``V(q)``."""
        return float(self._potential_fn(self.check_configuration(q)))

    def frame_placement(self, q, name: str) -> np.ndarray:
        """``(4, 4)`` homogeneous world placement of frame ``name``."""
        R, p, _ = self._frame_fn(name, "local")(self.check_configuration(q))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = np.array(R), np.array(p).ravel()
        return T

    def frame_jacobian(self, q, name: str, reference: str = "local") -> np.ndarray:
        """``(6, n)`` frame Jacobian (linear; angular) in the given reference frame."""
        if reference not in _REFERENCE_FRAMES:
            raise GeomechInputError(f"reference must be one of {_REFERENCE_FRAMES}, got {reference!r}")
        return np.array(self._frame_fn(name, reference)(self.check_configuration(q))[2])

    @property
    def visual_model(self):
        """Pinocchio ``GeometryModel`` of the URDF's visual geometry (empty without a URDF)."""
        if self._visual_model is None:
            if self.urdf_path is None:
                self._visual_model = pin.GeometryModel()
            else:
                self._visual_model = pin.buildGeomFromUrdf(
                    self.model, str(self.urdf_path), pin.GeometryType.VISUAL)
        return self._visual_model

    def random_configuration(self, rng, scale: float = 1.0) -> np.ndarray:
        """A random ``(n,)`` configuration: angles in ``[-pi, pi]``, lengths in ``[-scale, scale]``."""
        q = np.empty(self.n)
        for i, (kind, _) in enumerate(self._motions):
            idx = self.model.joints[i + 1].idx_q
            q[idx] = rng.uniform(-np.pi, np.pi) if kind == "revolute" else rng.uniform(-scale, scale)
        return q


def as_vector(x, size: int, name: str) -> np.ndarray:
    """``x`` as a finite float ``(size,)`` array, else a ValueError naming ``name``."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise GeomechInputError(f"{name} must be a sequence of {size} numbers, got {x!r}") from None
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.ravel()
    if arr.shape != (size,):
        raise GeomechInputError(f"{name} must have shape ({size},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeomechInputError(f"{name} has non-finite entries: {arr}")
    return arr
