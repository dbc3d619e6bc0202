"""Scaling in the size of the robot: ``gm.models.trailer_chain(N)`` (a sleigh pulling N knife-edge
trailers, ``n = 3 + N``, ``k = 2``) for N = 0..27; the cost per step of the compiled midpoint
method (the chord iteration, h = 0.005) against ``n``, with a least-squares fit of the exponent.
Target: growth no worse than ``n^3``. Run ``python bench/scaling.py`` (writes ``bench/scaling.png``).

The first run compiles one C library per N (the largest take minutes with gcc -O2); they are
cached (``$GEOMECH_CACHE``), so later runs only measure.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from common import HERE, PAPER_H, best_time, machine, pyplot, save_figure, table

import geomech as gm
from geomech import compiled
from geomech.trailers import trailer_chain

SIZES = [0, 1, 2, 4, 7, 12, 19, 27]
STEPS = 400


def initial_state(ocp):
    """The paper's initial condition, the trailers aligned behind the tractor and at rest."""
    z0 = np.zeros(2 * ocp.N)
    z0[:3] = [1.0, 1.0, np.pi]
    z0[ocp.n : ocp.n + 2] = [0.05, 0.05]
    z0[ocp.N + 1] = 1.0  # p_y
    return z0


def main(quick=False):
    sizes = [N for N in SIZES if N <= 12] if quick else SIZES
    print(machine())
    print(f"trailer_chain(N), midpoint (compiled, chord), h = {PAPER_H}, {STEPS} steps\n")
    rows, ns, costs = [], [], []
    for N in sizes:
        t0 = time.perf_counter()
        ocp = gm.OptimalControlProblem(trailer_chain(N))
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        method = compiled.compiled_method(ocp, gm.integrators.get("midpoint"), "chord")
        t_compile = time.perf_counter() - t0
        z0 = initial_state(ocp)
        seconds, run = best_time(
            lambda: compiled.integrate_compiled(ocp, z0, STEPS * PAPER_H, PAPER_H, "midpoint"), repeat=5, budget=10.0
        )
        n, cost = ocp.n, seconds / STEPS
        ns.append(n)
        costs.append(cost)
        its = run.newton_iterations.mean()
        rows.append(
            [
                N,
                n,
                ocp.N,
                f"{t_build:.1f}",
                f"{t_compile:.1f}{'' if method.compiled_now else ' (cached)'}",
                f"{cost * 1e6:.2f}",
                f"{its:.2f}",
                f"{cost / its * 1e6:.2f}",
                f"{cost / costs[0]:.0f}",
                f"{(n / ns[0]) ** 3:.0f}",
            ]
        )
        print(
            table(
                [
                    "N",
                    "n",
                    "dim D",
                    "build s",
                    "compile s",
                    "us/step",
                    "iter/step",
                    "us/iteration",
                    "cost / cost(N=0)",
                    "(n / 3)^3",
                ],
                rows[-1:],
            ).splitlines()[-1],
            flush=True,
        )
    ns, costs = np.array(ns, float), np.array(costs)
    slope = np.polyfit(np.log(ns), np.log(costs), 1)[0]
    upper = ns >= np.median(ns)
    slope_upper = np.polyfit(np.log(ns[upper]), np.log(costs[upper]), 1)[0] if upper.sum() >= 2 else float("nan")
    end_to_end = np.log(costs[-1] / costs[0]) / np.log(ns[-1] / ns[0])
    print()
    print(
        table(
            [
                "N",
                "n",
                "dim D",
                "build s",
                "compile s",
                "us/step",
                "iter/step",
                "us/iteration",
                "cost / cost(N=0)",
                "(n / 3)^3",
            ],
            rows,
        )
    )
    print(
        f"\nfitted exponent of cost per step against n: {slope:.2f} (all N), {slope_upper:.2f} (n >= {np.median(ns):g}), "
        f"end to end {end_to_end:.2f}"
    )
    ok = slope <= 3.0 and end_to_end <= 3.0
    print(f"target (grows no worse than n^3): {'met' if ok else 'NOT met'}")
    _figure(ns, costs, slope)
    return ok


def _figure(ns, costs, slope):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.loglog(ns, costs * 1e6, "o-", label=f"compiled midpoint (fit: n^{slope:.2f})")
    ax.loglog(ns, costs[0] * 1e6 * (ns / ns[0]) ** 3, "k--", label="n^3 from N = 0")
    ax.loglog(ns, costs[0] * 1e6 * (ns / ns[0]) ** 2, "k:", label="n^2 from N = 0")
    ax.set_xlabel("n = 3 + N (configuration dimension)")
    ax.set_ylabel("cost per step [us]")
    ax.set_title("Sleigh pulling N trailers, N = 0..27")
    ax.legend()
    save_figure(fig, HERE / "scaling.png")


if __name__ == "__main__":
    sys.exit(0 if main(quick="--quick" in sys.argv) else 1)
