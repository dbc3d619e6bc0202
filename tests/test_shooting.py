"""Tests of geomech.shooting: the two-point problem on D by single and multiple shooting.

Maneuvers (sleigh m = J = 1, a = 0; rolling disk m = 1, r = 0.5; at rest at both ends), each
solved from p0 = 0 and checked against an independent direct solution (Hermite-Simpson
collocation + IPOPT, geomech.direct, 80 intervals: its cost is exact to ~1e-7 here, far below the
shooting discretisation error). The shooting cost carries the O(h^2) error of the midpoint
method (and of the trapezoidal quadrature of C on its grid); measured at h = 0.05:

    maneuver   direct J     shooting J(h)   J(h)/J - 1   (J(h) - J)/(J(h/2) - J)   Richardson rel.
    forward    3.0000000    3.0075082       2.5e-3       4.003                     6.8e-7
    park       4.3612028    4.3791995       4.1e-3       4.007                     2.4e-6
    u-turn     1.1465142    1.1472417       6.3e-4       4.001                     3.3e-8
    rotate    14.8044066   14.9531007       1.0e-2       4.013                     1.1e-5
    disk turn  9.2527541    9.2759219       2.5e-3       4.005                     9.7e-7

so the tests assert the error ratio between h and h/2 is 4 within 5 % (the difference is the
second-order discretisation error, not a different optimum), the relative difference at h is
below 1.5 %, and the Richardson extrapolation (4 J(h/2) - J(h)) / 3 agrees with the direct cost
to 3e-5 relative.
"""

import math
import threading
import time

import numpy as np
import pytest

import geomech as gm
from geomech import compiled, integrators, shooting
from geomech.direct import solve_direct
from geomech.errors import ConstraintError, GeomechInputError
from geomech.integrate import time_grid
from geomech.shooting import BoundaryValueProblem, ShootingResult, shoot
from geomech.shooting.residual import Shooting

H = 0.05


def turning_guess(T):
    """A direct-method guess that turns and moves: the straight line is a critical point of the
    constraint violation for a sideways move (see tests/test_direct.py)."""

    def guess(t):
        s = t / T
        return (
            [0.0, s, math.sin(math.pi * s)],
            [math.pi / T * math.cos(math.pi * s), math.sin(math.pi * s)],
            [0.0, 0.0],
        )

    return guess


#: name -> (system fixture, goal (q, y), T, guess for the direct method)
MANEUVERS = {
    "forward": ("sleigh", [2.0, 0.0, 0.0, 0.0, 0.0], 2.0, None),
    "park": ("sleigh", [0.0, 1.0, 0.0, 0.0, 0.0], 4.0, turning_guess(4.0)),
    "u-turn": ("sleigh", [0.0, 1.0, math.pi, 0.0, 0.0], 4.0, None),
    "rotate": ("sleigh", [0.0, 0.0, math.pi / 2, 0.0, 0.0], 1.0, None),
    "disk-turn": ("disk", [1.0, 1.0, math.pi / 2, math.pi, 0.0, 0.0], 2.0, None),
}


@pytest.fixture(scope="module")
def problems(paper_ocp):
    disk = gm.OptimalControlProblem(gm.models.rolling_disk(m=1.0, r=0.5))
    ocps = {"sleigh": paper_ocp, "disk": disk}
    return {
        name: BoundaryValueProblem(ocps[system], np.zeros(ocps[system].N), goal, T)
        for name, (system, goal, T, _) in MANEUVERS.items()
    }


@pytest.fixture(scope="module")
def solved(problems):
    """``solved(name, h, segments=1)``: the shooting result from p0 = 0, computed once."""
    cache = {}

    def get(name, h=H, segments=1):
        key = (name, h, segments)
        if key not in cache:
            cache[key] = shoot(problems[name], "midpoint", h=h, segments=segments)
        return cache[key]

    return get


# -- the maneuvers ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", MANEUVERS)
def test_maneuver_converges_from_zero(name, problems, solved):
    bvp, result = problems[name], solved(name)
    assert result.success, result.message
    assert result.residual < 1e-9
    traj = result.trajectory
    N = bvp.ocp.N
    np.testing.assert_allclose(traj.z[0, :N], bvp.start, atol=0)
    assert np.abs(traj.z[-1, :N] - bvp.goal).max() < 1e-9
    np.testing.assert_allclose(traj.t, time_grid(bvp.T, H), atol=1e-14)
    assert result.iterations <= 60
    # p0 solves the problem independently of the solver's bookkeeping: integrating the start with
    # it (the reference Python loop) reaches the goal, and gives the returned trajectory
    again = gm.integrate(bvp.ocp, np.concatenate([bvp.start, result.p0]), bvp.T, H, "midpoint", backend="python")
    assert np.abs(again.z[-1, :N] - bvp.goal).max() < 1e-9
    np.testing.assert_allclose(again.z, traj.z, rtol=0, atol=1e-9)
    assert np.abs(result.boundary_residual).max() <= result.residual < 1e-9


