"""Costs, the Pontryagin Hamiltonian on ``T*D`` and its vector field.

Controlled system on ``D`` in adapted coordinates ``xi = (q, y)``::

    qdot = rho(q) y,    ydot = F(q, y) + B(q) u

Cost ``C(q, y, u)`` (default ``1/2 u^T u``), regular iff ``d2C/du2`` is invertible. With the
costates ``(mu, p_y)`` (``mu`` ``(n,)`` pairs with the chart velocities: ``v`` itself, ``n = nv``, or on
a configuration manifold ``N = {g = 0}`` the ``n = nv - h`` independent velocities ``E_I^T v`` of its
chart, :mod:`geomech.manifold`) and the state ``z = (q, y, mu, p_y)`` of size ``nz = nq + k + n + k``,
the (normal) Pontryagin Hamiltonian is (``rho`` read ``E_I^T rho`` on ``N``)::

    H(z) = mu^T rho(q) y + p_y^T (F(q, y) + B u*) - C(q, y, u*),   dC/du (q, y, u*) = B^T p_y

and the PMP equations are Hamilton's equations, written in the canonical coordinates
``x = (w, y, p_w, p_y)`` ``(2N,)``, ``N = n + k``, of the retraction chart ``q (+) w`` (on ``N``: its
chart ``psi_q(w)``, with ``mu = T(w)^T p_w`` in place of ``Jr^-T p_w``) at the
current configuration: ``H~(q; x) = H(q (+) w, y, Jr(q, w)^-T p_w, p_y)``,
``xdot = X_H~ = (dH~/dpi, -dH~/dxi)``; at ``w = 0``, ``p_w = mu``. On ``R^n`` the chart is
``q + w``, ``Jr = I`` and ``mu = p_q``.
For a cost quadratic in ``u`` (``C = 1/2 u^T W(q, y) u + g(q, y)^T u + c(q, y)``) the optimal
control is closed form, ``u* = W^{-1} (B^T p_y - g)``; for any other regular cost ``u*`` is a
casadi root finder (Newton), differentiable to any order through the implicit function theorem.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .checks import _short, casadi_message
from .checks import as_vector as real_vector
from .errors import CostError, GeomechInputError, symbolic_memory
from .saturation import saturated_control
from .system import NonholonomicSystem

#: condition number of d2C/du2 above which a cost counts as not regular
REGULARITY_CONDITION = 1e12
#: largest magnitude of a state entry: the Hamiltonian has terms of degree three in the state
#: (``p_y^T F(q, y)`` with Hamel's drift ``F`` quadratic in ``y``), which overflow beyond ~1e102
MAX_STATE_MAGNITUDE = 1e100


def _bounded(arr: np.ndarray, name: str) -> np.ndarray:
    """``arr`` if its entries are at most :data:`MAX_STATE_MAGNITUDE` in magnitude."""
    big = float(np.max(np.abs(arr), initial=0.0))
    if big > MAX_STATE_MAGNITUDE:
        raise GeomechInputError(
            f"{name} has entries of magnitude up to {big:.3g}, above geomech.control.MAX_STATE_MAGNITUDE = "
            f"{MAX_STATE_MAGNITUDE:g} (the Hamiltonian's cubic terms overflow there); rescale the problem"
        )
    return arr


def _smoothing(eps, cost, W, system):
    """``eps`` of the smoothed saturation (geomech.saturation), checked: the default cost with a
    diagonal ``W``, a system with input bounds."""
    if eps is None:
        return None
    try:
        value = float(eps)
    except (TypeError, ValueError):
        value = float("nan")
    if isinstance(eps, bool) or not (np.isfinite(value) and value > 0):
        raise CostError(
            f"bound_smoothing must be a finite number > 0 (the eps of the smoothed saturation), got {eps!r}"
        )
    if cost is not None or np.abs(W - np.diag(np.diag(W))).max() > 0:
        raise CostError(
            "bound_smoothing needs the default cost 1/2 u^T W u with a diagonal W (weights= a vector): "
            "the saturated control of another cost has no closed form; solve it by the direct method"
        )
    if not system.limits.of("control"):
        raise CostError(
            f"bound_smoothing saturates the inputs at their bounds, but '{system.name}' has none "
            "(give the actuators a limit, or drop bound_smoothing)"
        )
    return value


def _weights(weights, m) -> np.ndarray:
    """``W`` ``(m, m)`` of the default cost: the identity, a diagonal of positive weights or a
    symmetric positive definite matrix."""
    if weights is None:
        return np.eye(m)
    try:
        W = np.asarray(weights, dtype=float) if not isinstance(weights, (str, bytes, bool)) else np.array(np.nan)
    except (TypeError, ValueError):
        W = np.array(np.nan)
    if W.shape == (m,):
        W = np.diag(W)
    if W.shape != (m, m) or not np.all(np.isfinite(W)):
        raise CostError(
            f"weights must be {m} positive numbers or an ({m}, {m}) symmetric positive definite matrix, got {weights!r}"
        )
    if np.abs(W - W.T).max() > 1e-12 * max(1.0, np.abs(W).max()) or np.linalg.eigvalsh(0.5 * (W + W.T))[0] <= 0:
        raise CostError(f"weights must be positive (a symmetric positive definite W), got {W.tolist()}")
    return 0.5 * (W + W.T)


class OptimalControlProblem:
    """The optimal control problem of a nonholonomic system and its Hamiltonian on ``T*D``.

    Parameters
    ----------
    system : NonholonomicSystem
    cost : callable or None
        ``(q, y, u) -> C`` written with casadi operations (scalar; ``q`` is the ``(nq,)``
        configuration symbol); default ``1/2 u^T W u``.
    weights : None, ``(m,)`` or ``(m, m)``
        ``W`` of the default cost: positive weights of the inputs, or a symmetric positive
        definite matrix; default ``I``. With actuators ``u`` is in N and N m, so the cost is in
        physical units and does not depend on the basis of ``D``.
    bound_smoothing : None or ``eps > 0``
        The optimal control ignores the system's input bounds unless this is given: then ``u*`` is
        the saturated control smoothed by ``eps`` (:mod:`geomech.saturation`), strictly inside the
        bounds; :func:`geomech.solve` drives ``eps`` to 0 by continuation.
    input_matrix : not accepted
        ``B(q)`` belongs to the system (``NonholonomicSystem(..., input_matrix=...)``), so that
        Hamel's equations and the optimal control problem cannot disagree.

    State layout: ``z = (q, y, mu, p_y)`` with sizes ``(nq, k, nv, k)``, ``nz = nq + k + nv + k``
    entries in all: ``mu`` is the costate of the velocity coordinates (the chart costate
    ``p_w`` at ``w = 0``; on ``R^n`` simply ``p_q``). The phase space has dimension ``2N``,
    ``N = nv + k``. In the chart ``psi_q(w) = q (+) w`` the canonical coordinates are
    ``x = (w, y, p_w, p_y)`` ``(2N,)``: every integrator runs on them (see
    :meth:`chart_gradient_fn`, :meth:`recentre_fn`).
    """

    @symbolic_memory("building the optimal control problem (its Hamiltonian and the Hamiltonian's derivatives)")
    def __init__(
        self,
        system: NonholonomicSystem,
        cost=None,
        input_matrix=None,
        seed: int = 0,
        *,
        weights=None,
        bound_smoothing=None,
    ):
        if not isinstance(system, NonholonomicSystem):
            raise GeomechInputError(f"system must be a NonholonomicSystem, got {type(system).__name__}")
        if input_matrix is not None:
            raise GeomechInputError(
                "input_matrix belongs to the system: build it with NonholonomicSystem(..., input_matrix=...) "
                "so that Hamel's equations and the optimal control problem use the same B(q)"
            )
        if cost is not None and not callable(cost):
            raise CostError(f"cost must be a callable (q, y, u) -> C written with casadi operations, got {cost!r}")
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise GeomechInputError(
                f"seed must be an integer >= 0 (of the configurations at which the cost's "
                f"regularity is checked), got {seed!r}"
            )
        self.system = system
        nq, nv, k, N = system.nq, system.nv, system.k, system.N
        if weights is not None and cost is not None:
            raise CostError("give either cost= or weights= (the W of the default cost 1/2 u^T W u), not both")
        self.weights = _weights(weights, system.m)
        weighted = weights is not None
        self.bound_smoothing = _smoothing(bound_smoothing, cost, self.weights, system)
        n = system.n  # the chart dimension: nv, or nv - h on a configuration manifold N = {g = 0}
        self.nq, self.nv, self.n, self.k, self.N = nq, nv, n, k, N
        self.nz = nq + k + n + k
        q, y = system.robot.q, system.y
        B = system.B
        self.B = B
        self.m = m = B.shape[1]
        u = ca.SX.sym("u", m)
        symbols = f"q ({nq},), y ({k},), u ({m},)"
        try:
            if cost is not None:
                value = cost(q, y, u)
            else:  # the identity exactly as 1/2 u^T u (the paper's expressions, and their compiled libraries)
                value = 0.5 * ca.dot(u, ca.sparsify(ca.DM(self.weights)) @ u) if weighted else 0.5 * ca.dot(u, u)
        except Exception as exc:  # a user's expression: name it, whatever it raised
            raise CostError(
                f"the cost could not be evaluated on the symbols {symbols}: {casadi_message(exc)}"
            ) from None
        if isinstance(value, ca.MX):
            raise CostError(
                f"the cost returned a casadi MX expression; write it with the SX symbols {symbols} "
                "it is given (no MX symbols or MX Functions)"
            )
        try:
            C = ca.SX(value)
        except Exception:
            raise CostError(
                f"the cost must return a scalar casadi expression of q, y, u, got "
                f"{type(value).__name__}: {_short(value)}"
            ) from None
        if C.shape != (1, 1):
            raise CostError(f"the cost must be a scalar expression, got shape {C.shape}")
        free = [str(v) for v in ca.symvar(C) if not any(ca.depends_on(a, v) for a in (q, y, u))]
        if free:
            raise CostError(
                f"the cost depends on symbols other than q, y, u: {', '.join(free)}; write it "
                f"with the symbols {symbols} it is given (and numbers)"
            )
        self.C = C
        mu, p_y = ca.SX.sym("mu", n), ca.SX.sym("p_y", k)
        self.z = ca.vertcat(q, y, mu, p_y)
        self._cost_fn = ca.Function("C", [q, y, u], [C])
        Cuu = ca.hessian(C, u)[0]
        self._check_regular(Cuu, C, u, q, y, seed)

        drift = ca.vertcat(system.distribution.rho @ y, system.F)
        self._dynamics_fn = ca.Function(
            "f", [q, y, u], [drift[:nv], drift[nv:] + B @ u], ["q", "y", "u"], ["qdot", "ydot"]
        )
        if system.h:  # mu pairs with the chart velocity E_I^T v of N at u = 0
            drift = ca.vertcat(system.chart.split_fn(q)[0].T @ drift[:nv], drift[nv:])
            nv = n
        if self.bound_smoothing is not None:  # the smoothed saturated control (geomech.saturation)
            limits = system.limits
            u_star, H_u = saturated_control(
                B.T @ p_y, np.diag(self.weights), limits.control_lower, limits.control_upper, self.bound_smoothing
            )
            self.quadratic, self.symbol, z = True, ca.SX, self.z
            H = ca.dot(mu, drift[:nv]) + ca.dot(p_y, drift[nv:]) + H_u
        elif not ca.depends_on(Cuu, u):
            g = ca.substitute(ca.gradient(C, u), u, ca.SX.zeros(m))
            u_star = ca.solve(Cuu, B.T @ p_y - g)
            self.quadratic = True
            self.symbol = ca.SX
            z = self.z
            H = ca.dot(mu, drift[:nv]) + ca.dot(p_y, drift[nv:] + B @ u_star) - ca.substitute(C, u, u_star)
        else:
            self.quadratic = False
            self.symbol = ca.MX
            residual = ca.Function("dH_du", [u, ca.vertcat(q, y, p_y)], [ca.gradient(C, u) - B.T @ p_y])
            solver = ca.rootfinder("u_star", "newton", residual, {"abstol": 1e-14, "error_on_fail": False})
            Hu = ca.Function("Hu", [self.z, u], [ca.dot(mu, drift[:nv]) + ca.dot(p_y, drift[nv:] + B @ u) - C])
            zm = ca.MX.sym("z", self.nz)
            u_guess = ca.mtimes(ca.Function("Bt", [q], [B.T])(zm[:nq]), zm[nq + k + n :])
            u_star = solver(u_guess, ca.vertcat(zm[: nq + k], zm[nq + k + n :]))
            z = zm
            H = Hu(zm, u_star)
        self.hamiltonian_fn = ca.Function("H", [z], [H], ["z"], ["H"])
        self.control_fn = ca.Function("u_star", [z], [u_star], ["z"], ["u"])
        self._build_chart()

    def _build_chart(self):
        """The chart Hamiltonian ``H~(q, x) = H(q (+) w, y, Jr(q, w)^-T p_w, p_y)`` of the
        canonical coordinates ``x = (w, y, p_w, p_y)`` ``(2N,)`` around ``q`` ``(nq,)``, its
        gradient, its vector field and the recentring map."""
        S, space = self.symbol, self.system.space
        nq, nv, N = self.nq, self.n, self.N
        qs, ws = ca.SX.sym("q", nq), ca.SX.sym("w", nv)
        if self.system.h:  # the chart of N: mu = T(u)^T p_u (geomech.manifold)
            psi, jr_inv = self.system.chart.psi_fn(qs, ws), self.system.chart.costate_fn(qs, ws)
        elif space.vector_space:
            psi, jr_inv = qs + ws, ca.SX.eye(nv)
        else:  # Jr does not depend on the chart's centre: evaluated at the neutral configuration
            psi, jr_inv = space.integrate_expr(qs, ws), space.jr_inverse_expr(ca.DM(space.neutral()), ws)
        chart = ca.Function("chart", [qs, ws], [psi, jr_inv.T])
        qc, x = S.sym("q", nq), S.sym("x", 2 * N)
        w, y, p_w, p_y = x[:nv], x[nv:N], x[N : N + nv], x[N + nv :]
        psi_x, jr_inv_t = chart(qc, w)
        z = ca.vertcat(psi_x, y, ca.mtimes(jr_inv_t, p_w), p_y)
        H = self.hamiltonian_fn(z)
        grad = ca.gradient(H, x)
        self.chart_hamiltonian_fn = ca.Function("H_chart", [qc, x], [H], ["q", "x"], ["H"])
        self.chart_gradient_fn = ca.Function(
            "dH_chart", [qc, x], [grad[:N], grad[N:]], ["q", "x"], ["dH_dxi", "dH_dpi"]
        )
        self.chart_vector_field_fn = ca.Function(
            "X_H_chart", [qc, x], [ca.vertcat(grad[N:], -grad[:N])], ["q", "x"], ["xdot"]
        )
        self.recentre_fn = ca.Function("recentre", [qc, x], [z], ["q", "x"], ["z"])
        self.base_gradient_fn = self.chart_gradient_fn
        if self.system.h:
            # at the chart's centre (w = 0, where the lifted kernels use the gradient) the chart with
            # one Newton iteration has exact derivatives up to third order: the same gradient and
            # Newton Jacobian from smaller expressions (the bicycle's kernel: 524k -> see bench)
            light = self.system.map_chart
            psi_l, T_l = light.psi_fn(qc, w), light.costate_fn(qc, w)
            H_l = self.hamiltonian_fn(ca.vertcat(psi_l, y, ca.mtimes(T_l.T, p_w), p_y))
            grad_l = ca.gradient(H_l, x)
            self.base_gradient_fn = ca.Function(
                "dH_base", [qc, x], [grad_l[:N], grad_l[N:]], ["q", "x"], ["dH_dxi", "dH_dpi"]
            )
        zs = S.sym("z", self.nz)
        q0, x0 = self.chart_point(zs)
        g = self.base_gradient_fn(q0, x0)
        self.gradient_fn = ca.Function("dH", [zs], list(g), ["z"], ["dH_dxi", "dH_dpi"])
        self.vector_field_fn = ca.Function("X_H", [zs], [ca.vertcat(g[1], -g[0])], ["z"], ["xdot"])

    def chart_point(self, z):
        """``(q, x0)`` for a state ``z`` ``(nz,)`` (numbers or symbols): the chart's centre
        ``q = z[:nq]`` and the canonical coordinates ``x0 = (0, y, mu, p_y)`` ``(2N,)``."""
        if isinstance(z, (ca.SX, ca.MX)):
            return z[: self.nq], ca.vertcat(type(z).zeros(self.n), z[self.nq :])
        z = np.asarray(z, dtype=float)
        return z[: self.nq], np.concatenate([np.zeros(self.n), z[self.nq :]])

    def _check_regular(self, Cuu, C, u, q, y, seed):
        Cuu = ca.Function("Cuu", [q, y, u], [Cuu, C])
        rng = np.random.default_rng(seed)
        robot = self.system.robot
        for _ in range(5):
            args = (robot.random_configuration(rng), rng.standard_normal(self.k), rng.standard_normal(self.m))
            W, value = (np.array(v) for v in Cuu(*args))
            where = (
                f"q = {np.round(args[0], 4).tolist()}, y = {np.round(args[1], 4).tolist()}, "
                f"u = {np.round(args[2], 4).tolist()}"
            )
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(value))):
                raise CostError(
                    f"the cost or its second derivative d2C/du2 is not finite at {where} "
                    f"(C = {value.ravel().tolist()}); check the cost's numbers and expressions"
                )
            s = np.linalg.svd(W, compute_uv=False)
            if s[-1] <= s[0] / REGULARITY_CONDITION or s[0] == 0:
                raise CostError(
                    f"the cost is not regular: d2C/du2 is singular at {where} "
                    f"(singular values {s}); the optimal control u* is then not determined by "
                    "dC/du = B^T p_y. Add a term strictly convex in u (e.g. 1/2 u^T W u, W > 0)"
                )

    # -- state helpers ---------------------------------------------------------------
    def check_state(self, z, name: str = "z0") -> np.ndarray:
        """``z`` as a finite ``(nz,)`` array ``(q, y, mu, p_y)`` of real numbers with entries of
        magnitude at most :data:`MAX_STATE_MAGNITUDE`, a valid configuration at which the basis
        of ``D`` does not degenerate, and a finite Hamiltonian and vector field; else a
        :class:`GeomechInputError` naming ``name``."""
        z = _bounded(real_vector(z, self.nz, name), name)
        self.system.space.check(z[: self.nq], f"{name} (its configuration q)")
        if self.system.h:  # on N = {g = 0}: projected (reported) when near, refused when far
            z = z.copy()
            z[: self.nq] = self.system.manifold.project(z[: self.nq], f"{name} (its configuration q)")[0]
        H = float(self.hamiltonian_fn(z))
        X = np.array(self.vector_field_fn(z)).ravel()
        if not (np.isfinite(H) and np.all(np.isfinite(X))):
            raise GeomechInputError(
                f"the Hamiltonian or its vector field is not finite at {name} = {np.round(z, 6).tolist()} "
                f"(H = {H:.6g}): the model's terms overflow there or the state is outside their domain; "
                "give a state of moderate size"
            )
        self.system.check_state(z[: self.nq], z[self.nq : self.nq + self.k])
        return z

    def state(self, q, y=None, *, qdot=None, p_q=None, p_y=None) -> np.ndarray:
        """Assemble ``z = (q, y, mu, p_y)`` ``(nz,)``: ``q`` ``(nq,)``; the velocity as ``y``
        ``(k,)`` (adapted) or as ``qdot`` ``(nv,)`` (Pinocchio's ``v``; projected onto ``D`` when
        within :data:`~geomech.system.VELOCITY_TOLERANCE` of it, refused farther away);
        ``p_q`` ``(n,)`` is the chart costate ``mu``, ``p_y`` ``(k,)``. Costates default to zero. With
        holonomic constraints ``q`` is projected onto ``N`` (reported, or refused when far:
        :meth:`~geomech.system.NonholonomicSystem.project_configuration`)."""
        q = self.system.space.check(_bounded(real_vector(q, None, "q"), "q"), "q")
        q = self.system.project_configuration(q)
        if (y is None) == (qdot is None):
            raise GeomechInputError("give the velocity exactly once: as y (adapted coordinates) or as qdot")
        if y is not None:
            y = real_vector(y, self.k, "y")
        else:
            y = self.system.adapted_velocity(q, real_vector(qdot, self.nv, "qdot"))
        p_q = np.zeros(self.n) if p_q is None else real_vector(p_q, self.n, "p_q")
        p_y = np.zeros(self.k) if p_y is None else real_vector(p_y, self.k, "p_y")
        return self.check_state(np.concatenate([q, y, p_q, p_y]), "the state")

    def split(self, z):
        """``(q, y, mu, p_y)`` views of a ``(..., nz)`` array (sizes ``nq, k, nv, k``)."""
        z = np.asarray(z)
        a, b, c = self.nq, self.nq + self.k, self.nq + self.k + self.n
        return z[..., :a], z[..., a:b], z[..., b:c], z[..., c:]

    # -- numeric evaluation ----------------------------------------------------------
    def hamiltonian(self, z) -> float:
        """``H(z)`` for a state ``z`` ``(nz,)``."""
        return float(self.hamiltonian_fn(real_vector(z, self.nz, "z")))

    def vector_field(self, z) -> np.ndarray:
        """``(2N,)`` Hamiltonian vector field ``X_H = (dH/dpi, -dH/dxi)`` at ``z`` ``(nz,)``, in the
        canonical coordinates of the chart at ``q`` (its first ``nv`` entries are ``v``)."""
        return np.array(self.vector_field_fn(real_vector(z, self.nz, "z"))).ravel()

    def control(self, z) -> np.ndarray:
        """``(m,)`` optimal control ``u*(z)``."""
        return np.array(self.control_fn(real_vector(z, self.nz, "z"))).ravel()

    def cost(self, q, y, u) -> float:
        """Running cost ``C(q, y, u)`` (``q`` ``(nq,)``, ``y`` ``(k,)``, ``u`` ``(m,)``)."""
        return float(
            self._cost_fn(
                self.system.space.check(real_vector(q, None, "q"), "q"),
                real_vector(y, self.k, "y"),
                real_vector(u, self.m, "u"),
            )
        )

    @property
    def dynamics_fn(self) -> ca.Function:
        """casadi Function ``(q, y, u) -> (qdot, ydot)`` of the controlled system."""
        return self._dynamics_fn

    @property
    def cost_fn(self) -> ca.Function:
        """casadi Function ``(q, y, u) -> C``."""
        return self._cost_fn
