"""Problem files: a two-point maneuver in TOML, solved by shooting, with its outputs.

A problem file (see ``examples/park.toml``)::

    model = "sleigh"            # or "rolling-disk"
    T = 4.0                     # horizon, > 0
    method = "midpoint"         # optional: any name of geomech.integrators.available()
    h = 0.05                    # optional (default 0.05): step
    segments = 1                # optional (default 1): shooting segments
    tol = 1e-11                 # optional: residual tolerance of shooting (in [2.2e-15, 1e-3])
    max_iter = 100              # optional: Levenberg-Marquardt iterations

    [parameters]                # optional model parameters
    m = 1.0                     # sleigh: m, J, a;  rolling-disk: m, r
    J = 1.0

    [start]                     # a point of D: q and y (adapted coordinates) ...
    q = [0.0, 0.0, 0.0]
    y = [0.0, 0.0]

    [goal]                      # ... or q and qdot (refused unless A(q) qdot = 0)
    q = [0.0, 1.0, 0.0]
    qdot = [0.0, 0.0, 0.0]

Instead of ``model`` and ``[parameters]``, a URDF file (paths relative to the problem file)::

    urdf = "cart.urdf"          # the robot
    root = "planar"             # optional: "planar" (x, y, heading) or "free-flyer"
    package_dirs = ["meshes"]   # optional: where package:// paths are found
    [lock]                      # optional: joints held fixed, {joint = value}
    caster = 0.0
    [[constraint]]              # one table per constraint (geomech.constraints.constraints_from_spec)
    type = "rolling"
    frame = "left_wheel"

Optional shooting fields: ``free = "all but the base"`` (or a list of joint names: joints whose
final configuration is free, e.g. a mobile base's wheels; their costates vanish at ``T``) and
``p0 = "direct"`` (initial costates from a coarse direct solve) or a list of ``N`` numbers.

Physical inputs and limits (URDF models; :mod:`geomech.actuators`, :mod:`geomech.limits`)::

    [[actuator]]                # one table per input
    type = "frame_force"        # a force at a frame's origin along an axis of the frame
    frame = "rear_axle"
    axis = "x"
    limit = 300                 # optional: |u| <= 300 N (or [lower, upper])
    [[actuator]]
    type = "joint_torque"       # a torque on a joint; without limit the URDF's effort
    joint = "steer"
    limits = "urdf"             # optional: "urdf" (default), "none", or a table of changes:
    # [limits]                  #   steer = [-0.5, 0.5]; steer_torque = 20; left_wheel = {velocity = 10}
    weights = [1.0, 1.0]        # optional: the W of the default cost 1/2 u^T W u
    solver = "auto"             # optional: "auto", "direct" or "shooting" (geomech.solve)

With ``solver`` (or actuators) the problem is solved by :func:`geomech.solve`; without, by shooting.

A configuration ``q`` has either Pinocchio's ``nq`` entries or ``nv`` coordinates, converted by
``system.configuration``: the angle of a continuous joint, ``(x, y, heading)`` of a planar
root, a rotation vector for a spherical joint. ``qdot`` has ``nv`` entries.

Numbers may be written as strings with ``pi`` (``"pi"``, ``"-pi/2"``, ``"0.5*pi"``). Every
malformed, missing or inconsistent field raises :class:`~geomech.errors.GeomechInputError` with a
one-line message that starts with the field's name.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as the tomli package
    import tomli as tomllib

import numpy as np

from . import integrators, models
from .checks import finite_real, positive_integer, positive_real
from .control import OptimalControlProblem
from .errors import ConstraintError, GeomechInputError, ModelFileError, UnsupportedJointError
from .integrate import time_grid
from .io import OutputFolder, state_names, tangent_names, write_csv, write_with
from .shooting import BoundaryValueProblem, ShootingResult, shoot
from .shooting.tolerances import check_tolerance

__all__ = ["load_problem", "read_toml", "configuration", "urdf_system", "solve_problem", "summary", "MODELS", "ROOTS"]

#: model name -> (builder, allowed parameters)
MODELS = {
    "sleigh": (models.chaplygin_sleigh, ("m", "J", "a")),
    "rolling-disk": (models.rolling_disk, ("m", "r")),
    "diff-drive": (models.diff_drive, ("base_mass", "wheel_mass", "radius", "track")),
}
#: root joints a URDF model may be given (``root`` in a problem file, ``--root`` of simulate)
ROOTS = ("planar", "free-flyer")
_URDF_FIELDS = ("root", "package_dirs", "lock", "constraint", "actuator", "limits")
_TOP_LEVEL = (
    ("model", "parameters", "urdf")
    + _URDF_FIELDS
    + ("start", "goal", "T", "method", "h", "segments", "tol", "max_iter", "free", "p0", "weights", "solver")
)
_PI_NUMBER = re.compile(r"^\s*([+-]?)\s*(\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)?\s*\*?\s*pi\s*(?:/\s*(\d+(?:\.\d*)?))?\s*$")


def _fail(field, message):
    raise GeomechInputError(f"{field}: {' '.join(str(message).split())}")


def _number(value, field):
    """A float from a TOML number or a string like ``"pi/2"``."""
    if isinstance(value, bool):
        _fail(field, f"must be a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        match = _PI_NUMBER.match(value)
        if match:
            sign, factor, divisor = match.groups()
            if divisor is not None and float(divisor) == 0:
                _fail(field, f"divides by zero: {value!r}")
            x = (float(factor) if factor else 1.0) * math.pi / (float(divisor) if divisor else 1.0)
            return -x if sign == "-" else x
    _fail(field, f'must be a number (or a multiple of pi such as "pi/2"), got {value!r}')


def _finite(value, field, positive=False):
    """A finite number (``> 0`` if ``positive``) from a TOML value (:func:`_number`), checked by
    :mod:`geomech.checks`; the message starts with the field's name, as every problem-file error."""
    x = _number(value, field)
    try:
        return positive_real(x, field) if positive else finite_real(x, field)
    except GeomechInputError:
        _fail(field, f"must be a finite number{' > 0' if positive else ''}, got {value!r}")


