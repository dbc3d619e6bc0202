"""Reliability on the library's own inputs (reproductions of a fuzz run): bad input is one
GeomechInputError naming it, a solver that fails is a SolverError, never a TypeError,
AttributeError, LinAlgError or casadi's own message; edge cases (T = 0, no constraints, a row
that vanishes) work; a step whose Newton solve leaves the predictor's basin is flagged.

Every integration here runs on the Python backend (no compilation) unless it tests the
dispatch to the compiled path, which then stops at the argument checks before any compile."""

import re
import warnings

import casadi as ca
import numpy as np
import pytest

import geomech as gm
from geomech import io

PAPER_Z0 = np.array([1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])
#: text of numpy's and casadi's own errors, which must never reach the user
FOREIGN = re.compile(
    r"function\.cpp|Function::call|\.cpp:\d+|ufunc|unhashable|not callable|"
    r"'NoneType' object|SVD did not converge|zero-size array|Possible prototypes"
)


def assert_clean(excinfo):
    """The error is geomech's, one message without numpy's or casadi's text."""
    assert isinstance(excinfo.value, (gm.GeomechInputError, gm.SolverError)), excinfo.value
    assert not FOREIGN.search(str(excinfo.value)), str(excinfo.value)


def run(ocp, z0=PAPER_Z0, T=0.2, h=0.1, method="midpoint", **kwargs):
    kwargs.setdefault("backend", "python")
    return gm.integrate(ocp, z0, T, h, method, **kwargs)


# -- 1. types ---------------------------------------------------------------------------------

BAD_NUMBERS = [
    "1",
    "0.1",
    1 + 0j,
    0.1j,
    True,
    None,
    [0.1],
    np.array([0.1, 0.2]),
    float("nan"),
    object(),
    10**400,
    np.bool_(True),
]


@pytest.mark.parametrize("backend", ["python", "auto"])
@pytest.mark.parametrize("name", ["T", "h", "tol"])
@pytest.mark.parametrize("value", BAD_NUMBERS, ids=repr)
def test_numbers_must_be_real(paper_ocp, backend, name, value):
    kwargs = {"T": 0.2, "h": 0.1, "tol": 1e-12, name: value}
    with pytest.raises(gm.GeomechInputError, match=rf"\b{name}\b") as excinfo:
        gm.integrate(paper_ocp, PAPER_Z0, kwargs["T"], kwargs["h"], tol=kwargs["tol"], backend=backend)
    assert_clean(excinfo)


@pytest.mark.parametrize("value", ["5", 5.5, 0, -1, True, None, 2 + 0j])
def test_max_iter_must_be_a_positive_integer(paper_ocp, value):
    for backend in ("python", "auto"):
        with pytest.raises(gm.GeomechInputError, match="max_iter") as excinfo:
            run(paper_ocp, max_iter=value, backend=backend)
        assert_clean(excinfo)


def test_numpy_scalars_are_numbers(paper_ocp):
    traj = run(paper_ocp, T=np.float64(0.2), h=np.float32(0.1), tol=np.float64(1e-12), max_iter=np.int64(20))
    assert traj.steps == 2


@pytest.mark.parametrize("backend", ["python", "auto"])
def test_ocp_must_be_an_optimal_control_problem(sleigh, backend):
    with pytest.raises(gm.GeomechInputError, match="OptimalControlProblem, got NoneType") as excinfo:
        gm.integrate(None, PAPER_Z0, 0.2, 0.1, backend=backend)
    assert_clean(excinfo)
    with pytest.raises(gm.GeomechInputError, match=r"got NonholonomicSystem.*OptimalControlProblem\(system"):
        gm.integrate(sleigh, PAPER_Z0, 0.2, 0.1, backend=backend)


@pytest.mark.parametrize("backend", ["python", "auto"])
@pytest.mark.parametrize("method", [["midpoint"], None, 3, {"midpoint": 1}])
def test_method_must_be_a_name_or_an_integrator(paper_ocp, backend, method):
    with pytest.raises(gm.GeomechInputError, match=r"method must be .*midpoint") as excinfo:
        run(paper_ocp, method=method, backend=backend)
    assert_clean(excinfo)