@pytest.mark.parametrize("name", MANEUVERS)
def test_cost_agrees_with_direct_method(name, problems, solved):
    bvp = problems[name]
    guess = MANEUVERS[name][3]
    ocp = bvp.ocp
    direct = solve_direct(ocp.dynamics_fn, ocp.cost_fn, bvp.start, bvp.goal, bvp.T, 80, "hermite-simpson", guess=guess)
    assert direct.success, direct.message
    coarse, fine = solved(name, H), solved(name, H / 2)
    assert fine.success, fine.message
    e1, e2 = coarse.cost - direct.cost, fine.cost - direct.cost
    assert abs(e1) / direct.cost < 0.015
    assert 3.8 < e1 / e2 < 4.2, (e1, e2)  # second order: the gap is the discretisation error
    richardson = (4 * fine.cost - coarse.cost) / 3
    assert abs(richardson - direct.cost) / direct.cost < 3e-5


def test_forward_is_the_double_integrator(solved):
    """Along th = 0 the sleigh is a double integrator: the continuous optimum costs 6 d^2 / T^3
    with d = 2, T = 2, and its costate is affine, p_x constant."""
    result = solved("forward")
    assert abs(result.cost - 3.0) < 3.1 * H**2
    np.testing.assert_allclose(result.trajectory.p_q[:, 0], result.p0[0], rtol=1e-9)
    assert np.abs(result.trajectory.q[:, 1:]).max() < 1e-12  # no sideways motion, no turn


def test_park_leaves_the_symmetric_guess_and_finds_a_mirror_optimum(problems, solved, paper_ocp):
    """p0 = 0 lies between two mirror-image optima (reflection x -> -x, th -> -th): the
    residual's Jacobian there is singular (the sideways row vanishes), shooting leaves it by a
    perturbation, and starting from the reflected costate gives the reflected optimum."""
    bvp = problems["park"]
    problem = Shooting(bvp, integrators.get("midpoint"), 0.1, 1, 1e-15, 50)
    r, J = problem(np.zeros(5))
    assert np.abs(J[1]).max() < 1e-14 and abs(r[1] + 1) < 1e-15
    result = solved("park")
    assert result.perturbations >= 1
    mirror = np.array([-1.0, 1.0, -1.0, -1.0, -1.0])  # (p_x, p_y, p_th, p_z1, p_z2)
    other = shoot(bvp, h=H, p0=mirror * result.p0)
    assert other.success and other.iterations <= 3
    np.testing.assert_allclose(other.p0, mirror * result.p0, atol=1e-9)
    assert abs(other.cost - result.cost) < 1e-10
    # and the two differ: x first goes one way, then the other
    assert np.sign(other.trajectory.q[10, 0]) == -np.sign(result.trajectory.q[10, 0]) != 0


@pytest.mark.parametrize("name, segments", [("u-turn", 4), ("park", 3), ("disk-turn", 2)])
def test_multiple_shooting_solves_the_same_discrete_problem(name, segments, solved):
    single, multiple = solved(name), solved(name, segments=segments)
    assert multiple.success, multiple.message
    assert multiple.residual < 1e-9
    assert abs(multiple.cost - single.cost) < 1e-9  # the same optimum or its mirror image
    np.testing.assert_allclose(multiple.trajectory.t, single.trajectory.t, atol=1e-14)
    assert np.all(np.diff(multiple.trajectory.t) > 0)


def test_grid_with_a_short_last_step(problems):
    """T / h not whole: the last step is shortened, in single and multiple shooting alike."""
    single = shoot(problems["rotate"], h=0.3)
    multiple = shoot(problems["rotate"], h=0.3, segments=3)
    for result in (single, multiple):
        assert result.success, result.message
        np.testing.assert_allclose(result.trajectory.t, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-15)
    assert abs(single.cost - multiple.cost) < 1e-10


# -- the Jacobian ------------------------------------------------------------------------------


