"""Benchmark of the bound engine against its baselines (run on purpose: ``make bench``).

This file so far holds the Appendix C baseline; the batched-engine and numpy-loop timings are
added alongside it.
"""

from __future__ import annotations

import time

import numpy as np


def appendix_c_route(Gbar_batch, W):
    """Time the paper's Appendix C algorithm (:func:`robustgrasp.bound_pieces`) per grasp.

    For each grasp: the occupied quadrants once (they do not depend on the wrench), then the
    pieces for every wrench vertex, and the bound's points as the union of the pieces' vertices
    (the same point set as the engine's basic solutions, F2).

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


if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    rng = np.random.default_rng(0)
    G = _random_planar(rng, 20, 3)
    # 8 wrench vertices: a box of forces and torques
    W = np.array([[sx, sy, 0.1 * st] for sx in (-1, 1) for sy in (-1, 1) for st in (-1, 1)], float)
    res = appendix_c_route(G, W)
    print(
        f"Appendix C route, planar k=3, 8 wrench vertices, {len(G)} grasps: "
        f"{res['grasps_per_s']:.3f} grasps/s ({res['seconds_per_grasp'] * 1e3:.0f} ms/grasp, "
        f"{res['n_lp'] / len(G):.0f} LPs/grasp, "
        f"{res['seconds'] / res['n_lp'] * 1e3:.2f} ms/LP)"
    )
