"""Holonomic constraints: the rows, the configuration manifold N = {g = 0}, its chart, the
Ackermann linkage of a car as published, and the rolling disk's steady motions."""

import warnings

import casadi as ca
import numpy as np
import pytest

import geomech as gm
from geomech.hamel import hamel_drift
from geomech.manifold import ManifoldChart


@pytest.fixture(scope="module")
def disk():
    return gm.NonholonomicSystem.from_urdf(
        gm.models.model_path("disk.urdf"),
        [gm.RollingWheel("disk", axle="y", ground_contact=True)],
        root_joint="free-flyer",
    )


# models/rc_car.urdf, a small RC car (1:10 scale): wheelbase 0.26 m, track 0.18 m, wheels of radius
# 0.05 m; two steering hinges about z carry the front wheels
L_CAR, T_CAR, R_CAR = 0.26, 0.18, 0.05


def _car_urdf():
    """The RC car's URDF text (tests/test_simulate.py writes it where it needs it)."""
    return gm.models.model_path("rc_car.urdf").read_text()


WHEELS = ("rear_left_wheel", "rear_right_wheel", "front_left_wheel", "front_right_wheel")


@pytest.fixture(scope="module")
def car_urdf():
    return gm.models.model_path("rc_car.urdf")


@pytest.fixture(scope="module")
def car(car_urdf):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        system = gm.NonholonomicSystem.from_urdf(
            car_urdf,
            [gm.RollingWheel(f) for f in WHEELS] + [gm.AckermannSteering("steer_left", "steer_right")],
            root_joint="planar",
        )
    system.caught = [str(w.message) for w in caught]
    return system


def test_ground_contact_height_row_is_the_normal_velocity(disk):
    """d/dt g = the normal component of the velocity of the wheel's material point at the contact
    (on N and off it), for the disk and for both wheels of the bicycle."""
    bike = gm.models.benchmark_bicycle()
    for system, wheels in ((disk, disk_wheels()), (bike, bike_wheels())):
        robot = system.robot
        rng = np.random.default_rng(3)
        for wheel in wheels:
            _, g = wheel.holonomic(robot)
            dg = ca.jacobian(g, robot.q) @ robot.space.tangent_expr(robot.q)
            normal = wheel.contact_velocity_rows(robot)[2, :]
            fn = ca.Function("rows", [robot.q], [dg, normal])
            for _ in range(5):
                a, b = (np.array(x) for x in fn(robot.random_configuration(rng)))
                np.testing.assert_allclose(a, b, atol=1e-12)


def disk_wheels():
    return [gm.RollingWheel("disk", axle="y", ground_contact=True)]


def bike_wheels():
    return [
        gm.RollingWheel("rear_wheel", radius=0.3, ground_contact=True),
        gm.RollingWheel("front_wheel", radius=0.35, ground_contact=True),
    ]


def test_disk_dimensions_and_projection(disk):
    assert (disk.nv, disk.h, disk.n, disk.k) == (6, 1, 5, 3)
    assert disk.constraint_names[0] == "rolling[disk].contact_height"
    q = disk.project_configuration([0, 0, 0.5, 0, 0, 0, 1])
    np.testing.assert_allclose(q, [0, 0, 0.5, 0, 0, 0, 1], atol=1e-15)
    with pytest.warns(gm.GeomechWarning, match="off N"):
        near = disk.project_configuration([0, 0, 0.5 + 1e-5, 0, 0, 0, 1])
    assert abs(disk.configuration_residual(near)[0]) < 1e-14
    with pytest.raises(gm.ConstraintError, match="from the configuration manifold"):
        disk.project_configuration([0, 0, 0.7, 0, 0, 0, 1])


def test_upright_disk_is_stable_exactly_above_sqrt_g_over_3r(disk):
    r, g = 0.5, 9.81
    critical = np.sqrt(g / (3 * r))
    q = disk.project_configuration([0, 0, r, 0, 0, 0, 1])

    def largest_real_part(spin):
        L = gm.linearize(disk, q, disk.adapted_velocity(q, [spin * r, 0, 0, 0, spin, 0]))
        assert L.steady and len(L.symmetries) == 4 and L.conserved == ["energy"]
        return L.shape_eigenvalues.real.max()

    assert largest_real_part(critical * (1 - 1e-6)) > 1e-3  # measured 5.6e-3
    assert abs(largest_real_part(critical * (1 + 1e-6))) < 1e-8  # measured 3.2e-10: a centre
    # below it the lean mode grows at lambda^2 = (g r - 3 r^2 W^2) / (5/4 r^2) (thin disk, m = 1:
    # I_axle = r^2/2, I_diameter = r^2/4): at half the critical rate lambda^2 = (3/5) g / r
    assert largest_real_part(0.5 * critical) == pytest.approx(np.sqrt(0.6 * g / r), rel=1e-10)
    assert abs(largest_real_part(2 * critical)) < 1e-12


