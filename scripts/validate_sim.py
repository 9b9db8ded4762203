"""Physics validation of the bound and of robust preloads in MuJoCo (prints markdown tables).

    python scripts/validate_sim.py [--draws 4] [--worst 4] [--shapes sphere box] [--planar]
                                   [--meshes icosphere lbracket] [--meshes-only]

Spatial table (the default): one row per shape x stiffness ratio x contact model, each a fixed
grasp (contacts at hand-picked boundary parameters, mu = 0.8, W = box |f_i| <= 1 N,
|tau_i| <= 0.02 N m) with its minimal robust preload f_min from an independent HiGHS LP over the
bound's points (corner stiffness solutions at kappa = 10, basic solutions at kappa = inf):

* hold 1.1x: cases held / simulated at 1.1 f_min (random stiffness draws and the stiffness box's
  worst corners, every vertex of W);
* witness 0.8x: ``rg.certify(contacts, 0.8 f_min, W, kappa)``'s witness (w, sigma) replayed;
* worst / random 0.8x: failed cases among the worst-corner draws and among the random draws at
  0.8 f_min (random draws alone rarely fail: why a check without the corners passed 0.8x);
* Thm 1: the largest inf-norm distance from a held case's steady force change to the reference
  bound's hull, relative to the bound's size;
* model: cases where physics and the quasi-rigid model (the stiffness solution's cone slack)
  disagree, over both preloads, but for cases within 1 % of the preload of a cone (the model
  is first order).

kappa = inf rows simulate draws of ratio 100 (the kappa = inf bound contains every stiffness's
forces); their witness needs the ratio printed, too large to replay (see the README). Soft rows
draw torsional stiffnesses from [s, 10 s] x L^2 N m/rad (L = 4 cm) and use the matching
reference bound (``verify(..., torsion_scale=L**2)``).

Mesh table (``shapes.Mesh`` objects, the designs of ``tests/test_mesh_sim.py``): the same columns
for convex meshes (one MuJoCo mesh geom of the mesh's vertices) and non-convex ones (a CoACD
decomposition with an exact contact pad per contact), plus the separation of the labels: the
largest slip and released spring force (over the largest normal preload) of held cases, the
smallest released force of slipped ones, and the broken cases at 0.8x.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def _reference():
    """The independent reference of tests/test_sim.py (grasp matrix, bound maps, LPs)."""
    spec = importlib.util.spec_from_file_location(
        "test_sim_reference", os.path.join(HERE, "..", "tests", "test_sim.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def spatial_rows(draws=4, worst=4, shapes_=None, kappas=(10.0, math.inf), soft=True):
    import robustgrasp as rg
    from robustgrasp import sim

    T = _reference()
    cases = [(n, k, "point") for n in (shapes_ or list(T.SPATIAL_DESIGNS)) for k in kappas]
    if shapes_ == []:
        cases = []
    if soft:
        cases += [("sphere", k, "soft") for k in kappas]
    rows = []
    for name, kappa, model in cases:
        t0 = time.perf_counter()
        scale, kw = None, {}
        if model == "soft":
            scale = np.ones(12)
            scale[3::4] = T.SOFT_TORSION_SCALE
            kw = dict(torsion_scale=T.SOFT_TORSION_SCALE)
        shape, c, W, f, val, maps = T.spatial_design(
            name, kappa, model=model, torsion=T.SOFT_GAMMA if model == "soft" else 0.0,
            scale=scale if math.isfinite(kappa) else None,
        )
        ratio = kappa if math.isfinite(kappa) else 100.0
        settings = sim.SimSettings()
        if model == "soft":
            hold_settings = sim.SimSettings(soft_friction_scale=math.sqrt(2.0))
        else:
            hold_settings = settings
        common = dict(n_stiffness=draws, n_worst=worst, n_interior=0, stiffness_ratio=ratio,
                      check_bound=False, seed=1, **kw)
        rep11 = sim.verify((c, 1.1 * f, shape), W, settings=hold_settings, **common)
        rep08 = sim.verify((c, 0.8 * f, shape), W, settings=settings, **common)
        d, size = T.theorem1_distances(rep11, maps)
        # the witness: certify's for point contacts (the library's bound); for soft ones the
        # reference's own worst corner (the library's soft box is in SI units, not simulated)
        f08 = 0.8 * f
        if model == "point":
            cert = rg.certify(c, f08, W, stiffness_ratio=kappa)
            assert not cert.robust
            sig, w = np.asarray(cert.witness_sigma, float), np.asarray(cert.witness_w, float)
        else:
            V = np.asarray(W.vertices)
            sl = T.ref_slack(c, f08 + np.einsum("ndr,jr->njd", maps, V)).min(-1)
            n_, j = np.unravel_index(np.argmin(sl), sl.shape)
            if math.isfinite(kappa):
                import itertools

                sig = np.array(list(itertools.product((1.0, kappa), repeat=12)))[n_] * scale
            else:
                sig = None
            w = V[j]
        rel = None if sig is None else sig / (scale if scale is not None else 1.0)
        wratio = float(rel.max() / rel.min()) if sig is not None else math.inf
        if sig is not None and wratio <= 10.0 * ratio:
            base = np.max(np.abs(f08)) / (1e-3 * 0.04)
            repw = sim.verify((c, f08, shape), None, sigmas=[sig / rel.min() * base],
                              wrench_points=[w], stiffness_ratio=max(wratio, 1.0) * (1 + 1e-9),
                              check_bound=False, settings=settings, **kw)
            witness = repw.labels()[0, 0]
        else:
            witness = (f"not replayed (ratio {wratio:.0e})" if math.isfinite(wratio)
                       else "not replayed (witness needs sigma -> 0)")
        worst_rows = rep08.sigma_kind == "worst"
        fail08 = ~rep08.held
        dis = 0
        for r, f_ in ((rep11, 1.1 * f), (rep08, f08)):
            a = r.agreement(margin=0.01 * float(np.max(f_[c.normal_index])))
            dis += a["hold/failed"] + a["fail/held"]
        rows.append(dict(
            shape=name, kappa=kappa, model=model, k=c.k, f_min=val,
            hold=f"{int(rep11.held.sum())}/{rep11.held.size}",
            witness=witness,
            worst08=f"{int(fail08[worst_rows].sum())}/{fail08[worst_rows].size}",
            random08=f"{int(fail08[~worst_rows].sum())}/{fail08[~worst_rows].size}",
            thm1=float(np.max(d / size)) if d.size else float("nan"),
            model_disagree=f"{dis}/{rep11.held.size + rep08.held.size}",
            seconds=time.perf_counter() - t0,
        ))
        print(_row(rows[-1]), flush=True)
    return rows


def _mesh_reference():
    """The mesh designs of tests/test_mesh_sim.py (which reuses test_sim.py's reference)."""
    import sys

    tests = os.path.join(HERE, "..", "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    spec = importlib.util.spec_from_file_location(
        "test_mesh_sim_reference", os.path.join(tests, "test_mesh_sim.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MESH_ROWS = [("icosphere", 10.0), ("box", 10.0), ("hull", 10.0), ("lbracket", 10.0),
             ("union", 10.0), ("icosphere", math.inf), ("lbracket", math.inf)]


def mesh_rows(draws=4, worst=4, names=None):
    """Rows of the mesh table: the designs of tests/test_mesh_sim.py (point contacts, mu = 0.8,
    the same W), their minimal preload by the reference LP, simulated as :func:`spatial_rows`
    does, plus the scene kind and the slip / break separation of the labels."""
    import robustgrasp as rg
    from robustgrasp import sim

    M = _mesh_reference()
    rows = []
    for name, kappa in MESH_ROWS:
        if names is not None and name not in names:
            continue
        t0 = time.perf_counter()
        m, c, f, val, maps = M.mesh_design(name, kappa)
        W = M.W
        ratio = kappa if math.isfinite(kappa) else 100.0
        common = dict(n_stiffness=draws, n_worst=worst, n_interior=0, stiffness_ratio=ratio,
                      check_bound=False, seed=1)
        rep11 = sim.verify((c, 1.1 * f, m), W, **common)
        rep08 = sim.verify((c, 0.8 * f, m), W, **common)
        d, size = M.theorem1_distances(rep11, maps)
        f08 = 0.8 * f
        cert = rg.certify(c, f08, W, stiffness_ratio=kappa)
        sig, w = np.asarray(cert.witness_sigma, float), np.asarray(cert.witness_w, float)
        wratio = float(sig.max() / sig.min())
        if wratio <= 10.0 * ratio:
            L = float(np.max(np.linalg.norm(np.asarray(c.points), axis=1)))
            base = np.max(np.abs(f08)) / (1e-3 * L)
            repw = sim.verify((c, f08, m), None, sigmas=[sig / sig.min() * base], wrench_points=[w],
                              stiffness_ratio=max(wratio, 1.0) * (1 + 1e-9), check_bound=False)
            witness = repw.labels()[0, 0]
        else:
            witness = f"not replayed (ratio {wratio:.0e})"
        worst_rows = rep08.sigma_kind == "worst"
        fail08 = ~rep08.held
        dis = 0
        rel_held, rel_slip, slip_held = [], [], []
        for r, f_ in ((rep11, 1.1 * f), (rep08, f08)):
            a = r.agreement(margin=0.01 * float(np.max(f_[c.normal_index])))
            dis += a["hold/failed"] + a["fail/held"]
            rel = r.released_force.max(-1) / float(np.max(f_[c.normal_index]))
            rel_held += rel[r.held].tolist()
            rel_slip += rel[r.slipped].tolist()
            slip_held += r.slip.max(-1)[r.held].tolist()
        pieces = (sim.convex_pieces(m, sim.SimSettings().coacd_threshold)
                  if not m.is_convex else None)
        scene = "mesh geom" if pieces is None else f"CoACD {len(pieces)} + pads"
        rows.append(dict(
            shape=f"{name} ({len(m.faces)} faces)", scene=scene, kappa=kappa, k=c.k, f_min=val,
            hold=f"{int(rep11.held.sum())}/{rep11.held.size}", witness=witness,
            worst08=f"{int(fail08[worst_rows].sum())}/{fail08[worst_rows].size}",
            random08=f"{int(fail08[~worst_rows].sum())}/{fail08[~worst_rows].size}",
            thm1=float(np.max(d / size)) if d.size else float("nan"),
            model_disagree=f"{dis}/{rep11.held.size + rep08.held.size}",
            slip_held=max(slip_held) if slip_held else float("nan"),
            rel_held=max(rel_held) if rel_held else float("nan"),
            rel_slip=min(rel_slip) if rel_slip else float("nan"),
            n_broke=int(rep08.broke.sum()),
            seconds=time.perf_counter() - t0,
        ))
        print(_mesh_row(rows[-1]), flush=True)
    return rows


_MESH_HEAD = ("| mesh | scene | kappa | k | f_min [N] | hold 1.1x | witness 0.8x "
              "| worst 0.8x failed | random 0.8x failed | Thm 1 max dist / size "
              "| model vs physics disagree "
              "| held: max slip [m] | held: max release / f0 | slipped: min release / f0 "
              "| broke 0.8x | s |\n" + "|" + "---|" * 16)


def _mesh_row(r):
    kap = "inf" if math.isinf(r["kappa"]) else f"{r['kappa']:g}"
    return (f"| {r['shape']} | {r['scene']} | {kap} | {r['k']} | {r['f_min']:.4g} | {r['hold']} "
            f"| {r['witness']} | {r['worst08']} | {r['random08']} | {r['thm1']:.2e} "
            f"| {r['model_disagree']} | {r['slip_held']:.1e} | {r['rel_held']:.1e} "
            f"| {r['rel_slip']:.2g} | {r['n_broke']} | {r['seconds']:.0f} |")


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


def planar_rows(draws: int = 32, backend: str = "mujoco", kappa: float = 10.0) -> list[dict]:
    """The planar table: Theorem 1 / Lemma 5.1 on a 3-finger ellipse grasp and Example 6, the
    converse on both, Example 1."""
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
    f3 = np.asarray(rg.min_preload(c3, W3, stiffness_ratio=kappa, objective="sum").forces)
    rep = sim.verify((c3, 1.25 * f3, ell), W3, n_stiffness=draws, stiffness_ratio=kappa,
                     n_interior=8, backend=backend, seed=1)
    r = row("Thm 1 + Lemma 5.1: 3 fingers, 1.25x min preload", rep, "all held, all in bound")
    r["ok"] = rep.all_held and bool(np.all(rep.in_bound))

    # Lemma 5.1, Example 6
    c1 = _example1()
    W6 = rg.WrenchSet.box([0, 0, 0.01], [0, 0, 0.03])
    f6 = np.asarray(rg.min_preload(c1, W6, stiffness_ratio=kappa, objective="sum").forces)
    rep = sim.verify((c1, 1.25 * f6, ell), W6, n_stiffness=draws, stiffness_ratio=kappa,
                     n_interior=4, backend=backend, seed=2)
    r = row("Lemma 5.1: Example 6, 1.25x min preload", rep, "all held, all in bound")
    r["ok"] = rep.all_held and bool(np.all(rep.in_bound))

    # converse: witnesses at 0.8x
    for name, c, W, f in (("3 fingers", c3, W3, f3), ("Example 6", c1, W6, f6)):
        cert = rg.certify(c, 0.8 * f, W, stiffness_ratio=kappa)
        ws = np.asarray(cert.witness_sigma, float)
        rep = sim.verify((c, 0.8 * f, ell), W, sigmas=[ws / ws.min() * 1e5],
                         wrench_points=[cert.witness_w], stiffness_ratio=kappa, backend=backend)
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




_HEAD = ("| shape | kappa | model | k | f_min [N] | hold 1.1x | witness 0.8x | worst 0.8x failed "
         "| random 0.8x failed | Thm 1 max dist / size | model vs physics disagree | s |\n"
         "|---|---|---|---|---|---|---|---|---|---|---|---|")


def _row(r):
    kap = "inf" if math.isinf(r["kappa"]) else f"{r['kappa']:g}"
    return (f"| {r['shape']} | {kap} | {r['model']} | {r['k']} | {r['f_min']:.4g} | {r['hold']} "
            f"| {r['witness']} | {r['worst08']} | {r['random08']} | {r['thm1']:.2e} "
            f"| {r['model_disagree']} | {r['seconds']:.0f} |")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--draws", type=int, default=4, help="random stiffness draws per row")
    p.add_argument("--worst", type=int, default=4, help="worst-case corners per row")
    p.add_argument("--shapes", nargs="*", default=None,
                   help="subset of the spatial shapes (none: soft rows only)")
    p.add_argument("--no-soft", action="store_true")
    p.add_argument("--planar", action="store_true", help="also the planar table (32 draws)")
    p.add_argument("--meshes", nargs="*", default=None,
                   help="subset of the mesh rows (icosphere box hull lbracket union; none: no "
                        "mesh table)")
    p.add_argument("--meshes-only", action="store_true", help="only the mesh table")
    a = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    if a.planar:
        planar_rows()
        print()
    print(f"{a.draws} random draws + {a.worst} worst corners per row, x 64 W vertices\n")
    rows = []
    if not a.meshes_only:
        print(_HEAD)
        rows = spatial_rows(a.draws, a.worst, a.shapes, soft=not a.no_soft)
    if a.meshes is None or a.meshes:
        print("\n" + _MESH_HEAD)
        rows += mesh_rows(a.draws, a.worst, a.meshes)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return rows


if __name__ == "__main__":
    main()
