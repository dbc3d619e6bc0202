"""The casadi translation of Pinocchio models against Pinocchio's numeric algorithms."""

import numpy as np
import pinocchio as pin
import pytest

import geomech as gm
from geomech.model import RobotModel

from conftest import random_chain_model


def _models():
    sleigh = gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3).robot
    disk = gm.models.rolling_disk(m=1.3, r=0.4).robot
    chain = RobotModel(random_chain_model())
    return {"sleigh": sleigh, "disk": disk, "chain": chain}


MODELS = _models()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_casadi_model_matches_pinocchio(name):
    robot = MODELS[name]
    model = robot.model
    data = model.createData()
    rng = np.random.default_rng(11)
    frames = [f.name for f in model.frames if f.parentJoint > 0]
    assert frames
    worst = {"M": 0.0, "V": 0.0, "placement": 0.0, "jacobian": 0.0}
    for _ in range(50):
        q = robot.random_configuration(rng, scale=2.0)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        worst["M"] = max(worst["M"], np.abs(robot.mass_matrix(q) - M).max())
        worst["V"] = max(worst["V"], abs(robot.potential(q) - pin.computePotentialEnergy(model, data, q)))
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        for frame in frames:
            fid = model.getFrameId(frame)
            worst["placement"] = max(worst["placement"],
                                     np.abs(robot.frame_placement(q, frame) - data.oMf[fid].homogeneous).max())
            for ref, pin_ref in (("local", pin.LOCAL), ("world", pin.WORLD),
                                 ("local_world_aligned", pin.LOCAL_WORLD_ALIGNED)):
                J = pin.getFrameJacobian(model, data, fid, pin_ref)
                worst["jacobian"] = max(worst["jacobian"], np.abs(robot.frame_jacobian(q, frame, ref) - J).max())
    assert max(worst.values()) < 1e-12, worst


def test_potential_is_not_trivial_for_the_chain():
    # guards the V(q) comparison above against a model where V is constant
    robot = MODELS["chain"]
    rng = np.random.default_rng(0)
    values = [robot.potential(robot.random_configuration(rng)) for _ in range(5)]
    assert np.ptp(values) > 1e-3


@pytest.mark.parametrize("joint, label", [
    (pin.JointModelPlanar(), "JointModelPlanar"),
    (pin.JointModelFreeFlyer(), "JointModelFreeFlyer"),
    (pin.JointModelRUBZ(), "JointModelRUBZ"),
    (pin.JointModelSpherical(), "JointModelSpherical"),
])
def test_unsupported_joint_is_refused_by_name(joint, label):
    model = pin.Model()
    model.addJoint(0, joint, pin.SE3.Identity(), "odd_joint")
    with pytest.raises(gm.UnsupportedJointError, match="odd_joint") as info:
        RobotModel(model)
    assert "not support" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_continuous_urdf_joint_is_refused(tmp_path):
    text = gm.models.model_path("chaplygin_sleigh.urdf").read_text()
    path = tmp_path / "continuous.urdf"
    path.write_text(text.replace('type="revolute"', 'type="continuous"'))
    with pytest.raises(gm.UnsupportedJointError, match="theta"):
        RobotModel.from_urdf(path)


def test_missing_and_malformed_urdf(tmp_path):
    with pytest.raises(gm.ModelFileError, match="not found"):
        RobotModel.from_urdf(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link")
    with pytest.raises(gm.ModelFileError, match="could not parse"):
        RobotModel.from_urdf(bad)


def test_unknown_frame_and_bad_configuration():
    robot = MODELS["sleigh"]
    with pytest.raises(gm.GeomechInputError, match="unknown frame name 'nose_tip'"):
        robot.frame_placement([0, 0, 0], "nose_tip")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        robot.mass_matrix([0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        robot.mass_matrix([0.0, np.nan, 1.0])
