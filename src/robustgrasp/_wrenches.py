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

from ._numerics import default_float, is_traced

__all__ = ["WrenchSet"]


@dataclasses.dataclass(frozen=True)
class WrenchSet:
    """A compact convex set of wrenches, a pytree.

    Build it with :meth:`box`, :meth:`from_vertices`, :meth:`from_halfspaces`, :meth:`ellipsoid`
    or :meth:`point`. A polytope keeps ``vertices`` (m, r); an ellipsoid
    {c + L u : ||u|| <= 1} keeps ``center`` (r,) and ``shape`` L (r, r).
    """

    vertices: jax.Array | None
    center: jax.Array | None
    shape: jax.Array | None
    kind: str = dataclasses.field(default="polytope", metadata=dict(static=True))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_vertices(cls, vertices) -> WrenchSet:
        """W = conv(vertices); any finite set (m, r), r in {3, 6}: a point, a segment, a polytope.

        Repeated rows are kept (they are harmless); interior points are kept too (exactness does
        not need hull vertices, only speed does).
        """
        V = jnp.asarray(vertices, default_float())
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
    def point(cls, w) -> WrenchSet:
        """A single wrench."""
        return cls.from_vertices(jnp.asarray(w)[None, :])

    @classmethod
    def box(cls, lower, upper) -> WrenchSet:
        """The axis-aligned box lower <= w <= upper (componentwise); 2^(#nondegenerate) vertices."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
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
    def from_halfspaces(cls, A, b) -> WrenchSet:
        """The polytope {w : A w <= b}, by exact vertex enumeration (every r-subset of facets).

        Raises ValueError when the set is empty or unbounded. Lower-dimensional polytopes (written
        with pairs of opposite inequalities, e.g. a torque interval with zero force) are fine.
        """
        A = np.asarray(A, np.float64)
        b = np.asarray(b, np.float64)
        if A.ndim != 2 or A.shape[1] not in (3, 6) or b.shape != (A.shape[0],):
            raise ValueError(f"A, b: expected A (n, 3|6) and b (n,), got {A.shape} and {b.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
            raise ValueError("A, b: must be finite")
        from scipy.optimize import linprog

        r = A.shape[1]
        # bounded <=> max / min of every coordinate is finite; empty <=> LP infeasible
        for j in range(r):
            for s in (1.0, -1.0):
                c = np.zeros(r)
                c[j] = -s
                res = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * r, method="highs")
                if res.status == 2:
                    raise ValueError("A, b: the polytope {w : A w <= b} is empty")
                if res.status == 3:
                    raise ValueError(
                        "A, b: the set {w : A w <= b} is unbounded; a wrench set must be bounded"
                    )
        n = A.shape[0]
        scale = max(1.0, np.abs(b).max())
        verts = []
        for S in itertools.combinations(range(n), r):
            M = A[list(S)]
            if abs(np.linalg.det(M)) < 1e-12 * np.prod(np.linalg.norm(M, axis=1)):
                continue
            x = np.linalg.solve(M, b[list(S)])
            if np.all(A @ x <= b + 1e-9 * scale):
                verts.append(x)
        V = np.unique(np.round(np.array(verts), 12), axis=0)
        return cls.from_vertices(V)

    @classmethod
    def ellipsoid(cls, center, matrix) -> WrenchSet:
        """The ellipsoid {w : (w - c)^T M^{-1} (w - c) <= 1} for a symmetric PSD ``matrix`` M.

        (M = diag(a_j^2) gives semi-axes a_j; a singular PSD M gives a flat ellipsoid.) Stored as
        c + L u with L L^T = M, ||u|| <= 1.
        """
        c = np.asarray(center, np.float64)
        M = np.asarray(matrix, np.float64)
        if c.ndim != 1 or c.shape[0] not in (3, 6) or M.shape != (c.shape[0], c.shape[0]):
            raise ValueError(
                f"center/matrix: expected (r,) and (r, r) with r in (3, 6), got {c.shape} and "
                f"{M.shape}"
            )
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(M))):
            raise ValueError("center/matrix: must be finite")
        if not np.allclose(M, M.T, atol=1e-12 * max(1.0, np.abs(M).max())):
            raise ValueError("matrix: must be symmetric")
        evals, evecs = np.linalg.eigh(M)
        if evals.min() < -1e-12 * max(1.0, evals.max()):
            raise ValueError(f"matrix: must be positive semidefinite (eigenvalue {evals.min()})")
        L = evecs * np.sqrt(np.clip(evals, 0.0, None))
        dt = default_float()
        return cls(None, jnp.asarray(c, dt), jnp.asarray(L, dt), "ellipsoid")

    @classmethod
    def force_at(cls, force, point) -> WrenchSet:
        """The single wrench of a force [N] acting at ``point`` (object frame), e.g. gravity at the
        centre of mass: (f, x x f)."""
        f = np.asarray(force, np.float64)
        x = np.asarray(point, np.float64)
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

    def require_vertices(self) -> jax.Array:
        """The vertices, or a ValueError for an ellipsoid (which has none)."""
        if self.kind != "polytope":
            raise ValueError(
                "wrenches: an ellipsoid has no vertices; this operation needs a polytope "
                "(use WrenchSet.from_vertices / box, or sample the ellipsoid)"
            )
        return self.vertices

    # ------------------------------------------------------------------ operations
    def support(self, directions) -> jax.Array:
        """h_W(l) = max_{w in W} l . w for directions (..., r)."""
        l = jnp.asarray(directions)
        if self.kind == "polytope":
            return jnp.max(jnp.einsum("...r,mr->...m", l, self.vertices), axis=-1)
        lin = jnp.einsum("...r,r->...", l, self.center)
        return lin + _safe_norm(jnp.einsum("...r,rq->...q", l, self.shape))

    def maximizer(self, direction) -> jax.Array:
        """A wrench attaining h_W(direction)."""
        l = jnp.asarray(direction)
        if self.kind == "polytope":
            return self.vertices[jnp.argmax(self.vertices @ l)]
        u = self.shape.T @ l
        n = jnp.linalg.norm(u)
        return self.center + jnp.where(n > 0, self.shape @ (u / jnp.where(n > 0, n, 1.0)), 0.0)

    def sample(self, key, n) -> jax.Array:
        """n random wrenches in W (uniform mixture weights on vertices / uniform in the ball)."""
        if self.kind == "polytope":
            lam = jax.random.dirichlet(key, jnp.ones(self.vertices.shape[0]), (n,))
            return lam.astype(self.vertices.dtype) @ self.vertices
        k1, k2 = jax.random.split(key)
        r = self.dim
        g = jax.random.normal(k1, (n, r), self.center.dtype)
        g = g / jnp.linalg.norm(g, axis=-1, keepdims=True)
        rad = jax.random.uniform(k2, (n, 1), self.center.dtype) ** (1.0 / r)
        return self.center[None, :] + (rad * g) @ self.shape.T

    def scale(self, s) -> WrenchSet:
        """s W (about the origin of wrench space)."""
        if self.kind == "polytope":
            return WrenchSet(self.vertices * s, None, None, "polytope")
        return WrenchSet(None, self.center * s, self.shape * s, "ellipsoid")

    def __rmul__(self, s):
        return self.scale(s)

    def __mul__(self, s):
        return self.scale(s)

    def translate(self, w0) -> WrenchSet:
        """The Minkowski sum W + {w0}, e.g. a disturbance box plus gravity."""
        w0 = jnp.asarray(w0)
        if isinstance(w0, WrenchSet):  # pragma: no cover - handled in __add__
            raise TypeError
        if self.kind == "polytope":
            return WrenchSet(self.vertices + w0[None, :], None, None, "polytope")
        return WrenchSet(None, self.center + w0, self.shape, "ellipsoid")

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
        if self.kind == "polytope":
            return f"WrenchSet.polytope(dim={self.dim}, n_vertices={self.vertices.shape[0]})"
        return f"WrenchSet.ellipsoid(dim={self.dim})"


def _safe_norm(x):
    sq = jnp.sum(x * x, axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


jax.tree_util.register_dataclass(
    WrenchSet, data_fields=["vertices", "center", "shape"], meta_fields=["kind"]
)
