"""The ``geomech`` command line: ``reproduce``, ``simulate`` (the PMP equations, or Hamel's under
given inputs), ``solve`` and ``primitives``.

Exit codes: 0 done; 1 a solver failed (for ``reproduce``: at least one method failed; the
others are kept); 2 bad input (arguments, files, the output folder), one line on stderr and no
traceback; 3 an internal error (a bug in geomech, one line); 130 interrupted (Ctrl-C, SIGINT);
143 terminated (SIGTERM, handled like SIGINT).

Output folders (``--out``) are checked before any work (a folder, or creatable, and writable)
and published as a set: each run writes into a hidden staging folder beside ``--out``
(``.NAME.RUNID.partial``) and swaps it in when every file is written, with ``manifest.json``
(command, run id, time, and each file's size and SHA-256). ``--out`` therefore holds the files
of one run only: two runs at once leave the complete set of the one that finished last; a run
that is interrupted, or fails before it has a result, leaves ``--out`` as it was. Files in
``--out`` that geomech does not write are kept; geomech files of an earlier run are replaced.
``--out`` may not be the current folder or one containing it. See :mod:`geomech.io`.

Bounds are checked before any work too: a grid of more than
``geomech.integrate.MAX_STEPS`` steps, or a trajectory of more than
``geomech.integrate.MAX_TRAJECTORY_BYTES``, is refused with the step count and the memory.

The ``geomech`` logger's INFO records (e.g. "compiling METHOD for MODEL (first use)") and
geomech's warnings are shown on stderr, one line each.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from .checks import positive_real
from .errors import GeomechInputError, SolverError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        raise GeomechInputError(f"{self.prog}: {message}")


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt so that every clean-up runs."""


class _Progress:
    """The one progress indication of the command line, on stderr: a line rewritten in place on a
    terminal; elsewhere (a log, a pipe) no ``\\r`` updates, one line per task when it is done.
    ``progress(name, done, total)`` counts ``unit`` (steps, solves) of the task ``name``;
    ``progress(name, 0, total)`` starts its clock."""

    def __init__(self, stream=None, unit="steps"):
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty()
        self.unit = unit
        self.start = {}
        self.open_line = False

    def __call__(self, name, done, total):
        if done == 0 or name not in self.start:
            self.start[name] = time.perf_counter()
        if self.tty:
            self.stream.write(f"\r  {name:<26} {100 * done / max(total, 1):5.1f}% ({done}/{total} {self.unit})")
            self.open_line = done != total
            if done == total:
                self.stream.write("\n")
        elif done == total:
            self.stream.write(f"  {name:<26} done: {total} {self.unit} in "
                              f"{time.perf_counter() - self.start[name]:.2f} s\n")
        self.stream.flush()

    def log(self, message):
        """A line of its own (ending a progress line a failure interrupted)."""
        if self.open_line:
            self.stream.write("\n")
            self.open_line = False
        self.stream.write(f"  {message}\n")
        self.stream.flush()


class OneLineFormatter(logging.Formatter):
    """A record as one line: ``geomech: `` and ``prefix``, then the message only, whitespace
    collapsed, never a traceback."""

    def __init__(self, prefix=""):
        super().__init__()
        self.prefix = prefix

    def format(self, record):
        return f"geomech: {self.prefix}" + " ".join(record.getMessage().split())


@contextlib.contextmanager
def dask_logs_one_line(level=logging.WARNING, where="dask"):
    """dask.distributed's log records in this process as one line each on stderr (``geomech:
    dask: ...``, no timestamp, no traceback) from ``level`` on, inside the block; yields the
    logger, whose level a caller may raise (to silence an interrupted cluster's shutdown)."""
    logger = logging.getLogger("distributed")
    saved = logger.handlers[:], logger.propagate, logger.level
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(OneLineFormatter(f"{where}: "))
    handler.setLevel(level)
    logger.handlers, logger.propagate = [handler], False
    try:
        yield logger
    finally:
        logger.handlers, logger.propagate = saved[0], saved[1]
        logger.setLevel(saved[2])


