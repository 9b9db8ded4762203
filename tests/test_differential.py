"""Differential tests: every solver path against the independent references of ``reference.py``.

Each test draws grasps (random and degenerate), wrench sets and options with hypothesis
(derandomised: the same draws on every run), asks the library through its public API, and checks
the answer against a reference computed from the mathematics (scipy HiGHS, cvxpy + Clarabel,
qhull, pycddlib). The contracts asserted:

* feasibility: a feasible library answer is feasible for the reference and its forces pass the
  reference check (worst slack >= -tol_N, tol_N = 1e-9 x the load scale + the float64 rounding of
  the preload); a reference-feasible, full-rank problem is OPTIMAL for the library (an
  astronomically large reference value, > 1e9 x the load scale, may instead get any non-OPTIMAL
  status, never a wrong finite number); RANK_DEFICIENT only when the scale-free rank test says
  rank < r; values agree to 1e-6 of max(value, load scale);
* near-singular supports: the references solve the problem twice, with the ambiguous supports
  (condition number of the torque-scaled support in (1e8, 1e13]) dropped and kept; the library's
  value must lie between the two;
* certify / is_robust: they accept the library's own optimum with no hand scaling; outside a band
  of tol_N around the boundary their verdict is the reference's; a rejection's witness (w, sigma)
  reproduces a cone violation when f0 + Delta f_sigma(w) is recomputed here;
* finite kappa is never harder than kappa = inf; values and verdicts are invariant under a change
  of length unit (m, mm, um); float32 preloads certify in float64;
* the bound's point set equals the reference's (both directions); stiffness solutions for random
  stiffnesses in the box lie in the convex hull of the finite-kappa points;
* closure, Ferrari-Canny epsilon and cone conversions match qhull / pycddlib;
* meaningless input raises ValueError.

Sizes: ``make test`` runs a cheap profile (a few draws of a few fixed configurations: every new
static configuration costs a JAX compile); the ``slow`` tests draw from the full menu, a moderate
number with ``CI=true``, and ``RG_DIFF_EXAMPLES=N`` sets the total number of draws of the slow
tests (e.g. 10000). ``RG_DIFF_LOG=path`` makes the slow tests collect every disagreement into a
JSON-lines file instead of stopping at the first.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import zlib

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import reference as ref
import robustgrasp as rg
from _process import release_compiled_programs

# ============================================================================== profiles
_BIG = int(os.environ.get("RG_DIFF_EXAMPLES", "0") or 0)
_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
_LOG = os.environ.get("RG_DIFF_LOG")

_COMMON = dict(
    derandomize=True,
    deadline=None,
    database=None,
    phases=(Phase.explicit, Phase.generate),  # no shrinking: a JAX compile per shrink step
    suppress_health_check=list(HealthCheck),
    print_blob=False,
)

# slow families and their shares of RG_DIFF_EXAMPLES (and of the CI size)
_SHARES = dict(preload=0.40, certify=0.15, bound=0.12, batch=0.08, units=0.07, float32=0.06,
               closure=0.08, cones=0.04)
_CI_TOTAL = 20


def _slow_examples(family: str) -> int:
    total = _BIG if _BIG else (_CI_TOTAL if _CI else 600)
    return max(2, int(round(total * _SHARES[family])))


def _cheap(n):
    return settings(**(_COMMON | dict(max_examples=n)))


def _slow(family):
    return settings(**(_COMMON | dict(max_examples=_slow_examples(family))))


# ============================================================================== cases
S2 = 1 / math.sqrt(2)
T4 = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / math.sqrt(3)
KAPPAS = (math.inf, 1.0, 10.0, 1e3, 1e6, 1e8)


def _tri():
    ang = np.deg2rad([90.0, 210.0, 330.0])
    return np.stack([np.cos(ang), np.sin(ang)], 1)


@dataclasses.dataclass
class Case:
    """One drawn problem, with everything needed to rebuild it (and print a reproducer)."""

    dim: int
    model: str
    points: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    W: tuple  # ("box", lo, hi) | ("vertices", V) | ("ellipsoid", c, M)
    kappa: float = math.inf
    objective: str = "sum"
    cone: str = "exact"
    facets: int = 8
    torsion: np.ndarray | None = None
    tangents: np.ndarray | None = None
    label: str = ""
    dtype: str = "float64"  # dtype of the arrays handed to the constructors

    @property
    def k(self) -> int:
        return self.points.shape[0]

    # ---------------------------------------------------------------- library objects
    def contacts(self) -> rg.Contacts:
        p = self.points.astype(self.dtype)
        n = self.normals.astype(self.dtype)
        mu = self.mu.astype(self.dtype)
        if self.dim == 2:
            return rg.Contacts.planar(p, n, mu=mu, model=self.model)
        kw = {}
        if self.model == "soft":
            kw["torsion"] = self.torsion.astype(self.dtype)
        if self.tangents is not None:
            kw["tangents"] = self.tangents.astype(self.dtype)
        return rg.Contacts.spatial(p, n, mu=mu, model=self.model, **kw)

    def wrenches(self) -> rg.WrenchSet:
        kind = self.W[0]
        if kind == "box":
            return rg.WrenchSet.box(self.W[1], self.W[2])
        if kind == "vertices":
            return rg.WrenchSet.from_vertices(self.W[1])
        return rg.WrenchSet.ellipsoid(self.W[1], self.W[2])

    def problem(self, kappa=None, cone=None, contacts=None) -> ref.Problem:
        c = self.contacts() if contacts is None else contacts
        return ref.Problem(
            ref.Grasp.from_contacts(c), ref.Wrenches.from_wrenchset(self.wrenches()),
            self.kappa if kappa is None else kappa,
            "exact" if self.dim == 2 else (self.cone if cone is None else cone), self.facets)

    @property
    def opts(self) -> dict:
        o = dict(stiffness_ratio=self.kappa, objective=self.objective)
        if self.dim == 3:
            o.update(cone=self.cone, facets=self.facets)
        return o

    # ---------------------------------------------------------------- reproducer
    def repro(self) -> str:
        def a(x):
            return f"np.array({np.asarray(x, float).tolist()!r})"

        if self.dim == 2:
            c = (f"c = rg.Contacts.planar({a(self.points)}, {a(self.normals)}, mu={a(self.mu)}"
                 f", model={self.model!r})")
        else:
            extra = f", torsion={a(self.torsion)}" if self.model == "soft" else ""
            if self.tangents is not None:
                extra += f", tangents={a(self.tangents)}"
            c = (f"c = rg.Contacts.spatial({a(self.points)}, {a(self.normals)}, mu={a(self.mu)}"
                 f", model={self.model!r}{extra})")
        if self.dtype != "float64":
            c += f"  # arrays cast to {self.dtype} first"
        kind = self.W[0]
        if kind == "box":
            w = f"W = rg.WrenchSet.box({a(self.W[1])}, {a(self.W[2])})"
        elif kind == "vertices":
            w = f"W = rg.WrenchSet.from_vertices({a(self.W[1])})"
        else:
            w = f"W = rg.WrenchSet.ellipsoid({a(self.W[1])}, {a(self.W[2])})"
        return f"[{self.label}]\n{c}\n{w}\nopts = {self.opts!r}"

    def scaled_units(self, s: float) -> Case:
        """The same problem with lengths multiplied by s (torques by s, forces unchanged)."""
        def wscale(x):
            x = np.array(x, float)
            x[..., ref.torque_rows(x.shape[-1])] *= s
            return x

        kind = self.W[0]
        if kind == "box":
            W = ("box", wscale(self.W[1]), wscale(self.W[2]))
        elif kind == "vertices":
            W = ("vertices", wscale(self.W[1]))
        else:
            d = wscale(np.ones(len(self.W[1])))
            W = ("ellipsoid", wscale(self.W[1]), d[:, None] * self.W[2] * d[None, :])
        tor = None if self.torsion is None else self.torsion * s
        return dataclasses.replace(self, points=self.points * s, W=W, torsion=tor,
                                   label=f"{self.label} x{s:g}")


# ------------------------------------------------------------------------------ geometry draws
def _mu_draw(rng, k, mode):
    if mode == "scalar":
        return np.full(k, rng.choice([0.3, 0.5, 1.0, 2.0]))
    mu = rng.uniform(0.05, 2.0, k)
    if mode == "with_zero":
        mu[rng.integers(k)] = 0.0
    elif mode == "all_zero":
        mu[:] = 0.0
    elif mode == "two":
        mu[rng.integers(k)] = 2.0
    return mu


def _planar_geometry(rng, kind, k):
    if kind == "triangle":
        p = _tri()
        return p, -p
    if kind == "regular":
        ang = 2 * np.pi * np.arange(k) / k + rng.uniform(0, 2 * np.pi)
        p = np.stack([np.cos(ang), np.sin(ang)], 1)
        return p, -p
    if kind == "two_finger":
        return np.array([[1.0, -1.0], [1.0, 1.0]]), np.array([[-S2, S2], [-S2, -S2]])
    if kind == "collinear":
        x = np.sort(rng.uniform(-1, 1, k))
        p = np.stack([x, np.zeros(k)], 1)
        n = np.stack([rng.normal(0, 0.3, k), rng.choice([-1.0, 1.0], k)], 1)
        return p, n
    # random (and the base of "repeated"): contacts on an ellipse, normals near the inward radius
    kk = k - 1 if kind == "repeated" else k
    ang = np.sort(rng.uniform(0, 2 * np.pi, kk))
    b = rng.uniform(0.4, 1.0)
    p = np.stack([np.cos(ang), b * np.sin(ang)], 1)
    n = -p / np.linalg.norm(p, axis=1, keepdims=True) + rng.uniform(0, 0.5) * rng.normal(
        size=(kk, 2))
    if kind == "repeated":
        j = rng.integers(kk)
        p, n = np.vstack([p, p[j]]), np.vstack([n, n[j]])
    return p, n


def _spatial_geometry(rng, kind, k):
    if kind == "tetra":
        return T4.copy(), -T4.copy()
    if kind == "tetra_repeated":
        P = np.vstack([T4[:3], T4[:1]])
        return P, -P
    if kind == "octa":
        P = np.vstack([np.eye(3), -np.eye(3)])[:k]
        return P, -P
    kk = k - 1 if kind == "repeated" else k
    u = rng.normal(size=(kk, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ax = rng.uniform(0.5, 1.0, 3)
    p = u * ax
    n = -u + rng.uniform(0, 0.4) * rng.normal(size=(kk, 3))
    if kind == "repeated":
        j = rng.integers(kk)
        p, n = np.vstack([p, p[j]]), np.vstack([n, n[j]])
    return p, n


def _nudge(rng, p, size):
    if size == 0:
        return p
    p = p.copy()
    d = rng.normal(size=p.shape[1])
    p[0] += size * d / np.linalg.norm(d)
    return p


def _wrench_draw(rng, dim, kind, ell, F):
    r = 3 if dim == 2 else 6
    tq = np.ones(r)
    tq[ref.torque_rows(r)] = ell * rng.uniform(0.02, 0.3)
    lo = -F * rng.uniform(0.2, 1.0, r) * tq
    hi = F * rng.uniform(0.2, 1.0, r) * tq
    if kind == "box":
        return ("box", lo, hi)
    if kind == "vertices":  # as many points as the box has vertices: one compiled LP for both
        m = 8 if dim == 2 else 64
        return ("vertices", lo + rng.uniform(size=(m, r)) * (hi - lo))
    Q, _ = np.linalg.qr(rng.normal(size=(r, r)))
    T = F * tq  # rotate in force / (torque / ell) coordinates, then restore the units
    M = T[:, None] * ((Q * rng.uniform(0.2, 1.0, r) ** 2) @ Q.T) * T[None, :]
    M = 0.5 * (M + M.T)
    return ("ellipsoid", 0.2 * (lo + hi), M)


def _draw_case(data, menu) -> Case:
    """A case from a menu of static configurations (each a dict of fixed choices)."""
    cfg = dict(data.draw(st.sampled_from(menu), label="config"))
    seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
    rng = np.random.default_rng(seed)
    dim, model, k, kind = cfg["dim"], cfg.get("model", "point"), cfg["k"], cfg["kind"]
    mu = _mu_draw(rng, k, cfg.get("mu", "random"))
    scale = cfg.get("scale", 1.0)
    nudge = cfg.get("nudge", 0.0)
    if dim == 2:
        p, n = _planar_geometry(rng, kind, k)
    else:
        p, n = _spatial_geometry(rng, kind, k)
    p = _nudge(rng, p, nudge) * scale
    tor = None
    if model == "soft":
        tor = scale * rng.uniform(0.0, 0.1, k)
    tangents = None
    if dim == 3 and cfg.get("tangents", kind.startswith("tetra")):
        tangents = np.cross(n, rng.normal(size=(k, 3)))
    W = _wrench_draw(rng, dim, cfg.get("W", "box"), scale, cfg.get("F", 1.0))
    label = f"{kind} k={k} {model} seed={seed}" + (f" nudge={nudge:g}" if nudge else "")
    return Case(dim, model, p, n, mu, W, cfg.get("kappa", math.inf), cfg.get("objective", "sum"),
                cfg.get("cone", "exact"), cfg.get("facets", 8), tor, tangents, label,
                cfg.get("dtype", "float64"))


def _full_menu():
    """Every configuration the slow tests draw from."""
    menu = []
    for k in (2, 3, 4, 5, 6):
        for kind in ("random", "random", "repeated", "collinear", "regular"):
            if kind == "repeated" and k < 3:
                continue
            for W in ("box", "vertices", "ellipsoid"):
                for kappa in KAPPAS:
                    if kappa == 1.0 and kind != "random":
                        continue
                    menu.append(dict(dim=2, k=k, kind=kind, W=W, kappa=kappa,
                                     objective=("sum", "max")[(k + len(menu)) % 2],
                                     mu=("random", "with_zero", "scalar", "two")[len(menu) % 4],
                                     scale=(1.0, 0.05, 1e-3, 1e3)[len(menu) % 4]))
    for nudge in (0.0, 1e-9, 1e-8, 1e-7, 1e-6):
        for kappa in (math.inf, 10.0, 1e8):
            for obj in ("sum", "max"):
                menu.append(dict(dim=2, k=3, kind="triangle", nudge=nudge, kappa=kappa,
                                 objective=obj, mu="scalar"))
    menu.append(dict(dim=2, k=3, kind="triangle", mu="with_zero", objective="max"))
    menu.append(dict(dim=2, k=2, kind="two_finger", mu="scalar", objective="max"))
    menu.append(dict(dim=2, k=4, kind="random", model="frictionless", W="box"))
    menu.append(dict(dim=2, k=5, kind="random", model="frictionless", W="vertices", kappa=10.0))
    for k, model in ((2, "point"), (3, "point"), (4, "point"), (5, "point"), (2, "soft"),
                     (3, "soft"), (4, "soft")):
        for cone in ("exact", "pyramid"):
            for kappa in (math.inf, 10.0, 1e6):
                D = k * (4 if model == "soft" else 3)
                if not math.isinf(kappa) and D > 12:
                    continue
                if k == 5 and cone == "exact":
                    continue
                menu.append(dict(dim=3, k=k, kind=("random", "repeated")[len(menu) % 2 and k > 2],
                                 model=model, cone=cone, kappa=kappa, W=("box", "vertices",
                                 "ellipsoid")[len(menu) % 3], facets=(8, 5, 4)[len(menu) % 3],
                                 mu=("random", "with_zero", "scalar")[len(menu) % 3]))
    for cone in ("exact", "pyramid"):
        menu.append(dict(dim=3, k=4, kind="tetra", cone=cone, kappa=10.0, mu="scalar"))
        menu.append(dict(dim=3, k=4, kind="tetra", cone=cone, mu="scalar", nudge=1e-7))
        menu.append(dict(dim=3, k=4, kind="tetra_repeated", cone=cone, mu="scalar"))
    menu.append(dict(dim=3, k=6, kind="octa", model="frictionless"))
    menu.append(dict(dim=3, k=6, kind="random", cone="pyramid", W="vertices", facets=4))
    return menu


FULL_MENU = _full_menu()


# ============================================================================== library calls
@dataclasses.dataclass
class LibAnswer:
    status: int | None
    value: float
    feasible: bool
    forces: np.ndarray | None
    error: str | None = None

    def text(self):
        if self.error:
            return f"raised {self.error}"
        st_ = rg.PreloadStatus(self.status).name if self.status is not None else "?"
        return f"{st_} value={self.value!r} feasible={self.feasible}"


def _answer(res, i=None) -> LibAnswer:
    take = (lambda x: np.asarray(x)) if i is None else (lambda x: np.asarray(x)[i])
    f = take(res.forces).astype(np.float64)
    return LibAnswer(int(take(res.status)), float(take(res.value)), bool(take(res.feasible)),
                     f)


def lib_min_preload(case: Case, **over) -> LibAnswer:
    opts = case.opts | over
    try:
        return _answer(rg.min_preload(case.contacts(), case.wrenches(), **opts))
    except ValueError as e:
        return LibAnswer(None, math.nan, False, None, f"ValueError: {e}")


def _refusal_ok(case: Case, path: str, err: str) -> bool:
    """Documented refusals: exact spatial cones need a polytope W (cutting planes) and are not
    batched; vertex enumeration refuses very large LPs."""
    if case.dim == 3 and case.cone == "exact" and case.model != "frictionless":
        if case.W[0] == "ellipsoid" and "ellipsoid" in err:
            return True
        if "batch" in path and "cone" in err:
            return True
    if "vertex" in path and "too large" in err:
        return True
    return False


# ============================================================================== comparisons
class Disagreements(list):
    def add(self, kind, msg):
        self.append((kind, msg))


@dataclasses.dataclass
class RefAnswer:
    prob: ref.Problem
    lo: ref.RefPreload  # ambiguous supports dropped
    hi: ref.RefPreload  # ambiguous supports kept
    S: float  # load scale [N]

    @property
    def ambiguous(self) -> bool:
        return bool(np.any(self.prob.maps.ambiguous))


def reference_answer(case: Case, kappa=None, cone=None, contacts=None) -> RefAnswer:
    prob = case.problem(kappa, cone, contacts)
    lo = ref.min_preload(prob, case.objective, "good")
    hi = ref.min_preload(prob, case.objective, "all") if np.any(prob.maps.ambiguous) else lo
    return RefAnswer(prob, lo, hi, prob.load_scale("good"))


ASTRONOMICAL = 1e9  # x the load scale
TOO_LARGE_RATIO = 1e6  # max |f0| / load scale above which certify may refuse (round-off)


def _ambiguous_rtol(R: RefAnswer) -> float:
    """Relative accuracy of values decided by near-singular (ambiguous) supports: their maps are
    float64-accurate to ~c eps (c the condition number; 2e-4 at c = 1e12); 0 if there are none."""
    if not R.ambiguous:
        return 0.0
    return 1e3 * ref.EPS * float(np.max(R.prob.maps.cond, initial=1.0))


def compare_preload(case: Case, path: str, lib: LibAnswer, R: RefAnswer, out: Disagreements,
                    vtol=1e-6):
    """The feasibility / value / status contract for one library answer."""
    PS = rg.PreloadStatus
    head = f"{path}: library {lib.text()}; reference lo={R.lo.status} {R.lo.value!r}" + (
        f", hi={R.hi.status} {R.hi.value!r}" if R.ambiguous else "") + f"; load scale {R.S:.3g}"
    if lib.error:
        if not _refusal_ok(case, path, lib.error):
            out.add("refused valid input", head)
        return
    if R.lo.status == "failed" or R.hi.status == "failed":
        return  # the reference could not decide: nothing to compare
    rank = R.prob.rank
    if lib.feasible:
        if rank == "deficient":
            out.add("feasible on a rank-deficient grasp", head)
            return
        if R.lo.status != "optimal":
            out.add("feasible but the reference is infeasible", head)
        f = lib.forces
        if f is None or not np.all(np.isfinite(f)):
            out.add("feasible with non-finite forces", head)
            return
        chk = ref.worst_slack(R.prob, f, "good")
        tol = ref.tolerance_newtons(R.prob, f)
        if chk.slack < -tol or chk.residual > 1e-9:
            out.add("forces fail the reference check",
                    f"{head}; worst slack {chk.slack:.3g} N (tol {tol:.2g}) at {chk.where}, "
                    f"equilibrium residual {chk.residual:.2g}")
        obj = float(np.sum(f[R.prob.grasp.ni]) if case.objective == "sum"
                    else np.max(f[R.prob.grasp.ni]))
        if not math.isclose(obj, lib.value, rel_tol=1e-9, abs_tol=1e-12 * R.S):
            out.add("value is not the objective of the forces", f"{head}; objective {obj!r}")
        if R.hi.status == "optimal":  # hi keeps the near-singular supports: their round-off
            if lib.value > R.hi.value + max(vtol, _ambiguous_rtol(R)) * max(abs(R.hi.value), R.S):
                out.add("value above the reference optimum", head)
        if R.lo.status == "optimal":
            if lib.value < R.lo.value - vtol * max(abs(R.lo.value), R.S):
                out.add("value below the reference optimum", head)
        if lib.status != PS.OPTIMAL:
            out.add("feasible but not OPTIMAL", head)
        return
    # not feasible
    if lib.status == PS.RANK_DEFICIENT and rank == "full":
        out.add("RANK_DEFICIENT on a full-rank grasp", head)
        return
    if rank != "full":
        return
    if R.hi.status == "optimal":
        if R.hi.value > ASTRONOMICAL * R.S and lib.status != PS.OPTIMAL:
            return  # astronomically large: a special status is an acceptable answer
        out.add(f"reference feasible, library {PS(lib.status).name}", head)


def check_certificate(case: Case, f0, kappa, out: Disagreements, what: str,
                      must_accept=False, prob=None):
    """certify's verdict on f0 against the reference check (module docstring)."""
    c, W = case.contacts(), case.wrenches()
    prob = prob or case.problem(kappa, cone="exact")
    try:
        cert = rg.certify(c, f0, W, stiffness_ratio=kappa)
    except ValueError as e:
        out.add("certify refused a preload", f"{what}: {e}")
        return None
    return _verdict(case, prob, f0, cert.robust, "certify", what, out, must_accept, cert)


