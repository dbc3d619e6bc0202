"""From a solved trajectory to a file entry: the path resampled about a cell apart, its curvature
and arc fields, the sampled controls, and pruning to a near-minimal set."""

from __future__ import annotations

import math

import numpy as np

from .lattice import heading_angles, wrap
from .symmetry import mirror_maps, mirror_state, rotate, transform

__all__ = [
    "LATTICE_SNAP",
    "STRAIGHT_CURVATURE",
    "arc_fields",
    "curvature",
    "primitive_entry",
    "prune",
    "resample",
    "sample_controls",
]

#: where ``|curvature|`` is below this (1/m) times ``1 / grid_resolution`` the path counts as straight
STRAIGHT_CURVATURE = 1e-6
#: a primitive's last pose is written as its lattice pose only where the integrated end pose is
#: within this fraction of a cell of it (in m, and in rad); one that misses by more is a failed
#: primitive with the miss in its message, never overwritten. A solve that meets its tolerance
#: (``tol <= MAX_TOL_CELLS`` cells, :mod:`.config`) ends far inside it
LATTICE_SNAP = 1e-3


def resample(P, res, yaw_end, n_headings):
    """Poses about one cell apart along the path ``P`` ``(M+1, 3)`` (the first after the start,
    the last ``P``'s end with the yaw ``yaw_end``); a turn in place gets its yaw samples at the origin."""
    steps = np.hypot(np.diff(P[:, 0]), np.diff(P[:, 1]))
    s = np.concatenate([[0.0], np.cumsum(steps)])
    L = float(s[-1])
    end = np.array([P[-1, 0], P[-1, 1], yaw_end])
    if L < 0.5 * res:
        count = max(1, int(math.ceil(abs(P[-1, 2] - P[0, 2]) / (2 * math.pi / n_headings) - 1e-9)))
        lam = np.arange(1, count + 1) / count
        out = np.column_stack([np.zeros(count), np.zeros(count), P[0, 2] + lam * (P[-1, 2] - P[0, 2])])
    else:
        count = max(1, int(round(L / res)))
        targets = L * np.arange(1, count + 1) / count
        s_unique, idx = np.unique(s, return_index=True)
        out = np.column_stack([np.interp(targets, s_unique, P[idx, c]) for c in range(3)])
    out[-1] = end
    return out, L


def curvature(P, res):
    """``(kappa (K,), s (K,))``: ``d yaw / d s`` on a uniform resampling of spacing ``res / 4``."""
    steps = np.hypot(np.diff(P[:, 0]), np.diff(P[:, 1]))
    s = np.concatenate([[0.0], np.cumsum(steps)])
    L = float(s[-1])
    if L < 0.5 * res:
        return np.zeros(0), np.zeros(0)
    count = max(2, int(math.ceil(4 * L / res)))
    grid = np.linspace(0.0, L, count + 1)
    s_unique, idx = np.unique(s, return_index=True)
    yaw = np.interp(grid, s_unique, P[idx, 2])
    return np.diff(yaw) / np.diff(grid), 0.5 * (grid[1:] + grid[:-1])


def arc_fields(P, res, turn, lateral):
    """``trajectory_radius``, ``arc_length``, ``straight_length``, ``left_turn`` of a smooth
    path: the minimum radius of curvature along it, the lengths where it curves and where it is
    straight (|curvature| below STRAIGHT_CURVATURE / res), left if the heading turns left (or,
    with no net turn, if it ends on the left; straight: left, as Nav2's generator has it)."""
    kappa, _ = curvature(P, res)
    steps = np.hypot(np.diff(P[:, 0]), np.diff(P[:, 1]))
    L = float(steps.sum())
    left = bool(turn > 1e-12 or (abs(turn) <= 1e-12 and lateral >= -1e-12))
    if kappa.size == 0:
        return 0.0, 0.0, 0.0, left
    curved = np.abs(kappa) > STRAIGHT_CURVATURE / res
    ds = L / kappa.size
    arc = float(curved.sum() * ds)
    radius = 0.0 if not curved.any() else float(1.0 / np.abs(kappa).max())
    return radius, arc, L - arc, left


def sample_controls(t, u, count=21):
    t, u = np.asarray(t), np.asarray(u)
    ts = np.linspace(t[0], t[-1], min(count, t.size))
    return {
        "t": [round(float(v), 12) for v in ts],
        "u": [[float(np.interp(x, t, u[:, j])) for j in range(u.shape[1])] for x in ts],
    }


