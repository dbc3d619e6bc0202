"""The casadi translation of Pinocchio models against Pinocchio's numeric algorithms."""

import numpy as np
import pinocchio as pin
import pytest

import geomech as gm
from geomech.model import RobotModel

from conftest import random_chain_model


def _models():
    sleigh = gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3).robot
    sleigh_se2 = gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3, root="planar").robot
    disk = gm.models.rolling_disk(m=1.3, r=0.4).robot
    chain = RobotModel(random_chain_model())
    tree = RobotModel(random_chain_model(seed=5, lie_groups=True))
    cart = gm.models.diff_drive().robot
    suslov = gm.models.suslov().robot
    return {
        "sleigh": sleigh,
        "sleigh_se2": sleigh_se2,
        "disk": disk,
        "chain": chain,
        "lie_tree": tree,
        "diff_drive": cart,
        "suslov": suslov,
    }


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
            worst["placement"] = max(
                worst["placement"], np.abs(robot.frame_placement(q, frame) - data.oMf[fid].homogeneous).max()
            )
            for ref, pin_ref in (
                ("local", pin.LOCAL),
                ("world", pin.WORLD),
                ("local_world_aligned", pin.LOCAL_WORLD_ALIGNED),
            ):
                J = pin.getFrameJacobian(model, data, fid, pin_ref)
                worst["jacobian"] = max(worst["jacobian"], np.abs(robot.frame_jacobian(q, frame, ref) - J).max())
    assert max(worst.values()) < 1e-12, worst


@pytest.mark.parametrize("name", sorted(MODELS))
def test_inverse_dynamics_matches_pinocchios_rnea(name):
    """The symbolic Newton-Euler recursion (Hamel's drift is built on it) against Pinocchio's rnea,
    on every joint type, with gravity."""
    import casadi as ca

    robot = MODELS[name]
    model = robot.model
    data = model.createData()
    v, a = ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    tau = ca.Function("tau", [robot.q, v, a], [robot.inverse_dynamics_expr(v, a)])
    rng = np.random.default_rng(12)
    worst, size = 0.0, 0.0
    for _ in range(20):
        q = robot.random_configuration(rng, scale=2.0)
        vs, as_ = rng.standard_normal(robot.nv), rng.standard_normal(robot.nv)
        expected = pin.rnea(model, data, q, vs, as_)
        worst = max(worst, np.abs(np.array(tau(q, vs, as_)).ravel() - expected).max())
        size = max(size, np.abs(expected).max())
    assert worst < 1e-12 * max(1.0, size), (worst, size)


def test_the_lie_tree_has_every_joint_type():
    kinds = {j.kind for j in MODELS["lie_tree"].joints}
    assert kinds == {"prismatic", "revolute", "continuous", "planar", "spherical", "free_flyer"}
    shortnames = {MODELS["lie_tree"].model.joints[i].shortname() for i in range(1, MODELS["lie_tree"].model.njoints)}
    assert {"JointModelRevoluteUnboundedUnaligned", "JointModelRUBX", "JointModelFreeFlyer"} <= shortnames


def _jr_finite_difference(model, q, v):
    """``Jr(q, v)`` from Pinocchio's integrate and difference by central differences with
    Richardson extrapolation (accurate to about 1e-12 here)."""
    qv = pin.integrate(model, q, v)

    def central(eps):
        J = np.zeros((model.nv, model.nv))
        for i in range(model.nv):
            d = np.zeros(model.nv)
            d[i] = eps
            J[:, i] = (
                pin.difference(model, qv, pin.integrate(model, q, v + d))
                - pin.difference(model, qv, pin.integrate(model, q, v - d))
            ) / (2 * eps)
        return J

    return (4 * central(1e-4) - central(2e-4)) / 3


