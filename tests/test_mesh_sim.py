"""Physics on triangle meshes (robustgrasp.sim with shapes.Mesh objects).

A convex mesh is one MuJoCo mesh geom of its own vertices; a non-convex one is a CoACD
decomposition with an exact contact pad at each contact. References are independent of the
library's bound and preload code: the grasp matrix, bound maps, minimal preloads (HiGHS LPs) and
hull distances of ``tests/test_sim.py``'s spatial reference; trimesh's mass properties;
MuJoCo's own primitives (an analytic box) for the same grasp; the part's geometry written here.
Heavy tests are ``slow`` and ``sim``; with CI=true they run their cheapest form.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
trimesh = pytest.importorskip("trimesh")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import robustgrasp as rg  # noqa: E402
from robustgrasp import shapes, sim  # noqa: E402

# the spatial reference of the analytic-shape physics tests (nothing there calls the library's
# bound or preload code), and the test meshes of the mesh tests
from test_mesh import _tm, l_bracket  # noqa: E402
from test_sim import (  # noqa: E402
    SPATIAL_DESIGNS,
    SPATIAL_MU,
    SPATIAL_SETTINGS,
    SPATIAL_W_HALF,
    ref_gbar,
    ref_maps,
    ref_min_preload,
    ref_slack,
    theorem1_distances,
)

pytestmark = pytest.mark.sim
CI = os.environ.get("CI", "").lower() == "true"
KAPPA = 10.0
W = rg.WrenchSet.box(-SPATIAL_W_HALF, SPATIAL_W_HALF)  # |f_i| <= 1 N, |tau_i| <= 0.02 N m


# ------------------------------------------------------------------------------ the designs
def _face_contacts(m, directions):
    """Contacts at the centroids of the faces whose inward normals are closest to -directions
    (the finger pushes along -d from the side d): exact points on faces, exact face normals."""
    cen = m.vertices[m.faces].mean(1)
    nin = m.face_normals
    d = np.asarray(directions, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    fid = [int(np.argmax(-nin @ x)) for x in d]
    return cen[fid], nin[fid]


def _on_faces(m, P, N):
    """Each point (file frame minus the origin) moved onto the plane of the nearest face with
    inward normal n (float32 meshes: the planes are not at the round numbers)."""
    out = np.array(P, float)
    V, F, nin = m.vertices, m.faces, m.face_normals
    for i, (p, n) in enumerate(zip(P, N)):
        ok = np.flatnonzero(np.linalg.norm(nin - n, axis=1) < 1e-9)
        a = V[F[ok, 0]]
        j = ok[np.argmin(np.abs((a - p) @ n))]
        out[i] = p - ((p - V[F[j, 0]]) @ n) * n
    return out


def _icosphere():
    m = shapes.Mesh.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.04))
    sph = shapes.Sphere(0.04)
    P, _ = jax.vmap(sph.boundary)(jnp.asarray(SPATIAL_DESIGNS["sphere"][1]))
    return m, _face_contacts(m, np.asarray(P))


def _box():
    # the analytic Box design of the spatial tests, on its mesh (same faces, same contacts)
    m = shapes.Mesh.from_trimesh(trimesh.creation.box([0.08, 0.06, 0.04]))
    box = shapes.Box(np.array([0.04, 0.03, 0.02]))
    P, N = jax.vmap(box.boundary)(jnp.asarray(SPATIAL_DESIGNS["box"][1]))
    return m, (np.asarray(P), np.asarray(N))


def _hull():
    m = shapes.Mesh.from_trimesh(_tm("hull"), origin="com")
    return m, _face_contacts(m, [[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0]])


def _lbracket():
    # non-convex: two locators under the base, one on the back of the upright, a clamp on the
    # top of the base; 4 mm from every edge (> the 3 mm fingers: no finger touches a 2nd wall)
    m = shapes.Mesh(*l_bracket(), origin="com", margin=0.004)
    off = m.geometry.origin_offset
    P = np.array([[0.08, 0.03, 0.0], [0.02, 0.01, 0.0], [0.0, 0.02, 0.05], [0.05, 0.02, 0.01]])
    N = np.array([[0, 0, 1.0], [0, 0, 1.0], [1.0, 0, 0], [0, 0, -1.0]])
    return m, (P - off, N)


def _union():
    # non-convex, from a boolean union (manifold3d, float32 vertices): a T of two boxes
    m = shapes.Mesh.from_trimesh(_tm("union"), origin="com")
    off = m.geometry.origin_offset
    P = np.array([[-0.04, 0.01, -0.005], [0.04, -0.01, -0.005], [0.02, 0.0, 0.005],
                  [0.025, 0.005, 0.04]])
    P[2, 0] = 0.0  # on the top of the base, 15 mm from the upright
    N = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0], [-1.0, 0, 0]])
    return m, (_on_faces(m, P - off, N), N)


MESH_DESIGNS = {"icosphere": _icosphere, "box": _box, "hull": _hull, "lbracket": _lbracket,
                "union": _union}
_DESIGNS = {}


def mesh_design(name, kappa=KAPPA):
    """(mesh, contacts, f_min (D,), f_min value, bound maps) at stiffness ratio kappa; the
    preload from the reference LP (corner stiffness solutions, HiGHS)."""
    key = (name, kappa)
    if key not in _DESIGNS:
        m, (P, N) = MESH_DESIGNS[name]()
        c = m.contacts(m.params_at(P, N), SPATIAL_MU)
        np.testing.assert_allclose(np.asarray(c.points), P, atol=1e-12)
        np.testing.assert_allclose(np.asarray(c.normals), N, atol=1e-9)
        maps = ref_maps(ref_gbar(c), kappa)
        f, val = ref_min_preload(c, np.asarray(W.vertices), maps)
        _DESIGNS[key] = (m, c, f, val, maps)
    return _DESIGNS[key]


# --------------------------------------------------------------------------- cheap checks
def test_shape_from_dict_reads_a_mesh_file(tmp_path):
    V, F = l_bracket()
    path = tmp_path / "bracket_mm.stl"
    trimesh.Trimesh(V * 1000.0, F, process=False).export(path)
    m = shapes.Mesh.from_file(path, units="mm", origin="com", margin=0.002)
    got = sim.shape_from_dict(json.loads(json.dumps(m.to_dict())))
    assert isinstance(got, shapes.Mesh) and got.margin == 0.002
    assert got.geometry.digest == m.geometry.digest


def test_mass_properties_against_trimesh():
    for name in ("lbracket", "hull", "union"):
        tm = _tm(name)
        vol, com, inertia = sim.mesh_mass_properties(tm.vertices, tm.faces)
        assert vol == pytest.approx(tm.volume, rel=1e-9)
        np.testing.assert_allclose(com, tm.center_mass, atol=1e-12)
        # trimesh: inertia at density 1 about the centre of mass
        np.testing.assert_allclose(inertia, tm.moment_inertia, rtol=1e-7,
                                   atol=1e-9 * np.abs(tm.moment_inertia).max())


def _compiled(m, c, f, settings=sim.SimSettings()):
    model, layout = sim.build_model(sim.Scene(c, f, m), np.full(c.n_coords, 1e5),
                                    settings=settings)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, layout


def _faces_containing(m, p, tol=1e-12):
    """Faces whose closed triangle contains the point p (brute force, barycentric)."""
    out = []
    for f, (a, b, c) in enumerate(m.vertices[m.faces]):
        M = np.c_[b - a, c - a]
        x, *_ = np.linalg.lstsq(M, p - a, rcond=None)
        if np.linalg.norm(M @ x - (p - a)) < tol and x.min() > -tol and x.sum() < 1 + tol:
            out.append(f)
    return out


def test_convex_mesh_scene_is_the_mesh_with_its_inertia():
    """A convex mesh is one geom whose vertices (in the world, after MuJoCo's recentring) are
    the mesh's; the object body's mass frame is the mesh's centre of mass and inertia tensor."""
    m, c, f, _, _ = mesh_design("hull")
    model, data, _ = _compiled(m, c, f)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object")
    mid = model.geom_dataid[g]
    a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    local = model.mesh_vert[a : a + n].astype(float)
    world = data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T
    # MuJoCo stores mesh vertices in float32: ~1e-7 of the size
    d = np.linalg.norm(world[:, None] - m.vertices[None], axis=-1)
    assert d.min(axis=1).max() < 1e-8 and d.min(axis=0).max() < 1e-8
    # every finger collides with the mesh geom
    assert model.npair == c.k
    assert all(g in (model.pair_geom1[j], model.pair_geom2[j]) for j in range(model.npair))
    # inertial frame: trimesh's centre of mass and inertia (any mass: compare per unit mass)
    tm = trimesh.Trimesh(m.vertices, m.faces)
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    np.testing.assert_allclose(data.xipos[b], tm.center_mass, atol=1e-12)
    R = data.ximat[b].reshape(3, 3)
    I_world = R @ np.diag(model.body_inertia[b]) @ R.T / model.body_mass[b]
    np.testing.assert_allclose(I_world, tm.moment_inertia / tm.volume, rtol=1e-6,
                               atol=1e-9 * np.abs(tm.moment_inertia / tm.volume).max())
    # a stated density sets the mass
    model2, _, _ = _compiled(m, c, f, sim.SimSettings(object_density=2700.0))
    assert model2.body_mass[b] == pytest.approx(2700.0 * tm.volume, rel=1e-9)


def test_nonconvex_mesh_scene_pads_are_the_contact_faces():
    """Non-convex: CoACD pieces (not collided with the fingers) and one box pad per contact
    whose outer face lies in the contact's face plane, centred at the contact point, outward
    normal -n; each finger collides with its own pad only."""
    m, c, f, _, _ = mesh_design("lbracket")
    model, data, layout = _compiled(m, c, f)
    P, N = np.asarray(c.points), np.asarray(c.normals)
    pieces = [i for i in range(model.ngeom) if model.geom(i).name.startswith("object_piece")]
    assert len(pieces) >= 2
    assert np.all(model.geom_contype[pieces] == 0) and np.all(model.geom_conaffinity[pieces] == 0)
    for i in range(c.k):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"object_pad{i}")
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        R = data.geom_xmat[g].reshape(3, 3)
        half = model.geom_size[g]
        face_center = data.geom_xpos[g] - half[2] * R[:, 2]
        np.testing.assert_allclose(face_center, P[i], atol=1e-14)
        np.testing.assert_allclose(R[:, 2], N[i], atol=1e-14)  # local +z points inward
        # the pad's face lies on the part: its centre is inside a mesh face with normal n
        assert any(np.allclose(-np.cross(b - a, cc - a) / np.linalg.norm(np.cross(b - a, cc - a)),
                               N[i], atol=1e-12)
                   for a, b, cc in (m.vertices[m.faces[f]] for f in _faces_containing(m, P[i])))
        fg = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"finger{i}")
        pair = [j for j in range(model.npair) if fg in (model.pair_geom1[j], model.pair_geom2[j])]
        assert len(pair) == 1
        assert g in (model.pair_geom1[pair[0]], model.pair_geom2[pair[0]])
    # the pieces cover the part (CoACD is approximate: volume within 1 %)
    vol = sum(sim.mesh_mass_properties(V, F)[0] for V, F in sim.convex_pieces(m))
    assert vol == pytest.approx(m.volume, rel=1e-2)


