"""The compiled path: a whole run of a method in one call of generated C code.

:func:`integrate_compiled` returns the same :class:`~geomech.trajectory.Trajectory` as the
Python reference loop of :func:`geomech.integrate` (one casadi call per Newton iteration), and
:func:`integrate_batch` runs many initial conditions on several threads.

How a step is compiled. Each kernel ``r(w; z0, h) = 0``, ``z1 = out(w; z0, h)`` of a method
(:class:`~geomech.integrators.base.Kernel`, written once by ``Kernel.build``) becomes four
casadi functions::

    guess(z0, h)             -> (w_0, J)       the kernel's predictor (and M's data, if any)
    residual(w, z0, h)       -> r
    correct(w, r, J, z0, h)  -> w - M^{-1} r
    output(w, z0, h)         -> z1

The driver takes ``|r|``, the inf-norm relative to ``max(1, |z0|_inf)``, as in the reference
Newton (in C: a loop of comparisons, where casadi's ``mmax`` calls libm's ``fmax`` per entry,
a fifth of a sleigh step). The
iteration matrix ``M`` is, for ``newton="chord"`` (the default), the Jacobian ``dr/dw`` at
``h = 0``: a constant matrix for the chart lifts and the Runge-Kutta methods (inverted once, in
numbers), and for the projected map a block-triangular one evaluated at the predictor (its
nonzeros ``J``). The chord iteration needs no second derivative of ``X_H``, contracts by
``O(h)`` per iteration and costs one residual; ``newton="newton"`` uses the exact ``dr/dw`` at
every iterate (quadratic convergence, one Hessian of ``H`` per iteration). Linear systems are
solved symbolically through the block-triangular form of ``M``.

Size linear in the vector field's. The kernels are built in casadi MX on a view of the problem
(:class:`KernelView`) whose Hamiltonian gradient is one SX function with common subexpressions
eliminated and whose ``X_H`` calls that gradient (when ``X_H`` is a signed permutation of it, as
for every problem today), so a step's functions *call* the gradient: an RK4 step calls it four
times, the midpoint's predictor and residual once each, and casadi's code generator emits it
once per library (with the derivatives ``newton="newton"`` needs, once each). Only when the
vector field is small (at most :data:`INLINE_LIMIT` casadi instructions: the sleigh, short
trailer chains) are the four functions expanded into SX and simplified as a whole, which is
faster for tiny problems (a kernel that cannot be built in MX is expanded too). Compiler flags,
measured with gcc 12: small code (at most :data:`O2_LIMIT` bytes) in one unit at ``-O2`` (the
sleigh: the paper experiment's 0.47 us per midpoint step); larger code is split, each generated
function over :data:`SPLIT_LIMIT` bytes in a translation unit of its own, compiled in parallel
(one compiler per CPU), at ``-O1`` (on a 15k-instruction gradient 2/3 of ``-O2``'s compile time,
the same speed), at ``-O0`` if it runs once per step only (the projected map's chord matrix) or
is over :data:`O0_LIMIT` bytes (gcc's register allocation at ``-O1`` is superlinear in a
function's size: 0.33 MB took 4 s, 1.6 MB over 100 s; at ``-O0`` 2 s, 12 s on a busy machine;
``-O0`` code runs 2.3x slower).

casadi generates C for these functions; a small C driver (below) loops over the steps and the
kernels and iterates each kernel until the reference's convergence test holds (a loop with an
early exit, which a fixed unrolling inside ``mapaccum`` cannot have: it does the 3 to 6
iterations a step needs, not the worst case; and it saves casadi's per-call overhead, 0.2 us a
step, a quarter of a sleigh step)::

    |r_j| <= tol   or   (|r_j| <= NEWTON_FLOOR and |r_j| > |r_{j-1}| / 2)

(for the chord a stall counts only if some iteration contracted the residual by ``CHORD_STALL``
or more: a residual that stalls after contracting fast is round-off, one that
contracts slowly is not yet converged; the chord gives a step up when an iteration above
``NEWTON_FLOOR`` contracts by less than ``CHORD_SLOW``). Where an iteration contracts the
residual by less than ``CHORD_ACCELERATE`` the rest of the step's iterations are accelerated
(Anderson acceleration of depth 2, ``gm_anderson``: the next iterate from the last three and
their chord steps): on a Lie group the chord matrix misses the step's own rotation of the
momenta (``h ad_v^T``), a complex pair of the iteration's error operator that a depth-2
extrapolation removes (the fast-spinning SE(2) sleigh: 12 iterations per step with the plain
chord, 6 with it; the paper's experiment on R^3 never triggers it). A chord iterate that passes gets one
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

The cache. A library is cached in ``$GEOMECH_CACHE`` (default ``~/.cache/geomech``) under a
sha256 key of what determines its code: the serialized SX kernels of the Python loop
(``integrator.kernels(ocp)``, which the Python loop builds anyway; each kernel serialized once
per problem, also when several methods share it) and ``G_D``, the sources that
turn them into C (:data:`_SOURCES`), this module's limits, the compiler and the casadi version.
The key is computed once per problem and method (kept on the problem); libraries loaded are kept
per process in a dict keyed by it, so another problem object with the same functions loads
nothing; the MX kernels and the C are generated only to compile. Integrity: when a library is
built its sha256 is written to ``<library>.sha256`` (atomically, before the fsynced library is
renamed into place); a library is loaded only from bytes that match it, copied to an anonymous
in-memory file first (Linux ``memfd``), so a cache file truncated or overwritten later cannot
reach the process; a library that does not match is rebuilt, with one
:class:`~geomech.errors.GeomechWarning`. Without a C compiler, ``backend="compiled"`` raises
:class:`CompilerUnavailable` naming ``backend='python'``, and ``"auto"`` runs the Python loop.

First use (``backend="auto"``, the rule for :func:`geomech.integrate`'s default). A library
in memory or in the cache is always used. Otherwise the run starts on the Python reference
loop, which measures its seconds per step (after a first, warm-up step). Once the Python seconds
this run is expected to take (plus those already spent on this problem and method in this
process) reach :data:`ROUGH_MARGIN` times a rough compile estimate (:attr:`MethodSource.rough`,
from the gradient's size) and then the estimate of the generated C (:func:`compile_estimate`,
per translation unit, calibrated with ``bench/first_use.py`` and corrected in-process by the
compiles measured), the library is compiled in a background thread (``nice``, one CPU fewer)
while the run goes on in Python, and the run switches to it when it is loaded. A short run on a
cold cache thus compiles nothing and costs the Python loop plus the key; a long one pays no
wait. A compile still running when a run ends finishes in the background (the next run uses
it); at exit it is stopped and its files removed. Compiling logs ``compiling <method> for
<system> (first use, about <s> s), cached in <dir>`` and ``compiled <method> for <system> in <s>
s`` at INFO on the ``geomech`` logger. ``backend="compiled"`` compiles before the run
(and wait for a compile running in the background).

The flow with its Jacobian (:func:`flow_compiled`, for shooting). A second library per problem
and method adds each kernel's step Jacobian to the driver: for small (inlined) kernels one SX
function ``dz1/dz0 = dz1/dz0|_w - dz1/dw (dr/dw)^-1 dr/dz0`` with the solve written along
``dr/dw``'s block-triangular sparsity (when it has fewer instructions than the alternative), else
the four sensitivities and a dense elimination with partial pivoting in the driver
(``gm_chain``); the driver multiplies them over the kernels and steps. The large kernels'
derivatives are taken one direction at a time (:func:`_jacobian_by_directions`), and with
``newton="newton"`` each step iterates with the previous step's ``dr/dw`` as factored by
``gm_chain`` (:data:`FLOW_REUSE`; Newton's own Jacobian only for the first step, or where that
contracts by less than ``CHORD_SLOW``): one Jacobian per step instead of one per iteration
(measured flows, before the colouring of the columns: TIAGo's base 34 against 54 ms, the diff
drive with its automatic basis 69 against 104 ms). Steps the iteration does not converge are redone by the reference
:func:`geomech.integrators.step_jacobian`.

Only problems whose Hamiltonian is an SX expression (``ocp.symbol is casadi.SX``: the costs
quadratic in ``u``) are compiled; :func:`applies` says whether a problem and method qualify.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import logging
import os
import re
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
from . import arguments
from .arguments import check_newton_options, time_grid
from .integrators.base import CHORD_STALL, NEWTON_FLOOR, NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure, \
    step_with_contraction, suspect_steps
from .trajectory import Trajectory

log = logging.getLogger("geomech")

#: Newton variants of the compiled step (see the module docstring)
NEWTON_MODES = ("auto", "chord", "newton")
#: the backends of the compiled runner: C once it pays, the Python loop until then (``"auto"``,
#: first use), or C compiled first (``"compiled"``); see :mod:`geomech.arguments`
BACKENDS = ("auto", "compiled")
#: compiler flags for the generated C, besides the optimisation level (and ``-shared`` to link)
CFLAGS = ("-fPIC", "-fvisibility=hidden", "-fno-math-errno")
#: generated C larger than this (bytes) is compiled at -O1, smaller at -O2
O2_LIMIT = 150_000
#: bytes of generated C per casadi instruction of the gradient (for :attr:`MethodSource.rough`)
BYTES_PER_INSTRUCTION = 24
#: first use generates the C (and then compiles if it pays) only for a run expected to take this
#: many times the rough compile estimate in Python
ROUGH_MARGIN = 3.0
#: a translation unit larger than this (bytes of C) is compiled at -O0: gcc's register allocation
#: at -O1 grows much faster than linearly in a function's size (measured: 0.33 MB 4.3 s, 1.6 MB
#: over 100 s; -O0: 1.6 MB in 2 s, 12 s on a busy machine), and -O0 code runs about 2.3x slower
O0_LIMIT = 700_000
#: a generated function larger than this (bytes of C) gets its own translation unit
SPLIT_LIMIT = 60_000
#: vector fields with at most this many casadi instructions are inlined into each kernel function
INLINE_LIMIT = 2000
#: the (gradient, vector field) function attributes of a problem that :class:`KernelView` replaces
VIEWED = (("chart_gradient_fn", "chart_vector_field_fn"), ("gradient_fn", "vector_field_fn"))
#: the compile-time model of :func:`compile_estimate`: seconds = fixed + per_MB * (MB of C), per
#: optimisation level (gcc 12 on the reference machine of bench/README.md, fitted by bench/first_use.py)
COMPILE_SECONDS = {"-O0": (0.1, 3.0), "-O1": (0.2, 13.0), "-O2": (0.2, 20.0)}
#: a chord iteration that contracts the residual by less than this (from the third on) gives up
CHORD_SLOW = 0.3
#: a chord iteration that contracts the residual by less than this switches the rest of the step's
#: iterations to Anderson acceleration (depth 2, see the module docstring)
CHORD_ACCELERATE = 0.05
#: in a library with the Jacobian (large kernels, newton="newton"), each implicit step iterates with
#: the previous step's factored dr/dw (from its sensitivities) and turns to Newton only if that
#: contracts by less than CHORD_SLOW (see flow_compiled)
FLOW_REUSE = True
#: flow_compiled(block=False) compiles once the Python step Jacobians have taken this share of the
#: library's rough compile estimate (the rent-or-buy rule, see flow_compiled)
FLOW_COMPILE_SHARE = 0.25
#: with newton="auto", more fallback steps than this fraction (and than 10) switch to "newton"
ESCALATE_FRACTION = 0.01

_LOCK = threading.RLock()
#: libraries loaded in this process, by key: (ctypes library, entry point, memfd or None)
_LOADED: dict = {}
#: compiles running in the background, by key: _Build
_BUILDS: dict = {}
#: compiler processes running (killed at exit), with their temporary directories
_ACTIVE: dict = {}


#: the modules whose source shapes the generated code (with the serialized kernels: the cache key)
_SOURCES = ("compiled.py", "control.py", "discretization.py", "integrators")


def _source_digest() -> str:
    """sha256 of :data:`_SOURCES` (computed once per process)."""
    with _LOCK:
        if not _DIGEST:
            digest = hashlib.sha256()
            root = Path(__file__).resolve().parent
            for name in _SOURCES:
                path = root / name
                for file in sorted(path.glob("*.py")) if path.is_dir() else [path]:
                    digest.update(file.name.encode() + b"\0" + file.read_bytes() + b"\0")
            _DIGEST.append(digest.hexdigest())
        return _DIGEST[0]


_DIGEST: list = []


def _state_size(ocp) -> int:
    return getattr(ocp, "nz", 2 * ocp.N)


def _configuration_size(ocp) -> int:
    return getattr(ocp, "nq", ocp.n)


def _system_name(ocp) -> str:
    return getattr(ocp.system, "name", None) or "this problem"


# -- public API ---------------------------------------------------------------------------------
def applies(ocp, method) -> bool:
    """Whether the compiled path can run ``method`` on ``ocp`` (an SX Hamiltonian)."""
    integrators.get(method)
    return getattr(ocp, "symbol", None) is ca.SX


def compiler() -> str:
    """The C compiler the compiled path uses: ``$CC``, else gcc, cc or clang on the PATH; ``""``
    if there is none."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc") or shutil.which("clang") or ""


