"""The configuration manifold ``N = {q : g(q) = 0}`` of holonomic constraints, and its charts.

Holonomic rows ``g(q)`` ``(h,)`` (a wheel's contact height, a steering linkage, a user's
expression) cut ``N`` out of the configuration space ``Q``. Their differential with respect to
Pinocchio's velocity ``v``, ``dg(q) = d/dw g(q (+) w)`` at ``w = 0`` ``(h, nv)``, is stacked under the
velocity constraints, so that ``D = ker [dg; A]`` lies in the tangent space of ``N``.

**Samples and rows.** Every rank check runs at configurations *on* ``N``: random configurations
are projected onto ``N`` (Gauss-Newton with minimum-norm steps in velocity coordinates), and a
holonomic row is dropped (and named) when its differential depends on the rows kept before it at
every such sample, as velocity rows are. Rows may be dependent only on ``N`` (a car's front wheels'
sideways rows, given the Ackermann linkage): they are found because the checks run there.

**The chart** (coordinate partitioning). Velocity coordinates are split into ``n = nv - h``
independent and ``h`` dependent ones by a column-pivoted QR factorisation of ``dg``: ``E_I``
``(nv, n)`` and ``E_D`` ``(nv, h)``, columns of the identity. The split is made at the reference
configuration and at every sample; a chart centred at ``c`` uses the reference's split unless
another candidate's pivot block ``dg(c) E_D`` has a determinant more than twice as large there
(a body that rolls as the root, a disk, turns its dependent direction across the axes). At any
centre ``c`` on ``N``::

    psi_c(u) = c (+) W(u),   W(u) = E_I u + E_D s(u),   g(psi_c(u)) = 0          u in R^n

with ``s(u)`` ``(h,)`` by Newton from the linear predictor ``s = S_c u``, a fixed number of iterations
unrolled in the expression (so every derivative is exact automatic differentiation; the final
residual is checked numerically where it matters). Its inverse is explicit,
``u = E_I^T difference(c, q)``. With ``Jr = Jr(c, W)``, ``p = psi_c(u)``::

    dpsi/du   = Jr (E_I + E_D S(u)),   S(u) = -(dg(p) Jr E_D)^-1 dg(p) Jr E_I      (nv, n)
    u_dot     = E_I^T Jr^-1 v                    (a tangent vector v of N at p)
    rho~(u)   = E_I^T Jr^-1 rho(p)               (n, k)

and a covector ``mu`` at ``p`` (the costate of ``u'`` in the chart centred at ``p``) has the
coordinates ``mu = T(u)^T p_u`` with ``T(u) = E_I^T Jr^-1 (E_I + E_D S_p)``, ``S_p = S`` at ``Jr = I``.
Without holonomic rows ``E_I = I`` and this is the retraction chart ``q (+) w`` of the group.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from .errors import ConstraintError, GeomechWarning

#: |g|_inf below which a configuration is on N (relative to max(1, |q|_inf))
RESIDUAL_TOLERANCE = 1e-13
#: distance (velocity coordinates: m, rad) beyond which a given configuration is refused, not projected
CONFIGURATION_TOLERANCE = 1e-3
#: Newton iterations of the chart's dependent coordinates s(u), unrolled in the expressions
CHART_ITERATIONS = 4
#: Newton iterations of the charts inside a discretization map (see system.map_chart)
MAP_ITERATIONS = 1
_PROJECTION_ITERATIONS = 60
_RANK_TOLERANCE = 1e-9


def holonomic_rows(robot, constraints):
    """``(names, g)`` of every constraint's holonomic rows, ``g`` an SX ``(h,)`` in ``robot.q``."""
    names, rows = [], []
    for con in constraints:
        row_names, g = con.holonomic(robot)
        names += row_names
        rows += [g[i] for i in range(len(row_names))]
    return names, (ca.vertcat(*rows) if rows else ca.SX.zeros(0, 1))


def _rank(A):
    if A.size == 0:
        return 0
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > _RANK_TOLERANCE * max(1.0, s[0])))


