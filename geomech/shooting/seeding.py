r"""Multiple shooting's segment states from a guess trajectory.

Multiple shooting's unknowns are the costates ``pi_0`` at the start and the states ``z_s = (q,
y, mu, p_y)(t_{b_s})`` at the interior segment starts (:mod:`.residual`). Without a guess they
start on the start-to-goal interpolation with costates ``pi_0``: far from the solution wherever
the maneuver is not close to a straight line in ``(q, y)``, and the costates of a non-stationary
extremal are not constant either. :func:`segment_states` takes them from a guess instead:

- a shooting solution, or any trajectory whose ``z`` has the ``nz`` columns ``(q, y, mu, p_y)``
  (:class:`~geomech.trajectory.Trajectory`): its states at the segment starts (at a node of its
  grid where it has one, else interpolated in time: ``q`` on the geodesic between the nodes
  around, ``y`` and the costates linearly);
- a solution with initial costates ``p0`` and a trajectory of ``(q, y)`` only, as the direct
  method's :class:`~geomech.solution.TranscriptionSolution` (whose ``p0`` are the multipliers of
  its fixed start, the lifted midpoint's costates): ``(q, y)`` at the segment starts from its
  trajectory; the costates are carried from ``p0`` segment by segment by the shooting flow
  itself, each segment from the guess's ``(q, y)`` at its start and the costates the previous
  segment ended with. The direct method's multipliers of the interior nodes are those of its
  own chart coordinates and are not kept by the solution; on the same grid and discretization
  (the lifted midpoint) its extremal is the flow's, so the carried costates are the discrete
  extremal's to the flow's round-off over one segment, and the reset of ``(q, y)`` at each
  segment start keeps the sensitivity of the whole horizon out of them.

On a configuration manifold ``N = {g = 0}`` an interpolated ``q`` is off ``N``; the segment
state's chart coordinates around its reference put it back on ``N`` (:mod:`.states`).
"""

from __future__ import annotations

import numpy as np

from ..errors import GeomechInputError
from .solver import EvaluationFailure
from .states import configuration_maps

__all__ = ["segment_states"]


def _trajectory(guess):
    """``(t (K,), q (K, nq), y (K, k), z or None)`` of a guess (a Solution or a trajectory)."""
    tr = getattr(guess, "trajectory", None)
    source = tr if tr is not None and hasattr(tr, "t") else guess
    t, q, y = (getattr(source, name, None) for name in ("t", "q", "y"))
    if t is None or q is None or y is None:
        raise GeomechInputError(f"guess must be a solution or a trajectory (t, q, y), got {type(guess).__name__}")
    return np.asarray(t, float), np.asarray(q, float), np.asarray(y, float), getattr(source, "z", None)


def _at(maps, t, values, s, configuration):
    """``values`` at time ``s``: the node where ``t`` has one, else interpolated between the two
    nodes around (on the geodesic for configurations)."""
    i = int(np.clip(np.searchsorted(t, s) - 1, 0, t.size - 2))
    for j in (i, i + 1):
        if abs(t[j] - s) <= 1e-9 * max(1.0, abs(s)):
            return values[j].copy()
    lam = (s - t[i]) / (t[i + 1] - t[i])
    if configuration:
        return maps.integrate(values[i], lam * maps.difference(values[i], values[i + 1]))
    return (1 - lam) * values[i] + lam * values[i + 1]


def segment_states(problem, guess, p0=None):
    """The segment initial states ``W`` ``(S, nz)`` of the multiple-shooting ``problem``
    (:class:`~geomech.shooting.residual.Shooting`) from ``guess`` (see the module docstring),
    and a note for the message. ``W[0]`` is the start with the costates ``p0`` if given, else
    the guess's. Raises GeomechInputError for a guess of another system or horizon."""
    ocp, bvp = problem.ocp, problem.bvp
    nq, k = ocp.nq, ocp.k
    t, q, y, z = _trajectory(guess)
    if q.ndim != 2 or q.shape[1] != nq or y.shape != (q.shape[0], k) or t.shape != (q.shape[0],) or t.size < 2:
        raise GeomechInputError(
            f"guess: a trajectory of '{ocp.system.name}' has t (K,), q (K, {nq}) and y (K, "
            f"{k}) with K >= 2, got t {t.shape}, q {q.shape}, y {y.shape}"
        )
    if abs(t[-1] - t[0] - bvp.T) > 1e-9 * bvp.T:
        raise GeomechInputError(
            f"guess spans {t[-1] - t[0]:g} s, the problem's horizon is T = {bvp.T:g}: give a guess of this horizon"
        )
    t = t - t[0]
    maps = configuration_maps(ocp.system)
    costates = None
    if z is not None and np.ndim(z) == 2 and np.shape(z)[1] == ocp.nz:
        costates = np.asarray(z, float)[:, nq + k :]
    guess_p0 = getattr(guess, "p0", None)
    if p0 is None:
        p0 = costates[0] if costates is not None else guess_p0
    if p0 is None:
        raise GeomechInputError(
            "guess has no costates: give a solution with p0 or a trajectory with z = (q, y, mu, p_y), or give p0"
        )
    W = np.empty((problem.S, ocp.nz))
    W[0] = np.concatenate([bvp.start, np.asarray(p0, float)])
    for s in range(1, problem.S):
        W[s, :nq] = _at(maps, t, q, problem.starts[s], True)
        W[s, nq : nq + k] = _at(maps, t, y, problem.starts[s], False)
        if costates is not None:
            W[s, nq + k :] = _at(maps, t, costates, problem.starts[s], False)
    if costates is not None:
        return W, "segment states from the guess's states and costates"
    for s in range(problem.S - 1):  # carry the costates from p0 along the flow, segment by segment
        try:
            end = problem._flow(s, W[s])[0]
        except EvaluationFailure as failure:
            W[s + 1 :, nq + k :] = W[s, nq + k :]
            return W, (
                f"segment states from the guess's (q, y), its costates carried from p0 up to segment {s} "
                f"(its flow failed: {failure}), held from there"
            )
        W[s + 1, nq + k :] = end[nq + k :]
    return W, "segment states from the guess's (q, y) and its costates carried from p0 by the flow"
