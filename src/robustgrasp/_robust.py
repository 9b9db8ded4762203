"""Robust preloads against a convex wrench set W: Lemma 5.1, formula (18), the exact minimum.

A preload f0 (an equilibrium, G-bar f0 = 0) is *robust* for W when f0 + P_w stays in the friction
cones FC for every w in W (Lemma 5.1). By F3 this is a finite test: f0 + A_n w_j in FC for every
bound map A_n (basic solution or stiffness corner, :func:`robustgrasp.vertex_maps`) and every
vertex w_j of W — or, for any W, via its support function h_W.

For a cone written as linear rows F (planar Coulomb cones exactly; spatial cones by an inscribed
pyramid), each row l gives C_l f0 >= c_l with c_l = max_n h_W(-A_n^T C_l^T) (F4). The minimal
preload is then a tiny LP over the null space of G-bar, solved exactly by :mod:`._lp`. Spatial
Coulomb cones (an SOCP) are solved exactly by cutting planes: each round adds, per contact, the
supporting half-space of the cone at the worst force, until the worst violation is below tolerance.

All functions take one grasp; batch with ``jax.vmap``. Gradients with respect to contact geometry
flow through the optimal basis of the LP (implicit differentiation at the vertex).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._bound import _check_ratio, support_indices, vertex_maps
from ._contacts import Contacts
from ._grasp import grasp_matrix
from ._lp import solve_lp
from ._numerics import is_traced
from ._wrenches import WrenchSet

__all__ = [
    "PreloadStatus",
    "PreloadResult",
    "force_bounds",
    "lemma51_preload",
    "min_preload",
    "robust_margin",
    "smooth_robust_margin",
    "is_robust",
    "robust_constraints",
]


class PreloadStatus(enum.IntEnum):
    """Outcome of :func:`min_preload` (an int array under jit/vmap; compare with these)."""

    OPTIMAL = 0
    INFEASIBLE = 1
    NOT_CONVERGED = 2
    RANK_DEFICIENT = 3


_REASONS = {
    PreloadStatus.OPTIMAL: "optimal: exact minimum, certified by primal and dual feasibility",
    PreloadStatus.INFEASIBLE: (
        "infeasible: no equilibrium preload keeps f0 + P_w inside the friction cones for all w in "
        "W (the grasp is not force closure for these loads, e.g. mu = 0 with tangential load)"
    ),
    PreloadStatus.NOT_CONVERGED: "not converged: the solver did not certify optimality",
    PreloadStatus.RANK_DEFICIENT: (
        "rank deficient: G-bar does not have full rank, the contacts cannot resist every wrench"
    ),
}


@dataclasses.dataclass(frozen=True)
class PreloadResult:
    """Result of :func:`min_preload` for one grasp (leading axes under vmap).

    Attributes:
        forces: (D,) the preload f0 in contact coordinates [N] (NaN when not ``feasible``).
        value: () the objective at f0: sum or max of normal preloads [N], or the scale along
            ``direction``; +inf when not ``feasible``.
        feasible: () bool.
        status: () int, a :class:`PreloadStatus`.
        violation: () the worst relative cone violation of ``forces`` against the exact cone
            (<= 0 up to rounding when feasible; for the cutting-plane SOCP, what is left).
    """

    forces: jax.Array
    value: jax.Array
    feasible: jax.Array
    status: jax.Array
    violation: jax.Array

    @property
    def reason(self) -> str:
        """A readable message for the status (one grasp)."""
        return _REASONS[PreloadStatus(int(self.status))]


jax.tree_util.register_dataclass(
    PreloadResult,
    data_fields=["forces", "value", "feasible", "status", "violation"],
    meta_fields=[],
)


# ----------------------------------------------------------------------------- cone rows
def _cone_rows(contacts: Contacts, cone: str, facets: int, include_normal: bool):
    """Linear rows F with F f_i >= 0 for each contact's cone (or its inscribed pyramid).

    Returns (C (L, D), row_contact (L,) numpy int).
    """
    D = contacts.n_coords
    k = contacts.k
    ni = contacts.normal_index
    ti = contacts.tangent_index
    si = contacts.torsion_index
    mu = contacts.mu
    rows, owner = [], []

    def row(i, entries):
        r = jnp.zeros(D, contacts.points.dtype)
        for idx, val in entries:
            r = r.at[idx].set(val)
        rows.append(r)
        owner.append(i)

    for i in range(k):
        if contacts.model == "frictionless":
            row(i, [(ni[i], 1.0)])
            continue
        if contacts.dim == 2:
            row(i, [(ti[i, 0], -1.0), (ni[i], mu[i])])
            row(i, [(ti[i, 0], 1.0), (ni[i], mu[i])])
        elif cone == "pyramid":
            c = math.cos(math.pi / facets)
            for ell in range(facets):
                phi = 2 * math.pi * ell / facets
                row(i, [(ti[i, 0], -math.cos(phi)), (ti[i, 1], -math.sin(phi)), (ni[i], mu[i] * c)])
        if contacts.model == "soft":
            g = contacts.torsion[i]
            row(i, [(si[i, 0], -1.0), (ni[i], g)])
            row(i, [(si[i, 0], 1.0), (ni[i], g)])
        if include_normal or (contacts.dim == 3 and cone == "exact"):
            row(i, [(ni[i], 1.0)])
    return jnp.stack(rows), np.array(owner)


def _needs_normal_rows(contacts: Contacts) -> bool:
    # mu > 0 makes f^n >= 0 implied by the two Coulomb rows (their sum is 2 mu f^n); keep the
    # explicit row only when mu may be zero. A traced mu keeps it: safe, but the vertex LP then
    # enumerates C(3k, k) instead of C(2k, k) bases (84 instead of 20 for k = 3), so Contacts
    # keeps a mu given as a number concrete (numpy) even inside jit / vmap.
    if contacts.model == "frictionless":
        return False
    if is_traced(contacts.mu):
        return True
    return bool(np.any(np.asarray(contacts.mu) <= 0))


def _bound_maps(contacts, stiffness_ratio):
    Gbar = grasp_matrix(contacts)
    A, valid, had, tol = vertex_maps(Gbar, stiffness_ratio)
    return Gbar, A, valid, had


def _row_offsets(A, valid, C, W: WrenchSet, include_unloaded: bool):
    """c_l = max over valid maps n of h_W(-A_n^T C_l): the robust right-hand sides (F3, F4)."""
    dirs = -jnp.einsum("ndr,ld->nlr", A, C)  # (N, L, r)
    h = W.support(dirs)  # (N, L)
    h = jnp.where(valid[:, None], h, -jnp.inf)
    c = jnp.max(h, axis=0)
    if include_unloaded:
        c = jnp.maximum(c, 0.0)
    return c


def robust_constraints(
    contacts: Contacts,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    include_unloaded=True,
    cone="pyramid",
    facets=8,
):
    """The linear robust constraints C f0 >= c of F4 (exact for planar cones).

    Returns ``(C (L, D), c (L,), row_contact (L,))``. For spatial contacts the Coulomb cone is
    replaced by the inscribed pyramid with ``facets`` faces (conservative).
    """
    _check_wrenches(contacts, wrenches)
    _, A, valid, _ = _bound_maps(contacts, stiffness_ratio)
    C, owner = _cone_rows(contacts, "pyramid", facets, _needs_normal_rows(contacts))
    return C, _row_offsets(A, valid, C, wrenches, include_unloaded), owner


def _check_wrenches(contacts: Contacts, W):
    if not isinstance(W, WrenchSet):
        raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got {type(W).__name__}")
    if W.dim != contacts.wrench_dim:
        raise ValueError(
            f"wrenches: W has dimension {W.dim} but {'planar' if contacts.dim == 2 else 'spatial'} "
            f"contacts need wrenches of dimension {contacts.wrench_dim}"
        )


# ----------------------------------------------------------------------------- Lemma 5.1
def force_bounds(contacts: Contacts, wrenches: WrenchSet, stiffness_ratio=math.inf):
    """Lemma 5.1's bounds: m_i = min Delta f_i^n and M_i = max |Delta f_i^t| over U_{w in W} P_w.

    Exact by F3 (a minimum of a linear and a maximum of a convex function over the union are
    attained at bound points of W's vertices). For an ellipsoid W, m_i and planar M_i are exact
    via the support function; spatial M_i is then bounded above with 64 tangent directions
    (max_l h / cos(pi/64), conservative by 0.12 %).

    Returns:
        (m (k,), M (k,)) in N. M is 0 for frictionless contacts.
    """
    _check_wrenches(contacts, wrenches)
    _, A, valid, _ = _bound_maps(contacts, stiffness_ratio)
    ni, ti = contacts.normal_index, contacts.tangent_index
    neg_inf = -jnp.inf

    def hmax(rows):  # rows (L, D) -> max over valid n of h_W(A_n^T row_l), (L,)
        h = wrenches.support(jnp.einsum("ndr,ld->nlr", A, rows))
        return jnp.max(jnp.where(valid[:, None], h, neg_inf), axis=0)

    eye = jnp.eye(contacts.n_coords, dtype=A.dtype)
    m = -hmax(-eye[ni])
    if ti.shape[1] == 0:
        return m, jnp.zeros_like(m)
    if ti.shape[1] == 1:
        Mt = jnp.maximum(hmax(eye[ti[:, 0]]), hmax(-eye[ti[:, 0]]))
        return m, Mt
    if wrenches.is_polytope:
        V = wrenches.vertices
        pts = jnp.einsum("ndr,jr->jnd", A, V)  # (m, N, D)
        tang = jnp.linalg.norm(pts[..., ti], axis=-1)  # (m, N, k)
        tang = jnp.where(valid[None, :, None], tang, neg_inf)
        return m, jnp.max(tang, axis=(0, 1))
    p = 64
    phi = 2 * np.pi * np.arange(p) / p
    Ms = []
    for i in range(contacts.k):
        rows = np.cos(phi)[:, None] * np.asarray(eye[ti[i, 0]]) + np.sin(phi)[:, None] * np.asarray(
            eye[ti[i, 1]]
        )
        Ms.append(jnp.max(hmax(jnp.asarray(rows, A.dtype))) / math.cos(math.pi / p))
    return m, jnp.stack(Ms)


def lemma51_preload(
    contacts: Contacts,
    wrenches: WrenchSet,
    direction,
    stiffness_ratio=math.inf,
    printed: bool = False,
):
    """The smallest lambda such that lambda * direction satisfies formula (18) (corrected).

    Corrected (DESIGN.md errata): f_i^n > 2 / ((1 - s_i) mu_i) * max(-mu_i m_i, M_i), with
    s_i = |f_i^t| / (mu_i f_i^n) of the direction. ``printed=True`` uses the paper's printed
    max(-m_i, M_i), which is *not* sufficient when mu > 1 (kept to show it failing). The bound is
    an infimum (the inequality is strict); any larger scale works.

    Args:
        direction: (D,) an equilibrium preload direction (G-bar d = 0) strictly inside every
            friction cone (s_i < 1, d_i^n > 0).

    Returns:
        () the scale lambda [dimensionless; lambda * direction is in N].
    """
    _check_wrenches(contacts, wrenches)
    d = _check_direction(contacts, direction)
    if contacts.model == "frictionless" or contacts.dim != 2:
        if contacts.dim != 2:
            raise ValueError("contacts: formula (18) is the paper's planar rule; use min_preload")
        raise ValueError("contacts: formula (18) needs frictional contacts; use min_preload")
    m, M = force_bounds(contacts, wrenches, stiffness_ratio)
    mu = contacts.mu
    dn = d[contacts.normal_index]
    dt = jnp.abs(d[contacts.tangent_index[:, 0]])
    s = dt / (mu * dn)
    if not is_traced(s) and np.any(np.asarray(s) >= 1):
        raise ValueError("direction: must lie strictly inside every friction cone (s_i < 1)")
    brk = -m if printed else -mu * m
    need = 2.0 / ((1.0 - s) * mu) * jnp.maximum(brk, M)
    return jnp.max(need / dn)


def _check_direction(contacts: Contacts, direction):
    d = jnp.asarray(direction, contacts.points.dtype)
    if d.shape != (contacts.n_coords,):
        raise ValueError(f"direction: expected shape ({contacts.n_coords},), got {d.shape}")
    if not is_traced(d):
        G = np.asarray(grasp_matrix(contacts), np.float64)
        dd = np.asarray(d, np.float64)
        res = np.linalg.norm(G @ dd) / max(np.linalg.norm(dd), 1e-300)
        if not np.isfinite(res) or res > 1e-6:
            raise ValueError(
                "direction: must be an equilibrium preload (G-bar d = 0); "
                f"||G d|| / ||d|| = {res:.3g}"
            )
        if np.any(dd[contacts.normal_index] <= 0):
            raise ValueError("direction: every normal component must be > 0")
    return d


# ----------------------------------------------------------------------------- min preload
def _null_basis(Gbar, had):
    """E (D, m) with f = E nu: nu are the coordinates off the best-conditioned support S*.

    E[S*] = -G_S*^{-1} G_N, E[N] = I. Differentiable (no SVD) and exact.
    """
    r, D = Gbar.shape
    S_all = support_indices(D, r)
    best = jnp.argmax(had)
    S = jnp.asarray(S_all)[best]  # (r,)
    mask = jnp.zeros(D, bool).at[S].set(True)
    N = jnp.argsort(mask, stable=True)[: D - r]  # complement, in increasing order
    GS = Gbar[:, S]
    GN = Gbar[:, N]
    from ._bound import _inv

    X = -(_inv(GS) @ GN) if r == 3 else -jnp.linalg.solve(GS, GN)  # (r, m)
    E = jnp.zeros((D, D - r), Gbar.dtype).at[N].set(jnp.eye(D - r, dtype=Gbar.dtype))
    E = E.at[S].set(X)
    return E


def min_preload(
    contacts: Contacts,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    objective="sum",
    include_unloaded=True,
    cone="exact",
    facets=8,
    direction=None,
    method="auto",
    cut_rounds=12,
) -> PreloadResult:
    """The exact minimal robust preload (F3, F4): min objective(f0) s.t. G-bar f0 = 0 and
    f0 + b in FC for every bound point b at every wrench of W.

    Args:
        contacts: one grasp (vmap for many).
        wrenches: the wrench set W (dimension 3 planar / 6 spatial).
        stiffness_ratio: kappa (math.inf: the paper's bound).
        objective: ``"sum"`` (sum_i f0_i^n) or ``"max"`` (max_i f0_i^n). Ignored with ``direction``.
        include_unloaded: also require f0 alone (w = 0) in the cones (the safe default).
        cone: spatial only: ``"exact"`` (Coulomb cones, SOCP by cutting planes) or ``"pyramid"``
            (inscribed pyramid with ``facets`` faces: an LP, conservative).
        direction: optional (D,) equilibrium direction: minimal scale lambda of lambda * d.
        method: LP method, see :func:`robustgrasp._lp.solve_lp`.
        cut_rounds: cutting-plane rounds for the exact spatial cone.

    Returns:
        :class:`PreloadResult`. Infeasible instances have ``feasible=False``, ``value=inf``,
        NaN ``forces`` and a status saying why, never a number.

    Many grasps: :func:`robustgrasp.min_preload_batch` solves the same LP for a whole batch with
    the batch axis last (planar k = 3: ~2.5e5 grasps/s, 2-3x ``jax.vmap`` of this function).
    Under ``jax.vmap`` over a batched :class:`Contacts`, mu is traced, so the LP keeps explicit
    f^n >= 0 rows in case some mu is 0: many more bases (planar k = 4, max objective: 8008, the
    interior point instead of vertex enumeration). Build the contacts inside the vmapped
    function with a numeric mu, or use ``min_preload_batch``, which reads mu concretely.
    """
    _check_wrenches(contacts, wrenches)
    if objective not in ("sum", "max"):
        raise ValueError(f"objective: expected 'sum' or 'max', got {objective!r}")
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'exact' or 'pyramid', got {cone!r}")
    if not (isinstance(facets, int) and facets >= 3):
        raise ValueError(f"facets: expected an int >= 3, got {facets!r}")
    spatial_exact = contacts.dim == 3 and cone == "exact" and contacts.model != "frictionless"
    kappa = _check_ratio(stiffness_ratio)
    if direction is not None:
        d = _check_direction(contacts, direction)
        if spatial_exact:
            raise ValueError(
                "direction: along a direction, use cone='pyramid' for spatial contacts"
            )
        return _scale_along_jit(
            contacts, wrenches, d, kappa, include_unloaded, facets, _needs_normal_rows(contacts)
        )
    # decided here, outside the jit boundary, where a mu given as a number is still concrete
    normal_rows = _needs_normal_rows(contacts)
    return _min_preload_jit(
        contacts, wrenches, kappa, objective, include_unloaded, spatial_exact, facets, method,
        int(cut_rounds), normal_rows,
    )


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5, 6, 7, 8, 9))
def _min_preload_jit(
    contacts, wrenches, kappa, objective, include_unloaded, spatial_exact, facets, method,
    cut_rounds, normal_rows,
):
    Gbar, A, valid, had = _bound_maps(contacts, kappa)
    rank_ok = jnp.any(valid) if math.isinf(kappa) else jnp.all(valid)
    C, owner = _cone_rows(contacts, "exact" if spatial_exact else "pyramid", facets, normal_rows)
    c = _row_offsets(A, valid, C, wrenches, include_unloaded)
    ni = contacts.normal_index
    dtype = Gbar.dtype
    E = _null_basis(Gbar, had)
    if spatial_exact:
        # Cutting planes, static shapes: start from the circumscribed square |t1|, |t2| <= mu f^n
        # (valid cuts of the Coulomb cone); each round adds, per contact, the supporting plane of
        # the cone at the worst bound force. Empty slots hold the trivial row 0 >= -1.
        C0, c0 = _cuts_initial(contacts, A, valid, wrenches, include_unloaded)
        k, D = contacts.k, contacts.n_coords
        n_base = C.shape[0] + C0.shape[0]
        C = jnp.concatenate([C, C0, jnp.zeros((k * cut_rounds, D), dtype)])
        c = jnp.concatenate([c, c0, -jnp.ones(k * cut_rounds, dtype)])
        def one_round(rnd, Cc):
            C, c = Cc
            sol, f = _solve_preload_lp(C, c, E, ni, objective, method, dtype)
            f = jnp.where(sol.feasible, f, 0.0)
            Cn, cn = _cuts_at(contacts, A, valid, wrenches, include_unloaded, f)
            start = n_base + rnd * k
            C = jax.lax.dynamic_update_slice(C, Cn, (start, 0))
            c = jax.lax.dynamic_update_slice(c, cn, (start,))
            return C, c

        C, c = jax.lax.fori_loop(0, cut_rounds, one_round, (C, c))
    sol, f = _solve_preload_lp(C, c, E, ni, objective, method, dtype)
    viol = _exact_violation(contacts, A, valid, wrenches, include_unloaded, f, C, c, spatial_exact)
    tol_viol = 1e-6 if dtype == jnp.float64 else 1e-3
    converged = sol.optimal & (viol <= tol_viol)
    feasible = sol.feasible & rank_ok & (viol <= tol_viol)
    status = jnp.where(
        ~rank_ok,
        PreloadStatus.RANK_DEFICIENT,
        jnp.where(
            ~sol.feasible,
            PreloadStatus.INFEASIBLE,
            jnp.where(converged, PreloadStatus.OPTIMAL, PreloadStatus.NOT_CONVERGED),
        ),
    ).astype(jnp.int32)
    value = f[ni].sum() if objective == "sum" else jnp.max(f[ni])
    return PreloadResult(
        forces=jnp.where(feasible, f, jnp.nan),
        value=jnp.where(feasible, value, jnp.inf),
        feasible=feasible,
        status=status,
        violation=viol,
    )


def _solve_preload_lp(C, c, E, ni, objective, method, dtype):
    CE = C @ E  # (L, m)
    m = E.shape[1]
    if objective == "sum":
        obj = jnp.sum(E[ni], axis=0)
        sol = solve_lp(obj, CE, c, method=method)
        return sol, E @ sol.x
    # max: variables (nu, t), min t s.t. CE nu >= c, t - f_i^n >= 0
    k = len(ni)
    A1 = jnp.concatenate([CE, jnp.zeros((CE.shape[0], 1), dtype)], axis=1)
    A2 = jnp.concatenate([-E[ni], jnp.ones((k, 1), dtype)], axis=1)
    obj = jnp.zeros(m + 1, dtype).at[m].set(1.0)
    sol = solve_lp(obj, jnp.concatenate([A1, A2]), jnp.concatenate([c, jnp.zeros(k, dtype)]),
                   method=method)
    return sol, E @ sol.x[:m]


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _scale_along_jit(contacts, W, d, kappa, include_unloaded, facets, normal_rows):
    """min lambda s.t. C (lambda d) >= c: lambda = max_l c_l / (C d)_l over (C d)_l > 0."""
    _, A, valid, _ = _bound_maps(contacts, kappa)
    rank_ok = jnp.any(valid) if math.isinf(kappa) else jnp.all(valid)
    C, _ = _cone_rows(contacts, "pyramid", facets, normal_rows)
    c = _row_offsets(A, valid, C, W, include_unloaded)
    Cd = C @ d
    scale = jnp.abs(c) + jnp.linalg.norm(C, axis=-1) * jnp.linalg.norm(d)
    pos = Cd > 1e-12 * scale
    bad = (~pos) & (c > 1e-12 * scale)
    lam = jnp.max(jnp.where(pos, c / jnp.where(pos, Cd, 1.0), -jnp.inf))
    lam = jnp.maximum(lam, 0.0)
    feasible = rank_ok & ~jnp.any(bad)
    status = jnp.where(
        ~rank_ok, PreloadStatus.RANK_DEFICIENT,
        jnp.where(feasible, PreloadStatus.OPTIMAL, PreloadStatus.INFEASIBLE),
    ).astype(jnp.int32)
    return PreloadResult(
        forces=jnp.where(feasible, lam * d, jnp.nan),
        value=jnp.where(feasible, lam, jnp.inf),
        feasible=feasible,
        status=status,
        violation=jnp.where(feasible, 0.0, jnp.inf),
    )


def _tangent_rows(contacts, dirs):
    """Rows d . f^t - mu f^n (the cut d . f^t <= mu f^n written as row f >= ...): (k, P, D)."""
    D = contacts.n_coords
    ti, ni = contacts.tangent_index, contacts.normal_index
    k, P = dirs.shape[:2]
    R = jnp.zeros((k, P, D), dirs.dtype)
    for i in range(k):
        R = R.at[i, :, ti[i, 0]].set(-dirs[i, :, 0])
        R = R.at[i, :, ti[i, 1]].set(-dirs[i, :, 1])
        R = R.at[i, :, ni[i]].set(contacts.mu[i])
    return R  # rows: mu f^n - d . f^t >= c


def _cuts_initial(contacts, A, valid, W, include_unloaded):
    dirs = jnp.asarray([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], A.dtype)
    dirs = jnp.broadcast_to(dirs, (contacts.k, 4, 2))
    R = _tangent_rows(contacts, dirs).reshape(-1, contacts.n_coords)
    return R, _row_offsets(A, valid, R, W, include_unloaded)


def _worst_points(contacts, A, valid, W, include_unloaded, f):
    """Per contact, the bound force f + b maximising ||f^t|| - mu f^n (polytope W)."""
    V = W.require_vertices()
    pts = f[None, :] + jnp.einsum("ndr,jr->jnd", A, V).reshape(-1, contacts.n_coords)  # (mN, D)
    vmask = jnp.tile(valid, V.shape[0])
    if include_unloaded:
        pts = jnp.concatenate([pts, f[None]])
        vmask = jnp.concatenate([vmask, jnp.ones(1, bool)])
    ti, ni = contacts.tangent_index, contacts.normal_index
    ft = pts[:, ti]  # (P, k, 2)
    g = jnp.linalg.norm(ft, axis=-1) - contacts.mu[None, :] * pts[:, ni]  # (P, k)
    g = jnp.where(vmask[:, None], g, -jnp.inf)
    return ft, g


def _cuts_at(contacts, A, valid, W, include_unloaded, f):
    ft, g = _worst_points(contacts, A, valid, W, include_unloaded, f)
    worst = jnp.argmax(g, axis=0)  # (k,)
    t = ft[worst, jnp.arange(contacts.k)]  # (k, 2)
    n = jnp.linalg.norm(t, axis=-1, keepdims=True)
    d = jnp.where(n > 0, t / jnp.where(n > 0, n, 1.0), jnp.array([1.0, 0.0], t.dtype))
    d = jax.lax.stop_gradient(d)  # a cut direction is a choice, not a function of geometry
    R = _tangent_rows(contacts, d[:, None, :]).reshape(-1, contacts.n_coords)
    return R, _row_offsets(A, valid, R, W, include_unloaded)


def _exact_violation(contacts, A, valid, W, include_unloaded, f, C, c, spatial_exact):
    """Worst relative violation of the exact cones by f + b (<= 0: robust)."""
    scale = jnp.max(jnp.abs(f[contacts.normal_index])) + jnp.finfo(f.dtype).tiny
    lin = jnp.max(c - C @ f) / scale
    if not spatial_exact:
        return lin
    _, g = _worst_points(contacts, A, valid, W, include_unloaded, f)
    return jnp.maximum(lin, jnp.max(g) / scale)


# ----------------------------------------------------------------------------- margins
def _slacks(contacts, preload, W, stiffness_ratio, include_unloaded, cone, facets):
    """All cone slacks of f0 + b (flat array) and the preload scale max_i f0_i^n."""
    _check_wrenches(contacts, W)
    f0 = jnp.asarray(preload, contacts.points.dtype)
    if f0.shape != (contacts.n_coords,):
        raise ValueError(f"preload: expected shape ({contacts.n_coords},), got {f0.shape}")
    _, A, valid, _ = _bound_maps(contacts, stiffness_ratio)
    scale = jnp.max(jnp.abs(f0[contacts.normal_index])) + jnp.finfo(f0.dtype).tiny
    exact_soc = contacts.dim == 3 and cone == "exact" and contacts.model != "frictionless"
    if not exact_soc or not W.is_polytope:
        # exact cones with an ellipsoid W: the inscribed 64-facet pyramid (conservative)
        C, _ = _cone_rows(contacts, "pyramid", 64 if exact_soc else facets, True)
        c = _row_offsets(A, valid, C, W, include_unloaded)
        return C @ f0 - c, scale
    V = W.vertices
    pts = f0[None, :] + jnp.einsum("ndr,jr->jnd", A, V).reshape(-1, contacts.n_coords)
    vmask = jnp.tile(valid, V.shape[0])
    if include_unloaded:
        pts = jnp.concatenate([pts, f0[None]])
        vmask = jnp.concatenate([vmask, jnp.ones(1, bool)])
    ti, ni = contacts.tangent_index, contacts.normal_index
    fn = pts[:, ni]
    s = contacts.mu[None, :] * fn - jnp.linalg.norm(pts[:, ti], axis=-1)
    s = jnp.minimum(s, fn)
    if contacts.model == "soft":
        tau = pts[:, contacts.torsion_index[:, 0]]
        s = jnp.minimum(s, contacts.torsion[None, :] * fn - jnp.abs(tau))
    s = jnp.where(vmask[:, None], s, jnp.inf)
    return s.reshape(-1), scale


def robust_margin(
    contacts: Contacts,
    preload,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    include_unloaded=True,
    cone="exact",
    facets=8,
):
    """Worst friction-cone slack over contacts, wrench vertices and supports, divided by the
    preload scale max_i f0_i^n. >= 0 iff f0 is robust for W (Lemma 5.1 with F3).

    Slack of contact i at force f: mu_i f^n - |f^t| (planar; spatial exact: mu f^n - ||f^t||, also
    gamma f^n - |tau| for soft fingers; pyramid: the facet rows), and f^n itself. For an ellipsoid
    W with exact spatial cones, a 64-facet inscribed pyramid is used (conservative).
    """
    _check_wrenches(contacts, wrenches)
    try:
        kappa = float(stiffness_ratio)
    except (TypeError, jax.errors.ConcretizationTypeError) as e:
        raise ValueError("stiffness_ratio: must be a concrete Python number (static)") from e
    # one compiled function (an eager call would otherwise compile ~60 small ops, ~3 s cold)
    return _margin_jit(contacts, preload, wrenches, kappa, bool(include_unloaded), cone,
                       int(facets))


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _margin_jit(contacts, preload, wrenches, kappa, include_unloaded, cone, facets):
    s, scale = _slacks(contacts, preload, wrenches, kappa, include_unloaded, cone, facets)
    return jnp.min(s) / scale


def smooth_robust_margin(
    contacts: Contacts,
    preload,
    wrenches: WrenchSet,
    temperature=0.01,
    stiffness_ratio=math.inf,
    include_unloaded=True,
    cone="exact",
    facets=8,
):
    """A smooth lower bound of :func:`robust_margin`: -T log sum exp(-slack / (T scale)) * T.

    Always <= the exact margin (a soft minimum), and within T log(#slacks) of it; for gradients.
    """
    s, scale = _slacks(contacts, preload, wrenches, stiffness_ratio, include_unloaded, cone, facets)
    z = s / scale
    fin = jnp.isfinite(z)
    z = jnp.where(fin, z, 0.0)
    T = temperature
    return -T * jax.scipy.special.logsumexp(-z / T, b=fin.astype(z.dtype))


def is_robust(contacts, preload, wrenches, stiffness_ratio=math.inf, tol=None, **kw):
    """robust_margin >= -tol (tol defaults to 1e-9 in float64, 1e-4 in float32)."""
    m = robust_margin(contacts, preload, wrenches, stiffness_ratio, **kw)
    if tol is None:
        tol = 1e-9 if m.dtype == jnp.float64 else 1e-4
    return m >= -tol
