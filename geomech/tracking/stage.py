"""The stage functions of the tracking problem: the forced step of a discretization map with its
exact Jacobians, the tracking error in the chart, the bounded state quantities, the retraction.

A state is ``x = (q, y)`` (``nq + k`` numbers); a tangent vector at ``x`` is ``d = (w, dy)``
(``nx = n + k``): ``w`` the chart coordinates of ``q`` (``n = nv``, or ``nv - h`` on a
configuration manifold ``N = {g = 0}``), ``dy`` a change of ``y``. The retraction and its inverse::

    x (+) d = (psi_q(w), y + dy),        x1 (-) x0 = (chart_q0(q1), y1 - y0)

(``psi_q(w) = q (+) w`` on a Lie group, ``q + w`` on ``R^n``, the chart of ``N``
(:mod:`geomech.manifold`) with holonomic constraints). The forced step of the method
(:mod:`geomech.forced`) solves ``r(W; x, u, h) = 0`` for its unknowns ``W`` and sets
``x1 = out(W; x, u, h)``. Around a state ``x`` and input ``u`` of the plan, with ``xn`` the plan's
next state, the step in tangent coordinates is ``Phi(d, du) = out(W(d, du); x (+) d, u + du) (-) xn``
and by the implicit function theorem::

    dW/dp = -(dr/dW)^-1 dr/dp,    [A B] = dPhi/dp - dPhi/dW (dr/dW)^-1 dr/dp,    p = (d, du)

so the linearised step is ``d_k+1 = A d_k + B du_k + b`` with the defect ``b = Phi(0, 0)``. The
tracking error is written in the robot's own coordinates, ``e = (chart_qref(q), v - v_ref)``
(``n + nv`` numbers, ``v = rho(q) y``: configuration error in the chart, velocity error in
Pinocchio's joint velocities), so that a weight on it does not depend on the basis of ``D``;
``eps = x (-) x_ref`` (``nx``) is the error the Riccati cost-to-go is written in.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import integrators
from ..errors import GeomechInputError, GeomechWarning
from ..forced import forced_kernels
from ..integrators.base import NEWTON_FLOOR, NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure

__all__ = [
    "StageFunctions",
    "stage_functions",
    "bounded_quantities",
    "linearize_along",
    "newton_along",
    "measured_configuration",
]


def measured_configuration(system, q) -> np.ndarray:
    """A measured configuration ``q`` ``(nq,)`` checked and, with holonomic constraints, read on
    ``N = {g = 0}``: its projection (Gauss-Newton, minimum-norm steps). A sensor's reading is off
    ``N`` by its noise, so this is the measurement's meaning, not a user's mistake: no warning. The
    chart coordinates ``E_I^T difference(c, q)`` of a point off ``N`` would instead drop its
    dependent part and keep the rest, an error that is not the distance to any configuration."""
    q = system.space.check(np.asarray(q, float), "q")
    if not system.h:
        return q
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GeomechWarning)
        return system.manifold.project(q, tol=np.inf)[0]


@dataclass
class StageFunctions:
    """casadi Functions of one stage (see the module docstring; ``nxq = nq + k``, ``nw`` the
    step's unknowns, ``ne = n + nv`` the tracking error, ``ng`` the bounded quantities):

    - ``newton(W, x, u, h) -> (r (nw,), dr/dW (nw, nw))`` and ``guess(x, u, h) -> W``;
    - ``sens(W, x, u, h, xn) -> (Phi (nx,), dPhi/dW (nx, nw), dPhi/dp (nx, nx + m), dr/dp (nw, nx + m), x1 (nxq,))``;
    - ``track(x, xref) -> (e (ne,), de/dd (ne, nx), eps (nx,), deps/dd (nx, nx))``;
    - ``bounds(x) -> (g (ng,), dg/dd (ng, nx))`` with ``lower``, ``upper`` ``(ng,)`` and ``names``;
    - ``retract(x, d) -> x (+) d`` and ``local(x0, x1) -> x1 (-) x0``;
    - ``velocity(q, v) -> y = Pi(q) v`` (a measured velocity read in the basis of ``D``).
    """

    newton: ca.Function
    guess: ca.Function
    sens: ca.Function
    track: ca.Function
    bounds: ca.Function
    retract: ca.Function
    local: ca.Function
    velocity: ca.Function
    nq: int
    k: int
    n: int
    m: int
    nw: int
    nx: int
    ne: int
    lower: np.ndarray
    upper: np.ndarray
    names: list


def _chart_maps(system):
    """``(retract(c, w) -> q, local(c, q) -> w)`` as Python functions of SX symbols."""
    if system.h:
        chart = system.chart
        return chart.psi_fn, chart.coordinates_fn
    space = system.space
    if space.vector_space:
        return (lambda c, w: c + w), (lambda c, q: q - c)
    return space.integrate_expr, space.difference_expr


def bounded_quantities(system):
    """The state bounds of ``system`` as ``(g(q, y) (ng,) SX, lower (ng,), upper (ng,), names)``:
    the velocity bounds on ``v_j = (rho(q) y)_j``, then the position bounds on ``q_j``."""
    q, y = system.robot.q, system.y
    v = system.distribution.rho @ y
    rows, lower, upper, names = [], [], [], []
    for b in system.limits.of("velocity"):
        rows.append(v[b.index])
        lower.append(b.lower), upper.append(b.upper), names.append(b.describe())
    for b in system.limits.of("position"):
        rows.append(q[b.index])
        lower.append(b.lower), upper.append(b.upper), names.append(b.describe())
    g = ca.vertcat(*rows) if rows else ca.SX.zeros(0)
    return g, np.array(lower, float), np.array(upper, float), names


def stage_functions(system, method="midpoint", keep=None) -> StageFunctions:
    """The :class:`StageFunctions` of ``system`` with the forced step of ``method`` (a registered
    name or an Integrator with a forced form of one kernel: a lifted map or a Runge-Kutta
    method), cached on the system. ``keep``: the tangent coordinates the functions are written
    in (indices into ``(w, dy)``; None: all ``n + k``); the others are held at zero, and the
    outputs ``Phi``, ``eps`` are their rows (see :func:`geomech.tracking.mpc.ignorable`)."""
    cache = system.__dict__.setdefault("_tracking_cache", {})
    kernels = forced_kernels(system, method)
    nq, k, m, n = system.nq, system.k, system.m, system.n
    keep = tuple(range(n + k)) if keep is None else tuple(int(i) for i in keep)
    key = ("stage", integrators.get(method).cache_key(), keep)
    if key in cache:
        return cache[key]
    if len(kernels) != 1:
        raise GeomechInputError(
            f"method {getattr(method, 'name', method)!r} is a composition of {len(kernels)} steps; the tracking "
            "controllers linearise one step of one kernel: use a lifted map (midpoint, ...) or a Runge-Kutta method"
        )
    ((kernel, fraction),) = kernels
    nx, nw, nxq = len(keep), kernel.nw, nq + k
    select = np.eye(n + k)[:, list(keep)]
    retract_q, local_q = _chart_maps(system)
    rho = ca.Function("rho", [system.robot.q], [system.distribution.rho])

    x, xn, xref = ca.SX.sym("x", nxq), ca.SX.sym("xn", nxq), ca.SX.sym("xref", nxq)
    u, h, W = ca.SX.sym("u", m), ca.SX.sym("h"), ca.SX.sym("W", nw)
    d, du = ca.SX.sym("d", nx), ca.SX.sym("du", m)
    p = ca.vertcat(d, du)

    def retract(x, d):
        full = ca.mtimes(ca.DM(select), d)
        return ca.vertcat(retract_q(x[:nq], full[:n]), x[nq:] + full[n:])

    def local(x0, x1):
        return ca.vertcat(local_q(x0[:nq], x1[:nq]), x1[nq:] - x0[nq:])[list(keep)]

    def at_zero(expressions):
        return [ca.substitute(e, p, ca.DM.zeros(nx + m)) for e in expressions]

    xd = retract(x, d)
    hk = fraction * h
    r = kernel.newton(W, xd, u + du, hk)[0]
    x1 = kernel.output(W, xd, u + du, hk)
    Phi = local(xn, x1)
    sens = ca.Function(
        "sens",
        [W, x, u, h, xn],
        at_zero([Phi, ca.jacobian(Phi, W), ca.jacobian(Phi, p), ca.jacobian(r, p), x1]),
        ["W", "x", "u", "h", "xn"],
        ["Phi", "Phi_W", "Phi_p", "r_p", "x1"],
    )
    newton = ca.Function("newton", [W, x, u, h], list(kernel.newton(W, x, u, hk)), ["W", "x", "u", "h"], ["r", "r_W"])
    guess = ca.Function("guess", [x, u, h], [kernel.guess(x, u, hk)], ["x", "u", "h"], ["W"])

    q, y = xd[:nq], xd[nq:]
    e = ca.vertcat(local_q(xref[:nq], q), rho(q) @ y - rho(xref[:nq]) @ xref[nq:])
    eps = local(xref, xd)
    track = ca.Function(
        "track",
        [x, xref],
        at_zero([e, ca.jacobian(e, d), eps, ca.jacobian(eps, d)]),
        ["x", "xref"],
        ["e", "E", "eps", "Eps"],
    )
    vs = ca.SX.sym("v", system.nv)
    g, lower, upper, names = bounded_quantities(system)
    gx = ca.substitute(ca.substitute(g, system.robot.q, q), system.y, y)
    bounds = ca.Function("bounds", [x], at_zero([gx, ca.jacobian(gx, d)]), ["x"], ["g", "G"])
    out = StageFunctions(
        newton,
        guess,
        sens,
        track,
        bounds,
        ca.Function("retract", [x, d], [retract(x, d)], ["x", "d"], ["x1"]),
        ca.Function("local", [x, xn], [local(x, xn)], ["x0", "x1"], ["d"]),
        ca.Function("velocity", [system.robot.q, vs], [system.distribution.Pi @ vs], ["q", "v"], ["y"]),
        nq,
        k,
        n,
        m,
        nw,
        nx,
        n + system.nv,
        lower,
        upper,
        names,
    )
    cache[key] = out
    return out


def _batch(fn, *args):
    """``fn`` mapped over the rows of the 2-D ``args`` (scalars broadcast): its outputs as arrays
    ``(M, ...)`` (matrices ``(M, rows, cols)``)."""
    M = next(a.shape[0] for a in args if np.ndim(a) == 2)
    ins = [a.T if np.ndim(a) == 2 else a for a in args]
    outs = fn.map(M)(*ins)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    result = []
    for i, o in enumerate(outs):
        o = np.array(o)
        rows, cols = fn.size_out(i)
        result.append(o.T if cols == 1 else o.reshape(rows, M, cols).transpose(1, 0, 2))
    return result


def newton_along(functions, X, U, h, W=None, max_iter=NEWTON_MAX_ITER):
    """The forced steps' Newton unknowns ``(M, nw)`` from the states ``X[:-1]`` under ``U``
    ``(M, m)`` (the same rule as the compiled driver and :func:`geomech.forced.forced_step`)."""
    x = X[:-1]
    if functions.nw == 0:
        return np.zeros((len(x), 0))
    W = _batch(functions.guess, x, U, h)[0] if W is None else np.array(W, float)
    scale = np.maximum(1.0, np.abs(x).max(axis=1))
    previous = np.full(len(x), np.inf)
    active = np.ones(len(x), bool)
    for _ in range(max_iter + 1):
        r, J = _batch(functions.newton, W, x, U, h)
        rn = np.abs(r).max(axis=1) / scale
        if not np.all(np.isfinite(rn)):
            bad = int(np.flatnonzero(~np.isfinite(rn))[0])
            raise NewtonFailure(float(rn[bad]), 0)
        active &= ~((rn <= NEWTON_TOL) | ((rn <= NEWTON_FLOOR) & (rn > 0.5 * previous)))
        if not active.any():
            return W
        W[active] -= np.linalg.solve(J[active], r[active][..., None])[..., 0]
        previous = rn
    raise NewtonFailure(float(rn[active].max()), max_iter)


def linearize_along(functions, X, U, h):
    """``(A (M, nx, nx), B (M, nx, m), b (M, nx))``: the linearised steps ``d_k+1 = A d_k + B du_k + b``
    along the states ``X`` ``(M+1, nq+k)`` under the inputs ``U`` ``(M, m)``, ``b`` the defects
    ``step(X_k, U_k) (-) X_k+1``."""
    X, U = np.asarray(X, float), np.asarray(U, float)
    W = newton_along(functions, X, U, h)
    Phi, PW, Pp, rp, _ = _batch(functions.sens, W, X[:-1], U, h, X[1:])
    if functions.nw:
        _, J = _batch(functions.newton, W, X[:-1], U, h)
        Pp = Pp - PW @ np.linalg.solve(J, rp)
    nx = functions.nx
    return Pp[:, :, :nx], Pp[:, :, nx:], Phi
