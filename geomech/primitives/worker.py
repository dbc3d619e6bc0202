"""The per-process side of a library: its model and optimal control problem, built once per
process (a dask worker, or this one) and cached by the config; the boundary points of the
lattice poses; the solve of one primitive, as plain data."""

from __future__ import annotations

import math

import numpy as np

from .. import compiled
from .. import problem as problem_files
from ..control import OptimalControlProblem
from ..errors import GeomechInputError
from ..shooting import BoundaryValueProblem, shoot
from ..shooting.continuation import time_scaled_costates
from ..transcription import solve_direct
from .config import BASE_FIELDS, MIN_STEPS, has_limits, settings_key
from .lattice import heading_angles, wrap

__all__ = ["BUILDS", "WorkerProblem", "solve_task", "worker_problem"]

#: process-wide cache: settings key -> WorkerProblem (built once per process, on first use)
PROBLEMS: dict = {}
#: how many WorkerProblem objects this process has built (tests read it on the workers)
BUILDS = {"count": 0}


def worker_problem(settings) -> "WorkerProblem":
    key = settings_key(settings)
    if key not in PROBLEMS:
        PROBLEMS[key] = WorkerProblem(settings)
        BUILDS["count"] += 1
    return PROBLEMS[key]


def build_system(settings):
    helpers = problem_files
    name = settings["model"]
    if name in helpers.MODELS:
        builder = helpers.MODELS[name][0]
        try:
            return builder(**settings["parameters"])
        except GeomechInputError as error:
            helpers._fail("parameters", error)
    from ..actuators import actuators_from_spec
    from ..limits import limits_from_spec

    actuators = settings.get("actuator")
    limits = settings.get("limits")
    return helpers.urdf_system(
        name,
        settings["constraint"],
        "constraint",
        root=settings["root"],
        actuators=actuators_from_spec(actuators, "actuator") if actuators else None,
        limits=limits_from_spec(limits, "limits") if limits is not None else "default",
    )


