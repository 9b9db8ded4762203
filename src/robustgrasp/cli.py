"""The ``robustgrasp`` command line: demo, synthesize, sweep, bound, verify.

Units and conventions (all sub-commands):
  * lengths in m, forces in N, torques in N m;
  * a planar wrench is (f_x, f_y, tau), a spatial one (f_x, f_y, f_z, tau_x, tau_y, tau_z), the
    torque taken about the OBJECT ORIGIN (the frame of the shape and of the contact points);
  * the wrench set W is the external load the grasp must resist (a box or a vertex list);
  * contact normals point INTO the object; contact-force coordinates are ordered
    (f_1^t, f_1^n, f_2^t, f_2^n, ...) planar, (t1, t2, n) per contact spatial;
  * kappa (--kappa) is the stiffness ratio sigma_max / sigma_min; "inf" is the paper's bound
    (arbitrary stiffnesses);
  * the required preload is the largest (or, --objective sum, the total) normal preload [N].
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time

import numpy as np

__all__ = ["main", "build_parser"]

_DEMO_SHAPE = {"type": "Ellipse", "a": 0.05, "b": 0.025}


def _setup_jax():
    """float64 and JAX's persistent compilation cache (a second run skips the compiles)."""
    import jax

    from ._cache import enable_persistent_cache

    jax.config.update("jax_enable_x64", True)
    enable_persistent_cache()


# ----------------------------------------------------------------------------- shapes and W
_SHAPE_ARGS = {
    "ellipse": ("Ellipse", ["a", "b"]),
    "disc": ("Ellipse", ["a"]),
    "superellipse": ("Superellipse", ["a", "b", "exponent"]),
    "polygon": ("Polygon", None),
    "sphere": ("Sphere", ["radius"]),
    "ellipsoid": ("Ellipsoid", ["radii"]),
    "box": ("Box", ["half_extents"]),
}


def shape_spec(kind: str, dims, rounding=0.0) -> dict:
    """A JSON-able shape spec {"type": ..., fields} from the CLI's --shape / --dims."""
    kind = kind.lower()
    if kind not in _SHAPE_ARGS:
        raise ValueError(f"--shape: unknown shape {kind!r}; choose from {sorted(_SHAPE_ARGS)}")
    cls, names = _SHAPE_ARGS[kind]
    d = [float(x) for x in dims]
    if kind == "disc":
        if len(d) != 1:
            raise ValueError("--dims: a disc takes one number, the radius")
        return {"type": "Ellipse", "a": d[0], "b": d[0]}
    if kind == "polygon":
        if len(d) < 6 or len(d) % 2:
            raise ValueError("--dims: a polygon takes x1 y1 x2 y2 x3 y3 ... (ccw vertices)")
        return {"type": "Polygon", "vertices": np.reshape(d, (-1, 2)).tolist(),
                "rounding": float(rounding)}
    if kind in ("ellipsoid", "box"):
        if len(d) != 3:
            raise ValueError(f"--dims: a {kind} takes three numbers")
        spec = {"type": cls, names[0]: d}
        if kind == "box":
            spec["rounding"] = float(rounding)
        return spec
    if len(d) != len(names):
        raise ValueError(f"--dims: a {kind} takes {len(names)} numbers ({', '.join(names)})")
    return {"type": cls, **dict(zip(names, d))}


def make_shape(spec: dict):
    from . import shapes

    spec = dict(spec)
    cls = getattr(shapes, spec.pop("type"))
    return cls(**spec)


def _read_text(path, what):
    try:
        with open(path) as fh:
            return fh.read()
    except OSError as e:
        raise ValueError(f"{what}: cannot read {path!r} ({e.strerror or e})") from None