def _bands(case, prob, f0):
    tol = ref.tolerance_newtons(prob, f0)
    band_lo = band_hi = tol
    if case.dim == 3 and case.W[0] == "ellipsoid" and case.model != "frictionless":
        # documented: with an ellipsoid, exact spatial cones are checked through the inscribed
        # 64-facet pyramid, conservative by (1 - cos(pi/64)) mu f_n
        fn = np.abs(f0[prob.grasp.ni]).max() + prob.load_scale("all")
        band_hi += (1 - math.cos(math.pi / 64)) * float(np.max(prob.grasp.mu)) * fn
    return band_lo, band_hi


def _verdict(case, prob, f0, robust, who, what, out, must_accept, cert=None):
    f0 = np.asarray(f0, np.float64)
    res = ref.equilibrium_residual(prob, f0)
    fp = ref.project_equilibrium(prob, f0) if res <= 1e-4 else f0
    good = ref.worst_slack(prob, fp, "good")
    allc = ref.worst_slack(prob, fp, "all") if np.any(prob.maps.ambiguous) else good
    band_lo, band_hi = _bands(case, prob, fp)
    head = (f"{who}({what}): robust={robust}; reference worst slack {good.slack:.4g} N "
            f"(with ambiguous supports {allc.slack:.4g}) at {good.where}, equilibrium residual "
            f"{res:.2g}, band [-{band_lo:.2g}, {band_hi:.2g}] N")
    if prob.rank == "deficient":
        # rank-deficient G-bar: no bound, no stiffness solution, no witness to ask for; robust
        # only if W lies in range(G-bar) and the preload is in its cones
        if robust and good.slack < -band_lo:
            out.add(f"{who} accepts a rank-deficient grasp that cannot resist W", head)
        return robust
    if robust:
        if res > 1e-4:
            out.add(f"{who} accepts a non-equilibrium preload", head)
        elif good.slack < -band_lo:
            out.add(f"{who} accepts a preload that slips", head)
        return robust
    # rejected
    if cert is not None and getattr(cert, "unresolved", False):
        # a documented refusal: the bound points' own float64 round-off (condition number of a
        # near-singular support x eps x |A| |w|) straddles the tolerance; accepted only when the
        # reference's round-off is that large too (it cannot resolve the verdict either), over
        # every support it keeps, the ambiguous ones included (the certificate keeps those)
        if ref.map_error(prob, "all") > 1e-9 * prob.load_scale("good"):
            return robust
        out.add(f"{who} refuses as unresolvable a preload that is not", head)
        return robust
    if cert is not None and cert.too_large:
        # a documented refusal: forces so large against the load that float64 round-off
        # (a few eps x max |f|) exceeds the force tolerance (1e-8 x the load scale), i.e.
        # max |f| beyond ~1e7 x the load scale; accepted only when that is true here
        if np.max(np.abs(fp)) > TOO_LARGE_RATIO * prob.load_scale("all"):
            return robust
        out.add(f"{who} refuses as too large a preload that is not", head)
        return robust
    # certify and is_robust refuse a preload whose residual ||G-hat f0|| / ||f0|| exceeds their
    # stated equilibrium tolerance sqrt(eps) (documented): such a rejection is not an error
    Gs = prob.G * ref.torque_scale(prob.grasp.r, prob.ell)[:, None]
    unbalanced = res * np.linalg.norm(Gs, 2) > 0.5 * math.sqrt(ref.EPS)
    if res <= 1e-6 and not unbalanced and allc.slack > band_hi:
        out.add(f"{who} rejects a robust preload" + (" (the library's own optimum)"
                                                    if must_accept else ""), head)
    elif (must_accept and res <= 1e-6 and not unbalanced and allc.slack >= -band_lo
          and good.slack >= -band_lo):
        if not (case.dim == 3 and case.W[0] == "ellipsoid"):
            out.add(f"{who} rejects the library's own optimum", head)
    if cert is not None and res <= 1e-6 and good.slack < -10 * band_lo:
        _check_witness(prob, fp, cert, head, out)
    return robust


