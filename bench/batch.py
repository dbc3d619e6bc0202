"""Batches: ``integrate_batch`` on 1000 initial conditions of the paper's experiment (sleigh,
h = 0.005, T = 20, 4000 steps each), on one and on both cores, checked equal to 1000 separate
runs. Target: <= 5 us per step per trajectory using both cores. Run ``python bench/batch.py``
(writes ``bench/batch.png``).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from common import HERE, IMPLICIT, PAPER_H, PAPER_T, PAPER_Z0, machine, paper_problem, pyplot, save_figure, table

import geomech as gm
from geomech import compiled


def main(quick=False):
    ocp = paper_problem()
    B = 100 if quick else 1000
    T = PAPER_T
    steps = int(round(T / PAPER_H))
    rng = np.random.default_rng(0)
    Z0 = PAPER_Z0 + 0.01 * rng.standard_normal((B, PAPER_Z0.size))
    print(machine())
    print(f"{B} initial conditions (the paper's, perturbed by 1e-2), h = {PAPER_H}, T = {T}: {steps} steps each\n")
    rows, per_step = [], {}
    for name in IMPLICIT:
        compiled.integrate_compiled(ocp, PAPER_Z0, 0.1, PAPER_H, name)  # compile once
        times = {}
        for threads in (1, 2):
            t0 = time.perf_counter()
            runs = gm.integrate_batch(ocp, Z0, T, PAPER_H, name, threads=threads)
            times[threads] = time.perf_counter() - t0
        t0 = time.perf_counter()
        equal = all(
            np.array_equal(run.z, compiled.integrate_compiled(ocp, Z0[b], T, PAPER_H, name).z)
            for b, run in enumerate(runs)
        )
        t_separate = time.perf_counter() - t0
        del runs
        per_step[name] = {th: t / (B * steps) for th, t in times.items()}
        rows.append(
            [
                name,
                f"{times[1]:.2f}",
                f"{times[2]:.2f}",
                f"{times[1] / times[2]:.2f}x",
                f"{per_step[name][2] * 1e6:.2f}",
                f"{t_separate:.2f}",
                "yes" if equal else "NO",
            ]
        )
    print(
        table(
            [
                "method",
                "1 thread s",
                "2 threads s",
                "speed-up",
                "us/step/trajectory (2 threads)",
                f"{B} separate runs s",
                "equal to separate runs",
            ],
            rows,
        )
    )
    ok = all(v[2] <= 5e-6 for v in per_step.values()) and all(r[-1] == "yes" for r in rows)
    print(f"\ntarget (<= 5 us per step per trajectory on both cores, equal results): {'met' if ok else 'NOT met'}")
    _figure(per_step)
    return ok


def _figure(per_step):
    plt = pyplot()
    names = list(per_step)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.bar(x - 0.2, [per_step[n][1] * 1e6 for n in names], 0.4, label="1 thread")
    ax.bar(x + 0.2, [per_step[n][2] * 1e6 for n in names], 0.4, label="2 threads")
    ax.axhline(5.0, color="k", ls="--", label="target 5 us")
    ax.set_xticks(x, names)
    ax.set_ylabel("us per step per trajectory")
    ax.set_title("integrate_batch: 1000 sleighs, 4000 steps each")
    ax.legend()
    save_figure(fig, HERE / "batch.png")


if __name__ == "__main__":
    sys.exit(0 if main(quick="--quick" in sys.argv) else 1)
