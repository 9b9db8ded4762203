"""Every call from the sweep package into the robustgrasp engine, in one place.

The sweep's tasks, store and executors see plain numbers and numpy arrays; only this module knows
how a cell's parameters become an engine call (``synthesize``, ``min_preload_batch``) and how a
:class:`robustgrasp.GraspDesign` becomes a row. A change of the engine's API is a change here.

Worker processes call :func:`setup_process` before their first computation: float64 (if the
driver has it), JAX's persistent compilation cache on a path the workers share, and one thread
per process by default (``OMP_NUM_THREADS=1`` and XLA:CPU without its intra-op thread pool:
``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``). Importing robustgrasp does
not start JAX's backend, so the flags still take effect when the first task runs.
"""

from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["setup_process", "shape_dim", "make_shape", "make_wrenches", "synthesize_row",
           "make_problem", "preload_rows", "coords_per_contact", "THREAD_FLAGS"]

THREAD_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
_SETUP = None
# per process: a shape's tables are built once, and the same object keeps jit caches warm
_SHAPES: dict = {}  # (spec JSON, x64) -> shape
_WRENCHES: dict = {}  # (spec JSON, scale, x64) -> WrenchSet


def thread_env(threads: int | None) -> dict:
    """Environment variables limiting a worker process to ``threads`` threads (None: no limit)."""
    if threads is None:
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    if threads == 1 and "intra_op_parallelism_threads" not in flags:
        flags = (flags + " " + THREAD_FLAGS).strip()
    env = {"OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads),
           "OPENBLAS_NUM_THREADS": str(threads)}
    if flags:
        env["XLA_FLAGS"] = flags
    return env


def setup_process(setup: dict | None) -> None:
    """Configure this (worker) process once: x64, persistent cache, threads. Idempotent."""
    global _SETUP
    if not setup:
        return
    key = json.dumps(setup, sort_keys=True)
    if _SETUP == key:
        return
    for k, v in thread_env(setup.get("threads")).items():
        if k == "XLA_FLAGS" or k not in os.environ:
            os.environ[k] = v
    import jax

    jax.config.update("jax_enable_x64", bool(setup.get("x64", False)))
    if setup.get("cache_dir"):
        from .._cache import enable_persistent_cache

        # "default": the worker's own $ROBUSTGRASP_JAX_CACHE or ~/.cache/robustgrasp/jax
        enable_persistent_cache(None if setup["cache_dir"] == "default" else setup["cache_dir"])
    _SETUP = key


def driver_setup(threads, cache_dir) -> dict:
    """The setup a driver hands its workers: its own x64 flag, the cache, the thread count."""
    import jax

    from .._cache import default_cache_dir

    cache = default_cache_dir() if cache_dir is None else (cache_dir or None)
    return {"x64": bool(jax.config.jax_enable_x64), "cache_dir": cache, "threads": threads}


# ----------------------------------------------------------------------------- problem objects
def shape_dim(type_name: str) -> int:
    from .. import shapes

    cls = getattr(shapes, str(type_name), None)
    if not isinstance(cls, type) or not hasattr(cls, "boundary"):
        raise ValueError(f"shape: unknown shape type {type_name!r}")
    return int(cls.dim)


def make_shape(spec: dict):
    """A :mod:`robustgrasp.shapes` object from its spec, cached per process (the same object for
    the same spec, so jit caches and shape tables are reused)."""
    import jax

    from .. import shapes

    key = (json.dumps(spec, sort_keys=True), bool(jax.config.jax_enable_x64))
    obj = _SHAPES.get(key)
    if obj is None:
        s = dict(spec)
        cls = getattr(shapes, s.pop("type"))
        obj = cls(**{k: np.asarray(v, np.float64) if isinstance(v, list) else v
                     for k, v in s.items()})
        if len(_SHAPES) > 256:
            _SHAPES.clear()
        _SHAPES[key] = obj
    return obj


def make_wrenches(spec: dict, scale: float = 1.0):
    """The :class:`robustgrasp.WrenchSet` of a spec times ``scale`` (cached per process)."""
    import jax

    from .._wrenches import WrenchSet

    key = (json.dumps(spec, sort_keys=True), scale, bool(jax.config.jax_enable_x64))
    W = _WRENCHES.get(key)
    if W is None:
        if "vertices" in spec:
            W = WrenchSet.from_vertices(np.asarray(spec["vertices"], np.float64))
        else:
            W = WrenchSet.ellipsoid(np.asarray(spec["center"], np.float64),
                                    np.asarray(spec["matrix"], np.float64))
        W = W if scale == 1.0 else W.scale(scale)
        if len(_WRENCHES) > 256:
            _WRENCHES.clear()
        _WRENCHES[key] = W
    return W


def coords_per_contact(dim: int, model: str) -> int:
    return 1 if model == "frictionless" else (2 if dim == 2 else 3)


