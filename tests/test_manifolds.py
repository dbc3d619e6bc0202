"""Lie-group configuration spaces end to end: the SE(2) sleigh against the R^3 sleigh and the
classical sleigh, convergence orders and symplecticity of every method on SE(2), the discrete
constraint on SE(2) and on a diff-drive cart, a goal heading of 2 pi, Suslov's problem on SO(3),
and the bad input of configurations."""

import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import geomech as gm
from geomech import testing


def _se2_state(ocp2, pose, y, p_world, p_th, p_y):
    """The SE(2) state of the R^3 sleigh's state: mu = (R^T (p_x, p_y), p_th) (the costate of the
    body-frame velocity)."""
    x, yy, th = pose
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    mu = np.concatenate([R.T @ np.asarray(p_world, float), [p_th]])
    return ocp2.state(ocp2.system.configuration([x, yy, th]), y, p_q=mu, p_y=p_y)


POSE, Y0, P_WORLD, P_TH, P_Y = (1.0, 2.0, 0.7), [0.4, 0.3], [0.1, -0.2], 0.3, [0.2, 0.1]


@pytest.fixture(scope="module")
def pair(sleigh_offset, sleigh_se2):
    o3, o2 = gm.OptimalControlProblem(sleigh_offset), gm.OptimalControlProblem(sleigh_se2)
    z3 = o3.state(list(POSE), Y0, p_q=P_WORLD + [P_TH], p_y=P_Y)
    z2 = _se2_state(o2, POSE, Y0, P_WORLD, P_TH, P_Y)
    return o3, o2, z3, z2


def test_the_se2_sleigh_is_the_r3_sleigh_and_the_classical_sleigh(sleigh_offset, sleigh_se2):
    m, J, a = 2.0, 0.5, 0.3
    rng = np.random.default_rng(4)
    for _ in range(10):
        x, y, th = rng.uniform(-3, 3, 3)
        v, w = rng.standard_normal(2)
        yy = [w * J, v * m]  # z1 = J thdot, z2 = m v (the paper's basis)
        q2 = sleigh_se2.configuration([x, y, th])
        np.testing.assert_allclose(sleigh_se2.hamel(q2, yy), sleigh_offset.hamel([x, y, th], yy), atol=1e-13)
        assert sleigh_se2.energy(q2, yy) == pytest.approx(sleigh_offset.energy([x, y, th], yy), abs=1e-13)
        # classical: vdot = a w^2, wdot = -m a v w / (J + m a^2), through ydot of the paper's basis
        zdot = sleigh_se2.hamel(q2, yy)
        assert zdot[1] / m == pytest.approx(a * w**2, abs=1e-12)
        assert zdot[0] / J == pytest.approx(-m * a * v * w / (J + m * a**2), abs=1e-12)
    assert (sleigh_se2.nq, sleigh_se2.nv, sleigh_se2.k) == (4, 3, 2)
    np.testing.assert_allclose(sleigh_se2.basis(sleigh_se2.neutral()), [[0, 1 / m], [0, 0], [1 / J, 0]])


def test_both_formulations_have_one_hamiltonian(pair):
    o3, o2, z3, z2 = pair
    assert o2.hamiltonian(z2) == pytest.approx(o3.hamiltonian(z3), abs=1e-14)
    assert o2.nz == 4 + 2 + 3 + 2 and o2.N == 5


@pytest.fixture(scope="module")
def exact_flow(pair):
    """The R^3 flow by DOP853 at rtol 1e-13 (the reference: SE(2) and R^3 are one system)."""
    o3, _, z3, _ = pair
    T = 1.0
    sol = solve_ivp(lambda t, z: o3.vector_field(z), (0, T), z3, method="DOP853", rtol=1e-13, atol=1e-13)
    return T, sol.y[:, -1]


def _se2_error(o2, z_se2, z_r3):
    pose = o2.system.pose(z_se2[:4])
    return max(
        np.abs(pose[:2] - z_r3[:2]).max(),
        abs(np.angle(np.exp(1j * (pose[2] - z_r3[2])))),
        np.abs(z_se2[4:6] - z_r3[3:5]).max(),
    )


@pytest.mark.parametrize("name", gm.integrators.available())
def test_every_method_converges_at_its_order_on_se2(pair, exact_flow, name):
    _, o2, _, z2 = pair
    T, reference = exact_flow
    method = gm.integrators.get(name)
    hs = {1: [0.1, 0.05, 0.025], 2: [0.2, 0.1, 0.05], 4: [0.25, 0.125, 0.0625], 6: [0.5, 0.25, 0.125]}[method.order]
    errors = [_se2_error(o2, gm.integrate(o2, z2, T, h, name, backend="python").z[-1], reference) for h in hs]
    assert min(errors) > 1e-13, errors  # above round-off: the fit measures the method
    assert testing.fit_order(hs, errors) == pytest.approx(method.order, abs=0.3), errors


