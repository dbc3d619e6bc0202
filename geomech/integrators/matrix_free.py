"""Derivatives of large kernels one direction at a time, and Newton's linear systems without
the Jacobian.

A kernel's residual ``r(w; z0, h)`` calls the Hamiltonian's gradient. Expanding ``dr/dw`` into
one SX function writes that gradient's derivative once per unknown: for a serial chain of
``n`` links about ``nw / 2`` times the residual's instructions (``nw = 6 n`` for the midpoint
rule), ``n^4`` in all, which does not fit in memory from about 60 links. Here instead:

- :func:`jacobian_by_directions`: ``de/dx`` by one forward directional derivative per colour
  of its columns, the called functions differentiated along one direction (generated once);
- :class:`MatrixFreeNewton`: ``dr/dw v`` as one forward directional derivative of the residual
  written in MX (its size the residual's, not ``nw`` times it), and Newton's step ``dr/dw^-1 r``
  by GMRES (:func:`gmres`) on these products, preconditioned by the chord matrix ``M = dr/dw``
  at ``h = 0`` (the kernel's equations without their vector field): ``M^-1 dr/dw = I + O(h)``,
  so GMRES needs few products, and about as many whatever the size (bench/trees.py, midpoint at
  h = 0.01: 9 per Newton step at 40 links, nw = 240, 11 at 100 links, nw = 600), and its step is
  Newton's to ``KRYLOV_TOL``.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

#: relative residual ``|b - A x|_2 / |b|_2`` to which GMRES solves Newton's linear systems
KRYLOV_TOL = 1e-13


def jacobian_by_directions(e: ca.MX, x: ca.MX) -> ca.MX:
    """``de/dx`` by forward directional derivatives (``jtimes``), one per colour of the columns:
    columns whose row patterns do not overlap (greedy colouring of ``de/dx``'s sparsity) share
    one seed, and each column takes its rows from its colour's derivative. The functions ``e``
    calls are differentiated along one direction at a time (``fwd1_...``, generated once and
    called once per colour) instead of casadi's batches (``fwd11_...``, ``fwd7_...``: a copy of
    the gradient's derivative code per batch). Measured on the diff drive with its automatic
    basis (a 15k-instruction gradient): the sensitivities' C 14.2 MB with ``ca.jacobian`` of each
    block, 1.6 MB one column at a time, and the four blocks of ``d(r, z1)/d(w, z0)`` (38 x 38)
    in 19 colours; the same values."""
    pattern = np.array(ca.DM(ca.jacobian_sparsity(e, x), 1)) != 0
    n = x.shape[0]
    colours, rows = [], []  # the columns of each colour, and the rows they cover
    for j in range(n):
        if not pattern[:, j].any():
            continue
        for c, covered in enumerate(rows):
            if not (covered & pattern[:, j]).any():
                colours[c].append(j)
                rows[c] = covered | pattern[:, j]
                break
        else:
            colours.append([j])
            rows.append(pattern[:, j].copy())
    columns = [ca.MX(e.shape[0], 1)] * n
    for colour in colours:
        seed = ca.DM.zeros(n)
        for j in colour:
            seed[j] = 1.0
        derivative = ca.jtimes(e, x, seed)
        for j in colour:
            columns[j] = derivative * ca.DM(pattern[:, j].astype(float)) if len(colour) > 1 else derivative
    return ca.horzcat(*columns) if n else ca.MX(e.shape[0], 0)


def gmres(product, b, precondition, tol=KRYLOV_TOL, max_iter=None):
    """``(x, iterations)``: ``A x = b`` (``b`` ``(n,)``) by GMRES without restarts, ``product(v) =
    A v`` and ``precondition(v) = M^-1 v`` (right preconditioning, ``A M^-1 u = b``, ``x = M^-1
    u``: the residual it minimises is the true ``|b - A x|_2``), stopped when that residual is at
    most ``tol |b|_2`` or after ``max_iter`` (default ``n``) products. Arnoldi by modified
    Gram-Schmidt applied twice, the small least-squares problem by Givens rotations."""
    n = b.size
    m = n if max_iter is None else min(max_iter, n)
    beta = float(np.linalg.norm(b))
    if beta == 0.0 or not np.isfinite(beta):
        return np.zeros(n) if beta == 0.0 else np.full(n, np.nan), 0
    V = np.zeros((m + 1, n))
    H = np.zeros((m + 1, m))
    cs, sn = np.zeros(m), np.zeros(m)
    g = np.zeros(m + 1)
    g[0], V[0] = beta, b / beta
    Z = np.zeros((m, n))  # the preconditioned directions M^-1 v_j
    j = 0
    for j in range(m):
        Z[j] = precondition(V[j])
        v = product(Z[j])
        for _ in range(2):
            for i in range(j + 1):
                c = V[i] @ v
                H[i, j] += c
                v = v - c * V[i]
        H[j + 1, j] = np.linalg.norm(v)
        if H[j + 1, j] > 0.0:
            V[j + 1] = v / H[j + 1, j]
        for i in range(j):  # the earlier rotations, then this column's
            H[i, j], H[i + 1, j] = cs[i] * H[i, j] + sn[i] * H[i + 1, j], -sn[i] * H[i, j] + cs[i] * H[i + 1, j]
        rho = np.hypot(H[j, j], H[j + 1, j])
        cs[j], sn[j] = (H[j, j] / rho, H[j + 1, j] / rho) if rho > 0.0 else (1.0, 0.0)
        H[j, j], H[j + 1, j] = rho, 0.0
        g[j], g[j + 1] = cs[j] * g[j], -sn[j] * g[j]
        if abs(g[j + 1]) <= tol * beta:  # also at a breakdown (H[j + 1, j] = 0: the solution is exact)
            break
    k = j + 1
    u = _linalg().solve_triangular(H[:k, :k], g[:k])
    return u @ Z[:k], k


class MatrixFreeNewton:
    """Newton's linear systems of one kernel ``(build, nw, residual)`` without ``dr/dw``:
    :meth:`solver` at an iterate returns ``b -> dr/dw^-1 b``. The products and the chord
    matrix are casadi functions built once; the chord matrix is factored once where it is
    constant (the chart lifts and the Runge-Kutta methods), else at each iterate."""

    def __init__(self, build, nw: int, residual: ca.Function):
        self.nw = nw
        wm, zm, hm = (ca.MX.sym(s, *residual.size_in(i)) for i, s in enumerate(("w", "z0", "h")))
        v = ca.MX.sym("v", nw)
        _, r, _ = build(wm, zm, hm)
        self.product = ca.Function("jtimes", [wm, zm, hm, v], [ca.jtimes(r, wm, v)])
        ws, zs, M = chord_matrix(build, nw, residual)
        self.constant = _factor(np.array(ca.DM(M))) if M.is_constant() else None
        self.chord = ca.Function("chord", [ws, zs], [M])
        self.products = 0  # GMRES products taken so far (for the measurements in bench/)

    def solver(self, w, z0, h):
        """``b -> dr/dw^-1 b`` at ``(w, z0, h)``; numpy's LinAlgError for a singular chord matrix
        or a non-finite step."""

        def product(x):
            return np.array(self.product(w, z0, h, x)).ravel()

        def solve(b):
            lu = self.constant if self.constant is not None else _factor(np.array(self.chord(w, z0)))
            if not np.all(np.isfinite(lu[0])) or np.any(np.diag(lu[0]) == 0.0):
                raise np.linalg.LinAlgError("the chord matrix is singular")
            x, its = gmres(product, np.asarray(b, dtype=float), lambda x: _linalg().lu_solve(lu, x))
            self.products += its
            if not np.all(np.isfinite(x)):
                raise np.linalg.LinAlgError("GMRES gave a non-finite Newton step")
            return x

        return solve


def _linalg():
    import scipy.linalg  # here: `import geomech` does not import scipy

    return scipy.linalg


def _factor(M):
    """scipy's LU of ``M``, without its warning for an exactly singular one (checked by the caller)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", _linalg().LinAlgWarning)
        return _linalg().lu_factor(M)


def chord_matrix(build, nw: int, residual: ca.Function):
    """``(w, z0, M)``: SX symbols ``w`` ``(nw,)`` and ``z0`` and ``M = dr/dw`` at ``h = 0``
    ``(nw, nw)`` in them, the kernel's equations without their vector field (a constant matrix
    for the chart lifts and the Runge-Kutta methods): the compiled chord iteration's matrix and
    the matrix-free Newton's preconditioner."""
    ws, zs = ca.SX.sym("w", nw), ca.SX.sym("z", *residual.size_in(1))
    _, r0, _ = build(ws, zs, ca.SX(0))
    return ws, zs, ca.jacobian(r0, ws)