def _numbers(text, flag, size=None):
    """Numbers separated by commas or spaces; each may be a multiple of pi (``pi/2``, ``-0.5*pi``)."""
    from .problem import _number

    items = text.replace(",", " ").split()
    if size is not None and len(items) != size:
        raise GeomechInputError(f"{flag} must have {size} numbers, got {len(items)} ({text!r})")
    out = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            value = None
        try:
            value = _number(item, flag) if value is None else value
        except GeomechInputError:
            raise GeomechInputError(f"{flag} must be numbers separated by commas or spaces (or multiples of pi "
                                    f"such as pi/2), got {item!r} in {text!r}") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise GeomechInputError(f"{flag} must be finite numbers, got {item!r}")
        out.append(value)
    return out


def _one_number(text, what):
    try:
        return _numbers(text, what, size=1)[0]
    except GeomechInputError:
        raise GeomechInputError(f"{what} must be a finite number (or a multiple of pi such as pi/2), "
                                f"got {text.strip()!r}") from None


def _assignments(items, flag, expected, named):
    """``NAME=NUMBER`` items as ``{name: value}``: ``expected`` says the form in the error of a
    malformed item, ``named(name)`` names the key in the error of a repeated one."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise GeomechInputError(f"{flag}: expected {expected}, got {item!r}")
        if key in out:
            raise GeomechInputError(f"{flag}: {named(key)} is given twice")
        out[key] = _one_number(value, f"{flag}: {key}")
    return out


def _params(text):
    """``--params KEY=VALUE,...`` as ``{key: value}``."""
    return _assignments(filter(None, (text or "").split(",")), "--params",
                        "KEY=VALUE items separated by commas", lambda key: key)


def _locks(items):
    """``--lock NAME=VALUE`` (repeatable) as ``{joint name: value}``."""
    return _assignments(items or (), "--lock", "JOINT=VALUE (e.g. --lock caster=0)", lambda name: f"joint {name!r}")


def _system(args):
    from .problem import MODELS, read_toml, urdf_system

    params = _params(args.params)
    urdf_options = {"root": args.root, "package_dirs": args.package_dir, "lock": _locks(args.lock)}
    if args.model in MODELS:
        builder, allowed = MODELS[args.model]
        if args.constraints:
            raise GeomechInputError(f"--constraints is only for a URDF model; '{args.model}' has its own")
        used = [flag for flag, value in (("--root", args.root), ("--package-dir", args.package_dir),
                                         ("--lock", args.lock)) if value]
        if used:
            raise GeomechInputError(f"{', '.join(used)} apply to a URDF model only; '{args.model}' is built in")
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise GeomechInputError(f"--params: {unknown} are not parameters of '{args.model}' ({', '.join(allowed)})")
        try:
            return builder(**params)
        except GeomechInputError as error:
            raise GeomechInputError(f"--params: {error}") from None
    path = Path(args.model)
    if path.suffix.lower() != ".urdf":
        raise GeomechInputError(f"--model must be {' or '.join(repr(m) for m in MODELS)} or a path to a .urdf file, "
                                f"got {args.model!r}")
    if not args.constraints:
        raise GeomechInputError("--constraints FILE.toml is required with a URDF model ([[constraint]] tables)")
    if params:
        raise GeomechInputError("--params applies to the built-in models only")
    spec = read_toml(args.constraints, "--constraints", "constraints file")
    unknown = sorted(set(spec) - {"constraint", "actuator", "limits"})
    if unknown:
        raise GeomechInputError(f"--constraints: {args.constraints}: unknown field {unknown[0]!r}; "
                                "the file holds [[constraint]] tables and, optionally, [[actuator]] tables and limits")
    try:
        if "actuator" in spec:  # the problem files' tables, by the same parsers
            from .actuators import actuators_from_spec

            urdf_options["actuators"] = actuators_from_spec(spec["actuator"], "actuator")
        if "limits" in spec:
            from .limits import limits_from_spec

            urdf_options["limits"] = limits_from_spec(spec["limits"], "limits")
        return urdf_system(path, spec.get("constraint"), "constraint", **urdf_options)
    except GeomechInputError as error:
        if str(error).startswith(("constraint", "actuator", "limits")):  # about the constraints file: name it
            raise GeomechInputError(f"--constraints {args.constraints}: {error}") from None
        raise GeomechInputError(f"--model {args.model}: {error}") from None


def cmd_reproduce(args):
    from .integrate import time_grid
    from .io import check_output_folder
    from .reproduce import PAPER_Z0, check_settings, methods_to_run, reproduce, summary_table

    check_settings(args.h, args.T)
    time_grid(args.T, args.h, state_size=len(PAPER_Z0))
    check_output_folder(args.out)
    print(f"geomech reproduce: Chaplygin sleigh (m = J = 1, a = 0), T = {args.T:g}, h = {args.h:g}, "
          f"methods: {', '.join(methods_to_run(args.methods, args.replay_method))}", file=sys.stderr)
    progress = _Progress()
    metrics = reproduce(args.out, h=args.h, T=args.T, methods=args.methods, replay_method=args.replay_method,
                        replay=not args.no_replay, progress=progress, log=progress.log)
    print(summary_table(metrics))
    for failure in metrics["failures"]:
        print(f"geomech: solver failed: {failure['error']}", file=sys.stderr)
    if metrics["failures"] and not metrics["methods"]:
        print(f"geomech: every method failed; {args.out} was left as it was", file=sys.stderr)
    return 1 if metrics["failures"] else 0


def _input_rows(path, steps, system):
    """``--u-csv FILE``: the inputs ``(steps, m)``, one row of ``m`` numbers per step of the grid
    (comma-separated; blank lines, lines starting with ``#`` and a first row without a number, the
    names, are skipped). Errors name the file, the line and what it should hold."""
    import csv

    def number(cell):
        try:
            return _one_number(cell, "--u-csv")
        except GeomechInputError:
            return None

    expected = f"expected {system.m} finite numbers ({', '.join(system.input_names)})"
    rows, first = [], True
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            for row in reader:
                if not any(c.strip() for c in row) or row[0].lstrip().startswith("#"):
                    continue
                values = [number(c) for c in row]
                if first and all(v is None for v in values):
                    first = False
                    continue  # the names
                first = False
                if len(values) != system.m or None in values:
                    raise GeomechInputError(f"--u-csv {path}, line {reader.line_num}: {expected}, got {row!r}")
                rows.append(values)
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise GeomechInputError(f"--u-csv: cannot read {str(path)!r} ({error})") from None
    if len(rows) != steps:
        raise GeomechInputError(f"--u-csv {path}: {len(rows)} rows of inputs, the grid of --T, --h has {steps} "
                                "steps (one row per step, the input held over it)")
    return rows


def cmd_simulate(args):
    from . import arguments
    from .control import OptimalControlProblem
    from .integrate import integrate, time_grid
    from .io import OutputFolder, write_json, write_trajectory
    from .problem import configuration
    from .simulate import simulate

    positive_real(args.T, "--T")
    positive_real(args.h, "--h")
    arguments.backend(args.backend, "geomech simulate")
    forced = args.u is not None or args.u_csv is not None
    if args.u is not None and args.u_csv is not None:
        raise GeomechInputError("give the inputs once: --u (a constant input) or --u-csv (one row per step)")
    if forced and args.p0 is not None:
        raise GeomechInputError("--p0 is for the optimal control (PMP) equations; with inputs (--u, --u-csv) "
                                "simulate integrates Hamel's equations under them, without costates")
    system = _system(args)
    if forced and not system.actuators:
        where = (f"the built-in model '{args.model}' has none" if args.constraints is None
                 else f"{args.constraints} has no [[actuator]] tables")
        flag = "--u" if args.u is not None else "--u-csv"
        raise GeomechInputError(f"{flag} needs actuators (inputs in N and N m), and {where}: give a URDF model "
                                "and, in its --constraints file, one [[actuator]] table per input (type = "
                                "'joint_torque' with joint, or 'frame_force' with frame and axis; optional limit)")
    if (args.y0 is None) == (args.qdot0 is None):
        raise GeomechInputError("give the initial velocity once: --y0 (adapted coordinates) or --qdot0")
    ocp = OptimalControlProblem(system)
    q0 = configuration(system, _numbers(args.q0, "--q0"), "--q0")
    velocity = (dict(y=_numbers(args.y0, "--y0", size=system.k)) if args.y0 is not None
                else dict(qdot=_numbers(args.qdot0, "--qdot0", size=system.nv)))
    p0 = _numbers(args.p0, "--p0", size=system.N) if args.p0 else [0.0] * system.N
    z0 = ocp.state(q0, **velocity, p_q=p0[:system.nv], p_y=p0[system.nv:])
    try:
        steps = time_grid(args.T, args.h, state_size=system.nq + system.k if forced else z0.size).size - 1
    except GeomechInputError as error:
        raise GeomechInputError(f"--T, --h: {error}") from None
    if forced:
        names = f" ({', '.join(system.input_names)})"
        u = (_numbers(args.u, f"--u{names}", size=system.m) if args.u is not None
             else _input_rows(args.u_csv, steps, system))
        x0 = z0[:system.nq + system.k]
        v0 = velocity["qdot"] if args.qdot0 is not None else system.basis(x0[:system.nq]) @ x0[system.nq:]
    progress = _Progress()
    with OutputFolder(args.out, "simulate") as folder:
        progress(args.method, 0, steps)
        if forced:
            trajectory = simulate(system, x0[:system.nq], v0, args.T, args.h, args.method, u=u,
                                  progress=lambda i, n: progress(args.method, i, n), backend=args.backend)
        else:
            trajectory = integrate(ocp, z0, args.T, args.h, args.method, backend=args.backend,
                                   progress=lambda i, n: progress(args.method, i, n))
        write_trajectory(trajectory, folder.file("trajectory.npz").with_suffix(""))
        metrics = dict(trajectory.metrics(), model=args.model, method=trajectory.method, T=args.T, h=args.h,
                       nq=system.nq, z0=(x0 if forced else z0).tolist(), outputs={})
        if forced:  # bounds are reported, never enforced: the inputs were applied as given
            violations = [{"bound": b.describe(), "amount": amount} for b, amount in trajectory.bound_violations()[0]]
            metrics.update(equations="forced (Hamel's equations under the inputs)", inputs=list(system.input_names),
                           u=args.u_csv if args.u is None else u, work=float(trajectory.work()[-1]),
                           limits=system.limits.describe(), bound_violations=violations)
        if args.no_replay:
            metrics["outputs"]["replay.html"] = "skipped: --no-replay"
        else:
            from .viz import replay_html

            try:
                replay_html(system, trajectory, folder.file("replay.html"))
                metrics["outputs"]["replay.html"] = "written"
            except Exception as error:  # a replay is a by-product: never lose the trajectory over it
                metrics["outputs"]["replay.html"] = f"skipped: the replay failed ({type(error).__name__}: {error})"
                progress.log(f"replay.html {metrics['outputs']['replay.html']}")
        write_json(folder.file("metrics.json"), metrics)
        files = folder.publish()
    keys = ("max_abs_phi_d", "max_abs_energy_error", "newton_iterations_mean", "seconds")
    for key in keys + (("work", "max_bound_violation") if forced else ()):
        print(f"{key:<24} {metrics[key]:.3e}")
    for f in files:
        print(f"wrote {f}")
    return 0


def cmd_solve(args):
    from .problem import solve_problem, summary

    result = solve_problem(args.problem, args.out, replay=not args.no_replay)
    print(summary(result))
    return 0 if result.success else 1


def configure_primitives_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``geomech primitives CONFIG.toml --out DIR [--scheduler ADDRESS]
    [--workers N] [--no-figures]`` on ``parser`` (a sub-parser), with ``func``."""
    from .primitives.solve import CONNECT_TIMEOUT, cores

    parser.add_argument("config", help="library config (TOML), e.g. examples/primitives_sleigh.toml")
    parser.add_argument("--out", default="geomech-primitives",
                        help="output folder (default ./geomech-primitives), checked before any solve; replaced as a "
                             "whole when the library is complete, files geomech does not write are kept")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="a running dask scheduler, tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786), that must answer "
                             f"within {CONNECT_TIMEOUT:g} s (default: a local cluster)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help=f"worker processes of the local cluster, 1 to the cores of this machine ({cores()}) "
                             "(default 2, or 1 on one core; not with --scheduler)")
    parser.add_argument("--no-figures", action="store_true", help="write output.json only")
    parser.set_defaults(func=cmd_primitives)
    return parser


