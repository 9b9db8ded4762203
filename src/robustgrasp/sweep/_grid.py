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
import math

import numpy as np

from .._batched import min_preload_batch
from .._contacts import Contacts
from .._wrenches import WrenchSet

__all__ = ["PreloadGrid", "preload_grid"]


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
