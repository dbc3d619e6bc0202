"""Shared fixtures: the ready-made systems and random chains with every supported joint type."""

import subprocess

import numpy as np
import pinocchio as pin
import pytest

import geomech as gm
from geomech import compiled


def random_inertia(rng) -> pin.Inertia:
    """A physically valid random inertia (a box of random size, mass, orientation and centre)."""
    box = pin.Inertia.FromBox(rng.uniform(0.5, 2.0), *rng.uniform(0.1, 1.0, 3))
    R = pin.SE3.Random().rotation
    return pin.Inertia(box.mass, rng.standard_normal(3), R @ box.inertia @ R.T)


def unbounded_unaligned(axis) -> pin.JointModel:
    """A RevoluteUnboundedUnaligned joint about ``axis`` (its Python binding has no ``axis``
    setter, so it is taken from a URDF 'continuous' joint)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    model = pin.buildModelFromXML(
        f'<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="continuous"><parent link="a"/>'
        f'<child link="b"/><axis xyz="{a[0]} {a[1]} {a[2]}"/></joint></robot>'
    )
    return model.joints[1]


def random_chain_model(seed=3, lie_groups=False) -> pin.Model:
    """A serial chain with every one-coordinate joint type (and, with ``lie_groups``, every
    Lie-group joint: continuous, unaligned continuous, planar, spherical, free-flyer), random
    placements, physical inertias and frames; with ``lie_groups`` it branches into a tree."""
    pin.seed(seed)
    rng = np.random.default_rng(seed)
    model = pin.Model()
    model.name = "random_chain"
    unit = lambda v: v / np.linalg.norm(v)  # noqa: E731
    joints = [
        pin.JointModelPX(),
        pin.JointModelPY(),
        pin.JointModelPZ(),
        pin.JointModelRX(),
        pin.JointModelRY(),
        pin.JointModelRZ(),
        pin.JointModelRevoluteUnaligned(unit(rng.standard_normal(3))),
        pin.JointModelPrismaticUnaligned(unit(rng.standard_normal(3))),
    ]
    if lie_groups:
        joints = (
            [pin.JointModelFreeFlyer(), pin.JointModelPlanar(), pin.JointModelRUBX()]
            + joints[:4]
            + [
                pin.JointModelSpherical(),
                pin.JointModelRUBY(),
                pin.JointModelRUBZ(),
                unbounded_unaligned(rng.standard_normal(3)),
            ]
            + joints[4:]
        )
    parent = 0
    for i, joint in enumerate(joints):
        at = parent if not (lie_groups and i % 4 == 3) else max(1, parent - 2)  # a tree, not only a chain
        parent = model.addJoint(at, joint, pin.SE3.Random(), f"j{i}")
        model.appendBodyToJoint(parent, random_inertia(rng), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"f{i}", parent, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    return model


@pytest.fixture(scope="session")
def sleigh():
    return gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.0)


@pytest.fixture(scope="session")
def sleigh_offset():
    return gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3)


@pytest.fixture(scope="session")
def disk():
    return gm.models.rolling_disk(m=1.3, r=0.4)


@pytest.fixture(scope="session")
def sleigh_se2():
    """The offset sleigh on SE(2) (a planar root): the same physics as ``sleigh_offset``."""
    return gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3, root="planar")


@pytest.fixture(scope="session")
def diff_drive():
    return gm.models.diff_drive()


@pytest.fixture(scope="session")
def suslov():
    return gm.models.suslov(inertia=[[2.0, 0.0, 0.3], [0.0, 3.0, 0.0], [0.3, 0.0, 4.0]])


@pytest.fixture(scope="session")
def systems(sleigh, sleigh_offset, disk, sleigh_se2, diff_drive, suslov):
    return {
        "sleigh": sleigh,
        "sleigh_offset": sleigh_offset,
        "disk": disk,
        "sleigh_se2": sleigh_se2,
        "diff_drive": diff_drive,
        "suslov": suslov,
    }


@pytest.fixture(scope="session")
def paper_ocp(sleigh):
    return gm.OptimalControlProblem(sleigh)


PAPER_Z0 = np.array([1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])


def terrain_sleigh_model(continuous_heading=False) -> pin.Model:
    """A sleigh that also moves vertically, ``q = (x, y, z, theta)`` (prismatic x, y, z and a
    revolute or, with ``continuous_heading``, a continuous heading joint), its blade at the
    heading joint's origin (the body's centre of mass 0.3 ahead of it)."""
    model = pin.Model()
    model.name = "terrain_sleigh"
    joint = 0
    kinds = [
        pin.JointModelPX(),
        pin.JointModelPY(),
        pin.JointModelPZ(),
        pin.JointModelRUBZ() if continuous_heading else pin.JointModelRZ(),
    ]
    for name, kind in zip(("x", "y", "z", "theta"), kinds):
        joint = model.addJoint(joint, kind, pin.SE3.Identity(), name)
        inertia = (
            pin.Inertia(2.0, np.array([0.3, 0.0, 0.0]), np.diag([0.25, 0.25, 0.5]))
            if name == "theta"
            else pin.Inertia(1e-3, np.zeros(3), 1e-3 * np.eye(3))
        )
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame("blade", joint, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return model


def terrain_sleigh(continuous_heading=False) -> gm.NonholonomicSystem:
    """The sleigh of :func:`terrain_sleigh_model` held to the curved terrain
    ``z - 0.3 x^2 - 0.2 y^2 + 0.05 x y + 0.1 z^2 = 0`` (a holonomic row, nonlinear in the
    dependent coordinate z) with a knife edge: ``nv = 4``, ``h = 1``, ``n = 3``, ``k = 2``."""
    terrain = gm.HolonomicConstraint(
        lambda q: q[2] - 0.3 * q[0] ** 2 - 0.2 * q[1] ** 2 + 0.05 * q[0] * q[1] + 0.1 * q[2] ** 2, name="terrain"
    )
    return gm.NonholonomicSystem(terrain_sleigh_model(continuous_heading), [terrain, gm.KnifeEdge("blade", axis="-y")])


@pytest.fixture(scope="session")
def terrain_sleigh_r4():
    """The terrain sleigh on ``Q = R^4``: a vector space with a holonomic row."""
    return terrain_sleigh()


@pytest.fixture(scope="session")
def terrain_sleigh_so2():
    """The terrain sleigh with a continuous heading, ``Q = R^3 x SO(2)`` (abelian)."""
    return terrain_sleigh(continuous_heading=True)


@pytest.fixture(scope="session")
def ground_disk():
    """A disk on a free-flyer root touching the ground (``models/disk.urdf``): ``N`` in ``SE(3)``,
    ``nv = 6``, ``h = 1``, ``k = 3``."""
    return gm.NonholonomicSystem.from_urdf(
        gm.models.model_path("disk.urdf"),
        [gm.RollingWheel("disk", axle="y", ground_contact=True)],
        root_joint="free-flyer",
    )


def assert_compiles_without_warnings(units, cc, folder):
    """Each ``(file name, C text, -O level)`` of a generated library (``MethodSource.units``)
    compiles with ``cc`` under -Werror -Wall -Wextra, printing nothing."""
    for unit, text, level in units:
        path = folder / unit
        path.write_text(text)
        command = [*compiled.settings.compiler_command(cc), level, "-Werror", "-Wall", "-Wextra", "-fPIC", "-c"]
        proc = subprocess.run([*command, str(path), "-o", str(path.with_suffix(".o"))], capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr, proc.stderr[-3000:]
