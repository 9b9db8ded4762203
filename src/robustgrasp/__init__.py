"""robustgrasp: grasps and fixtures that provably hold.

The Rimon-Burdick-Omata polyhedral bound on the indeterminate contact forces of quasi-rigid grasps,
computed exactly, batched and differentiably in JAX, and used to choose contacts and preloads that
resist a whole convex set of external wrenches whatever the contact stiffnesses are.

Public face only: the private modules (``_contacts``, ``_grasp``, ``_bound``, ...) are not API.
"""

from . import lie as lie
from ._bound import Bound as Bound
from ._bound import corner_patterns as corner_patterns
from ._bound import polyhedral_bound as polyhedral_bound
from ._bound import stiffness_solution as stiffness_solution
from ._bound import support_indices as support_indices
from ._bound import vertex_maps as vertex_maps
from ._contacts import Contacts as Contacts
from ._grasp import equilibrium_residual as equilibrium_residual
from ._grasp import grasp_matrix as grasp_matrix
from ._grasp import null_space as null_space
from ._grasp import particular_solution as particular_solution
from ._grasp import plucker_lines as plucker_lines
from ._grasp import wrench_basis as wrench_basis
from ._numerics import feas_tol as feas_tol
from ._numerics import singular_tol as singular_tol
from ._pieces import Piece as Piece
from ._pieces import Pieces as Pieces
from ._pieces import bound_pieces as bound_pieces
from ._pieces import occupied_quadrants as occupied_quadrants

__version__ = "0.1.0"

__all__ = [
    "Bound",
    "Piece",
    "Pieces",
    "bound_pieces",
    "occupied_quadrants",
    "Contacts",
    "corner_patterns",
    "equilibrium_residual",
    "feas_tol",
    "grasp_matrix",
    "lie",
    "null_space",
    "particular_solution",
    "plucker_lines",
    "polyhedral_bound",
    "singular_tol",
    "stiffness_solution",
    "support_indices",
    "vertex_maps",
    "wrench_basis",
]
