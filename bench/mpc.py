"""Closing the loop: geomech's MPC against casadi + IPOPT multiple-shooting MPC, on a perturbed
two-wheel base tracking a motion primitive and a parking maneuver.

The model is ``models/diff_drive.urdf`` (``gm.models.diff_drive``: base 10 kg, wheels 1 kg of
radius 0.1 m, track 0.4 m) with torques on both wheels, ``|u| <= 2 N m``, and wheel speeds within
15 rad/s. The plant is heavier (every mass and inertia +20 %), its wheels 3 % smaller, and it is
pushed sideways at a bumper 0.25 m ahead of the axle with 40 N for 0.1 s at t = 1 s; the sensor
adds seeded noise (0.001 m / rad on the configuration, on the group; 0.01 m/s, rad/s on the
velocities). The references, both from rest to rest, are solved by the direct method (the chart
midpoint transcription, IPOPT: ``gm.solve(..., solver="direct")``) on the model at the controller's
step, so that they are trajectories of the controller's own discrete model:

- ``primitive``: a lattice motion primitive as ``geomech primitives`` poses them (the wheels'
  angles free at the end): from the origin at heading 0 to (1.0 m, 0.4 m) at heading 45 degrees,
  in 4 s;
- ``parking``: 0.6 m sideways at the same heading, in 6 s.

Both controllers run at 50 Hz (h = 0.02 s) with a 1.5 s horizon (N = 75), the same weights (Bryson's
rule: ``geomech.tracking.weights``), the same terminal cost (the reference's LQR cost-to-go), the
same bounds, and see the same noisy measurements:

- ``geomech``: ``gm.MPC`` (one real-time iteration per call: the forced midpoint step's exact
  Jacobians and the structured QP by HPIPM, hot-started);
- ``ipopt``: the usual alternative, casadi + IPOPT multiple shooting with one RK4 step per
  interval on Hamel's equations in Pinocchio's coordinates, the same chart tracking cost, solved
  to convergence at each call (tol 1e-6), warm-started from the previous solution shifted (primal
  and dual); its stage function (and the derivatives IPOPT asks for) compiled by casadi's jit,
  the fastest of the three ways measured (a flat SX graph: 137 ms a call; MX with the stage
  mapped, not compiled: 280 ms; compiled: about 50 ms, load 7-9).

Printed per maneuver and controller: the wall-clock and CPU (thread) time per call (median,
99th percentile, maximum), the final position and heading errors, the worst bound violation of
the plant, the calls that fell back, and the ratio of IPOPT's times to geomech's; ``uptime``'s
load beside each run (the machine is shared: wall-clock percentiles include the time other
processes held the CPU). Goals: p99 <= 2 ms, final errors <= 2 cm and 1 degree, no bound violated.

Run: ``python bench/mpc.py`` (writes ``bench/mpc.png`` and ``bench/mpc_replay.html``; ``--quick``:
the primitive only, and IPOPT for 1 s of it).
"""

from __future__ import annotations

import os
import sys
import time

import casadi as ca
import numpy as np

from common import HERE, machine, table

import geomech as gm
from geomech.tracking import closedloop
from geomech.transcription import solve_direct

H, HORIZON, R = 0.02, 1.5, 0.1
SPEED = {"left_wheel_joint": {"velocity": 15.0}, "right_wheel_joint": {"velocity": 15.0}}
NOISE, PUSH, SEED = (1e-3, 1e-2), closedloop.push(1.0, 0.1, 40.0), 7


def cart(mass=1.0, radius=R, push=False, name="diff_drive"):
    actuators = [gm.JointTorque("left_wheel_joint", limit=2.0), gm.JointTorque("right_wheel_joint", limit=2.0)]
    if push:
        actuators.append(gm.FrameForce("bumper", "y", name="push"))
    return gm.models.diff_drive(
        base_mass=10 * mass,
        wheel_mass=mass,
        radius=radius,
        frames={"bumper": (0.25, 0, 0.1)},
        actuators=actuators,
        limits=SPEED,
        name=name,
    )


