"""The compiled path against the Python reference: every method, three robots, the disk cache
and its integrity, first use (backend="auto"), large-code translation units, errors,
batches, the backend vocabulary and the block-triangular solve."""

import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import geomech as gm
from geomech import compiled, integrators
from geomech.trailers import trailer_chain

from conftest import PAPER_Z0, assert_compiles_without_warnings

METHODS = integrators.available()
STEPS = 30
#: the Python reference loop (integrate() defaults to the compiled path: without the option the
#: comparisons would compare the compiled path with itself, so a missing option must fail)
_PYTHON = {"backend": "python"}


def reference(ocp, z0, T, h, method, **options):
    return gm.integrate(ocp, z0, T, h, method, **_PYTHON, **options)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path_factory.getbasetemp() / "geomech-cache"))


@pytest.fixture(scope="module")
def robots():
    sleigh = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3))
    chain = gm.OptimalControlProblem(trailer_chain(1, trailer_length=0.8))
    disk = gm.OptimalControlProblem(gm.models.rolling_disk(m=1.3, r=0.4))
    rng = np.random.default_rng(7)
    return {
        "sleigh": (sleigh, PAPER_Z0 + 0.3 * rng.standard_normal(10), 0.02),
        "disk": (disk, rng.standard_normal(2 * disk.N), 0.02),
        "trailer_chain": (chain, 0.5 * rng.standard_normal(2 * chain.N), 0.02),
    }


def _relative_difference(a, b):
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


@pytest.mark.parametrize("robot", ["sleigh", "disk", "trailer_chain"])
@pytest.mark.parametrize("name", METHODS)
def test_compiled_agrees_with_the_reference(robots, robot, name):
    ocp, z0, h = robots[robot]
    expected = reference(ocp, z0, STEPS * h, h, name)
    run = compiled.integrate_compiled(ocp, z0, STEPS * h, h, name, backend="compiled")
    assert run.method == expected.method and run.z.shape == expected.z.shape
    np.testing.assert_array_equal(run.t, expected.t)
    assert _relative_difference(run.z, expected.z) < 1e-12
    if integrators.get(name).implicit:
        assert run.newton_iterations.min() >= 1
    else:
        assert not run.newton_iterations.any()


@pytest.mark.parametrize(
    "name, newton",
    [(name, "chord") for name in ("midpoint", "projected-midpoint", "stormer-verlet", "gauss2", "rk4")]
    + [("midpoint", "newton"), ("projected-midpoint", "newton")],
)
def test_newton_modes_agree_with_the_reference(robots, name, newton):
    ocp, z0, h = robots["sleigh"]
    expected = reference(ocp, z0, STEPS * h, h, name)
    run = compiled.integrate_compiled(ocp, z0, STEPS * h, h, name, newton=newton)
    assert _relative_difference(run.z, expected.z) < 1e-12


def test_uneven_final_step_and_progress(robots):
    ocp, z0, _ = robots["sleigh"]
    calls = []
    run = compiled.integrate_compiled(ocp, z0, 0.25, 0.1, "gauss2", progress=lambda i, n: calls.append((i, n)))
    np.testing.assert_allclose(run.t, [0, 0.1, 0.2, 0.25])
    assert calls[-1] == (3, 3)
    assert _relative_difference(run.z, reference(ocp, z0, 0.25, 0.1, "gauss2").z) < 1e-12


def test_cache_is_reused_and_invalidated_when_the_model_changes(tmp_path, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})  # nothing loaded in this process yet
    method = integrators.get("midpoint")

    def build(m):  # a fresh problem: nothing cached in memory
        return compiled.compiled_method(gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=m)), method, "chord")

    first = build(1.0)
    assert first.compiled_now and first.path.parent == tmp_path and first.path.is_file()
    stamp = first.path.stat().st_mtime_ns
    again = build(1.0)
    assert not again.compiled_now and again.path == first.path and first.path.stat().st_mtime_ns == stamp
    changed = build(1.5)
    assert changed.compiled_now and changed.path != first.path
    libraries = [first.path.name, changed.path.name]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(libraries + [name + ".sha256" for name in libraries])
    for path in (first.path, changed.path):  # each library's record is its sha256
        assert Path(str(path) + ".sha256").read_text().strip() == hashlib.sha256(path.read_bytes()).hexdigest()
    compiled._LOADED.clear()  # a new process: found on disk, verified, loaded, not compiled
    disk = build(1.0)
    assert not disk.compiled_now and disk.key == first.key and first.path.stat().st_mtime_ns == stamp


