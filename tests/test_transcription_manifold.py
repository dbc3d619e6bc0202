"""The direct method on a configuration manifold N = {g = 0}: the RC car (models/rc_car.urdf,
its steering hinges coupled by the Ackermann linkage, h = 1) turning to a pose.

Measured (h = 0.1, 20 steps, backend='python'): IPOPT in 8 iterations; the NLP's nodes
|g| 1.3e-17, the replay's phi_d 3.1e-16; the replay equals the NLP's states to 2.2e-14; shooting
from p0 = 0 (58 iterations, by continuation in T) reaches the direct costates to 8e-11 of |p0| =
1201 and its states to 4e-11; shooting from the direct costates converges with no iteration."""

import warnings

import numpy as np
import pytest
from test_holonomic import WHEELS

import geomech as gm
from geomech.transcription import Transcription, solve_direct

H = 0.1


@pytest.fixture(scope="module")
def car():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dropped dependent rolling rows
        return gm.NonholonomicSystem.from_urdf(
            gm.models.model_path("rc_car.urdf"),
            [gm.RollingWheel(f) for f in WHEELS] + [gm.AckermannSteering("steer_left", "steer_right")],
            root_joint="planar",
        )


@pytest.fixture(scope="module")
def turn(car):
    """From rest to rest at the pose (0.5, 0.05, 0.2) in T = 2, the wheels and the steering free."""
    ocp = gm.OptimalControlProblem(car)
    goal = car.configuration_at_pose(0.5, 0.05, 0.2)
    return gm.BoundaryValueProblem(
        ocp, (car.neutral(), np.zeros(2)), (goal, np.zeros(2)), T=2.0, free="all but the base"
    )


@pytest.fixture(scope="module")
def direct(turn):
    return solve_direct(turn, H, backend="python")


def _g(system, Q):
    return max(np.abs(system.configuration_residual(q)).max() for q in Q)


def test_the_nodes_lie_on_N(car, turn, direct):
    """Every node of the NLP's solution is on N to round-off, the steps keep phi_d at round-off,
    the pose is reached, and the car steered (the linkage did work)."""
    assert direct.success, direct.message
    problem = next(iter(turn._transcriptions.values()))
    Q, Y, U, W = problem.nodes(direct.extra["x"])
    assert W.shape == (problem.M, car.n + car.k)  # the map's base point in the chart of N
    assert _g(car, Q) < 1e-14
    tr = direct.trajectory
    assert np.abs(tr.holonomic_residual()).max() < 1e-14
    assert np.abs(tr.phi_d()).max() < 1e-13
    np.testing.assert_allclose(car.pose(tr.q[-1]), [0.5, 0.05, 0.2], atol=1e-9)
    joints = {j.name: j for j in car.robot.joints}
    assert np.abs(tr.q[:, joints["steer_left"].idx_q]).max() > 0.05


def test_the_replay_reproduces_the_nlp_states(car, turn, direct):
    """gm.simulate with the solved inputs (the forced midpoint map of N from the start) is the
    NLP's own trajectory."""
    Q, Y, _, _ = next(iter(turn._transcriptions.values())).nodes(direct.extra["x"])
    assert direct.extra["nlp_states_deviation"] < 1e-11
    run = gm.simulate(car, turn.start[: car.nq], None, turn.T, direct.h, u=direct.u, backend="python")
    assert max(np.abs(run.q - Q).max(), np.abs(run.y - Y).max()) < 1e-11


def test_guesses_are_on_N(car, turn, direct):
    """The straight guess and a guess from a trajectory off N are projected onto N node by node."""
    problem = Transcription(turn, 0.25, backend="python")
    Q = problem.nodes(problem.straight_guess())[0]
    assert _g(car, Q) < 1e-12
    off = direct.trajectory
    q = off.q.copy()
    joints = {j.name: j for j in car.robot.joints}
    q[:, joints["steer_right"].idx_q] += 1e-3  # off the linkage
    assert _g(car, q) > 1e-4
    guess = type("Guess", (), {"t": off.t, "q": q, "y": off.y})()
    assert _g(car, problem.nodes(problem.guess_from(guess))[0]) < 1e-12


