"""A reference motion to track: times, states ``(q, y)`` and the inputs held over each interval,
from whatever geomech produced it, and its samples on a controller's grid.

Sources (:func:`as_reference`): a :class:`~geomech.simulate.SimulatedTrajectory` (the inputs it
held), a :class:`~geomech.trajectory.Trajectory` of Hamilton's equations or the result of
:func:`geomech.shoot` (the optimal control ``u*(z_k)`` at the nodes, held over each interval at
the mean of its two ends), any result with a ``trajectory`` (the direct method's), or a motion
primitive as the primitives' solver returns it (a mapping with ``t``, ``z`` and ``u``).

On a grid of step ``h`` (:meth:`Reference.on_grid`) the configuration is interpolated on the
group, ``q(t) = q_j (+) s difference(q_j, q_j+1)`` (``s`` the fraction of the interval), ``y``
linearly, and the input over ``[t_i, t_i + h]`` is the mean of the held inputs there (exact for
piecewise-constant inputs). Past the reference's end the samples hold its final state, with the
input ``u_hold`` that keeps ``y`` constant there, ``B(q_T) u_hold = -F(q_T, y_T)`` in the least
squares sense (zero for a base at rest on flat ground): a maneuver that ends at rest settles on
its goal.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from ..errors import GeomechInputError
from ..system import NonholonomicSystem
from ..trajectory import Trajectory

__all__ = ["Reference", "as_reference"]


class Reference:
    """Times ``t`` ``(M+1,)`` (increasing, from ``t[0]``), states ``X`` ``(M+1, nq + k)`` =
    ``(q, y)`` and inputs ``U`` ``(M, m)`` held over each interval, of ``system``; ``source``
    says where it came from."""

    def __init__(self, system, t, X, U, source: str):
        self.system = system
        self.t = np.asarray(t, float)
        self.X = np.asarray(X, float)
        self.U = np.asarray(U, float)
        self.source = source
        nq, k, m = system.nq, system.k, system.m
        if self.t.ndim != 1 or self.t.size < 2 or not np.all(np.diff(self.t) > 0):
            raise GeomechInputError(
                f"the reference ({source}) needs at least two samples at increasing times, "
                f"got t of shape {self.t.shape}"
            )
        if self.X.shape != (self.t.size, nq + k) or self.U.shape != (self.t.size - 1, m):
            raise GeomechInputError(
                f"the reference ({source}) has states {self.X.shape} and inputs {self.U.shape}; system "
                f"'{system.name}' needs ({self.t.size}, nq + k = {nq + k}) and ({self.t.size - 1}, m = {m})"
            )
        if not (np.all(np.isfinite(self.X)) and np.all(np.isfinite(self.U))):
            raise GeomechInputError(f"the reference ({source}) has non-finite states or inputs")
        self._hold = None

    @property
    def q(self) -> np.ndarray:
        """``(M+1, nq)`` the configurations (a replay's ``ghost``: ``gm.viz.replay_html(..., ghost=ref)``)."""
        return self.X[:, : self.system.nq]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def u_hold(self) -> np.ndarray:
        """``(m,)`` the input that keeps the final ``y`` (least squares of ``B u = -F``)."""
        if self._hold is None:
            s = self.system
            q, y = self.X[-1, : s.nq], self.X[-1, s.nq :]
            drift = s.hamel(q, y)
            self._hold = np.linalg.lstsq(s.input_matrix(q), -drift, rcond=None)[0]
        return self._hold

    def states(self, times) -> np.ndarray:
        """``(K, nq + k)`` the states at ``times`` ``(K,)`` (the final state past the end)."""
        s = self.system
        times = np.asarray(times, float)
        j = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 2)
        frac = np.clip((times - self.t[j]) / (self.t[j + 1] - self.t[j]), 0.0, 1.0)
        a, b = self.X[j], self.X[j + 1]
        y = a[:, s.nq :] + frac[:, None] * (b[:, s.nq :] - a[:, s.nq :])
        q = np.array(_group_interpolation(s)(a[:, : s.nq].T, b[:, : s.nq].T, frac[None, :])).T
        out = np.hstack([q, y])
        out[frac <= 0.0] = a[frac <= 0.0]  # the nodes themselves, not their round-off image
        out[frac >= 1.0] = b[frac >= 1.0]
        return out

    def inputs(self, starts, h) -> np.ndarray:
        """``(K, m)`` the mean input over ``[t_i, t_i + h]`` for the ``starts`` ``t_i`` ``(K,)``
        (``u_hold`` past the end)."""
        dt = np.diff(self.t)
        area = np.vstack([np.zeros(self.U.shape[1]), np.cumsum(self.U * dt[:, None], axis=0)])

        def integral(tau):
            tau = np.asarray(tau, float)
            j = np.clip(np.searchsorted(self.t, tau, side="right") - 1, 0, self.t.size - 2)
            inside = np.clip(tau, self.t[0], self.t[-1])
            value = area[j] + (inside - self.t[j])[:, None] * self.U[j]
            return (
                value
                + np.clip(tau - self.t[-1], 0.0, None)[:, None] * self.u_hold
                - np.clip(self.t[0] - tau, 0.0, None)[:, None] * self.U[0]
            )

        starts = np.asarray(starts, float)
        return (integral(starts + h) - integral(starts)) / h

    def on_grid(self, h, steps):
        """``(X (steps+1, nq+k), U (steps, m))`` at ``t[0] + i h``, ``i = 0, ..., steps``."""
        grid = self.t[0] + h * np.arange(steps + 1)
        return self.states(grid), self.inputs(grid[:-1], h)


