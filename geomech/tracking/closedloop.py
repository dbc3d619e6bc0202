"""Closed-loop runs: a controller on a plant that differs from its model, and what the run shows.

:func:`closed_loop` runs :func:`geomech.simulate` on the plant with the controller as its input
law, the controller seeing the plant's state through a sensor with seeded noise (the configuration
moved on the group, ``q (+) n_q``, the velocity ``v + n_v``), and the plant's extra inputs (a push:
a :class:`~geomech.actuators.FrameForce` the controller's model does not have) given by a
``disturbance(t)``. The plant's configuration space must be the model's (the same joints); its
masses, wheel radii and actuators may differ. :class:`TrackingReport` holds the run, the tracking
error along it against the reference, the worst bound violation of the plant, the controller's
time per call (median, 99th percentile, maximum; wall clock and CPU) and its missed budgets,
and the machine's load while it ran.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import GeomechInputError
from ..simulate import simulate
from ..system import NonholonomicSystem
from .reference import as_reference
from .weights import tracked_velocities

__all__ = ["closed_loop", "push", "TrackingReport"]


def push(at, duration, force):
    """A rectangular pulse ``disturbance(t)``: ``force`` (a number or an array, the plant's extra
    inputs) for ``at <= t < at + duration``, zero otherwise."""
    force = np.atleast_1d(np.asarray(force, float))
    if not (np.isfinite(at) and np.isfinite(duration) and duration > 0 and np.all(np.isfinite(force))):
        raise GeomechInputError(
            f"push needs a finite time, a duration > 0 and a finite force, got ({at!r}, {duration!r}, {force!r})"
        )

    def disturbance(t):
        return force if at - 1e-12 <= t < at + duration - 1e-12 else np.zeros_like(force)

    return disturbance


@dataclass
class TrackingReport:
    """A closed-loop run (:func:`closed_loop`): the plant's ``trajectory``, the reference's
    configurations at its times ``q_ref`` ``(M+1, nq)``, ``configuration_error`` ``(M+1,)`` (the
    inf-norm of the tracked chart error ``chart_qref(q)``), for a planar base ``position_error``
    (m) and ``heading_error`` (rad) ``(M+1,)``, ``bound_violation`` (the plant's worst, in its
    units; 0 if none) with ``violations`` (descriptions), the controller's ``statistics`` summary
    (:meth:`~geomech.tracking.mpc.ControllerStatistics.summary`, or None) and ``load`` (the 1, 5
    and 15 minute load averages after the run)."""

    trajectory: object
    q_ref: np.ndarray
    configuration_error: np.ndarray
    position_error: np.ndarray | None
    heading_error: np.ndarray | None
    bound_violation: float
    violations: list
    statistics: dict | None
    load: tuple
    controller_statistics: object = field(default=None, repr=False)

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t

    @property
    def final(self) -> dict:
        """The errors at the run's end."""
        out = {"configuration": float(self.configuration_error[-1])}
        if self.position_error is not None:
            out.update(position=float(self.position_error[-1]), heading=float(self.heading_error[-1]))
        return out

    def figure(self, path, title="closed-loop tracking"):
        """Write a figure of the tracking error and the controller's time per call against time
        (matplotlib, imported here) to ``path``; returns the path."""
        from ..viz.figures import tracking_figure

        return tracking_figure(path, self, title)


def _sensor(system, noise, rng):
    if noise is None:
        return lambda q, v: (q, v)
    try:
        sigma_q, sigma_v = (np.broadcast_to(np.asarray(s, float), (system.nv,)) for s in noise)
    except (TypeError, ValueError):
        raise GeomechInputError(
            f"noise must be None or (sigma_q, sigma_v), each a number or {system.nv} numbers "
            f"(standard deviations in the velocity coordinates), got {noise!r}"
        ) from None
    if not (
        np.all(np.isfinite(sigma_q)) and np.all(np.isfinite(sigma_v)) and np.all(sigma_q >= 0) and np.all(sigma_v >= 0)
    ):
        raise GeomechInputError(f"noise must be finite standard deviations >= 0, got {noise!r}")

    def measure(q, v):
        return system.integrate(q, sigma_q * rng.standard_normal(system.nv)), v + sigma_v * rng.standard_normal(
            system.nv
        )

    return measure


