"""The direct method: the controlled Hamel equations transcribed by the chart midpoint map."""

import numpy as np
import pytest
from test_actuators import car as make_car
from test_actuators import cart as make_cart

import geomech as gm
from geomech.direct import solve_bvp_direct
from geomech.errors import GeomechInputError
from geomech.transcription import solve_direct


def parking(system, T=30.0, sideways=2.0):
    """opty's maneuver: rest to rest, ``sideways`` metres to the left in ``T`` seconds."""
    ocp = gm.OptimalControlProblem(system)
    return gm.BoundaryValueProblem(
        ocp,
        (system.configuration([0, 0, 0, 0]), np.zeros(2)),
        (system.configuration([0, sideways, 0, 0]), np.zeros(2)),
        T,
    )


def forward(system, pose=(1.0, 0.5, 0.6), T=2.0):
    ocp = gm.OptimalControlProblem(system)
    return gm.BoundaryValueProblem(
        ocp,
        (system.neutral(), np.zeros(2)),
        (system.configuration_at_pose(*pose), np.zeros(2)),
        T,
        free="all but the base",
    )


@pytest.fixture(scope="module")
def car():
    return make_car()


@pytest.fixture(scope="module")
def parked(car):
    return solve_direct(parking(car), 1.0)


def test_parking_on_the_group_with_phi_d_at_round_off(car, parked):
    """The car parks 2 m sideways; every step moves by (+) with w = h rho(q_mid) y_mid: phi_d at
    round-off, the heading's unit complex number at 1 to round-off, the goal reached."""
    sol = parked
    assert sol.success, sol.message
    assert sol.residual < 1e-12
    assert np.abs(sol.trajectory.phi_d()).max() < 1e-14
    heading = sol.trajectory.q[:, 2:4]
    assert np.abs(np.hypot(heading[:, 0], heading[:, 1]) - 1).max() < 1e-14
    assert np.abs(car.pose(sol.trajectory.q[-1]) - [0, 2, 0]).max() < 1e-12
    assert sol.extra["nlp_states_deviation"] < 1e-10  # the trajectory is IPOPT's, solved to round-off


def test_bounds_hold_and_the_steering_bound_is_active(car, parked):
    sol = parked
    limits = car.limits
    tolerance = 1e-7  # IPOPT's bound relaxation is 1e-8 relative
    assert sol.max_bound_violation < tolerance * 300
    assert np.all(np.abs(sol.u) <= limits.control_upper * (1 + tolerance))
    steer = sol.trajectory.q[:, 4]
    assert np.abs(steer).max() == pytest.approx(np.pi / 4, abs=1e-6)  # the optimum turns as far as it may
    assert any("steer position" in b for b in sol.active_bounds)
    speeds = sol.trajectory.velocities()[:, 3]
    assert np.abs(speeds).max() <= 1.0 + tolerance


def test_a_tighter_force_bound_is_active_and_costs_more(car, parked):
    weak = make_car(limits={"rear_axle_force": 150.0})
    sol = solve_direct(parking(weak), 1.0)
    assert sol.success, sol.message
    assert np.abs(sol.u[:, 0]).max() == pytest.approx(150.0, rel=1e-6)
    assert np.abs(parked.u[:, 0]).max() > 150.0  # the default problem uses more than that
    assert sol.cost > parked.cost
    assert any("rear_axle_force input" in b for b in sol.active_bounds)


def test_the_solution_replays_exactly(car, parked):
    """simulate with the solution's inputs runs the same forced midpoint: the same trajectory."""
    replay = gm.simulate(car, parked.trajectory.q[0], None, parked.bvp.T, parked.h, u=parked.u)
    np.testing.assert_allclose(replay.z, parked.trajectory.z, rtol=0, atol=1e-10)


def test_direct_and_shooting_coincide_on_the_cart():
    """Without bounds the transcription's optimality conditions are the lifted midpoint's PMP
    equations (a symplectic transcription): shooting's and the direct method's trajectories
    agree to the solvers' tolerances, not only to the discretization error; in either basis."""
    for basis in ("closed-form", "automatic"):
        bvp = forward(make_cart(basis))
        direct = solve_direct(bvp, 0.1)
        shot = gm.shoot(bvp, h=0.1, backend="python")
        assert direct.success and shot.success
        assert np.abs(direct.trajectory.q - shot.trajectory.q).max() < 1e-9
        assert np.abs(direct.trajectory.y - shot.trajectory.y).max() < 1e-9
        if basis == "closed-form":
            cost = direct.cost
        else:
            assert direct.cost == pytest.approx(cost, rel=1e-8)


