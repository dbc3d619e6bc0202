"""The paper's experiment (section VI.D): the Chaplygin sleigh's PMP equations integrated by
the retraction-based symplectic methods and by Runge-Kutta methods, with figures, metrics and
a meshcat replay."""

from __future__ import annotations

import platform

import numpy as np

from . import __version__, integrators
from .checks import positive_real
from .control import OptimalControlProblem
from .errors import SolverError
from .integrate import integrate, time_grid
from .io import OutputFolder, write_json
from .models import chaplygin_sleigh

#: the paper's initial condition (x, y, th, z1, z2, p_x, p_y, p_th, p_1, p_2)
PAPER_Z0 = (1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0)
#: the paper's five methods, plus the projected map R_{D,d}
PAPER_METHODS = ("midpoint", "stormer-verlet", "rk2", "rk4", "gauss2", "projected-midpoint")

FIGURES = {
    "fig1_phi_d_runge_kutta_vs_midpoint.png": (
        ("rk2", "rk4", "midpoint"),
        "phi_d",
        "Discrete constraint: explicit RK2, RK4 and the midpoint retraction method",
    ),
    "fig2_phi_d_symplectic.png": (
        ("midpoint", "stormer-verlet", "stormer-verlet-reversed"),
        "phi_d",
        "Discrete constraint: the symplectic retraction methods (and Stormer-Verlet in the other order)",
    ),
    "fig3_energy_midpoint_vs_rk4.png": (
        ("midpoint", "rk4"),
        "energy",
        "Hamiltonian error: midpoint retraction method and RK4",
    ),
    "fig4_energy_order4.png": (
        ("gauss2", "rk4"),
        "energy",
        "Hamiltonian error: order-4 symplectic (Gauss-Legendre 2) and RK4",
    ),
}


def _failure(name, error) -> dict:
    """What metrics.json records of a method that failed: its error text, and the step and time
    where the error gives them (:class:`NewtonConvergenceError` does)."""
    step, time = getattr(error, "step", None), getattr(error, "time", None)
    return {
        "method": name,
        "error": " ".join(str(error).split()),
        "type": type(error).__name__,
        "step": None if step is None else int(step),
        "time": None if time is None else float(time),
    }


def _failure_label(failure) -> str:
    where = "" if failure["step"] is None else f" at step {failure['step']} (t = {failure['time']:.6g})"
    return f"{failure['method']}: FAILED{where}"


def methods_to_run(methods=PAPER_METHODS, replay_method="midpoint") -> list:
    """The methods :func:`reproduce` runs: ``methods`` (once each, in order), then those the
    figures and the replay need that ``methods`` lacks. Unknown names raise here."""
    methods = list(dict.fromkeys(methods))
    for name in methods + [replay_method]:
        integrators.get(name)  # unknown names fail here, before any work
    needed = {m for fig in FIGURES.values() for m in fig[0]} | {replay_method}
    return methods + sorted(needed - set(methods))


