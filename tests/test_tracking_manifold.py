"""Tracking on a configuration manifold N = {g = 0}: gm.lqr and gm.MPC on the RC car
(models/rc_car.urdf, its steering hinges coupled by the Ackermann linkage, h = 1; torques on the
rear wheels and the left steering hinge). The controllers work in the chart of N (n = nv - h = 8
configuration coordinates, the right hinge's angle independent): the linearised step is the
forced step's in that chart, the plant's g(q) stays at round-off, and tracking converges on the
nominal plant and on a perturbed one. A measured configuration is read on N (its projection), by
both controllers and without a warning per call."""

import re
import warnings

import numpy as np
import pytest
from test_holonomic import WHEELS

import geomech as gm
from geomech.errors import GeomechWarning
from geomech.forced import forced_kernels, forced_step
from geomech.tracking import closedloop, compiled
from geomech.tracking.stage import linearize_along, stage_functions

H = 0.05
SPEED = 0.5  # m/s, straight ahead
LIMIT = 0.5  # N m, every input

pytestmark = pytest.mark.skipif(bool(compiled.available()), reason=f"the compiled MPC: {compiled.available()}")


def rc_car(urdf=None, name="rc_car"):
    actuators = [gm.JointTorque(j, limit=LIMIT) for j in ("rear_left", "rear_right", "steer_left")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dropped dependent rolling rows
        return gm.NonholonomicSystem.from_urdf(
            urdf or gm.models.model_path("rc_car.urdf"),
            [gm.RollingWheel(f) for f in WHEELS] + [gm.AckermannSteering("steer_left", "steer_right")],
            root_joint="planar",
            actuators=actuators,
            name=name,
        )


def straight_velocity(car, radius=0.05):
    v = np.zeros(car.nv)
    v[0] = SPEED
    for j in car.robot.joints:
        if j.kind == "continuous":
            v[j.idx_v] = SPEED / radius
    return v


@pytest.fixture(scope="module")
def car():
    return rc_car()


@pytest.fixture(scope="module")
def ocp(car):
    return gm.OptimalControlProblem(car)


@pytest.fixture(scope="module")
def maneuver(car):
    """At 0.5 m/s, steering pulses on the left hinge (8 s; it ends near (3.98, -0.14) heading
    -0.18 rad): a trajectory of the model itself at the controller's step."""
    t = H * np.arange(160)
    u = np.zeros((t.size, 3))
    u[(t >= 1.0) & (t < 1.5), 2] = 5e-5
    u[(t >= 1.5) & (t < 2.5), 2] = -5e-5
    u[(t >= 2.5) & (t < 3.0), 2] = 5e-5
    return gm.simulate(car, car.neutral(), straight_velocity(car), t.size * H, H, u=u)


@pytest.fixture
def mpc(ocp, maneuver):
    """The MPC of the maneuver (a fresh plan: reset)."""
    controller = _mpc(ocp, maneuver)
    controller.reset()
    return controller


_MPCS = {}


def _mpc(ocp, maneuver):
    if id(maneuver) not in _MPCS:
        _MPCS[id(maneuver)] = gm.MPC(ocp, maneuver, 1.0, H)
    return _MPCS[id(maneuver)]


def heavy_car():
    """Every mass +20 %, wheels 3 % smaller."""
    text = gm.models.model_path("rc_car.urdf").read_text()
    text = re.sub(r'mass value="([0-9.eE+-]+)"', lambda m: f'mass value="{1.2 * float(m.group(1))}"', text)
    assert 'radius="0.05"' in text
    return text.replace('radius="0.05"', 'radius="0.0485"')


def test_linearisation_in_the_chart_of_N_matches_finite_differences(car):
    """A_k, B_k by the implicit function theorem against central differences of the forced step,
    both in the chart of N (8 + 2 tangent coordinates), at states moved off a trajectory along N."""
    functions = stage_functions(car, "midpoint")
    assert (functions.n, functions.nx) == (8, 10)
    kernels = forced_kernels(car, "midpoint")
    rng = np.random.default_rng(1)
    X = [np.concatenate([car.neutral(), [0.3, 0.5]])]
    U = rng.normal(0.0, 0.002, (3, 3))
    for u in U:
        X.append(forced_step(kernels, X[-1], u, H)[0])
    X = np.array(X)

    def retract(x, d):
        return np.array(functions.retract(x, d)).ravel()

    X[1:] = [retract(x, rng.normal(0.0, 0.01, 10)) for x in X[1:]]
    assert max(np.abs(car.configuration_residual(x[: car.nq])).max() for x in X) < 1e-14
    A, B, b = linearize_along(functions, X, U, H)

    def step(k, d, du):
        z = forced_step(kernels, retract(X[k], d), U[k] + du, H)[0]
        return np.array(functions.local(X[k + 1], z)).ravel()

    eps, zero = 1e-6, np.zeros(10)
    for k in range(len(U)):
        A_fd = np.column_stack(
            [(step(k, eps * e, 0 * U[k]) - step(k, -eps * e, 0 * U[k])) / (2 * eps) for e in np.eye(10)]
        )
        B_fd = np.column_stack([(step(k, zero, eps * e) - step(k, zero, -eps * e)) / (2 * eps) for e in np.eye(3)])
        np.testing.assert_allclose(A[k], A_fd, atol=1e-7 * max(1.0, np.abs(A_fd).max()))
        np.testing.assert_allclose(B[k], B_fd, atol=1e-7 * max(1.0, np.abs(B_fd).max()))
        np.testing.assert_allclose(b[k], step(k, zero, 0 * U[k]), atol=1e-14)
    assert np.abs(b).max() > 1e-3  # the states were moved off the trajectory: the defects are real


def test_a_measurement_off_N_is_read_on_N(car, ocp, maneuver, mpc):
    """A configuration 1e-3 rad off N (a noisy hinge angle) gives the control of its projection onto
    N, for the LQR and for the MPC, and no GeomechWarning (a sensor's reading is expected off N).
    Read in the chart without the projection (as the LQR did), the dependent hinge's reading was
    thrown away: its drive torques were -6.9e-6 N m instead of 1.7e-4 N m here."""
    law = gm.lqr(maneuver, ocp=ocp)
    off = np.zeros(car.nv)
    off[5] = 1e-3  # the left hinge: the dependent coordinate
    q_off = car.integrate(maneuver.q[20], off)
    assert np.abs(car.configuration_residual(q_off)).max() > 1e-4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GeomechWarning)
        q_on = car.project_configuration(q_off, tol=1.0)
    v = car.velocity(q_on, maneuver.y[20])
    t = 20 * H
    with warnings.catch_warnings():
        warnings.simplefilter("error", GeomechWarning)
        u_off = law.control(t, q_off, v)
        mpc.reset()
        mpc_off = mpc.step(t, q_off, v)
    u_on = law.control(t, q_on, v)
    np.testing.assert_allclose(u_off, u_on, rtol=0, atol=1e-12 * np.abs(u_on).max())
    assert np.abs(u_on - law.U[20]).max() > 1e-5  # a real correction
    mpc.reset()
    mpc_on = mpc.step(t, q_on, v)
    np.testing.assert_allclose(mpc_off, mpc_on, rtol=0, atol=1e-6 * np.abs(mpc_on).max())  # the QP's tolerance


