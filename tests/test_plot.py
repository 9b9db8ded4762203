"""Plots of planar and spatial grasps, axes checks, and the spatial CLI (synthesize --plot)."""

import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

import robustgrasp as rg  # noqa: E402
from robustgrasp import shapes  # noqa: E402
from robustgrasp.cli import main  # noqa: E402
from robustgrasp.plot import plot_grasp, plot_history, plot_pieces, plot_reuleaux  # noqa: E402

W6 = rg.WrenchSet.box(-np.array([1.0, 1, 1, 0.02, 0.02, 0.02]),
                      np.array([1.0, 1, 1, 0.02, 0.02, 0.02]))


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def sphere_grasp():
    """Three contacts on a sphere and an equilibrium preload with positive normals (an LP over
    ker G-bar: maximise the smallest normal component; any preload will do for a picture)."""
    from scipy.optimize import linprog

    sph = shapes.Sphere(0.04)
    c = sph.contacts(jnp.array([[0.0, 0.5], [1 / 3, 0.55], [2 / 3, 0.45]]), 0.8)
    E = np.asarray(rg.null_space(rg.grasp_matrix(c)))  # (9, 3)
    ni = c.normal_index
    m = E.shape[1]
    res = linprog(np.r_[np.zeros(m), -1.0], A_ub=np.c_[-E[ni], np.ones(len(ni))],
                  b_ub=np.zeros(len(ni)), bounds=[(-1, 1)] * m + [(None, 1.0)], method="highs")
    f0 = E @ res.x[:m]
    assert np.all(f0[ni] > 0)
    return sph, c, f0


def test_spatial_plot_draws_surface_cones_and_forces():
    sph, c, f0 = sphere_grasp()
    ax = plot_grasp((sph, c, f0), wrenches=W6)
    assert ax.name == "3d"
    # one wireframe of the surface; 3 friction cones of 8 generators + a rim each
    assert len([x for x in ax.collections if type(x).__name__ == "Line3DCollection"]) >= 3
    green = [ln for ln in ax.lines if ln.get_color() == "tab:green"]
    assert len(green) == 3 * 9
    # each cone's rim is at slant length 0.3 size from the contact, half-angle atan(mu)
    size = float(np.max(np.ptp(np.asarray(sph.sample_boundary(600)), axis=0)))  # ~0.08 m
    P, N = np.asarray(c.points), np.asarray(c.normals)
    for i in range(3):
        rim = np.stack(green[9 * i + 8].get_data_3d(), -1)
        rel = rim - P[i]
        h = -(rel @ N[i])
        r = np.linalg.norm(rel + h[:, None] * N[i], axis=1)
        np.testing.assert_allclose(np.hypot(h, r), 0.3 * size, rtol=1e-9)
        np.testing.assert_allclose(r / h, 0.8, rtol=1e-9)
    labels = ax.get_legend_handles_labels()[1]
    assert {"preload f0", "worst case f0 + b", "contacts", "friction cones"} <= set(labels)
    # the preload arrows end at the contact points and point along the preload force (drawn
    # alone: the largest drawn force gets length force_length x size)
    plt.close("all")
    ax = plot_grasp((sph, c, f0), show_worst=False, force_length=0.6)
    quiv = [x for x in ax.collections if type(x).__name__ == "Line3DCollection"
            and x.get_label() == "preload f0"]
    assert len(quiv) == 1
    segs = quiv[0]._segments3d
    shafts = np.asarray([s for s in segs[:3]])
    if np.linalg.norm(shafts[:, 0] - P) < np.linalg.norm(shafts[:, 1] - P):
        shafts = shafts[:, ::-1]  # mplot3d stores a shaft head first
    F = np.einsum("kij,kj->ki", np.asarray(c.frames), f0.reshape(3, 3))
    np.testing.assert_allclose(shafts[:, 1], P, atol=1e-12)
    d = shafts[:, 1] - shafts[:, 0]
    np.testing.assert_allclose(d / np.linalg.norm(d, axis=1, keepdims=True),
                               F / np.linalg.norm(F, axis=1, keepdims=True), atol=1e-6)
    L = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(L / L.max(), np.linalg.norm(F, axis=1) / np.linalg.norm(F,
                               axis=1).max(), rtol=1e-6)
    assert L.max() == pytest.approx(0.6 * size, rel=1e-6)


