"""Steady motions and their stability: the linearisation of Hamel's equations on ``N`` and ``D``.

In the chart ``psi_q(u)`` of the configuration manifold at ``q`` (:class:`~geomech.manifold.ManifoldChart`)
the free motion is the vector field ``X(u, y) = (rho~(u) y, F(psi_q(u), y))`` on ``R^(n + k)``.
A steady motion (a relative equilibrium) moves along a symmetry: ``X(0, y) = xi_a(0, y)`` for a
generator ``xi_a`` of symmetries of the system. It is an equilibrium of the co-moving field
``Y = X - xi_a``, whose Jacobian ``J = DX - D xi_a`` at ``(0, y)`` does not depend on the chart.

**Symmetries, found numerically** (nothing here knows a bicycle). The candidates are the
one-parameter groups that Pinocchio's coordinates offer: shifting a one-degree-of-freedom joint,
moving the root body (free-flyer or planar) along or about a world axis (a left action), and
along or about one of its own axes (a right action). A candidate ``Phi_t`` is a symmetry when it
keeps the kinetic energy, the potential, ``N`` and ``D``: at configurations on ``N`` and
``t = 0.37, -0.83``, ``dPhi^T M(Phi q) dPhi = M(q)``, ``V(Phi q) = V(q)``, ``g(Phi q) = 0`` and
``A(Phi q) dPhi rho(q) = 0`` to ``1e-9`` (relative). Its generator acts on ``(q, y)`` by
``xi(q)`` on ``q`` (a left action of ``exp(t e)`` is ``q exp(t Ad_q^-1 e)``) and by
``d/dt Pi(Phi_t q) dPhi_t rho(q) y`` on ``y``.

**The split.** The generators at the state span ``S``, which ``J`` maps into itself (``J xi_b =
+-xi_[a, b]``). The eigenvalues of ``J`` on ``S`` are the symmetry's (zero for straight running;
``+-i`` times the yaw rate for a steady turn), those of the quotient map on ``R^(n+k) / S`` the
shape's. A conserved quantity whose differential ``l`` does not vanish on the quotient, the
energy, gives ``l J = 0`` there: the zero eigenvalue of the family of steady motions it labels
(the speed, for a bicycle) is split off too, and the rest are :attr:`Linearization.shape_eigenvalues`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .checks import as_vector
from .errors import GeomechInputError
from .manifold import ManifoldChart
from .space import quaternion_matrix

#: relative size below which invariance defects and off-orbit velocities count as zero
SYMMETRY_TOLERANCE = 1e-9
_TIMES = (0.37, -0.83)


@dataclass
class Linearization:
    """The linearisation of a system's free motion at ``(q, y)``.

    ``jacobian`` ``(n + k, n + k)``: ``J = DX - D xi_a`` in the chart of ``N`` at ``q``
    (coordinates ``(u, y)``; ``DX`` alone when the state is not steady), ``eigenvalues`` its
    eigenvalues. ``steady``: whether ``(q, y)`` moves along the symmetries (``velocity`` the
    coefficients ``a`` of the generators, by name). ``symmetries``: the names of the symmetry
    generators found, ``symmetry_eigenvalues`` the eigenvalues of ``J`` on their span;
    ``conserved``: the conserved quantities split off (``"energy"``) with their
    ``conserved_eigenvalues``; ``shape_jacobian`` and ``shape_eigenvalues``: the rest, the
    stability of the steady motion (None when it is not steady).
    """

    jacobian: np.ndarray
    eigenvalues: np.ndarray
    steady: bool
    symmetries: list = field(default_factory=list)
    velocity: dict = field(default_factory=dict)
    symmetry_eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    conserved: list = field(default_factory=list)
    conserved_eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    shape_jacobian: np.ndarray | None = None
    shape_eigenvalues: np.ndarray | None = None
    chart_coordinates: list = field(default_factory=list)
    #: ``X(0, y) - sum_b a_b xi_b(0, y)`` ``(n + k,)``: how far the state is from moving along the
    #: symmetries (zero, to ``SYMMETRY_TOLERANCE``, for a steady motion); ``X`` itself without symmetries
    off_orbit: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def stable(self) -> bool | None:
        """Whether no shape eigenvalue has a positive real part (above ``1e-9`` of the largest
        magnitude), None when the state is not steady."""
        if self.shape_eigenvalues is None:
            return None
        lam = self.shape_eigenvalues
        scale = max(1.0, float(np.abs(lam).max(initial=0.0)))
        return bool(np.all(lam.real <= SYMMETRY_TOLERANCE * scale))


# -- candidate symmetries -----------------------------------------------------------------------
def _ad(twist):
    """``ad`` of a twist ``(v, w)`` of se(3) on ``(v', w')``: ``[[ [w]x, [v]x ], [0, [w]x]]``."""
    v, w = np.asarray(twist[:3], float), np.asarray(twist[3:], float)

    def hat(a):
        return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])

    return np.block([[hat(w), hat(v)], [np.zeros((3, 3)), hat(w)]])


def _candidates(robot):
    """``[(name, xi(q) (nv,) SX, Lambda (nv, nv))]``: one-parameter groups ``Phi_t(q) =
    q (+) t xi(q)`` with ``dPhi_t = expm(t Lambda)`` on velocities."""
    q, nv = robot.q, robot.nv
    out = []
    joints = robot.joints
    root = joints[0] if joints and robot.model.parents[1] == 0 else None
    axes = ("x", "y", "z")
    if root is not None and root.kind in ("free_flyer", "planar"):
        i0, iq = root.idx_v, root.idx_q
        if root.kind == "free_flyer":
            p, R = q[iq : iq + 3], quaternion_matrix(q[iq + 3 : iq + 7])
            rows = list(range(6))
        else:
            c, s = q[iq + 2], q[iq + 3]
            p = ca.vertcat(q[iq], q[iq + 1], 0)
            R = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
            rows = [0, 1, 5]
        for a in range(3):
            e = ca.DM(np.eye(3)[a])
            for kind, twist in (
                ("translation", ca.vertcat(R.T @ e, ca.DM.zeros(3))),
                ("rotation", ca.vertcat(R.T @ ca.cross(e, p), R.T @ e)),
            ):
                if root.kind == "planar" and ((kind == "translation" and a == 2) or (kind == "rotation" and a < 2)):
                    continue
                xi = ca.SX.zeros(nv)
                xi[i0 : i0 + root.nv] = twist[rows]
                out.append(
                    (
                        f"{root.name}: world {kind} {'along' if kind == 'translation' else 'about'} {axes[a]}",
                        xi,
                        np.zeros((nv, nv)),
                    )
                )
        for a, label in enumerate(("vx", "vy", "vz", "wx", "wy", "wz")):
            if a not in rows:
                continue
            twist = np.zeros(6)
            twist[a] = 1.0
            xi = ca.SX.zeros(nv)
            xi[i0 : i0 + root.nv] = ca.DM(twist[rows])
            Lam = np.zeros((nv, nv))
            Lam[i0 : i0 + root.nv, i0 : i0 + root.nv] = -_ad(twist)[np.ix_(rows, rows)]
            out.append((f"{root.name}: body {label}", xi, Lam))
    for j in joints:
        if j.nv == 1:
            xi = ca.SX.zeros(nv)
            xi[j.idx_v] = 1
            out.append((f"joint {j.name}", xi, np.zeros((nv, nv))))
    return out


def _expm(A):
    import scipy.linalg

    return scipy.linalg.expm(A)


def _is_symmetry(system, fns, xi_fn, Lam, samples):
    space = system.space
    for qs in samples:
        M0, V0, A0, rho0, _ = fns(qs)
        M0, A0, rho0 = np.array(M0), np.array(A0), np.array(rho0)
        V0 = float(V0)
        xi = np.array(xi_fn(qs)).ravel()
        for t in _TIMES:
            q1 = space.integrate(qs, t * xi)
            M1, V1, A1, _, g1 = fns(q1)
            dPhi = _expm(t * Lam)
            scale_M = max(1.0, np.abs(M0).max())
            if np.abs(dPhi.T @ np.array(M1) @ dPhi - M0).max() > SYMMETRY_TOLERANCE * scale_M:
                return False
            if abs(float(V1) - V0) > SYMMETRY_TOLERANCE * max(1.0, abs(V0), scale_M):
                return False
            if np.array(g1).size and np.abs(np.array(g1)).max() > SYMMETRY_TOLERANCE * max(1.0, np.abs(q1).max()):
                return False
            if A0.size:
                scale = max(1.0, np.abs(A0).max()) * max(1.0, np.abs(rho0).max())
                if np.abs(np.array(A1) @ dPhi @ rho0).max() > SYMMETRY_TOLERANCE * scale:
                    return False
    return True


# -- the linearisation ----------------------------------------------------------------------------
class _Linearizer:
    """The casadi Functions of one system's linearisation (built once, cached on the system):
    ``X``, ``DX`` and ``dE`` in the chart at ``c``, and the generator fields of its symmetries."""

    def __init__(self, system):
        robot, d = system.robot, system.distribution
        k = system.k
        chart = ManifoldChart(system)
        c, u, ys = chart.c, chart.u, system.y
        state = ca.vertcat(u, ys)
        F_fn = ca.Function("F", [robot.q, ys], [system.F])
        rho_p = chart.at(d.rho)
        X = ca.vertcat(chart.to_chart @ rho_p @ ys, F_fn(chart.psi, ys))
        E = chart.at(system.energy_expr)
        self.evaluate = ca.Function("X", [c, u, ys], [X, ca.jacobian(X, state), ca.gradient(E, state)])
        g_expr = system.manifold.g if system.manifold is not None else ca.SX.zeros(0, 1)
        fns = ca.Function("data", [robot.q], [robot.M, robot.V, d.A, d.rho, g_expr])
        samples = (
            system.manifold.samples[:4]
            if system.manifold is not None
            else [robot.random_configuration(np.random.default_rng(i)) for i in range(4)]
        )
        Pi_fn = ca.Function("Pi", [robot.q], [d.Pi])
        Pi_p = chart.at(d.Pi)
        tau = ca.SX.sym("tau")
        self.names, fields = [], []
        for name, xi, Lam in _candidates(robot):
            if not _is_symmetry(system, fns, ca.Function("xi", [robot.q], [xi]), Lam, samples):
                continue
            xi_p = chart.at(xi)
            moved = (
                (chart.psi + tau * xi_p)
                if system.space.vector_space
                else system.space.integrate_expr(chart.psi, tau * xi_p)
            )
            dPi = ca.substitute(ca.jtimes(ca.vec(Pi_fn(moved)), tau, ca.DM.ones(1)), tau, ca.DM.zeros(1))
            dPi = ca.reshape(dPi, k, robot.nv)
            field_ = ca.vertcat(chart.to_chart @ xi_p, dPi @ rho_p @ ys + Pi_p @ ca.DM(Lam) @ rho_p @ ys)
            self.names.append(name)
            fields.append(ca.vertcat(field_, ca.vec(ca.jacobian(field_, state))))
        self.generators = ca.Function("generators", [c, u, ys], [ca.horzcat(*fields)]) if fields else None
        self.labels = _chart_labels(system)


def linearize(system, q, y) -> Linearization:
    """Linearise the free motion of ``system`` at the configuration ``q`` ``(nq,)`` (projected onto
    ``N`` when within :data:`~geomech.manifold.CONFIGURATION_TOLERANCE`, refused farther) and the
    adapted velocity ``y`` ``(k,)``; see the module docstring and :class:`Linearization`. The
    symbolic work is done once per system (the first call); later calls evaluate it."""
    from .system import NonholonomicSystem

    if not isinstance(system, NonholonomicSystem):
        raise GeomechInputError(f"linearize takes a NonholonomicSystem, got {type(system).__name__}")
    q = system.project_configuration(q)
    y0 = as_vector(y, system.k, "y")
    lin = system.__dict__.get("_linearizer")
    if lin is None:
        lin = system.__dict__["_linearizer"] = _Linearizer(system)
    size = system.n + system.k
    point = [q, np.zeros(system.n), y0]
    X0, DX, dE = (np.array(v) for v in lin.evaluate(*point))
    X0, dE = X0.ravel(), dE.ravel()
    labels = lin.labels
    if lin.generators is None:
        return Linearization(DX, np.linalg.eigvals(DX), False, chart_coordinates=labels, off_orbit=X0)
    columns = np.array(lin.generators(*point))
    G = columns[:size, :]
    derivatives = [columns[size:, i].reshape(size, size, order="F") for i in range(columns.shape[1])]
    names = lin.names
    a, *_ = np.linalg.lstsq(G, X0, rcond=None)
    off = X0 - G @ a
    steady = bool(np.abs(off).max() <= SYMMETRY_TOLERANCE * max(1.0, np.abs(X0).max()))
    if not steady:
        return Linearization(DX, np.linalg.eigvals(DX), False, list(names), chart_coordinates=labels, off_orbit=off)
    J = DX - sum(ai * Di for ai, Di in zip(a, derivatives))
    U, s, _ = np.linalg.svd(G)
    rank = int(np.sum(s > SYMMETRY_TOLERANCE * max(1.0, s[0])))
    Q_S, Q_R = U[:, :rank], U[:, rank:]
    J_R = Q_R.T @ J @ Q_R
    conserved, conserved_eigenvalues = [], []
    ell = dE @ Q_R
    if np.linalg.norm(ell) > SYMMETRY_TOLERANCE * max(1.0, np.abs(dE).max()) and np.abs(
        ell @ J_R
    ).max() <= 1e-7 * np.linalg.norm(ell) * max(1.0, np.abs(J_R).max()):
        _, _, Vl = np.linalg.svd(ell[None, :])
        Q_l = Vl[1:].T
        conserved_eigenvalues.append((ell @ J_R @ ell) / (ell @ ell))
        J_R = Q_l.T @ J_R @ Q_l
        conserved.append("energy")
    return Linearization(
        J,
        np.linalg.eigvals(J),
        True,
        list(names),
        dict(zip(names, a.tolist())),
        np.linalg.eigvals(Q_S.T @ J @ Q_S),
        conserved,
        np.asarray(conserved_eigenvalues, complex),
        J_R,
        np.linalg.eigvals(J_R),
        labels,
        off,
    )


def _chart_labels(system):
    """Names of the chart coordinates ``u`` (the independent velocity coordinates) and of ``y``."""
    if system.manifold is not None:
        independent = system.manifold.velocity_names()[0]
    else:
        independent = []
        for j in system.robot.joints:
            independent += [j.name] if j.nv == 1 else [f"{j.name}[{i}]" for i in range(j.nv)]
    return independent + list(system.velocity_names)
