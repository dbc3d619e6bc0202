"""The integrator family: declared orders, symplecticity, symmetry, the paper's four claims."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import geomech as gm
from geomech import integrators, testing
from geomech.integrators import ButcherTableau, gauss_legendre

from conftest import PAPER_Z0

METHODS = integrators.available()
REQUIRED = [
    "midpoint",
    "projected-midpoint",
    "symplectic-euler-0",
    "symplectic-euler-1",
    "stormer-verlet",
    "stormer-verlet-reversed",
    "triple-jump",
    "rk2",
    "heun",
    "rk4",
    "gauss1",
    "gauss2",
    "gauss3",
]
STEP_SIZES = {1: [0.05, 0.025, 0.0125], 2: [0.1, 0.05, 0.025], 4: [0.2, 0.1, 0.05], 6: [1 / 3, 1 / 6, 1 / 12]}


def test_registry_has_the_required_methods_and_declarations():
    assert set(REQUIRED) <= set(METHODS)
    for name in METHODS:
        m = integrators.get(name)
        assert m.order in STEP_SIZES and isinstance(m.symplectic, bool) and isinstance(m.implicit, bool)
    assert not integrators.get("rk4").symplectic and not integrators.get("rk4").implicit
    assert integrators.get("gauss2").symplectic and integrators.get("gauss2").implicit


@pytest.fixture(scope="module")
def problems():
    out = {}
    # scales chosen so that every method's errors lie above round-off and in the asymptotic range
    for which, system, scale in (
        ("sleigh_offset", gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3), 0.5),
        ("disk", gm.models.rolling_disk(m=1.3, r=0.4), 1.5),
    ):
        ocp = gm.OptimalControlProblem(system)
        z0 = scale * np.random.default_rng(0).standard_normal(2 * ocp.N)
        ref = solve_ivp(
            lambda t, z, ocp=ocp: ocp.vector_field(z), (0, 1.0), z0, method="DOP853", rtol=1e-13, atol=1e-13
        ).y[:, -1]
        out[which] = (ocp, z0, ref)
    return out


@pytest.mark.parametrize("which", ["sleigh_offset", "disk"])
@pytest.mark.parametrize("name", METHODS)
def test_convergence_order(problems, which, name):
    ocp, z0, ref = problems[which]
    method = integrators.get(name)
    hs = STEP_SIZES[method.order]
    errors = [np.abs(gm.integrate(ocp, z0, 1.0, h, name).z[-1] - ref).max() for h in hs]
    assert min(errors) > 1e-12, f"errors {errors} reach round-off: choose larger steps"
    slope = testing.fit_order(hs, errors)
    assert abs(slope - method.order) < 0.3, (
        f"{name}: fitted order {slope:.3f}, declared {method.order}, errors {errors}"
    )


@pytest.mark.parametrize("which", ["sleigh_offset", "disk"])
@pytest.mark.parametrize("name", [m for m in METHODS if integrators.get(m).symplectic])
def test_symplectic_methods_have_symplectic_steps(problems, which, name):
    ocp, z0, _ = problems[which]
    rng = np.random.default_rng(1)
    for _ in range(2):
        z = z0 + 0.3 * rng.standard_normal(z0.size)
        testing.check_symplectic(name, ocp, z, 0.1, tol=1e-10)


@pytest.mark.parametrize("name", ["rk4", "rk2", "heun"])
def test_explicit_runge_kutta_is_not_symplectic(problems, name):
    ocp, z0, _ = problems["sleigh_offset"]
    defect = testing.symplecticity_defect(name, ocp, z0, 0.1)
    assert defect > 1e-7, f"{name}: J^T Omega J - Omega = {defect:.2e}"


@pytest.mark.parametrize("name", [m for m in METHODS if integrators.get(m).symmetric])
def test_symmetric_methods_step_back_to_the_start(problems, name):
    ocp, z0, _ = problems["sleigh_offset"]
    z1, _ = integrators.step(integrators.get(name), ocp, z0, 0.05)
    z2, _ = integrators.step(integrators.get(name), ocp, z1, -0.05)
    assert np.abs(z1 - z0).max() > 1e-3
    assert np.abs(z2 - z0).max() < 1e-12


def test_stormer_verlet_orders_are_each_others_adjoint(problems):
    # stormer-verlet (delta=1 then delta=0) and its reverse are different methods
    ocp, z0, _ = problems["sleigh_offset"]
    a, _ = integrators.step(integrators.get("stormer-verlet"), ocp, z0, 0.1)
    b, _ = integrators.step(integrators.get("stormer-verlet-reversed"), ocp, z0, 0.1)
    assert np.abs(a - b).max() > 1e-6


def test_lifted_chart_midpoint_is_implicit_midpoint(problems):
    ocp, z0, _ = problems["disk"]
    a, _ = integrators.step(integrators.get("midpoint"), ocp, z0, 0.1)
    b, _ = integrators.step(integrators.get("gauss1"), ocp, z0, 0.1)
    np.testing.assert_allclose(a, b, atol=1e-13)


def test_gauss_legendre_tableaus():
    for s in range(1, 6):
        t = gauss_legendre(s)
        assert t.order == 2 * s and t.stages == s and not t.explicit
        # symplecticity condition of RK methods: b_i a_ij + b_j a_ji = b_i b_j
        B = np.outer(t.b, t.b)
        np.testing.assert_allclose(t.b[:, None] * t.A + (t.b[:, None] * t.A).T, B, atol=1e-13)
    with pytest.raises(ValueError, match="positive integer"):
        gauss_legendre(0)


def test_butcher_tableau_validation():
    with pytest.raises(ValueError, match="rows of A must sum to c"):
        ButcherTableau([[0, 0], [0.4, 0]], [0, 1], [0, 0.5], order=2)
    with pytest.raises(ValueError, match="order-2 condition"):
        ButcherTableau([[0, 0], [1, 0]], [1, 0], [0, 1], order=2)
    with pytest.raises(ValueError, match="order-4 condition|order-3 condition"):
        ButcherTableau([[0, 0], [0.5, 0]], [0, 1], [0, 0.5], order=4)


def test_compose_validation():
    with pytest.raises(ValueError, match="sum to 1"):
        integrators.compose([(integrators.get("midpoint"), 0.5)])
    with pytest.raises(ValueError, match="symmetric method"):
        integrators.triple_jump(integrators.get("symplectic-euler-0"))


# -- the paper's experiment ---------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_runs(paper_ocp):
    return {
        m: gm.integrate(paper_ocp, PAPER_Z0, 20.0, 0.005, m)
        for m in ("midpoint", "stormer-verlet", "rk2", "rk4", "gauss2", "stormer-verlet-reversed")
    }


def _max_phi(run):
    return float(np.abs(run.phi_d()).max())


def _max_dH(run):
    return float(np.abs(run.energy_error()).max())


def test_paper_claim_1_midpoint_keeps_phi_d_better_than_rk2_and_rk4(paper_runs):
    mid, rk2, rk4 = (_max_phi(paper_runs[m]) for m in ("midpoint", "rk2", "rk4"))
    assert mid < rk2 and mid < rk4, f"max |phi_d|: midpoint {mid:.3e}, rk2 {rk2:.3e}, rk4 {rk4:.3e}"
    assert mid < 1e-12, f"midpoint keeps phi_d only to {mid:.3e}, not to round-off"


def test_paper_claim_2_stormer_verlet_keeps_phi_d_to_round_off(paper_runs):
    """The paper: Stormer-Verlet keeps phi_d "even more spectacular[ly]" than midpoint. Measured:
    both keep it to round-off (about 1e-15 each; which one is lower is round-off noise), so
    "better still" holds only up to round-off. The ordering matters: the reversed composition
    (delta = 0 first) does not keep phi_d (about 4e-6 here)."""
    sv, mid, rev = (_max_phi(paper_runs[m]) for m in ("stormer-verlet", "midpoint", "stormer-verlet-reversed"))
    floor = 1e-13
    assert sv <= max(mid, floor), f"max |phi_d|: stormer-verlet {sv:.3e}, midpoint {mid:.3e}"
    assert sv < 1e-13, f"stormer-verlet max |phi_d| = {sv:.3e}"
    assert rev > 1e3 * max(sv, 1e-15), f"reversed order {rev:.3e} vs stormer-verlet {sv:.3e}"


def test_paper_claim_3_rk4_keeps_H_much_better_than_midpoint(paper_runs):
    mid, rk4 = _max_dH(paper_runs["midpoint"]), _max_dH(paper_runs["rk4"])
    assert rk4 < mid / 10, f"max |H - H0|: rk4 {rk4:.3e}, midpoint {mid:.3e}"


def test_paper_claim_4_order_4_symplectic_keeps_H_slightly_better_than_rk4(paper_runs):
    g2, rk4 = _max_dH(paper_runs["gauss2"]), _max_dH(paper_runs["rk4"])
    assert g2 < rk4, f"max |H - H0|: gauss2 {g2:.3e}, rk4 {rk4:.3e}"
    assert g2 > rk4 / 10, f"gauss2 {g2:.3e} is much (not slightly) better than rk4 {rk4:.3e}"


def test_trajectory_diagnostics(paper_runs, paper_ocp):
    run = paper_runs["midpoint"]
    assert run.t.shape == (4001,) and run.z.shape == (4001, 10)
    assert run.phi_d().shape == (4000,) and run.energy().shape == (4001,)
    assert run.newton_iterations.shape == (4000,) and run.newton_iterations.min() >= 1
    # phi_d is the paper's formula
    x, y, th = run.q.T
    mid = (th[1:] + th[:-1]) / 2
    paper = (x[1:] - x[:-1]) * np.sin(mid) - (y[1:] - y[:-1]) * np.cos(mid)
    rk2 = paper_runs["rk2"]
    x2, y2, th2 = rk2.q.T
    mid2 = (th2[1:] + th2[:-1]) / 2
    np.testing.assert_allclose(
        rk2.phi_d(), (x2[1:] - x2[:-1]) * np.sin(mid2) - (y2[1:] - y2[:-1]) * np.cos(mid2), atol=1e-17
    )
    np.testing.assert_allclose(run.phi_d(), paper, atol=1e-16)
    assert np.abs(run.constraint_residual()).max() < 1e-14
    assert run.energy()[0] == pytest.approx(paper_ocp.hamiltonian(PAPER_Z0))


# -- bad input ----------------------------------------------------------------------------


def test_bad_integration_input(paper_ocp):
    with pytest.raises(ValueError, match="h must be a finite number > 0"):
        gm.integrate(paper_ocp, PAPER_Z0, 1.0, 0.0)
    with pytest.raises(ValueError, match="h must be a finite number > 0"):
        gm.integrate(paper_ocp, PAPER_Z0, 1.0, -0.1)
    with pytest.raises(ValueError, match="T must be a finite number >= 0"):
        gm.integrate(paper_ocp, PAPER_Z0, -1.0, 0.1)
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        gm.integrate(paper_ocp, PAPER_Z0[:9], 1.0, 0.1)
    bad = PAPER_Z0.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        gm.integrate(paper_ocp, bad, 1.0, 0.1)
    with pytest.raises(ValueError, match="unknown integration method 'leapfrog'; available: midpoint"):
        gm.integrate(paper_ocp, PAPER_Z0, 1.0, 0.1, "leapfrog")


def test_uneven_final_step(paper_ocp):
    run = gm.integrate(paper_ocp, PAPER_Z0, 0.25, 0.1, "rk4")
    np.testing.assert_allclose(run.t, [0, 0.1, 0.2, 0.25])


def test_newton_failure_names_the_step(paper_ocp):
    z0 = PAPER_Z0.copy()
    z0[5:] = [30.0, -40.0, 50.0, 20.0, 10.0]
    with pytest.raises(gm.NewtonConvergenceError, match=r"at step 0 \(t = 0.*residual") as info:
        gm.integrate(paper_ocp, z0, 1.0, 0.5, "midpoint", max_iter=2)
    assert info.value.step == 0 and info.value.residual > 0
    assert isinstance(info.value, RuntimeError)


def test_integration_into_a_degenerate_automatic_basis_is_reported():
    # the automatic basis of the sleigh is built around th = 0 and degenerates at th = pi/2,
    # where this turn in place ends
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(basis=None))
    z0 = ocp.state([0.0, 0.0, 0.0], qdot=[0.0, 0.0, 1.0])
    with pytest.raises(gm.BasisError, match=r"degenerates at step 50 \(t = 1.5708"):
        gm.integrate(ocp, z0, np.pi / 2, np.pi / 100, "rk4")
    with pytest.raises(gm.BasisError, match="degenerates at q"):
        ocp.state([0.0, 0.0, np.pi / 2], y=[1.0, 0.0])


def test_increments_keep_whole_turns_and_phi_d_uses_them():
    """The diff drive at h = 0.5 (wheels turning 10-14 rad and the base about pi per step):
    each step's increment is its own turn, not difference's short way, so q_k (+) w_k = q_k+1
    and phi_d stays at round-off on both paths; wrapped differences gave phi_d 0.63-2.8."""
    system = gm.models.diff_drive()
    ocp = gm.OptimalControlProblem(system)
    z0 = ocp.state(system.configuration([0, 0, 0, 0, 0]), y=[2.0, 1.0])
    for backend in ("python", "compiled"):
        run = gm.integrate(ocp, z0, 5.0, 0.5, "midpoint", backend=backend)
        W = run.increments
        assert W.shape == (run.steps, system.nv)
        assert np.abs(W[:, 3:]).max() > 2 * np.pi  # a wheel turns more than a whole turn in a step
        for k in range(run.steps):  # the increment leads from q_k to q_k+1
            np.testing.assert_allclose(system.space.integrate(run.q[k], W[k]), run.q[k + 1], atol=1e-9)
        assert np.abs(run.phi_d(squeeze=False)).max() < 1e-12, backend
    fine = gm.integrate(ocp, z0, 0.5, 0.01, "midpoint", backend="python")  # short steps: the difference itself
    q0, q1 = ca.SX.sym("q0", system.nq), ca.SX.sym("q1", system.nq)
    difference = ca.Function("d", [q0, q1], [system.space.difference_expr(q0, q1)])
    for k in range(fine.steps):
        np.testing.assert_allclose(
            fine.increments[k], np.array(difference(fine.q[k], fine.q[k + 1])).ravel(), atol=1e-15
        )