def test_chart_of_the_manifold(disk):
    """psi_c(u) lies on N to round-off, u = E_I^T difference(c, psi_c(u)), the tangent map is
    tangent to N and the chart velocity map is its left inverse."""
    bike = gm.models.benchmark_bicycle()
    for system in (disk, bike):
        chart = ManifoldChart(system)
        fn = ca.Function("chart", [chart.c, chart.u], [chart.psi, chart.tangent, chart.to_chart])
        rng = np.random.default_rng(1)
        for c in system.manifold.samples[:3]:
            for size in (1e-3, 0.05, 0.2):
                u = size * rng.standard_normal(system.n)
                psi, tangent, to_chart = (np.array(x) for x in fn(c, u))
                psi = psi.ravel()
                assert np.abs(system.configuration_residual(psi)).max() < 1e-14
                np.testing.assert_allclose(chart.coordinates(c, psi), u, atol=1e-14)
                assert np.abs(system.manifold.differential(psi) @ tangent).max() < 1e-13
                np.testing.assert_allclose(to_chart @ tangent, np.eye(system.n), atol=1e-13)


def test_hamel_drift_is_intrinsic_on_the_manifold():
    """F from the ambient formula (the chart of Q) equals F computed in the chart of N."""
    bike = gm.models.benchmark_bicycle()
    chart = ManifoldChart(bike)
    u, y = chart.u, bike.y
    rho = chart.basis()
    G = chart.tangent.T @ chart.at(bike.robot.M) @ chart.tangent
    G_D = rho.T @ G @ rho
    Pi = ca.solve(G_D, rho.T @ G)
    F_chart = ca.substitute(hamel_drift(u, y, rho, Pi, G_D, chart.at(bike.robot.V)), u, ca.DM.zeros(bike.n))
    fn = ca.Function("F", [chart.c, y], [F_chart])
    rng = np.random.default_rng(2)
    for c in bike.manifold.samples[:3] + [bike.upright(4.0)[0]]:
        yv = rng.standard_normal(bike.k)
        expected = bike.hamel(c, yv)
        np.testing.assert_allclose(np.array(fn(c, yv)).ravel(), expected, atol=1e-12 * max(1, np.abs(expected).max()))


def test_ackermann_car_as_published(car):
    assert (car.nv, car.h, car.n, car.k) == (9, 1, 8, 2)
    # the rear sideways rows repeat; the front ones are dependent only on N (given the linkage)
    assert any(
        "rolling[rear_right_wheel].sideways" in m and "rolling[front_right_wheel].sideways" in m for m in car.caught
    )
    geometry = gm.AckermannSteering("steer_left", "steer_right").geometry(car.robot)
    assert geometry == pytest.approx((L_CAR, T_CAR, 1.0, 1.0), abs=1e-15)
    # a turn: the yaw rate is v tan(delta) / wheelbase with the bicycle equivalent delta,
    # cot(delta) = (cot(delta_l) + cot(delta_r)) / 2, v the speed of the rear axle's midpoint
    joints = {j.name: j for j in car.robot.joints}
    for left in (0.05, 0.3, -0.4):
        q = car.neutral()
        q[joints["steer_left"].idx_q] = left
        right = np.arctan(1 / (1 / np.tan(left) + T_CAR / L_CAR))  # cot(dr) - cot(dl) = t / L
        q[joints["steer_right"].idx_q] = right + 1e-4
        with pytest.warns(gm.GeomechWarning, match="off N"):
            q = car.project_configuration(q)
        assert abs(car.configuration_residual(q)[0]) < 1e-14
        delta = np.arctan(2 / (1 / np.tan(q[joints["steer_left"].idx_q]) + 1 / np.tan(q[joints["steer_right"].idx_q])))
        for column in car.basis(q).T:
            vx, vy, w = column[:3]  # the planar base's body velocity at its origin, the rear axle's midpoint
            assert abs(vy) < 1e-14
            assert w == pytest.approx(vx * np.tan(delta) / L_CAR, rel=1e-9, abs=1e-14)


