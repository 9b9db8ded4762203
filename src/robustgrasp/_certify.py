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
from ._numerics import singular_tol
from ._wrenches import WrenchSet

__all__ = ["Certificate", "certify", "numpy_bound_maps", "numpy_grasp_matrix"]

_TOL = 1e-9  # relative slack tolerance of a float64 certificate (of the preload scale)
_EQ_TOL = 1e-4  # relative equilibrium residual accepted from a float32 preload (then projected)


@dataclasses.dataclass
class Certificate:
    """A float64 verdict on a preload (plain numpy, not a pytree).

    Attributes:
        robust: f0 + P_w stays in every friction cone for every w in W (Lemma 5.1, F3).
        margin: worst cone slack / max_i f0_i^n (>= -tol iff robust).
        tol: relative slack tolerance used (1e-9).
        worst_contact, worst_vertex, worst_support: where the worst slack is: contact index, index
            of the wrench vertex (-1 for the unloaded preload w = 0, -2 for an ellipsoid's boundary
            point), and the support S (kappa = inf, a tuple of coordinates) or the stiffness corner
            (kappa < inf, a 0/1 tuple: 1 = sigma_max).
        witness_w, witness_sigma: when not robust, a wrench in W and stiffnesses (D,) whose
            stiffness solution f0 + Delta f_sigma(w) leaves the cone of ``worst_contact``;
            ``witness_force`` is that force and ``witness_slack`` its slack (< 0).
        dropped_supports: supports with Hadamard ratio <= ``singular_tol`` treated as singular.
        conditional: True when supports were dropped (kappa = inf): the verdict then assumes they
            are exactly singular (DESIGN.md F6); a finite stiffness_ratio removes the condition.
        equilibrium_residual: ||G f0|| / ||f0|| of the given preload (it is projected onto ker G
            before the check when this is below 1e-4, else the certificate fails).
        message: a readable summary.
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
        return d

    def __str__(self):
        return self.message


def numpy_grasp_matrix(contacts: Contacts) -> np.ndarray:
    """G-bar in float64 from cross products (independent of the Ad^T construction)."""
    p = np.asarray(contacts.points, np.float64)
    n = np.asarray(contacts.normals, np.float64)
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


def numpy_bound_maps(G: np.ndarray, stiffness_ratio=math.inf, tol=None):
    """(A (N, D, r), keys (list of supports / corners), dropped (list)) in float64 numpy."""
    r, D = G.shape
    tol = singular_tol(np.float64) if tol is None else tol
    maps, keys, dropped = [], [], []
    if math.isinf(stiffness_ratio):
        for S in itertools.combinations(range(D), r):
            M = G[:, S]
            had = abs(np.linalg.det(M)) / max(np.prod(np.linalg.norm(M, axis=0)), 1e-300)
            if had <= tol:
                dropped.append(S)
                continue
            A = np.zeros((D, r))
            A[list(S)] = -np.linalg.inv(M)
            maps.append(A)
            keys.append(S)
    else:
        for bits in itertools.product((0, 1), repeat=D):
            if all(bits):
                continue
            sigma = np.where(np.array(bits, bool), stiffness_ratio, 1.0)
            SGt = sigma[:, None] * G.T
            maps.append(-SGt @ np.linalg.inv(G @ SGt))
            keys.append(tuple(bits))
    A = np.array(maps) if maps else np.zeros((0, D, r))
    return A, keys, dropped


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
    SGt = sigma[:, None] * G.T
    return -SGt @ np.linalg.solve(G @ SGt, w)


def certify(
    contacts: Contacts,
    preload,
    wrenches: WrenchSet,
    stiffness_ratio=math.inf,
    include_unloaded: bool = True,
) -> Certificate:
    """Re-check in float64 that the preload resists every wrench of W (Lemma 5.1 exactly, F3).

    Args:
        contacts: one grasp.
        preload: (D,) the preload f0 [N] (an equilibrium, G-bar f0 = 0).
        wrenches: W. A polytope is checked at its vertices (exact). For an ellipsoid, planar cones
            are checked exactly through the support function; spatial Coulomb cones through the
            inscribed 64-facet pyramid (conservative).
        stiffness_ratio: kappa (math.inf: the paper's arbitrary stiffnesses).
        include_unloaded: also check the preload alone (w = 0).

    Returns:
        A :class:`Certificate`.
    """
    kappa = float(stiffness_ratio)
    G = numpy_grasp_matrix(contacts)
    r, D = G.shape
    f0 = np.asarray(preload, np.float64).reshape(-1)
    if f0.shape != (D,):
        raise ValueError(f"preload: expected shape ({D},), got {f0.shape}")
    if not np.all(np.isfinite(f0)):
        raise ValueError("preload: contains NaN or inf (an infeasible preload cannot be certified)")
    if not isinstance(wrenches, WrenchSet) or wrenches.dim != r:
        raise ValueError(f"wrenches: expected a WrenchSet of dimension {r}")
    eq = float(np.linalg.norm(G @ f0) / max(np.linalg.norm(f0), 1e-300))
    f0 = f0 - G.T @ np.linalg.solve(G @ G.T, G @ f0)  # project onto ker G (float32 round-off)
    A, keys, dropped = numpy_bound_maps(G, kappa)
    stol = singular_tol(np.float64)
    ni = contacts.normal_index
    scale = max(float(np.max(np.abs(f0[ni]))), 1e-300)

    # candidate points: (vertex index, map index) -> Delta f
    cand_w, cand_idx, cand_f = [], [], []
    if wrenches.is_polytope:
        V = np.asarray(wrenches.vertices, np.float64)
        P = np.einsum("ndr,jr->jnd", A, V)  # (m, N, D)
        for j in range(V.shape[0]):
            for n_ in range(A.shape[0]):
                cand_w.append(V[j])
                cand_idx.append((j, n_))
                cand_f.append(P[j, n_])
    else:
        c = np.asarray(wrenches.center, np.float64)
        L = np.asarray(wrenches.shape, np.float64)
        for row, owner in _linear_rows(contacts):
            for n_ in range(A.shape[0]):
                ell = -A[n_].T @ row  # maximise -row . (A w) over the ellipsoid
                u = L.T @ ell
                nu = np.linalg.norm(u)
                w = c + (L @ (u / nu) if nu > 0 else 0.0)
                cand_w.append(w)
                cand_idx.append((-2, n_))
                cand_f.append(A[n_] @ w)
    if include_unloaded:
        cand_w.append(np.zeros(r))
        cand_idx.append((-1, -1))
        cand_f.append(np.zeros(D))
    F = f0 + np.array(cand_f)  # (P, D)
    if wrenches.is_polytope or contacts.dim == 2 or contacts.model == "frictionless":
        S = _slack(contacts, F)
    else:
        S = _pyramid_slack(contacts, F, 64)
    flat = int(np.argmin(S))
    pi, ci = divmod(flat, S.shape[1])
    margin = float(S[pi, ci] / scale)
    robust = bool(margin >= -_TOL) and eq <= _EQ_TOL
    j, n_ = cand_idx[pi]
    key = tuple(keys[n_]) if n_ >= 0 else ()
    w_star = cand_w[pi]

    witness_w = witness_sigma = witness_force = witness_slack = None
    if not robust and eq <= _EQ_TOL:
        witness_w = np.asarray(w_star, np.float64)
        if n_ < 0:  # the preload alone is outside a cone: any stiffness is a witness
            witness_sigma = np.ones(D)
        elif math.isinf(kappa):
            for eps in (1e-3, 1e-5, 1e-7, 1e-9, 1e-11):
                sig = np.full(D, eps)
                sig[list(key)] = 1.0
                ff = f0 + _stiffness_solution(G, witness_w, sig)
                if _slack(contacts, ff)[ci] < 0:
                    witness_sigma = sig
                    break
        else:
            witness_sigma = np.where(np.array(key, bool), kappa, 1.0)
        if witness_sigma is not None:
            witness_force = f0 + _stiffness_solution(G, witness_w, witness_sigma)
            witness_slack = float(_slack(contacts, witness_force)[ci])

    conditional = bool(dropped) and math.isinf(kappa)
    if eq > _EQ_TOL:
        msg = f"NOT robust: the preload is not an equilibrium (||G f0||/||f0|| = {eq:.2e})"
    elif robust:
        msg = (
            f"robust: margin {margin:.4g} (worst: contact {ci}, wrench vertex {j}, "
            f"support {key}); float64, tol {_TOL:g}"
        )
    else:
        msg = (
            f"NOT robust: margin {margin:.4g} at contact {ci}, wrench vertex {j}, support {key}; "
            + (
                f"witness w = {np.round(witness_w, 6).tolist()} with stiffnesses "
                f"{np.round(witness_sigma, 12).tolist()} leaves the cone "
                f"(slack {witness_slack:.3g})"
                if witness_sigma is not None
                else "no finite-stiffness witness found"
            )
        )
    if conditional:
        msg += (
            f"; conditional: {len(dropped)} support(s) with Hadamard ratio <= {stol:.1e} treated "
            "as exactly singular (use a finite stiffness_ratio to remove this condition)"
        )
    return Certificate(
        robust=robust,
        margin=margin,
        tol=_TOL,
        worst_contact=int(ci),
        worst_vertex=int(j),
        worst_support=key,
        witness_w=witness_w,
        witness_sigma=witness_sigma,
        witness_force=witness_force,
        witness_slack=witness_slack,
        dropped_supports=[tuple(s) for s in dropped],
        conditional=conditional,
        singular_tol=stol,
        stiffness_ratio=kappa,
        equilibrium_residual=eq,
        message=msg,
    )


def _linear_rows(contacts: Contacts, facets: int = 64):
    """Rows (D,) of the planar cones / inscribed spatial pyramid, with their contact index."""
    D = contacts.n_coords
    ni, ti, si = contacts.normal_index, contacts.tangent_index, contacts.torsion_index
    mu = np.asarray(contacts.mu, np.float64)
    out = []
    for i in range(contacts.k):
        def row(entries, i=i):
            v = np.zeros(D)
            for idx, val in entries:
                v[idx] = val
            out.append((v, i))

        row([(ni[i], 1.0)])
        if ti.shape[1] == 1:
            row([(ti[i, 0], -1.0), (ni[i], mu[i])])
            row([(ti[i, 0], 1.0), (ni[i], mu[i])])
        elif ti.shape[1] == 2:
            cf = math.cos(math.pi / facets)
            for ell in range(facets):
                phi = 2 * math.pi * ell / facets
                row([(ti[i, 0], -math.cos(phi)), (ti[i, 1], -math.sin(phi)), (ni[i], mu[i] * cf)])
        if si.shape[1]:
            g = float(np.asarray(contacts.torsion)[i])
            row([(si[i, 0], -1.0), (ni[i], g)])
            row([(si[i, 0], 1.0), (ni[i], g)])
    return out


def _pyramid_slack(contacts, F, facets):
    rows = _linear_rows(contacts, facets)
    S = np.full((F.shape[0], contacts.k), np.inf)
    for v, i in rows:
        S[:, i] = np.minimum(S[:, i], F @ v)
    return S
