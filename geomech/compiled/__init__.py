"""The compiled path: a whole run of a method in one call of generated C code.

:func:`integrate_compiled` returns the same :class:`~geomech.trajectory.Trajectory` as the
Python reference loop of :func:`geomech.integrate` (which dispatches here by its backend, see
:mod:`geomech.arguments`); :func:`flow_compiled` is shooting's flow with its Jacobian. One job
per module, in the order the data flows:

- :mod:`~geomech.compiled.settings`: the limits and factors, the compiler, the cache directory;
- :mod:`~geomech.compiled.kernels`: the casadi functions of each kernel of a step;
- :mod:`~geomech.compiled.codegen`: the C (casadi's functions, ``driver.c`` and the kernel
  templates filled by one template rule, the translation units) and the digests of its sources;
- :mod:`~geomech.compiled.source`: a method on a problem (:class:`MethodSource`): its cache key,
  compile estimates and build;
- :mod:`~geomech.compiled.build`: compiling, the disk cache and its integrity, loading;
- :mod:`~geomech.compiled.first_use`: the rent-or-buy rule on a cold cache;
- :mod:`~geomech.compiled.run`: the runs (the loop with its fallback to the reference);
- :mod:`~geomech.compiled.flow`: the flow with its Jacobian, for shooting;
- :mod:`~geomech.compiled.forced`: the forced equations' runs, for :func:`geomech.simulate`.

The settings (``INLINE_LIMIT``, ``FLOW_COMPILE_SHARE``, ...) and the process-wide state
(``_LOADED``, ``_BUILDS``, ...) can be set on this package: an assignment here is forwarded to
the module that owns the name, which reads it when it runs.
"""

from __future__ import annotations

import sys
import types

from ..integrators.base import CHORD_STALL
from . import build, codegen, first_use, flow, forced, kernels, run, settings, source
from .build import _ACTIVE, _BUILDS, _LOADED, _SLOWDOWN, CompiledC, CompilerUnavailable, _compile, compile_estimate
from .codegen import _DIGEST
from .first_use import _first_use
from .flow import flow_compiled, note_python_flow
from .forced import simulate_compiled
from .kernels import (
    KernelView,
    basis_condition,
    basis_metric_function,
    kernel_functions,
    kernel_view,
    solve_block_triangular,
)
from .run import applies, compiled_method, integrate_compiled, run_batch
from .settings import (
    BACKENDS,
    BYTES_PER_INSTRUCTION,
    CFLAGS,
    CHORD_ACCELERATE,
    CHORD_SLOW,
    COMPILE_SECONDS,
    ESCALATE_FRACTION,
    FLOW_COMPILE_SHARE,
    FLOW_REUSE,
    INLINE_LIMIT,
    NEWTON_MODES,
    O0_LIMIT,
    O2_LIMIT,
    ROUGH_MARGIN,
    SPLIT_LIMIT,
    VIEWED,
    cache_dir,
    compiler,
)
from .source import MethodSource, method_source

__all__ = [
    "integrate_compiled",
    "run_batch",
    "flow_compiled",
    "simulate_compiled",
    "note_python_flow",
    "compiler",
    "applies",
    "cache_dir",
    "compile_estimate",
    "compiled_method",
    "method_source",
    "kernel_view",
    "kernel_functions",
    "solve_block_triangular",
    "basis_condition",
    "basis_metric_function",
    "KernelView",
    "MethodSource",
    "CompiledC",
    "CompilerUnavailable",
    "CHORD_STALL",
]

#: names whose assignment on the package is forwarded to their owner (see the docstring)
_OWNERS = {
    **{
        name: settings
        for name in (
            "BACKENDS",
            "BYTES_PER_INSTRUCTION",
            "CFLAGS",
            "CHORD_ACCELERATE",
            "CHORD_SLOW",
            "COMPILE_SECONDS",
            "ESCALATE_FRACTION",
            "FLOW_COMPILE_SHARE",
            "FLOW_REUSE",
            "INLINE_LIMIT",
            "NEWTON_MODES",
            "O0_LIMIT",
            "O2_LIMIT",
            "ROUGH_MARGIN",
            "SPLIT_LIMIT",
            "VIEWED",
        )
    },
    **{name: build for name in ("_ACTIVE", "_BUILDS", "_LOADED", "_SLOWDOWN", "_compile")},
    "_DIGEST": codegen,
}


class _Package(types.ModuleType):
    def __setattr__(self, name, value):
        owner = _OWNERS.get(name)
        if owner is not None:
            setattr(owner, name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
