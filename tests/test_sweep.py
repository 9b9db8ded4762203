"""robustgrasp.sweep in one process: spaces, keys, chunks, the two tasks against the engine called
cell by cell, the store (commit, resume, errors), best-per-slice and the plots."""

import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import shapes, sweep

W1 = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
W2 = rg.WrenchSet.from_vertices(
    np.array([[0.0, -2.0, 0.0], [0.5, -2.0, 0.01], [-0.5, -2.0, -0.01]]))
TINY = dict(n_samples=64, n_iters=2, steps=5)  # a tiny synthesis (compiles once per process)
ELLIPSE = {"type": "Ellipse", "a": 0.05, "b": 0.025}


def _grasps(rng, B):
    ang = np.sort(rng.uniform(0, 2 * np.pi, (B, 3)), axis=1)
    p = np.stack([0.05 * np.cos(ang), 0.03 * np.sin(ang)], -1)
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True) + 0.2 * rng.normal(size=(B, 3, 2))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    C = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.5))(jnp.asarray(p), jnp.asarray(n))
    return p, n, C


# ----------------------------------------------------------------------------- space and keys
def test_space_axes_cells_and_chunks_tile_the_grid():
    sp = sweep.Space(shape={"type": "Ellipse", "a": 0.05, "b": [0.02, 0.03]}, wrenches=W1,
                     mu=[0.3, 0.5, 1], load_scale=[1, 2], seed=range(3))
    assert sp.dims == ("b", "mu", "load_scale", "seed") and sp.shape == (2, 3, 2, 3)
    cell = sp.cell((1, 2, 0, 1))
    assert cell["shape"] == {"type": "Ellipse", "a": 0.05, "b": 0.03}
    assert (cell["mu"], cell["load_scale"], cell["seed"]) == (1.0, 1.0, 1)
    assert isinstance(cell["mu"], float) and isinstance(cell["seed"], int)
    task, layout, defn, chunks = sweep.plan(sp, sweep.Synthesize(**TINY), chunk=5)
    # the blocks tile the grid: every cell exactly once (brute force over the grid)
    count = np.zeros(sp.shape, int)
    for c in chunks:
        count[tuple(slice(a, b) for a, b in c.block)] += 1
        assert len(c.cells) == int(np.prod([b - a for a, b in c.block])) <= 5
        # a chunk spends its budget on the axes that reuse compiled kernels (seed, mu)...
        assert len({json.dumps(x["shape"]) for x in c.cells}) == 1  # ...never on two shapes
    assert np.all(count == 1)
    assert len({c.key for c in chunks}) == len(chunks)
    # a finite stiffness ratio is data in the compiled kernels: chunks span kappa values too
    # (before the shape's size, which compiles new kernels)
    sk = sweep.Space(stiffness_ratio=[10.0, 30.0, 100.0], wrenches=W1,
                     shape={"type": "Ellipse", "a": 0.05, "b": [0.02, 0.03]}, seed=range(2))
    assert sk.dims == ("stiffness_ratio", "b", "seed")
    chunks_k = sweep.plan(sk, sweep.Synthesize(**TINY), chunk=6)[3]
    assert len(chunks_k) == 2
    for c in chunks_k:
        assert sorted({x["stiffness_ratio"] for x in c.cells}) == [10.0, 30.0, 100.0]
        assert len({json.dumps(x["shape"]) for x in c.cells}) == 1
    keys = [k for c in chunks for k in c.cell_keys]
    assert len(set(keys)) == sp.size  # distinct cells, distinct keys
    # a list of shapes is an axis "shape"; a vector field is swept by a list of vectors only
    tri = {"type": "Polygon", "vertices": [[-0.03, -0.02], [0.03, -0.02], [0.0, 0.03]]}
    sp = sweep.Space(shape=[ELLIPSE, tri], wrenches=W1)
    assert sp.dims == ("shape",) and sp.cell((1,))["shape"] == tri
    assert sweep.Space(shape=tri, wrenches=W1).dims == ()
    box6 = rg.WrenchSet.box(-np.ones(6), np.ones(6))
    sp = sweep.Space(shape={"type": "Ellipsoid", "radii": [[0.03, 0.02, 0.01], [0.04, 0.02,
                                                                               0.01]]},
                     wrenches=box6)
    assert sp.dims == ("radii",) and sp.coords()["radii"].tolist() == [0, 1]
    assert sp.cell((1,))["shape"]["radii"] == [0.04, 0.02, 0.01] and sp.dim == 3
    # an ellipsoidal W survives its spec: the same support function
    from robustgrasp.sweep import _engine

    M = np.array([[1.0, 0.2, 0.0], [0.2, 0.5, 0.01], [0.0, 0.01, 0.02]])
    We = rg.WrenchSet.ellipsoid([0.1, -0.2, 0.0], M)
    back = _engine.make_wrenches(sweep.Space(wrenches=We).fixed["wrenches"], 2.0)
    dirs = np.random.default_rng(1).normal(size=(20, 3))
    np.testing.assert_allclose(back.support(dirs), We.scale(2.0).support(dirs), rtol=1e-12)


