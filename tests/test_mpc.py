"""Tracking a plan: the forced step's linearisation, time-varying LQR, the MPC's real-time
iteration (its QP against LQR, its budgets and fallback, its bounds) and closed-loop runs on the
nominal and on a perturbed plant. No timings: speed is bench/mpc.py's."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import geomech as gm
from geomech.errors import GeomechInputError
from geomech.forced import forced_kernels, forced_step
from geomech.tracking import closedloop, compiled
from geomech.tracking.mpc import ignorable
from geomech.tracking.stage import linearize_along, stage_functions

R, H = 0.1, 0.02
SPEED = {"left_wheel_joint": {"velocity": 15.0}, "right_wheel_joint": {"velocity": 15.0}}

pytestmark = pytest.mark.skipif(bool(compiled.available()), reason=f"the compiled MPC: {compiled.available()}")


def cart(mass=1.0, radius=R, push=False, torque=2.0, name="diff_drive"):
    """models/diff_drive.urdf with torques on both wheels (|u| <= torque N m), wheel speeds within
    15 rad/s; ``push``: a sideways force at a bumper 0.25 m ahead of the axle (a disturbance)."""
    actuators = [gm.JointTorque("left_wheel_joint", limit=torque), gm.JointTorque("right_wheel_joint", limit=torque)]
    if push:
        actuators.append(gm.FrameForce("bumper", "y", name="push"))
    return gm.models.diff_drive(
        base_mass=10 * mass,
        wheel_mass=mass,
        radius=radius,
        frames={"bumper": (0.25, 0, 0.1)},
        actuators=actuators,
        limits=SPEED,
        name=name,
    )


def maneuver_inputs(model, T=3.0):
    """Wheel torques ``(steps, 2)`` of a maneuver that ends at rest to round-off: accelerate, a left
    then a right turn, then a constant brake over [2.0, 2.6) s found by Newton so that the
    forced step's velocity is zero at 2.6 s, then rest."""
    t = H * np.arange(int(round(T / H)))
    u = np.zeros((t.size, 2))
    u[t < 0.5] = [1.0, 1.0]
    u[(t >= 1.0) & (t < 1.3)] = [-0.3, 0.3]
    u[(t >= 1.3) & (t < 1.6)] = [0.3, -0.3]
    brake = (t >= 2.0 - 1e-9) & (t < 2.6 - 1e-9)
    stop = int(np.flatnonzero(brake)[-1]) + 1

    def end_velocity(b):
        u[brake] = b
        return gm.simulate(model, model.neutral(), None, stop * H, H, u=u[:stop]).y[-1]

    b = np.array([-1.0, -1.0])
    for _ in range(8):
        r = end_velocity(b)
        J = np.column_stack([(end_velocity(b + 1e-6 * e) - r) / 1e-6 for e in np.eye(2)])
        b = b - np.linalg.solve(J, r)
    u[brake] = b
    return u


@pytest.fixture(scope="module")
def model():
    return cart()


@pytest.fixture(scope="module")
def ocp(model):
    return gm.OptimalControlProblem(model)


@pytest.fixture(scope="module")
def reference(model):
    """A rest-to-rest maneuver of the model itself at the controller's step (so the reference is
    a trajectory of the MPC's discrete model, to round-off)."""
    run = gm.simulate(model, model.neutral(), None, 3.0, H, u=maneuver_inputs(model))
    assert np.abs(run.y[-1]).max() < 1e-12 and np.abs(run.u).max() <= 1.0
    return run


@pytest.fixture(scope="module")
def mpc(ocp, reference):
    return gm.MPC(ocp, reference, 1.0, H)


