"""Visual geometry of URDFs whose mesh packages are missing (geomech.urdf_visuals), and replays of
published robots' layouts without their meshes: TurtleBot3, Pioneer 3-DX, Jackal, Husky, the MIT
racecar (test URDFs in tests/robots/, written with the published files' link and joint layout and
package:// meshes of packages that are not installed) and TIAGo from example-robot-data with its
package folder out of reach."""

import shutil
import time
import types
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from test_replay import (
    by_type,
    chromium_screenshot,
    clips_of,
    decode_commands,
    embedded,
    keyframe_placements,
    near,
    needs_chromium,
    placements_at,
    tiago_or_skip,
)
from test_replay_meshes import write_ascii_stl, write_binary_stl, write_obj

import geomech as gm
from geomech import urdf_visuals as uv
from geomech.errors import GeomechWarning
from geomech.viz import replay as rp
from geomech.viz import replay_html

ROBOTS = Path(__file__).resolve().parent / "robots"


@pytest.fixture(autouse=True)
def no_ros_paths(monkeypatch):
    """No package folders from the environment: only what a test passes."""
    monkeypatch.setenv("ROS_PACKAGE_PATH", "")
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)


def geomech_warnings(caught):
    return [str(w.message) for w in caught if issubclass(w.category, GeomechWarning)]


# ------------------------------------------------------------------------ mesh paths


@pytest.fixture
def tree(tmp_path):
    """root/pkg/meshes/a.stl (a package), secret/data.obj and secret/data.stl outside it, and a
    urdf/ folder with urdf/local.stl."""
    (tmp_path / "root" / "pkg" / "meshes").mkdir(parents=True)
    (tmp_path / "secret").mkdir()
    (tmp_path / "urdf").mkdir()
    write_binary_stl(tmp_path / "root" / "pkg" / "meshes" / "a.stl")
    write_obj(tmp_path / "secret" / "data.obj")
    write_ascii_stl(tmp_path / "secret" / "data.stl")  # not the package's bytes
    write_binary_stl(tmp_path / "urdf" / "local.stl")
    return tmp_path


@pytest.mark.parametrize(
    "filename, found",
    [
        ("package://pkg/meshes/a.stl", "root/pkg/meshes/a.stl"),
        ("package://pkg/meshes/../meshes/./a.stl", "root/pkg/meshes/a.stl"),
        ("local.stl", "urdf/local.stl"),
        ("pkg/meshes/a.stl", "root/pkg/meshes/a.stl"),  # relative: the URDF's folder, then the roots
        ("{tmp}/secret/data.stl", "secret/data.stl"),  # absolute: read as written
        ("file://{tmp}/secret/data.stl", "secret/data.stl"),
    ],
)
def test_mesh_paths_resolve_inside_their_folder(tree, filename, found):
    roots = uv.package_roots([tree / "root"])
    path = uv.resolve_mesh(filename.format(tmp=tree), tree / "urdf", roots)
    assert path == str(tree / found)


@pytest.mark.parametrize(
    "filename, match",
    [
        ("package://pkg/../../secret/data.obj", r"leads outside package 'pkg': refused"),
        ("package://pkg/meshes/../../../secret/data.stl", r"leads outside package 'pkg'"),
        ("package://pkg/{tmp}/secret/data.stl", r"leads outside package 'pkg'"),
        ("package://pkg//{tmp}/secret/data.stl", r"leads outside package 'pkg'"),
        ("package://../secret/data.stl", r"is not package://PACKAGE/PATH"),
        ("package://pkg", r"is not package://PACKAGE/PATH"),
        ("../secret/data.obj", r"leads outside the URDF's folder"),
        ("https://example.org/a.stl", r"only package://, file:// and file paths"),
        ("package://pkg/meshes/b.stl", r"no such file in '.*root/pkg'"),
        ("file://relative/a.stl", r"is not file:///ABSOLUTE/PATH"),
    ],
)
def test_mesh_paths_that_escape_or_miss_are_refused(tree, filename, match):
    roots = uv.package_roots([tree / "root"])
    with pytest.raises(ValueError, match=match):
        uv.resolve_mesh(filename.format(tmp=tree), tree / "urdf", roots)


