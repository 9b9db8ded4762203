"""Larger physics validation of the bound and of robust preloads (prints a markdown table).

    python scripts/validate_sim.py [--draws 32] [--backend mujoco]

Rows: Theorem 1 (a 3-finger ellipse grasp, box W: force changes of held cases in the bound),
Lemma 5.1 (certified 1.25x minimal preloads hold: 3-finger grasp and Example 6), the converse
(0.8x minimal preload: certify's witness fails in simulation), and Example 1's paper segment.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def _example1(mu=1.5):
    import robustgrasp as rg

    a, b = 0.05, 0.025
    t = 1.0 / math.hypot(a, b)
    x0, y0 = a * a * t, b * b * t
    pts = np.array([[-x0, y0], [-x0, -y0]])
    nrm = np.array([[1.0, -1.0], [1.0, 1.0]]) / math.sqrt(2.0)
    return rg.Contacts.planar(pts, nrm, mu=mu)


def _three_finger():
    import robustgrasp as rg

    a, b = 0.05, 0.025
    s = np.array([0.3, 2.3, 4.1])
    pts = np.stack([a * np.cos(s), b * np.sin(s)], -1)
    nrm = -np.stack([np.cos(s) / a, np.sin(s) / b], -1)
    return rg.Contacts.planar(pts, nrm, mu=0.8)


def main(draws: int = 32, backend: str = "mujoco", kappa: float = 10.0) -> list[dict]:
    import jax

    jax.config.update("jax_enable_x64", True)
    import robustgrasp as rg
    from robustgrasp import shapes, sim

    ell = shapes.Ellipse(0.05, 0.025)
    rows = []

    def row(name, rep, expect):
        t = rep.timings
        held = rep.held
        rows.append(
            dict(
                check=name,
                cases=rep.status.size,
                held=int(held.sum()),
                slipped=int(rep.slipped.sum()),
                broke=int(rep.broke.sum()),
                in_bound=f"{int(rep.in_bound[held].sum())}/{int(held.sum())}",
                max_rel_dist=float(np.max((rep.bound_distance / rep.bound_tol)[held]))
                if held.any()
                else float("nan"),
                max_slip_held=float(rep.slip[held].max()) if held.any() else float("nan"),
                expect=expect,
                ok=None,
                cases_per_s=t["cases_per_s"],
            )
        )
        return rows[-1]

    # Theorem 1 + Lemma 5.1, 3-finger grasp
    c3 = _three_finger()
    W3 = rg.WrenchSet.box([-0.5, -0.5, -0.01], [0.5, 0.5, 0.01])
    f3 = np.asarray(rg.min_preload(c3, W3, stiffness_ratio=kappa).forces)
    rep = sim.verify((c3, 1.25 * f3, ell), W3, n_stiffness=draws, stiffness_ratio=kappa,
                     n_interior=8, backend=backend, seed=1)
    r = row("Thm 1 + Lemma 5.1: 3 fingers, 1.25x min preload", rep, "all held, all in bound")
    r["ok"] = rep.all_held and bool(np.all(rep.in_bound))

    # Lemma 5.1, Example 6
    c1 = _example1()
    W6 = rg.WrenchSet.box([0, 0, 0.01], [0, 0, 0.03])
    f6 = np.asarray(rg.min_preload(c1, W6, stiffness_ratio=kappa).forces)
    rep = sim.verify((c1, 1.25 * f6, ell), W6, n_stiffness=draws, stiffness_ratio=kappa,
                     n_interior=4, backend=backend, seed=2)
    r = row("Lemma 5.1: Example 6, 1.25x min preload", rep, "all held, all in bound")
    r["ok"] = rep.all_held and bool(np.all(rep.in_bound))

    # converse: witnesses at 0.8x
    for name, c, W, f in (("3 fingers", c3, W3, f3), ("Example 6", c1, W6, f6)):
        cert = rg.certify(c, 0.8 * f, W, stiffness_ratio=kappa)
        ws = np.asarray(cert.witness_sigma, float)
        rep = sim.verify((c, 0.8 * f, ell), W, sigmas=[ws / ws.min() * 1e5],
                         wrenches=[cert.witness_w], stiffness_ratio=kappa, backend=backend)
        r = row(f"converse: {name}, 0.8x, certify's witness", rep, "slips or breaks")
        r["ok"] = not rep.held.any()
        # and random draws at 0.8x: how often does physics find the failure?
        rep = sim.verify((c, 0.8 * f, ell), W, n_stiffness=draws, stiffness_ratio=kappa,
                         n_interior=0, backend=backend, seed=3)
        r = row(f"0.8x {name}, random draws (informative)", rep, "some fail")
        r["ok"] = not rep.all_held

    print(f"backend {backend}, kappa {kappa:g}, {draws} draws per row\n")
    print("| check | cases | held | slipped | broke | in bound (held) | max dist/tol (held) "
          "| max slip held [m] | expected | ok | cases/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['check']} | {r['cases']} | {r['held']} | {r['slipped']} | {r['broke']} | "
              f"{r['in_bound']} | {r['max_rel_dist']:.3f} | {r['max_slip_held']:.1e} | "
              f"{r['expect']} | {'yes' if r['ok'] else 'NO'} | {r['cases_per_s']:.0f} |")
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--draws", type=int, default=32)
    p.add_argument("--backend", default="mujoco", choices=["mujoco", "mjx", "auto"])
    p.add_argument("--kappa", type=float, default=10.0)
    a = p.parse_args()
    t0 = time.perf_counter()
    main(a.draws, a.backend, a.kappa)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")
