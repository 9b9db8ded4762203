"""Convex sets W of external wrenches: boxes, polytopes (vertices or half-spaces), ellipsoids.

Units: forces in N, torques in N m about the *object origin* (the frame of the contact points),
ordered (f_x, f_y, tau) planar (dim 3) or (f_x, f_y, f_z, tau_x, tau_y, tau_z) spatial (dim 6).
To express a load acting at a point x (e.g. gravity at the centre of mass), use
:meth:`WrenchSet.force_at`.

Everything robustgrasp does with W goes through its *support function* h_W(l) = max_{w in W} l . w
(F3: the bound is linear in w for each support or stiffness corner, so a convex constraint over all
of W reduces to h_W). For a polytope h_W is a max over vertices; for an ellipsoid it is closed form,
so ellipsoids are handled exactly too, without vertices.
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import as_array, default_float, is_traced
from ._typing import (
    Array,
    Directions,
    HalfspacesLike,
    OffsetsLike,
    Scalar,
    Values,
    VectorLike,
    Wrench,
    Wrenches,
    WrenchesLike,
    WrenchLike,
    WrenchMatrix,
    WrenchMatrixLike,
)

__all__ = ["WrenchSet"]

#: from_halfspaces refuses polytopes with more vertices than this (each one is a wrench the
#: bound is evaluated at) and inputs whose upper-bound-theorem vertex count exceeds 100x this
_MAX_VERTICES = 10_000


def _as_float(x, name, dtype=np.float64):
    try:
        return np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected an array of numbers ({e})") from None


def _max_vertices_ubt(n: int, d: int) -> int:
    """McMullen's upper bound on the vertices of a d-polytope with n facets."""
    import math

    if n <= d:
        return n
    a, b = (d + 1) // 2, d // 2
    return math.comb(n - a, b) + math.comb(n - b - 1, a - 1)


