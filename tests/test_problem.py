"""Tests of geomech.problem: problem files (TOML), their errors, solving and the written outputs."""

import csv
import math
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from geomech.errors import GeomechInputError
from geomech.problem import load_problem, solve_problem, summary
from geomech.shooting import shoot

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"

FORWARD = """
model = "sleigh"
T = 2.0
h = 0.1

[start]
q = [0.0, 0.0, 0.0]
y = [0.0, 0.0]

[goal]
q = [2.0, 0.0, 0.0]
y = [0.0, 0.0]
"""

OUTPUTS = {"trajectory.npz", "trajectory.csv", "control.csv", "solution.png", "replay.html", "manifest.json"}


def write(tmp_path, text, name="problem.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def replace(text, old, new):
    assert old in text
    return text.replace(old, new)


def test_load_examples():
    bvp, options = load_problem(EXAMPLES / "park.toml")
    assert bvp.system.name == "chaplygin_sleigh" and bvp.T == 4.0
    np.testing.assert_array_equal(bvp.start, np.zeros(5))
    np.testing.assert_array_equal(bvp.goal, [0, 1, 0, 0, 0])
    assert options == {"method": "midpoint", "h": 0.05, "segments": 1}
    bvp, options = load_problem(EXAMPLES / "disk_turn.toml")
    assert bvp.system.name == "rolling_disk" and bvp.T == 2.0
    np.testing.assert_allclose(bvp.goal, [1, 1, math.pi / 2, math.pi, 0, 0], atol=0)
    assert options["segments"] == 2


def test_defaults_and_pi_strings(tmp_path):
    text = replace(FORWARD, "q = [2.0, 0.0, 0.0]", 'q = [2.0, "-pi/2", "0.5*pi"]')
    bvp, options = load_problem(write(tmp_path, replace(text, "h = 0.1\n", "")))
    np.testing.assert_allclose(bvp.goal[:3], [2.0, -math.pi / 2, math.pi / 2], atol=0)
    assert options == {"method": "midpoint", "h": 0.05, "segments": 1}


@pytest.mark.parametrize(
    "old, new, field",
    [
        ('model = "sleigh"', 'model = "unicycle"', "model"),
        ('model = "sleigh"', "", "model"),
        ('model = "sleigh"', 'model = "sleigh"\nspeed = 3', "speed"),
        ("[start]", "[parameters]\nm = -1.0\n[start]", "parameters.m"),
        ("[start]", "[parameters]\nr = 1.0\n[start]", "parameters.r"),
        ("[start]", '[parameters]\nm = "heavy"\n[start]', "parameters.m"),
        ("[start]", "parameters = 1\n[start]", "parameters"),
        ("T = 2.0", "T = -2.0", "T"),
        ("T = 2.0", "T = 0", "T"),
        ("T = 2.0", 'T = "two"', "T"),
        ("T = 2.0", "", "T"),
        ("T = 2.0", "T = inf", "T"),
        ("h = 0.1", "h = 0.0", "h"),
        ("h = 0.1", "h = 0.1\nsegments = 0", "segments"),
        ("h = 0.1", "h = 0.1\nsegments = 2.5", "segments"),
        ("h = 0.1", "h = 0.1\nsegments = 50", "segments"),
        ("h = 0.1", 'h = 0.1\nmethod = "leapfrog"', "method"),
        ("h = 0.1", "h = 0.1\nmax_iter = 0", "max_iter"),
        ("h = 0.1", "h = 0.1\ntol = -1", "tol"),
        ("h = 0.1", "h = 0.1\ntol = 1", "tol"),  # not small: it would report success at once
        ("h = 0.1", "h = 0.1\ntol = 1e308", "tol"),
        ("h = 0.1", "h = 0.1\ntol = 1e-16", "tol"),  # below round-off
        ("[start]\nq = [0.0, 0.0, 0.0]\ny = [0.0, 0.0]\n", "", "start"),
        ("[start]\nq = [0.0, 0.0, 0.0]", "[start]\nq = [0.0, 0.0]", "start.q"),
        ("[start]\nq = [0.0, 0.0, 0.0]", '[start]\nq = [0.0, "x", 0.0]', "start.q[1]"),
        ("[start]\nq = [0.0, 0.0, 0.0]\ny = [0.0, 0.0]", "[start]\nq = [0.0, 0.0, 0.0]", "start"),
        ("[start]\nq = [0.0, 0.0, 0.0]\ny = [0.0, 0.0]", "[start]\ny = [0.0, 0.0]", "start.q"),
        ("[start]\nq = [0.0, 0.0, 0.0]\ny = [0.0, 0.0]", "[start]\nq = [0.0, 0.0, 0.0]\nv = [0.0, 0.0]", "start.v"),
        ("[goal]\nq = [2.0, 0.0, 0.0]\ny = [0.0, 0.0]", "[goal]\nq = [2.0, 0.0, 0.0]\ny = [0.0]", "goal.y"),
        (
            "[goal]\nq = [2.0, 0.0, 0.0]\ny = [0.0, 0.0]",
            "[goal]\nq = [2.0, 0.0, 0.0]\nqdot = [0.0, 1.0, 0.0]",
            "goal.qdot",
        ),  # sideways: not in D
        ("[goal]\nq = [2.0, 0.0, 0.0]\ny = [0.0, 0.0]", "goal = 3", "goal"),
        ("T = 2.0", "T = = 2.0", "file"),  # not TOML
    ],
)
def test_malformed_files_name_the_field(tmp_path, old, new, field):
    path = write(tmp_path, replace(FORWARD, old, new))
    with pytest.raises(GeomechInputError) as info:
        load_problem(path)
    message = str(info.value)
    assert message.startswith(f"{field}: "), message
    assert "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(GeomechInputError, match="^file: no problem file"):
        load_problem(tmp_path / "nowhere.toml")


def test_solve_problem_writes_the_outputs(tmp_path):
    out = tmp_path / "out"
    result = solve_problem(write(tmp_path, FORWARD), out)
    assert result.success and result.residual < 1e-9
    written = {p.name for p in out.iterdir()}
    replay = result.outputs["replay.html"]
    if isinstance(replay, str):  # geomech.viz.replay_html missing or failing is reported, not fatal
        assert replay.startswith("skipped")
        assert written == OUTPUTS - {"replay.html"}
    else:
        assert written == OUTPUTS  # and no temporary files left behind
        assert "<html" in (out / "replay.html").read_text()[:2000].lower()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "problem.toml"]  # no staging folder left
    data = np.load(out / "trajectory.npz")
    traj = result.trajectory
    np.testing.assert_array_equal(data["z"], traj.z)
    np.testing.assert_array_equal(data["u"], result.u)
    assert float(data["cost"]) == result.cost and bool(data["success"])
    with open(out / "trajectory.csv", newline="") as file:
        rows = list(csv.reader(file))
    assert rows[0] == ["t", "x", "y", "theta", "z1", "z2", "p_x", "p_y", "p_theta", "p_z1", "p_z2"]
    np.testing.assert_array_equal(np.array(rows[1:], float), np.column_stack([traj.t, traj.z]))
    with open(out / "control.csv", newline="") as file:
        rows = list(csv.reader(file))
    assert rows[0] == ["t", "u1", "u2"]
    np.testing.assert_array_equal(np.array(rows[1:], float), np.column_stack([traj.t, result.u]))
    assert (out / "solution.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = summary(result)
    assert "success" in text and "cost int C dt = 3.0" in text and "trajectory.npz" in text


def test_a_failed_solve_still_writes_the_best_iterate(tmp_path):
    text = replace(FORWARD, "[goal]\nq = [2.0, 0.0, 0.0]", "[goal]\nq = [0.0, 1.0, 0.0]")
    text = replace(text, "T = 2.0", "T = 4.0\nmax_iter = 2")
    result = solve_problem(write(tmp_path, text), tmp_path / "out", replay=False)
    assert not result.success and result.message.startswith("FAILED")
    assert {p.name for p in (tmp_path / "out").iterdir()} == OUTPUTS - {"replay.html"}
    assert "FAILED" in summary(result)


@pytest.mark.parametrize("name", ["park.toml", "disk_turn.toml"])
def test_examples_solve(tmp_path, name):
    result = solve_problem(EXAMPLES / name, tmp_path, replay=False)
    assert result.success, result.message
    assert result.residual < 1e-9


def test_import_geomech_imports_neither_matplotlib_nor_meshcat():
    code = (
        "import sys, geomech, geomech.shooting, geomech.problem; "
        "bad = [m for m in ('matplotlib', 'meshcat') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": ""})


