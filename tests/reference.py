"""Independent references for the differential tests, written from the mathematics.

Nothing here imports robustgrasp's internals. The only things taken from robustgrasp objects are
the user's inputs: contact points, inward normals, contact frames (t1 of a spatial frame), friction
and torsion coefficients, the contact model, and a wrench set's vertices or ellipsoid (c, L).
Everything is float64 numpy / scipy (HiGHS, qhull), cvxpy + Clarabel and pycddlib.

Conventions (the library's documented ones):

* planar contact i: point p, unit inward normal n, tangent t = (n_y, -n_x); coordinates (t, n);
  the column of a force along d at p is (d, p x d), p x d = p_x d_y - p_y d_x;
* spatial: frame (t1, t2, n), t1 the given frame's first column made orthogonal to n, t2 = n x t1;
  coordinates (n) frictionless, (t1, t2, n) point, (t1, t2, n, tau) soft finger; force column
  (d, p x d), torsion column (0, n);
* cones: planar |f_t| <= mu f_n, f_n >= 0; spatial Coulomb ||(f_t1, f_t2)|| <= mu f_n, f_n >= 0;
  soft finger also |tau| <= gamma f_n; the spatial p-facet pyramid is the inscribed one with
  outward facet normals at phi_j = 2 pi j / p: cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi/p) f_n
  (its edges lie on the Coulomb cone at 2 pi (j + 1/2) / p);
* the bound (Rimon-Burdick-Omata): kappa = inf, the basic solutions b_S(w) = -G_S^{-1} w (zeros off
  the support S) over every r-subset S of coordinates with G_S nonsingular; finite kappa, the
  corner stiffness solutions -Sigma G^T (G Sigma G^T)^{-1} w for Sigma in {1, kappa}^D except the
  all-kappa corner (a scaled copy of the all-one corner).

Singular supports are decided scale-free: the torque rows of G are divided by the characteristic
length ``char_length`` (largest contact distance from the object origin), so the 2-norm condition
number of a support does not depend on the length unit. A support with condition number
<= ``COND_GOOD`` is well-conditioned (its basic solutions are genuine and must be kept); one above
``COND_SINGULAR`` is singular to float64 precision (it is dropped); in between it is *ambiguous*
(near-singular geometry: keeping it or dropping it are both defensible, and the references return
both answers). The robust preload LP is written with one row per cone facet and the offset
max_b (-row . b) over every bound point b at every vertex of W (or, for an ellipsoid, its support
function): the same LP as one row per (facet, point), with the rows of equal direction merged.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.spatial

COND_GOOD = 1e8
COND_GOOD_32 = 1e6
COND_SINGULAR = 1e13
EPS = float(np.finfo(np.float64).eps)


# ============================================================================== grasps
@dataclasses.dataclass
class Grasp:
    """User inputs of one grasp, float64. ``frames`` spatial only (k, 3, 3), columns t1 t2 n."""

    dim: int
    model: str
    points: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    torsion: np.ndarray
    t1: np.ndarray | None = None

    @classmethod
    def from_contacts(cls, c) -> Grasp:
        p = np.asarray(c.points, np.float64)
        n = np.asarray(c.normals, np.float64)
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        mu = np.asarray(c.mu, np.float64).reshape(-1)
        tor = np.asarray(c.torsion, np.float64).reshape(-1)
        t1 = None
        if p.shape[-1] == 3:
            t1 = np.asarray(c.frames, np.float64)[:, :, 0]
        return cls(p.shape[-1], c.model, p, n, mu, tor, t1)

    @property
    def k(self) -> int:
        return self.points.shape[0]

    @property
    def coords(self) -> tuple:
        if self.model == "frictionless":
            return ("n",)
        if self.dim == 2:
            return ("t", "n")
        return ("t1", "t2", "n", "tau") if self.model == "soft" else ("t1", "t2", "n")

    @property
    def D(self) -> int:
        return self.k * len(self.coords)

    @property
    def r(self) -> int:
        return 3 if self.dim == 2 else 6

    def index(self, name) -> np.ndarray:
        c = len(self.coords)
        return np.arange(self.k) * c + self.coords.index(name)

    @property
    def ni(self) -> np.ndarray:
        return self.index("n")

    @property
    def ti(self) -> np.ndarray:
        """(k, 0 | 1 | 2) tangential coordinate indices."""
        names = [x for x in self.coords if x in ("t", "t1", "t2")]
        if not names:
            return np.zeros((self.k, 0), int)
        return np.stack([self.index(x) for x in names], axis=1)

    @property
    def si(self) -> np.ndarray | None:
        return self.index("tau") if "tau" in self.coords else None

    def directions(self):
        """Per contact, a dict coordinate name -> unit direction (object frame)."""
        out = []
        for i in range(self.k):
            n = self.normals[i]
            if self.dim == 2:
                out.append({"t": np.array([n[1], -n[0]]), "n": n})
            else:
                t1 = self.t1[i] - (self.t1[i] @ n) * n
                t1 = t1 / np.linalg.norm(t1)
                out.append({"t1": t1, "t2": np.cross(n, t1), "n": n})
        return out


def grasp_matrix(g: Grasp) -> np.ndarray:
    """G-bar (r, D) from cross products."""
    cols = []
    for i, dirs in enumerate(g.directions()):
        p = g.points[i]
        for name in g.coords:
            if name == "tau":
                cols.append(np.concatenate([np.zeros(3), g.normals[i]]))
                continue
            d = dirs[name]
            if g.dim == 2:
                cols.append([d[0], d[1], p[0] * d[1] - p[1] * d[0]])
            else:
                cols.append(np.concatenate([d, np.cross(p, d)]))
    return np.array(cols, np.float64).T


def char_length(g: Grasp) -> float:
    """Largest contact distance from the object origin [length unit]; 1 if all sit at 0."""
    ell = float(np.max(np.linalg.norm(g.points, axis=-1)))
    return ell if ell > 0 else 1.0


def torque_rows(r: int) -> slice:
    """The torque components of a wrench: tau (planar, r = 3), (tau_x, tau_y, tau_z) (r = 6)."""
    return slice(2, 3) if r == 3 else slice(3, 6)


def torque_scale(r: int, ell: float) -> np.ndarray:
    """Row scaling (r,) that divides the torque rows by ell (forces stay in N)."""
    s = np.ones(r)
    s[torque_rows(r)] = 1.0 / ell
    return s


def coord_scale(g: Grasp, ell: float) -> np.ndarray:
    """Column scaling (D,) that measures soft-finger torsional moments in units of ell N (their
    columns (0, n) sit in the torque rows only): with the torque rows divided by ell, G-bar then
    does not depend on the length unit at all."""
    s = np.ones(g.D)
    if g.model == "soft":
        s[g.index("tau")] = ell
    return s


def rank_class(G: np.ndarray, ell: float, col: np.ndarray | None = None) -> str:
    """'full', 'deficient' or 'ambiguous' from the singular values of the scaled G-bar."""
    col = np.ones(G.shape[1]) if col is None else col
    s = np.linalg.svd(G * torque_scale(G.shape[0], ell)[:, None] * col[None, :],
                      compute_uv=False)
    if s[0] == 0:
        return "deficient"
    rel = s[-1] / s[0] if len(s) == G.shape[0] else 0.0
    if rel > 1.0 / COND_GOOD:
        return "full"
    if rel < 1.0 / COND_SINGULAR:
        return "deficient"
    return "ambiguous"


# ============================================================================== the bound
@dataclasses.dataclass
class BoundMaps:
    """Bound points b = A[n] @ w. ``cond`` per map (kappa = inf; 1 for corners), ``keys`` the
    supports (tuples) or corners (0/1 tuples, 1 = kappa), ``good`` / ``ambiguous`` masks."""

    A: np.ndarray  # (N, D, r)
    keys: list
    cond: np.ndarray
    good: np.ndarray
    ambiguous: np.ndarray
    singular: list  # supports dropped as singular (kappa = inf)


def bound_maps(G: np.ndarray, kappa: float, ell: float, cond_good: float = COND_GOOD,
               col: np.ndarray | None = None) -> BoundMaps:
    """The bound's maps; supports classified on T G C (``torque_scale`` rows, ``col`` columns:
    :func:`coord_scale`), the maps themselves exact in the user's units."""
    r, D = G.shape
    col = np.ones(D) if col is None else col
    if math.isinf(kappa):
        S = np.array(list(itertools.combinations(range(D), r)), int)
        sc = torque_scale(r, ell)[:, None]
        GS = np.transpose(G[:, S] * col[S][None], (1, 0, 2)) * sc[None]  # (N, r, r), scaled
        sv = np.linalg.svd(GS, compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
        keep = cond <= COND_SINGULAR
        A = np.zeros((int(keep.sum()), D, r))
        idx = np.flatnonzero(keep)
        if idx.size:
            inv = np.linalg.inv(np.transpose(G[:, S[idx]], (1, 0, 2)))  # unscaled G_S^{-1}
            for m, n in enumerate(idx):
                A[m, S[n]] = -inv[m]
        c = cond[idx]
        return BoundMaps(A, [tuple(S[n]) for n in idx], c, c <= cond_good, c > cond_good,
                         [tuple(S[n]) for n in np.flatnonzero(~keep)])
    if D > 16:
        raise ValueError(f"finite kappa with D = {D}: 2^D - 1 corners is too many here")
    r = G.shape[0]
    bits = np.array([b for b in itertools.product((0, 1), repeat=D) if not all(b)], int)
    sigma = np.where(bits == 1, kappa, 1.0)  # (N, D)
    # Delta f = -Sigma G^T (G Sigma G^T)^{-1} w is the Sigma^{-1}-weighted least-norm solution of
    # G Delta f = -w: -Sigma^(1/2) pinv(T G Sigma^(1/2)) T w with T the torque scaling. Through
    # the SVD of T G Sigma^(1/2) its error is cond(T G Sigma^(1/2)) eps, the square root of the
    # normal equations' (large kappa makes G Sigma G^T ill-conditioned, not the solution).
    T = torque_scale(r, ell)
    rs = np.sqrt(sigma)  # (N, D)
    B = (T[:, None] * G)[None] * rs[:, None, :]  # (N, r, D)
    U, sv, Vt = np.linalg.svd(B, full_matrices=False)  # (N, r, r), (N, r), (N, r, D)
    pinv = np.einsum("nrd,nr,nqr->ndq", Vt, 1.0 / sv, U)  # (N, D, r)
    A = -(rs[:, :, None] * pinv) * T[None, None, :]
    cond = (sv[:, 0] / sv[:, -1]) ** 2  # of G Sigma G^T (scaled): the normal equations' error
    N = A.shape[0]
    return BoundMaps(A, [tuple(b) for b in bits], cond, np.ones(N, bool),
                     np.zeros(N, bool), [])


def stiffness_solution(G, w, sigma):
    """-Sigma G^T (G Sigma G^T)^{-1} w, as Sigma^{1/2} z with z the least-norm solution of
    G Sigma^{1/2} z = -w through a QR factorisation of (G Sigma^{1/2})^T (accurate to
    cond(G Sigma^{1/2}) eps, where the normal equations square it: stiffness ratios of a
    witness reach 1e20 near singular configurations)."""
    s = np.sqrt(np.asarray(sigma, float))
    Q, R = scipy.linalg.qr((G * s[None, :]).T, mode="economic")
    z = Q @ scipy.linalg.solve_triangular(R, -np.asarray(w, float), trans="T")
    return s * z


# ============================================================================== wrench sets
@dataclasses.dataclass
class Wrenches:
    """W as vertices (m, r) or an ellipsoid {c + L u : ||u|| <= 1}."""

    vertices: np.ndarray | None = None
    center: np.ndarray | None = None
    L: np.ndarray | None = None

    @classmethod
    def from_wrenchset(cls, W) -> Wrenches:
        if W.is_polytope:
            return cls(vertices=np.asarray(W.vertices, np.float64))
        return cls(center=np.asarray(W.center, np.float64), L=np.asarray(W.shape, np.float64))

    @property
    def is_polytope(self) -> bool:
        return self.vertices is not None

    def support(self, l: np.ndarray) -> np.ndarray:
        """h_W(l) = max_{w in W} l . w for l (..., r)."""
        if self.is_polytope:
            return np.max(l @ self.vertices.T, axis=-1)
        return l @ self.center + np.linalg.norm(l @ self.L, axis=-1)


# ============================================================================== cones
def cone_rows(g: Grasp, cone: str, facets: int = 8):
    """Linear rows C (L, D), owner (L,): C f >= 0 is the cone (planar, frictionless, pyramid;
    for the exact spatial cone only f_n >= 0 and the soft-finger torsion rows)."""
    rows, owner = [], []

    def row(i, entries):
        v = np.zeros(g.D)
        for j, x in entries:
            v[j] = x
        rows.append(v)
        owner.append(i)

    ti, si = g.ti, g.si
    for i in range(g.k):
        n = g.ni[i]
        row(i, [(n, 1.0)])
        if g.model == "frictionless":
            continue
        mu = g.mu[i]
        if g.dim == 2:
            row(i, [(ti[i, 0], -1.0), (n, mu)])
            row(i, [(ti[i, 0], 1.0), (n, mu)])
        elif cone == "pyramid":
            cf = math.cos(math.pi / facets)
            for j in range(facets):
                phi = 2 * math.pi * j / facets
                row(i, [(ti[i, 0], -math.cos(phi)), (ti[i, 1], -math.sin(phi)), (n, mu * cf)])
        if si is not None:
            row(i, [(si[i], -1.0), (n, g.torsion[i])])
            row(i, [(si[i], 1.0), (n, g.torsion[i])])
    return np.array(rows), np.array(owner)


def is_soc(g: Grasp, cone: str) -> bool:
    return g.dim == 3 and cone == "exact" and g.model != "frictionless"


# ============================================================================== problems
@dataclasses.dataclass
class Problem:
    """One robust-preload question: grasp, W, kappa, cone model, unloaded preload included."""

    grasp: Grasp
    W: Wrenches
    kappa: float = math.inf
    cone: str = "exact"
    facets: int = 8
    include_unloaded: bool = True
    # supports better conditioned than this must be kept (COND_GOOD for float64 inputs; float32
    # inputs resolve a support's singularity only to ~1 / eps_32 ~ 1e7: use COND_GOOD_32)
    cond_good: float = COND_GOOD

    def __post_init__(self):
        self.G = grasp_matrix(self.grasp)
        self.ell = char_length(self.grasp)
        self.col = coord_scale(self.grasp, self.ell)
        self.rank = rank_class(self.G, self.ell, self.col)
        if self.rank == "deficient" and not math.isinf(self.kappa):
            r, D = self.G.shape  # G Sigma G^T is singular for every corner: no bound points
            self.maps = BoundMaps(np.zeros((0, D, r)), [], np.zeros(0), np.zeros(0, bool),
                                  np.zeros(0, bool), [])
        else:
            self.maps = bound_maps(self.G, self.kappa, self.ell, self.cond_good, self.col)

    # ---------------------------------------------------------------- bound points
    def points(self, which="good"):
        """Bound points (P, D) over W's vertices (polytope W) for the selected maps."""
        A = self._select(which)
        V = self.W.vertices
        return np.einsum("ndr,jr->jnd", A, V).reshape(-1, self.grasp.D)

    def _select(self, which):
        m = self.maps
        if which == "good":
            return m.A[m.good]
        if which == "all":
            return m.A
        raise ValueError(which)

    def load_scale(self, which="good") -> float:
        """Largest |Delta f| over the bound points and W (N); 1 if W is {0}."""
        A = self._select(which)
        if A.shape[0] == 0:
            return 1.0
        if self.W.is_polytope:
            s = float(np.max(np.abs(np.einsum("ndr,jr->jnd", A, self.W.vertices))))
        else:
            lin = np.abs(A @ self.W.center)
            s = float(np.max(lin + np.linalg.norm(A @ self.W.L, axis=-1)))
        return s if s > 0 else 1.0

    def offsets(self, C, which="good"):
        """c_l = max over bound points b of -C_l . b (support function for an ellipsoid)."""
        A = self._select(which)
        if A.shape[0] == 0:
            return np.full(C.shape[0], np.nan)
        dirs = -np.einsum("ndr,ld->nlr", A, C)  # (N, L, r)
        c = np.max(self.W.support(dirs), axis=0)
        if self.include_unloaded:
            c = np.maximum(c, 0.0)
        return c


@dataclasses.dataclass
class RefPreload:
    status: str  # "optimal", "infeasible", "rank_deficient", "failed"
    value: float = math.inf
    forces: np.ndarray | None = None
    message: str = ""


def _objective_rows(g: Grasp, objective: str, nv: int):
    cost = np.zeros(nv)
    if objective == "sum":
        cost[g.ni] = 1.0
    else:
        cost[g.D] = 1.0
    return cost


def preload_lp(prob: Problem, objective="sum", which="good") -> RefPreload:
    """min sum / max f_n s.t. G f = 0 and C (f + b) >= 0 for every bound point b (HiGHS).

    For the exact spatial cone use :func:`preload_socp`. Forces are normalised by the load scale
    before HiGHS sees them (tolerances 1e-10 of the load) and the torque rows of G by ell.
    """
    g = prob.grasp
    if is_soc(g, prob.cone):
        raise ValueError("exact spatial cone: use preload_socp")
    if prob.rank == "deficient":
        return RefPreload("rank_deficient", message="G-bar rank < r")
    if not np.any(prob.maps.good if which == "good" else np.ones(len(prob.maps.keys), bool)):
        return RefPreload("rank_deficient", message="no nonsingular support")
    s = prob.load_scale("good")
    C, _ = cone_rows(g, prob.cone, prob.facets)
    c = prob.offsets(C, which) / s
    D, r = g.D, g.r
    nv = D + (objective == "max")
    A_ub = np.zeros((C.shape[0], nv))
    A_ub[:, :D] = -C
    b_ub = -c
    if objective == "max":
        E = np.zeros((g.k, nv))
        E[np.arange(g.k), g.ni] = 1.0
        E[:, D] = -1.0
        A_ub = np.vstack([A_ub, E])
        b_ub = np.concatenate([b_ub, np.zeros(g.k)])
    A_eq = np.zeros((r, nv))
    A_eq[:, :D] = prob.G * torque_scale(r, prob.ell)[:, None]
    res = scipy.optimize.linprog(
        _objective_rows(g, objective, nv), A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(r),
        bounds=[(None, None)] * nv, method="highs",
        options=dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10),
    )
    if res.status == 2:
        return RefPreload("infeasible", message=res.message)
    if res.status != 0:
        return RefPreload("failed", message=res.message)
    f = res.x[:D] * s
    return RefPreload("optimal", float(res.fun) * s, f)