def _integer(value, field, low=1):
    """An integer ``>= low``, checked by :func:`geomech.checks.positive_integer`."""
    try:
        return positive_integer(value, field, low)
    except GeomechInputError:
        _fail(field, f"must be an integer >= {low}, got {value!r}")


def _method(value, field="method"):
    """The name of a registered integrator: :mod:`geomech.integrators` owns the names and the message."""
    if not isinstance(value, str):
        _fail(field, f"must be the name of an integration method ({', '.join(integrators.available())}), got {value!r}")
    try:
        return integrators.get(value).name
    except GeomechInputError as error:
        _fail(field, error)


def _vector(value, size, field, names):
    if not isinstance(value, list):
        _fail(field, f"must be a list of {size} numbers ({', '.join(names)}), got {value!r}")
    if len(value) != size:
        _fail(field, f"must have {size} entries ({', '.join(names)}), got {len(value)}")
    return [_finite(v, f"{field}[{i}]") for i, v in enumerate(value)]


def configuration(system, values, field) -> np.ndarray:
    """Pinocchio's ``q`` ``(nq,)`` from a list of numbers: ``nq`` of them are ``q`` itself,
    ``nv`` are coordinates (angles for rotations: ``system.configuration``)."""
    nq, nv = system.nq, system.nv
    if len(values) not in (nq, nv):
        sizes = f"nq = {nq} (Pinocchio's q) or nv = {nv} (coordinates)" if nq != nv else f"{nq}"
        _fail(field, f"must have {sizes} entries ({', '.join(system.coordinate_names)}), got {len(values)}")
    try:
        return np.asarray(system.configuration(values), float)
    except GeomechInputError as error:  # e.g. a quaternion that is not normalised
        _fail(field, error)