def _wrench_set(args, dim):
    import robustgrasp as rg

    r = 3 if dim == 2 else 6
    if args.vertices:
        text = _read_text(args.vertices, "--vertices")
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            try:
                data = np.loadtxt(args.vertices, ndmin=2)
            except ValueError as e:
                raise ValueError(f"--vertices: {args.vertices!r} is neither JSON nor a text "
                                 f"table of numbers ({e})") from None
        try:
            V = np.asarray(data, float)
        except (TypeError, ValueError):
            raise ValueError(f"--vertices: expected an (m, {r}) array of numbers, got "
                             f"{type(data).__name__}") from None
        if V.ndim != 2 or V.shape[1] != r or V.shape[0] == 0:
            raise ValueError(f"--vertices: expected an (m, {r}) array with m >= 1, got shape "
                             f"{V.shape}")
        return rg.WrenchSet.from_vertices(V)
    if args.box:
        b = np.asarray(args.box, float)
        if b.shape != (2 * r,):
            raise ValueError(f"--box: expected {2 * r} numbers (lower then upper), got {b.size}")
        return rg.WrenchSet.box(b[:r], b[r:])
    f, t = float(args.force), float(args.torque)
    if not (math.isfinite(f) and math.isfinite(t) and f >= 0 and t >= 0):
        raise ValueError(f"--force/--torque: expected finite half-widths >= 0, got {f}, {t}")
    half = np.array([f, f, t]) if dim == 2 else np.array([f] * 3 + [t] * 3)
    return rg.WrenchSet.box(-half, half)


# ----------------------------------------------------------------------------- output
def _kappa(x) -> float:
    x = str(x).strip().lower()
    if x in ("inf", "infinity", "none"):
        return math.inf
    try:
        k = float(x)
    except ValueError:
        raise ValueError(f"--kappa: expected a number >= 1 or 'inf', got {x!r}") from None
    if not k >= 1:
        raise ValueError(f"--kappa: the stiffness ratio must be >= 1 (or inf), got {x!r}")
    return k


def search_to_dict(search) -> dict:
    from ._search import search_to_dict as to_dict

    return to_dict(search)


def search_from_flags(args):
    """The search strategy of ``--search --samples --iters --steps --starts``."""
    import robustgrasp as rg

    cem = rg.CEM(n_samples=args.samples, n_iters=args.iters)
    if args.search == "cem":
        return cem
    adam = rg.Adam(steps=args.steps, n_starts=args.starts or (64 if args.search == "adam"
                                                             else 16))
    return adam if args.search == "adam" else rg.Hybrid(cem, adam)


def design_json(design, spec) -> dict:
    """The design as the JSON that ``robustgrasp verify`` and ``robustgrasp bound`` read."""
    d = design.to_dict()
    d["dim"] = int(design.shape.dim)  # to_dict has the frames: t1 = the fingers' stiffness axes
    d["shape"] = spec
    d["wrench_vertices"] = np.asarray(design.wrenches.vertices, float).tolist() \
        if design.wrenches.is_polytope else None
    return d


def print_design(design, out=None):
    out = sys.stdout if out is None else out
    c = design.contacts
    print(f"status: {design.status}  ({design.message})", file=out)
    if c is None:
        return
    k = c.k
    f0 = np.asarray(design.preload, float).reshape(k, -1)
    names = c.coords
    hdr = "  i  param            point [m]                    " + "  ".join(
        f"f0_{n:>2} [N]" for n in names)
    print(hdr, file=out)
    P = np.asarray(c.points, float)
    prm = np.asarray(design.params, float).reshape(k, -1)
    for i in range(k):
        ps = " ".join(f"{x:6.4f}" for x in prm[i])
        pt = " ".join(f"{x:+8.5f}" for x in P[i])
        fs = "  ".join(f"{x:+10.4f}" for x in f0[i])
        print(f"  {i}  {ps:<15}  ({pt})  {' ' * max(0, 26 - len(pt))}{fs}", file=out)
    print(f"required preload ({design.objective} of normal preloads): {float(design.value):.6g} N",
          file=out)
    print(f"robust margin (worst cone slack / max normal preload): {float(design.margin):.4g}",
          file=out)
    cert = design.certificate
    if cert is not None:
        print(f"certificate (float64): robust={cert.robust} margin={cert.margin:.3g} "
              f"tol={cert.tol:.1g} conditional={getattr(cert, 'conditional', False)}", file=out)
    print(f"time {design.time:.2f} s, {design.evaluations} LP evaluations", file=out)
    if getattr(design, "margins", None) is not None:  # margins hook
        print(design.margins.table(), file=out)


