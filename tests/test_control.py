"""The Pontryagin Hamiltonian on T*D against the paper and against finite differences."""

import casadi as ca
import numpy as np
import pytest

import geomech as gm


def paper_hamiltonian(z, m=1.0, J=1.0):
    x, y, th, z1, z2, px, py, pth, p1, p2 = z
    return 0.5 * (p1**2 + p2**2) + pth * z1 / J + px * np.cos(th) * z2 / m + py * np.sin(th) * z2 / m


def paper_equations(z, m=1.0, J=1.0):
    x, y, th, z1, z2, px, py, pth, p1, p2 = z
    return np.array(
        [
            np.cos(th) * z2 / m,
            np.sin(th) * z2 / m,
            z1 / J,
            p1,
            p2,
            0.0,
            0.0,
            px * np.sin(th) * z2 / m - py * np.cos(th) * z2 / m,
            -pth / J,
            -px * np.cos(th) / m - py * np.sin(th) / m,
        ]
    )


def test_state_layout(paper_ocp):
    assert (paper_ocp.n, paper_ocp.k, paper_ocp.N, paper_ocp.m) == (3, 2, 5, 2)
    z = paper_ocp.state([1, 2, 3], [4, 5], p_q=[6, 7, 8], p_y=[9, 10])
    np.testing.assert_array_equal(z, np.arange(1, 11))


def test_hamiltonian_is_the_papers(paper_ocp):
    rng = np.random.default_rng(0)
    for _ in range(20):
        z = rng.standard_normal(10) * 2
        assert paper_ocp.hamiltonian(z) == pytest.approx(paper_hamiltonian(z), abs=1e-13)
        np.testing.assert_allclose(paper_ocp.vector_field(z), paper_equations(z), atol=1e-13)
        # u* = B^T p_y, ordered like y = (z1, z2): u[0] drives z1 (the paper calls it u^2, the torque)
        np.testing.assert_allclose(paper_ocp.control(z), z[8:], atol=1e-14)


def _fd_vector_field(ocp, z, eps=1e-6):
    g = np.zeros_like(z)
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = eps
        g[i] = (ocp.hamiltonian(z + e) - ocp.hamiltonian(z - e)) / (2 * eps)
    N = ocp.N
    return np.concatenate([g[N:], -g[:N]])


@pytest.mark.parametrize("which", ["sleigh_offset", "disk"])
def test_vector_field_matches_finite_differences(systems, which):
    ocp = gm.OptimalControlProblem(systems[which])
    rng = np.random.default_rng(1)
    for _ in range(5):
        z = rng.standard_normal(2 * ocp.N)
        np.testing.assert_allclose(ocp.vector_field(z), _fd_vector_field(ocp, z), rtol=1e-6, atol=1e-7)


def test_weighted_cost_and_input_matrix(sleigh_offset):
    W = np.diag([2.0, 5.0])
    ocp = gm.OptimalControlProblem(sleigh_offset, cost=lambda q, y, u: 0.5 * ca.dot(u, ca.mtimes(W, u)) + ca.dot(y, y))
    z = np.random.default_rng(2).standard_normal(10)
    np.testing.assert_allclose(ocp.control(z), np.linalg.solve(W, z[8:]), atol=1e-14)
    s = sleigh_offset
    with pytest.raises(gm.GeomechInputError, match="input_matrix belongs to the system"):
        gm.OptimalControlProblem(s, input_matrix=lambda q: ca.inv(s.distribution.G_D))
    forces_system = gm.NonholonomicSystem(
        s.robot,
        [gm.KnifeEdge("blade", axis="-y")],
        basis=lambda q: s.distribution.rho,
        input_matrix=lambda q: ca.inv(s.distribution.G_D),
    )
    forces = gm.OptimalControlProblem(forces_system)
    assert forces.quadratic
    np.testing.assert_allclose(forces.vector_field(z), _fd_vector_field(forces, z), rtol=1e-6, atol=1e-7)
    # one owner of B: Hamel's equations and the problem's dynamics agree
    q, y, u = z[:3], z[3:5], np.array([0.7, -1.2])
    ydot = np.array(forces.dynamics_fn(q, y, u)[1]).ravel()
    np.testing.assert_allclose(ydot, forces_system.hamel(q, y, u), atol=1e-14)
    np.testing.assert_allclose(
        forces_system.hamel(q, y, u) - forces_system.hamel(q, y),
        np.linalg.solve(s.constrained_metric(q), u),
        atol=1e-13,
    )


def test_non_quadratic_regular_cost(sleigh_offset):
    def cost(q, y, u):
        return 0.5 * ca.dot(u, u) + 0.25 * u[0] ** 4 + 0.1 * ca.cos(q[2]) * u[1] ** 2

    ocp = gm.OptimalControlProblem(sleigh_offset, cost=cost)
    assert not ocp.quadratic
    z = np.random.default_rng(3).standard_normal(10)
    u = ocp.control(z)
    # stationarity dC/du = B^T p_y
    c = 0.1 * np.cos(z[2])
    np.testing.assert_allclose([u[0] + u[0] ** 3, u[1] + 2 * c * u[1]], z[8:], atol=1e-12)
    np.testing.assert_allclose(ocp.vector_field(z), _fd_vector_field(ocp, z), rtol=1e-6, atol=1e-7)


def test_non_regular_cost_is_refused(sleigh):
    with pytest.raises(gm.CostError, match="not regular"):
        gm.OptimalControlProblem(sleigh, cost=lambda q, y, u: u[0] ** 2)
    with pytest.raises(gm.CostError, match="scalar"):
        gm.OptimalControlProblem(sleigh, cost=lambda q, y, u: u)


def test_state_refuses_velocities_not_in_D(paper_ocp):
    with pytest.raises(gm.ConstraintError, match="not in D"):
        paper_ocp.state([0, 0, 0], qdot=[0, 1, 0])
    z = paper_ocp.state([0, 0, 0], qdot=[1, 0, 2])
    np.testing.assert_allclose(z[3:5], [2, 1])
    with pytest.raises(ValueError, match="exactly once"):
        paper_ocp.state([0, 0, 0])
