"""Forced simulation: the forced integrator of every registered method, its order, phi_d, the
agreement with an ODE solver on Hamel's equations, and the balance of energy and work."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_actuators import car as make_car
from test_actuators import cart as make_cart

import geomech as gm
from geomech import integrators, testing
from geomech.errors import ConstraintError, GeomechInputError, GeomechWarning

INPUT = np.array([200.0, 5.0])  # propulsion (N) and steering torque (N m)


@pytest.fixture(scope="module")
def car():
    return make_car()


@pytest.fixture(scope="module")
def cart():
    return make_cart()


def hamel_ode(system, u_of_t):
    """Hamel's equations as an ODE on ``(q (nq,), y (k,))`` for scipy: ``qdot = T(q) rho(q) y``
    (``T`` embeds velocities into Pinocchio's coordinates), ``ydot = F + B u(t)``."""
    q = system.robot.q
    T = system.space.tangent_expr(q) if not system.space.vector_space else ca.SX.eye(system.nq)
    f = ca.Function(
        "f",
        [q, system.y, system.u],
        [ca.vertcat(T @ system.distribution.rho @ system.y, system.F + system.B @ system.u)],
    )
    return lambda t, x: np.array(f(x[: system.nq], x[system.nq :], u_of_t(t))).ravel()


def final_error(system, a, b):
    return max(np.abs(system.difference(a.q[-1], b.q[-1])).max(), np.abs(a.y[-1] - b.y[-1]).max())


@pytest.mark.parametrize("method", integrators.available())
def test_every_method_converges_at_its_order(car, method):
    """A log-log fit of the final error against h, on the car (SE(2) x R, G_D not constant) under
    constant inputs from a steered start, against a fine three-stage Gauss run."""
    q0 = car.configuration([0.0, 0.0, 0.3, 0.2])
    reference = gm.simulate(car, q0, None, 2.0, 0.01, "gauss3", u=INPUT)
    declared = integrators.get(method).order
    hs = {1: (0.2, 0.1, 0.05), 2: (0.2, 0.1, 0.05), 4: (0.4, 0.2, 0.1)}.get(declared, (1.0, 0.5, 0.25))
    errors = [final_error(car, gm.simulate(car, q0, None, 2.0, h, method, u=INPUT), reference) for h in hs]
    assert min(errors) > 1e-11  # above round-off: the fit measures the method
    assert testing.fit_order(hs, errors) > declared - 0.3


@pytest.mark.parametrize("method", ["midpoint", "projected-midpoint", "stormer-verlet"])
def test_phi_d_at_round_off(car, method):
    """The chart midpoint moves q by w = h rho(q_mid) y_mid, so A(q_mid) w = 0 to round-off;
    RK4 on the same motion for contrast (its phi_d is O(h^5) per step, not zero)."""
    q0 = car.configuration([0.5, -0.2, 0.3, 0.2])
    run = gm.simulate(car, q0, None, 4.0, 0.1, method, u=INPUT)
    assert np.abs(run.phi_d()).max() < 1e-14 * max(1.0, np.abs(run.q).max())
    assert np.abs(gm.simulate(car, q0, None, 4.0, 0.1, "rk4", u=INPUT).phi_d()).max() > 1e-9


def test_agrees_with_solve_ivp_on_hamels_equations(car):
    """Time-varying inputs, sampled at each step's midpoint and held: the midpoint converges at
    order 2 to scipy's DOP853 on Hamel's ODE with the inputs continuous."""
    u_of_t = lambda t: np.array([250.0 * np.cos(0.7 * t), 3.0 * np.sin(1.3 * t)])  # noqa: E731 (steering < 22 deg)
    q0, T = car.configuration([0.0, 0.0, 0.2, 0.1]), 6.0
    exact = solve_ivp(
        hamel_ode(car, u_of_t), (0.0, T), np.concatenate([q0, np.zeros(2)]), method="DOP853", rtol=1e-12, atol=1e-12
    )
    assert exact.success
    errors = []
    for h in (0.2, 0.1, 0.05):
        t = gm.arguments.time_grid(T, h)
        run = gm.simulate(car, q0, None, T, h, u=np.array([u_of_t(ti + h / 2) for ti in t[:-1]]))
        errors.append(
            max(
                np.abs(car.difference(exact.y[: car.nq, -1], run.q[-1])).max(),
                np.abs(exact.y[car.nq :, -1] - run.y[-1]).max(),
            )
        )
    assert abs(testing.fit_order((0.2, 0.1, 0.05), errors) - 2.0) < 0.2
    assert errors[-1] < 2e-4


def test_energy_balances_the_work(car, cart):
    """E_k - E_0 = W_k: to round-off for the midpoint on the cart (G_D constant, no potential:
    the midpoint keeps quadratic balances), at order 2 on the car (G_D varies with the steering
    angle) for the midpoint and RK4 alike (the work's midpoint quadrature)."""
    run = gm.simulate(cart, cart.neutral(), None, 3.0, 0.1, u=[0.4, -0.1])
    gain = run.energy()[-1] - run.energy()[0]  # E includes the constant potential of the raised bodies
    assert gain > 0.1 and run.work()[-1] == pytest.approx(gain, rel=1e-12)
    assert np.abs(run.energy_error()).max() < 1e-13
    q0 = car.configuration([0.0, 0.0, 0.0, 0.2])
    for method in ("midpoint", "rk4"):
        balance = [
            np.abs(gm.simulate(car, q0, None, 4.0, h, method, u=INPUT).energy_error()).max() for h in (0.2, 0.1, 0.05)
        ]
        assert abs(testing.fit_order((0.2, 0.1, 0.05), balance) - 2.0) < 0.2
    assert gm.simulate(car, q0, None, 4.0, 0.05, u=INPUT).energy()[-1] > 100  # the inputs did work


def test_a_controller_is_sampled_and_held(cart):
    """u(t, q, v) is called at the start of each step with that step's state; replaying the
    recorded inputs as an array gives the same trajectory."""
    calls = []

    def brake(t, q, v):
        calls.append((t, q.copy(), v.copy()))
        return -0.05 * v[3:]  # torques against the wheel speeds (N m per rad/s)

    v0 = cart.basis(cart.neutral()) @ np.array([1.0, 0.5])
    run = gm.simulate(cart, cart.neutral(), v0, 2.0, 0.1, u=brake)
    assert len(calls) == run.steps and calls[3][0] == pytest.approx(0.3)
    np.testing.assert_allclose(calls[3][1], run.q[3], rtol=0, atol=0)
    np.testing.assert_allclose(calls[3][2], run.velocities()[3], rtol=0, atol=1e-15)
    kinetic = run.energy() - cart.potential(cart.neutral())  # the potential is constant on the plane
    assert 0 < kinetic[-1] < 0.5 * kinetic[0] and np.all(np.diff(kinetic) < 0)
    replay = gm.simulate(cart, cart.neutral(), v0, 2.0, 0.1, u=run.u)
    np.testing.assert_array_equal(replay.z, run.z)


def test_inputs_beyond_the_limits_are_applied_and_named(car):
    q0 = car.configuration([0.0, 0.0, 0.0, 0.0])
    with pytest.warns(GeomechWarning, match="rear_axle_force input in \\[-300, 300\\] N .* exceeded by 100"):
        run = gm.simulate(car, q0, None, 1.0, 0.1, u=[400.0, 0.0])
    assert run.u[0, 0] == 400.0 and run.metrics()["max_bound_violation"] == pytest.approx(100.0)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"u": np.zeros((5, 2))}, GeomechInputError, "shape \\(steps, m\\) = \\(10, 2\\)"),
        ({"u": [np.nan, 0.0]}, GeomechInputError, "non-finite"),
        ({"u": "fast"}, GeomechInputError, "u must"),
        ({"u": lambda t, q, v: [1.0]}, GeomechInputError, "at step 0"),
        ({"method": "leapfrog"}, GeomechInputError, "unknown integration method"),
        ({"v0": [1.0, 1.0, 0.0, 0.0]}, ConstraintError, "not in D"),
        ({"h": -0.1}, GeomechInputError, "h must be a finite number > 0"),
    ],
)
def test_bad_input(car, kwargs, error, match):
    args = {"T": 1.0, "h": 0.1, **kwargs}
    with pytest.raises(error, match=match):
        gm.simulate(car, car.configuration([0.0, 0.0, 0.0, 0.0]), **args)
    with pytest.raises(GeomechInputError, match="NonholonomicSystem"):
        gm.simulate(gm.OptimalControlProblem(car), car.neutral())


