"""Plotting helpers (matplotlib is imported lazily, inside each function)."""

from ._pieces import plot_pieces as plot_pieces
