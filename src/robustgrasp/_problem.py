"""The robust preload problem: one record of what is solved, validated in one place.

The problem (Lemma 5.1 made exact): given contacts with inward normals and friction
coefficients, a convex wrench set W, a stiffness ratio kappa (math.inf: the paper's bound), an
objective over the normal preloads and a friction-cone model,

    min objective(f0)  s.t.  G-bar f0 = 0,  f0 + b in FC  for every bound point b at every w in W.

Writing each cone as rows C_l f >= 0 (planar Coulomb cones exactly; spatial cones by the
inscribed ``facets``-pyramid, facet normals at phi_j = 2 pi j / p,
cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi / p) f_n, or exactly by cutting planes), every
row becomes the robust row C_l f0 >= c_l with c_l = max_n h_W(-A_n^T C_l^T), A_n the bound maps
(basic solutions -G_S^{-1} at kappa = inf, the 2^D - 1 stiffness corners at finite kappa).

:class:`PreloadProblem` holds the options; the solvers of :mod:`robustgrasp._solvers` solve it
(one grasp or a leading batch axis). :func:`highs_lp` is the float64 numpy form of the LP data
(rows, offsets, equality, objective) used by the HiGHS solver; :func:`lp_data` is its jnp form
(traceable, one grasp), from which the engine's vertex / interior-point / cutting-plane solves of
:func:`robustgrasp.min_preload` start.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._bound import _check_ratio, _maps, _ratio_is_inf, support_indices
from ._contacts import Contacts
from ._friction import cone_rows
from ._grasp import grasp_matrix
from ._linalg import inv_lead
from ._numerics import (
    contact_length,
    lower_precision,
    lp_rtol,
    safe_normalize,
    singular_tol,
)
from ._wrenches import WrenchSet, box_of

__all__ = ["PreloadProblem", "LPData", "lp_data", "highs_lp"]


def _check_bool(x, name):
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    raise ValueError(f"{name}: expected True or False, got {x!r}")


@dataclasses.dataclass(frozen=True)
class PreloadProblem:
    """The options of one robust-preload problem (static, hashable), validated on construction.

    Attributes:
        stiffness_ratio: kappa >= 1 (math.inf: the paper's bound).
        objective: ``"max"`` (largest normal preload) or ``"sum"`` of the normal preloads [N].
        cone: spatial cones ``"exact"`` (Coulomb, an SOCP) or ``"pyramid"`` (inscribed
            ``facets``-pyramid, an LP, conservative); planar cones are always exact.
        facets: pyramid facets p >= 3.
        include_unloaded: also require the preload alone (w = 0) in the cones.

    Examples:
        >>> import robustgrasp as rg
        >>> from robustgrasp._problem import PreloadProblem
        >>> PreloadProblem(stiffness_ratio=10.0).objective
        'max'
    """

    stiffness_ratio: float = math.inf
    objective: str = "max"
    cone: str = "exact"
    facets: int = 8
    include_unloaded: bool = True

    def __post_init__(self):
        if self.objective not in ("sum", "max"):
            raise ValueError(f"objective: expected 'sum' or 'max', got {self.objective!r}")
        if self.cone not in ("exact", "pyramid"):
            raise ValueError(f"cone: expected 'exact' or 'pyramid', got {self.cone!r}")
        f = self.facets
        if isinstance(f, (bool, np.bool_)) or not isinstance(f, (int, np.integer)) or f < 3:
            raise ValueError(f"facets: expected an int >= 3, got {f!r}")
        object.__setattr__(self, "facets", int(f))
        object.__setattr__(self, "stiffness_ratio", _check_ratio(self.stiffness_ratio))
        object.__setattr__(self, "include_unloaded",
                           _check_bool(self.include_unloaded, "include_unloaded"))


def check_inputs(contacts, wrenches):
    """(batched: bool) after checking ``contacts`` and ``wrenches`` fit each other."""
    if not isinstance(contacts, Contacts):
        raise ValueError(f"contacts: expected a robustgrasp.Contacts, got "
                         f"{type(contacts).__name__}")
    if not isinstance(wrenches, WrenchSet):
        raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got "
                         f"{type(wrenches).__name__}")
    nd = contacts.points.ndim
    if nd not in (2, 3):
        raise ValueError(f"contacts: expected points (k, d) or a batch (B, k, d), got shape "
                         f"{contacts.points.shape}")
    if wrenches.dim != contacts.wrench_dim:
        raise ValueError(f"wrenches: dimension {wrenches.dim} does not match the contacts' "
                         f"wrench dimension {contacts.wrench_dim}")
    return nd == 3


def highs_lp(contacts: Contacts, wrenches: WrenchSet, problem: PreloadProblem, normal_rows):
    """The preload LP in float64 numpy for scipy's ``linprog`` (pyramid rows for spatial cones).

    Returns None when G-bar has no full-rank support, else a dict with ``c`` (objective),
    ``A_ub``, ``b_ub``, ``A_eq``, ``b_eq`` over the variables (f0 (D,)[, t]), the unit cone rows
    ``C`` (L, D) and offsets ``off`` (L,) [N], the load scale ``load`` [N] (max |Delta f| over
    the bound points) and the normal indices ``ni``.
    """
    from ._certify import numpy_bound_maps, numpy_grasp_matrix
    from ._friction import cone_rows
    from ._numerics import contact_length, lower_precision, singular_tol

    G = numpy_grasp_matrix(contacts)
    r, D = G.shape
    # singular supports judged on the nondimensional G-bar at the input's precision
    Lc = float(contact_length(np.asarray(contacts.points, np.float64), np))
    stol = singular_tol(lower_precision(contacts.precision, contacts.points.dtype))
    A, _, _ = numpy_bound_maps(G, problem.stiffness_ratio, stol, Lc)
    if A.shape[0] == 0:
        return None
    C, _ = cone_rows(contacts, "pyramid", problem.facets, normal_rows, xp=np)
    nrm = np.linalg.norm(C, axis=1, keepdims=True)
    C = C / np.where(nrm > 0, nrm, 1.0)
    box = box_of(wrenches)
    if box is not None:
        # h_W(d) = c . d + sum_q r_q |d_q| on -A_n^T C_l: the maximum over the 2^r vertices
        # without the (supports x 2^r x D) bound-point array (at a finite stiffness ratio,
        # 4095 corner maps x 64 vertices x 12 coordinates for a spatial k = 4 grasp: ~1 s)
        cen, rad = box
        dirs = -np.einsum("ndr,ld->nlr", A, C)
        off = np.max(dirs @ cen + np.abs(dirs) @ rad, axis=0)
        load = float(np.max(np.abs(A @ cen) + np.abs(A) @ rad))
    elif wrenches.is_polytope:
        V = np.asarray(wrenches.vertices, np.float64)
        pts = np.einsum("ndr,jr->njd", A, V).reshape(-1, D)
        off = np.max(-(pts @ C.T), axis=0)
        load = float(np.max(np.abs(pts))) if pts.size else 0.0
    else:
        cen = np.asarray(wrenches.center, np.float64)
        Lm = np.asarray(wrenches.shape, np.float64)
        dirs = -np.einsum("ndr,ld->nlr", A, C)
        off = np.max(dirs @ cen + np.linalg.norm(dirs @ Lm, axis=-1), axis=0)
        load = float(np.max(np.abs(A @ cen) + np.linalg.norm(A @ Lm, axis=-1)))
    if problem.include_unloaded:
        off = np.maximum(off, 0.0)
    ni = np.asarray(contacts.normal_index)
    k = contacts.k
    L = C.shape[0]
    if problem.objective == "max":
        c = np.zeros(D + 1)
        c[D] = 1.0
        A_ub = np.zeros((L + k, D + 1))
        A_ub[:L, :D] = -C
        A_ub[L + np.arange(k), ni] = 1.0
        A_ub[L:, D] = -1.0
        b_ub = np.concatenate([-off, np.zeros(k)])
        A_eq = np.concatenate([G, np.zeros((r, 1))], axis=1)
    else:
        c = np.zeros(D)
        c[ni] = 1.0
        A_ub, b_ub, A_eq = -C, -off, G
    return dict(c=c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(r), C=C, off=off,
                load=load if load > 0 else 1.0, ni=ni, D=D)


# ----------------------------------------------------------------------------- jnp form
def _unit_rows(C):
    """Rows scaled to unit norm, without overflow for mu up to 1e300 (zero rows stay zero).

    The LP then measures every row's slack as a distance in N, so one force tolerance serves
    every row whatever mu is.
    """
    return safe_normalize(C, axis=-1)


def _needs_normal_rows(contacts: Contacts) -> bool:
    # mu > 0 makes f^n >= 0 implied by the two Coulomb rows (their sum is 2 mu f^n); keep the
    # explicit row only when mu may be zero: Contacts.mu_may_be_zero, a static flag decided once
    # at construction (a traced mu: True unless the constructor was promised otherwise; the
    # vertex LP then enumerates C(3k, k) instead of C(2k, k) bases, 84 instead of 20 for k = 3)
    if contacts.model == "frictionless":
        return False
    return bool(contacts.mu_may_be_zero)


def _singular_tol(contacts: Contacts, dtype) -> float:
    """The singular-support tolerance for these contacts: of the input's precision.

    Contacts given as float32 arrays are only known to float32 precision even in x64 mode: a
    support that is exactly singular for the intended geometry computes at a Hadamard ratio of
    ~1e-8 there, which the float64 tolerance would keep as a huge genuine vertex.
    """
    return singular_tol(lower_precision(getattr(contacts, "precision", "float64"), dtype))


def _bound_maps(contacts, stiffness_ratio):
    """(G-bar, A, valid, support Hadamard ratios, tol) for one grasp."""
    Gbar = grasp_matrix(contacts)
    tol = _singular_tol(contacts, Gbar.dtype)
    A, valid, _, tol, sup_had = _maps(Gbar, stiffness_ratio, tol,
                                      contact_length(contacts.points))
    return Gbar, A, valid, sup_had, tol


def precision_blind(sup_had, tol, stiffness_ratio, axis=None):
    """() bool: a support this precision drops as singular that float64 would keep.

    Supports whose Hadamard ratio is at or below ``tol`` are treated as exactly singular and
    dropped (their huge vertices are not in P_w). float32 computes an exactly singular support at
    a ratio of at most ~1e-8, below its eps (1.2e-7), but drops everything up to its threshold
    of 10 eps: a genuine near-singular support with a ratio in [eps, 10 eps) is dropped although
    float64 (threshold 1e3 eps_64 = 2.2e-13) keeps it, and the float32 optimum then misses bound
    vertices of ~1e6 times the load and fails its float64 certificate. Such answers are
    ``UNRESOLVED``, never OPTIMAL. Only where the threshold is float32's (float32 arithmetic or
    float32 input) and at ``stiffness_ratio = inf`` (finite ratios do not drop supports).
    ``axis``: the supports' axis of ``sup_had`` (None: all of it, one grasp).
    """
    out = jnp.any(jnp.zeros_like(sup_had, bool), axis=axis)
    if not _ratio_is_inf(stiffness_ratio) or tol <= singular_tol(np.float64):
        return out
    lo = float(np.finfo(np.float32).eps)
    return jnp.any((sup_had >= lo) & (sup_had <= tol), axis=axis)


def _load_scale(A, valid, W: WrenchSet):
    """max |Delta f| over the valid bound points of W [N] (the scale of force tolerances).

    = max over maps n and coordinates d of h_W(+-A_n[d]); exact for polytopes and ellipsoids.
    """
    A = jax.lax.stop_gradient(A)
    h = W.support(jnp.concatenate([A, -A], axis=1))  # (N, 2D)
    return jnp.max(jnp.where(valid[:, None], h, 0.0))


def _force_tol(load_scale, dtype):
    """The LP's force tolerance [N]: lp_rtol * load scale (tiny when W = {0})."""
    return lp_rtol(dtype) * jnp.maximum(load_scale, jnp.finfo(dtype).tiny)


