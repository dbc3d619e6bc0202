"""The lattice: Nav2's headings and the candidate primitives of the first quadrant."""

from __future__ import annotations

import math

import numpy as np

from ..errors import GeomechInputError

__all__ = [
    "MAX_CANDIDATES",
    "MAX_REACH_CELLS",
    "candidate_estimate",
    "candidates",
    "check_headings",
    "check_size",
    "direction",
    "heading_angles",
    "wrap",
]

#: the farthest end position of a primitive, in cells (``reach / grid_resolution``)
MAX_REACH_CELLS = 500
#: the most candidate primitives of a library, as :func:`candidate_estimate` counts them (each is
#: a solve: the sleigh's 16-heading example has 219, 118 solves, 3 s on 2 workers)
MAX_CANDIDATES = 20_000


def check_headings(n) -> int:
    """The number of lattice headings ``n``: a multiple of 8 (else a GeomechInputError)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 8 or n % 8:
        raise GeomechInputError(
            f"num_of_headings must be a multiple of 8 (8, 16, 32, ...: the headings are atan2 "
            f"of grid offsets on a square), got {n!r}"
        )
    return n


def heading_angles(n: int) -> list[float]:
    """The ``n`` lattice headings in ``[0, 2 pi)``, increasing: ``atan2(j, i)`` of the grid
    offsets on the boundary of the square of half-side ``n / 8`` (for 16: 0, atan(1/2), pi/4,
    atan(2), pi/2, ...), so a straight primitive along a heading ends on a grid point."""
    m = check_headings(n) // 8
    points = {(i, s * m) for i in range(-m, m + 1) for s in (-1, 1)}
    points |= {(s * m, i) for i in range(-m, m + 1) for s in (-1, 1)}
    return sorted(math.atan2(j, i) % (2 * math.pi) for i, j in points)


def direction(n, index):
    """The smallest grid offset ``(i, j)`` along heading ``index`` (gcd 1)."""
    m = n // 8
    points = [(i, s * m) for i in range(-m, m + 1) for s in (-1, 1)] + [
        (s * m, i) for i in range(-m, m + 1) for s in (-1, 1)
    ]
    angle = heading_angles(n)[index]
    i, j = next(p for p in points if abs((math.atan2(p[1], p[0]) - angle + math.pi) % (2 * math.pi) - math.pi) < 1e-12)
    g = math.gcd(i, j)
    return i // g, j // g


def wrap(a):
    """``a`` wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def candidate_estimate(settings) -> float:
    """About how many candidates :func:`candidates` gives, from the sizes alone: per start heading
    ``R`` on the straight ray and, for the ``~ n max_turn / pi`` end headings that turn by ``D``,
    the ``|D| R^2 / 4`` positions of the band (``R = reach / grid_resolution`` cells), so
    ``n/4 (R + n max_turn^2 R^2 / (8 pi))``."""
    n, mt = settings["num_of_headings"], settings["max_turn"]
    R = settings["reach"] / settings["grid_resolution"]
    return n / 4 * (R + n * mt**2 * R**2 / (8 * math.pi))


def check_size(settings):
    """Refuse, before any work, a lattice too large to enumerate or to solve: a reach of more than
    :data:`MAX_REACH_CELLS` cells, or about more than :data:`MAX_CANDIDATES` candidates
    (:func:`candidate_estimate`); GeomechInputError naming the sizes."""
    reach, res, n = settings["reach"], settings["grid_resolution"], settings["num_of_headings"]
    R = reach / res
    if not (math.isfinite(R) and R <= MAX_REACH_CELLS):
        raise GeomechInputError(
            f"reach: {reach:g} m is {R:.3g} cells of {res:g} m; a lattice primitive reaches at most "
            f"{MAX_REACH_CELLS} cells (geomech.primitives.lattice.MAX_REACH_CELLS; planners use 5-20): use a "
            "shorter reach or a coarser grid"
        )
    count = candidate_estimate(settings)
    if count > MAX_CANDIDATES:
        raise GeomechInputError(
            f"config: the lattice would have about {count:.3g} candidate primitives ({n // 4} start headings, end "
            f"headings within max_turn = {settings['max_turn']:.3g}, end positions within {R:.3g} cells), more than "
            f"{MAX_CANDIDATES:,} (geomech.primitives.lattice.MAX_CANDIDATES; each one a solve): use fewer headings, "
            "a shorter reach, a coarser grid or a smaller max_turn"
        )


def candidates(settings, turn_in_place: bool = False, progress=None) -> list[tuple]:
    """The candidate primitives of the first quadrant: keys ``(s, i, j, e)`` (start heading
    index ``s < n/4``, end position ``(i, j)`` in cells, end heading index ``e``), in the order
    of ``s``, ``e``, ``i``, ``j``.

    For a heading change ``D = wrap(theta_e - theta_s)`` with ``|D| <= max_turn``, the end
    positions within the reach (``1 <= |(i, j)| <= reach / res`` cells) whose chord direction
    ``phi`` (relative to the start heading) lies within ``|D| / 4`` of the bisector ``D / 2``
    (a circular arc has ``phi = D / 2`` exactly); for ``D = 0`` the grid points on the ray.
    With ``turn_in_place``, the turns by one heading either way at the origin. The rule is
    symmetric under the reflection, so the set is mapped to itself by the lattice symmetries.
    The sizes are checked first (:func:`check_size`); ``progress(done, total)``, if given, is
    called with the start headings enumerated.
    """
    check_size(settings)
    n, res = settings["num_of_headings"], settings["grid_resolution"]
    H = heading_angles(n)
    R = settings["reach"] / res
    Ri = int(math.floor(R + 1e-9))
    ci, cj = (a.ravel() for a in np.meshgrid(np.arange(-Ri, Ri + 1), np.arange(-Ri, Ri + 1), indexing="ij"))
    r = np.hypot(ci, cj)
    inside = (r >= 1 - 1e-9) & (r <= R + 1e-9)
    ci, cj, r = ci[inside], cj[inside], r[inside]  # the cells within the reach, i then j increasing
    angle = np.arctan2(cj, ci)
    out = []
    starts = n // 4
    if progress:
        progress(0, starts)
    for s in range(starts):
        phi = (angle - H[s] + math.pi) % (2 * math.pi) - math.pi  # wrap(atan2(j, i) - theta_s)
        for e in range(n):
            D = wrap(H[e] - H[s])
            if abs(D) > settings["max_turn"] + 1e-9:
                continue
            if abs(D) < 1e-12:
                ok = (np.abs(r * np.sin(phi)) < 1e-9) & (np.cos(phi) > 0)
            else:
                ok = np.abs(phi - D / 2) <= abs(D) / 4 + 1e-9
            out += [(s, int(i), int(j), e) for i, j in zip(ci[ok], cj[ok])]
        if turn_in_place:
            out += [(s, 0, 0, (s + 1) % n), (s, 0, 0, (s - 1) % n)]
        if progress:
            progress(s + 1, starts)
    return out