@dataclasses.dataclass(frozen=True)
class WrenchSet:
    """A compact convex set of wrenches, a pytree.

    Build it with :meth:`box`, :meth:`from_vertices`, :meth:`from_halfspaces`, :meth:`ellipsoid`
    or :meth:`point`. The array fields are leaves, ``kind`` is static.

    Attributes:
        vertices: (m, r) a polytope's points (None for an ellipsoid) [N, N m].
        center: (r,) an ellipsoid's centre c (None for a polytope).
        factor: (r, r) an ellipsoid's factor L: W = {c + L u : ||u|| <= 1}, L L^T = M, the
            ``matrix`` given to :meth:`ellipsoid` (None for a polytope). ``shape`` is an older
            name of this field, kept as a read-only alias.
        kind: "polytope" or "ellipsoid". Static.

    ``repr(W)`` is a call of the constructor that rebuilds it (``eval(repr(W))`` is the same set;
    a polytope of more than 256 vertices prints a summary in angle brackets instead).

    Examples:
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.1], [1.0, 1.0, 0.1])    # (f_x, f_y, tau)
        >>> W.dim, W.vertices.shape, float(W.support(jnp.array([1.0, 1.0, 10.0])))
        (3, (8, 3), 3.0)
        >>> E = rg.WrenchSet.ellipsoid([0.0, -1.0, 0.0], np.diag([4.0, 1.0, 0.25]))
        >>> float(E.support(jnp.array([1.0, 0.0, 0.0]))), E.matrix.diagonal().tolist()
        (2.0, [4.0, 1.0, 0.25])
        >>> E + [0.0, 1.0, 0.0]                              # translated by a wrench
        WrenchSet.ellipsoid(center=[0.0, 0.0, 0.0],
                            matrix=[[4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.25]])
        >>> rg.WrenchSet.point([0.0, -9.81, 0.0])
        WrenchSet.from_vertices([[0.0, -9.81, 0.0]])
    """

    vertices: Wrenches | None
    center: Wrench | None
    factor: WrenchMatrix | None
    kind: str = dataclasses.field(default="polytope", metadata=dict(static=True))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_vertices(cls, vertices: WrenchesLike | WrenchLike) -> WrenchSet:
        """W = conv(vertices); any finite set (m, r), r in {3, 6}: a point, a segment, a polytope.

        Repeated rows are kept (they are harmless); interior points are kept too (exactness does
        not need hull vertices, only speed does).
        """
        if is_traced(vertices):
            V = jnp.asarray(vertices, default_float())
        else:
            V = as_array(_as_float(vertices, "vertices"))
        if V.ndim == 1:
            V = V[None, :]
        if V.ndim != 2 or V.shape[-1] not in (3, 6) or V.shape[0] == 0:
            raise ValueError(
                f"vertices: expected shape (m, 3) planar or (m, 6) spatial with m >= 1, got "
                f"{V.shape}"
            )
        if not is_traced(V) and not np.all(np.isfinite(np.asarray(V))):
            raise ValueError("vertices: contain NaN or inf")
        return cls(V, None, None, "polytope")

    @classmethod
    def point(cls, w: WrenchLike) -> WrenchSet:
        """A single wrench (r,)."""
        if is_traced(w):
            return cls.from_vertices(jnp.asarray(w)[None, :])
        w = _as_float(w, "w")
        if w.ndim != 1:
            raise ValueError(f"w: expected one wrench of shape (3,) or (6,), got {w.shape}")
        return cls.from_vertices(w[None, :])

    @classmethod
    def box(cls, lower: WrenchLike, upper: WrenchLike) -> WrenchSet:
        """The axis-aligned box lower <= w <= upper (componentwise); 2^(#nondegenerate) vertices."""
        lo = _as_float(lower, "lower")
        hi = _as_float(upper, "upper")
        if lo.shape != hi.shape or lo.ndim != 1 or lo.shape[0] not in (3, 6):
            raise ValueError(
                f"lower/upper: expected two vectors of length 3 or 6, got {lo.shape} and {hi.shape}"
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("lower/upper: must be finite")
        if np.any(lo > hi):
            raise ValueError(f"lower: must be <= upper componentwise, got {lo} > {hi}")
        free = np.flatnonzero(hi > lo)
        V = np.tile(lo, (2 ** len(free), 1))
        for row, bits in enumerate(itertools.product((0, 1), repeat=len(free))):
            V[row, free] = np.where(np.array(bits, bool), hi[free], lo[free])
        return cls.from_vertices(V)

    @classmethod
    def from_halfspaces(cls, A: HalfspacesLike, b: OffsetsLike) -> WrenchSet:
        """The polytope {w : A w <= b}, by exact vertex enumeration (qhull's half-space
        intersection, scipy.spatial.HalfspaceIntersection).

        Lower-dimensional polytopes (written with pairs of opposite inequalities, e.g. a torque
        interval with zero force) are fine: the implicit equalities are found by LPs and the
        intersection is taken in their affine hull.

        Raises:
            ValueError: when the set is empty or unbounded, for non-finite data, and when the
                polytope is too large: more than 10 000 vertices (or an input whose
                upper-bound-theorem vertex count exceeds 100x that). A smooth set is better
                written as :meth:`ellipsoid`.
        """
        A = _as_float(A, "A")
        b = _as_float(b, "b")
        if A.ndim != 2 or A.shape[1] not in (3, 6) or b.shape != (A.shape[0],) or A.shape[0] == 0:
            raise ValueError(f"A, b: expected A (n, 3|6) and b (n,) with n >= 1, got {A.shape} "
                             f"and {b.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
            raise ValueError("A, b: must be finite")
        V = _halfspace_vertices(A, b)
        return cls.from_vertices(V)

    @classmethod
    def ellipsoid(cls, center: WrenchLike, matrix: WrenchMatrixLike) -> WrenchSet:
        """The ellipsoid {w : (w - c)^T M^{-1} (w - c) <= 1} for a symmetric PSD ``matrix`` M.

        (M = diag(a_j^2) gives semi-axes a_j; a singular PSD M gives a flat ellipsoid.) Stored as
        c + L u with L L^T = M, ||u|| <= 1.
        """
        c = _as_float(center, "center")
        M = _as_float(matrix, "matrix")
        if c.ndim != 1 or c.shape[0] not in (3, 6) or M.shape != (c.shape[0], c.shape[0]):
            raise ValueError(
                f"center/matrix: expected (r,) and (r, r) with r in (3, 6), got {c.shape} and "
                f"{M.shape}"
            )
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(M))):
            raise ValueError("center/matrix: must be finite")
        # equilibrate first: M = D Me D with D = sqrt(diag M). A change of length unit scales the
        # torque rows and columns of M by s and s^2 (entries 1e-1 next to 1e15 in micrometres);
        # an eigendecomposition of M itself loses the small eigenvalues (absolute error eps ||M||)
        # and with them the force extents, while Me is unit-free
        d = np.sqrt(np.clip(np.diag(M), 0.0, None))
        d = np.where(d > 0, d, 1.0)
        Me = M / d[:, None] / d[None, :]
        if not np.allclose(Me, Me.T, atol=1e-12 * max(1.0, np.abs(Me).max())):
            raise ValueError("matrix: must be symmetric")
        evals, evecs = np.linalg.eigh((Me + Me.T) / 2)
        if evals.min() < -1e-12 * max(1.0, evals.max()):
            raise ValueError(f"matrix: must be positive semidefinite (eigenvalue {evals.min()})")
        L = d[:, None] * evecs * np.sqrt(np.clip(evals, 0.0, None))
        dt = default_float()
        return cls(None, jnp.asarray(c, dt), jnp.asarray(L, dt), "ellipsoid")

    @property
    def shape(self) -> WrenchMatrix | None:
        """Older name of :attr:`factor` (the ellipsoid's L, not an array shape)."""
        return self.factor

    @property
    def matrix(self) -> WrenchMatrix | None:
        """(r, r) an ellipsoid's M = L L^T (the constructor's ``matrix``); None for a polytope."""
        if self.factor is None:
            return None
        return self.factor @ jnp.swapaxes(self.factor, -1, -2)

    @classmethod
    def force_at(cls, force: VectorLike, point: VectorLike) -> WrenchSet:
        """The single wrench of a force [N] acting at ``point`` (object frame), e.g. gravity at the
        centre of mass: (f, x x f)."""
        f = _as_float(force, "force")
        x = _as_float(point, "point")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(x))):
            raise ValueError("force/point: must be finite")
        if f.shape == (2,) and x.shape == (2,):
            w = np.array([f[0], f[1], x[0] * f[1] - x[1] * f[0]])
        elif f.shape == (3,) and x.shape == (3,):
            w = np.concatenate([f, np.cross(x, f)])
        else:
            raise ValueError(f"force/point: expected two 2-vectors or two 3-vectors, got {f.shape}")
        return cls.point(w)

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """r: 3 (planar) or 6 (spatial)."""
        arr = self.vertices if self.kind == "polytope" else self.center
        return arr.shape[-1]

    @property
    def is_polytope(self) -> bool:
        return self.kind == "polytope"

    def require_vertices(self) -> Wrenches:
        """The vertices, or a ValueError for an ellipsoid (which has none)."""
        if self.kind != "polytope":
            raise ValueError(
                "wrenches: an ellipsoid has no vertices; this operation needs a polytope "
                "(use WrenchSet.from_vertices / box, or sample the ellipsoid)"
            )
        return self.vertices

    # ------------------------------------------------------------------ operations
    def support(self, directions: Directions) -> Values:
        """h_W(l) = max_{w in W} l . w for directions (..., r)."""
        l = jnp.asarray(directions)
        if l.shape[-1:] != (self.dim,):
            raise ValueError(f"directions: expected a trailing axis of size {self.dim}, got "
                             f"shape {l.shape}")
        if self.kind == "polytope":
            return jnp.max(jnp.einsum("...r,mr->...m", l, self.vertices), axis=-1)
        lin = jnp.einsum("...r,r->...", l, self.center)
        return lin + _safe_norm(jnp.einsum("...r,rq->...q", l, self.factor))

    def maximizer(self, direction: WrenchLike) -> Wrench:
        """A wrench attaining h_W(direction)."""
        l = jnp.asarray(direction)
        if self.kind == "polytope":
            return self.vertices[jnp.argmax(self.vertices @ l)]
        u = self.factor.T @ l
        n = jnp.linalg.norm(u)
        return self.center + jnp.where(n > 0, self.factor @ (u / jnp.where(n > 0, n, 1.0)), 0.0)

    def sample(self, key: Array, n: int) -> Wrenches:
        """n random wrenches in W (uniform mixture weights on vertices / uniform in the ball)."""
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n: expected an int >= 0, got {n!r}")
        if self.kind == "polytope":
            lam = jax.random.dirichlet(key, jnp.ones(self.vertices.shape[0]), (n,))
            return lam.astype(self.vertices.dtype) @ self.vertices
        k1, k2 = jax.random.split(key)
        r = self.dim
        g = jax.random.normal(k1, (n, r), self.center.dtype)
        g = g / jnp.linalg.norm(g, axis=-1, keepdims=True)
        rad = jax.random.uniform(k2, (n, 1), self.center.dtype) ** (1.0 / r)
        return self.center[None, :] + (rad * g) @ self.factor.T

    def scale(self, s: float | Scalar) -> WrenchSet:
        """s W (about the origin of wrench space); s a finite number (negative flips W)."""
        if not is_traced(s):
            try:
                sv = np.asarray(s, np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"s: expected a finite number, got {s!r}") from None
            if sv.shape != () or not np.isfinite(sv):
                raise ValueError(f"s: expected a finite number (a scalar), got {s!r}")
        if self.kind == "polytope":
            return WrenchSet(self.vertices * s, None, None, "polytope")
        return WrenchSet(None, self.center * s, self.factor * s, "ellipsoid")

    def __rmul__(self, s):
        return self.scale(s)

    def __mul__(self, s):
        return self.scale(s)

    def translate(self, w0: WrenchLike) -> WrenchSet:
        """The Minkowski sum W + {w0}, e.g. a disturbance box plus gravity; w0 of shape (r,)."""
        if not is_traced(w0):
            w0 = _as_float(w0, "w0")
            if w0.shape != (self.dim,):
                raise ValueError(f"w0: expected a wrench of shape ({self.dim},), got {w0.shape}"
                                 " (no broadcasting)")
            if not np.all(np.isfinite(w0)):
                raise ValueError("w0: contains NaN or inf")
        w0 = jnp.asarray(w0)
        if w0.shape != (self.dim,):
            raise ValueError(f"w0: expected a wrench of shape ({self.dim},), got {w0.shape}")
        if self.kind == "polytope":
            return WrenchSet(self.vertices + w0[None, :], None, None, "polytope")
        return WrenchSet(None, self.center + w0, self.factor, "ellipsoid")

    def __add__(self, other):
        if isinstance(other, WrenchSet):
            if other.kind == "polytope" and other.vertices.shape[0] == 1:
                return self.translate(other.vertices[0])
            if self.kind == "polytope" and self.vertices.shape[0] == 1:
                return other.translate(self.vertices[0])
            if self.kind == "polytope" and other.kind == "polytope":
                V = (self.vertices[:, None, :] + other.vertices[None, :, :]).reshape(-1, self.dim)
                return WrenchSet.from_vertices(V)
            raise ValueError(
                "wrenches: Minkowski sum with an ellipsoid is only defined with a point"
            )
        return self.translate(other)

    __radd__ = __add__

    def __repr__(self):
        arr = self.vertices if self.kind == "polytope" else self.center
        if self.kind == "polytope":
            ok = not is_traced(arr) and arr.ndim == 2 and arr.shape[0] <= _REPR_VERTICES
            if not ok:
                return (f"<WrenchSet.from_vertices: {arr.shape[-2]} vertices in {arr.shape[-1]}-D"
                        f"{', traced' if is_traced(arr) else ''}, shape {tuple(arr.shape)}>")
            return f"WrenchSet.from_vertices({_floats(self.vertices)})"
        if is_traced(arr) or arr.ndim != 1:
            return f"<WrenchSet.ellipsoid: {arr.shape[-1]}-D, shape {tuple(arr.shape)}>"
        L = np.asarray(self.factor, np.float64)
        return f"WrenchSet.ellipsoid(center={_floats(self.center)}, matrix={_floats(L @ L.T)})"