def test_holonomic_bad_input(car_urdf):
    disk_path = gm.models.model_path("disk.urdf")
    free = dict(root_joint="free-flyer")
    with pytest.raises(gm.ConstraintError, match="callable"):
        gm.HolonomicConstraint(3.0)
    speed = ca.SX.sym("speed")
    with pytest.raises(gm.ConstraintError, match="depends on symbols other than the configuration q: speed"):
        gm.NonholonomicSystem.from_urdf(disk_path, [gm.HolonomicConstraint(lambda q: q[2] - speed)], **free)
    with pytest.raises(gm.ConstraintError, match="a velocity constraint A.*LinearConstraint"):
        gm.NonholonomicSystem.from_urdf(disk_path, [gm.HolonomicConstraint(lambda q: ca.SX.zeros(2, 6) + q[2])], **free)
    with pytest.raises(gm.ConstraintError, match="g not satisfiable near"):
        gm.NonholonomicSystem.from_urdf(disk_path, [gm.HolonomicConstraint(lambda q: q[2] ** 2 + 1)], **free)
    height = gm.HolonomicConstraint(lambda q: q[2] - 0.5, name="height")
    twice = gm.HolonomicConstraint(lambda q: 2 * q[2] - 1.0, name="height_again")
    with pytest.warns(gm.GeomechWarning, match=r"holonomic rows \['height_again'\] are dependent"):
        s = gm.NonholonomicSystem.from_urdf(disk_path, [height, twice], **free)
    assert s.h == 1 and s.manifold.names == ["height"]
    with pytest.raises(gm.ConstraintError, match="dependent"):
        gm.NonholonomicSystem.from_urdf(disk_path, [height, twice], on_redundant="error", **free)
    wheels = [gm.RollingWheel(f) for f in WHEELS]
    with pytest.raises(gm.ConstraintError, match="'front_left' is a continuous joint|two revolute or continuous"):
        gm.NonholonomicSystem.from_urdf(
            car_urdf, wheels + [gm.AckermannSteering("steer_left", "root_joint")], root_joint="planar"
        )
    with pytest.raises(gm.ConstraintError, match="no joint named 'nope'"):
        gm.NonholonomicSystem.from_urdf(
            car_urdf, wheels + [gm.AckermannSteering("nope", "steer_right")], root_joint="planar"
        )
    with pytest.raises(gm.ConstraintError, match="swap them"):
        gm.NonholonomicSystem.from_urdf(
            car_urdf, wheels + [gm.AckermannSteering("steer_right", "steer_left")], root_joint="planar"
        )
    # an initial state off N: projected with a report when near, refused when far
    ocp = gm.OptimalControlProblem(s)
    with pytest.warns(gm.GeomechWarning, match="off N"):
        z = ocp.state([0, 0, 0.5 + 1e-6, 0, 0, 0, 1], np.zeros(ocp.k))
    assert z[2] == pytest.approx(0.5, abs=1e-15)
    with pytest.raises(gm.ConstraintError, match="from the configuration manifold"):
        ocp.state([0, 0, 0.6, 0, 0, 0, 1], np.zeros(ocp.k))


def test_integrators_keep_the_manifold_and_the_midpoint_maps_keep_phi_d(disk):
    """Every method keeps g(q_k) = 0 to round-off (the step ends at psi(s_1) in the chart of N),
    the midpoint maps keep phi_d there too (measured: 1.1e-14 midpoint, 3.5e-15 projected midpoint;
    rk4 0.075, gauss2 0.018 at h = 0.01)."""
    ocp = gm.OptimalControlProblem(disk)
    q = disk.project_configuration([0, 0, 0.5, 0, 0, 0, 1])
    z0 = ocp.state(q, disk.adapted_velocity(q, disk.project_velocity(q, [3, 0, 0, 0.3, 6, 0])))
    assert ocp.nz == 7 + 3 + 5 + 3 and ocp.n == 5
    for method, keeps_phi_d in (
        ("midpoint", True),
        ("projected-midpoint", True),
        ("stormer-verlet", True),
        ("rk4", False),
        ("gauss2", False),
    ):
        tr = gm.integrate(ocp, z0, 0.2, 0.02, method, backend="python")
        assert np.abs(tr.holonomic_residual()).max() < 1e-15, method
        phi = np.abs(tr.phi_d()).max()
        assert (phi < 1e-13) if keeps_phi_d else (phi > 1e-6), (method, phi)
    compiled = gm.integrate(ocp, z0, 0.2, 0.02, "midpoint", backend="compiled")
    python = gm.integrate(ocp, z0, 0.2, 0.02, "midpoint", backend="python")
    np.testing.assert_allclose(compiled.z, python.z, atol=1e-12)


