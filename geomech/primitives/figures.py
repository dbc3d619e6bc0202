"""The library's figures: every primitive, and one start heading against the arc-and-line paths."""

from __future__ import annotations

import numpy as np

from ..io import write_with
from .lattice import wrap
from .reference import arc_and_line, arc_line_effort

__all__ = ["write_figures"]


def write_figures(doc, problem, place) -> list:
    """Write ``all_trajectories.png`` and ``heading_S_geomech_vs_arc_and_line.png`` (S = 1 with 16
    headings or more, else 0) to ``place(name)`` (e.g. :meth:`geomech.io.OutputFolder.file`);
    returns their paths. matplotlib's Agg canvas, no pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    meta = doc["lattice_metadata"]
    n, res = meta["num_of_headings"], meta["grid_resolution"]
    H = meta["heading_angles"]
    written = []
    fig = Figure(figsize=(8, 8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = [f"C{c % 10}" for c in range(n)]
    for p in doc["primitives"]:
        P = np.array([[0.0, 0.0, H[p["start_angle_index"]]]] + p["poses"])
        ax.plot(P[:, 0], P[:, 1], "-", lw=0.9, color=colours[p["start_angle_index"]])
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{doc['geomech']['model']['name']}: {meta['number_of_trajectories']} primitives, "
        f"{n} headings, {res:g} m grid (colour: start heading)"
    )
    written.append(write_with(place("all_trajectories.png"), lambda f: fig.savefig(f, format="png", dpi=100)))

    start = 1 if n >= 16 else 0
    chosen = [p for p in doc["primitives"] if p["start_angle_index"] == start and p["trajectory_length"] > 0]
    fig = Figure(figsize=(15, 5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_path, ax_k, ax_u = fig.subplots(1, 3)
    speed = doc["geomech"]["settings"]["boundary"].get("speed", 0.0)
    for c, p in enumerate(chosen):
        colour = f"C{c % 10}"
        P = np.array([[0.0, 0.0, H[start]]] + p["poses"])
        P[:, 2] = np.unwrap(P[:, 2])
        ax_path.plot(P[:, 0], P[:, 1], "-", color=colour, lw=1.5)
        g = p["geomech"]
        if g["curvature"]["s"]:
            ax_k.plot(
                np.array(g["curvature"]["s"]) / p["trajectory_length"],
                g["curvature"]["kappa"],
                "-",
                color=colour,
                lw=1.5,
            )
        tc, uc = np.array(g["controls"]["t"]), np.linalg.norm(np.array(g["controls"]["u"]), axis=1)
        ax_u.semilogy(tc / g["duration"], np.maximum(uc, 1e-6), "-", color=colour, lw=1.5)
        end = (p["poses"][-1][0], p["poses"][-1][1], H[start] + wrap(H[p["end_angle_index"]] - H[start]))
        ref = arc_and_line(H[start], end, res)
        if ref is None:
            continue
        Pr, kr = ref
        ax_path.plot(Pr[:, 0], Pr[:, 1], "--", color=colour, lw=1.0)
        sr = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(Pr[:, 0]), np.diff(Pr[:, 1])))])
        ax_k.plot(sr / sr[-1], kr, "--", color=colour, lw=1.0)
        effort = arc_line_effort(problem, H[start], end, g["duration"], speed)
        if effort is not None:
            ax_u.semilogy(effort[0] / g["duration"], np.maximum(effort[1], 1e-6), "--", color=colour, lw=1.0)
    ax_path.set_aspect("equal")
    ax_path.set_title(f"from heading {start} ({H[start]:.3f} rad): geomech (solid), arc+line (dashed)")
    ax_path.set_xlabel("x (m)")
    ax_path.set_ylabel("y (m)")
    ax_k.set_xlabel("s / length")
    ax_k.set_ylabel("curvature d yaw / ds (1/m)")
    ax_k.set_title("curvature: smooth against piecewise constant")
    ax_u.set_xlabel("t / T")
    ax_u.set_ylabel("|u| (effort)")
    ax_u.set_title("effort |u|: spikes at the curvature jumps")
    for a in (ax_path, ax_k, ax_u):
        a.grid(True, alpha=0.3)
    name = f"heading_{start}_geomech_vs_arc_and_line.png"
    written.append(write_with(place(name), lambda f: fig.savefig(f, format="png", dpi=100)))
    return written
