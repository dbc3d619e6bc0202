"""Offline meshcat replays: a standalone HTML file that animates a Pinocchio model's motion.

The file embeds meshcat's viewer script (``meshcat/viewer/dist/main.min.js`` from the installed
``meshcat`` package) and a list of meshcat commands (the ``.lower()`` dicts of
``meshcat.commands.SetObject`` / ``SetTransform`` / ``SetProperty`` / ``SetAnimation``), each packed
with msgpack exactly as meshcat's ZMQ server forwards them to the browser, then base64-encoded. On
load, a small script creates a ``MeshCat.Viewer``, feeds it every command through
``viewer.handle_command_bytearray`` and the animation starts playing (looping). No server is
started and nothing is fetched from the network: the file opens offline.

Embedded data:

- ``<script type="application/json" id="geomech-replay-meshes">`` (:data:`MESHES_ELEMENT_ID`): a
  JSON list of base64 strings, one per distinct mesh file, each the msgpack encoding of the
  ``data`` field of a meshcat mesh geometry (see :mod:`geomech.viz.meshes`). A file used by
  several geometry objects (TIAGo's four casters) is embedded once.
- ``<script type="application/json" id="geomech-replay-commands">``
  (:data:`COMMANDS_ELEMENT_ID`): a JSON list, in replay order, of either a base64 string (one
  msgpack-packed command) or ``[prefix, i, suffix]``: a ``set_object`` of a mesh whose packed
  bytes are ``prefix + meshes[i] + suffix`` (base64-decoded). msgpack map headers count entries,
  not bytes, so splicing a packed value in is exact; the page does it before
  ``handle_command_bytearray``.
"""

from __future__ import annotations

import base64
import html
import json
import os
import uuid
import warnings
from pathlib import Path as _FsPath

import meshcat.commands as mc_cmd
import meshcat.geometry as mc_geom
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.path import Path as _McPath

from ..errors import GeomechInputError, GeomechWarning
from ..io import write_with
from .frames import MAX_FRAMES, capped_fps, configurations, sample_times, samples
from .meshes import MeshTable, is_mesh

__all__ = [
    "replay_html",
    "sample_times",
    "visual_path",
    "ROOT_PATH",
    "TRAIL_PATH",
    "TRAIL_COLOR",
    "GHOST_PATH",
    "GHOST_TRAIL_PATH",
    "COMMANDS_ELEMENT_ID",
    "MESHES_ELEMENT_ID",
    "MAX_FRAMES",
]

#: meshcat path under which every visual geometry object is drawn.
ROOT_PATH = "/geomech/visuals"
#: meshcat path of the trail line.
TRAIL_PATH = "/geomech/trail"
#: meshcat path under which the ghost's geometry objects are drawn (``replay_html(ghost=...)``).
GHOST_PATH = "/geomech/ghost"
#: meshcat path of the ghost's trail line.
GHOST_TRAIL_PATH = "/geomech/ghost_trail"
#: opacity of the ghost's materials, and the colour of its trail (grey).
GHOST_OPACITY = 0.3
GHOST_TRAIL_COLOR = 0x7F7F7F
#: id of the ``<script type="application/json">`` element that holds the packed commands.
COMMANDS_ELEMENT_ID = "geomech-replay-commands"
#: id of the ``<script type="application/json">`` element that holds the distinct mesh files.
MESHES_ELEMENT_ID = "geomech-replay-meshes"
_VIEWER_JS = _FsPath(mc_geom.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"

# three.js builds cylinders and cones along their local y axis; coal / hpp-fcl (and URDF) along z.
# This rotation about x by +90 degrees maps three.js +y onto +z (so a cone's apex stays at +z).
_Y_TO_Z = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])

#: colour of the trail line (purple, distinct from the models' materials).
TRAIL_COLOR = 0x8E44AD
# The bundled viewer (main.min.js) takes background colours as RGB floats in [0, 1] (it scales
# them by 255 itself; the older main.js next to it took 0..255).
_BACKGROUND_TOP = [0.93, 0.93, 0.93]
_BACKGROUND_BOTTOM = [0.70, 0.70, 0.72]


