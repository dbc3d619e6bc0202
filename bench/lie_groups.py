"""Lie-group configuration spaces: the cost of a compiled step on SE(2) against R^3.

The paper's experiment (sleigh, m = J = 1, a = 0, T = 20, h = 0.005, 4000 steps) run on the
sleigh with revolute x, y, theta joints (Q = R^3) and on the same body with a planar root
(Q = SE(2)), with the compiled midpoint, projected-midpoint and Stormer-Verlet methods; and the
diff-drive cart (SE(2) x SO(2)^2). Prints microseconds per step, the SE(2) / R^3 ratio, the size
of each method's residual (casadi nodes) and the discrete constraint. Run from the repository
root: ``python bench/lie_groups.py`` (``--quick``: fewer repeats). The R^3 and SE(2) runs of a
method alternate, 25 times each, and the fastest of each is kept: both see the same load.
"""

from __future__ import annotations

import argparse

import numpy as np

from common import PAPER_H, PAPER_T, PAPER_Z0, best_time, gm, machine, table, us

METHODS = ["midpoint", "projected-midpoint", "stormer-verlet"]


def paper_state(ocp, planar):
    """The paper's initial state on R^3 or SE(2) (the costate of the body-frame velocity is
    R(th)^T (p_x, p_y), p_th)."""
    x, y, th, z1, z2, px, py, pth, p1, p2 = PAPER_Z0
    if not planar:
        return PAPER_Z0
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    mu = np.concatenate([R.T @ [px, py], [pth]])
    return ocp.state(ocp.system.configuration([x, y, th]), [z1, z2], p_q=mu, p_y=[p1, p2])


def residual_nodes(ocp, method):
    kernel, _ = gm.integrators.get(method).kernels(ocp)[0]
    return kernel.residual.n_nodes()


def main(quick=False):
    repeat = 3 if quick else 25
    print(machine())
    rows, times = [], {}
    problems = {}
    for label, planar in (("R^3", False), ("SE(2)", True)):
        ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(root="planar" if planar else None))
        problems[label] = (ocp, paper_state(ocp, planar))
    for method in METHODS:
        runs = {}
        for label, (ocp, z0) in problems.items():  # compile (cached) first
            runs[label] = gm.integrate(ocp, z0, PAPER_T, PAPER_H, method, backend="compiled")
            times[(label, method)] = np.inf
        # the two spaces alternate, so that both see the same load (the machine is shared): the
        # fastest of `repeat` runs of each
        for _ in range(repeat):
            for label, (ocp, z0) in problems.items():
                seconds, runs[label] = best_time(
                    lambda: gm.integrate(ocp, z0, PAPER_T, PAPER_H, method, backend="compiled"), 1
                )
                times[(label, method)] = min(times[(label, method)], seconds)
        for label, (ocp, _) in problems.items():
            run, seconds = runs[label], times[(label, method)]
            rows.append(
                [
                    label,
                    method,
                    f"{seconds * 1e3:.2f}",
                    us(seconds, run.steps),
                    f"{np.mean(run.newton_iterations):.2f}",
                    residual_nodes(ocp, method),
                    f"{np.abs(run.phi_d()).max():.1e}",
                ]
            )
    cart = gm.OptimalControlProblem(gm.models.diff_drive())
    zc = cart.state(cart.system.configuration_at_pose(0, 0, 0), [0.5, 0.2], p_y=[0.02, 0.0])  # a gentle turn
    for method in METHODS:
        gm.integrate(cart, zc, PAPER_T, PAPER_H, method, backend="compiled")
        seconds, run = best_time(lambda: gm.integrate(cart, zc, PAPER_T, PAPER_H, method, backend="compiled"), repeat)
        rows.append(
            [
                "diff drive",
                method,
                f"{seconds * 1e3:.2f}",
                us(seconds, run.steps),
                f"{np.mean(run.newton_iterations):.2f}",
                residual_nodes(cart, method),
                f"{np.abs(run.phi_d()).max():.1e}",
            ]
        )
    print(table(["Q", "method", "ms (4000 steps)", "us/step", "iter/step", "residual nodes", "max |phi_d|"], rows))
    print()
    print(
        table(
            ["method", "SE(2) / R^3 time per step"],
            [[m, f"{times[('SE(2)', m)] / times[('R^3', m)]:.2f}x"] for m in METHODS],
        )
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    main(parser.parse_args().quick)
