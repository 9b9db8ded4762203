"""Robust grasp synthesis: where k contacts should touch an object and how hard to preload them.

The paper (Rimon, Burdick & Omata) chooses preloads for given contacts and names contact placement
as future work. Here the contact *parameters* (boundary coordinates of a :mod:`robustgrasp.shapes`
shape, and optionally each spatial finger's frame angle about its normal) are the decision
variables and the objective is the exact minimal robust preload:

    required_preload(params) = min objective(f0)  s.t.  G-bar f0 = 0,  f0 + b in FC for every bound
                               point b at every wrench of W (Lemma 5.1),

where each bound corner is linear in w, so its worst case over a polytope W is at a vertex (over
an ellipsoid, the closed-form support function). It is a tiny LP per placement, scored for
thousands of candidates at once by a batch-last kernel: spatial point contacts (float64) by the
dual simplex of :mod:`robustgrasp._soa_spatial` (closed-form box / ellipsoid supports), the rest
by :mod:`robustgrasp._batched` (the same LP as :func:`robustgrasp.min_preload`; with the
equilibrium G-bar f0 = 0 eliminated through a null-space basis, planar k = 3 solves 71 systems of
3 x 3 per candidate for the max objective). The optimum is read at its basis,
x* = A_B^{-1} b_B, so gradients with respect to the geometry are implicit differentiation of the
KKT conditions at the optimal vertex (piecewise smooth; kinks where the optimal basis changes).

Structure: a :class:`robustgrasp.GraspProblem` (validated record) is turned into a *search
objective* over latent points (:class:`_Objective`: placement regions, fixed contacts, frame
angles, spacing), a strategy of :mod:`robustgrasp._search` minimises it, and the best placement
is re-solved in float64 by scipy HiGHS (independent of the JAX engine and of its dtype) and
certified by :func:`robustgrasp.certify`. A problem for which no feasible placement is found ends
with status ``"infeasible"`` and no preload, never a fake design.

Jit caches: the kernels are module-level jitted functions whose static argument is the
(hashable) objective, i.e. the LP options and the search space; the shape, mu, W and a finite
stiffness ratio are traced data (only whether kappa is finite is static: a sweep over finite
kappas compiles once). A second synthesis with the same shape type, k and options reuses the
compiled code (``_cache_size()``); a shape of the same type whose table has another size or
another number of wrench vertices compiles anew.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import _search
from ._batched import _Config, _make_config, _min_preload_batch_jit, evaluate_blocks, kappa_data
from ._contacts import Contacts
from ._design import Constraints, GraspDesign, GraspProblem
from ._numerics import default_float, is_traced, loop_emitters_of, soa_jit
from ._robust import PreloadResult
from ._search import CEM, Adam, Hybrid
from ._wrenches import WrenchSet

__all__ = [
    "Constraints",
    "GraspDesign",
    "GraspProblem",
    "required_preload",
    "grasp_preload",
    "synthesize",
]


# =============================================================================== candidate scores
def _rotate_frames(c: Contacts, angles) -> Contacts:
    """Each spatial frame (t1, t2, n) turned by ``angles`` (..., k) [rad] about its normal."""
    ca, sa = jnp.cos(angles)[..., None], jnp.sin(angles)[..., None]
    t1, t2, n = c.frames[..., 0], c.frames[..., 1], c.frames[..., 2]
    return c.replace(frames=jnp.stack([ca * t1 + sa * t2, ca * t2 - sa * t1, n], axis=-1))


def _make_contacts(shape, params, angles, mu, model) -> Contacts:
    """Contacts at params (B, k[, 2]) with frames turned by angles (B, k) (None: default)."""
    c = jax.vmap(lambda u: shape.contacts(u, mu, model))(params)
    return c if angles is None else _rotate_frames(c, angles)


def _evaluate(make_contacts, inputs, wrenches, cfg, kappa=None, scores_only=False):
    """The one path from candidates to the preload engine: (value, feasible, forces, status,
    violation, tol_newton, safety_factor) for a batch ``inputs`` (leading axis B) whose
    contacts ``make_contacts(block)`` builds (``scores_only``: (value, feasible) only, the
    search's scores). ``kappa``: the finite stiffness ratio as data
    (:func:`robustgrasp._batched.kappa_data`; None for kappa = inf)."""
    return evaluate_blocks(make_contacts, inputs, wrenches, cfg, kappa, scores_only)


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
                  solver=None) -> PreloadResult:
    """The minimal robust preload of the grasp at contact parameters ``params``, with its status.

    Same LP as :func:`robustgrasp.min_preload` on ``shape.contacts(params, mu, model)`` (the
    cone constraints at every bound corner of every vertex of W, equilibrium eliminated through
    a null-space basis), solved by vertex enumeration with the batch axis last. Pure,
    jit/vmap/grad-able in ``params`` (and in the shape's leaves and ``mu``).

    Args:
        params: (k,) planar arc-length parameters s in [0, 1), or (k, 2) spatial u.
        shape: a :mod:`robustgrasp.shapes` shape.
        wrenches: the wrench set W [N, N m; torque about the object origin].
        mu: friction coefficient, scalar or (k,).
        stiffness_ratio: kappa >= 1; math.inf is the paper's bound. A finite value is data (one
            compilation for every finite kappa); only whether it is finite is static.
        objective: ``"max"`` (largest normal preload) or ``"sum"`` [N] (static).
        model: ``"point"`` or ``"frictionless"`` (static).
        cone: spatial cones as the inscribed ``facets``-pyramid (``"pyramid"``, an LP).
        include_unloaded: also require the preload alone in the cones.
        solver: the batched LP solver: None or ``"auto"`` (vertex enumeration up to 4000
            bases, else the engine's interior point), ``"vertex"`` or ``"ipm"``.

    Returns:
        :class:`robustgrasp.PreloadResult` (``forces`` (D,), ``value``, ``feasible``, ``status``,
        ``violation`` = 0 where feasible, +inf where not).

    Examples:
        >>> import robustgrasp as rg
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> r = rg.grasp_preload([0.0, 1 / 3, 2 / 3], rg.shapes.Ellipse(0.05, 0.05), W, 0.5)
        >>> bool(r.feasible), r.forces.shape
        (True, (6,))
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
                       include_unloaded, mu, _solver_method(solver))
    mu = jnp.asarray(mu, p.dtype)
    return _grasp_preload_jit(p, shape, wrenches, mu, kappa_data(stiffness_ratio, p.dtype),
                              model, cfg)


@functools.partial(soa_jit, static_argnames=("model", "cfg"),
                   loop_emitters=loop_emitters_of("cfg", 6))
def _grasp_preload_jit(p, shape, wrenches, mu, kappa, model, cfg):
    """:func:`grasp_preload` after validation: one compiled program per shape structure and
    options; params, the shape's leaves, W, mu and a finite kappa are traced."""
    out = _evaluate(lambda q: _make_contacts(shape, q, None, mu, model), p[None], wrenches, cfg,
                    kappa)
    value, feasible, forces, status, viol, tol, factor = (o[0] for o in out)
    return PreloadResult(forces=forces, value=value, feasible=feasible, status=status,
                         violation=viol, tol_newton=tol, safety_factor=factor)


def required_preload(params, shape, wrenches, mu, stiffness_ratio=math.inf, objective="max",
                     model="point", cone="pyramid", facets=8, include_unloaded=True,
                     solver=None, infeasible_value=math.inf):
    """The exact minimal robust preload [N] at contact parameters ``params`` (the synthesis
    objective). Pure and jit/vmap/grad-able in ``params``.

    Where the grasp cannot resist W the value is ``infeasible_value`` (default +inf) with a zero
    gradient: an optimiser must start feasible or handle the flag; :func:`grasp_preload` returns
    the feasibility flag and the preload forces too. Pass e.g. ``infeasible_value=1e6`` for a
    finite penalty (still with zero gradient). Arguments as :func:`grasp_preload`.

    Gradients: exact where the value is smooth (the optimal basis is locally constant). At
    ``stiffness_ratio=math.inf`` the value is *discontinuous* at degenerate placements (a
    support exactly singular there, e.g. three concurrent lines of action, becomes a huge vertex
    under any perturbation: Example 3's triangle goes from 8.85 N to ~1e10 N one 1e-9 step away),
    and ``jax.grad`` there returns a finite number that says nothing about the jump. A finite
    ``stiffness_ratio`` (e.g. 10 or 1000) makes the value continuous; :func:`synthesize`'s
    gradient search rejects steps whose value jumps by more than 10x.

    Examples:
        >>> import robustgrasp as rg
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> v = rg.required_preload([0.0, 1 / 3, 2 / 3], rg.shapes.Ellipse(0.05, 0.05), W, 0.5)
        >>> bool(v > 0)
        True
    """
    res = grasp_preload(params, shape, wrenches, mu, stiffness_ratio, objective, model, cone,
                        facets, include_unloaded, solver)
    return jnp.where(res.feasible, res.value, jnp.asarray(infeasible_value, res.value.dtype))




def _solver_method(solver) -> str:
    """The batched engine's method name of ``solver=`` (None: automatic)."""
    if solver is None:
        return "auto"
    if solver == "spatial":
        return "auto-spatial"
    if solver not in ("auto", "vertex", "ipm"):
        raise ValueError(f"solver: expected None, 'auto', 'spatial', 'vertex' or 'ipm', got "
                         f"{solver!r}")
    return solver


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


# =============================================================================== search space
@dataclasses.dataclass(frozen=True)
class _Space:
    """Latent search space: latents z in [0, 1)^p (periodic) mapped to params (and angles).

    Latent rows: planar (F,) for the F free contacts; spatial (F, 2) (u1 periodic, u2 reflected
    into its box); spatial with optimised frames (F + n_fixed, 3): the free contacts' (u1, u2, a)
    then the fixed contacts' (unused, unused, a), with frame angle pi * a (periodic).
    """

    k: int
    dim: int
    free: tuple  # indices of free contacts
    fixed: tuple  # indices of fixed contacts
    fixed_values: Any  # (n_fixed, p) nested tuples
    mapped: bool  # regions in use (planar: always through the table; spatial: boxes)
    table: Any  # nested tuples (per free contact, padded)
    align: bool  # all free contacts share one region: permutation alignment allowed
    min_spacing: float
    perimeter: float
    frames: str  # "default", "fixed" (angles in the data) or "optimize"

    @property
    def rows(self) -> int:
        return len(self.free) + (len(self.fixed) if self.frames == "optimize" else 0)

    @property
    def latent_shape(self) -> tuple:
        if self.dim == 2:
            return (len(self.free),)
        return (self.rows, 3) if self.frames == "optimize" else (len(self.free), 2)


def _build_space(problem: GraspProblem) -> _Space:
    shape, k, cons = problem.shape, problem.n_contacts, problem.constraints
    if cons.min_spacing < 0 or not np.isfinite(cons.min_spacing):
        raise ValueError(f"constraints: min_spacing must be finite and >= 0, got "
                         f"{cons.min_spacing}")
    fixed = cons.fixed_dict()
    for i in fixed:
        if not (isinstance(i, (int, np.integer)) and 0 <= i < k):
            raise ValueError(f"constraints: fixed contact index {i!r} not in [0, {k})")
    free = tuple(i for i in range(k) if i not in fixed)
    if not free and not problem.optimize_frames:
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
        tabs = [_planar_region_table(r) for r in regs] or [_planar_region_table(None)]
        table = (_pad([t[0] for t in tabs], 0.0), _pad([t[1] for t in tabs], 0.0))
        mapped, per = True, float(shape.perimeter)
    else:
        tabs = [_spatial_region_table(r) for r in regs]
        mapped = any(t is not None for t in tabs)
        whole = (np.array([0.0]), np.array([1.0]), np.array([0.0]), np.array([1.0]))
        tabs = [whole if t is None else t for t in tabs] or [whole]
        table = tuple(_pad([t[q] for t in tabs], 0.0) for q in range(4))
        per = 0.0
    # nested tuples: the space is a static (hashable) argument of the jitted kernels
    table = tuple(tuple(map(tuple, np.asarray(t, np.float64).tolist())) for t in table)
    frames = ("optimize" if problem.optimize_frames else
              "default" if problem.frames is None else "fixed")
    return _Space(k, shape.dim, free, tuple(sorted(fixed)), tuple(map(tuple, fv.tolist())),
                  mapped, table, align, float(cons.min_spacing), per, frames)


def _pick(a, inside, r):
    return jnp.take_along_axis(jnp.broadcast_to(a[None], inside.shape), r[..., None], -1)[..., 0]


def _planar_free(z, space):
    """(B, F) latents -> arc-length parameters s through the region table."""
    lo, ln = (jnp.asarray(a, z.dtype) for a in space.table)  # (F, R)
    tot = jnp.sum(ln, axis=1)
    cum = jnp.cumsum(ln, axis=1) - ln  # start of each interval in latent length
    w = jnp.mod(z, 1.0) * tot[None]
    inside = (w[..., None] >= cum[None]) & (ln[None] > 0)
    r = jnp.clip(jnp.sum(inside, axis=-1) - 1, 0, lo.shape[1] - 1)
    return jnp.mod(_pick(lo, inside, r) + (w - _pick(cum, inside, r)), 1.0)


def _spatial_free(z, space, shape):
    """(B, F, 2) latents -> parameters u through the region boxes (or the shape's wrap)."""
    if not space.mapped:
        return shape.wrap(z)
    u1lo, u1len, u2lo, u2hi = (jnp.asarray(a, z.dtype) for a in space.table)
    wgt = u1len * (u2hi - u2lo)  # (F, R) weights of the boxes (parameter measure)
    cum = jnp.cumsum(wgt, axis=1) - wgt
    w = jnp.mod(z[..., 0], 1.0) * jnp.sum(wgt, axis=1)[None]
    inside = (w[..., None] >= cum[None]) & (wgt[None] > 0)
    r = jnp.clip(jnp.sum(inside, axis=-1) - 1, 0, u1lo.shape[1] - 1)
    frac = (w - _pick(cum, inside, r)) / jnp.maximum(_pick(wgt, inside, r), 1e-300)
    u1 = _pick(u1lo, inside, r) + frac * _pick(u1len, inside, r)
    tri = 1.0 - jnp.abs(jnp.mod(z[..., 1], 2.0) - 1.0)  # reflect into [0, 1]
    lo2 = _pick(u2lo, inside, r)
    return jnp.stack([jnp.mod(u1, 1.0), lo2 + tri * (_pick(u2hi, inside, r) - lo2)], axis=-1)


def _latent_to_params(z, space: _Space, shape, fixed_angles=None):
    """z (B, *latent_shape) -> (params (B, k[, 2]), frame angles (B, k) or None)."""
    B, F, dt = z.shape[0], len(space.free), z.dtype
    p = 1 if space.dim == 2 else 2
    out = jnp.zeros((B, space.k, p), dt)
    if F:
        free = _planar_free(z, space) if space.dim == 2 else _spatial_free(z[:, :F, :2], space,
                                                                          shape)
        out = out.at[:, np.array(space.free)].set(free.reshape(B, F, p))
    if space.fixed:
        fv = jnp.asarray(space.fixed_values, dt)
        out = out.at[:, np.array(space.fixed)].set(jnp.broadcast_to(fv[None], (B,) + fv.shape))
    params = out[..., 0] if space.dim == 2 else out
    if space.frames == "optimize":
        order = np.array(space.free + space.fixed)
        angles = jnp.zeros((B, space.k), dt).at[:, order].set(jnp.pi * jnp.mod(z[..., 2], 1.0))
    elif space.frames == "fixed":
        angles = jnp.broadcast_to(jnp.asarray(fixed_angles, dt)[None], (B, space.k))
    else:
        angles = None
    return params, angles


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


@dataclasses.dataclass(frozen=True)
class _Data:
    """The traced data of a search objective (a pytree)."""

    shape: Any
    mu: Any
    wrenches: Any
    angles: Any  # (k,) fixed frame angles (zeros unless problem.frames gives them)
    kernel_w: Any = None  # W in the spatial kernel's form (box: center, radius), or None
    kappa: Any = None  # () the stiffness ratio as data (kappa_data: 1 where kappa = inf)


jax.tree_util.register_dataclass(
    _Data, data_fields=["shape", "mu", "wrenches", "angles", "kernel_w", "kappa"],
    meta_fields=[])


def _spatial_scores(contacts: Contacts, kernel_w, cfg: _Config, wkind: str, kappa=None):
    """(value (B,), feasible (B,)) of a candidate batch by the batch-last spatial kernel.

    One dual-simplex LP per grasp (:mod:`robustgrasp._soa_spatial`, closed-form supports for a
    box W), the same LP as the engine's vertex enumeration. Its value is read at the optimal
    basis, x* = A_B^{-1} b_B with the basis held fixed, so ``jax.grad`` of the value is the
    envelope-theorem derivative (optimal multipliers times the derivative of the LP data) and
    never differentiates the simplex iterations. Static shapes: one compile per (k, batch size,
    kind and size of W, whether kappa is finite, options); a finite ``kappa`` is data.
    """
    from ._soa_spatial import _batch, kernel_config

    B, k = contacts.points.shape[:2]
    dtype = contacts.points.dtype
    mu = jnp.broadcast_to(jnp.asarray(contacts.mu, dtype), (B, k))
    kcfg = kernel_config(k, kappa if cfg.finite else math.inf, cfg.objective, cfg.cone,
                         cfg.facets, cfg.include_unloaded, cfg.normal_rows, wkind, B, dtype)
    value, feasible = _batch(contacts.points, contacts.frames, mu, kernel_w, kcfg)[:2]
    return jnp.where(feasible, value, jnp.inf), feasible


@dataclasses.dataclass(frozen=True)
class _Objective:
    """The search objective of a grasp problem (:mod:`robustgrasp._search`'s protocol): the
    exact minimal robust preload of the placement a latent point maps to (+inf where infeasible
    or where the spacing constraint fails). Hashable: the jitted kernels' static argument."""

    cfg: _Config
    space: _Space
    wkind: str | None = None  # set: score with the spatial kernel (W of this kind in data)
    screen: bool = True  # score_elites may screen (tests compare with False: every score exact)

    @property
    def latent_shape(self):
        return self.space.latent_shape

    @property
    def loop_emitters(self) -> bool:
        """The search kernels compile with XLA:CPU's loop emitters (the vertex-enumeration
        kernel; not the spatial dual simplex): see
        :func:`robustgrasp._numerics.soa_compiler_options`."""
        return self.wkind is None and self.cfg.method == "vertex"

    def params(self, z, data: _Data):
        return _latent_to_params(z, self.space, data.shape, data.angles)

    def score(self, z, data: _Data):
        params, angles = self.params(z, data)
        model = self.cfg.model

        def evaluate(p, a, shape=data.shape):
            if self.wkind is not None:
                c = _make_contacts(shape, p, a, data.mu, model)
                return _spatial_scores(c, data.kernel_w, self.cfg, self.wkind, data.kappa)
            return _evaluate(lambda q: _make_contacts(shape, q[0], q[1], data.mu, model),
                             (p, a), data.wrenches, self.cfg, data.kappa, scores_only=True)

        # a shape wrapped by robustgrasp._margins.PlacementSamples (synthesize(margins=...) with
        # a placement tolerance) scores the worst of its perturbed placements per candidate
        worst = getattr(data.shape, "evaluate_worst", None)
        value, feasible = (evaluate(params, angles) if worst is None
                           else worst(params, angles, evaluate))[:2]
        ok = feasible & _spacing_ok(params, self.space, data.shape)
        return jnp.where(ok, value, jnp.inf), ok

    def score_elites(self, z, data: _Data, n_elite: int):
        """(value (B,), ok (B,)) for a search step that keeps only the n_elite best
        (:mod:`robustgrasp._search`'s optional hook): the same elites, in the same order, as
        :meth:`score`, with exact values for the candidates needed to decide them.

        At a finite stiffness ratio on the spatial kernel (pyramid cones) the batch is screened
        (:func:`robustgrasp._screen.screened_kernel_scores`): lower bounds of every candidate's
        exact minimal preload from a subset of the stiffness corners, exact scores in
        lower-bound order until the n_elite-th best exact value is below every bound left.
        ``value`` is exact where evaluated and +inf for the candidates left out (each is
        provably worse than every elite, or proven infeasible); ``ok`` is the exact
        feasibility where evaluated and "not proven infeasible" elsewhere. Everything else
        (planar, kappa = inf, the engine's path, placement samples) is :meth:`score`.
        """
        if not self._screens(data, z.shape[0], n_elite):
            return self.score(z, data)
        return self._screened(z, data, n_elite)[:2]

    def _screens(self, data: _Data, n: int, n_elite: int) -> bool:
        return (self.screen and self.wkind is not None and self.cfg.finite
                and self.cfg.cone == "pyramid"
                and getattr(data.shape, "evaluate_worst", None) is None and n_elite < n // 2)

    def _screened(self, z, data: _Data, n_elite: int):
        """(value, ok, n_exact, lb, corners) of :meth:`score_elites`'s screening
        (:func:`robustgrasp._screen.screened_kernel_scores`)."""
        from ._screen import screened_kernel_scores
        from ._soa_spatial import kernel_config

        params, angles = self.params(z, data)
        c = _make_contacts(data.shape, params, angles, data.mu, self.cfg.model)
        B, k = c.points.shape[:2]
        dtype = c.points.dtype
        mu = jnp.broadcast_to(jnp.asarray(c.mu, dtype), (B, k))
        cfg = self.cfg

        def cfg_of(n):
            return kernel_config(k, data.kappa, cfg.objective, cfg.cone, cfg.facets,
                                 cfg.include_unloaded, cfg.normal_rows, self.wkind, n, dtype)

        return screened_kernel_scores(c.points, c.frames, mu, data.kernel_w, cfg_of, n_elite,
                                      _spacing_ok(params, self.space, data.shape))

    def sample(self, key, n, data: _Data):
        sp, dt = self.space, default_float()
        F = len(sp.free)
        if sp.dim == 2:
            return jax.random.uniform(key, (n, F), dt)
        k1, k2 = jax.random.split(key)
        if sp.mapped or not F:
            u = jax.random.uniform(k1, (n, F, 2), dt)
        else:  # area-uniform on the surface
            u = data.shape.random_params(k1, n * F).astype(dt).reshape(n, F, 2)
        if sp.frames != "optimize":
            return u
        u = jnp.concatenate([u, jnp.zeros((n, sp.rows - F, 2), dt)], axis=1)
        return jnp.concatenate([u, jax.random.uniform(k2, (n, sp.rows, 1), dt)], axis=-1)

    def delta(self, z, anchor):
        """z - anchor with periodic coordinates unwrapped to (-1/2, 1/2]."""
        d = z - anchor
        if self.space.dim == 2:
            return d - jnp.round(d)
        per = np.array([1.0, 0.0, 1.0][: d.shape[-1]])  # u1 and a are periodic
        return d - per.reshape((1,) * (d.ndim - 1) + (-1,)) * jnp.round(d)

    def align(self, z, anchor):
        """Permute the free contacts of each candidate z (E, ...) to best match ``anchor``."""
        sp = self.space
        F = len(sp.free)
        if not sp.align or F < 2 or (sp.dim == 3 and F > 5):
            return z
        if sp.dim == 2:
            perms = [tuple((np.arange(F) + s) % F) for s in range(F)]
            zs = jnp.take_along_axis(z, jnp.argsort(jnp.mod(z, 1.0), axis=1), axis=1)
            inv = jnp.argsort(jnp.argsort(jnp.mod(anchor, 1.0)))
            cands = jnp.stack([zs[:, np.array(p)][:, inv] for p in perms], axis=1)  # (E, P, F)
            d = self.delta(cands, anchor[None, None])
            cost = jnp.sum(d * d, axis=-1)
        else:
            rest = tuple(range(F, z.shape[1]))
            perms = [p + rest for p in itertools.permutations(range(F))]
            cands = jnp.stack([z[:, np.array(p)] for p in perms], axis=1)  # (E, P, R, c)
            d = self.delta(cands, anchor[None, None])
            cost = jnp.sum(d * d, axis=(-1, -2))
        best = jnp.argmin(cost, axis=1)
        return jnp.take_along_axis(cands, best.reshape((-1, 1) + (1,) * (cands.ndim - 2)),
                                   axis=1)[:, 0]


@functools.partial(soa_jit, fast_compile=True, loop_emitters=True,
                   static_argnames=("objective",))
def _final_jit(z, data, objective: _Objective):
    """The best latent's parameters, frame angles and contacts (one compile)."""
    params, angles = objective.params(z[None], data)
    c = _make_contacts(data.shape, params, angles, data.mu, objective.cfg.model)
    c = jax.tree.map(lambda x: x[0], c)
    return params[0], None if angles is None else angles[0], c


# =============================================================================== synthesize
_UNSET: Any = type("_Unset", (), {"__repr__": lambda self: "<unset>"})()
_PROBLEM_OPTIONS = ("objective", "model", "cone", "facets", "include_unloaded", "frames",
                    "constraints")


def synthesize(
    problem,
    n_contacts: int | None = None,
    wrenches: WrenchSet | None = None,
    mu=_UNSET,
    stiffness_ratio=_UNSET,
    *,
    search=Hybrid(),
    seed: int = 0,
    solver=None,
    progress: bool = False,
    callback: Callable[[str, int, int, float], None] | None = None,
    margins=None,
    objective=_UNSET,
    model=_UNSET,
    cone=_UNSET,
    facets=_UNSET,
    include_unloaded=_UNSET,
    frames=_UNSET,
    constraints=_UNSET,
) -> GraspDesign:
    """Choose k contact placements (and optionally finger frames) and their preloads so that the
    grasp resists every wrench of W with the least preload, certified in float64.

    Two call forms: ``synthesize(problem, search=..., seed=...)`` with a
    :class:`robustgrasp.GraspProblem`, or the convenience form ``synthesize(shape, n_contacts,
    wrenches, mu=0.5, stiffness_ratio=math.inf, objective=..., ...)`` that builds the problem
    from the same arguments (see :class:`robustgrasp.GraspProblem` for their meaning and
    defaults).

    Steps: the problem is turned into a search objective over latent placements; ``search``
    minimises it, scoring every candidate with the exact minimal robust preload (batched LP; at
    a finite stiffness ratio on the spatial kernel a CEM batch is screened: lower bounds from a
    few stiffness corners prove most candidates worse than the elites, which are scored exactly,
    so the elites are those of scoring every candidate); the best placement's preload LP is
    re-solved in float64 by scipy HiGHS and checked by :func:`robustgrasp.certify`.

    Args:
        problem: a :class:`robustgrasp.GraspProblem`, or a shape (convenience form).
        n_contacts, wrenches, mu, stiffness_ratio: the convenience form's problem (mu default
            0.5, stiffness_ratio default ``math.inf``). A finite stiffness ratio is data to
            the search kernels (one compilation for every finite kappa: a sweep over kappa
            compiles the finite-kappa kernels once); only kappa = inf versus finite is static.
        search: the strategy: :class:`robustgrasp.Hybrid` (default: CEM, then Adam from its
            best elites), :class:`robustgrasp.CEM`, :class:`robustgrasp.Adam`, or one of the
            names ``"hybrid"``, ``"cem"`` (alias ``"sampling"``), ``"adam"`` (alias
            ``"gradient"``) for that strategy with its defaults.
        seed: PRNG seed (results are deterministic for a seed).
        solver: the batched LP solver that scores candidates. None or ``"auto"`` (the
            automatic path) gives spatial point contacts (k >= 3) in float64 the batch-last
            dual-simplex kernel of :mod:`robustgrasp._soa_spatial` for both phases (closed-form
            box / ellipsoid supports; 17-211x more candidates per second than the engine's
            vmapped LPs); its gradient is the implicit derivative at the optimal basis, and at
            finite kappa each robust offset (a maximum over the 2^D stiffness corners) is
            differentiated at its arg-max corner only (envelope theorem), so neither the simplex
            iterations nor the corner scan are differentiated. Every other problem takes the
            engine's path (vertex enumeration up to 4000 bases, else an interior point): planar
            grasps, float32 (its values carry a float32 safety factor), soft fingers and
            frictionless contacts (the kernel's LP has point-contact coordinates only).
            ``"spatial"`` asks for the kernel by name (ValueError where it does not apply);
            ``"vertex"`` or ``"ipm"`` force the engine's path. The final float64 re-solve is
            always HiGHS.
        progress: show a tqdm progress bar (CEM iterations, then Adam steps).
        callback: ``callback(phase, done, total, best)`` after every CEM iteration
            (``phase="cem"``) and every chunk of Adam steps (``"adam"``); ``best`` is the best
            value so far [N].
        margins: safety margins the design must meet: a :class:`robustgrasp.MarginSpec`, a dict
            of its fields (``load_factor``, ``friction_factor``, ``placement_tolerance`` [m],
            ...), or True for :meth:`robustgrasp.MarginSpec.recommended` (load x1.5, friction
            mu / 1.25). The search then optimises against load_factor * W and
            mu / friction_factor (and the worst of perturbed placements for a placement
            tolerance), and the returned design carries ``design.margins``, a
            :class:`robustgrasp.Margins` against the given W and mu.
        objective, model, cone, facets, include_unloaded, frames, constraints: the convenience
            form's remaining problem fields.

    Returns:
        A :class:`robustgrasp.GraspDesign`: ``status`` is ``"certified"`` when the float64
        certificate holds, ``"infeasible"`` when no sampled or refined placement resists W.

    Raises:
        ValueError: naming the invalid argument (problem fields are validated by
            :class:`robustgrasp.GraspProblem`).

    Examples:
        >>> import robustgrasp as rg
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> problem = rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5)
        >>> d = rg.synthesize(problem, search=rg.CEM(n_samples=256, n_iters=3))
        >>> d.status, d.contacts.n_coords
        ('certified', 6)
        >>> d2 = rg.synthesize(rg.shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5, search="cem")
        >>> d2.certified
        True
    """
    t0 = time.perf_counter()
    problem = _as_problem(problem, n_contacts, wrenches, mu, stiffness_ratio, objective=objective,
                          model=model, cone=cone, facets=facets,
                          include_unloaded=include_unloaded, frames=frames,
                          constraints=constraints)
    search = _search.resolve_search(search)
    _check_run_options(seed, progress, callback)
    if margins is not None and margins is not False:  # the search runs on the margin problem
        from ._margins import synthesize_with_margins

        return synthesize_with_margins(synthesize, problem, margins, search=search, seed=seed,
                                       solver=solver, progress=progress, callback=callback)
    if _null_dim(problem) <= 0:
        return _infeasible(problem, search, None, 0, t0,
                           f"infeasible: {problem.n_contacts} {problem.model!r} contacts give no "
                           "internal preload (the grasp matrix has a trivial null space); no "
                           "placement can resist a nonzero wrench set")
    objective_, data = _search_objective(problem, solver)
    with _reporter(search, progress, callback) as report:
        found = search.run(objective_, data, _prng_key(seed), report=report)
    if found.z is None or not math.isfinite(found.value):
        return _infeasible(problem, search, found.history, found.evaluations, t0,
                           f"infeasible: none of {found.evaluations} sampled placements of "
                           f"{problem.n_contacts} contacts resists W (mu = "
                           f"{problem.mu.tolist()}, kappa = {problem.stiffness_ratio}); the wrench "
                           "set likely needs more contacts or more friction")
    params, angles, contacts = _final_jit(found.z, data, objective_)
    solved = _final_solve(contacts, problem, objective_.cfg)
    if solved is None:
        return _infeasible(problem, search, found.history, found.evaluations, t0,
                           "infeasible: the float64 re-solve (HiGHS) found no robust preload at "
                           f"the best placement (JAX value {found.value:.6g}); the optimum is "
                           "numerically degenerate")
    f0, value, cert, margin = solved
    status = "certified" if cert.robust else "uncertified"
    return GraspDesign(
        problem=problem, params=np.asarray(params, np.float64),
        frame_angles=None if problem.dim == 2 else np.asarray(
            np.zeros(problem.n_contacts) if angles is None else angles, np.float64),
        contacts=contacts, preload=f0, value=float(value), margin=margin, status=status,
        message=_message(status, value, problem, cert), certificate=cert, search=search,
        history=found.history, evaluations=int(found.evaluations),
        time=time.perf_counter() - t0)


def _as_problem(problem, n_contacts, wrenches, mu, stiffness_ratio, **options) -> GraspProblem:
    """The GraspProblem of either call form of :func:`synthesize`."""
    given = {k: v for k, v in dict(n_contacts=n_contacts, wrenches=wrenches, mu=mu,
                                   stiffness_ratio=stiffness_ratio, **options).items()
             if v is not _UNSET and v is not None}
    if isinstance(problem, GraspProblem):
        if given:
            name = next(iter(given))
            raise ValueError(f"{name}: given together with a GraspProblem; set it in the problem "
                             "(problem.replace(...))")
        return problem
    if n_contacts is None:
        raise ValueError("n_contacts: required with a shape (or pass a GraspProblem)")
    if wrenches is None:
        raise ValueError("wrenches: required with a shape (or pass a GraspProblem)")
    return GraspProblem(problem, **given)


def _prng_key(seed: int):
    """``jax.random.PRNGKey(seed)`` (threefry: the words (0, seed)) without an eager compile."""
    if 0 <= seed < 2**32 and jax.config.jax_default_prng_impl == "threefry2x32":
        return np.array([0, seed], np.uint32)
    return jax.random.PRNGKey(seed)


def _check_run_options(seed, progress, callback):
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed: expected an int, got {seed!r}")
    if not isinstance(progress, (bool, np.bool_)):
        raise ValueError(f"progress: expected True or False, got {progress!r}")
    if callback is not None and not callable(callback):
        raise ValueError(f"callback: expected a function (phase, done, total, best), got "
                         f"{callback!r}")


def _null_dim(problem: GraspProblem) -> int:
    """D - r: the dimension of the internal-preload space of k contacts (generic rank)."""
    per = 1 if problem.model == "frictionless" else (2 if problem.dim == 2 else 3)
    return per * problem.n_contacts - (3 if problem.dim == 2 else 6)


def _search_objective(problem: GraspProblem, solver):
    """(objective, data): the static search objective and its traced data."""
    p = problem
    cfg = _make_config(p.shape, p.n_contacts, p.model, p.stiffness_ratio, p.objective, p.cone,
                       p.facets, p.include_unloaded, p.mu, _solver_method(solver))
    dt = default_float()
    # host arrays (numpy): an eager jnp conversion would compile a program of its own
    angles = np.zeros(p.n_contacts, dt) if p.frames is None or p.optimize_frames else \
        np.asarray(p.frames, dt)
    wkind = kernel_w = None
    if _spatial_kernel_applies(p, solver):
        from ._soa_spatial import wrench_data

        wkind, kernel_w = wrench_data(p.wrenches, dt)
    data = _Data(p.shape, np.asarray(p.mu, dt), p.wrenches, angles, kernel_w,
                 kappa_data(p.stiffness_ratio, dt))
    return _Objective(cfg, _build_space(p), wkind), data


def _spatial_kernel_applies(p: GraspProblem, solver) -> bool:
    """The search scores with the spatial batch kernel: spatial point contacts (k >= 3) in
    float64, on the automatic path (``solver`` None or ``"auto"``) or by name (``"spatial"``,
    which raises where the kernel does not apply). Every other problem keeps the engine's
    vmapped paths: float32 (whose values carry a float32 safety factor), soft fingers and
    frictionless contacts (the kernel's LP has the (t1, t2, n) coordinates of point contacts
    only), and the explicit ``"vertex"`` / ``"ipm"`` solvers."""
    if solver not in (None, "auto", "spatial"):
        return False
    ok = (p.dim == 3 and p.model == "point" and p.n_contacts >= 3
          and np.dtype(default_float()) == np.float64)
    if solver == "spatial" and not ok:
        raise ValueError("solver: 'spatial' needs spatial point contacts (k >= 3) and float64 "
                         "(jax_enable_x64)")
    return ok


class _reporter:
    """The search's report hook: a tqdm bar (``progress``) and the user's ``callback``."""

    def __init__(self, search, progress, callback):
        self.callback, self.bar, self.last = callback, None, {}
        if progress:
            from tqdm.auto import tqdm

            cem = search.cem.n_iters if isinstance(search, Hybrid) else (
                search.n_iters if isinstance(search, CEM) else 0)
            adam = search.adam.steps if isinstance(search, Hybrid) else (
                search.steps if isinstance(search, Adam) else 0)
            self.bar = tqdm(total=cem + adam, leave=False,
                            desc=f"synthesize ({_search.search_name(search)})")

    def __call__(self, phase, done, total, best):
        if self.bar is not None:
            self.bar.update(done - self.last.get(phase, 0))
            self.bar.set_postfix(best=f"{best:.4g}")
        self.last[phase] = done
        if self.callback is not None:
            self.callback(phase, done, total, best)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()


def _final_solve(contacts: Contacts, problem: GraspProblem, cfg: _Config):
    """(f0, value, certificate, margin) of the float64 re-solve at the chosen contacts, or None.

    HiGHS stops within its feasibility tolerance (1e-10 absolute) while the JAX optimum is the
    exact vertex A_B^-1 b_B: if the float64 check rejects HiGHS's preload by round-off, it is
    scaled by the certificate's safety factor (:func:`_scaled_to_robust`, no compile); failing
    that, the engine's preload is kept when the check accepts it.
    """
    from ._certify import certify
    from ._solvers import highs_preload

    W, p = problem.wrenches, problem
    f0, value = highs_preload(contacts, W, stiffness_ratio=p.stiffness_ratio,
                              objective=cfg.objective, facets=cfg.facets,
                              include_unloaded=cfg.include_unloaded)
    if f0 is None:
        return None
    cert = certify(contacts, f0, W, stiffness_ratio=p.stiffness_ratio,
                   include_unloaded=p.include_unloaded)
    if not cert.robust:
        f0, value, cert = _scaled_to_robust(contacts, f0, value, cert, problem)
    if not cert.robust:
        # the engine's LP as one jitted program (run eagerly, each of its ~250 operations
        # would compile on its own: 45 s of a first design on a loaded machine)
        one = jax.tree.map(lambda x: np.asarray(x)[None], contacts)
        res = _min_preload_batch_jit(one, W, kappa_data(p.stiffness_ratio,
                                                        one.points.dtype), cfg)
        if bool(np.asarray(res.feasible)[0]):
            f1 = np.asarray(res.forces, np.float64)[0]
            cert1 = certify(contacts, f1, W, stiffness_ratio=p.stiffness_ratio,
                            include_unloaded=p.include_unloaded)
            if cert1.robust:
                fn = f1[contacts.normal_index]
                f0, cert = f1, cert1
                value = float(np.max(fn) if p.objective == "max" else np.sum(fn))
    # the float64 certificate's margin: worst exact-cone slack over the bound / max normal preload
    # (what robust_margin computes in the JAX dtype; no extra compile)
    return f0, value, cert, float(cert.margin)


def _scaled_to_robust(contacts: Contacts, f0, value, cert, problem: GraspProblem):
    """The certificate's scaling rule applied to a preload that misses by round-off.

    A float32 design's contacts carry float32 coordinates, so HiGHS's optimum (exact to its 1e-10
    tolerance) leaves G-bar f0 = 0 only to float32 round-off; its projection onto ker G-bar, which
    is what the certificate checks, can then cross a cone boundary by a few 1e-7 N. s f0 with the
    certificate's ``safety_factor`` s is robust (s f0 + b = s (f0 + b / s); the cone distance is
    concave and homogeneous). It is applied only when s - 1 is within the certificate's
    equilibrium tolerance (sqrt(eps) of the contacts' precision: the size of the perturbation the
    projection itself is allowed to make) and the scaled preload is certified again.
    """
    from ._certify import certify

    s = float(cert.safety_factor)
    if not (math.isfinite(s) and 1.0 < s <= 1.0 + float(cert.equilibrium_tol)):
        return f0, value, cert
    f1 = s * np.asarray(cert.preload, np.float64)
    cert1 = certify(contacts, f1, problem.wrenches, stiffness_ratio=problem.stiffness_ratio,
                    include_unloaded=problem.include_unloaded)
    if not cert1.robust:
        return f0, value, cert
    fn = f1[np.asarray(contacts.normal_index)]
    return f1, float(np.max(fn) if problem.objective == "max" else np.sum(fn)), cert1


def _message(status, value, problem: GraspProblem, cert) -> str:
    cond = bool(getattr(cert, "conditional", False))
    return (f"{status}: required preload {value:.6g} N ({problem.objective} of normal preloads) "
            f"with {problem.n_contacts} contacts; float64 margin {cert.margin:.3g}"
            + (" (conditional on exactly singular supports)" if cond else ""))


def _infeasible(problem: GraspProblem, search, history, evaluations, t0, msg) -> GraspDesign:
    k = problem.n_contacts
    return GraspDesign(
        problem=problem, params=np.full((k,) if problem.dim == 2 else (k, 2), np.nan),
        frame_angles=None if problem.dim == 2 else np.full(k, np.nan), contacts=None,
        preload=None, value=math.inf, margin=-math.inf, status="infeasible", message=msg,
        certificate=None, search=search, history=history or _search._history(),
        evaluations=int(evaluations), time=time.perf_counter() - t0)


def _cache_size() -> dict:
    """Compiled-executable counts of the jitted search kernels (tests: no retracing)."""
    return {"cem": _search._cem_step._cache_size(), "adam": _search._adam_chunk._cache_size(),
            "score": _search._score_jit._cache_size()}