class WorkerProblem:
    """One library's model and optimal control problem in this process, with the pose helpers."""

    def __init__(self, settings):
        self.settings = settings
        self.system = system = build_system(settings)
        self.ocp = OptimalControlProblem(system)
        #: solved under limits by the direct method (else by shooting)
        self.limited = has_limits(settings, system)
        self.base_limits = {name: settings[name] for name in BASE_FIELDS if settings.get(name) is not None}
        self.nq, self.nv, self.k = system.nq, system.nv, system.k
        if not system.has_planar_base:
            raise GeomechInputError(
                f"model: {system.name!r} has no planar base (a pose x, y, yaw of its root in the plane), so "
                "it has no lattice poses; use a wheeled model such as 'sleigh' or a URDF with root = 'planar'"
            )
        # a lattice primitive fixes the base's pose at the goal; other joints (wheel angles, set by
        # the path) end free, with the transversality condition mu(T) = 0
        self.free = "all but the base" if self.nv != 3 else ()
        # the base's velocity rows of rho (the first three: the base joints come first): world-frame
        # rates for x, y, theta joints, body-frame (vx, vy, omega) for a planar root
        self.world_frame_velocity = system.base_velocity_in_world
        if not self.can_turn():
            raise GeomechInputError(
                f"model: {system.name!r} cannot turn: the yaw rate of its base vanishes for every velocity in D "
                "(e.g. four wheels that roll without slipping on two fixed axles), so no primitive changes heading "
                "and the lattice's headings would not connect; model the wheels' slip (type = \"skid_steer\") or "
                "its steering"
            )

    # poses and points of D
    def configuration(self, x, y, yaw) -> np.ndarray:
        return np.asarray(self.system.configuration_at_pose(x, y, yaw), float)

    def poses(self, Q) -> np.ndarray:
        """``(M+1, 3)`` poses ``(x, y, yaw)`` (yaw unwrapped) of configurations ``(M+1, nq)``."""
        P = np.array([self.system.pose(q) for q in np.atleast_2d(Q)], float)
        P[:, 2] = np.unwrap(P[:, 2])
        return P

    def base_velocity_y(self, q, forward, yaw_rate) -> tuple[np.ndarray, float]:
        """``(y, miss)``: the adapted velocity whose base moves at ``forward`` (m/s) along the
        heading and turns at ``yaw_rate``, by least squares on the base rows of ``rho(q)``, and
        the residual of that fit (0 if the motion lies in ``D``)."""
        rho = np.asarray(self.system.basis(q), float)[:3]
        if self.world_frame_velocity:
            yaw = float(q[2])
            target = np.array([forward * math.cos(yaw), forward * math.sin(yaw), yaw_rate])
        else:
            target = np.array([forward, 0.0, yaw_rate])
        y = np.linalg.lstsq(rho, target, rcond=None)[0]
        return y, float(np.abs(rho @ y - target).max())

    def can_turn(self) -> bool:
        """Whether some velocity in ``D`` turns the base: the yaw row of ``rho(q)`` is not zero."""
        q = self.configuration(0.0, 0.0, 0.3)
        return bool(np.abs(np.asarray(self.system.basis(q), float)[2]).max() > 1e-9)

    def can_turn_in_place(self) -> bool:
        q = self.configuration(0.0, 0.0, 0.3)
        return self.base_velocity_y(q, 0.0, 1.0)[1] < 1e-9

    def boundary_point(self, x, y, yaw) -> np.ndarray:
        """``(nq + k,)`` point ``(q, y)`` of D at the pose with the boundary velocity."""
        q = self.configuration(x, y, yaw)
        b = self.settings["boundary"]
        if b["velocity"] == "rest":
            return np.concatenate([q, np.zeros(self.k)])
        v, miss = self.base_velocity_y(q, b["speed"], 0.0)
        if miss > 1e-9 * max(1.0, b["speed"]):
            raise GeomechInputError(
                f"boundary: the model {self.system.name!r} cannot move straight ahead along "
                f'its heading (miss {miss:.2e}); use velocity = "rest"'
            )
        return np.concatenate([q, v])

    # the maneuver of a key
    def duration(self, key) -> float:
        """Horizon of a primitive: ``T``, or ``max(L / speed, |D| / yaw_rate)`` with
        ``L = d (|D|/2) / sin(|D|/2)`` the length of the circular arc of chord ``d`` and turn ``D``."""
        d = self.settings["duration"]
        if "T" in d:
            return d["T"]
        n, res = self.settings["num_of_headings"], self.settings["grid_resolution"]
        H = heading_angles(n)
        s, i, j, e = key
        D = abs(wrap(H[e] - H[s]))
        chord = res * math.hypot(i, j)
        length = chord * (D / 2) / math.sin(D / 2) if D > 1e-12 else chord
        return max(length / d["speed"], D / d["yaw_rate"])

    def bvp(self, key):
        n, res = self.settings["num_of_headings"], self.settings["grid_resolution"]
        H = heading_angles(n)
        s, i, j, e = key
        start = self.boundary_point(0.0, 0.0, H[s])
        goal = self.boundary_point(i * res, j * res, H[s] + wrap(H[e] - H[s]))
        return BoundaryValueProblem(self.ocp, start, goal, self.duration(key), free=self.free)

    def step(self, T) -> float:
        return min(self.settings["h"], T / MIN_STEPS)

    def warm_guess(self, parent, T) -> np.ndarray:
        """The neighbour's costates ``(nv + k,)`` mapped from its horizon ``T_p`` to ``T`` by the
        time scaling of a rest-to-rest extremal (:func:`geomech.shooting.continuation.time_scaled_costates`
        with ``alpha = T / T_p``: ``mu (T_p / T)^3``, ``p_y (T_p / T)^2``)."""
        return time_scaled_costates(parent["p0"], self.nv, T / parent["T"])

    def solve(self, key, parent=None) -> dict:
        """Shoot the primitive ``key``: from the parent's costates first (if it succeeded),
        then from ``p0 = 0``. Returns plain data (see :func:`_solve`)."""
        cfg = self.settings
        try:
            bvp = self.bvp(key)
        except GeomechInputError as error:  # e.g. a basis of D that degenerates at the goal
            return {
                "key": list(key),
                "success": False,
                "message": f"FAILED: the problem cannot be posed: {error}",
                "start": "zero",
                "T": self.duration(key),
                "h": None,
                "iterations": 0,
                "residual": None,
                "p0": None,
            }
        h = self.step(bvp.T)
        if self.limited:
            return self._solve_limited(key, bvp, h)
        # the compiled flow, compiled before the first solve (not shooting's "auto" first use,
        # which would solve some primitives on the Python path while it compiles): every process
        # then solves every primitive the same way, and a library is the same to the bit whatever
        # ran where; without a C compiler, the Python step Jacobians everywhere
        backend = "compiled" if compiled.compiler() else "python"
        options = dict(method=cfg["method"], h=h, tol=cfg["tol"], max_iter=cfg["max_iter"], backend=backend)
        result, start = None, "zero"
        if parent is not None and parent["success"]:
            warm = shoot(bvp, p0=self.warm_guess(parent, bvp.T), continuation=False, **options)
            if warm.success:
                result, start = warm, "warm"
        if result is None:
            result = shoot(bvp, **options)
        out = {
            "key": list(key),
            "success": bool(result.success),
            "message": result.message,
            "start": start,
            "T": bvp.T,
            "h": h,
            "iterations": int(result.iterations),
            "residual": float(result.residual) if np.isfinite(result.residual) else None,
            "p0": np.asarray(result.p0, float).tolist(),
        }
        if result.trajectory is not None:
            traj = result.trajectory
            out.update(
                cost=float(result.cost),
                t=traj.t.tolist(),
                z=traj.z.tolist(),
                u=result.u.tolist(),
                max_abs_phi_d=float(np.abs(traj.phi_d(squeeze=False)).max()),
            )
        return out

    def _solve_limited(self, key, bvp, h) -> dict:
        """The primitive under the limits: the direct method (the base's limits as constraints at
        every node; a turn in place keeps its yaw rate bound but not the turning radius, which it
        is exempt from as the planner's in-place turns are)."""
        limits = dict(self.base_limits)
        if key[1] == 0 and key[2] == 0:
            limits.pop("turning_radius", None)
        result = solve_direct(bvp, h, base_limits=limits or None, backend="python")
        out = {
            "key": list(key),
            "success": bool(result.success),
            "message": result.message,
            "start": "direct",
            "T": bvp.T,
            "h": result.h,
            "iterations": int(result.iterations),
            "residual": float(result.residual) if np.isfinite(result.residual) else None,
            "p0": None,
            "max_bound_violation": result.max_bound_violation,
            "active_bounds": result.active_bounds,
        }
        traj = result.trajectory
        forward, lateral, omega = self.base_velocities(traj)
        out.update(
            cost=float(result.cost),
            t=traj.t.tolist(),
            z=traj.z.tolist(),
            u=result.u.tolist(),
            t_u=result.t_u.tolist(),
            max_abs_phi_d=float(np.abs(traj.phi_d(squeeze=False)).max()),
            base={"forward": forward.tolist(), "lateral": lateral.tolist(), "yaw_rate": omega.tolist()},
        )
        return out

    def base_velocities(self, trajectory):
        """``(forward, lateral, yaw rate)`` of the base at the nodes (its own frame)."""
        import casadi as ca

        from ..base_limits import base_velocity

        system = self.system
        fn = ca.Function("base", [system.robot.q, system.y], [ca.vertcat(*base_velocity(system))])
        return tuple(np.array(fn.map(trajectory.q.shape[0])(trajectory.q.T, trajectory.y.T)))


def solve_task(settings, key, parent=None) -> dict:
    """One primitive, as a dask task (or in-process): the problem object comes from the
    process-wide cache, built on first use in this process."""
    return worker_problem(settings).solve(tuple(key), parent)
