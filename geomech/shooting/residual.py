r"""The residual map of single and multiple shooting, and the trajectory of a solution.

Single shooting: with ``z_0 = (start, pi_0)``, ``pi_0 = (mu, p_y)(0)`` ``(N,)``, ``N = nv + k``,
and ``z_{i+1} = Phi_{h_i}(z_i)`` one step of the chosen integrator on the grid ``t_0 = 0, ...,
t_M = T`` of :func:`geomech.arguments.time_grid`::

    r(pi_0) = (difference(q_goal, q_M), y_M - y_goal) = 0      ((N,) boundary residual)

(on a configuration manifold ``N = {g = 0}``, ``N = n + k`` and ``difference`` are the chart's: the
coordinates ``E_I^T difference(q_goal, q_M)`` of ``q_M`` in the chart of ``N`` at the goal, and
``qbar (+) d`` below is ``psi_qbar(d)``)

On ``R^n`` ``difference(q_goal, q_M) = q_M - q_goal``: every coordinate of the goal is compared as
given (a revolute heading ``pi`` and ``-pi`` are different problems); on a Lie group it is the
group's logarithm: a continuous joint or a planar root needs no angle wrapping (a goal heading
``2 pi`` is the start heading). For the velocity entries of free joints the transversality
condition ``mu(T) = 0`` replaces the goal.

Multiple shooting (``segments = S > 1``) cuts the grid at step indices ``b_0 = 0 < b_1 < ... <
b_S = M`` (as equal as possible) and adds the states at ``t_{b_s}``, ``s = 1..S-1``, as unknowns,
in local coordinates ``x_s = (d_s, y_s, mu_s, p_y,s)`` ``(2N,)`` around a reference configuration
``qbar_s`` (the start-to-goal interpolation, :mod:`.states`); ``Phi^s`` is the flow over segment
``s`` and ``[z' - z]`` the local difference::

    x = (pi_0, x_1, ..., x_{S-1})                       (N + 2N (S - 1),)
    r(x) = ([Phi^0(start, pi_0) - z_1], ..., [Phi^{S-2}(z_{S-2}) - z_{S-1}],
            boundary residual of Phi^{S-1}(z_{S-1}))    (N + 2N (S - 1),)

The Jacobian is exact for the discrete flow: the product of the step Jacobians
``dz_{i+1}/dz_i`` (:func:`geomech.integrators.step_jacobian`: automatic differentiation and, for
implicit steps, the implicit function theorem), through the recentring of each step and the
derivatives of ``difference`` and ``(+)`` (automatic differentiation), never finite differences.
Where its library is loaded (``backend``, see :func:`geomech.shooting.shoot`) the flow of a
segment and its Jacobian are one call of generated C (:func:`geomech.compiled.flow_compiled`),
the segments on parallel threads (:mod:`.threads`); the solution's trajectory is then the run
evaluated at the solution. A step whose Newton solve fails, or a non-finite state or Jacobian,
raises :class:`~geomech.shooting.solver.EvaluationFailure`: the solver rejects that trial point.
"""

from __future__ import annotations

import time

import numpy as np

from .. import compiled, integrators
from ..arguments import time_grid
from ..distribution import DEGENERACY_CONDITION
from ..errors import ConstraintError, GeomechInputError, ModelTooLargeError, NewtonConvergenceError, SolverError
from ..integrate import integrate
from ..integrators.base import NewtonFailure
from ..trajectory import Trajectory
from .solver import EvaluationFailure, inf_norm
from .states import SegmentStates, configuration_maps
from .threads import POOL_SIZE, THREADED_SEGMENT_SECONDS, pool

__all__ = ["FLOW_NEWTON", "KEPT_RUNS", "Shooting", "assemble"]

#: the Newton variant of the compiled flow's steps (geomech.compiled.flow_compiled): exact Newton,
#: not the chord. Shooting's iterates reach large costates, where the chord's O(h) contraction is
#: slow and it hands steps to the Python reference: measured on the offset sleigh (a = 0.1, from
#: rest to (1, 0.5, 0.3) in T = 2, h = 0.1), 36 % of the steps, and the solve took 106 ms against
#: 5.0 ms with Newton; on the test maneuvers at h = 0.05 the two are within 20 % of each other
#: (park: 12.4 ms chord, 13.9 ms Newton). Large models too: TIAGo's base at h = 0.2 handed 124 of
#: its 180 steps to the Python reference with the chord (1.5 s), none with Newton (0.98 s; 0.18 s
#: since Newton reuses the previous step's factored Jacobian, geomech.compiled.FLOW_REUSE, and
#: the Jacobians' columns are coloured)
FLOW_NEWTON = "newton"
#: compiled runs of the last evaluations kept by Shooting (the solution's trajectory is taken from them)
KEPT_RUNS = 16