def reproduce(
    out="geomech-out",
    h=0.005,
    T=20.0,
    methods=PAPER_METHODS,
    replay_method="midpoint",
    replay=True,
    progress=None,
    log=None,
    backend="compiled",
) -> dict:
    """Run the paper's experiment and write into ``out``: the four figures (PNG),
    ``metrics.json``, ``sleigh.html`` (a meshcat replay of ``replay_method``) and
    ``manifest.json``, published as a set (:class:`geomech.io.OutputFolder`: the folder is
    checked before any work, and holds this run's files only once the run is complete).

    A method that fails (a :class:`SolverError`, e.g. Newton not converging) does not stop the
    others: ``metrics["failures"]`` lists it (``method``, ``error``, ``type``, ``step``,
    ``time``), the figures mark its series as failed (a figure none of whose methods succeeded
    is skipped) and the replay is skipped if it was the replay method; ``metrics["outputs"]``
    says what was written or skipped. If every method fails nothing is published and ``out``
    is left as it was.

    ``progress(method, steps_done, steps_total)`` (called with 0 before each method) and
    ``log(message)`` are optional callbacks. Methods the figures need but ``methods`` lacks are
    run too. ``backend`` is that of :func:`geomech.integrate`; the default ``"compiled"`` runs
    every method on the compiled path (compiling first, a few seconds for the sleigh), so that
    the metrics, iteration counts included, do not depend on when a background compile ends.
    Returns the metrics dict, with the trajectories under ``"_runs"``.
    """
    run_list = methods_to_run(methods, replay_method)
    z0 = np.array(PAPER_Z0)
    steps = time_grid(T, h, state_size=z0.size).size - 1
    with OutputFolder(out, "reproduce") as folder:
        system = chaplygin_sleigh(m=1.0, J=1.0, a=0.0)
        ocp = OptimalControlProblem(system)
        runs, failures = {}, {}
        for name in run_list:
            if progress is not None:
                progress(name, 0, steps)
            callback = None if progress is None else (lambda i, n, name=name: progress(name, i, n))
            try:
                runs[name] = integrate(ocp, z0, T, h, name, progress=callback, backend=backend)
            except SolverError as error:
                failures[name] = _failure(name, error)
                if log:
                    log(f"{name} failed: {failures[name]['error']}")
        metrics = {
            "settings": {
                "model": "models/chaplygin_sleigh.urdf",
                "m": 1.0,
                "J": 1.0,
                "a": 0.0,
                "z0": list(PAPER_Z0),
                "z0_names": ["x", "y", "theta", "z1", "z2", "p_x", "p_y", "p_theta", "p_1", "p_2"],
                "T": T,
                "h": h,
                "steps": steps,
                "methods": run_list,
                "replay_method": replay_method,
            },
            "version": __version__,
            "machine": {"python": platform.python_version(), "platform": platform.platform()},
            "methods": {
                name: dict(
                    runs[name].metrics(),
                    order=integrators.get(name).order,
                    symplectic=integrators.get(name).symplectic,
                    implicit=integrators.get(name).implicit,
                )
                for name in run_list
                if name in runs
            },
            "failures": list(failures.values()),
            "outputs": {},
        }
        if not runs:
            metrics["_runs"] = runs
            return metrics
        from .viz.figures import series_figure

        for filename, (names, kind, title) in FIGURES.items():
            if not any(n in runs for n in names):
                metrics["outputs"][filename] = f"skipped: {', '.join(names)} failed"
                continue
            if kind == "phi_d":
                series = [(n, runs[n].phi_d(), 0) if n in runs else (_failure_label(failures[n]), [], 0) for n in names]
                ylabel = "|phi_d(q_k, q_k+1)|"
            else:  # H(z_0) - H(z_0) = 0 is left out
                series = [
                    (n, runs[n].energy_error()[1:], 1) if n in runs else (_failure_label(failures[n]), [], 1)
                    for n in names
                ]
                ylabel = "|H(z_k) - H(z_0)|"
            series_figure(folder.file(filename), series, ylabel, f"{title}\n(h = {h:g}, T = {T:g})")
            metrics["outputs"][filename] = "written"
        if not replay:
            metrics["outputs"]["sleigh.html"] = "skipped: --no-replay"
        elif replay_method not in runs:
            metrics["outputs"]["sleigh.html"] = f"skipped: the replay method {replay_method} failed"
        else:
            from .viz import replay_html

            try:
                replay_html(
                    system,
                    runs[replay_method],
                    folder.file("sleigh.html"),
                    title=f"Chaplygin sleigh, {replay_method}, h = {h:g}",
                )
                metrics["outputs"]["sleigh.html"] = "written"
            except Exception as error:  # a replay is a by-product: never lose the results over it
                metrics["outputs"]["sleigh.html"] = f"skipped: the replay failed ({type(error).__name__}: {error})"
        write_json(folder.file("metrics.json"), metrics)
        for path in folder.publish():
            if log:
                log(f"wrote {path}")
        for name, status in metrics["outputs"].items():
            if log and status.startswith("skipped"):
                log(f"{name} {status}")
    metrics["_runs"] = runs
    return metrics


def summary_table(metrics: dict) -> str:
    """The metrics as a fixed-width table, one row per method (a failed method: where it failed)."""
    header = (
        f"{'method':<26}{'order':>6}{'sympl.':>7}{'max|phi_d|':>12}{'final|phi_d|':>14}"
        f"{'max|H-H0|':>12}{'final|H-H0|':>13}{'Newton it':>10}{'seconds':>9}"
    )
    lines = [header, "-" * len(header)]
    failures = {failure["method"]: failure for failure in metrics.get("failures", [])}
    for name in metrics["settings"]["methods"]:
        if name in failures:
            integrator = integrators.get(name)
            lines.append(
                f"{name:<26}{integrator.order:>6}{'yes' if integrator.symplectic else 'no':>7}  "
                + _failure_label(failures[name]).split(": ", 1)[1]
            )
            continue
        m = metrics["methods"][name]
        lines.append(
            f"{name:<26}{m['order']:>6}{'yes' if m['symplectic'] else 'no':>7}"
            f"{m['max_abs_phi_d']:>12.2e}{m['final_abs_phi_d']:>14.2e}"
            f"{m['max_abs_energy_error']:>12.2e}{m['final_abs_energy_error']:>13.2e}"
            f"{m['newton_iterations_mean']:>10.2f}{m['seconds']:>9.2f}"
        )
    return "\n".join(lines)


def check_settings(h, T):
    """The step ``--h`` and horizon ``--T`` of ``geomech reproduce``: finite numbers > 0."""
    for name, value in (("--h", h), ("--T", T)):
        positive_real(value, name)
