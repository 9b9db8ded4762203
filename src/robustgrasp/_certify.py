"""Certificates: Lemma 5.1 re-checked in float64 numpy, independently of the JAX engine.

:func:`certify` rebuilds G-bar from the contact geometry with plain cross products, enumerates the
bound points with ``numpy.linalg`` (basic solutions over all supports for kappa = inf, corner
stiffness solutions otherwise), and checks every friction cone at every wrench vertex. Whatever
precision the design was computed in, the verdict is float64. When the verdict is "not robust" it
comes with a *witness*: a wrench w in W and stiffnesses sigma whose stiffness solution (F1) leaves
a cone — the physical counterexample that ``robustgrasp.sim`` replays in MuJoCo.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from ._contacts import Contacts
from ._friction import cone_rows
from ._numerics import (
    MU_MAX,
    contact_length,
    equilibrium_tol,
    lower_precision,
    nondimensional,
    raw_rank_ok,
    singular_tol,
    tolerances,
)
from ._wrenches import WrenchSet

__all__ = ["Certificate", "certify", "numpy_bound_maps", "numpy_grasp_matrix"]


@dataclasses.dataclass
class Certificate:
    """A float64 verdict on a preload (plain numpy, not a pytree).

    Attributes:
        robust: f0 + P_w stays in every friction cone for every w in W (Lemma 5.1, F3), to the
            force tolerance ``tol_newton``.
        margin: worst cone slack (mu f^n - ||f^t||, or f^n) / max_i f0_i^n, for information
            (the verdict is on ``slack_newton``).
        slack_newton: the worst Euclidean distance of a force f0 + b inside its cone [N]
            (negative: outside), (mu f^n - ||f^t||) / sqrt(1 + mu^2), or f^n.
        tol: the relative tolerance ``rtol`` (of the load scale; default 1e-8).
        tol_newton: the force tolerance [N]: robust iff slack_newton >= -tol_newton. It is
            ``rtol * load_scale``, so it does not grow with the preload (a tolerance relative to
            the preload certified any preload large enough; with W = {0}, where there is no load
            scale, it is ``rtol`` times the largest normal preload).
        load_scale: max |Delta f| over the bound points of W [N].
        worst_contact, worst_vertex, worst_support: where the worst slack is: contact index, index
            of the wrench vertex (-1 for the unloaded preload w = 0, -2 for an ellipsoid's boundary
            point), and the support S (kappa = inf, a tuple of coordinates) or the stiffness corner
            (kappa < inf, a 0/1 tuple: 1 = sigma_max).
        witness_w, witness_sigma: when not robust, a wrench in W and stiffnesses (D,) whose
            stiffness solution f0 + Delta f_sigma(w) leaves the cone of ``worst_contact``;
            ``witness_force`` is that force and ``witness_slack`` its slack (< 0).
        dropped_supports: supports with Hadamard ratio <= ``singular_tol`` treated as singular.
        conditional: True when supports were dropped (kappa = inf): the verdict then assumes they
            are exactly singular (docs: theory-f6); a finite stiffness_ratio removes the condition.
        singular_tol: the singular-support tolerance (of the contacts' input precision, on the
            nondimensional grasp matrix).
        stiffness_ratio: kappa.
        equilibrium_residual: ||G-hat f0|| / ||f0|| of the given preload (G-hat: torque rows
            divided by the largest moment arm). Up to ``equilibrium_tol`` (sqrt(eps) of the
            preload's precision: 1.5e-8 float64, 3.5e-4 float32) the preload is projected onto
            ker G-bar and the projection is what is certified; beyond it the certificate fails.
        equilibrium_tol: that bound.
        preload: (D,) the preload actually checked (the projection) [N].
        projection: ||preload - given preload|| [N] (0 when nothing was projected).
        too_large: the forces are so large against the load that float64 round-off
            (4 eps max |f|) exceeds ``tol_newton``: nothing can be certified (not robust).
        unresolved: the float64 round-off of the bound points themselves (condition number of
            each support's solve x eps x |A_n| |w|) straddles the tolerance: the grasp is so close
            to a singular configuration that float64 cannot tell robust from not (not robust,
            no witness). A point outside its cone by more than its round-off is a plain
            rejection with a witness instead.
        tolerances: the :class:`robustgrasp.Tolerances` record used (float64; its
            ``certificate`` is ``rtol``, its ``singular`` that of the contacts' precision, its
            ``equilibrium`` the ``equilibrium_tol`` above).
        safety_factor: the smallest s >= 1 of the scaling rule such that s * preload is robust:
            1 when robust; 1 + max violation / (smallest cone distance of the preload alone)
            otherwise (s f0 + b = s (f0 + b / s) and the cone distance is concave and
            homogeneous); inf when the preload alone is not strictly inside every cone or the
            verdict is refused (equilibrium, too large).
        message: a readable summary.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> cert = rg.certify(c, rg.min_preload(c, W, objective="sum").forces, W)
        >>> cert.robust, cert.tol_newton < 1e-7, cert.tolerances.certificate
        (True, True, 1e-08)
    """

    robust: bool
    margin: float
    tol: float
    worst_contact: int
    worst_vertex: int
    worst_support: tuple
    witness_w: np.ndarray | None
    witness_sigma: np.ndarray | None
    witness_force: np.ndarray | None
    witness_slack: float | None
    dropped_supports: list
    conditional: bool
    singular_tol: float
    stiffness_ratio: float
    equilibrium_residual: float
    message: str
    slack_newton: float = 0.0
    tol_newton: float = 0.0
    load_scale: float = 0.0
    equilibrium_tol: float = 0.0
    preload: np.ndarray | None = None
    projection: float = 0.0
    too_large: bool = False
    unresolved: bool = False
    safety_factor: float = 1.0
    tolerances: object = None

    @property
    def certified(self) -> bool:
        """Robust (possibly conditional on exactly singular supports, see ``conditional``)."""
        return self.robust

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for key, v in d.items():
            if isinstance(v, np.ndarray):
                d[key] = v.tolist()
        d["worst_support"] = list(self.worst_support)
        d["dropped_supports"] = [list(s) for s in self.dropped_supports]
        d["stiffness_ratio"] = None if math.isinf(self.stiffness_ratio) else self.stiffness_ratio
        d["safety_factor"] = None if math.isinf(self.safety_factor) else self.safety_factor
        return d

    def __str__(self):
        return self.message


def numpy_grasp_matrix(contacts: Contacts) -> np.ndarray:
    """G-bar in float64 from cross products (independent of the Ad^T construction)."""
    p = np.asarray(contacts.points, np.float64)
    n = np.asarray(contacts.normals, np.float64)
    n = n / np.max(np.abs(n), axis=-1, keepdims=True)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    cols = []
    if contacts.dim == 2:
        for i in range(contacts.k):
            t = np.array([n[i, 1], -n[i, 0]])
            dirs = {"t": t, "n": n[i]}
            for name in contacts.coords:
                d = dirs[name]
                cols.append([d[0], d[1], p[i, 0] * d[1] - p[i, 1] * d[0]])
        return np.array(cols).T
    F = np.asarray(contacts.frames, np.float64)
    for i in range(contacts.k):
        t1 = F[i, :, 0] - (F[i, :, 0] @ n[i]) * n[i]
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n[i], t1)
        dirs = {"t1": t1, "t2": t2, "n": n[i]}
        for name in contacts.coords:
            if name == "tau":
                cols.append(np.concatenate([np.zeros(3), n[i]]))
            else:
                d = dirs[name]
                cols.append(np.concatenate([d, np.cross(p[i], d)]))
    return np.array(cols).T


def numpy_bound_maps(G: np.ndarray, stiffness_ratio=math.inf, tol=None, length_scale=None,
                     with_cond=False):
    """(A (N, D, r), keys (list of supports / corners), dropped (list)) in float64 numpy.

    With ``with_cond=True`` a fourth item, the 2-norm condition number (N,) of the linear solve
    behind each map (of the support matrix G-hat_S at kappa = inf, of Sigma^{1/2} G-hat^T at a
    finite-kappa corner): a map applied to w is accurate to about cond * eps * |A w|.

    Supports are judged singular on the nondimensional G-hat (torque rows divided by
    ``length_scale``; default the largest moment arm, :func:`robustgrasp._numerics.torque_length`;
    :func:`certify` passes the largest contact distance from the origin), as the JAX engine
    does. Finite kappa: every corner when G-bar has full rank (no corner otherwise).
    """
    r, D = G.shape
    tol = singular_tol(np.float64) if tol is None else tol
    Ghat, L = nondimensional(G, np, length_scale)
    nf = 2 if r == 3 else 3
    T = np.r_[np.ones(nf), np.full(r - nf, 1.0 / L)]
    maps, keys, dropped, conds = [], [], [], []
    full = False
    raw_ok = length_scale is not None or bool(raw_rank_ok(G, np))
    for S in itertools.combinations(range(D), r):
        M = Ghat[:, S]
        had = abs(np.linalg.det(M)) / max(np.prod(np.linalg.norm(M, axis=0)), 1e-300)
        if had <= tol or not raw_ok:
            dropped.append(S)
            continue
        full = True
        if not math.isinf(stiffness_ratio):
            break  # a finite ratio needs only one nonsingular support (G-bar has full rank)
        A = np.zeros((D, r))
        A[list(S)] = -np.linalg.inv(M) * T[None, :]  # G_S^-1 = G-hat_S^-1 T
        maps.append(A)
        keys.append(S)
        conds.append(np.linalg.cond(M))
    if not math.isinf(stiffness_ratio):
        dropped = []
        if full:
            # every corner but all-kappa (a scaled copy of all-one), in itertools.product order
            bits = np.array(list(itertools.product((0, 1), repeat=D))[:-1], bool)  # (N, D)
            # Sigma^{1/2} G-hat^T = Q R: A = -Sigma^{1/2} Q R^{-T} T (cond sqrt(kappa), not
            # the kappa of G Sigma G^T; accurate to ~1e-12 at kappa = 1e9); stacked LAPACK calls
            sroot = np.where(bits, math.sqrt(stiffness_ratio), 1.0)[:, :, None]  # (N, D, 1)
            Q, R = np.linalg.qr(sroot * Ghat.T[None])
            RT = np.swapaxes(R, 1, 2)
            maps = -(sroot * Q) @ np.linalg.solve(RT, np.broadcast_to(np.diag(T), RT.shape))
            keys = list(map(tuple, bits.astype(int).tolist()))
            conds = np.linalg.cond(R)
    A = np.asarray(maps, np.float64) if len(maps) else np.zeros((0, D, r))
    if with_cond:
        return A, keys, dropped, np.asarray(conds, np.float64).reshape(-1)
    return A, keys, dropped


def _cone_distance(contacts: Contacts, f: np.ndarray) -> np.ndarray:
    """Distance of each contact force of f (..., D) inside its exact cone [N] (< 0 outside):
    min((mu f^n - ||f^t||) / sqrt(1 + mu^2), f^n) (and (gamma f^n - |tau|) / sqrt(1 + gamma^2))."""
    ni, ti, si = contacts.normal_index, contacts.tangent_index, contacts.torsion_index
    fn = f[..., ni]
    if ti.shape[1] == 0:
        return fn
    mu = np.minimum(np.asarray(contacts.mu, np.float64), MU_MAX)
    s = np.minimum((mu * fn - np.linalg.norm(f[..., ti], axis=-1)) / np.hypot(1.0, mu), fn)
    if si.shape[1]:
        gam = np.asarray(contacts.torsion, np.float64)
        s = np.minimum(s, (gam * fn - np.abs(f[..., si[:, 0]])) / np.hypot(1.0, gam))
    return s


def _slack(contacts: Contacts, f: np.ndarray) -> np.ndarray:
    """Cone slack per contact of forces f (..., D): mu f^n - ||f^t||, min f^n (and torsion)."""
    ni, ti, si = contacts.normal_index, contacts.tangent_index, contacts.torsion_index
    mu = np.asarray(contacts.mu, np.float64)
    fn = f[..., ni]
    if ti.shape[1] == 0:
        return fn
    s = np.minimum(mu * fn - np.linalg.norm(f[..., ti], axis=-1), fn)
    if si.shape[1]:
        gam = np.asarray(contacts.torsion, np.float64)
        s = np.minimum(s, gam * fn - np.abs(f[..., si[:, 0]]))
    return s


def _stiffness_solution(G, w, sigma):
    """-Sigma G^T (G Sigma G^T)^{-1} w as -Sigma^{1/2} pinv(G Sigma^{1/2}) w (an SVD: accurate to
    cond(G Sigma^{1/2}) eps, not its square, for stiffness ratios up to ~1e20)."""
    s = np.sqrt(np.asarray(sigma, np.float64))
    return -s * np.linalg.lstsq(G * s[None, :], w, rcond=None)[0]


def _input_dtype(x):
    d = getattr(x, "dtype", None)
    d = np.asarray(x).dtype if d is None else np.dtype(d)
    return d if np.issubdtype(d, np.floating) else np.dtype(np.float64)


def certify(
    contacts: Contacts,
    preload,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    include_unloaded: bool = True,
    rtol: float | None = None,
) -> Certificate:
    """Re-check in float64 that the preload resists every wrench of W (Lemma 5.1 exactly, F3).

    Args:
        contacts: one grasp.
        preload: (D,) the preload f0 [N] (an equilibrium, G-bar f0 = 0).
        wrenches: W. A polytope is checked at its vertices (exact). For an ellipsoid, planar cones
            are checked exactly through the support function; spatial Coulomb cones through the
            inscribed 64-facet pyramid (conservative).
        stiffness_ratio: kappa >= 1 (math.inf: the paper's arbitrary stiffnesses).
        include_unloaded: also check the preload alone (w = 0).
        rtol: the force tolerance as a fraction of the load scale; default
            :func:`robustgrasp._numerics.load_rtol` (1e-8).

    Returns:
        A :class:`Certificate`. Robust iff the preload balances (equilibrium residual within
        ``equilibrium_tol``), every force f0 + b (b a bound point at a wrench of W) lies within
        ``tol_newton`` = rtol * load_scale newtons of its friction cone, and those forces are not
        so large that float64 cannot resolve that tolerance (``too_large``).

    Raises:
        ValueError: for a wrong type, shape or value of any argument (NaN / inf preload, kappa
            < 1 or NaN, a non-bool ``include_unloaded``).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> f0 = rg.min_preload(c, W, objective="sum").forces
        >>> rg.certify(c, f0, W).robust
        True
        >>> bad = rg.certify(c, 0.9 * f0, W)   # 10 % too little: a witness wrench
        >>> bad.robust, bad.witness_w is not None, round(bad.safety_factor, 3)
        (False, True, 1.114)
    """
    kappa, tols, rtol = _check_options(contacts, stiffness_ratio, include_unloaded, rtol)
    G = numpy_grasp_matrix(contacts)
    f_in = _check_preload(preload, G.shape[1])
    if not isinstance(wrenches, WrenchSet) or wrenches.dim != G.shape[0]:
        raise ValueError(f"wrenches: expected a WrenchSet of dimension {G.shape[0]}")
    eqm = _equilibrium(contacts, G, f_in, preload)
    A, keys, dropped, cond = numpy_bound_maps(G, kappa, tols.singular, eqm.length, with_cond=True)
    pts = _bound_points(contacts, A, wrenches, include_unloaded)
    chk = _check_points(contacts, eqm, A, cond, pts, tols, rtol)
    wit = _witness(contacts, G, eqm.f0, kappa, keys, pts, chk) if chk.needs_witness else _Witness()
    key = tuple(keys[chk.map_index]) if chk.map_index >= 0 else ()
    conditional = bool(dropped) and math.isinf(kappa)
    msg = _message(chk, eqm, wit, keys, cond, key, rtol, pts.load)
    if conditional:
        msg += (
            f"; conditional: {len(dropped)} support(s) with Hadamard ratio <= {tols.singular:.1e} "
            "treated as exactly singular (use a finite stiffness_ratio to remove this condition)"
        )
    return Certificate(
        robust=chk.robust,
        margin=chk.margin,
        tol=float(rtol),
        worst_contact=int(chk.contact),
        worst_vertex=int(chk.vertex),
        worst_support=key,
        witness_w=wit.w,
        witness_sigma=wit.sigma,
        witness_force=wit.force,
        witness_slack=wit.slack,
        dropped_supports=[tuple(s) for s in dropped],
        conditional=conditional,
        singular_tol=tols.singular,
        stiffness_ratio=kappa,
        equilibrium_residual=eqm.residual,
        message=msg,
        slack_newton=chk.slack,
        tol_newton=float(chk.tol_n),
        load_scale=pts.load,
        equilibrium_tol=eqm.tol,
        preload=eqm.f0,
        projection=eqm.projection,
        too_large=chk.too_large,
        unresolved=chk.unresolved,
        safety_factor=float(chk.factor),
        tolerances=dataclasses.replace(tols, certificate=float(rtol), equilibrium=eqm.tol),
    )


def _check_options(contacts, stiffness_ratio, include_unloaded, rtol):
    """(kappa, tolerances record, rtol) after validating certify's options."""
    from ._bound import _check_ratio

    if not isinstance(contacts, Contacts) or contacts.points.ndim != 2:
        raise ValueError(
            "contacts: expected one grasp, a robustgrasp.Contacts with points (k, d); got "
            f"{type(contacts).__name__}"
            + (f" with points {contacts.points.shape}" if isinstance(contacts, Contacts) else ""))
    kappa = _check_ratio(stiffness_ratio)
    if not isinstance(include_unloaded, (bool, np.bool_)):
        raise ValueError(f"include_unloaded: expected True or False, got {include_unloaded!r}")
    tols = tolerances(np.float64, contacts.precision)
    if rtol is None:
        rtol = tols.certificate
    elif not (isinstance(rtol, (int, float, np.floating)) and math.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol: expected a finite number >= 0, got {rtol!r}")
    return kappa, tols, rtol


def _check_preload(preload, D: int) -> np.ndarray:
    """The preload as a finite float64 (D,) array, or a ValueError naming it."""
    try:
        f_in = np.asarray(preload, np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ValueError(f"preload: expected {D} numbers ({e})") from None
    if f_in.shape != (D,):
        raise ValueError(f"preload: expected shape ({D},), got {np.shape(preload)}")
    if not np.all(np.isfinite(f_in)):
        raise ValueError("preload: contains NaN or inf (an infeasible preload cannot be certified)")
    return f_in


@dataclasses.dataclass(frozen=True)
class _Equilibrium:
    """The preload's equilibrium check: f0 its projection onto ker G-bar [N] (what is checked),
    ``residual`` ||G-hat f|| / ||f|| of the input, ``tol`` the accepted residual (of the
    preload's and the geometry's precision), ``projection`` ||f0 - f|| [N], ``length`` the
    characteristic length [m] of the nondimensional G-hat."""

    f0: np.ndarray
    residual: float
    tol: float
    projection: float
    length: float

    @property
    def balanced(self) -> bool:
        return self.residual <= self.tol


def _equilibrium(contacts, G, f_in, preload) -> _Equilibrium:
    Lc = float(contact_length(np.asarray(contacts.points, np.float64), np))
    Ghat, _ = nondimensional(G, np, Lc)
    eq = float(np.linalg.norm(Ghat @ f_in) / max(np.linalg.norm(f_in), 1e-300))
    eq_tol = equilibrium_tol(lower_precision(_input_dtype(preload), contacts.precision))
    # project onto ker G (round-off of the preload's own precision); least squares: a
    # rank-deficient G-bar has no nonsingular support and is refused later
    f0 = f_in - Ghat.T @ np.linalg.lstsq(Ghat @ Ghat.T, Ghat @ f_in, rcond=None)[0]
    return _Equilibrium(f0, eq, eq_tol, float(np.linalg.norm(f0 - f_in)), Lc)


@dataclasses.dataclass(frozen=True)
class _Points:
    """The force changes to check, P of them: ``w`` (P, r) the wrench of each, ``vertex`` (P,)
    its vertex of W (-2: an ellipsoid's maximiser; -1: the unloaded preload), ``map`` (P,) its
    bound map (-1: unloaded), ``df`` (P, D) [N], ``load`` the load scale max |Delta f| over the
    bound points [N], ``polytope`` W's kind."""

    w: np.ndarray
    vertex: np.ndarray
    map: np.ndarray
    df: np.ndarray
    load: float
    polytope: bool


def _bound_points(contacts, A, wrenches: WrenchSet, include_unloaded: bool) -> _Points:
    """Every bound point A_n w at every vertex of a polytope W (vertex-major); for an ellipsoid,
    per 64-facet pyramid row (and normal row) the maximiser of -row . (A_n w) over W."""
    N, D, r = A.shape
    if wrenches.is_polytope:
        V = np.asarray(wrenches.vertices, np.float64)
        P = np.einsum("ndr,jr->jnd", A, V)  # (m, N, D)
        ws = np.repeat(V, N, axis=0)
        vertex = np.repeat(np.arange(V.shape[0]), N)
        df = P.reshape(-1, D)
        load = float(np.max(np.abs(P))) if P.size else 0.0
    else:
        c = np.asarray(wrenches.center, np.float64)
        L = np.asarray(wrenches.shape, np.float64)
        rows = cone_rows(contacts, "pyramid", 64, include_normal=True, xp=np)[0]  # (R, D)
        ell = -np.einsum("ndr,qd->qnr", A, rows)  # maximise -row . (A_n w) over the ellipsoid
        u = ell @ L  # (R, N, r): L^T ell
        nu = np.linalg.norm(u, axis=-1, keepdims=True)
        pos = nu > 0
        ws = (c + np.where(pos, (u / np.where(pos, nu, 1.0)) @ L.T, 0.0)).reshape(-1, r)
        vertex = np.full(ws.shape[0], -2)
        df = np.einsum("ndr,qnr->qnd", A, ws.reshape(rows.shape[0], N, r)).reshape(-1, D)
        # max |A_n w| over the ellipsoid, per coordinate: |A_n[d] c| + ||L^T A_n[d]||
        load = float(np.max(np.abs(A @ c) + np.linalg.norm(A @ L, axis=-1))) if A.size else 0.0
    maps = np.tile(np.arange(N), ws.shape[0] // max(N, 1)) if N else np.zeros(0, int)
    if include_unloaded:
        ws = np.vstack([ws, np.zeros((1, r))])
        vertex, maps = np.r_[vertex, -1], np.r_[maps, -1]
        df = np.vstack([df, np.zeros((1, D))])
    return _Points(ws.reshape(-1, r), vertex.astype(int), maps.astype(int), df.reshape(-1, D),
                   load, bool(wrenches.is_polytope))


@dataclasses.dataclass(frozen=True)
class _Check:
    """The verdict on the points. ``S`` (P, k) cone distances [N] (``err`` (P, 1) their float64
    round-off), ``S0`` (1, k) of f0 alone; ``point`` / ``contact`` the worst (or a surely slipping)
    entry, ``slack`` its distance [N]; ``margin`` the worst raw slack / max f0^n; ``tol_n`` the
    force tolerance [N]; flags; ``factor`` the safety factor (inf: none)."""

    S: np.ndarray
    err: np.ndarray
    amap: np.ndarray
    point: int
    contact: int
    vertex: int
    map_index: int
    w: np.ndarray
    slack: float
    margin: float
    tol_n: float
    max_force: float
    resolution: float
    balanced: bool
    rank_ok: bool
    too_large: bool
    unresolved: bool
    robust: bool
    factor: float

    @property
    def needs_witness(self) -> bool:
        return (not self.robust and self.balanced and not self.too_large and not self.unresolved
                and self.rank_ok)


_ROWS = 16384  # force rows per chunk of the cone slacks (temporaries stay in cache)


def _cone_slacks(contacts, polytope: bool, F, f0):
    """(S, S0, raw): unit-distance cone slacks of F (P, D) and f0, and raw slacks of F (exact
    cones; a spatial ellipsoid W: the inscribed 64-facet pyramid). Row by row, in chunks of
    ``_ROWS`` rows (the same numbers; a finite stiffness ratio has ~2.6e5 rows for k = 4)."""
    if polytope or contacts.dim == 2 or contacts.model == "frictionless":
        if F.shape[0] <= _ROWS:
            return (_cone_distance(contacts, F), _cone_distance(contacts, f0[None]),
                    _slack(contacts, F))
        S = np.empty((F.shape[0], contacts.k))
        raw = np.empty_like(S)
        for a in range(0, F.shape[0], _ROWS):
            S[a:a + _ROWS] = _cone_distance(contacts, F[a:a + _ROWS])
            raw[a:a + _ROWS] = _slack(contacts, F[a:a + _ROWS])
        return S, _cone_distance(contacts, f0[None]), raw
    return (_pyramid_slack(contacts, F, 64), _pyramid_slack(contacts, f0[None], 64),
            _pyramid_slack(contacts, F, 64, unit=False))


def _check_points(contacts, eqm: _Equilibrium, A, cond, pts: _Points, tols, rtol) -> _Check:
    f0, ni = eqm.f0, contacts.normal_index
    scale = max(float(np.max(np.abs(f0[ni]))), 1e-300)
    tol_n = rtol * (pts.load if pts.load > 0 else scale)
    F = f0 + pts.df  # (P, D)
    S, S0, raw = _cone_slacks(contacts, pts.polytope, F, f0)
    ws, vertex, maps = pts.w, pts.vertex, pts.map
    if S.shape[0] == 0:  # nothing to check (no bound point, W = {0} excluded)
        S = S0 = raw = np.zeros((1, contacts.k))
        ws, vertex, maps = np.zeros((1, A.shape[2])), np.array([-1]), np.array([-1])
    eps = np.finfo(np.float64).eps
    resolution = tols.resolution * eps * float(np.max(np.abs(F)))
    balanced = eqm.balanced
    too_large = bool(resolution > tol_n) and balanced
    rank_ok = A.shape[0] > 0
    # float64 forward error of every bound point [N]: a solve with condition number c is
    # accurate to ~c eps |A_n| |w|; near-singular supports (c ~ 1e7-1e12) make it exceed the
    # tolerance, and the verdict is then given only where it survives that error
    amap = (cond * np.linalg.norm(A, ord=2, axis=(1, 2))) if rank_ok else np.zeros(0)
    wn = np.sqrt(np.einsum("pr,pr->p", ws, ws))
    err = np.where(maps >= 0, tols.resolution * eps * amap[np.maximum(maps, 0)] * wn
                   if rank_ok else 0.0, 0.0)[:, None]
    sure_slip = bool(np.min(S + err) < -tol_n)  # outside the cone even after the round-off
    unresolved = (bool(np.min(S - err) < -tol_n) and not sure_slip and balanced
                  and not too_large and rank_ok)
    # report (and witness) a point that is outside for certain, else the worst one
    pi, ci = divmod(int(np.argmin(S + err if sure_slip else S)), S.shape[1])
    slack_n = float(S[pi, ci])
    robust = bool(slack_n >= -tol_n) and balanced and not too_large and not unresolved and rank_ok
    d0 = float(np.min(S0))
    if robust:
        factor = 1.0
    elif not balanced or too_large or unresolved or d0 <= 0 or not rank_ok:
        factor = math.inf
    else:
        factor = 1.0 + max(0.0, -slack_n) / d0 * (1 + 1e-9)
    j, n_ = int(vertex[pi]), int(maps[pi])
    return _Check(S, err, amap, pi, ci, j, n_, np.asarray(ws[pi], np.float64), slack_n,
                  float(np.min(raw) / scale), tol_n, float(np.max(np.abs(F))), resolution,
                  balanced, rank_ok, too_large, unresolved, robust, factor)


@dataclasses.dataclass(frozen=True)
class _Witness:
    """A wrench w (r,) and stiffnesses sigma (D,) whose stiffness solution leaves a cone:
    ``force`` f0 + Delta f [N], ``slack`` its raw cone slack at the violated contact."""

    w: np.ndarray | None = None
    sigma: np.ndarray | None = None
    force: np.ndarray | None = None
    slack: float | None = None


def _witness(contacts, G, f0, kappa, keys, pts: _Points, chk: _Check) -> _Witness:
    """The physical counterexample of a rejected preload (or none found: w only)."""
    D = G.shape[1]
    w, sigma, wc = chk.w, None, chk.contact
    if chk.map_index < 0:  # the preload alone is outside a cone: any stiffness is a witness
        sigma = np.ones(D)
    elif math.isinf(kappa):
        # sigma = 1 on the support, eps elsewhere tends to the basic solution as eps -> 0,
        # slowly when the support is ill-conditioned: try the violating points in order
        S, err, k = chk.S, chk.err, chk.S.shape[1]
        for fl in np.argsort((S + err).ravel(), kind="stable")[:64]:
            p_, c_ = divmod(int(fl), k)
            if S[p_, c_] + err[p_, 0] >= -chk.tol_n or pts.map[p_] < 0:
                break
            wp = np.asarray(pts.w[p_], np.float64)
            for e_ in (1e-3, 1e-5, 1e-7, 1e-9, 1e-11, 1e-14, 1e-17, 1e-20):
                sig = np.full(D, e_)
                sig[list(keys[pts.map[p_]])] = 1.0
                if _cone_distance(contacts, f0 + _stiffness_solution(G, wp, sig))[c_] < 0:
                    w, sigma, wc = wp, sig, c_
                    break
            if sigma is not None:
                break
    else:
        sigma = np.where(np.array(tuple(keys[chk.map_index]), bool), kappa, 1.0)
    if sigma is None:
        return _Witness(w=w)
    force = f0 + _stiffness_solution(G, w, sigma)
    c = wc if math.isinf(kappa) and chk.map_index >= 0 else chk.contact
    return _Witness(w, sigma, force, float(_slack(contacts, force)[c]))


def _message(chk: _Check, eqm: _Equilibrium, wit: _Witness, keys, cond, key, rtol, load) -> str:
    """The certificate's sentence: the verdict, where it is decided, and why."""
    tol_n, slack_n = chk.tol_n, chk.slack
    tol_txt = f"float64, tol {tol_n:.3g} N = {rtol:g} x load scale {load:.3g} N"
    if not chk.balanced:
        msg = (f"NOT robust: the preload is not an equilibrium (||G f0||/||f0|| = "
               f"{eqm.residual:.2e} > {eqm.tol:.1e})")
    elif not chk.rank_ok:
        msg = "NOT robust: G-bar is rank deficient (every support is singular)"
    elif chk.too_large:
        msg = (f"NOT robust: too large to certify: forces up to {chk.max_force:.3g} N against "
               f"a load scale of {load:.3g} N; their float64 round-off ({chk.resolution:.2g} N) "
               f"exceeds the tolerance ({tol_n:.2g} N). A preload astronomically larger than the "
               "load means the grasp is at the edge of force closure")
    elif chk.unresolved:
        nw = int(np.argmax(chk.amap))
        msg = (f"NOT certified: float64 cannot resolve the verdict: the worst cone distance "
               f"{slack_n:.4g} N is within its round-off ({float(np.max(chk.err)):.2g} N) of the "
               f"tolerance ({tol_n:.2g} N); support {tuple(keys[nw])} has condition number "
               f"{cond[nw]:.2g}: the grasp is within ~1/{cond[nw]:.1g} of a singular "
               "configuration (move a contact, or use a finite stiffness_ratio)")
    elif chk.robust:
        msg = (f"robust: worst cone distance {slack_n:.4g} N, margin {chk.margin:.4g} (worst: "
               f"contact {chk.contact}, wrench vertex {chk.vertex}, support {key}); {tol_txt}")
    else:
        msg = (
            f"NOT robust: a force is {-slack_n:.4g} N outside the cone of contact {chk.contact} "
            f"(margin {chk.margin:.4g}) at wrench vertex {chk.vertex}, support {key}; {tol_txt}; "
            + (
                f"witness w = {np.round(wit.w, 6).tolist()} with stiffnesses "
                f"{np.round(wit.sigma, 12).tolist()} leaves the cone "
                f"(slack {wit.slack:.3g})"
                if wit.sigma is not None
                else "no finite-stiffness witness found"
            )
            + ("" if math.isinf(chk.factor) else f"; {chk.factor:.9g} x the preload is robust")
        )
    if eqm.projection > 0 and chk.balanced:
        msg += (f"; the preload was projected onto ker G-bar (residual {eqm.residual:.2e}, moved "
                f"by {eqm.projection:.2e} N) and the projection is what was checked")
    return msg


def _pyramid_slack(contacts, F, facets, unit=True):
    """(P, k) worst row slack per contact; unit rows (a distance in N) unless ``unit=False``."""
    C, owner = cone_rows(contacts, "pyramid", facets, include_normal=True, xp=np)
    S = np.full((F.shape[0], contacts.k), np.inf)
    for v, i in zip(C, owner):
        if unit:
            v = v / np.max(np.abs(v))
            v = v / np.linalg.norm(v)
        S[:, i] = np.minimum(S[:, i], F @ v)
    return S