def _hull_points(P: np.ndarray) -> np.ndarray:
    """Extreme points of conv(P) (3-D); all distinct points if qhull refuses (flat sets).

    f + b in a convex cone for every b in P  <=>  for every b in conv(P): only the hull's
    vertices matter, which keeps the SOCP small.
    """
    P = np.unique(P, axis=0)
    if P.shape[0] <= 8:
        return P
    try:
        return P[scipy.spatial.ConvexHull(P).vertices]
    except scipy.spatial.QhullError:
        return P


def preload_socp(prob: Problem, objective="sum", which="good") -> RefPreload:
    """Exact spatial Coulomb cones (and soft-finger torsion) by cvxpy + Clarabel, polytope W."""
    import cvxpy as cp

    g = prob.grasp
    if prob.rank == "deficient":
        return RefPreload("rank_deficient", message="G-bar rank < r")
    if not prob.W.is_polytope:  # a robust SOC over an ellipsoid is an SDP: not referenced
        return RefPreload("failed", message="exact spatial cones with an ellipsoid W")
    s = prob.load_scale("good")
    Pts = prob.points(which) / s
    if prob.include_unloaded:
        Pts = np.vstack([Pts, np.zeros(g.D)])
    f = cp.Variable(g.D)
    cons = [(prob.G * torque_scale(g.r, prob.ell)[:, None]) @ f == 0]
    ti, ni = g.ti, g.ni
    for i in range(g.k):
        B = _hull_points(Pts[:, [ti[i, 0], ti[i, 1], ni[i]]])
        fn = f[ni[i]] + B[:, 2]
        cons.append(fn >= 0)
        X = cp.vstack([f[ti[i, 0]] + B[:, 0], f[ti[i, 1]] + B[:, 1]])
        cons.append(cp.SOC(g.mu[i] * fn, X, axis=0))
    if g.si is not None:  # linear torsion rows |tau| <= gamma f_n with offsets
        C, _ = cone_rows(g, "exact", prob.facets)
        c = prob.offsets(C, which) / s
        cons.append(C @ f >= c)
    if objective == "sum":
        obj = cp.sum(f[ni])
    else:
        t = cp.Variable()
        cons.append(f[ni] <= t)
        obj = t
    pb = cp.Problem(cp.Minimize(obj), cons)
    status = "not solved"
    for tol in (1e-10, 1e-9, 1e-8):  # Clarabel's defaults are 1e-8; tighter when it can
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "solution may be inaccurate": we retry
                pb.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol,
                         max_iter=500)
        except cp.error.SolverError as e:
            status = str(e)
            continue
        status = pb.status
        if status in ("optimal", "infeasible"):
            break
    if status == "infeasible":
        return RefPreload("infeasible", message=status)
    if status != "optimal":
        return RefPreload("failed", message=status)
    x = np.asarray(f.value) * s
    return RefPreload("optimal", float(pb.value) * s, x)


