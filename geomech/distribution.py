"""The constraint distribution ``D = ker A(q)``: its basis, coefficient map and projector.

With ``G = M(q)`` the kinetic metric, ``A(q)`` the ``(c, n)`` constraint matrix and ``rho(q)``
an ``(n, k)`` basis of ``ker A``::

    G_D(q) = rho^T G rho                   (k, k)   metric restricted to D
    Pi(q)  = G_D^{-1} rho^T G              (k, n)   coefficients of the G-orthogonal projection
    P(q)   = rho Pi                        (n, n)   G-orthogonal projector onto D

so that ``Pi rho = I_k``, ``P^2 = P``, ``G P = P^T G``, ``P rho = rho`` and ``A P = 0``.
Adapted coordinates on ``D``: ``v = rho(q) y``, ``y = Pi(q) v``.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from .constraints import Constraint, as_sx_matrix, call_user
from .errors import BasisError, ConstraintError, GeomechWarning, symbolic_memory
from .hamel import spd_solver

#: relative singular-value threshold under which rows / bases count as dependent
RANK_TOLERANCE = 1e-9
#: condition number of G_D above which a basis counts as degenerate
DEGENERACY_CONDITION = 1e12


def _rank(A: np.ndarray) -> int:
    if A.size == 0:
        return 0
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > RANK_TOLERANCE * max(1.0, s[0])))


def assemble_constraints(robot, constraints, samples, on_redundant="warn", leading=None):
    """Stack the rows of ``constraints`` and keep an independent subset.

    ``leading``: ``(names, rows)`` (an SX ``(h, n)``) kept first and always, the differentials of
    the holonomic rows (:mod:`geomech.manifold`); the samples then lie on their manifold.

    A row is dropped when, at every sample configuration, it lies in the span of the rows kept
    before it (two wheels on one axle repeat the same lateral constraint; a rolling constraint's
    row can vanish identically). ``on_redundant``: ``"warn"`` (drop, and say which rows were
    dropped, as a :class:`GeomechWarning`), ``"drop"`` (silently) or ``"error"`` (raise).

    Returns ``(names, A)`` with ``A`` the SX ``(c, n)`` of the kept rows.
    """
    if on_redundant not in ("warn", "drop", "error"):
        raise ConstraintError(f"on_redundant must be 'warn', 'drop' or 'error', got {on_redundant!r}")
    if isinstance(constraints, Constraint):
        constraints = [constraints]
    if not isinstance(constraints, (list, tuple)):
        raise ConstraintError(
            f"constraints must be a list of Constraint objects (KnifeEdge, RollingWheel, SkidSteer, "
            f"LinearConstraint; [] for none), got {constraints!r}"
        )
    names, rows = [], []
    if leading is not None:
        names += list(leading[0])
        rows += [leading[1][i, :] for i in range(len(leading[0]))]
    fixed = len(names)
    for con in constraints:
        if not isinstance(con, Constraint):
            raise ConstraintError(
                f"constraints must be geomech Constraint objects (KnifeEdge, RollingWheel, "
                f"LinearConstraint, HolonomicConstraint, AckermannSteering), got {con!r}"
            )
        row_names, A = con.rows(robot)
        for i, name in enumerate(row_names):
            names.append(name)
            rows.append(A[i, :])
    if not rows:
        return [], ca.SX.zeros(0, robot.nv)
    A_all = ca.vertcat(*rows)
    A_fn = ca.Function("A", [robot.q], [A_all])
    values = [np.array(A_fn(q)) for q in samples]
    neutral = robot.space.neutral()  # also where the automatic basis starts
    for q, Ai in zip(list(samples) + [neutral], values + [np.array(A_fn(neutral))]):
        bad = sorted({names[i] for i in np.argwhere(~np.isfinite(Ai))[:, 0]})
        if bad:
            raise ConstraintError(
                f"constraint rows {bad} are not finite at q = {np.round(q, 6).tolist()}: check their "
                "axes, radii and expressions (an axle parallel to the ground normal, a zero axis, a NaN)"
            )
    kept, dropped = list(range(fixed)), []
    for i in range(fixed, len(names)):
        trial = kept + [i]
        independent = any(_rank(Ai[trial, :]) == len(trial) for Ai in values)
        (kept if independent else dropped).append(i)
    if dropped:
        message = (
            f"constraint rows {[names[i] for i in dropped]} are dependent on the rows "
            f"{[names[i] for i in kept]} at every sampled configuration"
        )
        if on_redundant == "error":
            raise ConstraintError(message + "; remove them (or pass on_redundant='warn' to drop them)")
        if on_redundant == "warn":
            warnings.warn(message + "; keeping the independent rows and dropping these", GeomechWarning, stacklevel=3)
    A = ca.vertcat(*[rows[i] for i in kept]) if kept else ca.SX.zeros(0, robot.nv)
    if len(kept) >= robot.nv:
        raise ConstraintError(
            f"the {len(kept)} independent constraint rows leave no admissible motion in an "
            f"nv = {robot.nv} configuration space (D would have rank {robot.nv - len(kept)})"
        )
    return [names[i] for i in kept], A


def automatic_basis(robot, A: ca.SX, q_ref: np.ndarray) -> ca.SX:
    """A basis of ``ker A(q)``: the Euclidean projection onto ``ker A(q)`` of an orthonormal
    basis ``N0`` of ``ker A(q_ref)``: ``rho(q) = (I - A^T (A A^T)^{-1} A) N0``.

    Smooth wherever ``A`` has full rank, equal to ``N0`` at ``q_ref``; it is a local basis and
    degenerates where ``ker A(q)`` turns orthogonal to a direction of ``ker A(q_ref)``.
    """
    if A.shape[0] == 0:
        return ca.SX.eye(robot.nv)
    A_ref = np.array(ca.Function("A", [robot.q], [A])(q_ref))
    if not np.all(np.isfinite(A_ref)):
        raise BasisError(
            f"the constraint rows are not finite at the automatic basis's reference configuration "
            f"q = {np.round(q_ref, 6).tolist()} (an axle along the ground normal there?): pass "
            "basis_reference=... (a configuration where they are), or basis=..."
        )
    _, _, Vt = np.linalg.svd(A_ref)
    N0 = ca.DM(Vt[A.shape[0] :, :].T)
    # (I - A^T (A A^T)^{-1} A) N0, with A A^T (c, c) positive definite where A has full rank
    return N0 - A.T @ spd_solver(A @ A.T)(A @ N0)


class Distribution:
    """``D = ker A(q)`` with basis ``rho``, coefficient map ``Pi`` and projector ``P``.

    Parameters
    ----------
    robot : RobotModel
    A : casadi.SX
        ``(c, nv)`` independent constraint rows in ``robot.q`` (``(nq,)``).
    basis : callable or None
        ``q -> rho(q)``: given the ``(nq,)`` casadi symbol ``q``, an ``(nv, k)`` casadi
        expression (or nested lists) written with casadi operations; None builds
        :func:`automatic_basis` (from ``basis_reference``, default the neutral configuration).
    samples : list of (nq,) arrays
        Configurations at which the basis is checked (``A rho = 0``, rank ``k``).
    """

    @symbolic_memory("building the basis of D and its metric")
    def __init__(self, robot, A: ca.SX, basis=None, samples=(), basis_reference=None):
        self.robot = robot
        q = robot.q
        n = robot.nv
        self.A = A
        self.c = A.shape[0]
        self.k = n - self.c
        if basis is None:
            q_ref = (
                robot.space.neutral()
                if basis_reference is None
                else robot.check_configuration(basis_reference, "basis_reference")
            )
            self.rho = automatic_basis(robot, A, q_ref)
            self.automatic = True
        else:
            if not callable(basis):
                raise BasisError(f"basis must be a callable q -> rho(q) (an (n, k) casadi expression), got {basis!r}")
            self.rho = as_sx_matrix(call_user(basis, q, "basis"), "basis")
            self.automatic = False
        if self.rho.shape != (n, self.k):
            raise BasisError(
                f"basis has shape {self.rho.shape}, but D has rank k = {self.k} in nv = {n} "
                f"velocity coordinates ({self.c} independent constraint rows): give an (nv, k) = ({n}, {self.k}) matrix"
            )
        self.G_rho = robot.M @ self.rho  # (nv, k)
        self.G_D = self.rho.T @ self.G_rho
        self._Pi = None
        # Pi and P are computed from these numbers (a k x k solve), not expanded symbolically
        self._fn = ca.Function(
            "distribution", [q], [A, self.rho, self.G_D, self.G_rho], ["q"], ["A", "rho", "G_D", "G_rho"]
        )
        for qs in samples:
            self._check_basis(qs)

    @property
    def Pi(self) -> ca.SX:
        """The ``(k, nv)`` coefficient map ``G_D^{-1} rho^T G`` as an SX expression in ``robot.q``
        (built on first use: a symbolic factorisation of ``G_D``)."""
        if self._Pi is None:
            self._Pi = spd_solver(self.G_D)(self.G_rho.T)
        return self._Pi

    @property
    def P(self) -> ca.SX:
        """The ``(nv, nv)`` projector ``rho Pi`` as an SX expression (built on first use)."""
        return self.rho @ self.Pi

    def _check_basis(self, q):
        A, rho, G_D, _ = (np.array(v) for v in self._fn(q))
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(rho))):
            raise BasisError(
                f"the constraint matrix or the basis is not finite at q = {np.round(q, 6).tolist()}: "
                "check the constraints (an axle along the normal?) and the basis"
            )
        scale = max(1.0, np.abs(rho).max(initial=0.0)) * max(1.0, np.abs(A).max(initial=0.0))
        if A.size and np.abs(A @ rho).max() > 1e-9 * scale:
            raise BasisError(
                f"the basis is not in ker A: at q = {np.round(q, 6).tolist()}, max |A rho| = "
                f"{np.abs(A @ rho).max():.3e}; every column of rho(q) must satisfy the constraints"
            )
        if _rank(rho) < self.k:
            raise BasisError(
                f"the basis has rank {_rank(rho)} < k = {self.k} at q = {np.round(q, 6).tolist()}: "
                "its columns must be independent"
            )
        self._check_condition(q, G_D)

    def _check_condition(self, q, G_D):
        if not np.all(np.isfinite(G_D)):
            raise BasisError(
                f"the metric on D, G_D, is not finite at q = {np.round(np.asarray(q, float), 6).tolist()} "
                "(a configuration far out of range, or constraints that are not finite there)"
            )
        s = np.linalg.svd(G_D, compute_uv=False) if self.k else np.ones(1)
        if s[-1] <= s[0] / DEGENERACY_CONDITION:
            kind = "automatic basis" if self.automatic else "basis"
            raise BasisError(
                f"the {kind} of D degenerates at q = {np.round(q, 6).tolist()} "
                f"(det G_D = {np.prod(s):.3e}, cond G_D = {s[0] / max(s[-1], 1e-300):.3e}): "
                "choose another basis (pass basis=...)"
            )

    def check_along(self, Q, times=None):
        """Raise :class:`BasisError` at the first row of ``Q`` ``(M, nq)`` where ``G_D`` degenerates
        (condition number above ``DEGENERACY_CONDITION``), naming the step and time."""
        if self.k == 0 or len(Q) == 0:
            return
        G = np.array(self._G_D_map(len(Q))(np.asarray(Q).T)).T.reshape(len(Q), self.k, self.k, order="F")
        s = np.linalg.svd(G, compute_uv=False)
        bad = np.flatnonzero(~(s[:, -1] > s[:, 0] / DEGENERACY_CONDITION))
        if bad.size:
            i = int(bad[0])
            when = "" if times is None else f" (t = {times[i]:.6g})"
            raise BasisError(
                f"the {'automatic ' if self.automatic else ''}basis of D degenerates at step {i}{when}, "
                f"q = {np.round(Q[i], 6).tolist()} (cond G_D = {s[i, 0] / max(s[i, -1], 1e-300):.3e}): "
                "choose another basis (pass basis=...)"
            )

    def _G_D_map(self, count):
        if getattr(self, "_G_D_fn", None) is None:
            self._G_D_fn = ca.Function("G_D", [self.robot.q], [ca.vec(self.G_D)])
        return self._G_D_fn.map(count)

    def evaluate(self, q):
        """``(A, rho, Pi, P, G_D)`` as numpy arrays at ``q``; raises if the basis degenerates."""
        A, rho, G_D, G_rho = (np.array(v) for v in self._fn(q))
        self._check_condition(q, G_D)
        Pi = np.linalg.solve(G_D, G_rho.T) if self.k else np.zeros((0, G_rho.shape[0]))
        return [A, rho, Pi, rho @ Pi, G_D]