def _check_witness(prob, f0, cert, head, out):
    kappa = prob.kappa
    if cert.witness_w is None or cert.witness_sigma is None:
        out.add("certify rejects without a witness", head)
        return
    w, sig = np.asarray(cert.witness_w, float), np.asarray(cert.witness_sigma, float)
    problems = []
    if not ref.in_wrench_set(prob.W, w):
        problems.append(f"w = {w.tolist()} is not in W")
    if not np.all(sig > 0):
        problems.append("sigma has non-positive entries")
    elif not math.isinf(kappa) and sig.max() / sig.min() > kappa * (1 + 1e-9):
        problems.append(f"sigma ratio {sig.max() / sig.min():.3g} > kappa")
    else:
        s = ref.witness_slack(prob, f0, w, sig)
        if s >= 0:
            problems.append(f"recomputed witness slack {s:.3g} >= 0 (no violation)")
    if problems:
        out.add("certify's witness does not reproduce a violation", f"{head}; " + "; ".join(
            problems))


def check_margin(case, prob, f0, kappa, out, what, must_accept=False):
    c, W = case.contacts(), case.wrenches()
    kw = dict(stiffness_ratio=kappa)
    if case.dim == 3:
        kw.update(cone=prob.cone, facets=case.facets)
    try:
        ok = bool(rg.is_robust(c, np.asarray(f0), W, **kw))
    except ValueError as e:
        out.add("is_robust refused a preload", f"{what}: {e}")
        return
    _verdict(case, prob, f0, ok, "is_robust", what, out, must_accept)


def report(out: Disagreements, case: Case, extra=""):
    if not out:
        return
    lines = [f"{len(out)} disagreement(s):"] + [f"  - {k}: {m}" for k, m in out]
    msg = "\n".join(lines) + "\nreproducer:\n" + case.repro() + (("\n" + extra) if extra else "")
    if _LOG:
        with open(_LOG, "a") as fh:
            for k, m in out:
                fh.write(json.dumps(dict(kind=k, message=m, case=case.repro())) + "\n")
        _COLLECTED.append(msg)
        return
    raise AssertionError(msg)


_COLLECTED: list = []
# RG_DIFF_BUDGET=seconds: each slow family stops *checking* once it has used its share of it
# (the draws after that are counted as skipped; the log's summary line says how many were checked)
_BUDGET = float(os.environ.get("RG_DIFF_BUDGET", "0") or 0)
_COUNT = {"checked": 0, "skipped": 0, "t0": time.time(), "share": 1.0}


def _release_compiled_programs(every: int = 25, limit: int = 20000) -> None:
    """Every ``every`` draws, drop JAX's jit caches past ``limit`` memory maps: draws of new
    shapes compile new programs (~75 maps per ``min_preload`` shape), and a 10^4-draw run would
    otherwise reach ``vm.max_map_count`` after ~20 minutes (see ``tests/_process.py``)."""
    if (_COUNT["checked"] + _COUNT["skipped"]) % every == 0:
        release_compiled_programs(limit)


def _over_budget(data) -> bool:
    """Count a draw; once the family's budget is spent, end every further draw at once.

    The example is marked as an *overrun* (hypothesis's "the data ran out"): a skip or an early
    return would end a draw that makes fewer choices than the earlier ones, which hypothesis
    reports as inconsistent data generation (FlakyStrategyDefinition); overruns are ignored by
    that check, and the engine stops by itself after a few hundred of them per valid example.
    """
    _release_compiled_programs()
    if _BUDGET and time.time() - _COUNT["t0"] > _BUDGET * _COUNT["share"]:
        _COUNT["skipped"] += 1
        data.conjecture_data.mark_overrun()  # raises hypothesis's StopTest
    _COUNT["checked"] += 1
    return False


@pytest.fixture(autouse=True)
def _collect_mode(request):
    n0, c0, s0 = len(_COLLECTED), _COUNT["checked"], _COUNT["skipped"]
    t0 = time.time()
    fam = [f for f in _SHARES if f in request.node.name.replace("min_preload_all_paths", "preload")
           .replace("verdicts", "certify").replace("enumeration", "bound")
           .replace("synthesis_kernel", "batch").replace("unit_invariance", "units")
           .replace("epsilon", "closure").replace("pycddlib", "cones")]
    _COUNT["t0"], _COUNT["share"] = t0, (_SHARES[fam[-1]] if fam else 1.0)
    yield
    if _LOG:
        with open(_LOG, "a") as fh:
            fh.write(json.dumps(dict(summary=request.node.name, checked=_COUNT["checked"] - c0,
                                     skipped=_COUNT["skipped"] - s0, seconds=time.time() - t0,
                                     disagreeing_draws=len(_COLLECTED) - n0)) + "\n")
    if _LOG and len(_COLLECTED) > n0:
        pytest.fail(f"{len(_COLLECTED) - n0} draw(s) with disagreements in {time.time() - t0:.0f}"
                    f" s (logged to {_LOG}); first:\n{_COLLECTED[n0]}")


# ============================================================================== the checks
def run_preload_paths(case: Case, methods=("auto",), with_margin=True):
    """min_preload through the given methods vs the reference; certify / is_robust on the
    library's own optimum; for finite kappa, never harder than kappa = inf."""
    out = Disagreements()
    R = reference_answer(case)
    ans = {}
    for m in methods:
        ans[m] = lib_min_preload(case, method=m)
        compare_preload(case, f"min_preload(method={m!r})", ans[m], R, out)
    cert_prob = case.problem(cone="exact")
    for m, a in ans.items():
        if a.feasible and a.forces is not None and np.all(np.isfinite(a.forces)):
            chk = ref.worst_slack(R.prob, a.forces, "good")
            if chk.slack >= -ref.tolerance_newtons(R.prob, a.forces):
                check_certificate(case, a.forces, case.kappa, out, f"min_preload {m} optimum",
                                  must_accept=True, prob=cert_prob)
                if with_margin:
                    check_margin(case, R.prob, a.forces, case.kappa, out,
                                 f"min_preload {m} optimum", must_accept=True)
            break
    if not math.isinf(case.kappa) and R.prob.rank == "full":
        Rinf = reference_answer(case, kappa=math.inf)
        a = ans[methods[0]]
        if Rinf.lo.status == "optimal" and Rinf.lo.value < ASTRONOMICAL * Rinf.S and not a.error:
            head = (f"kappa={case.kappa:g}: library {a.text()}; reference kappa=inf optimum "
                    f"{Rinf.lo.value!r}")
            if not a.feasible:
                out.add("finite kappa harder than kappa = inf (infeasible)", head)
            elif a.value > Rinf.lo.value + 1e-6 * max(Rinf.lo.value, Rinf.S):
                out.add("finite kappa harder than kappa = inf (larger value)", head)
            check_certificate(case, Rinf.lo.forces, case.kappa, out,
                              "reference kappa=inf optimum at finite kappa")
    return out, R, ans