def test_converges_to_hermite_simpson():
    """The car without limits on a forward move with a turn: the midpoint transcription's cost
    converges at order 2 to Hermite-Simpson collocation's (geomech.direct, in the chart at the
    start) on a fine grid."""
    free = make_car(actuators=[gm.FrameForce("rear_axle", "x"), gm.JointTorque("steer")], limits=None)
    ocp = gm.OptimalControlProblem(free)
    bvp = gm.BoundaryValueProblem(
        ocp,
        (free.configuration([0, 0, 0, 0]), np.zeros(2)),
        (free.configuration([6.0, 1.0, 0.3, 0.0]), np.zeros(2)),
        10.0,
    )
    reference = solve_bvp_direct(bvp, intervals=200)
    assert reference.success
    hs = (1.0, 0.5, 0.25)
    errors = []
    for h in hs:
        sol = solve_direct(bvp, h)
        assert sol.success, sol.message
        errors.append(abs(sol.cost - reference.cost) / reference.cost)
    assert errors[-1] < 1e-3
    assert abs(gm.testing.fit_order(hs, errors) - 2.0) < 0.3


def test_unreachable_goal_names_the_active_bounds():
    """A force of at most 2 N cannot move 1.4 t by 2 m sideways in 30 s: no silent violation but
    success=False and a message naming the bounds that hold the car back."""
    weak = make_car(limits={"rear_axle_force": 2.0})
    sol = solve_direct(parking(weak), 2.0, ipopt_options={"max_iter": 60})
    assert not sol.success
    assert "rear_axle_force input" in sol.message and sol.max_bound_violation < 1e-6


@pytest.mark.parametrize(
    "start, goal, match",
    [
        ([0, 0, 0, 1.0], [0, 2, 0, 0], "start: steer has position 1 rad, outside its bounds"),
        ([0, 0, 0, 0], [0, 2, 0, -0.9], "goal: steer has position -0.9 rad"),
    ],
)
def test_start_or_goal_outside_the_bounds(car, start, goal, match):
    ocp = gm.OptimalControlProblem(car)
    bvp = gm.BoundaryValueProblem(
        ocp, (car.configuration(start), np.zeros(2)), (car.configuration(goal), np.zeros(2)), 30.0
    )
    with pytest.raises(GeomechInputError, match=match):
        solve_direct(bvp, 1.0)


def test_multipliers_are_the_shooting_costates():
    """The multipliers of the fixed start are the lifted midpoint's initial costates: shooting
    started from them converges at once to them, on the same trajectory (the car: G_D varies)."""
    free = make_car(actuators=[gm.FrameForce("rear_axle", "x"), gm.JointTorque("steer")], limits=None)
    ocp = gm.OptimalControlProblem(free)
    bvp = gm.BoundaryValueProblem(
        ocp,
        (free.configuration([0, 0, 0, 0]), np.zeros(2)),
        (free.configuration([6.0, 1.0, 0.3, 0.0]), np.zeros(2)),
        10.0,
    )
    direct = solve_direct(bvp, 0.5)
    p0 = direct.p0
    shot = gm.shoot(bvp, h=0.5, p0=p0, backend="python")
    assert shot.success and shot.iterations <= 6
    assert np.abs(shot.p0 - p0).max() < 1e-12 * np.abs(p0).max()
    assert np.abs(shot.trajectory.q - direct.trajectory.q).max() < 1e-9


def test_the_compiled_nlp_is_the_same_nlp(car, tmp_path, monkeypatch):
    """backend='compiled' compiles casadi's C of IPOPT's functions and caches it by the NLP's
    digest: the same iterates as the virtual machine; 'auto' then loads it for another goal and
    horizon of the same shape; a library that does not match its sha256 record is not loaded."""
    from geomech import nlp_library

    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    python = solve_direct(parking(car), 2.0, backend="python")
    compiled = solve_direct(parking(car), 2.0, backend="compiled")
    assert compiled.success and compiled.iterations == python.iterations
    np.testing.assert_allclose(compiled.trajectory.z, python.trajectory.z, rtol=0, atol=1e-10)
    other = parking(car, T=20.0, sideways=1.5)
    again = solve_direct(other, 20.0 / 15, backend="auto")
    problem = next(iter(other._transcriptions.values()))
    assert problem.compiled and again.success
    path = nlp_library.library_path(problem.key)
    path.write_bytes(path.read_bytes()[:-10])  # truncated
    assert nlp_library.load(problem.key, {}) is None