def _row_offsets(A, valid, C, W: WrenchSet, include_unloaded: bool):
    """c_l = max over valid maps n of h_W(-A_n^T C_l): the robust right-hand sides."""
    dirs = -jnp.einsum("ndr,ld->nlr", A, C)  # (N, L, r)
    h = W.support(dirs)  # (N, L)
    h = jnp.where(valid[:, None], h, -jnp.inf)
    c = jnp.max(h, axis=0)
    if include_unloaded:
        c = jnp.maximum(c, 0.0)
    return c


# ----------------------------------------------------------------------------- LP data
def _null_basis(Gbar, support_had):
    """E (D, m) with f = E nu: nu are the coordinates off the best-conditioned support S*.

    E[S*] = -G_S*^{-1} G_N, E[N] = I. Differentiable (no SVD) and exact. ``support_had`` (C(D, r),)
    are the supports' Hadamard ratios (:func:`robustgrasp._bound.support_hadamard`); for finite
    kappa too (the bound's own ratios then index stiffness corners, not supports).
    """
    r, D = Gbar.shape
    S_all = support_indices(D, r)
    best = jnp.argmax(support_had)
    S = jnp.asarray(S_all)[best]  # (r,)
    mask = jnp.zeros(D, bool).at[S].set(True)
    N = jnp.argsort(mask, stable=True)[: D - r]  # complement, in increasing order
    GS = Gbar[:, S]
    GN = Gbar[:, N]
    X = -(inv_lead(GS) @ GN) if r == 3 else -jnp.linalg.solve(GS, GN)  # (r, m)
    E = jnp.zeros((D, D - r), Gbar.dtype).at[N].set(jnp.eye(D - r, dtype=Gbar.dtype))
    E = E.at[S].set(X)
    return E


