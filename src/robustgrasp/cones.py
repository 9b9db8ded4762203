"""Polyhedral convex cones: pos / lin / conv, edge and face forms, the supplementary cone.

This is Mason's lecture 13 (Mechanics of Manipulation) as a small numpy/scipy module.
It is *analysis* code (exact combinatorics, LPs, qhull), not jitted: use it to inspect a grasp, to
certify force closure, or as a reference in tests. Vectors live in R^n, n >= 1 (wrench and twist
space: n = 3 planar, 6 spatial); the pairing is the plain dot product, which for robustgrasp's
coordinate orders (wrench (f, tau), twist (v, omega)) *is* the reciprocal product (power).

Representations (Mason eqs. (3), (7), (8)):

* edge form  C = pos{e_i} = {sum k_i e_i : k_i >= 0};
* face form  C = cap half(n_i), half(n) = {x : n . x >= 0} (inward normals).

Every polyhedral cone splits as C = L + C_p with L = C cap -C its lineality space and C_p a
*pointed* cone in Q = span(C) cap L^perp. The conversion computes this structure once:

1. the span of the generators (SVD);
2. L from one LP (scipy HiGHS): maximise sum t_i, 0 <= t_i <= min(1, lambda_i),
   sum lambda_i e_i = 0, lambda >= 0. The optimum has t_i = 1 exactly for the generators inside L
   (a positive combination of generators vanishing with weight on e_i exists iff -e_i in C) and 0
   for the others, so the threshold 1/2 is not a tolerance;
3. the pointed part is cut by the hyperplane c . x = 1, c found by an LP that maximises
   min_i c . e_i / |e_i| (c is in the interior of the dual cone), and the (q-1)-dimensional section
   is handed to qhull; its facets lift to the cone's facet normals, its vertices to the extreme
   rays.

The minimal edge set is then {extreme rays of C_p} + (l + 1) vectors positively spanning L (a
simplex; l = dim L), and the minimal face set is {facet normals of C_p in Q} + (n - d + 1) vectors
positively spanning span(C)^perp (d = dim span C). These counts are Mason's: a line has 2 edges,
a plane or a half-plane 3, a wedge, a half-space or the whole of R^3 4 (the lecture's figure).
The polar (Mason's supplementary cone, eq. (9)) swaps the two forms *exactly*, with no computation:
supp(pos{e_i}) = cap half(e_i) and supp(cap half(n_i)) = pos{n_i} (eq. (11)); the structure of a
face-form cone is that of its polar with the roles of span/lineality and rays/facets exchanged.

Tolerance: ``tol`` (default 1e-9) is relative. Generators are normalised first; a singular value
below ``tol * s_max`` is zero. A singular value within a factor 1e3 of ``tol`` (relative value in
[1e-3 tol, 1e3 tol]) makes the rank ambiguous: that input is *degenerate* and raises ValueError,
as does a pointed part whose section cannot be formed (dual-interior LP value below 1e3 tol) or
that qhull rejects. Membership tests accept n . x >= -tol |x|.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import numpy as np

from ._typing import Vectors, VectorsLike

__all__ = [
    "Cone",
    "ConeType",
    "Polytope",
    "DEFAULT_TOL",
    "pos",
    "lin",
    "conv",
    "half",
    "positively_spans",
]

#: relative tolerance of rank decisions and membership tests (module docstring)
DEFAULT_TOL = 1e-9
# a singular value in [tol / _AMBIG, tol * _AMBIG] (relative) makes the rank ambiguous
_AMBIG = 1e3


# ----------------------------------------------------------------------------- helpers
def _as_vectors(x, name: str, dim: int | None) -> np.ndarray:
    """(m, n) float64 array of vectors; a single (n,) vector is one row. Validates."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected an array of numbers ({e})") from None
    if a.ndim == 1:
        if a.shape[0] == 0 and dim is not None:
            a = a.reshape(0, dim)
        else:
            a = a[None, :]
    if a.ndim != 2:
        raise ValueError(f"{name}: expected an array of vectors of shape (m, n), got {a.shape}")
    if dim is not None and a.shape[1] != dim:
        raise ValueError(f"{name}: vectors have dimension {a.shape[1]}, expected dim={dim}")
    if a.shape[1] < 1:
        raise ValueError(f"{name}: vectors must have dimension n >= 1 (pass dim= for no vectors)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return a


def _normalise(a: np.ndarray, tol: float) -> np.ndarray:
    """Unit rows; rows of norm <= tol * (largest norm) are zero vectors and are dropped.

    pos of a zero vector is the origin, so dropping it does not change the cone (Mason: pos of
    the empty set is the origin); scale does not matter either.
    """
    if a.shape[0] == 0:
        return a
    # norms of a / max|a| (no overflow for entries ~1e160, no underflow for ~1e-160), compared
    # in log space: nrm_i = m_i * ||a_i / m_i||
    m = np.max(np.abs(a), axis=1)
    nz = m > 0
    if not np.any(nz):
        return a[:0]
    u = np.zeros_like(a)
    u[nz] = a[nz] / m[nz, None]
    un = np.linalg.norm(u, axis=1)
    lognrm = np.full(a.shape[0], -np.inf)
    lognrm[nz] = np.log(m[nz]) + np.log(un[nz])
    keep = lognrm > np.log(tol) + lognrm.max()
    return u[keep] / un[keep, None]


def _row_space(a: np.ndarray, n: int, tol: float, name: str):
    """Orthonormal bases (d, n) of the row space of ``a`` and (n - d, n) of its complement."""
    if a.shape[0] == 0:
        return np.zeros((0, n)), np.eye(n)
    _, s, vt = np.linalg.svd(a, full_matrices=True)
    rel = s / s[0] if s[0] > 0 else s
    amb = (rel >= tol / _AMBIG) & (rel <= tol * _AMBIG)
    if np.any(amb):
        raise ValueError(
            f"{name}: degenerate input, the rank is ambiguous (relative singular value "
            f"{rel[amb][0]:.3g} lies within a factor {_AMBIG:g} of tol={tol:g})"
        )
    d = int(np.sum(rel > tol))
    return vt[:d], vt[d:]


def _simplex(basis: np.ndarray) -> np.ndarray:
    """l + 1 unit vectors positively spanning the subspace with orthonormal basis (l, n)."""
    if basis.shape[0] == 0:
        return basis
    last = -basis.sum(axis=0)
    return np.vstack([basis, last / np.linalg.norm(last)])


def _dedupe(v: np.ndarray, tol: float) -> np.ndarray:
    """Drop (near-)duplicate unit vectors, keeping the first of each cluster."""
    out: list[np.ndarray] = []
    for x in v:
        if not any(np.linalg.norm(x - y) <= tol for y in out):
            out.append(x)
    return np.array(out).reshape(-1, v.shape[1])


def _linprog(c, **kw):
    import scipy.optimize

    res = scipy.optimize.linprog(c, method="highs", **kw)
    return res


@dataclasses.dataclass(frozen=True)
class _Structure:
    """C = L + C_p: span(C), its complement, L, L^perp, extreme rays and facets of C_p.

    ``rays`` and ``facets`` are unit vectors in Q = span(C) cap L^perp (in R^n coordinates).
    """

    span: np.ndarray
    span_perp: np.ndarray
    lin: np.ndarray
    lin_perp: np.ndarray
    rays: np.ndarray
    facets: np.ndarray

    def dual(self) -> _Structure:
        # supp(C) has lineality span(C)^perp, span L^perp, rays = facets of C_p and vice versa
        return _Structure(
            span=self.lin_perp,
            span_perp=self.lin,
            lin=self.span_perp,
            lin_perp=self.span,
            rays=self.facets,
            facets=self.rays,
        )


def _pos_structure(vectors: np.ndarray, n: int, tol: float, name: str) -> _Structure:
    """The structure of pos(vectors) (module docstring, steps 1-3)."""
    import scipy.spatial

    e = _normalise(vectors, tol)
    empty = np.zeros((0, n))
    span, span_perp = _row_space(e, n, tol, name)
    d = span.shape[0]
    if d == 0:
        return _Structure(empty, np.eye(n), empty, np.eye(n), empty, empty)

    # -- lineality: one LP, variables (lambda (m), t (m)); maximise sum t
    m = e.shape[0]
    cost = np.concatenate([np.zeros(m), -np.ones(m)])
    a_ub = np.hstack([-np.eye(m), np.eye(m)])  # t - lambda <= 0
    a_eq = np.hstack([e.T, np.zeros((n, m))])  # sum lambda_i e_i = 0
    res = _linprog(
        cost,
        A_ub=a_ub,
        b_ub=np.zeros(m),
        A_eq=a_eq,
        b_eq=np.zeros(n),
        bounds=[(0, None)] * m + [(0, 1)] * m,
    )
    if res.status != 0:
        raise ValueError(f"{name}: the lineality LP failed ({res.message})")
    in_lin = res.x[m:] > 0.5
    lin, _ = _row_space(e[in_lin], n, tol, name)
    l_dim = lin.shape[0]
    # orthonormal basis of L^perp (complement in R^n)
    lin_perp = _complement(lin, n)

    # -- Q = span cap L^perp; projector P_span - P_lin (L is inside span)
    proj = span.T @ span - lin.T @ lin
    w, v = np.linalg.eigh(proj)
    q = d - l_dim
    q_basis = v[:, np.argsort(w)[::-1][:q]].T  # (q, n)
    if q == 0:
        return _Structure(span, span_perp, lin, lin_perp, empty, empty)

    p = e[~in_lin] @ q_basis.T  # generators in Q coordinates
    pn = np.linalg.norm(p, axis=1)
    p = p[pn > tol]
    if p.shape[0] == 0:
        raise ValueError(f"{name}: degenerate input (pointed part lost in projection)")
    p = p / np.linalg.norm(p, axis=1, keepdims=True)

    if q == 1:
        if np.any(p[:, 0] < 0) and np.any(p[:, 0] > 0):
            raise ValueError(f"{name}: degenerate input (inconsistent lineality)")
        u = np.sign(p[0, 0]) * q_basis[0]
        return _Structure(span, span_perp, lin, lin_perp, u[None], u[None])

    # -- a direction c in the interior of the dual of C_p: max s, p_i . c >= s, |c|_inf <= 1
    cost = np.zeros(q + 1)
    cost[-1] = -1.0
    res = _linprog(
        cost,
        A_ub=np.hstack([-p, np.ones((p.shape[0], 1))]),
        b_ub=np.zeros(p.shape[0]),
        bounds=[(-1, 1)] * q + [(None, 1)],
    )
    if res.status != 0 or res.x[-1] <= tol * _AMBIG:
        raise ValueError(
            f"{name}: degenerate input: the pointed part is not pointed to tolerance "
            f"(dual-interior LP value {None if res.status else res.x[-1]})"
        )
    c = res.x[:q]
    y = p / (p @ c)[:, None]  # section points, c . y = 1
    # orthonormal basis of c^perp in R^q
    _, _, vt = np.linalg.svd(c[None, :], full_matrices=True)
    bc = vt[1:]  # (q - 1, q)
    z = y @ bc.T  # (m', q - 1)
    if q == 2:
        zz = z[:, 0]
        imin, imax = int(np.argmin(zz)), int(np.argmax(zz))
        eqs = np.array([[-1.0, zz[imin]], [1.0, -zz[imax]]])  # a z + b <= 0 inside
        verts = np.array(sorted({imin, imax}))
    else:
        try:
            hull = scipy.spatial.ConvexHull(z)
        except scipy.spatial.QhullError as err:
            raise ValueError(f"{name}: degenerate input, qhull failed on the section: {err}")
        eqs = hull.equations
        verts = hull.vertices
    a, b = eqs[:, :-1], eqs[:, -1]
    normals = -(a @ bc + b[:, None] * c[None, :])  # n . y >= 0 on the cone, in R^q
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals = _dedupe(normals, 1e-7)
    # extreme rays: hull vertices active on >= q - 1 independent facets (drops qhull's
    # near-coplanar vertices, which are not extreme)
    act_tol = 1e-9 * max(1.0, np.abs(y).max())
    rays = []
    for i in verts:
        act = normals[np.abs(normals @ y[i]) <= act_tol]
        if act.shape[0] >= q - 1 and np.linalg.matrix_rank(act, tol=1e-7) >= q - 1:
            rays.append(p[i])
    rays = _dedupe(np.array(rays).reshape(-1, q), 1e-7)
    return _Structure(span, span_perp, lin, lin_perp, rays @ q_basis, normals @ q_basis)


def _complement(basis: np.ndarray, n: int) -> np.ndarray:
    if basis.shape[0] == 0:
        return np.eye(n)
    _, _, vt = np.linalg.svd(basis, full_matrices=True)
    return vt[basis.shape[0] :]


# ----------------------------------------------------------------------------- cone types
@dataclasses.dataclass(frozen=True)
class ConeType:
    """The variety of a cone (Mason's figure "Varieties of cones in three space").

    Attributes:
        name: "origin", "ray", "line", "sector" (planar cone-sector), "half-plane", "plane",
            "solid cone" (pointed, 3-D), "wedge" (a sector plus a line: dim span - dim L = 2),
            "half-space", "whole space"; in R^n, n > 3, also "pointed cone", "subspace",
            "half-subspace" and "cone" (anything else). A lower-dimensional cone is named by its
            own span: a sector in R^3 is still a "sector".
        span_dim: d = dim span(C).
        lineality_dim: l = dim (C cap -C).
        n_edges: size of the minimal edge set (extreme rays of the pointed part + l + 1).
        n_faces: size of the minimal face set in R^n.

    Examples:
        >>> from robustgrasp import cones
        >>> cones.pos([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]).kind      # the positive octant
        ConeType(name='solid cone', span_dim=3, lineality_dim=0, n_edges=3, n_faces=3)
        >>> cones.half([0.0, 0.0, 1.0]).kind.name, cones.half([0.0, 0.0, 1.0]).kind.n_edges
        ('half-space', 4)
    """

    name: str
    span_dim: int
    lineality_dim: int
    n_edges: int
    n_faces: int


def _type_name(d: int, l_dim: int, n: int) -> str:
    if d == 0:
        return "origin"
    if l_dim == d:
        return {1: "line", 2: "plane"}.get(d, "whole space" if d == n else "subspace")
    if l_dim == d - 1:
        return {1: "ray", 2: "half-plane"}.get(d, "half-space" if d == n else "half-subspace")
    if l_dim == 0:
        return {2: "sector", 3: "solid cone"}.get(d, "pointed cone")
    if l_dim == d - 2:
        return "wedge"
    return "cone"


# ----------------------------------------------------------------------------- the cone
@dataclasses.dataclass(frozen=True, eq=False)
class Cone:
    """A polyhedral convex cone in R^n, held in edge form or in face form.

    Build with :meth:`from_edges` / :func:`pos` or :meth:`from_faces` / :func:`half`. The other
    form, the lineality space, the extreme rays and the type are computed on first use and cached.

    Attributes:
        vectors: (m, n) the generators e_i (edge form) or inward face normals n_i (face form), as
            given (not reduced). m = 0 is allowed: pos of nothing is the origin, the intersection
            of no half-spaces is R^n.
        form: "edges" or "faces".
        tol: relative tolerance (module docstring).

    Examples:
        >>> from robustgrasp import cones
        >>> C = cones.Cone.from_edges([[1.0, 0.0], [0.0, 1.0]])       # the first quadrant
        >>> C.faces.tolist(), C.contains([1.0, 2.0]), C.contains([-1.0, 0.0])
        ([[1.0, 0.0], [0.0, 1.0]], True, False)
        >>> C.polar().equals(C), C.kind.name                          # self-dual
        (True, 'sector')
    """

    vectors: Vectors
    form: Literal["edges", "faces"] = "edges"
    tol: float = DEFAULT_TOL

    def __post_init__(self):
        if self.form not in ("edges", "faces"):
            raise ValueError(f"form: expected 'edges' or 'faces', got {self.form!r}")
        if not (0 < self.tol < 1e-2):
            raise ValueError(f"tol: expected a small positive relative tolerance, got {self.tol}")
        v = _as_vectors(self.vectors, "vectors", None)
        v = v.copy()
        v.setflags(write=False)
        object.__setattr__(self, "vectors", v)

    # -------------------------------------------------------------- constructors
    @classmethod
    def from_edges(
        cls, edges: VectorsLike, dim: int | None = None, tol: float = DEFAULT_TOL
    ) -> Cone:
        """pos{e_i} (Mason eq. (3)). ``edges``: (m, n); pass ``dim`` when m = 0."""
        return cls(_as_vectors(edges, "edges", dim), "edges", tol)

    @classmethod
    def from_faces(
        cls, normals: VectorsLike, dim: int | None = None, tol: float = DEFAULT_TOL
    ) -> Cone:
        """cap half(n_i) (Mason eq. (8)). ``normals``: (m, n) inward; pass ``dim`` when m = 0."""
        return cls(_as_vectors(normals, "normals", dim), "faces", tol)

    # -------------------------------------------------------------- structure
    @property
    def dim(self) -> int:
        """n, the dimension of the ambient space."""
        return self.vectors.shape[1]

    @functools.cached_property
    def _structure(self) -> _Structure:
        name = "edges" if self.form == "edges" else "normals"
        s = _pos_structure(self.vectors, self.dim, self.tol, name)
        return s if self.form == "edges" else s.dual()

    @functools.cached_property
    def edges(self) -> np.ndarray:
        """(m, n) a minimal edge set: unit extreme rays of the pointed part, then l + 1 unit
        vectors positively spanning the lineality space (none for l = 0)."""
        s = self._structure
        return np.vstack([s.rays, _simplex(s.lin)])

    @functools.cached_property
    def faces(self) -> np.ndarray:
        """(m, n) a minimal set of unit inward face normals: the facets of the pointed part, then
        n - d + 1 vectors positively spanning span(C)^perp (these force x into the span)."""
        s = self._structure
        return np.vstack([s.facets, _simplex(s.span_perp)])

    @property
    def rays(self) -> np.ndarray:
        """(r, n) unit extreme rays of the pointed part C_p (C = L + pos(rays))."""
        return self._structure.rays

    @property
    def lineality(self) -> np.ndarray:
        """(l, n) orthonormal basis of the lineality space L = C cap -C."""
        return self._structure.lin

    @property
    def span(self) -> np.ndarray:
        """(d, n) orthonormal basis of lin(C), the linear span of the cone."""
        return self._structure.span

    @property
    def is_pointed(self) -> bool:
        """True if C contains no line (l = 0)."""
        return self.lineality.shape[0] == 0

    @property
    def is_solid(self) -> bool:
        """True if C is full-dimensional (d = n), i.e. has a nonempty interior."""
        return self.span.shape[0] == self.dim

    @property
    def is_whole_space(self) -> bool:
        """True if C = R^n (``pos`` of the generators spans R^n, Mason eq. (6))."""
        return self.lineality.shape[0] == self.dim

    @property
    def kind(self) -> ConeType:
        """The cone's variety (:class:`ConeType`)."""
        d, l_dim = self.span.shape[0], self.lineality.shape[0]
        return ConeType(
            _type_name(d, l_dim, self.dim), d, l_dim, self.edges.shape[0], self.faces.shape[0]
        )

    # -------------------------------------------------------------- operations
    def to_edges(self) -> Cone:
        """The same cone in edge form, with the minimal edge set."""
        return Cone(self.edges, "edges", self.tol)

    def to_faces(self) -> Cone:
        """The same cone in face form, with the minimal face set."""
        return Cone(self.faces, "faces", self.tol)

    def polar(self) -> Cone:
        """Mason's supplementary cone supp(C) = {u : u . v >= 0 for all v in C} (eq. (9)).

        Exact and free (eq. (11)): the generators of an edge-form cone become face normals, and
        vice versa. (This is the *negative* of the polar cone of convex analysis.)
        """
        other = "faces" if self.form == "edges" else "edges"
        return Cone(self.vectors, other, self.tol)

    def contains(self, x, tol: float | None = None, strict: bool = False):
        """Membership: x in C (face test n_i . x >= -tol |x|).

        Args:
            x: (n,) or (..., n) points.
            tol: relative tolerance (default: the cone's).
            strict: test the *interior* instead (n_i . x > tol |x| for all facets and C solid;
                the origin is never interior).

        Returns:
            bool or (...,) bool array.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1] != self.dim:
            raise ValueError(f"x: expected last dimension {self.dim}, got shape {x.shape}")
        tol = self.tol if tol is None else tol
        if not np.all(np.isfinite(x)):
            raise ValueError("x: contains NaN or inf")
        # membership is scale-invariant: test x / max|x| (no overflow of |x| for huge entries)
        mx = np.max(np.abs(x), axis=-1, keepdims=True)
        x = np.where(mx > 0, x / np.where(mx > 0, mx, 1.0), 0.0)
        scale = np.linalg.norm(x, axis=-1)
        f = self.faces
        vals = x @ f.T
        if strict:
            if not self.is_solid:
                out = np.zeros(x.shape[:-1], dtype=bool)
            else:
                out = np.all(vals > tol * scale[..., None], axis=-1) & (scale > 0)
        else:
            out = np.all(vals >= -tol * scale[..., None], axis=-1)
        return bool(out) if out.ndim == 0 else out

    def contains_cone(self, other: Cone, tol: float | None = None) -> bool:
        """other subset of self (every edge of ``other`` is in ``self``)."""
        if other.dim != self.dim:
            raise ValueError(f"other: dimension {other.dim} differs from {self.dim}")
        e = other.edges
        return e.shape[0] == 0 or bool(np.all(self.contains(e, tol)))

    def equals(self, other: Cone, tol: float | None = None) -> bool:
        """Set equality, by inclusion both ways."""
        return self.contains_cone(other, tol) and other.contains_cone(self, tol)

    def __repr__(self) -> str:
        return f"Cone(form={self.form!r}, dim={self.dim}, m={self.vectors.shape[0]})"


# ----------------------------------------------------------------------------- helpers
def pos(vectors: VectorsLike, dim: int | None = None, tol: float = DEFAULT_TOL) -> Cone:
    """pos{v_i}, the positive linear span (Mason eq. (3)), as an edge-form :class:`Cone`.

    Examples:
        >>> from robustgrasp import cones
        >>> cones.pos([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]).kind.name
        'half-plane'
    """
    return Cone.from_edges(vectors, dim, tol)


def half(normal, tol: float = DEFAULT_TOL) -> Cone:
    """half(n) = {v : n . v >= 0} (Mason eq. (7)), as a face-form :class:`Cone`.

    Examples:
        >>> from robustgrasp import cones
        >>> H = cones.half([0.0, 1.0])
        >>> H.contains([5.0, 0.0]), H.contains([0.0, -1.0]), H.kind.name
        (True, False, 'half-plane')
    """
    return Cone.from_faces(_as_vectors(normal, "normal", None), tol=tol)


def lin(vectors: VectorsLike, dim: int | None = None, tol: float = DEFAULT_TOL) -> Cone:
    """lin{v_i}, the linear span (Mason eq. (4)), as a cone: pos{v_i, -v_i}.

    Its ``span`` is an orthonormal basis and its ``kind`` names it ("line", "plane", ...).

    Examples:
        >>> from robustgrasp import cones
        >>> L = cones.lin([[1.0, 0, 0], [0, 1, 0]])
        >>> L.kind.name, L.span.shape, L.contains([-3.0, 2.0, 0.0])
        ('plane', (2, 3), True)
    """
    v = _as_vectors(vectors, "vectors", dim)
    return Cone.from_edges(np.vstack([v, -v]), v.shape[1], tol)


@dataclasses.dataclass(frozen=True, eq=False)
class Polytope:
    """conv{v_i} (Mason eq. (5)), through the homogenised cone pos{(v_i, 1)}.

    x in conv{v_i} iff (x, 1) in pos{(v_i, 1)}, so the polytope's facets are the cone's faces
    (a, beta): a . x + beta >= 0.

    Attributes:
        points: (m, n) the given points.
        cone: the homogenised cone in R^(n+1).

    Examples:
        >>> from robustgrasp import cones
        >>> P = cones.conv([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.2, 0.2]])   # one interior
        >>> P.vertices.shape, P.contains([0.3, 0.3]), P.contains([0.8, 0.8])
        ((3, 2), True, False)
    """

    points: np.ndarray
    cone: Cone

    @property
    def dim(self) -> int:
        return self.points.shape[1]

    @property
    def vertices(self) -> np.ndarray:
        """(r, n) the extreme points."""
        r = self.cone.rays
        return r[:, :-1] / r[:, -1:]

    @property
    def inequalities(self) -> tuple[np.ndarray, np.ndarray]:
        """(A (f, n), b (f,)) with conv = {x : A x + b >= 0}; rows have |(a, b)| = 1."""
        f = self.cone.faces
        return f[:, :-1], f[:, -1]

    def contains(self, x, tol: float | None = None, strict: bool = False):
        """x in conv (or, ``strict``, in its interior in R^n). x: (n,) or (..., n)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1] != self.dim:
            raise ValueError(f"x: expected last dimension {self.dim}, got shape {x.shape}")
        xh = np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)
        return self.cone.contains(xh, tol, strict)


