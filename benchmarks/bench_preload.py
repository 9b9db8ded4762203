"""Benchmark of the exact minimal preload: LP solver candidates and scipy HiGHS.

One run, same LPs: planar k = 3 grasps, |W| = 8 (a box of forces and torques), float64.

* ``vertex``: robustgrasp's exact vertex enumeration (the default for small LPs), jit + vmap;
* ``ipm``: qpax interior point + polished vertex, jit + vmap;
* ``min_preload_batch``: the same vertex LP with the batch axis last (the synthesis kernel);
* ``jaxopt``: jaxopt BoxOSQP on the same null-space LP (the design card's candidate), vmap;
* ``highs``: scipy HiGHS, one ``linprog`` per grasp (the reference).

Also the spatial k = 4 timing (pyramid LP and exact Coulomb cones by cutting planes).
Reports throughput ratios and agreement with HiGHS (max relative error over the solved batch).
"""

from __future__ import annotations

import time
import warnings

import numpy as np


def _planar_batch(rng, B, k=3, mu=0.8):
    ang = np.sort(rng.uniform(0, 2 * np.pi, (B, k)), axis=1)
    p = np.stack([np.cos(ang), 0.6 * np.sin(ang)], -1)
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True) + 0.25 * rng.normal(size=(B, k, 2))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return p, n, mu


def _timed(fn, *args, repeats=3):
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(*args)
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t0)
    return out, t_compile, best


def highs_loop(P, N, mu, W):
    """Reference: the exact minimal-preload LP (cone rows at every bound point of
    every wrench vertex) per grasp with scipy HiGHS. The constraint data (C, c, G-bar) are
    built beforehand in one vmapped call and not timed: the loop times the LP solver alone."""
    import jax
    import jax.numpy as jnp
    from scipy.optimize import linprog

    import robustgrasp as rg

    def data(p, n):
        c = rg.Contacts.planar(p, n, mu=mu)
        C, b, _ = rg.robust_constraints(c, W)
        return C, b, rg.grasp_matrix(c)

    Cs, bs, Gs = (np.asarray(x) for x in jax.jit(jax.vmap(data))(jnp.asarray(P), jnp.asarray(N)))
    k = P.shape[1]
    cost = np.tile([0.0, 1.0], k)
    vals = []
    t0 = time.perf_counter()
    for C, b, G in zip(Cs, bs, Gs):
        res = linprog(cost, A_ub=-C, b_ub=-b, A_eq=G, b_eq=np.zeros(3),
                      bounds=[(None, None)] * G.shape[1], method="highs")
        vals.append(res.fun if res.status == 0 else np.inf)
    return np.array(vals), time.perf_counter() - t0


def jaxopt_batch(P, N, mu, W, maxiter=4000):
    """jaxopt BoxOSQP on the null-space LP min c.nu s.t. C E nu >= c (vmapped)."""
    import jax
    import jax.numpy as jnp

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from jaxopt import BoxOSQP

    import robustgrasp as rg
    from robustgrasp._robust import _null_basis

    def one(p, n):
        c = rg.Contacts.planar(p, n, mu=mu)
        C, b, _ = rg.robust_constraints(c, W)
        G = rg.grasp_matrix(c)
        _, _, had, _ = rg.vertex_maps(G)
        E = _null_basis(G, had)
        A = C @ E
        q = jnp.sum(E[c.normal_index], axis=0)
        m = E.shape[1]
        solver = BoxOSQP(maxiter=maxiter, tol=1e-8)
        sol = solver.run(params_obj=(jnp.zeros((m, m)), q), params_eq=A,
                         params_ineq=(b, jnp.full(b.shape, jnp.inf)))
        x = E @ sol.params.primal[0]
        return x[c.normal_index].sum(), sol.state.iter_num

    return jax.vmap(one)


