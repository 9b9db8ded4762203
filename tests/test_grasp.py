"""Contacts and grasp matrices against independent constructions; bad input."""

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import lie


def random_spatial(rng, k, model="point"):
    p = rng.normal(size=(k, 3))
    n = -p / np.linalg.norm(p, axis=1, keepdims=True) + 0.2 * rng.normal(size=(k, 3))
    return rg.Contacts.spatial(p, n, mu=0.7, model=model, torsion=0.01)


def cross_product_gbar(c):
    """Independent reference: column (d, p x d) for each force direction, (0, n) for torsion."""
    cols = []
    F = np.asarray(c.frames)
    for i in range(c.k):
        p = np.asarray(c.points[i])
        dirs = dict(zip(("t1", "t2", "n"), F[i].T))
        for name in c.coords:
            if name == "tau":
                cols.append(np.r_[np.zeros(3), F[i][:, 2]])
            else:
                cols.append(np.r_[dirs[name], np.cross(p, dirs[name])])
    return np.array(cols).T


@pytest.mark.parametrize("model", ["point", "soft", "frictionless"])
def test_spatial_gbar_equals_cross_product_construction(rng, model):
    k = 7 if model == "frictionless" else 3
    c = random_spatial(rng, k, model)
    np.testing.assert_allclose(rg.grasp_matrix(c), cross_product_gbar(c), atol=1e-12)


def test_frames_right_handed_and_normal_last(rng):
    c = random_spatial(rng, 5)
    F = np.asarray(c.frames)
    for R in F:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(F[:, :, 2], c.normals, atol=1e-12)


def test_planar_gbar_columns_paper_convention():
    # one contact at (1, 2), normal (0, 1): t = (n_y, -n_x) = (1, 0); tau = p x d
    c = rg.Contacts.planar([[1.0, 2.0], [0.0, -1.0]], [[0.0, 1.0], [0.0, 1.0]], mu=0.5)
    G = np.asarray(rg.grasp_matrix(c))
    np.testing.assert_allclose(G[:, 0], [1.0, 0.0, 1 * 0 - 2 * 1])  # f^t along t = (1, 0)
    np.testing.assert_allclose(G[:, 1], [0.0, 1.0, 1.0])  # f^n along n = (0, 1)
    n = np.asarray(c.normals)
    t = np.asarray(c.tangents)
    np.testing.assert_allclose(n, (np.array([[0, -1], [1, 0]]) @ t.T).T)  # n = J t


def test_rank_six_for_three_noncollinear_point_contacts(rng):
    c = random_spatial(rng, 3)
    assert np.linalg.matrix_rank(np.asarray(rg.grasp_matrix(c))) == 6
    # collinear contact points: the axis through them cannot be resisted by point forces
    p = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    n = rng.normal(size=(3, 3))
    cc = rg.Contacts.spatial(p, n, mu=0.5)
    assert np.linalg.matrix_rank(np.asarray(rg.grasp_matrix(cc)), tol=1e-9) == 5


def test_soft_finger_torsion_column_is_pure_torque_about_normal(rng):
    c = random_spatial(rng, 2, "soft")
    G = np.asarray(rg.grasp_matrix(c))
    for i, idx in enumerate(c.torsion_index[:, 0]):
        np.testing.assert_allclose(G[:3, idx], 0.0)
        np.testing.assert_allclose(G[3:, idx], c.normals[i], atol=1e-12)


def test_wrench_map_matches_jaxlie_adjoint(rng):
    # Ad^T of T^{-1} from jaxlie (twist order (v, omega) in jaxlie too)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    p = rng.normal(size=3)
    T = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3(jnp.asarray(q)), jnp.asarray(p))
    ref = np.asarray(T.inverse().adjoint()).T
    R = np.asarray(T.rotation().as_matrix())
    np.testing.assert_allclose(lie.wrench_map(jnp.asarray(R), jnp.asarray(p)), ref, atol=1e-12)
    th = 0.7
    T2 = jaxlie.SE2.from_rotation_and_translation(jaxlie.SO2.from_radians(th), jnp.asarray(p[:2]))
    ref2 = np.asarray(T2.inverse().adjoint()).T
    np.testing.assert_allclose(lie.wrench_map(lie.rot2(th), jnp.asarray(p[:2])), ref2, atol=1e-12)


