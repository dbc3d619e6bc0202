"""Configuration spaces of Pinocchio models: products of R, SO(2), SE(2), SO(3) and SE(3).

Pinocchio writes a configuration as ``q`` in ``R^nq`` and a velocity as ``v`` in ``R^nv``. For a
joint whose configuration space is a Lie group, ``nq != nv``:

=========================  ======================  ==============================  =====================
joint (Pinocchio)          group                   ``q`` of the joint              ``v`` of the joint
=========================  ======================  ==============================  =====================
PX PY PZ, PrismaticUnal.   R                       (x,)                            (xdot,)
RX RY RZ, RevoluteUnal.    R (an unwrapped angle)  (th,)                           (thdot,)
RUBX RUBY RUBZ, RUBUnal.   SO(2) (URDF continuous) (cos th, sin th)                (thdot,)
Planar                     SE(2)                   (x, y, cos th, sin th)          (vx, vy, w) body frame
Spherical                  SO(3)                   quaternion (x, y, z, w)         body angular velocity
FreeFlyer                  SE(3)                   (x, y, z, quaternion x,y,z,w)   (v, w) body frame
=========================  ======================  ==============================  =====================

The retraction is Pinocchio's ``q (+) w = integrate(q, w) = q exp(w)`` (the group exponential,
joint by joint, right-multiplied: ``w`` is a body-frame velocity); ``difference(q0, q1)`` is its
inverse ``log(q0^-1 q1)``; ``Jr(q, w)`` is the derivative of ``q (+) w`` in ``w`` written in velocity
coordinates at the end point (Pinocchio's ``dIntegrate(q, w, ARG1)``, ``Jr(q, 0) = I``), and
``T(q) = d(q (+) w)/dw`` at ``w = 0`` (``(nq, nv)``) embeds velocities in the coordinates ``q``.

Every map is written once, symbolically (casadi SX, differentiable to any order), and the numeric
versions are casadi Functions of the same expressions; the tests check them against Pinocchio's
``integrate``, ``difference`` and ``dIntegrate``. Functions such as ``sin(th)/th`` are evaluated by
their Taylor series near 0 (``|th| < SERIES_RADIUS``), so that values and derivatives of every
order are exact to round-off at ``w = 0`` as well. The unit complex numbers and quaternions of
``integrate`` are renormalised to first order as Pinocchio does (``q * (3 - |q|^2) / 2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .checks import as_vector
from .errors import GeomechInputError, UnsupportedJointError

#: |angle| below which sin(x)/x and its relatives are evaluated by their Taylor series
SERIES_RADIUS = 0.5
#: allowed deviation of a unit complex number or quaternion from norm 1 in a given q
UNIT_TOLERANCE = 1e-9
_TERMS = 8
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


# -- scalar functions of x^2 with their Taylor series -------------------------------------------
def _series(x2, coefficients):
    out = ca.SX(0)
    for c in reversed(coefficients):
        out = out * x2 + c
    return out


def _smooth(x2, coefficients, exact):
    """``f(x)`` given as a function of ``x2 = x^2``: the series below ``SERIES_RADIUS``, else
    ``exact(x2)`` (the other branch is masked, also in derivatives, by casadi's ``if_else``)."""
    return ca.if_else(x2 < SERIES_RADIUS**2, _series(x2, coefficients), exact(ca.fmax(x2, SERIES_RADIUS**2)))


def _sinc(x2):
    """``sin(x) / x``."""
    return _smooth(
        x2, [(-1) ** k / math.factorial(2 * k + 1) for k in range(_TERMS)], lambda t: ca.sin(ca.sqrt(t)) / ca.sqrt(t)
    )


def _cosc(x2):
    """``(1 - cos x) / x^2``."""
    return _smooth(
        x2, [(-1) ** k / math.factorial(2 * k + 2) for k in range(_TERMS)], lambda t: (1 - ca.cos(ca.sqrt(t))) / t
    )


def _sinc3(x2):
    """``(x - sin x) / x^3``."""
    return _smooth(
        x2,
        [(-1) ** k / math.factorial(2 * k + 3) for k in range(_TERMS)],
        lambda t: (ca.sqrt(t) - ca.sin(ca.sqrt(t))) / (t * ca.sqrt(t)),
    )


def _half_sinc(x2):
    """``sin(x / 2) / x``."""
    return _smooth(
        x2,
        [0.5 * (-1) ** k / (4**k * math.factorial(2 * k + 1)) for k in range(_TERMS)],
        lambda t: ca.sin(ca.sqrt(t) / 2) / ca.sqrt(t),
    )


def _half_cos(x2):
    """``cos(x / 2)``."""
    return _smooth(
        x2, [(-1) ** k / (4**k * math.factorial(2 * k)) for k in range(_TERMS)], lambda t: ca.cos(ca.sqrt(t) / 2)
    )


_BERNOULLI = [1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510, 43867 / 798, -174611 / 330]


def _se3_log_coefficient(x2):
    """``(1 - (x/2) cot(x/2)) / x^2`` (the ``[w]^2`` coefficient of the inverse of ``V(w)``)."""
    coefficients = [(-1) ** (n + 1) * _BERNOULLI[n - 1] / math.factorial(2 * n) for n in range(1, 11)]
    return _smooth(
        x2, coefficients, lambda t: (1 - ca.sqrt(t) / 2 * ca.cos(ca.sqrt(t) / 2) / ca.sin(ca.sqrt(t) / 2)) / t
    )


# -- small-matrix helpers ------------------------------------------------------------------------
def skew(v):
    """The 3x3 matrix ``[v]x`` with ``[v]x w = v x w`` (casadi or numpy input)."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _renormalise(u):
    """Pinocchio's first-order renormalisation of a unit complex number / quaternion."""
    return u * (3 - ca.dot(u, u)) / 2


def quaternion_matrix(u):
    """Rotation matrix of the quaternion ``u = (x, y, z, w)`` (assumed of unit norm)."""
    x, y, z, w = u[0], u[1], u[2], u[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def _quaternion_product(a, b):
    va, vb = a[:3], b[:3]
    return ca.vertcat(a[3] * vb + b[3] * va + ca.cross(va, vb), a[3] * b[3] - ca.dot(va, vb))


def _quaternion_conjugate(a):
    return ca.vertcat(-a[:3], a[3])


def _quaternion_exp(w):
    t2 = ca.dot(w, w)
    return ca.vertcat(_half_sinc(t2) * w, _half_cos(t2))


def _quaternion_log(u):
    """``w`` with ``exp(w) = +-u`` and ``|w| <= pi``: ``2 atan2(|v|, |u_w|) v / |v|`` with the sign of
    ``u_w``; the factor ``theta / |v|`` by its series where ``|v| << |u_w|``."""
    sign = ca.if_else(u[3] < 0, -1, 1)
    v, c = sign * u[:3], sign * u[3]
    s2 = ca.dot(v, v)
    ratio = s2 / ca.fmax(c * c, 1e-300)
    series = 2 / c * _series(ratio, [(-1) ** k / (2 * k + 1) for k in range(16)])
    exact = 2 * ca.atan2(ca.sqrt(ca.fmax(s2, 1e-300)), c) / ca.sqrt(ca.fmax(s2, 1e-300))
    return ca.if_else(s2 < 0.01 * c * c, series, exact) * v


def _rodrigues(axis, c, s):
    """The rotation by the angle with cosine ``c`` and sine ``s`` about the unit ``axis``:
    ``I + s [a]x + (1 - c) [a]x^2``; about a coordinate axis the plane rotation itself (its
    entries ``c``, ``s``, ``1``, ``0`` exactly, where ``1 - (1 - c)`` would leave round-off)."""
    a = np.asarray(axis, dtype=float)
    if np.count_nonzero(a) == 1 and abs(abs(a).max() - 1.0) == 0.0:
        i = int(np.flatnonzero(a)[0])
        j, k = (i + 1) % 3, (i + 2) % 3
        s = s * np.sign(a[i])
        R = ca.SX.eye(3)
        R[j, j], R[j, k], R[k, j], R[k, k] = c, -s, s, c
        return R
    K = ca.DM(np.asarray(skew(axis)))
    return ca.DM.eye(3) + s * K + (1 - c) * (K @ K)


def _complex_angle(c0, s0, c1, s1):
    return ca.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)


# -- joints ---------------------------------------------------------------------------------------
@dataclass
class JointSpace:
    """One factor of a configuration space: a joint of a Pinocchio model.

    ``kind`` is one of ``prismatic``, ``revolute`` (``R``), ``continuous`` (SO(2)), ``planar``
    (SE(2)), ``spherical`` (SO(3)), ``free_flyer`` (SE(3)); ``axis`` the unit axis of the
    one-dimensional kinds. ``idx_q``/``nq`` and ``idx_v``/``nv`` locate it in ``q`` and ``v``.
    """

    name: str
    kind: str
    idx_q: int
    nq: int
    idx_v: int
    nv: int
    axis: np.ndarray | None = None
    unit: tuple = field(default=())  # (start, stop) of unit-norm blocks within the joint's q

    # -- motion ---------------------------------------------------------------------------
    def placement(self, q):
        """Joint motion ``(R (3, 3), p (3,))`` (child w.r.t. the joint frame) at the joint's ``q``."""
        zero = ca.SX.zeros(3)
        if self.kind == "prismatic":
            return ca.SX.eye(3), ca.DM(self.axis) * q[0]
        if self.kind == "revolute":
            return _rodrigues(self.axis, ca.cos(q[0]), ca.sin(q[0])), zero
        if self.kind == "continuous":
            return _rodrigues(self.axis, q[0], q[1]), zero
        if self.kind == "planar":
            c, s = q[2], q[3]
            R = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
            return R, ca.vertcat(q[0], q[1], 0)
        if self.kind == "spherical":
            return quaternion_matrix(q), zero
        return quaternion_matrix(q[3:7]), q[:3]  # free_flyer

    def motion_subspace(self) -> np.ndarray:
        """``(6, nv)`` (linear; angular) velocity of the child frame per unit of ``v``, in the
        child frame."""
        S = np.zeros((6, self.nv))
        if self.kind == "prismatic":
            S[:3, 0] = self.axis
        elif self.kind in ("revolute", "continuous"):
            S[3:, 0] = self.axis
        elif self.kind == "planar":
            S[0, 0] = S[1, 1] = S[5, 2] = 1.0
        elif self.kind == "spherical":
            S[3:, :] = np.eye(3)
        else:
            S[:, :] = np.eye(6)
        return S

    # -- group operations ---------------------------------------------------------------
    def integrate(self, q, w):
        """``q (+) w`` (``(nq,)``) for the joint's ``q`` and ``w`` (``(nv,)``)."""
        if self.kind in ("prismatic", "revolute"):
            return q + w
        if self.kind == "continuous":
            c, s = ca.cos(w[0]), ca.sin(w[0])
            return _renormalise(ca.vertcat(c * q[0] - s * q[1], s * q[0] + c * q[1]))
        if self.kind == "planar":
            t2 = w[2] * w[2]
            a, b = _sinc(t2), w[2] * _cosc(t2)
            c, s = ca.cos(w[2]), ca.sin(w[2])
            tx, ty = a * w[0] - b * w[1], b * w[0] + a * w[1]
            return ca.vertcat(
                q[0] + q[2] * tx - q[3] * ty,
                q[1] + q[3] * tx + q[2] * ty,
                _renormalise(ca.vertcat(c * q[2] - s * q[3], s * q[2] + c * q[3])),
            )
        if self.kind == "spherical":
            return _renormalise(_quaternion_product(q, _quaternion_exp(w)))
        v, omega = w[:3], w[3:]
        t2 = ca.dot(omega, omega)
        W = skew(omega)
        V = ca.SX.eye(3) + _cosc(t2) * W + _sinc3(t2) * (W @ W)
        R = quaternion_matrix(q[3:7])
        return ca.vertcat(q[:3] + R @ (V @ v), _renormalise(_quaternion_product(q[3:7], _quaternion_exp(omega))))

    def difference(self, q0, q1):
        """``log(q0^-1 q1)`` (``(nv,)``), the ``w`` with ``q0 (+) w = q1``."""
        if self.kind in ("prismatic", "revolute"):
            return q1 - q0
        if self.kind == "continuous":
            return _complex_angle(q0[0], q0[1], q1[0], q1[1])
        if self.kind == "planar":
            th = _complex_angle(q0[2], q0[3], q1[2], q1[3])
            dx, dy = q1[0] - q0[0], q1[1] - q0[1]
            lx, ly = q0[2] * dx + q0[3] * dy, -q0[3] * dx + q0[2] * dy  # R0^T (p1 - p0)
            t2 = th * th
            a, b = _sinc(t2), th * _cosc(t2)
            det = 2 * _cosc(t2)  # a^2 + b^2
            return ca.vertcat((a * lx + b * ly) / det, (-b * lx + a * ly) / det, th)
        if self.kind == "spherical":
            return _quaternion_log(_quaternion_product(_quaternion_conjugate(q0), q1))
        omega = _quaternion_log(_quaternion_product(_quaternion_conjugate(q0[3:7]), q1[3:7]))
        t2 = ca.dot(omega, omega)
        W = skew(omega)
        V_inv = ca.SX.eye(3) - 0.5 * W + _se3_log_coefficient(t2) * (W @ W)
        local = quaternion_matrix(q0[3:7]).T @ (q1[:3] - q0[:3])
        return ca.vertcat(V_inv @ local, omega)

    def jr(self, w):
        """``Jr(w)`` ``(nv, nv)`` in closed form (it does not depend on ``q``: the retraction is
        right multiplication by ``exp(w)``), or None where :class:`ConfigurationSpace` derives it
        by AD (the free-flyer). SE(2), ``w = (v1, v2, th)``::

            [[a, b, v1 th s3 - v2 c2], [-b, a, v1 c2 + v2 th s3], [0, 0, 1]]

        with ``a = sin th / th``, ``b = (1 - cos th) / th``, ``c2 = (1 - cos th) / th^2``,
        ``s3 = (th - sin th) / th^3``; SO(3): ``I - c2 [w]x + s3 [w]x^2`` (``th = |w|``)."""
        if self.nv == 1:
            return ca.SX.eye(1)
        if self.kind == "planar":
            t2 = w[2] * w[2]
            a, c2, s3 = _sinc(t2), _cosc(t2), _sinc3(t2)
            b = w[2] * c2
            return ca.vertcat(
                ca.horzcat(a, b, w[0] * w[2] * s3 - w[1] * c2),
                ca.horzcat(-b, a, w[0] * c2 + w[1] * w[2] * s3),
                ca.horzcat(0, 0, 1),
            )
        if self.kind == "spherical":
            t2 = ca.dot(w, w)
            W = skew(w)
            return ca.SX.eye(3) - _cosc(t2) * W + _sinc3(t2) * (W @ W)
        return None

    def jr_inverse(self, w):
        """``Jr(w)^-1`` in closed form, or None (see :meth:`jr`). SE(2): ``[[A^-1, -A^-1 c],
        [0, 1]]`` with ``A = [[a, b], [-b, a]]``, ``A^-1 = [[a, -b], [b, a]] / (a^2 + b^2)``,
        ``a^2 + b^2 = 2 c2``; SO(3): ``I + [w]x / 2 + d [w]x^2``, ``d = (1 - (th/2) cot(th/2)) / th^2``."""
        if self.nv == 1:
            return ca.SX.eye(1)
        if self.kind == "planar":
            J = self.jr(w)
            a, b, c = J[0, 0], J[0, 1], J[:2, 2]
            A_inv = ca.vertcat(ca.horzcat(a, -b), ca.horzcat(b, a)) / (2 * _cosc(w[2] * w[2]))
            return ca.vertcat(ca.horzcat(A_inv, -A_inv @ c), ca.horzcat(0, 0, 1))
        if self.kind == "spherical":
            W = skew(w)
            return ca.SX.eye(3) + 0.5 * W + _se3_log_coefficient(ca.dot(w, w)) * (W @ W)
        return None

    # -- numbers --------------------------------------------------------------------------
    def neutral(self) -> np.ndarray:
        return {
            "prismatic": [0.0],
            "revolute": [0.0],
            "continuous": [1.0, 0.0],
            "planar": [0.0, 0.0, 1.0, 0.0],
            "spherical": [0.0, 0.0, 0.0, 1.0],
            "free_flyer": [0.0] * 6 + [1.0],
        }[self.kind]

    def from_coordinates(self, c) -> list:
        """The joint's ``q`` from ``nv`` coordinates: the value (R), the angle (SO(2)),
        ``(x, y, th)`` (SE(2)), a rotation vector (SO(3)), position and rotation vector (SE(3))."""
        c = [float(x) for x in c]
        if self.kind in ("prismatic", "revolute"):
            return c
        if self.kind == "continuous":
            return [math.cos(c[0]), math.sin(c[0])]
        if self.kind == "planar":
            return [c[0], c[1], math.cos(c[2]), math.sin(c[2])]
        rotation = _rotation_vector_quaternion(c[-3:])
        return rotation if self.kind == "spherical" else c[:3] + rotation

    def random(self, rng, scale: float = 1.0) -> list:
        """A random ``q``: angles uniform in ``[-pi, pi]``, lengths in ``[-scale, scale]``,
        rotations uniform on SO(3)."""
        if self.kind == "prismatic":
            return [rng.uniform(-scale, scale)]
        if self.kind == "revolute":
            return [rng.uniform(-np.pi, np.pi)]
        if self.kind == "continuous":
            return self.from_coordinates([rng.uniform(-np.pi, np.pi)])
        if self.kind == "planar":
            return self.from_coordinates(
                [rng.uniform(-scale, scale), rng.uniform(-scale, scale), rng.uniform(-np.pi, np.pi)]
            )
        u = rng.standard_normal(4)
        u = list(u / np.linalg.norm(u))
        return u if self.kind == "spherical" else list(rng.uniform(-scale, scale, 3)) + u


def _rotation_vector_quaternion(r):
    theta = math.sqrt(sum(x * x for x in r))
    if theta < 1e-12:
        return [0.5 * x for x in r] + [1.0]
    s = math.sin(theta / 2) / theta
    return [s * x for x in r] + [math.cos(theta / 2)]


_KINDS = {
    "JointModelPX": ("prismatic", "X"),
    "JointModelPY": ("prismatic", "Y"),
    "JointModelPZ": ("prismatic", "Z"),
    "JointModelRX": ("revolute", "X"),
    "JointModelRY": ("revolute", "Y"),
    "JointModelRZ": ("revolute", "Z"),
    "JointModelRUBX": ("continuous", "X"),
    "JointModelRUBY": ("continuous", "Y"),
    "JointModelRUBZ": ("continuous", "Z"),
    "JointModelPrismaticUnaligned": ("prismatic", None),
    "JointModelRevoluteUnaligned": ("revolute", None),
    "JointModelRevoluteUnboundedUnaligned": ("continuous", None),
    "JointModelPlanar": ("planar", None),
    "JointModelSpherical": ("spherical", None),
    "JointModelFreeFlyer": ("free_flyer", None),
}
_UNIT = {"continuous": ((0, 2),), "planar": ((2, 4),), "spherical": ((0, 4),), "free_flyer": ((3, 7),)}


def _joint_axis(joint) -> np.ndarray:
    """The axis of an unaligned one-dimensional joint: its motion subspace at the neutral q
    (the Python bindings of RevoluteUnboundedUnaligned do not expose ``axis``)."""
    data = joint.createData()
    joint.calc(data, np.array([1.0, 0.0]) if joint.nq == 2 else np.zeros(1))
    S = np.asarray(data.S, dtype=float).reshape(6)
    return S[3:] if np.linalg.norm(S[3:]) > 0 else S[:3]


def joint_space(joint, name: str) -> JointSpace:
    """The :class:`JointSpace` of a Pinocchio joint model, or :class:`UnsupportedJointError`."""
    kind = joint.shortname()
    if kind not in _KINDS:
        supported = ", ".join(sorted(k.replace("JointModel", "") for k in _KINDS))
        raise UnsupportedJointError(
            f"joint '{name}' has type {kind} (nq = {joint.nq}, nv = {joint.nv}), which geomech does not "
            f"support; supported joint types: {supported}"
        )
    family, letter = _KINDS[kind]
    axis = None
    if family in ("prismatic", "revolute", "continuous"):
        axis = np.array(_AXES[letter]) if letter else _joint_axis(joint)
        if not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-12:
            raise GeomechInputError(
                f"joint '{name}' ({kind}) has the axis {np.asarray(axis).tolist()}, which gives "
                "no direction of motion: give it a non-zero axis (URDF <axis xyz=...>)"
            )
        if family != "prismatic":  # Pinocchio's rotations assume a unit axis; its translations do not
            axis = axis / np.linalg.norm(axis)
    return JointSpace(name, family, joint.idx_q, joint.nq, joint.idx_v, joint.nv, axis, _UNIT.get(family, ()))


class ConfigurationSpace:
    """The configuration space ``Q`` of a Pinocchio model: the product of its joints' spaces.

    Symbolic maps (casadi SX, any order of derivative): :meth:`integrate_expr` ``(nq,), (nv,) ->
    (nq,)``, :meth:`difference_expr` ``(nq,), (nq,) -> (nv,)``, :meth:`jr_expr` ``(nv, nv)``,
    :meth:`tangent_expr` ``(nq, nv)``. Numeric maps of the same expressions: :meth:`integrate`,
    :meth:`difference`, :meth:`jr`, with first derivatives :meth:`difference_derivatives` and
    :meth:`integrate_derivative`; and :meth:`neutral`, :meth:`random`,
    :meth:`from_coordinates`, :meth:`check`. ``vector_space`` is True when every joint has one
    coordinate (``q (+) w = q + w``, ``Jr = I``); ``abelian`` when every joint is one-dimensional
    (prismatic, revolute or continuous: a product of ``R`` and ``SO(2)``), so that the charts
    ``c (+) w`` at any two centres differ by a translation of ``w``.
    """

    def __init__(self, model):
        self.joints = [joint_space(model.joints[i], model.names[i]) for i in range(1, model.njoints)]
        self.nq, self.nv = model.nq, model.nv
        self.vector_space = all(j.kind in ("prismatic", "revolute") for j in self.joints)
        self.abelian = all(j.kind in ("prismatic", "revolute", "continuous") for j in self.joints)
        q, w, q1 = ca.SX.sym("q", self.nq), ca.SX.sym("w", self.nv), ca.SX.sym("q1", self.nq)
        self._integrate_fn = ca.Function("integrate", [q, w], [self._integrate_sx(q, w)])
        self._difference_fn = ca.Function("difference", [q, q1], [self._difference_sx(q, q1)])
        self._jr_fn = ca.Function("Jr", [q, w], [self._jr_blocks(q, w, False)])

    # -- symbolic -----------------------------------------------------------------------
    def _blocks(self, q, w=None):
        for j in self.joints:
            qj = q[j.idx_q : j.idx_q + j.nq]
            yield (j, qj) if w is None else (j, qj, w[j.idx_v : j.idx_v + j.nv])

    def _integrate_sx(self, q, w):
        if not self.joints:
            return q
        return ca.vertcat(*[j.integrate(qj, wj) for j, qj, wj in self._blocks(q, w)])

    def _difference_sx(self, q0, q1):
        if not self.joints:
            return ca.SX.zeros(0)
        return ca.vertcat(
            *[j.difference(q0[j.idx_q : j.idx_q + j.nq], q1[j.idx_q : j.idx_q + j.nq]) for j in self.joints]
        )

    def integrate_expr(self, q, w):
        """``q (+) w``, ``(nq,)``, for SX or MX expressions (a call of one casadi Function, which
        SX inlines)."""
        return self._integrate_fn(q, w)

    def difference_expr(self, q0, q1):
        """``log(q0^-1 q1)``, ``(nv,)``, for SX or MX expressions."""
        return self._difference_fn(q0, q1)

    def _joint_tangent(self, j, qj):
        w = ca.SX.sym("w", j.nv)
        return ca.substitute(ca.jacobian(j.integrate(qj, w), w), w, ca.DM.zeros(j.nv))

    def tangent_expr(self, q):
        """``T(q) = d(q (+) w)/dw`` at ``w = 0``, ``(nq, nv)``: block diagonal per joint."""
        return (
            ca.diagcat(*[self._joint_tangent(j, qj) for j, qj in self._blocks(q)]) if self.joints else ca.SX.zeros(0, 0)
        )

    def _jr_blocks(self, q, w, inverse):
        """The blocks of ``Jr`` (or of its inverse) for purely symbolic ``q``, ``w``: closed forms
        (:meth:`JointSpace.jr`), else ``T^+(e (+) w) d(e (+) w)/dw`` at the neutral ``e`` by AD
        (``Jr`` does not depend on ``q``)."""
        blocks = []
        for j, _, wj in self._blocks(q, w):
            block = j.jr_inverse(wj) if inverse else j.jr(wj)
            if block is None:
                end = j.integrate(ca.DM(j.neutral()), wj)
                T = self._joint_tangent(j, end)
                block = ca.solve(T.T @ T, T.T @ ca.jacobian(end, wj))
                block = ca.solve(block, ca.SX.eye(j.nv)) if inverse else block
            blocks.append(block)
        return ca.diagcat(*blocks) if blocks else ca.SX.zeros(0, 0)

    def jr_expr(self, q, w):
        """``Jr(q, w)``, ``(nv, nv)``: the derivative of ``q (+) w`` in ``w`` in velocity
        coordinates at ``q (+) w`` (Pinocchio's ``dIntegrate(q, w, ARG1)``); ``T^+(q (+) w)
        d(q (+) w)/dw`` with ``T^+ = (T^T T)^-1 T^T``, joint by joint (``1`` for one-coordinate
        joints, whose group is ``R`` or SO(2)). ``q``, ``w``: any SX expressions."""
        return self._jr_fn(q, w)

    def jr_inverse_expr(self, q, w):
        """``Jr(q, w)^-1``, ``(nv, nv)``, block by block."""
        if getattr(self, "_jr_inv_fn", None) is None:
            qs, ws = ca.SX.sym("q", self.nq), ca.SX.sym("w", self.nv)
            self._jr_inv_fn = ca.Function("Jr_inv", [qs, ws], [self._jr_blocks(qs, ws, True)])
        return self._jr_inv_fn(q, w)

    # -- numbers -----------------------------------------------------------------------
    def integrate(self, q, v) -> np.ndarray:
        """``q (+) v`` ``(nq,)``."""
        return np.array(self._integrate_fn(q, v)).ravel()

    def difference(self, q0, q1) -> np.ndarray:
        """``log(q0^-1 q1)`` ``(nv,)``."""
        return np.array(self._difference_fn(q0, q1)).ravel()

    def jr(self, q, v) -> np.ndarray:
        """``Jr(q, v)`` ``(nv, nv)``."""
        return np.array(self._jr_fn(q, v))

    def difference_derivatives(self, q0, q1):
        """``difference(q0, q1)`` ``(nv,)`` and its derivatives in ``q0`` and ``q1`` ``(nv, nq)``
        each, exact (automatic differentiation of :meth:`difference_expr`; on a vector space
        ``q1 - q0``, ``-I``, ``I`` in numpy, which saves a casadi call)."""
        if self.vector_space:
            eye = np.eye(self.nv)
            return np.asarray(q1, float) - np.asarray(q0, float), -eye, eye
        if getattr(self, "_difference_derivatives_fn", None) is None:
            a, b = ca.SX.sym("q0", self.nq), ca.SX.sym("q1", self.nq)
            d = self._difference_sx(a, b)
            self._difference_derivatives_fn = ca.Function(
                "difference_derivatives", [a, b], [d, ca.densify(ca.jacobian(d, a)), ca.densify(ca.jacobian(d, b))]
            )
        d, d0, d1 = self._difference_derivatives_fn(q0, q1)
        return np.array(d).ravel(), np.array(d0), np.array(d1)

    def integrate_derivative(self, q, v):
        """``q (+) v`` ``(nq,)`` and its derivative in ``v`` ``(nq, nv)`` in the coordinates ``q``
        (automatic differentiation of :meth:`integrate_expr`; on a vector space ``q + v``, ``I``)."""
        if self.vector_space:
            return np.asarray(q, float) + np.asarray(v, float), np.eye(self.nq)
        if getattr(self, "_integrate_derivative_fn", None) is None:
            a, w = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
            moved = self._integrate_sx(a, w)
            self._integrate_derivative_fn = ca.Function(
                "integrate_derivative", [a, w], [moved, ca.densify(ca.jacobian(moved, w))]
            )
        moved, d = self._integrate_derivative_fn(q, v)
        return np.array(moved).ravel(), np.array(d)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (Pinocchio's ``neutral``), ``(nq,)``."""
        return np.array([x for j in self.joints for x in j.neutral()], dtype=float)

    def random(self, rng, scale: float = 1.0) -> np.ndarray:
        """A random configuration ``(nq,)`` (see :meth:`JointSpace.random`)."""
        return np.array([x for j in self.joints for x in j.random(rng, scale)], dtype=float)

    def from_coordinates(self, values, name: str = "q") -> np.ndarray:
        """``q`` ``(nq,)`` from ``nv`` coordinates (see :meth:`JointSpace.from_coordinates`)."""
        c = as_vector(values, None, name)
        if c.shape != (self.nv,):
            raise GeomechInputError(f"{name} must have nv = {self.nv} coordinates, got {c.size}")
        return np.array([x for j in self.joints for x in j.from_coordinates(c[j.idx_v : j.idx_v + j.nv])])

    def check(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a finite ``(nq,)`` array whose unit complex numbers and quaternions have norm
        1 within ``UNIT_TOLERANCE``, else a :class:`GeomechInputError` naming the joint."""
        arr = as_vector(q, None, name)
        if arr.shape != (self.nq,):
            hint = ""
            if arr.size == self.nv and self.nv != self.nq:
                hint = (
                    f"; it has nv = {self.nv} entries, the size of a velocity (or of coordinates with "
                    "angles: convert them with system.configuration(values))"
                )
            raise GeomechInputError(
                f"{name} must be a configuration with nq = {self.nq} entries ({self.describe()}), got {arr.size}{hint}"
            )
        if not np.all(np.isfinite(arr)):
            raise GeomechInputError(f"{name} has non-finite entries: {arr.tolist()}")
        for j in self.joints:
            for a, b in j.unit:
                part = arr[j.idx_q + a : j.idx_q + b]
                if abs(np.linalg.norm(part) - 1.0) > UNIT_TOLERANCE:
                    what = "quaternion" if b - a == 4 else "unit complex number (cos, sin)"
                    raise GeomechInputError(
                        f"{name}: the {what} of joint '{j.name}' ({name}[{j.idx_q + a}:{j.idx_q + b}] = "
                        f"{part.tolist()}) has norm {np.linalg.norm(part):.12g}, not 1 (within "
                        f"{UNIT_TOLERANCE:g}); normalise it, or give angles through system.configuration"
                    )
        return arr

    def describe(self) -> str:
        """One line: each joint with its kind and sizes."""
        return ", ".join(f"{j.name}: {j.kind} nq={j.nq} nv={j.nv}" for j in self.joints)
