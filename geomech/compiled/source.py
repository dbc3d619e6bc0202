"""A method on a problem as the compiled path needs it (:class:`MethodSource`): its cache key,
its compile estimates, its casadi functions and C, and the build that turns them into a loaded
library (now, or in a background thread: :class:`_Build`).

The key is a sha256 of what determines the code: the serialized SX kernels of the Python loop
(``integrator.kernels(ocp)``, which the Python loop builds anyway; each kernel serialized once
per problem, also when several methods share it) and ``G_D``, the sources that turn them into
C (Python and C, :func:`~geomech.compiled.codegen._source_digest`), the settings that shape the
code, the compiler and the casadi version. It is computed once per problem and method (kept on
the problem); the MX kernels and the C are generated only to compile.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from pathlib import Path

import casadi as ca

from .. import integrators
from ..errors import out_of_memory, symbolic_memory
from ..integrators import base
from . import build, settings
from .build import CompiledC, CompilerUnavailable, compile_estimate
from .codegen import (
    _basis_digest,
    _driver,
    _function_digest,
    _level,
    _once_per_step,
    _source_digest,
    _split,
    casadi_code,
)
from .kernels import _gradient_size, basis_metric_function, kernel_functions, kernel_view
from .settings import _LOCK, _state_size, _system_name, cache_dir, compiler, log

#: what gcc and clang print when they run out of memory (gcc's cc1 under a memory limit, clang's
#: LLVM, either driver when the kernel's OOM killer stopped the compiler)
COMPILER_OUT_OF_MEMORY = (
    "out of memory allocating",
    "virtual memory exhausted",
    "Cannot allocate memory",
    "Killed signal terminated program",
    "LLVM ERROR: out of memory",
    "std::bad_alloc",
)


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


class MethodSource:
    """A method on a problem, as the compiled path needs it. Cheap: its cache ``key`` (sha256 of
    the serialized SX kernels the Python loop runs, ``integrator.kernels(ocp)``, and of
    ``G_D``, with the sources that shape the generated code: :func:`_source_digest`, the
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
        self.nu = getattr(ocp, "nu", 0)  # inputs per step after the state (the forced equations)
        kernels = integrator.kernels(ocp)
        self.cc = compiler()
        digest = hashlib.sha256()
        parts = [
            ca.__version__,
            self.cc,
            repr(
                (
                    settings.CFLAGS,
                    settings.O2_LIMIT,
                    settings.O0_LIMIT,
                    settings.SPLIT_LIMIT,
                    settings.INLINE_LIMIT,
                    base.CHORD_STALL,
                    settings.CHORD_SLOW,
                    settings.CHORD_ACCELERATE,
                    settings.FLOW_REUSE,
                )
            ),
            _source_digest(),
            repr(integrator.cache_key()),
            mode,
            str((self.nz, self.nu)),
            _basis_digest(ocp),
            "jacobian" if jacobian else "",
        ]
        with self._memory("serializing the kernels (the cache key)"):
            for kernel, fraction in kernels:
                parts += [repr((kernel.nw, float(fraction)))] + [
                    _function_digest(ocp, f) for f in (kernel.guess, kernel.residual, kernel.output)
                ]
        for part in parts:
            digest.update(part.encode())
            digest.update(b"\0")
        self.key = digest.hexdigest()
        self.entry = f"gm_run_{self.key[:16]}"
        size = settings.BYTES_PER_INSTRUCTION * _gradient_size(ocp)
        if not jacobian:
            self.rough = compile_estimate([(size, _level(size))])
        elif size <= settings.BYTES_PER_INSTRUCTION * settings.INLINE_LIMIT:  # inlined: derivatives along each unknown
            size *= 1 + max(k.nw for k, _ in kernels) + self.nz  # and state entry (the sleigh: 95 kB)
            self.rough = compile_estimate([(size, _level(size))])
        else:  # the gradient, the driver and the rest about as large, the one-direction derivative 3x
            self.rough = compile_estimate([(size, "-O1"), (size, "-O1"), (3 * size, _level(3 * size))])
        self._pieces = self._code = None

    def _memory(self, what: str) -> symbolic_memory:
        """Memory exhaustion while ``what`` (a stage of the library) as a ModelTooLargeError."""
        return symbolic_memory(
            f"{what} of the compiled library of {self.name} for {self.system}",
            getattr(self.ocp, "nv", None),
            "run backend='python' (it needs no library), ",
        )

    @property
    def basis_g(self) -> ca.Function:
        """:func:`~geomech.compiled.kernels.basis_metric_function` of the problem."""
        return basis_metric_function(self.ocp)

    @property
    def pieces(self) -> list:
        """``[(kernel_functions(...), fraction), ...]`` on the problem's :class:`KernelView`."""
        with _LOCK:
            if self._pieces is None:
                with self._memory("building the casadi functions"):
                    view = kernel_view(self.ocp)
                    try:
                        kernels, symbol = self.integrator.kernels(view), ca.MX
                    except (TypeError, NotImplementedError, RuntimeError) as exc:  # a kernel written for SX only
                        if out_of_memory(exc):
                            raise
                        log.debug(
                            "%s for %s: the kernel cannot be built in MX (%s); expanding it in SX",
                            self.name,
                            self.system,
                            exc,
                        )
                        kernels, symbol = self.integrator.kernels(kernel_view(self.ocp, ca.SX)), ca.SX
                    self._pieces = [
                        (
                            kernel_functions(
                                k,
                                i,
                                self.nz + self.nu,
                                self.mode,
                                inline=view.inline,
                                symbol=symbol,
                                jacobian=self.jacobian,
                            ),
                            fraction,
                        )
                        for i, (k, fraction) in enumerate(kernels)
                    ]
            return self._pieces

    def _generate(self):
        with _LOCK:
            if self._code is not None:
                return
            pieces = self.pieces
            with self._memory("generating the C"):
                functions = [f for p, _ in pieces for f in p.values() if isinstance(f, ca.Function)] + [self.basis_g]
                code = casadi_code(functions) + _driver(
                    pieces,
                    functions,
                    self.nz,
                    self.ocp.system.distribution.k,
                    self.mode,
                    self.jacobian,
                    self.entry,
                    self.nu,
                )
                units = _split(code, _once_per_step(pieces)) if len(code) > settings.O2_LIMIT else None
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
        # the first-use rule weighs a background compile: one compiler fewer than the CPUs
        return compile_estimate(
            [(len(text), level) for _, text, level in self.units], jobs=max(1, (os.cpu_count() or 1) - 1)
        )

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
            if self.key in build._LOADED:
                return CompiledC(self, build._LOADED[self.key], compiled_now=False)
            job = build._BUILDS.get(self.key)
        if job is not None:  # compiling in the background
            if not block:
                return None
            return job.result()
        path = self.path
        library = build._load_cached(path, self.entry)
        if library is None:  # compiling in another process (one that started it, maybe gone)?
            folder = build.running_build(path)
            if folder is not None:
                if not block:
                    return None
                log.info(
                    "waiting for the compile of %s for %s running in another process (%s)",
                    self.name,
                    self.system,
                    folder.name,
                )
                build.wait_for_build(folder)
                library = build._load_cached(path, self.entry)
        if library is not None:
            with _LOCK:
                library = build._LOADED.setdefault(self.key, library)
            return CompiledC(self, library, compiled_now=False)
        if not block:
            return None
        return self._build()

    def start_build(self) -> "_Build":
        """Compile in a background thread (one per key and process); returns the :class:`_Build`."""
        self._generate()  # here, not in the thread: casadi holds the GIL
        with _LOCK:
            job = build._BUILDS.get(self.key)
            if job is None:
                job = build._BUILDS[self.key] = _Build(self)
                job.start()
            return job

    def _build(self):
        with _LOCK:  # a build of the same key may have started in the meantime
            job = build._BUILDS.get(self.key)
        if job is not None:
            return job.result()
        return self._build_now()

    def start_compile(self, background=False):
        """Log the compile and start its compile process: ``(time started, (process, folder))``."""
        if not self.cc:
            raise CompilerUnavailable("no C compiler found (set CC, or use backend='python')")
        log.info(
            "compiling %s for %s (first use, about %.0f s%s) into %s",
            self.name,
            self.system,
            self.estimate,
            ", in the background" if background else "",
            self.path.parent,
        )
        return time.perf_counter(), build.start_compile(self.units, self.cc, self.path, background)

    def _build_now(self, background=False, started=None):
        path = self.path
        start, process = started or self.start_compile(background)
        try:
            data = build._compile(self.units, self.cc, path, background, process)
        except CompilerUnavailable as exc:
            said = [line.strip() for line in str(exc).splitlines() if any(s in line for s in COMPILER_OUT_OF_MEMORY)]
            if said:
                raise self._memory("compiling the C").error(f" (the compiler: {said[0]})") from None
            raise CompilerUnavailable(f"{exc}\n(backend='python' runs without a compiler)") from None
        library = build._dlopen(data, path, self.entry)
        seconds = time.perf_counter() - start
        self.compile_seconds = seconds
        build._calibrate(seconds / self.estimate)
        log.info("compiled %s for %s in %.1f s, cached as %s", self.name, self.system, seconds, path.name)
        with _LOCK:
            library = build._LOADED.setdefault(self.key, library)
        return CompiledC(self, library, compiled_now=True)


class _Build:
    """A compile in a background thread: ``done()``, ``result()`` (the :class:`CompiledC`, or the
    exception the compile raised)."""

    def __init__(self, source):
        self.source = source
        self._event = threading.Event()
        self._value = self._error = None
        self.thread = threading.Thread(target=self._work, name=f"geomech-compile-{source.name}", daemon=True)

    def start(self):
        """Start the compile process now (so that it runs even if this process ends at once), then
        the thread that waits for it; a compile that cannot start fails the build."""
        try:
            self._started = self.source.start_compile(background=True)
        except BaseException as exc:  # noqa: BLE001 (handed to the thread that asks)
            self._error = exc
            with _LOCK:
                build._BUILDS.pop(self.source.key, None)
            self._event.set()
            return
        self.thread.start()

    def _work(self):
        try:
            self._value = self.source._build_now(background=True, started=self._started)
        except BaseException as exc:  # noqa: BLE001 (handed to the thread that asks)
            self._error = exc
        finally:
            with _LOCK:
                build._BUILDS.pop(self.source.key, None)
            self._event.set()

    def done(self) -> bool:
        return self._event.is_set()

    def result(self):
        self._event.wait()
        if self._error is not None:
            raise self._error
        return self._value
