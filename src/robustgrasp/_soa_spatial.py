"""Exact minimal robust preloads of many spatial grasps at once, batch axis last.

The problem (Lemma 5.1 made exact, for B grasps at once): point contacts with friction in 3-D
(coordinates (t1, t2, n) per contact), a convex wrench set W (box, vertex polytope or ellipsoid),
stiffness ratio kappa = inf (the paper's bound) or finite, objective the sum or the max of the
normal preloads:

    min objective(f0)  s.t.  G-bar f0 = 0,  f0 + b in FC  for every bound point b of every w in W.

* **Bound maps.** Every bound point is linear in w, b = A_n w (kappa = inf: the basic solution
  -G_S^{-1} w placed on a support S of 6 coordinates, over all C(D, 6) supports; finite kappa: the
  corner stiffness solution -Sigma G^T (G Sigma G^T)^{-1} w over all 2^D - 1 corners of the
  stiffness box {1, kappa}^D, the all-kappa corner being the all-one corner rescaled). For a cone
  row C_l f >= 0 of contact i the robust constraint is C_l f0 >= c_l with
  c_l = max_n h_W(-A_n^T C_l^T) (exact: the bound is linear in w and W is convex), and only contact
  i's rows of A_n enter: -A_n^T C_l^T = sum over contact i's coordinates d of C_l[d] P_n[d], where
  P_n[d] is row d of G_S^{-1} placed on S (kappa = inf) or sigma_d (G Sigma G^T)^{-1} g_d (corner).
* **Support functions** h_W in closed form: box c.d + sum_q r_q |d_q|; ellipsoid c.d + ||L^T d||;
  polytope max_j v_j.d.
* **Cones.** ``cone="pyramid"``: the inscribed p-facet pyramid, facet j with outward normal at
  phi_j = 2 pi j / p in the (t1, t2) plane: cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi/p) f_n
  (an LP; conservative). ``cone="exact"``: Coulomb cones ||f_t|| <= mu f_n by cutting planes from
  the circumscribed 16-facet pyramid, 3 cuts per violated contact and round, the dual simplex
  warm-started from the previous round's basis, an exact check over every bound point (screened,
  kappa = inf) and a feasible inner point (1 + t) f0 with a proven relative gap t (see
  :func:`_solve_block_exact`). At kappa = inf the rounds run as a work queue
  (:func:`_solve_pool_exact`): slots that take the next grasp when theirs stops.
* **LP.** f0 = E nu over ker G-bar (m = D - 6 coordinates, E from Gauss-Jordan elimination with
  complete pivoting), solved by :func:`robustgrasp._soa_lp.solve_lp_soa` (dual simplex + exact
  vertex polish + certificates).

Everything runs in blocks of ``block`` grasps (``lax.map``) with every array batch-last, compiled
with :func:`robustgrasp._numerics.soa_jit`. Per-entry quantities are Python lists of
(maps, grasps) arrays, never slices of stacked (n, n, ...) arrays: XLA:CPU fuses the former into
tight loops and ran the latter 30-40x slower (benchmarks/README.md).

* kappa = inf maps without inverses: row d of G_S^{-1} is c_T / (c_T . g_d), T = S - {d}, with
  c_T the cofactor vector of five columns (all 5 x 5 minors of G-bar by the Laplace recursion).
* finite kappa: G Sigma G^T from rank-one sums split into inner (vectorised) and outer (scanned)
  corner bits; an unrolled LDL^T per corner. Gradients: each offset c_l = max over corners is
  differentiated at its arg-max corner only (envelope theorem, a ``jax.custom_jvp``: the JVP
  rule's scan records the arg-max, one 6 x 6 solve per row re-reads it; a plain evaluation scans
  for the maxima only), so the reverse pass stores nothing per corner. Accuracy degrades like
  kappa cond(G)^2 eps (the Gram matrix); kappa = 1e6 still matches HiGHS to 1e-6 in the tests.

Measured (benchmarks/bench_spatial.py, float64, shared 2-core machine): box k = 4, 8-facet pyramid,
box W: 2.8e3 grasps/s at kappa = inf and ~4-5e2 at kappa = 10 (33x and 24x today's path); sphere
k = 3: 2.1e4 and 5.4e3 (before the forward-only corner scan, which scored 1024 box k = 4
candidates at kappa = 10 2.8x faster in the same run: benchmarks/README.md). Exact cones k = 4
(machine heavily shared, load 11-15): 34 grasps/s at kappa = inf (43x today's path in the same
run), 15 at kappa = 10 (6x); since then kappa = inf runs as a work queue, 564 grasps/s against
181 for the lockstep blocks in the same run (load ~2); both below the 1e3 target
(benchmarks/README.md gives the ceiling: latency of the rounds, and every corner per round at
finite kappa).

Entry points: :func:`spatial_preload_batch` (B grasps, leading axis) and, for a block already
batch-last, ``_solve_block`` / ``_solve_block_exact`` (P (k, 3, B), F (k, 3, 3, B), mu (k, B));
``_solve_pool_exact`` for nb such blocks (P (nb, k, 3, B), ...).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import is_traced, singular_tol, soa_jit, stiffness_data
from ._soa_lp import INFEASIBLE, NOT_CONVERGED, OPTIMAL, _solve_lp, solve_lp_soa  # noqa: F401
from ._wrenches import WrenchSet, box_of

__all__ = ["SpatialPreload", "spatial_preload_batch", "spatial_row_offsets"]

RANK_DEFICIENT = 3


@dataclasses.dataclass(frozen=True)
class SpatialPreload:
    """Result of :func:`spatial_preload_batch` (leading batch axis B).

    Attributes:
        value: (B,) objective at the preload [N]; +inf where infeasible, NaN where not converged.
        feasible: (B,) bool, a certified optimum was found.
        forces: (B, D) the preload f0 in contact coordinates (t1, t2, n per contact) [N]; NaN
            unless ``feasible``.
        status: (B,) int32, values of :class:`robustgrasp.PreloadStatus` (0 optimal, 1
            infeasible, 2 not converged, 3 rank deficient).
        violation: (B,) exact cones: worst violation of the exact cones by f0 + b over the
            bound points at the last LP's f0 (before the (1 + gap) scaling that makes the
            returned forces feasible), divided by the load scale (max_l |c_l| of the pyramid
            offsets, at least tiny; +inf where the last LP had no optimum); pyramid cones: the
            LP's scaled primal residual.
        rounds: (B,) cutting-plane rounds (0 for pyramids).
        gap: (B,) exact cones: a bound t on the relative optimality gap, value <= (1 + t) x the
            exact minimum (the returned forces are feasible for the exact cones; the last LP's
            value, a lower bound, is value / (1 + t)); pyramids: 0. NaN unless ``feasible``.
    """

    value: jax.Array
    feasible: jax.Array
    forces: jax.Array
    status: jax.Array
    violation: jax.Array
    rounds: jax.Array
    gap: jax.Array = None


jax.tree_util.register_dataclass(
    SpatialPreload,
    data_fields=["value", "feasible", "forces", "status", "violation", "rounds", "gap"],
    meta_fields=[])


# =============================================================================== configuration
@dataclasses.dataclass(frozen=True)
class _Cfg:
    """The kernel's options: a pytree whose one leaf is ``kappa``, every other field static.

    A finite stiffness ratio is data (a scalar of the working dtype, traced under jit: one
    compilation for every finite kappa); only whether it is finite (``finite``) is static, with
    the block sizes that depend on it. ``kappa`` is a placeholder 1 where ``finite`` is False.
    """

    k: int
    kappa: Any  # () array of the working dtype: kappa where finite, 1 (unused) where not
    finite: bool
    objective: str
    cone: str
    facets: int
    include_unloaded: bool
    normal_rows: bool
    wkind: str  # "box", "ellipsoid", "polytope"
    block: int
    chunk: int  # supports per scan step (kappa = inf) / inner corners 2^chunk (finite)
    cut_tol: float
    max_rounds: int
    cuts: int = 3  # exact cones: cuts per violated contact per round
    sub_cuts: bool = True  # kappa = inf: cut offsets over the screened maps only


jax.tree_util.register_dataclass(
    _Cfg, data_fields=["kappa"],
    meta_fields=[f.name for f in dataclasses.fields(_Cfg) if f.name != "kappa"])


# =============================================================================== geometry
def _grasp_matrix_soa(P, F):
    """G-bar (6, D, B) from points P (k, 3, B) and frames F (k, 3, 3, B) (columns t1, t2, n)."""
    k = P.shape[0]
    cols = []
    for i in range(k):
        p = P[i]
        for c in range(3):
            d = F[i, :, c]
            tau = jnp.stack([p[1] * d[2] - p[2] * d[1], p[2] * d[0] - p[0] * d[2],
                             p[0] * d[1] - p[1] * d[0]])
            cols.append(jnp.concatenate([d, tau]))
    return jnp.stack(cols, axis=1)


def _null_basis_soa(G):
    """E (D, m, B) with G E = 0 and E = [free coordinates = I] (Gauss-Jordan, complete pivoting).

    The r pivots are chosen one at a time as the largest remaining entry; the free coordinates
    (those never pivoted) parametrise ker G exactly: f_pivot = -X f_free.
    """
    r, D, Bsz = G.shape
    m = D - r
    dtype = G.dtype
    M = G
    used_row = jnp.zeros((r, Bsz), bool)
    used_col = jnp.zeros((D, Bsz), bool)
    piv_col_of_row = jnp.zeros((r, Bsz), jnp.int32)
    for _ in range(r):
        a = jnp.abs(jax.lax.stop_gradient(M))
        a = jnp.where(used_row[:, None] | used_col[None], -1.0, a)
        flat = a.reshape(r * D, Bsz)
        idx = jnp.argmax(flat, axis=0)
        pr, pc = idx // D, idx % D
        ohr = (jnp.arange(r)[:, None] == pr[None]).astype(dtype)  # (r, B)
        ohc = (jnp.arange(D)[:, None] == pc[None]).astype(dtype)  # (D, B)
        prow = jnp.sum(M * ohr[:, None], axis=0)  # (D, B)
        pval = jnp.sum(prow * ohc, axis=0)
        pval = jnp.where(pval == 0, 1.0, pval)
        prow = prow / pval[None]
        colv = jnp.sum(M * ohc[None], axis=1)  # (r, B) column pc of M
        M = M - colv[:, None] * prow[None]
        M = jnp.where(ohr[:, None] > 0, prow[None], M)
        used_row = used_row | (ohr > 0)
        used_col = used_col | (ohc > 0)
        piv_col_of_row = jnp.where(ohr > 0, pc[None].astype(jnp.int32), piv_col_of_row)
    free = ~used_col  # (D, B), m of them
    rank = jnp.cumsum(free.astype(jnp.int32), axis=0) - 1  # position among free columns
    Q = (free[:, None] & (rank[:, None] == jnp.arange(m)[None, :, None])).astype(dtype)  # (D, m, B)
    # E[d, j] = Q[d, j] for free d; for pivot column pc_i of row i: -sum_f M[i, f] Q[f, j]
    X = jnp.sum(M[:, :, None] * Q[None], axis=1)  # (r, m, B): M restricted to free columns
    ohp = (jnp.arange(D)[None, :, None] == piv_col_of_row[:, None]).astype(dtype)  # (r, D, B)
    E = Q - jnp.sum(ohp[:, :, None] * X[:, None], axis=0)
    return E


# =============================================================================== cone rows
def _pyramid_coeffs(cfg, mu, inscribed=True):
    """Static (owner, a1, a2) and traced an (L, B): row l reads a1 f_t1 + a2 f_t2 + an f_n >= ..

    ``inscribed``: the facets touch the cone along its edges (mu cos(pi/p), conservative);
    otherwise they are tangent planes of the cone (mu: the circumscribed pyramid, a relaxation).
    """
    p = cfg.facets
    cp = math.cos(math.pi / p) if inscribed else 1.0
    owner, a1, a2, an = [], [], [], []
    for i in range(cfg.k):
        for j in range(p):
            phi = 2 * math.pi * j / p
            owner.append(i)
            a1.append(-math.cos(phi))
            a2.append(-math.sin(phi))
            an.append(mu[i] * cp)
        if cfg.normal_rows:
            owner.append(i)
            a1.append(0.0)
            a2.append(0.0)
            an.append(jnp.ones_like(mu[i]))
    return np.array(owner), np.array(a1), np.array(a2), jnp.stack(an)


# =============================================================================== small algebra
def _ldl_solve(Ml, R):
    """Solve M X = R for SPD M, unrolled LDL^T without square roots, on lists of arrays.

    Args:
        Ml: n x n nested list of broadcast-compatible arrays (symmetric; only i >= j read).
        R: n x q nested list of right-hand-side arrays.

    Returns:
        (X n x q nested list, det, clamped): a pivot below eps^2 |M_jj| is clamped (finite values,
        no NaN) and reported; such an M is singular for every tolerance used here.
    """
    n = len(Ml)
    q = len(R[0])
    dtype = Ml[0][0].dtype
    eps = float(jnp.finfo(dtype).eps)
    tiny = float(jnp.finfo(dtype).tiny)
    Lm = [[None] * n for _ in range(n)]
    d = [None] * n
    dinv = [None] * n  # reciprocal pivots: q right-hand sides multiply (a division costs ~10x)
    clamped = None
    det = None
    for j in range(n):
        s = Ml[j][j]
        for t in range(j):
            s = s - Lm[j][t] * Lm[j][t] * d[t]
        floor = eps * eps * jnp.abs(jax.lax.stop_gradient(Ml[j][j])) + tiny
        small = jax.lax.stop_gradient(s) <= floor
        clamped = small if clamped is None else clamped | small
        s = jnp.where(small, floor, s)
        d[j] = s
        det = s if det is None else det * s
        inv = 1.0 / s
        dinv[j] = inv
        for i in range(j + 1, n):
            a = Ml[i][j]
            for t in range(j):
                a = a - Lm[i][t] * Lm[j][t] * d[t]
            Lm[i][j] = a * inv
    X = [[None] * q for _ in range(n)]
    for c in range(q):
        z = [None] * n
        for i in range(n):
            acc = R[i][c]
            for t in range(i):
                acc = acc - Lm[i][t] * z[t]
            z[i] = acc
        for i in reversed(range(n)):
            acc = z[i] * dinv[i]
            for t in range(i + 1, n):
                acc = acc - Lm[t][i] * X[t][c]
            X[i][c] = acc
    return X, det, clamped


# =============================================================================== support functions
def _prep_maps(Pd, W, wkind):
    """Per coordinate map Pd (list of 6 arrays), the quantities its rows need for h_W."""
    if wkind == "box":
        c, r = W
        return dict(lin=sum(c[q] * Pd[q] for q in range(6)), v=[r[q] * Pd[q] for q in range(6)])
    if wkind == "ellipsoid":
        c, Lsh = W
        return dict(lin=sum(c[q] * Pd[q] for q in range(6)),
                    v=[sum(Lsh[q, j] * Pd[q] for q in range(6)) for j in range(6)])
    V = W
    return dict(v=[sum(V[j, q] * Pd[q] for q in range(6)) for j in range(V.shape[0])])


def _comb(coefs, parts, key):
    """sum_k coefs[k] * parts[k][key] (coefs: floats or arrays; 0.0 entries skipped)."""
    acc = None
    for a, p in zip(coefs, parts):
        if isinstance(a, float) and a == 0.0:
            continue
        term = p[key] if isinstance(a, float) and a == 1.0 else a * p[key]
        acc = term if acc is None else acc + term
    return acc


def _comb_list(coefs, parts):
    n = len(parts[0]["v"])
    out = []
    for j in range(n):
        acc = None
        for a, p in zip(coefs, parts):
            if isinstance(a, float) and a == 0.0:
                continue
            term = p["v"][j] if isinstance(a, float) and a == 1.0 else a * p["v"][j]
            acc = term if acc is None else acc + term
        out.append(acc)
    return out


def _h_from(lin, v, wkind):
    if wkind == "box":
        return lin + sum(jnp.abs(x) for x in v)
    if wkind == "ellipsoid":
        sq = sum(x * x for x in v)
        pos = sq > 0
        return lin + jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
    return functools.reduce(jnp.maximum, v)


def _h_pyramid(maps, muc, cfg, inscribed=True):
    """h_W of every pyramid row of one contact: a list of arrays in the order of _pyramid_coeffs.

    maps: the three prepared coordinate maps (t1, t2, n); muc: mu_i (broadcastable). Facets j
    and j + p/2 have opposite tangential coefficients, so for a box each pair shares its
    tangential combination (the normal part is added and subtracted).
    """
    p = cfg.facets
    cp = math.cos(math.pi / p) if inscribed else 1.0
    wk = cfg.wkind
    m1, m2, mn = maps
    an = muc * cp
    out = [None] * p

    def coef(phi):
        a1, a2 = -math.cos(phi), -math.sin(phi)
        return (0.0 if abs(a1) < 1e-12 else a1), (0.0 if abs(a2) < 1e-12 else a2)

    if wk == "polytope":
        for j in range(p):
            a1, a2 = coef(2 * math.pi * j / p)
            out[j] = _h_from(None, _comb_list([a1, a2, an], [m1, m2, mn]), wk)
    else:
        linN = an * mn["lin"]
        vN = [an * x for x in mn["v"]]
        half = p // 2 if p % 2 == 0 else 0
        for j in range(half):
            a1, a2 = coef(2 * math.pi * j / p)
            linT = _comb([a1, a2], [m1, m2], "lin")
            vT = _comb_list([a1, a2], [m1, m2])
            out[j] = _h_from(linN + linT, [x + y for x, y in zip(vN, vT)], wk)
            out[j + half] = _h_from(linN - linT, [x - y for x, y in zip(vN, vT)], wk)
        for j in range(2 * half, p):
            a1, a2 = coef(2 * math.pi * j / p)
            linT = _comb([a1, a2], [m1, m2], "lin")
            vT = _comb_list([a1, a2], [m1, m2])
            out[j] = _h_from(linN + linT, [x + y for x, y in zip(vN, vT)], wk)
    if cfg.normal_rows:
        out.append(_h_from(mn.get("lin"), mn["v"], wk))
    return out


def _h_cuts(maps, d1, d2, muc, cfg):
    """h_W of the cut rows mu f_n - d1 f_t1 - d2 f_t2 >= .. (traced unit directions d1, d2)."""
    m1, m2, mn = maps
    wk = cfg.wkind
    co = [-d1, -d2, muc]
    return _h_from(None if wk == "polytope" else _comb(co, [m1, m2, mn], "lin"),
                   _comb_list(co, [m1, m2, mn]), wk)


# =============================================================================== bound maps
@functools.cache
def _minor_tables(D):
    """Static index tables of the Laplace recursion for all k x k minors of a 6 x D matrix."""
    tabs = []
    rows_prev = {(r,): r for r in range(6)}
    cols_prev = {(c,): c for c in range(D)}
    for k in range(2, 6):
        rows_k = list(itertools.combinations(range(6), k))
        cols_k = list(itertools.combinations(range(D), k))
        prev_row = np.array([[rows_prev[tuple(x for x in R if x != R[t])] for t in range(k)]
                             for R in rows_k], np.int32)
        row_of = np.array([[R[t] for t in range(k)] for R in rows_k], np.int32)
        prev_col = np.array([cols_prev[C[:-1]] for C in cols_k], np.int32)
        last = np.array([C[-1] for C in cols_k], np.int32)
        sign = np.array([(-1.0) ** (t + k - 1) for t in range(k)])
        tabs.append((prev_row, row_of, prev_col, last, sign))
        rows_prev = {R: a for a, R in enumerate(rows_k)}
        cols_prev = {C: b for b, C in enumerate(cols_k)}
    return tabs, cols_prev  # cols_prev: index of each 5-subset


@functools.cache
def _support_pairs(D):
    """Supports, their canonical pair, and per coordinate d the pairs (T, d) and support maps.

    Returns dict with:
      S: (N, 6) supports; canon_T: (N,) index of S[:-1] among 5-subsets; canon_d: (N,) S[-1];
      pairT[d]: (D-1 choose 5,) 5-subsets T not containing d (indices); pairS[d]: support index of
      T + {d} for each of them; slot[d]: (N,) position of (S - d, d) in pairT[d] for supports
      containing d, else len(pairT[d]) (a zero slot).
    """
    _, idx5 = _minor_tables(D)
    S = list(itertools.combinations(range(D), 6))
    sidx = {s: n for n, s in enumerate(S)}
    canon_T = np.array([idx5[s[:-1]] for s in S], np.int32)
    canon_d = np.array([s[-1] for s in S], np.int32)
    pairT, pairS, slot = [], [], []
    for d in range(D):
        Ts = [T for T in itertools.combinations([x for x in range(D) if x != d], 5)]
        pos = {T: t for t, T in enumerate(Ts)}
        pairT.append(np.array([idx5[T] for T in Ts], np.int32))
        pairS.append(np.array([sidx[tuple(sorted(T + (d,)))] for T in Ts], np.int32))
        slot.append(np.array([pos[tuple(x for x in s if x != d)] if d in s else len(Ts)
                              for s in S], np.int32))
    return dict(S=np.array(S, np.int32), canon_T=canon_T, canon_d=canon_d, pairT=pairT,
                pairS=pairS, slot=slot)


def _cofactor_normals(G):
    """c (6, C(D, 5), B): c_T . x = det([G_T, x]) for every 5-subset T of columns (Laplace)."""
    D = G.shape[1]
    tabs, _ = _minor_tables(D)
    Mk = G  # level 1: (6, D, B)
    for prev_row, row_of, prev_col, last, sign in tabs:
        Glast = G[:, last]  # (6, nC, B)
        acc = None
        for t in range(prev_row.shape[1]):
            term = Glast[row_of[:, t]] * Mk[prev_row[:, t]][:, prev_col]
            term = term if sign[t] > 0 else -term
            acc = term if acc is None else acc + term
        Mk = acc
    # rows_5[a] omits row 5 - a; c[o] = (-1)^(o + 5) minor(rows != o)
    return jnp.stack([(-1.0) ** (o + 5) * Mk[5 - o] for o in range(6)])


def _support_maps_inf(G):
    """For kappa = inf: per coordinate d, the row y_d(S) of G_S^{-1} for every support (zero
    where d is not in S), and the support validity.

    y_d(S) = c_T / (c_T . g_d) with T = S - {d} (c_T as in :func:`_cofactor_normals`): row d of
    the adjugate over the determinant. Returns (Y list over d of (6, N, B), ok (N, B)).
    """
    r, D, Bsz = G.shape
    dtype = G.dtype
    tab = _support_pairs(D)
    cT = _cofactor_normals(G)  # (6, n5, B)
    gnorm = jnp.sqrt(jnp.sum(jax.lax.stop_gradient(G) ** 2, axis=0))  # (D, B)
    # support determinants from the canonical pair, Hadamard ratio
    detS = jnp.sum(cT[:, tab["canon_T"]] * G[:, tab["canon_d"]], axis=0)  # (N, B)
    norms = jnp.prod(gnorm[tab["S"]], axis=1)
    had = jnp.abs(jax.lax.stop_gradient(detS)) / jnp.maximum(norms, jnp.finfo(dtype).tiny)
    ok = had > singular_tol(dtype)  # (N, B)
    Y = []
    for d in range(D):
        cd = cT[:, tab["pairT"][d]]  # (6, nP, B)
        den = jnp.sum(cd * G[:, d][:, None], axis=0)  # (nP, B)
        okp = ok[tab["pairS"][d]]
        y = cd / jnp.where(okp, den, 1.0)[None]
        y = jnp.where(okp[None], y, 0.0)
        y = jnp.concatenate([y, jnp.zeros((6, 1, Bsz), dtype)], axis=1)
        Y.append(y[:, tab["slot"][d]])  # (6, N, B)
    return Y, ok


def _offsets_inf(G, mu, W, cfg, inscribed=True):
    """Pyramid offsets c (L, B) for kappa = inf, the rank flag, and the maps (for the cuts)."""
    Y, ok = _support_maps_inf(G)
    cols = []
    for i in range(cfg.k):
        maps = [_prep_maps([Y[3 * i + c][q] for q in range(6)], W, cfg.wkind) for c in range(3)]
        for h in _h_pyramid(maps, mu[i][None], cfg, inscribed):
            cols.append(jnp.max(jnp.where(ok, h, -jnp.inf), axis=0))
    return jnp.stack(cols), jnp.any(ok, axis=0), (Y, ok)


@functools.cache
def _corner_table(D, inner):
    """Inner 0/1 patterns (2^inner, inner) and outer patterns (2^(D - inner), D - inner)."""
    ia = (np.arange(2 ** inner)[:, None] >> np.arange(inner)[None]) & 1
    ob = (np.arange(2 ** (D - inner))[:, None] >> np.arange(D - inner)[None]) & 1
    return ia.astype(np.float64), ob.astype(np.float64)


def _gram_parts(G):
    """Rank-one Gram terms of G Sigma G^T: (tri, g, gg, base) on (1, B) arrays; gg[t][d] =
    g_i,d g_j,d for the lower-triangle entry t = (i, j), base[t] = sum_d gg[t][d]."""
    r, D, _ = G.shape
    tri = [(i, j) for i in range(r) for j in range(i + 1)]
    g = [[G[q, d][None] for d in range(D)] for q in range(r)]  # (1, B)
    gg = {(i, j): [g[i][d] * g[j][d] for d in range(D)] for i, j in tri}
    base = {t: sum(v) for t, v in gg.items()}
    return tri, g, gg, base


def _maps_from(g, base, Qa, Qb, sig, kappa, r, D, zero=True):
    """(P[d][q], ok) of one group of corners from the Gram's split sums Qa + Qb (lower
    triangle) and the per-coordinate stiffnesses ``sig`` (list over d). ``zero``: maps of
    corners whose factorisation failed are 0 (else finite but meaningless: a caller that masks
    its results with ``ok`` saves the selects)."""
    Ml = [[None] * r for _ in range(r)]
    for t in base:
        Ml[t[0]][t[1]] = base[t] + (kappa - 1.0) * (Qa[t] + Qb[t])
    Ml = [[Ml[i][j] if j <= i else Ml[j][i] for j in range(r)] for i in range(r)]
    X, det, clamped = _ldl_solve(Ml, g)
    # G Sigma G^T is SPD whenever G-bar has full rank (checked once, on G G^T): a corner
    # fails only if its factorisation breaks down numerically. (Its Hadamard ratio is no
    # test: at kappa = 1e6 a corner with 3 stiff coordinates has ratio ~1e-18 and is fine.)
    ok = ~clamped
    if not zero:
        return [[sig[d] * X[q][d] for q in range(r)] for d in range(D)], ok
    P = [[jnp.where(ok, sig[d] * X[q][d], 0.0) for q in range(r)] for d in range(D)]
    return P, ok


def _corner_maps(G, cfg, zero=True):
    """A function step -> (maps P[d][q] (na, B), ok (na, B)) over the corner stiffness solutions,
    and the number of steps. Corner = (inner bits, outer bits of ``step``); P[d] = sigma_d
    (G Sigma G^T)^{-1} g_d, so that -A^T C_l^T = sum_d C_l[d] P[d] (kappa-corner solution
    -Sigma G^T (G Sigma G^T)^{-1} w). All 2^D patterns are visited: the all-kappa corner repeats
    the all-one corner exactly (a harmless duplicate)."""
    r, D, Bsz = G.shape
    dtype = G.dtype
    kappa = cfg.kappa
    inner = min(cfg.chunk, D - 1)
    ia, ob = _corner_table(D, inner)
    tri, g, gg, base = _gram_parts(G)
    Ia = [jnp.asarray(ia[:, d:d + 1], dtype) for d in range(inner)]  # (na, 1)
    Qa = {t: sum(Ia[d] * v[d] for d in range(inner)) for t, v in gg.items()}  # (na, B)
    sig_in = [jnp.where(jnp.asarray(ia[:, d:d + 1] > 0), kappa, 1.0).astype(dtype)
              for d in range(inner)]
    obj = jnp.asarray(ob, dtype)

    def maps(step):
        bits = obj[step]
        Qb = {t: sum(bits[d - inner] * v[d] for d in range(inner, D)) for t, v in gg.items()}
        sig = sig_in + [1.0 + (kappa - 1.0) * bits[d - inner] for d in range(inner, D)]
        return _maps_from(g, base, Qa, Qb, sig, kappa, r, D, zero)

    return maps, ob.shape[0]


def _corner_maps_at(G, cfg, pats, zero=True):
    """(maps P[d][q] (s, B), ok (s, B)) at s given corner patterns ``pats`` (s,) int32 (bit d
    set: sigma_d = kappa), with the arithmetic of :func:`_corner_maps` (the same inner / outer
    split of the Gram sums, so a pattern's maps equal the scan's)."""
    r, D, Bsz = G.shape
    dtype = G.dtype
    kappa = cfg.kappa
    inner = min(cfg.chunk, D - 1)
    tri, g, gg, base = _gram_parts(G)
    bits = [((pats >> d) & 1).astype(dtype)[:, None] for d in range(D)]  # (s, 1)
    Qa = {t: sum(bits[d] * v[d] for d in range(inner)) for t, v in gg.items()}
    Qb = {t: sum(bits[d] * v[d] for d in range(inner, D)) for t, v in gg.items()}
    sig = [jnp.where(bits[d] > 0, kappa, 1.0).astype(dtype) for d in range(inner)] + [
        1.0 + (kappa - 1.0) * bits[d] for d in range(inner, D)]
    return _maps_from(g, base, Qa, Qb, sig, kappa, r, D, zero)


def _rank_ok_gram(G):
    """G-bar has full rank 6, by a unit-free test that does not involve kappa.

    With M = G G^T, det(M) / prod_q M_qq is the squared volume of the 6 rows of G-bar relative to
    the product of their lengths: in [0, 1], unchanged by scaling any row (the force and torque
    units, the length unit) and by any rotation of the contact coordinates (the frames). Its
    square root (the rows' Hadamard ratio) is compared with the library's singularity threshold.
    The stiffness corners G Sigma G^T are not tested (their ratio falls like 1 / kappa for a
    regular grasp); a corner only fails if its LDL^T pivot vanishes to eps^2 of its diagonal.
    """
    r = G.shape[0]
    g = [[G[q, d] for d in range(G.shape[1])] for q in range(r)]
    Ml = [[sum(a * b for a, b in zip(g[i], g[j])) for j in range(r)] for i in range(r)]
    _, det, clamped = _ldl_solve(Ml, [[jnp.ones_like(Ml[0][0])] for _ in range(r)])
    diag = functools.reduce(jnp.multiply, [jax.lax.stop_gradient(Ml[i][i]) for i in range(r)])
    had = jnp.abs(jax.lax.stop_gradient(det)) / jnp.maximum(diag, jnp.finfo(G.dtype).tiny)
    pos = had > 0
    return (~clamped) & (jnp.sqrt(jnp.where(pos, had, 0.0)) > singular_tol(G.dtype))


def _corner_scan(G, mu, W, cfg, inscribed, with_arg):
    """(c (L, B) = max over the 2^D corners of every pyramid row's h_W, arg (L, B) int32 each
    row's maximising corner pattern or None, allok (B,)): the scan of :func:`_offsets_corners`
    (no derivative: the caller differentiates the arg-max corner's re-read)."""
    maps_of, steps = _corner_maps(G, cfg, zero=False)  # h is masked with ok below
    k = cfg.k
    inner = min(cfg.chunk, G.shape[1] - 1)
    na = 2 ** inner
    iota = jnp.arange(na, dtype=jnp.int32)[:, None]

    def body(carry, step):
        cmax, arg, allok = carry
        P, ok = maps_of(step)
        cols, args = [], []
        for i in range(k):
            maps = [_prep_maps(P[3 * i + c], W, cfg.wkind) for c in range(3)]
            for h in _h_pyramid(maps, mu[i][None], cfg, inscribed):
                hm = jnp.where(ok, h, -jnp.inf)
                mx = jnp.max(hm, axis=0)
                cols.append(mx)
                if with_arg:  # the first maximiser by two plain reductions: XLA:CPU ran the
                    # variadic (value, index) reduction of jnp.argmax several times slower
                    args.append(jnp.min(jnp.where(hm == mx[None], iota, na), axis=0))
        cols = jnp.stack(cols)
        better = cols > cmax
        if with_arg:
            arg = jnp.where(better, jnp.stack(args) + step * (2 ** inner), arg)
        return (jnp.where(better, cols, cmax), arg, allok & jnp.all(ok, axis=0)), None

    L = k * (cfg.facets + (1 if cfg.normal_rows else 0))
    Bsz = G.shape[-1]
    init = (jnp.full((L, Bsz), -jnp.inf, G.dtype),
            jnp.zeros((L, Bsz) if with_arg else (), jnp.int32), jnp.ones(Bsz, bool))
    (c, arg, allok), _ = jax.lax.scan(body, init, jnp.arange(steps, dtype=jnp.int32))
    return c, (arg if with_arg else None), allok


def _corner_groups_max(G, mu, W, cfg, groups, n_groups, inscribed=True):
    """(c (L, B), arg (L, B) int32, allok (B,)): each pyramid row's max of h_W over the corner
    patterns ``groups[:n_groups]`` ((NG, na) int32, bit d set: sigma_d = kappa; n_groups a
    traced count), its first maximising pattern, and whether every visited corner factorised.
    The same arithmetic at each pattern as :func:`_corner_scan` (:func:`_corner_maps_at`)."""
    k = cfg.k
    na = groups.shape[1]
    iota = jnp.arange(na, dtype=jnp.int32)[:, None]

    def body(gi, carry):
        cmax, arg, allok = carry
        pg = groups[gi]
        P, ok = _corner_maps_at(G, cfg, pg, zero=False)  # h is masked with ok below
        cols, args = [], []
        for i in range(k):
            maps = [_prep_maps(P[3 * i + c], W, cfg.wkind) for c in range(3)]
            for h in _h_pyramid(maps, mu[i][None], cfg, inscribed):
                hm = jnp.where(ok, h, -jnp.inf)
                mx = jnp.max(hm, axis=0)
                cols.append(mx)
                args.append(jnp.min(jnp.where(hm == mx[None], iota, na), axis=0))
        cols = jnp.stack(cols)
        better = cols > cmax
        pick = pg[jnp.minimum(jnp.stack(args), na - 1)]
        return (jnp.where(better, cols, cmax), jnp.where(better, pick, arg),
                allok & jnp.all(ok, axis=0))

    L = k * (cfg.facets + (1 if cfg.normal_rows else 0))
    Bsz = G.shape[-1]
    init = (jnp.full((L, Bsz), -jnp.inf, G.dtype), jnp.zeros((L, Bsz), jnp.int32),
            jnp.ones(Bsz, bool))
    return jax.lax.fori_loop(0, n_groups, body, init)


@functools.partial(jax.custom_jvp, nondiff_argnums=(4, 5))
def _corner_max(G, mu, W, kappa, scfg, inscribed):
    """(c (L, B), allok (B,)) of :func:`_corner_scan`; ``scfg``: the static config (kappa None).

    The plain evaluation scans for the maxima only; the JVP rule (any derivative) scans again
    recording each row's arg-max corner and differentiates the re-read at it
    (:func:`_corner_rows_at`): by the envelope (Danskin) theorem d c_l = d h_l(n*) wherever the
    maximiser n* is unique (elsewhere one subgradient). So a forward-only score (the sampling
    phase of a search) runs neither the arg-max bookkeeping nor the re-read.
    """
    c, _, allok = _corner_scan(G, mu, W, dataclasses.replace(scfg, kappa=kappa), inscribed,
                               False)
    return c, allok


@_corner_max.defjvp
def _corner_max_jvp(scfg, inscribed, primals, tangents):
    G, mu, W, kappa = primals
    c, arg, allok = _corner_scan(G, mu, W, dataclasses.replace(scfg, kappa=kappa), inscribed,
                                 True)

    def reread(G, mu, W, kappa):
        return _corner_rows_at(G, mu, W, dataclasses.replace(scfg, kappa=kappa), arg, inscribed)

    _, dc = jax.jvp(reread, primals, tangents)
    dc = jnp.where(jnp.isfinite(c), dc, 0.0)
    return (c, allok), (dc, np.zeros(allok.shape, jax.dtypes.float0))


def _offsets_corners(G, mu, W, cfg, inscribed=True):
    """Pyramid offsets c (L, B) over every stiffness corner, the corner validity and None.

    c_l = max_n h_l(n) over the 2^D corners n, by a scan over the corners (:func:`_corner_max`).
    Derivatives: each offset is differentiated at its arg-max corner n*(l) alone (a second scan
    records n*(l), and the value is re-read there differentiably, one r x r Gram solve per row
    and grasp, :func:`_corner_rows_at`); by the envelope (Danskin) theorem d c_l / d theta =
    d h_l(n*) / d theta wherever the maximiser is unique (elsewhere it is one subgradient), so
    the reverse pass stores nothing per corner: differentiating the scan itself compiled for
    ~200 s (k = 4) and kept every step's residuals.
    """
    c, allok = _corner_max(G, mu, W, cfg.kappa, dataclasses.replace(cfg, kappa=None), inscribed)
    return c, allok & _rank_ok_gram(jax.lax.stop_gradient(G)), None


def _corner_rows_at(G, mu, W, cfg, arg, inscribed=True):
    """h_l at one corner per row: arg (L, B) int32 corner patterns (bit d set: sigma_d = kappa).

    Row l of contact i: its direction -A^T C_l^T = sum_c C_l[c] sigma_d (G Sigma G^T)^{-1} g_d
    (d = 3 i + c) at its own corner Sigma, then h_W of it. Written as batched dense algebra
    (one 6 x 6 solve per row and grasp, ``jnp.linalg.solve``) rather than unrolled per-entry
    arithmetic: only its derivative is used (the value comes from the scan), and an unrolled
    reverse pass compiled for minutes. Returns (L, B).
    """
    r, D, Bsz = G.shape
    dtype = G.dtype
    owner, a1, a2, an = _pyramid_coeffs(cfg, mu, inscribed)  # an (L, B)
    bits = (arg[None] >> jnp.arange(D, dtype=arg.dtype)[:, None, None]) & 1  # (D, L, B)
    sig = jnp.where(bits > 0, cfg.kappa, 1.0).astype(dtype)
    M = jnp.einsum("dlb,pdb,qdb->lbpq", sig, G, G)  # (L, B, r, r)
    cols = np.stack([3 * owner + c for c in range(3)], axis=1)  # (L, 3) static
    rhs = jnp.transpose(G[:, cols], (1, 3, 0, 2))  # (r, L, 3, B) -> (L, B, r, 3)
    X = jnp.linalg.solve(M, rhs)  # (L, B, r, 3)
    rows = np.arange(cols.shape[0])
    sig_c = jnp.stack([sig[cols[:, c], rows] for c in range(3)], axis=-1)  # (L, B, 3)
    coef = jnp.stack([jnp.broadcast_to(jnp.asarray(a1, dtype)[:, None], an.shape),
                      jnp.broadcast_to(jnp.asarray(a2, dtype)[:, None], an.shape), an],
                     axis=-1)  # (L, B, 3)
    d = jnp.einsum("lbqc,lbc->lbq", X, sig_c * coef)  # (L, B, r)
    if cfg.wkind == "box":
        c, rad = W
        return jnp.einsum("lbq,q->lb", d, c) + jnp.einsum("lbq,q->lb", jnp.abs(d), rad)
    if cfg.wkind == "ellipsoid":
        c, Lsh = W
        v = jnp.einsum("lbq,qj->lbj", d, Lsh)
        sq = jnp.sum(v * v, axis=-1)
        pos = sq > 0
        return jnp.einsum("lbq,q->lb", d, c) + jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)),
                                                          0.0)
    return jnp.max(jnp.einsum("lbq,jq->lbj", d, W), axis=-1)


