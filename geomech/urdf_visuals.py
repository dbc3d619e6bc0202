"""The visual geometry of a URDF as a replay draws it, from a URDF whose mesh files may be missing.

A robot's URDF often arrives without its mesh package (``package://turtlebot3_description/...``
with no ``turtlebot3_description`` folder on the machine). Pinocchio's ``buildGeomFromUrdf``
refuses the whole file then; :func:`visual_geometry` builds what can be drawn instead:

1. Each ``<mesh filename>`` is resolved by :func:`resolve_mesh` *inside* its folder only: a
   ``package://PACKAGE/PATH`` inside ``ROOT/PACKAGE`` for a package root ``ROOT``, a relative
   ``PATH`` inside the URDF's folder or a package root. A path that leaves that folder
   (``package://pkg/../../secret/data.obj``, ``package://pkg//etc/x.stl``) is refused, so a URDF
   cannot pull an unrelated file into a replay. Absolute paths and ``file://`` URIs are read as
   written (the URDF names them outright, as xacro's ``$(find pkg)`` does).
2. A mesh that cannot be used (package not found, file missing, escaping its folder, not
   loadable by coal / assimp) is left out.
3. A link left without a visual that way, or declared with collision shapes only, is drawn by its
   collision shapes (boxes, cylinders, spheres, usable meshes) in :data:`STAND_IN_RGBA`; a link
   with nothing drawable left gets a small frame marker (:data:`MARKER_LENGTH`, x red, y green,
   z blue). Links that declare neither visuals nor collisions (``base_footprint``, sensor frames)
   stay undrawn.
4. One ``GeomechWarning`` names every skipped mesh (a missing package once, with its files) and
   the links drawn by stand-ins.

The rewritten URDF (absolute mesh paths) is then given to Pinocchio's
``buildGeomFromUrdfString``, so placements, colours and scales are Pinocchio's own. Geometry
objects keep Pinocchio's names ``LINK_i`` with ``i`` the visual's index in the original file;
stand-ins are ``LINK_collision_i`` and ``LINK_marker_x`` / ``_y`` / ``_z``.
"""

from __future__ import annotations

import copy
import os
import re
import warnings
import xml.etree.ElementTree as ET

import coal
import pinocchio as pin

from .errors import GeomechWarning, ModelFileError

__all__ = ["MARKER_LENGTH", "STAND_IN_RGBA", "package_roots", "resolve_mesh", "visual_geometry"]

#: length (m) of each axis of the frame marker drawn for a link with nothing drawable.
MARKER_LENGTH = 0.1
#: colour of collision shapes drawn for a link without a usable visual (a translucent grey blue).
STAND_IN_RGBA = (0.55, 0.62, 0.72, 0.6)
_MARKER_AXES = (
    ("x", (1, 0, 0), "0.9 0.15 0.15 1"),
    ("y", (0, 1, 0), "0.15 0.75 0.2 1"),
    ("z", (0, 0, 1), "0.2 0.35 0.9 1"),
)


class UnusableMesh(ValueError):
    """A mesh filename that cannot be drawn; ``package`` is set when its package is not found."""

    def __init__(self, reason: str, package: str | None = None):
        super().__init__(reason)
        self.package = package


def package_roots(package_dirs=()) -> list[str]:
    """The folders searched for ``package://`` packages, in order: ``package_dirs``, then
    ``$ROS_PACKAGE_PATH``, then ``share`` of each ``$AMENT_PREFIX_PATH`` prefix (Pinocchio's own
    search list); existing folders only, each once."""
    env = lambda name: [d for d in os.environ.get(name, "").split(os.pathsep) if d]  # noqa: E731
    candidates = [os.fspath(d) for d in package_dirs] + env("ROS_PACKAGE_PATH")
    candidates += [os.path.join(prefix, "share") for prefix in env("AMENT_PREFIX_PATH")]
    roots = []
    for d in candidates:
        d = os.path.normpath(os.path.abspath(d))
        if os.path.isdir(d) and d not in roots:
            roots.append(d)
    return roots


def _contained(relative: str, filename: str, where: str) -> str:
    """``relative`` normalised, or UnusableMesh if it leads out of the folder it is taken in."""
    rest = os.path.normpath(relative)
    if os.path.isabs(rest) or rest == ".." or rest.startswith(".." + os.sep):
        raise UnusableMesh(
            f"{filename!r} leads outside {where}: refused (a mesh path must stay "
            "inside its package, or the URDF's folder)"
        )
    return rest


