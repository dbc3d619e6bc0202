r"""Levenberg-Marquardt for ``r(x) = 0`` with deterministic perturbations.

Nielsen's damping update on ``1/2 |r|^2`` (each step the least-squares solution of
``[J; sqrt(mu) I] dx = [-r; 0]``, so a singular ``J`` is harmless). Where the gradient ``J^T r``
vanishes with ``r != 0``, or the iteration stalls, the best iterate is moved by a deterministic
perturbation (fixed seed, growing sizes :data:`PERTURBATIONS`) and the iteration goes on from
there; whatever it finds is judged by its residual like any other iterate. This is what a
maneuver with mirror-image optima needs: at rest the linearisation of a nonholonomic system does
not see the sideways direction, so with the zero guess on the symmetry plane between the two
optima ``J`` is singular and ``|r|^2`` is flat to second order there (a degenerate minimum, no
negative curvature to follow); a perturbation of finite size puts the iterate in the basin of one
of the two optima, which one depends only on the seed.

The solver knows nothing of shooting: it takes ``evaluate(x) -> (r, J)``, which raises
:class:`EvaluationFailure` where ``r`` cannot be computed (a rejected trial point).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .tolerances import TOLERANCES

__all__ = [
    "ColumnScaled",
    "EvaluationFailure",
    "PERTURBATIONS",
    "STALL_ITERATIONS",
    "Solve",
    "column_norms",
    "inf_norm",
    "levenberg_marquardt",
]

#: inf-norm (relative to max(1, |x|)) of the successive deterministic perturbations applied
#: where Levenberg-Marquardt stops at a stationary point of |r|^2 that is no root, or stalls
PERTURBATIONS = (0.1, 0.3, 1.0, 3.0)
#: iterations without a 10 % decrease of |r|_2 that count as a stall
STALL_ITERATIONS = 12
#: seed of the perturbation directions
PERTURBATION_SEED = 0


class EvaluationFailure(Exception):
    """An evaluation of ``r`` failed (for shooting: Newton of a step, non-finite values)."""


@dataclass
class Solve:
    """The state and outcome of a solve: the best iterate ``x`` and its residual ``r`` (None if
    even the first evaluation failed), counts, and the accepted iterates' ``|r|`` (``history``)."""

    x: np.ndarray
    r: np.ndarray | None
    converged: bool
    status: str
    iterations: int = 0
    evaluations: int = 0
    perturbations: int = 0
    steps: int = 0
    history: list = field(default_factory=list)
    first_jacobian: np.ndarray | None = field(default=None, repr=False)


def column_norms(J) -> np.ndarray:
    """The 2-norms ``(n,)`` of the columns of ``J``; a column that vanishes (below 1e-12 of the
    largest: an unknown the residual does not see at this point, as the sideways costate at rest)
    gets the largest norm, so that scaling by them is defined."""
    norms = np.linalg.norm(J, axis=0)
    top = float(norms.max()) if norms.size else 0.0
    if top == 0.0 or not np.isfinite(top):
        return np.ones_like(norms)
    return np.where(norms > 1e-12 * top, norms, top)


class ColumnScaled:
    """``evaluate`` in the unknowns ``xs = d x`` (``d`` ``(n,)`` > 0, e.g. :func:`column_norms` at
    the initial guess): ``xs -> (r(xs / d), J(xs / d) / d)``, whose Jacobian has columns of equal
    norm there. Levenberg-Marquardt's damping and perturbations then weigh every unknown alike,
    whatever its units (for shooting: costates ``mu ~ T^-3`` beside ``p_y ~ T^-2``)."""

    def __init__(self, evaluate, d):
        self.evaluate, self.d = evaluate, np.asarray(d, float)

    def __call__(self, xs):
        r, J = self.evaluate(np.asarray(xs, float) / self.d)
        return r, J / self.d


def inf_norm(r) -> float:
    """``max |r_i|``, inf for None or an empty array."""
    return float(np.max(np.abs(r))) if r is not None and r.size else float("inf")