def _steady_turn(disk, lean=0.3, spin=15.0):
    """A steady turn of the disk: leaning, spinning at ``spin`` about its axle, the yaw rate about
    the vertical found so that the motion moves along the symmetries (linearize's off_orbit = 0)."""
    import pinocchio as pin
    from scipy.optimize import least_squares

    R = pin.utils.rpyToMatrix(lean, 0, 0)
    q = np.zeros(7)
    q[2], q[3:] = 0.5 * np.cos(lean), pin.Quaternion(R).coeffs()
    q = disk.project_configuration(q)

    def y(yaw_rate):
        w = np.array([0, spin, 0]) + yaw_rate * R.T @ [0, 0, 1]
        return disk.adapted_velocity(q, disk.project_velocity(q, np.r_[0, 0, 0, w]))

    fit = least_squares(lambda a: gm.linearize(disk, q, y(a[0])).off_orbit, [0.0], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return q, y(fit.x[0])


def test_steady_turning_of_the_disk_keeps_its_radius(disk):
    q, y = _steady_turn(disk)
    L = gm.linearize(disk, q, y)
    assert L.steady and L.stable
    a = L.velocity
    rate = a["root_joint: world rotation about z"]
    # the symmetry's eigenvalues are +-i times the yaw rate (and two zeros)
    assert np.sort(np.abs(L.symmetry_eigenvalues.imag))[-1] == pytest.approx(abs(rate), rel=1e-9)
    centre = np.array([-a["root_joint: world translation along y"], a["root_joint: world translation along x"]]) / rate
    ocp = gm.OptimalControlProblem(disk)
    z0 = ocp.state(q, y)
    spread = []
    for h in (0.02, 0.01):
        tr = gm.integrate(ocp, z0, 1.0, h, "midpoint", backend="python")
        radius = np.linalg.norm(tr.q[:, :2] - centre, axis=1)
        spread.append(radius.max() - radius.min())
        assert np.abs(tr.holonomic_residual()).max() < 1e-15
    # the radius (3.0153 m) is kept up to the method's O(h^2) error (measured: 7.6e-4, 1.9e-4 m; a
    # chart whose dependent coordinate stayed the body's z, which turns horizontal as the disk rolls,
    # jumped to a far root after a quarter turn: 9.6e-2 m at h = 0.02, 2.1 m at h = 0.0025)
    assert spread[1] < 2e-4 * radius[0]
    assert 3.5 < spread[0] / spread[1] < 4.5


def test_ackermann_car_shoots_to_a_pose(car):
    """Single shooting of the car as published, from rest to rest at (0.5, 0.05, 0.2) in T = 2
    (the wheels and the steering free at the goal): it converges (by continuation in T), the pose
    is reached, and the linkage holds along the run (measured g 5e-18, phi_d 2.4e-16)."""
    ocp = gm.OptimalControlProblem(car)
    goal = car.configuration_at_pose(0.5, 0.05, 0.2)
    bvp = gm.BoundaryValueProblem(
        ocp, (car.neutral(), np.zeros(2)), (goal, np.zeros(2)), T=2.0, free="all but the base"
    )
    result = gm.shoot(bvp, method="midpoint", h=0.1, segments=1, backend="python")
    assert result.success, result.message
    tr = result.trajectory
    np.testing.assert_allclose(car.pose(tr.q[-1]), [0.5, 0.05, 0.2], atol=1e-9)
    assert np.abs(tr.holonomic_residual()).max() < 1e-15
    assert np.abs(tr.phi_d()).max() < 1e-13
    joints = {j.name: j for j in car.robot.joints}
    left, right = (tr.q[:, joints[n].idx_q] for n in ("steer_left", "steer_right"))
    assert np.abs(left).max() > 0.05  # it steered
    # along the turn: yaw rate = v tan(delta) / wheelbase, cot(delta) = (cot(delta_l) + cot(delta_r)) / 2
    turning = np.abs(left) > 1e-3
    delta = np.arctan(2 / (1 / np.tan(left[turning]) + 1 / np.tan(right[turning])))
    V = np.array([car.velocity(q, y) for q, y in zip(tr.q[turning], tr.y[turning])])
    np.testing.assert_allclose(V[:, 2], V[:, 0] * np.tan(delta) / L_CAR, rtol=1e-9, atol=1e-14)


def test_lifted_steps_are_symplectic_on_the_manifold(disk):
    """The cotangent lifts of the maps of N are exactly symplectic between canonical chart
    coordinates (measured 6e-16 midpoint, 1.3e-15 projected midpoint, 8.9e-16 Stormer-Verlet with
    nonzero costates); a Runge-Kutta step in the moving chart is not (rk4 3.7e-5 at h = 0.05).
    Every symplectic method on this disk and on a configuration manifold of R^4 is checked by
    tests/test_manifolds.py (test_symplectic_in_canonical_chart_coordinates)."""
    from geomech import testing

    ocp = gm.OptimalControlProblem(disk)
    q = disk.project_configuration([0, 0, 0.5, 0, 0, 0, 1])
    rng = np.random.default_rng(0)
    z0 = ocp.state(
        q,
        disk.adapted_velocity(q, disk.project_velocity(q, [3, 0, 0, 0.3, 6, 0])),
        p_q=0.3 * rng.standard_normal(ocp.n),
        p_y=0.3 * rng.standard_normal(ocp.k),
    )
    assert testing.symplecticity_defect("midpoint", ocp, z0, 0.05) < 1e-13
    assert testing.symplecticity_defect("rk4", ocp, z0, 0.05) > 1e-8
