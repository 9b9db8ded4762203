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
infeasible instances when measured) and scipy HiGHS (exact and the reference in tests, but neither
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

from ._linalg import safe_solve_lead
from ._numerics import tolerances

__all__ = ["LPSolution", "solve_lp", "n_bases"]


@dataclasses.dataclass(frozen=True)
class LPSolution:
    """x (n,), value (), feasible (), optimal () (certified by primal and dual feasibility),
    large (): no point meets the constraints to ``atol``, but one meets them to a tolerance
    relative to its own size (the LP is then infeasible, or its solutions are so large that their
    round-off exceeds ``atol``: either way, no answer can be certified)."""

    x: jax.Array
    value: jax.Array
    feasible: jax.Array
    optimal: jax.Array
    large: jax.Array


jax.tree_util.register_dataclass(
    LPSolution, data_fields=["x", "value", "feasible", "optimal", "large"], meta_fields=[]
)


def n_bases(n_constraints: int, n_vars: int) -> int:
    return math.comb(n_constraints, n_vars)


@functools.cache
def _bases(L: int, n: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(L), n)), dtype=np.int32)


def _rel_tol(dtype) -> float:
    # relative violation of a "large" point: 1e3 eps (2e-13 in float64), 10 eps (float32)
    return tolerances(dtype).near


def _violation(A, b, x):
    """max_l (b_l - A_l x) / (|b_l| + ||A_l|| ||x|| + tiny), the relative constraint violation."""
    res = b - A @ x
    scale = jnp.abs(b) + jnp.linalg.norm(A, axis=-1) * jnp.linalg.norm(x) + jnp.finfo(A.dtype).tiny
    return jnp.max(res / scale)


def _solve_basis(A_S, b_S, return_inverse=False):
    """x = A_S^{-1} b_S with a double where on singular bases; returns (x, ok[, inverse])."""
    return safe_solve_lead(A_S, b_S, return_inverse=return_inverse)


def _dual_tol(dtype) -> float:
    return tolerances(dtype).dual


def _lp_vertex(c, A, b, atol):
    L, n = A.shape
    S = _bases(L, n)  # (B, n)
    x, ok, inv = _solve_basis(A[S], b[S], return_inverse=True)  # (B, n)
    sg = jax.lax.stop_gradient
    res = sg(b[None, :] - x @ A.T)  # (B, L)
    scale = sg(
        jnp.abs(b)[None, :]
        + jnp.linalg.norm(A, axis=-1)[None, :] * jnp.linalg.norm(x, axis=-1, keepdims=True)
        + jnp.finfo(A.dtype).tiny
    )
    # feasible: every residual within atol, in the units of b (not relative to x: a relative
    # test accepts any point far enough out along a direction of near-feasibility)
    feas = ok & jnp.all(res <= atol, axis=-1)
    near = ok & jnp.all(res <= _rel_tol(A.dtype) * scale, axis=-1)
    vals = jnp.where(feas, x @ c, jnp.inf)
    vbest = jnp.min(vals)
    # Dual certificate: a basis with A_S^T y = c, y >= 0 proves optimality. At a degenerate
    # vertex only some of the bases through it have y >= 0, so look at every basis attaining
    # the optimum and prefer a dual-feasible one (its gradient is then a valid one-sided one).
    y = jnp.einsum("bji,j->bi", inv, c)  # (A_S^{-1})^T c
    dtol = _dual_tol(A.dtype) * (jnp.linalg.norm(c) + 1.0)
    at_opt = feas & (vals <= vbest + dtol * (jnp.abs(vbest) + 1.0))
    dual_ok = at_opt & jnp.all(y >= -dtol, axis=-1)
    best = jnp.where(jnp.any(dual_ok), jnp.argmax(dual_ok), jnp.argmin(vals))
    xb = x[best]
    feasible = feas[best]
    optimal = feasible & jnp.any(dual_ok)
    large = ~jnp.any(feas) & jnp.any(near)
    return LPSolution(xb, jnp.where(feasible, xb @ c, jnp.inf), feasible, optimal, large)


