"""Appendix C route (occupied quadrants, pieces, vertices); basic solutions, corners and counts on
random grasps.

Independent references: brute-force kernel LPs (Gordan: Z occupied iff ker G-bar meets cl K_Z
only at 0), random sampling of qdot, scipy HiGHS convex-hull membership, and the closed-form
counts of generic arrangements. The batched engine (``polyhedral_bound``) is compared with the
analysis route, which enumerates vertices in nu-coordinates without using ``_bound.py``.
"""

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog

import robustgrasp as rg


def planar_grasp(rng, k):
    p = rng.uniform(-1, 1, (k, 2))
    a = rng.uniform(0, 2 * np.pi, k)
    n = np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.asarray(rg.grasp_matrix(rg.Contacts.planar(p, n, mu=1.0)))


def spatial_grasp(rng, k, model):
    p = rng.normal(size=(k, 3))
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    extra = {"torsion": 0.1} if model == "soft" else {}
    return np.asarray(rg.grasp_matrix(rg.Contacts.spatial(p, n, mu=1.0, model=model, **extra)))


def distinct(X, tol=1e-8):
    keep = []
    for x in np.asarray(X):
        if not any(np.abs(x - y).max() <= tol * (1 + np.abs(x).max()) for y in keep):
            keep.append(x)
    return np.array(keep)


def same_set(A, B, rtol=1e-7):
    A, B = distinct(A), distinct(B)
    if len(A) != len(B):
        return False
    d = np.abs(A[:, None, :] - B[None, :, :]).max(-1)
    t = rtol * (1 + max(np.abs(A).max(), np.abs(B).max()))
    return bool(np.all(d.min(1) <= t) and np.all(d.min(0) <= t))


def basic_points(G, w):
    B = rg.polyhedral_bound(G, w)
    return np.asarray(B.points)[np.asarray(B.valid)]


def occupied_bruteforce(G):
    """Gordan's alternative, one LP per quadrant of {+-1}^D: Z is occupied iff no nonzero x in
    cl K_Z has G x = 0, i.e. max sum_j Z_j x_j = 0 over {G x = 0, Z_j x_j >= 0, sum Z_j x_j <= 1}.
    """
    r, D = G.shape
    out = []
    for Z in itertools.product([1, -1], repeat=D):
        Z = np.array(Z, float)
        res = linprog(
            -Z, A_ub=np.vstack([-np.diag(Z), Z[None]]), b_ub=np.r_[np.zeros(D), 1.0],
            A_eq=G, b_eq=np.zeros(r), bounds=[(None, None)] * D, method="highs",
        )
        assert res.status == 0
        if -res.fun < 1e-9:
            out.append(Z)
    return {tuple(int(v) for v in z) for z in out}


def in_hull(x, P):
    N = len(P)
    res = linprog(
        np.zeros(N), A_eq=np.vstack([P.T, np.ones((1, N))]), b_eq=np.r_[x, 1.0],
        bounds=[(0, None)] * N, method="highs",
    )
    return res.status == 0


# ------------------------------------------------------------------------- occupied quadrants


@pytest.mark.parametrize("k", [2, 3, 4])
def test_quadrants_planar_match_bruteforce(k):
    rng = np.random.default_rng(10 + k)
    G = planar_grasp(rng, k)
    Q = rg.occupied_quadrants(G)  # sphere arrangement, no LP
    want = occupied_bruteforce(G)
    assert {tuple(int(v) for v in z) for z in Q} == want
    np.testing.assert_array_equal(rg.occupied_quadrants(G, method="lp"), Q)
    # every sampled qdot lands in a listed quadrant (V = union of these quadrants)
    q = rng.normal(size=(5000, 3))
    assert {tuple(z) for z in np.sign(q @ G).astype(int)} <= want


def test_quadrants_spatial_soft_match_bruteforce():
    rng = np.random.default_rng(3)
    G = spatial_grasp(rng, 2, "soft")  # D = 8, r = 6
    Q = rg.occupied_quadrants(G)  # LP method
    assert {tuple(int(v) for v in z) for z in Q} == occupied_bruteforce(G)


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_f7_counts_generic_planar(k):
    """Generic counts: 2k(2k-1)+2 quadrants, C(2k,3) vertices, C(2k-1,2) pieces."""
    rng = np.random.default_rng(20 + k)
    G = planar_grasp(rng, k)
    w = rng.normal(size=3)
    Q = rg.occupied_quadrants(G)
    assert len(Q) == 2 * k * (2 * k - 1) + 2
    P = rg.bound_pieces(G, w, quadrants=Q)
    assert len(P) == math.comb(2 * k - 1, 2)
    assert len(P.faces) == 0 and len(P.ask_mismatch) == 0
    assert len(P.vertices) == math.comb(2 * k, 3)
    assert all(p.dim == 2 * k - 3 for p in P)