class Shooting:
    """The residual map ``x -> (r, J)`` of single/multiple shooting for one problem and grid."""

    def __init__(self, bvp, integrator, h, segments, tol, max_iter, backend="auto"):
        self.bvp, self.ocp, self.integrator, self.h = bvp, bvp.ocp, integrator, h
        self.tol, self.max_iter = tol, max_iter
        self.backend = backend
        self.compiled = compiled.applies(bvp.ocp, integrator)
        self._runs = {}
        self._segment_seconds = None
        self.N = N = bvp.ocp.N
        t = time_grid(bvp.T, h)
        steps = t.size - 1
        if segments > steps:
            raise GeomechInputError(
                f"segments = {segments} exceeds the {steps} steps of the grid "
                f"(T = {bvp.T:g}, h = {h:g}); use at most {steps} segments or a smaller h"
            )
        bounds = np.rint(np.linspace(0, steps, segments + 1)).astype(int)
        # segment s runs on time_grid(T_s, h) from t[b_s], the grid integrate() gives it (the
        # steps of t[b_s:b_s+1] up to round-off), so the checked trajectory is the shot one
        self.starts, self.durations, self.steps, self.grids = [], [], [], []
        for a, b in zip(bounds[:-1], bounds[1:]):
            duration = float(t[b] - t[a])
            self.starts.append(float(t[a]))
            self.durations.append(duration)
            self.grids.append(time_grid(duration, h))
            self.steps.append(np.diff(self.grids[-1]))
        self.S = segments
        self.size = N + 2 * N * (segments - 1)
        self.states = SegmentStates(bvp.ocp)
        nq, space = self.ocp.nq, configuration_maps(self.ocp.system)
        # reference configurations and velocities of the segment states: start to goal
        self.references = []
        for s in range(self.S):
            lam = self.starts[s] / bvp.T
            q = space.integrate(bvp.start[:nq], lam * space.difference(bvp.start[:nq], bvp.goal[:nq]))
            self.references.append(np.concatenate([q, (1 - lam) * bvp.start[nq:] + lam * bvp.goal[nq:]]))

    def initial_states(self, x):
        """The segment initial states ``(S, nz)`` of the unknowns ``x``."""
        N, nq = self.N, self.ocp.nq
        W = np.empty((self.S, self.ocp.nz))
        W[0, : nq + self.ocp.k], W[0, nq + self.ocp.k :] = self.bvp.start, x[:N]
        for s in range(1, self.S):
            local = x[N + 2 * N * (s - 1) : N + 2 * N * s]
            W[s] = self.states.state(self.references[s][:nq], local)
        return W

    def unknowns(self, p0, W=None):
        """``x`` from ``p0`` and (for multiple shooting) the segment states ``W[1:]`` ``(S-1, nz)``
        (default: the reference states with costates ``p0``)."""
        parts = [np.asarray(p0, float)]
        nq = self.ocp.nq
        for s in range(1, self.S):
            if W is None:
                parts.append(np.concatenate([np.zeros(self.ocp.n), self.references[s][nq:], p0]))
            else:
                parts.append(self.states.local(self.references[s][:nq], W[s]))
        return np.concatenate(parts)

    def _flow(self, s, z):
        """End state ``(nz,)`` of segment ``s`` from ``z`` and its Jacobian ``(nz, nz)``: the
        product of the step Jacobians, by the compiled flow (:func:`geomech.compiled.flow_compiled`)
        where it is loaded, else step by step in Python. Raises EvaluationFailure naming the step
        that failed."""
        method = self.integrator
        if self.backend != "python" and self.compiled:
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    run = compiled.flow_compiled(
                        self.ocp,
                        z,
                        self.steps[s],
                        method,
                        tol=self.tol,
                        max_iter=self.max_iter,
                        block=self.backend == "compiled",
                        check=False,
                        newton=FLOW_NEWTON,
                    )
            except compiled.CompilerUnavailable as error:
                raise compiled.CompilerUnavailable(
                    f"shoot(backend='compiled') compiles the flow and its Jacobian, and could not: {error}; use "
                    "backend='python' (or 'auto', which falls back to it with a warning)"
                ) from None
            except NewtonConvergenceError as error:
                raise EvaluationFailure(f"segment {s}: {error}") from None
            except ModelTooLargeError:  # not a rejected trial point: no other point fits either
                raise
            except (SolverError, GeomechInputError) as error:
                raise EvaluationFailure(f"the flow of segment {s} failed ({error})") from None
            if run is not None:
                Z, its, Jac, ratio = run
                if not np.all(np.isfinite(Jac)):
                    raise EvaluationFailure(f"non-finite Jacobian of the flow of segment {s}")
                return Z[-1].copy(), Jac, (Z, its, ratio)
        clock = time.perf_counter()
        try:
            return self._python_flow(s, z)
        finally:
            if self.backend == "auto" and self.compiled:
                compiled.note_python_flow(self.ocp, method, time.perf_counter() - clock, FLOW_NEWTON)

    def _python_flow(self, s, z):
        """:meth:`_flow` by the Python step Jacobians: ``(z_end, Jac, None)``."""
        method = self.integrator
        Jac = np.eye(z.size)
        t = self.starts[s]
        for hi in self.steps[s]:
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    z, D = integrators.step_jacobian(method, self.ocp, z, hi, self.tol, self.max_iter)
                    Jac = D @ Jac
            except NewtonFailure as failure:
                raise EvaluationFailure(
                    f"Newton of the implicit step at t = {t:.6g} did not converge (residual {failure.residual:.2e})"
                ) from None
            except (np.linalg.LinAlgError, RuntimeError) as error:
                raise EvaluationFailure(f"the step at t = {t:.6g} failed ({error})") from None
            if not (np.all(np.isfinite(z)) and np.all(np.isfinite(Jac))):
                raise EvaluationFailure(f"non-finite state or Jacobian at t = {t + hi:.6g}")
            t += hi
        return z, Jac, None

    def _flows(self, W):
        """``[_flow(s, W[s]) for s]``; the segments on parallel threads where the compiled flow
        is loaded (ctypes releases the GIL), there are several, and a segment's flow took at
        least :data:`THREADED_SEGMENT_SECONDS` in the last evaluation, all compiled (the first
        runs serially, to measure; the Python step Jacobians hold the GIL, and handing out tiny
        segments costs more than it saves)."""
        if self.S == 1 or self.backend == "python" or not self.compiled:
            return [self._flow(s, W[s]) for s in range(self.S)]
        start = time.perf_counter()
        if self._segment_seconds is None or self._segment_seconds < THREADED_SEGMENT_SECONDS:
            flows = [self._flow(s, W[s]) for s in range(self.S)]
            compiled_flows = all(run is not None for _, _, run in flows)
            self._segment_seconds = (time.perf_counter() - start) / self.S if compiled_flows else None
        else:
            futures = [pool().submit(self._flow, s, W[s]) for s in range(self.S)]
            flows = [f.result() for f in futures]
            # wall time of the parallel calls, per segment, times the threads that shared them
            self._segment_seconds = (time.perf_counter() - start) * min(self.S, POOL_SIZE) / self.S
        return flows

    def run_of(self, x):
        """The compiled runs ``[(Z, its, ratio), ...]`` per segment of an evaluated ``x``, or None
        (not among the last :data:`KEPT_RUNS` evaluations, or a segment ran in Python)."""
        return self._runs.get(np.asarray(x, float).tobytes())

    def boundary(self, z):
        """``(difference(q_goal, q), y - y_goal)`` ``(N,)`` of a state ``z`` and its Jacobian in
        ``z`` ``(N, nz)``; for the velocity entries of free joints, ``mu`` (transversality)."""
        nq, k, nv = self.ocp.nq, self.ocp.k, self.ocp.n
        d, _, d_q = configuration_maps(self.ocp.system).difference_derivatives(self.bvp.goal[:nq], z[:nq])
        J = np.zeros((self.N, self.ocp.nz))
        J[:nv, :nq] = d_q
        J[nv:, nq : nq + k] = np.eye(k)
        free = self.bvp.free_velocities
        if self.ocp.system.h:  # the chart coordinates at the goal: its independent velocities
            E_I = np.array(self.ocp.system.chart.split_fn(self.bvp.goal[:nq])[0])
            free = free[np.argmax(E_I, axis=0)]
        if free.any():
            mu = z[nq + k : nq + k + nv]
            d = np.where(free, mu, d)
            J[:nv][free] = 0.0
            J[np.flatnonzero(free), nq + k + np.flatnonzero(free)] = 1.0
        return np.concatenate([d, z[nq : nq + k] - self.bvp.goal[nq:]]), J

    def __call__(self, x):
        """Residual ``(size,)`` and Jacobian ``(size, size)`` at ``x``; raises EvaluationFailure."""
        N, S, nq = self.N, self.S, self.ocp.nq
        W = self.initial_states(x)
        r = np.empty(self.size)
        Jr = np.zeros((self.size, self.size))
        flows = self._flows(W)
        runs = [run for _, _, run in flows]
        key = np.asarray(x, float).tobytes()
        self._runs.pop(key, None)
        if all(run is not None for run in runs):
            self._runs[key] = runs
            while len(self._runs) > KEPT_RUNS:
                self._runs.pop(next(iter(self._runs)))
        for s in range(S):
            z1, M, _ = flows[s]
            row = 2 * N * s
            col = 0 if s == 0 else N + 2 * N * (s - 1)
            # derivative of the segment's initial state in its unknowns
            E = (
                M[:, nq + self.ocp.k :]
                if s == 0
                else M @ self.states.state_derivative(self.references[s][:nq], x[col : col + 2 * N])
            )
            if s < S - 1:
                nxt = N + 2 * N * s
                gap, d_next, d_end = self.states.local_difference(W[s + 1], z1)
                r[row : row + 2 * N] = gap
                Jr[row : row + 2 * N, col : col + E.shape[1]] = d_end @ E
                Jr[row : row + 2 * N, nxt : nxt + 2 * N] = d_next @ self.states.state_derivative(
                    self.references[s + 1][:nq], x[nxt : nxt + 2 * N]
                )
            else:
                r[row:], B = self.boundary(z1)
                Jr[row:, col : col + E.shape[1]] = B @ E
        return r, Jr


