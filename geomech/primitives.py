r"""Motion-primitive libraries for state-lattice planners (Nav2's Smac Lattice format).

Every primitive is a solved two-point optimal control problem: from the lattice origin at a
lattice heading to a lattice pose ``(i res, j res, heading e)``, by :func:`geomech.shoot`.
The solves run as tasks on dask.distributed (or in-process); the library is pruned to a
near-minimal set and written as the planner's ``output.json``. The format, the choices and the
rules are in ``docs/primitives.md``; the config file is described in :func:`load_config`.

The flow of :func:`generate`:

1. candidates (:func:`candidates`): for each start heading of the first quadrant, the end poses
   on the lattice within the reach whose chord lies near the bisector of the start and end
   headings (and, at rest, the turns in place by one heading);
2. symmetry: the rotations by ``pi/2`` (always, for a planar base) and, if the model is
   left-right symmetric (checked numerically on one solved maneuver, :func:`_mirror_check`),
   the reflection; one representative per orbit is solved, the others are its rotated or
   mirrored image;
3. the solves: one dask task per representative; a representative's task receives the result
   of its neighbour (same start and end heading, the nearest end position solved before it) and
   starts from its costates (unless ``warm_start = false``), then, if that fails, from
   ``p0 = 0`` with shooting's perturbations and continuation in ``T``;
4. pruning (:func:`prune`), the file (:func:`document`), the figures (:func:`write`).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
import time
import uuid
from pathlib import Path

import numpy as np

from . import compiled, integrators
from .control import OptimalControlProblem
from .errors import GeomechInputError, SolverError

__all__ = ["generate", "load_config", "heading_angles", "candidates", "prune", "document", "write",
           "arc_and_line", "connect", "configure_parser", "cmd_primitives", "FORMAT_VERSION"]

#: the ``version`` field of the output file (Nav2's lattice generator writes 1.0)
FORMAT_VERSION = 1.0
#: seconds to wait for a dask scheduler given by address
CONNECT_TIMEOUT = 10.0
#: fewest integration steps per primitive (a short primitive gets ``h = T / MIN_STEPS``)
MIN_STEPS = 8
#: the config's fields; the required ones
_FIELDS = ("model", "parameters", "constraint", "root", "grid_resolution", "num_of_headings", "reach", "max_turn",
           "method", "h", "tol", "max_iter", "prune_factor", "prune_by", "warm_start", "mirror", "duration",
           "boundary")
_REQUIRED = ("model", "grid_resolution", "num_of_headings", "reach", "duration")
#: where ``|curvature|`` is below this (1/m) times ``1 / grid_resolution`` the path counts as straight
STRAIGHT_CURVATURE = 1e-6


# -- the config ------------------------------------------------------------------------------

def _problem_helpers():
    from . import problem

    return problem


def load_config(config) -> dict:
    """The checked settings of a library, from a dict or a TOML file.

    Fields (``docs/primitives.md`` has the full table)::

        model = "sleigh"                # a name of geomech.problem.MODELS, or PATH.urdf
        [parameters]                    # built-in model parameters (sleigh: m, J, a)
        root = "planar"                 # URDF only: absent | "planar" | "free-flyer"
        [[constraint]]                  # URDF only: knife_edge / rolling tables
        grid_resolution = 0.05          # m, > 0
        num_of_headings = 16            # a multiple of 8
        reach = 0.5                     # m, >= grid_resolution
        max_turn = "pi/4"               # largest heading change of a primitive, (0, pi/2]
        method = "midpoint"; h = 0.05   # integrator and step (at least MIN_STEPS steps)
        tol = 1e-10; max_iter = 100     # shooting
        prune_factor = 1.1              # >= 1 (see prune)
        prune_by = "effort"             # the cost pruning compares: "effort" (int C dt) or "length"
        mirror = "auto"                 # "auto" (checked numerically) or false
        warm_start = true               # first from the neighbour's costates (false: from p0 = 0 only)
        [duration]                      # T = 2.0, or speed = 0.5 (m/s) and yaw_rate = 1.0 (rad/s)
        [boundary]                      # velocity = "rest" | "cruise"; speed (cruise, m/s)

    Returns a plain dict (JSON-serialisable; the key of the worker-side cache). Raises
    GeomechInputError naming the field for any bad input, before any work.
    """
    helpers = _problem_helpers()
    fail, finite, integer = helpers._fail, helpers._finite, helpers._integer
    base = Path.cwd()
    if isinstance(config, (str, Path)):
        path = Path(config)
        data = helpers.read_toml(path, "config", "config file")
        base = path.resolve().parent
    elif isinstance(config, dict):
        data = dict(config)
    else:
        raise GeomechInputError(f"config must be a dict or the path of a TOML file, got {type(config).__name__}")
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        fail(unknown[0], f"unknown field; the fields are {', '.join(_FIELDS)}")
    for name in _REQUIRED:
        if name not in data:
            fail(name, "missing")
    out = {}
    model = data["model"]
    if not isinstance(model, str) or not model:
        fail("model", f"must be a model name ({', '.join(helpers.MODELS)}) or the path of a URDF, got {model!r}")
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        fail("parameters", f"must be a table of model parameters, got {parameters!r}")
    if model in helpers.MODELS:
        allowed = helpers.MODELS[model][1]
        for key in parameters:
            if key not in allowed:
                fail(f"parameters.{key}", f"not a parameter of the {model} model; its parameters: {', '.join(allowed)}")
        for key in ("constraint", "root"):
            if data.get(key) is not None:
                fail(key, f"only for a URDF model; {model!r} has its own")
        out["model"] = model
        out["parameters"] = {k: finite(v, f"parameters.{k}") for k, v in sorted(parameters.items())}
        out["constraint"], out["root"] = None, None
    else:
        path = Path(model)
        if path.suffix.lower() != ".urdf":
            fail("model", f"must be one of {', '.join(repr(m) for m in helpers.MODELS)} or a path to a .urdf "
                          f"file, got {model!r}")
        path = path if path.is_absolute() else base / path
        if not path.is_file():
            fail("model", f"no URDF file {str(path)!r}")
        if parameters:
            fail("parameters", "applies to the built-in models only")
        if not isinstance(data.get("constraint"), list) or not data["constraint"]:
            fail("constraint", "a URDF model needs its [[constraint]] tables (type = 'knife_edge' | 'rolling')")
        root = data.get("root")
        if root not in (None, "planar", "free-flyer"):
            fail("root", f"must be 'planar' or 'free-flyer' (or absent), got {root!r}")
        out["model"], out["parameters"] = str(path), {}
        out["constraint"], out["root"] = data["constraint"], root

    res = out["grid_resolution"] = finite(data["grid_resolution"], "grid_resolution", positive=True)
    n = data["num_of_headings"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 8 or n % 8:
        fail("num_of_headings", f"must be a multiple of 8 (8, 16, 32, ...: the headings are atan2 of grid "
                                f"offsets on a square), got {n!r}")
    out["num_of_headings"] = n
    reach = out["reach"] = finite(data["reach"], "reach", positive=True)
    if reach < res * (1 - 1e-12):
        fail("reach", f"{reach:g} m is below one grid cell ({res:g} m); give a reach of at least "
                      f"grid_resolution, typically 5-10 cells")
    max_turn = out["max_turn"] = finite(data.get("max_turn", "pi/4"), "max_turn", positive=True)
    if max_turn > math.pi / 2 + 1e-12:
        fail("max_turn", f"must be in (0, pi/2], got {max_turn:g}")
    method = data.get("method", "midpoint")
    if not isinstance(method, str) or method not in integrators.available():
        fail("method", f"must be one of {', '.join(integrators.available())}, got {method!r}")
    out["method"] = method
    out["h"] = finite(data.get("h", 0.05), "h", positive=True)
    out["tol"] = finite(data.get("tol", 1e-10), "tol", positive=True)
    out["max_iter"] = integer(data.get("max_iter", 100), "max_iter")
    factor = out["prune_factor"] = finite(data.get("prune_factor", 1.1), "prune_factor")
    if factor < 1:
        fail("prune_factor", f"must be >= 1 (1 keeps every primitive cheaper than any join), got {factor:g}")
    prune_by = data.get("prune_by", "effort")
    if prune_by not in ("effort", "length"):
        fail("prune_by", f"must be \"effort\" (geomech's int C dt) or \"length\" (the planner's), got {prune_by!r}")
    out["prune_by"] = prune_by
    mirror = data.get("mirror", "auto")
    if mirror not in ("auto", False):
        fail("mirror", f"must be \"auto\" (used if the model is checked left-right symmetric) or false, got {mirror!r}")
    out["mirror"] = mirror
    warm = data.get("warm_start", True)
    if not isinstance(warm, bool):
        fail("warm_start", f"must be true or false, got {warm!r}")
    out["warm_start"] = warm

    duration = data["duration"]
    if not isinstance(duration, dict) or not duration:
        fail("duration", "must be a table: T = 2.0 (fixed), or speed = 0.5 (m/s) with optional yaw_rate (rad/s)")
    extra = sorted(set(duration) - {"T", "speed", "yaw_rate"})
    if extra:
        fail(f"duration.{extra[0]}", "unknown field; give T, or speed and yaw_rate")
    if ("T" in duration) == ("speed" in duration):
        fail("duration", "give exactly one of T (a fixed horizon) and speed (T from the path length)")
    if "T" in duration:
        if "yaw_rate" in duration:
            fail("duration.yaw_rate", "only with speed (T = max(length / speed, |turn| / yaw_rate))")
        out["duration"] = {"T": finite(duration["T"], "duration.T", positive=True)}
    else:
        out["duration"] = {"speed": finite(duration["speed"], "duration.speed", positive=True),
                           "yaw_rate": finite(duration.get("yaw_rate", 1.0), "duration.yaw_rate", positive=True)}

    boundary = data.get("boundary", {"velocity": "rest"})
    if not isinstance(boundary, dict):
        fail("boundary", "must be a table: velocity = \"rest\" or velocity = \"cruise\" with speed (m/s)")
    extra = sorted(set(boundary) - {"velocity", "speed"})
    if extra:
        fail(f"boundary.{extra[0]}", "unknown field; give velocity and (for cruise) speed")
    velocity = boundary.get("velocity", "rest")
    if velocity not in ("rest", "cruise"):
        fail("boundary.velocity", f"must be \"rest\" or \"cruise\", got {velocity!r}")
    if velocity == "rest":
        if "speed" in boundary:
            fail("boundary.speed", "only for velocity = \"cruise\"")
        out["boundary"] = {"velocity": "rest"}
    else:
        default = out["duration"].get("speed")
        if "speed" not in boundary and default is None:
            fail("boundary.speed", "required for a cruise boundary with a fixed T")
        out["boundary"] = {"velocity": "cruise",
                           "speed": finite(boundary.get("speed", default), "boundary.speed", positive=True)}
    return out


def _key(settings) -> str:
    return json.dumps(settings, sort_keys=True)


# -- the lattice -----------------------------------------------------------------------------

def heading_angles(n: int) -> list[float]:
    """The ``n`` lattice headings in ``[0, 2 pi)``, increasing: ``atan2(j, i)`` of the grid
    offsets on the boundary of the square of half-side ``n / 8`` (for 16: 0, atan(1/2), pi/4,
    atan(2), pi/2, ...), so a straight primitive along a heading ends on a grid point."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 8 or n % 8:
        raise GeomechInputError(f"num_of_headings must be a multiple of 8, got {n!r}")
    m = n // 8
    points = {(i, s * m) for i in range(-m, m + 1) for s in (-1, 1)}
    points |= {(s * m, i) for i in range(-m, m + 1) for s in (-1, 1)}
    return sorted(math.atan2(j, i) % (2 * math.pi) for i, j in points)


