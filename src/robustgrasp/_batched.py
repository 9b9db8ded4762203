"""Many grasps at once: the exact minimal robust preload with the batch axis last.

The preload LP of F4 (min objective(f0) s.t. G-bar f0 = 0 and f0 + b in FC for every bound point
b at every wrench of W) has a handful of variables, the m = D - r null-space coordinates. This
module solves it for thousands of grasps per call by *vertex enumeration in structure-of-arrays
layout*: the batch axis is the last (minor) axis of every array, so each of the candidate m x m
solves is a few fused, vectorised elementwise operations over a block of grasps. Measured on CPU
this is 5-10x faster than the same code batched on the leading axis by ``jax.vmap`` and >100x
faster than a LAPACK ``solve`` per basis. It is the kernel of synthesis (every candidate
placement is scored by it) and of :func:`min_preload_batch`.

* Bound and row offsets (F2-F4): the inverses of every support G_S in closed form
  (:func:`_safe_inverse`, double-where on singular supports), then c_l = max_n h_W(-A_n^T C_l).
* LP: every candidate basis (:func:`_lp_bases`) solved by Cramer/adjugate, feasibility checked
  against the cone rows with a relative tolerance, the least value kept. For ``"max"`` the
  epigraph variable is eliminated: planar k = 3 needs 71 systems of 3 x 3 instead of the epigraph
  LP's 111 of 4 x 4. The optimum is read at its basis, x* = A_B^{-1} b_B, so gradients are
  implicit differentiation of the KKT conditions at the optimal vertex.
* Blocks of 256 grasps (``lax.map``) keep every (bases x block) intermediate in cache: 3x faster
  than one block of 8192.
* Compilation (:func:`robustgrasp._numerics.soa_jit`): XLA:CPU's YNNPACK fusions are turned off
  for these executables (YNNPACK transposes around every reduction over a small major axis and
  ran these kernels 3-4x slower), and the vertex enumeration compiles with the classic LLVM loop
  emitters instead of the MLIR fusion emitters (~2/3 of the compile CPU, 1.2-1.4x faster runs,
  same values).

Measured (benchmarks/bench_synthesis.py, bench_startup.py and bench_preload.py, 2 shared CPU
cores, float64, planar k = 3, |W| = 8): 1.5-1.8e5 placements/s at load ~3 for the max objective
including the contacts from the shape (1.4x the fusion emitters' rate in the same run); see
benchmarks/README.md for the latest table. Problems with more than ``_MAX_BASES``
candidate bases fall back to the engine's interior point (``method="ipm"``).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._bound import _corner_maps_soa, support_indices
from ._contacts import Contacts
from ._friction import cone_rows as _cone_rows
from ._grasp import grasp_matrix
from ._linalg import esum as _esum
from ._linalg import safe_inverse_last as _safe_inverse
from ._linalg import safe_solve_last as _safe_solve
from ._numerics import (
    contact_length,
    is_traced,
    loop_emitters_of,
    lp_rtol,
    singular_tol,
    soa_jit,
    stiffness_data,
)
from ._problem import _singular_tol, _unit_rows, precision_blind
from ._robust import (
    PreloadResult,
    PreloadStatus,
    _check_bool,
    _check_facets,
    _check_wrenches,
    _float32_safety,
)
from ._wrenches import WrenchSet

__all__ = ["min_preload_batch"]

_MAX_BASES = 4000  # above this many LP bases per candidate, fall back to the engine's IPM


# =============================================================================== the LP options
@dataclasses.dataclass(frozen=True)
class _Config:
    """Static options of the preload LP (hashable: a jit cache key).

    Only *whether* the stiffness ratio is finite is static (``finite``): a finite kappa is data,
    a traced scalar of the working dtype passed next to the config (:func:`kappa_data`), so every
    finite value shares one compilation; kappa = inf (the paper's bound, other maps) is static.
    """

    k: int
    dim: int
    model: str
    finite: bool  # stiffness ratio kappa < inf (its value is data: see kappa_data)
    objective: str
    cone: str
    facets: int
    include_unloaded: bool
    normal_rows: bool
    method: str  # "vertex" (SoA enumeration), "spatial" (spatial kernel) or "ipm" (fallback)

    @property
    def loop_emitters(self) -> bool:
        """The vertex-enumeration kernel compiles with XLA:CPU's loop emitters
        (:func:`robustgrasp._numerics.soa_compiler_options`)."""
        return self.method == "vertex"


def _make_config(obj, k, model, stiffness_ratio, objective, cone, facets, include_unloaded,
                 mu, method="auto") -> _Config:
    from ._bound import _check_ratio

    if objective not in ("sum", "max"):
        raise ValueError(f"objective: expected 'sum' or 'max', got {objective!r}")
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'pyramid' or 'exact', got {cone!r}")
    facets = _check_facets(facets)
    include_unloaded = _check_bool(include_unloaded, "include_unloaded")
    kappa = _check_ratio(stiffness_ratio)
    dim = int(obj.dim)  # a shape or a Contacts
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
    cfg = _Config(int(k), dim, model, not math.isinf(kappa), objective, cone, facets,
                  bool(include_unloaded), normal_rows, "vertex")
    nb = _n_lp_bases(cfg)
    spatial_ok = dim == 3 and model == "point" and int(k) >= 3
    if method == "auto":  # the engine's enumeration / interior point (synthesis' default)
        method = "vertex" if nb <= _MAX_BASES else "ipm"
    elif method == "auto-spatial":  # the spatial kernel where it applies (min_preload batches)
        method = "spatial" if spatial_ok else ("vertex" if nb <= _MAX_BASES else "ipm")
    if method not in ("vertex", "ipm", "spatial"):
        raise ValueError(f"method: expected 'auto', 'auto-spatial', 'vertex', 'ipm' or "
                         f"'spatial', got {method!r}")
    if method == "spatial" and not spatial_ok:
        raise ValueError("method: 'spatial' needs spatial point contacts, k >= 3")
    if cfg.dim == 3 and cone == "exact" and model != "frictionless" and method != "spatial":
        raise ValueError(
            "cone: the batched preload LP by vertex enumeration or interior point needs "
            "polyhedral cones; use method='spatial' (the spatial batch kernel, cutting planes on "
            "the exact Coulomb cones) or cone='pyramid'"
        )
    return dataclasses.replace(cfg, method=method)


def kappa_data(stiffness_ratio, dtype):
    """The traced form of a validated stiffness ratio (:func:`robustgrasp._numerics.
    stiffness_data`; ``_Config.finite`` holds whether it is finite)."""
    return stiffness_data(stiffness_ratio, dtype)[0]


def _kappa_of(cfg, kappa):
    """kappa for the bound code: the traced scalar where finite, math.inf (static) where not."""
    if not cfg.finite:
        return math.inf
    if kappa is None:
        raise ValueError("stiffness_ratio: a finite ratio needs its value (kappa_data)")
    return kappa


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


def _preload_soa(contacts: Contacts, wrenches: WrenchSet, cfg: _Config, kappa=None,
                 scores_only=False):
    """The exact preload LP (F3, F4) for a batch of grasps, batch-last internally.

    Args:
        contacts: a batch of grasps (leaves with one leading axis B).
        kappa: the finite stiffness ratio as a (traced) scalar (:func:`kappa_data`); ignored
            where ``cfg.finite`` is False.
        scores_only: return (value, feasible) only (synthesis' scoring): the diagnostics
            (forces, status, violation, safety factor) are then not even traced.

    Returns:
        (value (B,), feasible (B,), forces (B, D), status (B,) int32, violation (B,) [N],
        tol_newton (B,) [N], safety_factor (B,)); see :class:`robustgrasp.PreloadResult`.
    """
    dtype = contacts.points.dtype
    kappa = _kappa_of(cfg, kappa)
    if cfg.finite:
        kappa = jnp.asarray(kappa, dtype)
    G = jax.vmap(grasp_matrix)(contacts)  # (B, r, D)
    C, _ = jax.vmap(lambda c: _cone_rows(c, "pyramid", cfg.facets, cfg.normal_rows))(contacts)
    C = _unit_rows(C)  # unit rows: every slack is a distance in N (one force tolerance)
    G = jnp.moveaxis(G, 0, -1)  # (r, D, B)
    C = jnp.moveaxis(C, 0, -1)  # (L, D, B)
    r, D = G.shape[:2]
    ni = contacts.normal_index
    nf = 2 if r == 3 else 3
    stol = _singular_tol(contacts, dtype)

    # --- nondimensional G-hat = T G (torque rows / L, the largest contact distance from the
    # origin): the singular test is unit-free, and G_S^-1 = G-hat_S^-1 T, so wrenches enter as
    # T w.
    sg = jax.lax.stop_gradient
    Lc = contact_length(contacts.points)  # (B,)
    T = jnp.concatenate([jnp.ones((nf,) + Lc.shape, dtype),
                         jnp.broadcast_to(1.0 / Lc, (r - nf,) + Lc.shape)])  # (r, B)
    Gh = G * T[:, None, :]

    # --- supports: inverses of every G-hat_S (basic solutions, F2; also the null basis)
    S = support_indices(D, r)  # (N, r) static
    GS = jnp.transpose(Gh[:, S], (0, 2, 1, 3))  # (r, r_cols, N, B): GS[i, j, n] = G[i, S[n, j]]
    inv, ok, had = _safe_inverse(GS, norm_axis=0, tol=stol)  # inv (r, r, N, B)
    rank_ok = jnp.any(ok, axis=0)

    # --- robust right-hand sides c_l = max_n h_W(-A_n^T C_l) (F3, F4)
    if not cfg.finite:
        CS = C[:, S]  # (L, N, r, B): C[l, S[n, s]]
        # A_n = -scatter_S(inv_n) T  =>  -A_n^T C_l = T inv_n^T C_l[S_n]
        dirs = _esum("sqnb,lnsb->nlqb", inv, CS) * T[None, None]  # (N, L, r, B)
        valid = ok
        # bound coordinates: row i of A_n is -T inv_n[i]
        rows_A = jnp.transpose(inv, (2, 0, 1, 3)) * T[None, None]  # (N, r_i, r, B)
    else:
        A = _corner_maps_soa(Gh, T, kappa)  # (N, D, r, B)
        # G Sigma G^T is positive definite for every corner exactly when G-bar has full rank
        okc = jnp.broadcast_to(rank_ok[None], A.shape[:1] + rank_ok.shape)
        A = jnp.where(okc[:, None, None], A, 0.0)
        dirs = -_esum("ndqb,ldb->nlqb", A, C)
        valid = okc
        rows_A = A

    def support(d):  # h_W(d) for directions (N, X, r, B) -> (N, X, B)
        if wrenches.is_polytope:
            return jnp.max(_esum("nlqb,jq->nljb", d, wrenches.vertices.astype(dtype)), axis=2)
        lin = _esum("nlqb,q->nlb", d, wrenches.center.astype(dtype))
        u = _esum("nlqb,qp->nlpb", d, wrenches.shape.astype(dtype))
        sq = jnp.sum(u * u, axis=2)
        pos = sq > 0
        return lin + jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)

    h = jnp.where(valid[:, None], support(dirs), -jnp.inf)
    c = jnp.max(h, axis=0)  # (L, B)
    if cfg.include_unloaded:
        c = jnp.maximum(c, 0.0)
    c = jnp.where(jnp.isfinite(c), c, 0.0)  # rank-deficient candidates: masked by rank_ok
    # load scale max |Delta f| over the bound points, and the force tolerance (N)
    ra = sg(rows_A)
    hl = jnp.maximum(support(ra), support(-ra))  # (N, ., B)
    load = jnp.max(jnp.where(valid[:, None], hl, 0.0), axis=(0, 1))  # (B,)
    atol = lp_rtol(dtype) * jnp.maximum(load, jnp.finfo(dtype).tiny)

    # --- null basis E (D, m, B) off the best-conditioned support: E[S*] = -G_S*^-1 G_N*, E[N*] = I
    comp = np.array([[j for j in range(D) if j not in set(s)] for s in S], np.int32)  # (N, m)
    GN = jnp.transpose(Gh[:, comp], (0, 2, 1, 3))  # (r, m, N, B)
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
    Bsz = contacts.points.shape[0]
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
    res = sg(res)
    # feasible: every residual within atol newtons (never relative to x: that accepts any point
    # far enough out along a direction of near-feasibility); "near": relative to x only
    feas = okb & jnp.all(res <= atol[None, None], axis=0)  # (NB, B)
    fn = _esum("iqb,qnb->inb", Fn, x)  # (k, NB, B)
    obj = jnp.max(fn, axis=0) if cfg.objective == "max" else jnp.sum(fn, axis=0)
    vals = jnp.where(feas, obj, jnp.inf)
    ib = jnp.argmin(vals, axis=0)  # (B,)
    xb = jnp.take_along_axis(x, ib[None, None], axis=1)[:, 0]  # (m, B)
    feasible = jnp.any(feas, axis=0) & rank_ok
    fnb = _esum("iqb,qb->ib", Fn, xb)
    value = jnp.max(fnb, axis=0) if cfg.objective == "max" else jnp.sum(fnb, axis=0)
    # float32: a support near-singular beyond its resolution (robustgrasp._problem)
    blind = precision_blind(had, stol, kappa, axis=0)  # (B,)
    if scores_only:
        feasible = feasible & ~blind
        return jnp.where(feasible, value, jnp.inf), feasible
    # "near": within round-off relative to x only (an LP whose optimum is too large to resolve)
    xnorm = jnp.sqrt(jnp.sum(sg(x) ** 2, axis=0))  # (NB, B)
    anorm = jnp.sqrt(jnp.sum(sg(CE) ** 2, axis=1))  # (L, B)
    scale = jnp.abs(c)[:, None] + anorm[:, None] * xnorm[None] + jnp.finfo(dtype).tiny
    near = okb & jnp.all(res <= singular_tol(dtype) * sg(scale), axis=0)
    large = ~jnp.any(feas, axis=0) & jnp.any(near, axis=0) & rank_ok
    f = _esum("dqb,qb->bd", E, xb)  # (B, D)
    viol = jnp.max(c - _esum("ldb,db->lb", C, f.T), axis=0)  # (B,) [N], unit rows
    feasible = feasible & ~blind
    status = jnp.where(~rank_ok, PreloadStatus.RANK_DEFICIENT,
                       jnp.where(feasible, PreloadStatus.OPTIMAL,
                                 jnp.where(blind, PreloadStatus.UNRESOLVED,
                                           jnp.where(large, PreloadStatus.TOO_LARGE,
                                                     PreloadStatus.INFEASIBLE))))
    if np.dtype(dtype) != np.float64:
        # the float32 safety factor (see robustgrasp._robust._float32_safety): the bound maps'
        # error scale max_n h_n / hadamard_n (kappa = inf) or load kappa / best^2 (finite)
        hn = jnp.max(hl, axis=1)  # (N, B)
        tiny = jnp.finfo(dtype).tiny
        if not cfg.finite:
            merr = jnp.max(jnp.where(valid, hn / jnp.maximum(had, tiny), 0.0), axis=0)
        else:
            best_h = jnp.maximum(jnp.max(had, axis=0), tiny)
            merr = load * sg(kappa) / (best_h * best_h)
        factor = jax.vmap(lambda cc, ff, vv, mm: _float32_safety(cc, ff, vv, mm, dtype))(
            contacts, f, viol, merr)
    else:
        factor = jnp.ones_like(value)
    return (jnp.where(feasible, value, jnp.inf), feasible,
            jnp.where(feasible[:, None], f, jnp.nan), status.astype(jnp.int32),
            jnp.where(feasible, viol, jnp.inf), atol, factor)


def _preload_ipm(contacts: Contacts, wrenches, cfg, kappa=None):
    """Engine fallback for problems with too many LP bases (qpax interior point + polish).

    The engine's jitted program of :func:`robustgrasp.min_preload` (validation done here, by
    :func:`_make_config`), with the finite kappa as data as the engine takes it."""
    from ._robust import _min_preload_jit

    dtype = contacts.points.dtype
    kd = jnp.asarray(kappa, dtype) if cfg.finite else jnp.ones((), dtype)
    _kappa_of(cfg, kappa)  # a finite ratio without its value is an error

    def one(c):
        # min_preload(c, W, kappa, objective, include_unloaded, "pyramid", facets, method="ipm"),
        # with the f^n >= 0 rows decided once on the concrete mu (cfg.normal_rows)
        res = _min_preload_jit(c, wrenches, kd, cfg.finite, cfg.objective, cfg.include_unloaded,
                               False, cfg.facets, "ipm", 40, cfg.normal_rows)
        return (res.value, res.feasible, res.forces, res.status, res.violation, res.tol_newton,
                res.safety_factor)

    return jax.vmap(one)(contacts)


def _preload_spatial(contacts: Contacts, wrenches: WrenchSet, cfg: _Config, kappa=None):
    """Spatial point contacts: the batch-last spatial kernel (:mod:`robustgrasp._soa_spatial`).

    Pyramid cones are one LP per grasp (dual simplex on the m = D - 6 null-space coordinates,
    closed-form box / ellipsoid supports); exact Coulomb cones are cutting planes on it. Returns
    the tuple of :func:`evaluate_blocks`. ``violation`` is the worst pyramid-row residual of the
    forces [N] (unit rows; 0 where every row holds) and ``tol_newton`` the LP's primal tolerance
    times the largest unit-row offset (a load scale: it does not grow with the preload); both are
    computed from a second pass of the offsets, which XLA drops when only ``value`` / ``feasible``
    are used (synthesis scoring).
    """
    from ._soa_spatial import _batch, _offsets_batch

    pts, frm, mu_a, Wd, kcfg, pcfg = _spatial_inputs(contacts, wrenches, cfg, kappa)
    value, feasible, forces, status = _batch(pts, frm, mu_a, Wd, kcfg)[:4]
    c, _ = _offsets_batch(pts, frm, mu_a, Wd, pcfg)  # (B, L)
    return _spatial_diagnostics(value, feasible, forces, status, c, mu_a, cfg)


def _spatial_inputs(contacts, wrenches, cfg, kappa):
    """The spatial kernel's inputs and options (kernel, and pyramid rows for diagnostics)."""
    from ._soa_spatial import _prepare

    pts, frm, mu_a, Wd, kcfg = _prepare(
        contacts.points, None, contacts.frames, contacts.mu, wrenches, _kappa_of(cfg, kappa),
        cfg.objective, cfg.cone, cfg.facets, cfg.include_unloaded, None, None, None, 24)
    kcfg = dataclasses.replace(kcfg, normal_rows=cfg.normal_rows)
    return pts, frm, mu_a, Wd, kcfg, dataclasses.replace(kcfg, cone="pyramid")


def _spatial_diagnostics(value, feasible, forces, status, c, mu_a, cfg):
    """The tuple of :func:`evaluate_blocks` from the spatial kernel's answer and the pyramid
    row offsets c (B, L): violation and tolerance in newtons against the inscribed pyramid rows
    (unit rows)."""
    from ._soa_lp import lp_tolerances
    from ._soa_spatial import _pyramid_coeffs

    dtype = forces.dtype
    inscribed = cfg.cone == "pyramid"
    owner, a1, a2, an = _pyramid_coeffs(cfg, mu_a.T, inscribed)  # an (L, B)
    an = an.T  # (B, L)
    fr = jnp.where(feasible[:, None], forces, 0.0).reshape(forces.shape[0], cfg.k, 3)
    ft1, ft2, fnn = fr[:, owner, 0], fr[:, owner, 1], fr[:, owner, 2]
    a1 = jnp.asarray(a1, dtype)[None]
    a2 = jnp.asarray(a2, dtype)[None]
    nrm = jnp.sqrt(a1 * a1 + a2 * a2 + an * an)
    row = (a1 * ft1 + a2 * ft2 + an * fnn - c) / nrm
    viol = jnp.maximum(-jnp.min(row, axis=1), 0.0)
    load = jnp.max(jnp.abs(c) / nrm, axis=1)
    atol = lp_tolerances(dtype)["primal"] * jnp.maximum(load, jnp.finfo(dtype).tiny)
    value = jnp.where(feasible, value, jnp.inf)
    return (value, feasible, forces, status.astype(jnp.int32),
            jnp.where(feasible, viol, jnp.inf), atol, jnp.ones_like(value))


_spatial_diagnostics_jit = soa_jit(_spatial_diagnostics, static_argnames=("cfg",))


def _min_preload_spatial_parts(contacts, wrenches, kappa, cfg) -> PreloadResult:
    """:func:`_min_preload_batch_jit` of the spatial kernel as three compiled programs (the
    kernel, the row offsets, the diagnostics), each cached on its own. One program holding both
    corner scans compiled several times longer than the parts at finite kappa (measured on a
    shared 2-core machine, k = 3, kappa = 6: exact cones 150-165 s as one program against 37 s
    for the parts; pyramid cones 64 s against 10 + 7 s). Concrete inputs only (under a caller's
    jit everything is one program anyway)."""
    from ._soa_spatial import _batch_jit, _offsets_jit

    pts, frm, mu_a, Wd, kcfg, pcfg = _spatial_inputs(contacts, wrenches, cfg, kappa)
    value, feasible, forces, status = _batch_jit(pts, frm, mu_a, Wd, kcfg)[:4]
    c, _ = _offsets_jit(pts, frm, mu_a, Wd, pcfg)
    value, feasible, forces, status, viol, tol, factor = _spatial_diagnostics_jit(
        value, feasible, forces, status, c, mu_a, cfg)
    return PreloadResult(forces=forces, value=value, feasible=feasible, status=status,
                         violation=viol, tol_newton=tol, safety_factor=factor)


_CHUNK = 256  # grasps per SoA block: intermediates stay in L2 (measured 3x over 8192)


def evaluate_blocks(make_contacts, inputs, wrenches, cfg, kappa=None, scores_only=False):
    """(value, feasible, forces, status, violation, tol_newton, safety_factor) for a batch, in
    blocks of ``_CHUNK`` (``scores_only``: (value, feasible) only).

    ``make_contacts`` maps a block of ``inputs`` (a pytree with leading batch axis B) to a
    :class:`Contacts` batch: synthesis passes contact parameters and builds the contacts from the
    shape inside each block (they then stay in cache), :func:`min_preload_batch` the identity.
    ``kappa``: the stiffness ratio as data (:func:`kappa_data`, traced or not), required where
    ``cfg.finite``; None is kappa = inf.
    """
    _kappa_of(cfg, kappa)
    if cfg.method == "spatial":
        c_all = make_contacts(inputs)
        if np.dtype(c_all.points.dtype) == np.float64:  # the kernel blocks the batch itself
            out = _preload_spatial(c_all, wrenches, cfg, kappa)
            return out[:2] if scores_only else out
        # float32: the engine's paths carry the float32 safety factor
        fallback = "vertex" if _n_lp_bases(cfg) <= _MAX_BASES else "ipm"
        cfg = dataclasses.replace(cfg, method=fallback)

    def run(block):
        c = make_contacts(block)
        if cfg.method == "ipm":
            out = _preload_ipm(c, wrenches, cfg, kappa)
            return out[:2] if scores_only else out
        return _preload_soa(c, wrenches, cfg, kappa, scores_only)

    B = jax.tree.leaves(inputs)[0].shape[0]
    if B <= _CHUNK:
        return run(inputs)
    # blocks of _CHUNK grasps, one after the other (lax.map): every (n_bases, block)
    # intermediate fits in cache, where one (n_bases, B) array per step would stream from memory
    nc = -(-B // _CHUNK)
    pad = nc * _CHUNK - B

    def blocked(x):
        if pad:
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])])
        return x.reshape((nc, _CHUNK) + x.shape[1:])

    out = jax.lax.map(run, jax.tree.map(blocked, inputs))
    return tuple(o.reshape((nc * _CHUNK,) + o.shape[2:])[:B] for o in out)


