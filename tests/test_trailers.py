"""The trailer chain: the model, its constraints, the closed-form basis, the projector identities
and the Hamel equations, with the same geomech.testing checks as the other models."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import geomech as gm
from geomech import testing
from geomech.model import RobotModel
from geomech.trailers import trailer_chain, trailer_chain_model

from conftest import random_chain_model

SIZES = [0, 1, 3]


@pytest.fixture(scope="module")
def chains():
    return {N: trailer_chain(N, trailer_mass=[1.0, 0.7, 1.3][:N], trailer_length=[1.0, 0.6, 1.4][:N]) for N in SIZES}


@pytest.mark.parametrize("N", SIZES)
def test_dimensions_and_names(chains, N):
    system = chains[N]
    assert (system.n, system.k, system.c, system.N) == (3 + N, 2, 1 + N, 5 + N)
    assert system.coordinate_names == ["x", "y", "theta"] + [f"phi_{i + 1}" for i in range(N)]
    assert system.velocity_names == ["omega", "v"]


@pytest.mark.parametrize("N", SIZES)
def test_projector_identities(chains, N):
    system = chains[N]
    rng = np.random.default_rng(N)
    for _ in range(5):
        testing.check_distribution(system, system.robot.random_configuration(rng, scale=3.0))


@pytest.mark.parametrize("N", SIZES)
def test_hamel_agrees_with_rnea(chains, N):
    system = chains[N]
    rng = np.random.default_rng(10 + N)
    for _ in range(5):
        q, y, u = system.robot.random_configuration(rng), rng.standard_normal(2), rng.standard_normal(2)
        ydot = system.hamel(q, y, u)
        assert np.abs(ydot - testing.hamel_from_rnea(system, q, y, u)).max() < 1e-10 * max(1, np.abs(ydot).max())


@pytest.mark.parametrize("N", SIZES)
def test_discretization_maps_and_symplectic_steps(chains, N):
    system = chains[N]
    ocp = gm.OptimalControlProblem(system)
    rng = np.random.default_rng(20 + N)
    for dmap in (gm.ChartMap(0.5), gm.ProjectedMap(0.5), gm.ChartMap(0.0)):
        testing.check_discretization_map(dmap, system, rng.standard_normal(system.N))
    z = 0.5 * rng.standard_normal(2 * ocp.N)
    for name in ("midpoint", "projected-midpoint", "stormer-verlet"):
        testing.check_symplectic(name, ocp, z, 0.05, tol=1e-10)


def test_mass_matrix_is_pinocchios_crba(chains):
    rng = np.random.default_rng(3)
    models = [trailer_chain_model(3, trailer_length=[1.0, 0.6, 1.4]), random_chain_model()]
    for model in models:
        robot = RobotModel(model)
        data = model.createData()
        for _ in range(5):
            q = robot.random_configuration(rng)
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            np.testing.assert_allclose(robot.mass_matrix(q), M, atol=1e-12 * max(1, np.abs(M).max()))


def test_no_trailer_is_the_paper_sleigh(chains):
    sleigh = gm.OptimalControlProblem(gm.models.chaplygin_sleigh())
    chain = gm.OptimalControlProblem(chains[0])
    rng = np.random.default_rng(4)
    for _ in range(5):
        z = rng.standard_normal(10)
        np.testing.assert_allclose(chain.vector_field(z), sleigh.vector_field(z), atol=1e-13)


def test_closed_form_basis_is_the_trailer_kinematics(chains):
    system = chains[3]
    L = [1.0, 0.6, 1.4]
    rng = np.random.default_rng(5)
    q = system.robot.random_configuration(rng)
    rho = system.basis(q)
    theta = q[2] + np.concatenate([[0.0], np.cumsum(q[3:])])
    # e_omega turns the tractor about its blade: the trailers keep their headings
    np.testing.assert_allclose(rho[:, 0], [0, 0, 1, -1, 0, 0], atol=1e-15)
    # e_v: unit forward speed of the tractor; heading rates from the hitches
    v, rates = 1.0, [0.0]
    for i in range(3):
        rates.append(v * np.sin(theta[i] - theta[i + 1]) / L[i])
        v *= np.cos(theta[i] - theta[i + 1])
    np.testing.assert_allclose(rho[:2, 1], [np.cos(theta[0]), np.sin(theta[0])], atol=1e-15)
    np.testing.assert_allclose(rho[3:, 1], np.diff(rates), atol=1e-14)
    # the automatic basis spans the same distribution: same projector
    automatic = trailer_chain(3, trailer_length=L, trailer_mass=[1.0, 0.7, 1.3], basis=None)
    np.testing.assert_allclose(automatic.projector(q * 0.1), system.projector(q * 0.1), atol=1e-10)


def test_free_motion_conserves_energy_and_constraints(chains):
    system = chains[3]
    rng = np.random.default_rng(6)
    q0, y0 = system.robot.random_configuration(rng), rng.standard_normal(2)

    def rhs(_, x):
        q, y = x[: system.n], x[system.n :]
        return np.concatenate([system.velocity(q, y), system.hamel(q, y)])

    sol = solve_ivp(rhs, (0, 3), np.concatenate([q0, y0]), method="DOP853", rtol=1e-12, atol=1e-12)
    E = [system.energy(x[: system.n], x[system.n :]) for x in sol.y.T]
    C = [
        np.abs(system.constraint_matrix(x[: system.n]) @ system.velocity(x[: system.n], x[system.n :])).max()
        for x in sol.y.T
    ]
    assert np.abs(np.array(E) - E[0]).max() < 1e-9 and max(C) < 1e-9


def test_bad_input():
    with pytest.raises(ValueError, match="non-negative integer"):
        trailer_chain(-1)
    with pytest.raises(ValueError, match="non-negative integer"):
        trailer_chain(1.5)
    with pytest.raises(ValueError, match="one per trailer"):
        trailer_chain(2, trailer_length=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="positive"):
        trailer_chain(2, trailer_mass=-1.0)
    with pytest.raises(ValueError, match="basis must be"):
        trailer_chain(1, basis="paper")
