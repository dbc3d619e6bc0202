"""Shooting against the direct method it is checked against: the maneuvers of
tests/test_shooting.py (sleigh m = J = 1, a = 0; rolling disk m = 1, r = 0.5; at rest at both
ends), plus the U-turn of the sleigh on SE(2) and the offset sleigh (a = 0.3) parking in T = 20
from the direct method's costates.

- ``direct``: Hermite-Simpson collocation, 80 intervals, IPOPT (``geomech.direct``), from the
  tests' guesses; its cost is exact to ~1e-7 here.
- ``shoot``: ``gm.shoot(bvp, "midpoint", h=0.05)`` from ``p0 = 0`` (the tests' setting), the
  compiled flow loaded (``backend="compiled"``, compiled before timing): each evaluation of the
  residual is one C call per segment that runs the steps and chains their Jacobians.
- ``python``: the same solve on the Python step Jacobians (``backend="python"``), one run.
- The offset park is solved as in the tests, from ``p0="direct"`` at ``h = 0.1``: its shooting
  time includes that coarse trapezoidal solve (40 intervals), and the direct method, for which
  no straight-line guess works here, starts from the coarse solution (not timed). It is not a
  maneuver of the 5x target (the tests compare the five others with the direct method).
- ``gap``: ``J_shoot / J_direct - 1``, the midpoint method's O(h^2) discretisation error;
  ``Richardson`` the relative difference of ``(4 J(h/2) - J(h)) / 3`` from the direct cost.
  The same optimum to the discretisation error is the test's accuracy criterion.

Target: every maneuver at least 5x faster than the direct method, the park in <= 50 ms.
Times are the fastest of ``REPEAT`` runs.

Run: ``python bench/shooting.py`` (writes ``bench/shooting.png``; ``--quick``: three maneuvers,
no Python runs).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from common import HERE, best_time, machine, pyplot, save_figure, table

import geomech as gm
from geomech.direct import initial_costates, solve_bvp_direct, solve_direct
from geomech.shooting import BoundaryValueProblem, shoot

H, INTERVALS, REPEAT = 0.05, 80, 5


def turning_guess(T):
    """The tests' direct-method guess for a sideways move (the straight line is a critical point
    of the constraint violation there)."""

    def guess(t):
        s = t / T
        return (
            [0.0, s, math.sin(math.pi * s)],
            [math.pi / T * math.cos(math.pi * s), math.sin(math.pi * s)],
            [0.0, 0.0],
        )

    return guess


def maneuvers():
    """name -> (bvp, guess for the direct method, p0, on R^n)"""
    sleigh = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.0))
    planar = gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.0, root="planar")
    se2 = gm.OptimalControlProblem(planar)
    disk = gm.OptimalControlProblem(gm.models.rolling_disk(m=1.0, r=0.5))
    offset = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(a=0.3))
    rest = np.zeros(2)
    out = {
        "forward": (BoundaryValueProblem(sleigh, np.zeros(5), [2.0, 0, 0, 0, 0], 2.0), None, None, True),
        "park": (BoundaryValueProblem(sleigh, np.zeros(5), [0, 1.0, 0, 0, 0], 4.0), turning_guess(4.0), None, True),
        "u-turn": (BoundaryValueProblem(sleigh, np.zeros(5), [0, 1.0, math.pi, 0, 0], 4.0), None, None, True),
        "rotate": (BoundaryValueProblem(sleigh, np.zeros(5), [0, 0, math.pi / 2, 0, 0], 1.0), None, None, True),
        "disk-turn": (
            BoundaryValueProblem(disk, np.zeros(6), [1.0, 1.0, math.pi / 2, math.pi, 0, 0], 2.0),
            None,
            None,
            True,
        ),
        "u-turn SE(2)": (
            BoundaryValueProblem(
                se2, (planar.configuration([0, 0, 0]), rest), (planar.configuration([0, 1.0, math.pi]), rest), 4.0
            ),
            None,
            None,
            False,
        ),
        "offset park T=20": (
            BoundaryValueProblem(offset, np.zeros(5), [0, 2.0, 0, 0, 0], 20.0),
            "coarse",
            "direct",
            True,
        ),
    }
    return out


def coarse_guess(bvp):
    """For the offset park (no straight-line guess works): the coarse trapezoidal solution of
    ``p0="direct"`` (:func:`geomech.direct.initial_costates`), interpolated."""
    _, coarse = initial_costates(bvp)
    assert coarse.success, coarse.message

    def guess(t):
        return tuple(
            np.array([np.interp(t, coarse.t, column) for column in np.atleast_2d(a.T)])
            for a in (coarse.q, coarse.y, coarse.u)
        )

    return guess


def direct_solve(bvp, guess, vector_space):
    if vector_space:
        ocp = bvp.ocp
        return solve_direct(
            ocp.dynamics_fn,
            ocp.cost_fn,
            bvp.start,
            bvp.goal,
            bvp.T,
            INTERVALS,
            "hermite-simpson",
            guess=guess,
            ipopt_options={"print_level": 0},
        )
    return solve_bvp_direct(bvp, INTERVALS, "hermite-simpson", guess=guess, ipopt_options={"print_level": 0})


def main(quick=False):
    print(machine())
    rows, names, times = [], [], []
    chosen = list(maneuvers().items())
    if quick:
        chosen = chosen[:3]
    for name, (bvp, guess, p0, vector_space) in chosen:
        h = 0.1 if name.startswith("offset") else H
        if guess == "coarse":
            guess = coarse_guess(bvp)
        direct_seconds, direct = best_time(lambda: direct_solve(bvp, guess, vector_space), repeat=3)
        assert direct.success, (name, direct.message)
        shoot(bvp, h=h, p0=p0, backend="compiled")  # compiles the flow (not timed)
        shoot(bvp, h=h / 2, p0=p0, backend="compiled")
        shoot_seconds, result = best_time(lambda: shoot(bvp, h=h, p0=p0, backend="compiled"), repeat=REPEAT)
        fine = shoot(bvp, h=h / 2, p0=p0, backend="compiled")
        assert result.success and fine.success, (name, result.message, fine.message)
        python = float("nan")
        if not quick:
            python, slow = best_time(lambda: shoot(bvp, h=h, p0=p0, backend="python"), repeat=1)
            assert abs(slow.cost - result.cost) < 1e-9 * result.cost, (name, slow.cost, result.cost)
        richardson = (4 * fine.cost - result.cost) / 3
        rows.append(
            [
                name,
                f"{h:g}",
                f"{direct_seconds * 1e3:.1f}",
                f"{shoot_seconds * 1e3:.1f}",
                f"{direct_seconds / shoot_seconds:.1f}x",
                f"{python * 1e3:.0f}",
                result.iterations,
                f"{direct.cost:.7f}",
                f"{result.cost:.7f}",
                f"{result.cost / direct.cost - 1:.1e}",
                f"{abs(richardson / direct.cost - 1):.1e}",
            ]
        )
        names.append(name)
        times.append((direct_seconds, shoot_seconds, python))
        print(
            table(
                [
                    "maneuver",
                    "h",
                    "direct ms",
                    "shoot ms",
                    "direct / shoot",
                    "python ms",
                    "LM its",
                    "J direct",
                    "J shoot",
                    "gap",
                    "Richardson",
                ],
                rows[-1:],
            ),
            flush=True,
        )
    print()
    print(
        table(
            [
                "maneuver",
                "h",
                "direct ms",
                "shoot ms",
                "direct / shoot",
                "python ms",
                "LM its",
                "J direct",
                "J shoot",
                "gap",
                "Richardson",
            ],
            rows,
        )
    )
    worst = min(d / s for (d, s, _), name in zip(times, names) if not name.startswith("offset"))
    print(f"\nslowest ratio direct / shoot: {worst:.1f}x (target >= 5x)")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(len(names))
    T = np.array(times)
    ax.bar(x - 0.27, T[:, 0] * 1e3, 0.27, label="direct (Hermite-Simpson, 80 intervals, IPOPT)")
    ax.bar(x, T[:, 1] * 1e3, 0.27, label="shooting, compiled flow")
    if not quick:
        ax.bar(x + 0.27, T[:, 2] * 1e3, 0.27, label="shooting, Python step Jacobians")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=20)
    ax.set_ylabel("ms per maneuver")
    ax.set_title("Shooting (midpoint) vs the direct method")
    ax.legend(fontsize=8)
    save_figure(fig, HERE / "shooting.png")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
