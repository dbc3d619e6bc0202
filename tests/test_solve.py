"""gm.solve: the direct method and shooting on the same problem, one result type, bounds in both."""

import casadi as ca
import numpy as np
import pytest
from test_actuators import HALF_TRACK, R
from test_actuators import car as make_car
from test_actuators import cart as make_cart

import geomech as gm
from geomech.errors import CostError, GeomechInputError
from geomech.saturation import saturated_control


def bounded_cart(limit=1.0):
    """The cart with wheel torques of at most ``limit`` N m (no state bounds: its URDF has none)."""
    closed = lambda q: ca.DM([[1, 0], [0, 0], [0, 1], [1 / R, -HALF_TRACK / R], [1 / R, HALF_TRACK / R]])  # noqa: E731
    return gm.NonholonomicSystem.from_urdf(
        gm.models.model_path("diff_drive.urdf"),
        [gm.RollingWheel("left_wheel", radius=R), gm.RollingWheel("right_wheel", radius=R)],
        closed,
        root_joint="planar",
        on_redundant="drop",
        actuators=[gm.JointTorque("left_wheel_joint", limit=limit), gm.JointTorque("right_wheel_joint", limit=limit)],
    )


def turn(system, T=2.0):
    ocp = gm.OptimalControlProblem(system)
    return gm.BoundaryValueProblem(
        ocp,
        (system.neutral(), np.zeros(2)),
        (system.configuration_at_pose(1.0, 0.5, 0.6), np.zeros(2)),
        T,
        free="all but the base",
    )


@pytest.fixture(scope="module")
def both():
    bvp = turn(bounded_cart())
    return bvp, gm.solve(bvp, h=0.1, solver="direct"), gm.solve(bvp, h=0.1, solver="shooting", backend="python")


def test_direct_and_shooting_agree_on_a_bounded_problem(both):
    """Torques of at most 1 N m, which the unbounded optimum exceeds (1.35 N m): both solvers
    hold them, both find them active, and the solutions agree to the discretization error (the
    costs differ by their quadratures, O(h^2)); the trajectories even agree to the smoothing's
    O(eps) (the two discretizations are the same discrete Pontryagin problem)."""
    bvp, direct, shot = both
    assert direct.success and shot.success, (direct.message, shot.message)
    assert isinstance(direct, gm.Solution) and isinstance(shot, gm.Solution)
    assert (direct.solver, shot.solver) == ("direct", "shooting")
    assert direct.max_bound_violation < 1e-7 and shot.max_bound_violation == 0.0
    assert direct.active_bounds == shot.active_bounds and len(direct.active_bounds) == 2
    assert abs(direct.cost - shot.cost) / direct.cost < 0.1 * 0.1**2
    assert np.abs(direct.trajectory.q - shot.trajectory.q).max() < 1e-6
    t = np.linspace(0, bvp.T, 41)
    assert np.abs(direct.control(t) - shot.control(t)).max() < 0.2  # piecewise-constant against nodal inputs
    unbounded = gm.solve(turn(bounded_cart(10.0)), h=0.1, solver="direct")
    assert np.abs(unbounded.u).max() > 1.3 and unbounded.cost < direct.cost


def test_auto_says_which_solver_ran(both):
    _, _, shot = both
    bvp = turn(bounded_cart())
    auto = gm.solve(bvp, h=0.1, backend="python")
    assert auto.solver == "shooting" and auto.message.startswith("solver 'auto' ran shooting")
    assert auto.cost == pytest.approx(shot.cost, rel=1e-10)
    car = make_car()
    ocp = gm.OptimalControlProblem(car)
    park = gm.BoundaryValueProblem(
        ocp, (car.configuration([0, 0, 0, 0]), np.zeros(2)), (car.configuration([0, 2, 0, 0]), np.zeros(2)), 30.0
    )
    chosen = gm.solve(park, h=1.0)
    assert chosen.solver == "direct" and chosen.success
    assert "the state bounds" in chosen.message and "steer position" in chosen.message


def test_bad_input_is_refused_before_any_work():
    car = make_car()
    ocp = gm.OptimalControlProblem(car)
    park = gm.BoundaryValueProblem(
        ocp, (car.configuration([0, 0, 0, 0]), np.zeros(2)), (car.configuration([0, 2, 0, 0]), np.zeros(2)), 30.0
    )
    with pytest.raises(GeomechInputError, match="shooting cannot hold the state bounds"):
        gm.solve(park, h=1.0, solver="shooting")
    with pytest.raises(GeomechInputError, match="chart midpoint map"):
        gm.solve(park, method="rk4", h=1.0, solver="direct")
    with pytest.raises(GeomechInputError, match="solver must be one of"):
        gm.solve(park, h=1.0, solver="ipopt")
    with pytest.raises(GeomechInputError, match="options of shooting"):
        gm.solve(park, h=1.0, solver="direct", segments=2)
    outside = gm.BoundaryValueProblem(
        ocp, (car.configuration([0, 0, 0, 0.9]), np.zeros(2)), (car.configuration([0, 2, 0, 0]), np.zeros(2)), 30.0
    )
    with pytest.raises(GeomechInputError, match="start: steer has position 0.9 rad"):
        gm.solve(outside, h=1.0)


def test_the_smoothed_saturation():
    """u*_eps tends to the clipped control as eps -> 0, stays strictly inside the bounds, and is
    exactly dH_u/dsigma (shooting's flow is Hamiltonian); unbounded inputs stay linear."""
    sigma = ca.SX.sym("sigma", 3)
    W, lo, hi = np.array([2.0, 0.5, 1.0]), np.array([-1.0, 0.0, -np.inf]), np.array([3.0, 2.0, np.inf])
    values = np.linspace(-12, 12, 97)
    for eps, within in ((1e-2, 6e-3), (1e-4, 6e-5)):
        u, H = saturated_control(sigma, W, lo, hi, eps)
        fn = ca.Function("u", [sigma], [u, ca.gradient(H, sigma)])
        for s in values:
            point = np.array([s, s, s])
            uu, dH = (np.array(v).ravel() for v in fn(point))
            np.testing.assert_allclose(dH, uu, rtol=1e-12, atol=1e-12)
            clipped = np.clip(point / W, lo, hi)
            assert np.abs(uu - clipped).max() <= within * 2.0
            assert lo[0] < uu[0] < hi[0] and lo[1] < uu[1] < hi[1]
            assert uu[2] == pytest.approx(s)


def test_smoothing_needs_bounds_and_the_default_cost():
    free = bounded_cart()
    with pytest.raises(CostError, match="bound_smoothing must be a finite number > 0"):
        gm.OptimalControlProblem(free, bound_smoothing=0.0)
    with pytest.raises(CostError, match="diagonal W"):
        gm.OptimalControlProblem(free, weights=[[2.0, 0.5], [0.5, 1.0]], bound_smoothing=1e-3)
    with pytest.raises(CostError, match="has none"):
        gm.OptimalControlProblem(make_cart(), bound_smoothing=1e-3)  # torques without limits
    with pytest.raises(CostError, match="either cost= or weights=|bound_smoothing needs the default cost"):
        gm.OptimalControlProblem(free, cost=lambda q, y, u: ca.dot(u, u), bound_smoothing=1e-3)
