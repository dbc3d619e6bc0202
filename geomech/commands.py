"""The bodies of the command line's ``reproduce``, ``simulate`` and ``solve`` (:mod:`geomech.cli`
parses the arguments, handles failures and exit codes): a model and numbers read from the
arguments (``--model``, ``--constraints``, ``--lock``, angles and multiples of pi), the inputs of a
forced simulation (``--u``, ``--u-csv``), and each command's run into its output folder."""

from __future__ import annotations

import sys
from pathlib import Path

from .checks import positive_real
from .cli import _Progress
from .errors import GeomechInputError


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
            raise GeomechInputError(
                f"{flag} must be numbers separated by commas or spaces (or multiples of pi "
                f"such as pi/2), got {item!r} in {text!r}"
            ) from None
        if value != value or value in (float("inf"), float("-inf")):
            raise GeomechInputError(f"{flag} must be finite numbers, got {item!r}")
        out.append(value)
    return out


def _one_number(text, what):
    try:
        return _numbers(text, what, size=1)[0]
    except GeomechInputError:
        raise GeomechInputError(
            f"{what} must be a finite number (or a multiple of pi such as pi/2), got {text.strip()!r}"
        ) from None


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
    return _assignments(
        filter(None, (text or "").split(",")), "--params", "KEY=VALUE items separated by commas", lambda key: key
    )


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
        used = [
            flag
            for flag, value in (("--root", args.root), ("--package-dir", args.package_dir), ("--lock", args.lock))
            if value
        ]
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
        raise GeomechInputError(
            f"--model must be {' or '.join(repr(m) for m in MODELS)} or a path to a .urdf file, got {args.model!r}"
        )
    if not args.constraints:
        raise GeomechInputError("--constraints FILE.toml is required with a URDF model ([[constraint]] tables)")
    if params:
        raise GeomechInputError("--params applies to the built-in models only")
    spec = read_toml(args.constraints, "--constraints", "constraints file")
    unknown = sorted(set(spec) - {"constraint", "actuator", "limits"})
    if unknown:
        raise GeomechInputError(
            f"--constraints: {args.constraints}: unknown field {unknown[0]!r}; "
            "the file holds [[constraint]] tables and, optionally, [[actuator]] tables and limits"
        )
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
    print(
        f"geomech reproduce: Chaplygin sleigh (m = J = 1, a = 0), T = {args.T:g}, h = {args.h:g}, "
        f"methods: {', '.join(methods_to_run(args.methods, args.replay_method))}",
        file=sys.stderr,
    )
    progress = _Progress()
    metrics = reproduce(
        args.out,
        h=args.h,
        T=args.T,
        methods=args.methods,
        replay_method=args.replay_method,
        replay=not args.no_replay,
        progress=progress,
        log=progress.log,
    )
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
        raise GeomechInputError(
            f"--u-csv {path}: {len(rows)} rows of inputs, the grid of --T, --h has {steps} "
            "steps (one row per step, the input held over it)"
        )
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
        raise GeomechInputError(
            "--p0 is for the optimal control (PMP) equations; with inputs (--u, --u-csv) "
            "simulate integrates Hamel's equations under them, without costates"
        )
    system = _system(args)
    if forced and not system.actuators:
        where = (
            f"the built-in model '{args.model}' has none"
            if args.constraints is None
            else f"{args.constraints} has no [[actuator]] tables"
        )
        flag = "--u" if args.u is not None else "--u-csv"
        raise GeomechInputError(
            f"{flag} needs actuators (inputs in N and N m), and {where}: give a URDF model "
            "and, in its --constraints file, one [[actuator]] table per input (type = "
            "'joint_torque' with joint, or 'frame_force' with frame and axis; optional limit)"
        )
    if (args.y0 is None) == (args.qdot0 is None):
        raise GeomechInputError("give the initial velocity once: --y0 (adapted coordinates) or --qdot0")
    ocp = OptimalControlProblem(system)
    q0 = configuration(system, _numbers(args.q0, "--q0"), "--q0")
    velocity = (
        dict(y=_numbers(args.y0, "--y0", size=system.k))
        if args.y0 is not None
        else dict(qdot=_numbers(args.qdot0, "--qdot0", size=system.nv))
    )
    p0 = _numbers(args.p0, "--p0", size=system.N) if args.p0 else [0.0] * system.N
    z0 = ocp.state(q0, **velocity, p_q=p0[: system.nv], p_y=p0[system.nv :])
    try:
        steps = time_grid(args.T, args.h, state_size=system.nq + system.k if forced else z0.size).size - 1
    except GeomechInputError as error:
        raise GeomechInputError(f"--T, --h: {error}") from None
    if forced:
        names = f" ({', '.join(system.input_names)})"
        u = (
            _numbers(args.u, f"--u{names}", size=system.m)
            if args.u is not None
            else _input_rows(args.u_csv, steps, system)
        )
        x0 = z0[: system.nq + system.k]
        v0 = velocity["qdot"] if args.qdot0 is not None else system.basis(x0[: system.nq]) @ x0[system.nq :]
    progress = _Progress()
    with OutputFolder(args.out, "simulate") as folder:
        progress(args.method, 0, steps)
        if forced:
            trajectory = simulate(
                system,
                x0[: system.nq],
                v0,
                args.T,
                args.h,
                args.method,
                u=u,
                progress=lambda i, n: progress(args.method, i, n),
                backend=args.backend,
            )
        else:
            trajectory = integrate(
                ocp,
                z0,
                args.T,
                args.h,
                args.method,
                backend=args.backend,
                progress=lambda i, n: progress(args.method, i, n),
            )
        write_trajectory(trajectory, folder.file("trajectory.npz").with_suffix(""))
        metrics = dict(
            trajectory.metrics(),
            model=args.model,
            method=trajectory.method,
            T=args.T,
            h=args.h,
            nq=system.nq,
            z0=(x0 if forced else z0).tolist(),
            outputs={},
        )
        if forced:  # bounds are reported, never enforced: the inputs were applied as given
            violations = [{"bound": b.describe(), "amount": amount} for b, amount in trajectory.bound_violations()[0]]
            metrics.update(
                equations="forced (Hamel's equations under the inputs)",
                inputs=list(system.input_names),
                u=args.u_csv if args.u is None else u,
                work=float(trajectory.work()[-1]),
                limits=system.limits.describe(),
                bound_violations=violations,
            )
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