class ConfigurationManifold:
    """``N = {g = 0}`` with its rows ``g`` ``(h,)``, their differential ``dg`` ``(h, nv)``, the
    projection onto ``N`` and the coordinate partition of its charts.

    Built from the rows of the constraints (:func:`holonomic_rows`) and random configurations:
    those are projected onto ``N`` (:attr:`samples`), dependent rows are dropped as
    ``on_redundant`` says (``"warn"``, ``"drop"``, ``"error"``), and the partition is chosen at
    :attr:`reference`, the projection of ``reference`` (default: the neutral configuration).
    """

    def __init__(self, robot, names, g, samples, on_redundant="warn", reference=None, rng=None):
        self.robot, self.space = robot, robot.space
        q = robot.q
        T = self.space.tangent_expr(q) if not self.space.vector_space else ca.SX.eye(robot.nq)
        self._set_rows(names, g, T)
        rng = np.random.default_rng(0) if rng is None else rng
        start = self.space.neutral() if reference is None else robot.check_configuration(reference, "basis_reference")
        self.reference = self._project_or_fail(
            start, "the reference configuration" if reference is not None else "the neutral configuration"
        )
        self.samples = self._samples_on_manifold(samples, rng)
        kept, dropped = [], []
        values = [self.differential(qs) for qs in self.samples]
        for i in range(len(names)):
            trial = kept + [i]
            (kept if any(_rank(D[trial, :]) == len(trial) for D in values) else dropped).append(i)
        if dropped:
            message = (
                f"holonomic rows {[names[i] for i in dropped]} are dependent on the rows "
                f"{[names[i] for i in kept]} at every sampled configuration on N"
            )
            if on_redundant == "error":
                raise ConstraintError(message + "; remove them (or pass on_redundant='warn' to drop them)")
            if on_redundant == "warn":
                warnings.warn(
                    message + "; keeping the independent rows and dropping these", GeomechWarning, stacklevel=4
                )
            self._set_rows([names[i] for i in kept], ca.vertcat(*[g[i] for i in kept]), T)
        if self.h >= robot.nv:
            raise ConstraintError(
                f"the {self.h} independent holonomic rows {self.names} leave no motion in an "
                f"nv = {robot.nv} configuration space"
            )
        self.independent, self.dependent = self._partition(self.reference)
        self.partitions = [(self.independent, self.dependent)]
        for qs in self.samples:
            try:
                candidate = self._partition(qs)
            except ConstraintError:
                continue
            if candidate not in self.partitions:
                self.partitions.append(candidate)

    def _set_rows(self, names, g, T):
        q = self.robot.q
        self.names, self.g = list(names), g
        self.h = len(self.names)
        self.dg = ca.jacobian(g, q) @ T
        self._fn = ca.Function("g", [q], [g, self.dg], ["q"], ["g", "dg"])

    # -- numbers ------------------------------------------------------------------------
    def residual(self, q) -> np.ndarray:
        """``g(q)`` ``(h,)``."""
        return np.array(self._fn(q)[0]).ravel()

    def differential(self, q) -> np.ndarray:
        """``dg(q)`` ``(h, nv)`` (w.r.t. the velocity ``v``)."""
        return np.array(self._fn(q)[1])

    def _newton(self, q):
        """Gauss-Newton with minimum-norm steps ``w = -dg^+ g``, ``q <- q (+) w``, halving a step
        that does not decrease ``|g|``: ``(q, converged)``."""
        scale = max(1.0, float(np.max(np.abs(q))))
        r = self.residual(q)
        for _ in range(_PROJECTION_ITERATIONS):
            size = float(np.max(np.abs(r), initial=0.0))
            if not np.isfinite(size):
                return q, False
            if size <= RESIDUAL_TOLERANCE * scale:
                return q, True
            D = self.differential(q)
            if not np.all(np.isfinite(D)):
                return q, False
            w = -np.linalg.lstsq(D, r, rcond=None)[0]
            for _ in range(30):
                trial = self.space.integrate(q, w)
                r_trial = self.residual(trial)
                if np.max(np.abs(r_trial)) < size or np.max(np.abs(w)) < 1e-15:
                    break
                w = w / 2
            q, r = trial, r_trial
        size = float(np.max(np.abs(r), initial=0.0))
        return q, bool(size <= 1e3 * RESIDUAL_TOLERANCE * scale)

    def _project_or_fail(self, q, what):
        projected, ok = self._newton(np.asarray(q, dtype=float))
        if not ok:
            r = self.residual(projected)
            raise ConstraintError(
                f"g not satisfiable near {what} q = {np.round(q, 6).tolist()}: Gauss-Newton on the holonomic rows "
                f"{self.names} stopped at |g| = {np.max(np.abs(r)):.3e}; check the rows (a wheel that cannot reach "
                "the ground, two rows that contradict each other) or start from a configuration that satisfies them"
            )
        return projected

    def _samples_on_manifold(self, samples, rng):
        """The projections of ``samples`` that converge, completed by projected perturbations of
        the reference up to the same number."""
        out = []
        for qs in samples:
            projected, ok = self._newton(np.asarray(qs, dtype=float))
            if ok and np.all(np.isfinite(self.differential(projected))):
                out.append(projected)
        tries = 0
        while len(out) < max(len(samples), 1) and tries < 10 * max(len(samples), 1):
            tries += 1
            w = 0.3 * rng.standard_normal(self.robot.nv)
            projected, ok = self._newton(self.space.integrate(self.reference, w))
            if ok and np.all(np.isfinite(self.differential(projected))):
                out.append(projected)
        return out or [self.reference]

    def project(self, q, name: str = "q", tol: float = CONFIGURATION_TOLERANCE):
        """``(q_N, distance)``: the projection of ``q`` ``(nq,)`` onto ``N`` (Gauss-Newton,
        minimum-norm steps) and ``|difference(q, q_N)|`` (m and rad). A projection farther than
        ``tol`` is refused (a ConstraintError naming the rows and the distance), and one farther
        than ``1e-9`` is reported as a :class:`GeomechWarning`."""
        q = self.robot.check_configuration(q, name)
        projected, ok = self._newton(q)
        r = self.residual(projected)
        if not ok:
            raise ConstraintError(
                f"g not satisfiable near the given {name} = {np.round(q, 6).tolist()}: the holonomic rows {self.names} "
                f"keep |g| = {np.max(np.abs(r)):.3e} after Gauss-Newton; give a configuration on N (or near it)"
            )
        distance = float(np.linalg.norm(self.space.difference(q, projected)))
        if distance > tol:
            worst = self.names[int(np.argmax(np.abs(self.residual(q))))]
            raise ConstraintError(
                f"{name} = {np.round(q, 6).tolist()} is {distance:.3e} (m, rad) from the configuration manifold "
                f"N = {{g = 0}} (|g(q)| = {np.max(np.abs(self.residual(q))):.3e}, worst row {worst!r}), above the "
                f"tolerance {tol:g}; give a configuration that satisfies the holonomic constraints, or project it "
                "with system.project_configuration(q, tol=...)"
            )
        if distance > 1e-9:
            warnings.warn(
                f"{name} is {distance:.2e} (m, rad) off N = {{g = 0}}; using its projection onto N",
                GeomechWarning,
                stacklevel=3,
            )
        return projected, distance

    # -- the partition ------------------------------------------------------------------
    def _partition(self, q):
        """``(independent, dependent)`` velocity indices by a column-pivoted QR of ``dg(q)``."""
        import scipy.linalg

        D = self.differential(q)
        _, R, pivots = scipy.linalg.qr(D, pivoting=True)
        diagonal = np.abs(np.diag(R))
        if diagonal.size < self.h or diagonal[-1] <= _RANK_TOLERANCE * max(1.0, diagonal[0]):
            raise ConstraintError(
                f"the holonomic rows {self.names} have a rank-deficient differential at the "
                f"reference configuration q = {np.round(q, 6).tolist()}: pass basis_reference=... "
                "(a regular configuration on N)"
            )
        dependent = sorted(int(i) for i in pivots[: self.h])
        independent = [i for i in range(self.robot.nv) if i not in dependent]
        return independent, dependent

    def velocity_names(self):
        """``(independent, dependent)``: a name per velocity coordinate of each kind."""
        names = []
        for j in self.robot.joints:
            names += [j.name] if j.nv == 1 else [f"{j.name}.{s}" for s in _VELOCITY_SUFFIXES[j.kind]]
        return [names[i] for i in self.independent], [names[i] for i in self.dependent]


