"""Closing the loop: tracking a plan with time-varying LQR and model-predictive control on the
forced geometric integrator (:mod:`geomech.forced`), and closed-loop runs on a perturbed plant.

One job per module, in the order the data flows:

- :mod:`.reference`: a reference motion from a solution, a Trajectory or a motion primitive, and
  its samples on a controller's grid (held past its end);
- :mod:`.weights`: the tracking weights ``Q``, ``R`` (checked; defaults by Bryson's rule);
- :mod:`.stage`: the stage functions: the forced step with its exact Jacobians, the tracking
  error in the chart, the bounded quantities; their Python evaluation along a grid;
- :mod:`.riccati`: ``gm.lqr``, the time-varying LQR along the reference (the Riccati recursion);
- :mod:`.compiled`: the compiled real-time iteration (``rti.c``: the horizon's linearisation and
  its QP, solved by HPIPM);
- :mod:`.mpc`: ``gm.MPC``, the receding-horizon controller (budgets, fallback, statistics);
- :mod:`.closedloop`: closed-loop runs on a perturbed plant and their report.

The mathematics is in ``docs/tracking.md``.
"""

from .closedloop import TrackingReport, closed_loop, push
from .mpc import MPC, ControllerStatistics
from .reference import Reference, as_reference
from .riccati import LQR, lqr

__all__ = [
    "MPC",
    "lqr",
    "LQR",
    "ControllerStatistics",
    "Reference",
    "as_reference",
    "closed_loop",
    "push",
    "TrackingReport",
]
