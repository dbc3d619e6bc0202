"""The ``geomech`` command line: ``reproduce``, ``simulate`` and ``solve``.

Bad arguments give one line on stderr and exit code 2; a solver failure one line and code 1.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from .errors import GeomechInputError, SolverError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        raise GeomechInputError(f"{self.prog}: {message}")


class _Progress:
    """A one-line progress indication on stderr (quiet when stderr is not a terminal: one
    line per method)."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.tty = stream.isatty()
        self.start = {}

    def __call__(self, name, done, total):
        self.start.setdefault(name, time.perf_counter())
        if self.tty:
            self.stream.write(f"\r  {name:<26} {100 * done / total:5.1f}% ({done}/{total} steps)")
            if done == total:
                self.stream.write("\n")
        elif done == total:
            self.stream.write(f"  {name:<26} done: {total} steps in {time.perf_counter() - self.start[name]:.2f} s\n")
        self.stream.flush()


def _floats(text, name):
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise GeomechInputError(f"{name} must be numbers separated by commas or spaces, got {text!r}") from None


def _params(text):
    out = {}
    for item in filter(None, (text or "").split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise GeomechInputError(f"--params: expected KEY=VALUE items separated by commas, got {item!r}")
        out[key.strip()] = float(value)
    return out


def _system(args):
    from .constraints import constraints_from_spec
    from .problem import MODELS
    from .system import NonholonomicSystem

    params = _params(args.params)
    if args.model in MODELS:
        builder, allowed = MODELS[args.model]
        if args.constraints:
            raise GeomechInputError(f"--constraints is only for a URDF model; '{args.model}' has its own")
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise GeomechInputError(f"--params: {unknown} are not parameters of '{args.model}' ({', '.join(allowed)})")
        return builder(**params)
    path = Path(args.model)
    if path.suffix.lower() != ".urdf":
        raise GeomechInputError(f"--model must be 'sleigh', 'rolling-disk' or a path to a .urdf file, got {args.model!r}")
    if not args.constraints:
        raise GeomechInputError("--constraints FILE.toml is required with a URDF model ([[constraint]] tables)")
    if params:
        raise GeomechInputError("--params applies to the built-in models only")
    try:
        spec = tomllib.loads(Path(args.constraints).read_text())
    except FileNotFoundError:
        raise GeomechInputError(f"--constraints: file not found: {args.constraints}") from None
    except tomllib.TOMLDecodeError as exc:
        raise GeomechInputError(f"--constraints: {args.constraints} is not valid TOML ({exc})") from None
    return NonholonomicSystem.from_urdf(path, constraints_from_spec(spec.get("constraint"), "constraint"))


def cmd_reproduce(args):
    from .reproduce import check_settings, reproduce, summary_table

    check_settings(args.h, args.T)
    print(f"geomech reproduce: Chaplygin sleigh (m = J = 1, a = 0), T = {args.T:g}, h = {args.h:g}, "
          f"methods: {', '.join(args.methods)}", file=sys.stderr)
    metrics = reproduce(args.out, h=args.h, T=args.T, methods=args.methods, replay_method=args.replay_method,
                        replay=not args.no_replay, progress=_Progress(),
                        log=lambda msg: print(f"  {msg}", file=sys.stderr))
    print(summary_table(metrics))
    return 0


def cmd_simulate(args):
    from .control import OptimalControlProblem
    from .integrate import integrate
    from .io import write_json, write_trajectory

    system = _system(args)
    ocp = OptimalControlProblem(system)
    q0 = _floats(args.q0, "--q0")
    if (args.y0 is None) == (args.qdot0 is None):
        raise GeomechInputError("give the initial velocity once: --y0 (adapted coordinates) or --qdot0")
    velocity = dict(y=_floats(args.y0, "--y0")) if args.y0 is not None else dict(qdot=_floats(args.qdot0, "--qdot0"))
    p0 = _floats(args.p0, "--p0") if args.p0 else [0.0] * system.N
    if len(p0) != system.N:
        raise GeomechInputError(f"--p0 must have N = n + k = {system.N} numbers (p_q then p_y), got {len(p0)}")
    z0 = ocp.state(q0, **velocity, p_q=p0[:system.n], p_y=p0[system.n:])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trajectory = integrate(ocp, z0, args.T, args.h, args.method,
                           progress=lambda i, n: _Progress()(args.method, i, n) if i == n else None)
    files = write_trajectory(trajectory, out / "trajectory")
    metrics = dict(trajectory.metrics(), model=args.model, method=trajectory.method, T=args.T, h=args.h,
                   z0=z0.tolist())
    files.append(write_json(out / "metrics.json", metrics))
    if not args.no_replay:
        from .viz import replay_html

        files.append(replay_html(system, trajectory, out / "replay.html"))
    for key in ("max_abs_phi_d", "max_abs_energy_error", "newton_iterations_mean", "seconds"):
        print(f"{key:<24} {metrics[key]:.3e}")
    for f in files:
        print(f"wrote {f}")
    return 0


def cmd_solve(args):
    from .problem import solve_problem, summary

    result = solve_problem(args.problem, args.out, replay=not args.no_replay)
    print(summary(result))
    return 0 if result.success else 1


def build_parser():
    from . import __version__, integrators
    from .reproduce import PAPER_METHODS

    parser = _Parser(prog="geomech", description="Optimal control of nonholonomic systems with geometric integrators.")
    parser.add_argument("--version", action="version", version=f"geomech {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    methods = integrators.available()

    p = sub.add_parser("reproduce", help="run the paper's experiment: figures, metrics.json and a replay",
                       description="Run the paper's Chaplygin sleigh experiment (IC (1,1,pi,0.05,0.05,0,1,0,0,0), "
                                   "m = J = 1) and write the four figures, metrics.json and sleigh.html into --out.")
    p.add_argument("--out", default="geomech-out", help="output folder (default ./geomech-out)")
    p.add_argument("--h", type=float, default=0.005, help="time step (default 0.005)")
    p.add_argument("--T", type=float, default=20.0, help="final time (default 20)")
    p.add_argument("--methods", nargs="+", default=list(PAPER_METHODS), choices=methods, metavar="METHOD",
                   help=f"methods to run (default: {' '.join(PAPER_METHODS)}); available: {', '.join(methods)}")
    p.add_argument("--replay-method", default="midpoint", choices=methods, metavar="METHOD",
                   help="method whose trajectory sleigh.html replays (default midpoint)")
    p.add_argument("--no-replay", action="store_true", help="do not write sleigh.html")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("simulate", help="integrate a model from a given state",
                       description="Integrate the PMP equations of a model from a given state with a given method; "
                                   "write trajectory.npz, trajectory.csv, metrics.json and replay.html into --out.")
    p.add_argument("--model", required=True, help="'sleigh', 'rolling-disk' or PATH.urdf (then --constraints)")
    p.add_argument("--constraints", help="TOML file with [[constraint]] tables (type = 'knife_edge' | 'rolling')")
    p.add_argument("--params", help="built-in model parameters, e.g. 'm=2,J=0.5,a=0.3' or 'm=1,r=0.5'")
    p.add_argument("--q0", required=True, help="initial configuration, comma-separated")
    p.add_argument("--y0", help="initial velocity in adapted coordinates (k numbers)")
    p.add_argument("--qdot0", help="initial velocity qdot (n numbers; must satisfy the constraints)")
    p.add_argument("--p0", help="initial costates p_q then p_y (N numbers; default zeros)")
    p.add_argument("--T", type=float, default=1.0, help="final time (default 1)")
    p.add_argument("--h", type=float, default=0.01, help="time step (default 0.01)")
    p.add_argument("--method", default="midpoint", choices=methods, metavar="METHOD",
                   help=f"integration method (default midpoint); available: {', '.join(methods)}")
    p.add_argument("--out", default="geomech-sim", help="output folder (default ./geomech-sim)")
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("solve", help="solve an optimal control problem file by shooting",
                       description="Solve the two-point problem of PROBLEM.toml by shooting; write the trajectory, "
                                   "the control, a plot and a replay into --out.")
    p.add_argument("problem", help="problem file (TOML), e.g. examples/park.toml")
    p.add_argument("--out", default="geomech-solve", help="output folder (default ./geomech-solve)")
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.set_defaults(func=cmd_solve)
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except GeomechInputError as exc:
        print(f"geomech: error: {exc}".replace("\n", " "), file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"geomech: error: {exc}".replace("\n", " "), file=sys.stderr)
        return 2
    except SolverError as exc:
        print(f"geomech: solver failed: {exc}".replace("\n", " "), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("geomech: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