_VELOCITY_SUFFIXES = {
    "planar": ("vx", "vy", "wz"),
    "spherical": ("wx", "wy", "wz"),
    "free_flyer": ("vx", "vy", "vz", "wx", "wy", "wz"),
}


class ManifoldChart:
    """The chart ``psi_c(u)`` of ``N`` centred at ``c`` (module docstring), as casadi
    expressions of the symbols ``c`` ``(nq,)`` and ``u`` ``(n,)``.

    Attributes (SX): ``W`` ``(nv,)``, ``psi`` ``(nq,)``, ``tangent = dpsi/du`` ``(nv, n)``,
    ``to_chart = E_I^T Jr^-1`` ``(n, nv)``, ``costate = T(u)`` ``(n, n)``, ``rho`` ``(n, k)``
    (:meth:`basis`). ``E_I`` ``(nv, n)``, ``E_D`` ``(nv, h)`` (numpy): the reference's split;
    ``split_fn``: ``c -> (E_I, E_D)``, the split of the chart centred at ``c``. ``residual_fn``:
    ``(c, u) -> g(psi_c(u))``, to check the unrolled Newton numerically.
    """

    def __init__(self, system, iterations: int = CHART_ITERATIONS):
        robot, space = system.robot, system.space
        nv = robot.nv
        manifold = system.manifold
        eye = np.eye(nv)
        independent = list(range(nv)) if manifold is None else manifold.independent
        dependent = [] if manifold is None else manifold.dependent
        self.E_I, self.E_D = eye[:, independent], eye[:, dependent]
        self.n, self.h = len(independent), len(dependent)
        self.c = c = ca.SX.sym("c", robot.nq)
        self.u = u = ca.SX.sym("u", self.n)
        E_I, E_D = ca.DM(self.E_I), ca.DM(self.E_D)
        e = ca.DM(space.neutral())  # Jr does not depend on the centre
        integrate = (lambda a, b: a + b) if space.vector_space else space.integrate_expr  # noqa: E731
        if space.vector_space:
            jr, jr_inv = (lambda w: ca.SX.eye(nv)), (lambda w: ca.SX.eye(nv))  # noqa: E731
        else:
            jr, jr_inv = (lambda w: space.jr_expr(e, w)), (lambda w: space.jr_inverse_expr(e, w))  # noqa: E731
        if self.h:
            fn = manifold._fn
            dg_c = fn(c)[1]
            E_I, E_D = self._split(dg_c, manifold.partitions)
            s = -ca.solve(dg_c @ E_D, dg_c @ E_I) @ u  # the linear predictor
            for _ in range(iterations):
                W = E_I @ u + E_D @ s
                g_p, dg_p = fn(integrate(c, W))
                s = s - ca.solve(dg_p @ jr(W) @ E_D, g_p)
            self.W = E_I @ u + E_D @ s
            self.psi = integrate(c, self.W)
            Jr = jr(self.W)
            dg_p = fn(self.psi)[1]
            S = -ca.solve(dg_p @ Jr @ E_D, dg_p @ Jr @ E_I)
            E_Ip, E_Dp = self._split(dg_p, manifold.partitions)  # the chart centred at psi_c(u)
            S_p = -ca.solve(dg_p @ E_Dp, dg_p @ E_Ip)
            self.residual_fn = ca.Function("chart_residual", [c, u], [fn(self.psi)[0]])
        else:
            self.W = u
            self.psi = integrate(c, u)
            Jr = jr(u)
            S = S_p = ca.SX.zeros(0, self.n)
            E_Ip, E_Dp = E_I, E_D
            self.residual_fn = None
        self.split_fn = ca.Function("split", [c], [E_I, E_D] if self.h else [ca.SX(E_I), ca.SX(E_D)])
        self.to_chart = E_I.T @ jr_inv(self.W)
        self.tangent = Jr @ (E_I + E_D @ S)
        self.costate = self.to_chart @ (E_Ip + E_Dp @ S_p)
        self._system = system
        self.psi_fn = ca.Function("psi", [c, u], [self.psi], ["c", "u"], ["psi"])
        self.tangent_fn = ca.Function("dpsi", [c, u], [self.tangent], ["c", "u"], ["dpsi"])
        self.costate_fn = ca.Function("T", [c, u], [self.costate], ["c", "u"], ["T"])
        qs = ca.SX.sym("q", robot.nq)
        self.coordinates_fn = ca.Function(
            "chart_coordinates", [c, qs], [E_I.T @ space.difference_expr(c, qs)], ["c", "q"], ["u"]
        )

    @staticmethod
    def _split(dg, partitions):
        """``(E_I, E_D)`` of the chart centred where the differential is ``dg`` ``(h, nv)``: the
        first (reference) partition unless another's pivot block has a determinant more than
        twice as large, as SX (piecewise constant)."""
        nv = dg.shape[1]
        eye = np.eye(nv)
        blocks = [(ca.DM(eye[:, i]), ca.DM(eye[:, d])) for i, d in partitions]
        if len(blocks) == 1:
            return blocks[0]
        scores = [ca.fabs(ca.det(dg @ E_D)) for _, E_D in blocks]
        best, value = ca.SX(0), 2 * scores[0]
        for j in range(1, len(blocks)):
            better = scores[j] > value
            best, value = ca.if_else(better, j, best), ca.if_else(better, scores[j], value)
        E_I = sum(
            (ca.if_else(best == j, 1, 0) * blocks[j][0] for j in range(len(blocks))), ca.SX.zeros(nv, nv - dg.shape[0])
        )
        E_D = sum(
            (ca.if_else(best == j, 1, 0) * blocks[j][1] for j in range(len(blocks))), ca.SX.zeros(nv, dg.shape[0])
        )
        return E_I, E_D

    def at(self, expr_of_q):
        """An expression of ``robot.q`` evaluated at ``psi_c(u)`` (a function of ``c``, ``u``)."""
        return ca.substitute(expr_of_q, self._system.robot.q, self.psi)

    def basis(self):
        """``rho~(u) = E_I^T Jr^-1 rho(psi_c(u))`` ``(n, k)``."""
        return self.to_chart @ self.at(self._system.distribution.rho)

    def coordinates(self, c, q) -> np.ndarray:
        """``u = E_I^T difference(c, q)`` ``(n,)``: the chart coordinates of ``q`` in the chart at ``c``."""
        return np.array(self.coordinates_fn(c, q)).ravel()


