"""Matplotlib figures of trajectories (imported only where used: matplotlib is not loaded by
``import geomech``)."""

from __future__ import annotations

import numpy as np

from ..io import atomic_path

STYLES = {
    "midpoint": dict(color="#1f77b4"),
    "projected-midpoint": dict(color="#17becf", ls="--"),
    "stormer-verlet": dict(color="#d62728"),
    "stormer-verlet-reversed": dict(color="#7f7f7f", ls=":"),
    "rk2": dict(color="#ff7f0e"),
    "rk4": dict(color="#2ca02c"),
    "gauss2": dict(color="#9467bd"),
    "gauss3": dict(color="#8c564b"),
    "triple-jump": dict(color="#e377c2"),
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _log_series(ax, values, label, start=0, **style):
    """Plot ``|values|`` against the iteration (from ``start``) on a log axis; exact zeros
    cannot be shown on a log axis and are counted in the legend instead."""
    mag = np.abs(np.asarray(values, float))
    zeros = int(np.sum(mag == 0))
    shown = np.where(mag > 0, mag, np.nan)
    if zeros:
        label = f"{label} ({zeros} exact zeros not drawn)"
    ax.semilogy(start + np.arange(mag.size), shown, lw=0.9, label=label, **style)


def series_figure(path, series, ylabel, title, xlabel="iteration k"):
    """Write a PNG with one log-scale line per ``(label, values, first_iteration)`` in ``series``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=110)
    for label, values, start in series:
        _log_series(ax, values, label, start, **STYLES.get(label, {}))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def tracking_figure(path, report, title="closed-loop tracking"):
    """Write a PNG of a closed-loop run (:class:`geomech.tracking.closedloop.TrackingReport`): the
    tracking error (position in mm and heading in degrees for a planar base, else the chart
    error) and the controller's wall-clock and CPU time per call, against time."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), dpi=110, sharex=True)
    t = report.t
    if report.position_error is not None:
        top.plot(t, 1e3 * report.position_error, lw=1.0, label="position error (mm)")
        top.plot(t, np.degrees(report.heading_error), lw=1.0, label="heading error (deg)")
    else:
        top.plot(t, report.configuration_error, lw=1.0, label="configuration error (chart, inf-norm)")
    top.set_ylabel("tracking error")
    top.set_yscale("log")
    top.grid(True, alpha=0.3)
    top.legend(fontsize=8, loc="best")
    stats = report.controller_statistics
    if stats is not None and stats.calls:
        calls = np.asarray(stats.t)
        bottom.plot(calls, 1e3 * np.asarray(stats.seconds), lw=0.8, label="wall clock")
        bottom.plot(calls, 1e3 * np.asarray(stats.cpu_seconds), lw=0.8, label="CPU (thread)")
        missed = np.asarray(stats.fallback, bool)
        if missed.any():
            bottom.plot(calls[missed], 1e3 * np.asarray(stats.seconds)[missed], "rx", label="fallback")
        bottom.legend(fontsize=8, loc="best")
    bottom.set_ylabel("controller time per call (ms)")
    bottom.set_xlabel("t (s)")
    bottom.grid(True, alpha=0.3)
    load = ", ".join(f"{x:.1f}" for x in report.load)
    top.set_title(f"{title} (load averages {load})", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
