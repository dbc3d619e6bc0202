"""The config of a motion-primitive library: :func:`load_config` checks every field before any work."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .. import problem as problem_files
from ..errors import GeomechInputError
from ..shooting.tolerances import TOLERANCES, check_tolerance
from .lattice import check_headings, check_size

__all__ = ["MIN_STEPS", "BASE_FIELDS", "MOTION_MODELS", "has_limits", "load_config", "settings_key"]

#: fewest integration steps per primitive (a short primitive gets ``h = T / MIN_STEPS``)
MIN_STEPS = 8
#: the config's fields; the required ones
_FIELDS = (
    "model",
    "parameters",
    "constraint",
    "root",
    "grid_resolution",
    "num_of_headings",
    "reach",
    "max_turn",
    "method",
    "h",
    "tol",
    "max_iter",
    "prune_factor",
    "prune_by",
    "warm_start",
    "mirror",
    "duration",
    "boundary",
    "turning_radius",
    "max_speed",
    "max_yaw_rate",
    "max_acceleration",
    "motion_model",
    "actuator",
    "limits",
)
#: the planner's limits on the base (geomech.base_limits): with any of them, or with the system's own
#: limits (a URDF's actuators), every primitive is solved by the direct method under them
BASE_FIELDS = ("turning_radius", "max_speed", "max_yaw_rate", "max_acceleration")
MOTION_MODELS = ("auto", "diff", "ackermann")
_REQUIRED = ("model", "grid_resolution", "num_of_headings", "reach", "duration")
#: the largest shooting tolerance of a library, in cells (``tol <= MAX_TOL_CELLS grid_resolution``)
MAX_TOL_CELLS = 1e-4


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
        tol = 1e-10; max_iter = 100     # shooting (tol <= 1e-4 grid_resolution)
        prune_factor = 1.1              # >= 1 (see prune)
        prune_by = "effort"             # the cost pruning compares: "effort" (int C dt) or "length"
        mirror = "auto"                 # "auto" (checked numerically) or false
        warm_start = true               # first from the neighbour's costates (false: from p0 = 0 only)
        [duration]                      # T = 2.0, or speed = 0.5 (m/s) and yaw_rate = 1.0 (rad/s)
        [boundary]                      # velocity = "rest" | "cruise"; speed (cruise, m/s)
        turning_radius = 0.5            # optional limits of the base along every primitive (m, m/s,
        max_speed = 0.5                 #   rad/s, m/s^2): the primitives are then solved by the
        max_yaw_rate = 1.0              #   direct method under them (and under the URDF's limits
        max_acceleration = 1.0          #   of its [[actuator]] tables, URDF only; limits = ...)
        motion_model = "auto"           # "diff": also turns in place; "ackermann": none; "auto": where it can

    Returns a plain dict (JSON-serialisable; the key of the worker-side cache). Raises
    GeomechInputError naming the field for any bad input, before any work.
    """
    helpers = problem_files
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
            fail(
                "model",
                f"must be one of {', '.join(repr(m) for m in helpers.MODELS)} or a path to a .urdf file, got {model!r}",
            )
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
    out["actuator"], out["limits"] = _actuation(data, model in helpers.MODELS)

    res = out["grid_resolution"] = finite(data["grid_resolution"], "grid_resolution", positive=True)
    try:
        out["num_of_headings"] = check_headings(data["num_of_headings"])
    except GeomechInputError as error:
        fail("num_of_headings", str(error).removeprefix("num_of_headings "))
    reach = out["reach"] = finite(data["reach"], "reach", positive=True)
    if reach < res * (1 - 1e-12):
        fail(
            "reach",
            f"{reach:g} m is below one grid cell ({res:g} m); give a reach of at least "
            f"grid_resolution, typically 5-10 cells",
        )
    max_turn = out["max_turn"] = finite(data.get("max_turn", "pi/4"), "max_turn", positive=True)
    if max_turn > math.pi / 2 + 1e-12:
        fail("max_turn", f"must be in (0, pi/2], got {max_turn:g}")
    out["method"] = helpers._method(data.get("method", "midpoint"))
    out["h"] = finite(data.get("h", 0.05), "h", positive=True)
    out["tol"] = _tolerance(data.get("tol", TOLERANCES.primitives), res)
    out["max_iter"] = integer(data.get("max_iter", 100), "max_iter")
    factor = out["prune_factor"] = finite(data.get("prune_factor", 1.1), "prune_factor")
    if factor < 1:
        fail("prune_factor", f"must be >= 1 (1 keeps every primitive cheaper than any join), got {factor:g}")
    prune_by = data.get("prune_by", "effort")
    if prune_by not in ("effort", "length"):
        fail("prune_by", f'must be "effort" (geomech\'s int C dt) or "length" (the planner\'s), got {prune_by!r}')
    out["prune_by"] = prune_by
    mirror = data.get("mirror", "auto")
    if mirror not in ("auto", False):
        fail("mirror", f'must be "auto" (used if the model is checked left-right symmetric) or false, got {mirror!r}')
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
        out["duration"] = {
            "speed": finite(duration["speed"], "duration.speed", positive=True),
            "yaw_rate": finite(duration.get("yaw_rate", 1.0), "duration.yaw_rate", positive=True),
        }

    boundary = data.get("boundary", {"velocity": "rest"})
    if not isinstance(boundary, dict):
        fail("boundary", 'must be a table: velocity = "rest" or velocity = "cruise" with speed (m/s)')
    extra = sorted(set(boundary) - {"velocity", "speed"})
    if extra:
        fail(f"boundary.{extra[0]}", "unknown field; give velocity and (for cruise) speed")
    velocity = boundary.get("velocity", "rest")
    if velocity not in ("rest", "cruise"):
        fail("boundary.velocity", f'must be "rest" or "cruise", got {velocity!r}')
    if velocity == "rest":
        if "speed" in boundary:
            fail("boundary.speed", 'only for velocity = "cruise"')
        out["boundary"] = {"velocity": "rest"}
    else:
        default = out["duration"].get("speed")
        if "speed" not in boundary and default is None:
            fail("boundary.speed", "required for a cruise boundary with a fixed T")
        out["boundary"] = {
            "velocity": "cruise",
            "speed": finite(boundary.get("speed", default), "boundary.speed", positive=True),
        }
    for name in BASE_FIELDS:
        out[name] = finite(data[name], name, positive=True) if data.get(name) is not None else None
    model_name = data.get("motion_model", "auto")
    if model_name not in MOTION_MODELS:
        fail("motion_model", f"must be one of {', '.join(repr(m) for m in MOTION_MODELS)}, got {model_name!r}")
    out["motion_model"] = model_name
    if model_name == "diff" and out["boundary"]["velocity"] != "rest":
        fail("motion_model", '"diff" turns in place, which starts and ends at rest: give boundary velocity = "rest"')
    check_size(out)
    return out


