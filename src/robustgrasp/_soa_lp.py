"""Many tiny dense LPs at once, batch axis last: min c.x s.t. A x >= b, exactly.

Each problem has a handful of free variables (m <= ~10) and up to ~150 rows; a batch of B of them
is solved in one vectorised loop whose every array carries the batch on its last (minor) axis, so
each step is a few fused elementwise passes over the batch (see :mod:`robustgrasp._batched` for why
this layout is fast on CPU).

Method: the **dual simplex** from an artificial bounding box, then an **exact vertex polish**.

* Rows are scaled to unit norm and b to max |b| = 1 (x is unchanged up to that one scale).
* m artificial rows sign(c_i) x_i >= -M (M = ``_BOX``) make a basis whose dual
  y = A_B^{-T} c = |c| >= 0 is feasible, so no phase 1 is needed. The boxed LP is bounded below.
* Each pivot enters the most violated row (Dantzig) and leaves by the dual ratio test, which keeps
  y >= 0; the basis inverse is updated by a rank-one (Sherman-Morrison) product. The loop is a
  ``lax.while_loop`` that stops when every problem of the batch has stopped, or at ``max_pivots``.
* A violated row with no positive ratio is a *dual ray*: a Farkas certificate r >= 0, A^T r = 0,
  b.r > 0 that Ax >= b is infeasible (reported only if it does not lean on the artificial rows).
* Polish: at the final basis, x = A_B^{-1} b_B and y = A_B^{-T} c from the loop's inverse with
  two steps of iterative refinement, then the equalities A_B x = b_B, A_B^T y = c, primal
  feasibility (every row) and dual feasibility (y >= 0) are checked with tolerances relative to
  the *data* (rows of unit norm, max |b| = 1, ||c|| = 1), never to |x|: a far-out vertex whose
  residuals are rounding noise is not certified. All holding is an optimality certificate.

Why a simplex and not an interior point: it ends on an exact basis (no crossover, no
degenerate-vertex guessing) and a pivot costs O(L m) against O(L m^2) for an interior-point
iteration. Measured on random LPs with m = 7, L = 36: 14 pivots on average, 23 at most; a block
stops when its slowest problem does. (No batch-last interior point was built to compare; the
vmapped qpax interior point of :mod:`robustgrasp._lp` is today's path in
benchmarks/bench_spatial.py.)

Gradients: x* = A_B^{-1} b_B at the final basis (indices held constant), i.e. implicit
differentiation of the KKT conditions at a nondegenerate optimal vertex.

Statuses (int32, the values of :class:`robustgrasp.PreloadStatus`): 0 optimal, 1 infeasible,
2 not converged (pivot cap reached, a certificate failed, or the artificial box is binding).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["LPBatch", "solve_lp_soa", "lp_tolerances"]

OPTIMAL, INFEASIBLE, NOT_CONVERGED = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class LPBatch:
    """Solution of a batch of LPs (batch axis last).

    Attributes:
        x: (m, B) the polished vertex (NaN where not optimal).
        value: (B,) c.x (+inf where infeasible, NaN where not converged).
        status: (B,) int32: 0 optimal, 1 infeasible, 2 not converged.
        basis: (m, B) int32 row indices of the final basis (A_B x = b_B).
        dual: (m, B) the multipliers y of the basis rows (A_B^T y = c).
        pivots: (B,) dual-simplex pivots taken.
        primal_residual: (B,) max_l (b_l - A_l x) / ||A_l|| / max(|b|), the scaled violation.
    """

    x: jax.Array
    value: jax.Array
    status: jax.Array
    basis: jax.Array
    dual: jax.Array
    pivots: jax.Array
    primal_residual: jax.Array


jax.tree_util.register_dataclass(
    LPBatch, data_fields=["x", "value", "status", "basis", "dual", "pivots", "primal_residual"],
    meta_fields=[])

# artificial box, in units of max|b| (rows of unit norm): a preload up to 1e9 x the load (float64),
# 1e5 x (float32, whose rounding at larger |x| exceeds its tolerances anyway)
_BOX, _BOX32 = 1e9, 1e5


def lp_tolerances(dtype) -> dict:
    """The tolerances of :func:`solve_lp_soa` for ``dtype`` (all relative to the scaled data).

    primal: a row may be violated by this much (rows of unit norm, max |b| = 1, so in units of
    the largest right-hand side); dual: a multiplier may be this negative (||c|| = 1); pivot: the
    smallest ratio-test entry accepted.
    """
    if np.dtype(dtype) == np.float64:
        return dict(primal=1e-9, dual=1e-9, pivot=1e-11)
    return dict(primal=2e-4, dual=2e-4, pivot=1e-6)


def _onehot(idx, n, dtype):
    """(n, B) one-hot of idx (B,)."""
    return (jnp.arange(n, dtype=idx.dtype)[:, None] == idx[None, :]).astype(dtype)


def _sel(arr, oh):
    """arr (n, ..., B) contracted with a one-hot (n, B) over the first axis -> (..., B)."""
    oh = oh.reshape(oh.shape[:1] + (1,) * (arr.ndim - 2) + oh.shape[1:])
    return jnp.sum(arr * oh, axis=0)


def solve_lp_soa(c, A, b, max_pivots: int | None = None) -> LPBatch:
    """min c.x subject to A x >= b (x free) for a batch, batch axis last.

    Args:
        c: (m, B) objectives (nonzero).
        A: (L, m, B) constraint rows; rows that are exactly zero are ignored when b_l <= 0 and
            make the problem infeasible when b_l > 0.
        b: (L, B) right-hand sides.
        max_pivots: static cap on dual-simplex pivots (default 4 (m + L)^(1/2) m, at least 4 m).

    Returns:
        :class:`LPBatch`. Problems bounded below with a vertex (A of full column rank) end
        ``OPTIMAL`` or ``INFEASIBLE`` unless the cap is reached (``NOT_CONVERGED``).

    Examples:
        >>> import jax.numpy as jnp
        >>> from robustgrasp._soa_lp import solve_lp_soa
        >>> # min x1 + x2 s.t. x1 >= 1, x2 >= 2, x1 + x2 >= 4 (one problem, batch last)
        >>> A = jnp.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])[:, :, None]
        >>> sol = solve_lp_soa(jnp.ones((2, 1)), A, jnp.array([[1.0], [2.0], [4.0]]))
        >>> round(float(sol.value[0]), 6), int(sol.status[0])
        (4.0, 0)
    """
    return _solve_lp(c, A, b, max_pivots)[0]


def _solve_lp(c, A, b, max_pivots=None, warm=None, active=None):
    """:func:`solve_lp_soa` with an optional warm start; returns (LPBatch, basis inverse).

    ``active`` (B,) bool: problems where it is False take no pivot (their results are
    meaningless; a batch whose lanes hold no problem does not wait for them).

    ``warm = (basis (m, B) int32, Binv (m, m, B), use (B,) bool)``: where ``use``, start the dual
    simplex from that basis (row indices of this A, the artificial rows L..L+m-1 included) and its
    inverse in the scaled rows (as returned here). A basis that was optimal for a subset of these
    rows with the same objective is dual feasible for all of them (adding rows keeps A_B^{-T} c
    >= 0), so after adding cuts only the pivots that repair the new rows are taken. Rows must
    keep their positions and contents between calls (the inverse is of the unit-norm rows; the
    right-hand-side scale may change).
    """
    L, m, Bsz = A.shape
    dtype = A.dtype
    tol = lp_tolerances(dtype)
    if max_pivots is None:
        max_pivots = max(4 * m, int(4 * m * np.sqrt(L + m)))
    sg = jax.lax.stop_gradient
    A0, b0, c0 = sg(A), sg(b), sg(c)

    # ---- scaling: unit rows, max|b| = 1, ||c|| = 1 (constants to autodiff)
    rn = jnp.sqrt(jnp.sum(A0 * A0, axis=1))  # (L, B)
    live = rn > 0
    rs = jnp.where(live, rn, 1.0)
    As = A0 / rs[:, None, :]
    bs_raw = b0 / rs
    dead_bad = jnp.any((~live) & (b0 > 0), axis=0)  # 0 >= b > 0: infeasible outright
    bs_raw = jnp.where(live, bs_raw, -1.0)  # dead rows: 0 >= -1, never violated
    sb = jnp.max(jnp.abs(jnp.where(live, bs_raw, 0.0)), axis=0)
    sb = jnp.where(sb > 0, sb, 1.0)
    bs = bs_raw / sb[None]
    cn = jnp.sqrt(jnp.sum(c0 * c0, axis=0))
    cs = c0 / jnp.where(cn > 0, cn, 1.0)[None]

    # ---- artificial rows s_i x_i >= -M, s_i = sign(c_i): the starting basis, y = |c| >= 0
    s = jnp.where(cs >= 0, 1.0, -1.0).astype(dtype)  # (m, B)
    eye = jnp.eye(m, dtype=dtype)
    Abox = eye[:, :, None] * s[:, None, :]  # (m, m, B): row i = s_i e_i
    Aall = jnp.concatenate([As, Abox], axis=0)  # (L + m, m, B)
    big = _BOX if np.dtype(dtype) == np.float64 else _BOX32
    ball = jnp.concatenate([bs, jnp.full((m, Bsz), -big, dtype)], axis=0)
    Lt = L + m

    basis0 = jnp.broadcast_to(jnp.arange(L, L + m, dtype=jnp.int32)[:, None], (m, Bsz))
    Binv0 = Abox  # (s_i e_i)^-1 = s_i e_i; Binv[i, j] with A_B Binv = I
    x0 = -big * s  # (m, B)
    y0 = jnp.abs(cs)
    if warm is not None:
        wb, wBinv, use = (sg(x) for x in warm)
        bBw = _gather_rows(ball, wb, Lt, dtype)
        xw = jnp.sum(wBinv * bBw[None, :, :], axis=1)
        yw = jnp.maximum(jnp.sum(wBinv * cs[:, None], axis=0), 0.0)
        basis0 = jnp.where(use[None], wb.astype(jnp.int32), basis0)
        Binv0 = jnp.where(use[None, None], wBinv, Binv0)
        x0 = jnp.where(use[None], xw, x0)
        y0 = jnp.where(use[None], yw, y0)
    done0 = dead_bad if active is None else dead_bad | ~sg(active)
    state0 = dict(basis=basis0, Binv=Binv0, x=x0, y=y0,
                  done=done0, infeas=dead_bad, it=jnp.zeros((), jnp.int32),
                  piv=jnp.zeros(Bsz, jnp.int32), ray_l=jnp.zeros(Bsz, jnp.int32))

    def viol_of(x):
        return ball - jnp.sum(Aall * x[None], axis=1)  # (Lt, B)

    def cond(st):
        return (st["it"] < max_pivots) & jnp.any(~st["done"])

    def body(st):
        basis, Binv, x, y = st["basis"], st["Binv"], st["x"], st["y"]
        v = viol_of(x)
        thr = tol["primal"]
        lstar = jnp.argmax(v, axis=0).astype(jnp.int32)  # most violated (Dantzig)
        vmax = jnp.max(v, axis=0)
        opt = vmax <= thr
        oh_l = _onehot(lstar, Lt, dtype)
        a = _sel(Aall, oh_l)  # (m, B) entering row
        alpha = jnp.sum(Binv * a[:, None, :], axis=0)  # alpha_j = sum_i Binv[i, j] a_i
        pos = alpha > tol["pivot"]
        ratio = jnp.where(pos, y / jnp.where(pos, alpha, 1.0), jnp.inf)
        rmin = jnp.min(ratio, axis=0)
        # ties (degenerate duals): the largest alpha among the near-minimal ratios (stability)
        near = pos & (ratio <= rmin[None] + 1e-12 * (1.0 + jnp.abs(rmin[None])))
        jstar = jnp.argmax(jnp.where(near, alpha, -jnp.inf), axis=0).astype(jnp.int32)
        ray = ~jnp.any(pos, axis=0)  # dual unbounded: primal infeasible (boxed LP)
        newly_done = opt | ray
        act = ~st["done"] & ~newly_done
        oh_j = _onehot(jstar, m, dtype)  # (m, B)
        aj = jnp.sum(alpha * oh_j, axis=0)
        theta = jnp.where(jnp.isfinite(rmin), rmin, 0.0)
        u = jnp.sum(Binv * oh_j[None], axis=1)  # column j*: (m, B)
        # Binv'[:, j] = Binv[:, j] - u alpha_j / alpha_j*  (j != j*);  Binv'[:, j*] = u / alpha_j*
        ajs = jnp.where(act, aj, 1.0)
        coef = (alpha - oh_j) / ajs[None]  # (m, B)
        Binv_n = Binv - u[:, None, :] * coef[None, :, :]
        y_n = jnp.where(oh_j > 0, theta[None], y - theta[None] * alpha)
        basis_n = jnp.where(oh_j > 0, lstar[None], basis)
        # x' = Binv' b_B'  (b_B' from the new basis)
        bBn = _gather_rows(ball, basis_n, Lt, dtype)  # (m, B)
        x_n = jnp.sum(Binv_n * bBn[None, :, :], axis=1)
        sel = act[None]
        return dict(
            basis=jnp.where(sel, basis_n, basis),
            Binv=jnp.where(act[None, None], Binv_n, Binv),
            x=jnp.where(sel, x_n, x),
            y=jnp.where(sel, y_n, y),
            done=st["done"] | newly_done,
            infeas=st["infeas"] | (~st["done"] & ray & ~opt),
            it=st["it"] + 1,
            piv=st["piv"] + act.astype(jnp.int32),
            ray_l=jnp.where(~st["done"] & ray & ~opt, lstar, st["ray_l"]),
        )

    st = jax.lax.while_loop(cond, body, state0)
    basis = st["basis"]

    # ---- polish at the final basis: x = A_B^{-1} b_B, y = A_B^{-T} c from the loop's inverse
    # and two steps of iterative refinement against the data (residuals checked below, so a
    # poor inverse can only make the certificate fail, never pass)
    AB = _gather_rows(Aall, basis, Lt, dtype)  # (m, m, B) rows of the basis
    bB = _gather_rows(ball, basis, Lt, dtype)
    Binv = st["Binv"]

    def mv(M, v):  # M (m, m, B) @ v (m, B)
        return jnp.sum(M * v[None], axis=1)

    def mtv(M, v):  # M^T @ v
        return jnp.sum(M * v[:, None], axis=0)

    xs = mv(Binv, bB)
    ys = mtv(Binv, cs)
    for _ in range(2):
        xs = xs + mv(Binv, bB - mv(AB, xs))
        ys = ys + mtv(Binv, cs - mtv(AB, ys))
    v = viol_of(xs)
    xmax = jnp.max(jnp.abs(xs), axis=0)
    # data-relative tolerances only (rows of unit norm, max|b| = 1, ||c|| = 1): a vertex far out
    # (|x| >> |b|) whose residuals are rounding noise of that size is not certified
    rtol = tol["primal"]
    eq_ok = jnp.all(jnp.abs(bB - mv(AB, xs)) <= rtol, axis=0)
    primal_ok = eq_ok & jnp.all(v <= rtol, axis=0)
    dual_ok = (jnp.all(ys >= -tol["dual"], axis=0)
               & jnp.all(jnp.abs(cs - mtv(AB, ys)) <= tol["dual"], axis=0))
    is_box = basis >= L
    box_binding = jnp.any(is_box & (ys > tol["dual"]), axis=0) | (xmax >= 0.5 * big)
    optimal = st["done"] & ~st["infeas"] & primal_ok & dual_ok & ~box_binding

    # Farkas ray at the final basis and the entering row: r_B = -A_B^{-T} a_l, r_l = 1
    oh_r = _onehot(st["ray_l"], Lt, dtype)
    ar = _sel(Aall, oh_r)
    alpha_r = mtv(Binv, ar)
    for _ in range(2):
        alpha_r = alpha_r + mtv(Binv, ar - mtv(AB, alpha_r))
    ray_ok = (jnp.all(alpha_r <= tol["pivot"] * 10, axis=0)
              & jnp.all(jnp.abs(ar - mtv(AB, alpha_r)) <= tol["dual"], axis=0))
    gap = _sel(ball, oh_r) - jnp.sum(ar * xs, axis=0)  # b_l - a_l x > 0
    ray_box = jnp.any(is_box & (alpha_r < -tol["pivot"] * 10), axis=0)
    infeasible = dead_bad | (st["infeas"] & ray_ok & (gap > tol["primal"]) & ~ray_box)

    status = jnp.where(optimal, OPTIMAL, jnp.where(infeasible, INFEASIBLE, NOT_CONVERGED))
    status = status.astype(jnp.int32)

    # ---- differentiable vertex: x* = A_B^{-1} b_B with the basis held fixed. x0 (the polished
    # value, unscaled) plus one Newton step whose inverse is a constant: the value is x0 (the
    # residual is ~0) and the derivative is A_B^{-1} (db_B - dA_B x0), the implicit-function
    # derivative at the vertex.
    sbasis = sg(basis)
    in_real = sbasis < L
    idx = jnp.where(in_real, sbasis, 0)
    ohr = _onehot_m(idx, L, dtype)  # (m, L, B)
    ABr = jnp.sum(ohr[:, :, None, :] * A[None], axis=1)  # (m, m, B), differentiable in A
    bBr = jnp.sum(ohr * b[None], axis=1)
    ok = status == OPTIMAL
    # zeros where not optimal (double-where): a NaN there would poison the cotangents of the
    # whole batch (0 * NaN) through the linear terms below
    x0 = sg(jnp.where(ok[None], xs * sb[None], 0.0))
    rsB = jnp.sum(ohr * rs[None], axis=1)  # row norms of the basis rows
    Minv = sg(jnp.where(ok[None, None], Binv / jnp.where(in_real, rsB, 1.0)[None], 0.0))
    corr = jnp.where(in_real & ok[None], bBr - mv(ABr, x0), 0.0)
    x = x0 + mv(Minv, corr)
    x = jnp.where(ok[None], x, jnp.nan)
    value = jnp.where(ok, jnp.sum(c * x, axis=0),
                      jnp.where(status == INFEASIBLE, jnp.inf, jnp.nan))
    res = jnp.max(v, axis=0)
    dual = ys * jnp.where(cn > 0, cn, 1.0)[None]
    return LPBatch(x=x, value=value, status=status, basis=basis, dual=dual, pivots=st["piv"],
                   primal_residual=res), Binv


def _onehot_m(idx, n, dtype):
    """(m, n, B) one-hot of idx (m, B)."""
    return (jnp.arange(n, dtype=idx.dtype)[None, :, None] == idx[:, None, :]).astype(dtype)


def _gather_rows(arr, idx, n, dtype):
    """arr (n, ..., B) at rows idx (m, B) -> (m, ..., B), by a one-hot contraction."""
    oh = _onehot_m(idx, n, dtype)  # (m, n, B)
    oh = oh.reshape(oh.shape[:2] + (1,) * (arr.ndim - 2) + oh.shape[2:])
    return jnp.sum(oh * arr[None], axis=1)
