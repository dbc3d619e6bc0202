"""Tests of geomech.viz.replay_html: offline meshcat HTML replays."""

import base64
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import types
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import umsgpack  # meshcat's own dependency: a missing one is a broken install, not a skip

from geomech.viz import replay_html  # noqa: E402
from geomech.viz import replay as rp  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "models"
CHROMIUM = "/usr/bin/chromium"


# ----------------------------------------------------------------------------------- fixtures


def load_system(urdf, trail_frame):
    path = str(MODELS / urdf)
    model = pin.buildModelFromUrdf(path)
    visual = pin.buildGeomFromUrdf(model, path, pin.GeometryType.VISUAL)
    robot = types.SimpleNamespace(model=model, visual_model=visual)
    return types.SimpleNamespace(robot=robot, trail_frame=trail_frame)


def circle(t, period=2.0):
    """A unit circle through the origin, heading tangent to it: (x, y, theta)."""
    th = 2 * np.pi * t / period
    return np.column_stack([np.sin(th), 1 - np.cos(th), th])


@pytest.fixture(scope="module")
def sleigh():
    system = load_system("chaplygin_sleigh.urdf", "blade")
    t = np.linspace(0.0, 2.0, 41)
    return system, types.SimpleNamespace(t=t, q=circle(t))


@pytest.fixture(scope="module")
def disk():
    system = load_system("rolling_disk.urdf", "wheel")
    t = np.linspace(0.0, 1.03, 30)  # 1.03 s at 20 fps: frames 0..20 and a last one at 20.6
    q = np.column_stack([circle(t), 2 * np.pi * t])  # roll = arc length / r, r = 0.5
    return system, types.SimpleNamespace(t=t, q=q)


# ------------------------------------------------------------------------- decoding helpers


def decode_commands(html):
    m = re.search(
        rf'<script type="application/json" id="{rp.COMMANDS_ELEMENT_ID}">(.*?)</script>',
        html,
        re.S,
    )
    assert m, "no embedded command list"
    return [umsgpack.unpackb(base64.b64decode(s)) for s in json.loads(m.group(1))]


def by_type(commands, kind):
    return [c for c in commands if c["type"] == kind]


def float32_array(packed):
    assert packed["type"] == "Float32Array"
    return np.frombuffer(packed["array"].data, dtype=np.float32)


def quat_matrix(xyzw):
    x, y, z, w = xyzw
    return pin.Quaternion(w, x, y, z).normalized().matrix()


def expected_placements(system, trajectory, times):
    """oMg (K, n_geom, 4, 4) at `times`, computed independently of the module."""
    model, gmodel = system.robot.model, system.robot.visual_model
    data, gdata = model.createData(), pin.GeometryData(gmodel)
    out = []
    for tk in times:
        qk = np.array([np.interp(tk, trajectory.t, trajectory.q[:, j]) for j in range(model.nq)])
        pin.forwardKinematics(model, data, qk)
        pin.updateGeometryPlacements(model, data, gmodel, gdata)
        out.append([gdata.oMg[i].homogeneous.copy() for i in range(gmodel.ngeoms)])
    return np.array(out)


def frame_positions(system, trajectory, times, frame):
    model = system.robot.model
    data, fid = model.createData(), model.getFrameId(frame)
    out = []
    for tk in times:
        qk = np.array([np.interp(tk, trajectory.t, trajectory.q[:, j]) for j in range(model.nq)])
        pin.forwardKinematics(model, data, qk)
        out.append(pin.updateFramePlacement(model, data, fid).translation.copy())
    return np.array(out)


# -------------------------------------------------------------------------- the file itself


