"""robustgrasp.cones against Mason's lecture 13, scipy HiGHS LPs and qhull."""

import numpy as np
import pytest
import scipy.optimize
import scipy.spatial

from robustgrasp import cones


# ----------------------------------------------------------------------------- references
def lp_in_pos(E, x):
    """x in pos{E} by an LP (HiGHS): exists lambda >= 0 with E^T lambda = x."""
    E = np.asarray(E, float)
    if E.shape[0] == 0:
        return bool(np.allclose(x, 0))
    res = scipy.optimize.linprog(
        np.zeros(E.shape[0]), A_eq=E.T, b_eq=x, bounds=[(0, None)] * E.shape[0], method="highs"
    )
    return res.status == 0


def lp_depth(E, x):
    """min |E^T lambda - x|_1 over lambda >= 0 (an LP): 0 iff x in pos{E}."""
    E = np.asarray(E, float)
    m, n = E.shape
    c = np.concatenate([np.zeros(m), np.ones(2 * n)])
    a_eq = np.hstack([E.T, -np.eye(n), np.eye(n)])
    res = scipy.optimize.linprog(c, A_eq=a_eq, b_eq=x, bounds=[(0, None)] * (m + 2 * n))
    return res.fun


def hull_origin_interior(V, tol=1e-9):
    """0 in int conv(V) by qhull (False when the hull is degenerate)."""
    try:
        h = scipy.spatial.ConvexHull(V)
    except scipy.spatial.QhullError:
        return False
    return bool(np.all(h.equations[:, -1] < -tol))


def random_cone(rng, n, kind):
    """Generators of a random cone in R^n: pointed, with lineality, or lower-dimensional."""
    if kind == "pointed":
        m = rng.integers(n, 2 * n + 3)
        E = rng.normal(size=(m, n))
        E[:, 0] = np.abs(E[:, 0]) + 0.3  # all in the open half-space x_0 > 0
        return E
    if kind == "lineality":
        l_dim = rng.integers(1, n)
        L = rng.normal(size=(l_dim, n))
        E = rng.normal(size=(rng.integers(2, n + 2), n))
        return np.vstack([E, L, -L.sum(0, keepdims=True)])
    # lower-dimensional: generators in a random d-subspace
    d = rng.integers(1, n)
    B = np.linalg.qr(rng.normal(size=(n, n)))[0][:, :d]
    C = rng.normal(size=(rng.integers(1, 2 * d + 2), d))
    C[:, 0] = np.abs(C[:, 0]) + 0.2
    return C @ B.T


def boundary_distance(cone, x):
    """min_i n_i . x / |x| over the cone's faces: sign tells membership, |.| the margin."""
    f = cone.faces
    if f.shape[0] == 0:
        return np.inf
    return np.min(f @ x) / np.linalg.norm(x)


# ----------------------------------------------------------------------------- Mason's theorems
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_spanning_theorem_both_ways(rng, n):
    """pos{v_i} = R^n  <=>  0 in int conv{v_i} (Mason eq. (6)); reference: qhull."""
    seen = {True: 0, False: 0}
    for trial in range(30):
        m = n + 1 + trial % (n + 2)
        V = rng.normal(size=(m, n))
        if trial % 3 == 0:  # force a spanning set: append minus a positive combination
            V = np.vstack([V[:n], -(rng.uniform(0.5, 1.5, n) @ V[:n])[None]])
        if trial % 3 == 1:  # force a non-spanning set: all in a closed half-space
            u = rng.normal(size=n)
            V = V * np.sign(V @ u)[:, None]
        ref = hull_origin_interior(V)
        assert cones.positively_spans(V) == ref
        assert cones.pos(V).is_whole_space == ref
        assert cones.conv(V).contains(np.zeros(n), strict=True) == ref
        seen[ref] += 1
    assert seen[True] >= 5 and seen[False] >= 5


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_n_vectors_never_span_n_plus_one_can(rng, n):
    """It takes at least n + 1 vectors to positively span R^n (Mason)."""
    for _ in range(20):
        V = rng.normal(size=(n, n))
        assert not cones.positively_spans(V)
        assert not cones.pos(V).is_whole_space
        # n + 1: append minus a strictly positive combination -> spans (qhull agrees)
        W = np.vstack([V, -(rng.uniform(0.1, 1.0, n) @ V)[None]])
        assert cones.positively_spans(W) and hull_origin_interior(W)
        assert cones.pos(W).kind.name == ("plane" if n == 2 else "whole space")
        assert cones.pos(W).kind.n_edges == n + 1


