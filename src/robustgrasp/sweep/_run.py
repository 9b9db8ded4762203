"""The driver: a space x a task -> chunks -> an executor -> a store -> an xarray Dataset."""

from __future__ import annotations

import dataclasses
import itertools
import os

import numpy as np

from ._executors import resolve_executor
from ._space import Layout, Space, digest, task_key
from ._store import DEFINITION, MemoryStore, ParquetStore, definition, open_store
from ._tasks import Chunk, execute, resolve_task

__all__ = ["run", "best", "plan"]


def plan(space: Space, task="synthesize", chunk=None, store=None):
    """(task, layout, definition, chunks) of a sweep, without running it. ``chunks`` lists every
    ``Chunk`` (cells, keys) in block order; nothing is computed.

    Examples:
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> batch = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (4, 3)))
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(wrenches=W, mu=[0.5, 1.0, 2.0], load_scale=[1.0, 2.0])
        >>> task, layout, definition, chunks = rg.sweep.plan(space, rg.sweep.Preload(batch))
        >>> layout.dims, layout.shape, len(chunks) >= 1
        (('grasp', 'mu', 'load_scale'), (4, 3, 2), True)
    """
    task = resolve_task(task)
    if not isinstance(space, Space):
        raise ValueError(f"space: expected a robustgrasp.sweep.Space, got {type(space).__name__}")
    task.check(space)
    data_dims = task.data_dims()
    dims = tuple(data_dims) + space.dims
    shape = tuple(data_dims.values()) + space.shape
    if len(set(dims)) != len(dims):
        raise ValueError(f"space: axis names {dims} repeat a task dimension")
    if chunk is None and store is not None and os.path.exists(os.path.join(store, DEFINITION)):
        old = ParquetStore.open(store).defn  # resuming: keep the stored chunk layout
        if old.get("dims") == list(dims) and old.get("shape") == list(shape):
            layout = Layout(dims, shape, tuple(old["extents"]))
        else:
            layout = Layout.make(dims, shape, task.default_chunk, task.priority(space))
    else:
        layout = Layout.make(dims, shape, task.default_chunk if chunk is None else chunk,
                             task.priority(space))
    variables = task.variables(space)
    defn = definition(space, task, layout, variables)
    context = task.context()
    nd = len(data_dims)
    chunks = []
    for block in layout.blocks():
        axes_block = block[nd:]
        cells = [task.cell(space, i) for i in itertools.product(*[range(a, b)
                                                                  for a, b in axes_block])]
        keys = [task_key(c, context) for c in cells]
        ck = digest({"context": context, "cells": keys, "data": [list(b) for b in block[:nd]]})
        chunks.append(Chunk(ck, tuple(block), cells, tuple(b - a for a, b in axes_block),
                            cell_keys=keys))
    return task, layout, defn, chunks


def run(space: Space, task="synthesize", store=None, executor=None, resume=False, chunk=None,
        progress=False):
    """Run ``task`` on every cell of ``space``; results stream into ``store``.

    Args:
        space: a :class:`Space` (the swept axes and the fixed parameters).
        task: ``"synthesize"`` or a :class:`Synthesize` (one certified design per cell), or a
            :class:`Preload` (the exact minimal preload of fixed grasps in every cell).
        store: a directory for the results (Parquet parts, committed atomically per chunk); None
            keeps them in memory only.
        executor: ``"inprocess"`` (default), ``"processes"``, ``"dask"``, a scheduler address
            ``"tcp://host:8786"``, a ``dask.distributed.Client``, or an :class:`InProcess`,
            :class:`Processes`, :class:`Dask` with options.
        resume: continue the sweep already in ``store``, skipping its committed chunks (it must
            be the same sweep: same space, task, options and grasps). Without it an existing
            store is an error.
        chunk: cells per task (default: 4 syntheses, 16384 preload grid cells). A chunk is one
            unit of work, of retry and of commit. Resuming keeps the store's chunking.
        progress: a tqdm progress bar (cells done, rate, ETA) for any executor.

    Returns:
        An xarray Dataset: dims = the task's data dims (``grasp`` for :class:`Preload`) then the
        space's axes, in order; one variable per result (see :class:`Synthesize` /
        :class:`Preload`), ``done`` per cell, W's vertices as ``wrench_vertices``, the task,
        options and fixed parameters in ``attrs``. ``ds.to_dataframe()`` is the table form.

    Raises:
        ValueError: bad space, task, chunk or executor; a store that exists (without
            ``resume``) or holds another sweep.

    Examples:
        The exact minimal preload of four fixed three-finger grasps over friction x load scale (a
        ``Preload`` task; ``rg.sweep.Synthesize`` runs a search per cell instead):

        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> batch = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (4, 3)))
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(wrenches=W, mu=[0.5, 1.0, 2.0], load_scale=[1.0, 2.0])
        >>> ds = rg.sweep.run(space, rg.sweep.Preload(batch))
        >>> ds.required_preload.dims, ds.required_preload.shape
        (('grasp', 'mu', 'load_scale'), (4, 3, 2))
        >>> least = ds.required_preload.min("grasp")                  # [N]
        >>> bool(np.allclose(least.sel(load_scale=2.0), 2 * least.sel(load_scale=1.0)))
        True
    """
    store = None if store is None else os.fspath(store)
    task, layout, defn, chunks = plan(space, task, chunk, store)
    exe = resolve_executor(executor)
    static = task.static_variables()
    st = MemoryStore(defn, static) if store is None else open_store(store, defn, static, resume)
    done = st.done()
    todo = [c for c in chunks if c.key not in done]
    total = int(np.prod(layout.shape, dtype=np.int64))
    nd = len(task.data_dims())

    def size(c):
        return int(np.prod([b - a for a, b in c.block], dtype=np.int64))

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, initial=total - sum(size(c) for c in todo), unit="cell",
                   desc=f"sweep {task.kind} ({exe.describe()})", smoothing=0.1)

    def payloads():  # a new Chunk per payload: an executor may pickle it later
        for c in todo:
            yield task, dataclasses.replace(c, data=task.block_data(c.block, space, layout),
                                            cell_keys=None)

    from . import _engine

    setup = _engine.driver_setup(None, None)
    try:
        with exe.session(setup) as submit_all:
            for i, res in submit_all(execute, payloads()):
                c = todo[i]
                if isinstance(res, BaseException):
                    res = _error_block(res, c, defn)
                _check_result(res, c, defn, nd)
                st.commit(c.key, c.block, res, cell_keys=c.cell_keys)
                if bar is not None:
                    bar.update(size(c))
    finally:
        if bar is not None:
            bar.close()
    return st.dataset()


