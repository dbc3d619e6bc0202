"""Shared pieces of the benchmarks: the paper's problem, a plain numpy right-hand side, timing,
the machine's description and table printing. Benchmarks are not tests: they print ratios
against peers measured in the same run and write a figure next to this file."""

from __future__ import annotations

import datetime
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import geomech as gm  # noqa: E402

HERE = Path(__file__).resolve().parent
#: the paper's experiment (docs/math.md section 6): (x, y, th, z1, z2, p_x, p_y, p_th, p1, p2)
PAPER_Z0 = np.array([1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])
PAPER_T, PAPER_H = 20.0, 0.005
IMPLICIT = ["midpoint", "projected-midpoint", "stormer-verlet", "gauss2"]


def paper_problem():
    """The sleigh with m = J = 1, a = 0 and its optimal control problem (quadratic cost)."""
    return gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.0))


def sleigh_rhs(t, z):
    """The same Hamiltonian vector field, written by hand in numpy (m = J = 1, a = 0):
    H = 1/2 (p1^2 + p2^2) + p_th z1 + (p_x cos th + p_y sin th) z2."""
    x, y, th, z1, z2, px, py, pth, p1, p2 = z
    c, s = np.cos(th), np.sin(th)
    return np.array([c * z2, s * z2, z1, p1, p2, 0.0, 0.0, (px * s - py * c) * z2, -pth, -(px * c + py * s)])


def best_time(fn, repeat=5, budget=None):
    """Minimum wall time of ``fn()`` over ``repeat`` calls (fewer if ``budget`` seconds run out);
    returns ``(seconds, last result)``."""
    best, result, start = np.inf, None, time.perf_counter()
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
        if budget is not None and time.perf_counter() - start > budget:
            break
    return best, result


def machine() -> str:
    """One line: CPU, cores, load, versions, date."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import casadi
    import scipy

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"{cpu}, {os.cpu_count()} cores (load {load:.1f}), Python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, casadi {casadi.__version__}, "
        f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC"
    )


def table(headers, rows) -> str:
    """A plain-text table (also valid Markdown)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join(
        [line(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(r) for r in cells[1:]]
    )


def us(seconds, steps) -> str:
    return f"{seconds / steps * 1e6:.2f}"


def integrate_python(ocp, z0, T, h, method, **options):
    """The Python reference loop (one casadi call per Newton iteration), whatever the default of
    :func:`geomech.integrate` is."""
    return gm.integrate(ocp, z0, T, h, method, backend="python", **options)


def pyplot():
    """matplotlib's pyplot on the Agg backend (benchmarks write PNGs, no screen)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path):
    """Lay out ``fig`` and write it as a PNG at ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
