"""The Whipple bicycle of Meijaard, Papadopoulos, Ruina and Schwab (2007) as a URDF, from the 25
parameters of their Table 1.

The parameters are named and signed as in the paper, whose frame has its origin at the rear
contact point, ``x`` forward, ``y`` to the right and ``z`` down: ``w`` wheelbase, ``c`` trail,
``lam`` steer axis tilt (from the vertical), ``g`` gravity, the rear wheel ``rR, mR, IRxx, IRyy``,
the rear body and frame with the rider ``xB, zB, mB, IBxx, IByy, IBzz, IBxz``, the front
handlebar and fork ``xH, zH, mH, IHxx, IHyy, IHzz, IHxz`` and the front wheel ``rF, mF, IFxx, IFyy``
(centres of mass in the paper's frame, inertias about them with the paper's axes; a wheel's
``I..zz`` is its ``I..xx``). :func:`to_urdf_frame` is the one place that converts them to the
URDF's frame (``x`` forward, ``y`` left, ``z`` up): a point ``(x, y, z)`` becomes ``(x, -y, -z)``,
and an inertia's ``xy`` and ``xz`` products change sign.

The URDF: the rear frame ``rear_frame`` (a free-flyer root; its frame at the rear wheel centre,
axes as the world's in the reference configuration), the joints ``rear_hub`` and
``front_hub`` (continuous, about the wheels' ``y`` axes: positive when rolling forward) and
``steer`` (revolute, about the steering axis pointing down, so that its angle is the paper's
steer angle ``delta``, positive to the right), the front frame ``front_frame`` and the wheels
``rear_wheel`` and ``front_wheel``. The root's rotation about its ``x`` axis is the paper's lean
``phi`` (positive to the right in both frames); a yaw about the world's ``z`` (up) is minus the
paper's yaw ``psi``.
In the reference configuration (every coordinate zero, the rear wheel centre at height ``rR``)
both wheels touch the ground ``z = 0``.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from pathlib import Path

import numpy as np

from .errors import GeomechInputError

#: Meijaard et al. (2007), Table 1: the benchmark bicycle (SI units; the paper's z-down frame)
BENCHMARK = {
    "w": 1.02,
    "c": 0.08,
    "lam": math.pi / 10,
    "g": 9.81,
    "rR": 0.3,
    "mR": 2.0,
    "IRxx": 0.0603,
    "IRyy": 0.12,
    "xB": 0.3,
    "zB": -0.9,
    "mB": 85.0,
    "IBxx": 9.2,
    "IByy": 11.0,
    "IBzz": 2.8,
    "IBxz": 2.4,
    "xH": 0.9,
    "zH": -0.7,
    "mH": 4.0,
    "IHxx": 0.05892,
    "IHyy": 0.06,
    "IHzz": 0.00708,
    "IHxz": -0.00756,
    "rF": 0.35,
    "mF": 3.0,
    "IFxx": 0.1405,
    "IFyy": 0.28,
}
_POSITIVE = (
    "w",
    "g",
    "rR",
    "mR",
    "IRxx",
    "IRyy",
    "mB",
    "IBxx",
    "IByy",
    "IBzz",
    "mH",
    "IHxx",
    "IHyy",
    "IHzz",
    "rF",
    "mF",
    "IFxx",
    "IFyy",
)


def parameters(**overrides) -> dict:
    """The benchmark parameters with ``overrides`` (names of :data:`BENCHMARK`), checked."""
    unknown = sorted(set(overrides) - set(BENCHMARK))
    if unknown:
        raise GeomechInputError(
            f"unknown bicycle parameter(s) {unknown}; the parameters of Meijaard et al. "
            f"(2007), Table 1, are {list(BENCHMARK)}"
        )
    p = dict(BENCHMARK)
    for name, value in overrides.items():
        if (
            isinstance(value, (bool, np.bool_))
            or not isinstance(value, (int, float, np.integer, np.floating))
            or not np.isfinite(value)
        ):
            raise GeomechInputError(f"bicycle parameter {name} must be a finite number, got {value!r}")
        p[name] = float(value)
    for name in _POSITIVE:
        if p[name] <= 0:
            raise GeomechInputError(f"bicycle parameter {name} must be positive, got {p[name]!r}")
    if not -math.pi / 2 < p["lam"] < math.pi / 2:
        raise GeomechInputError(f"the steer axis tilt lam must lie in (-pi/2, pi/2), got {p['lam']!r}")
    return p


def to_urdf_frame(x, z):
    """A point ``(x, 0, z)`` of the paper's frame (``z`` down) in the URDF's (``z`` up)."""
    return float(x), 0.0, -float(z)


def _inertia(xx, yy, zz, xz):
    """URDF ``<inertia>`` of a tensor given in the paper's frame: the ``xz`` product changes sign."""
    return f'<inertia ixx="{xx!r}" ixy="0" ixz="{-xz!r}" iyy="{yy!r}" iyz="0" izz="{zz!r}"/>'


