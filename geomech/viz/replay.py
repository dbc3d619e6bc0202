"""Offline meshcat replays: a standalone HTML file that animates a Pinocchio model's motion.

The file embeds meshcat's viewer script (``meshcat/viewer/dist/main.min.js`` from the installed
``meshcat`` package) and a list of meshcat commands (the ``.lower()`` dicts of
``meshcat.commands.SetObject`` / ``SetTransform`` / ``SetProperty`` / ``SetAnimation``), each packed
with msgpack exactly as meshcat's ZMQ server forwards them to the browser, then base64-encoded. On
load, a small script creates a ``MeshCat.Viewer``, feeds it every command through
``viewer.handle_command_bytearray`` and the animation starts playing (looping). No server is
started and nothing is fetched from the network: the file opens offline.

Embedded data: ``<script type="application/json" id="geomech-replay-commands">`` holds a JSON list
of base64 strings, one msgpack-packed command each, in the order they are replayed.
"""

from __future__ import annotations

import base64
import html
import json
import os
import tempfile
import warnings
from pathlib import Path as _FsPath

import numpy as np
import pinocchio as pin
import umsgpack

import meshcat.animation as mc_anim
import meshcat.commands as mc_cmd
import meshcat.geometry as mc_geom
from meshcat.path import Path as _McPath

from ..errors import GeomechInputError, GeomechWarning

__all__ = [
    "replay_html",
    "sample_times",
    "visual_path",
    "ROOT_PATH",
    "TRAIL_PATH",
    "TRAIL_COLOR",
    "COMMANDS_ELEMENT_ID",
]

#: meshcat path under which every visual geometry object is drawn.
ROOT_PATH = "/geomech/visuals"
#: meshcat path of the trail line.
TRAIL_PATH = "/geomech/trail"
#: id of the ``<script type="application/json">`` element that holds the packed commands.
COMMANDS_ELEMENT_ID = "geomech-replay-commands"

