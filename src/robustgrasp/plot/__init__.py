"""Plotting helpers (matplotlib is imported lazily, inside each function)."""

from ._grasp import plot_grasp as plot_grasp
from ._grasp import plot_history as plot_history
from ._grasp import worst_case_forces as worst_case_forces
from ._pieces import plot_pieces as plot_pieces
from ._reuleaux import plot_reuleaux as plot_reuleaux
from ._reuleaux import reuleaux_grid as reuleaux_grid
from ._sweep import plot_sweep, sweep  # noqa: F401