def test_a_missing_package_is_named(tree):
    with pytest.raises(uv.UnusableMesh, match="package 'other' not found") as info:
        uv.resolve_mesh("package://other/a.stl", tree / "urdf", uv.package_roots([tree / "root"]))
    assert info.value.package == "other"


def test_package_roots_follow_pinocchio(tree, monkeypatch):
    (tree / "prefix" / "share").mkdir(parents=True)
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tree / 'ros'}:{tree / 'root'}")  # a missing folder is left out
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tree / "prefix"))
    assert uv.package_roots([tree / "urdf", tree / "root"]) == [
        str(tree / "urdf"),
        str(tree / "root"),
        str(tree / "prefix" / "share"),
    ]


SECRET_URDF = """<?xml version="1.0"?>
<robot name="leaky">
  <link name="base">
    <visual><geometry><mesh filename="package://pkg/meshes/a.stl"/></geometry></visual>
    <visual><geometry><mesh filename="package://pkg/../../secret/data.obj"/></geometry></visual>
    <inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <link name="arm">
    <visual><geometry><mesh filename="../secret/data.stl"/></geometry></visual>
    <inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <joint name="arm_joint" type="continuous">
    <parent link="base"/><child link="arm"/><origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
  </joint>
</robot>
"""


def test_a_file_outside_the_packages_is_not_embedded(tree):
    urdf = tree / "urdf" / "leaky.urdf"
    urdf.write_text(SECRET_URDF)
    robot = gm.RobotModel.from_urdf(urdf, root_joint="planar", package_dirs=[tree / "root"])
    system = types.SimpleNamespace(robot=robot, trail_frame=None)
    t = np.linspace(0.0, 1.0, 11)
    q = np.tile(pin.neutral(robot.model), (t.size, 1))
    with pytest.warns(GeomechWarning) as caught:
        html = replay_html(system, types.SimpleNamespace(t=t, q=q), tree / "out.html").read_text()
    (message,) = geomech_warnings(caught)
    assert "'package://pkg/../../secret/data.obj' leads outside package 'pkg': refused" in message
    assert "'../secret/data.stl' leads outside the URDF's folder" in message
    meshes = [
        c["object"]["geometries"][0]["data"]
        for c in by_type(decode_commands(html), "set_object")
        if c["object"]["geometries"][0]["type"] == "_meshfile_geometry"
    ]
    assert [m.data for m in meshes] == [(tree / "root" / "pkg" / "meshes" / "a.stl").read_bytes()]
    assert len(embedded(html, rp.MESHES_ELEMENT_ID)) == 1
    # the arm lost its only visual and has no collision: a frame marker stands in
    assert {g.name for g in robot.visual_model.geometryObjects} == {
        "base_0",
        "arm_marker_x",
        "arm_marker_y",
        "arm_marker_z",
    }


# --------------------------------------------------------------- what stands in for what

STAND_IN_URDF = """<?xml version="1.0"?>
<robot name="stand_ins">
  <link name="base">
    <visual><geometry><mesh filename="package://gone/base.stl"/></geometry></visual>
    <visual><origin xyz="0 0 0.2"/><geometry><box size="0.1 0.1 0.1"/></geometry></visual>
    <collision><geometry><box size="0.5 0.3 0.2"/></geometry></collision>
  </link>
  <link name="wheel">
    <visual><geometry><mesh filename="package://gone/wheel.stl"/></geometry></visual>
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.1" length="0.04"/></geometry></collision>
  </link>
  <link name="caster"><collision><geometry><sphere radius="0.03"/></geometry></collision></link>
  <link name="hinge"><visual><geometry><mesh filename="package://gone/hinge.stl"/></geometry></visual></link>
  <link name="broken"><visual><geometry><mesh filename="broken.stl"/></geometry></visual></link>
  <link name="good"><visual><geometry><mesh filename="good.stl" scale="2 2 2"/></geometry></visual></link>
  <link name="footprint"/>
  <joint name="wheel_joint" type="continuous"><parent link="base"/><child link="wheel"/>
    <origin xyz="0 0.2 0"/><axis xyz="0 1 0"/></joint>
  <joint name="caster_joint" type="fixed"><parent link="base"/><child link="caster"/><origin xyz="-0.2 0 -0.05"/></joint>
  <joint name="hinge_joint" type="revolute"><parent link="base"/><child link="hinge"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="broken_joint" type="fixed"><parent link="base"/><child link="broken"/></joint>
  <joint name="good_joint" type="fixed"><parent link="base"/><child link="good"/><origin xyz="0 0 0.3"/></joint>
  <joint name="footprint_joint" type="fixed"><parent link="base"/><child link="footprint"/></joint>
</robot>
"""


