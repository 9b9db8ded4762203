"""Simulated grasp cases per second: MJX on CPU (jax.vmap) vs C MuJoCo (mujoco.rollout, threads).

One run of the same cases on both backends (Example 1's ellipse, two fingers, the same convex
mesh model so that both collide the same geometry), compile time reported apart from the run.
Then spatial grasps on C MuJoCo (3 fingers on a sphere primitive, on a superquadric mesh, and 3
soft fingers), with the time of the worst-case stiffness search and of the Theorem-1 hull LPs
(scipy HiGHS, one per case) next to the simulation's.
Run on purpose: ``python benchmarks/bench_sim.py [n_cases]``.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np


def _scene():
    import robustgrasp as rg
    from robustgrasp import shapes

    a, b = 0.05, 0.025
    t = 1.0 / math.hypot(a, b)
    x0, y0 = a * a * t, b * b * t
    pts = np.array([[-x0, y0], [-x0, -y0]])
    nrm = np.array([[1.0, -1.0], [1.0, 1.0]]) / math.sqrt(2.0)
    c = rg.Contacts.planar(pts, nrm, mu=1.5)
    E = np.asarray(rg.null_space(rg.grasp_matrix(c)))[:, 0]
    return c, E * 8.0 / E[1], shapes.Ellipse(a, b)


def main(n_cases: int = 64, chunk_size: int = 32, print_table: bool = True,
         spatial_rows: bool = True) -> list[dict]:
    """Time both backends on ``n_cases`` cases (n_cases / 4 stiffness draws x 4 torques).

    Returns:
        rows: dicts with backend, cases, compile_s, run_s, cases_per_s, steps_per_s, held.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    from robustgrasp import sim

    c, f0, shape = _scene()
    n_w = 4
    n_s = max(1, n_cases // n_w)
    ws = np.c_[np.zeros((n_w, 2)), np.linspace(0.01, 0.03, n_w)]
    settings = sim.SimSettings(object_geom="mesh", mesh_points=48)
    rows = []
    for backend in ("mujoco", "mjx"):
        rep = sim.verify(
            (c, f0, shape), None, wrench_points=ws, n_stiffness=n_s, n_worst=0,
            stiffness_ratio=10.0,
            backend=backend, settings=settings, check_bound=False, chunk_size=chunk_size,
        )
        t = rep.timings
        rows.append(
            dict(
                backend=backend if backend == "mjx" else f"mujoco ({os.cpu_count()} threads)",
                cases=t["n_cases"],
                compile_s=t["compile_s"],
                run_s=t["run_s"],
                cases_per_s=t["cases_per_s"],
                steps_per_s=t["cases_per_s"] * settings.n_steps,
                held=int(rep.held.sum()),
            )
        )
    # the spatial rows compile the bound (tens of s): not in the quick smoke run (n_cases < 64)
    spatial = _spatial_rows(n_cases) if spatial_rows and n_cases >= 64 else []
    if print_table:
        print(f"{settings.n_steps} steps per case (dt {settings.timestep:g} s), mesh object\n")
        print("| backend | cases | compile [s] | run [s] | cases/s | steps/s | held |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['backend']} | {r['cases']} | {r['compile_s']:.1f} | {r['run_s']:.2f} | "
                f"{r['cases_per_s']:.1f} | {r['steps_per_s']:.3g} | {r['held']} |"
            )
        if spatial:
            print("\nSpatial grasps, C MuJoCo rollout (all threads), W = 64-vertex box\n")
            print("| grasp | cases | sim cases/s | worst-corner search [s] | hull LPs [s] | held |")
            print("|---|---|---|---|---|---|")
            for r in spatial:
                print(f"| {r['grasp']} | {r['cases']} | {r['cases_per_s']:.1f} | "
                      f"{r['worst_s']:.2f} | {r['bound_s']:.2f} | {r['held']} |")
    return rows + spatial


def _spatial_rows(n_cases):
    import time

    import robustgrasp as rg
    from robustgrasp import shapes, sim

    half = np.array([1.0, 1, 1, 0.02, 0.02, 0.02])
    W = rg.WrenchSet.box(-half, half)
    u = np.array([[0.0, 0.5], [1 / 3, 0.55], [2 / 3, 0.45]])
    grasps = [
        ("sphere, 3 point fingers", shapes.Sphere(0.04), "point"),
        ("superquadric mesh, 3 point fingers",
         shapes.Superquadric(np.array([0.04, 0.035, 0.03]), np.array([4.0, 4.0])), "point"),
        ("sphere, 3 soft fingers", shapes.Sphere(0.04), "soft"),
    ]
    rows = []
    n_draws = max(1, n_cases // 64)
    for name, shape, model in grasps:
        c = shape.contacts(u, 0.8, model=model, torsion=0.005)
        E = np.asarray(rg.null_space(rg.grasp_matrix(c)))
        f0 = E @ np.linalg.lstsq(E[c.normal_index], np.ones(c.k), rcond=None)[0]
        f0 = 20.0 * f0 / np.max(f0[c.normal_index])  # an equilibrium squeeze, not a design
        kw = dict(torsion_scale=0.04**2) if model == "soft" else {}
        t0 = time.perf_counter()
        sim.worst_stiffness(c, f0, np.asarray(W.vertices), 10.0, n=4)
        worst_s = time.perf_counter() - t0
        rep = sim.verify((c, f0, shape), W, n_stiffness=n_draws, n_worst=0, n_interior=0,
                         stiffness_ratio=10.0, check_bound=False, **kw)
        chk = dict(wrench_points=rep.wrenches[:8], sigmas=rep.sigmas[:1], stiffness_ratio=10.0,
                   **kw)
        sim.verify((c, f0, shape), None, check_bound=True, **chk)  # compiles the bound
        t0 = time.perf_counter()
        sim.verify((c, f0, shape), None, check_bound=True, **chk)
        t1 = time.perf_counter()
        sim.verify((c, f0, shape), None, check_bound=False, **chk)
        bound_s = (2 * t1 - t0 - time.perf_counter()) * 64 / 8  # per 64 cases, warm
        rows.append(dict(grasp=name, cases=rep.timings["n_cases"],
                         cases_per_s=rep.timings["cases_per_s"], worst_s=worst_s,
                         bound_s=bound_s, held=int(rep.held.sum())))
    return rows


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 64)