def min_preload(prob: Problem, objective="sum", which="good") -> RefPreload:
    if is_soc(prob.grasp, prob.cone):
        return preload_socp(prob, objective, which)
    return preload_lp(prob, objective, which)


# ============================================================================== checks
def _slack_points(g: Grasp, F: np.ndarray, cone: str, facets: int) -> np.ndarray:
    """Cone slack [N] per contact of forces F (P, D): >= 0 inside. (P, k)."""
    ni, ti = g.ni, g.ti
    fn = F[:, ni]
    if g.model == "frictionless":
        return fn
    if g.dim == 2:
        s = np.minimum(g.mu * fn - np.abs(F[:, ti[:, 0]]), fn)
    elif cone == "exact":
        s = np.minimum(g.mu * fn - np.linalg.norm(F[:, ti], axis=-1), fn)
    else:
        cf = math.cos(math.pi / facets)
        phi = 2 * np.pi * np.arange(facets) / facets
        proj = (F[:, ti[:, 0], None] * np.cos(phi) + F[:, ti[:, 1], None] * np.sin(phi))
        s = np.minimum((g.mu * cf * fn)[:, :, None] - proj, fn[:, :, None]).min(-1)
    if g.si is not None:
        s = np.minimum(s, g.torsion * fn - np.abs(F[:, g.si]))
    return s


