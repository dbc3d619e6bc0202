"""Tests of geomech.viz.replay_html: offline meshcat HTML replays."""

import base64
import importlib.metadata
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

from geomech.errors import GeomechWarning
from geomech.viz import frames as fr
from geomech.viz import replay as rp  # noqa: E402
from geomech.viz import replay_html  # noqa: E402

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


def embedded(html, element_id):
    m = re.search(rf'<script type="application/json" id="{element_id}">(.*?)</script>', html, re.S)
    assert m, f"no embedded {element_id}"
    return json.loads(m.group(1))


def decode_commands(html):
    """The commands as the page feeds them to meshcat: meshes spliced into their set_object."""
    meshes = [base64.b64decode(s) for s in embedded(html, rp.MESHES_ELEMENT_ID)]
    out = []
    for entry in embedded(html, rp.COMMANDS_ELEMENT_ID):
        if isinstance(entry, str):
            out.append(umsgpack.unpackb(base64.b64decode(entry)))
        else:
            head, index, tail = entry
            raw = base64.b64decode(head) + meshes[index] + base64.b64decode(tail)
            out.append(umsgpack.unpackb(raw))
    return out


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
    gmodel = system.robot.visual_model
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
    np.testing.assert_allclose(pts, frame_positions(system, traj, times, system.trail_frame), atol=1e-5)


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
    code = (
        "import sys, geomech, geomech.viz, geomech.viz.figures, geomech.viz.frames, geomech.urdf_visuals; "
        "bad = [m for m in ('meshcat', 'matplotlib') if m in sys.modules]; assert not bad, bad; print('ok')"
    )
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
        (dict(fps=float("inf")), r"fps must be a positive"),
        (dict(fps="30"), r"fps must be a positive"),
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
needs_chromium = pytest.mark.skipif(
    not os.path.exists(CHROMIUM) and os.environ.get("CI") != "true", reason="no /usr/bin/chromium"
)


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
    # the spoke: a thin bar whose visible area depends on its angle at the frame chromium's virtual
    # clock lands on (28 px seen under load, far more at rest); absent it is 0
    assert near(img, color_of(system, "wheel_1")).sum() > 8


# ------------------------------------------------------------------ Lie-group configurations


def clips_of(commands):
    (anim,) = by_type(commands, "set_animation")
    return {a["path"]: {tr["name"]: tr for tr in a["clip"]["tracks"]} for a in anim["animations"]}


def keyframe_placements(tracks):
    """(K, 4, 4) placements of one clip's position / quaternion keyframes."""
    out = []
    for kp, kq in zip(tracks[".position"]["keys"], tracks[".quaternion"]["keys"]):
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = quat_matrix(kq["value"]), kp["value"]
        out.append(M)
    return np.array(out)


def placements_at(system, configurations):
    """oMg (K, n_geom, 4, 4) for Pinocchio configurations (K, nq)."""
    model, gmodel = system.robot.model, system.robot.visual_model
    data, gdata = model.createData(), pin.GeometryData(gmodel)
    out = []
    for qk in configurations:
        pin.forwardKinematics(model, data, qk)
        pin.updateGeometryPlacements(model, data, gmodel, gdata)
        out.append([gdata.oMg[i].homogeneous.copy() for i in range(gmodel.ngeoms)])
    return np.array(out)


