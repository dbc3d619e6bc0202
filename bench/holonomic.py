"""Holonomic constraints: the benchmark bicycle and the cost of a contact-height row per step.

1. Load and first use of the benchmark bicycle (gm.models.benchmark_bicycle: URDF, N, D, Hamel),
   its first linearization (symbolic, once per system) and the later ones.
2. The IFToMM "uncontrolled bicycle" maneuver: upright at 4.6 m/s forward, lean rate 0.5 rad/s,
   no input, 20 s, with the midpoint method (h = 0.01) in Python and, with --compiled, compiled:
   the energy range 100 (max E - min E) / E0 (E the mechanical energy), max |g(q_k)| and max
   |phi_d|, and the time.
3. The cost of a holonomic row per step: a disk on a free-flyer root rolling on the ground with
   its contact height (h = 1) against the same disk and rows without it (h = 0, the disk may
   leave the ground): the midpoint step in Python, and compiled with --compiled.

Run from the repository root: ``python bench/holonomic.py`` (``--quick``: a 1 s maneuver,
``--compiled``: also the compiled paths, which compile first; ``--replay PATH``: the maneuver's
replay as HTML).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common import best_time, gm, machine, table


def load_and_linearize():
    start = time.perf_counter()
    bike = gm.models.benchmark_bicycle()
    load = time.perf_counter() - start
    start = time.perf_counter()
    gm.linearize(bike, *bike.upright(5.0))
    first = time.perf_counter() - start
    later, _ = best_time(lambda: [gm.linearize(bike, *bike.upright(v)) for v in range(11)], repeat=3)
    return bike, load, first, later / 11


def iftomm(bike, T, h, backend, replay=None):
    ocp = gm.OptimalControlProblem(bike)
    z0 = ocp.state(*bike.upright(4.6, lean_rate=0.5))
    start = time.perf_counter()
    tr = gm.integrate(ocp, z0, T, h, "midpoint", backend=backend)
    seconds = time.perf_counter() - start
    if replay is not None:
        gm.viz.replay_html(bike, tr, replay, title="IFToMM uncontrolled bicycle, 4.6 m/s")
    E = np.array([bike.energy(q, y) for q, y in zip(tr.q, tr.y)])
    return {
        "seconds": seconds,
        "energy_range_percent": 100 * (E.max() - E.min()) / E[0],
        "g": float(np.abs(tr.holonomic_residual()).max()),
        "phi_d": float(np.abs(tr.phi_d()).max()),
        "lean_final": float(tr.q[-1][3]),
        "E0": float(E[0]),
    }


def disk(ground_contact):
    wheel = gm.RollingWheel("disk", axle="y", ground_contact=ground_contact)
    return gm.NonholonomicSystem.from_urdf(gm.models.model_path("disk.urdf"), [wheel], root_joint="free-flyer")


def step_cost(backend, steps):
    rows = []
    for contact in (True, False):
        system = disk(contact)
        ocp = gm.OptimalControlProblem(system)
        q = np.array([0, 0, 0.5, 0, 0, 0, 1.0])
        z0 = ocp.state(q, system.adapted_velocity(q, system.project_velocity(q, [3, 0, 0, 0.3, 6, 0])))
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend=backend)  # build (and compile) once
        seconds, tr = best_time(
            lambda: gm.integrate(ocp, z0, steps * 0.01, 0.01, "midpoint", backend=backend), repeat=3
        )
        nodes = gm.integrators.get("midpoint").kernels(ocp)[0][0].residual.n_nodes()
        rows.append((system.h, system.n, system.k, nodes, seconds / steps * 1e6))
    return rows


def main(quick=False, compiled=False, replay=None):
    print(machine())
    bike, load, first, later = load_and_linearize()
    print(f"\nbenchmark bicycle: load {load:.2f} s, first linearize {first:.2f} s, later {later * 1e3:.1f} ms")
    T = 1.0 if quick else 20.0
    backends = ["python"] + (["compiled"] if compiled else [])
    rows = []
    for backend in backends:
        r = iftomm(bike, T, 0.01, backend, replay if backend == "python" else None)
        rows.append(
            (
                backend,
                f"{T:g}",
                "0.01",
                f"{r['seconds']:.1f}",
                f"{r['energy_range_percent']:.2e}",
                f"{r['g']:.1e}",
                f"{r['phi_d']:.1e}",
                f"{r['lean_final']:.6f}",
            )
        )
    print(f"\nIFToMM uncontrolled bicycle (4.6 m/s, lean rate 0.5 rad/s), midpoint, E0 = {r['E0']:.3f} J:")
    print(table(["backend", "T (s)", "h (s)", "seconds", "100 dE/E0 (%)", "max |g|", "max |phi_d|", "q_qx(T)"], rows))
    rows = []
    for backend in backends:
        for h, n, k, nodes, us in step_cost(backend, 20 if quick else 100):
            rows.append((backend, h, n, k, nodes, f"{us:.0f}"))
    print("\nmidpoint step of a disk on a free-flyer root, with (h = 1) and without (h = 0) its contact height:")
    print(table(["backend", "h", "n", "k", "residual nodes", "us / step"], rows))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--compiled", action="store_true")
    parser.add_argument("--replay", default=None, help="write the maneuver's replay (HTML) there")
    args = parser.parse_args()
    main(args.quick, args.compiled, args.replay)