def test_on_a_configuration_manifold(tmp_path):
    """The Ackermann RC car (steering hinges coupled by a holonomic linkage, N = {g = 0}): the
    forced midpoint moves in the chart of N, keeps g(q_k) and phi_d at round-off, order 2."""
    import warnings

    from test_holonomic import WHEELS, _car_urdf

    path = tmp_path / "rc_car.urdf"
    path.write_text(_car_urdf())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dropped dependent rolling rows, the projection onto N
        rc = gm.NonholonomicSystem.from_urdf(
            path,
            [gm.RollingWheel(f) for f in WHEELS] + [gm.AckermannSteering("steer_left", "steer_right")],
            root_joint="planar",
            actuators=[gm.JointTorque("rear_left"), gm.JointTorque("rear_right")],
        )
        coordinates = np.zeros(rc.nv)
        coordinates[5] = 0.3  # the left steering hinge; the right one follows on N
        q0 = rc.project_configuration(rc.configuration(coordinates), tol=1.0)
    assert rc.h == 1
    reference = gm.simulate(rc, q0, None, 0.5, 0.0125, u=[0.02, 0.01])
    hs = (0.1, 0.05, 0.025)
    runs = [gm.simulate(rc, q0, None, 0.5, h, u=[0.02, 0.01]) for h in hs]
    errors = [np.abs(rc.difference(r.q[-1], reference.q[-1])).max() for r in runs]
    assert abs(testing.fit_order(hs, errors) - 2.0) < 0.2
    assert np.abs(runs[-1].phi_d()).max() < 1e-14 and np.abs(runs[-1].holonomic_residual()).max() < 1e-14
    assert rc.pose(runs[-1].q[-1])[2] > 0.01  # it turned
