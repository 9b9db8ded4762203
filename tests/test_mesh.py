"""Triangle meshes (shapes.Mesh): checks, frame, parametrisation, regions, margins, synthesis.

References are independent of the code under test: trimesh's face normals, areas, volumes and
file readers; a generalised winding number (solid angles, written here) for inside / outside;
closed-form areas of boxes and L-brackets; brute-force distances to sharp edges found from
trimesh's face adjacency; finite differences; the analytic ``shapes.Sphere``; and
``rg.min_preload`` on contacts built here from the points and trimesh's normals.

The default run keeps the geometry checks (each a few seconds). The cases that compile a search, a
preload or a 10^5-face mesh (about 5 minutes together on a shared 2-core machine) are ``slow``:
``make test-slow`` and CI (``pytest -m slow`` under ``CI=true``) run them in the form below, which
already uses the smallest budgets that still exercise every assertion (128 samples, 2 iterations,
5 Adam steps), so CI checks exactly what the default run used to.
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

import robustgrasp as rg  # noqa: E402
from robustgrasp import shapes  # noqa: E402

# ------------------------------------------------------------------------------------ objects


def extrude(profile, depth, fan):
    """Prism of a simple polygon (x, z) along y in [0, depth]; caps fanned from vertex ``fan``
    (which must see every other vertex). Outward-oriented, exact float64 coordinates."""
    P = np.asarray(profile, float)
    n = len(P)
    V = np.concatenate([np.c_[P[:, 0], np.zeros(n), P[:, 1]],
                        np.c_[P[:, 0], np.full(n, depth), P[:, 1]]])
    F = []
    for i in range(n):
        j = (i + 1) % n
        F += [[i, n + j, j], [i, n + i, n + j]]
    for i in range(n):
        j = (i + 1) % n
        if fan not in (i, j):
            F += [[fan, i, j], [n + fan, n + j, n + i]]
    return V, np.array(F)


# an L-bracket: base 100 x 40 x 10 mm, upright 10 x 40 x 60 mm (in metres)
L_PROFILE = [(0, 0), (0.1, 0), (0.1, 0.01), (0.01, 0.01), (0.01, 0.06), (0, 0.06)]
L_VOLUME = 0.1 * 0.01 * 0.04 + 0.01 * 0.05 * 0.04


def l_bracket():
    return extrude(L_PROFILE, 0.04, 3)


def _tm(name):
    rng = np.random.default_rng(3)
    if name == "icosphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    if name == "box":
        m = trimesh.creation.box([0.08, 0.05, 0.03])
        m.apply_translation([0.01, -0.02, 0.005])
        return m
    if name == "capsule":
        return trimesh.creation.capsule(height=0.06, radius=0.02)
    if name == "cylinder":
        return trimesh.creation.cylinder(radius=0.03, height=0.05, sections=24)
    if name == "hull":
        return trimesh.convex.convex_hull(rng.normal(size=(40, 3)) * [0.05, 0.03, 0.02])
    if name == "union":  # non-convex: a T of two boxes (manifold3d boolean; float32 vertices)
        a = trimesh.creation.box([0.1, 0.04, 0.01])
        b = trimesh.creation.box([0.01, 0.04, 0.06])
        b.apply_translation([0.02, 0.0, 0.025])
        return trimesh.boolean.union([a, b])
    if name == "lbracket":
        return trimesh.Trimesh(*l_bracket(), process=False)
    raise KeyError(name)


W8 = np.array([[1.0, 0.2, -0.5, 0.01, 0.0, 0.005], [-0.3, 1.0, 0.4, 0.0, 0.01, -0.01],
               [0.2, -0.4, 1.0, -0.01, 0.005, 0.0], [0.5, 0.5, 0.5, 0.01, -0.01, 0.01]])
W8 = np.concatenate([W8, -W8])
NAMES = ["icosphere", "box", "capsule", "cylinder", "hull", "union", "lbracket"]
_CACHE = {}


def mesh(name, **kw):
    key = (name, tuple(sorted(kw.items())))
    if key not in _CACHE:
        _CACHE[key] = shapes.Mesh.from_trimesh(_tm(name), **kw)
    return _CACHE[key]


def winding_number(points, V, F):
    """Generalised winding number of points (m, 3) for the outward-oriented surface (V, F)."""
    A, B, C = (V[F[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(X, axis=-1) for X in (A, B, C))
    det = np.einsum("mfi,mfi->mf", A, np.cross(B, C))
    den = (la * lb * lc + np.einsum("mfi,mfi->mf", A, B) * lc
           + np.einsum("mfi,mfi->mf", A, C) * lb + np.einsum("mfi,mfi->mf", B, C) * la)
    return (2 * np.arctan2(det, den)).sum(axis=1) / (4 * np.pi)


@jax.jit
def _boundary_batch(m, u):
    return jax.vmap(m.boundary)(u)


def _eval(m, u):
    p, n = _boundary_batch(m, jnp.asarray(u))
    return np.asarray(p), np.asarray(n)


# ------------------------------------------------------------------------- geometry and frame


def test_box_frame_units_and_mass_properties(tmp_path):
    tm = _tm("box")  # 80 x 50 x 30 mm centred at (10, -20, 5) mm
    c = np.array([0.01, -0.02, 0.005])
    m_file = shapes.Mesh.from_trimesh(tm)
    m_com = shapes.Mesh.from_trimesh(tm, origin="com")
    m_cen = shapes.Mesh.from_trimesh(tm, origin="centroid")
    m_pt = shapes.Mesh.from_trimesh(tm, origin=[0.0, 0.0, 0.1])
    np.testing.assert_allclose(m_file.volume, 0.08 * 0.05 * 0.03, rtol=1e-12)
    np.testing.assert_allclose(m_file.area, 2 * (0.08 * 0.05 + 0.08 * 0.03 + 0.05 * 0.03),
                               rtol=1e-12)
    np.testing.assert_allclose(m_file.center_of_mass, c, atol=1e-15)
    for m in (m_com, m_cen):
        np.testing.assert_allclose(m.vertices, tm.vertices - c, atol=1e-15)
        np.testing.assert_allclose(m.geometry.origin_offset, c, atol=1e-15)
    np.testing.assert_allclose(m_pt.vertices, tm.vertices - [0, 0, 0.1], atol=1e-15)
    # the torque origin is printed
    assert "origin='com' at (0.01, -0.02, 0.005) m" in repr(m_com)
    assert "torque origin: 'com'" in m_com.summary()
    # a millimetre file gives the same object in metres
    path = tmp_path / "box_mm.stl"
    tm_mm = tm.copy()
    tm_mm.apply_scale(1000.0)
    tm_mm.export(path)
    m_mm = shapes.Mesh.from_file(path, units="mm", origin="com")
    np.testing.assert_allclose(m_mm.volume, m_com.volume, rtol=1e-6)  # STL stores float32
    np.testing.assert_allclose(np.sort(m_mm.vertices, 0), np.sort(m_com.vertices, 0), atol=1e-7)
    assert m_mm.is_convex and m_mm.to_dict()["units"] == "mm"
    again = shapes.Mesh.from_dict(json.loads(json.dumps(m_mm.to_dict())))
    np.testing.assert_allclose(again.vertices, m_mm.vertices)


@pytest.mark.parametrize("ext", ["stl", "obj", "ply"])
def test_file_formats(tmp_path, ext):
    tm = _tm("lbracket")
    path = tmp_path / f"part.{ext}"
    tm.export(path)
    m = shapes.Mesh.from_file(path)
    np.testing.assert_allclose(m.volume, L_VOLUME, rtol=1e-6)
    assert not m.is_convex and len(m.faces) == len(tm.faces)
    assert m.geometry.n_facets == 8  # 6 sides + 2 caps


def test_convexity_flags():
    expected = dict(icosphere=True, box=True, capsule=True, cylinder=True, hull=True,
                    union=False, lbracket=False)
    for name, convex in expected.items():
        assert mesh(name).is_convex is convex, name


# --------------------------------------------------------------- parametrisation: points, normals


@pytest.mark.parametrize("name", NAMES)
def test_points_on_faces_and_normals_inward(name, key):
    m = mesh(name)
    tm = _tm(name)
    u = np.asarray(jax.random.uniform(key, (300, 2)))
    p, n = _eval(m, u)
    f = m.face_of(u)
    # the same faces as the file (from_trimesh keeps the order when nothing is repaired)
    V, F = m.vertices, m.faces
    A, B, C = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
    # the point lies in its face: barycentric coordinates in [0, 1], on the plane
    M = np.stack([B - A, C - A], axis=-1)
    bc, res, *_ = zip(*[np.linalg.lstsq(M[i], p[i] - A[i], rcond=None) for i in range(len(p))])
    bc = np.array(bc)
    assert bc.min() >= -1e-9 and (bc.sum(1)).max() <= 1 + 1e-9
    recon = A + np.einsum("ijk,ik->ij", M, bc)
    np.testing.assert_allclose(recon, p, atol=1e-12)
    # the normal is minus trimesh's outward face normal
    ref = -np.asarray(tm.face_normals)[f]
    np.testing.assert_allclose(n, ref, atol=1e-6)  # manifold3d output is float32
    # inward: just along n the point is inside, just against it outside
    h = 1e-5 * m.geometry.size
    w_in = winding_number(p[:60] + h * n[:60], V, F)
    w_out = winding_number(p[:60] - h * n[:60], V, F)
    np.testing.assert_allclose(w_in, 1.0, atol=1e-6)
    np.testing.assert_allclose(w_out, 0.0, atol=1e-6)


def test_sampling_is_area_uniform(key):
    # facet frequencies of uniform u against the facets' areas (trimesh's face areas)
    for name in ("box", "lbracket", "union"):
        m = mesh(name)
        tm = _tm(name)
        n = 40000
        u = m.random_params(key, n)
        f = m.face_of(u)
        lab = m.facets
        freq = np.bincount(lab[f], minlength=m.geometry.n_facets) / n
        area = np.bincount(lab, np.asarray(tm.area_faces), m.geometry.n_facets) / tm.area
        sd = np.sqrt(area * (1 - area) / n)
        assert np.all(np.abs(freq - area) <= 5 * sd + 1e-12), name
    # inside one triangle: uniform, so the mean is the centroid and the second moments are
    # those of a uniform triangle: E[(x - c)(x - c)^T] = (sum_i (v_i - c)(v_i - c)^T) / 12
    tri = np.array([[0.0, 0.0, 0.0], [0.09, 0.01, 0.0], [0.02, 0.05, 0.0]])
    tet = np.concatenate([tri, [[0.03, 0.02, -0.04]]])
    hull = trimesh.convex.convex_hull(tet)
    m = shapes.Mesh.from_trimesh(hull)
    sel = np.where(np.abs(np.abs(m.face_normals[:, 2]) - 1.0) < 1e-12)[0]
    r = m.region(faces=sel)
    p, _ = _eval(r, r.random_params(key, 60000))
    c = tri.mean(0)
    np.testing.assert_allclose(p.mean(0), c, atol=3e-4)
    cov_ref = sum(np.outer(v - c, v - c) for v in tri) / 12
    np.testing.assert_allclose(np.cov(p.T), cov_ref, atol=3e-5)


@pytest.mark.slow
def test_params_at_inverts_boundary(key):
    for name in ("icosphere", "lbracket", "union"):
        m = mesh(name)
        p, n = _eval(m, m.random_params(key, 200))
        u = m.params_at(p)
        p2, n2 = _eval(m, u)
        np.testing.assert_allclose(p2, p, atol=1e-12)
        np.testing.assert_allclose(n2, n, atol=1e-12)
    # face centroids computed here, with trimesh's normals
    tm = _tm("lbracket")
    m = mesh("lbracket")
    cen = np.asarray(tm.triangles_center)
    u = m.params_at(cen)
    p, n = _eval(m, u)
    np.testing.assert_allclose(p, cen, atol=1e-13)
    np.testing.assert_allclose(n, -np.asarray(tm.face_normals), atol=1e-12)
    # a point on an edge: the normal hint chooses the face
    edge_pt = np.array([[0.05, 0.0, 0.0]])  # on the base's bottom / front edge
    for hint in ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]):
        _, nn = _eval(m, m.params_at(edge_pt, normals=[hint]))
        np.testing.assert_allclose(nn[0], hint, atol=1e-12)
    with pytest.raises(ValueError, match="from the contact surface"):
        m.params_at([[0.05, 0.02, 0.005]])  # inside the part


@pytest.mark.slow
def test_gradients_match_finite_differences_and_are_nan_free(key):
    m = mesh("icosphere")
    # interior points of cells: a, b away from 0, 1 and from the diagonal
    rng = np.random.default_rng(1)
    u = m.params_at(_eval(m, m.random_params(key, 40))[0])
    jac = jax.jit(jax.vmap(jax.jacfwd(lambda x: m.boundary(x)[0])))
    J = np.asarray(jac(jnp.asarray(u)))
    h = 1e-8
    fd = np.stack([(_eval(m, u + h * e)[0] - _eval(m, u - h * e)[0]) / (2 * h)
                   for e in np.eye(2)], axis=-1)
    # FD crosses a cell side or the diagonal for a few points: compare where it did not
    same = np.all([m.face_of(u + s * h * e) == m.face_of(u) for e in np.eye(2)
                   for s in (-1, 1)], axis=0)
    assert same.mean() > 0.8
    np.testing.assert_allclose(J[same], fd[same], rtol=1e-5, atol=1e-7)  # p ~ 0.05 m
    # the Jacobian is tangent to the face (the point moves within it)
    _, n = _eval(m, u)
    assert np.abs(np.einsum("kij,ki->kj", J, n)).max() < 1e-12
    # special parameters: cell corners, sides, the diagonal, the square's edges: finite grads
    special = np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5], [0.0, 0.7], [0.3, 1.0],
                        [-0.2, 1.3], [float(m._tri_lo[5]), float(m._row_lo[1])]])
    special = np.concatenate([special, rng.uniform(size=(4, 2))])

    def score(x):
        c = m.contacts(x.reshape(-1, 2), mu=0.5)
        return jnp.sum(rg.grasp_matrix(c) ** 2)

    g = np.asarray(jax.jit(jax.grad(score))(jnp.asarray(special.reshape(-1))))
    assert np.all(np.isfinite(g)) and np.all(np.isfinite(np.asarray(jac(jnp.asarray(special)))))


def test_pytree_jit_and_float32(float32, key):
    m = shapes.Mesh.from_trimesh(_tm("box"))
    leaves, tree = jax.tree_util.tree_flatten(m)
    again = jax.tree_util.tree_unflatten(tree, leaves)
    assert type(again) is shapes.Mesh and again.geometry == m.geometry
    u = m.random_params(key, 50)
    assert u.dtype == jnp.float32
    p, n = jax.jit(jax.vmap(lambda x: again.boundary(x)))(u)
    assert p.dtype == jnp.float32
    h = np.array([0.04, 0.025, 0.015])
    q = np.asarray(p, np.float64) - [0.01, -0.02, 0.005]
    # every point on the box surface: |q_i| <= h_i and one coordinate at its face
    assert np.all(np.abs(q) <= h + 1e-6)
    assert np.all(np.min(np.abs(np.abs(q) - h), axis=1) < 1e-6)


@pytest.mark.slow
def test_large_mesh_loads_and_works(key):
    R, r = 0.05, 0.015
    tm = trimesh.creation.torus(R, r, major_sections=320, minor_sections=160)
    assert len(tm.faces) >= 100_000
    m = shapes.Mesh.from_trimesh(tm)
    assert m.n_triangles == len(tm.faces) and not m.is_convex
    p, n = _eval(m, m.random_params(key, 2000))
    # on the torus tube (to the facets' sag) with the normal towards the core circle
    rho = np.linalg.norm(p[:, :2], axis=1)
    core = np.c_[p[:, :2] * (R / rho)[:, None], np.zeros(len(p))]
    d = np.linalg.norm(p - core, axis=1)
    sag = R * (1 - np.cos(np.pi / 320)) + r * (1 - np.cos(np.pi / 160))
    assert np.abs(d - r).max() <= 2 * sag
    assert np.min(np.sum(n * (core - p) / d[:, None], axis=1)) > np.cos(2 * np.pi / 160)


# ------------------------------------------------------------------------------- bad input


def _tet():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return V, F


def test_validation_errors(tmp_path):
    V, F = _tet()
    m = shapes.Mesh(V, F)
    np.testing.assert_allclose(m.volume, 1 / 6)
    inv = shapes.Mesh(V, F[:, ::-1])  # inside out: turned around
    np.testing.assert_allclose(inv.face_normals, m.face_normals)
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="not watertight"):
        shapes.Mesh(box.vertices, box.faces[1:])
    with pytest.raises(ValueError, match="inconsistent winding"):
        shapes.Mesh(V, np.concatenate([F[:3], F[3:, ::-1]]))
    # ... which from_trimesh repairs
    bad = trimesh.Trimesh(V, np.concatenate([F[:3], F[3:, ::-1]]), process=False)
    np.testing.assert_allclose(shapes.Mesh.from_trimesh(bad).volume, 1 / 6)
    with pytest.raises(ValueError, match="inconsistent winding"):
        shapes.Mesh.from_trimesh(bad, repair=False)
    # two tetrahedra sharing an edge: non-manifold
    V2 = np.concatenate([V, [[1.0, 1, 1], [2, 1, 0]]])
    F2 = np.concatenate([F, [[1, 2, 4], [1, 5, 2], [1, 4, 5], [2, 5, 4]]])
    with pytest.raises(ValueError, match="non-manifold edge"):
        shapes.Mesh(V2, F2)
    with pytest.raises(ValueError, match="separate closed surfaces"):
        shapes.Mesh(np.concatenate([V, V + 3]), np.concatenate([F, F + 4]))
    with pytest.raises(ValueError, match="repeat a vertex"):
        shapes.Mesh(V, np.concatenate([F, [[0, 0, 1]]]))
    with pytest.raises(ValueError, match="zero area"):
        flat = np.concatenate([V, [[0.5, 0.5, 0.0]]])  # on edge 1-2: a zero-area sliver
        shapes.Mesh(flat, np.array([[0, 2, 4], [0, 4, 1], [1, 4, 2], [0, 1, 3], [0, 3, 2],
                                    [1, 2, 3]]))
    with pytest.raises(ValueError, match="zero volume"):
        shapes.Mesh(V * [1, 1, 1e-13], F)
    with pytest.raises(ValueError, match="vertices: must be finite"):
        shapes.Mesh(V * np.nan, F)
    with pytest.raises(ValueError, match="faces: vertex indices"):
        shapes.Mesh(V, F + 1)
    with pytest.raises(ValueError, match="units"):
        shapes.Mesh(V, F, units="furlong")
    with pytest.raises(ValueError, match="origin"):
        shapes.Mesh(V, F, origin="middle")
    with pytest.raises(ValueError, match="margin"):
        shapes.Mesh(V, F, margin=-1.0)
    with pytest.raises(ValueError, match="margin: .* leaves no contact area"):
        shapes.Mesh(V, F, margin=1.0)
    with pytest.raises(ValueError, match="path: no such file"):
        shapes.Mesh.from_file(tmp_path / "missing.stl")
    (tmp_path / "x.step").write_text("")
    with pytest.raises(ValueError, match="unsupported mesh format"):
        shapes.Mesh.from_file(tmp_path / "x.step")
    with pytest.raises(ValueError, match="u: boundary takes one parameter"):
        m.boundary(jnp.zeros((3, 2)))


# ------------------------------------------------------------------------ margins and regions


def _sharp_edges(tm, tol=1e-5):
    """Segments (s, 2, 3) of edges between non-coplanar faces (trimesh's face adjacency)."""
    sharp = np.asarray(tm.face_adjacency_angles) > tol
    return np.asarray(tm.vertices)[np.asarray(tm.face_adjacency_edges)[sharp]]


def _dist_to_segments(P, S):
    a, b = S[None, :, 0], S[None, :, 1]
    ab = b - a
    t = np.clip(np.einsum("msi,msi->ms", P[:, None] - a, ab) / np.sum(ab * ab, -1), 0, 1)
    return np.linalg.norm(P[:, None] - (a + t[..., None] * ab), axis=-1).min(1)


@pytest.mark.slow
def test_margin_keeps_contacts_off_sharp_edges(key):
    m_box = 0.004
    box = mesh("box", margin=m_box)
    ref = 2 * ((0.08 - 2 * m_box) * (0.05 - 2 * m_box) + (0.08 - 2 * m_box) * (0.03 - 2 * m_box)
               + (0.05 - 2 * m_box) * (0.03 - 2 * m_box))
    np.testing.assert_allclose(box.contact_area, ref, rtol=1e-12)  # convex facets: exact
    for name, mg in (("box", m_box), ("lbracket", 0.003), ("cylinder", 0.002)):
        m = mesh(name, margin=mg)
        p, _ = _eval(m, m.random_params(key, 3000))
        d = _dist_to_segments(p, _sharp_edges(_tm(name)))
        assert d.min() >= mg * (1 - 1e-9), name
    # the L-bracket: its side facets are L-shaped (non-convex); the clipping is conservative:
    # at most the exact inset area (closed form below), and not much less
    m = 0.003
    lb = mesh("lbracket", margin=m)
    d, t = 0.04, 0.01
    # inset of an L-shaped side: its two inset arms, plus the points near the reflex corner
    # that are farther than m from it (a square of side m minus a quarter disk)
    side = (0.1 - 2 * m) * (t - 2 * m) + (t - 2 * m) * (0.06 - t)
    faces = [(0.1 - 2 * m) * (d - 2 * m), (t - 2 * m) * (d - 2 * m),  # bottom, right end
             (0.09 - m - m) * (d - 2 * m), (0.05 - m - m) * (d - 2 * m),  # top of base, inner
             (t - 2 * m) * (d - 2 * m), (0.06 - 2 * m) * (d - 2 * m)]  # top of upright, back
    exact = 2 * (side + m * m * (1 - np.pi / 4)) + sum(faces)  # + the rounded reflex corner
    assert lb.contact_area <= exact * (1 + 1e-12)
    assert lb.contact_area >= exact - 2 * 4 * (0.0824 * m) * m  # octagon corners at 4 vertices
    # an edge between coplanar faces is not sharp: the box's face diagonals are not avoided
    p, _ = _eval(box, box.params_at([[0.01, -0.02, 0.005 - 0.015]]))
    np.testing.assert_allclose(p[0], [0.01, -0.02, -0.01], atol=1e-15)


def test_regions(key):
    m = mesh("lbracket")
    tm = _tm("lbracket")
    # box: clipped exactly; normal: inward +z (the part's underside)
    lo, hi = np.array([0.02, -1, -1]), np.array([0.07, 1, 1])
    r = m.region(box=(lo, hi), normal=(0, 0, 1))
    np.testing.assert_allclose(r.contact_area, 0.05 * 0.04, rtol=1e-12)
    p, n = _eval(r, r.random_params(key, 500))
    assert np.all((p >= lo - 1e-15) & (p <= hi + 1e-15))
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (500, 1)), atol=1e-15)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-15)
    # faces and facets
    f = m.facets[0]
    rf = m.region(facets=[f])
    np.testing.assert_allclose(rf.contact_area, np.asarray(tm.area_faces)[m.facets == f].sum())
    rr = m.region(faces=[0, 1])
    assert set(rr.face_of(rr.random_params(key, 200))) <= {0, 1}
    table = m.facet_table()
    np.testing.assert_allclose(table["area"].sum(), tm.area)
    with pytest.raises(ValueError, match="region: no contact area left"):
        m.region(box=([1, 1, 1], [2, 2, 2]))
    with pytest.raises(ValueError, match="normal"):
        m.region(normal=(0, 0, 0))
    # regions side by side: a box per region; uniform latents in a box stay in its region
    top = m.region(normal=(0, 0, -1), box=([0.02, -1, 0.005], [1, 1, 1]))
    both, boxes = m.with_regions(r, top)
    np.testing.assert_allclose(boxes[0][0][1] - boxes[0][0][0],
                               r.contact_area / (r.contact_area + top.contact_area))
    for region, bx in zip((r, top), boxes):
        (a, b), _ = bx
        u = np.asarray(jax.random.uniform(key, (300, 2))) * [b - a, 1.0] + [a, 0.0]
        p, n = _eval(both, u)
        np.testing.assert_allclose(n, np.tile(n[0], (300, 1)), atol=1e-15)
        q = region.params_at(p)  # raises if a point is not in the region
        assert q.shape == (300, 2)
    with pytest.raises(ValueError, match="not a region of this mesh"):
        m.with_regions(mesh("box"))


