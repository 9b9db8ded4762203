"""Benchmark: grasp synthesis on the paper's ellipse, k = 3, |W| = 8 (a box of forces and torque).

Prints a markdown table: time to a certified design (cold = first call with compilation, warm =
second call), candidates evaluated per second by the sampling kernel, and a scipy baseline doing
the same search (random search over contact parameters, one HiGHS LP per candidate, same rows and
bound maps) for a fixed time budget, compared at equal design quality.

Run: ``python -m benchmarks.bench_synthesis`` (``--budget`` seconds for the baseline).
``--kappa-sweep`` prints only the stiffness-ratio sweep rows (seconds per synthesis at kappa =
inf, then 100, 10, 3 and 10 again, in a fresh process each); ``--baseline-src DIR`` also runs it
on another checkout's ``src`` (e.g. ``git archive main src``) in the same run, for a ratio.
"""

from __future__ import annotations

import argparse
import inspect
import itertools
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

_SUPPORTS = np.array(list(itertools.combinations(range(6), 3)))  # 20 supports of 3 of 6


def _numpy_bound_points(p, n, V):
    """The baseline's own float64 bound (kappa = inf), independent of the library: G-bar from
    cross products (planar coordinates (t, n), t = (n_y, -n_x)), the basic solutions
    -G_S^{-1} w at every vertex w of W over every 3-subset S of the 6 coordinates with G_S
    nonsingular (Hadamard ratio |det G_S| / prod |columns| > 1e-10 after dividing the torque
    row by the largest contact distance: scale-free). Returns (G (3, 6), points (P, 6))."""
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t = np.stack([n[:, 1], -n[:, 0]], 1)
    cols = []
    for i in range(3):
        for d in (t[i], n[i]):
            cols.append([d[0], d[1], p[i, 0] * d[1] - p[i, 1] * d[0]])
    G = np.array(cols).T
    ell = max(float(np.max(np.linalg.norm(p, axis=1))), 1e-300)
    GS = np.transpose(G[:, _SUPPORTS], (1, 0, 2)) * np.array([1.0, 1.0, 1.0 / ell])[:, None]
    had = np.abs(np.linalg.det(GS)) / np.prod(np.linalg.norm(GS, axis=1), axis=1)
    keep = had > 1e-10
    A = np.zeros((int(keep.sum()), 6, 3))
    inv = np.linalg.inv(np.transpose(G[:, _SUPPORTS[keep]], (1, 0, 2)))  # unscaled G_S^{-1}
    for m, S in enumerate(_SUPPORTS[keep]):
        A[m, S] = -inv[m]
    return G, np.einsum("ndr,jr->njd", A, V).reshape(-1, 6)


def _scipy_candidate(shape, u, W_vertices, mu):
    """One candidate's exact max-objective preload with the baseline's numpy bound + HiGHS."""
    from scipy.optimize import linprog

    pts_, nrm = [], []
    for s in u:
        p, n = shape.boundary(s)
        pts_.append(np.asarray(p))
        nrm.append(np.asarray(n))
    G, pts = _numpy_bound_points(np.array(pts_), np.array(nrm), W_vertices)
    if pts.shape[0] == 0:
        return math.inf
    rows, rhs = [], []
    for i in range(3):
        for sgn in (1.0, -1.0):
            row = np.zeros(7)
            row[2 * i + 1], row[2 * i] = mu, -sgn
            rows.append(row)
            rhs.append(max(0.0, np.max(sgn * pts[:, 2 * i] - mu * pts[:, 2 * i + 1])))
        row = np.zeros(7)
        row[2 * i + 1], row[6] = -1.0, 1.0
        rows.append(row)
        rhs.append(0.0)
    obj = np.zeros(7)
    obj[6] = 1.0
    res = linprog(obj, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.concatenate([G, np.zeros((3, 1))], 1), b_eq=np.zeros(3),
                  bounds=[(None, None)] * 7, method="highs")
    return res.fun if res.status == 0 else math.inf


