"""Forced simulation (``gm.simulate``): steps per second of the compiled forced step against the
Python reference loop and scipy's ``solve_ivp`` (DOP853, rtol = atol = 1e-10) on Hamel's ODE
``qdot = T(q) rho(q) y``, ``ydot = F(q, y) + B(q) u(t)`` (its right-hand side a casadi function,
as the Python loop's), in the same run, on three systems: the sleigh on R^3 (the paper's
``B = I``), the two-wheel cart on SE(2) with wheel torques, opty's parking car on SE(2) x R.

The inputs are smooth functions of time; geomech holds each step's input sampled at the step's
midpoint (an array over the steps: one library call per run), and a controller ``u(t, q, v)``
of the same inputs runs the compiled step once per step from Python (sample and hold at the
step's start). ``|x(T) - DOP853|`` is each run's distance to the ODE solution at ``T``.

Run: ``python bench/simulate.py`` (``--quick``: a short check that it runs). Prints the load
(``uptime``) before and after.
"""

from __future__ import annotations

import subprocess
import sys

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from common import best_time, machine, table

import geomech as gm


def systems():
    """name -> (system, q0, v0, inputs u(t) (m,))."""
    sleigh = gm.models.chaplygin_sleigh(m=1.0, J=1.0, a=0.1)
    cart = gm.models.diff_drive(actuators=[gm.JointTorque("left_wheel_joint"), gm.JointTorque("right_wheel_joint")])
    car = gm.NonholonomicSystem.from_urdf(
        gm.models.model_path("parallel_park_car.urdf"),
        [gm.KnifeEdge("rear_axle", "y"), gm.KnifeEdge("front_wheel", "y")],
        root_joint="planar",
        actuators=[gm.FrameForce("rear_axle", "x", limit=300), gm.JointTorque("steer")],
    )
    return {
        "sleigh (R^3)": (
            sleigh,
            sleigh.neutral(),
            sleigh.basis(sleigh.neutral()) @ [0.5, 1.0],
            lambda t: np.array([0.3 * np.cos(t), 0.2 * np.sin(0.5 * t)]),
        ),
        "cart (SE(2), wheel torques)": (
            cart,
            cart.neutral(),
            cart.basis(cart.neutral()) @ [0.5, 0.2],
            lambda t: np.array([0.4 * np.cos(0.7 * t), 0.3 * np.sin(0.9 * t)]),
        ),
        "car (SE(2) x R)": (
            car,
            car.configuration([0.0, 0.0, 0.0, 0.2]),
            None,
            lambda t: np.array([250.0 * np.cos(0.7 * t), 3.0 * np.sin(1.3 * t)]),
        ),
    }


def hamel_ode(system, u_of_t):
    """Hamel's equations as an ODE on ``(q, y)`` for scipy (a casadi function per evaluation)."""
    q = system.robot.q
    T = system.space.tangent_expr(q) if not system.space.vector_space else ca.SX.eye(system.nq)
    f = ca.Function(
        "f",
        [q, system.y, system.u],
        [ca.vertcat(T @ system.distribution.rho @ system.y, system.F + system.B @ system.u)],
    )
    return lambda t, x: np.array(f(x[: system.nq], x[system.nq :], u_of_t(t))).ravel()


def distance(x, reference):
    """``|x - reference|_inf`` in the coordinates ``(q, y)`` (DOP853's ``q`` leaves the group by
    its error, so no group difference)."""
    return float(np.abs(reference - x).max())


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main(quick: bool = False):
    print(machine())
    print("load before:", uptime())
    T, h = (2.0, 0.01) if quick else (20.0, 0.005)
    steps = int(round(T / h))
    print(f"T = {T}, h = {h}: {steps} steps; midpoint; u(t) sampled at each step's midpoint\n")
    rows = []
    for name, (system, q0, v0, u_of_t) in systems().items():
        t = gm.arguments.time_grid(T, h)
        U = np.array([u_of_t(ti + h / 2) for ti in t[:-1]])
        controller = lambda ti, q, v: u_of_t(ti + h / 2)  # noqa: E731  (the same inputs, called per step)
        x0 = np.concatenate([q0, np.zeros(system.k) if v0 is None else system.adapted_velocity(q0, v0)])
        ode = hamel_ode(system, u_of_t)
        t_ode, sol = best_time(
            lambda: solve_ivp(ode, (0, T), x0, method="DOP853", rtol=1e-10, atol=1e-10), repeat=1 if quick else 3
        )
        gm.simulate(system, q0, v0, T, h, u=U, backend="compiled")  # compile (or load from the cache)
        t_c, run_c = best_time(lambda: gm.simulate(system, q0, v0, T, h, u=U, backend="compiled"), repeat=10)
        t_cc, run_cc = best_time(
            lambda: gm.simulate(system, q0, v0, T, h, u=controller, backend="compiled"), repeat=1 if quick else 3
        )
        t_p, run_p = best_time(lambda: gm.simulate(system, q0, v0, T, h, u=U, backend="python"), repeat=1)
        t_pc, run_pc = best_time(lambda: gm.simulate(system, q0, v0, T, h, u=controller, backend="python"), repeat=1)
        assert np.array_equal(run_cc.u, run_c.u)
        diff = max(np.abs(r.z - run_p.z).max() / max(1.0, np.abs(run_p.z).max()) for r in (run_c, run_cc, run_pc))
        rate = lambda s: f"{steps / s:,.0f}"  # noqa: E731
        rows.append(
            [
                name,
                rate(t_c),
                rate(t_cc),
                rate(t_p),
                rate(t_pc),
                f"{rate(t_ode)} ({sol.t.size - 1})",
                f"{t_p / t_c:.0f}x",
                f"{t_ode / t_c:.1f}x",
                f"{t_pc / t_cc:.1f}x",
                f"{diff:.1e}",
                f"{distance(run_c.z[-1], sol.y[:, -1]):.1e}",
            ]
        )
    print(
        table(
            [
                "system",
                "compiled array",
                "compiled controller",
                "python array",
                "python controller",
                "DOP853 (its steps)",
                "compiled / python",
                "compiled / DOP853",
                "controller: compiled / python",
                "|compiled - python|",
                "|x(T) - DOP853|",
            ],
            rows,
        )
    )
    print(
        "\n(steps per second of gm.simulate's h-grid; DOP853's column is the same grid's steps per second of"
        " its wall time, its own step count in brackets)"
    )
    print("load after:", uptime())


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