def _check_plot_path(path):
    """Fail before the computation if the PNG cannot be written (matplotlib missing, bad dir)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as e:
        raise ValueError(f"--plot: needs matplotlib (pip install 'robustgrasp[plot]'): {e}") from e
    d = os.path.dirname(os.path.abspath(path))
    if os.path.exists(d) and not os.path.isdir(d):
        raise ValueError(f"--plot: {d} is not a directory")
    if os.path.isdir(path):
        raise ValueError(f"--plot: {path} is a directory; give a file name such as out.png")


def _import_plotting():
    """Import matplotlib (Agg) and the plot module on a thread: ~1 s that overlaps the
    synthesis's compiles (XLA releases the GIL)."""
    import threading

    def run():
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: F401

            from . import plot  # noqa: F401
        except Exception:  # noqa: BLE001  (the plot step reports a missing matplotlib)
            pass

    threading.Thread(target=run, daemon=True).start()


def _save_plot(design, path, history=True):
    """The grasp (2-D axes for a planar design, 3-D for a spatial one) and its history."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plot import plot_grasp, plot_history

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    proj = "3d" if design.contacts.dim == 3 else None
    if history:
        fig = plt.figure(figsize=(11.5, 5))
        gs = fig.add_gridspec(1, 2, width_ratios=[1.3, 1])
        plot_grasp(design, ax=fig.add_subplot(gs[0], projection=proj))
        plot_history(design, ax=fig.add_subplot(gs[1]))
    else:
        fig = plt.figure(figsize=(6, 5))
        plot_grasp(design, ax=fig.add_subplot(111, projection=proj))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@contextlib.contextmanager
def _eta_progress(enabled: bool):
    """Progress bars that stay on screen and say the expected remaining time (ETA).

    ``synthesize(progress=True)`` draws a tqdm bar over its iterations (sampling, then
    gradient steps); here every tqdm bar created inside the block keeps its last state
    (``leave=True``) and spells out elapsed time and ETA. The ETA is tqdm's smoothed rate:
    the first iteration includes the JIT compile (cached on disk after the first run), so early
    estimates are high.
    """
    if not enabled:
        yield
        return
    import tqdm.auto as tqdm_auto

    base = tqdm_auto.tqdm

    class _Bar(base):
        def __init__(self, *args, **kwargs):
            kwargs["leave"] = True
            kwargs.setdefault(
                "bar_format",
                "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                "[{elapsed} elapsed, ETA {remaining}{postfix}]",
            )
            super().__init__(*args, **kwargs)

    tqdm_auto.tqdm = _Bar
    try:
        yield
    finally:
        tqdm_auto.tqdm = base


# ----------------------------------------------------------------------------- commands
def cmd_demo(args) -> int:
    import robustgrasp as rg

    spec = dict(_DEMO_SHAPE)
    shape = make_shape(spec)
    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    print("robustgrasp demo: 3 contacts on the ellipse a = 0.05 m, b = 0.025 m, mu = 0.5,")
    print("kappa = inf (arbitrary stiffnesses), W = box |f_x|, |f_y| <= 1 N, |tau| <= 0.02 N m")
    t0 = time.perf_counter()
    _import_plotting()
    design = rg.synthesize(rg.GraspProblem(shape, 3, W, mu=0.5), seed=args.seed,
                           progress=not args.no_progress)
    print_design(design)
    if design.contacts is not None:
        _save_plot(design, args.out)
        print(f"wrote {args.out}")
    if args.json:
        _write_json(design_json(design, spec), args.json)
    ok = design.certified and _demo_margins(design, shape, W, args)  # margins hook
    print(f"total {time.perf_counter() - t0:.2f} s")
    return 0 if ok else 1


def _demo_margins(design, shape, W, args) -> bool:
    """The demo's margins section: the minimal design has none; one made with margins."""
    import robustgrasp as rg

    delta = 1e-3
    print("\n--- margins: the minimal design sits on the edge (1 mm placement error checked)")
    m0 = rg.margins(design.contacts, design.preload, W, shape=design.shape,
                    params=design.params, placement_tolerance=delta)
    print(m0.table())
    spec = rg.MarginSpec(load_factor=1.5, friction_factor=1.25, placement_tolerance=delta)
    print(f"\n--- a design with margins: load x{spec.load_factor}, mu / "
          f"{spec.friction_factor}, contacts anywhere within {delta * 1e3:g} mm")
    dm = rg.synthesize(rg.GraspProblem(shape, 3, W, mu=0.5), seed=args.seed,
                       progress=not args.no_progress, margins=spec)
    print_design(dm)
    if dm.feasible:
        print(f"preload {float(dm.value):.4g} N vs {float(design.value):.4g} N without margins "
              f"(x{float(dm.value) / float(design.value):.2f})")
    return dm.certified


