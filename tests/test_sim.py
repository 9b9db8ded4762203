"""Physics checks of the bound in MuJoCo (robustgrasp.sim).

References are independent of the library's algebra where it matters: MuJoCo's own contact forces
(``mj_contactForce``), the paper's closed forms for Examples 1 and 6, scipy's HiGHS for hull
membership, and C MuJoCo against MJX. Heavy tests are ``slow`` and ``sim``; with CI=true they run
their cheapest sizes.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linprog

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


def _mjcf_pin_scenes():
    """(name, scene, sigma, sigma_max, settings): one model per MJCF part build_mjcf writes
    (planar / free object joints, primitive and sampled-mesh and triangle-mesh objects, point,
    frictionless and soft fingers, explicit native ccd, object damping, soft friction scale)."""
    out = []
    c, _ = example1_contacts()
    out.append(("planar_ellipse", sim.Scene(c, np.array([0.5, 2.0, -0.5, 2.0]),
                                            shapes.Ellipse(A, B)),
                np.array([2e4, 5e4, 3e4, 8e4]), None, sim.SimSettings(object_geom="primitive")))
    s = np.array([0.3, 2.3, 4.1])
    pts = np.stack([A * np.cos(s), B * np.sin(s)], -1)
    nrm = -np.stack([np.cos(s) / A, np.sin(s) / B], -1)
    c = rg.Contacts.planar(pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), mu=0.8)
    out.append(("planar_mesh",
                sim.Scene(c, np.array([0.1, 1.0, -0.2, 1.5, 0.05, 1.2]), shapes.Ellipse(A, B)),
                np.array([1e5, 2e5, 3e5, 4e5, 5e5, 6e5]), 1e6,
                sim.SimSettings(object_geom="mesh", object_damping=0.3)))
    R = 0.04
    ang = 2 * np.pi * np.arange(3) / 3
    p2 = R * np.stack([np.cos(ang), np.sin(ang)], -1)
    c = rg.Contacts.planar(p2, -p2 / R, mu=0.0, model="frictionless")
    out.append(("planar_disc_frictionless", sim.Scene(c, np.ones(3), sim.Disc(R)),
                np.array([1e4, 2e4, 3e4]), None, sim.SimSettings(object_geom="primitive")))
    p3 = R * np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], -1)
    c = rg.Contacts.spatial(p3, -p3 / R, mu=0.8)
    f0 = np.zeros(9)
    f0[c.normal_index] = 1.0
    out.append(("spatial_sphere", sim.Scene(c, f0, shapes.Sphere(R)),
                np.linspace(1e5, 9e5, 9), None, sim.SimSettings(object_geom="primitive")))
    p3 = np.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, -0.03]])
    c = rg.Contacts.spatial(p3, -p3 / np.linalg.norm(p3, axis=1, keepdims=True), mu=0.6,
                            model="soft", torsion=0.005)
    f0 = np.zeros(16)
    f0[c.normal_index] = [1.0, 1.5, 2.0, 0.5]
    sig = np.full(16, 2e5)
    sig[c.torsion_index[:, 0]] = 3.0
    out.append(("spatial_soft_ellipsoid",
                sim.Scene(c, f0, shapes.Ellipsoid(np.array([0.05, 0.04, 0.03]))), sig, 5e5,
                sim.SimSettings(object_geom="primitive", native_ccd=True,
                                soft_friction_scale=math.sqrt(2.0))))
    h = np.array([0.04, 0.03, 0.02])
    p3 = np.array([[0.04, 0.01, 0.0], [-0.04, -0.01, 0.005], [0.0, 0.03, 0.01],
                   [0.01, -0.03, 0.0]])
    n3 = -np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    c = rg.Contacts.spatial(p3, n3, mu=0.5)
    f0 = np.zeros(12)
    f0[c.normal_index] = [1.0, 1.0, 2.0, 2.0]
    for geom in ("primitive", "mesh"):
        out.append((f"spatial_box_{geom}", sim.Scene(c, f0, shapes.Box(h)),
                    np.linspace(5e4, 6e5, 12), None,
                    sim.SimSettings(object_geom=geom, finger_radius=0.002)))
    V = np.array(list(np.ndindex(2, 2, 2)), float) * 2 * h - h  # the box's own triangles
    F = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
                  [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
    out.append(("spatial_convex_mesh", sim.Scene(c, f0, shapes.Mesh(V, F)),
                np.linspace(5e4, 6e5, 12), None, sim.SimSettings()))
    return out


#: sha256 (first 16 hex digits) of build_mjcf's text for _mjcf_pin_scenes, recorded from the
#: code before build_mjcf was split into one function per MJCF part, under this suite's float64
#: JAX (the contact frames' last bits enter the text). A regression pin: any change to the
#: generated model text must be deliberate.
MJCF_DIGESTS = {
    "planar_ellipse": "b223fe912ea4c52b",
    "planar_mesh": "404336e205a03e27",
    "planar_disc_frictionless": "95a70ca0e5eb38c2",
    "spatial_sphere": "b809d194887ca474",
    "spatial_soft_ellipsoid": "c0f15ce3cea90477",
    "spatial_box_primitive": "91d9b3d53e8199c9",
    "spatial_box_mesh": "fceab050202c4f05",
    "spatial_convex_mesh": "1ecefe1381453759",
}


def test_mjcf_text_is_pinned():
    """build_mjcf writes byte-identical MJCF for a fixed set of planar and spatial models, and
    every pinned model compiles in MuJoCo (so the pin is of working models)."""
    import hashlib

    got = {}
    for name, scene, sigma, sigma_max, settings in _mjcf_pin_scenes():
        xml, layout = sim.build_mjcf(scene, sigma, sigma_max, settings)
        got[name] = hashlib.sha256(xml.encode()).hexdigest()[:16]
        model = mujoco.MjModel.from_xml_string(xml)
        assert model.nbody == 2 + layout["k"] and model.nu == (3 if layout["dim"] == 2 else 6)
        assert model.njnt == (3 if layout["dim"] == 2 else 1) + layout["D"]
    assert got == MJCF_DIGESTS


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


def test_worst_stiffness_is_the_brute_force_worst_corner():
    """sim.worst_stiffness against a brute-force scan of every corner of [1, kappa]^D: the first
    corner returned has the smallest cone slack over all corners and wrenches, and each contact's
    own worst corner is among those returned (planar: D = 6, 63 corners)."""
    c = three_finger()
    W = rg.WrenchSet.box([-0.5, -0.5, -0.01], [0.5, 0.5, 0.01])
    V = np.asarray(W.vertices)
    G = np.asarray(rg.grasp_matrix(c))
    f0 = 0.9 * np.asarray(rg.min_preload(c, W, stiffness_ratio=KAPPA).forces)
    corners = np.array(list(itertools.product((1.0, KAPPA), repeat=6)))[:-1]
    slack = np.empty((len(corners), c.k))
    for n_, sig in enumerate(corners):
        S = sig[:, None] * G.T
        F = f0 - (S @ np.linalg.solve(G @ S, V.T)).T  # (m, D)
        F = F.reshape(-1, 3, 2)
        slack[n_] = np.minimum(0.8 * F[..., 1] - np.abs(F[..., 0]), F[..., 1]).min(axis=0)
    got = sim.worst_stiffness(c, f0, V, KAPPA, n=4)
    assert got.shape[1] == 6 and 1 <= len(got) <= 4
    assert set(np.unique(got)) <= {1.0, KAPPA}
    idx = [int(np.flatnonzero(np.all(corners == g, axis=1))[0]) for g in got]
    assert slack[idx[0]].min() == pytest.approx(slack.min(), abs=1e-12)
    for i in range(c.k):  # each contact's worst corner (up to ties) is returned
        assert slack[idx, i].min() == pytest.approx(slack[:, i].min(), abs=1e-12)


def test_worst_stiffness_local_search_beyond_16_coordinates():
    """D = 18 (six spatial point contacts): coordinate descent over corners; its best corner is
    a local minimum (no single flip lowers the worst slack), checked with the stiffness form."""
    sph = shapes.Sphere(0.04)
    u = np.array([[0.0, 0.3], [0.2, 0.5], [0.4, 0.7], [0.6, 0.4], [0.8, 0.6], [0.9, 0.2]])
    c = sph.contacts(u, 0.8)
    G = np.asarray(rg.grasp_matrix(c))
    E = np.asarray(rg.null_space(G))
    f0 = E @ np.linalg.lstsq(E[c.normal_index], np.ones(6), rcond=None)[0]
    V = np.array([[1.0, 0, 0, 0, 0, 0.01], [0, -1.0, 0.5, 0.01, 0, 0]])
    got = sim.worst_stiffness(c, f0, V, KAPPA, n=2, seed=0)

    def worst(sig):
        S = sig[:, None] * G.T
        F = (f0 - (S @ np.linalg.solve(G @ S, V.T)).T).reshape(-1, 6, 3)
        return np.minimum(0.8 * F[..., 2] - np.hypot(F[..., 0], F[..., 1]), F[..., 2]).min()

    best = worst(got[0])
    for j in range(18):
        s2 = got[0].copy()
        s2[j] = KAPPA + 1.0 - s2[j]
        assert worst(s2) >= best - 1e-12


# ------------------------------------------------------------------------- physics
@pytest.mark.slow
def test_theorem1_force_changes_lie_in_bound():
    """Theorem 1 in physics: steady force changes under random stiffnesses lie in the bound.

    Quasi-rigid regime (default stiffness: f0 / (sigma L) = 1e-3). The tolerance is the report's:
    5 % of the bound's size + 1e-4 N (the bound is first order in the displacements).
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
        (c, f0, shapes.Ellipse(A, B)), None, wrench_points=[w], n_stiffness=3 if CI else 8,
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
        (c, f0, shapes.Ellipse(A, B)), W, sigmas=[ws], wrench_points=[cert.witness_w],
        stiffness_ratio=KAPPA,
    )
    assert not rep.held[0, 0]
    assert rep.slipped[0, 0] or rep.broke[0, 0]
    # and the same stiffnesses at the certified 1.25x preload hold
    rep2 = sim.verify(
        (c, 1.25 / 0.8 * f0, shapes.Ellipse(A, B)), W, sigmas=[ws],
        wrench_points=[cert.witness_w],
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
        wrench_points=ws, n_stiffness=1, n_worst=0, stiffness_ratio=KAPPA, settings=settings,
        check_bound=False, seed=3,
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
    # 1 random draw + 4 worst-case corners, x 2 wrenches
    assert "| wrench |" in text and "10/10 cases held" in text
    out = __import__("json").loads(out_json.read_text())
    assert out["labels"] == [["held", "held"]] * 5
    assert out["sigma_kind"] == ["random"] + ["worst"] * 4


# ========================================================================= spatial grasps
# Independent reference for the spatial checks: the grasp matrix from the contact frames, the
# bound as stiffness solutions at every corner of the stiffness box (finite kappa) or as basic
# solutions over all supports (kappa = inf), minimal preloads and hull distances by scipy HiGHS.
# Nothing here calls the library's bound or preload code.
SPATIAL_W_HALF = np.array([1.0, 1.0, 1.0, 0.02, 0.02, 0.02])  # |f_i| <= 1 N, |tau_i| <= 0.02 N m
SPATIAL_MU = 0.8
SPATIAL_DESIGNS = {
    # shape, boundary parameters u (k, 2) (hand-picked: generic, on faces for the box)
    "sphere": (lambda: shapes.Sphere(0.04), [[0.0, 0.5], [1 / 3, 0.55], [2 / 3, 0.45]]),
    "ellipsoid": (
        lambda: shapes.Ellipsoid(np.array([0.05, 0.04, 0.03])),
        [[0.038, 0.568], [0.675, 0.694], [0.222, 0.34]],
    ),
    "box": (
        lambda: shapes.Box(np.array([0.04, 0.03, 0.02])),
        [[0.454, 0.302], [0.866, 0.54], [0.761, 0.345], [0.198, 0.518]],
    ),
    "superquadric": (
        lambda: shapes.Superquadric(np.array([0.04, 0.035, 0.03]), np.array([4.0, 4.0])),
        [[0.356, 0.286], [0.022, 0.568], [0.71, 0.802]],
    ),
}


def ref_gbar(contacts):
    """G-bar from the frames: column (d, p x d) per force direction d, (0, n) per torsion."""
    P, F = np.asarray(contacts.points), np.asarray(contacts.frames)
    cols = []
    for i in range(contacts.k):
        for name in contacts.coords:
            if name == "tau":
                cols.append(np.r_[np.zeros(3), F[i][:, 2]])
            else:
                d = F[i][:, {"t1": 0, "t2": 1, "n": 2}[name]]
                cols.append(np.r_[d, np.cross(P[i], d)])
    return np.array(cols).T


def ref_maps(G, kappa, scale=None):
    """(N, D, r) linear maps w -> Delta f spanning the bound (Theorem 1).

    kappa finite: -Sigma G^T (G Sigma G^T)^{-1} at every corner Sigma of the box
    [1, kappa]^D (times ``scale`` per coordinate); kappa = inf: the basic solutions
    -G_S^{-1} w on every invertible support S of r coordinates.
    """
    r, D = G.shape
    maps = []
    if math.isinf(kappa):
        for S in itertools.combinations(range(D), r):
            GS = G[:, S]
            if abs(np.linalg.det(GS)) < 1e-12 * np.prod(np.linalg.norm(GS, axis=0)):
                continue
            A = np.zeros((D, r))
            A[list(S)] = -np.linalg.inv(GS)
            maps.append(A)
        return np.array(maps)
    sc = np.ones(D) if scale is None else np.asarray(scale, float)
    bits = np.array(list(itertools.product((1.0, kappa), repeat=D)))[:-1]  # drop all-kappa
    sig = bits * sc
    SGt = sig[:, :, None] * G.T[None]
    return -SGt @ np.linalg.inv(np.einsum("rd,ndq->nrq", G, SGt))


def ref_cone_rows(contacts, facets=64):
    """Rows L (., D) of an inscribed 64-facet pyramid (and torsion, f^n >= 0): L f >= 0."""
    D, nc = contacts.n_coords, len(contacts.coords)
    mu, gam = np.asarray(contacts.mu), np.asarray(contacts.torsion)
    rows = []
    for i in range(contacts.k):
        b, jn = i * nc, i * nc + contacts.coords.index("n")
        for a in 2 * np.pi * np.arange(facets) / facets:
            row = np.zeros(D)
            row[jn] = mu[i] * math.cos(math.pi / facets)
            row[b], row[b + 1] = -math.cos(a), -math.sin(a)
            rows.append(row)
        if "tau" in contacts.coords:
            for sgn in (1.0, -1.0):
                row = np.zeros(D)
                row[jn], row[b + 3] = gam[i], -sgn
                rows.append(row)
    return np.array(rows)


def ref_min_preload(contacts, V, maps):
    """HiGHS: min max_i f0_i^n s.t. G f0 = 0 and L (f0 + b) >= 0 for every bound point b and
    the unloaded grasp (the exact LP, with the inscribed pyramid: a robust, near-minimal f0)."""
    G = ref_gbar(contacts)
    r, D = G.shape
    pts = np.concatenate([np.einsum("ndr,jr->jnd", maps, V).reshape(-1, D), np.zeros((1, D))])
    L = ref_cone_rows(contacts)
    need = np.max(-(pts @ L.T), axis=0)
    ni = contacts.normal_index
    A2 = np.zeros((len(ni), D + 1))
    A2[np.arange(len(ni)), ni], A2[:, -1] = 1.0, -1.0
    res = linprog(
        np.r_[np.zeros(D), 1.0], A_ub=np.r_[np.c_[-L, np.zeros(len(L))], A2],
        b_ub=np.r_[-need, np.zeros(len(ni))], A_eq=np.c_[G, np.zeros(r)], b_eq=np.zeros(r),
        bounds=[(None, None)] * (D + 1), method="highs",
    )
    assert res.status == 0, res.message
    return res.x[:D], float(res.fun)


def ref_hull_distance(P, x):
    """min over conv(P) of ||y - x||_inf (HiGHS)."""
    N, D = P.shape
    A_ub = np.block([[P.T, -np.ones((D, 1))], [-P.T, -np.ones((D, 1))]])
    res = linprog(
        np.r_[np.zeros(N), 1.0], A_ub=A_ub, b_ub=np.r_[x, -x],
        A_eq=np.r_[np.ones(N), 0.0][None], b_eq=[1.0], bounds=[(0, None)] * (N + 1),
        method="highs",
    )
    assert res.status == 0, res.message
    return float(res.fun)


def ref_slack(contacts, F):
    """Cone slack (..., k): min(mu f^n - |f^t|, f^n[, gamma f^n - |tau|])."""
    F = np.asarray(F).reshape(np.shape(F)[:-1] + (contacts.k, len(contacts.coords)))
    mu, gam = np.asarray(contacts.mu), np.asarray(contacts.torsion)
    s = np.minimum(mu * F[..., 2] - np.hypot(F[..., 0], F[..., 1]), F[..., 2])
    if contacts.model == "soft":
        s = np.minimum(s, gam * F[..., 2] - np.abs(F[..., 3]))
    return s


def spatial_design(name, kappa, model="point", torsion=0.0, scale=None):
    """(shape, contacts, W, f_min (D,), f_min value, bound maps) at stiffness ratio kappa."""
    make, u = SPATIAL_DESIGNS[name]
    shape = make()
    c = shape.contacts(np.asarray(u), SPATIAL_MU, model=model, torsion=torsion)
    W = rg.WrenchSet.box(-SPATIAL_W_HALF, SPATIAL_W_HALF)
    maps = ref_maps(ref_gbar(c), kappa, scale)
    f, val = ref_min_preload(c, np.asarray(W.vertices), maps)
    return shape, c, W, f, val, maps


def theorem1_distances(rep, maps, held_only=True):
    """Per simulated case, the inf-norm distance from the force change to the reference bound
    hull at its wrench, and the bound's size max |b|. With CI=true every 4th wrench only (each
    distance is one HiGHS LP over up to 4095 points)."""
    d, size = [], []
    for j, w in enumerate(rep.wrenches):
        if CI and j % 4:
            continue
        P = maps @ w
        sz = float(np.max(np.abs(P)))
        for s in range(rep.sigmas.shape[0]):
            if held_only and not rep.held[s, j]:
                continue
            d.append(ref_hull_distance(P, rep.force_change[s, j]))
            size.append(sz)
    return np.array(d), np.array(size)


SPATIAL_CASES = (
    [("sphere", 10.0), ("sphere", math.inf)]
    if CI
    else [(s, kap) for s in SPATIAL_DESIGNS for kap in (10.0, math.inf)]
)
#: short horizons in CI (the sphere's slowest finger mode is ~30 ms at kappa 10)
SPATIAL_SETTINGS = (
    sim.SimSettings(settle_time=0.03, ramp_time=0.15, hold_time=0.1) if CI else sim.SimSettings()
)


@pytest.mark.slow
@pytest.mark.parametrize("name,kappa", SPATIAL_CASES)
def test_spatial_lemma51_holds_and_theorem1(name, kappa):
    """Spatial grasps in physics (free-floating object, fingers on slides along t1, t2, n):
    a preload 1.1x the minimal robust one (reference LP at the stiffness ratio kappa) holds for
    every stiffness draw -- random ones and the box's worst corners -- and every vertex of W
    (Lemma 5.1), and every steady force change lies in the bound's hull (Theorem 1, at the
    draws' ratio for kappa = 10, the basic solutions for kappa = inf).

    kappa = inf is simulated with draws of ratio 10 (CI) / 100: the kappa = inf bound contains
    every stiffness's forces. Quasi-rigid regime: f0 / (sigma_min |p|) = 1e-3 (verify's
    default). Tolerance of Theorem 1: 2 % of the bound's size + 1e-4 N (measured: <= 0.3 %
    at kappa = 10, <= 1.5 % at ratio 1000: the bound is first order in the displacements).
    """
    shape, c, W, f, _, maps = spatial_design(name, kappa)
    assert rg.certify(c, 1.1 * f, W, stiffness_ratio=kappa).robust
    ratio = kappa if math.isfinite(kappa) else (10.0 if CI else 100.0)
    rep = sim.verify(
        (c, 1.1 * f, shape), W, n_stiffness=1 if CI else 2, n_worst=2 if CI else 4,
        n_interior=0, stiffness_ratio=ratio, settings=SPATIAL_SETTINGS, check_bound=CI,
        seed=1,
    )
    assert np.all(rep.quasi_rigid_ratio <= 1.001e-3)
    assert np.sum(rep.sigma_kind == "worst") >= 2
    assert rep.all_held, rep.summary()
    d, size = theorem1_distances(rep, maps)
    assert np.all(d <= 0.02 * size + 1e-4), (d / size).max()
    if CI:  # the report's own check agrees
        assert np.all(rep.in_bound)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sphere"] if CI else list(SPATIAL_DESIGNS))
def test_spatial_converse_witness_slips_or_breaks(name):
    """At 0.8x the minimal preload (kappa = 10), ``rg.certify``'s witness (w, sigma) replayed in
    simulation slips or breaks, and verify's worst-case stiffness corners find failures too
    (random log-uniform draws mostly miss them: their quasi-rigid forces stay in the cones),
    with physics and the quasi-rigid model agreeing case by case."""
    kappa = 10.0
    shape, c, W, f, _, _ = spatial_design(name, kappa)
    f08 = 0.8 * f
    cert = rg.certify(c, f08, W, stiffness_ratio=kappa)
    assert not cert.robust
    sig = np.asarray(cert.witness_sigma, float)
    base = np.max(np.abs(f08)) / (1e-3 * 0.04)  # quasi-rigid: f0 / (sigma L) = 1e-3
    rep = sim.verify(
        (c, f08, shape), None, sigmas=[sig / sig.min() * base],
        wrench_points=[cert.witness_w],
        stiffness_ratio=kappa, check_bound=False, settings=SPATIAL_SETTINGS,
    )
    assert rep.sigma_kind.tolist() == ["given"]
    assert rep.predicted_slack[0, 0] < 0  # the model's verdict, independently:
    G = ref_gbar(c)
    S = sig[:, None] * G.T
    df = -S @ np.linalg.solve(G @ S, cert.witness_w)
    assert ref_slack(c, f08 + df).min() < 0
    assert rep.slipped[0, 0] or rep.broke[0, 0], rep.summary()
    if not CI:
        rep = sim.verify(
            (c, f08, shape), W, n_stiffness=2, n_worst=2, n_interior=0, stiffness_ratio=kappa,
            check_bound=False, seed=2,
        )
        # the worst corners fail; physics and the quasi-rigid model agree case by case, but
        # for cases within 1 % of the preload of a cone (the model is first order)
        assert not rep.held[rep.sigma_kind == "worst"].all()
        agree = rep.agreement(margin=0.01 * np.max(f08[c.normal_index]))
        assert agree["fail/held"] == 0 and agree["hold/failed"] == 0, agree


SOFT_GAMMA = 0.005  # soft-finger torsion coefficient [m]: |tau^n| <= gamma f^n
SOFT_TORSION_SCALE = 0.04**2  # torsional stiffness box [s, kappa s] x L^2 N m/rad (L = 4 cm)


@pytest.mark.slow
def test_soft_fingers_hold_slip_and_theorem1():
    """Soft fingers (MuJoCo condim 4: Coulomb plus torsional friction gamma, a torsional spring
    on a hinge about n): the same three checks as for point contacts, against a reference bound
    whose torsional stiffnesses are drawn from [1, 10] x L^2 N m/rad (a physical torsional
    stiffness; the library's finite-kappa box in SI numbers gives ~1e6 N m/rad springs, which
    MuJoCo's velocity-level spin friction does not transmit to better than 10-30 %).

    MuJoCo's condim-4 cone is the ellipsoid (|f^t| / mu)^2 + (tau / gamma)^2 <= (f^n)^2, inside
    the bound's soft cone {|f^t| <= mu f^n, |tau| <= gamma f^n} and inside-out of it by at most
    sqrt 2: the hold check runs with mu, gamma scaled by sqrt 2 (MuJoCo's cone then contains
    the bound's), the converse with the given ones (contained in it).
    """
    kappa = 10.0
    scale = np.ones(12)
    scale[3::4] = SOFT_TORSION_SCALE
    shape, c, W, f, _, maps = spatial_design(
        "sphere", kappa, model="soft", torsion=SOFT_GAMMA, scale=scale
    )
    assert c.coords == ("t1", "t2", "n", "tau")
    outer = dataclasses.replace(SPATIAL_SETTINGS, soft_friction_scale=math.sqrt(2.0))
    kw = dict(n_interior=0, stiffness_ratio=kappa, torsion_scale=SOFT_TORSION_SCALE,
              check_bound=False, seed=4)
    rep = sim.verify((c, 1.1 * f, shape), W, n_stiffness=1, n_worst=2 if CI else 4,
                     settings=outer, **kw)
    assert rep.all_held, rep.summary()
    d, size = theorem1_distances(rep, maps)
    assert np.all(d <= 0.02 * size + 1e-4), (d / size).max()
    # torsion follows the model too (the coordinate the cone check needs)
    tau = c.torsion_index[:, 0]
    err = np.abs(rep.force_change[..., tau] - rep.predicted[..., tau])
    assert err.max() <= 0.1 * np.abs(rep.predicted[..., tau]).max() + 1e-5  # measured 1-6 %
    # converse at 0.8x: the reference's own worst case (corner stiffness, W vertex) fails
    f08 = 0.8 * f
    V = np.asarray(W.vertices)
    slack = ref_slack(c, f08 + np.einsum("ndr,jr->njd", maps, V)).min(-1)  # (N, m)
    n_, j = np.unravel_index(np.argmin(slack), slack.shape)
    assert slack[n_, j] < 0
    bits = np.array(list(itertools.product((1.0, kappa), repeat=12)))[n_]
    base = np.max(np.abs(f08)) / (1e-3 * 0.04)
    rep = sim.verify((c, f08, shape), None, sigmas=[bits * scale * base],
                     wrench_points=[V[j]],
                     settings=SPATIAL_SETTINGS, **kw)
    assert rep.predicted_slack[0, 0] < 0
    assert rep.slipped[0, 0] or rep.broke[0, 0], rep.summary()


@pytest.mark.slow
def test_soft_fingers_kappa_inf_bound():
    """A soft-finger design at 1.1x its kappa = inf minimal preload holds for random and
    worst-case stiffnesses, and its force changes lie among the C(12, 6) basic solutions'
    hull (the paper's bound contains every stiffness, whatever the torsional units)."""
    shape, c, W, f, _, maps = spatial_design("sphere", math.inf, model="soft",
                                             torsion=SOFT_GAMMA)
    rep = sim.verify((c, 1.1 * f, shape), W, n_stiffness=1, n_worst=2, n_interior=0,
                     stiffness_ratio=10.0, torsion_scale=SOFT_TORSION_SCALE, check_bound=False,
                     settings=SPATIAL_SETTINGS, seed=5)
    assert rep.all_held, rep.summary()
    d, size = theorem1_distances(rep, maps)
    assert np.all(d <= 0.02 * size + 1e-4), (d / size).max()


@pytest.mark.slow
def test_stiffness_frames_are_the_fingers_axes():
    """The per-coordinate stiffness lives in each contact's frame (t1, t2, n), so two tangent
    choices (``Contacts.spatial(..., tangents=...)``) are two different fingers: their bounds
    differ, and a simulated finger built along either frame produces force changes that lie in
    its own frame's bound and (for the separating case) outside the other's."""
    kappa = 10.0
    shape, cA, W, fA, vA, mapsA = spatial_design("sphere", kappa)
    P, N, FA = (np.asarray(x) for x in (cA.points, cA.normals, cA.frames))
    tB = (FA[:, :, 0] + FA[:, :, 1]) / math.sqrt(2.0)  # t1 turned 45 deg about n
    cB = rg.Contacts.spatial(P, N, mu=SPATIAL_MU, tangents=tB)
    FB = np.asarray(cB.frames)
    np.testing.assert_allclose(FB[:, :, 0], tB, atol=1e-12)
    mapsB = ref_maps(ref_gbar(cB), kappa)
    fB, vB = ref_min_preload(cB, np.asarray(W.vertices), mapsB)
    assert abs(vB - vA) > 0.05 * vA  # the minimal preloads differ (2.31 vs 2.48 N)
    # coordinates of frame X -> frame Y, block-diagonal per contact
    def change(FX, FY):
        T = np.zeros((9, 9))
        for i in range(3):
            T[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = FY[i].T @ FX[i]
        return T

    V = np.asarray(W.vertices)
    corners = np.array(list(itertools.product((1.0, kappa), repeat=9)))[:-1]
    for c, f, maps, other, T in (
        (cA, fA, mapsA, mapsB, change(FA, FB)),
        (cB, fB, mapsB, mapsA, change(FB, FA)),
    ):
        # the case (corner, vertex) whose model force change lies farthest outside the other
        # frame's bound (a search over the model, no simulation)
        best = (-1.0, None, None)
        for j in range(0, 64, 7):
            other_pts = other @ V[j]
            for n_ in range(0, len(corners), 16):
                df = maps[n_] @ V[j]
                dd = ref_hull_distance(other_pts, T @ df)
                if dd > best[0]:
                    best = (dd, n_, j)
        dist_model, n_, j = best
        assert dist_model > 0.01  # [N]; the bound's size is ~1.5 N
        base = 1.1 * np.max(np.abs(f)) / (1e-3 * 0.04)
        rep = sim.verify((c, 1.1 * f, shape), None, sigmas=[corners[n_] * base],
                         wrench_points=[V[j]], stiffness_ratio=kappa, check_bound=False,
                         settings=SPATIAL_SETTINGS)
        assert rep.all_held
        df = rep.force_change[0, 0]
        # the finger's axes are the contact frame's: the simulated change is in its own bound,
        # and as far outside the other frame's bound as the model says
        assert ref_hull_distance(maps @ V[j], df) <= 1e-3 * dist_model + 1e-5
        assert ref_hull_distance(other @ V[j], T @ df) >= 0.9 * dist_model