def test_task_keys_are_deterministic_across_processes_and_hash_seeds():
    """Also: import robustgrasp does not import dask, xarray, pandas, pyarrow or tqdm."""
    cell = {"shape": ELLIPSE, "mu": 0.5, "seed": 3, "stiffness_ratio": math.inf}
    ctx = {"task": "synthesize", "options": {"n_iters": 2}}
    k = sweep.task_key(cell, ctx)
    # numpy numbers, reordered keys: the same cell
    same = {"seed": np.int64(3), "stiffness_ratio": np.float64(np.inf), "mu": np.float64(0.5),
            "shape": {"b": 0.025, "a": np.float64(0.05), "type": "Ellipse"}}
    assert sweep.task_key(same, ctx) == k
    assert sweep.task_key({**cell, "mu": 0.5 + 1e-15}, ctx) != k
    assert sweep.task_key({**cell, "seed": 4}, ctx) != k
    assert sweep.task_key(cell, {**ctx, "options": {"n_iters": 3}}) != k
    # another interpreter and hash seed: the same key; and importing robustgrasp (sweep and
    # plot included) loads none of the sweep's heavy dependencies
    code = ("import math, sys; from robustgrasp import sweep; import robustgrasp.plot; "
            "print(sweep.task_key({'mu': 0.5, 'seed': 3, 'stiffness_ratio': math.inf, "
            "'shape': {'type': 'Ellipse', 'a': 0.05, 'b': 0.025}}, {'task': 'synthesize', "
            "'options': {'n_iters': 2}})); print([m for m in ('dask', 'distributed', 'xarray', "
            "'zarr', 'pandas', 'pyarrow', 'tqdm', 'matplotlib') if m in sys.modules])")
    seed = "98765" if os.environ.get("PYTHONHASHSEED") != "98765" else "1"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True, env=dict(os.environ, PYTHONHASHSEED=seed))
    assert out.stdout.split() == [k, "[]"]


# ----------------------------------------------------------------------------- preload task
def test_preload_sweep_matches_the_per_grasp_engine_and_mechanics(rng, tmp_path):
    p, n, C = _grasps(rng, 60)
    mus = [0.2, 0.5, 1.0]
    sp = sweep.Space(mu=mus, wrenches=[W1, W2], load_scale=[1.0, 2.0])
    ds = sweep.run(sp, sweep.Preload(C), store=tmp_path / "s", chunk=25)  # blocks 25, 25, 10
    assert ds.required_preload.dims == ("grasp", "mu", "wrenches", "load_scale")
    assert ds.preload.shape == (60, 3, 2, 2, 6) and bool(ds.done.all())
    np.testing.assert_array_equal(ds.grasp_points.values, p)
    # cells against the per-grasp engine (concrete mu, its own LP code and dual certificate)
    for b, j, w, s in [(0, 0, 0, 0), (5, 1, 1, 0), (17, 2, 0, 1), (33, 1, 1, 1), (59, 0, 0, 1)]:
        c = rg.Contacts.planar(p[b], n[b], mu=mus[j])
        ref = rg.min_preload(c, [W1, W2][w].scale([1.0, 2.0][s]))
        assert bool(ref.feasible) == bool(ds.feasible[b, j, w, s])
        assert str(ds.status[b, j, w, s].values) == ("optimal" if ref.feasible else "infeasible")
        if ref.feasible:
            assert float(ds.required_preload[b, j, w, s]) == pytest.approx(float(ref.value),
                                                                          rel=1e-8)
    # mechanics: more friction never needs more preload; twice the load needs twice the preload
    v = np.where(ds.feasible, ds.required_preload, np.inf)
    assert np.all(v[:, 1:] <= v[:, :-1] * (1 + 1e-9))
    fin = np.isfinite(v[..., 0])
    np.testing.assert_allclose(v[..., 1][fin], 2 * v[..., 0][fin], rtol=1e-8)
    # the store holds the same; the table form has one row per cell
    xr = pytest.importorskip("xarray")
    xr.testing.assert_identical(sweep.load(tmp_path / "s"), ds)
    df = ds[["required_preload", "feasible", "status"]].to_dataframe()
    assert len(df) == 60 * 3 * 2 * 2
    # W is in the dataset as data, the problem in the attrs
    np.testing.assert_array_equal(ds.wrench_vertices[1, :3].values, np.asarray(W2.vertices))
    assert json.loads(ds.attrs["fixed"])["objective"] == "max"  # the default, as min_preload


