"""The compiled path's settings: the limits and factors that shape the generated code and the
first-use rule (each part of a library's cache key where it shapes the code), the compiler and
the cache directory, and the lock the package's process-wide state is guarded by.

Set them on the package (``geomech.compiled.INLINE_LIMIT = 0``): the package forwards the
assignment here, and every module reads them here when it runs.
"""

from __future__ import annotations

import logging
import os
import shlex
import shutil
import threading
from pathlib import Path

log = logging.getLogger("geomech")

#: Newton variants of the compiled step (see the module docstring)
NEWTON_MODES = ("auto", "chord", "newton")
#: the backends of the compiled runner: C once it pays, the Python loop until then (``"auto"``,
#: first use), or C compiled first (``"compiled"``); see :mod:`geomech.arguments`
BACKENDS = ("auto", "compiled")
#: compiler flags for the generated C, besides the optimisation level (and ``-shared`` to link)
CFLAGS = ("-fPIC", "-fvisibility=hidden", "-fno-math-errno", "-Wall", "-Wextra")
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
#: the compile-time model of :func:`compile_estimate`: CPU seconds = fixed + per_MB * MB + per_MB2 * MB^2
#: per translation unit, per optimisation level (an idle machine; compile_estimate stretches them by
#: the load): gcc's register allocation at -O1 and -O2 grows faster than linearly in a function's
#: size, -O0 stays linear. Fitted (relative error) to the CPU seconds of the 34 units of
#: bench/compile_estimate.py's 16 libraries, each compiled alone (2 cores, gcc 12, 2026-12-17);
#: units of the same size and level differ over 5x (gcc's hard-register assignment on the
#: Jacobian's one-direction derivative), which no model of the size alone removes
COMPILE_SECONDS = {"-O0": (0.013, 1.43), "-O1": (0.039, 5.35, 10.5), "-O2": (0.039, 5.35, 10.5)}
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

#: guards the package's process-wide state (loaded libraries, builds, per-problem caches)
_LOCK = threading.RLock()


def compiler() -> str:
    """The C compiler the compiled path uses: ``$CC``, else gcc, cc or clang on the PATH; ``""``
    if there is none."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc") or shutil.which("clang") or ""


def compiler_command(cc: str) -> list:
    """The words of the compiler ``cc`` as a command, split as a shell would (``CC="ccache gcc"``
    is ``["ccache", "gcc"]``)."""
    return shlex.split(cc)


def cache_dir() -> Path:
    """The directory of compiled libraries: ``$GEOMECH_CACHE`` or ``~/.cache/geomech``."""
    return Path(os.environ.get("GEOMECH_CACHE") or Path.home() / ".cache" / "geomech")


def _state_size(ocp) -> int:
    return ocp.nz if hasattr(ocp, "nz") else 2 * ocp.N


def _configuration_size(ocp) -> int:
    return ocp.nq if hasattr(ocp, "nq") else ocp.n


def _system_name(ocp) -> str:
    return getattr(ocp.system, "name", None) or "this problem"
