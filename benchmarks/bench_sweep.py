"""Benchmark of design-space sweeps: executors, per-task overhead, the store, the preload fast path.

One run, the same work for every executor (float64, planar ellipse k = 3, |W| = 8):

* **designs per minute**: certified syntheses (n_samples 1024, n_iters 6, steps 60; mu x seed
  cells of one shape, so one set of kernels) in-process, in 2 spawned processes, on a Dask
  ``LocalCluster`` with 1 and 2 workers (one thread each), one design per chunk. The steady
  rate is read from the driver's commit times after the first quarter of the results; "first
  design" is the time to the first result (process spawn, imports, loading the kernels from the
  persistent compile cache, warmed beforehand; in-process: the jit caches are warm).
* **per-task overhead**: the steady time per chunk of a task that computes nothing (one cell
  per chunk): what a chunk costs in scheduling, pickling, transport and the driver.
* **store**: rows/s committed by the Parquet store (one part per chunk: write, fsync, rename)
  against the same variables written as Zarr region writes plus an atomic done-marker (the
  alternative considered), for chunks of 1, 16 and 256 rows; and the time to read the sweep back
  as an xarray Dataset.
* **preload grid**: the engine called directly (a loop of ``min_preload_batch`` over mu x W into
  a numpy array, what the former ``preload_grid`` did) against ``run(space, Preload(contacts))``
  in memory and with a store, for B grasps x 12 mu x 2 W.

The machine is shared with other jobs while this runs: compare ratios within one run.
``--quick`` runs small sizes (a smoke test).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time

import numpy as np

from robustgrasp import sweep
from robustgrasp.sweep import _engine
from robustgrasp.sweep._tasks import _stack

QUICK = "--quick" in sys.argv


def _problem():
    import robustgrasp as rg

    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    return W, {"type": "Ellipse", "a": 0.05, "b": 0.025}


def _space(n_cells):
    W, shape = _problem()
    n_mu = 4
    n_seed = max(1, n_cells // n_mu)
    return sweep.Space(shape=shape, wrenches=W, mu=list(np.linspace(0.4, 1.0, n_mu)),
                       seed=list(range(n_seed)))


SYNTH = dict(n_samples=256, n_iters=4, steps=30) if QUICK else dict(n_samples=1024, n_iters=6,
                                                                        steps=60)


class NullTask(sweep.Synthesize):
    """A task that computes nothing: what a chunk costs besides its work."""

    def compute(self, chunk):
        rows = [_engine.empty_synthesis_row(3, 2, 2) for _ in chunk.cells]
        for r in rows:
            r["status"] = "certified"
        return _stack(rows, chunk.axes_shape)


def _null_task():
    return NullTask(**SYNTH)


def _executors(cache):
    return [
        ("in-process", lambda: sweep.InProcess()),
        ("2 spawned processes", lambda: sweep.Processes(2, cache_dir=cache)),
        ("Dask LocalCluster, 1 worker", lambda: sweep.Dask(n_workers=1, cache_dir=cache)),
        ("Dask LocalCluster, 2 workers", lambda: sweep.Dask(n_workers=2, cache_dir=cache)),
    ]


def _timed_run(space, task, executor):
    """(wall s, commit times from the start) of one in-memory sweep, chunk = 1 cell."""
    from robustgrasp.sweep import _store

    stamps = []
    commit = _store.MemoryStore.commit

    def stamped(self, *a, **k):
        stamps.append(time.perf_counter())
        return commit(self, *a, **k)

    _store.MemoryStore.commit = stamped
    try:
        t0 = time.perf_counter()
        ds = sweep.run(space, task, executor=executor, chunk=1)
        wall = time.perf_counter() - t0
    finally:
        _store.MemoryStore.commit = commit
    return wall, np.array(stamps) - t0, ds


def _steady_rate(stamps):
    """Chunks per second between the first quarter and the last result (start-up excluded)."""
    q = len(stamps) // 4
    return (len(stamps) - 1 - q) / max(stamps[-1] - stamps[q], 1e-9)


def bench_executors(cache):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    n = 8 if QUICK else 96
    m = 40 if QUICK else 400
    sweep.run(_space(n), sweep.Synthesize(**SYNTH))  # compile here (and fill the disk cache)
    sweep.run(_space(4), sweep.Synthesize(**SYNTH), executor=sweep.Processes(1, cache_dir=cache))
    rows = []
    for name, make in _executors(cache):
        wall, stamps, ds = _timed_run(_space(n), sweep.Synthesize(**SYNTH), make())
        assert bool(ds.certified.all()), name
        rate = _steady_rate(stamps)
        _, nstamps, _ = _timed_run(_space(m), _null_task(), make())
        rows.append((name, wall, stamps[0], 60 * rate, 1e3 / _steady_rate(nstamps)))
    mem = _worker_memory(cache)
    base = rows[0][3]
    print(f"| executor ({n} designs, 1 per chunk) | wall s | first design s | designs/min "
          f"(steady) | vs in-process | per-task overhead ms |")
    print("|---|---|---|---|---|---|")
    for name, wall, first, r, o in rows:
        print(f"| {name} | {wall:.1f} | {first:.1f} | {r:.0f} | {r / base:.2f}x | {o:.2f} |")
    print()
    print("| Dask worker memory (RSS) | MB |\n|---|---|")
    for what, mb in mem:
        print(f"| {what} | {mb:.0f} |")
    print()


def _rss():
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def _worker_memory(cache):
    """RSS of one Dask worker process: idle, and after designs of the benchmark's size."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        idle = list(client.run(_rss).values())[0]
        sweep.run(_space(8), sweep.Synthesize(**SYNTH), executor=sweep.Dask(client,
                                                                              cache_dir=cache))
        after = list(client.run(_rss).values())[0]
    return [("idle worker (Python, dask, numpy)", idle),
            (f"after 8 designs (n_samples {SYNTH['n_samples']}, robustgrasp + JAX + kernels)",
             after)]