# =============================================================================== the LP
def _lp_rows(E, cfg, owner, a1, a2, an, c):
    """(cobj (n, B), A (L', n, B), b (L', B)) of the preload LP in nu (and t for "max")."""
    D, m, Bsz = E.shape
    dtype = E.dtype
    rows = []
    a1 = [float(x) if isinstance(x, (float, np.floating)) else x for x in a1]
    a2 = [float(x) if isinstance(x, (float, np.floating)) else x for x in a2]
    for l in range(len(owner)):
        i = int(owner[l])
        row = an[l][None] * E[3 * i + 2]
        x1, x2 = a1[l], a2[l]
        if not (isinstance(x1, float) and x1 == 0.0):
            row = row + (x1 if isinstance(x1, float) else x1[None]) * E[3 * i]
        if not (isinstance(x2, float) and x2 == 0.0):
            row = row + (x2 if isinstance(x2, float) else x2[None]) * E[3 * i + 1]
        rows.append(row)
    CE = jnp.stack(rows)  # (L, m, B)
    Fn = E[2::3]  # (k, m, B)
    if cfg.objective == "sum":
        return jnp.sum(Fn, axis=0), CE, c
    k = cfg.k
    A1 = jnp.concatenate([CE, jnp.zeros((CE.shape[0], 1, Bsz), dtype)], axis=1)
    A2 = jnp.concatenate([-Fn, jnp.ones((k, 1, Bsz), dtype)], axis=1)
    cobj = jnp.concatenate([jnp.zeros((m, Bsz), dtype), jnp.ones((1, Bsz), dtype)])
    return cobj, jnp.concatenate([A1, A2]), jnp.concatenate([c, jnp.zeros((k, Bsz), dtype)])


