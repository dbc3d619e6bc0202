"""First use of the compiled path: compile seconds of every registered method on a two-wheel
cart and a four-wheel base (automatic bases), each on a cold cache (a fresh temporary
GEOMECH_CACHE), against the 100-step run on each path:

- ``python``: ``gm.integrate(..., backend="python")`` on a fresh problem (its kernels included);
- ``adaptive cold``: ``backend="auto"`` (what ``gm.integrate`` runs by default) on a fresh
  problem and an empty cache: the Python loop, plus the generation of the C and its cache key;
- ``cached first``: ``backend="auto"`` on a fresh problem, nothing loaded in the process, the
  library in the cache (a new process's first run: generation, key, verification, load, run);
- ``compiled``: the run itself, the library loaded (fastest of 3);
- ``lookup``: the same problem's cache lookup (a 1-step run), fastest of 5.

Also the compile-time estimate (:func:`geomech.compiled.compile_estimate`) next to the measured
seconds, and the translation units' optimisation levels. Targets: every method compiles in
<= 10 s on the cart, <= 30 s on the base; ``adaptive cold`` is never slower than ``python`` by
more than the key's generation.

Run: ``python bench/first_use.py`` (writes ``bench/first_use.png``; ``--quick``: three methods).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
import warnings

import numpy as np
import pinocchio as pin

from common import HERE, machine, pyplot, save_figure, table

import geomech as gm
from geomech import compiled
from geomech.constraints import SkidSteer
from geomech.model import RobotModel

STEPS, H = 100, 0.01


def two_wheel_cart():
    """``gm.models.diff_drive`` with the automatic basis: SE(2) x SO(2) x SO(2), nv = 5, k = 2."""
    return gm.models.diff_drive(basis=None)


def four_wheel_base(radius=0.1, mass=20.0, wheel_mass=1.0):
    """A skid-steer base: x, y, theta joints and four revolute wheels at the corners
    (+-0.25, +-0.2), ``SkidSteer`` (no side slip of the base, each wheel rolls forward), the
    automatic basis: nv = 7, k = 2."""
    model = pin.Model()
    model.name = "four_wheel_base"
    model.gravity = pin.Motion.Zero()
    eye = pin.SE3.Identity()
    jx = model.addJoint(0, pin.JointModelPX(), eye, "x")
    jy = model.addJoint(jx, pin.JointModelPY(), eye, "y")
    base = model.addJoint(jy, pin.JointModelRZ(), eye, "theta")
    model.appendBodyToJoint(base, pin.Inertia(mass, np.zeros(3), np.diag([0.5, 0.8, 1.2])), eye)
    model.addFrame(pin.Frame("base", base, eye, pin.FrameType.OP_FRAME))
    wheels = []
    for i, (x, y) in enumerate([(0.25, 0.2), (0.25, -0.2), (-0.25, 0.2), (-0.25, -0.2)]):
        j = model.addJoint(base, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([x, y, radius])), f"wheel_{i}")
        r2 = wheel_mass * radius**2
        model.appendBodyToJoint(j, pin.Inertia(wheel_mass, np.zeros(3), np.diag([r2 / 4, r2 / 2, r2 / 4])), eye)
        model.addFrame(pin.Frame(f"wheel_{i}", j, eye, pin.FrameType.OP_FRAME))
        wheels.append(f"wheel_{i}")
    robot = RobotModel(model, gravity=False)
    return gm.NonholonomicSystem(
        robot, [SkidSteer("base", wheels, radius=radius, axle="y")], None, name="four_wheel_base"
    )


MODELS = {"two-wheel cart": two_wheel_cart, "four-wheel base": four_wheel_base}


def start_state(ocp, seed=0):
    rng = np.random.default_rng(seed)
    q = ocp.system.random_configuration(seed)
    return np.concatenate([q, 0.1 * rng.standard_normal(ocp.nz - ocp.nq)])


def seconds(fn):
    start = time.perf_counter()
    result = fn()
    return time.perf_counter() - start, result


def wait_for_builds():
    for build in list(compiled._BUILDS.values()):
        try:
            build.result()
        except compiled.CompilerUnavailable:
            pass


def measure(model, name, cold_adaptive, cold_compile):
    """One model and method: a dict of seconds (None where a run failed)."""
    make = MODELS[model]
    row = {}
    os.environ["GEOMECH_CACHE"] = cold_adaptive
    ocp = gm.OptimalControlProblem(make())
    z0 = start_state(ocp)
    try:
        row["adaptive cold"], _ = seconds(
            lambda: compiled.integrate_compiled(ocp, z0, STEPS * H, H, name, backend="auto")
        )
    except gm.SolverError:
        row["adaptive cold"] = None
    row["compiled during it"] = bool(compiled._BUILDS)
    wait_for_builds()
    ocp = gm.OptimalControlProblem(make())
    try:
        row["python"], _ = seconds(lambda: gm.integrate(ocp, z0, STEPS * H, H, name, backend="python"))
    except gm.SolverError:
        row["python"] = None
    os.environ["GEOMECH_CACHE"] = cold_compile
    compiled._LOADED.clear()  # the adaptive run may have compiled it (into its own cache directory)
    ocp = gm.OptimalControlProblem(make())
    row["generate"], source = seconds(lambda: compiled.method_source(ocp, name, "chord"))
    generate, _ = seconds(lambda: source.code)
    row["generate"] += generate
    row["estimate"] = source.estimate
    row["levels"] = " ".join(level for _, _, level in source.units)
    row["kB"] = sum(len(text) for _, text, _ in source.units) / 1e3
    row["compile"], method = seconds(lambda: compiled.compiled_method(ocp, gm.integrators.get(name), "chord"))
    assert method.compiled_now
    try:
        row["compiled"] = min(
            seconds(lambda: compiled.integrate_compiled(ocp, z0, STEPS * H, H, name, backend="compiled"))[0]
            for _ in range(3)
        )
    except gm.SolverError:
        row["compiled"] = None
    compiled._LOADED.clear()  # a new process: nothing loaded
    fresh = gm.OptimalControlProblem(make())
    try:
        row["cached first"], _ = seconds(
            lambda: compiled.integrate_compiled(fresh, z0, STEPS * H, H, name, backend="auto")
        )
        row["lookup"] = min(
            seconds(lambda: compiled.integrate_compiled(fresh, z0, H, H, name, backend="auto"))[0] for _ in range(5)
        )
    except gm.SolverError:
        row["cached first"] = row["lookup"] = None
    return row


def fmt(value, digits=2):
    return "failed" if value is None else f"{value:.{digits}f}"


def main(quick=False):
    methods = ["midpoint", "projected-midpoint", "rk4"] if quick else gm.integrators.available()
    print(machine())
    print(
        f"{STEPS} steps of h = {H}; compile = gcc {', '.join(compiled.CFLAGS)} per unit, "
        f"{os.cpu_count()} parallel compilers; cold caches in fresh temporary directories\n"
    )
    results = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gm.GeomechWarning)
        for model in MODELS:
            cold_adaptive = tempfile.mkdtemp(prefix="gm-first-use-a-")
            cold_compile = tempfile.mkdtemp(prefix="gm-first-use-c-")
            try:
                for name in methods:
                    results[model, name] = row = measure(model, name, cold_adaptive, cold_compile)
                    print(
                        f"{model}, {name}: compile {row['compile']:.1f} s (estimate {row['estimate']:.1f} s), "
                        f"python {fmt(row['python'])} s, adaptive cold {fmt(row['adaptive cold'])} s",
                        flush=True,
                    )
            finally:
                wait_for_builds()
                shutil.rmtree(cold_adaptive, ignore_errors=True)
                shutil.rmtree(cold_compile, ignore_errors=True)
    rows = []
    for (model, name), r in results.items():
        adaptive = fmt(r["adaptive cold"]) + (" *" if r["compiled during it"] else "")
        rows.append(
            [
                model,
                name,
                f"{r['kB']:.0f}",
                r["levels"],
                f"{r['generate']:.2f}",
                f"{r['estimate']:.1f}",
                f"{r['compile']:.1f}",
                fmt(r["python"]),
                adaptive,
                fmt(r["cached first"]),
                fmt(r["compiled"], 4),
                fmt(r["lookup"] and r["lookup"] * 1e3, 1),
            ]
        )
    print()
    print(
        table(
            [
                "model",
                "method",
                "C kB",
                "units' -O",
                "generate s",
                "estimate s",
                "compile s",
                "python s",
                "adaptive cold s",
                "cached first s",
                "compiled s",
                "lookup ms",
            ],
            rows,
        )
    )
    print("\n(*: the adaptive run started a background compile)")
    limits = {"two-wheel cart": 10.0, "four-wheel base": 30.0}
    ok = all(r["compile"] <= limits[model] for (model, _), r in results.items())
    for model, limit in limits.items():
        worst = max((r["compile"], name) for (m, name), r in results.items() if m == model)
        print(f"{model}: slowest compile {worst[1]} {worst[0]:.1f} s (target <= {limit:.0f} s)")
    print(f"targets: {'met' if ok else 'NOT met'}")
    _figure(results, methods)
    return ok


def _figure(results, methods):
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    x = np.arange(len(methods))
    for i, model in enumerate(MODELS):
        axes[0].bar(x + (i - 0.5) * 0.4, [results[model, n]["compile"] for n in methods], 0.4, label=model)
    axes[0].axhline(10, color="C0", ls=":", label="target, cart (10 s)")
    axes[0].axhline(30, color="C1", ls=":", label="target, base (30 s)")
    axes[0].set_ylabel("compile, cold cache [s]")
    axes[0].set_xticks(x, methods, rotation=60, ha="right", fontsize=8)
    axes[0].legend(fontsize=8)
    axes[0].set_title("Compile seconds per method")
    keys = ["python", "adaptive cold", "cached first", "compiled"]
    width = 0.8 / (len(keys) * len(MODELS))
    for i, model in enumerate(MODELS):
        for j, key in enumerate(keys):
            offset = (i * len(keys) + j - (len(keys) * len(MODELS) - 1) / 2) * width
            values = [results[model, n][key] or np.nan for n in methods]
            axes[1].bar(
                x + offset, values, width, color=f"C{j}", alpha=1.0 if i == 0 else 0.5, label=f"{key} ({model})"
            )
    axes[1].set_yscale("log")
    axes[1].set_ylabel(f"{STEPS}-step run [s]")
    axes[1].set_xticks(x, methods, rotation=60, ha="right", fontsize=8)
    axes[1].legend(fontsize=6, ncol=2)
    axes[1].set_title("First and later runs (solid: cart, pale: base)")
    save_figure(fig, HERE / "first_use.png")


if __name__ == "__main__":
    sys.exit(0 if main(quick="--quick" in sys.argv) else 1)
