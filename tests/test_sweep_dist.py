"""robustgrasp.sweep across processes: a driver SIGKILLed mid-sweep and resumed, spawned local
workers, Dask workers (one killed mid-task). Slow: each starts interpreters that import JAX; the
CI form (CI=true) runs fewer chunks."""

import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import sweep

pytestmark = pytest.mark.slow
CI = os.environ.get("CI", "").lower() == "true"
W1 = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
W2 = rg.WrenchSet.from_vertices(
    np.array([[0.0, -2.0, 0.0], [0.5, -2.0, 0.01], [-0.5, -2.0, -0.01]]))
N_MU = 3 if CI else 5


def problem(B=40):
    """The same grasps and space in every process (a fixed numpy seed)."""
    rng = np.random.default_rng(7)
    ang = np.sort(rng.uniform(0, 2 * np.pi, (B, 3)), axis=1)
    p = np.stack([0.05 * np.cos(ang), 0.03 * np.sin(ang)], -1)
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True) + 0.2 * rng.normal(size=(B, 3, 2))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    C = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.5))(jnp.asarray(p), jnp.asarray(n))
    return C, sweep.Space(mu=list(np.linspace(0.2, 1.2, N_MU)), wrenches=[W1, W2])


class Slow(sweep.Preload):
    """Preload that takes a while per chunk (so that the driver can be killed mid-sweep)."""

    def compute(self, chunk):
        time.sleep(0.3)
        return super().compute(chunk)


class Checked(sweep.Preload):
    """Preload that fails its cells unless the worker got float64 and one thread."""

    def compute(self, chunk):
        if not jax.config.jax_enable_x64:
            raise RuntimeError("worker without float64")
        if os.environ.get("OMP_NUM_THREADS") != "1" or \
                "intra_op_parallelism_threads=1" not in os.environ.get("XLA_FLAGS", ""):
            raise RuntimeError(f"worker threads not limited: {os.environ.get('XLA_FLAGS')}")
        return super().compute(chunk)


class KillOnce(Checked):
    """Checked preload whose chunk of the second friction value SIGKILLs its own worker process
    the first time it runs (a marker file remembers)."""

    def __init__(self, contacts, marker):
        super().__init__(contacts)
        self.marker = marker

    def compute(self, chunk):
        if chunk.block[1] == (1, 2) and not os.path.exists(self.marker):
            with open(self.marker, "w") as fh:
                fh.write(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return super().compute(chunk)


def _parts(path):
    """The committed parts (a killed driver may leave a hidden, half-written .tmp- file)."""
    d = path / "parts"
    return sorted(f for f in d.glob("*.parquet") if not f.name.startswith(".")) \
        if d.exists() else []


def _parts_rows(path):
    """(cell key, grasp index) of every row of every committed part, read with pyarrow."""
    import pyarrow.parquet as pq

    rows = []
    for f in _parts(path):
        t = pq.read_table(f, columns=["_key", "_i_grasp"])
        rows += list(zip(t.column("_key").to_pylist(), t.column("_i_grasp").to_pylist()))
    return rows


def test_driver_killed_mid_sweep_resumes_with_nothing_lost_or_twice(tmp_path):
    xr = pytest.importorskip("xarray")
    C, sp = problem()
    chunk = 20  # 2 grasp blocks x (N_MU x 2) cells
    n_chunks = 2 * N_MU * 2
    store = tmp_path / "store"
    script = tmp_path / "driver.py"
    script.write_text(
        "import sys\nimport jax\njax.config.update('jax_enable_x64', True)\n"
        f"sys.path.insert(0, {os.path.dirname(__file__)!r})\n"
        "from robustgrasp import sweep\nfrom test_sweep_dist import Slow, problem\n"
        f"C, sp = problem()\nsweep.run(sp, Slow(C), store=sys.argv[1], chunk={chunk})\n")
    proc = subprocess.Popen([sys.executable, str(script), str(store)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.time()
    try:
        while time.time() - t0 < 300 and proc.poll() is None:
            if len(_parts(store)) >= 3:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]
    n_killed = len(_parts(store))
    assert 3 <= n_killed < n_chunks  # killed mid-sweep
    before = sweep.load(store)
    assert int(before.done.sum()) == n_killed * chunk
    # resume in this process: only the missing chunks run
    resumed = sweep.run(sp, sweep.Preload(C), store=store, resume=True)
    rows = _parts_rows(store)
    assert len(rows) == len(set(rows)) == 40 * N_MU * 2  # every row once: none lost, none twice
    assert bool(resumed.done.all())
    # the same dataset as an uninterrupted run
    whole = sweep.run(sp, sweep.Preload(C), chunk=chunk)
    xr.testing.assert_identical(resumed, whole)


def test_spawned_processes_equal_in_process_and_share_the_compile_cache(tmp_path):
    xr = pytest.importorskip("xarray")
    C, sp = problem()
    ref = sweep.run(sp, sweep.Preload(C), chunk=20)
    cache = tmp_path / "cache"
    ex = sweep.Processes(2, cache_dir=str(cache))
    ds = sweep.run(sp, Checked(C), store=tmp_path / "s", executor=ex, chunk=20)
    assert not np.any(ds.status.values == "error"), ds.error.values[ds.status.values == "error"]
    # bitwise equal: the workers ran in float64 like the driver (float32 would differ)
    xr.testing.assert_identical(ds.drop_vars("error"), ref.drop_vars("error"))
    assert any(cache.iterdir())  # the workers filled the shared cache


def test_dask_worker_killed_mid_task_is_rerun_with_the_same_result(tmp_path):
    pytest.importorskip("distributed")
    import cloudpickle

    xr = pytest.importorskip("xarray")
    import dask

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers can't import tests/
    # the nanny starts workers with spawn (a fork of a process that imported JAX can deadlock)
    assert dask.config.get("distributed.worker.multiprocessing-method") == "spawn"
    C, sp = problem()
    ref = sweep.run(sp, sweep.Preload(C), chunk=20)
    marker = tmp_path / "killed"
    ex = sweep.Dask(n_workers=2, cache_dir=str(tmp_path / "cache"))
    ds = sweep.run(sp, KillOnce(C, str(marker)), store=tmp_path / "s", executor=ex, chunk=20,
                   progress=True)
    assert marker.exists()  # a worker died in the middle of a chunk...
    # (and every worker had float64 and one thread: Checked records an error otherwise)
    assert not np.any(ds.status.values == "error"), ds.error.values[ds.status.values == "error"]
    xr.testing.assert_identical(ds, ref)  # ...which ran again elsewhere, with the same result
    rows = _parts_rows(tmp_path / "s")
    assert len(rows) == len(set(rows)) == 40 * N_MU * 2
