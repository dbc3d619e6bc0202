"""The compiled path: a whole run of a method in one call of generated C code.

:func:`integrate_compiled` returns the same :class:`~geomech.trajectory.Trajectory` as the
Python reference loop of :func:`geomech.integrate` (one casadi call per Newton iteration), and
:func:`integrate_batch` runs many initial conditions on several threads.

How a step is compiled. Each kernel ``r(w; z0, h) = 0``, ``z1 = out(w; z0, h)`` of a method
(:class:`~geomech.integrators.base.Kernel`, written once by ``Kernel.build``) becomes four
casadi SX functions::

    guess(z0, h)             -> (w_0, J)       the kernel's predictor (and M's data, if any)
    residual(w, z0, h)       -> (r, |r|)
    correct(w, r, J, z0, h)  -> w - M^{-1} r
    output(w, z0, h)         -> z1

``|r|`` is the inf-norm relative to ``max(1, |z0|_inf)``, as in the reference Newton. The
iteration matrix ``M`` is, for ``newton="chord"`` (the default), the Jacobian ``dr/dw`` at
``h = 0``: a constant matrix for the chart lifts and the Runge-Kutta methods (inverted once, in
numbers), and for the projected map a block-triangular one evaluated at the predictor (its
nonzeros ``J``). The chord iteration needs no second derivative of ``X_H``, contracts by
``O(h)`` per iteration and costs one residual; ``newton="newton"`` uses the exact ``dr/dw`` at
every iterate (quadratic convergence, one Hessian of ``H`` per iteration). Linear systems are
solved symbolically through the block-triangular form of ``M``.

casadi generates C for these functions; a small C driver (below) loops over the steps and the
kernels and iterates each kernel until the reference's convergence test holds (a loop with an
early exit, which a fixed unrolling inside ``mapaccum`` cannot have: it does the 3 to 6
iterations a step needs, not the worst case; and it saves casadi's per-call overhead, 0.2 us a
step, a quarter of a sleigh step)::

    |r_j| <= tol   or   (|r_j| <= NEWTON_FLOOR and |r_j| > |r_{j-1}| / 2)

(for the chord a stall counts only if some iteration contracted the residual by ``CHORD_STALL``
or more: a residual that stalls after contracting fast is round-off, one that
contracts slowly is not yet converged; the chord gives a step up when an iteration above
``NEWTON_FLOOR`` contracts by less than ``CHORD_SLOW``). A chord iterate that passes gets one
more correction: the chord converges linearly, so the accepted residual sits near the
tolerance, where Newton's last iterate lies far below it; without it the midpoint method kept
the paper's ``phi_d`` only to 5e-13 instead of 3e-15. A step that does not converge in
``max_iter`` iterations, or whose state is not finite, stops the run; the step is then redone by
the Python reference (which raises :class:`~geomech.errors.NewtonConvergenceError` naming the
step, time and residual, or :class:`~geomech.errors.SolverError`), and the compiled run goes on
from the next step. With ``newton="auto"`` many such steps switch the rest of the run to
``newton="newton"``. The driver also writes ``det(G_D) / trace(G_D)^k`` of each state, a lower
bound of ``1 / cond(G_D)``; only where it does not clear the reference's degeneracy threshold is
the exact check (:meth:`~geomech.distribution.Distribution.check_along`) run.

:func:`integrate_batch` calls the driver from a thread pool (ctypes releases the GIL), one
trajectory per call, so each trajectory is computed exactly as by :func:`integrate_compiled`.

The shared library is cached in ``$GEOMECH_CACHE`` (default ``~/.cache/geomech``) under the
sha256 of the serialized casadi functions, the driver source, the compiler command and the
casadi version: a second run loads it, a changed model or method compiles anew. Without a C
compiler (``backend="casadi"``) the same functions run in casadi's virtual machine, unrolled for
a fixed number of iterations and accumulated over the steps with ``mapaccum``.

Only problems whose Hamiltonian is an SX expression (``ocp.symbol is casadi.SX``: the costs
quadratic in ``u``) are compiled; :func:`applies` says whether a problem and method qualify.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from . import integrators
from .distribution import DEGENERACY_CONDITION
from .errors import GeomechInputError, GeomechWarning, NewtonConvergenceError, SolverError
from .integrate import check_newton_options, time_grid
from .integrators.base import NEWTON_FLOOR, NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure
from .trajectory import Trajectory

#: Newton variants of the compiled step (see the module docstring)
NEWTON_MODES = ("auto", "chord", "newton")
#: backends: generated C (``"c"``), casadi's virtual machine (``"casadi"``), or the first that works
BACKENDS = ("auto", "c", "casadi")
#: iterations unrolled per kernel by the casadi backend (chord, newton)
CASADI_ITERATIONS = {"chord": 8, "newton": 4}
#: compiler flags for the generated C
CFLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-fno-math-errno")
#: the chord accepts a stalled residual as round-off only after a contraction by this factor
CHORD_STALL = 0.1
#: a chord iteration that contracts the residual by less than this (from the third on) gives up
CHORD_SLOW = 0.3
#: with newton="auto", more fallback steps than this fraction (and than 10) switch to "newton"
ESCALATE_FRACTION = 0.01

_LOCK = threading.Lock()


# -- public API ---------------------------------------------------------------------------------
def applies(ocp, method) -> bool:
    """Whether the compiled path can run ``method`` on ``ocp`` (an SX Hamiltonian)."""
    integrators.get(method)
    return getattr(ocp, "symbol", None) is ca.SX


def cache_dir() -> Path:
    """The directory of compiled libraries: ``$GEOMECH_CACHE`` or ``~/.cache/geomech``."""
    return Path(os.environ.get("GEOMECH_CACHE") or Path.home() / ".cache" / "geomech")


def integrate_compiled(ocp, z0, T, h, method="midpoint", *, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER,
                       progress=None, newton="auto", backend="auto") -> Trajectory:
    """:func:`geomech.integrate` by the compiled path: same arguments, same :class:`Trajectory`,
    same errors (see the module docstring).

    ``newton``: ``"auto"`` (chord, switching to Newton if the chord fails often), ``"chord"`` or
    ``"newton"``. ``backend``: ``"auto"`` (C if a compiler works, else casadi), ``"c"``, ``"casadi"``.
    ``newton_iterations`` of the result counts the iterations of the compiled iteration (chord
    iterations for the chord), and the reference's for steps the reference redid.
    """
    integrator, z, t = _check(ocp, z0, T, h, method, tol, max_iter, newton, backend)
    start = time.perf_counter()
    runner = _Run(ocp, integrator, t, tol, int(max_iter), newton, backend, progress)
    Z, iterations = runner.run(z)
    return Trajectory(ocp, t, Z, integrator.name, iterations, time.perf_counter() - start)


def integrate_batch(ocp, Z0, T, h, method="midpoint", *, threads=2, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER,
                    newton="auto", backend="auto") -> list[Trajectory]:
    """Integrate ``B`` initial conditions ``Z0`` ``(B, 2N)`` on ``threads`` threads: a list of ``B``
    :class:`Trajectory` s on the same time grid, each equal to ``integrate_compiled(ocp, Z0[b], ...)``
    (the same compiled code runs each one). ``seconds`` of each is the wall time of the batch.
    """
    Z0 = np.asarray(Z0, dtype=float)
    if Z0.ndim != 2 or Z0.shape[1] != 2 * ocp.N:
        raise GeomechInputError(f"Z0 must have shape (B, 2N) = (B, {2 * ocp.N}), got shape {Z0.shape}")
    threads = int(threads)
    if threads < 1:
        raise GeomechInputError(f"threads must be >= 1, got {threads}")
    integrator, _, t = _check(ocp, Z0[0] if len(Z0) else None, T, h, method, tol, max_iter, newton, backend)
    starts = [ocp.check_state(z, f"Z0[{b}]") for b, z in enumerate(Z0)]
    start = time.perf_counter()
    runner = _Run(ocp, integrator, t, tol, int(max_iter), newton, backend, None)
    runner.prepare()  # compile once, before the threads start
    with ThreadPoolExecutor(max_workers=threads) as pool:
        results = list(pool.map(runner.run, starts))
    seconds = time.perf_counter() - start
    return [Trajectory(ocp, t, Z, integrator.name, its, seconds) for Z, its in results]


# -- checks ---------------------------------------------------------------------------------------
def _check(ocp, z0, T, h, method, tol, max_iter, newton, backend):
    integrator = integrators.get(method)
    if not applies(ocp, integrator):
        raise GeomechInputError(
            "the compiled path needs a Hamiltonian written in casadi SX (a cost quadratic in u); "
            "this problem's is MX: use geomech.integrate(..., backend='python')")
    if newton not in NEWTON_MODES:
        raise GeomechInputError(f"newton must be one of {NEWTON_MODES}, got {newton!r}")
    if backend not in BACKENDS:
        raise GeomechInputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    z = None if z0 is None else ocp.check_state(z0)
    t = time_grid(T, h)
    check_newton_options(tol, max_iter)
    return integrator, z, t


# -- one run with fallback ------------------------------------------------------------------------
class _Run:
    """A run of one method on one time grid; ``run(z0)`` is thread-safe once prepared."""

    def __init__(self, ocp, integrator, t, tol, max_iter, newton, backend, progress):
        self.ocp, self.integrator, self.t = ocp, integrator, t
        self.tol, self.max_iter, self.progress = tol, max_iter, progress
        self.mode = "chord" if newton in ("auto", "chord") else "newton"
        self.escalate = newton == "auto"
        self.backend = backend
        self.hs = np.diff(t)
        self._basis_condition = basis_condition_function(ocp)

    def prepare(self):
        return compiled_method(self.ocp, self.integrator, self.mode, self.backend)

    def run(self, z0):
        steps = self.hs.size
        Z = np.empty((steps + 1, z0.size))
        Z[0] = z0
        iterations = np.zeros(steps, dtype=int)
        ratio = np.full(steps, np.nan)  # det(G_D) / trace(G_D)^k at Z[1:], where the compiled run gives it
        mode, fallbacks, i = self.mode, 0, 0
        chunk = steps if self.progress is None else max(1, steps // 100)
        while i < steps:
            method = compiled_method(self.ocp, self.integrator, mode, self.backend)
            n = min(chunk, steps - i)
            done = method.run(Z[i:i + n + 1], self.hs[i:i + n], self.tol, self.max_iter, iterations[i:i + n],
                              ratio[i:i + n])
            i += done
            if done < n:  # step i did not converge, or its state is not finite: redo it by the reference
                if not np.all(np.isfinite(Z[i + 1])) and method.last_converged:
                    self._non_finite(i + 1)
                Z[i + 1], iterations[i] = self._reference_step(Z[i], i)
                if not np.all(np.isfinite(Z[i + 1])):
                    self._non_finite(i + 1)
                ratio[i] = float(self._basis_condition(Z[i + 1]))
                i += 1
                fallbacks += 1
                if self.escalate and mode == "chord" and fallbacks > max(10, ESCALATE_FRACTION * i):
                    mode = "newton"
            if self.progress is not None:
                self.progress(i, steps)
        # the reference's check that the basis does not degenerate along the trajectory: exact
        # (an SVD per state) unless the cheap bound 1 / cond(G_D) >= det(G_D) / trace(G_D)^k clears every state
        if not np.all(ratio > 1.0 / DEGENERACY_CONDITION):
            self.ocp.system.distribution.check_along(Z[:, :self.ocp.n], self.t)
        return Z, iterations

    def _reference_step(self, z, i):
        hi = self.hs[i]
        try:
            return integrators.step(self.integrator, self.ocp, z, hi, self.tol, self.max_iter)
        except NewtonFailure as failure:
            raise NewtonConvergenceError(
                f"{self.integrator.name}: Newton did not converge at step {i} (t = {self.t[i]:.6g}, h = {hi:.3g}): "
                f"residual {failure.residual:.3e} after {failure.iterations} iterations; try a smaller h "
                "or a larger max_iter", step=i, time=float(self.t[i]), residual=failure.residual,
                iterations=failure.iterations) from None

    def _non_finite(self, i):
        raise SolverError(f"{self.integrator.name}: non-finite state at step {i} (t = {self.t[i]:.6g}); "
                          "try a smaller h")


# -- symbolic pieces ------------------------------------------------------------------------------
def solve_block_triangular(A: ca.SX, b: ca.SX) -> ca.SX:
    """``x`` with ``A x = b`` for a square SX ``A``: block by block along the block-triangular
    form of ``A``'s sparsity, each diagonal block by casadi's symbolic solve."""
    n = A.shape[0]
    nb, rowperm, colperm, rowblock, colblock, _, _ = A.sparsity().btf()
    blocks = [(rowperm[rowblock[i]:rowblock[i + 1]], colperm[colblock[i]:colblock[i + 1]]) for i in range(nb)]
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


def _relative_norm(r, z):
    return ca.mmax(ca.fabs(r)) / ca.fmax(1, ca.mmax(ca.fabs(z)))


def kernel_functions(kernel, index: int, N2: int, mode: str) -> dict:
    """The casadi SX functions of one kernel (module docstring): ``guess(z0, h) -> (w_0, J)``,
    ``residual(w, z0, h) -> (r, |r|)``, ``correct(w, r, J, z0, h) -> w - M^{-1} r`` and
    ``output(w, z0, h) -> z1``; explicit kernels (``nw = 0``) have only ``output(z0, h) -> z1``.
    The residual is one function, called from the first and from every later iteration, so the
    generated code holds the vector field twice (predictor, residual), not once per use.
    """
    opts = {"cse": True}
    nw = kernel.nw
    w, z, h = ca.SX.sym("w", nw), ca.SX.sym("z", N2), ca.SX.sym("h")
    w_guess, r, z1 = kernel.build(w, z, h)
    name = f"k{index}"
    if nw == 0:
        return {"output": ca.Function(f"{name}_out", [z, h], [z1], opts)}
    rw = ca.SX.sym("r", nw)
    if mode == "chord":
        J0 = ca.jacobian(ca.substitute(r, h, ca.SX(0)), w)
        if J0.is_constant():
            inverse = np.linalg.inv(np.array(ca.DM(J0)))
            inverse[np.abs(inverse) <= 1e-14 * np.abs(inverse).max()] = 0.0
            jn, data, dw = ca.SX.sym("J", 0), ca.SX(0, 1), ca.sparsify(ca.DM(inverse)) @ rw
        else:
            jn = ca.SX.sym("J", J0.nnz())
            data = ca.Function("J0", [w, z], [ca.vertcat(*J0.nonzeros())])(w_guess, z)
            dw = solve_block_triangular(ca.SX(J0.sparsity(), jn), rw)
    else:
        jn, data = ca.SX.sym("J", 0), ca.SX(0, 1)
        dw = solve_block_triangular(ca.jacobian(r, w), rw)
    return {
        "guess": ca.Function(f"{name}_guess", [z, h], [w_guess, data], opts),
        "residual": ca.Function(f"{name}_res", [w, z, h], [r, _relative_norm(r, z)], opts),
        "correct": ca.Function(f"{name}_corr", [w, rw, jn, z, h], [w - dw], opts),
        "output": ca.Function(f"{name}_out", [w, z, h], [z1], opts),
        "nw": nw,
        "nj": jn.numel(),
    }


# -- the compiled method --------------------------------------------------------------------------
def compiled_method(ocp, integrator, mode="chord", backend="auto"):
    """The compiled form of ``integrator`` on ``ocp`` (cached on the problem): a
    :class:`CompiledC` or, without a working C compiler, a :class:`CompiledCasadi`."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    key = (integrator.cache_key(), mode, backend)
    with _LOCK:
        if key not in cache:
            kernels = integrator.kernels(ocp)
            pieces = [(kernel_functions(k, i, 2 * ocp.N, mode), fraction) for i, (k, fraction) in enumerate(kernels)]
            method = None
            if backend in ("auto", "c"):
                try:
                    method = CompiledC(pieces, 2 * ocp.N, mode, basis_condition_function(ocp))
                except CompilerUnavailable as exc:
                    if backend == "c":
                        raise
                    warnings.warn(f"{exc}; running the compiled path in casadi's virtual machine instead "
                                  "(slower)", GeomechWarning, stacklevel=4)
            cache[key] = method or CompiledCasadi(pieces, 2 * ocp.N, mode)
        return cache[key]


