"""Certified screening of a candidate batch: the exact scores of its best candidates only.

A search step that keeps only the n_elite best of B candidates (the cross-entropy method's
elites) does not need every candidate's exact score, only a proof that the others are worse.
At a finite stiffness ratio the exact minimal robust preload of a spatial grasp is an LP whose
row offsets c_l = max_n h_W(-A_n^T C_l^T) run over all 2^D stiffness corners n. Over a subset S
of the corners every maximum can only shrink, c_l(S) <= c_l, so the LP's feasible set
{f0 : G-bar f0 = 0, C_l f0 >= c_l(S)} contains the exact one and its minimum lb(S) is a lower
bound of the exact minimal preload (an infeasible subset LP proves the exact LP infeasible).

:func:`screened_kernel_scores` evaluates exactly in lower-bound order, a block at a time,
until the n_elite-th best exact value is below every lower bound not yet evaluated (with a
relative margin far above the LPs' round-off): the candidates left out are then provably worse
than every elite, and the elites (with their order, ties by index) equal those of scoring the
whole batch exactly. Exceptions, by construction rare: a subset LP that declares infeasibility
at the edge of its tolerance where the exact LP is (barely) feasible scores that candidate
+inf, as it would be scored if the exact LP failed to converge.

One compiled kernel serves every phase (the corner loop takes a traced number of corner
groups), so screening adds no compile time to a search step beyond its bookkeeping.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._soa_lp import INFEASIBLE, OPTIMAL
from ._soa_spatial import RANK_DEFICIENT

#: relative margin of the stopping test: the n_elite-th best exact value must be below
#: lb * (1 - margin) of every candidate left out (the LPs agree with HiGHS to ~1e-14 relative)
MARGIN = 1e-7


def _static_corners(D, n, seed=0):
    """n fixed corner patterns (distinct, pseudo-random, reproducible) of the 2^D corners."""
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(2 ** D, size=min(n, 2 ** D), replace=False)).astype(np.int32)


def frequent_corners(arg, n, fill):
    """The n corner patterns that occur most often in ``arg`` (any shape, int32), most frequent
    first (ties: the smaller pattern), completed from ``fill`` (static patterns) where ``arg``
    has fewer than n distinct values."""
    a = jnp.sort(arg.reshape(-1))
    N = a.shape[0]
    first = jnp.concatenate([jnp.ones(1, bool), a[1:] != a[:-1]])
    run = jnp.cumsum(first) - 1
    counts = jax.ops.segment_sum(jnp.ones(N, jnp.float32), run, num_segments=N)
    vals = jax.ops.segment_max(a, run, num_segments=N)
    cnt = jnp.concatenate([counts, jnp.full(fill.shape[0], 0.5, jnp.float32)])
    vals = jnp.concatenate([vals, jnp.asarray(fill, jnp.int32)])
    top = jax.lax.top_k(cnt, n)[1]
    return vals[top]


def screen_sizes(n_elite, D):
    """(block, n_corners) of :func:`screened_kernel_scores`: 16 candidates per kernel call (the
    exact rounds overshoot the elites by little) and 64 screening corners (at most a quarter
    of the 2^D). Measured, box k = 4, kappa = 10, 31 elites of 1024 in each of the default
    search's 10 iterations: 48-64 exact scores per batch (the 16 of the pilot included)."""
    return 16, min(64, 2 ** (D - 2))


def _lb_of(value, status):
    """A lower bound from a subset LP: its value where optimal, +inf where it proves the exact
    LP infeasible (infeasible, or rank deficient by the exact test's necessary part), -inf
    where it says nothing (not converged)."""
    return jnp.where(status == OPTIMAL, value,
                     jnp.where((status == INFEASIBLE) | (status == RANK_DEFICIENT), jnp.inf,
                               -jnp.inf))