def conv(vectors: VectorsLike, dim: int | None = None, tol: float = DEFAULT_TOL) -> Polytope:
    """conv{v_i}, the convex hull (Mason eq. (5)), as a :class:`Polytope`.

    Examples:
        >>> from robustgrasp import cones
        >>> A, b = cones.conv([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]).inequalities
        >>> A.shape, bool(np.all(A @ np.array([0.5, 0.5]) + b >= 0))     # three facets
        ((3, 2), True)
    """
    v = _as_vectors(vectors, "vectors", dim)
    if v.shape[0] == 0:
        raise ValueError("vectors: the convex hull of no points is empty")
    vh = np.hstack([v, np.ones((v.shape[0], 1))])
    return Polytope(v, Cone.from_edges(vh, tol=tol))


def positively_spans(vectors: VectorsLike, tol: float = DEFAULT_TOL) -> bool:
    """pos{v_i} = R^n? (Mason's theorem (6): iff 0 is in the interior of conv{v_i}.)

    Decided directly, without a face enumeration: pos{v_i} = R^n iff the v_i have rank n and some
    *strictly* positive combination vanishes, sum lambda_i v_i = 0 with lambda_i >= 1 (one LP).
    At least n + 1 vectors are needed (Mason's second theorem), so fewer return False at once.

    Args:
        vectors: (m, n).
        tol: relative rank tolerance.

    Examples:
        >>> from robustgrasp import cones
        >>> cones.positively_spans([[1.0, 0], [0, 1], [-1, -1]])   # 0 inside their hull
        True
        >>> cones.positively_spans([[1.0, 0], [0, 1], [-1, 0]])    # nothing points down
        False
    """
    v = _as_vectors(vectors, "vectors", None)
    n = v.shape[1]
    e = _normalise(v, tol)
    if e.shape[0] < n + 1:
        return False
    span, _ = _row_space(e, n, tol, "vectors")
    if span.shape[0] < n:
        return False
    m = e.shape[0]
    res = _linprog(np.ones(m), A_eq=e.T, b_eq=np.zeros(n), bounds=[(1, None)] * m)
    return res.status == 0