@pytest.mark.parametrize("backend", ["python", "auto"])
def test_progress_must_be_callable(paper_ocp, backend):
    with pytest.raises(gm.GeomechInputError, match="progress must be a callable") as excinfo:
        run(paper_ocp, progress=5, backend=backend)
    assert_clean(excinfo)
    calls = []
    run(paper_ocp, progress=lambda i, n: calls.append((i, n)))
    assert calls[-1] == (2, 2)


@pytest.mark.parametrize("backend", [["python"], None, 1])
def test_backend_must_be_a_name(paper_ocp, backend):
    with pytest.raises(gm.GeomechInputError, match="backend must be one of"):
        run(paper_ocp, backend=backend)


@pytest.mark.parametrize(
    "z0", [PAPER_Z0 + 1e-3j, [True] * 10, [True] + [0.0] * 9, "1234567890", PAPER_Z0.astype(str), None, {"q": 1}]
)
def test_states_must_be_real_numbers(paper_ocp, z0):
    for backend in ("python", "auto"):
        with pytest.raises(gm.GeomechInputError, match="z0") as excinfo:
            run(paper_ocp, z0=z0, backend=backend)
        assert_clean(excinfo)


def test_ocp_numeric_api_refuses_complex_and_booleans(paper_ocp):
    z = PAPER_Z0
    for call in (
        lambda v: paper_ocp.hamiltonian(v),
        lambda v: paper_ocp.vector_field(v),
        lambda v: paper_ocp.control(v),
        lambda v: paper_ocp.check_state(v),
    ):
        for bad in (z + 1j, [True] * 10, [False] + list(z[1:])):
            with pytest.raises(gm.GeomechInputError, match="real numbers") as excinfo:
                call(bad)
            assert_clean(excinfo)
    for bad in ([1j, 0], [True, 0.0]):
        with pytest.raises(gm.GeomechInputError, match=r"\bu\b"):
            paper_ocp.cost([0, 0, 0], [0, 0], bad)
        with pytest.raises(gm.GeomechInputError, match=r"\by\b"):
            paper_ocp.state([0, 0, 0], bad)
    with pytest.raises(gm.GeomechInputError, match=r"\bq\b.*real numbers"):
        paper_ocp.state([True, 0.0, 0.0], [0, 0])
    with pytest.raises(gm.GeomechInputError, match="p_y"):
        paper_ocp.state([0, 0, 0], [0, 0], p_y=[0, 1j])
    # the good inputs still work, and give the documented layout
    np.testing.assert_array_equal(paper_ocp.state([1, 2, 3], [4, 5], p_q=[6, 7, 8], p_y=[9, 10]), np.arange(1, 11))


@pytest.mark.parametrize(
    "build",
    [
        lambda ocp: gm.BoundaryValueProblem(ocp, [True, 0.0, 0.0, 0.0, 0.0], np.zeros(5), 1.0),
        lambda ocp: ocp.system.configuration([True, 0.0, 0.0]),
        lambda ocp: ocp.system.basis([0.0, False, 0.0]),
    ],
    ids=["bvp-start", "configuration", "basis"],
)
def test_booleans_inside_lists_are_not_numbers(paper_ocp, build):
    with pytest.raises(gm.GeomechInputError, match="real numbers|boolean"):
        build(paper_ocp)


@pytest.mark.parametrize("scale", [1e300, 1e120])
def test_a_huge_state_is_refused_at_the_boundary(paper_ocp, scale):
    for z0 in (PAPER_Z0 * scale, np.r_[scale, PAPER_Z0[1:]], np.r_[PAPER_Z0[:5], PAPER_Z0[5:] * scale]):
        for backend in ("python", "auto"):
            with pytest.raises(gm.GeomechInputError, match=r"z0.*(magnitude|not finite)") as excinfo:
                run(paper_ocp, z0=z0, backend=backend)
            assert_clean(excinfo)


def test_state_from_a_huge_configuration_is_refused(paper_ocp):
    """ocp.state with qdot evaluates D at q: a huge q must be refused before (found by the
    property tests: numpy's 'SVD did not converge' from the distribution's check)."""
    with pytest.raises(gm.GeomechInputError, match=r"\bq\b.*magnitude") as excinfo:
        paper_ocp.state(np.array([0.0, 1.0, 0.0]) * 1e300, qdot=[1.0, 0.0, 1.0])
    assert_clean(excinfo)


