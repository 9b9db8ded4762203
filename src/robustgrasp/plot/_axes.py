"""Axes checks shared by the plotting functions (before any computation)."""

from __future__ import annotations

__all__ = ["check_axes"]


def check_axes(ax, three_d: bool, what: str):
    """Raise ValueError unless ``ax`` is a 3-D axes iff ``three_d`` (None passes).

    Called first by every plotting function, so a wrong axes fails before any bound or
    worst-case force is computed (a spatial design drawn on 2-D axes used to fail deep inside
    matplotlib, after the work was done).
    """
    if ax is None:
        return
    name = getattr(ax, "name", None)
    if name is None:
        raise ValueError(f"ax: expected a matplotlib Axes for {what}, got {type(ax).__name__}")
    is3d = name == "3d"
    if three_d and not is3d:
        raise ValueError(
            f"ax: {what} needs 3-D axes (fig.add_subplot(projection='3d')), got a "
            f"{name!r} axes"
        )
    if not three_d and is3d:
        raise ValueError(f"ax: {what} is drawn on 2-D axes, got a 3-D axes")
