"""Reusable geometric checks, shipped with the library and called by its tests for every model
and method: projector identities, discretization-map axioms, symplecticity of a step, Hamel
equations against Pinocchio's ``rnea``, and order fits.

Each ``check_*`` returns a dict of the measured defects and raises ``AssertionError`` with the
numbers when one exceeds its tolerance.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from . import integrators


def _fail_if(defects: dict, tol: float, what: str) -> dict:
    bad = {k: v for k, v in defects.items() if not v <= tol}
    if bad:
        raise AssertionError(f"{what}: defects above {tol:.1e}: " + ", ".join(f"{k} = {v:.3e}" for k, v in bad.items()))
    return defects


def check_distribution(system, q, tol: float = 1e-10) -> dict:
    """``A rho = 0``, ``rank rho = k``, ``Pi rho = I``, ``P^2 = P``, ``M P = P^T M``,
    ``P rho = rho``, ``A P = 0`` at ``q`` (defects relative to the matrices' scale)."""
    M = system.mass_matrix(q)
    A, rho, Pi, P, _ = system.distribution.evaluate(np.asarray(q, float))
    s = np.linalg.svd(rho, compute_uv=False)
    scale = max(1.0, np.abs(P).max()) * max(1.0, np.abs(M).max())
    defects = {
        "A rho": np.abs(A @ rho).max() / max(1.0, np.abs(rho).max()) if A.size else 0.0,
        "rank rho deficit": float(system.k - np.sum(s > 1e-9 * s[0])),
        "Pi rho - I": np.abs(Pi @ rho - np.eye(system.k)).max(),
        "P^2 - P": np.abs(P @ P - P).max() / max(1.0, np.abs(P).max() ** 2),
        "M P - P^T M": np.abs(M @ P - P.T @ M).max() / scale,
        "P rho - rho": np.abs(P @ rho - rho).max() / max(1.0, np.abs(rho).max()),
        "A P": np.abs(A @ P).max() / max(1.0, np.abs(P).max()) if A.size else 0.0,
    }
    return _fail_if(defects, tol, f"distribution of {system.name} at q = {np.round(q, 4).tolist()}")


def check_discretization_map(dmap, system, xi, q=None, tol: float = 1e-10) -> dict:
    """The axioms ``R(xi, 0) = (xi, xi)`` and ``dR2/dxidot - dR1/dxidot = I`` at ``xidot = 0``,
    for ``xi = (w, y)`` ``(N,)`` in the chart at ``q`` ``(nq,)`` (default: the neutral
    configuration)."""
    R = dmap.function(system)
    q = system.neutral() if q is None else np.asarray(q, float)
    c, a, b = ca.SX.sym("q", system.nq), ca.SX.sym("a", system.N), ca.SX.sym("b", system.N)
    R1, R2 = R(c, a, b)
    D = ca.Function("D", [c, a, b], [ca.jacobian(R2, b) - ca.jacobian(R1, b)])
    zero = np.zeros(system.N)
    r1, r2 = (np.array(v).ravel() for v in R(q, xi, zero))
    defects = {
        "R1(xi, 0) - xi": np.abs(r1 - xi).max(),
        "R2(xi, 0) - xi": np.abs(r2 - xi).max(),
        "dR2/dv - dR1/dv - I": np.abs(np.array(D(q, xi, zero)) - np.eye(system.N)).max(),
    }
    return _fail_if(defects, tol, f"{dmap!r} on {system.name}")


def symplectic_form(N: int) -> np.ndarray:
    """``Omega = [[0, I], [-I, 0]]`` of size ``2N``."""
    I = np.eye(N)
    Z = np.zeros((N, N))
    return np.block([[Z, I], [-I, Z]])


def symplecticity_defect(method, ocp, z, h) -> float:
    """``max |J^T Omega J - Omega|`` of the step Jacobian at ``z`` ``(nz,)``, written between the
    canonical coordinates of the retraction charts at the step's initial and final
    configurations (:func:`geomech.integrators.canonical_jacobian`; on ``R^n`` it is
    ``dz1/dz0``)."""
    z = np.asarray(z, float)
    z1, J = integrators.step_jacobian(integrators.get(method), ocp, z, h)
    Jc = integrators.canonical_jacobian(ocp, z, z1, J)
    Om = symplectic_form(ocp.N)
    return float(np.abs(Jc.T @ Om @ Jc - Om).max())


def check_symplectic(method, ocp, z, h, tol: float = 1e-10) -> dict:
    """Assert that one step of ``method`` is symplectic at ``z``: ``J^T Omega J = Omega``."""
    return _fail_if(
        {"J^T Omega J - Omega": symplecticity_defect(method, ocp, z, h)},
        tol,
        f"step of {integrators.get(method).name} at h = {h}",
    )


def hamel_from_rnea(system, q, y, u=None) -> np.ndarray:
    """``ydot`` from the projected Lagrange-d'Alembert equations with Pinocchio's numeric
    ``rnea``: ``rho^T (M qddot + b(q, qdot) + g(q)) = rho^T tau`` with ``qdot = rho y``,
    ``qddot = rho ydot + (d rho[qdot]) y`` and the control force ``rho^T tau = G_D B u``
    (so that ``ydot = F + B u``). An independent derivation of :attr:`NonholonomicSystem.F`."""
    q, y = np.asarray(q, float), np.asarray(y, float)
    model = system.robot.model
    data = model.createData()
    # d rho[qdot] y in velocity coordinates: the derivative along q (+) t qdot at t = 0
    w = ca.SX.sym("w", system.nv)
    rho_w = ca.substitute(system.distribution.rho, system.robot.q, system.space.integrate_expr(system.robot.q, w))
    drho = ca.Function("drho", [system.robot.q, w, system.y], [ca.jacobian(rho_w @ system.y, w)])
    rho = system.basis(q)
    qdot = rho @ y
    bias = pin.rnea(model, data, q, qdot, np.array(drho(q, np.zeros(system.nv), y)) @ qdot)
    G_D = rho.T @ system.mass_matrix(q) @ rho
    rhs = -rho.T @ bias
    if u is not None and system.actuators:
        rhs = rhs + rho.T @ generalized_force(system, q, u)
    elif u is not None:
        B = np.array(ca.Function("B", [system.robot.q], [system.B])(q))
        rhs = rhs + G_D @ B @ np.asarray(u, float)
    return np.linalg.solve(G_D, rhs)


def generalized_force(system, q, u) -> np.ndarray:
    """``tau = S(q)^T u`` ``(nv,)`` of a system's actuators from Pinocchio's numeric algorithms
    (an independent derivation of :mod:`geomech.actuators`): a joint torque adds ``u`` on its
    velocity index, a frame force ``f = u a`` (frame axes) at a frame's origin adds
    ``J_lin^T f`` with ``J`` Pinocchio's ``computeFrameJacobian(..., LOCAL)``."""
    model = system.robot.model
    data = model.createData()
    tau = np.zeros(system.nv)
    for actuator, value in zip(system.actuators, np.asarray(u, float)):
        if hasattr(actuator, "joint"):
            tau[model.joints[model.getJointId(actuator.joint)].idx_v] += value
        else:
            J = pin.computeFrameJacobian(
                model, data, np.asarray(q, float), model.getFrameId(actuator.frame), pin.ReferenceFrame.LOCAL
            )
            tau += J[:3].T @ (value * actuator.axis)
    return tau


def fit_order(hs, errors) -> float:
    """Slope of ``log(error)`` against ``log(h)`` by least squares."""
    slope, _ = np.polyfit(np.log(np.asarray(hs, float)), np.log(np.asarray(errors, float)), 1)
    return float(slope)
