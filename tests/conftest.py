"""Shared fixtures: the ready-made systems and a random serial chain with every supported joint."""

import numpy as np
import pinocchio as pin
import pytest

import geomech as gm


def random_chain_model(seed=3) -> pin.Model:
    """A serial chain with every supported joint type, random placements, inertias and frames."""
    pin.seed(seed)
    rng = np.random.default_rng(seed)
    model = pin.Model()
    model.name = "random_chain"
    joints = [pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(), pin.JointModelRX(),
              pin.JointModelRY(), pin.JointModelRZ(),
              pin.JointModelRevoluteUnaligned(rng.standard_normal(3)),
              pin.JointModelPrismaticUnaligned(rng.standard_normal(3))]
    parent = 0
    for i, joint in enumerate(joints):
        if hasattr(joint, "axis"):
            joint.axis = joint.axis / np.linalg.norm(joint.axis)
        parent = model.addJoint(parent, joint, pin.SE3.Random(), f"j{i}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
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
def systems(sleigh, sleigh_offset, disk):
    return {"sleigh": sleigh, "sleigh_offset": sleigh_offset, "disk": disk}


@pytest.fixture(scope="session")
def paper_ocp(sleigh):
    return gm.OptimalControlProblem(sleigh)


PAPER_Z0 = np.array([1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])