def maneuver(ocp, goal, T):
    """Rest to rest from the origin at heading 0 to ``goal`` = (x, y, heading), wheels free."""
    s = ocp.system
    start = np.concatenate([s.configuration_at_pose(0.0, 0.0, 0.0), np.zeros(s.k)])
    end = np.concatenate([s.configuration_at_pose(*goal), np.zeros(s.k)])
    bvp = gm.BoundaryValueProblem(ocp, start, end, T, free="all but the base")
    t0 = time.perf_counter()
    solve = getattr(gm, "solve", None)
    solution = solve(bvp, h=H, solver="direct") if solve is not None else solve_direct(bvp, H)
    if not solution.success:
        raise SystemExit(f"the reference did not solve: {solution.message}")
    return solution, time.perf_counter() - t0


class IpoptMPC:
    """casadi + IPOPT multiple-shooting MPC with RK4 (see the module docstring); ``mpc`` is the
    geomech controller whose reference, weights, terminal cost and bounds it takes. The NLP is
    written as casadi users write it for speed: one stage Function (RK4 step, stage cost, wheel
    speeds; SX) mapped over the horizon in an MX graph, so that IPOPT's derivatives are the mapped
    stage's (a flat SX graph of the whole horizon took 137 ms a call; casadi's jit of it needed
    more than 7 GB and 10 minutes of gcc)."""

    def __init__(self, mpc, jit=False):
        s = mpc.system
        self.system, self.reference, self.h, self.N, self.mpc = s, mpc.reference, mpc.h, mpc.N, mpc
        nq, k, m, N = s.nq, s.k, s.m, mpc.N
        q, y, u = s.robot.q, s.y, s.u
        T = s.space.tangent_expr(q)
        f = ca.Function("f", [q, y, u], [T @ s.distribution.rho @ y, s.F + s.B @ u])

        def rhs(x, u):
            a, b = f(x[:nq], x[nq:], u)
            return ca.vertcat(a, b)

        xs, xr, us, ur = ca.SX.sym("x", nq + k), ca.SX.sym("xr", nq + k), ca.SX.sym("u", m), ca.SX.sym("ur", m)
        k1 = rhs(xs, us)
        k2 = rhs(xs + self.h / 2 * k1, us)
        k3 = rhs(xs + self.h / 2 * k2, us)
        k4 = rhs(xs + self.h * k3, us)
        x_next = xs + self.h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        rho = ca.Function("rho", [q], [s.distribution.rho])
        e = ca.vertcat(s.space.difference_expr(xr[:nq], xs[:nq]), rho(xs[:nq]) @ xs[nq:] - rho(xr[:nq]) @ xr[nq:])
        eps = ca.vertcat(s.space.difference_expr(xr[:nq], xs[:nq]), xs[nq:] - xr[nq:])
        Q, Rw = ca.DM(mpc.Q), ca.DM(mpc.R)
        cost = 0.5 * ca.dot(e, Q @ e) + 0.5 * ca.dot(us - ur, Rw @ (us - ur))
        v = rho(xs[:nq]) @ xs[nq:]
        speeds = ca.vertcat(*[v[b.index] for b in s.limits.of("velocity")])
        compiled = (
            {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}} if jit else {}
        )
        stage = ca.Function("stage", [xs, us, xr, ur], [x_next, cost, speeds], compiled)
        terminal = ca.Function("terminal", [xs, xr], [eps])
        X, U = ca.MX.sym("X", nq + k, N + 1), ca.MX.sym("U", m, N)
        X0, Xr, Ur = ca.MX.sym("X0", nq + k), ca.MX.sym("Xr", nq + k, N + 1), ca.MX.sym("Ur", m, N)
        P = ca.MX.sym("P", s.n + k, s.n + k)
        nxt, costs, g = stage.map(N)(X[:, :N], U, Xr[:, :N], Ur)
        eN = terminal(X[:, N], Xr[:, N])
        objective = ca.sum2(costs) + 0.5 * ca.dot(eN, ca.mtimes(P, eN))
        ng = speeds.size1()
        constraints = ca.vertcat(X[:, 0] - X0, ca.vec(nxt - X[:, 1:]), ca.vec(g[:, 1:]) if N > 1 else ca.MX(0, 1))
        nlp = {
            "x": ca.vertcat(ca.vec(X), ca.vec(U)),
            "p": ca.vertcat(X0, ca.vec(Xr), ca.vec(Ur), ca.vec(P)),
            "f": objective,
            "g": constraints,
        }
        opts = {
            "ipopt": {"print_level": 0, "tol": 1e-6, "max_iter": 100, "warm_start_init_point": "yes", "sb": "yes"},
            "print_time": False,
        }
        self.solver = ca.nlpsol("mpc", "ipopt", nlp, opts)
        neq = (nq + k) * (N + 1)
        lo = np.tile([b.lower for b in s.limits.of("velocity")], N - 1)
        hi = np.tile([b.upper for b in s.limits.of("velocity")], N - 1)
        assert lo.size == ng * (N - 1)
        self.lbg = np.concatenate([np.zeros(neq), lo])
        self.ubg = np.concatenate([np.zeros(neq), hi])
        nx_all = (nq + k) * (N + 1)
        lower, upper = s.limits.control_lower, s.limits.control_upper
        self.lbx = np.concatenate([-np.inf * np.ones(nx_all), np.tile(lower, N)])
        self.ubx = np.concatenate([np.inf * np.ones(nx_all), np.tile(upper, N)])
        self.nx_all, self.shape = nx_all, (nq + k, N + 1)
        self.x, self.lam_g, self.lam_x, self.last = None, None, None, None
        self.statistics = gm.tracking.ControllerStatistics()

    def track(self, mpc):
        """Track ``mpc``'s reference (same system, weights and horizon) from a cold start."""
        self.mpc, self.reference = mpc, mpc.reference
        self.x = self.lam_g = self.lam_x = None
        self.statistics = gm.tracking.ControllerStatistics()
        return self

    def __call__(self, t, q, v):
        start, cpu = time.perf_counter(), time.thread_time()
        s, N, mpc = self.system, self.N, self.mpc
        i = mpc._index(t)
        x0 = np.concatenate([q, s.coefficient_map(q) @ v])
        Xr, Ur, P = mpc.lqr.X[i : i + N + 1], mpc.lqr.U[i : i + N], mpc.lqr.P[i + N]
        if self.x is None:
            X, U = Xr.T.copy(), np.clip(Ur, s.limits.control_lower, s.limits.control_upper).T.copy()
            lam = {}
        else:  # the previous solution shifted by one step (primal and dual)
            X = self.x[: self.nx_all].reshape(self.shape, order="F")
            U = self.x[self.nx_all :].reshape(s.m, N, order="F")
            X = np.hstack([X[:, 1:], X[:, -1:]])
            U = np.hstack([U[:, 1:], U[:, -1:]])
            lam = {"lam_g0": self.lam_g, "lam_x0": self.lam_x}
        X[:, 0] = x0
        p = np.concatenate([x0, Xr.T.ravel(order="F"), Ur.T.ravel(order="F"), P.ravel(order="F")])
        sol = self.solver(
            x0=np.concatenate([X.ravel(order="F"), U.ravel(order="F")]),
            p=p,
            lbx=self.lbx,
            ubx=self.ubx,
            lbg=self.lbg,
            ubg=self.ubg,
            **lam,
        )
        stats = self.solver.stats()
        ok = stats["success"]
        if ok or self.x is None:
            self.x = np.array(sol["x"]).ravel()
            self.lam_g, self.lam_x = np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel()
        u = self.x[self.nx_all : self.nx_all + s.m]
        u = np.clip(u, s.limits.control_lower, s.limits.control_upper)
        self.statistics.record(
            t,
            time.perf_counter() - start,
            time.thread_time() - cpu,
            0 if ok else 1,
            stats["iter_count"],
            None if ok else "budget",
        )
        return u