def _alt_method(case: Case, data) -> tuple:
    """"auto" and, on a share of the draws, the other method too (each is a compile)."""
    alt = data.draw(st.sampled_from(["vertex", "ipm", None, None]), label="method")
    return ("auto",) if alt is None else ("auto", alt)


# ---------------------------------------------------------------------- preload: cheap profile
CHEAP_PRELOAD = [
    dict(dim=2, k=3, kind="random", W="box", mu="random"),
    dict(dim=2, k=4, kind="random", W="vertices", objective="max", mu="with_zero"),
]


@_cheap(4)
@given(st.data())
def test_min_preload_matches_reference_cheap(data):
    # k = 4 with a mu = 0 contact and the max objective has > 6000 LP bases: "auto" is the
    # interior point there, vertex enumeration elsewhere
    case = _draw_case(data, CHEAP_PRELOAD)
    out, _, _ = run_preload_paths(case, ("auto",))
    report(out, case)


CHEAP_SPATIAL = [dict(dim=3, k=3, kind="random", cone="exact", W="box", mu="scalar")]


@_cheap(1)
@given(st.data())
def test_spatial_min_preload_matches_reference_cheap(data):
    case = _draw_case(data, CHEAP_SPATIAL)
    out, _, _ = run_preload_paths(case, with_margin=False)
    report(out, case)


@pytest.mark.slow
@_slow("preload")
@given(st.data())
def test_min_preload_all_paths(data):
    if _over_budget(data):
        return
    case = _draw_case(data, FULL_MENU)
    obj = data.draw(st.sampled_from(["sum", "max"]), label="objective")
    case = dataclasses.replace(case, objective=obj)
    margin = data.draw(st.sampled_from([True, False, False]), label="is_robust too")
    out, _, _ = run_preload_paths(case, _alt_method(case, data), with_margin=margin)
    report(out, case)


# ---------------------------------------------------------------------- certify verdicts
def _candidates(case: Case, R: RefAnswer, rng):
    """Preloads to judge: the reference optimum scaled, perturbed, pushed off equilibrium, and
    huge multiples of an interior preload (e.g. of a grasp with a mu = 0 contact)."""
    out = []
    G = R.prob.G
    if R.lo.status == "optimal" and R.lo.value < ASTRONOMICAL * R.S:
        f = R.lo.forces
        out += [("ref optimum x 0.98", 0.98 * f), ("ref optimum x 1.02", 1.02 * f),
                ("ref optimum x 3", 3 * f)]
        off = G.T @ rng.normal(size=G.shape[0])  # in range(G^T): no part in ker G
        off *= 0.3 * np.linalg.norm(f) / np.linalg.norm(off)
        out.append(("ref optimum + off-equilibrium 0.3|f|", f + off))
    try:
        fc = rg.force_closure(case.contacts())
        f = np.asarray(fc.preload, float)
        if np.all(np.isfinite(f)) and np.linalg.norm(f) > 0:
            f = f / np.abs(f).max()
            out += [("closure preload x load", R.S * f), ("closure preload x 1e3 load",
                                                          1e3 * R.S * f),
                    ("closure preload x 1e12 load", 1e12 * R.S * f)]
    except ValueError:
        pass
    return out


def run_certify(case: Case, with_margin=True):
    out = Disagreements()
    R = reference_answer(case, cone="exact")
    rng = np.random.default_rng(zlib.crc32(case.label.encode()))  # stable across processes
    for what, f in _candidates(case, R, rng):
        check_certificate(case, f, case.kappa, out, what, prob=R.prob)
        if with_margin:
            check_margin(case, R.prob, f, case.kappa, out, what)
    return out


CHEAP_CERTIFY = [
    dict(dim=2, k=3, kind="triangle", mu="with_zero", W="box"),
    dict(dim=2, k=4, kind="random", W="box", mu="random", kappa=10.0),
]


@_cheap(5)
@given(st.data())
def test_certify_verdicts_cheap(data):
    case = _draw_case(data, CHEAP_CERTIFY)
    report(run_certify(case), case)


@pytest.mark.slow
@_slow("certify")
@given(st.data())
def test_certify_verdicts(data):
    if _over_budget(data):
        return
    case = _draw_case(data, [m for m in FULL_MENU if m.get("kappa", math.inf) != 1e8])
    report(run_certify(case), case)


# ---------------------------------------------------------------------- the bound itself
# one compiled bound per shape (eager, each call would dispatch its ~100 small ops one by one)
_bound_jit = jax.jit(rg.polyhedral_bound, static_argnames=("stiffness_ratio", "tol"))


def run_bound(case: Case, rng):
    out = Disagreements()
    c = case.contacts()
    prob = case.problem()
    G = prob.G
    G_lib = np.asarray(rg.grasp_matrix(c), float)
    scale = np.abs(G).max()
    if not np.allclose(G_lib, G, rtol=0, atol=1e-12 * scale):
        out.add("grasp_matrix differs from the cross products",
                f"max |diff| {np.abs(G_lib - G).max():.3g}")
    r = G.shape[0]
    w = rng.normal(size=r) * ref.torque_scale(r, 1.0 / prob.ell)  # torques ~ ell
    try:
        B = _bound_jit(G, w, stiffness_ratio=case.kappa)
    except ValueError as e:
        if prob.rank != "deficient":
            out.add("polyhedral_bound refused a valid grasp", str(e))
        return out
    pts = np.asarray(B.points, float)
    valid = np.asarray(B.valid, bool)
    keys = [tuple(int(x) for x in s) for s in np.asarray(B.supports)]
    mp = prob.maps
    refpts = {key: A @ w for key, A in zip(mp.keys, mp.A)}
    cond = dict(zip(mp.keys, mp.cond))
    good = {key for key, g in zip(mp.keys, mp.good) if g}
    big = float(max([np.abs(x).max() for key, x in refpts.items() if key in good] + [1.0]))
    tol_set = 1e-7 * big  # points agree to 1e-7 of the largest well-conditioned bound point
    for n, key in enumerate(keys):
        if key not in refpts:  # singular for the reference
            if valid[n] and np.abs(pts[n]).max() < 1e6 * big:
                out.add("bound keeps a singular support with a moderate point",
                        f"support {key}: {pts[n].tolist()}")
            continue
        y = refpts[key]
        tol = 1e3 * ref.EPS * cond[key] * np.abs(y).max() + tol_set
        if key in good and not valid[n]:
            out.add("bound drops a well-conditioned support",
                    f"support {key} (condition {cond[key]:.3g}), point {y.tolist()}")
        elif valid[n] and np.abs(pts[n] - y).max() > tol:
            out.add("bound point differs from the basic / corner solution",
                    f"support {key}: library {pts[n].tolist()} reference {y.tolist()}")
    if not math.isinf(case.kappa) and prob.rank == "full":
        # random stiffnesses in the box: their stiffness solutions lie in conv of the points
        P = pts[valid]
        for _ in range(3):
            sig = np.exp(rng.uniform(0, math.log(case.kappa), G.shape[1]))
            x = ref.stiffness_solution(G, w, sig)
            # to the accuracy the points themselves are checked to (at kappa = 1e8 the corner
            # solutions carry ~1e-9 relative round-off; a missing corner is off by ~big)
            if P.shape[0] == 0 or not ref.in_hull(P, x, tol_set):
                out.add("a stiffness solution outside the hull of the finite-kappa points",
                        f"sigma {sig.tolist()}, Delta f {x.tolist()}")
                break
    return out


CHEAP_BOUND = [dict(dim=2, k=3, kind="triangle", nudge=1e-9, mu="scalar"),
               dict(dim=2, k=3, kind="random", kappa=10.0)]


@_cheap(4)
@given(st.data())
def test_polyhedral_bound_matches_enumeration_cheap(data):
    case = _draw_case(data, CHEAP_BOUND)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31), label="w"))
    report(run_bound(case, rng), case)


@pytest.mark.slow
@_slow("bound")
@given(st.data())
def test_polyhedral_bound_matches_enumeration(data):
    if _over_budget(data):
        return
    case = _draw_case(data, [m for m in FULL_MENU if m["dim"] == 2 or m["k"] <= 4])
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31), label="w"))
    report(run_bound(case, rng), case)


# ---------------------------------------------------------------------- batched paths
def run_batch(cases: list[Case], shape_params=None):
    """min_preload_batch on a batch of same-configuration grasps vs the reference per grasp."""
    out = Disagreements()
    cs = [c.contacts() for c in cases]
    batch = jax.tree.map(lambda *x: np.stack([np.asarray(y) for y in x]), *cs)
    c0 = cases[0]
    opts = dict(stiffness_ratio=c0.kappa, objective=c0.objective)
    if c0.dim == 3:
        opts.update(cone=c0.cone, facets=c0.facets)
    try:
        res = rg.min_preload_batch(batch, c0.wrenches(), **opts)
    except ValueError as e:
        for i, case in enumerate(cases):
            compare_preload(case, "batch", LibAnswer(None, math.nan, False, None,
                                                     f"ValueError: {e}"),
                            reference_answer(case), out)
        return out
    for i, case in enumerate(cases):
        compare_preload(case, f"min_preload_batch[{i}]", _answer(res, i),
                        reference_answer(case), out)
    return out


def _draw_batch(data, menu):
    case = _draw_case(data, menu)
    cfg_seed = data.draw(st.integers(0, 2**31), label="batch seed")
    rng = np.random.default_rng(cfg_seed)
    cases = [case]
    for j in range(2):  # two more grasps of the same configuration, mu re-drawn
        p, n = ((_planar_geometry if case.dim == 2 else _spatial_geometry)(
            rng, case.label.split()[0], case.k))
        scale = np.abs(case.points).max() / max(np.abs(p).max(), 1e-300)
        mu = case.mu[rng.permutation(case.k)]
        cases.append(dataclasses.replace(case, points=p * scale, normals=n, mu=mu,
                                         label=case.label + f" batch[{j + 1}]"))
    return cases


@_cheap(2)
@given(st.data())
def test_min_preload_batch_cheap(data):
    cases = _draw_batch(data, [dict(dim=2, k=3, kind="random", W="box", mu="random")])
    out = run_batch(cases)
    report(out, cases[0], "\n".join(c.repro() for c in cases[1:]))


@pytest.mark.slow
@_slow("batch")
@given(st.data())
def test_min_preload_batch(data):
    if _over_budget(data):
        return
    menu = [m for m in FULL_MENU if m.get("model", "point") != "soft" and (
        m["dim"] == 2 or m.get("cone") == "pyramid") and m["kind"] not in (
        "triangle", "two_finger", "tetra", "tetra_repeated", "octa")]
    cases = _draw_batch(data, menu)
    out = run_batch(cases)
    report(out, cases[0], "\n".join(c.repro() for c in cases[1:]))


# the synthesis kernel, jitted as synthesis uses it (mu is static: it decides the LP's rows)
_grasp_preload_jit = jax.jit(rg.grasp_preload, static_argnames=("mu", "objective"))
_required_preload_jit = jax.jit(rg.required_preload, static_argnames=("mu", "objective"))


