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
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._bound import _check_ratio, _ratio_is_inf
from ._contacts import Contacts
from ._friction import cone_rows
from ._grasp import grasp_matrix
from ._lp import solve_lp
from ._numerics import (
    MU_MAX,
    Tolerances,
    contact_length,
    equilibrium_tol,
    is_traced,
    load_rtol,
    lower_precision,
    nondimensional,
    singular_tol,
    stiffness_data,
    stiffness_value,
    tolerances,
)
from ._problem import (
    _bound_maps,
    _load_scale,
    _needs_normal_rows,
    _row_offsets,
    _unit_rows,
    lp_data,
)
from ._status import PreloadStatus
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


_REASONS = {s: s.message for s in PreloadStatus}  # older name of PreloadStatus.message


@dataclasses.dataclass(frozen=True)
class PreloadResult:
    """Result of :func:`min_preload` for one grasp (leading axes under vmap).

    Attributes:
        forces: (D,) the preload f0 in contact coordinates [N] (NaN when not ``feasible``).
        value: () the objective at f0: sum or max of normal preloads [N], or the scale along
            ``direction``; +inf when not ``feasible``.
        feasible: () bool.
        status: () int, a :class:`PreloadStatus`.
        violation: () the worst cone violation of ``forces`` + a bound point, against the exact
            cone: the Euclidean distance outside it, (||f^t|| - mu f^n) / sqrt(1 + mu^2) [N]
            (<= ``tol_newton`` when feasible; for the cutting-plane SOCP, what is left).
        tol_newton: () the force tolerance used [N]: ``lp_rtol`` (1e-9 float64, 1e-4 float32)
            times the load scale max |Delta f| over the bound points of W. It does not grow
            with the preload; :func:`robustgrasp.certify` accepts 10x this.
        safety_factor: () the factor s that makes ``s * forces`` pass the float64 certificate:
            1 in float64 (``forces`` certify as they are); in float32 the raw ``forces`` do NOT
            certify in float64 in general (they lie on the robust set's boundary in float32
            arithmetic) and s = 1 + rho is a round-off estimate, up to ~1e-3 for well-conditioned
            grasps (see :func:`min_preload`). An estimate, not a proof:
            ``certify(...).safety_factor`` is the exact float64 factor.
        tolerances: the :class:`robustgrasp.Tolerances` record the solve used (static pytree
            metadata; None only for results assembled by code that does not set it).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> r = rg.min_preload(c, W, objective="sum")
        >>> round(float(r.value), 2), bool(r.feasible), r.forces.shape
        (8.85, True, (6,))
        >>> r.tolerances.lp  # the LP's force tolerance, a fraction of the load scale
        1e-09
    """

    forces: jax.Array
    value: jax.Array
    feasible: jax.Array
    status: jax.Array
    violation: jax.Array
    tol_newton: jax.Array
    safety_factor: jax.Array
    tolerances: Tolerances | None = None

    @property
    def reason(self):
        """A readable message for the status: a str for one grasp, an array of str of the
        batch's shape for a batch (:meth:`PreloadStatus.messages`)."""
        return PreloadStatus.messages(self.status)


jax.tree_util.register_dataclass(
    PreloadResult,
    data_fields=["forces", "value", "feasible", "status", "violation", "tol_newton",
                 "safety_factor"],
    meta_fields=["tolerances"],
)


# ----------------------------------------------------------------------------- cone rows
# the library's one cone-row builder (rows C_l with C_l f >= 0; contact-major, normal row last)
_cone_rows = cone_rows


def robust_constraints(
    contacts: Contacts,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    include_unloaded=True,
    cone="exact",
    facets=8,
):
    """The linear robust constraints C f0 >= c: f0 is robust for W iff G-bar f0 = 0 and these hold.

    Each cone row C_l (:mod:`robustgrasp._friction`) becomes C_l f0 >= c_l with
    c_l = max_n h_W(-A_n^T C_l), A_n the bound maps (exact for planar cones and pyramids).

    Args:
        cone: ``"exact"`` (the default; planar cones are exact, and for spatial frictional
            contacts the Coulomb cone is not linear, so this raises ValueError: pass
            ``"pyramid"``) or ``"pyramid"`` (spatial cones as the inscribed ``facets``-pyramid,
            conservative).

    Returns:
        ``(C (L, D), c (L,), row_contact (L,))`` [C unitless, c in N].

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> C, b, owner = rg.robust_constraints(c, W)
        >>> C.shape, owner.tolist()
        ((6, 6), [0, 0, 1, 1, 2, 2])
        >>> f0 = rg.min_preload(c, W, objective="sum").forces
        >>> bool(np.all(C @ f0 - b >= -1e-9))
        True
    """
    _check_contacts(contacts)
    _check_wrenches(contacts, wrenches)
    facets = _check_facets(facets)
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'exact' or 'pyramid', got {cone!r}")
    if cone == "exact" and contacts.dim == 3 and contacts.model != "frictionless":
        raise ValueError("cone: the exact spatial Coulomb cone is not linear; robust_constraints "
                         "needs cone='pyramid' (the inscribed facets-pyramid) for spatial contacts")
    _, A, valid, _, _ = _bound_maps(contacts, _check_ratio(stiffness_ratio))
    C, owner = _cone_rows(contacts, "pyramid", facets, _needs_normal_rows(contacts))
    return C, _row_offsets(A, valid, C, wrenches, _check_bool(include_unloaded,
                                                              "include_unloaded")), owner