def primitive_entry(problem, key, data, origin_of_key):
    """``(entry, None)``: the file entry (without ``trajectory_id``) of a first-quadrant key from
    its representative's successful solve ``data`` mapped by ``(r, m)``; or ``(None, reason)``
    if the integrated end pose misses the key's lattice pose by more than :data:`LATTICE_SNAP`
    of a cell. The entry's last pose is the lattice pose (its ``geomech.end_miss`` says how far
    the integrated end was from it)."""
    settings = problem.settings
    n, res = settings["num_of_headings"], settings["grid_resolution"]
    H = heading_angles(n)
    rep, (r, m) = origin_of_key
    Z = np.array(data["z"])
    P = transform(problem.poses(Z[:, : problem.nq]), r, m)
    s, i, j, e = key
    turn = wrap(H[e] - H[s])
    miss = max(float(np.abs(P[-1, :2] - (i * res, j * res)).max()), abs(wrap(P[-1, 2] - H[s] - turn)))
    if not miss <= LATTICE_SNAP * res:
        return None, (
            f"the integrated end pose misses the lattice pose by {miss:.2e} (more than "
            f"{LATTICE_SNAP:g} of a cell): not written over; residual {data['residual']}"
        )
    P[-1, :2] = (i * res, j * res)
    poses, L = resample(P, res, H[e], n)
    poses[:, 2] = np.mod(poses[:, 2], 2 * math.pi)
    poses[np.isclose(poses[:, 2], 2 * math.pi), 2] = 0.0
    u = np.array(data["u"])
    if m:  # the reflected control: u* of the reflected state
        mirrored, _ = mirror_state(problem, Z, mirror_maps(problem))
        u = np.array([problem.ocp.control(z) for z in mirrored])
    lateral = -math.sin(H[s]) * i + math.cos(H[s]) * j
    if L < 0.5 * res:
        radius, arc, straight, length, left = 0.0, 0.0, 0.0, 0.0, turn > 0
    else:
        radius, arc, straight, left = arc_fields(P, res, turn, lateral)
        length = L
    kappa, sk = curvature(P, res)
    pick = np.unique(np.linspace(0, kappa.size - 1, min(kappa.size, 41)).round().astype(int)) if kappa.size else []
    source = "solved" if (r, m) == (0, False) else ("mirrored" if m else "rotated")
    return {
        "start_angle_index": s,
        "end_angle_index": e,
        "left_turn": bool(left),
        "trajectory_radius": radius,
        "trajectory_length": length,
        "arc_length": arc,
        "straight_length": straight,
        "poses": poses.tolist(),
        "geomech": {
            "cost": data["cost"],
            "duration": data["T"],
            "h": data["h"],
            "integrator": settings["method"],
            "steps": len(data["t"]) - 1,
            "max_abs_phi_d": data["max_abs_phi_d"],
            "max_abs_u": float(np.abs(u).max()),
            "controls": sample_controls(data.get("t_u", data["t"]), u),
            "curvature": {"s": [float(sk[i]) for i in pick], "kappa": [float(kappa[i]) for i in pick]},
            "residual": data["residual"],
            "iterations": data["iterations"],
            "start": data["start"],
            "source": source,
            "solved_as": list(rep),
            "end_cells": [i, j],
            "end_miss": miss,
            **_limits_fields(data),
        },
    }, None


def _limits_fields(data) -> dict:
    """A primitive solved under limits: its base's velocity at the solution's nodes (``t``, forward
    and lateral speed, yaw rate: invariant under the lattice's rotations), the worst violation and
    the active bounds, for the planner and for checks."""
    if "base" not in data:
        return {}
    return {
        "base_velocity": {"t": data["t"], **data["base"]},
        "max_bound_violation": data["max_bound_violation"],
        "active_bounds": data["active_bounds"],
    }


def prune(entries, n, factor, by="effort"):
    """Keys kept among first-quadrant ``entries`` (``{key: entry}``).

    In order of length, a primitive ``P`` is dropped if two primitives ``A`` (from P's start)
    and ``B`` (from A's end heading, rotated into any quadrant), both strictly shorter than
    ``P`` and each kept or itself dropped, join to P's end pose at
    ``best_A + best_B <= factor * cost_P + 1e-12``; ``best`` is a kept primitive's cost and a
    dropped one's replacing join's, so the replacement is always a chain of kept primitives
    and its cost is that chain's. Costs are geomech's ``int C dt``. Turns in place are never
    dropped. ``by = "length"`` compares trajectory lengths instead (the planner's cost, as in
    Pivtoraiko and Kelly's near-minimal control sets). Returns ``(kept, dropped)``, dropped as
    ``{key: (A, B)}``."""

    def length(k):
        return entries[k]["trajectory_length"]

    def canonical(key):  # the first-quadrant rotation of a key
        for r in range(4):
            image = rotate(key, n, r)
            if image[0] < n // 4:
                return image
        raise AssertionError(key)

    kept, dropped, best = set(), {}, {}
    for key in sorted(entries, key=lambda k: (length(k), k)):
        s, i, j, e = key
        cost = entries[key]["geomech"]["cost"] if by == "effort" else length(key)
        match = None
        if (i, j) != (0, 0):
            for a in sorted(best):
                if a[0] != s or length(a) >= length(key) - 1e-12:
                    continue
                b = canonical((a[3], i - a[1], j - a[2], e))
                if b in best and length(b) < length(key) - 1e-12 and best[a] + best[b] <= factor * cost + 1e-12:
                    if match is None or best[a] + best[b] < match[0]:
                        match = (best[a] + best[b], a, b)
        if match is None:
            kept.add(key)
            best[key] = cost
        else:
            dropped[key] = match[1:]
            best[key] = match[0]
    return kept, dropped