def test_direct_and_shooting_solve_the_same_discrete_problem(car, turn, direct):
    """Shooting with the lifted midpoint on N, from p0 = 0 (hard: its direct solve stalls, the
    continuation in T rescues it), lands on the direct solution: the multipliers of the fixed
    start are its costates, and the trajectories coincide."""
    shot = gm.shoot(turn, method="midpoint", h=H, backend="python")
    assert shot.success, shot.message
    scale = np.abs(shot.p0).max()
    assert np.abs(direct.p0 - shot.p0).max() < 1e-8 * scale
    assert np.abs(shot.trajectory.q - direct.trajectory.q).max() < 1e-8
    assert np.abs(shot.trajectory.y - direct.trajectory.y).max() < 1e-8
    assert shot.iterations > 10


def test_a_steered_start(car):
    """From rest with the left hinge at 0.17 rad (the right one at 0.15 on the linkage): the
    straight guess's least-squares fit of y must drop the basis' round-off direction (the base
    rows of rho have rank 1: steering does not move the base; rcond=None fitted y ~ 1e15 and
    IPOPT's restoration failed). The costates of the solution are shooting's root (measured
    6.9e-12 of |p0| = 29 after the scaled retry)."""
    coordinates = np.zeros(car.nv)
    coordinates[5] = 0.3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # projected onto N
        q0 = car.project_configuration(car.configuration(coordinates), tol=1.0)
    bvp = gm.BoundaryValueProblem(
        gm.OptimalControlProblem(car),
        (q0, np.zeros(2)),
        (car.configuration_at_pose(0.5, 0.05, 0.2), np.zeros(2)),
        T=2.0,
        free="all but the base",
    )
    direct = solve_direct(bvp, H, backend="python")
    assert direct.success, direct.message
    assert np.abs(direct.trajectory.holonomic_residual()).max() < 1e-14
    shot = gm.shoot(bvp, h=H, p0=direct.p0, backend="python")
    assert shot.success, shot.message
    assert np.abs(shot.p0 - direct.p0).max() < 1e-8 * np.abs(direct.p0).max()
    assert np.abs(shot.trajectory.q - direct.trajectory.q).max() < 1e-10


def test_shooting_on_N_starts_from_the_direct_costates(car, turn, direct):
    """gm.solve(solver='shooting') on N runs the direct method first and shoots from its costates:
    the root at once (from p0 = 0 it took 58 iterations and a continuation)."""
    result = gm.solve(turn, h=H, solver="shooting", backend="python")
    assert result.success, result.message
    assert "started from the costates of the direct solution" in result.message
    assert result.iterations <= 2
    assert np.abs(result.p0 - direct.p0).max() < 1e-8 * np.abs(direct.p0).max()
    assert np.abs(result.trajectory.q - direct.trajectory.q).max() < 1e-10


def test_a_failed_solve_whose_replay_breaks_is_reported(car, turn):
    """IPOPT stopped at once on a guess far from the equations (base points and inputs 1e3): the
    replay's Newton fails on those inputs, and solve_direct says so in a failed solution (it
    raised NewtonFailure) whose trajectory is the NLP's own nodes."""
    problem = Transcription(turn, 0.25, backend="python")
    x0 = problem.straight_guess()
    for name in ("w", "u"):
        offset, rows, cols = problem._slices[name]
        x0[offset : offset + rows * cols] = 1e3
    sol = solve_direct(turn, 0.25, guess=x0, ipopt_options={"max_iter": 0}, backend="python")
    assert not sol.success
    assert "the replay of the solved inputs failed at step" in sol.message
    np.testing.assert_array_equal(sol.trajectory.q, problem.nodes(x0)[0])
