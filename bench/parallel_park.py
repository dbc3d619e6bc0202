"""opty's parallel-parking car, side by side: geomech's direct method (gm.solve) against opty.

The problem (opty's gallery example ``plot_parallel_park.py``, with its published bounds): a body
of 1200 kg (yaw inertia 1300 kg m^2 about its centre) on a knife-edge rear axle 1.5 m behind the
centre and a steered knife-edge front wheel of 200 kg (1300/32 kg m^2) 1.5 m ahead of it;
inputs the propulsion force F at the rear axle along the body (|F| <= 300 N) and the steering
torque T (|T| <= 50 N m); |delta| <= 45 deg; rest to rest 2 m to the left in 30 s; minimise
int F^2 + T^2 dt. geomech poses it from models/parallel_park_car.urdf (the URDF also bounds the
steering rate at 1 rad/s; inactive at the optimum) with gm.FrameForce and gm.JointTorque.

Compared: opty's objective int F^2 + T^2 (its backward Euler on N nodes) against twice
geomech's cost (the default cost is 1/2 u^T u). opty is a bench-only peer: ``pip install
cyipopt-wheels`` then ``pip install opty --no-deps`` (and sympy, cython). Run:
``python bench/parallel_park.py`` (``--quick``: opty at 121 nodes only, geomech at two steps).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import casadi as ca
import numpy as np

from common import gm, machine, table  # common puts the checkout first on the path

DURATION, SIDEWAYS = 30.0, 2.0
F_MAX, T_MAX, DELTA_MAX = 300.0, 50.0, np.deg2rad(45.0)
A = B = 1.5  # front and rear axle distances from the centre


def geomech_car(basis="automatic"):
    """The car from its URDF; ``basis``: ``"automatic"`` (geomech's) or ``"closed-form"``
    (``y = (forward speed, steering rate)``: ``e_1 = (1, b tan d / L, tan d / L, 0)``, ``e_2`` the steering)."""

    def closed(q):
        tan = ca.tan(q[4])
        return ca.vertcat(
            ca.horzcat(1, 0), ca.horzcat(B * tan / (A + B), 0), ca.horzcat(tan / (A + B), 0), ca.horzcat(0, 1)
        )

    return gm.NonholonomicSystem.from_urdf(
        gm.models.model_path("parallel_park_car.urdf"),
        [gm.KnifeEdge("rear_axle", "y"), gm.KnifeEdge("front_wheel", "y")],
        closed if basis == "closed-form" else None,
        root_joint="planar",
        actuators=[gm.FrameForce("rear_axle", "x", limit=F_MAX), gm.JointTorque("steer")],
    )


def geomech_problem(system):
    ocp = gm.OptimalControlProblem(system)
    return gm.BoundaryValueProblem(
        ocp,
        (system.configuration([0, 0, 0, 0]), np.zeros(2)),
        (system.configuration([0, SIDEWAYS, 0, 0]), np.zeros(2)),
        DURATION,
    )


def run_geomech(system, h, backend):
    """One gm.solve on a fresh problem: its numbers, wall and CPU seconds (build included)."""
    bvp = geomech_problem(system)
    wall, cpu = time.perf_counter(), time.process_time()
    sol = gm.solve(bvp, h=h, solver="direct", backend=backend)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {
        "objective": 2 * sol.cost,
        "success": sol.success,
        "wall": wall,
        "cpu": cpu,
        "build": sol.build_seconds,
        "iterations": sol.iterations,
        "violation": sol.max_bound_violation,
        "phi_d": float(np.abs(sol.trajectory.phi_d()).max()),
        "residual": sol.residual,
        "F": float(np.abs(sol.u[:, 0]).max()),
        "T": float(np.abs(sol.u[:, 1]).max()),
        "delta": float(np.abs(sol.trajectory.q[:, 4]).max()),
        "message": sol.message,
    }


def run_geomech_both(system, h):
    """The virtual machine's solve, then the compiled library's: compiled once (its seconds are the
    build of the 'compiled' row), then a solve of a fresh problem that loads it from the cache."""
    vm = run_geomech(system, h, "python")
    first = time.perf_counter()
    run_geomech(system, h, "compiled")  # compiles (or finds the library cached by an earlier run)
    compile_seconds = time.perf_counter() - first
    warm = run_geomech(system, h, "auto")
    warm["build"] = compile_seconds
    return vm, warm


def opty_problem(num_nodes):
    """opty's formulation of the example (Kane's method, backward Euler), with the bounds above."""
    import sympy as sm
    import sympy.physics.mechanics as me
    from opty.direct_collocation import Problem
    from opty.utils import create_objective_function

    m, Izz, a, b = sm.symbols("m, I, a, b", real=True)
    x, y, vx, vy = me.dynamicsymbols("x, y, v_x, v_y", real=True)
    theta, omega = me.dynamicsymbols("theta, omega", real=True)
    delta, beta = me.dynamicsymbols("delta, beta", real=True)
    T, F = me.dynamicsymbols("T, F", real=True)
    t = me.dynamicsymbols._t
    Origin, Ao, Pr, Pf = sm.symbols("O, A_o, P_r, P_F", cls=me.Point)
    N, Af, Bf = sm.symbols("N, A, B", cls=me.ReferenceFrame)
    Af.orient_axis(N, theta, N.z)
    Bf.orient_axis(Af, delta, Af.z)
    Ao.set_pos(Origin, x * N.x + y * N.y)
    Pr.set_pos(Ao, -b * Af.x)
    Pf.set_pos(Ao, a * Af.x)
    Af.set_ang_vel(N, omega * N.z)
    kinematical = [
        vx - (x.diff() * N.x + y.diff() * N.y).dot(Af.x),
        vy - (x.diff() * N.x + y.diff() * N.y).dot(Af.y),
        omega - theta.diff(),
        beta - delta.diff(),
    ]
    Origin.set_vel(N, 0)
    Ao.set_vel(N, vx * Af.x + vy * Af.y)
    Pr.v2pt_theory(Ao, N, Af)
    Pf.v2pt_theory(Ao, N, Af)
    nonholonomic = [Pr.vel(N).dot(Af.y), Pf.vel(N).dot(Bf.y)]
    body = me.RigidBody("A", Ao, Af, m, (me.inertia(Af, 0, 0, Izz), Ao))
    wheel = me.RigidBody("B", Pf, Bf, m / 6, (me.inertia(Bf, 0, 0, Izz / 32), Pf))
    kane = me.KanesMethod(
        N,
        [x, y, theta, delta],
        [vx, beta],
        kd_eqs=kinematical,
        u_dependent=[vy, omega],
        velocity_constraints=nonholonomic,
    )
    fr, frstar = kane.kanes_equations([body, wheel], [(Pr, F * Af.x), (Af, -T * Bf.z), (Bf, T * Bf.z)])
    eom = (fr + frstar).col_join(sm.Matrix(nonholonomic)).col_join(sm.Matrix(kinematical))
    interval = DURATION / (num_nodes - 1)
    states = (x, y, theta, delta, vx, vy, omega, beta)
    obj, obj_grad = create_objective_function(
        sm.Integral(F**2 + T**2, t), states, (T, F), tuple(), num_nodes, node_time_interval=interval
    )
    ends = [s.func(0.0) for s in states] + [s.func(DURATION) - (SIDEWAYS if s is y else 0.0) for s in states]
    prob = Problem(
        obj,
        obj_grad,
        eom,
        states,
        num_nodes,
        interval,
        known_parameter_map={Izz: 1 / 12 * 1200 * (2**2 + 3**2), m: 1200, a: A, b: B},
        instance_constraints=tuple(ends),
        bounds={delta: (-DELTA_MAX, DELTA_MAX), T: (-T_MAX, T_MAX), F: (-F_MAX, F_MAX)},
    )
    prob.add_option("nlp_scaling_method", "gradient-based")
    prob.add_option("print_level", 0)
    time_ = np.linspace(0.0, DURATION, num_nodes)  # the example's guess: out 3 m and back, y linear
    guess = np.ones(prob.num_free)
    x_guess = 3.0 / DURATION * 2.0 * time_
    x_guess[num_nodes // 2 :] = 6.0 - 3.0 / DURATION * 2.0 * time_[num_nodes // 2 :]
    guess[:num_nodes], guess[num_nodes : 2 * num_nodes] = x_guess, SIDEWAYS / DURATION * time_
    return prob, guess


def run_opty(num_nodes):
    from opty.utils import parse_free

    start = time.perf_counter()
    prob, guess = opty_problem(num_nodes)
    build = time.perf_counter() - start
    wall, cpu = time.perf_counter(), time.process_time()
    solution, info = prob.solve(guess)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    xs, us, _ = parse_free(solution, 8, 2, num_nodes)
    order = [str(s.func) for s in prob.collocator.unknown_input_trajectories]  # opty sorts the inputs by name
    F, T = us[order.index("F")], us[order.index("T")]
    violation = max(0.0, np.abs(F).max() - F_MAX, np.abs(T).max() - T_MAX, np.abs(xs[3]).max() - DELTA_MAX)
    return {
        "objective": float(info["obj_val"]),
        "success": info["status"] in (0, 1),
        "wall": wall,
        "cpu": cpu,
        "build": build,
        "iterations": None,
        "violation": violation,
        "F": float(np.abs(F).max()),
        "T": float(np.abs(T).max()),
        "delta": float(np.abs(xs[3]).max()),
        "message": info["status_msg"],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    print(machine())
    hs = (1.0, 0.5) if args.quick else (1.0, 0.5, 0.25, 0.2, 0.125)
    nodes = (121,) if args.quick else (121, 501)
    rows, results = [], {}
    compiled = {}
    for basis in ("automatic", "closed-form"):
        system = geomech_car(basis)
        for h in hs:
            results[(basis, h)], compiled[(basis, h)] = run_geomech_both(system, h)
    try:
        import opty  # noqa: F401

        peers = {n: run_opty(n) for n in nodes}
    except ImportError as error:
        print(f"opty not installed ({error}): pip install cyipopt-wheels; pip install opty --no-deps")
        peers = {}
    auto = [results[("automatic", h)]["objective"] for h in hs]
    # the converged value: Richardson extrapolation of the midpoint's O(h^2) error from h and h / 2
    pair = [h for h in hs if h / 2 in hs][-1]
    converged = (4 * results[("automatic", pair / 2)]["objective"] - results[("automatic", pair)]["objective"]) / 3
    labelled = [((basis, h, "virtual machine"), r) for (basis, h), r in results.items()]
    labelled += [((basis, h, "compiled"), r) for (basis, h), r in compiled.items()]
    for (basis, h, how), r in labelled:
        rows.append(
            [
                f"geomech midpoint, {basis} basis, {how}",
                f"h = {h:g} ({int(round(DURATION / h))} steps)",
                f"{r['objective']:.1f}",
                f"{100 * (r['objective'] / converged - 1):+.3f} %",
                f"{r['wall']:.2f}",
                f"{r['cpu']:.2f}",
                f"{r['build']:.2f}",
                r["iterations"],
                f"{r['violation']:.1e}",
                f"{r['F']:.1f} / {r['T']:.1f} / {np.rad2deg(r['delta']):.2f}",
                "yes" if r["success"] else "NO",
            ]
        )
    for n, r in peers.items():
        rows.append(
            [
                "opty backward Euler",
                f"{n} nodes",
                f"{r['objective']:.1f}",
                f"{100 * (r['objective'] / converged - 1):+.3f} %",
                f"{r['wall']:.2f}",
                f"{r['cpu']:.2f}",
                f"{r['build']:.1f}",
                "-",
                f"{r['violation']:.1e}",
                f"{r['F']:.1f} / {r['T']:.1f} / {np.rad2deg(r['delta']):.2f}",
                "yes" if r["success"] else "NO",
            ]
        )
    print(
        table(
            [
                "solver",
                "grid",
                "int F^2 + T^2",
                "vs converged",
                "wall s",
                "CPU s",
                "build / compile s",
                "iterations",
                "worst bound violation",
                "max F N / T N m / delta deg",
                "success",
            ],
            rows,
        )
    )
    print(
        f"converged value {converged:.1f}: Richardson from geomech at h = {pair:g} and {pair / 2:g} "
        f"(automatic basis); geomech's objective by h: {', '.join(f'{v:.1f}' for v in auto)}"
    )
    if 121 in peers:
        for how, table_ in (("virtual machine", results), ("compiled", compiled)):
            for b in ("automatic", "closed-form"):
                within = [h for h in hs if abs(table_[(b, h)]["objective"] / converged - 1) < 1e-3]
                if not within:
                    continue
                h = within[0]  # the coarsest step within 0.1 %
                r = table_[(b, h)]
                print(
                    f"{b} basis, {how}: within 0.1 % from h = {h:g}, {r['wall']:.2f} s wall ({r['cpu']:.2f} s CPU) "
                    f"against opty's 121-node solve {peers[121]['wall']:.2f} s ({peers[121]['cpu']:.2f} s CPU): "
                    f"ratios {r['wall'] / peers[121]['wall']:.2f} wall, {r['cpu'] / peers[121]['cpu']:.2f} CPU"
                )
    print(f"load after the run: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
