r"""Single and multiple shooting for the two-point boundary value problem on ``D``.

Problem. Given the optimal control problem of a system, a start and a goal ``(q, y)`` of ``D``
(``(nq + k,)`` each) and a horizon ``T > 0``, find the initial costate ``pi_0 = (mu, p_y)(0)``
``(N,)``, ``N = nv + k``, whose discrete Hamiltonian flow reaches the goal::

    z_0 = (start, pi_0),    z_{i+1} = Phi_{h_i}(z_i)  (one step of the chosen integrator),
    r(pi_0) = (difference(q_goal, q_M), y_M - y_goal) = 0      ((N,) boundary residual)

with ``t_0 = 0, ..., t_M = T`` the grid of :func:`geomech.integrate.time_grid`. On ``R^n``
``difference(q_goal, q_M) = q_M - q_goal``: every coordinate of the goal is compared as given (a
revolute heading ``pi`` and ``-pi`` are different problems); on a Lie group it is the group's
logarithm: a continuous joint or a planar root needs no angle wrapping (a goal heading
``2 pi`` is the start heading).

Multiple shooting (``segments = S > 1``) cuts the grid at step indices ``b_0 = 0 < b_1 < ... <
b_S = M`` (as equal as possible) and adds the states at ``t_{b_s}``, ``s = 1..S-1``, as unknowns,
in local coordinates ``x_s = (d_s, y_s, mu_s, p_y,s)`` ``(2N,)`` around a reference configuration
``qbar_s`` (the guess: the start-to-goal interpolation), ``q_s = qbar_s (+) d_s``; ``Phi^s`` is
the flow over segment ``s`` and ``[z' - z]`` the local difference
``(difference(q, q'), y' - y, mu' - mu, p_y' - p_y)``::

    x = (pi_0, x_1, ..., x_{S-1})                       (N + 2N (S - 1),)
    r(x) = ([Phi^0(start, pi_0) - z_1], ..., [Phi^{S-2}(z_{S-2}) - z_{S-1}],
            boundary residual of Phi^{S-1}(z_{S-1}))    (N + 2N (S - 1),)

The Jacobian is exact for the discrete flow: the product of the step Jacobians
``dz_{i+1}/dz_i`` (:func:`geomech.integrators.step_jacobian`: automatic differentiation and, for
implicit steps, the implicit function theorem), through the recentring of each step and the
derivatives of ``difference`` and ``(+)`` (automatic differentiation), never finite differences.
Where its library is loaded (``backend``, see :func:`shoot`) the flow of a segment and its
Jacobian are one call of generated C (:func:`geomech.compiled.flow_compiled`), the segments on
parallel threads; the solution's trajectory is then the run evaluated at the solution.

Globalisation: Levenberg-Marquardt with Nielsen's damping update on ``1/2 |r|^2`` (each step the
least-squares solution of ``[J; sqrt(mu) I] dx = [-r; 0]``, so a singular ``J`` is harmless).
Where the gradient ``J^T r`` vanishes with ``r != 0``, or the iteration stalls, the best iterate
is moved by a deterministic perturbation (fixed seed, growing sizes ``PERTURBATIONS``) and the
iteration goes on from there; whatever it finds is judged by its residual like any other iterate.
This is what a maneuver with mirror-image optima needs: at rest the linearisation of a
nonholonomic system does not see the sideways direction, so with the zero guess on the symmetry
plane between the two optima ``J`` is singular and ``|r|^2`` is flat to second order there
(a degenerate minimum, no negative curvature to follow); a perturbation of finite size puts the
iterate in the basin of one of the two optima, which one depends only on the seed.

If the direct solve fails, a continuation in the horizon solves the same problem on ``alpha T``
(step ``alpha h``, the same number of steps) for ``alpha`` in ``HORIZON_LADDER`` and walks
``log alpha`` back to 0 from the first horizon solved, with the time-scaled previous solution as
predictor (:func:`_time_scaled`). It helps where the costates the goal needs are far larger than
the perturbations (a short horizon), or where the flow over the whole horizon is too sensitive
(a long one).

A step whose Newton solve fails, or a non-finite state or Jacobian, makes that trial point a
rejected step; a failure to converge is a :class:`ShootingResult` with ``success = False``, the
best residual found and a message, never an exception.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import compiled, integrators
from .control import OptimalControlProblem
from .distribution import DEGENERACY_CONDITION
from .errors import ConstraintError, GeomechInputError, NewtonConvergenceError, SolverError
from .checks import positive_integer, positive_real, real_number
from .integrate import check_arguments, check_newton_options, integrate, time_grid
from .integrators.base import NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure
from .checks import as_vector
from .trajectory import Trajectory

__all__ = ["BoundaryValueProblem", "ShootingResult", "shoot"]

#: inf-norm (relative to max(1, |x|)) of the successive deterministic perturbations applied
#: where Levenberg-Marquardt stops at a stationary point of |r|^2 that is no root, or stalls
PERTURBATIONS = (0.1, 0.3, 1.0, 3.0)
#: iterations without a 10 % decrease of |r|_2 that count as a stall
STALL_ITERATIONS = 12
#: horizons alpha T tried, in this order, by the continuation in T
HORIZON_LADDER = (2.0, 4.0, 8.0, 0.5, 0.25)
#: smallest step in log(T) of the continuation
MIN_LOG_STEP = float(np.log(2.0)) / 16
#: seed of the perturbation directions
PERTURBATION_SEED = 0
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
#: how shoot computes the flow and its Jacobian (see shoot)
SHOOTING_BACKENDS = ("adaptive", "c", "python")


class BoundaryValueProblem:
    """The two-point boundary value problem on ``D``: rest or motion at ``start`` to ``goal``.

    Parameters
    ----------
    ocp : OptimalControlProblem
    start, goal
        Points of ``D``: an ``(nq + k,)`` array ``(q, y)``; a pair ``(q, y)``; or a mapping with
        ``"q"`` (``(nq,)``, Pinocchio's configuration: write angles with
        ``system.configuration``) and exactly one of ``"y"`` (``(k,)``, adapted coordinates) and
        ``"qdot"`` (``(nv,)``, projected onto ``D`` when within the tolerance of
        :meth:`~geomech.system.NonholonomicSystem.adapted_velocity`, refused farther away).
    T : float
        Horizon, finite and ``> 0``.
    free : joint names, or ``"all but the base"``
        Joints whose final configuration is free (say, the wheel angles of a mobile base: the
        goal is the base's pose, not where the wheels end up): their goal entries are ignored and
        the transversality condition ``mu(T) = 0`` (their costate components) replaces them.
        ``"all but the base"`` frees every joint but a planar base's.

    Attributes ``start``, ``goal`` ``(nq + k,)`` (q then y), ``T``, ``ocp``, ``system``, ``free``
    (joint names), ``free_velocities`` ``(nv,)`` (the mask of their velocity entries).
    """

    def __init__(self, ocp: OptimalControlProblem, start, goal, T, free=()):
        if not isinstance(ocp, OptimalControlProblem):
            raise GeomechInputError(f"ocp must be an OptimalControlProblem, got {type(ocp).__name__}")
        T = positive_real(T, "T", what=" (the horizon)")
        self.ocp = ocp
        self.system = ocp.system
        self.start = _point(ocp, start, "start")
        self.goal = _point(ocp, goal, "goal")
        self.T = float(T)
        self.free = _free_joints(ocp.system, free)
        mask = np.zeros(ocp.nv, dtype=bool)
        for joint in ocp.system.robot.joints:
            if joint.name in self.free:
                mask[joint.idx_v:joint.idx_v + joint.nv] = True
        self.free_velocities = mask
        for a in (self.start, self.goal, mask):
            a.setflags(write=False)

    def __repr__(self):
        return (f"BoundaryValueProblem({self.system.name!r}, start={np.round(self.start, 6).tolist()}, "
                f"goal={np.round(self.goal, 6).tolist()}, T={self.T:g})")


def _free_joints(system, free):
    """The tuple of joint names of ``free`` (checked), see :class:`BoundaryValueProblem`."""
    names = [j.name for j in system.robot.joints]
    if isinstance(free, str):
        if free != "all but the base":
            raise GeomechInputError(f"free must be a list of joint names or 'all but the base', got {free!r}")
        if not system.has_planar_base:
            raise GeomechInputError("free='all but the base' needs a planar base (a planar root joint, or x, y, "
                                    "theta joints)")
        base = system.base_joints
        return tuple(n for n in names if n not in base)
    try:
        free = tuple(free)
    except TypeError:
        raise GeomechInputError(f"free must be a list of joint names, got {free!r}") from None
    unknown = [f for f in free if f not in names]
    if unknown:
        raise GeomechInputError(f"free: {unknown} are not joints of '{system.name}'; its joints are {names}")
    return free


def _point(ocp, value, name) -> np.ndarray:
    """A point ``(q, y)`` of ``D`` as an ``(nq + k,)`` array, from any of the accepted forms."""
    n, k = ocp.nq, ocp.k
    if isinstance(value, Mapping):
        unknown = set(value) - {"q", "y", "qdot"}
        if unknown:
            raise GeomechInputError(f"{name}: unknown keys {sorted(unknown)}; give q and y (or q and qdot)")
        if "q" not in value:
            raise GeomechInputError(f"{name}: the configuration q is missing")
        if ("y" in value) == ("qdot" in value):
            raise GeomechInputError(f"{name}: give the velocity exactly once, as y (adapted coordinates) or qdot")
        q = ocp.system.space.check(value["q"], f"{name}.q")
        if "y" in value:
            y = as_vector(value["y"], k, f"{name}.y")
        else:
            qdot = as_vector(value["qdot"], ocp.nv, f"{name}.qdot")
            try:
                y = ocp.system.adapted_velocity(q, qdot)
            except ConstraintError as error:
                raise ConstraintError(f"{name}: {error}") from None
    elif (isinstance(value, (tuple, list)) and len(value) == 2
          and all(np.ndim(v) == 1 for v in value)):
        q, y = ocp.system.space.check(value[0], f"{name}.q"), as_vector(value[1], k, f"{name}.y")
    else:
        xi = as_vector(value, n + k, f"{name} (q then y)")
        q, y = ocp.system.space.check(xi[:n], f"{name}.q"), xi[n:]
    try:
        ocp.system.check_state(q, y)
    except GeomechInputError as error:
        raise type(error)(f"{name}: {error}") from None
    return np.concatenate([q, y])


@dataclass(eq=False)
class ShootingResult:
    """The outcome of :func:`shoot`; ``success = False`` comes with the best iterate found.

    Attributes
    ----------
    success, message
    p0 : (N,) costates ``(mu, p_y)`` at ``t = 0`` (``N = nv + k``).
    trajectory : Trajectory or None
        The discrete extremal ``z = (q, y, p_q, p_y)`` on the whole grid (multiple shooting:
        the segments joined); None if even the best iterate's flow could not be computed.
    t : (M+1,) times;  u : (M+1, m) optimal control ``u*(z_k)``;  costates : (M+1, N).
    cost : ``int_0^T C dt`` by the trapezoidal rule on the grid (nan without a trajectory).
    residual : inf-norm of the residual (boundary and, for ``segments > 1``, continuity).
    boundary_residual : (N,) ``(difference(q_goal, q(T)), y(T) - y_goal)`` of the trajectory.
    iterations : Levenberg-Marquardt iterations in all (accepted and rejected trial steps).
    evaluations : flows (with Jacobian) computed;  perturbations : perturbations applied;
    continuation_steps : solves of the continuation in T (0 if not needed).
    history : inf-norm of the residual after each accepted step.
    outputs : files written by :func:`geomech.problem.solve_problem` (name -> path or note).
    """

    bvp: BoundaryValueProblem
    success: bool
    message: str
    p0: np.ndarray
    trajectory: Trajectory | None
    residual: float
    boundary_residual: np.ndarray
    iterations: int
    evaluations: int
    method: str
    h: float
    segments: int
    perturbations: int = 0
    continuation_steps: int = 0
    seconds: float = 0.0
    history: list = field(default_factory=list, repr=False)
    outputs: dict = field(default_factory=dict, repr=False)

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t if self.trajectory is not None else np.zeros(0)

    @property
    def u(self) -> np.ndarray:
        """``(M+1, m)`` optimal control at the grid times."""
        if self.trajectory is None:
            return np.zeros((0, self.bvp.ocp.m))
        return self.trajectory.controls()

    @property
    def costates(self) -> np.ndarray:
        """``(M+1, N)`` costates ``(p_q, p_y)`` at the grid times."""
        if self.trajectory is None:
            return np.zeros((0, self.bvp.ocp.N))
        return self.trajectory.z[:, self.bvp.ocp.N:]

    @property
    def cost(self) -> float:
        return self.trajectory.cost() if self.trajectory is not None else float("nan")

    def control(self, t) -> np.ndarray:
        """``u*`` at times ``t`` (scalar -> ``(m,)``, array ``(K,)`` -> ``(K, m)``), linear
        interpolation between grid times."""
        u, grid = self.u, self.t
        tt = np.asarray(t, dtype=float)
        out = np.stack([np.interp(tt, grid, u[:, j]) for j in range(u.shape[1])], axis=-1)
        return out


# -- the discrete flow and the residual ---------------------------------------------------

class _FlowFailure(Exception):
    """An evaluation of the flow failed (Newton of a step, non-finite values)."""


class _Shooting:
    """The residual map ``x -> (r, J)`` of single/multiple shooting for one problem and grid."""

    def __init__(self, bvp, integrator, h, segments, tol, max_iter, backend="adaptive"):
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
            raise GeomechInputError(f"segments = {segments} exceeds the {steps} steps of the grid "
                                    f"(T = {bvp.T:g}, h = {h:g}); use at most {steps} segments or a smaller h")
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
        self.geometry = _geometry(bvp.ocp)
        nq = self.ocp.nq
        # reference configurations and velocities of the segment states: start to goal
        self.references = []
        for s in range(self.S):
            lam = self.starts[s] / bvp.T
            q = self.geometry.interpolate(bvp.start[:nq], bvp.goal[:nq], lam)
            self.references.append(np.concatenate([q, (1 - lam) * bvp.start[nq:] + lam * bvp.goal[nq:]]))

    def initial_states(self, x):
        """The segment initial states ``(S, nz)`` of the unknowns ``x``."""
        N, nq = self.N, self.ocp.nq
        W = np.empty((self.S, self.ocp.nz))
        W[0, :nq + self.ocp.k], W[0, nq + self.ocp.k:] = self.bvp.start, x[:N]
        for s in range(1, self.S):
            local = x[N + 2 * N * (s - 1):N + 2 * N * s]
            W[s] = self.geometry.state(self.references[s][:nq], local)
        return W

    def unknowns(self, p0, W=None):
        """``x`` from ``p0`` and (for multiple shooting) the segment states ``W[1:]`` ``(S-1, nz)``
        (default: the reference states with costates ``p0``)."""
        parts = [np.asarray(p0, float)]
        nq = self.ocp.nq
        for s in range(1, self.S):
            if W is None:
                parts.append(np.concatenate([np.zeros(self.ocp.nv), self.references[s][nq:], p0]))
            else:
                parts.append(self.geometry.local(self.references[s][:nq], W[s]))
        return np.concatenate(parts)

    def _flow(self, s, z):
        """End state ``(nz,)`` of segment ``s`` from ``z`` and its Jacobian ``(nz, nz)``: the
        product of the step Jacobians, by the compiled flow (:func:`geomech.compiled.flow_compiled`)
        where it is loaded, else step by step in Python. Raises _FlowFailure naming the step
        that failed."""
        method = self.integrator
        if self.backend != "python" and self.compiled:
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    run = compiled.flow_compiled(self.ocp, z, self.steps[s], method, tol=self.tol,
                                                 max_iter=self.max_iter, block=self.backend == "c", check=False,
                                                 newton=FLOW_NEWTON)
            except compiled.CompilerUnavailable as error:
                raise compiled.CompilerUnavailable(
                    f"shoot(backend='c') compiles the flow and its Jacobian, and could not: {error}; use "
                    "backend='python' (or 'adaptive', which falls back to it with a warning)") from None
            except NewtonConvergenceError as error:
                raise _FlowFailure(f"segment {s}: {error}") from None
            except (SolverError, GeomechInputError) as error:
                raise _FlowFailure(f"the flow of segment {s} failed ({error})") from None
            if run is not None:
                Z, its, Jac, ratio = run
                if not np.all(np.isfinite(Jac)):
                    raise _FlowFailure(f"non-finite Jacobian of the flow of segment {s}")
                return Z[-1].copy(), Jac, (Z, its, ratio)
        clock = time.perf_counter()
        try:
            return self._python_flow(s, z)
        finally:
            if self.backend == "adaptive" and self.compiled:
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
                raise _FlowFailure(f"Newton of the implicit step at t = {t:.6g} did not converge "
                                   f"(residual {failure.residual:.2e})") from None
            except (np.linalg.LinAlgError, RuntimeError) as error:
                raise _FlowFailure(f"the step at t = {t:.6g} failed ({error})") from None
            if not (np.all(np.isfinite(z)) and np.all(np.isfinite(Jac))):
                raise _FlowFailure(f"non-finite state or Jacobian at t = {t + hi:.6g}")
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
            futures = [_pool().submit(self._flow, s, W[s]) for s in range(self.S)]
            flows = [f.result() for f in futures]
            # wall time of the parallel calls, per segment, times the threads that shared them
            self._segment_seconds = (time.perf_counter() - start) * min(self.S, _POOL_SIZE) / self.S
        return flows

    def run_of(self, x):
        """The compiled runs ``[(Z, its, ratio), ...]`` per segment of an evaluated ``x``, or None
        (not among the last :data:`KEPT_RUNS` evaluations, or a segment ran in Python)."""
        return self._runs.get(np.asarray(x, float).tobytes())

    def boundary(self, z):
        """``(difference(q_goal, q), y - y_goal)`` ``(N,)`` of a state ``z`` and its Jacobian in
        ``z`` ``(N, nz)``; for the velocity entries of free joints, ``mu`` (transversality)."""
        nq, k, nv = self.ocp.nq, self.ocp.k, self.ocp.nv
        d, _, d_q = self.geometry.difference(self.bvp.goal[:nq], z[:nq])
        J = np.zeros((self.N, self.ocp.nz))
        J[:nv, :nq] = d_q
        J[nv:, nq:nq + k] = np.eye(k)
        free = self.bvp.free_velocities
        if free.any():
            mu = z[nq + k:nq + k + nv]
            d = np.where(free, mu, d)
            J[:nv][free] = 0.0
            J[np.flatnonzero(free), nq + k + np.flatnonzero(free)] = 1.0
        return np.concatenate([d, z[nq:nq + k] - self.bvp.goal[nq:]]), J

    def __call__(self, x):
        """Residual ``(size,)`` and Jacobian ``(size, size)`` at ``x``; raises _FlowFailure."""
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
            E = M[:, nq + self.ocp.k:] if s == 0 else M @ self.geometry.state_derivative(self.references[s][:nq], x[col:col + 2 * N])
            if s < S - 1:
                nxt = N + 2 * N * s
                gap, d_next, d_end = self.geometry.local_difference(W[s + 1], z1)
                r[row:row + 2 * N] = gap
                Jr[row:row + 2 * N, col:col + E.shape[1]] = d_end @ E
                Jr[row:row + 2 * N, nxt:nxt + 2 * N] = d_next @ self.geometry.state_derivative(
                    self.references[s + 1][:nq], x[nxt:nxt + 2 * N])
            else:
                r[row:], B = self.boundary(z1)
                Jr[row:, col:col + E.shape[1]] = B @ E
        return r, Jr


#: compiled runs of the last evaluations kept by _Shooting (the solution's trajectory is taken from them)
KEPT_RUNS = 16
#: multiple-shooting segments run on threads when one segment's compiled flow takes at least this
#: (seconds). Measured on 2 cores: the park in 4 segments (20 steps, ~50 us each) 47 ms serial
#: and 72 ms on threads; the diff-drive cart's arc in 4 segments (~1 ms each) 124 ms serial and
#: 105 ms on threads
THREADED_SEGMENT_SECONDS = 3e-4
#: the threads that run multiple-shooting segments (created on first use)
_POOL = []
_POOL_SIZE = max(2, os.cpu_count() or 1)


def _pool():
    from concurrent.futures import ThreadPoolExecutor

    if not _POOL:
        _POOL.append(ThreadPoolExecutor(max_workers=_POOL_SIZE, thread_name_prefix="geomech-shoot"))
    return _POOL[0]


class _Geometry:
    """The configuration-space maps shooting needs, as casadi Functions of one problem:
    ``(+)``, ``difference`` and their derivatives (all exact, by AD; on ``R^n`` in numpy,
    ``qb - qa``, which saves a casadi call per evaluation of the residual)."""

    def __init__(self, ocp):
        space = ocp.system.space
        self.ocp = ocp
        nq, nv, nz, N = ocp.nq, ocp.nv, ocp.nz, ocp.N
        qa, qb, d = ca.SX.sym("qa", nq), ca.SX.sym("qb", nq), ca.SX.sym("d", nv)
        diff = space.difference_expr(qa, qb)
        self.vector_space = bool(space.vector_space)
        self._difference = ca.Function("difference", [qa, qb], [ca.vertcat(
            diff, ca.vec(ca.densify(ca.jacobian(diff, qa))), ca.vec(ca.densify(ca.jacobian(diff, qb))))])
        moved = space.integrate_expr(qa, d)
        self._integrate = ca.Function("integrate", [qa, d], [moved, ca.jacobian(moved, d)])
        self.nq, self.nv, self.nz, self.N = nq, nv, nz, N

    def difference(self, qa, qb):
        """``difference(qa, qb)`` ``(nv,)`` and its derivatives in ``qa`` and ``qb`` ``(nv, nq)``."""
        nq, nv = self.nq, self.nv
        if self.vector_space:
            return np.asarray(qb, float) - np.asarray(qa, float), -np.eye(nv), np.eye(nv)
        v = np.array(self._difference(qa, qb)).ravel()
        return v[:nv], v[nv:nv + nv * nq].reshape(nq, nv).T, v[nv + nv * nq:].reshape(nq, nv).T

    def interpolate(self, qa, qb, lam):
        """``qa (+) lam difference(qa, qb)`` ``(nq,)``."""
        d = self.difference(qa, qb)[0]
        return np.array(self._integrate(qa, lam * d)[0]).ravel()

    def state(self, q_ref, local):
        """The state ``(q_ref (+) d, y, mu, p_y)`` ``(nz,)`` of local coordinates ``(d, y, mu, p_y)``."""
        q = np.array(self._integrate(q_ref, local[:self.nv])[0]).ravel()
        return np.concatenate([q, local[self.nv:]])

    def state_derivative(self, q_ref, local):
        """``d state / d local`` ``(nz, 2N)``."""
        D = np.zeros((self.nz, 2 * self.N))
        D[:self.nq, :self.nv] = np.array(self._integrate(q_ref, local[:self.nv])[1])
        D[self.nq:, self.nv:] = np.eye(self.nz - self.nq)
        return D

    def local(self, q_ref, z):
        """The local coordinates ``(difference(q_ref, q), y, mu, p_y)`` ``(2N,)`` of a state."""
        return np.concatenate([self.difference(q_ref, z[:self.nq])[0], z[self.nq:]])

    def local_difference(self, za, zb):
        """``[zb - za]`` ``(2N,)`` and its derivatives in ``za`` and ``zb`` ``(2N, nz)``."""
        d, d_a, d_b = self.difference(za[:self.nq], zb[:self.nq])
        rest = self.nz - self.nq
        A, B = np.zeros((2 * self.N, self.nz)), np.zeros((2 * self.N, self.nz))
        A[:self.nv, :self.nq], B[:self.nv, :self.nq] = d_a, d_b
        A[self.nv:, self.nq:], B[self.nv:, self.nq:] = -np.eye(rest), np.eye(rest)
        return np.concatenate([d, zb[self.nq:] - za[self.nq:]]), A, B


def _geometry(ocp) -> _Geometry:
    cache = ocp.__dict__.setdefault("_kernel_cache", {})
    if "shooting_geometry" not in cache:
        cache["shooting_geometry"] = _Geometry(ocp)
    return cache["shooting_geometry"]


@dataclass
class _Solve:
    x: np.ndarray
    r: np.ndarray | None
    converged: bool
    status: str
    iterations: int = 0
    evaluations: int = 0
    perturbations: int = 0
    steps: int = 0
    history: list = field(default_factory=list)


def _norm(r):
    return float(np.max(np.abs(r))) if r is not None and r.size else float("inf")


def _levenberg_marquardt(evaluate, x, tol, max_iter, max_perturbations):
    """Solve ``evaluate(x)[0] = 0`` by Levenberg-Marquardt.

    ``evaluate(x) -> (r, J)`` or raises _FlowFailure. Each step solves the damped least-squares
    problem ``min |J dx + r|^2 + mu |dx|^2``; ``mu`` follows Nielsen's update from the gain ratio
    of actual to predicted decrease of ``1/2 |r|^2``. A trial whose flow fails is a rejected step.
    At a stationary point of ``|r|^2`` that is no root (``|J^T r|`` negligible), or when ``|r|``
    stalls (no 10 % decrease in ``STALL_ITERATIONS`` iterations), the best iterate is perturbed
    along a fixed pseudo-random direction of inf-norm ``PERTURBATIONS[j] max(1, |x|)`` and the
    iteration restarts from there (at most ``max_perturbations`` times). Returns a _Solve with
    the best iterate (least ``|r|``).
    """
    out = _Solve(x=np.array(x, float), r=None, converged=False, status="")
    try:
        r, J = evaluate(out.x)
    except _FlowFailure as failure:
        out.status = (f"the flow from the initial guess fails: {failure}; try a smaller |p0|, a "
                      "smaller h or more segments")
        out.evaluations = 1
        return out
    out.evaluations = 1
    x = out.x
    out.r = r
    rng = np.random.default_rng(PERTURBATION_SEED)
    n = x.size
    mu, nu = None, 2.0
    reference, since = float(r @ r), 0
    while True:
        rn = _norm(r)
        if rn <= tol:
            out.x, out.r = x, r
            out.converged, out.status = True, f"converged: |r| = {rn:.2e}"
            return out
        if out.iterations >= max_iter:
            out.status = f"no convergence in {max_iter} iterations (best |r| = {_norm(out.r):.2e})"
            return out
        g = J.T @ r
        if mu is None:
            mu = 1e-3 * max(float(np.max(np.sum(J * J, axis=0))), 1e-12)
        stationary = np.linalg.norm(g) <= 1e-10 * max(np.linalg.norm(J), 1e-300) * np.linalg.norm(r)
        if stationary or since >= STALL_ITERATIONS:
            # a stationary point of |r|^2 that is no root, or no progress: leave it along a fixed
            # direction, farther each time; the new point is then judged by its residual alone
            why = "a stationary point of |r|^2" if stationary else "a stall"
            if out.perturbations >= min(max_perturbations, len(PERTURBATIONS)):
                out.status = (f"stopped at {why} (best |r| = {_norm(out.r):.2e}) after "
                              f"{out.perturbations} perturbations")
                return out
            v = rng.standard_normal(n)
            base = out.x
            trial = base + PERTURBATIONS[out.perturbations] * max(1.0, _norm(base)) * v / _norm(v)
            out.perturbations += 1
            out.iterations += 1
            out.evaluations += 1
            try:
                r_new, J_new = evaluate(trial)
            except _FlowFailure:
                continue
            x, r, J = trial, r_new, J_new
            mu, nu = None, 2.0
            reference, since = float(r @ r), 0
            continue
        A = np.vstack([J, np.sqrt(mu) * np.eye(n)])
        b = np.concatenate([-r, np.zeros(n)])
        dx = np.linalg.lstsq(A, b, rcond=None)[0]
        out.iterations += 1
        out.evaluations += 1
        predicted = 0.5 * float(dx @ (mu * dx - g))
        trial = x + dx
        try:
            r_new, J_new = evaluate(trial)
            actual = 0.5 * (float(r @ r) - float(r_new @ r_new))
        except _FlowFailure:
            actual = -np.inf
        rho = actual / predicted if predicted > 0 else -np.inf
        since += 1
        if rho > 0:
            x, r, J = trial, r_new, J_new
            if float(r @ r) < float(out.r @ out.r):
                out.x, out.r = x, r
            out.history.append(_norm(r))
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if float(r @ r) < 0.81 * reference:
                reference, since = float(r @ r), 0
        else:
            if np.linalg.norm(dx) <= 1e-15 * (np.linalg.norm(x) + 1e-15):
                since = STALL_ITERATIONS  # negligible steps: treat as a stall
            mu *= nu
            nu *= 2.0


# -- continuation in the horizon ---------------------------------------------------------------

def _time_scaled(problem, x, alpha):
    """The unknowns ``x`` mapped from horizon ``T`` to ``alpha T`` by the time scaling
    ``t -> alpha t``: ``y -> y / alpha``, ``mu -> mu / alpha^3``, ``p_y -> p_y / alpha^2``
    (configurations unchanged).

    For a drift quadratic in ``y``, no potential, the cost ``1/2 |u|^2`` and rest at both ends the
    scaled extremal is exactly the extremal of the scaled problem (and of its discrete flow with
    step ``alpha h``); otherwise it is only a predictor."""
    n, N = problem.ocp.nv, problem.N
    x = np.array(x, float)
    x[:n] /= alpha ** 3
    x[n:N] /= alpha ** 2
    for s in range(problem.S - 1):
        w = x[N + 2 * N * s:N + 2 * N * (s + 1)]  # a view: (d, y, mu, p_y)
        w[n:N] /= alpha
        w[N:N + n] /= alpha ** 3
        w[N + n:] /= alpha ** 2
    return x


class _Horizons:
    """Shooting problems of the same ``bvp`` on horizons ``T_c = alpha T`` with step
    ``alpha h`` (the same grid in units of the horizon), built on demand."""

    def __init__(self, bvp, integrator, h, segments, newton_tol, newton_max_iter, backend="adaptive"):
        self.bvp, self.args = bvp, (integrator, h, segments, newton_tol, newton_max_iter, backend)
        self.cache = {}

    def __call__(self, alpha):
        if alpha not in self.cache:
            integrator, h, segments, newton_tol, newton_max_iter, backend = self.args
            bvp = self.bvp if alpha == 1.0 else BoundaryValueProblem(
                self.bvp.ocp, self.bvp.start, self.bvp.goal, alpha * self.bvp.T, self.bvp.free)
            self.cache[alpha] = _Shooting(bvp, integrator, alpha * h, segments, newton_tol, newton_max_iter,
                                          backend)
        return self.cache[alpha]


def _continuation(horizons, x0, tol, max_iter, max_perturbations, budget):
    """Continuation in the horizon: solve the problem on ``alpha T`` for ``alpha`` in
    ``HORIZON_LADDER`` (from the initial guess, time-scaled), and from the first one solved walk
    ``log alpha`` to 0 (step halved on failure, the time-scaled last solution as predictor)."""
    total = _Solve(x=x0, r=None, converged=False, status="")
    target = horizons(1.0)

    def run(alpha, guess, tolerance):
        sub = _levenberg_marquardt(horizons(alpha), guess, tolerance,
                                   max(1, min(max_iter, budget - total.iterations)), max_perturbations)
        total.iterations += sub.iterations
        total.evaluations += sub.evaluations
        total.perturbations += sub.perturbations
        total.steps += 1
        return sub

    solved = None
    for alpha in HORIZON_LADDER:
        if total.iterations >= budget:
            break
        sub = run(alpha, _time_scaled(target, x0, alpha), max(tol, 1e-9))
        if sub.converged:
            solved = (alpha, sub.x)
            break
    if solved is None:
        total.status = (f"the continuation in T found no horizon in "
                        f"{', '.join(f'{a:g} T' for a in HORIZON_LADDER)} that it could solve")
        return total
    alpha, x = solved
    position = float(np.log(alpha))  # log of the current horizon factor; the target is 0
    stride = -position  # try the whole way back first
    while total.iterations < budget and abs(stride) >= MIN_LOG_STEP:
        following = position + stride
        if following * position <= 0 or abs(following) < 1e-12:  # do not overshoot T
            following = 0.0
        nxt = float(np.exp(following)) if following else 1.0
        sub = run(nxt, _time_scaled(target, x, nxt / alpha), tol if following == 0.0 else max(tol, 1e-9))
        if sub.converged:
            position, alpha, x = following, nxt, sub.x
            if following == 0.0:
                total.x, total.r, total.converged = sub.x, sub.r, True
                total.history.extend(sub.history)
                total.status = f"converged by continuation in T (from {solved[0]:g} T, {total.steps} solves)"
                return total
            stride *= 2
        else:
            stride /= 2
    total.status = (f"the continuation in T stalled at T = {alpha * target.bvp.T:.6g} "
                    f"(started from {solved[0]:g} T)")
    return total


# -- the driver ------------------------------------------------------------------------------

def shoot(bvp: BoundaryValueProblem, method="midpoint", h=0.05, segments: int = 1, p0=None, *,
          tol: float = 1e-11, max_iter: int = 100, continuation: bool = True,
          max_perturbations: int = 4, newton_tol=NEWTON_TOL, newton_max_iter=NEWTON_MAX_ITER,
          backend: str = "adaptive") -> ShootingResult:
    """Solve ``bvp`` by single (``segments = 1``) or multiple shooting with ``method`` and step ``h``.

    Parameters
    ----------
    bvp : BoundaryValueProblem
    method : a registered integrator name or an Integrator (default ``"midpoint"``).
    h : step of the grid ``time_grid(T, h)``.
    segments : number of shooting segments, ``1 <= segments <= steps``.
    p0 : ``(N,)`` guess of ``(mu, p_y)(0)``; default zero. ``"direct"``: the multipliers of a
        coarse trapezoidal collocation solve (:func:`geomech.direct.initial_costates`, about 0.1
        s), which leads shooting to one optimum of a maneuver between mirror-image optima
        without perturbations. For multiple shooting the segment states start with ``(q, y)``
        on the interpolation from start to goal (``(+)`` and ``difference``) and costates ``p0``.
    tol : the inf-norm of the residual at which the solve stops (default ``1e-11``).
    max_iter : Levenberg-Marquardt iterations of the direct solve; the continuation in ``T``
        gets ``3 max_iter`` more in all.
    continuation : try the continuation in ``T`` when the direct solve fails.
    max_perturbations : deterministic perturbations allowed per solve (see the module text).
    newton_tol, newton_max_iter : tolerance and cap of Newton inside implicit steps.
    backend : how the flow and its Jacobian are computed. ``"adaptive"`` (default): by the
        compiled flow (:func:`geomech.compiled.flow_compiled`, one C call per segment) when its
        library is in memory or in the cache; else it is compiled in the background while the
        Python step Jacobians are used, and the solve switches to it when it is loaded.
        The compile starts once the Python step Jacobians of the problem and method have taken a
        quarter of its estimated compile time (see :func:`geomech.compiled.flow_compiled`).
        ``"c"``: compile first (and wait). ``"python"``: the Python step Jacobians only. The
        paths agree to round-off (the tests check 1e-12).

    Returns
    -------
    ShootingResult
        Never raises for a failure to converge or a flow that breaks down: ``success = False``
        with the best iterate, its residual and a message. Bad input raises
        :class:`~geomech.errors.GeomechInputError`.
    """
    if not isinstance(bvp, BoundaryValueProblem):
        raise GeomechInputError(f"bvp must be a BoundaryValueProblem, got {type(bvp).__name__}")
    integrator = check_arguments(bvp.ocp, method)
    for name, value in (("h", h), ("tol", tol)):
        number = real_number(value, name)
        if not np.isfinite(number) or number <= 0:
            raise GeomechInputError(f"{name} must be a finite number > 0, got {name} = {value!r}")
    h, tol = float(h), float(tol)
    segments, max_iter = positive_integer(segments, "segments"), positive_integer(max_iter, "max_iter")
    max_perturbations = positive_integer(max_perturbations, "max_perturbations", low=0)
    if not isinstance(continuation, (bool, np.bool_)):
        raise GeomechInputError(f"continuation must be True or False, got {continuation!r}")
    newton_tol, newton_max_iter = check_newton_options(newton_tol, newton_max_iter,
                                                       ("newton_tol", "newton_max_iter"))
    if backend not in SHOOTING_BACKENDS:
        raise GeomechInputError(f"backend must be one of {SHOOTING_BACKENDS}, got {backend!r}")
    N = bvp.ocp.N
    clock = time.perf_counter()
    warm = ""
    if isinstance(p0, str):
        if p0 != "direct":
            raise GeomechInputError(f"p0 must be an (N,) = ({N},) array of costates, None or 'direct', got {p0!r}")
        from .direct import initial_costates

        p0, _ = initial_costates(bvp)
        warm = "p0 from a coarse direct solve; " if p0 is not None else "p0 = 0 (the coarse direct solve failed); "
    p0 = np.zeros(N) if p0 is None else as_vector(p0, N, "p0")
    horizons = _Horizons(bvp, integrator, float(h), int(segments), newton_tol, newton_max_iter, backend)
    problem = horizons(1.0)
    x0 = problem.unknowns(p0)

    solve = _levenberg_marquardt(problem, x0, tol, max_iter, max_perturbations)
    iterations, evaluations, perturbations, steps = solve.iterations, solve.evaluations, solve.perturbations, 0
    history, message = list(solve.history), solve.status
    if not solve.converged and continuation:
        cont = _continuation(horizons, x0, tol, max_iter, max_perturbations, 3 * max_iter)
        iterations += cont.iterations
        evaluations += cont.evaluations
        perturbations += cont.perturbations
        steps = cont.steps
        message = f"{solve.status}; {cont.status}"
        if cont.converged:
            message = f"{cont.status}; the direct solve had {solve.status}"
            history += cont.history
            solve = cont
    if solve.r is None:  # the flow of the initial guess itself failed, nothing better was found
        return ShootingResult(bvp=bvp, success=False, message=f"FAILED: {message}", p0=p0,
                              trajectory=None, residual=float("inf"), boundary_residual=np.full(N, np.nan),
                              iterations=iterations, evaluations=evaluations, method=integrator.name,
                              h=float(h), segments=int(segments), perturbations=perturbations,
                              continuation_steps=steps, seconds=time.perf_counter() - clock, history=history)
    W = problem.initial_states(solve.x)
    trajectory, residual, boundary = _assemble(problem, W, newton_tol, newton_max_iter, problem.run_of(solve.x))
    if trajectory is None:  # cannot happen for an iterate whose flow was computed; kept as a check
        success, message = False, f"{message}; {residual}"
        residual, boundary = _norm(solve.r), np.full(N, np.nan)
    else:
        # the trajectory is integrated anew (the reference loop): it may miss by the round-off of
        # the flow, which grows with the size of the state, not by more
        scale = max(1.0, float(np.abs(trajectory.z).max()))
        success = bool(solve.converged and residual <= max(tol, 1e-9 * scale))
        if solve.converged and not success:
            message = f"{message}; but the integrated trajectory misses by {residual:.2e}"
    return ShootingResult(bvp=bvp, success=success, message=f"{'success' if success else 'FAILED'}: {warm}{message}",
                          p0=W[0, -N:].copy(), trajectory=trajectory, residual=float(residual),
                          boundary_residual=boundary, iterations=iterations, evaluations=evaluations,
                          method=integrator.name, h=float(h), segments=int(segments),
                          perturbations=perturbations, continuation_steps=steps,
                          seconds=time.perf_counter() - clock, history=history)


def _assemble(problem, W, newton_tol, newton_max_iter, runs=None):
    """The whole trajectory from the segment states ``W`` ``(S, 2N)``, joined at the segment
    ends; with its residual (inf-norm of continuity gaps and boundary) and boundary residual
    ``(N,)``. Each segment is the compiled run the solver evaluated at the solution (``runs``,
    :meth:`_Shooting.run_of`), else integrated anew by the reference loop on the grid the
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
                    ocp.system.distribution.check_along(Z[:, :ocp.nq], grid + problem.starts[s])
                seg = Trajectory(ocp, grid, Z, problem.integrator.name, iterations, time.perf_counter() - start)
            else:
                seg = integrate(ocp, W[s], problem.durations[s], problem.h, problem.integrator,
                                tol=newton_tol, max_iter=newton_max_iter, backend="python")
        except (NewtonConvergenceError, SolverError, GeomechInputError, ConstraintError) as error:
            return None, f"the flow fails on segment {s}: {error}", None
        if s + 1 < problem.S:
            gap = max(gap, _norm(problem.geometry.local_difference(W[s + 1], seg.z[-1])[0]))
        first = 0 if s == 0 else 1  # a segment's first node is the previous segment's last
        ts.append(seg.t[first:] + problem.starts[s])
        zs.append(seg.z[first:])
        its.append(seg.newton_iterations)
        seconds += seg.seconds
    t, Z = np.concatenate(ts), np.concatenate(zs)
    t[-1] = problem.bvp.T
    boundary = problem.boundary(Z[-1])[0]
    trajectory = Trajectory(ocp, t, Z, problem.integrator.name, np.concatenate(its), seconds)
    return trajectory, max(gap, _norm(boundary)), boundary
