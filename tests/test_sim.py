"""Physics checks of the bound in MuJoCo (robustgrasp.sim).

References are independent of the library's algebra where it matters: MuJoCo's own contact forces
(``mj_contactForce``), the paper's closed forms for Examples 1 and 6, scipy's HiGHS for hull
membership, and C MuJoCo against MJX. Heavy tests are ``slow`` and ``sim``; with CI=true they run
their cheapest sizes.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import robustgrasp as rg  # noqa: E402
from robustgrasp import shapes, sim  # noqa: E402

pytestmark = pytest.mark.sim
CI = os.environ.get("CI", "").lower() == "true"

A, B = 0.05, 0.025  # the paper's ellipse (Example 1), semi-axes [m]
KAPPA = 10.0


def example1_contacts(mu=1.5):
    """Two fingers on the ellipse whose normals make 45 deg with the chord x1 x2 (Example 1).

    On x^2/a^2 + y^2/b^2 = 1 the normal is along (x/a^2, y/b^2); 45 deg means x/a^2 = y/b^2.
    The normals meet on the x axis (Example 4's object origin sits there; here the origin is the
    ellipse's centre). mu > 1 is needed: the chord preload alone has |f_t| = f_n.
    """
    t = 1.0 / math.hypot(A, B)
    x0, y0 = A * A * t, B * B * t
    pts = np.array([[-x0, y0], [-x0, -y0]])
    nrm = np.array([[1.0, -1.0], [1.0, 1.0]]) / math.sqrt(2.0)
    return rg.Contacts.planar(pts, nrm, mu=mu), y0


def chord_preload(contacts, f):
    """The kernel preload nu (1, 1, -1, 1) (paper's frame), scaled so f0^n = f at both contacts."""
    E = np.asarray(rg.null_space(rg.grasp_matrix(contacts)))[:, 0]
    return E * f / E[1]


def three_finger():
    """A generic 3-contact ellipse grasp (no symmetry), contacts on the boundary."""
    s = np.array([0.3, 2.3, 4.1])  # parameter angles
    pts = np.stack([A * np.cos(s), B * np.sin(s)], -1)
    nrm = -np.stack([np.cos(s) / A, np.sin(s) / B], -1)
    return rg.Contacts.planar(pts, nrm, mu=0.8)


# ------------------------------------------------------------------------- cheap tests
def test_import_without_mujoco():
    code = (
        "import sys; sys.modules['mujoco'] = None; sys.modules['mujoco.mjx'] = None\n"
        "import robustgrasp, robustgrasp.sim\n"
        "print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "ok" in out.stdout


def test_model_holds_preload_mujoco_contact_forces():
    """After settling, MuJoCo's own contact forces equal the preload f0 (to 1e-3 relative)."""
    c, _ = example1_contacts()
    f0 = chord_preload(c, 2.0)
    sigma = np.array([2e4, 5e4, 3e4, 8e4])
    model, layout = sim.build_model(sim.Scene(c, f0, shapes.Ellipse(A, B)), sigma)
    data = mujoco.MjData(model)
    for _ in range(100):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    assert data.ncon == 2
    got = np.zeros(4)
    for i in range(data.ncon):
        con = data.contact[i]
        fc = np.zeros(6)
        mujoco.mj_contactForce(model, data, i, fc)
        # contact frame rows: normal, tangents; force on geom2 (object) is +frame^T fc if the
        # finger is geom1 (MuJoCo may reorder pair geoms: check and flip)
        F = con.frame.reshape(3, 3).T @ fc[:3]
        finger = con.geom1 if model.geom_bodyid[con.geom1] != 1 else con.geom2
        if finger == con.geom2:
            F = -F
        j = int(model.geom_bodyid[finger]) - 2  # bodies: world, object, finger0, finger1
        R = np.asarray(c.frames[j])
        got[2 * j : 2 * j + 2] = R.T @ F[:2]
    np.testing.assert_allclose(got, f0, rtol=1e-3)
    assert np.max(np.abs(data.qvel)) < 1e-4


def test_bad_shapes_raise():
    c, _ = example1_contacts()
    f0 = chord_preload(c, 1.0)
    star = shapes.Polygon([[0.0, 0.0], [0.04, 0.0], [0.01, 0.01], [0.0, 0.04]])
    assert not star.is_convex
    with pytest.raises(ValueError, match="shape: .*not convex"):
        sim.build_mjcf(sim.Scene(c, f0, star), np.ones(4) * 1e4)
    with pytest.raises(ValueError, match="contacts: finger 0"):
        sim.build_model(sim.Scene(c, f0, shapes.Ellipse(0.5 * A, 0.5 * B)), np.ones(4) * 1e4)
    with pytest.raises(ValueError, match="stiffness_ratio"):
        sim.sample_stiffness(3, 4, 1e4, math.inf)
    with pytest.raises(ValueError, match="backend"):
        sim.verify((c, f0, shapes.Ellipse(A, B)), np.zeros((1, 3)), backend="gpu")


def test_hull_distance_against_geometry():
    square = np.array([[0.0, 0], [1, 0], [0, 1], [1, 1]])
    assert sim.hull_distance(square, [0.3, 0.6]) < 1e-12
    assert sim.hull_distance(square, [1.5, 0.5]) == pytest.approx(0.5)
    # inf-norm distance to a segment from (0,0) to (1,1): point (1, 0) is 0.5 away
    assert sim.hull_distance(square[[0, 3]], [1.0, 0.0]) == pytest.approx(0.5)


def test_spatial_sphere_model_compiles_and_settles():
    """Spatial scene: a sphere held by three fingers at 120 deg; preload is held at rest."""
    R = 0.04
    ang = 2 * np.pi * np.arange(3) / 3
    pts = R * np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], -1)
    c = rg.Contacts.spatial(pts, -pts / R, mu=0.8)
    f0 = np.zeros(9)
    f0[c.normal_index] = 1.0
    rep = sim.verify(
        (c, f0, shapes.Sphere(R)), np.zeros((1, 6)), n_stiffness=1, check_bound=False
    )
    assert rep.all_held
    np.testing.assert_allclose(rep.preload_forces[0, 0], f0, atol=2e-3)


# ------------------------------------------------------------------------- physics
@pytest.mark.slow
def test_theorem1_force_changes_lie_in_bound():
    """Theorem 1 in physics: steady force changes under random stiffnesses lie in the bound.

    Quasi-rigid regime (default stiffness: f0 / (sigma L) = 1e-3). The tolerance is the report's:
    5 % of the bound's size + 1e-4 N (the bound is first order, DESIGN.md section 6).
    """
    c = three_finger()
    W = rg.WrenchSet.box([-0.5, -0.5, -0.01], [0.5, 0.5, 0.01])
    f0 = 1.3 * np.asarray(rg.min_preload(c, W, stiffness_ratio=KAPPA).forces)
    n_s = 3 if CI else 6
    rep = sim.verify(
        (c, f0, shapes.Ellipse(A, B)), W, n_stiffness=n_s, stiffness_ratio=KAPPA, n_interior=2
    )
    assert np.all(rep.quasi_rigid_ratio < 2e-3)
    assert rep.all_held
    assert np.all(rep.in_bound), rep.bound_distance.max()
    # and the quasi-rigid model itself: measured = stiffness solution to 2 % of its size
    scale = np.max(np.abs(rep.predicted), axis=-1, keepdims=True)
    assert np.all(np.abs(rep.force_change - rep.predicted) <= 0.02 * scale + 1e-4)


@pytest.mark.slow
def test_example1_segment_from_the_paper():
    """Example 1: horizontal force against the fingers; P_w is the paper's segment between
    (f/sqrt2)(0, 1, 0, 1) and (f/sqrt2)(+-1, 0, -+1, 0) (tangential signs in our frames)."""
    c, _ = example1_contacts()
    f = 1.0
    w = np.array([-f, 0.0, 0.0])  # pushes the ellipse into the two fingers on its left
    G = np.asarray(rg.grasp_matrix(c))
    s = f / math.sqrt(2)
    end_n = np.array([0.0, s, 0.0, s])
    # the tangential endpoint: solve G x = -w on the tangential coordinates only
    xt = np.linalg.lstsq(G[:, [0, 2]], -w, rcond=None)[0]
    end_t = np.array([xt[0], 0.0, xt[1], 0.0])
    np.testing.assert_allclose(np.abs(xt), [s, s], rtol=1e-12)  # the paper's magnitude
    np.testing.assert_allclose(G @ end_n, -w, atol=1e-12)
    f0 = chord_preload(c, 2.0)
    rep = sim.verify(
        (c, f0, shapes.Ellipse(A, B)), None, wrenches=[w], n_stiffness=3 if CI else 8,
        stiffness_ratio=KAPPA,
    )
    assert rep.all_held
    for df in rep.force_change[:, 0]:
        assert sim.hull_distance(np.stack([end_n, end_t]), df) < 0.02 * f


@pytest.mark.slow
def test_lemma51_certified_design_holds_and_example6_segments():
    """Lemma 5.1 in physics on Example 6 (a drilling-torque interval): a certified preload holds
    for every draw and torque, and each force change lies on the paper's segment (20):
    endpoints (tau / (sqrt2 rho)) (0, 1, -1, 0) and (-1, 0, 0, -1) in the paper's frame."""
    c, rho = example1_contacts()
    tau0, dtau = 0.02, 0.01
    W = rg.WrenchSet.box([0.0, 0.0, tau0 - dtau], [0.0, 0.0, tau0 + dtau])
    res = rg.min_preload(c, W, stiffness_ratio=KAPPA)
    assert bool(res.feasible)
    f0 = 1.25 * np.asarray(res.forces)
    cert = rg.certify(c, f0, W, stiffness_ratio=KAPPA)
    assert cert.robust
    rep = sim.verify(
        (c, f0, shapes.Ellipse(A, B)), W, n_stiffness=3 if CI else 8, stiffness_ratio=KAPPA,
        n_interior=1 if CI else 3, seed=1,
    )
    assert rep.all_held, rep.summary()
    assert np.all(rep.in_bound)
    G = np.asarray(rg.grasp_matrix(c))
    for j, w in enumerate(rep.wrenches):
        s = w[2] / (math.sqrt(2) * rho)
        # the paper's endpoints up to our tangential signs: normals (s, 0) / (0, -s) pattern
        ends = []
        for pattern in ([1, 2], [0, 3]):
            x = np.linalg.lstsq(G[:, pattern], -w, rcond=None)[0]
            e = np.zeros(4)
            e[pattern] = x
            np.testing.assert_allclose(np.abs(x), [abs(s), abs(s)], rtol=1e-9)
            ends.append(e)
        for df in rep.force_change[:, j]:
            assert sim.hull_distance(np.stack(ends), df) < 0.02 * abs(s)


@pytest.mark.slow
def test_converse_witness_slips_or_breaks():
    """At 0.8x the minimal preload, certify's witness (w, sigma) fails in simulation too."""
    c, _ = example1_contacts()
    W = rg.WrenchSet.box([0.0, 0.0, 0.01], [0.0, 0.0, 0.03])
    res = rg.min_preload(c, W, stiffness_ratio=KAPPA)
    f0 = 0.8 * np.asarray(res.forces)
    cert = rg.certify(c, f0, W, stiffness_ratio=KAPPA)
    assert not cert.robust
    ws = np.asarray(cert.witness_sigma, float)
    ws = ws / ws.min() * 1e5
    rep = sim.verify(
        (c, f0, shapes.Ellipse(A, B)), W, sigmas=[ws], wrenches=[cert.witness_w],
        stiffness_ratio=KAPPA,
    )
    assert not rep.held[0, 0]
    assert rep.slipped[0, 0] or rep.broke[0, 0]
    # and the same stiffnesses at the certified 1.25x preload hold
    rep2 = sim.verify(
        (c, 1.25 / 0.8 * f0, shapes.Ellipse(A, B)), W, sigmas=[ws], wrenches=[cert.witness_w],
        stiffness_ratio=KAPPA,
    )
    assert rep2.all_held


@pytest.mark.slow
def test_mujoco_and_mjx_agree():
    """C MuJoCo (rollout) and MJX (vmap, float64) give the same labels and forces on the same
    mesh model: two held cases and one that breaks."""
    pytest.importorskip("mujoco.mjx")
    c, _ = example1_contacts()
    f0 = chord_preload(c, 2.0)
    ws = np.array([[-1.0, 0.0, 0.0], [0.3, -0.2, 0.005], [0.0, 1.0, 0.0]])
    settings = sim.SimSettings(object_geom="mesh", mesh_points=48)
    kw = dict(
        wrenches=ws, n_stiffness=1, stiffness_ratio=KAPPA, settings=settings, check_bound=False,
        seed=3,
    )
    scene = (c, f0, shapes.Ellipse(A, B))
    rc = sim.verify(scene, None, backend="mujoco", **kw)
    rj = sim.verify(scene, None, backend="mjx", chunk_size=4, **kw)
    np.testing.assert_array_equal(rc.status, rj.status)
    assert rc.status.tolist() == [[sim.HELD, sim.HELD, sim.BROKE]]
    held = rc.held
    np.testing.assert_allclose(rj.force_change[held], rc.force_change[held], atol=5e-3)
    np.testing.assert_allclose(rj.forces[held], rc.forces[held], atol=5e-3)


def test_cli_verify_main(tmp_path, capsys):
    """``robustgrasp verify design.json`` end to end on Example 6 (certified preload: exit 0)."""
    from robustgrasp.sim._cli import verify_main

    c, _ = example1_contacts()
    f0 = chord_preload(c, 8.0)
    design = dict(
        dim=2, model="point", points=np.asarray(c.points).tolist(),
        normals=np.asarray(c.normals).tolist(), mu=1.5, preload=f0.tolist(),
        shape={"type": "Ellipse", "a": A, "b": B},
        wrench_vertices=[[0.0, 0.0, 0.01], [0.0, 0.0, 0.03]],
    )
    path = tmp_path / "design.json"
    path.write_text(__import__("json").dumps(design))
    out_json = tmp_path / "out.json"
    code = verify_main(
        [str(path), "--n-stiffness", "1", "--n-interior", "0", "--no-progress", "--backend",
         "mujoco", "--json-out", str(out_json)]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "| wrench |" in text and "2/2 cases held" in text
    assert __import__("json").loads(out_json.read_text())["labels"] == [["held", "held"]]