def test_a_cached_lookup_generates_and_compiles_nothing(robots, monkeypatch):
    """Once a problem's library is loaded, later runs on it neither generate C nor compile (the
    lookup's time is measured in bench/first_use.py, not asserted here)."""
    ocp, z0, h = robots["disk"]
    first = compiled.integrate_compiled(ocp, z0, 2 * h, h, "gauss2")  # compiled or loaded once

    def refuse(*args, **kwargs):
        raise AssertionError("a cached lookup generated or compiled code")

    monkeypatch.setattr(compiled.MethodSource, "_generate", refuse)
    monkeypatch.setattr(compiled, "_compile", refuse)
    for _ in range(3):
        again = compiled.integrate_compiled(ocp, z0, 2 * h, h, "gauss2")
        np.testing.assert_array_equal(again.z, first.z)


_DAMAGED_RUN = textwrap.dedent("""
    import json, sys, warnings
    import numpy as np
    import geomech as gm
    from geomech import compiled
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3))
    z0 = np.array(json.loads(sys.argv[1]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = compiled.integrate_compiled(ocp, z0, 0.6, 0.02, "midpoint", backend="compiled")
    expected = gm.integrate(ocp, z0, 0.6, 0.02, "midpoint", backend="python")
    print(json.dumps({"difference": float(np.abs(run.z - expected.z).max()),
                      "warnings": [str(w.message) for w in caught if issubclass(w.category, gm.GeomechWarning)]}))
""")


@pytest.mark.parametrize("damage", ["truncated", "scribbled", "random bytes", "no record"])
def test_a_damaged_library_is_rebuilt_with_one_warning(tmp_path, monkeypatch, damage):
    # the fuzz run's crashes (SIGBUS on a truncated library, SIGSEGV on scribbled bytes, OSError
    # on random bytes): the reload runs in a subprocess, so that a crash fails this test only
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(compiled, "_DIGEST", [])  # the sources' digest now, as the subprocess will see them
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3))
    method = compiled.compiled_method(ocp, integrators.get("midpoint"), "chord")
    path, record = method.path, Path(str(method.path) + ".sha256")
    data = path.read_bytes()
    rng = np.random.default_rng(5)
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 3])
    elif damage == "scribbled":
        scribbled = bytearray(data)
        for i in rng.integers(64, len(data), 200):
            scribbled[i] ^= 0xFF
        path.write_bytes(bytes(scribbled))
    elif damage == "random bytes":
        path.write_bytes(rng.bytes(len(data)))
    else:
        record.unlink()
    z0 = PAPER_Z0 + 0.1
    proc = subprocess.run(
        [sys.executable, "-c", _DAMAGED_RUN, json.dumps(z0.tolist())],
        capture_output=True,
        text=True,
        env={**os.environ, "GEOMECH_CACHE": str(tmp_path)},
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["difference"] < 1e-12
    assert len(result["warnings"]) == 1 and str(path) in result["warnings"][0], result["warnings"]
    assert "sha256" in result["warnings"][0]
    rebuilt = path.read_bytes()  # rebuilt, with a matching record
    assert record.read_text().strip() == hashlib.sha256(rebuilt).hexdigest()


def test_compiling_says_so_on_the_geomech_logger(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.7))
    with caplog.at_level(logging.INFO, logger="geomech"):
        compiled.integrate_compiled(ocp, PAPER_Z0, 0.1, 0.05, "heun")
    lines = [r.getMessage() for r in caplog.records if r.name == "geomech"]
    assert any(
        line.startswith("compiling heun for chaplygin_sleigh (first use") and str(tmp_path) in line for line in lines
    ), lines
    assert any(line.startswith("compiled heun for chaplygin_sleigh in ") for line in lines), lines
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="geomech"):
        compiled.integrate_compiled(
            gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.7)), PAPER_Z0, 0.1, 0.05, "heun"
        )
    assert not [r for r in caplog.records if "compil" in r.getMessage()]  # cached: silent


