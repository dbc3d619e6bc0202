"""geomech's exceptions and warnings.

Bad input raises a subclass of :class:`ValueError`; a numerical solver that fails raises a
subclass of :class:`RuntimeError`. Every message names the offending input and what would fix it.
"""


class GeomechInputError(ValueError):
    """Bad input: a model, constraint, basis, cost, state or option that cannot be used."""


class UnsupportedJointError(GeomechInputError):
    """The Pinocchio model has a joint type geomech does not translate to casadi (yet)."""


class ModelFileError(GeomechInputError):
    """A model file is missing or cannot be parsed."""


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
