"""The compile-time estimate against measured compiles, on a cold cache: the sleigh, the diff
drive (its closed-form basis), TIAGo's base (example-robot-data, everything but the wheels
locked) and the diff drive with its automatic basis; the plain library of three methods and the
library with the Jacobian (shooting's flow) of the midpoint. Prints measured / estimated per
library and the range; the estimate (:func:`geomech.compiled.compile_estimate`, CPU seconds
stretched by the load) is given the machine's load at the start of each compile. Also the
compile's CPU seconds (its compilers and compile process). Foreground compiles (all CPUs), one at
a time.

Run: ``python bench/compile_estimate.py`` (the numbers go to bench/README.md).
"""

from __future__ import annotations

import importlib.metadata
import os
import resource
import sys
import tempfile
import time
import warnings
from pathlib import Path

from common import machine, table

import geomech as gm
from geomech import compiled, integrators


def tiago_base():
    import pinocchio as pin

    dist = importlib.metadata.distribution("example-robot-data")
    urdf = next(
        Path(dist.locate_file(f))
        for f in dist.files
        if str(f).replace("\\", "/").endswith("tiago_description/robots/tiago.urdf")
    )
    full = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
    keep = {"root_joint", "wheel_left_joint", "wheel_right_joint"}
    lock = {full.names[i]: 0.0 for i in range(1, full.njoints) if full.names[i] not in keep}
    lock["torso_lift_joint"] = 0.15
    return gm.NonholonomicSystem.from_urdf(
        urdf,
        [gm.RollingWheel("wheel_left_link"), gm.RollingWheel("wheel_right_link")],
        root_joint="planar",
        package_dirs=[urdf.parents[4]],
        lock=lock,
        name="tiago_base",
    )


MODELS = {
    "sleigh": lambda: gm.models.chaplygin_sleigh(),
    "diff drive": lambda: gm.models.diff_drive(),
    "TIAGo base": tiago_base,
    "automatic-basis cart": lambda: gm.models.diff_drive(basis=None),
}
LIBRARIES = [
    ("midpoint", "chord", False),
    ("projected-midpoint", "chord", False),
    ("rk4", "chord", False),
    ("midpoint", "newton", True),
]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> bool:
    print(machine())
    rows, ratios = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for model, make in MODELS.items():
            system = make()
            for method, mode, jacobian in LIBRARIES:
                os.environ["GEOMECH_CACHE"] = tempfile.mkdtemp(prefix="gm-estimate-")
                compiled._SLOWDOWN[0] = 1.0  # the calibration's own estimate, not this process's correction
                source = compiled.method_source(gm.OptimalControlProblem(system), method, mode, jacobian=jacobian)
                units = [(len(text), level) for _, text, level in source.units]
                load = os.getloadavg()[0]
                estimate = compiled.compile_estimate(units, load=load)
                cpu, start = _children_cpu(), time.perf_counter()
                compiled.compiled_method(source.ocp, integrators.get(method), mode, jacobian=jacobian)
                measured, cpu = time.perf_counter() - start, _children_cpu() - cpu
                ratios.append(measured / estimate)
                rows.append(
                    [
                        model,
                        method + (" + Jacobian" if jacobian else ""),
                        f"{sum(u[0] for u in units) / 1e3:.0f}",
                        " ".join(level for _, level in units),
                        f"{load:.1f}",
                        f"{estimate:.1f}",
                        f"{measured:.1f}",
                        f"{cpu:.1f}",
                        f"{measured / estimate:.2f}",
                    ]
                )
                print(" | ".join(rows[-1]), flush=True)
    print()
    print(
        table(
            ["model", "library", "C kB", "units", "load", "estimate s", "measured s", "CPU s", "measured / estimate"],
            rows,
        )
    )
    inside = sum(1 / 1.5 <= r <= 1.5 for r in ratios)
    print(f"\nmeasured / estimated: {min(ratios):.2f} - {max(ratios):.2f}, {inside} of {len(ratios)} within 1.5x")
    return 1 / 1.5 <= min(ratios) and max(ratios) <= 1.5


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