def _store_fixture(root, rows_per_chunk, n_rows):
    """A synthesize sweep's definition and fake result blocks of ``rows_per_chunk`` cells."""
    sp = _space(n_rows)
    _, layout, defn, chunks = sweep.plan(sp, _null_task(), chunk=rows_per_chunk)
    rng = np.random.default_rng(0)
    blocks = []
    for c in chunks:
        ext = tuple(b - a for a, b in c.block)
        res = {}
        for name, v in defn["variables"].items():
            shape = ext + tuple(s for _, s in v["extra"])
            if v["kind"] == "str":
                res[name] = np.full(shape, "certified" if name == "status" else "")
            elif v["kind"] == "bool":
                res[name] = rng.uniform(size=shape) > 0.5
            elif v["kind"] == "i8":
                res[name] = rng.integers(0, 1000, shape)
            else:
                res[name] = rng.uniform(size=shape)
        blocks.append((c, res))
    return defn, blocks


def _zarr_write(path, defn, blocks):
    """The alternative: Zarr arrays chunked like the blocks, region writes, a done-marker."""
    import json
    import uuid

    import zarr

    g = zarr.open_group(path, mode="w")
    ext = tuple(defn["extents"])
    arrs = {}
    for name, v in defn["variables"].items():
        extra = tuple(s for _, s in v["extra"])
        dt = {"f8": "f8", "i8": "i8", "bool": "bool", "str": str}[v["kind"]]
        arrs[name] = g.create_array(
            name, shape=tuple(defn["shape"]) + extra, chunks=ext + extra, dtype=dt,
            fill_value=np.nan if v["kind"] == "f8" else None,
            dimension_names=tuple(defn["dims"]) + tuple(e for e, _ in v["extra"]))
    os.makedirs(os.path.join(path, "_done"))
    t0 = time.perf_counter()
    for c, res in blocks:
        sl = tuple(slice(a, b) for a, b in c.block)
        for name, a in res.items():
            arrs[name][sl] = a
        tmp = os.path.join(path, "_done", f".{uuid.uuid4().hex}")
        with open(tmp, "w") as fh:
            json.dump({"block": c.block}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, os.path.join(path, "_done", c.key))
    return time.perf_counter() - t0


