"""Tests of geomech.viz.replay_html with meshes: STL (binary, ASCII), OBJ and COLLADA files
embedded once each, unreadable ones skipped, and TIAGo's published meshes from
example-robot-data."""

import base64
import shutil
import types
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from test_replay import (
    by_type,
    chromium_screenshot,
    clips_of,
    color_of,
    decode_commands,
    embedded,
    find_tiago,
    keyframe_placements,
    near,
    needs_chromium,
    placements_at,
    tiago_or_skip,
)

from geomech.errors import GeomechWarning
from geomech.viz import meshes as mx
from geomech.viz import replay as rp
from geomech.viz import replay_html

# -------------------------------------------------------------------------------- meshes

TETRA = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * 0.3
FACES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]  # counter-clockwise seen from outside


def normals():
    a, b, c = (TETRA[[f[j] for f in FACES]] for j in range(3))
    n = np.cross(b - a, c - a)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def write_binary_stl(path):
    tri = np.zeros(len(FACES), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    tri["n"], tri["v"] = normals(), TETRA[np.array(FACES)]
    path.write_bytes(b"geomech test tetrahedron".ljust(80, b" ") + np.uint32(len(FACES)).tobytes() + tri.tobytes())
    return path


def write_ascii_stl(path):
    facets = "".join(
        "facet normal {} {} {}\n outer loop\n".format(*n)
        + "".join(f"  vertex {x} {y} {z}\n" for x, y, z in TETRA[list(f)])
        + " endloop\nendfacet\n"
        for f, n in zip(FACES, normals())
    )
    path.write_text(f"solid tetra\n{facets}endsolid tetra\n")
    return path


def write_obj(path):
    path.write_text(
        "# tetrahedron\n"
        + "".join(f"v {x} {y} {z}\n" for x, y, z in TETRA)
        + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in FACES)
    )
    return path


MESH_URDF = """<?xml version="1.0"?>
<robot name="meshy">
  <link name="base">
    <visual><geometry><mesh filename="{stl}" scale="1 2 3"/></geometry>
      <material name="teal"><color rgba="0.1 0.6 0.5 1"/></material></visual>
    <visual><origin xyz="0.5 0 0"/><geometry><mesh filename="{ascii}"/></geometry></visual>
    <visual><origin xyz="0 0.5 0"/><geometry><box size="0.1 0.1 0.1"/></geometry></visual>
  </link>
  <link name="arm">
    <visual><geometry><mesh filename="{stl}"/></geometry></visual>
    <visual><origin xyz="0 0 0.5"/><geometry><mesh filename="{obj}" scale="0.5 0.5 0.5"/></geometry>
      <material name="red"><color rgba="0.9 0.1 0.1 0.5"/></material></visual>
  </link>
  <joint name="arm_joint" type="continuous">
    <parent link="base"/><child link="arm"/><axis xyz="0 0 1"/><origin xyz="1 0 0"/>
  </joint>
</robot>
"""


@pytest.fixture
def meshy(tmp_path):
    """A URDF with a binary STL (used twice), an ASCII STL, an OBJ and a box; planar root."""
    files = {
        "stl": write_binary_stl(tmp_path / "tetra.stl"),
        "ascii": write_ascii_stl(tmp_path / "tetra_ascii.STL"),
        "obj": write_obj(tmp_path / "tetra.obj"),
    }
    urdf = tmp_path / "meshy.urdf"
    urdf.write_text(MESH_URDF.format(**{k: v for k, v in files.items()}))
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
    visual = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL)
    system = types.SimpleNamespace(robot=types.SimpleNamespace(model=model, visual_model=visual), trail_frame=None)
    t = np.linspace(0.0, 1.0, 11)
    q = np.column_stack([t, 0 * t, np.cos(t), np.sin(t), np.cos(3 * t), np.sin(3 * t)])
    out = tmp_path / "out"
    out.mkdir()
    return system, types.SimpleNamespace(t=t, q=q), files, out


