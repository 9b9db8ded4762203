"""Benchmark: triangle meshes (shapes.Mesh) -- loading, and synthesis on a mesh vs the analytic
shape it approximates (an icosphere vs ``shapes.Sphere``), in the same run.

Tables:
1. load + preprocess time (validation, facets, convexity, the contact atlas) for 1e3-1e5-face
   meshes, from arrays and from a trimesh object, with and without an edge margin; and the real
   meshes that the pybullet wheel ships (extra ``[meshdata]``), when installed.
2. sampling throughput (exact LP per candidate, the synthesis kernel) and warm time to a
   certified design, k = 3 and 4, |W| = 8, kappa = inf, pyramid cones: Sphere vs an icosphere of
   5120 faces; the ratio mesh / sphere (target <= 2).

Run: ``python benchmarks/bench_mesh.py`` (``--quick``: small sizes).
"""

from __future__ import annotations

import argparse
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np


def _best(f, reps):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


def load_rows(quick):
    import trimesh

    from robustgrasp import shapes

    rows = []
    subs = (3, 4) if quick else (3, 4, 5, 6)
    cases = [(f"icosphere {s}", trimesh.creation.icosphere(subdivisions=s, radius=0.05))
             for s in subs]
    if not quick:
        cases.append(("torus 320 x 160", trimesh.creation.torus(0.05, 0.015, major_sections=320,
                                                                 minor_sections=160)))
    for name, tm in cases:
        V, F = np.asarray(tm.vertices), np.asarray(tm.faces)
        reps = 3 if len(F) < 50_000 else 1
        t_arr = _best(lambda: shapes.Mesh(V, F), reps)
        t_tm = _best(lambda: shapes.Mesh.from_trimesh(tm), reps)
        t_mg = _best(lambda: shapes.Mesh(V, F, margin=1e-4), reps)
        rows.append((name, len(F), t_arr, t_tm, t_mg))
    try:
        import pybullet_data
    except ImportError:
        pybullet_data = None
    if pybullet_data is not None:
        d = pybullet_data.getDataPath()
        for f in ("bunny.obj", "duck.obj", "sphere_smooth.obj", "soccerball.obj"):
            path = os.path.join(d, f)
            if os.path.exists(path):
                t = time.perf_counter()
                m = shapes.Mesh.from_file(path, origin="com")
                rows.append((f"pybullet_data/{f} (file)", len(m.faces), None,
                             time.perf_counter() - t, None))
    return rows


def synth_rows(quick):
    import trimesh

    import robustgrasp as rg
    from robustgrasp import _synthesis as S
    from robustgrasp import shapes
    from robustgrasp._numerics import soa_jit

    rng = np.random.default_rng(0)
    V = np.concatenate([rng.normal(size=(4, 3)), 0.02 * rng.normal(size=(4, 3))], axis=1)
    W = rg.WrenchSet.from_vertices(np.concatenate([V, -V]))
    mu = 0.5
    sphere = shapes.Sphere(0.05)
    ico = shapes.Mesh.from_trimesh(trimesh.creation.icosphere(subdivisions=4, radius=0.05))
    rows = []
    for k in (3, 4):
        H, C, A = rg.Hybrid, rg.CEM, rg.Adam
        opts = dict(search=H(C(256, 3), A(steps=10)) if k == 3 else
                    H(C(128, 2), A(steps=5, n_starts=4)))
        if not quick:
            opts = dict(search=H(C(1024, 6), A(steps=40)) if k == 3 else
                        H(C(512, 4), A(steps=20, n_starts=8)))
        res = {}
        for name, shape in (("Sphere", sphere), ("icosphere (5120 faces)", ico)):
            cfg = S._make_config(shape, k, "point", math.inf, "max", "pyramid", 8, True, mu)
            mu_j = jnp.full(k, mu)

            def kernel(u, sh, w, cfg=cfg, mu_j=mu_j):  # shape and W traced, as in synthesis
                return S._evaluate(lambda q: S._make_contacts(sh, q, None, mu_j, "point"), u, w,
                                   cfg)[0]

            f = soa_jit(kernel)
            B = 1024 if k == 3 else 256
            u = shape.random_params(jax.random.PRNGKey(0), B * k).reshape(B, k, 2)
            t = time.perf_counter()
            f(u, shape, W).block_until_ready()
            t_compile = time.perf_counter() - t
            reps = 3
            rate = B / _best(lambda f=f, u=u, sh=shape: f(u, sh, W).block_until_ready(), reps)
            t = time.perf_counter()
            rg.synthesize(shape, k, W, mu=mu, seed=0, **opts)  # compiles the search
            t_cold = time.perf_counter() - t
            warm = []
            for seed in (1, 2):
                t = time.perf_counter()
                d = rg.synthesize(shape, k, W, mu=mu, seed=seed, **opts)
                warm.append(time.perf_counter() - t)
            res[name] = (rate, min(warm), t_cold, t_compile, d)
        (r_s, w_s, c_s, k_s, d_s), (r_m, w_m, c_m, k_m, d_m) = res.values()
        for name, (rate, warm, cold, comp, d) in res.items():
            rows.append((k, name, rate, warm, cold, comp, f"{d.status}, {float(d.value):.4g} N"))
        rows.append((k, "ratio mesh / sphere", r_s / r_m, w_m / w_s, c_m / c_s, k_m / k_s,
                     "cost ratios (target <= 2)"))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)

    rows = load_rows(args.quick)
    print("| mesh | faces | Mesh(vertices, faces) s | Mesh.from_trimesh / from_file s | "
          "with margin 0.1 mm s |")
    print("|---|---|---|---|---|")
    for name, nf, a, b, c in rows:
        def f(x):
            return "-" if x is None else f"{x:.3f}"
        print(f"| {name} | {nf} | {f(a)} | {f(b)} | {f(c)} |")
    print()
    rows = synth_rows(args.quick)
    print("| k | shape | exact candidates / s | warm time to certified design s | cold s | "
          "kernel compile s | design |")
    print("|---|---|---|---|---|---|---|")
    for k, name, rate, warm, cold, comp, note in rows:
        if name.startswith("ratio"):
            print(f"| {k} | {name} | {rate:.2f}x | {warm:.2f}x | {cold:.2f}x | {comp:.2f}x | "
                  f"{note} |")
        else:
            print(f"| {k} | {name} | {rate:,.0f} | {warm:.2f} | {cold:.1f} | {comp:.1f} | "
                  f"{note} |")


if __name__ == "__main__":
    main()
