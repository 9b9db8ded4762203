"""Where a sweep's chunks run: in this process, in spawned local processes, or on Dask.

Every executor has the same face: ``with executor.session(setup) as submit_all:`` then
``for i, result in submit_all(fn, payloads): ...`` yields results as they complete (or the
exception a chunk raised, which the driver records for its cells). The driver commits each one;
the executors never touch the store.

* :class:`InProcess` — chunk after chunk here; the jit caches stay warm across chunks.
* :class:`Processes` — a ``concurrent.futures.ProcessPoolExecutor`` of *spawned* workers (a
  ``fork`` of a process that has imported JAX can deadlock), each configured once: the driver's
  float64 setting, JAX's persistent compilation cache on a shared path (a kernel compiles once
  per machine, later workers load it), one thread per worker by default.
* :class:`Dask` — a ``dask.distributed.Client``: a ``LocalCluster`` of worker processes (its
  nanny spawns them) or an existing scheduler (``"tcp://scheduler:8786"``). Dask distributes the
  chunks, reruns those of a worker that died, and the driver keeps a bounded number in flight
  (back-pressure) so results stream into the store.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os

__all__ = ["Executor", "InProcess", "Processes", "Dask", "resolve_executor"]


class Executor:
    """Base: ``session(setup)`` is a context manager giving ``submit_all(fn, payloads)``.

    Examples:
        >>> [cls().describe() for cls in (rg.sweep.InProcess,)]
        ['in-process']
        >>> issubclass(rg.sweep.Processes, rg.sweep.Executor)
        True
    """

    workers = 1

    def describe(self) -> str:
        return type(self).__name__.lower()

    @contextlib.contextmanager
    def session(self, setup):  # pragma: no cover - interface
        raise NotImplementedError
        yield


class InProcess(Executor):
    """Run every chunk in this process, in order (no process start-up, no pickling).

    Examples:
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> batch = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (4, 3)))
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(wrenches=W, mu=[0.5, 1.0, 2.0], load_scale=[1.0, 2.0])
        >>> ds = rg.sweep.run(space, rg.sweep.Preload(batch), executor=rg.sweep.InProcess())
        >>> int(ds.feasible.sum()) >= 1
        True
    """

    def describe(self):
        return "in-process"

    @contextlib.contextmanager
    def session(self, setup):
        def submit_all(fn, payloads):
            for i, args in enumerate(payloads):
                try:  # this process keeps its own JAX settings: no setup
                    res = fn(None, *args)
                except Exception as e:  # the driver records it for the chunk's cells
                    res = e
                yield i, res

        yield submit_all


def _window(n_workers, max_in_flight):
    return max_in_flight if max_in_flight is not None else max(2, 2 * n_workers)


class Processes(Executor):
    """Spawned local worker processes (``concurrent.futures``).

    Args:
        n_workers: processes (default ``os.cpu_count()``).
        threads_per_worker: threads each worker's XLA and BLAS may use (default 1, so that
            ``n_workers`` processes use ``n_workers`` cores; None leaves them unlimited).
        cache_dir: JAX's persistent compilation cache, shared by the workers (default
            ``$ROBUSTGRASP_JAX_CACHE`` or ``~/.cache/robustgrasp/jax``; ``""`` for none).
        max_in_flight: chunks submitted ahead (default 2 per worker).

    A worker that dies breaks the pool: the run stops with an error and ``resume=True``
    continues it (use :class:`Dask` to have lost chunks rerun automatically).

    Examples:
        Spawned workers (each imports JAX: worth it for sweeps of minutes, not for this example):

        >>> ex = rg.sweep.Processes(n_workers=2)
        >>> ex.workers, ex.describe()
        (2, '2 spawned processes')
    """

    def __init__(self, n_workers=None, threads_per_worker=1, cache_dir=None, max_in_flight=None):
        n = (os.cpu_count() or 1) if n_workers is None else n_workers
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n_workers: expected an int >= 1, got {n_workers!r}")
        _check_threads(threads_per_worker)
        self.workers, self.threads, self.cache_dir = n, threads_per_worker, cache_dir
        self.max_in_flight = max_in_flight

    def describe(self):
        return f"{self.workers} spawned process{'es' if self.workers > 1 else ''}"

    @contextlib.contextmanager
    def session(self, setup):
        from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, ProcessPoolExecutor, wait

        from . import _engine

        setup = dict(setup, threads=self.threads,
                     cache_dir=_engine.driver_setup(self.threads, self.cache_dir)["cache_dir"])
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(self.workers, mp_context=ctx,
                                   initializer=_engine.setup_process, initargs=(setup,))

        def submit_all(fn, payloads):
            it = iter(enumerate(payloads))
            pending = {}
            window = _window(self.workers, self.max_in_flight)

            def top_up():
                while len(pending) < window:
                    try:
                        i, args = next(it)
                    except StopIteration:
                        return
                    pending[pool.submit(fn, setup, *args)] = i

            top_up()
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = pending.pop(fut)
                    e = fut.exception()
                    if isinstance(e, BrokenExecutor):  # a worker died: stop (resume later)
                        raise e
                    yield i, fut.result() if e is None else e
                top_up()

        try:
            yield submit_all
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class Dask(Executor):
    """Dask distributed: a local cluster, a scheduler address or an existing client.

    Args:
        client: a ``dask.distributed.Client``, a scheduler address (``"tcp://host:8786"``), or
            None for a ``LocalCluster(processes=True)`` started (and closed) by the run.
        n_workers: workers of the local cluster (default ``os.cpu_count()``).
        threads_per_worker: of the local cluster (default 1: one task per process, XLA and BLAS
            limited to one thread). Workers of an existing cluster keep their own settings:
            start them with ``--nthreads 1`` and ``OMP_NUM_THREADS=1`` (see the sweep docs).
        cache_dir: JAX's persistent compilation cache on the workers (default the workers'
            ``$ROBUSTGRASP_JAX_CACHE`` or ``~/.cache/robustgrasp/jax``; a path every worker can
            reach lets a kernel compile once for the whole cluster).
        max_in_flight: chunks submitted ahead (default 2 per worker thread).
        retries: extra attempts of a chunk whose function raised (a cell that raises is
            already recorded; this is for failures outside the cells). A chunk whose worker
            died is rerun by the scheduler regardless (up to its ``allowed-failures``).

    Examples:
        A local cluster is started by the run itself; pass a scheduler address for a real cluster:

        >>> ex = rg.sweep.Dask(n_workers=2)
        >>> ex.describe()
        'dask LocalCluster, 2 workers'
    """

    def __init__(self, client=None, n_workers=None, threads_per_worker=1, cache_dir=None,
                 max_in_flight=None, retries=1):
        if client is not None and not isinstance(client, str) and not hasattr(client, "submit"):
            raise ValueError(f"client: expected a dask.distributed.Client, a scheduler address "
                             f"or None, got {type(client).__name__}")
        _check_threads(threads_per_worker)
        n = (os.cpu_count() or 1) if n_workers is None else n_workers
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n_workers: expected an int >= 1, got {n_workers!r}")
        self.client, self.workers, self.threads = client, n, threads_per_worker
        self.cache_dir, self.max_in_flight, self.retries = cache_dir, max_in_flight, retries

    def describe(self):
        if self.client is None:
            return f"dask LocalCluster, {self.workers} worker{'s' if self.workers > 1 else ''}"
        return f"dask {self.client if isinstance(self.client, str) else 'client'}"

    @contextlib.contextmanager
    def session(self, setup):
        import dask
        from distributed import Client, LocalCluster, as_completed

        from . import _engine

        setup = dict(setup, threads=self.threads if self.client is None else None)
        if self.cache_dir is not None:
            setup["cache_dir"] = self.cache_dir or None
        elif self.client is None:
            setup["cache_dir"] = _engine.driver_setup(self.threads, None)["cache_dir"]
        else:
            setup["cache_dir"] = "default"  # each worker's own default (resolved there)
        with contextlib.ExitStack() as stack:
            if self.client is None:
                # the workers' statistical profiler (a stack sample every 10 ms) cost 6-12 % of
                # the synthesis throughput here: off in the clusters the run starts
                stack.enter_context(dask.config.set({"distributed.worker.profile.enabled": False}))
                cluster = stack.enter_context(LocalCluster(
                    n_workers=self.workers, threads_per_worker=self.threads or 1,
                    processes=True, dashboard_address=None, silence_logs=40,
                    env=_engine.thread_env(self.threads)))
                client = stack.enter_context(Client(cluster))
            elif isinstance(self.client, str):
                client = stack.enter_context(Client(self.client))
            else:
                client = self.client
            threads = sum(client.nthreads().values()) or self.workers

            def submit_all(fn, payloads):
                it = iter(enumerate(payloads))
                index = {}
                ac = as_completed()

                def submit_next():
                    try:
                        i, args = next(it)
                    except StopIteration:
                        return False
                    chunk = args[-1]
                    fut = client.submit(fn, setup, *args, key=f"robustgrasp-sweep-{chunk.key}",
                                        pure=False, retries=self.retries)
                    index[fut.key] = i
                    ac.add(fut)
                    return True

                for _ in range(_window(threads, self.max_in_flight)):
                    if not submit_next():
                        break
                for fut in ac:
                    i = index.pop(fut.key)
                    # an error after the retries (or KilledWorker: the chunk killed its
                    # worker more than allowed-failures times) is recorded for its cells
                    result = fut.result() if fut.status != "error" else fut.exception()
                    fut.release()
                    yield i, result
                    submit_next()

            yield submit_all


def _check_threads(t):
    if t is not None and (not isinstance(t, int) or t < 1):
        raise ValueError(f"threads_per_worker: expected an int >= 1 or None, got {t!r}")


def resolve_executor(executor) -> Executor:
    """``None`` / ``"inprocess"``, ``"processes"``, ``"dask"``, a scheduler address
    ``"tcp://..."``, a ``dask.distributed.Client`` or an :class:`Executor`."""
    if executor is None or executor == "inprocess":
        return InProcess()
    if isinstance(executor, Executor):
        return executor
    if executor == "processes":
        return Processes()
    if executor == "dask":
        return Dask()
    if isinstance(executor, str) and "://" in executor:
        return Dask(executor)
    if hasattr(executor, "submit") and hasattr(executor, "scheduler_info"):
        return Dask(executor)
    raise ValueError(f"executor: expected 'inprocess', 'processes', 'dask', a scheduler address, "
                     f"a dask Client or a robustgrasp.sweep executor, got {executor!r}")