def cache_dir() -> Path:
    """The directory of compiled libraries: ``$GEOMECH_CACHE`` or ``~/.cache/geomech``."""
    return Path(os.environ.get("GEOMECH_CACHE") or Path.home() / ".cache" / "geomech")


def integrate_compiled(ocp, z0, T, h, method="midpoint", *, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER,
                       progress=None, newton="auto", backend="compiled") -> Trajectory:
    """:func:`geomech.integrate` by the compiled path: same arguments, same :class:`Trajectory`,
    same errors (see the module docstring).

    ``newton``: ``"auto"`` (chord, switching to Newton if the chord fails often), ``"chord"`` or
    ``"newton"``. ``backend`` (:mod:`geomech.arguments`): ``"compiled"`` (default: compile
    first, or load the cached library; :class:`CompilerUnavailable` without a compiler) or
    ``"auto"`` (a cached library if there is one, else the Python loop, compiling in the
    background once the run is long enough to repay it: see the module docstring).
    ``newton_iterations`` of the result counts the iterations of the compiled iteration (chord
    iterations for the chord), and the reference's for steps the reference did.
    """
    backend = _backend(backend, "integrate_compiled")
    integrator, z, t = _check(ocp, z0, T, h, method, tol, max_iter, newton)
    start = time.perf_counter()
    runner = _Run(ocp, integrator, t, tol, int(max_iter), newton, backend, progress)
    Z, iterations, contraction = runner.run(z)
    return Trajectory(ocp, t, Z, integrator.name, iterations, time.perf_counter() - start,
                      suspect_steps=suspect_steps(integrator.name, t, contraction))


def run_batch(ocp, integrator, t, starts, tol, max_iter, newton, backend, threads) -> list:
    """The compiled runs of :func:`geomech.integrate_batch` (arguments checked there): one run of
    ``integrator`` on the grid ``t`` from each state of ``starts`` on ``threads`` threads, each
    computed exactly as by :func:`integrate_compiled`; ``[(Z, iterations, contraction), ...]``.
    ``backend="compiled"`` compiles before the threads start; ``"auto"`` applies the first-use
    rule to the whole batch: the Python seconds it weighs against the compile are those of every
    step still to run, in this trajectory and in the ones not started."""
    backend = _backend(backend, "run_batch")
    integrator = _check_method(ocp, integrator, newton)
    runner = _Run(ocp, integrator, t, tol, int(max_iter), newton, backend, None)
    if backend == "compiled":
        runner.prepare()  # compile once, before the threads start
    runner.queued = len(starts) * runner.hs.size

    def one(z0):
        with _LOCK:
            runner.queued -= runner.hs.size
        return runner.run(z0)

    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(one, starts))


def _backend(value, where) -> str:
    """The backend of the compiled runner (:data:`BACKENDS`), by :func:`geomech.arguments.backend`."""
    name = arguments.backend(value, where, stacklevel=3)
    if name not in BACKENDS:
        raise GeomechInputError(f"{where} runs the compiled path (backend 'auto' or 'compiled'); for the Python "
                                "reference loop use geomech.integrate(..., backend='python')")
    return name


def flow_compiled(ocp, z0, hs, method="midpoint", *, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER, block=True,
                  check=True, newton="chord"):
    """The discrete flow of ``method`` from ``z0`` ``(nz,)`` over the step sizes ``hs`` ``(n,)``
    with its Jacobian, by one call of generated C: ``(Z (n+1, nz), iterations (n,), dZ[n]/dz0
    (nz, nz), ratio (n,))``, ``ratio`` the driver's ``det(G_D) / trace(G_D)^k`` of ``Z[1:]``
    (NaN at steps the reference did).

    The library is the method's driver (:func:`integrate_compiled`, chord iteration) with each
    kernel's sensitivities ``dr/dw, dr/dz0, dz1/dw, dz1/dz0`` at its converged unknowns
    generated beside it; the driver chains ``dz1/dz0 - dz1/dw (dr/dw)^-1 dr/dz0`` (Gaussian
    elimination with partial pivoting) over the kernels and the steps, as the reference
    :func:`geomech.integrators.step_jacobian`. A step the chord does not converge, or whose
    ``dr/dw`` is singular, is redone by that reference, and the compiled run goes on from the
    next step. The Jacobian is taken in the coordinates ``z`` (as the reference's).

    ``block=False``: None if the library is in no cache. The caller then computes the flow in
    Python and reports its seconds (:func:`note_python_flow`); once these reach
    :data:`FLOW_COMPILE_SHARE` times the library's rough compile estimate
    (:attr:`MethodSource.rough`), it is compiled in the background, and used from the first call
    after it is loaded (a compile that fails warns once and then always gives None). This is the
    rent-or-buy rule: a problem solved once or twice never pays a compile that would cost more
    than the solves, a problem solved often pays it early. Measured: the sleigh's library
    (estimate 2.2 s, compiled in about 1 s) starts compiling within the first solve of the park
    (1.6 s), the second solve takes 0.12 s and the third 0.017 s; TIAGo's base (a 22k-instruction
    gradient: estimate 12 s, compiled in 10-21 s, then 0.18 s per solve of its test maneuver
    against 2.4-6.8 s in Python) starts compiling in its second solve.
    ``check=False`` skips the checks of ``z0``
    (:meth:`~geomech.control.OptimalControlProblem.check_state`), ``hs`` and the Newton options,
    for callers that made them (shooting evaluates the flow at every iterate).
    Raises :class:`~geomech.errors.NewtonConvergenceError` (naming the step) where the reference
    fails too, :class:`~geomech.errors.SolverError` for a non-finite state, and
    :class:`CompilerUnavailable` (``block=True``) without a C compiler.
    """
    integrator = integrators.get(method)
    if not applies(ocp, integrator):
        raise GeomechInputError("the compiled flow needs a Hamiltonian written in casadi SX (a cost quadratic in u)")
    hs = np.ascontiguousarray(hs, dtype=float).ravel()
    if check:
        z = ocp.check_state(z0)
        if not (np.all(np.isfinite(hs)) and np.all(hs > 0)):
            raise GeomechInputError(f"hs must be finite step sizes > 0, got {hs!r}")
        check_newton_options(tol, max_iter)
    else:
        z = np.asarray(z0, dtype=float)
    library = _flow_library(ocp, integrator, block, newton)
    if library is None:
        return None
    n, nz = hs.size, _state_size(ocp)
    Z = np.empty((n + 1, nz))
    Z[0] = z
    its = np.zeros(n, dtype=int)
    ratio = np.full(n, np.nan)
    jac = np.asfortranarray(np.eye(nz))
    i = 0
    while i < n:
        i += library.run(Z[i:], hs[i:], tol, int(max_iter), its[i:], ratio[i:], jac)
        if i == n:
            break
        if not np.all(np.isfinite(Z[i + 1])) and library.last_converged:
            raise SolverError(f"{integrator.name}: non-finite state at step {i + 1}; try a smaller h")
        try:  # the reference redoes the step
            Z[i + 1], D, its[i] = integrators.step_jacobian(integrator, ocp, Z[i], hs[i], tol, max_iter,
                                                            iterations=True)
        except NewtonFailure as failure:
            raise _newton_failure(integrator, i, float(np.sum(hs[:i])), hs[i], failure) from None
        except np.linalg.LinAlgError:
            raise SolverError(f"{integrator.name}: the step Jacobian is singular at step {i}") from None
        if not (np.all(np.isfinite(Z[i + 1])) and np.all(np.isfinite(D))):
            raise SolverError(f"{integrator.name}: non-finite state at step {i + 1}; try a smaller h")
        jac[:] = D @ jac
        i += 1
    return Z, its, np.ascontiguousarray(jac), ratio