def _direction(n, index):
    """The smallest grid offset ``(i, j)`` along heading ``index`` (gcd 1)."""
    m = n // 8
    points = [(i, s * m) for i in range(-m, m + 1) for s in (-1, 1)] + \
             [(s * m, i) for i in range(-m, m + 1) for s in (-1, 1)]
    angle = heading_angles(n)[index]
    i, j = next(p for p in points if abs((math.atan2(p[1], p[0]) - angle + math.pi) % (2 * math.pi) - math.pi) < 1e-12)
    g = math.gcd(i, j)
    return i // g, j // g


def _wrap(a):
    """``a`` wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def candidates(settings, turn_in_place: bool = False) -> list[tuple]:
    """The candidate primitives of the first quadrant: keys ``(s, i, j, e)`` (start heading
    index ``s < n/4``, end position ``(i, j)`` in cells, end heading index ``e``).

    For a heading change ``D = wrap(theta_e - theta_s)`` with ``|D| <= max_turn``, the end
    positions within the reach (``1 <= |(i, j)| <= reach / res`` cells) whose chord direction
    ``phi`` (relative to the start heading) lies within ``|D| / 4`` of the bisector ``D / 2``
    (a circular arc has ``phi = D / 2`` exactly); for ``D = 0`` the grid points on the ray.
    With ``turn_in_place``, the turns by one heading either way at the origin. The rule is
    symmetric under the reflection, so the set is mapped to itself by the lattice symmetries.
    """
    n, res = settings["num_of_headings"], settings["grid_resolution"]
    H = heading_angles(n)
    R = settings["reach"] / res
    Ri = int(math.floor(R + 1e-9))
    out = []
    for s in range(n // 4):
        for e in range(n):
            D = _wrap(H[e] - H[s])
            if abs(D) > settings["max_turn"] + 1e-9:
                continue
            for i in range(-Ri, Ri + 1):
                for j in range(-Ri, Ri + 1):
                    r = math.hypot(i, j)
                    if r < 1 - 1e-9 or r > R + 1e-9:
                        continue
                    phi = _wrap(math.atan2(j, i) - H[s])
                    if abs(D) < 1e-12:
                        ok = abs(r * math.sin(phi)) < 1e-9 and math.cos(phi) > 0
                    else:
                        ok = abs(phi - D / 2) <= abs(D) / 4 + 1e-9
                    if ok:
                        out.append((s, i, j, e))
        if turn_in_place:
            out += [(s, 0, 0, (s + 1) % n), (s, 0, 0, (s - 1) % n)]
    return out


def _rotate(key, n, times=1):
    """The key rotated by ``times * pi/2`` about the origin."""
    s, i, j, e = key
    for _ in range(times % 4):
        s, i, j, e = (s + n // 4) % n, -j, i, (e + n // 4) % n
    return s, i, j, e


def _reflect(key, n):
    """The key reflected across the x-axis."""
    s, i, j, e = key
    return (-s) % n, i, -j, (-e) % n


def _images(key, n, mirror):
    """``[(image, (rotations, mirrored))]``: the images of a key under the lattice symmetries."""
    out = []
    for m in ((False, True) if mirror else (False,)):
        base = _reflect(key, n) if m else key
        for r in range(4):
            out.append((_rotate(base, n, r), (r, m)))
    return out


def _orbits(keys, n, mirror):
    """``(representatives, origin)``: one solved key per orbit (the least key of the orbit among
    the first-quadrant candidates) and, for every key, ``(representative, (r, m))`` such that the
    key is the representative reflected (if ``m``) then rotated ``r`` times."""
    present = set(keys)
    origin = {}
    for key in keys:
        best = None
        for image, (r, m) in _images(key, n, mirror):
            if image in present and (best is None or image < best[0]):
                best = (image, (r, m))
        rep, (r, m) = best
        # key = g(rep) with g the inverse of the map that took key to rep
        for image, g in _images(rep, n, mirror):
            if image == key:
                origin[key] = (rep, g)
                break
    reps = sorted({rep for rep, _ in origin.values()})
    return reps, origin


# -- the worker side ---------------------------------------------------------------------------

#: process-wide cache: settings key -> _Problem (built once per process, on first use)
_PROBLEMS: dict = {}
#: how many _Problem objects this process has built (tests read it on the workers)
BUILDS = {"count": 0}


def _problem(settings) -> "_Problem":
    key = _key(settings)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = _Problem(settings)
        BUILDS["count"] += 1
    return _PROBLEMS[key]


def _build_system(settings):
    helpers = _problem_helpers()
    name = settings["model"]
    if name in helpers.MODELS:
        builder = helpers.MODELS[name][0]
        try:
            return builder(**settings["parameters"])
        except GeomechInputError as error:
            helpers._fail("parameters", error)
    return helpers.urdf_system(name, settings["constraint"], "constraint", root=settings["root"])


class _Problem:
    """One library's model and optimal control problem in this process, with the pose helpers."""

    def __init__(self, settings):
        self.settings = settings
        self.system = system = _build_system(settings)
        self.ocp = OptimalControlProblem(system)
        self.nq, self.nv, self.k = system.nq, system.nv, system.k
        if not system.has_planar_base:
            raise GeomechInputError(
                f"model: {system.name!r} has no planar base (a pose x, y, yaw of its root in the plane), so "
                "it has no lattice poses; use a wheeled model such as 'sleigh' or a URDF with root = 'planar'")
        # a lattice primitive fixes the base's pose at the goal; other joints (wheel angles, set by
        # the path) end free, with the transversality condition mu(T) = 0
        self.free = "all but the base" if self.nv != 3 else ()
        # the base's velocity rows of rho (the first three: the base joints come first): world-frame
        # rates for x, y, theta joints, body-frame (vx, vy, omega) for a planar root
        self.world_frame_velocity = system.base_velocity_in_world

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
            raise GeomechInputError(f"boundary: the model {self.system.name!r} cannot move straight ahead along "
                                    f"its heading (miss {miss:.2e}); use velocity = \"rest\"")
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
        D = abs(_wrap(H[e] - H[s]))
        chord = res * math.hypot(i, j)
        length = chord * (D / 2) / math.sin(D / 2) if D > 1e-12 else chord
        return max(length / d["speed"], D / d["yaw_rate"])

    def bvp(self, key):
        from .shooting import BoundaryValueProblem

        n, res = self.settings["num_of_headings"], self.settings["grid_resolution"]
        H = heading_angles(n)
        s, i, j, e = key
        start = self.boundary_point(0.0, 0.0, H[s])
        goal = self.boundary_point(i * res, j * res, H[s] + _wrap(H[e] - H[s]))
        return BoundaryValueProblem(self.ocp, start, goal, self.duration(key), free=self.free)

    def step(self, T) -> float:
        return min(self.settings["h"], T / MIN_STEPS)

    def warm_guess(self, parent, T) -> np.ndarray:
        """The neighbour's costates ``(nv + k,)`` mapped from its horizon ``T_p`` to ``T`` by the
        time scaling of a rest-to-rest extremal (:func:`geomech.shooting.continuation.time_scaled_costates`
        with ``alpha = T / T_p``: ``mu (T_p / T)^3``, ``p_y (T_p / T)^2``)."""
        from .shooting.continuation import time_scaled_costates

        return time_scaled_costates(parent["p0"], self.nv, T / parent["T"])

    def solve(self, key, parent=None) -> dict:
        """Shoot the primitive ``key``: from the parent's costates first (if it succeeded),
        then from ``p0 = 0``. Returns plain data (see :func:`_solve`)."""
        from .shooting import shoot

        cfg = self.settings
        try:
            bvp = self.bvp(key)
        except GeomechInputError as error:  # e.g. a basis of D that degenerates at the goal
            return {"key": list(key), "success": False, "message": f"FAILED: the problem cannot be posed: {error}",
                    "start": "zero", "T": self.duration(key), "h": None, "iterations": 0, "residual": None,
                    "p0": None}
        h = self.step(bvp.T)
        # the compiled flow, compiled before the first solve (not shooting's adaptive first use,
        # which would solve some primitives on the Python path while it compiles): every process
        # then solves every primitive the same way, and a library is the same to the bit whatever
        # ran where; without a C compiler, the Python step Jacobians everywhere
        backend = "c" if compiled.compiler() else "python"
        options = dict(method=cfg["method"], h=h, tol=cfg["tol"], max_iter=cfg["max_iter"], backend=backend)
        result, start = None, "zero"
        if parent is not None and parent["success"]:
            warm = shoot(bvp, p0=self.warm_guess(parent, bvp.T), continuation=False, **options)
            if warm.success:
                result, start = warm, "warm"
        if result is None:
            result = shoot(bvp, **options)
        out = {"key": list(key), "success": bool(result.success), "message": result.message,
               "start": start, "T": bvp.T, "h": h, "iterations": int(result.iterations),
               "residual": float(result.residual) if np.isfinite(result.residual) else None,
               "p0": np.asarray(result.p0, float).tolist()}
        if result.trajectory is not None:
            traj = result.trajectory
            out.update(cost=float(result.cost), t=traj.t.tolist(), z=traj.z.tolist(),
                       u=result.u.tolist(), max_abs_phi_d=float(np.abs(traj.phi_d(squeeze=False)).max()))
        return out