def resolve_mesh(filename: str, urdf_dir, roots) -> str:
    """The file a URDF ``<mesh filename>`` names, resolved inside its folder (module docstring).

    ``urdf_dir``: the URDF's folder; ``roots``: package roots (:func:`package_roots`). Returns
    an absolute normalised path of an existing file; raises :class:`UnusableMesh` (a
    ``ValueError``) saying why not.
    """
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://") :].partition("/")
        if package in ("", ".", "..") or not rest:
            raise UnusableMesh(f"{filename!r} is not package://PACKAGE/PATH")
        rest = _contained(rest, filename, f"package {package!r}")
        bases = [os.path.join(r, package) for r in roots if os.path.isdir(os.path.join(r, package))]
        if not bases:
            raise UnusableMesh(f"package {package!r} not found", package=package)
    elif filename.startswith("file://"):
        path = filename[len("file://") :]
        if not os.path.isabs(path):
            raise UnusableMesh(f"{filename!r} is not file:///ABSOLUTE/PATH")
        bases, rest = [os.path.dirname(path)], os.path.basename(path)
    elif re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", filename):
        raise UnusableMesh(f"{filename!r}: only package://, file:// and file paths are read")
    elif os.path.isabs(filename):
        bases, rest = [os.path.dirname(filename)], os.path.basename(filename)
    else:
        bases = [os.fspath(urdf_dir)] + list(roots)
        rest = _contained(filename, filename, "the URDF's folder and the package folders")
    for base in bases:
        candidate = os.path.normpath(os.path.join(os.path.abspath(base), rest))
        if os.path.isfile(candidate):
            return candidate
    where = ", ".join(repr(os.path.abspath(b)) for b in bases)
    raise UnusableMesh(f"{filename!r}: no such file in {where}")


def _load_message(exc) -> str:
    """The reason in coal's assimp error (without its C++ location and its hint)."""
    text = str(exc)
    m = re.search(r"message:\s*(.*)", text, re.S)
    lines = (m.group(1) if m else text).splitlines()
    return " ".join(line.strip() for line in lines if line.strip() and not line.startswith("Hint:"))


