"""A robot with an arm on the default path: TIAGo as published (example-robot-data's tiago.urdf),
planar root, two rolling wheels, the torso, head and arm free, the hand locked (nv = 15,
k = 12). Times the model and problem, then ``gm.integrate`` with its defaults
(``backend="auto"``) over a few steps on a cold cache, printing each progress call and the
``geomech`` log, so that a stall shows where it is.

Run: ``python bench/large_robot.py [steps]`` (default 10 steps of h = 0.01). Before the condition
check of the compiled path was numeric, the first call built a symbolic det(G_D) of the 12 x 12
metric and gave no result in minutes (see bench/README.md for the numbers).
"""

from __future__ import annotations

import importlib.metadata
import logging
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from common import machine

import geomech as gm


def tiago():
    """(tiago.urdf, package dir) of the installed example-robot-data."""
    dist = importlib.metadata.distribution("example-robot-data")
    for f in dist.files or []:
        if str(f).replace("\\", "/").endswith("tiago_description/robots/tiago.urdf"):
            urdf = Path(dist.locate_file(f))
            return urdf, urdf.parents[4]
    raise SystemExit("example-robot-data is not installed")


def main(steps: int = 10) -> bool:
    import os

    import pinocchio as pin

    os.environ["GEOMECH_CACHE"] = tempfile.mkdtemp(prefix="gm-large-robot-")  # a cold cache
    print(machine())
    logging.basicConfig(format="%(relativeCreated)9.0f ms  %(message)s")
    logging.getLogger("geomech").setLevel(logging.DEBUG)
    urdf, package = tiago()
    start = time.perf_counter()
    full = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
    lock = {name: 0.0 for name in full.names if name.startswith("hand_")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = gm.NonholonomicSystem.from_urdf(
            urdf,
            [gm.RollingWheel("wheel_left_link"), gm.RollingWheel("wheel_right_link")],
            root_joint="planar",
            package_dirs=[package],
            lock=lock,
            name="tiago_arm",
        )
        ocp = gm.OptimalControlProblem(system)
    built = time.perf_counter() - start
    print(f"TIAGo with its arm: nq = {system.nq}, nv = {system.nv}, k = {system.k}; model and problem {built:.1f} s")
    rng = np.random.default_rng(0)
    z0 = ocp.state(
        pin.neutral(system.robot.model), y=0.1 * rng.standard_normal(system.k), p_y=0.1 * rng.standard_normal(system.k)
    )
    first = []
    clock = time.perf_counter()

    def progress(i, n):
        seconds = time.perf_counter() - clock
        first.append(seconds)
        print(f"  step {i}/{n} at {seconds:.1f} s", flush=True)

    run = gm.integrate(ocp, z0, steps * 0.01, 0.01, "midpoint", progress=progress)
    total = time.perf_counter() - clock
    print(
        f"gm.integrate, {steps} steps of h = 0.01 (defaults): first step at {first[0]:.1f} s, all {total:.1f} s; "
        f"max |phi_d| = {run.metrics()['max_abs_phi_d']:.1e}"
    )
    return True


if __name__ == "__main__":
    sys.exit(0 if main(int(sys.argv[1]) if len(sys.argv) > 1 else 10) else 1)