def test_mason_varieties_in_three_space():
    """The lecture's figure: edge counts and names of the cone varieties in R^3."""
    ex, ey, ez = np.eye(3)
    table = [
        ([ex], "ray", 1),
        ([ex, ey], "sector", 2),
        ([ex, -ex], "line", 2),
        ([ex, ey, ez], "solid cone", 3),
        ([ex, -ex, ey], "half-plane", 3),
        ([ex, ey, -ex - ey], "plane", 3),
        ([ex, -ex, ey, ez], "wedge", 4),
        ([ex, ey, -ex - ey, ez], "half-space", 4),
        ([ex, ey, ez, -ex - ey - ez], "whole space", 4),
    ]
    for E, name, n_edges in table:
        k = cones.pos(E).kind
        assert (k.name, k.n_edges) == (name, n_edges), (E, k)
    assert cones.pos(np.zeros((0, 3)), dim=3).kind.name == "origin"
    # solid cones with more edges stay solid cones; a square pyramid has 4 edges and 4 faces
    sq = [[1, 1, 1], [1, -1, 1], [-1, -1, 1], [-1, 1, 1]]
    k = cones.pos(sq).kind
    assert (k.name, k.n_edges, k.n_faces) == ("solid cone", 4, 4)
    # redundant generators are dropped from the minimal edge set
    assert cones.pos(sq + [[0, 0, 1], [0.5, 0.5, 1]]).kind.n_edges == 4
    # the half-space through face form
    assert cones.half([0, 0, 1]).kind.name == "half-space"
    # pos/lin helpers
    assert cones.lin([ex]).kind.name == "line"
    assert cones.lin([ex, ey]).kind.name == "plane"


# ----------------------------------------------------------------------------- conversions
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
@pytest.mark.parametrize("kind", ["pointed", "lineality", "lowdim"])
def test_edges_faces_agree_with_lp_membership(rng, n, kind):
    """Face form from the conversion agrees with the LP test x in pos{E}; round trips."""
    n_cases = 4
    for _ in range(n_cases):
        E = random_cone(rng, n, kind)
        c = cones.pos(E)
        F = c.faces
        # (1) every generator satisfies every face inequality
        assert np.all(E @ F.T >= -1e-9 * np.linalg.norm(E, axis=1)[:, None])
        # (2) random points: face membership == LP membership (skip points within 1e-7 of the
        # boundary, where both tests are at their tolerances). Half of the points are drawn
        # inside the span so that low-dimensional cones are exercised.
        X = rng.normal(size=(60, n))
        X[::2] = (X[::2] @ c.span.T) @ c.span
        X[1::4] = rng.uniform(0, 1, size=(X[1::4].shape[0], E.shape[0])) @ E  # inside
        for x in X:
            d = boundary_distance(c, x)
            if abs(d) < 1e-7:
                continue
            assert c.contains(x) == lp_in_pos(E, x), (x, d)
        # (3) round trips: faces -> edges -> faces, all the same set (LP-checked)
        cf = cones.Cone.from_faces(F)
        ce = cf.to_edges()
        for e in ce.edges:
            assert lp_depth(E, e) < 1e-8  # new edges lie in pos(E)
        for e in E:
            assert cf.contains(e)
        assert ce.equals(c) and cf.equals(c)
        assert ce.kind == c.kind
        # (4) minimal: every face normal is active (tight) on at least d - 1 independent edges
        d_span = c.span.shape[0]
        for f in c._structure.facets:
            act = c.edges[np.abs(c.edges @ f) < 1e-8]
            assert np.linalg.matrix_rank(act, tol=1e-8) >= d_span - 1


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_polar_of_polar_is_the_cone(rng, n):
    """supp(supp(C)) = C through the *computed* forms, and supp satisfies definition (9)."""
    for kind in ["pointed", "lineality", "lowdim"]:
        E = random_cone(rng, n, kind)
        c = cones.pos(E)
        p = c.polar()  # face form with the generators as normals: exact
        pe = p.to_edges()  # computed edges of supp(C)
        # definition (9): every polar edge makes a non-negative product with every v in C
        assert np.all(pe.edges @ E.T >= -1e-9)
        # and points outside supp(C) fail it for some generator
        for u in rng.normal(size=(40, n)):
            in_p = bool(np.all(E @ u >= 0))
            if np.min(np.abs(E @ u)) > 1e-7 * np.linalg.norm(u):
                assert pe.contains(u) == in_p
        pp = pe.polar()  # = cap half(edges of supp C), should be C again
        assert pp.equals(c)
        # kinds are dual: d <-> n - l
        assert p.kind.span_dim == n - c.kind.lineality_dim
        assert p.kind.lineality_dim == n - c.kind.span_dim