def _offsets(G, mu, W, cfg, inscribed=True):
    """(c (L, B) pyramid offsets, rank_ok (B,), maps or None) for the configured kappa."""
    if not cfg.finite:
        c, rank_ok, maps = _offsets_inf(G, mu, W, cfg, inscribed)
    else:
        c, rank_ok, maps = _offsets_corners(G, mu, W, cfg, inscribed)
    if cfg.include_unloaded:
        c = jnp.maximum(c, 0.0)
    c = jnp.where(jnp.isfinite(c), c, 0.0)  # rank-deficient grasps: masked by rank_ok
    return c, rank_ok, maps


def _solve_block(P, F, mu, W, cfg):
    """One block, batch-last: P (k, 3, B), F (k, 3, 3, B), mu (k, B)."""
    G = _grasp_matrix_soa(P, F)
    c, rank_ok, _ = _offsets(G, mu, W, cfg)
    return _lp_block(G, mu, cfg, c, rank_ok)


def _lp_block(G, mu, cfg, c, rank_ok):
    """The pyramid preload LP of a block from its offsets c (L, B): _solve_block's outputs."""
    dtype = G.dtype
    owner, a1, a2, an = _pyramid_coeffs(cfg, mu)
    E = _null_basis_soa(G)
    cobj, A, b = _lp_rows(E, cfg, owner, a1, a2, an, c)
    sol = solve_lp_soa(cobj, A, b)
    m = E.shape[1]
    status = jnp.where(~rank_ok, RANK_DEFICIENT, sol.status).astype(jnp.int32)
    feasible = status == OPTIMAL
    nu = jnp.where(feasible[None], sol.x[:m], 0.0)  # double-where: NaN-free cotangents of E
    f = jnp.sum(E * nu[None], axis=1)  # (D, B)
    fn = f[2::3]
    value = jnp.max(fn, axis=0) if cfg.objective == "max" else jnp.sum(fn, axis=0)
    value = jnp.where(feasible, value, jnp.where(status == INFEASIBLE, jnp.inf, jnp.nan))
    f = jnp.where(feasible[None], f, jnp.nan)
    gap = jnp.where(feasible, 0.0, jnp.nan).astype(dtype)
    return value, feasible, f.T, status, sol.primal_residual, jnp.zeros_like(status), gap


