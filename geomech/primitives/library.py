"""Building a library: :func:`generate`, from the config to the document."""

from __future__ import annotations

import math

from ..errors import GeomechInputError
from .config import load_config
from .lattice import candidates, heading_angles, wrap
from .nav2 import document
from .post import primitive_entry, prune
from .solve import neighbours, run_solves
from .symmetry import mirror_check, orbits
from .worker import worker_problem

__all__ = ["generate", "within_turning_radius"]


def within_turning_radius(settings, keys) -> list:
    """The candidates whose circular arc (chord ``d``, heading change ``D``: radius
    ``d / (2 sin(|D| / 2))``) is at least the config's ``turning_radius`` (all of them without
    one; turns in place are the planner's own kind and stay). A tighter arc cannot meet the bound;
    the solve then checks the whole path against it."""
    R = settings.get("turning_radius")
    if R is None:
        return keys
    H = heading_angles(settings["num_of_headings"])
    res = settings["grid_resolution"]
    out = []
    for key in keys:
        s, i, j, e = key
        D = abs(wrap(H[e] - H[s]))
        if (i, j) == (0, 0) or D < 1e-12 or res * math.hypot(i, j) / (2 * math.sin(D / 2)) >= R * (1 - 1e-12):
            out.append(key)
    return out


def generate(config, client=None, *, progress=None, stage=None) -> dict:
    """Build a primitive library: the contents of Nav2's ``output.json`` (a dict).

    Parameters
    ----------
    config : dict or path of a TOML file (see :func:`load_config`).
    client : a ``distributed.Client`` (each solve a task) or None (in-process, the same tasks in
        the same order: the same numbers).
    progress : optional callable ``(solves_done, solves_total)``, called with 0 at the start.
    stage : optional callable ``(done, total)``: the start headings whose candidates are
        enumerated (before the solves).

    Raises GeomechInputError for bad input (before any solve: the config, the lattice's size, a
    model without a planar base or that cannot turn) and SolverError if a start heading is left
    without any primitive (every solve from it failed) or the headings are not connected.
    """
    settings = load_config(config)
    problem = worker_problem(settings)
    n = settings["num_of_headings"]
    in_place = settings["boundary"]["velocity"] == "rest" and problem.can_turn_in_place()
    if settings["motion_model"] == "diff" and not in_place:
        raise GeomechInputError(
            f"motion_model: \"diff\" turns in place, and '{problem.system.name}' cannot (no velocity "
            'in D turns its base without moving it); use "ackermann" or "auto"'
        )
    in_place = in_place and settings["motion_model"] != "ackermann"
    keys = within_turning_radius(settings, candidates(settings, turn_in_place=in_place, progress=stage))
    if problem.limited:  # the reflection is checked on the Hamiltonian flow, which the direct method has not
        symmetric, note = False, "solved under limits by the direct method: every first-quadrant primitive solved"
    else:
        symmetric, note = mirror_check(problem, keys)
    reps, origin = orbits(keys, n, symmetric)
    order, parent = neighbours(reps)
    if not settings["warm_start"]:
        parent = dict.fromkeys(order)
    results = run_solves(settings, order, parent, client, progress)

    entries, failed, failed_images = {}, [], []
    for key in keys:
        rep = origin[key][0]
        data = results[rep]
        entry, missed = primitive_entry(problem, key, data, origin[key]) if data["success"] else (None, None)
        if entry is not None:
            entries[key] = entry
        elif rep == key:
            failed.append(
                {
                    "key": list(key),
                    "message": data["message"] if missed is None else f"FAILED: {missed}",
                    "residual": data["residual"],
                }
            )
        else:
            failed_images.append(list(key))
    failed_images.sort()
    kept, dropped = prune(entries, n, settings["prune_factor"], settings["prune_by"])
    return document(
        settings,
        problem,
        entries,
        kept,
        dropped,
        failed,
        failed_images,
        {
            "candidates": len(keys),
            "solves": len(order),
            "mirror": note,
            "warm_starts": sum(1 for d in results.values() if d["start"] == "warm"),
        },
    )