SYMPLECTIC = [m for m in gm.integrators.available() if gm.integrators.get(m).symplectic]


def _random_state(system, seed=8):
    """A random state: on ``N = {g = 0}`` a random configuration projected onto it."""
    ocp = gm.OptimalControlProblem(system)
    rng = np.random.default_rng(seed)
    q = system.random_configuration(rng)
    if system.h:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", gm.GeomechWarning)  # "off N; using its projection"
            q = system.project_configuration(q, tol=np.inf)
    z = ocp.state(
        q,
        rng.standard_normal(system.k) * 0.5,
        p_q=rng.standard_normal(system.n) * 0.5,
        p_y=rng.standard_normal(system.k) * 0.5,
    )
    return ocp, z


def _rolling_disk_state(disk, lean=0.3, seed=8):
    """The disk on the ground leaning by ``lean``, rolling and turning, with random costates."""
    import pinocchio as pin

    ocp = gm.OptimalControlProblem(disk)
    rng = np.random.default_rng(seed)
    q = np.zeros(7)
    q[2], q[3:] = 0.5 * np.cos(lean), pin.Quaternion(pin.utils.rpyToMatrix(lean, 0, 0)).coeffs()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gm.GeomechWarning)
        q = disk.project_configuration(q)
    y = disk.adapted_velocity(q, disk.project_velocity(q, [2, 0, 0, 0.3, 4, 0.5]))
    return ocp, ocp.state(q, y, p_q=0.5 * rng.standard_normal(disk.n), p_y=0.5 * rng.standard_normal(disk.k))


#: the system fixtures of the symplecticity test, each with the steps (h, h/2) at which the defect of
#: a method not symplectic there is measured: non-abelian groups (SE(2), SE(2) x SO(2)^2, SO(3), and
#: N = {g = 0} in SE(3), the disk rolling on the ground), and configuration manifolds N of R^4 and
#: R^3 x SO(2) (the terrain sleigh), where every symplectic tableau stays exactly symplectic
SYMPLECTICITY_SYSTEMS = {
    "sleigh_se2": (0.2, 0.1),
    "diff_drive": (0.2, 0.1),
    "suslov": (0.2, 0.1),
    "ground_disk": (0.1, 0.05),
    "terrain_sleigh_r4": None,
    "terrain_sleigh_so2": None,
}
#: the disk's kernels take seconds to build: on it a lifted map, a composition and two tableaus
#: (gauss3's defect there: 5.8e-8, 4.2e-10 at h = 0.1, 0.05, measured; 20 s)
ON_THE_DISK = ("midpoint", "stormer-verlet", "gauss1", "gauss2")
SYMPLECTICITY_CASES = [
    (which, name)
    for which in SYMPLECTICITY_SYSTEMS
    for name in SYMPLECTIC
    if which != "ground_disk" or name in ON_THE_DISK
]


@pytest.mark.parametrize("which, name", SYMPLECTICITY_CASES)
def test_symplectic_in_canonical_chart_coordinates(request, which, name):
    """Every method declared symplectic on the system has a symplectic step between the canonical
    coordinates of the charts at its two ends, holonomic rows or not; the Gauss-Legendre
    (Munthe-Kaas) methods declare that they are not where the charts differ by more than a
    translation, and their defect there is small but real, O(h^(2s+1)) (measured on the disk on
    the ground at h = 0.1, 0.05: gauss1 5.4e-3, 7.0e-4; gauss2 2.2e-5, 6.3e-7; gauss3 5.8e-8,
    4.2e-10; on the terrain sleigh, N in R^4 or R^3 x SO(2), gauss1-3 below 5e-16). The exact
    steps measure at most 8.6e-14 at h = 0.2 (the triple jump on the terrain sleigh); a tableau
    declared symplectic where it is not fails the check (gauss3 on SE(2): 4.1e-10)."""
    system = request.getfixturevalue(which)
    ocp, z = _rolling_disk_state(system) if which == "ground_disk" else _random_state(system)
    method = gm.integrators.get(name)
    if method.symplectic_on(system):
        testing.check_symplectic(name, ocp, z, 0.2, tol=1e-12)
    else:
        assert name.startswith("gauss")
        hs = SYMPLECTICITY_SYSTEMS[which]
        defects = [testing.symplecticity_defect(name, ocp, z, h) for h in hs]
        assert min(defects) > 1e-13, defects  # above round-off: the ratio measures the defect
        assert np.log2(defects[0] / defects[1]) == pytest.approx(method.order + 1, abs=0.5), defects