def _flow_library(ocp, integrator, block, mode="chord"):
    """The loaded :class:`CompiledC` with the Jacobian of ``integrator`` on ``ocp``; with
    ``block=False`` None while it compiles in the background (or after a failed compile)."""
    if block:
        return compiled_method(ocp, integrator, mode, jacobian=True)
    return _first_use(ocp, integrator, mode, jacobian=True).flow()


def note_python_flow(ocp, method, seconds, newton="chord"):
    """Count ``seconds`` of Python step Jacobians spent on ``method`` and ``ocp`` towards the rule
    of :func:`flow_compiled` ``(block=False)``: its library is compiled (in the background) once
    they reach :data:`FLOW_COMPILE_SHARE` times its rough compile estimate."""
    first_use = _first_use(ocp, integrators.get(method), newton, jacobian=True)
    with _LOCK:
        first_use.python_seconds += float(seconds)


def _level(size: int) -> str:
    """The optimisation level of ``size`` bytes of C in one unit (see the module docstring)."""
    return "-O2" if size <= O2_LIMIT else "-O1" if size <= O0_LIMIT else "-O0"


def compile_estimate(units, jobs=None) -> float:
    """Estimated seconds to compile the translation units ``units`` (``[(bytes of C, level),
    ...]``, level ``"-O0"``, ``"-O1"`` or ``"-O2"``) on ``jobs`` parallel compilers (default: the
    CPU count): each unit ``fixed + per_MB * MB`` (:data:`COMPILE_SECONDS`), the largest first,
    each on the compiler that is free first."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(units) or 1))
    ends = [0.0] * jobs
    factor = _SLOWDOWN[0]
    for seconds in sorted((COMPILE_SECONDS[level][0] + COMPILE_SECONDS[level][1] * size / 1e6
                           for size, level in units), reverse=True):
        ends[ends.index(min(ends))] += seconds * factor
    return max(ends)


#: measured / estimated compile seconds so far in this process (a moving average, in [0.5, 5]):
#: a busy machine compiles slower than the calibration's
_SLOWDOWN = [1.0]


def _calibrate(ratio):
    with _LOCK:
        _SLOWDOWN[0] = float(np.clip(0.5 * _SLOWDOWN[0] + 0.5 * _SLOWDOWN[0] * ratio, 0.5, 5.0))


# -- checks ---------------------------------------------------------------------------------------
def _check(ocp, z0, T, h, method, tol, max_iter, newton):
    integrator = _check_method(ocp, method, newton)
    z = None if z0 is None else ocp.check_state(z0)
    t = time_grid(T, h, _state_size(ocp))
    check_newton_options(tol, max_iter)
    return integrator, z, t


def _check_method(ocp, method, newton):
    integrator = integrators.get(method)
    if not applies(ocp, integrator):
        raise GeomechInputError(
            "the compiled path needs a Hamiltonian written in casadi SX (a cost quadratic in u); "
            "this problem's is MX: use geomech.integrate(..., backend='python')")
    if newton not in NEWTON_MODES:
        raise GeomechInputError(f"newton must be one of {NEWTON_MODES}, got {newton!r}")
    return integrator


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
        self.queued = 0  # steps of other runs still to come (a batch), for the first-use rule

    def prepare(self):
        return compiled_method(self.ocp, self.integrator, self.mode)

    def _method(self, mode, remaining, step_seconds):
        if self.backend == "auto":
            return _first_use(self.ocp, self.integrator, mode).method(remaining + self.queued, step_seconds)
        return compiled_method(self.ocp, self.integrator, mode)

    def run(self, z0):
        steps = self.hs.size
        Z = np.empty((steps + 1, z0.size))
        Z[0] = z0
        iterations = np.zeros(steps, dtype=int)
        # Newton contraction of the steps the reference did (suspect steps, see geomech.integrate);
        # 0 for the compiled ones: the chord gives up on a step that contracts by less than
        # CHORD_SLOW, and the reference redoes it, so a distant root is caught there
        contraction = np.zeros(steps)
        ratio = np.full(steps, np.nan)  # det(G_D) / trace(G_D)^k at Z[1:], where the compiled run gives it
        mode, fallbacks, i, warm = self.mode, 0, 0, False
        chunk = steps if self.progress is None else max(1, steps // 100)
        python_steps, python_seconds = 0, 0.0  # Python steps after the first (a warm-up) and their seconds
        while i < steps:
            method = self._method(mode, steps - i, python_seconds / python_steps if python_steps >= 2 else None)
            if method is None:  # first use: the Python reference until the library is ready
                start = time.perf_counter()
                Z[i + 1], iterations[i], contraction[i] = self._reference_step(Z[i], i)
                if not np.all(np.isfinite(Z[i + 1])):
                    self._non_finite(i + 1)
                seconds = time.perf_counter() - start
                if warm:
                    python_steps, python_seconds = python_steps + 1, python_seconds + seconds
                warm = True
                _first_use(self.ocp, self.integrator, mode).python_seconds += seconds
                i += 1
                if self.progress is not None and (i % chunk == 0 or i == steps):
                    self.progress(i, steps)
                continue
            n = min(chunk - i % chunk, steps - i)
            done = method.run(Z[i:i + n + 1], self.hs[i:i + n], self.tol, self.max_iter, iterations[i:i + n],
                              ratio[i:i + n])
            i += done
            if done < n:  # step i did not converge, or its state is not finite: redo it by the reference
                if not np.all(np.isfinite(Z[i + 1])) and method.last_converged:
                    self._non_finite(i + 1)
                Z[i + 1], iterations[i], contraction[i] = self._reference_step(Z[i], i)
                if not np.all(np.isfinite(Z[i + 1])):
                    self._non_finite(i + 1)
                ratio[i] = float(basis_condition_function(self.ocp)(Z[i + 1]))
                i += 1
                fallbacks += 1
                if self.escalate and mode == "chord" and fallbacks > max(10, ESCALATE_FRACTION * i):
                    mode = "newton"
            if self.progress is not None:
                self.progress(i, steps)
        # the reference's check that the basis does not degenerate along the trajectory: exact
        # (an SVD per state) unless the cheap bound 1 / cond(G_D) >= det(G_D) / trace(G_D)^k clears every state
        if not np.all(ratio > 1.0 / DEGENERACY_CONDITION):
            self.ocp.system.distribution.check_along(Z[:, :_configuration_size(self.ocp)], self.t)
        return Z, iterations, contraction

    def _reference_step(self, z, i):
        hi = self.hs[i]
        try:
            return step_with_contraction(self.integrator, self.ocp, z, hi, self.tol, self.max_iter)
        except NewtonFailure as failure:
            raise _newton_failure(self.integrator, i, float(self.t[i]), hi, failure) from None

    def _non_finite(self, i):
        raise SolverError(f"{self.integrator.name}: non-finite state at step {i} (t = {self.t[i]:.6g}); "
                          "try a smaller h")


def _newton_failure(integrator, i, t, h, failure) -> NewtonConvergenceError:
    """The reference's error for step ``i`` (at time ``t``, size ``h``) whose Newton failed."""
    return NewtonConvergenceError(
        f"{integrator.name}: Newton did not converge at step {i} (t = {t:.6g}, h = {h:.3g}): "
        f"residual {failure.residual:.3e} after {failure.iterations} iterations; try a smaller h "
        "or a larger max_iter", step=i, time=t, residual=failure.residual, iterations=failure.iterations)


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
        self.inline = self.size <= INLINE_LIMIT

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        for gradient_name, field_name in VIEWED:  # built on first use (a CSE of a large gradient takes time)
            gradient, field = getattr(self._ocp, gradient_name, None), getattr(self._ocp, field_name, None)
            if name in (gradient_name, field_name) and isinstance(gradient, ca.Function) and \
                    isinstance(field, ca.Function):
                with _LOCK:
                    if name not in self.__dict__:
                        args = [ca.SX.sym(gradient.name_in(i), gradient.sparsity_in(i)) for i in range(gradient.n_in())]
                        dH = ca.Function(f"gm_{gradient.name()}", args, gradient.call(args), gradient.name_in(),
                                         gradient.name_out(), {"cse": True})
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
    """Instructions of the first gradient of :data:`VIEWED` that ``ocp`` has (the one the kernels call)."""
    for gradient_name, _ in VIEWED:
        gradient = getattr(ocp, gradient_name, None)
        if isinstance(gradient, ca.Function):
            return gradient.n_instructions()
    return 0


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