def test_quadrants_zero_column_and_bad_input():
    rng = np.random.default_rng(4)
    G = planar_grasp(rng, 2)
    G0 = np.hstack([G, np.zeros((3, 1))])
    Q, Q0 = rg.occupied_quadrants(G), rg.occupied_quadrants(G0)
    np.testing.assert_array_equal(Q0[:, -1], 0)  # zero column: coordinate is 0 on V
    assert {tuple(z) for z in Q0[:, :-1]} == {tuple(z) for z in Q}
    np.testing.assert_array_equal(rg.occupied_quadrants(G0, method="lp")[:, -1], 0)
    # the pieces force the free coordinate to 0: same vertices padded with a zero
    w = rng.normal(size=3)
    P, P0 = rg.bound_pieces(G, w), rg.bound_pieces(G0, w)
    assert same_set(P0.vertices, np.hstack([P.vertices, np.zeros((len(P.vertices), 1))]))
    with pytest.raises(ValueError, match="Gbar"):
        rg.occupied_quadrants(np.zeros((4, 6)))
    with pytest.raises(ValueError, match="method"):
        rg.occupied_quadrants(G, method="sweep")
    with pytest.raises(ValueError, match="method"):
        rg.occupied_quadrants(spatial_grasp(rng, 3, "point"), method="arrangement")
    with pytest.raises(ValueError, match="w"):
        rg.bound_pieces(G, np.zeros(6))
    with pytest.raises(ValueError, match="Gbar"):
        rg.bound_pieces(np.ones((3, 5)), np.zeros(3))  # rank 1
    with pytest.raises(ValueError, match="Gbar"):
        rg.bound_pieces(G[:, :2], np.zeros(3))


# ------------------------------------------------------- pieces: vertices are basic solutions


def _check_pieces_inequalities(P, rng):
    """A_nu, b_nu mean Z_j (E nu + x0)_j >= 0 on the facet list; vertices satisfy all D rows
    with at least m of them active."""
    m = P.null_dim
    nu = rng.normal(size=(4, m))
    for p in P:
        full = p.Z * (nu @ P.E.T + P.x0)
        np.testing.assert_allclose(nu @ p.A_nu.T + p.b_nu, full[:, p.facets], atol=1e-12)
        X = p.vertices
        np.testing.assert_allclose(X, p.vertices_nu @ P.E.T + P.x0, atol=1e-12)
        scale = 1 + np.abs(X).max()
        assert np.all(p.Z * X >= -1e-9 * scale)
        assert np.all((np.abs(X) <= 1e-9 * scale).sum(axis=1) >= m)


@pytest.mark.parametrize("k", [2, 3, 4, 5, pytest.param(6, marks=pytest.mark.slow)])
def test_f2_planar_vertices_are_basic_solutions(k):
    rng = np.random.default_rng(30 + k)
    G = planar_grasp(rng, k)
    w = rng.normal(size=3)
    P = rg.bound_pieces(G, w)
    assert same_set(P.vertices, basic_points(G, w))
    # E and x0 are the package's: U_w = {E nu + x0} solves G df = -w
    np.testing.assert_allclose(G @ P.x0, -w, atol=1e-12)
    np.testing.assert_allclose(G @ P.E, 0.0, atol=1e-12)
    _check_pieces_inequalities(P, rng)


@pytest.mark.parametrize(
    "k, model", [pytest.param(3, "point", marks=pytest.mark.slow), (2, "soft")]
)
def test_f2_spatial_vertices_are_basic_solutions(k, model):
    rng = np.random.default_rng(40 + k)
    G = spatial_grasp(rng, k, model)
    w = rng.normal(size=6)
    P = rg.bound_pieces(G, w)
    assert len(P) > 0 and len(P.ask_mismatch) == 0
    assert same_set(P.vertices, basic_points(G, w))
    _check_pieces_inequalities(P, rng)


@pytest.mark.parametrize("k", [2, 3, 4, 6])
def test_f2_stiffness_solutions_inside_bound(k):
    """sigma log-uniform over 6 decades: every stiffness solution is in conv(basic solutions)
    (HiGHS membership LP) and no random linear functional exceeds the bound's maximum."""
    rng = np.random.default_rng(50 + k)
    G = planar_grasp(rng, k)
    w = rng.normal(size=3)
    B = basic_points(G, w)
    sigma = 10.0 ** rng.uniform(-3, 3, size=(2000, G.shape[1]))
    X = np.asarray(rg.stiffness_solution(G, w, sigma))
    np.testing.assert_allclose(X @ G.T, -np.broadcast_to(w, (2000, 3)), atol=1e-9)
    for x in X[:15]:
        assert in_hull(x, B)
    C = rng.normal(size=(300, G.shape[1]))
    bmax = (B @ C.T).max(0)
    assert np.all((X @ C.T).max(0) <= bmax + 1e-9 * (1 + np.abs(bmax)))


