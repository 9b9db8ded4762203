"""Robust grasp synthesis: where k contacts should touch an object and how hard to preload them.

The paper (Rimon, Burdick & Omata) chooses preloads for given contacts and names contact placement
as future work. Here the contact *parameters* (boundary coordinates of a :mod:`robustgrasp.shapes`
shape) are the decision variables and the objective is the exact minimal robust preload of F4:

    required_preload(params) = min objective(f0)  s.t.  G-bar f0 = 0,  f0 + b in FC for every bound
                               point b at every wrench of W (Lemma 5.1 with F3),

a tiny LP per placement, scored for thousands of candidates at once by the batch-last kernel of
:mod:`robustgrasp._batched` (the same LP as :func:`robustgrasp.min_preload`; for the ``"max"``
objective with the epigraph variable eliminated: planar k = 3 solves 71 systems of 3 x 3 per
candidate). The optimum is read at its basis, x* = A_B^{-1} b_B, so gradients with respect to the
geometry are implicit differentiation of the KKT conditions at the optimal vertex (piecewise
smooth; the objective has kinks where the optimal basis changes). Measured
(benchmarks/bench_synthesis.py, 2 shared CPU cores, float64, ellipse k = 3, |W| = 8): 1.6-1.9e5
exact candidates/s for the max objective (4e4 with XLA's default compiler options, see
:func:`robustgrasp._numerics.soa_jit`), warm certified design ~0.2 s.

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
  its moments cleared and a halved step size. So is a step whose value jumps by more than
  ``_JUMP`` = 10x the start's best: at kappa = inf the value is discontinuous at degenerate
  placements (F5), where the gradient is finite but meaningless, and such a step lands on the
  wrong side of a jump rather than down a slope.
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

from ._batched import _Config, _make_config, evaluate_blocks
from ._contacts import Contacts
from ._numerics import default_float, is_traced, soa_jit
from ._robust import PreloadResult, _cone_rows
from ._wrenches import WrenchSet

__all__ = [
    "Constraints",
    "GraspDesign",
    "required_preload",
    "grasp_preload",
    "synthesize",
]

#: a gradient step whose value exceeds this multiple of the start's best is rejected (the kappa =
#: inf value jumps by orders of magnitude at degenerate placements; smooth steps change it by %)
_JUMP = 10.0


def _contacts_batch(shape, params, mu, model):
    return jax.vmap(lambda u: shape.contacts(u, mu, model))(params)


def _evaluate(params, shape, mu, wrenches, cfg):
    """(value, feasible, forces, status, violation, tol_newton, safety_factor) for a batch of
    contact parameters (B, k[, 2])."""
    # margins hook: a shape wrapped by robustgrasp._margins.PlacementSamples scores the worst
    # of its perturbed placements per candidate
    worst = getattr(shape, "evaluate_worst", None)
    if worst is not None:
        return worst(params, mu, wrenches, cfg, _evaluate)
    return evaluate_blocks(lambda q: _contacts_batch(shape, q, mu, cfg.model), params, wrenches,
                           cfg)


def _check_params(params, shape, k=None):
    if not hasattr(shape, "boundary") or not hasattr(shape, "param_dim"):
        raise ValueError(f"shape: expected a robustgrasp.shapes shape, got {type(shape).__name__}")
    try:
        p = jnp.asarray(params, default_float())
    except (TypeError, ValueError) as e:
        raise ValueError(f"params: expected an array of numbers ({e})") from None
    if not is_traced(p) and not np.all(np.isfinite(np.asarray(p))):
        raise ValueError("params: contain NaN or inf")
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
    if not is_traced(mu):
        try:
            m = np.asarray(mu, np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"mu: expected a number or (k,) numbers, got {mu!r}") from None
        if m.ndim > 1 or (m.ndim == 1 and m.shape[0] != p.shape[0]):
            raise ValueError(f"mu: expected a scalar or shape ({p.shape[0]},), got {m.shape}")
        if not np.all(np.isfinite(m)) or np.any(m < 0):
            raise ValueError(f"mu: friction coefficients must be finite and >= 0, got {mu}")
    if not isinstance(wrenches, WrenchSet) or wrenches.dim != (3 if shape.dim == 2 else 6):
        raise ValueError(f"wrenches: expected a WrenchSet of dimension "
                         f"{3 if shape.dim == 2 else 6} for this shape")
    cfg = _make_config(shape, p.shape[0], model, stiffness_ratio, objective, cone, facets,
                       include_unloaded, mu, method)
    out = _evaluate(p[None], shape, mu, wrenches, cfg)
    value, feasible, forces, status, viol, tol, factor = (o[0] for o in out)
    return PreloadResult(forces=forces, value=value, feasible=feasible, status=status,
                         violation=viol, tol_newton=tol, safety_factor=factor)


def required_preload(params, shape, wrenches, mu, stiffness_ratio=math.inf, objective="max",
                     model="point", cone="pyramid", facets=8, include_unloaded=True,
                     method="auto", infeasible_value=math.inf):
    """The exact minimal robust preload [N] at contact parameters ``params`` (the synthesis
    objective). Pure and jit/vmap/grad-able in ``params``.

    Where the grasp cannot resist W the value is ``infeasible_value`` (default +inf) with a zero
    gradient: an optimiser must start feasible or handle the flag; :func:`grasp_preload` returns
    the feasibility flag and the preload forces too. Pass e.g. ``infeasible_value=1e6`` for a
    finite penalty (still with zero gradient). Arguments as :func:`grasp_preload`.

    Gradients: exact where the value is smooth (the optimal basis is locally constant). At
    ``stiffness_ratio=math.inf`` the value is *discontinuous* at degenerate placements (F5: a
    support exactly singular there, e.g. three concurrent lines of action, becomes a huge vertex
    under any perturbation: Example 3's triangle goes from 8.85 N to ~1e10 N one 1e-9 step away),
    and ``jax.grad`` there returns a finite number that says nothing about the jump. A finite
    ``stiffness_ratio`` (e.g. 10 or 1000) makes the value continuous; :func:`synthesize`'s
    gradient search rejects steps whose value jumps by more than 10x.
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
    try:
        iv = np.asarray(regions, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"regions: expected planar intervals (lo, hi), got {regions!r}"
                         ) from None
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
    try:
        bx = np.asarray(regions, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"regions: expected spatial boxes ((u1_lo, u1_hi), (u2_lo, u2_hi)), got "
                         f"{regions!r}") from None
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
    value, feasible = _evaluate(params, shape, mu, W, cfg)[:2]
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


@soa_jit(static_argnames=("cfg", "space", "n", "n_elite"))
def _cem_step(key, mean, std, shape, mu, W, cfg, space, n, n_elite, first):
    """One CEM iteration: sample n latents, score them exactly, refit to the n_elite best.

    ``first`` (traced, so the first and later iterations share one compile): sample the
    admissible set uniformly instead of the Gaussian.
    """
    k1, _ = jax.random.split(key)
    dt = mean.dtype
    z0 = _initial_latent(k1, n, space, shape, dt)
    eps = jax.random.normal(k1, (n,) + mean.shape, dt)
    z = jnp.where(first, z0, mean[None] + std[None] * eps)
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

    A step is kept only if the new point is feasible, meets the constraints and its value does
    not jump above _JUMP x the best (a kappa = inf discontinuity); otherwise the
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
        # rejected: back to the best point, moments cleared, step halved. A jump by more than
        # _JUMP x is a discontinuity (kappa = inf, F5), not a slope: rejected too.
        rej = ~ok | (vals > _JUMP * best_v)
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


@functools.partial(jax.jit, static_argnames=("space", "model"))
def _final_jit(z, shape, mu, space, model):
    """The best latent's parameters and contacts (one compile; eagerly it is ~40 small ones)."""
    params = _latent_to_params(z[None], space, shape)[0]
    return params, shape.contacts(params, mu, model)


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
    margins: Any = dataclasses.field(default=None, metadata=dict(static=True))  # margins hook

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
        if self.margins is not None:  # margins hook
            d["margins"] = self.margins.to_dict()
        return d

    def __repr__(self):
        return f"GraspDesign(status={self.status!r}, value={float(self.value):.6g}, " \
               f"method={self.method!r})"


jax.tree_util.register_dataclass(
    GraspDesign,
    data_fields=["params", "contacts", "preload", "value", "margin", "history", "shape",
                 "wrenches", "mu"],
    meta_fields=["status", "certificate", "message", "method", "objective", "stiffness_ratio",
                 "model", "time", "evaluations", "margins"],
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
    try:
        mu_arr = np.broadcast_to(np.asarray(mu, np.float64), (n_contacts,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"mu: expected a number or {n_contacts} numbers >= 0, got {mu!r}"
                         ) from None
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
    margins=None,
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
        margins: safety margins the design must meet: a :class:`robustgrasp.MarginSpec`, a dict
            of its fields (``load_factor``, ``friction_factor``, ``placement_tolerance`` [m],
            ...), or True for :meth:`robustgrasp.MarginSpec.recommended` (load x1.5, friction
            mu / 1.25). The search then optimises against load_factor * W and
            mu / friction_factor (and the worst of perturbed placements for a placement
            tolerance), and the returned design carries ``design.margins``, a
            :class:`robustgrasp.Margins` against the given W and mu.

    Returns:
        A :class:`GraspDesign`. Its ``status`` is ``"certified"`` when the float64 certificate
        holds, ``"infeasible"`` when no sampled or refined placement could resist W.
    """
    if margins is not None and margins is not False:  # margins hook (robustgrasp._margins)
        from ._margins import synthesize_with_margins

        return synthesize_with_margins(synthesize, dict(locals()))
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
        if isinstance(val, (bool, np.bool_)) or not isinstance(val, (int, np.integer)) \
                or val < (0 if name == "steps" else 1):
            raise ValueError(f"{name}: expected a positive int, got {val!r}")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed: expected an int, got {seed!r}")
    for name, val, lo, hi in (("lr", lr, 0.0, math.inf), ("elite_fraction", elite_fraction, 0.0,
                                                             1.0)):
        try:
            v = float(val)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a number, got {val!r}") from None
        if not (math.isfinite(v) and lo < v <= hi):
            raise ValueError(f"{name}: expected a finite number in ({lo:g}, {hi:g}], got {val!r}")
    if objective not in ("max", "sum"):
        raise ValueError(f"objective: expected 'max' or 'sum', got {objective!r}")
    if model not in ("point", "frictionless"):
        raise ValueError(f"model: expected 'point' or 'frictionless', got {model!r}")
    if not isinstance(progress, (bool, np.bool_)):
        raise ValueError(f"progress: expected True or False, got {progress!r}")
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
                                            space, n, n_elite, jnp.asarray(first))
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
    params, contacts = _final_jit(best_z, shape, jnp.asarray(mu_arr, dtype), space, model)
    params = np.asarray(params, np.float64)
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