def equilibrium_residual(prob: Problem, f0) -> float:
    """||G f0|| / (||G|| ||f0||) with the torque rows divided by ell (scale-free)."""
    Gs = prob.G * torque_scale(prob.grasp.r, prob.ell)[:, None]
    f0 = np.asarray(f0, float)
    den = np.linalg.norm(Gs, 2) * np.linalg.norm(f0)
    return float(np.linalg.norm(Gs @ f0) / den) if den > 0 else 0.0


def project_equilibrium(prob: Problem, f0) -> np.ndarray:
    Gs = prob.G * torque_scale(prob.grasp.r, prob.ell)[:, None]
    f0 = np.asarray(f0, float)
    return f0 - Gs.T @ np.linalg.lstsq(Gs @ Gs.T, Gs @ f0, rcond=None)[0]


def _soc_ellipsoid_slack(g: Grasp, prob: Problem, f0, A) -> float:
    """min over maps, unit tangent directions d and w in the ellipsoid of
    mu (f0 + A w)_n - d . (f0 + A w)_t: closed form in w, a 1-D minimisation in d's angle."""
    c, L = prob.W.center, prob.W.L
    th = np.linspace(0, 2 * np.pi, 2048, endpoint=False)
    worst = np.inf
    for i in range(g.k):
        ia, ib, inn = g.ti[i, 0], g.ti[i, 1], g.ni[i]
        mu = g.mu[i]

        def val(t, An):
            d0, d1 = np.cos(t), np.sin(t)
            row = mu * An[inn] - d0[..., None] * An[ia] - d1[..., None] * An[ib]  # (..., r)
            base = mu * f0[inn] - d0 * f0[ia] - d1 * f0[ib]
            return base + row @ c - np.linalg.norm(row @ L, axis=-1)

        for An in A:
            v = val(th, An)
            j = int(np.argmin(v))
            h = th[1] - th[0]
            res = scipy.optimize.minimize_scalar(lambda t: float(val(np.array(t), An)),
                                                 bounds=(th[j] - h, th[j] + h), method="bounded",
                                                 options=dict(xatol=1e-12))
            worst = min(worst, float(res.fun), float(v[j]))
        # f_n itself
        fnmin = f0[inn] + np.min(A[:, inn] @ c - np.linalg.norm(A[:, inn] @ L, axis=-1))
        worst = min(worst, float(fnmin))
    return worst


