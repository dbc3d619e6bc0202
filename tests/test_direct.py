"""Tests of geomech.direct: collocation + IPOPT on the Chaplygin sleigh.

Sleigh with m = J = 1, a = 0 (paper's convention), adapted coordinates
q = (x, y, th), y = (z1, z2):  xdot = cos(th) z2, ydot = sin(th) z2, thdot = z1,
z1dot = u2, z2dot = u1;  cost 1/2 (u1^2 + u2^2).

Along th = 0 (forward) or x = y = 0 (rotate in place) the problem is a double integrator,
whose rest-to-rest minimum-energy optimum over a distance d in time T is known in closed
form: cost 6 d^2 / T^3, u(t) = 6 d / T^2 (1 - 2 t / T), position d (3 s^2 - 2 s^3), s = t/T.
"""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from geomech.direct import DirectSolution, solve_direct

_q = ca.SX.sym("q", 3)
_y = ca.SX.sym("y", 2)
_u = ca.SX.sym("u", 2)
DYN = ca.Function(
    "sleigh",
    [_q, _y, _u],
    [ca.vertcat(ca.cos(_q[2]) * _y[1], ca.sin(_q[2]) * _y[1], _y[0]), ca.vertcat(_u[1], _u[0])],
    ["q", "y", "u"],
    ["qdot", "ydot"],
)
COST = ca.Function("energy", [_q, _y, _u], [0.5 * ca.sumsqr(_u)], ["q", "y", "u"], ["C"])

REST = np.zeros(5)
FORWARD = dict(goal=np.array([2.0, 0.0, 0.0, 0.0, 0.0]), T=2.0)  # d = 2
ROTATE = dict(goal=np.array([0.0, 0.0, math.pi / 2, 0.0, 0.0]), T=1.0)  # d = pi/2
PARK = dict(goal=np.array([0.0, 1.0, 0.0, 0.0, 0.0]), T=4.0)  # sideways: genuinely nonlinear

SCHEMES = ("trapezoidal", "hermite-simpson")


def park_guess(t):
    """A guess that turns and moves (the straight line is a critical point for a sideways move)."""
    T = PARK["T"]
    s = t / T
    return (
        [0.0, s, math.sin(math.pi * s)],
        [math.pi / T * math.cos(math.pi * s), math.sin(math.pi * s)],
        [0.0, 0.0],
    )


def solve(case, intervals, scheme, **kw):
    sol = solve_direct(DYN, COST, REST, case["goal"], case["T"], intervals, scheme, **kw)
    assert sol.success, sol.message
    return sol


def rhs(X, U):
    """Sleigh vector field at rows of X (states) and U (controls), numpy in and out."""
    out = DYN.map(X.shape[0])(X[:, :3].T, X[:, 3:].T, U.T)
    return np.vstack([o.full() for o in out]).T


def defects(sol):
    """The collocation defects of the returned arrays, recomputed from the module docstring."""
    X = np.hstack([sol.q, sol.y])
    h = sol.t[1] - sol.t[0]
    F = rhs(X, sol.u)
    if sol.scheme == "trapezoidal":
        return X[1:] - X[:-1] - h / 2 * (F[:-1] + F[1:])
    Xm = (X[:-1] + X[1:]) / 2 + h / 8 * (F[:-1] - F[1:])
    Fm = rhs(Xm, sol.u_mid)
    return X[1:] - X[:-1] - h / 6 * (F[:-1] + 4 * Fm + F[1:])


def fitted_order(intervals, errors):
    slope, _ = np.polyfit(np.log(intervals), np.log(errors), 1)
    return -slope


# ----------------------------------------------------------------------------- exact optima


@pytest.mark.parametrize("scheme", SCHEMES)
def test_forward_cost_and_trapezoidal_order(scheme):
    """Forward rest-to-rest over d = 2, T = 2: exact cost 6 d^2 / T^3 = 3."""
    Ns = [10, 20, 40]
    errs = [solve(FORWARD, N, scheme).cost - 3.0 for N in Ns]
    if scheme == "hermite-simpson":
        # The optimum is a cubic in t with a linear control: Hermite-Simpson reproduces it
        # exactly, so only round-off is left.
        assert max(abs(e) for e in errs) < 1e-9, errs
    else:
        # The trapezoidal rule is not exact for it: error ~0.115, 0.029, 0.0074 (order 2).
        assert all(e > 0 for e in errs), errs  # the discrete optimum over-estimates here
        assert abs(errs[-1]) < 1e-2, errs
        p = fitted_order(Ns, errs)
        assert 1.8 < p < 2.2, (p, errs)