@pytest.fixture(scope="module")
def cart():
    """A planar root (q = x, y, cos, sin) carrying a continuous RUBZ joint (q = cos, sin)."""
    import coal

    model = pin.Model()
    model.name = "cart"
    root = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(root, pin.Inertia.FromBox(1.0, 0.6, 0.3, 0.1), pin.SE3.Identity())
    arm = model.addJoint(root, pin.JointModelRUBZ(), pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.1])), "arm")
    model.appendBodyToJoint(arm, pin.Inertia.FromBox(0.1, 0.4, 0.05, 0.05), pin.SE3.Identity())
    model.addFrame(pin.Frame("tip", arm, pin.SE3(np.eye(3), np.array([0.4, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    visual = pin.GeometryModel()
    visual.addGeometryObject(pin.GeometryObject("body", root, pin.SE3.Identity(), coal.Box(0.6, 0.3, 0.1)))
    visual.addGeometryObject(
        pin.GeometryObject("arm", arm, pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])), coal.Box(0.4, 0.05, 0.05))
    )
    system = types.SimpleNamespace(robot=types.SimpleNamespace(model=model, visual_model=visual), trail_frame="tip")
    t = np.arange(6) / 10.0
    heading, angle = 1.0 * np.arange(6), 2.5 * np.arange(6)  # large turns between samples
    q = np.column_stack([np.cos(t), np.sin(2 * t), np.cos(heading), np.sin(heading), np.cos(angle), np.sin(angle)])
    return system, types.SimpleNamespace(t=t, q=q)


def test_lie_group_configurations_are_interpolated_by_pinocchio(cart, tmp_path):
    system, traj = cart
    model = system.robot.model
    assert (model.nq, model.nv) == (6, 4)
    # fps 20 with samples 0.1 s apart: even frames are samples, odd frames are midpoints
    with pytest.warns(GeomechWarning, match=r"joint 'arm' turns by 2\.5 rad .* no increments"):
        html = replay_html(system, traj, tmp_path / "cart.html", fps=20).read_text()
    commands = decode_commands(html)
    clips = clips_of(commands)
    at_samples = placements_at(system, traj.q)
    midway = np.array([pin.interpolate(model, a, b, 0.5) for a, b in zip(traj.q, traj.q[1:])])
    at_midway = placements_at(system, midway)
    for i, g in enumerate(system.robot.visual_model.geometryObjects):
        replayed = keyframe_placements(clips[rp.visual_path(g.name)])
        assert replayed.shape == (11, 4, 4)
        np.testing.assert_allclose(replayed[0::2], at_samples[:, i], atol=1e-9)
        np.testing.assert_allclose(replayed[1::2], at_midway[:, i], atol=1e-9)
    # the trail: the tip frame through the same configurations
    objects = {c["path"]: c["object"] for c in by_type(commands, "set_object")}
    pts = float32_array(objects[rp.TRAIL_PATH]["geometries"][0]["data"]["attributes"]["position"])
    data, fid = model.createData(), model.getFrameId("tip")
    expected = []
    for k in range(11):
        qk = traj.q[k // 2] if k % 2 == 0 else midway[k // 2]
        pin.forwardKinematics(model, data, qk)
        expected.append(pin.updateFramePlacement(model, data, fid).translation.copy())
    np.testing.assert_allclose(pts.reshape(-1, 3), expected, atol=1e-5)

    # linear interpolation of (cos, sin) would have put the arm elsewhere: the check has teeth
    linear = 0.5 * (traj.q[:-1] + traj.q[1:])
    arm = rp.visual_path("arm")
    off = placements_at(system, linear)[:, 1, :3, 3] - keyframe_placements(clips[arm])[1::2, :3, 3]
    assert np.abs(off).max() > 0.05


def test_non_normalised_configuration_is_refused(cart, tmp_path):
    system, traj = cart
    q = traj.q.copy()
    q[3, 4:6] = [1.0, 0.5]
    with pytest.raises(ValueError, match=r"trajectory\.q\[3\] .*joint 'arm' \(JointModelRUBZ\)"):
        replay_html(system, types.SimpleNamespace(t=traj.t, q=q), tmp_path / "bad.html")
    assert not list(tmp_path.iterdir())
    q = traj.q.copy()
    q[2, 2:4] *= 1 + 1e-9  # round-off is normalised away
    with pytest.warns(GeomechWarning, match="turns by"):
        ok = replay_html(system, types.SimpleNamespace(t=traj.t, q=q), tmp_path / "ok.html")
    html = ok.read_text()
    (first,) = [c for c in by_type(decode_commands(html), "set_transform") if c["path"] == rp.visual_path("body")]
    np.testing.assert_allclose(
        np.reshape(first["matrix"], (4, 4), order="F"), placements_at(system, traj.q[:1])[0, 0], atol=1e-12
    )


def fast_arm(cart, turn=4.0):
    """The cart with its arm turning by ``turn`` rad per sample (more than pi) and the steps'
    increments ``w[k]`` (N, nv): q[k+1] = integrate(q[k], w[k]) with the arm's +turn."""
    system, traj = cart
    model = system.robot.model
    angle = turn * np.arange(traj.t.size)
    q = traj.q.copy()
    q[:, 4:6] = np.column_stack([np.cos(angle), np.sin(angle)])
    w = np.array([pin.difference(model, a, b) for a, b in zip(q, q[1:])])
    assert np.allclose(w[:, 3], turn - 2 * np.pi)  # the shorter way round is the other way
    w[:, 3] = turn
    return system, q, w


def test_increments_show_a_joint_turning_more_than_pi(cart, tmp_path, recwarn):
    system, q, w = fast_arm(cart)
    model, t = system.robot.model, cart[1].t
    traj = types.SimpleNamespace(t=t, q=q, increments=w)
    html = replay_html(system, traj, tmp_path / "fast.html", fps=20).read_text()
    assert not [x for x in recwarn if issubclass(x.category, GeomechWarning)]
    arm = keyframe_placements(clips_of(decode_commands(html))[rp.visual_path("arm")])
    ahead = np.array([pin.integrate(model, a, 0.5 * v) for a, v in zip(q, w)])  # arm +2 rad
    shorter = np.array([pin.interpolate(model, a, b, 0.5) for a, b in zip(q, q[1:])])  # -1.14 rad
    np.testing.assert_allclose(arm[1::2], placements_at(system, ahead)[:, 1], atol=1e-9)
    np.testing.assert_allclose(arm[0::2], placements_at(system, q)[:, 1], atol=1e-9)
    assert np.abs(placements_at(system, shorter)[:, 1, :3, 3] - arm[1::2, :3, 3]).max() > 0.1

    # the same samples without increments: the shorter way, and said so once
    with pytest.warns(GeomechWarning) as caught:
        html = replay_html(system, types.SimpleNamespace(t=t, q=q), tmp_path / "short.html", fps=20).read_text()
    assert len(caught) == 1
    assert re.search(
        r"joint 'arm' turns by 2\.28 rad between samples 0 and 1 .*5 of 5 sample pairs", str(caught[0].message)
    ), caught[0].message
    arm = keyframe_placements(clips_of(decode_commands(html))[rp.visual_path("arm")])
    np.testing.assert_allclose(arm[1::2], placements_at(system, shorter)[:, 1], atol=1e-9)


def test_small_turns_without_increments_do_not_warn(sleigh, tmp_path, recwarn):
    system, traj = sleigh  # a sample every 0.05 s: the heading turns 0.16 rad per sample
    replay_html(system, traj, tmp_path / "s.html")
    assert not [x for x in recwarn if issubclass(x.category, GeomechWarning)]


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda w: w[:-1], r"increments must have shape \(N, nv\) = \(5, 4\).*got \(4, 4\)"),
        (lambda w: w[:, :3], r"increments must have shape \(N, nv\) = \(5, 4\)"),
        (lambda w: np.where(np.arange(w.size).reshape(w.shape) == 9, np.nan, w), r"increments\[2\] .*non-finite"),
        (lambda w: w + np.array([0, 0, 0, 2 * np.pi]) * (np.arange(5)[:, None] == 3), None),  # a whole turn more
        (
            lambda w: w + np.array([0, 0, 0, 0.1]) * (np.arange(5)[:, None] == 3),
            r"increments\[3\] does not lead from q\[3\] to q\[4\].* misses q\[4\] by 0\.1\b",
        ),
        (lambda w: "x", r"trajectory\.increments must be a numeric array"),
    ],
)
def test_increments_are_checked_against_the_samples(cart, tmp_path, change, match):
    system, q, w = fast_arm(cart)
    traj = types.SimpleNamespace(t=cart[1].t, q=q, increments=change(w.copy()))
    if match is None:  # a whole extra turn still leads to the next sample: accepted
        assert replay_html(system, traj, tmp_path / "ok.html").is_file()
        return
    with pytest.raises(ValueError, match=match):
        replay_html(system, traj, tmp_path / "bad.html")
    assert not list(tmp_path.iterdir())


