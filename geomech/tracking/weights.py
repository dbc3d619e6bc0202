"""The tracking weights: ``Q`` on the tracking error ``e = (chart_qref(q), v - v_ref)`` (``n + nv``
entries: configuration in the chart, Pinocchio's joint velocities) and ``R`` on the inputs, checked,
with defaults by Bryson's rule.

Bryson's rule weighs each quantity by the inverse square of its acceptable size: ``1 / (0.01)^2``
on every configuration coordinate (1 cm, 0.01 rad), ``1 / (0.1)^2`` on every joint velocity
(0.1 m/s, 0.1 rad/s), and ``1 / limit^2`` on each bounded input (its largest magnitude), the
problem's own weight ``W`` on an unbounded one. Continuous joints outside the base (wheels,
rotors) get no weight by default: where a wheel's angle ends up is not part of a maneuver (a base
on a 3 % smaller wheel must turn it 3 % more to follow the same path).
"""

from __future__ import annotations

import numpy as np

from ..errors import GeomechInputError

__all__ = ["tracking_weights", "default_weights", "tracked_velocities", "CONFIGURATION_SCALE", "VELOCITY_SCALE"]

#: the acceptable configuration error of Bryson's rule (m, rad)
CONFIGURATION_SCALE = 0.01
#: the acceptable velocity error of Bryson's rule (m/s, rad/s)
VELOCITY_SCALE = 0.1


def tracked_velocities(system) -> np.ndarray:
    """``(nv,)`` 1 for the velocity entries tracked by default, 0 for continuous joints outside a
    planar base."""
    mask = np.ones(system.nv)
    base = set(system.base_joints) if system.has_planar_base else set()
    for j in system.robot.joints:
        if j.kind == "continuous" and j.name not in base:
            mask[j.idx_v : j.idx_v + j.nv] = 0.0
    return mask


def default_weights(system, ocp=None):
    """``(Q (n+nv, n+nv), R (m, m))`` by Bryson's rule (see the module docstring)."""
    tracked = tracked_velocities(system)
    if system.h:  # the chart of N: its coordinates are the independent velocity entries
        chart_tracked = system.chart.E_I.T @ tracked
    else:
        chart_tracked = tracked
    Q = np.diag(np.concatenate([chart_tracked / CONFIGURATION_SCALE**2, tracked / VELOCITY_SCALE**2]))
    W = np.eye(system.m) if ocp is None else ocp.weights
    lower, upper = system.limits.control_lower, system.limits.control_upper
    R = np.array(W, float)
    for i in range(system.m):
        size = max(abs(lower[i]), abs(upper[i]))
        if np.isfinite(size):
            R[i, :] = 0.0
            R[:, i] = 0.0
            R[i, i] = 1.0 / size**2
    return Q, R


def _matrix(value, size, name, definite):
    """A symmetric ``(size, size)`` matrix from ``(size,)`` or ``(size, size)``, positive definite
    (``definite``) or semidefinite; else a GeomechInputError naming ``name``."""
    kind = "positive definite" if definite else "positive semidefinite"
    try:
        M = np.asarray(value, dtype=float) if not isinstance(value, (str, bytes, bool)) else np.array(np.nan)
    except (TypeError, ValueError):
        M = np.array(np.nan)
    if M.shape == (size,):
        M = np.diag(M)
    if M.shape != (size, size) or not np.all(np.isfinite(M)):
        raise GeomechInputError(
            f"{name} must be {size} weights or a ({size}, {size}) symmetric {kind} matrix, got {value!r}"
        )
    if np.abs(M - M.T).max() > 1e-12 * max(1.0, np.abs(M).max()):
        raise GeomechInputError(f"{name} must be symmetric, got {M.tolist()}")
    M = 0.5 * (M + M.T)
    smallest = float(np.linalg.eigvalsh(M)[0])
    scale = max(1.0, float(np.abs(M).max()))
    if (definite and smallest <= 1e-12 * scale) or (not definite and smallest < -1e-12 * scale):
        raise GeomechInputError(f"{name} must be {kind}; its smallest eigenvalue is {smallest:.3g}")
    if not definite and not np.any(M):
        raise GeomechInputError(f"{name} is zero: nothing would be tracked; weigh some of the error")
    return M


def tracking_weights(system, Q=None, R=None, ocp=None):
    """``(Q, R)`` checked (``Q`` ``(n+nv,)`` or ``(n+nv, n+nv)``, positive semidefinite; ``R``
    ``(m,)`` or ``(m, m)``, positive definite), the defaults of :func:`default_weights` where None."""
    Qd, Rd = default_weights(system, ocp)
    ne = system.n + system.nv
    Q = (
        Qd
        if Q is None
        else _matrix(
            Q,
            ne,
            f"Q (the weight of the tracking error: {system.n} configuration "
            f"coordinates, then {system.nv} joint velocities)",
            definite=False,
        )
    )
    R = Rd if R is None else _matrix(R, system.m, f"R (the weight of the {system.m} inputs)", definite=True)
    return Q, R