@pytest.mark.parametrize("controller", ["lqr", "mpc"])
def test_nominal_plant_converges_on_N(car, ocp, controller):
    """The plant is the model: from 4 cm, 3 cm and 0.08 rad off a straight run at 0.5 m/s the error
    decays geometrically (measured: 0.08 to 5e-6 in 10 s), the plant's g(q) at round-off."""
    v0 = straight_velocity(car)
    straight = gm.simulate(car, car.neutral(), v0, 12.0, H)
    law = gm.lqr(straight, ocp=ocp) if controller == "lqr" else gm.MPC(ocp, straight, 1.0, H)
    report = closedloop.closed_loop(car, law, car.configuration_at_pose(0.04, -0.03, 0.08), v0, 10.0)
    error = report.configuration_error
    every_2s = error[::40]
    assert error[0] == pytest.approx(0.08)
    assert np.all(every_2s[1:] < 0.5 * every_2s[:-1])
    assert error[-1] < 1e-4
    assert np.abs(report.trajectory.holonomic_residual()).max() < 1e-14
    assert np.abs(report.trajectory.phi_d()).max() < 1e-13


@pytest.mark.parametrize("controller", ["lqr", "mpc"])
def test_perturbed_plant_tracks_the_maneuver_on_N(ocp, maneuver, mpc, controller, tmp_path):
    """Masses +20 %, wheels 3 % smaller, a start 2 cm, 3 cm and 0.05 rad off, seeded sensor noise
    (1 mm / 1 mrad, off N): open loop the car ends 12 cm off; closed loop within 5 mm and 0.01 rad
    (measured 1.0 mm, 1.4 mrad), its g(q) at round-off, no bound violated, no MPC fallback."""
    path = tmp_path / "heavy.urdf"
    path.write_text(heavy_car())
    plant = rc_car(path, name="heavy")
    T = 6.0
    steps = int(round(T / H))
    car = ocp.system
    v0 = straight_velocity(plant, 0.0485)
    q0 = car.configuration_at_pose(0.02, -0.03, 0.05)
    open_loop = gm.simulate(plant, q0, v0, T, H, u=maneuver.u[:steps])
    drift = np.hypot(*(plant.pose(open_loop.q[-1])[:2] - car.pose(maneuver.q[steps])[:2]))
    assert drift > 0.03
    law = gm.lqr(maneuver, ocp=ocp) if controller == "lqr" else mpc
    with warnings.catch_warnings():
        warnings.simplefilter("error", GeomechWarning)
        report = closedloop.closed_loop(plant, law, q0, v0, T, noise=(1e-3, 1e-2), seed=3)
    assert report.final["position"] < 0.005 and report.final["heading"] < 0.01
    assert np.abs(report.trajectory.holonomic_residual()).max() < 1e-14
    assert report.bound_violation == 0.0, report.violations
    if controller == "mpc":
        assert law.statistics.fallbacks == 0