def _solve(settings, key, parent=None) -> dict:
    """One primitive, as a dask task (or in-process): the problem object comes from the
    process-wide cache, built on first use in this process."""
    return _problem(settings).solve(tuple(key), parent)


# -- symmetry ---------------------------------------------------------------------------------

def _mirror_maps(problem):
    """``(R_q, R_v)``: the reflection across the x-axis on ``q`` ``(nq, nq)`` and on velocity
    coordinates ``(nv, nv)``, for a configuration that is the base pose alone; None otherwise
    (other joints, e.g. a pair of wheels, would have to be swapped)."""
    if problem.nv != 3:
        return None
    R = np.diag([1.0, -1.0, -1.0])  # (x, y, theta) and their rates; a planar root's (vx, vy, omega)
    return (R, R) if problem.world_frame_velocity else (np.diag([1.0, -1.0, 1.0, -1.0]), R)


def _mirror_state(problem, Z, maps):
    """The reflected states ``(M+1, nz)`` of states ``Z``: ``q -> R_q q``, ``y -> S y`` with
    ``S = Pi(R_q q_0) R_v rho(q_0)`` (k, k), costates by the inverse transpose."""
    Rq, Rv = maps
    nq, k, nv = problem.nq, problem.k, problem.nv
    Z = np.atleast_2d(Z)
    q, y, mu, py = Z[:, :nq], Z[:, nq:nq + k], Z[:, nq + k:nq + k + nv], Z[:, nq + k + nv:]
    q0 = q[0]
    S = np.asarray(problem.system.coefficient_map(Rq @ q0)) @ Rv @ np.asarray(problem.system.basis(q0))
    return np.hstack([q @ Rq.T, y @ S.T, mu @ Rv.T, py @ np.linalg.inv(S)]), S