def test_symplectic_on_reads_the_space_not_the_holonomic_rows(
    terrain_sleigh_r4, terrain_sleigh_so2, ground_disk, sleigh_se2
):
    gauss = gm.integrators.get("gauss2")
    assert terrain_sleigh_r4.h == terrain_sleigh_so2.h == ground_disk.h == 1
    assert gauss.symplectic_on(terrain_sleigh_r4) and gauss.symplectic_on(terrain_sleigh_so2)
    assert not gauss.symplectic_on(ground_disk) and not gauss.symplectic_on(sleigh_se2.space)
    assert gm.integrators.get("midpoint").symplectic_on(ground_disk)
    assert not gm.integrators.get("rk4").symplectic_on(terrain_sleigh_r4)


def test_the_canonical_check_is_not_trivial(sleigh_se2):
    """RK4 is not symplectic on SE(2) either; and the raw dz1/dz0 of a symplectic step, in the
    non-canonical (q (+) d, mu) coordinates, is not symplectic: the check needs the charts."""
    ocp = gm.OptimalControlProblem(sleigh_se2)
    z = _se2_state(ocp, POSE, Y0, P_WORLD, P_TH, P_Y)
    assert testing.symplecticity_defect("rk4", ocp, z, 0.2) > 1e-7
    z1, J = gm.integrators.step_jacobian(gm.integrators.get("midpoint"), ocp, z, 0.2)
    Jt = gm.integrators.tangent_jacobian(ocp, z, z1, J)
    Om = testing.symplectic_form(ocp.N)
    assert np.abs(Jt.T @ Om @ Jt - Om).max() > 1e-6


@pytest.mark.parametrize("name", ["midpoint", "stormer-verlet"])
@pytest.mark.parametrize("which", ["sleigh_se2", "diff_drive"])
def test_phi_d_at_round_off(systems, which, name):
    system = systems[which]
    ocp = gm.OptimalControlProblem(system)
    q0 = system.configuration_at_pose(1.0, -1.0, -0.3)
    z0 = ocp.state(q0, [0.5, 0.8], p_q=0.1 * np.ones(system.nv), p_y=[0.2, -0.4])
    run = gm.integrate(ocp, z0, 2.0, 0.01, name, backend="python")
    assert np.abs(run.phi_d()).max() < 1e-13
    rk4 = gm.integrate(ocp, z0, 2.0, 0.01, "rk4", backend="python")
    assert np.abs(rk4.phi_d()).max() > 1e-10  # the diagnostic sees what a non-geometric method does


def test_diff_drive_from_heading_zero_and_through_it(diff_drive):
    """Free motion turning through heading 0, with the closed-form and with the automatic basis
    (the wheel-frame rolling rows keep the same dependent row at every heading)."""
    ocp = gm.OptimalControlProblem(diff_drive)
    q0 = diff_drive.configuration_at_pose(0.0, 0.0, -0.3)
    run = gm.integrate(ocp, ocp.state(q0, [0.5, 0.6]), 2.0, 0.01, "midpoint", backend="python")
    headings = np.array([diff_drive.pose(q)[2] for q in run.q])
    assert headings[0] < 0 < headings[-1]
    assert np.abs(run.energy_error()).max() < 1e-10
    assert np.abs(run.constraint_residual()).max() < 1e-13
    # the rolling constraint of each wheel holds along the discrete path: phi_d at round-off
    assert np.abs(run.phi_d()).max() < 1e-13
    auto = gm.models.diff_drive(basis=None)
    assert auto.k == 2
    q_zero = auto.configuration_at_pose(0.0, 0.0, 0.0)
    qdot = np.array([0.5, 0.0, 0.6, (0.5 - 0.2 * 0.6) / 0.1, (0.5 + 0.2 * 0.6) / 0.1])
    ocp_auto = gm.OptimalControlProblem(auto)
    z0 = ocp_auto.state(q_zero, qdot=qdot)
    run_auto = gm.integrate(ocp_auto, z0, 1.0, 0.01, "midpoint", backend="python")
    np.testing.assert_allclose(
        diff_drive.pose(run_auto.q[-1]),
        diff_drive.pose(run.q[0]) * 0
        + diff_drive.pose(
            gm.integrate(ocp, ocp.state(q_zero, [0.5, 0.6]), 1.0, 0.01, "midpoint", backend="python").q[-1]
        ),
        atol=1e-10,
    )


