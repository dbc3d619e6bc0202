"""The lattice: Nav2's headings and the candidate primitives of the first quadrant."""

from __future__ import annotations

import math

from ..errors import GeomechInputError

__all__ = ["candidates", "check_headings", "direction", "heading_angles", "wrap"]


def check_headings(n) -> int:
    """The number of lattice headings ``n``: a multiple of 8 (else a GeomechInputError)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 8 or n % 8:
        raise GeomechInputError(f"num_of_headings must be a multiple of 8 (8, 16, 32, ...: the headings are atan2 "
                                f"of grid offsets on a square), got {n!r}")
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
    points = [(i, s * m) for i in range(-m, m + 1) for s in (-1, 1)] + \
             [(s * m, i) for i in range(-m, m + 1) for s in (-1, 1)]
    angle = heading_angles(n)[index]
    i, j = next(p for p in points if abs((math.atan2(p[1], p[0]) - angle + math.pi) % (2 * math.pi) - math.pi) < 1e-12)
    g = math.gcd(i, j)
    return i // g, j // g


def wrap(a):
    """``a`` wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def candidates(settings, turn_in_place: bool = False) -> list[tuple]:
    """The candidate primitives of the first quadrant: keys ``(s, i, j, e)`` (start heading
    index ``s < n/4``, end position ``(i, j)`` in cells, end heading index ``e``).

    For a heading change ``D = wrap(theta_e - theta_s)`` with ``|D| <= max_turn``, the end
    positions within the reach (``1 <= |(i, j)| <= reach / res`` cells) whose chord direction
    ``phi`` (relative to the start heading) lies within ``|D| / 4`` of the bisector ``D / 2``
    (a circular arc has ``phi = D / 2`` exactly); for ``D = 0`` the grid points on the ray.
    With ``turn_in_place``, the turns by one heading either way at the origin. The rule is
    symmetric under the reflection, so the set is mapped to itself by the lattice symmetries.
    """
    n, res = settings["num_of_headings"], settings["grid_resolution"]
    H = heading_angles(n)
    R = settings["reach"] / res
    Ri = int(math.floor(R + 1e-9))
    out = []
    for s in range(n // 4):
        for e in range(n):
            D = wrap(H[e] - H[s])
            if abs(D) > settings["max_turn"] + 1e-9:
                continue
            for i in range(-Ri, Ri + 1):
                for j in range(-Ri, Ri + 1):
                    r = math.hypot(i, j)
                    if r < 1 - 1e-9 or r > R + 1e-9:
                        continue
                    phi = wrap(math.atan2(j, i) - H[s])
                    if abs(D) < 1e-12:
                        ok = abs(r * math.sin(phi)) < 1e-9 and math.cos(phi) > 0
                    else:
                        ok = abs(phi - D / 2) <= abs(D) / 4 + 1e-9
                    if ok:
                        out.append((s, i, j, e))
        if turn_in_place:
            out += [(s, 0, 0, (s + 1) % n), (s, 0, 0, (s - 1) % n)]
    return out