def test_a_short_first_run_is_the_python_loop_and_compiles_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.9))
    run = compiled.integrate_compiled(ocp, PAPER_Z0, 0.1, 0.01, "midpoint", backend="auto")
    expected = reference(ocp, PAPER_Z0, 0.1, 0.01, "midpoint")
    np.testing.assert_array_equal(run.z, expected.z)  # the reference's steps, bit for bit
    np.testing.assert_array_equal(run.newton_iterations, expected.newton_iterations)
    assert not compiled._BUILDS and not list(tmp_path.glob("*.so"))


def test_first_use_compiles_in_the_background_and_switches(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(compiled, "COMPILE_SECONDS", {level: (1e-6, 0.0) for level in compiled.COMPILE_SECONDS})
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.1))
    z0, steps, h = PAPER_Z0 + 0.05, 60, 0.02

    def progress(i, n):  # hold the run at step 20 until the background compile is done
        if i == 20:
            for build in list(compiled._BUILDS.values()):
                build.result()

    with caplog.at_level(logging.INFO, logger="geomech"):
        run = compiled.integrate_compiled(ocp, z0, steps * h, h, "midpoint", backend="auto", progress=progress)
    expected = reference(ocp, z0, steps * h, h, "midpoint")
    assert _relative_difference(run.z, expected.z) < 1e-12
    compiled_run = compiled.integrate_compiled(ocp, z0, steps * h, h, "midpoint", backend="compiled")
    # steps 0..19 by the Python loop (Newton's iterations), the rest by the library (the chord's)
    np.testing.assert_array_equal(run.newton_iterations[:20], expected.newton_iterations[:20])
    np.testing.assert_array_equal(run.newton_iterations[20:], compiled_run.newton_iterations[20:])
    assert any(r.getMessage().startswith("compiling midpoint for chaplygin_sleigh (first use") for r in caplog.records)
    again = compiled.integrate_compiled(
        gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.1)), z0, steps * h, h, "midpoint", backend="auto"
    )
    np.testing.assert_array_equal(again.z, compiled_run.z)  # a cached library is always used


@pytest.mark.parametrize("name", ["midpoint", "projected-midpoint", "rk4", "stormer-verlet"])
def test_large_code_path_calls_and_translation_units_agree(monkeypatch, tmp_path, name):
    # what large models get: the gradient called (not inlined), large functions in their own
    # translation units, compiled in parallel at their own levels; here forced on the sleigh
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "INLINE_LIMIT", 0)
    monkeypatch.setattr(compiled, "SPLIT_LIMIT", 500)
    monkeypatch.setattr(compiled, "O2_LIMIT", 1000)
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3))
    z0 = PAPER_Z0 + 0.3
    source = compiled.method_source(ocp, name, "chord")
    assert compiled.kernel_view(ocp).vector_field_fn.is_a("MXFunction")  # X_H calls the gradient
    assert len(source.units) > 1 and source.code.count("/* gm_dH_chart:") == 1
    levels = {level for _, _, level in source.units}
    assert ("-O0" in levels) == (name == "projected-midpoint")  # its chord matrix: once per step
    expected = reference(ocp, z0, STEPS * 0.02, 0.02, name)
    run = compiled.integrate_compiled(ocp, z0, STEPS * 0.02, 0.02, name, backend="compiled")
    assert _relative_difference(run.z, expected.z) < 1e-12
    newton = compiled.integrate_compiled(ocp, z0, STEPS * 0.02, 0.02, name, newton="newton", backend="compiled")
    assert _relative_difference(newton.z, expected.z) < 1e-12