def constraints(entries, field):
    """:func:`geomech.constraints.constraints_from_spec` of ``entries``; whatever it raises is a
    GeomechInputError starting with ``field``."""
    from .constraints import constraints_from_spec

    try:
        return constraints_from_spec(entries, field)
    except GeomechInputError as error:
        message = str(error)
        raise GeomechInputError(message if message.startswith(field) else f"{field}: {message}") from None
    except (TypeError, ValueError, KeyError, AttributeError) as error:
        _fail(field, f"cannot read the constraint tables: {error}")


def urdf_system(
    urdf, entries, field="constraint", *, root=None, package_dirs=None, lock=None, actuators=None, limits="default"
):
    """A :class:`~geomech.system.NonholonomicSystem` from a URDF file and ``[[constraint]]``
    tables ``entries`` (and, optionally, actuators and limits as :class:`NonholonomicSystem`
    takes them). Errors are GeomechInputError: about the tables they start with ``field``, about
    the model with ``urdf``."""
    from .system import NonholonomicSystem

    found = constraints(entries, field)
    try:
        return NonholonomicSystem.from_urdf(
            Path(urdf),
            found,
            root_joint=root,
            package_dirs=[str(d) for d in package_dirs] if package_dirs else None,
            lock=dict(lock) if lock else None,
            actuators=actuators,
            limits=limits,
        )
    except (ModelFileError, UnsupportedJointError) as error:  # the URDF itself
        _fail("urdf", error)
    except GeomechInputError as error:
        message = str(error)
        for prefix, name in (("root_joint", "root"), ("package_dirs", "package_dirs"), ("lock", "lock")):
            if message.startswith(prefix):  # the option's own message: under the problem file's name
                raise GeomechInputError(name + message[len(prefix) :]) from None
        for prefix, name in (
            ("limits", "limits"),
            ("JointTorque", "actuator"),
            ("FrameForce", "actuator"),
            ("actuators", "actuator"),
        ):
            if message.startswith(prefix):  # an actuator or a limit that does not fit the model
                _fail(name, message)
        _fail(f"{field} (on {Path(urdf).name})", error)  # the constraints do not fit the model (a frame, a rank)
    except (TypeError, ValueError, KeyError, AttributeError) as error:  # a value the tables let through
        _fail(field, f"cannot build the constraints on {Path(urdf).name}: {type(error).__name__}: {error}")


def _point(table, ocp, field):
    """The mapping ``{"q": ..., "y" or "qdot": ...}`` of a start or goal table, checked."""
    system = ocp.system
    if not isinstance(table, dict):
        _fail(field, f"must be a table with q and y (or q and qdot), got {table!r}")
    unknown = sorted(set(table) - {"q", "y", "qdot"})
    if unknown:
        _fail(f"{field}.{unknown[0]}", "unknown field; a point of D has q and y (or q and qdot)")
    if "q" not in table:
        _fail(f"{field}.q", "missing (the configuration)")
    if ("y" in table) == ("qdot" in table):
        _fail(field, "give the velocity exactly once: y (adapted coordinates) or qdot")
    if not isinstance(table["q"], list):
        _fail(f"{field}.q", f"must be a list of numbers ({', '.join(system.coordinate_names)}), got {table['q']!r}")
    point = {
        "q": configuration(system, [_finite(v, f"{field}.q[{i}]") for i, v in enumerate(table["q"])], f"{field}.q")
    }
    if "y" in table:
        point["y"] = _vector(table["y"], system.k, f"{field}.y", system.velocity_names)
    else:
        point["qdot"] = _vector(table["qdot"], system.nv, f"{field}.qdot", tangent_names(system))
    return point


