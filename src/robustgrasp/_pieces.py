"""The paper's Appendix C algorithm: P_w as a union of convex pieces, one per occupied quadrant.

This is the *analysis* route to the polyhedral bound (numpy/scipy, not jitted), kept as the
reference the batched engine of ``_bound.py`` is checked against and timed against:

1. :func:`occupied_quadrants` -- the D-quadrants K_Z filled by V = {-Sigma G^T qdot} (Lemma B.1).
   Z is occupied iff some qdot has sign(g_j . qdot) = Z_j for every column g_j of G-bar, i.e. the
   sign vectors of the full-dimensional cells of the central arrangement {g_j . qdot = 0} in R^r
   (Appendix C steps 2-5). Equivalently ker G-bar meets cl(K_Z) only at 0 (docs: theory-f7).
2. :func:`bound_pieces` -- steps 6-7: an ASK linear program per occupied quadrant (does
   U_w = {E nu + x0} meet cl(K_Z)?), the facet lists L_i (an ASK per coordinate hyperplane), and
   each piece U_w cap cl(K_Z) as inequalities in nu-coordinates with its vertices.

Conventions: Delta f = E nu + x0 with E = ``null_space(Gbar)`` (D, m), m = D - r, orthonormal
columns, and x0 = ``particular_solution(Gbar, w)`` = -G^+ w. We use the closed quadrants
(docs: conventions; P_w = U_w cap cl(V)), so a piece may be lower dimensional (Example 2 with a
horizontal force: a single point).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Literal

import jax
import numpy as np

from ._numerics import nondimensional, raw_rank_ok, singular_tol, torque_length
from ._typing import GraspMatrixLike, SignVectors, WrenchLike

__all__ = ["Piece", "Pieces", "occupied_quadrants", "bound_pieces"]

#: LP options: HiGHS with tolerances tighter than its 1e-7 default, since the problems are
#: rescaled to unit size (x0 / max|x0|, unit columns) and a touching contact (Example 2) must be
#: recognised.
_HIGHS = dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10)

#: Minimum inscribed margin (unit columns, qdot in the unit box) for a cell of the arrangement
#: found by the LP method to count as occupied. HiGHS's accuracy is ~1e-10 here; cells thinner
#: than this are treated as absent, as ``polyhedral_bound`` drops supports whose Hadamard ratio
#: is below ``singular_tol`` (docs: theory-f6).
_CELL_MARGIN = 1e-9

#: Relative slack for "a point satisfies Z_j (E nu + x0)_j >= 0" and for merging equal vertices.
_VERTEX_TOL = 1e-9


# ------------------------------------------------------------------------------------ helpers


def _as_gbar(Gbar) -> np.ndarray:
    """G-bar validated and *nondimensional*: torque rows divided by the largest moment arm
    (:func:`robustgrasp._numerics.torque_length`). ker G and the pieces do not change, and every
    concurrency / rank test below is then independent of the length unit; a wrench w must be
    scaled the same way (:func:`_scale_w`)."""
    try:
        G = np.asarray(Gbar, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"Gbar: expected an array of numbers ({e})") from None
    if G.ndim != 2 or G.shape[0] not in (3, 6):
        raise ValueError(f"Gbar: expected shape (3, D) or (6, D) for one grasp, got {G.shape}")
    if G.shape[1] < G.shape[0]:
        raise ValueError(
            f"Gbar: {G.shape[1]} force coordinates cannot span the {G.shape[0]}-dimensional "
            "wrench space; too few contacts for the rank"
        )
    if not np.all(np.isfinite(G)):
        raise ValueError("Gbar: contains NaN or inf")
    if not raw_rank_ok(G, np):
        raise ValueError("Gbar: rank deficient (its torque rows are round-off: every line of "
                         "action passes through the origin)")
    G, _ = nondimensional(G, np)
    return G


def _unit_columns(G: np.ndarray, tol: float):
    """Unit columns and a mask of zero columns (norm <= tol * largest norm)."""
    norms = np.linalg.norm(G, axis=0)
    zero = norms <= tol * max(norms.max(), np.finfo(np.float64).tiny)
    gh = np.where(zero[None, :], 0.0, G / np.where(zero, 1.0, norms)[None, :])
    return gh, zero


def _unique_rows(Z: np.ndarray) -> np.ndarray:
    Z = np.unique(np.asarray(Z, dtype=np.int8), axis=0)
    # lexicographic order with +1 first reads like the paper's sign lists; any order is fine
    return Z[np.lexsort((-Z).T[::-1])]


# ------------------------------------------------------------------- occupied quadrants (1-5)


def _quadrants_arrangement(G: np.ndarray, tol: float) -> np.ndarray:
    """Planar (r = 3): sign vectors of the cells of the great-circle arrangement on S^2."""
    gh, zero = _unit_columns(G, tol)
    D = G.shape[1]
    # Group parallel columns into one plane: |g_a x g_b| <= tol (both unit) means the same great
    # circle. Antiparallel columns share the plane and always carry opposite signs.
    reps: list[np.ndarray] = []
    for j in np.flatnonzero(~zero):
        if not any(np.linalg.norm(np.cross(gh[:, j], p)) <= tol for p in reps):
            reps.append(gh[:, j])
    if not reps:  # every column is zero: V = {0}, one "quadrant" with all signs 0
        return np.zeros((1, D), dtype=np.int8)
    if len(reps) == 1:  # one great circle: two hemispheres
        s = np.sign(reps[0] @ gh).astype(np.int8)
        return _unique_rows(np.stack([s, -s]))
    R = np.stack(reps)  # (P, 3) unit plane normals
    out = []
    for a, b in itertools.combinations(range(len(R)), 2):
        c = np.cross(R[a], R[b])
        cn = np.linalg.norm(c)
        # Planes through the vertex u = c / |c|: Hadamard ratio |det(g_a, g_b, g_j)| <= tol, the
        # same test (and tolerance) polyhedral_bound uses to drop a singular support, so the two
        # routes agree on which lines of action are concurrent (Example 3).
        through_cols = np.abs(gh.T @ c) <= tol
        through_cols &= ~zero
        through_planes = np.abs(R @ c) <= tol
        for u in (c / cn, -c / cn):
            # tangent basis at u and the directions of the great circles through u
            e1 = R[a] - (R[a] @ u) * u
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            d = np.cross(u, R[through_planes])  # (m_u, 3) tangent directions
            phi = np.mod(np.arctan2(d @ e2, d @ e1), np.pi)
            rays = np.sort(np.concatenate([phi, phi + np.pi]))
            mids = 0.5 * (rays + np.roll(rays, -1))
            mids[-1] = 0.5 * (rays[-1] + rays[0] + 2 * np.pi)
            # Symbolic perturbation: the sample point u + eps * bisector, eps -> 0+. Columns not
            # through u take the sign at u; those through u take the sign along the bisector,
            # which lies strictly inside a sector.
            base = np.sign(u @ gh)
            for beta in mids:
                bvec = np.cos(beta) * e1 + np.sin(beta) * e2
                z = np.where(through_cols, np.sign(bvec @ gh), base)
                z[zero] = 0
                out.append(z)
    return _unique_rows(np.stack(out))


def _margin_lp(A: np.ndarray):
    """max t s.t. A q >= t, -1 <= q <= 1, t <= 1 (A rows unit). Returns (t*, q*)."""
    from scipy.optimize import linprog  # lazy: scipy only for the analysis route

    n, r = A.shape
    c = np.zeros(r + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-A, np.ones((n, 1))])
    res = linprog(
        c, A_ub=A_ub, b_ub=np.zeros(n), bounds=[(-1, 1)] * r + [(None, 1)],
        method="highs", options=_HIGHS,
    )
    if res.status != 0:
        return -np.inf, None
    q = res.x[:r]
    return float(np.min(A @ q)), q  # recompute: a witness, not the LP's word


def _quadrants_lp(G: np.ndarray, tol: float, margin: float):
    """Any r: cells of the central hyperplane arrangement, added one hyperplane at a time.

    Each cell carries a witness qdot with min_j Z_j g_j . qdot > margin. When hyperplane j arrives,
    the witness decides one side for free; one margin LP decides whether the cell also reaches the
    other side. Returns (Z, number of LPs).
    """
    gh, zero = _unit_columns(G, tol)
    r, D = G.shape
    cols = np.flatnonzero(~zero)
    if cols.size == 0:
        return np.zeros((1, D), dtype=np.int8), 0
    j0 = cols[0]
    cells = [({j0: 1}, gh[:, j0]), ({j0: -1}, -gh[:, j0])]
    n_lp = 0
    for j in cols[1:]:
        new = []
        for signs, q in cells:
            s = float(gh[:, j] @ q)
            idx = np.array(list(signs))
            Zp = np.array([signs[i] for i in idx], dtype=np.float64)
            rows = (Zp[:, None] * gh[:, idx].T) if idx.size else np.zeros((0, r))
            candidates = [1, -1] if abs(s) <= margin else [-int(np.sign(s))]
            if abs(s) > margin:
                new.append(({**signs, j: int(np.sign(s))}, q))
            for sj in candidates:
                n_lp += 1
                t, qq = _margin_lp(np.vstack([rows, sj * gh[:, j][None, :]]))
                if t > margin:
                    new.append(({**signs, j: sj}, qq))
        cells = new
    Z = np.zeros((len(cells), D), dtype=np.int8)
    for i, (signs, _) in enumerate(cells):
        for j, s in signs.items():
            Z[i, j] = s
    return _unique_rows(Z), n_lp


def occupied_quadrants(
    Gbar: GraspMatrixLike,
    method: Literal["auto", "arrangement", "lp"] = "auto",
    tol: float | None = None,
) -> SignVectors:
    """The D-quadrants K_Z occupied by V = {-Sigma G^T qdot : qdot, Sigma > 0} (Lemma B.1).

    Z is occupied iff Z = sign(G^T qdot) for some qdot with no zero entry -- the sign vectors of
    the open cells of the arrangement of the planes g_j . qdot = 0 in qdot-space (V is symmetric
    under qdot -> -qdot, so the minus sign of V does not matter). Equivalently ker G-bar meets
    cl(K_Z) only at 0, i.e. U_w cap cl(K_Z) is bounded (docs: theory-f7).

    Methods:

    * ``"arrangement"`` (r = 3 only; default for planar grasps): Appendix C steps 2-5, exactly.
      The vertices of the great-circle arrangement on S^2 are u = +-(g_a x g_b)/|g_a x g_b|;
      around each vertex the circles through it cut 2 m_u sectors, and each sector's sign
      vector is read off symbolically (sign at u for circles not through u, sign along the
      sector's bisector for circles through u). Every cell has a vertex when there are >= 2
      distinct circles, so every cell is found. O(D^3) arithmetic, no LP. Generic planar grasps
      give 2k(2k-1) + 2 quadrants (F7).
    * ``"lp"`` (any r; default for spatial grasps): the arrangement is built one hyperplane at a
      time; each cell keeps a witness qdot, and one HiGHS margin LP per (cell, new hyperplane)
      decides whether the hyperplane splits the cell. O(D * Q) LPs for Q cells; a central
      arrangement of D generic hyperplanes in R^r has Q = 2 sum_{i<r} C(D-1, i) cells (438 for
      three spatial point contacts, D = 9; 2048 for four, D = 12): seconds to tens of seconds.
      A cell thinner than a margin of 1e-9 (unit columns, qdot in the unit box) is not found.

    Non-generic input:

    * parallel or antiparallel columns (a contact whose lines of action coincide with another's,
      Example 2's normals) are one plane; their signs are equal or opposite in every quadrant.
    * concurrent triples (|det(g_a, g_b, g_c)| / prod |g| <= ``tol``, Example 3) meet at one
      vertex, which then has more than 4 sectors; this merges tiny cells exactly as
      ``polyhedral_bound`` drops the singular support {a, b, c}.
    * a zero column j (norm <= ``tol`` * largest; never produced by :func:`grasp_matrix`): the
      coordinate is identically 0 on V, and Z_j = 0 in every returned row.

    Args:
        Gbar: (r, D) grasp matrix, r = 3 or 6.
        method: ``"auto"``, ``"arrangement"`` or ``"lp"``.
        tol: concurrency / parallelism tolerance on Hadamard ratios; default
            ``singular_tol(float64)`` = 2.2e-13, the same as ``polyhedral_bound`` in float64.

    Returns:
        (Q, D) int8 array of +-1 (0 only for zero columns), rows unique, lexicographically sorted.

    Examples:
        >>> c = shapes.Ellipse(0.05, 0.025).contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> Q = rg.occupied_quadrants(rg.grasp_matrix(c))
        >>> Q.shape, 2 * 3 * (2 * 3 - 1) + 2            # generic planar k = 3: 2k(2k-1) + 2
        ((32, 6), 32)
        >>> bool(np.all(np.abs(Q) == 1))
        True
    """
    G = _as_gbar(Gbar)
    tol = singular_tol(np.float64) if tol is None else float(tol)
    if method == "auto":
        method = "arrangement" if G.shape[0] == 3 else "lp"
    if method == "arrangement":
        if G.shape[0] != 3:
            raise ValueError("method: 'arrangement' is the planar (r = 3) sphere method; use 'lp'")
        return _quadrants_arrangement(G, tol)
    if method == "lp":
        return _quadrants_lp(G, tol, _CELL_MARGIN)[0]
    raise ValueError(f"method: expected 'auto', 'arrangement' or 'lp', got {method!r}")


# -------------------------------------------------------------------------- pieces (6-7)


@dataclasses.dataclass(frozen=True)
class Piece:
    """One convex piece U_w cap cl(K_Z) of P_w, in nu-coordinates (Delta f = E nu + x0).

    Attributes:
        Z: (D,) sign vector of the quadrant K_Z (+-1; 0 for a zero column of G-bar).
        facets: (L,) the list L_i of Appendix C step 7: coordinates j whose hyperplane
            Delta f_j = 0 meets the piece. These constraints alone define the piece (a constraint
            never tight on a convex set can be dropped without enlarging it). It may contain
            hyperplanes that only touch the piece in a lower-dimensional face.
        A_nu: (n_ineq, m) and b_nu: (n_ineq,): the piece is {nu : A_nu @ nu + b_nu >= 0}, row by
            row Z_j (E nu + x0)_j >= 0 for j in ``facets`` (paper eq. (26) with its sign). A zero
            column j (Z_j = 0) gives the pair of rows +-(E nu + x0)_j >= 0.
        vertices_nu: (V, m) vertices in nu-coordinates.
        vertices: (V, D) the same vertices as force changes Delta f [N] (basic solutions, F2).
        dim: affine dimension of the piece (m generically; less for touching cases).

    Examples:
        >>> c = shapes.Ellipse(0.05, 0.025).contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> piece = rg.bound_pieces(rg.grasp_matrix(c), np.array([0.3, -1.0, 0.01]))[0]
        >>> piece.dim, piece.Z.shape, piece.vertices.shape[1]       # m = D - r = 3
        (3, (6,), 6)
        >>> centre = piece.vertices_nu.mean(axis=0)
        >>> piece.contains(centre), piece.contains(centre + 100.0)
        (True, False)
    """

    Z: np.ndarray
    facets: np.ndarray
    A_nu: np.ndarray
    b_nu: np.ndarray
    vertices_nu: np.ndarray
    vertices: np.ndarray
    dim: int

    def contains(self, nu, rtol: float = _VERTEX_TOL) -> bool:
        """Whether nu (m,) satisfies the piece's inequalities up to a relative slack."""
        nu = np.asarray(nu, np.float64)
        scale = np.abs(self.b_nu).max(initial=0.0) + np.abs(self.A_nu).max(initial=0.0) * np.abs(
            nu
        ).max(initial=0.0)
        return bool(np.all(self.A_nu @ nu + self.b_nu >= -rtol * max(scale, 1e-300)))


@dataclasses.dataclass(frozen=True)
class Pieces:
    """Output of :func:`bound_pieces`: P_w = union of ``pieces``.

    Attributes:
        pieces: tuple of :class:`Piece`, one per quadrant met by U_w (the index set I), except
            that a piece contained in another piece (a face of it, or an equal copy) is moved to
            ``faces``: P_w is the union of ``pieces`` alone.
        faces: the pieces of I contained in another piece (lower-dimensional touches).
        quadrants: (Q, D) the occupied quadrants tested (the index set J).
        met: (Q,) bool, the ASK answers (step 6).
        E: (D, m) null-space basis; x0: (D,) particular solution -G^+ w; w: (r,) the wrench.
        n_lp: number of linear programs solved (steps 1-7).
        ask_mismatch: sign vectors the ASK LP reported as met but in which no vertex was found
            within the vertex tolerance: empty unless U_w grazes a quadrant at the LP's
            tolerance. Such quadrants are left out of ``pieces`` (a bounded nonempty polyhedron
            has a vertex, so this is a tolerance artefact, reported rather than hidden).

    Examples:
        >>> c = shapes.Ellipse(0.05, 0.025).contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> P = rg.bound_pieces(rg.grasp_matrix(c), np.array([0.3, -1.0, 0.01]))
        >>> len(P), P.null_dim, len(P.faces)     # generic planar k = 3: C(2k - 1, 2) pieces
        (10, 3, 0)
        >>> P.vertices.shape                     # distinct vertices of P_w [N]
        (20, 6)
    """

    pieces: tuple
    faces: tuple
    quadrants: np.ndarray
    met: np.ndarray
    E: np.ndarray
    x0: np.ndarray
    w: np.ndarray
    n_lp: int
    ask_mismatch: np.ndarray

    def __len__(self):
        return len(self.pieces)

    def __iter__(self):
        return iter(self.pieces)

    def __getitem__(self, i):
        return self.pieces[i]

    @property
    def null_dim(self) -> int:
        """m = D - r."""
        return self.E.shape[1]

    @property
    def vertices_nu(self) -> np.ndarray:
        """(V, m) distinct vertices of all pieces, in nu-coordinates."""
        if not self.pieces:
            return np.zeros((0, self.null_dim))
        return _dedupe(np.concatenate([p.vertices_nu for p in self.pieces]), self._scale)

    @property
    def vertices(self) -> np.ndarray:
        """(V, D) distinct vertices of P_w as force changes (= vert(P_w) cup lower faces)."""
        return self.vertices_nu @ self.E.T + self.x0

    @property
    def _scale(self) -> float:
        return max(float(np.abs(self.x0).max(initial=0.0)), 1e-300)


def _dedupe(X: np.ndarray, scale: float, rtol: float = 1e-8) -> np.ndarray:
    """Rows of X up to max-norm distance rtol * (scale + |x|), first occurrence kept."""
    keep: list[np.ndarray] = []
    for x in X:
        t = rtol * (scale + np.abs(x).max(initial=0.0))
        if not any(np.abs(x - y).max() <= t for y in keep):
            keep.append(x)
    return np.array(keep).reshape(len(keep), X.shape[1])


def _feasible_lp(A_ub, b_ub, A_eq=None, b_eq=None) -> bool:
    """ASK: is {nu : A_ub nu <= b_ub, A_eq nu = b_eq} nonempty? (HiGHS, zero objective)."""
    from scipy.optimize import linprog  # lazy: scipy only for the analysis route

    m = A_ub.shape[1] if A_ub is not None else A_eq.shape[1]
    res = linprog(
        np.zeros(m), A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq,
        bounds=[(None, None)] * m, method="highs", options=_HIGHS,
    )
    return res.status == 0


def _rows(Z: np.ndarray, js: np.ndarray):
    """Row indices and signs of the inequalities Z_j (E nu + x0)_j >= 0 (zero Z_j: both signs)."""
    rows, signs = [], []
    for j in js:
        if Z[j] == 0:
            rows += [j, j]
            signs += [1.0, -1.0]
        else:
            rows.append(j)
            signs.append(float(Z[j]))
    return np.array(rows, dtype=np.int64), np.array(signs)


def _piece_vertices(E, x0, Z, facets, scale):
    """Vertices of {nu : Z_j (E nu + x0)_j >= 0 for all j}: feasible points where m rows of
    ``facets`` with linearly independent E-rows are active. Exact enumeration, C(|L|, m) tiny
    solves; also right for lower-dimensional pieces (a vertex only needs m independent active
    constraints, and the feasibility check runs over all D rows)."""
    D, m = E.shape
    if m == 0:
        return np.zeros((1, 0))
    allrows, allsigns = _rows(Z, np.arange(D))
    A = allsigns[:, None] * E[allrows]
    b = allsigns * x0[allrows]
    cand = np.array(list(itertools.combinations(np.unique(facets), m)), dtype=np.int64)
    if cand.size == 0:
        return np.zeros((0, m))
    ET = E[cand]  # (n, m, m)
    # Hadamard ratio over rows: |det| / prod of row norms, the scale-free singularity test
    rn = np.prod(np.linalg.norm(ET, axis=-1), axis=-1)
    had = np.abs(np.linalg.det(ET)) / np.maximum(rn, 1e-300)
    ok = had > singular_tol(np.float64)
    if not np.any(ok):
        return np.zeros((0, m))
    nus = np.linalg.solve(ET[ok], -x0[cand[ok]][..., None])[..., 0]  # (n_ok, m)
    vals = nus @ A.T + b  # (n_ok, rows)
    row_norm = np.abs(E[allrows]).sum(-1)
    slack = _VERTEX_TOL * (scale + row_norm[None, :] * np.abs(nus).max(-1)[:, None])
    feas = np.all(vals >= -slack, axis=1)
    return _dedupe(nus[feas], scale)


def _maximal(pieces, scale):
    """Split pieces into maximal ones and those contained in another (a face of it).

    With closed quadrants, U_w cap cl(K_Z) can be a face of a neighbour's piece when U_w passes
    through a lower-dimensional face of the quadrant fan (Example 1's endpoints lie on two
    coordinate hyperplanes at once, so they are 0-dimensional pieces of 4 more quadrants). A
    piece is convex, so it is contained in another iff its vertices are among the other's.
    Equal pieces keep the first.
    """

    def subset(a, b):
        t = 1e-8 * (scale + np.abs(b).max(initial=0.0))
        return all(np.abs(b - x).max(axis=1).min() <= t for x in a)

    keep, faces = [], []
    for i, p in enumerate(pieces):
        inside = any(
            subset(p.vertices, q.vertices)
            and (not subset(q.vertices, p.vertices) or j < i)
            for j, q in enumerate(pieces)
            if j != i
        )
        (faces if inside else keep).append(p)
    return keep, faces


def _affine_dim(X: np.ndarray, scale: float) -> int:
    if len(X) <= 1:
        return 0
    d = X[1:] - X[0]
    s = np.linalg.svd(d, compute_uv=False)
    return int(np.sum(s > 1e-8 * max(scale, np.abs(X).max())))


def _null_and_particular(G: np.ndarray, w: np.ndarray):
    # The package's own E and -G^+ w, evaluated in float64 whatever the JAX default is:
    # the analysis route is a float64 reference.
    from ._grasp import null_space, particular_solution

    with jax.enable_x64(True):
        E = np.asarray(null_space(G), dtype=np.float64)
        x0 = np.asarray(particular_solution(G, w), dtype=np.float64)
    return E, x0


def bound_pieces(
    Gbar: GraspMatrixLike,
    w: WrenchLike,
    quadrants: SignVectors | None = None,
    tol: float | None = None,
) -> Pieces:
    """P_w = U_w cap cl(V) as a union of convex pieces: the Appendix C algorithm.

    Steps (paper, Appendix C): (1) E = ``null_space(Gbar)``, x0 = ``particular_solution(Gbar, w)``,
    U_w = {E nu + x0}; (2-5) the occupied quadrants J (:func:`occupied_quadrants`); (6) for each
    Z in J, ASK: is {nu : Z_j (E nu + x0)_j >= 0, all j} nonempty (a HiGHS LP)? Those met form I;
    (7) for each Z in I and each coordinate j, ASK whether the hyperplane Delta f_j = 0 meets the
    piece (an LP with the j-th row as an equality); the j that do form the list L_i. Then each
    piece's vertices are enumerated exactly (m-subsets of L_i with independent E-rows, solved and
    checked against all D inequalities), which is independent of ``_bound.py``'s basic solutions
    and reproduces them (F2).

    Cost: |J| + D |I| LPs (J = 2k(2k-1)+2, I = C(2k-1, 2) for generic planar grasps: 32 + 60 LPs
    for k = 3, about 0.1-0.3 s) plus C(|L_i|, m) small solves per piece.

    Args:
        Gbar: (r, D) grasp matrix of full rank r (r = 3 planar, 6 spatial).
        w: (r,) external wrench [N, N m] about the object origin.
        quadrants: optional (Q, D) occupied quadrants (to reuse across wrenches: they do not
            depend on w); default :func:`occupied_quadrants` ``(Gbar)``.
        tol: passed to :func:`occupied_quadrants`.

    Returns:
        :class:`Pieces`.

    Examples:
        >>> c = shapes.Ellipse(0.05, 0.025).contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> G, w = rg.grasp_matrix(c), np.array([0.3, -1.0, 0.01])
        >>> P = rg.bound_pieces(G, w)
        >>> len(P), P.n_lp                       # |J| + D |I| = 32 + 6 * 10 LPs
        (10, 92)
        >>> bool(np.allclose(P.vertices @ np.asarray(G).T, -w))   # every vertex balances w
        True
    """
    try:
        G0 = np.asarray(Gbar, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"Gbar: expected an array of numbers ({e})") from None
    G = _as_gbar(G0)
    r, D = G.shape
    try:
        w = np.asarray(w, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"w: expected {r} numbers ({e})") from None
    if w.shape != (r,):
        raise ValueError(f"w: expected shape ({r},) (one wrench), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("w: contains NaN or inf")
    # the same rows scaled in w (G-hat df = -w-hat  <=>  G df = -w): df is unchanged
    L = torque_length(G0, np)
    w = w * np.r_[np.ones(2 if r == 3 else 3), np.full(r - (2 if r == 3 else 3), 1.0 / L)]
    sv = np.linalg.svd(G, compute_uv=False)
    if sv[-1] <= singular_tol(np.float64) * sv[0]:
        raise ValueError(f"Gbar: rank deficient (singular values {sv}); U_w is not an m-flat")
    Q = occupied_quadrants(G, tol=tol) if quadrants is None else np.asarray(quadrants, np.int8)
    if Q.ndim != 2 or Q.shape[1] != D:
        raise ValueError(f"quadrants: expected shape (Q, {D}), got {Q.shape}")
    E, x0 = _null_and_particular(G, w)
    m = D - r
    # Rescale to unit size so HiGHS's absolute tolerances are relative ones.
    scale = float(np.abs(x0).max(initial=0.0))
    s = scale if scale > 0 else 1.0
    xs = x0 / s
    n_lp = 0
    met = np.zeros(len(Q), dtype=bool)
    pieces, mismatch = [], []
    for qi, Z in enumerate(Q):
        rows, signs = _rows(Z, np.arange(D))
        # Z_j (E nu + x0)_j >= 0  <=>  -Z_j E_j nu <= Z_j x0_j
        A_ub = -(signs[:, None] * E[rows])
        b_ub = signs * xs[rows]
        if m == 0:
            met[qi] = bool(np.all(b_ub >= -_VERTEX_TOL))
        else:
            n_lp += 1
            met[qi] = _feasible_lp(A_ub, b_ub)
        if not met[qi]:
            continue
        # step 7: which coordinate hyperplanes meet the piece
        facets = []
        for j in range(D):
            if np.abs(E[j]).max(initial=0.0) <= _VERTEX_TOL:
                # coordinate constant on U_w: its hyperplane contains U_w or misses it
                if abs(xs[j]) <= _VERTEX_TOL:
                    facets.append(j)
                continue
            keep = rows != j
            n_lp += 1
            if _feasible_lp(A_ub[keep], b_ub[keep], E[j][None, :], -xs[j : j + 1]):
                facets.append(j)
        facets = np.array(facets, dtype=np.int64)
        vn = _piece_vertices(E, xs, Z, facets, 1.0) * s
        if (len(vn) > 0) != bool(met[qi]):
            mismatch.append(Z)
        if len(vn) == 0:
            continue
        prow, psign = _rows(Z, facets)
        pieces.append(
            Piece(
                Z=np.asarray(Z, np.int8),
                facets=facets,
                A_nu=psign[:, None] * E[prow],
                b_nu=psign * x0[prow],
                vertices_nu=vn,
                vertices=vn @ E.T + x0,
                dim=_affine_dim(vn, scale),
            )
        )
    pieces, faces = _maximal(pieces, scale)
    return Pieces(
        pieces=tuple(pieces),
        faces=tuple(faces),
        quadrants=Q,
        met=met,
        E=E,
        x0=x0,
        w=w,
        n_lp=n_lp,
        ask_mismatch=np.array(mismatch, dtype=np.int8).reshape(len(mismatch), D),
    )