def _write_json(d, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(d, fh, indent=2, default=float)
    print(f"wrote {path}")


def _mesh_shape(args):
    """(shape, spec) of ``--mesh FILE --units U --origin O --margin M`` (shapes.Mesh)."""
    from .shapes import Mesh

    units = args.units
    try:
        units = float(units)
    except ValueError:
        pass
    origin = args.origin
    if origin not in ("file", "centroid", "com"):
        try:
            origin = [float(x) for x in origin.split(",")]
        except ValueError as err:
            raise ValueError(f"--origin: expected file, centroid, com or x,y,z, got "
                             f"{args.origin!r}") from err
    shape = Mesh.from_file(args.mesh, units=units, origin=origin, margin=args.margin)
    print(shape.summary())
    return shape, shape.to_dict()


def cmd_synthesize(args) -> int:
    import robustgrasp as rg

    if args.mesh:
        shape, spec = _mesh_shape(args)
    else:
        spec = shape_spec(args.shape, args.dims, args.rounding)
        shape = make_shape(spec)
    W = _wrench_set(args, shape.dim)
    if args.plot:
        _check_plot_path(args.plot)
        _import_plotting()
    cons = rg.Constraints(min_spacing=args.min_spacing)
    with _eta_progress(not args.no_progress):
        problem = rg.GraspProblem(shape, args.n_contacts, W, mu=args.mu,
                                  stiffness_ratio=_kappa(args.kappa), objective=args.objective,
                                  model=args.model, constraints=cons,
                                  frames="optimize" if args.optimize_frames else None)
        design = rg.synthesize(problem, search=search_from_flags(args), seed=args.seed,
                               progress=not args.no_progress, margins=_margin_spec(args))
    print_design(design)
    if args.json:
        _write_json(design_json(design, spec), args.json)
    if args.plot and design.contacts is not None:
        _save_plot(design, args.plot)
        print(f"wrote {args.plot}")
    return 0 if design.certified else (2 if design.status == "infeasible" else 1)


def _margin_spec(args):
    """margins hook: a MarginSpec from --margins / --load-factor / --friction-factor /
    --placement (None when none is given: a plain design)."""
    import robustgrasp as rg

    if not (args.margins or args.load_factor or args.friction_factor or args.placement):
        return None
    return rg.MarginSpec(load_factor=args.load_factor or 1.0,
                         friction_factor=args.friction_factor or 1.0,
                         placement_tolerance=(args.placement or 0.0) * 1e-3)


def load_grasp(path):
    """(contacts, W, preload or None, kappa or None) from a design / grasp JSON file.

    Raises ValueError (the CLI's exit code 2) for a missing or unreadable file, invalid JSON,
    and a file that is not an object with ``points`` (k, 2|3), ``normals`` and
    ``wrench_vertices``.
    """
    import robustgrasp as rg

    text = _read_text(path, "grasp file")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"grasp file: {path!r} is not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise ValueError(f"grasp file: expected a JSON object with points, normals and "
                         f"wrench_vertices, got {type(d).__name__}")
    for key in ("points", "normals", "wrench_vertices"):
        if key not in d or d[key] is None:
            raise ValueError(f"grasp file: missing field {key!r}")
    try:
        P = np.asarray(d["points"], float)
    except (TypeError, ValueError):
        raise ValueError("grasp file: points: expected a (k, 2) or (k, 3) array of numbers"
                         ) from None
    if P.ndim != 2 or P.shape[0] == 0 or P.shape[1] not in (2, 3):
        raise ValueError(f"grasp file: points: expected a (k, 2) or (k, 3) array with k >= 1, "
                         f"got shape {P.shape}")
    model = d.get("model", "point")
    mu = d.get("mu", 0.5)
    try:
        if P.shape[1] == 2:
            c = rg.Contacts.planar(P, d["normals"], mu=mu, model=model)
        else:  # the fingers' frames (their stiffness axes) are part of the grasp
            c = rg.Contacts.spatial(P, d["normals"], mu=mu, model=model,
                                    torsion=d.get("torsion") or 0.0, tangents=d.get("tangents"))
        W = rg.WrenchSet.from_vertices(d["wrench_vertices"])
    except ValueError as e:
        raise ValueError(f"grasp file: {e}") from None
    kappa = d.get("stiffness_ratio")
    if kappa is not None and not isinstance(kappa, (int, float)):
        raise ValueError(f"grasp file: stiffness_ratio: expected a number or null, got {kappa!r}")
    return c, W, d.get("preload"), kappa