def _lp_ipm(c, A, b, atol, max_iter=60):
    """The IPM on the equivalent LP with unit-norm rows and |b| <= 1 (x = sb x_scaled).

    (Zero rows, the trivial 0 >= -1 slots of the cutting planes, keep scale 1 and do not set sb.)

    Unscaled, qpax failed to find any feasible point on real preload LPs whose rows mix forces
    and lever arms of 0.05 m and whose optimum is ~1e3 N (planar k = 4, max objective: 2 of 64
    grasps reported infeasible though HiGHS solves them); scaled, it solves them. The scales are
    constants to autodiff: the polished vertex A_S^-1 b_S does not depend on them.

    Every point returned is checked against the *unscaled* constraints with the absolute
    tolerance ``atol`` (units of b): the IPM's own convergence tests are relative to |x| and pass
    a huge x on a nearly feasible, infeasible problem.
    """
    sg = jax.lax.stop_gradient
    norm = sg(jnp.linalg.norm(A, axis=-1))
    live = norm > 0  # empty slots (0 >= -1, the cutting-plane reserve) keep their scale
    s = jnp.where(live, norm, 1.0)
    sb = sg(jnp.max(jnp.where(live, jnp.abs(b) / s, 0.0))) + 1.0
    As, bs = A / s[:, None], b / (s * sb)
    x_ipm, z = _qpax(c, As, bs, max_iter)
    x_ipm = x_ipm * sb

    def resid(x):
        return sg(jnp.max(b - A @ x))

    # certificate of the interior point itself: dual feasible (z >= 0, A^T z = c) and a small
    # duality gap c.x - b.z (scaled problem)
    gap_tol = tolerances(A.dtype).ipm_gap
    cnorm = jnp.linalg.norm(c) + 1.0
    xs = x_ipm / sb
    dual_ok = (
        jnp.all(z >= -gap_tol * cnorm)
        & (jnp.linalg.norm(As.T @ z - c) <= gap_tol * cnorm)
        & (jnp.abs(c @ xs - bs @ z) <= gap_tol * (jnp.abs(c @ xs) + 1.0))
    )
    # polish: the n constraints with the smallest normalised slack form the candidate basis;
    # a second candidate takes the next-smallest row in place of the n-th (degenerate optima,
    # e.g. a repeated contact, tie several rows at the optimum)
    slack = As @ xs - bs
    order = jnp.argsort(slack)
    n = A.shape[1]
    cands = jnp.stack([order[:n], order[:n].at[n - 1].set(order[n])])
    xc, okc = _solve_basis(A[cands], b[cands])  # (2, n)
    yc, oky = _solve_basis(jnp.swapaxes(A[cands], -1, -2), jnp.broadcast_to(c, (2, n)))
    feas_c = okc & (jax.vmap(resid)(xc) <= atol)
    pol_c = feas_c & oky & jnp.all(yc >= -_dual_tol(A.dtype) * cnorm, axis=-1)
    pick = jnp.where(pol_c[0], 0, jnp.where(pol_c[1], 1, jnp.where(feas_c[0], 0, 1)))
    x_pol, polished, feas_pol = xc[pick], pol_c[pick], feas_c[pick]
    ipm_feas = resid(x_ipm) <= atol
    # The polished vertex carries exact gradients; otherwise the IPM point, when it meets the
    # constraints to atol (gradients then flow only through the active rows' right-hand sides).
    use_pol = polished | (feas_pol & ~ipm_feas)
    x = jnp.where(use_pol, x_pol, x_ipm)
    feasible = feas_pol | ipm_feas
    optimal = polished | (ipm_feas & dual_ok & ~use_pol)
    large = ~feasible & (_violation(A, b, x_ipm) <= 1e3 * _rel_tol(A.dtype))
    return LPSolution(x, jnp.where(feasible, x @ c, jnp.inf), feasible, optimal, large)


def _qpax(c, A, b, max_iter):
    """qpax's primal-dual interior point on min c.x s.t. A x >= b (Q = 0): (x, z)."""
    import qpax

    L, n = A.shape
    sg = jax.lax.stop_gradient
    Q = jnp.zeros((n, n), A.dtype)
    # QR, not qpax's default Cholesky: on degenerate preload LPs (several rows tied at the
    # optimum, e.g. planar k = 5 with the max objective) the Cholesky factor of
    # G^T diag(z / s) G broke down and every iterate was NaN, reporting feasible LPs infeasible
    with jax.numpy_rank_promotion("allow"):  # qpax broadcasts implicitly inside
        out = qpax.solve_qp(
            Q, sg(c), jnp.zeros((0, n), A.dtype), jnp.zeros((0,), A.dtype), -sg(A), -sg(b),
            solver_tol=tolerances(A.dtype).ipm_solver, max_iter=max_iter,
            linear_solver=qpax.LinearSolver.QR,
        )
    return sg(out[0]), sg(out[2])


def solve_lp(c, A, b, method: str = "auto", max_bases: int = 6000, atol=None) -> LPSolution:
    """min c.x subject to A x >= b (x free), for a bounded-below LP whose feasible set has a vertex.

    Args:
        c: (n,) objective.
        A: (L, n) constraint matrix (full column rank, so a nonempty feasible set has a vertex).
        b: (L,) right-hand side.
        method: ``"vertex"``, ``"ipm"`` or ``"auto"`` (vertex enumeration when C(L, n) <=
            ``max_bases``, else interior point + polish).
        atol: () feasibility tolerance on every residual b_l - A_l x, in the units of b (the
            preload LPs pass :func:`robustgrasp._numerics.lp_rtol` times the load scale, in N);
            default 1e3 eps (|b|_max + 1).

    Returns:
        :class:`LPSolution`. ``feasible`` is False when no vertex is feasible (the LP is then
        infeasible: with full column rank a nonempty polyhedron has a vertex); ``value`` is +inf.
    """
    L, n = A.shape
    if atol is None:
        atol = _rel_tol(A.dtype) * (jnp.max(jnp.abs(b)) + 1.0)
    atol = jax.lax.stop_gradient(jnp.asarray(atol, A.dtype))
    if method == "auto":
        method = "vertex" if n_bases(L, n) <= max_bases else "ipm"
    if method == "vertex":
        if n_bases(L, n) > 10 * max_bases:
            raise ValueError(
                f"method: vertex enumeration over C({L}, {n}) = {n_bases(L, n)} bases is too "
                "large; use method='ipm'"
            )
        return _lp_vertex(c, A, b, atol)
    if method == "ipm":
        return _lp_ipm(c, A, b, atol)
    raise ValueError(f"method: unknown LP method {method!r}; expected 'auto', 'vertex' or 'ipm'")
