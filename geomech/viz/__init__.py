"""Visualisation helpers.

``geomech.viz.replay_html`` (see :mod:`geomech.viz.replay`) writes an offline meshcat HTML
replay. It is imported lazily, so ``import geomech.viz`` does not import meshcat.
"""

__all__ = ["replay_html"]


def __getattr__(name):
    if name == "replay_html":
        from .replay import replay_html

        return replay_html
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