def _solve_block_groups(P, F, mu, W, cfg, groups, n_groups):
    """The pyramid LP over the corners of ``groups[:n_groups]`` only: (value, status, arg).

    ``groups`` (NG, na) int32 corner patterns, ``n_groups`` () int32 (traced: one program for
    a few corners or all of them, :func:`_corner_groups_max`). With every corner (the scan's
    order) this is the exact LP; with fewer, each offset is a lower bound of the exact one, so
    the LP's value is a lower bound of the exact minimal preload and its infeasibility proves
    the exact LP infeasible. ``rank_ok`` over a subset is the exact test's necessary part.
    arg (L, B) int32: each row's maximising corner pattern among those visited."""
    G = _grasp_matrix_soa(P, F)
    c, arg, allok = _corner_groups_max(G, mu, W, cfg, groups, n_groups)
    if cfg.include_unloaded:
        c = jnp.maximum(c, 0.0)
    rank_ok = allok & _rank_ok_gram(G)
    c = jnp.where(jnp.isfinite(c), c, 0.0)  # rank-deficient grasps: masked by rank_ok
    out = _lp_block(G, mu, cfg, c, rank_ok)
    return out[0], out[3], arg


# =============================================================================== exact cones
def _map_pass(fun, init, G, cfg, inf_maps):
    """Fold ``fun(carry, P, ok)`` over every bound map: P[d][q] arrays (n, B), ok (n, B)."""
    if inf_maps is not None:
        Y, ok = inf_maps
        return fun(init, [[Y[d][q] for q in range(6)] for d in range(G.shape[1])], ok)
    maps_of, steps = _corner_maps(G, cfg)

    def body(carry, step):
        P, ok = maps_of(step)
        return fun(carry, P, ok), None

    out, _ = jax.lax.scan(body, init, jnp.arange(steps))
    return out


def _worst_points(f, mu, W, cfg, inf_maps, G, unloaded=True, maps=None):
    """Per contact, max over bound points b of ||f_t + b_t|| - mu (f_n + b_n) (and, where mu may
    vanish, -(f_n + b_n)), with the tangential force at the maximiser. Exact: the maximum of a
    convex function of w over W is attained at a vertex of W (box: all 2^6 sign patterns,
    visited in Gray-code order so that each step adds one column).

    Returns (val (k, B), x (k, B), y (k, B)).
    """
    k = cfg.k
    dtype = f.dtype
    Bsz = f.shape[-1]
    if cfg.wkind == "box":
        cW, rW = W
        gray = [i ^ (i >> 1) for i in range(64)]
    else:
        V = W

    def score(ft1, ft2, fn, m):
        sq = ft1 * ft1 + ft2 * ft2
        pos = sq > 0
        val = jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0) - m * fn
        if cfg.normal_rows:
            val = jnp.maximum(val, -fn)
        return val

    def fun(carry, P, ok):
        bval, bx, by = carry
        nv, nx, ny = [], [], []
        for i in range(k):
            Pc = [P[3 * i + c] for c in range(3)]
            f1, f2, fn_ = f[3 * i][None], f[3 * i + 1][None], f[3 * i + 2][None]
            m = mu[i][None]
            best = bxx = byy = None

            def take(q1, q2, qn, best, bxx, byy):
                x, y = f1 + q1, f2 + q2
                v = score(x, y, fn_ + qn, m)
                if best is None:
                    return v, x, y
                better = v > best
                return (jnp.where(better, v, best), jnp.where(better, x, bxx),
                        jnp.where(better, y, byy))

            if cfg.wkind == "box":
                # b_c(w) = -P_c . w; start at w = c - r (all signs -1), then flip one sign per
                # step in Gray-code order (a fori_loop: 64 unrolled steps compiled ~10x longer)
                Pst = [jnp.stack(Pc[c]) for c in range(3)]  # (6, n, B)
                q = [-(sum(cW[j] * Pc[c][j] for j in range(6))
                       - sum(rW[j] * Pc[c][j] for j in range(6))) for c in range(3)]
                best, bxx, byy = take(q[0], q[1], q[2], None, None, None)
                flips = np.array([(gray[t] ^ gray[t - 1]).bit_length() - 1 for t in range(1, 64)])
                ups = np.array([(gray[t] >> flips[t - 1]) & 1 for t in range(1, 64)])
                fl, sg_ = jnp.asarray(flips), jnp.asarray(np.where(ups > 0, -2.0, 2.0), dtype)

                def step(t, st, Pst=Pst, take=take):
                    q0, q1, q2, bst, bx_, by_ = st
                    j, sg2 = fl[t], sg_[t] * rW[fl[t]]
                    q0 = q0 + sg2 * Pst[0][j]
                    q1 = q1 + sg2 * Pst[1][j]
                    q2 = q2 + sg2 * Pst[2][j]
                    return (q0, q1, q2) + take(q0, q1, q2, bst, bx_, by_)

                st = jax.lax.fori_loop(0, 63, step, (q[0], q[1], q[2], best, bxx, byy))
                best, bxx, byy = st[3], st[4], st[5]
            else:
                for j in range(V.shape[0]):
                    q = [-sum(V[j, t] * Pc[c][t] for t in range(6)) for c in range(3)]
                    best, bxx, byy = take(q[0], q[1], q[2], best, bxx, byy)
            best = jnp.where(ok, best, -jnp.inf)
            arg = jnp.argmax(best, axis=0)
            oh = (jnp.arange(best.shape[0])[:, None] == arg[None]).astype(dtype)
            nv.append(jnp.max(best, axis=0))
            nx.append(jnp.sum(jnp.where(oh > 0, bxx, 0.0), axis=0))
            ny.append(jnp.sum(jnp.where(oh > 0, byy, 0.0), axis=0))
        nv, nx, ny = jnp.stack(nv), jnp.stack(nx), jnp.stack(ny)
        better = nv > bval
        return (jnp.where(better, nv, bval), jnp.where(better, nx, bx), jnp.where(better, ny, by))

    init = (jnp.full((k, Bsz), -jnp.inf, dtype), jnp.zeros((k, Bsz), dtype),
            jnp.zeros((k, Bsz), dtype))
    if maps is not None:  # one contact (k = 1) with its own maps P[c][q]
        P, okm = maps
        val, x, y = fun(init, P, okm)
    else:
        val, x, y = _map_pass(fun, init, G, cfg, inf_maps)
    if unloaded:  # the preload alone (w = 0 is not a bound point unless 0 in W)
        val, x, y = _with_unloaded(val, x, y, f, mu, cfg)
    return val, x, y


_TOPK = 32  # supports per contact checked exactly in a round, the rest bounded (kappa = inf)


def _screen_tables(inf_maps, W, cfg):
    """Per contact, f0-independent pieces of an upper bound on each support's worst violation.

    For the bound points b = -P w, w in W (P the contact's three maps), with centre w_c and
    half-widths r (box) or vertex radius (polytope):
    max_w ||f_t + b_t|| - mu (f_n + b_n) <= ||f_t + b_t(w_c)|| + rho - mu (f_n + b_n(w_c)) + mu s
    with rho = sum_q r_q ||P_t[:, q]|| and s = sum_q r_q |P_n[q]| (triangle inequality).
    """
    Y, ok = inf_maps
    if cfg.wkind == "box":
        cW, rW = W
    else:
        V = W
        cW = jnp.mean(V, axis=0)
        rW = jnp.max(jnp.abs(V - cW[None]), axis=0)  # the bounding box of the vertices
    # per entry q on lists of (N, B) arrays (reductions over a stacked leading axis of 6 ran
    # ~4x slower)
    tabs = []
    for i in range(cfg.k):
        Pc = [[Y[3 * i + c][q] for q in range(6)] for c in range(3)]
        q0 = [-sum(cW[q] * Pc[c][q] for q in range(6)) for c in range(3)]
        rho = sum(rW[q] * jnp.sqrt(Pc[0][q] * Pc[0][q] + Pc[1][q] * Pc[1][q]) for q in range(6))
        sn = sum(rW[q] * jnp.abs(Pc[2][q]) for q in range(6))
        tabs.append((q0, rho, sn))
    return tabs


