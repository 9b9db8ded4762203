"""Design-space sweeps: fixed grasps over friction x load sets, synthesis over shape x mu x W grids.

Two jobs that grasp and fixture studies run by the thousand:

* :func:`preload_grid` — the exact minimal robust preload of B fixed grasps for every friction
  coefficient and every wrench set: (B, M, L) arrays, solved by
  :func:`robustgrasp.min_preload_batch` (batch axis last, ~2e5 planar grasps/s). A wrench set
  compiles once (its vertex count is a static shape); the friction values reuse the compile.
* :func:`synthesize_grid` — one :func:`robustgrasp.synthesize` per cell of shapes x mu x W, each
  certified in float64, collected in a :class:`SweepTable`. ``processes > 1`` runs the cells in
  *spawned* worker processes (never a ``fork`` of a process that has imported JAX), each with
  JAX's persistent compilation cache, so a shape type compiles once per machine rather than
  once per worker. Shapes of one type and table size share compiled kernels within a process.

Both take ``progress=True`` for a tqdm bar (the ``[sweep]`` extra).
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from ._batched import min_preload_batch
from ._cache import default_cache_dir, enable_persistent_cache
from ._contacts import Contacts
from ._wrenches import WrenchSet

__all__ = ["PreloadGrid", "SweepTable", "preload_grid", "synthesize_grid"]


def _wrench_list(wrench_sets) -> list[WrenchSet]:
    ws = [wrench_sets] if isinstance(wrench_sets, WrenchSet) else list(wrench_sets)
    if not ws or not all(isinstance(w, WrenchSet) for w in ws):
        raise ValueError("wrench_sets: expected a WrenchSet or a non-empty sequence of them")
    if len({w.dim for w in ws}) != 1:
        raise ValueError(f"wrench_sets: mixed dimensions {sorted({w.dim for w in ws})}")
    return ws


def _mu_list(mus) -> np.ndarray:
    m = np.atleast_1d(np.asarray(mus, np.float64))
    if m.ndim != 1 or m.size == 0 or not np.all(np.isfinite(m)) or np.any(m < 0):
        raise ValueError(f"mus: expected a non-empty 1-D sequence of finite values >= 0, got {mus}")
    return m


def _bar(total, desc, progress):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, leave=False)


# ----------------------------------------------------------------------------- fixed grasps
@dataclasses.dataclass(frozen=True)
class PreloadGrid:
    """Minimal robust preloads of B grasps x M friction values x L wrench sets (numpy).

    Attributes:
        value: (B, M, L) sum or max of normal preloads [N]; +inf where no preload resists W.
        feasible: (B, M, L) bool.
        status: (B, M, L) :class:`robustgrasp.PreloadStatus` codes.
        forces: (B, M, L, D) the minimal preloads f0 [N] (NaN where infeasible).
        mus: (M,) friction coefficients; objective: ``"sum"`` or ``"max"``.
    """

    value: np.ndarray
    feasible: np.ndarray
    status: np.ndarray
    forces: np.ndarray
    mus: np.ndarray
    objective: str

    def feasible_fraction(self) -> np.ndarray:
        """(M, L): the share of the grasps that can resist each load set at each friction."""
        return self.feasible.mean(axis=0)


def preload_grid(
    contacts: Contacts,
    wrench_sets,
    mus=None,
    stiffness_ratio=math.inf,
    objective="sum",
    include_unloaded=True,
    cone="pyramid",
    facets=8,
    progress=False,
) -> PreloadGrid:
    """The exact minimal robust preload of every grasp at every friction value and load set.

    Args:
        contacts: a batch of B grasps (a :class:`robustgrasp.Contacts` with one leading axis,
            as ``jax.vmap`` of a constructor returns); point or frictionless contacts.
        wrench_sets: a :class:`robustgrasp.WrenchSet` or a sequence of L of them.
        mus: M friction coefficients, each applied to every contact (default: the contacts' own
            mu, M = 1).
        stiffness_ratio, objective, include_unloaded, cone, facets: as
            :func:`robustgrasp.min_preload_batch`.
        progress: show a tqdm progress bar over the M x L cells.

    Returns:
        :class:`PreloadGrid` with (B, M, L) arrays.
    """
    ws = _wrench_list(wrench_sets)
    if not isinstance(contacts, Contacts) or contacts.points.ndim != 3:
        raise ValueError("contacts: expected a batch of robustgrasp.Contacts (points (B, k, d))")
    if mus is None:
        mu_vals = [np.asarray(contacts.mu, np.float64)]
        mus_out = np.array([np.nan])
    else:
        mus_out = _mu_list(mus)
        mu_vals = [np.full(contacts.mu.shape, m) for m in mus_out]
    bar = _bar(len(mu_vals) * len(ws), "preload grid", progress)
    out = {k: [] for k in ("value", "feasible", "status", "forces")}
    for mu in mu_vals:
        c = contacts.replace(mu=mu)  # numpy: mu > 0 is decided statically (fewer LP rows)
        cols = {k: [] for k in out}
        for W in ws:
            r = min_preload_batch(c, W, stiffness_ratio, objective, include_unloaded, cone, facets)
            for k in out:
                cols[k].append(np.asarray(getattr(r, k)))
            if bar is not None:
                bar.update(1)
        for k in out:
            out[k].append(np.stack(cols[k], axis=1))  # (B, L, ...)
    if bar is not None:
        bar.close()
    arr = {k: np.stack(v, axis=1) for k, v in out.items()}  # (B, M, L, ...)
    return PreloadGrid(arr["value"], arr["feasible"], arr["status"], arr["forces"], mus_out,
                       objective)


# ----------------------------------------------------------------------------- synthesis grid
@dataclasses.dataclass(frozen=True)
class SweepTable:
    """One row per cell of a :func:`synthesize_grid`, in (shape, mu, wrench set) order.

    Each row is a dict: ``shape``, ``mu_index``, ``wrenches`` (indices into the sweep's lists),
    ``mu``, ``status``, ``value`` [N] (inf when infeasible), ``margin``, ``params``, ``preload``,
    ``time`` [s], ``evaluations``, ``message``.
    """

    rows: list

    def __len__(self):
        return len(self.rows)

    def column(self, name: str) -> np.ndarray:
        """One field of every row as a numpy array (e.g. ``table.column("value")``)."""
        if not self.rows or name not in self.rows[0]:
            raise ValueError(f"name: no column {name!r}; columns are "
                             f"{sorted(self.rows[0]) if self.rows else []}")
        vals = [r[name] for r in self.rows]
        try:
            return np.asarray(vals, dtype=np.float64)
        except (TypeError, ValueError):
            return np.asarray(vals, dtype=object)

    def grid(self, name: str = "value") -> np.ndarray:
        """A numeric column reshaped to (shapes, mus, wrench sets)."""
        n = [1 + max(r[key] for r in self.rows) for key in ("shape", "mu_index", "wrenches")]
        return self.column(name).reshape(n)

    def to_json(self) -> str:
        return json.dumps(self.rows)


def _cell_row(i_shape, i_mu, i_w, mu, design) -> dict:
    d = design.to_dict()
    return dict(shape=i_shape, mu_index=i_mu, mu=float(mu), wrenches=i_w, status=design.status,
                value=d["value"], margin=d["margin"], params=d["params"],
                preload=d.get("preload"), time=d["time"], evaluations=d["evaluations"],
                message=design.message)


def _run_cell(task) -> dict:
    from ._synthesis import synthesize

    (i_shape, i_mu, i_w), shape, mu, W, n_contacts, kwargs = task
    design = synthesize(shape, n_contacts, W, mu=mu, **kwargs)
    return _cell_row(i_shape, i_mu, i_w, mu, design)


def _init_worker(x64: bool, cache_dir: str | None):
    import jax

    jax.config.update("jax_enable_x64", x64)
    if cache_dir:
        enable_persistent_cache(cache_dir)


def synthesize_grid(
    shapes: Sequence[Any],
    n_contacts: int,
    wrench_sets,
    mus,
    processes: int = 1,
    progress: bool = False,
    cache_dir: str | None = None,
    **synthesize_kwargs,
) -> SweepTable:
    """:func:`robustgrasp.synthesize` for every (shape, mu, wrench set), in order.

    Args:
        shapes: a sequence of :mod:`robustgrasp.shapes` shapes (one dimension).
        n_contacts: contacts per grasp.
        wrench_sets: a WrenchSet or a sequence of them (dimension of the shapes).
        mus: friction coefficients.
        processes: worker processes; 1 runs here. More start with ``spawn`` (JAX is not
            fork-safe) and share the persistent compilation cache ``cache_dir`` (default
            ``$ROBUSTGRASP_JAX_CACHE`` or ``~/.cache/robustgrasp/jax``; "" for none); a worker's
            first cells compile unless the cache already holds the kernels.
        progress: tqdm bar over the cells.
        **synthesize_kwargs: passed to every call (``method``, ``objective``, ``seed``,
            ``stiffness_ratio``, ``constraints``, ``n_samples``, ...).

    Returns:
        :class:`SweepTable`; infeasible cells have status ``"infeasible"`` and value inf.
    """
    import jax

    shapes = list(shapes)
    if not shapes or not all(hasattr(s, "boundary") and hasattr(s, "dim") for s in shapes):
        raise ValueError("shapes: expected a non-empty sequence of robustgrasp.shapes shapes")
    if len({int(s.dim) for s in shapes}) != 1:
        raise ValueError("shapes: mix of planar and spatial shapes; sweep them separately")
    ws = _wrench_list(wrench_sets)
    mu_arr = _mu_list(mus)
    if not isinstance(processes, int) or processes < 1:
        raise ValueError(f"processes: expected an int >= 1, got {processes!r}")
    if "progress" in synthesize_kwargs:
        raise ValueError("progress: applies to the whole sweep, not to each synthesis")
    tasks = [((i, j, l), s, float(m), W, n_contacts, synthesize_kwargs)
             for i, s in enumerate(shapes) for j, m in enumerate(mu_arr) for l, W in enumerate(ws)]
    bar = _bar(len(tasks), "synthesize grid", progress)
    rows: list = [None] * len(tasks)
    if processes == 1:
        for t, task in enumerate(tasks):
            rows[t] = _run_cell(task)
            if bar is not None:
                bar.update(1)
    else:
        ctx = multiprocessing.get_context("spawn")
        cache = default_cache_dir() if cache_dir is None else cache_dir or None
        x64 = bool(jax.config.jax_enable_x64)
        with ProcessPoolExecutor(processes, mp_context=ctx, initializer=_init_worker,
                                 initargs=(x64, cache)) as pool:
            futures = {pool.submit(_run_cell, task): t for t, task in enumerate(tasks)}
            for fut in as_completed(futures):
                rows[futures[fut]] = fut.result()
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    return SweepTable(rows)
