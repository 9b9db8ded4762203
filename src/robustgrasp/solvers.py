"""Solvers of the robust preload problem, for ``robustgrasp.min_preload(..., solver=...)``.

``Auto()`` (the default) chooses by problem size; ``Vertex()``, ``InteriorPoint()``,
``CuttingPlanes()``, ``DualSimplex()`` and ``HiGHS()`` force one (see each class).
"""

from ._solvers import Auto as Auto
from ._solvers import CuttingPlanes as CuttingPlanes
from ._solvers import DualSimplex as DualSimplex
from ._solvers import HiGHS as HiGHS
from ._solvers import InteriorPoint as InteriorPoint
from ._solvers import Vertex as Vertex

__all__ = ["Auto", "CuttingPlanes", "DualSimplex", "HiGHS", "InteriorPoint", "Vertex"]