# ---------------------------------------------------------------- analytic sphere comparison


def _ray_hit(tm, d):
    """Where the ray from the origin along d meets the (star-shaped) mesh: brute force."""
    V, F = np.asarray(tm.vertices), np.asarray(tm.faces)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    M = np.stack([d * np.ones_like(A), A - B, A - C], axis=-1)  # t d = A + b (B-A) + c (C-A)
    sol = np.linalg.solve(M, A[..., None])[..., 0]
    t, b, c = sol[:, 0], sol[:, 1], sol[:, 2]
    ok = (t > 0) & (b >= -1e-12) & (c >= -1e-12) & (b + c <= 1 + 1e-12)
    i = np.flatnonzero(ok)[0]
    return t[i] * d, -np.asarray(tm.face_normals)[i]


@pytest.mark.slow
def test_icosphere_preload_matches_sphere():
    # kappa = inf is discontinuous in the geometry: on a sphere every normal passes through the
    # centre (singular supports), on its icosphere they miss it slightly and near-singular
    # supports give huge bound vertices. A bounded stiffness ratio makes the bound continuous,
    # so there the icosphere's preload converges to the sphere's as the facets shrink.
    W = rg.WrenchSet.from_vertices(W8)
    sphere = shapes.Sphere(0.05)
    u = np.array([[0.0, 0.3], [0.36, 0.62], [0.69, 0.55]])
    p_s, _ = _eval(sphere, u)
    v_sph = float(rg.required_preload(jnp.asarray(u), sphere, W, 0.5, stiffness_ratio=10.0))
    errs = []
    for sub in (2, 4):
        tm = trimesh.creation.icosphere(subdivisions=sub, radius=0.05)
        m = shapes.Mesh.from_trimesh(tm)
        hits = [_ray_hit(tm, p / np.linalg.norm(p)) for p in p_s]
        q = np.array([h[0] for h in hits])
        nq = np.array([h[1] for h in hits])
        um = m.params_at(q)
        # the mesh's contacts are the ray hits with trimesh's face normals
        c = m.contacts(jnp.asarray(um), mu=0.5)
        np.testing.assert_allclose(np.asarray(c.points), q, atol=1e-13)
        np.testing.assert_allclose(np.asarray(c.normals), nq, atol=1e-12)
        v_mesh = float(rg.required_preload(jnp.asarray(um), m, W, 0.5, stiffness_ratio=10.0))
        errs.append(abs(v_mesh / v_sph - 1))
    assert errs[1] < 0.01 and errs[1] < errs[0], errs  # measured 5.3 % and 0.49 %