#: polytopes with more vertices print a summary instead of their constructor call
_REPR_VERTICES = 256


def _floats(x) -> str:
    """Nested lists of Python floats (their repr round-trips exactly)."""
    return repr(np.asarray(x, np.float64).tolist())


def _halfspace_vertices(A, b, tol=1e-9):
    """Vertices (m, r) of the bounded polytope {x : A x <= b} (ValueError if empty/unbounded)."""
    import scipy.optimize
    import scipy.spatial

    n, r = A.shape
    nrm = np.linalg.norm(A, axis=1)
    zero = nrm == 0
    if np.any(zero & (b < 0)):
        raise ValueError("A, b: the polytope {w : A w <= b} is empty (a row 0 <= b_i < 0)")
    A, b, nrm = A[~zero], b[~zero], nrm[~zero]
    A, b = A / nrm[:, None], b / nrm  # unit rows: b_i is a distance
    scale = max(1.0, float(np.abs(b).max()) if b.size else 1.0)
    ubt = _max_vertices_ubt(A.shape[0], r)
    if ubt > 100 * _MAX_VERTICES:
        raise ValueError(
            f"A, b: {A.shape[0]} half-spaces in {r}-D may have up to {ubt} vertices (more than "
            f"{100 * _MAX_VERTICES}); too large for a vertex representation. Use fewer facets, "
            "WrenchSet.ellipsoid, or a box that contains the set")

    def lp(c, A_ub, b_ub, bounds=None):
        return scipy.optimize.linprog(c, A_ub=A_ub, b_ub=b_ub, method="highs",
                                      bounds=bounds or [(None, None)] * len(c))

    # bounded <=> max / min of every coordinate is finite; empty <=> LP infeasible
    for j in range(r):
        for sgn in (1.0, -1.0):
            c = np.zeros(r)
            c[j] = -sgn
            res = lp(c, A, b)
            if res.status == 2:
                raise ValueError("A, b: the polytope {w : A w <= b} is empty")
            if res.status == 3:
                raise ValueError(
                    "A, b: the set {w : A w <= b} is unbounded; a wrench set must be bounded")
    # implicit equalities: rows whose slack is zero on the whole set (max slack = 0)
    eq = np.zeros(A.shape[0], bool)
    # one Chebyshev LP first: a strictly interior point means no equalities
    res = lp(np.r_[np.zeros(r), -1.0], np.hstack([A, np.ones((A.shape[0], 1))]), b,
             [(None, None)] * r + [(None, scale)])
    if res.x[-1] <= tol * scale:
        for i in range(A.shape[0]):
            res_i = lp(A[i], A, b)  # min a_i x: max slack b_i - a_i x
            eq[i] = b[i] - res_i.fun <= tol * scale
    if np.any(eq):
        Ae, be = A[eq], b[eq]
        x0 = np.linalg.lstsq(Ae, be, rcond=None)[0]
        _, sv, vt = np.linalg.svd(Ae)
        rank = int(np.sum(sv > tol * sv[0]))
        N = vt[rank:].T  # (r, d) basis of the affine hull's direction space
    else:
        x0, N = np.zeros(r), np.eye(r)
    d = N.shape[1]
    if d == 0:
        return x0[None]
    Ai, bi = A[~eq] @ N, b[~eq] - A[~eq] @ x0
    keep = np.linalg.norm(Ai, axis=1) > tol
    Ai, bi = Ai[keep], bi[keep]
    if d == 1:
        ys = []
        for sgn in (1.0, -1.0):
            res = lp(np.array([-sgn]), Ai, bi)
            ys.append(res.x[0])
        Y = np.array(ys)[:, None]
    else:
        nr = np.linalg.norm(Ai, axis=1)
        res = lp(np.r_[np.zeros(d), -1.0], np.hstack([Ai, nr[:, None]]), bi,
                 [(None, None)] * d + [(None, scale)])
        interior = res.x[:d]
        try:
            hs = scipy.spatial.HalfspaceIntersection(np.hstack([Ai, -bi[:, None]]), interior)
        except scipy.spatial.QhullError as e:
            raise ValueError(f"A, b: degenerate half-spaces, qhull failed: {e}") from None
        # every intersection is a vertex (one per facet of the dual hull; a degenerate vertex
        # repeats and is merged below). A ConvexHull pass to prune them cost 35x more in 6-D.
        Y = hs.intersections
    V = x0[None] + Y @ N.T
    V = np.unique(np.round(V / scale, 12), axis=0) * scale
    if V.shape[0] > _MAX_VERTICES:
        raise ValueError(
            f"A, b: the polytope has {V.shape[0]} vertices (more than {_MAX_VERTICES}); the bound "
            "is evaluated at every vertex. Use fewer facets, WrenchSet.ellipsoid, or a box that "
            "contains the set")
    return V