def read_toml(path, field, what) -> dict:
    """The TOML file ``path`` as a dict; a missing, unreadable, non-UTF-8 or malformed file raises
    GeomechInputError ``"FIELD: ..."`` naming the file (``what``: e.g. "problem file")."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        return tomllib.loads(text)
    except FileNotFoundError:
        _fail(field, f"no {what} {str(path)!r}")
    except OSError as error:
        _fail(field, f"cannot read the {what} {str(path)!r}: {error.strerror or error}")
    except UnicodeDecodeError as error:
        _fail(field, f"the {what} {str(path)!r} is not UTF-8 text (byte {error.start}); TOML files are UTF-8")
    except tomllib.TOMLDecodeError as error:
        _fail(field, f"the {what} {str(path)!r} is not valid TOML: {error}")


def _builtin_model(data):
    """The system of ``model = NAME`` and its ``[parameters]``."""
    if "model" not in data:
        _fail("model", f'missing; one of {", ".join(repr(m) for m in MODELS)}, or urdf = "PATH.urdf"')
    for field in _URDF_FIELDS:
        if field in data:
            _fail(field, 'only with urdf = "PATH.urdf"; a built-in model brings its own')
    name = data["model"]
    if not isinstance(name, str) or name not in MODELS:
        _fail("model", f"must be one of {', '.join(repr(m) for m in MODELS)}, got {name!r}")
    builder, allowed = MODELS[name]
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        _fail("parameters", f"must be a table of model parameters ({', '.join(allowed)}), got {parameters!r}")
    kwargs = {}
    for key, value in parameters.items():
        if key not in allowed:
            _fail(f"parameters.{key}", f"not a parameter of the {name} model; its parameters: {', '.join(allowed)}")
        kwargs[key] = _finite(value, f"parameters.{key}")
    try:
        return builder(**kwargs)
    except GeomechInputError as error:  # e.g. "m must be a positive number": name the parameter
        first = str(error).split()[0]
        _fail(f"parameters.{first}" if first in kwargs else "parameters", error)


def _urdf_model(data, folder: Path):
    """The system of ``urdf = PATH`` with ``root``, ``package_dirs``, ``[lock]`` and the
    ``[[constraint]]`` tables; paths are relative to the problem file's ``folder``."""
    if "parameters" in data:
        _fail("parameters", "only for a built-in model; a URDF model's masses and sizes are in the URDF")
    urdf = data["urdf"]
    if not isinstance(urdf, str) or not urdf.strip():
        _fail("urdf", f"must be the path of a .urdf file (relative to the problem file), got {urdf!r}")
    urdf_path = folder / urdf
    if not urdf_path.is_file():
        _fail("urdf", f"no file {str(urdf_path)!r}")
    root = data.get("root")
    if root is not None and root not in ROOTS:
        _fail("root", f"must be one of {', '.join(repr(r) for r in ROOTS)}, got {root!r}")
    dirs = data.get("package_dirs", [])
    if not isinstance(dirs, list):
        _fail("package_dirs", f"must be a list of folders (relative to the problem file), got {dirs!r}")
    package_dirs = []
    for i, d in enumerate(dirs):
        if not isinstance(d, str) or not (folder / d).is_dir():
            _fail(f"package_dirs[{i}]", f"must be a folder (relative to the problem file), got {d!r}")
        package_dirs.append(folder / d)
    lock = data.get("lock", {})
    if not isinstance(lock, dict):
        _fail("lock", f"must be a table {{joint = value}}, got {lock!r}")
    values = {}
    for joint, value in lock.items():
        field = f"lock.{joint}"
        values[joint] = (
            [_finite(v, f"{field}[{i}]") for i, v in enumerate(value)]
            if isinstance(value, list)
            else _finite(value, field)
        )
    if "constraint" not in data:
        _fail(
            "constraint",
            "missing: a URDF model needs [[constraint]] tables (type = 'knife_edge' | 'rolling' | "
            "'skid_steer'), or constraint = [] for none",
        )
    from .actuators import actuators_from_spec
    from .limits import limits_from_spec

    actuators = actuators_from_spec(data["actuator"], "actuator") if "actuator" in data else None
    limits = limits_from_spec(data["limits"], "limits") if "limits" in data else "default"
    return urdf_system(
        urdf_path,
        data["constraint"],
        "constraint",
        root=root,
        package_dirs=package_dirs,
        lock=values,
        actuators=actuators,
        limits=limits,
    )


