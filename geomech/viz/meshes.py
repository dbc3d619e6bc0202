"""Mesh files of visual geometry objects, read once each for embedding in an offline replay.

A coal / hpp-fcl ``BVHModel*`` geometry object built by ``pinocchio.buildGeomFromUrdf`` keeps the
path of its mesh file in ``GeometryObject.meshPath``; meshcat draws such a mesh from the file's
contents (``meshcat.geometry.MeshGeometry``: the bytes of an STL file as a msgpack ``Uint8Array``
extension, the text of an OBJ or COLLADA file as a string), which three.js parses in the browser.

:class:`MeshTable` reads every distinct file (by resolved path) once and remembers the files it
could not use, with the geometry objects that refer to them, so that the caller can warn once.
"""

from __future__ import annotations

import os
import re

import meshcat.geometry as mc_geom
import umsgpack

__all__ = ["MESH_FORMATS", "MeshTable", "is_mesh", "read_mesh"]

#: file suffix (lower case) -> meshcat mesh format.
MESH_FORMATS = {".stl": "stl", ".obj": "obj", ".dae": "dae"}

# meshcat's msgpack extension code of a Uint8Array (meshcat.geometry.threejs_type(np.uint8)).
_UINT8_EXT = 0x12


def is_mesh(geometry) -> bool:
    """True for a coal / hpp-fcl mesh (``BVHModelOBBRSS``, ``BVHModelOBB``, ...)."""
    return type(geometry).__name__.startswith("BVHModel")


def _check_stl(data: bytes) -> None:
    if len(data) >= 84:
        triangles = int.from_bytes(data[80:84], "little")
        if triangles > 0 and len(data) == 84 + 50 * triangles:
            return  # binary STL
    if data.lstrip()[:5].lower() == b"solid" and b"facet" in data and b"endsolid" in data[-4096:].lower():
        return  # ASCII STL
    raise ValueError(
        f"not an STL file ({len(data)} bytes: neither a binary STL whose size is "
        "84 + 50 * (triangle count) nor an ASCII STL 'solid ... facet ... endsolid')"
    )


def read_mesh(path) -> mc_geom.MeshGeometry:
    """The meshcat geometry of the mesh file ``path`` (``.stl``, ``.obj`` or ``.dae``).

    The file's contents are embedded unchanged: an STL as bytes (binary or ASCII), an OBJ or a
    COLLADA file as UTF-8 text. A light check rejects files three.js could not parse (an STL
    whose size does not match its triangle count, an OBJ without vertices, a DAE that is not
    COLLADA).

    Raises
    ------
    OSError
        The file cannot be read (missing, a directory, no permission).
    ValueError
        Unsupported suffix, or contents that are not a mesh of that format.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    fmt = MESH_FORMATS.get(suffix)
    if fmt is None:
        supported = ", ".join(sorted(MESH_FORMATS))
        raise ValueError(f"unsupported mesh format {suffix or '(no suffix)'!r} ({supported} are)")
    with open(path, "rb") as f:
        data = f.read()
    if fmt == "stl":
        _check_stl(data)
        return mc_geom.MeshGeometry(umsgpack.Ext(_UINT8_EXT, data), fmt)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text ({exc})") from None
    if fmt == "obj" and not re.search(r"^\s*v\s", text, re.M):
        raise ValueError("not an OBJ file (no vertex line 'v x y z')")
    if fmt == "dae" and "<COLLADA" not in text:
        raise ValueError("not a COLLADA file (no <COLLADA> element)")
    return mc_geom.MeshGeometry(text, fmt)


class MeshTable:
    """The distinct mesh files of a set of geometry objects, each read once.

    ``entries`` is the list of :class:`meshcat.geometry.MeshGeometry` read so far (one per
    distinct file); ``failures`` maps a mesh path that could not be used to
    ``(reason, [geometry object names])``.
    """

    def __init__(self):
        self.entries: list[mc_geom.MeshGeometry] = []
        self.failures: dict[str, tuple[str, list[str]]] = {}
        self._index: dict[str, int | str] = {}  # resolved path -> entry index, or failure key

    def add(self, mesh_path, object_name: str) -> int | None:
        """Index in ``entries`` of the mesh file ``mesh_path``, or None if it cannot be used."""
        mesh_path = os.fspath(mesh_path) if mesh_path else ""
        key = os.path.realpath(mesh_path) if mesh_path else ""
        if key not in self._index:
            try:
                if not mesh_path:
                    raise ValueError("the geometry object has no meshPath")
                self.entries.append(read_mesh(mesh_path))
                self._index[key] = len(self.entries) - 1
            except (OSError, ValueError) as exc:
                reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
                self.failures[mesh_path] = (reason, [])
                self._index[key] = mesh_path
        found = self._index[key]
        if isinstance(found, str):
            self.failures[found][1].append(object_name)
            return None
        return found

    def failure_message(self) -> str | None:
        """One sentence naming every unusable mesh file and its geometry objects, or None."""
        if not self.failures:
            return None
        parts = [
            f"{path!r} (geometry object{'s' if len(names) > 1 else ''} {', '.join(repr(n) for n in names)}): {reason}"
            for path, (reason, names) in self.failures.items()
        ]
        return (
            f"replay_html could not read {len(parts)} mesh file{'s' if len(parts) > 1 else ''} "
            f"and skipped the geometry objects that use {'them' if len(parts) > 1 else 'it'}: " + "; ".join(parts)
        )