def test_meshes_embed_each_file_once_with_scale_and_colour(meshy, monkeypatch):
    system, traj, files, out = meshy
    reads = []
    real = mx.read_mesh
    monkeypatch.setattr(mx, "read_mesh", lambda p: reads.append(p) or real(p))
    html = replay_html(system, traj, out / "m.html").read_text()
    assert sorted(reads) == sorted(str(f) for f in files.values())  # tetra.stl read once

    meshes = embedded(html, rp.MESHES_ELEMENT_ID)
    assert len(meshes) == 3
    commands = decode_commands(html)
    objects = {c["path"]: c["object"] for c in by_type(commands, "set_object")}
    gmodel = system.robot.visual_model
    assert gmodel.ngeoms == 5
    assert set(objects) == {rp.visual_path(g.name) for g in gmodel.geometryObjects}
    formats = {".stl": "stl", ".obj": "obj"}
    for g in gmodel.geometryObjects:
        obj = objects[rp.visual_path(g.name)]
        geom, mat = obj["geometries"][0], obj["materials"][0]
        rgba = np.asarray(g.meshColor)
        rgb = np.round(255 * rgba[:3]).astype(int)
        assert mat["color"] == (rgb[0] << 16) | (rgb[1] << 8) | rgb[2]
        assert mat["opacity"] == pytest.approx(rgba[3])
        intrinsic = np.reshape(obj["object"]["matrix"], (4, 4), order="F")
        if type(g.geometry).__name__ == "Box":
            assert geom["type"] == "BoxGeometry"
            continue
        assert geom["type"] == "_meshfile_geometry"
        raw = Path(g.meshPath).read_bytes()
        assert geom["format"] == formats[Path(g.meshPath).suffix.lower()]
        if geom["format"] == "stl":  # meshcat's Uint8Array extension, the file's bytes
            assert geom["data"].type == 0x12 and geom["data"].data == raw
        else:
            assert geom["data"] == raw.decode()
        np.testing.assert_allclose(intrinsic, np.diag(np.append(g.meshScale, 1.0)))
    scales = sorted(tuple(np.asarray(g.meshScale)) for g in gmodel.geometryObjects)
    assert (1.0, 2.0, 3.0) in scales and (0.5, 0.5, 0.5) in scales  # the URDF's scales
    # a mesh without a URDF colour keeps Pinocchio's default meshColor (checked in the loop)
    (plain,) = [g for g in gmodel.geometryObjects if g.meshPath.endswith("tetra_ascii.STL")]
    np.testing.assert_allclose(plain.meshColor, [0.9, 0.9, 0.9, 1.0])  # Pinocchio's default
    assert objects[rp.visual_path(plain.name)]["materials"][0]["color"] == 0xE6E6E6
    # meshes animate like any other object: the arm's STL follows Pinocchio's oMg
    clips = clips_of(commands)
    expected = expected_lie(system, traj)
    for i, g in enumerate(gmodel.geometryObjects):
        np.testing.assert_allclose(keyframe_placements(clips[rp.visual_path(g.name)]), expected[:, i], atol=1e-9)


def expected_lie(system, traj, fps=30):
    times, _ = rp.sample_times(traj.t, fps)
    model = system.robot.model
    qs = []
    for tk in times:
        i = min(int(np.searchsorted(traj.t, tk, side="right")) - 1, traj.t.size - 2)
        s = (tk - traj.t[i]) / (traj.t[i + 1] - traj.t[i])
        qs.append(pin.interpolate(model, traj.q[i], traj.q[i + 1], s))
    return placements_at(system, qs)


