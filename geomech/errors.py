"""geomech's exceptions and warnings.

Bad input raises a subclass of :class:`ValueError`; a numerical solver that fails raises a
subclass of :class:`RuntimeError`. Every message names the offending input and what would fix it.
"""

import functools


class GeomechInputError(ValueError):
    """Bad input: a model, constraint, basis, cost, state or option that cannot be used."""


class UnsupportedJointError(GeomechInputError):
    """The Pinocchio model has a joint type geomech does not translate to casadi (yet)."""


class ModelFileError(GeomechInputError):
    """A model file is missing or cannot be parsed."""


class ModelTooLargeError(GeomechInputError):
    """A model whose symbolic expressions do not fit in memory (see :func:`symbolic_memory`)."""


def out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` is memory exhaustion: a MemoryError, or casadi's C++ ``std::bad_alloc``
    (which reaches Python as a RuntimeError)."""
    return isinstance(exc, MemoryError) or (isinstance(exc, RuntimeError) and "bad_alloc" in str(exc))


class symbolic_memory:
    """Memory exhaustion while casadi expressions are built becomes a :class:`ModelTooLargeError`
    saying ``what`` was being built, the model's size (``nv`` velocities) and what to try. A
    context manager (``with symbolic_memory("...", nv):``, which leaves the stack, hence warnings'
    locations, as it is) or a decorator (the size from an argument that has ``nv``: a Pinocchio
    model, a RobotModel, a system). ``advice``: what else to try at this stage, a clause ending
    in ", " put before "or free memory for this process"."""

    def __init__(self, what: str, nv=None, advice: str = ""):
        self.what, self.nv, self.advice = what, nv, advice

    def __call__(self, function):
        @functools.wraps(function)
        def guarded(*args, **kwargs):
            sized = next((a for a in args + tuple(kwargs.values()) if isinstance(getattr(a, "nv", None), int)), None)
            with symbolic_memory(self.what, None if sized is None else sized.nv, self.advice):
                return function(*args, **kwargs)

        return guarded

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, traceback):
        if exc is None or not out_of_memory(exc):
            return False
        raise self.error() from None

    def error(self, detail: str = "") -> ModelTooLargeError:
        """The :class:`ModelTooLargeError` of this stage; ``detail`` (what ran out, e.g. the
        compiler's message) is put after the stage."""
        size = f" ({self.nv} velocities)" if self.nv is not None else ""
        return ModelTooLargeError(
            f"out of memory while {self.what}{size}{detail}: the model is too large for geomech's symbolic path "
            "(its expressions grow with the number of links and as k^3 / 3 with the k free velocities, for the "
            "factorisation of the metric on D; the Hamiltonian's gradient and the integrators' derivatives grow "
            "faster still). Hold the joints that do not take part in the motion fixed "
            f"(from_urdf(..., lock={{joint: value}})), {self.advice}or free memory for this process"
        )


class ConstraintError(GeomechInputError):
    """Constraints that are dependent, degenerate, or not satisfied by a given state."""


class BasisError(GeomechInputError):
    """A basis of the distribution D that has the wrong shape, leaves ker A, or degenerates."""


class CostError(GeomechInputError):
    """A cost that cannot be used (e.g. not regular: d2C/du2 singular)."""


class SolverError(RuntimeError):
    """A numerical solver (Newton, shooting) failed."""


class NewtonConvergenceError(SolverError):
    """Newton's method for an implicit step did not converge.

    Attributes: ``step`` (index of the step, or None), ``time``, ``residual`` (inf-norm),
    ``iterations``.
    """

    def __init__(self, message, *, step=None, time=None, residual=None, iterations=None):
        super().__init__(message)
        self.step = step
        self.time = time
        self.residual = residual
        self.iterations = iterations


class GeomechWarning(UserWarning):
    """Something geomech changed or dropped on purpose, for example redundant constraint rows."""
