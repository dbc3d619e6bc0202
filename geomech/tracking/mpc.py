"""Model-predictive tracking on the forced geometric integrator: one real-time iteration per step.

``gm.MPC(ocp, reference, horizon, h)`` tracks ``reference`` (:mod:`.reference`) with the forced
step of ``method`` as its model. At each call ``mpc.step(t, q, v)`` (``mpc(t, q, v)``, so that it is
a controller for :func:`geomech.simulate`):

1. the plan of the previous call (states ``X`` ``(N+1, nq+k)``, inputs ``U`` ``(N, m)`` over the
   horizon of ``N`` steps of ``h``) is shifted by one step, its new last state the step from the
   one before under the last input, and its first state set to the measurement
   ``x = (q, Pi(q) v)`` (the velocity read as its nearest motion in the model's ``D``, in the
   kinetic metric: a plant whose wheels are 3 % smaller moves slightly off it);
2. ``iterations`` Gauss-Newton SQP iterations (one: the real-time iteration of Diehl, Bock and
   Schloeder 2005) each linearise the horizon with the step's exact Jacobians and solve the QP of
   ``rti.c`` with HPIPM within ``qp_iterations`` interior-point iterations: the tracking cost
   ``1/2 e^T Q e + 1/2 (u - uref)^T R (u - uref)`` on the chart error ``e`` (:mod:`.stage`), the
   cost-to-go of the reference's time-varying LQR at the horizon's end (:mod:`.riccati`), the input
   bounds hard and the state bounds soft (an exact penalty: a measured state past a bound still
   has a feasible QP);
3. ``u`` is the plan's first input. If the QP does not finish within its budget, or the call took
   longer than ``time_budget`` seconds, the plan stays the shifted one and ``u`` is its first
   input, the previous plan's next control (``fallback="lqr"``: the LQR's input instead); the
   event is counted (:class:`ControllerStatistics`). ``u`` is always within the input bounds.

Past the reference's end the horizon holds its final state. Tangent coordinates that nothing
depends on (:func:`ignorable`: the angles of a cart's wheels, which no weight tracks and on which
no other coordinate's step, the cost or a bound depends) are left out of the QP, which is exact.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..checks import as_vector
from ..control import OptimalControlProblem
from ..errors import GeomechInputError
from . import compiled
from .reference import as_reference
from .riccati import LQR, grid_step
from .stage import _batch, linearize_along, measured_configuration, stage_functions

__all__ = ["MPC", "ControllerStatistics", "ignorable", "SOLVERS"]

#: the QP solvers of the MPC ("auto" picks the first that is available)
SOLVERS = ("auto", "hpipm")
#: an entry of a linearisation counts as zero below this, relative to the largest entry
IGNORABLE_TOLERANCE = 1e-10


@dataclass
class ControllerStatistics:
    """Per call of a controller: the time ``t``, the wall-clock and thread CPU seconds of the call,
    the QP's status (0 solved; :data:`geomech.tracking.compiled.QP_STATUS`), its iterations, and
    whether the call fell back (``fallback``) and why (``reason``: ``"budget"`` for the QP's
    iteration budget or a failure, ``"time"`` for the wall-time budget)."""

    t: list = field(default_factory=list)
    seconds: list = field(default_factory=list)
    cpu_seconds: list = field(default_factory=list)
    status: list = field(default_factory=list)
    qp_iterations: list = field(default_factory=list)
    fallback: list = field(default_factory=list)
    reason: list = field(default_factory=list)

    def record(self, t, seconds, cpu, status, iterations, reason):
        self.t.append(float(t))
        self.seconds.append(seconds)
        self.cpu_seconds.append(cpu)
        self.status.append(int(status))
        self.qp_iterations.append(int(iterations))
        self.fallback.append(reason is not None)
        self.reason.append(reason)

    @property
    def calls(self) -> int:
        return len(self.t)

    @property
    def fallbacks(self) -> int:
        return int(sum(self.fallback))

    def summary(self) -> dict:
        """Median, 99th percentile and maximum of the wall and CPU seconds per call, the calls,
        the fallbacks by reason and the mean QP iterations."""
        out = {
            "calls": self.calls,
            "fallbacks": self.fallbacks,
            "missed_iteration_budget": self.reason.count("budget"),
            "missed_time_budget": self.reason.count("time"),
        }
        for name in ("seconds", "cpu_seconds"):
            x = np.asarray(getattr(self, name), float)
            out[name] = {
                "p50": float(np.median(x)) if x.size else float("nan"),
                "p99": float(np.percentile(x, 99)) if x.size else float("nan"),
                "max": float(x.max()) if x.size else float("nan"),
            }
        out["qp_iterations_mean"] = float(np.mean(self.qp_iterations)) if self.calls else float("nan")
        return out


def ignorable(functions, X, U, h, Q, tolerance=IGNORABLE_TOLERANCE, samples=4, seed=0) -> list:
    """The tangent coordinates ``j`` that can be left out of the tracking QP: at the states ``X``
    (and ``samples`` random perturbations of them) no other coordinate's linearised step depends
    on ``d_j`` (column ``j`` of ``A`` is ``e_j``), and neither do the weighted tracking error
    (``Q^1/2 E``) nor the bounded quantities (``G``). Then ``d_j`` changes only itself and the QP
    without it has the same solution. Returns the indices, in ``range(n + k)``."""
    rng = np.random.default_rng(seed)
    X = np.asarray(X, float)
    picks = [X]
    for _ in range(samples):
        Xp = X.copy()
        D = rng.normal(0.0, 0.1, (len(X), functions.nx))
        Xp = np.array(_batch(functions.retract, Xp, D)[0])
        picks.append(Xp)
    w, V = np.linalg.eigh(Q)
    root = V @ np.diag(np.sqrt(np.clip(w, 0.0, None))) @ V.T
    free = np.ones(functions.nx, bool)
    for Xs in picks:
        A, _, _ = linearize_along(functions, Xs, U, h)
        _, E, _, _ = _batch(functions.track, Xs, Xs)
        G = _batch(functions.bounds, Xs)[1] if functions.bounds.size1_out(0) else np.zeros((len(Xs), 0, functions.nx))
        off = A - np.eye(functions.nx)[None]
        scale = max(1.0, np.abs(A).max())
        free &= np.abs(off).max(axis=(0, 1)) <= tolerance * scale
        free &= np.abs(np.einsum("ef,kfj->kej", root, E)).max(axis=(0, 1)) <= tolerance * max(1.0, np.abs(root).max())
        if G.size:
            free &= np.abs(G).max(axis=(0, 1)) <= tolerance * max(1.0, np.abs(G).max())
    return [int(j) for j in np.flatnonzero(free)]


def _positive_int(value, name, what):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise GeomechInputError(f"{name} must be an integer >= 1 ({what}), got {value!r}")
    return int(value)


class MPC:
    """Receding-horizon tracking of ``reference`` by ``ocp``'s system (module docstring).

    Parameters
    ----------
    ocp : OptimalControlProblem
        Its system is the controller's model (its actuators, bounds); its input weights ``W`` the
        default ``R`` of unbounded inputs.
    reference
        A solution of ``gm.solve`` / ``gm.shoot``, a Trajectory (``gm.integrate``,
        ``gm.simulate``) or a motion primitive's solve, of the same system object.
    horizon : float
        Seconds; ``N = horizon / h`` steps (a whole number), at most the reference's duration.
    h : float
        The step of the model and of the calls (``mpc.step`` at ``t = i h``).
    method : the forced step's method (one kernel: a lifted map or a Runge-Kutta method).
    Q, R : weights of the tracking error ``(chart_qref(q), v - v_ref)`` (``n + nv``) and of the
        inputs (:mod:`geomech.tracking.weights`; defaults by Bryson's rule).
    solver : ``"auto"`` or ``"hpipm"`` (the compiled real-time iteration).
    iterations : SQP iterations per call (1: the real-time iteration).
    qp_iterations : the QP's interior-point iterations per SQP iteration (the budget).
    time_budget : None or seconds per call; a slower call falls back (counted).
    fallback : ``"plan"`` (the previous plan's next control) or ``"lqr"`` (the LQR's input).
    qp_tolerance : the QP's residual tolerances.

    Attributes: ``N``, ``h``, ``lqr`` (the :class:`~geomech.tracking.riccati.LQR` along the reference,
    whose cost-to-go ends the horizon), ``kept`` (the QP's tangent coordinates), ``statistics``
    (:class:`ControllerStatistics`), ``plan`` (``(X, U)`` after the last call), ``solver``.
    """

    def __init__(
        self,
        ocp,
        reference,
        horizon,
        h,
        method="midpoint",
        Q=None,
        R=None,
        solver="auto",
        *,
        iterations=1,
        qp_iterations=30,
        time_budget=None,
        fallback="plan",
        qp_tolerance=1e-6,
    ):
        if not isinstance(ocp, OptimalControlProblem):
            raise GeomechInputError(
                f"ocp must be an OptimalControlProblem (its system is the controller's model), got {type(ocp).__name__}"
            )
        system = ocp.system
        ref = as_reference(reference, system)
        h = grid_step(ref, h)
        try:
            horizon = float(horizon)
        except (TypeError, ValueError):
            raise GeomechInputError(f"horizon must be a number of seconds > 0, got {horizon!r}") from None
        if not (np.isfinite(horizon) and horizon > 0):
            raise GeomechInputError(f"horizon must be a finite number of seconds > 0, got {horizon!r}")
        N = int(round(horizon / h))
        if N < 1 or abs(N * h - horizon) > 1e-9 * max(1.0, horizon):
            raise GeomechInputError(
                f"horizon = {horizon:g} s is not a whole number of steps h = {h:g} s; give "
                f"horizon = N h (e.g. {max(1, N) * h:g})"
            )
        if horizon > ref.duration * (1 + 1e-9):
            raise GeomechInputError(
                f"the horizon ({horizon:g} s) is longer than the reference ({ref.source}, {ref.duration:g} s): "
                "shorten the horizon to at most the reference's duration"
            )
        self.iterations = _positive_int(iterations, "iterations", "SQP iterations per call")
        self.qp_iterations = _positive_int(qp_iterations, "qp_iterations", "the QP's iteration budget per call")
        if time_budget is not None:
            try:
                time_budget = float(time_budget)
            except (TypeError, ValueError):
                time_budget = float("nan")
            if not (time_budget > 0):
                raise GeomechInputError(f"time_budget must be None or a number of seconds > 0, got {time_budget!r}")
        if fallback not in ("plan", "lqr"):
            raise GeomechInputError(
                f"fallback must be 'plan' (the previous plan's next control) or 'lqr', got {fallback!r}"
            )
        if solver not in SOLVERS:
            raise GeomechInputError(f"solver must be one of {SOLVERS}, got {solver!r}")
        why = compiled.available()
        if why:
            raise GeomechInputError(
                f"the MPC's solver (HPIPM through geomech's compiled real-time iteration) is not available: {why}"
            )
        self.solver = "hpipm"
        self.ocp, self.system, self.reference, self.h, self.N = ocp, system, ref, h, N
        self.time_budget, self.fallback_mode = time_budget, fallback
        self.lqr = LQR(ref, Q, R, h, method, tail=max(N, int(round(ref.duration / h))) + N, ocp=ocp)
        self.Q, self.R = self.lqr.Q, self.lqr.R
        full = self.lqr.functions
        steps = self.lqr.reference_steps
        self.kept = [
            j
            for j in range(full.nx)
            if j not in ignorable(full, self.lqr.X[: steps + 1], self.lqr.U[:steps], h, self.Q)
        ]
        self.functions = stage_functions(system, method, self.kept)
        self.lower, self.upper = system.limits.control_lower, system.limits.control_upper
        self._iteration = compiled.CompiledIteration(
            self.functions, N, self.Q, self.R, self.lower, self.upper, qp_tol=qp_tolerance
        )
        nxq = system.nq + system.k
        # the reference on the grid, past its end by the horizon: windows are contiguous views
        self._Xref = np.ascontiguousarray(self.lqr.X)
        self._Uref = np.ascontiguousarray(self.lqr.U)
        keep = np.asarray(self.kept)
        self._P = np.ascontiguousarray(self.lqr.P[:, keep[:, None], keep[None, :]])
        self.X = np.zeros((N + 1, nxq))
        self.U = np.zeros((N, system.m))
        self.W = np.full((N, max(1, self.functions.nw)), np.nan)
        self._last = None
        self.statistics = ControllerStatistics()
        self.last_info = {}

    # -- the controller ----------------------------------------------------------------
    def _index(self, t) -> int:
        i = t / self.h
        j = int(round(i))
        if abs(i - j) > 1e-6 or j < 0:
            raise GeomechInputError(
                f"mpc.step is called at the grid times t = i h (h = {self.h:g} s, i >= 0); got t = {t!r}"
            )
        return min(j, len(self._Uref) - self.N)

    def _window(self, i):
        return self._Xref[i : i + self.N + 1], self._Uref[i : i + self.N], self._P[i + self.N]

    def _measured(self, q, v):
        s = self.system
        q = measured_configuration(s, q)
        v = np.ascontiguousarray(as_vector(v, s.nv, "v"))
        x = np.empty(s.nq + s.k)
        x[: s.nq] = q
        self._iteration.measure(np.ascontiguousarray(q), v, x)
        return x

    def reset(self):
        """Forget the plan: the next call starts from the reference."""
        self._last = None

    def step(self, t, q, v) -> np.ndarray:
        """The input ``u`` ``(m,)`` at time ``t`` for the measured ``q`` ``(nq,)``, ``v`` ``(nv,)``."""
        start, cpu = time.perf_counter(), time.thread_time()
        t = float(t)
        i = self._index(t)
        x = self._measured(q, v)
        Xref, Uref, P = self._window(i)
        shift = None if self._last is None else i - self._last
        if shift is None or shift < 0 or shift >= self.N:  # a new start: the reference's window
            self.X[:] = Xref
            self.U[:] = np.clip(Uref, self.lower, self.upper)
            self.W[:] = np.nan
            extend = False
        elif shift:
            self.X[:-shift] = self.X[shift:]
            self.U[:-shift] = self.U[shift:]
            self.U[-shift:] = self.U[-shift - 1]
            self.W[:-shift] = self.W[shift:]
            self.W[-shift:] = np.nan
            for j in range(1, shift):  # more than one step skipped: the states past the plan are held
                self.X[-shift + j] = self.X[-shift]
            extend = True
        else:
            extend = False
        self.X[0] = x
        fallback_u = self.U[0].copy()
        status, info, reason = 0, {}, None
        iterations = 0
        for it in range(self.iterations):
            status, info = self._iteration.iterate(
                self.X, self.U, self.W, Xref, Uref, P, self.h, extend and it == 0, self.qp_iterations
            )
            iterations += int(info["qp_iterations"])
            if status:
                reason = "budget"
                break
        self._last = i
        np.clip(self.U, self.lower, self.upper, out=self.U)
        u = self.U[0].copy()
        seconds = time.perf_counter() - start
        if reason is None and self.time_budget is not None and seconds > self.time_budget:
            reason = "time"
        if reason is not None:
            u = fallback_u if self.fallback_mode == "plan" else self.lqr.control(t, q, v)
        self.last_info = info
        self.statistics.record(t, time.perf_counter() - start, time.thread_time() - cpu, status, iterations, reason)
        return u

    __call__ = step

    @property
    def plan(self):
        """``(X (N+1, nq+k), U (N, m))``: the plan after the last call."""
        return self.X.copy(), self.U.copy()
