"""Benchmark: exact minimal preloads of spatial grasps, batch-last kernels vs today's path vs HiGHS.

One run, same grasps (contacts from random surface parameters of the shape, mu = 0.5, W = the box
|f| <= 2 N, |tau| <= 0.05 N m, objective = the largest normal preload, float64):

* ``spatial_preload_batch``: the batch-last kernels (robustgrasp._soa_spatial), timed from the
  surface parameters (boundary points, normals, frames, G-bar, bound, LP);
* today's path: ``min_preload_batch`` on the same contacts (vertex enumeration where it fits,
  else the vmapped qpax interior point), or ``jax.vmap(min_preload)`` for exact cones;
* a per-grasp reference loop: numpy bound maps + scipy HiGHS (pyramid LP), cvxpy + Clarabel
  (exact Coulomb cones).

Also the flops per candidate counted from the algorithm and the fraction of the machine's peak.
Exact cones: the value is a feasible preload within the relative gap 1e-6 of the exact minimum
(cut_tol); the reference loop is cvxpy + Clarabel on every bound point.
Run: ``python benchmarks/bench_spatial.py [--quick] [--exact]`` (``--exact``: only the exact-cone
rows, box k = 4 at kappa = inf and kappa = 10); ``--synthesis [--no-designs]``: the synthesis
rows (search scoring on the batch kernel vs the engine's path, warm design time);
``--designs [--baseline PATH] [--cases sphere_inf,box_10] [--rounds N]``: warm certified designs
with default settings and their time split, this tree vs a baseline tree in the same run;
``--exact --baseline PATH [--rounds N] [--grasps B]``: the exact-cone kernel at kappa = inf
(box k = 4, 512 grasps) in this tree vs a baseline tree, alternating fresh processes: rate (wall
and CPU time), compile time, the rounds per grasp, statuses and the largest relative difference
of the values between the trees.
"""

from __future__ import annotations

import itertools
import math
import sys
import time

import numpy as np

MU = 0.5
LO = [-2.0, -2.0, -2.0, -0.05, -0.05, -0.05]
HI = [2.0, 2.0, 2.0, 0.05, 0.05, 0.05]


# ----------------------------------------------------------------------------- reference loop
def _frames(n):
    ref = np.eye(3)[np.argmin(np.abs(n) + np.array([0.0, 1e-9, 2e-9]), axis=-1)]
    t1 = ref - np.sum(ref * n, -1, keepdims=True) * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return np.stack([t1, np.cross(n, t1), n], -1)


def _gbar(p, F):
    return np.array([np.concatenate([F[i][:, c], np.cross(p[i], F[i][:, c])])
                     for i in range(len(p)) for c in range(3)]).T


def _maps(G, kappa):
    D = G.shape[1]
    out = []
    if math.isinf(kappa):
        for S in itertools.combinations(range(D), 6):
            GS = G[:, S]
            if abs(np.linalg.det(GS)) <= 2.2e-13 * np.prod(np.linalg.norm(GS, axis=0)):
                continue
            A = np.zeros((D, 6))
            A[list(S)] = -np.linalg.inv(GS)
            out.append(A)
    else:
        for bits in itertools.product((1.0, kappa), repeat=D):
            s = np.array(bits)
            out.append(-(s[:, None] * G.T) @ np.linalg.inv(G @ (s[:, None] * G.T)))
    return np.array(out)


def highs_one(p, n, kappa, V, facets=8):
    from scipy.optimize import linprog

    k = len(p)
    D = 3 * k
    F = _frames(n)
    G = _gbar(p, F)
    A = _maps(G, kappa)
    C = []
    for i in range(k):
        for j in range(facets):
            phi = 2 * math.pi * j / facets
            r = np.zeros(D)
            r[3 * i: 3 * i + 3] = [-math.cos(phi), -math.sin(phi), MU * math.cos(math.pi / facets)]
            C.append(r)
    C = np.array(C)
    c = np.maximum(np.max(np.max(-np.einsum("ndr,ld->nlr", A, C) @ V.T, axis=-1), axis=0), 0)
    rows = [np.concatenate([r, [0.0]]) for r in C]
    rhs = list(c)
    for i in range(k):
        r = np.zeros(D + 1)
        r[3 * i + 2], r[D] = -1.0, 1.0
        rows.append(r)
        rhs.append(0.0)
    cost = np.zeros(D + 1)
    cost[D] = 1.0
    res = linprog(cost, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.concatenate([G, np.zeros((6, 1))], 1), b_eq=np.zeros(6),
                  bounds=[(None, None)] * (D + 1), method="highs")
    return res.fun if res.status == 0 else math.inf


