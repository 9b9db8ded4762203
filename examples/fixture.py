"""Fixture design, end to end: a machined L-bracket held by locators and a clamp during milling.

    python examples/fixture.py [--out out/fixture] [--quick] [--no-physics]

1. The part: an aluminium L-bracket (base 100 x 40 x 10 mm, upright 10 x 40 x 60 mm), generated
   here and written as an STL in millimetres, then read back as ``shapes.Mesh`` with the torque
   origin at its centre of mass and a 3 mm margin from every sharp edge (a locator pad must not
   sit on an edge, where the contact normal is not defined).
2. The load: an end mill cuts along the top of the base. At each of a few points of the tool
   path the cutting force on the part can be any of a few directions (feed +-x, side +-y, the
   tool pressing down -z); every such force f applied at its point p gives the wrench
   (f, (p - c) x f) about the part origin c, and gravity (m g at the centre of mass, zero torque)
   is always present. W is the convex hull of those wrenches.
3. The fixture: k = 4 elements with regions where each may touch -- two locators under the base,
   one locator against the back of the upright, one clamp pressing on the top of the base.
4. ``rg.synthesize`` chooses where each element touches (inside its region) and the preloads,
   and certifies in float64 that the preload holds the part for every wrench of W and every
   contact stiffness whose ratio (stiffest / softest coordinate) is at most kappa = 10.
   Why a finite kappa: fixture elements are real springs with a known spread of stiffness, and
   kappa = inf (arbitrary stiffnesses, the paper's bound) is the limit of ever more extreme
   ones -- its worst case needs stiffness ratios of 1e5 and more, which no physical check (nor
   MuJoCo) can replay, and it costs ~20x the preload here (kappa = inf: ~12 kN on the clamp).
5. The physics check (``robustgrasp.sim``, MuJoCo): the part floats on a free joint; each
   element is a 2 mm ball on three spring-loaded slides along its contact frame; the part is a
   convex decomposition (CoACD) with an exact pad at each contact. Every vertex of W is ramped
   onto it for random stiffnesses in the kappa box and the box's worst corners: at the
   certified preload every case must hold; at 0.8x the worst corners slip or break, where the
   quasi-rigid model says they do (the certified preload is tight, not merely sufficient).
6. Pictures (``<out>.png``: the layout; ``<out>_physics.png``: the model's cone slack vs the
   simulated one per case), the loads (``<out>_loads.json``), the design (``<out>.json``, which
   ``robustgrasp verify`` reads) and the physics results (``<out>_physics.json``).

The same problem without regions is one CLI call (printed at the end).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

# the example runs from a source checkout without installation too
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))


def l_bracket_mm():
    """Vertices (mm) and outward faces of the L-bracket: the L profile in (x, z), extruded
    along y; the caps are fanned from the inner (reflex) corner, which sees every vertex."""
    profile = np.array([(0, 0), (100, 0), (100, 10), (10, 10), (10, 60), (0, 60)], float)
    depth, fan, n = 40.0, 3, 6
    V = np.concatenate([np.c_[profile[:, 0], np.zeros(n), profile[:, 1]],
                        np.c_[profile[:, 0], np.full(n, depth), profile[:, 1]]])
    F = []
    for i in range(n):
        j = (i + 1) % n
        F += [[i, n + j, j], [i, n + i, n + j]]
        if fan not in (i, j):
            F += [[fan, i, j], [n + fan, n + j, n + i]]
    return V, np.array(F)


def write_stl(path, V, F):
    """ASCII STL (no dependency needed to write one)."""
    with open(path, "w") as fh:
        fh.write("solid bracket\n")
        for a, b, c in V[F]:
            n = np.cross(b - a, c - a)
            n = n / np.linalg.norm(n)
            fh.write(f"facet normal {n[0]:.9g} {n[1]:.9g} {n[2]:.9g}\n outer loop\n")
            for p in (a, b, c):
                fh.write(f"  vertex {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}\n")
            fh.write(" endloop\nendfacet\n")
        fh.write("endsolid bracket\n")


def machining_wrenches(part, density=2700.0):
    """(m, 6) wrench vertices [N, N m] about the part origin: cutting forces along a tool path
    on the top of the base, each plus the part's weight."""
    off = part.geometry.origin_offset  # the part origin (its COM) in the file frame [m]
    path = np.array([[x, 0.020, 0.010] for x in (0.030, 0.055, 0.080)]) - off
    forces = np.array([[fx, fy, -40.0] for fx in (-60.0, 60.0) for fy in (-20.0, 20.0)])
    W = [np.concatenate([f, np.cross(p, f)]) for p in path for f in forces]
    weight = part.volume * density * 9.81
    gravity = np.array([0, 0, -weight, 0, 0, 0])  # at the COM: no torque about it
    return np.array(W) + gravity, weight


