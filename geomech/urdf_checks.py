"""A URDF file read before Pinocchio does: its tree, its numbers and its mimic joints.

Pinocchio parses URDFs with urdfdom, which skips an element it cannot read and goes on: a typo in
a mass (``value="1O.0"``) drops the link's whole ``<inertial>`` (the link becomes massless) and
prints C++ lines to stderr, ``<axis xyz="0 0 0"/>`` gives a joint without a direction, a
``<mimic>`` joint becomes an independent degree of freedom. :func:`check_urdf` refuses all of
these with one :class:`~geomech.errors.ModelFileError` naming the link or joint, the element, the
attribute and what a valid value is; :func:`quiet_stderr` keeps urdfdom's own lines from the
user's terminal (they are returned, for an error message or a warning).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from .errors import ModelFileError

#: a decimal number as urdfdom reads one (no inf, nan, hex or digit separators)
_NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*")
#: how many problems one error lists
_SHOWN = 8

# (element path, attribute, count, rule) for each link; rule: "any", ">=0", ">0", "nonzero"
_LINK_NUMBERS = [
    ("inertial/origin", "xyz", 3, "any"),
    ("inertial/origin", "rpy", 3, "any"),
    ("inertial/mass", "value", 1, ">=0"),
    *[("inertial/inertia", a, 1, "any") for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")],
    *[(f"{kind}/origin", a, 3, "any") for kind in ("visual", "collision") for a in ("xyz", "rpy")],
    *[
        (f"{kind}/geometry/{shape}", a, 1, ">0")
        for kind in ("visual", "collision")
        for shape, attributes in (
            ("cylinder", ("radius", "length")),
            ("sphere", ("radius",)),
            ("capsule", ("radius", "length")),
        )
        for a in attributes
    ],
    *[(f"{kind}/geometry/box", "size", 3, ">0") for kind in ("visual", "collision")],
    *[(f"{kind}/geometry/mesh", "scale", 3, "nonzero") for kind in ("visual", "collision")],
]
_JOINT_NUMBERS = [
    ("origin", "xyz", 3, "any"),
    ("origin", "rpy", 3, "any"),
    ("axis", "xyz", 3, "axis"),
    ("limit", "lower", 1, "any"),
    ("limit", "upper", 1, "any"),
    ("limit", "effort", 1, ">=0"),
    ("limit", "velocity", 1, ">=0"),
    ("dynamics", "damping", 1, "any"),
    ("dynamics", "friction", 1, "any"),
    ("mimic", "multiplier", 1, "any"),
    ("mimic", "offset", 1, "any"),
    ("calibration", "rising", 1, "any"),
    ("calibration", "falling", 1, "any"),
    *[("safety_controller", a, 1, "any") for a in ("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity")],
]
_REQUIRED = {"inertial/mass": ("value",), "inertial/inertia": ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
_RULES = {"any": "", ">=0": " >= 0", ">0": " > 0", "nonzero": ", not all zero", "axis": ", not all zero"}
#: joint types whose axis gives their direction (urdfdom ignores the axis of fixed and floating joints)
_AXIS_TYPES = ("revolute", "continuous", "prismatic", "planar")


def _numbers(text: str, count: int, rule: str):
    """The ``count`` numbers of ``text``, or the reason they are not valid."""
    parts = text.split()
    if len(parts) != count:
        return f"has {len(parts)} entries, {count} expected"
    bad = [p for p in parts if not _NUMBER.fullmatch(p)]
    if bad:
        finite = all(p.lower().lstrip("+-") not in ("inf", "infinity", "nan") for p in bad)
        return f"{', '.join(repr(b) for b in bad)} is not a {'' if finite else 'finite '}number"
    values = np.array([float(p) for p in parts])
    if not np.all(np.isfinite(values)):
        return "is out of the floating-point range"
    if (
        (rule == ">=0" and np.any(values < 0))
        or (rule == ">0" and np.any(values <= 0))
        or (rule == "nonzero" and not np.any(values))
    ):
        return {">=0": "must be >= 0", ">0": "must be > 0", "nonzero": "must not be all zero"}[rule]
    return None


def _check_numbers(owner: str, element, table, problems):
    for where, attribute, count, rule in table:
        if rule == "axis":
            rule = "nonzero" if element.get("type") in _AXIS_TYPES else "any"
        for node in element.iterfind(where):
            text = node.get(attribute)
            if text is None:
                if attribute in _REQUIRED.get(where, ()):
                    problems.append(f"{owner} <{where}> has no {attribute}=...")
                continue
            reason = _numbers(text, count, rule)
            if reason:
                what = (f"{count} finite numbers" if count > 1 else "a finite number") + _RULES[rule]
                problems.append(f'{owner} <{where} {attribute}="{text}">: {reason} (give {what})')
    if table is _LINK_NUMBERS:
        for inertial in element.iterfind("inertial"):
            for child in ("mass", "inertia"):
                if inertial.find(child) is None:
                    problems.append(f"{owner} <inertial> has no <{child}> element")


def check_urdf(path, locked=()):
    """Read the URDF at ``path`` as XML and refuse, in one ModelFileError, what urdfdom would
    silently skip or misread: links and joints that do not form one tree (a link with two
    parents, a cycle, several roots), numbers that do not parse or are out of range (naming the
    link or joint, the element and the attribute: masses, inertias, origins, axes, limits,
    geometry sizes, ...), and ``<mimic>`` joints that are not in ``locked`` (joint names held
    fixed by ``lock=``): geomech does not couple them (each would move on its own)."""
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelFileError(f"could not parse URDF '{path}': not well-formed XML ({exc})") from None
    _check_tree(path, robot)
    problems = []
    for link in robot.findall("link"):
        _check_numbers(f"link '{link.get('name')}'", link, _LINK_NUMBERS, problems)
    for joint in robot.findall("joint"):
        _check_numbers(f"joint '{joint.get('name')}'", joint, _JOINT_NUMBERS, problems)
    if problems:
        shown = "; ".join(problems[:_SHOWN]) + (
            f"; and {len(problems) - _SHOWN} more" if len(problems) > _SHOWN else ""
        )
        raise ModelFileError(
            f"URDF '{path}' has values that cannot be used: {shown}. (Pinocchio's parser would "
            "skip or misread them: a link whose <inertial> it cannot read becomes massless.)"
        )
    mimics = [(j.get("name"), j.find("mimic")) for j in robot.findall("joint") if j.find("mimic") is not None]
    free = [(name, mimic) for name, mimic in mimics if name not in locked]
    if free:
        couplings = ", ".join(
            f"'{name}' = {mimic.get('multiplier', '1')} '{mimic.get('joint')}' + {mimic.get('offset', '0')}"
            for name, mimic in free[:4]
        ) + (", ..." if len(free) > 4 else "")
        lock = ", ".join(f"'{name}': 0.0" for name, _ in free)
        raise ModelFileError(
            f"URDF '{path}' has {len(free)} <mimic> joint(s), {couplings}: geomech does not apply such a "
            "coupling (each joint would move as an independent degree of freedom). Hold them fixed with "
            f"lock={{{lock}}} (a gripper's fingers: lock the leader too), or remove the <mimic> elements and "
            "couple the rates (v_follower = multiplier v_leader) with a gm.LinearConstraint"
        )


def _check_tree(path, robot):
    """The links and joints form one tree: a ModelFileError names a link with two parents, a
    cycle, or the roots."""
    links = [link.get("name") for link in robot.findall("link")]
    parent = {}
    for joint in robot.findall("joint"):
        p, c = joint.find("parent"), joint.find("child")
        if p is None or c is None:
            continue
        child = c.get("link")
        if child in parent:
            raise ModelFileError(
                f"URDF '{path}' is not a tree: link '{child}' has two parent joints "
                f"(from '{parent[child]}' and '{p.get('link')}')"
            )
        parent[child] = p.get("link")
    for start in parent:
        seen, link = {start}, parent[start]
        while link in parent:
            if link in seen:
                raise ModelFileError(f"URDF '{path}' is not a tree: its joints form a cycle through link '{link}'")
            seen.add(link)
            link = parent[link]
    roots = [name for name in links if name not in parent]
    if links and len(roots) != 1:
        raise ModelFileError(
            f"URDF '{path}' is not one tree: {len(roots)} links have no parent joint "
            f"({roots[:5]}); join them with joints"
        )


@contextlib.contextmanager
def quiet_stderr():
    """Redirect the process's stderr (file descriptor 2, where urdfdom's C++ code writes) to a
    temporary file while the block runs; yields a list that holds the captured text afterwards,
    one stripped line per entry, without urdfdom's ``at line N in file.cpp`` lines."""
    captured = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            lines = sink.read().decode(errors="replace").splitlines()
            captured += [line.strip() for line in lines if line.strip() and not line.strip().startswith("at line")]