def run_shape_kernel(data, shapes, mus, objectives, with_required):
    """grasp_preload / required_preload on a shape's contacts vs the reference."""
    a, ratio = data.draw(st.sampled_from(shapes), label="shape (a, b/a)")
    mu = data.draw(st.sampled_from(mus), label="mu")
    objective = data.draw(st.sampled_from(objectives), label="objective")
    k = 3
    seed = data.draw(st.integers(0, 2**31), label="seed")
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(0, 1, k))
    shape = rg.shapes.Ellipse(a, a * ratio)
    W = _wrench_draw(rng, 2, "box", a, 1.0)
    Wl = rg.WrenchSet.box(W[1], W[2])
    c = shape.contacts(np.asarray(s), mu)
    case = Case(2, "point", np.asarray(c.points, float), np.asarray(c.normals, float),
                np.full(k, mu), W, objective=objective,
                label=f"Ellipse({a}, {a * ratio}) s={s.tolist()} objective={objective}")
    out = Disagreements()
    res = _grasp_preload_jit(np.asarray(s), shape, Wl, mu=mu, objective=objective)
    R = reference_answer(case, contacts=c)
    compare_preload(case, "grasp_preload", _answer(res), R, out)
    if with_required:
        req = float(_required_preload_jit(np.asarray(s), shape, Wl, mu=mu, objective=objective))
        if bool(res.feasible) != math.isfinite(req) or (
                math.isfinite(req) and not math.isclose(req, float(res.value), rel_tol=1e-12)):
            out.add("required_preload differs from grasp_preload",
                    f"required {req!r}, grasp_preload {float(res.value)!r}")
    return out, case


@_cheap(2)
@given(st.data())
def test_synthesis_kernel_matches_reference_cheap(data):
    out, case = run_shape_kernel(data, [(0.05, 0.6)], [0.8], ["max"], False)
    report(out, case)


@pytest.mark.slow
@_slow("batch")
@given(st.data())
def test_synthesis_kernel_matches_reference(data):
    if _over_budget(data):
        return
    out, case = run_shape_kernel(data, [(0.05, 0.6), (1.0, 0.5)], [0.3, 0.8, 1.5],
                                 ["max", "sum"], True)
    report(out, case)


# ---------------------------------------------------------------------- units
def run_units(case: Case):
    out = Disagreements()
    base = lib_min_preload(case)
    Rb = reference_answer(case)
    compare_preload(case, "m", base, Rb, out)
    for s in (1e3, 1e6):
        cs = case.scaled_units(s)
        a = lib_min_preload(cs)
        R = reference_answer(cs)
        compare_preload(cs, f"units x{s:g}", a, R, out)
        if Rb.lo.status == R.lo.status == "optimal" and not math.isclose(
                Rb.lo.value, R.lo.value, rel_tol=1e-6, abs_tol=1e-9 * Rb.S):
            out.add("REFERENCE not unit invariant", f"{Rb.lo.value!r} vs {R.lo.value!r}")
        # values agree to 1e-6, or to the round-off of the worst support the LP may use when
        # some support is near-singular (condition c: c eps relative, e.g. 2e-4 at c = 1e12)
        rel_u = max(1e-6, _ambiguous_rtol(Rb))
        if base.feasible != a.feasible or (base.feasible and not math.isclose(
                base.value, a.value, rel_tol=rel_u, abs_tol=1e-9 * Rb.S)):
            out.add("units change the answer", f"m: {base.text()}; x{s:g}: {a.text()}")
        if base.feasible and a.feasible:  # verdicts in the other unit on the converted preload
            try:
                cert = rg.certify(cs.contacts(), base.forces, cs.wrenches(),
                                  stiffness_ratio=case.kappa)
            except ValueError as e:
                out.add("certify refused a preload", str(e))
                continue
            _verdict(cs, cs.problem(cone="exact"), base.forces, cert.robust, "certify",
                     f"the metre optimum in units x{s:g}", out, False, cert)
    return out


CHEAP_UNITS = [dict(dim=2, k=3, kind="triangle", mu="scalar", scale=0.05)]


@_cheap(3)
@given(st.data())
def test_unit_invariance_cheap(data):
    case = _draw_case(data, CHEAP_UNITS)
    report(run_units(case), case)


@pytest.mark.slow
@_slow("units")
@given(st.data())
def test_unit_invariance(data):
    if _over_budget(data):
        return
    menu = [m for m in FULL_MENU if m["dim"] == 2 or (m["k"] <= 4 and m.get("cone") != "exact")]
    case = _draw_case(data, menu)
    report(run_units(case), case)


# ---------------------------------------------------------------------- float32
def run_float32(case: Case, x64_arrays: bool):
    """float32 inputs: either float32 arrays handed to an x64 session, or the whole computation
    in float32. A feasible float32 preload must certify in float64 once scaled by its own
    stated ``safety_factor`` (the raw float32 optimum lies on the robust set's boundary in
    float32 arithmetic, as documented), and pass the reference check after projection onto
    ker G."""
    out = Disagreements()
    c32 = dataclasses.replace(case, dtype="float32", label=case.label + " float32")
    prev = jax.config.jax_enable_x64
    try:
        if not x64_arrays:
            jax.config.update("jax_enable_x64", False)
        contacts, W = c32.contacts(), c32.wrenches()
        sfac = 1.0
        try:
            res32 = rg.min_preload(contacts, W, **c32.opts)
            a = _answer(res32)
            sfac = float(np.asarray(res32.safety_factor))
        except ValueError as e:
            a = LibAnswer(None, math.nan, False, None, f"ValueError: {e}")
    finally:
        jax.config.update("jax_enable_x64", prev)
    # the reference sees the inputs the library saw (float32-rounded), in float64
    prob = ref.Problem(ref.Grasp.from_contacts(contacts), ref.Wrenches.from_wrenchset(W),
                       case.kappa, "exact" if case.dim == 2 else case.cone, case.facets,
                       cond_good=ref.COND_GOOD_32)
    lo = ref.min_preload(prob, case.objective, "good")
    hi = ref.min_preload(prob, case.objective, "all") if np.any(prob.maps.ambiguous) else lo
    R = RefAnswer(prob, lo, hi, prob.load_scale("good"))
    if a.error:
        out.add("refused valid float32 input", a.error)
        return out, c32
    if a.feasible:
        f = sfac * a.forces  # what the library offers as a float64-certifiable preload
        res = ref.equilibrium_residual(R.prob, f)
        fp = ref.project_equilibrium(R.prob, f)
        chk = ref.worst_slack(R.prob, fp, "good")
        tol = ref.tolerance_newtons(R.prob, fp)
        head = f"float32: library {a.text()}, reference {R.lo.status} {R.lo.value!r}"
        if chk.slack < -tol:
            out.add("float32 preload x its safety_factor fails the float64 reference check",
                    f"{head}; safety_factor {sfac!r}; worst slack {chk.slack:.3g} N "
                    f"(tol {tol:.2g}), residual {res:.2g}")
        cert = rg.certify(contacts, f, W, stiffness_ratio=case.kappa)
        if not cert.robust and chk.slack >= -tol:
            out.add("float32 preload x its safety_factor not certified in float64",
                    f"{head}; safety_factor {sfac!r}, certificate margin {cert.margin:.3g}")
        if R.hi.status == "optimal" and a.value > R.hi.value * 1.01 + 1e-6 * R.S:
            out.add("float32 value far above the float64 optimum", head)
    elif R.prob.rank == "full" and R.hi.status == "optimal" and not R.ambiguous and (
            float(np.max(R.prob.maps.cond)) < 1e3 and R.hi.value < 1e4 * R.S):
        out.add("float32: well-conditioned feasible problem not solved",
                f"library {a.text()}, reference {R.hi.value!r}")
    return out, c32


CHEAP_F32 = [dict(dim=2, k=3, kind="random", W="box", mu="random")]


@_cheap(3)
@given(st.data())
def test_float32_certifies_in_float64_cheap(data):
    case = _draw_case(data, CHEAP_F32)
    out, c32 = run_float32(case, x64_arrays=False)
    report(out, c32)


@pytest.mark.slow
@_slow("float32")
@given(st.data())
def test_float32_certifies_in_float64(data):
    if _over_budget(data):
        return
    menu = [m for m in FULL_MENU if m.get("kappa", math.inf) in (math.inf, 10.0) and (
        m["dim"] == 2 or (m["k"] <= 4 and m.get("cone") == "pyramid"))]
    case = _draw_case(data, menu)
    out, c32 = run_float32(case, x64_arrays=data.draw(st.booleans(), label="x64 arrays"))
    report(out, c32)


# ---------------------------------------------------------------------- closure, epsilon
def run_closure(case: Case, length_scale: float, facets: int, linf=True):
    out = Disagreements()
    c = case.contacts()
    g = ref.Grasp.from_contacts(c)
    want = ref.force_closure(g, facets)
    fc = rg.force_closure(c, n_facets=facets)
    if want != "ambiguous" and bool(fc.closed) != (want == "closed"):
        out.add("force_closure differs from the positive-span test",
                f"library closed={fc.closed} margin={fc.margin:.3g}; reference {want}, "
                f"eps_L1={ref.epsilon_l1(g, facets, ref.char_length(g)):.3g}")
    norms = ["l1"]
    if linf and (case.dim == 2 or (case.k <= 3 and facets <= 8) or (case.k <= 4 and facets <= 4)):
        norms.append("linf")
    for norm in norms:
        e_lib = rg.epsilon_metric(c, norm, n_facets=facets, length_scale=length_scale)
        e_ref = (ref.epsilon_l1 if norm == "l1" else ref.epsilon_linf)(g, facets, length_scale)
        # abs_tol: the library gives 0 for a primitive wrench set of numerical rank < r
        # (relative tolerance 1e-9); a reference epsilon of a few 1e-9 is that degenerate case
        if not math.isclose(e_lib, e_ref, rel_tol=1e-6, abs_tol=1e-8):
            out.add(f"epsilon_metric({norm!r}) differs from the brute-force hull",
                    f"library {e_lib!r}, reference {e_ref!r} (length_scale {length_scale}, "
                    f"facets {facets})")
    return out


CLOSURE_MENU = [m for m in FULL_MENU if m["k"] <= (6 if m["dim"] == 2 else 4)]


@_cheap(3)
@given(st.data())
def test_closure_and_epsilon_cheap(data):
    case = _draw_case(data, [dict(dim=2, k=3, kind="random", mu="with_zero"),
                             dict(dim=3, k=3, kind="random", mu="random")])
    L = data.draw(st.sampled_from([1.0, 0.25]), label="length_scale")
    report(run_closure(case, L, 5 if case.dim == 3 else 8), case, f"length_scale={L}")


@pytest.mark.slow
@_slow("closure")
@given(st.data())
def test_closure_and_epsilon(data):
    if _over_budget(data):
        return
    case = _draw_case(data, CLOSURE_MENU)
    L = data.draw(st.sampled_from([1.0, 0.25, 4.0]), label="length_scale")
    facets = data.draw(st.sampled_from([4, 5, 8]), label="facets")
    report(run_closure(case, L, facets), case, f"length_scale={L}, n_facets={facets}")


