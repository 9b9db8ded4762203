"""``robustgrasp sweep``: a TOML config (synthesize and preload), --resume, the flag form."""

import json

import jax
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import sweep
from robustgrasp.cli import main

CONFIG = """
[space]
mu = [0.0, 0.5]
load_scale = [1.0, 2.0]
stiffness_ratio = inf

[space.shape]
type = "Ellipse"
a = 0.05
b = 0.025

[space.wrenches]
box = [-1, -1, -0.02, 1, 1, 0.02]

[task]
kind = "synthesize"
n_samples = 64
n_iters = 2
steps = 5

[store]
path = "out/ellipse"
chunk = 2
"""


def test_toml_config_runs_resumes_and_refuses_to_overwrite(tmp_path, capsys):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(CONFIG)
    js = tmp_path / "rows.json"
    assert main(["sweep", str(cfg), "--no-progress", "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "mu / load_scale" in out and "infeasible" in out and "certified 2" in out
    store = tmp_path / "out" / "ellipse"  # relative to the config file
    ds = sweep.load(store)
    assert ds.required_preload.dims == ("mu", "load_scale") and bool(ds.done.all())
    # the same cells as the engine called directly; the preload is linear in the load
    shape = rg.shapes.Ellipse(0.05, 0.025)
    W = rg.WrenchSet.box([-1, -1, -0.02], [1, 1, 0.02])
    for s in (1.0, 2.0):
        d = rg.synthesize(shape, 3, W.scale(s), mu=0.5,
                          search=rg.Hybrid(rg.CEM(64, 2), rg.Adam(steps=5)))
        assert float(ds.required_preload.sel(mu=0.5, load_scale=s)) == pytest.approx(
            float(d.value), rel=1e-12)
    rows = json.loads(js.read_text())["rows"]
    assert [(r["mu"], r["load_scale"], r["status"]) for r in rows] == [
        (0.0, 1.0, "infeasible"), (0.0, 2.0, "infeasible"), (0.5, 1.0, "certified"),
        (0.5, 2.0, "certified")]
    # again without --resume: a clean error; with it: nothing to do, the same table
    assert main(["sweep", str(cfg), "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["sweep", str(cfg), "--no-progress", "--resume"]) == 0
    assert "4 of 4 cells done" in capsys.readouterr().out
    # a problem flag next to a config is an error, not silently ignored
    assert main(["sweep", str(cfg), "--mu", "0.7"]) == 2
    assert "--mu" in capsys.readouterr().err


def test_preload_config_with_random_placements(tmp_path, capsys):
    cfg = tmp_path / "p.toml"
    cfg.write_text("""
[space]
mu = [0.3, 1.0]
[space.wrenches]
box = [-1, -1, -0.02, 1, 1, 0.02]
[task]
kind = "preload"
random = 50
n_contacts = 3
random_seed = 1
[task.shape]
type = "Ellipse"
a = 0.05
b = 0.025
""")
    assert main(["sweep", str(cfg), "--no-progress", "--store", str(tmp_path / "s")]) == 0
    ds = sweep.load(tmp_path / "s")
    assert ds.required_preload.dims == ("grasp", "mu") and ds.sizes["grasp"] == 50
    # the grasps are the shape's contacts at the stored points: check two against the engine
    pts, nrm = ds.grasp_points.values, ds.grasp_normals.values
    for g in (0, 31):
        c = rg.Contacts.planar(pts[g], nrm[g], mu=1.0)
        ref = rg.min_preload(c, rg.WrenchSet.box([-1, -1, -0.02], [1, 1, 0.02]))
        v = float(ds.required_preload.sel(mu=1.0)[g])
        assert (v == pytest.approx(float(ref.value), rel=1e-8)) if ref.feasible else np.isinf(v)
    assert "rows mu" in capsys.readouterr().out


def test_flag_form_and_bad_configs(tmp_path, capsys):
    js = tmp_path / "s.json"
    code = main(["sweep", "--mu", "0.5", "--scale", "1", "2", "--samples", "64", "--iters", "2",
                 "--steps", "5", "--json", str(js), "--no-progress"])
    assert code == 0
    rows = json.loads(js.read_text())["rows"]
    v1, v2 = rows[0]["required_preload"], rows[1]["required_preload"]
    # the search is scale-invariant (same samples, same ordering, Adam normalises the step), and
    # the required preload is linear in W: twice the load needs exactly twice the preload
    assert v2 == pytest.approx(2 * v1, rel=1e-6)
    assert main(["sweep", "--scale", "-1"]) == 2  # a clean error, not a traceback
    bad = tmp_path / "bad.toml"
    bad.write_text("[space]\nmu = [0.5]\n[spaces]\n")
    assert main(["sweep", str(bad)]) == 2
    assert "unknown section [spaces]" in capsys.readouterr().err
    bad.write_text("[space\n")
    assert main(["sweep", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    bad.write_text("[space]\nmu = [0.5]\n[executor]\nkind = 'gpu'\n")
    assert main(["sweep", str(bad)]) == 2
    assert "executor.kind" in capsys.readouterr().err
    assert main(["sweep", "--resume"]) == 2
    assert "needs a store" in capsys.readouterr().err
    assert jax.config.jax_enable_x64
