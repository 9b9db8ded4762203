"""robustgrasp: grasps and fixtures that provably hold.

The Rimon-Burdick-Omata polyhedral bound on the indeterminate contact forces of quasi-rigid grasps,
computed exactly, batched and differentiably in JAX, and used to choose contacts and preloads that
resist a whole convex set of external wrenches whatever the contact stiffnesses are.

Public face only: the private modules (``_contacts``, ``_grasp``, ``_bound``, ...) are not API.
"""

from . import cones as cones
from . import kinematics as kinematics
from . import lie as lie
from . import plot as plot
from . import shapes as shapes
from . import sim as sim
from . import solvers as solvers
from . import sweep as sweep
from ._bound import Bound as Bound
from ._bound import corner_patterns as corner_patterns
from ._bound import polyhedral_bound as polyhedral_bound
from ._bound import stiffness_solution as stiffness_solution
from ._bound import support_indices as support_indices
from ._bound import vertex_maps as vertex_maps
from ._cache import enable_persistent_cache as enable_persistent_cache
from ._certify import Certificate as Certificate
from ._certify import certify as certify
from ._closure import ClosureResult as ClosureResult
from ._closure import contact_screws as contact_screws
from ._closure import contact_wrench_cone as contact_wrench_cone
from ._closure import epsilon_metric as epsilon_metric
from ._closure import force_closure as force_closure
from ._closure import form_closure as form_closure
from ._closure import task_wrench_quality as task_wrench_quality
from ._contacts import Contacts as Contacts
from ._design import Constraints as Constraints
from ._design import GraspDesign as GraspDesign
from ._design import GraspProblem as GraspProblem
from ._grasp import equilibrium_residual as equilibrium_residual
from ._grasp import grasp_matrix as grasp_matrix
from ._grasp import null_space as null_space
from ._grasp import particular_solution as particular_solution
from ._grasp import plucker_lines as plucker_lines
from ._grasp import wrench_basis as wrench_basis
from ._margins import Margins as Margins
from ._margins import MarginSpec as MarginSpec
from ._margins import margins as margins
from ._numerics import Tolerances as Tolerances
from ._numerics import feas_tol as feas_tol
from ._numerics import singular_tol as singular_tol
from ._numerics import tolerances as tolerances
from ._pieces import Piece as Piece
from ._pieces import Pieces as Pieces
from ._pieces import bound_pieces as bound_pieces
from ._pieces import occupied_quadrants as occupied_quadrants
from ._preload import min_preload as min_preload
from ._preload import min_preload_batch as min_preload_batch
from ._robust import PreloadResult as PreloadResult
from ._robust import force_bounds as force_bounds
from ._robust import is_robust as is_robust
from ._robust import lemma51_preload as lemma51_preload
from ._robust import robust_constraints as robust_constraints
from ._robust import robust_margin as robust_margin
from ._robust import smooth_robust_margin as smooth_robust_margin
from ._search import CEM as CEM
from ._search import Adam as Adam
from ._search import Hybrid as Hybrid
from ._status import ClosureStatus as ClosureStatus
from ._status import ContactMode as ContactMode
from ._status import DesignStatus as DesignStatus
from ._status import PreloadStatus as PreloadStatus
from ._status import SimOutcome as SimOutcome
from ._status import Status as Status
from ._synthesis import grasp_preload as grasp_preload
from ._synthesis import required_preload as required_preload
from ._synthesis import synthesize as synthesize
from ._wrenches import WrenchSet as WrenchSet

__version__ = "0.1.0"  # the one place the version is written (pyproject reads it: hatch)

__all__ = [
    "sim",
    "solvers",
    "sweep",
    "plot",
    "Constraints",
    "GraspDesign",
    "GraspProblem",
    "CEM",
    "Adam",
    "Hybrid",
    "grasp_preload",
    "required_preload",
    "synthesize",
    "Bound",
    "Certificate",
    "certify",
    "Piece",
    "Pieces",
    "bound_pieces",
    "occupied_quadrants",
    "PreloadResult",
    "PreloadStatus",
    "Status",
    "ClosureStatus",
    "ContactMode",
    "DesignStatus",
    "SimOutcome",
    "WrenchSet",
    "Margins",
    "MarginSpec",
    "margins",
    "force_bounds",
    "is_robust",
    "lemma51_preload",
    "min_preload",
    "min_preload_batch",
    "enable_persistent_cache",
    "robust_constraints",
    "robust_margin",
    "smooth_robust_margin",
    "Contacts",
    "corner_patterns",
    "equilibrium_residual",
    "feas_tol",
    "grasp_matrix",
    "lie",
    "shapes",
    "null_space",
    "particular_solution",
    "plucker_lines",
    "polyhedral_bound",
    "singular_tol",
    "Tolerances",
    "tolerances",
    "stiffness_solution",
    "support_indices",
    "vertex_maps",
    "wrench_basis",
    "ClosureResult",
    "cones",
    "contact_screws",
    "contact_wrench_cone",
    "epsilon_metric",
    "force_closure",
    "form_closure",
    "kinematics",
    "task_wrench_quality",
]