@pytest.fixture
def stand_ins(tmp_path):
    urdf = tmp_path / "stand_ins.urdf"
    urdf.write_text(STAND_IN_URDF)
    (tmp_path / "broken.stl").write_bytes(b"\0" * 84 + b"\x01")  # exists, coal / assimp cannot load it
    write_binary_stl(tmp_path / "good.stl")
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
    return model, urdf


def test_links_without_a_usable_visual_get_stand_ins_and_one_warning(stand_ins):
    model, urdf = stand_ins
    with pytest.raises(ValueError, match="could not be found"):  # what Pinocchio alone does
        pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geometry = uv.visual_geometry(model, urdf)
    (message,) = geomech_warnings(caught)
    objects = {g.name: g for g in geometry.geometryObjects}
    assert set(objects) == {
        "base_1",
        "wheel_collision_0",
        "caster_collision_0",
        "hinge_marker_x",
        "hinge_marker_y",
        "hinge_marker_z",
        "broken_marker_x",
        "broken_marker_y",
        "broken_marker_z",
        "good_0",
    }
    # the box keeps its index in the file (base_1) though the mesh before it is gone
    assert type(objects["base_1"].geometry).__name__ == "Box"
    np.testing.assert_allclose(objects["base_1"].placement.translation, [0, 0, 0.2])
    # the wheel's collision cylinder, where the collision is, in the stand-in colour
    wheel = objects["wheel_collision_0"]
    assert type(wheel.geometry).__name__ == "Cylinder" and wheel.geometry.radius == pytest.approx(0.1)
    assert wheel.parentJoint == model.getJointId("wheel_joint")
    np.testing.assert_allclose(wheel.placement.rotation, pin.rpy.rpyToMatrix(1.5707963, 0, 0), atol=1e-12)
    np.testing.assert_allclose(wheel.meshColor, uv.STAND_IN_RGBA)
    # a marker: three boxes along the link's axes, on the hinge's joint
    x = objects["hinge_marker_x"]
    assert x.parentJoint == model.getJointId("hinge_joint")
    np.testing.assert_allclose(
        2 * np.asarray(x.geometry.halfSide), [uv.MARKER_LENGTH, uv.MARKER_LENGTH / 12, uv.MARKER_LENGTH / 12]
    )
    np.testing.assert_allclose(x.placement.translation, [uv.MARKER_LENGTH / 2, 0, 0])
    np.testing.assert_allclose(objects["good_0"].meshScale, [2, 2, 2])
    assert objects["good_0"].meshPath == str(urdf.parent / "good.stl")
    # the one warning: the missing package once with its three files, the unloadable file with
    # coal's reason, and what stands in (the caster never had a visual: not a stand-in for one)
    assert message.startswith("4 mesh files of the URDF cannot be drawn and are skipped: package 'gone' not found")
    for name in ("package://gone/base.stl", "package://gone/wheel.stl", "package://gone/hinge.stl"):
        assert message.count(name) == 1
    assert "'broken.stl': " in message and "(link broken)" in message and "Hint" not in message
    assert "Drawn by their collision shapes instead: wheel." in message
    assert "Drawn as a frame marker: hinge, broken" in message