def test_linearisation_matches_finite_differences(model):
    """The step Jacobians by the implicit function theorem against central differences of the
    forced step (geomech.forced), at states off any trajectory, in the chart of the next state."""
    functions = stage_functions(model, "midpoint")
    kernels = forced_kernels(model, "midpoint")
    rng = np.random.default_rng(1)
    X = [np.concatenate([model.configuration([0.3, -0.2, 0.7, 1.0, -2.0]), [0.4, 0.8]])]
    U = rng.normal(0.0, 1.0, (4, 2))
    for u in U:
        X.append(forced_step(kernels, X[-1], u, H)[0])
    X = np.array(X)
    X[1:, :8] = [model.integrate(x[:8], rng.normal(0.0, 0.01, 5)) for x in X[1:]]
    A, B, b = linearize_along(functions, X, U, H)

    def step(k, d, du):
        x = np.concatenate([model.integrate(X[k, :8], d[:5]), X[k, 8:] + d[5:]])
        z = forced_step(kernels, x, U[k] + du, H)[0]
        return np.concatenate([model.difference(X[k + 1, :8], z[:8]), z[8:] - X[k + 1, 8:]])

    eps = 1e-6
    for k in range(len(U)):
        A_fd = np.column_stack(
            [(step(k, eps * e, 0 * U[k]) - step(k, -eps * e, 0 * U[k])) / (2 * eps) for e in np.eye(7)]
        )
        B_fd = np.column_stack(
            [(step(k, 0 * X[0, :7], eps * e) - step(k, 0 * X[0, :7], -eps * e)) / (2 * eps) for e in np.eye(2)]
        )
        np.testing.assert_allclose(A[k], A_fd, atol=1e-8)
        np.testing.assert_allclose(B[k], B_fd, atol=1e-8)
        np.testing.assert_allclose(b[k], step(k, np.zeros(7), np.zeros(2)), atol=1e-15)
    assert np.abs(b).max() > 1e-3  # the states were moved off the trajectory: the defects are real


def test_lqr_gains_are_the_riccati_solution_of_a_steady_motion(model):
    """Straight at constant speed (no input needed: a free motion) the linearised step does not
    depend on time, so far from the end the time-varying gains are the stationary ones: scipy's
    solve_discrete_are on the coordinates that the weights see (the wheels' angles, unweighted
    and on which nothing depends, are left out: with them the pair is not stabilisable)."""
    q0, v0 = model.neutral(), np.array([0.6, 0.0, 0.0, 6.0, 6.0])
    straight = gm.simulate(model, q0, v0, 20.0, H)
    law = gm.lqr(straight, tail=0)
    A, B = law.A, law.B
    assert np.abs(A - A[0]).max() < 1e-12 and np.abs(B - B[0]).max() < 1e-12  # time-invariant
    keep = [0, 1, 2, 5, 6]
    Ak, Bk, Qk = A[0][np.ix_(keep, keep)], B[0][keep], law.Qx[0][np.ix_(keep, keep)]
    P = solve_discrete_are(Ak, Bk, Qk, law.R)
    K = np.linalg.solve(law.R + Bk.T @ P @ Bk, Bk.T @ P @ Ak)
    np.testing.assert_allclose(law.K[0][:, keep], K, rtol=1e-8, atol=1e-10 * np.abs(K).max())
    np.testing.assert_allclose(law.P[0][np.ix_(keep, keep)], P, rtol=1e-8, atol=1e-10 * np.abs(P).max())
    assert np.abs(law.K[0][:, [3, 4]]).max() < 1e-12 * np.abs(K).max()
    # and near the end of the grid the gains are not yet converged: the test above means something
    assert np.abs(law.K[-1] - law.K[0]).max() > 1e-3 * np.abs(K).max()


def test_wheel_angles_are_left_out_of_the_qp(model, reference, mpc):
    assert mpc.kept == [0, 1, 2, 5, 6]
    functions = stage_functions(model, "midpoint")
    X, U = mpc.lqr.X[:50], mpc.lqr.U[:49]
    Q = mpc.Q.copy()
    Q[3, 3] = 1.0  # the left wheel's angle weighted: it must stay
    assert ignorable(functions, X, U, H, Q) == [4]
    Q = mpc.Q.copy()
    Q[2, 2] = 0.0  # the heading unweighted, but the position's step depends on it: it must stay
    assert ignorable(functions, X, U, H, Q) == [3, 4]


