"""Property tests of the public entry points on arbitrary input: strings, None, NaN, inf, huge
and subnormal numbers, wrong shapes, complex numbers, booleans, nested lists. The only
exceptions allowed are GeomechInputError (bad input) and SolverError (a solver failed); a
call that succeeds must return what it promises. Round trips of ``integrate`` / ``difference``
on the diff drive and the SE(2) sleigh.

Fast by construction: few examples, tiny horizons, the Python backend (``geomech.compiled``'s
path is switched off for this module, so that ``shoot``, which integrates its solution with
the default backend, compiles nothing)."""

import re

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import geomech as gm
from geomech import compiled

ALLOWED = (gm.GeomechInputError, gm.SolverError)
#: numpy's and casadi's own error text, which must not reach the user inside geomech's errors
FOREIGN = re.compile(r"\.cpp:\d+|Function::call|ufunc|unhashable|'NoneType' object|SVD did not converge")
FAST = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


@pytest.fixture(scope="module", autouse=True)
def python_backend():
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(compiled, "applies", lambda ocp, method: False)
        yield


@pytest.fixture(scope="module")
def models():
    return {
        "sleigh": gm.models.chaplygin_sleigh(),
        "sleigh_se2": gm.models.chaplygin_sleigh(root="planar"),
        "diff_drive": gm.models.diff_drive(),
    }


@pytest.fixture(scope="module")
def ocps(models):
    return {name: gm.OptimalControlProblem(system) for name, system in models.items()}


def call(fn, *args, **kwargs):
    """``fn(*args, **kwargs)``, or None if it raised one of the ALLOWED errors."""
    try:
        return fn(*args, **kwargs)
    except ALLOWED as error:
        assert str(error) and not FOREIGN.search(str(error)), str(error)
        return None


def refuses(fn, *args, **kwargs) -> bool:
    """Whether ``fn(*args, **kwargs)`` refuses its input: a GeomechInputError (one line, none of
    numpy's or casadi's own text). A broken argument must be refused, not computed with."""
    try:
        fn(*args, **kwargs)
    except gm.GeomechInputError as error:
        assert str(error) and not FOREIGN.search(str(error)), str(error)
        return True
    return False