def closed_loop(
    plant,
    controller,
    q0,
    v0=None,
    T=None,
    h=None,
    *,
    reference=None,
    noise=None,
    disturbance=None,
    seed=0,
    method="midpoint",
) -> TrackingReport:
    """Run ``controller`` (a callable ``(t, q, v) -> u``: a :class:`~geomech.tracking.mpc.MPC`,
    an :class:`~geomech.tracking.riccati.LQR`) on ``plant`` from ``(q0, v0)`` over ``[0, T]`` with
    the step ``h`` (default the controller's), and report it against ``reference`` (default the
    controller's).

    ``noise``: None or ``(sigma_q, sigma_v)``, the sensor's standard deviations (numbers or
    ``(nv,)``), seeded by ``seed``. ``disturbance``: None or ``disturbance(t) -> (plant.m - m,)``,
    the plant's inputs beyond the controller's (:func:`push`). ``method``: the plant's integrator.
    """
    if not isinstance(plant, NonholonomicSystem):
        raise GeomechInputError(f"plant must be a NonholonomicSystem, got {type(plant).__name__}")
    if not callable(controller):
        raise GeomechInputError(f"controller must be a callable (t, q, v) -> u, got {type(controller).__name__}")
    model = getattr(controller, "system", None)
    if model is not None and (model.nq, model.nv) != (plant.nq, plant.nv):
        raise GeomechInputError(
            f"the plant '{plant.name}' (nq = {plant.nq}, nv = {plant.nv}) and the controller's "
            f"model '{model.name}' (nq = {model.nq}, nv = {model.nv}) have different joints"
        )
    ref = reference if reference is not None else getattr(controller, "reference", None)
    if ref is None:
        raise GeomechInputError("give the reference to report against (reference=...)")
    ref = as_reference(ref, None)
    h = h if h is not None else getattr(controller, "h", None)
    if h is None:
        raise GeomechInputError("give the step h")
    m = model.m if model is not None else plant.m
    extra = plant.m - m
    if extra < 0:
        raise GeomechInputError(f"the plant has {plant.m} inputs, fewer than the controller's {m}")
    if extra and disturbance is None:
        disturbance = lambda t: np.zeros(extra)  # noqa: E731
    if disturbance is not None and not callable(disturbance):
        raise GeomechInputError(
            f"disturbance must be None or a callable t -> (plant.m - m,) inputs, got {disturbance!r}"
        )
    rng = np.random.default_rng(seed)
    sensor = _sensor(plant, noise, rng)

    def law(t, q, v):
        u = np.asarray(controller(t, *sensor(q, v)), float)
        if extra:
            u = np.concatenate([u, np.asarray(disturbance(t), float).reshape(extra)])
        return u

    run = simulate(plant, q0, v0, T, h, method, u=law)
    return report(run, ref, controller)


def report(run, reference, controller=None) -> TrackingReport:
    """The :class:`TrackingReport` of a run of the plant against ``reference``."""
    plant = run.ocp.system
    ref = as_reference(reference, None)
    model = ref.system
    q_ref = ref.states(run.t - run.t[0] + ref.t[0])[:, : model.nq]
    errors = np.array([model.difference(a, b) for a, b in zip(q_ref, run.q)])
    if model.h:
        errors = errors @ model.chart.E_I

    tracked = tracked_velocities(model)
    if model.h:
        tracked = model.chart.E_I.T @ tracked
    configuration_error = np.abs(errors[:, tracked > 0]).max(axis=1) if np.any(tracked) else np.zeros(len(errors))
    position = heading = None
    if model.has_planar_base:
        poses = np.array([plant.pose(q) for q in run.q])
        goal = np.array([model.pose(q) for q in q_ref])
        position = np.hypot(*(poses[:, :2] - goal[:, :2]).T)
        heading = np.abs(np.angle(np.exp(1j * (poses[:, 2] - goal[:, 2]))))
    violations, worst = run.bound_violations()
    statistics = getattr(controller, "statistics", None)
    return TrackingReport(
        run,
        q_ref,
        configuration_error,
        position,
        heading,
        float(worst),
        [f"{b.describe()} exceeded by {amount:.3g}" for b, amount in violations],
        statistics.summary() if statistics is not None else None,
        os.getloadavg(),
        statistics,
    )