def basis_condition_function(ocp) -> ca.Function:
    """``basis_gd(z) = det(G_D) / trace(G_D)^k`` at ``q`` of ``z``: a lower bound of
    ``1 / cond(G_D)`` (``G_D`` is symmetric positive semi-definite, so
    ``lambda_min / lambda_max >= det / lambda_max^k >= det / trace^k``). Cached on the problem."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    if "basis_gd" not in cache:
        cache["basis_gd"] = _basis_condition_function(ocp)
    return cache["basis_gd"]


def _basis_condition_function(ocp) -> ca.Function:
    d = ocp.system.distribution
    z = ca.SX.sym("z", 2 * ocp.N)
    G = ca.Function("G_D", [ocp.system.robot.q], [d.G_D])(z[:ocp.n])
    ratio = ca.det(G) / ca.trace(G) ** d.k if d.k else ca.SX(1)
    return ca.Function("basis_gd", [z], [ratio], {"cse": True})


class CompilerUnavailable(RuntimeError):
    """No working C compiler (set ``CC``, or use ``backend="casadi"``)."""


_DRIVER = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GM_EXPORT __attribute__((visibility("default")))
#define N2 @N2@

/* The reference's test; for the chord a stall counts as round-off only if some iteration
   contracted the residual by CHORD_STALL or more (drop: the smallest ratio so far). */
static int gm_converged(double rn, double rp, double drop, double tol, double floor_, int chord) {
  if (rn <= tol) return 1;
  if (rn <= floor_ && rn > 0.5 * rp) return chord ? (drop <= @STALL@) : 1;
  return 0;
}

typedef int (*gm_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

/* Run n steps from Z[0] (row-major (n+1, N2)) with step sizes hs (n,). Writes Z[1..], the
   iterations of each step (its), det(G_D) / trace(G_D)^k at each new state (gd), and
   info[0] = 1 if the last step stopped by non-convergence.
   Returns the number of steps done; a return value < n stops at the first step that did not
   converge or whose state is not finite (that state is written). */
GM_EXPORT long @ENTRY@(const double* hs, long n, double tol, double floor_, long max_iter,
                        double* Z, long* its, double* info, double* gd) {
  casadi_int iw[@IW@ + 1];
  double *wrk = (double*) malloc(sizeof(double) * (@W@ + 1));
  double *buf = (double*) malloc(sizeof(double) * (3 * @NW@ + @NJ@ + 2 * N2 + 4));
  double *w = buf, *w2 = w + @NW@, *r = w2 + @NW@, *jn = r + @NW@;
  double *za = jn + @NJ@, *zb = za + N2;
  const casadi_real* arg[@ARG@ + 1];
  casadi_real* res[@RES@ + 1];
  long i, j;
  info[0] = 0;
  for (i = 0; i < n; i++) {
    long total = 0;
    int ok = 1;
    double *zout = Z + (i + 1) * N2;
    memcpy(za, Z + i * N2, sizeof(double) * N2);
@KERNELS@
    memcpy(zout, za, sizeof(double) * N2);
    its[i] = total;
    arg[0] = zout; res[0] = gd + i;
    basis_gd(arg, res, iw, wrk, 0);
    if (!ok) { info[0] = 1; free(wrk); free(buf); return i; }
    for (j = 0; j < N2; j++) if (!isfinite(zout[j])) { free(wrk); free(buf); return i; }
  }
  free(wrk); free(buf);
  return n;
}
"""