def discrete_constraint_fn(system, iterations: int = CHART_ITERATIONS):
    """``(q0, q1) -> phi_d`` ``(c - h,)``: the discrete velocity constraint of a step on ``N``, with
    the midpoint of the step in the charts of ``N``: the ``m = psi_q0(x)`` whose chart has the two
    end points at opposite coordinates, ``u0 = -u1`` with ``u_i = E_I^T difference(m, q_i)``
    (``iterations`` Newton steps from ``x = u/2``, ``u`` the coordinates of ``q1`` in the chart at
    ``q0``), and ``phi_d = A(m) dpsi_m(0) (u1 - u0)``, ``A`` the velocity rows (the holonomic rows
    are kept by ``g(q_k) = 0`` itself). The midpoint maps make it zero to round-off: their step
    is ``u1 - u0 = h rho~(0) y`` in the chart at the base point ``m``. On a Lie group without
    holonomic rows this is ``A~(w/2) w`` (``m = q0 (+) w/2``)."""
    chart = system.chart
    nq, n = system.nq, system.n
    q0, q1 = ca.SX.sym("q0", nq), ca.SX.sym("q1", nq)
    x, xs = chart.coordinates_fn(q0, q1) / 2, ca.SX.sym("x", n)
    m = chart.psi_fn(q0, xs)
    r = chart.coordinates_fn(m, q0) + chart.coordinates_fn(m, q1)
    step = ca.Function("midpoint_newton", [xs, q0, q1], [xs - ca.solve(ca.jacobian(r, xs), r)])
    for _ in range(iterations):
        x = step(x, q0, q1)
    m = chart.psi_fn(q0, x)
    A = ca.Function("A", [system.robot.q], [system.distribution.A[system.h :, :]])
    phi = A(m) @ chart.tangent_fn(m, ca.DM.zeros(n)) @ (chart.coordinates_fn(m, q1) - chart.coordinates_fn(m, q0))
    return ca.Function("phi_d", [ca.vertcat(q0, q1)], [phi])
