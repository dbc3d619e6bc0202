"""Limits of a system: bounds on the controls, the joint velocities and the joint positions.

Three kinds of box bounds, each in the robot's own units:

- **control** ``lower <= u_i <= upper`` on actuator ``i`` (N, N m): the actuator's ``limit``, or
  for a :class:`~geomech.actuators.JointTorque` the URDF's ``<limit effort=...>``;
- **velocity** ``lower <= v_j <= upper`` on the velocity entry of a one-degree-of-freedom joint
  (m/s, rad/s: a wheel's speed), from the URDF's ``<limit velocity=...>``; ``v = rho(q) y``;
- **position** ``lower <= q_j <= upper`` on a revolute or prismatic joint (rad, m: a steering
  angle), from the URDF's ``<limit lower=... upper=...>``.

What Pinocchio stores when the URDF says nothing, and how it is read here (:func:`model_value`):
a joint without ``<limit>`` (a ``continuous`` joint may have none) and the planar and free-flyer
roots get ``inf`` or the largest double as effort and velocity; a revolute or prismatic joint
whose ``<limit>`` has no ``lower``/``upper`` gets ``lower = upper = 0`` (urdfdom's default). All of
these are *absent*, not bounds; so is an effort or velocity of 0, which URDF authors write when
they leave a value unspecified (a bound of 0 would forbid any motion). A continuous joint is
SO(2): its configuration has no position bounds (Pinocchio's ``+-1.01`` there bound the cosine and
sine, not the angle).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .checks import real_number
from .errors import GeomechInputError

__all__ = ["Bound", "Limits", "build_limits", "model_value", "limits_from_spec"]

#: magnitudes at or beyond this count as "no limit" in a Pinocchio model (it stores inf or DBL_MAX)
ABSENT = 1e300
#: slack (relative to max(1, |bound|)) within which a start or goal counts as inside its bounds
STATE_TOLERANCE = 1e-9
_KINDS = ("control", "velocity", "position")


def model_value(array, index) -> float | None:
    """The positive limit at ``index`` of one of Pinocchio's limit vectors (``effortLimit``,
    ``velocityLimit``), or None where the URDF gave none (see the module docstring)."""
    value = float(np.asarray(array, dtype=float)[index])
    return value if np.isfinite(value) and 0 < value < ABSENT else None


@dataclass(frozen=True)
class Bound:
    """One box bound: ``kind`` (``"control"``, ``"velocity"`` or ``"position"``), the ``name`` of
    the actuator or joint, the ``index`` in ``u``, ``v`` or ``q``, ``lower < upper``, the ``unit``
    and where it came from (``source``: ``"URDF"``, ``"actuator"`` or ``"limits"``)."""

    kind: str
    name: str
    index: int
    lower: float
    upper: float
    unit: str
    source: str

    def describe(self) -> str:
        what = {"control": "input", "velocity": "velocity", "position": "position"}[self.kind]
        return f"{self.name} {what} in [{self.lower:.6g}, {self.upper:.6g}] {self.unit} ({self.source})"


class Limits:
    """The bounds of a system (see the module docstring), with arrays for solvers:
    ``control_lower``/``control_upper`` ``(m,)``, ``velocity_lower``/``velocity_upper`` ``(nv,)``,
    ``position_lower``/``position_upper`` ``(nq,)`` (``-inf``/``inf`` where unbounded)."""

    def __init__(self, bounds, m: int, nv: int, nq: int):
        self.bounds = tuple(bounds)
        arrays = {"control": m, "velocity": nv, "position": nq}
        for kind, size in arrays.items():
            lo, hi = np.full(size, -np.inf), np.full(size, np.inf)
            for b in self.bounds:
                if b.kind == kind:
                    lo[b.index], hi[b.index] = b.lower, b.upper
            for a in (lo, hi):
                a.setflags(write=False)
            setattr(self, f"{kind}_lower", lo)
            setattr(self, f"{kind}_upper", hi)

    def __bool__(self):
        return bool(self.bounds)

    def of(self, kind: str) -> tuple:
        """The bounds of one kind."""
        return tuple(b for b in self.bounds if b.kind == kind)

    def describe(self) -> str:
        return "; ".join(b.describe() for b in self.bounds) if self.bounds else "no limits"

    def __repr__(self):
        return f"Limits({self.describe()})"

    def _samples(self, q, v, u):
        """``(bound, samples of its entry)`` for every bound whose array is given."""
        for kind, values in (("position", q), ("velocity", v), ("control", u)):
            if values is None:
                continue
            X = np.atleast_2d(np.asarray(values, dtype=float))
            for b in self.of(kind):
                yield b, X[:, b.index]

    def violations(self, q=None, v=None, u=None):
        """``[(bound, amount)]`` of the bounds the samples break, largest first, and the largest
        amount (0 if none): ``q`` ``(M, nq)``, ``v`` ``(M, nv)``, ``u`` ``(M', m)`` (any may be None)."""
        out = []
        for b, x in self._samples(q, v, u):
            amount = float(max(np.max(b.lower - x, initial=0.0), np.max(x - b.upper, initial=0.0)))
            if amount > 0:
                out.append((b, amount))
        out.sort(key=lambda item: -item[1])
        return out, (out[0][1] if out else 0.0)

    def active(self, q=None, v=None, u=None, tol: float = 1e-6) -> list:
        """Descriptions of the bounds that the samples reach within ``tol`` (relative to
        ``max(1, |bound|)``)."""
        return [
            b.describe()
            for b, x in self._samples(q, v, u)
            if np.any(x <= b.lower + tol * max(1.0, abs(b.lower)))
            or np.any(x >= b.upper - tol * max(1.0, abs(b.upper)))
        ]

    def check_state(self, q, v, name: str):
        """Raise a GeomechInputError if the configuration ``q`` ``(nq,)`` or the velocity ``v``
        ``(nv,)`` of a point named ``name`` (``"start"``, ``"goal"``) is outside its bounds."""
        for kind, values in (("position", q), ("velocity", v)):
            for b in self.of(kind):
                x = float(values[b.index])
                slack = STATE_TOLERANCE * max(1.0, abs(b.lower), abs(b.upper))
                if x < b.lower - slack or x > b.upper + slack:
                    raise GeomechInputError(
                        f"{name}: {b.name} has {kind} {x:.6g} {b.unit}, outside its bounds [{b.lower:.6g}, "
                        f"{b.upper:.6g}] {b.unit} ({b.source}); give a {name} inside them, or change the bound "
                        f"(limits={{{b.name!r}: ...}})"
                    )


def _pair(value, owner):
    if isinstance(value, (tuple, list, np.ndarray)) and len(value) == 2:
        lower, upper = (real_number(x, owner) for x in value)
        if not (np.isfinite(lower) and np.isfinite(upper)):
            raise GeomechInputError(f"{owner}: bounds must be finite, got {value!r}")
        if not lower < upper:
            raise GeomechInputError(f"{owner}: bounds (lower, upper) need lower < upper, got {value!r}")
        return float(lower), float(upper)
    raise GeomechInputError(f"{owner} must be a pair (lower, upper), got {value!r}")


def _symmetric(value, owner):
    """A number ``L > 0`` -> ``(-L, L)``; a pair -> checked pair."""
    if isinstance(value, (tuple, list, np.ndarray)):
        return _pair(value, owner)
    x = real_number(value, owner)
    if not (np.isfinite(x) and x > 0):
        raise GeomechInputError(f"{owner} must be a finite number > 0 or a pair (lower, upper), got {value!r}")
    return -x, x


def _model_bounds(robot):
    """``{joint name: {"position": pair or None, "velocity": pair or None}}`` from the model."""
    model = robot.model
    out = {}
    for j in robot.joints:
        entry = {"position": None, "velocity": None}
        if j.nv == 1:
            speed = model_value(model.velocityLimit, j.idx_v)
            entry["velocity"] = None if speed is None else (-speed, speed)
        if j.kind in ("prismatic", "revolute"):
            lo, hi = float(model.lowerPositionLimit[j.idx_q]), float(model.upperPositionLimit[j.idx_q])
            if max(abs(lo), abs(hi)) < ABSENT and lo < hi:
                entry["position"] = (lo, hi)
        out[j.name] = entry
    return out


def build_limits(robot, actuators, spec, m=None) -> Limits:
    """The :class:`Limits` of a system.

    ``spec``: ``"urdf"`` (the robot description's limits and the actuators' own), ``None`` (no
    limits at all; an actuator with a ``limit`` is then refused), or a mapping that changes the
    description's limits per name: a joint name to ``(lower, upper)`` (its position bounds), to
    ``{"position": (lower, upper) or None, "velocity": L or (lower, upper) or None}``, or to None
    (none of its bounds); an actuator name to ``L``, ``(lower, upper)`` or None (its input bounds).
    ``m``: the number of inputs (default: of the actuators; a system without actuators has ``k``).
    """
    actuators = list(actuators or [])
    m, nv, nq = (len(actuators) if m is None else m), robot.nv, robot.nq
    if spec is None:
        explicit = [a.name for a in actuators if a.limit is not None]
        if explicit:
            raise GeomechInputError(
                f"limits=None switches every bound off, but the actuators {explicit} have a "
                "limit: remove it, or keep limits (the default)"
            )
        return Limits((), m, nv, nq)
    if isinstance(spec, str):
        if spec != "urdf":
            raise GeomechInputError(f"limits must be 'urdf', None or a mapping {{name: bounds}}, got {spec!r}")
        spec = {}
    if not isinstance(spec, Mapping):
        raise GeomechInputError(f"limits must be 'urdf', None or a mapping {{name: bounds}}, got {spec!r}")
    joints = {j.name: j for j in robot.joints}
    by_actuator = {a.name: (i, a) for i, a in enumerate(actuators)}
    clash = sorted(set(joints) & set(by_actuator))
    if clash and any(name in spec for name in clash):
        raise GeomechInputError(
            f"limits: {clash} name both a joint and an actuator; give the actuators other names (name=...)"
        )
    table = _model_bounds(robot)
    sources = {(name, kind): "URDF" for name, e in table.items() for kind in e if e[kind] is not None}
    control = {}
    for name, (_, a) in by_actuator.items():
        pair = a.resolved_limit(robot)
        if pair is not None:
            control[name] = pair
            sources[(name, "control")] = "actuator" if a.limit is not None else "URDF"
    for name, value in spec.items():
        if name in by_actuator:
            if value is None:
                control.pop(name, None)
            else:
                control[name] = _symmetric(value, f"limits[{name!r}]")
                sources[(name, "control")] = "limits"
            continue
        if name not in joints:
            raise GeomechInputError(
                f"limits: {name!r} is neither a joint nor an actuator of '{robot.model.name}'; "
                f"its joints are {sorted(joints)}, its actuators {sorted(by_actuator)}"
            )
        joint = joints[name]
        if value is None:
            table[name] = {"position": None, "velocity": None}
            continue
        if not isinstance(value, Mapping):
            value = {"position": value}
        unknown = set(value) - {"position", "velocity"}
        if unknown:
            raise GeomechInputError(f"limits[{name!r}]: unknown keys {sorted(unknown)}; use 'position' and 'velocity'")
        if "position" in value:
            if value["position"] is not None and joint.kind not in ("prismatic", "revolute"):
                raise GeomechInputError(
                    f"limits[{name!r}]: the joint is {joint.kind}, which has no position bounds (only revolute and "
                    "prismatic joints do; a continuous joint is a circle)"
                )
            table[name]["position"] = (
                None if value["position"] is None else _pair(value["position"], f"limits[{name!r}]['position']")
            )
            sources[(name, "position")] = "limits"
        if "velocity" in value:
            if value["velocity"] is not None and joint.nv != 1:
                raise GeomechInputError(
                    f"limits[{name!r}]: velocity bounds apply to one-degree-of-freedom joints; "
                    f"'{name}' is {joint.kind} (nv = {joint.nv})"
                )
            table[name]["velocity"] = (
                None if value["velocity"] is None else _symmetric(value["velocity"], f"limits[{name!r}]['velocity']")
            )
            sources[(name, "velocity")] = "limits"
    bounds = []
    for i, a in enumerate(actuators):
        if a.name in control:
            bounds.append(Bound("control", a.name, i, *control[a.name], a.unit, sources[(a.name, "control")]))
    for name, entry in table.items():
        j = joints[name]
        angular = j.kind != "prismatic"
        if entry["velocity"] is not None:
            bounds.append(
                Bound(
                    "velocity",
                    name,
                    j.idx_v,
                    *entry["velocity"],
                    "rad/s" if angular else "m/s",
                    sources[(name, "velocity")],
                )
            )
        if entry["position"] is not None:
            bounds.append(
                Bound(
                    "position",
                    name,
                    j.idx_q,
                    *entry["position"],
                    "rad" if angular else "m",
                    sources[(name, "position")],
                )
            )
    return Limits(bounds, m, nv, nq)


def limits_from_spec(value, where: str = "limits"):
    """The ``limits`` argument of a system from plain data (a TOML file): ``"urdf"``, ``"none"``
    (no limits), or a table whose entries are ``[lower, upper]``, a number, ``"none"`` (that name's
    bounds removed) or, for a joint, a table with ``position`` and ``velocity`` (each of them a value
    or ``"none"``)."""

    def plain(entry, label):
        if isinstance(entry, str):
            if entry != "none":
                raise GeomechInputError(f'{label}: must be [lower, upper], a number or "none", got {entry!r}')
            return None
        if isinstance(entry, bool) or not isinstance(entry, (int, float, list)):
            raise GeomechInputError(f'{label}: must be [lower, upper], a number or "none", got {entry!r}')
        return entry

    if value == "urdf":
        return "urdf"
    if value == "none":
        return None
    if not isinstance(value, Mapping):
        raise GeomechInputError(f'{where}: must be "urdf", "none" or a table {{name = bounds}}, got {value!r}')
    out = {}
    for name, entry in value.items():
        label = f"{where}.{name}"
        if isinstance(entry, Mapping):
            unknown = set(entry) - {"position", "velocity"}
            if unknown:
                raise GeomechInputError(f"{label}: unknown field(s) {sorted(unknown)}; use position and velocity")
            out[name] = {key: plain(v, f"{label}.{key}") for key, v in entry.items()}
        else:
            out[name] = plain(entry, label)
    return out