def _group_interpolation(system):
    cache = system.__dict__.setdefault("_tracking_cache", {})
    if "interpolation" not in cache:
        space = system.space
        a, b, s = ca.SX.sym("a", system.nq), ca.SX.sym("b", system.nq), ca.SX.sym("s")
        if space.vector_space:
            q = a + s * (b - a)
        else:
            q = space.integrate_expr(a, s * space.difference_expr(a, b))
        cache["interpolation"] = ca.Function("interpolate", [a, b, s], [q])
    return cache["interpolation"]


def _held_from_nodes(u):
    """Inputs held over each interval from values at the nodes ``(M+1, m)``: the mean of the ends."""
    u = np.asarray(u, float)
    return 0.5 * (u[:-1] + u[1:])


def as_reference(reference, system=None) -> Reference:
    """A :class:`Reference` from ``reference`` (see the module docstring); ``system`` is the
    controller's: a reference computed for another system object is refused, and a mapping (a
    motion primitive's solve) is read with it."""
    if isinstance(reference, Reference):
        ref = reference
    elif isinstance(reference, Mapping):
        if system is None:
            raise GeomechInputError("a reference given as a mapping (t, z, u) needs the system it belongs to")
        missing = [key for key in ("t", "z", "u") if key not in reference]
        if missing:
            raise GeomechInputError(
                f"a reference given as a mapping needs the keys t, z and u (a motion "
                f"primitive's solve); {missing} are missing"
            )
        z = np.asarray(reference["z"], float)
        u = np.asarray(reference["u"], float)
        if z.ndim != 2 or z.shape[1] < system.nq + system.k:
            raise GeomechInputError(
                f"the reference's z must be (M+1, nz) with nz >= nq + k = {system.nq + system.k}, got shape {z.shape}"
            )
        held = u if len(u) == len(z) - 1 else _held_from_nodes(u)
        ref = Reference(system, reference["t"], z[:, : system.nq + system.k], held, "a motion primitive's solve")
    elif isinstance(reference, Trajectory):
        owner = reference.ocp.system
        nxq = owner.nq + owner.k
        if reference.z.shape[1] == nxq and getattr(reference, "u", None) is not None:
            ref = Reference(owner, reference.t, reference.z, reference.u, "a simulation")
        else:
            ref = Reference(
                owner,
                reference.t,
                reference.z[:, :nxq],
                _held_from_nodes(reference.controls()),
                f"a {reference.method} trajectory",
            )
    elif getattr(reference, "trajectory", None) is not None:
        ref = as_reference(reference.trajectory, system)
        name = type(reference).__name__
        ref.source = f"{name} ({ref.source})"
    else:
        raise GeomechInputError(
            f"reference must be a solution (gm.solve, gm.shoot), a Trajectory (gm.integrate, gm.simulate), a motion "
            f"primitive's solve (a mapping with t, z, u) or a Reference, got {type(reference).__name__}"
        )
    if system is not None:
        if not isinstance(system, NonholonomicSystem):
            raise GeomechInputError(f"system must be a NonholonomicSystem, got {type(system).__name__}")
        if ref.system is not system:
            raise GeomechInputError(
                f"the reference ({ref.source}) was computed for the system '{ref.system.name}' ({ref.system!r}), "
                f"not for the controller's '{system.name}' ({system!r}): track a reference of the controller's own "
                "system object (the plant may differ, the controller's model may not)"
            )
    return ref
