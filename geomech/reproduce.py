"""The paper's experiment (section VI.D): the Chaplygin sleigh's PMP equations integrated by
the retraction-based symplectic methods and by Runge-Kutta methods, with figures, metrics and
a meshcat replay."""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

from . import __version__, integrators
from .control import OptimalControlProblem
from .errors import GeomechInputError
from .integrate import integrate
from .io import write_json
from .models import chaplygin_sleigh

#: the paper's initial condition (x, y, th, z1, z2, p_x, p_y, p_th, p_1, p_2)
PAPER_Z0 = (1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0)
#: the paper's five methods, plus the projected map R_{D,d}
PAPER_METHODS = ("midpoint", "stormer-verlet", "rk2", "rk4", "gauss2", "projected-midpoint")

FIGURES = {
    "fig1_phi_d_runge_kutta_vs_midpoint.png": (
        ("rk2", "rk4", "midpoint"), "phi_d",
        "Discrete constraint: explicit RK2, RK4 and the midpoint retraction method"),
    "fig2_phi_d_symplectic.png": (
        ("midpoint", "stormer-verlet", "stormer-verlet-reversed"), "phi_d",
        "Discrete constraint: the symplectic retraction methods (and Stormer-Verlet in the other order)"),
    "fig3_energy_midpoint_vs_rk4.png": (
        ("midpoint", "rk4"), "energy", "Hamiltonian error: midpoint retraction method and RK4"),
    "fig4_energy_order4.png": (
        ("gauss2", "rk4"), "energy", "Hamiltonian error: order-4 symplectic (Gauss-Legendre 2) and RK4"),
}


def reproduce(out="geomech-out", h=0.005, T=20.0, methods=PAPER_METHODS, replay_method="midpoint",
              replay=True, progress=None, log=None) -> dict:
    """Run the paper's experiment and write into ``out``: the four figures (PNG),
    ``metrics.json`` and ``sleigh.html`` (a meshcat replay of ``replay_method``).

    ``progress(method, steps_done, steps_total)`` and ``log(message)`` are optional callbacks.
    Methods the figures need but ``methods`` lacks are run too. Returns the metrics dict.
    """
    out = Path(out)
    methods = list(dict.fromkeys(methods))
    for name in methods + [replay_method]:
        integrators.get(name)  # unknown names fail here, before any work
    needed = {m for fig in FIGURES.values() for m in fig[0]} | {replay_method}
    run_list = methods + sorted(needed - set(methods))
    out.mkdir(parents=True, exist_ok=True)
    system = chaplygin_sleigh(m=1.0, J=1.0, a=0.0)
    ocp = OptimalControlProblem(system)
    z0 = np.array(PAPER_Z0)
    runs = {}
    for name in run_list:
        callback = None if progress is None else (lambda i, n, name=name: progress(name, i, n))
        runs[name] = integrate(ocp, z0, T, h, name, progress=callback)
    metrics = {
        "settings": {"model": "models/chaplygin_sleigh.urdf", "m": 1.0, "J": 1.0, "a": 0.0,
                     "z0": list(PAPER_Z0), "z0_names": ["x", "y", "theta", "z1", "z2", "p_x", "p_y",
                                                        "p_theta", "p_1", "p_2"],
                     "T": T, "h": h, "steps": runs[run_list[0]].steps, "methods": run_list,
                     "replay_method": replay_method},
        "version": __version__,
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
        "methods": {name: dict(runs[name].metrics(), order=integrators.get(name).order,
                               symplectic=integrators.get(name).symplectic,
                               implicit=integrators.get(name).implicit) for name in run_list},
    }
    from .viz.figures import series_figure

    for filename, (names, kind, title) in FIGURES.items():
        if kind == "phi_d":
            series = [(n, runs[n].phi_d(), 0) for n in names]
            ylabel = "|phi_d(q_k, q_k+1)|"
        else:  # H(z_0) - H(z_0) = 0 is left out
            series = [(n, runs[n].energy_error()[1:], 1) for n in names]
            ylabel = "|H(z_k) - H(z_0)|"
        series_figure(out / filename, series, ylabel, f"{title}\n(h = {h:g}, T = {T:g})")
        if log:
            log(f"wrote {out / filename}")
    write_json(out / "metrics.json", metrics)
    if log:
        log(f"wrote {out / 'metrics.json'}")
    if replay:
        from .viz import replay_html

        replay_html(system, runs[replay_method], out / "sleigh.html",
                    title=f"Chaplygin sleigh, {replay_method}, h = {h:g}")
        if log:
            log(f"wrote {out / 'sleigh.html'}")
    metrics["_runs"] = runs
    return metrics


def summary_table(metrics: dict) -> str:
    """The metrics as a fixed-width table, one row per method."""
    header = (f"{'method':<26}{'order':>6}{'sympl.':>7}{'max|phi_d|':>12}{'final|phi_d|':>14}"
              f"{'max|H-H0|':>12}{'final|H-H0|':>13}{'Newton it':>10}{'seconds':>9}")
    lines = [header, "-" * len(header)]
    for name, m in metrics["methods"].items():
        lines.append(f"{name:<26}{m['order']:>6}{'yes' if m['symplectic'] else 'no':>7}"
                     f"{m['max_abs_phi_d']:>12.2e}{m['final_abs_phi_d']:>14.2e}"
                     f"{m['max_abs_energy_error']:>12.2e}{m['final_abs_energy_error']:>13.2e}"
                     f"{m['newton_iterations_mean']:>10.2f}{m['seconds']:>9.2f}")
    return "\n".join(lines)


def check_settings(h, T):
    for name, value in (("--h", h), ("--T", T)):
        if not np.isfinite(value) or value <= 0:
            raise GeomechInputError(f"{name} must be a positive number, got {value}")
