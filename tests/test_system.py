"""Systems: the sleigh builder vs its URDF, distribution identities, Hamel equations, bad input."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import geomech as gm
from geomech import testing

from conftest import random_chain_model


def test_public_api_shapes(sleigh):
    q = [1.0, 1.0, np.pi]
    assert (sleigh.n, sleigh.k) == (3, 2)
    assert sleigh.mass_matrix(q).shape == (3, 3)
    assert sleigh.constraint_matrix(q).shape == (1, 3)
    assert sleigh.basis(np.array(q)).shape == (3, 2)
    assert sleigh.projector(q).shape == (3, 3)
    assert sleigh.hamel(q, [0.1, 0.2]).shape == (2,)
    assert sleigh.hamel(q, [0.1, 0.2], u=[1.0, 2.0]).shape == (2,)


def test_sleigh_builder_agrees_with_urdf(sleigh):
    path = gm.models.model_path("chaplygin_sleigh.urdf")
    from_file = gm.NonholonomicSystem.from_urdf(path, [gm.KnifeEdge("blade", axis="-y")])
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = from_file.robot.random_configuration(rng)
        np.testing.assert_allclose(from_file.mass_matrix(q), sleigh.mass_matrix(q), atol=1e-14)
        np.testing.assert_allclose(from_file.constraint_matrix(q), sleigh.constraint_matrix(q), atol=1e-14)
    # the builder's parameters reach the model: M = [[m, 0, -m a s], [0, m, m a c], [., ., J + m a^2]]
    m, J, a = 2.0, 0.5, 0.3
    s = gm.models.chaplygin_sleigh(m=m, J=J, a=a)
    th = 0.7
    expected = np.array(
        [
            [m, 0, -m * a * np.sin(th)],
            [0, m, m * a * np.cos(th)],
            [-m * a * np.sin(th), m * a * np.cos(th), J + m * a**2],
        ]
    )
    np.testing.assert_allclose(s.mass_matrix([0.3, -0.2, th]), expected, atol=1e-14)


def test_sleigh_constraint_and_paper_basis(sleigh_offset):
    th = 0.4
    np.testing.assert_allclose(sleigh_offset.constraint_matrix([0, 0, th]), [[np.sin(th), -np.cos(th), 0]], atol=1e-15)
    m, J = 2.0, 0.5
    np.testing.assert_allclose(
        sleigh_offset.basis([0, 0, th]), [[0, np.cos(th) / m], [0, np.sin(th) / m], [1 / J, 0]], atol=1e-15
    )


def _check_all(system, seed=0, count=20):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        testing.check_distribution(system, system.robot.random_configuration(rng, scale=3.0))


@pytest.mark.parametrize("name", ["sleigh", "sleigh_offset", "disk"])
def test_distribution_identities(systems, name):
    _check_all(systems[name])


def test_distribution_identities_automatic_basis():
    sleigh = gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3, basis=None)
    assert sleigh.distribution.automatic
    for th in np.linspace(-1.2, 1.2, 7):  # the automatic basis is local: around th = 0
        testing.check_distribution(sleigh, np.array([0.5, -0.3, th]))
    disk = gm.models.rolling_disk(basis=None)
    testing.check_distribution(disk, np.array([0.1, 0.2, 0.3, 0.4]))


def test_automatic_basis_degenerates_with_a_clear_error():
    sleigh = gm.models.chaplygin_sleigh(basis=None)
    with pytest.raises(gm.BasisError, match=r"degenerates at q = .*choose another basis"):
        sleigh.basis([0.0, 0.0, np.pi / 2])


def test_checks_catch_a_wrong_projector(sleigh_offset):
    # geomech.testing must fail on a broken distribution: swap P for the Euclidean projector
    class Broken:
        name = "broken"
        k = 2

        def __init__(self, system):
            self.s = system
            self.distribution = self

        def mass_matrix(self, q):
            return self.s.mass_matrix(q)

        def evaluate(self, q):
            A, rho, Pi, P, G = self.s.distribution.evaluate(q)
            Pe = np.eye(3) - A.T @ np.linalg.solve(A @ A.T, A)
            return A, rho, Pi, Pe, G

    with pytest.raises(AssertionError, match="M P - P\\^T M"):
        testing.check_distribution(Broken(sleigh_offset), np.array([0.0, 0.0, 0.5]))


def test_hamel_reproduces_the_classical_sleigh(sleigh_offset):
    m, J, a = 2.0, 0.5, 0.3
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = sleigh_offset.robot.random_configuration(rng)
        y = rng.standard_normal(2)
        v, w = y[1] / m, y[0] / J  # forward speed and yaw rate in the paper's basis
        ydot = sleigh_offset.hamel(q, y)
        vdot, wdot = ydot[1] / m, ydot[0] / J
        assert vdot == pytest.approx(a * w**2, abs=1e-13)
        assert wdot == pytest.approx(-m * a * v * w / (J + m * a**2), abs=1e-13)


def test_paper_sleigh_has_zero_drift(sleigh):
    rng = np.random.default_rng(3)
    for _ in range(5):
        np.testing.assert_allclose(
            sleigh.hamel(sleigh.robot.random_configuration(rng), rng.standard_normal(2)), 0.0, atol=1e-14
        )


def _chain_system():
    model = random_chain_model()
    robot = gm.RobotModel(model)

    # two generic nonholonomic one-forms written with casadi operations
    def A(q):
        return ca.vertcat(
            ca.horzcat(ca.sin(q[3]), -ca.cos(q[3]), 0.3, 0, 0, 0, 0, 0),
            ca.horzcat(0, 0.2, ca.cos(q[5]), 1.0, 0, 0, ca.sin(q[0]), 0),
        )

    return gm.NonholonomicSystem(robot, [gm.LinearConstraint(A, "generic")], basis=None, basis_reference=np.zeros(8))


@pytest.mark.parametrize("name", ["sleigh_offset", "disk", "chain"])
def test_hamel_agrees_with_rnea(systems, name):
    system = _chain_system() if name == "chain" else systems[name]
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(20):
        q = system.robot.random_configuration(rng, scale=0.3) * (0.3 if name == "chain" else 1.0)
        y, u = rng.standard_normal(system.k), rng.standard_normal(system.m)
        ydot = system.hamel(q, y, u)
        worst = max(worst, np.abs(ydot - testing.hamel_from_rnea(system, q, y, u)).max() / max(1, np.abs(ydot).max()))
    assert worst < 1e-10


@pytest.mark.parametrize("name", ["sleigh_offset", "disk"])
def test_free_motion_conserves_energy_and_constraint(systems, name):
    system = systems[name]
    rng = np.random.default_rng(5)
    q0, y0 = system.robot.random_configuration(rng), rng.standard_normal(system.k)

    def rhs(_, x):
        q, y = x[: system.n], x[system.n :]
        return np.concatenate([system.velocity(q, y), system.hamel(q, y)])

    sol = solve_ivp(rhs, (0, 10), np.concatenate([q0, y0]), method="DOP853", rtol=1e-13, atol=1e-13)
    assert sol.success
    E = [system.energy(x[: system.n], x[system.n :]) for x in sol.y.T]
    C = [
        np.abs(system.constraint_matrix(x[: system.n]) @ system.velocity(x[: system.n], x[system.n :])).max()
        for x in sol.y.T
    ]
    assert np.abs(np.array(E) - E[0]).max() < 1e-9
    assert max(C) < 1e-9
    if name == "disk":
        # the closed-form free motion of the vertical disk: it turns and rolls at constant rates
        # (phidot, psidot) and its contact point runs on a circle of radius r psidot / phidot
        phidot, psidot = y0
        x0, yc0, phi0, psi0 = q0
        R, phi = 0.4 * psidot / phidot, phi0 + phidot * sol.t[-1]
        expected = [
            x0 + R * (np.sin(phi) - np.sin(phi0)),
            yc0 - R * (np.cos(phi) - np.cos(phi0)),
            phi,
            psi0 + psidot * sol.t[-1],
        ]
        np.testing.assert_allclose(sol.y[system.n :, -1], y0, atol=1e-9)
        np.testing.assert_allclose(sol.y[: system.n, -1], expected, atol=1e-8)
    else:
        # the motion is not trivial: the velocity changed along the way
        assert np.abs(sol.y[system.n :, -1] - y0).max() > 1e-3


def test_redundant_rows_are_dropped_and_named(sleigh):
    robot = sleigh.robot
    cons = [gm.KnifeEdge("blade", axis="-y", name="left"), gm.KnifeEdge("body", axis="y", name="right")]
    with pytest.warns(gm.GeomechWarning, match=r"\['right'\] are dependent"):
        s = gm.NonholonomicSystem(robot, cons, basis=None)
    assert s.constraint_names == ["left"] and s.k == 2
    with pytest.raises(gm.ConstraintError, match="dependent"):
        gm.NonholonomicSystem(robot, cons, basis=None, on_redundant="error")


def test_bad_constraints_and_bases(sleigh):
    robot = sleigh.robot
    knife = [gm.KnifeEdge("blade", axis="-y")]
    with pytest.raises(gm.GeomechInputError, match="unknown frame name 'skate'"):
        gm.NonholonomicSystem(robot, [gm.KnifeEdge("skate")])
    with pytest.raises(gm.BasisError, match=r"shape \(3, 1\).*\(3, 2\)"):
        gm.NonholonomicSystem(robot, knife, basis=lambda q: ca.vertcat(1, 0, 0))
    with pytest.raises(gm.BasisError, match="not in ker A"):
        gm.NonholonomicSystem(robot, knife, basis=lambda q: ca.SX.eye(3)[:, :2])
    with pytest.raises(gm.BasisError, match="rank"):
        gm.NonholonomicSystem(
            robot,
            knife,
            basis=lambda q: ca.horzcat(
                ca.vertcat(ca.cos(q[2]), ca.sin(q[2]), 0), ca.vertcat(ca.cos(q[2]), ca.sin(q[2]), 0)
            ),
        )
    full = [gm.LinearConstraint(lambda q: ca.SX.eye(3), "all")]
    with pytest.raises(gm.ConstraintError, match="no admissible motion"):
        gm.NonholonomicSystem(robot, full)
    with pytest.raises(gm.ConstraintError, match="Constraint objects"):
        gm.NonholonomicSystem(robot, ["knife"])
    with pytest.raises(ValueError, match=r"nq = 3 entries"):
        sleigh.basis([1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        sleigh.hamel([1.0, np.inf, 2.0], [0, 0])
    with pytest.raises(gm.GeomechInputError, match="q has entries of magnitude up to 1e.300"):
        sleigh.check_state([0.0, 1e300, 0.0], [0.0, 0.0])  # M is finite there, but no state is
    with pytest.raises(gm.ConstraintError, match="not in D"):
        sleigh.adapted_velocity([0, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(sleigh.adapted_velocity([0, 0, 0], [2.0, 0, 3.0]), [3.0, 2.0])


def test_generic_linear_constraint_reproduces_the_knife_edge(sleigh):
    generic = gm.NonholonomicSystem(
        sleigh.robot, [gm.LinearConstraint(lambda q: ca.horzcat(ca.sin(q[2]), -ca.cos(q[2]), 0), "lateral")], basis=None
    )
    for th in (0.1, -0.5, 1.0):
        np.testing.assert_allclose(generic.constraint_matrix([0, 0, th]), sleigh.constraint_matrix([0, 0, th]))


def test_distribution_identities_generic_chain():
    system = _chain_system()
    assert (system.n, system.k) == (8, 6)
    rng = np.random.default_rng(6)
    for _ in range(10):
        testing.check_distribution(system, 0.3 * system.robot.random_configuration(rng, scale=0.3))


def test_base_kind_is_read_from_the_joints_not_from_nq_and_nv():
    sleigh = gm.models.chaplygin_sleigh()
    assert sleigh.base_kind == "xy_theta" and sleigh.base_velocity_in_world
    planar = gm.models.chaplygin_sleigh(root="planar")
    assert planar.base_kind == "planar" and not planar.base_velocity_in_world
    cart = gm.models.diff_drive()
    assert cart.nq != cart.nv and cart.base_kind == "planar"
    body = gm.models.suslov()
    assert body.base_kind is None
    with pytest.raises(gm.GeomechInputError, match="no planar base"):
        _ = body.base_velocity_in_world


def _serial_chain(links, tmp_path):
    """A URDF chain of ``links`` revolute links (axes z, y, x in turn) on a fixed base."""
    inertia = '<inertia ixx="0.02" iyy="0.02" izz="0.01" ixy="0" ixz="0" iyz="0"/>'
    parts = ['<robot name="chain"><link name="l0"/>']
    for i in range(1, links + 1):
        parts.append(
            f'<link name="l{i}"><inertial><origin xyz="0.05 0 0.1"/><mass value="1"/>{inertia}</inertial></link>'
            f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
            f'<origin xyz="0 0 0.2" rpy="0 0.1 0"/><axis xyz="{["0 0 1", "0 1 0", "1 0 0"][i % 3]}"/>'
            '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        )
    path = tmp_path / f"chain{links}.urdf"
    path.write_text("".join(parts) + "</robot>")
    return gm.NonholonomicSystem.from_urdf(path, [])


def test_hamel_drift_of_a_long_chain_stays_the_size_of_its_mass_matrix_and_one_factorisation(tmp_path):
    """Hamel's F is the Newton-Euler recursion (linear in the links), one directional derivative of
    rho and one LDL^T of G_D (k^3 / 3 nodes): its size is about that of M plus k^3 / 3 (1.5 times
    for 24 links); with full Jacobians of G_D and casadi's QR solve it was 22 times."""
    system = _serial_chain(24, tmp_path)
    q, y = system.robot.q, system.y
    nodes = ca.Function("F", [q, y], [system.F]).n_nodes()
    mass = system.robot._mass_fn.n_nodes()
    assert nodes < 3 * (mass + system.k**3 / 3), (nodes, mass)
    rng = np.random.default_rng(2)
    for _ in range(3):  # and it is still Hamel's (Lagrange-d'Alembert's) vector field
        qs, ys = rng.uniform(-1, 1, system.nq), rng.standard_normal(system.k)
        ydot = system.hamel(qs, ys)
        assert np.abs(ydot - testing.hamel_from_rnea(system, qs, ys, np.zeros(system.m))).max() < 1e-9 * max(
            1, np.abs(ydot).max()
        )


