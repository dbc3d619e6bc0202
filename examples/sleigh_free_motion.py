"""Free motion of the Chaplygin sleigh (centre of mass ahead of the blade): integrate Hamel's
equations with scipy and print the energy and constraint drift.

    python examples/sleigh_free_motion.py [--quick]
"""

import argparse

import numpy as np
from scipy.integrate import solve_ivp

import geomech as gm


def main(quick: bool = False) -> dict:
    sleigh = gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3)
    q0, y0 = np.array([0.0, 0.0, 0.3]), np.array([0.8, 1.5])
    T = 2.0 if quick else 10.0

    def rhs(_, x):
        q, y = x[:3], x[3:]
        return np.concatenate([sleigh.velocity(q, y), sleigh.hamel(q, y)])

    sol = solve_ivp(rhs, (0.0, T), np.concatenate([q0, y0]), method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    ts = np.linspace(0.0, T, 201)
    X = sol.sol(ts).T
    E = np.array([sleigh.energy(x[:3], x[3:]) for x in X])
    constraint = np.array([np.abs(sleigh.constraint_matrix(x[:3]) @ sleigh.velocity(x[:3], x[3:])).max() for x in X])
    result = {"T": T, "energy_drift": float(np.abs(E - E[0]).max()), "constraint_drift": float(constraint.max()),
              "final_state": X[-1]}
    print(f"sleigh (m=2, J=0.5, a=0.3), free motion over T = {T:g}:")
    print(f"  max |E - E0|       = {result['energy_drift']:.3e}  (E0 = {E[0]:.6f})")
    print(f"  max |A(q) qdot|    = {result['constraint_drift']:.3e}")
    print(f"  final (x, y, th)   = {np.round(X[-1, :3], 6).tolist()}")
    print(f"  final (z1, z2)     = {np.round(X[-1, 3:], 6).tolist()}  (yaw rate decays, forward speed grows)")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (T = 2)")
    main(parser.parse_args().quick)
