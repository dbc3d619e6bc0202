"""Actuators (physical inputs), the costs they give and the limits read from the URDF."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import geomech as gm
from geomech import testing
from geomech.errors import CostError, GeomechInputError

from conftest import random_chain_model

R, HALF_TRACK = 0.1, 0.2
CAR = gm.models.model_path("parallel_park_car.urdf")


def cart(basis="closed-form", actuators=True, **kwargs):
    """The two-wheel cart of models/diff_drive.urdf with torques on both wheels."""
    closed = lambda q: ca.DM([[1, 0], [0, 0], [0, 1], [1 / R, -HALF_TRACK / R], [1 / R, HALF_TRACK / R]])  # noqa: E731
    return gm.NonholonomicSystem.from_urdf(
        gm.models.model_path("diff_drive.urdf"),
        [gm.RollingWheel("left_wheel", radius=R), gm.RollingWheel("right_wheel", radius=R)],
        closed if basis == "closed-form" else None,
        root_joint="planar",
        on_redundant="drop",
        actuators=[gm.JointTorque("left_wheel_joint"), gm.JointTorque("right_wheel_joint")] if actuators else None,
        **kwargs,
    )


def car(**kwargs):
    """opty's parallel-parking car: propulsion at the rear axle, a steering torque."""
    kwargs.setdefault("actuators", [gm.FrameForce("rear_axle", "x", limit=300), gm.JointTorque("steer")])
    return gm.NonholonomicSystem.from_urdf(
        CAR, [gm.KnifeEdge("rear_axle", "y"), gm.KnifeEdge("front_wheel", "y")], root_joint="planar", **kwargs
    )


@pytest.fixture(scope="module")
def carts():
    return cart("closed-form"), cart("automatic")


def test_input_matrix_agrees_with_pinocchio(carts):
    """B u = G_D^-1 rho^T S^T u against the projected Lagrange-d'Alembert equations with
    Pinocchio's rnea and the generalized force from its numeric frame Jacobians."""
    chain = pin.Model(random_chain_model(seed=5, lie_groups=True))
    frames = [f.name for f in chain.frames if f.name.startswith("f")]
    joints = [chain.names[i] for i in range(1, chain.njoints) if chain.joints[i].nv == 1]
    generic = gm.NonholonomicSystem(
        chain,
        [],
        actuators=[
            gm.FrameForce(frames[3], [0.3, -1.0, 0.5]),
            gm.FrameForce(frames[-1], "z"),
            gm.JointTorque(joints[0]),
            gm.JointTorque(joints[-1]),
        ],
    )
    rng = np.random.default_rng(3)
    for system in (*carts, car(), generic):
        worst = 0.0
        for _ in range(8):
            q = system.random_configuration(rng)
            y, u = rng.standard_normal(system.k), 50 * rng.standard_normal(system.m)
            ydot = system.hamel(q, y, u)
            worst = max(
                worst, np.abs(ydot - testing.hamel_from_rnea(system, q, y, u)).max() / max(1, np.abs(ydot).max())
            )
        assert worst < 1e-10, system.name


def test_inputs_are_the_same_motion_in_every_basis(carts):
    """rho B u (the acceleration the inputs give, in velocity coordinates) and the power do not
    depend on the basis; without actuators (B = I, a force in the basis) they do."""
    closed, automatic = carts
    plain = cart("closed-form", actuators=False), cart("automatic", actuators=False)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = closed.random_configuration(rng)
        v, u = closed.velocity(q, rng.standard_normal(2)), rng.standard_normal(2)
        motions = [s.basis(q) @ s.hamel(q, s.adapted_velocity(q, v), u) for s in (closed, automatic)]
        np.testing.assert_allclose(motions[0], motions[1], rtol=1e-12, atol=1e-12)
        powers = [s.power(q, s.adapted_velocity(q, v), u) for s in (closed, automatic)]
        assert powers[0] == pytest.approx(powers[1], rel=1e-12)
        motions = [s.basis(q) @ s.hamel(q, s.adapted_velocity(q, v), u) for s in plain]
        assert np.abs(motions[0] - motions[1]).max() > 1e-3