def load_problem(path) -> tuple[BoundaryValueProblem, dict]:
    """Read a problem file: ``(bvp, options)``, ``options`` the keyword arguments of
    :func:`geomech.shooting.shoot` (``method``, ``h``, ``segments`` and, if given, ``tol``,
    ``max_iter``). Raises GeomechInputError naming the field for any bad input."""
    data = read_toml(path, "file", "problem file")

    unknown = sorted(set(data) - set(_TOP_LEVEL))
    if unknown:
        _fail(unknown[0], f"unknown field; the fields are {', '.join(_TOP_LEVEL)}")
    if "model" in data and "urdf" in data:
        _fail("urdf", "give either model (a built-in model) or urdf (a URDF file), not both")
    if "urdf" in data:
        system = _urdf_model(data, Path(path).parent)
    else:
        system = _builtin_model(data)
    try:
        ocp = OptimalControlProblem(system, weights=data["weights"] if "weights" in data else None)
    except GeomechInputError as error:
        _fail("weights", error)

    for field in ("start", "goal", "T"):
        if field not in data:
            _fail(field, "missing")
    T = _finite(data["T"], "T", positive=True)
    start = _point(data["start"], ocp, "start")
    goal = _point(data["goal"], ocp, "goal")
    method = _method(data.get("method", "midpoint"))
    h = _finite(data.get("h", 0.05), "h", positive=True)
    segments = _integer(data.get("segments", 1), "segments")
    try:
        steps = time_grid(T, h, state_size=ocp.nz).size - 1
    except GeomechInputError as error:  # too many steps for T: the step is what to change
        _fail("h", error)
    if segments > steps:
        _fail("segments", f"{segments} segments exceed the {steps} steps of T = {T:g} with h = {h:g}")
    options = {"method": method, "h": h, "segments": segments}
    if "solver" in data or system.actuators:
        from .solve import SOLVERS

        solver = data.get("solver", "auto")
        if solver not in SOLVERS:
            _fail("solver", f"must be one of {', '.join(repr(s) for s in SOLVERS)}, got {solver!r}")
        options["solver"] = solver
        if "segments" not in data:
            del options["segments"]  # a shooting option: only where given
    if "tol" in data:
        options["tol"] = _finite(data["tol"], "tol", positive=True)
        try:
            check_tolerance(options["tol"])
        except GeomechInputError as error:
            _fail("tol", str(error).removeprefix("tol = "))
    if "max_iter" in data:
        options["max_iter"] = _integer(data["max_iter"], "max_iter")
    if "p0" in data:
        p0 = data["p0"]
        if p0 == "direct":
            options["p0"] = "direct"
        elif isinstance(p0, list):
            options["p0"] = _vector(
                p0, ocp.N, "p0", [f"mu{i + 1}" for i in range(ocp.nv)] + [f"p_{v}" for v in ocp.system.velocity_names]
            )
        else:
            _fail(
                "p0",
                f'must be "direct" (costates from a coarse direct solve) or a list of N = {ocp.N} numbers, got {p0!r}',
            )
    free = data.get("free", [])
    if not (free == "all but the base" or (isinstance(free, list) and all(isinstance(f, str) for f in free))):
        _fail("free", f'must be "all but the base" or a list of joint names, got {free!r}')
    try:
        bvp = BoundaryValueProblem(ocp, start, goal, T, free=free)
    except GeomechInputError as error:  # qdot not in D, a degenerate basis: the point is named
        which, _, detail = str(error).partition(": ")
        if which == "free":
            _fail("free", detail)
        point = {"start": start, "goal": goal}.get(which)
        if point is None:
            _fail("start", error)
        _fail(f"{which}.qdot" if isinstance(error, ConstraintError) and "qdot" in point else f"{which}.q", detail)
    return bvp, options