@dataclasses.dataclass
class Check:
    slack: float  # worst cone slack over bound points x W [N] (>= 0: robust)
    residual: float  # scale-free equilibrium residual of f0
    where: tuple  # (contact, vertex index or -1 unloaded / -2 ellipsoid, map key)


def worst_slack(prob: Problem, f0, which="good") -> Check:
    """The robustness of a preload, recomputed: worst slack in newtons."""
    g = prob.grasp
    f0 = np.asarray(f0, np.float64)
    A = prob._select(which)
    res = equilibrium_residual(prob, f0)
    best = (np.inf, None)
    if prob.include_unloaded:
        s0 = _slack_points(g, f0[None], prob.cone, prob.facets)[0]
        best = (float(s0.min()), (int(np.argmin(s0)), -1, ()))
    if prob.rank == "deficient":
        # G-bar f = -w has no solution for a w outside range(G-bar): nothing resists it
        U = scipy.linalg.null_space(prob.G.T * torque_scale(prob.G.shape[0], prob.ell)[None])
        ext = (np.abs(prob.W.vertices @ (U * torque_scale(prob.G.shape[0], prob.ell)[:, None]))
               .max() if prob.W.is_polytope else np.inf)
        if U.shape[1] and ext > 1e-12 * max(1.0, float(np.abs(prob.W.vertices).max())
                                            if prob.W.is_polytope else 1.0):
            return Check(-math.inf, res, (-1, -3, "w outside range(G-bar)"))
    if A.shape[0] == 0:
        return Check(best[0], res, best[1])
    keys = [k for k, ok in zip(prob.maps.keys, prob.maps.good) if ok or which == "all"]
    if prob.W.is_polytope:
        V = prob.W.vertices
        P = np.einsum("ndr,jr->jnd", A, V)  # (m, N, D)
        S = _slack_points(g, f0 + P.reshape(-1, g.D), prob.cone, prob.facets)
        flat = int(np.argmin(S))
        pi, ci = divmod(flat, S.shape[1])
        j, n = divmod(pi, A.shape[0])
        if S[pi, ci] < best[0]:
            best = (float(S[pi, ci]), (ci, j, keys[n]))
        return Check(best[0], res, best[1])
    # ellipsoid: linear rows exactly through the support function; SOC by a 1-D search
    if is_soc(g, prob.cone):
        s = _soc_ellipsoid_slack(g, prob, f0, A)
        if g.si is not None:
            C, own = cone_rows(g, "exact", prob.facets)
            lin = C @ f0 - np.max(prob.W.support(-np.einsum("ndr,ld->nlr", A, C)), axis=0)
            s = min(s, float(lin.min()))
        if s < best[0]:
            best = (s, (-1, -2, ()))
        return Check(best[0], res, best[1])
    C, own = cone_rows(g, prob.cone, prob.facets)
    h = np.max(prob.W.support(-np.einsum("ndr,ld->nlr", A, C)), axis=0)
    lin = C @ f0 - h  # a row slack; rows have |coefficients| ~ (1, mu): slack in N
    li = int(np.argmin(lin))
    if lin[li] < best[0]:
        best = (float(lin[li]), (int(own[li]), -2, ()))
    return Check(best[0], res, best[1])