def assert_jacobian_is_central_differences(problem, x, eps=1e-6):
    """The residual map's Jacobian at ``x`` against central differences of its residual."""
    _, J = problem(x)
    fd = np.column_stack([(problem(x + eps * e)[0] - problem(x - eps * e)[0]) / (2 * eps) for e in np.eye(x.size)])
    assert np.abs(J - fd).max() < 1e-7 * max(1.0, np.abs(J).max())


@pytest.mark.parametrize("method, segments", [("midpoint", 1), ("midpoint", 3), ("rk4", 2), ("stormer-verlet", 2)])
def test_jacobian_is_the_derivative_of_the_discrete_flow(method, segments, paper_ocp):
    bvp = BoundaryValueProblem(paper_ocp, [0.1, -0.2, 0.3, 0.2, -0.1], [1.0, 0.5, 0.4, 0.0, 0.0], 1.0)
    problem = Shooting(bvp, integrators.get(method), 0.1, segments, 1e-15, 50)
    rng = np.random.default_rng(1)
    x = 0.5 * rng.standard_normal(problem.size)
    assert_jacobian_is_central_differences(problem, x)


def test_jacobian_on_a_lie_group_is_the_derivative_of_the_discrete_flow():
    """The diff drive (SE(2) root, two SO(2) wheels) in two segments: the continuity gaps and the
    boundary go through the space's difference and (+) and their derivatives
    (ConfigurationSpace.difference_derivatives, integrate_derivative)."""
    system = gm.models.diff_drive()
    ocp = gm.OptimalControlProblem(system)
    start = (system.configuration([0.1, -0.2, 0.3, 0.5, -0.4]), [0.2, -0.1])
    goal = (system.configuration([1.0, 0.5, 2.9, 3.0, 1.0]), [0.0, 0.0])
    problem = Shooting(
        BoundaryValueProblem(ocp, start, goal, 1.0), integrators.get("midpoint"), 0.1, 2, 1e-15, 50, "python"
    )
    rng = np.random.default_rng(2)
    x = 0.3 * rng.standard_normal(problem.size)
    assert_jacobian_is_central_differences(problem, x)
    space, eps = system.space, 1e-6
    q0, q1 = system.random_configuration(3), system.random_configuration(4)
    d, d0, d1 = space.difference_derivatives(q0, q1)
    np.testing.assert_allclose(d, space.difference(q0, q1), atol=1e-15)
    moved, dv = space.integrate_derivative(q0, d)
    np.testing.assert_allclose(moved, q1, atol=1e-12)
    v = 0.1 * rng.standard_normal(system.nv)
    fd_v = np.column_stack(
        [(space.integrate(q0, v + eps * e) - space.integrate(q0, v - eps * e)) / (2 * eps) for e in np.eye(system.nv)]
    )
    np.testing.assert_allclose(space.integrate_derivative(q0, v)[1], fd_v, atol=1e-8)
    # along a tangent direction of q1: d difference(q0, q1 (+) w) / dw = d1 T(q1)
    fd_1 = np.column_stack(
        [
            (space.difference(q0, space.integrate(q1, eps * e)) - space.difference(q0, space.integrate(q1, -eps * e)))
            / (2 * eps)
            for e in np.eye(system.nv)
        ]
    )
    np.testing.assert_allclose(d1 @ space.integrate_derivative(q1, np.zeros(system.nv))[1], fd_1, atol=1e-8)


@pytest.mark.parametrize("method", ["rk4", "stormer-verlet", "gauss2"])
def test_other_integrators(method, problems):
    result = shoot(problems["forward"], method, h=0.1)
    assert result.success, result.message
    assert result.method == method
    assert abs(result.cost - 3.0) < 0.05


# -- continuation and failures -----------------------------------------------------------------


def test_continuation_in_T_rescues_a_short_horizon(paper_ocp):
    """Parking in T = 0.5 needs costates ~1000 times those of T = 4: the perturbations do not
    reach them, the continuation in T does. The discrete problem on T = 0.5 with h = 0.025 is
    the time-scaled one on T = 4 with h = 0.2: costates scale by (4 / 0.5)^(3, 2), cost by 8^3."""
    goal = [0.0, 1.0, 0.0, 0.0, 0.0]
    short = BoundaryValueProblem(paper_ocp, np.zeros(5), goal, 0.5)
    direct = shoot(short, h=0.025, continuation=False)
    assert not direct.success and "FAILED" in direct.message
    result = shoot(short, h=0.025)
    assert result.success, result.message
    assert result.continuation_steps > 0 and "continuation in T" in result.message
    assert result.residual < 1e-9
    long = shoot(BoundaryValueProblem(paper_ocp, np.zeros(5), goal, 4.0), h=0.2)
    assert long.success
    scale = np.array([8.0**3] * 3 + [8.0**2] * 2)
    mirror = np.array([-1.0, 1.0, -1.0, -1.0, -1.0])
    assert np.allclose(result.p0, scale * long.p0, rtol=1e-8) or np.allclose(
        result.p0, scale * mirror * long.p0, rtol=1e-8
    )
    assert abs(result.cost / 8.0**3 - long.cost) < 1e-9 * long.cost