def test_a_folder_as_path_is_named_and_refused(sleigh, tmp_path):
    system, traj = sleigh
    with pytest.raises(ValueError, match=rf"path '{re.escape(str(tmp_path))}' is a folder.*give a file path"):
        replay_html(system, traj, tmp_path)
    assert not list(tmp_path.iterdir())  # no temporary file left behind
    with pytest.raises(ValueError, match="path must be a file path"):
        replay_html(system, traj, 3)


# --------------------------------------------------------------------------- frames cap


def test_fps_too_high_is_capped_with_one_warning(sleigh, tmp_path):
    system, traj = sleigh  # 2 s
    with pytest.warns(GeomechWarning) as caught:
        html = replay_html(system, traj, tmp_path / "fast.html", fps=1e9).read_text()
    used = (rp.MAX_FRAMES - 1) / 2.0
    assert len(caught) == 1
    assert "fps = 1e+09" in str(caught[0].message) and f"fps = {used:.6g}" in str(caught[0].message)
    clips = clips_of(decode_commands(html))
    (anim,) = by_type(decode_commands(html), "set_animation")
    assert {a["clip"]["fps"] for a in anim["animations"]} == {used}
    for tracks in clips.values():
        keys = tracks[".position"]["keys"]
        assert len(keys) == rp.MAX_FRAMES
        assert keys[-1]["time"] / used == pytest.approx(2.0, abs=1e-12)  # still ends at t[-1]
    with pytest.raises(ValueError, match="MAX_FRAMES"):
        rp.sample_times(traj.t, 1e9)