_VIEWER_JS = _FsPath(mc_geom.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"

# three.js builds cylinders and cones along their local y axis; coal / hpp-fcl (and URDF) along z.
# This rotation about x by +90 degrees maps three.js +y onto +z (so a cone's apex stays at +z).
_Y_TO_Z = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

#: colour of the trail line (purple, distinct from the models' materials).
TRAIL_COLOR = 0x8E44AD
# The bundled viewer (main.min.js) takes background colours as RGB floats in [0, 1] (it scales
# them by 255 itself; the older main.js next to it took 0..255).
_BACKGROUND_TOP = [0.93, 0.93, 0.93]
_BACKGROUND_BOTTOM = [0.70, 0.70, 0.72]


def visual_path(name: str) -> str:
    """The meshcat path of the geometry object called ``name`` (``/`` is replaced by ``_``)."""
    return f"{ROOT_PATH}/{name.replace('/', '_')}"


def _rgb_int(rgba) -> int:
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _meshcat_shape(geom):
    """(meshcat geometry, extra intrinsic 4x4 or None) for a coal / hpp-fcl shape, or None."""
    kind = type(geom).__name__
    if kind == "Box":
        return mc_geom.Box([float(2 * h) for h in np.asarray(geom.halfSide).ravel()]), None
    if kind == "Sphere":
        return mc_geom.Sphere(float(geom.radius)), None
    if kind == "Ellipsoid":
        radii = np.asarray(geom.radii, dtype=float).ravel()
        return mc_geom.Sphere(1.0), np.diag(np.hstack((radii, 1.0)))
    if kind == "Cylinder":
        return mc_geom.Cylinder(float(2 * geom.halfLength), float(geom.radius)), _Y_TO_Z
    if kind == "Cone":
        cone = mc_geom.Cylinder(
            float(2 * geom.halfLength), radiusTop=0.0, radiusBottom=float(geom.radius)
        )
        return cone, _Y_TO_Z
    return None


def _set_object_command(geom_obj, path):
    """The lowered ``set_object`` dict of a GeometryObject, or None if its shape is unsupported."""
    shape = _meshcat_shape(geom_obj.geometry)
    if shape is None:
        return None
    geometry, intrinsic = shape
    rgba = np.asarray(geom_obj.meshColor, dtype=float).ravel()
    opacity = float(rgba[3]) if rgba.size > 3 else 1.0
    material = mc_geom.MeshPhongMaterial(color=_rgb_int(rgba), opacity=opacity)
    cmd = mc_cmd.SetObject(geometry, material, _McPath().append(path)).lower()
    if intrinsic is not None:
        # meshcat's Object.lower() flattens its intrinsic transform row-major, while three.js reads
        # ``matrix`` column-major; write it column-major ourselves.
        cmd["object"]["object"]["matrix"] = [float(v) for v in intrinsic.flatten(order="F")]
    return cmd


def _validate(system, trajectory, fps, trail_frame):
    try:
        model = system.robot.model
        gmodel = system.robot.visual_model
    except AttributeError as exc:
        raise GeomechInputError(
            "system must have system.robot.model (pinocchio.Model) and "
            f"system.robot.visual_model (pinocchio.GeometryModel): {exc}"
        ) from None
    if not isinstance(model, pin.Model):
        raise GeomechInputError(f"system.robot.model must be a pinocchio.Model, got {type(model)}")
    if not isinstance(gmodel, pin.GeometryModel):
        raise GeomechInputError(
            f"system.robot.visual_model must be a pinocchio.GeometryModel, got {type(gmodel)}"
        )
    if model.nq != model.nv:
        raise GeomechInputError(
            f"replay_html interpolates q linearly, which needs nq == nv; the model has "
            f"nq = {model.nq}, nv = {model.nv}"
        )

    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)):
        raise GeomechInputError(f"fps must be a positive number, got {fps!r}")
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise GeomechInputError(f"fps must be a positive finite number, got {fps!r}")

    try:
        t = np.asarray(trajectory.t, dtype=float)
        q = np.asarray(trajectory.q, dtype=float)
    except AttributeError as exc:
        raise GeomechInputError(
            f"trajectory must have arrays trajectory.t (N+1,) and trajectory.q (N+1, nq): {exc}"
        ) from None
    except (TypeError, ValueError) as exc:
        raise GeomechInputError(
            f"trajectory.t and trajectory.q must be numeric arrays: {exc}"
        ) from None
    if t.ndim != 1:
        raise GeomechInputError(f"trajectory.t must have shape (N+1,), got {t.shape}")
    if t.size < 1:
        raise GeomechInputError("trajectory has no samples: trajectory.t is empty (need >= 1)")
    if q.ndim != 2 or q.shape[0] != t.size:
        raise GeomechInputError(
            f"trajectory.q must have shape (N+1, nq) = ({t.size}, {model.nq}) to match "
            f"trajectory.t, got {q.shape}"
        )
    if q.shape[1] != model.nq:
        raise GeomechInputError(
            f"trajectory.q has {q.shape[1]} columns but model '{model.name}' has nq = {model.nq}"
        )
    if not np.all(np.isfinite(t)):
        raise GeomechInputError("trajectory.t contains non-finite values (nan or inf)")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise GeomechInputError(
            f"trajectory.t must be strictly increasing; t[{k}] = {t[k]} >= t[{k + 1}] = {t[k + 1]}"
        )
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        raise GeomechInputError(
            f"trajectory.q contains non-finite values (first at sample {bad[0]}, "
            f"coordinate {bad[1]}: {q[tuple(bad)]})"
        )

    source = "trail_frame"
    if trail_frame is None:
        trail_frame = getattr(system, "trail_frame", None)
        source = "system.trail_frame"
    frame_id = None
    if trail_frame is not None:
        if not isinstance(trail_frame, str) or not model.existFrame(trail_frame):
            names = [f.name for f in model.frames]
            raise GeomechInputError(
                f"{source} {trail_frame!r} is not a frame of model '{model.name}'; "
                f"frames: {names}"
            )
        frame_id = model.getFrameId(trail_frame)
    return model, gmodel, t, q, fps, frame_id