def bench_store():
    import warnings

    import xarray as xr

    from robustgrasp.sweep._store import ParquetStore

    n_rows = 256 if QUICK else 1024
    root = tempfile.mkdtemp(prefix="bench-sweep-store-")
    print("| rows per chunk | Parquet rows/s | Zarr rows/s | Parquet / Zarr | read back "
          f"{n_rows} rows: Parquet s | Zarr s |")
    print("|---|---|---|---|---|---|")
    try:
        for per in (1, 16, 256):
            defn, blocks = _store_fixture(root, per, n_rows)
            p = os.path.join(root, f"pq{per}")
            st = ParquetStore.create(p, defn)
            t0 = time.perf_counter()
            for c, res in blocks:
                st.commit(c.key, c.block, res, cell_keys=c.cell_keys)
            tp = time.perf_counter() - t0
            t0 = time.perf_counter()
            ds = ParquetStore.open(p).dataset()
            rp = time.perf_counter() - t0
            assert int(ds.done.sum()) == n_rows
            z = os.path.join(root, f"z{per}")
            tz = _zarr_write(z, defn, blocks)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                xr.open_zarr(z, consolidated=False).load()
            rz = time.perf_counter() - t0
            print(f"| {per} | {n_rows / tp:.0f} | {n_rows / tz:.0f} | {tz / tp:.1f}x | {rp:.2f} | "
                  f"{rz:.2f} |")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print()


def bench_preload_fast_path():
    import jax

    import robustgrasp as rg
    from robustgrasp import shapes

    W, _ = _problem()
    B = 2000 if QUICK else 20000
    ell = shapes.Ellipse(0.05, 0.025)
    C = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (B, 3)))
    mus = list(np.linspace(0.1, 1.2, 12))
    Ws = [W, W.scale(2.0)]
    sp = sweep.Space(mu=mus, wrenches=Ws)
    root = tempfile.mkdtemp(prefix="bench-sweep-pre-")

    def loop():  # the engine called directly: one min_preload_batch per (mu, W), numpy out
        out = np.empty((B, len(mus), len(Ws)))
        for j, mu in enumerate(mus):
            c = C.replace(mu=np.full(C.mu.shape, mu))
            for k, w in enumerate(Ws):
                out[:, j, k] = np.asarray(rg.min_preload_batch(c, w).value)
        return out

    def mem():
        return sweep.run(sp, sweep.Preload(C), chunk=B).required_preload.values

    def stored():
        d = os.path.join(root, f"s{time.perf_counter_ns()}")
        return sweep.run(sp, sweep.Preload(C), store=d, chunk=B).required_preload.values

    rows = []
    for name, fn in (("min_preload_batch loop (numpy)", loop), ("run(Preload), in memory", mem),
                     ("run(Preload), Parquet store", stored)):
        fn()  # compile
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - t0)
        rows.append((name, best, out))
    shutil.rmtree(root, ignore_errors=True)
    for _, _, out in rows[1:]:
        np.testing.assert_array_equal(out, rows[0][2])
    cells = B * len(mus) * len(Ws)
    print(f"| {B} grasps x 12 mu x 2 W ({cells} cells) | s | grid cells/s | vs the loop |")
    print("|---|---|---|---|")
    for name, t, _ in rows:
        print(f"| {name} | {t:.3f} | {cells / t:.3g} | {rows[0][1] / t:.2f}x |")
    print()


def main():
    import jax

    jax.config.update("jax_enable_x64", True)
    cache = tempfile.mkdtemp(prefix="bench-sweep-cache-")
    try:
        import robustgrasp as rg

        rg.enable_persistent_cache(cache)
        print(f"2 shared cores (other jobs running: load average {os.getloadavg()[0]:.1f} at "
              f"the start)\n")
        bench_executors(cache)
        bench_store()
        bench_preload_fast_path()
        print(f"(load average {os.getloadavg()[0]:.1f} at the end)")
    finally:
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