# -- solving and writing ----------------------------------------------------------------------


def _figure(result: ShootingResult, path: Path):
    """The path in the plane ``(q_1, q_2)`` beside ``u(t)``, ``q(t)`` and ``y(t)`` (matplotlib's
    Agg canvas, no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    system = result.bvp.system
    traj = result.trajectory
    t, u = traj.t, result.u
    coordinates, velocities, _ = state_names(system)
    fig = Figure(figsize=(12, 7), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.4))
    ax_path = fig.add_subplot(grid[:, 0])
    ax_path.plot(traj.q[:, 0], traj.q[:, 1], "k-", lw=1.2)
    ax_path.plot(*traj.q[0, :2], "o", color="tab:green", label="start")
    ax_path.plot(*result.bvp.goal[:2], "s", color="tab:red", label="goal")
    ax_path.set_xlabel(coordinates[0])
    ax_path.set_ylabel(coordinates[1])
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_title("path")
    ax_path.legend(loc="best", fontsize="small")
    ax_path.grid(True, alpha=0.3)
    axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    for j, name in enumerate(system.input_names):
        axes[0].plot(result.t_u, u[:, j], label=name)
    for j, name in enumerate(coordinates):
        axes[1].plot(t, traj.q[:, j], label=name)
    for j, name in enumerate(velocities):
        axes[2].plot(t, traj.y[:, j], label=name)
    for ax, label in zip(axes, ("control u*", "configuration q", "velocity y (adapted)")):
        ax.set_ylabel(label)
        ax.legend(loc="best", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[2].set_xlabel("t")
    status = "solved" if result.success else "NOT CONVERGED"
    fig.suptitle(f"{system.name}: {result.method}, h = {result.h:g}, cost {result.cost:.6g} ({status})")
    write_with(path, lambda file: fig.savefig(file, format="png", dpi=100))


def solve_problem(path, out_dir, replay: bool = True) -> ShootingResult:
    """Solve the problem file ``path`` and write its outputs into ``out_dir``.

    The folder is checked (writable, see :func:`geomech.io.check_output_folder`) before the
    solve, and the run's files are published as a set with ``manifest.json``
    (:class:`geomech.io.OutputFolder`): ``out_dir`` holds this run's files only once all are
    written, and an interrupted run leaves it as it was.

    Written if shooting produced a trajectory (also for ``success = False``: the best iterate,
    to look at): ``trajectory.npz`` (``t``, ``z``, ``q``, ``y``, ``p_q``, ``p_y``, ``u``,
    ``p0``, ``cost``, ``residual``, ``success``), ``trajectory.csv`` (t, q, y, costates),
    ``control.csv`` (t, u), ``solution.png`` (u, q and y against t) and, if ``replay``,
    ``replay.html`` (a meshcat replay by :func:`geomech.viz.replay_html`, skipped with a note
    if that is not available or fails). Without a trajectory nothing is written and ``out_dir``
    is left as it was. ``result.outputs`` maps each file name to its path, or to
    ``"skipped: reason"``. Bad input raises GeomechInputError (see :func:`load_problem`).
    """
    bvp, options = load_problem(path)
    with OutputFolder(out_dir, "solve") as folder:
        if "solver" in options:
            from .solve import solve

            result = solve(bvp, **options)
        else:
            result = shoot(bvp, **options)
        outputs = result.outputs
        if result.trajectory is None:
            for name in ("trajectory.npz", "trajectory.csv", "control.csv", "solution.png", "replay.html"):
                outputs[name] = "skipped: no trajectory (the flow of every iterate failed); the folder is unchanged"
            return result
        traj, system = result.trajectory, bvp.system
        u = result.u
        coordinates, velocities, costates = state_names(system)
        costates = costates if traj.z.shape[1] > system.nq + system.k else []  # the direct method has none
        arrays = dict(
            t=traj.t,
            z=traj.z,
            q=traj.q,
            y=traj.y,
            p_q=traj.p_q,
            p_y=traj.p_y,
            u=u,
            t_u=result.t_u,
            p0=result.p0,
            cost=result.cost,
            residual=result.residual,
            success=result.success,
            solver=result.solver,
            method=result.method,
            h=result.h,
            segments=getattr(result, "segments", 1),
            max_bound_violation=result.max_bound_violation,
            start=bvp.start,
            goal=bvp.goal,
            T=bvp.T,
        )
        write_with(folder.file("trajectory.npz"), lambda f: np.savez(f, **arrays))
        write_csv(
            folder.file("trajectory.csv"),
            ["t"] + coordinates + velocities + costates,
            np.column_stack([traj.t, traj.z]),
        )
        write_csv(folder.file("control.csv"), ["t"] + list(system.input_names), np.column_stack([result.t_u, u]))
        _figure(result, folder.file("solution.png"))
        if replay:
            from .viz import replay_html

            try:
                replay_html(system, traj, folder.file("replay.html"))
            except Exception as error:  # a replay is a by-product: never lose the solution over it
                outputs["replay.html"] = f"skipped: the replay failed ({type(error).__name__}: {error})"
        published = {written.name: written for written in folder.publish()}
        for name in ("trajectory.npz", "trajectory.csv", "control.csv", "solution.png", "replay.html", "manifest.json"):
            if name in published:
                outputs.setdefault(name, published[name])
    return result


def summary(result: ShootingResult) -> str:
    """A few lines for the terminal: the problem, the outcome, the numbers that matter."""
    bvp, system = result.bvp, result.bvp.system
    fmt = lambda a: "[" + ", ".join(f"{v:.6g}" for v in a) + "]"  # noqa: E731
    n = system.nq
    lines = [
        f"{system.name}: (q, y) {fmt(bvp.start[:n])}, {fmt(bvp.start[n:])} -> {fmt(bvp.goal[:n])}, "
        f"{fmt(bvp.goal[n:])} in T = {bvp.T:g}",
        (
            f"shooting: {result.method}, h = {result.h:g}, {result.segments} segment(s)"
            if result.solver == "shooting"
            else f"direct method: {result.method}, h = {result.h:g}"
        ),
        result.message,
        (
            f"iterations {result.iterations} ({result.perturbations} perturbations, "
            f"{result.continuation_steps} continuation solves), {result.evaluations} flows, {result.seconds:.2f} s"
            if result.solver == "shooting"
            else f"IPOPT iterations {result.iterations}, {result.seconds:.2f} s"
        ),
        f"residual |r|_inf = {result.residual:.3e}",
        f"p0 = (p_q, p_y)(0) = {fmt(result.p0)}",
    ]
    if result.trajectory is not None:
        metrics = result.trajectory.metrics()
        lines.append(f"cost int C dt = {result.cost:.10g}")
        balance = "H - H0" if result.solver == "shooting" else "E - E0 - work"
        lines.append(
            f"max |u| = {np.abs(result.u).max():.6g}, max |phi_d| = {metrics['max_abs_phi_d']:.3e}, "
            f"max |{balance}| = {metrics['max_abs_energy_error']:.3e}"
        )
        if bvp.system.limits:
            lines.append(
                f"limits: {bvp.system.limits.describe()}; worst violation {result.max_bound_violation:.2e}; "
                f"active: {'; '.join(result.active_bounds) or 'none'}"
            )
    for name, where in result.outputs.items():
        lines.append(f"{name}: {where}")
    return "\n".join(lines)
