"""Planar shapes (``dim = 2``, ``param_dim = 1``): a scalar periodic arc-length parameter.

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
from ._common import _static, boundary_batch, leaf, left, positive, shape_class

__all__ = ["Ellipse", "Superellipse", "FourierStar", "SplineCurve", "from_points", "Polygon"]

#: target relative accuracy of |dp/ds| / perimeter for the table-based planar curves
ARC_LENGTH_TOL = 1e-7
_FINE = 2**15  # arc-length table resolution (Richardson with 2 * _FINE)
_M_MIN, _M_MAX = 256, 2**16




class _Planar:
    """Shared interface of the planar shapes (dim 2, scalar periodic arc-length parameter)."""

    dim = 2
    param_dim = 1

    def boundary(self, s):
        """Boundary point and inward unit normal at ONE parameter.

        Args:
            s: scalar parameter; any real value (period 1), s * perimeter = arc length from the
                s = 0 point, counter-clockwise.

        Returns:
            (point (2,), normal (2,)): the point in the object frame and the unit normal
            pointing into the object.
        """
        s = jnp.asarray(s, default_float())
        if s.ndim != 0:
            raise ValueError(
                f"s: boundary takes one scalar parameter, got shape {s.shape}; batch with "
                "jax.vmap(shape.boundary)"
            )
        return self._boundary(jnp.mod(s, 1.0))

    def wrap(self, params):
        """Parameters mapped into the fundamental domain [0, 1) (any shape)."""
        return jnp.mod(jnp.asarray(params, default_float()), 1.0)

    def contacts(self, params, mu=0.5, model="point") -> Contacts:
        """Contacts at k boundary parameters (vmap of :meth:`boundary`).

        Args:
            params: (k,) parameters s.
            mu: friction coefficient, scalar or (k,).
            model: ``"point"`` or ``"frictionless"`` (see :meth:`Contacts.planar`).
        """
        params = jnp.asarray(params, default_float())
        if params.ndim != 1:
            raise ValueError(f"params: expected shape (k,), got {params.shape}")
        p, n = jax.vmap(self.boundary)(params)
        return Contacts.planar(p, n, mu=mu, model=model)

    def sample_boundary(self, n: int) -> jax.Array:
        """(n, 2) points at s = i / n, ordered counter-clockwise (equal arc-length spacing)."""
        s = jnp.arange(n, dtype=default_float()) / n
        return boundary_batch(self, s)[0]

    def random_params(self, key, k: int) -> jax.Array:
        """(k,) parameters uniform in [0, 1), i.e. uniform in arc length (exactly)."""
        return jax.random.uniform(key, (k,), dtype=default_float())


def _pp_eval(coefs, s, xp):
    """Evaluate a cubic spline on M uniform intervals of [0, 1]; coefs (M, 4), highest first."""
    m = coefs.shape[0]
    jf = xp.clip(xp.floor(s * m), 0, m - 1)
    x = s - jf / m
    c = coefs[jf.astype(np.int32)]
    return ((c[..., 0] * x + c[..., 1]) * x + c[..., 2]) * x + c[..., 3]


def _periodic_spline(y):
    """Coefficients (m, 4), highest power first, of the C^2 periodic cubic spline through
    y (m + 1,) (y[m] = y[0]) at the uniform knots i / m of [0, 1].

    Its second derivatives M solve M_{i-1} + 4 M_i + M_{i+1} = 6 m^2 (y_{i+1} - 2 y_i + y_{i-1}),
    a circulant system (eigenvalues 4 + 2 cos(2 pi j / m) in [2, 6]) solved by FFT: the same
    spline as ``scipy.interpolate.CubicSpline(..., bc_type="periodic")`` without its import.
    """
    m = y.shape[0] - 1
    h = 1.0 / m
    yp = y[:-1]
    rhs = 6.0 * m * m * (np.roll(yp, -1) - 2.0 * yp + np.roll(yp, 1))
    lam = 4.0 + 2.0 * np.cos(2.0 * np.pi * np.arange(m // 2 + 1) / m)
    M = np.fft.irfft(np.fft.rfft(rhs) / lam, n=m)
    Mn = np.roll(M, -1)
    dy = np.roll(yp, -1) - yp
    return np.stack([(Mn - M) / (6.0 * h), M / 2.0, dy / h - h * (2.0 * M + Mn) / 6.0, yp],
                    axis=1)


def _inverse_arc(L, dL, target, n_newton=3):
    """t in [0, 1] with L(t) = target, L the cubic Hermite interpolant of (L, dL) at the
    uniform nodes j / n of [0, 1] (L increasing, dL > 0): linear start, Newton steps."""
    n = L.shape[0] - 1
    t = np.interp(target, L, np.arange(n + 1) / n)
    for _ in range(n_newton):
        j = np.clip(np.floor(t * n).astype(np.int64), 0, n - 1)
        h = 1.0 / n
        x = (t - j * h) / h
        y0, y1, d0, d1 = L[j], L[j + 1], dL[j] * h, dL[j + 1] * h
        h00, h10 = (1 + 2 * x) * (1 - x) ** 2, x * (1 - x) ** 2
        h01, h11 = x * x * (3 - 2 * x), x * x * (x - 1)
        val = h00 * y0 + h10 * d0 + h01 * y1 + h11 * d1
        der = (6 * x * x - 6 * x) * (y0 - y1) + (3 * x * x - 4 * x + 1) * d0 + (
            3 * x * x - 2 * x) * d1
        t = np.clip(t - (val - target) * h / der, 0.0, 1.0)
    return t


def _arc_table(native):
    """Arc-length reparametrisation of the closed curve ``native(t) -> (..., 2)``, t in [0, 1].

    Returns (coefs (M, 4) of g = t(s) - s, perimeter, measured max relative speed error).
    Arc length L(t) on a fine uniform grid in t: Richardson-extrapolated chord sums, and
    L'(t) = |p'(t)| by Richardson-extrapolated central differences; t(s) by Newton on their
    cubic Hermite interpolant; g on M uniform knots in s by a periodic cubic spline, M doubled
    until the speed |dp/ds| / perimeter is within ``ARC_LENGTH_TOL`` of 1 everywhere sampled.
    Plain numpy (no scipy: its import is a quarter of a fresh process' first design).
    """
    t2 = np.arange(2 * _FINE + 1) / (2 * _FINE)
    P2 = native(t2)
    chord2 = np.linalg.norm(np.diff(P2, axis=0), axis=-1)
    if not np.all(np.isfinite(chord2)) or chord2.min() <= 1e-14 * chord2.sum():
        raise ValueError("the curve is degenerate (zero speed somewhere or non-finite points)")
    L2 = np.concatenate([[0.0], np.cumsum(chord2)])[::2]
    L1 = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P2[::2], axis=0), axis=-1))])
    L = (4.0 * L2 - L1) / 3.0  # Richardson: chord error is ~ h^2 per unit length
    per = float(L[-1])
    if not np.all(np.diff(L) > 0):
        raise ValueError("the curve is degenerate (arc length not increasing)")
    # |p'(t)| at the nodes t2[::2] of the closed curve (periodic: p(1) = p(0)), O(h^4)
    Pc = P2[:-1]
    h2 = 1.0 / (2 * _FINE)
    d1 = (np.roll(Pc, -1, axis=0) - np.roll(Pc, 1, axis=0)) / (2 * h2)
    d2 = (np.roll(Pc, -2, axis=0) - np.roll(Pc, 2, axis=0)) / (4 * h2)
    speed = np.linalg.norm((4.0 * d1 - d2) / 3.0, axis=-1)[::2]
    dL = np.concatenate([speed, speed[:1]])
    m = _M_MIN
    delta = 1e-6
    while True:
        sk = np.arange(m + 1) / m
        g = _inverse_arc(L / per, dL / per, sk) - sk
        g[0] = g[-1] = 0.0
        coefs = _periodic_spline(g)
        st = (np.arange(4 * m) + 0.5) / (4 * m)
        sp, sm = st + delta, st - delta
        pp = native(sp + _pp_eval(coefs, np.mod(sp, 1.0), np))
        pm = native(sm + _pp_eval(coefs, np.mod(sm, 1.0), np))
        speed_s = np.linalg.norm(pp - pm, axis=-1) / (2 * delta * per)
        err = float(np.max(np.abs(speed_s - 1.0)))
        if err <= ARC_LENGTH_TOL or m >= _M_MAX:
            return coefs, per, err
        m *= 2


def _turning_convex(points):
    """Whether a dense closed ccw polyline (m, 2) turns left everywhere (convex curve)."""
    e = np.roll(points, -1, axis=0) - points
    ep = np.roll(e, 1, axis=0)
    cr = ep[:, 0] * e[:, 1] - ep[:, 1] * e[:, 0]
    scale = np.linalg.norm(e, axis=-1) * np.linalg.norm(ep, axis=-1)
    return bool(np.all(cr >= -1e-9 * scale))


def _self_intersects(P, rel_tol=1e-12) -> bool:
    """Whether the closed polyline P (m, 2) (segments P_i -> P_{i+1 mod m}) is not simple.

    Non-adjacent segments must not touch; touching, crossing and collinear overlap all count.
    Brute force in chunks (O(m^2)); m is a few thousand at most here.
    """
    P = np.asarray(P, np.float64)
    m = len(P)
    A, B = P, np.roll(P, -1, axis=0)
    scale = max(float(np.ptp(P, axis=0).max()), 1e-300)
    tol = rel_tol * scale * scale

    def orient(p, q, r):
        v = (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )
        return np.where(np.abs(v) <= tol, 0.0, np.sign(v))

    idx = np.arange(m)
    for i0 in range(0, m, 512):
        i = idx[i0 : i0 + 512, None]
        Ai, Bi = A[i0 : i0 + 512, None, :], B[i0 : i0 + 512, None, :]
        Aj, Bj = A[None, :, :], B[None, :, :]
        o1, o2 = orient(Ai, Bi, Aj), orient(Ai, Bi, Bj)
        o3, o4 = orient(Aj, Bj, Ai), orient(Aj, Bj, Bi)
        hit = (o1 * o2 <= 0) & (o3 * o4 <= 0)
        collinear = (o1 == 0) & (o2 == 0) & (o3 == 0) & (o4 == 0)
        # collinear segments: intersect iff their bounding boxes overlap
        lo_i, hi_i = np.minimum(Ai, Bi), np.maximum(Ai, Bi)
        lo_j, hi_j = np.minimum(Aj, Bj), np.maximum(Aj, Bj)
        overlap = np.all((lo_i <= hi_j + 1e-12 * scale) & (lo_j <= hi_i + 1e-12 * scale), -1)
        hit = np.where(collinear, overlap, hit)
        j = idx[None, :]
        adjacent = (j == i) | (j == (i + 1) % m) | (j == (i - 1) % m)
        if np.any(hit & ~adjacent):
            return True
    return False


def _signed_area(P):
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


class _TableCurve(_Planar):
    """A closed curve native(t), t in [0, 1), reparametrised by arc length through ``_table``."""

    def _native(self, t, xp):  # pragma: no cover - abstract
        raise NotImplementedError

    def _boundary(self, s):
        t = s + _pp_eval(self._table, s, jnp)
        p, dp = jax.jvp(lambda t: self._native(t, jnp), (t,), (jnp.ones_like(t),))
        # |p'(t)| > 0 is checked at construction (no zero-speed points), so plain norm is safe
        n = left(dp, jnp) / jnp.linalg.norm(dp)
        return p, n


def _table_fields(native_np, **leaves):
    """(fields, dense samples): the arc-length table fields of a curve and its user leaves."""
    table, per, err = _arc_table(native_np)
    dense = native_np(np.arange(4096) / 4096)
    fields = dict(perimeter=leaf(per), _table=leaf(table), arc_length_error=err,
                  **{k: leaf(v) for k, v in leaves.items()})
    return fields, dense


def _ellipse_native(t, a, b, xp):
    th = 2 * np.pi * t
    return xp.stack([a * xp.cos(th), b * xp.sin(th)], axis=-1)


@shape_class
class Ellipse(_TableCurve):
    """Ellipse x^2/a^2 + y^2/b^2 = 1, centred at the origin, semi-axes a along x and b along y.

    s = 0 is the point (a, 0); s increases counter-clockwise in arc length.

    Attributes:
        a, b: semi-axes [m] (> 0), scalar leaves.
        perimeter: the perimeter [m] (float64 table value, relative error ~1e-12).
        arc_length_error: measured max | |dp/ds| / perimeter - 1 | (static).
        is_convex: True (static).

    Examples:
        The paper's ellipse (semi-axes 5 cm and 2.5 cm): s = 0 is (a, 0), the normal points inward.

        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> p, n = ell.boundary(0.0)
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.05, 0.0, -1.0, 0.0]
        >>> round(float(ell.perimeter), 6)                   # [m]
        0.242211
        >>> c = ell.contacts(jnp.array([0.0, 1 / 3, 2 / 3]), mu=0.5)   # three contacts
        >>> c.k, c.n_coords
        (3, 6)
    """

    a: jax.Array
    b: jax.Array
    perimeter: jax.Array
    _table: jax.Array = dataclasses.field(repr=False)
    arc_length_error: float = dataclasses.field(metadata=_static)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(a, b):
        a, b = float(positive(a, "a")), float(positive(b, "b"))
        fields, _ = _table_fields(lambda t: _ellipse_native(t, a, b, np), a=a, b=b)
        return dict(fields, is_convex=True)

    def _native(self, t, xp):
        return _ellipse_native(t, self.a, self.b, xp)


def _superellipse_native(t, a, b, n, xp):
    th = 2 * np.pi * t
    c, s = xp.cos(th), xp.sin(th)
    # polar form r(th) = (|c/a|^n + |s/b|^n)^(-1/n); smooth in th for n >= 2 (|x|^n is C^2)
    r = (xp.abs(c / a) ** n + xp.abs(s / b) ** n) ** (-1.0 / n)
    return xp.stack([r * c, r * s], axis=-1)


@shape_class
class Superellipse(_TableCurve):
    """Superellipse |x/a|^n + |y/b|^n = 1 (n = ``exponent``), centred at the origin.

    n = 2 is the ellipse, n -> inf the a x b rectangle. Requires n >= 2: the curve is then C^2,
    so the normal is differentiable (for 1 < n < 2 the curvature is infinite where the curve
    crosses the axes, and the normal's derivative with it). Native parameter: the polar angle.
    s = 0 is (a, 0), counter-clockwise.

    Attributes:
        a, b: semi-axes [m] (> 0); exponent: n >= 2 (scalar leaves).
        perimeter, arc_length_error: as for :class:`Ellipse`.
        is_convex: always True (static).

    Examples:
        >>> sq = shapes.Superellipse(0.05, 0.03, 8.0)       # a rounded rectangle
        >>> p, n = sq.boundary(0.0)
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.05, 0.0, -1.0, 0.0]
        >>> bool(float(sq.perimeter) < 2 * (0.1 + 0.06))    # shorter than the rectangle's
        True
    """

    a: jax.Array
    b: jax.Array
    exponent: jax.Array
    perimeter: jax.Array
    _table: jax.Array = dataclasses.field(repr=False)
    arc_length_error: float = dataclasses.field(metadata=_static)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(a, b, exponent):
        a, b = float(positive(a, "a")), float(positive(b, "b"))
        n = float(positive(exponent, "exponent"))
        if n < 2:
            raise ValueError(
                f"exponent: must be >= 2 (C^2 boundary with a differentiable normal), got {n}"
            )
        fields, _ = _table_fields(lambda t: _superellipse_native(t, a, b, n, np), a=a, b=b,
                                  exponent=n)
        return dict(fields, is_convex=True)

    def _native(self, t, xp):
        return _superellipse_native(t, self.a, self.b, self.exponent, xp)


def _star_radius(th, coefficients, xp):
    c = coefficients
    K = (c.shape[0] - 1) // 2
    k = xp.arange(1, K + 1)
    kth = th[..., None] * k
    return c[0] + xp.sum(c[1::2] * xp.cos(kth) + c[2::2] * xp.sin(kth), axis=-1)


def _star_native(t, coefficients, xp):
    th = 2 * np.pi * t
    r = _star_radius(th, coefficients, xp)
    return xp.stack([r * xp.cos(th), r * xp.sin(th)], axis=-1)


@shape_class
class FourierStar(_TableCurve):
    """Star-shaped curve in polar form r(theta) = c0 + sum_k (a_k cos k theta + b_k sin k theta).

    Args:
        coefficients: (2K + 1,) array (c0, a_1, b_1, ..., a_K, b_K) [m]; r(theta) > 0 is
            required for all theta (checked on 64 (K + 1) + 4096 angles). K = 0 is a circle.

    s = 0 is at theta = 0 (the point (r(0), 0)), counter-clockwise. ``is_convex`` is decided
    numerically from the turning of 4096 boundary samples.

    Examples:
        A four-lobed star r(theta) = 0.04 + 0.008 cos(4 theta) [m] (non-convex):

        >>> star = shapes.FourierStar([0.04, 0, 0, 0, 0, 0, 0, 0.008, 0])
        >>> p, n = star.boundary(0.0)                       # theta = 0: r = 0.048
        >>> (np.round(np.asarray(p), 9) + 0.0).tolist()
        [0.048, 0.0]
        >>> star.is_convex
        False
    """

    coefficients: jax.Array
    perimeter: jax.Array
    _table: jax.Array = dataclasses.field(repr=False)
    arc_length_error: float = dataclasses.field(metadata=_static)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(coefficients):
        try:
            c = np.asarray(coefficients, np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError("coefficients: expected a real array") from err
        if c.ndim != 1 or c.shape[0] % 2 != 1:
            raise ValueError(
                f"coefficients: expected shape (2K + 1,) = (c0, a1, b1, ..., aK, bK), got {c.shape}"
            )
        if not np.all(np.isfinite(c)):
            raise ValueError("coefficients: must be finite")
        K = (c.shape[0] - 1) // 2
        th = 2 * np.pi * np.arange(4096 + 64 * (K + 1)) / (4096 + 64 * (K + 1))
        r = _star_radius(th, c, np)
        if r.min() <= 0:
            raise ValueError(
                f"coefficients: the radius r(theta) must be > 0 everywhere; its minimum is "
                f"{r.min():.3g} at theta = {th[np.argmin(r)]:.3g}"
            )
        fields, dense = _table_fields(lambda t: _star_native(t, c, np), coefficients=c)
        return dict(fields, is_convex=_turning_convex(dense))

    def _native(self, t, xp):
        return _star_native(t, self.coefficients, xp)


def _spline_native(t, knots, coefs, xp):
    n = knots.shape[0] - 1
    i = xp.clip(xp.searchsorted(knots, t, side="right") - 1, 0, n - 1)
    x = (t - knots[i])[..., None]
    c = coefs[:, i]  # (4, ..., 2)
    return ((c[0] * x + c[1]) * x + c[2]) * x + c[3]


@shape_class
class SplineCurve(_TableCurve):
    """Closed periodic cubic spline (C^2); build it with :func:`from_points`.

    Attributes:
        knots: (n + 1,) increasing native parameters in [0, 1] of the samples (centripetal).
        coefs: (4, n, 2) piecewise-polynomial coefficients (highest power first) as
            ``scipy.interpolate.CubicSpline(..., bc_type="periodic").c``.
        perimeter, arc_length_error: as for :class:`FourierStar`.
        is_convex: decided numerically (static).

    Examples:
        >>> th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        >>> curve = shapes.from_points(np.c_[0.05 * np.cos(th), 0.025 * np.sin(th)])
        >>> type(curve).__name__, round(float(curve.perimeter), 5)   # the ellipse's, 0.242211
        ('SplineCurve', 0.24221)
    """

    knots: jax.Array
    coefs: jax.Array
    perimeter: jax.Array
    _table: jax.Array = dataclasses.field(repr=False)
    arc_length_error: float = dataclasses.field(metadata=_static)
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(knots, coefs):
        knots = np.asarray(knots, np.float64)
        coefs = np.asarray(coefs, np.float64)
        n = knots.shape[0] - 1
        if knots.ndim != 1 or n < 3 or coefs.shape != (4, n, 2):
            raise ValueError(
                f"knots, coefs: expected shapes (n + 1,) and (4, n, 2) with n >= 3, got "
                f"{knots.shape} and {coefs.shape}"
            )
        if not (knots[0] == 0.0 and knots[-1] == 1.0 and np.all(np.diff(knots) > 0)):
            raise ValueError("knots: must increase strictly from 0 to 1")
        dense = _spline_native(np.arange(16 * n) / (16 * n), knots, coefs, np)
        if _self_intersects(dense[:: max(1, (16 * n) // 2048)]):
            raise ValueError("points: the closed spline through the points is self-intersecting")
        if _signed_area(dense) <= 0:
            raise ValueError("points: the spline is not counter-clockwise (use from_points)")
        fields, dense = _table_fields(lambda t: _spline_native(t, knots, coefs, np), knots=knots,
                                      coefs=coefs)
        return dict(fields, is_convex=_turning_convex(dense))

    def _native(self, t, xp):
        return _spline_native(t, self.knots, self.coefs, xp)


def from_points(points) -> SplineCurve:
    """Closed periodic cubic spline through boundary samples, reparametrised by arc length.

    The spline interpolates the samples with centripetal knot spacing (|p_{i+1} - p_i|^(1/2),
    which avoids cusps and loops on unevenly spaced samples) and periodic C^2 end conditions,
    computed with scipy in float64; it is then evaluated in JAX.

    Args:
        points: (n, 2) samples in order around the curve, n >= 3, either orientation (a
            clockwise list is reversed, keeping the first point); a repeated closing point is
            dropped. s = 0 is the first sample.

    Returns:
        A :class:`SplineCurve`. 64 samples (equal angle steps) of the ellipse with semi-axes
        2 x 1 reproduce it to 3.7e-6 in position, 6e-9 in the normal's cosine and 2.6e-7 in
        perimeter (measured; the tests assert 1e-3).

    Examples:
        >>> th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        >>> curve = shapes.from_points(np.c_[0.05 * np.cos(th), 0.025 * np.sin(th)])
        >>> p, n = curve.boundary(0.0)                      # s = 0 is the first sample
        >>> (np.round(np.asarray(p), 9) + 0.0).tolist(), (np.round(np.asarray(n), 6) + 0.0).tolist()
        ([0.05, 0.0], [-1.0, 0.0])
    """
    try:
        P = np.asarray(points, np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError("points: expected a real (n, 2) array") from err
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"points: expected shape (n, 2), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("points: must be finite")
    if len(P) > 1 and np.allclose(P[0], P[-1], rtol=0, atol=1e-12 * max(np.ptp(P), 1e-300)):
        P = P[:-1]
    if len(P) < 3:
        raise ValueError(f"points: need at least 3 distinct samples, got {len(P)}")
    chord = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=-1)
    if chord.min() <= 1e-12 * chord.sum():
        raise ValueError("points: consecutive samples coincide")
    area = _signed_area(P)
    if area == 0:
        raise ValueError("points: the samples enclose no area")
    if area < 0:
        P = np.concatenate([P[:1], P[:0:-1]])
        chord = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=-1)
    knots = np.concatenate([[0.0], np.cumsum(np.sqrt(chord))])
    knots = knots / knots[-1]
    knots[-1] = 1.0
    from scipy.interpolate import CubicSpline

    cs = CubicSpline(knots, np.concatenate([P, P[:1]]), bc_type="periodic")
    return SplineCurve(knots=knots, coefs=cs.c)


# ------------------------------------------------------------------------------------ polygon


def _polygon_pieces(V, r, xp):
    """Pieces [edge 0, arc at v1, edge 1, arc at v2, ..., edge n-1, arc at v0] of a rounded polygon.

    Returns (starts (2n,), lengths (2n,), origin (2n, 2), direction (2n, 2), omega (2n,),
    center (2n, 2)): a piece starts at ``origin`` with unit tangent ``direction``; edges are
    straight (omega = 0), arcs turn at the signed rate omega = +-1/r about ``center``.
    """
    n = V.shape[0]
    Vn = xp.roll(V, -1, axis=0)
    e = Vn - V
    L = xp.sqrt(xp.sum(e * e, axis=-1))  # > 0: checked at construction
    d = e / L[:, None]
    dp = xp.roll(d, 1, axis=0)
    # turning angle at vertex i, from edge i-1 to edge i (> 0: left turn, convex corner)
    delta = xp.arctan2(dp[:, 0] * d[:, 1] - dp[:, 1] * d[:, 0], xp.sum(dp * d, axis=-1))
    tau = r * xp.tan(xp.abs(delta) / 2)  # tangent length of the corner arc
    tau_n, delta_n = xp.roll(tau, -1), xp.roll(delta, -1)
    e_origin = V + tau[:, None] * d
    e_len = L - tau - tau_n
    a_origin = Vn - tau_n[:, None] * d
    sigma = xp.where(delta_n >= 0, 1.0, -1.0)
    a_len = r * xp.abs(delta_n)
    r_safe = xp.where(r > 0, r, 1.0)  # r = 0: zero-length arcs, never selected
    omega = sigma / r_safe
    center = a_origin + (sigma * r)[:, None] * left(d, xp)

    def inter(x, y):
        return xp.stack([x, y], axis=1).reshape((2 * n,) + x.shape[1:])

    lengths = inter(e_len, a_len)
    starts = xp.concatenate([xp.zeros((1,), lengths.dtype), xp.cumsum(lengths)[:-1]])
    zero = xp.zeros_like(omega)
    return (
        starts,
        lengths,
        inter(e_origin, a_origin),
        inter(d, d),
        inter(zero, omega),
        inter(e_origin, center),
    )


def _polygon_eval(pieces, ell, xp):
    starts, lengths, origin, direction, omega, center = pieces
    i = xp.clip(xp.searchsorted(starts, ell, side="right") - 1, 0, starts.shape[0] - 1)
    loc = ell - starts[i]
    o, dv, w, c = origin[i], direction[i], omega[i], center[i]
    ang = w * loc
    cs, sn = xp.cos(ang), xp.sin(ang)

    def rot(v):
        return xp.stack([cs * v[..., 0] - sn * v[..., 1], sn * v[..., 0] + cs * v[..., 1]], -1)

    is_arc = (i % 2 == 1)[..., None]
    p = xp.where(is_arc, c + rot(o - c), o + loc[..., None] * dv)
    T = xp.where(is_arc, rot(dv), dv)
    return p, left(T, xp)


@shape_class
class Polygon(_Planar):
    """Simple polygon (convex or not), optionally with rounded corners.

    Args:
        vertices: (n, 2) vertices, n >= 3, in order (a clockwise list is reversed to ccw,
            keeping vertex 0 first); must form a simple polygon (no self-intersection, no
            repeated vertex, no 180-degree spike).
        rounding: r >= 0 [m]. With r > 0 every corner is replaced by the circular arc of radius r
            tangent to both edges (at a convex corner inside the polygon, at a reflex corner
            outside), so the normal is continuous; each edge must keep a non-negative length:
            r (tan|d_i|/2 + tan|d_{i+1}|/2) <= edge length, with d_i the turning angles. The
            rounded curve is checked for self-intersection too.

    Parametrisation: exactly arc length. s = 0 is the start of edge 0 (vertex 0 when r = 0,
    else the end of the arc at vertex 0); edge i runs from vertex i to vertex i + 1. With
    r = 0 the normal is piecewise constant and, *at a vertex, it is the next edge's normal*
    (the normal of the edge that starts there; the left limit is the previous edge's). The
    boundary is a closed-form function of ``vertices`` and ``rounding``, so it is also
    differentiable in them.

    Attributes:
        vertices: (n, 2) ccw vertices (leaf); rounding: scalar leaf; is_convex (static).

    Examples:
        A 4 cm x 2 cm rectangle; s runs along edge 0 from vertex 0, the normal is the edge's:

        >>> rect = shapes.Polygon([[-0.02, -0.01], [0.02, -0.01], [0.02, 0.01], [-0.02, 0.01]])
        >>> round(float(rect.perimeter), 12)               # [m]
        0.12
        >>> p, n = rect.boundary(0.25)                      # 3 cm along edge 0
        >>> (np.round(np.r_[p, n], 12) + 0.0).tolist()     # point [m], then normal
        [0.01, -0.01, 0.0, 1.0]
    """

    vertices: jax.Array
    rounding: jax.Array
    is_convex: bool = dataclasses.field(metadata=_static)

    @staticmethod
    def _fields(vertices, rounding=0.0):
        try:
            V = np.asarray(vertices, np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError("vertices: expected a real (n, 2) array") from err
        if V.ndim != 2 or V.shape[1] != 2:
            raise ValueError(f"vertices: expected shape (n, 2), got {V.shape}")
        if V.shape[0] < 3:
            raise ValueError(f"vertices: a polygon needs at least 3 vertices, got {V.shape[0]}")
        if not np.all(np.isfinite(V)):
            raise ValueError("vertices: must be finite")
        L = np.linalg.norm(np.roll(V, -1, axis=0) - V, axis=-1)
        if L.min() <= 1e-12 * L.sum():
            raise ValueError(f"vertices: consecutive vertices coincide (edge {int(np.argmin(L))})")
        area = _signed_area(V)
        if abs(area) <= 1e-12 * L.sum() ** 2:
            raise ValueError("vertices: the polygon has zero area")
        if area < 0:
            V = np.concatenate([V[:1], V[:0:-1]])
        if _self_intersects(V):
            raise ValueError("vertices: the polygon is self-intersecting")
        try:
            r = float(rounding)
        except (TypeError, ValueError) as err:
            raise ValueError(f"rounding: expected a real number, got {rounding!r}") from err
        if not math.isfinite(r) or r < 0:
            raise ValueError(f"rounding: must be finite and >= 0, got {r}")
        starts, lengths, *_ = _polygon_pieces(V, r, np)
        e = np.roll(V, -1, axis=0) - V
        d = e / np.linalg.norm(e, axis=-1, keepdims=True)
        dp = np.roll(d, 1, axis=0)
        delta = np.arctan2(dp[:, 0] * d[:, 1] - dp[:, 1] * d[:, 0], np.sum(dp * d, -1))
        if np.any(np.abs(delta) > np.pi - 1e-9):
            raise ValueError("vertices: the polygon folds back on itself (a 180-degree spike)")
        e_len = lengths[0::2]
        if np.any(e_len < -1e-12 * L.sum()):
            i = int(np.argmin(e_len))
            tan = np.tan(np.abs(delta) / 2)
            r_max = L[i] / (tan[i] + tan[(i + 1) % len(V)])
            raise ValueError(
                f"rounding: {r} is too large for edge {i} (length {L[i]:.6g}); the corner arcs "
                f"at its ends need rounding <= {r_max:.6g}"
            )
        convex = bool(np.all(delta >= -1e-12))
        if r > 0 and not convex:
            # reflex arcs bulge outward: make sure they meet no other part of the boundary
            pieces = _polygon_pieces(V, r, np)
            ell = np.concatenate(
                [np.linspace(s0, s0 + ln, 9)[:-1] for s0, ln in zip(pieces[0], pieces[1])]
            )
            P, _ = _polygon_eval(pieces, ell, np)
            keep = np.linalg.norm(P - np.roll(P, 1, axis=0), axis=-1) > 1e-12 * L.sum()
            if _self_intersects(P[keep]):
                raise ValueError(f"rounding: {r} makes the rounded boundary self-intersect")
        return dict(vertices=leaf(V), rounding=leaf(r), is_convex=convex)

    @property
    def perimeter(self) -> jax.Array:
        """Length of the (rounded) boundary [m]: edges minus tangent lengths plus arcs."""
        return jnp.sum(_polygon_pieces(self.vertices, self.rounding, jnp)[1])

    @property
    def arc_length_error(self) -> float:
        """0: the polygon parametrisation is exactly arc length."""
        return 0.0

    def _boundary(self, s):
        pieces = _polygon_pieces(self.vertices, self.rounding, jnp)
        per = jnp.sum(pieces[1])
        return _polygon_eval(pieces, s * per, jnp)