def _forward(system):
    ocp = gm.OptimalControlProblem(system)
    bvp = gm.BoundaryValueProblem(
        ocp,
        (system.neutral(), np.zeros(2)),
        (system.configuration_at_pose(1.0, 0.0, 0.0), np.zeros(2)),
        2.0,
        free="all but the base",
    )
    result = gm.shoot(bvp, h=0.1, backend="python")
    assert result.success, result.message
    return result


def test_the_same_maneuver_costs_the_same_in_every_basis(carts):
    """The forward move of the cart with its closed-form and its automatic basis: the same cost
    in (N m)^2 s and the same wheel torques; with B = I the costs differ by a factor of ~200."""
    a, b = (_forward(s) for s in carts)
    assert b.cost == pytest.approx(a.cost, rel=1e-8)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-8 * np.abs(a.u).max())
    assert a.cost > 0.1  # it moved: 1 m in 2 s takes torques of ~0.5 N m
    plain = [_forward(cart(basis, actuators=False)) for basis in ("closed-form", "automatic")]
    assert plain[1].cost > 10 * plain[0].cost


def test_weights_scale_the_default_cost(carts):
    system = carts[0]
    q, y, u = system.neutral(), np.array([0.3, -0.2]), np.array([2.0, -1.0])
    assert gm.OptimalControlProblem(system).cost(q, y, u) == pytest.approx(0.5 * u @ u)
    assert gm.OptimalControlProblem(system, weights=[4.0, 1.0]).cost(q, y, u) == pytest.approx(0.5 * (16 + 1))
    W = np.array([[2.0, 0.5], [0.5, 1.0]])
    assert gm.OptimalControlProblem(system, weights=W).cost(q, y, u) == pytest.approx(0.5 * u @ W @ u)
    for bad in ([1.0, 0.0], [1.0, -1.0], [[1.0, 2.0], [0.0, 1.0]], [1.0], "W", [np.nan, 1.0]):
        with pytest.raises(CostError, match="weights"):
            gm.OptimalControlProblem(system, weights=bad)
    with pytest.raises(CostError, match="either cost= or weights="):
        gm.OptimalControlProblem(system, cost=lambda q, y, u: ca.dot(u, u), weights=[1.0, 1.0])


def test_without_actuators_the_paper_convention_stays(carts):
    system = cart(actuators=False)
    np.testing.assert_array_equal(system.input_matrix(system.neutral()), np.eye(2))
    assert system.actuators == () and not system.limits and system.S is None
    assert carts[0].input_names == ["left_wheel_joint_torque", "right_wheel_joint_torque"]


def test_limits_from_the_urdf():
    """The car's URDF: steering within +-45 deg, 50 N m, 1 rad/s; the propulsion's 300 N from
    its actuator. The cart's continuous wheels have no <limit>: no bounds at all (not zero)."""
    limits = car().limits
    described = {(b.kind, b.name): (b.lower, b.upper, b.source) for b in limits.bounds}
    assert described == {
        ("control", "rear_axle_force"): (-300.0, 300.0, "actuator"),
        ("control", "steer_torque"): (-50.0, 50.0, "URDF"),
        ("velocity", "steer"): (-1.0, 1.0, "URDF"),
        ("position", "steer"): (-np.pi / 4, np.pi / 4, "URDF"),
    }
    system = car()
    assert list(system.limits.position_lower) == [-np.inf] * 4 + [-np.pi / 4]
    assert list(system.limits.control_upper) == [300.0, 50.0]
    assert not cart().limits


