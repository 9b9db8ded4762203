"""A sweep described in a TOML file (``robustgrasp sweep config.toml``).

Example (every ``[space]`` entry is a value, or a list that makes it a swept axis, in file
order; lengths m, forces N, torques N m about the object origin)::

    [space]
    mu = [0.3, 0.5, 1.0]
    load_scale = [1.0, 2.0]
    seed = [0, 1]
    n_contacts = 3
    stiffness_ratio = inf          # TOML's inf: arbitrary stiffnesses (the paper's bound)
    objective = "max"

    [space.shape]                  # a shape spec; a list-valued field is an axis (here b)
    type = "Ellipse"
    a = 0.05
    b = [0.02, 0.025]

    [space.wrenches]               # box = [lower..., upper...] or vertices = [[...], ...]
    box = [-1, -1, -0.02, 1, 1, 0.02]

    [task]                         # "synthesize" (options of robustgrasp.synthesize) ...
    kind = "synthesize"
    n_samples = 256
    n_iters = 4

    [store]
    path = "sweeps/ellipse"        # relative to the config file
    chunk = 4

    [executor]
    kind = "processes"             # "inprocess", "processes" or "dask"
    workers = 2
    # address = "tcp://scheduler:8786"   # dask: an existing cluster's scheduler

For fixed grasps, ``[task] kind = "preload"`` with ``grasps = "grasps.npz"`` (arrays
``points`` (B, k, d), ``normals``, optionally ``mu``), or ``random = 1000`` placements (PRNG
``random_seed``) of ``n_contacts`` contacts on the shape ``[task.shape]``; options
``include_unloaded``, ``cone``, ``facets``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

import numpy as np

from ._executors import Dask, InProcess, Processes
from ._space import Space
from ._tasks import Preload, Synthesize

__all__ = ["from_config", "read_config"]

_SECTIONS = ("space", "task", "store", "executor")


def read_config(path) -> dict:
    """The TOML file at ``path`` as a dict (``tomllib``; ``tomli`` before Python 3.11).

    Examples:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "sweep.toml")
        >>> lines = ["[space]", "mu = [0.3, 0.5]", "n_contacts = 3",
        ...          "[space.shape]", 'type = "Ellipse"', "a = 0.05", "b = 0.025",
        ...          "[space.wrenches]", "box = [-1, -1, -0.02, 1, 1, 0.02]",
        ...          "[task]", 'kind = "synthesize"', "n_samples = 64"]
        >>> with open(path, "w") as fh:
        ...     for line in lines:
        ...         print(line, file=fh)
        >>> cfg = rg.sweep.read_config(path)
        >>> cfg["space"]["mu"], cfg["task"]["kind"]
        ([0.3, 0.5], 'synthesize')
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as e:
        raise ValueError(f"config: cannot read {path!r}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config: {path} is not valid TOML: {e}") from None


def _grasps(task: dict, base: str):
    import jax

    from . import _engine

    if "grasps" in task:
        f = os.path.join(base, task.pop("grasps"))
        try:
            with np.load(f) as z:
                P, N = np.asarray(z["points"], float), np.asarray(z["normals"], float)
                mu = np.asarray(z["mu"], float) if "mu" in z.files else 0.5
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"task.grasps: cannot read points / normals from {f!r}: {e}") \
                from None
        if P.ndim != 3 or P.shape != N.shape or P.shape[-1] not in (2, 3):
            raise ValueError(f"task.grasps: points and normals must be (B, k, 2|3) arrays, got "
                             f"{P.shape} and {N.shape}")
        from .._contacts import Contacts

        make = Contacts.planar if P.shape[-1] == 2 else Contacts.spatial
        mu = np.broadcast_to(mu, P.shape[:2])
        return jax.vmap(lambda p, n, m: make(p, n, mu=m))(P, N, mu)
    if "random" in task:
        n = task.pop("random")
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"task.random: expected a number of placements >= 1, got {n!r}")
        if "shape" not in task:
            raise ValueError("task.shape: random placements need a shape ([task.shape])")
        shape = _engine.make_shape(task.pop("shape"))
        k = task.pop("n_contacts", 3)
        key = jax.random.PRNGKey(int(task.pop("random_seed", 0)))
        params = jax.vmap(lambda kk: shape.random_params(kk, k))(jax.random.split(key, n))
        return jax.vmap(lambda p: shape.contacts(p, task.get("mu", 0.5)))(params)
    raise ValueError("task: the preload task needs grasps = \"file.npz\" or random = N")