# --------------------------------------------------------------------- synthesis on a mesh

SYN = dict(mu=0.5, search=rg.Hybrid(rg.CEM(128, 2), rg.Adam(steps=5, n_starts=4)), seed=0)


def _faces_containing(V, F, p, tol=1e-9):
    """Faces whose (closed) triangle contains the point p (to tol), by brute force."""
    out = []
    for f, (a, b, c) in enumerate(V[F]):
        M = np.c_[b - a, c - a]
        x, *_ = np.linalg.lstsq(M, p - a, rcond=None)
        if np.linalg.norm(M @ x - (p - a)) < tol and x.min() > -tol and x.sum() < 1 + tol:
            out.append(f)
    return out


@pytest.fixture(scope="module")
def part_stl(tmp_path_factory):
    """The L-bracket as an STL file in millimetres."""
    path = tmp_path_factory.mktemp("mesh") / "bracket_mm.stl"
    V, F = l_bracket()
    trimesh.Trimesh(V * 1000.0, F, process=False).export(path)
    return str(path)


@pytest.fixture(scope="module")
def design(part_stl):
    m = shapes.Mesh.from_file(part_stl, units="mm", origin="com")
    return rg.synthesize(m, 3, rg.WrenchSet.from_vertices(W8), **SYN)


@pytest.mark.slow
def test_synthesize_certify_on_mesh(design):
    m = design.shape
    assert design.certified, design.message
    P = np.asarray(design.contacts.points)
    N = np.asarray(design.contacts.normals)
    # contacts on the part's faces with trimesh's normals (frame: origin at the part's COM)
    tm = _tm("lbracket")
    tm.apply_translation(-tm.center_mass)
    for p, n in zip(P, N):
        # brute force over the faces: the point lies in a face whose inward normal is n
        hit = _faces_containing(np.asarray(tm.vertices), np.asarray(tm.faces), p)
        assert any(np.allclose(-tm.face_normals[f], n, atol=1e-9) for f in hit), (p, n)
    # the preload is the minimum for those contacts, by an independent route
    ref = rg.min_preload(rg.Contacts.spatial(P, N, mu=0.5), rg.WrenchSet.from_vertices(W8),
                         cone="pyramid", objective="max")
    np.testing.assert_allclose(float(design.value), float(ref.value), rtol=1e-6)
    cert = rg.certify(design.contacts, design.preload, rg.WrenchSet.from_vertices(W8))
    assert cert.robust
    np.testing.assert_allclose(m.center_of_mass, 0.0, atol=1e-12)


