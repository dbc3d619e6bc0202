"""The lattice's symmetries: rotations by ``pi/2`` (keys and poses), the reflection across the
x-axis (keys, states, and the numerical check that a model is left-right symmetric), and the
orbits of the candidates (one representative solved per orbit)."""

from __future__ import annotations

import math

import numpy as np

from ..integrate import integrate
from .lattice import heading_angles, wrap

__all__ = ["images", "mirror_check", "mirror_maps", "mirror_state", "orbits", "reflect", "rotate", "transform"]


def rotate(key, n, times=1):
    """The key rotated by ``times * pi/2`` about the origin."""
    s, i, j, e = key
    for _ in range(times % 4):
        s, i, j, e = (s + n // 4) % n, -j, i, (e + n // 4) % n
    return s, i, j, e


def reflect(key, n):
    """The key reflected across the x-axis."""
    s, i, j, e = key
    return (-s) % n, i, -j, (-e) % n


def images(key, n, mirror):
    """``[(image, (rotations, mirrored))]``: the images of a key under the lattice symmetries."""
    out = []
    for m in (False, True) if mirror else (False,):
        base = reflect(key, n) if m else key
        for r in range(4):
            out.append((rotate(base, n, r), (r, m)))
    return out


def orbits(keys, n, mirror):
    """``(representatives, origin)``: one solved key per orbit (the least key of the orbit among
    the first-quadrant candidates) and, for every key, ``(representative, (r, m))`` such that the
    key is the representative reflected (if ``m``) then rotated ``r`` times."""
    present = set(keys)
    origin = {}
    for key in keys:
        best = None
        for image, (r, m) in images(key, n, mirror):
            if image in present and (best is None or image < best[0]):
                best = (image, (r, m))
        rep, (r, m) = best
        # key = g(rep) with g the inverse of the map that took key to rep
        for image, g in images(rep, n, mirror):
            if image == key:
                origin[key] = (rep, g)
                break
    reps = sorted({rep for rep, _ in origin.values()})
    return reps, origin


def mirror_maps(problem):
    """``(R_q, R_v)``: the reflection across the x-axis on ``q`` ``(nq, nq)`` and on velocity
    coordinates ``(nv, nv)``, for a configuration that is the base pose alone; None otherwise
    (other joints, e.g. a pair of wheels, would have to be swapped)."""
    if problem.nv != 3:
        return None
    R = np.diag([1.0, -1.0, -1.0])  # (x, y, theta) and their rates; a planar root's (vx, vy, omega)
    return (R, R) if problem.world_frame_velocity else (np.diag([1.0, -1.0, 1.0, -1.0]), R)


def mirror_state(problem, Z, maps):
    """The reflected states ``(M+1, nz)`` of states ``Z``: ``q -> R_q q``, ``y -> S y`` with
    ``S = Pi(R_q q_0) R_v rho(q_0)`` (k, k), costates by the inverse transpose."""
    Rq, Rv = maps
    nq, k, nv = problem.nq, problem.k, problem.nv
    Z = np.atleast_2d(Z)
    q, y, mu, py = Z[:, :nq], Z[:, nq : nq + k], Z[:, nq + k : nq + k + nv], Z[:, nq + k + nv :]
    q0 = q[0]
    S = np.asarray(problem.system.coefficient_map(Rq @ q0)) @ Rv @ np.asarray(problem.system.basis(q0))
    return np.hstack([q @ Rq.T, y @ S.T, mu @ Rv.T, py @ np.linalg.inv(S)]), S


def mirror_check(problem, keys):
    """``(symmetric, note)``: reflect one solved turning maneuver and integrate the reflected
    initial state with the same integrator on the same grid; the model counts as left-right
    symmetric if that flow is the reflected trajectory (to 1e-8) and ends on the reflected goal."""
    if problem.settings["mirror"] is False:
        return False, "mirror = false in the config: every first-quadrant primitive solved"
    maps = mirror_maps(problem)
    if maps is None:
        return False, (
            f"no reflection known for a configuration of {problem.nq} coordinates (other joints than "
            "the base pose): every first-quadrant primitive solved"
        )
    n = problem.settings["num_of_headings"]
    H = heading_angles(n)
    turning = [k for k in keys if k[0] == 0 and (k[1], k[2]) != (0, 0) and abs(wrap(H[k[3]] - H[0])) > 1e-9]
    if not turning:
        return False, "no turning maneuver to check the reflection on: every first-quadrant primitive solved"
    key = turning[0]
    data = problem.solve(key)
    if not data["success"]:
        return False, f"the check maneuver {list(key)} did not solve ({data['message']}): reflection not used"
    Z = np.array(data["z"])
    mirrored, _ = mirror_state(problem, Z, maps)
    flow = integrate(problem.ocp, mirrored[0], data["T"], data["h"], problem.settings["method"])
    nxi = problem.nq + problem.k
    gap = float(np.abs(flow.z[:, :nxi] - mirrored[:, :nxi]).max()) / max(1.0, float(np.abs(Z[:, :nxi]).max()))
    goal = problem.bvp(reflect(key, n)).goal
    miss = float(np.abs(flow.z[-1, :nxi] - goal).max())
    symmetric = gap < 1e-8 and miss < 1e-8
    verdict = (
        "symmetric: reflected images used" if symmetric else "not symmetric: every first-quadrant primitive solved"
    )
    return symmetric, (
        f"reflection checked on maneuver {list(key)}: the reflected flow departs from the reflected "
        f"trajectory by {gap:.1e} and misses the reflected goal by {miss:.1e}; {verdict}"
    )


def transform(poses, r, m):
    """Poses ``(K, 3)`` reflected across the x-axis (if ``m``), then rotated by ``r pi/2``."""
    P = np.array(poses, float)
    if m:
        P[:, 1], P[:, 2] = -P[:, 1], -P[:, 2]
    for _ in range(r):
        P[:, 0], P[:, 1] = -P[:, 1].copy(), P[:, 0].copy()
        P[:, 2] += math.pi / 2
    return P
