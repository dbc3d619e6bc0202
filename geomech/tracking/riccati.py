"""Time-varying LQR along a reference, from the exact Jacobians of the forced discrete step.

Along the reference sampled on a grid of step ``h`` (:mod:`.reference`), the forced step of the
method linearised in tangent coordinates (:func:`.stage.linearize_along`) is
``d_k+1 = A_k d_k + B_k du_k`` with ``d_k = x_k (-) xref_k`` (the state's chart coordinates at the
reference's, ``(n + k,)``) and ``du_k = u_k - uref_k``. The stage cost is the tracking error's,
``1/2 e^T Q e + 1/2 du^T R du`` with ``e ~ E_k d`` (``E_k`` its derivative at the reference), so
``Qx_k = E_k^T Q E_k``. The Riccati recursion from ``P_K = Qx_K`` at the grid's end::

    S_k = R + B_k^T P_k+1 B_k,    K_k = S_k^-1 B_k^T P_k+1 A_k,
    P_k = Qx_k + A_k^T P_k+1 (A_k - B_k K_k)

gives the feedback ``u = uref_k - K_k (x (-) xref_k)`` and the cost-to-go ``1/2 d^T P_k d`` of the
linearised problem. The grid runs past the reference's end by ``tail`` steps that hold its final
state (so that the gains near the end are those of settling on the goal, not of a horizon that
stops). The law's inputs are saturated at the control bounds, and each step that saturated is
counted (``saturated``).
"""

from __future__ import annotations

import numpy as np

from ..checks import as_vector
from ..errors import GeomechInputError
from .reference import Reference, as_reference
from .stage import _batch, linearize_along, measured_configuration, stage_functions
from .weights import tracking_weights

__all__ = ["LQR", "lqr", "riccati", "grid_step"]


def grid_step(reference: Reference, h=None) -> float:
    """``h`` checked, or the reference's own step when its grid is uniform."""
    if h is None:
        dt = np.diff(reference.t)
        if np.abs(dt - dt.mean()).max() > 1e-9 * dt.mean():
            raise GeomechInputError(
                f"the reference ({reference.source}) is not on a uniform grid (steps from "
                f"{dt.min():.6g} to {dt.max():.6g}); give the controller's step h"
            )
        return float(dt.mean())
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise GeomechInputError(f"h must be a number > 0 (the controller's step, s), got {h!r}") from None
    if not (np.isfinite(h) and h > 0):
        raise GeomechInputError(f"h must be a finite number > 0 (the controller's step, s), got {h!r}")
    return h


def riccati(A, B, Qx, R):
    """``(K (K, m, nx), P (K+1, nx, nx))`` of the recursion in the module docstring for ``A``
    ``(K, nx, nx)``, ``B`` ``(K, nx, m)``, ``Qx`` ``(K+1, nx, nx)``, ``R`` ``(m, m)``."""
    steps, nx, m = B.shape
    P = np.empty((steps + 1, nx, nx))
    K = np.empty((steps, m, nx))
    P[-1] = Qx[-1]
    for k in range(steps - 1, -1, -1):
        BP = B[k].T @ P[k + 1]
        K[k] = np.linalg.solve(R + BP @ B[k], BP @ A[k])
        Pk = Qx[k] + A[k].T @ P[k + 1] @ (A[k] - B[k] @ K[k])
        P[k] = 0.5 * (Pk + Pk.T)
    return K, P


class LQR:
    """The time-varying LQR of :func:`lqr`: ``t`` ``(K+1,)`` the grid (from the reference's start),
    ``X`` ``(K+1, nq+k)``, ``U`` ``(K, m)`` the reference on it, ``A``, ``B``, ``K`` (gains
    ``(K, m, nx)``), ``P`` (cost-to-go ``(K+1, nx, nx)``), ``Q``, ``R``; ``lqr(t, q, v)`` (or
    :meth:`control`) is the feedback law, ``saturated`` the number of its calls that met a bound."""

    def __init__(self, reference, Q, R, h, method, tail, ocp=None):
        system = reference.system
        self.system, self.reference, self.h, self.method = system, reference, h, method
        self.Q, self.R = tracking_weights(system, Q, R, ocp)
        self.reference_steps = max(1, int(round(reference.duration / h)))
        steps = self.reference_steps + tail
        self.t = h * np.arange(steps + 1)
        self.X, self.U = reference.on_grid(h, steps)
        self.functions = functions = stage_functions(system, method)
        self.A, self.B, self.defects = linearize_along(functions, self.X, self.U, h)
        _, E, _, _ = _batch(functions.track, self.X, self.X)
        self.Qx = np.einsum("kei,ef,kfj->kij", E, self.Q, E)
        self.K, self.P = riccati(self.A, self.B, self.Qx, self.R)
        self.lower, self.upper = system.limits.control_lower, system.limits.control_upper
        self.saturated = 0

    def index(self, t) -> int:
        """The grid step of time ``t`` (relative to the reference's start), clamped to the grid."""
        return int(np.clip(np.floor((t - 0.0) / self.h + 1e-9), 0, len(self.K) - 1))

    def control(self, t, q, v) -> np.ndarray:
        """``(m,)`` ``uref_i - K_i (x (-) xref_i)`` at the grid step ``i`` of ``t``, saturated at the
        control bounds; ``x = (q, Pi(q) v)``, ``q`` read on ``N`` with holonomic constraints
        (:func:`.stage.measured_configuration`)."""
        s = self.system
        i = self.index(float(t))
        q = measured_configuration(s, q)
        y = s.coefficient_map(q) @ as_vector(v, s.nv, "v")
        d = np.array(self.functions.local(self.X[i], np.concatenate([q, y]))).ravel()
        u = self.U[i] - self.K[i] @ d
        clipped = np.clip(u, self.lower, self.upper)
        if np.any(clipped != u):
            self.saturated += 1
        return clipped

    __call__ = control


def lqr(reference, Q=None, R=None, *, h=None, method="midpoint", tail=None, ocp=None) -> LQR:
    """The time-varying LQR along ``reference`` (a solution, a Trajectory or a motion primitive's
    solve: :func:`geomech.tracking.reference.as_reference`) from the Jacobians of the forced step of
    ``method`` (see the module docstring).

    ``Q`` weighs the tracking error ``(chart_qref(q), v - v_ref)`` (``n + nv`` entries), ``R`` the
    inputs (defaults: :func:`geomech.tracking.weights.default_weights`); ``h``: the grid's step
    (default the reference's own, if uniform); ``tail``: steps past the reference's end that hold
    its final state (default as many as the reference has); ``ocp``: the problem whose input
    weights ``W`` the default ``R`` uses for unbounded inputs.
    """
    ref = as_reference(reference, None if ocp is None else ocp.system)
    h = grid_step(ref, h)
    steps = max(1, int(round(ref.duration / h)))
    tail = steps if tail is None else tail
    if isinstance(tail, (bool, np.bool_)) or not isinstance(tail, (int, np.integer)) or tail < 0:
        raise GeomechInputError(f"tail must be an integer >= 0 (steps that hold the final state), got {tail!r}")
    return LQR(ref, Q, R, h, method, int(tail), ocp)