def _error_block(exc, chunk, defn):
    """The results of a chunk whose task raised: every cell ``status="error"`` with the
    exception in ``error``, fill values elsewhere."""
    from ._store import _vars
    from ._tasks import _error_text

    ext = tuple(b - a for a, b in chunk.block)
    out = {}
    for name, v in _vars(defn).items():
        shape = ext + tuple(s for _, s in v.extra)
        out[name] = np.full(shape, v.fill, dtype=object if v.kind == "str" else None)
    if "status" in out:
        out["status"][...] = "error"
    if "error" in out:
        out["error"][...] = _error_text(exc)
    return {k: a.astype(str) if a.dtype == object else a for k, a in out.items()}


def _check_result(res, chunk, defn, nd):
    ext = tuple(b - a for a, b in chunk.block)
    for name, v in defn["variables"].items():
        if name not in res:
            raise ValueError(f"task: the result of chunk {chunk.key} has no variable {name!r}")
        want = ext + tuple(int(s) for _, s in v["extra"])
        if np.shape(res[name]) != want:
            raise ValueError(f"task: variable {name!r} of chunk {chunk.key} has shape "
                             f"{np.shape(res[name])}, expected {want}")


def best(ds, over, var="required_preload"):
    """The best design of every slice: for each combination of the dims not in ``over``, the
    cell over ``over`` with the least ``var`` among the certified (synthesize) or feasible
    (preload) cells.

    Args:
        ds: a sweep Dataset (:func:`run` or :func:`load`).
        over: a dim or dims to choose over (e.g. ``("seed",)`` or ``("b", "seed")``).
        var: the variable to minimise.

    Returns:
        A Dataset over the remaining dims: every variable at the chosen cell, the chosen
        coordinates of ``over`` as coordinates of the same name, and ``found`` (False where no
        cell of the slice is certified / feasible; its variables are then those of the first
        cell).

    Examples:
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> batch = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (4, 3)))
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(wrenches=W, mu=[0.5, 1.0, 2.0], load_scale=[1.0, 2.0])
        >>> ds = rg.sweep.run(space, rg.sweep.Preload(batch))
        >>> top = rg.sweep.best(ds, over="grasp")              # the best grasp per (mu, load_scale)
        >>> top.required_preload.dims, bool(top.found.all())
        (('mu', 'load_scale'), True)
    """
    import xarray as xr

    over = [over] if isinstance(over, str) else list(over)
    for d in over:
        if d not in ds.dims:
            raise ValueError(f"over: {d!r} is not a dim of the sweep (dims {list(ds.dims)})")
    if var not in ds:
        raise ValueError(f"var: no variable {var!r} in the sweep")
    ok_name = "certified" if "certified" in ds else "feasible"
    v = ds[var]
    ok = ds[ok_name] & ds["done"] & np.isfinite(v)
    keep = [d for d in v.dims if d not in over]
    score = v.where(ok, np.inf).transpose(*keep, *over).values
    flat = score.reshape(score.shape[:len(keep)] + (-1,))
    arg = flat.argmin(-1)
    found = np.take_along_axis(flat, arg[..., None], -1)[..., 0] < np.inf
    sizes = [ds.sizes[d] for d in over]
    out = {}
    for name, x in ds.data_vars.items():
        if not any(d in x.dims for d in over):
            out[name] = x
            continue
        x = x.broadcast_like(v)  # e.g. the grasps' points (grasp, ...) at the best grasp per mu
        rest = [d for d in x.dims if d not in keep and d not in over]
        a = x.transpose(*keep, *over, *rest).values
        a = a.reshape(a.shape[:len(keep)] + (-1,) + a.shape[len(keep) + len(over):])
        ix = arg.reshape(arg.shape + (1,) * (a.ndim - len(keep)))
        out[name] = (keep + rest, np.take_along_axis(a, ix, len(keep)).squeeze(len(keep)))
    res = xr.Dataset(out, coords={d: ds[d] for d in keep if d in ds.coords}, attrs=ds.attrs)
    multi = np.unravel_index(arg, sizes)
    for d, m in zip(over, multi):
        res.coords[d] = (keep, np.asarray(ds[d].values)[m]) if d in ds.coords else (keep, m)
    res["found"] = (keep, found)
    return res