_IMPLICIT = r"""
    {  /* kernel @K@: implicit, nw = @KNW@ */
      double hk = @FRAC@ * hs[i], rn, rp = INFINITY, drop = 1.0, *t;
      long it = 0;
      arg[0] = za; arg[1] = &hk; res[0] = w; res[1] = jn;
      k@K@_guess(arg, res, iw, wrk, 0);
      arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = r; res[1] = &rn;
      k@K@_res(arg, res, iw, wrk, 0);
      while (!gm_converged(rn, rp, drop, tol, floor_, @CHORD@)) {
        if (it >= max_iter || !(rn < 1e300) || (@CHORD@ && it >= 2 && rn > floor_ && rn > @SLOW@ * rp)) {
          ok = 0;
          break;
        }
        arg[0] = w; arg[1] = r; arg[2] = jn; arg[3] = za; arg[4] = &hk; res[0] = w2;
        k@K@_corr(arg, res, iw, wrk, 0);
        t = w; w = w2; w2 = t;
        rp = rn;
        arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = r; res[1] = &rn;
        k@K@_res(arg, res, iw, wrk, 0);
        if (rn < drop * rp) drop = rn / rp;
        it++;
      }
      if (@CHORD@ && ok && rn > 0) {  /* polish: one more chord correction (see the docstring) */
        arg[0] = w; arg[1] = r; arg[2] = jn; arg[3] = za; arg[4] = &hk; res[0] = w2;
        k@K@_corr(arg, res, iw, wrk, 0);
        t = w; w = w2; w2 = t;
        it++;
      }
      total += it;
      arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = zb;
      k@K@_out(arg, res, iw, wrk, 0);
      t = za; za = zb; zb = t;
      if (!ok) { memcpy(zout, za, sizeof(double) * N2); its[i] = total; info[0] = 1; free(wrk); free(buf); return i; }
    }
"""

