"""The arc-and-line reference of Nav2's lattice generator (a straight piece, a circular arc, a
straight piece) and the effort needed to follow it, for the figures' comparison."""

from __future__ import annotations

import math

import numpy as np

from .lattice import wrap

__all__ = ["arc_and_line", "arc_and_line_at", "arc_and_line_pieces", "arc_line_effort"]


def arc_and_line_pieces(start_yaw, end):
    """The pieces ``[(length, curvature)]`` of the arc-and-line path (see :func:`arc_and_line`),
    or None."""
    x, y, yaw = end
    D = wrap(yaw - start_yaw)
    d1 = np.array([math.cos(start_yaw), math.sin(start_yaw)])
    d2 = np.array([math.cos(yaw), math.sin(yaw)])
    p = np.array([x, y], float)
    if np.linalg.norm(p) < 1e-12:
        return None
    if abs(D) < 1e-9:
        if abs(d1[0] * p[1] - d1[1] * p[0]) > 1e-9 or p @ d1 <= 0:
            return None
        return [(float(p @ d1), 0.0)]
    t1, t2 = np.linalg.solve(np.column_stack([d1, d2]), p)
    if t1 < -1e-12 or t2 < -1e-12:
        return None
    tangent = min(t1, t2)
    radius = tangent / math.tan(abs(D) / 2)
    pieces = [(t1 - tangent, 0.0), (radius * abs(D), math.copysign(1.0 / radius, D)), (t2 - tangent, 0.0)]
    return [piece for piece in pieces if piece[0] > 1e-12]


def arc_and_line_at(pieces, start_yaw, s):
    """``(poses (K, 3), curvature (K,))`` of the arc-and-line path at arc lengths ``s`` ``(K,)``."""
    s = np.asarray(s, float)
    out = np.zeros((s.size, 3))
    kappa = np.zeros(s.size)
    x0, y0, th0, s0 = 0.0, 0.0, start_yaw, 0.0
    for number, (length, k) in enumerate(pieces):
        last = number == len(pieces) - 1
        inside = (s >= s0) & ((s <= s0 + length) if last else (s < s0 + length))
        d = s[inside] - s0
        if k == 0.0:
            out[inside] = np.column_stack([x0 + d * math.cos(th0), y0 + d * math.sin(th0), np.full(d.size, th0)])
        else:
            th = th0 + k * d
            out[inside] = np.column_stack(
                [x0 + (np.sin(th) - math.sin(th0)) / k, y0 - (np.cos(th) - math.cos(th0)) / k, th]
            )
        kappa[inside] = k
        if k == 0.0:
            x0, y0 = x0 + length * math.cos(th0), y0 + length * math.sin(th0)
        else:
            th1 = th0 + k * length
            x0, y0 = x0 + (math.sin(th1) - math.sin(th0)) / k, y0 - (math.cos(th1) - math.cos(th0)) / k
            th0 = th1
        s0 += length
    return out, kappa


def arc_and_line(start_yaw, end, res=0.05):
    """The arc-and-line path of Nav2's generator from ``(0, 0, start_yaw)`` to ``end = (x, y,
    yaw)``: a straight piece, a circular arc tangent to both headings, a straight piece.
    Returns ``(poses (K, 3), curvature (K,))`` sampled about ``res / 4`` apart, or None where it
    does not exist (the headings' lines do not meet ahead of the start and behind the end)."""
    pieces = arc_and_line_pieces(start_yaw, end)
    if pieces is None:
        return None
    length = sum(piece[0] for piece in pieces)
    s = np.linspace(0.0, length, max(2, int(math.ceil(4 * length / res))) + 1)
    return arc_and_line_at(pieces, start_yaw, s)


def arc_line_effort(problem, start_yaw, end, T, boundary_speed):
    """``(t (K,), |u| (K,))`` to follow the arc-and-line path to ``end`` in time ``T`` with a
    cubic speed profile that matches the boundary speed, by inverse dynamics ``u = ydot - F(q,
    y)`` (``B = I``) on a fine grid; None unless the configuration is the pose itself
    (``q = (x, y, theta)``, world-frame rates) or there is no such path."""
    pieces = arc_and_line_pieces(start_yaw, end)
    if pieces is None or not (problem.world_frame_velocity and problem.nv == 3):
        return None
    L = sum(piece[0] for piece in pieces)
    t = np.linspace(0.0, T, 801)
    tau = t / T
    v = boundary_speed * T / L
    sigma = v * tau + (3 - 3 * v) * tau**2 + (2 * v - 2) * tau**3  # Hermite: 0 -> 1, end slopes v
    Q, _ = arc_and_line_at(pieces, start_yaw, np.clip(sigma, 0.0, 1.0) * L)
    Qdot = np.gradient(Q, t, axis=0)
    Y = np.array([problem.system.coefficient_map(q) @ qd for q, qd in zip(Q, Qdot)])
    Ydot = np.gradient(Y, t, axis=0)
    U = np.array([yd - problem.system.hamel(q, y) for q, y, yd in zip(Q, Y, Ydot)])
    return t, np.linalg.norm(U, axis=1)