def sample_times(t, fps):
    """Replay times for sample times ``t`` (N+1,) at ``fps`` frames per second.

    Returns ``(times, frames)``, both ``(K,)``: ``times = t[0] + frames / fps`` with
    ``frames = 0, 1, ..., floor((t[-1] - t[0]) * fps)`` and, if that does not reach ``t[-1]``, a
    last fractional frame ``(t[-1] - t[0]) * fps`` (so the replay ends at ``t[-1]``).
    ``K = 1`` for a single sample.
    """
    t = np.asarray(t, dtype=float)
    last = float(t[-1] - t[0]) * fps
    frames = np.arange(int(np.floor(last + 1e-9)) + 1, dtype=float)
    if last - frames[-1] > 1e-6:
        frames = np.append(frames, last)
    times = np.minimum(t[0] + frames / fps, t[-1])
    return times, frames


def _camera(points):
    """(camera position, orbit target) in three.js world coordinates (y up) framing ``points``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.5)
    eye = center + radius * np.array([1.2, -1.6, 1.1])
    # meshcat's scene is rotated by -90 degrees about x: world (x, y, z) is three.js (x, z, -y).
    to_three = lambda p: [float(p[0]), float(p[2]), float(-p[1])]  # noqa: E731
    return to_three(eye), to_three(center)


_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script type="application/json" id="{commands_id}">
{commands}
</script>
<script type="application/json" id="geomech-replay-camera">
{camera}
</script>
<script>
(function () {{
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  var commands = JSON.parse(document.getElementById("{commands_id}").textContent);
  for (var i = 0; i < commands.length; i++) {{
    var raw = atob(commands[i]);
    var bytes = new Uint8Array(raw.length);
    for (var j = 0; j < raw.length; j++) bytes[j] = raw.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
  var cam = JSON.parse(document.getElementById("geomech-replay-camera").textContent);
  if (viewer.controls && viewer.camera) {{
    viewer.camera.position.set(cam.position[0], cam.position[1], cam.position[2]);
    viewer.controls.target.set(cam.target[0], cam.target[1], cam.target[2]);
    viewer.controls.update();
    viewer.set_dirty();
  }}
}})();
</script>
</body>
</html>
"""