def _mirror_check(problem, keys):
    """``(symmetric, note)``: reflect one solved turning maneuver and integrate the reflected
    initial state with the same integrator on the same grid; the model counts as left-right
    symmetric if that flow is the reflected trajectory (to 1e-8) and ends on the reflected goal."""
    from .integrate import integrate

    if problem.settings["mirror"] is False:
        return False, "mirror = false in the config: every first-quadrant primitive solved"
    maps = _mirror_maps(problem)
    if maps is None:
        return False, (f"no reflection known for a configuration of {problem.nq} coordinates (other joints than "
                       "the base pose): every first-quadrant primitive solved")
    n = problem.settings["num_of_headings"]
    H = heading_angles(n)
    turning = [k for k in keys if k[0] == 0 and (k[1], k[2]) != (0, 0) and abs(_wrap(H[k[3]] - H[0])) > 1e-9]
    if not turning:
        return False, "no turning maneuver to check the reflection on: every first-quadrant primitive solved"
    key = turning[0]
    data = problem.solve(key)
    if not data["success"]:
        return False, f"the check maneuver {list(key)} did not solve ({data['message']}): reflection not used"
    Z = np.array(data["z"])
    mirrored, _ = _mirror_state(problem, Z, maps)
    flow = integrate(problem.ocp, mirrored[0], data["T"], data["h"], problem.settings["method"])
    nxi = problem.nq + problem.k
    gap = float(np.abs(flow.z[:, :nxi] - mirrored[:, :nxi]).max()) / max(1.0, float(np.abs(Z[:, :nxi]).max()))
    goal = problem.bvp(_reflect(key, n)).goal
    miss = float(np.abs(flow.z[-1, :nxi] - goal).max())
    symmetric = gap < 1e-8 and miss < 1e-8
    verdict = ("symmetric: reflected images used" if symmetric
               else "not symmetric: every first-quadrant primitive solved")
    return symmetric, (f"reflection checked on maneuver {list(key)}: the reflected flow departs from the reflected "
                       f"trajectory by {gap:.1e} and misses the reflected goal by {miss:.1e}; {verdict}")