def test_convex_pieces_are_cached(monkeypatch):
    """CoACD runs once per mesh (digest) and options: a second scene does not decompose."""
    coacd = pytest.importorskip("coacd")
    calls = []
    real = coacd.run_coacd

    def counting(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(coacd, "run_coacd", counting)
    m = shapes.Mesh(*l_bracket(), origin="com", margin=0.004)
    p1 = sim.convex_pieces(m, threshold=0.07)
    p2 = sim.convex_pieces(m.region(normal=(0, 0, 1)), threshold=0.07)  # same geometry
    assert p1 is p2 and len(calls) == 1
    sim.convex_pieces(m, threshold=0.08)
    assert len(calls) == 2
    # a convex mesh is its own piece, without CoACD
    hull = shapes.Mesh.from_trimesh(_tm("hull"))
    (V, F), = sim.convex_pieces(hull)
    np.testing.assert_array_equal(V, hull.vertices)
    assert len(calls) == 2
    with pytest.raises(ValueError, match="threshold"):
        sim.convex_pieces(m, threshold=0.0)


def test_mesh_contact_errors():
    """Defined errors: a finger that would also press on another wall (1 mm from a concave
    edge), a point off the surface, a normal that is not its face's, a convex-only mode on a
    non-convex part."""
    m, c, f, _, _ = mesh_design("lbracket")
    P, N = np.asarray(c.points), np.asarray(c.normals)
    off = m.geometry.origin_offset
    sig = np.full(c.n_coords, 1e5)

    def scene(P2, N2, mesh=m):
        return sim.Scene(rg.Contacts.spatial(P2, N2, mu=SPATIAL_MU), f, mesh)

    P2 = P.copy()
    P2[3] = np.array([0.011, 0.02, 0.01]) - off  # clamp 1 mm from the inner corner
    with pytest.raises(ValueError, match="finger 3 .* another wall"):
        sim.build_mjcf(scene(P2, N), sig)
    P2 = P.copy()
    P2[0, 2] -= 1e-4
    with pytest.raises(ValueError, match="point 0 .* from the mesh surface"):
        sim.build_mjcf(scene(P2, N), sig)
    N2 = N.copy()
    N2[2] = [math.cos(1e-3), 0.0, math.sin(1e-3)]
    with pytest.raises(ValueError, match="normal 2 .* inward normal"):
        sim.build_mjcf(scene(P, N2), sig)
    with pytest.raises(ValueError, match="mesh_collision='convex' needs a convex mesh"):
        sim.build_mjcf(sim.Scene(c, f, m), sig, settings=sim.SimSettings(mesh_collision="convex"))
    with pytest.raises(ValueError, match="mesh_collision must be"):
        sim.build_mjcf(sim.Scene(c, f, m), sig, settings=sim.SimSettings(mesh_collision="hull"))


@pytest.mark.parametrize("name", ["hull", "lbracket"])
def test_mesh_grasp_settles_on_its_preload(name):
    """No load: the settled spring forces are the preload (both scene kinds)."""
    m, c, f, _, _ = mesh_design(name)
    rep = sim.verify((c, 1.1 * f, m), None, wrench_points=np.zeros((1, 6)), n_stiffness=1,
                     n_worst=0, stiffness_ratio=KAPPA, check_bound=False,
                     settings=SPATIAL_SETTINGS)
    assert rep.all_held
    np.testing.assert_allclose(rep.preload_forces[0, 0], 1.1 * f, atol=1e-4 * np.abs(f).max())
    np.testing.assert_allclose(rep.forces[0, 0], 1.1 * f, atol=1e-4 * np.abs(f).max())


# ------------------------------------------------------------------------------- physics
HOLD_CASES = ["icosphere", "lbracket"] if CI else list(MESH_DESIGNS)


@pytest.mark.slow
@pytest.mark.parametrize("name", HOLD_CASES)
def test_mesh_lemma51_holds_and_theorem1(name):
    """A mesh design at 1.1x its minimal robust preload (reference LP, kappa = 10) holds for
    every stiffness draw -- random ones and the box's worst corners -- and every vertex of W,
    and its steady force changes lie in the bound's hull (Theorem 1: 2 % of the bound's size +
    1e-4 N, as for the analytic shapes). Slip and force release of the held cases stay two
    decades below the slip criterion (measured on these designs: slip <= 3e-10 m against
    1e-5 m; released force <= 6e-3 of the 1 % criterion)."""
    m, c, f, _, maps = mesh_design(name)
    assert rg.certify(c, 1.1 * f, W, stiffness_ratio=KAPPA).robust
    rep = sim.verify((c, 1.1 * f, m), W, n_stiffness=1 if CI else 2, n_worst=2 if CI else 4,
                     n_interior=0, stiffness_ratio=KAPPA, settings=SPATIAL_SETTINGS,
                     check_bound=CI, seed=1)
    assert np.all(rep.quasi_rigid_ratio <= 1.001e-3)
    assert np.sum(rep.sigma_kind == "worst") >= 2
    assert rep.all_held, rep.summary()
    d, size = theorem1_distances(rep, maps)
    assert np.all(d <= 0.02 * size + 1e-4), (d / size).max()
    if CI:  # the report's own check agrees
        assert np.all(rep.in_bound)
    f_ref = 1.1 * float(np.max(f[c.normal_index]))
    s = rep.settings
    assert rep.slip.max() <= 1e-2 * s.slip_tol
    assert rep.released_force.max() <= 1e-1 * s.slip_force_rtol * f_ref


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lbracket"] if CI else list(MESH_DESIGNS))
def test_mesh_converse_witness_slips_or_breaks(name):
    """At 0.8x the minimal preload, ``rg.certify``'s witness (w, sigma) replayed on the mesh
    slips or breaks, far beyond the criteria (released force >= 10x the 1 % criterion, or a
    normal force below the break threshold); outside CI the worst corners fail too, with
    physics and the quasi-rigid model agreeing case by case."""
    m, c, f, _, _ = mesh_design(name)
    f08 = 0.8 * f
    cert = rg.certify(c, f08, W, stiffness_ratio=KAPPA)
    assert not cert.robust
    sig = np.asarray(cert.witness_sigma, float)
    L = float(np.max(np.linalg.norm(np.asarray(c.points), axis=1)))
    base = np.max(np.abs(f08)) / (1e-3 * L)
    rep = sim.verify((c, f08, m), None, sigmas=[sig / sig.min() * base],
                     wrench_points=[cert.witness_w], stiffness_ratio=KAPPA,
                     check_bound=False,
                     settings=SPATIAL_SETTINGS)
    G = ref_gbar(c)
    S = sig[:, None] * G.T
    df = -S @ np.linalg.solve(G @ S, cert.witness_w)
    assert ref_slack(c, f08 + df).min() < 0  # the model's verdict, independently
    assert rep.slipped[0, 0] or rep.broke[0, 0], rep.summary()
    f_ref = float(np.max(f08[c.normal_index]))
    s = rep.settings
    assert (rep.released_force.max() >= 10 * s.slip_force_rtol * f_ref
            or rep.min_normal.min() < s.break_tol)
    if not CI:
        rep = sim.verify((c, f08, m), W, n_stiffness=2, n_worst=2, n_interior=0,
                         stiffness_ratio=KAPPA, check_bound=False, seed=2)
        assert not rep.held[rep.sigma_kind == "worst"].all()
        agree = rep.agreement(margin=0.01 * f_ref)
        assert agree["fail/held"] == 0 and agree["hold/failed"] == 0, agree


@pytest.mark.slow
def test_mesh_scenes_agree_with_mujoco_primitives():
    """The analytic Box design simulated three ways -- MuJoCo's box primitive, the box mesh as
    one convex mesh geom, the box mesh with contact pads -- gives the same labels and the same
    steady forces (to 1e-3 of the bound's size) under the same stiffnesses and wrenches."""
    m, c, f, _, _ = mesh_design("box")
    box = shapes.Box(np.array([0.04, 0.03, 0.02]))
    ca = box.contacts(jnp.asarray(SPATIAL_DESIGNS["box"][1]), SPATIAL_MU)
    np.testing.assert_allclose(np.asarray(ca.frames), np.asarray(c.frames), atol=1e-15)
    V = np.asarray(W.vertices)[:: 8 if CI else 2]
    L = float(np.max(np.linalg.norm(np.asarray(c.points), axis=1)))
    sig = 1.1 * np.max(np.abs(f)) / (1e-3 * L) * sim.worst_stiffness(c, 1.1 * f, V, KAPPA, n=2)
    kw = dict(wrench_points=V, sigmas=sig, stiffness_ratio=KAPPA, check_bound=False)
    runs = {
        "primitive": sim.verify((ca, 1.1 * f, box), None, **kw),
        "convex": sim.verify((c, 1.1 * f, m), None, **kw),
        "pads": sim.verify((c, 1.1 * f, m), None,
                           settings=sim.SimSettings(mesh_collision="pads"), **kw),
    }
    ref = runs["primitive"]
    assert ref.all_held
    size = np.abs(ref.predicted).max()
    for name, rep in runs.items():
        np.testing.assert_array_equal(rep.status, ref.status, err_msg=name)
        err = np.abs(rep.force_change - ref.force_change).max()
        assert err <= 1e-3 * size, (name, err / size)  # measured 3.7e-4


@pytest.mark.slow
def test_cli_synthesize_then_verify_on_a_mesh(tmp_path, capsys):
    """``robustgrasp synthesize --mesh part.stl --kappa 10 --json out.json`` then
    ``robustgrasp verify out.json``: the mesh design round-trips through JSON (its file, units,
    origin and margin) and holds in physics (exit code 0)."""
    from robustgrasp.cli import main

    V, F = l_bracket()
    stl = tmp_path / "bracket_mm.stl"
    trimesh.Trimesh(V * 1000.0, F, process=False).export(stl)
    loads = tmp_path / "loads.json"
    Wv = np.asarray(rg.WrenchSet.box(-SPATIAL_W_HALF, SPATIAL_W_HALF).vertices)[::8]
    loads.write_text(json.dumps(Wv.tolist()))
    out = tmp_path / "design.json"
    code = main(["synthesize", "--mesh", str(stl), "--units", "mm", "--origin", "com",
                 "--margin", "0.004", "--vertices", str(loads), "-k", "4", "--mu", "0.8",
                 "--kappa", "10", "--samples", "64", "--iters", "2", "--steps", "3",
                 "--starts", "2", "--no-progress", "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    d = json.loads(out.read_text())
    assert d["shape"]["type"] == "Mesh" and d["stiffness_ratio"] == 10
    code = main(["verify", str(out), "--n-stiffness", "1", "--n-worst", "2", "--n-interior",
                 "0", "--no-progress", "--backend", "mujoco", "--finger-radius", "0.0025"])
    text = capsys.readouterr().out
    assert code == 0, text
    n = len(Wv) * 3
    assert f"{n}/{n} cases held" in text


def test_density_changes_the_mass_only():
    """``object_density`` sets the part's mass (volume x density); the centre of mass and the
    inertia per unit mass stay the mesh's."""
    m, c, f, _, _ = mesh_design("lbracket")
    mA, _, _ = _compiled(m, c, f)
    mB, _, _ = _compiled(m, c, f, sim.SimSettings(object_density=2700.0))
    b = mujoco.mj_name2id(mA, mujoco.mjtObj.mjOBJ_BODY, "object")
    assert mB.body_mass[b] == pytest.approx(2700.0 * m.volume, rel=1e-12)
    np.testing.assert_allclose(mA.body_ipos[b], mB.body_ipos[b], atol=1e-15)
    np.testing.assert_allclose(mA.body_inertia[b] / mA.body_mass[b],
                               mB.body_inertia[b] / mB.body_mass[b], rtol=1e-9)