def test_wrong_axes_fail_before_any_computation(monkeypatch):
    import robustgrasp.plot._grasp as pg

    def boom(*a, **k):  # pragma: no cover - must not run
        raise AssertionError("worst-case forces computed before the axes check")

    monkeypatch.setattr(pg, "worst_case_forces", boom)
    sph, c, f0 = sphere_grasp()
    _, ax2 = plt.subplots()
    with pytest.raises(ValueError, match="ax: a spatial grasp needs 3-D axes"):
        plot_grasp((sph, c, f0), ax=ax2, wrenches=W6)
    ell = shapes.Ellipse(0.05, 0.025)
    cp = ell.contacts(jnp.array([0.0, 0.33, 0.66]), 0.5)
    ax3 = plt.figure().add_subplot(projection="3d")
    with pytest.raises(ValueError, match="ax: a planar grasp is drawn on 2-D axes"):
        plot_grasp((ell, cp, None), ax=ax3)
    with pytest.raises(ValueError, match="ax: the Reuleaux construction is drawn on 2-D"):
        plot_reuleaux(cp, ax=ax3)
    with pytest.raises(ValueError, match="ax: expected a matplotlib Axes"):
        plot_grasp((ell, cp, None), ax="not an axes")
    pieces = rg.bound_pieces(rg.grasp_matrix(cp), jnp.array([0.1, 0.0, 0.0]))
    m = pieces[0].vertices_nu.shape[1]
    with pytest.raises(ValueError, match="ax: pieces"):
        plot_pieces(pieces, ax=ax3 if m < 3 else ax2)


@pytest.mark.slow
def test_spatial_cli_synthesize_plot_json_and_eta(tmp_path, capsys):
    """``robustgrasp synthesize`` of a spatial shape: a certified design, its JSON, a 3-D PNG,
    and a progress bar that states the remaining time. Slow only by the spatial kernels' JIT
    compile (~20 s on a quiet machine; the search itself is < 1 s)."""
    js, png = tmp_path / "d.json", tmp_path / "d.png"
    code = main(["synthesize", "--shape", "sphere", "--dims", "0.04", "-k", "3", "--mu", "0.8",
                 "--samples", "64", "--iters", "2", "--steps", "3", "--starts", "4",
                 "--json", str(js), "--plot", str(png)])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert "ETA" in err and "elapsed" in err
    d = json.loads(js.read_text())
    assert d["status"] == "certified" and d["dim"] == 3 and d["shape"]["type"] == "Sphere"
    P, N = np.array(d["points"]), np.array(d["normals"])
    assert P.shape == (3, 3) and np.allclose(np.linalg.norm(P, axis=1), 0.04)
    np.testing.assert_allclose(N, -P / 0.04, atol=1e-9)
    T = np.array(d["tangents"])
    np.testing.assert_allclose(np.sum(T * N, axis=1), 0.0, atol=1e-12)
    # the preload is an equilibrium and the float64 certificate says robust
    c = rg.Contacts.spatial(P, N, mu=0.8, tangents=T)
    f0 = np.array(d["preload"])
    assert np.linalg.norm(np.asarray(rg.grasp_matrix(c)) @ f0) < 1e-8 * np.abs(f0).max()
    assert rg.certify(c, f0, rg.WrenchSet.from_vertices(d["wrench_vertices"])).robust
    data = png.read_bytes()
    assert data[:4] == b"\x89PNG" and len(data) > 30_000
    img = plt.imread(str(png))
    assert img.shape[1] > img.shape[0] > 300  # grasp + history side by side
    assert np.std(img[..., :3]) > 0.05  # not blank


def test_cli_plot_path_checked_before_the_search(tmp_path, capsys):
    code = main(["synthesize", "--shape", "sphere", "--dims", "0.04", "--plot", str(tmp_path),
                 "--no-progress"])
    assert code == 2
    assert "--plot" in capsys.readouterr().err


def test_plot_history_axes():
    from types import SimpleNamespace

    d = SimpleNamespace(history=dict(best=np.array([5.0, 4.0, 3.5, 3.4]),
                                     phase=np.array([0, 0, 1, 1])))
    ax = plot_history(d)
    assert len(ax.lines) == 2
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), [3.5, 3.4])
    ax3 = plt.figure().add_subplot(projection="3d")
    with pytest.raises(ValueError, match="2-D axes"):
        plot_history(d, ax=ax3)