def _safe_norm(x):
    sq = jnp.sum(x * x, axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


jax.tree_util.register_dataclass(
    WrenchSet, data_fields=["vertices", "center", "factor"], meta_fields=["kind"]
)


def box_of(W: WrenchSet):
    """(center, radius) as float64 numpy when W's vertices are exactly an axis-aligned box
    (e.g. :meth:`WrenchSet.box`), else None (also for an ellipsoid or a traced W). A box's support
    function is closed-form, h_W(d) = c . d + sum_q r_q |d_q|: the solvers use it instead of the
    2^r vertices."""
    if not W.is_polytope:
        return None
    try:
        V = np.asarray(W.vertices, np.float64)
    except (TypeError, jax.errors.TracerArrayConversionError,
            jax.errors.ConcretizationTypeError):
        return None
    lo, hi = V.min(axis=0), V.max(axis=0)
    free = np.flatnonzero(hi > lo)
    if V.shape[0] != 2 ** len(free):
        return None
    on = np.isclose(V, lo[None]) | np.isclose(V, hi[None])
    if not on.all():
        return None
    keys = {tuple((np.isclose(v[free], hi[free])).tolist()) for v in V}
    if len(keys) != V.shape[0]:
        return None
    return (lo + hi) / 2, (hi - lo) / 2