def main(quick: bool = False):
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import robustgrasp as rg

    rng = np.random.default_rng(0)
    B = 2_000 if quick else 10_000
    P, N, mu = _planar_batch(rng, B)
    W = rg.WrenchSet.box([-1, -1, -0.1], [1, 1, 0.1])
    Pj, Nj = jnp.asarray(P), jnp.asarray(N)
    rows = [
        "| solver | grasps | compile s | grasps/s | vs HiGHS loop | max rel. error vs HiGHS | "
        "unsolved / disagreeing |",
        "|---|---|---|---|---|---|---|",
    ]
    n_ref = 200 if quick else 500
    ref, t_ref = highs_loop(P[:n_ref], N[:n_ref], mu, W)
    ref_rate = n_ref / t_ref
    feas = np.isfinite(ref)

    def report(name, vals, t_c, t_run, n):
        vals = np.asarray(vals)[:n_ref]
        both = feas & np.isfinite(vals)
        err = np.max(np.abs(vals[both] - ref[both]) / np.abs(ref[both])) if both.any() else np.nan
        bad = int(np.sum(np.isfinite(vals) != feas)) + int(np.sum(~np.isfinite(vals[feas])))
        rows.append(
            f"| {name} | {n} | {t_c:.2f} | {n / t_run:.3g} | {n / t_run / ref_rate:.0f}x | "
            f"{err:.1e} | {bad} |"
        )
        print(rows[-1], flush=True)

    for method in ("vertex", "ipm"):
        def fn(P, N, method=method):
            return jax.vmap(
                lambda p, n: rg.min_preload(rg.Contacts.planar(p, n, mu=mu), W, method=method,
                    objective="sum").value
            )(P, N)

        vals, t_c, t_run = _timed(fn, Pj, Nj)
        report(f"robustgrasp `{method}` (jit+vmap)", vals, t_c, t_run, B)

    # the batch-last kernel (min_preload_batch, also the synthesis kernel): one call, jitted
    # inside; compile = first call minus a warm call
    C = jax.vmap(lambda p, n: rg.Contacts.planar(p, n, mu=mu))(Pj, Nj)
    t0 = time.perf_counter()
    jax.block_until_ready(rg.min_preload_batch(C, W, objective="sum"))
    t_first = time.perf_counter() - t0
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        res = rg.min_preload_batch(C, W, objective="sum")
        jax.block_until_ready(res)
        best = min(best, time.perf_counter() - t0)
    report("robustgrasp `min_preload_batch` (batch last)", res.value, t_first - best, best, B)

    nj = 200 if quick else 1000
    jo = jaxopt_batch(P, N, mu, W)
    (vals, iters), t_c, t_run = _timed(jo, Pj[:nj], Nj[:nj], repeats=1)
    report(f"jaxopt BoxOSQP (vmap, max iters {int(np.max(iters))})", vals, t_c, t_run, nj)
    rows.append(
        f"| scipy HiGHS loop | {n_ref} | - | {ref_rate:.3g} | 1x | 0 (reference) | - |"
    )
    print(rows[-1])

    # spatial k = 4
    rows += ["", "| spatial k = 4, 8 wrench vertices | grasps | compile s | grasps/s |",
             "|---|---|---|---|"]
    Bs = 20 if quick else 100
    p = rng.normal(size=(Bs, 4, 3))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    n = -p + 0.2 * rng.normal(size=(Bs, 4, 3))
    Ws = rg.WrenchSet.from_vertices(rng.uniform(-1, 1, (8, 6)) * np.array([1, 1, 1, .1, .1, .1]))
    for cone, kw in (("pyramid", dict(cone="pyramid", facets=8)), ("exact", dict(cone="exact"))):
        def fs(P, N, kw=kw):
            return jax.vmap(
                lambda p, n: rg.min_preload(rg.Contacts.spatial(p, n, mu=0.8), Ws, objective="sum",
                                       **kw).value
            )(P, N)

        vals, t_c, t_run = _timed(fs, jnp.asarray(p), jnp.asarray(n), repeats=1)
        rows.append(f"| {cone} cone | {Bs} | {t_c:.1f} | {Bs / t_run:.3g} |")
        print(rows[-1], flush=True)
    return rows


if __name__ == "__main__":
    import sys

    print("\n".join(main(quick="--quick" in sys.argv)))