@pytest.mark.parametrize(
    "case, fps, times",
    [
        ("sleigh", 30, np.arange(61) / 30),
        ("disk", 20, np.append(np.arange(21) / 20, 1.03)),
    ],
)
def test_file_is_standalone_and_animates_every_geometry(case, fps, times, request, tmp_path):
    system, traj = request.getfixturevalue(case)
    out = replay_html(system, traj, tmp_path / f"{case}.html", fps=fps, title="a <b> replay")
    assert out == tmp_path / f"{case}.html" and out.is_file()
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary file left over
    html = out.read_text(encoding="utf-8")

    # standalone: the viewer script is inlined, nothing is loaded from elsewhere
    viewer_js = rp._VIEWER_JS.read_text(encoding="utf-8")
    assert len(viewer_js) > 100_000 and viewer_js in html
    assert "new MeshCat.Viewer" in html
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", html, re.I)
    assert ".connect(" not in html.split(viewer_js)[1]  # no websocket to a server
    assert "<title>a &lt;b&gt; replay</title>" in html

    commands = decode_commands(html)
    model, gmodel = system.robot.model, system.robot.visual_model
    paths = [rp.visual_path(g.name) for g in gmodel.geometryObjects]
    objects = {c["path"]: c["object"] for c in by_type(commands, "set_object")}
    assert set(paths) <= set(objects)

    # geometry and colour of every object
    for g, p in zip(gmodel.geometryObjects, paths):
        obj = objects[p]
        geom, mat = obj["geometries"][0], obj["materials"][0]
        rgb = np.round(255 * np.asarray(g.meshColor[:3])).astype(int)
        assert mat["color"] == (rgb[0] << 16) | (rgb[1] << 8) | rgb[2]
        kind = type(g.geometry).__name__
        if kind == "Box":
            assert geom["type"] == "BoxGeometry"
            dims = [geom["width"], geom["height"], geom["depth"]]
            np.testing.assert_allclose(dims, 2 * np.asarray(g.geometry.halfSide))
        elif kind == "Cylinder":
            assert geom["type"] == "CylinderGeometry"
            assert geom["height"] == pytest.approx(2 * g.geometry.halfLength)
            assert geom["radiusTop"] == geom["radiusBottom"] == pytest.approx(g.geometry.radius)

    # the animation: one clip per object path, len(times) keyframes equal to Pinocchio's oMg
    (anim,) = by_type(commands, "set_animation")
    assert anim["options"]["play"] is True and anim["options"]["repetitions"] > 1e6
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == set(paths)
    expected = expected_placements(system, traj, times)
    first = {c["path"]: c["matrix"] for c in by_type(commands, "set_transform")}
    for i, p in enumerate(paths):
        clip = clips[p]
        assert clip["fps"] == fps
        tracks = {tr["name"]: tr for tr in clip["tracks"]}
        assert set(tracks) == {".position", ".quaternion"}
        assert tracks[".position"]["type"] == "vector3"
        assert tracks[".quaternion"]["type"] == "quaternion"
        for tr in tracks.values():
            assert len(tr["keys"]) == len(times)
            np.testing.assert_allclose([k["time"] for k in tr["keys"]], times * fps, atol=1e-9)
        keys = zip(tracks[".position"]["keys"], tracks[".quaternion"]["keys"])
        for k, (kp, kq) in enumerate(keys):
            np.testing.assert_allclose(kp["value"], expected[k, i, :3, 3], atol=1e-9)
            np.testing.assert_allclose(quat_matrix(kq["value"]), expected[k, i, :3, :3], atol=1e-9)
        # initial pose, column-major as three.js reads it
        initial = np.reshape(first[p], (4, 4), order="F")
        np.testing.assert_allclose(initial, expected[0, i], atol=1e-12)

    # the trail: a line through the trail frame's positions at the replay times
    trail = objects[rp.TRAIL_PATH]
    assert trail["object"]["type"] == "Line"
    pts = float32_array(trail["geometries"][0]["data"]["attributes"]["position"]).reshape(-1, 3)
    np.testing.assert_allclose(
        pts, frame_positions(system, traj, times, system.trail_frame), atol=1e-5
    )