def run(name, plant, ocp, reference, T, quick, ipopt):
    rows, reports = [], {}
    mpc = gm.MPC(ocp, reference, HORIZON, H)
    if ipopt[0] is None:
        t0 = time.perf_counter()
        ipopt[0] = IpoptMPC(mpc, jit=True)
        print(
            f"IPOPT MPC built (casadi's jit of the stage function and its derivatives) in "
            f"{time.perf_counter() - t0:.0f} s"
        )
    for label, controller in (("geomech", mpc), ("ipopt", ipopt[0].track(mpc))):
        duration = 1.0 if (quick and label == "ipopt") else T
        report = closedloop.closed_loop(
            plant,
            controller,
            ocp.system.neutral(),
            None,
            duration,
            h=H,
            reference=reference,
            noise=NOISE,
            disturbance=PUSH,
            seed=SEED,
        )
        st = report.statistics
        wall, cpu = st["seconds"], st["cpu_seconds"]
        rows.append(
            [
                name,
                label,
                f"{1e3 * wall['p50']:.2f}",
                f"{1e3 * wall['p99']:.2f}",
                f"{1e3 * wall['max']:.2f}",
                f"{1e3 * cpu['p50']:.2f}",
                f"{1e3 * cpu['p99']:.2f}",
                f"{1e3 * cpu['max']:.2f}",
                f"{1e3 * report.final['position']:.2f}",
                f"{np.degrees(report.final['heading']):.3f}",
                f"{report.bound_violation:.2g}",
                f"{st['fallbacks']}/{st['calls']}",
                f"{st['qp_iterations_mean']:.1f}",
                " ".join(f"{x:.1f}" for x in os.getloadavg()),
            ]
        )
        reports[label] = report
    g, i = reports["geomech"].statistics, reports["ipopt"].statistics
    ratio = (
        i["cpu_seconds"]["p50"] / g["cpu_seconds"]["p50"],
        i["cpu_seconds"]["p99"] / g["cpu_seconds"]["p99"],
        i["seconds"]["p50"] / g["seconds"]["p50"],
    )
    return rows, reports, ratio, mpc