def screened_kernel_scores(points, frames, mu, W, cfg_of, n_elite, allowed=None, sizes=None):
    """The search's candidate scores with certified screening (finite kappa, pyramid cones).

    Every kernel call is one block of candidates through one program
    (:func:`robustgrasp._soa_spatial._solve_block_groups` over a traced number of corner
    groups), in three phases of one loop:

    1. pilot: the first block, exactly (every corner), recording each row's arg-max corner;
       the ``n_corners`` most frequent of them (completed by fixed pseudo-random ones) form
       the screening set S (any S gives valid bounds; this one makes them tight, since the
       maximising corners of a batch's candidates are much alike);
    2. lower bounds lb(S) of every candidate (the LP over the corners of S);
    3. exact scores in lb order, a block at a time, until the n_elite-th best exact value is
       below every lower bound not evaluated (by the relative margin ``MARGIN``): every
       candidate left out is then provably worse than every elite.

    Args:
        points, frames, mu: (B, k, 3), (B, k, 3, 3), (B, k) candidate contacts.
        W: the kernel's wrench data; ``cfg_of(n)``: the kernel config for n grasps.
        n_elite: the number of best candidates that must be exact (static).
        allowed: (B,) bool or None; False: the candidate's score is +inf whatever its LP (a
            search constraint such as contact spacing), so it is never evaluated.
        sizes: (block, n_corners), default :func:`screen_sizes`.

    Returns:
        (value (B,), ok (B,), n_exact (), lb (B,), corners (n_corners,)): exact values where
        evaluated, +inf elsewhere (provably worse than the n_elite-th best, or proven
        infeasible); ``ok`` the exact feasibility where evaluated, "not proven infeasible"
        elsewhere; the candidates scored exactly; the lower bounds (the pilot's: exact); the
        screening corners.
    """
    from ._soa_spatial import _solve_block_groups

    B, k = points.shape[:2]
    D = 3 * k
    bs, n_corners = sizes or screen_sizes(n_elite, D)
    bs = min(bs, B)
    cfg = cfg_of(bs)
    na = 2 ** min(cfg.chunk, D - 1)
    NG = 2 ** D // na
    n_sg = -(-n_corners // na)
    n_corners = n_sg * na
    all_groups = jnp.arange(2 ** D, dtype=jnp.int32).reshape(NG, na)  # the scan's order
    fill = jnp.asarray(_static_corners(D, n_corners))
    allowed = jnp.ones(B, bool) if allowed is None else allowed

    def block(idx, bounds, corners):
        P = jnp.moveaxis(points[idx], 0, -1)
        F = jnp.moveaxis(frames[idx], 0, -1)
        m_ = jnp.moveaxis(mu[idx], 0, -1)
        screen = jnp.concatenate([corners.reshape(n_sg, na),
                                  jnp.zeros((NG - n_sg, na), jnp.int32)])
        groups = jnp.where(bounds, screen, all_groups)
        value, status, arg = _solve_block_groups(P, F, m_, W, cfg, groups,
                                                 jnp.where(bounds, n_sg, NG))
        ok = (status == OPTIMAL) & allowed[idx]
        lb = jnp.where(allowed[idx], _lb_of(value, status), jnp.inf)
        return jnp.where(ok, value, jnp.inf), ok, lb, arg

    return screen_loop(B, n_elite, bs, block, lambda arg: frequent_corners(arg, n_corners, fill),
                       jnp.zeros(n_corners, jnp.int32), points.dtype)


def screen_loop(B, n_elite, bs, block, pilot_aux, aux, dtype):
    """The loop of :func:`screened_kernel_scores` over blocks of ``bs`` candidates, one
    ``block`` call per iteration (one compiled kernel for every phase).

    ``block(idx (bs,) int32, bounds () bool, aux) -> (value, ok, lb, extra)``: with ``bounds``
    False the exact values (+inf where not ok) and feasibility of candidates ``idx``, with
    ``bounds`` True their lower bounds (+inf: proven infeasible, -inf: unknown) from ``aux``;
    ``pilot_aux(extra)`` of the pilot (the first block, scored exactly) is the ``aux`` of every
    later call. Returns (value (B,), ok (B,), n_exact (), lb (B,), aux).
    """
    nb = -(-B // bs)
    ar = jnp.arange(bs, dtype=jnp.int32)

    def stop_test(val, key, order, pos):
        kth = -jax.lax.top_k(-val, n_elite)[0][-1]
        nxt = jnp.concatenate([key[order], jnp.full(1, jnp.inf, dtype)])[jnp.minimum(pos, B)]
        return (kth < nxt - MARGIN * jnp.abs(nxt)) | (nxt == jnp.inf)

    def body(st):
        phase, j, pos = st["phase"], st["j"], st["pos"]
        idx = jnp.where(phase == 0, jnp.minimum(ar, B - 1), jnp.where(
            phase == 1, jnp.minimum(ar + j * bs, B - 1),
            st["order"][jnp.minimum(pos + ar, B - 1)]))
        v, o, lbv, extra = block(idx, phase == 1, st["aux"])
        st = dict(st)
        exact = phase != 1
        st["val"] = jnp.where(exact, st["val"].at[idx].set(v), st["val"])
        st["ok"] = jnp.where(exact, st["ok"].at[idx].set(o), st["ok"])
        done = jnp.where(exact, st["done"].at[idx].set(True), st["done"])
        st["done"] = done
        st["aux"] = jax.lax.cond(phase == 0, lambda: pilot_aux(extra), lambda: st["aux"])
        # an exact value is its own bound; a bound never replaces an exact value
        lb = jnp.where(exact, st["lb"].at[idx].set(v), st["lb"].at[idx].set(
            jnp.where(done[idx], st["lb"][idx], lbv)))
        st["lb"] = lb
        last_lb = (phase == 1) & (j == nb - 1)
        key = jnp.where(done, jnp.inf, lb)  # evaluated or proven infeasible: last
        order = jax.lax.cond(last_lb, lambda: jnp.argsort(key).astype(jnp.int32),
                             lambda: st["order"])
        pos = jnp.where(phase == 2, pos + bs, 0)
        st["order"], st["pos"] = order, pos
        st["stop"] = jax.lax.cond((phase == 2) | last_lb,
                                  lambda: stop_test(st["val"], key, order, pos),
                                  lambda: jnp.bool_(False))
        st["phase"] = jnp.where(phase == 0, 1, jnp.where(last_lb, 2, phase))
        st["j"] = jnp.where(phase == 1, j + 1, j)
        return st

    init = dict(phase=jnp.int32(0), j=jnp.int32(0), pos=jnp.int32(0),
                val=jnp.full(B, jnp.inf, dtype), ok=jnp.zeros(B, bool),
                done=jnp.zeros(B, bool), lb=jnp.full(B, -jnp.inf, dtype), aux=aux,
                order=jnp.arange(B, dtype=jnp.int32), stop=jnp.bool_(False))
    st = jax.lax.while_loop(lambda st: ~st["stop"], body, init)
    ok = jnp.where(st["done"], st["ok"], st["lb"] < jnp.inf)
    return st["val"], ok, jnp.sum(st["done"]).astype(jnp.int32), st["lb"], st["aux"]