def test_mpc_first_control_is_lqr_first_control(ocp, reference):
    """From the reference as its plan, with bounds inactive and the QP solved to its tolerance, the
    first real-time iteration solves the LQR problem of the horizon, whose terminal cost is the
    LQR's cost-to-go: its first input is the LQR's (to the QP's tolerance and the O(|d|^2) of
    linearising stage 0 at the measured state instead of at the reference)."""
    mpc = gm.MPC(ocp, reference, 1.0, H, qp_iterations=200, qp_tolerance=1e-10)
    q, y = reference.q[0], reference.y[0]
    d = 1e-5 * np.array([1.0, -2.0, 1.5, 0.0, 0.0, 2.0, -1.0])
    q1 = ocp.system.integrate(q, d[:5])
    v1 = ocp.system.velocity(q1, y + d[5:])
    u_mpc = mpc.step(0.0, q1, v1)
    u_lqr = mpc.lqr.control(0.0, q1, v1)
    du = u_lqr - reference.u[0]
    assert np.abs(du).max() > 1e-4  # a real correction
    np.testing.assert_allclose(u_mpc - reference.u[0], du, rtol=1e-3, atol=1e-9)
    assert mpc.statistics.fallbacks == 0


def test_nominal_plant_converges_to_the_reference(ocp):
    """The plant is the model: from a start 4 cm, 3 cm and 0.08 rad off a straight run at 0.6 m/s
    the error decays geometrically to round-off. (A base at rest cannot remove a sideways error
    by smooth feedback, Brockett's condition: the reference moves all along.)"""
    model = ocp.system
    v0 = np.array([0.6, 0.0, 0.0, 6.0, 6.0])
    straight = gm.simulate(model, model.neutral(), v0, 30.0, H)
    mpc = gm.MPC(ocp, straight, 1.0, H)
    report = closedloop.closed_loop(model, mpc, model.configuration_at_pose(0.04, -0.03, 0.08), v0, 28.0)
    error = report.configuration_error
    every_4s = error[::200]
    assert error[0] == pytest.approx(0.08)
    assert np.all(every_4s[1:] < 0.2 * every_4s[:-1])  # geometric decay
    assert error[-1] < 1e-8
    assert mpc.statistics.fallbacks == 0


def test_perturbed_plant_final_error_within_the_goal(ocp, reference):
    """Mass +20 %, wheel radius -3 %, a sideways push at a bumper at t = 1 s, seeded sensor noise:
    the maneuver still ends within 2 cm and 1 degree, no bound of the plant violated, and every
    input within its bounds."""
    plant = cart(mass=1.2, radius=0.97 * R, push=True, name="plant")
    mpc = gm.MPC(ocp, reference, 1.0, H)
    report = closedloop.closed_loop(
        plant,
        mpc,
        ocp.system.neutral(),
        None,
        6.0,
        noise=(1e-3, 1e-2),
        disturbance=closedloop.push(1.0, 0.1, 40.0),
        seed=3,
    )
    assert report.final["position"] < 0.02 and np.degrees(report.final["heading"]) < 1.0
    assert report.bound_violation == 0.0, report.violations
    assert np.max(report.position_error) > 0.005  # the push and the mismatch did move it
    u = report.trajectory.u[:, :2]
    assert np.all(np.abs(u) <= 2.0)
    # the QPs start from the last solution shifted: a few interior-point iterations per call (from
    # HPIPM's own start they take 8 to 14 here); iterations, not seconds
    assert np.mean(mpc.statistics.qp_iterations) < 5