def _transform(poses, r, m):
    """Poses ``(K, 3)`` reflected across the x-axis (if ``m``), then rotated by ``r pi/2``."""
    P = np.array(poses, float)
    if m:
        P[:, 1], P[:, 2] = -P[:, 1], -P[:, 2]
    for _ in range(r):
        P[:, 0], P[:, 1] = -P[:, 1].copy(), P[:, 0].copy()
        P[:, 2] += math.pi / 2
    return P


# -- running the solves ------------------------------------------------------------------------

class _Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, stream=None):
        self.stream, self.clock = stream or sys.stderr, time.perf_counter()

    def __call__(self, done, total):
        width = 30
        bar = "#" * int(width * done / max(total, 1))
        self.stream.write(f"\rprimitives [{bar:<{width}}] {done}/{total} solves, "
                          f"{time.perf_counter() - self.clock:.1f} s")
        if done == total:
            self.stream.write("\n")
        self.stream.flush()


def _parents(reps):
    """Each representative's neighbour: the nearest end position among the representatives with
    the same start and end headings ordered before it (by distance from the origin), or None."""
    order = sorted(reps, key=lambda k: (k[0], k[3], k[1] ** 2 + k[2] ** 2, k[1], k[2]))
    parent, seen = {}, {}
    for key in order:
        group = seen.setdefault((key[0], key[3]), [])
        if (key[1], key[2]) == (0, 0) or not group:
            parent[key] = None
        else:
            parent[key] = min(group, key=lambda g: ((g[1] - key[1]) ** 2 + (g[2] - key[2]) ** 2, g))
        group.append(key)
    return order, parent


def _run(settings, order, parent, client, progress):
    results = {}
    total = len(order)
    if client is None:
        for done, key in enumerate(order, 1):
            results[key] = _solve(settings, key, results[parent[key]] if parent[key] else None)
            if progress:
                progress(done, total)
        return results
    from distributed import as_completed

    run = uuid.uuid4().hex[:12]
    futures = {}
    for key in order:
        dep = futures[parent[key]] if parent[key] else None
        futures[key] = client.submit(_solve, settings, list(key), dep, pure=False,
                                     key=f"geomech-primitive-{run}-{'_'.join(map(str, key))}")
    back = {f.key: k for k, f in futures.items()}
    done = 0
    for future in as_completed(list(futures.values())):
        results[back[future.key]] = future.result()
        done += 1
        if progress:
            progress(done, total)
    return results


# -- the primitives -----------------------------------------------------------------------------

def _resample(P, res, yaw_end, n_headings):
    """Poses about one cell apart along the path ``P`` ``(M+1, 3)`` (the first after the start,
    the last exactly the lattice pose); a turn in place gets its yaw samples at the origin."""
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


def _curvature(P, res):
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


def _arc_fields(P, res, turn, lateral):
    """``trajectory_radius``, ``arc_length``, ``straight_length``, ``left_turn`` of a smooth
    path: the minimum radius of curvature along it, the lengths where it curves and where it is
    straight (|curvature| below STRAIGHT_CURVATURE / res), left if the heading turns left (or,
    with no net turn, if it ends on the left; straight: left, as Nav2's generator has it)."""
    kappa, _ = _curvature(P, res)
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


def _sample_controls(t, u, count=21):
    t, u = np.asarray(t), np.asarray(u)
    ts = np.linspace(t[0], t[-1], min(count, t.size))
    return {"t": [round(float(v), 12) for v in ts],
            "u": [[float(np.interp(x, t, u[:, j])) for j in range(u.shape[1])] for x in ts]}