def _same_configuration(model, a, b):
    """Quaternions q and -q are one rotation: compare configurations through Pinocchio."""
    return np.abs(pin.difference(model, a, b)).max()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_group_operations_match_pinocchio(name):
    """integrate, difference and Jr = dIntegrate(ARG1) against Pinocchio, at random q and v (large
    and small v: the Taylor branches near 0 and the closed forms away from it)."""
    robot = MODELS[name]
    model, space = robot.model, robot.space
    rng = np.random.default_rng(7)
    worst = {"integrate": 0.0, "difference": 0.0, "Jr": 0.0, "round trip": 0.0, "tangent": 0.0}
    for trial in range(40):
        q, q1 = robot.random_configuration(rng), robot.random_configuration(rng)
        v = rng.standard_normal(model.nv) * (1e-3, 0.3, 2.0)[trial % 3]
        worst["integrate"] = max(
            worst["integrate"], _same_configuration(model, space.integrate(q, v), pin.integrate(model, q, v))
        )
        worst["difference"] = max(
            worst["difference"], np.abs(space.difference(q, q1) - pin.difference(model, q, q1)).max()
        )
        if trial % 3:
            worst["Jr"] = max(worst["Jr"], np.abs(space.jr(q, v) - pin.dIntegrate(model, q, v, pin.ARG1)).max())
        else:  # small v: Pinocchio's SE(3) dIntegrate truncates its series there (3.6e-9 off at |w| ~ 1e-3)
            worst["Jr"] = max(worst["Jr"], 0.01 * np.abs(space.jr(q, v) - _jr_finite_difference(model, q, v)).max())
        small = v / max(1.0, np.abs(v).max())
        worst["round trip"] = max(
            worst["round trip"], np.abs(space.difference(q, space.integrate(q, small)) - small).max()
        )
    assert max(worst.values()) < 1e-12, worst


def test_tangent_map_is_the_derivative_of_integrate():
    robot = MODELS["lie_tree"]
    import casadi as ca

    q = ca.SX.sym("q", robot.nq)
    T = ca.Function("T", [q], [robot.space.tangent_expr(q)])
    rng = np.random.default_rng(2)
    qv = robot.random_configuration(rng)
    v = rng.standard_normal(robot.nv)
    eps = 1e-6
    fd = (robot.space.integrate(qv, eps * v) - robot.space.integrate(qv, -eps * v)) / (2 * eps)
    np.testing.assert_allclose(np.array(T(qv)) @ v, fd, atol=1e-8)


def test_configurations_are_checked_and_built_from_coordinates():
    robot = MODELS["lie_tree"]
    space = robot.space
    q = space.neutral()
    np.testing.assert_array_equal(q, pin.neutral(robot.model))
    assert space.check(q).shape == (robot.nq,)
    with pytest.raises(gm.GeomechInputError, match=rf"nq = {robot.nq}.*nv = {robot.nv} entries"):
        space.check(np.zeros(robot.nv))
    bad = q.copy()
    bad[3:7] *= 1.001  # the free-flyer's quaternion
    with pytest.raises(gm.GeomechInputError, match="quaternion of joint 'j0'.*norm 1.001"):
        space.check(bad)
    # coordinates with angles: planar (x, y, th) -> (x, y, cos, sin); a rotation vector -> quaternion
    cart = MODELS["diff_drive"]
    qc = cart.space.from_coordinates([1.0, 2.0, np.pi / 2, 0.3, -0.4])
    np.testing.assert_allclose(
        qc, [1.0, 2.0, 0.0, 1.0, np.cos(0.3), np.sin(0.3), np.cos(0.4), -np.sin(0.4)], atol=1e-15
    )
    ball = MODELS["suslov"]
    r = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(
        ball.space.from_coordinates(r), pin.integrate(ball.model, pin.neutral(ball.model), r), atol=1e-15
    )


def test_potential_is_not_trivial_for_the_chain():
    # guards the V(q) comparison above against a model where V is constant
    robot = MODELS["chain"]
    rng = np.random.default_rng(0)
    values = [robot.potential(robot.random_configuration(rng)) for _ in range(5)]
    assert np.ptp(values) > 1e-3


@pytest.mark.parametrize(
    "joint, label",
    [
        (pin.JointModelSphericalZYX(), "JointModelSphericalZYX"),
        (pin.JointModelTranslation(), "JointModelTranslation"),
        (pin.JointModelHZ(), "JointModelHZ"),
    ],
)
def test_unsupported_joint_is_refused_by_name(joint, label):
    model = pin.Model()
    model.addJoint(0, joint, pin.SE3.Identity(), "odd_joint")
    with pytest.raises(gm.UnsupportedJointError, match="odd_joint") as info:
        RobotModel(model)
    assert "not support" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_continuous_urdf_joint_and_planar_root_load(tmp_path):
    text = gm.models.model_path("chaplygin_sleigh.urdf").read_text()
    path = tmp_path / "continuous.urdf"
    path.write_text(text.replace('type="revolute"', 'type="continuous"'))
    robot = RobotModel.from_urdf(path)
    assert (robot.nq, robot.nv) == (4, 3) and robot.joints[2].kind == "continuous"
    planar = RobotModel.from_urdf(gm.models.model_path("diff_drive.urdf"), root_joint="planar")
    assert (planar.nq, planar.nv) == (8, 5)
    free = RobotModel.from_urdf(gm.models.model_path("diff_drive.urdf"), root_joint="free-flyer")
    assert (free.nq, free.nv) == (11, 8)
    with pytest.raises(gm.GeomechInputError, match="root_joint must be"):
        RobotModel.from_urdf(path, root_joint="floating")