# ----------------------------------------------------------------------------- synthesize task
def test_synthesize_sweep_cells_equal_single_calls_and_best_per_slice(tmp_path):
    sp = sweep.Space(shape=ELLIPSE, wrenches=W1, mu=[0.0, 0.5], seed=[0, 1], load_scale=[1, 2])
    ds = sweep.run(sp, sweep.Synthesize(**TINY), store=tmp_path / "s", chunk=3)
    assert ds.required_preload.dims == ("mu", "seed", "load_scale")
    # mu = 0: three frictionless contacts cannot hold a planar box of forces and torques
    assert np.all(ds.status.sel(mu=0.0) == "infeasible")
    assert np.all(np.isinf(ds.required_preload.sel(mu=0.0)))
    assert np.all(ds.status.sel(mu=0.5) == "certified") and bool(ds.certified.sel(mu=0.5).all())
    shape = shapes.Ellipse(0.05, 0.025)
    for seed in (0, 1):
        for s in (1.0, 2.0):
            d = rg.synthesize(shape, 3, W1.scale(s), mu=0.5, seed=seed,
                              search=rg.Hybrid(rg.CEM(64, 2), rg.Adam(steps=5)))
            cell = ds.sel(mu=0.5, seed=seed, load_scale=s)
            assert float(cell.required_preload) == pytest.approx(float(d.value), rel=1e-12)
            np.testing.assert_allclose(cell.points.values, np.asarray(d.contacts.points),
                                       rtol=1e-12)
            np.testing.assert_allclose(cell.preload.values, np.asarray(d.preload), rtol=1e-12)
            assert int(cell.evaluations) == d.evaluations
    # best over seeds, against numpy: the least preload among certified cells
    b = sweep.best(ds, "seed")
    v = np.where(ds.certified, ds.required_preload, np.inf).transpose(0, 2, 1)  # mu, scale, seed
    np.testing.assert_array_equal(b.found.values, np.isfinite(v).any(-1))
    np.testing.assert_array_equal(b.seed.values[1], v[1].argmin(-1))
    np.testing.assert_allclose(b.required_preload.values[1], v[1].min(-1))
    np.testing.assert_allclose(b.points.values[1, 0],
                               ds.points.values[1, v[1, 0].argmin(), 0])
    xr = pytest.importorskip("xarray")
    xr.testing.assert_identical(sweep.load(tmp_path / "s"), ds)


def test_a_cell_that_raises_is_recorded_and_the_sweep_goes_on():
    sp = sweep.Space(shape={"type": "Ellipse", "a": 0.05, "b": [0.025, -0.01]}, wrenches=W1,
                     mu=0.5)
    ds = sweep.run(sp, sweep.Synthesize(**TINY), chunk=2)  # both cells in one chunk
    assert list(ds.status.values) == ["certified", "error"]
    err = str(ds.error.sel(b=-0.01).values)
    assert err.startswith("ValueError") and "b" in err
    assert np.isnan(float(ds.required_preload.sel(b=-0.01))) and bool(ds.done.all())
    assert str(ds.error.sel(b=0.025).values) == ""


class _Counting(sweep.Preload):
    """Preload that counts the chunks it computes (in this process) and can fail on one mu."""

    calls = []
    fail_mu = None

    def compute(self, chunk):
        type(self).calls.append(chunk.key)
        if self.fail_mu is not None:
            for c in chunk.cells:
                if c["mu"] == self.fail_mu:
                    raise RuntimeError("boom")
        return super().compute(chunk)


