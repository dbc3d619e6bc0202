"""The argument rules that the time loops and shooting share: the time grid, Newton's options
and the one backend vocabulary.

A leaf module (numpy, :mod:`geomech.errors`, :mod:`geomech.checks`): :mod:`geomech.integrate`,
:mod:`geomech.compiled` and shooting import it, and it imports none of them.

Backends. One vocabulary for :func:`geomech.integrate`, :func:`geomech.integrate_batch`,
:func:`geomech.compiled.integrate_compiled` and shooting; :func:`backend` checks a value and
returns its canonical name:

``"auto"``
    the compiled path when it pays, never waiting for a compiler: a library in memory or in the
    cache is used at once; otherwise the work starts on the Python reference loop, which measures
    its seconds per step, and a compile starts in the background only once the Python seconds
    still to come (for a batch: of every trajectory still to run; for shooting: of the step
    Jacobians solved so far) repay its estimated compile time, the rent-or-buy rule. The work
    switches to the library when it is loaded. Problems the compiled path cannot run (an MX
    Hamiltonian: a cost not quadratic in ``u``) run on the Python loop. A failed compile warns
    once and the work goes on in Python.
``"compiled"``
    compile first and wait (or load the cached library), then run everything compiled. Without a
    working C compiler: :class:`geomech.compiled.CompilerUnavailable`, naming
    ``backend='python'`` as the way out; a problem the compiled path cannot run is refused
    with the same way out.
``"python"``
    the reference loop: one casadi call per Newton iteration, no compiler, no cache.

Old names, accepted for one release with a :class:`DeprecationWarning` (:data:`DEPRECATED`):
``"c"`` (the compiled runner's and shooting's word for ``"compiled"``), ``"adaptive"`` (their
word for ``"auto"``) and ``"casadi"`` (a runner that evaluated the compiled path's functions in
casadi's virtual machine without a C compiler; it is gone, and ``"python"`` is what runs without
a compiler).
"""

from __future__ import annotations

import warnings

import numpy as np

from .checks import positive_integer, positive_real, real_number
from .errors import GeomechInputError

__all__ = [
    "BACKENDS",
    "DEPRECATED",
    "MAX_STEPS",
    "MAX_TRAJECTORY_BYTES",
    "backend",
    "check_newton_options",
    "check_progress",
    "time_grid",
]

#: the backend names (see the module docstring)
BACKENDS = ("auto", "compiled", "python")
#: old backend names, accepted with a DeprecationWarning for one release: old name -> new name
DEPRECATED = {"c": "compiled", "adaptive": "auto", "casadi": "python"}
#: the most steps :func:`time_grid` makes: larger grids are refused up front (``T / h`` steps)
MAX_STEPS = 10_000_000
#: the most bytes a trajectory on the grid may take, ``(steps + 1) * state_size * 8``, where
#: :func:`time_grid` is given the state size
MAX_TRAJECTORY_BYTES = 2 * 1024**3


def backend(value, where: str = "integrate", stacklevel: int = 2) -> str:
    """The canonical backend name of ``value`` (one of :data:`BACKENDS`; an old name of
    :data:`DEPRECATED` is mapped to its new one with a :class:`DeprecationWarning` naming
    ``where``, the function it was given to, and attributed to the caller ``stacklevel`` frames
    up from the caller of this function); anything else is a GeomechInputError."""
    if isinstance(value, str) and value in BACKENDS:
        return value
    if isinstance(value, str) and value in DEPRECATED:
        new = DEPRECATED[value]
        gone = " (casadi's virtual-machine runner is removed)" if value == "casadi" else ""
        warnings.warn(
            f"{where}(backend={value!r}) is deprecated{gone}: use backend={new!r}; the old name is "
            "accepted until the next release",
            DeprecationWarning,
            stacklevel=stacklevel + 1,
        )
        return new
    raise GeomechInputError(f"backend must be one of {BACKENDS}, got {value!r}")


def check_progress(progress):
    """``progress`` if it is None or a callable ``(steps_done, steps_total)``, else a GeomechInputError."""
    if progress is not None and not callable(progress):
        raise GeomechInputError(f"progress must be a callable (steps_done, steps_total) or None, got {progress!r}")
    return progress


def check_newton_options(tol, max_iter, names=("tol", "max_iter")):
    """Newton's tolerance must be a finite real number > 0 and its iteration cap an integer >= 1
    (GeomechInputError naming ``names`` otherwise); returns ``(tol, max_iter)`` as float, int."""
    return (
        positive_real(tol, names[0], what=" (Newton's relative residual tolerance)"),
        positive_integer(max_iter, names[1]),
    )


def time_grid(T, h, state_size=None) -> np.ndarray:
    """``(N+1,)`` times ``0, h, 2h, ..., T``; the last step is shortened if ``T / h`` is not whole.

    ``T`` a finite real number ``>= 0``, ``h`` one ``> 0`` (GeomechInputError naming it
    otherwise). Refused up front (GeomechInputError naming the step count and the memory):
    grids of more than :data:`MAX_STEPS` steps and, if ``state_size`` (the number of floats
    per sample, e.g. ``ocp.nz``) is given, trajectories of more than :data:`MAX_TRAJECTORY_BYTES`.
    """
    T = real_number(T, "T")
    h = positive_real(h, "h", what=" (the step)")
    if not (np.isfinite(T) and T >= 0):
        raise GeomechInputError(f"the final time T must be a finite number >= 0, got T = {T!r}")
    if state_size is not None:
        state_size = positive_integer(state_size, "state_size")
    ratio = T / h  # inf, not an exception, for a subnormal h
    count = f"{ratio:.3g}" if np.isfinite(ratio) else "more than 1e308"
    if ratio - 1e-9 > MAX_STEPS:
        raise GeomechInputError(
            f"T = {T:g} with h = {h:g} is {count} steps, more than geomech.arguments.MAX_STEPS = "
            f"{MAX_STEPS:,}"
            + (
                f" (a trajectory of {(ratio + 1) * state_size * 8 / 1e9:.3g} GB)"
                if state_size and np.isfinite(ratio)
                else ""
            )
            + "; use a larger h or a shorter T"
        )
    if state_size is not None and (ratio + 1) * state_size * 8 > MAX_TRAJECTORY_BYTES:
        raise GeomechInputError(
            f"T = {T:g} with h = {h:g} is {ratio:.3g} steps, a trajectory of {(ratio + 1) * state_size * 8 / 1e9:.3g} "
            f"GB ({state_size} floats per sample), more than geomech.arguments.MAX_TRAJECTORY_BYTES = "
            f"{MAX_TRAJECTORY_BYTES / 1e9:.3g} GB; use a larger h or a shorter T"
        )
    steps = int(np.ceil(ratio - 1e-9))
    t = np.minimum(np.arange(steps + 1) * h, T)
    if steps:
        t[-1] = T
    return t