def draw(design, part, regions, out_png, tool_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(111, projection="3d")
    tri = part.vertices[part.faces] * 1000
    ax.add_collection3d(Poly3DCollection(tri, facecolor=(0.75, 0.78, 0.85, 0.35),
                                         edgecolor=(0.3, 0.3, 0.35, 0.4), lw=0.4))
    colors = ["tab:green", "tab:orange", "tab:purple"]
    for (name, r), col in zip(regions.items(), colors):
        t, _ = r.contact_triangles()
        ax.add_collection3d(Poly3DCollection(t * 1000, facecolor=col, alpha=0.35, lw=0))
        ax.plot([], [], color=col, lw=6, alpha=0.5, label=f"region: {name}")
    P = np.asarray(design.contacts.points) * 1000
    N = np.asarray(design.contacts.normals)
    f0 = np.asarray(design.preload).reshape(-1, 3)
    fmax = np.abs(f0[:, 2]).max()
    for i, (p, n, f) in enumerate(zip(P, N, f0)):
        L = 25 * f[2] / fmax
        s = p - L * n
        ax.quiver(s[0], s[1], s[2], L * n[0], L * n[1], L * n[2], color="tab:blue", lw=2)
        ax.text(*(s - 4 * n), f"{i}: {f[2]:.0f} N", fontsize=8)
    ax.scatter(*P.T, color="k", s=25, label="fixture contacts")
    tp = tool_path * 1000
    ax.plot(tp[:, 0], tp[:, 1], tp[:, 2] + 1, "r-", lw=2, label="tool path")
    ax.set_xlim(-20, 110)
    ax.set_ylim(-45, 85)
    ax.set_zlim(-30, 80)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title(f"L-bracket fixture: {design.status}, max preload {float(design.value):.0f} N",
                 fontsize=10)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)


KAPPA = 10.0  # the fixture elements' stiffness ratio (see the module docstring, step 4)
FINGER_RADIUS = 0.002  # [m] ball-ended elements, inside the 3 mm edge margin


def physics_check(design, W, quick, seed=0):
    """Simulate the certified layout at 1x and 0.8x its preload (module docstring, step 5).

    Returns:
        (report at 1x, report at 0.8x) of ``sim.verify``.
    """
    from robustgrasp import sim

    settings = sim.SimSettings(finger_radius=FINGER_RADIUS)
    kw = dict(n_stiffness=1 if quick else 4, n_worst=2 if quick else 4,
              n_interior=0 if quick else 4, stiffness_ratio=KAPPA, settings=settings, seed=seed)
    rep = sim.verify(design, W, **kw)
    rep08 = sim.verify(design, W, preload_scale=0.8, **kw)
    return rep, rep08


def physics_table(rows):
    """Markdown table of (preload label, report) rows."""
    lines = ["| preload | stiffness draws (random + worst) | cases | held | slipped | broke | "
             "worst corners failed | model agrees | Thm 1: held in bound | max slip held [m] |",
             "|" + "---|" * 10]
    for label, rep in rows:
        worst = rep.sigma_kind == "worst"
        failed = ~rep.held
        f_ref = float(np.max(rep.preload_forces[..., 2::3]))
        agree = rep.agreement(margin=0.01 * f_ref)
        ok = agree["hold/held"] + agree["fail/failed"]
        n = ok + agree["hold/failed"] + agree["fail/held"]
        slip = float(rep.slip[rep.held].max()) if rep.held.any() else float("nan")
        lines.append(
            f"| {label} | {int((~worst).sum())} + {int(worst.sum())} | {rep.status.size} | "
            f"{int(rep.held.sum())} | {int(rep.slipped.sum())} | {int(rep.broke.sum())} | "
            f"{int(failed[worst].sum())}/{int(failed[worst].size)} | {ok}/{n} | "
            f"{int(rep.in_bound[rep.held].sum())}/{int(rep.held.sum())} | {slip:.1e} |")
    return "\n".join(lines)