def cmd_bound(args) -> int:
    import jax.numpy as jnp

    import robustgrasp as rg

    c, W, f0, file_kappa = load_grasp(args.grasp)
    kappa = _kappa(args.kappa) if args.kappa is not None else (
        math.inf if file_kappa is None else float(file_kappa))
    G = rg.grasp_matrix(c)
    V = np.asarray(W.vertices, float)
    b = rg.polyhedral_bound(G, jnp.asarray(V), kappa)
    pts = np.asarray(b.points)
    valid = np.asarray(b.valid)
    print(f"{c.k} contacts ({c.model}), D = {c.n_coords}, kappa = {kappa}, |W| = {V.shape[0]}")
    print(f"bound points per wrench vertex: {int(valid[0].sum())} valid of {valid.shape[1]} "
          f"({int(np.asarray(b.dropped).sum())} singular supports dropped)")
    out = {"kappa": None if math.isinf(kappa) else kappa, "vertices": []}
    for j in range(V.shape[0]):
        P = np.unique(np.round(pts[j][valid[j]], 12), axis=0)
        out["vertices"].append({"w": V[j].tolist(), "points": P.tolist()})
        if args.verbose:
            print(f"  w = {V[j].tolist()}: {len(P)} distinct points")
            for row in P:
                print("    " + " ".join(f"{x:+.5g}" for x in row))
    m, M = rg.force_bounds(c, W, kappa)
    print("Lemma 5.1: m_i = min delta f_i^n, M_i = max |delta f_i^t| over the bound [N]")
    for i in range(c.k):
        print(f"  contact {i}: m = {float(m[i]):+.6g}  M = {float(M[i]):.6g}")
    out["m"] = np.asarray(m, float).tolist()
    out["M"] = np.asarray(M, float).tolist()
    for obj in ("max", "sum"):
        res = rg.min_preload(c, W, stiffness_ratio=kappa, objective=obj,
                             cone="pyramid" if c.dim == 3 else "exact")
        val = float(res.value)
        print(f"minimal robust preload ({obj} of normal preloads): {val:.6g} N  [{res.reason}]")
        out[f"min_preload_{obj}"] = val
        out[f"preload_{obj}"] = np.asarray(res.forces, float).tolist()
    if f0 is not None:
        cert = rg.certify(c, f0, W, stiffness_ratio=kappa)
        print(f"file's preload: {cert.message}")
        out["certificate"] = cert.to_dict()
    if args.json:
        _write_json(out, args.json)
    return 0


def _sweep_config_from_flags(args) -> dict:
    """The config of ``robustgrasp sweep`` without a file: one shape, mu x load scale."""
    spec = shape_spec(args.shape, args.dims, args.rounding)
    W = _wrench_set(args, make_shape(spec).dim)
    if not args.scale or any(not (x > 0 and math.isfinite(x)) for x in args.scale):
        raise ValueError(f"--scale: expected positive finite load scales, got {args.scale}")
    task = dict(kind="synthesize", search=search_to_dict(search_from_flags(args)),
                model=args.model)
    return dict(
        space=dict(shape=spec, wrenches={"vertices": np.asarray(W.vertices, float).tolist()},
                   mu=list(args.mu), load_scale=list(args.scale), n_contacts=args.n_contacts,
                   stiffness_ratio=_kappa(args.kappa), objective=args.objective,
                   seed=args.seed),
        task=task)