def test_a_continuous_heading_needs_no_wrapping(sleigh, sleigh_se2):
    """On SE(2) a goal heading of 2 pi is the start heading: the maneuver is the straight one; on
    R^3 (a revolute heading) it is a full turn, which costs more."""
    o2, o3 = gm.OptimalControlProblem(sleigh_se2), gm.OptimalControlProblem(sleigh)
    start2 = (sleigh_se2.configuration([0.0, 0.0, 0.0]), [0.0, 0.0])
    costs = {}
    for heading in (0.0, 2 * np.pi):
        goal = (sleigh_se2.configuration([1.0, 0.0, heading]), [0.0, 0.0])
        result = gm.shoot(gm.BoundaryValueProblem(o2, start2, goal, 2.0), "midpoint", h=0.1)
        assert result.success, result.message
        costs[heading] = result.cost
    assert costs[2 * np.pi] == pytest.approx(costs[0.0], rel=1e-10)
    turn = gm.shoot(gm.BoundaryValueProblem(o3, [0, 0, 0, 0, 0], [1, 0, 2 * np.pi, 0, 0], 2.0), "midpoint", h=0.1)
    assert turn.success and turn.cost > 2 * costs[0.0]


def test_one_maneuver_on_se2_and_on_r3_has_one_cost(sleigh_offset, sleigh_se2):
    """The U-turn of the offset sleigh solved on both configuration spaces: the costs differ by
    the discretisation error only (they are two O(h^2) discretisations of one problem), and the
    difference shrinks by about 4 when h halves."""
    o3, o2 = gm.OptimalControlProblem(sleigh_offset), gm.OptimalControlProblem(sleigh_se2)
    gaps = []
    for h in (0.1, 0.05):
        r3 = gm.shoot(gm.BoundaryValueProblem(o3, [0, 0, 0, 0, 0], [0, 1, np.pi, 0, 0], 4.0), "midpoint", h=h)
        start, goal = (sleigh_se2.configuration([0, 0, 0]), [0, 0]), (sleigh_se2.configuration([0, 1, np.pi]), [0, 0])
        r2 = gm.shoot(gm.BoundaryValueProblem(o2, start, goal, 4.0), "midpoint", h=h)
        assert r3.success and r2.success, (r3.message, r2.message)
        assert r2.residual < 1e-9
        gaps.append(abs(r2.cost - r3.cost) / r3.cost)
    assert gaps[0] < 2e-2 and gaps[1] < gaps[0] / 2.5, gaps


def test_suslov_conserves_energy_and_the_constraint_and_matches_the_closed_form(suslov):
    """e = e3, I = [[I1, 0, I13], [0, I2, 0], [I13, 0, I3]]: I1 w1' = -I13 w1 w2, I2 w2' = I13 w1^2,
    solved by w1 = A sech(c t), w2 = A sqrt(I1/I2) tanh(c t), c = I13 A / sqrt(I1 I2)."""
    I1, I2, I13 = 2.0, 3.0, 0.3
    A = 0.8
    c = I13 * A / np.sqrt(I1 * I2)
    ocp = gm.OptimalControlProblem(suslov)
    q0 = suslov.configuration([0.2, -0.1, 0.4])
    z0 = ocp.state(q0, [A, 0.0])
    T = 3.0
    exact = lambda t: np.array([A / np.cosh(c * t), A * np.sqrt(I1 / I2) * np.tanh(c * t)])  # noqa: E731
    # Hamel's equations are the Euler-Poincare-Suslov equations
    w = np.array([0.3, -0.7])
    np.testing.assert_allclose(suslov.hamel(q0, w), [-I13 * w[0] * w[1] / I1, I13 * w[0] ** 2 / I2], atol=1e-14)
    errors = []
    for h in (0.1, 0.05, 0.025):
        run = gm.integrate(ocp, z0, T, h, "midpoint", backend="python")
        errors.append(np.abs(run.y[-1] - exact(T)).max())
        assert np.abs(run.energy_error()).max() < 1e-12
        assert np.abs(run.phi_d()).max() < 1e-13
        assert np.abs(run.constraint_residual()).max() < 1e-14
        norms = np.linalg.norm(run.q, axis=1)
        assert np.abs(norms - 1).max() < 1e-12  # the quaternion stays a unit quaternion
    assert testing.fit_order([0.1, 0.05, 0.025], errors) == pytest.approx(2.0, abs=0.3), errors


