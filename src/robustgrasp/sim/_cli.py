"""``robustgrasp verify design.json``: simulate a design and print a summary table.

The design file (JSON)::

    {
      "dim": 2,                          # 2 planar, 3 spatial
      "model": "point",                  # contact model: "point", "soft" or "frictionless"
      "points": [[x, y], ...],           # (k, d) contact points, object frame [m]
      "normals": [[nx, ny], ...],        # (k, d) inward normals
      "mu": 0.8,                         # scalar or (k,)
      "tangents": [[...], ...],          # optional (k, 3) t1 of each contact frame (spatial):
                                         # the fingers' stiffness axes (default: the frame rule
                                         # of rg.Contacts.spatial)
      "torsion": 0.005,                  # optional soft-finger gamma [m] (model "soft")
      "preload": [f1t, f1n, ...],        # (D,) preload in contact coordinates [N]
      "shape": {"type": "Ellipse", "a": 0.05, "b": 0.025},   # a robustgrasp.shapes class, or
                                         # {"type": "Mesh", "file": "part.stl", "units": "mm",
                                         #  "origin": "com", "margin": 0.003} (a mesh file)
      "wrench_vertices": [[fx, fy, tau], ...],               # (m, r) vertices of W
      "stiffness_ratio": 10              # optional default for --stiffness-ratio
    }

Wire-up (the main CLI owns the sub-command): ``add_verify_arguments(subparser)`` then
``verify_main(args)``; ``verify_main(["design.json", ...])`` also parses a list of strings.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

__all__ = ["add_verify_arguments", "load_design", "verify_main"]


def add_verify_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``verify`` arguments to ``parser`` (a sub-command parser or a fresh one)."""
    parser.add_argument("design", help="design JSON file (see robustgrasp.sim._cli)")
    parser.add_argument("--n-stiffness", type=int, default=8, help="stiffness draws (default 8)")
    parser.add_argument(
        "--stiffness-ratio", type=float, default=None,
        help="kappa of the draws (default: the file's, else 10)",
    )
    parser.add_argument("--n-interior", type=int, default=4, help="random interior wrenches")
    parser.add_argument(
        "--n-worst", type=int, default=4,
        help="worst-case stiffness corners added to the draws (the cases that discriminate)",
    )
    parser.add_argument(
        "--torsion-scale", type=float, default=1.0,
        help="soft fingers: torsional stiffness box x this [m^2] (e.g. L^2 for a physical one)",
    )
    parser.add_argument(
        "--backend", choices=["auto", "mujoco", "mjx"], default="auto",
        help="auto: C MuJoCo on CPU, MJX on GPU/TPU",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preload-scale", type=float, default=1.0)
    parser.add_argument("--stiffness", type=float, default=None, help="base stiffness s [N/m]")
    parser.add_argument(
        "--finger-radius", type=float, default=None,
        help="finger sphere radius [m] (default 3 mm; on a non-convex mesh a finger must keep "
             "clear of the part's other walls)",
    )
    parser.add_argument("--json-out", default=None, help="write the per-case results here")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def load_design(path_or_dict):
    """(Scene, wrench vertices (m, r), file's stiffness_ratio or None) from a design JSON."""
    from .._contacts import Contacts
    from ._model import Scene, shape_from_dict

    if isinstance(path_or_dict, dict):
        d = path_or_dict
    else:
        with open(path_or_dict) as fh:
            d = json.load(fh)
    required = ("points", "normals", "preload", "shape", "wrench_vertices")
    missing = [k for k in required if k not in d]
    if missing:
        raise ValueError(f"design: missing field(s) {missing}")
    pts = np.asarray(d["points"], float)
    dim = int(d.get("dim", pts.shape[-1]))
    model = d.get("model", "point")
    mu = d.get("mu", 0.5)
    if dim == 2:
        contacts = Contacts.planar(pts, d["normals"], mu=mu, model=model)
    elif dim == 3:
        contacts = Contacts.spatial(pts, d["normals"], mu=mu, model=model,
                                       torsion=d.get("torsion", 0.0),
                                       tangents=d.get("tangents"))
    else:
        raise ValueError(f"design: dim must be 2 or 3, got {dim}")
    scene = Scene(contacts, np.asarray(d["preload"], float), shape_from_dict(d["shape"]))
    V = np.asarray(d["wrench_vertices"], float)
    return scene, V, d.get("stiffness_ratio")


def verify_main(argv=None) -> int:
    """Run ``verify`` on a design file and print a summary table; exit code 0 iff all held.

    Args:
        argv: an ``argparse.Namespace`` from :func:`add_verify_arguments`, or a list of strings
            (default ``sys.argv[1:]``).
    """
    if isinstance(argv, argparse.Namespace):
        args = argv
    else:
        parser = add_verify_arguments(
            argparse.ArgumentParser(prog="robustgrasp verify", description=__doc__.split("\n")[0])
        )
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    from ._model import SimSettings
    from ._verify import verify

    settings = SimSettings()
    if getattr(args, "finger_radius", None) is not None:
        if not args.finger_radius > 0:
            raise ValueError(f"--finger-radius: must be > 0 [m], got {args.finger_radius}")
        settings = SimSettings(finger_radius=float(args.finger_radius))
    scene, V, file_kappa = load_design(args.design)
    kappa = args.stiffness_ratio or file_kappa or 10.0
    rep = verify(
        scene,
        V,
        n_stiffness=args.n_stiffness,
        stiffness_ratio=kappa,
        backend=args.backend,
        seed=args.seed,
        preload_scale=args.preload_scale,
        n_interior=args.n_interior,
        n_worst=args.n_worst,
        torsion_scale=args.torsion_scale,
        stiffness=args.stiffness,
        settings=settings,
        progress=not args.no_progress,
    )
    print(rep.summary())
    t = rep.timings
    print(
        f"settings: dt {rep.settings.timestep:g} s, settle/ramp/hold "
        f"{rep.settings.settle_time:g}/{rep.settings.ramp_time:g}/{rep.settings.hold_time:g} s, "
        f"slip > {rep.settings.slip_tol:g} m, break < {rep.settings.break_tol:g} N; "
        f"compile {t['compile_s']:.1f} s, run {t['run_s']:.2f} s"
    )
    if args.json_out:
        out = dict(
            wrenches=rep.wrenches.tolist(),
            sigmas=rep.sigmas.tolist(),
            labels=rep.labels().tolist(),
            sigma_kind=rep.sigma_kind.tolist(),
            predicted_slack=rep.predicted_slack.tolist(),
            slip=rep.slip.tolist(),
            forces=rep.forces.tolist(),
            force_change=rep.force_change.tolist(),
            in_bound=rep.in_bound.tolist(),
            bound_distance=rep.bound_distance.tolist(),
            backend=rep.backend,
            timings=rep.timings,
        )
        with open(args.json_out, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0 if rep.all_held else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(verify_main())