def test_hat_vee_roundtrip_and_cross(rng):
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(lie.so3_hat(jnp.asarray(a)) @ b, np.cross(a, b), atol=1e-12)
    xi = jnp.asarray(rng.normal(size=6))
    np.testing.assert_allclose(lie.se3_vee(lie.se3_hat(xi)), xi)
    xi2 = jnp.asarray(rng.normal(size=3))
    np.testing.assert_allclose(lie.se2_vee(lie.se2_hat(xi2)), xi2)
    assert lie.so2_vee(lie.so2_hat(0.3)) == pytest.approx(0.3)


def test_null_space_and_particular_solution(rng):
    p = rng.normal(size=(4, 2))
    c = rg.Contacts.planar(p, -p, mu=0.5)
    G = rg.grasp_matrix(c)
    E = rg.null_space(G)
    assert E.shape == (8, 5)
    np.testing.assert_allclose(G @ E, 0.0, atol=1e-12)
    w = rng.normal(size=3)
    x0 = rg.particular_solution(G, w)
    np.testing.assert_allclose(G @ x0, -w, atol=1e-12)
    np.testing.assert_allclose(x0, -np.linalg.pinv(np.asarray(G)) @ w, atol=1e-12)
    np.testing.assert_allclose(E.T @ x0, 0.0, atol=1e-12)  # minimum norm


def test_plucker_line_moment(rng):
    c = random_spatial(rng, 3)
    m, n = rg.plucker_lines(c)
    np.testing.assert_allclose(m, np.cross(c.points, c.normals))
    # any point q on the line p + s n has the same moment q x n
    q = c.points + 0.37 * c.normals
    np.testing.assert_allclose(np.cross(q, c.normals), m, atol=1e-12)


def test_contacts_are_pytrees_and_vmap(rng):
    P = jnp.asarray(rng.normal(size=(5, 3, 2)))

    def make(p):
        return rg.grasp_matrix(rg.Contacts.planar(p, -p, mu=0.3))

    Gs = jax.jit(jax.vmap(make))(P)
    for b in range(5):
        np.testing.assert_allclose(Gs[b], make(P[b]), atol=1e-12)
    leaves, tree = jax.tree_util.tree_flatten(rg.Contacts.planar(P[0], -P[0]))
    assert len(leaves) == 5 and "point" in str(tree)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(points=np.zeros((3, 3)), normals=np.ones((3, 3))), "points"),
        (dict(points=np.zeros((3, 2)), normals=np.ones((2, 2))), "normals"),
        (dict(points=np.zeros((3, 2)), normals=np.zeros((3, 2))), "normals"),
        (dict(points=np.zeros((3, 2)), normals=np.full((3, 2), np.nan)), "normals"),
        (dict(points=np.full((3, 2), np.nan), normals=np.ones((3, 2))), "points"),
        (dict(points=np.zeros((3, 2)), normals=np.ones((3, 2)), mu=-0.1), "mu"),
        (dict(points=np.zeros((3, 2)), normals=np.ones((3, 2)), mu=[0.1, 0.2]), "mu"),
        (dict(points=np.zeros((1, 2)), normals=np.ones((1, 2))), "points"),
        (dict(points=np.zeros((2, 2)), normals=np.ones((2, 2)), model="frictionless"), "points"),
        (dict(points=np.zeros((3, 2)), normals=np.ones((3, 2)), model="soft"), "model"),
    ],
)
def test_bad_planar_input_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rg.Contacts.planar(**kwargs)


def test_bad_spatial_input_raises():
    with pytest.raises(ValueError, match="model"):
        rg.Contacts.spatial(np.zeros((3, 3)), np.ones((3, 3)), model="sticky")
    with pytest.raises(ValueError, match="points"):
        rg.Contacts.spatial(np.zeros((5, 3)), np.ones((5, 3)), model="frictionless")
    with pytest.raises(ValueError, match="torsion"):
        rg.Contacts.spatial(np.zeros((2, 3)), np.ones((2, 3)), model="soft", torsion=-1.0)