def _select_above(ub, K, iters=40):
    """A static-size selection without sorting (XLA:CPU's top_k ran ~10x slower than this).

    ub (n, N, B). Bisection for a threshold hi with fewer than K entries of each (row, grasp)
    strictly above it, then those entries' indices packed into K slots by a prefix sum.

    Returns (idx (n, K, B) int32, valid (n, K, B) bool, hi (n, B)): every entry not selected has
    ub <= hi.
    """
    n, N, Bsz = ub.shape
    fin = jnp.isfinite(ub)
    top = jnp.max(jnp.where(fin, ub, -jnp.inf), axis=1)
    bot = jnp.min(jnp.where(fin, ub, jnp.inf), axis=1)
    anyf = jnp.isfinite(top)
    hi = jnp.where(anyf, top, 0.0)
    lo = jnp.where(anyf, bot - (1.0 + jnp.abs(bot)), -1.0)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        cnt = jnp.sum(ub > mid[:, None], axis=1)
        few = cnt < K
        hi = jnp.where(few, mid, hi)
        lo = jnp.where(few, lo, mid)
    mask = ub > hi[:, None]
    pos = jnp.cumsum(mask.astype(jnp.int32), axis=1) - 1
    slot = jnp.where(mask, pos, K)
    nidx = jnp.broadcast_to(jnp.arange(N, dtype=jnp.int32)[None, :, None], ub.shape)
    bidx = jnp.broadcast_to(jnp.arange(Bsz, dtype=jnp.int32)[None, None, :], ub.shape)
    iidx = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32)[:, None, None], ub.shape)
    idx = jnp.zeros((n, K + 1, Bsz), jnp.int32).at[iidx, slot, bidx].set(nidx)[:, :K]
    cnt = jnp.sum(mask, axis=1)
    valid = jnp.arange(K)[None, :, None] < cnt[:, None]
    hi = jnp.where(anyf, hi, -jnp.inf)
    return idx, valid, hi


def _take_maps(Yc, idx):
    """Yc (6, N, B) at per-grasp map indices idx (K, B) -> (6, K, B) (a flat gather)."""
    r, N, Bsz = Yc.shape
    K = idx.shape[0]
    fi = idx * Bsz + jnp.arange(Bsz, dtype=idx.dtype)[None]
    return Yc.reshape(r, N * Bsz)[:, fi.reshape(-1)].reshape(r, K, Bsz)


def _worst_points_pruned(f, mu, W, cfg, inf_maps, G, tabs, with_maps=False):
    """:func:`_worst_points` for kappa = inf: the exact maximum over the (fewer than) ``_TOPK``
    supports of largest upper bound per contact, certified when every other support's bound is
    below it; blocks where any grasp is not certified fall back to every support (so the result
    is always exact)."""
    Y, ok = inf_maps
    k = cfg.k
    N = ok.shape[0]
    K = min(_TOPK, N)
    ubs = []
    for i in range(k):
        q0, rho, sn = tabs[i]
        x = f[3 * i][None] + q0[0]
        y = f[3 * i + 1][None] + q0[1]
        ub = (jnp.sqrt(x * x + y * y) + rho - mu[i][None] * (f[3 * i + 2][None] + q0[2])
              + mu[i][None] * sn)
        if cfg.normal_rows:
            ub = jnp.maximum(ub, -(f[3 * i + 2][None] + q0[2]) + sn)
        ubs.append(jnp.where(ok, ub, -jnp.inf))
    idx, valid, hi = _select_above(jnp.stack(ubs), K)
    sub_Y = [_take_maps(Y[3 * i + c], idx[i]) for i in range(k) for c in range(3)]
    okk = jnp.stack([_take_maps(ok[None], idx[i])[0] for i in range(k)]) & valid
    val, x, y = _worst_points_vec(f, mu, W, cfg, sub_Y, okk)
    certified = jnp.all(hi <= val, axis=0)  # (B,)

    def full(_):
        return _worst_points(f, mu, W, cfg, inf_maps, G, unloaded=False)

    val, x, y = jax.lax.cond(jnp.all(certified), lambda _: (val, x, y), full, None)
    val, x, y = _with_unloaded(val, x, y, f, mu, cfg)
    if with_maps:
        return (val, x, y), (sub_Y, okk)
    return val, x, y


def _worst_points_vec(f, mu, W, cfg, sub_Y, okk):
    """Exact worst points when contact i has its own maps sub_Y[3 i + c] (6, K, B), okk[i]:
    every vertex of W against every selected map at once (arrays (n_v, K, B), no loop). A box's
    64 vertices as 8 x 8 sums of half-sign patterns (3 + 3 entries of w: 2x fewer flops than
    6 per vertex); the maximiser by a min-index mask (XLA:CPU's arg-max reduction and
    take_along_axis ran ~1.2x slower)."""
    k = cfg.k
    vals, xs, ys = [], [], []
    if cfg.wkind == "box":
        cW, rW = W
        half = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))  # (8, 3)
    else:
        V = W
    for i in range(k):
        q = []
        for c in range(3):
            Yc = sub_Y[3 * i + c]  # (6, K, B)
            if cfg.wkind == "box":
                lin = sum(cW[j] * Yc[j] for j in range(6))  # (K, B)
                u = [rW[j] * Yc[j] for j in range(6)]
                hi_ = jnp.stack([lin + sum(float(sg[t]) * u[t] for t in range(3)) for sg in half])
                lo_ = jnp.stack([sum(float(sg[t]) * u[3 + t] for t in range(3)) for sg in half])
                # vertex a * 8 + b: signs of w_0..2 from a, of w_3..5 from b (product order)
                acc = (hi_[:, None] + lo_[None, :]).reshape((64,) + lin.shape)
            else:
                acc = sum(V[:, j, None, None] * Yc[j][None] for j in range(6))
            q.append(-acc)  # (n_v, K, B): b_c at every vertex and map
        x = f[3 * i][None, None] + q[0]
        y = f[3 * i + 1][None, None] + q[1]
        z = f[3 * i + 2][None, None] + q[2]
        sq = x * x + y * y
        pos = sq > 0
        v = jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0) - mu[i][None, None] * z
        if cfg.normal_rows:
            v = jnp.maximum(v, -z)
        v = jnp.where(okk[i][None], v, -jnp.inf)
        nv_, K_, B_ = v.shape
        vf = v.reshape(nv_ * K_, B_)
        vm = jnp.max(vf, axis=0)
        io = jnp.arange(nv_ * K_, dtype=jnp.int32)[:, None]
        hit = io == jnp.min(jnp.where(vf == vm[None], io, nv_ * K_), axis=0)[None]
        vals.append(vm)
        xs.append(jnp.sum(jnp.where(hit, x.reshape(nv_ * K_, B_), 0.0), axis=0))
        ys.append(jnp.sum(jnp.where(hit, y.reshape(nv_ * K_, B_), 0.0), axis=0))
    return jnp.stack(vals), jnp.stack(xs), jnp.stack(ys)


def _with_unloaded(val, x, y, f, mu, cfg):
    if not cfg.include_unloaded:
        return val, x, y
    f1, f2, fn_ = f[0::3], f[1::3], f[2::3]
    sq = f1 * f1 + f2 * f2
    pos = sq > 0
    v0 = jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0) - mu * fn_
    if cfg.normal_rows:
        v0 = jnp.maximum(v0, -fn_)
    better = v0 > val
    return (jnp.where(better, v0, val), jnp.where(better, f1, x), jnp.where(better, f2, y))


def _cut_offsets_sub(d1, d2, mu, W, cfg, sub):
    """:func:`_cut_offsets` over per-contact subsets of the maps (sub_Y, okk as selected by
    :func:`_worst_points_pruned`): a maximum over fewer bound points, so a weaker but valid cut
    (the cutting-plane LP stays an outer approximation; exactness comes from the check)."""
    sub_Y, okk = sub
    k, nc = d1.shape[0], d1.shape[1]
    cols = []
    for i in range(k):
        maps = [_prep_maps([sub_Y[3 * i + c][q] for q in range(6)], W, cfg.wkind)
                for c in range(3)]
        for j in range(nc):
            h = _h_cuts(maps, d1[i, j][None], d2[i, j][None], mu[i][None], cfg)
            cols.append(jnp.max(jnp.where(okk[i], h, -jnp.inf), axis=0))
    c = jnp.stack(cols).reshape(d1.shape)
    if cfg.include_unloaded:
        c = jnp.maximum(c, 0.0)
    return jnp.where(jnp.isfinite(c), c, 0.0)


def _cut_offsets(d1, d2, mu, W, cfg, inf_maps, G):
    """c (k, n, B): offsets of the cuts mu f_n - d1 f_t1 - d2 f_t2 >= c, n per contact
    (d1, d2 (k, n, B) unit tangential directions); one pass over the bound maps."""
    k, nc = d1.shape[0], d1.shape[1]

    def fun(cmax, P, ok):
        cols = []
        for i in range(k):
            maps = [_prep_maps(P[3 * i + c], W, cfg.wkind) for c in range(3)]
            for j in range(nc):
                h = _h_cuts(maps, d1[i, j][None], d2[i, j][None], mu[i][None], cfg)
                cols.append(jnp.max(jnp.where(ok, h, -jnp.inf), axis=0))
        return jnp.maximum(cmax, jnp.stack(cols).reshape(cmax.shape))

    c = _map_pass(fun, jnp.full(d1.shape, -jnp.inf, d1.dtype), G, cfg, inf_maps)
    if cfg.include_unloaded:
        c = jnp.maximum(c, 0.0)
    return jnp.where(jnp.isfinite(c), c, 0.0)


@jax.custom_jvp
def _not_differentiable(x):
    return x


@_not_differentiable.defjvp
def _not_differentiable_jvp(primals, tangents):
    raise ValueError(
        "cone: the exact-cone (cutting-plane) preload is not differentiable in this kernel (its "
        "cuts come from a loop); differentiate cone='pyramid', or the final LP at fixed cuts")


def _cut_step(fz, ok, val, x, y, mu, scale, rnd, cfg, val_up=None):
    """One round's decisions from the LP point fz (D, B) and the worst points (val, x, y) (k, B).

    ``val_up`` (k, B): an upper bound on the worst violations where ``val`` is only a lower bound
    (a screened check that did not certify its maximum), default ``val``: t and vmax are taken
    from it (so (1 + t) f0 stays feasible), the cuts from (val, x, y) (violated bound points).

    Returns (t, conv, stop, need, d1, d2, vmax): the inner-point factor t (B,) (``(1 + t) f0`` is
    feasible), converged / stopped flags (B,), which contacts get cuts (k, B), the cut
    directions (k, cuts, B) and the scaled worst violation (B,). ``rnd``: the round, () or (B,).
    """
    R, nc = cfg.max_rounds, cfg.cuts
    eps = float(jnp.finfo(fz.dtype).eps)
    up = val if val_up is None else val_up
    vmax = jnp.max(up, axis=0) / scale
    # inner point (1 + t) f0: t = max_i v_i / s_i over the violated contacts
    f1, f2, fn_ = fz[0::3], fz[1::3], fz[2::3]
    s0 = mu * fn_ - jnp.sqrt(f1 * f1 + f2 * f2)
    if cfg.normal_rows:
        s0 = jnp.minimum(s0, fn_)
    vpos = up > 0
    spos = s0 > 0
    ti = jnp.where(vpos, jnp.where(spos, up / jnp.where(spos, s0, 1.0), jnp.inf), 0.0)
    t = jnp.max(ti, axis=0)
    t = jnp.where(jnp.isfinite(t), t * (1.0 + 1e3 * eps) + 1e2 * eps * (t > 0), t)
    conv = ok & (t <= cfg.cut_tol)
    stop = conv | ~ok | (rnd >= R)
    need = (val / scale[None] > 1e2 * eps) & ~stop[None]  # (k, B)
    nrm = jnp.sqrt(x * x + y * y)
    pos = nrm > 0
    phi = jnp.arctan2(jnp.where(pos, y, 0.0), jnp.where(pos, x, 1.0))
    # the cone's circle (radius nrm - v) seen from the worst point: half-angle acos(1 - v/nrm)
    rel = jnp.clip(jnp.where(pos, val / jnp.where(pos, nrm, 1.0), 0.0), 0.0, 1.0)
    delta = 0.5 * jnp.arccos(1.0 - rel)
    offs = [0.0, 1.0, -1.0, 2.0, -2.0][:nc]
    ang = jnp.stack([phi + o * delta for o in offs], axis=1)  # (k, nc, B)
    d1 = jax.lax.stop_gradient(jnp.cos(ang))
    d2 = jax.lax.stop_gradient(jnp.sin(ang))
    return t, conv, stop, need, d1, d2, vmax