def _sweep_summary(ds, out=None):
    """Counts by status, and the required preload over the first two axes (best over the
    rest)."""
    import robustgrasp as rg

    out = sys.stdout if out is None else out
    status = ds["status"].values
    counts = {s: int((status == s).sum()) for s in np.unique(status)}
    dims = [d for d in ds["required_preload"].dims]
    print(f"sweep {ds.attrs['task']}: {ds.attrs['cells_done']} of {ds.attrs['cells']} cells "
          f"done over {' x '.join(f'{d} ({ds.sizes[d]})' for d in dims)}; "
          + ", ".join(f"{k or 'not done'} {v}" for k, v in sorted(counts.items())), file=out)
    axes = [d for d in dims if d != "grasp"][:2]
    if not axes:
        return
    over = [d for d in dims if d not in axes]
    b = rg.sweep.best(ds, over) if over else ds
    ok = b["found"] if over else (ds["certified"] if "certified" in ds else ds["feasible"])
    val, st = b["required_preload"], b["status"]
    rows, cols = axes[0], (axes[1] if len(axes) > 1 else None)
    print(f"required preload [N]{', best over ' + ', '.join(over) if over else ''}; rows "
          f"{rows}" + (f", columns {cols}" if cols else ""), file=out)
    cv = ds[cols].values if cols else [None]
    print(f"{rows + (' / ' + cols if cols else ''):<16}" + "".join(
        f"{c:>12g}" if isinstance(c, (int, float, np.number)) else f"{'':>12}" for c in cv),
        file=out)
    for i, r in enumerate(ds[rows].values):
        cells = []
        for j in range(len(cv)):
            sel = {rows: i} if cols is None else {rows: i, cols: j}
            if bool(ok.isel(sel)):
                cells.append(f"{float(val.isel(sel)):12.5g}")
            else:
                cells.append(f"{str(st.isel(sel).values) or 'not done':>12}")
        print(f"{r:<16g}" if isinstance(r, (int, float, np.number)) else f"{str(r):<16}",
              end="", file=out)
        print("".join(cells), file=out)


def cmd_sweep(args) -> int:
    import robustgrasp as rg

    flags = build_parser().parse_args(["sweep"])  # the defaults of every flag
    if args.config:
        given = [k for k in ("shape", "dims", "rounding", "n_contacts", "mu", "scale", "kappa",
                             "model", "force", "torque", "box", "vertices", "search",
                             "objective", "samples", "iters", "steps", "starts", "seed",
                             "optimize_frames")
                 if getattr(args, k) != getattr(flags, k)]
        if given:
            flag = given[0].replace("_", "-")
            raise ValueError(f"--{flag}: the problem comes from {args.config}; drop the flag "
                             "or edit the config")
        cfg = rg.sweep.read_config(args.config)
        base = os.path.dirname(os.path.abspath(args.config))
    else:
        cfg, base = _sweep_config_from_flags(args), os.getcwd()
    overrides = dict(path=args.store, kind=args.executor, workers=args.workers,
                     address=args.scheduler)
    if args.processes != 1:
        overrides.update(kind="processes", workers=args.processes)
    if args.resume and not (args.store or (cfg.get("store") or {}).get("path")):
        raise ValueError("--resume: needs a store (--store PATH or [store] path in the config)")
    run = rg.sweep.from_config(cfg, base, overrides)
    if run["store"]:
        print(f"store: {run['store']}" + (" (resuming)" if args.resume else ""))
    ds = rg.sweep.run(run["space"], run["task"], store=run["store"], executor=run["executor"],
                      resume=args.resume, chunk=run["chunk"], progress=not args.no_progress)
    _sweep_summary(ds)
    if args.json:
        scalars = [v for v in ds.data_vars if ds[v].dims == ds["done"].dims]
        from .sweep._space import canonical

        rows = canonical(ds[scalars].to_dataframe().reset_index().to_dict(orient="records"))
        _write_json(dict(attrs=canonical(dict(ds.attrs)), rows=rows), args.json)
    bad = np.isin(ds["status"].values, ["uncertified", "error"]).any()
    return 1 if bad or ds.attrs["cells_done"] < ds.attrs["cells"] else 0