def levenberg_marquardt(evaluate, x, tol, max_iter, max_perturbations):
    """Solve ``evaluate(x)[0] = 0`` by Levenberg-Marquardt.

    ``evaluate(x) -> (r, J)`` or raises EvaluationFailure. Each step solves the damped least-squares
    problem ``min |J dx + r|^2 + mu |dx|^2``; ``mu`` follows Nielsen's update from the gain ratio
    of actual to predicted decrease of ``1/2 |r|^2``. A trial whose flow fails is a rejected step.
    At a stationary point of ``|r|^2`` that is no root (``|J^T r|`` negligible), or when ``|r|``
    stalls (no 10 % decrease in ``STALL_ITERATIONS`` iterations), the best iterate is perturbed
    along a fixed pseudo-random direction of inf-norm ``PERTURBATIONS[j] max(1, |x|)`` and the
    iteration restarts from there (at most ``max_perturbations`` times). Returns a Solve with
    the best iterate (least ``|r|``).
    """
    out = Solve(x=np.array(x, float), r=None, converged=False, status="")
    try:
        r, J = evaluate(out.x)
    except EvaluationFailure as failure:
        out.status = (
            f"the flow from the initial guess fails: {failure}; try a smaller |p0|, a smaller h or more segments"
        )
        out.evaluations = 1
        return out
    out.evaluations = 1
    x = out.x
    out.r, out.first_jacobian = r, J
    rng = np.random.default_rng(PERTURBATION_SEED)
    n = x.size
    mu, nu = None, 2.0
    reference, since = float(r @ r), 0
    while True:
        rn = inf_norm(r)
        if rn <= tol:
            out.x, out.r = x, r
            out.converged, out.status = True, f"converged: |r| = {rn:.2e}"
            return out
        if out.iterations >= max_iter:
            out.status = f"no convergence in {max_iter} iterations (best |r| = {inf_norm(out.r):.2e})"
            return out
        g = J.T @ r
        if mu is None:
            mu = 1e-3 * max(float(np.max(np.sum(J * J, axis=0))), 1e-12)
        stationary = np.linalg.norm(g) <= TOLERANCES.stationary * max(np.linalg.norm(J), 1e-300) * np.linalg.norm(r)
        if stationary or since >= STALL_ITERATIONS:
            # a stationary point of |r|^2 that is no root, or no progress: leave it along a fixed
            # direction, farther each time; the new point is then judged by its residual alone
            why = "a stationary point of |r|^2" if stationary else "a stall"
            if out.perturbations >= min(max_perturbations, len(PERTURBATIONS)):
                out.status = (
                    f"stopped at {why} (best |r| = {inf_norm(out.r):.2e}) after {out.perturbations} perturbations"
                )
                return out
            v = rng.standard_normal(n)
            base = out.x
            trial = base + PERTURBATIONS[out.perturbations] * max(1.0, inf_norm(base)) * v / inf_norm(v)
            out.perturbations += 1
            out.iterations += 1
            out.evaluations += 1
            try:
                r_new, J_new = evaluate(trial)
            except EvaluationFailure:
                continue
            x, r, J = trial, r_new, J_new
            mu, nu = None, 2.0
            reference, since = float(r @ r), 0
            continue
        A = np.vstack([J, np.sqrt(mu) * np.eye(n)])
        b = np.concatenate([-r, np.zeros(n)])
        dx = np.linalg.lstsq(A, b, rcond=None)[0]
        out.iterations += 1
        out.evaluations += 1
        predicted = 0.5 * float(dx @ (mu * dx - g))
        trial = x + dx
        try:
            r_new, J_new = evaluate(trial)
            actual = 0.5 * (float(r @ r) - float(r_new @ r_new))
        except EvaluationFailure:
            actual = -np.inf
        rho = actual / predicted if predicted > 0 else -np.inf
        since += 1
        if rho > 0:
            x, r, J = trial, r_new, J_new
            if float(r @ r) < float(out.r @ out.r):
                out.x, out.r = x, r
            out.history.append(inf_norm(r))
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if float(r @ r) < 0.81 * reference:
                reference, since = float(r @ r), 0
        else:
            if np.linalg.norm(dx) <= TOLERANCES.negligible_step * (np.linalg.norm(x) + 1e-15):
                since = STALL_ITERATIONS  # negligible steps: treat as a stall
            mu *= nu
            nu *= 2.0
