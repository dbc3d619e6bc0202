"""Ready-made systems, each built from a model file in ``models/`` plus a few lines.

- :func:`chaplygin_sleigh`: the paper's example, ``q = (x, y, theta)``, ``y = (z1, z2)``; with
  ``root="planar"`` the same body on SE(2), ``q = (x, y, cos theta, sin theta)``.
- :func:`rolling_disk`: a vertical disk rolling without slipping, ``q = (x, y, phi, psi)``.
- :func:`diff_drive`: a two-wheel cart with continuous wheels on a planar root (SE(2) x SO(2)^2).
- :func:`suslov`: Suslov's rigid body on SO(3) (a spherical joint), ``<omega, e> = 0`` in the body.
- :func:`trailer_chain`: a sleigh pulling ``N`` knife-edge trailers, ``n = 3 + N``, ``k = 2``
  (a Pinocchio model generated in code, :mod:`geomech.trailers`).
- :func:`benchmark_bicycle`: the Whipple bicycle of Meijaard et al. (2007) from a URDF generated
  from its 25 parameters, on a free-flyer root with two ground-contact wheels, ``nv = 9``,
  ``k = 3`` (:mod:`geomech.bicycle`).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .bicycle import benchmark_bicycle  # noqa: F401  (re-exported)
from .checks import positive_real, real_number
from .constraints import KnifeEdge, LinearConstraint, RollingWheel
from .errors import GeomechInputError
from .model import RobotModel
from .system import NonholonomicSystem
from .trailers import trailer_chain  # noqa: F401  (re-exported)


def model_path(name: str) -> Path:
    """Path of a model file shipped with geomech (``models/NAME`` in the checkout)."""
    try:
        path = Path(str(resources.files("geomech.model_files") / name))
    except ModuleNotFoundError:
        path = Path(__file__).resolve().parent.parent / "models" / name
    if not path.is_file():
        raise GeomechInputError(f"no model file {name!r} shipped with geomech (looked at {path})")
    return path


def _set_inertia(robot_model: pin.Model, joint: str, mass, lever, inertia):
    jid = robot_model.getJointId(joint)
    robot_model.inertias[jid] = pin.Inertia(mass, np.asarray(lever, float), np.asarray(inertia, float))


def chaplygin_sleigh(m: float = 1.0, J: float = 1.0, a: float = 0.0, basis="paper", root=None) -> NonholonomicSystem:
    """The Chaplygin sleigh of mass ``m``, inertia ``J`` about its centre of mass, centre of mass
    at distance ``a`` ahead of the blade.

    ``root=None``: loaded from ``models/chaplygin_sleigh.urdf``, ``q = (x, y, theta)`` on ``R^3``
    (prismatic, prismatic, revolute joints). Constraint: knife edge at the frame ``blade`` (no
    sideways velocity), row ``A = (sin th, -cos th, 0)`` (the paper's sign). Default basis
    (``basis="paper"``): ``X1 = (1/J) d/dth``, ``X2 = (cos th / m) d/dx + (sin th / m) d/dy``,
    so ``y = (z1, z2)``.

    ``root="planar"``: the same body from ``models/chaplygin_sleigh_body.urdf`` on a planar root,
    ``Q = SE(2)``, ``q = (x, y, cos th, sin th)``, ``v = (vx, vy, w)`` in the body frame; the knife
    edge is ``vy = 0`` and the paper's basis is the constant ``X1 = (0, 0, 1/J)``,
    ``X2 = (1/m, 0, 0)``: the same ``y = (z1, z2)`` and the same physics.

    ``basis=None`` builds the automatic basis; a callable gives your own.
    """
    m, J = positive_real(m, "m"), positive_real(J, "J")
    a = real_number(a, "a")
    if not np.isfinite(a):
        raise GeomechInputError(f"a must be a finite number, got a = {a!r}")
    if root not in (None, "planar"):
        raise GeomechInputError(f"root must be None (R^3: x, y, theta joints) or 'planar' (SE(2)), got {root!r}")
    if root == "planar":
        robot = RobotModel.from_urdf(model_path("chaplygin_sleigh_body.urdf"), root_joint="planar")
        model = robot.model
        _set_inertia(model, "root_joint", m, [a, 0.0, 0.0], np.diag([J / 2, J / 2, J]))
        robot = RobotModel(model, urdf_path=robot.urdf_path, geometry=robot._geometry)
        if basis == "paper":

            def basis(q):
                return ca.DM([[0, 1 / m], [0, 0], [1 / J, 0]])

        return NonholonomicSystem(
            robot,
            [KnifeEdge("blade", axis="-y", name="knife_edge")],
            basis,
            name="chaplygin_sleigh_se2",
            coordinate_names=["x", "y", "cos_theta", "sin_theta"],
            velocity_names=["z1", "z2"],
            trail_frame="blade",
        )
    robot = RobotModel.from_urdf(model_path("chaplygin_sleigh.urdf"))
    model = robot.model
    # a flat body: J about the vertical, J / 2 about the horizontal axes (only J enters the dynamics)
    _set_inertia(model, "theta", m, [a, 0.0, 0.0], np.diag([J / 2, J / 2, J]))
    robot = RobotModel(model, urdf_path=robot.urdf_path)
    if basis == "paper":

        def basis(q):
            th = q[2]
            return ca.vertcat(ca.horzcat(0, ca.cos(th) / m), ca.horzcat(0, ca.sin(th) / m), ca.horzcat(1 / J, 0))

    return NonholonomicSystem(
        robot,
        [KnifeEdge("blade", axis="-y", name="knife_edge")],
        basis,
        name="chaplygin_sleigh",
        coordinate_names=["x", "y", "theta"],
        velocity_names=["z1", "z2"],
        trail_frame="blade",
    )


def rolling_disk(m: float = 1.0, r: float = 0.5, basis="natural") -> NonholonomicSystem:
    """A vertical disk of mass ``m`` and radius ``r`` rolling without slipping on the plane,
    loaded from ``models/rolling_disk.urdf``; ``q = (x, y, phi, psi)`` (heading, roll angle).

    Constraint: the wheel's contact point has zero velocity (two rows). Default basis
    (``basis="natural"``): ``e1 = d/dphi`` (turn), ``e2 = r cos(phi) d/dx + r sin(phi) d/dy + d/dpsi``
    (roll), so ``y = (phidot, psidot)``. Inertia: ``m r^2 / 2`` about the axle, ``m r^2 / 4``
    about a diameter.
    """
    m, r = positive_real(m, "m"), positive_real(r, "r")
    robot = RobotModel.from_urdf(model_path("rolling_disk.urdf"))
    model = robot.model
    roll = model.getJointId("roll")
    placement = model.jointPlacements[roll].copy()
    placement.translation = np.array([0.0, 0.0, r])
    model.jointPlacements[roll] = placement
    _set_inertia(model, "roll", m, [0.0, 0.0, 0.0], np.diag([m * r**2 / 4, m * r**2 / 2, m * r**2 / 4]))
    robot = RobotModel(model, urdf_path=robot.urdf_path)
    if basis == "natural":

        def basis(q):
            phi = q[2]
            return ca.vertcat(
                ca.horzcat(0, r * ca.cos(phi)), ca.horzcat(0, r * ca.sin(phi)), ca.horzcat(1, 0), ca.horzcat(0, 1)
            )

    return NonholonomicSystem(
        robot,
        [RollingWheel("wheel", radius=r, axle="y")],
        basis,
        name="rolling_disk",
        coordinate_names=["x", "y", "phi", "psi"],
        velocity_names=["phidot", "psidot"],
        trail_frame="wheel",
    )


def diff_drive(
    base_mass: float = 10.0,
    wheel_mass: float = 1.0,
    radius: float = 0.1,
    track: float = 0.4,
    basis="closed-form",
    *,
    frames=None,
    **options,
) -> NonholonomicSystem:
    """A two-wheel differential-drive cart from ``models/diff_drive.urdf``, as published robot
    descriptions are written: ``continuous`` wheels and a planar root joint.

    ``Q = SE(2) x SO(2) x SO(2)``: ``q = (x, y, cos th, sin th, cos phi_l, sin phi_l, cos phi_r,
    sin phi_r)`` (``nq = 8``), ``v = (vx, vy, w, phidot_l, phidot_r)`` (``nv = 5``; the base's
    velocity in its own frame). Constraints: each wheel rolls without slipping
    (:class:`RollingWheel` with the radius of its collision cylinder and the axis of its joint);
    the two sideways rows are the same row and one is dropped, leaving ``k = 2``. Default basis
    (``basis="closed-form"``), ``y = (v, w)`` the forward speed and yaw rate of the base::

        e_v = (1, 0, 0, 1/r, 1/r),    e_w = (0, 0, 1, -b/r, b/r)      (b = track / 2)

    ``basis=None`` builds the automatic basis. ``base_mass``, ``wheel_mass``, ``radius`` and
    ``track`` rescale the file's bodies (the base a box, the wheels discs). ``frames``: extra frames
    fixed to the base, ``{name: (x, y, z)}`` in the base frame (a point to push at, for
    :class:`~geomech.actuators.FrameForce`). ``options`` go to :class:`NonholonomicSystem`
    (``actuators``, ``limits``, ``name``).
    """
    M, mw = positive_real(base_mass, "base_mass"), positive_real(wheel_mass, "wheel_mass")
    r, track = positive_real(radius, "radius"), positive_real(track, "track")
    b = track / 2
    robot = RobotModel.from_urdf(model_path("diff_drive.urdf"), root_joint="planar")
    model = robot.model
    base = model.inertias[model.getJointId("root_joint")]
    _set_inertia(model, "root_joint", M, np.asarray(base.lever), np.asarray(base.inertia) * M / base.mass)
    wheel = np.diag([mw * (3 * r**2 + 0.04**2) / 12, mw * r**2 / 2, mw * (3 * r**2 + 0.04**2) / 12])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        jid = model.getJointId(f"{side}_wheel_joint")
        placement = model.jointPlacements[jid].copy()
        placement.translation = np.array([0.0, sign * b, r])
        model.jointPlacements[jid] = placement
        _set_inertia(model, f"{side}_wheel_joint", mw, [0.0, 0.0, 0.0], wheel)
    root, base_frame = model.getJointId("root_joint"), model.getFrameId("base_link")
    for name, point in (frames or {}).items():
        placement = pin.SE3(np.eye(3), np.asarray(point, float).reshape(3))
        model.addFrame(pin.Frame(str(name), root, base_frame, placement, pin.FrameType.OP_FRAME))
    robot = RobotModel(model, urdf_path=robot.urdf_path, geometry=robot._geometry)
    if basis == "closed-form":

        def basis(q):
            return ca.DM([[1, 0], [0, 0], [0, 1], [1 / r, -b / r], [1 / r, b / r]])

    options = {"name": "diff_drive", **options}
    return NonholonomicSystem(
        robot,
        [RollingWheel("left_wheel", radius=r), RollingWheel("right_wheel", radius=r)],
        basis,
        velocity_names=["v", "w"],
        trail_frame="base_link",
        on_redundant="drop",
        **options,
    )  # the two wheels' sideways rows are one row (see the docstring)


def suslov(
    inertia=((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 3.0)), e=(0.0, 0.0, 1.0), basis="orthonormal"
) -> NonholonomicSystem:
    """Suslov's problem: a rigid body turning about a fixed point (a spherical joint, ``Q =
    SO(3)``, ``q`` a unit quaternion, ``v = omega`` the body angular velocity) with the
    nonholonomic constraint ``<omega, e> = 0``, ``e`` a unit vector fixed in the body. No
    gravity. ``inertia`` ``(3, 3)`` about the fixed point, in the body frame. Default basis: an
    orthonormal basis ``(e1, e2)`` of ``e``'s orthogonal complement (with ``e = e3``: ``e1 = x``,
    ``e2 = y``), so ``y = (omega . e1, omega . e2)``. Euler-Poincare-Suslov equations:
    ``I omegadot = (I omega) x omega + lambda e``.
    """
    inertia = np.asarray(inertia, dtype=float)
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise GeomechInputError(f"inertia must be a finite (3, 3) matrix, got {inertia.tolist()}")
    e = np.asarray(e, dtype=float).reshape(-1)
    if e.shape != (3,) or not np.all(np.isfinite(e)) or np.linalg.norm(e) < 1e-12:
        raise GeomechInputError(f"e must be a non-zero 3-vector, got {e.tolist()}")
    e = e / np.linalg.norm(e)
    model = pin.Model()
    model.name = "suslov"
    model.gravity = pin.Motion.Zero()
    jid = model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    model.appendBodyToJoint(jid, pin.Inertia(1.0, np.zeros(3), 0.5 * (inertia + inertia.T)), pin.SE3.Identity())
    model.addFrame(pin.Frame("body", jid, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    robot = RobotModel(model, gravity=False)
    _, _, Vt = np.linalg.svd(e[None, :])
    complement = Vt[1:].T  # (3, 2), orthonormal
    if abs(e[2]) > 1 - 1e-12:
        complement = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    if basis == "orthonormal":

        def basis(q):
            return ca.DM(complement)

    constraint = LinearConstraint(lambda q: ca.DM(e).T, name="suslov")
    return NonholonomicSystem(
        robot,
        [constraint],
        basis,
        name="suslov",
        coordinate_names=["qx", "qy", "qz", "qw"],
        velocity_names=["omega_1", "omega_2"],
        trail_frame=None,
    )