def test_unreadable_meshes_are_skipped_with_one_warning(meshy):
    system, traj, files, out = meshy
    files["stl"].unlink()  # used by two objects
    files["ascii"].write_bytes(files["ascii"].read_bytes()[:40])  # truncated
    files["obj"].unlink()
    files["obj"].mkdir()  # a directory where the OBJ was
    with pytest.warns(GeomechWarning) as caught:
        html = replay_html(system, traj, out / "m.html").read_text()
    assert len(caught) == 1
    message = str(caught[0].message)
    assert "could not read 3 mesh files" in message
    gmodel = system.robot.visual_model
    for g in gmodel.geometryObjects:
        if type(g.geometry).__name__ != "Box":
            assert repr(g.meshPath) in message and repr(g.name) in message
    assert "No such file or directory" in message and "Is a directory" in message
    assert "not an STL file" in message
    commands = decode_commands(html)
    (box,) = [g for g in gmodel.geometryObjects if type(g.geometry).__name__ == "Box"]
    drawn = {c["path"] for c in by_type(commands, "set_object")}
    assert drawn == {rp.visual_path(box.name)}  # the rest is still drawn
    assert embedded(html, rp.MESHES_ELEMENT_ID) == []
    assert set(clips_of(commands)) == drawn


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("a.stl", b"", "not an STL file"),
        ("a.stl", b"x" * 84 + b"\x00" * 10, "not an STL file"),
        ("a.stl", b"solid x\nfacet normal 0 0 1\n outer loop\n", "not an STL file"),
        ("a.obj", b"# only a comment\n", "not an OBJ file"),
        ("a.dae", b"<?xml version='1.0'?><scene/>", "not a COLLADA file"),
        ("a.dae", b"\xff\xfe<COLLADA>", "not UTF-8"),
        ("a.ply", b"ply\n", r"unsupported mesh format '\.ply'"),
    ],
)
def test_read_mesh_rejects_what_three_js_cannot_parse(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(ValueError, match=match):
        mx.read_mesh(tmp_path / name)


# ---------------------------------------------------------------------- TIAGo (real meshes)


@pytest.fixture(scope="module")
def tiago():
    urdf, package_dir = tiago_or_skip()
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
    visual = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, package_dirs=[str(package_dir)])
    t = np.linspace(0.0, 2.0, 21)  # a short arc, the wheels (RUBZ) turning
    th, wheel = 0.5 * t, 4.0 * t
    q = np.tile(pin.neutral(model), (t.size, 1))
    q[:, :4] = np.column_stack([np.sin(th), 1 - np.cos(th), np.cos(th), np.sin(th)])
    for name in ("wheel_left_joint", "wheel_right_joint"):
        i = model.idx_qs[model.getJointId(name)]
        q[:, i : i + 2] = np.column_stack([np.cos(wheel), np.sin(wheel)])
    return model, visual, types.SimpleNamespace(t=t, q=q)


def tiago_system(model, visual, base_only=False):
    """TIAGo, or its PMB2 mobile base only (the visuals whose mesh is under meshes/pmb2/)."""
    gmodel = pin.GeometryModel()
    for g in visual.geometryObjects:
        if not base_only or "/meshes/pmb2/" in g.meshPath.replace("\\", "/"):
            gmodel.addGeometryObject(pin.GeometryObject(g))  # a copy the test may change
    return types.SimpleNamespace(
        robot=types.SimpleNamespace(model=model, visual_model=gmodel), trail_frame="base_footprint"
    )


@pytest.mark.parametrize("base_only", [True, False])
def test_tiago_replay_embeds_each_mesh_file_once(tiago, base_only, tmp_path, recwarn):
    model, visual, traj = tiago
    system = tiago_system(model, visual, base_only)
    gmodel = system.robot.visual_model
    html = replay_html(system, traj, tmp_path / "tiago.html").read_text()
    assert not [w for w in recwarn if issubclass(w.category, GeomechWarning)]
    distinct = sorted({g.meshPath for g in gmodel.geometryObjects if mx.is_mesh(g.geometry)})
    assert len(distinct) == (6 if base_only else 21)
    meshes = embedded(html, rp.MESHES_ELEMENT_ID)
    assert len(meshes) == len(distinct)
    assert sorted(umsgpack.unpackb(base64.b64decode(m)).data for m in meshes) == sorted(
        Path(p).read_bytes() for p in distinct
    )
    commands = decode_commands(html)
    assert {c["path"] for c in by_type(commands, "set_object")} >= {
        rp.visual_path(g.name) for g in gmodel.geometryObjects
    }
    # the HTML is the viewer, each mesh file once (base64) and < 1 MB of commands
    mesh_bytes = sum(Path(p).stat().st_size for p in distinct)
    overhead = len(html) - len(rp._VIEWER_JS.read_text()) - 4 / 3 * mesh_bytes
    assert 0 < overhead < 1e6, overhead
    # the base and a wheel follow Pinocchio's forward kinematics of the planar root + RUBZ wheel
    clips = clips_of(commands)
    expected = expected_lie(system, traj)
    for name in ("base_link_0", "wheel_left_link_0"):
        i = gmodel.getGeometryId(name)
        np.testing.assert_allclose(keyframe_placements(clips[rp.visual_path(name)]), expected[:, i], atol=1e-9)


