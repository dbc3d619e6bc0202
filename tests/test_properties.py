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
    return {"sleigh": gm.models.chaplygin_sleigh(), "sleigh_se2": gm.models.chaplygin_sleigh(root="planar"),
            "diff_drive": gm.models.diff_drive()}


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


# -- strategies --------------------------------------------------------------------------------
EXTREME = [float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 1e-320, 0.0, -0.0, -1.0, 2.0 ** 63]
# (no unbounded numbers: a horizon T = 123456 with h = 0.1 is valid, and a million steps long)
junk_scalars = st.one_of(
    st.none(), st.booleans(), st.text(max_size=4), st.sampled_from(EXTREME),
    st.complex_numbers(max_magnitude=1e3), st.integers(-3, 3), st.sampled_from([2 ** 70, -2 ** 70]),
    st.sampled_from([np.float32(0.1), np.int64(3), np.bool_(True), np.array(0.2), np.array([0.1, 0.2]), [0.1], (),
                     {"a": 1}, b"1", object()]))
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
        good.map(lambda v: np.array(v) * 1e300), good.map(lambda v: np.array(v) + 1j),
        good.map(lambda v: np.array(v).astype(str)), st.just([True] * size), junk_scalars,
        st.dictionaries(st.text(max_size=2), moderate, max_size=2))


def arguments(data, valid: dict, junk: dict) -> tuple:
    """Draw one value per argument: all valid, or one of them (or all) junk. Returns
    ``(values, broken)`` with ``broken`` None (all valid), an argument name, or ``"all"``."""
    broken = data.draw(st.sampled_from([None, "all"] + list(valid)), label="broken")
    return {name: data.draw(junk[name] if broken in (name, "all") else valid[name], label=name)
            for name in valid}, broken


METHOD_NAMES = st.sampled_from(["midpoint", "rk4", "gauss1", "stormer-verlet", "projected-midpoint"])
BAD_METHODS = st.sampled_from(["no-such-method", None, ["midpoint"], 3, b"midpoint", {"midpoint"}])


# -- integrate, ocp.state, the numeric OCP API --------------------------------------------------
@FAST
@given(name=st.sampled_from(["sleigh", "sleigh_se2"]), data=st.data())
def test_integrate(ocps, name, data):
    ocp = ocps[name]
    state = st.lists(moderate, min_size=ocp.nz - ocp.nq, max_size=ocp.nz - ocp.nq).map(
        lambda rest: np.concatenate([ocp.system.neutral(), rest]))
    args, broken = arguments(data, {
        "z0": state, "T": st.floats(0.0, 0.3), "h": st.floats(0.1, 0.3), "method": METHOD_NAMES,
        "tol": st.floats(1e-12, 1e-6), "max_iter": st.integers(3, 50), "progress": st.just(None)}, {
        "z0": junk_vectors(ocp.nz), "T": junk_scalars, "h": junk_scalars, "method": BAD_METHODS,
        "tol": junk_scalars, "max_iter": junk_scalars, "progress": junk_scalars})
    traj = call(gm.integrate, ocp, args["z0"], args["T"], args["h"], args["method"], tol=args["tol"],
                max_iter=args["max_iter"], progress=args["progress"], backend="python")
    if broken is None:
        assert traj is not None  # valid input on a tiny horizon: a trajectory
    if traj is not None:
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
    neutral = st.just(ocp.system.neutral())
    velocity = data.draw(st.sampled_from(["y", "qdot"]), label="velocity")
    args, broken = arguments(data, {
        "q": neutral, velocity: good_vectors(ocp.k if velocity == "y" else ocp.nv) if velocity == "y"
        else st.just(ocp.system.basis(ocp.system.neutral()) @ np.ones(ocp.k)),
        "p_q": st.one_of(st.none(), good_vectors(ocp.nv)), "p_y": st.one_of(st.none(), good_vectors(ocp.k))}, {
        "q": junk_vectors(ocp.nq), velocity: junk_vectors(ocp.k if velocity == "y" else ocp.nv),
        "p_q": junk_vectors(ocp.nv), "p_y": junk_vectors(ocp.k)})
    q = args.pop("q")
    z = call(ocp.state, q, **args)
    if broken is None:
        assert z is not None
    if z is not None:
        assert z.shape == (ocp.nz,) and np.all(np.isfinite(z))
        np.testing.assert_array_equal(ocp.check_state(z), z)
        assert np.isfinite(ocp.hamiltonian(z)) and ocp.vector_field(z).shape == (2 * ocp.N,)
        assert ocp.control(z).shape == (ocp.m,)
    bad = data.draw(junk_vectors(ocp.nz), label="bad z")
    for fn in (ocp.hamiltonian, ocp.vector_field, ocp.control, ocp.check_state):
        call(fn, bad)
    call(ocp.cost, data.draw(junk_vectors(ocp.nq)), data.draw(good_vectors(ocp.k)), data.draw(junk_vectors(ocp.m)))