def test_cylinder_axis_is_coal_z_axis(disk, tmp_path):
    """three.js cylinders are along y, coal's along z: the replayed tyre's axis must be the axle."""
    system, traj = disk
    commands = decode_commands(replay_html(system, traj, tmp_path / "d.html").read_text())
    gmodel = system.robot.visual_model
    kinds = [type(g.geometry).__name__ for g in gmodel.geometryObjects]
    (idx,) = [i for i, kind in enumerate(kinds) if kind == "Cylinder"]
    path = rp.visual_path(gmodel.geometryObjects[idx].name)
    obj = {c["path"]: c["object"] for c in by_type(commands, "set_object")}[path]
    intrinsic = np.reshape(obj["object"]["matrix"], (4, 4), order="F")  # three.js: column-major
    transforms = {c["path"]: c["matrix"] for c in by_type(commands, "set_transform")}
    node = np.reshape(transforms[path], (4, 4), order="F")
    expected = expected_placements(system, traj, traj.t[:1])[0, idx]
    threejs_axis = (node @ intrinsic)[:3, :3] @ np.array([0.0, 1.0, 0.0])
    coal_axis = expected[:3, :3] @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(threejs_axis, coal_axis, atol=1e-12)  # same direction, +y -> +z
    np.testing.assert_allclose(np.abs(coal_axis), [0, 1, 0], atol=1e-12)  # the axle at heading 0


def test_trail_frame_argument_overrides_system(sleigh, tmp_path):
    system, traj = sleigh
    html = replay_html(system, traj, tmp_path / "s.html", fps=10, trail_frame="world").read_text()
    objects = {c["path"]: c["object"] for c in by_type(decode_commands(html), "set_object")}
    pts = float32_array(objects[rp.TRAIL_PATH]["geometries"][0]["data"]["attributes"]["position"])
    np.testing.assert_allclose(pts, 0.0)  # the world frame never moves

    no_trail = types.SimpleNamespace(robot=system.robot, trail_frame=None)
    html = replay_html(no_trail, traj, tmp_path / "n.html", fps=10).read_text()
    assert rp.TRAIL_PATH not in {c["path"] for c in decode_commands(html)}


def test_single_sample_is_a_static_scene(sleigh, tmp_path):
    system, _ = sleigh
    traj = types.SimpleNamespace(t=np.array([0.5]), q=np.array([[0.1, 0.2, 0.3]]))
    commands = decode_commands(replay_html(system, traj, tmp_path / "one.html").read_text())
    assert not by_type(commands, "set_animation")
    assert len(by_type(commands, "set_transform")) == system.robot.visual_model.ngeoms


def test_import_geomech_viz_does_not_import_meshcat():
    code = "import sys, geomech.viz; assert 'meshcat' not in sys.modules; print('ok')"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(MODELS.parent)] + sys.path))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


# ---------------------------------------------------------------------------- bad inputs


def _bad(sleigh, **change):
    system, traj = sleigh
    t, q = change.pop("t", traj.t), change.pop("q", traj.q)
    return system, types.SimpleNamespace(t=t, q=q), change


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(q=np.zeros((41, 2))), r"trajectory\.q has 2 columns .* nq = 3"),
        (dict(q=np.zeros((40, 3))), r"trajectory\.q must have shape \(N\+1, nq\) = \(41, 3\)"),
        (
            dict(q=np.where(np.arange(123).reshape(41, 3) == 7, np.nan, 0.0)),
            r"trajectory\.q .*non-finite.*sample 2",
        ),
        (dict(t=np.array([]), q=np.zeros((0, 3))), r"no samples"),
        (dict(t=np.linspace(0, 1, 41)[::-1]), r"trajectory\.t must be strictly increasing"),
        (dict(t=np.full(41, np.inf)), r"trajectory\.t .*non-finite"),
        (dict(fps=0), r"fps must be a positive"),
        (dict(fps=-5.0), r"fps must be a positive"),
        (dict(fps=float("nan")), r"fps must be a positive"),
        (
            dict(trail_frame="sled"),
            r"trail_frame 'sled' is not a frame of model 'chaplygin_sleigh'.*blade",
        ),
    ],
)
def test_bad_inputs_raise_value_error(sleigh, tmp_path, change, match):
    system, traj, kwargs = _bad(sleigh, **change)
    target = tmp_path / "bad.html"
    target.write_text("old")
    with pytest.raises(ValueError, match=match):
        replay_html(system, traj, target, **kwargs)
    assert target.read_text() == "old" and len(list(tmp_path.iterdir())) == 1


