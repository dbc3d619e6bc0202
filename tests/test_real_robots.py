"""Published robot descriptions end to end: TIAGo's mobile base from example-robot-data as
published (planar root, continuous wheels, torso/arm/head locked), wheels rolling in their own
frames, skid steer and a car-like recipe, axles and radii from the URDF, velocities near D."""

import time
import warnings

import numpy as np
import pytest
from test_replay import chromium_screenshot, near, needs_chromium, tiago_or_skip

import geomech as gm


@pytest.fixture(scope="module")
def tiago():
    urdf, package_dir = tiago_or_skip()
    import pinocchio as pin

    full = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
    keep = {"root_joint", "wheel_left_joint", "wheel_right_joint"}
    lock = {full.names[i]: 0.0 for i in range(1, full.njoints) if full.names[i] not in keep}
    lock["torso_lift_joint"] = 0.15
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        system = gm.NonholonomicSystem.from_urdf(
            urdf,
            [gm.RollingWheel("wheel_left_link"), gm.RollingWheel("wheel_right_link")],
            root_joint="planar",
            package_dirs=[package_dir],
            lock=lock,
            name="tiago_base",
            trail_frame="base_link",
        )
    seconds = time.perf_counter() - start
    return system, caught, seconds, lock


def test_tiago_loads_as_published(tiago):
    system, caught, seconds, lock = tiago
    assert (system.nq, system.nv, system.k) == (8, 5, 2)
    assert [j.kind for j in system.robot.joints] == ["planar", "continuous", "continuous"]
    # the two wheels share an axle: exactly the right wheel's sideways row is dropped, and said
    assert system.constraint_names == [
        "rolling[wheel_left_link].forward",
        "rolling[wheel_left_link].sideways",
        "rolling[wheel_right_link].forward",
    ]
    messages = [str(w.message) for w in caught if issubclass(w.category, gm.GeomechWarning)]
    assert len(messages) == 1 and "rolling[wheel_right_link].sideways" in messages[0]
    # axle from the continuous joint (z of the wheel link), radius from its collision cylinder
    wheel = gm.RollingWheel("wheel_left_link")
    np.testing.assert_allclose(wheel.wheel_axle(system.robot), [0, 0, 1])
    assert wheel.wheel_radius(system.robot) == pytest.approx(0.0985)
    assert seconds < 30, seconds


def test_tiago_rolls_from_heading_zero(tiago):
    """Free motion from heading 0 (automatic basis), turning: phi_d at round-off, the mechanical
    energy kept (the Hamiltonian H of trajectory.energy() is 0 all along: zero costates)."""
    system, *_ = tiago
    ocp = gm.OptimalControlProblem(system)
    q0 = system.configuration_at_pose(0.0, 0.0, 0.0)
    r, b = 0.0985, 0.2022
    v, w = 0.4, 0.5
    qdot = system.velocity_from_base(q0, v, omega=w)  # the wheel rates from the constraints
    np.testing.assert_allclose(np.abs(qdot[3:]), [(v - b * w) / r, (v + b * w) / r], rtol=1e-3)
    assert np.abs(system.constraint_matrix(q0) @ qdot).max() < 1e-12
    z0 = ocp.state(q0, qdot=qdot)
    run = gm.integrate(ocp, z0, 2.0, 0.01, "midpoint", backend="python")
    assert np.abs(run.phi_d()).max() < 1e-13
    E = np.array([system.energy(q, y) for q, y in zip(run.q, run.y)])
    assert np.abs(E - E[0]).max() < 1e-12 * E[0] and E[0] > 1.0
    assert np.abs(run.energy()).max() == 0.0  # H, the control Hamiltonian, with zero costates
    poses = np.array([system.pose(q) for q in run.q])
    assert poses[-1, 2] > 0.5 and poses[-1, 0] > 0.3  # it drove forward and turned left
    assert np.abs(run.constraint_residual()).max() < 1e-13