_EXPLICIT = r"""
    {  /* kernel @K@: explicit */
      double hk = @FRAC@ * hs[i], *t;
      arg[0] = za; arg[1] = &hk; res[0] = zb;
      k@K@_out(arg, res, iw, wrk, 0);
      t = za; za = zb; zb = t;
    }
"""


def _compiler():
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")
    if not cc:
        raise CompilerUnavailable("no C compiler found (set CC, or use backend='casadi')")
    return cc


class CompiledC:
    """A method compiled to C (the driver above and the kernels' functions), loaded with ctypes:
    ``run(Z, hs, tol, max_iter, its, ratio) -> steps done`` fills ``Z[1:]``. ``path`` is the
    cached library, ``compiled_now`` whether this object compiled it."""

    def __init__(self, pieces, N2, mode, basis_gd):
        self.N2, self.mode = N2, mode
        functions = [f for p, _ in pieces for k, f in p.items() if isinstance(f, ca.Function)] + [basis_gd]
        sizes = np.array([(f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()) for f in functions])  # (arg, res, iw, w)
        nw = max([p.get("nw", 0) for p, _ in pieces] + [1])
        nj = max([p.get("nj", 0) for p, _ in pieces] + [1])
        kernels = []
        for index, (p, fraction) in enumerate(pieces):
            template = _EXPLICIT if "guess" not in p else _IMPLICIT
            kernels.append(template.replace("@K@", str(index)).replace("@KNW@", str(p.get("nw", 0)))
                           .replace("@FRAC@", repr(float(fraction))).replace("@CHORD@", "1" if mode == "chord" else "0")
                           .replace("@SLOW@", repr(CHORD_SLOW)))
        driver = (_DRIVER.replace("@N2@", str(N2)).replace("@STALL@", repr(CHORD_STALL)).replace("@NW@", str(nw)).replace("@NJ@", str(nj))
                  .replace("@ARG@", str(max(sizes[:, 0].max(), 5))).replace("@RES@", str(max(sizes[:, 1].max(), 4)))
                  .replace("@IW@", str(sizes[:, 2].max())).replace("@W@", str(sizes[:, 3].max()))
                  .replace("@KERNELS@", "".join(kernels)))
        cc = _compiler()
        digest = hashlib.sha256()
        for part in [ca.__version__, cc, " ".join(CFLAGS), driver] + [f.serialize() for f in functions]:
            digest.update(part.encode())
        key = digest.hexdigest()
        self.key = key
        self.entry = f"gm_run_{key[:16]}"
        directory = cache_dir()
        self.path = directory / f"gm_{key[:32]}.so"
        self.compiled_now = False
        if not self.path.is_file():
            self._build(functions, driver.replace("@ENTRY@", self.entry), cc, directory)
            self.compiled_now = True
        library = ctypes.CDLL(str(self.path))
        fn = getattr(library, self.entry)
        fn.restype = ctypes.c_long
        fn.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_double, ctypes.c_double, ctypes.c_long,
                       ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._fn, self._library = fn, library
        self._local = threading.local()

    def _build(self, functions, driver, cc, directory):
        try:
            directory.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=directory) as tmp:
                self._compile(functions, driver, cc, tmp)
        except OSError as exc:
            raise CompilerUnavailable(f"cannot write the cache directory {directory} ({exc}); set GEOMECH_CACHE "
                                      "to a writable directory") from None

    def _compile(self, functions, driver, cc, tmp):
        generator = ca.CodeGenerator("gm_kernels.c", {"with_header": True, "with_export": False})
        for f in functions:
            generator.add(f)
        generator.generate(tmp + os.sep)
        source = Path(tmp) / "gm_run.c"
        source.write_text('#include "gm_kernels.c"\n' + driver)
        target = Path(tmp) / "gm.so"
        command = [cc, *CFLAGS, str(source), "-o", str(target), "-lm"]
        try:
            proc = subprocess.run(command, cwd=tmp, capture_output=True, text=True)
        except OSError as exc:
            raise CompilerUnavailable(f"could not run the C compiler {cc!r}: {exc}") from None
        if proc.returncode != 0:
            raise CompilerUnavailable(f"the C compiler failed ({' '.join(command)}):\n{proc.stderr[-2000:]}")
        os.replace(target, self.path)  # atomic: concurrent runs see the whole library or none

    @property
    def last_converged(self):
        return getattr(self._local, "converged", True)

    def run(self, Z, hs, tol, max_iter, its, ratio):
        """Steps ``hs`` ``(n,)`` from ``Z[0]`` into ``Z[1:]`` (a C-contiguous ``(n+1, 2N)`` view),
        ``its`` and ``ratio`` (``basis_gd`` of each new state) ``(n,)``; returns the number of
        converged steps with finite states."""
        hs = np.ascontiguousarray(hs, dtype=float)
        out_its = np.zeros(hs.size, dtype=np.int64)
        out_ratio = np.empty(hs.size)
        info = np.zeros(1)
        assert Z.flags.c_contiguous and Z.dtype == np.float64
        done = self._fn(hs.ctypes.data, hs.size, tol, NEWTON_FLOOR, max_iter, Z.ctypes.data,
                        out_its.ctypes.data, info.ctypes.data, out_ratio.ctypes.data)
        its[:done] = out_its[:done]
        ratio[:done] = out_ratio[:done]
        self._local.converged = info[0] == 0
        return int(done)


