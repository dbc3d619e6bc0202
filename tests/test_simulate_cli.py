"""``geomech simulate`` with inputs (``--u``, ``--u-csv``): the forced run is ``gm.simulate``'s,
the actuators and limits come from the constraints file, bounds are reported, never enforced,
and bad inputs give one line and exit code 2."""

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from test_actuators import car

import geomech as gm
from geomech.cli import main

ROOT = Path(__file__).resolve().parent.parent
CAR_TABLES = (ROOT / "examples" / "parallel_park_car.toml").read_text()  # the car of test_actuators.car()
ACTUATORS = CAR_TABLES[CAR_TABLES.index("[[actuator]]") :]
Q0 = [0.0, 0.0, 0.0, 0.1]  # x, y, heading, steer
T, H, STEPS = 0.5, 0.05, 10


@pytest.fixture(scope="module")
def system():
    return car()


def command(tmp_path, *extra, tables=CAR_TABLES):
    cons = tmp_path / "car.toml"
    cons.write_text(tables)
    return [
        "simulate",
        "--model",
        str(gm.models.model_path("parallel_park_car.urdf")),
        "--constraints",
        str(cons),
        "--root",
        "planar",
        "--q0",
        ",".join(map(repr, Q0)),
        "--T",
        repr(T),
        "--h",
        repr(H),
        "--no-replay",
        "--out",
        str(tmp_path / "o"),
        *extra,
    ]


def numbers(values):
    return ",".join(repr(float(v)) for v in values)


def run(tmp_path, *extra):
    assert main(command(tmp_path, *extra)) == 0
    out = tmp_path / "o"
    return np.load(out / "trajectory.npz"), json.loads((out / "metrics.json").read_text()), out


def test_a_constant_input_is_gm_simulate(tmp_path, system):
    """--u with --qdot0: the trajectory is gm.simulate's with the same arguments, the inputs
    held over each step (the CSV's last row has none), the work in metrics.json is the
    trajectory's; the default backend ('auto') and the reference loop agree to round-off."""
    q0 = system.configuration(Q0)
    qdot0 = system.basis(q0) @ [0.5, 0.1]  # a velocity in D
    data, metrics, out = run(tmp_path, "--qdot0", numbers(qdot0), "--u", "200,5", "--backend", "python")
    expected = gm.simulate(system, q0, qdot0, T, H, u=[200.0, 5.0], backend="python")
    np.testing.assert_array_equal(data["z"], expected.z)
    assert data["z"].shape == (STEPS + 1, system.nq + system.k) and np.ptp(data["z"][:, 0]) > 0.1
    assert data["u"].shape == (STEPS, 2) and np.all(data["u"] == [200.0, 5.0])
    csv = (out / "trajectory.csv").read_text().splitlines()
    assert csv[0] == "t,root_joint.x,root_joint.y,root_joint.cos,root_joint.sin,steer,y1,y2,u1,u2"
    assert csv[1].endswith(",200.0,5.0") and csv[-1].endswith(",nan,nan") and len(csv) == STEPS + 2
    assert metrics["inputs"] == ["rear_axle_force", "steer_torque"] and metrics["u"] == [200.0, 5.0]
    assert metrics["work"] == pytest.approx(expected.work()[-1], rel=1e-12) and metrics["work"] > 1
    assert metrics["max_abs_energy_error"] == pytest.approx(np.abs(expected.energy_error()).max(), rel=1e-9)
    assert metrics["max_bound_violation"] == 0 and metrics["bound_violations"] == []
    assert len(metrics["z0"]) == system.nq + system.k and "rear_axle_force input in [-300, 300] N" in metrics["limits"]

    auto, _, _ = run(tmp_path, "--qdot0", numbers(qdot0), "--u", "200,5")
    np.testing.assert_allclose(auto["z"], expected.z, rtol=0, atol=1e-12)


