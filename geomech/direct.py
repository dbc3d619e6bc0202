r"""A direct method (collocation + IPOPT) for optimal control on a distribution.

This module is deliberately independent of geomech's geometric integrators and shooting
methods: it transcribes the optimal control problem with a textbook collocation scheme and
hands the resulting NLP to IPOPT through :class:`casadi.Opti`. Its purpose is to cross-check
the shooting solutions (same problem, unrelated numerics).

Problem
-------
In adapted coordinates the state is ``(q, y)`` with ``q`` of size ``n`` and ``y`` of size
``k``, the control ``u`` has size ``m``, and

.. math::

    \dot q = f_q(q, y), \qquad \dot y = f_y(q, y, u), \qquad
    \min \int_0^T C(q, y, u)\,dt, \qquad
    (q, y)(0) = \text{start}, \quad (q, y)(T) = \text{goal}.

Write ``x = (q, y)`` (size ``n + k``) and ``F(x, u) = (f_q, f_y)``. The horizon is cut into
``N = intervals`` equal intervals of length ``h = T / N`` with nodes ``t_j = j h``,
``j = 0..N``; the decision variables are the node states ``x_j`` and node controls ``u_j``
(and, for Hermite-Simpson, midpoint controls ``u_{j+1/2}``). Write ``F_j = F(x_j, u_j)`` and
``C_j = C(x_j, u_j)``.

``scheme="trapezoidal"`` (order 2)::

    x_{j+1} - x_j - h/2 (F_j + F_{j+1}) = 0,                    j = 0..N-1
    J = sum_j h/2 (C_j + C_{j+1})                               (trapezoidal rule)

``scheme="hermite-simpson"`` (compressed form, order 4)::

    x_{j+1/2} = (x_j + x_{j+1})/2 + h/8 (F_j - F_{j+1})         (cubic Hermite midpoint)
    F_{j+1/2} = F(x_{j+1/2}, u_{j+1/2}),  C_{j+1/2} = C(x_{j+1/2}, u_{j+1/2})
    x_{j+1} - x_j - h/6 (F_j + 4 F_{j+1/2} + F_{j+1}) = 0,      j = 0..N-1
    J = sum_j h/6 (C_j + 4 C_{j+1/2} + C_{j+1})                 (Simpson's rule)

In both schemes ``x_0 = start`` and ``x_N = goal`` are imposed as equality constraints.

Shapes
------
With ``M = N + 1`` nodes, :class:`DirectSolution` holds ``t (M,)``, ``q (M, n)``,
``y (M, k)``, ``u (M, m)`` at the nodes and, for Hermite-Simpson only, ``u_mid (N, m)`` at the
interval midpoints ``t_j + h/2`` (``None`` for the trapezoidal scheme). Together with the node
values, ``u_mid`` determines every quantity in the Hermite-Simpson equations above, so the
collocation defects of a returned solution can be recomputed exactly.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import casadi as ca
import numpy as np

from .errors import GeomechInputError

__all__ = ["DirectSolution", "solve_direct", "solve_bvp_direct", "chart_problem", "SCHEMES", "DEFAULT_IPOPT_OPTIONS"]

SCHEMES = ("trapezoidal", "hermite-simpson")

#: IPOPT options used unless overridden by ``ipopt_options``. Besides silencing IPOPT:
#: ``tol`` is tightened from IPOPT's 1e-8 because this solver serves as a reference; and
#: MUMPS's own matrix scaling is switched off. At the rest-to-rest straight-line guesses
#: typical of nonholonomic problems the constraint Jacobian is rank deficient (the
#: linearisation at rest is not controllable); IPOPT then regularises the KKT matrix with a
#: small ``delta_c`` (~1e-9), which MUMPS factors with scaling off but, with its default
#: scaling, still reports as singular, so IPOPT ends in ``Restoration_Failed`` for some grid
#: sizes (observed on the Chaplygin sleigh, e.g. trapezoidal with 20 intervals).
DEFAULT_IPOPT_OPTIONS = MappingProxyType({"print_level": 0, "sb": "yes", "tol": 1e-10, "mumps_scaling": 0})


@dataclass(frozen=True, eq=False)
class DirectSolution:
    """Result of :func:`solve_direct` (arrays are read-only).

    Attributes
    ----------
    t : (M,) node times ``linspace(0, T, intervals + 1)``.
    q : (M, n) base coordinates at the nodes.
    y : (M, k) fibre (velocity) coordinates at the nodes.
    u : (M, m) controls at the nodes.
    cost : value of the discrete cost (the scheme's quadrature of the running cost).
    success : whether IPOPT reported success.
    message : IPOPT's return status, e.g. ``"Solve_Succeeded"``.
    iterations : number of IPOPT iterations.
    scheme : the transcription used.
    u_mid : (N, m) controls at the interval midpoints (Hermite-Simpson), else ``None``.
    multipliers : (N, n + k) IPOPT's multipliers of the collocation defects of each interval
        (Lagrangian ``J + nu^T defects``). For the trapezoidal scheme ``nu_0`` approximates the
        Pontryagin costates ``(p_q, p_y)(0)`` of the convention ``H = p^T f - C`` (the
        stationarity of node 0 in ``u`` reads ``C_u = nu_0^T f_u``), to ``O(h)``.
    """

    t: np.ndarray
    q: np.ndarray
    y: np.ndarray
    u: np.ndarray
    cost: float
    success: bool
    message: str
    iterations: int
    scheme: str = "hermite-simpson"
    u_mid: np.ndarray | None = None
    multipliers: np.ndarray | None = None


# ----------------------------------------------------------------------------- validation


def _column_size(fun, i, what, fname):
    """Size of input/output ``i`` of ``fun``, which must be a dense column vector."""
    if what == "input":
        rows, cols = fun.size1_in(i), fun.size2_in(i)
        name = fun.name_in(i)
    else:
        rows, cols = fun.size1_out(i), fun.size2_out(i)
        name = fun.name_out(i)
    if cols != 1:
        raise GeomechInputError(
            f"{fname}: {what} {i} ('{name}') has shape ({rows}, {cols}); it must be a column "
            f"vector, shape ({rows * cols}, 1). Build it from ca.SX.sym/ca.MX.sym(name, size)."
        )
    return rows


def _check_functions(dynamics, cost):
    if not isinstance(dynamics, ca.Function):
        raise GeomechInputError(
            f"dynamics must be a casadi.Function (q, y, u) -> (qdot, ydot), got "
            f"{type(dynamics).__name__}; wrap your expressions in ca.Function."
        )
    if not isinstance(cost, ca.Function):
        raise GeomechInputError(
            f"cost must be a casadi.Function (q, y, u) -> scalar, got {type(cost).__name__}; "
            f"wrap your expression in ca.Function."
        )
    if dynamics.n_in() != 3 or dynamics.n_out() != 2:
        raise GeomechInputError(
            f"dynamics must have 3 inputs (q, y, u) and 2 outputs (qdot, ydot), got "
            f"{dynamics.n_in()} inputs and {dynamics.n_out()} outputs."
        )
    n = _column_size(dynamics, 0, "input", "dynamics")
    k = _column_size(dynamics, 1, "input", "dynamics")
    m = _column_size(dynamics, 2, "input", "dynamics")
    if k < 1 or m < 1:
        raise GeomechInputError(f"dynamics: y and u must have at least one component each, got k = {k}, m = {m}.")
    nq = _column_size(dynamics, 0, "output", "dynamics")
    ny = _column_size(dynamics, 1, "output", "dynamics")
    if (nq, ny) != (n, k):
        raise GeomechInputError(
            f"dynamics: outputs (qdot, ydot) have sizes ({nq}, {ny}) but inputs (q, y) have "
            f"sizes ({n}, {k}); qdot must match q and ydot must match y."
        )
    if cost.n_in() != 3 or cost.n_out() != 1:
        raise GeomechInputError(
            f"cost must have 3 inputs (q, y, u) and 1 output, got {cost.n_in()} inputs and {cost.n_out()} outputs."
        )
    sizes = tuple(cost.numel_in(i) for i in range(3))
    if sizes != (n, k, m) or any(cost.size2_in(i) != 1 for i in range(3)):
        shapes = [(cost.size1_in(i), cost.size2_in(i)) for i in range(3)]
        raise GeomechInputError(
            f"cost: inputs (q, y, u) have shapes {shapes}; they must be the column vectors "
            f"({n}, 1), ({k}, 1), ({m}, 1) of the dynamics."
        )
    if cost.size1_out(0) != 1 or cost.size2_out(0) != 1:
        raise GeomechInputError(f"cost must return a scalar, got shape ({cost.size1_out(0)}, {cost.size2_out(0)}).")
    return n, k, m


def _check_state(value, name, n, k):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise GeomechInputError(
            f"{name} must be an array of {n + k} numbers (q then y); could not convert: {exc}"
        ) from None
    if arr.shape != (n + k,):
        raise GeomechInputError(
            f"{name} must have shape ({n + k},) = (n + k,) with q ({n}) then y ({k}), got shape {arr.shape}."
        )
    if not np.all(np.isfinite(arr)):
        raise GeomechInputError(f"{name} must be finite, got {arr}; replace NaN/inf entries.")
    return arr


def _check_scalars(T, intervals, scheme, ipopt_options):
    if isinstance(T, bool) or not isinstance(T, numbers.Real) or not math.isfinite(T) or T <= 0:
        raise GeomechInputError(f"T must be a finite positive number (the horizon), got {T!r}.")
    if isinstance(intervals, bool) or not isinstance(intervals, numbers.Integral) or intervals < 1:
        raise GeomechInputError(
            f"intervals must be an integer >= 1 (number of collocation intervals), got {intervals!r}."
        )
    if scheme not in SCHEMES:
        raise GeomechInputError(f"scheme must be one of {SCHEMES}, got {scheme!r}.")
    if ipopt_options is not None and not isinstance(ipopt_options, Mapping):
        raise GeomechInputError(
            f"ipopt_options must be a dict of IPOPT options (e.g. {{'max_iter': 500}}) or None, "
            f"got {type(ipopt_options).__name__}."
        )


def _guess_values(guess, times, n, k, m):
    """Evaluate the initial guess at ``times``: arrays (n, len), (k, len), (m, len)."""
    Q = np.empty((n, len(times)))
    Y = np.empty((k, len(times)))
    U = np.empty((m, len(times)))
    for j, tj in enumerate(times):
        out = guess(float(tj))
        try:
            qj, yj, uj = out
        except (TypeError, ValueError):
            raise GeomechInputError(
                f"guess(t) must return a tuple (q, y, u), got {type(out).__name__} at t = {tj}."
            ) from None
        for target, val, size, label in ((Q, qj, n, "q"), (Y, yj, k, "y"), (U, uj, m, "u")):
            arr = np.asarray(val, dtype=float).reshape(-1)
            if arr.size != size:
                raise GeomechInputError(
                    f"guess(t) returned {label} of size {arr.size} at t = {tj}; it must have size {size}."
                )
            if not np.all(np.isfinite(arr)):
                raise GeomechInputError(f"guess(t) returned non-finite {label} at t = {tj}: {arr}.")
            target[:, j] = arr
    return Q, Y, U


# ----------------------------------------------------------------------------- solver


def _readonly(a):
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


def solve_direct(
    dynamics: ca.Function,
    cost: ca.Function,
    start,
    goal,
    T: float,
    intervals: int = 100,
    scheme: str = "hermite-simpson",
    guess: Callable[[float], tuple] | None = None,
    ipopt_options: Mapping | None = None,
) -> DirectSolution:
    """Solve the fixed-endpoint optimal control problem by direct collocation and IPOPT.

    Parameters
    ----------
    dynamics : casadi.Function ``(q (n,), y (k,), u (m,)) -> (qdot (n,), ydot (k,))``.
        ``n``, ``k``, ``m`` are read from its input sizes.
    cost : casadi.Function ``(q, y, u) -> scalar``, the running cost ``C``.
    start, goal : arrays of shape ``(n + k,)``: ``(q, y)`` at ``t = 0`` and ``t = T``.
    T : horizon, > 0.
    intervals : number ``N`` of collocation intervals (``M = N + 1`` nodes).
    scheme : ``"hermite-simpson"`` (default) or ``"trapezoidal"``; the discrete equations are
        in the module docstring.
    guess : optional callable ``t -> (q, y, u)`` for IPOPT's starting point, evaluated at the
        nodes (and the midpoints for Hermite-Simpson). Default: ``(q, y)`` interpolated linearly
        from ``start`` to ``goal`` and ``u = 0``. For nonholonomic systems that straight line
        can be a stationary point of the constraint violation (e.g. a sideways move of the
        Chaplygin sleigh, where IPOPT then reports ``Infeasible_Problem_Detected``); pass a
        guess that already turns and moves.
    ipopt_options : extra IPOPT options (e.g. ``{"max_iter": 200}``), overriding
        :data:`DEFAULT_IPOPT_OPTIONS` (``print_level 0``, ``sb yes``, ``tol 1e-10``,
        ``mumps_scaling 0``). casadi's ``print_time`` is always off.

    Returns
    -------
    DirectSolution
        Node arrays ``t (M,)``, ``q (M, n)``, ``y (M, k)``, ``u (M, m)``, the discrete
        ``cost``, and IPOPT's ``success``, ``message`` (return status) and ``iterations``.
        A solver failure is reported with ``success=False`` (the arrays are IPOPT's last
        iterate), not raised.

    Raises
    ------
    ValueError (:class:`geomech.errors.GeomechInputError`)
        For bad input: ``T <= 0``, ``intervals < 1``, mismatched sizes, non-finite
        ``start``/``goal``, an unknown ``scheme``, a malformed ``guess``, IPOPT options that
        IPOPT rejects.
    """
    n, k, m = _check_functions(dynamics, cost)
    _check_scalars(T, intervals, scheme, ipopt_options)
    x0 = _check_state(start, "start", n, k)
    xT = _check_state(goal, "goal", n, k)
    if guess is not None and not callable(guess):
        raise GeomechInputError(f"guess must be a callable t -> (q, y, u) or None, got {type(guess).__name__}.")

    T = float(T)
    N = int(intervals)
    M = N + 1
    h = T / N
    t = np.linspace(0.0, T, M)
    hermite = scheme == "hermite-simpson"

    opti = ca.Opti()
    Q = opti.variable(n, M)
    Y = opti.variable(k, M)
    U = opti.variable(m, M)
    X = ca.vertcat(Q, Y)

    Fq, Fy = dynamics.map(M)(Q, Y, U)
    F = ca.vertcat(Fq, Fy)
    C = cost.map(M)(Q, Y, U)  # (1, M)

    X0, X1 = X[:, :-1], X[:, 1:]
    F0, F1 = F[:, :-1], F[:, 1:]
    C0, C1 = C[:, :-1], C[:, 1:]
    if hermite:
        Um = opti.variable(m, N)
        Xm = 0.5 * (X0 + X1) + (h / 8.0) * (F0 - F1)
        Qm, Ym = Xm[:n, :], Xm[n:, :]
        Fqm, Fym = dynamics.map(N)(Qm, Ym, Um)
        Fm = ca.vertcat(Fqm, Fym)
        Cm = cost.map(N)(Qm, Ym, Um)
        defects = ca.vec(X1 - X0 - (h / 6.0) * (F0 + 4.0 * Fm + F1)) == 0
        opti.subject_to(defects)
        J = (h / 6.0) * ca.sum2(C0 + 4.0 * Cm + C1)
    else:
        Um = None
        defects = ca.vec(X1 - X0 - (h / 2.0) * (F0 + F1)) == 0
        opti.subject_to(defects)
        J = (h / 2.0) * ca.sum2(C0 + C1)
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(X[:, -1] == xT)
    opti.minimize(J)

    # Initial guess.
    if guess is None:
        s = t / T
        Xg = x0[:, None] * (1.0 - s) + xT[:, None] * s
        opti.set_initial(Q, Xg[:n, :])
        opti.set_initial(Y, Xg[n:, :])
        opti.set_initial(U, np.zeros((m, M)))
        if hermite:
            opti.set_initial(Um, np.zeros((m, N)))
    else:
        Qg, Yg, Ug = _guess_values(guess, t, n, k, m)
        opti.set_initial(Q, Qg)
        opti.set_initial(Y, Yg)
        opti.set_initial(U, Ug)
        if hermite:
            _, _, Umg = _guess_values(guess, t[:-1] + 0.5 * h, n, k, m)
            opti.set_initial(Um, Umg)

    solver_opts = dict(DEFAULT_IPOPT_OPTIONS)
    if ipopt_options:
        solver_opts.update(dict(ipopt_options))
    opti.solver("ipopt", {"print_time": False}, solver_opts)

    try:
        value = opti.solve_limited().value
    except RuntimeError as exc:
        try:
            stats = opti.stats()
        except RuntimeError:
            stats = None
        if stats is None or "return_status" not in stats:
            # IPOPT never ran: the only input that can break its set-up is ipopt_options.
            detail = str(exc).strip().splitlines()[-1]
            raise GeomechInputError(
                f"ipopt_options: IPOPT could not be set up ({detail}); pass only valid IPOPT "
                f"options with values of the right type."
            ) from None
        # IPOPT ran but stopped on an error (e.g. an evaluation error): report its last iterate.
        value = opti.debug.value
    stats = opti.stats()
    success = bool(stats.get("success", False))
    message = str(stats.get("return_status", "unknown failure"))
    iterations = int(stats.get("iter_count", -1))

    def mat(expr, rows, cols):
        # ca.vec is column-major, so reshape with order="F" is unambiguous for any shape.
        return np.reshape(np.asarray(value(ca.vec(expr)), dtype=float), (rows, cols), order="F")

    try:
        duals = np.reshape(np.asarray(value(opti.dual(defects)), dtype=float), (n + k, N), order="F").T
    except RuntimeError:
        duals = np.full((N, n + k), np.nan)
    return DirectSolution(
        multipliers=_readonly(duals),
        t=_readonly(t),
        q=_readonly(mat(Q, n, M).T),
        y=_readonly(mat(Y, k, M).T),
        u=_readonly(mat(U, m, M).T),
        cost=float(value(J)),
        success=success,
        message=message,
        iterations=iterations,
        scheme=scheme,
        u_mid=_readonly(mat(Um, m, N).T) if hermite else None,
    )


# ----------------------------------------------------------------------------- on a manifold


def chart_problem(ocp, center):
    """The optimal control problem of ``ocp`` in the retraction chart ``q = center (+) w``.

    On a Lie group (``nq != nv``) collocation needs coordinates: this local parametrisation
    writes the configuration as ``w`` in ``R^nv`` (the group's exponential coordinates around
    ``center`` ``(nq,)``), valid while the motion stays inside the chart (for SE(2), headings
    within ``(-pi, pi)`` of ``center``'s, for SO(3) rotations by less than ``pi``)::

        wdot = Jr(center, w)^-1 rho(q) y,   ydot = F(q, y) + B(q) u,   q = center (+) w

    Returns ``(dynamics, cost, to_chart, from_chart)``: casadi Functions
    ``(w, y, u) -> (wdot, ydot)`` and ``(w, y, u) -> C`` for :func:`solve_direct`, and numeric
    maps ``q (nq,) -> w (nv,)`` (``difference(center, q)``) and ``w -> q``. On ``R^n`` the chart at
    ``center = 0`` is the coordinates themselves. On a configuration manifold ``N = {g = 0}`` the
    chart is ``N``'s (:mod:`geomech.manifold`): ``q = psi_center(w)``, ``w`` ``(n,)``,
    ``wdot = E_I^T Jr(W)^-1 rho(q) y`` and ``w = E_I^T difference(center, q)``.
    """
    space = ocp.system.space
    center = space.check(center, "center")
    if ocp.system.h:
        chart = ocp.system.chart
        c = ca.DM(ocp.system.project_configuration(center))
        w, y, u = ca.SX.sym("w", ocp.n), ca.SX.sym("y", ocp.k), ca.SX.sym("u", ocp.m)
        q = chart.psi_fn(c, w)
        qdot, ydot = ocp.dynamics_fn(q, y, u)
        wdot = ca.substitute(chart.to_chart, ca.vertcat(chart.c, chart.u), ca.vertcat(c, w)) @ qdot
        dynamics = ca.Function("chart_dynamics", [w, y, u], [wdot, ydot], ["q", "y", "u"], ["qdot", "ydot"])
        cost = ca.Function("chart_cost", [w, y, u], [ocp.cost_fn(q, y, u)], ["q", "y", "u"], ["C"])
        return (
            dynamics,
            cost,
            lambda qv: chart.coordinates(c, space.check(qv)),
            lambda wv: np.array(chart.psi_fn(c, np.asarray(wv, float))).ravel(),
        )
    w, y, u = ca.SX.sym("w", ocp.nv), ca.SX.sym("y", ocp.k), ca.SX.sym("u", ocp.m)
    q = space.integrate_expr(ca.DM(center), w)
    qdot, ydot = ocp.dynamics_fn(q, y, u)
    wdot = space.jr_inverse_expr(ca.DM(center), w) @ qdot
    dynamics = ca.Function("chart_dynamics", [w, y, u], [wdot, ydot], ["q", "y", "u"], ["qdot", "ydot"])
    cost = ca.Function("chart_cost", [w, y, u], [ocp.cost_fn(q, y, u)], ["q", "y", "u"], ["C"])
    return (
        dynamics,
        cost,
        lambda qv: space.difference(center, space.check(qv)),
        lambda wv: space.integrate(center, np.asarray(wv, float)),
    )


def solve_bvp_direct(
    bvp, intervals: int = 80, scheme: str = "hermite-simpson", guess=None, ipopt_options=None
) -> DirectSolution:
    """:func:`solve_direct` of a :class:`~geomech.shooting.BoundaryValueProblem` on any
    configuration space, in the chart of :func:`chart_problem` centred at the start
    configuration; the solution's ``q`` is mapped back to Pinocchio's ``(M, nq)`` and ``guess``
    is ``t -> (w, y, u)`` in chart coordinates."""
    ocp = bvp.ocp
    nq = ocp.nq
    center = bvp.start[:nq]
    dynamics, cost, to_chart, from_chart = chart_problem(ocp, center)
    start = np.concatenate([to_chart(bvp.start[:nq]), bvp.start[nq:]])
    goal = np.concatenate([to_chart(bvp.goal[:nq]), bvp.goal[nq:]])
    sol = solve_direct(dynamics, cost, start, goal, bvp.T, intervals, scheme, guess, ipopt_options)
    q = np.array([from_chart(w) for w in sol.q])
    return DirectSolution(
        t=sol.t,
        q=_readonly(q),
        y=sol.y,
        u=sol.u,
        cost=sol.cost,
        success=sol.success,
        message=sol.message,
        iterations=sol.iterations,
        scheme=sol.scheme,
        u_mid=sol.u_mid,
        multipliers=sol.multipliers,
    )


#: amplitude of the sinusoidal bumps that break the symmetry of a straight-line guess
GUESS_BUMP = 0.5


def initial_costates(bvp, intervals: int = 40, ipopt_options=None):
    """Initial costates ``(mu, p_y)(0)`` ``(N,)`` for shooting, from a coarse direct solve:
    ``(p0, solution)``, or ``(None, last solution)`` if no guess led IPOPT to a solution.

    Trapezoidal collocation (``intervals`` intervals) in the exponential chart at the start
    (:func:`solve_bvp_direct`); its multiplier of the first interval's defect, ``nu_0``, is the
    costate at ``t = 0`` with geomech's sign (``H = p^T f - C``) and scale (the same integrand),
    to ``O(T / intervals)``. IPOPT starts from the straight line in the chart and, where that is a
    stationary point of the constraint violation (a sideways move of a nonholonomic system: a
    maneuver between mirror-image optima), from the straight line bent by
    ``GUESS_BUMP sin(pi t / T)`` along each column of the basis of ``D`` at the start, in both
    directions, in turn: a deterministic break of the symmetry, so that shooting then converges to
    one of the optima without random perturbations.
    """
    ocp = bvp.ocp
    nq, k = ocp.nq, ocp.k
    system = ocp.system
    _, _, to_chart, _ = chart_problem(ocp, bvp.start[:nq])
    w0, wT = to_chart(bvp.start[:nq]), to_chart(bvp.goal[:nq])
    y0, yT = bvp.start[nq:], bvp.goal[nq:]
    rho = system.basis(bvp.start[:nq])
    Pi = system.coefficient_map(bvp.start[:nq])
    if system.h:  # chart coordinates of N at the start: u_dot = E_I^T v, v = dpsi(0) u_dot
        c = system.project_configuration(bvp.start[:nq])
        E_I = np.array(system.chart.split_fn(c)[0])
        Pi = Pi @ np.array(system.chart.tangent_fn(c, np.zeros(system.n)))
        rho = E_I.T @ rho
    T = bvp.T

    def bent(direction):
        def guess(t):
            s = t / T
            w = (1 - s) * w0 + s * wT + GUESS_BUMP * np.sin(np.pi * s) * direction
            wdot = (wT - w0) / T + GUESS_BUMP * np.pi / T * np.cos(np.pi * s) * direction
            y = (1 - s) * y0 + s * yT + Pi @ wdot
            return w, y, np.zeros(ocp.m)

        return guess

    directions = [None]
    for c in range(k):
        e = rho[:, c] / max(np.linalg.norm(rho[:, c]), 1e-300)
        directions += [e, -e]
    solution = None
    for direction in directions:
        guess = None if direction is None else bent(direction)
        solution = solve_bvp_direct(bvp, intervals, "trapezoidal", guess, ipopt_options)
        if solution.success and np.all(np.isfinite(solution.multipliers[0])):
            return np.array(solution.multipliers[0]), solution
    return None, solution