def test_forward_arrays_match_exact_solution():
    sol = solve(FORWARD, 16, "hermite-simpson")
    d, T = 2.0, FORWARD["T"]
    s = sol.t / T
    np.testing.assert_allclose(sol.u[:, 0], 6 * d / T**2 * (1 - 2 * s), atol=1e-8)
    np.testing.assert_allclose(sol.u[:, 1], 0.0, atol=1e-8)
    sm = (sol.t[:-1] + 0.5 * (sol.t[1] - sol.t[0])) / T
    np.testing.assert_allclose(sol.u_mid[:, 0], 6 * d / T**2 * (1 - 2 * sm), atol=1e-8)
    np.testing.assert_allclose(sol.q[:, 0], d * (3 * s**2 - 2 * s**3), atol=1e-8)
    np.testing.assert_allclose(sol.q[:, 1:], 0.0, atol=1e-8)
    np.testing.assert_allclose(sol.y[:, 1], 6 * d / T * s * (1 - s), atol=1e-8)
    np.testing.assert_allclose(sol.y[:, 0], 0.0, atol=1e-8)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_rotate_in_place_cost(scheme):
    """Rotation by pi/2 in T = 1: exact cost 6 (pi/2)^2 = 14.8044..."""
    exact = 6 * (math.pi / 2) ** 2
    sol = solve(ROTATE, 40, scheme)
    if scheme == "hermite-simpson":
        assert sol.cost == pytest.approx(exact, abs=1e-9)
    else:
        # trapezoidal error 6 (pi/2)^2 * O(1/N^2): 0.036 at N = 40
        assert 0 < sol.cost - exact < 0.05
    s = sol.t / ROTATE["T"]
    np.testing.assert_allclose(sol.q[:, 2], math.pi / 2 * (3 * s**2 - 2 * s**3), atol=2e-3)
    np.testing.assert_allclose(sol.q[:, :2], 0.0, atol=1e-8)
    np.testing.assert_allclose(sol.u[:, 0], 0.0, atol=1e-8)


# ----------------------------------------------------------------------------- convergence order


@pytest.fixture(scope="module")
def park_reference():
    """Parallel park (0,0,0) -> (0,1,0), T = 4, on a fine Hermite-Simpson grid."""
    return solve(PARK, 320, "hermite-simpson", guess=park_guess).cost


@pytest.mark.parametrize("scheme, order", [("trapezoidal", 2.0), ("hermite-simpson", 4.0)])
def test_parallel_park_order(scheme, order, park_reference):
    """Cost error against a fine-grid reference shrinks like h^order.

    Measured: trapezoidal errors 0.82, 0.196, 0.049 (fitted order 2.03);
    Hermite-Simpson 3.3e-4, 2.6e-5, 1.7e-6 (fitted order 3.8).
    """
    Ns = [10, 20, 40]
    errs = [abs(solve(PARK, N, scheme, guess=park_guess).cost - park_reference) for N in Ns]
    p = fitted_order(Ns, errs)
    assert order - 0.4 < p < order + 0.5, (p, errs)
    # both schemes converge to the same local optimum (cost ~4.3612)
    assert errs[-1] < (0.06 if scheme == "trapezoidal" else 3e-6), errs


# ----------------------------------------------------------------------------- feasibility


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("case", [FORWARD, ROTATE, PARK], ids=["forward", "rotate", "park"])
def test_boundary_conditions_and_defects(scheme, case):
    N = 24
    guess = park_guess if case is PARK else None
    sol = solve(case, N, scheme, guess=guess)
    M = N + 1
    assert isinstance(sol, DirectSolution)
    assert sol.t.shape == (M,) and sol.q.shape == (M, 3) and sol.y.shape == (M, 2)
    assert sol.u.shape == (M, 2)
    assert (sol.u_mid is None) == (scheme == "trapezoidal")
    if sol.u_mid is not None:
        assert sol.u_mid.shape == (N, 2)
    np.testing.assert_allclose(sol.t, np.linspace(0, case["T"], M), rtol=0, atol=1e-15)
    X = np.hstack([sol.q, sol.y])
    np.testing.assert_allclose(X[0], REST, rtol=0, atol=1e-8)
    np.testing.assert_allclose(X[-1], case["goal"], rtol=0, atol=1e-8)
    assert np.abs(defects(sol)).max() < 1e-9
    assert sol.iterations >= 1 and sol.message == "Solve_Succeeded"


def test_park_arrays_solve_the_continuous_dynamics():
    """Integrate the ODE with the returned controls: it follows the returned nodes to O(h^4)."""
    N = 40
    sol = solve(PARK, N, "hermite-simpson", guess=park_guess)
    h = sol.t[1] - sol.t[0]

    def control(t):  # the scheme's control: quadratic through u_j, u_{j+1/2}, u_{j+1}
        j = min(int(t / h), N - 1)
        s = t / h - j
        u0, um, u1 = sol.u[j], sol.u_mid[j], sol.u[j + 1]
        return u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)

    def f(t, x):
        return rhs(x[None, :], control(t)[None, :])[0]

    ode = solve_ivp(f, (0, PARK["T"]), REST, t_eval=sol.t, rtol=1e-11, atol=1e-12, max_step=h)
    assert ode.success
    X = np.hstack([sol.q, sol.y])
    err = np.abs(ode.y.T - X).max()
    assert err < 1e-4, err  # measured ~1e-5 at N = 40
    assert np.abs(ode.y[:, -1] - PARK["goal"]).max() < 1e-4


