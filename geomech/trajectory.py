"""A discrete trajectory of Hamilton's equations on ``T*D`` and its diagnostics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from .control import OptimalControlProblem


@dataclass
class Trajectory:
    """Times ``t`` ``(M+1,)``, states ``z`` ``(M+1, nz)`` with ``z = (q, y, mu, p_y)`` (sizes
    ``nq, k, nv, k``), Newton iterations per step ``newton_iterations`` ``(M,)``, the problem and
    the method name.
    ``seconds`` is the wall time of the integration call, including (on the compiled path) the
    build or load of its compiled library: compilation happens once per model and method.
    ``suspect_steps`` ``(S,)`` (ints): the steps whose Newton iteration did not contract from
    the predictor, so that their root may not be the step's continuation from ``h = 0``
    (:func:`geomech.integrate`); empty when every step was fine, None when the run did not
    check (the compiled path does not yet).
    """

    ocp: "OptimalControlProblem"
    t: np.ndarray
    z: np.ndarray
    method: str
    newton_iterations: np.ndarray
    seconds: float = 0.0
    suspect_steps: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def q(self) -> np.ndarray:
        """``(M+1, nq)`` configurations (Pinocchio's ``q``)."""
        return self.ocp.split(self.z)[0]

    @property
    def y(self) -> np.ndarray:
        """``(M+1, k)`` velocities in adapted coordinates."""
        return self.ocp.split(self.z)[1]

    @property
    def p_q(self) -> np.ndarray:
        """``(M+1, nv)`` costates ``mu`` of the velocity coordinates."""
        return self.ocp.split(self.z)[2]

    @property
    def p_y(self) -> np.ndarray:
        return self.ocp.split(self.z)[3]

    @property
    def steps(self) -> int:
        return self.t.size - 1

    def _map(self, fn, X) -> np.ndarray:
        if X.shape[0] == 0:
            return np.zeros((0, fn.size1_out(0)))
        return np.array(fn.map(X.shape[0])(X.T)).T

    @property
    def increments(self) -> np.ndarray:
        """``(M, nv)`` each step's chart increment ``w_k``, ``q_k+1 = q_k (+) w_k``: the step's own
        turn of each joint, not the short way. It is ``difference(q_k, q_k+1)`` with each planar
        rotation (SO(2): a continuous joint such as a wheel, or a planar base's heading) taken on
        the branch of ``log`` nearest to the step's trapezoidal increment ``h_k (v_k + v_k+1) / 2``
        (``v = rho(q) y``, Pinocchio's velocity): the wrapped difference and the step's increment
        differ by whole turns (a planar base's translation scales with its angle on another
        branch, ``v (th + 2 pi m) / th``), and a step that resolves the motion at all turns a joint
        by less than pi away from that estimate. A wheel turning 4 rad in a step has increment 4,
        where ``difference`` gives 4 - 2 pi. (Spherical and free-flyer rotations are their
        ``difference``.)"""
        if "increments" not in self._cache:
            system = self.ocp.system
            space = system.space
            q0, q1 = ca.SX.sym("q0", system.nq), ca.SX.sym("q1", system.nq)
            fn = ca.Function("difference", [ca.vertcat(q0, q1)], [space.difference_expr(q0, q1)])
            W = self._map(fn, np.hstack([self.q[:-1], self.q[1:]]))
            angles = [
                (j.idx_v, j.kind) if j.kind == "continuous" else (j.idx_v + 2, j.kind)
                for j in space.joints
                if j.kind in ("continuous", "planar")
            ]
            rho = system.distribution.rho
            if angles and self.steps and rho.shape == (system.nv, system.k):
                v = ca.Function("v", [ca.vertcat(system.robot.q, system.y)], [rho @ system.y])
                V = self._map(v, self.z[:, : system.nq + system.k])
                estimate = np.diff(self.t)[:, None] * (V[:-1] + V[1:]) / 2
                for i, kind in angles:
                    th = W[:, i]
                    turns = np.round((estimate[:, i] - th) / (2 * np.pi))
                    if kind == "planar":  # the translation on the branch th + 2 pi m (none for th ~ 0)
                        turns[np.abs(th) < 1e-9] = 0
                        scale = np.where(turns != 0, (th + 2 * np.pi * turns) / np.where(turns != 0, th, 1), 1.0)
                        W[:, i - 2 : i] *= scale[:, None]
                    W[:, i] = th + 2 * np.pi * turns
            self._cache["increments"] = W
        return self._cache["increments"]

    def phi_d(self, squeeze: bool = True) -> np.ndarray:
        """Discrete constraint ``phi_d(q_k, q_k+1) = A~(w/2) w`` with ``w`` the step's increment
        (:attr:`increments`: ``difference(q_k, q_k+1)`` but a wheel's whole turns kept) and
        ``A~(w) = A(q_k (+) w) Jr(q_k, w)`` the constraint in the chart at ``q_k``:
        ``(M, c)``, or ``(M,)`` when ``c = 1`` and ``squeeze``. On ``R^n`` it is
        ``A(q_mid) (q_k+1 - q_k)``; for the sleigh the paper's
        ``(x_k+1 - x_k) sin(th_mid) - (y_k+1 - y_k) cos(th_mid)``. On a configuration manifold
        ``N = {g = 0}`` the velocity rows only (``(M, c - h)``) at the step's midpoint in the charts
        of ``N`` (:func:`geomech.manifold.discrete_constraint_fn`); :meth:`holonomic_residual` is
        ``g(q_k)``."""
        if "phi_d" not in self._cache:
            system = self.ocp.system
            space = system.space
            q0, w = ca.SX.sym("q0", system.nq), ca.SX.sym("w", system.nv)
            A = ca.Function("A", [system.robot.q], [system.distribution.A])
            if system.h:
                from .manifold import discrete_constraint_fn

                fn = discrete_constraint_fn(system)
                self._cache["phi_d"] = self._map(fn, np.hstack([self.q[:-1], self.q[1:]]))
            elif space.vector_space:  # no angle wraps: the paper's formula, in q_k+1 itself
                q1 = ca.SX.sym("q1", system.nq)
                fn = ca.Function("phi_d", [ca.vertcat(q0, q1)], [A((q0 + q1) / 2) @ (q1 - q0)])
                self._cache["phi_d"] = self._map(fn, np.hstack([self.q[:-1], self.q[1:]]))
            else:
                value = A(space.integrate_expr(q0, w / 2)) @ (space.jr_expr(q0, w / 2) @ w)
                fn = ca.Function("phi_d", [ca.vertcat(q0, w)], [value])
                self._cache["phi_d"] = self._map(fn, np.hstack([self.q[:-1], self.increments]))
        out = self._cache["phi_d"]
        return out[:, 0] if squeeze and out.shape[1] == 1 else out

    def holonomic_residual(self) -> np.ndarray:
        """``(M+1, h)`` the holonomic rows ``g(q_k)`` (``h = 0`` columns without them)."""
        system = self.ocp.system
        if not system.h:
            return np.zeros((self.t.size, 0))
        manifold = system.manifold
        assert manifold is not None  # h > 0
        return self._map(ca.Function("g", [system.robot.q], [manifold.g]), self.q)

    def energy(self) -> np.ndarray:
        """``(M+1,)`` Hamiltonian ``H(z_k)``."""
        if "energy" not in self._cache:
            self._cache["energy"] = self._map(self.ocp.hamiltonian_fn, self.z)[:, 0]
        return self._cache["energy"]

    def energy_error(self) -> np.ndarray:
        """``(M+1,)`` ``H(z_k) - H(z_0)``."""
        H = self.energy()
        return H - H[0]

    def constraint_residual(self) -> np.ndarray:
        """``(M+1, c)`` continuous constraint of the velocity, ``A(q_k) rho(q_k) y_k``."""
        system = self.ocp.system
        d = system.distribution
        fn = ca.Function("Arho_y", [ca.vertcat(system.robot.q, system.y)], [d.A @ d.rho @ system.y])
        return self._map(fn, self.z[:, : system.nq + system.k])

    def controls(self) -> np.ndarray:
        """``(M+1, m)`` optimal control ``u*(z_k)``."""
        return self._map(self.ocp.control_fn, self.z)

    def cost(self) -> float:
        """``int_0^T C(q, y, u*) dt`` by the trapezoidal rule on the grid."""
        u = self.controls()
        q, y = self.q, self.y
        fn = self.ocp.cost_fn
        C = np.array(fn.map(self.z.shape[0])(q.T, y.T, u.T)).ravel()
        rule = "trapezoid" if hasattr(np, "trapezoid") else "trapz"  # numpy >= 2, < 2
        return float(getattr(np, rule)(C, self.t))

    def metrics(self) -> dict:
        """Summary numbers: max / final ``|phi_d|`` and ``|H - H0|``, mean Newton iterations, the
        number of suspect steps (None if the run did not check) and the seconds."""
        phi = np.abs(self.phi_d(squeeze=False)).max(axis=1, initial=0.0) if self.steps else np.zeros(1)
        dH = np.abs(self.energy_error())
        return {
            "max_abs_phi_d": float(phi.max()),
            "final_abs_phi_d": float(phi[-1]),
            "max_abs_energy_error": float(dH.max()),
            "final_abs_energy_error": float(dH[-1]),
            "newton_iterations_mean": float(np.mean(self.newton_iterations)) if self.steps else 0.0,
            "suspect_steps": None if self.suspect_steps is None else int(np.size(self.suspect_steps)),
            "seconds": float(self.seconds),
        }