def test_everything_present_is_what_pinocchio_builds(stand_ins):
    model, urdf = stand_ins
    text = urdf.read_text().replace("package://gone/", "")
    for name in ("base", "wheel", "hinge"):
        write_binary_stl(urdf.parent / f"{name}.stl")
    write_binary_stl(urdf.parent / "broken.stl")
    urdf.write_text(text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ours = uv.visual_geometry(model, urdf, [urdf.parent])
    assert not geomech_warnings(caught)
    theirs = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, None, [str(urdf.parent)])
    extra = [g.name for g in ours.geometryObjects if g.name not in {h.name for h in theirs.geometryObjects}]
    assert extra == ["caster_collision_0"]  # a link with collision shapes only is drawn by them
    for g in theirs.geometryObjects:
        h = ours.geometryObjects[ours.getGeometryId(g.name)]
        assert (h.parentJoint, h.parentFrame, h.meshPath) == (g.parentJoint, g.parentFrame, g.meshPath)
        assert h.placement.isApprox(g.placement)
        np.testing.assert_array_equal(h.meshScale, g.meshScale)
        np.testing.assert_array_equal(h.meshColor, g.meshColor)


# ------------------------------------------------------ published robots without their meshes

KINDS = {  # test URDF -> its mesh package (not installed)
    "turtlebot3_burger": "turtlebot3_description",
    "pioneer3dx": "p2os_urdf",
    "jackal": "jackal_description",
    "husky": "husky_description",
    "racecar": "racecar_description",
}


def drive(model, T=2.0, samples=41):
    """(t, q): the planar root on a circle of radius 1, continuous joints turning at 3 rad/s,
    revolute joints swinging by 0.3 rad; samples 0.05 s apart (turns of 0.15 rad per sample)."""
    t = np.linspace(0.0, T, samples)
    q = np.tile(pin.neutral(model), (t.size, 1))
    heading = 0.5 * t
    for j in range(1, model.njoints):
        a, kind = model.idx_qs[j], model.joints[j].shortname()
        if kind == "JointModelPlanar":
            q[:, a : a + 4] = np.column_stack([np.sin(heading), 1 - np.cos(heading), np.cos(heading), np.sin(heading)])
        elif model.nqs[j] == 2:  # continuous
            q[:, a : a + 2] = np.column_stack([np.cos(3 * t), np.sin(3 * t)])
        elif model.nqs[j] == 1:
            q[:, a] = 0.3 * np.sin(2 * t)
    return t, q


def drawable_links(urdf):
    """Links that declare a visual or a collision."""
    return [
        link.get("name")
        for link in ET.parse(urdf).getroot().findall("link")
        if link.find("visual") is not None or link.find("collision") is not None
    ]


def tiago_urdf_alone(tmp_path):
    """TIAGo's URDF copied out of example-robot-data: no package folder can be found from it."""
    urdf, _ = tiago_or_skip()
    copy = tmp_path / "tiago.urdf"
    shutil.copyfile(urdf, copy)
    return copy


def robot_without_meshes(kind, tmp_path):
    """(system, urdf, package) of one of the six kinds, built without its mesh package."""
    if kind == "tiago":
        urdf, package = tiago_urdf_alone(tmp_path), "example-robot-data"
        full = pin.buildModelFromUrdf(str(urdf), pin.JointModelPlanar())
        keep = {"root_joint", "wheel_left_joint", "wheel_right_joint", "arm_1_joint", "head_1_joint"}
        lock = {full.names[i]: 0.0 for i in range(1, full.njoints) if full.names[i] not in keep}
        robot = gm.RobotModel.from_urdf(urdf, root_joint="planar", lock=lock)
    else:
        urdf, package = ROBOTS / f"{kind}.urdf", KINDS[kind]
        robot = gm.RobotModel.from_urdf(urdf, root_joint="planar")
    return types.SimpleNamespace(robot=robot, trail_frame="base_link"), urdf, package