def test_solver_failure_is_reported_not_raised():
    sol = solve_direct(
        DYN,
        COST,
        REST,
        PARK["goal"],
        PARK["T"],
        20,
        guess=park_guess,
        ipopt_options={"max_iter": 1},
    )
    assert sol.success is False
    assert sol.message == "Maximum_Iterations_Exceeded"
    assert sol.iterations == 1
    assert sol.q.shape == (21, 3) and np.isfinite(sol.cost)


def test_evaluation_failure_is_reported_not_raised():
    """log(u1) at the default guess u = 0 is -inf: IPOPT stops at once, we report it."""
    bad_cost = ca.Function("c", [_q, _y, _u], [ca.log(_u[0])])
    sol = solve_direct(DYN, bad_cost, REST, FORWARD["goal"], FORWARD["T"], 10)
    assert sol.success is False
    assert sol.message == "Invalid_Number_Detected"


def test_guess_is_used():
    """Starting at the exact solution, IPOPT needs (almost) no iterations."""
    d, T = 2.0, FORWARD["T"]

    def exact(t):
        s = t / T
        q = [d * (3 * s**2 - 2 * s**3), 0, 0]
        return q, [0, 6 * d / T * s * (1 - s)], [6 * d / T**2 * (1 - 2 * s), 0]

    cold = solve(FORWARD, 10, "hermite-simpson")
    warm = solve(FORWARD, 10, "hermite-simpson", guess=exact)
    assert warm.iterations <= 1 < cold.iterations
    assert warm.cost == pytest.approx(3.0, abs=1e-9)


def test_solution_arrays_are_read_only():
    sol = solve(ROTATE, 5, "trapezoidal")
    with pytest.raises(ValueError):
        sol.q[0, 0] = 1.0
    with pytest.raises(AttributeError):
        sol.cost = 0.0


# ----------------------------------------------------------------------------- bad input


def _call(**overrides):
    args = dict(
        dynamics=DYN,
        cost=COST,
        start=REST,
        goal=FORWARD["goal"],
        T=2.0,
        intervals=10,
        scheme="trapezoidal",
    )
    args.update(overrides)
    return solve_direct(**args)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(T=0.0), "T must be"),
        (dict(T=-1.0), "T must be"),
        (dict(T=float("nan")), "T must be"),
        (dict(T=float("inf")), "T must be"),
        (dict(intervals=0), "intervals"),
        (dict(intervals=2.5), "intervals"),
        (dict(intervals=True), "intervals"),
        (dict(scheme="euler"), "scheme must be one of"),
        (dict(start=np.zeros(4)), r"start must have shape \(5,\)"),
        (dict(start=np.zeros((5, 1))), r"start must have shape \(5,\)"),
        (dict(goal=[2.0, 0, 0, 0, np.nan]), "goal must be finite"),
        (dict(goal=[2.0, 0, np.inf, 0, 0]), "goal must be finite"),
        (dict(start="abc"), "start"),
        (dict(dynamics=lambda q, y, u: (q, y)), "dynamics must be a casadi.Function"),
        (dict(cost=DYN), "cost must have 3 inputs"),
        (dict(cost=ca.Function("c", [_q, _y, ca.SX.sym("u", 3)], [0])), "cost: inputs"),
        (dict(cost=ca.Function("c", [_q, _y, _u], [_u])), "cost must return a scalar"),
        (dict(dynamics=ca.Function("f", [_q, _y, _u], [_q, _u[0]])), "ydot must match y"),
        (dict(dynamics=ca.Function("f", [_q.T, _y, _u], [_q, _y])), "column"),
        (dict(ipopt_options=[("max_iter", 3)]), "ipopt_options"),
        (dict(ipopt_options={"no_such_option": 1}), "ipopt_options.*no_such_option"),
        (dict(ipopt_options={"max_iter": "many"}), "ipopt_options"),
        (dict(guess=42), "guess must be a callable"),
        (dict(guess=lambda t: ([0, 0], [0, 0], [0, 0])), "q of size 2"),
        (dict(guess=lambda t: ([0, 0, 0], [0, 0])), r"guess\(t\) must return a tuple"),
    ],
)
def test_bad_input_raises_value_error(overrides, match):
    with pytest.raises(ValueError, match=match):
        _call(**overrides)