def _primitive(problem, key, data, origin_of_key):
    """The file entry (without ``trajectory_id``) of a first-quadrant key from its
    representative's solve ``data`` mapped by ``(r, m)``; None if the solve failed."""
    settings = problem.settings
    n, res = settings["num_of_headings"], settings["grid_resolution"]
    H = heading_angles(n)
    rep, (r, m) = origin_of_key
    Z = np.array(data["z"])
    P = _transform(problem.poses(Z[:, :problem.nq]), r, m)
    s, i, j, e = key
    turn = _wrap(H[e] - H[s])
    P[-1, :2] = (i * res, j * res)
    poses, L = _resample(P, res, H[e], n)
    poses[:, 2] = np.mod(poses[:, 2], 2 * math.pi)
    poses[np.isclose(poses[:, 2], 2 * math.pi), 2] = 0.0
    u = np.array(data["u"])
    if m:  # the reflected control: u* of the reflected state
        mirrored, _ = _mirror_state(problem, Z, _mirror_maps(problem))
        u = np.array([problem.ocp.control(z) for z in mirrored])
    lateral = -math.sin(H[s]) * i + math.cos(H[s]) * j
    if L < 0.5 * res:
        radius, arc, straight, length, left = 0.0, 0.0, 0.0, 0.0, turn > 0
    else:
        radius, arc, straight, left = _arc_fields(P, res, turn, lateral)
        length = L
    kappa, sk = _curvature(P, res)
    pick = np.unique(np.linspace(0, kappa.size - 1, min(kappa.size, 41)).round().astype(int)) if kappa.size else []
    source = "solved" if (r, m) == (0, False) else ("mirrored" if m else "rotated")
    return {
        "start_angle_index": s, "end_angle_index": e, "left_turn": bool(left),
        "trajectory_radius": radius, "trajectory_length": length, "arc_length": arc,
        "straight_length": straight, "poses": poses.tolist(),
        "geomech": {
            "cost": data["cost"], "duration": data["T"], "h": data["h"], "integrator": settings["method"],
            "steps": len(data["t"]) - 1, "max_abs_phi_d": data["max_abs_phi_d"],
            "max_abs_u": float(np.abs(u).max()), "controls": _sample_controls(data["t"], u),
            "curvature": {"s": [float(sk[i]) for i in pick], "kappa": [float(kappa[i]) for i in pick]},
            "residual": data["residual"], "iterations": data["iterations"], "start": data["start"],
            "source": source, "solved_as": list(rep), "end_cells": [i, j],
        },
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
            image = _rotate(key, n, r)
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


def generate(config, client=None, *, progress=None) -> dict:
    """Build a primitive library: the contents of Nav2's ``output.json`` (a dict).

    Parameters
    ----------
    config : dict or path of a TOML file (see :func:`load_config`).
    client : a ``distributed.Client`` (each solve a task) or None (in-process, the same tasks in
        the same order: the same numbers).
    progress : optional callable ``(solves_done, solves_total)``.

    Raises GeomechInputError for bad input (before any solve) and SolverError if a start
    heading is left without any primitive (every solve from it failed).
    """
    settings = load_config(config)
    problem = _problem(settings)
    n = settings["num_of_headings"]
    in_place = settings["boundary"]["velocity"] == "rest" and problem.can_turn_in_place()
    keys = candidates(settings, turn_in_place=in_place)
    symmetric, note = _mirror_check(problem, keys)
    reps, origin = _orbits(keys, n, symmetric)
    order, parent = _parents(reps)
    if not settings["warm_start"]:
        parent = dict.fromkeys(order)
    results = _run(settings, order, parent, client, progress)

    entries, failed = {}, []
    for key in keys:
        rep = origin[key][0]
        data = results[rep]
        if data["success"]:
            entries[key] = _primitive(problem, key, data, origin[key])
        elif rep == key:
            failed.append({"key": list(key), "message": data["message"], "residual": data["residual"]})
    failed_images = sorted(list(k) for k in keys if not results[origin[k][0]]["success"] and origin[k][0] != k)
    kept, dropped = prune(entries, n, settings["prune_factor"], settings["prune_by"])
    return document(settings, problem, entries, kept, dropped, failed, failed_images,
                    {"candidates": len(keys), "solves": len(order), "mirror": note,
                     "warm_starts": sum(1 for d in results.values() if d["start"] == "warm")})


def document(settings, problem, entries, kept, dropped, failed, failed_images, info) -> dict:
    """The output file's dict: the kept first-quadrant primitives and their rotations into the
    other quadrants, ordered by start heading (the planner groups them so), ids in that order."""
    from . import __version__

    n = settings["num_of_headings"]
    H = heading_angles(n)
    rows = []
    for key in kept:
        for r in range(4):
            entry = json.loads(json.dumps(entries[key]))
            if r:
                P = _transform(np.array(entry["poses"]), r, False)
                P[:, 2] = np.mod(P[:, 2], 2 * math.pi)
                P[np.isclose(P[:, 2], 2 * math.pi), 2] = 0.0
                s, i, j, e = _rotate(key, n, r)
                P[-1] = (i * settings["grid_resolution"], j * settings["grid_resolution"], H[e])
                entry["poses"] = P.tolist()
                entry["start_angle_index"], entry["end_angle_index"] = s, e
                entry["geomech"]["end_cells"] = [i, j]
                if entry["geomech"]["source"] == "solved":
                    entry["geomech"]["source"] = "rotated"
            rows.append(((entry["start_angle_index"], entry["end_angle_index"], tuple(entry["geomech"]["end_cells"])),
                         entry))
    rows.sort(key=lambda row: row[0])
    missing = sorted(set(range(n)) - {row[0][0] for row in rows})
    if missing:
        raise SolverError(f"start headings {missing} have no primitive: every solve from them failed "
                          f"({len(failed)} failed solves); try a longer duration, a smaller h or a larger reach")
    primitives = []
    for tid, (_, entry) in enumerate(rows):
        primitives.append({"trajectory_id": tid, **entry})
    radii = [p["trajectory_radius"] for p in primitives if p["trajectory_radius"] > 0]
    in_place = any(p["trajectory_length"] == 0.0 for p in primitives)
    return {
        "version": FORMAT_VERSION,
        "date_generated": datetime.date.today().isoformat(),
        "lattice_metadata": {
            "motion_model": "diff" if in_place else "ackermann",
            "turning_radius": min(radii) if radii else 0.0,
            "grid_resolution": settings["grid_resolution"],
            "stopping_threshold": int(math.floor(settings["reach"] / settings["grid_resolution"] + 1e-9)),
            "num_of_headings": n,
            "heading_angles": H,
            "number_of_trajectories": len(primitives),
        },
        "primitives": primitives,
        "geomech": {
            "version": __version__,
            "model": {"name": problem.system.name, "source": settings["model"], "parameters": settings["parameters"],
                      "nq": problem.nq, "nv": problem.nv, "k": problem.k},
            "settings": settings,
            "symmetry": info["mirror"],
            "candidates": info["candidates"], "solves": info["solves"], "warm_starts": info["warm_starts"],
            "first_quadrant_kept": len(kept),
            "pruned": [{"key": list(k), "joined": [list(a), list(b)]} for k, (a, b) in sorted(dropped.items())],
            "failed": sorted(failed, key=lambda f: f["key"]),
            "failed_images": failed_images,
        },
    }


# -- writing: the file and the figures ---------------------------------------------------------

def _arc_and_line_pieces(start_yaw, end):
    """The pieces ``[(length, curvature)]`` of the arc-and-line path (see :func:`arc_and_line`),
    or None."""
    x, y, yaw = end
    D = _wrap(yaw - start_yaw)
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


def _arc_and_line_at(pieces, start_yaw, s):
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
            out[inside] = np.column_stack([x0 + (np.sin(th) - math.sin(th0)) / k,
                                           y0 - (np.cos(th) - math.cos(th0)) / k, th])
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
    pieces = _arc_and_line_pieces(start_yaw, end)
    if pieces is None:
        return None
    length = sum(piece[0] for piece in pieces)
    s = np.linspace(0.0, length, max(2, int(math.ceil(4 * length / res))) + 1)
    return _arc_and_line_at(pieces, start_yaw, s)


def _arc_line_effort(problem, start_yaw, end, T, boundary_speed):
    """``(t (K,), |u| (K,))`` to follow the arc-and-line path to ``end`` in time ``T`` with a
    cubic speed profile that matches the boundary speed, by inverse dynamics ``u = ydot - F(q,
    y)`` (``B = I``) on a fine grid; None unless the configuration is the pose itself
    (``q = (x, y, theta)``, world-frame rates) or there is no such path."""
    pieces = _arc_and_line_pieces(start_yaw, end)
    if pieces is None or not (problem.world_frame_velocity and problem.nv == 3):
        return None
    L = sum(piece[0] for piece in pieces)
    t = np.linspace(0.0, T, 801)
    tau = t / T
    v = boundary_speed * T / L
    sigma = v * tau + (3 - 3 * v) * tau ** 2 + (2 * v - 2) * tau ** 3  # Hermite: 0 -> 1, end slopes v
    Q, _ = _arc_and_line_at(pieces, start_yaw, np.clip(sigma, 0.0, 1.0) * L)
    Qdot = np.gradient(Q, t, axis=0)
    Y = np.array([problem.system.coefficient_map(q) @ qd for q, qd in zip(Q, Qdot)])
    Ydot = np.gradient(Y, t, axis=0)
    U = np.array([yd - problem.system.hamel(q, y) for q, y, yd in zip(Q, Y, Ydot)])
    return t, np.linalg.norm(U, axis=1)


def _figures(doc, problem, out):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .io import write_with

    meta = doc["lattice_metadata"]
    n, res = meta["num_of_headings"], meta["grid_resolution"]
    H = meta["heading_angles"]
    written = []
    fig = Figure(figsize=(8, 8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = [f"C{c % 10}" for c in range(n)]
    for p in doc["primitives"]:
        P = np.array([[0.0, 0.0, H[p["start_angle_index"]]]] + p["poses"])
        ax.plot(P[:, 0], P[:, 1], "-", lw=0.9, color=colours[p["start_angle_index"]])
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{doc['geomech']['model']['name']}: {meta['number_of_trajectories']} primitives, "
                 f"{n} headings, {res:g} m grid (colour: start heading)")
    write_with(out / "all_trajectories.png", lambda f: fig.savefig(f, format="png", dpi=100))
    written.append(out / "all_trajectories.png")

    start = 1 if n >= 16 else 0
    chosen = [p for p in doc["primitives"] if p["start_angle_index"] == start and p["trajectory_length"] > 0]
    fig = Figure(figsize=(15, 5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_path, ax_k, ax_u = fig.subplots(1, 3)
    speed = doc["geomech"]["settings"]["boundary"].get("speed", 0.0)
    for c, p in enumerate(chosen):
        colour = f"C{c % 10}"
        P = np.array([[0.0, 0.0, H[start]]] + p["poses"])
        P[:, 2] = np.unwrap(P[:, 2])
        ax_path.plot(P[:, 0], P[:, 1], "-", color=colour, lw=1.5)
        g = p["geomech"]
        if g["curvature"]["s"]:
            ax_k.plot(np.array(g["curvature"]["s"]) / p["trajectory_length"], g["curvature"]["kappa"], "-",
                      color=colour, lw=1.5)
        tc, uc = np.array(g["controls"]["t"]), np.linalg.norm(np.array(g["controls"]["u"]), axis=1)
        ax_u.semilogy(tc / g["duration"], np.maximum(uc, 1e-6), "-", color=colour, lw=1.5)
        end = (p["poses"][-1][0], p["poses"][-1][1], H[start] + _wrap(H[p["end_angle_index"]] - H[start]))
        ref = arc_and_line(H[start], end, res)
        if ref is None:
            continue
        Pr, kr = ref
        ax_path.plot(Pr[:, 0], Pr[:, 1], "--", color=colour, lw=1.0)
        sr = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(Pr[:, 0]), np.diff(Pr[:, 1])))])
        ax_k.plot(sr / sr[-1], kr, "--", color=colour, lw=1.0)
        effort = _arc_line_effort(problem, H[start], end, g["duration"], speed)
        if effort is not None:
            ax_u.semilogy(effort[0] / g["duration"], np.maximum(effort[1], 1e-6), "--", color=colour, lw=1.0)
    ax_path.set_aspect("equal")
    ax_path.set_title(f"from heading {start} ({H[start]:.3f} rad): geomech (solid), arc+line (dashed)")
    ax_path.set_xlabel("x (m)")
    ax_path.set_ylabel("y (m)")
    ax_k.set_xlabel("s / length")
    ax_k.set_ylabel("curvature d yaw / ds (1/m)")
    ax_k.set_title("curvature: smooth against piecewise constant")
    ax_u.set_xlabel("t / T")
    ax_u.set_ylabel("|u| (effort)")
    ax_u.set_title("effort |u|: spikes at the curvature jumps")
    for a in (ax_path, ax_k, ax_u):
        a.grid(True, alpha=0.3)
    name = f"heading_{start}_geomech_vs_arc_and_line.png"
    write_with(out / name, lambda f: fig.savefig(f, format="png", dpi=100))
    written.append(out / name)
    return written


