"""The compiled runs of the forced integrator (:func:`geomech.simulate`): the forced equations
of :mod:`geomech.forced` on the same machinery as :func:`~geomech.compiled.integrate_compiled`.

The method's forced kernels (:class:`~geomech.forced.ForcedMethod` on the system's
:class:`~geomech.forced.ForcedProblem`) become a library of the driver (``driver.c``) with
``NU = m`` inputs per step: the same C, cache key, first-use rule, stopping rule
(``gm_converged``) and fallback as :func:`integrate_compiled`. An input array over the steps
runs in one call; a controller ``(t, q, v) -> u`` (sample and hold) is called from Python before
each step, and each step is then one call of the library. A step the library does not converge
(or whose state is not finite) is redone by the Python reference
(:func:`geomech.forced.forced_step`), which raises the reference's errors.
"""

from __future__ import annotations

import numpy as np

from ..errors import NewtonConvergenceError
from ..forced import ForcedMethod, forced_kernels, forced_problem, forced_step
from ..integrators.base import NewtonFailure
from .run import _Run

__all__ = ["simulate_compiled", "forced_newton_failure"]


def forced_newton_failure(label, i, t, h, failure) -> NewtonConvergenceError:
    """The error of :func:`geomech.simulate` for step ``i`` (at time ``t``, size ``h``) whose
    Newton iteration failed; ``label`` is ``"simulate (<method>)"``."""
    return NewtonConvergenceError(
        f"{label}: Newton did not converge at step {i} (t = {t:.6g}, h = {h:.3g}): residual "
        f"{failure.residual:.3e} after {failure.iterations} iterations; try a smaller h",
        step=i,
        time=t,
        residual=failure.residual,
        iterations=failure.iterations,
    )


def simulate_compiled(
    system, method, t, x0, U, controller=None, *, tol, max_iter, progress=None, backend="compiled", label=None
):
    """The forced run of ``method`` on ``system`` over the grid ``t`` ``(M+1,)`` from
    ``x0 = (q, y)`` ``(nq + k,)`` (all checked by the caller): ``(X (M+1, nq + k), iterations
    (M,))``. ``U`` ``(M, m)`` the inputs, C-contiguous; with ``controller(i, X)`` (which fills
    ``U[i]`` from ``X[i]``) one library call per step. ``backend`` ``"compiled"`` (compile
    first) or ``"auto"`` (the rent-or-buy rule of :mod:`geomech.compiled.first_use`)."""
    problem = forced_problem(system)
    forced = ForcedMethod(method)
    kernels = forced_kernels(system, method)
    label = label or f"simulate ({forced.method.name})"

    def reference(x, i):
        hi = float(t[i + 1] - t[i])
        try:
            x1, its = forced_step(kernels, x, U[i], hi, tol, max_iter)
        except NewtonFailure as failure:
            raise forced_newton_failure(label, i, float(t[i]), hi, failure) from None
        return x1, its, 0.0

    runner = _Run(
        problem,
        forced,
        t,
        tol,
        int(max_iter),
        "auto",
        backend,
        progress,
        inputs=U,
        controller=controller,
        reference=reference,
        label=label,
    )
    X, iterations, _ = runner.run(np.asarray(x0, dtype=float))
    return X, iterations