def cmd_primitives(args):
    """``geomech primitives``: a library for a state-lattice planner (:mod:`geomech.primitives`).
    Every input (the config, the model, the lattice's size, --workers, --scheduler, --out) is
    checked before the first solve; the library is published as a set (:class:`geomech.io.OutputFolder`)."""
    from .io import OutputFolder
    from .primitives import connect, generate, load_config
    from .primitives.nav2 import write_into
    from .primitives.solve import check_workers, cores
    from .primitives.worker import worker_problem

    settings = load_config(args.config)
    worker_problem(settings)  # the model: a planar base that can turn, parameters, constraints
    if args.scheduler is not None and args.workers is not None:
        raise GeomechInputError("--workers applies to the local cluster only, not with --scheduler")
    workers = None if args.scheduler is not None else check_workers(
        min(2, cores()) if args.workers is None else args.workers)
    progress, stage = _Progress(unit="solves"), _Progress(unit="start headings")
    with OutputFolder(args.out, "primitives") as folder, dask_logs_one_line() as dask_log:
        client, cluster = connect(args.scheduler, workers)
        clock = time.perf_counter()
        try:
            doc = generate(settings, client, progress=lambda done, total: progress("primitives", done, total),
                           stage=lambda done, total: stage("candidates", done, total))
        except BaseException:  # interrupted or failed: the cluster's shutdown has nothing to tell
            dask_log.setLevel(logging.CRITICAL + 1)
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        seconds = time.perf_counter() - clock
        write_into(doc, folder, figures=not args.no_figures)
        paths = folder.publish()
    g = doc["geomech"]
    print(f"{doc['lattice_metadata']['number_of_trajectories']} primitives ({g['first_quadrant_kept']} in the first "
          f"quadrant, {len(g['pruned'])} pruned) from {g['solves']} solves ({g['warm_starts']} warm-started, "
          f"{len(g['failed'])} failed) in {seconds:.1f} s")
    print(g["symmetry"])
    for path in paths:
        print(f"wrote {path}")
    return 0


