"""The integrator family and its registry.

``available()`` lists the registered names; ``get(name)`` returns the integrator. Each declares
``order``, ``symplectic``, ``implicit`` and ``symmetric``; the tests read these declarations.
"""

from __future__ import annotations

from ..discretization import ChartMap, ProjectedMap
from ..errors import GeomechInputError
from .base import Integrator, Kernel, NewtonFailure, canonical_jacobian, step, step_jacobian, tangent_jacobian
from .composition import Composition, compose, stormer_verlet, triple_jump
from .lifted import LiftedIntegrator
from .runge_kutta import HEUN, RK2_MIDPOINT, RK4, ButcherTableau, RungeKutta, gauss_legendre

_REGISTRY: dict[str, Integrator] = {}


def register(method: Integrator) -> Integrator:
    """Add ``method`` to the registry under ``method.name`` (replacing a method of that name)."""
    if not isinstance(method, Integrator):
        raise GeomechInputError(f"register takes an Integrator, got {method!r}")
    _REGISTRY[method.name] = method
    return method


def available() -> list[str]:
    """Names of the registered integrators."""
    return list(_REGISTRY)


def get(method) -> Integrator:
    """The integrator named ``method`` (or ``method`` itself if it is an Integrator)."""
    if isinstance(method, Integrator):
        return method
    if method not in _REGISTRY:
        raise GeomechInputError(f"unknown integration method {method!r}; available: {', '.join(available())}")
    return _REGISTRY[method]


def _register_defaults():
    midpoint = register(
        LiftedIntegrator(
            ChartMap(0.5), "midpoint", description="cotangent lift of the chart midpoint map R_U (delta = 1/2)"
        )
    )
    register(
        LiftedIntegrator(
            ProjectedMap(0.5),
            "projected-midpoint",
            description="cotangent lift of the projected map R_{D,d} (delta = 1/2)",
        )
    )
    euler0 = register(
        LiftedIntegrator(
            ChartMap(0.0), "symplectic-euler-0", description="cotangent lift of the initial-point chart map (delta = 0)"
        )
    )
    euler1 = register(
        LiftedIntegrator(
            ChartMap(1.0), "symplectic-euler-1", description="cotangent lift of the final-point chart map (delta = 1)"
        )
    )
    register(stormer_verlet(euler1, euler0, "stormer-verlet"))
    register(stormer_verlet(euler0, euler1, "stormer-verlet-reversed"))
    register(triple_jump(midpoint, "triple-jump"))
    register(RungeKutta(RK2_MIDPOINT, "rk2", description="explicit midpoint Runge-Kutta"))
    register(RungeKutta(HEUN, "heun", description="Heun's method (explicit trapezoid)"))
    register(RungeKutta(RK4, "rk4", description="classical explicit Runge-Kutta"))
    for s in (1, 2, 3):
        register(
            RungeKutta(
                gauss_legendre(s),
                f"gauss{s}",
                symplectic=True,
                symmetric=True,
                description=f"{s}-stage Gauss-Legendre (order {2 * s})",
            )
        )


_register_defaults()

__all__ = [
    "Integrator",
    "Kernel",
    "NewtonFailure",
    "Composition",
    "LiftedIntegrator",
    "RungeKutta",
    "ButcherTableau",
    "gauss_legendre",
    "compose",
    "stormer_verlet",
    "triple_jump",
    "register",
    "available",
    "get",
    "step",
    "step_jacobian",
    "tangent_jacobian",
    "canonical_jacobian",
]
