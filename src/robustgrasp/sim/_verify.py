"""``verify``: ramp every wrench of W onto the grasp under many stiffnesses and watch it hold.

Each *case* is one stiffness draw sigma (D,) and one wrench w (r,). The draws are random
(log-uniform in the box [s, kappa s]^D) plus the box's **worst corners** (:func:`worst_stiffness`):
the quasi-rigid model's force change is linear-fractional along each sigma_j, so the worst cone
slack over the box is at a corner, and random draws almost never come near one (measured on a
3-D sphere grasp at 0.8x its minimal preload: the model itself predicts every random draw holds,
while its worst corners slip). Without them a check cannot tell a robust preload from one 20 %
too small. The simulation (both backends run the same model, ``robustgrasp.sim._model``):

1. settle ``settle_time`` with no load (the steady state of the preload; forces and poses are
   measured from here, so the residual preload error of the initial placement cancels);
2. ramp the wrench linearly from 0 to w over ``ramp_time`` (quasi-static: much slower than the
   modes of the fingers and object; the slowest grows as sqrt(kappa): ~30 ms at kappa = 10,
   ~90 ms at 100; the defaults were enough up to kappa = 1000 in the tests here);
3. hold it for ``hold_time`` and read the steady state.

Labels: **broke** if some contact's normal spring force fell below ``break_tol`` (1e-3 N) at any
time after settling (a lost contact relaxes its spring to zero, so this also catches
separation); else **slipped** if at some contact the tangential slip of material points (finger
point vs. the object's material point at the contact) exceeds ``slip_tol`` (1e-5 m), or the
spring force that slip released (slip x the contact's stiffest tangential spring) exceeds
``slip_force_rtol`` (1 %) of the largest normal preload -- with stiff springs a real slip is
tiny in metres -- or (soft fingers) its spin released more than ``spin_rtol`` of the torsional
capacity; else **held**. ``predicted_slack`` is the quasi-rigid model's verdict on the same case,
and :meth:`VerifyReport.agreement` counts where physics and model agree.

The force check (Theorem 1): the steady force change Delta f = f(end) - f(settled), in the current
contact frames (rotated with the object), must lie in the library's bound: the convex hull of
``rg.polyhedral_bound(Gbar, w, stiffness_ratio=kappa)`` (the 2^D - 1 corner stiffness solutions
for the draws' ratio kappa, or the C(D, r) basic solutions if D > 12). Membership is an LP (scipy
HiGHS) that returns the infinity-norm distance from Delta f to the hull. Tolerance:
``bound_rtol * max_n ||b_n||_inf + bound_atol`` with defaults 5 % and 1e-4 N. Why: the bound is
*first order*. The real steady state differs from -Sigma G^T (G Sigma G^T)^{-1} w by the
preload's geometric stiffness (relative size f0 / (sigma |p|), reported as
``quasi_rigid_ratio``), by finite rotation (|theta| ~ 1e-3) and by the contact's own compliance
(~1/250 of the springs'); measured: <= 0.3 % of the bound's size at kappa = 10, ~1.5 % at ratio
1000; 5 % leaves room for near-capacity cases, 1e-4 N is ~100x the spring-force resolution.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np

from .._bound import polyhedral_bound
from .._grasp import grasp_matrix
from .._status import SimOutcome
from ._model import Scene, SimSettings, build_model, set_stiffness

__all__ = [
    "VerifyReport",
    "verify",
    "cone_slack",
    "worst_stiffness",
    "sample_stiffness",
    "hull_distance",
    "HELD",
    "SLIPPED",
    "BROKE",
]

#: case outcomes: members of :class:`robustgrasp.SimOutcome` (ints: 0 held, 1 slipped, 2 broke)
HELD, SLIPPED, BROKE = SimOutcome.HELD, SimOutcome.SLIPPED, SimOutcome.BROKE


def sample_stiffness(n, n_coords, stiffness, stiffness_ratio, seed=0) -> np.ndarray:
    """n log-uniform stiffness draws in [s, kappa s]^D, shape (n, D) [N/m].

    sigma_j = s * kappa^u_j, u_j ~ U(0, 1) independent: every ratio sigma_i / sigma_j lies within
    kappa (Corollary 3.2's stiffness box).

    Examples:
        >>> sig = rg.sim.sample_stiffness(100, 6, stiffness=1e5, stiffness_ratio=10.0, seed=0)
        >>> sig.shape, bool(sig.min() >= 1e5 and sig.max() <= 1e6)        # [N/m]
        ((100, 6), True)
    """
    kappa = float(stiffness_ratio)
    if not (kappa >= 1.0) or math.isinf(kappa):
        raise ValueError(
            f"stiffness_ratio: draws need a finite ratio >= 1, got {stiffness_ratio} "
            "(the physics cannot sample arbitrary stiffnesses; pass e.g. 10 or 1000)"
        )
    rng = np.random.default_rng(seed)
    u = rng.uniform(0.0, 1.0, size=(int(n), int(n_coords)))
    return float(stiffness) * kappa**u


def hull_distance(points, x) -> float:
    """min over the convex hull of ``points`` (N, D) of ||y - x||_inf, by an LP (scipy HiGHS).

    Examples:
        >>> square = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
        >>> round(rg.sim.hull_distance(square, np.array([0.5, 0.5])), 12)   # inside
        0.0
        >>> round(rg.sim.hull_distance(square, np.array([2.0, 0.5])), 12)   # 1 to the right
        1.0
    """
    from scipy.optimize import linprog

    P = np.asarray(points, float)
    x = np.asarray(x, float)
    N, D = P.shape
    # variables (lambda (N), t); min t s.t. |P^T lambda - x| <= t, sum lambda = 1, lambda >= 0
    c = np.zeros(N + 1)
    c[-1] = 1.0
    ones = np.ones((D, 1))
    A_ub = np.block([[P.T, -ones], [-P.T, -ones]])
    b_ub = np.concatenate([x, -x])
    A_eq = np.concatenate([np.ones(N), [0.0]])[None, :]
    res = linprog(
        c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=[(0, None)] * (N + 1),
        method="highs",
    )
    if res.status != 0:  # pragma: no cover - the LP is always feasible and bounded
        raise RuntimeError(f"hull_distance: LP failed: {res.message}")
    return float(res.fun)


# ---------------------------------------------------------------------------------- report
@dataclasses.dataclass(frozen=True)
class VerifyReport:
    """The outcome of :func:`verify` over (stiffness draws S, wrenches M).

    Attributes:
        held: (S, M) bool, the case held (no slip, no break).
        status: (S, M) int codes of :class:`robustgrasp.SimOutcome`: 0 held, 1 slipped, 2 broke
            (``SimOutcome.messages(status)`` reads them).
        wrenches: (M, r) the wrenches tried [N, N m about the object origin].
        is_vertex: (M,) True for vertices of W, False for random interior points.
        sigmas: (S, D) the stiffness draws [N/m].
        slip: (S, M, k) tangential slip of material points at each contact [m].
        spin: (S, M, k) spin slip about the normal (soft fingers; else 0) [rad], from the
            poses to first order (its error is ~1e-8 rad here).
        released_force: (S, M, k) the spring force a slip released: slip x the contact's
            stiffest tangential spring, and for soft fingers spin x torsional stiffness / gamma
            (the torque released, as a force) [N].
        min_normal: (S, M, k) smallest normal spring force after settling [N].
        forces: (S, M, D) steady contact forces at the end, current contact frames [N].
        preload_forces: (S, M, D) the settled forces before loading [N] (~ the preload).
        force_change: (S, M, D) forces - preload_forces.
        predicted: (S, M, D) the quasi-rigid model's -Sigma G^T (G Sigma G^T)^{-1} w.
        predicted_slack: (S, M) smallest cone slack of f0 + predicted over the contacts [N]
            (:func:`cone_slack`); < 0: the quasi-rigid model says the case slips or breaks.
        sigma_kind: (S,) "random", "worst" (a worst-case corner) or "given" per draw.
        bound_distance: (S, M) inf-norm distance from force_change to the bound's hull [N].
        bound_tol: (S, M) the tolerance used for in_bound [N].
        in_bound: (S, M) bound_distance <= bound_tol.
        residual_speed: (S, M) max |qvel| at the end (quasi-static check) [m/s, rad/s].
        quasi_rigid_ratio: (S,) max f0 / (min sigma * L), L the object's size: << 1 is the
            paper's regime.
        stiffness_ratio: kappa of the draws; bound_ratio: kappa used for the bound (inf if D > 12).
        backend: "mujoco" or "mjx"; settings: the SimSettings; timings: dict with compile_s,
            run_s, cases_per_s, n_cases.

    Examples:
        >>> from robustgrasp import sim
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> W = rg.WrenchSet.box([-0.5, -0.5, -0.005], [0.5, 0.5, 0.005])
        >>> f0 = np.asarray(rg.min_preload(c, W, stiffness_ratio=10.0).forces)   # kappa = 10
        >>> rep = sim.verify((c, 1.2 * f0, ell), W, n_stiffness=1, n_worst=1, n_interior=0,
        ...                  stiffness_ratio=10.0)
        >>> rep.status.shape, rep.all_held                     # (stiffness draws, wrenches)
        ((2, 8), True)
        >>> sorted(rep.agreement())[:2]
        ['fail/failed', 'fail/held']
    """

    held: np.ndarray
    status: np.ndarray
    wrenches: np.ndarray
    is_vertex: np.ndarray
    sigmas: np.ndarray
    slip: np.ndarray
    spin: np.ndarray
    released_force: np.ndarray
    min_normal: np.ndarray
    forces: np.ndarray
    preload_forces: np.ndarray
    force_change: np.ndarray
    predicted: np.ndarray
    predicted_slack: np.ndarray
    sigma_kind: np.ndarray
    bound_distance: np.ndarray
    bound_tol: np.ndarray
    in_bound: np.ndarray
    residual_speed: np.ndarray
    quasi_rigid_ratio: np.ndarray
    stiffness_ratio: float
    bound_ratio: float
    backend: str
    settings: SimSettings
    timings: dict

    @property
    def slipped(self) -> np.ndarray:
        return self.status == SLIPPED

    @property
    def broke(self) -> np.ndarray:
        return self.status == BROKE

    @property
    def all_held(self) -> bool:
        return bool(np.all(self.held))

    @property
    def predicted_hold(self) -> np.ndarray:
        """(S, M) the quasi-rigid model's verdict: f0 + predicted inside every cone."""
        return self.predicted_slack >= 0

    def agreement(self, margin: float = 0.0) -> dict:
        """Physics vs the quasi-rigid model, case by case: counts of (predicted, simulated)
        pairs ``hold/held``, ``hold/failed``, ``fail/held``, ``fail/failed``.

        Args:
            margin: [N] cases whose predicted slack is within +-margin of the cone are counted
                as ``marginal`` instead: the model is first order (its forces are off by a few
                1e-3 of the bound's size here), so it cannot call them.
        """
        p, h = self.predicted_hold, self.held
        m = np.abs(self.predicted_slack) <= float(margin)
        out = {
            "hold/held": int(np.sum(p & h & ~m)),
            "hold/failed": int(np.sum(p & ~h & ~m)),
            "fail/held": int(np.sum(~p & h & ~m)),
            "fail/failed": int(np.sum(~p & ~h & ~m)),
        }
        if margin > 0:
            out["marginal"] = int(np.sum(m))
        return out

    def labels(self) -> np.ndarray:
        """(S, M) strings "held" / "slipped" / "broke"."""
        return SimOutcome.labels(self.status)

    def summary_rows(self) -> list[dict]:
        """One row per wrench: counts over the draws, max slip, bound agreement."""
        rows = []
        for j in range(self.wrenches.shape[0]):
            st = self.status[:, j]
            held_mask = st == HELD
            rows.append(
                dict(
                    wrench=" ".join(f"{v:+.3g}" for v in self.wrenches[j]),
                    kind="vertex" if self.is_vertex[j] else "interior",
                    held=int(np.sum(st == HELD)),
                    slipped=int(np.sum(st == SLIPPED)),
                    broke=int(np.sum(st == BROKE)),
                    max_slip=float(np.max(self.slip[:, j])),
                    in_bound=f"{int(np.sum(self.in_bound[held_mask, j]))}/{int(held_mask.sum())}",
                    max_bound_dist=float(np.max(self.bound_distance[:, j])),
                )
            )
        return rows

    def summary(self) -> str:
        """A markdown table of :meth:`summary_rows` with a totals line."""
        rows = self.summary_rows()
        head = "| wrench | kind | held | slipped | broke | max slip [m] | in bound | max dist [N] |"
        lines = [head, "|" + "---|" * 8]
        for r in rows:
            lines.append(
                f"| {r['wrench']} | {r['kind']} | {r['held']} | {r['slipped']} | {r['broke']} | "
                f"{r['max_slip']:.2e} | {r['in_bound']} | {r['max_bound_dist']:.2e} |"
            )
        n = self.status.size
        t = self.timings
        lines.append(
            f"\n{int(self.held.sum())}/{n} cases held, {int(self.slipped.sum())} slipped, "
            f"{int(self.broke.sum())} broke; force changes of held cases in the bound: "
            f"{int(self.in_bound[self.held].sum())}/{int(self.held.sum())} "
            f"(kappa = {self.bound_ratio:g}); quasi-rigid model vs physics {self.agreement()}; "
            f"{int(np.sum(self.sigma_kind == 'worst'))} worst-case stiffness corners; "
            f"backend {self.backend}, "
            f"{t.get('cases_per_s', float('nan')):.1f} cases/s"
        )
        return "\n".join(lines)


# ---------------------------------------------------------------------------------- helpers
def _wrench_vertices(W, r) -> np.ndarray:
    if hasattr(W, "vertices") or hasattr(W, "require_vertices"):
        V = W.require_vertices() if hasattr(W, "require_vertices") else W.vertices
    else:
        V = W
    V = np.asarray(V, float)
    if V.ndim == 1:
        V = V[None, :]
    if V.ndim != 2 or V.shape[1] != r:
        raise ValueError(f"wrenches: expected wrench vertices of shape (m, {r}), got {V.shape}")
    return V


def _rotation(q_obj, dim):
    """Object rotation (d, d) from its qpos block."""
    if dim == 2:
        th = q_obj[2]
        c, s = math.cos(th), math.sin(th)
        return np.array([[c, -s], [s, c]])
    w, x, y, z = q_obj[3:7] / np.linalg.norm(q_obj[3:7])
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _torsion_mask(layout) -> np.ndarray:
    """(D,) True for soft-finger torsion coordinates (hinges about n), False for slides."""
    m = np.zeros(layout.D, bool)
    m[np.ravel(layout.torsion_coord)] = True
    return m


def _forces(q, sigma, spring, layout, contacts):
    """Contact forces (D,) from the finger springs, in the object's current contact frames.

    A slide's spring force acts along its (world-fixed) axis; the force vector of each finger is
    projected onto the contact frame rotated with the object. A soft finger's hinge spring is a
    torque about its axis n, projected onto the rotated normal.
    """
    dim = layout.dim
    fq = sigma * (spring - q[layout.finger_qpos])  # spring force (torque) along each joint axis
    R = _rotation(q[: layout.obj_nq], dim)
    tors = _torsion_mask(layout)
    F = np.zeros((layout.k, dim))
    T = np.zeros((layout.k, dim))
    np.add.at(F, layout.coord_contact[~tors], fq[~tors, None] * layout.axes[~tors])
    np.add.at(T, layout.coord_contact[tors], fq[tors, None] * layout.axes[tors])
    axes_now = layout.axes @ R.T  # coordinate directions rotated with the object
    vec = np.where(tors[:, None], T[layout.coord_contact], F[layout.coord_contact])
    return np.sum(axes_now * vec, axis=1)


def _rotvec(R):
    """Rotation vector of a rotation matrix (small angles exact to second order)."""
    if R.shape == (2, 2):
        return np.array([math.atan2(R[1, 0], R[0, 0])])
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.linalg.norm(w)
    c = 0.5 * (np.trace(R) - 1.0)
    return w if s < 1e-12 else w * (math.atan2(s, c) / s)


def _slip(q, q0, layout, points, normals):
    """Slip of each finger relative to the object, from the poses (qpos).

    Returns:
        (k,) tangential slip of the finger's material point relative to the object's [m], and
        (k,) spin slip about the normal [rad] (soft fingers: hinge angle minus the object's
        rotation about n; zeros otherwise).
    """
    dim = layout.dim
    tors = _torsion_mask(layout)
    dq = q[layout.finger_qpos] - q0[layout.finger_qpos]
    dx_f = np.zeros((layout.k, dim))
    np.add.at(dx_f, layout.coord_contact[~tors], dq[~tors, None] * layout.axes[~tors])
    R, R0 = _rotation(q[: layout.obj_nq], dim), _rotation(q0[: layout.obj_nq], dim)
    x, x0 = q[:dim], q0[:dim]
    dx_o = (x + points @ R.T) - (x0 + points @ R0.T)
    rel = dx_f - dx_o
    n_now = normals @ R.T
    rel_t = rel - np.sum(rel * n_now, axis=1, keepdims=True) * n_now
    spin = np.zeros(layout.k)
    if tors.any():
        rot = _rotvec(R @ R0.T)  # the object's rotation since q0 (world frame)
        for j in np.flatnonzero(tors):
            i = layout.coord_contact[j]
            spin[i] = abs(dq[j] - float(rot @ layout.axes[j]))
    return np.linalg.norm(rel_t, axis=1), spin


def cone_slack(contacts, forces) -> np.ndarray:
    """Friction-cone slack (..., k) of contact forces (..., D) [N]: the bound's cone model.

    min(mu f^n - ||f^t||, f^n) per contact (f^n alone if frictionless), and for soft fingers also
    gamma f^n - |tau^n|. Negative: the force is outside the cone (the contact slips or breaks).

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> rg.sim.cone_slack(c, np.array([0.2, 1.0, 0.8, 1.0])).round(12).tolist()
        [0.3, -0.3]
    """
    f = np.asarray(forces, float)
    ni, ti, si = contacts.normal_index, contacts.tangent_index, contacts.torsion_index
    fn = f[..., ni]
    if ti.shape[1] == 0:
        return fn
    mu = np.asarray(contacts.mu, float)
    s = np.minimum(mu * fn - np.linalg.norm(f[..., ti], axis=-1), fn)
    if si.shape[1]:
        s = np.minimum(s, np.asarray(contacts.torsion, float) * fn - np.abs(f[..., si[:, 0]]))
    return s


def _stiffness_maps(G, sig):
    """(n, D, r) maps w -> -Sigma G^T (G Sigma G^T)^{-1} w for stiffness rows sig (n, D): the
    quasi-rigid force change at stiffnesses sigma (the stiffness form of the proof of Lemma 3.3)."""
    SGt = sig[:, :, None] * G.T[None]
    return -np.einsum("ndr,nrq->ndq", SGt, np.linalg.inv(np.einsum("rd,ndq->nrq", G, SGt)))


def worst_stiffness(
    contacts, preload, wrenches, stiffness_ratio, n=4, seed=0, coordinate_scale=None
) -> np.ndarray:
    """Corner stiffnesses sigma in {1, kappa}^D whose stiffness solutions leave the cones most.

    The quasi-rigid force change at a stiffness sigma is Delta f = -Sigma G^T (G Sigma G^T)^{-1} w
    (Theorem 1's stiffness form); along one sigma_j it moves on a segment by a monotone law, so
    the smallest cone slack over the box [1, kappa]^D (a concave function of the force) is
    attained at a corner. These corners are the grasp's worst cases: random draws inside the box
    almost never come near them (in D = 9 dimensions, none of 4 log-uniform draws did), and a
    check without them does not discriminate a robust preload from one 20 % too small.

    Args:
        contacts: the grasp.
        preload: (D,) f0 [N].
        wrenches: (M, r) wrenches tried (the vertices of W suffice: the slack is concave in w).
        stiffness_ratio: kappa (finite).
        n: number of distinct corners returned: first the worst corner of each contact (by
            its smallest slack over the wrenches), then the overall worst ones.
        seed: for D > 16, where the 2^D - 1 corners are not enumerated: the seed of the
            coordinate-descent starts (a local search over corners, not exhaustive).
        coordinate_scale: optional (D,) factor of each coordinate's box, [c_j, kappa c_j]
            (``verify``'s ``torsion_scale``); default ones.

    Returns:
        (n', D) corners (entries c_j and kappa c_j), n' <= n, sorted by their smallest slack.

    Examples:
        >>> from robustgrasp import sim
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> W = rg.WrenchSet.box([-0.5, -0.5, -0.005], [0.5, 0.5, 0.005])
        >>> f0 = np.asarray(rg.min_preload(c, W, stiffness_ratio=10.0).forces)   # kappa = 10
        >>> corners = sim.worst_stiffness(c, f0, np.asarray(W.vertices), 10.0, n=2)
        >>> corners.shape, sorted(set(corners.ravel().tolist()))   # corners of [1, 10]^6
        ((2, 6), [1.0, 10.0])
    """
    G = np.asarray(grasp_matrix(contacts), float)
    r, D = G.shape
    kappa = float(stiffness_ratio)
    f0 = np.asarray(preload, float)
    ws = np.asarray(wrenches, float).reshape(-1, r)
    n = int(n)
    if n <= 0:
        return np.zeros((0, D))
    cs = np.ones(D) if coordinate_scale is None else np.asarray(coordinate_scale, float)
    per_contact = _corner_scorer(contacts, G, f0, ws, cs)
    if D <= 16:
        cand, score = _enumerate_corners(per_contact, D, kappa)
    else:
        cand, score = _descend_corners(per_contact, D, kappa, seed)
    return cand[_pick_corners(cand, score, n)] * cs


def _corner_scorer(contacts, G, f0, ws, cs):
    """sig (c, D) -> (c, k): each contact's smallest cone slack over the wrenches ws (M, r) at
    the stiffness rows sig * cs."""

    def per_contact(sig):
        A = _stiffness_maps(G, sig * cs)
        F = f0 + np.einsum("ndr,mr->nmd", A, ws)
        return cone_slack(contacts, F).min(axis=1)

    return per_contact


def _enumerate_corners(per_contact, D, kappa):
    """All 2^D - 2 proper corners of {1, kappa}^D, in blocks of 4096: (cand (C, D), score
    (C, k))."""
    cand, score = [], []
    bits = np.arange(D)
    for a in range(1, 2**D, 4096):  # code 0 (all 1) and 2^D - 1 (all kappa) are the same
        codes = np.arange(a, min(a + 4096, 2**D))
        codes = codes[codes != 2**D - 1]
        sig = np.where((codes[:, None] >> bits) & 1, kappa, 1.0)
        cand.append(sig)
        score.append(per_contact(sig))
    return np.concatenate(cand), np.concatenate(score)


def _descend_corners(per_contact, D, kappa, seed):
    """Coordinate descent over corners from 8 random starts (seed); every corner visited is a
    candidate: (cand (C, D), score (C, k))."""
    rng = np.random.default_rng(seed)
    cand, score = [], []
    for start in rng.integers(0, 2, size=(8, D)):
        sig = np.where(start, kappa, 1.0)
        best = per_contact(sig[None])[0].min()
        improved = True
        while improved:
            flips = np.repeat(sig[None], D, 0)
            flips[np.arange(D), np.arange(D)] = kappa + 1.0 - sig
            sc = per_contact(flips)
            j = int(np.argmin(sc.min(axis=1)))
            improved = sc[j].min() < best - 1e-12
            if improved:
                sig, best = flips[j], sc[j].min()
            cand.append(flips)
            score.append(sc)
    return np.concatenate(cand), np.concatenate(score)


def _pick_corners(cand, score, n):
    """Indices of <= n distinct corners: each contact's worst first, then the overall worst,
    sorted by their smallest slack."""
    total = score.min(axis=1)
    per = sorted(set(np.argmin(score, axis=0).tolist()), key=lambda j: total[j])
    order = per + list(np.argsort(total, kind="stable")[: n + len(per)])
    out, seen = [], set()
    for j in order:
        key = tuple(cand[j] > 1.0)
        if key not in seen:
            seen.add(key)
            out.append(j)
    return sorted(out[:n], key=lambda j: total[j])


# ---------------------------------------------------------------------------------- backends
def _run_mujoco(models, base_data, wrenches_case, model_index, settings, layout, nthread, pbar):
    """C MuJoCo, mujoco.rollout on threads. Returns q_settle, q_end, speed_end, min_normal."""
    import mujoco
    from mujoco import rollout

    base = models[0]
    nq, nv = base.nq, base.nv
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(base, spec)
    mujoco.mj_resetData(base, base_data)
    x0 = np.empty(nstate)
    mujoco.mj_getState(base, base_data, x0, spec)
    prof = settings.load_profile()
    n = len(wrenches_case)
    out_qs = np.empty((n, nq))
    out_qe = np.empty((n, nq))
    out_v = np.empty(n)
    out_fn = np.empty((n, layout.k))
    datas = [mujoco.MjData(base) for _ in range(nthread)]
    chunk = 128
    i0 = settings.n_settle
    ncoord = layout.normal_coord
    qa = layout.finger_qpos[ncoord]
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        ms = [models[model_index[c]] for c in range(a, b)]
        ctrl = wrenches_case[a:b, None, :] * prof[None, :, None]
        state, _ = rollout.rollout(ms, datas, np.tile(x0, (b - a, 1)), ctrl)
        qs = state[:, :, 1 : 1 + nq]
        out_qs[a:b] = qs[:, i0 - 1]
        out_qe[a:b] = qs[:, -1]
        out_v[a:b] = np.max(np.abs(state[:, -1, 1 + nq : 1 + nq + nv]), axis=1)
        for c in range(a, b):
            m = models[model_index[c]]
            fn = m.jnt_stiffness[layout.finger_joint[ncoord]] * (
                m.qpos_spring[qa][None, :] - qs[c - a, i0:][:, qa]
            )
            out_fn[c] = fn.min(axis=0)
        if pbar is not None:
            pbar.update(b - a)
    return out_qs, out_qe, out_v, out_fn, 0.0


def _run_mjx(base_model, stiff, spring, damp, wrenches_case, settings, layout, chunk, pbar):
    """MJX, jax.vmap over cases, float64, chunked. Returns as _run_mujoco plus compile time."""
    import jax
    from mujoco import mjx

    # MJX needs float64 (float32 exploded: measured) and broadcasts implicitly
    with jax.enable_x64(True), jax.numpy_rank_promotion("allow"):
        one = _mjx_case(mjx.put_model(base_model), settings, layout)
        run = jax.jit(jax.vmap(one))
        n = len(wrenches_case)
        chunk = max(1, min(chunk, n))
        args = [np.asarray(x, float) for x in (stiff, spring, damp, wrenches_case)]
        t0 = time.perf_counter()
        compiled = run.lower(*[_pad_chunk(x, 0, chunk, chunk) for x in args]).compile()
        compile_s = time.perf_counter() - t0
        outs = _run_chunks(compiled, args, n, chunk, pbar)
    qs, qe, v, fn = (np.concatenate(o) for o in outs)
    return qs, qe, v, fn, compile_s


def _mjx_case(mx, settings, layout):
    """One case on MJX: (stiffness, spring, damping, wrench) -> (q_settle, q_end, speed_end,
    min finger normal force over the loading)."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    prof = jnp.asarray(settings.load_profile())
    i0 = settings.n_settle
    qa = jnp.asarray(layout.finger_qpos[layout.normal_coord])
    ja = jnp.asarray(layout.finger_joint[layout.normal_coord])

    def one(st, sp, dp, w):
        m = mx.replace(jnt_stiffness=st, qpos_spring=sp, dof_damping=dp)
        d = mjx.make_data(m)

        def step(carry, s):
            d, fmin = carry
            d = mjx.step(m, d.replace(ctrl=w * s))
            fn = m.jnt_stiffness[ja] * (m.qpos_spring[qa] - d.qpos[qa])
            return (d, jnp.minimum(fmin, fn)), None

        big = jnp.full(qa.shape, jnp.inf)
        (d, _), _ = jax.lax.scan(step, (d, big), prof[:i0])
        q_settle = d.qpos
        (d, fmin), _ = jax.lax.scan(step, (d, big), prof[i0:])
        return q_settle, d.qpos, jnp.max(jnp.abs(d.qvel)), fmin

    return one


def _pad_chunk(x, a, b, chunk):
    """Rows a:b of x, padded to chunk rows by repeating the last one, as a JAX array."""
    import jax.numpy as jnp

    y = x[a:b]
    if b - a < chunk:
        y = np.concatenate([y, np.repeat(y[-1:], chunk - (b - a), axis=0)])
    return jnp.asarray(y)


def _run_chunks(compiled, args, n, chunk, pbar):
    """The n cases through the compiled chunk program: four lists of per-chunk outputs."""
    import jax

    outs = [[], [], [], []]
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        res = jax.block_until_ready(compiled(*[_pad_chunk(x, a, b, chunk) for x in args]))
        for lst, r in zip(outs, res, strict=True):
            lst.append(np.asarray(r)[: b - a])
        if pbar is not None:
            pbar.update(b - a)
    return outs


# ---------------------------------------------------------------------------------- verify steps
def _check_design(design, preload_scale):
    """(scene, f0 (D,) [N], Gbar (r, D)): the design as a :class:`Scene`, its preload times
    ``preload_scale`` and its grasp matrix. ``ValueError`` unless f0 has shape (D,) and is an
    equilibrium: |Gbar f0| <= 1e-6 max(1, |f0|)."""
    scene = Scene.from_design(design)
    D = scene.contacts.n_coords
    f0 = float(preload_scale) * np.asarray(scene.preload, float)
    if f0.shape != (D,):
        raise ValueError(f"design: preload must have shape ({D},), got {f0.shape}")
    G = np.asarray(grasp_matrix(scene.contacts), float)
    if np.linalg.norm(G @ f0) > 1e-6 * max(1.0, np.linalg.norm(f0)):
        raise ValueError(
            f"design: the preload is not an equilibrium, |Gbar f0| = {np.linalg.norm(G @ f0):.3g}"
        )
    return scene, f0, G


def _choose_backend(backend: str, settings: SimSettings) -> tuple[str, SimSettings]:
    """(backend, settings) with "auto" resolved: MJX on GPU / TPU, else C MuJoCo; the object
    geometry "auto" becomes a mesh on MJX (its ellipsoid collision is too coarse for
    micron-level contact, ``_model._mesh_xml``) and primitives on C MuJoCo."""
    if backend == "auto":
        import jax

        backend = "mjx" if jax.default_backend() in ("gpu", "tpu", "cuda", "rocm") else "mujoco"
    if backend not in ("mujoco", "mjx"):
        raise ValueError(f"backend: expected 'auto', 'mujoco' or 'mjx', got {backend!r}")
    if settings.object_geom == "auto":
        settings = dataclasses.replace(
            settings, object_geom="mesh" if backend == "mjx" else "primitive"
        )
    return backend, settings


def _wrench_cases(wrenches, wrench_points, n_interior, r: int, rng):
    """(ws (M, r) [N, N m about the object origin], is_vertex (M,) bool): the wrenches to
    simulate: ``wrench_points`` as given (all reported as vertices), else the vertices of W
    followed by ``n_interior`` random interior points (Dirichlet mixtures of the vertices; none
    when W is a single point)."""
    if wrench_points is not None:
        ws = np.asarray(wrench_points, float).reshape(-1, r)
        return ws, np.ones(len(ws), bool)
    if wrenches is None:
        raise ValueError("wrenches: expected a WrenchSet or vertices (m, r), or "
                         "wrench_points")
    V = _wrench_vertices(wrenches, r)
    n_int = int(n_interior) if len(V) > 1 else 0
    lam = rng.dirichlet(np.ones(len(V)), size=n_int) if n_int else np.zeros((0, len(V)))
    return np.concatenate([V, lam @ V]), np.r_[np.ones(len(V), bool), np.zeros(n_int, bool)]


def _check_ratio(stiffness_ratio) -> float:
    """kappa as a float; ``ValueError`` unless finite and >= 1 (the physics draws stiffnesses)."""
    kappa = float(stiffness_ratio)
    if not (kappa >= 1.0) or math.isinf(kappa):
        raise ValueError(
            f"stiffness_ratio: the physics needs a finite ratio >= 1, got {stiffness_ratio} "
            "(for a design certified at kappa = inf, simulate e.g. 10 or 1000: the stiffness "
            "bound at any finite ratio lies inside the kappa = inf one)"
        )
    return kappa


def _coordinate_scale(contacts, torsion_scale) -> tuple[float, np.ndarray]:
    """(ts, cscale (D,)): the torsion box factor ts [m^2] (positive, finite) and each
    coordinate's factor of the stiffness box: 1 for forces, ts for soft-finger torsions."""
    ts = float(torsion_scale)
    if not (ts > 0 and math.isfinite(ts)):
        raise ValueError(f"torsion_scale: expected a positive finite number, got {torsion_scale}")
    cscale = np.ones(contacts.n_coords)
    cscale[np.ravel(contacts.torsion_index)] = ts
    return ts, cscale


def _given_draws(sigmas, D: int, cscale, kappa: float) -> np.ndarray:
    """(S, D) explicit stiffness draws [N/m, N m/rad], checked: all > 0 and each row's ratio
    (per coordinate box factor ``cscale``) within kappa."""
    sig = np.asarray(sigmas, float).reshape(-1, D)
    if np.any(sig <= 0):
        raise ValueError("sigmas: stiffnesses must be > 0")
    ratios = (sig / cscale).max(1) / (sig / cscale).min(1)
    if np.any(ratios > kappa * (1 + 1e-9)):
        raise ValueError(
            f"sigmas: a draw has ratio {ratios.max():.4g} > stiffness_ratio {kappa:g}"
        )
    return sig


def _random_draws(contacts, f0, ws, n_stiffness, stiffness, kappa, cscale, rng):
    """((S, D) log-uniform draws in [s, kappa s] x cscale, the base stiffness s [N/m]).

    s defaults to the quasi-rigid regime: max(|f0|, the wrenches' forces) / (1e-3 L), L the
    object's size (:func:`L_ref`).
    """
    if isinstance(n_stiffness, bool) or not isinstance(n_stiffness, (int, np.integer)) \
            or n_stiffness < 1:
        raise ValueError(f"n_stiffness: expected an int >= 1, got {n_stiffness!r}")
    if stiffness is None:
        L = L_ref(np.asarray(contacts.points, float))
        fscale = max(float(np.max(np.abs(f0))), float(np.max(np.abs(ws[:, : contacts.dim]))))
        stiffness = fscale / (1e-3 * L)
    D = contacts.n_coords
    return cscale * sample_stiffness(n_stiffness, D, stiffness, kappa,
                                     seed=rng.integers(2**31)), stiffness


def _stiffness_draws(contacts, f0, ws, kappa, cscale, *, sigmas, n_stiffness, stiffness,
                     n_worst, seed, rng) -> tuple[np.ndarray, list]:
    """(sig (S, D) [N/m, N m/rad], kind (S,) "given" / "random" / "worst"): the explicit or
    random draws, then ``n_worst`` worst corners of the box (:func:`worst_stiffness`) scaled by
    the base stiffness (the draws' smallest for explicit ones). ``ValueError`` if S = 0."""
    if n_worst is None:
        n_worst = 0 if sigmas is not None else 4
    if sigmas is not None:
        sig = _given_draws(sigmas, contacts.n_coords, cscale, kappa)
    else:
        sig, stiffness = _random_draws(contacts, f0, ws, n_stiffness, stiffness, kappa, cscale,
                                       rng)
    kind = ["given" if sigmas is not None else "random"] * len(sig)
    if n_worst:
        base = float(stiffness) if sigmas is None else float((sig / cscale).min())
        worst = base * worst_stiffness(contacts, f0, ws, kappa, n=n_worst, seed=seed,
                                       coordinate_scale=cscale)
        sig = np.concatenate([sig, worst])
        kind += ["worst"] * len(worst)
    if len(sig) == 0:
        raise ValueError("n_stiffness: no stiffness draws to simulate (n_stiffness = n_worst = 0)")
    return sig, kind


def _build_models(scene: Scene, f0, sig, settings: SimSettings):
    """(models, layout): one compiled model per stiffness draw sig (S, D), sharing one mass
    matrix (the finger masses are sized on the largest stiffness of all draws)."""
    model, layout = build_model(Scene(scene.contacts, f0, scene.shape), sig[0], sig.max(),
                                settings)
    models = []
    for s in range(len(sig)):
        m = model if s == 0 else _copy_model(model)
        set_stiffness(m, layout, f0, sig[s], settings)
        models.append(m)
    return models, layout


def _simulate(backend, models, layout, case_w, case_draw, settings, *, nthread, chunk_size,
              progress):
    """Run every case (settle, ramp, hold) on the backend.

    Returns:
        (q_settle (n, nq), q_end (n, nq), speed_end (n,) [m/s, rad/s], min_normal (n, k) [N],
        compile_s, run_s) for the n cases, case i = (models[case_draw[i]], case_w[i]).
    """
    pbar = None
    if progress:
        from tqdm.auto import tqdm

        pbar = tqdm(total=len(case_w), desc=f"verify ({backend})", unit="case")
    t0 = time.perf_counter()
    try:
        if backend == "mujoco":
            import mujoco

            nthread = (os.cpu_count() or 1) if nthread is None else int(nthread)
            qs, qe, v, fn, compile_s = _run_mujoco(
                models, mujoco.MjData(models[0]), case_w, case_draw, settings, layout, nthread,
                pbar
            )
        else:
            stiff = np.stack([models[i].jnt_stiffness for i in case_draw])
            spring = np.stack([models[i].qpos_spring for i in case_draw])
            damp = np.stack([models[i].dof_damping for i in case_draw])
            qs, qe, v, fn, compile_s = _run_mjx(
                models[0], stiff, spring, damp, case_w, settings, layout, chunk_size, pbar
            )
    finally:
        if pbar is not None:
            pbar.close()
    return qs, qe, v, fn, compile_s, time.perf_counter() - t0 - compile_s


def _case_kinematics(contacts, models, layout, sig, case_draw, qs, qe):
    """(forces (n, D), preload_forces (n, D) [N], slip (n, k) [m], spin (n, k) [rad]): the
    spring forces at the end and after settling, in the current contact frames, and each
    contact's slip of material points between the two."""
    n, D, k = len(case_draw), contacts.n_coords, contacts.k
    pts = np.asarray(contacts.points, float)
    normals = np.asarray(contacts.normals, float)
    forces, pre = np.empty((n, D)), np.empty((n, D))
    slip, spin = np.empty((n, k)), np.empty((n, k))
    for i in range(n):
        sp = models[case_draw[i]].qpos_spring[layout.finger_qpos]
        sg = sig[case_draw[i]]
        forces[i] = _forces(qe[i], sg, sp, layout, contacts)
        pre[i] = _forces(qs[i], sg, sp, layout, contacts)
        slip[i], spin[i] = _slip(qe[i], qs[i], layout, pts, normals)
    return forces, pre, slip, spin


def _classify(contacts, f0, sig_c, slip, spin, min_normal, layout, settings):
    """(status (n,) ``SimOutcome`` codes, released_force (n, k) [N]) of the n cases.

    Broke: a normal spring force fell below ``break_tol``. Else slipped: slip > ``slip_tol``,
    or slip x the contact's stiffest tangential spring (the force the slip released) >
    ``slip_force_rtol`` x the largest normal preload, or (soft fingers) the spin released more
    than ``spin_rtol`` of the torsional capacity. Else held.
    """
    c, n = contacts, len(sig_c)
    # the spring force a slip released: slip x the contact's stiffest tangential (torsional)
    # spring. A slip is tiny in metres when the springs are stiff (excess force / sigma), and
    # the absolute slip_tol alone misses it.
    ti = layout.tangent_coord
    k_t = sig_c[:, ti].max(axis=2) if ti.shape[1] else np.zeros((n, c.k))
    released_t = slip * k_t
    released = released_t
    si = layout.torsion_coord
    spun = np.zeros((n, c.k), bool)
    if si.shape[1]:
        # a soft finger's spin releases the torque spin x sigma_tau, compared with its capacity
        # scale gamma max f0^n. MuJoCo's spin friction creeps (up to ~6 % of it measured on held
        # cases; ~50 % on a torsional witness), hence the looser spin_rtol. Needs a physical
        # torsional stiffness (torsion_scale ~ L^2): with the SI box's ~1e6 N m/rad the poses'
        # error (~1e-8 rad) alone would exceed it.
        gam = np.maximum(np.asarray(c.torsion, float), 1e-3 * L_ref(np.asarray(c.points, float)))
        torque = spin * sig_c[:, si[:, 0]]
        spun = torque > settings.spin_rtol * gam * float(np.max(f0[c.normal_index]))
        released = np.maximum(released_t, torque / gam)
    f_ref = float(np.max(np.abs(f0[c.normal_index])))
    slipped = (slip > settings.slip_tol) | (released_t > settings.slip_force_rtol * f_ref) | spun
    status = np.full(n, HELD)
    status[np.any(slipped, axis=1)] = SLIPPED
    status[np.any(min_normal < settings.break_tol, axis=1)] = BROKE
    return status, released


def _predicted_change(G, sig_c, case_w) -> np.ndarray:
    """(n, D) the quasi-rigid force change -Sigma G^T (G Sigma G^T)^{-1} w of each case [N]
    (Theorem 1's stiffness form, in numpy: no JAX compile)."""
    SGt = sig_c[:, :, None] * G.T[None]
    y = np.linalg.solve(np.einsum("rd,cdq->crq", G, SGt), case_w[:, :, None])[:, :, 0]
    return -np.einsum("cdr,cr->cd", SGt, y)


def _bound_distances(G, ws, force_change, bound_ratio, bound_rtol, bound_atol, check_bound):
    """(distance (n,), tol (n,)) [N]: the inf-norm distance of each case's force change to the
    hull of ``polyhedral_bound(G, w, stiffness_ratio=bound_ratio)`` at its wrench (case i has
    wrench i mod M), and the tolerance bound_rtol max |b| + bound_atol. Zeros if not
    ``check_bound``."""
    n, M = len(force_change), len(ws)
    dist, tol = np.zeros(n), np.zeros(n)
    if check_bound:
        bnd = polyhedral_bound(G, ws, stiffness_ratio=bound_ratio)
        P = np.asarray(bnd.points)
        valid = np.asarray(bnd.valid)
        for i in range(n):
            Pj = P[i % M][valid[i % M]]
            tol[i] = bound_rtol * float(np.max(np.abs(Pj))) + bound_atol
            dist[i] = hull_distance(Pj, force_change[i])
    return dist, tol


def _quasi_rigid_ratio(contacts, f0, sig, cscale, ts) -> np.ndarray:
    """(S,) max |f0| / (min sigma L) per draw over the force coordinates (L: :func:`L_ref`):
    << 1 is the paper's quasi-rigid regime."""
    L = L_ref(np.asarray(contacts.points, float))
    lin = cscale == 1.0 if ts != 1.0 else np.ones(len(cscale), bool)  # force coordinates (N/m)
    return float(np.max(np.abs(f0))) / (sig[:, lin].min(axis=1) * L)


def _by_draw(S: int, M: int, **cases) -> dict:
    """Per-case arrays (S M, ...) reshaped to (S, M, ...): case i is (draw i // M, wrench i % M)."""
    return {name: x.reshape(S, M, *x.shape[1:]) for name, x in cases.items()}


# ---------------------------------------------------------------------------------- verify
def verify(
    design,
    wrenches,
    n_stiffness: int = 8,
    stiffness_ratio: float = 10.0,
    backend: str = "auto",
    seed: int = 0,
    preload_scale: float = 1.0,
    n_interior: int = 4,
    *,
    n_worst: int | None = None,
    torsion_scale: float = 1.0,
    stiffness: float | None = None,
    sigmas=None,
    wrench_points=None,
    settings: SimSettings = SimSettings(),
    bound_rtol: float = 0.05,
    bound_atol: float = 1e-4,
    check_bound: bool = True,
    chunk_size: int = 32,
    nthread: int | None = None,
    progress: bool = False,
) -> VerifyReport:
    """Simulate the grasp under every wrench of W and random contact stiffnesses.

    Args:
        design: a :class:`Scene`, a (contacts, preload, shape) tuple, or an object with
            ``.contacts``, ``.preload`` (D,) and ``.shape`` (a synthesis ``GraspDesign``).
        wrenches: the wrench set W: a ``rg.WrenchSet`` (its vertices are used), vertices
            (m, r), or None with ``wrench_points``.
        n_stiffness: number of random stiffness draws.
        stiffness_ratio: kappa; draws are log-uniform in [s, kappa s]^D (finite). The box holds
            every coordinate in SI units: N/m for forces, N m/rad for a soft finger's torsion.
            Each coordinate's stiffness acts along its axis of the contact frame
            ``contacts.frames`` (t1, t2, n): the simulated finger slides along exactly these
            axes, so the frame is a physical property of the finger (the axes of its
            compliance) and a different ``tangents=`` choice is a different finger.
        backend: "mujoco" (C MuJoCo, ``mujoco.rollout`` on ``nthread`` threads), "mjx"
            (``jax.vmap``, float64, chunks of ``chunk_size``) or "auto" (MJX on GPU / TPU, else C).
        seed: seeds the stiffness draws and the interior wrenches.
        preload_scale: the preload simulated is ``preload_scale * design.preload``.
        n_interior: random interior wrenches (Dirichlet mixtures of the vertices) added to them.
        n_worst: worst-case stiffness corners added to the draws (:func:`worst_stiffness`: the
            corners of [s, kappa s]^D whose quasi-rigid forces leave the cones most, over the
            wrenches tried; the first is the witness ``rg.certify`` reports). Random draws
            almost never come near them, so without them a too-small preload passes. Default:
            4, or 0 when ``sigmas`` is given.
        torsion_scale: [m^2] soft fingers: the torsional stiffnesses are drawn from
            [s, kappa s] x torsion_scale N m/rad instead of the bound's [s, kappa s]. With the
            default 1 the torsional springs (~1e6 N m/rad at the default stiffness) are far
            beyond what MuJoCo's velocity-level spin friction transmits faithfully (measured:
            10-30 % torsion errors, growing with time); ~L^2 (L the object's size) is a
            physical torsional stiffness and reproduces the model to ~1 %. A scale != 1 leaves
            the bound's stiffness box, so the force check then uses the kappa = inf bound (it
            holds for any stiffnesses).
        stiffness: base stiffness s [N/m]; default: quasi-rigid, max|f0| / (s L) = 1e-3 with L
            the object's size (and at least the wrench's force scale over 1e-3 L).
        sigmas: explicit (S, D) stiffness draws (overrides n_stiffness / stiffness); each row's
            ratio must be within ``stiffness_ratio``.
        wrench_points: explicit (M, r) wrenches to simulate instead of W's vertices and
            interior points (all are reported as vertices).
        settings: :class:`SimSettings` (time step, phases, contact parameters, slip / break tol).
        bound_rtol, bound_atol: tolerance of the bound check (module docstring).
        check_bound: run the LP check (else in_bound is all True and distances 0).
        chunk_size: MJX batch per call; batches >= 128 hung XLA's CPU thread pool here.
        nthread: C MuJoCo threads (default os.cpu_count()).
        progress: show a tqdm progress bar.

    Returns:
        :class:`VerifyReport`.

    Examples:
        The minimal kappa = 10 preload of a three-finger grasp holds in MuJoCo at 1.2x (every wrench
        vertex, one random stiffness draw and the worst corner), and the steady force changes lie in
        the bound; at 0.8x the worst corner fails:

        >>> from robustgrasp import sim
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> W = rg.WrenchSet.box([-0.5, -0.5, -0.005], [0.5, 0.5, 0.005])
        >>> f0 = np.asarray(rg.min_preload(c, W, stiffness_ratio=10.0).forces)   # kappa = 10
        >>> rep = sim.verify((c, f0, ell), W, n_stiffness=1, n_worst=1, n_interior=0,
        ...                  stiffness_ratio=10.0, preload_scale=1.2)
        >>> rep.all_held, bool(rep.in_bound.all())
        (True, True)
        >>> low = sim.verify((c, f0, ell), W, n_stiffness=1, n_worst=1, n_interior=0,
        ...                  stiffness_ratio=10.0, preload_scale=0.8)
        >>> low.all_held
        False
    """
    scene, f0, G = _check_design(design, preload_scale)
    c = scene.contacts
    backend, settings = _choose_backend(backend, settings)
    rng = np.random.default_rng(seed)
    ws, is_vertex = _wrench_cases(wrenches, wrench_points, n_interior, c.wrench_dim, rng)
    kappa = _check_ratio(stiffness_ratio)
    ts, cscale = _coordinate_scale(c, torsion_scale)
    sig, kind = _stiffness_draws(c, f0, ws, kappa, cscale, sigmas=sigmas, n_stiffness=n_stiffness,
                                 stiffness=stiffness, n_worst=n_worst, seed=seed, rng=rng)
    S, M = len(sig), len(ws)
    models, layout = _build_models(scene, f0, sig, settings)
    case_draw = np.repeat(np.arange(S), M)  # case i: draw i // M, wrench i % M
    case_w = np.tile(ws, (S, 1))
    qs, qe, v, fn, compile_s, run_s = _simulate(
        backend, models, layout, case_w, case_draw, settings, nthread=nthread,
        chunk_size=chunk_size, progress=progress,
    )
    forces, pre, slip, spin = _case_kinematics(c, models, layout, sig, case_draw, qs, qe)
    status, released = _classify(c, f0, sig[case_draw], slip, spin, fn, layout, settings)
    predicted = _predicted_change(G, sig[case_draw], case_w)
    dF = forces - pre
    bound_ratio = kappa if c.n_coords <= 12 and ts == 1.0 else math.inf
    dist, tol = _bound_distances(G, ws, dF, bound_ratio, bound_rtol, bound_atol, check_bound)
    return VerifyReport(
        **_by_draw(
            S, M, held=status == HELD, status=status, slip=slip, spin=spin,
            released_force=released, min_normal=fn, forces=forces, preload_forces=pre,
            force_change=dF, predicted=predicted,
            predicted_slack=cone_slack(c, f0 + predicted).min(axis=1), bound_distance=dist,
            bound_tol=tol, in_bound=dist <= tol, residual_speed=v,
        ),
        wrenches=ws,
        is_vertex=is_vertex,
        sigmas=sig,
        sigma_kind=np.asarray(kind),
        quasi_rigid_ratio=_quasi_rigid_ratio(c, f0, sig, cscale, ts),
        stiffness_ratio=kappa,
        bound_ratio=bound_ratio,
        backend=backend,
        settings=settings,
        timings=dict(
            compile_s=compile_s,
            run_s=run_s,
            n_cases=S * M,
            cases_per_s=S * M / max(run_s, 1e-12),
        ),
    )


def L_ref(points) -> float:
    """The object's size for the quasi-rigid ratio: max |p_i| over the contacts [m] (>= 1 mm)."""
    return max(float(np.max(np.linalg.norm(np.asarray(points, float), axis=1))), 1e-3)


def _copy_model(model):
    import copy

    return copy.copy(model)