def build_parser():
    from . import __version__, integrators
    from .arguments import BACKENDS
    from .problem import MODELS, ROOTS
    from .reproduce import PAPER_METHODS

    parser = _Parser(prog="geomech", description="Optimal control of nonholonomic systems with geometric integrators.")
    parser.add_argument("--version", action="version", version=f"geomech {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    methods = integrators.available()
    out_help = ("output folder (default ./{}); replaced as a whole when the run is complete, "
                "files geomech does not write are kept")

    p = sub.add_parser("reproduce", help="run the paper's experiment: figures, metrics.json and a replay",
                       description="Run the paper's Chaplygin sleigh experiment (IC (1,1,pi,0.05,0.05,0,1,0,0,0), "
                                   "m = J = 1) and write the four figures, metrics.json, sleigh.html and "
                                   "manifest.json into --out. A method that fails is recorded in metrics.json "
                                   "(the others are kept) and the exit code is 1.")
    p.add_argument("--out", default="geomech-out", help=out_help.format("geomech-out"))
    p.add_argument("--h", type=float, default=0.005, help="time step (default 0.005)")
    p.add_argument("--T", type=float, default=20.0, help="final time (default 20)")
    p.add_argument("--methods", nargs="+", default=list(PAPER_METHODS), choices=methods, metavar="METHOD",
                   help=f"methods to run (default: {' '.join(PAPER_METHODS)}); available: {', '.join(methods)}")
    p.add_argument("--replay-method", default="midpoint", choices=methods, metavar="METHOD",
                   help="method whose trajectory sleigh.html replays (default midpoint)")
    p.add_argument("--no-replay", action="store_true", help="do not write sleigh.html")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("simulate", help="integrate a model from a given state",
                       description="Integrate the PMP equations of a model from a given state with a given method "
                                   "or, with inputs (--u or --u-csv), Hamel's equations under those inputs (no "
                                   "costates; the actuators from the constraints file); write trajectory.npz, "
                                   "trajectory.csv, metrics.json, replay.html and manifest.json into --out. Numbers "
                                   "may be multiples of pi (pi/2, -0.5*pi).")
    p.add_argument("--model", required=True,
                   help=f"{', '.join(repr(m) for m in MODELS)} or PATH.urdf (then --constraints)")
    p.add_argument("--constraints", help="TOML file with [[constraint]] tables (type = 'knife_edge' | 'rolling' | "
                                         "'skid_steer'), for a URDF model; optionally [[actuator]] tables (type = "
                                         "'joint_torque' with joint, or 'frame_force' with frame and axis; limit) "
                                         "and limits, as in a problem file")
    p.add_argument("--root", choices=ROOTS, help="root joint of a URDF model: 'planar' (x, y, heading) or "
                                                 "'free-flyer' (default: the URDF's root is fixed)")
    p.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder where a URDF's package:// meshes are found (repeatable)")
    p.add_argument("--lock", action="append", metavar="JOINT=VALUE",
                   help="lock a URDF joint at a value, removing it from the model (repeatable)")
    p.add_argument("--params", help="built-in model parameters, NAME=VALUE,...: " + "; ".join(
        f"{name}: {', '.join(allowed)}" for name, (_, allowed) in MODELS.items()))
    p.add_argument("--q0", required=True, help="initial configuration, comma-separated: nv coordinates "
                                               "(angles for rotations) or Pinocchio's nq numbers")
    p.add_argument("--y0", help="initial velocity in adapted coordinates y (k numbers): the coefficients of qdot in "
                                "the model's basis of the constrained velocities, qdot = rho(q) y (the sleigh's y = "
                                "(J thetadot, m times its forward speed)); or give --qdot0")
    p.add_argument("--qdot0", help="initial joint velocities qdot instead of --y0 (nv numbers, Pinocchio's v: a planar "
                                   "root's (vx, vy, omega) in its own frame, then one rate per joint); must satisfy "
                                   "the constraints")
    p.add_argument("--p0", help="initial costates p_q then p_y (N numbers; default zeros); not with inputs")
    p.add_argument("--u", help="a constant input, m numbers (N and N m of the [[actuator]] tables of a URDF's "
                               "constraints file, in their order): simulate Hamel's equations under it instead of "
                               "the PMP equations; inputs beyond the limits are applied as given and reported "
                               "(a negative first number needs '=': --u=-100,5)")
    p.add_argument("--u-csv", metavar="FILE", help="inputs over the steps instead: a CSV file of one row of m numbers "
                                                   "per step of the grid (held over the step; a first row of names "
                                                   "and lines starting with # are skipped)")
    p.add_argument("--backend", default="auto", choices=BACKENDS,
                   help="'auto' (default: the compiled C where it pays, never waiting for a compiler), 'compiled' "
                        "(compile first) or 'python' (the reference loop)")
    p.add_argument("--T", type=float, default=1.0, help="final time, > 0 (default 1)")
    p.add_argument("--h", type=float, default=0.01, help="time step (default 0.01)")
    p.add_argument("--method", default="midpoint", choices=methods, metavar="METHOD",
                   help=f"integration method (default midpoint); available: {', '.join(methods)}")
    p.add_argument("--out", default="geomech-sim", help=out_help.format("geomech-sim"))
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("solve", help="solve an optimal control problem file by shooting",
                       description="Solve the two-point problem of PROBLEM.toml (a built-in model or a URDF) by "
                                   "shooting; write the trajectory, the control, a plot, a replay and "
                                   "manifest.json into --out.")
    p.add_argument("problem", help="problem file (TOML), e.g. examples/park.toml")
    p.add_argument("--out", default="geomech-solve", help=out_help.format("geomech-solve"))
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.set_defaults(func=cmd_solve)

    configure_primitives_parser(sub.add_parser(
        "primitives", help="build a motion-primitive library for a state-lattice planner (Nav2 output.json)"))
    return parser


def show_warning(message, category=None, filename=None, lineno=None, file=None, line=None):
    """A warning as one line on stderr, without its source line (``warnings.showwarning``)."""
    print(f"geomech: warning: {' '.join(str(message).split())}", file=sys.stderr)


def _one_line(prefix, exc):
    print(f"geomech: {prefix}{' '.join(str(exc).split()) or type(exc).__name__}", file=sys.stderr)


def _raise_terminated(signum, frame):
    raise _Terminated()


def _run(argv):
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except GeomechInputError as exc:
        _one_line("error: ", exc)
        return 2
    except SolverError as exc:
        _one_line("solver failed: ", exc)
        return 1
    except _Terminated:
        print("geomech: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("geomech: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:
        _one_line("error: ", exc)
        return 2
    except MemoryError:
        print("geomech: out of memory; use a larger h or a shorter T", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: still one line, never a traceback
        _one_line(f"internal error (a bug in geomech, please report it): {type(exc).__name__}: ", exc)
        return 3


def main(argv=None) -> int:
    """Run the command line; returns the exit code. SIGTERM is handled like Ctrl-C while it
    runs (in the main thread), the "geomech" logger's INFO records and warnings go to stderr
    one line each."""
    logger = logging.getLogger("geomech")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(OneLineFormatter())
    handler.setLevel(logging.INFO)
    level = logger.level
    logger.addHandler(handler)
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if main_thread else None
    try:
        with warnings.catch_warnings():
            warnings.showwarning = show_warning
            return _run(argv)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        logger.removeHandler(handler)
        logger.setLevel(level)


if __name__ == "__main__":
    sys.exit(main())