def test_tiago_maneuver_by_shooting_and_replay(tiago, tmp_path):
    system, *_ = tiago
    ocp = gm.OptimalControlProblem(system)
    start = (system.configuration_at_pose(0.0, 0.0, 0.0), [0.0, 0.0])
    goal_pose = [0.5, 0.1, 0.4]  # the base's pose; the wheels end where they end
    goal = (system.configuration_at_pose(*goal_pose), [0.0, 0.0])
    clock = time.perf_counter()
    bvp = gm.BoundaryValueProblem(ocp, start, goal, 2.0, free="all but the base")
    assert bvp.free == ("wheel_left_joint", "wheel_right_joint")
    result = gm.shoot(bvp, "midpoint", h=0.2)
    seconds = time.perf_counter() - clock
    assert result.success, result.message
    assert result.residual < 1e-9
    assert np.abs(result.trajectory.phi_d()).max() < 1e-12
    np.testing.assert_allclose(system.pose(result.trajectory.q[-1]), goal_pose, atol=1e-9)
    mu_T = result.trajectory.p_q[-1]
    np.testing.assert_allclose(mu_T[3:], 0.0, atol=1e-9)  # transversality for the free wheels
    assert seconds < 60, seconds
    # the replay draws the base mesh (through the reduced model's visual geometry)
    from geomech.viz import replay_html

    visual = system.robot.visual_model
    names = [g.name for g in visual.geometryObjects]
    assert "base_link_0" in names and "wheel_left_link_0" in names
    page = replay_html(system, result.trajectory, tmp_path / "tiago.html")
    assert page.stat().st_size > 1e6  # the meshes are embedded


@needs_chromium
def test_tiago_replay_shows_the_base_mesh(tiago, tmp_path):
    system, *_ = tiago
    from geomech.viz import replay_html

    ocp = gm.OptimalControlProblem(system)
    run = gm.integrate(
        ocp, ocp.state(system.configuration_at_pose(0, 0, 0), [0.0, 0.0]), 1.0, 0.1, "midpoint", backend="python"
    )
    visual = system.robot.visual_model
    green = np.array([0.1, 0.75, 0.2, 1.0])
    visual.geometryObjects[visual.getGeometryId("base_link_0")].meshColor = green
    img = chromium_screenshot(replay_html(system, run, tmp_path / "t.html"), tmp_path / "t.png")
    assert near(img, green).sum() > 300, near(img, green).sum()


# -- skid steer, car-like, axles -----------------------------------------------------------------
def _wheel(name, x, y, axis="0 1 0", radius=0.1, parent="base_link", kind="continuous", xyz_z=0.1):
    return f"""
  <link name="{name}">
    <inertial><mass value="1"/><inertia ixx="0.003" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.003"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="{radius}" length="0.04"/></geometry></collision>
  </link>
  <joint name="{name}_joint" type="{kind}">
    <parent link="{parent}"/><child link="{name}"/>
    <origin xyz="{x} {y} {xyz_z}"/><axis xyz="{axis}"/>
    {'<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind == "revolute" else ""}
  </joint>"""


def _robot(tmp_path, body, name="robot"):
    text = f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.15"/><mass value="10"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.25"/></inertial>
  </link>{body}