def _xyz(*v):
    return " ".join(repr(float(x)) for x in v)


def urdf(p: dict) -> str:
    """The URDF text of the bicycle of parameters ``p`` (see the module docstring)."""
    rR, rF, lam = p["rR"], p["rF"], p["lam"]
    # the steering axis meets the ground at x = w + c; its joint frame sits on it at the height rF
    steer = np.array([p["w"] + p["c"] - rF * math.tan(lam), 0.0, rF])
    rear = np.array([0.0, 0.0, rR])
    com_B = np.array(to_urdf_frame(p["xB"], p["zB"])) - rear
    com_H = np.array(to_urdf_frame(p["xH"], p["zH"])) - steer
    front = np.array([p["w"], 0.0, rF]) - steer
    axis = (math.sin(lam), 0.0, -math.cos(lam))

    def wheel(name, r, m, Ixx, Iyy, colour):
        return f"""  <link name="{name}">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{m!r}"/>{_inertia(Ixx, Iyy, Ixx, 0.0)}</inertial>
    <visual name="{name}_tyre"><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="{r!r}" length="0.03"/></geometry><material name="{name}_colour"><color rgba="{colour}"/></material></visual>
    <visual name="{name}_spoke"><origin xyz="{_xyz(r / 2, 0, 0)}" rpy="0 0 0"/>
      <geometry><box size="{_xyz(r, 0.035, 0.02)}"/></geometry><material name="{name}_spoke_colour"><color rgba="0.9 0.9 0.9 1"/></material></visual>
    <collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="{r!r}" length="0.03"/></geometry></collision>
  </link>
"""

    head = steer - rear
    return f"""<?xml version="1.0"?>
<!-- The benchmark bicycle of Meijaard et al. (2007), generated by geomech.bicycle from the
     parameters {", ".join(f"{k}={v!r}" for k, v in p.items())}. -->
<robot name="benchmark_bicycle">
  <link name="rear_frame">
    <inertial><origin xyz="{_xyz(*com_B)}" rpy="0 0 0"/><mass value="{p["mB"]!r}"/>{_inertia(p["IBxx"], p["IByy"], p["IBzz"], p["IBxz"])}</inertial>
    <visual name="frame_tube"><origin xyz="{_xyz(*(head / 2))}" rpy="0 {-math.atan2(head[2], head[0])!r} 0"/>
      <geometry><box size="{_xyz(np.linalg.norm(head), 0.04, 0.04)}"/></geometry><material name="frame_red"><color rgba="0.8 0.15 0.1 1"/></material></visual>
    <visual name="rider"><origin xyz="{_xyz(*com_B)}" rpy="0 0 0"/>
      <geometry><box size="0.25 0.3 0.5"/></geometry><material name="rider_blue"><color rgba="0.2 0.3 0.7 1"/></material></visual>
  </link>
{wheel("rear_wheel", rR, p["mR"], p["IRxx"], p["IRyy"], "0.15 0.15 0.15 1")}  <link name="front_frame">
    <inertial><origin xyz="{_xyz(*com_H)}" rpy="0 0 0"/><mass value="{p["mH"]!r}"/>{_inertia(p["IHxx"], p["IHyy"], p["IHzz"], p["IHxz"])}</inertial>
    <visual name="fork"><origin xyz="{_xyz(*(front / 2))}" rpy="0 0 0"/>
      <geometry><box size="{_xyz(max(abs(front[0]), 0.03), 0.03, 0.03)}"/></geometry><material name="fork_grey"><color rgba="0.5 0.5 0.5 1"/></material></visual>
    <visual name="handlebar"><origin xyz="{_xyz(*(com_H))}" rpy="0 0 0"/>
      <geometry><box size="0.03 0.5 0.03"/></geometry><material name="bar_grey"><color rgba="0.3 0.3 0.3 1"/></material></visual>
  </link>
{wheel("front_wheel", rF, p["mF"], p["IFxx"], p["IFyy"], "0.15 0.15 0.15 1")}  <joint name="rear_hub" type="continuous">
    <parent link="rear_frame"/><child link="rear_wheel"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="steer" type="revolute">
    <parent link="rear_frame"/><child link="front_frame"/><origin xyz="{_xyz(*head)}" rpy="0 0 0"/>
    <axis xyz="{_xyz(*axis)}"/><limit lower="-3.14159" upper="3.14159" effort="100" velocity="100"/>
  </joint>
  <joint name="front_hub" type="continuous">
    <parent link="front_frame"/><child link="front_wheel"/><origin xyz="{_xyz(*front)}" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
</robot>
"""