def test_integrate_batch_threads(paper_ocp):
    """integrate_batch lives in geomech/compiled.py (another engineer's): its thread count must be
    a positive integer. Checked before any compilation."""
    for threads in (None, "2", 2.5, True, 0):
        with pytest.raises(gm.GeomechInputError, match="threads") as excinfo:
            gm.integrate_batch(paper_ocp, [PAPER_Z0], 0.2, 0.1, threads=threads)
        assert_clean(excinfo)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"newton_tol": "x"}, "newton_tol"),
        ({"newton_tol": 0}, "newton_tol"),
        ({"newton_tol": 1j}, "newton_tol"),
        ({"newton_max_iter": 0}, "newton_max_iter"),
        ({"newton_max_iter": 2.5}, "newton_max_iter"),
        ({"h": "0.1"}, r"\bh\b"),
        ({"h": 0.1j}, r"\bh\b"),
        ({"tol": "1e-9"}, "tol"),
        ({"tol": True}, "tol"),
        ({"method": ["midpoint"]}, "method"),
        ({"continuation": "yes"}, "continuation"),
        ({"p0": np.zeros(5) + 1j}, "p0"),
        ({"p0": [True] * 5}, "p0"),
        ({"segments": 1.0}, "segments"),
    ],
)
def test_shoot_checks_its_arguments_before_any_work(paper_ocp, kwargs, match):
    bvp = gm.BoundaryValueProblem(paper_ocp, np.zeros(5), [0.5, 0.0, 0.0, 0.0, 0.0], 1.0)
    with pytest.raises(gm.GeomechInputError, match=match) as excinfo:
        gm.shoot(bvp, **dict({"h": 0.1, "max_iter": 1, "continuation": False}, **kwargs))
    assert_clean(excinfo)


# -- 2. edge cases ----------------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["python", "auto"])
def test_zero_horizon_is_one_sample(paper_ocp, backend, tmp_path):
    traj = gm.integrate(paper_ocp, PAPER_Z0, 0, 0.1, backend=backend)
    assert traj.t.tolist() == [0.0] and traj.z.shape == (1, 10) and traj.steps == 0
    assert traj.phi_d().shape == (0,) and traj.phi_d(squeeze=False).shape == (0, 1)
    assert traj.energy().shape == (1,) and traj.energy_error().tolist() == [0.0]
    np.testing.assert_array_equal(traj.controls(), PAPER_Z0[None, 8:])
    assert traj.cost() == 0.0
    metrics = traj.metrics()
    assert metrics["max_abs_phi_d"] == 0.0 and metrics["newton_iterations_mean"] == 0.0
    npz, csv = io.write_trajectory(traj, tmp_path / "zero")
    with np.load(npz) as data:
        np.testing.assert_array_equal(data["z"], traj.z)
        assert data["phi_d"].shape == (0, 1)
    assert len(csv.read_text().splitlines()) == 2  # header and the one sample


def test_holonomic_system_without_constraints(sleigh):
    """``NonholonomicSystem(robot, [])``: D = TQ, k = nv; integrated, its phi_d has no columns."""
    system = gm.NonholonomicSystem(sleigh.robot, [])
    assert (system.c, system.k, system.N) == (0, 3, 6)
    ocp = gm.OptimalControlProblem(system)
    z0 = ocp.state([0.0, 0.0, 0.3], [1.0, 0.5, 0.2], p_y=[0.1, 0.0, -0.1])
    traj = run(ocp, z0, T=1.0, h=0.1)
    assert traj.phi_d(squeeze=False).shape == (10, 0)
    assert traj.metrics()["max_abs_energy_error"] < 1e-10  # a quadratic Hamiltonian: midpoint conserves it


def test_a_row_that_vanishes_identically(sleigh):
    """``KnifeEdge(axis="z")`` on the planar sleigh is the row 0: it is dropped with a warning
    naming it, and the system left is the holonomic one (same distribution code path)."""
    with pytest.warns(gm.GeomechWarning, match=r"knife_edge\[blade\]"):
        system = gm.NonholonomicSystem(sleigh.robot, [gm.KnifeEdge("blade", axis="z")])
    assert (system.c, system.k) == (0, 3)