class LPData(NamedTuple):
    """The preload LP of one grasp in jnp (a pytree; built inside the solvers' jit).

    Attributes:
        Gbar: (r, D) grasp matrix.
        A: (N, D, r) bound maps (basic solutions or stiffness corners); ``valid`` (N,) mask.
        sup_had: Hadamard ratios of the supports (nondimensional G-bar).
        full: () G-bar has full rank (some support is nonsingular).
        C: (L, D) unit cone rows (:func:`robustgrasp._friction.cone_rows`, scaled to unit norm).
        owner: (L,) numpy, the contact of each row.
        c: (L,) robust offsets c_l = max_n h_W(-A_n^T C_l) [N] (0 where G-bar is rank deficient).
        E: (D, m) null basis of G-bar (f0 = E nu).
        atol: () the LP's force tolerance [N]: ``Tolerances.lp`` times the load scale.
        blind: () a support near-singular beyond this precision (:func:`precision_blind`).
    """

    Gbar: jax.Array
    A: jax.Array
    valid: jax.Array
    sup_had: jax.Array
    full: jax.Array
    C: jax.Array
    owner: np.ndarray
    c: jax.Array
    E: jax.Array
    atol: jax.Array
    blind: jax.Array


def lp_data(contacts: Contacts, wrenches: WrenchSet, stiffness_ratio, *, cone: str,
            facets: int, include_unloaded: bool, normal_rows: bool) -> LPData:
    """The robust preload LP's data for one grasp (jnp, traceable): see :class:`LPData`.

    ``cone``: ``"pyramid"`` (planar cones, spatial pyramids) or ``"exact"`` (spatial Coulomb:
    only the torsion and normal rows here; the solver adds cutting planes).
    ``stiffness_ratio`` may be a traced finite value or ``math.inf``.
    """
    from ._bound import rank_ok

    Gbar, A, valid, sup_had, tol = _bound_maps(contacts, stiffness_ratio)
    full = rank_ok(sup_had, tol)
    C, owner = cone_rows(contacts, cone, facets, normal_rows)
    C = _unit_rows(C)
    c = _row_offsets(A, valid, C, wrenches, include_unloaded)
    c = jnp.where(jnp.isfinite(c), c, 0.0)  # rank deficient: no valid map (masked by `full`)
    atol = _force_tol(_load_scale(A, valid, wrenches), Gbar.dtype)
    E = _null_basis(Gbar, sup_had)
    blind = precision_blind(sup_had, tol, stiffness_ratio)
    return LPData(Gbar, A, valid, sup_had, full, C, owner, c, E, atol, blind)