def test_compile_estimate_schedules_units_on_parallel_compilers():
    """Properties of the time model, not its formula: one compiler takes the sum of the units'
    times; enough compilers take the longest unit's; anything between lies within the bounds of
    list scheduling (at least the total over the compilers and the longest unit, at most the
    total over the compilers plus the longest unit); larger code and higher levels never take
    less time; a loaded machine never takes less time than an idle one, and a load that leaves
    the compilers a CPU each costs nothing (the time model at a fixed load: ``load=0``)."""
    units = [(900_000, "-O0"), (400_000, "-O1"), (250_000, "-O1"), (120_000, "-O2"), (60_000, "-O2")]
    alone = [compiled.compile_estimate([unit], load=0) for unit in units]
    assert compiled.compile_estimate(units, jobs=1, load=0) == pytest.approx(sum(alone))
    assert compiled.compile_estimate(units, jobs=len(units), load=0) == pytest.approx(max(alone))
    for jobs in (2, 3):
        estimate = compiled.compile_estimate(units, jobs=jobs, load=0)
        assert max(max(alone), sum(alone) / jobs) <= estimate * (1 + 1e-12)
        assert estimate <= sum(alone) / jobs + max(alone)
    sizes = [10_000, 100_000, 1_000_000, 5_000_000]
    for level in ("-O0", "-O1", "-O2"):
        times = [compiled.compile_estimate([(size, level)], load=0) for size in sizes]
        assert all(a < b for a, b in zip(times, times[1:])), level
    for size in sizes:
        by_level = [compiled.compile_estimate([(size, level)], load=0) for level in ("-O0", "-O1", "-O2")]
        assert by_level[0] <= by_level[1] <= by_level[2]
    cpus = os.cpu_count() or 1
    idle = compiled.compile_estimate(units, jobs=1, load=0)
    assert compiled.compile_estimate(units, jobs=1, load=cpus - 1) == pytest.approx(idle)
    loaded = [compiled.compile_estimate(units, jobs=1, load=load) for load in (cpus, 2 * cpus, 8 * cpus)]
    assert idle < loaded[0] < loaded[1] < loaded[2]


def test_newton_failure_is_reported_like_the_reference(robots):
    ocp, _, _ = robots["sleigh"]
    z0 = PAPER_Z0.copy()
    z0[5:] = [30.0, -40.0, 50.0, 20.0, 10.0]
    with pytest.raises(gm.NewtonConvergenceError) as expected:
        reference(ocp, z0, 1.0, 0.5, "midpoint", max_iter=2)
    with pytest.raises(gm.NewtonConvergenceError, match=r"at step 0 \(t = 0.*residual") as info:
        compiled.integrate_compiled(ocp, z0, 1.0, 0.5, "midpoint", max_iter=2)
    assert str(info.value) == str(expected.value)
    assert (info.value.step, info.value.time, info.value.residual) == (
        expected.value.step,
        expected.value.time,
        expected.value.residual,
    )


def test_a_step_the_chord_cannot_converge_is_redone_by_the_reference(robots):
    ocp, z0, _ = robots["sleigh"]
    # max_iter = 2 is too few for the chord iteration but enough for Newton: every step falls back
    expected = reference(ocp, z0, 0.2, 0.02, "gauss2", max_iter=2)
    run = compiled.integrate_compiled(ocp, z0, 0.2, 0.02, "gauss2", max_iter=2, newton="chord")
    assert _relative_difference(run.z, expected.z) < 1e-12
    np.testing.assert_array_equal(run.newton_iterations, expected.newton_iterations)


def test_a_slowly_contracting_chord_is_not_taken_for_converged(paper_ocp):
    # costates ~1e3 (a short-horizon park): the chord contracts by ~0.5 per iteration, where a
    # stall test meant for Newton would accept residuals of 1e-9 (errors of 1e-5 here)
    z0 = np.array([0, 0, 0, 0, 0, 1899.25, 1521.90, -949.63, -136.43, 97.97])
    expected = reference(paper_ocp, z0, 0.5, 0.025, "midpoint")
    for newton in ("chord", "auto"):
        run = compiled.integrate_compiled(paper_ocp, z0, 0.5, 0.025, "midpoint", newton=newton)
        assert _relative_difference(run.z, expected.z) < 1e-12, newton


def test_non_finite_state_is_reported_like_the_reference(robots):
    ocp, _, _ = robots["sleigh"]
    z0 = PAPER_Z0.copy()
    z0[5:] = [1e3, 1e3, 1e3, 1e3, 1e3]
    with pytest.raises(gm.SolverError) as expected:
        reference(ocp, z0, 50.0, 1.0, "rk4")
    with pytest.raises(gm.SolverError) as info:
        compiled.integrate_compiled(ocp, z0, 50.0, 1.0, "rk4")
    assert str(info.value) == str(expected.value)