def test_the_tolerance_is_relative_to_the_problem_scale(paper_ocp):
    """A goal 1e6 m away is met to tol relative (the round-off of its positions is ~1e-10 m, so an
    absolute 1e-11 was out of reach): the same double integrator as the 2 m forward move."""
    far = BoundaryValueProblem(paper_ocp, np.zeros(5), [1e6, 0.0, 0.0, 0.0, 0.0], 2.0)
    result = shoot(far, h=0.05)
    assert far.scale == 1e6 and result.success, result.message
    assert result.residual <= 1e-11 * 1e6  # the solve's own test; success allows the flow's round-off too
    assert result.tolerance == max(1e-11 * 1e6, 1e-9 * np.abs(result.trajectory.z).max())
    near = shoot(BoundaryValueProblem(paper_ocp, np.zeros(5), [2.0, 0.0, 0.0, 0.0, 0.0], 2.0), h=0.05)
    assert near.tolerance == max(1e-11 * 2.0, 1e-9 * max(1.0, np.abs(near.trajectory.z).max()))
    assert abs(result.cost / near.cost - (1e6 / 2.0) ** 2) < 1e-9 * (1e6 / 2.0) ** 2  # cost ~ distance^2


def test_a_badly_scaled_problem_is_solved_with_scaled_unknowns(paper_ocp):
    """A 1 m move in T = 1000 (costates ~1e-8, the Jacobian's columns from 5e5 to 2e8): the direct
    solve stalls, the retry with the unknowns scaled by the columns converges, and its solution is
    the time-scaled solution of the same move in T = 1 (exact for rest to rest, step h scaled too)."""
    from geomech.shooting.continuation import time_scaled_costates

    slow = shoot(BoundaryValueProblem(paper_ocp, np.zeros(5), [1.0, 0.0, 0.0, 0.0, 0.0], 1000.0), h=10.0)
    assert slow.success and "badly scaled" in slow.message, slow.message
    quick = shoot(BoundaryValueProblem(paper_ocp, np.zeros(5), [1.0, 0.0, 0.0, 0.0, 0.0], 1.0), h=0.01)
    expected = time_scaled_costates(quick.p0, paper_ocp.nv, 1000.0)
    np.testing.assert_allclose(slow.p0, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


@pytest.mark.parametrize(
    "tol, match",
    [
        (1.0, "not small against the problem's scale"),
        (1e308, "not small"),
        (2e-3, "give tol <= 0.001"),
        (1e-16, "below the round-off"),
        (0.0, "tol must be a finite number > 0"),
    ],
)
def test_tolerances_outside_their_range_are_refused(problems, tol, match):
    with pytest.raises(GeomechInputError, match=match):
        shoot(problems["forward"], h=0.1, tol=tol)


def test_a_fixed_goal_of_a_continuous_joint_is_taken_modulo_2_pi():
    """The diff drive's own end state (wheels turned about four times) as a fixed goal fails, and
    the message says why (the wheel angles are compared modulo 2 pi) and points to free=; freed,
    the wheels' transversality condition gives the same maneuver a solution."""
    system = gm.models.diff_drive()
    ocp = gm.OptimalControlProblem(system)
    q0 = system.configuration([0.0, 0.0, 0.0, 0.0, 0.0])
    run = gm.integrate(ocp, ocp.state(q0, y=[0.0, 0.0], p_q=[-1.0, 0.0, 0.5, 0.0, 0.0], p_y=[2.0, 0.5]), 2.0, 0.05)
    end = run.z[-1]
    goal = (end[: system.nq], end[system.nq : system.nq + system.k])
    fixed = shoot(BoundaryValueProblem(ocp, (q0, np.zeros(2)), goal, 2.0), h=0.05)
    assert not fixed.success
    assert "modulo 2 pi" in fixed.message and "free = ['left_wheel_joint', 'right_wheel_joint']" in fixed.message
    freed = shoot(BoundaryValueProblem(ocp, (q0, np.zeros(2)), goal, 2.0, free="all but the base"), h=0.05)
    assert freed.success, freed.message


def test_failure_to_converge_is_a_result(problems):
    result = shoot(problems["park"], h=0.1, max_iter=5, continuation=False)
    assert isinstance(result, ShootingResult)
    assert not result.success
    assert result.message.startswith("FAILED") and "5 iterations" in result.message
    assert np.isfinite(result.residual) and result.residual > 0.5  # the best found, reported
    assert result.trajectory is not None
    assert abs(np.abs(result.boundary_residual).max() - result.residual) < 1e-12


def test_non_finite_flow_is_a_result(problems):
    result = shoot(problems["forward"], h=0.1, p0=[1e150] * 5)
    assert not result.success
    assert "flow from the initial guess fails" in result.message
    assert result.trajectory is None and result.residual == np.inf
    assert np.isnan(result.cost) and result.u.shape == (0, 2)


def test_result_api(solved, problems):
    result = solved("forward")
    traj = result.trajectory
    M = traj.t.size
    assert result.u.shape == (M, 2) and result.costates.shape == (M, 5)
    np.testing.assert_allclose(result.u, traj.p_y, atol=1e-14)  # u* = B^T p_y with B = W = I
    np.testing.assert_allclose(result.control(traj.t), result.u, atol=1e-14)
    assert result.control(0.5 * (traj.t[3] + traj.t[4])).shape == (2,)
    np.testing.assert_allclose(result.p0, traj.z[0, 5:], atol=0)
    assert result.cost == traj.cost()
    assert result.evaluations >= result.iterations


# -- bad input -----------------------------------------------------------------------------------


def test_start_and_goal_forms(paper_ocp):
    a = BoundaryValueProblem(paper_ocp, np.zeros(5), [0.0, 1.0, 0.0, 0.0, 0.0], 4.0)
    b = BoundaryValueProblem(paper_ocp, ([0, 0, 0], [0, 0]), {"q": [0, 1, 0], "qdot": [0, 0, 0]}, 4)
    c = BoundaryValueProblem(paper_ocp, {"q": [0, 0, 0], "y": [0, 0]}, {"q": [0, 1, 0], "y": [0, 0]}, 4)
    for other in (b, c):
        np.testing.assert_array_equal(other.start, a.start)
        np.testing.assert_array_equal(other.goal, a.goal)
    moving = BoundaryValueProblem(
        paper_ocp, {"q": [0, 0, 0.5], "qdot": [math.cos(0.5), math.sin(0.5), 0.2]}, np.zeros(5), 1.0
    )
    np.testing.assert_allclose(moving.start[3:], [0.2, 1.0], atol=1e-14)  # (z1, z2) = (J thdot, m v)


@pytest.mark.parametrize(
    "start, goal, T, match",
    [
        ({"q": [0, 0, 0], "qdot": [0, 1, 0]}, np.zeros(5), 1.0, "start: qdot"),  # sideways: not in D
        (np.zeros(5), {"q": [0, 0, 0], "qdot": [0.0, 1.0, 0.0]}, 1.0, "goal: qdot"),
        (np.zeros(5), np.zeros(5), 0.0, "T must be"),
        (np.zeros(5), np.zeros(5), -1.0, "T must be"),
        (np.zeros(5), np.zeros(5), float("nan"), "T must be"),
        (np.zeros(5), np.zeros(5), True, "T must be"),
        (np.zeros(4), np.zeros(5), 1.0, "start"),
        (np.zeros(5), [0, 0, float("inf"), 0, 0], 1.0, "goal"),
        ({"q": [0, 0, 0]}, np.zeros(5), 1.0, "exactly once"),
        ({"q": [0, 0, 0], "y": [0, 0], "qdot": [0, 0, 0]}, np.zeros(5), 1.0, "exactly once"),
        ({"q": [0, 0, 0], "v": [0, 0]}, np.zeros(5), 1.0, "unknown keys"),
    ],
)
def test_bad_problems_are_refused(paper_ocp, start, goal, T, match):
    with pytest.raises(GeomechInputError, match=match):
        BoundaryValueProblem(paper_ocp, start, goal, T)


def test_qdot_not_in_D_is_a_constraint_error(paper_ocp):
    with pytest.raises(ConstraintError, match="not in D"):
        BoundaryValueProblem(paper_ocp, np.zeros(5), {"q": [0, 0, 0], "qdot": [0, 1, 0]}, 1.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"h": 0.0}, "h must be"),
        ({"h": -0.1}, "h must be"),
        ({"segments": 0}, "segments must be"),
        ({"segments": 2.0}, "segments must be"),
        ({"segments": 100}, "exceeds the 10 steps"),
        ({"p0": [0, 0]}, "p0 must have shape"),
        ({"method": "leapfrog"}, "unknown integration method"),
        ({"max_iter": 0}, "max_iter must be"),
        ({"tol": float("nan")}, "tol must be"),
        ({"backend": "gpu"}, "backend must be one of"),
    ],
)
def test_bad_options_are_refused(problems, kwargs, match):
    options = {"h": 0.1, **kwargs}
    with pytest.raises(GeomechInputError, match=match):
        shoot(problems["rotate"], **options)
    with pytest.raises(GeomechInputError, match="BoundaryValueProblem"):
        shoot("not a problem")