@pytest.mark.slow
def test_plot_mesh_design(design, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax = rg.plot.plot_grasp(design)
    path = tmp_path / "grasp.png"
    ax.figure.savefig(path)
    plt.close(ax.figure)
    assert path.stat().st_size > 1000


@pytest.mark.slow
def test_cli_synthesize_mesh(part_stl, design, tmp_path, capsys):
    from robustgrasp.cli import main

    loads = tmp_path / "loads.json"
    loads.write_text(json.dumps(W8.tolist()))
    out = tmp_path / "design.json"
    code = main(["synthesize", "--mesh", part_stl, "--units", "mm", "--origin", "com",
                 "--vertices", str(loads), "-k", "3", "--samples", "128", "--iters", "2",
                 "--steps", "5", "--starts", "4", "--no-progress", "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "torque origin: 'com'" in text
    d = json.loads(out.read_text())
    assert d["shape"]["type"] == "Mesh" and d["shape"]["units"] == "mm"
    assert os.path.samefile(d["shape"]["file"], part_stl)
    # the same problem as the fixture: the same design
    np.testing.assert_allclose(d["points"], np.asarray(design.contacts.points), atol=1e-12)
    np.testing.assert_allclose(d["value"], float(design.value), rtol=1e-9)


@pytest.mark.slow
def test_synthesize_regions_fixed_and_spacing():
    # per-contact regions on the L-bracket (origin at its centre of mass, 2 mm edge margin):
    # contact 0 fixed under the COM, 1 on the top of the base, 2 on the inner face of the
    # upright (k = 3 keeps the test cheap)
    part = shapes.Mesh(*l_bracket(), origin="com", margin=0.002)
    off = part.geometry.origin_offset  # the COM in the file frame
    big = np.full(3, 1.0)
    under = part.region(normal=(0, 0, 1), name="underside")
    top = part.region(normal=(0, 0, -1), box=(-big, [1, 1, 0.02] - off), name="top of base")
    inner = part.region(normal=(-1, 0, 0), box=([-1, -1, 0.015] - off, big), name="upright")
    shape, (b_under, b_top, b_inner) = part.with_regions(under, top, inner)
    fixed_xyz = np.array([0.0, 0.0, -off[2]])  # below the COM on the underside
    u0 = shape.params_at(fixed_xyz[None])[0]
    cons = rg.Constraints(min_spacing=0.02, fixed={0: tuple(u0)},
                          contact_regions={1: b_top, 2: b_inner})
    W = rg.WrenchSet.from_vertices(W8 * [1, 1, 1, 0.5, 0.5, 0.5])
    search = rg.Hybrid(rg.CEM(256, 3), rg.Adam(steps=5, n_starts=4))
    d = rg.synthesize(shape, 3, W, constraints=cons, **dict(SYN, search=search))
    assert d.certified, d.message
    P = np.asarray(d.contacts.points) + off  # in the file frame
    N = np.asarray(d.contacts.normals)
    np.testing.assert_allclose(P[0], fixed_xyz + off, atol=1e-12)
    np.testing.assert_allclose(N, [[0, 0, 1.0], [0, 0, -1.0], [-1.0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(P[[0, 1], 2], [0.0, 0.01], atol=1e-12)
    np.testing.assert_allclose(P[2, 0], 0.01, atol=1e-12)
    assert P[1, 0] > 0.01 and P[2, 2] > 0.01
    iu = np.triu_indices(3, 1)
    assert np.linalg.norm(P[:, None] - P[None], axis=-1)[iu].min() >= 0.02 * (1 - 1e-9)
    # the margin: >= 2 mm from every sharp edge
    V, F = l_bracket()
    tm = trimesh.Trimesh(V, F, process=False)
    assert _dist_to_segments(P, _sharp_edges(tm)).min() >= 0.002 * (1 - 1e-9)


@pytest.mark.slow
def test_fixture_example(tmp_path):
    # the end-to-end fixture workflow (examples/fixture.py) in its quick form (also under CI)
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "examples", "fixture.py")
    spec = importlib.util.spec_from_file_location("fixture_example", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = str(tmp_path / "fixture")
    assert mod.main(["--quick", "--out", out]) == 0
    with open(out + ".json") as fh:
        d = json.load(fh)
    assert d["status"] == "certified" and d["shape"]["type"] == "Mesh"
    assert d["stiffness_ratio"] == 10  # physics can replay finite-kappa worst cases only
    assert os.path.getsize(out + ".png") > 10_000
    # the physics check (MuJoCo, quick form: 1 random draw + 2 worst corners x W's vertices):
    # every case holds at the certified preload; at 0.8x some worst corner slips or breaks, and
    # MuJoCo and the quasi-rigid model agree on every case the model calls with a margin
    pytest.importorskip("mujoco")
    with open(out + "_physics.json") as fh:
        ph = json.load(fh)
    one, low = ph["1.0x"], ph["0.8x"]
    assert one["stiffness_ratio"] == 10
    labels = np.array(one["labels"])
    assert labels.shape[0] == 3 and np.all(labels == "held")
    assert np.all(one["in_bound"])
    worst = np.array(low["sigma_kind"]) == "worst"
    assert np.any(np.array(low["labels"])[worst] != "held")
    f_max = float(np.max(np.reshape(d["preload"], (-1, 3))[:, 2]))
    for r, scale in ((one, 1.0), (low, 0.8)):
        lab, slack = np.array(r["labels"]), np.array(r["predicted_slack"])
        sure = np.abs(slack) > 0.01 * scale * f_max  # 1 % of the largest preload
        assert np.all((lab[sure] == "held") == (slack[sure] > 0))
    assert os.path.getsize(out + "_physics.png") > 10_000
