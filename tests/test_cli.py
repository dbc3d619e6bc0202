"""The command line end to end, in quick mode, and its one-line errors."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import geomech as gm
from geomech.cli import main

from conftest import PAPER_Z0

FIGURES = [
    "fig1_phi_d_runge_kutta_vs_midpoint.png",
    "fig2_phi_d_symplectic.png",
    "fig3_energy_midpoint_vs_rk4.png",
    "fig4_energy_order4.png",
]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out), "--T", "1", "--h", "0.01"]) == 0
    return out


def test_reproduce_writes_every_file(reproduced):
    for name in FIGURES + ["metrics.json", "sleigh.html"]:
        path = reproduced / name
        assert path.is_file() and path.stat().st_size > 1000, name
    for name in FIGURES:
        assert (reproduced / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in reproduced.iterdir() if p.name.startswith(".")], "temporary files left behind"


def test_metrics_agree_with_the_library(reproduced, paper_ocp):
    metrics = json.loads((reproduced / "metrics.json").read_text())
    assert metrics["version"] == gm.__version__
    assert metrics["settings"]["h"] == 0.01 and metrics["settings"]["T"] == 1.0
    assert set(["midpoint", "stormer-verlet", "rk2", "rk4", "gauss2", "projected-midpoint"]) <= set(metrics["methods"])
    for name in ("midpoint", "rk4", "projected-midpoint"):
        run = gm.integrate(paper_ocp, PAPER_Z0, 1.0, 0.01, name)
        expected = run.metrics()
        got = metrics["methods"][name]
        for key in (
            "max_abs_phi_d",
            "final_abs_phi_d",
            "max_abs_energy_error",
            "final_abs_energy_error",
            "newton_iterations_mean",
        ):
            assert got[key] == pytest.approx(expected[key], rel=1e-9, abs=1e-18), (name, key)
        assert got["seconds"] > 0


def test_second_run_overwrites_cleanly(reproduced):
    before = (reproduced / "metrics.json").stat().st_mtime_ns
    assert (
        main(["reproduce", "--out", str(reproduced), "--T", "0.5", "--h", "0.01", "--methods", "rk4", "--no-replay"])
        == 0
    )
    metrics = json.loads((reproduced / "metrics.json").read_text())
    assert metrics["settings"]["T"] == 0.5 and (reproduced / "metrics.json").stat().st_mtime_ns != before


def test_console_script_and_module_help():
    exe = shutil.which("geomech")
    commands = [[sys.executable, "-m", "geomech"]] + ([[exe]] if exe else [])
    for cmd in commands:
        for sub in ([], ["reproduce"], ["simulate"], ["solve"]):
            res = subprocess.run(cmd + sub + ["--help"], capture_output=True, text=True, timeout=120)
            assert res.returncode == 0 and "usage:" in res.stdout, (cmd, sub, res.stderr)


def test_simulate_writes_trajectory_metrics_and_replay(tmp_path):
    out = tmp_path / "sim"
    code = main(
        [
            "simulate",
            "--model",
            "rolling-disk",
            "--q0",
            "0,0,0.3,0",
            "--y0",
            "0.5,1.0",
            "--p0",
            "0,0,0,0,0.1,0.2",
            "--T",
            "0.5",
            "--h",
            "0.05",
            "--method",
            "gauss2",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    data = np.load(out / "trajectory.npz")
    assert data["z"].shape == (11, 12) and data["t"][-1] == pytest.approx(0.5)
    csv = (out / "trajectory.csv").read_text().splitlines()
    assert csv[0].startswith("t,x,y,phi,psi,phidot,psidot") and len(csv) == 12
    assert json.loads((out / "metrics.json").read_text())["method"] == "gauss2"
    assert (out / "replay.html").stat().st_size > 10000


def test_simulate_urdf_with_constraints_file(tmp_path):
    cons = tmp_path / "cons.toml"
    cons.write_text('[[constraint]]\ntype = "knife_edge"\nframe = "blade"\naxis = "-y"\n')
    urdf = gm.models.model_path("chaplygin_sleigh.urdf")
    code = main(
        [
            "simulate",
            "--model",
            str(urdf),
            "--constraints",
            str(cons),
            "--q0",
            "0,0,0",
            "--qdot0",
            "1,0,0.5",
            "--T",
            "0.2",
            "--h",
            "0.05",
            "--out",
            str(tmp_path / "o"),
            "--no-replay",
        ]
    )
    assert code == 0 and (tmp_path / "o" / "trajectory.npz").is_file()


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["reproduce", "--h", "-1"], "--h must be a finite number > 0"),
        (["reproduce", "--h", "abc"], "invalid float value"),
        (["reproduce", "--methods", "leapfrog"], "invalid choice"),
        (["frobnicate"], "invalid choice"),
        (["simulate", "--model", "tricycle", "--q0", "0"], "--model must be"),
        (["simulate", "--model", "sleigh", "--q0", "0,0", "--y0", "0,0"], "--q0: must have 3 entries"),
        (["simulate", "--model", "sleigh", "--q0", "0,0,0", "--qdot0", "0,1,0"], "not in D"),
        (
            ["simulate", "--model", "sleigh", "--q0", "0,0,0", "--y0", "0,0", "--h", "0"],
            "--h must be a finite number > 0",
        ),
        (["simulate", "--model", "sleigh", "--q0", "0,0,0", "--y0", "0,0", "--params", "mass=2"], "--params"),
        (["simulate", "--model", "robot.urdf", "--q0", "0"], "--constraints FILE.toml is required"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_code_2(argv, fragment, tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "geomech"] + argv + ["--out", str(tmp_path / "x")]
        if argv[0] in ("reproduce", "simulate")
        else [sys.executable, "-m", "geomech"] + argv,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert fragment in lines[0]


def test_bad_constraints_file_names_the_field(tmp_path, capsys):
    cons = tmp_path / "cons.toml"
    cons.write_text('[[constraint]]\ntype = "rolling"\nframe = "wheel"\n')
    urdf = gm.models.model_path("rolling_disk.urdf")
    assert (
        main(
            [
                "simulate",
                "--model",
                str(urdf),
                "--constraints",
                str(cons),
                "--q0",
                "0,0,0,0",
                "--y0",
                "0,0",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err  # no radius, and none in the URDF to read it from: the file is named
    assert "cons.toml: constraint" in err and "radius" in err


def test_simulate_urdf_with_root_package_dir_and_lock(tmp_path):
    from test_problem import CART_URDF, WHEELS

    urdf, cons = tmp_path / "cart.urdf", tmp_path / "wheels.toml"
    urdf.write_text(CART_URDF)
    cons.write_text(WHEELS)
    out = tmp_path / "o"
    base = [
        "simulate",
        "--model",
        str(urdf),
        "--constraints",
        str(cons),
        "--root",
        "planar",
        "--y0",
        "1,0.5",
        "--T",
        "0.2",
        "--h",
        "0.05",
        "--out",
        str(out),
        "--no-replay",
    ]
    assert main(base + ["--package-dir", str(tmp_path), "--lock", "mast_joint=pi/4", "--q0", "1,2,pi/2,0,pi"]) == 0
    data = np.load(out / "trajectory.npz")
    np.testing.assert_allclose(data["z"][0, :8], [1, 2, 0, 1, 1, 0, -1, 0], atol=1e-15)
    assert data["z"].shape == (5, 8 + 2 + 5 + 2)
    assert list(data["state_names"][:3]) == ["root_joint.x", "root_joint.y", "root_joint.cos"]
    assert json.loads((out / "metrics.json").read_text())["nq"] == 8
    # Pinocchio's q (nq numbers) instead of coordinates: the same start
    assert main(base + ["--lock", "mast_joint=pi/4", "--q0", "1,2,0,1,1,0,-1,0"]) == 0
    np.testing.assert_allclose(np.load(out / "trajectory.npz")["z"][0, :8], [1, 2, 0, 1, 1, 0, -1, 0], atol=1e-15)


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--package-dir", "no/such/folder"], "package_dirs"),
        (["--lock", "chimney=0"], "lock: no joint named 'chimney'"),
        (["--lock", "mast_joint"], "--lock: expected JOINT=VALUE"),
        (["--q0", "0,0,0,0"], "--q0: must have nq = 9 (Pinocchio's q) or nv = 6 (coordinates) entries"),
    ],
)
def test_bad_urdf_options_give_one_line(tmp_path, capsys, extra, fragment):
    from test_problem import CART_URDF, WHEELS

    (tmp_path / "cart.urdf").write_text(CART_URDF)
    (tmp_path / "wheels.toml").write_text(WHEELS)
    argv = [
        "simulate",
        "--model",
        str(tmp_path / "cart.urdf"),
        "--constraints",
        str(tmp_path / "wheels.toml"),
        "--root",
        "planar",
        "--y0",
        "1,0.5,0",
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(argv + (extra if "--q0" in extra else extra + ["--q0", "0,0,0,0,0,0"])) == 2
    err = [
        line
        for line in capsys.readouterr().err.strip().splitlines()
        if not line.startswith("geomech: warning: constraint rows")
    ]  # two wheels: a dependent row
    assert len(err) == 1 and fragment in err[-1], err


def test_help_names_the_models_constraints_and_velocities():
    """The help a newcomer reads: every built-in model, every constraint type, what --y0 is and
    that --qdot0 is its alternative; the primitives' --scheduler and --workers bounds."""
    from geomech.cli import build_parser
    from geomech.primitives.solve import cores

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    simulate, primitives = sub["simulate"].format_help(), sub["primitives"].format_help()
    flat = " ".join(simulate.split())
    for fragment in (
        "'sleigh', 'rolling-disk', 'diff-drive' or PATH.urdf",
        "'skid_steer'",
        "--qdot0",
        "qdot = rho(q) y",
        "instead of --y0",
        "diff-drive: base_mass, wheel_mass, radius, track",
    ):
        assert fragment in flat, fragment
    flat = " ".join(primitives.split())
    assert "tcp://HOST:PORT" in flat and f"1 to the cores of this machine ({cores()})" in flat


def test_reproduce_header_lists_every_method_it_runs(tmp_path, capsys):
    """The header names the methods that run (the figures' too), as metrics.json records them."""
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--T", "0.05", "--h", "0.01", "--methods", "rk4", "--no-replay"]) == 0
    header = capsys.readouterr().err.splitlines()[0]
    listed = header.split("methods: ", 1)[1].split(", ")
    assert listed == json.loads((out / "metrics.json").read_text())["settings"]["methods"]
    assert listed[0] == "rk4" and "stormer-verlet-reversed" in listed and len(listed) == 6