@pytest.mark.parametrize(
    "goal, T, a, h",
    [
        ([0.0, 1.0, math.pi, 0.0, 0.0], 4.0, 0.0, 0.05),  # the U-turn
        ([0.0, 1.0, 0.0, 0.0, 0.0], 4.0, 0.0, 0.05),  # the park: mirror-image optima
        ([0.0, 2.0, 0.0, 0.0, 0.0], 20.0, 0.3, 0.1),  # the offset sleigh parking: single shooting from 0 fails
    ],
)
def test_costates_from_a_coarse_direct_solve(goal, T, a, h):
    """p0="direct": the multipliers of a coarse trapezoidal solve start shooting close enough to
    converge with no perturbation and no continuation."""
    from geomech.direct import initial_costates

    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(a=a))
    bvp = BoundaryValueProblem(ocp, [0, 0, 0, 0, 0], goal, T)
    warm = shoot(bvp, "midpoint", h=h, p0="direct", max_perturbations=0, continuation=False)
    assert warm.success and warm.residual < 1e-9, warm.message
    assert warm.perturbations == 0 and warm.continuation_steps == 0 and "direct" in warm.message
    p0, coarse = initial_costates(bvp)
    assert coarse.success and abs(coarse.cost - warm.cost) / warm.cost < 0.05  # the same optimum
    # the multipliers approximate the solved costates (sign and scale)
    assert np.abs(p0 - warm.p0).max() < 0.2 * max(1.0, np.abs(warm.p0).max())
    if a:  # from zero, single shooting does not solve this one
        cold = shoot(bvp, "midpoint", h=h, max_perturbations=0, continuation=False)
        assert not cold.success


