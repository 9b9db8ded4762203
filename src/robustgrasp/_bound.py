"""The polyhedral bound P_w of Rimon-Burdick-Omata, exactly, as a batch of tiny linear solves.

Two facts make the bound a finite point set whose convex hull contains P_w and whose
points all lie in P_w:

* kappa = inf (the paper's arbitrary stiffnesses), F2: the vertices of every piece U_w cap K_Z are
  *basic solutions* b_S(w) = -G_S^{-1} w (zeros off the support S, |S| = r), one per non-singular
  support, and every basic solution lies in P_w = U_w cap cl(V). So
  vert(P_w) <= B(w) <= P_w <= conv B(w).
* kappa < inf (Corollary 3.2, stiffnesses in [s, kappa s]), F5: the extremes over the stiffness box
  of any convex function are attained at the *corner* stiffness solutions
  Delta f_Sigma(w) = -Sigma G^T (G Sigma G^T)^{-1} w, Sigma in {1, kappa}^D (F1). The all-kappa
  corner repeats the all-one corner (scale invariance), so there are 2^D - 1 of them.

Both are linear in w: each bound point is A_n w for a matrix A_n (D, r) that depends on the grasp
only. :func:`vertex_maps` returns those matrices; :func:`polyhedral_bound` applies them to one or
many wrenches. Everything is jit/vmap/grad-able; singular supports are masked with a double where so
their gradients are zero, not NaN.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._linalg import cross_lists, det_lead, hadamard_ratio, inv_lead
from ._numerics import is_traced, nondimensional, singular_tol, torque_length

__all__ = [
    "Bound",
    "polyhedral_bound",
    "vertex_maps",
    "stiffness_solution",
    "support_indices",
    "corner_patterns",
]


@functools.cache
def support_indices(n_coords: int, rank: int) -> np.ndarray:
    """All C(D, r) supports S (sorted coordinate index tuples), shape (C(D, r), r)."""
    return np.array(list(itertools.combinations(range(n_coords), rank)), dtype=np.int32)


@functools.cache
def corner_patterns(n_coords: int) -> np.ndarray:
    """Stiffness corners as 0/1 patterns (1 = sigma_max), shape (2^D - 1, D).

    The all-ones pattern is left out: it is the all-zeros corner scaled (F1 is scale invariant).
    """
    if n_coords > 20:
        raise ValueError(
            f"stiffness_ratio: a finite ratio enumerates 2^D - 1 corners; D = {n_coords} gives "
            f"{2**n_coords - 1}, too many. Use stiffness_ratio=math.inf or fewer contacts."
        )
    bits = (np.arange(2**n_coords - 1)[:, None] >> np.arange(n_coords)[None, :]) & 1
    return bits.astype(np.int8)


@functools.cache
def _position_map(n_coords: int, rank: int) -> np.ndarray:
    """(N, D): position of coordinate d within support n, or r where d is not in the support."""
    S = support_indices(n_coords, rank)
    idx = np.full((len(S), n_coords), rank, dtype=np.int32)
    for n, s in enumerate(S):
        idx[n, s] = np.arange(rank)
    return idx


@dataclasses.dataclass(frozen=True)
class Bound:
    """The bound's points for one grasp (and any batch of wrenches).

    Attributes:
        points: (..., N, D) candidate points: basic solutions (kappa = inf) or corner stiffness
            solutions (kappa < inf). Every point with ``valid`` lies in P_w, and P_w lies in their
            convex hull. Slots that are not valid hold a copy of a valid point (so that an unmasked
            maximum of a convex function is still exact); mask with ``valid`` anyway.
        valid: (..., N) which slots are genuine (non-singular supports).
        dropped: (N,) supports treated as singular: |det G_S| / prod ||g_j|| <= ``tol`` (F6).
            Exactly singular supports (concurrent lines, Example 3) belong here; a *near*-singular
            one would have a huge vertex, so a nonempty ``dropped`` makes any certificate
            conditional (``certify`` says so). Always empty for finite kappa unless G-bar is
            rank deficient.
        hadamard: (N,) the Hadamard ratio of each support (1 = orthogonal, 0 = singular); for
            finite kappa, that of G Sigma G^T.
        stiffness_ratio: kappa (static).
        tol: the singularity tolerance used (static).
        wrench_dim: r (static).

    Examples:
        The paper's Example 3 (three contacts at 120 degrees, normals through the centre,
        mu = 0.5) has D = 6 force coordinates and C(6, 3) = 20 supports, 4 of them singular
        (their lines of action meet in one point):

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> G = rg.grasp_matrix(rg.Contacts.planar(p, -p, mu=0.5))
        >>> B = rg.polyhedral_bound(G, jnp.array([1.0, 0.0, 0.0]))
        >>> B.points.shape, int(B.valid.sum()), int(B.dropped.sum())
        ((20, 6), 16, 4)
        >>> B.supports[:2].tolist(), bool(B.rank_deficient)
        ([[0, 1, 2], [0, 1, 3]], False)
    """

    points: jax.Array
    valid: jax.Array
    dropped: jax.Array
    hadamard: jax.Array
    stiffness_ratio: float = dataclasses.field(default=math.inf, metadata=dict(static=True))
    tol: float = dataclasses.field(default=0.0, metadata=dict(static=True))
    wrench_dim: int = dataclasses.field(default=3, metadata=dict(static=True))

    @property
    def supports(self) -> np.ndarray:
        """(N, r) coordinate supports (kappa = inf) or (N, D) 0/1 stiffness corners (finite)."""
        D = self.points.shape[-1]
        if math.isinf(self.stiffness_ratio):
            return support_indices(D, self.wrench_dim)
        return corner_patterns(D)

    @property
    def rank_deficient(self) -> jax.Array:
        """True where no support is valid: G-bar does not have full rank r."""
        return ~jnp.any(self.valid, axis=-1)


jax.tree_util.register_dataclass(
    Bound,
    data_fields=["points", "valid", "dropped", "hadamard"],
    meta_fields=["stiffness_ratio", "tol", "wrench_dim"],
)


def _check_ratio(stiffness_ratio) -> float:
    try:
        kappa = float(stiffness_ratio)
    except (TypeError, ValueError, jax.errors.ConcretizationTypeError) as e:
        raise ValueError(
            "stiffness_ratio: must be a concrete Python number >= 1 or math.inf (it fixes the "
            f"number of bound points; mark it static under jit), got {stiffness_ratio!r}"
        ) from e
    if not (kappa >= 1.0):
        raise ValueError(f"stiffness_ratio: must be >= 1 (or math.inf), got {stiffness_ratio}")
    return kappa


def _check_gbar(Gbar):
    try:
        Gbar = jnp.asarray(Gbar)
    except (TypeError, ValueError) as e:
        raise ValueError(f"Gbar: expected an array of numbers ({e})") from None
    if Gbar.ndim != 2 or Gbar.shape[0] not in (3, 6):
        raise ValueError(
            f"Gbar: expected shape (3, D) or (6, D) for one grasp, got {Gbar.shape} "
            "(batch with jax.vmap)"
        )
    if Gbar.shape[1] < Gbar.shape[0]:
        raise ValueError(
            f"Gbar: {Gbar.shape[1]} force coordinates cannot span the {Gbar.shape[0]}-dimensional "
            "wrench space; too few contacts for the rank"
        )
    if not jnp.issubdtype(Gbar.dtype, jnp.floating):
        Gbar = Gbar.astype(jnp.zeros(()).dtype)
    if not is_traced(Gbar) and not np.all(np.isfinite(np.asarray(Gbar))):
        raise ValueError("Gbar: contains NaN or inf")
    return Gbar


def _check_tol(tol):
    try:
        t = float(tol)
    except (TypeError, ValueError):
        raise ValueError(f"tol: expected a number in [0, 1), got {tol!r}") from None
    if not (0 <= t < 1):
        raise ValueError(f"tol: expected a number in [0, 1), got {tol!r}")
    return t


def _check_w(w, Gbar):
    try:
        w = jnp.asarray(w, Gbar.dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"w: expected an array of numbers ({e})") from None
    if w.shape[-1:] != (Gbar.shape[0],):
        raise ValueError(f"w: expected trailing axis of size {Gbar.shape[0]}, got shape {w.shape}")
    if not is_traced(w) and not np.all(np.isfinite(np.asarray(w))):
        raise ValueError("w: contains NaN or inf")
    return w


def support_hadamard(Gbar, length_scale=None):
    """(N,) Hadamard ratio of every support S of the nondimensional G-hat (unit-free, F6).

    G-hat is G-bar with its torque rows divided by a characteristic length L [m]
    (``length_scale``; default the largest moment arm of G-bar's force columns,
    :func:`robustgrasp._numerics.torque_length`), so the ratio |det G-hat_S| / prod_j ||g-hat_j||
    does not change with the length unit (the plain G-bar's would: its torque rows scale with
    the unit while its force rows do not).
    """
    r, D = Gbar.shape
    if r == 3:
        return _supports_r3(Gbar, length_scale)[2]
    Ghat, L = nondimensional(Gbar, length=length_scale)
    S = support_indices(D, r)
    GS = jax.lax.stop_gradient(jnp.transpose(Ghat[:, S], (1, 0, 2)))
    det = det_lead(GS)
    had = hadamard_ratio(GS, det)
    if length_scale is None:
        # The bare-G-bar length cannot tell a zero moment arm from round-off: when every arm is
        # round-off (frictionless lines all through the origin) it would blow the round-off up
        # to O(1). The plain G-bar's own ratios (the same determinants, times L^q) catch that;
        # they are unit-dependent only for lengths beyond ~1e12 or below ~1e-12 of the unit.
        q = r - (2 if r == 3 else 3)
        GSr = jax.lax.stop_gradient(jnp.transpose(Gbar[:, S], (1, 0, 2)))
        raw = hadamard_ratio(GSr, det * jax.lax.stop_gradient(L) ** q)
        had = jnp.where(jnp.any(raw > singular_tol(Gbar.dtype)), had, 0.0)
    return had


def _supports_r3(Gbar, length_scale=None):
    """Every support of a planar G-bar (r = 3) in closed form, elementwise over the supports.

    Returns ``(g, cof, hadamard)``: g[j][i] (N,) entry i of support column j (with gradient);
    cof[j][i] (N,) entry i of the cross product of the other two columns (cyclic order, so that
    row j of G_S^{-1} is cof[j] / det G_S and det G_S = g[0] . cof[0]); hadamard (N,) as
    :func:`support_hadamard`. The same arithmetic as the batched-matrix form (adjugate rows,
    the determinant on G-hat), written on (N,) vectors: under ``jax.vmap`` XLA fuses it into a
    few passes over (batch, N) arrays instead of many passes over (batch, N, 3, 3) ones.
    """
    D = Gbar.shape[1]
    S = support_indices(D, 3)
    g = [[Gbar[i, S[:, j]] for i in range(3)] for j in range(3)]
    cof = [cross_lists(g[1], g[2]), cross_lists(g[2], g[0]), cross_lists(g[0], g[1])]
    # the Hadamard ratio (a decision: no gradient) of G-hat = diag(1, 1, 1/L) G-bar
    L = torque_length(Gbar) if length_scale is None else length_scale
    L = jax.lax.stop_gradient(jnp.asarray(L, Gbar.dtype))
    inv_l = jnp.ones((), Gbar.dtype) / L
    gs = [[jax.lax.stop_gradient(x) for x in col] for col in g]
    gh = [[c[0], c[1], c[2] * inv_l] for c in gs]
    ch = cross_lists(gh[1], gh[2])
    det = jnp.abs(gh[0][0] * ch[0] + gh[0][1] * ch[1] + gh[0][2] * ch[2])
    tiny = jnp.finfo(Gbar.dtype).tiny

    def norm_prod(cols):
        n = [jnp.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) for c in cols]
        return jnp.maximum(n[0] * n[1] * n[2], tiny)

    had = det / norm_prod(gh)
    if length_scale is None:
        # see support_hadamard: the plain G-bar's ratios guard against round-off arms
        raw = det * L / norm_prod(gs)
        had = jnp.where(jnp.any(raw > singular_tol(Gbar.dtype)), had, 0.0)
    return g, cof, had


def _ninv_r3(g, cof, valid):
    """ninv[j][q] (N,): entry (j, q) of -G_S^{-1} = -cof[j][q] / det G_S on valid supports, 0
    elsewhere (double where: singular supports divide by 1, so no NaN reaches a gradient)."""
    det = g[0][0] * cof[0][0] + g[0][1] * cof[0][1] + g[0][2] * cof[0][2]
    det = jnp.where(valid, det, 1.0)
    return [[jnp.where(valid, -(cof[j][q] / det), 0.0) for q in range(3)] for j in range(3)]


def _place_r3(x, D, pos=None):
    """(..., N, D) from x[j] (..., N): x[j][..., n] at coordinate pos[j][n] (default S[n, j],
    the support's j-th coordinate), zeros elsewhere.

    One chain of selects on ``pos[j] == d``: XLA fuses it into the single pass that writes the
    output (a gather or a concatenation over d here is several times slower on CPU).
    """
    if pos is None:
        pos = [support_indices(D, 3)[:, j] for j in range(3)]
    lead = (1,) * (x[0].ndim - 1)
    d = jnp.arange(D)[None, :]
    m = [(jnp.asarray(p)[:, None] == d).reshape(lead + (-1, D)) for p in pos]
    e = [xj[..., :, None] for xj in x]
    return jnp.where(m[0], e[0], jnp.where(m[1], e[1], jnp.where(m[2], e[2], 0.0)))

def rank_ok(support_had, tol):
    """G-bar has full rank r iff some support is nonsingular (scale-free: on G-hat)."""
    return jnp.any(support_had > tol)


def vertex_maps(Gbar, stiffness_ratio=math.inf, tol=None, length_scale=None):
    """The linear maps of the bound: point n of P_w is ``A[n] @ w``.

    Args:
        Gbar: (r, D) grasp matrix of one grasp.
        stiffness_ratio: kappa = sigma_max / sigma_min >= 1, or ``math.inf`` (the paper's bound).
        tol: singularity threshold on the Hadamard ratio of the nondimensional supports
            (:func:`support_hadamard`); default :func:`singular_tol` of the dtype.
        length_scale: the length L [m] dividing the torque rows for that test; default the
            largest moment arm of G-bar's force columns (the engine passes the largest contact
            distance from the origin; pass it for frictionless grasps whose lines all meet the
            origin, whose arms are round-off).

    Returns:
        ``(A, valid, hadamard, tol)``: A (N, D, r); valid (N,) bool; hadamard (N,); tol float.
        Invalid maps are zero. For kappa = inf, ``hadamard`` is that of each support; for finite
        kappa, of each corner's nondimensional G Sigma G^T (for information: every corner is
        valid exactly when G-bar has full rank, decided on the supports).

    Examples:
        The paper's Example 3 (three contacts at 120 degrees, normals through the centre,
        mu = 0.5) has D = 6 force coordinates and C(6, 3) = 20 supports, 4 of them singular
        (their lines of action meet in one point):

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> G = rg.grasp_matrix(rg.Contacts.planar(p, -p, mu=0.5))
        >>> A, valid, had, tol = rg.vertex_maps(G)
        >>> A.shape, int(valid.sum())
        ((20, 6, 3), 16)

        Point n of the bound of a wrench w is ``A[n] @ w``, the basic solution of support n:

        >>> w = jnp.array([1.0, 0.0, 0.2])
        >>> n = int(np.flatnonzero(valid)[0])
        >>> bool(jnp.allclose(G @ (A[n] @ w), -w))
        True
    """
    A, valid, had, tol, _ = _maps(Gbar, stiffness_ratio, tol, length_scale)
    return A, valid, had, tol


def _ratio_is_inf(kappa) -> bool:
    """kappa = inf? A JAX array stands for a finite ratio given as data (one compilation for
    every finite value; the 2^D - 1 corners do not depend on its value)."""
    return not isinstance(kappa, jax.Array) and math.isinf(kappa)


def _maps(Gbar, stiffness_ratio=math.inf, tol=None, length_scale=None):
    """:func:`vertex_maps` plus the supports' Hadamard ratios (the rank test, the null basis).

    ``stiffness_ratio`` may also be a (validated, finite) JAX scalar: then traced.
    """
    Gbar = _check_gbar(Gbar)
    kappa = (stiffness_ratio if isinstance(stiffness_ratio, jax.Array)
             else _check_ratio(stiffness_ratio))
    r, D = Gbar.shape
    tol = singular_tol(Gbar.dtype) if tol is None else _check_tol(tol)
    eye = jnp.eye(r, dtype=Gbar.dtype)
    if _ratio_is_inf(kappa) and r == 3:
        g, cof, sup_had = _supports_r3(Gbar, length_scale)
        valid = sup_had > tol
        ninv = _ninv_r3(g, cof, valid)
        if D <= 8:
            # A[n, d, q] = ninv[j][q][n] where S[n, j] = d: one fused select chain
            A = jnp.stack([_place_r3([ninv[j][q] for j in range(3)], D) for q in range(3)],
                          axis=-1)
        else:
            # many supports (planar k >= 5): the static gather below is faster
            ninv = jnp.stack([jnp.stack(row, axis=-1) for row in ninv], axis=-2)  # (N, r, r)
            S = support_indices(D, r)
            padded = jnp.concatenate([ninv, jnp.zeros((len(S), 1, r), ninv.dtype)], axis=1)
            A = padded[np.arange(len(S))[:, None], _position_map(D, r)]  # (N, D, r)
        return A, valid, sup_had, tol, sup_had
    sup_had = support_hadamard(Gbar, length_scale)
    if _ratio_is_inf(kappa):
        S = support_indices(D, r)  # (N, r)
        GS = jnp.transpose(Gbar[:, S], (1, 0, 2))  # (N, r, r): columns of the support
        valid = sup_had > tol
        GS_safe = jnp.where(valid[:, None, None], GS, eye)  # double where: no NaN gradients
        ninv = jnp.where(valid[:, None, None], -inv_lead(GS_safe), 0.0)  # (N, r, r)
        # place row j of -G_S^{-1} at coordinate S[n, j] by a static gather (a one-hot einsum
        # here ran 5x slower under vmap on CPU)
        padded = jnp.concatenate([ninv, jnp.zeros((len(S), 1, r), ninv.dtype)], axis=1)
        A = padded[np.arange(len(S))[:, None], _position_map(D, r)]  # (N, D, r)
        return A, valid, sup_had, tol, sup_had
    A, had, ok = _corner_maps(Gbar, kappa, rank_ok(sup_had, tol), length_scale)
    return A, jnp.broadcast_to(ok, had.shape), had, tol, sup_had


def _corner_maps(Gbar, kappa, full_rank, length_scale=None):
    """(A (N, D, r), hadamard (N,), full_rank) of the 2^D - 1 stiffness corners (F1, F5).

    A_Sigma = -Sigma G^T (G Sigma G^T)^{-1}, computed on G-hat = T G (T = diag(1, 1/L)) through
    the QR factorisation Sigma^{1/2} G-hat^T = Q R (:func:`_corner_maps_soa`): G-hat Sigma
    G-hat^T = R^T R, so A_Sigma = -Sigma^{1/2} Q R^{-T} T. Inverting G Sigma G^T directly loses
    eps * kappa cond(G)^2 (2e-7 relative at kappa = 1e9, enough to push corner points outside
    the kappa = inf bound); the QR route loses eps sqrt(kappa) cond(G). G Sigma G^T is positive
    definite for every corner exactly when G-bar has full rank, so validity is that one rank
    test: a Hadamard test on G Sigma G^T itself fails for large kappa (its ratio falls like
    1 / kappa^2 although the matrix is well defined), which reported every kappa >= 1e7 as
    rank deficient. ``hadamard`` is that ratio, for information.
    """
    r, D = Gbar.shape
    Ghat, L = nondimensional(Gbar, length=length_scale)
    nf = 2 if r == 3 else 3
    T = jnp.concatenate([jnp.ones(nf, Gbar.dtype), jnp.full(r - nf, 1.0, Gbar.dtype) / L])
    A = _corner_maps_soa(Ghat[:, :, None], T[:, None], kappa)[..., 0]  # (N, D, r)
    A = jnp.where(full_rank, A, 0.0)
    sigma = jnp.where(jnp.asarray(corner_patterns(D), bool), kappa, 1.0).astype(Gbar.dtype)
    M = jnp.einsum("rd,nd,qd->nrq", Ghat, sigma, Ghat)
    return A, hadamard_ratio(M), full_rank


def _corner_maps_soa(Gh, T, kappa):
    """Corner stiffness maps A (N, D, r, B) = -Sigma^{1/2} Q R^{-T} T, batch last.

    Sigma^{1/2} G-hat^T = Q R by Gram-Schmidt with reorthogonalisation ("twice is enough"),
    unrolled over the r columns, elementwise over (N, D, B): the condition number is
    sqrt(kappa) cond(G), where inverting G Sigma G^T would square it (an error of eps kappa:
    2e-8 relative at kappa = 1e8). Plain arithmetic, no LAPACK call: a batched
    ``jnp.linalg.qr`` inside a jitted computation deadlocked XLA:CPU about one run in six
    (jaxlib 0.10.2, 2-core machine). Rank-deficient grasps get finite garbage (masked by the
    caller), with NaN-free gradients (double where on each pivot).
    """
    r, D = Gh.shape[:2]
    dtype = Gh.dtype
    Z = corner_patterns(D)
    sroot = jnp.where(jnp.asarray(Z, bool), jnp.sqrt(jnp.asarray(kappa, dtype)),
                      jnp.ones((), dtype))  # (N, D)
    cols = [sroot[:, :, None] * Gh[j][None] for j in range(r)]  # column j of B: (N, D, B)
    Q, R = [], [[None] * r for _ in range(r)]
    for j in range(r):
        v = cols[j]
        for i in range(j):
            R[i][j] = 0.0
        for _ in range(2):  # twice is enough: Q orthonormal to eps whatever the conditioning
            for i in range(j):
                rij = jnp.sum(Q[i] * v, axis=1)  # (N, B)
                v = v - rij[:, None] * Q[i]
                R[i][j] = R[i][j] + rij
        sq = jnp.sum(v * v, axis=1)
        pos = sq > 0
        R[j][j] = jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 1.0)
        Q.append(v / R[j][j][:, None])
    # X = R^{-T} diag(T), lower triangular: X[i][q] = (T_q [i = q] - sum_m R[m][i] X[m][q]) / R_ii
    X = [[None] * r for _ in range(r)]
    for q in range(r):
        for i in range(q, r):
            acc = T[q][None] if i == q else 0.0
            for m in range(q, i):
                acc = acc - R[m][i] * X[m][q]
            X[i][q] = acc / R[i][i]
    return jnp.stack(
        [-sroot[:, :, None] * sum(Q[i] * X[i][q][:, None] for i in range(q, r)) for q in range(r)],
        axis=2)


def polyhedral_bound(Gbar, w, stiffness_ratio=math.inf, tol=None, length_scale=None) -> Bound:
    """The polyhedral bound P_w as its finite point set (Theorem 1 with F2 / F5).

    Args:
        Gbar: (r, D) grasp matrix (:func:`grasp_matrix`).
        w: (..., r) external wrench(es) [N, N m], torque about the object origin; any batch axes.
        stiffness_ratio: kappa = inf for the paper's arbitrary stiffnesses (basic solutions over
            all C(D, r) supports), or a finite ratio >= 1 (2^D - 1 corner stiffness solutions).
        tol: singularity threshold (F6) on the Hadamard ratio of the nondimensional supports
            (torque rows divided by ``length_scale``, so unit-free); default from the dtype, see
            :func:`singular_tol`.
        length_scale: that length L [m]; default the largest moment arm of G-bar's force
            columns (for point contacts max_i ||p_i|| up to sqrt(2)). Pass the largest contact
            distance from the origin for frictionless grasps whose lines all meet the origin.

    Returns:
        :class:`Bound` with ``points`` (..., N, D) and ``valid`` (..., N).

    Raises:
        ValueError: for NaN / inf in ``Gbar`` or ``w``, and for a rank-deficient G-bar (no
            nonsingular support: the contacts cannot resist every wrench, and P_w is not the
            bound of Theorem 1). Under ``jax.jit`` these cannot be checked: a rank-deficient
            G-bar then gives ``valid`` all False and ``rank_deficient`` True.

    Examples:
        The paper's Example 3 (three contacts at 120 degrees, normals through the centre,
        mu = 0.5) has D = 6 force coordinates and C(6, 3) = 20 supports, 4 of them singular
        (their lines of action meet in one point):

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> G = rg.grasp_matrix(rg.Contacts.planar(p, -p, mu=0.5))
        >>> B = rg.polyhedral_bound(G, jnp.array([1.0, 0.0, 0.0]))
        >>> B.points.shape, int(B.valid.sum())
        ((20, 6), 16)

        Every valid point balances the wrench (G-bar b = -w), and any batch of wrenches or of
        grasps works (``jax.vmap`` over G-bar); a finite stiffness ratio gives the 2^6 - 1 = 63
        corner solutions instead:

        >>> W = jnp.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.1]])
        >>> rg.polyhedral_bound(G, W).points.shape
        (2, 20, 6)
        >>> rg.polyhedral_bound(G, W, stiffness_ratio=10.0).points.shape
        (2, 63, 6)
    """
    Gbar = _check_gbar(Gbar)
    w = _check_w(w, Gbar)
    kappa = _check_ratio(stiffness_ratio)
    r, D = Gbar.shape
    batch = w.shape[:-1]
    if math.isinf(kappa) and r == 3:
        # Planar: every support in closed form (adjugate rows over (N,) vectors); the points
        # x_j = -(row j of G_S^{-1}) . w are placed at their coordinates by static selects, in
        # the one fused pass that writes the (..., N, D) output.
        tol = singular_tol(Gbar.dtype) if tol is None else _check_tol(tol)
        g, cof, had = _supports_r3(Gbar, length_scale)
        valid = had > tol
        _refuse_rank_deficient(had, tol)
        ninv = _ninv_r3(g, cof, valid)
        # invalid slots repeat the first valid support (see below), substituted in the small
        # (N,) arrays rather than in the large output
        first = jnp.argmax(valid)
        ninv = [[jnp.where(valid, x, x[first]) for x in row] for row in ninv]
        S = support_indices(D, 3)
        lead = (1,) * len(batch)
        wq = [w[..., q].reshape(batch + (1,)) for q in range(r)]
        x = [sum(ninv[j][q].reshape(lead + ninv[j][q].shape) * wq[q] for q in range(r))
             for j in range(r)]
        if D <= 8:
            pos = [jnp.where(valid, S[:, j], jnp.asarray(S[:, j])[first]) for j in range(3)]
            # x and pos are written once: left to itself XLA recomputes them for every output
            # coordinate (1.1-1.5x slower, measured under vmap on CPU)
            x, pos = jax.lax.optimization_barrier((x, pos))
            pts = _place_r3(x, D, pos)
        else:
            # many supports (planar k >= 5): a static gather places the r coordinates
            pos = jnp.asarray(_position_map(D, r))
            pos = jnp.where(valid[:, None], pos, pos[first])
            xp = jnp.stack(x + [jnp.zeros_like(x[0])], axis=-1)  # (..., N, r + 1)
            pts = xp[..., np.arange(len(S))[:, None], pos]
    elif math.isinf(kappa) and math.comb(D, r) * D > 256:
        # Large supports sets (planar k >= 5, spatial): solve for the r support coordinates only
        # and place them with a gather; materialising the (N, D, r) maps cost 1.4-2x here.
        tol = singular_tol(Gbar.dtype) if tol is None else _check_tol(tol)
        S = support_indices(D, r)
        GS = jnp.transpose(Gbar[:, S], (1, 0, 2))
        had = support_hadamard(Gbar, length_scale)
        valid = had > tol
        _refuse_rank_deficient(had, tol)
        GS_safe = jnp.where(valid[:, None, None], GS, jnp.eye(r, dtype=Gbar.dtype))
        # invalid slots repeat the first valid support (see below), substituted in the small
        # (N, r, r) and (N, D) arrays rather than in the large output
        first = jnp.argmax(valid)
        ninv = -inv_lead(GS_safe)
        ninv = jnp.where(valid[:, None, None], ninv, ninv[first])
        pos = jnp.asarray(_position_map(D, r))
        pos = jnp.where(valid[:, None], pos, pos[first])
        x = jnp.einsum("nij,...j->...ni", ninv, w)  # (..., N, r)
        xp = jnp.concatenate([x, jnp.zeros(x.shape[:-1] + (1,), x.dtype)], axis=-1)
        pts = xp[..., np.arange(len(S))[:, None], pos]
        pts = jnp.where(jnp.any(valid), pts, 0.0)
    else:
        A, valid, had, tol, sup_had = _maps(Gbar, kappa, tol, length_scale)
        _refuse_rank_deficient(sup_had, tol)
        # Invalid slots repeat the first valid map: their points lie in P_w, so unmasked maxima
        # of convex functions stay exact and nothing outside P_w is ever reported. Substituted
        # in the small (N, D, r) maps, not in the large output.
        first = jnp.argmax(valid)
        A = jnp.where(valid[:, None, None], A, A[first])
        # points = A w as r broadcast multiply-adds, which XLA fuses into one pass writing the
        # output (an einsum here ran 1.3-1.8x slower under vmap on CPU for planar k = 3).
        lead = (1,) * len(batch)
        pts = sum(
            A[:, :, j].reshape(lead + A.shape[:2]) * w[..., j].reshape(batch + (1, 1))
            for j in range(r)
        )
    return Bound(
        points=pts,
        valid=jnp.broadcast_to(valid, pts.shape[:-1]),
        dropped=~valid,
        hadamard=had,
        stiffness_ratio=kappa,
        tol=tol,
        wrench_dim=Gbar.shape[0],
    )


def _refuse_rank_deficient(support_had, tol):
    if not is_traced(support_had) and not bool(rank_ok(support_had, tol)):
        best = float(jnp.max(support_had))
        raise ValueError(
            "Gbar: rank deficient (every support is singular: largest nondimensional Hadamard "
            f"ratio {best:.3g} <= tol {tol:.3g}); the contacts cannot resist every wrench "
            "(e.g. all lines of action through one point), so there is no bound P_w"
        )


def stiffness_solution(Gbar, w, sigma) -> jax.Array:
    """Delta f_Sigma(w) = -Sigma G^T (G Sigma G^T)^{-1} w (F1; proof of Lemma 3.3).

    The force change of the quasi-rigid model for contact stiffnesses ``sigma`` (D,), one per
    coordinate (sigma^t, sigma^n per contact, in G-bar's column order), all > 0. ``w`` (..., r)
    and ``sigma`` (..., D) broadcast against each other. Returns (..., D).

    Examples:
        The paper's Example 3 (three contacts at 120 degrees, normals through the centre):

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> G = rg.grasp_matrix(rg.Contacts.planar(p, -p, mu=0.5))
        >>> w = jnp.array([1.0, 0.0, 0.0])
        >>> f = rg.stiffness_solution(G, w, jnp.ones(6))
        >>> bool(jnp.allclose(G @ f, -w))
        True

        Equal stiffnesses give the minimum-norm solution -G-bar^+ w (Lemma 3.3):

        >>> bool(jnp.allclose(f, rg.particular_solution(G, w)))
        True
    """
    Gbar = _check_gbar(Gbar)
    w = _check_w(w, Gbar)
    try:
        sigma = jnp.asarray(sigma, Gbar.dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"sigma: expected an array of numbers ({e})") from None
    if sigma.shape[-1:] != (Gbar.shape[1],):
        raise ValueError(
            f"sigma: expected trailing axis of size {Gbar.shape[1]}, got {sigma.shape}"
        )
    if w.shape[-1:] != (Gbar.shape[0],):
        raise ValueError(f"w: expected trailing axis of size {Gbar.shape[0]}, got shape {w.shape}")
    if not is_traced(sigma) and not (np.all(np.isfinite(np.asarray(sigma))) and
                                     np.all(np.asarray(sigma) > 0)):
        raise ValueError("sigma: stiffnesses must be finite and > 0")
    batch = jnp.broadcast_shapes(w.shape[:-1], sigma.shape[:-1])
    w = jnp.broadcast_to(w, batch + w.shape[-1:])
    sigma = jnp.broadcast_to(sigma, batch + sigma.shape[-1:])
    GT = jnp.broadcast_to(Gbar.T, batch + Gbar.T.shape)
    SGt = sigma[..., :, None] * GT  # (..., D, r)
    M = jnp.einsum("rd,...dq->...rq", Gbar, SGt)
    y = jnp.linalg.solve(M, w[..., None])
    return -(SGt @ y)[..., 0]
