"""The command line under bad conditions: output folders published as a set (concurrent runs,
Ctrl-C, SIGTERM, unwritable folders), methods that fail, step-count limits, bad input files and
flags (one line, exit code 2, never a traceback), Python 3.10's TOML parser, log lines."""

import hashlib
import json
import logging
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import geomech.problem
import geomech.reproduce
from geomech.cli import main
from geomech.errors import GeomechInputError, NewtonConvergenceError
from geomech.integrate import MAX_STEPS, MAX_TRAJECTORY_BYTES, time_grid
from geomech.io import MANIFEST, OutputFolder, check_output_folder, write_json
from geomech.models import model_path

INTEGRATE = sys.modules["geomech.integrate"]  # the module (geomech.integrate is the function)

ROOT = Path(__file__).absolute().parent.parent
FIGURES = [
    "fig1_phi_d_runge_kutta_vs_midpoint.png",
    "fig2_phi_d_symplectic.png",
    "fig3_energy_midpoint_vs_rk4.png",
    "fig4_energy_order4.png",
]
QUICK = ["--h", "0.01", "--no-replay"]
PROBLEM = """
model = "sleigh"
T = 1.0
h = 0.1

[start]
q = [0.0, 0.0, 0.0]
y = [0.0, 0.0]

[goal]
q = [1.0, 0.0, 0.0]
y = [0.0, 0.0]
"""


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (relative name -> SHA-256)."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def assert_one_run(folder: Path, names) -> dict:
    """``folder`` holds exactly ``names`` plus the manifest, each as the manifest says."""
    manifest = json.loads((folder / MANIFEST).read_text())
    assert sorted(manifest["files"]) == sorted(names)
    for name, entry in manifest["files"].items():
        data = (folder / name).read_bytes()
        assert len(data) == entry["bytes"] and hashlib.sha256(data).hexdigest() == entry["sha256"], name
    return manifest


def no_leftovers(parent: Path, *names):
    assert sorted(p.name for p in parent.iterdir()) == sorted(names), "staging folder or temporary file left"


def cli(*argv, timeout=300, **kwargs):
    return subprocess.run(
        [sys.executable, "-m", "geomech", *map(str, argv)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        **kwargs,
    )


# -- 1. an output folder holds one run ------------------------------------------------------------
def test_interleaved_runs_publish_one_complete_set(tmp_path):
    out = tmp_path / "out"
    first, second = OutputFolder(out, "test"), OutputFolder(out, "test")
    write_json(first.file("metrics.json"), {"run": "first"})
    first.file("trajectory.csv").write_text("t\n0\n")
    write_json(second.file("metrics.json"), {"run": "second"})
    second.publish()
    assert_one_run(out, ["metrics.json"])
    first.publish()  # finished last: its whole set, nothing of the second run
    manifest = assert_one_run(out, ["metrics.json", "trajectory.csv"])
    assert manifest["run_id"] == first.run_id
    assert json.loads((out / "metrics.json").read_text()) == {"run": "first"}
    no_leftovers(tmp_path, "out")


def test_publishing_keeps_foreign_files_and_drops_the_old_runs(tmp_path):
    out = tmp_path / "out"
    (out / "mine").mkdir(parents=True)
    (out / "mine" / "notes.txt").write_text("keep me")
    (out / "park_solution.png").write_bytes(b"not geomech's")
    (out / "replay.html").write_text("<html>an older run</html>")
    (out / ".fig3_energy_midpoint_vs_rk4.png.k2j3h4.tmp").write_bytes(b"left by a killed run")
    with OutputFolder(out, "test") as folder:
        write_json(folder.file("metrics.json"), {"new": True})
        folder.publish()
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "mine", "park_solution.png"]
    assert (out / "mine" / "notes.txt").read_text() == "keep me"
    assert_one_run(out, ["metrics.json"])
    no_leftovers(tmp_path, "out")


def test_an_unpublished_folder_is_discarded(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(out, "test") as folder:
            folder.file("metrics.json").write_text('{"half": "written"}')
            raise KeyboardInterrupt
    assert (out / "metrics.json").read_text() == "{}"
    no_leftovers(tmp_path, "out")
    with pytest.raises(GeomechInputError, match="not an output file name"):
        OutputFolder(out, "test").file("../escape.txt")


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory):
    """A folder holding a complete earlier ``reproduce`` run, and its snapshot."""
    out = tmp_path_factory.mktemp("previous") / "out"
    assert main(["reproduce", "--out", str(out), "--T", "0.5", *QUICK]) == 0
    return out, snapshot(out)