def tolerance_newtons(prob: Problem, f0=None, rel=1e-9) -> float:
    """The slack tolerance of the comparisons [N]: ``rel`` x the load scale plus the float64
    rounding of the preload itself (64 eps |f0|: a preload of 1e9 N cannot be known to better
    than ~1e-7 N). Never a fraction of the preload beyond its own rounding."""
    t = rel * prob.load_scale("good") + map_error(prob)
    if f0 is not None:
        t += 64 * EPS * float(np.max(np.abs(f0)))
    return t


def map_error(prob: Problem, which="good") -> float:
    """float64 forward error [N] of the reference's own bound points: a map computed with
    condition number c is accurate to ~c eps |A_n|_2 |w| (kappa = inf: c of the support; finite
    kappa: the SVD's, the square root of the stored normal-equation condition number). Near a
    singular configuration (c ~ 1e7 and more) this exceeds the relative tolerance, and neither
    the reference nor the library can then tell a slack of that size from zero."""
    m = prob.maps
    sel = m.good if which == "good" else np.ones(len(m.keys), bool)
    A = m.A[sel]
    if A.shape[0] == 0:
        return 0.0
    cond = m.cond[sel] if math.isinf(prob.kappa) else np.sqrt(m.cond[sel])
    if prob.W.is_polytope:
        wmax = float(np.max(np.linalg.norm(prob.W.vertices, axis=1)))
    else:
        wmax = float(np.linalg.norm(prob.W.center) + np.linalg.norm(prob.W.L, 2))
    return float(16 * EPS * np.max(cond * np.linalg.norm(A, ord=2, axis=(1, 2))) * wmax)