def clarabel_one(p, n, kappa, V):
    import cvxpy as cp

    k = len(p)
    F = _frames(n)
    G = _gbar(p, F)
    pts = np.einsum("ndr,jr->njd", _maps(G, kappa), V).reshape(-1, 3 * k)
    f = cp.Variable(3 * k)
    cons = [G @ f == 0]
    for i in range(k):
        X = f[3 * i: 3 * i + 3][None, :] + pts[:, 3 * i: 3 * i + 3]
        cons += [cp.norm(X[:, :2], axis=1) <= MU * X[:, 2],
                 cp.norm(f[3 * i: 3 * i + 2]) <= MU * f[3 * i + 2]]
    prob = cp.Problem(cp.Minimize(cp.max(f[2::3])), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return prob.value if prob.status == "optimal" else math.inf


# ----------------------------------------------------------------------------- flops
def flops_per_candidate(k, kappa, facets=8, pivots=20, cut_rounds=0):
    """Floating-point operations of the kernels per grasp, counted from the algorithm."""
    D = 3 * k
    m = D - 6
    L = k * facets
    per_contact_rows = 3 * 17 + 7 + (facets // 2) * 60 + 2 * facets  # prep, normal, pairs, max
    if math.isinf(kappa):
        minors = sum(2 * j * math.comb(6, j) * math.comb(D, j) for j in range(2, 6))
        pairs = D * math.comb(D - 1, 5) * 18 + math.comb(D, 6) * 12
        bound = minors + pairs + math.comb(D, 6) * k * per_contact_rows
    else:
        corner = 21 * 2 * 6 + 144 + D * 72 + D * 6 + k * per_contact_rows
        bound = 2 ** D * corner
    lp = pivots * (2 * 2 * (L + k + m + 1) * (m + 1) + 6 * (m + 1) ** 2)
    null = 6 * 6 * D * 2
    return bound + lp + null


# ----------------------------------------------------------------------------- timing
def _best(fn, repeats):
    import jax

    out = fn()
    jax.block_until_ready(out)
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t)
    return out, best


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    exact_only = "--exact" in argv
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import robustgrasp as rg
    from robustgrasp import shapes
    from robustgrasp._soa_spatial import spatial_preload_batch

    W = rg.WrenchSet.box(LO, HI)
    V = np.asarray(W.vertices, float)
    peak = 2 * 2.6e9 * 32  # 2 cores x 2.6 GHz x 2 AVX-512 FMA units x 8 doubles x 2 flops
    cases = [
        ("box k=4, kappa=inf, pyramid", shapes.Box([0.04, 0.03, 0.02]), 4, math.inf, "pyramid",
         (2048, 64, 10) if not quick else (256, 8, 3), 2e3),
        ("box k=4, kappa=10, pyramid", shapes.Box([0.04, 0.03, 0.02]), 4, 10.0, "pyramid",
         (512, 16, 2) if not quick else (64, 4, 1), 5e2),
        ("sphere k=3, kappa=inf, pyramid", shapes.Sphere(0.04), 3, math.inf, "pyramid",
         (8192, 512, 20) if not quick else (512, 64, 4), 2e4),
        ("sphere k=3, kappa=10, pyramid", shapes.Sphere(0.04), 3, 10.0, "pyramid",
         (4096, 256, 10) if not quick else (512, 32, 2), 5e3),
        ("box k=4, kappa=inf, exact cones", shapes.Box([0.04, 0.03, 0.02]), 4, math.inf, "exact",
         (512, 8, 3) if not quick else (128, 4, 2), 1e3),
        ("box k=4, kappa=10, exact cones", shapes.Box([0.04, 0.03, 0.02]), 4, 10.0, "exact",
         (128, 2, 0) if not quick else (32, 1, 0), 1e3),
    ]
    if exact_only:
        cases = [c for c in cases if c[4] == "exact"]
    rows = ["| case | ours cand./s | today cand./s | ours / today | reference loop cand./s "
            "| ours / reference | max rel. diff vs reference | status mismatches | compile s "
            "| MFLOP / cand. | % of peak | target |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, shape, k, kappa, cone, (B, B_today, B_ref), target in cases:
        u = jax.random.uniform(jax.random.PRNGKey(0), (B, k, 2))
        bnd = jax.jit(jax.vmap(jax.vmap(shape.boundary)))

        def ours(u=u, kappa=kappa, cone=cone):
            p, n = bnd(u)
            return spatial_preload_batch(p, n, None, MU, W, kappa, "max", cone=cone)

        t0 = time.perf_counter()
        jax.block_until_ready(ours())
        t_first = time.perf_counter() - t0
        res, t_ours = _best(ours, 2 if not quick else 1)
        rate = B / t_ours
        compile_s = max(t_first - t_ours, 0.0)
        # today's path, same grasps (the first B_today)
        p_all, n_all = (np.asarray(x) for x in bnd(u))
        pt, nt = jnp.asarray(p_all[:B_today]), jnp.asarray(n_all[:B_today])
        if cone == "pyramid":
            C = jax.vmap(lambda a, b: rg.Contacts.spatial(a, b, mu=MU))(pt, nt)

            def today(C=C, kappa=kappa):
                return rg.min_preload_batch(C, W, kappa, "max", cone="pyramid", facets=8).value
        else:
            f_ex = jax.jit(jax.vmap(lambda a, b: rg.min_preload(
                rg.Contacts.spatial(a, b, mu=MU), W, kappa, "max", cone="exact").value))

            def today(f_ex=f_ex, pt=pt, nt=nt):
                return f_ex(pt, nt)
        _, t_today = _best(today, 1)
        rate_today = B_today / t_today
        # reference loop
        t0 = time.perf_counter()
        ref = [(highs_one if cone == "pyramid" else clarabel_one)(p_all[i], n_all[i], kappa, V)
               for i in range(B_ref)]
        t_ref = time.perf_counter() - t0
        rate_ref = B_ref / t_ref if B_ref else float("nan")
        ref = np.array(ref)
        got = np.asarray(res.value[:B_ref])
        st = np.asarray(res.status[:B_ref])
        both = np.isfinite(ref) & (st == 0)
        err = (np.max(np.abs(got[both] - ref[both]) / np.abs(ref[both])) if both.any()
               else float("nan"))
        mism = int(np.sum(np.isfinite(ref) != (st == 0)))
        piv = 20
        fl = flops_per_candidate(k, kappa, pivots=piv)
        if cone == "exact":
            r_mean = float(np.mean(np.asarray(res.rounds)))
            # per round: an LP warm-started from the last basis (~6 pivots), and
            # kappa = inf: the screening bound (~15 flops per map and contact, 40 bisection
            # steps), the exact check on the <= 32 screened supports per contact (2^6 vertices x
            # ~40 flops) and 3 cuts over those supports (~60 flops each);
            # finite kappa: every corner map again for the check (2^6 vertices x ~40 flops per
            # contact) and for the 3 cuts (~60 flops each)
            lp = flops_per_candidate(k, kappa, pivots=6) - flops_per_candidate(k, kappa, pivots=0)
            if math.isinf(kappa):
                n_maps = math.comb(3 * k, 6)
                per_round = n_maps * k * (15 + 40 * 2) + 32 * k * (64 * 40 + 3 * 60) + lp
            else:
                per_round = 2 ** (3 * k) * k * (64 * 40 + 3 * 60) + lp
            fl += r_mean * per_round
        rows.append(
            f"| {name} | {rate:.3g} | {rate_today:.3g} | {rate / rate_today:.0f}x | "
            f"{rate_ref:.3g} | {rate / rate_ref:.0f}x | {err:.1e} | {mism} / {B_ref} | "
            f"{compile_s:.0f} | {fl / 1e6:.2f} | {100 * fl * rate / peak:.2f} | "
            f">= {target:.0e} {'met' if rate >= target else 'MISSED'} |")
        print(rows[-1], flush=True)
    return rows


if (__name__ == "__main__" and "--synthesis" not in sys.argv and "--designs" not in sys.argv
        and not ("--exact" in sys.argv and "--baseline" in sys.argv)):
    print("\n".join(main()))


# ----------------------------------------------------------------------------- exact cones A/B
_EXACT_SNIPPET = r"""
import json, math, os, time
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import robustgrasp as rg
from robustgrasp import shapes
from robustgrasp._soa_spatial import spatial_preload_batch
B = %(B)d
W = rg.WrenchSet.box(%(lo)r, %(hi)r)
shape = shapes.Box([0.04, 0.03, 0.02])
u = jax.random.uniform(jax.random.PRNGKey(0), (B, 4, 2))
bnd = jax.jit(jax.vmap(jax.vmap(shape.boundary)))
def ours():
    p, n = bnd(u)
    return spatial_preload_batch(p, n, None, 0.5, W, math.inf, "max", cone="exact")
t = time.perf_counter(); r = ours(); jax.block_until_ready(r); first = time.perf_counter() - t
wall = cpu = math.inf
for _ in range(2):
    t, c = time.perf_counter(), time.process_time()
    r = ours(); jax.block_until_ready(r)
    wall, cpu = min(wall, time.perf_counter() - t), min(cpu, time.process_time() - c)
rd, st = np.asarray(r.rounds), np.asarray(r.status)
print(json.dumps(dict(wall=wall, cpu=cpu, compile=first - wall, rounds=rd.tolist(),
                      status=np.bincount(st, minlength=4).tolist(),
                      value=[float(v) for v in np.asarray(r.value)],
                      gap=float(np.nanmax(np.asarray(r.gap))), load=os.getloadavg()[0])))
"""


def exact_rows(argv):
    """The exact-cone kernel (kappa = inf, box k = 4), this tree vs ``--baseline`` in one run."""
    import json

    from _ab import ab, baseline_src, load_average

    base = baseline_src(argv)
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 2
    B = int(argv[argv.index("--grasps") + 1]) if "--grasps" in argv else 512
    res = ab(_EXACT_SNIPPET % dict(B=B, lo=LO, hi=HI), base, rounds, "wall")
    peak = 2 * 2.6e9 * 32
    rows = [f"load average at start: {load_average()}; {B} grasps, best of 2 calls per process, "
            f"{rounds} processes per tree",
            "| tree | grasps/s (wall) | grasps/s (CPU) | compile s | rounds mean (max) "
            "| rounds histogram 0.. | optimal / infeasible / not converged | max gap "
            "| MFLOP / grasp | % of peak | load |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for side in ("base", "new"):
        r = res[side]
        if r is None:
            continue
        rd = np.array(r["rounds"])
        fl = _exact_flops(float(np.mean(rd)))
        rate = B / r["wall"]
        rows.append(
            f"| {'baseline' if side == 'base' else 'this tree'} | {rate:.0f} | "
            f"{B / r['cpu']:.0f} | {r['compile']:.0f} | {np.mean(rd):.2f} ({rd.max()}) | "
            f"{' '.join(str(x) for x in np.bincount(rd))} | "
            f"{' / '.join(str(x) for x in r['status'][:3])} | {r['gap']:.1e} | "
            f"{fl / 1e6:.2f} | {100 * fl * rate / peak:.2f} | {r['load']:.1f} |")
    if res["base"] is not None:
        a, b = np.array(res["base"]["value"]), np.array(res["new"]["value"])
        both = np.isfinite(a) & np.isfinite(b)
        rel = np.abs(a[both] - b[both]) / np.abs(a[both])
        rows.append(f"values, both trees finite: {both.sum()} grasps, max relative difference "
                    f"{rel.max():.1e}, {int(np.sum(rel > 1e-9))} above 1e-9; finite in one tree "
                    f"only: {int(np.sum(np.isfinite(a) != np.isfinite(b)))}; speed-up (wall) "
                    f"{res['base']['wall'] / res['new']['wall']:.2f}x")
    print(json.dumps([(s, {k: v for k, v in r.items() if k not in ("value", "rounds")})
                      for s, r in res["runs"]]), file=sys.stderr)
    return rows


def _exact_flops(r_mean, k=4):
    """Flops per grasp of the kappa = inf exact-cone kernel, counted from the algorithm: the
    16-facet pyramid bound (as the pyramid kernel) and per round (r_mean + 1 rounds: rounds are
    counted from 0) an LP warm-started from the last basis (~6 pivots), the screening bound
    (~15 flops per map and contact, 20 bisection steps), the exact check on <= 32 supports per
    contact (2^6 vertices x ~25 flops with the 8 x 8 half-sign sums) and 3 cuts (~60 flops
    each)."""
    kappa = math.inf
    fl = flops_per_candidate(k, kappa, facets=16, pivots=20)
    lp = flops_per_candidate(k, kappa, pivots=6) - flops_per_candidate(k, kappa, pivots=0)
    n_maps = math.comb(3 * k, 6)
    per_round = n_maps * k * (15 + 20 * 2) + 32 * k * (64 * 25 + 3 * 60) + lp
    return fl + (r_mean + 1) * per_round


if __name__ == "__main__" and "--exact" in sys.argv and "--baseline" in sys.argv:
    print("\n".join(exact_rows(sys.argv[1:])))


# ----------------------------------------------------------------------------- synthesis scoring
def synthesis_rows(quick=False, designs=True):
    """Synthesis on the batch kernel (the default for spatial point contacts in float64) vs the
    engine's vmapped path (``solver="vertex"`` / ``"ipm"``), same run: candidates/s of the search
    score (1024 candidates new; fewer old), the kernel's compile (sampling score, then Adam's
    gradient chunk), and a warm certified design with default settings (``synthesize(problem)``
    twice in one process, the second timed). The engine's warm design is timed where it takes
    under a minute (sphere k = 3, kappa = inf) and otherwise estimated as the default search's
    evaluations over its candidates/s."""
    import dataclasses

    import jax

    jax.config.update("jax_enable_x64", True)
    import robustgrasp as rg
    from robustgrasp import _search, shapes
    from robustgrasp import _synthesis as S
    from robustgrasp._numerics import soa_jit

    W = rg.WrenchSet.box(LO, HI)
    cases = [("sphere k=3", shapes.Sphere(0.04), 3, math.inf, 256),
             ("sphere k=3", shapes.Sphere(0.04), 3, 10.0, 256),
             ("box k=4", shapes.Box([0.04, 0.03, 0.02]), 4, math.inf, 64),
             ("box k=4", shapes.Box([0.04, 0.03, 0.02]), 4, 10.0, 32)]
    rows = ["| case | kappa | kernel cand./s | engine cand./s | kernel / engine | kernel compile "
            "s (score, gradient) | warm design s: kernel (defaults) | engine (timed or est.) "
            "| value N | status |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    evals = rg.Hybrid().cem.n_samples * rg.Hybrid().cem.n_iters + (
        rg.Hybrid().adam.steps * rg.Hybrid().adam.n_starts)
    for name, shape, k, kappa, n_old in cases:
        problem = rg.GraspProblem(shape, k, W, mu=MU, stiffness_ratio=kappa)
        obj, data = S._search_objective(problem, None)
        assert obj.wkind is not None  # the kernel is the automatic path
        old = dataclasses.replace(obj, wkind=None)
        n_new = 256 if quick else 1024
        z = obj.sample(jax.random.PRNGKey(0), n_new, data)
        f_new = soa_jit(lambda z, d, o=obj: o.score(z, d))
        f_old = soa_jit(lambda z, d, o=old: o.score(z, d))
        t0 = time.perf_counter()
        jax.block_until_ready(f_new(z, data))
        first = time.perf_counter() - t0
        _, t_new = _best(lambda: f_new(z, data), 1)
        # Adam's gradient chunk on 16 starts (the default Hybrid), compile only
        adam = rg.Hybrid().adam
        z16 = np.asarray(z[:adam.n_starts])
        state = adam._init(z16, np.zeros(adam.n_starts))
        t0 = time.perf_counter()
        _search._adam_chunk.lower(state, np.int32(0), np.int32(adam.steps),
                                  adam._rates(z16.dtype), data, obj, adam.chunk).compile()
        t_grad = time.perf_counter() - t0
        zo = z[:n_old // (4 if quick else 1)]
        _, t_old = _best(lambda: f_old(zo, data), 1)
        r_new, r_old = n_new / t_new, zo.shape[0] / t_old
        t_design, value, status, t_engine = float("nan"), float("nan"), "-", evals / r_old
        engine = f"~{t_engine:.0f} (est.)"
        if designs:
            rg.synthesize(problem)
            t0 = time.perf_counter()
            d = rg.synthesize(problem)
            t_design, value, status = time.perf_counter() - t0, d.value, d.status
            if k == 3 and math.isinf(kappa):
                rg.synthesize(problem, solver="vertex")
                t0 = time.perf_counter()
                rg.synthesize(problem, solver="vertex")
                engine = f"{time.perf_counter() - t0:.1f}"
        rows.append(f"| {name} | {kappa:g} | {r_new:.3g} | {r_old:.3g} | {r_new / r_old:.0f}x | "
                    f"{max(first - t_new, 0):.0f}, {t_grad:.0f} | {t_design:.1f} | {engine} | "
                    f"{value:.4g} | {status} |")
        print(rows[-1], flush=True)
    return rows


# ----------------------------------------------------------------------------- warm designs
_DESIGN_SNIPPET = r"""
import collections, json, math, os, time
import jax
jax.config.update("jax_enable_x64", True)
import robustgrasp as rg
from robustgrasp import _certify, _search, _solvers, shapes
from robustgrasp import _synthesis as S

T = collections.defaultdict(float)

def timed(mod, name):
    f = getattr(mod, name)
    def g(*a, **k):
        t = time.perf_counter()
        out = f(*a, **k)
        try:
            jax.block_until_ready(out)
        except Exception:
            pass
        T[name] += time.perf_counter() - t
        return out
    for attr in ("lower", "_cache_size"):
        if hasattr(f, attr):
            setattr(g, attr, getattr(f, attr))
    setattr(mod, name, g)

for mod, name in ((_search, "_cem_step"), (_search, "_adam_chunk"), (S, "_final_jit"),
                  (_solvers, "highs_preload"), (_certify, "certify")):
    timed(mod, name)
W = rg.WrenchSet.box(%(lo)r, %(hi)r)
shape = {"sphere": shapes.Sphere(0.04), "box": shapes.Box([0.04, 0.03, 0.02])}[%(shape)r]
problem = rg.GraspProblem(shape, %(k)d, W, mu=0.5, stiffness_ratio=%(kappa)r)
t = time.perf_counter()
rg.synthesize(problem, seed=0)
first = time.perf_counter() - t
T.clear()
t = time.perf_counter()
d = rg.synthesize(problem, seed=0)
total = time.perf_counter() - t
out = dict(first=first, total=total, value=d.value, status=d.status, evals=d.evaluations,
           load=os.getloadavg()[0], **T)
out["other"] = total - sum(T.values())
print(json.dumps(out))
"""


def design_rows(argv):
    """Warm certified designs with default settings, this tree vs a baseline tree in the same
    run (alternating fresh processes, each side's best round; ``benchmarks/_ab.py``), with the
    warm design's time split: CEM steps (sampling + scoring), Adam chunks (gradient steps), the
    best latent's contacts (``_final_jit``), the float64 HiGHS re-solve, ``certify``, the rest.
    ``--cases sphere_inf,box_10`` (default: both), ``--rounds N`` (default 1)."""
    import json

    from _ab import ab, baseline_src, load_average

    base = baseline_src(argv)
    cases = {"sphere_inf": ("sphere", 3, math.inf), "sphere_10": ("sphere", 3, 10.0),
             "box_inf": ("box", 4, math.inf), "box_10": ("box", 4, 10.0)}
    names = (argv[argv.index("--cases") + 1].split(",") if "--cases" in argv
             else ["sphere_inf", "box_10"])
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 1
    rows = [f"load average at start: {load_average()}",
            "| case | tree | warm design s | CEM s | Adam s | final contacts s | HiGHS re-solve s "
            "| certify s | rest s | value N | status | load (1 min) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        shape, k, kappa = cases[name]
        code = _DESIGN_SNIPPET % dict(lo=LO, hi=HI, shape=shape, k=k,
                                      kappa=kappa if math.isfinite(kappa) else float("inf"))
        code = code.replace("stiffness_ratio=inf", "stiffness_ratio=math.inf")
        res = ab(code, base, rounds, "total")
        for side in ("base", "new"):
            r = res[side]
            if r is None:
                continue
            rows.append(
                f"| {name} | {'baseline' if side == 'base' else 'this tree'} | {r['total']:.2f} | "
                f"{r['_cem_step']:.2f} | {r['_adam_chunk']:.2f} | {r['_final_jit']:.2f} | "
                f"{r['highs_preload']:.2f} | {r['certify']:.2f} | {r['other']:.2f} | "
                f"{r['value']:.6g} | {r['status']} | {r['load']:.1f} |")
            print(rows[-1], flush=True)
        print(json.dumps(res["runs"]), file=sys.stderr)
    return rows


if __name__ == "__main__" and "--designs" in sys.argv:
    print("\n".join(design_rows(sys.argv[1:])))


if __name__ == "__main__" and "--synthesis" in sys.argv:
    print("\n".join(synthesis_rows(quick="--quick" in sys.argv,
                                   designs="--no-designs" not in sys.argv)))