def _step_by_step(ocp, method, z0, steps, **options):
    z, J = z0, np.eye(z0.size)
    for hi in steps:
        z, D = gm.integrators.step_jacobian(gm.integrators.get(method), ocp, z, hi, **options)
        J = D @ J
    return z, J


FLOW_CASES = [
    (method, planar, inline, "newton")
    for method in ("midpoint", "projected-midpoint", "stormer-verlet", "rk4")
    for planar in (False, True)
    for inline in (True, False)
] + [("gauss2", True, True, "newton"), ("midpoint", False, True, "chord"), ("midpoint", True, False, "chord")]


@pytest.mark.parametrize("method, planar, inline, newton", FLOW_CASES)
def test_the_compiled_flow_is_the_step_by_step_flow(method, planar, inline, newton, tmp_path, monkeypatch):
    """The flow shooting differentiates, in one compiled call (the driver chaining the step
    Jacobians), against the product of the Python step Jacobians: the same states and
    Jacobian, on R^3 and on SE(2), for plain, explicit and composed methods, with the small
    kernels' Jacobians written whole (inline) and the large kernels' path (sensitivities and
    the driver's elimination, forced here)."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    if not inline:
        monkeypatch.setattr(compiled, "INLINE_LIMIT", 0)
    system = gm.models.chaplygin_sleigh(a=0.3, root="planar" if planar else None)
    ocp = gm.OptimalControlProblem(system)
    q0 = system.configuration([0.2, -0.1, 0.4]) if planar else [0.2, -0.1, 0.4]
    z0 = ocp.state(q0, [0.3, 0.5], p_q=[0.4, 1.1, -0.3], p_y=[0.2, -0.5])
    steps = np.diff(time_grid(0.6, 0.05))
    Z, its, J, ratio = compiled.flow_compiled(ocp, z0, steps, method, newton=newton)
    assert compiled.kernel_view(ocp).inline == inline
    kinds = {
        k
        for p, _ in compiled.method_source(ocp, method, newton, True).pieces
        for k in p
        if k in ("sens", "step_jacobian")
    }
    assert kinds and (inline or kinds == {"sens"})
    z, J_ref = _step_by_step(ocp, method, z0, steps)
    np.testing.assert_allclose(Z[-1], z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(J_ref).max()))
    expected = gm.integrate(ocp, z0, 0.6, 0.05, method, backend="python")
    np.testing.assert_allclose(Z, expected.z, rtol=0, atol=1e-12)
    assert np.all(ratio > 0)


def test_the_compiled_flow_redoes_the_steps_the_chord_cannot_converge(tmp_path, monkeypatch):
    """max_iter = 2 is too few for the chord but enough for Newton: every step is redone by the
    reference, Jacobian included, and the result is the step-by-step flow."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(a=0.3))
    z0 = ocp.state([0.2, -0.1, 0.4], [0.3, 0.5], p_q=[0.4, 1.1, -0.3], p_y=[0.2, -0.5])
    steps = np.diff(time_grid(0.2, 0.02))
    Z, its, J, _ = compiled.flow_compiled(ocp, z0, steps, "gauss2", max_iter=2)
    z, J_ref = _step_by_step(ocp, "gauss2", z0, steps, max_iter=2)
    np.testing.assert_allclose(Z[-1], z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(J_ref).max()))
    np.testing.assert_array_equal(
        its, gm.integrate(ocp, z0, 0.2, 0.02, "gauss2", max_iter=2, backend="python").newton_iterations
    )
    far = z0.copy()
    far[5:] = [30.0, -40.0, 50.0, 20.0, 10.0]
    with pytest.raises(gm.NewtonConvergenceError, match="at step 0"):
        compiled.flow_compiled(ocp, far, [0.5, 0.5], "midpoint", max_iter=2)
    with pytest.raises(GeomechInputError, match="hs must be"):
        compiled.flow_compiled(ocp, z0, [0.1, -0.1], "midpoint")