def test_unknown_default_trail_frame_is_named(sleigh, tmp_path):
    system, traj = sleigh
    bad = types.SimpleNamespace(robot=system.robot, trail_frame="runner")
    with pytest.raises(ValueError, match=r"system\.trail_frame 'runner'"):
        replay_html(bad, traj, tmp_path / "x.html")


def test_missing_directory_and_failed_write_leave_nothing(sleigh, tmp_path, monkeypatch):
    system, traj = sleigh
    with pytest.raises(ValueError, match="does not exist"):
        replay_html(system, traj, tmp_path / "nope" / "x.html")
    target = tmp_path / "x.html"
    target.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(rp.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        replay_html(system, traj, target)
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["x.html"]


# ------------------------------------------------------------------------ headless render


def chromium_screenshot(html_path, png_path, virtual_time_ms=5000):
    """Screenshot `html_path` with headless chromium after `virtual_time_ms` of virtual time.

    WebGL runs on chromium's software (SwiftShader) fallback with these flags; adding
    ``--use-gl=swiftshader`` gives a blank page here, so it is deliberately absent.
    """
    profile = tempfile.mkdtemp(prefix="geomech-chromium-")
    try:
        args = [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-unsafe-swiftshader",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}",
            f"--virtual-time-budget={virtual_time_ms}",
            "--window-size=800,600",
            f"--screenshot={png_path}",
            Path(html_path).resolve().as_uri(),
        ]
        subprocess.run(args, capture_output=True, timeout=60, check=False)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert Path(png_path).is_file(), "chromium wrote no screenshot"
    import matplotlib.image

    return (matplotlib.image.imread(str(png_path))[..., :3] * 255).astype(float)


def near(image, rgba, tol=40.0):
    """Boolean mask of pixels within `tol` (0..255 RGB distance) of a meshColor."""
    return np.linalg.norm(image - 255 * np.asarray(rgba[:3]), axis=-1) < tol


def color_of(system, name):
    gmodel = system.robot.visual_model
    return np.asarray(gmodel.geometryObjects[gmodel.getGeometryId(name)].meshColor)


# In CI (CI=true) .ci/run installs chromium, so a missing browser fails instead of skipping.
needs_chromium = pytest.mark.skipif(not os.path.exists(CHROMIUM) and os.environ.get("CI") != "true",
                                    reason="no /usr/bin/chromium")


@needs_chromium
def test_screenshot_shows_the_sleigh_moving(sleigh, tmp_path):
    system, traj = sleigh  # period 2 s: screenshots 1 s apart show it on opposite sides
    page = replay_html(system, traj, tmp_path / "sleigh.html")
    shots = [chromium_screenshot(page, tmp_path / f"s{ms}.png", ms) for ms in (3000, 4000)]
    centroids = []
    for img in shots:
        assert img.std() > 5.0, "uniform image: nothing rendered"
        top_left = img[10:40, 10:200].mean(axis=(0, 1))  # background, above the horizon
        assert np.abs(top_left - 255 * np.asarray(rp._BACKGROUND_TOP)).max() < 20, top_left
        hull = near(img, color_of(system, "body_0"))
        nose = near(img, color_of(system, "body_1"))
        trail = near(img, [((rp.TRAIL_COLOR >> s) & 255) / 255 for s in (16, 8, 0)])
        assert hull.sum() > 300, f"hull colour not found ({hull.sum()} px)"
        assert nose.sum() > 20, f"nose colour not found ({nose.sum()} px)"
        assert trail.sum() > 80, f"trail colour not found ({trail.sum()} px)"
        centroids.append(np.argwhere(hull).mean(axis=0))
    assert np.linalg.norm(centroids[0] - centroids[1]) > 50, "the sleigh did not move"


@needs_chromium
def test_screenshot_shows_the_disk(disk, tmp_path):
    system, traj = disk
    img = chromium_screenshot(replay_html(system, traj, tmp_path / "disk.html"), tmp_path / "d.png")
    assert img.std() > 5.0
    assert near(img, color_of(system, "wheel_0")).sum() > 300  # the tyre (its pixel count depends on the pose)
    assert near(img, color_of(system, "wheel_1")).sum() > 30  # the spoke