def test_bad_inertias_are_refused_naming_the_link(tmp_path):
    text = gm.models.model_path("chaplygin_sleigh.urdf").read_text()
    for old, new, what in (
        ('<mass value="1.0"/>', '<mass value="-1"/>', "<inertial/mass value=.-1.>: must be >= 0"),
        ('izz="1.0"', 'izz="3.0"', "triangle inequality"),
        ('ixx="0.5"', 'ixx="-0.5"', "triangle inequality|>= 0"),
    ):
        path = tmp_path / "bad_inertia.urdf"
        path.write_text(text.replace(old, new))
        with pytest.raises(gm.GeomechInputError, match=f"link.*body.*({what})"):
            RobotModel.from_urdf(path)


_WHEELED = """<robot name="w">
  <link name="base"><inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="2.0"/>
    <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="wheel"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.02" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><cylinder radius="0.1" length="0.04"/></geometry></collision>
    <visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="wheel"/>
    <origin xyz="0 0.2 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/><dynamics damping="0.1"/></joint>
  <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="lift" type="prismatic"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.3" effort="10" velocity="1"/></joint>
</robot>"""


@pytest.mark.parametrize(
    "old, new, named",
    [
        (
            '<mass value="2.0"/>',
            '<mass value="1O.0"/>',
            "link 'base' <inertial/mass value=\"1O.0\">: '1O.0' is not a number",
        ),
        (
            '<mass value="2.0"/>',
            '<mass value="inf"/>',
            "link 'base' <inertial/mass value=\"inf\">: 'inf' is not a finite number",
        ),
        ('<mass value="2.0"/>', '<mass value="nan"/>', "link 'base' <inertial/mass .*'nan' is not a finite number"),
        ('<mass value="2.0"/>', "<mass/>", "link 'base' <inertial/mass> has no value="),
        ('ixx="0.01" iyy="0.02"', 'ixx="O.01" iyy="0.02"', "link 'wheel' <inertial/inertia ixx=\"O.01\">"),
        (
            '<origin xyz="0 0 0.1" rpy="0 0 0"/>',
            '<origin xyz="0 0 0.1" rpy="0 0"/>',
            "link 'base' <inertial/origin rpy=\"0 0\">: has 2 entries, 3 expected",
        ),
        ('xyz="0 0.2 0.1"', 'xyz="0 0,2 0.1"', "joint 'spin' <origin xyz=.*'0,2' is not a number"),
        ('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', "joint 'spin' <axis xyz=\"0 0 0\">: must not be all zero"),
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 z"/>', "joint 'lift' <axis xyz=\"0 0 z\">"),
        ('effort="10"', 'effort="ten"', "joint 'lift' <limit effort=\"ten\">"),
        ('upper="0.3"', 'upper="1e999"', "joint 'lift' <limit upper=\"1e999\">: is out of the floating-point range"),
        ('damping="0.1"', 'damping="0.1.0"', "joint 'spin' <dynamics damping="),
        ('radius="0.1"', 'radius="-0.1"', "link 'wheel' <collision/geometry/cylinder radius=\"-0.1\">: must be > 0"),
        ('length="0.04"', 'length="x"', "link 'wheel' <collision/geometry/cylinder length=\"x\">"),
        ('size="0.1 0.1 0.1"', 'size="0.1 0.1"', "link 'wheel' <visual/geometry/box size="),
    ],
)
def test_every_unusable_urdf_number_is_named(tmp_path, capfd, old, new, named):
    """Numbers urdfdom would skip (dropping the element: a typo in a mass left the link massless)
    or misread are refused before Pinocchio parses the file, naming the link or joint, the element
    and the attribute; nothing of urdfdom's reaches stderr."""
    assert old in _WHEELED
    path = tmp_path / "w.urdf"
    path.write_text(_WHEELED.replace(old, new))
    with pytest.raises(gm.ModelFileError, match=named):
        RobotModel.from_urdf(path, root_joint="planar")
    assert capfd.readouterr().err == ""
    path.write_text(_WHEELED)  # the file as written is fine
    assert RobotModel.from_urdf(path, root_joint="planar").nv == 5