def draw_physics(reps, out_png):
    """The quasi-rigid model's worst cone slack per case against the simulated one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robustgrasp import sim

    fig, ax = plt.subplots(figsize=(6.5, 5))
    colors = {"held": "tab:green", "slipped": "tab:orange", "broke": "tab:red"}
    for (label, rep, c), marker in zip(reps, ["o", "^"]):
        pred = rep.predicted_slack.ravel()
        got = sim.cone_slack(c, rep.forces).min(-1).ravel()
        lab = rep.labels().ravel()
        for name, col in colors.items():
            m = lab == name
            if m.any():
                ax.scatter(pred[m], got[m], s=18, marker=marker, color=col, alpha=0.7,
                           label=f"{label}: {name} ({int(m.sum())})")
    lim = ax.get_xlim()
    ax.plot(lim, lim, "k:", lw=0.8)
    ax.axvline(0, color="k", lw=0.5)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("quasi-rigid model: worst cone slack of f0 + delta f [N]")
    ax.set_ylabel("MuJoCo: worst cone slack of the steady forces [N]")
    ax.set_title(f"L-bracket fixture in physics: W's vertices x stiffness draws (kappa = "
                 f"{KAPPA:g})", fontsize=9)
    ax.text(0.98, 0.03, "held cases lie on the diagonal (the model's forces);\n"
            "a slipped contact re-sticks inside its cone (y > 0)", transform=ax.transAxes,
            ha="right", va="bottom", fontsize=7, color="0.3")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join("out", "fixture"))
    ap.add_argument("--quick", action="store_true", help="small search (a smoke test)")
    ap.add_argument("--no-physics", action="store_true", help="skip the MuJoCo check")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import robustgrasp as rg
    from robustgrasp import shapes

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    stl = args.out + "_bracket.stl"
    write_stl(stl, *l_bracket_mm())

    # 1. the part, in metres, torque origin at its centre of mass, 3 mm off the edges
    part = shapes.Mesh.from_file(stl, units="mm", origin="com", margin=0.003)
    print(part.summary())
    off = part.geometry.origin_offset

    # 2. the machining load set
    V, weight = machining_wrenches(part)
    W = rg.WrenchSet.from_vertices(V)
    loads = args.out + "_loads.json"
    with open(loads, "w") as fh:
        json.dump(V.tolist(), fh)
    print(f"W: {len(V)} wrench vertices (cutting forces at 3 tool-path points x 4 directions, "
          f"plus the weight {weight:.3f} N), torques about the part's centre of mass")

    # 3. where each fixture element may touch (boxes are in the object frame: subtract off)
    big = np.ones(3)
    regions = {
        "locators under the base": part.region(normal=(0, 0, 1), name="underside"),
        "locator on the back": part.region(normal=(1, 0, 0), name="back of the upright"),
        "clamp on the base": part.region(normal=(0, 0, -1), box=(-big, [1, 1, 0.02] - off),
                                         name="top of the base"),
    }
    under, back, top = regions.values()
    shape, (b_under, b_back, b_top) = part.with_regions(under, back, top)
    cons = rg.Constraints(min_spacing=0.02, contact_regions={0: b_under, 1: b_under, 2: b_back,
                                                             3: b_top})

    # 4. synthesis and certificate (steel pads on aluminium: mu = 0.3)
    search = rg.Hybrid(rg.CEM(256, 3), rg.Adam(steps=10)) if args.quick else rg.Hybrid(
        rg.CEM(1024, 8), rg.Adam(steps=60))
    problem = rg.GraspProblem(shape, 4, W, mu=0.3, stiffness_ratio=KAPPA, constraints=cons)
    design = rg.synthesize(problem, search=search, seed=0)
    print(design.message)
    physics_ok = True
    if design.contacts is not None:
        names = ["locator (under)", "locator (under)", "locator (back)", "clamp (top)"]
        P = (np.asarray(design.contacts.points) + off) * 1000
        f0 = np.asarray(design.preload).reshape(-1, 3)
        print("  element          point in the file frame [mm]      preload f^n [N]")
        for name, p, f in zip(names, P, f0):
            print(f"  {name:<16} ({p[0]:6.1f}, {p[1]:6.1f}, {p[2]:6.1f})        {f[2]:8.2f}")
        tool = np.array([[x, 0.020, 0.010] for x in (0.030, 0.055, 0.080)]) - off
        draw(design, part, regions, args.out + ".png", tool)
        print(f"wrote {args.out}.png")
        from robustgrasp.cli import design_json

        with open(args.out + ".json", "w") as fh:
            json.dump(design_json(design, shape.to_dict()), fh, indent=1, default=float)
        print(f"wrote {args.out}.json")
        if not args.no_physics:
            rep, rep08 = physics_check(design, W, args.quick)
            print(f"\nphysics (MuJoCo): the certified layout under W's {len(V)} vertices"
                  + ("" if args.quick else " and 4 interior wrenches")
                  + f", stiffness ratio {KAPPA:g}")
            print(physics_table([("1.0x (certified)", rep), ("0.8x", rep08)]))
            physics_ok = rep.all_held
            print("certified preload: " + ("every case held" if physics_ok else
                                            "SOME CASES FAILED"))
            print("0.8x: " + (f"{int((~rep08.held).sum())} cases slip or break"
                              if not rep08.all_held else "every case held (not tight)"))
            draw_physics([("1.0x", rep, design.contacts), ("0.8x", rep08, design.contacts)],
                         args.out + "_physics.png")
            print(f"wrote {args.out}_physics.png")
            res = {}
            for name, r in (("1.0x", rep), ("0.8x", rep08)):
                res[name] = dict(labels=r.labels().tolist(), sigma_kind=r.sigma_kind.tolist(),
                                 predicted_slack=r.predicted_slack.tolist(),
                                 in_bound=r.in_bound.tolist(), slip=r.slip.tolist(),
                                 agreement=r.agreement(), stiffness_ratio=r.stiffness_ratio)
            with open(args.out + "_physics.json", "w") as fh:
                json.dump(res, fh, indent=1)
            print(f"wrote {args.out}_physics.json")
    print("the same load without regions, from the command line:\n"
          f"  robustgrasp synthesize --mesh {stl} --units mm --origin com --margin 0.003 "
          f"--vertices {loads} -k 4 --mu 0.3 --kappa {KAPPA:g} --json {args.out}_cli.json\n"
          f"  robustgrasp verify {args.out}_cli.json --finger-radius {FINGER_RADIUS:g}")
    return 0 if design.certified and physics_ok else 1


if __name__ == "__main__":
    sys.exit(main())