def assemble(problem, W, newton_tol, newton_max_iter, runs=None):
    """The whole trajectory from the segment states ``W`` ``(S, 2N)``, joined at the segment
    ends; with its residual (inf-norm of continuity gaps and boundary) and boundary residual
    ``(N,)``. Each segment is the compiled run the solver evaluated at the solution (``runs``,
    :meth:`Shooting.run_of`), else integrated anew by the reference loop on the grid the
    residual used: either way the very steps whose Jacobians the solver used, so the checked
    trajectory is the shot one. ``(None, reason, None)`` if a segment cannot be integrated or
    its basis degenerates."""
    ocp = problem.ocp
    ts, zs, its, seconds = [], [], [], 0.0
    gap = 0.0
    for s in range(problem.S):
        try:
            if runs is not None:
                start = time.perf_counter()
                Z, iterations, ratio = runs[s]
                grid = problem.grids[s]
                if not np.all(ratio > 1.0 / DEGENERACY_CONDITION):  # the exact check, as integrate's
                    ocp.system.distribution.check_along(Z[:, : ocp.nq], grid + problem.starts[s])
                seg = Trajectory(ocp, grid, Z, problem.integrator.name, iterations, time.perf_counter() - start)
            else:
                seg = integrate(
                    ocp,
                    W[s],
                    problem.durations[s],
                    problem.h,
                    problem.integrator,
                    tol=newton_tol,
                    max_iter=newton_max_iter,
                    backend="python",
                )
        except ModelTooLargeError:
            raise
        except (NewtonConvergenceError, SolverError, GeomechInputError, ConstraintError) as error:
            return None, f"the flow fails on segment {s}: {error}", None
        if s + 1 < problem.S:
            gap = max(gap, inf_norm(problem.states.local_difference(W[s + 1], seg.z[-1])[0]))
        first = 0 if s == 0 else 1  # a segment's first node is the previous segment's last
        ts.append(seg.t[first:] + problem.starts[s])
        zs.append(seg.z[first:])
        its.append(seg.newton_iterations)
        seconds += seg.seconds
    t, Z = np.concatenate(ts), np.concatenate(zs)
    t[-1] = problem.bvp.T
    boundary = problem.boundary(Z[-1])[0]
    trajectory = Trajectory(ocp, t, Z, problem.integrator.name, np.concatenate(its), seconds)
    return trajectory, max(gap, inf_norm(boundary)), boundary