def test_degenerate_basis_is_reported_like_the_reference():
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(basis=None))
    z0 = ocp.state([0.0, 0.0, 0.0], qdot=[0.0, 0.0, 1.0])
    with pytest.raises(gm.BasisError, match=r"degenerates at step 50 \(t = 1.5708"):
        compiled.integrate_compiled(ocp, z0, np.pi / 2, np.pi / 100, "rk4")


def test_bad_input(robots):
    ocp, z0, _ = robots["sleigh"]
    with pytest.raises(ValueError, match="h must be a finite number > 0"):
        compiled.integrate_compiled(ocp, z0, 1.0, 0.0)
    with pytest.raises(ValueError, match="unknown integration method"):
        compiled.integrate_compiled(ocp, z0, 1.0, 0.1, "leapfrog")
    with pytest.raises(ValueError, match="newton must be one of"):
        compiled.integrate_compiled(ocp, z0, 1.0, 0.1, newton="broyden")
    with pytest.raises(ValueError, match=r"shape \(B, nz\)"):
        gm.integrate_batch(ocp, z0, 1.0, 0.1)
    with pytest.raises(ValueError, match="threads"):
        gm.integrate_batch(ocp, z0[None, :], 1.0, 0.1, threads=0)


def test_mx_problems_are_refused_with_the_way_out(robots):
    ocp, z0, _ = robots["sleigh"]
    quartic = gm.OptimalControlProblem(ocp.system, cost=lambda q, y, u: 0.5 * ca.dot(u, u) + 0.1 * u[0] ** 4)
    assert not compiled.applies(quartic, "midpoint") and compiled.applies(ocp, "midpoint")
    with pytest.raises(ValueError, match="backend='python'"):
        compiled.integrate_compiled(quartic, z0, 0.1, 0.05)


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_equals_separate_runs(robots, threads):
    ocp, z0, h = robots["sleigh"]
    Z0 = z0 + 0.05 * np.random.default_rng(3).standard_normal((5, z0.size))
    runs = gm.integrate_batch(ocp, Z0, STEPS * h, h, "stormer-verlet", threads=threads, backend="compiled")
    assert len(runs) == 5
    for b, run in enumerate(runs):
        alone = compiled.integrate_compiled(ocp, Z0[b], STEPS * h, h, "stormer-verlet")
        np.testing.assert_array_equal(run.z, alone.z)
        np.testing.assert_array_equal(run.newton_iterations, alone.newton_iterations)


def test_block_triangular_solve():
    rng = np.random.default_rng(0)
    n = 7
    for pattern in ("lower", "upper", "permuted", "dense"):
        A = rng.standard_normal((n, n)) + n * np.eye(n)
        if pattern == "lower":
            A = np.tril(A)
        elif pattern == "upper":
            A = np.triu(A)
        elif pattern == "permuted":
            A = np.tril(A)
            A[:3, :3] = rng.standard_normal((3, 3)) + 3 * np.eye(3)  # a 3x3 block on the diagonal
            A = A[rng.permutation(n)][:, rng.permutation(n)]
        S = ca.sparsify(ca.DM(A)).sparsity()
        a, b = ca.SX.sym("a", S.nnz()), ca.SX.sym("b", n)
        x = compiled.solve_block_triangular(ca.SX(S, a), b)
        f = ca.Function("f", [a, b], [x])
        rhs = rng.standard_normal(n)
        np.testing.assert_allclose(
            np.array(f(ca.DM(ca.sparsify(ca.DM(A))).nonzeros(), rhs)).ravel(),
            np.linalg.solve(A, rhs),
            rtol=1e-12,
            atol=1e-12,
        )


