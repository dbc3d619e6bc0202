"""Problem files with actuators, limits and a solver: the parking car from a TOML file."""

import csv
import shutil

import numpy as np
import pytest

from geomech.errors import GeomechInputError
from geomech.models import model_path
from geomech.problem import load_problem, solve_problem, summary

PARK = """
urdf = "parallel_park_car.urdf"
root = "planar"
T = 30.0
h = 1.0
[[constraint]]
type = "knife_edge"
frame = "rear_axle"
axis = "y"
[[constraint]]
type = "knife_edge"
frame = "front_wheel"
axis = "y"
[[actuator]]
type = "frame_force"
frame = "rear_axle"
axis = "x"
limit = 300
[[actuator]]
type = "joint_torque"
joint = "steer"
[start]
q = [0.0, 0.0, 0.0, 0.0]
y = [0.0, 0.0]
[goal]
q = [0.0, 2.0, 0.0, 0.0]
y = [0.0, 0.0]
"""


def write(tmp_path, text):
    shutil.copy(model_path("parallel_park_car.urdf"), tmp_path / "parallel_park_car.urdf")
    path = tmp_path / "park.toml"
    path.write_text(text)
    return path


def test_the_parking_car_from_a_file(tmp_path):
    """Actuators and the URDF's limits from the file; 'auto' runs the direct method (the steering
    angle is bounded) and the outputs name the inputs."""
    result = solve_problem(write(tmp_path, PARK), tmp_path / "out", replay=False)
    assert result.success and result.solver == "direct"
    assert any("steer position" in b for b in result.active_bounds)
    with open(tmp_path / "out" / "control.csv", newline="") as file:
        rows = list(csv.reader(file))
    assert rows[0] == ["t", "rear_axle_force", "steer_torque"] and len(rows) == 31
    data = np.load(tmp_path / "out" / "trajectory.npz")
    assert str(data["solver"]) == "direct" and float(data["max_bound_violation"]) < 1e-7
    np.testing.assert_array_equal(data["u"], result.u)
    text = summary(result)
    assert "direct method" in text and "active: steer position" in text


def test_limits_and_weights_from_a_file(tmp_path):
    path = write(
        tmp_path,
        PARK.replace("h = 1.0", "h = 1.0\nweights = [1.0, 4.0]")
        + '\n[limits]\nsteer = [-0.5, 0.5]\nsteer_torque = "none"\n',
    )
    bvp, options = load_problem(path)
    limits = {(b.kind, b.name): (b.lower, b.upper) for b in bvp.system.limits.bounds}
    assert limits[("position", "steer")] == (-0.5, 0.5) and ("control", "steer_torque") not in limits
    assert options["solver"] == "auto" and np.diag(bvp.ocp.weights).tolist() == [1.0, 4.0]
    bvp, _ = load_problem(write(tmp_path, PARK.replace("h = 1.0", 'h = 1.0\nlimits = "urdf"')))
    assert len(bvp.system.limits.bounds) == 4


@pytest.mark.parametrize(
    "change, match",
    [
        (('type = "joint_torque"', 'type = "torque"'), "actuator\\[1\\].type: must be one of"),
        (('joint = "steer"', 'joint = "steering"'), "actuator: JointTorque: no joint named 'steering'"),
        (
            ("limit = 300", "limit = -3"),
            "actuator\\[0\\]: FrameForce\\('rear_axle'\\): limit must be a finite number > 0",
        ),
        (("limit = 300", "limit = true"), "actuator\\[0\\].limit"),
        (("h = 1.0", 'h = 1.0\nsolver = "ipopt"'), "solver: must be one of"),
        (("h = 1.0", 'h = 1.0\nlimits = "off"'), 'limits: must be "urdf", "none" or a table'),
        (
            ("h = 1.0", "h = 1.0\nlimits = {steer = [0.5, -0.5]}"),
            "limits: limits\\['steer'\\]\\['position'\\]: bounds \\(lower, upper\\) need",
        ),
        (("h = 1.0", "h = 1.0\nweights = [1.0, 0.0]"), "weights: weights must be positive"),
        (("q = [0.0, 0.0, 0.0, 0.0]", "q = [0.0, 0.0, 0.0, 1.0]"), "start: steer has position 1 rad"),
    ],
)
def test_bad_fields_are_named(tmp_path, change, match):
    path = write(tmp_path, PARK.replace(*change, 1))
    with pytest.raises(GeomechInputError, match=match):
        solve_problem(path, tmp_path / "out", replay=False)
    assert not (tmp_path / "out").exists()


def test_actuators_need_a_urdf_model(tmp_path):
    path = tmp_path / "sleigh.toml"
    path.write_text(
        'model = "sleigh"\nT = 1.0\n[[actuator]]\ntype = "joint_torque"\njoint = "theta"\n'
        "[start]\nq = [0, 0, 0]\ny = [0, 0]\n[goal]\nq = [0, 1, 0]\ny = [0, 0]\n"
    )
    with pytest.raises(GeomechInputError, match="actuator: only with urdf"):
        load_problem(path)