# -- URDF problem files ----------------------------------------------------------------------
CART_URDF = """<?xml version="1.0"?>
<robot name="cart">
  <link name="base">
    <inertial><origin xyz="0 0 0.1"/><mass value="4.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.1"/></inertial>
    <visual><origin xyz="0 0 0.1"/><geometry><box size="0.4 0.3 0.1"/></geometry></visual>
  </link>
  <link name="left"><inertial><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.03"/></geometry>
    </collision></link>
  <link name="right"><inertial><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.03"/></geometry>
    </collision></link>
  <link name="mast"><inertial><origin xyz="0 0 0.2"/><mass value="0.2"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.0001"/></inertial></link>
  <joint name="left_joint" type="continuous"><parent link="base"/><child link="left"/>
    <origin xyz="0 0.2 0.1"/><axis xyz="0 1 0"/></joint>
  <joint name="right_joint" type="continuous"><parent link="base"/><child link="right"/>
    <origin xyz="0 -0.2 0.1"/><axis xyz="0 1 0"/></joint>
  <joint name="mast_joint" type="revolute"><parent link="base"/><child link="mast"/>
    <origin xyz="-0.1 0 0.15"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""
WHEELS = """
[[constraint]]
type = "rolling"
frame = "left"
radius = 0.1

[[constraint]]
type = "rolling"
frame = "right"
radius = 0.1
"""
CART = (
    """