def test_suspect_steps_are_flagged_on_the_compiled_path_too(paper_ocp):
    """A step far too large for the chord (the paper's sleigh at h = 3) is redone by the reference,
    whose Newton contraction flags it: the same suspect steps and one warning as the Python loop.

    Not on a knife edge (measured): over T = 18 (steps 0-5) Newton converges every step in at
    most 7 iterations (max_iter = 50); the flagged steps 3 and 5 contract by 1.27 and 1.40, the
    others by at most 0.07 (the limit is 0.5); the chord gives up on every step (the compiled
    run's states equal the reference's). The next step, at t = 18 (the old T = 21), is the edge:
    38 iterations with a contraction of 124, and on some machines no convergence at all."""
    z0 = [1, 1, np.pi, 0.05, 0.05, 0, 1, 0, 0, 0]
    with pytest.warns(gm.GeomechWarning, match="suspect"):
        reference = gm.integrate(paper_ocp, z0, 18, 3.0, "midpoint", backend="python")
    with pytest.warns(gm.GeomechWarning, match="suspect"):
        compiled = gm.integrate(paper_ocp, z0, 18, 3.0, "midpoint", backend="compiled")
    assert reference.newton_iterations.max() <= 10  # far from max_iter
    np.testing.assert_array_equal(reference.suspect_steps, [3, 5])
    np.testing.assert_array_equal(compiled.suspect_steps, reference.suspect_steps)
    assert compiled.metrics()["suspect_steps"] == reference.suspect_steps.size


def _spinning_se2_sleigh():
    """The paper's experiment on the sleigh with a planar root, from t = 15 (the body turns at
    ~100 rad/s there): the chord iteration contracts slowly (by ~0.15 per iteration at h = 0.005)."""
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(root="planar"))
    x, y, th, z1, z2, px, py, pth, p1, p2 = PAPER_Z0
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    z0 = ocp.state(
        ocp.system.configuration([x, y, th]), [z1, z2], p_q=np.concatenate([R.T @ [px, py], [pth]]), p_y=[p1, p2]
    )
    return ocp, gm.integrate(ocp, z0, 15.0, 0.005, "midpoint", backend="compiled").z[-1]


