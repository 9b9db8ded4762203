"""Spatial analytic shapes (``dim = 3``, ``param_dim = 2``): u = (longitude, colatitude).

See :mod:`robustgrasp.shapes` for the parametrisation and the common interface.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._contacts import Contacts
from .._numerics import default_float
from ._common import _static, boundary_batch, leaf, norm, positive, shape_class

__all__ = ["Sphere", "Ellipsoid", "Box", "Superquadric"]

_AREA_GRID = (128, 64)  # (u1, v2) cells of the area-sampling table of spatial shapes


def _direction(u, xp):
    """Unit direction of u = (u1 longitude, u2 colatitude), analytic on all of R^2."""
    th, ph = np.pi * u[..., 1], 2 * np.pi * u[..., 0]
    st = xp.sin(th)
    return xp.stack([st * xp.cos(ph), st * xp.sin(ph), xp.cos(th)], axis=-1)


class _Spatial:
    """Shared interface of the spatial shapes (dim 3, u = (longitude, colatitude))."""

    dim = 3
    param_dim = 2

    def _surface(self, d, xp):  # pragma: no cover - abstract
        """(point, inward unit normal) where the ray along unit d meets the surface."""
        raise NotImplementedError

    def boundary(self, u):
        """Boundary point and inward unit normal at ONE parameter u = (u1, u2).

        Args:
            u: (2,) parameter, any real values (see the module docstring: u1 longitude with
                period 1, u2 colatitude, u2 = 0 the +z pole).

        Returns:
            (point (3,), normal (3,)) in the object frame; the normal points into the object.
        """
        u = jnp.asarray(u, default_float())
        if u.shape != (2,):
            raise ValueError(
                f"u: boundary takes one parameter of shape (2,), got {u.shape}; batch with "
                "jax.vmap(shape.boundary)"
            )
        return self._surface(_direction(u, jnp), jnp)

    def wrap(self, params):
        """Parameters (..., 2) mapped into [0, 1) x [0, 1] without changing the point.

        Uses d(u1, u2 + 2) = d(u1, u2) and d(u1, -u2) = d(u1 + 1/2, u2).
        """
        u = jnp.asarray(params, default_float())
        w = jnp.mod(u[..., 1], 2.0)
        flip = w > 1.0
        u2 = jnp.where(flip, 2.0 - w, w)
        u1 = jnp.mod(u[..., 0] + jnp.where(flip, 0.5, 0.0), 1.0)
        return jnp.stack([u1, u2], axis=-1)

    def contacts(self, params, mu=0.5, model="point", torsion=0.0) -> Contacts:
        """Contacts at k boundary parameters (vmap of :meth:`boundary`).

        Args:
            params: (k, 2) parameters u.
            mu: friction coefficient, scalar or (k,).
            model: ``"point"``, ``"soft"`` or ``"frictionless"`` (:meth:`Contacts.spatial`;
                tangent frames follow its default rule).
            torsion: soft-finger coefficient, scalar or (k,).
        """
        params = jnp.asarray(params, default_float())
        if params.ndim != 2 or params.shape[1] != 2:
            raise ValueError(f"params: expected shape (k, 2), got {params.shape}")
        p, n = jax.vmap(self.boundary)(params)
        return Contacts.spatial(p, n, mu=mu, model=model, torsion=torsion)

    def sample_boundary(self, n: int) -> jax.Array:
        """(n, 3) surface points along a Fibonacci spiral of directions (about uniform in
        direction, not in area) -- for plots and convex hulls."""
        i = np.arange(n) + 0.5
        u2 = np.arccos(1 - 2 * i / n) / np.pi
        u1 = np.mod(i * (3 - np.sqrt(5)) / 2, 1.0)  # golden angle / (2 pi)
        u = jnp.asarray(np.stack([u1, u2], -1), default_float())
        return boundary_batch(self, u)[0]

    def random_params(self, key, k: int) -> jax.Array:
        """(k, 2) parameters approximately uniform in surface *area*.

        Inverse-CDF sampling of a piecewise-constant area density tabulated at construction on
        a 128 x 64 grid in (u1, v2 = (1 - cos(pi u2)) / 2) -- the coordinates in which the unit
        sphere's area is uniform, so the sphere is sampled exactly and other shapes to within
        the density variation inside one cell (measured: region fractions within ~1e-3 of the
        exact area fractions). Not differentiable (no need).
        """
        n1, n2 = self._col_cdf.shape[1] - 1, self._col_cdf.shape[0]
        w = jax.random.uniform(key, (k, 2), dtype=default_float())
        row_cdf, col_cdf = self._row_cdf, self._col_cdf
        j = jnp.clip(jnp.searchsorted(row_cdf, w[:, 0], side="right") - 1, 0, n2 - 1)
        fr = (w[:, 0] - row_cdf[j]) / (row_cdf[j + 1] - row_cdf[j])
        cdf = col_cdf[j]  # (k, n1 + 1)
        search = jax.vmap(lambda c, v: jnp.searchsorted(c, v, side="right"))
        i = jnp.clip(search(cdf, w[:, 1]) - 1, 0, n1 - 1)
        lo = jnp.take_along_axis(cdf, i[:, None], 1)[:, 0]
        hi = jnp.take_along_axis(cdf, i[:, None] + 1, 1)[:, 0]
        fc = (w[:, 1] - lo) / (hi - lo)
        v2 = (j + jnp.clip(fr, 0, 1)) / n2
        u1 = (i + jnp.clip(fc, 0, 1)) / n1
        u2 = jnp.arccos(jnp.clip(1 - 2 * v2, -1, 1)) / np.pi
        return jnp.stack([u1, u2], axis=-1)

    @staticmethod
    def _area_tables(surface_np):
        """Fields ``_row_cdf``, ``_col_cdf``: the row and conditional column CDFs of the area
        density on the (u1, v2) grid."""
        n1, n2 = _AREA_GRID
        u1 = (np.arange(n1) + 0.5) / n1
        v2 = (np.arange(n2) + 0.5) / n2
        U1, V2 = np.meshgrid(u1, v2)  # (n2, n1)

        def point(a, b):
            u = np.stack([a, np.arccos(1 - 2 * b) / np.pi], -1)
            return surface_np(_direction(u, np))[0]

        h = 1e-6
        pa = (point(U1 + h, V2) - point(U1 - h, V2)) / (2 * h)
        pb = (point(U1, V2 + h) - point(U1, V2 - h)) / (2 * h)
        dens = np.linalg.norm(np.cross(pa, pb), axis=-1)  # dA / (du1 dv2)
        row = dens.sum(1)
        row_cdf = np.concatenate([[0.0], np.cumsum(row)]) / row.sum()
        col_cdf = np.concatenate([np.zeros((n2, 1)), np.cumsum(dens, 1)], 1) / row[:, None]
        row_cdf[-1] = 1.0
        col_cdf[:, -1] = 1.0
        return dict(_row_cdf=leaf(row_cdf), _col_cdf=leaf(col_cdf))


@shape_class
class Sphere(_Spatial):
    """Sphere |x| = radius centred at the origin; p(u) = radius d(u), n = -d(u).

    Attributes:
        radius: [m] (> 0), scalar leaf. is_convex: True (static).

    Examples:
        u = (longitude, colatitude): u2 = 0 is the +z pole; the normal points to the centre.

        >>> ball = shapes.Sphere(0.05)
        >>> p, n = ball.boundary(jnp.array([0.0, 0.5]))     # on the equator, along +x
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.05, 0.0, 0.0, -1.0, 0.0, 0.0]
        >>> c = ball.contacts(ball.random_params(jax.random.PRNGKey(0), 3), mu=0.5)
        >>> c.k, c.n_coords, c.wrench_dim
        (3, 9, 6)
    """

    radius: jax.Array
    _row_cdf: jax.Array = dataclasses.field(repr=False)
    _col_cdf: jax.Array = dataclasses.field(repr=False)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(radius):
        r = float(positive(radius, "radius"))
        return dict(radius=leaf(r), is_convex=True,
                    **_Spatial._area_tables(lambda d: _sphere_surface(d, r, np)))

    def _surface(self, d, xp):
        return _sphere_surface(d, self.radius, xp)


def _sphere_surface(d, r, xp):
    return r * d, -d


def _ellipsoid_surface(d, R, xp):
    q = d / R
    p = d / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    g = p / (R * R)  # gradient of the implicit function (outward)
    return p, -g / xp.sqrt(xp.sum(g * g, axis=-1, keepdims=True))


@shape_class
class Ellipsoid(_Spatial):
    """Ellipsoid sum_i (x_i / R_i)^2 = 1 centred at the origin, axes along x, y, z.

    Attributes:
        radii: (3,) semi-axes [m] (> 0), leaf. is_convex: True (static).

    Examples:
        >>> egg = shapes.Ellipsoid([0.06, 0.04, 0.03])
        >>> p, n = egg.boundary(jnp.array([0.0, 0.0]))      # the +z pole
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.0, 0.0, 0.03, 0.0, 0.0, -1.0]
    """

    radii: jax.Array
    _row_cdf: jax.Array = dataclasses.field(repr=False)
    _col_cdf: jax.Array = dataclasses.field(repr=False)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(radii):
        R = positive(radii, "radii", (3,))
        return dict(radii=leaf(R), is_convex=True,
                    **_Spatial._area_tables(lambda d: _ellipsoid_surface(d, R, np)))

    def _surface(self, d, xp):
        return _ellipsoid_surface(d, self.radii, xp)


def _box_surface(d, h, r, xp):
    """Ray from the origin along unit d meets the rounded box {x : dist(x, box(h - r)) <= r}."""
    a = xp.abs(d)
    b = h - r
    pos = a > 0
    a_safe = xp.where(pos, a, 1.0)
    thr = xp.where(pos, b / a_safe, np.inf)  # ray parameter where component i leaves the slab
    order = xp.argsort(thr, axis=-1)
    rank = xp.argsort(order, axis=-1)
    thr_sorted = xp.take_along_axis(thr, order, axis=-1)
    ts = []
    for m in (1, 2, 3):
        # active components (the m earliest to leave): sum_active (t a_i - b_i)^2 = r^2
        act = rank < m
        A = xp.sum(xp.where(act, a * a, 0.0), axis=-1)
        B = xp.sum(xp.where(act, a * b, 0.0), axis=-1)
        C = xp.sum(xp.where(act, b * b, 0.0), axis=-1) - r * r
        disc = B * B - A * C
        ok = (disc > 0) & (r > 0)  # r = 0: the root is 0 exactly (m = 1 is then chosen)
        root = xp.where(ok, xp.sqrt(xp.where(ok, disc, 1.0)), 0.0)
        ts.append((B + root) / A)
    t = xp.where(
        ts[0] <= thr_sorted[..., 1], ts[0], xp.where(ts[1] <= thr_sorted[..., 2], ts[1], ts[2])
    )
    p = t[..., None] * d
    # rounded: normal along p minus its closest point on the inner box; sharp: the face hit
    w = p - xp.clip(p, -b, b)
    n_round = -w / xp.where(r > 0, norm(w, xp), 1.0)
    face = xp.argmax(xp.abs(p) / h, axis=-1)
    onehot = (xp.arange(3) == face[..., None]).astype(p.dtype)
    n_sharp = -onehot * xp.sign(p)
    return p, xp.where(r > 0, n_round, n_sharp)


@shape_class
class Box(_Spatial):
    """Box |x_i| <= h_i centred at the origin, optionally rounded.

    The rounded box is the Minkowski sum of the box with half extents h - r and the ball of
    radius r (``rounding``): flat faces, cylindrical edges and spherical corners, C^1, with the
    same outer extents h. With r = 0 the normal is piecewise constant, that of the face the ray
    hits; on an edge or corner the face with the lowest axis index among the tied ones.

    Args:
        half_extents: (3,) h [m] (> 0).
        rounding: r [m], 0 <= r <= min(h).

    Examples:
        >>> box = shapes.Box([0.04, 0.03, 0.02], rounding=0.005)
        >>> p, n = box.boundary(jnp.array([0.25, 0.5]))     # the ray along +y hits the +y face
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.0, 0.03, 0.0, 0.0, -1.0, 0.0]
    """

    half_extents: jax.Array
    rounding: jax.Array
    _row_cdf: jax.Array = dataclasses.field(repr=False)
    _col_cdf: jax.Array = dataclasses.field(repr=False)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(half_extents, rounding=0.0):
        h = positive(half_extents, "half_extents", (3,))
        try:
            r = float(rounding)
        except (TypeError, ValueError) as err:
            raise ValueError(f"rounding: expected a real number, got {rounding!r}") from err
        if not math.isfinite(r) or r < 0 or r > h.min():
            raise ValueError(
                f"rounding: must be finite with 0 <= rounding <= min(half_extents) = {h.min()}, "
                f"got {r}"
            )
        return dict(half_extents=leaf(h), rounding=leaf(r), is_convex=True,
                    **_Spatial._area_tables(lambda d: _box_surface(d, h, r, np)))

    def _surface(self, d, xp):
        return _box_surface(d, self.half_extents, self.rounding, xp)


def _superquadric_surface(d, R, e, xp):
    n1, n2 = e[..., 0], e[..., 1]
    q = xp.abs(d / R)
    inner = q[..., 0] ** n2 + q[..., 1] ** n2
    pos = inner > 0
    inner_safe = xp.where(pos, inner, 1.0)  # double-where: on the z axis inner = 0
    ring = xp.where(pos, inner_safe ** (n1 / n2), 0.0)
    F = ring + q[..., 2] ** n1  # homogeneous of degree n1, > 0 for d != 0
    p = d * (F ** (-1.0 / n1))[..., None]
    # gradient of F (outward normal direction; same at d and p by homogeneity)
    ring_d = xp.where(pos, inner_safe ** (n1 / n2 - 1.0), 0.0)
    sg = xp.sign(d) / R
    gxy = n1 * ring_d[..., None] * q[..., :2] ** (n2 - 1.0) * sg[..., :2]
    gz = n1 * q[..., 2:] ** (n1 - 1.0) * sg[..., 2:]
    g = xp.concatenate([gxy, gz], axis=-1)
    return p, -g / norm(g, xp)


@shape_class
class Superquadric(_Spatial):
    """Superquadric (|x/a|^n2 + |y/b|^n2)^(n1/n2) + |z/c|^n1 = 1, centred at the origin.

    ``exponents`` = (n1, n2): n2 shapes the horizontal (xy) sections, n1 the vertical profile;
    (2, 2) is the ellipsoid, large values tend to the box. Both must be >= 2 (the surface is then
    convex and C^1 with a normal that has no NaN derivative; smaller exponents make edges of
    infinite curvature). Equivalently Barr's epsilons are 2 / n1 and 2 / n2 (<= 1).

    Args:
        radii: (3,) (a, b, c) [m] (> 0).
        exponents: (2,) (n1, n2), each >= 2.

    Examples:
        >>> sq = shapes.Superquadric([0.05, 0.04, 0.03], [4.0, 4.0])
        >>> p, n = sq.boundary(jnp.array([0.0, 0.5]))       # along +x
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.05, 0.0, 0.0, -1.0, 0.0, 0.0]
    """

    radii: jax.Array
    exponents: jax.Array
    _row_cdf: jax.Array = dataclasses.field(repr=False)
    _col_cdf: jax.Array = dataclasses.field(repr=False)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(radii, exponents):
        R = positive(radii, "radii", (3,))
        e = positive(exponents, "exponents", (2,))
        if np.any(e < 2):
            raise ValueError(f"exponents: each must be >= 2, got {e}")
        return dict(radii=leaf(R), exponents=leaf(e), is_convex=True,
                    **_Spatial._area_tables(lambda d: _superquadric_surface(d, R, e, np)))

    def _surface(self, d, xp):
        return _superquadric_surface(d, self.radii, self.exponents, xp)
