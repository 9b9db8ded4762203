"""Physical verification of grasps in MuJoCo (C) and MJX: do they hold under random stiffnesses?

``robustgrasp.sim`` needs the ``[sim]`` extra (``mujoco``, ``mujoco-mjx``); ``import robustgrasp``
does not. MuJoCo is imported lazily inside the functions that need it.

* :class:`Scene` (contacts, preload, shape) and :func:`build_model` / :func:`build_mjcf`: the
  grasp as a MuJoCo model (object on planar / free joints, spring-loaded sphere fingers, stiff
  explicit contact pairs); the settings and their reasons are in the private module
  ``robustgrasp.sim._model`` and on the documentation's theory page (physics checks).
* Triangle meshes (``shapes.Mesh``): a convex part is one mesh geom of its own vertices; a
  non-convex one is a CoACD decomposition (:func:`convex_pieces`, the ``[sim-mesh]`` extra)
  with an exact contact pad at each contact; inertia from the mesh
  (:func:`mesh_mass_properties`). Details in ``robustgrasp.sim._mesh``.
* :func:`verify`: ramp every wrench of W (vertices and interior points) onto the grasp for random
  stiffness draws and the stiffness box's worst corners (:func:`worst_stiffness`), label each
  case held / slipped / broke, compare with the quasi-rigid model's verdict and check the steady
  force change against ``rg.polyhedral_bound`` (Theorem 1); returns a :class:`VerifyReport`.
* Stiffness frames: each finger's springs act along its contact frame ``contacts.frames``
  (t1, t2, n), the frame the bound's per-coordinate stiffness is diagonal in; choosing other
  ``tangents=`` in ``rg.Contacts.spatial`` is choosing another finger.
"""

from ._mesh import convex_pieces as convex_pieces
from ._mesh import mass_properties as mesh_mass_properties
from ._model import Disc as Disc
from ._model import Scene as Scene
from ._model import SimSettings as SimSettings
from ._model import build_mjcf as build_mjcf
from ._model import build_model as build_model
from ._model import shape_from_dict as shape_from_dict
from ._verify import BROKE as BROKE
from ._verify import HELD as HELD
from ._verify import SLIPPED as SLIPPED
from ._verify import VerifyReport as VerifyReport
from ._verify import cone_slack as cone_slack
from ._verify import hull_distance as hull_distance
from ._verify import sample_stiffness as sample_stiffness
from ._verify import verify as verify
from ._verify import worst_stiffness as worst_stiffness

__all__ = [
    "BROKE",
    "Disc",
    "HELD",
    "SLIPPED",
    "Scene",
    "SimSettings",
    "VerifyReport",
    "build_mjcf",
    "build_model",
    "cone_slack",
    "convex_pieces",
    "hull_distance",
    "mesh_mass_properties",
    "sample_stiffness",
    "shape_from_dict",
    "verify",
    "worst_stiffness",
]
