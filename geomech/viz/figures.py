"""Matplotlib figures of trajectories (imported only where used: matplotlib is not loaded by
``import geomech``)."""

from __future__ import annotations

import numpy as np

from ..io import atomic_path

STYLES = {
    "midpoint": dict(color="#1f77b4"), "projected-midpoint": dict(color="#17becf", ls="--"),
    "stormer-verlet": dict(color="#d62728"), "stormer-verlet-reversed": dict(color="#7f7f7f", ls=":"),
    "rk2": dict(color="#ff7f0e"), "rk4": dict(color="#2ca02c"), "gauss2": dict(color="#9467bd"),
    "gauss3": dict(color="#8c564b"), "triple-jump": dict(color="#e377c2"),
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
