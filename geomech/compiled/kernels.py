"""The casadi functions of a compiled step.

Each kernel ``r(w; z0, h) = 0``, ``z1 = out(w; z0, h)`` of a method
(:class:`~geomech.integrators.base.Kernel`, written once by ``Kernel.build``) becomes four
casadi functions (:func:`kernel_functions`)::

    guess(z0, h)             -> (w_0, J)       the kernel's predictor (and M's data, if any)
    residual(w, z0, h)       -> r
    correct(w, r, J, z0, h)  -> w - M^{-1} r
    output(w, z0, h)         -> z1

The iteration matrix ``M`` is, for ``newton="chord"`` (the default), the Jacobian ``dr/dw`` at
``h = 0``: a constant matrix for the chart lifts and the Runge-Kutta methods (inverted once, in
numbers), and for the projected map a block-triangular one evaluated at the predictor (its
nonzeros ``J``). The chord iteration needs no second derivative of ``X_H``, contracts by
``O(h)`` per iteration and costs one residual; ``newton="newton"`` uses the exact ``dr/dw`` at
every iterate (quadratic convergence, one Hessian of ``H`` per iteration). Linear systems are
solved symbolically through the block-triangular form of ``M`` (:func:`solve_block_triangular`).

Size linear in the vector field's. The kernels are built in casadi MX on a view of the problem
(:class:`KernelView`) whose Hamiltonian gradient is one SX function with common subexpressions
eliminated and whose ``X_H`` calls that gradient (when ``X_H`` is a signed permutation of it, as
for every problem today), so a step's functions *call* the gradient: an RK4 step calls it four
times, the midpoint's predictor and residual once each, and casadi's code generator emits it
once per library (with the derivatives ``newton="newton"`` needs, once each). Only when the
vector field is small (at most ``INLINE_LIMIT`` casadi instructions: the sleigh, short
trailer chains) are the four functions expanded into SX and simplified as a whole, which is
faster for tiny problems (a kernel that cannot be built in MX is expanded too).

For the flow with its Jacobian (shooting), ``jacobian=True`` adds each kernel's sensitivities:
for small (inlined) kernels one SX function ``dz1/dz0 = dz1/dz0|_w - dz1/dw (dr/dw)^-1 dr/dz0``
with the solve written along ``dr/dw``'s block-triangular sparsity (when it has fewer
instructions than the alternative), else the four sensitivities for the driver's dense
elimination; the large kernels' derivatives are taken one direction at a time
(:func:`jacobian_by_directions`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..integrators.matrix_free import jacobian_by_directions
from . import settings
from .settings import _LOCK, _configuration_size, _state_size


def solve_block_triangular(A: ca.SX, b: ca.SX) -> ca.SX:
    """``x`` with ``A x = b`` for a square SX ``A``: block by block along the block-triangular
    form of ``A``'s sparsity, each diagonal block by casadi's symbolic solve."""
    n = A.shape[0]
    nb, rowperm, colperm, rowblock, colblock, _, _ = A.sparsity().btf()
    blocks = [(rowperm[rowblock[i] : rowblock[i + 1]], colperm[colblock[i] : colblock[i + 1]]) for i in range(nb)]
    if any(len(r) != len(c) for r, c in blocks):
        return ca.solve(A, b)
    for order in (blocks, blocks[::-1]):  # block lower or block upper triangular
        x, known, ok = [None] * n, set(), True
        for rows, cols in order:
            rest = [j for j in range(n) if j not in known and j not in cols]
            if rest and A[rows, rest].nnz():
                ok = False
                break
            rhs = b[rows]
            done = sorted(known)
            if done:
                rhs = rhs - A[rows, done] @ ca.vertcat(*[x[j] for j in done])
            xb = ca.solve(A[rows, cols], rhs)
            for k, j in enumerate(cols):
                x[j] = xb[k]
            known.update(cols)
        if ok:
            return ca.vertcat(*x)
    return ca.solve(A, b)


class KernelView:
    """The problem as the compiled path's kernels see it: every attribute of ``ocp``, except
    ``symbol`` (``casadi.MX``: kernels built in MX, where calls of casadi functions stay calls; SX
    for a kernel that cannot be written in MX, then expanded) and
    the Hamiltonian's derivatives the kernels call, :data:`VIEWED` (the chart gradient and
    vector field, and the plain ones): each gradient as one SX function with common
    subexpressions eliminated (``gm_dH_chart``, ``gm_dH``), each vector field an MX function
    calling it when its entries are signed entries of the gradient's (checked, bit for bit, at
    three random points), else its own SX function; each pair built on first use. ``size`` is
    the problem's (chart) gradient's instruction count, ``inline`` whether it is at most
    :data:`INLINE_LIMIT`."""

    def __init__(self, ocp, symbol=ca.MX):
        self._ocp = ocp
        self.symbol = symbol
        self.size = _gradient_size(ocp)
        self.inline = self.size <= settings.INLINE_LIMIT

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        for gradient_name, field_name in settings.VIEWED:  # built on first use (a CSE of a large gradient takes time)
            gradient, field = getattr(self._ocp, gradient_name, None), getattr(self._ocp, field_name, None)
            if (
                name in (gradient_name, field_name)
                and isinstance(gradient, ca.Function)
                and isinstance(field, ca.Function)
            ):
                with _LOCK:
                    if name not in self.__dict__:
                        args = [ca.SX.sym(gradient.name_in(i), gradient.sparsity_in(i)) for i in range(gradient.n_in())]
                        dH = ca.Function(
                            f"gm_{gradient.name()}",
                            args,
                            gradient.call(args),
                            gradient.name_in(),
                            gradient.name_out(),
                            {"cse": True},
                        )
                        self.__dict__[gradient_name] = dH
                        self.__dict__[field_name] = self._vector_field(field, gradient, dH)
                    return self.__dict__[name]
        return getattr(self._ocp, name)

    @staticmethod
    def _vector_field(X_H, gradient, dH):
        """``X_H`` as an MX function of ``dH`` (the CSE'd ``gradient``, same inputs) if the
        entries of ``X_H`` are, bit for bit at three random points, signed entries of
        ``gradient``'s; else ``X_H`` as its own CSE'd SX function."""
        rng = np.random.default_rng(0)
        samples = [[rng.standard_normal(X_H.sparsity_in(i).shape) for i in range(X_H.n_in())] for _ in range(3)]
        G = np.array([np.concatenate([np.array(v).ravel() for v in gradient.call(s)]) for s in samples])  # (3, nG)
        X = np.array([np.array(X_H.call(s)[0]).ravel() for s in samples])  # (3, nx)
        picks = []
        for i in range(X.shape[1]) if X_H.n_out() == 1 and np.all(np.isfinite(G)) else ():
            for sign in (1.0, -1.0):
                match = np.flatnonzero(np.all(G == sign * X[:, [i]], axis=0))
                if match.size:
                    picks.append((sign, int(match[0])))
                    break
            else:
                break
        if len(picks) < X.shape[1] or X_H.n_out() != 1:
            args = [ca.SX.sym(X_H.name_in(i), X_H.sparsity_in(i)) for i in range(X_H.n_in())]
            return ca.Function(f"gm_{X_H.name()}", args, X_H.call(args), {"cse": True})
        args = [ca.MX.sym(X_H.name_in(i), X_H.sparsity_in(i)) for i in range(X_H.n_in())]
        g = ca.vertcat(*[ca.vec(v) for v in dH.call(args)])
        return ca.Function(f"gm_{X_H.name()}", args, [ca.vertcat(*[sign * g[j] for sign, j in picks])])


def _gradient_size(ocp) -> int:
    """Instructions of the function the kernels call: the first gradient of :data:`VIEWED` that
    ``ocp`` has, else its ``vector_field_fn`` (a problem without a Hamiltonian: the forced
    equations of :class:`~geomech.forced.ForcedProblem`)."""
    for gradient_name, _ in settings.VIEWED:
        gradient = getattr(ocp, gradient_name, None)
        if isinstance(gradient, ca.Function):
            return gradient.n_instructions()
    field = getattr(ocp, "vector_field_fn", None)
    return field.n_instructions() if isinstance(field, ca.Function) else 0


def kernel_view(ocp, symbol=ca.MX) -> KernelView:
    """The :class:`KernelView` of ``ocp`` with kernels built in ``symbol`` (cached on the problem)."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    with _LOCK:
        if ("view", symbol.__name__) not in cache:
            cache["view", symbol.__name__] = KernelView(ocp, symbol)
        return cache["view", symbol.__name__]


def _as_sx(f: ca.Function) -> ca.Function:
    """``f`` expanded into one SX function, common subexpressions eliminated."""
    args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return ca.Function(f.name(), args, f.call(args), {"cse": True})


def kernel_functions(
    kernel, index: int, N2: int, mode: str, inline: bool = True, symbol=ca.MX, jacobian: bool = False
) -> dict:
    """The casadi functions of one kernel (module docstring): ``guess(z0, h) -> (w_0, J)``,
    ``residual(w, z0, h) -> r``, ``correct(w, r, J, z0, h) -> w - M^{-1} r`` and
    ``output(w, z0, h) -> z1``; explicit kernels (``nw = 0``) have only ``output(z0, h) -> z1``.
    ``N2`` is the state size ``nz``. Built in MX: the functions the kernel calls (the view's
    gradient, the discretization map) stay calls; ``inline=True`` expands each into one SX
    function instead. The residual is one function, called from the first and from every later
    iteration. ``symbol``: the kernel's symbols (MX; SX for a kernel written for SX only).
    ``jacobian=True`` adds ``sens(w, z0, h) -> (dr/dw, dr/dz0, dz1/dw, dz1/dz0)`` (explicit:
    ``sens(z0, h) -> dz1/dz0``), dense, for the step Jacobian of the flow (:func:`flow_compiled`).
    """
    nw = kernel.nw
    w, z, h = symbol.sym("w", nw), symbol.sym("z", N2), symbol.sym("h")
    w_guess, r, z1 = kernel.build(w, z, h)
    name = f"k{index}"
    finish = _as_sx if inline else (lambda f: f)
    if nw == 0:
        pieces = {"output": finish(ca.Function(f"{name}_out", [z, h], [z1]))}
        if jacobian:
            pieces["sens"] = finish(ca.Function(f"{name}_sens", [z, h], [ca.densify(ca.jacobian(z1, z))]))
        return pieces
    rw = symbol.sym("r", nw)
    if mode == "chord":
        ws, zs, J0 = kernel.chord_matrix()  # dr/dw at h = 0: no vector field left in it
        if J0.is_constant():
            inverse = np.linalg.inv(np.array(ca.DM(J0)))
            inverse[np.abs(inverse) <= 1e-14 * np.abs(inverse).max()] = 0.0
            jn, data, dw = symbol.sym("J", 0), symbol(0, 1), ca.mtimes(ca.sparsify(ca.DM(inverse)), rw)
        else:
            jn = symbol.sym("J", J0.nnz())
            data = ca.Function(f"{name}_J0", [ws, zs], [ca.vertcat(*J0.nonzeros())], {"cse": True})(w_guess, z)
            js, rs = ca.SX.sym("J", J0.nnz()), ca.SX.sym("r", nw)
            solve = ca.Function(
                f"{name}_solve", [js, rs], [solve_block_triangular(ca.SX(J0.sparsity(), js), rs)], {"cse": True}
            )
            dw = solve(jn, rw)
    else:
        # a large kernel's library for shooting: coloured one-direction derivatives (as its sens)
        J = ca.jacobian(r, w) if inline or not jacobian else jacobian_by_directions(r, w)
        A, rs = ca.SX.sym("A", J.sparsity()), ca.SX.sym("r", nw)
        solve = ca.Function(f"{name}_solve", [A, rs], [solve_block_triangular(A, rs)], {"cse": True})
        jn, data, dw = symbol.sym("J", 0), symbol(0, 1), solve(J, rw)
    pieces = {
        "guess": finish(ca.Function(f"{name}_guess", [z, h], [w_guess, data])),
        "residual": finish(ca.Function(f"{name}_res", [w, z, h], [r])),
        "correct": finish(ca.Function(f"{name}_corr", [w, rw, jn, z, h], [w - dw])),
        "output": finish(ca.Function(f"{name}_out", [w, z, h], [z1])),
        "nw": nw,
        "nj": jn.numel(),
    }
    if jacobian:
        if inline:
            blocks = [ca.jacobian(r, w), ca.jacobian(r, z), ca.jacobian(z1, w), ca.jacobian(z1, z)]
        else:  # one colouring of the whole d(r, z1)/d(w, z0), its four blocks
            whole = jacobian_by_directions(ca.vertcat(r, z1), ca.vertcat(w, z))
            blocks = [whole[:nw, :nw], whole[:nw, nw:], whole[nw:, :nw], whole[nw:, nw:]]
        sens = finish(ca.Function(f"{name}_sens", [w, z, h], [ca.densify(b) for b in blocks]))
        pieces["sens"] = sens
        if inline:  # dz1/dz0 itself, the solve written along dr/dw's sparsity, where it is cheaper
            step = _step_jacobian(sens, f"{name}_sens")
            used = sum(1 for j in range(N2) if blocks[1][:, j].nnz())
            chain = nw**3 / 3 + used * nw**2 + used * nw * N2  # gm_chain's multiply-adds
            if step.n_instructions() < sens.n_instructions() + chain:
                del pieces["sens"]
                pieces["step_jacobian"] = step
    return pieces


def _step_jacobian(sens: ca.Function, name: str) -> ca.Function:
    """``(w, z0, h) -> dz1/dz0 = dz1/dz0|_w - dz1/dw (dr/dw)^-1 dr/dz0`` (dense ``(nz, nz)``) of
    the sensitivities ``sens`` as one SX function: the solve by :func:`solve_block_triangular`,
    column by column, only for the columns of ``dr/dz0`` that are not structurally zero, common
    subexpressions eliminated. Used for the inlined (small) kernels where it has fewer
    instructions than ``sens`` plus the multiply-adds of the driver's dense elimination
    (``gm_chain``): measured on the sleigh's midpoint, 1.8 against 3.2 us per step with its
    Jacobian on R^3 (3196 instructions against 771 + ~3000), but 5.8 against 4.6 us on SE(2)
    (6182 against 1730 + ~3000), where the elimination is kept."""
    args = [ca.SX.sym(sens.name_in(i), sens.sparsity_in(i)) for i in range(sens.n_in())]
    A, B, C, E = (ca.sparsify(v) for v in sens.call(args))
    columns = [
        ca.SX(A.shape[0], 1) if B[:, j].nnz() == 0 else solve_block_triangular(A, B[:, j]) for j in range(B.shape[1])
    ]
    return ca.Function(name, args, [ca.densify(E - C @ ca.horzcat(*columns))], {"cse": True})


def basis_metric_function(ocp) -> ca.Function:
    """``basis_g(z) -> G_D`` at ``q`` of ``z``, the metric on ``D``, ``(k*k,)`` column-major
    (dense). The driver bounds its condition numerically at each state (``gm_condition_bound``,
    as :func:`basis_condition`): a symbolic determinant of ``G_D`` grows exponentially with
    ``k`` (a TIAGo with its arm free, ``k = 48``, did not finish in minutes). Cached on the problem."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    with _LOCK:
        if "basis_g" not in cache:
            d = ocp.system.distribution
            z = ca.SX.sym("z", _state_size(ocp))
            G = ca.Function("G_D", [ocp.system.robot.q], [d.G_D])(z[: _configuration_size(ocp)])
            cache["basis_g"] = ca.Function("basis_g", [z], [ca.densify(ca.vec(G))], {"cse": True})
        return cache["basis_g"]


def basis_condition(ocp, z) -> float:
    """``det(G_D) / trace(G_D)^k`` at ``q`` of ``z`` ``(nz,)``, in numbers: a lower bound of
    ``1 / cond(G_D)`` (``G_D`` is symmetric positive semi-definite, so ``lambda_min / lambda_max
    >= det / lambda_max^k >= det / trace^k``); 0 where ``G_D`` is not positive definite or not
    finite, 1 for ``k = 0``. The driver's ``gm_condition_bound`` computes the same by a Cholesky
    factorisation."""
    k = ocp.system.distribution.k
    if k == 0:
        return 1.0
    G = np.array(basis_metric_function(ocp)(z)).reshape(k, k, order="F")
    trace = float(np.trace(G))
    try:
        L = np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        return 0.0
    pivots = np.diag(L) ** 2
    return float(np.prod(pivots / trace)) if np.all(np.isfinite(pivots)) and trace > 0 else 0.0
