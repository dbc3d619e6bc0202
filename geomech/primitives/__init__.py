r"""Motion-primitive libraries for state-lattice planners (Nav2's Smac Lattice format).

Every primitive is a solved two-point optimal control problem: from the lattice origin at a
lattice heading to a lattice pose ``(i res, j res, heading e)``, by :func:`geomech.shoot`.
The solves run as tasks on dask.distributed (or in-process); the library is pruned to a
near-minimal set and written as the planner's ``output.json``. The format, the choices and the
rules are in ``docs/primitives.md``; the config file is described in :func:`load_config`; the
command line is ``geomech primitives`` (:mod:`geomech.cli`).

The flow of :func:`generate`, one module per step:

1. the config (:mod:`.config`, :func:`load_config`);
2. candidates (:mod:`.lattice`, :func:`candidates`): for each start heading of the first
   quadrant, the end poses on the lattice within the reach whose chord lies near the bisector of
   the start and end headings (and, at rest, the turns in place by one heading);
3. symmetry (:mod:`.symmetry`): the rotations by ``pi/2`` (always, for a planar base) and, if
   the model is left-right symmetric (checked numerically on one solved maneuver,
   :func:`~.symmetry.mirror_check`), the reflection; one representative per orbit is solved, the
   others are its rotated or mirrored image;
4. the solves (:mod:`.worker`: the model and one primitive's solve in each process;
   :mod:`.solve`: the tasks, in-process or on dask): a representative's task receives the result
   of its neighbour (same start and end heading, the nearest end position solved before it) and
   starts from its costates (unless ``warm_start = false``), then, if that fails, from
   ``p0 = 0`` with shooting's perturbations and continuation in ``T``;
5. the file entries and pruning (:mod:`.post`, :func:`prune`), the file (:mod:`.nav2`,
   :func:`document`, :func:`write`), the figures (:mod:`.figures`) with the arc-and-line
   reference (:mod:`.reference`, :func:`arc_and_line`).
"""

from .config import load_config
from .lattice import candidates, heading_angles
from .library import generate
from .nav2 import FORMAT_VERSION, document, write
from .post import prune
from .reference import arc_and_line
from .solve import connect
from .worker import BUILDS

__all__ = [
    "generate",
    "load_config",
    "heading_angles",
    "candidates",
    "prune",
    "document",
    "write",
    "arc_and_line",
    "connect",
    "FORMAT_VERSION",
    "BUILDS",
]

#: names that moved to geomech.cli (the command line's parts): still found here, with a DeprecationWarning
_MOVED = {"configure_parser": "configure_primitives_parser", "cmd_primitives": "cmd_primitives"}


def __getattr__(name):
    if name in _MOVED:
        import warnings

        from .. import cli

        warnings.warn(
            f"geomech.primitives.{name} is deprecated: the command line's parts live in geomech.cli "
            f"(geomech.cli.{_MOVED[name]}); the old name works until the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(cli, _MOVED[name])
    raise AttributeError(f"module 'geomech.primitives' has no attribute {name!r}")