def urdf_file(p: dict) -> Path:
    """The URDF of ``p`` written once to a file named by its content's hash (in the system's
    temporary folder), for Pinocchio's parser and for replays."""
    text = urdf(p)
    folder = Path(tempfile.gettempdir()) / "geomech-models"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"benchmark_bicycle-{hashlib.sha256(text.encode()).hexdigest()[:16]}.urdf"
    if not path.is_file() or path.read_text() != text:
        partial = path.with_suffix(f".{np.random.default_rng().integers(1 << 30)}.tmp")
        partial.write_text(text)
        partial.replace(path)
    return path


def benchmark_bicycle(**params):
    """The benchmark bicycle (:data:`BENCHMARK`, keywords override its parameters) from its URDF
    (:func:`urdf`) on a free-flyer root, both wheels rolling on the ground
    (:class:`~geomech.constraints.RollingWheel` with ``ground_contact=True``), no actuators:
    ``nq = 12``, ``nv = 9``, ``h = 2`` (the contact heights: ``N`` has dimension 7), ``k = 3``.
    Gravity ``g`` along ``-z``. The system's :meth:`BenchmarkBicycle.upright` gives upright
    straight running."""
    import pinocchio as pin

    from .constraints import RollingWheel
    from .model import RobotModel

    p = parameters(**params)
    robot = RobotModel.from_urdf(urdf_file(p), root_joint="free-flyer")
    model = robot.model
    model.gravity = pin.Motion(np.array([0.0, 0.0, -p["g"], 0.0, 0.0, 0.0]))
    robot = RobotModel(model, urdf_path=robot.urdf_path, geometry=robot._geometry)
    wheels = [
        RollingWheel("rear_wheel", radius=p["rR"], ground_contact=True, name="rear"),
        RollingWheel("front_wheel", radius=p["rF"], ground_contact=True, name="front"),
    ]
    return BenchmarkBicycle(robot, wheels, p)


def _system_class():
    from .system import NonholonomicSystem

    class BenchmarkBicycle(NonholonomicSystem):
        """The Whipple bicycle as a :class:`~geomech.system.NonholonomicSystem`, with its
        parameters (``parameters``, the paper's names and frame) and :meth:`upright`."""

        def __init__(self, robot, wheels, p):
            super().__init__(robot, wheels, name="benchmark_bicycle", trail_frame="rear_frame")
            self.parameters = dict(p)

        def upright(self, speed, lean_rate=0.0, steer_rate=0.0):
            """``(q, y)`` of the upright bicycle in its reference configuration (``q`` ``(nq,)``,
            the rear wheel centre at height ``rR``, heading along the world's ``x``) with the
            velocity of ``D`` ``(k,)`` whose rear wheel turns at ``speed / rR`` (``speed`` m/s
            forward), whose rear frame leans at ``lean_rate`` (rad/s, about its ``x`` axis,
            positive to the right) and whose steering turns at ``steer_rate`` (the paper's
            ``delta_dot``). With the rates zero: upright straight running at ``speed``."""
            values = []
            for name, value in (("speed", speed), ("lean_rate", lean_rate), ("steer_rate", steer_rate)):
                if (
                    isinstance(value, (bool, np.bool_))
                    or not isinstance(value, (int, float, np.integer, np.floating))
                    or not np.isfinite(value)
                ):
                    raise GeomechInputError(f"{name} must be a finite number, got {value!r}")
                values.append(float(value))
            p = self.parameters
            q = self.neutral()
            q[2] = p["rR"]
            index = {j.name: j.idx_v for j in self.robot.joints}
            rows = [index["rear_hub"], index["root_joint"] + 3, index["steer"]]
            rho = self.basis(q)
            y = np.linalg.solve(rho[rows, :], [values[0] / p["rR"], values[1], values[2]])
            return q, self.adapted_velocity(q, rho @ y)

    return BenchmarkBicycle


BenchmarkBicycle = _system_class()
