"""Benchmark of the bound engine against its baselines (run on purpose: ``make bench``).

Grasps per second of the jitted, vmapped engine (all basic solutions of every grasp at every wrench
vertex, float64) against, in the same run, (a) a plain numpy loop computing the same basic
solutions and (b) the paper's Appendix C route (sphere arrangement + LPs, ``bound_pieces``).
Compile time is reported apart from run time (``.lower().compile()``, then the best of repeated
``block_until_ready`` runs).

``--baseline PATH`` (another checkout's ``src``, or ``ROBUSTGRASP_BASELINE_SRC``) adds a same-run
A/B table of the engine alone: each case in fresh interpreters, alternating between this tree and
the baseline (``benchmarks/_ab.py``), best of ``--rounds`` (default 3) per side.
"""

from __future__ import annotations

import time

import numpy as np


def appendix_c_route(Gbar_batch, W):
    """Time the paper's Appendix C algorithm (:func:`robustgrasp.bound_pieces`) per grasp.

    For each grasp: the occupied quadrants once (they do not depend on the wrench), then the
    pieces for every wrench vertex, and the bound's points as the union of the pieces' vertices
    (the same point set as the engine's basic solutions: for kappa = inf the vertices of P_w are
    basic solutions of supports with G-bar_S invertible).

    Args:
        Gbar_batch: (B, r, D) grasp matrices.
        W: (n_w, r) wrench vertices (the same for every grasp).

    Returns:
        dict with ``seconds`` (total wall time), ``grasps_per_s``, ``seconds_per_grasp``,
        ``n_lp`` (LPs solved in all) and ``n_vertices`` (B,) distinct vertices per grasp (summed
        over wrenches).
    """
    import robustgrasp as rg

    Gbar_batch = np.asarray(Gbar_batch, dtype=np.float64)
    W = np.asarray(W, dtype=np.float64)
    n_lp, n_vert = 0, []
    t0 = time.perf_counter()
    for G in Gbar_batch:
        Q = rg.occupied_quadrants(G)
        nv = 0
        for w in W:
            P = rg.bound_pieces(G, w, quadrants=Q)
            n_lp += P.n_lp
            nv += len(P.vertices)
        n_vert.append(nv)
    dt = time.perf_counter() - t0
    B = len(Gbar_batch)
    return dict(
        seconds=dt,
        grasps_per_s=B / dt,
        seconds_per_grasp=dt / B,
        n_lp=n_lp,
        n_vertices=np.array(n_vert),
    )


def _random_planar(rng, batch, k):
    import robustgrasp as rg

    out = []
    for _ in range(batch):
        p = rng.uniform(-1, 1, (k, 2))
        a = rng.uniform(0, 2 * np.pi, k)
        n = np.stack([np.cos(a), np.sin(a)], axis=1)
        out.append(np.asarray(rg.grasp_matrix(rg.Contacts.planar(p, n, mu=1.0))))
    return np.stack(out)


def _random_spatial(rng, batch, k):
    import robustgrasp as rg

    out = []
    for _ in range(batch):
        p = rng.normal(size=(k, 3))
        n = -p + 0.3 * rng.normal(size=(k, 3))
        out.append(np.asarray(rg.grasp_matrix(rg.Contacts.spatial(p, n, mu=1.0))))
    return np.stack(out)


def numpy_loop(Gbar_batch, W):
    """Baseline (a): the same basic solutions with numpy, one grasp and one support at a time."""
    import itertools

    from robustgrasp._numerics import singular_tol

    tol = singular_tol(np.float64)
    t0 = time.perf_counter()
    out = []
    for G in Gbar_batch:
        r, D = G.shape
        pts = np.zeros((W.shape[0], len(list(itertools.combinations(range(D), r))), D))
        for n, S in enumerate(itertools.combinations(range(D), r)):
            M = G[:, S]
            if abs(np.linalg.det(M)) <= tol * np.prod(np.linalg.norm(M, axis=0)):
                continue
            pts[:, n, list(S)] = -np.linalg.solve(M, W.T).T
        out.append(pts)
    dt = time.perf_counter() - t0
    return dict(seconds=dt, grasps_per_s=len(Gbar_batch) / dt, points=np.array(out))


def engine(Gbar_batch, W, repeats=3):
    """The jitted, vmapped engine: returns compile seconds, best run seconds, grasps/s."""
    import jax
    import jax.numpy as jnp

    import robustgrasp as rg

    G = jnp.asarray(Gbar_batch)
    Wj = jnp.asarray(W)
    fn = jax.jit(jax.vmap(lambda g: rg.polyhedral_bound(g, Wj).points))
    t0 = time.perf_counter()
    compiled = fn.lower(G).compile()
    t_compile = time.perf_counter() - t0
    compiled(G).block_until_ready()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(G)
        out.block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return dict(compile=t_compile, seconds=best, grasps_per_s=len(G) / best, points=np.asarray(out))