def test_only_the_robots_own_links_and_joints_are_read(tmp_path):
    """<transmission> and <gazebo> elements hold <joint> and <link> elements of their own, which
    urdfdom ignores: so does the check (a nested <link> counted as a second root before)."""
    extra = (
        '<transmission name="t"><joint name="spin"><hardwareInterface>E</hardwareInterface></joint>'
        '<actuator name="motor"><mechanicalReduction>1</mechanicalReduction></actuator></transmission>'
        '<gazebo><plugin name="p" filename="x.so"><link name="ghost"/><joint name="ghost_joint">'
        '<axis xyz="0 0 0"/></joint></plugin></gazebo></robot>'
    )
    path = tmp_path / "w.urdf"
    path.write_text(_WHEELED.replace("</robot>", extra))
    assert RobotModel.from_urdf(path, root_joint="planar").nv == 5


def test_urdfdom_messages_go_into_the_error_not_to_stderr(tmp_path, capfd):
    path = tmp_path / "nolimit.urdf"
    path.write_text(_WHEELED.replace('<limit lower="0" upper="0.3" effort="10" velocity="1"/>', ""))
    with pytest.raises(gm.ModelFileError, match="could not parse URDF.*lift.*limits") as info:
        RobotModel.from_urdf(path)
    err = capfd.readouterr().err
    assert "Error" not in err and ".cpp" not in err, err
    assert "at line" not in str(info.value)


def test_mimic_joints_are_refused_unless_locked(tmp_path):
    """A <mimic> joint would be an independent degree of freedom (Pinocchio's default): refused,
    naming it, its leader and the lock that makes the model usable."""
    path = tmp_path / "mimic.urdf"
    path.write_text(_WHEELED.replace('<dynamics damping="0.1"/>', '<mimic joint="lift" multiplier="2" offset="0.1"/>'))
    with pytest.raises(gm.ModelFileError, match=r"joint\(s\), 'spin' = 2 'lift' \+ 0.1.*lock=\{'spin': 0.0\}"):
        RobotModel.from_urdf(path, root_joint="planar")
    robot = RobotModel.from_urdf(path, root_joint="planar", lock={"spin": 0.0})
    assert [j.name for j in robot.joints] == ["root_joint", "lift"]


def test_a_zero_joint_axis_is_named(tmp_path):
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRevoluteUnaligned(np.zeros(3)), pin.SE3.Identity(), "hinge")
    model.appendBodyToJoint(joint, pin.Inertia.FromBox(1.0, 0.1, 0.2, 0.3), pin.SE3.Identity())
    with pytest.raises(gm.GeomechInputError, match=r"joint 'hinge'.*axis \[0.0, 0.0, 0.0\].*non-zero axis"):
        RobotModel(model)


def test_memory_exhaustion_in_casadi_is_a_named_error(monkeypatch):
    """casadi's std::bad_alloc (a RuntimeError) and MemoryError while the expressions are built
    become ModelTooLargeError, with the model's size and what to try; other errors pass through."""
    import geomech.model as model_module

    def exhausted(*args):
        raise RuntimeError("Error in Function::Function for 'M' [SXFunction]: std::bad_alloc")

    model = random_chain_model()
    monkeypatch.setattr(model_module.RobotModel, "_mass_matrix", exhausted)
    with pytest.raises(gm.ModelTooLargeError, match=r"out of memory while translating.*\(8 velocities\).*lock="):
        RobotModel(model)
    monkeypatch.setattr(model_module.RobotModel, "_mass_matrix", lambda self: (_ for _ in ()).throw(MemoryError()))
    with pytest.raises(gm.ModelTooLargeError):
        RobotModel(model)
    monkeypatch.setattr(
        model_module.RobotModel, "_mass_matrix", lambda self: (_ for _ in ()).throw(RuntimeError("other"))
    )
    with pytest.raises(RuntimeError, match="other"):
        RobotModel(model)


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
    with pytest.raises(ValueError, match=r"nq = 3 entries"):
        robot.mass_matrix([0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        robot.mass_matrix([0.0, np.nan, 1.0])


def test_a_cyclic_urdf_is_named_as_such(tmp_path):
    path = tmp_path / "cyclic.urdf"
    path.write_text(
        '<robot name="cyc"><link name="a"/><link name="b"/>'
        '<joint name="j1" type="continuous"><parent link="a"/><child link="b"/></joint>'
        '<joint name="j2" type="continuous"><parent link="b"/><child link="a"/></joint></robot>'
    )
    with pytest.raises(gm.ModelFileError, match="not a tree: its joints form a cycle") as info:
        RobotModel.from_urdf(path)
    assert "\n" not in str(info.value) and "model.cpp" not in str(info.value)
