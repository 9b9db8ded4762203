"""Shape-annotated array types of the public API (jaxtyping), for readers, IDEs and type checkers.

Annotations only: nothing is checked at run time by default (to check shapes while debugging, wrap
a function with ``jaxtyping.jaxtyped(typechecker=...)``). Dimension names follow the paper and
the docs' conventions page:

========  ==========================================================================
``k``     number of contacts
``d``     point dimension: 2 (planar) or 3 (spatial)
``r``     wrench dimension: 3 (planar) or 6 (spatial)
``D``     number of contact-force coordinates (columns of G-bar)
``m``     number of wrenches (vertices of W) or of cone generators
``n``     dimension of a cone's ambient space
``Q``     number of occupied quadrants
``*b``    leading batch axes (``jax.vmap``)
========  ==========================================================================

Use these names in annotations (a shape string inside an annotation reads as a forward
reference to linters). ``...Like`` types are what a function accepts (NumPy arrays, JAX arrays,
nested lists and Python numbers); the others are what it returns or stores.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

__all__ = [
    "Array",
    "ArrayLike",
    "Scalar",
    "ScalarLike",
    "PointsLike",
    "PerContactLike",
    "Points",
    "Normals",
    "Frames",
    "PerContact",
    "WrenchLike",
    "WrenchesLike",
    "Wrench",
    "Wrenches",
    "Directions",
    "Values",
    "WrenchMatrix",
    "WrenchMatrixLike",
    "HalfspacesLike",
    "OffsetsLike",
    "VectorLike",
    "GraspMatrixLike",
    "Forces",
    "VectorsLike",
    "Vectors",
    "SignVectors",
    "Mask",
]

ScalarLike = Float[ArrayLike, ""]
Scalar = Float[Array, ""]

#: (k, d) contact points or normals, as given
PointsLike = Float[ArrayLike, "k d"]
#: a number, or one per contact (mu, torsion)
PerContactLike = Float[ArrayLike, "k"] | float

#: stored by Contacts (leading axes for a batch of grasps)
Points = Float[Array, "*b k d"]
Normals = Float[Array, "*b k d"]
Frames = Float[Array, "*b k d d"]
PerContact = Float[Array, "*b k"]

#: one wrench (r,), a set of wrenches (m, r)
WrenchLike = Float[ArrayLike, "r"]
WrenchesLike = Float[ArrayLike, "m r"]
Wrench = Float[Array, "r"]
Wrenches = Float[Array, "m r"]
#: support-function directions, any leading axes, and one value per direction
Directions = Float[ArrayLike, "*b r"]
Values = Float[Array, "*b"]
#: an ellipsoid's (r, r) matrix M or factor L
WrenchMatrix = Float[Array, "r r"]
WrenchMatrixLike = Float[ArrayLike, "r r"]
#: half-spaces A w <= b: A (n, r), b (n,)
HalfspacesLike = Float[ArrayLike, "n r"]
OffsetsLike = Float[ArrayLike, "n"]
#: one point or force (d,)
VectorLike = Float[ArrayLike, "d"]

GraspMatrixLike = Float[ArrayLike, "r D"]
Forces = Float[Array, "*b D"]

#: cone generators or face normals (m, n), as given and as stored
VectorsLike = Float[ArrayLike, "m n"]
Vectors = Float[np.ndarray, "m n"]
#: sign vectors of quadrants (Q, D), entries +-1 (0 for a zero column)
SignVectors = Int[np.ndarray, "Q D"]
Mask = Bool[Array, "*b"]
