"""Robust grasp synthesis: where k contacts should touch an object and how hard to preload them.

The paper (Rimon, Burdick & Omata) chooses preloads for given contacts and names contact placement
as future work. Here the contact *parameters* (boundary coordinates of a :mod:`robustgrasp.shapes`
shape) are the decision variables and the objective is the exact minimal robust preload of F4:

    required_preload(params) = min objective(f0)  s.t.  G-bar f0 = 0,  f0 + b in FC for every bound
                               point b at every wrench of W (Lemma 5.1 with F3),

a tiny LP per placement. It is solved here by *vertex enumeration in structure-of-arrays layout*:
the batch axis is the last (minor) axis of every array, so each of the candidate m x m solves is a
handful of fused, vectorised elementwise operations over thousands of candidates (measured 5-10x
faster on CPU than the same code batched on the leading axis by ``vmap``, and >100x faster than a
LAPACK ``solve`` per basis). For the ``"max"`` objective the epigraph variable is eliminated
(:func:`_lp_bases`): planar k = 3 needs 71 systems of 3 x 3 instead of the epigraph LP's 111 of
4 x 4. The optimum is read at its basis, x* = A_B^{-1} b_B, so gradients with respect to the
geometry are implicit differentiation of the KKT conditions at the optimal vertex (piecewise
smooth; the objective has kinks where the optimal basis changes). Batches are evaluated in blocks
of 256 candidates (``lax.map``) so every (bases x block) intermediate stays in cache: 3x faster
than one block of 8192. The kernels are compiled with XLA:CPU's YNNPACK fusions off
(:func:`robustgrasp._numerics.soa_jit`): YNNPACK transposes around every reduction over a small
major axis and ran these kernels 3-4x slower. Measured (benchmarks/bench_synthesis.py, 2 shared
CPU cores, float64, ellipse k = 3, |W| = 8): 1.3-1.7e5 exact candidates/s for the max objective
(3-4e4 with XLA's default options), warm certified design ~0.5 s.

Jit caches: the kernels are module-level jitted functions whose static arguments are the LP
options and the (hashable) search space; shapes, W and mu are traced pytrees. A second synthesis
with the same shape type, k and options reuses the compiled code (``_cache_size()``); a shape of
the same type whose table has another size (planar curves choose their arc-length table size) or
another number of wrench vertices compiles anew.

Search (:func:`synthesize`):

* ``"sampling"``: the cross-entropy method over contact parameters (thousands of candidates per
  batch, each scored by the exact LP); elites are aligned by contact permutation before the fit.
* ``"gradient"``: Adam (``optax.scale_by_adam``) on the exact LP value from many feasible starts
  at once. A random start is often infeasible (the LP value is +inf with zero gradient there),
  so starts are drawn from a screened batch of feasible placements, and a step that leaves the
  feasible set (or breaks a constraint) is rejected: the start returns to its best point with
  its moments cleared and a halved step size.
* ``"hybrid"``: sampling, then gradient refinement of the best elites.

Every design ends with a float64 re-solve of the preload LP by scipy HiGHS (independent of the JAX
engine and of its dtype) and :func:`robustgrasp.certify`. A problem for which no feasible placement
is found ends with status ``"infeasible"`` and no preload, never a fake design.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._bound import corner_patterns, support_indices
from ._contacts import Contacts
from ._grasp import grasp_matrix
from ._numerics import default_float, singular_tol, soa_jit
from ._robust import PreloadResult, PreloadStatus, _cone_rows
from ._wrenches import WrenchSet

__all__ = [
    "Constraints",
    "GraspDesign",
    "required_preload",
    "grasp_preload",
    "synthesize",
]

_MAX_BASES = 4000  # above this many LP bases per candidate, fall back to the engine's IPM


# =============================================================================== small SoA algebra
# Arrays are (n, n, *batch): structure first, batch last (see the module docstring for why).


def _det2(a, b, c, d):
    return a * d - b * c


def _adjugate_lists(M):
    """(adj as nested lists [[(...)]], det (...)) for n <= 4 in closed form (M^-1 = adj / det).

    Lists, not stacked arrays, so that XLA fuses each entry's arithmetic with its consumer.
    """
    n = M.shape[0]
    a = [[M[i, j] for j in range(n)] for i in range(n)]
    if n == 1:
        return [[jnp.ones_like(a[0][0])]], a[0][0]
    if n == 2:
        return [[a[1][1], -a[0][1]], [-a[1][0], a[0][0]]], _det2(a[0][0], a[0][1], a[1][0],
                                                                  a[1][1])
    if n == 3:
        def cof(i, j):  # cofactor C_ij; adj = C^T
            r = [x for x in range(3) if x != i]
            c = [x for x in range(3) if x != j]
            sgn = 1.0 if (i + j) % 2 == 0 else -1.0
            return sgn * _det2(a[r[0]][c[0]], a[r[0]][c[1]], a[r[1]][c[0]], a[r[1]][c[1]])

        C = [[cof(i, j) for j in range(3)] for i in range(3)]
        det = a[0][0] * C[0][0] + a[0][1] * C[0][1] + a[0][2] * C[0][2]
        return [[C[j][i] for j in range(3)] for i in range(3)], det

    def m2(r0, r1, i, j):
        return a[r0][i] * a[r1][j] - a[r0][j] * a[r1][i]

    s0, s1, s2 = m2(0, 1, 0, 1), m2(0, 1, 0, 2), m2(0, 1, 0, 3)
    s3, s4, s5 = m2(0, 1, 1, 2), m2(0, 1, 1, 3), m2(0, 1, 2, 3)
    c0, c1, c2 = m2(2, 3, 0, 1), m2(2, 3, 0, 2), m2(2, 3, 0, 3)
    c3, c4, c5 = m2(2, 3, 1, 2), m2(2, 3, 1, 3), m2(2, 3, 2, 3)
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    adj = [
        [a[1][1] * c5 - a[1][2] * c4 + a[1][3] * c3, -a[0][1] * c5 + a[0][2] * c4 - a[0][3] * c3,
         a[3][1] * s5 - a[3][2] * s4 + a[3][3] * s3, -a[2][1] * s5 + a[2][2] * s4 - a[2][3] * s3],
        [-a[1][0] * c5 + a[1][2] * c2 - a[1][3] * c1, a[0][0] * c5 - a[0][2] * c2 + a[0][3] * c1,
         -a[3][0] * s5 + a[3][2] * s2 - a[3][3] * s1, a[2][0] * s5 - a[2][2] * s2 + a[2][3] * s1],
        [a[1][0] * c4 - a[1][1] * c2 + a[1][3] * c0, -a[0][0] * c4 + a[0][1] * c2 - a[0][3] * c0,
         a[3][0] * s4 - a[3][1] * s2 + a[3][3] * s0, -a[2][0] * s4 + a[2][1] * s2 - a[2][3] * s0],
        [-a[1][0] * c3 + a[1][1] * c1 - a[1][2] * c0, a[0][0] * c3 - a[0][1] * c1 + a[0][2] * c0,
         -a[3][0] * s3 + a[3][1] * s1 - a[3][2] * s0, a[2][0] * s3 - a[2][1] * s1 + a[2][2] * s0],
    ]
    return adj, det


def _gauss_det(M):
    """det of (n, n, ...) by Gaussian elimination with partial pivoting (n >= 5; no gradient)."""
    M = jax.lax.stop_gradient(M)
    n = M.shape[0]
    det = jnp.ones(M.shape[2:], M.dtype)
    rows = list(M)
    for j in range(n):
        piv = jnp.stack([jnp.abs(rows[i][j]) for i in range(j, n)])
        p = jnp.argmax(piv, axis=0) + j
        sel = [(p == i) for i in range(j, n)]
        top = sum(jnp.where(s, rows[i], 0.0) for s, i in zip(sel, range(j, n)))
        old = rows[j]
        for s, i in zip(sel[1:], range(j + 1, n)):
            rows[i] = jnp.where(s, old, rows[i])
        rows[j] = top
        det = det * jnp.where(p == j, 1.0, -1.0) * top[j]
        pv = jnp.where(top[j] == 0, 1.0, top[j])
        for i in range(j + 1, n):
            rows[i] = rows[i] - (rows[i][j] / pv)[None] * top
    return det


def _gauss_solve(M, B):
    """X = M^{-1} B for (n, n, ...) and (n, q, ...), partial pivoting, unrolled (any n)."""
    n = M.shape[0]
    aug = [jnp.concatenate([M[i], B[i]], axis=0) for i in range(n)]  # rows (n + q, ...)
    for j in range(n):
        piv = jnp.stack([jnp.abs(aug[i][j]) for i in range(j, n)])
        p = jnp.argmax(piv, axis=0) + j
        sel = [(p == i) for i in range(j, n)]
        top = sum(jnp.where(s, aug[i], 0.0) for s, i in zip(sel, range(j, n)))
        old = aug[j]
        for s, i in zip(sel[1:], range(j + 1, n)):
            aug[i] = jnp.where(s, old, aug[i])
        aug[j] = top
        for i in range(j + 1, n):
            aug[i] = aug[i] - (aug[i][j] / top[j])[None] * top
    X = [None] * n
    for i in reversed(range(n)):
        acc = aug[i][n:]
        for j in range(i + 1, n):
            acc = acc - aug[i][j][None] * X[j]
        X[i] = acc / aug[i][i][None]
    return jnp.stack(X)


def _hadamard(M, det, axis):
    """|det| / prod of the norms of the columns (axis=0) or rows (axis=1): in [0, 1]."""
    norms = jnp.prod(jnp.sqrt(jnp.sum(jax.lax.stop_gradient(M) ** 2, axis=axis)), axis=0)
    return jnp.abs(jax.lax.stop_gradient(det)) / jnp.maximum(norms, jnp.finfo(M.dtype).tiny)


def _safe_inverse(M, norm_axis=0):
    """(inv (n, n, ...), ok (...), hadamard (...)): double-where on singular M (zero inverse)."""
    n = M.shape[0]
    eye = jnp.eye(n, dtype=M.dtype).reshape((n, n) + (1,) * (M.ndim - 2))
    if n <= 4:
        # adj(M) is finite even for singular M, so one pass with a safe divisor is NaN-free
        adj, det = _adjugate_lists(M)
        had = _hadamard(M, det, norm_axis)
        ok = had > singular_tol(M.dtype)
        dsafe = jnp.where(ok, det, 1.0)
        inv = jnp.stack([jnp.stack([jnp.where(ok, e / dsafe, 0.0) for e in row]) for row in adj])
        return inv, ok, had
    det = _gauss_det(M)
    had = _hadamard(M, det, norm_axis)
    ok = had > singular_tol(M.dtype)
    Ms = jnp.where(ok, M, eye)
    inv = _gauss_solve(Ms, jnp.broadcast_to(eye, M.shape))
    return jnp.where(ok, inv, 0.0), ok, had


def _safe_solve(M, b, norm_axis=1):
    """(x (n, ...), ok): x = M^{-1} b, zero where M is (numerically) singular."""
    n = M.shape[0]
    eye = jnp.eye(n, dtype=M.dtype).reshape((n, n) + (1,) * (M.ndim - 2))
    if n <= 4:
        adj, det = _adjugate_lists(M)
        ok = _hadamard(M, det, norm_axis) > singular_tol(M.dtype)
        dsafe = jnp.where(ok, det, 1.0)
        x = [jnp.where(ok, sum(adj[i][j] * b[j] for j in range(n)) / dsafe, 0.0)
             for i in range(n)]
        return jnp.stack(x), ok
    det = _gauss_det(M)
    ok = _hadamard(M, det, norm_axis) > singular_tol(M.dtype)
    x = _gauss_solve(jnp.where(ok, M, eye), b[:, None])[:, 0]
    return jnp.where(ok, x, 0.0), ok


def _esum(spec: str, x, y):
    """einsum of two operands as broadcast multiply + sum.

    ``jnp.einsum`` lowers a shared trailing batch index to a batched ``dot_general`` of tiny
    matrices, which XLA on CPU runs as thousands of separate micro-kernels (measured 20-50x
    slower here); broadcasting keeps it one fused elementwise loop over the batch.
    """
    ins, out = spec.split("->")
    a, b = ins.split(",")
    full = out + "".join(sorted(set(a + b) - set(out)))

    def expand(t, lab):
        perm = [lab.index(ch) for ch in full if ch in lab]
        t = jnp.transpose(t, perm)
        shape = [t.shape[[ch for ch in full if ch in lab].index(ch)] if ch in lab else 1
                 for ch in full]
        return t.reshape(shape)

    prod = expand(x, a) * expand(y, b)
    red = tuple(range(len(out), len(full)))
    return jnp.sum(prod, axis=red) if red else prod


# =============================================================================== the objective
@dataclasses.dataclass(frozen=True)
class _Config:
    """Static options of the preload LP (hashable: a jit cache key)."""

    k: int
    dim: int
    model: str
    stiffness_ratio: float
    objective: str
    cone: str
    facets: int
    include_unloaded: bool
    normal_rows: bool
    method: str  # "vertex" (SoA enumeration) or "ipm" (engine fallback)


def _make_config(shape, k, model, stiffness_ratio, objective, cone, facets, include_unloaded,
                 mu, method="auto") -> _Config:
    if objective not in ("sum", "max"):
        raise ValueError(f"objective: expected 'sum' or 'max', got {objective!r}")
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'pyramid' or 'exact', got {cone!r}")
    if not (isinstance(facets, int) and facets >= 3):
        raise ValueError(f"facets: expected an int >= 3, got {facets!r}")
    try:
        kappa = float(stiffness_ratio)
    except (TypeError, jax.errors.ConcretizationTypeError) as e:
        raise ValueError("stiffness_ratio: must be a concrete Python number (static)") from e
    if not kappa >= 1.0:
        raise ValueError(f"stiffness_ratio: must be >= 1 or math.inf, got {stiffness_ratio}")
    dim = int(shape.dim)
    if model not in (("point", "frictionless") if dim == 2 else ("point", "frictionless")):
        raise ValueError(f"model: expected 'point' or 'frictionless', got {model!r}")
    # mu > 0 makes f^n >= 0 implied by the cone rows; a traced mu may be zero: keep the rows.
    if model == "frictionless":
        normal_rows = False
    else:
        try:
            normal_rows = bool(np.any(np.asarray(mu) <= 0))
        except (TypeError, jax.errors.TracerArrayConversionError,
                jax.errors.ConcretizationTypeError):
            normal_rows = True
    cfg = _Config(int(k), dim, model, kappa, objective, cone, facets, bool(include_unloaded),
                  normal_rows, "vertex")
    nb = _n_lp_bases(cfg)
    if method == "auto":
        method = "vertex" if nb <= _MAX_BASES else "ipm"
    if method not in ("vertex", "ipm"):
        raise ValueError(f"method: expected 'auto', 'vertex' or 'ipm', got {method!r}")
    if cfg.dim == 3 and cone == "exact" and model != "frictionless":
        raise ValueError(
            "cone: the synthesis objective is an LP; use cone='pyramid' (an inscribed pyramid, "
            "conservative). The final certificate checks the exact Coulomb cones."
        )
    return dataclasses.replace(cfg, method=method)


def _coords_per_contact(cfg) -> int:
    if cfg.model == "frictionless":
        return 1
    return 2 if cfg.dim == 2 else 3


def _n_cone_rows(cfg) -> int:
    per = 1 if cfg.model == "frictionless" else (2 if cfg.dim == 2 else cfg.facets)
    return cfg.k * (per + (1 if cfg.normal_rows else 0))


def _null_dim(cfg) -> int:
    r = 3 if cfg.dim == 2 else 6
    return cfg.k * _coords_per_contact(cfg) - r


def _n_lp_bases(cfg) -> int:
    """Candidate vertices per placement (see :func:`_lp_bases`), counted without enumerating."""
    m, Lc, k = _null_dim(cfg), _n_cone_rows(cfg), cfg.k
    if m <= 0 or m > Lc:
        return 0
    n = math.comb(Lc, m)
    if cfg.objective == "max":
        n += sum(math.comb(k, j) * math.comb(Lc, m + 1 - j) for j in range(2, min(k, m + 1) + 1))
    return n


@functools.cache
def _lp_bases_cached(L_cone, m, k, is_max):
    """Row indices (NB, m) of the m x m systems whose solutions contain the LP optimum.

    Rows 0..L_cone-1 are the cone rows (C E) nu >= c. For ``"sum"`` the optimum is a vertex of
    that polyhedron Q: every m-subset of cone rows. For ``"max"`` (min t s.t. nu in Q,
    t >= f_i^n(nu)) a vertex of the epigraph LP in (nu, t) has j >= 1 active epigraph rows
    f_i^n = t, i in I, and m + 1 - j active cone rows. Eliminating t leaves m equations in nu: the
    cone rows and f_i^n - f_i0^n = 0 for i in I minus its first element i0 (rows L_cone + pair
    index, pairs in ``combinations(range(k), 2)`` order). All j = 1 bases collapse to the
    vertices of Q. Every such nu in Q is a feasible point with value max_i f_i^n(nu), so the
    least value over the candidates is the optimum: C(L, m) + sum_j C(k, j) C(L, m + 1 - j)
    systems of size m (planar k = 3: 71 of 3 x 3) instead of the epigraph LP's 111 of 4 x 4.
    """
    cone = [list(b) for b in itertools.combinations(range(L_cone), m)]
    if is_max:
        pair = {p: L_cone + i for i, p in enumerate(itertools.combinations(range(k), 2))}
        for j in range(2, min(k, m + 1) + 1):
            for I in itertools.combinations(range(k), j):
                diffs = [pair[(I[0], i)] for i in I[1:]]
                cone += [list(b) + diffs for b in itertools.combinations(range(L_cone), m + 1 - j)]
    return np.array(cone, np.int32).reshape(len(cone), m)


def _lp_bases(cfg):
    return _lp_bases_cached(_n_cone_rows(cfg), _null_dim(cfg), cfg.k, cfg.objective == "max")


def _contacts_batch(shape, params, mu, model):
    return jax.vmap(lambda u: shape.contacts(u, mu, model))(params)


def _evaluate_soa(params, shape, mu, wrenches: WrenchSet, cfg: _Config):
    """The exact preload LP for a batch of placements, batch-last internally.

    Args:
        params: (B, k) planar or (B, k, 2) spatial contact parameters.

    Returns:
        (value (B,), feasible (B,), forces (B, D), status (B,) int32).
    """
    dtype = params.dtype
    contacts = _contacts_batch(shape, params, mu, cfg.model)
    G = jax.vmap(grasp_matrix)(contacts)  # (B, r, D)
    C, _ = jax.vmap(lambda c: _cone_rows(c, "pyramid", cfg.facets, cfg.normal_rows))(contacts)
    G = jnp.moveaxis(G, 0, -1)  # (r, D, B)
    C = jnp.moveaxis(C, 0, -1)  # (L, D, B)
    r, D = G.shape[:2]
    ni = contacts.normal_index

    # --- supports: inverses of every G_S (basic solutions, F2; also the null basis)
    S = support_indices(D, r)  # (N, r) static
    GS = jnp.transpose(G[:, S], (0, 2, 1, 3))  # (r, r_cols, N, B): GS[i, j, n] = G[i, S[n, j]]
    inv, ok, had = _safe_inverse(GS, norm_axis=0)  # inv (r, r, N, B)
    rank_ok = jnp.any(ok, axis=0)

    # --- robust right-hand sides c_l = max_n h_W(-A_n^T C_l) (F3, F4)
    if math.isinf(cfg.stiffness_ratio):
        CS = C[:, S]  # (L, N, r, B): C[l, S[n, s]]
        # A_n = -scatter_S(inv_n)  =>  -A_n^T C_l = inv_n^T C_l[S_n]
        dirs = _esum("sqnb,lnsb->nlqb", inv, CS)  # (N, L, r, B)
        valid = ok
    else:
        Z = corner_patterns(D)
        sigma = jnp.asarray(np.where(Z.astype(bool), cfg.stiffness_ratio, 1.0), dtype)  # (N, D)
        SGt = sigma[:, :, None, None] * jnp.transpose(G, (1, 0, 2))[None]  # (N, D, r, B)
        Mc = _esum("idb,ndjb->ijnb", G, SGt)  # (r, r, N, B) = G Sigma G^T
        Minv, okc, _ = _safe_inverse(Mc, norm_axis=0)
        A = -_esum("ndrb,rqnb->ndqb", SGt, Minv)  # (N, D, r, B)
        dirs = -_esum("ndqb,ldb->nlqb", A, C)
        valid = okc & rank_ok[None]
        rank_ok = rank_ok & jnp.all(okc, axis=0)
    if wrenches.is_polytope:
        h = jnp.max(_esum("nlqb,jq->nljb", dirs, wrenches.vertices.astype(dtype)), axis=2)
    else:
        lin = _esum("nlqb,q->nlb", dirs, wrenches.center.astype(dtype))
        u = _esum("nlqb,qp->nlpb", dirs, wrenches.shape.astype(dtype))
        sq = jnp.sum(u * u, axis=2)
        pos = sq > 0
        h = lin + jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
    h = jnp.where(valid[:, None], h, -jnp.inf)
    c = jnp.max(h, axis=0)  # (L, B)
    if cfg.include_unloaded:
        c = jnp.maximum(c, 0.0)
    c = jnp.where(jnp.isfinite(c), c, 0.0)  # rank-deficient candidates: masked by rank_ok

    # --- null basis E (D, m, B) off the best-conditioned support: E[S*] = -G_S*^-1 G_N*, E[N*] = I
    comp = np.array([[j for j in range(D) if j not in set(s)] for s in S], np.int32)  # (N, m)
    GN = jnp.transpose(G[:, comp], (0, 2, 1, 3))  # (r, m, N, B)
    X = -_esum("ijnb,jqnb->iqnb", inv, GN)  # (r, m, N, B)
    best = jnp.argmax(jnp.where(ok, had, -1.0), axis=0)  # (B,)
    onehot = (jnp.arange(S.shape[0])[:, None] == best[None]).astype(dtype)  # (N, B)
    Xb = _esum("iqnb,nb->iqb", X, onehot)
    PS = np.eye(D)[S]  # (N, r, D) static scatter of support rows
    PN = np.eye(D)[comp]  # (N, m, D)
    PSb = _esum("nid,nb->idb", jnp.asarray(PS, dtype), onehot)  # (r, D, B)
    PNb = _esum("nqd,nb->qdb", jnp.asarray(PN, dtype), onehot)  # (m, D, B)
    E = _esum("idb,iqb->dqb", PSb, Xb) + jnp.transpose(PNb, (1, 0, 2))  # (D, m, B)

    CE = _esum("ldb,dqb->lqb", C, E)  # (L, m, B)
    Fn = E[ni]  # (k, m, B): normal preloads f_i^n = Fn_i . nu
    Bsz = params.shape[0]
    if cfg.objective == "max":  # rows of _lp_bases: cone rows, then f_b^n - f_a^n (a < b) = 0
        pairs = list(itertools.combinations(range(cfg.k), 2))
        Alp = jnp.concatenate([CE, jnp.stack([Fn[b] - Fn[a] for a, b in pairs])])
        blp = jnp.concatenate([c, jnp.zeros((len(pairs), Bsz), dtype)])
    else:
        Alp, blp = CE, c

    bases = _lp_bases(cfg)
    AB = jnp.transpose(Alp[bases], (1, 2, 0, 3))  # (m, m, NB, B)
    bB = jnp.transpose(blp[bases], (1, 0, 2))  # (m, NB, B)
    x, okb = _safe_solve(AB, bB, norm_axis=1)  # (m, NB, B)
    res = c[:, None] - _esum("lqb,qnb->lnb", CE, x)  # (L, NB, B): only the cone rows constrain
    xnorm = jnp.sqrt(jnp.sum(jax.lax.stop_gradient(x) ** 2, axis=0))  # (NB, B)
    anorm = jnp.sqrt(jnp.sum(jax.lax.stop_gradient(CE) ** 2, axis=1))  # (L, B)
    scale = jnp.abs(c)[:, None] + anorm[:, None] * xnorm[None] + jnp.finfo(dtype).tiny
    tol = singular_tol(dtype)
    feas = okb & jnp.all(res <= tol * scale, axis=0)  # (NB, B)
    fn = _esum("iqb,qnb->inb", Fn, x)  # (k, NB, B)
    obj = jnp.max(fn, axis=0) if cfg.objective == "max" else jnp.sum(fn, axis=0)
    vals = jnp.where(feas, obj, jnp.inf)
    ib = jnp.argmin(vals, axis=0)  # (B,)
    xb = jnp.take_along_axis(x, ib[None, None], axis=1)[:, 0]  # (m, B)
    feasible = jnp.any(feas, axis=0) & rank_ok
    fnb = _esum("iqb,qb->ib", Fn, xb)
    value = jnp.max(fnb, axis=0) if cfg.objective == "max" else jnp.sum(fnb, axis=0)
    f = _esum("dqb,qb->bd", E, xb)  # (B, D)
    status = jnp.where(~rank_ok, PreloadStatus.RANK_DEFICIENT,
                       jnp.where(feasible, PreloadStatus.OPTIMAL, PreloadStatus.INFEASIBLE))
    return (jnp.where(feasible, value, jnp.inf), feasible,
            jnp.where(feasible[:, None], f, jnp.nan), status.astype(jnp.int32))


def _evaluate_ipm(params, shape, mu, wrenches, cfg):
    """Engine fallback for problems with too many LP bases (qpax interior point + polish)."""
    from ._robust import min_preload

    def one(u):
        c = shape.contacts(u, mu, cfg.model)
        res = min_preload(c, wrenches, cfg.stiffness_ratio, cfg.objective, cfg.include_unloaded,
                          "pyramid", cfg.facets, method="ipm")
        return res.value, res.feasible, res.forces, res.status

    return jax.vmap(one)(params)


_CHUNK = 256  # candidates per SoA block: intermediates stay in L2 (measured 3x over 8192)


def _evaluate(params, shape, mu, wrenches, cfg):
    if cfg.method == "ipm":
        return _evaluate_ipm(params, shape, mu, wrenches, cfg)
    B = params.shape[0]
    if B <= _CHUNK:
        return _evaluate_soa(params, shape, mu, wrenches, cfg)
    # blocks of _CHUNK candidates, one after the other (lax.map): every (n_bases, block)
    # intermediate fits in cache, where one (n_bases, B) array per step would stream from memory
    nc = -(-B // _CHUNK)
    pad = nc * _CHUNK - B
    if pad:
        params = jnp.concatenate([params, jnp.broadcast_to(params[-1:], (pad,) + params.shape[1:])])
    blocks = params.reshape((nc, _CHUNK) + params.shape[1:])
    out = jax.lax.map(lambda q: _evaluate_soa(q, shape, mu, wrenches, cfg), blocks)
    return tuple(o.reshape((nc * _CHUNK,) + o.shape[2:])[:B] for o in out)


def _check_params(params, shape, k=None):
    p = jnp.asarray(params, default_float())
    want = p.shape[:1] if shape.param_dim == 1 else p.shape[:1] + (2,)
    if p.ndim < 1 or p.shape != want or p.shape[0] < 1:
        raise ValueError(
            f"params: expected shape (k,) planar or (k, 2) spatial for {type(shape).__name__}, "
            f"got {p.shape} (one grasp; batch with jax.vmap)"
        )
    return p


def grasp_preload(params, shape, wrenches, mu, stiffness_ratio=math.inf, objective="max",
                  model="point", cone="pyramid", facets=8, include_unloaded=True,
                  method="auto") -> PreloadResult:
    """The minimal robust preload of the grasp at contact parameters ``params``, with its status.

    Same LP as :func:`robustgrasp.min_preload` on ``shape.contacts(params, mu, model)`` (F3, F4),
    solved by vertex enumeration with the batch axis last (see the module docstring). Pure,
    jit/vmap/grad-able in ``params`` (and in the shape's leaves and ``mu``).

    Args:
        params: (k,) planar arc-length parameters s in [0, 1), or (k, 2) spatial u.
        shape: a :mod:`robustgrasp.shapes` shape.
        wrenches: the wrench set W [N, N m; torque about the object origin].
        mu: friction coefficient, scalar or (k,).
        stiffness_ratio: kappa (static); math.inf is the paper's bound.
        objective: ``"max"`` (largest normal preload) or ``"sum"`` [N] (static).
        model: ``"point"`` or ``"frictionless"`` (static).
        cone: spatial cones as the inscribed ``facets``-pyramid (``"pyramid"``, an LP).
        include_unloaded: also require the preload alone in the cones.
        method: ``"auto"`` (vertex enumeration up to 4000 bases, else the engine's IPM).

    Returns:
        :class:`robustgrasp.PreloadResult` (``forces`` (D,), ``value``, ``feasible``, ``status``,
        ``violation`` = 0 where feasible, +inf where not).
    """
    p = _check_params(params, shape)
    cfg = _make_config(shape, p.shape[0], model, stiffness_ratio, objective, cone, facets,
                       include_unloaded, mu, method)
    value, feasible, forces, status = _evaluate(p[None], shape, mu, wrenches, cfg)
    return PreloadResult(forces=forces[0], value=value[0], feasible=feasible[0], status=status[0],
                         violation=jnp.where(feasible[0], 0.0, jnp.inf).astype(value.dtype))


def required_preload(params, shape, wrenches, mu, stiffness_ratio=math.inf, objective="max",
                     model="point", cone="pyramid", facets=8, include_unloaded=True,
                     method="auto", infeasible_value=math.inf):
    """The exact minimal robust preload [N] at contact parameters ``params`` (the synthesis
    objective). Pure and jit/vmap/grad-able in ``params``.

    Where the grasp cannot resist W the value is ``infeasible_value`` (default +inf) with a zero
    gradient: an optimiser must start feasible or handle the flag; :func:`grasp_preload` returns
    the feasibility flag and the preload forces too. Pass e.g. ``infeasible_value=1e6`` for a
    finite penalty (still with zero gradient). Arguments as :func:`grasp_preload`.
    """
    res = grasp_preload(params, shape, wrenches, mu, stiffness_ratio, objective, model, cone,
                        facets, include_unloaded, method)
    return jnp.where(res.feasible, res.value, jnp.asarray(infeasible_value, res.value.dtype))


# =============================================================================== constraints
@dataclasses.dataclass(frozen=True)
class Constraints:
    """Constraints on contact placement.

    Attributes:
        min_spacing: minimum distance between any two contacts [m]: along the boundary (arc
            length, the shorter way round) for planar shapes, Euclidean for spatial ones.
        regions: admissible boundary regions for all free contacts: planar, a sequence of
            parameter intervals ``(lo, hi)`` in s (``lo > hi`` wraps through s = 0); spatial, a
            sequence of parameter boxes ``((u1_lo, u1_hi), (u2_lo, u2_hi))``. None: everywhere.
        contact_regions: per-contact regions ``{index: regions}`` (override ``regions``).
        fixed: ``{index: parameter}`` contacts that do not move (s, or (u1, u2)).
    """

    min_spacing: float = 0.0
    regions: Any = None
    contact_regions: Any = None
    fixed: Any = None

    def fixed_dict(self):
        return dict(self.fixed or {})


def _regions_of(cons: Constraints, j):
    cr = dict(cons.contact_regions or {})
    return cr.get(j, cons.regions)


def _planar_region_table(regions):
    """(lo (R,), length (R,)) in s, validated."""
    if regions is None:
        return np.array([0.0]), np.array([1.0])
    iv = np.asarray(regions, np.float64)
    if iv.ndim == 1:
        iv = iv[None]
    if iv.ndim != 2 or iv.shape[1] != 2 or not np.all(np.isfinite(iv)):
        raise ValueError(f"regions: expected planar intervals (lo, hi), got {regions!r}")
    lo = np.mod(iv[:, 0], 1.0)
    length = np.mod(iv[:, 1] - iv[:, 0], 1.0)
    length = np.where((length == 0) & (iv[:, 1] != iv[:, 0]), 1.0, length)
    if np.any(length <= 0):
        raise ValueError(f"regions: empty interval in {regions!r}")
    return lo, length


def _spatial_region_table(regions):
    """(u1_lo, u1_len, u2_lo, u2_hi) each (R,)."""
    if regions is None:
        return None
    bx = np.asarray(regions, np.float64)
    if bx.ndim == 2:
        bx = bx[None]
    if bx.ndim != 3 or bx.shape[1:] != (2, 2) or not np.all(np.isfinite(bx)):
        raise ValueError(
            f"regions: expected spatial boxes ((u1_lo, u1_hi), (u2_lo, u2_hi)), got {regions!r}"
        )
    u1lo = np.mod(bx[:, 0, 0], 1.0)
    u1len = np.where(bx[:, 0, 1] - bx[:, 0, 0] >= 1.0, 1.0, np.mod(bx[:, 0, 1] - bx[:, 0, 0], 1.0))
    u2lo, u2hi = bx[:, 1, 0], bx[:, 1, 1]
    if np.any(u1len <= 0) or np.any(u2hi <= u2lo) or np.any(u2lo < 0) or np.any(u2hi > 1):
        raise ValueError(f"regions: empty or invalid box in {regions!r} (u2 within [0, 1])")
    return u1lo, u1len, u2lo, u2hi


def _pad(tabs, fill):
    R = max(len(t) for t in tabs)
    return np.stack([np.concatenate([t, np.full(R - len(t), fill)]) for t in tabs])


@dataclasses.dataclass(frozen=True)
class _Space:
    """Latent search space: free contacts' latents z in [0, 1)^p (periodic), mapped to params."""

    k: int
    dim: int
    free: tuple  # indices of free contacts
    fixed: tuple  # indices of fixed contacts
    fixed_values: Any  # (n_fixed, p) numpy
    mapped: bool  # regions in use (planar: always through the table; spatial: boxes)
    table: Any  # numpy arrays (per free contact, padded)
    align: bool  # all free contacts share one region: permutation alignment allowed
    min_spacing: float
    perimeter: float


def _build_space(shape, k, cons: Constraints) -> _Space:
    if cons.min_spacing < 0 or not np.isfinite(cons.min_spacing):
        raise ValueError(f"constraints: min_spacing must be finite and >= 0, got "
                         f"{cons.min_spacing}")
    fixed = cons.fixed_dict()
    for i in fixed:
        if not (isinstance(i, (int, np.integer)) and 0 <= i < k):
            raise ValueError(f"constraints: fixed contact index {i!r} not in [0, {k})")
    free = tuple(i for i in range(k) if i not in fixed)
    if not free:
        raise ValueError("constraints: every contact is fixed; nothing to synthesise")
    p = shape.param_dim
    fv = np.array([np.broadcast_to(np.asarray(fixed[i], np.float64), (p,)) for i in
                   sorted(fixed)]).reshape(len(fixed), p)
    for i in (cons.contact_regions or {}):
        if i not in free:
            raise ValueError(f"constraints: contact_regions index {i!r} is not a free contact")
    regs = [_regions_of(cons, j) for j in free]
    align = all(r is regs[0] for r in regs) or all(r is None for r in regs)
    if shape.dim == 2:
        tabs = [_planar_region_table(r) for r in regs]
        lo = _pad([t[0] for t in tabs], 0.0)
        ln = _pad([t[1] for t in tabs], 0.0)
        table = (lo, ln)
        mapped = True
        per = float(shape.perimeter)
    else:
        tabs = [_spatial_region_table(r) for r in regs]
        mapped = any(t is not None for t in tabs)
        whole = (np.array([0.0]), np.array([1.0]), np.array([0.0]), np.array([1.0]))
        tabs = [whole if t is None else t for t in tabs]
        table = tuple(_pad([t[q] for t in tabs], 0.0 if q in (0, 1, 2) else 0.0) for q in range(4))
        per = 0.0
    # nested tuples: the space is a static (hashable) argument of the jitted kernels
    table = tuple(tuple(map(tuple, np.asarray(t, np.float64).tolist())) for t in table)
    fv = tuple(map(tuple, fv.tolist()))
    return _Space(k, shape.dim, free, tuple(sorted(fixed)), fv, mapped, table, align,
                  float(cons.min_spacing), per)


def _latent_to_params(z, space: _Space, shape):
    """z (B, n_free) planar or (B, n_free, 2) spatial -> params (B, k[, 2])."""
    dt = z.dtype
    if space.dim == 2:
        lo, ln = (jnp.asarray(a, dt) for a in space.table)  # (F, R)
        tot = jnp.sum(ln, axis=1)  # (F,)
        cum = jnp.cumsum(ln, axis=1) - ln  # (F, R) start of each interval in latent length
        w = jnp.mod(z, 1.0) * tot[None]  # (B, F)
        inside = (w[..., None] >= cum[None]) & (ln[None] > 0)  # (B, F, R)
        r = jnp.sum(inside, axis=-1) - 1  # last interval whose start <= w
        r = jnp.clip(r, 0, lo.shape[1] - 1)
        def pick(a):
            return jnp.take_along_axis(jnp.broadcast_to(a[None], inside.shape), r[..., None],
                                       -1)[..., 0]

        lo_r, cum_r = pick(lo), pick(cum)
        s = jnp.mod(lo_r + (w - cum_r), 1.0)
        free = s
    else:
        if space.mapped:
            u1lo, u1len, u2lo, u2hi = (jnp.asarray(a, dt) for a in space.table)
            wgt = u1len * (u2hi - u2lo)  # (F, R) weights of the boxes (parameter measure)
            tot = jnp.sum(wgt, axis=1)
            cum = jnp.cumsum(wgt, axis=1) - wgt
            w = jnp.mod(z[..., 0], 1.0) * tot[None]
            inside = (w[..., None] >= cum[None]) & (wgt[None] > 0)
            r = jnp.clip(jnp.sum(inside, axis=-1) - 1, 0, u1lo.shape[1] - 1)

            def pick(a):
                return jnp.take_along_axis(jnp.broadcast_to(a[None], inside.shape), r[..., None],
                                           -1)[..., 0]

            frac = (w - pick(cum)) / jnp.maximum(pick(wgt), 1e-300)
            u1 = pick(u1lo) + frac * pick(u1len)
            tri = 1.0 - jnp.abs(jnp.mod(z[..., 1], 2.0) - 1.0)  # reflect into [0, 1]
            u2 = pick(u2lo) + tri * (pick(u2hi) - pick(u2lo))
            free = jnp.stack([jnp.mod(u1, 1.0), u2], axis=-1)
        else:
            free = shape.wrap(z)
    B = z.shape[0]
    p = 1 if space.dim == 2 else 2
    out = jnp.zeros((B, space.k, p), dt)
    out = out.at[:, np.array(space.free)].set(free.reshape(B, len(space.free), p))
    if space.fixed:
        fv = jnp.asarray(space.fixed_values, dt)
        out = out.at[:, np.array(space.fixed)].set(jnp.broadcast_to(fv[None], (B,) + fv.shape))
    return out[..., 0] if space.dim == 2 else out


def _spacing_ok(params, space: _Space, shape):
    """(B,) True where every pair of contacts is at least min_spacing apart."""
    if space.min_spacing <= 0 or space.k < 2:
        return jnp.ones(params.shape[0], bool)
    iu = np.triu_indices(space.k, 1)
    if space.dim == 2:
        d = jnp.abs(params[:, :, None] - params[:, None, :])
        d = jnp.minimum(d, 1.0 - d) * space.perimeter
    else:
        pts = jax.vmap(jax.vmap(lambda u: shape.boundary(u)[0]))(params)
        diff = pts[:, :, None] - pts[:, None, :]
        d = jnp.sqrt(jnp.sum(diff * diff, axis=-1))
    return jnp.all(d[:, iu[0], iu[1]] >= space.min_spacing * (1 - 1e-9), axis=-1)


def _score(z, shape, mu, W, cfg, space):
    params = _latent_to_params(z, space, shape)
    value, feasible, forces, status = _evaluate(params, shape, mu, W, cfg)
    ok = feasible & _spacing_ok(params, space, shape)
    return jnp.where(ok, value, jnp.inf), ok


# =============================================================================== sampling (CEM)
def _initial_latent(key, n, space: _Space, shape, dtype):
    F = len(space.free)
    if space.dim == 2 or space.mapped:
        p = 1 if space.dim == 2 else 2
        z = jax.random.uniform(key, (n, F, p), dtype)
        return z[..., 0] if space.dim == 2 else z
    u = shape.random_params(key, n * F).astype(dtype)  # area-uniform
    return u.reshape(n, F, 2)


def _periodic_delta(z, anchor, space):
    """z - anchor with periodic latent coordinates unwrapped to (-1/2, 1/2]."""
    d = z - anchor
    if space.dim == 2:
        return d - jnp.round(d)
    return jnp.stack([d[..., 0] - jnp.round(d[..., 0]), d[..., 1]], axis=-1)


def _align(z, anchor, space: _Space, shape):
    """Permute the free contacts of each candidate z (E, F[, 2]) to best match ``anchor``."""
    F = len(space.free)
    if not space.align or F < 2:
        return z
    if space.dim == 2:
        perms = [tuple((np.arange(F) + s) % F) for s in range(F)]
        order = jnp.argsort(jnp.mod(z, 1.0), axis=1)
        zs = jnp.take_along_axis(z, order, axis=1)
        oa = jnp.argsort(jnp.mod(anchor, 1.0))
        inv = jnp.argsort(oa)
        cands = jnp.stack([zs[:, np.array(p)][:, inv] for p in perms], axis=1)  # (E, P, F)
        d = _periodic_delta(cands, anchor[None, None], space)
        cost = jnp.sum(d * d, axis=-1)
    else:
        if F > 5:
            return z
        perms = list(itertools.permutations(range(F)))
        cands = jnp.stack([z[:, np.array(p)] for p in perms], axis=1)  # (E, P, F, 2)
        d = _periodic_delta(cands, anchor[None, None], space)
        cost = jnp.sum(d * d, axis=(-1, -2))
    best = jnp.argmin(cost, axis=1)
    return jnp.take_along_axis(cands, best.reshape((-1, 1) + (1,) * (cands.ndim - 2)),
                               axis=1)[:, 0]


@soa_jit(static_argnames=("cfg", "space", "n", "n_elite", "first"))
def _cem_step(key, mean, std, shape, mu, W, cfg, space, n, n_elite, first):
    """One CEM iteration: sample n latents, score them exactly, refit to the n_elite best."""
    k1, _ = jax.random.split(key)
    dt = mean.dtype
    if first:
        z = _initial_latent(k1, n, space, shape, dt)
    else:
        eps = jax.random.normal(k1, (n,) + mean.shape, dt)
        z = mean[None] + std[None] * eps
    vals, ok = _score(z, shape, mu, W, cfg, space)
    order = jnp.argsort(vals)
    elite = z[order[:n_elite]]
    ev = vals[order[:n_elite]]
    anchor = elite[0]
    elite = _align(elite, anchor, space, shape)
    fin = jnp.isfinite(ev)
    wts = fin.astype(dt) / jnp.maximum(jnp.sum(fin), 1)
    wb = wts.reshape((-1,) + (1,) * (elite.ndim - 1))
    delta = _periodic_delta(elite, anchor[None], space)
    mu_d = jnp.sum(wb * delta, axis=0)
    var = jnp.sum(wb * (delta - mu_d[None]) ** 2, axis=0)
    new_mean = anchor + mu_d
    new_std = jnp.sqrt(var)
    return new_mean, new_std, elite, ev, jnp.sum(ok)


# =============================================================================== gradient (Adam)
def _obj_batch(z, shape, mu, W, cfg, space):
    vals, ok = _score(z, shape, mu, W, cfg, space)
    return jnp.sum(jnp.where(ok, vals, 0.0)), (vals, ok)


def _adam():
    # eps well below the gradients' scale: preload gradients are O(1-100) N per unit of s
    return optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-12)


@soa_jit(static_argnames=("cfg", "space", "n_steps"))
def _adam_chunk(z, best_z, best_v, opt_state, lrs, offset, lr0, lr1, total, shape, mu, W, cfg,
                space, n_steps):
    """n_steps safeguarded Adam steps (optax) for every start (batch B) at once.

    A step is kept only if the new point is feasible and meets the constraints; otherwise the
    start returns to its best point, its Adam moments are cleared and its step size halved (the
    LP value is +inf with zero gradient outside the feasible set, so plain Adam would wander
    there). The step size follows a cosine from lr0 to lr1 over ``total`` steps, times the
    start's own factor ``lrs``.
    """
    grad_fn = jax.value_and_grad(_obj_batch, has_aux=True)
    adam = _adam()
    bshape = (-1,) + (1,) * (z.ndim - 1)

    def step(carry, i):
        z, best_z, best_v, opt_state, lrs = carry
        (_, (vals, ok)), g = grad_fn(z, shape, mu, W, cfg, space)
        improved = ok & (vals < best_v)
        best_z = jnp.where(improved.reshape(bshape), z, best_z)
        best_v = jnp.where(improved, vals, best_v)
        # rejected: back to the best point, moments cleared, step halved
        rej = ~ok
        z = jnp.where(rej.reshape(bshape), best_z, z)
        opt_state = opt_state._replace(
            mu=jax.tree.map(lambda x: jnp.where(rej.reshape(bshape), 0.0, x), opt_state.mu),
            nu=jax.tree.map(lambda x: jnp.where(rej.reshape(bshape), 0.0, x), opt_state.nu))
        lrs = jnp.where(rej, lrs * 0.5, lrs)
        g = jnp.where(rej.reshape(bshape), 0.0, g)
        direction, opt_state = adam.update(g, opt_state)
        frac = (offset + i) / jnp.maximum(total - 1, 1)
        lr = lr1 + 0.5 * (lr0 - lr1) * (1 + jnp.cos(jnp.pi * frac))
        z = z - (lr * lrs).reshape(bshape) * direction
        return (z, best_z, best_v, opt_state, lrs), (jnp.min(best_v), jnp.mean(ok))

    (z, best_z, best_v, opt_state, lrs), (hist_best, hist_ok) = jax.lax.scan(
        step, (z, best_z, best_v, opt_state, lrs), jnp.arange(n_steps))
    return z, best_z, best_v, opt_state, lrs, hist_best, hist_ok


def _finish_scores(z, shape, mu, W, cfg, space):
    return _score(z, shape, mu, W, cfg, space)


_score_jit = soa_jit(_finish_scores, static_argnames=("cfg", "space"))


# =============================================================================== the design
@dataclasses.dataclass(frozen=True)
class GraspDesign:
    """A synthesised grasp (a pytree: arrays are leaves; status, certificate, method static).

    Attributes:
        params: (k,) planar or (k, 2) spatial contact parameters (NaN when infeasible).
        contacts: the :class:`robustgrasp.Contacts` at ``params`` (None when infeasible).
        preload: (D,) the minimal robust preload f0 [N], float64 (HiGHS re-solve).
        value: () the required preload: max (or sum) of normal preloads [N]; inf if infeasible.
        margin: () :func:`robustgrasp.robust_margin` of ``preload`` (>= 0: robust).
        history: dict of numpy arrays: ``best`` (best value after each iteration), ``phase``
            (0 sampling, 1 gradient), ``feasible_fraction``, ``evaluations`` (cumulative).
        shape, wrenches: the problem.
        mu: (k,) friction coefficients.
        status: ``"certified"``, ``"uncertified"`` (a design whose float64 check failed; should
            not happen) or ``"infeasible"`` (no feasible placement was found).
        certificate: the float64 :class:`robustgrasp.Certificate` (None when infeasible).
        message: readable summary. method, objective, stiffness_ratio, model: the options.
        time: wall time [s]; evaluations: LP evaluations spent.
    """

    params: Any
    contacts: Any
    preload: Any
    value: Any
    margin: Any
    history: Any
    shape: Any
    wrenches: Any
    mu: Any
    status: str = dataclasses.field(default="infeasible", metadata=dict(static=True))
    certificate: Any = dataclasses.field(default=None, metadata=dict(static=True))
    message: str = dataclasses.field(default="", metadata=dict(static=True))
    method: str = dataclasses.field(default="hybrid", metadata=dict(static=True))
    objective: str = dataclasses.field(default="max", metadata=dict(static=True))
    stiffness_ratio: float = dataclasses.field(default=math.inf, metadata=dict(static=True))
    model: str = dataclasses.field(default="point", metadata=dict(static=True))
    time: float = dataclasses.field(default=0.0, metadata=dict(static=True))
    evaluations: int = dataclasses.field(default=0, metadata=dict(static=True))

    @property
    def feasible(self) -> bool:
        return self.status != "infeasible"

    @property
    def certified(self) -> bool:
        return self.status == "certified"

    def to_dict(self) -> dict:
        """JSON-ready summary (numbers as lists)."""
        def tolist(x):
            return None if x is None else np.asarray(x, np.float64).tolist()

        d = dict(
            status=self.status, message=self.message, method=self.method,
            objective=self.objective, model=self.model,
            stiffness_ratio=None if math.isinf(self.stiffness_ratio) else self.stiffness_ratio,
            params=tolist(self.params), value=float(self.value), margin=float(self.margin),
            mu=tolist(self.mu), time=self.time, evaluations=self.evaluations,
        )
        if self.contacts is not None:
            d["points"] = tolist(self.contacts.points)
            d["normals"] = tolist(self.contacts.normals)
            d["preload"] = tolist(self.preload)
        d["certificate"] = None if self.certificate is None else self.certificate.to_dict()
        d["history"] = {key: tolist(v) for key, v in (self.history or {}).items()}
        return d

    def __repr__(self):
        return f"GraspDesign(status={self.status!r}, value={float(self.value):.6g}, " \
               f"method={self.method!r})"


jax.tree_util.register_dataclass(
    GraspDesign,
    data_fields=["params", "contacts", "preload", "value", "margin", "history", "shape",
                 "wrenches", "mu"],
    meta_fields=["status", "certificate", "message", "method", "objective", "stiffness_ratio",
                 "model", "time", "evaluations"],
)


def _highs_preload(contacts: Contacts, W: WrenchSet, cfg: _Config):
    """Float64 re-solve of the preload LP with scipy HiGHS (independent of the JAX engine).

    Rows: the planar cones / the spatial inscribed ``facets``-pyramid, offsets from the numpy
    float64 bound maps of :mod:`robustgrasp._certify`. Returns (f0 (D,), value) or (None, inf).
    """
    from scipy.optimize import linprog

    from ._certify import numpy_bound_maps, numpy_grasp_matrix

    G = numpy_grasp_matrix(contacts)
    r, D = G.shape
    A, _, _ = numpy_bound_maps(G, cfg.stiffness_ratio)
    if A.shape[0] == 0:
        return None, math.inf
    C, _ = _cone_rows(contacts, "pyramid", cfg.facets, cfg.normal_rows)
    C = np.asarray(C, np.float64)
    if W.is_polytope:
        V = np.asarray(W.vertices, np.float64)
        pts = np.einsum("ndr,jr->njd", A, V).reshape(-1, D)
        c = np.max(-(pts @ C.T), axis=0)
    else:
        dirs = -np.einsum("ndr,ld->nlr", A, C)
        cen, Lm = np.asarray(W.center, np.float64), np.asarray(W.shape, np.float64)
        h = dirs @ cen + np.linalg.norm(dirs @ Lm, axis=-1)
        c = np.max(h, axis=0)
    if cfg.include_unloaded:
        c = np.maximum(c, 0.0)
    ni = contacts.normal_index
    k = contacts.k
    # variables (f (D), t); min t (max) or sum f^n; s.t. C f >= c, G f = 0, f^n <= t
    if cfg.objective == "max":
        obj = np.zeros(D + 1)
        obj[D] = 1.0
        A_ub = np.zeros((C.shape[0] + k, D + 1))
        A_ub[: C.shape[0], :D] = -C
        A_ub[C.shape[0] + np.arange(k), ni] = 1.0
        A_ub[C.shape[0]:, D] = -1.0
        b_ub = np.concatenate([-c, np.zeros(k)])
        A_eq = np.concatenate([G, np.zeros((r, 1))], axis=1)
    else:
        obj = np.zeros(D)
        obj[ni] = 1.0
        A_ub, b_ub, A_eq = -C, -c, G
    res = linprog(obj, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(r),
                  bounds=[(None, None)] * len(obj), method="highs",
                  options=dict(primal_feasibility_tolerance=1e-10,
                               dual_feasibility_tolerance=1e-10))
    if res.status != 0:
        return None, math.inf
    f = res.x[:D]
    return f, float(res.fun)


def _check_problem(shape, n_contacts, wrenches, mu, model):
    if not hasattr(shape, "boundary") or not hasattr(shape, "param_dim"):
        raise ValueError(f"shape: expected a robustgrasp.shapes shape, got {type(shape).__name__}")
    if not isinstance(n_contacts, (int, np.integer)) or n_contacts < 1:
        raise ValueError(f"n_contacts: expected a positive int, got {n_contacts!r}")
    if not isinstance(wrenches, WrenchSet):
        raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got "
                         f"{type(wrenches).__name__}")
    r = 3 if shape.dim == 2 else 6
    if wrenches.dim != r:
        raise ValueError(f"wrenches: dimension {wrenches.dim}, but a "
                         f"{'planar' if r == 3 else 'spatial'} shape needs {r}")
    mu_arr = np.broadcast_to(np.asarray(mu, np.float64), (n_contacts,)).copy()
    if not np.all(np.isfinite(mu_arr)) or np.any(mu_arr < 0):
        raise ValueError(f"mu: friction coefficients must be finite and >= 0, got {mu}")
    per = 1 if model == "frictionless" else (2 if shape.dim == 2 else 3)
    return mu_arr, per * n_contacts - r


