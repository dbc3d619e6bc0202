"""Forced simulation: ``simulate(system, q0, v0, T, h, method, u) -> SimulatedTrajectory``.

The loop of the forced integrator of :mod:`geomech.forced`: Hamel's equations
``qdot = rho(q) y``, ``ydot = F(q, y) + B(q) u`` with the inputs given (an array over the steps,
or a controller called once per step), no costates. The trajectory is a
:class:`~geomech.trajectory.Trajectory` of the states ``z = (q, y)`` with the same diagnostics
(``phi_d``, energy) and the work of the inputs.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import arguments, compiled, integrators
from .arguments import check_newton_options, check_progress, time_grid
from .checks import as_vector
from .compiled.forced import forced_newton_failure
from .errors import GeomechInputError, GeomechWarning, SolverError
from .forced import forced_kernels, forced_step
from .integrators.base import NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure
from .system import NonholonomicSystem
from .trajectory import Trajectory

__all__ = ["simulate", "SimulatedTrajectory"]


class _States:
    """What :class:`~geomech.trajectory.Trajectory` asks of its problem, for states ``z = (q, y)``
    without costates: the system and the split of ``z``."""

    def __init__(self, system):
        self.system = system
        self.nq, self.k, self.nv, self.m = system.nq, system.k, system.nv, system.m

    def split(self, z):
        z = np.asarray(z)
        empty = z[..., :0]
        return z[..., : self.nq], z[..., self.nq : self.nq + self.k], empty, empty


@dataclass
class SimulatedTrajectory(Trajectory):
    """A forced motion: times ``t`` ``(M+1,)``, states ``z = (q, y)`` ``(M+1, nq + k)``, the inputs
    held over each step ``u`` ``(M, m)``. ``ocp`` is the system's state layout (``.system``,
    ``.split``); ``p_q`` and ``p_y`` are empty.

    Energy and work: :meth:`energy` is ``E_k = 1/2 y_k^T G_D y_k + V(q_k)``; :meth:`work` the
    work of the inputs up to ``t_k``, ``W_k = sum_{j<k} h_j P(q_j+1/2, y_j+1/2, u_j)`` (the midpoint
    rule of the power ``P = y^T G_D B u``, ``q_j+1/2 = q_j (+) w_j/2``, ``w_j = difference(q_j,
    q_j+1)``); :meth:`energy_error` is the balance ``E_k - E_0 - W_k``, which vanishes for the
    exact motion (docs/math.md, "Forced simulation", says to which order it vanishes here).
    """

    u: np.ndarray | None = None

    def controls(self) -> np.ndarray:
        """``(M, m)`` the inputs, one per step."""
        return self.u

    def energy(self) -> np.ndarray:
        if "energy" not in self._cache:
            fn = self.ocp.system._energy_fn
            self._cache["energy"] = np.array(fn.map(self.z.shape[0])(self.q.T, self.y.T)).ravel()
        return self._cache["energy"]

    def work(self) -> np.ndarray:
        """``(M+1,)`` work of the inputs from ``t_0`` to ``t_k`` (see the class docstring)."""
        if "work" not in self._cache:
            system = self.ocp.system
            if self.steps == 0:
                self._cache["work"] = np.zeros(1)
            else:
                qm = _midpoints(system, self.q)
                ym = 0.5 * (self.y[:-1] + self.y[1:])
                P = np.array(system._power_fn.map(self.steps)(qm.T, ym.T, self.u.T)).ravel()
                self._cache["work"] = np.concatenate([[0.0], np.cumsum(np.diff(self.t) * P)])
        return self._cache["work"]

    def energy_error(self) -> np.ndarray:
        """``(M+1,)`` the energy balance ``E_k - E_0 - W_k``."""
        E = self.energy()
        return E - E[0] - self.work()

    def cost(self, weights=None) -> float:
        """``sum_k h_k 1/2 u_k^T W u_k`` (``W`` ``(m,)`` or ``(m, m)``, default ``I``): the default
        cost of the held inputs, exact for them."""
        W = np.eye(self.u.shape[1]) if weights is None else np.asarray(weights, float)
        W = np.diag(W) if W.ndim == 1 else W
        return float(0.5 * np.sum(np.diff(self.t) * np.einsum("ki,ij,kj->k", self.u, W, self.u)))

    def velocities(self) -> np.ndarray:
        """``(M+1, nv)`` Pinocchio velocities ``v_k = rho(q_k) y_k``."""
        return np.array(_velocity_fn(self.ocp.system).map(self.z.shape[0])(self.q.T, self.y.T)).T

    def bound_violations(self):
        """``(violations, worst)`` of the system's limits along the trajectory (nodes and inputs):
        see :meth:`geomech.limits.Limits.violations`."""
        return self.ocp.system.limits.violations(self.q, self.velocities(), self.u)

    def metrics(self) -> dict:
        out = super().metrics()
        out["max_bound_violation"] = self.bound_violations()[1]
        return out


def _velocity_fn(system) -> ca.Function:
    """``v(q, y) = rho(q) y`` ``(nv,)`` (cached on the system)."""
    cache = system.__dict__.setdefault("_forced_cache", {})
    if "velocity" not in cache:
        cache["velocity"] = ca.Function("v", [system.robot.q, system.y], [system.distribution.rho @ system.y])
    return cache["velocity"]


def _velocity_evaluator(system):
    """``(q, y) -> v = rho(q) y`` ``(nv,)`` through casadi's buffer interface (about 0.6 us a
    call on the parking car, where a Function call costs 70 us): a controller's ``v`` at every
    step."""
    q, y, v = np.zeros(system.nq), np.zeros(system.k), np.zeros(system.nv)
    buffer, evaluate = _velocity_fn(system).buffer()
    buffer.set_arg(0, memoryview(q))
    buffer.set_arg(1, memoryview(y))
    buffer.set_res(0, memoryview(v))

    def velocity(qi, yi):
        q[:], y[:] = qi, yi
        evaluate()
        return v.copy()

    velocity.buffer = buffer  # kept alive with the closure
    return velocity


def _midpoints(system, Q):
    """``q_j (+) difference(q_j, q_j+1) / 2`` ``(M, nq)`` of the rows of ``Q`` ``(M+1, nq)``."""
    if system.space.vector_space:
        return 0.5 * (Q[:-1] + Q[1:])
    cache = system.__dict__.setdefault("_forced_cache", {})
    if "midpoint" not in cache:
        space = system.space
        a, b = ca.SX.sym("a", system.nq), ca.SX.sym("b", system.nq)
        cache["midpoint"] = ca.Function("q_mid", [a, b], [space.integrate_expr(a, space.difference_expr(a, b) / 2)])
    return np.array(cache["midpoint"].map(Q.shape[0] - 1)(Q[:-1].T, Q[1:].T)).T


def _inputs(system, u, steps):
    """``(M, m)`` array or a callable, checked."""
    m = system.m
    if u is None:
        return np.zeros((steps, m))
    if callable(u):
        return u
    try:
        arr = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise GeomechInputError(
            f"u must be an array of inputs ({steps} steps x {m}), an (m,) = ({m},) constant, "
            f"a callable (t, q, v) -> u or None, got {u!r}"
        ) from None
    if arr.ndim == 1 and arr.size == m:
        arr = np.tile(arr, (steps, 1))
    elif arr.ndim == 1 and m == 1 and arr.size == steps:
        arr = arr[:, None]
    if arr.shape != (steps, m):
        raise GeomechInputError(
            f"u must have shape (steps, m) = ({steps}, {m}) (one input per step of the grid), "
            f"or ({m},) for a constant input; got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise GeomechInputError(f"u has non-finite entries (first at step {int(np.argwhere(~np.isfinite(arr))[0, 0])})")
    return arr


def simulate(
    system,
    q0,
    v0=None,
    T=1.0,
    h=0.01,
    method="midpoint",
    u=None,
    *,
    tol=NEWTON_TOL,
    max_iter=NEWTON_MAX_ITER,
    progress=None,
    backend="auto",
) -> SimulatedTrajectory:
    """Simulate ``system`` under the inputs ``u`` from ``(q0, v0)`` over ``[0, T]`` with step ``h``.

    ``q0``: ``(nq,)`` or ``nv`` coordinates with angles (:meth:`NonholonomicSystem.configuration`).
    ``v0``: ``(nv,)`` Pinocchio velocity in ``D`` (projected onto ``D`` within the tolerance of
    :meth:`~NonholonomicSystem.adapted_velocity`); None: at rest.
    ``method``: a registered integrator name (``geomech.integrators.available()``) or Integrator;
    its forced form (:mod:`geomech.forced`). ``u``: None (no inputs), an ``(M, m)`` array (``u_k``
    held over step ``k`` of ``time_grid(T, h)``), an ``(m,)`` constant, or a controller
    ``u(t, q, v) -> (m,)`` called at the start of each step with the state there and held over the
    step (sample and hold). Inputs beyond the system's control limits are applied as given (never
    clipped) and named in a :class:`~geomech.errors.GeomechWarning`.

    ``backend`` (:mod:`geomech.arguments`): ``"auto"`` (default) runs the compiled forced step of
    :mod:`geomech.compiled.forced` from a cached library at once, and on a cold cache starts on
    this Python loop and switches to the library when a background compile, started only if the
    run is long enough to repay it, is ready; ``"compiled"`` compiles first
    (:class:`~geomech.compiled.CompilerUnavailable` without a C compiler, naming
    ``backend='python'``); ``"python"`` is the reference loop. An input array runs in one call of
    the library; a controller is called from Python before each step, each step one call. The
    compiled and Python runs agree to round-off (the tests: 1e-12); a step the library does not
    converge is redone by the reference, and a step that does not converge there raises
    :class:`~geomech.errors.NewtonConvergenceError` naming the step, its time and the residual.
    """
    if not isinstance(system, NonholonomicSystem):
        raise GeomechInputError(f"system must be a NonholonomicSystem, got {type(system).__name__}")
    backend = arguments.backend(backend, "simulate")
    kernels = forced_kernels(system, method)
    t = time_grid(T, h, system.nq + system.k)
    tol, max_iter = check_newton_options(tol, max_iter)
    check_progress(progress)
    q = system.configuration(q0)
    y = np.zeros(system.k) if v0 is None else system.adapted_velocity(q, as_vector(v0, system.nv, "v0"))
    system.check_state(q, y)
    steps = t.size - 1
    inputs = _inputs(system, u, steps)
    controller = callable(inputs)
    U = np.empty((steps, system.m)) if controller else np.ascontiguousarray(inputs, dtype=float)
    x0 = np.concatenate([q, y])
    name = integrators.get(method).name
    label = f"simulate ({name})"

    velocity = _velocity_evaluator(system)

    def sample(i, X):
        """``U[i] = u(t_i, q_i, v_i)``, ``v_i = rho(q_i) y_i`` (the controller's input, held; the
        basis is checked along the whole run afterwards)."""
        qi, yi = X[i, : system.nq], X[i, system.nq :]
        U[i] = as_vector(
            inputs(float(t[i]), qi.copy(), velocity(qi, yi)), system.m, f"u(t, q, v) at step {i} (t = {t[i]:.6g})"
        )

    start = time.perf_counter()
    if backend == "python":
        X, iterations = _python_loop(
            system, kernels, t, x0, U, sample if controller else None, tol, max_iter, progress, label
        )
    else:
        X, iterations = compiled.simulate_compiled(
            system,
            method,
            t,
            x0,
            U,
            sample if controller else None,
            tol=tol,
            max_iter=max_iter,
            progress=progress,
            backend=backend,
            label=label,
        )
    seconds = time.perf_counter() - start
    bad, worst = system.limits.violations(u=U)
    if worst > 0:
        warnings.warn(
            f"simulate: the inputs exceed the system's limits (applied as given): "
            f"{bad[0][0].describe()} is exceeded by {worst:.3g}",
            GeomechWarning,
            stacklevel=2,
        )
    return SimulatedTrajectory(_States(system), t, X, str(name), iterations, seconds, suspect_steps=None, u=U)


def _python_loop(system, kernels, t, x0, U, sample, tol, max_iter, progress, label):
    """The reference loop: ``(X (M+1, nq + k), iterations (M,))`` over the grid ``t`` from
    ``x0``, the inputs ``U`` ``(M, m)`` (filled step by step by ``sample(i, X)`` for a
    controller), one :func:`~geomech.forced.forced_step` per step, then the basis check along
    the run."""
    steps = t.size - 1
    X = np.empty((steps + 1, x0.size))
    X[0] = x0
    iterations = np.zeros(steps, dtype=int)
    report = max(1, steps // 100)
    for i in range(steps):
        hi = t[i + 1] - t[i]
        if sample is not None:
            sample(i, X)
        try:
            X[i + 1], iterations[i] = forced_step(kernels, X[i], U[i], hi, tol, max_iter)
        except NewtonFailure as failure:
            raise forced_newton_failure(label, i, float(t[i]), hi, failure) from None
        if not np.all(np.isfinite(X[i + 1])):
            raise SolverError(f"{label}: non-finite state at step {i + 1} (t = {t[i + 1]:.6g}); try a smaller h")
        if progress is not None and ((i + 1) % report == 0 or i + 1 == steps):
            progress(i + 1, steps)
    system.distribution.check_along(X[:, : system.nq], t)
    return X, iterations
