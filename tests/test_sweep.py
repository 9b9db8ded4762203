"""robustgrasp.sweep: grids of preloads and of syntheses, against per-cell calls and mechanics."""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import shapes, sweep

CI = os.environ.get("CI", "").lower() == "true"
W1 = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
W2 = rg.WrenchSet.from_vertices(
    np.array([[0.0, -2.0, 0.0], [0.5, -2.0, 0.01], [-0.5, -2.0, -0.01]]))


def _grasps(rng, B):
    ang = np.sort(rng.uniform(0, 2 * np.pi, (B, 3)), axis=1)
    p = np.stack([0.05 * np.cos(ang), 0.03 * np.sin(ang)], -1)
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True) + 0.2 * rng.normal(size=(B, 3, 2))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    C = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.5))(jnp.asarray(p), jnp.asarray(n))
    return p, n, C


def test_preload_grid_matches_per_grasp_engine_and_is_monotone(rng):
    p, n, C = _grasps(rng, 60)
    mus = [0.2, 0.5, 1.0]
    g = sweep.preload_grid(C, [W1, W2, W1.scale(2.0)], mus)
    assert g.value.shape == (60, 3, 3) and g.forces.shape == (60, 3, 3, 6)
    # cells against the per-grasp engine (concrete mu, its own LP code and dual certificate)
    for b, j, l in [(0, 0, 0), (5, 1, 1), (17, 2, 0), (33, 1, 2), (59, 0, 1)]:
        c = rg.Contacts.planar(p[b], n[b], mu=mus[j])
        ref = rg.min_preload(c, [W1, W2, W1.scale(2.0)][l])
        assert bool(ref.feasible) == bool(g.feasible[b, j, l])
        if ref.feasible:
            assert g.value[b, j, l] == pytest.approx(float(ref.value), rel=1e-8)
    # mechanics: more friction never needs more preload; a larger load set never needs less
    v = np.where(g.feasible, g.value, np.inf)
    assert np.all(v[:, 1:] <= v[:, :-1] * (1 + 1e-9))
    assert np.all(v[:, :, 2] >= v[:, :, 0] * (1 - 1e-9))
    np.testing.assert_allclose(v[:, :, 2][np.isfinite(v[:, :, 2])],  # W scales linearly (F4)
                               2 * v[:, :, 0][np.isfinite(v[:, :, 2])], rtol=1e-8)
    frac = g.feasible_fraction()
    assert frac.shape == (3, 3) and np.all(np.diff(frac[:, 0]) >= 0) and frac[2, 0] > frac[0, 0]


def test_synthesize_grid_rows_equal_single_calls():
    disc, ell = shapes.Ellipse(0.04, 0.04), shapes.Ellipse(0.05, 0.025)
    kw = dict(seed=0, n_iters=5, steps=50)
    table = sweep.synthesize_grid([disc, ell], 3, W1, [0.0, 0.5], **kw)
    assert len(table) == 4
    assert [(r["shape"], r["mu"]) for r in table.rows] == [(0, 0.0), (0, 0.5), (1, 0.0), (1, 0.5)]
    # mu = 0: three frictionless contacts cannot hold a planar box of forces and torques
    assert [r["status"] for r in table.rows] == ["infeasible", "certified"] * 2
    assert np.all(np.isinf(table.grid("value")[:, 0, 0]))
    for i, s in enumerate((disc, ell)):
        d = rg.synthesize(s, 3, W1, mu=0.5, **kw)
        assert table.grid("value")[i, 1, 0] == pytest.approx(float(d.value), rel=1e-12)
    with pytest.raises(ValueError, match="name"):
        table.column("nonsense")


@pytest.mark.slow
def test_synthesize_grid_in_spawned_workers_matches_serial(tmp_path):
    ell = shapes.Ellipse(0.05, 0.025)
    tri = shapes.Polygon(np.array([[-0.03, -0.02], [0.03, -0.02], [0.0, 0.032]]), rounding=0.002)
    kw = dict(seed=1, n_iters=4 if CI else 8, steps=30 if CI else 100)
    serial = sweep.synthesize_grid([ell, tri], 3, [W1], [0.5], **kw)
    par = sweep.synthesize_grid([ell, tri], 3, [W1], [0.5], processes=2,
                                cache_dir=str(tmp_path / "cache"), **kw)
    assert [r["status"] for r in par.rows] == [r["status"] for r in serial.rows]
    np.testing.assert_allclose(par.column("value"), serial.column("value"), rtol=1e-9)
    assert any(tmp_path.joinpath("cache").iterdir())  # the workers filled the shared cache


def test_bad_input(rng):
    _, _, C = _grasps(rng, 4)
    with pytest.raises(ValueError, match="wrench_sets"):
        sweep.preload_grid(C, [])
    with pytest.raises(ValueError, match="wrench_sets"):
        sweep.preload_grid(C, [W1, rg.WrenchSet.box(-np.ones(6), np.ones(6))])
    with pytest.raises(ValueError, match="mus"):
        sweep.preload_grid(C, W1, [-0.1])
    with pytest.raises(ValueError, match="contacts"):
        sweep.preload_grid(jax.tree.map(lambda x: x[0], C), W1)
    with pytest.raises(ValueError, match="shapes"):
        sweep.synthesize_grid([], 3, W1, [0.5])
    with pytest.raises(ValueError, match="shapes"):
        sweep.synthesize_grid([shapes.Ellipse(0.05, 0.02), shapes.Sphere(0.03)], 3, W1, [0.5])
    with pytest.raises(ValueError, match="processes"):
        sweep.synthesize_grid([shapes.Ellipse(0.05, 0.02)], 3, W1, [0.5], processes=0)
    assert math.isnan(sweep.preload_grid(C, W1).mus[0])  # default: the contacts' own mu


def test_enable_persistent_cache_stores_compiled_kernels(tmp_path):
    # in a fresh (spawned) interpreter: the cache is a process-wide JAX setting
    import subprocess
    import sys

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