def test_fps_at_the_cap_is_not_changed(sleigh, tmp_path, monkeypatch, recwarn):
    system, traj = sleigh  # 2 s: fps 50 gives frames 0..100
    monkeypatch.setattr(fr, "MAX_FRAMES", 101)
    assert rp.sample_times(traj.t, 50.0)[0].size == 101
    html = replay_html(system, traj, tmp_path / "cap.html", fps=50.0).read_text()
    assert not [w for w in recwarn if issubclass(w.category, GeomechWarning)]
    (anim,) = by_type(decode_commands(html), "set_animation")
    assert {a["clip"]["fps"] for a in anim["animations"]} == {50.0}
    with pytest.warns(GeomechWarning, match=r"fps = 50\b"):  # one more frame is one too many
        html = replay_html(system, traj, tmp_path / "cap.html", fps=50.26).read_text()
    for tracks in clips_of(decode_commands(html)).values():
        assert len(tracks[".position"]["keys"]) == 101


# ------------------------------------------------------------- TIAGo (example-robot-data)


def find_tiago():
    """(tiago.urdf, package dir) of the installed example-robot-data, or None.

    Its URDFs name meshes package://example-robot-data/robots/tiago_description/..., so the
    package dir is the one that holds ``example-robot-data/`` (cmeel's ``share``).
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in dist.files or []:
        if str(f).replace("\\", "/").endswith("tiago_description/robots/tiago.urdf"):
            urdf = Path(dist.locate_file(f))
            return urdf, urdf.parents[4]
    return None


def tiago_or_skip():
    """``(tiago.urdf, package dir)``; skip without example-robot-data (fail with CI=true: it is
    a test dependency)."""
    found = find_tiago()
    if found is None:
        if os.environ.get("CI") == "true":
            pytest.fail("example-robot-data (TIAGo) is a test dependency and is not installed")
        pytest.skip("example-robot-data is not installed")
    return found