def test_resume_skips_committed_chunks_and_redoes_only_missing_ones(rng, tmp_path):
    _, _, C = _grasps(rng, 30)
    sp = sweep.Space(mu=[0.3, 0.5, 1.0], wrenches=[W1, W2])
    path = tmp_path / "s"
    _Counting.calls = []
    full = sweep.run(sp, _Counting(C), store=path, chunk=10)
    n_chunks = len(_Counting.calls)
    assert n_chunks == 3 * 3 * 2  # 3 grasp blocks x 6 cells
    _Counting.calls = []
    again = sweep.run(sp, _Counting(C), store=path, resume=True)
    assert _Counting.calls == []  # nothing twice
    xr = pytest.importorskip("xarray")
    xr.testing.assert_identical(again, full)
    # a lost part (and a half-written temp file from a killed run) -> exactly that chunk again
    parts = sorted((path / "parts").iterdir())
    assert len(parts) == n_chunks
    parts[4].unlink()
    (path / "parts" / ".tmp-deadbeef.parquet").write_bytes(b"PAR1 half a file")
    partial = sweep.load(path)
    assert int(partial.done.sum()) == 30 * 6 - 10 and partial.attrs["cells_done"] == 170
    _Counting.calls = []
    resumed = sweep.run(sp, _Counting(C), store=path, resume=True)
    assert _Counting.calls == [parts[4].name[:-len(".parquet")]]
    assert not (path / "parts" / ".tmp-deadbeef.parquet").exists()  # cleaned up on resume
    xr.testing.assert_identical(resumed, full)
    # no resume on an existing store; resuming another sweep is refused
    with pytest.raises(ValueError, match="store: .*resume"):
        sweep.run(sp, sweep.Preload(C), store=path)
    with pytest.raises(ValueError, match="different sweep.*space"):
        sweep.run(sweep.Space(mu=[0.3, 0.5], wrenches=[W1, W2]), sweep.Preload(C), store=path,
                  resume=True)
    _, _, C2 = _grasps(rng, 30)
    with pytest.raises(ValueError, match="different sweep.*data"):
        sweep.run(sp, sweep.Preload(C2), store=path, resume=True)


def test_a_chunk_that_raises_is_recorded_for_its_cells(rng):
    _, _, C = _grasps(rng, 8)
    task = _Counting(C)
    task.fail_mu = 0.5
    ds = sweep.run(sweep.Space(mu=[0.3, 0.5], wrenches=W1), task, chunk=8)
    assert np.all(ds.status.sel(mu=0.5) == "error")
    assert all(str(e).startswith("RuntimeError: boom") for e in ds.error.sel(mu=0.5).values)
    assert np.all(ds.status.sel(mu=0.3) != "error") and bool(ds.done.all())


def test_progress_bar_counts_cells(rng, capsys):
    _, _, C = _grasps(rng, 10)
    sweep.run(sweep.Space(mu=[0.3, 0.5], wrenches=W1), sweep.Preload(C), chunk=5, progress=True)
    err = capsys.readouterr().err
    assert "20/20" in err and "cell/s" in err and "in-process" in err


def test_bad_input(rng, tmp_path):
    _, _, C = _grasps(rng, 4)
    with pytest.raises(ValueError, match="mu"):
        sweep.Space(mu=[-0.1, 0.5])
    with pytest.raises(ValueError, match="friction"):
        sweep.Space(friction=[0.5])
    with pytest.raises(ValueError, match="stiffness_ratio"):
        sweep.Space(stiffness_ratio=[0.5])
    with pytest.raises(ValueError, match="objective"):
        sweep.Space(objective=["max", "mean"])
    with pytest.raises(ValueError, match="mu: repeated"):
        sweep.Space(mu=[0.5, 0.5])
    with pytest.raises(ValueError, match="shape, wrenches: mix"):
        sweep.Space(shape={"type": "Sphere", "radius": 0.03}, wrenches=W1)
    with pytest.raises(ValueError, match="shape: unknown shape type"):
        sweep.Space(shape={"type": "Blob"}, wrenches=W1)
    with pytest.raises(ValueError, match="wrenches: a box"):
        sweep.Space(wrenches={"box": [1, 2, 3]})
    with pytest.raises(ValueError, match="n_iters"):
        sweep.Synthesize(n_iters=0)
    with pytest.raises(ValueError, match="nonsense"):
        sweep.Synthesize(nonsense=1)
    with pytest.raises(ValueError, match="wrenches: the space needs"):
        sweep.run(sweep.Space(shape=ELLIPSE), "synthesize")
    with pytest.raises(ValueError, match="task: 'preload' needs the grasps"):
        sweep.run(sweep.Space(wrenches=W1), "preload")
    with pytest.raises(ValueError, match="seed: the preload task"):
        sweep.run(sweep.Space(wrenches=W1, seed=[0, 1]), sweep.Preload(C))
    with pytest.raises(ValueError, match="contacts"):
        sweep.Preload(jax.tree.map(lambda x: x[0], C))
    with pytest.raises(ValueError, match="chunk"):
        sweep.run(sweep.Space(wrenches=W1), sweep.Preload(C), chunk=0)
    with pytest.raises(ValueError, match="executor"):
        sweep.run(sweep.Space(wrenches=W1), sweep.Preload(C), executor="gpu")
    with pytest.raises(ValueError, match="n_workers"):
        sweep.Processes(0)
    with pytest.raises(ValueError, match="store: .*not a robustgrasp sweep store"):
        sweep.load(tmp_path)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x.txt").write_text("x")
    with pytest.raises(ValueError, match="non-empty directory"):
        sweep.run(sweep.Space(wrenches=W1), sweep.Preload(C), store=tmp_path / "junk")
    ds = sweep.run(sweep.Space(wrenches=W1), sweep.Preload(C))
    with pytest.raises(ValueError, match="over"):
        sweep.best(ds, "seed")


