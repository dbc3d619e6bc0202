"""The configurations a replay shows: a trajectory's samples checked, its replay times, and the
configuration of the model at each of them (no meshcat here).

A replay frame between two samples ``q[k]`` and ``q[k + 1]`` (at the fraction ``s`` of the way)
is ``integrate(q[k], s w[k])`` (Pinocchio's ``integrate``: the group exponential, joint by joint)
with ``w[k]`` the step's increment:

- ``trajectory.increments[k]`` when the trajectory has them (``(N, nv)``, the increments the
  integrator took, ``q[k + 1] = integrate(q[k], increments[k])``): a wheel that turns by 5 rad in
  one step is shown turning by 5 rad;
- else ``difference(q[k], q[k + 1])``, the shorter way round (``pin.interpolate``). Samples alone
  cannot tell a turn of ``d`` from one of ``d - 2 pi``, so a rotation of more than
  :data:`AMBIGUOUS_TURN` between two samples is warned about once.

A frame at a sample time is that sample, exactly.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from ..errors import GeomechInputError, GeomechWarning

__all__ = ["AMBIGUOUS_TURN", "MAX_FRAMES", "configurations", "sample_times", "samples"]

#: most replay frames (keyframes per animated object) written; a longer or faster replay is
#: resampled at a lower fps (with a GeomechWarning). Each frame costs about 100 bytes per drawn
#: geometry object, so 20,000 frames of TIAGo's 65 visuals are ~170 MB of HTML at most.
MAX_FRAMES = 20_000
#: rotation (rad) of one joint between two samples beyond which a replay without increments
#: warns: a quarter turn. Past it a sampled turn of ``d`` is too easily one of ``d - 2 pi``.
AMBIGUOUS_TURN = np.pi / 2
# Tolerance on |unit complex number| - 1 and |quaternion| - 1 of trajectory.q (pin.isNormalized),
# and on the mismatch |difference(integrate(q[k], increments[k]), q[k + 1])| / (1 + |increments[k]|).
_NORMALIZED_TOL = 1e-6
# Rotational velocity coordinates of each Lie-group joint (offsets in its nv block).
_ROTATIONS = {"JointModelPlanar": slice(2, 3), "JointModelSpherical": slice(0, 3), "JointModelFreeFlyer": slice(3, 6)}


def _numbers(trajectory, name, shape_text):
    try:
        return np.asarray(getattr(trajectory, name), dtype=float)
    except AttributeError as exc:
        raise GeomechInputError(
            f"trajectory must have arrays trajectory.t (N+1,) and trajectory.q (N+1, nq): {exc}"
        ) from None
    except (TypeError, ValueError) as exc:
        raise GeomechInputError(f"trajectory.{name} must be a numeric array {shape_text}: {exc}") from None


def samples(model, trajectory):
    """``(t, q, increments)`` of ``trajectory`` checked against ``model``: ``t`` ``(N+1,)``
    strictly increasing, ``q`` ``(N+1, nq)`` finite and normalised, ``increments`` ``(N, nv)``
    or None (``trajectory.increments`` absent or None). Raises GeomechInputError naming what
    is wrong."""
    t = _numbers(trajectory, "t", "(N+1,)")
    q = _numbers(trajectory, "q", "(N+1, nq)")
    if t.ndim != 1:
        raise GeomechInputError(f"trajectory.t must have shape (N+1,), got {t.shape}")
    if t.size < 1:
        raise GeomechInputError("trajectory has no samples: trajectory.t is empty (need >= 1)")
    if q.ndim != 2 or q.shape[0] != t.size:
        raise GeomechInputError(
            f"trajectory.q must have shape (N+1, nq) = ({t.size}, {model.nq}) to match trajectory.t, got {q.shape}"
        )
    if q.shape[1] != model.nq:
        raise GeomechInputError(f"trajectory.q has {q.shape[1]} columns but model '{model.name}' has nq = {model.nq}")
    if not np.all(np.isfinite(t)):
        raise GeomechInputError("trajectory.t contains non-finite values (nan or inf)")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise GeomechInputError(f"trajectory.t must be strictly increasing; t[{k}] = {t[k]} >= t[{k + 1}] = {t[k + 1]}")
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        raise GeomechInputError(
            f"trajectory.q contains non-finite values (first at sample {bad[0]}, coordinate {bad[1]}: {q[tuple(bad)]})"
        )
    q = _normalized(model, q)
    if getattr(trajectory, "increments", None) is None:
        return t, q, None
    return t, q, _increments(model, q, _numbers(trajectory, "increments", "(N, nv)"))


def _joint_of(model, c, idx, sizes):
    """The joint whose block of coordinates (``idx``, ``sizes``: idx_qs / nqs or idx_vs / nvs)
    holds coordinate ``c``."""
    return next(j for j in range(1, model.njoints) if idx[j] <= c < idx[j] + sizes[j])


def _normalized(model, q):
    """``q`` (N+1, nq) with each sample normalised by Pinocchio, or GeomechInputError.

    A sample whose unit complex numbers / quaternions are off by more than ``_NORMALIZED_TOL``
    is refused (naming the sample and its joint); smaller round-off is normalised away. Joints
    on vector spaces are left as they are (Pinocchio knows which joints are which).
    """
    out = q.copy()
    for k, qk in enumerate(q):
        if not pin.isNormalized(model, qk, _NORMALIZED_TOL):
            fixed = pin.normalize(model, qk)
            j = _joint_of(model, int(np.argmax(np.abs(fixed - qk))), model.idx_qs, model.nqs)
            a, b = model.idx_qs[j], model.idx_qs[j] + model.nqs[j]
            raise GeomechInputError(
                f"trajectory.q[{k}] is not a normalised Pinocchio configuration of model "
                f"'{model.name}': joint '{model.names[j]}' ({model.joints[j].shortname()}) has "
                f"q[{a}:{b}] = {qk[a:b].tolist()}; continuous joints and planar roots take a unit (cos, sin), "
                "spherical / free-flyer joints a unit quaternion (build q with system.configuration or "
                "pinocchio.normalize)"
            )
        out[k] = pin.normalize(model, qk)
    return out


def _increments(model, q, w):
    """``w`` (N, nv) checked: finite, and ``integrate(q[k], w[k]) = q[k + 1]``."""
    steps = q.shape[0] - 1
    if w.shape != (steps, model.nv):
        raise GeomechInputError(
            f"trajectory.increments must have shape (N, nv) = ({steps}, {model.nv}) "
            f"(one velocity-sized increment per step), got {w.shape}"
        )
    if not np.all(np.isfinite(w)):
        k = int(np.argwhere(~np.isfinite(w))[0][0])
        raise GeomechInputError(f"trajectory.increments[{k}] contains non-finite values: {w[k].tolist()}")
    for k in range(steps):
        miss = pin.difference(model, pin.integrate(model, q[k], w[k]), q[k + 1])
        if np.abs(miss).max() > _NORMALIZED_TOL * (1.0 + np.abs(w[k]).max()):
            raise GeomechInputError(
                f"trajectory.increments[{k}] does not lead from q[{k}] to q[{k + 1}]: integrate(q[{k}], "
                f"increments[{k}]) misses q[{k + 1}] by {np.abs(miss).max():.3g}; increments[k] must be the "
                "step's increment, q[k+1] = pinocchio.integrate(model, q[k], increments[k]) (or leave it None)"
            )
    return w


def _rotations(model):
    """[(joint index, slice of its rotational velocity coordinates)] of the Lie-group joints."""
    out = []
    for j in range(1, model.njoints):
        if model.nqs[j] == model.nvs[j]:
            continue  # R^n (revolute angles are unwrapped numbers: interpolated as they are)
        part = _ROTATIONS.get(model.joints[j].shortname(), slice(0, model.nvs[j]))
        out.append((j, slice(model.idx_vs[j] + part.start, model.idx_vs[j] + part.stop)))
    return out


def _warn_ambiguous_turns(model, t, q):
    """One GeomechWarning if a joint rotates by more than AMBIGUOUS_TURN between two samples."""
    rotations = _rotations(model)
    if not rotations or t.size < 2:
        return
    turns = np.zeros((t.size - 1, len(rotations)))
    for k in range(t.size - 1):
        d = pin.difference(model, q[k], q[k + 1])
        turns[k] = [np.linalg.norm(d[part]) for _, part in rotations]
    over = turns > AMBIGUOUS_TURN
    if not over.any():
        return
    k, i = np.unravel_index(int(np.argmax(turns)), turns.shape)
    warnings.warn(
        f"replay_html: joint '{model.names[rotations[i][0]]}' turns by {turns[k, i]:.3g} rad between samples "
        f"{k} and {k + 1} (t = {t[k]:g} and {t[k + 1]:g}; {int(over.any(axis=1).sum())} of {t.size - 1} sample "
        f"pairs turn a joint by more than {AMBIGUOUS_TURN:.3g} rad). The trajectory has no increments, so the "
        "replay turns the shorter way round between samples, which is wrong if a joint turned by more than "
        "pi: give trajectory.increments ((N, nv), q[k+1] = integrate(q[k], increments[k])) or sample more "
        "densely",
        GeomechWarning,
        stacklevel=3,
    )


def _frame_count(t, fps):
    """Number of replay frames :func:`sample_times` gives (a float, inf if it overflows)."""
    last = float(t[-1] - t[0]) * fps
    if not np.isfinite(last):
        return float("inf")
    whole = np.floor(last + 1e-9)
    return whole + 1 + (1 if last - whole > 1e-6 else 0)


def capped_fps(t, fps):
    """``fps``, or the largest rate whose replay of ``t`` has at most :data:`MAX_FRAMES` frames."""
    if _frame_count(t, fps) <= MAX_FRAMES:
        return fps
    return (MAX_FRAMES - 1) / float(t[-1] - t[0])


def sample_times(t, fps):
    """Replay times for sample times ``t`` (N+1,) at ``fps`` frames per second.

    Returns ``(times, frames)``, both ``(K,)``: ``times = t[0] + frames / fps`` with
    ``frames = 0, 1, ..., floor((t[-1] - t[0]) * fps)`` and, if that does not reach ``t[-1]``, a
    last fractional frame ``(t[-1] - t[0]) * fps`` (so the replay ends at ``t[-1]``).
    ``K = 1`` for a single sample. Raises GeomechInputError if ``K > MAX_FRAMES``.
    """
    t = np.asarray(t, dtype=float)
    count = _frame_count(t, fps)
    if count > MAX_FRAMES:
        raise GeomechInputError(
            f"fps = {fps!r} over {float(t[-1] - t[0])} s gives {count:.6g} replay frames, more "
            f"than MAX_FRAMES = {MAX_FRAMES}; use fps <= {(MAX_FRAMES - 1) / float(t[-1] - t[0])}"
        )
    last = float(t[-1] - t[0]) * fps
    frames = np.arange(int(np.floor(last + 1e-9)) + 1, dtype=float)
    if last - frames[-1] > 1e-6:
        frames = np.append(frames, last)
    times = np.minimum(t[0] + frames / fps, t[-1])
    return times, frames


def configurations(model, t, q, times, increments=None):
    """q (K, nq) at ``times`` (K,): ``integrate(q[k], s w[k])`` between the bracketing samples
    (module docstring); ``increments`` (N, nv) or None (then the shorter way, with a warning
    for turns of more than AMBIGUOUS_TURN)."""
    if t.size == 1:
        return np.repeat(q, times.size, axis=0)
    if increments is None:
        _warn_ambiguous_turns(model, t, q)
    i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 2)
    s = (times - t[i]) / (t[i + 1] - t[i])
    out = np.empty((times.size, q.shape[1]))
    for k, (ik, sk) in enumerate(zip(i, s)):
        if sk <= 0.0:
            out[k] = q[ik]
        elif sk >= 1.0:
            out[k] = q[ik + 1]
        elif increments is None:
            out[k] = pin.interpolate(model, q[ik], q[ik + 1], float(sk))
        else:
            out[k] = pin.integrate(model, q[ik], float(sk) * increments[ik])
    return out