</robot>"""
    path = tmp_path / f"{name}.urdf"
    path.write_text(text)
    return path


FOUR = [("front_left", 0.2, 0.2), ("front_right", 0.2, -0.2), ("rear_left", -0.2, 0.2), ("rear_right", -0.2, -0.2)]


def test_skid_steer_leaves_two_freedoms_and_plain_rolling_warns(tmp_path):
    path = _robot(tmp_path, "".join(_wheel(n, x, y) for n, x, y in FOUR), "skid")
    skid = gm.NonholonomicSystem.from_urdf(
        path, [gm.SkidSteer("base_link", [n for n, _, _ in FOUR])], root_joint="planar"
    )
    assert skid.k == 2
    q = skid.configuration_at_pose(0.3, -0.2, 1.0)
    rho = skid.basis(q)
    assert np.linalg.matrix_rank(rho[:3]) == 2  # the base moves forward and turns
    with pytest.warns(gm.GeomechWarning, match="SkidSteer"):
        plain = gm.NonholonomicSystem.from_urdf(path, [gm.RollingWheel(n) for n, _, _ in FOUR], root_joint="planar")
    assert plain.k == 1


def _car(tmp_path):
    """A car as a bicycle: a rear axle of two wheels, one steered front wheel midway."""
    body = _wheel("rear_left", -0.5, 0.3) + _wheel("rear_right", -0.5, -0.3)
    body += """
  <link name="steer"><inertial><mass value="0.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="steer_joint" type="revolute"><parent link="base_link"/><child link="steer"/>
    <origin xyz="0.5 0 0.1"/><axis xyz="0 0 1"/><limit lower="-0.6" upper="0.6" effort="1" velocity="1"/></joint>"""
    body += _wheel("front", 0.0, 0.0, parent="steer", xyz_z=0.0)
    return _robot(tmp_path, body, "car")


def test_car_like_robot_as_a_bicycle_moves_its_base(tmp_path):
    car = gm.NonholonomicSystem.from_urdf(
        _car(tmp_path),
        [gm.RollingWheel(w) for w in ("rear_left", "rear_right", "front")],
        root_joint="planar",
        on_redundant="drop",
    )
    assert car.k == 2
    assert [j.name for j in car.robot.joints] == [
        "root_joint",
        "rear_left_joint",
        "rear_right_joint",
        "steer_joint",
        "front_joint",
    ]
    q = car.configuration([0.0, 0.0, 0.3, 0.0, 0.0, 0.2, 0.0])  # x, y, th, rear wheels, steer, front wheel
    rho = car.basis(q)
    assert np.abs(rho[:3]).max() > 1e-3  # D moves the base
    # the bicycle's kinematics: with the steering held, the yaw rate is v tan(steer) / L for the
    # rear axle's forward speed v (wheelbase L = 1), and the base origin, 0.5 ahead of the rear
    # axle, slides sideways at 0.5 yaw rate
    drive = rho @ np.array([rho[5, 1], -rho[5, 0]])  # the combination with no steering rate
    assert abs(drive[5]) < 1e-12 and abs(drive[0]) > 1e-6
    assert drive[2] / drive[0] == pytest.approx(np.tan(0.2), rel=1e-9)
    assert drive[1] == pytest.approx(0.5 * drive[2], rel=1e-9)


def test_constraints_that_freeze_the_base_are_refused(tmp_path):
    """An Ackermann car with four rolling wheels and two independent steering joints: at generic
    steering angles the wheels' axles do not meet in one point, and D holds only the steering
    rates; a clear error says so and names the recipes."""
    body = _wheel("rear_left", -0.5, 0.3) + _wheel("rear_right", -0.5, -0.3)
    for side, y in (("left", 0.3), ("right", -0.3)):
        body += f"""
  <link name="steer_{side}"><inertial><mass value="0.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="steer_{side}_joint" type="revolute"><parent link="base_link"/><child link="steer_{side}"/>
    <origin xyz="0.5 {y} 0.1"/><axis xyz="0 0 1"/><limit lower="-0.6" upper="0.6" effort="1" velocity="1"/></joint>"""
        body += _wheel(f"front_{side}", 0.0, 0.0, parent=f"steer_{side}", xyz_z=0.0)
    path = _robot(tmp_path, body, "ackermann")
    wheels = ["rear_left", "rear_right", "front_left", "front_right"]
    with pytest.raises(gm.ConstraintError, match="unable to move.*SkidSteer.*bicycle"):
        gm.NonholonomicSystem.from_urdf(
            path, [gm.RollingWheel(w) for w in wheels], root_joint="planar", on_redundant="drop"
        )


def _racecar(tmp_path):
    """The MIT racecar's conventions: wheels spinning about their z axis (placed with rpy 1.5708),
    two independent steering hinges about their -x axis (placed with rpy 0 1.5708 0)."""

    def wheel(name, parent, xyz, rpy="1.5707963267948966 0 0"):
        return f"""
  <link name="{name}"><inertial><mass value="0.34"/><inertia ixx="0.00026" ixy="0" ixz="0" iyy="0.00026" iyz="0" izz="0.0004"/></inertial>
    <collision><geometry><cylinder radius="0.05" length="0.045"/></geometry></collision></link>
  <joint name="{name}_joint" type="continuous"><parent link="{parent}"/><child link="{name}"/>
    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/></joint>"""

    body = wheel("left_rear_wheel", "base_link", "0 0.1 0") + wheel("right_rear_wheel", "base_link", "0 -0.1 0")
    for side, y in (("left", 0.1), ("right", -0.1)):
        body += f"""
  <link name="{side}_steering_hinge"><inertial><mass value="0.1"/><inertia ixx="4e-6" ixy="0" ixz="0" iyy="4e-6" iyz="0" izz="4e-6"/></inertial></link>
  <joint name="{side}_steering_hinge_joint" type="revolute"><parent link="base_link"/><child link="{side}_steering_hinge"/>
    <origin xyz="0.325 {y} 0" rpy="0 1.5708 0"/><axis xyz="-1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="100"/></joint>"""
        body += wheel(f"{side}_front_wheel", f"{side}_steering_hinge", "0 0 0", "1.5708 0 0")
    return _robot(tmp_path, body, "racecar")


