"""A planner's limits on a planar base: speed, yaw rate, turning radius, acceleration.

Motion-primitive libraries and planners bound the base, not the joints: its speed ``|v|``, its yaw
rate ``|omega|``, the curvature of its path (``|omega| R <= forward speed``: driving forward and
curving at most ``1/R``, the turning radius ``R``, as a lattice primitive is driven; the planner
reverses by primitives of its own) and its forward acceleration. The base's velocity in its own frame,
``(forward, lateral, yaw rate)``, comes from ``rho(q) y`` (a planar root's velocity is in the body
frame; x, y, theta joints' world-frame rates are rotated by the heading). The direct method takes
them as constraints (:class:`geomech.transcription.Transcription`, ``base_limits``).
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from .checks import positive_real
from .errors import GeomechInputError
from .solution import ACTIVE_TOLERANCE

__all__ = ["BASE_LIMITS", "check_base_limits", "base_velocity", "base_report"]

#: the planner's limits on a planar base that the transcription takes (``base_limits``)
BASE_LIMITS = ("max_speed", "max_yaw_rate", "turning_radius", "max_acceleration")


def check_base_limits(limits, system) -> dict:
    """``base_limits`` checked: None or a mapping of :data:`BASE_LIMITS` to positive numbers."""
    if not limits:
        return {}
    if not isinstance(limits, Mapping):
        raise GeomechInputError(f"base_limits must be a mapping of {BASE_LIMITS} to numbers, got {limits!r}")
    unknown = sorted(set(limits) - set(BASE_LIMITS))
    if unknown:
        raise GeomechInputError(f"base_limits: unknown {unknown}; the base's limits are {BASE_LIMITS}")
    if not system.has_planar_base:
        raise GeomechInputError(f"base_limits bound a planar base, and '{system.name}' has none")
    return {k: positive_real(v, f"base_limits[{k!r}]") for k, v in limits.items() if v is not None}


def base_velocity(system):
    """The SX ``(forward, lateral, yaw rate)`` of the planar base in its own frame, from
    ``rho(q) y``: a planar root's velocity is already in the body frame; x, y, theta joints'
    world-frame rates are rotated by the heading."""
    v = system.distribution.rho @ system.y
    kind, iv, iq = system._require_base()
    vx, vy, omega = v[iv], v[iv + 1], v[iv + 2]
    if kind == "xy_theta":
        th = system.robot.q[iq + 2]
        vx, vy = ca.cos(th) * vx + ca.sin(th) * vy, -ca.sin(th) * vx + ca.cos(th) * vy
    return vx, vy, omega


def base_report(system, trajectory, h, limits):
    """``(worst violation, active limits)`` of ``base_limits`` along a trajectory's nodes and steps'
    midpoints (the acceleration between nodes): speed in
    m/s, yaw rate in rad/s, the turning radius as ``|omega| R - forward`` in m/s, the acceleration in
    m/s^2; active within ``ACTIVE_TOLERANCE`` relative."""
    from .simulate import _midpoints

    forward, lateral, omega = base_velocity(system)
    fn = ca.Function("base", [system.robot.q, system.y], [ca.vertcat(forward, lateral, omega)])
    q, y = trajectory.q, trajectory.y
    F0 = np.array(fn.map(q.shape[0])(q.T, y.T))[0]
    if q.shape[0] > 1:  # the nodes and the steps' midpoints (see Transcription._base_constraints)
        q, y = np.vstack([q, _midpoints(system, q)]), np.vstack([y, 0.5 * (y[:-1] + y[1:])])
    F, L, W = np.array(fn.map(q.shape[0])(q.T, y.T))
    speed = np.hypot(F, L)
    checks = {
        "max_speed": (speed, "m/s"),
        "max_yaw_rate": (np.abs(W), "rad/s"),
        "max_acceleration": (np.abs(np.diff(F0)) / h, "m/s^2"),
    }
    worst, active = 0.0, []
    for name, bound in limits.items():
        if name == "turning_radius":  # |omega| R <= forward speed
            excess = np.abs(W) * bound - F
            worst = max(worst, float(excess.max(initial=0.0)))
            if np.any((np.abs(W) > 1e-9) & (excess >= -ACTIVE_TOLERANCE * max(1.0, bound) * np.abs(F))):
                active.append(f"base turning radius >= {bound:.6g} m")
            continue
        values, unit = checks[name]
        worst = max(worst, float((values - bound).max(initial=0.0)))
        if values.size and values.max() >= bound * (1 - ACTIVE_TOLERANCE):
            active.append(f"base {name.replace('_', ' ')} {bound:.6g} {unit}")
    return worst, active