def visual_path(name: str, root: str = ROOT_PATH) -> str:
    """The meshcat path of the geometry object called ``name`` (``/`` is replaced by ``_``)."""
    return f"{root}/{name.replace('/', '_')}"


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
        cone = mc_geom.Cylinder(float(2 * geom.halfLength), radiusTop=0.0, radiusBottom=float(geom.radius))
        return cone, _Y_TO_Z
    return None


def _set_object_command(geom_obj, path, meshes, opacity=None):
    """(lowered ``set_object`` dict, mesh index or None) of a GeometryObject, or None.

    None if its shape is not drawn: an unsupported primitive, or a mesh whose file ``meshes``
    (a :class:`~geomech.viz.meshes.MeshTable`) cannot use. For a mesh, the dict's geometry
    ``data`` is left out (None): it is ``meshes.entries[index]``'s, spliced in when packing.
    """
    mesh_index = None
    if is_mesh(geom_obj.geometry):
        mesh_index = meshes.add(geom_obj.meshPath, geom_obj.name)
        if mesh_index is None:
            return None
        # The file's contents are embedded once, in the mesh table: this command carries a
        # placeholder of the same format.
        geometry = mc_geom.MeshGeometry(None, meshes.entries[mesh_index].mesh_format)
        scale = np.asarray(geom_obj.meshScale, dtype=float).ravel()
        intrinsic = np.diag(np.hstack((scale, 1.0)))
    else:
        shape = _meshcat_shape(geom_obj.geometry)
        if shape is None:
            return None
        geometry, intrinsic = shape
    rgba = np.asarray(geom_obj.meshColor, dtype=float).ravel()
    if opacity is None:
        opacity = float(rgba[3]) if rgba.size > 3 else 1.0
    material = mc_geom.MeshPhongMaterial(color=_rgb_int(rgba), opacity=opacity)
    cmd = mc_cmd.SetObject(geometry, material, _McPath().append(path)).lower()
    if mesh_index is not None:
        # meshcat 0.3.2 lowers a mesh as "_meshfile", which its viewer still reads but logs as
        # deprecated; "_meshfile_geometry" is the current name of the same thing.
        cmd["object"]["geometries"][0]["type"] = "_meshfile_geometry"
    if intrinsic is not None:
        # meshcat's Object.lower() flattens its intrinsic transform row-major, while three.js reads
        # ``matrix`` column-major; write it column-major ourselves.
        cmd["object"]["object"]["matrix"] = [float(v) for v in intrinsic.flatten(order="F")]
    return cmd, mesh_index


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
        raise GeomechInputError(f"system.robot.visual_model must be a pinocchio.GeometryModel, got {type(gmodel)}")

    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)):
        raise GeomechInputError(f"fps must be a positive number, got {fps!r}")
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise GeomechInputError(f"fps must be a positive finite number, got {fps!r}")

    t, q, increments = samples(model, trajectory)

    source = "trail_frame"
    if trail_frame is None:
        trail_frame = getattr(system, "trail_frame", None)
        source = "system.trail_frame"
    frame_id = None
    if trail_frame is not None:
        if not isinstance(trail_frame, str) or not model.existFrame(trail_frame):
            names = [f.name for f in model.frames]
            raise GeomechInputError(f"{source} {trail_frame!r} is not a frame of model '{model.name}'; frames: {names}")
        frame_id = model.getFrameId(trail_frame)
    return model, gmodel, t, q, increments, fps, frame_id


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
<script type="application/json" id="{meshes_id}">
{meshes}
</script>
<script type="application/json" id="{commands_id}">
{commands}
</script>
<script type="application/json" id="geomech-replay-camera">
{camera}
</script>
<script>
(function () {{
  function bytes(b64) {{
    var raw = atob(b64);
    var out = new Uint8Array(raw.length);
    for (var j = 0; j < raw.length; j++) out[j] = raw.charCodeAt(j);
    return out;
  }}
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  var meshes = JSON.parse(document.getElementById("{meshes_id}").textContent).map(bytes);
  var commands = JSON.parse(document.getElementById("{commands_id}").textContent);
  for (var i = 0; i < commands.length; i++) {{
    var packed;
    if (typeof commands[i] === "string") {{
      packed = bytes(commands[i]);
    }} else {{  // [prefix, mesh index, suffix]: a mesh's set_object, its file spliced in
      var head = bytes(commands[i][0]), mesh = meshes[commands[i][1]], tail = bytes(commands[i][2]);
      packed = new Uint8Array(head.length + mesh.length + tail.length);
      packed.set(head, 0);
      packed.set(mesh, head.length);
      packed.set(tail, head.length + mesh.length);
    }}
    try {{
      viewer.handle_command_bytearray(packed);
    }} catch (err) {{  // e.g. a mesh three.js cannot parse: draw the rest
      console.error("geomech replay: command " + i + " failed:", err);
    }}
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


def _keys(frames, values):
    return [{"time": f, "value": v} for f, v in zip(frames, values.tolist())]


def _animation(drawn, frames, placements, fps):
    """The lowered ``set_animation`` command: one looping clip per drawn object path.

    ``placements`` (K, n_drawn, 4, 4) world placements at the K replay ``frames``. Quaternions are
    (x, y, z, w), signs made continuous along each track.
    """
    numbers = [int(f) if float(f).is_integer() else float(f) for f in frames]
    animations = []
    for j, (_, p) in enumerate(drawn):
        M = placements[:, j]
        quats = np.array([pin.Quaternion(R).coeffs() for R in M[:, :3, :3]])
        flips = np.cumprod(np.where(np.sum(quats[1:] * quats[:-1], axis=1) < 0, -1.0, 1.0))
        quats[1:] *= flips[:, None]
        clip = {
            "fps": fps,
            "name": "default",
            "tracks": [
                {"name": ".position", "type": "vector3", "keys": _keys(numbers, M[:, :3, 3])},
                {"name": ".quaternion", "type": "quaternion", "keys": _keys(numbers, quats)},
            ],
        }
        animations.append({"path": _McPath().append(p).lower(), "clip": clip})
    return {
        "type": "set_animation",
        "animations": animations,
        "options": {"play": True, "repetitions": float("inf")},
        "path": "",
    }


def _pack(cmd, mesh_index):
    """A JSON-able entry of the command list (see the module docstring)."""
    b64 = lambda raw: base64.b64encode(raw).decode("ascii")  # noqa: E731
    if mesh_index is None:
        return b64(umsgpack.packb(cmd))
    marker = f"geomech-mesh-{uuid.uuid4().hex}"
    cmd["object"]["geometries"][0]["data"] = marker
    raw, packed_marker = umsgpack.packb(cmd), umsgpack.packb(marker)
    at = raw.index(packed_marker)
    return [b64(raw[:at]), mesh_index, b64(raw[at + len(packed_marker) :])]


def replay_html(system, trajectory, path, fps=30, trail_frame=None, title=None, ghost=None):
    """Write a standalone HTML file that replays ``trajectory`` of ``system`` in meshcat's viewer.

    Parameters
    ----------
    system
        ``system.robot.model`` (``pinocchio.Model``, any joints: Lie-group configurations are
        interpolated by Pinocchio), ``system.robot.visual_model`` (``pinocchio.GeometryModel``:
        meshes (coal ``BVHModel*`` with an STL / OBJ / DAE ``meshPath``), boxes, spheres,
        ellipsoids, cylinders and cones are drawn, other shapes are skipped with a
        ``GeomechWarning``) and optionally ``system.trail_frame`` (frame name or None), the
        default trail frame.
    trajectory
        ``trajectory.t``: ``(N+1,)`` strictly increasing times (N >= 0);
        ``trajectory.q``: ``(N+1, nq)`` finite Pinocchio configurations at those times (unit
        (cos, sin) of continuous joints and planar roots, unit quaternions; round-off up to 1e-6
        is normalised away, more is refused); optionally ``trajectory.increments``: ``(N, nv)``,
        the steps' increments, ``q[k + 1] = pin.integrate(model, q[k], increments[k])`` (so that
        a joint turning by more than pi in one step is shown doing so).
    path : str or os.PathLike
        The HTML file to write (not a folder); its folder must exist. Written whole or not at
        all (a temporary file beside it, then renamed: :func:`geomech.io.write_with`).
    fps : float
        Replay frame rate: configurations at ``t[0] + k / fps`` (plus ``t[-1]``), see
        :func:`sample_times`, each ``pin.integrate(model, q[i], s * w[i])`` between the
        bracketing samples, ``w[i]`` the increment ``trajectory.increments[i]`` or, without
        increments, ``pin.difference(model, q[i], q[i + 1])`` (the shorter way round: a
        ``GeomechWarning`` when a joint turns by more than :data:`~geomech.viz.frames.AMBIGUOUS_TURN`
        between two samples; see :mod:`geomech.viz.frames`). At most :data:`MAX_FRAMES` frames: a
        longer replay is written at the fps that gives that many, with a ``GeomechWarning`` saying
        the fps used. The animation plays in real time and loops.
    trail_frame : str, optional
        Frame whose world position is drawn as a line through all replay samples; overrides
        ``system.trail_frame``. No trail if both are None.
    title : str, optional
        The page title (default: ``"geomech replay: <model name>"``).
    ghost : optional
        A second motion of the same model (``ghost.t``, ``ghost.q`` as for ``trajectory``; a
        reference to compare the run with), drawn at :data:`GHOST_PATH` with every material at
        opacity :data:`GHOST_OPACITY`, at the same replay times (holding its last configuration
        past its end, its first before its start), and its trail (the same frame) in grey at
        :data:`GHOST_TRAIL_PATH`.

    Returns
    -------
    pathlib.Path
        ``path``.

    What is written: meshcat's inlined viewer script and the packed commands: a light grey
    background, one ``set_object`` per drawn geometry object at :func:`visual_path` (its
    ``meshColor``; a mesh embeds its file's contents, once per distinct file, with ``meshScale``
    as intrinsic scale; three.js cylinders / cones, built along y, get an intrinsic rotation onto
    coal's z axis), its ``set_transform`` at the first sample, a ``Line`` at ``TRAIL_PATH``
    through the trail frame's K world positions and, if K > 1, one looping ``set_animation``
    with a clip per object path: K ``position`` and ``quaternion`` (x, y, z, w) keyframes at
    times ``frames`` (clip ``fps`` = the fps used), Pinocchio's ``oMg`` placements
    (``forwardKinematics`` + ``updateGeometryPlacements``) at the K replay times. The viewer's
    default ground grid is kept and the camera frames the motion. Mesh files that cannot be read
    (missing, unreadable, not a mesh of their suffix's format) are skipped with one
    ``GeomechWarning`` naming them and their geometry objects.

    Raises
    ------
    ValueError (GeomechInputError)
        Bad shapes, non-finite or non-increasing times, non-finite or non-normalised q, q width
        != nq, increments that do not lead from one sample to the next, fps not a positive
        finite number, an unknown trail frame, or a path that is a folder or in a missing one.
    """
    path = _target(path)
    model, gmodel, t, q, increments, fps, frame_id = _validate(system, trajectory, fps, trail_frame)
    ghost_samples = None if ghost is None else samples(model, ghost)
    if title is None:
        title = f"geomech replay: {model.name}"

    used_fps = capped_fps(t, fps)
    if used_fps != fps:
        warnings.warn(
            f"replay_html: fps = {fps:g} over {t[-1] - t[0]:g} s would give more than "
            f"MAX_FRAMES = {MAX_FRAMES} frames; writing the replay at fps = {used_fps:.6g}",
            GeomechWarning,
            stacklevel=2,
        )
    times, frames = sample_times(t, used_fps)
    qs = configurations(model, t, q, times, increments)

    data = model.createData()
    gdata = pin.GeometryData(gmodel)
    background = _McPath(("Background",))
    commands = [  # (lowered command, mesh index or None)
        (mc_cmd.SetProperty("top_color", _BACKGROUND_TOP, background).lower(), None),
        (mc_cmd.SetProperty("bottom_color", _BACKGROUND_BOTTOM, background).lower(), None),
    ]
    meshes = MeshTable()
    drawn = []  # (geometry index, meshcat path)
    used = set()
    for i, gobj in enumerate(gmodel.geometryObjects):
        p = visual_path(gobj.name)
        while p in used:
            p = f"{p}_{i}"
        made = _set_object_command(gobj, p, meshes)
        if made is None:
            if not is_mesh(gobj.geometry):
                warnings.warn(
                    f"geometry object '{gobj.name}' has shape {type(gobj.geometry).__name__}, "
                    "which replay_html does not draw (supported: meshes (STL, OBJ, DAE), Box, "
                    "Sphere, Ellipsoid, Cylinder, Cone); skipped",
                    GeomechWarning,
                    stacklevel=2,
                )
            continue
        used.add(p)
        drawn.append((i, p))
        commands.append(made)
    drawn_models = len(drawn)
    if ghost_samples is not None:  # the same objects again, faint, at their own paths
        for i, p in list(drawn):
            g = (
                visual_path(gmodel.geometryObjects[i].name, GHOST_PATH)
                + p[len(visual_path(gmodel.geometryObjects[i].name)) :]
            )
            drawn.append((i, g))
            commands.append(_set_object_command(gmodel.geometryObjects[i], g, meshes, opacity=GHOST_OPACITY))
    message = meshes.failure_message()
    if message is not None:
        warnings.warn(message, GeomechWarning, stacklevel=2)

    placements = np.zeros((times.size, len(drawn), 4, 4))
    trail = np.zeros((times.size, 3))
    ghost_trail = np.zeros((times.size if ghost_samples is not None else 0, 3))
    motions = [(qs, slice(0, drawn_models), trail)]
    if ghost_samples is not None:
        tg, qg, incg = ghost_samples
        motions.append(
            (
                configurations(model, tg, qg, np.clip(times, tg[0], tg[-1]), incg),
                slice(drawn_models, len(drawn)),
                ghost_trail,
            )
        )
    for configs, objects, line in motions:
        for k, qk in enumerate(configs):
            pin.forwardKinematics(model, data, qk)
            pin.updateGeometryPlacements(model, data, gmodel, gdata)
            for j in range(objects.start, objects.stop):
                placements[k, j] = gdata.oMg[drawn[j][0]].homogeneous
            if frame_id is not None:
                line[k] = pin.updateFramePlacement(model, data, frame_id).translation

    for j, (_, p) in enumerate(drawn):
        first = mc_cmd.SetTransform(placements[0, j], _McPath().append(p)).lower()
        first["matrix"] = [float(v) for v in first["matrix"]]
        commands.append((first, None))
    if frame_id is not None:
        line = mc_geom.Line(
            mc_geom.PointsGeometry(trail.T.astype(np.float32)),
            mc_geom.LineBasicMaterial(color=TRAIL_COLOR, linewidth=2.0),
        )
        commands.append((mc_cmd.SetObject(line, path=_McPath().append(TRAIL_PATH)).lower(), None))
        if ghost_samples is not None:
            faint = mc_geom.Line(
                mc_geom.PointsGeometry(ghost_trail.T.astype(np.float32)),
                mc_geom.LineBasicMaterial(color=GHOST_TRAIL_COLOR, linewidth=1.0),
            )
            commands.append((mc_cmd.SetObject(faint, path=_McPath().append(GHOST_TRAIL_PATH)).lower(), None))
    if drawn and times.size > 1:  # a one-key clip has duration 0, which three.js cannot loop
        commands.append((_animation(drawn, frames, placements, used_fps), None))

    framed = [placements[:, :, :3, 3].reshape(-1, 3)] + ([trail] if frame_id is not None else [])
    eye, target = _camera(np.vstack(framed) if drawn or frame_id is not None else np.zeros((1, 3)))

    mesh_table = [base64.b64encode(umsgpack.packb(m.contents)).decode("ascii") for m in meshes.entries]
    document = _HTML.format(
        title=html.escape(str(title)),
        viewer_js=_VIEWER_JS.read_text(encoding="utf-8"),
        meshes_id=MESHES_ELEMENT_ID,
        meshes=json.dumps(mesh_table, indent=0),
        commands_id=COMMANDS_ELEMENT_ID,
        commands=json.dumps([_pack(cmd, m) for cmd, m in commands], indent=0),
        camera=json.dumps({"position": eye, "target": target}),
    )
    write_with(path, lambda f: f.write(document.encode("utf-8")))
    return path


def _target(path):
    """``path`` as a Path, or GeomechInputError if it is not a file path in an existing folder."""
    try:
        target = _FsPath(os.fspath(path))
    except TypeError:
        raise GeomechInputError(f"path must be a file path (str or os.PathLike), got {path!r}") from None
    if target.is_dir():
        raise GeomechInputError(
            f"path {str(path)!r} is a folder; replay_html writes one HTML file: give a "
            f"file path such as {str(target / 'replay.html')!r}"
        )
    directory = target.parent if str(target.parent) else _FsPath(".")
    if not directory.is_dir():
        raise GeomechInputError(f"path {str(path)!r}: directory {str(directory)!r} does not exist")
    return target