# ----------------------------------------------------------------------------- pictures
def _fake_sweep(rng):
    """A synthetic sweep Dataset (dims mu, b, seed) with some uncertified cells."""
    xr = pytest.importorskip("xarray")
    mu, b, seed = [0.3, 0.5, 1.0, 1.5], [0.02, 0.03, 0.04], [0, 1]
    v = rng.uniform(1, 50, (4, 3, 2))
    cert = rng.uniform(size=v.shape) > 0.3
    cert[0, 0] = False  # one slice with no certified design
    return xr.Dataset(
        {"required_preload": (("mu", "b", "seed"), v, {"units": "N"}),
         "certified": (("mu", "b", "seed"), cert),
         "done": (("mu", "b", "seed"), np.ones(v.shape, bool)),
         "status": (("mu", "b", "seed"), np.where(cert, "certified", "uncertified"))},
        coords={"mu": mu, "b": b, "seed": seed})


def test_plot_sweep_heatmap_shows_the_best_design_per_slice(rng):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = _fake_sweep(rng)
    ref = np.where(ds.certified, ds.required_preload, np.inf).min(-1)  # (mu, b), numpy
    ref = np.where(np.isfinite(ref), ref, np.nan).T  # (b, mu): y down, x across
    ax = rg.plot.sweep(ds, x="mu", y="b")
    np.testing.assert_array_equal(ax.sweep_values, ref)
    mesh = ax.collections[0]
    np.testing.assert_array_equal(np.ma.filled(mesh.get_array(), np.nan).reshape(ref.shape), ref)
    np.testing.assert_array_equal(ax.sweep_best, np.nanargmin(ref, axis=0))
    stars = [ln for ln in ax.lines if ln.get_marker() == "*"][0]
    np.testing.assert_array_equal(stars.get_xdata(), np.arange(4))
    np.testing.assert_array_equal(stars.get_ydata(), np.nanargmin(ref, axis=0))
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.3", "0.5", "1", "1.5"]
    assert "best over seed" in ax.figure.axes[1].get_ylabel()
    plt.close("all")
    ax = rg.plot.sweep(ds, x="mu", y="b", kind="line")
    lines = [ln for ln in ax.lines if ln.get_marker() == "o"]
    assert len(lines) == 3
    np.testing.assert_array_equal(lines[1].get_ydata(), ref[1])
    ax = rg.plot.sweep(ds.isel(b=0, drop=True), x="mu")
    np.testing.assert_array_equal(ax.sweep_values, ref[0])
    assert ax.sweep_best.tolist() == [int(np.nanargmin(ref[0]))]
    plt.close("all")
    with pytest.raises(ValueError, match="x: 'kappa'"):
        rg.plot.sweep(ds, x="kappa")
    with pytest.raises(ValueError, match="y: a heat map"):
        rg.plot.sweep(ds, x="mu", kind="heatmap")


def test_enable_persistent_cache_stores_compiled_kernels(tmp_path):
    # in a fresh interpreter: the cache is a process-wide JAX setting
    code = (
        "import jax, robustgrasp as rg, sys\n"
        "d = rg.enable_persistent_cache(sys.argv[1])\n"
        "jax.jit(lambda x: x * 2 + 1)(jax.numpy.arange(3.0)).block_until_ready()\n"
        "print(d)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "c")], capture_output=True,
                         text=True, timeout=300, check=True)
    assert out.stdout.strip() == str(tmp_path / "c")
    assert any((tmp_path / "c").iterdir())