@pytest.mark.parametrize("kind", [*KINDS, "tiago"])
def test_published_robots_replay_without_their_meshes(kind, tmp_path):
    system, urdf, package = robot_without_meshes(kind, tmp_path)
    model = system.robot.model
    t, q = drive(model)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clock = time.perf_counter()
        page = replay_html(system, types.SimpleNamespace(t=t, q=q), tmp_path / f"{kind}.html")
        seconds = time.perf_counter() - clock  # printed for docs/replays.md, not asserted
    (message,) = geomech_warnings(caught)  # one warning, from building the visuals
    meshes = {m.get("filename") for m in ET.parse(urdf).getroot().findall("link/visual/geometry/mesh")}
    assert message.startswith(f"{len(meshes)} mesh file")
    assert f"package {package!r} not found in the package folders" in message
    assert all(message.count(repr(m)) == 1 for m in meshes)  # each mesh named once

    html = page.read_text()
    assert embedded(html, rp.MESHES_ELEMENT_ID) == []
    commands = decode_commands(html)
    drawn = {c["path"] for c in by_type(commands, "set_object")} - {rp.TRAIL_PATH}
    gmodel = system.robot.visual_model
    assert drawn == {rp.visual_path(g.name) for g in gmodel.geometryObjects}
    # every link that declares something to draw is drawn (by its primitives, a stand-in or a marker)
    for link in drawable_links(urdf):
        assert any(p.startswith(rp.visual_path(link) + "_") for p in drawn), link
    # and moves with it: the keyframes are Pinocchio's placements of the geometry built
    clips = clips_of(commands)
    expected = placements_at(system, q[::2])  # every 3rd frame (30 fps) is every 2nd sample
    for i, g in enumerate(gmodel.geometryObjects):
        keys = keyframe_placements(clips[rp.visual_path(g.name)])
        np.testing.assert_allclose(keys[::3], expected[:, i], atol=1e-9)
    print(f"{kind}: {gmodel.ngeoms} objects, {page.stat().st_size / 1e6:.2f} MB, visuals and replay {seconds:.2f} s")


def test_the_racecar_draws_its_four_wheels_and_two_steering_hinges(tmp_path):
    system, urdf, _ = robot_without_meshes("racecar", tmp_path)
    with pytest.warns(GeomechWarning):
        names = {g.name for g in system.robot.visual_model.geometryObjects}
    wheels = [f"{side}_{end}_wheel" for side in ("left", "right") for end in ("front", "rear")]
    assert {f"{w}_collision_0" for w in wheels} <= names
    assert {f"{side}_steering_hinge_marker_{a}" for side in ("left", "right") for a in "xyz"} <= names
    assert "camera_link_collision_0" in names and "laser_0" in names  # collision only; a box visual
    model = system.robot.model
    hinge = system.robot.visual_model.geometryObjects[
        system.robot.visual_model.getGeometryId("left_front_wheel_collision_0")
    ]
    assert model.names[model.parents[hinge.parentJoint]] == "left_steering_hinge_joint"


@needs_chromium
def test_screenshot_shows_husky_without_its_meshes(tmp_path):
    system, _, _ = robot_without_meshes("husky", tmp_path)
    with pytest.warns(GeomechWarning):
        gmodel = system.robot.visual_model
    green, red = np.array([0.1, 0.75, 0.2, 1.0]), np.array(uv._MARKER_AXES[0][2].split(), float)
    gmodel.geometryObjects[gmodel.getGeometryId("base_link_collision_0")].meshColor = green
    wheel = gmodel.geometryObjects[gmodel.getGeometryId("front_right_wheel_link_collision_0")]
    blue = np.array([0.15, 0.25, 0.9, 1.0])
    wheel.meshColor = blue
    t, q = drive(system.robot.model)
    page = replay_html(system, types.SimpleNamespace(t=t, q=q), tmp_path / "husky.html")
    img = chromium_screenshot(page, tmp_path / "husky.png", 2000)
    counts = {
        name: int(near(img, rgba, tol=30).sum())
        for name, rgba in (("base box", green), ("wheel cylinder", blue), ("bumper marker", red))
    }
    assert counts["base box"] > 500 and counts["wheel cylinder"] > 50 and counts["bumper marker"] > 5, counts