# ----------------------------------------------------------------------------- synthesis
def make_problem(cell: dict, options: dict):
    """The :class:`robustgrasp.GraspProblem` of a sweep cell (problem options from the task)."""
    from .._design import Constraints, GraspProblem

    opts = {k: v for k, v in options.items()
            if k in ("model", "include_unloaded", "facets", "cone", "frames")}
    return GraspProblem(make_shape(cell["shape"]), int(cell["n_contacts"]),
                        make_wrenches(cell["wrenches"], cell["load_scale"]), mu=cell["mu"],
                        stiffness_ratio=cell["stiffness_ratio"], objective=cell["objective"],
                        constraints=Constraints(min_spacing=options.get("min_spacing", 0.0)),
                        **opts)


def synthesize_row(cell: dict, options: dict, k_max: int, dim: int) -> dict:
    """One :func:`robustgrasp.synthesize` for a cell; the row of results (numpy, padded to
    ``k_max`` contacts with NaN)."""
    from .._search import search_from_dict
    from .._synthesis import synthesize

    k = int(cell["n_contacts"])
    d = synthesize(make_problem(cell, options), search=search_from_dict(options.get(
        "search", "hybrid")), seed=int(cell["seed"]))
    p = 1 if dim == 2 else 2
    cpc = coords_per_contact(dim, options.get("model", "point"))
    row = empty_synthesis_row(k_max, dim, cpc)
    row.update(required_preload=float(d.value), margin=float(d.margin), certified=d.certified,
               status=d.status, message=d.message, evaluations=int(d.evaluations),
               time=float(d.time))
    row["params"][:k] = np.asarray(d.params, np.float64).reshape(k, p)
    if d.contacts is not None:
        row["points"][:k] = np.asarray(d.contacts.points, np.float64)
        row["normals"][:k] = np.asarray(d.contacts.normals, np.float64)
        f0 = np.asarray(d.preload, np.float64).ravel()
        row["preload"][:f0.size] = f0
    return row


def empty_synthesis_row(k_max, dim, cpc) -> dict:
    p = 1 if dim == 2 else 2
    return dict(required_preload=np.nan, margin=np.nan, certified=False, status="",
                message="", error="", evaluations=-1, time=np.nan,
                params=np.full((k_max, p), np.nan), points=np.full((k_max, dim), np.nan),
                normals=np.full((k_max, dim), np.nan), preload=np.full(k_max * cpc, np.nan))


# ----------------------------------------------------------------------------- fixed grasps
def preload_rows(contacts, cell: dict, options: dict) -> dict:
    """:func:`robustgrasp.min_preload_batch` of a block of grasps for one cell: arrays over the
    block (``required_preload`` (b,), ``feasible``, ``status`` names, ``preload`` (b, D))."""
    from .._batched import min_preload_batch
    from .._robust import PreloadStatus

    c = contacts
    if "mu" in cell:  # numpy: mu > 0 is decided statically (fewer LP rows)
        c = c.replace(mu=np.full(np.shape(c.mu), float(cell["mu"])))
    W = make_wrenches(cell["wrenches"], cell["load_scale"])
    r = min_preload_batch(c, W, cell["stiffness_ratio"], cell["objective"],
                          options.get("include_unloaded", True), options.get("cone", "pyramid"),
                          options.get("facets", 8), options.get("method", "auto"))
    names = np.array([s.name.lower() for s in PreloadStatus])
    return dict(required_preload=np.asarray(r.value, np.float64),
                feasible=np.asarray(r.feasible, bool),
                status=names[np.asarray(r.status, np.int64)],
                preload=np.asarray(r.forces, np.float64))


def contacts_numpy(contacts):
    """The contacts batch with numpy leaves (picklable, sliceable) and its static fields."""
    import jax

    from .._contacts import Contacts

    if not isinstance(contacts, Contacts) or np.ndim(contacts.points) != 3:
        raise ValueError("contacts: expected a batch of robustgrasp.Contacts (points (B, k, d)), "
                         "as jax.vmap of a constructor returns")
    return jax.tree.map(np.asarray, contacts)


def contacts_slice(contacts, start, stop):
    import jax

    return jax.tree.map(lambda x: x[start:stop], contacts)


def contacts_take(contacts, index):
    import jax

    return jax.tree.map(lambda x: x[index], contacts)


def contacts_digest_parts(contacts):
    """(treedef string, leaf arrays) of a contacts batch, for hashing the sweep's data."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(contacts)
    return str(treedef), [np.ascontiguousarray(x) for x in leaves]


def contacts_info(contacts) -> dict:
    return {"k": int(contacts.points.shape[1]), "dim": int(contacts.points.shape[2]),
            "model": str(contacts.model), "n_coords": int(contacts.n_coords),
            "coords": list(contacts.coords)}
