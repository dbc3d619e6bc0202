"""A sleigh pulling a chain of knife-edge trailers, built as a Pinocchio model in code.

The tractor is the Chaplygin sleigh: prismatic ``x``, prismatic ``y`` and revolute ``theta``
joints put its blade (its contact point) at ``(x, y)`` with heading ``theta``. Trailer ``i``
(``i = 1..N``) is a revolute z joint ``phi_i`` at the previous body's contact point (the hitch),
a body of length ``L_i`` whose knife edge (its wheels) sits at distance ``L_i`` behind the hitch,
along the trailer's x axis. The next trailer is hitched at that point. So
``q = (x, y, theta, phi_1, ..., phi_N)``, ``n = 3 + N``; there are ``1 + N`` knife edges and
``k = 2``.

Headings: ``theta_0 = theta``, ``theta_i = theta_{i-1} + phi_i``. With ``v_i`` the forward speed of
body ``i``'s contact point, the knife edges give the standard N-trailer kinematics::

    thetadot_i = v_{i-1} sin(theta_{i-1} - theta_i) / L_i,   v_i = v_{i-1} cos(theta_{i-1} - theta_i)

Basis of ``D`` (closed form, never degenerate): ``y = (omega, v)``, the tractor's yaw rate and
forward speed, as the sleigh's ``(z1, z2)`` with ``m = J = 1``::

    e_omega = d/dtheta - d/dphi_1
    e_v     = cos(theta) d/dx + sin(theta) d/dy + sum_i (thetadot_i - thetadot_{i-1}) d/dphi_i
              (the thetadot_i of the recursion above with v_0 = 1, omega = 0)

With no trailer (``N = 0``) and the default masses this is the paper's sleigh.

The mass matrix is :class:`~geomech.model.RobotModel`'s composite-rigid-body recursion, an
``O(n^2)`` expression that keeps the Hamiltonian and its derivatives small as the chain grows.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from .constraints import KnifeEdge
from .errors import GeomechInputError
from .model import RobotModel
from .system import NonholonomicSystem


def _per_trailer(value, count, name):
    values = (
        np.broadcast_to(np.asarray(value, dtype=float), (count,)) if np.ndim(value) == 0 else np.asarray(value, float)
    )
    if values.shape != (count,):
        raise GeomechInputError(
            f"{name} must be a number or a sequence of {count} numbers (one per trailer), got shape {values.shape}"
        )
    if not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise GeomechInputError(f"{name} must be positive and finite, got {values.tolist()}")
    return values


def trailer_chain_model(
    n_trailers: int, *, mass=1.0, inertia=1.0, trailer_mass=1.0, trailer_length=1.0, trailer_inertia=None
) -> pin.Model:
    """The Pinocchio model of :func:`trailer_chain` (see there for the parameters).

    Frames: ``blade`` (the tractor's knife edge), ``hitch_i`` and ``wheel_i`` for each trailer.
    """
    N = int(n_trailers)
    if N != n_trailers or N < 0:
        raise GeomechInputError(f"n_trailers must be a non-negative integer, got {n_trailers!r}")
    m0 = _per_trailer(mass, 1, "mass")[0]
    J0 = _per_trailer(inertia, 1, "inertia")[0]
    masses = _per_trailer(trailer_mass, N, "trailer_mass") if N else np.zeros(0)
    lengths = _per_trailer(trailer_length, N, "trailer_length") if N else np.zeros(0)
    if trailer_inertia is None:
        inertias = masses * lengths**2 / 12  # a rod about its centre
    else:
        inertias = _per_trailer(trailer_inertia, N, "trailer_inertia") if N else np.zeros(0)

    model = pin.Model()
    model.name = f"trailer_chain_{N}"
    model.gravity = pin.Motion.Zero()
    eye = pin.SE3.Identity()
    jx = model.addJoint(0, pin.JointModelPX(), eye, "x")
    jy = model.addJoint(jx, pin.JointModelPY(), eye, "y")
    parent = model.addJoint(jy, pin.JointModelRZ(), eye, "theta")
    model.appendBodyToJoint(parent, pin.Inertia(m0, np.zeros(3), np.diag([J0 / 2, J0 / 2, J0])), eye)
    model.addFrame(pin.Frame("blade", parent, eye, pin.FrameType.OP_FRAME))
    contact = eye  # the previous body's contact point, in that body's joint frame
    for i in range(N):
        L = lengths[i]
        parent = model.addJoint(parent, pin.JointModelRZ(), contact, f"phi_{i + 1}")
        inertia = pin.Inertia(masses[i], np.array([-L / 2, 0.0, 0.0]), np.diag([inertias[i], inertias[i], inertias[i]]))
        model.appendBodyToJoint(parent, inertia, eye)
        model.addFrame(pin.Frame(f"hitch_{i + 1}", parent, eye, pin.FrameType.OP_FRAME))
        contact = pin.SE3(np.eye(3), np.array([-L, 0.0, 0.0]))
        model.addFrame(pin.Frame(f"wheel_{i + 1}", parent, contact, pin.FrameType.OP_FRAME))
    return model


def trailer_chain(
    n_trailers: int,
    *,
    mass=1.0,
    inertia=1.0,
    trailer_mass=1.0,
    trailer_length=1.0,
    trailer_inertia=None,
    basis="closed-form",
) -> NonholonomicSystem:
    """A Chaplygin sleigh (mass ``mass``, inertia ``inertia`` about its blade, centre of mass at the
    blade) pulling ``n_trailers`` knife-edge trailers; see the module docstring.

    ``trailer_mass``, ``trailer_length``, ``trailer_inertia``: numbers or one per trailer; each
    trailer's centre of mass is half-way between its hitch and its wheels, its inertia about
    the centre of mass defaults to ``m L^2 / 12``. ``basis="closed-form"`` uses the N-trailer
    kinematics above; ``basis=None`` the automatic basis. ``n = 3 + N``, ``k = 2``.
    """
    model = trailer_chain_model(
        n_trailers,
        mass=mass,
        inertia=inertia,
        trailer_mass=trailer_mass,
        trailer_length=trailer_length,
        trailer_inertia=trailer_inertia,
    )
    N = int(n_trailers)
    lengths = _per_trailer(trailer_length, N, "trailer_length") if N else np.zeros(0)
    robot = RobotModel(model, gravity=False)
    constraints = [KnifeEdge("blade", axis="-y", name="knife_edge")]
    constraints += [KnifeEdge(f"wheel_{i + 1}", axis="-y", name=f"knife_edge_{i + 1}") for i in range(N)]
    if basis == "closed-form":

        def basis(q):
            theta = [q[2]]
            for i in range(N):
                theta.append(theta[-1] + q[3 + i])
            v = ca.SX(1)
            rates = [ca.SX(0)]  # thetadot_i along e_v
            for i in range(N):
                rates.append(v * ca.sin(theta[i] - theta[i + 1]) / lengths[i])
                v = v * ca.cos(theta[i] - theta[i + 1])
            e_v = [ca.cos(theta[0]), ca.sin(theta[0]), 0] + [rates[i + 1] - rates[i] for i in range(N)]
            e_omega = [0, 0, 1] + ([-1] + [0] * (N - 1) if N else [])
            return ca.horzcat(ca.vertcat(*e_omega), ca.vertcat(*e_v))
    elif basis is not None and not callable(basis):
        raise GeomechInputError(f"basis must be 'closed-form', None (automatic) or a callable, got {basis!r}")
    names = ["x", "y", "theta"] + [f"phi_{i + 1}" for i in range(N)]
    return NonholonomicSystem(
        robot,
        constraints,
        basis,
        name=f"trailer_chain_{N}",
        coordinate_names=names,
        velocity_names=["omega", "v"],
        trail_frame="blade",
    )