@pytest.mark.parametrize("segments", [1, 3])
def test_compiled_and_python_shooting_agree(problems, segments, tmp_path, monkeypatch):
    """backend="compiled" (the compiled flow, segments on threads) and backend="python" (the step
    Jacobians) solve the same discrete problem: the same costates, cost and trajectory."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    runs = {
        backend: shoot(problems["u-turn"], h=0.1, segments=segments, backend=backend)
        for backend in ("compiled", "python")
    }
    assert all(r.success for r in runs.values())
    np.testing.assert_allclose(runs["compiled"].p0, runs["python"].p0, rtol=0, atol=1e-9)
    assert abs(runs["compiled"].cost - runs["python"].cost) < 1e-10
    np.testing.assert_allclose(runs["compiled"].trajectory.z, runs["python"].trajectory.z, rtol=0, atol=1e-9)
    assert runs["compiled"].iterations == runs["python"].iterations


def test_old_backend_names_are_deprecated(problems):
    """shoot speaks geomech.arguments' vocabulary; "c" and "adaptive" still work, with a warning."""
    for old, new in (("c", "compiled"), ("adaptive", "auto")):
        with pytest.warns(DeprecationWarning, match=f"shoot\\(backend='{old}'\\) is deprecated: use backend='{new}'"):
            result = shoot(problems["forward"], h=0.1, backend=old)
        assert result.success