def test_y0_is_the_velocity_in_the_basis(tmp_path, system):
    """--y0: the start velocity is rho(q0) y0, as gm.simulate takes it."""
    q0 = system.configuration(Q0)
    y0 = [0.3, -0.2]
    data, _, _ = run(tmp_path, "--y0", numbers(y0), "--u=-100,2", "--backend", "python")
    expected = gm.simulate(system, q0, system.basis(q0) @ y0, T, H, u=[-100.0, 2.0], backend="python")
    np.testing.assert_allclose(data["z"][0, system.nq :], y0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(data["z"], expected.z, rtol=0, atol=1e-12)


def test_inputs_beyond_the_limits_are_applied_and_reported(tmp_path, system, capsys):
    """Nothing clipped: 400 N against the 300 N limit and 60 N m against the URDF's 50 run as
    given (gm.simulate's trajectory, not the clipped one's), metrics.json names the bounds and by
    how much they are exceeded, and stderr warns."""
    q0 = system.configuration(Q0)
    data, metrics, _ = run(tmp_path, "--y0", "0,0", "--u", "400,60", "--backend", "python")
    assert "exceeded by 100" in capsys.readouterr().err
    with pytest.warns(gm.GeomechWarning, match="exceeded by 100"):
        expected = gm.simulate(system, q0, None, T, H, u=[400.0, 60.0], backend="python")
    clipped = gm.simulate(system, q0, None, T, H, u=[300.0, 50.0], backend="python")
    np.testing.assert_array_equal(data["z"], expected.z)
    assert np.abs(data["z"] - clipped.z).max() > 1e-3 and np.all(data["u"] == [400.0, 60.0])
    assert metrics["max_bound_violation"] == pytest.approx(100.0)
    amounts = {v["bound"].split()[0]: v["amount"] for v in metrics["bound_violations"] if "input" in v["bound"]}
    assert amounts == {"rear_axle_force": pytest.approx(100.0), "steer_torque": pytest.approx(10.0)}


def test_inputs_over_the_steps_from_a_csv_file(tmp_path, system):
    """--u-csv: one row per step (a header of names, comments and blank lines skipped), equal to
    gm.simulate with the array."""
    t = np.arange(STEPS) * H
    U = np.column_stack([250.0 * np.cos(t), 3.0 * np.sin(t) - 1.0])
    path = tmp_path / "u.csv"
    rows = "\n".join(f"{a!r}, {b!r}" for a, b in U.tolist())
    path.write_text(f"rear_axle_force,steer_torque\n# N, N m\n\n{rows}\n")
    data, metrics, _ = run(tmp_path, "--y0", "0,0", "--u-csv", str(path), "--backend", "python")
    expected = gm.simulate(system, system.configuration(Q0), None, T, H, u=U, backend="python")
    np.testing.assert_array_equal(data["u"], U)
    np.testing.assert_array_equal(data["z"], expected.z)
    assert metrics["u"] == str(path) and metrics["work"] == pytest.approx(expected.work()[-1], rel=1e-12)


GOOD = "\n".join(["1,2"] * STEPS)


@pytest.mark.parametrize(
    "extra, files, fragment",
    [
        (["--u", "200"], {}, "--u (rear_axle_force, steer_torque) must have 2 numbers, got 1"),
        (["--u", "200,5", "--p0", "0,0,0,0,0,0,0"], {}, "--p0 is for the optimal control (PMP) equations"),
        (["--u", "200,5", "--u-csv", "U"], {"U": GOOD}, "give the inputs once"),
        (["--u-csv", "U"], {"U": "1,2\n3,4\n5,6\n"}, "U: 3 rows of inputs, the grid of --T, --h has 10 steps"),
        (["--u-csv", "U"], {"U": GOOD + "\n1,2"}, "U: 11 rows of inputs, the grid of --T, --h has 10 steps"),
        (
            ["--u-csv", "U"],
            {"U": "# N, N m\n1,2\n1,x\n" + GOOD},
            "U, line 3: expected 2 finite numbers (rear_axle_force, steer_torque), got ['1', 'x']",
        ),
        (["--u-csv", "U"], {"U": "u1,u2\n1,2\n1,2,3\n" + GOOD}, "U, line 3: expected 2 finite numbers"),
        (["--u-csv", "U"], {"U": "1,2\n1\n" + GOOD}, "U, line 2: expected 2 finite numbers"),
        (["--u-csv", "U"], {"U": "-1,x\n" + GOOD}, "U, line 1: expected 2 finite numbers"),
        (["--u-csv", "U"], {"U": "u1,u2\n# N\nF,T\n" + GOOD}, "U, line 3: expected 2 finite numbers"),
        (["--u-csv", "U"], {"U": "1,nan\n" + GOOD}, "U, line 1: expected 2 finite numbers"),
        (["--u-csv", "missing.csv"], {}, "--u-csv: cannot read"),
        (["--u", "1,2", "--backend", "gpu"], {}, "invalid choice: 'gpu'"),
    ],
)
def test_bad_inputs_give_one_line(tmp_path, capsys, extra, files, fragment):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    extra = [str(tmp_path / e) if e in ("U", "missing.csv") else e for e in extra]
    assert main(command(tmp_path, "--y0", "0,0", *extra)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--model", "sleigh", "--q0", "0,0,0", "--y0", "0,0", "--u", "1,1"], "the built-in model 'sleigh' has none"),
        (
            ["--model", "diff-drive", "--q0", "0,0,0,0,0", "--y0", "0,0", "--u-csv", "u.csv"],
            "--u-csv needs actuators (inputs in N and N m), and the built-in model 'diff-drive' has none",
        ),
    ],
)
def test_inputs_without_actuators_say_how_to_declare_them(tmp_path, capsys, argv, fragment):
    assert main(["simulate", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and "one [[actuator]] table per input" in err[0], err


def test_a_urdf_without_actuator_tables_is_refused_with_inputs(tmp_path, capsys):
    assert main(command(tmp_path, "--y0", "0,0", "--u", "1,1", tables=CAR_TABLES.replace(ACTUATORS, ""))) == 2
    err = capsys.readouterr().err.strip()
    assert "car.toml has no [[actuator]] tables" in err and "'frame_force' with frame and axis" in err


def test_bad_actuator_and_limit_tables_name_the_file(tmp_path, capsys):
    for tables, fragment in [
        (CAR_TABLES.replace('joint = "steer"', 'joint = "stear"'), "no joint named 'stear'"),
        (CAR_TABLES + "limits = 'some'\n", "limits"),
    ]:
        assert main(command(tmp_path, "--y0", "0,0", "--u", "1,2", tables=tables)) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--constraints" in err[0] and "car.toml: " in err[0] and fragment in err[0], err


def test_limits_in_the_constraints_file_change_the_bounds(tmp_path):
    """limits: a table of changes, as in a problem file: the steering torque bounded by 4 N m,
    so 5 N m exceeds it by 1; "none" drops every bound (the actuator's own limit removed)."""
    _, metrics, _ = run_tables(tmp_path, CAR_TABLES + "[limits]\nsteer_torque = 4\n")
    assert {v["bound"].split()[0]: v["amount"] for v in metrics["bound_violations"]} == {
        "steer_torque": pytest.approx(1.0)
    }
    _, metrics, _ = run_tables(tmp_path, 'limits = "none"\n' + CAR_TABLES.replace("limit = 300\n", ""))
    assert metrics["limits"] == "no limits" and metrics["max_bound_violation"] == 0


def run_tables(tmp_path, tables):
    assert main(command(tmp_path, "--y0", "0,0", "--u", "200,5", "--backend", "python", tables=tables)) == 0
    out = tmp_path / "o"
    return np.load(out / "trajectory.npz"), json.loads((out / "metrics.json").read_text()), out


def test_without_inputs_the_files_keep_the_costates_and_the_last_control(tmp_path):
    """The PMP run beside it: its CSV has the costates' columns and u* at every node, T included."""
    assert main(command(tmp_path, "--y0", "0.3,0.1", "--backend", "python")) == 0
    csv = (tmp_path / "o" / "trajectory.csv").read_text().splitlines()
    header, last = csv[0].split(","), csv[-1].split(",")
    assert sum(name.startswith("p_") for name in header) == 4 + 2 and header[-2:] == ["u1", "u2"]
    assert len(last) == len(header) and "nan" not in last and len(csv) == STEPS + 2


def test_the_readme_command_runs_as_written(tmp_path, monkeypatch, system):
    """The README's `geomech simulate` with inputs, from the checkout (examples/parallel_park_car.toml
    is the car of tests/test_actuators.py), into a temporary folder."""
    text = (ROOT / "README.md").read_text()
    found = re.search(r"^  (geomech simulate --model models/parallel_park_car\.urdf .*?)\n  ```", text, re.S | re.M)
    argv = shlex.split(found.group(1).replace("\\\n", " "))[1:]
    argv[argv.index("--out") + 1] = str(tmp_path / "o")
    monkeypatch.chdir(ROOT)
    assert main(argv + ["--no-replay", "--backend", "python"]) == 0
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    expected = gm.simulate(system, system.configuration(Q0), None, 2.0, 0.01, u=[200.0, 5.0], backend="python")
    np.testing.assert_array_equal(np.load(tmp_path / "o" / "trajectory.npz")["z"], expected.z)
    assert metrics["work"] == pytest.approx(expected.work()[-1], rel=1e-12)