def write(doc, out_dir, figures=True) -> list[Path]:
    """Write ``output.json`` (whole: temporary file, then rename) and, with ``figures``,
    ``all_trajectories.png`` and ``heading_S_geomech_vs_arc_and_line.png`` into ``out_dir``."""
    from .io import write_json

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise GeomechInputError(f"--out: cannot create {str(out)!r}: {error.strerror or error}") from None
    try:
        json.dumps(doc, allow_nan=False)  # the planner's JSON parser takes finite numbers only
    except ValueError:
        raise SolverError("the library holds a non-finite number (a diverged solve?); it is not written") from None
    paths = [write_json(out / "output.json", doc)]
    if figures:
        paths += _figures(doc, _problem(doc["geomech"]["settings"]), out)
    return paths


# -- the command line ----------------------------------------------------------------------------

def configure_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``geomech primitives CONFIG.toml --out DIR [--scheduler ADDRESS]
    [--workers N] [--no-figures]`` to ``parser`` (a sub-parser) and set ``func``."""
    parser.add_argument("config", help="library config (TOML), e.g. examples/primitives_sleigh.toml")
    parser.add_argument("--out", default="geomech-primitives", help="output folder (default ./geomech-primitives)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="a running dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the local cluster (default 2; not with --scheduler)")
    parser.add_argument("--no-figures", action="store_true", help="write output.json only")
    parser.set_defaults(func=cmd_primitives)
    return parser


def connect(scheduler=None, workers=2):
    """``(client, cluster)``: a Client of the scheduler at ``scheduler`` (cluster None), or of an
    embedded LocalCluster of ``workers`` processes on 127.0.0.1 without a dashboard. An
    unreachable address is a GeomechInputError."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise GeomechInputError("the primitive solves run on dask.distributed, which is not installed: "
                                "pip install 'dask[distributed]'") from None
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler:
            raise GeomechInputError(f"--scheduler: expected an address like tcp://HOST:8786, got {scheduler!r}")
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT), None
        except (OSError, TimeoutError, ValueError) as error:
            raise GeomechInputError(f"--scheduler: cannot reach a dask scheduler at {scheduler} ({error}); start one "
                                    "(dask scheduler) or drop --scheduler for a local cluster") from None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise GeomechInputError(f"--workers: must be an integer >= 1, got {workers!r}")
    # no dashboard; the scheduler's small HTTP server (health checks) on a free local port
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    return Client(cluster), cluster