def test_adaptive_shooting_compiles_in_the_background(tmp_path, monkeypatch):
    """On a cold cache the default backend does not wait for the compiler: the solve runs on the
    Python step Jacobians while the library compiles (held back here until the solve is done);
    a later solve uses the library alone, and the same answer comes out."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "FLOW_COMPILE_SHARE", 0.0)  # compile from the first Python flow on
    gate, compile_ = threading.Event(), compiled._compile
    monkeypatch.setattr(compiled, "_compile", lambda *args: gate.wait(300) and compile_(*args))
    calls, step_jacobian = [], gm.integrators.step_jacobian
    monkeypatch.setattr(gm.integrators, "step_jacobian", lambda *a, **k: calls.append(1) or step_jacobian(*a, **k))
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.1))
    bvp = BoundaryValueProblem(ocp, np.zeros(5), [1.0, 0.5, 0.3, 0.0, 0.0], 2.0)
    first = shoot(bvp, h=0.1)
    source = compiled.method_source(ocp, "midpoint", shooting.FLOW_NEWTON, jacobian=True)
    assert calls and source.key not in compiled._LOADED and source.key in compiled._BUILDS
    gate.set()
    deadline = time.monotonic() + 300
    while source.key not in compiled._LOADED and time.monotonic() < deadline:
        time.sleep(0.05)
    del calls[:]
    second = shoot(bvp, h=0.1)
    assert not calls  # every flow by the compiled library
    assert first.success and second.success
    np.testing.assert_allclose(second.p0, first.p0, rtol=0, atol=1e-9)
    assert abs(second.cost - first.cost) < 1e-10


def test_adaptive_shooting_compiles_only_once_the_python_flows_have_cost_enough(tmp_path, monkeypatch):
    """The rent-or-buy rule: no compile starts before the Python step Jacobians have taken
    FLOW_COMPILE_SHARE of the library's rough compile estimate, and one starts once they have."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.2))
    bvp = BoundaryValueProblem(ocp, np.zeros(5), [1.0, 0.5, 0.3, 0.0, 0.0], 2.0)
    source = compiled.method_source(ocp, "midpoint", shooting.FLOW_NEWTON, jacobian=True)
    state = compiled._first_use(ocp, gm.integrators.get("midpoint"), shooting.FLOW_NEWTON, jacobian=True)
    monkeypatch.setattr(compiled, "FLOW_COMPILE_SHARE", 1e9)
    for _ in range(2):
        assert shoot(bvp, h=0.1).success
    assert state.python_seconds > 0 and state._build is None and source.key not in compiled._BUILDS
    monkeypatch.setattr(compiled, "FLOW_COMPILE_SHARE", 0.5 * state.python_seconds / source.rough)
    assert shoot(bvp, h=0.1).success  # its first flow starts the compile
    assert state._build is not None or source.key in compiled._LOADED
    state._build.result() if state._build is not None else None


def test_shooting_without_a_working_compiler(problems, tmp_path, monkeypatch):
    """backend="compiled" says what failed and the way out; "auto" warns once and solves in Python."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "/bin/false")
    monkeypatch.setattr(compiled, "FLOW_COMPILE_SHARE", 0.0)
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.05))
    bvp = BoundaryValueProblem(ocp, np.zeros(5), [1.0, 0.2, 0.1, 0.0, 0.0], 2.0)
    with pytest.raises(compiled.CompilerUnavailable, match="backend='python'"):
        shoot(bvp, h=0.1, backend="compiled")
    with pytest.warns(gm.GeomechWarning, match="using the Python step Jacobians"):
        result = shoot(bvp, h=0.1)
        state = compiled._first_use(ocp, gm.integrators.get("midpoint"), shooting.FLOW_NEWTON, jacobian=True)
        deadline = time.monotonic() + 120  # the background compile fails; the next flow says so
        while not result.success or state._failed is False:
            if time.monotonic() > deadline:
                pytest.fail(
                    f"the failed background compile was not noticed in 120 s (success {result.success}, "
                    f"failed {state._failed!r})"
                )
            time.sleep(0.05)
            result = shoot(bvp, h=0.1)
    assert result.success and state._failed is not False


def test_large_kernels_iterate_with_the_previous_steps_factored_jacobian(tmp_path, monkeypatch):
    """A large model's flow library (forced here on the sleigh) iterates each step after the first
    with the last step's dr/dw, factored by the driver: linear convergence (more iterations than
    Newton's quadratic), the same states and Jacobian as Newton every iteration."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "INLINE_LIMIT", 0)
    runs = {}
    for reuse in (True, False):
        monkeypatch.setattr(compiled, "FLOW_REUSE", reuse)
        system = gm.models.chaplygin_sleigh(a=0.3, root="planar")
        ocp = gm.OptimalControlProblem(system)
        z0 = ocp.state(system.configuration([0.2, -0.1, 0.4]), [0.3, 0.5], p_q=[0.4, 1.1, -0.3], p_y=[0.2, -0.5])
        runs[reuse] = compiled.flow_compiled(ocp, z0, np.diff(time_grid(0.6, 0.05)), "midpoint", newton="newton")
    (Z, its, J, _), (Z_newton, its_newton, J_newton, _) = runs[True], runs[False]
    assert its[0] == its_newton[0] and its[1:].sum() > its_newton[1:].sum()
    np.testing.assert_allclose(Z, Z_newton, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J, J_newton, rtol=0, atol=1e-12 * max(1.0, np.abs(J_newton).max()))