# --------------------------------------------------------------------------- drawn-artist pin
def _artist_record(ax):
    """Every artist plot_grasp drew, as JSON-able data: type, coordinates (rounded to 1e-9, i.e.
    1 nm / 1 nN at these sizes), colours, widths, labels, texts, limits, legend and title."""
    import matplotlib.colors as mcolors

    ax.figure.canvas.draw()

    def num(a):
        a = np.round(np.asarray(a, np.float64), 9) + 0.0  # + 0.0: no "-0"
        return [list(a.shape), [f"{x:.9f}" for x in a.ravel()]]

    def col(c):
        return mcolors.to_rgba_array(c).round(6).tolist()

    out = []
    for ln in ax.lines:
        d = np.stack(ln.get_data_3d(), -1) if hasattr(ln, "get_data_3d") else ln.get_xydata()
        out.append(["line", type(ln).__name__, num(d), col(ln.get_color()), ln.get_linewidth(),
                    ln.get_alpha(), ln.get_linestyle(), str(ln.get_marker()),
                    ln.get_markersize(), ln.get_label(), ln.get_zorder()])
    for co in ax.collections:
        rec = ["collection", type(co).__name__, co.get_label(), col(co.get_facecolor()),
               col(co.get_edgecolor()), np.asarray(co.get_linewidth()).tolist(), co.get_alpha(),
               co.get_zorder()]
        if hasattr(co, "_segments3d"):
            segs = [np.asarray(s, np.float64).reshape(-1, 3) for s in co._segments3d]
            rec += [[len(s) for s in segs], num(np.concatenate(segs))]
        elif hasattr(co, "_offsets3d"):
            rec.append(num(np.stack([np.asarray(v) for v in co._offsets3d], -1)))
        else:
            rec += [num(co.get_offsets()), [num(p.vertices) for p in co.get_paths()]]
        out.append(rec)
    for p in ax.patches:
        out.append(["patch", type(p).__name__, num(p.get_path().vertices),
                    col(p.get_facecolor()), p.get_zorder()])
    for t in ax.texts:
        pos = [t._x, t._y, t._z] if hasattr(t, "_z") else t.get_position()
        rec = ["text", type(t).__name__, t.get_text(), t.get_fontsize(), t.get_ha(), t.get_va(),
               num(pos)]
        if hasattr(t, "xy"):
            rec += [num(t.xy), json.dumps(t.arrowprops, sort_keys=True, default=str)]
        out.append(rec)
    is3d = ax.name == "3d"
    leg = ax.get_legend()
    out.append(["axes", ax.name, num([ax.get_xlim(), ax.get_ylim()]
                                     + ([ax.get_zlim()] if is3d else [])),
                str(ax.get_aspect()), ax.get_xlabel(), ax.get_ylabel(),
                ax.get_zlabel() if is3d else None, ax.get_title(),
                [t.get_text() for t in leg.get_texts()], leg._loc,
                np.asarray(ax.get_box_aspect()).round(6).tolist() if is3d else None])
    return out


def _plot_pin_cases():
    """(name, axes) for planar and spatial grasps with and without cones / worst-case forces."""
    ell = shapes.Ellipse(0.05, 0.025)
    c = ell.contacts(jnp.array([0.0, 1 / 3, 2 / 3]), mu=0.8)
    W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
    f0 = np.asarray(rg.min_preload(c, W).forces)
    yield "planar", plot_grasp((ell, c, f0), wrenches=W)
    yield "planar_kappa", plot_grasp((ell, c, f0), wrenches=W, stiffness_ratio=5.0,
                                     force_length=0.4, title="t")
    cf = ell.contacts(jnp.array([0.0, 1 / 3, 2 / 3]), mu=0.8, model="frictionless")
    yield "planar_frictionless", plot_grasp((ell, cf, None))
    sph, cs, fs = sphere_grasp()
    yield "spatial", plot_grasp((sph, cs, fs), wrenches=W6)
    yield "spatial_bare", plot_grasp((sph, cs, fs), wrenches=W6, show_cones=False,
                                     show_worst=False)


def _plot_digests():
    import hashlib

    return {name: hashlib.sha256(json.dumps(_artist_record(ax)).encode()).hexdigest()[:16]
            for name, ax in _plot_pin_cases()}


PLOT_DIGESTS = {"planar": "c0ca2846239c6781", "planar_kappa": "25b8185fce33d934",
                "planar_frictionless": "cecf43edc28b7985", "spatial": "9092af776d35e775",
                "spatial_bare": "4e5a3f54e99e686b"}


def test_drawn_artists_are_pinned():
    """plot_grasp draws exactly the pinned artists (every line's, collection's, patch's and
    text's data, style and label; limits, legend, title) for planar and spatial grasps with and
    without cones, worst-case forces and preloads."""
    assert _plot_digests() == PLOT_DIGESTS
