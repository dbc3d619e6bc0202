"""Compositions of one-step methods.

``compose([(M1, w1), (M2, w2), ...])`` is the step ``z1 = M_last(w_last h) o ... o M1(w1 h) (z0)``:
the methods are applied in the order given (first ``M1`` with step ``w1 h``). The weights must
sum to 1. A composition of symplectic steps is symplectic.

- Stormer-Verlet from the delta = 1 and delta = 0 lifted chart maps with half steps, in both
  orders (:func:`stormer_verlet`). For the sleigh the two orders differ: **delta = 1 first, then
  delta = 0** (``stormer-verlet``) keeps the discrete constraint ``phi_d`` to round-off, because
  both half steps then move ``q`` with ``rho`` at the same intermediate point, which is the exact
  midpoint in ``th`` (``th_half = (th0 + th1) / 2``). The order **delta = 0, then delta = 1**
  (``stormer-verlet-reversed``) moves ``q`` with ``rho(q0)`` and then ``rho(q1)``, so that
  ``phi_d = (h / 2) sin((th1 - th0) / 2) (z2_0 - z2_1)``: ``O(h^3)`` per step, not zero.
- The triple jump (Yoshida; Suzuki) of a symmetric method of order ``2p``:
  ``g1 = 1 / (2 - 2^(1/(2p+1)))``, ``g2 = 1 - 2 g1``, weights ``(g1, g2, g1)``: order ``2p + 2``.
"""

from __future__ import annotations

from ..errors import GeomechInputError
from .base import Integrator


class Composition(Integrator):
    """A composition of methods with weights (see the module docstring)."""

    def __init__(self, steps, name: str, order: int, symmetric: bool = False, description: str = ""):
        steps = [(m, float(w)) for m, w in steps]
        if not steps:
            raise GeomechInputError("a composition needs at least one (method, weight) pair")
        for m, _ in steps:
            if not isinstance(m, Integrator):
                raise GeomechInputError(f"compose takes (Integrator, weight) pairs, got {m!r}")
        total = sum(w for _, w in steps)
        if abs(total - 1.0) > 1e-12:
            raise GeomechInputError(f"composition weights must sum to 1, got {total!r}")
        self.steps = steps
        self.name = name
        self.order = int(order)
        self.symplectic = all(m.symplectic for m, _ in steps)
        self.implicit = any(m.implicit for m, _ in steps)
        self.symmetric = symmetric
        self.description = description

    def cache_key(self):
        return ("compose",) + tuple((m.cache_key(), w) for m, w in self.steps)

    def symplectic_on(self, system) -> bool:
        return all(m.symplectic_on(system) for m, _ in self.steps)

    def _kernels(self, ocp):
        return [(kernel, w * fraction) for m, w in self.steps for kernel, fraction in m.kernels(ocp)]


def compose(
    steps, name: str = "composition", order: int | None = None, symmetric: bool = False, description: str = ""
) -> Composition:
    """Compose ``[(method, weight), ...]`` (applied in that order). ``order`` defaults to the
    lowest order of the parts, a safe lower bound; declare a higher one when theory gives it."""
    steps = list(steps)
    if order is None:
        order = min(m.order for m, _ in steps) if steps else 0
    return Composition(steps, name, order, symmetric, description)


def stormer_verlet(first, second, name: str) -> Composition:
    """``first`` (h/2) then ``second`` (h/2): Stormer-Verlet from two adjoint symplectic Euler maps."""
    return Composition(
        [(first, 0.5), (second, 0.5)],
        name,
        order=2,
        symmetric=True,
        description=f"{first.name} (h/2) then {second.name} (h/2)",
    )


def triple_jump(method: Integrator, name: str | None = None) -> Composition:
    """Yoshida's triple jump of a symmetric method of even order ``2p``: order ``2p + 2``."""
    if not method.symmetric or method.order % 2:
        raise GeomechInputError(
            f"the triple jump needs a symmetric method of even order; {method.name!r} has "
            f"order {method.order}, symmetric={method.symmetric}"
        )
    p = method.order
    g1 = 1.0 / (2.0 - 2.0 ** (1.0 / (p + 1)))
    g2 = 1.0 - 2.0 * g1
    return Composition(
        [(method, g1), (method, g2), (method, g1)],
        name or f"triple-jump[{method.name}]",
        order=p + 2,
        symmetric=True,
        description=f"triple jump of {method.name}",
    )