BAD_COSTS = [None, lambda q, y, u: ca.dot(u, u) + 0.1 * ca.sumsqr(u) ** 2, "cost", 3, lambda q, y, u: u,
             lambda q, y, u: u[7], lambda q, y, u: ca.MX.sym("c"), lambda q, y, u: 0 * ca.dot(u, u),
             lambda q, y, u: ca.dot(u, u) / 0, lambda q, y, u: 1 / 0, lambda q, y, u: [ca.dot(u, u)],
             lambda q, y, u: ca.dot(u, u) + ca.SX.sym("free"), lambda q, y, u: np.array([1.0, 2.0]),
             lambda q, y, u: ca.dot(u, u) + q[0] * u[0], lambda *args: ca.dot(args[2], args[2]), lambda q: q]


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(name=st.sampled_from(["sleigh", "sleigh_se2"]), cost=st.sampled_from(BAD_COSTS),
       input_matrix=st.one_of(st.none(), junk_scalars), seed=st.one_of(st.integers(0, 5), junk_scalars))
def test_optimal_control_problem(models, name, cost, input_matrix, seed):
    ocp = call(gm.OptimalControlProblem, models[name], cost, input_matrix, seed)
    if ocp is not None:
        assert ocp.nz == ocp.nq + 2 * ocp.k + ocp.nv and input_matrix is None
        z = np.concatenate([models[name].neutral(), np.full(ocp.nz - ocp.nq, 0.3)])
        assert np.isfinite(ocp.hamiltonian(z)) and ocp.control(z).shape == (ocp.m,)


# -- boundary value problems and shooting -------------------------------------------------------
@FAST
@given(data=st.data())
def test_boundary_value_problem(ocps, data):
    ocp = ocps["sleigh"]
    n = ocp.nq + ocp.k
    point = st.one_of(good_vectors(n), st.builds(lambda q, y: {"q": q, "y": y}, good_vectors(3), good_vectors(2)),
                      st.tuples(st.lists(moderate, min_size=3, max_size=3).map(np.asarray),
                                st.lists(moderate, min_size=2, max_size=2)))
    junk_point = st.one_of(junk_vectors(n), st.dictionaries(st.sampled_from(["q", "y", "qdot", "x"]),
                                                            junk_vectors(3), max_size=3))
    args, broken = arguments(data, {"start": point, "goal": point, "T": st.floats(0.2, 1.0)},
                             {"start": junk_point, "goal": junk_point, "T": junk_scalars})
    bvp = call(gm.BoundaryValueProblem, ocp, args["start"], args["goal"], args["T"])
    if broken is None:
        assert bvp is not None
    if bvp is not None:
        assert bvp.start.shape == bvp.goal.shape == (n,) and bvp.T > 0


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_shoot(ocps, data):
    ocp = ocps["sleigh"]
    bvp = gm.BoundaryValueProblem(ocp, np.zeros(5), [0.3, 0.0, 0.0, 0.0, 0.0], 0.5)
    args, broken = arguments(data, {
        "method": st.sampled_from(["midpoint", "rk4", "stormer-verlet"]), "h": st.floats(0.125, 0.25),  # two steps at least: segments = 2 is valid
        "segments": st.integers(1, 2), "p0": st.one_of(st.none(), good_vectors(ocp.N)),
        "tol": st.floats(1e-10, 1e-6), "max_iter": st.integers(1, 2), "continuation": st.just(False),
        "max_perturbations": st.integers(0, 1), "newton_tol": st.floats(1e-14, 1e-8),
        "newton_max_iter": st.integers(5, 30)}, {
        "method": BAD_METHODS, "h": junk_scalars, "segments": junk_scalars, "p0": junk_vectors(ocp.N),
        "tol": junk_scalars, "max_iter": junk_scalars, "continuation": junk_scalars.filter(lambda v: v is not False),
        "max_perturbations": junk_scalars, "newton_tol": junk_scalars, "newton_max_iter": junk_scalars})
    if args["continuation"] is True and args["max_iter"] != 1:
        args["continuation"] = False  # the continuation multiplies the budget: keep the example cheap
    result = call(gm.shoot, bvp, **args)
    if broken is None:
        assert result is not None  # a failure to converge is a result, never an exception
    if result is not None:
        assert result.p0.shape == (ocp.N,) and result.iterations <= 3 * int(args["max_iter"]) + 4
        assert result.success == (result.residual <= max(float(args["tol"]), 1e-9))


# -- configurations, integrate / difference ------------------------------------------------------
@FAST
@given(name=st.sampled_from(["sleigh", "sleigh_se2", "diff_drive"]), data=st.data())
def test_configuration(models, name, data):
    system = models[name]
    valid = st.one_of(st.integers(0, 2 ** 32 - 1).map(system.random_configuration), good_vectors(system.nv))
    values = data.draw(st.one_of(valid, junk_vectors(system.nq), junk_vectors(system.nv)), label="values")
    q = call(system.configuration, values)
    if q is not None:
        assert q.shape == (system.nq,) and np.all(np.isfinite(q))
        np.testing.assert_array_equal(system.configuration(q), q)  # a configuration is its own