def test_input_matrix_with_no_columns(sleigh):
    knife = [gm.KnifeEdge("blade", axis="-y")]
    for B in (lambda q: ca.SX.zeros(2, 0), lambda q: np.zeros((2, 0)), lambda q: ca.DM.zeros(3, 1)):
        with pytest.raises(gm.GeomechInputError, match="input_matrix must have k = 2 rows and at least one column"):
            gm.NonholonomicSystem(sleigh.robot, knife, input_matrix=B)


# -- 3. messages -----------------------------------------------------------------------------


def test_constraint_inputs_are_named(sleigh, diff_drive):
    with pytest.raises(gm.ConstraintError, match=r"constraint rows \['nan_row\[0\]'\] are not finite"):
        gm.NonholonomicSystem(sleigh.robot, [gm.LinearConstraint(lambda q: ca.horzcat(np.nan, 1, 0), "nan_row")])
    for axis in ([0, 0, 0], (0.0, 0.0, 0.0), np.zeros(3), "0 0 0"):
        with pytest.raises(gm.ConstraintError, match="KnifeEdge axis"):
            gm.KnifeEdge("blade", axis=axis)


def test_rolling_wheel_axle_parallel_to_the_normal(diff_drive):
    """An axle along the ground normal has no rolling direction: a ConstraintError naming the
    wheel, not numpy's 'SVD did not converge'."""
    with (
        pytest.raises(gm.ConstraintError, match="left_wheel") as excinfo,
        pytest.warns(gm.GeomechWarning, match="differs from the axis"),
    ):
        gm.NonholonomicSystem(diff_drive.robot, [gm.RollingWheel("left_wheel", radius=0.1, axle="z")])
    assert_clean(excinfo)


KNIFE = [gm.KnifeEdge("blade", axis="-y")]


@pytest.mark.parametrize(
    "build",
    [
        pytest.param(
            lambda s: gm.NonholonomicSystem(s.robot, [gm.LinearConstraint(lambda q: q[9], "row")]),
            id="constraint-index",
        ),
        pytest.param(
            lambda s: gm.NonholonomicSystem(s.robot, [gm.LinearConstraint(lambda q: "x", "row")]), id="constraint-str"
        ),
        pytest.param(lambda s: gm.NonholonomicSystem(s.robot, KNIFE, basis=lambda q: q[9]), id="basis-index"),
        pytest.param(lambda s: gm.NonholonomicSystem(s.robot, KNIFE, basis=lambda q: "x"), id="basis-str"),
        pytest.param(lambda s: gm.NonholonomicSystem(s.robot, KNIFE, input_matrix=lambda q: q[9]), id="B-index"),
        pytest.param(lambda s: gm.NonholonomicSystem(s.robot, KNIFE, input_matrix=lambda q: "x"), id="B-str"),
        pytest.param(lambda s: gm.NonholonomicSystem(s.robot, None), id="constraints-None"),
        pytest.param(lambda s: gm.NonholonomicSystem(s.robot, 3), id="constraints-int"),
    ],
)
def test_the_systems_user_callables_are_wrapped(sleigh, build):
    with pytest.raises(gm.GeomechInputError) as excinfo:
        build(sleigh)
    assert_clean(excinfo)