# ---------------------------------------------------------------------- cones vs pycddlib
def _unit_rows(X):
    m = np.max(np.abs(X), axis=1, keepdims=True)
    X = X / np.where(m > 0, m, 1.0)
    return X / np.linalg.norm(X, axis=1, keepdims=True)


def _unique_rows(U, tol):
    """The rows of U with each cluster of rows closer than tol to an earlier one dropped."""
    keep = []
    for i in range(U.shape[0]):
        if all(np.linalg.norm(U[i] - U[j]) > tol for j in keep):
            keep.append(i)
    return U[keep]


def _same_directions(A, B, tol=1e-7):
    """The library's directions A equal the reference's B as sets of unit vectors (to tol).

    pycddlib's floating-point double description can list one extreme ray (or facet) twice, a
    few 1e-8 apart, when facets are nearly parallel: the reference's directions are merged at
    the comparison tolerance first (the library's are not: a duplicate there fails)."""
    A, B = _unit_rows(A), _unit_rows(B)
    B = _unique_rows(B, tol)
    if A.shape[0] != B.shape[0]:
        return False
    return all(np.min(np.linalg.norm(B - a, axis=1)) <= tol for a in A)


def run_cones(rng, n, m, kind, log_scale):
    V = rng.normal(size=(m, n))
    if kind == "lineality":
        V = np.vstack([V, -V[:1]])
    elif kind == "flat":
        V[:, -1] = V[:, :-1] @ rng.normal(size=n - 1)  # in a hyperplane
    elif kind == "halfspace":
        V = np.vstack([V[: n - 1], -V[: n - 1], V[n - 1: n]])
    # per-generator scales (pos is invariant under them) and one global scale (overflow)
    scales = 10.0 ** rng.uniform(-3, 3, V.shape[0]) * 10.0 ** log_scale
    return check_cone(V * scales[:, None])


def check_cone(Vs):
    """cones.pos(Vs) and its face form against pycddlib (on the generators' unit rows)."""
    out = Disagreements()
    n = Vs.shape[1]
    text = f"edges = np.array({Vs.tolist()!r})"
    try:
        C = rg.cones.pos(Vs)
        faces, lin = C.faces, C.lineality
    except ValueError as e:
        out.add("cones.pos refused a generic cone", f"{e}\n{text}")
        return out, text
    except (ArithmeticError, RuntimeWarning) as e:  # overflow warnings are errors in pytest
        out.add("cones.pos overflowed", f"{type(e).__name__}: {e}\n{text}")
        return out, text
    ineq, eq = ref.cdd_faces(_unit_rows(Vs))
    n_lin = n - np.linalg.matrix_rank(np.vstack([ineq, eq]), tol=1e-9) if len(
        ineq) + len(eq) else n
    n_span = n - (np.linalg.matrix_rank(eq, tol=1e-9) if len(eq) else 0)
    if lin.shape[0] != n_lin or C.span.shape[0] != n_span:
        out.add("cone structure differs from pycddlib",
                f"library span {C.span.shape[0]} lineality {lin.shape[0]}; cdd span {n_span} "
                f"lineality {n_lin}; kind {C.kind.name}\n{text}")
        return out, text
    # cdd's facet normals, made unique: projected onto span(C) (equalities removed)
    if len(ineq):
        P = C.span.T @ C.span
        fac = ineq @ P
        fac = fac[np.linalg.norm(fac, axis=1) > 1e-9]
        lib_fac = faces[: faces.shape[0] - (0 if n_span == n else n - n_span + 1)]
        if not _same_directions(lib_fac, fac):
            out.add("cone facets differ from pycddlib",
                    f"library {lib_fac.shape[0]} facets, cdd {fac.shape[0]}\n{text}")
    # and back: the face form's extreme rays against cdd's generators of the H-representation
    try:
        D = rg.cones.Cone.from_faces(faces)
        r_lib = D.rays
    except (ValueError, ArithmeticError, RuntimeWarning) as e:
        out.add("Cone.from_faces refused the library's own faces", f"{e}\n{text}")
        return out, text
    R, L = ref.cdd_edges(faces)
    if L.shape[0] != D.lineality.shape[0]:
        out.add("face-form lineality differs from pycddlib", text)
    elif R.shape[0]:
        Q = np.eye(n) - (D.lineality.T @ D.lineality if D.lineality.size else 0)
        Rq = R @ Q
        Rq = Rq[np.linalg.norm(Rq, axis=1) > 1e-9]
        if not _same_directions(r_lib, Rq):
            out.add("face-form rays differ from pycddlib", text)
    if C.is_whole_space != rg.cones.positively_spans(Vs):
        out.add("is_whole_space and positively_spans disagree", text)
    return out, text


def _cone_draw(data):
    n = data.draw(st.integers(2, 5), label="n")
    m = data.draw(st.integers(n, n + 6), label="m")
    kind = data.draw(st.sampled_from(["generic", "lineality", "flat", "halfspace"]), label="kind")
    log_scale = data.draw(st.sampled_from([0.0, 0.0, 150.0, -150.0, 200.0, -200.0]),
                          label="log10 global scale")
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31), label="seed"))
    return rng, n, m, kind, log_scale


@_cheap(6)
@given(st.data())
def test_cones_match_pycddlib_cheap(data):
    out, text = run_cones(*_cone_draw(data))
    if out:
        raise AssertionError("\n".join(f"{k}: {m}" for k, m in out))


@pytest.mark.slow
@_slow("cones")
@given(st.data())
def test_cones_match_pycddlib(data):
    if _over_budget(data):
        return
    out, text = run_cones(*_cone_draw(data))
    if out:
        msg = "\n".join(f"{k}: {m}" for k, m in out)
        if _LOG:
            with open(_LOG, "a") as fh:
                for k, m in out:
                    fh.write(json.dumps(dict(kind=k, message=m, case="cones")) + "\n")
            _COLLECTED.append(msg)
            return
        raise AssertionError(msg)


# ============================================================================== targeted
# The degenerate grasps and the reproducers of known failure classes, as plain tests.
W3 = ("box", np.array([-1, -1, -0.2]), np.array([1, 1, 0.2]))
W6 = ("box", -np.r_[0.5, 0.5, 0.5, 0.05, 0.05, 0.05], np.r_[0.5, 0.5, 0.5, 0.05, 0.05, 0.05])


def _planar(p, n, mu, W=W3, **kw):
    p, n = np.asarray(p, float), np.asarray(n, float)
    return Case(2, kw.pop("model", "point"), p, n, np.broadcast_to(np.asarray(mu, float),
                                                                   (len(p),)).copy(), W, **kw)


def _spatial(p, n, mu, W=W6, **kw):
    p, n = np.asarray(p, float), np.asarray(n, float)
    return Case(3, kw.pop("model", "point"), p, n, np.broadcast_to(np.asarray(mu, float),
                                                                   (len(p),)).copy(), W, **kw)


TARGETED = {
    "mu0_contact_interior_point": _planar(
        [[.4, -.7], [-.7, -.1], [-.3, -.7], [0, -.6]], [[-.4, .1], [1, 0], [.5, -.1], [1.4, .5]],
        [1.4, 1.5, 1.2, 0], objective="max", label="mu = 0 contact, IPM"),
    "finite_kappa_two_fingers": _planar([[1.0001, 0], [-1, 0]], [[-1, 0], [1, 0]], 0.5,
                                        kappa=10.0, label="finite kappa, two fingers"),
    "ipm_k5_max": _planar(
        [[-.9, -.4], [-.4, .4], [-.1, -.9], [1, .8], [.8, -.5]],
        [[1.1, .3], [.7, .9], [.5, .9], [-2.2, -.5], [-2.2, -.5]], [1.8, .5, 1.5, .2, 1],
        W=("box", np.array([-1, -.3, -.6]), np.array([.5, .9, .1])), objective="max",
        label="IPM k = 5 max"),
    "triangle_kappa_1e7": _planar(_tri(), -_tri(), 0.5, kappa=1e7, label="triangle kappa 1e7"),
    "triangle_mm": _planar(_tri() * 0.05, -_tri(), 0.5, W=("box", np.array([-1, -1, -0.01]),
                                                          np.array([1, 1, 0.01])),
                           label="5 cm triangle in metres").scaled_units(1e3),
    "triangle_m": _planar(_tri() * 0.05, -_tri(), 0.5, W=("box", np.array([-1, -1, -0.01]),
                                                         np.array([1, 1, 0.01])),
                          label="5 cm triangle in metres"),
    "tetra_exact_kappa10": _spatial(T4, -T4, 0.5, kappa=10.0, label="T4 exact kappa 10"),
    "tetra_pyramid_kappa10": _spatial(T4, -T4, 0.5, kappa=10.0, cone="pyramid",
                                      label="T4 pyramid kappa 10"),
    "tetra_repeated_exact": _spatial(
        np.vstack([T4[:3], T4[:1]]), -np.vstack([T4[:3], T4[:1]]), 0.5,
        tangents=np.cross(-np.vstack([T4[:3], T4[:1]]), [[0.3, 0.2, 1.0]] * 4),
        label="T4 with a repeated contact, exact"),
    "tetra_soft_exact": _spatial(T4, -T4, 0.5, model="soft", torsion=np.full(4, 0.05),
                                 label="T4 soft fingers, exact"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TARGETED))
def test_targeted_min_preload(name):
    case = TARGETED[name]
    out, _, _ = run_preload_paths(case, ("auto",), with_margin=case.dim == 2)
    report(out, case)


def test_targeted_huge_preload_with_frictionless_contact_is_not_certified():
    """1e12 x an interior preload of a grasp whose third contact has mu = 0, under tangential
    load: that contact slips by newtons whatever the preload; certify and is_robust must say no."""
    case = _planar(_tri(), -_tri(), [0.5, 0.5, 0.0], label="triangle, mu3 = 0")
    out = Disagreements()
    R = reference_answer(case)
    f = 1e12 * np.array([0, 1, 0, 1, 0, 1.0])
    check_certificate(case, f, math.inf, out, "1e12 [0,1,0,1,0,1]", prob=R.prob)
    check_margin(case, R.prob, f, math.inf, out, "1e12 [0,1,0,1,0,1]")
    report(out, case)


def test_targeted_certify_near_singular_triangle():
    """Example 3's triangle with one contact moved by 1e-7: a support has condition number
    ~1e8, the bound points reach 4e7 N for a 1 N load, and their float64 round-off (~1 N) is
    larger than the certificate's tolerance. Found by the 10^4-draw run: certify and is_robust
    accepted a closure preload that the reference says slips by 0.29 N. certify must now refuse
    it as unresolved (or decide it where the round-off allows), never accept it."""
    p = np.array([[-2.4139694932029165e-08, 0.9999999029573541],
                  [-0.8660254037844386, -0.5000000000000001],
                  [0.8660254037844384, -0.5000000000000004]])
    n = np.array([[-6.123233995736766e-17, -1.0], [0.8660254037844386, 0.5000000000000001],
                  [-0.8660254037844384, 0.5000000000000004]])
    W = ("box", np.array([-0.36849324021431695, -0.42917129785414876, -0.21441292771154757]),
         np.array([0.2533452394171465, 0.8479779538554129, 0.12769245315908767]))
    case = _planar(p, n, 2.0, W=W, objective="max", label="triangle nudged by 1e-7")
    report(run_certify(case), case)
    cert = rg.certify(case.contacts(), rg.min_preload(case.contacts(), case.wrenches()).forces,
                      case.wrenches())
    assert not cert.robust and cert.unresolved and cert.witness_w is None
    assert "cannot resolve" in cert.message