def test_a_racecar_with_independent_steering_gets_the_documented_error(tmp_path):
    """Its four rolling wheels freeze the base (D holds the two steering rates): the ConstraintError
    saying so and naming the recipes comes before the automatic basis of that D degenerates (it
    was a BasisError asking for basis=)."""
    wheels = ["left_rear_wheel", "right_rear_wheel", "left_front_wheel", "right_front_wheel"]
    with pytest.raises(gm.ConstraintError, match="unable to move.*SkidSteer.*AckermannSteering.*bicycle"):
        gm.NonholonomicSystem.from_urdf(
            _racecar(tmp_path), [gm.RollingWheel(w) for w in wheels], root_joint="planar", on_redundant="drop"
        )


def test_wheel_messages_name_the_fix(tmp_path):
    """A locked wheel, a wheel named by its joint, a negative collision radius: each error says what
    is wrong and what to give."""
    path = gm.models.model_path("diff_drive.urdf")
    other = gm.RollingWheel("right_wheel")
    with pytest.raises(
        gm.ConstraintError, match="joint 'left_wheel_joint' that spins wheel 'left_wheel' is locked.*unlock it.*axle="
    ):
        gm.NonholonomicSystem.from_urdf(
            path, [gm.RollingWheel("left_wheel"), other], root_joint="planar", lock={"left_wheel_joint": 0.0}
        )
    with pytest.raises(
        gm.ConstraintError,
        match=r"'left_wheel_joint' is a joint.*its link, here 'left_wheel'.*RollingWheel\('left_wheel'\)",
    ):
        gm.NonholonomicSystem.from_urdf(path, [gm.RollingWheel("left_wheel_joint"), other], root_joint="planar")
    copy = tmp_path / "cart.urdf"
    copy.write_text(path.read_text())
    robot = gm.RobotModel.from_urdf(copy, root_joint="planar")
    copy.write_text(path.read_text().replace('radius="0.1"', 'radius="-0.1"'))  # edited after loading
    with pytest.raises(
        gm.ConstraintError, match=r"cylinder radius of link 'left_wheel' must be a finite number > 0, got .*-0.1"
    ):
        gm.RollingWheel("left_wheel").wheel_radius(robot)


def test_axle_and_radius_from_the_urdf(tmp_path):
    path = _robot(
        tmp_path, _wheel("left", 0, 0.2, axis="0 0 1") + _wheel("right", 0, -0.2, axis="0 0 1", radius=0.12), "zaxle"
    )
    robot = gm.RobotModel.from_urdf(path, root_joint="planar")
    np.testing.assert_allclose(gm.RollingWheel("left").wheel_axle(robot), [0, 0, 1])
    assert gm.RollingWheel("right").wheel_radius(robot) == pytest.approx(0.12)
    with pytest.warns(gm.GeomechWarning, match="differs from the axis"):
        gm.RollingWheel("left", axle="y").wheel_axle(robot)
    with pytest.raises(gm.ConstraintError, match="link 'base_link'.*no collision cylinder"):
        gm.RollingWheel("base_link").wheel_radius(robot)
    with pytest.raises(gm.ConstraintError, match="not a revolute or continuous joint"):
        gm.RollingWheel("base_link", radius=0.1).wheel_axle(robot)


def test_velocities_near_d_are_projected_and_far_ones_refused(diff_drive):
    q = diff_drive.configuration_at_pose(0, 0, 0.3)
    good = diff_drive.velocity(q, [0.5, 0.2])
    near_d = good + 5e-6 * np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    ocp = gm.OptimalControlProblem(diff_drive)
    with pytest.warns(gm.GeomechWarning, match="off D"):
        z = ocp.state(q, qdot=near_d)
    np.testing.assert_allclose(z[8:10], diff_drive.coefficient_map(q) @ diff_drive.project_velocity(q, near_d))
    np.testing.assert_allclose(z[8:10], [0.5, 0.2], atol=1e-5)
    with pytest.raises(gm.ConstraintError, match=r"not in D.*project_velocity"):
        ocp.state(q, qdot=good + np.array([0.0, 0.3, 0.0, 0.0, 0.0]))


def test_lock_and_package_dirs_are_checked(tmp_path):
    path = gm.models.model_path("diff_drive.urdf")
    locked = gm.RobotModel.from_urdf(path, root_joint="planar", lock={"left_wheel_joint": 0.3})
    assert (locked.nq, locked.nv) == (6, 4)
    with pytest.raises(gm.GeomechInputError, match="no joint named 'arm'"):
        gm.RobotModel.from_urdf(path, root_joint="planar", lock={"arm": 0.0})
    with pytest.raises(gm.GeomechInputError, match="package_dirs.*not a folder"):
        gm.RobotModel.from_urdf(path, root_joint="planar", package_dirs=[tmp_path / "nowhere"])
