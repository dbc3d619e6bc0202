"""Ready-made systems, each built from a model file in ``models/`` plus a few lines.

- :func:`chaplygin_sleigh`: the paper's example, ``q = (x, y, theta)``, ``y = (z1, z2)``.
- :func:`rolling_disk`: a vertical disk rolling without slipping, ``q = (x, y, phi, psi)``.
- :func:`trailer_chain`: a sleigh pulling ``N`` knife-edge trailers, ``n = 3 + N``, ``k = 2``
  (a Pinocchio model generated in code, :mod:`geomech.trailers`).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .constraints import KnifeEdge, RollingWheel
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


def _positive(value, name):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise GeomechInputError(f"{name} must be a positive number, got {value!r}")
    return value


def _set_inertia(robot_model: pin.Model, joint: str, mass, lever, inertia):
    jid = robot_model.getJointId(joint)
    robot_model.inertias[jid] = pin.Inertia(mass, np.asarray(lever, float), np.asarray(inertia, float))


def chaplygin_sleigh(m: float = 1.0, J: float = 1.0, a: float = 0.0, basis="paper") -> NonholonomicSystem:
    """The Chaplygin sleigh of mass ``m``, inertia ``J`` about its centre of mass, centre of mass
    at distance ``a`` ahead of the blade, loaded from ``models/chaplygin_sleigh.urdf``.

    Constraint: knife edge at the frame ``blade`` (no sideways velocity), row
    ``A = (sin th, -cos th, 0)`` (the paper's sign). Default basis (``basis="paper"``):
    ``X1 = (1/J) d/dth``, ``X2 = (cos th / m) d/dx + (sin th / m) d/dy``, so ``y = (z1, z2)``.
    ``basis=None`` builds the automatic basis; a callable gives your own.
    """
    m, J = _positive(m, "m"), _positive(J, "J")
    a = float(a)
    if not np.isfinite(a):
        raise GeomechInputError(f"a must be a finite number, got {a!r}")
    robot = RobotModel.from_urdf(model_path("chaplygin_sleigh.urdf"))
    model = robot.model
    old = model.inertias[model.getJointId("theta")]
    inertia = np.array(old.inertia)
    inertia[2, 2] = J
    _set_inertia(model, "theta", m, [a, 0.0, 0.0], inertia)
    robot = RobotModel(model, urdf_path=robot.urdf_path)
    if basis == "paper":
        def basis(q):
            th = q[2]
            return ca.vertcat(ca.horzcat(0, ca.cos(th) / m),
                              ca.horzcat(0, ca.sin(th) / m),
                              ca.horzcat(1 / J, 0))
    return NonholonomicSystem(
        robot, [KnifeEdge("blade", axis="-y", name="knife_edge")], basis,
        name="chaplygin_sleigh", coordinate_names=["x", "y", "theta"],
        velocity_names=["z1", "z2"], trail_frame="blade")


def rolling_disk(m: float = 1.0, r: float = 0.5, basis="natural") -> NonholonomicSystem:
    """A vertical disk of mass ``m`` and radius ``r`` rolling without slipping on the plane,
    loaded from ``models/rolling_disk.urdf``; ``q = (x, y, phi, psi)`` (heading, roll angle).

    Constraint: the wheel's contact point has zero velocity (two rows). Default basis
    (``basis="natural"``): ``e1 = d/dphi`` (turn), ``e2 = r cos(phi) d/dx + r sin(phi) d/dy + d/dpsi``
    (roll), so ``y = (phidot, psidot)``. Inertia: ``m r^2 / 2`` about the axle, ``m r^2 / 4``
    about a diameter.
    """
    m, r = _positive(m, "m"), _positive(r, "r")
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
            return ca.vertcat(ca.horzcat(0, r * ca.cos(phi)),
                              ca.horzcat(0, r * ca.sin(phi)),
                              ca.horzcat(1, 0),
                              ca.horzcat(0, 1))
    return NonholonomicSystem(
        robot, [RollingWheel("wheel", radius=r, axle="y")], basis,
        name="rolling_disk", coordinate_names=["x", "y", "phi", "psi"],
        velocity_names=["phidot", "psidot"], trail_frame="wheel")
