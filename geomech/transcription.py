r"""The direct method: the controlled Hamel equations transcribed by the chart midpoint map.

The forced midpoint integrator of :mod:`geomech.forced` is the transcription: with ``M`` steps
of size ``h`` the unknowns are the node states ``(q_j, y_j)`` (``(nq,)``, ``(k,)``, ``j = 0..M``),
the chart increments ``w_j`` (``(nv,)``) and the inputs ``u_j`` (``(m,)``, held over step ``j``),
and the equations of step ``j`` are::

    w_j - h rho(q_mid) y_mid = 0                                  (nv)
    y_j+1 - y_j - h (F + B u_j)(q_mid, y_mid) = 0                 (k)
    q_j+1 - q_j (+) w_j = 0                                       (nq)
    q_mid = q_j (+) w_j / 2,    y_mid = (y_j + y_j+1) / 2

so Lie-group configurations move by the group's ``(+)`` only and every iterate that satisfies the
equations has ``phi_d = h A(q_mid) rho(q_mid) y_mid = 0``. The boundary conditions fix
``(q_0, y_0)`` and ask ``difference(q_goal, q_M) = 0`` (but for free joints) and
``y_M = y_goal``. The cost is the midpoint rule ``h sum_j C(q_mid, y_mid, u_j)``. The system's
limits are the NLP's bounds: inputs and positions as bounds on the unknowns, joint speeds
``lower <= (rho(q_j) y_j)_i <= upper`` at every node as constraints. casadi builds the NLP with
its exact sparse first and second derivatives; IPOPT solves it.

The solution's trajectory is the forced midpoint run (:func:`geomech.simulate`) with the solved
inputs from the start, each step's Newton started at IPOPT's values: the very equations above,
solved to round-off. Its distance to the goal is the solution's ``residual``.

On a configuration manifold ``N = {g = 0}`` (holonomic constraints) the step is the forced
midpoint map of ``N`` and its unknowns ``w_j`` are the map's base point in the chart of ``N``
(:mod:`geomech.transcription_manifold`): every node is on ``N`` to round-off.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from types import MappingProxyType

import casadi as ca
import numpy as np

from . import nlp_library
from .arguments import backend as check_backend
from .arguments import time_grid
from .base_limits import base_report, base_velocity, check_base_limits
from .checks import positive_real
from .compiled.build import CompilerUnavailable
from .errors import GeomechInputError
from .forced import forced_kernels
from .integrators.base import NewtonFailure
from .simulate import SimulatedTrajectory, _midpoints, _States
from .solution import ACTIVE_TOLERANCE, TranscriptionSolution
from .transcription_manifold import ManifoldSteps

__all__ = ["Transcription", "DEFAULT_IPOPT_OPTIONS", "FEASIBILITY_TOLERANCE"]

#: IPOPT's options unless overridden: quiet, its tolerance tightened to 1e-9, MUMPS without its own
#: scaling (see geomech.direct), the adaptive barrier update (the parallel-parking car at h = 0.25
#: from the bent guess: 60 iterations, 154 with the monotone default; same optimum)
DEFAULT_IPOPT_OPTIONS = MappingProxyType(
    {"print_level": 0, "sb": "yes", "tol": 1e-9, "mumps_scaling": 0, "mu_strategy": "adaptive", "max_iter": 500}
)
#: the goal residual (inf-norm, relative to max(1, |goal|)) under which a solution counts as reached
FEASIBILITY_TOLERANCE = 1e-6


class Transcription:
    """The NLP of a :class:`~geomech.shooting.BoundaryValueProblem` on the grid ``time_grid(T, h)``
    (equal steps: ``h`` is rounded down so that ``T / h`` is whole), built once and solved from
    any guess (:meth:`solve`). ``ipopt_options`` override :data:`DEFAULT_IPOPT_OPTIONS`.

    ``backend``: ``"auto"`` (default) solves with the NLP's compiled library where the cache holds
    it (:mod:`geomech.nlp_library`), else in casadi's virtual machine; once the solves of one NLP
    shape (the system, the number of steps, the free joints and bounded speeds; not the goal, the
    horizon or the bounds' values) have taken ``nlp_library.COMPILE_AFTER_SECONDS`` in this process,
    its library compiles in the background for the solves that follow (rent or buy);
    ``"compiled"`` compiles first and waits; ``"python"`` never compiles. Measured on the parallel-parking car at
    h = 0.25 (120 steps, 33 IPOPT iterations, load 8): 0.43 s CPU in the virtual machine, 0.13 s
    compiled; the library (2.3 MB of C) compiles in 16 s at -O1.
    """

    def __init__(self, bvp, h, ipopt_options=None, backend="auto", base_limits=None):
        ocp, system = bvp.ocp, bvp.system
        self.on_manifold = ManifoldSteps(system) if system.h else None
        h = positive_real(h, "h", what=" (the step)")
        steps = max(1, int(np.ceil(bvp.T / h - 1e-9)))
        time_grid(bvp.T, bvp.T / steps)  # the size checks of every time loop
        if ipopt_options is not None and not isinstance(ipopt_options, Mapping):
            raise GeomechInputError(f"ipopt_options must be a mapping of IPOPT options, got {ipopt_options!r}")
        self.backend = check_backend(backend, "the direct method")
        self.base_limits = check_base_limits(base_limits, system)
        self.bvp, self.ocp, self.system = bvp, ocp, system
        self.M, self.h = steps, bvp.T / steps
        self.t = np.linspace(0.0, bvp.T, steps + 1)
        limits = system.limits
        q_start, v_start = bvp.start[: system.nq], system.velocity(bvp.start[: system.nq], bvp.start[system.nq :])
        q_goal, v_goal = bvp.goal[: system.nq], system.velocity(bvp.goal[: system.nq], bvp.goal[system.nq :])
        limits.check_state(q_start, v_start, "start")
        limits.check_state(
            np.where(_free_configuration(bvp), 0.0, q_goal), np.where(bvp.free_velocities, 0.0, v_goal), "goal"
        )
        self.options = dict(DEFAULT_IPOPT_OPTIONS)
        self.options.update(dict(ipopt_options or {}))
        self._p = np.concatenate([bvp.goal, [self.h]])
        clock = time.perf_counter()
        self._build()
        self.build_seconds = time.perf_counter() - clock

    # -- the NLP ------------------------------------------------------------------------
    def _step_function(self):
        """``(q0, y0, w, u, q1, y1, h) -> (equations (nv + k + nq,), cost)`` of one step, SX (on
        ``N``: :meth:`ManifoldSteps.step_function`)."""
        system, ocp = self.system, self.ocp
        if self.on_manifold is not None:
            return self.on_manifold.step_function(ocp)
        space, q = system.space, system.robot.q
        nq, nv, k, m = system.nq, system.nv, system.k, system.m
        q0, y0, w, u, q1, y1, h = (
            ca.SX.sym(s, n) for s, n in (("q0", nq), ("y0", k), ("w", nv), ("u", m), ("q1", nq), ("y1", k), ("h", 1))
        )
        move = (lambda a, b: a + b) if space.vector_space else space.integrate_expr  # noqa: E731
        q_mid, y_mid = move(q0, w / 2), (y0 + y1) / 2
        at_mid = ca.Function(
            "at_mid", [q, system.y, system.u], [system.distribution.rho @ system.y, system.F + system.B @ system.u]
        )
        v_mid, ydot = at_mid(q_mid, y_mid, u)
        equations = ca.vertcat(w - h * v_mid, y1 - y0 - h * ydot, q1 - move(q0, w))
        return ca.Function("step", [q0, y0, w, u, q1, y1, h], [equations, h * ocp.cost_fn(q_mid, y_mid, u)])

    def _build(self):
        system, bvp, M = self.system, self.bvp, self.M
        nq, nv, k, m = system.nq, system.nv, system.k, system.m
        steps = self.on_manifold
        sizes = {"q": (nq, M + 1), "y": (k, M + 1), "w": (nv if steps is None else steps.rows, M), "u": (m, M)}
        self._slices, offset = {}, 0
        for name, (rows, cols) in sizes.items():
            self._slices[name] = (offset, rows, cols)
            offset += rows * cols
        x, p = ca.MX.sym("x", offset), ca.MX.sym("p", nq + k + 1)  # p: the goal (q, y) and the step h
        Q, Y, W, U = (self._block(x, name) for name in sizes)
        equations, costs = self._step_function().map(M, "serial")(
            Q[:, :-1], Y[:, :-1], W, U, Q[:, 1:], Y[:, 1:], ca.repmat(p[-1], 1, M)
        )
        space = system.space
        qa, qb = ca.SX.sym("qa", nq), ca.SX.sym("qb", nq)
        if steps is None:
            miss = ca.Function("miss", [qa, qb], [space.difference_expr(qa, qb)])(p[:nq], Q[:, -1])
            keep = np.flatnonzero(~bvp.free_velocities)
        else:  # the coordinates of q_M in the chart of N at the goal
            miss, keep = steps.goal_miss(p[:nq], Q[:, -1]), steps.kept_goal_entries(bvp)
        boundary = ca.vertcat(miss[keep.tolist()], Y[:, -1] - p[nq : nq + k])
        speeds = [b for b in system.limits.of("velocity")]
        g = [ca.vec(equations), boundary]
        lbg = [np.zeros(equations.numel()), np.zeros(boundary.numel())]
        ubg = list(lbg)
        if speeds:
            rows = [b.index for b in speeds]
            v = ca.Function("v", [system.robot.q, system.y], [(system.distribution.rho @ system.y)[rows]])
            V = v.map(M + 1, "serial")(Q, Y)
            g.append(ca.vec(V))
            lbg.append(np.tile([b.lower for b in speeds], M + 1))
            ubg.append(np.tile([b.upper for b in speeds], M + 1))
        if self.base_limits:
            q_mid, y_mid = self._midpoint_fn().map(M, "serial")(Q[:, :-1], Y[:, :-1], W, Y[:, 1:])
            extra, lo, hi = self._base_constraints(Q, Y, q_mid, y_mid)
            g += extra
            lbg += lo
            ubg += hi
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._n_equations = equations.numel() + boundary.numel()
        nlp = {"x": x, "p": p, "f": ca.sum2(costs), "g": ca.vertcat(*g)}
        self._g_fn = ca.Function("g", [x, p], [nlp["g"]])
        self._solver_options = options = {
            "print_time": False,
            "error_on_fail": False,
            "show_eval_warnings": False,
            "ipopt": self.options,
        }
        self._oracle = ca.Function("nlp", [x, p], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
        self.key = nlp_library.library_key(self._oracle)
        self.compiled = False
        if self.backend != "python":
            self.solver = nlp_library.load(self.key, options)
            self.compiled = self.solver is not None
        if not self.compiled:
            self.solver = ca.nlpsol("geomech_direct", "ipopt", nlp, options)
            if self.backend == "compiled":
                nlp_library.build(self.solver, self._oracle, self.key, background=False)
                self.solver, self.compiled = nlp_library.load(self.key, options), True
        self._lbx, self._ubx = self._variable_bounds(offset)

    def _midpoint_fn(self):
        """``(q0, y0, w, y1) -> (q_mid, y_mid)`` of a step: ``q0 (+) w/2`` and the mean of the ``y``,
        on ``N`` the map's base point ``psi_q0(b)`` and its ``y``."""
        system, space = self.system, self.system.space
        qs, ya, yb = ca.SX.sym("q", system.nq), ca.SX.sym("ya", system.k), ca.SX.sym("yb", system.k)
        ws = ca.SX.sym("w", self._slices["w"][1])
        if self.on_manifold is not None:
            q_mid, y_mid = self.on_manifold.midpoint_fn()(qs, ws)
        else:
            q_mid = qs + ws / 2 if space.vector_space else space.integrate_expr(qs, ws / 2)
            y_mid = (ya + yb) / 2
        return ca.Function("midpoint", [qs, ya, ws, yb], [q_mid, y_mid])

    def _base_constraints(self, Q, Y, Q_mid, Y_mid):
        """The planner's limits on the planar base (``base_limits``, :mod:`geomech.base_limits`), at
        every node and at every step's midpoint ``(q_mid, y_mid)``, whose velocity is the step's own
        (a step moves along one one-parameter subgroup, so its path's curvature is that midpoint's
        ``omega / v``): with the base's body-frame velocity ``(f, l, omega)`` (forward, lateral, yaw
        rate), ``f^2 + l^2 <= max_speed^2``, ``|omega| <= max_yaw_rate``, the turning radius
        ``|omega| R <= f`` (linear in ``y``: the base drives forward and curves at most ``1/R``), and
        per step ``|f_j+1 - f_j| <= max_acceleration h``.
        Returns ``(constraints, lower, upper)``."""
        system, M, limits = self.system, self.M, self.base_limits
        forward, lateral, omega = base_velocity(system)
        fn = ca.Function("base", [system.robot.q, system.y], [ca.vertcat(forward, lateral, omega)])
        nodes = fn.map(M + 1, "serial")(Q, Y)
        V = ca.horzcat(nodes, fn.map(M, "serial")(Q_mid, Y_mid))
        F, L, W = V[0, :], V[1, :], V[2, :]
        out, lo, hi = [], [], []

        def add(expr, lower, upper):
            out.append(ca.vec(expr))
            lo.append(np.full(expr.numel(), lower))
            hi.append(np.full(expr.numel(), upper))

        if limits.get("max_speed") is not None:
            add(F**2 + L**2, -np.inf, limits["max_speed"] ** 2)
        if limits.get("max_yaw_rate") is not None:
            add(W, -limits["max_yaw_rate"], limits["max_yaw_rate"])
        if limits.get("turning_radius") is not None:  # |omega| R <= f: forward, curving at most 1/R
            R = limits["turning_radius"]
            add(ca.horzcat(W * R - F, -W * R - F), -np.inf, 0.0)
        if limits.get("max_acceleration") is not None:
            a = limits["max_acceleration"] * self.h
            add(nodes[0, 1:] - nodes[0, :-1], -a, a)
        return out, lo, hi

    def _block(self, x, name):
        offset, rows, cols = self._slices[name]
        return ca.reshape(x[offset : offset + rows * cols], rows, cols)

    def _pack(self, **blocks):
        x = np.zeros(sum(r * c for _, r, c in self._slices.values()))
        for name, value in blocks.items():
            offset, rows, cols = self._slices[name]
            x[offset : offset + rows * cols] = np.asarray(value, float).reshape(rows, cols).ravel(order="F")
        return x

    def _unpack(self, x, name):
        offset, rows, cols = self._slices[name]
        return np.asarray(x[offset : offset + rows * cols]).reshape(rows, cols, order="F")

    def _variable_bounds(self, size):
        system, bvp, M = self.system, self.bvp, self.M
        nq, k = system.nq, system.k
        limits = system.limits
        q_lo = np.tile(limits.position_lower[:, None], (1, M + 1))
        q_hi = np.tile(limits.position_upper[:, None], (1, M + 1))
        q_lo[:, 0] = q_hi[:, 0] = bvp.start[:nq]
        y_lo, y_hi = np.full((k, M + 1), -np.inf), np.full((k, M + 1), np.inf)
        y_lo[:, 0] = y_hi[:, 0] = bvp.start[nq:]
        u_lo = np.tile(limits.control_lower[:, None], (1, M))
        u_hi = np.tile(limits.control_upper[:, None], (1, M))
        rows = self._slices["w"][1]
        lo = self._pack(q=q_lo, y=y_lo, w=np.full((rows, M), -np.inf), u=u_lo)
        hi = self._pack(q=q_hi, y=y_hi, w=np.full((rows, M), np.inf), u=u_hi)
        return lo, hi

    # -- guesses ------------------------------------------------------------------------
    def straight_guess(self, bend=None):
        """The start-to-goal interpolation ``q_j = q_0 (+) (s_j d + bend sin(pi s_j))``,
        ``d = difference(q_0, q_goal)``, ``bend`` ``(nv,)`` or None, for the joints that are not
        free; the free joints (a base's wheels) follow ``D``: each step's ``y`` is the least-squares
        fit ``rho(q_j)[fixed] y = w_j[fixed] / h`` and the free coordinates move by
        ``h (rho(q_j) y)[free]``. ``y`` at the nodes: the boundary values at the ends, the mean of
        the adjacent steps' fits inside; ``u = 0``. The fit drops directions of singular values below
        1e-10 of the largest (the RC car's steering moves no base coordinate, and fitting its
        round-off gave y ~ 1e15). On ``N`` each node is projected onto ``N`` and ``d`` is
        ``difference(q_0, q_goal)`` of the ambient space."""
        system, bvp, h = self.system, self.bvp, self.h
        nq = system.nq
        free = bvp.free_velocities
        q0, qT = bvp.start[:nq], bvp.goal[:nq]
        d = np.where(free, 0.0, system.difference(q0, qT))
        s = self.t / bvp.T
        path = [s_j * d + (0.0 if bend is None else np.sin(np.pi * s_j) * np.where(free, 0.0, bend)) for s_j in s]
        Q, fits = [q0], []
        for j in range(self.M):
            w = path[j + 1] - path[j]
            rho = system.basis(Q[j])
            y = np.linalg.lstsq(rho[~free], w[~free] / h, rcond=1e-10)[0]
            w[free] = h * (rho @ y)[free]
            Q.append(
                system.integrate(Q[j], w)
                if self.on_manifold is None
                else self.on_manifold.project(system.integrate(Q[j], w))
            )
            fits.append(y)
        fits = np.array(fits)
        Y = (
            np.vstack([bvp.start[nq:], 0.5 * (fits[:-1] + fits[1:]), bvp.goal[nq:]])
            if self.M > 1
            else np.vstack([bvp.start[nq:], bvp.goal[nq:]])
        )
        return self._from_states(np.array(Q), Y, np.zeros((self.M, system.m)))

    def _from_states(self, Q, Y, U):
        system = self.system
        if self.on_manifold is not None:
            W = self.on_manifold.unknowns_between(Q, Y)
        else:
            W = np.array([system.difference(Q[j], Q[j + 1]) for j in range(self.M)])
        return self._pack(q=Q.T, y=Y.T, w=W.T, u=U.T)

    def guess_from(self, guess):
        """The unknowns from a guess: a Trajectory on any grid (``q``, ``y`` interpolated in
        time; its ``controls()`` too where it has ``m`` columns), or ``x`` itself."""
        system = self.system
        if isinstance(guess, np.ndarray) and guess.shape == self._lbx.shape:
            return guess
        t, q, y = getattr(guess, "t", None), getattr(guess, "q", None), getattr(guess, "y", None)
        if t is None or q is None or y is None:
            raise GeomechInputError(
                f"guess must be a trajectory (t, q, y) or a solution of this problem, got {type(guess).__name__}"
            )
        t, q, y = np.asarray(t, float), np.asarray(q, float), np.asarray(y, float)
        if q.shape[1:] != (system.nq,) or y.shape[1:] != (system.k,) or t.shape != (q.shape[0],):
            raise GeomechInputError(
                f"guess: a trajectory of '{system.name}' has q (M, {system.nq}) and y (M, "
                f"{system.k}), got q {q.shape}, y {y.shape}"
            )
        s = self.t * (t[-1] / self.bvp.T)
        Q = np.array([_interpolate(system, t, q, si) for si in s])
        if self.on_manifold is not None:
            Q = np.array([self.on_manifold.project(qj) for qj in Q])
        Y = np.stack([np.interp(s, t, y[:, i]) for i in range(system.k)], axis=1)
        U = np.zeros((self.M, system.m))
        u = guess.controls() if hasattr(guess, "controls") else None
        if u is not None and np.ndim(u) == 2 and u.shape[1] == system.m:
            tu = t[: u.shape[0]] if u.shape[0] == t.size else 0.5 * (t[:-1] + t[1:])
            mid = 0.5 * (s[:-1] + s[1:])
            U = np.stack([np.interp(mid, tu, u[:, i]) for i in range(system.m)], axis=1)
        return self._from_states(Q, Y, U)

    # -- solving ------------------------------------------------------------------------
    def solve(self, x0):
        """IPOPT from the unknowns ``x0``: ``(x, stats, seconds, pushing)``, ``pushing`` the
        descriptions of the bounds whose multipliers at IPOPT's last iterate do not vanish (the
        bounds that hold the solution, or a failed iterate, where it is)."""
        if self.backend == "auto" and not self.compiled:  # the library a background compile left meanwhile
            loaded = nlp_library.load(self.key, self._solver_options)
            if loaded is not None:
                self.solver, self.compiled = loaded, True
        clock = time.perf_counter()
        out = self.solver(x0=x0, p=self._p, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg)
        seconds = time.perf_counter() - clock
        if self.backend == "auto" and not self.compiled and nlp_library.worth_compiling(self.key, seconds):
            try:
                nlp_library.build(self.solver, self._oracle, self.key, background=True)
            except CompilerUnavailable:
                pass  # the virtual machine goes on
        x, stats = np.array(out["x"]).ravel(), self.solver.stats()
        lam_x = np.array(out["lam_x"]).ravel()
        self.last_costates = self._costates(lam_x)
        return x, stats, seconds, self._pushing(lam_x, np.array(out["lam_g"]).ravel())

    def _costates(self, lam_x):
        """``(mu, p_y)(0)`` ``(N,)`` from the multipliers of the fixed start ``(q_0, y_0)``:
        ``mu = T(q_0)^T lambda_q``, ``p_y = lambda_y`` (``T = d(q (+) w)/dw`` at 0): the costates of
        the lifted midpoint's discrete extremal (docs/math.md, section 13)."""
        system = self.system
        if self.on_manifold is not None:  # the chart of N: mu = dpsi_q0(0)^T lambda_q (n,)
            T = self.on_manifold.start_tangent(self.bvp.start[: system.nq])
        else:
            if getattr(self, "_tangent_fn", None) is None:
                q = ca.SX.sym("q", system.nq)
                T = ca.SX.eye(system.nq) if system.space.vector_space else system.space.tangent_expr(q)
                self._tangent_fn = ca.Function("T", [q], [T])
            T = np.array(self._tangent_fn(self.bvp.start[: system.nq]))
        return np.concatenate([T.T @ self._unpack(lam_x, "q")[:, 0], self._unpack(lam_x, "y")[:, 0]])

    def infeasibility(self, x) -> float:
        """The largest violation of the NLP's constraints (equations and speed bounds) at ``x``."""
        g = np.array(self._g_fn(x, self._p)).ravel()
        return float(max(np.max(self._lbg - g, initial=0.0), np.max(g - self._ubg, initial=0.0)))

    def _pushing(self, lam_x, lam_g):
        limits = self.system.limits
        lam_q, lam_u = np.abs(self._unpack(lam_x, "q"))[:, 1:], np.abs(self._unpack(lam_x, "u"))
        scale = 1e-6 * max(1.0, float(np.abs(lam_x).max(initial=0.0)), float(np.abs(lam_g).max(initial=0.0)))
        names = [b.describe() for b in limits.of("control") if lam_u[b.index].max() > scale]
        names += [b.describe() for b in limits.of("position") if lam_q[b.index].max() > scale]
        speeds = limits.of("velocity")
        if speeds:
            lam_v = np.abs(lam_g[self._n_equations :]).reshape(len(speeds), -1, order="F")
            names += [b.describe() for b, lam in zip(speeds, lam_v) if lam.max() > scale]
        return names

    def nodes(self, x):
        """``(Q (M+1, nq), Y (M+1, k), U (M, m), W (M, nv))`` of the unknowns ``x`` (on ``N``: ``W``
        ``(M, n + k)``, the steps' base points)."""
        return (self._unpack(x, "q").T, self._unpack(x, "y").T, self._unpack(x, "u").T, self._unpack(x, "w").T)

    def trajectory(self, x):
        """The forced midpoint run with the inputs of ``x`` from the start, each step's Newton
        started at ``x``'s values (see the module docstring): a SimulatedTrajectory."""
        return self.replay(x)[0]

    def replay(self, x):
        """``(trajectory, (q_mid (M, nq), y_mid (M, k)), failure)``: :meth:`trajectory`, the steps'
        midpoints (the forced midpoint map's base points, at which the cost's midpoint rule is
        taken) and None; where a step's Newton fails (from ``x``'s values and from the step's own
        guess: a failed IPOPT iterate far from the equations) the NLP's own nodes and midpoints and
        the failure's description."""
        from .forced import _solve

        system = self.system
        Q, Y, U, W = self.nodes(x)
        ((kernel, _),) = forced_kernels(system, "midpoint")
        X = np.empty((self.M + 1, system.nq + system.k))
        X[0] = self.bvp.start
        iterations = np.zeros(self.M, dtype=int)
        bases = np.empty((self.M, kernel.nw))
        for j in range(self.M):
            # the chart midpoint's unknowns: the base point in the chart at q_j, (w / 2, y_mid) on a
            # group, the NLP's own (b, y_mid) on N
            start = W[j] if self.on_manifold is not None else np.concatenate([0.5 * W[j], 0.5 * (Y[j] + Y[j + 1])])
            try:
                bases[j], iterations[j] = _solve(kernel, X[j], U[j], self.h, 1e-15, 50, start)
            except NewtonFailure:
                try:
                    bases[j], iterations[j] = _solve(kernel, X[j], U[j], self.h, 1e-15, 50)
                except NewtonFailure as failure:
                    return (
                        *self._nodes_trajectory(x),
                        f"the replay of the solved inputs failed at step {j} ({failure})",
                    )
            X[j + 1] = np.array(kernel.output(bases[j], X[j], U[j], self.h)).ravel()
        trajectory = SimulatedTrajectory(
            _States(system), self.t.copy(), X, "midpoint", iterations, 0.0, suspect_steps=None, u=U.copy()
        )
        if self.on_manifold is not None:
            midpoints = self.on_manifold.midpoint_fn().map(self.M)(X[:-1, : system.nq].T, bases.T)
            return trajectory, tuple(np.array(v).T for v in midpoints), None
        return trajectory, (_midpoints(system, trajectory.q), 0.5 * (trajectory.y[:-1] + trajectory.y[1:])), None

    def _nodes_trajectory(self, x):
        """``(trajectory, midpoints)`` of the NLP's own nodes of ``x`` (see :meth:`replay`)."""
        system = self.system
        Q, Y, U, W = self.nodes(x)
        trajectory = SimulatedTrajectory(
            _States(system),
            self.t.copy(),
            np.hstack([Q, Y]),
            "midpoint",
            np.zeros(self.M, dtype=int),
            0.0,
            suspect_steps=None,
            u=U.copy(),
        )
        if self.on_manifold is not None:
            return trajectory, tuple(np.array(v).T for v in self.on_manifold.midpoint_fn().map(self.M)(Q[:-1].T, W.T))
        return trajectory, (_midpoints(system, Q), 0.5 * (Y[:-1] + Y[1:]))

    def residual(self, trajectory):
        """The inf-norm of ``(difference(q_goal, q_M), y_M - y_goal)`` (free joints' entries left out;
        on ``N`` the coordinates of ``q_M`` in the chart of ``N`` at the goal)."""
        system, bvp = self.system, self.bvp
        if self.on_manifold is not None:
            steps = self.on_manifold
            d = np.array(steps.goal_miss(bvp.goal[: system.nq], trajectory.q[-1])).ravel()[steps.kept_goal_entries(bvp)]
        else:
            d = system.difference(bvp.goal[: system.nq], trajectory.q[-1])[~bvp.free_velocities]
        return float(max(np.abs(d).max(initial=0.0), np.abs(trajectory.y[-1] - bvp.goal[system.nq :]).max()))


def _free_configuration(bvp):
    """``(nq,)`` mask of the configuration entries of free joints (not checked against bounds)."""
    mask = np.zeros(bvp.system.nq, dtype=bool)
    for joint in bvp.system.robot.joints:
        if joint.name in bvp.free:
            mask[joint.idx_q : joint.idx_q + joint.nq] = True
    return mask


def _interpolate(system, t, q, s):
    """``q`` at time ``s`` on the geodesic between the samples around it."""
    i = int(np.clip(np.searchsorted(t, s) - 1, 0, t.size - 2))
    lam = 0.0 if t[i + 1] == t[i] else (s - t[i]) / (t[i + 1] - t[i])
    return system.integrate(q[i], lam * system.difference(q[i], q[i + 1]))


#: amplitude (in the chart, per unit of the basis direction) of the bent guesses tried when IPOPT
#: fails from the straight one (a sideways move between mirror-image optima)
GUESS_BUMP = 0.5


def solve_direct(bvp, h, guess=None, ipopt_options=None, backend="auto", base_limits=None):
    """Solve ``bvp`` by the transcription of the module docstring with step ``h``:
    a :class:`~geomech.solution.TranscriptionSolution`.

    ``guess``: a trajectory (``t``, ``q``, ``y``; its ``controls()`` if it has ``m`` columns), a
    Solution, or None: the start-to-goal interpolation and the same bent by
    ``GUESS_BUMP sin(pi t / T)`` along each direction of the basis of ``D`` at the start, both
    ways, tried in turn until IPOPT succeeds; the bent ones first where the displacement to the
    goal lies mostly outside ``D`` (a sideways parking move, whose straight line IPOPT finds
    infeasible). The NLP is built once per problem, step and options and kept on ``bvp``;
    ``backend`` as for :class:`Transcription` (the compiled library where it pays); ``base_limits``:
    a planner's limits on a planar base, ``{"max_speed": m/s, "max_yaw_rate": rad/s,
    "turning_radius": m, "max_acceleration": m/s^2}`` (any of them), constraints of the NLP at
    every node (:meth:`Transcription._base_constraints`).
    """
    clock = time.perf_counter()
    cache = bvp.__dict__.setdefault("_transcriptions", {})
    key = (
        float(h),
        tuple(sorted((dict(ipopt_options or {})).items())),
        backend,
        tuple(sorted((base_limits or {}).items())),
    )
    built = key in cache
    if not built:
        cache[key] = Transcription(bvp, h, ipopt_options, backend, base_limits)
    problem = cache[key]
    system = problem.system
    if guess is not None:
        guesses = [problem.guess_from(getattr(guess, "trajectory", guess))]
    else:
        q0 = bvp.start[: system.nq]
        rho = system.basis(q0)
        bends = [
            s * GUESS_BUMP * rho[:, i] / max(np.linalg.norm(rho[:, i]), 1e-300)
            for i in range(system.k)
            for s in (1.0, -1.0)
        ]
        d = np.where(bvp.free_velocities, 0.0, system.difference(q0, bvp.goal[: system.nq]))
        sideways = np.linalg.norm(d - system.project_velocity(q0, d)) > 0.5 * np.linalg.norm(d)
        bends = bends + [None] if sideways else [None] + bends
        guesses = (problem.straight_guess(b) for b in bends)
    iterations, tried, best, pushed = 0, 0, None, {}
    for x0 in guesses:
        attempt = problem.solve(x0) + (problem.last_costates,)
        iterations += int(attempt[1].get("iter_count", 0))
        tried += 1
        if attempt[1].get("success", False):
            best = attempt
            break
        for name in attempt[3]:
            pushed[name] = pushed.get(name, 0) + 1
        if best is None or problem.infeasibility(attempt[0]) < problem.infeasibility(best[0]):
            best = attempt  # of failed attempts, the nearest to feasible
    x, stats, _, _, p0 = best
    status = str(stats.get("return_status", "unknown"))
    trajectory, (qm, ym), broken = problem.replay(x)
    residual = problem.residual(trajectory)
    v = trajectory.velocities()
    violation = system.limits.violations(trajectory.q, v, trajectory.u)[1]
    active = system.limits.active(trajectory.q, v, trajectory.u, ACTIVE_TOLERANCE)
    if problem.base_limits:
        base_violation, base_active = base_report(system, trajectory, problem.h, problem.base_limits)
        violation, active = max(violation, base_violation), active + base_active
    Q, Y, _, _ = problem.nodes(x)
    cost = float(problem.h * np.sum(np.array(bvp.ocp.cost_fn.map(problem.M)(qm.T, ym.T, trajectory.u.T))))
    scale = max(1.0, float(np.abs(bvp.goal).max()))
    tolerance = 1e-6 * max(1.0, max((max(abs(b.lower), abs(b.upper)) for b in system.limits.bounds), default=1.0))
    success = (
        bool(stats.get("success", False))
        and residual <= FEASIBILITY_TOLERANCE * scale
        and violation <= tolerance
        and broken is None
    )
    if success:
        message = f"success: IPOPT {status} in {iterations} iterations"
    else:
        message = (
            f"FAILED: IPOPT {status} ({iterations} iterations, {tried} guess{'es' if tried > 1 else ''}); "
            f"goal missed by {residual:.2e}, bounds broken by {violation:.2e}"
        )
        if pushed:
            ranked = sorted(pushed, key=lambda name: -pushed[name])
            message += (
                f"; the bounds that held IPOPT's iterates back (multipliers not zero; attempts of {tried}): "
                + "; ".join(f"{name} ({pushed[name]})" for name in ranked)
            )
        if broken is not None:
            message += f"; {broken}: the trajectory is the NLP's nodes"
    if tried > 1 and success:
        message += f" (from guess {tried} of the {tried} tried)"
    solution = TranscriptionSolution(
        bvp=bvp,
        method="midpoint",
        h=problem.h,
        success=success,
        message=message,
        trajectory=trajectory,
        u=trajectory.u,
        cost=cost,
        residual=residual,
        iterations=iterations,
        seconds=time.perf_counter() - clock,
        p0=p0,
        build_seconds=0.0 if built else problem.build_seconds,
        extra={
            "ipopt": dict(stats),
            "x": x,
            "nlp_states_deviation": float(max(np.abs(trajectory.q - Q).max(), np.abs(trajectory.y - Y).max())),
        },
    )
    solution.__dict__["_bound_report"] = (violation, active)
    return solution