@pytest.mark.parametrize("name", ["sleigh_offset", "disk", "chain"])
def test_newton_euler_drift_is_hamels_coordinate_formula(systems, name):
    """The system's F (Newton-Euler, projected on D) against Hamel's equations written with the
    structure functions (gm.hamel.hamel_drift) in the same coordinates."""
    from geomech.hamel import hamel_drift

    system = _chain_system() if name == "chain" else systems[name]
    d, robot = system.distribution, system.robot
    F = ca.Function("F", [robot.q, system.y], [system.F, hamel_drift(robot.q, system.y, d.rho, d.Pi, d.G_D, robot.V)])
    rng = np.random.default_rng(9)
    for _ in range(5):
        q = robot.random_configuration(rng, scale=0.3) * (0.3 if name == "chain" else 1.0)
        ours, hamel = (np.array(v).ravel() for v in F(q, rng.standard_normal(system.k)))
        assert np.abs(ours - hamel).max() < 1e-10 * max(1.0, np.abs(hamel).max())


def test_velocity_from_a_base_twist(diff_drive, sleigh_offset):
    """The wheel rates of a base twist, solved from the constraints, on both kinds of base; a twist
    outside D (sideways for fixed wheels, a knife edge) is refused naming the broken row."""
    r, b = 0.1, 0.2
    q = diff_drive.configuration_at_pose(0.3, 0.1, 0.7)
    qdot = diff_drive.velocity_from_base(q, 0.5, omega=0.4)
    np.testing.assert_allclose(qdot, [0.5, 0.0, 0.4, (0.5 - b * 0.4) / r, (0.5 + b * 0.4) / r], atol=1e-12)
    np.testing.assert_allclose(diff_drive.adapted_velocity(q, qdot), [0.5, 0.4], atol=1e-12)
    with pytest.raises(gm.ConstraintError, match=r"\(0.5, 0.1, 0.4\) is not a motion of D.*sideways"):
        diff_drive.velocity_from_base(q, 0.5, 0.1, 0.4)
    th = 0.7  # x, y, theta base: world-frame rates of the body's forward speed
    qdot = sleigh_offset.velocity_from_base([1.0, 2.0, th], 1.5, omega=0.3)
    np.testing.assert_allclose(qdot, [1.5 * np.cos(th), 1.5 * np.sin(th), 0.3], atol=1e-12)
    with pytest.raises(gm.ConstraintError, match=r"knife_edge"):
        sleigh_offset.velocity_from_base([1.0, 2.0, th], 1.5, 0.2)
    with pytest.raises(gm.GeomechInputError, match="no planar base"):
        gm.models.suslov().velocity_from_base([0, 0, 0, 1], 1.0)