def cmd_primitives(args) -> int:
    """``geomech primitives``: exit code 0 on success, 1 if a start heading got no primitive.
    Bad input raises GeomechInputError (the CLI prints it, exit code 2)."""
    settings = load_config(args.config)
    _problem(settings)  # the model: a planar base, parameters, constraints, checked before any solve
    if args.scheduler is not None and args.workers is not None:
        raise GeomechInputError("--workers applies to the local cluster only, not with --scheduler")
    client, cluster = connect(args.scheduler, 2 if args.workers is None else args.workers)
    clock = time.perf_counter()
    try:
        doc = generate(settings, client, progress=_Progress())
    except SolverError as error:
        print(f"geomech: solver failed: {error}", file=sys.stderr)
        return 1
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    seconds = time.perf_counter() - clock
    paths = write(doc, args.out, figures=not args.no_figures)
    g = doc["geomech"]
    print(f"{doc['lattice_metadata']['number_of_trajectories']} primitives ({g['first_quadrant_kept']} in the first "
          f"quadrant, {len(g['pruned'])} pruned) from {g['solves']} solves ({g['warm_starts']} warm-started, "
          f"{len(g['failed'])} failed) in {seconds:.1f} s")
    print(g["symmetry"])
    for path in paths:
        print(f"wrote {path}")
    return 0