# ---------------------------------------------------------- finite kappa: stiffness corners


@pytest.mark.parametrize("k", [2, 3, 4])
def test_f5_corners_dominate_box_samples(k):
    rng = np.random.default_rng(60 + k)
    G = planar_grasp(rng, k)
    w = rng.normal(size=3)
    C = rng.normal(size=(200, G.shape[1]))
    for kappa in (10.0, 1000.0):
        corners = np.asarray(rg.polyhedral_bound(G, w, stiffness_ratio=kappa).points)
        cmax = (corners @ C.T).max(0)
        sigma = rng.uniform(1.0, kappa, size=(3000, G.shape[1]))
        # include random faces of the box too (some sigma_j at the bounds)
        sigma[:1000] = np.where(rng.random((1000, G.shape[1])) < 0.5, 1.0, sigma[:1000])
        X = np.asarray(rg.stiffness_solution(G, w, sigma))
        assert np.all((X @ C.T).max(0) <= cmax + 1e-9 * (1 + np.abs(cmax)))


def test_f5_kappa_to_infinity_recovers_basic_maxima():
    rng = np.random.default_rng(7)
    G = planar_grasp(rng, 3)
    w = rng.normal(size=3)
    C = rng.normal(size=(100, 6))
    bmax = (basic_points(G, w) @ C.T).max(0)
    gaps = []
    for kappa in (1e1, 1e3, 1e5, 1e7, 1e9):
        cmax = (np.asarray(rg.polyhedral_bound(G, w, stiffness_ratio=kappa).points) @ C.T).max(0)
        assert np.all(cmax <= bmax + 1e-9 * (1 + np.abs(bmax)))  # corners lie in P
        gaps.append(np.max((bmax - cmax) / (1 + np.abs(bmax))))
    # monotone, and asymptotically O(1/kappa); slow on this grasp: 0.35 of the range at 1e3
    assert all(a > b for a, b in zip(gaps, gaps[1:]))
    assert gaps[-1] < 1e-4 and gaps[-1] < 0.03 * gaps[-2]


def test_corners_with_sigma1_fixed_are_not_enough():
    """An early design note said 2^(D-1) corners suffice by scale invariance; scale invariance only
    identifies the all-1 and all-kappa corners. Keeping only corners with sigma_1 = sigma_min
    misses maxima on random grasps (so rg.corner_patterns' 2^D - 1 are needed)."""
    rng = np.random.default_rng(8)
    shortfalls = []
    for _ in range(5):
        G = planar_grasp(rng, 3)
        w = rng.normal(size=3)
        pts = np.asarray(rg.polyhedral_bound(G, w, stiffness_ratio=10.0).points)
        half = rg.corner_patterns(6)[:, 0] == 0
        C = rng.normal(size=(100, 6))
        full, sub = (pts @ C.T).max(0), (pts[half] @ C.T).max(0)
        spread = full - (pts @ C.T).min(0)
        shortfalls.append(np.max((full - sub) / spread))
    assert min(shortfalls) > 0.05


# ---------------------------------------------------------------------------------- plots


def test_plot_pieces_dimensions():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from robustgrasp.plot import plot_pieces

    rng = np.random.default_rng(9)
    for k in (2, 3):
        P = rg.bound_pieces(planar_grasp(rng, k), rng.normal(size=3))
        ax = plot_pieces(P)
        if k == 2:  # m = 1: one line per piece
            assert len(ax.lines) == len(P)
        else:  # m = 3: one polytope per piece, faces = facets of its hull
            from scipy.spatial import ConvexHull

            ax.figure.canvas.draw()  # mplot3d projects the faces at draw time
            cols = [c for c in ax.collections if isinstance(c, Poly3DCollection)]
            assert len(cols) == len(P)
            for c, p in zip(cols, P):
                n_faces = len(np.unique(np.round(ConvexHull(p.vertices_nu).equations, 8), axis=0))
                assert len(c.get_paths()) == n_faces
        plt.close("all")
    # m = 2: five frictionless contacts, D = 5: C(4, 2) = 6 polygons
    a = rng.uniform(0, 2 * np.pi, 5)
    c = rg.Contacts.planar(
        rng.uniform(-1, 1, (5, 2)), np.stack([np.cos(a), np.sin(a)], 1), model="frictionless"
    )
    P = rg.bound_pieces(np.asarray(rg.grasp_matrix(c)), rng.normal(size=3))
    assert len(P) == 6 and all(p.dim == 2 for p in P)
    ax = plot_pieces(P)
    assert len(ax.patches) == 6
    plt.close("all")
