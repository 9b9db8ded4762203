"""Tiny dense linear programs, jit/vmap/grad-able: min c.x s.t. A x >= b.

The preload LPs of robustgrasp have a handful of variables (the null-space coordinates of the
preload, D - r of them) and a few dozen constraints, and synthesis solves 10^5 of them per second.
Two exact methods, chosen by measurement (benchmarks/bench_preload.py, README):

* ``"vertex"``: enumerate every basis (n active constraints out of L), solve each n x n system,
  keep the best feasible one. Exact, branch-free, fully vectorised; the fastest by far while
  C(L, n) is small (planar k = 3: 20 bases of 3 x 3). Degenerate bases are masked with a double
  where.
* ``"ipm"``: qpax's primal-dual interior point (Q = 0), then a *polish*: the n constraints with the
  smallest normalised slack define a vertex, solved exactly, and accepted only if it is primal
  feasible and its duals are >= 0 (an optimality certificate). Used when C(L, n) is large.

Both differentiate through the optimal basis: x* = A_S^{-1} b_S, which is implicit differentiation
of the KKT conditions at a non-degenerate vertex (jaxopt's ``custom_root`` would give the same).
Rejected: jaxopt BoxOSQP (unmaintained; needed up to 4000 iterations and diverged silently on
infeasible instances, issue 3) and scipy HiGHS (exact and the reference in tests, but neither
jittable nor batched: ~1 ms per LP).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import singular_tol

__all__ = ["LPSolution", "solve_lp", "n_bases"]


@dataclasses.dataclass(frozen=True)
class LPSolution:
    """x (n,), value (), feasible (), optimal () (certified by primal and dual feasibility)."""

    x: jax.Array
    value: jax.Array
    feasible: jax.Array
    optimal: jax.Array


jax.tree_util.register_dataclass(
    LPSolution, data_fields=["x", "value", "feasible", "optimal"], meta_fields=[]
)


def n_bases(n_constraints: int, n_vars: int) -> int:
    return math.comb(n_constraints, n_vars)


@functools.cache
def _bases(L: int, n: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(L), n)), dtype=np.int32)


def _feas_tol(dtype) -> float:
    # relative violation accepted for a vertex: 1e3 eps (2e-13 in float64, 1e-4 in float32)
    return singular_tol(dtype)


def _violation(A, b, x):
    """max_l (b_l - A_l x) / (|b_l| + ||A_l|| ||x|| + 1e-30), the relative constraint violation."""
    res = b - A @ x
    scale = jnp.abs(b) + jnp.linalg.norm(A, axis=-1) * jnp.linalg.norm(x) + jnp.finfo(A.dtype).tiny
    return jnp.max(res / scale)


def _solve_basis(A_S, b_S, return_inverse=False):
    """x = A_S^{-1} b_S with a double where on singular bases; returns (x, ok[, inverse])."""
    from ._bound import _hadamard_ratio, _inv

    n = A_S.shape[-1]
    ok = _hadamard_ratio(A_S) > singular_tol(A_S.dtype)
    eye = jnp.eye(n, dtype=A_S.dtype)
    M = jnp.where(ok[..., None, None], A_S, eye)
    inv = _inv(M) if n <= 3 else jnp.linalg.inv(M)
    x = jnp.where(ok[..., None], jnp.einsum("...ij,...j->...i", inv, b_S), 0.0)
    return (x, ok, inv) if return_inverse else (x, ok)


def _dual_tol(dtype) -> float:
    return float(np.sqrt(np.finfo(np.dtype(dtype)).eps))


def _lp_vertex(c, A, b):
    L, n = A.shape
    S = _bases(L, n)  # (B, n)
    x, ok, inv = _solve_basis(A[S], b[S], return_inverse=True)  # (B, n)
    tol = _feas_tol(A.dtype)
    res = b[None, :] - x @ A.T  # (B, L)
    scale = (
        jnp.abs(b)[None, :]
        + jnp.linalg.norm(A, axis=-1)[None, :] * jnp.linalg.norm(x, axis=-1, keepdims=True)
        + jnp.finfo(A.dtype).tiny
    )
    feas = ok & jnp.all(res <= tol * scale, axis=-1)
    vals = jnp.where(feas, x @ c, jnp.inf)
    vbest = jnp.min(vals)
    # Dual certificate: a basis with A_S^T y = c, y >= 0 proves optimality. At a degenerate
    # vertex only some of the bases through it have y >= 0, so look at every basis attaining
    # the optimum and prefer a dual-feasible one (its gradient is then a valid one-sided one).
    y = jnp.einsum("bji,j->bi", inv, c)  # (A_S^{-1})^T c
    dtol = _dual_tol(A.dtype) * (jnp.linalg.norm(c) + 1.0)
    near = feas & (vals <= vbest + dtol * (jnp.abs(vbest) + 1.0))
    dual_ok = near & jnp.all(y >= -dtol, axis=-1)
    best = jnp.where(jnp.any(dual_ok), jnp.argmax(dual_ok), jnp.argmin(vals))
    xb = x[best]
    feasible = feas[best]
    optimal = feasible & jnp.any(dual_ok)
    return LPSolution(xb, jnp.where(feasible, xb @ c, jnp.inf), feasible, optimal)


def _lp_ipm(c, A, b, max_iter=60):
    """The IPM on the equivalent LP with unit-norm rows and |b| <= 1 (x = sb x_scaled).

    (Zero rows, the trivial 0 >= -1 slots of the cutting planes, keep scale 1 and do not set sb.)

    Unscaled, qpax failed to find any feasible point on real preload LPs whose rows mix forces
    and lever arms of 0.05 m and whose optimum is ~1e3 N (planar k = 4, max objective: 2 of 64
    grasps reported infeasible though HiGHS solves them); scaled, it solves them. The scales are
    constants to autodiff: the polished vertex A_S^-1 b_S does not depend on them.
    """
    sg = jax.lax.stop_gradient
    norm = sg(jnp.linalg.norm(A, axis=-1))
    live = norm > 0  # empty slots (0 >= -1, the cutting-plane reserve) keep their scale
    s = jnp.where(live, norm, 1.0)
    sb = sg(jnp.max(jnp.where(live, jnp.abs(b) / s, 0.0))) + 1.0
    sol = _lp_ipm_scaled(c, A / s[:, None], b / (s * sb), max_iter)
    x = sol.x * sb
    return LPSolution(x, jnp.where(sol.feasible, x @ c, jnp.inf), sol.feasible, sol.optimal)


def _lp_ipm_scaled(c, A, b, max_iter):
    import qpax

    L, n = A.shape
    sg = jax.lax.stop_gradient
    Q = jnp.zeros((n, n), A.dtype)
    with jax.numpy_rank_promotion("allow"):  # qpax broadcasts implicitly inside
        out = qpax.solve_qp(
            Q, sg(c), jnp.zeros((0, n), A.dtype), jnp.zeros((0,), A.dtype), -sg(A), -sg(b),
            solver_tol=1e-9 if A.dtype == jnp.float64 else 1e-5, max_iter=max_iter,
        )
    x_ipm, z = out[0], out[2]
    tol = _feas_tol(A.dtype)
    # certificate of the interior point itself: primal feasible, dual feasible (z >= 0,
    # A^T z = c) and a small duality gap c.x - b.z
    gap_tol = 1e-7 if A.dtype == jnp.float64 else 1e-3
    cnorm = jnp.linalg.norm(c) + 1.0
    ipm_ok = (
        (_violation(A, b, x_ipm) <= 1e3 * tol)
        & jnp.all(z >= -gap_tol * cnorm)
        & (jnp.linalg.norm(A.T @ z - c) <= gap_tol * cnorm)
        & (jnp.abs(c @ x_ipm - b @ z) <= gap_tol * (jnp.abs(c @ x_ipm) + 1.0))
    )
    # polish: the n constraints with the smallest normalised slack form the candidate basis
    slack = (sg(A) @ x_ipm - sg(b)) / (jnp.linalg.norm(sg(A), axis=-1) + jnp.finfo(A.dtype).tiny)
    act = jnp.argsort(slack)[:n]
    x, ok = _solve_basis(A[act], b[act])
    feasible = ok & (_violation(A, b, x) <= tol)
    y, ok_y = _solve_basis(A[act].T, c)
    polished = feasible & ok_y & jnp.all(y >= -_dual_tol(A.dtype) * cnorm)
    # The polished vertex carries exact gradients; otherwise the certified IPM point is used
    # (gradients then flow only through the active rows' right-hand sides, see below).
    x = jnp.where(polished, x, x_ipm)
    optimal = polished | ipm_ok
    feasible = polished | (_violation(A, b, x_ipm) <= 1e3 * tol)
    return LPSolution(x, jnp.where(feasible, x @ c, jnp.inf), feasible, optimal)


def solve_lp(c, A, b, method: str = "auto", max_bases: int = 6000) -> LPSolution:
    """min c.x subject to A x >= b (x free), for a bounded-below LP whose feasible set has a vertex.

    Args:
        c: (n,) objective.
        A: (L, n) constraint matrix (full column rank, so a nonempty feasible set has a vertex).
        b: (L,) right-hand side.
        method: ``"vertex"``, ``"ipm"`` or ``"auto"`` (vertex enumeration when C(L, n) <=
            ``max_bases``, else interior point + polish).

    Returns:
        :class:`LPSolution`. ``feasible`` is False when no vertex is feasible (the LP is then
        infeasible: with full column rank a nonempty polyhedron has a vertex); ``value`` is +inf.
    """
    L, n = A.shape
    if method == "auto":
        method = "vertex" if n_bases(L, n) <= max_bases else "ipm"
    if method == "vertex":
        if n_bases(L, n) > 10 * max_bases:
            raise ValueError(
                f"method: vertex enumeration over C({L}, {n}) = {n_bases(L, n)} bases is too "
                "large; use method='ipm'"
            )
        return _lp_vertex(c, A, b)
    if method == "ipm":
        return _lp_ipm(c, A, b)
    raise ValueError(f"method: unknown LP method {method!r}; expected 'auto', 'vertex' or 'ipm'")