def kernel_functions(kernel, index: int, N2: int, mode: str, inline: bool = True, symbol=ca.MX,
                     jacobian: bool = False) -> dict:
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
        ws, zs = ca.SX.sym("w", nw), ca.SX.sym("z", N2)
        _, r0, _ = kernel.build(ws, zs, ca.SX(0))  # the residual at h = 0: no vector field left in it
        J0 = ca.jacobian(r0, ws)
        if J0.is_constant():
            inverse = np.linalg.inv(np.array(ca.DM(J0)))
            inverse[np.abs(inverse) <= 1e-14 * np.abs(inverse).max()] = 0.0
            jn, data, dw = symbol.sym("J", 0), symbol(0, 1), ca.mtimes(ca.sparsify(ca.DM(inverse)), rw)
        else:
            jn = symbol.sym("J", J0.nnz())
            data = ca.Function(f"{name}_J0", [ws, zs], [ca.vertcat(*J0.nonzeros())], {"cse": True})(w_guess, z)
            js, rs = ca.SX.sym("J", J0.nnz()), ca.SX.sym("r", nw)
            solve = ca.Function(f"{name}_solve", [js, rs], [solve_block_triangular(ca.SX(J0.sparsity(), js), rs)],
                                {"cse": True})
            dw = solve(jn, rw)
    else:
        # a large kernel's library for shooting: coloured one-direction derivatives (as its sens)
        J = ca.jacobian(r, w) if inline or not jacobian else _jacobian_by_directions(r, w)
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
            whole = _jacobian_by_directions(ca.vertcat(r, z1), ca.vertcat(w, z))
            blocks = [whole[:nw, :nw], whole[:nw, nw:], whole[nw:, :nw], whole[nw:, nw:]]
        sens = finish(ca.Function(f"{name}_sens", [w, z, h], [ca.densify(b) for b in blocks]))
        pieces["sens"] = sens
        if inline:  # dz1/dz0 itself, the solve written along dr/dw's sparsity, where it is cheaper
            step = _step_jacobian(sens, f"{name}_sens")
            used = sum(1 for j in range(N2) if blocks[1][:, j].nnz())
            chain = nw ** 3 / 3 + used * nw ** 2 + used * nw * N2  # gm_chain's multiply-adds
            if step.n_instructions() < sens.n_instructions() + chain:
                del pieces["sens"]
                pieces["step_jacobian"] = step
    return pieces


def _jacobian_by_directions(e: ca.MX, x: ca.MX) -> ca.MX:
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
    columns = [ca.SX(A.shape[0], 1) if B[:, j].nnz() == 0 else solve_block_triangular(A, B[:, j])
               for j in range(B.shape[1])]
    return ca.Function(name, args, [ca.densify(E - C @ ca.horzcat(*columns))], {"cse": True})


# -- the compiled method --------------------------------------------------------------------------
def compiled_method(ocp, integrator, mode="chord", *, jacobian=False) -> "CompiledC":
    """The compiled form of ``integrator`` on ``ocp`` (cached on the problem): a loaded
    :class:`CompiledC`. Compiles (or waits for a compile running in the background) if the
    library is in no cache; :class:`CompilerUnavailable` without a working C compiler.
    ``jacobian=True``: the library that also chains the step Jacobians (:func:`flow_compiled`)."""
    integrator = integrators.get(integrator)
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    key = (integrator.cache_key(), mode, jacobian)
    with _LOCK:
        if key in cache:
            return cache[key]
    method = method_source(ocp, integrator, mode, jacobian).compiled(block=True)
    with _LOCK:
        return cache.setdefault(key, method)


def method_source(ocp, integrator, mode="chord", jacobian=False) -> "MethodSource":
    """The generated functions and C of ``integrator`` on ``ocp`` (cached on the problem); with
    ``jacobian``, of the library that also chains the step Jacobians."""
    integrator = integrators.get(integrator)
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    key = ("source", integrator.cache_key(), mode, jacobian)
    with _LOCK:
        if key not in cache:
            cache[key] = MethodSource(ocp, integrator, mode, jacobian)
        return cache[key]


def basis_condition_function(ocp) -> ca.Function:
    """``basis_gd(z) = det(G_D) / trace(G_D)^k`` at ``q`` of ``z``: a lower bound of
    ``1 / cond(G_D)`` (``G_D`` is symmetric positive semi-definite, so
    ``lambda_min / lambda_max >= det / lambda_max^k >= det / trace^k``). Cached on the problem."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    with _LOCK:
        if "basis_gd" not in cache:
            cache["basis_gd"] = _basis_condition_function(ocp)
        return cache["basis_gd"]


def _function_digest(ocp, f: ca.Function) -> str:
    """sha256 of ``f``'s serialized form, once per function object and problem (the kernels of a
    composition are its parts' kernels: each is serialized once)."""
    digests = ocp.__dict__.setdefault("_compiled_cache", {}).setdefault("digests", {})
    with _LOCK:
        if id(f) not in digests:
            digests[id(f)] = (f, hashlib.sha256(f.serialize().encode()).hexdigest())  # f kept: its id stays its own
        return digests[id(f)][1]