@needs_chromium
def test_screenshot_shows_tiago_base_mesh(tiago, tmp_path):
    """TIAGo's base.stl, drawn green, is on screen; with its file gone it is not (and warned)."""
    model, visual, traj = tiago
    system = tiago_system(model, visual, base_only=True)
    gmodel = system.robot.visual_model
    base = gmodel.geometryObjects[gmodel.getGeometryId("base_link_0")]
    copy = tmp_path / "base.stl"
    shutil.copyfile(base.meshPath, copy)
    base.meshPath = str(copy)
    green = np.array([0.1, 0.75, 0.2, 1.0])  # no other TIAGo part is green
    base.meshColor = green
    ring = color_of(system, "base_cover_link_0")  # the orange ring around the base
    assert np.linalg.norm(255 * (ring[:3] - green[:3])) > 150

    img = chromium_screenshot(replay_html(system, traj, tmp_path / "b.html"), tmp_path / "b.png")
    assert near(img, green).sum() > 500, f"base mesh colour: {near(img, green).sum()} px"
    assert near(img, ring).sum() > 100, f"ring colour: {near(img, ring).sum()} px"

    copy.unlink()  # the base mesh cannot be read any more
    with pytest.warns(GeomechWarning, match=r"base\.stl.*'base_link_0'"):
        page = replay_html(system, traj, tmp_path / "c.html")
    img = chromium_screenshot(page, tmp_path / "c.png")
    assert near(img, green).sum() < 20, f"base colour without its file: {near(img, green).sum()} px"
    assert near(img, ring).sum() > 100  # the rest of the base is still drawn


@needs_chromium
def test_screenshot_shows_stl_ascii_stl_and_obj_meshes(meshy):
    system, traj, files, out = meshy
    gmodel = system.robot.visual_model
    colours = {  # geometry object -> a colour of its own, opaque
        "base_0": [0.1, 0.6, 0.5, 1.0],  # binary STL, scaled (1, 2, 3)
        "base_1": [0.15, 0.25, 0.9, 1.0],  # ASCII STL
        "arm_0": [0.95, 0.8, 0.1, 1.0],  # the binary STL again
        "arm_1": [0.9, 0.1, 0.1, 1.0],  # OBJ
    }
    for name, rgba in colours.items():
        gmodel.geometryObjects[gmodel.getGeometryId(name)].meshColor = np.array(rgba)
    traj = types.SimpleNamespace(t=traj.t[:1], q=traj.q[:1])  # a still scene
    img = chromium_screenshot(replay_html(system, traj, out / "m.html"), out / "m.png", 2000)
    counts = {name: int(near(img, rgba, tol=30).sum()) for name, rgba in colours.items()}
    assert all(n > 30 for n in counts.values()), counts


def test_read_mesh_embeds_a_real_collada_file_as_text(tiago):
    urdf, _ = find_tiago()
    dae = urdf.parents[1] / "meshes" / "sensors" / "xtion_pro_live" / "xtion_pro_live.dae"
    geometry = mx.read_mesh(dae)
    assert geometry.mesh_format == "dae" and geometry.contents == dae.read_text(encoding="utf-8")
    assert "<COLLADA" in geometry.contents
