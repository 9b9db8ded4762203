"""The command line, run in-process: demo, synthesize, bound, verify wiring, help text (the
sweep command: test_sweep_cli.py)."""

import json

import numpy as np
import pytest
from scipy.optimize import linprog

import reference  # tests/reference.py: float64 numpy + HiGHS, no library internals
from robustgrasp.cli import build_parser, main


def test_help_explains_units(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "N m" in out and "object origin" in out.lower()


def test_demo_bound_roundtrip(tmp_path, capsys):
    png, js = tmp_path / "demo.png", tmp_path / "demo.json"
    assert main(["demo", "--out", str(png), "--json", str(js), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "required preload" in out and "certificate" in out and "robust=True" in out
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    d = json.loads(js.read_text())
    assert d["status"] == "certified" and len(d["points"]) == 3 and d["shape"]["type"] == "Ellipse"
    # bound: recompute the sum-objective minimal preload independently with HiGHS
    bj = tmp_path / "bound.json"
    assert main(["bound", str(js), "--json", str(bj)]) == 0
    b = json.loads(bj.read_text())
    P, N, mu = np.array(d["points"]), np.array(d["normals"]), np.array(d["mu"])
    import robustgrasp as rg

    prob = reference.Problem(reference.Grasp.from_contacts(rg.Contacts.planar(P, N, mu=mu)),
                             reference.Wrenches(vertices=np.array(d["wrench_vertices"], float)))
    assert not prob.maps.ambiguous.any()
    G, pts = prob.G, prob.points()  # the reference's G-bar and bound points at W's vertices
    rows, rhs = [], []
    for i in range(3):
        for sgn in (1.0, -1.0):
            row = np.zeros(6)
            row[2 * i + 1], row[2 * i] = mu[i], -sgn
            rows.append(row)
            rhs.append(max(0.0, np.max(sgn * pts[:, 2 * i] - mu[i] * pts[:, 2 * i + 1])))
    obj = np.zeros(6)
    obj[1::2] = 1.0
    ref = linprog(obj, A_ub=-np.array(rows), b_ub=-np.array(rhs), A_eq=G, b_eq=np.zeros(3),
                  bounds=[(None, None)] * 6, method="highs")
    assert b["min_preload_sum"] == pytest.approx(ref.fun, rel=1e-7)
    assert b["min_preload_max"] == pytest.approx(d["value"], rel=1e-7)
    # Lemma 5.1: m_i is the smallest normal change over the bound points
    np.testing.assert_allclose(b["m"], pts[:, 1::2].min(axis=0), rtol=1e-9)
    np.testing.assert_allclose(b["M"], np.abs(pts[:, 0::2]).max(axis=0), rtol=1e-9)
    # the design file is what `robustgrasp verify` (robustgrasp.sim) reads
    sim_cli = pytest.importorskip("robustgrasp.sim._cli")
    scene, V, _ = sim_cli.load_design(str(js))
    np.testing.assert_allclose(V, d["wrench_vertices"])


def test_synthesize_json_plot(tmp_path, capsys):
    js, png = tmp_path / "d.json", tmp_path / "d.png"
    code = main(["synthesize", "--shape", "polygon", "--dims", "-0.03", "-0.02", "0.03", "-0.02",
                 "0", "0.032", "--rounding", "0.002", "-k", "3", "--mu", "0.6", "--kappa", "10",
                 "--iters", "4", "--steps", "25", "--json", str(js), "--plot", str(png),
                 "--no-progress"])
    assert code == 0
    d = json.loads(js.read_text())
    assert d["status"] == "certified" and d["stiffness_ratio"] == 10.0
    assert d["certificate"]["robust"] and png.stat().st_size > 10_000


def test_synthesize_infeasible_exit_code(capsys):
    code = main(["synthesize", "--mu", "0", "--iters", "1", "--no-progress"])
    assert code == 2
    assert "infeasible" in capsys.readouterr().out


def test_bad_shape_is_a_clean_error(capsys):
    assert main(["synthesize", "--shape", "blob"]) == 2
    assert "unknown shape" in capsys.readouterr().err


def test_verify_subcommand_is_wired():
    args = build_parser().parse_args(["verify", "design.json"])
    assert args.func.__name__ == "cmd_verify"


def test_plots_planar_and_spatial(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import jax.numpy as jnp
    import matplotlib.pyplot as plt

    import robustgrasp as rg
    from robustgrasp import shapes
    from robustgrasp.plot import plot_grasp, plot_history, worst_case_forces

    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    ell = shapes.Ellipse(0.05, 0.025)
    c = ell.contacts(jnp.array([0.0, 0.33, 0.66]), 0.5)
    res = rg.min_preload(c, W, objective="max")
    # the worst-case force at each contact uses the most friction among all bound points
    worst = worst_case_forces(c, np.asarray(res.forces), W)
    use = np.abs(worst[:, 0]) - 0.5 * worst[:, 1]
    assert np.all(use <= 1e-9)  # the preload is robust, so even the worst force is in the cone
    ax = plot_grasp((ell, c, np.asarray(res.forces)), wrenches=W)
    assert len(ax.lines) > 5
    plt.close("all")
    sph = shapes.Sphere(0.04)
    cs = sph.contacts(jnp.array([[0.0, 0.3], [0.33, 0.6], [0.66, 0.8]]), 0.8)
    ax = plot_grasp((sph, cs, None))
    assert ax.name == "3d"
    plt.close("all")
    d = rg.synthesize(ell, 3, W, mu=0.5, seed=0, search=rg.Hybrid(rg.CEM(n_iters=2),
                                                                  rg.Adam(steps=5)))
    ax = plot_history(d)
    assert len(ax.lines) == 2
    plt.close("all")
    import jax

    # GraspDesign is a plain result record (one leaf); its contacts are a pytree
    assert jax.tree_util.tree_leaves(d) == [d]
    assert any(np.asarray(x).shape == (3,) for x in jax.tree_util.tree_leaves(d.contacts))


def test_n_contacts_flag_and_search_flags():
    p = build_parser()
    assert p.parse_args(["synthesize", "--n-contacts", "4"]).n_contacts == 4
    assert p.parse_args(["synthesize", "-k", "5"]).n_contacts == 5
    import robustgrasp as rg
    from robustgrasp.cli import search_from_flags

    a = p.parse_args(["synthesize", "--search", "cem", "--samples", "64", "--iters", "2"])
    assert search_from_flags(a) == rg.CEM(n_samples=64, n_iters=2)
    a = p.parse_args(["synthesize", "--steps", "7", "--starts", "3"])
    assert search_from_flags(a) == rg.Hybrid(rg.CEM(), rg.Adam(steps=7, n_starts=3))


def test_load_grasp_honours_the_finger_frames(tmp_path):
    from robustgrasp.cli import load_grasp

    P = np.array([[0.04, 0.0, 0.0], [-0.02, 0.0346, 0.0], [-0.02, -0.0346, 0.0]])
    N = -P / np.linalg.norm(P, axis=1, keepdims=True)
    T = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.3]])
    f = tmp_path / "g.json"
    f.write_text(json.dumps(dict(points=P.tolist(), normals=N.tolist(), tangents=T.tolist(),
                                 torsion=[0.0, 0.01, 0.0], model="soft",
                                 wrench_vertices=np.eye(6).tolist())))
    c, *_ = load_grasp(str(f))
    t1 = T - np.sum(T * N, axis=1, keepdims=True) * N  # t1: the reference projected
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(c.frames)[:, :, 0], t1, atol=1e-12)
    np.testing.assert_allclose(np.asarray(c.torsion), [0.0, 0.01, 0.0])
