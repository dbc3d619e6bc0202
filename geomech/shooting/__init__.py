r"""Single and multiple shooting for the two-point boundary value problem on ``D``.

Given the optimal control problem of a system, a start and a goal ``(q, y)`` of ``D`` and a
horizon ``T > 0``, :func:`shoot` finds the initial costates ``pi_0 = (mu, p_y)(0)`` whose discrete
Hamiltonian flow, computed by any registered integrator, reaches the goal. A failure to converge
is a :class:`ShootingResult` with ``success = False``, the best residual found and a message,
never an exception.

One job per module, in the order the data flows:

- :mod:`.problem`: :class:`BoundaryValueProblem`, the start, goal, horizon and free joints;
- :mod:`.tolerances`: the one table of shooting's tolerances and the check of ``tol``;
- :mod:`.states`: segment states in local coordinates around reference configurations (the
  group's ``(+)`` and ``difference`` are the configuration space's, :mod:`geomech.space`);
- :mod:`.seeding`: multiple shooting's segment states from a guess trajectory or solution;
- :mod:`.residual`: the residual map ``x -> (r, J)`` of single and multiple shooting and the
  trajectory of a solution;
- :mod:`.threads`: the thread pool that runs the segments of multiple shooting;
- :mod:`.solver`: Levenberg-Marquardt with deterministic perturbations;
- :mod:`.continuation`: the time scaling of costates and the continuation in the horizon;
- :mod:`.result`: :class:`ShootingResult`;
- :mod:`.driver`: :func:`shoot`, which checks its arguments and runs the above.
"""

from .driver import shoot
from .problem import BoundaryValueProblem
from .residual import FLOW_NEWTON
from .result import ShootingResult
from .tolerances import TOLERANCES

__all__ = ["BoundaryValueProblem", "ShootingResult", "shoot", "FLOW_NEWTON", "TOLERANCES"]
