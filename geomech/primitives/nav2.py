"""The library as Nav2's ``output.json`` (the Smac Lattice planner's format) and writing it."""

from __future__ import annotations

import datetime
import json
import math
from pathlib import Path

import numpy as np

from ..errors import SolverError
from ..io import OutputFolder, write_json
from .figures import write_figures
from .lattice import heading_angles
from .symmetry import rotate, transform
from .worker import worker_problem

__all__ = ["FORMAT_VERSION", "document", "unreachable_headings", "write", "write_into"]

#: the ``version`` field of the output file (Nav2's lattice generator writes 1.0)
FORMAT_VERSION = 1.0


def unreachable_headings(n, edges) -> list[int]:
    """The headings not connected both ways with heading 0 by chains of primitives (``edges``: the
    ``(start, end)`` heading pairs of the primitives): empty exactly when the lattice is strongly
    connected, every heading reachable from every other (heading 0 reaches all, and all reach it)."""

    def reached(pairs):
        out = {a: [] for a in range(n)}
        for a, b in pairs:
            out[a].append(b)
        seen, frontier = {0}, [0]
        while frontier:
            for b in out[frontier.pop()]:
                if b not in seen:
                    seen.add(b)
                    frontier.append(b)
        return seen

    both = reached(edges) & reached([(b, a) for a, b in edges])
    return sorted(set(range(n)) - both)


def document(settings, problem, entries, kept, dropped, failed, failed_images, info) -> dict:
    """The output file's dict: the kept first-quadrant primitives and their rotations into the
    other quadrants, ordered by start heading (the planner groups them so), ids in that order."""
    from .. import __version__

    n = settings["num_of_headings"]
    H = heading_angles(n)
    rows = []
    for key in kept:
        for r in range(4):
            entry = json.loads(json.dumps(entries[key]))
            if r:
                P = transform(np.array(entry["poses"]), r, False)
                P[:, 2] = np.mod(P[:, 2], 2 * math.pi)
                P[np.isclose(P[:, 2], 2 * math.pi), 2] = 0.0
                s, i, j, e = rotate(key, n, r)
                lattice = (i * settings["grid_resolution"], j * settings["grid_resolution"], H[e])
                if np.abs(P[-1] - lattice).max() > 1e-9:  # the source's last pose is its lattice pose
                    raise SolverError(
                        f"the rotation of primitive {list(key)} ends at {P[-1].tolist()}, not on the "
                        f"lattice pose {list(lattice)} (a bug in geomech)"
                    )
                P[-1] = lattice  # the rotation's round-off (the yaw's + pi/2 and mod 2 pi) only
                entry["poses"] = P.tolist()
                entry["start_angle_index"], entry["end_angle_index"] = s, e
                entry["geomech"]["end_cells"] = [i, j]
                if entry["geomech"]["source"] == "solved":
                    entry["geomech"]["source"] = "rotated"
            rows.append(
                ((entry["start_angle_index"], entry["end_angle_index"], tuple(entry["geomech"]["end_cells"])), entry)
            )
    rows.sort(key=lambda row: row[0])
    missing = sorted(set(range(n)) - {row[0][0] for row in rows})
    if missing:
        raise SolverError(
            f"start headings {missing} have no primitive: every solve from them failed "
            f"({len(failed)} failed solves); try a longer duration, a smaller h or a larger reach"
        )
    unreached = unreachable_headings(n, {(row[0][0], row[0][1]) for row in rows})
    if unreached:
        raise SolverError(
            f"the lattice is disconnected: no chains of primitives join heading 0 and headings "
            f"{unreached} both ways ({len(failed)} failed solves: the turning ones failed?); try a longer "
            "duration, a larger reach or max_turn"
        )
    primitives = []
    for tid, (_, entry) in enumerate(rows):
        primitives.append({"trajectory_id": tid, **entry})
    radii = [p["trajectory_radius"] for p in primitives if p["trajectory_radius"] > 0]
    in_place = any(p["trajectory_length"] == 0.0 for p in primitives)
    bound = settings.get("turning_radius")  # the bound the primitives were solved under, if any
    return {
        "version": FORMAT_VERSION,
        "date_generated": datetime.date.today().isoformat(),
        "lattice_metadata": {
            "motion_model": "diff" if in_place else "ackermann",
            "turning_radius": bound if bound is not None else (min(radii) if radii else 0.0),
            "grid_resolution": settings["grid_resolution"],
            "stopping_threshold": int(math.floor(settings["reach"] / settings["grid_resolution"] + 1e-9)),
            "num_of_headings": n,
            "heading_angles": H,
            "number_of_trajectories": len(primitives),
        },
        "primitives": primitives,
        "geomech": {
            "version": __version__,
            "model": {
                "name": problem.system.name,
                "source": settings["model"],
                "parameters": settings["parameters"],
                "nq": problem.nq,
                "nv": problem.nv,
                "k": problem.k,
            },
            "settings": settings,
            "symmetry": info["mirror"],
            "candidates": info["candidates"],
            "solves": info["solves"],
            "warm_starts": info["warm_starts"],
            "first_quadrant_kept": len(kept),
            "pruned": [{"key": list(k), "joined": [list(a), list(b)]} for k, (a, b) in sorted(dropped.items())],
            "failed": sorted(failed, key=lambda f: f["key"]),
            "failed_images": failed_images,
        },
    }


def write(doc, out_dir, figures=True) -> list[Path]:
    """Publish ``output.json`` and, with ``figures``, ``all_trajectories.png`` and
    ``heading_S_geomech_vs_arc_and_line.png`` into ``out_dir`` as a set, as every geomech command
    does (:class:`geomech.io.OutputFolder`: written into a staging folder beside ``out_dir``,
    swapped in with ``manifest.json``; a failure or an interrupt leaves ``out_dir`` as it was).
    Returns the published paths, the manifest last."""
    with OutputFolder(out_dir, "primitives") as folder:
        write_into(doc, folder, figures)
        return folder.publish()


def write_into(doc, folder, figures=True) -> None:
    """Write the library's files into an :class:`~geomech.io.OutputFolder` (not yet published)."""
    try:
        json.dumps(doc, allow_nan=False)  # the planner's JSON parser takes finite numbers only
    except ValueError:
        raise SolverError("the library holds a non-finite number (a diverged solve?); it is not written") from None
    write_json(folder.file("output.json"), doc)
    if figures:
        write_figures(doc, worker_problem(doc["geomech"]["settings"]), folder.file)
