"""The paper's experiment (sleigh, h = 0.005, T = 20, 4000 steps): each implicit method's whole
run by the compiled path, against scipy's DOP853 (rtol = atol = 1e-10) on a plain numpy
right-hand side of the same vector field, and against the same method stepped by the Python
loop that calls casadi once per Newton iteration.

Targets: compiled >= 10x faster than DOP853 and >= 20x faster than the Python loop; <= 2 us per
implicit step. Run: ``python bench/paper_experiment.py`` (writes ``bench/paper_experiment.png``).
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.integrate import solve_ivp

from common import (
    HERE,
    IMPLICIT,
    PAPER_H,
    PAPER_T,
    PAPER_Z0,
    best_time,
    integrate_python,
    machine,
    paper_problem,
    pyplot,
    save_figure,
    sleigh_rhs,
    table,
    us,
)

from geomech import compiled


def main(quick: bool = False):
    ocp = paper_problem()
    T = 2.0 if quick else PAPER_T
    steps = int(round(T / PAPER_H))
    print(machine())
    print(f"sleigh, h = {PAPER_H}, T = {T}: {steps} steps\n")
    t_dop, sol = best_time(
        lambda: solve_ivp(sleigh_rhs, (0, T), PAPER_Z0, method="DOP853", rtol=1e-10, atol=1e-10), repeat=5
    )
    print(
        f"scipy DOP853 (rtol = atol = 1e-10, numpy rhs): {t_dop * 1e3:.1f} ms, {sol.nfev} evaluations, "
        f"{sol.t.size - 1} steps\n"
    )
    rows, results = [], {}
    for name in IMPLICIT + ["rk4"]:
        compiled.integrate_compiled(ocp, PAPER_Z0, T, PAPER_H, name)  # compile (or load from the cache)
        t_c, run = best_time(lambda: compiled.integrate_compiled(ocp, PAPER_Z0, T, PAPER_H, name), repeat=25)
        t_p, ref = best_time(lambda: integrate_python(ocp, PAPER_Z0, T, PAPER_H, name), repeat=1)
        diff = np.abs(run.z - ref.z).max() / np.abs(ref.z).max()
        err = np.abs(run.z[-1] - sol.y[:, -1]).max()
        results[name] = (t_c, t_p)
        rows.append(
            [
                name,
                f"{t_c * 1e3:.2f}",
                us(t_c, steps),
                f"{run.newton_iterations.mean():.2f}",
                f"{t_dop / t_c:.1f}x",
                f"{t_p * 1e3:.0f}",
                f"{t_p / t_c:.0f}x",
                f"{diff:.1e}",
                f"{err:.1e}",
            ]
        )
    print(
        table(
            [
                "method",
                "compiled ms",
                "us/step",
                "iter/step",
                "vs DOP853",
                "python ms",
                "vs python",
                "|compiled - python|",
                "|z(T) - DOP853|",
            ],
            rows,
        )
    )
    ok = all(
        t_dop / t_c >= 10 and t_p / t_c >= 20 and t_c / steps <= 2e-6
        for name, (t_c, t_p) in results.items()
        if name in IMPLICIT
    )
    print(
        f"\ntargets (>= 10x DOP853, >= 20x python, <= 2 us/step) for {', '.join(IMPLICIT)}: "
        f"{'met' if ok else 'NOT met'}"
    )
    _figure(results, t_dop, steps)
    return ok


def _figure(results, t_dop, steps):
    plt = pyplot()
    names = list(results)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.bar(x - 0.2, [results[n][0] * 1e3 for n in names], 0.4, label="geomech compiled")
    ax.bar(x + 0.2, [results[n][1] * 1e3 for n in names], 0.4, label="geomech Python loop")
    ax.axhline(t_dop * 1e3, color="k", ls="--", label="scipy DOP853, tol 1e-10")
    ax.axhline(t_dop * 1e3 / 10, color="k", ls=":", label="DOP853 / 10 (target)")
    ax.set_yscale("log")
    ax.set_xticks(x, names)
    ax.set_ylabel(f"whole run, {steps} steps [ms]")
    ax.set_title("The paper's experiment: sleigh, h = 0.005, T = 20")
    ax.legend(fontsize=8)
    save_figure(fig, HERE / "paper_experiment.png")


if __name__ == "__main__":
    sys.exit(0 if main(quick="--quick" in sys.argv) else 1)