def _box_vertices(r, n, rng):
    if r == 3:
        return np.array(
            [[sx, sy, 0.1 * st] for sx in (-1, 1) for sy in (-1, 1) for st in (-1, 1)], float
        )
    return rng.uniform(-1, 1, (n, r)) * np.array([1, 1, 1, 0.1, 0.1, 0.1])


def main(quick: bool = False):
    """Run all cases; print and return the markdown table rows."""
    import jax

    jax.config.update("jax_enable_x64", True)
    rng = np.random.default_rng(0)
    cases = [
        ("planar k=3", _random_planar, 3, 3, 2_000 if quick else 10_000, 200, 5),
        ("planar k=6", _random_planar, 6, 3, 200 if quick else 1_000, 20, 0),
        ("spatial k=4", _random_spatial, 4, 6, 100 if quick else 1_000, 5, 0),
    ]
    rows = [
        "| case | supports | grasps | engine grasps/s | compile s | numpy loop grasps/s | "
        "engine / numpy | Appendix C grasps/s | engine / Appendix C |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, make, k, r, B, n_np, n_app in cases:
        G = make(rng, B, k)
        W = _box_vertices(r, 8, rng)
        e = engine(G, W)
        a = numpy_loop(G[:n_np], W)
        # same points where the support is non-singular (the engine fills the others with a
        # valid point of P_w; the loop leaves zeros)
        ok = np.any(a["points"] != 0, axis=-1)
        np.testing.assert_allclose(e["points"][:n_np][ok], a["points"][ok], rtol=1e-7, atol=1e-7)
        if n_app:
            c = appendix_c_route(G[:n_app], W)
            app, ratio = f"{c['grasps_per_s']:.3g}", f"{e['grasps_per_s'] / c['grasps_per_s']:.3g}x"
        else:
            app, ratio = "-", "-"
        import math

        rows.append(
            f"| {name}, 8 wrench vertices, float64 | {math.comb(G.shape[2], r)} | {B} | "
            f"{e['grasps_per_s']:.3g} | {e['compile']:.2f} | {a['grasps_per_s']:.3g} | "
            f"{e['grasps_per_s'] / a['grasps_per_s']:.0f}x | {app} | {ratio} |"
        )
        print(rows[-1], flush=True)
    return rows


AB_SNIPPET = r"""
import json
import jax
import numpy as np
jax.config.update("jax_enable_x64", True)
import bench_bound as bb
rng = np.random.default_rng(0)
G = bb.{MAKE}(rng, {B}, {K})
W = bb._box_vertices({R}, 8, rng)
e = bb.engine(G, W, repeats=5)
print(json.dumps(dict(rate=e["grasps_per_s"], compile=e["compile"],
                      checksum=float(np.abs(e["points"]).sum()))))
"""


def main_ab(argv):
    """The engine alone, this tree against a baseline tree, same run (fresh processes)."""
    from _ab import ab, baseline_src, load_average

    quick = "--quick" in argv
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 3
    base = baseline_src(argv)
    cases = [("planar k=3", "_random_planar", 3, 3, 2_000 if quick else 10_000),
             ("planar k=6", "_random_planar", 6, 3, 200 if quick else 1_000),
             ("spatial k=4", "_random_spatial", 4, 6, 100 if quick else 1_000)]
    rows = ["| case | grasps | this tree grasps/s | baseline grasps/s | this / baseline | "
            "compile s (this / baseline) | checksum rel. diff |", "|---|---|---|---|---|---|---|"]
    for name, make, k, r, B in cases:
        code = (AB_SNIPPET.replace("{MAKE}", make).replace("{B}", str(B))
                .replace("{K}", str(k)).replace("{R}", str(r)))
        res = ab(code, base, rounds, "rate", better=max)
        new, old = res["new"], res["base"]
        if old is None:
            rows.append(f"| {name} | {B} | {new['rate']:.3g} | - | - | {new['compile']:.2f} | - |")
            continue
        d = abs(new["checksum"] - old["checksum"]) / max(abs(old["checksum"]), 1e-300)
        rows.append(f"| {name} | {B} | {new['rate']:.3g} | {old['rate']:.3g} | "
                    f"{new['rate'] / old['rate']:.2f}x | {new['compile']:.2f} / "
                    f"{old['compile']:.2f} | {d:.1e} |")
        print(rows[-1], flush=True)
    rows.append("")
    rows.append(f"machine shared with other jobs (load average {load_average()} at the end); "
                f"best of {rounds} alternating fresh processes per side")
    return rows


if __name__ == "__main__":
    import sys

    if "--baseline" in sys.argv or "--ab" in sys.argv:
        print("\n".join(main_ab(sys.argv[1:])))
    else:
        print("\n".join(main(quick="--quick" in sys.argv)))