def test_targeted_units_near_singular_triangle():
    """Example 3's triangle nudged 1e-9 (support condition ~1e12, preloads 1.6e12 N for a 1 N
    load): the metre, mm and um answers agree to that support's float64 round-off, and the
    certificate's 'unresolved' refusal is accepted because the reference cannot resolve it either
    (found by a 10^4-draw run: the checks had used 1e-6 and the well-conditioned maps only)."""
    P = np.array([[-9.99969198793319e-10, 0.9999999999921592],
                  [-0.8660254037844386, -0.5000000000000001],
                  [0.8660254037844384, -0.5000000000000004]])
    lo = np.array([-0.5893795596843754, -0.8871627835596765, -0.0676499622749589])
    hi = np.array([0.39060372379139063, 0.7836520032208467, 0.1687430787657571])
    N = np.array([[-6.123233995736766e-17, -1.0], [0.8660254037844386, 0.5000000000000001],
                  [-0.8660254037844384, 0.5000000000000004]])
    case = Case(dim=2, model="point", points=P, normals=N,
                mu=np.full(3, 0.5), W=("box", lo, hi), objective="sum", label="nudged triangle")
    report(run_units(case), case)


@pytest.mark.slow  # ~70 s: 3 units x (8008 supports, library + HiGHS reference)
def test_targeted_units_soft_fingers_reference_is_scale_free():
    """Soft fingers (k = 4, D = 16): the reference classified supports on G-bar with the torque
    rows divided by the characteristic length but the torsional-moment columns (0, n) left in
    N m, so its condition numbers moved with the unit (max kept 7e4 in m, 1e8 in um) and in um it
    dropped the support that decides the answer (3.2e4 N instead of 1.24e6 N). The library's
    answer is the same in m, mm and um, and so is the reference's now."""
    P = np.array([[0.3904024808249683, 0.5835801882388455, -0.503500046582415],
                  [0.026757047393282198, -0.02583145305932692, 0.8456894629355396],
                  [0.13004617692121787, -0.4177250472184793, 0.7493077864876438],
                  [-0.5412411483068382, 0.35256189104602836, -0.4786864024882063]])
    N = np.array([[-0.256982603755071, -0.6689795585582469, 0.46333079327587967],
                  [0.052745954153777634, 0.20777399127948792, -1.2314043873634894],
                  [-0.10280854889881634, 0.491214263133143, -1.4469280353155645],
                  [0.8375620162634283, -0.464006087472003, 0.155635792541656]])
    mu = [1.9186122400503929, 1.2996199789427667, 1.4175943879066482, 1.6786873768546593]
    tor = np.array([0.002162460441377734, 0.05188093262169074, 0.08629288534712364,
                    0.04800269560214049])
    W = ("box", np.array([-0.46334373656696637, -0.40008309300580464, -0.7374052090172529,
                          -0.05962551503332108, -0.06097357471208337, -0.12560120688917578]),
         np.array([0.6324814881323519, 0.24354521882844465, 0.8719946514576922,
                   0.13274114361480407, 0.11116346526495091, 0.14846107819510057]))
    case = _spatial(P, N, mu, W=W, model="soft", torsion=tor, objective="sum", cone="pyramid",
                    label="soft k=4 units")
    report(run_units(case), case)


@pytest.mark.slow
def test_targeted_certify_unbalanced_huge_preload_is_a_documented_refusal():
    """A tetrahedral grasp nudged 1e-7 and a closure preload scaled to 1e3 x the load: its
    equilibrium residual (2e-8 relative, ~4e-8 on G-hat) exceeds certify's stated sqrt(eps), so
    the rejection is documented, not an error (found by a 10^4-draw run)."""
    P = T4.copy()
    P[0] = [0.5773502374209175, 0.5773503233495627, 0.5773501913600017]
    tangents = np.array([
        [-0.8916860151571405, 0.060104657862041874, 0.8315813572950986],
        [0.17331068776121566, -0.7771719765012359, 0.9504826642624516],
        [0.07369691803191879, -1.1647629309211618, -1.2384598489530807],
        [-0.05241770003316583, -0.26817624776457355, -0.32059394779773936]])
    lo = np.array([-0.6851944011373657, -0.7583660635540246, -0.6206322700851579,
                   -0.13887648557545898, -0.09736242055792056, -0.036619516249059514])
    hi = np.array([0.8812674653382071, 0.714310853429097, 0.6277747051736822,
                   0.04054597663979184, 0.03304902456271615, 0.04976658240641678])
    case = Case(dim=3, model="point", points=P, normals=-T4, mu=np.full(4, 0.5),
                W=("box", lo, hi), objective="sum", cone="pyramid", tangents=tangents,
                label="tetra k=4 point seed=345 nudge=1e-07")
    report(run_certify(case), case)


def test_targeted_certify_rank_deficient_frictionless_octahedron():
    """Six frictionless contacts on the axes with normals through the origin: no torque can be
    resisted, G-bar has rank 3 < 6. certify used to raise numpy's LinAlgError (its projection
    onto ker G-bar solved a singular system); it now says 'rank deficient', not robust."""
    P = np.vstack([np.eye(3), -np.eye(3)])
    case = _spatial(P, -P, 0.5, model="frictionless", label="octahedron, frictionless")
    report(run_certify(case), case)
    cert = rg.certify(case.contacts(), np.ones(6), case.wrenches())
    assert not cert.robust and "rank deficient" in cert.message


def test_targeted_non_equilibrium_preload_is_not_robust():
    """A 'preload' that is not an equilibrium (G f0 != 0) is never robust."""
    case = _planar(_tri(), -_tri(), 0.5, label="triangle")
    R = reference_answer(case)
    f = R.lo.forces + np.array([0, 100, 0, 100, 0, 0.0])
    out = Disagreements()
    check_certificate(case, f, math.inf, out, "optimum + [0,100,0,100,0,0]", prob=R.prob)
    check_margin(case, R.prob, f, math.inf, out, "optimum + [0,100,0,100,0,0]")
    report(out, case)


@pytest.mark.slow
def test_targeted_cutting_planes_converge_on_random_spatial_grasps():
    """Exact Coulomb cones, k = 4: the cutting planes must converge (not stop after a fixed
    number of rounds) and return forces that certify as returned."""
    out = Disagreements()
    bad = []
    for seed in range(4):
        rng = np.random.default_rng(1000 + seed)
        p, n = _spatial_geometry(rng, "random", 4)
        case = _spatial(p, n, rng.uniform(0.3, 1.2, 4), label=f"spatial k=4 seed {1000 + seed}")
        o, _, _ = run_preload_paths(case, with_margin=False)
        if o:
            bad.append(case.repro())
            out.extend(o)
    if out:
        raise AssertionError("\n".join(f"{k}: {m}" for k, m in out) + "\n" + "\n".join(bad))


@pytest.mark.parametrize("L", [0.25, 4.0])
def test_targeted_planar_epsilon_length_scale(L):
    """Torques divided by the length scale, forces untouched: epsilon(p, L) = epsilon(p / L, 1)."""
    case = _planar(_tri(), -_tri(), 0.5, label="triangle")
    out = run_closure(case, L, 8)
    report(out, case, f"length_scale={L}")


@pytest.mark.slow  # ~50 s: two 6-D hulls of 2237 and 6561 points
def test_targeted_soft_linf_epsilon_where_the_reference_hull_joggles():
    # soft fingers with torsion ~1e-3: the Minkowski sum's 6561 points are nearly flat along the
    # torsions, qhull joggles them, and the joggled nearest facet sat 1.4e-6 (relative) above the
    # exact minimum of the support function; the reference now refines on that function
    P = np.array([[0.20201553482206563, 0.8378034121169541, 0.1400614881018487],
                  [-0.6104696904775515, -0.6106951299852408, 0.009703663174967255],
                  [-0.03747542511971204, -0.5163364138810181, 0.5366894077395216],
                  [0.47317748551230493, 0.7234777240305741, -0.08465843480579381]])
    N = np.array([[-0.190998737851642, -1.1696389658696273, -0.5693310210705845],
                  [0.8713816226890078, 0.9961529448749569, -0.3724799886177288],
                  [0.5488413746824858, 0.36351977809946723, -1.0508873949527757],
                  [-0.9625976447892303, -1.0986459795444254, 0.3978593706453971]])
    mu = [0.41807948130392736, 1.8818242395488536, 0.7799535516901078, 0.2948268829336397]
    torsion = np.array([0.001770833225559254, 0.0012936382558379812, 0.08902013065294632,
                        0.0012451698088094322])
    case = _spatial(P, N, mu, model="soft", torsion=torsion, label="soft k=4, joggled hull")
    out = run_closure(case, 1.0, 4)
    report(out, case, "facets=4")


def test_targeted_cone_whose_reference_lists_a_ray_twice():
    # a pointed cone in R^5 (7 generators ~1e-150, three nearly parallel facets): pycddlib's
    # float double description returned one extreme ray twice (1.9e-8 apart) from the library's
    # 14 facets, and 7 rays from the same facets in another order; the library's 7 are right
    E = np.array([
        [-2.054355348108609e-151, 5.034204398697781e-152, 2.0724146374990746e-151,
         6.181946152298172e-152, -5.339182271583797e-152],
        [-3.0978611467666497e-153, -2.121816701142832e-152, 3.2191263503861488e-152,
         4.518326857891145e-153, 7.990605645233013e-153],
        [3.637160216149793e-152, -7.54640191140235e-152, 1.708319002948221e-152,
         -4.168372192588217e-152, -1.0128565594474673e-151],
        [1.1102500139479407e-150, 2.4602090292101612e-151, 1.5813926956272331e-150,
         -4.265673297476176e-151, 1.2973088491662396e-150],
        [3.414596031688473e-148, -1.2367815574440897e-148, 9.453233996722052e-149,
         -5.965278281773634e-148, 5.617497952426057e-148],
        [2.8432798306274168e-152, 4.892923933061307e-153, 5.220510384983892e-152,
         2.4889194617144074e-152, -1.3866280689872176e-152],
        [1.955719237060719e-148, -8.684703816207925e-149, 2.7287060783825327e-149,
         1.1457725099132548e-148, -1.4415486461131873e-148]])
    out, text = check_cone(E)
    assert not out, "\n".join(f"{k}: {m}" for k, m in out)
    assert rg.cones.pos(E).kind.n_edges == 7


def test_targeted_spatial_epsilon_pyramid_convention():
    """Spatial pyramid edges on the Coulomb cone at 2 pi (j + 1/2) / p, facets at 2 pi j / p."""
    case = _spatial(T4, -T4, 0.5, tangents=np.cross(-T4, [[0.3, 0.2, 1.0]] * 4), label="T4")
    out = run_closure(case, 1.0, 4, linf=False)
    report(out, case, "n_facets=4")