def _fresh_process_rows(repeats=2):
    import subprocess
    import sys
    import tempfile

    demo = ("from robustgrasp.cli import main; import sys; sys.exit(main(['demo', "
            "'--no-progress', '--out', sys.argv[1]]))")
    walls, imports = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, ROBUSTGRASP_JAX_CACHE=tmp)
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import robustgrasp"], env=env, check=True)
            imports.append(time.perf_counter() - t)
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", demo, os.path.join(tmp, "demo.png")], env=env,
                           check=True, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t)
    return [("first design in a fresh process (`robustgrasp demo`, empty cache; min of "
             f"{repeats})", f"{min(walls):.2f} s", "target <= 4 s"),
            ("  of which: python + import robustgrasp", f"{min(imports):.2f} s", "")]


#: one process: synthesize at kappa = inf, then at new finite kappas, then one of them again.
#: A finite kappa is data on every batched path, so only the first finite value compiles the
#: finite-kappa kernels; every later finite value reuses them.
_KAPPA_SWEEP = """
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import robustgrasp as rg
from robustgrasp import shapes
W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
search = rg.Hybrid(rg.CEM(n_samples=256, n_iters=3), rg.Adam(steps=30))
out = []
for kappa in (float("inf"), 100.0, 10.0, 3.0, 10.0):
    t = time.perf_counter()
    d = rg.synthesize(shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5, seed=0, stiffness_ratio=kappa,
                      search=search)
    out.append((kappa, time.perf_counter() - t, float(d.value), d.status))
print(json.dumps(out))
"""


