"""Safety margins of a robust grasp: how much load, friction, preload, stiffness and placement
error a certified design can take, and designs that meet stated margins.

Everything rests on two properties of the Rimon-Burdick-Omata bound (Theorem 1; Lemma 5.1 makes
robustness the finite test "f0 + b in FC for every bound point b at every vertex of W"):

* the bound points are linear in the wrench, b = A_n w, so scaling the wrench set scales them:
  P(lambda W) = lambda P(W);
* the bound does not depend on the friction coefficients (only the cones FC do).

Hence, for a polytope W with vertices w_j and bound points b = A_n w_j:

* **load capacity** lambda* = sup{lambda : f0 + lambda b in FC for every b}. Each path
  lambda -> f0 + lambda b meets a convex cone in an interval; its end is a ratio
  (c . f0) / (-c . b) for a linear cone row c (planar Coulomb cones, pyramids, the normal and
  torsion rows) and a root of a quadratic for an exact spatial Coulomb cone
  mu (f^n) - ||f^t|| >= 0. lambda* is the smallest end: exact, no bisection.
* **friction margin** mu'_i = max_b ||f_i^t|| / f_i^n (f = f0 + b): the smallest friction
  coefficient at which contact i still holds, exact.
* **preload band**: s f0 + b in FC is, for each b, an interval of s (same two formulas with the
  roles of f0 and b swapped); the band is their intersection. Its upper end is finite only when
  the preload alone leaves a cone (possible when W excludes the zero wrench, e.g. a persistent
  torque, and ``include_unloaded=False``): then too much preload breaks the grasp.
* **stiffness ratio**: the stiffness boxes [s, kappa s]^D are nested in kappa, so robustness is
  monotone in kappa; the largest kappa' is found by bisection in log kappa on the exact test
  (kappa' = inf when the preload holds for arbitrary stiffnesses, the paper's bound).
* **placement tolerance** delta: contacts moved by up to delta along the surface (normals follow
  the surface). Not exact: the worst case over the offsets is a non-convex problem. It is
  *sampled* (a stated number of offsets, always including the sign corners of the planar offset
  box; the worst found is reported), so it is an optimistic estimate of the true tolerance, and
  a first-order estimate (lambda* - 1) / ||grad lambda*||_* from the gradient of the load
  capacity with respect to the placements is given beside it. When contacts move, the preload
  is kept in each contact's own frame and projected onto the equilibria of the moved grasp
  (the nearest equilibrium, f0 - G-bar^+ G-bar f0): what a fixture whose fingers push as set
  settles to.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._bound import _maps, polyhedral_bound
from ._contacts import Contacts
from ._grasp import grasp_matrix
from ._numerics import stiffness_data, stiffness_value
from ._wrenches import WrenchSet

__all__ = ["Margins", "MarginSpec", "margins"]

#: tolerance of the robust verdicts read from the load capacity (``robust``, the sampled
#: placement check): lambda* >= 1 - _RTOL holds (the certificate's own tolerance is 1e-8 of the
#: load scale; this is of the same order, on the dimensionless lambda). The stiffness bisection
#: uses :func:`robustgrasp.certify` itself.
_RTOL = 1e-7
#: the largest finite stiffness ratio the bisection tries (2^D - 1 corners each)
_KAPPA_MAX = 1e8


# ============================================================================ specification
@dataclasses.dataclass(frozen=True)
class MarginSpec:
    """Margins a synthesised design must meet (``synthesize(..., margins=MarginSpec(...))``).

    Attributes:
        load_factor: lambda >= 1: the design must hold lambda * W (its load capacity is then
            >= lambda). The design is optimised against lambda * W.
        friction_factor: phi >= 1: the design must hold with every friction coefficient divided
            by phi (its friction margin mu' is then <= mu / phi). Optimised against mu / phi.
        placement_tolerance: delta >= 0 [m]: the design must hold with its contacts moved by up
            to delta along the surface (planar: arc length, each contact independently in
            [-delta, delta]; spatial: a tangent offset of length <= delta, to first order in
            delta). Optimised against ``placement_samples`` perturbed placements per
            candidate (the worst one's preload), and the preload is re-solved so that it holds
            at all of them; the check reported is on ``check_samples`` fresh offsets.
        placement_samples: offsets per candidate during the search (planar: the 2^k sign
            corners of the offset box first, then uniform draws; the search costs this many
            times more LP solves).
        check_samples: fresh offsets of the sampled check of the returned design.
        seed: seeds the offsets.

    Examples:
        >>> import robustgrasp as rg
        >>> spec = rg.MarginSpec(load_factor=1.5, friction_factor=1.25, placement_tolerance=1e-3)
        >>> spec.placement_samples, rg.MarginSpec.coerce(True) == rg.MarginSpec.recommended()
        (16, True)

    ``MarginSpec()`` asks for nothing (a plain design with its margins reported);
    :meth:`recommended` is the default of ``synthesize(margins=True)``: load factor 1.5,
    friction factor 1.25 (mu = 0.5 designed as 0.4), no placement tolerance -- a placement
    tolerance depends on the fixture's machining and must be stated by its engineer.
    """

    load_factor: float = 1.0
    friction_factor: float = 1.0
    placement_tolerance: float = 0.0
    placement_samples: int = 16
    check_samples: int = 256
    seed: int = 0

    def __post_init__(self):
        for name in ("load_factor", "friction_factor"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or \
                    not (math.isfinite(v) and v >= 1.0):
                raise ValueError(f"margins: {name} must be a finite number >= 1, got {v!r}")
        d = self.placement_tolerance
        if isinstance(d, bool) or not isinstance(d, (int, float, np.number)) or \
                not (math.isfinite(d) and d >= 0.0):
            raise ValueError(f"margins: placement_tolerance must be a finite length >= 0 [m], "
                             f"got {d!r}")
        for name in ("placement_samples", "check_samples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"margins: {name} must be a positive int, got {v!r}")

    @classmethod
    def recommended(cls) -> MarginSpec:
        """Load factor 1.5, friction factor 1.25, no placement tolerance."""
        return cls(load_factor=1.5, friction_factor=1.25)

    @classmethod
    def coerce(cls, spec) -> MarginSpec | None:
        """A :class:`MarginSpec` from a spec, a dict of its fields, True (recommended) or None."""
        if spec is None or spec is False:
            return None
        if spec is True:
            return cls.recommended()
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, dict):
            unknown = set(spec) - {f.name for f in dataclasses.fields(cls)}
            if unknown:
                raise ValueError(f"margins: unknown key(s) {sorted(unknown)}; expected some of "
                                 f"{[f.name for f in dataclasses.fields(cls)]}")
            return cls(**spec)
        raise ValueError(f"margins: expected a MarginSpec, a dict, True or None, got "
                         f"{type(spec).__name__}")


# ============================================================================ the result
@dataclasses.dataclass(frozen=True)
class Margins:
    """The safety margins of one grasp and preload (plain Python numbers; ``print`` shows a
    table). Exact unless a field says otherwise.

    Attributes:
        load_capacity: lambda* [-]: f0 stays robust for lambda * W for every lambda in
            [load_lower, lambda*] (inf: for every lambda). A design made for W has lambda* >= 1.
        load_lower: the smallest lambda (0 unless the preload alone leaves a cone).
        load_worst: (wrench vertex j, contact i) where lambda* is attained.
        friction: (k,) mu'_i: the smallest friction coefficient at which contact i still holds
            (inf: the contact separates under some load; no friction helps).
        friction_common: max_i mu'_i: the smallest common mu for all contacts.
        friction_factor: min_i mu_i / mu'_i: every mu may be divided by this (>= 1: robust).
        mu: (k,) the friction coefficients of the contacts.
        preload_band: (s_lo, s_hi): s * f0 is robust exactly for s in this interval (s_hi = inf
            unless the preload alone leaves a cone; s_lo <= 1 <= s_hi for a robust preload).
        stiffness_ratio: kappa of the check.
        stiffness_ratio_max: the largest kappa' for which f0 is robust (inf: any stiffnesses;
            ``stiffness_note`` says how it was found; exact up to the bisection's resolution).
        stiffness_note: how ``stiffness_ratio_max`` was found.
        placement_tolerance: delta checked [m] (None: no shape/params given).
        placement_samples: offsets sampled at delta.
        placement_worst: the smallest load capacity over those offsets (>= 1: every sampled
            placement holds). Sampled, not exact.
        placement_holds: placement_worst >= 1 (up to 1e-7).
        placement_max: the largest delta [m] at which all ``placement_samples`` unit offsets
            (scaled by delta) hold, by bisection -- sampled: the true tolerance is at most this.
        placement_first_order: (lambda* - 1) / ||d lambda* / d offset||_* [m]: the first-order
            estimate of the tolerance (dual norm over the offset set: l1 of the arc-length
            derivatives planar, sum of tangent-gradient norms spatial); None where the gradient
            is not finite.
        cone: ``"exact"`` or ``"pyramid"`` (spatial inscribed pyramid with ``facets`` facets).
        include_unloaded: the preload alone was required in the cones.
        robust: the preload is robust for W (load_lower <= 1 <= load_capacity).

    Examples:
        >>> import jax
        >>> jax.config.update("jax_enable_x64", True)
        >>> import robustgrasp as rg
        >>> c = rg.shapes.Ellipse(0.05, 0.025).contacts([0.07, 0.41, 0.74], mu=0.5)
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> m = rg.margins(c, 1.5 * rg.min_preload(c, W).forces, W)
        >>> print(m.table().splitlines()[3])
        | load capacity lambda* | 1.5 | holds lambda * W for lambda <= lambda* (exact) |
    """

    load_capacity: float
    load_lower: float
    load_worst: tuple
    friction: tuple
    friction_common: float
    friction_factor: float
    mu: tuple
    preload_band: tuple
    stiffness_ratio: float
    stiffness_ratio_max: float
    stiffness_note: str
    placement_tolerance: float | None = None
    placement_samples: int = 0
    placement_worst: float | None = None
    placement_holds: bool | None = None
    placement_max: float | None = None
    placement_first_order: float | None = None
    cone: str = "exact"
    include_unloaded: bool = True
    robust: bool = True

    def to_dict(self) -> dict:
        """JSON-ready (inf as None)."""
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None if v > 0 else "-inf"
            if isinstance(v, tuple):
                return [clean(x) for x in v]
            return v

        return {k: clean(v) for k, v in dataclasses.asdict(self).items()}

    def table(self) -> str:
        """A markdown table of the margins."""
        def num(x, fmt=".4g"):
            if x is None:
                return "-"
            return "inf" if math.isinf(x) else format(x, fmt)

        kap = "inf" if math.isinf(self.stiffness_ratio) else f"{self.stiffness_ratio:g}"
        rows = [
            ("load capacity lambda*", num(self.load_capacity),
             f"holds lambda * W for lambda <= lambda* (exact{', from ' + num(self.load_lower) if self.load_lower > 0 else ''})"),  # noqa: E501
            ("friction mu' (common)", num(self.friction_common),
             f"smallest common mu that holds (exact); mu = "
             f"{', '.join(num(m, '.3g') for m in self.mu)}; factor {num(self.friction_factor)}"),
            ("friction mu'_i per contact", ", ".join(num(m) for m in self.friction),
             "smallest mu at each contact (exact)"),
            ("preload band s", f"[{num(self.preload_band[0])}, {num(self.preload_band[1])}]",
             "s * f0 robust (exact)"),
            ("stiffness ratio up to", num(self.stiffness_ratio_max),
             f"checked at kappa = {kap}; {self.stiffness_note}"),
        ]
        if self.placement_tolerance is not None:
            rows.append((
                f"placement delta = {self.placement_tolerance * 1e3:.3g} mm",
                "holds" if self.placement_holds else "FAILS",
                f"sampled ({self.placement_samples} offsets, worst lambda* "
                f"{num(self.placement_worst)}); not exact"))
        if self.placement_max is not None:
            fo = self.placement_first_order
            rows.append((
                "placement tolerance", f"{num(self.placement_max * 1e3)} mm",
                f"largest delta holding at all {self.placement_samples} sampled offsets (an "
                f"upper estimate, not exact); first-order estimate "
                f"{num(None if fo is None else fo * 1e3)} mm"))
        cone = self.cone + ("" if self.include_unloaded else ", preload alone not required")
        lines = [f"margins ({cone}; {'robust' if self.robust else 'NOT robust'} for W)",
                 "| margin | value | meaning |", "|---|---|---|"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
        return "\n".join(lines)

    def __str__(self):
        return self.table()


# ============================================================================ exact kernels
def _linear_rows(contacts: Contacts, cone: str, facets: int):
    """(C (L, D), owner (L,)) of the cone rows c . f >= 0 that are linear: f^n >= 0, the planar
    Coulomb rows mu f^n -+ f^t, the spatial pyramid (cone='pyramid'), the soft-finger torsion
    rows. Exact spatial Coulomb cones are handled by :func:`_quadratic_interval`."""
    D, k = contacts.n_coords, contacts.k
    ni, ti, si = contacts.normal_index, contacts.tangent_index, contacts.torsion_index
    mu = jnp.asarray(contacts.mu)
    rows, owner = [], []

    def add(i, entries):
        r = jnp.zeros(D, mu.dtype)
        for idx, val in entries:
            r = r.at[int(idx)].add(val)
        rows.append(r)
        owner.append(i)

    for i in range(k):
        add(i, [(ni[i], 1.0)])
        if ti.shape[1] == 1:
            add(i, [(ni[i], mu[i]), (ti[i, 0], -1.0)])
            add(i, [(ni[i], mu[i]), (ti[i, 0], 1.0)])
        elif ti.shape[1] == 2 and cone == "pyramid":
            cf = math.cos(math.pi / facets)
            for ell in range(facets):
                phi = 2 * math.pi * ell / facets
                add(i, [(ni[i], mu[i] * cf), (ti[i, 0], -math.cos(phi)),
                        (ti[i, 1], -math.sin(phi))])
        if si.shape[1]:
            g = jnp.asarray(contacts.torsion)[i]
            add(i, [(ni[i], g), (si[i, 0], -1.0)])
            add(i, [(ni[i], g), (si[i, 0], 1.0)])
    return jnp.stack(rows), np.array(owner)


def _safe_div(a, b):
    ok = b != 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def _linear_interval(a, b):
    """{t : a + t b >= 0} as (lo, hi) (elementwise; empty: lo = inf, hi = -inf)."""
    inf = jnp.inf
    r = -_safe_div(a, b)
    lo = jnp.where(b > 0, r, jnp.where((b == 0) & (a < 0), inf, -inf))
    hi = jnp.where(b < 0, r, jnp.where((b == 0) & (a < 0), -inf, inf))
    return lo, hi


def _quadratic_interval(un, ut, vn, vt, mu):
    """{t : mu (un + t vn) - ||ut + t vt|| >= 0} as (lo, hi), exactly (elementwise over (...,)
    with ut, vt (..., 2)). g(t) = mu (un + t vn) - ||ut + t vt|| is concave, so the set is an
    interval; its ends are roots of q(t) = mu^2 (un + t vn)^2 - ||ut + t vt||^2. The segments
    between the real roots are classified by g at one interior point each."""
    A = mu**2 * vn**2 - jnp.sum(vt * vt, -1)
    B = 2 * (mu**2 * un * vn - jnp.sum(ut * vt, -1))
    C = mu**2 * un**2 - jnp.sum(ut * ut, -1)

    def g(t):
        return mu * (un + t * vn) - jnp.linalg.norm(ut + t[..., None] * vt, axis=-1)

    disc = B * B - 4 * A * C
    quad = jnp.abs(A) > 1e-14 * (jnp.abs(B) + jnp.abs(C) + mu**2 * vn**2 + jnp.sum(vt * vt, -1))
    sq = jnp.sqrt(jnp.where(disc > 0, disc, 0.0))
    # stable roots: q = -(B + sign(B) sq) / 2, roots q / A and C / q
    qq = -0.5 * (B + jnp.where(B >= 0, 1.0, -1.0) * sq)
    r1q = _safe_div(qq, A)
    r2q = _safe_div(C, qq)
    r_lin = -_safe_div(C, B)
    has2 = quad & (disc >= 0) & (qq != 0)
    has1 = (~quad) & (B != 0)
    inf = jnp.inf
    ra = jnp.where(has2, jnp.minimum(r1q, r2q), jnp.where(has1, r_lin, inf))
    rb = jnp.where(has2, jnp.maximum(r1q, r2q), inf)
    # segments (-inf, ra), (ra, rb), (rb, inf) with test points
    fa = jnp.where(jnp.isfinite(ra), ra, 0.0)
    fb = jnp.where(jnp.isfinite(rb), rb, fa)
    big = 1.0 + jnp.abs(fa) + jnp.abs(fb)
    t0 = fa - big
    t1 = 0.5 * (fa + fb)
    t2 = fb + big
    none = ~jnp.isfinite(ra)
    ok0 = g(jnp.where(none, 0.0, t0)) >= 0
    ok1 = (g(t1) >= 0) & jnp.isfinite(rb)
    ok2 = (g(t2) >= 0) & jnp.isfinite(ra)
    lo = jnp.where(ok0, -inf, jnp.where(ok1, ra, jnp.where(ok2, jnp.where(jnp.isfinite(rb), rb,
                                                                              ra), inf)))
    hi = jnp.where(none, jnp.where(ok0, inf, -inf),
                   jnp.where(ok2, inf, jnp.where(ok1, rb, jnp.where(ok0, ra, -inf))))
    # a single touching root (lo > hi after all) means empty
    return lo, hi


def _path_intervals(contacts: Contacts, U, V, cone: str, facets: int):
    """For paths t -> U + t V (P, D): the interval of t keeping each contact in its cone,
    (lo (P, k), hi (P, k))."""
    k = contacts.k
    C, owner = _linear_rows(contacts, cone, facets)
    lo_r, hi_r = _linear_interval(U @ C.T, V @ C.T)  # (P, L)
    onehot = jnp.asarray(owner[None, :] == np.arange(k)[:, None])  # (k, L)
    lo = jnp.max(jnp.where(onehot[None], lo_r[:, None, :], -jnp.inf), axis=-1)
    hi = jnp.min(jnp.where(onehot[None], hi_r[:, None, :], jnp.inf), axis=-1)
    ti = contacts.tangent_index
    if ti.shape[1] == 2 and cone == "exact":
        ni = contacts.normal_index
        mu = jnp.asarray(contacts.mu)
        ql, qh = _quadratic_interval(U[:, ni], U[:, ti], V[:, ni], V[:, ti], mu[None])
        lo, hi = jnp.maximum(lo, ql), jnp.minimum(hi, qh)
    return lo, hi


def _path_ends(contacts: Contacts, U, V, cone: str, facets: int):
    """The upper ends of the paths t -> U + t V per cone *row* (P, L[+k]) (and per exact
    spatial cone): each a smooth function of the geometry, unlike their minimum per contact."""
    C, _ = _linear_rows(contacts, cone, facets)
    _, hi = _linear_interval(U @ C.T, V @ C.T)
    ti = contacts.tangent_index
    if ti.shape[1] == 2 and cone == "exact":
        ni = contacts.normal_index
        mu = jnp.asarray(contacts.mu)
        _, qh = _quadratic_interval(U[:, ni], U[:, ti], V[:, ni], V[:, ti], mu[None])
        hi = jnp.concatenate([hi, qh], axis=1)
    return hi


def _bound_points(contacts: Contacts, vertices, kappa):
    """(P, D) bound points A_n w_j over all wrench vertices j and supports / corners n, and the
    vertex index of each (P,). ``kappa``: a Python number, or a finite ratio as a JAX scalar
    (data, possibly traced: :func:`robustgrasp._numerics.stiffness_data`)."""
    G = grasp_matrix(contacts)
    if isinstance(kappa, jax.Array):
        # polyhedral_bound's finite-kappa branch (the 2^D - 1 corner maps, invalid slots
        # repeating the first valid map) with kappa as data
        A, valid, _, _, _ = _maps(G, kappa)
        A = jnp.where(valid[:, None, None], A, A[jnp.argmax(valid)])
        pts = jnp.einsum("ndr,mr->mnd", A, jnp.asarray(vertices, A.dtype))
    else:
        pts = polyhedral_bound(G, vertices, kappa).points
    # pts (m, N, D); invalid slots repeat a valid point (harmless here)
    m, N, D = pts.shape
    return pts.reshape(m * N, D), np.repeat(np.arange(m), N)


def _project(contacts: Contacts, f0):
    """The nearest equilibrium f0 - G^+ G f0 of the grasp (orthogonal projection onto ker G)."""
    G = grasp_matrix(contacts)
    return f0 - jnp.linalg.pinv(G) @ (G @ f0)


@functools.partial(jax.jit, static_argnames=("finite", "cone", "facets"))
def _exact_jit(c, f0, V, kappa_data, finite, cone, facets):
    """Bound points and the three families of path intervals (load, preload band, f0 alone)."""
    P, _ = _bound_points(c, V, stiffness_value(kappa_data, finite))
    F0 = jnp.broadcast_to(f0, P.shape)
    load = _path_intervals(c, F0, P, cone, facets)
    band = _path_intervals(c, P, F0, cone, facets)
    alone = _path_intervals(c, f0[None], jnp.zeros_like(f0)[None], cone, facets)
    return P, load, band, alone


def _capacity(contacts, f0, vertices, kappa, cone, facets, include_unloaded):
    """(lambda_lo, lambda_hi, argmin point index, contact) of f0 + lambda P(W)."""
    P, _ = _bound_points(contacts, vertices, kappa)
    U = jnp.broadcast_to(f0, P.shape)
    lo, hi = _path_intervals(contacts, U, P, cone, facets)
    lo = jnp.maximum(jnp.max(lo), 0.0)
    if include_unloaded:
        l0, h0 = _path_intervals(contacts, f0[None], jnp.zeros_like(f0)[None], cone, facets)
        inside = jnp.all(h0 >= 0) & jnp.all(l0 <= 0)
        lo = jnp.where(inside, lo, jnp.inf)
    flat = jnp.argmin(hi)
    return lo, jnp.min(hi), flat


def _check_inputs(contacts, preload, wrenches, stiffness_ratio, cone, facets, include_unloaded):
    from ._bound import _check_ratio

    if not isinstance(contacts, Contacts) or contacts.points.ndim != 2:
        raise ValueError("contacts: expected one grasp, a robustgrasp.Contacts with points (k, d)")
    kappa = _check_ratio(stiffness_ratio)
    if not isinstance(wrenches, WrenchSet) or wrenches.dim != contacts.wrench_dim:
        raise ValueError(f"wrenches: expected a WrenchSet of dimension {contacts.wrench_dim}")
    if not wrenches.is_polytope:
        raise ValueError("wrenches: margins need a polytope W (vertices); give an enclosing "
                         "polytope of the ellipsoid (e.g. WrenchSet.box)")
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'exact' or 'pyramid', got {cone!r}")
    if isinstance(facets, bool) or not isinstance(facets, (int, np.integer)) or facets < 3:
        raise ValueError(f"facets: expected an int >= 3, got {facets!r}")
    if not isinstance(include_unloaded, (bool, np.bool_)):
        raise ValueError(f"include_unloaded: expected True or False, got {include_unloaded!r}")
    D = contacts.n_coords
    try:
        f0 = np.asarray(preload, np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ValueError(f"preload: expected {D} numbers ({e})") from None
    if f0.shape != (D,) or not np.all(np.isfinite(f0)):
        raise ValueError(f"preload: expected {D} finite numbers, got shape {np.shape(preload)}")
    return kappa, f0


def _to64(contacts: Contacts) -> Contacts:
    pts = np.asarray(contacts.points, np.float64)
    nrm = np.asarray(contacts.normals, np.float64)
    mu = np.asarray(contacts.mu, np.float64)
    if contacts.dim == 2:
        return Contacts.planar(pts, nrm, mu=mu, model=contacts.model)
    return Contacts.spatial(pts, nrm, mu=mu, model=contacts.model,
                            torsion=np.asarray(contacts.torsion, np.float64),
                            tangents=np.asarray(contacts.frames, np.float64)[:, :, 0])


# ============================================================================ placement
def unit_offsets(k: int, dim: int, n: int, seed: int = 0) -> np.ndarray:
    """n unit placement offsets: planar (n, k) in [-1, 1]^k (the 2^k sign corners first when
    n allows, k <= 12), spatial (n, k, 2) tangent-plane offsets in the unit disc (half on its
    rim). The first row is always the zero offset (the nominal placement)."""
    rng = np.random.default_rng(seed)
    if dim == 2:
        rows = [np.zeros(k)]
        if k <= 12:
            corners = ((np.arange(2**k)[:, None] >> np.arange(k)[None]) & 1) * 2.0 - 1.0
            rows += list(corners[: max(0, n - 1)])
        while len(rows) < n:
            rows.append(rng.uniform(-1.0, 1.0, k))
        return np.array(rows[:n])
    out = np.zeros((n, k, 2))
    ang = rng.uniform(0, 2 * np.pi, (n, k))
    rad = np.where(np.arange(n)[:, None] % 2 == 1, 1.0, np.sqrt(rng.uniform(0, 1, (n, k))))
    out[..., 0], out[..., 1] = rad * np.cos(ang), rad * np.sin(ang)
    out[0] = 0.0
    return out


def perturb_params(shape, params, offsets, delta):
    """Parameters moved by ``delta * offsets`` along the surface.

    Args:
        shape: a :mod:`robustgrasp.shapes` shape.
        params: (..., k) planar / (..., k, 2) spatial parameters.
        offsets: (M, k) planar in arc length units of delta / (M, k, 2) spatial tangent-plane
            coordinates (orthonormal basis from the parameter derivative of the point).
        delta: the offset length [m].

    Returns:
        (..., M, k[, 2]) parameters. Planar: exact arc length (s * perimeter is arc length).
        Spatial: delta * offset mapped to parameters by the least-squares inverse of the
        point's parameter Jacobian (exact to first order in delta).
    """
    offsets = jnp.asarray(offsets, params.dtype)
    if shape.dim == 2:
        off = offsets.reshape((1,) * (params.ndim - 1) + offsets.shape)
        return params[..., None, :] + off * (delta / shape.perimeter)

    # offsets (M, k, 2): contact i uses offsets[:, i]
    lead = params.shape[:-2]
    flat = params.reshape((-1,) + params.shape[-2:])

    def grasp(p):  # (k, 2) -> (M, k, 2)
        outs = []
        for i in range(p.shape[0]):
            J = jax.jacfwd(lambda x: shape.boundary(x)[0])(p[i])
            e1 = J[:, 0] / jnp.maximum(jnp.linalg.norm(J[:, 0]), 1e-300)
            n = shape.boundary(p[i])[1]
            e2 = jnp.cross(n, e1)
            d = delta * (offsets[:, i, 0, None] * e1 + offsets[:, i, 1, None] * e2)  # (M, 3)
            JtJ = J.T @ J + 1e-18 * jnp.eye(2, dtype=J.dtype)
            outs.append(p[i] + jnp.linalg.solve(JtJ, J.T @ d.T).T)
        return jnp.stack(outs, axis=1)

    out = jax.vmap(grasp)(flat)
    return out.reshape(lead + out.shape[1:])


@functools.partial(jax.jit, static_argnames=("model", "finite", "cone", "facets",
                                             "include_unloaded"))
def _placement_capacity(shape, params, mu, model, f0, vertices, kappa_data, finite, cone, facets,
                        include_unloaded, offsets, delta):
    """(M,) load capacity of the grasp with contacts moved by delta * offsets and f0 projected
    onto each moved grasp's equilibria."""
    kappa = stiffness_value(kappa_data, finite)
    pp = perturb_params(shape, jnp.asarray(params), offsets, delta)

    def one(p):
        c = shape.contacts(p, mu, model)
        return _capacity(c, _project(c, f0), vertices, kappa, cone, facets, include_unloaded)[1]

    # one placement at a time: a spatial grasp has ~1e4-1e5 bound points per placement, and a
    # vmap over hundreds of placements would hold them all at once
    return jax.lax.map(one, pp)


# ============================================================================ margins
def margins(
    contacts: Contacts,
    preload,
    wrenches: WrenchSet,
    *,
    stiffness_ratio=math.inf,
    cone: str = "exact",
    facets: int = 8,
    include_unloaded: bool = True,
    shape=None,
    params=None,
    placement_tolerance: float | None = None,
    placement_samples: int = 256,
    seed: int = 0,
) -> Margins:
    """The safety margins of a preload f0 for the wrench set W (see the module docstring).

    Args:
        contacts: one grasp (mu and the contact model are taken from it).
        preload: (D,) the preload f0 [N] (an equilibrium, G-bar f0 = 0).
        wrenches: W, a polytope (its vertices are used; the bound points are linear in w).
        stiffness_ratio: kappa of the check (math.inf: arbitrary stiffnesses, the paper's).
        cone: spatial cones: ``"exact"`` Coulomb cones (load capacity from quadratic roots) or
            ``"pyramid"`` (the inscribed ``facets``-pyramid of the LP designs); planar cones are
            always exact.
        facets: pyramid facets.
        include_unloaded: the preload alone must lie in the cones too.
        shape, params: the shape and the contact parameters (k,) / (k, 2) of ``contacts`` (a
            synthesised design's ``shape`` and ``params``); needed for the placement margin.
        placement_tolerance: delta [m] to check by sampling (default: none checked, only the
            sampled tolerance and its first-order estimate are reported).
        placement_samples: offsets sampled (planar: zero, the 2^k sign corners, then uniform).
        seed: seeds the offsets.

    Returns:
        :class:`Margins` (``print`` it for a table).

    Raises:
        ValueError: wrong types or shapes, an ellipsoidal W, params without a shape.

    Examples:
        >>> import jax
        >>> jax.config.update("jax_enable_x64", True)
        >>> import robustgrasp as rg
        >>> shape = rg.shapes.Ellipse(0.05, 0.025)
        >>> c = shape.contacts([0.07, 0.41, 0.74], mu=0.5)
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> f0 = rg.min_preload(c, W).forces
        >>> m = rg.margins(c, f0, W)
        >>> round(m.load_capacity, 6), round(m.friction_common, 6)  # a minimum is on the edge
        (1.0, 0.5)
        >>> m2 = rg.margins(c, 2 * f0, W)  # twice the preload holds twice the load
        >>> round(m2.load_capacity, 6), round(m2.preload_band[0], 6), m2.preload_band[1]
        (2.0, 0.5, inf)
        >>> m3 = rg.margins(c, 2 * f0, W, shape=shape, params=[0.07, 0.41, 0.74],
        ...                 placement_tolerance=2e-5, placement_samples=16)
        >>> m3.placement_holds, m3.placement_samples  # sampled, not exact
        (True, 16)
    """
    kappa, f0_np = _check_inputs(contacts, preload, wrenches, stiffness_ratio, cone, facets,
                                 include_unloaded)
    if (shape is None) != (params is None):
        raise ValueError("shape, params: give both (for the placement margin) or neither")
    if placement_tolerance is not None:
        if shape is None:
            raise ValueError("placement_tolerance: needs shape= and params=")
        if not (isinstance(placement_tolerance, (int, float, np.number))
                and math.isfinite(placement_tolerance) and placement_tolerance >= 0):
            raise ValueError(f"placement_tolerance: expected a length >= 0 [m], got "
                             f"{placement_tolerance!r}")
    if isinstance(placement_samples, bool) or not isinstance(placement_samples, (int, np.integer)) \
            or placement_samples < 1:
        raise ValueError(f"placement_samples: expected a positive int, got {placement_samples!r}")
    with jax.enable_x64(True):
        return _margins64(contacts, f0_np, wrenches, kappa, cone, int(facets),
                          bool(include_unloaded), shape, params, placement_tolerance,
                          int(placement_samples), seed)


def _margins64(contacts, f0_np, wrenches, kappa, cone, facets, include_unloaded, shape, params,
               delta, n_samples, seed):
    c = _to64(contacts)
    V = jnp.asarray(np.asarray(wrenches.vertices, np.float64))
    f0 = jnp.asarray(f0_np)
    k = c.k
    P, (lo, hi), (bl, bh), (l0, h0) = _exact_jit(c, f0, V, *stiffness_data(kappa, np.float64),
                                                 cone, facets)
    vid = np.repeat(np.arange(V.shape[0]), P.shape[0] // V.shape[0])
    Pn = np.asarray(P)
    # ---- load capacity
    lo_np, hi_np = np.asarray(lo), np.asarray(hi)
    load_hi = float(np.min(hi_np)) if hi_np.size else math.inf
    load_lo = max(float(np.max(lo_np)) if lo_np.size else 0.0, 0.0)
    l0, h0 = np.asarray(l0), np.asarray(h0)
    alone_ok = bool(np.all(h0 >= 0) and np.all(l0 <= 0))
    if include_unloaded and not alone_ok:
        load_lo = math.inf
    pi, ci = divmod(int(np.argmin(hi_np)), k) if hi_np.size else (0, 0)
    worst = (int(vid[pi]), int(ci))
    robust = load_lo <= 1.0 + _RTOL and load_hi >= 1.0 - _RTOL
    # ---- friction margin: mu'_i = max ||f^t|| / f^n over the forces f0 + b (and f0 alone)
    F = f0_np[None] + Pn
    if include_unloaded:
        F = np.concatenate([F, f0_np[None]])
    ni, ti = c.normal_index, c.tangent_index
    mu = np.asarray(c.mu, np.float64)
    fn = F[:, ni]
    if ti.shape[1] == 0:
        fric = np.zeros(k)
    else:
        ft = F[:, ti]
        if ti.shape[1] == 2 and cone == "pyramid":
            phi = 2 * np.pi * np.arange(facets) / facets
            dirs = np.stack([np.cos(phi), np.sin(phi)], -1)
            tn = np.max(np.einsum("pkt,lt->pkl", ft, dirs), -1) / math.cos(math.pi / facets)
        else:
            tn = np.linalg.norm(ft, axis=-1)
        tn = np.maximum(tn, 0.0)
        # a force at the cone's apex (f^n and f^t zero up to round-off of the load scale, a
        # contact that just unloads) holds for any mu; below that scale the ratio is noise
        tol = 1e-9 * max(float(np.max(np.abs(F))), 1e-300)
        apex = (np.abs(fn) <= tol) & (tn <= tol)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(apex, 0.0, np.where(fn > tol, tn / np.where(fn > tol, fn, 1.0),
                                                 np.inf))
        fric = np.max(ratio, axis=0)
    fric_common = float(np.max(fric))
    with np.errstate(divide="ignore", invalid="ignore"):
        fac = np.where(fric > 0, mu / np.where(fric > 0, fric, 1.0), np.inf)
    fric_factor = float(np.min(fac))
    # ---- preload band: s f0 + b in FC
    s_lo = max(float(jnp.max(bl)), 0.0)
    s_hi = float(jnp.min(bh))
    if include_unloaded and not alone_ok:
        s_lo, s_hi = math.inf, -math.inf  # s f0 alone leaves a cone for every s > 0
    # ---- stiffness ratio
    kmax, note = _stiffness_max(c, f0_np, wrenches, kappa, include_unloaded, robust)
    out = dict(
        load_capacity=load_hi, load_lower=load_lo, load_worst=worst,
        friction=tuple(float(x) for x in fric), friction_common=fric_common,
        friction_factor=fric_factor, mu=tuple(float(x) for x in mu),
        preload_band=(s_lo, s_hi), stiffness_ratio=kappa, stiffness_ratio_max=kmax,
        stiffness_note=note, cone=cone, include_unloaded=include_unloaded, robust=bool(robust))
    if shape is not None:
        out.update(_placement(shape, params, c, f0, V, kappa, cone, facets, include_unloaded,
                              delta, n_samples, seed, load_hi))
    return Margins(**out)


def _stiffness_max(c, f0, W, kappa, include_unloaded, robust):
    """Largest kappa' with f0 robust, by bisection in log kappa on the float64 certificate
    (:func:`robustgrasp.certify`, exact Coulomb cones). Robustness is monotone in kappa: the
    stiffness boxes [s, kappa s]^D are nested."""
    from ._certify import certify

    def holds(k):
        return certify(c, f0, W, stiffness_ratio=k, include_unloaded=include_unloaded).robust

    if not robust:
        return kappa, "not robust at the kappa of the check"
    if math.isinf(kappa):
        return math.inf, "holds for arbitrary stiffnesses (the paper's bound)"
    if holds(math.inf):
        return math.inf, "holds for arbitrary stiffnesses (kappa = inf certified)"
    if c.n_coords > 14:
        return kappa, f"at least the design's; not searched (D = {c.n_coords} > 14 coordinates)"
    if holds(_KAPPA_MAX):
        return _KAPPA_MAX, (f"certified up to {_KAPPA_MAX:.0e} (largest tried) but not at "
                            "kappa = inf (the bound jumps at degenerate supports)")
    lo, hi = math.log(kappa), math.log(_KAPPA_MAX)
    if not holds(kappa):
        return kappa, "the float64 certificate fails at the kappa of the check"
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        if holds(math.exp(mid)):
            lo = mid
        else:
            hi = mid
    return math.exp(lo), ("bisection in log kappa on the float64 certificate (relative "
                          "resolution 1e-4)")


def _placement(shape, params, c, f0, V, kappa, cone, facets, include_unloaded, delta, n_samples,
               seed, load_hi):
    if not hasattr(shape, "boundary") or not hasattr(shape, "param_dim"):
        raise ValueError(f"shape: expected a robustgrasp.shapes shape, got {type(shape).__name__}")
    p = jnp.asarray(np.asarray(params, np.float64))
    want = (c.k,) if shape.dim == 2 else (c.k, 2)
    if p.shape != want:
        raise ValueError(f"params: expected shape {want}, got {p.shape}")
    mu = jnp.asarray(c.mu)
    model = c.model
    offs = jnp.asarray(unit_offsets(c.k, shape.dim, n_samples, seed))

    def cap(d):
        return np.asarray(_placement_capacity(shape, p, mu, model, f0, V,
                                              *stiffness_data(kappa, np.float64),
                                              cone, facets, include_unloaded, offs,
                                              jnp.asarray(d)))

    out = dict(placement_samples=n_samples)
    if delta is not None:
        worst = float(np.min(cap(float(delta))))
        out.update(placement_tolerance=float(delta), placement_worst=worst,
                   placement_holds=bool(worst >= 1.0 - _RTOL))
    else:
        out.update(placement_tolerance=None)
    # largest sampled delta: bisection on min_m capacity(delta) >= 1
    size = float(shape.perimeter) if shape.dim == 2 else float(
        2 * np.max(np.linalg.norm(np.asarray(c.points), axis=-1)))
    if load_hi < 1.0 - _RTOL:
        dmax = 0.0
    else:
        lo_d, hi_d = 0.0, 0.05 * size
        if np.min(cap(hi_d)) >= 1.0 - _RTOL:
            lo_d = hi_d
        else:
            for _ in range(30):
                mid = 0.5 * (lo_d + hi_d)
                if np.min(cap(mid)) >= 1.0 - _RTOL:
                    lo_d = mid
                else:
                    hi_d = mid
                if hi_d - lo_d < 1e-4 * hi_d:
                    break
        dmax = lo_d
    out["placement_max"] = float(dmax)
    out["placement_first_order"] = _first_order(shape, p, mu, model, f0, V, kappa, cone, facets,
                                                include_unloaded, load_hi)
    return out


@functools.partial(jax.jit, static_argnames=("model", "finite", "cone", "facets",
                                             "include_unloaded"))
def _capacity_jac(shape, p, mu, model, f0, V, kappa_data, finite, cone, facets, include_unloaded):
    """Every path end lambda_a (a = bound point x contact) and its derivative with respect to
    the placement offsets (forward mode: few offsets, many ends)."""
    kappa = stiffness_value(kappa_data, finite)
    k = p.shape[0]
    zero = jnp.zeros((1, k) if shape.dim == 2 else (1, k, 2), p.dtype)

    def ends(e):
        pp = perturb_params(shape, p, e, 1.0)[0]
        c = shape.contacts(pp, mu, model)
        f = _project(c, f0)
        P, _ = _bound_points(c, V, kappa)
        return _path_ends(c, jnp.broadcast_to(f, P.shape), P, cone, facets).reshape(-1)

    return ends(zero), jax.jacfwd(ends)(zero)[:, 0]


def _first_order(shape, p, mu, model, f0, V, kappa, cone, facets, include_unloaded, load_hi):
    """(lambda* - 1) / max_a ||grad lambda_a||_* over the active ends a (those within 1e-6 of
    lambda*): lambda* is a minimum of smooth ends, so its first-order decrease along an offset
    u is max_a -grad lambda_a . u, and over the offset set (planar box: l1 dual norm of the
    arc-length derivatives; spatial discs: sum of the tangent-gradient norms) the worst is the
    largest active dual norm."""
    if not math.isfinite(load_hi):
        return math.inf
    if load_hi < 1.0:
        return 0.0
    hi, J = _capacity_jac(shape, p, mu, model, f0, V, *stiffness_data(kappa, np.float64), cone,
                          facets, include_unloaded)
    hi, J = np.asarray(hi), np.asarray(J)  # J: (A, k) planar / (A, k, 2) spatial [1/m]
    active = hi <= load_hi * (1 + 1e-6) + 1e-12
    Ja = J[active]
    if not np.all(np.isfinite(Ja)):
        return None
    dual = np.sum(np.abs(Ja), axis=1) if shape.dim == 2 else np.sum(
        np.linalg.norm(Ja, axis=-1), axis=1)
    worst = float(np.max(dual)) if dual.size else 0.0
    return math.inf if worst == 0 else (load_hi - 1.0) / worst


# ============================================================================ synthesis hook
@dataclasses.dataclass(frozen=True)
class PlacementSamples:
    """A shape wrapper that makes the synthesis score the worst of M perturbed placements.

    Every attribute is the wrapped shape's; the synthesis' candidate evaluation checks for
    :meth:`evaluate_worst` and scores each candidate by the largest required preload over the
    placements params + delta * offsets (infeasible if any is). A pytree: ``base`` and
    ``offsets`` are leaves, ``delta`` static.
    """

    base: Any
    offsets: Any
    delta: float = dataclasses.field(default=0.0, metadata=dict(static=True))

    def __getattr__(self, name):
        if name in ("base", "offsets", "delta"):
            raise AttributeError(name)
        return getattr(self.base, name)

    def evaluate_worst(self, params, angles, evaluate):
        """``evaluate(params, angles, shape)`` -> (value, feasible, *rest) per candidate (the
        synthesis' candidate scoring; ``angles`` (B, k) frame angles or None); here over the M
        placements of each of the B candidates: value = max, feasible = all, the rest (forces,
        status, ...) those of the nominal placement (offset 0)."""
        B = params.shape[0]
        pp = perturb_params(self.base, params, self.offsets, self.delta)  # (B, M, k[, 2])
        M = pp.shape[1]
        aa = None if angles is None else jnp.repeat(angles, M, axis=0)
        out = evaluate(pp.reshape((B * M,) + pp.shape[2:]), aa, shape=self.base)
        value = out[0].reshape(B, M)
        feas = out[1].reshape(B, M)
        allok = jnp.all(feas, axis=1)
        v = jnp.where(allok, jnp.max(jnp.where(feas, value, 0.0), axis=1), jnp.inf)
        rest = tuple(o.reshape((B, M) + o.shape[1:])[:, 0] for o in out[2:])
        return (v, allok) + rest


jax.tree_util.register_dataclass(PlacementSamples, data_fields=["base", "offsets"],
                                 meta_fields=["delta"])


def synthesis_problem(shape, n_contacts, wrenches, mu, spec):
    """The problem the search optimises for a :class:`MarginSpec`: (shape, wrenches, mu) with
    W scaled by the load factor, mu divided by the friction factor and, for a placement
    tolerance, the shape wrapped in :class:`PlacementSamples`."""
    W = wrenches.scale(spec.load_factor) if spec.load_factor != 1.0 else wrenches
    mu_d = np.asarray(mu, np.float64) / spec.friction_factor
    if spec.placement_tolerance > 0:
        offs = unit_offsets(n_contacts, shape.dim, spec.placement_samples, spec.seed)
        shape = PlacementSamples(shape, jnp.asarray(offs), float(spec.placement_tolerance))
    return shape, W, mu_d


def base_shape(shape):
    """The shape under a :class:`PlacementSamples` wrapper (or the shape itself)."""
    return shape.base if isinstance(shape, PlacementSamples) else shape


def robust_placement_preload(contacts, params, shape, wrenches, mu, spec, stiffness_ratio,
                             objective="max", cone="pyramid", facets=8, include_unloaded=True,
                             n_samples=None):
    """The least preload f0 (an equilibrium of the nominal grasp) whose projection onto every
    perturbed grasp's equilibria is robust there: one LP (HiGHS), float64.

    Rows at each perturbed placement m: C_m Pi_m f0 >= c_m, with C_m the cone rows (planar
    exact, spatial the inscribed pyramid), Pi_m = I - G_m^+ G_m and c_m the largest -C_m b over
    the bound points b of the design W at placement m. Returns (f0 (D,), value) or (None, inf).
    """
    from ._highs import linprog

    n = 2 * spec.placement_samples if n_samples is None else n_samples
    offs = unit_offsets(contacts.k, shape.dim, n, spec.seed + 1)
    with jax.enable_x64(True):
        c0 = _to64(contacts)
        p = jnp.asarray(np.asarray(params, np.float64))
        pp = np.asarray(perturb_params(shape, p, jnp.asarray(offs), spec.placement_tolerance))
        V = jnp.asarray(np.asarray(wrenches.vertices, np.float64))
        mu64 = jnp.asarray(np.asarray(mu, np.float64))
        G0 = np.asarray(grasp_matrix(c0))
        rows, rhs = [], []
        for q in pp:
            cm = shape.contacts(jnp.asarray(q), mu64, contacts.model)
            cm = _to64(cm)
            C, _ = _linear_rows(cm, cone if cm.dim == 3 else "exact", facets)
            C = np.asarray(C)
            Pts, _ = _bound_points(cm, V, stiffness_ratio)
            Gm = np.asarray(grasp_matrix(cm))
            Pi = np.eye(Gm.shape[1]) - np.linalg.pinv(Gm) @ Gm
            cvec = np.max(-(np.asarray(Pts) @ C.T), axis=0)
            if include_unloaded:
                cvec = np.maximum(cvec, 0.0)
            rows.append(C @ Pi)
            rhs.append(cvec)
    A = np.concatenate(rows)
    b = np.concatenate(rhs)
    r, D = G0.shape
    ni = contacts.normal_index
    k = contacts.k
    # tighten by a relative 1e-9 so round-off cannot put the forces a hair outside
    b = b + 1e-9 * np.max(np.abs(b))
    if objective == "max":
        obj = np.zeros(D + 1)
        obj[D] = 1.0
        A_ub = np.zeros((A.shape[0] + k, D + 1))
        A_ub[: A.shape[0], :D] = -A
        A_ub[A.shape[0] + np.arange(k), ni] = 1.0
        A_ub[A.shape[0]:, D] = -1.0
        b_ub = np.concatenate([-b, np.zeros(k)])
        A_eq = np.concatenate([G0, np.zeros((r, 1))], axis=1)
    else:
        obj = np.zeros(D)
        obj[ni] = 1.0
        A_ub, b_ub, A_eq = -A, -b, G0
    res = linprog(obj, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(r),
                  bounds=[(None, None)] * len(obj))
    if res.status != 0:
        return None, math.inf
    return res.x[:D], float(res.fun)


def synthesize_with_margins(synthesize, problem, margins, **run):
    """``synthesize(problem, **run)`` for ``margins`` (a :class:`MarginSpec`, dict or True): the
    search runs on :func:`synthesis_problem`'s problem, then :func:`finish_design` re-solves the
    preload for a placement tolerance and attaches the margins against the given W and mu."""
    spec = MarginSpec.coerce(margins)
    if spec is None:
        return synthesize(problem, **run)
    W, mu = problem.wrenches, problem.mu
    if not isinstance(W, WrenchSet) or not W.is_polytope:
        raise ValueError("margins: need a polytope wrench set (WrenchSet with vertices)")
    shape_d, W_d, mu_d = synthesis_problem(problem.shape, problem.n_contacts, W, mu, spec)
    design = synthesize(problem.replace(shape=shape_d, wrenches=W_d, mu=mu_d), **run)
    return finish_design(design, spec, problem)


def finish_design(design, spec, problem):
    """The margin step of ``synthesize``: for a placement tolerance, re-solve the preload so it
    holds at the perturbed placements; then compute the margins against the user's ``problem``
    (unscaled W and mu) and attach them (``design.margins``). Returns the new design."""
    wrenches, mu = problem.wrenches, problem.mu
    if not design.feasible:
        return dataclasses.replace(design, problem=problem)
    from ._certify import certify

    kappa = design.stiffness_ratio
    cone, facets, inc = problem.cone, problem.facets, problem.include_unloaded
    shape = problem.shape
    Wd = wrenches.scale(spec.load_factor) if spec.load_factor != 1.0 else wrenches
    mu_nom = np.broadcast_to(np.asarray(mu, np.float64), (design.contacts.k,))
    changes = dict(problem=problem)
    if spec.placement_tolerance > 0:
        cd = design.contacts.replace(mu=jnp.asarray(mu_nom / spec.friction_factor,
                                                    design.contacts.mu.dtype))
        f0, value = robust_placement_preload(cd, design.params, shape, Wd,
                                             mu_nom / spec.friction_factor, spec, kappa,
                                             design.objective, cone, facets, inc)
        if f0 is not None:
            from ._robust import robust_margin

            cert = certify(cd, f0, Wd, stiffness_ratio=kappa, include_unloaded=inc)
            status = "certified" if cert.robust else "uncertified"
            margin = float(robust_margin(cd, jnp.asarray(f0), Wd, kappa, inc, "exact", facets))
            changes.update(preload=f0, value=np.float64(value), certificate=cert, status=status,
                           margin=np.float64(margin))
            design = dataclasses.replace(design, message=(
                f"{status}: required preload {value:.6g} N ({design.objective} of normal "
                f"preloads) with {design.contacts.k} contacts, re-solved to hold at "
                f"{2 * spec.placement_samples} perturbed placements within "
                f"{spec.placement_tolerance * 1e3:.3g} mm (scipy HiGHS) and certified at "
                f"{spec.load_factor:g} x W, mu / {spec.friction_factor:g}; float64 margin "
                f"{cert.margin:.3g}"))
        else:
            changes.update(status="uncertified")
            design = dataclasses.replace(design, message=(
                "uncertified: no preload holds at every perturbed placement (HiGHS); the "
                "search's placement is kept with its nominal preload"))
    contacts = design.contacts.replace(mu=jnp.asarray(mu_nom, design.contacts.mu.dtype))
    changes["contacts"] = contacts
    f0 = changes.get("preload", design.preload)
    m = margins(contacts, f0, wrenches, stiffness_ratio=kappa, cone="exact",
                include_unloaded=inc, shape=shape, params=design.params,
                placement_tolerance=spec.placement_tolerance if spec.placement_tolerance > 0
                else None, placement_samples=spec.check_samples, seed=spec.seed + 2)
    changes["margins"] = m
    ok = (m.load_capacity >= spec.load_factor * (1 - 1e-6)
          and m.friction_factor >= spec.friction_factor * (1 - 1e-6)
          and (spec.placement_tolerance == 0 or bool(m.placement_holds)))
    msg = design.message + (f"; margins: load x{m.load_capacity:.3g}, friction factor "
                            f"{m.friction_factor:.3g}"
                            + (f", placement {spec.placement_tolerance * 1e3:.3g} mm "
                               f"{'holds' if m.placement_holds else 'FAILS'} on "
                               f"{m.placement_samples} samples"
                               if spec.placement_tolerance > 0 else "")
                            + ("" if ok else " -- SPEC NOT MET"))
    changes["message"] = msg
    return dataclasses.replace(design, **changes)