def test_targeted_bound_rank_deficient_three_contacts_at_one_point():
    """Three contacts at one point: G-bar has rank 2 < 3. The bound must either refuse or return
    the basic solutions of the rank-2 problem; never an empty set presented as valid."""
    G = ref.grasp_matrix(ref.Grasp(2, "point", np.zeros((3, 2)) + [1.0, 0.0],
                                   np.array([[-1.0, 0], [-1, 0.2], [-1, -0.2]]),
                                   np.full(3, 0.5), np.zeros(3)))
    w = np.array([0.3, -0.2, 0.0])  # in the range of G (no torque about the contact point)
    assert np.linalg.matrix_rank(G) == 2
    with pytest.raises(ValueError, match="rank"):  # eager: refused, naming the rank
        rg.polyhedral_bound(G, w)
    # under jit nothing can be refused: the documented answer is no valid point and the
    # rank_deficient flag set, never valid points of a wrong bound
    B = _bound_jit(G, w)
    assert bool(B.rank_deficient) and not bool(np.any(B.valid))


# ============================================================================== bad input
def _bad_inputs():
    tri = _tri()
    c = rg.Contacts.planar(tri, -tri, mu=0.5)
    W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
    G = np.asarray(rg.grasp_matrix(c))
    f = np.array([0, 1, 0, 1, 0, 1.0])
    Gnan = G.copy()
    Gnan[0, 0] = np.nan
    nan, inf = math.nan, math.inf
    cases = {
        "planar NaN point": lambda: rg.Contacts.planar([[nan, 0], [1, 0]], [[1, 0], [-1, 0]]),
        "planar inf normal": lambda: rg.Contacts.planar([[0, 0], [1, 0]], [[inf, 0], [-1, 0]]),
        "planar negative mu": lambda: rg.Contacts.planar(tri, -tri, mu=-0.1),
        "planar NaN mu": lambda: rg.Contacts.planar(tri, -tri, mu=nan),
        "planar wrong shape": lambda: rg.Contacts.planar(tri[:, :1], -tri[:, :1]),
        "spatial NaN normal": lambda: rg.Contacts.spatial(T4, np.where(T4 > 0.5, nan, -T4)),
        "spatial negative torsion": lambda: rg.Contacts.spatial(T4, -T4, model="soft",
                                                                torsion=-1.0),
        "box NaN": lambda: rg.WrenchSet.box([nan, -1, -1], [1, 1, 1]),
        "vertices inf": lambda: rg.WrenchSet.from_vertices([[inf, 0, 0]]),
        "ellipsoid NaN": lambda: rg.WrenchSet.ellipsoid([0, 0, nan], np.eye(3)),
        "W.scale(nan)": lambda: W.scale(nan),
        "W.scale(inf)": lambda: W.scale(inf),
        "W.translate(nan)": lambda: W.translate([nan, 0, 0]),
        "W.translate wrong length": lambda: W.translate([5.0]),
        "min_preload kappa 0.5": lambda: rg.min_preload(c, W, stiffness_ratio=0.5),
        "min_preload kappa NaN": lambda: rg.min_preload(c, W, stiffness_ratio=nan),
        "min_preload kappa -inf": lambda: rg.min_preload(c, W, stiffness_ratio=-inf),
        "min_preload cut_rounds -1": lambda: rg.min_preload(
            rg.Contacts.spatial(T4, -T4), rg.WrenchSet.box(*W6[1:]), cut_rounds=-1),
        "min_preload include_unloaded 'no'": lambda: rg.min_preload(c, W, include_unloaded="no"),
        "min_preload_batch kappa 0": lambda: rg.min_preload_batch(
            jax.tree.map(lambda x: np.asarray(x)[None], c), W, stiffness_ratio=0.0),
        "certify kappa 0.5": lambda: rg.certify(c, f, W, stiffness_ratio=0.5),
        "certify kappa NaN": lambda: rg.certify(c, f, W, stiffness_ratio=nan),
        "certify kappa -inf": lambda: rg.certify(c, f, W, stiffness_ratio=-inf),
        "certify kappa 0": lambda: rg.certify(c, f, W, stiffness_ratio=0.0),
        "certify NaN preload": lambda: rg.certify(c, np.full(6, nan), W),
        "certify wrong shape": lambda: rg.certify(c, f[:4], W),
        "robust_margin NaN preload": lambda: rg.robust_margin(c, np.full(6, nan), W),
        "robust_margin kappa 0.5": lambda: rg.robust_margin(c, f, W, stiffness_ratio=0.5),
        "is_robust NaN preload": lambda: rg.is_robust(c, np.full(6, nan), W),
        "polyhedral_bound NaN in G": lambda: rg.polyhedral_bound(Gnan, np.ones(3)),
        "polyhedral_bound NaN in w": lambda: rg.polyhedral_bound(G, np.array([nan, 0, 0])),
        "polyhedral_bound inf in w": lambda: rg.polyhedral_bound(G, np.array([inf, 0, 0])),
        "polyhedral_bound kappa 0.5": lambda: rg.polyhedral_bound(G, np.ones(3), 0.5),
        "polyhedral_bound kappa NaN": lambda: rg.polyhedral_bound(G, np.ones(3), nan),
        "force_closure tol -1": lambda: rg.force_closure(c, tol=-1.0),
        "force_closure tol NaN": lambda: rg.force_closure(c, tol=nan),
        "epsilon_metric length_scale 0": lambda: rg.epsilon_metric(c, length_scale=0.0),
        "epsilon_metric length_scale NaN": lambda: rg.epsilon_metric(c, length_scale=nan),
        "cones.pos NaN": lambda: rg.cones.pos([[nan, 0], [0, 1]]),
        "grasp_matrix ndarray": lambda: rg.grasp_matrix(np.zeros((3, 2))),
        "required_preload NaN params": lambda: rg.required_preload(
            np.array([0.1, nan, 0.7]), rg.shapes.Ellipse(1.0, 0.5), W, 0.5),
    }
    return cases


BAD = _bad_inputs()


# required_preload is meant to be jitted: called eagerly it dispatches its kernel op by op
# (~40 s here) unless it refuses the input first, so that case runs with the slow tests
_SLOW_BAD = {"required_preload NaN params"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in _SLOW_BAD
                                  else n for n in sorted(BAD)])
def test_meaningless_input_raises_value_error(name):
    try:
        out = BAD[name]()
    except ValueError:
        return
    except Exception as e:  # noqa: BLE001 - the contract is ValueError, say what came instead
        raise AssertionError(f"{name}: raised {type(e).__name__}: {e}") from e
    raise AssertionError(f"{name}: returned {out!r} instead of raising ValueError")


# ============================================================================== references
# The references themselves, on the paper's examples (a reference bug would waste everyone's time)
def test_reference_example3_has_16_distinct_vertices():
    g = ref.Grasp(2, "point", _tri(), -_tri(), np.ones(3), np.zeros(3))
    prob = ref.Problem(g, ref.Wrenches(vertices=np.array([[0.0, 0.0, 1.0]])))
    assert int(prob.maps.good.sum()) == 16 and len(prob.maps.singular) == 4
    P = prob.points()
    assert len(np.unique(np.round(P, 9), axis=0)) == 16
    assert np.abs(P).max() == pytest.approx(2 / math.sqrt(3), rel=1e-12)  # the paper's 1.15 tau/rho
    # a 1e-6 nudge makes a near-singular support genuine: kept, with a vertex of size ~1e6
    g.points = _nudge(np.random.default_rng(0), g.points, 1e-6)
    prob = ref.Problem(g, ref.Wrenches(vertices=np.array([[0.0, 0.0, 1.0]])))
    assert np.abs(prob.points("all")).max() > 1e5


@pytest.mark.parametrize("mu", [1.5, 2.0, 3.0])
def test_reference_example5_exact_minimum(mu):
    g = ref.Grasp(2, "point", np.array([[1.0, -1.0], [1.0, 1.0]]),
                  np.array([[-S2, S2], [-S2, -S2]]), np.full(2, mu), np.zeros(2))
    prob = ref.Problem(g, ref.Wrenches(vertices=np.array([[-1.0, 0.0, 0.0]])))
    r = ref.preload_lp(prob, "max")
    assert r.status == "optimal" and r.value == pytest.approx(S2 * mu / (mu - 1), rel=1e-9)
    assert ref.worst_slack(prob, r.forces).slack >= -1e-9


def test_reference_example4_no_break_preload():
    """(sqrt 2 + rho0 / rho1) f along ker G = (1, 1, -1, 1) keeps every normal force >= 0."""
    rho0, rho1, f = 0.5, math.sqrt(2), 1.0
    g = ref.Grasp(2, "point", np.array([[1.0, -1.0], [1.0, 1.0]]),
                  np.array([[-S2, S2], [-S2, -S2]]), np.full(2, 100.0), np.zeros(2))
    prob = ref.Problem(g, ref.Wrenches(vertices=np.array([[0.0, -f, rho0 * f]])))
    d = np.array([1.0, 1.0, -1.0, 1.0])
    P = prob.points()
    lam = np.max(-P[:, g.ni] / d[g.ni])
    assert lam == pytest.approx(math.sqrt(2) + rho0 / rho1, rel=1e-12)


def test_reference_socp_brackets_pyramids():
    """Exact Coulomb SOCP value lies between the inscribed and circumscribed 64-pyramid LPs."""
    g = ref.Grasp.from_contacts(rg.Contacts.spatial(T4, -T4, mu=0.5))
    lo = -np.r_[0.5, 0.5, 0.5, 0, 0, 0]
    W = ref.Wrenches(vertices=np.asarray(rg.WrenchSet.box(lo, -lo).vertices, float))
    exact = ref.preload_socp(ref.Problem(g, W, cone="exact"))
    inner = ref.preload_lp(ref.Problem(g, W, cone="pyramid", facets=64))
    g.mu = g.mu / math.cos(math.pi / 64)  # the circumscribed pyramid
    outer = ref.preload_lp(ref.Problem(g, W, cone="pyramid", facets=64))
    assert outer.value <= exact.value * (1 + 1e-9) and exact.value <= inner.value * (1 + 1e-9)
    assert inner.value <= exact.value * (1 + 1e-2)


def test_reference_finite_kappa_inside_infinite_kappa_hull():
    """Corner stiffness solutions lie in conv of the basic solutions (P_w), kappa = 10."""
    rng = np.random.default_rng(3)
    p, n = _planar_geometry(rng, "random", 3)
    g = ref.Grasp(2, "point", p, n / np.linalg.norm(n, axis=1, keepdims=True), np.ones(3),
                  np.zeros(3))
    w = np.array([[0.3, -0.5, 0.1]])
    inf = ref.Problem(g, ref.Wrenches(vertices=w)).points()
    fin = ref.Problem(g, ref.Wrenches(vertices=w), kappa=10.0).points()
    assert len(fin) == 2**6 - 1
    assert all(ref.in_hull(inf, x, 1e-9) for x in fin)