INTERRUPT_AFTER_FIG1 = textwrap.dedent("""
    import os, signal, sys
    import geomech.viz.figures as figures
    from geomech.cli import main
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    original, calls = figures.series_figure, []
    def series_figure(*args, **kwargs):
        path = original(*args, **kwargs)
        calls.append(path)
        if len(calls) == 1:  # fig1 is written: the signal arrives while the others are drawn
            os.kill(os.getpid(), getattr(signal, sys.argv[1]))
        return path
    figures.series_figure = series_figure
    sys.exit(main(sys.argv[2:]))
""")


@pytest.mark.parametrize("signame, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_leaves_the_previous_run_as_it_was(tmp_path, previous_run, signame, code):
    out = tmp_path / "out"
    out.mkdir()
    for name in snapshot(previous_run[0]):
        (out / name).write_bytes((previous_run[0] / name).read_bytes())
    before = snapshot(out)
    res = subprocess.run(
        [sys.executable, "-c", INTERRUPT_AFTER_FIG1, signame, "reproduce", "--out", str(out), "--T", "0.6", *QUICK],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert res.returncode == code, res.stderr
    assert "Traceback" not in res.stderr and res.stderr.strip().splitlines()[-1].startswith("geomech: ")
    assert snapshot(out) == before
    no_leftovers(tmp_path, "out")


def test_two_reproduce_runs_at_once_leave_one_complete_run(tmp_path):
    out = tmp_path / "out"
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", "geomech", "reproduce", "--out", str(out), "--T", T, *QUICK],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        for T in ("0.5", "0.7")
    ]
    for run in runs:
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
    assert_one_run(out, FIGURES + ["metrics.json"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["settings"]["T"] in (0.5, 0.7)
    no_leftovers(tmp_path, "out")


def test_simulate_whose_replay_fails_keeps_no_old_replay(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    argv = [
        "simulate",
        "--model",
        "sleigh",
        "--q0",
        "0,0,0",
        "--y0",
        "1,0.5",
        "--T",
        "0.2",
        "--h",
        "0.05",
        "--out",
        str(out),
    ]
    out.mkdir()
    (out / "replay.html").write_text("<html>the previous run</html>")

    def failing_replay(*args, **kwargs):
        raise RuntimeError("no viewer")

    monkeypatch.setattr("geomech.viz.replay.replay_html", failing_replay)
    assert main(argv) == 0
    assert_one_run(out, ["trajectory.npz", "trajectory.csv", "metrics.json"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["outputs"]["replay.html"].startswith("skipped: the replay failed (RuntimeError: no viewer)")
    assert "replay.html skipped" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["reproduce", "simulate", "solve"])
@pytest.mark.parametrize("where", ["a file", "under a file", "unwritable"])
def test_an_unusable_out_fails_before_the_work(tmp_path, monkeypatch, capsys, command, where):
    def no_work(*args, **kwargs):
        raise AssertionError("the work started")

    monkeypatch.setattr(geomech.reproduce, "integrate", no_work)
    monkeypatch.setattr(INTEGRATE, "integrate", no_work)
    monkeypatch.setattr(geomech.problem, "shoot", no_work)
    (tmp_path / "file").write_text("x")
    if where == "unwritable":
        if os.geteuid() == 0:  # root writes into read-only folders: use a read-only file system
            out = Path("/proc/geomech-out")
        else:
            (tmp_path / "ro").mkdir(mode=0o555)
            out = tmp_path / "ro" / "out"
    else:
        out = tmp_path / "file" if where == "a file" else tmp_path / "file" / "out"
    problem = tmp_path / "p.toml"
    problem.write_text(PROBLEM)
    argv = {
        "reproduce": ["reproduce", "--T", "1"],
        "simulate": ["simulate", "--model", "sleigh", "--q0", "0,0,0", "--y0", "1,0"],
        "solve": ["solve", str(problem)],
    }[command]
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "output folder" in err[0] and str(out) in err[0], err


def test_out_may_not_be_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for out in (".", "..", str(tmp_path)):
        with pytest.raises(GeomechInputError, match="current folder"):
            check_output_folder(out)
    assert check_output_folder("sub/out") == tmp_path.resolve() / "sub" / "out"


#: a library long enough to interrupt (32 headings, reach 1 m: ~1400 solves) of the sleigh's URDF
#: with its knife edge given twice, so that every process that builds the model warns (the
#: repeated row is dropped)
TWICE = """
model = "{urdf}"
grid_resolution = 0.05
num_of_headings = 32
reach = 1.0
warm_start = false
mirror = false
[[constraint]]
type = "knife_edge"
frame = "blade"
axis = "-y"
[[constraint]]
type = "knife_edge"
frame = "blade"
axis = "-y"
name = "again"
[duration]
speed = 0.5
"""


def test_interrupted_primitives_prints_one_line_and_its_workers_warn_in_one_line(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the workers solve:
    exit 130 and one line (it printed 73 lines and 10 dask tracebacks); the workers' warnings are
    one line each without source lines; no \\r progress updates into a pipe; --out untouched."""
    import signal
    import threading

    from geomech.primitives.solve import cores

    config = tmp_path / "twice.toml"
    config.write_text(TWICE.format(urdf=SLEIGH_URDF))
    out = tmp_path / "out"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "geomech",
            "primitives",
            str(config),
            "--out",
            str(out),
            "--workers",
            str(min(2, cores())),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=ROOT,
        start_new_session=True,
    )
    lines, warned = [], threading.Event()

    def read():
        for raw in process.stderr:
            lines.append(raw.decode())
            if sum("are dependent on the rows" in line for line in lines) >= 2:
                warned.set()  # the main process and a worker have built the model: solving
        warned.set()  # stderr closed: the run ended (the assertions below say how)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        # not every worker: under load dask may hand the first one all the work before the second
        # has built its model; the waits are generous for a loaded machine (they are not timings)
        assert warned.wait(600), "".join(lines)
        assert process.poll() is None, "the library finished before it could be interrupted:\n" + "".join(lines)
        os.killpg(process.pid, signal.SIGINT)
        process.wait(300)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    reader.join(30)
    text = "".join(lines)
    assert process.returncode == 130, text
    # one line each (progress lines are indented): no tracebacks, no source lines, no dask log records
    assert all(line.startswith(("geomech: ", "  ")) for line in lines), text
    assert lines[-1] == "geomech: interrupted\n" and "\r" not in text
    assert sum("geomech: warning: constraint rows ['again'] are dependent" in line for line in lines) >= 2
    assert not out.exists()
    no_leftovers(tmp_path, "twice.toml")


# -- 2. a method that fails does not lose the others ---------------------------------------------
def failing(methods):
    """``integrate`` with a Newton failure at step 7 for ``methods``."""
    real = geomech.reproduce.integrate

    def integrate(ocp, z0, T, h, method, **kwargs):
        if method in methods:
            raise NewtonConvergenceError(
                f"{method}: Newton did not converge at step 7 (t = 0.07, h = 0.01)",
                step=7,
                time=0.07,
                residual=1e3,
                iterations=50,
            )
        return real(ocp, z0, T, h, method, **kwargs)

    return integrate


def test_reproduce_keeps_every_method_that_succeeded(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(geomech.reproduce, "integrate", failing({"rk4", "midpoint"}))
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--T", "0.5", "--h", "0.01"]) == 1
    captured = capsys.readouterr()
    metrics = json.loads((out / "metrics.json").read_text())
    assert {f["method"]: (f["step"], f["time"], f["type"]) for f in metrics["failures"]} == {
        "rk4": (7, 0.07, "NewtonConvergenceError"),
        "midpoint": (7, 0.07, "NewtonConvergenceError"),
    }
    assert all(f["error"].startswith(f"{f['method']}: Newton did not converge") for f in metrics["failures"])
    assert set(metrics["methods"]) == {
        "stormer-verlet",
        "rk2",
        "gauss2",
        "projected-midpoint",
        "stormer-verlet-reversed",
    }
    assert metrics["outputs"]["sleigh.html"] == "skipped: the replay method midpoint failed"
    assert metrics["outputs"]["fig3_energy_midpoint_vs_rk4.png"] == "skipped: midpoint, rk4 failed"
    written = [name for name in FIGURES if metrics["outputs"][name] == "written"]
    assert written == [FIGURES[0], FIGURES[1], FIGURES[3]]
    assert_one_run(out, written + ["metrics.json"])
    assert "rk4" in captured.out and "FAILED at step 7 (t = 0.07)" in captured.out
    assert "geomech: solver failed: rk4: Newton did not converge" in captured.err
    assert "Traceback" not in captured.err


def test_reproduce_where_every_method_fails_leaves_the_folder(tmp_path, monkeypatch, previous_run):
    monkeypatch.setattr(geomech.reproduce, "integrate", failing(set(geomech.integrators.available())))
    out, before = previous_run
    assert main(["reproduce", "--out", str(out), "--T", "0.5", "--h", "0.01"]) == 1
    assert snapshot(out) == before


# -- 3. limits -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "T, h, state_size, fragment",
    [
        (1.0, 1e-9, None, "1e+09 steps"),
        (1.0, 1e-300, None, "1e+300 steps"),
        (1.0, 5e-324, 10, "more than 1e308 steps"),
        (1e7, 1e-3, 10, "800 GB"),
        (100.0, 1e-5, 400, "32 GB (400 floats per sample)"),
    ],
)
def test_time_grid_refuses_huge_grids_up_front(T, h, state_size, fragment):
    start = time.perf_counter()
    with pytest.raises(GeomechInputError) as info:
        time_grid(T, h, state_size=state_size)
    assert fragment in str(info.value) and "use a larger h or a shorter T" in str(info.value)
    assert time.perf_counter() - start < 0.1


def test_time_grid_below_the_caps():
    assert time_grid(1.0, 1.0 / MAX_STEPS).size == MAX_STEPS + 1
    assert time_grid(0.0, 0.1).tolist() == [0.0]
    samples = MAX_TRAJECTORY_BYTES // (8 * 100)
    assert time_grid(samples - 1, 1.0, state_size=100).size == samples
    with pytest.raises(GeomechInputError, match="MAX_TRAJECTORY_BYTES"):
        time_grid(samples, 1.0, state_size=100)
    with pytest.raises(GeomechInputError, match="state_size"):
        time_grid(1.0, 0.1, state_size=0)


# -- 4. bad input: one line, exit code 2, never a traceback ---------------------------------------
SLEIGH = ["simulate", "--model", "sleigh", "--q0", "0,0,0", "--y0", "1,0", "--T", "0.1"]
DISK_URDF = str(model_path("rolling_disk.urdf"))
SLEIGH_URDF = str(model_path("chaplygin_sleigh.urdf"))


def urdf_simulate(urdf, constraints, q0="0,0,0,0"):
    return ["simulate", "--model", urdf, "--constraints", constraints, "--q0", q0, "--y0", "0,0", "--T", "0.1"]


FILES = {
    "binary.toml": bytes(range(256)),
    "latin1.toml": 'model = "sleigh"  # caf\xe9\n'.encode("latin-1"),
    "not_toml.toml": b"T = = 2\n",
    "pi0.toml": PROBLEM.replace("q = [1.0, 0.0, 0.0]", 'q = [1.0, 0.0, "pi/0"]').encode(),
    "tiny_h.toml": PROBLEM.replace("h = 0.1", "h = 4e-8").encode(),
    "radius_string.toml": b'[[constraint]]\ntype = "rolling"\nframe = "wheel"\nradius = "0.5"\n',
    "radius_bool.toml": b'[[constraint]]\ntype = "rolling"\nframe = "wheel"\nradius = true\n',
    "axis_table.toml": b'[[constraint]]\ntype = "knife_edge"\nframe = "blade"\naxis = {x = 1}\n',
    "no_frame.toml": b'[[constraint]]\ntype = "knife_edge"\nframe = "nowhere"\n',
    "extra.toml": b'wheels = 2\n[[constraint]]\ntype = "knife_edge"\nframe = "blade"\n',
}
BAD = [  # argv (FILE: a file of FILES, OUT: a fresh output folder), what the line must name
    (
        SLEIGH + ["--params", "m=abc"],
        "--params: m must be a finite number (or a multiple of pi such as pi/2), got 'abc'",
    ),
    (SLEIGH + ["--params", "=1"], "--params"),
    (SLEIGH + ["--params", "m=1,m=2"], "--params: m is given twice"),
    (SLEIGH + ["--params", "m=-1"], "--params"),
    (SLEIGH + ["--params", "m=nan"], "--params: m must be a finite number"),
    (SLEIGH + ["--T", "0"], "--T must be a finite number > 0"),
    (SLEIGH + ["--T", "nan"], "--T must be a finite number > 0"),
    (SLEIGH + ["--h", "inf"], "--h must be a finite number > 0"),
    (SLEIGH + ["--T", "1e7", "--h", "1e-3"], "steps"),
    (SLEIGH + ["--h", "5e-324"], "steps"),
    (["simulate", "--model", "sleigh", "--q0", "0,0,abc", "--y0", "1,0"], "--q0"),
    (["simulate", "--model", "sleigh", "--q0", "0,0,pi/0", "--y0", "1,0"], "--q0"),
    (["simulate", "--model", "sleigh", "--q0", "0,0,nan", "--y0", "1,0"], "--q0"),
    (["simulate", "--model", "sleigh", "--q0", "0,0,0", "--y0", "1"], "--y0"),
    (SLEIGH + ["--p0", "1,2"], "--p0"),
    (SLEIGH + ["--root", "planar"], "--root"),
    (SLEIGH + ["--lock", "x=0"], "--lock"),
    (SLEIGH + ["--root", "wheel"], "invalid choice"),
    (SLEIGH + ["--out", "."], "current folder"),
    (["simulate", "--model", "sleigh", "--constraints", "c.toml", "--q0", "0,0,0", "--y0", "0,0"], "--constraints"),
    (urdf_simulate(DISK_URDF, "FILE:binary.toml"), "binary.toml"),
    (urdf_simulate(DISK_URDF, "FILE:latin1.toml"), "latin1.toml"),
    (urdf_simulate(DISK_URDF, "FILE:not_toml.toml"), "not_toml.toml"),
    (urdf_simulate(DISK_URDF, "FILE:missing.toml"), "missing.toml"),
    (urdf_simulate(DISK_URDF, "FILE:radius_string.toml"), "radius_string.toml: constraint"),
    (urdf_simulate(DISK_URDF, "FILE:radius_bool.toml"), "radius_bool.toml: constraint[0]"),
    (urdf_simulate(SLEIGH_URDF, "FILE:axis_table.toml", "0,0,0"), "axis_table.toml: constraint"),
    (urdf_simulate(SLEIGH_URDF, "FILE:no_frame.toml", "0,0,0"), "no_frame.toml: constraint"),
    (urdf_simulate(SLEIGH_URDF, "FILE:extra.toml", "0,0,0"), "extra.toml: unknown field 'wheels'"),
    (urdf_simulate(SLEIGH_URDF, "FILE:no_frame.toml", "0,0,0") + ["--lock", "x"], "--lock"),
    (["reproduce", "--T", "1", "--h", "1e-9"], "1e+09 steps"),
    (["reproduce", "--T", "inf"], "--T must be a finite number > 0"),
    (["reproduce", "--replay-method", "leapfrog"], "invalid choice"),
    (["solve", "FILE:missing.toml"], "no problem file"),
    (["solve", "FILE:binary.toml"], "binary.toml"),
    (["solve", "FILE:latin1.toml"], "latin1.toml' is not UTF-8"),
    (["solve", "FILE:not_toml.toml"], "not_toml.toml' is not valid TOML"),
    (["solve", "FILE:"], "cannot read the problem file"),
    (["solve", "FILE:pi0.toml"], "goal.q[2]: divides by zero"),
    (["solve", "FILE:tiny_h.toml"], "h: T = 1 with h = 4e-08 is 2.5e+07 steps"),
]


def materialise(argv, tmp_path):
    for name, data in FILES.items():
        (tmp_path / name).write_bytes(data)
    argv = [str(tmp_path / a[5:]) if a.startswith("FILE:") else a for a in argv]
    return argv if "--out" in argv else argv + ["--out", str(tmp_path / "out")]


@pytest.mark.parametrize("argv, fragment", BAD, ids=[" ".join(a[1:]).replace(str(ROOT), "")[-60:] for a, _ in BAD])
def test_bad_input_one_line_exit_code_2(argv, fragment, tmp_path, monkeypatch, capsys):
    def no_work(*args, **kwargs):
        raise AssertionError("bad input reached the work")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(INTEGRATE, "integrate", no_work)
    monkeypatch.setattr(geomech.reproduce, "integrate", no_work)
    monkeypatch.setattr(geomech.problem, "shoot", no_work)
    code = main(materialise(argv, tmp_path))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("geomech: error: ") and fragment in err[0], err
    assert not (tmp_path / "out").exists()


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    for argv, fragment in BAD[::6]:
        res = cli(*materialise(argv, tmp_path))
        assert res.returncode == 2 and "Traceback" not in res.stderr, (argv, res.stderr)
        assert res.stderr.count("\n") == 1 and fragment in res.stderr, (argv, res.stderr)


def test_a_solver_failure_exits_1_in_one_line(tmp_path):
    # the paper's experiment: the projected midpoint method's Newton iteration fails at t = 54.05
    res = cli(
        "simulate",
        "--model",
        "sleigh",
        "--q0",
        "1,1,pi",
        "--y0",
        "0.05,0.05",
        "--p0",
        "0,1,0,0,0",
        "--T",
        "60",
        "--h",
        "0.005",
        "--method",
        "projected-midpoint",
        "--out",
        tmp_path / "out",
    )
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith("geomech: solver failed: projected-midpoint: Newton did not converge at step")
    assert "Traceback" not in res.stderr
    no_leftovers(tmp_path)


def test_pi_strings_in_flags(tmp_path):
    out = tmp_path / "out"
    assert (
        main(
            [
                "simulate",
                "--model",
                "sleigh",
                "--q0",
                "0,0,pi/2",
                "--y0",
                "1,0",
                "--T",
                "0.1",
                "--out",
                str(out),
                "--no-replay",
            ]
        )
        == 0
    )
    q = np.load(out / "trajectory.npz")["z"][0, :3]
    np.testing.assert_array_equal(q, [0.0, 0.0, np.pi / 2])


# -- 5. Python 3.10: tomli where tomllib is missing ----------------------------------------------
@pytest.mark.skipif(
    sys.version_info >= (3, 11),
    reason="tomllib is in the standard library from Python 3.11: "
    "tomli is needed, and this test runs, on Python 3.10 (.ci/run's 3.10 leg)",
)
def test_toml_files_are_read_by_tomli_where_tomllib_is_missing(tmp_path):
    """On Python 3.10 (no tomllib) every TOML file geomech reads goes through tomli, a dependency
    there (pyproject: tomli>=2; python_version < '3.11'): a problem file, a constraints file and a
    primitives config. Not skipped where tomli is needed: without it, importing geomech.problem
    fails and so does this test."""
    import geomech.problem as problem
    from geomech.primitives import load_config

    assert problem.tomllib.__name__ == "tomli", problem.tomllib
    bvp, options = problem.load_problem(ROOT / "examples" / "park.toml")
    assert bvp.T == 4.0 and options["h"] == 0.05
    assert load_config(ROOT / "examples" / "primitives_sleigh.toml")["num_of_headings"] == 16
    constraints = tmp_path / "constraints.toml"
    constraints.write_text('[[constraint]]\ntype = "knife_edge"\nframe = "blade"\naxis = "-y"\n')
    assert (
        main(
            [
                "simulate",
                "--model",
                SLEIGH_URDF,
                "--constraints",
                str(constraints),
                "--q0",
                "0,0,0",
                "--qdot0",
                "1,0,0.5",
                "--T",
                "0.05",
                "--h",
                "0.05",
                "--out",
                str(tmp_path / "out"),
                "--no-replay",
            ]
        )
        == 0
    )
    with pytest.raises(GeomechInputError, match="not valid TOML"):
        problem.read_toml(_bad_toml(tmp_path), "file", "problem file")


def _bad_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("T = = 2\n")
    return path


# -- 6. the geomech logger on stderr --------------------------------------------------------------
def test_log_records_are_one_line_each(tmp_path, monkeypatch, capsys):
    def solve_problem(*args, **kwargs):
        log = logging.getLogger("geomech.compiled")
        log.info("compiling midpoint for chaplygin_sleigh (first use), cached in /somewhere")
        log.debug("not shown")
        try:
            raise RuntimeError("inner")
        except RuntimeError:
            log.info("a record with\na traceback attached", exc_info=True)
        raise GeomechInputError("stop here")

    monkeypatch.setattr(geomech.problem, "solve_problem", solve_problem)
    for _ in range(2):  # the handler is removed after each run: no doubled lines
        assert main(["solve", "p.toml", "--out", str(tmp_path / "out")]) == 2
        assert capsys.readouterr().err.splitlines() == [
            "geomech: compiling midpoint for chaplygin_sleigh (first use), cached in /somewhere",
            "geomech: a record with a traceback attached",
            "geomech: error: stop here",
        ]
    assert not logging.getLogger("geomech").handlers