class _Visuals:
    """The links of a URDF document, rewritten to what can be drawn (see visual_geometry)."""

    def __init__(self, urdf_path, package_dirs):
        self.urdf_dir = os.path.dirname(os.path.abspath(urdf_path))
        self.roots = package_roots(package_dirs)
        self.loader = coal.CachedMeshLoader()
        self.files = {}  # mesh filename -> absolute path or UnusableMesh

    def start(self):
        """Forget a previous rewrite (not the files found)."""
        self.skipped = {}  # mesh filename -> (UnusableMesh, [link names])
        self.names = {}  # Pinocchio's geometry object name -> the name to give it
        self.collision_links, self.marker_links = [], []

    def unloadable(self, exc) -> bool:
        """Mark the files coal could not load (named in its error ``exc``, else each one tried
        alone) as unusable; False if there is none (the error is about something else)."""
        used = {f: p for f, p in self.files.items() if isinstance(p, str)}
        bad = [f for f, p in used.items() if p in str(exc)]
        if bad:
            bad = [max(bad, key=lambda f: len(used[f]))]  # the longest path named: not a prefix of it
            reasons = {bad[0]: exc}
        else:
            reasons = {}
            for f, p in used.items():
                try:
                    coal.MeshLoader().load(p)
                except ValueError as error:
                    reasons[f] = error
            bad = list(reasons)
        for f in bad:
            self.files[f] = UnusableMesh(f"{f!r}: {_load_message(reasons[f])}")
        return bool(bad)

    def usable(self, element) -> bool:
        """Whether a <visual> or <collision> can be drawn; a usable mesh gets its absolute path."""
        geometry = element.find("geometry")
        shapes = [] if geometry is None else list(geometry)
        if not shapes:
            return False
        mesh = shapes[0]
        if mesh.tag != "mesh":
            return mesh.tag in ("box", "cylinder", "sphere")
        filename = (mesh.get("filename") or "").strip()
        if filename not in self.files:
            try:
                path = resolve_mesh(filename, self.urdf_dir, self.roots)
                if not os.access(path, os.R_OK):
                    raise UnusableMesh(f"{filename!r}: {path!r} is not readable")
                self.files[filename] = path
            except UnusableMesh as exc:
                self.files[filename] = exc
        found = self.files[filename]
        if isinstance(found, UnusableMesh):
            return False
        mesh.set("filename", found)
        return True

    def rewrite(self, link):
        """Keep a link's usable visuals; add stand-ins where none is left (module docstring)."""
        name = link.get("name")
        visuals = link.findall("visual")
        kept = []
        for i, visual in enumerate(visuals):
            if self.usable(visual):
                kept.append(f"{name}_{i}")
            else:
                link.remove(visual)
                self._skip(visual, name)
        if kept or not (visuals or link.findall("collision")):
            self.names.update({f"{name}_{j}": new for j, new in enumerate(kept)})
            return
        stand_ins = [c for c in link.findall("collision") if self.usable(c)]
        for i, collision in enumerate(stand_ins):
            visual = ET.SubElement(link, "visual")
            visual.extend(e for e in collision if e.tag in ("origin", "geometry"))
            ET.SubElement(
                ET.SubElement(visual, "material", name="geomech_stand_in"),
                "color",
                rgba=" ".join(str(c) for c in STAND_IN_RGBA),
            )
            self.names[f"{name}_{i}"] = f"{name}_collision_{i}"
        if stand_ins:
            if visuals:
                self.collision_links.append(name)
            return
        for i, (axis, direction, rgba) in enumerate(_MARKER_AXES):
            visual = ET.SubElement(link, "visual")
            ET.SubElement(visual, "origin", xyz=" ".join(str(MARKER_LENGTH / 2 * d) for d in direction))
            size = [MARKER_LENGTH if d else MARKER_LENGTH / 12 for d in direction]
            ET.SubElement(ET.SubElement(visual, "geometry"), "box", size=" ".join(map(str, size)))
            ET.SubElement(ET.SubElement(visual, "material", name=f"geomech_marker_{axis}"), "color", rgba=rgba)
            self.names[f"{name}_{i}"] = f"{name}_marker_{axis}"
        self.marker_links.append(name)

    def _skip(self, visual, link):
        geometry = visual.find("geometry")
        mesh = None if geometry is None else geometry.find("mesh")
        if mesh is None:
            return  # an empty or unsupported shape: Pinocchio would not draw it either
        filename = (mesh.get("filename") or "").strip()
        reason, links = self.skipped.setdefault(filename, (self.files[filename], []))
        if link not in links:
            links.append(link)

    def message(self) -> str | None:
        """The one warning about what was skipped and what stands in, or None."""
        if not self.skipped:
            return None
        missing, parts = {}, []
        for filename, (reason, links) in self.skipped.items():
            if reason.package is not None:
                missing.setdefault(reason.package, []).append(filename)
            else:
                parts.append(f"{reason} (link{'s' if len(links) > 1 else ''} {', '.join(links)})")
        searched = ", ".join(repr(r) for r in self.roots) or "none"
        for package, files in missing.items():
            parts.insert(
                0,
                f"package {package!r} not found in the package folders (searched: {searched}; "
                f"pass package_dirs (the CLI: --package-dir) or set ROS_PACKAGE_PATH): its meshes "
                f"{', '.join(repr(f) for f in files)}",
            )
        count = len(self.skipped)
        text = f"{count} mesh file{'s' if count > 1 else ''} of the URDF cannot be drawn and {'are' if count > 1 else 'is'} skipped: "
        text += "; ".join(parts)
        if self.collision_links:
            text += f". Drawn by their collision shapes instead: {', '.join(self.collision_links)}"
        if self.marker_links:
            text += f". Drawn as a frame marker: {', '.join(self.marker_links)}"
        return text


def visual_geometry(model: pin.Model, urdf_path, package_dirs=()) -> pin.GeometryModel:
    """The visual ``GeometryModel`` of ``urdf_path`` for ``model`` (built from that URDF), with
    unusable meshes skipped and stand-ins for links left undrawn (see the module docstring).

    ``package_dirs``: folders holding the packages of ``package://`` paths (searched before
    ``$ROS_PACKAGE_PATH`` and ``$AMENT_PREFIX_PATH``). Warns once (``GeomechWarning``) when a
    mesh is skipped; raises ``ModelFileError`` only if the file is not well-formed XML.
    """
    try:
        document = ET.parse(urdf_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelFileError(f"could not read the visuals of URDF '{urdf_path}': {exc}") from None
    for element in document.iter():
        if isinstance(element.tag, str) and "}" in element.tag:
            element.tag = element.tag.split("}", 1)[1]  # a namespaced document: plain URDF tags
    visuals = _Visuals(urdf_path, package_dirs)
    while True:  # once, unless coal / assimp cannot load a mesh file: then without that file
        visuals.start()
        robot = copy.deepcopy(document)
        for link in robot.findall("link"):
            visuals.rewrite(link)
        try:
            geometry = pin.buildGeomFromUrdfString(
                model, ET.tostring(robot, encoding="unicode"), pin.GeometryType.VISUAL, None, [], visuals.loader
            )
            break
        except ValueError as exc:
            if not visuals.unloadable(exc):
                raise
    for g in geometry.geometryObjects:
        g.name = visuals.names.get(g.name, g.name)
    message = visuals.message()
    if message is not None:
        warnings.warn(message, GeomechWarning, stacklevel=2)
    return geometry