def _actuation(data, builtin):
    """The ``[[actuator]]`` tables and ``limits`` of a URDF config, checked as plain data (the
    model checks them against its joints and frames when it is built)."""
    from ..actuators import actuators_from_spec
    from ..limits import limits_from_spec

    if builtin:  # (a checked config holds them as None: it is read again on the workers)
        for key in ("actuator", "limits"):
            if data.get(key) is not None:
                problem_files._fail(key, "only for a URDF model (it names the URDF's joints and frames)")
        return None, None
    if data.get("actuator") is not None:
        actuators_from_spec(data["actuator"], "actuator")
    if data.get("limits") is not None:
        limits_from_spec(data["limits"], "limits")
    return data.get("actuator"), data.get("limits")


def has_limits(settings, system) -> bool:
    """Whether a library's primitives are solved under limits (the base's or the system's)."""
    return any(settings.get(name) is not None for name in BASE_FIELDS) or bool(system.limits)


def _tolerance(value, res):
    """The shooting tolerance of the primitives: a tolerance shoot accepts
    (:func:`geomech.shooting.tolerances.check_tolerance`) and at most :data:`MAX_TOL_CELLS`
    cells, so that every primitive meets its lattice pose far inside :data:`.post.LATTICE_SNAP`."""
    tol = problem_files._finite(value, "tol", positive=True)
    try:
        check_tolerance(tol)
    except GeomechInputError as error:
        problem_files._fail("tol", str(error).removeprefix("tol = "))
    if tol > MAX_TOL_CELLS * res:
        problem_files._fail(
            "tol",
            f"{tol:g} is too loose for a {res:g} m lattice: a primitive must end on its lattice "
            f"pose to a small fraction of a cell; give tol <= {MAX_TOL_CELLS * res:g} "
            f"({MAX_TOL_CELLS:g} cell)",
        )
    return tol


def settings_key(settings) -> str:
    return json.dumps(settings, sort_keys=True)
