"""Benchmark: the cost of designing with margins vs the plain minimal-preload design, same run.

For the planar ellipse (a = 0.05, b = 0.025 m, k = 3, |W| = 8) and a spatial sphere (r = 0.04 m,
k = 3, |W| = 64, pyramid cones with 8 facets), kappa = inf, mu = 0.5, hybrid search, both warm
(the second of two identical runs; compile excluded):

* plain: ``synthesize(...)``;
* load + friction: ``margins=MarginSpec(load_factor=1.5, friction_factor=1.25)`` -- the same
  search on 1.5 W and mu / 1.25, plus the margins report;
* + placement: also ``placement_tolerance`` (1 mm planar, 2 mm spatial) with
  ``placement_samples`` perturbed placements per candidate (each candidate costs that many
  LPs), the robust preload re-solve (HiGHS) and the sampled placement check.

Columns: wall time of the search and of the whole call (the margin step -- preload re-solve and
margins report -- included), candidates scored per second by the search (LP solves per second
in brackets), the required preload and its increase over the plain design, and the time spent
in the margins report alone (``rg.margins`` on the final design with 64 placement samples at the
same delta, the sampled-tolerance bisection included; the placement column is from it).

Run: ``python benchmarks/bench_margins.py`` (``--quick``: smaller searches).
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import robustgrasp as rg  # noqa: E402
from robustgrasp import shapes  # noqa: E402


def run(shape, k, W, spec, kw):
    t = time.perf_counter()
    d = rg.synthesize(shape, k, W, margins=spec, **kw)
    dt = time.perf_counter() - t
    return d, dt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    n_samples, n_iters, steps = (256, 4, 20) if args.quick else (1024, 10, 150)
    kw = dict(mu=0.5, search=rg.Hybrid(rg.CEM(n_samples=n_samples, n_iters=n_iters),
                                       rg.Adam(steps=steps)), seed=0)
    problems = [
        ("ellipse k=3", shapes.Ellipse(0.05, 0.025), 3,
         rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02]), 1e-3, {}),
        ("sphere k=3", shapes.Sphere(0.04), 3,
         rg.WrenchSet.box([-1.0] * 3 + [-0.02] * 3, [1.0] * 3 + [0.02] * 3), 2e-3,
         dict(cone="pyramid", facets=8)),
    ]
    print("| problem | design | search / total s | candidates / s (LP / s) | preload N | x plain | "
          "load capacity | friction factor | placement (sampled) | margins report s |", flush=True)
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, shape, k, W, delta, extra in problems:
        specs = [
            ("plain", None, 1),
            ("load 1.5, mu / 1.25", rg.MarginSpec(load_factor=1.5, friction_factor=1.25), 1),
            (f"+ placement {delta * 1e3:g} mm", rg.MarginSpec(
                load_factor=1.5, friction_factor=1.25, placement_tolerance=delta,
                placement_samples=8 if args.quick else 16, check_samples=64), None),
        ]
        base = None
        for label, spec, lp_per in specs:
            kws = {**kw, **extra}
            d, _ = run(shape, k, W, spec, kws)  # warm the compile caches (search and report)
            rg.margins(d.contacts, d.preload, W, shape=d.shape, params=d.params,
                       placement_tolerance=delta, placement_samples=64)
            d, dt = run(shape, k, W, spec, kws)
            lp_per = spec.placement_samples if spec is not None and lp_per is None else 1
            cand = d.evaluations / d.time  # the search alone (d.time excludes the margin step)
            if base is None:
                base = float(d.value)
            t = time.perf_counter()
            m = rg.margins(d.contacts, d.preload, W, shape=d.shape, params=d.params,
                           placement_tolerance=delta, placement_samples=64)
            t_m = time.perf_counter() - t
            place = (f"{m.placement_tolerance * 1e3:g} mm "
                     f"{'holds' if m.placement_holds else 'fails'} (worst "
                     f"{m.placement_worst:.3g})")
            print(f"| {name} | {label} | {d.time:.2f} / {dt:.2f} | {cand:.3g} "
                  f"({cand * lp_per:.3g}) | {float(d.value):.4g} | {float(d.value) / base:.2f} | "
                  f"{m.load_capacity:.3g} | {m.friction_factor:.3g} | {place} | {t_m:.2f} |",
                  flush=True)

if __name__ == "__main__":
    main()