def replay_html(system, trajectory, path, fps=30, trail_frame=None, title=None):
    """Write a standalone HTML file that replays ``trajectory`` of ``system`` in meshcat's viewer.

    Parameters
    ----------
    system
        ``system.robot.model`` (``pinocchio.Model``, ``nq == nv``, vector-space joints),
        ``system.robot.visual_model`` (``pinocchio.GeometryModel``: boxes, spheres, ellipsoids,
        cylinders and cones are drawn, other shapes are skipped with a ``GeomechWarning``) and
        optionally ``system.trail_frame`` (frame name or None), the default trail frame.
    trajectory
        ``trajectory.t``: ``(N+1,)`` strictly increasing times (N >= 0);
        ``trajectory.q``: ``(N+1, nq)`` finite configurations at those times.
    path : str or os.PathLike
        The HTML file to write; its directory must exist. Written whole or not at all (via a
        temporary file in the same directory and ``os.replace``).
    fps : float
        Replay frame rate. q is interpolated linearly at ``t[0] + k / fps`` (plus ``t[-1]``),
        see :func:`sample_times`; the animation plays in real time and loops.
    trail_frame : str, optional
        Frame whose world position is drawn as a line through all replay samples; overrides
        ``system.trail_frame``. No trail if both are None.
    title : str, optional
        The page title (default: ``"geomech replay: <model name>"``).

    Returns
    -------
    pathlib.Path
        ``path``.

    What is written: meshcat's inlined viewer script and the packed commands: a light grey
    background, one ``set_object`` per drawn geometry object at :func:`visual_path` (its
    ``meshColor``; three.js cylinders / cones, built along y, get an intrinsic rotation onto coal's
    z axis), its ``set_transform`` at the first sample, a ``Line`` at ``TRAIL_PATH`` through the
    trail frame's K world positions and, if K > 1, one looping ``set_animation`` with a clip per
    object path: K ``position`` and ``quaternion`` (x, y, z, w) keyframes at times ``frames``
    (clip ``fps`` = ``fps``), Pinocchio's ``oMg`` placements (``forwardKinematics`` +
    ``updateGeometryPlacements``) at the K replay times. The viewer's default ground grid is kept
    and the camera frames the motion.

    Raises
    ------
    ValueError (GeomechInputError)
        Bad shapes, non-finite or non-increasing times, non-finite q, q width != nq,
        fps <= 0, or an unknown trail frame.
    """
    model, gmodel, t, q, fps, frame_id = _validate(system, trajectory, fps, trail_frame)
    path = _FsPath(os.fspath(path))
    directory = path.parent if str(path.parent) else _FsPath(".")
    if not directory.is_dir():
        raise GeomechInputError(f"path {str(path)!r}: directory {str(directory)!r} does not exist")
    if title is None:
        title = f"geomech replay: {model.name}"

    times, frames = sample_times(t, fps)
    qs = np.column_stack([np.interp(times, t, q[:, j]) for j in range(model.nq)]).reshape(
        times.size, model.nq
    )

    data = model.createData()
    gdata = pin.GeometryData(gmodel)
    commands = [
        mc_cmd.SetProperty("top_color", _BACKGROUND_TOP, _McPath(("Background",))).lower(),
        mc_cmd.SetProperty("bottom_color", _BACKGROUND_BOTTOM, _McPath(("Background",))).lower(),
    ]
    drawn = []  # (geometry index, meshcat path)
    used = set()
    for i, gobj in enumerate(gmodel.geometryObjects):
        p = visual_path(gobj.name)
        while p in used:
            p = f"{p}_{i}"
        cmd = _set_object_command(gobj, p)
        if cmd is None:
            warnings.warn(
                f"geometry object '{gobj.name}' has shape {type(gobj.geometry).__name__}, which "
                "replay_html does not draw (supported: Box, Sphere, Ellipsoid, Cylinder, Cone); "
                "skipped",
                GeomechWarning,
                stacklevel=2,
            )
            continue
        used.add(p)
        drawn.append((i, p))
        commands.append(cmd)

    animation = mc_anim.Animation(default_framerate=fps)
    trail = np.zeros((times.size, 3))
    first = {}
    origins = []  # world positions of the drawn objects, for framing the camera
    for k, (frame, qk) in enumerate(zip(frames, qs)):
        pin.forwardKinematics(model, data, qk)
        pin.updateGeometryPlacements(model, data, gmodel, gdata)
        number = int(frame) if float(frame).is_integer() else float(frame)
        at = mc_anim.AnimationFrameVisualizer(animation, _McPath(), number)
        for i, p in drawn:
            M = np.array(gdata.oMg[i].homogeneous)
            at[p].set_transform(M)
            origins.append(M[None, :3, 3])
            if k == 0:
                first[p] = M
        if frame_id is not None:
            trail[k] = pin.updateFramePlacement(model, data, frame_id).translation
    # meshcat's js_position / js_quaternion give numpy scalars; msgpack wants plain floats.
    for clip in animation.clips.values():
        for track in clip.tracks.values():
            track.values = [[float(v) for v in value] for value in track.values]

    for _, p in drawn:
        commands.append(mc_cmd.SetTransform(first[p], _McPath().append(p)).lower())
    if frame_id is not None:
        line = mc_geom.Line(
            mc_geom.PointsGeometry(trail.T.astype(np.float32)),
            mc_geom.LineBasicMaterial(color=TRAIL_COLOR, linewidth=2.0),
        )
        commands.append(mc_cmd.SetObject(line, path=_McPath().append(TRAIL_PATH)).lower())
    for cmd in commands:
        if cmd["type"] == "set_transform":
            cmd["matrix"] = [float(v) for v in cmd["matrix"]]
    if drawn and times.size > 1:  # a one-key clip has duration 0, which three.js cannot loop
        commands.append(
            mc_cmd.SetAnimation(animation, play=True, repetitions=float("inf")).lower()
        )

    framed = origins + ([trail] if frame_id is not None else [])
    eye, target = _camera(np.vstack(framed) if framed else np.zeros((1, 3)))

    packed = [base64.b64encode(umsgpack.packb(cmd)).decode("ascii") for cmd in commands]
    document = _HTML.format(
        title=html.escape(str(title)),
        viewer_js=_VIEWER_JS.read_text(encoding="utf-8"),
        commands_id=COMMANDS_ELEMENT_ID,
        commands=json.dumps(packed, indent=0),
        camera=json.dumps({"position": eye, "target": target}),
    )
    _write_atomically(path, document.encode("utf-8"))
    return path


def _write_atomically(path, payload):
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