@soa_jit(static_argnames=("cfg",), loop_emitters=loop_emitters_of("cfg", 3))
def _min_preload_batch_jit(contacts, wrenches, kappa, cfg):
    # a finite kappa is data (one compilation for every finite value), inf is static (cfg)
    value, feasible, forces, status, viol, tol, factor = evaluate_blocks(
        lambda c: c, contacts, wrenches, cfg, kappa)
    return PreloadResult(forces=forces, value=value, feasible=feasible, status=status,
                         violation=viol, tol_newton=tol, safety_factor=factor)


def min_preload_batch(
    contacts: Contacts,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    objective="sum",
    include_unloaded=True,
    cone="pyramid",
    facets=8,
    method="auto",
) -> PreloadResult:
    """:func:`robustgrasp.min_preload` for a batch of grasps at once, batch axis last inside.

    The same LP and the same answer as ``jax.vmap(min_preload)`` (tested against it and HiGHS),
    several times faster on CPU for thousands of grasps (benchmarks/bench_preload.py). Jitted
    internally, with the compiler options of :func:`robustgrasp._numerics.soa_jit`.

    Args:
        contacts: a batch of grasps: a :class:`Contacts` whose leaves have one leading axis B (as
            ``jax.vmap`` of a constructor returns), model ``"point"`` or ``"frictionless"``.
        wrenches: the wrench set W, shared by the batch.
        stiffness_ratio: kappa >= 1; math.inf is the paper's bound. A finite value is data (one
            compilation for every finite kappa: a sweep over kappa compiles once); only
            whether it is finite is static.
        objective: ``"sum"`` or ``"max"`` of the normal preloads [N].
        include_unloaded: also require the preload alone in the cones.
        cone: spatial cones as the inscribed ``facets``-pyramid (``"pyramid"``, conservative);
            planar cones are exact. The exact spatial cone needs cutting planes: use
            ``jax.vmap(min_preload)``.
        facets: pyramid facets (spatial).
        method: ``"auto"`` (float64 spatial point contacts: the batch-last spatial kernel of
            :mod:`robustgrasp._soa_spatial`, dual simplex with closed-form supports and cutting
            planes for exact cones; otherwise vertex enumeration up to 4000 bases per grasp,
            else the engine's interior point), ``"spatial"``, ``"vertex"`` or ``"ipm"``.

    Returns:
        :class:`robustgrasp.PreloadResult` with a leading batch axis: ``forces`` (B, D),
        ``value`` (B,) (+inf where infeasible), ``feasible``, ``status``, ``violation`` (the
        worst row residual [N] where feasible, +inf where not), ``tol_newton`` (B,) and
        ``safety_factor`` (B,). A batch of B = 0 grasps gives arrays with a leading axis 0.

    Works under ``jax.jit``, ``jax.vmap`` and ``jax.grad`` (gradients through the optimal basis,
    as :func:`robustgrasp.min_preload`); the batch-last compiler options then give way to the
    outer transformation's.

    Raises:
        ValueError: for a non-batched or soft-finger ``contacts``, a wrench set of the wrong
            dimension, or bad options.
    """
    if not isinstance(contacts, Contacts):
        raise ValueError(f"contacts: expected a batch of robustgrasp.Contacts, got "
                         f"{type(contacts).__name__}")
    if contacts.points.ndim != 3:
        raise ValueError(
            f"contacts: expected one leading batch axis (points (B, k, d)), got points of shape "
            f"{contacts.points.shape}; for one grasp use robustgrasp.min_preload")
    if contacts.model not in ("point", "frictionless"):
        raise ValueError(f"contacts: model {contacts.model!r} is not supported by the batched "
                         "LP; use jax.vmap(robustgrasp.min_preload)")
    if not isinstance(wrenches, WrenchSet):
        raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got "
                         f"{type(wrenches).__name__}")
    if wrenches.dim != contacts.wrench_dim:
        _check_wrenches(jax.tree.map(lambda x: x[0], contacts), wrenches)  # its message
    if method == "auto" and np.dtype(contacts.points.dtype) == np.float64:
        method = "auto-spatial"
    cfg = _make_config(contacts, contacts.points.shape[1], contacts.model, stiffness_ratio,
                       objective, cone, facets, include_unloaded, contacts.mu, method)
    B = contacts.points.shape[0]
    if B == 0:  # an empty batch: empty results (the kernels index the first grasp)
        dt = contacts.points.dtype
        return PreloadResult(
            forces=jnp.zeros((0, contacts.n_coords), dt), value=jnp.zeros((0,), dt),
            feasible=jnp.zeros((0,), bool), status=jnp.zeros((0,), jnp.int32),
            violation=jnp.zeros((0,), dt), tol_newton=jnp.zeros((0,), dt),
            safety_factor=jnp.zeros((0,), dt))
    kappa = kappa_data(stiffness_ratio, contacts.points.dtype)
    if (cfg.method == "spatial" and np.dtype(contacts.points.dtype) == np.float64
            and not is_traced(contacts, wrenches)):
        return _min_preload_spatial_parts(contacts, wrenches, kappa, cfg)
    return _min_preload_batch_jit(contacts, wrenches, kappa, cfg)