def test_bad_configurations_name_the_joint_and_the_sizes(diff_drive, suslov):
    ocp = gm.OptimalControlProblem(diff_drive)
    q = diff_drive.neutral()
    with pytest.raises(gm.GeomechInputError, match=r"nq = 8 entries.*nv = 5 entries"):
        ocp.state(np.zeros(5), [0, 0])
    bad = q.copy()
    bad[4:6] = [1.0, 1e-6]  # the left wheel's (cos, sin), off the unit circle by 5e-13: accepted
    ocp.state(bad, [0, 0])
    bad[4:6] = [1.0, 1e-3]
    with pytest.raises(gm.GeomechInputError, match="unit complex number.*left_wheel_joint"):
        ocp.state(bad, [0, 0])
    with pytest.raises(gm.GeomechInputError, match=r"p_q must have shape \(5,\)"):
        ocp.state(q, [0, 0], p_q=np.zeros(8))
    with pytest.raises(gm.GeomechInputError, match=r"quaternion of joint 'ball'"):
        suslov.basis([0.0, 0.0, 0.0, 2.0])
    with pytest.raises(gm.GeomechInputError, match="root_joint must be"):
        gm.NonholonomicSystem.from_urdf(gm.models.model_path("diff_drive.urdf"), [], root_joint="wheel")
    # coordinates with angles are converted, not taken for q
    np.testing.assert_allclose(diff_drive.configuration([0, 0, np.pi, 0, 0])[2:4], [-1, 0], atol=1e-15)


def test_a_planar_base_has_a_pose(sleigh, sleigh_se2, suslov):
    for system, q in ((sleigh, [1.0, 2.0, 0.5]), (sleigh_se2, sleigh_se2.configuration([1.0, 2.0, 0.5]))):
        assert system.has_planar_base
        np.testing.assert_allclose(system.pose(q), [1.0, 2.0, 0.5], atol=1e-15)
        np.testing.assert_allclose(system.configuration_at_pose(1.0, 2.0, 0.5), q, atol=1e-15)
    assert not suslov.has_planar_base
    with pytest.raises(gm.GeomechInputError, match="no planar base"):
        suslov.pose(suslov.neutral())


def test_the_direct_cross_check_on_se2(sleigh_se2):
    """The U-turn on SE(2): shooting's O(h^2) cost error against Hermite-Simpson collocation in
    the exponential chart at the start (geomech.direct.solve_bvp_direct)."""
    from geomech.direct import solve_bvp_direct

    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(root="planar"))
    system = ocp.system
    bvp = gm.BoundaryValueProblem(
        ocp, (system.configuration([0, 0, 0]), [0, 0]), (system.configuration([0, 1, np.pi]), [0, 0]), 4.0
    )
    direct = solve_bvp_direct(bvp, 80)
    assert direct.success, direct.message
    assert direct.q.shape == (81, 4)
    np.testing.assert_allclose(system.pose(direct.q[-1]), [0, 1, np.pi], atol=1e-9)
    coarse, fine = (gm.shoot(bvp, "midpoint", h=h) for h in (0.05, 0.025))
    assert coarse.success and fine.success
    e1, e2 = coarse.cost - direct.cost, fine.cost - direct.cost
    assert 3.8 < e1 / e2 < 4.2, (e1, e2)
    assert abs((4 * fine.cost - coarse.cost) / 3 - direct.cost) / direct.cost < 3e-5


def test_free_joints_end_where_they_end(diff_drive):
    """A base maneuver of the cart with the wheel angles free: the transversality condition
    mu(T) = 0 on the wheels replaces their goal, and the base reaches its pose."""
    ocp = gm.OptimalControlProblem(diff_drive)
    start = (diff_drive.configuration_at_pose(0, 0, 0), [0.0, 0.0])
    goal = (diff_drive.configuration_at_pose(0.487, 0.0987, 0.4), [0.0, 0.0])
    bvp = gm.BoundaryValueProblem(ocp, start, goal, 2.0, free="all but the base")
    assert bvp.free == ("left_wheel_joint", "right_wheel_joint")
    result = gm.shoot(bvp, "midpoint", h=0.1)
    assert result.success and result.residual < 1e-9, result.message
    np.testing.assert_allclose(diff_drive.pose(result.trajectory.q[-1]), [0.487, 0.0987, 0.4], atol=1e-9)
    np.testing.assert_allclose(result.trajectory.p_q[-1][3:], 0.0, atol=1e-9)
    wheel = diff_drive.space.difference(start[0], result.trajectory.q[-1])[3:]
    assert np.abs(wheel).max() > 1.0  # the wheels turned: their goal (neutral) was not imposed
    with pytest.raises(gm.GeomechInputError, match="not joints"):
        gm.BoundaryValueProblem(ocp, start, goal, 2.0, free=["caster"])