def test_an_ill_scaled_mass_matrix_is_not_called_massless(tmp_path):
    """A wheel of 1e300 kg makes M numerically singular: the error says the inertias are out of
    range (naming the heaviest body), not that a joint carries no inertia; a massless link still
    gets that message."""
    text = gm.models.model_path("diff_drive.urdf").read_text()
    start = text.index('<link name="left_wheel"')
    at = text.index('<mass value="1.0"/>', start)
    path = tmp_path / "heavy.urdf"
    path.write_text(text[:at] + '<mass value="1e300"/>' + text[at + len('<mass value="1.0"/>') :])
    wheels = [gm.RollingWheel("left_wheel"), gm.RollingWheel("right_wheel")]
    with pytest.raises(gm.GeomechInputError, match=r"numerically singular.*out of range.*left_wheel.*1e\+300 kg"):
        gm.NonholonomicSystem.from_urdf(path, wheels, root_joint="planar")
    massless = text[:start] + text[start:].replace("<inertial>", "<!--", 1).replace("</inertial>", "-->", 1)
    path.write_text(massless)
    with pytest.raises(gm.GeomechInputError, match="joint 'left_wheel_joint' carries no inertia"):
        gm.NonholonomicSystem.from_urdf(path, wheels, root_joint="planar")


def test_memory_exhaustion_building_a_system_is_a_named_error(sleigh, monkeypatch):
    import geomech.hamel as hamel

    def exhausted(*args):
        raise RuntimeError(".../casadi/core/function_internal.cpp:156: std::bad_alloc")

    monkeypatch.setattr(hamel, "spd_solver", exhausted)
    with pytest.raises(gm.ModelTooLargeError, match=r"out of memory while building Hamel's equations.*lock="):
        gm.NonholonomicSystem(sleigh.robot, [gm.KnifeEdge("blade", axis="-y")])
    import geomech.distribution as distribution

    monkeypatch.setattr(distribution, "automatic_basis", exhausted)
    with pytest.raises(gm.ModelTooLargeError, match=r"out of memory while building the basis of D.*\(3 velocities\)"):
        gm.NonholonomicSystem(sleigh.robot, [gm.KnifeEdge("blade", axis="-y")])
