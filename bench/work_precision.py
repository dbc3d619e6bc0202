"""Work-precision on the paper's experiment (sleigh, T = 20): final-state error against wall time
for every geomech method (compiled path, a range of steps h) and for the peers scipy DOP853 and
Radau (numpy right-hand side) and casadi's cvodes (the same casadi vector field), each over a
range of tolerances.

Error: ``|z(T) - z_ref(T)|_inf / |z_ref(T)|_inf`` against a tight reference (DOP853 at
rtol = atol = 1e-13, cross-checked against Gauss3 with h = 1e-3). The table gives, at errors
1e-6 and 1e-9, the time each solver needs (log-log interpolation along its curve). Target: the
fastest geomech method costs less than DOP853, Radau and cvodes. Run
``python bench/work_precision.py`` (writes ``bench/work_precision.png``).
"""

from __future__ import annotations

import sys
import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from common import HERE, PAPER_T, PAPER_Z0, best_time, machine, paper_problem, pyplot, save_figure, sleigh_rhs, table

from geomech import compiled, integrators

TARGETS = (1e-6, 1e-9)
#: numbers of steps per method (the range where its error crosses both targets)
STEPS = {
    "midpoint": [1000, 2000, 4000, 8000, 16000, 32000, 64000, 128000],
    "projected-midpoint": [1000, 2000, 4000, 8000, 16000, 32000, 64000, 128000],
    "stormer-verlet": [1000, 2000, 4000, 8000, 16000, 32000, 64000, 128000],
    "symplectic-euler-1": [4000, 16000, 64000],
    "rk4": [500, 1000, 2000, 4000, 8000, 16000],
    "gauss2": [400, 800, 1600, 3200, 6400, 12800],
    "triple-jump": [400, 800, 1600, 3200, 6400, 12800],
    "gauss3": [200, 300, 400, 600, 800, 1200, 1600, 2400, 3200],
}
TOLERANCES = [10.0**-e for e in range(5, 14)]


def _error(z, ref):
    return float(np.abs(z - ref).max() / np.abs(ref).max())


def _runs(fn, values, ref, budget=20.0):
    """(time, error) for each value, fastest of a few repeats within a time budget."""
    out = []
    for v in values:
        try:
            seconds, z = best_time(lambda: fn(v), repeat=3, budget=1.0)
        except Exception as exc:  # noqa: BLE001 - a peer that fails at a tolerance is skipped, and said
            print(f"  {v}: failed ({type(exc).__name__}: {str(exc)[:80]})")
            continue
        out.append((seconds, _error(z, ref)))
        if sum(t for t, _ in out) > budget:
            break
    return out


def time_at(curve, target):
    """Time to reach ``target`` error along a curve of (time, error): log-log interpolation
    between the two runs that bracket it; None if no run reaches it."""
    pts = sorted(curve, key=lambda p: -p[1])  # error decreasing
    if not pts or min(e for _, e in pts) > target:
        return None
    for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
        if e0 >= target >= e1 and e0 > e1:
            a = (np.log(target) - np.log(e0)) / (np.log(e1) - np.log(e0))
            return float(np.exp(np.log(t0) + a * (np.log(t1) - np.log(t0))))
    return min(t for t, e in pts if e <= target)


def main(quick=False):
    ocp = paper_problem()
    T = 5.0 if quick else PAPER_T
    print(machine())
    print(f"sleigh, T = {T}; error = |z(T) - z_ref(T)|_inf / |z_ref(T)|_inf\n")
    ref = solve_ivp(sleigh_rhs, (0, T), PAPER_Z0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    check = compiled.integrate_compiled(ocp, PAPER_Z0, T, 1e-3, "gauss3").z[-1]
    print(f"reference: DOP853 at 1e-13; Gauss3 at h = 1e-3 differs by {_error(check, ref):.1e}\n")
    curves = {}
    for name, steps in STEPS.items():
        compiled.integrate_compiled(ocp, PAPER_Z0, T, T / steps[0], name)  # compile once
        curves[name] = _runs(
            lambda n, name=name: compiled.integrate_compiled(ocp, PAPER_Z0, T, T / n, name).z[-1],
            [s * T / PAPER_T for s in steps],
            ref,
        )
        print(f"{name}: " + ", ".join(f"{e:.1e} in {t * 1e3:.2f} ms" for t, e in curves[name]))
    peers = {}
    for method in ("DOP853", "Radau"):
        peers[f"scipy {method}"] = _runs(
            lambda tol, method=method: solve_ivp(sleigh_rhs, (0, T), PAPER_Z0, method=method, rtol=tol, atol=tol).y[
                :, -1
            ],
            TOLERANCES,
            ref,
            budget=30.0,
        )
    z = ca.SX.sym("z", 10)
    ode = {"x": z, "ode": ocp.vector_field_fn(z)}

    def cvodes(tol):
        F = ca.integrator("F", "cvodes", ode, 0.0, T, {"abstol": tol, "reltol": tol, "max_num_steps": 10**7})
        return np.array(F(x0=PAPER_Z0)["xf"]).ravel()

    peers["casadi cvodes"] = _runs(cvodes, TOLERANCES, ref, budget=30.0)
    for name, curve in peers.items():
        print(f"{name}: " + ", ".join(f"{e:.1e} in {t * 1e3:.1f} ms" for t, e in curve))

    rows, ok = [], True
    for target in TARGETS:
        geo = {n: time_at(c, target) for n, c in curves.items()}
        geo = {n: t for n, t in geo.items() if t is not None}
        best = min(geo, key=geo.get)
        symplectic = min((n for n in geo if integrators.get(n).symplectic), key=geo.get)
        row = [f"{target:.0e}", f"{best} {geo[best] * 1e3:.2f} ms", f"{symplectic} {geo[symplectic] * 1e3:.2f} ms"]
        for _peer, curve in peers.items():
            tp = time_at(curve, target)
            row.append("not reached" if tp is None else f"{tp * 1e3:.1f} ms ({tp / geo[best]:.1f}x)")
            ok &= tp is None or tp > geo[best]
        rows.append(row)
    print()
    print(table(["error", "fastest geomech", "fastest symplectic"] + [f"{p} (ratio to fastest)" for p in peers], rows))
    print(f"\ntarget (fastest geomech method cheaper than every peer at 1e-6 and 1e-9): {'met' if ok else 'NOT met'}")
    _figure(curves, peers, T)
    return ok


def _figure(curves, peers, T):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for name, curve in curves.items():
        t, e = zip(*curve)
        ax.loglog(np.array(t) * 1e3, e, "o-", ms=3, label=f"geomech {name}")
    for name, curve in peers.items():
        t, e = zip(*curve)
        ax.loglog(np.array(t) * 1e3, e, "s--", ms=4, lw=2, label=name)
    for target in TARGETS:
        ax.axhline(target, color="0.6", lw=0.8)
    ax.set_xlabel("wall time of the whole run [ms]")
    ax.set_ylabel("relative final-state error")
    ax.set_title(f"Work-precision, the paper's sleigh, T = {T:g}")
    ax.legend(fontsize=7, ncol=2)
    save_figure(fig, HERE / "work_precision.png")


if __name__ == "__main__":
    t0 = time.time()
    ok = main(quick="--quick" in sys.argv)
    print(f"({time.time() - t0:.0f} s)")
    sys.exit(0 if ok else 1)