def cmd_verify(args) -> int:
    try:
        from .sim._cli import verify_main
    except ImportError as e:
        print(f"robustgrasp verify needs robustgrasp.sim (MuJoCo): {e}", file=sys.stderr)
        return 3
    return int(verify_main(args) or 0)


# ----------------------------------------------------------------------------- parser
def _add_problem_arguments(p, sweep: bool):
    """Shape, contacts, friction, W and search options (shared by synthesize and sweep)."""
    p.add_argument("--shape", default="ellipse", help=f"one of {sorted(_SHAPE_ARGS)}")
    p.add_argument("--dims", type=float, nargs="+", default=[0.05, 0.025],
                   help="shape sizes [m]: ellipse a b; disc r; superellipse a b exponent; "
                   "polygon x1 y1 x2 y2 ...; sphere r; ellipsoid a b c; box hx hy hz")
    p.add_argument("--rounding", type=float, default=0.0, help="polygon / box corner radius [m]")
    p.add_argument("-k", "--n-contacts", type=int, default=3, help="number of contacts")
    if sweep:
        p.add_argument("--mu", type=float, nargs="+", default=[0.3, 0.5, 1.0],
                       help="friction coefficients to sweep")
        p.add_argument("--scale", type=float, nargs="+", default=[1.0],
                       help="load scales to sweep: W multiplied by each")
    else:
        p.add_argument("--mu", type=float, default=0.5, help="friction coefficient")
    p.add_argument("--kappa", default="inf", help="stiffness ratio (inf: arbitrary)")
    p.add_argument("--model", default="point", choices=["point", "frictionless"])
    p.add_argument("--force", type=float, default=1.0, help="force half-width of the box [N]")
    p.add_argument("--torque", type=float, default=0.02, help="torque half-width [N m]")
    p.add_argument("--box", type=float, nargs="+", default=None, help="lower... upper...")
    p.add_argument("--vertices", default=None, help="file of wrench vertices (m, r)")
    p.add_argument("--search", default="hybrid", choices=["hybrid", "cem", "adam"],
                   help="search strategy: CEM then Adam (hybrid), CEM only, Adam only")
    p.add_argument("--objective", default="max", choices=["max", "sum"])
    p.add_argument("--samples", type=int, default=1024, help="CEM candidates per batch")
    p.add_argument("--iters", type=int, default=10, help="CEM iterations")
    p.add_argument("--steps", type=int, default=150, help="Adam steps")
    p.add_argument("--optimize-frames", action="store_true",
                   help="spatial: optimise each finger's frame angle about its normal too")
    p.add_argument("--starts", type=int, default=None,
                   help="gradient starts (default 64 gradient, 16 hybrid)")
    p.add_argument("--seed", type=int, default=0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustgrasp",
        description="Grasps that provably hold: synthesise contacts and preloads that resist a "
        "whole convex set of external wrenches (Rimon-Burdick-Omata bound).",
        epilog=__doc__.split("\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="synthesise a 3-contact grasp of an ellipse, print + plot it",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    d.add_argument("--out", default=os.path.join("out", "demo.png"), help="PNG of the grasp")
    d.add_argument("--json", default=None, help="also write the design JSON here")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_demo)

    s = sub.add_parser(
        "synthesize", help="synthesise contacts and preloads for a shape and a wrench set",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="W defaults to the box |f_i| <= --force N, |tau_i| <= --torque N m (torque "
        "about the object origin); --box gives lower then upper corners; --vertices an (m, r) "
        "JSON or text file of wrench vertices.")
    _add_problem_arguments(s, sweep=False)
    s.add_argument("--mesh", default=None, metavar="FILE",
                   help="a closed triangle mesh (STL, OBJ, PLY, OFF; needs trimesh) instead of "
                   "--shape; torques in W are about the origin chosen by --origin")
    s.add_argument("--units", default="m",
                   help="length unit of the --mesh file: m, mm, cm, in or a factor to metres")
    s.add_argument("--origin", default="file",
                   help="torque origin of the --mesh: file (its own origin), centroid, com, or "
                   "x,y,z in file units")
    s.add_argument("--margin", type=float, default=0.0,
                   help="keep --mesh contacts this far from sharp edges [m]")
    s.add_argument("--min-spacing", type=float, default=0.0, help="contact spacing [m]")
    # margins hook
    s.add_argument("--margins", action="store_true",
                   help="compute and print the design's margins (load capacity, friction, "
                   "preload band, stiffness ratio, placement); implied by the three below")
    s.add_argument("--load-factor", type=float, default=None,
                   help="design for this multiple of W (the load capacity is then >= it)")
    s.add_argument("--friction-factor", type=float, default=None,
                   help="design for mu divided by this factor")
    s.add_argument("--placement", type=float, default=None, metavar="MM",
                   help="design to hold with every contact moved up to this far along the "
                   "surface [mm] (checked by sampling)")
    s.add_argument("--json", default=None, help="write the design JSON here")
    s.add_argument("--plot", default=None, help="write a PNG of the grasp here")
    s.add_argument("--no-progress", action="store_true")
    s.set_defaults(func=cmd_synthesize)

    w = sub.add_parser(
        "sweep", help="a design-space sweep: a TOML config (space, task, store, executor), or "
        "one design per friction value x load scale from the flags",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="With CONFIG (a TOML file; see robustgrasp.sweep.from_config): the space, "
        "the task (synthesize or preload), the store and the executor. Without: one synthesis "
        "per (mu, scale) cell for one shape, W as for synthesize multiplied by each --scale. "
        "Results stream into --store (a directory of Parquet parts; --resume continues it); "
        "prints the required preload [N] over the first two axes.")
    w.add_argument("config", nargs="?", default=None, help="a TOML sweep config")
    w.add_argument("--resume", action="store_true",
                   help="continue the sweep in the store, skipping its committed chunks")
    w.add_argument("--store", default=None, help="results directory (overrides the config's)")
    w.add_argument("--executor", default=None, choices=["inprocess", "processes", "dask"],
                   help="where the cells run (overrides the config's)")
    w.add_argument("--workers", type=int, default=None, help="processes / Dask workers")
    w.add_argument("--scheduler", default=None,
                   help="a Dask scheduler address, e.g. tcp://scheduler:8786")
    _add_problem_arguments(w, sweep=True)
    w.add_argument("--processes", type=int, default=1,
                   help="worker processes (spawned; they share the compile cache)")
    w.add_argument("--json", default=None, help="write every cell's scalar results here")
    w.add_argument("--no-progress", action="store_true")
    w.set_defaults(func=cmd_sweep)

    b = sub.add_parser("bound", help="the polyhedral bound, Lemma 5.1 m_i / M_i and the minimal "
                       "preload of a grasp JSON (points, normals, mu, wrench_vertices)")
    b.add_argument("grasp", help="design / grasp JSON (as written by synthesize --json)")
    b.add_argument("--kappa", default=None, help="stiffness ratio (default: the file's or inf)")
    b.add_argument("--json", default=None, help="write the results here")
    b.add_argument("-v", "--verbose", action="store_true", help="print every bound point")
    b.set_defaults(func=cmd_bound)

    v = sub.add_parser("verify", help="simulate a design in MuJoCo (robustgrasp.sim)")
    try:
        from .sim._cli import add_verify_arguments

        add_verify_arguments(v)
    except ImportError:  # pragma: no cover - sim extra missing
        v.add_argument("design")
    v.set_defaults(func=cmd_verify)
    return p


def main(argv=None) -> int:
    """Entry point of the ``robustgrasp`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    _setup_jax()
    try:
        return int(args.func(args))
    except ValueError as e:
        print(f"robustgrasp {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
