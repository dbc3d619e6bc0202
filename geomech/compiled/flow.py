"""The discrete flow with its Jacobian, for shooting (:func:`flow_compiled`): a second library
per problem and method adds each kernel's step Jacobian to the driver, which multiplies them
over the kernels and steps. With ``block=False`` the library is bought by the rent-or-buy rule
of :mod:`geomech.compiled.first_use`: compiled in the background once the Python step
Jacobians have cost ``FLOW_COMPILE_SHARE`` times its rough compile estimate. Steps the
iteration does not converge are redone by the reference
:func:`geomech.integrators.step_jacobian`.
"""

from __future__ import annotations

import numpy as np

from .. import integrators
from ..arguments import check_newton_options
from ..errors import GeomechInputError, SolverError
from ..integrators.base import NEWTON_MAX_ITER, NEWTON_TOL, NewtonFailure
from .first_use import _first_use
from .run import _newton_failure, applies, compiled_method
from .settings import _LOCK, _state_size


def flow_compiled(
    ocp, z0, hs, method="midpoint", *, tol=NEWTON_TOL, max_iter=NEWTON_MAX_ITER, block=True, check=True, newton="chord"
):
    """The discrete flow of ``method`` from ``z0`` ``(nz,)`` over the step sizes ``hs`` ``(n,)``
    with its Jacobian, by one call of generated C: ``(Z (n+1, nz), iterations (n,), dZ[n]/dz0
    (nz, nz), ratio (n,))``, ``ratio`` the driver's ``det(G_D) / trace(G_D)^k`` of ``Z[1:]``
    (NaN at steps the reference did).

    The library is the method's driver (:func:`integrate_compiled`, chord iteration) with each
    kernel's sensitivities ``dr/dw, dr/dz0, dz1/dw, dz1/dz0`` at its converged unknowns
    generated beside it; the driver chains ``dz1/dz0 - dz1/dw (dr/dw)^-1 dr/dz0`` (Gaussian
    elimination with partial pivoting) over the kernels and the steps, as the reference
    :func:`geomech.integrators.step_jacobian`. A step the chord does not converge, or whose
    ``dr/dw`` is singular, is redone by that reference, and the compiled run goes on from the
    next step. The Jacobian is taken in the coordinates ``z`` (as the reference's).

    ``block=False``: None if the library is in no cache. The caller then computes the flow in
    Python and reports its seconds (:func:`note_python_flow`); once these reach
    :data:`FLOW_COMPILE_SHARE` times the library's rough compile estimate
    (:attr:`MethodSource.rough`), it is compiled in the background, and used from the first call
    after it is loaded (a compile that fails warns once and then always gives None). This is the
    rent-or-buy rule: a problem solved once or twice never pays a compile that would cost more
    than the solves, a problem solved often pays it early. Measured: the sleigh's library
    (estimate 2.2 s, compiled in about 1 s) starts compiling within the first solve of the park
    (1.6 s), the second solve takes 0.12 s and the third 0.017 s; TIAGo's base (a 22k-instruction
    gradient: estimate 12 s, compiled in 10-21 s, then 0.18 s per solve of its test maneuver
    against 2.4-6.8 s in Python) starts compiling in its second solve.
    ``check=False`` skips the checks of ``z0``
    (:meth:`~geomech.control.OptimalControlProblem.check_state`), ``hs`` and the Newton options,
    for callers that made them (shooting evaluates the flow at every iterate).
    Raises :class:`~geomech.errors.NewtonConvergenceError` (naming the step) where the reference
    fails too, :class:`~geomech.errors.SolverError` for a non-finite state, and
    :class:`CompilerUnavailable` (``block=True``) without a C compiler.
    """
    integrator = integrators.get(method)
    if not applies(ocp, integrator):
        raise GeomechInputError("the compiled flow needs a Hamiltonian written in casadi SX (a cost quadratic in u)")
    hs = np.ascontiguousarray(hs, dtype=float).ravel()
    if check:
        z = ocp.check_state(z0)
        if not (np.all(np.isfinite(hs)) and np.all(hs > 0)):
            raise GeomechInputError(f"hs must be finite step sizes > 0, got {hs!r}")
        check_newton_options(tol, max_iter)
    else:
        z = np.asarray(z0, dtype=float)
    library = _flow_library(ocp, integrator, block, newton)
    if library is None:
        return None
    n, nz = hs.size, _state_size(ocp)
    Z = np.empty((n + 1, nz))
    Z[0] = z
    its = np.zeros(n, dtype=int)
    ratio = np.full(n, np.nan)
    jac = np.asfortranarray(np.eye(nz))
    i = 0
    while i < n:
        i += library.run(Z[i:], hs[i:], tol, int(max_iter), its[i:], ratio[i:], jac)
        if i == n:
            break
        if not np.all(np.isfinite(Z[i + 1])) and library.last_converged:
            raise SolverError(f"{integrator.name}: non-finite state at step {i + 1}; try a smaller h")
        try:  # the reference redoes the step
            Z[i + 1], D, its[i] = integrators.step_jacobian(
                integrator, ocp, Z[i], hs[i], tol, max_iter, iterations=True
            )
        except NewtonFailure as failure:
            raise _newton_failure(integrator, i, float(np.sum(hs[:i])), hs[i], failure) from None
        except np.linalg.LinAlgError:
            raise SolverError(f"{integrator.name}: the step Jacobian is singular at step {i}") from None
        if not (np.all(np.isfinite(Z[i + 1])) and np.all(np.isfinite(D))):
            raise SolverError(f"{integrator.name}: non-finite state at step {i + 1}; try a smaller h")
        jac[:] = D @ jac
        i += 1
    return Z, its, np.ascontiguousarray(jac), ratio


def _flow_library(ocp, integrator, block, mode="chord"):
    """The loaded :class:`CompiledC` with the Jacobian of ``integrator`` on ``ocp``; with
    ``block=False`` None while it compiles in the background (or after a failed compile)."""
    if block:
        return compiled_method(ocp, integrator, mode, jacobian=True)
    return _first_use(ocp, integrator, mode, jacobian=True).flow()


def note_python_flow(ocp, method, seconds, newton="chord"):
    """Count ``seconds`` of Python step Jacobians spent on ``method`` and ``ocp`` towards the rule
    of :func:`flow_compiled` ``(block=False)``: its library is compiled (in the background) once
    they reach :data:`FLOW_COMPILE_SHARE` times its rough compile estimate."""
    first_use = _first_use(ocp, integrators.get(method), newton, jacobian=True)
    with _LOCK:
        first_use.python_seconds += float(seconds)