def witness_slack(prob: Problem, f0, w, sigma) -> float:
    """Slack [N] of f0 + Delta f_sigma(w), recomputed with this module's G-bar."""
    f = np.asarray(f0, float) + stiffness_solution(prob.G, w, sigma)
    return float(_slack_points(prob.grasp, f[None], prob.cone, prob.facets).min())


def in_wrench_set(W: Wrenches, w, tol=1e-9) -> bool:
    """w in W: an LP (convex combination of vertices) or the ellipsoid inequality."""
    w = np.asarray(w, float)
    if W.is_polytope:
        V = W.vertices
        m = V.shape[0]
        scale = max(1.0, float(np.abs(V).max()))
        res = scipy.optimize.linprog(
            np.zeros(m), A_eq=np.vstack([V.T, np.ones((1, m))]),
            b_eq=np.concatenate([w, [1.0]]), bounds=[(0, None)] * m, method="highs",
            options=dict(primal_feasibility_tolerance=1e-9))
        return res.status == 0 or bool(np.min(np.linalg.norm(V - w, axis=1)) <= tol * scale)
    u = np.linalg.lstsq(W.L, w - W.center, rcond=None)[0]
    back = W.center + W.L @ u
    scale = max(1.0, float(np.abs(W.L).max()))
    return bool(np.linalg.norm(u) <= 1 + 1e-7 and np.linalg.norm(back - w) <= 1e-7 * scale)


def hull_distance(points: np.ndarray, x: np.ndarray) -> float:
    """max-norm distance from x to conv(points): min t s.t. |x - points^T lam| <= t, lam >= 0,
    sum lam = 1 (an LP, HiGHS). A distance, not a feasibility test: the hulls here are often
    lower-dimensional (for a fixed w every bound point lies in -G^+ w + ker G), where an
    equality-constrained feasibility LP fails on the round-off of the points themselves."""
    m, D = points.shape
    A_ub = np.vstack([np.hstack([points.T, -np.ones((D, 1))]),
                      np.hstack([-points.T, -np.ones((D, 1))])])
    res = scipy.optimize.linprog(
        np.r_[np.zeros(m), 1.0], A_ub=A_ub, b_ub=np.concatenate([x, -x]),
        A_eq=np.r_[np.ones(m), 0.0][None], b_eq=[1.0], bounds=[(0, None)] * (m + 1),
        method="highs", options=dict(primal_feasibility_tolerance=1e-10))
    return float(res.fun) if res.status == 0 else math.inf


def in_hull(points: np.ndarray, x: np.ndarray, tol: float) -> bool:
    """x in conv(points) up to ``tol`` in the max norm (:func:`hull_distance`)."""
    return hull_distance(points, x) <= tol


# ============================================================================== closure
def primitive_wrenches(g: Grasp, facets: int = 8, length_scale: float = 1.0) -> np.ndarray:
    """(k, m, r) wrenches of each contact's cone edges at unit normal force, torques / ell.

    Planar: n -+ mu t; spatial pyramid: n + mu (cos a_j t1 + sin a_j t2), a_j = 2 pi (j + 1/2) / p
    (edges of the inscribed pyramid lie on the Coulomb cone); soft fingers: each with tau = +-gamma.
    """
    out = []
    sc = torque_scale(g.r, length_scale)
    for i, dirs in enumerate(g.directions()):
        p, n, mu = g.points[i], g.normals[i], g.mu[i]
        if g.model == "frictionless":
            fs = [n]
        elif g.dim == 2:
            fs = [n - mu * dirs["t"], n + mu * dirs["t"]]
        else:
            a = 2 * np.pi * (np.arange(facets) + 0.5) / facets
            fs = [n + mu * (np.cos(x) * dirs["t1"] + np.sin(x) * dirs["t2"]) for x in a]
        ws = []
        for f in fs:
            if g.dim == 2:
                w = np.array([f[0], f[1], p[0] * f[1] - p[1] * f[0]])
            else:
                w = np.concatenate([f, np.cross(p, f)])
            if g.model == "soft":
                for sgn in (1.0, -1.0):
                    ws.append(w + np.concatenate([np.zeros(3), sgn * g.torsion[i] * n]))
            else:
                ws.append(w)
        out.append(np.array(ws) * sc)
    return np.array(out)