def _basis_digest(ocp) -> str:
    """sha256 of the serialized ``G_D(q)`` that ``basis_gd`` is made of (cached on the problem)."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    with _LOCK:
        if "G_D" not in cache:
            G_D = ca.Function("G_D", [ocp.system.robot.q], [ocp.system.distribution.G_D])
            cache["G_D"] = hashlib.sha256(G_D.serialize().encode()).hexdigest()
        return cache["G_D"]


def _basis_condition_function(ocp) -> ca.Function:
    d = ocp.system.distribution
    z = ca.SX.sym("z", _state_size(ocp))
    G = ca.Function("G_D", [ocp.system.robot.q], [d.G_D])(z[:_configuration_size(ocp)])
    ratio = ca.det(G) / ca.trace(G) ** d.k if d.k else ca.SX(1)
    return ca.Function("basis_gd", [z], [ratio], {"cse": True})


class CompilerUnavailable(RuntimeError):
    """No working C compiler (set ``CC``, or use ``backend="python"``)."""


class MethodSource:
    """A method on a problem, as the compiled path needs it. Cheap: its cache ``key`` (sha256 of
    the serialized SX kernels the Python loop runs, ``integrator.kernels(ocp)``, and of
    ``basis_gd``, with the sources that shape the generated code: :func:`_source_digest`, the
    casadi version, the compiler and this module's limits), the library ``path`` and ``rough``,
    a compile-time estimate from the gradient's size. Built when asked for: ``pieces``
    ``[(kernel_functions(...), fraction), ...]`` (the MX kernels of :class:`KernelView`), the C
    ``units`` ``[(file name, C, optimisation level), ...]`` (one, or for large code one per large
    function plus the rest: :func:`_split`), ``code`` (all of it) and ``estimate``
    (:func:`compile_estimate` of the units). ``compiled(block)`` returns the loaded
    :class:`CompiledC`: from memory, from the cache, or (``block=True``) compiled now.
    ``jacobian``: the library also chains the step Jacobians (:func:`flow_compiled`)."""

    def __init__(self, ocp, integrator, mode, jacobian=False):
        self.ocp, self.integrator = ocp, integrator
        self.name, self.system = integrator.name + (" with its Jacobian" if jacobian else ""), _system_name(ocp)
        self.mode, self.jacobian = mode, jacobian
        self.nz = _state_size(ocp)
        kernels = integrator.kernels(ocp)
        self.cc = compiler()
        digest = hashlib.sha256()
        parts = [ca.__version__, self.cc,
                 repr((CFLAGS, O2_LIMIT, O0_LIMIT, SPLIT_LIMIT, INLINE_LIMIT, CHORD_STALL, CHORD_SLOW,
                       CHORD_ACCELERATE, FLOW_REUSE)),
                 _source_digest(), repr(integrator.cache_key()), mode, str(self.nz), _basis_digest(ocp),
                 "jacobian" if jacobian else ""]
        for kernel, fraction in kernels:
            parts += [repr((kernel.nw, float(fraction)))] + [_function_digest(ocp, f) for f in (
                kernel.guess, kernel.residual, kernel.output)]
        for part in parts:
            digest.update(part.encode())
            digest.update(b"\0")
        self.key = digest.hexdigest()
        self.entry = f"gm_run_{self.key[:16]}"
        size = BYTES_PER_INSTRUCTION * _gradient_size(ocp)
        if not jacobian:
            self.rough = compile_estimate([(size, _level(size))])
        elif size <= BYTES_PER_INSTRUCTION * INLINE_LIMIT:  # inlined: derivatives along each unknown
            size *= 1 + max(k.nw for k, _ in kernels) + self.nz  # and state entry (the sleigh: 95 kB)
            self.rough = compile_estimate([(size, _level(size))])
        else:  # the gradient, the driver and the rest about as large, the one-direction derivative 3x
            self.rough = compile_estimate([(size, "-O1"), (size, "-O1"), (3 * size, _level(3 * size))])
        self._pieces = self._code = None

    @property
    def basis_gd(self) -> ca.Function:
        """:func:`basis_condition_function` of the problem."""
        return basis_condition_function(self.ocp)

    @property
    def pieces(self) -> list:
        """``[(kernel_functions(...), fraction), ...]`` on the problem's :class:`KernelView`."""
        with _LOCK:
            if self._pieces is None:
                view = kernel_view(self.ocp)
                try:
                    kernels, symbol = self.integrator.kernels(view), ca.MX
                except (TypeError, NotImplementedError, RuntimeError) as exc:  # a kernel written for SX only
                    log.debug("%s for %s: the kernel cannot be built in MX (%s); expanding it in SX", self.name,
                              self.system, exc)
                    kernels, symbol = self.integrator.kernels(kernel_view(self.ocp, ca.SX)), ca.SX
                self._pieces = [(kernel_functions(k, i, self.nz, self.mode, inline=view.inline, symbol=symbol,
                                                  jacobian=self.jacobian), fraction)
                                for i, (k, fraction) in enumerate(kernels)]
            return self._pieces

    def _generate(self):
        with _LOCK:
            if self._code is not None:
                return
            pieces = self.pieces
            functions = [f for p, _ in pieces for f in p.values() if isinstance(f, ca.Function)] + [self.basis_gd]
            generator = ca.CodeGenerator("gm_kernels.c", {"with_header": False, "with_export": False})
            for f in functions:
                generator.add(f)
            code = (generator.dump() + _driver(pieces, functions, self.nz, self.mode, self.jacobian)).replace(
                "@ENTRY@", self.entry)
            units = _split(code, _once_per_step(pieces)) if len(code) > O2_LIMIT else None
            self._units = units or [("gm.c", code, _level(len(code)))]
            self._code = "".join(text for _, text, _ in self._units)

    @property
    def units(self) -> list:
        """The translation units ``[(file name, C, optimisation level), ...]``."""
        self._generate()
        return self._units

    @property
    def estimate(self) -> float:
        """:func:`compile_estimate` of the units (with this process's measured slowdown)."""
        return compile_estimate([(len(text), level) for _, text, level in self.units])

    @property
    def code(self) -> str:
        self._generate()
        return self._code

    @property
    def path(self) -> Path:
        return cache_dir() / f"gm_{self.key[:32]}.so"

    def compiled(self, block: bool):
        """The :class:`CompiledC`, or None if ``block`` is false and no cache holds it."""
        with _LOCK:
            if self.key in _LOADED:
                return CompiledC(self, _LOADED[self.key], compiled_now=False)
            build = _BUILDS.get(self.key)
        if build is not None:  # compiling in the background
            if not block:
                return None
            return build.result()
        path = self.path
        library = _load_cached(path, self.entry)
        if library is not None:
            with _LOCK:
                library = _LOADED.setdefault(self.key, library)
            return CompiledC(self, library, compiled_now=False)
        if not block:
            return None
        return self._build()

    def start_build(self) -> "_Build":
        """Compile in a background thread (one per key and process); returns the :class:`_Build`."""
        self._generate()  # here, not in the thread: casadi holds the GIL
        with _LOCK:
            build = _BUILDS.get(self.key)
            if build is None:
                build = _BUILDS[self.key] = _Build(self)
                build.thread.start()
            return build

    def _build(self):
        with _LOCK:  # a build of the same key may have started in the meantime
            build = _BUILDS.get(self.key)
        if build is not None:
            return build.result()
        return self._build_now()

    def _build_now(self, background=False):
        path = self.path
        log.info("compiling %s for %s (first use, about %.0f s), cached in %s", self.name, self.system,
                 self.estimate, path.parent)
        start = time.perf_counter()
        if not self.cc:
            raise CompilerUnavailable("no C compiler found (set CC, or use backend='python')")
        try:
            data = _compile(self.units, self.cc, path, background)
        except CompilerUnavailable as exc:
            raise CompilerUnavailable(f"{exc}\n(backend='python' runs without a compiler)") from None
        library = _dlopen(data, path, self.entry)
        seconds = time.perf_counter() - start
        self.compile_seconds = seconds
        _calibrate(seconds / self.estimate)
        log.info("compiled %s for %s in %.1f s", self.name, self.system, seconds)
        with _LOCK:
            library = _LOADED.setdefault(self.key, library)
        return CompiledC(self, library, compiled_now=True)


class _Build:
    """A compile in a background thread: ``done()``, ``result()`` (the :class:`CompiledC`, or the
    exception the compile raised)."""

    def __init__(self, source):
        self.source = source
        self._event = threading.Event()
        self._value = self._error = None
        self.thread = threading.Thread(target=self._work, name=f"geomech-compile-{source.name}", daemon=True)

    def _work(self):
        try:
            self._value = self.source._build_now(background=True)
        except BaseException as exc:  # noqa: BLE001 (handed to the thread that asks)
            self._error = exc
        finally:
            with _LOCK:
                _BUILDS.pop(self.source.key, None)
            self._event.set()

    def done(self) -> bool:
        return self._event.is_set()

    def result(self):
        self._event.wait()
        if self._error is not None:
            raise self._error
        return self._value


# -- building, verifying and loading libraries ----------------------------------------------------
def _record_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _fsync_directory(directory: Path):
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _compile(units, cc: str, path: Path, background=False) -> bytes:
    """Compile the translation units ``units`` (``[(file name, C, level), ...]``, in parallel on
    up to the CPU count; ``background``: on one CPU fewer, at a lower priority, ``nice``) and link
    them into the library ``path``; returns the library's bytes.
    The sha256 record is written (atomically) first, then the library, fsynced, is renamed into
    place."""
    directory = path.parent
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tmp = tempfile.mkdtemp(dir=directory, prefix=".gm-build-")
    except OSError as exc:
        raise CompilerUnavailable(f"cannot write the cache directory {directory} ({exc}); set GEOMECH_CACHE "
                                  "to a writable directory") from None
    try:
        for name, text, _ in units:
            Path(tmp, name).write_text(text)
        if len(units) == 1:
            name, _, level = units[0]
            _run_compilers([[cc, level, *CFLAGS, "-shared", name, "-o", "gm.so", "-lm"]], tmp, cc, background)
        else:
            largest_first = sorted(units, key=lambda unit: -len(unit[1]))
            _run_compilers([[cc, level, *CFLAGS, "-c", name, "-o", name[:-2] + ".o"]
                            for name, _, level in largest_first], tmp, cc, background)
            _run_compilers([[cc, "-shared", *[name[:-2] + ".o" for name, _, _ in units], "-o", "gm.so", "-lm"]],
                           tmp, cc, background)
        target = Path(tmp, "gm.so")
        with open(target, "rb") as f:
            data = f.read()
            os.fsync(f.fileno())
        record = Path(tmp, "gm.sha256")
        with open(record, "w") as f:
            f.write(hashlib.sha256(data).hexdigest() + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(record, _record_path(path))
        os.replace(target, path)  # atomic: concurrent runs see the whole library or none
        _fsync_directory(directory)
        return data
    except OSError as exc:
        raise CompilerUnavailable(f"cannot write the cache directory {directory} ({exc}); set GEOMECH_CACHE "
                                  "to a writable directory") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run_compilers(commands, cwd, cc, background=False):
    """Run the compiler ``commands``, up to the CPU count at a time (``background``: one fewer,
    under ``nice``); raise CompilerUnavailable with the first failure's message."""
    jobs = max(1, (os.cpu_count() or 1) - (1 if background else 0))
    nice = shutil.which("nice") if background else None
    if nice:
        commands = [[nice, "-n", "5", *command] for command in commands]
    pending, running, failure = list(commands), [], None
    try:
        while (pending and failure is None) or running:
            while pending and failure is None and len(running) < jobs:
                command = pending.pop(0)
                try:
                    proc = subprocess.Popen(command, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                            text=True)
                except OSError as exc:
                    raise CompilerUnavailable(f"could not run the C compiler {cc!r}: {exc}") from None
                with _LOCK:
                    _ACTIVE[proc] = cwd
                running.append((proc, command))
            proc, command = running.pop(0)
            _, stderr = proc.communicate()
            with _LOCK:
                _ACTIVE.pop(proc, None)
            if proc.returncode != 0 and failure is None:
                failure = f"the C compiler failed ({' '.join(command)}):\n{stderr[-2000:]}"
    finally:
        for proc, _ in running:
            proc.kill()
            proc.wait()
            with _LOCK:
                _ACTIVE.pop(proc, None)
    if failure is not None:
        raise CompilerUnavailable(failure)


_FUNCTION = re.compile(r"^/\* (?P<name>[^:\n]*):[^\n]*\*/\nstatic int (?P<symbol>casadi_f\d+)\((?P<args>[^)]*)\) \{\n"
                       r"(?P<body>.*?)^\}\n", re.M | re.S)
_DEFINITION = re.compile(r"^(?!static |#|/\*| |\t)([A-Za-z_][^;{]*\))\s*\{", re.M)


def _split(code: str, once_per_step: set):
    """``code`` as translation units ``[(file name, C, level), ...]``: each generated function
    larger than :data:`SPLIT_LIMIT` bytes in a unit of its own (at ``-O0`` if it is evaluated once
    per step, ``once_per_step`` names them, or larger than :data:`O0_LIMIT`, else ``-O1``), the
    rest (with the driver) in
    ``gm.c``. Each unit repeats the generated preamble (macros, constants, helpers, made
    ``static`` in the split units). None if the code is not in the expected form."""
    matches = [m for m in _FUNCTION.finditer(code)]
    if not matches:
        return None
    preamble = code[:matches[0].start()]
    helpers = _DEFINITION.sub(lambda m: "static " + m.group(0), preamble)
    units, kept, last = [], [], 0
    for m in matches:
        if len(m.group(0)) <= SPLIT_LIMIT or re.search(r"\bcasadi_f\d+\(", m.group("body")):
            continue  # small, or calls other generated functions (static in gm.c)
        level = "-O0" if m.group("name") in once_per_step or len(m.group(0)) > O0_LIMIT else "-O1"
        unit = f"gm_{m.group('symbol')}.c"
        units.append((unit, helpers + m.group(0).replace("static int ", "int ", 1), level))
        kept.append(code[last:m.start()])
        kept.append(f"int {m.group('symbol')}({m.group('args')});\n")
        last = m.end()
    if not units:
        return None
    kept.append(code[last:])
    main = "".join(kept)
    return [("gm.c", main, "-O1" if len(main) > O2_LIMIT else "-O2")] + units


def _once_per_step(pieces) -> set:
    """Names of the functions that only the kernels' predictors call (evaluated once per step;
    the step Jacobians of a library for shooting are not among them: they are a large part of
    its step, and -O0 code runs 2.3x slower)."""
    def callees(f, seen):
        if f.name() in seen:
            return seen
        seen.add(f.name())
        if f.is_a("MXFunction"):
            for i in range(f.n_instructions()):
                if f.instruction_id(i) == ca.OP_CALL:
                    callees(f.instruction_MX(i).which_function(), seen)
        return seen

    step, loop = set(), set()
    for p, _ in pieces:
        for role, f in p.items():
            if isinstance(f, ca.Function):
                callees(f, step if role == "guess" else loop)
    return step - loop


def _load_cached(path: Path, entry: str):
    """The library at ``path`` if its bytes match its sha256 record, loaded; None if there is no
    library. A library without a record, or that does not match it, is removed (one warning)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        warnings.warn(f"cannot read the cached library {path} ({exc}); compiling it again", GeomechWarning,
                      stacklevel=2)
        return None
    try:
        recorded = _record_path(path).read_text().strip()
    except OSError:
        recorded = None
    if recorded != hashlib.sha256(data).hexdigest():
        why = "has no sha256 record" if recorded is None else "does not match the sha256 recorded when it was built"
        warnings.warn(f"the cached library {path} {why} (truncated or overwritten?); compiling it again",
                      GeomechWarning, stacklevel=2)
        for damaged in (path, _record_path(path)):
            try:
                damaged.unlink()
            except OSError:
                pass
        return None
    try:
        return _dlopen(data, path, entry)
    except (OSError, AttributeError) as exc:
        warnings.warn(f"cannot load the cached library {path} ({exc}); compiling it again", GeomechWarning,
                      stacklevel=2)
        return None


def _dlopen(data: bytes, path: Path, entry: str):
    """Load the library ``data`` (the verified bytes of ``path``) and return ``(library, entry
    point, fd)``: from an anonymous in-memory copy where the system has one (Linux memfd: the
    loaded code is exactly the bytes checked, whatever later happens to the file; the fd stays
    open for the process, so its /proc path is never reused), else from ``path``."""
    fd = None
    library = None
    if hasattr(os, "memfd_create"):
        try:
            fd = os.memfd_create(path.name)
            with os.fdopen(os.dup(fd), "wb") as f:
                f.write(data)
            library = ctypes.CDLL(f"/proc/self/fd/{fd}")
        except OSError:
            if fd is not None:
                os.close(fd)
            fd = None
    if library is None:
        library = ctypes.CDLL(str(path))
    fn = getattr(library, entry)
    fn.restype = ctypes.c_long
    fn.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_double, ctypes.c_double, ctypes.c_long,
                   ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    return library, fn, fd


@atexit.register
def _stop_compilers():
    """Stop the compilers of background builds still running at exit and remove their files."""
    with _LOCK:
        active = list(_ACTIVE.items())
    for proc, tmp in active:
        try:
            proc.kill()
            proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            pass
        shutil.rmtree(tmp, ignore_errors=True)


# -- first use ------------------------------------------------------------------------------------
class _FirstUse:
    """A library's first use in this process, for one problem, method and Newton mode: the
    compiled method once it is loaded (from memory, from the cache, looked up once, or from this
    process's background build), else None, and the rule that starts the build.
    ``python_seconds`` counts the seconds spent in Python meanwhile. For ``backend="auto"``
    (see the module docstring) :meth:`method`; for the library with the step Jacobians
    (``jacobian=True``, :func:`flow_compiled`) :meth:`flow`."""

    def __init__(self, ocp, integrator, mode, jacobian=False):
        self.ocp, self.integrator, self.mode, self.jacobian = ocp, integrator, mode, jacobian
        self.python_seconds = 0.0
        self._method = None
        self._looked = False
        self._build = None
        self._failed = self._explained = False

    @property
    def source(self) -> "MethodSource":
        return method_source(self.ocp, self.integrator, self.mode, self.jacobian)

    def _fail(self, exc):
        self._failed = True
        source, instead = self.source, "using the Python step Jacobians" if self.jacobian else "running the Python loop"
        warnings.warn(f"compiling {source.name} for {source.system} failed ({exc}); {instead} instead",
                      GeomechWarning, stacklevel=6)

    def _loaded(self) -> bool:
        """Whether the question is settled: a method loaded, a failure, or a build running (then
        ``_method`` is the answer, None meaning the Python path)."""
        if self._method is not None or self._failed:
            return True
        if self._build is not None:
            if self._build.done():
                try:
                    self._method = self._build.result()
                except Exception as exc:  # noqa: BLE001 (no compiler, an unwritable cache, a library that does not load)
                    self._fail(exc)
            return True
        source = self.source
        try:
            if not self._looked:  # memory or disk, once; later only memory (or this process's build)
                self._looked = True
                self._method = source.compiled(block=False)
            elif source.key in _LOADED:
                self._method = source.compiled(block=False)
        except CompilerUnavailable:
            self._failed = True
        return self._method is not None or self._failed

    def method(self, remaining, step_seconds):
        """The compiled method, or None (take a Python step): compiles in the background once the
        run's expected Python seconds (``step_seconds * remaining`` more) repay the compile."""
        if self._loaded():
            return self._method
        source = self.source
        if step_seconds is None:  # no Python step measured yet
            return None
        expected = self.python_seconds + step_seconds * remaining
        # generating the C (for the better estimate) holds the GIL for up to seconds: only for runs
        # that the rough estimate says are much longer than the compile
        if expected >= ROUGH_MARGIN * source.rough and expected >= source.estimate:
            self._build = source.start_build()
        elif not self._explained:
            self._explained = True
            log.debug("running %s for %s in Python: %d steps of %.2g s, compiling would take about %.1f s",
                      source.name, source.system, remaining, step_seconds,
                      source.rough if expected < ROUGH_MARGIN * source.rough else source.estimate)
        return None

    def flow(self):
        """The compiled flow, or None (the Python step Jacobians): compiles in the background once
        ``python_seconds`` reach :data:`FLOW_COMPILE_SHARE` times the rough compile estimate (the
        rent-or-buy rule of :func:`flow_compiled`); a failure warns once."""
        try:
            if self._loaded():
                return self._method
            source = self.source
            if not source.cc:
                raise CompilerUnavailable("no C compiler found (set CC)")
            if self.python_seconds >= FLOW_COMPILE_SHARE * source.rough:  # rent, then buy
                self._build = source.start_build()
            elif not self._explained:
                self._explained = True
                log.debug("%s for %s: the Python step Jacobians until they have taken %.1f s (compiling would "
                          "take about %.0f s)", source.name, source.system, FLOW_COMPILE_SHARE * source.rough,
                          source.rough)
        except Exception as exc:  # noqa: BLE001 (no compiler, an unwritable cache, a library that does not load)
            self._fail(exc)
        return self._method


def _first_use(ocp, integrator, mode, jacobian=False) -> _FirstUse:
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    key = ("first-use", integrator.cache_key(), mode, jacobian)
    with _LOCK:
        if key not in cache:
            cache[key] = _FirstUse(ocp, integrator, mode, jacobian)
        return cache[key]


def _driver(pieces, functions, nz, mode, jacobian=False) -> str:
    sizes = np.array([(f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()) for f in functions])  # (arg, res, iw, w)
    nw = max([p.get("nw", 0) for p, _ in pieces] + [1])
    nj = max([p.get("nj", 0) for p, _ in pieces] + [1])
    kernels, declarations, frees = [], [], []
    for index, (p, fraction) in enumerate(pieces):
        template = _EXPLICIT if "guess" not in p else _IMPLICIT
        chain = "" if not jacobian else _CHAIN_IMPLICIT if "sens" in p and "guess" in p else _CHAIN_EXPLICIT
        chain = chain.replace("@SENS_ARGS@", "za; arg[1] = &hk" if "guess" not in p else "w; arg[1] = za; arg[2] = &hk")
        # Newton with the Jacobian library's factored dr/dw: the next step iterates with it
        reuse = FLOW_REUSE and jacobian and mode == "newton" and "sens" in p and "guess" in p
        if "guess" in p:
            declarations.append(f"  double piv{index}[{p['nw']}], *lu{index} = {'(double*) malloc(sizeof(double) * ' + str(p['nw'] * p['nw']) + ')' if reuse else 'NULL'};\n"
                                f"  int have{index} = 0;\n")
            frees.append(f"lu{index}")
        kernels.append(template.replace("@CHAIN@", chain).replace("@REUSE@", "1" if reuse else "0").replace("@K@", str(index)).replace("@KNW@", str(p.get("nw", 0)))
                       .replace("@FRAC@", repr(float(fraction))).replace("@CHORD@", "1" if mode == "chord" else "0")
                       .replace("@SLOW@", repr(CHORD_SLOW)).replace("@ACCEL@", repr(CHORD_ACCELERATE)))
    return (_DRIVER.replace("@N2@", str(nz)).replace("@STALL@", repr(CHORD_STALL)).replace("@NW@", str(nw))
            .replace("@NJ@", str(nj))
            .replace("@ARG@", str(max(sizes[:, 0].max(), 5))).replace("@RES@", str(max(sizes[:, 1].max(), 4)))
            .replace("@IW@", str(sizes[:, 2].max())).replace("@W@", str(sizes[:, 3].max()))
            .replace("@KERNELS@", "".join(kernels)).replace("@JAC@", "1" if jacobian else "0")
            .replace("@DECLARATIONS@", "".join(declarations))
            .replace("@FREES@", "".join(f" free({name});" for name in frees)))


_DRIVER = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GM_EXPORT __attribute__((visibility("default")))
#define N2 @N2@

/* The reference's test; for the chord a stall counts as round-off only if some iteration
   contracted the residual by CHORD_STALL or more (drop: the smallest ratio so far). */
/* |r|_inf / max(1, |z|_inf), the reference's relative residual; a NaN anywhere gives NaN (a
   loop of comparisons, not libm's fmax, which drops NaNs and is a call per entry). */
static double gm_norm(const double* r, long nr, const double* z) {
  double m = 0, s = 1, a;
  long j;
  for (j = 0; j < nr; j++) { a = fabs(r[j]); if (!(a <= m)) m = a; }
  for (j = 0; j < N2; j++) { a = fabs(z[j]); if (!(a <= s)) s = a; }
  return m / s;
}

/* Anderson acceleration of depth 2 of the chord iteration g(w) = w - M^-1 r(w): from the last
   three iterates x0, x1, x2 (oldest first) and their chord steps f_j = g(x_j) - x_j, the iterate
   x2 + f2 - sum_j gamma_j (dx_j + df_j), gamma the least-squares solution of
   [df_0 df_1] gamma = f2 (df_0 = f1 - f0, df_1 = f2 - f1, likewise dx). Written into out;
   returns 0 (out untouched) where the 2x2 normal equations are ill-conditioned. */
static int gm_anderson(long n, const double* x0, const double* x1, const double* x2, const double* f0,
                       const double* f1, const double* f2, double* out) {
  double a11 = 0, a12 = 0, a22 = 0, b1 = 0, b2 = 0, d1, d2, det, g1, g2;
  long j;
  for (j = 0; j < n; j++) {
    d1 = f1[j] - f0[j]; d2 = f2[j] - f1[j];
    a11 += d1 * d1; a12 += d1 * d2; a22 += d2 * d2; b1 += d1 * f2[j]; b2 += d2 * f2[j];
  }
  det = a11 * a22 - a12 * a12;
  if (!(det > 1e-10 * a11 * a22)) return 0;
  g1 = (a22 * b1 - a12 * b2) / det;
  g2 = (a11 * b2 - a12 * b1) / det;
  for (j = 0; j < n; j++)
    out[j] = x2[j] + f2[j] - g1 * (x1[j] - x0[j] + f1[j] - f0[j]) - g2 * (x2[j] - x1[j] + f2[j] - f1[j]);
  return 1;
}

static int gm_converged(double rn, double rp, double drop, double tol, double floor_, int chord) {
  if (rn <= tol) return 1;
  if (rn <= floor_ && rn > 0.5 * rp) return chord ? (drop <= @STALL@) : 1;
  return 0;
}

typedef int (*gm_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

/* the driver's work space, freed at each return */
#define GM_FREE do { free(wrk); free(buf);@FREES@ } while (0)

/* jac <- M jac (N2 x N2, column-major), skipping the zeros of jac; T is work space. */
static void gm_left_multiply(const double* M, double* jac, double* T) {
  long i, j, k;
  double f;
  for (j = 0; j < N2; j++) {
    for (i = 0; i < N2; i++) T[i + j * N2] = 0;
    for (k = 0; k < N2; k++) {
      f = jac[k + j * N2];
      if (f == 0) continue;
      for (i = 0; i < N2; i++) T[i + j * N2] += M[i + k * N2] * f;
    }
  }
  memcpy(jac, T, sizeof(double) * N2 * N2);
}

/* jac <- (E - C A^-1 B) jac: the step Jacobian of an implicit kernel by the implicit function
   theorem, from A = dr/dw (nw, nw), B = dr/dz0 (nw, N2), C = dz1/dw (N2, nw), E = dz1/dz0
   (N2, N2), all column-major; A and B are overwritten (Gaussian elimination with partial
   pivoting), T (N2, N2) is work space. Returns 0 if A is singular. */
static int gm_chain(long nw, double* A, double* B, const double* C, double* E, double* jac, double* T,
                    double* piv) {
  long i, j, k, p;
  double s, a, f;
  char used[N2];  /* the columns of B (of z0) that the residual depends on: the others stay 0 */
  for (j = 0; j < N2; j++) {
    used[j] = 0;
    for (i = 0; i < nw; i++) if (B[i + j * nw] != 0) { used[j] = 1; break; }
  }
  for (k = 0; k < nw; k++) {
    p = k; a = fabs(A[k + k * nw]);
    for (i = k + 1; i < nw; i++) if (fabs(A[i + k * nw]) > a) { a = fabs(A[i + k * nw]); p = i; }
    if (!(a > 0)) return 0;
    piv[k] = (double) p;
    if (p != k) {
      for (j = 0; j < nw; j++) { s = A[k + j * nw]; A[k + j * nw] = A[p + j * nw]; A[p + j * nw] = s; }
      for (j = 0; j < N2; j++) if (used[j]) { s = B[k + j * nw]; B[k + j * nw] = B[p + j * nw]; B[p + j * nw] = s; }
    }
    for (i = k + 1; i < nw; i++) {
      f = A[i + k * nw] / A[k + k * nw];
      A[i + k * nw] = f;  /* the multiplier: A holds L (unit diagonal) and U, for gm_lu_solve */
      if (f == 0) continue;
      for (j = k + 1; j < nw; j++) A[i + j * nw] -= f * A[k + j * nw];
      for (j = 0; j < N2; j++) if (used[j]) B[i + j * nw] -= f * B[k + j * nw];
    }
  }
  for (j = 0; j < N2; j++) {
    if (!used[j]) continue;
    for (k = nw - 1; k >= 0; k--) {
      s = B[k + j * nw];
      for (i = k + 1; i < nw; i++) s -= A[k + i * nw] * B[i + j * nw];
      B[k + j * nw] = s / A[k + k * nw];
    }
  }
  /* T = E - C X, skipping the zeros of C and of X's unused columns */
  memcpy(T, E, sizeof(double) * N2 * N2);
  for (j = 0; j < N2; j++) {
    if (!used[j]) continue;
    for (k = 0; k < nw; k++) {
      f = B[k + j * nw];
      if (f == 0) continue;
      for (i = 0; i < N2; i++) T[i + j * N2] -= C[i + k * N2] * f;
    }
  }
  gm_left_multiply(T, jac, E);
  return 1;
}

/* x <- A^-1 x from gm_chain's factors of A (row interchanges piv, multipliers below the diagonal,
   U on and above it). */
static void gm_lu_solve(long n, const double* LU, const double* piv, double* x) {
  long i, k, p;
  double s;
  for (k = 0; k < n; k++) {
    p = (long) piv[k];
    if (p != k) { s = x[k]; x[k] = x[p]; x[p] = s; }
  }
  for (i = 1; i < n; i++) {
    s = x[i];
    for (k = 0; k < i; k++) s -= LU[i + k * n] * x[k];
    x[i] = s;
  }
  for (i = n - 1; i >= 0; i--) {
    s = x[i];
    for (k = i + 1; k < n; k++) s -= LU[i + k * n] * x[k];
    x[i] = s / LU[i + i * n];
  }
}

/* out <- w - A^-1 r, from gm_chain's factors of A: a Newton step with a factored Jacobian. */
static void gm_lu_step(long n, const double* LU, const double* piv, const double* w, const double* r,
                       double* out) {
  long j;
  for (j = 0; j < n; j++) out[j] = r[j];
  gm_lu_solve(n, LU, piv, out);
  for (j = 0; j < n; j++) out[j] = w[j] - out[j];
}

/* Run n steps from Z[0] (row-major (n+1, N2)) with step sizes hs (n,). Writes Z[1..], the
   iterations of each step (its), det(G_D) / trace(G_D)^k at each new state (gd), and
   info[0] = 1 if the last step stopped by non-convergence (or, with the Jacobian, at a
   singular dr/dw). In a library built with the Jacobian, jac (N2, N2, column-major) is
   multiplied from the left by each converged step's dz1/dz0 (else it is not used).
   Returns the number of steps done; a return value < n stops at the first step that did not
   converge or whose state is not finite (that state is written, and jac holds the product of
   the steps done). */
GM_EXPORT long @ENTRY@(const double* hs, long n, double tol, double floor_, long max_iter,
                        double* Z, long* its, double* info, double* gd, double* jac) {
  casadi_int iw[@IW@ + 1];
  double *wrk = (double*) malloc(sizeof(double) * (@W@ + 1));
  double *buf = (double*) malloc(sizeof(double) * (9 * @NW@ + @NJ@ + 2 * N2 + 4
                                                   + (@JAC@ ? (@NW@ + N2) * (@NW@ + N2) + 2 * N2 * N2 : 0)));
  /* hist: the last three chord iterates and steps of a kernel, for gm_anderson */
  double *hist = buf, *w = hist + 6 * @NW@, *w2 = w + @NW@, *r = w2 + @NW@, *jn = r + @NW@;
  double *za = jn + @NJ@, *zb = za + N2;
  /* the sensitivities dr/dw, dr/dz0, dz1/dw, dz1/dz0 and a product (column-major), for jac */
  double *sA = zb + N2, *sB = sA + @NW@ * @NW@, *sC = sB + @NW@ * N2, *sE = sC + N2 * @NW@, *sT = sE + N2 * N2;
  const casadi_real* arg[@ARG@ + 1];
  casadi_real* res[@RES@ + 1];
  long i, j;
@DECLARATIONS@
  info[0] = 0;
  for (i = 0; i < n; i++) {
    long total = 0;
    int ok = 1;
    double *zout = Z + (i + 1) * N2;
    memcpy(za, Z + i * N2, sizeof(double) * N2);
    if (@JAC@) memcpy(sT + N2 * N2, jac, sizeof(double) * N2 * N2);  /* restored if the step fails */
@KERNELS@
    memcpy(zout, za, sizeof(double) * N2);
    its[i] = total;
    arg[0] = zout; res[0] = gd + i;
    basis_gd(arg, res, iw, wrk, 0);
    if (!ok) { info[0] = 1; GM_FREE; return i; }
    for (j = 0; j < N2; j++) if (!isfinite(zout[j])) {
      if (@JAC@) memcpy(jac, sT + N2 * N2, sizeof(double) * N2 * N2);
      GM_FREE; return i;
    }
  }
  GM_FREE;
  return n;
}
"""

_IMPLICIT = r"""
    {  /* kernel @K@: implicit, nw = @KNW@ */
      double hk = @FRAC@ * hs[i], rn, rp = INFINITY, drop = 1.0, *t;
      long it = 0, nh = 0;
      int accelerate = 0, reuse = @REUSE@ && have@K@;  /* iterate with the last step's dr/dw */
      arg[0] = za; arg[1] = &hk; res[0] = w; res[1] = jn;
      k@K@_guess(arg, res, iw, wrk, 0);
      arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = r;
      k@K@_res(arg, res, iw, wrk, 0);
      rn = gm_norm(r, @KNW@, za);
      while (!gm_converged(rn, rp, drop, tol, floor_, @CHORD@ || reuse)) {
        if (reuse && it >= 1 && rn > floor_ && rn > @SLOW@ * rp) reuse = 0;  /* slow: Newton from here */
        if (it >= max_iter || !(rn < 1e300) || (@CHORD@ && it >= 2 && rn > floor_ && rn > @SLOW@ * rp)) {
          ok = 0;
          break;
        }
        if (reuse) {
          gm_lu_step(@KNW@, lu@K@, piv@K@, w, r, w2);
        } else {
          arg[0] = w; arg[1] = r; arg[2] = jn; arg[3] = za; arg[4] = &hk; res[0] = w2;
          k@K@_corr(arg, res, iw, wrk, 0);
        }
        if (@CHORD@ && accelerate) {  /* the chord is slow: keep iterates and steps, accelerate */
          double *hx = hist + (nh % 3) * @KNW@, *hf = hist + (3 + nh % 3) * @KNW@;
          for (j = 0; j < @KNW@; j++) { hx[j] = w[j]; hf[j] = w2[j] - w[j]; }
          nh++;
          if (nh >= 3)
            gm_anderson(@KNW@, hist + ((nh - 3) % 3) * @KNW@, hist + ((nh - 2) % 3) * @KNW@,
                        hist + ((nh - 1) % 3) * @KNW@, hist + (3 + (nh - 3) % 3) * @KNW@,
                        hist + (3 + (nh - 2) % 3) * @KNW@, hist + (3 + (nh - 1) % 3) * @KNW@, w2);
        }
        t = w; w = w2; w2 = t;
        rp = rn;
        arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = r;
        k@K@_res(arg, res, iw, wrk, 0);
        rn = gm_norm(r, @KNW@, za);
        if (rn < drop * rp) drop = rn / rp;
        if (@CHORD@ && rn > @ACCEL@ * rp) accelerate = 1;
        it++;
      }
      if ((@CHORD@ || reuse) && ok && rn > 0) {  /* polish: one more correction (see the docstring) */
        if (reuse) {
          gm_lu_step(@KNW@, lu@K@, piv@K@, w, r, w2);
        } else {
          arg[0] = w; arg[1] = r; arg[2] = jn; arg[3] = za; arg[4] = &hk; res[0] = w2;
          k@K@_corr(arg, res, iw, wrk, 0);
        }
        t = w; w = w2; w2 = t;
        it++;
      }
      total += it;
@CHAIN@
      arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = zb;
      k@K@_out(arg, res, iw, wrk, 0);
      t = za; za = zb; zb = t;
      if (!ok) {
        if (@JAC@) memcpy(jac, sT + N2 * N2, sizeof(double) * N2 * N2);
        memcpy(zout, za, sizeof(double) * N2); its[i] = total; info[0] = 1; GM_FREE; return i;
      }
    }
"""

_CHAIN_IMPLICIT = r"""      if (ok) {  /* the step Jacobian of kernel @K@ at its converged unknowns */
        arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = sA; res[1] = sB; res[2] = sC; res[3] = sE;
        k@K@_sens(arg, res, iw, wrk, 0);
        if (!gm_chain(@KNW@, sA, sB, sC, sE, jac, sT, piv@K@)) ok = 0;
        else if (@REUSE@) { memcpy(lu@K@, sA, sizeof(double) * @KNW@ * @KNW@); have@K@ = 1; }
      }"""

_CHAIN_EXPLICIT = r"""      if (ok) {  /* the step Jacobian of kernel @K@, written whole by its function */
        arg[0] = @SENS_ARGS@; res[0] = sE;
        k@K@_sens(arg, res, iw, wrk, 0);
        gm_left_multiply(sE, jac, sT);
      }"""

_EXPLICIT = r"""
    {  /* kernel @K@: explicit */
      double hk = @FRAC@ * hs[i], *t;
@CHAIN@
      arg[0] = za; arg[1] = &hk; res[0] = zb;
      k@K@_out(arg, res, iw, wrk, 0);
      t = za; za = zb; zb = t;
    }
"""


class CompiledC:
    """A method compiled to C (the driver above and the kernels' functions), loaded with ctypes:
    ``run(Z, hs, tol, max_iter, its, ratio) -> steps done`` fills ``Z[1:]``. ``path`` is the
    cached library, ``key`` its sha256 key, ``compiled_now`` whether it was compiled for this
    object (not found in memory or in the cache)."""

    def __init__(self, source, library, compiled_now):
        self.N2, self.mode, self.jacobian = source.nz, source.mode, source.jacobian
        self.key, self.path, self.compiled_now = source.key, source.path, compiled_now
        self._library, self._fn, self._fd = library
        self._local = threading.local()

    @property
    def last_converged(self):
        return getattr(self._local, "converged", True)

    def run(self, Z, hs, tol, max_iter, its, ratio, jac=None):
        """Steps ``hs`` ``(n,)`` from ``Z[0]`` into ``Z[1:]`` (a C-contiguous ``(n+1, nz)`` view),
        ``its`` and ``ratio`` (``basis_gd`` of each new state) ``(n,)``; returns the number of
        converged steps with finite states. ``jac`` ``(nz, nz)``, Fortran-ordered, a library built
        with the Jacobian only: multiplied from the left by the Jacobian of each step done."""
        hs = np.ascontiguousarray(hs, dtype=float)
        out_its = np.zeros(hs.size, dtype=np.int64)
        out_ratio = np.empty(hs.size)
        info = np.zeros(1)
        assert Z.flags.c_contiguous and Z.dtype == np.float64
        if self.jacobian and jac is None:
            jac = np.asfortranarray(np.eye(self.N2))
        if jac is not None:
            assert self.jacobian and jac.flags.f_contiguous and jac.dtype == np.float64 and jac.shape == (self.N2,) * 2
        done = self._fn(hs.ctypes.data, hs.size, tol, NEWTON_FLOOR, max_iter, Z.ctypes.data,
                        out_its.ctypes.data, info.ctypes.data, out_ratio.ctypes.data,
                        None if jac is None else jac.ctypes.data)
        its[:done] = out_its[:done]
        ratio[:done] = out_ratio[:done]
        self._local.converged = info[0] == 0
        return int(done)


__all__ = ["integrate_compiled", "run_batch", "flow_compiled", "note_python_flow", "compiler", "applies", "cache_dir", "compile_estimate", "compiled_method",
           "method_source", "kernel_view", "kernel_functions", "solve_block_triangular", "KernelView", "MethodSource",
           "CompiledC", "CompilerUnavailable"]