def test_polar_swaps_edges_and_faces_exactly():
    """Mason eq. (11): supp(pos{e_i}) = cap half(e_i), supp(cap half(n_i)) = pos{n_i}."""
    sq = np.array([[1, 1, 1], [1, -1, 1], [-1, -1, 1], [-1, 1, 1]], float)
    c = cones.pos(sq)
    p = c.polar()
    assert p.form == "faces" and np.array_equal(p.vectors, sq)
    # the square pyramid of half-angle 45 deg (edges) has polar with edges = its face normals
    F = c.faces / np.linalg.norm(c.faces, axis=1, keepdims=True)
    expect = np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1]]) / np.sqrt(2)
    for e in expect:
        assert np.min(np.linalg.norm(F - e, axis=1)) < 1e-9
    assert cones.Cone.from_faces(F).polar().equals(cones.pos(expect))


def test_conv_against_qhull(rng):
    for n in (2, 3, 4):
        V = rng.normal(size=(25, n))
        P = cones.conv(V)
        ref = scipy.spatial.ConvexHull(V)
        got = {tuple(np.round(v, 9)) for v in P.vertices}
        want = {tuple(np.round(v, 9)) for v in V[ref.vertices]}
        assert got == want
        dl = scipy.spatial.Delaunay(V)
        X = rng.normal(size=(200, n)) * 1.2
        A, b = P.inequalities
        for x in X:
            slack = np.min(ref.equations[:, :-1] @ x + ref.equations[:, -1])
            if abs(slack) < 1e-7:
                continue
            assert P.contains(x) == (dl.find_simplex(x) >= 0)
            assert bool(np.all(A @ x + b >= -1e-9)) == (dl.find_simplex(x) >= 0)


def test_degenerate_and_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        cones.pos([[1.0, np.nan]])
    with pytest.raises(ValueError, match="shape"):
        cones.pos(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="dim"):
        cones.pos([[1.0, 0.0]], dim=3)
    with pytest.raises(ValueError, match="form"):
        cones.Cone(np.eye(2), "vertices")
    # rank ambiguous: the third vector is out of the plane by 1e-10 (relative)
    c = cones.pos([[1, 0, 0], [0, 1, 0], [1, 1, 1e-10]])
    with pytest.raises(ValueError, match="degenerate"):
        _ = c.faces
    with pytest.raises(ValueError, match="empty"):
        cones.conv(np.zeros((0, 2)), dim=2)
    # zero vectors are harmless: pos{0} is the origin
    assert cones.pos([[0.0, 0.0]]).kind.name == "origin"
    assert cones.pos([[0.0, 0.0], [1.0, 0.0]]).kind.name == "ray"
    with pytest.raises(ValueError, match="dimension"):
        cones.pos(np.eye(3)).contains([1.0, 2.0])


def test_membership_vectorised_and_strict():
    c = cones.pos([[1, 0], [1, 1]])  # the sector between 0 and 45 degrees
    X = np.array([[1, 0.5], [1, -0.5], [0, 0], [1, 0]])
    assert c.contains(X).tolist() == [True, False, True, True]
    assert c.contains(X, strict=True).tolist() == [True, False, False, False]
    assert c.kind.name == "sector" and c.rays.shape == (2, 2)
