"""Object shapes whose boundary point and inward normal are differentiable in a parameter.

Grasp synthesis moves contacts over an object's boundary by gradient descent and by sampling
thousands of candidates at once, so a shape is a function from a boundary *parameter* to a point
and the inward unit normal (robustgrasp's convention: the normal points *into* the object), pure
JAX, ``jit`` / ``vmap`` / ``grad``-able in the parameter and NaN-free at every special point.

Planar shapes (``dim = 2``, ``param_dim = 1``)
    The parameter s is a scalar, periodic with period 1, proportional to **arc length**:
    ``s * perimeter`` is the arc length from the s = 0 point, counter-clockwise. Hence
    ``|dp/ds| = perimeter`` and ``n(s) = J (dp/ds) / perimeter`` with J = [[0, -1], [1, 0]] (the
    left of the direction of travel, i.e. inward for a ccw curve).

    * :class:`Ellipse`, :class:`Superellipse`, :class:`FourierStar` and :func:`from_points`
      (:class:`SplineCurve`) have a native parameter t in [0, 1) that is not arc length. At
      construction a float64 numpy table of cumulative arc length L(t) is built (chord lengths
      on 2^15 and 2^16 points with Richardson extrapolation, error ~h^4), inverted with a cubic
      spline, and the map s -> t(s) = s + g(s) is stored as a *periodic C^2 cubic spline* of the
      periodic part g on M uniform knots. M is doubled (256 ... 65536) until the measured
      relative speed error max_s ||dp/ds| / perimeter - 1| is below 1e-7; the achieved value is
      the static field ``arc_length_error`` (measured 2e-8 .. 8e-8 with M = 1024 .. 4096 for
      the ellipse 2 x 1, superellipses n = 4, 10, a Fourier star and a 64-sample spline; a very
      eccentric curve may stop at M = 65536 above the target: Ellipse(1, 0.05) gives 6e-7).
      Positions are off exact arc length by at most ``arc_length_error * perimeter``. The
      *normal* does not depend on this table's accuracy: it is J p'(t)/|p'(t)| of the exact
      native curve at t(s).
    * :class:`Polygon` is exactly arc-length (edges and circular arcs).

Spatial shapes (``dim = 3``, ``param_dim = 2``)
    The parameter u = (u1, u2): u1 is longitude (period 1), u2 colatitude: the direction
    d(u) = (sin(pi u2) cos(2 pi u1), sin(pi u2) sin(2 pi u1), cos(pi u2)) -- u2 = 0 is the
    +z pole, u2 = 1 the -z pole. The boundary point is where the ray from the centre along
    d(u) meets the surface (all spatial shapes here are convex and centred at the origin).
    d(u) is analytic on all of R^2 (no arccos, no division), so gradients exist everywhere,
    including the poles, where d p / d u1 = 0 (the longitude degenerates; no NaN). Parameters
    outside the fundamental domain [0, 1) x [0, 1] are valid and ``wrap`` maps them back:
    d(u1, -u2) = d(u1 + 1/2, u2) and period 2 in u2.

Common interface (all shapes)
    ``dim``, ``param_dim``, ``boundary(s_or_u) -> (point (d,), inward unit normal (d,))`` for ONE
    parameter (batch with ``jax.vmap``), ``contacts(params, mu, model)`` -> :class:`Contacts`,
    ``sample_boundary(n)``, ``wrap(params)``, ``random_params(key, k)``, ``is_convex``;
    planar shapes also ``perimeter`` and ``arc_length_error``.

Pytrees
    Every shape is a frozen dataclass and a JAX pytree. Arrays (sizes, vertices, coefficients
    and the precomputed tables) are leaves, so a shape can be passed to a jitted function as an
    ordinary argument; ``is_convex`` and ``arc_length_error`` are static. Construct shapes
    *outside* ``jit``: the constructor always validates its input and builds every derived
    field in numpy once (the instance is never modified afterwards); rebuilding a shape from its
    leaves (``jax.tree_util.tree_unflatten``, as ``jit`` does) assigns the stored fields only. To
    differentiate with respect to a leaf, differentiate a function of the shape itself
    (``jax.grad(lambda sh: f(sh.boundary(u)))(shape).vertices``). The tables are fixed
    data: differentiating with respect to a leaf is meaningful for the closed-form shapes
    (``Polygon`` vertices and rounding, all spatial sizes), not for the table of a planar curve.

Modules (private; everything public is re-exported here)
    ``_planar`` (curves), ``_spatial`` (analytic surfaces), ``_mesh`` (triangle meshes),
    ``_common`` (the shape-class pattern and input checks).
"""

from ._mesh import Mesh as Mesh
from ._mesh import MeshGeometry as MeshGeometry
from ._planar import ARC_LENGTH_TOL as ARC_LENGTH_TOL
from ._planar import Ellipse as Ellipse
from ._planar import FourierStar as FourierStar
from ._planar import Polygon as Polygon
from ._planar import SplineCurve as SplineCurve
from ._planar import Superellipse as Superellipse
from ._planar import _polygon_pieces as _polygon_pieces  # noqa: F401  (tests' reference)
from ._planar import from_points as from_points
from ._spatial import Box as Box
from ._spatial import Ellipsoid as Ellipsoid
from ._spatial import Sphere as Sphere
from ._spatial import Superquadric as Superquadric

__all__ = [
    "Ellipse",
    "Polygon",
    "Superellipse",
    "FourierStar",
    "SplineCurve",
    "from_points",
    "Sphere",
    "Ellipsoid",
    "Box",
    "Superquadric",
    "Mesh",
    "MeshGeometry",
]