def _check_contacts(contacts, batched=False):
    if not isinstance(contacts, Contacts):
        raise ValueError(
            f"contacts: expected a robustgrasp.Contacts, got {type(contacts).__name__}")
    if not batched and contacts.points.ndim != 2:
        raise ValueError(
            f"contacts: one grasp expected (points (k, d)), got points {contacts.points.shape}; "
            "batch with jax.vmap or use min_preload_batch")
    return contacts


def _check_bool(x, name):
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    raise ValueError(f"{name}: expected True or False, got {x!r}")


def _check_facets(facets, name="facets"):
    if isinstance(facets, (bool, np.bool_)) or not isinstance(facets, (int, np.integer)) \
            or facets < 3:
        raise ValueError(f"{name}: expected an int >= 3, got {facets!r}")
    return int(facets)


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

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> m, M = rg.force_bounds(c, W)
        >>> np.round(np.asarray(m), 3).tolist(), np.round(np.asarray(M), 3).tolist()
        ([-1.808, -1.808, -1.808], [1.044, 1.044, 1.044])
    """
    _check_contacts(contacts)
    _check_wrenches(contacts, wrenches)
    _, A, valid, _, _ = _bound_maps(contacts, _check_ratio(stiffness_ratio))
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

    Corrected (docs: errata): f_i^n > 2 / ((1 - s_i) mu_i) * max(-mu_i m_i, M_i), with
    s_i = |f_i^t| / (mu_i f_i^n) of the direction. ``printed=True`` uses the paper's printed
    max(-m_i, M_i), which is *not* sufficient when mu > 1 (kept to show it failing). The bound is
    an infimum (the inequality is strict); any larger scale works.

    Args:
        direction: (D,) an equilibrium preload direction (G-bar d = 0) strictly inside every
            friction cone (s_i < 1, d_i^n > 0).

    Returns:
        () the scale lambda [dimensionless; lambda * direction is in N].

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> r = rg.min_preload(c, W, objective="sum")
        >>> d = np.asarray(r.forces) / float(r.value)   # an equilibrium direction
        >>> lam = float(rg.lemma51_preload(c, W, d))     # formula (18): sufficient, not minimal
        >>> lam > 1.0
        True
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
    try:
        d = jnp.asarray(direction, contacts.points.dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"direction: expected {contacts.n_coords} numbers ({e})") from None
    if d.shape != (contacts.n_coords,):
        raise ValueError(f"direction: expected shape ({contacts.n_coords},), got {d.shape}")
    if not is_traced(d):
        G = np.asarray(grasp_matrix(contacts), np.float64)
        dd = np.asarray(d, np.float64)
        res = np.linalg.norm(G @ dd) / max(np.linalg.norm(dd), 1e-300)
        if not np.isfinite(res) or res > tolerances(np.float64).direction:
            raise ValueError(
                "direction: must be an equilibrium preload (G-bar d = 0); "
                f"||G d|| / ||d|| = {res:.3g}"
            )
        if np.any(dd[contacts.normal_index] <= 0):
            raise ValueError("direction: every normal component must be > 0")
    return d


# ----------------------------------------------------------------------------- min preload
def min_preload(
    contacts: Contacts,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    objective="max",
    include_unloaded=True,
    cone="exact",
    facets=8,
    direction=None,
    method="auto",
    cut_rounds=40,
) -> PreloadResult:
    """The exact minimal robust preload (F3, F4): min objective(f0) s.t. G-bar f0 = 0 and
    f0 + b in FC for every bound point b at every wrench of W.

    Args:
        contacts: one grasp (vmap for many).
        wrenches: the wrench set W (dimension 3 planar / 6 spatial).
        stiffness_ratio: kappa >= 1 (math.inf: the paper's bound). Finite kappa up to ~1e8 is
            exact (the 2^D - 1 corners) and never needs more preload than kappa = inf.
        objective: ``"sum"`` (sum_i f0_i^n) or ``"max"`` (max_i f0_i^n). Ignored with ``direction``.
        include_unloaded: also require f0 alone (w = 0) in the cones (the safe default).
        cone: spatial only: ``"exact"`` (Coulomb cones, SOCP by cutting planes) or ``"pyramid"``
            (inscribed pyramid with ``facets`` faces: an LP, conservative). The pyramid has its
            outward facet normals at angles 2 pi j / p in the (t1, t2) plane,
            cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi / p) f_n, and its edges at
            2 pi (j + 1/2) / p on the Coulomb cone (the one convention of the library).
        direction: optional (D,) equilibrium direction: minimal scale lambda of lambda * d.
        method: LP method, see :func:`robustgrasp._lp.solve_lp`.
        cut_rounds: the most cutting-plane rounds for the exact spatial cone (each adds one
            supporting plane per contact at its worst bound force). The loop stops as soon as
            the worst cone violation is below ``tol_newton``; NOT_CONVERGED if it never is.

    Returns:
        :class:`PreloadResult`. Infeasible instances have ``feasible=False``, ``value=inf``,
        NaN ``forces`` and a status saying why, never a number: INFEASIBLE, RANK_DEFICIENT
        (decided on the nondimensional G-bar, so independent of the length unit), TOO_LARGE
        (robust preloads, if any, are astronomically large against the load: no preload meets
        the cones to ``tol_newton``), NOT_CONVERGED, or UNRESOLVED (float32 only: a support is
        near-singular beyond float32's resolution, see :class:`PreloadStatus`).

    Tolerances: every residual is checked in newtons against ``tol_newton`` = ``lp_rtol`` times
    the load scale (the largest bound force change over W), never relative to the preload
    itself; the returned forces pass :func:`robustgrasp.certify` at its default tolerance.
    float32: the raw forces are a float32 optimum and in general fail the float64 certificate by
    round-off; ``safety_factor * forces`` certifies (``safety_factor`` = 1 + rho, rho a float32
    round-off estimate, typically 1e-5-1e-3; an estimate, not a proof: ``certify`` reports the
    exact factor). float64 forces certify as they are (``safety_factor`` = 1).

    Gradients (through the optimal basis) are exact where the value is smooth. At kappa = inf
    the value is *discontinuous* at degenerate geometry (F5: a support that is exactly singular,
    e.g. three concurrent lines of action, gets a huge vertex when perturbed by 1e-9), and a
    gradient there is finite but meaningless; use a finite ``stiffness_ratio`` for a continuous
    objective.

    Many grasps: :func:`robustgrasp.min_preload_batch` solves the same LP for a whole batch with
    the batch axis last (planar k = 3, |W| = 8: 2.4e5 grasps/s, 2.3x ``jax.vmap`` of this
    function; ``benchmarks/README.md``).
    Under ``jax.vmap`` over a batched :class:`Contacts`, mu is traced, so the LP keeps explicit
    f^n >= 0 rows in case some mu is 0: many more bases (planar k = 4, max objective: 8008, the
    interior point instead of vertex enumeration). Build the contacts inside the vmapped
    function with a numeric mu, or use ``min_preload_batch``, which reads mu concretely.
    """
    _check_contacts(contacts)
    _check_wrenches(contacts, wrenches)
    if objective not in ("sum", "max"):
        raise ValueError(f"objective: expected 'sum' or 'max', got {objective!r}")
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'exact' or 'pyramid', got {cone!r}")
    facets = _check_facets(facets)
    include_unloaded = _check_bool(include_unloaded, "include_unloaded")
    if method not in ("auto", "vertex", "ipm"):
        raise ValueError(f"method: expected 'auto', 'vertex' or 'ipm', got {method!r}")
    if isinstance(cut_rounds, (bool, np.bool_)) or not isinstance(cut_rounds, (int, np.integer)) \
            or cut_rounds < 0:
        raise ValueError(f"cut_rounds: expected an int >= 0, got {cut_rounds!r}")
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
    if spatial_exact and not wrenches.is_polytope:
        raise ValueError(
            "wrenches: exact spatial Coulomb cones need a polytope W (cutting planes at its "
            "vertices); use cone='pyramid' for an ellipsoid"
        )
    # decided here, outside the jit boundary, where a mu given as a number is still concrete
    normal_rows = _needs_normal_rows(contacts)
    kappa_data, finite = stiffness_data(kappa, contacts.points.dtype)
    return _min_preload_jit(
        contacts, wrenches, kappa_data, finite, objective, include_unloaded, spatial_exact,
        facets, method, int(cut_rounds), normal_rows,
    )


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6, 7, 8, 9, 10))
def _min_preload_jit(
    contacts, wrenches, kappa_data, finite, objective, include_unloaded, spatial_exact, facets,
    method, cut_rounds, normal_rows,
):
    # a finite kappa is data (one compilation for every finite value), inf is static
    kappa = stiffness_value(kappa_data, finite)
    # the LP data from the one builder (robustgrasp._problem), as every solver of it
    Gbar, A, valid, sup_had, full, C, _, c, E, atol, blind = lp_data(
        contacts, wrenches, kappa, cone="exact" if spatial_exact else "pyramid", facets=facets,
        include_unloaded=include_unloaded, normal_rows=normal_rows)
    dtype = Gbar.dtype
    tols = tolerances(dtype, getattr(contacts, "precision", None))
    ni = contacts.normal_index
    if spatial_exact:
        # Cutting planes, static shapes: start from the circumscribed square |t1|, |t2| <= mu f^n
        # (valid cuts of the Coulomb cone); each round adds, per contact, the supporting plane of
        # the cone at the worst bound force, until the worst violation is below atol (a
        # convergence test: the rounds needed vary from a few to ~30). Empty slots hold the
        # trivial row 0 >= -1.
        C0, c0 = _cuts_initial(contacts, A, valid, wrenches, include_unloaded)
        k, D = contacts.k, contacts.n_coords
        n_base = C.shape[0] + C0.shape[0]
        C = jnp.concatenate([C, C0, jnp.zeros((k * cut_rounds, D), dtype)])
        c = jnp.concatenate([c, c0, -jnp.ones(k * cut_rounds, dtype)])

        def violation(sol, f):
            v = _exact_violation(contacts, A, valid, wrenches, include_unloaded, f)
            return jnp.where(sol.feasible, v, jnp.inf)

        sol, f = _solve_preload_lp(C, c, E, ni, objective, method, dtype, atol)
        state = (0, C, c, sol, f, violation(sol, f))

        def more(st):
            rnd, _, _, sol, _, viol = st
            # stop half a tolerance inside: the returned forces then meet the exact cones to
            # atol even after the round-off of an independent re-check
            return (rnd < cut_rounds) & sol.feasible & (viol > tols.cut_stop * atol)

        def one_round(st):
            rnd, C, c, _, f, _ = st
            Cn, cn = _cuts_at(contacts, A, valid, wrenches, include_unloaded, f)
            start = n_base + rnd * k
            C = jax.lax.dynamic_update_slice(C, Cn, (start, 0))
            c = jax.lax.dynamic_update_slice(c, cn, (start,))
            sol, f = _solve_preload_lp(C, c, E, ni, objective, method, dtype, atol)
            return rnd + 1, C, c, sol, f, violation(sol, f)

        _, C, c, sol, f, viol = jax.lax.while_loop(more, one_round, state)
        viol = jnp.maximum(viol, jnp.max(c - C @ f))
    else:
        sol, f = _solve_preload_lp(C, c, E, ni, objective, method, dtype, atol)
        viol = jnp.max(c - C @ f)
    # f = E nu re-evaluated against the rows: round-off of the product, hence recheck * atol
    viol_ok = viol <= tols.recheck * atol
    feasible = sol.feasible & full & viol_ok & ~blind
    status = jnp.where(
        ~full,
        PreloadStatus.RANK_DEFICIENT,
        jnp.where(blind, PreloadStatus.UNRESOLVED, jnp.where(
            feasible & sol.optimal,
            PreloadStatus.OPTIMAL,
            jnp.where(
                sol.feasible,
                PreloadStatus.NOT_CONVERGED,
                jnp.where(sol.large, PreloadStatus.TOO_LARGE, PreloadStatus.INFEASIBLE),
            ),
        )),
    ).astype(jnp.int32)
    factor = _float32_safety(contacts, f, viol, _map_error(A, valid, sup_had, kappa, wrenches),
                             dtype)
    value = f[ni].sum() if objective == "sum" else jnp.max(f[ni])
    return PreloadResult(
        forces=jnp.where(feasible, f, jnp.nan),
        value=jnp.where(feasible, value, jnp.inf),
        feasible=feasible,
        status=status,
        violation=viol,
        tol_newton=atol,
        safety_factor=factor,
        tolerances=tols,
    )


def _float32_safety(contacts, f, viol, map_err, dtype):
    """The float32 safety factor s = 1 + rho: s f0 (not f0 itself) certifies in float64.

    Raw float32 minimal preloads sit on the boundary of the robust set *in float32*; re-checked
    in float64 most fail by round-off (1e-8 to 4e-4 of the preload). s f0 is robust whenever f0
    is and f0 alone lies in the cones (convexity: s f0 + b = s (f0 + b / s), a convex
    combination of f0 and f0 + b), and scaling gains (s - 1) delta0 of cone distance at every
    bound force, delta0 the smallest cone distance of f0 alone. rho is a float32 error estimate
    over delta0: the residual the float32 LP left (``viol``, N) plus eps (4 max |f0| +
    ``map_err``) (:func:`_map_error`, the bound maps' conditioning). An estimate, not a proof
    (measured: all of ~150 random planar and spatial float32 preloads, kappa = inf, 10, 1e3,
    certified in float64 once scaled, with rho ~1e-5-1e-3 typically, up to 0.4 for grasps with
    near-singular supports); :func:`robustgrasp.certify` gives the exact factor. float64: 1.
    """
    one = jnp.ones((), dtype)
    if np.dtype(dtype) == np.float64:
        return one
    sg = jax.lax.stop_gradient
    d0 = sg(jnp.min(_cone_distance(contacts, f[None])))
    eps = jnp.finfo(dtype).eps
    err = jnp.maximum(sg(viol), 0.0) + eps * (4.0 * jnp.max(jnp.abs(sg(f))) + map_err)
    rho = jnp.where(d0 > 0, err / jnp.where(d0 > 0, d0, 1.0), jnp.inf)
    return one + jnp.where(jnp.isnan(rho), jnp.inf, rho)


def _map_error(A, valid, sup_had, kappa, W):
    """load / h: the bound maps' float32 error scale [N] for the safety estimate.

    kappa = inf: max over supports in use of (largest bound force of the support) / (its
    Hadamard ratio), the error of an inverse growing like its condition number. Finite kappa:
    load scale * kappa / (best support ratio)^2 (G Sigma G^T has condition ~ kappa cond(G)^2).
    """
    A = jax.lax.stop_gradient(A)
    tiny = jnp.finfo(A.dtype).tiny
    h = jnp.max(W.support(jnp.concatenate([A, -A], axis=1)), axis=1)  # (N,) per map
    if _ratio_is_inf(kappa):
        return jnp.max(jnp.where(valid, h / jnp.maximum(sup_had, tiny), 0.0))
    best = jnp.maximum(jnp.max(sup_had), tiny)
    return jnp.max(jnp.where(valid, h, 0.0)) * kappa / (best * best)


def _cone_distance(contacts, F):
    """(P, k) Euclidean distance of each contact force of F (P, D) inside its exact cone [N]:
    min((mu f^n - ||f^t||) / sqrt(1 + mu^2), f^n) (and the torsion limit); < 0 outside."""
    ni, ti, si = contacts.normal_index, contacts.tangent_index, contacts.torsion_index
    fn = F[:, ni]
    if ti.shape[1] == 0:
        return fn
    mu = jnp.minimum(jnp.asarray(contacts.mu, F.dtype), MU_MAX)
    hyp = jnp.sqrt(1.0 + mu * mu)
    ft = F[:, ti]
    s = (mu[None] * fn - jnp.sqrt(jnp.sum(ft * ft, axis=-1))) / hyp[None]
    s = jnp.minimum(s, fn)
    if si.shape[1]:
        g = jnp.asarray(contacts.torsion, F.dtype)
        s = jnp.minimum(s, (g[None] * fn - jnp.abs(F[:, si[:, 0]])) / jnp.sqrt(1 + g * g)[None])
    return s


def _solve_preload_lp(C, c, E, ni, objective, method, dtype, atol):
    CE = C @ E  # (L, m)
    m = E.shape[1]
    if objective == "sum":
        obj = jnp.sum(E[ni], axis=0)
        sol = solve_lp(obj, CE, c, method=method, atol=atol)
        return sol, E @ sol.x
    # max: variables (nu, t), min t s.t. CE nu >= c, t - f_i^n >= 0
    k = len(ni)
    A1 = jnp.concatenate([CE, jnp.zeros((CE.shape[0], 1), dtype)], axis=1)
    A2 = jnp.concatenate([-E[ni], jnp.ones((k, 1), dtype)], axis=1)
    obj = jnp.zeros(m + 1, dtype).at[m].set(1.0)
    sol = solve_lp(obj, jnp.concatenate([A1, A2]), jnp.concatenate([c, jnp.zeros(k, dtype)]),
                   method=method, atol=atol)
    return sol, E @ sol.x[:m]


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _scale_along_jit(contacts, W, d, kappa, include_unloaded, facets, normal_rows):
    """min lambda s.t. C (lambda d) >= c: lambda = max_l c_l / (C d)_l over (C d)_l > 0."""
    _, A, valid, sup_had, full, C, _, c, _, atol, blind = lp_data(
        contacts, W, kappa, cone="pyramid", facets=facets, include_unloaded=include_unloaded,
        normal_rows=normal_rows)
    Cd = C @ d
    pos = Cd > singular_tol(d.dtype) * jnp.linalg.norm(d)
    bad = (~pos) & (c > atol)
    lam = jnp.max(jnp.where(pos, c / jnp.where(pos, Cd, 1.0), -jnp.inf))
    lam = jnp.maximum(lam, 0.0)
    f = lam * d
    viol = jnp.max(c - C @ f)
    tols = tolerances(d.dtype, getattr(contacts, "precision", None))
    large = full & ~jnp.any(bad) & (viol > tols.recheck * atol)
    feasible = full & ~jnp.any(bad) & ~large & ~blind
    status = jnp.where(
        ~full, PreloadStatus.RANK_DEFICIENT,
        jnp.where(feasible, PreloadStatus.OPTIMAL,
                  jnp.where(blind, PreloadStatus.UNRESOLVED,
                  jnp.where(large, PreloadStatus.TOO_LARGE, PreloadStatus.INFEASIBLE))),
    ).astype(jnp.int32)
    factor = _float32_safety(contacts, f, viol, _map_error(A, valid, sup_had, kappa, W), d.dtype)
    return PreloadResult(
        forces=jnp.where(feasible, f, jnp.nan),
        value=jnp.where(feasible, lam, jnp.inf),
        feasible=feasible,
        status=status,
        violation=jnp.where(feasible, viol, jnp.inf),
        tol_newton=atol,
        safety_factor=factor,
        tolerances=tols,
    )


def _tangent_rows(contacts, dirs):
    """Unit rows of the cuts d . f^t <= mu f^n, i.e. (mu f^n - d . f^t) / |.| >= c: (k, P, D)."""
    D = contacts.n_coords
    ti, ni = contacts.tangent_index, contacts.normal_index
    k, P = dirs.shape[:2]
    R = jnp.zeros((k, P, D), dirs.dtype)
    for i in range(k):
        R = R.at[i, :, ti[i, 0]].set(-dirs[i, :, 0])
        R = R.at[i, :, ti[i, 1]].set(-dirs[i, :, 1])
        R = R.at[i, :, ni[i]].set(contacts.mu[i])
    return _unit_rows(R)


def _cuts_initial(contacts, A, valid, W, include_unloaded):
    dirs = jnp.asarray([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], A.dtype)
    dirs = jnp.broadcast_to(dirs, (contacts.k, 4, 2))
    R = _tangent_rows(contacts, dirs).reshape(-1, contacts.n_coords)
    return R, _row_offsets(A, valid, R, W, include_unloaded)


def _worst_points(contacts, A, valid, W, include_unloaded, f):
    """Per contact, the bound forces f + b and their cone violation (P, k) (polytope W):
    (||f^t|| - mu f^n) / sqrt(1 + mu^2), the distance outside the cone [N] where positive."""
    V = W.require_vertices()
    pts = f[None, :] + jnp.einsum("ndr,jr->jnd", A, V).reshape(-1, contacts.n_coords)  # (mN, D)
    vmask = jnp.tile(valid, V.shape[0])
    if include_unloaded:
        pts = jnp.concatenate([pts, f[None]])
        vmask = jnp.concatenate([vmask, jnp.ones(1, bool)])
    ti, ni = contacts.tangent_index, contacts.normal_index
    ft = pts[:, ti]  # (P, k, 2)
    mu = jnp.minimum(jnp.asarray(contacts.mu, f.dtype), MU_MAX)
    g = (jnp.linalg.norm(ft, axis=-1) - mu[None, :] * pts[:, ni]) / jnp.sqrt(1.0 + mu * mu)[None]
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


def _exact_violation(contacts, A, valid, W, include_unloaded, f):
    """Worst distance [N] outside the exact Coulomb cones of f + b (<= 0: robust)."""
    _, g = _worst_points(contacts, A, valid, W, include_unloaded, f)
    return jnp.max(g)


# ----------------------------------------------------------------------------- margins
def _preload_dtype(preload):
    d = getattr(preload, "dtype", None)
    d = np.asarray(preload).dtype if d is None else np.dtype(d)
    return d if np.issubdtype(d, np.floating) else np.dtype(np.float64)


def _check_preload(contacts, preload):
    try:
        f0 = jnp.asarray(preload, contacts.points.dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"preload: expected an array of {contacts.n_coords} numbers ({e})"
                         ) from None
    if f0.shape != (contacts.n_coords,):
        raise ValueError(f"preload: expected shape ({contacts.n_coords},), got {f0.shape}")
    if not is_traced(f0) and not np.all(np.isfinite(np.asarray(f0))):
        raise ValueError("preload: contains NaN or inf")
    return f0


def _equilibrium_residual(Gbar, f0, length):
    """||G-hat f0|| / ||f0||, G-hat the nondimensional grasp matrix (unit-free)."""
    Ghat, _ = nondimensional(Gbar, length=length)
    nf = jnp.maximum(jnp.linalg.norm(f0), jnp.finfo(f0.dtype).tiny)
    return jnp.linalg.norm(Ghat @ f0) / nf


def _slacks(contacts, f0, W, stiffness_ratio, include_unloaded, cone, facets):
    """(raw slacks (P,), cone distances [N] (P,), preload scale, load scale, eq. residual).

    Raw slack of contact i at force f: mu f^n - |f^t| (planar; spatial exact: mu f^n - ||f^t||,
    also gamma f^n - |tau| for soft fingers; pyramid: the facet rows), and f^n itself. The cone
    distance divides each by the norm of its row (sqrt(1 + mu^2)): newtons outside the cone.
    """
    Gbar, A, valid, _, _ = _bound_maps(contacts, stiffness_ratio)
    scale = jnp.max(jnp.abs(f0[contacts.normal_index])) + jnp.finfo(f0.dtype).tiny
    load = _load_scale(A, valid, W)
    eq = _equilibrium_residual(Gbar, f0, contact_length(contacts.points))
    # no nonsingular support / corner: G-bar is rank deficient and cannot resist wrenches outside
    # its range; such a grasp is never robust (treated like a preload that does not balance)
    eq = jnp.where(jnp.any(valid), eq, jnp.inf)
    exact_soc = contacts.dim == 3 and cone == "exact" and contacts.model != "frictionless"
    if not exact_soc or not W.is_polytope:
        # exact cones with an ellipsoid W: the inscribed 64-facet pyramid (conservative)
        C, _ = _cone_rows(contacts, "pyramid", 64 if exact_soc else facets, True)
        raw = C @ f0 - _row_offsets(A, valid, C, W, include_unloaded)
        Cu = _unit_rows(C)
        dist = Cu @ f0 - _row_offsets(A, valid, Cu, W, include_unloaded)
        return raw, dist, scale, load, eq
    V = W.vertices
    pts = f0[None, :] + jnp.einsum("ndr,jr->jnd", A, V).reshape(-1, contacts.n_coords)
    vmask = jnp.tile(valid, V.shape[0])
    if include_unloaded:
        pts = jnp.concatenate([pts, f0[None]])
        vmask = jnp.concatenate([vmask, jnp.ones(1, bool)])
    ti, ni = contacts.tangent_index, contacts.normal_index
    fn = pts[:, ni]
    raw = contacts.mu[None, :] * fn - jnp.linalg.norm(pts[:, ti], axis=-1)
    raw = jnp.minimum(raw, fn)
    if contacts.model == "soft":
        tau = pts[:, contacts.torsion_index[:, 0]]
        raw = jnp.minimum(raw, contacts.torsion[None, :] * fn - jnp.abs(tau))
    dist = _cone_distance(contacts, pts)
    raw = jnp.where(vmask[:, None], raw, jnp.inf)
    dist = jnp.where(vmask[:, None], dist, jnp.inf)
    return raw.reshape(-1), dist.reshape(-1), scale, load, eq


def _margin_args(contacts, preload, wrenches, stiffness_ratio, include_unloaded, cone, facets):
    _check_contacts(contacts)
    _check_wrenches(contacts, wrenches)
    kappa = _check_ratio(stiffness_ratio)
    if cone not in ("exact", "pyramid"):
        raise ValueError(f"cone: expected 'exact' or 'pyramid', got {cone!r}")
    f0 = _check_preload(contacts, preload)
    eq_tol = equilibrium_tol(lower_precision(_preload_dtype(preload), contacts.precision,
                                             contacts.points.dtype))
    return (contacts, f0, wrenches, kappa, _check_bool(include_unloaded, "include_unloaded"),
            cone, _check_facets(facets), eq_tol)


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

    The preload must be an equilibrium: when ||G-hat f0|| / ||f0|| (G-hat: G-bar with torque rows
    divided by the largest moment arm) exceeds :func:`robustgrasp._numerics.equilibrium_tol` of
    the preload's precision (1.5e-8 float64, 3.5e-4 float32), the margin is -inf. It is -inf
    too when G-bar is rank deficient (no nonsingular support): such a grasp cannot resist the
    wrenches outside the range of G-bar and is never robust (:func:`is_robust` is False).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> f0 = rg.min_preload(c, W, objective="sum").forces
        >>> round(float(rg.robust_margin(c, 2 * f0, W)), 4)   # twice the minimum: robust
        0.2474
        >>> abs(float(rg.robust_margin(c, f0, W))) < 1e-12    # the minimum: on the boundary
        True
    """
    args = _margin_args(contacts, preload, wrenches, stiffness_ratio, include_unloaded, cone,
                        facets)
    # one compiled function (an eager call would otherwise compile ~60 small ops, ~3 s cold)
    return _margin_jit(*_kappa_as_data(args))


def _kappa_as_data(args):
    """(..., kappa, ...) -> (..., kappa_data, finite, ...): a finite kappa traced, inf static."""
    return args[:3] + stiffness_data(args[3], args[1].dtype) + args[4:]


@functools.partial(jax.jit, static_argnums=(4, 5, 6, 7, 8))
def _margin_jit(contacts, preload, wrenches, kappa_data, finite, include_unloaded, cone, facets,
                eq_tol):
    kappa = stiffness_value(kappa_data, finite)
    raw, _, scale, _, eq = _slacks(contacts, preload, wrenches, kappa, include_unloaded, cone,
                                   facets)
    return jnp.where(eq <= eq_tol, jnp.min(raw) / scale, -jnp.inf)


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
    -inf for a preload that is not an equilibrium (as :func:`robust_margin`).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> f0 = 2 * rg.min_preload(c, W, objective="sum").forces
        >>> soft = float(rg.smooth_robust_margin(c, f0, W, temperature=0.01))
        >>> exact = float(rg.robust_margin(c, f0, W))
        >>> round(soft, 4), soft <= exact
        (0.2359, True)
    """
    args = _margin_args(contacts, preload, wrenches, stiffness_ratio, include_unloaded, cone,
                        facets)
    try:
        T = float(temperature)
    except (TypeError, jax.errors.ConcretizationTypeError):
        T = temperature
    else:
        if not (math.isfinite(T) and T > 0):
            raise ValueError(f"temperature: expected a positive finite number, got {temperature}")
    contacts, f0, wrenches, kappa, include_unloaded, cone, facets, eq_tol = args
    raw, _, scale, _, eq = _slacks(contacts, f0, wrenches, kappa, include_unloaded, cone, facets)
    z = raw / scale
    fin = jnp.isfinite(z)
    z = jnp.where(fin, z, 0.0)
    m = -T * jax.scipy.special.logsumexp(-z / T, b=fin.astype(z.dtype))
    return jnp.where(eq <= eq_tol, m, -jnp.inf)


def is_robust(contacts, preload, wrenches, stiffness_ratio=math.inf, tol=None, **kw):
    """Is f0 robust for W (Lemma 5.1 with F3)? A bool array (traceable).

    True iff f0 is an equilibrium (as :func:`robust_margin`) and every force f0 + b, b a bound
    point at a wrench of W, lies within ``tol * load_scale`` newtons of its friction cone
    (Euclidean distance; load_scale = max |Delta f| over the bound points, so the tolerance
    does not grow with the preload). ``tol`` defaults to
    :func:`robustgrasp._numerics.load_rtol` (1e-8 float64, 1e-3 float32), the tolerance of
    :func:`robustgrasp.certify`. Keywords as :func:`robust_margin`.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> f0 = rg.min_preload(c, W, objective="sum").forces
        >>> bool(rg.is_robust(c, f0, W)), bool(rg.is_robust(c, 0.9 * f0, W))
        (True, False)
    """
    unknown = set(kw) - {"include_unloaded", "cone", "facets"}
    if unknown:
        raise ValueError(f"is_robust: unknown keyword(s) {sorted(unknown)}")
    args = _margin_args(contacts, preload, wrenches, stiffness_ratio,
                        kw.get("include_unloaded", True), kw.get("cone", "exact"),
                        kw.get("facets", 8))
    dtype = args[1].dtype
    if tol is None:
        tol = load_rtol(dtype)
    else:
        try:
            tol = float(tol)
        except (TypeError, ValueError) as e:
            raise ValueError(f"tol: expected a number >= 0, got {tol!r}") from e
        if not (tol >= 0 and math.isfinite(tol)):
            raise ValueError(f"tol: expected a finite number >= 0, got {tol!r}")
    return _is_robust_jit(*_kappa_as_data(args), tol)


@functools.partial(jax.jit, static_argnums=(4, 5, 6, 7, 8, 9))
def _is_robust_jit(contacts, preload, wrenches, kappa_data, finite, include_unloaded, cone,
                   facets, eq_tol, tol):
    kappa = stiffness_value(kappa_data, finite)
    _, dist, scale, load, eq = _slacks(contacts, preload, wrenches, kappa, include_unloaded, cone,
                                       facets)
    tol_n = tol * jnp.where(load > 0, load, scale)
    return (eq <= eq_tol) & (jnp.min(dist) >= -tol_n)