@pytest.mark.parametrize(
    "cost, match",
    [
        (lambda q, y, u: ca.vertcat(u[0], u[1]), r"scalar expression, got shape \(2, 1\)"),
        (lambda q, y, u: u[5] ** 2, r"out of bounds with supplied length of 2"),
        (lambda q, y, u: u.T @ ca.DM.eye(3) @ u, r"incompatible dimensions"),
        (lambda q, y, u: ca.Function("f", [ca.SX.sym("a", 3)], [ca.SX.sym("a", 3)[0]])(u), r"cost"),
        (
            lambda q, y, u: ca.Function("f", [a := ca.SX.sym("a", 3)], [ca.sumsqr(a)])(u),
            r"casadi Function 'f'.*Input 0.*mismatching shape",
        ),
        (lambda q, y, u: "x", "str"),
        (lambda q, y, u: None, "NoneType"),
        (lambda q, y, u: ca.MX.sym("a"), "MX"),
        (lambda q, y, u: ca.dot(u, u) + ca.SX.sym("a"), r"symbols other than q, y, u.*\ba\b"),
        (lambda q, y, u: ca.dot(u, u) * np.nan, "not finite"),
        (lambda q, y, u: ca.dot(u, u) + np.inf, "not finite"),
    ],
)
def test_cost_errors_are_wrapped(sleigh, cost, match):
    with pytest.raises(gm.CostError, match=match) as excinfo:
        gm.OptimalControlProblem(sleigh, cost=cost)
    assert_clean(excinfo)
    assert "\n" not in str(excinfo.value)


# -- 4. a step that converges to a distant root ----------------------------------------------


def test_large_step_is_flagged(paper_ocp):
    """h = 3 on the paper's problem: at step 3 (t = 9) Newton from the predictor contracts by
    |dw_1| / |dw_0| = 1.27 > 1/2 and lands on a root where H jumps from 0.005 to -6.8."""
    with pytest.warns(gm.GeomechWarning, match=r"step 3 \(t = 9,.*suspect_steps") as record:
        traj = run(paper_ocp, T=20.0, h=3.0)
    assert len([w for w in record if issubclass(w.category, gm.GeomechWarning)]) == 1  # once per run
    assert traj.suspect_steps.tolist()[0] == 3
    assert traj.metrics()["suspect_steps"] == traj.suspect_steps.size >= 1
    dH = np.abs(np.diff(traj.energy()))
    assert dH[3] > 1 and dH[:3].max() < 1e-2  # the flagged step is the one where H jumps


@pytest.mark.parametrize("method", ["midpoint", "gauss2", "triple-jump", "projected-midpoint"])
def test_resolved_steps_are_not_flagged(paper_ocp, method):
    with warnings.catch_warnings():
        warnings.simplefilter("error", gm.GeomechWarning)
        traj = run(paper_ocp, T=2.0, h=0.05, method=method)
    assert traj.suspect_steps.size == 0 and traj.metrics()["suspect_steps"] == 0


def test_explicit_methods_have_no_root_to_suspect(paper_ocp):
    traj = run(paper_ocp, T=20.0, h=3.0, method="rk4")
    assert traj.suspect_steps.size == 0


def test_newton_contraction_of_one_kernel(paper_ocp):
    """The measure itself: 0 when the predictor is the root (h = 0), small and vanishing with h
    (here like h^3) for a resolved step, above 1/2 for the step that lands on a distant root."""
    from geomech.integrators.base import step_with_contraction

    method = gm.integrators.get("midpoint")
    z = np.array([1.0, 1.0, np.pi, 0.5, 0.5, 0.3, 1.0, 0.2, 0.1, 0.4])
    _, _, theta0 = step_with_contraction(method, paper_ocp, z, 0.0)
    _, _, small = step_with_contraction(method, paper_ocp, z, 0.05)
    _, _, larger = step_with_contraction(method, paper_ocp, z, 0.1)
    assert theta0 == 0.0 and 0 < small < 1e-5 and 4 < larger / small < 16
    traj = run(paper_ocp, T=9.0, h=3.0)
    _, _, far = step_with_contraction(method, paper_ocp, traj.z[-1], 3.0)
    assert far > 1.0


@pytest.mark.parametrize(
    "builder, name",
    [(gm.models.chaplygin_sleigh, "m"), (gm.models.rolling_disk, "r"), (gm.models.diff_drive, "wheel_mass")],
)
@pytest.mark.parametrize("value", ["2", True, 0.0, -1.0, np.inf, np.nan, 1j])
def test_model_parameters_are_positive_real_numbers(builder, name, value):
    """The builders' sizes and masses: one rule (checks.positive_real), no string or boolean taken
    for a number (float("2") and float(True) were)."""
    with pytest.raises(gm.GeomechInputError, match=f"{name} must be a finite number > 0, got {name} = "):
        builder(**{name: value})
