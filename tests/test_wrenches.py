"""WrenchSet: the ellipsoid's factor/matrix, a repr that rebuilds the set, translate's errors.

References: the support function of an ellipsoid {w : (w - c)^T M^-1 (w - c) <= 1} in closed form,
h(l) = c . l + sqrt(l^T M l), and of a polytope as a max over its vertices, both written here.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import WrenchSet  # noqa: F401 -- eval(repr(W)) names it


def _sets():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    return {
        "box3": rg.WrenchSet.box([-1.0, -2.0, -0.1], [1.0, 2.0, 0.3]),
        "flat_box6": rg.WrenchSet.box([-1.0, 0, 0, 0, 0, -0.1], [1.0, 0, 0, 0, 0, 0.1]),
        "vertices": rg.WrenchSet.from_vertices(rng.normal(size=(7, 3)) / 3.0),
        "point": rg.WrenchSet.force_at([0.0, -9.81], [0.01, 0.02]),
        "ellipsoid6": rg.WrenchSet.ellipsoid(rng.normal(size=6), A @ A.T),
        "flat_ellipsoid": rg.WrenchSet.ellipsoid([0.1, 0.0, 0.0], np.diag([1.0, 0.0, 0.04])),
        "scaled": -0.5 * rg.WrenchSet.ellipsoid([0.1, 0.2, 0.0], np.diag([1.0, 2.0, 0.04])),
    }


def _support_ref(W, L):
    """The support function from the set's defining data, not from WrenchSet.support."""
    if W.kind == "polytope":
        return np.max(L @ np.asarray(W.vertices, float).T, axis=1)
    M = np.asarray(W.matrix, float)
    c = np.asarray(W.center, float)
    return L @ c + np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", L, M, L), 0.0))


@pytest.mark.parametrize("name", list(_sets()))
def test_eval_repr_rebuilds_the_set(name):
    W = _sets()[name]
    text = repr(W)
    assert text.startswith(("WrenchSet.from_vertices(", "WrenchSet.ellipsoid(")), text
    W2 = eval(text)  # noqa: S307 -- the point of the test
    assert W2.kind == W.kind and W2.dim == W.dim
    if W.kind == "polytope":
        np.testing.assert_array_equal(np.asarray(W2.vertices), np.asarray(W.vertices))
    else:
        np.testing.assert_array_equal(np.asarray(W2.center), np.asarray(W.center))
        np.testing.assert_allclose(np.asarray(W2.matrix), np.asarray(W.matrix), atol=1e-12)
    L = np.random.default_rng(2).normal(size=(50, W.dim))
    np.testing.assert_allclose(np.asarray(W2.support(jnp.asarray(L))), _support_ref(W, L),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(W.support(jnp.asarray(L))), _support_ref(W, L),
                               rtol=1e-10, atol=1e-12)


def test_ellipsoid_factor_matrix_and_the_old_name():
    M = np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.25]])
    E = rg.WrenchSet.ellipsoid([1.0, 0.0, 0.0], M)
    L = np.asarray(E.factor)
    np.testing.assert_allclose(L @ L.T, M, atol=1e-12)
    np.testing.assert_allclose(np.asarray(E.matrix), M, atol=1e-12)
    assert E.shape is E.factor  # the older field name, read-only
    box = rg.WrenchSet.box([-1.0, -1.0, 0.0], [1.0, 1.0, 0.0])
    assert box.factor is None and box.matrix is None
    leaves = jax.tree_util.tree_leaves(E)
    assert len(leaves) == 2  # center and factor; the polytope's vertices are None


def test_large_and_traced_sets_print_a_summary():
    big = rg.WrenchSet.from_vertices(np.random.default_rng(0).normal(size=(300, 6)))
    assert repr(big) == "<WrenchSet.from_vertices: 300 vertices in 6-D, shape (300, 6)>"
    got = []
    jax.jit(lambda V: got.append(repr(rg.WrenchSet.from_vertices(V))) or V)(jnp.ones((4, 3)))
    assert got[0].startswith("<WrenchSet.from_vertices: 4 vertices in 3-D, traced")


def test_translate_refuses_a_set_and_bad_shapes():
    W = rg.WrenchSet.box([-1.0, -1.0, -0.1], [1.0, 1.0, 0.1])
    with pytest.raises(ValueError, match="w0"):
        W.translate(W)  # Minkowski sums are W + W2, not translate
    with pytest.raises(ValueError, match="w0"):
        W.translate([1.0, 2.0])
    got = W + rg.WrenchSet.point([0.0, -1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(got.vertices),
                                  np.asarray(W.vertices) + np.array([0.0, -1.0, 0.0]))


def test_task_wrench_quality_takes_a_wrench_set():
    c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.4)
    # closed forms (zero torque makes the two tangential forces equal, t/2 each):
    # W = conv{+-e_x, +-e_y}: y-forces need t/2 <= mu * 1, x-forces t <= 1: t* = 2 mu
    cross = rg.WrenchSet.from_vertices([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    assert rg.task_wrench_quality(c, cross) == pytest.approx(0.8)
    # W = box: the corner (1, 1) needs f_n = (1, 1 - t) and t/2 <= mu (1 - t): t* = mu/(1/2 + mu)
    W = rg.WrenchSet.box([-1.0, -1.0, 0.0], [1.0, 1.0, 0.0])
    want = 0.4 / 0.9
    assert rg.task_wrench_quality(c, W) == pytest.approx(want)
    assert rg.task_wrench_quality(c, np.asarray(W.vertices)) == pytest.approx(want)
    assert rg.task_wrench_quality(c, wrench_vertices=np.asarray(W.vertices)) == pytest.approx(want)
    with pytest.raises(ValueError, match="ellipsoid has no vertices"):
        rg.task_wrench_quality(c, rg.WrenchSet.ellipsoid([0.0, 0, 0], np.eye(3)))
    with pytest.raises(ValueError, match="given twice"):
        rg.task_wrench_quality(c, W, wrench_vertices=np.asarray(W.vertices))


@pytest.mark.parametrize("s", [1e3, 1e6])
def test_ellipsoid_support_is_unit_invariant(s):
    """Lengths in s-times smaller units scale W's torque axis by s (M's torque row and column by
    s, s^2): h_{W'}(l) must equal h_W(D l), D = diag(1, 1, s). An eigendecomposition of the badly
    scaled M' (entries 0.27 next to 8e14) lost the force extents by up to 12 %."""
    c = np.array([0.0637, 0.0712, -0.58])
    M = np.array([[0.269, 0.111, 0.895], [0.111, 0.293, -0.689], [0.895, -0.689, 834.36]])
    D = np.array([1.0, 1.0, s])
    W = rg.WrenchSet.ellipsoid(c, M)
    Ws = rg.WrenchSet.ellipsoid(D * c, D[:, None] * M * D[None, :])
    rng = np.random.default_rng(0)
    ls = rng.normal(size=(50, 3)) / D  # directions that weigh forces and torques alike
    Lc = np.linalg.cholesky(M)  # reference: h_W(l) = c . l + ||L^T l|| on the unscaled M
    want = (D * ls) @ c + np.linalg.norm((D * ls) @ Lc, axis=1)
    got = np.asarray(Ws.support(jnp.asarray(ls)))
    np.testing.assert_allclose(got, want, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(W.support(jnp.asarray(D * ls))), want, rtol=1e-12)