def main(quick=False):
    print(machine())
    model, plant = cart(), cart(mass=1.2, radius=0.97 * R, push=True, name="plant")
    ocp = gm.OptimalControlProblem(model)
    maneuvers = [("primitive", (1.0, 0.4, np.pi / 4), 4.0)] + ([] if quick else [("parking", (0.0, 0.6, 0.0), 6.0)])
    rows, ratios, shown, ipopt = [], [], None, [None]
    for name, goal, T in maneuvers:
        reference, seconds = maneuver(ocp, goal, T)
        print(
            f"{name}: reference by the direct method in {seconds:.1f} s (load {os.getloadavg()[0]:.1f}), max |u| "
            f"{np.abs(reference.u).max():.2f} N m"
        )
        r, reports, ratio, mpc = run(name, plant, ocp, reference, T + 2.0, quick, ipopt)
        rows += r
        ratios.append((name, ratio))
        if shown is None:
            shown = (name, reports["geomech"], mpc)
    print(
        table(
            [
                "maneuver",
                "controller",
                "wall p50 ms",
                "p99",
                "max",
                "CPU p50 ms",
                "p99",
                "max",
                "final pos mm",
                "final heading deg",
                "bound viol.",
                "fallbacks",
                "QP/NLP iters per call",
                "load 1/5/15",
            ],
            rows,
        )
    )
    for name, (cpu50, cpu99, wall50) in ratios:
        print(
            f"{name}: IPOPT / geomech time per call: CPU median {cpu50:.1f}x, CPU p99 {cpu99:.1f}x, wall median "
            f"{wall50:.1f}x"
        )
    name, report, mpc = shown
    report.figure(HERE / "mpc.png", f"geomech MPC on the perturbed cart: {name}")
    gm.viz.replay_html(plant, report.trajectory, HERE / "mpc_replay.html", ghost=mpc.reference)
    print(f"wrote {HERE / 'mpc.png'} and {HERE / 'mpc_replay.html'}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