def test_absent_urdf_limits_are_absent(tmp_path):
    """What Pinocchio stores without a value (inf, the largest double, urdfdom's lower = upper =
    0, effort = 0) is no bound; a continuous joint's limit bounds its speed and torque only."""
    inertial = '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
    links = "".join(f'<link name="{n}">{inertial}</link>' for n in "abcde")
    joints = [
        ("j_free", "continuous", ""),
        ("j_speed", "continuous", '<limit effort="7" velocity="3"/>'),
        ("j_no_range", "revolute", '<limit effort="5" velocity="2"/>'),
        ("j_zero", "prismatic", '<limit lower="-0.5" upper="0.4" effort="0" velocity="0"/>'),
    ]
    body = "".join(
        f'<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/><axis xyz="0 0 1"/>{lim}</joint>'
        for (n, t, lim), p, c in zip(joints, "abcd", "bcde")
    )
    path = tmp_path / "limits.urdf"
    path.write_text(f'<?xml version="1.0"?><robot name="limits">{links}{body}</robot>')
    system = gm.NonholonomicSystem.from_urdf(path, [], actuators=[gm.JointTorque(n) for n, _, _ in joints])
    described = {(b.kind, b.name): (b.lower, b.upper) for b in system.limits.bounds}
    assert described == {
        ("control", "j_speed_torque"): (-7.0, 7.0),
        ("velocity", "j_speed"): (-3.0, 3.0),
        ("control", "j_no_range_torque"): (-5.0, 5.0),
        ("velocity", "j_no_range"): (-2.0, 2.0),
        ("position", "j_zero"): (-0.5, 0.4),
    }
    assert system.actuators[3].unit == "N" and system.input_names[3] == "j_zero_force"


def test_limits_overridden_per_name_or_off():
    system = car(limits={"steer": (-0.5, 0.5), "steer_torque": 20, "rear_axle_force": (-100, 250)})
    assert list(system.limits.position_upper)[-1] == 0.5 and list(system.limits.control_lower) == [-100.0, -20.0]
    assert system.limits.velocity_upper[-1] == 1.0  # the URDF's, untouched
    system = car(limits={"steer": {"velocity": 2.0, "position": None}, "steer_torque": None})
    assert {(b.kind, b.name) for b in system.limits.bounds} == {("control", "rear_axle_force"), ("velocity", "steer")}
    assert not car(actuators=[gm.FrameForce("rear_axle", "x"), gm.JointTorque("steer")], limits=None).limits
    assert len(cart(actuators=False, limits={"left_wheel_joint": {"velocity": 20}}).limits.bounds) == 1


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: car(actuators=[gm.JointTorque("steering")]), "no joint named 'steering'"),
        (lambda: car(actuators=[gm.JointTorque("root_joint")]), "planar with nv = 3"),
        (lambda: car(actuators=[gm.FrameForce("rear", "x")]), "unknown frame name 'rear'"),
        (lambda: gm.FrameForce("rear_axle", [0.0, 0.0, 0.0]), "zero length"),
        (lambda: gm.FrameForce("rear_axle", "w"), "must be one of"),
        (lambda: gm.FrameForce("rear_axle", "x", limit=0.0), "finite number > 0"),
        (lambda: gm.FrameForce("rear_axle", "x", limit=-3), "finite number > 0"),
        (lambda: gm.FrameForce("rear_axle", "x", limit=np.inf), "finite number > 0"),
        (lambda: gm.JointTorque("steer", limit=(5.0, -5.0)), "lower < upper"),
        (lambda: gm.JointTorque("steer", limit=(-5.0, np.nan)), "finite"),
        (lambda: car(actuators=[gm.JointTorque("steer"), gm.JointTorque("steer")]), "used twice"),
        (lambda: car(actuators=[]), "non-empty list"),
        (lambda: car(actuators=["steer"]), "JointTorque or gm.FrameForce objects"),
        (lambda: car(input_matrix=lambda q: ca.DM.eye(2)), "not both"),
        (lambda: car(limits=None), "limits=None switches every bound off"),
        (lambda: car(limits={"steer": (0.5, -0.5)}), "lower < upper"),
        (lambda: car(limits={"steer": (-np.inf, 0.5)}), "finite"),
        (lambda: car(limits={"stear": (-0.5, 0.5)}), "neither a joint nor an actuator"),
        (lambda: car(limits={"steer": {"speed": 1.0}}), "unknown keys"),
        (lambda: car(limits={"steer_torque": 0.0}), "finite number > 0"),
        (lambda: car(limits={"root_joint": (-1, 1)}), "no position bounds"),
        (lambda: cart(limits={"left_wheel_joint": (-1, 1)}), "continuous, which has no position bounds"),
        (lambda: car(limits="URDF"), "'urdf', None or a mapping"),
    ],
)
def test_bad_actuators_and_limits(make, match):
    with pytest.raises(GeomechInputError, match=match):
        make()
