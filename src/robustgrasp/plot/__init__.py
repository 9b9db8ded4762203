"""Plotting helpers (matplotlib is imported lazily, inside each function)."""

from ._pieces import plot_pieces as plot_pieces
from ._reuleaux import plot_reuleaux as plot_reuleaux
from ._reuleaux import reuleaux_grid as reuleaux_grid