urdf = "robots/cart.urdf"
root = "planar"
package_dirs = ["robots"]
T = 1.0
h = 0.1

[lock]
mast_joint = "pi/4"
"""
    + WHEELS
    + """
[start]
q = [0.0, 0.0, 0.0, 0.0, 0.0]
y = [0.0, 0.0]

[goal]
q = [0.2, 0.0, 0.0, 2.0, 2.0]
y = [0.0, 0.0]
"""
)


def cart_files(tmp_path, text=CART):
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "robots" / "cart.urdf").write_text(CART_URDF)
    return write(tmp_path, text)


def test_urdf_problem_file(tmp_path):
    bvp, options = load_problem(cart_files(tmp_path))
    system = bvp.system
    assert (system.nq, system.nv, system.k) == (8, 5, 2)  # planar root, two wheels; the mast locked
    assert system.has_planar_base and options == {"method": "midpoint", "h": 0.1, "segments": 1}
    np.testing.assert_allclose(bvp.start, [0, 0, 1, 0, 1, 0, 1, 0, 0, 0], atol=1e-15)
    c, s = math.cos(2.0), math.sin(2.0)
    np.testing.assert_allclose(bvp.goal, [0.2, 0, 1, 0, c, s, c, s, 0, 0], atol=1e-15)
    # Pinocchio's nq numbers give the same points
    raw = replace(CART, "q = [0.2, 0.0, 0.0, 2.0, 2.0]", f"q = [0.2, 0.0, 1.0, 0.0, {c!r}, {s!r}, {c!r}, {s!r}]")
    np.testing.assert_array_equal(load_problem(write(tmp_path, raw, "raw.toml"))[0].goal, bvp.goal)
    # without the lock the mast is a joint of the model: one more velocity, unconstrained
    free = load_problem(
        write(
            tmp_path,
            replace(
                replace(CART, 'mast_joint = "pi/4"', ""),
                "q = [0.2, 0.0, 0.0, 2.0, 2.0]",
                "q = [0.2, 0.0, 0.0, 2.0, 2.0, 0.0]",
            )
            .replace("q = [0.0, 0.0, 0.0, 0.0, 0.0]", "q = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]")
            .replace("y = [0.0, 0.0]", "y = [0.0, 0.0, 0.0]"),
            "free.toml",
        )
    )[0].system
    assert (free.nq, free.nv, free.k) == (9, 6, 3)


@pytest.mark.parametrize(
    "old, new, field",
    [
        ('urdf = "robots/cart.urdf"', 'urdf = "robots/none.urdf"', "urdf"),
        ('urdf = "robots/cart.urdf"', 'urdf = "robots/cart.urdf"\nmodel = "sleigh"', "urdf"),
        ('urdf = "robots/cart.urdf"', "urdf = 3", "urdf"),
        ('root = "planar"', 'root = "floating"', "root"),
        ('package_dirs = ["robots"]', 'package_dirs = ["meshes"]', "package_dirs[0]"),
        ('package_dirs = ["robots"]', 'package_dirs = "robots"', "package_dirs"),
        ('mast_joint = "pi/4"', 'mast_joint = "quarter"', "lock.mast_joint"),
        ('mast_joint = "pi/4"', "chimney = 0.0", "lock"),
        ("h = 0.1", "h = 0.1\nparameters = {m = 1.0}", "parameters"),
        ("radius = 0.1\n\n[[constraint]]", 'radius = "0.1"\n\n[[constraint]]', "constraint"),
        ('frame = "left"', 'frame = "nowhere"', "constraint"),
        ("q = [0.0, 0.0, 0.0, 0.0, 0.0]", "q = [0.0, 0.0, 0.0, 0.0]", "start.q"),
        ("q = [0.0, 0.0, 0.0, 0.0, 0.0]", "q = [0.0, 0.0, 2.0, 0.0, 1.0, 0.0, 1.0, 0.0]", "start.q"),  # cos 2
    ],
)
def test_malformed_urdf_problem_files_name_the_field(tmp_path, old, new, field):
    with pytest.raises(GeomechInputError) as info:
        load_problem(cart_files(tmp_path, replace(CART, old, new)))
    message = str(info.value)
    assert re.match(rf"{re.escape(field)}[:\[ ]", message), message
    assert "\n" not in message


def test_urdf_fields_need_a_urdf(tmp_path):
    for extra in ('root = "planar"', "[lock]\nx = 0.0", WHEELS):
        with pytest.raises(GeomechInputError, match=r"^(root|lock|constraint): only with urdf"):
            load_problem(
                write(
                    tmp_path,
                    FORWARD + "\n" + extra
                    if extra.lstrip().startswith("[")
                    else replace(FORWARD, "T = 2.0", "T = 2.0\n" + extra),
                )
            )
    with pytest.raises(GeomechInputError, match="^constraint: missing"):
        load_problem(cart_files(tmp_path, CART.replace(WHEELS, "")))


def test_urdf_problem_solves(tmp_path):
    out = tmp_path / "out"
    result = solve_problem(cart_files(tmp_path), out, replay=False)
    assert result.success and result.residual < 1e-9, result.message
    traj = result.trajectory
    np.testing.assert_allclose(traj.q[-1], result.bvp.goal[:8], atol=1e-9)
    with open(out / "trajectory.csv", newline="") as file:
        header = next(csv.reader(file))
    assert header[:10] == [
        "t",
        "root_joint.x",
        "root_joint.y",
        "root_joint.cos",
        "root_joint.sin",
        "left_joint.cos",
        "left_joint.sin",
        "right_joint.cos",
        "right_joint.sin",
        "y1",
    ]
    assert header[11:] == [
        "p_root_joint.vx",
        "p_root_joint.vy",
        "p_root_joint.w",
        "p_left_joint",
        "p_right_joint",
        "p_y1",
        "p_y2",
    ]
    assert len(header) == 1 + traj.z.shape[1]
    assert summary(result).startswith("cart: (q, y) [0, 0, 1, 0, 1, 0, 1, 0], [0, 0] -> [0.2, 0, 1, 0, ")


def test_a_mobile_base_problem_with_free_wheels_and_direct_costates(tmp_path):
    """The diff drive's base to an arc end pose, written with angles; its wheels free at the goal
    and the costates started from a coarse direct solve."""
    path = tmp_path / "arc.toml"
    path.write_text("""model = "diff-drive"
T = 2.0
h = 0.1
free = "all but the base"
p0 = "direct"
[start]
q = [0.0, 0.0, 0.0, 0.0, 0.0]
y = [0.0, 0.0]
[goal]
q = [0.487, 0.0987, 0.4, 0.0, 0.0]
y = [0.0, 0.0]
""")
    bvp, options = load_problem(path)
    assert bvp.free == ("left_wheel_joint", "right_wheel_joint") and options["p0"] == "direct"
    result = shoot(bvp, **options)
    assert result.success and result.perturbations == 0, result.message
    np.testing.assert_allclose(bvp.system.pose(result.trajectory.q[-1]), [0.487, 0.0987, 0.4], atol=1e-9)
    for field, text, match in (
        ("free", 'free = ["caster"]', "free: .*not joints"),
        ("free", "free = 3", "free: must be"),
        ("p0", 'p0 = "warm"', "p0: must be"),
    ):
        bad = tmp_path / f"bad_{field}.toml"
        bad.write_text(
            path.read_text().replace(f'{field} = "all but the base"' if field == "free" else 'p0 = "direct"', text)
        )
        with pytest.raises(GeomechInputError, match=match):
            load_problem(bad)
