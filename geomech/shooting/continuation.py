r"""The time scaling of costates and the continuation in the horizon.

Time scaling. ``t -> alpha t`` maps an extremal on ``[0, T]`` to one on ``[0, alpha T]`` with
``q`` unchanged, ``y -> y / alpha``, ``mu -> mu / alpha^3``, ``p_y -> p_y / alpha^2``
(:data:`TIME_SCALING`, :func:`time_scaled_costates`): exactly, for a drift quadratic in ``y``,
no potential, the cost ``1/2 |u|^2`` and rest at both ends (and for the discrete flow with step
``alpha h``); otherwise a predictor. Shooting's continuation and the motion primitives' warm
starts (:mod:`geomech.primitives`) both use it.

Continuation. If the direct solve fails, :func:`continuation` solves the same problem on
``alpha T`` (step ``alpha h``, the same number of steps) for ``alpha`` in :data:`HORIZON_LADDER`
and walks ``log alpha`` back to 0 from the first horizon solved, with the time-scaled previous
solution as predictor. It helps where the costates the goal needs are far larger than the
perturbations (a short horizon), or where the flow over the whole horizon is too sensitive (a
long one).
"""

from __future__ import annotations

import numpy as np

from .problem import BoundaryValueProblem
from .residual import Shooting
from .solver import Solve, levenberg_marquardt

__all__ = [
    "HORIZON_LADDER",
    "MIN_LOG_STEP",
    "TIME_SCALING",
    "Horizons",
    "continuation",
    "time_scaled",
    "time_scaled_costates",
]

#: horizons alpha T tried, in this order, by the continuation in T
HORIZON_LADDER = (2.0, 4.0, 8.0, 0.5, 0.25)
#: smallest step in log(T) of the continuation
MIN_LOG_STEP = float(np.log(2.0)) / 16
#: the time scaling t -> alpha t divides each part of a state by alpha to this power
TIME_SCALING = {"q": 0, "y": 1, "mu": 3, "p_y": 2}


def time_scaled_costates(p, nv, alpha) -> np.ndarray:
    """Costates ``(mu, p_y)`` ``(nv + k,)`` of a horizon ``T`` mapped to ``alpha T``:
    ``mu / alpha^3``, ``p_y / alpha^2`` (a new array)."""
    p = np.array(p, float)
    p[:nv] /= alpha ** TIME_SCALING["mu"]
    p[nv:] /= alpha ** TIME_SCALING["p_y"]
    return p


def time_scaled(problem, x, alpha) -> np.ndarray:
    """The unknowns ``x`` of the shooting ``problem`` mapped from horizon ``T`` to ``alpha T``:
    the costates by :func:`time_scaled_costates`, each segment state's ``y`` divided by ``alpha``
    (configurations unchanged)."""
    n, N = problem.ocp.n, problem.N
    x = np.array(x, float)
    x[:N] = time_scaled_costates(x[:N], n, alpha)
    for s in range(problem.S - 1):
        w = x[N + 2 * N * s : N + 2 * N * (s + 1)]  # a view: (d, y, mu, p_y)
        w[n:N] /= alpha ** TIME_SCALING["y"]
        w[N:] = time_scaled_costates(w[N:], n, alpha)
    return x


class Horizons:
    """Shooting problems of the same ``bvp`` on horizons ``T_c = alpha T`` with step
    ``alpha h`` (the same grid in units of the horizon), built on demand."""

    def __init__(self, bvp, integrator, h, segments, newton_tol, newton_max_iter, backend="auto"):
        self.bvp, self.args = bvp, (integrator, h, segments, newton_tol, newton_max_iter, backend)
        self.cache = {}

    def __call__(self, alpha):
        if alpha not in self.cache:
            integrator, h, segments, newton_tol, newton_max_iter, backend = self.args
            bvp = (
                self.bvp
                if alpha == 1.0
                else BoundaryValueProblem(
                    self.bvp.ocp, self.bvp.start, self.bvp.goal, alpha * self.bvp.T, self.bvp.free
                )
            )
            self.cache[alpha] = Shooting(bvp, integrator, alpha * h, segments, newton_tol, newton_max_iter, backend)
        return self.cache[alpha]


def continuation(horizons, x0, tol, loose, max_iter, max_perturbations, budget):
    """Continuation in the horizon: solve the problem on ``alpha T`` for ``alpha`` in
    ``HORIZON_LADDER`` (from the initial guess, time-scaled), and from the first one solved walk
    ``log alpha`` to 0 (step halved on failure, the time-scaled last solution as predictor).
    ``tol``: the residual tolerance of the last solve (on ``T`` itself), ``loose`` that of the
    intermediate horizons (both absolute: :func:`geomech.shooting.tolerances.residual_tolerances`)."""
    total = Solve(x=x0, r=None, converged=False, status="")
    target = horizons(1.0)

    def run(alpha, guess, tolerance):
        sub = levenberg_marquardt(
            horizons(alpha), guess, tolerance, max(1, min(max_iter, budget - total.iterations)), max_perturbations
        )
        total.iterations += sub.iterations
        total.evaluations += sub.evaluations
        total.perturbations += sub.perturbations
        total.steps += 1
        return sub

    solved = None
    for alpha in HORIZON_LADDER:
        if total.iterations >= budget:
            break
        sub = run(alpha, time_scaled(target, x0, alpha), loose)
        if sub.converged:
            solved = (alpha, sub.x)
            break
    if solved is None:
        total.status = (
            f"the continuation in T found no horizon in "
            f"{', '.join(f'{a:g} T' for a in HORIZON_LADDER)} that it could solve"
        )
        return total
    alpha, x = solved
    position = float(np.log(alpha))  # log of the current horizon factor; the target is 0
    stride = -position  # try the whole way back first
    while total.iterations < budget and abs(stride) >= MIN_LOG_STEP:
        following = position + stride
        if following * position <= 0 or abs(following) < 1e-12:  # do not overshoot T
            following = 0.0
        nxt = float(np.exp(following)) if following else 1.0
        sub = run(nxt, time_scaled(target, x, nxt / alpha), tol if following == 0.0 else loose)
        if sub.converged:
            position, alpha, x = following, nxt, sub.x
            if following == 0.0:
                total.x, total.r, total.converged = sub.x, sub.r, True
                total.history.extend(sub.history)
                total.status = f"converged by continuation in T (from {solved[0]:g} T, {total.steps} solves)"
                return total
            stride *= 2
        else:
            stride /= 2
    total.status = f"the continuation in T stalled at T = {alpha * target.bvp.T:.6g} (started from {solved[0]:g} T)"
    return total