def test_inputs_never_leave_their_bounds(ocp, reference):
    """A start 0.5 m from the reference asks for more torque than the motors have: the MPC saturates
    (the QP's box), and never returns an input outside it."""
    model = ocp.system
    mpc = gm.MPC(ocp, reference, 1.0, H)
    report = closedloop.closed_loop(model, mpc, model.configuration_at_pose(-0.3, 0.4, 0.6), None, 3.0)
    u = report.trajectory.u
    assert np.all(u >= model.limits.control_lower) and np.all(u <= model.limits.control_upper)
    assert np.sum(np.isclose(np.abs(u), 2.0, rtol=0, atol=1e-9)) > 10  # it did saturate
    # planning within the bounds (not clipping an unbounded plan) still brings it onto the reference
    # from 0.5 m away by the maneuver's end (measured 2.0 cm; clipped unbounded plans end 29 cm off)
    assert report.final["position"] < 0.05


def test_budget_fallback_returns_the_previous_plan(ocp, reference):
    """A QP that cannot finish within its budget leaves the plan shifted: the control is the previous
    plan's next one, and the event is counted; a wall-time budget no call meets falls back every time."""
    model = ocp.system
    mpc = gm.MPC(ocp, reference, 1.0, H)
    q = model.configuration_at_pose(0.05, 0.02, -0.1)
    mpc.step(0.0, q, np.zeros(5))
    _, plan = mpc.plan
    mpc.qp_iterations = 1  # one interior-point iteration cannot reach the tolerance
    q1 = model.configuration_at_pose(0.02, -0.05, 0.2)
    u = mpc.step(H, q1, np.array([0.1, 0.0, 0.2, 1.0, 1.0]))
    np.testing.assert_array_equal(u, plan[1])
    assert mpc.statistics.fallbacks == 1 and mpc.statistics.reason[-1] == "budget"
    late = gm.MPC(ocp, reference, 1.0, H, time_budget=1e-9)
    for i in range(3):
        late.step(i * H, q, np.zeros(5))
    assert late.statistics.summary()["missed_time_budget"] == 3
    cheap = gm.MPC(ocp, reference, 1.0, H, qp_iterations=1, fallback="lqr")  # the LQR's input instead
    v = np.array([0.1, 0.0, 0.2, 1.0, 1.0])
    np.testing.assert_array_equal(cheap.step(0.0, q1, v), cheap.lqr.control(0.0, q1, v))
    assert cheap.statistics.fallbacks == 1


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(horizon=4.0), "longer than the reference"),
        (dict(horizon=1.01), "whole number of steps"),
        (dict(Q=-np.eye(10)), "positive semidefinite"),
        (dict(Q=np.zeros(10)), "nothing would be tracked"),
        (dict(R=np.diag([1.0, 0.0])), "positive definite"),
        (dict(R=np.ones(3)), "2 weights"),
        (dict(qp_iterations=0), "qp_iterations must be an integer >= 1"),
        (dict(iterations=0), "iterations must be an integer >= 1"),
        (dict(time_budget=0.0), "time_budget"),
        (dict(solver="osqp"), "solver must be one of"),
        (dict(fallback="zero"), "fallback must be"),
    ],
)
def test_bad_input_is_refused_before_any_work(ocp, reference, change, message):
    kwargs = dict(horizon=1.0, h=H)
    kwargs.update(change)
    with pytest.raises(GeomechInputError, match=message):
        gm.MPC(ocp, reference, **kwargs)


def test_a_reference_of_another_system_is_refused(ocp, reference):
    other = gm.OptimalControlProblem(cart(name="other"))
    with pytest.raises(
        GeomechInputError, match="computed for the system 'diff_drive'.*not for the controller's 'other'"
    ):
        gm.MPC(other, reference, 1.0, H)
    with pytest.raises(GeomechInputError, match="reference must be a solution"):
        gm.MPC(ocp, np.zeros((10, 10)), 1.0, H)


def test_calls_off_the_grid_are_refused(mpc, model):
    with pytest.raises(GeomechInputError, match="grid times"):
        mpc.step(0.013, model.neutral(), np.zeros(5))
