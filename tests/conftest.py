"""Shared fixtures: the ready-made systems and random chains with every supported joint type."""

import numpy as np
import pinocchio as pin
import pytest

import geomech as gm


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
        f'<child link="b"/><axis xyz="{a[0]} {a[1]} {a[2]}"/></joint></robot>')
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
    joints = [pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(), pin.JointModelRX(),
              pin.JointModelRY(), pin.JointModelRZ(),
              pin.JointModelRevoluteUnaligned(unit(rng.standard_normal(3))),
              pin.JointModelPrismaticUnaligned(unit(rng.standard_normal(3)))]
    if lie_groups:
        joints = ([pin.JointModelFreeFlyer(), pin.JointModelPlanar(), pin.JointModelRUBX()] + joints[:4]
                  + [pin.JointModelSpherical(), pin.JointModelRUBY(), pin.JointModelRUBZ(),
                     unbounded_unaligned(rng.standard_normal(3))] + joints[4:])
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
    return {"sleigh": sleigh, "sleigh_offset": sleigh_offset, "disk": disk, "sleigh_se2": sleigh_se2,
            "diff_drive": diff_drive, "suslov": suslov}


@pytest.fixture(scope="session")
def paper_ocp(sleigh):
    return gm.OptimalControlProblem(sleigh)


PAPER_Z0 = np.array([1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])