# -- what "valid" means, independently of geomech's own checks -----------------------------------
def is_real(v) -> bool:
    """One real number: a Python or numpy int or float (or a 0-d array of one), not a bool."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v[()]
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def is_finite(v) -> bool:
    return (
        is_real(v) and bool(np.isfinite(float(v)))
        if not (is_real(v) and isinstance(v, int) and abs(v) > 1e308)
        else False
    )


def is_positive(v) -> bool:
    return is_finite(v) and float(v) > 0


def is_integer(v, low=1) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) and v >= low


def _has_bool(v) -> bool:
    return any(_has_bool(x) if isinstance(x, (list, tuple)) else isinstance(x, (bool, np.bool_)) for x in v)


def is_vector(v, size) -> bool:
    """``size`` finite real numbers: a list, tuple or array of shape (size,) (or a single row or column)."""
    if v is None or isinstance(v, (str, bytes, dict, set)) or (isinstance(v, (list, tuple)) and _has_bool(v)):
        return False
    try:
        a = np.asarray(v)
    except (TypeError, ValueError):
        return False
    if a.dtype.kind not in "iuf":
        return False
    if a.ndim == 2 and 1 in a.shape:
        a = a.ravel()
    return a.shape == (size,) and bool(np.all(np.isfinite(a.astype(float))))


def without_valid(strategy, valid):
    """``strategy`` with the values that ``valid`` accepts left out: junk that is junk."""
    return strategy.filter(lambda v: not valid(v))


# -- strategies --------------------------------------------------------------------------------
EXTREME = [float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 1e-320, 0.0, -0.0, -1.0, 2.0**63]
# (no unbounded numbers: a horizon T = 123456 with h = 0.1 is valid, and a million steps long)
junk_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=4),
    st.sampled_from(EXTREME),
    st.complex_numbers(max_magnitude=1e3),
    st.integers(-3, 3),
    st.sampled_from([2**70, -(2**70)]),
    st.sampled_from(
        [
            np.float32(0.1),
            np.int64(3),
            np.bool_(True),
            np.array(0.2),
            np.array([0.1, 0.2]),
            [0.1],
            (),
            {"a": 1},
            b"1",
            object(),
        ]
    ),
)
moderate = st.floats(-2.0, 2.0, allow_nan=False)


def good_vectors(size):
    good = st.lists(moderate, min_size=size, max_size=size)
    return st.one_of(good, good.map(np.array), good.map(lambda v: np.array(v)[:, None]))


def junk_vectors(size):
    """Vectors that are not ``size`` finite real numbers of moderate size, or nothing like a vector."""
    good = st.lists(moderate, min_size=size, max_size=size)
    return st.one_of(
        st.lists(moderate, min_size=0, max_size=size + 2).filter(lambda v: len(v) != size),
        st.lists(st.one_of(moderate, junk_scalars), min_size=size, max_size=size),
        st.lists(st.lists(moderate, min_size=2, max_size=2), min_size=size, max_size=size),
        good.map(lambda v: np.array(v) * 1e300),
        good.map(lambda v: np.array(v) + 1j),
        good.map(lambda v: np.array(v).astype(str)),
        st.just([True] * size),
        junk_scalars,
        st.dictionaries(st.text(max_size=2), moderate, max_size=2),
    )


def arguments(data, valid: dict, junk: dict) -> tuple:
    """Draw one value per argument: all valid, or one of those with junk (or all of them) junk.
    Returns ``(values, broken)`` with ``broken`` None (all valid), an argument name, or ``"all"``."""
    which = data.draw(st.sampled_from([None, "all"] + list(junk)), label="broken")
    return {
        name: data.draw(junk[name] if name in junk and which in (name, "all") else valid[name], label=name)
        for name in valid
    }, which


METHOD_NAMES = st.sampled_from(["midpoint", "rk4", "gauss1", "stormer-verlet", "projected-midpoint"])
BAD_METHODS = st.sampled_from(["no-such-method", None, ["midpoint"], 3, b"midpoint", {"midpoint"}])
#: junk scalars that are no finite number > 0, no integer >= 1 (>= 0), no time >= 0
JUNK_POSITIVE = without_valid(junk_scalars, is_positive)
JUNK_COUNT = without_valid(junk_scalars, is_integer)
JUNK_COUNT0 = without_valid(junk_scalars, lambda v: is_integer(v, 0))
JUNK_TIME = without_valid(junk_scalars, lambda v: is_finite(v) and float(v) >= 0)


# -- integrate, ocp.state, the numeric OCP API --------------------------------------------------
# Each case: ``(valid, junk, run)``: per argument a strategy of valid values and one of junk
# (values that are no valid argument by the predicates above), and ``run(args)`` the call.


def integrate_case(ocps, name="sleigh"):
    ocp = ocps[name]
    state = st.lists(moderate, min_size=ocp.nz - ocp.nq, max_size=ocp.nz - ocp.nq).map(
        lambda rest: np.concatenate([ocp.system.neutral(), rest])
    )
    valid = {
        "z0": state,
        "T": st.floats(0.0, 0.3),
        "h": st.floats(0.1, 0.3),
        "method": METHOD_NAMES,
        "tol": st.floats(1e-12, 1e-6),
        "max_iter": st.integers(3, 50),
        "progress": st.just(None),
    }
    junk = {
        "z0": without_valid(junk_vectors(ocp.nz), lambda v: is_vector(v, ocp.nz)),
        "T": JUNK_TIME,
        "h": JUNK_POSITIVE,
        "method": BAD_METHODS,
        "tol": JUNK_POSITIVE,
        "max_iter": JUNK_COUNT,
        "progress": junk_scalars.filter(lambda v: v is not None and not callable(v)),
    }

    def run(a):
        return gm.integrate(
            ocp,
            a["z0"],
            a["T"],
            a["h"],
            a["method"],
            tol=a["tol"],
            max_iter=a["max_iter"],
            progress=a["progress"],
            backend="python",
        )

    return valid, junk, run


def state_case(ocps, name="sleigh", velocity="y"):
    ocp = ocps[name]
    size = ocp.k if velocity == "y" else ocp.nv
    valid = {
        "q": st.just(ocp.system.neutral()),
        velocity: good_vectors(ocp.k)
        if velocity == "y"
        else st.just(ocp.system.basis(ocp.system.neutral()) @ np.ones(ocp.k)),
        "p_q": st.one_of(st.none(), good_vectors(ocp.nv)),
        "p_y": st.one_of(st.none(), good_vectors(ocp.k)),
    }
    junk = {
        "q": without_valid(junk_vectors(ocp.nq), lambda v: is_vector(v, ocp.nq)),
        velocity: without_valid(junk_vectors(size), lambda v: is_vector(v, size)),
        "p_q": without_valid(junk_vectors(ocp.nv), lambda v: v is None or is_vector(v, ocp.nv)),
        "p_y": without_valid(junk_vectors(ocp.k), lambda v: v is None or is_vector(v, ocp.k)),
    }

    def run(a):
        a = dict(a)
        return ocp.state(a.pop("q"), **a)

    return valid, junk, run


@FAST
@given(name=st.sampled_from(["sleigh", "sleigh_se2"]), data=st.data())
def test_integrate(ocps, name, data):
    ocp = ocps[name]
    valid, junk, run = integrate_case(ocps, name)
    args, broken = arguments(data, valid, junk)
    if broken is not None:
        assert refuses(run, args), (broken, args)
        return
    traj = run(args)  # valid input on a tiny horizon: a trajectory, no exception
    T, h = float(args["T"]), float(args["h"])
    assert traj.z.shape == (traj.t.size, ocp.nz) and np.all(np.isfinite(traj.z))
    # time_grid absorbs T / h within 1e-9 of a whole number of steps
    assert traj.t[0] == 0.0 and abs(traj.t[-1] - T) <= 1e-9 * h
    assert traj.metrics()["suspect_steps"] == traj.suspect_steps.size
    assert traj.phi_d(squeeze=False).shape == (traj.steps, ocp.system.c)


@FAST
@given(name=st.sampled_from(["sleigh", "sleigh_se2", "diff_drive"]), data=st.data())
def test_state_and_numeric_api(ocps, name, data):
    ocp = ocps[name]
    velocity = data.draw(st.sampled_from(["y", "qdot"]), label="velocity")
    valid, junk, run = state_case(ocps, name, velocity)
    args, broken = arguments(data, valid, junk)
    if broken is not None:
        assert refuses(run, args), (broken, args)
    else:
        z = run(args)
        assert z.shape == (ocp.nz,) and np.all(np.isfinite(z))
        np.testing.assert_array_equal(ocp.check_state(z), z)
        assert np.isfinite(ocp.hamiltonian(z)) and ocp.vector_field(z).shape == (2 * ocp.N,)
        assert ocp.control(z).shape == (ocp.m,)
    bad = data.draw(without_valid(junk_vectors(ocp.nz), lambda v: is_vector(v, ocp.nz)), label="bad z")
    for fn in (ocp.hamiltonian, ocp.vector_field, ocp.control, ocp.check_state):
        assert refuses(fn, bad), (fn, bad)
    call(ocp.cost, data.draw(junk_vectors(ocp.nq)), data.draw(good_vectors(ocp.k)), data.draw(junk_vectors(ocp.m)))


BAD_COSTS = [
    None,
    lambda q, y, u: ca.dot(u, u) + 0.1 * ca.sumsqr(u) ** 2,
    "cost",
    3,
    lambda q, y, u: u,
    lambda q, y, u: u[7],
    lambda q, y, u: ca.MX.sym("c"),
    lambda q, y, u: 0 * ca.dot(u, u),
    lambda q, y, u: ca.dot(u, u) / 0,
    lambda q, y, u: 1 / 0,
    lambda q, y, u: [ca.dot(u, u)],
    lambda q, y, u: ca.dot(u, u) + ca.SX.sym("free"),
    lambda q, y, u: np.array([1.0, 2.0]),
    lambda q, y, u: ca.dot(u, u) + q[0] * u[0],
    lambda *args: ca.dot(args[2], args[2]),
    lambda q: q,
]


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(
    name=st.sampled_from(["sleigh", "sleigh_se2"]),
    cost=st.sampled_from(BAD_COSTS),
    input_matrix=st.one_of(st.none(), junk_scalars),
    seed=st.one_of(st.integers(0, 5), junk_scalars),
)
def test_optimal_control_problem(models, name, cost, input_matrix, seed):
    ocp = call(gm.OptimalControlProblem, models[name], cost, input_matrix, seed)
    if ocp is not None:
        assert ocp.nz == ocp.nq + 2 * ocp.k + ocp.nv and input_matrix is None
        z = np.concatenate([models[name].neutral(), np.full(ocp.nz - ocp.nq, 0.3)])
        assert np.isfinite(ocp.hamiltonian(z)) and ocp.control(z).shape == (ocp.m,)


# -- boundary value problems and shooting -------------------------------------------------------
def bvp_case(ocps):
    ocp = ocps["sleigh"]
    n = ocp.nq + ocp.k
    point = st.one_of(
        good_vectors(n),
        st.builds(lambda q, y: {"q": q, "y": y}, good_vectors(3), good_vectors(2)),
        st.tuples(
            st.lists(moderate, min_size=3, max_size=3).map(np.asarray), st.lists(moderate, min_size=2, max_size=2)
        ),
    )

    def is_point(v):
        if isinstance(v, dict):
            return (
                set(v) in ({"q", "y"}, {"q", "qdot"})
                and is_vector(v["q"], 3)
                and is_vector(v.get("y", v.get("qdot")), 2 if "y" in v else 3)
            )
        return is_vector(v, n)

    junk_point = without_valid(
        st.one_of(
            junk_vectors(n), st.dictionaries(st.sampled_from(["q", "y", "qdot", "x"]), junk_vectors(3), max_size=3)
        ),
        is_point,
    )
    valid = {"start": point, "goal": point, "T": st.floats(0.2, 1.0)}
    junk = {"start": junk_point, "goal": junk_point, "T": JUNK_POSITIVE}
    return valid, junk, lambda a: gm.BoundaryValueProblem(ocp, a["start"], a["goal"], a["T"])


def shoot_case(ocps):
    ocp = ocps["sleigh"]
    bvp = gm.BoundaryValueProblem(ocp, np.zeros(5), [0.3, 0.0, 0.0, 0.0, 0.0], 0.5)
    valid = {
        "method": st.sampled_from(["midpoint", "rk4", "stormer-verlet"]),
        "h": st.floats(0.125, 0.25),  # two steps at least: segments = 2 is valid
        "segments": st.integers(1, 2),
        "p0": st.one_of(st.none(), good_vectors(ocp.N)),
        "tol": st.floats(1e-10, 1e-6),
        "max_iter": st.integers(1, 2),
        "continuation": st.just(False),
        "max_perturbations": st.integers(0, 1),
        "newton_tol": st.floats(1e-14, 1e-8),
        "newton_max_iter": st.integers(5, 30),
    }
    junk = {
        "method": BAD_METHODS,
        "h": JUNK_POSITIVE,
        "segments": JUNK_COUNT,
        "p0": without_valid(junk_vectors(ocp.N), lambda v: v is None or is_vector(v, ocp.N)),
        "tol": JUNK_POSITIVE,
        "max_iter": JUNK_COUNT,
        "continuation": junk_scalars.filter(lambda v: not isinstance(v, (bool, np.bool_))),
        "max_perturbations": JUNK_COUNT0,
        "newton_tol": JUNK_POSITIVE,
        "newton_max_iter": JUNK_COUNT,
    }
    return valid, junk, lambda a: gm.shoot(bvp, **a)


def valid_or_refused(data, case):
    """Draw a case's arguments (:func:`arguments`): ``(run, args)`` if all are valid; None after
    asserting that the call refuses them if one (or all) is broken."""
    valid, junk, run = case
    args, broken = arguments(data, valid, junk)
    if broken is not None:
        assert refuses(run, args), (broken, args)
        return None
    return run, args


@FAST
@given(data=st.data())
def test_boundary_value_problem(ocps, data):
    drawn = valid_or_refused(data, bvp_case(ocps))
    if drawn is None:
        return
    run, args = drawn
    bvp = run(args)
    assert bvp.start.shape == bvp.goal.shape == (5,) and bvp.T > 0


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_shoot(ocps, data):
    drawn = valid_or_refused(data, shoot_case(ocps))
    if drawn is None:
        return
    run, args = drawn
    result = call(run, args)
    assert result is not None  # a failure to converge is a result, never an exception
    # the direct solve, a scaled retry (a badly scaled problem only): max_iter each, and the perturbations
    assert result.p0.shape == (ocps["sleigh"].N,) and result.iterations <= 2 * (int(args["max_iter"]) + 4)
    # success is judged by the residual against tol times the problem's scale (1 here), or the
    # flow's round-off 1e-9 max(1, |z|), and by nothing else
    bound = max(float(args["tol"]) * result.bvp.scale, 1e-9 * max(1.0, np.abs(result.trajectory.z).max()))
    assert result.tolerance == bound and result.success == (result.residual <= bound and "converged" in result.message)


#: every case and its arguments: each argument broken alone must be refused
CASES = {
    "integrate": (integrate_case, ("z0", "T", "h", "method", "tol", "max_iter", "progress")),
    "state-y": (lambda ocps: state_case(ocps, "sleigh_se2", "y"), ("q", "y", "p_q", "p_y")),
    "state-qdot": (lambda ocps: state_case(ocps, "diff_drive", "qdot"), ("q", "qdot", "p_q", "p_y")),
    "bvp": (bvp_case, ("start", "goal", "T")),
    "shoot": (
        shoot_case,
        (
            "method",
            "h",
            "segments",
            "p0",
            "tol",
            "max_iter",
            "continuation",
            "max_perturbations",
            "newton_tol",
            "newton_max_iter",
        ),
    ),
}


@pytest.mark.parametrize("case, argument", [(case, a) for case, (_, names) in CASES.items() for a in names])
@settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_each_broken_argument_is_refused(ocps, case, argument, data):
    """One argument junk, the others valid: refused with a GeomechInputError, every argument in
    turn (the tests above draw which one is broken, and may not draw each)."""
    valid, junk, run = CASES[case][0](ocps)
    assert set(CASES[case][1]) == set(junk)
    args = {name: data.draw(junk[name] if name == argument else valid[name], label=name) for name in valid}
    assert refuses(run, args), (argument, args)


# -- configurations, integrate / difference ------------------------------------------------------
@FAST
@given(name=st.sampled_from(["sleigh", "sleigh_se2", "diff_drive"]), data=st.data())
def test_configuration(models, name, data):
    system = models[name]
    valid = st.one_of(st.integers(0, 2**32 - 1).map(system.random_configuration), good_vectors(system.nv))
    values = data.draw(st.one_of(valid, junk_vectors(system.nq), junk_vectors(system.nv)), label="values")
    q = call(system.configuration, values)
    if q is not None:
        assert q.shape == (system.nq,) and np.all(np.isfinite(q))
        np.testing.assert_array_equal(system.configuration(q), q)  # a configuration is its own


@FAST
@given(name=st.sampled_from(["sleigh_se2", "diff_drive"]), seed=st.integers(0, 2**32 - 2), data=st.data())
def test_integrate_difference_round_trip(models, name, seed, data):
    system = models[name]
    q0, q1 = system.random_configuration(seed), system.random_configuration(seed + 1)
    v = np.array(data.draw(st.lists(st.floats(-3.0, 3.0), min_size=system.nv, max_size=system.nv), label="v"))
    # |angle| < pi: the logarithm returns the smallest rotation, so difference inverts integrate
    np.testing.assert_allclose(system.difference(q0, system.integrate(q0, v)), v, atol=1e-9)
    np.testing.assert_allclose(system.integrate(q0, system.difference(q0, q1)), q1, atol=1e-9)
    junk_q = data.draw(without_valid(junk_vectors(system.nq), lambda q: is_vector(q, system.nq)), label="junk q")
    assert refuses(system.integrate, junk_q, v) and refuses(system.difference, junk_q, q1)
    junk_v = data.draw(without_valid(junk_vectors(system.nv), lambda w: is_vector(w, system.nv)), label="junk v")
    assert refuses(system.integrate, q0, junk_v)


# -- constraint constructors ---------------------------------------------------------------------
@FAST
@given(data=st.data())
def test_constraint_constructors(data):
    from geomech.constraints import _NAMED_AXES

    unit = st.one_of(
        st.sampled_from(["x", "-y", "z"]),
        st.lists(moderate, min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3),
    )
    # junk axes: a bad name, or no 3-vector of finite numbers, or exactly zero (a finite non-zero
    # 3-vector, however small or large, is an axis)
    bad_axis = without_valid(
        st.one_of(st.sampled_from(["w", "0 0 0", "", [0, 0, 0]]), junk_vectors(3)),
        lambda v: (isinstance(v, str) and v in _NAMED_AXES) or (is_vector(v, 3) and np.any(np.asarray(v, float) != 0)),
    )
    args, broken = arguments(
        data,
        {
            "frame": st.sampled_from(["blade", "left_wheel"]),
            "axis": unit,
            "radius": st.one_of(st.none(), st.floats(0.05, 1)),
            "normal": unit,
            "rows": st.sampled_from(["both", "forward"]),
            "name": st.one_of(st.none(), st.text(max_size=4)),
        },
        {
            "frame": junk_scalars.filter(lambda v: not isinstance(v, str)),
            "axis": bad_axis,
            "radius": without_valid(junk_scalars, lambda v: v is None or is_positive(v)),
            "normal": bad_axis,
            "rows": junk_scalars.filter(lambda v: not (isinstance(v, str) and v in ("both", "forward"))),
        },
    )
    knife_args = (args["frame"], args["axis"], args["name"])
    wheel_args = (args["frame"], args["radius"], args["axis"], args["normal"], args["name"], args["rows"])
    if broken in ("all", "frame", "axis"):
        assert refuses(gm.KnifeEdge, *knife_args), (broken, knife_args)
    if broken is not None:
        assert refuses(gm.RollingWheel, *wheel_args), (broken, wheel_args)
    knife, wheel = call(gm.KnifeEdge, *knife_args), call(gm.RollingWheel, *wheel_args)
    if broken is None:
        assert knife is not None and wheel is not None
        assert abs(np.linalg.norm(knife.axis) - 1) < 1e-12 and abs(np.linalg.norm(wheel.normal) - 1) < 1e-12
    call(gm.LinearConstraint, args["frame"], args["name"])
    call(gm.LinearConstraint, lambda q: ca.horzcat(ca.sin(q[2]), -ca.cos(q[2]), 0), args["frame"])


@pytest.mark.parametrize(
    "make",
    [
        lambda m, o: gm.KnifeEdge("blade", axis=[1j, 0, 1]),
        lambda m, o: gm.RollingWheel("left_wheel", radius=0.1, normal=[0, 0, 1 + 1j]),
        lambda m, o: gm.RollingWheel("left_wheel", rows=np.array(["both", "forward"])),
        lambda m, o: gm.RollingWheel("left_wheel", normal=[0.0, 0j, None]),
        lambda m, o: gm.BoundaryValueProblem(o["sleigh"], np.zeros(5) + 1j, np.zeros(5), 1.0),
        lambda m, o: gm.BoundaryValueProblem(
            o["sleigh"], np.array([0.0, 1.0, 0.0, 0.0, 0.0]) * 1e300, np.zeros(5), 1.0
        ),
        lambda m, o: m["sleigh"].configuration([0.0, 0.0, np.array([0.1, 0.2])]),
        lambda m, o: m["diff_drive"].configuration([0.0, 0.0, 0.0, 0.0, np.inf]),
        lambda m, o: m["diff_drive"].configuration([0.0, 0.0, 0.0, 0.0, np.nan]),
        lambda m, o: gm.RollingWheel("left_wheel", normal=[0.0, 0.0, np.array([0.1, 0.2])]),
    ]
    + [lambda m, o, T=T: gm.BoundaryValueProblem(o["sleigh"], np.zeros(5), np.zeros(5), T) for T in ("1", b"1", 1j)],
    ids=[
        "axis-complex",
        "normal-complex",
        "rows-array",
        "normal-mixed",
        "start-complex",
        "start-huge",
        "configuration-ragged",
        "coordinates-inf",
        "coordinates-nan",
        "normal-ragged",
        "T-str",
        "T-bytes",
        "T-complex",
    ],
)
def test_examples_the_campaign_found(models, ocps, make):
    """Inputs that reached numpy's or casadi's own errors (or were silently changed) before
    the lead's input checks, found by these properties run long (400 examples, not derandomized)."""
    with pytest.raises(gm.GeomechInputError) as excinfo:
        make(models, ocps)
    assert not FOREIGN.search(str(excinfo.value)), str(excinfo.value)
