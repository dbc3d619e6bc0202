"""Costs, the Pontryagin Hamiltonian on ``T*D`` and its vector field.

Controlled system on ``D`` in adapted coordinates ``xi = (q, y)``::

    qdot = rho(q) y,    ydot = F(q, y) + B(q) u

Cost ``C(q, y, u)`` (default ``1/2 u^T u``), regular iff ``d2C/du2`` is invertible. With
costates ``pi = (p_q, p_y)`` and the state ``z = (q, y, p_q, p_y)`` of size ``2N``
(``N = n + k``), the (normal) Pontryagin Hamiltonian is::

    H(z) = p_q^T rho(q) y + p_y^T (F(q, y) + B u*) - C(q, y, u*),   dC/du (q, y, u*) = B^T p_y

and the PMP equations are Hamilton's equations ``zdot = X_H(z) = (dH/dpi, -dH/dxi)``.
For a cost quadratic in ``u`` (``C = 1/2 u^T W(q, y) u + g(q, y)^T u + c(q, y)``) the optimal
control is closed form, ``u* = W^{-1} (B^T p_y - g)``; for any other regular cost ``u*`` is a
casadi root finder (Newton), differentiable to any order through the implicit function theorem.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .errors import CostError, GeomechInputError
from .model import as_vector
from .system import NonholonomicSystem, input_matrix_expr

#: condition number of d2C/du2 above which a cost counts as not regular
REGULARITY_CONDITION = 1e12


class OptimalControlProblem:
    """The optimal control problem of a nonholonomic system and its Hamiltonian on ``T*D``.

    Parameters
    ----------
    system : NonholonomicSystem
    cost : callable or None
        ``(q, y, u) -> C`` written with casadi operations (scalar); default ``1/2 u^T u``.
    input_matrix : callable or None
        ``q -> B(q)`` ``(k, m)``; default: the system's (``I_k`` unless it was given one).

    State layout: ``z = (q, y, p_q, p_y)``, sizes ``(n, k, n, k)``, ``(2N,)`` in all.
    """

    def __init__(self, system: NonholonomicSystem, cost=None, input_matrix=None, seed: int = 0):
        if not isinstance(system, NonholonomicSystem):
            raise GeomechInputError(f"system must be a NonholonomicSystem, got {type(system).__name__}")
        self.system = system
        n, k, N = system.n, system.k, system.N
        self.n, self.k, self.N = n, k, N
        q, y = system.robot.q, system.y
        B = system.B if input_matrix is None else input_matrix_expr(input_matrix, q, k)
        self.B = B
        self.m = m = B.shape[1]
        u = ca.SX.sym("u", m)
        C = 0.5 * ca.dot(u, u) if cost is None else cost(q, y, u)
        C = ca.SX(C)
        if C.shape != (1, 1):
            raise CostError(f"the cost must be a scalar expression, got shape {C.shape}")
        self.C = C
        p_q, p_y = ca.SX.sym("p_q", n), ca.SX.sym("p_y", k)
        self.z = ca.vertcat(q, y, p_q, p_y)
        self._cost_fn = ca.Function("C", [q, y, u], [C])
        Cuu = ca.hessian(C, u)[0]
        self._check_regular(Cuu, u, q, y, seed)

        drift = ca.vertcat(system.distribution.rho @ y, system.F)
        self._dynamics_fn = ca.Function("f", [q, y, u], [drift[:n], drift[n:] + B @ u], ["q", "y", "u"], ["qdot", "ydot"])
        if not ca.depends_on(Cuu, u):
            g = ca.substitute(ca.gradient(C, u), u, ca.SX.zeros(m))
            u_star = ca.solve(Cuu, B.T @ p_y - g)
            self.quadratic = True
            self.symbol = ca.SX
            z = self.z
            H = ca.dot(p_q, drift[:n]) + ca.dot(p_y, drift[n:] + B @ u_star) - ca.substitute(C, u, u_star)
        else:
            self.quadratic = False
            self.symbol = ca.MX
            residual = ca.Function("dH_du", [u, ca.vertcat(q, y, p_y)], [ca.gradient(C, u) - B.T @ p_y])
            solver = ca.rootfinder("u_star", "newton", residual, {"abstol": 1e-14, "error_on_fail": False})
            Hu = ca.Function("Hu", [self.z, u], [ca.dot(p_q, drift[:n]) + ca.dot(p_y, drift[n:] + B @ u) - C])
            zm = ca.MX.sym("z", 2 * N)
            u_guess = ca.mtimes(ca.Function("Bt", [q], [B.T])(zm[:n]), zm[N + n:])
            u_star = solver(u_guess, ca.vertcat(zm[:N], zm[N + n:]))
            z = zm
            H = Hu(zm, u_star)
        self.hamiltonian_fn = ca.Function("H", [z], [H], ["z"], ["H"])
        grad = ca.gradient(H, z)
        self.gradient_fn = ca.Function("dH", [z], [grad[:N], grad[N:]], ["z"], ["dH_dxi", "dH_dpi"])
        self.vector_field_fn = ca.Function("X_H", [z], [ca.vertcat(grad[N:], -grad[:N])], ["z"], ["zdot"])
        self.control_fn = ca.Function("u_star", [z], [u_star], ["z"], ["u"])

    def _check_regular(self, Cuu, u, q, y, seed):
        Cuu = ca.Function("Cuu", [q, y, u], [Cuu])
        rng = np.random.default_rng(seed)
        robot = self.system.robot
        for _ in range(5):
            args = (robot.random_configuration(rng), rng.standard_normal(self.k), rng.standard_normal(self.m))
            W = np.array(Cuu(*args))
            s = np.linalg.svd(W, compute_uv=False)
            if not np.all(np.isfinite(s)) or s[-1] <= s[0] / REGULARITY_CONDITION or s[0] == 0:
                raise CostError(
                    f"the cost is not regular: d2C/du2 is singular at q = {np.round(args[0], 4).tolist()}, "
                    f"y = {np.round(args[1], 4).tolist()}, u = {np.round(args[2], 4).tolist()} "
                    f"(singular values {s}); the optimal control u* is then not determined by "
                    "dC/du = B^T p_y. Add a term strictly convex in u (e.g. 1/2 u^T W u, W > 0)")

    # -- state helpers ---------------------------------------------------------------
    def check_state(self, z, name: str = "z0") -> np.ndarray:
        """``z`` as a finite ``(2N,)`` array at which the basis of ``D`` does not degenerate."""
        z = as_vector(z, 2 * self.N, name)
        self.system.check_state(z[:self.n], z[self.n:self.N])
        return z

    def state(self, q, y=None, *, qdot=None, p_q=None, p_y=None) -> np.ndarray:
        """Assemble ``z = (q, y, p_q, p_y)``; the velocity as ``y`` (adapted) or ``qdot``
        (refused unless it lies in ``D``). Costates default to zero."""
        q = as_vector(q, self.n, "q")
        if (y is None) == (qdot is None):
            raise GeomechInputError("give the velocity exactly once: as y (adapted coordinates) or as qdot")
        y = as_vector(y, self.k, "y") if y is not None else self.system.adapted_velocity(q, qdot)
        p_q = np.zeros(self.n) if p_q is None else as_vector(p_q, self.n, "p_q")
        p_y = np.zeros(self.k) if p_y is None else as_vector(p_y, self.k, "p_y")
        return self.check_state(np.concatenate([q, y, p_q, p_y]))

    def split(self, z):
        """``(q, y, p_q, p_y)`` views of a ``(..., 2N)`` array."""
        z = np.asarray(z)
        n, N = self.n, self.N
        return z[..., :n], z[..., n:N], z[..., N:N + n], z[..., N + n:]

    # -- numeric evaluation ----------------------------------------------------------
    def hamiltonian(self, z) -> float:
        """``H(z)``."""
        return float(self.hamiltonian_fn(as_vector(z, 2 * self.N, "z")))

    def vector_field(self, z) -> np.ndarray:
        """``(2N,)`` Hamiltonian vector field ``X_H(z) = (dH/dpi, -dH/dxi)``."""
        return np.array(self.vector_field_fn(as_vector(z, 2 * self.N, "z"))).ravel()

    def control(self, z) -> np.ndarray:
        """``(m,)`` optimal control ``u*(z)``."""
        return np.array(self.control_fn(as_vector(z, 2 * self.N, "z"))).ravel()

    def cost(self, q, y, u) -> float:
        """Running cost ``C(q, y, u)``."""
        return float(self._cost_fn(q, y, u))

    @property
    def dynamics_fn(self) -> ca.Function:
        """casadi Function ``(q, y, u) -> (qdot, ydot)`` of the controlled system."""
        return self._dynamics_fn

    @property
    def cost_fn(self) -> ca.Function:
        """casadi Function ``(q, y, u) -> C``."""
        return self._cost_fn