class CompiledCasadi:
    """A method run by casadi's virtual machine: the iterations unrolled a fixed number of times
    (:data:`CASADI_ITERATIONS`), ``mapaccum`` over the steps, the convergence test in numpy."""

    def __init__(self, pieces, N2, mode):
        self.N2, self.mode = N2, mode
        self.K = K = CASADI_ITERATIONS[mode]
        z, h = ca.SX.sym("z", N2), ca.SX.sym("h")
        zz, norms = z, []
        for p, fraction in pieces:
            hk = fraction * h
            if "guess" not in p:
                zz = p["output"](zz, hk)
                continue
            w, jn = p["guess"](zz, hk)
            r, rn = p["residual"](w, zz, hk)
            kernel_norms = [rn]
            for _ in range(K):
                w = p["correct"](w, r, jn, zz, hk)
                r, rn = p["residual"](w, zz, hk)
                kernel_norms.append(rn)
            norms.append(ca.vertcat(*kernel_norms))
            zz = p["output"](w, zz, hk)
        self.kernels = len(norms)
        self.step = ca.Function("gm_step", [z, h], [zz, ca.vertcat(*norms) if norms else ca.SX(0, 1)], {"cse": True})
        self._maps = {}
        self._local = threading.local()

    @property
    def last_converged(self):
        return getattr(self._local, "converged", True)

    def run(self, Z, hs, tol, max_iter, its, ratio):
        n = hs.size
        if n not in self._maps:
            self._maps[n] = self.step.mapaccum(n)
        Zs, R = self._maps[n](Z[0], hs.reshape(1, -1))
        Zs = np.array(Zs).T.reshape(n, self.N2)
        K = self.K
        R = np.array(R).reshape(self.kernels, K + 1, n) if self.kernels else np.zeros((0, K + 1, n))
        first = np.full((self.kernels, n), K + 1)
        drop = np.ones_like(R[:, 0])
        for j in range(K + 1):  # the first iterate that passes the driver's test (see gm_converged)
            rn = R[:, j]
            rp = R[:, j - 1] if j >= 1 else np.full_like(rn, np.inf)
            if j >= 1:
                with np.errstate(divide="ignore", invalid="ignore"):
                    drop = np.fmin(drop, rn / rp)
            stalled = (rn <= NEWTON_FLOOR) & (rn > 0.5 * rp)
            if self.mode == "chord":
                stalled &= drop <= CHORD_STALL
            passed = (rn <= tol) | stalled
            first = np.where((first > K) & passed, j, first)
        bad = (first > min(K, max_iter)).any(axis=0) | ~np.isfinite(Zs).all(axis=1)
        done = int(np.argmax(bad)) if bad.any() else n
        Z[1:done + 1] = Zs[:done]
        its[:done] = first[:, :done].sum(axis=0)
        self._local.converged = True
        if done < n:
            Z[done + 1] = Zs[done]
            self._local.converged = not (first[:, done] > min(K, max_iter)).any()
        return done


__all__ = ["integrate_compiled", "integrate_batch", "applies", "cache_dir", "compiled_method",
           "kernel_functions", "solve_block_triangular", "CompiledC", "CompiledCasadi", "CompilerUnavailable"]