def _kappa_sweep(src):
    """[(kappa, seconds, value, status)] of :data:`_KAPPA_SWEEP` in a fresh process on ``src``."""
    import json
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, PYTHONPATH=src, ROBUSTGRASP_JAX_CACHE=tmp)
        out = subprocess.run([sys.executable, "-c", _KAPPA_SWEEP], env=env, check=True,
                             capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _kappa_sweep_rows(baseline_src=None):
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    runs = [("this checkout", _kappa_sweep(here))]
    if baseline_src:
        runs.append(("baseline " + baseline_src, _kappa_sweep(baseline_src)))
    rows, later = [], []
    for name, res in runs:
        first, rest = res[1][1], float(np.mean([t for _, t, _, _ in res[2:4]]))
        later.append(rest)
        cells = ", ".join(f"{k:g}: {t:.2f} s" for k, t, _, _ in res)
        rows.append((f"kappa sweep ({name}): first finite kappa (100) after inf", f"{first:.2f} s",
                     f"in order {cells}"))
        rows.append((f"kappa sweep ({name}): each further new finite kappa (mean of 10, 3)",
                     f"{rest:.2f} s", "values " + ", ".join(f"{v:.5g}" for _, _, v, _ in res)
                     + " N"))
    if baseline_src:
        rows.append(("kappa sweep: further new finite kappa, baseline / this checkout",
                     f"{later[1] / later[0]:,.0f}x", "same run, fresh process each"))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budget", type=float, default=40.0, help="scipy baseline time budget [s]")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--kappa-sweep", action="store_true",
                    help="only the stiffness-ratio sweep rows")
    ap.add_argument("--baseline-src", default=None,
                    help="another checkout's src directory for the kappa sweep's ratio")
    args = ap.parse_args(argv)
    if args.kappa_sweep:
        _print_rows(_kappa_sweep_rows(args.baseline_src))
        return
    jax.config.update("jax_enable_x64", True)

    import robustgrasp as rg
    from robustgrasp import _batched as Bt
    from robustgrasp import _synthesis as S
    from robustgrasp import shapes
    from robustgrasp._numerics import soa_jit

    shape = shapes.Ellipse(0.05, 0.025)
    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    mu = 0.5
    rows = []

    # the first design in a fresh process: `robustgrasp demo` with an empty compile cache
    # (import, trace, compile, search, float64 certificate, plot), and the import alone
    rows.extend(_fresh_process_rows())

    t = time.perf_counter()
    cold = rg.synthesize(shape, 3, W, mu=mu, seed=0)
    t_cold = time.perf_counter() - t
    warm_times, warm_vals, warm_evals = [], [], []
    for seed in (1, 2, 3):
        t = time.perf_counter()
        d = rg.synthesize(shape, 3, W, mu=mu, seed=seed)
        warm_times.append(time.perf_counter() - t)
        warm_vals.append(float(d.value))
        warm_evals.append(d.evaluations)
        assert d.certified
    t_warm = float(np.median(warm_times))
    rows.append(("time to certified design, cold (with compile)", f"{t_cold:.2f} s",
                 f"value {float(cold.value):.5g} N, {cold.status}"))
    rows.append(("time to certified design, warm (median of 3)", f"{t_warm:.2f} s",
                 f"values {', '.join(f'{v:.5g}' for v in warm_vals)} N; target < 1 s"))

    # sampling kernel throughput (exact LP per candidate), compiled as synthesis compiles it
    # (soa_jit: YNNPACK fusions off) and, for the record, with XLA's default options
    cfg = S._make_config(shape, 3, "point", math.inf, "max", "pyramid", 8, True, mu)
    mu_j = jnp.full(3, mu)
    nb, m = Bt._lp_bases(cfg).shape

    def kernel(p):
        # blocks of _batched._CHUNK candidates
        return S._evaluate(lambda q: S._make_contacts(shape, q, None, mu_j, "point"), p, W,
                           cfg)[0]

    soa_rates = []
    # the options of the search's vertex-enumeration kernels (loop emitters; a baseline tree
    # without the option: its soa_jit defaults)
    ours = (soa_jit(kernel, loop_emitters=True) if "loop_emitters" in inspect.signature(
        soa_jit).parameters else soa_jit(kernel))
    for label, f in (("", ours), (", XLA default options", jax.jit(kernel))):
        for B in (1024, args.batch):
            P = jax.random.uniform(jax.random.PRNGKey(0), (B, 3))
            f(P).block_until_ready()
            reps = max(1, int(40000 / B))
            t = time.perf_counter()
            for _ in range(reps):
                f(P).block_until_ready()
            r = reps * B / (time.perf_counter() - t)
            if not label:
                soa_rates.append(r)
            rows.append((f"sampling: exact candidates / s (batch {B}{label})", f"{r:,.0f}",
                         f"{nb} systems of {m}x{m} per candidate; target >= 1e5"))
    rate = max(soa_rates)

    # scipy baseline: random search, one HiGHS LP per candidate, for the time budget
    V = np.asarray(W.vertices, float)
    rng = np.random.default_rng(0)
    best, n, t0 = math.inf, 0, time.perf_counter()
    t_best = 0.0
    while time.perf_counter() - t0 < args.budget:
        v = _scipy_candidate(shape, rng.uniform(size=3), V, mu)
        n += 1
        if v < best:
            best, t_best = v, time.perf_counter() - t0
    elapsed = time.perf_counter() - t0
    sp_rate = n / elapsed
    ours = min(warm_vals)
    rows.append(("scipy baseline: candidates / s (HiGHS per candidate)", f"{sp_rate:,.0f}",
                 f"{n} candidates in {elapsed:.1f} s"))
    rows.append(("scipy baseline: best value found in budget", f"{best:.5g} N",
                 f"ours {ours:.5g} N ({100 * (1 - ours / best):.2f} % lower)"))
    # equal quality: the baseline has not reached our value within its budget, so its time to
    # our quality is > the budget; its time to ITS best is a lower bound on the speedup too.
    speed = elapsed / t_warm if best > ours else t_best / t_warm
    rows.append(("speedup at equal design quality (lower bound)", f">= {speed:,.0f}x",
                 "baseline budget / our warm time" if best > ours else
                 "baseline time to its best / our warm time"))
    rows.append(("throughput ratio (JAX kernel / scipy)", f"{rate / sp_rate:,.0f}x", ""))
    # the same search (identical CEM + Adam schedule, hence identical design quality) with one
    # HiGHS LP per evaluation would cost evaluations / scipy rate
    ev = int(np.median(warm_evals))
    t_same = ev / sp_rate
    rows.append(("same search with scipy LPs (equal quality), estimated", f"{t_same:.1f} s",
                 f"{ev} LP evaluations / {sp_rate:.0f} per s = {t_same / t_warm:,.0f}x our warm "
                 "time; target >= 100x"))

    rows.extend(_kappa_sweep_rows())
    _print_rows(rows)


def _print_rows(rows):
    print("| quantity | value | notes |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")


if __name__ == "__main__":
    main()