def from_config(cfg: Mapping, base: str = ".", overrides: Mapping | None = None) -> dict:
    """``dict(space=, task=, store=, executor=, chunk=)`` for :func:`robustgrasp.sweep.run` from
    a config (see the module docstring); relative paths are taken from ``base``.
    ``overrides`` (the command line's) replace store / executor entries.

    Examples:
        >>> cfg = {"space": {"mu": [0.3, 0.5], "n_contacts": 3,
        ...                  "shape": {"type": "Ellipse", "a": 0.05, "b": 0.025},
        ...                  "wrenches": {"box": [-1, -1, -0.02, 1, 1, 0.02]}},
        ...        "task": {"kind": "synthesize", "n_samples": 64}}
        >>> kw = rg.sweep.from_config(cfg)
        >>> kw["space"].dims, type(kw["task"]).__name__
        (('mu',), 'Synthesize')
    """
    cfg = {k: dict(v) if isinstance(v, Mapping) else v for k, v in cfg.items()}
    bad = [k for k in cfg if k not in _SECTIONS]
    if bad:
        raise ValueError(f"config: unknown section [{bad[0]}]; expected {list(_SECTIONS)}")
    space_cfg = dict(cfg.get("space") or {})
    if not space_cfg:
        raise ValueError("config: no [space] section")
    task_cfg = dict(cfg.get("task") or {})
    kind = task_cfg.pop("kind", "synthesize")
    if kind == "synthesize":
        task = Synthesize(**task_cfg)
    elif kind == "preload":
        contacts = _grasps(task_cfg, base)
        task_cfg.pop("mu", None)
        task = Preload(contacts, **task_cfg)
    else:
        raise ValueError(f"task.kind: expected 'synthesize' or 'preload', got {kind!r}")
    space = Space(**space_cfg)
    store_cfg = dict(cfg.get("store") or {})
    ex_cfg = dict(cfg.get("executor") or {})
    for k, v in (overrides or {}).items():
        if v is None:
            continue
        if k in ("path", "chunk"):
            store_cfg[k] = v
        else:
            ex_cfg[k] = v
    bad = [k for k in store_cfg if k not in ("path", "chunk")]
    if bad:
        raise ValueError(f"store.{bad[0]}: unknown; expected path, chunk")
    path = store_cfg.get("path")
    if path is not None:
        path = os.path.join(base, os.path.expanduser(str(path)))
    ex_kind = ex_cfg.pop("kind", "inprocess")
    workers = ex_cfg.pop("workers", None)
    threads = ex_cfg.pop("threads_per_worker", 1)
    cache = ex_cfg.pop("cache_dir", None)
    address = ex_cfg.pop("address", None)
    if ex_cfg:
        raise ValueError(f"executor.{next(iter(ex_cfg))}: unknown; expected kind, workers, "
                         "threads_per_worker, cache_dir, address")
    if address is not None and ex_kind in ("inprocess", None):
        ex_kind = "dask"
    if ex_kind == "inprocess":
        executor = InProcess()
    elif ex_kind == "processes":
        executor = Processes(workers, threads_per_worker=threads, cache_dir=cache)
    elif ex_kind == "dask":
        executor = Dask(address, n_workers=workers, threads_per_worker=threads, cache_dir=cache)
    else:
        raise ValueError(f"executor.kind: expected 'inprocess', 'processes' or 'dask', got "
                         f"{ex_kind!r}")
    return dict(space=space, task=task, store=path, executor=executor,
                chunk=store_cfg.get("chunk"))
