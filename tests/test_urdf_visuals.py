"""Visual geometry of URDFs whose mesh packages are missing (geomech.urdf_visuals)."""

import warnings

import numpy as np
import pinocchio as pin
import pytest

from geomech import urdf_visuals as uv
from geomech.errors import GeomechWarning

from test_replay import write_ascii_stl, write_binary_stl, write_obj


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
        str(tree / "urdf"), str(tree / "root"), str(tree / "prefix" / "share")]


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
    assert set(objects) == {"base_1", "wheel_collision_0", "caster_collision_0", "hinge_marker_x",
                            "hinge_marker_y", "hinge_marker_z", "broken_marker_x", "broken_marker_y",
                            "broken_marker_z", "good_0"}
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
    np.testing.assert_allclose(2 * np.asarray(x.geometry.halfSide), [uv.MARKER_LENGTH, uv.MARKER_LENGTH / 12,
                                                                     uv.MARKER_LENGTH / 12])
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