def _hull_offset(P: np.ndarray, support=None) -> float:
    """Distance from the origin to the nearest facet of conv(P), 0 if the origin is not inside
    or the hull is flat.

    Minkowski sums have many coplanar points; when qhull can triangulate them only by joggling
    the input, the joggled facets can be ~1e-6 (relative) off. Then, given the set's exact
    support function h, the distance is refined: min over the unit sphere of h, locally from the
    normals of the joggled hull's nearest facets (every h(u), |u| = 1, bounds the distance from
    above; at the nearest facet's normal it equals it)."""
    if np.linalg.matrix_rank(P - P.mean(0), tol=1e-10 * max(1.0, np.abs(P).max())) < P.shape[1]:
        return 0.0
    try:
        h = scipy.spatial.ConvexHull(P)
    except scipy.spatial.QhullError:
        try:
            h = scipy.spatial.ConvexHull(P, qhull_options="QJ")
        except scipy.spatial.QhullError:
            return 0.0
        if support is not None:
            return _refined_offset(h.equations, support)
    return float(max(0.0, np.min(-h.equations[:, -1])))


def _refined_offset(equations: np.ndarray, support, starts: int = 8) -> float:
    """min over |u| = 1 of support(u), by Nelder-Mead from the ``starts`` nearest facets."""
    if np.min(-equations[:, -1]) <= 0.0:  # the origin is not interior
        return 0.0
    best = math.inf
    for u0 in equations[np.argsort(-equations[:, -1])[:starts], :-1]:
        res = scipy.optimize.minimize(lambda x: support(x / np.linalg.norm(x)), u0,
                                      method="Nelder-Mead",
                                      options=dict(xatol=1e-12, fatol=1e-15, maxiter=40000))
        best = min(best, float(res.fun), support(u0 / np.linalg.norm(u0)))
    return max(0.0, best)


def epsilon_l1(g: Grasp, facets=8, length_scale=1.0) -> float:
    """Ferrari-Canny epsilon, sum of normal forces <= 1: hull of all primitive wrenches and 0."""
    w = primitive_wrenches(g, facets, length_scale)
    return _hull_offset(np.vstack([np.zeros((1, g.r)), w.reshape(-1, g.r)]))


def epsilon_linf(g: Grasp, facets=8, length_scale=1.0) -> float:
    """Each normal force <= 1: the Minkowski sum of conv({0} u edges_i), by brute force."""
    w = primitive_wrenches(g, facets, length_scale)
    opts = [np.vstack([np.zeros((1, g.r)), wi]) for wi in w]
    P = np.zeros((1, g.r))
    for o in opts:
        P = (P[:, None, :] + o[None]).reshape(-1, g.r)
        P = np.unique(np.round(P, 13), axis=0)
    return _hull_offset(P, lambda u: float(sum(max(0.0, np.max(wi @ u)) for wi in w)))


def force_closure(g: Grasp, facets=8) -> str:
    """'closed', 'open' or 'ambiguous': the primitive wrenches (torques / ell) positively span
    R^r iff the origin is interior to their convex hull (Mason); decided with a margin band."""
    eps = epsilon_l1(g, facets, char_length(g))
    if eps > 1e-7:
        return "closed"
    if eps < 1e-11:
        return "open"
    return "ambiguous"


# ============================================================================== cones (cdd)
def cdd_faces(edges: np.ndarray):
    """(face normals (f, n), lineality (l, n) of the face form) of pos(edges) by pycddlib."""
    import cdd

    E = np.asarray(edges, float)
    n = E.shape[1]
    mat = cdd.matrix_from_array(np.hstack([np.zeros((E.shape[0], 1)), E]).tolist(),
                                rep_type=cdd.RepType.GENERATOR)
    poly = cdd.polyhedron_from_matrix(mat)
    H = cdd.copy_inequalities(poly)
    A = np.array(H.array, float).reshape(-1, n + 1)
    lin = sorted(H.lin_set)
    eq = A[lin, 1:] if lin else np.zeros((0, n))
    ineq = np.delete(A, lin, axis=0)[:, 1:] if len(A) else np.zeros((0, n))
    return ineq, eq


def cdd_edges(normals: np.ndarray):
    """(extreme rays (e, n), lineality basis (l, n)) of cap half(normals) by pycddlib."""
    import cdd

    N = np.asarray(normals, float)
    n = N.shape[1]
    if N.shape[0] == 0:  # no half-spaces: the whole space (cdd wants at least one row)
        return np.zeros((0, n)), np.eye(n)
    mat = cdd.matrix_from_array(np.hstack([np.zeros((N.shape[0], 1)), N]).tolist(),
                                rep_type=cdd.RepType.INEQUALITY)
    poly = cdd.polyhedron_from_matrix(mat)
    V = cdd.copy_generators(poly)
    A = np.array(V.array, float).reshape(-1, n + 1)
    lin = sorted(V.lin_set)
    L = A[lin, 1:] if lin else np.zeros((0, n))
    R = np.delete(A, lin, axis=0) if len(A) else np.zeros((0, n + 1))
    R = R[R[:, 0] == 0, 1:]  # rays (a vertex row would be the origin: t = 1)
    R = R[np.linalg.norm(R, axis=1) > 0] if R.size else R.reshape(0, n)
    return R, L