@FAST
@given(name=st.sampled_from(["sleigh_se2", "diff_drive"]), seed=st.integers(0, 2 ** 32 - 2), data=st.data())
def test_integrate_difference_round_trip(models, name, seed, data):
    system = models[name]
    q0, q1 = system.random_configuration(seed), system.random_configuration(seed + 1)
    v = np.array(data.draw(st.lists(st.floats(-3.0, 3.0), min_size=system.nv, max_size=system.nv), label="v"))
    # |angle| < pi: the logarithm returns the smallest rotation, so difference inverts integrate
    np.testing.assert_allclose(system.difference(q0, system.integrate(q0, v)), v, atol=1e-9)
    np.testing.assert_allclose(system.integrate(q0, system.difference(q0, q1)), q1, atol=1e-9)
    call(system.integrate, data.draw(junk_vectors(system.nq)), v)
    call(system.integrate, q0, data.draw(junk_vectors(system.nv)))
    call(system.difference, data.draw(junk_vectors(system.nq)), q1)


# -- constraint constructors ---------------------------------------------------------------------
@FAST
@given(data=st.data())
def test_constraint_constructors(data):
    unit = st.one_of(st.sampled_from(["x", "-y", "z"]), st.lists(moderate, min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 1e-3))
    bad_axis = st.one_of(st.sampled_from(["w", "0 0 0", "", [0, 0, 0]]), junk_vectors(3))
    args, broken = arguments(data, {
        "frame": st.sampled_from(["blade", "left_wheel"]), "axis": unit,
        "radius": st.one_of(st.none(), st.floats(0.05, 1)), "normal": unit,
        "rows": st.sampled_from(["both", "forward"]), "name": st.one_of(st.none(), st.text(max_size=4))}, {
        "frame": junk_scalars.filter(lambda v: not isinstance(v, str)), "axis": bad_axis,
        "radius": junk_scalars.filter(lambda v: v is not None),
        "normal": bad_axis,
        "rows": junk_scalars.filter(lambda v: not (isinstance(v, str) and v in ("both", "forward"))),
        "name": st.just(None)})
    knife = call(gm.KnifeEdge, args["frame"], args["axis"], args["name"])
    wheel = call(gm.RollingWheel, args["frame"], args["radius"], args["axis"], args["normal"], args["name"],
                 args["rows"])
    if broken is None:
        assert knife is not None and wheel is not None
        assert abs(np.linalg.norm(knife.axis) - 1) < 1e-12 and abs(np.linalg.norm(wheel.normal) - 1) < 1e-12
    call(gm.LinearConstraint, args["frame"], args["name"])
    call(gm.LinearConstraint, lambda q: ca.horzcat(ca.sin(q[2]), -ca.cos(q[2]), 0), args["frame"])


@pytest.mark.parametrize("make", [
    lambda m, o: gm.KnifeEdge("blade", axis=[1j, 0, 1]),
    lambda m, o: gm.RollingWheel("left_wheel", radius=0.1, normal=[0, 0, 1 + 1j]),
    lambda m, o: gm.RollingWheel("left_wheel", rows=np.array(["both", "forward"])),
    lambda m, o: gm.RollingWheel("left_wheel", normal=[0.0, 0j, None]),
    lambda m, o: gm.BoundaryValueProblem(o["sleigh"], np.zeros(5) + 1j, np.zeros(5), 1.0),
    lambda m, o: gm.BoundaryValueProblem(o["sleigh"], np.array([0.0, 1.0, 0.0, 0.0, 0.0]) * 1e300, np.zeros(5), 1.0),
    lambda m, o: m["sleigh"].configuration([0.0, 0.0, np.array([0.1, 0.2])]),
    lambda m, o: m["diff_drive"].configuration([0.0, 0.0, 0.0, 0.0, np.inf]),
    lambda m, o: m["diff_drive"].configuration([0.0, 0.0, 0.0, 0.0, np.nan]),
    lambda m, o: gm.RollingWheel("left_wheel", normal=[0.0, 0.0, np.array([0.1, 0.2])]),
] + [lambda m, o, T=T: gm.BoundaryValueProblem(o["sleigh"], np.zeros(5), np.zeros(5), T) for T in ("1", b"1", 1j)],
    ids=["axis-complex", "normal-complex", "rows-array", "normal-mixed", "start-complex", "start-huge",
         "configuration-ragged", "coordinates-inf", "coordinates-nan", "normal-ragged", "T-str", "T-bytes",
         "T-complex"])
def test_examples_the_campaign_found(models, ocps, make):
    """Inputs that reached numpy's or casadi's own errors (or were silently changed) before
    the lead's input checks, found by these properties run long (400 examples, not derandomized)."""
    with pytest.raises(gm.GeomechInputError) as excinfo:
        make(models, ocps)
    assert not FOREIGN.search(str(excinfo.value)), str(excinfo.value)
