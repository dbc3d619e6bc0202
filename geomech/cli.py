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
            self.stream.write(
                f"  {name:<26} done: {total} {self.unit} in {time.perf_counter() - self.start[name]:.2f} s\n"
            )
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


def configure_primitives_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``geomech primitives CONFIG.toml --out DIR [--scheduler ADDRESS]
    [--workers N] [--no-figures]`` on ``parser`` (a sub-parser), with ``func``."""
    from .primitives.solve import CONNECT_TIMEOUT, cores

    parser.add_argument("config", help="library config (TOML), e.g. examples/primitives_sleigh.toml")
    parser.add_argument(
        "--out",
        default="geomech-primitives",
        help="output folder (default ./geomech-primitives), checked before any solve; replaced as a "
        "whole when the library is complete, files geomech does not write are kept",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running dask scheduler, tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786), that must answer "
        f"within {CONNECT_TIMEOUT:g} s (default: a local cluster)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help=f"worker processes of the local cluster, 1 to the cores of this machine ({cores()}) "
        "(default 2, or 1 on one core; not with --scheduler)",
    )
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
    workers = (
        None if args.scheduler is not None else check_workers(min(2, cores()) if args.workers is None else args.workers)
    )
    progress, stage = _Progress(unit="solves"), _Progress(unit="start headings")
    with OutputFolder(args.out, "primitives") as folder, dask_logs_one_line() as dask_log:
        client, cluster = connect(args.scheduler, workers)
        clock = time.perf_counter()
        try:
            doc = generate(
                settings,
                client,
                progress=lambda done, total: progress("primitives", done, total),
                stage=lambda done, total: stage("candidates", done, total),
            )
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
    print(
        f"{doc['lattice_metadata']['number_of_trajectories']} primitives ({g['first_quadrant_kept']} in the first "
        f"quadrant, {len(g['pruned'])} pruned) from {g['solves']} solves ({g['warm_starts']} warm-started, "
        f"{len(g['failed'])} failed) in {seconds:.1f} s"
    )
    print(g["symmetry"])
    for path in paths:
        print(f"wrote {path}")
    return 0


def build_parser():
    from . import __version__, commands, integrators
    from .arguments import BACKENDS
    from .problem import MODELS, ROOTS
    from .reproduce import PAPER_METHODS

    parser = _Parser(prog="geomech", description="Optimal control of nonholonomic systems with geometric integrators.")
    parser.add_argument("--version", action="version", version=f"geomech {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    methods = integrators.available()
    out_help = (
        "output folder (default ./{}); replaced as a whole when the run is complete, "
        "files geomech does not write are kept"
    )

    p = sub.add_parser(
        "reproduce",
        help="run the paper's experiment: figures, metrics.json and a replay",
        description="Run the paper's Chaplygin sleigh experiment (IC (1,1,pi,0.05,0.05,0,1,0,0,0), "
        "m = J = 1) and write the four figures, metrics.json, sleigh.html and "
        "manifest.json into --out. A method that fails is recorded in metrics.json "
        "(the others are kept) and the exit code is 1.",
    )
    p.add_argument("--out", default="geomech-out", help=out_help.format("geomech-out"))
    p.add_argument("--h", type=float, default=0.005, help="time step (default 0.005)")
    p.add_argument("--T", type=float, default=20.0, help="final time (default 20)")
    p.add_argument(
        "--methods",
        nargs="+",
        default=list(PAPER_METHODS),
        choices=methods,
        metavar="METHOD",
        help=f"methods to run (default: {' '.join(PAPER_METHODS)}); available: {', '.join(methods)}",
    )
    p.add_argument(
        "--replay-method",
        default="midpoint",
        choices=methods,
        metavar="METHOD",
        help="method whose trajectory sleigh.html replays (default midpoint)",
    )
    p.add_argument("--no-replay", action="store_true", help="do not write sleigh.html")
    p.set_defaults(func=commands.cmd_reproduce)

    p = sub.add_parser(
        "simulate",
        help="integrate a model from a given state",
        description="Integrate the PMP equations of a model from a given state with a given method "
        "or, with inputs (--u or --u-csv), Hamel's equations under those inputs (no "
        "costates; the actuators from the constraints file); write trajectory.npz, "
        "trajectory.csv, metrics.json, replay.html and manifest.json into --out. Numbers "
        "may be multiples of pi (pi/2, -0.5*pi).",
    )
    p.add_argument(
        "--model", required=True, help=f"{', '.join(repr(m) for m in MODELS)} or PATH.urdf (then --constraints)"
    )
    p.add_argument(
        "--constraints",
        help="TOML file with [[constraint]] tables (type = 'knife_edge' | 'rolling' | "
        "'skid_steer'), for a URDF model; optionally [[actuator]] tables (type = "
        "'joint_torque' with joint, or 'frame_force' with frame and axis; limit) "
        "and limits, as in a problem file",
    )
    p.add_argument(
        "--root",
        choices=ROOTS,
        help="root joint of a URDF model: 'planar' (x, y, heading) or 'free-flyer' (default: the URDF's root is fixed)",
    )
    p.add_argument(
        "--package-dir",
        action="append",
        metavar="DIR",
        help="folder where a URDF's package:// meshes are found (repeatable)",
    )
    p.add_argument(
        "--lock",
        action="append",
        metavar="JOINT=VALUE",
        help="lock a URDF joint at a value, removing it from the model (repeatable)",
    )
    p.add_argument(
        "--params",
        help="built-in model parameters, NAME=VALUE,...: "
        + "; ".join(f"{name}: {', '.join(allowed)}" for name, (_, allowed) in MODELS.items()),
    )
    p.add_argument(
        "--q0",
        required=True,
        help="initial configuration, comma-separated: nv coordinates (angles for rotations) or Pinocchio's nq numbers",
    )
    p.add_argument(
        "--y0",
        help="initial velocity in adapted coordinates y (k numbers): the coefficients of qdot in "
        "the model's basis of the constrained velocities, qdot = rho(q) y (the sleigh's y = "
        "(J thetadot, m times its forward speed)); or give --qdot0",
    )
    p.add_argument(
        "--qdot0",
        help="initial joint velocities qdot instead of --y0 (nv numbers, Pinocchio's v: a planar "
        "root's (vx, vy, omega) in its own frame, then one rate per joint); must satisfy "
        "the constraints",
    )
    p.add_argument("--p0", help="initial costates p_q then p_y (N numbers; default zeros); not with inputs")
    p.add_argument(
        "--u",
        help="a constant input, m numbers (N and N m of the [[actuator]] tables of a URDF's "
        "constraints file, in their order): simulate Hamel's equations under it instead of "
        "the PMP equations; inputs beyond the limits are applied as given and reported "
        "(a negative first number needs '=': --u=-100,5)",
    )
    p.add_argument(
        "--u-csv",
        metavar="FILE",
        help="inputs over the steps instead: a CSV file of one row of m numbers "
        "per step of the grid (held over the step; a first row of names "
        "and lines starting with # are skipped)",
    )
    p.add_argument(
        "--backend",
        default="auto",
        choices=BACKENDS,
        help="'auto' (default: the compiled C where it pays, never waiting for a compiler), 'compiled' "
        "(compile first) or 'python' (the reference loop)",
    )
    p.add_argument("--T", type=float, default=1.0, help="final time, > 0 (default 1)")
    p.add_argument("--h", type=float, default=0.01, help="time step (default 0.01)")
    p.add_argument(
        "--method",
        default="midpoint",
        choices=methods,
        metavar="METHOD",
        help=f"integration method (default midpoint); available: {', '.join(methods)}",
    )
    p.add_argument("--out", default="geomech-sim", help=out_help.format("geomech-sim"))
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.set_defaults(func=commands.cmd_simulate)

    p = sub.add_parser(
        "solve",
        help="solve an optimal control problem file by shooting",
        description="Solve the two-point problem of PROBLEM.toml (a built-in model or a URDF) by "
        "shooting; write the trajectory, the control, a plot, a replay and "
        "manifest.json into --out.",
    )
    p.add_argument("problem", help="problem file (TOML), e.g. examples/park.toml")
    p.add_argument("--out", default="geomech-solve", help=out_help.format("geomech-solve"))
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.set_defaults(func=commands.cmd_solve)

    configure_primitives_parser(
        sub.add_parser(
            "primitives", help="build a motion-primitive library for a state-lattice planner (Nav2 output.json)"
        )
    )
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
