"""Input coercion shared by every entry point: one owner for "a vector of real numbers" and for
turning a casadi error into one plain line."""

from __future__ import annotations

import re
from collections.abc import Mapping

import numpy as np

from .errors import GeomechInputError

__all__ = ["as_vector", "casadi_message", "finite_real", "real_number", "positive_integer", "positive_real"]


def as_vector(x, size, name: str) -> np.ndarray:
    """``x`` as a finite float ``(size,)`` array (``size=None``: any length), else a
    :class:`GeomechInputError` naming ``name``. Refused: strings, None, mappings, booleans
    (also inside a list), complex numbers, anything that is not a vector of real numbers."""
    if x is None or isinstance(x, (str, bytes, Mapping, set)):
        raise GeomechInputError(f"{name} must be a vector of real numbers, got {x!r}")
    if isinstance(x, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in _flat(x)):
        raise GeomechInputError(f"{name} must be a vector of real numbers, got booleans: {x!r}")
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError):
        raise GeomechInputError(f"{name} must be a vector of real numbers, got {x!r}") from None
    if arr.dtype.kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "strings"}.get(
            arr.dtype.kind, arr.dtype.name
        )
        raise GeomechInputError(f"{name} must be a vector of real numbers, got {what}: {_short(x)}")
    arr = arr.astype(float)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.ravel()
    if arr.ndim != 1 or (size is not None and arr.shape != (size,)):
        want = f"({size},)" if size is not None else "a vector"
        raise GeomechInputError(f"{name} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeomechInputError(f"{name} has non-finite entries: {arr.tolist()}")
    return arr


def _flat(x):
    for v in x:
        if isinstance(v, (list, tuple)):
            yield from _flat(v)
        else:
            yield v


def _short(x) -> str:
    text = " ".join(repr(x).split())
    return text if len(text) <= 120 else text[:117] + "..."


_CASADI_NOISE = (
    re.compile(r"(?:\.\.\.)?/?[\w./-]*casadi[\w./-]*\.(?:cpp|hpp|h):\d+:\s*"),  # source locations
    re.compile(r"Error in Function::\w+ for '[^']*' \[\w+\] at\s*"),
    re.compile(r"Error calling \w+::init for '[^']*':\s*"),
    re.compile(r'Assertion "[^"]*" failed:\s*'),
    re.compile(r"\w+::init: "),
)


def casadi_message(error) -> str:
    """One line saying why a casadi call failed, without casadi's source locations and
    stack text: e.g. ``in casadi Function 'f': Input 0 (i0) has mismatching shape. Got 2-by-1.``."""
    text = str(error)
    called = re.search(r"Function::call for '([^']*)'", text)
    if "Possible prototypes are" in text:
        given = re.search(r"You have: '([^']*)'", text)
        return (
            "a value casadi cannot use here"
            + (f" (arguments {given.group(1)})" if given else "")
            + f" ({type(error).__name__})"
        )
    for pattern in _CASADI_NOISE:
        text = pattern.sub("", text)
    for cut in ("Allowed dimensions", "Set option"):
        text = text.split(cut)[0]
    text = " ".join(text.split()) or type(error).__name__
    return (f"in casadi Function '{called.group(1)}': " if called else "") + text[:300]


def real_number(value, name: str) -> float:
    """``value`` as a float if it is one real number (Python or numpy, not a bool, a string or
    a complex number), else a GeomechInputError naming ``name``. Not checked: finiteness, sign."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise GeomechInputError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    try:
        return float(value)
    except OverflowError:  # an int beyond the float range
        return float("inf") if value > 0 else -float("inf")


def finite_real(value, name: str, what: str = "") -> float:
    """``value`` as a float if it is one real number and finite (any sign), else a
    GeomechInputError naming ``name`` (``what``: words after the name)."""
    x = real_number(value, name)
    if not np.isfinite(x):
        raise GeomechInputError(f"{name} must be a finite number{what}, got {name} = {value!r}")
    return x


def positive_integer(value, name: str, low: int = 1) -> int:
    """``value`` as an int if it is an integer (Python or numpy, not a bool) ``>= low``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < low:
        raise GeomechInputError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def positive_real(value, name: str, error=GeomechInputError, what: str = "") -> float:
    """``value`` as a float if it is one real number, finite and ``> 0``, else ``error`` (a
    GeomechInputError subclass) naming ``name`` (``what``: words after the name)."""
    try:
        x = real_number(value, name)
    except GeomechInputError:
        x = float("nan")
    if not np.isfinite(x) or x <= 0:
        raise error(f"{name} must be a finite number > 0{what}, got {name} = {value!r}")
    return x