def synthesize(
    shape,
    n_contacts: int,
    wrenches: WrenchSet,
    mu=0.5,
    stiffness_ratio=math.inf,
    method: str = "hybrid",
    objective: str = "max",
    model: str = "point",
    n_starts: int | None = None,
    seed: int = 0,
    constraints: Constraints | None = None,
    n_samples: int = 1024,
    n_iters: int = 10,
    elite_fraction: float = 0.03,
    steps: int = 150,
    lr: float = 0.003,
    include_unloaded: bool = True,
    facets: int = 8,
    cone: str = "pyramid",
    progress: bool = False,
) -> GraspDesign:
    """Choose k contact placements and their preloads to resist all of W with the least preload.

    Args:
        shape: a :mod:`robustgrasp.shapes` shape (planar or spatial).
        n_contacts: k.
        wrenches: the wrench set W [N, N m; torques about the object origin].
        mu: friction coefficient, scalar or (k,).
        stiffness_ratio: kappa (math.inf: arbitrary stiffnesses, the paper's bound).
        method: ``"hybrid"`` (CEM then Adam refinement), ``"sampling"`` (CEM) or ``"gradient"``
            (Adam from ``n_starts`` feasible starts).
        objective: ``"max"`` (largest normal preload, default) or ``"sum"`` [N].
        model: contact model, ``"point"`` or ``"frictionless"``.
        n_starts: gradient starts (gradient, default 64: the objective is non-convex, a start
            finds its local optimum) / refined elites (hybrid, default 16).
        seed: PRNG seed (results are deterministic for a seed).
        constraints: a :class:`Constraints` (spacing, regions, fixed contacts).
        n_samples, n_iters, elite_fraction: CEM batch size, iterations and elite fraction.
        steps, lr: Adam steps and initial step size (in parameter units; cosine-decayed 100x).
        include_unloaded, facets, cone: as :func:`required_preload`.
        progress: show a tqdm progress bar.

    Returns:
        A :class:`GraspDesign`. Its ``status`` is ``"certified"`` when the float64 certificate
        holds, ``"infeasible"`` when no sampled or refined placement could resist W.
    """
    t0 = time.perf_counter()
    if method not in ("hybrid", "sampling", "gradient"):
        raise ValueError(f"method: expected 'hybrid', 'sampling' or 'gradient', got {method!r}")
    mu_arr, m_null = _check_problem(shape, n_contacts, wrenches, mu, model)
    cons = constraints if constraints is not None else Constraints()
    if not isinstance(cons, Constraints):
        raise ValueError(f"constraints: expected a robustgrasp.Constraints, got "
                         f"{type(cons).__name__}")
    if n_starts is None:
        n_starts = 64 if method == "gradient" else 16
    for name, val in (("n_starts", n_starts), ("n_samples", n_samples), ("n_iters", n_iters),
                      ("steps", steps)):
        if not isinstance(val, (int, np.integer)) or val < (0 if name == "steps" else 1):
            raise ValueError(f"{name}: expected a positive int, got {val!r}")
    dtype = default_float()
    mu_j = jnp.asarray(mu_arr, dtype)
    space = _build_space(shape, n_contacts, cons)
    hist_best, hist_phase, hist_ok, hist_evals = [], [], [], []
    evals = 0

    def infeasible(msg):
        k = n_contacts
        nanp = np.full((k,) if shape.dim == 2 else (k, 2), np.nan)
        return GraspDesign(
            params=nanp, contacts=None, preload=None, value=np.inf, margin=-np.inf,
            history=dict(best=np.array(hist_best), phase=np.array(hist_phase),
                         feasible_fraction=np.array(hist_ok), evaluations=np.array(hist_evals)),
            shape=shape, wrenches=wrenches, mu=mu_arr, status="infeasible", certificate=None,
            message=msg, method=method, objective=objective,
            stiffness_ratio=float(stiffness_ratio), model=model,
            time=time.perf_counter() - t0, evaluations=evals)

    if m_null <= 0:
        return infeasible(
            f"infeasible: {n_contacts} {model!r} contacts give no internal preload (the grasp "
            f"matrix has a trivial null space); no placement can resist a nonzero wrench set")
    cfg = _make_config(shape, n_contacts, model, stiffness_ratio, objective, cone, facets,
                       include_unloaded, mu_arr)
    key = jax.random.PRNGKey(seed)
    pbar = None
    if progress:
        from tqdm.auto import tqdm

        total = (n_iters if method != "gradient" else 1) + (steps if method != "sampling" else 0)
        pbar = tqdm(total=total, desc=f"synthesize ({method})", leave=False)

    # ---------------- sampling (also the feasible-start screen of the gradient method)
    cem_iters = n_iters if method in ("hybrid", "sampling") else 1
    n_first = n_samples if method != "gradient" else max(n_samples, 32 * n_starts)
    n_elite = max(2, int(round(elite_fraction * n_samples)), n_starts if method == "gradient"
                  else 2)
    n_elite = min(n_elite, n_first)
    F = len(space.free)
    lat_shape = (F,) if shape.dim == 2 else (F, 2)
    mean = jnp.zeros(lat_shape, dtype)
    std = jnp.ones(lat_shape, dtype)
    best_z, best_v = None, np.inf
    for it in range(cem_iters):
        key, sub = jax.random.split(key)
        first = it == 0
        n = n_first if first else n_samples
        mean, std, el, ev, n_ok = _cem_step(sub, mean, std, shape, mu_j, wrenches, cfg,
                                            space, n, n_elite, first)
        evals += n
        # a floor keeps the search from collapsing onto one point before the refinement
        std = jnp.maximum(std, 1e-4)
        bv = float(ev[0])
        if bv < best_v:
            best_v, best_z = bv, el[0]
        hist_best.append(best_v)
        hist_phase.append(0)
        hist_ok.append(float(n_ok) / n)
        hist_evals.append(evals)
        if pbar is not None:
            pbar.update(1)
            pbar.set_postfix(best=f"{best_v:.4g}")
        if first and not np.isfinite(bv):
            break
    if best_z is None or not np.isfinite(best_v):
        if pbar is not None:
            pbar.close()
        return infeasible(
            f"infeasible: none of {evals} sampled placements of {n_contacts} contacts resists W "
            f"(mu = {mu_arr.tolist()}, kappa = {stiffness_ratio}); the wrench set likely needs "
            "more contacts or more friction")

    # ---------------- gradient refinement
    if method in ("gradient", "hybrid") and steps > 0:
        if method == "gradient":
            z0 = el[:n_starts]
            v0 = ev[:n_starts]
        else:
            # the best elites, each a start (distinct up to the CEM spread)
            ns = min(n_starts, el.shape[0])
            z0, v0 = el[:ns], ev[:ns]
        fin = jnp.isfinite(v0)
        z0 = jnp.where(fin.reshape((-1,) + (1,) * (z0.ndim - 1)), z0, z0[0][None])
        v0 = jnp.where(fin, v0, v0[0])
        z, bz, bv_arr = z0, z0, v0
        opt_state = _adam().init(z0)
        lrs = jnp.ones(z0.shape[0], dtype)
        chunk = 25
        done = 0
        while done < steps:
            n_st = min(chunk, steps - done)
            z, bz, bv_arr, opt_state, lrs, hb, hok = _adam_chunk(
                z, bz, bv_arr, opt_state, lrs, jnp.asarray(done), jnp.asarray(lr, dtype),
                jnp.asarray(lr / 100, dtype), jnp.asarray(steps), shape, mu_j, wrenches, cfg,
                space, n_st)
            done += n_st
            evals += n_st * z0.shape[0]
            hb = np.asarray(hb)
            hist_best.extend(np.minimum(hb, best_v).tolist())
            hist_phase.extend([1] * n_st)
            hist_ok.extend(np.asarray(hok).tolist())
            hist_evals.extend((evals - n_st * z0.shape[0] + z0.shape[0] * (1 + np.arange(n_st)))
                              .tolist())
            if pbar is not None:
                pbar.update(n_st)
                pbar.set_postfix(best=f"{min(float(np.min(hb)), best_v):.4g}")
        # re-score the final and best points (the last Adam step is not yet scored)
        zz = jnp.concatenate([bz, z])
        vv, _ = _score_jit(zz, shape, mu_j, wrenches, cfg, space)
        evals += zz.shape[0]
        i = int(jnp.argmin(vv))
        if float(vv[i]) < best_v:
            best_v, best_z = float(vv[i]), zz[i]
    if pbar is not None:
        pbar.close()

    # ---------------- exact float64 preload and certificate
    params = _latent_to_params(best_z[None], space, shape)[0]
    params = np.asarray(params, np.float64)
    contacts = shape.contacts(jnp.asarray(params, dtype), jnp.asarray(mu_arr, dtype), model)
    f0, value = _highs_preload(contacts, wrenches, cfg)
    if f0 is None:
        return infeasible(
            "infeasible: the float64 re-solve (HiGHS) found no robust preload at the best "
            f"placement (JAX value {best_v:.6g}); the optimum is numerically degenerate")
    from ._certify import certify
    from ._robust import robust_margin

    cert = certify(contacts, f0, wrenches, stiffness_ratio=stiffness_ratio,
                   include_unloaded=include_unloaded)
    if not cert.robust:
        # HiGHS stops within its feasibility tolerance (1e-10 absolute); the JAX optimum is the
        # exact vertex A_B^-1 b_B. Keep whichever preload the float64 check accepts.
        res = grasp_preload(jnp.asarray(params, dtype), shape, wrenches, jnp.asarray(mu_arr, dtype),
                            stiffness_ratio, objective, model, cone, facets, include_unloaded)
        if bool(res.feasible):
            f1 = np.asarray(res.forces, np.float64)
            cert1 = certify(contacts, f1, wrenches, stiffness_ratio=stiffness_ratio,
                            include_unloaded=include_unloaded)
            if cert1.robust:
                f0, cert = f1, cert1
                ni = contacts.normal_index
                value = float(np.max(f1[ni]) if objective == "max" else np.sum(f1[ni]))
    margin = float(robust_margin(contacts, jnp.asarray(f0, dtype), wrenches, stiffness_ratio,
                                 include_unloaded, "exact", facets))
    cond = bool(getattr(cert, "conditional", False))
    status = "certified" if cert.robust else "uncertified"
    msg = (f"{status}: required preload {value:.6g} N ({objective} of normal preloads) with "
           f"{n_contacts} contacts; float64 margin {cert.margin:.3g}"
           + (" (conditional on exactly singular supports)" if cond else ""))
    return GraspDesign(
        params=params, contacts=contacts, preload=f0, value=np.float64(value),
        margin=np.float64(margin),
        history=dict(best=np.array(hist_best), phase=np.array(hist_phase),
                     feasible_fraction=np.array(hist_ok), evaluations=np.array(hist_evals)),
        shape=shape, wrenches=wrenches, mu=mu_arr, status=status, certificate=cert, message=msg,
        method=method, objective=objective, stiffness_ratio=float(stiffness_ratio), model=model,
        time=time.perf_counter() - t0, evaluations=evals)


def _cache_size() -> dict:
    """Compiled-executable counts of the jitted search kernels (tests: no retracing)."""
    return {"cem": _cem_step._cache_size(), "adam": _adam_chunk._cache_size(),
            "score": _score_jit._cache_size()}
