"""Multiple shooting's segment states seeded from a guess (geomech/shooting/seeding.py): the RC
car (models/rc_car.urdf, the Ackermann linkage a holonomic row) turning to the pose (0.5, 0.05,
0.2) in T = 2 with h = 0.1 and 4 segments.

Measured (backend='python', 2026-12-17, load ~3.4): from the direct solution's states and its
costates carried from p0, |r| at the seed 1.5e-11 and 2 Levenberg-Marquardt iterations to 8.4e-12
(2.1 s); the solution's p0 equal to the direct one to 1e-19 of |p0| = 1201, its (q, y) to 1.8e-12
and its states to single shooting's to 1.3e-10. On the interpolation from start to goal with the
direct p0 (the default seed) |r| = 20 at the seed, 2.0 after 60 iterations (without the scaled retry
and the continuation in T)."""

import warnings

import numpy as np
import pytest
from test_holonomic import WHEELS

import geomech as gm
from geomech import integrators
from geomech.errors import GeomechInputError
from geomech.shooting.residual import Shooting
from geomech.shooting.seeding import segment_states
from geomech.transcription import solve_direct

H, SEGMENTS = 0.1, 4


@pytest.fixture(scope="module")
def turn():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dropped dependent rolling rows
        car = gm.NonholonomicSystem.from_urdf(
            gm.models.model_path("rc_car.urdf"),
            [gm.RollingWheel(f) for f in WHEELS] + [gm.AckermannSteering("steer_left", "steer_right")],
            root_joint="planar",
        )
    goal = car.configuration_at_pose(0.5, 0.05, 0.2)
    return gm.BoundaryValueProblem(
        gm.OptimalControlProblem(car), (car.neutral(), np.zeros(2)), (goal, np.zeros(2)), T=2.0, free="all but the base"
    )


@pytest.fixture(scope="module")
def direct(turn):
    solution = solve_direct(turn, H, backend="python")
    assert solution.success, solution.message
    return solution


@pytest.fixture(scope="module")
def problem(turn):
    return Shooting(turn, integrators.get("midpoint"), H, SEGMENTS, 1e-14, 50, backend="python")


def test_the_seed_is_the_discrete_extremal(problem, direct):
    """The segment states from the direct solution (its (q, y), the costates carried from p0) are
    almost a root: |r| 1.5e-11 against 20 on the start-to-goal interpolation with the same p0."""
    W, note = segment_states(problem, direct)
    assert "carried from p0" in note
    np.testing.assert_array_equal(W[0, -problem.N :], direct.p0)
    seeded = np.abs(problem(problem.unknowns(direct.p0, W))[0]).max()
    interpolated = np.abs(problem(problem.unknowns(direct.p0))[0]).max()
    assert seeded < 1e-7 and interpolated > 1e-2, (seeded, interpolated)


def test_seeded_multiple_shooting_lands_on_the_direct_solution(turn, direct):
    """gm.solve(solver='shooting', segments=4) seeds the segments from its direct warm start and
    converges within a few iterations (without the seeding: not within 20); it agrees with the
    direct solution and with single shooting."""
    shot = gm.solve(turn, h=H, solver="shooting", segments=SEGMENTS, max_iter=20, continuation=False, backend="python")
    assert shot.success, shot.message
    assert "states and costates of the direct solution" in shot.message
    assert shot.segments == SEGMENTS and shot.iterations <= 5
    scale = np.abs(direct.p0).max()
    assert np.abs(shot.p0 - direct.p0).max() < 1e-8 * scale
    assert np.abs(shot.trajectory.q - direct.trajectory.q).max() < 1e-8
    assert np.abs(shot.trajectory.y - direct.trajectory.y).max() < 1e-8
    single = gm.shoot(turn, h=H, p0=direct.p0, backend="python")
    assert single.success, single.message
    assert np.abs(shot.trajectory.z - single.trajectory.z).max() < 1e-8 * scale


def test_a_shooting_solution_seeds_with_its_costates(turn, direct, problem):
    """A trajectory with costates (a shooting solution's) gives its states at the segment starts
    as they are; on a grid without nodes there they are interpolated (q on the geodesic, then
    back on N through the chart)."""
    shot = gm.shoot(turn, h=H, segments=SEGMENTS, guess=direct, backend="python")
    assert shot.success, shot.message
    W, note = segment_states(problem, shot)
    assert "costates" in note and "carried" not in note
    nodes = np.searchsorted(shot.trajectory.t, problem.starts, side="left")
    np.testing.assert_array_equal(W[1:], shot.trajectory.z[nodes[1:]])
    # the costates are the columns after (q, y): nq = 14 > n = 8 here (circles as cos/sin, the
    # chart of N), so they are not z[:, N:]
    assert shot.costates.shape == (21, problem.N)
    np.testing.assert_array_equal(shot.costates[nodes[1:]], W[1:, problem.ocp.nq + problem.ocp.k :])
    again = gm.shoot(turn, h=H, segments=SEGMENTS, guess=shot, backend="python")
    # its states at the segment starts are the previous segments' ends (within the gaps, 1e-11)
    assert again.success and again.iterations <= 3, again.message
    tr = shot.trajectory
    shifted = type("Guess", (), {"t": tr.t, "q": tr.q, "y": tr.y, "z": tr.z})()
    shifted.t = tr.t.copy()
    shifted.t[1:-1] += 0.3 * H  # no node at the segment starts
    W, _ = segment_states(problem, shifted)
    x = problem.unknowns(W[0, -problem.N :], W)
    assert np.all(np.isfinite(x))
    assert np.abs(problem.initial_states(x)[:, : problem.ocp.nq] - W[:, : problem.ocp.nq]).max() < 0.05


def test_bad_guesses_are_named(turn, direct):
    other = type("Guess", (), {"t": direct.trajectory.t * 2, "q": direct.trajectory.q, "y": direct.trajectory.y})()
    with pytest.raises(GeomechInputError, match="horizon"):
        gm.shoot(turn, h=H, segments=2, guess=other, backend="python")
    bare = type("Guess", (), {"t": direct.trajectory.t, "q": direct.trajectory.q, "y": direct.trajectory.y})()
    with pytest.raises(GeomechInputError, match="no costates"):
        gm.shoot(turn, h=H, segments=2, guess=bare, backend="python")
    with pytest.raises(GeomechInputError, match="guess"):
        gm.shoot(turn, h=H, segments=2, guess=np.zeros(3), backend="python")
