"""A Pinocchio model translated into casadi expressions.

The PyPI ``pin`` wheels do not ship ``pinocchio.casadi``, so geomech builds the symbolic
kinematics itself: joint transforms, placements, forward kinematics of frames, frame Jacobians,
the joint-space mass matrix ``M(q)`` and the gravity potential ``V(q)``. Pinocchio's numeric
algorithms (``crba``, ``computePotentialEnergy``, ``updateFramePlacements``,
``getFrameJacobian``) are the reference these expressions are tested against.

Supported joints (see :mod:`geomech.space`): prismatic and revolute joints (aligned and
unaligned), unbounded revolute joints (a URDF ``continuous``: SO(2)), planar (SE(2)), spherical
(SO(3)) and free-flyer (SE(3)) joints. Other joint types are refused by name. Configurations are
Pinocchio's ``q`` (``nq`` entries), velocities and every Jacobian column Pinocchio's ``v``
(``nv``).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .errors import GeomechInputError, GeomechWarning, ModelFileError, symbolic_memory
from .space import ConfigurationSpace, skew
from .urdf_checks import check_urdf, quiet_stderr
from .urdf_visuals import visual_geometry

_REFERENCE_FRAMES = ("local", "world", "local_world_aligned")


def _se3(placement):
    return ca.DM(placement.rotation), ca.DM(placement.translation)


@dataclass(frozen=True)
class _Placement:
    R: ca.SX  # (3, 3) rotation, world <- local
    p: ca.SX  # (3,) origin in world


class RobotModel:
    """Symbolic kinematics and dynamics of a Pinocchio model.

    Parameters
    ----------
    model : pinocchio.Model
        The kinematic tree with its inertias and frames. It is copied.
    urdf_path : str or Path, optional
        The URDF the model was built from; used for the visual geometry of replays and for the
        collision cylinders of wheels.
    gravity : bool
        Include the potential ``V(q)`` of ``model.gravity`` (default True).
    geometry : dict, optional
        How the URDF's geometry is built (set by :meth:`from_urdf`): ``root_joint``,
        ``package_dirs`` and the locked joints.

    Attributes
    ----------
    space : ConfigurationSpace
        ``Q`` with its ``integrate``, ``difference``, ``Jr``, ``neutral``, ``random``.
    nq, nv : int
        Sizes of a configuration and of a velocity; ``n == nv`` is the dimension of ``Q``.
    q : casadi.SX
        The ``(nq,)`` configuration symbol every expression is written in.
    M : casadi.SX
        The ``(nv, nv)`` mass matrix expression.
    V : casadi.SX
        The potential energy expression.
    """

    @symbolic_memory("translating the model into casadi expressions")
    def __init__(self, model: pin.Model, urdf_path=None, gravity: bool = True, geometry=None):
        self.model = model.copy()
        self.urdf_path = None if urdf_path is None else Path(urdf_path)
        self._geometry = dict(geometry or {})
        self._visual_model = None
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        self.space = ConfigurationSpace(self.model)
        self.joints = self.space.joints
        check_inertias(self.model)
        self.nq, self.nv = self.model.nq, self.model.nv
        self.n = self.nv
        self.q = ca.SX.sym("q", self.nq)
        self._joints = self._forward_kinematics(self.q)
        self.M = _smaller(self._mass_matrix_world(), self._mass_matrix(), self.q)
        self.gravity = bool(gravity)
        self.V = self._potential() if gravity else ca.SX(0)
        self._mass_fn = ca.Function("M", [self.q], [self.M])
        self._potential_fn = ca.Function("V", [self.q], [self.V])
        self._frame_fns = {}

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path, gravity: bool = True, *, root_joint=None, package_dirs=None, lock=None) -> "RobotModel":
        """Load a URDF with Pinocchio (``buildModelFromUrdf``) and translate it.

        ``root_joint``: None (the URDF's own root, fixed to the world), ``"planar"``,
        ``"free-flyer"`` or a Pinocchio joint model (e.g. ``pin.JointModelPlanar()``).
        ``package_dirs``: folders that hold the packages of ``package://`` paths (default: the
        folders of ``$ROS_PACKAGE_PATH``); only replays read meshes, so a model loads without
        them. ``lock``: ``{joint name: value}``, joints held fixed at ``value`` (a number, an
        angle for a continuous joint, or the joint's coordinates), built by Pinocchio's
        ``buildReducedModel``, e.g. to let an arm ride along a mobile base.
        """
        path = Path(path) if isinstance(path, (str, Path)) else path
        if not isinstance(path, Path):
            raise ModelFileError(f"the URDF path must be a string or a Path, got {path!r}")
        if not path.is_file():
            raise ModelFileError(f"URDF file not found: '{path}' (give the path of an existing .urdf file)")
        root = _root_joint(root_joint)
        check_urdf(path, locked=set(lock) if isinstance(lock, dict) else ())
        try:
            with quiet_stderr() as printed:
                model = (
                    pin.buildModelFromUrdf(str(path), root) if root is not None else pin.buildModelFromUrdf(str(path))
                )
        except (ValueError, RuntimeError) as exc:
            lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
            reason = " ".join(
                line for line in printed + lines if not line.startswith("at line")
            )  # urdfdom's source lines
            raise ModelFileError(f"could not parse URDF '{path}': {reason}") from None
        if printed:  # what urdfdom said of a file it still read: never dropped silently
            warnings.warn(
                f"Pinocchio's URDF parser, reading '{path}': {' '.join(printed)}", GeomechWarning, stacklevel=2
            )
        geometry = {
            "root_joint": root,
            "package_dirs": _package_dirs(package_dirs),
            "full_model": model,
            "locked": [],
            "lock_q": None,
        }
        if lock:
            model, geometry["locked"], geometry["lock_q"] = _reduce(model, lock)
        return cls(model, urdf_path=path, gravity=gravity, geometry=geometry)

    def _forward_kinematics(self, q):
        """World placements of every joint frame (index 1..njoints-1), as SX."""
        placements = [_Placement(ca.SX.eye(3), ca.SX.zeros(3))]
        for i, joint in enumerate(self.joints, start=1):
            parent = placements[self.model.parents[i]]
            Rj, pj = _se3(self.model.jointPlacements[i])
            Rm, pm = joint.placement(q[joint.idx_q : joint.idx_q + joint.nq])
            R_local = Rj @ Rm
            p_local = pj + Rj @ pm
            placements.append(_Placement(parent.R @ R_local, parent.p + parent.R @ p_local))
        return placements

    def _local(self):
        """Per joint ``i``: ``(R_i, p_i)``, the joint frame in its parent joint's frame (its
        placement times its motion), and ``T_i`` ``(6, 6)``, the motion transform from the parent's
        frame to joint ``i``'s: ``(v, w)_i = T_i (v, w)_parent`` with
        ``T = [[R^T, -R^T [p]x], [0, R^T]]``."""
        if getattr(self, "_local_cache", None) is None:
            local = [None]
            for i, joint in enumerate(self.joints, start=1):
                Rj, pj = (ca.sparsify(v) for v in _se3(self.model.jointPlacements[i]))
                Rm, pm = joint.placement(self.q[joint.idx_q : joint.idx_q + joint.nq])
                R, p = ca.sparsify(Rj @ Rm), ca.sparsify(pj + Rj @ pm)
                local.append((R, p, _motion_transform(R, p)))
            self._local_cache = local
        return self._local_cache

    def _mass_matrix(self):
        """The composite-rigid-body recursion (Featherstone's CRBA) in the joints' own frames::

            S_i   = (6, nv_i) motion subspace of joint i in its frame (constant)
            I_i   = [[m 1, -m [c]x], [m [c]x, I_c - m [c]x [c]x]]   (body of joint i in its frame: constant)
            I^c_i = I_i + sum over children c of T_c^T I^c_c T_c
            M_ii  = S_i^T I^c_i S_i,  F = I^c_i S_i, then up the tree F <- T_j^T F, M_ji = S_j^T F

        Only the transforms between a joint and its parent enter, never a joint's pose in the
        world: ``M`` of a mobile base does not depend on the base's own configuration, also
        symbolically (smaller expressions, and no ``cos^2 + sin^2`` left to cancel).
        """
        model, n = self.model, self.nv
        local = self._local()
        composite = [ca.SX(6, 6)] + [
            ca.SX(ca.sparsify(ca.DM(_spatial_inertia(model.inertias[i])))) for i in range(1, model.njoints)
        ]
        T_t = [None] + [local[i][2].T for i in range(1, model.njoints)]
        S_t = [None] + [ca.sparsify(ca.DM(joint.motion_subspace())).T for joint in self.joints]
        for i in range(model.njoints - 1, 0, -1):
            parent = model.parents[i]
            if parent > 0:
                composite[parent] = composite[parent] + T_t[i] @ composite[i] @ local[i][2]
        # per joint i, the forces F of every column of its subtree, in i's frame, in one matrix:
        # G_i = [I^c_i S_i, T_c^T G_c for each child c] (children come after their parent)
        M = ca.SX.zeros(n, n)
        G, columns = [None] * model.njoints, [None] * model.njoints
        for i in range(model.njoints - 1, 0, -1):
            children = [c for c in range(i + 1, model.njoints) if model.parents[c] == i]
            G[i] = ca.horzcat(composite[i] @ S_t[i].T, *[T_t[c] @ G[c] for c in children])
            columns[i] = list(range(model.joints[i].idx_v, model.joints[i].idx_v + model.joints[i].nv)) + [
                col for c in children for col in columns[c]
            ]
            ci = columns[i][: model.joints[i].nv]
            block = S_t[i] @ G[i]
            M[ci, columns[i]] = block
            M[columns[i], ci] = block.T
        return M

    def _mass_matrix_world(self):
        """The same recursion in world-frame spatial vectors at the origin (each joint's motion
        subspace moved to the world): for chains of prismatic joints under a rotating body this
        gives smaller expressions than the joints' own frames (no ``cos^2 + sin^2``), for a
        mobile base larger ones; :class:`RobotModel` keeps the smaller of the two."""
        model, n = self.model, self.nv
        twists = [None]
        for i, joint in enumerate(self.joints, start=1):
            X = self._joints[i]
            S = ca.DM(joint.motion_subspace())
            omega = X.R @ S[3:, :]
            twists.append(ca.vertcat(X.R @ S[:3, :] + skew(X.p) @ omega, omega))
        composite = [ca.SX.zeros(6, 6) for _ in range(model.njoints)]
        for i in range(1, model.njoints):
            X = self._joints[i]
            inertia = model.inertias[i]
            if inertia.mass == 0 and np.allclose(inertia.inertia, 0):
                continue
            m = inertia.mass
            Cx = skew(X.p + X.R @ ca.DM(np.asarray(inertia.lever)))
            I_c = X.R @ ca.DM(np.asarray(inertia.inertia)) @ X.R.T
            composite[i] = ca.vertcat(ca.horzcat(m * ca.SX.eye(3), -m * Cx), ca.horzcat(m * Cx, I_c - m * (Cx @ Cx)))
        for i in range(model.njoints - 1, 0, -1):
            if model.parents[i] > 0:
                composite[model.parents[i]] += composite[i]
        M = ca.SX.zeros(n, n)
        for j in range(1, model.njoints):
            cj = list(range(model.joints[j].idx_v, model.joints[j].idx_v + model.joints[j].nv))
            support, i = [], j  # j and its ancestors
            while i > 0:
                support.append(i)
                i = model.parents[i]
            rows = [
                r for i in support for r in range(model.joints[i].idx_v, model.joints[i].idx_v + model.joints[i].nv)
            ]
            block = ca.horzcat(*[twists[i] for i in support]).T @ (composite[j] @ twists[j])
            M[rows, cj] = block
            M[cj, rows] = block.T
        return M

    def inverse_dynamics_expr(self, v, a) -> ca.SX:
        """``(nv,)`` joint forces ``M(q) a + C(q, v) v + dV/dq`` (Pinocchio's ``rnea``, with the
        gravity of :attr:`V`) for velocity and acceleration expressions ``v``, ``a`` ``(nv,)``,
        by the recursive Newton-Euler algorithm in the joints' own frames (``T_i`` of
        :meth:`_local`, spatial vectors ``(linear; angular)``)::

            v_i = T_i v_parent + S_i v[i],   a_i = T_i a_parent + S_i a[i] + v_i x (S_i v[i])
            f_i = I_i a_i + v_i x* (I_i v_i),   tau[i] = S_i^T f_i,   f_parent += T_i^T f_i

        with ``a_0 = (-g, 0)`` for gravity. Its size grows linearly with the number of joints
        (the motion subspaces ``S_i`` are constant in every supported joint's frame, so no joint
        adds a bias acceleration)."""
        model, local = self.model, self._local()
        g = np.asarray(self.model.gravity.linear, dtype=float) if self.gravity else np.zeros(3)
        velocity, acceleration = [ca.SX.zeros(6)], [ca.SX(ca.DM(np.concatenate([-g, np.zeros(3)])))]
        force = [None]
        for i, joint in enumerate(self.joints, start=1):
            S = ca.sparsify(ca.DM(joint.motion_subspace()))
            T, parent = local[i][2], model.parents[i]
            vj, aj = S @ v[joint.idx_v : joint.idx_v + joint.nv], S @ a[joint.idx_v : joint.idx_v + joint.nv]
            vi = T @ velocity[parent] + vj
            ai = T @ acceleration[parent] + aj + _motion_cross(vi) @ vj
            inertia = ca.sparsify(ca.DM(_spatial_inertia(model.inertias[i])))
            velocity.append(vi)
            acceleration.append(ai)
            force.append(inertia @ ai - _motion_cross(vi).T @ (inertia @ vi))
        tau = [None] * model.njoints
        for i in range(model.njoints - 1, 0, -1):
            tau[i] = ca.sparsify(ca.DM(self.joints[i - 1].motion_subspace())).T @ force[i]
            if model.parents[i] > 0:
                force[model.parents[i]] = force[model.parents[i]] + local[i][2].T @ force[i]
        return ca.vertcat(*tau[1:]) if self.joints else ca.SX.zeros(0)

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

    # -- frames -------------------------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """Index of the frame ``name`` in the Pinocchio model (raise if unknown)."""
        if not isinstance(name, str) or not self.model.existFrame(name):
            names = sorted({f.name for f in self.model.frames})
            raise GeomechInputError(f"unknown frame name {name!r}; the model's frames are {names}")
        return self.model.getFrameId(name)

    def frame_joint(self, name: str):
        """The :class:`~geomech.space.JointSpace` of the joint that moves frame ``name`` (None
        for a frame fixed to the world)."""
        parent = self.model.frames[self.frame_id(name)].parentJoint
        return self.joints[parent - 1] if parent > 0 else None

    def frame_locked_joint(self, name: str):
        """The name of the joint that moves frame ``name`` in the URDF's full model when that joint
        is held fixed by ``lock=`` (so another joint, or none, moves it here), else None."""
        full, locked = self._geometry.get("full_model"), self._geometry.get("locked") or []
        if full is None or not full.existFrame(name):
            return None
        joint = full.frames[full.getFrameId(name)].parentJoint
        return full.names[joint] if joint in locked else None

    def frame_placement_expr(self, name: str):
        """Symbolic world placement ``(R (3,3), p (3,))`` of frame ``name``."""
        f = self.model.frames[self.frame_id(name)]
        X = self._joints[f.parentJoint]
        Rf, pf = _se3(f.placement)
        return _Placement(X.R @ Rf, X.p + X.R @ pf)

    def frame_jacobian_expr(self, name: str, reference: str = "local"):
        """Symbolic ``(6, nv)`` frame Jacobian (linear; angular) w.r.t. the velocity ``v``, as
        Pinocchio's ``getFrameJacobian``: the columns of the joints that support the frame are
        their motion subspaces moved to the frame, along the chain of joint-to-parent transforms
        (so the ``"local"`` Jacobian never involves the root's own configuration).

        ``reference``: ``"local"``, ``"world"`` or ``"local_world_aligned"`` (Pinocchio's
        ``ReferenceFrame`` of the same names).
        """
        if reference not in _REFERENCE_FRAMES:
            raise GeomechInputError(f"reference must be one of {_REFERENCE_FRAMES}, got {reference!r}")
        f = self.model.frames[self.frame_id(name)]
        local = self._local()
        Rf, pf = _se3(f.placement)
        to_frame = _motion_transform(ca.SX(ca.sparsify(Rf)), ca.SX(ca.sparsify(pf)))  # joint frame -> frame f
        J = ca.SX.zeros(6, self.nv)
        i = f.parentJoint
        while i > 0:
            joint = self.model.joints[i]
            J[:, joint.idx_v : joint.idx_v + joint.nv] = to_frame @ ca.sparsify(
                ca.DM(self.joints[i - 1].motion_subspace())
            )
            to_frame = to_frame @ local[i][2]
            i = self.model.parents[i]
        if reference == "local":
            return J
        X = self.frame_placement_expr(name)
        aligned = ca.vertcat(X.R @ J[:3, :], X.R @ J[3:, :])  # velocity of the frame's origin, world axes
        if reference == "local_world_aligned":
            return aligned
        return ca.vertcat(aligned[:3, :] + skew(X.p) @ aligned[3:, :], aligned[3:, :])

    def _frame_fn(self, name, reference):
        key = (name, reference)
        if key not in self._frame_fns:
            X = self.frame_placement_expr(name)
            J = self.frame_jacobian_expr(name, reference)
            self._frame_fns[key] = ca.Function(f"frame_{name}", [self.q], [X.R, X.p, J])
        return self._frame_fns[key]

    # -- numeric evaluation --------------------------------------------------------------
    def check_configuration(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a float ``(nq,)`` array with unit complex numbers / quaternions normalised,
        or a GeomechInputError naming what is wrong (see :meth:`ConfigurationSpace.check`)."""
        return self.space.check(q, name)

    def mass_matrix(self, q) -> np.ndarray:
        """``(nv, nv)`` joint-space mass matrix ``M(q)``."""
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
        """``(6, nv)`` frame Jacobian (linear; angular) in the given reference frame."""
        if reference not in _REFERENCE_FRAMES:
            raise GeomechInputError(f"reference must be one of {_REFERENCE_FRAMES}, got {reference!r}")
        return np.array(self._frame_fn(name, reference)(self.check_configuration(q))[2])

    @property
    def visual_model(self):
        """Pinocchio ``GeometryModel`` of the URDF's visual geometry (empty without a URDF)."""
        if self._visual_model is None:
            self._visual_model = self.geometry_model(pin.GeometryType.VISUAL)
        return self._visual_model

    def geometry_model(self, kind=pin.GeometryType.VISUAL):
        """The URDF's visual or collision ``GeometryModel`` for this (possibly reduced) model,
        with ``package://`` paths resolved from the ``package_dirs`` of :meth:`from_urdf`.
        The visual one never fails on a mesh: see :func:`geomech.urdf_visuals.visual_geometry`
        (meshes resolved inside their package, unusable ones skipped with one warning,
        collision shapes or a frame marker for links left undrawn)."""
        if self.urdf_path is None:
            return pin.GeometryModel()
        g = self._geometry
        full = g.get("full_model", self.model)
        dirs = g.get("package_dirs") or []
        if kind == pin.GeometryType.VISUAL:
            geom = visual_geometry(full, self.urdf_path, dirs)
        else:
            with quiet_stderr():  # its complaints were said when the model was loaded
                geom = (
                    pin.buildGeomFromUrdf(full, str(self.urdf_path), kind, None, dirs)
                    if dirs
                    else pin.buildGeomFromUrdf(full, str(self.urdf_path), kind)
                )
        if g.get("locked"):
            _, geom = pin.buildReducedModel(full, geom, g["locked"], g["lock_q"])
        return geom

    def random_configuration(self, rng, scale: float = 1.0) -> np.ndarray:
        """A random ``(nq,)`` configuration: angles uniform in ``[-pi, pi]``, lengths in
        ``[-scale, scale]``, rotations uniform (see :meth:`ConfigurationSpace.random`)."""
        return self.space.random(rng, scale)


def _smaller(a, b, q):
    """Of two equal expressions, the one with fewer nodes (casadi does not simplify
    ``cos^2 + sin^2``, so which formulation is smaller depends on the model)."""
    size = lambda e: ca.Function("e", [q], [e]).n_nodes()  # noqa: E731
    return a if size(a) <= size(b) else b


def _motion_transform(R, p):
    """``[[R^T, -R^T [p]x], [0, R^T]]``: motion vectors ``(v, w)`` from a frame to a child frame
    placed at ``(R, p)`` in it."""
    Rt = R.T
    return ca.sparsify(ca.vertcat(ca.horzcat(Rt, -Rt @ skew(p)), ca.horzcat(ca.SX(3, 3), Rt)))


def _motion_cross(m):
    """``[m]x`` ``(6, 6)``: the cross product of motion vectors by ``m = (v, w)``,
    ``[[[w]x, [v]x], [0, [w]x]]``; forces cross by ``-[m]x^T``."""
    v, w = m[:3], m[3:]
    return ca.vertcat(ca.horzcat(skew(w), skew(v)), ca.horzcat(ca.SX(3, 3), skew(w)))


def _spatial_inertia(inertia) -> np.ndarray:
    """The ``(6, 6)`` spatial inertia ``[[m 1, -m [c]x], [m [c]x, I_c - m [c]x [c]x]]`` acting on
    ``(v, w)`` (mass ``m``, centre of mass ``c``, rotational inertia ``I_c`` about it)."""
    m = float(inertia.mass)
    c = np.asarray(inertia.lever, dtype=float).reshape(3)
    C = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    I_c = np.asarray(inertia.inertia, dtype=float)
    return np.block([[m * np.eye(3), -m * C], [m * C, I_c - m * C @ C]])


_ROOTS = {"planar": pin.JointModelPlanar, "free-flyer": pin.JointModelFreeFlyer}


def _root_joint(root):
    if root is None:
        return None
    if isinstance(root, str):
        if root not in _ROOTS:
            raise GeomechInputError(
                f"root_joint must be None, one of {sorted(_ROOTS)} or a Pinocchio joint model, got {root!r}"
            )
        return _ROOTS[root]()
    if type(root).__name__.startswith("JointModel"):
        return root
    raise GeomechInputError(
        f"root_joint must be None, one of {sorted(_ROOTS)} or a Pinocchio joint model, got {root!r}"
    )


def _package_dirs(package_dirs):
    if package_dirs is None:
        env = os.environ.get("ROS_PACKAGE_PATH", "")
        return [d for d in env.split(os.pathsep) if d]
    if isinstance(package_dirs, (str, Path)):
        package_dirs = [package_dirs]
    dirs = []
    for d in package_dirs:
        if not isinstance(d, (str, Path)):
            raise GeomechInputError(f"package_dirs must be folder paths, got {d!r}")
        if not Path(d).is_dir():
            raise GeomechInputError(f"package_dirs: {str(d)!r} is not a folder")
        dirs.append(str(d))
    return dirs


def _reduce(model, lock):
    """Pinocchio's reduced model with the joints of ``lock`` held at their values."""
    if not isinstance(lock, dict):
        raise GeomechInputError(f"lock must be a mapping {{joint name: value}}, got {lock!r}")
    space = ConfigurationSpace(model)
    q = space.neutral()
    ids = []
    for name, value in lock.items():
        if not isinstance(name, str) or not model.existJointName(name):
            names = [model.names[i] for i in range(1, model.njoints)]
            raise GeomechInputError(f"lock: no joint named {name!r}; the model's joints are {names}")
        jid = model.getJointId(name)
        joint = space.joints[jid - 1]
        values = np.atleast_1d(np.asarray(value, dtype=float)) if not isinstance(value, (str, bool)) else None
        if values is None or values.shape != (joint.nv,) or not np.all(np.isfinite(values)):
            raise GeomechInputError(
                f"lock[{name!r}] must be {joint.nv} finite number(s) (the coordinates of a "
                f"{joint.kind} joint), got {value!r}"
            )
        q[joint.idx_q : joint.idx_q + joint.nq] = joint.from_coordinates(values)
        ids.append(jid)
    reduced = pin.buildReducedModel(model, sorted(ids), q)
    return reduced, sorted(ids), q


def link_label(model: pin.Model, joint: int) -> str:
    """``link NAME (joint 'NAME')``: the link(s) that joint ``joint`` of ``model`` carries."""
    links = [f.name for f in model.frames if f.parentJoint == joint and f.type == pin.FrameType.BODY] or [
        model.names[joint]
    ]
    return f"link {'/'.join(links)} (joint '{model.names[joint]}')"


def mass_range(model: pin.Model) -> str:
    """The heaviest and the lightest bodies of ``model`` (masses > 0), one phrase."""
    masses = [(float(model.inertias[i].mass), i) for i in range(1, model.njoints) if model.inertias[i].mass > 0]
    if not masses:
        return "no body has a mass"
    (heavy, i), (light, j) = max(masses), min(masses)
    return f"the heaviest body is {link_label(model, i)}, {heavy:.3g} kg; the lightest {link_label(model, j)}, {light:.3g} kg"


#: relative tolerance of the inertia checks (eigenvalues, triangle inequality)
INERTIA_TOLERANCE = 1e-12


def check_inertias(model: pin.Model):
    """Refuse physically impossible inertias, naming the link: a negative or non-finite mass, a
    rotational inertia that is not positive semi-definite, or principal moments that break the
    triangle inequality ``I1 <= I2 + I3``."""
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        m = float(inertia.mass)
        I = np.asarray(inertia.inertia, dtype=float)
        where = link_label(model, i)
        if not np.isfinite(m) or m < 0 or not np.all(np.isfinite(I)):
            raise GeomechInputError(
                f"{where} has mass {m!r} and inertia {I.tolist()}: the mass must be a "
                "finite number >= 0 and the inertia finite; fix the URDF's <inertial>"
            )
        if m == 0 and not np.any(I):
            continue
        eig = np.linalg.eigvalsh(0.5 * (I + I.T))
        scale = max(float(np.abs(eig).max()), 1e-300)
        if eig[0] < -INERTIA_TOLERANCE * scale or eig[2] > eig[0] + eig[1] + INERTIA_TOLERANCE * scale:
            raise GeomechInputError(
                f"{where} has a rotational inertia with principal moments {eig.tolist()}, which no rigid "
                "body has (they must be >= 0 and satisfy the triangle inequality I1 <= I2 + I3); fix the "
                "URDF's <inertia>"
            )
