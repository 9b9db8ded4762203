"""Design-space sweeps: one API over a parameter space, on one core, local processes or Dask.

    >>> space = rg.sweep.Space(shape={"type": "Ellipse", "a": 0.05, "b": [0.02, 0.025]},
    ...                        wrenches=W, mu=[0.3, 0.5, 1.0], load_scale=[1, 2], seed=[0, 1])
    >>> ds = rg.sweep.run(space, rg.sweep.Synthesize(n_iters=6), store="out/ellipse",
    ...                   executor="processes", progress=True)      # an xarray Dataset
    >>> ds.required_preload.sel(mu=0.5)                              # dims (b, load_scale, seed)
    >>> rg.sweep.best(ds, over="seed")                               # the best design per slice
    >>> rg.plot.sweep(ds, x="mu", y="b")                             # heat map, best marked

* :class:`Space` — named axes (lists) and fixed values: shape fields, ``mu``, ``load_scale``,
  ``wrenches``, ``stiffness_ratio``, ``n_contacts``, ``seed``, ``objective``.
* Tasks: :class:`Synthesize` (one :func:`robustgrasp.synthesize` per cell, certified in float64)
  and :class:`Preload` (fixed grasps: :func:`robustgrasp.min_preload_batch` over the grid).
* Executors: :class:`InProcess` (default; jit caches stay warm), :class:`Processes` (spawned,
  a shared persistent compilation cache, one thread each), :class:`Dask` (a ``LocalCluster``,
  or a real cluster's scheduler address; Dask reruns the chunks of a worker that died).
* Nothing lost, nothing twice: every cell has a deterministic key (:func:`task_key`: a hash of
  its parameters, seed and the task); cells are grouped in chunks, each committed atomically to
  the store (one Parquet part, written then renamed); ``resume=True`` skips committed chunks. A
  cell that raises is recorded (``status="error"``, ``error``) and the sweep goes on.
* Results: an xarray Dataset (dims = the axes) from :func:`run` or :func:`load` (also while a
  sweep runs); ``ds.to_dataframe()`` for tables; :func:`best` for the best design per slice.

The ``[sweep]`` extra installs what this needs (dask[distributed], xarray, pandas, pyarrow,
tqdm); ``import robustgrasp`` does not import any of them. Running on a multi-machine Dask
cluster: see benchmarks/README.md ("Sweeps on a Dask cluster").
"""

from ._config import from_config as from_config
from ._config import read_config as read_config
from ._executors import Dask as Dask
from ._executors import Executor as Executor
from ._executors import InProcess as InProcess
from ._executors import Processes as Processes
from ._run import best as best
from ._run import plan as plan
from ._run import run as run
from ._space import Space as Space
from ._space import task_key as task_key
from ._store import load as load
from ._tasks import Preload as Preload
from ._tasks import Synthesize as Synthesize
from ._tasks import Task as Task

__all__ = ["Space", "Synthesize", "Preload", "Task", "run", "load", "best", "plan", "task_key",
           "InProcess", "Processes", "Dask", "Executor", "from_config", "read_config"]