def test_a_slow_chord_is_accelerated_to_the_same_root(tmp_path, monkeypatch):
    """Where the chord contracts slowly (a fast-spinning SE(2) sleigh), Anderson acceleration
    takes fewer iterations than the plain chord and reaches the reference's root (1e-12)."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    ocp, z0 = _spinning_se2_sleigh()
    expected = reference(ocp, z0, 1.0, 0.005, "midpoint")
    accelerated = compiled.integrate_compiled(ocp, z0, 1.0, 0.005, "midpoint", newton="chord", backend="compiled")
    monkeypatch.setattr(compiled, "CHORD_ACCELERATE", 1e300)  # never: the plain chord
    plain = compiled.integrate_compiled(
        gm.OptimalControlProblem(ocp.system), z0, 1.0, 0.005, "midpoint", newton="chord", backend="compiled"
    )
    for run in (accelerated, plain):
        assert _relative_difference(run.z, expected.z) < 1e-12
    assert accelerated.newton_iterations.mean() < 0.75 * plain.newton_iterations.mean()


@pytest.mark.parametrize(
    "name, jacobian, inline",
    [
        ("midpoint", False, True),
        ("projected-midpoint", True, True),
        ("rk4", True, False),
        ("stormer-verlet", False, False),
    ],
)
def test_the_shipped_c_compiles_without_warnings(tmp_path, monkeypatch, name, jacobian, inline):
    """The driver and its kernel templates (geomech/compiled/*.c), filled for a generated kernel,
    compile under -Werror -Wall -Wextra at the levels the library uses (explicit and implicit,
    with and without the step Jacobians, inlined and in translation units of their own)."""
    cc = compiled.compiler()
    if not cc:
        pytest.skip("no C compiler")
    if not inline:
        monkeypatch.setattr(compiled, "INLINE_LIMIT", 0)
        monkeypatch.setattr(compiled, "SPLIT_LIMIT", 500)
        monkeypatch.setattr(compiled, "O2_LIMIT", 1000)
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(root="planar"))
    source = compiled.method_source(ocp, name, "newton" if jacobian else "chord", jacobian=jacobian)
    assert len(source.units) > 1 or inline
    assert_compiles_without_warnings(source.units, cc, tmp_path)


_RULE_HARNESS = r"""
#include <math.h>
#define GM_HELPER static
@RULE@
int gm_rule(double rn, double rp, double drop, double tol, double floor_, int chord) {
  return gm_converged(rn, rp, drop, tol, floor_, chord);
}
"""


def test_the_c_stopping_rule_is_the_python_rule(tmp_path):
    """gm_converged of driver.c, compiled from the shipped file, and the Python rule
    (integrators.base.converged) agree on a grid of residuals, previous residuals and drops
    around every threshold of the rule (tol, floor, half the previous residual, CHORD_STALL),
    with 0, inf and NaN, for the chord and for Newton."""
    import ctypes
    import itertools
    import re

    from geomech.compiled import codegen
    from geomech.integrators import base

    cc = compiled.compiler()
    if not cc:
        pytest.skip("no C compiler")
    rule = re.search(r"^GM_HELPER int gm_converged\(.*?^\}\n", codegen.template("driver.c"), re.M | re.S).group(0)
    source = codegen.fill(_RULE_HARNESS, RULE=codegen.fill(rule, STALL=repr(base.CHORD_STALL)))
    (tmp_path / "rule.c").write_text(source)
    subprocess.run(
        [
            *compiled.settings.compiler_command(cc),
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-shared",
            "-fPIC",
            "rule.c",
            "-o",
            "rule.so",
        ],
        cwd=tmp_path,
        check=True,
    )
    c_rule = ctypes.CDLL(str(tmp_path / "rule.so")).gm_rule
    c_rule.restype = ctypes.c_int
    c_rule.argtypes = [ctypes.c_double] * 5 + [ctypes.c_int]
    tol, floor = 1e-15, base.NEWTON_FLOOR
    levels = [
        0.0,
        tol / 2,
        tol,
        np.nextafter(tol, 1),
        1e-12,
        floor / 3,
        floor,
        np.nextafter(floor, 1),
        1e-3,
        1.0,
        np.inf,
        np.nan,
    ]
    drops = [0.0, base.CHORD_STALL / 2, base.CHORD_STALL, np.nextafter(base.CHORD_STALL, 1), 0.5, 1.0]
    checked = 0
    for rn, chord, drop in itertools.product(levels, (0, 1), drops):
        for rp in levels + [2 * rn, np.nextafter(2 * rn, 0), np.nextafter(2 * rn, np.inf), 3 * rn, 1.5 * rn]:
            expected = base.converged(rn, rp, drop, tol, floor, bool(chord))
            assert bool(c_rule(rn, rp, drop, tol, floor, chord)) == expected, (rn, rp, drop, chord)
            checked += 1
    assert checked > 2000


@pytest.mark.parametrize("robot", ["sleigh", "disk", "trailer_chain"])
def test_the_drivers_condition_bound_is_the_numeric_one(robots, robot):
    """The driver's det(G_D) / trace(G_D)^k at each state (by its Cholesky, gm_condition_bound)
    equals the numeric bound of basis_condition and the determinant over the trace^k by numpy,
    and bounds 1 / cond(G_D) from below."""
    ocp, z0, h = robots[robot]
    hs = np.full(10, h)
    Z, _, _, ratio = compiled.flow_compiled(ocp, z0, hs, "midpoint")
    k = ocp.system.distribution.k
    for z, bound in zip(Z[1:], ratio):
        G = np.array(compiled.basis_metric_function(ocp)(z)).reshape(k, k, order="F")
        assert bound == pytest.approx(np.linalg.det(G) / np.trace(G) ** k, rel=1e-10)
        assert bound == pytest.approx(compiled.basis_condition(ocp, z), rel=1e-12)
        s = np.linalg.svd(G, compute_uv=False)
        assert 0 < bound <= s[-1] / s[0]


_SLOW_COMPILER = """#!/bin/sh
echo $$ >> "$GM_TEST_PIDS"
exec sleep 120
"""

_COMPILE_ONCE = textwrap.dedent("""
    import geomech as gm
    from geomech import compiled, integrators
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.23))
    compiled.compiled_method(ocp, integrators.get("midpoint"), "chord")
""")


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in state


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGKILL"])
def test_a_killed_compile_stops_its_compilers_and_leaves_no_build_folder(tmp_path, signal_name):
    """A process killed while it compiles (interrupted, or killed outright) leaves no compiler
    running and no .gm-build-* folder: the compile process stops its process group (for SIGKILL:
    when it sees its parent gone)."""
    import signal

    if not Path("/proc").is_dir():
        pytest.skip("needs /proc")
    cache, pids = tmp_path / "cache", tmp_path / "pids"
    compiler = tmp_path / "slowcc"
    compiler.write_text(_SLOW_COMPILER)
    compiler.chmod(0o755)
    env = {**os.environ, "GEOMECH_CACHE": str(cache), "CC": str(compiler), "GM_TEST_PIDS": str(pids)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _COMPILE_ONCE], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while not pids.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert pids.exists(), "the compiler never started"
    compilers = [int(line) for line in pids.read_text().split()]
    assert all(_running(pid) for pid in compilers)
    proc.send_signal(getattr(signal, signal_name))
    proc.wait(timeout=60)
    deadline = time.monotonic() + 30
    while any(_running(pid) for pid in compilers) or list(cache.glob(".gm-build-*")):
        assert time.monotonic() < deadline, (compilers, list(cache.glob(".gm-build-*")))
        time.sleep(0.1)
    assert not list(cache.glob("*.so"))


def test_stale_build_folders_are_removed_and_live_ones_kept(tmp_path):
    """A build folder older than STALE_BUILD_SECONDS whose lock nobody holds (a killed process's)
    is removed by the next build; a recent one, and an old one whose compile process holds its
    lock, stay."""
    import fcntl

    from geomech.compiled import build

    old = time.time() - build.STALE_BUILD_SECONDS - 60
    stale, recent, alive = (tmp_path / f".gm-build-{name}" for name in ("stale", "recent", "alive"))
    for folder in (stale, recent, alive):
        folder.mkdir()
        (folder / "gm.c").write_text("int x;")
    os.utime(stale, (old, old))
    os.utime(alive, (old, old))
    with open(alive / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        os.utime(alive, (old, old))
        assert build.clean_stale_builds(tmp_path) == [stale]
    assert not stale.exists() and recent.is_dir() and alive.is_dir()


_SHORT_RUN = textwrap.dedent("""
    import logging, sys
    import numpy as np
    import geomech as gm
    from geomech import compiled
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    compiled.COMPILE_SECONDS = {level: (1e-6, 0.0) for level in compiled.COMPILE_SECONDS}  # always pays
    compiled.ROUGH_MARGIN = 0.0
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.37))
    z0 = np.array([1.0, 1.0, np.pi, 0.05, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])
    gm.integrate(ocp, z0, 0.2, 0.02, "midpoint")
""")


def test_a_background_compile_outlives_a_short_process_and_the_next_one_uses_it(tmp_path):
    """A process that ends before its first-use compile does leaves the compile running: its log
    says so (and never that anything was cached), the library appears in the cache, and the next
    process loads it without compiling."""
    env = {**os.environ, "GEOMECH_CACHE": str(tmp_path)}
    first = subprocess.run([sys.executable, "-c", _SHORT_RUN], env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-3000:]
    lines = first.stdout.splitlines()
    assert any(line.startswith("compiling midpoint for chaplygin_sleigh") for line in lines), lines
    if not any("goes on in process" in line for line in lines):  # the compile won the race: it says so
        assert any(line.startswith("compiled midpoint for chaplygin_sleigh") for line in lines), lines
    deadline = time.monotonic() + 240
    while not list(tmp_path.glob("*.so")) or list(tmp_path.glob(".gm-build-*")):
        assert time.monotonic() < deadline, "the background compile did not finish into the cache"
        time.sleep(0.2)
    second = subprocess.run([sys.executable, "-c", _SHORT_RUN], env=env, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr[-3000:]
    assert not [line for line in second.stdout.splitlines() if "compil" in line], second.stdout


def test_a_compiler_command_with_words_is_split(tmp_path, monkeypatch):
    """CC is split as a shell would: CC="env gcc" (as CC="ccache gcc") runs env with gcc as its
    argument, where the whole string was taken for one program name."""
    cc = compiled.compiler()
    if not cc or not shutil.which("env"):
        pytest.skip("no C compiler")
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", f"env {cc}")
    monkeypatch.setattr(compiled, "_LOADED", {})
    assert compiled.settings.compiler_command(compiled.compiler()) == ["env", cc]
    method = compiled.compiled_method(
        gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.41)), integrators.get("rk4"), "chord"
    )
    assert method.compiled_now and method.path.is_file()