def _advance(st, sol, Binv, f, ok, step, cn, cfg):
    """The cutting-plane state after a round: the new cuts in this round's slots of the
    contacts that need them, the LP basis for the warm start, and the record (f, gap, ...) of
    the grasps that stop now; grasps already done keep theirs. ``st["rnd"]``: () or (B,)."""
    t, conv, stop, need, d1, d2, vmax = step
    k, R, nc = cfg.k, cfg.max_rounds, cfg.cuts
    Bsz = f.shape[-1]
    per_c = R * nc
    n_slots = k * per_c
    slot_round = jnp.asarray((np.arange(n_slots) % per_c) // nc)[:, None]
    rnd = jnp.reshape(jnp.minimum(st["rnd"], R - 1), (1, -1))
    rep = lambda a: a.reshape(k, 1, nc, Bsz).repeat(R, axis=1).reshape(n_slots, Bsz)  # noqa: E731
    put = ((slot_round == rnd) & jnp.repeat(need, per_c, axis=0) & ~st["done"][None])
    keep = st["done"]
    fin = jnp.where(ok[None], (1.0 + jnp.where(jnp.isfinite(t), t, 0.0))[None] * f, jnp.nan)
    return dict(
        st,
        d1=jnp.where(put, rep(d1), st["d1"]), d2=jnp.where(put, rep(d2), st["d2"]),
        c=jnp.where(put, rep(cn), st["c"]), live=jnp.where(put, 1.0, st["live"]),
        basis=jnp.where(keep[None], st["basis"], sol.basis),
        Binv=jnp.where(keep[None, None], st["Binv"], Binv),
        warm=jnp.where(keep, st["warm"], ok),
        done=keep | stop, conv=jnp.where(keep, st["conv"], conv),
        lpst=jnp.where(keep, st["lpst"], sol.status),
        f=jnp.where(keep[None], st["f"], fin),
        gap=jnp.where(keep, st["gap"], t),
        viol=jnp.where(keep, st["viol"], jnp.where(ok, vmax, jnp.inf)),
        rounds=jnp.where(keep, st["rounds"], st["rnd"]), rnd=st["rnd"] + 1,
    )


def _solve_block_exact(P, F, mu, W, cfg):
    """Exact Coulomb cones by cutting planes, one block batch-last.

    Start: the circumscribed p-pyramid (tangent planes of the cones; an outer approximation, so
    every LP value is a lower bound LB on the exact minimum). Each round solves the LP (dual
    simplex warm-started from the previous round's optimal basis: the old basis stays dual
    feasible when rows are added), finds per contact the bound point whose cone violation
    v_i = ||f_t + b_t|| - mu (f_n + b_n) is largest (exactly, over all maps and vertices of W),
    and adds ``cfg.cuts`` robust tangent planes of that contact's cone: at the angle of the worst
    point and at +-delta around it (delta = half the angle under which the cone's circle is seen
    from the worst point), each with its robust offset.

    Exact stopping test and inner point: with s_i = mu f_n - ||f_t|| (and f_n where mu may be 0)
    the slack of f0 alone, (1 + t) f0 with t = max_i v_i / s_i is feasible for every bound point
    (the cone is convex and closed under addition: (1 + t) f0 + b = (f0 + b) + t f0) and still an
    equilibrium. So LB <= exact minimum <= (1 + t) LB; a grasp stops when t <= ``cut_tol`` and
    returns (1 + t) f0, a feasible preload within the relative gap t of the optimum.
    ``NOT_CONVERGED`` after ``max_rounds`` rounds. (:func:`spatial_preload_batch` runs kappa = inf
    through :func:`_solve_pool_exact`, the same rounds as a work queue; this lockstep form is the
    finite-kappa kernel.)
    """
    k, R, nc = cfg.k, cfg.max_rounds, cfg.cuts
    P, F, mu = (_not_differentiable(x) for x in (P, F, mu))
    G = _grasp_matrix_soa(P, F)
    dtype = G.dtype
    Bsz = G.shape[-1]
    D = 3 * k
    owner, a1, a2, an = _pyramid_coeffs(cfg, mu, inscribed=False)
    c0, rank_ok, inf_maps = _offsets(G, mu, W, cfg, inscribed=False)
    E = _null_basis_soa(G)
    tabs = _screen_tables(inf_maps, W, cfg) if inf_maps is not None else None
    scale = jnp.maximum(jnp.max(jnp.abs(c0), axis=0), jnp.finfo(dtype).tiny)  # (B,) [N]
    m = E.shape[1]
    per_c = R * nc  # slots per contact: round r, cut j at r * nc + j
    n_slots = k * per_c
    owner_all = np.concatenate([owner, np.repeat(np.arange(k), per_c)])
    n_var = m + (1 if cfg.objective == "max" else 0)

    def lp(cd1, cd2, cc, live, warm):
        # cut slots: rows mu f_n - d1 f_t1 - d2 f_t2 >= c; dead slots are the zero row 0 >= -1
        a1s = list(a1) + [-cd1[s] * live[s] for s in range(n_slots)]
        a2s = list(a2) + [-cd2[s] * live[s] for s in range(n_slots)]
        ans = jnp.concatenate([an, mu[owner_all[len(owner):]] * live])
        cs = jnp.concatenate([c0, jnp.where(live > 0, cc, -1.0)])
        cobj, A, b = _lp_rows(E, cfg, owner_all, a1s, a2s, ans, cs)
        sol, Binv = _solve_lp(cobj, A, b, warm=warm)
        f = jnp.sum(E * sol.x[:m][None], axis=1)
        return sol, Binv, f

    def worst(fz):
        if inf_maps is not None:
            return _worst_points_pruned(fz, mu, W, cfg, inf_maps, G, tabs, with_maps=True)
        return _worst_points(fz, mu, W, cfg, inf_maps, G), None

    def cond(st):
        return (st["rnd"] <= R) & jnp.any(~st["done"])

    def body(st):
        sol, Binv, f = lp(st["d1"], st["d2"], st["c"], st["live"],
                          (st["basis"], st["Binv"], st["warm"]))
        ok = sol.status == OPTIMAL
        fz = jnp.where(ok[None], f, 0.0)
        (val, x, y), sub = worst(fz)  # (k, B)
        t, conv, stop, need, d1, d2, vmax = _cut_step(fz, ok, val, x, y, mu, scale, st["rnd"],
                                                       cfg)
        if sub is not None and cfg.sub_cuts:
            cn = _cut_offsets_sub(d1, d2, mu, W, cfg, sub)  # (k, nc, B)
        else:
            cn = _cut_offsets(d1, d2, mu, W, cfg, inf_maps, G)
        return _advance(st, sol, Binv, f, ok, (t, conv, stop, need, d1, d2, vmax), cn, cfg)

    z = jnp.zeros((n_slots, Bsz), dtype)
    st0 = dict(d1=z, d2=z, c=z, live=z,
               basis=jnp.zeros((n_var, Bsz), jnp.int32),
               Binv=jnp.zeros((n_var, n_var, Bsz), dtype), warm=jnp.zeros(Bsz, bool),
               done=~rank_ok, conv=jnp.zeros(Bsz, bool),
               lpst=jnp.full(Bsz, NOT_CONVERGED, jnp.int32),
               f=jnp.full((D, Bsz), jnp.nan, dtype), gap=jnp.full(Bsz, jnp.inf, dtype),
               viol=jnp.full(Bsz, jnp.inf, dtype), rounds=jnp.zeros(Bsz, jnp.int32),
               rnd=jnp.zeros((), jnp.int32))
    st = jax.lax.while_loop(cond, body, st0)
    return _exact_result(st, rank_ok, cfg)


def _exact_result(rec, rank_ok, cfg):
    """The kernel's outputs (value, feasible, f (B, D), status, violation, rounds, gap) from a
    cutting-plane record (f, lpst, conv, gap, viol, rounds; batch last)."""
    f = rec["f"]
    status = jnp.where(rec["lpst"] == OPTIMAL,
                       jnp.where(rec["conv"], OPTIMAL, NOT_CONVERGED), rec["lpst"])
    status = jnp.where(~rank_ok, RANK_DEFICIENT, status).astype(jnp.int32)
    feasible = status == OPTIMAL
    fn = f[2::3]
    value = jnp.max(fn, axis=0) if cfg.objective == "max" else jnp.sum(fn, axis=0)
    value = jnp.where(feasible, value, jnp.where(status == INFEASIBLE, jnp.inf, jnp.nan))
    f = jnp.where(feasible[None], f, jnp.nan)
    gap = jnp.where(feasible, rec["gap"], jnp.nan)
    return value, feasible, f.T, status, rec["viol"], rec["rounds"], gap


_POOL = 256  # kappa = inf exact cones: grasps per work queue (their preload-free data is kept)
_POOL_BYTES = 192 << 20  # and at most this much of maps and tables per queue (k = 4: 0.7 MB/grasp)


def _setup_exact_inf(P, F, mu, W, cfg):
    """The preload-independent data of one block of grasps (batch-last), kappa = inf exact cones:
    the circumscribed-pyramid offsets c0, rank flag, null basis E, load scale, the support maps
    Y and validity ok, and the screening tables T (k, 5, N, B) (per contact and support: q0 (3
    coordinates), rho, s of :func:`_screen_tables`; rho = -inf where the support is singular)."""
    G = _grasp_matrix_soa(P, F)
    dtype = G.dtype
    c0, rank_ok, (Y, ok) = _offsets(G, mu, W, cfg, inscribed=False)
    E = _null_basis_soa(G)
    scale = jnp.maximum(jnp.max(jnp.abs(c0), axis=0), jnp.finfo(dtype).tiny)  # (B,) [N]
    tabs = _screen_tables((Y, ok), W, cfg)
    T = jnp.stack([jnp.stack([q0[0], q0[1], q0[2], jnp.where(ok, rho, -jnp.inf), sn])
                   for q0, rho, sn in tabs])  # (k, 5, N, B)
    return dict(c0=c0, rank_ok=rank_ok, E=E, scale=scale, Y=Y, ok=ok, T=T)


def _solve_pool_exact(P, F, mu, W, cfg):
    """Exact Coulomb cones at kappa = inf for a pool of nb blocks: P (nb, k, 3, S), F (nb, k, 3,
    3, S), mu (nb, k, S) (S = ``cfg.block``), returning per grasp (nb * S, ...) what
    :func:`_solve_block_exact` returns (the same cutting planes, stop rule and inner point).

    The preload-independent data of every grasp is computed first, block by block. Then a work
    queue: S slots each hold one grasp's cutting-plane state; every step runs one round for all
    slots, and a slot whose grasp has stopped takes the next grasp of the pool (cold LP, no
    cuts). A block no longer runs as many rounds as its slowest grasp: the steps are about the
    sum over grasps of (rounds + 1) / S plus the last grasps' tail.

    The check of a round: the exact worst points over the ``_TOPK`` supports of largest
    screening bound per contact. Where that maximum is not certified (some other support's bound
    is above it) the round still cuts at the violated point it found, with t taken from the upper
    bound max(maximum, largest other bound), so the returned (1 + t) f0 stays feasible; only a
    grasp that would stall (no violated point found, not stopped) or whose lower bound says
    "converged" gets a 4x wider screen, and the check over every support if that does not decide
    either. Slots without an LP optimum are not checked (they stop).
    """
    k, R = cfg.k, cfg.max_rounds
    P, F, mu = (_not_differentiable(x) for x in (P, F, mu))
    nb, S = P.shape[0], P.shape[-1]
    Bp = nb * S
    D = 3 * k
    dtype = P.dtype
    pre = jax.lax.map(lambda a: _setup_exact_inf(*a, W, cfg), (P, F, mu))

    def lanes(x):  # (nb, ..., S) -> (..., Bp), grasp g = b S + l
        return jnp.moveaxis(x, 0, -2).reshape(x.shape[1:-1] + (Bp,))

    c0p, rankp, Ep, scp = (lanes(pre[n]) for n in ("c0", "rank_ok", "E", "scale"))
    mup = lanes(mu)
    # grasp-major (Bp, k, 5, N): one transpose of the pool (per block, or fused into the
    # block's store, it took ~1/3 of the preload-free part)
    Tp = jnp.moveaxis(pre["T"], -1, 1).reshape((Bp,) + pre["T"].shape[1:-1])
    Yp = [y.reshape(-1) for y in pre["Y"]]  # flat (nb, 6, N, S)
    okp = pre["ok"].reshape(-1)  # flat (nb, N, S)
    N = pre["ok"].shape[1]
    K, K2 = min(_TOPK, N), min(4 * _TOPK, N)
    owner, a1, a2, _ = _pyramid_coeffs(cfg, mup[:, :1], inscribed=False)
    nc = cfg.cuts
    per_c = R * nc
    n_slots = k * per_c
    owner_all = np.concatenate([owner, np.repeat(np.arange(k), per_c)])
    m = Ep.shape[1]
    n_var = m + (1 if cfg.objective == "max" else 0)
    q6 = jnp.arange(6)[:, None, None]

    def take_Y(d, idx, g):  # maps of coordinate d at supports idx (K, S) of grasps g -> (6, K, S)
        base = (g // S) * (6 * N * S) + g % S
        return Yp[d][base[None, None] + (q6 * N + idx[None]) * S]

    def take_ok(idx, g):
        return okp[((g // S) * (N * S) + g % S)[None] + idx * S]

    def bounds(fz, mu_s, g):
        """The screening bounds (k, N, S) of every support's worst violation."""
        T = Tp[g]  # (S, k, 5, N): one contiguous row per grasp
        ubs = []
        for i in range(k):
            x = fz[3 * i][:, None] + T[:, i, 0]
            y = fz[3 * i + 1][:, None] + T[:, i, 1]
            z = fz[3 * i + 2][:, None] + T[:, i, 2]
            mi = mu_s[i][:, None]
            ub = jnp.sqrt(x * x + y * y) + T[:, i, 3] - mi * z + mi * T[:, i, 4]
            if cfg.normal_rows:  # rho = -inf marks a singular support
                ub = jnp.where(T[:, i, 3] > -jnp.inf, jnp.maximum(ub, -z + T[:, i, 4]), -jnp.inf)
            ubs.append(ub)
        return jnp.moveaxis(jnp.stack(ubs), 1, -1)

    def check(fz, mu_s, g, ub, K):
        """Screened worst points over the K supports of largest bound per contact: (val, x, y)
        (a lower bound, exact where ``cert``), an upper bound ``up`` on the worst violation
        (k, S), cert (S,), the maps."""
        # 20 bisection steps (not 40): a threshold a little above the K-th largest bound only
        # leaves a grasp uncertified when that bound is within 1e-6 of the range of the maximum
        idx, valid, hi = _select_above(ub, K, iters=20)
        sub_Y = [take_Y(3 * i + c, idx[i], g) for i in range(k) for c in range(3)]
        val, x, y = _worst_points_vec(fz, mu_s, W, cfg, sub_Y, valid)
        cert = hi <= val
        up = jnp.where(cert, val, hi)
        val, x, y = _with_unloaded(val, x, y, fz, mu_s, cfg)
        return val, x, y, jnp.maximum(up, val), jnp.all(cert, axis=0), (sub_Y, valid)

    def full(fz, mu_s, g):
        every = jnp.broadcast_to(jnp.arange(N)[:, None], (N, S))
        maps = ([take_Y(d, every, g) for d in range(D)], take_ok(every, g))
        val, x, y = _worst_points(fz, mu_s, W, cfg, maps, jnp.zeros((6, D, 1), dtype),
                                  unloaded=False)
        return _with_unloaded(val, x, y, fz, mu_s, cfg)

    def fresh(st, load, g_new):
        """Slots where ``load``: reset for grasp g_new (no cuts, cold LP)."""
        def rs(a, v):
            ld = load.reshape((1,) * (a.ndim - 1) + (S,))
            return jnp.where(ld, v, a)
        return dict(
            st, d1=rs(st["d1"], 0.0), d2=rs(st["d2"], 0.0), c=rs(st["c"], 0.0),
            live=rs(st["live"], 0.0), basis=rs(st["basis"], 0), Binv=rs(st["Binv"], 0.0),
            warm=rs(st["warm"], False), done=rs(st["done"], ~rankp[jnp.minimum(g_new, Bp - 1)]),
            conv=rs(st["conv"], False), lpst=rs(st["lpst"], NOT_CONVERGED),
            f=rs(st["f"], jnp.nan), gap=rs(st["gap"], jnp.inf), viol=rs(st["viol"], jnp.inf),
            rounds=rs(st["rounds"], 0), rnd=rs(st["rnd"], 0), g=rs(st["g"], g_new))

    rec_keys = ("f", "conv", "lpst", "gap", "viol", "rounds")

    def write(out, st):  # every slot's record at its grasp (row Bp: the idle slots' dummy)
        return {n: out[n].at[..., st["g"]].set(st[n]) for n in rec_keys}

    def cond(carry):
        st, _ = carry
        return jnp.any(~st["done"]) | (st["head"] < Bp)

    def body(carry):
        st, out = carry
        g = jnp.minimum(st["g"], Bp - 1)
        mu_s, c0_s, E_s, sc = mup[:, g], c0p[:, g], Ep[:, :, g], scp[g]
        active = ~st["done"]
        _, _, _, an = _pyramid_coeffs(cfg, mu_s, inscribed=False)
        live = st["live"]
        a1s = list(a1) + [-st["d1"][s] * live[s] for s in range(n_slots)]
        a2s = list(a2) + [-st["d2"][s] * live[s] for s in range(n_slots)]
        ans = jnp.concatenate([an, mu_s[owner_all[len(owner):]] * live])
        cs = jnp.concatenate([c0_s, jnp.where(live > 0, st["c"], -1.0)])
        cobj, A, b = _lp_rows(E_s, cfg, owner_all, a1s, a2s, ans, cs)
        sol, Binv = _solve_lp(cobj, A, b, warm=(st["basis"], st["Binv"], st["warm"]),
                              active=active)
        f = jnp.sum(E_s * sol.x[:m][None], axis=1)
        ok = sol.status == OPTIMAL
        fz = jnp.where(ok[None], f, 0.0)
        ub = bounds(fz, mu_s, g)
        rnd = st["rnd"]
        val, x, y, up, cert, sub = check(fz, mu_s, g, ub, K)
        step = _cut_step(fz, ok, val, x, y, mu_s, sc, rnd, cfg, val_up=up)

        def stalls(val, x, y, step, cert):
            # an uncertified screen is enough while it finds a violated bound point (a valid
            # cut; t from the upper bound keeps (1 + t) f0 feasible) and its lower bound does
            # not say "converged"; otherwise (no cut and not stopped, or maybe converged) the
            # grasp needs a wider check this round
            low = _cut_step(fz, ok, val, x, y, mu_s, sc, rnd, cfg)[1]
            return active & ~cert & ((~step[2] & ~jnp.any(step[3], axis=0)) | (low & ~step[1]))

        def wider(_):
            # 4 K supports per contact, then (rarely) every support
            val, x, y, up, cert, sub = check(fz, mu_s, g, ub, K2)
            step = _cut_step(fz, ok, val, x, y, mu_s, sc, rnd, cfg, val_up=up)

            def every(_):
                val, x, y = full(fz, mu_s, g)
                return (val, x, y), _cut_step(fz, ok, val, x, y, mu_s, sc, rnd, cfg)

            (val, x, y), step = jax.lax.cond(jnp.any(stalls(val, x, y, step, cert)), every,
                                             lambda _: ((val, x, y), step), None)
            return step, _cut_offsets_sub(step[4], step[5], mu_s, W, cfg, sub)

        def screened(_):
            return step, _cut_offsets_sub(step[4], step[5], mu_s, W, cfg, sub)

        step, cn = jax.lax.cond(jnp.any(stalls(val, x, y, step, cert)), wider, screened, None)
        st = _advance(st, sol, Binv, f, ok, step, cn, cfg)
        out = write(out, st)
        # refill: the stopped slots take the next grasps of the queue, in slot order
        free = st["done"]
        ng = (st["head"] + jnp.cumsum(free.astype(jnp.int32)) - 1).astype(jnp.int32)
        load = free & (ng < Bp)
        st = fresh(st, load, ng)
        st["g"] = jnp.where(free & ~load, Bp, st["g"])
        st["head"] = st["head"] + jnp.sum(load.astype(jnp.int32)).astype(jnp.int32)
        return st, out

    z = jnp.zeros((n_slots, S), dtype)
    g0 = jnp.arange(S, dtype=jnp.int32)
    st0 = dict(d1=z, d2=z, c=z, live=z, basis=jnp.zeros((n_var, S), jnp.int32),
               Binv=jnp.zeros((n_var, n_var, S), dtype), warm=jnp.zeros(S, bool),
               done=~rankp[g0], conv=jnp.zeros(S, bool),
               lpst=jnp.full(S, NOT_CONVERGED, jnp.int32), f=jnp.full((D, S), jnp.nan, dtype),
               gap=jnp.full(S, jnp.inf, dtype), viol=jnp.full(S, jnp.inf, dtype),
               rounds=jnp.zeros(S, jnp.int32), rnd=jnp.zeros(S, jnp.int32), g=g0,
               head=jnp.asarray(S, jnp.int32))
    out0 = {n: jnp.zeros(st0[n].shape[:-1] + (Bp + 1,), st0[n].dtype) for n in rec_keys}
    out0 = write(out0, st0)  # the records of grasps that never run a round (rank deficient)
    st, out = jax.lax.while_loop(cond, body, (st0, out0))
    out = write(out, st)
    out = {n: v[..., :Bp] for n, v in out.items()}
    return _exact_result(out, rankp, cfg)


def _batch(points, frames, mu, W, cfg):
    B = points.shape[0]
    nb = -(-B // cfg.block)
    pool = cfg.cone == "exact" and not cfg.finite
    if pool:  # work queues of npb blocks (balanced), their maps and tables <= _POOL_BYTES
        N = math.comb(3 * cfg.k, 6)
        per_grasp = (3 * cfg.k * 6 + 5 * cfg.k) * N * points.dtype.itemsize
        per_pool = min(_POOL, _POOL_BYTES // per_grasp) // cfg.block
        n_pools = -(-nb // max(1, per_pool))
        npb = -(-nb // n_pools)
        nb = n_pools * npb
    pad = nb * cfg.block - B

    def blocked(x):
        if pad:
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])])
        x = x.reshape((nb, cfg.block) + x.shape[1:])
        x = jnp.moveaxis(x, 1, -1)  # batch last inside each block
        return x.reshape((n_pools, npb) + x.shape[1:]) if pool else x

    def run(blk):
        P, F, m_ = blk
        if pool:
            return _solve_pool_exact(P, F, m_, W, cfg)
        if cfg.cone == "exact":
            return _solve_block_exact(P, F, m_, W, cfg)
        return _solve_block(P, F, m_, W, cfg)

    # a barrier: inside a caller's jit (synthesis builds the contacts from surface parameters in
    # the same executable) XLA otherwise fuses the producers of the points and frames into every
    # use inside the kernel's loops; measured 6x slower to compile and 9x slower to run
    ins = jax.lax.optimization_barrier((blocked(points), blocked(frames), blocked(mu)))
    out = jax.lax.map(run, ins)
    return tuple(o.reshape((nb * cfg.block,) + o.shape[2:])[:B] for o in out)


# cfg is a pytree: its static fields are the cache key, a finite kappa is traced data
_batch_jit = soa_jit(_batch)
# inside a user's jit / grad the compiler options cannot be set (they are top-level only)
_batch_nested = jax.jit(_batch)


# =============================================================================== entry point
def _default_frames(normals):
    """Contact frames by the rule of :meth:`robustgrasp.Contacts.spatial` (batched)."""
    axis = jnp.argmin(jnp.abs(normals) + jnp.array([0.0, 1e-9, 2e-9], normals.dtype), axis=-1)
    ref = jax.nn.one_hot(axis, 3, dtype=normals.dtype)
    t1 = ref - jnp.sum(ref * normals, -1, keepdims=True) * normals
    t1 = t1 / jnp.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = jnp.cross(normals, t1)
    return jnp.stack([t1, t2, normals], axis=-1)


def _concrete(x):
    try:
        return np.asarray(x)
    except (TypeError, jax.errors.TracerArrayConversionError,
            jax.errors.ConcretizationTypeError):
        return None


def spatial_preload_batch(
    points,
    normals=None,
    frames=None,
    mu=0.5,
    wrenches: WrenchSet | None = None,
    stiffness_ratio=math.inf,
    objective="sum",
    cone="pyramid",
    facets=None,
    include_unloaded=True,
    *,
    block=None,
    chunk=None,
    cut_tol=None,
    max_rounds=None,
    cuts=3,
) -> SpatialPreload:
    """The exact minimal robust preload of B spatial grasps with point contacts (Lemma 5.1, exact).

    min objective(f0) s.t. G-bar f0 = 0 and f0 + b in FC for every bound point b of every wrench
    in W (see the module docstring for the bound maps, cones and support functions).

    Args:
        points: (B, k, 3) contact points in the object frame [m], k >= 3.
        normals: (B, k, 3) inward normals; used for the frames when ``frames`` is None.
        frames: (B, k, 3, 3) contact frames, columns (t1, t2, n), right-handed (the axes of the
            per-coordinate stiffnesses); default: the rule of ``Contacts.spatial``.
        mu: friction coefficients, scalar, (k,) or (B, k), >= 0.
        wrenches: W, a 6-dimensional :class:`robustgrasp.WrenchSet` (a box given by
            ``WrenchSet.box`` is recognised and its support function used in closed form).
        stiffness_ratio: kappa >= 1; math.inf is the paper's bound. A finite value is data (one
            compilation for every finite kappa); only whether it is finite is static.
        objective: ``"sum"`` or ``"max"`` of the normal preloads [N].
        cone: ``"pyramid"`` (inscribed ``facets``-pyramid, an LP) or ``"exact"`` (Coulomb cones by
            cutting planes until a feasible preload within the relative gap ``cut_tol`` of the
            exact minimum is found; ``NOT_CONVERGED`` after ``max_rounds`` rounds).
        facets: pyramid facets p >= 3 (default 8; for ``"exact"``: the initial circumscribed
            pyramid, default 16).
        include_unloaded: also require f0 alone in the cones.
        block: grasps per batch-last block (static; default: ~16k support-grasps per block for
            kappa = inf, 32 (D >= 12) or 64 grasps for finite kappa).
        chunk: log2 of the corners per step (finite kappa; default 7 for D >= 12, else 6).
        cut_tol: exact cones: the relative optimality gap at which a grasp stops (default 1e-6
            float64, 1e-3 float32); the answer is feasible and at most (1 + gap) x the minimum.
        max_rounds: cutting-plane rounds at most (default 12).
        cuts: cutting planes added per violated contact and round (1 to 5, default 3).

    Returns:
        :class:`SpatialPreload`.

    Raises:
        ValueError: for shapes, options or a wrench set that do not fit.
    """
    _check_concrete_ratio(stiffness_ratio)
    pts, frm, mu_a, Wd, cfg = _prepare(points, normals, frames, mu, wrenches, stiffness_ratio,
                                       objective, cone, facets, include_unloaded, block, chunk,
                                       cut_tol, max_rounds, cuts)
    fn = _batch_nested if is_traced(pts, frm, mu_a, Wd, cfg) else _batch_jit
    value, feasible, forces, status, viol, rounds, gap = fn(pts, frm, mu_a, Wd, cfg)
    return SpatialPreload(value=value, feasible=feasible, forces=forces, status=status,
                          violation=viol, rounds=rounds, gap=gap)


def _check_concrete_ratio(stiffness_ratio):
    """The public entry points validate kappa as a number (>= 1, not NaN) before any trace; a
    traced ratio is accepted only from the library's own batched paths, already validated."""
    if is_traced(stiffness_ratio):
        raise ValueError("stiffness_ratio: must be a concrete Python number >= 1 or math.inf "
                         "(a finite value is passed to the compiled kernels as data)")


def _prepare(points, normals, frames, mu, wrenches, stiffness_ratio, objective, cone, facets,
             include_unloaded, block, chunk, cut_tol, max_rounds, cuts=3):
    """Validate and normalise the arguments: (points, frames, mu (B, k), W data, cfg)."""
    if wrenches is None or not isinstance(wrenches, WrenchSet):
        raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got "
                         f"{type(wrenches).__name__}")
    if wrenches.dim != 6:
        raise ValueError(f"wrenches: spatial grasps need 6-dimensional wrenches, got dimension "
                         f"{wrenches.dim}")
    pts = jnp.asarray(points)
    if not jnp.issubdtype(pts.dtype, jnp.floating):
        pts = pts.astype(jnp.zeros(()).dtype)
    dtype = pts.dtype
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, k, 3), got {pts.shape}")
    B, k, _ = pts.shape
    if k < 3:
        raise ValueError(f"points: need k >= 3 contacts (the null space of G-bar is empty for "
                         f"k = 2), got k = {k}")
    if frames is None:
        if normals is None:
            raise ValueError("normals: give normals or frames")
        nrm = jnp.asarray(normals, dtype)
        if nrm.shape != pts.shape:
            raise ValueError(f"normals: expected shape {pts.shape}, got {nrm.shape}")
        nn = _concrete(nrm)
        if nn is not None and np.any(np.linalg.norm(nn, axis=-1) < 1e-12):
            raise ValueError("normals: a normal is zero")
        nrm = nrm / jnp.linalg.norm(nrm, axis=-1, keepdims=True)
        frm = _default_frames(nrm)
    else:
        frm = jnp.asarray(frames, dtype)
        if frm.shape != (B, k, 3, 3):
            raise ValueError(f"frames: expected shape {(B, k, 3, 3)}, got {frm.shape}")
        fc = _concrete(frm)
        if fc is not None:
            orth = np.einsum("bkji,bkjl->bkil", fc, fc) - np.eye(3)
            if not np.all(np.isfinite(fc)) or np.max(np.abs(orth)) > 1e-5:
                raise ValueError("frames: every frame must be a rotation matrix (orthonormal "
                                 "columns t1, t2, n)")
            if np.any(np.linalg.det(fc) < 0):
                raise ValueError("frames: every frame must be right-handed (det = +1)")
            if normals is not None:
                nn = np.asarray(normals, np.float64)
                nn = nn / np.linalg.norm(nn, axis=-1, keepdims=True)
                if np.max(np.abs(fc[..., :, 2] - nn)) > 1e-5:
                    raise ValueError("frames: the third column of each frame must be the normal")
    mu_a = jnp.asarray(mu, dtype)
    if mu_a.ndim == 0 or mu_a.shape == (k,) or mu_a.shape == (B, k):
        mu_a = jnp.broadcast_to(mu_a, (B, k))
    else:
        raise ValueError(f"mu: expected a scalar, ({k},) or ({B}, {k}), got {mu_a.shape}")
    mc = _concrete(mu_a)
    if mc is not None and (not np.all(np.isfinite(mc)) or np.any(mc < 0)):
        raise ValueError("mu: friction coefficients must be finite and >= 0")
    normal_rows = True if mc is None else bool(np.any(mc <= 0))
    if objective not in ("sum", "max"):
        raise ValueError(f"objective: expected 'sum' or 'max', got {objective!r}")
    if cone not in ("pyramid", "exact"):
        raise ValueError(f"cone: expected 'pyramid' or 'exact', got {cone!r}")
    if facets is None:
        facets = 16 if cone == "exact" else 8
    if max_rounds is None:
        max_rounds = 12
    if not (isinstance(max_rounds, int) and max_rounds >= 1):
        raise ValueError(f"max_rounds: expected an int >= 1, got {max_rounds!r}")
    if not (isinstance(cuts, int) and 1 <= cuts <= 5):
        raise ValueError(f"cuts: expected an int from 1 to 5, got {cuts!r}")
    if not (isinstance(facets, int) and facets >= 3):
        raise ValueError(f"facets: expected an int >= 3, got {facets!r}")
    if isinstance(stiffness_ratio, jax.Array) and is_traced(stiffness_ratio):
        # a finite ratio already validated and passed as data (robustgrasp._batched)
        if stiffness_ratio.shape != ():
            raise ValueError(f"stiffness_ratio: expected a scalar, got shape "
                             f"{stiffness_ratio.shape}")
        kappa, finite = stiffness_ratio, True
    else:
        try:
            kappa = float(stiffness_ratio)
        except (TypeError, ValueError, jax.errors.ConcretizationTypeError) as e:
            raise ValueError(f"stiffness_ratio: must be a number >= 1 or math.inf, got "
                             f"{stiffness_ratio!r}") from e
        if not kappa >= 1.0:
            raise ValueError(f"stiffness_ratio: must be >= 1 or math.inf, got {stiffness_ratio}")
        finite = not math.isinf(kappa)
    if not finite and np.dtype(dtype) != np.float64:
        # measured: float32 kappa = inf blocks came out OPTIMAL up to 98 % below the float64
        # optimum of the same (float32-rounded) grasps; finite kappa stays within ~3e-5
        raise ValueError("points: the kappa = inf kernel needs float64 (jax_enable_x64): in "
                         "float32 its bound maps are not accurate enough for an exact LP; "
                         "robustgrasp.min_preload_batch solves float32 grasps with the engine")
    D = 3 * k
    if finite and D > 20:
        raise ValueError(f"stiffness_ratio: a finite ratio enumerates 2^D corners; D = {D} is "
                         "too many")
    if cone == "exact" and not wrenches.is_polytope:
        raise ValueError("wrenches: the exact-cone convergence test enumerates the vertices of W; "
                         "an ellipsoid has none (use cone='pyramid', or a polytope)")
    wkind, Wd = wrench_data(wrenches, dtype)
    cfg = kernel_config(k, kappa, objective, cone, facets, include_unloaded, normal_rows, wkind,
                        B, dtype, block, chunk, cut_tol, max_rounds, cuts)
    return pts, frm, mu_a, Wd, cfg


def wrench_data(wrenches: WrenchSet, dtype):
    """(wkind, data) of W for the kernels: ``"box"`` (center, radius) when W's vertices are
    exactly an axis-aligned box (closed-form support function), else ``"polytope"`` (vertices)
    or ``"ellipsoid"`` (center, L). Needs a concrete W (a traced one counts as a polytope)."""
    box = box_of(wrenches)
    if box is not None:
        return "box", (jnp.asarray(box[0], dtype), jnp.asarray(box[1], dtype))
    if wrenches.is_polytope:
        return "polytope", jnp.asarray(wrenches.vertices, dtype)
    return "ellipsoid", (jnp.asarray(wrenches.center, dtype), jnp.asarray(wrenches.shape, dtype))


def kernel_config(k, kappa, objective, cone, facets, include_unloaded, normal_rows, wkind, B,
                  dtype, block=None, chunk=None, cut_tol=None, max_rounds=None, cuts=3) -> _Cfg:
    """The kernel options for B grasps of k contacts, with the defaults of
    :func:`spatial_preload_batch` (arguments already validated). ``kappa``: a Python number
    (math.inf or finite) or a JAX scalar (a finite ratio given as data, possibly traced); the
    result carries it as the pytree leaf ``_Cfg.kappa`` of ``dtype``."""
    if isinstance(kappa, jax.Array):  # a finite ratio given as data
        kappa, finite = kappa.astype(dtype), True
    else:
        kappa, finite = stiffness_data(kappa, dtype)
    D = 3 * k
    if facets is None:
        facets = 16 if cone == "exact" else 8
    if max_rounds is None:
        max_rounds = 12
    if block is None:
        # keep a block's (maps x grasps) arrays in cache: ~12k support-grasps (kappa = inf;
        # k = 3: 128 grasps, measured 1.3-1.45x the rate of 195 on 1024 grasps),
        # 64 grasps x 2^chunk corners (finite)
        # finite kappa: 64 grasps x 64 corners per step for D < 12; for D >= 12, 32 x 128 (half
        # the scan steps: measured 1.5-2x faster for k = 4)
        block = (int(np.clip(12288 // math.comb(D, 6), 16, 256)) if not finite
                 else (32 if D >= 12 else 64))
        # balanced blocks: B grasps in ceil(B / block) equal blocks (no block of padding)
        nb = -(-max(B, 1) // block)
        block = -(-max(B, 1) // nb)
    if chunk is None:
        chunk = 7 if D >= 12 else 6
    if cut_tol is None:
        cut_tol = 1e-6 if np.dtype(dtype) == np.float64 else 1e-3
    return _Cfg(k=k, kappa=kappa, finite=bool(finite), objective=objective, cone=cone,
                facets=int(facets), include_unloaded=bool(include_unloaded),
                normal_rows=bool(normal_rows), wkind=wkind,
                block=int(min(block, max(B, 1)) if B < block else block), chunk=int(chunk),
                cut_tol=float(cut_tol), max_rounds=int(max_rounds), cuts=int(cuts))


def _offsets_batch(points, frames, mu, W, cfg):
    B = points.shape[0]
    nb = -(-B // cfg.block)
    pad = nb * cfg.block - B

    def blocked(x):
        if pad:
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])])
        return jnp.moveaxis(x.reshape((nb, cfg.block) + x.shape[1:]), 1, -1)

    def run(blk):
        P, F, m_ = blk
        G = _grasp_matrix_soa(P, F)
        c, ok, _ = _offsets(G, m_, W, cfg, cfg.cone == "pyramid")
        return jnp.moveaxis(c, -1, 0), ok

    c, ok = jax.lax.map(run, (blocked(points), blocked(frames), blocked(mu)))
    return c.reshape((nb * cfg.block,) + c.shape[2:])[:B], ok.reshape(-1)[:B]


_offsets_jit = soa_jit(_offsets_batch)  # cfg: a pytree (kappa traced, the rest static)


def spatial_row_offsets(points, frames, mu, wrenches, stiffness_ratio=math.inf, facets=8,
                        include_unloaded=True, inscribed=True):
    """The robust offsets c_l = max_n h_W(-A_n^T C_l^T) of the pyramid rows, for a batch.

    Row order: per contact i, facets j = 0..p-1 (outward normal at phi_j = 2 pi j / p,
    row -cos(phi_j) f_t1 - sin(phi_j) f_t2 + mu_i cos(pi/p) f_n >= c, or mu_i f_n when
    ``inscribed=False``), then f_n >= c if some mu may be 0. The same validation as
    :func:`spatial_preload_batch`.

    Returns:
        (c (B, L) [N], rank_ok (B,) bool).
    """
    _check_concrete_ratio(stiffness_ratio)
    res = _prepare(points, None, frames, mu, wrenches, stiffness_ratio, "sum",
                   "pyramid" if inscribed else "exact", facets, include_unloaded, None, None,
                   None, 24)
    pts, frm, mu_a, Wd, cfg = res
    return _offsets_jit(pts, frm, mu_a, Wd, cfg)
