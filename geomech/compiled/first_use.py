"""First use of a library in a process: the rent-or-buy rule.

A library in memory or in the cache is always used. Otherwise a run (``backend="auto"``)
starts on the Python reference loop, which measures its seconds per step (after a first,
warm-up step). Once the Python seconds this run is expected to take (plus those already spent
on this problem and method in this process) reach ``ROUGH_MARGIN`` times a rough compile
estimate (:attr:`MethodSource.rough`, from the gradient's size) and then the estimate of the
generated C (:func:`~geomech.compiled.build.compile_estimate`, per translation unit, at the
machine's load), the library is compiled in a background thread while the run goes on in
Python, and the run switches to it when it is loaded. A short run on a cold cache thus
compiles nothing and costs the Python loop plus the key; a long one pays no wait. Shooting's
flow (:meth:`_FirstUse.flow`) compiles once its Python step Jacobians have cost
``FLOW_COMPILE_SHARE`` times the rough estimate. Compiling logs ``compiling <method> for
<system> (first use, about <s> s)`` and ``compiled <method> for <system> in <s> s`` at INFO on
the ``geomech`` logger.
"""

from __future__ import annotations

import time
import warnings

from ..errors import GeomechWarning, ModelTooLargeError
from . import build, settings
from .build import CompilerUnavailable
from .settings import _LOCK, log
from .source import MethodSource, method_source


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
        self._elsewhere = None  # when a compile running in another process was last seen

    @property
    def source(self) -> "MethodSource":
        return method_source(self.ocp, self.integrator, self.mode, self.jacobian)

    def _fail(self, exc):
        self._failed = True
        source, instead = self.source, "using the Python step Jacobians" if self.jacobian else "running the Python loop"
        warnings.warn(
            f"compiling {source.name} for {source.system} failed ({exc}); {instead} instead",
            GeomechWarning,
            stacklevel=6,
        )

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
                if self._method is None and build.running_build(source.path) is not None:
                    self._elsewhere = time.monotonic()  # compiling in another process: look again
            elif source.key in build._LOADED:
                self._method = source.compiled(block=False)
            elif self._elsewhere is not None and time.monotonic() - self._elsewhere > 1.0:
                self._elsewhere = time.monotonic() if build.running_build(source.path) is not None else None
                self._method = source.compiled(block=False)
        except CompilerUnavailable:
            self._failed = True
        return self._method is not None or self._failed or self._elsewhere is not None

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
        try:  # the estimate generates the C
            compile_now = expected >= settings.ROUGH_MARGIN * source.rough and expected >= source.estimate
            if compile_now:
                self._build = source.start_build()
        except ModelTooLargeError as exc:  # out of memory generating the C: the Python loop may still fit
            self._fail(exc)
            return None
        if not compile_now and not self._explained:
            self._explained = True
            log.debug(
                "running %s for %s in Python: %d steps of %.2g s, compiling would take about %.1f s",
                source.name,
                source.system,
                remaining,
                step_seconds,
                source.rough if expected < settings.ROUGH_MARGIN * source.rough else source.estimate,
            )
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
            if self.python_seconds >= settings.FLOW_COMPILE_SHARE * source.rough:  # rent, then buy
                self._build = source.start_build()
            elif not self._explained:
                self._explained = True
                log.debug(
                    "%s for %s: the Python step Jacobians until they have taken %.1f s (compiling would "
                    "take about %.0f s)",
                    source.name,
                    source.system,
                    settings.FLOW_COMPILE_SHARE * source.rough,
                    source.rough,
                )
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
