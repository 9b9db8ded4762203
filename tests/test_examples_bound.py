"""The paper's Examples 1, 2, 3 (and 5, 6) with concrete geometry, against its printed formulas.

Both routes are checked: the batched engine (``polyhedral_bound``, basic solutions, F2) and the
Appendix C analysis route (``bound_pieces``). References are the paper's closed forms, computed
here by hand, and independent determinants / brute-force vertex enumeration (the errata
for Example 3: 16 vertices, not 18).
"""

import itertools
import math

import numpy as np
import pytest

import robustgrasp as rg

S2 = math.sqrt(2.0)
S3 = math.sqrt(3.0)


# --------------------------------------------------------------------------------- geometry


def example1_grasp():
    """Ellipse x^2/4 + y^2 = 1; two fingers on its right side where the ellipse normal is at
    45 deg to the chord joining them (so the kernel is nu (1, 1, -1, 1), paper Example 1).

    The outward normal at (a, -b) is along (a/4, -b); it is (1, -1)/sqrt 2 when a = 4b, and
    a^2/4 + b^2 = 1 gives a = 4/sqrt 5, b = 1/sqrt 5. Inward normals n1 = (-1, 1)/sqrt 2 at
    x1 = (a, -b) and n2 = (-1, -1)/sqrt 2 at x2 = (a, b): then t1 + n1 = t2 - n2 = (0, sqrt 2),
    the chord direction.
    """
    a, b = 4 / math.sqrt(5), 1 / math.sqrt(5)
    points = np.array([[a, -b], [a, b]])
    normals = np.array([[-1.0, 1.0], [-1.0, -1.0]]) / S2
    return rg.Contacts.planar(points, normals, mu=2.0), b


def example2_grasp():
    """Ellipse x^2/4 + y^2 = 1 squeezed along its minor axis: x1 = (0, -1), x2 = (0, 1)."""
    points = np.array([[0.0, -1.0], [0.0, 1.0]])
    normals = np.array([[0.0, 1.0], [0.0, -1.0]])
    return rg.Contacts.planar(points, normals, mu=0.5)


def example3_grasp(rho=1.0, shift=0.0):
    """Three contacts at distance rho from the centre, 120 deg apart, normals through the centre
    (counter-clockwise order from the top, which makes the paper's E satisfy G E = 0).
    ``shift`` moves contact 1 along its tangent (finite kappa: corners)."""
    th = np.deg2rad(90.0 + 120.0 * np.arange(3))
    p = rho * np.stack([np.cos(th), np.sin(th)], axis=1)
    n = -p / rho
    p = p.copy()
    p[0] += shift * np.array([n[0, 1], -n[0, 0]])
    return rg.Contacts.planar(p, n, mu=1.0)


def distinct(X, tol=1e-9):
    keep = []
    for x in np.asarray(X):
        if not any(np.abs(x - y).max() <= tol * (1 + np.abs(x).max()) for y in keep):
            keep.append(x)
    return np.array(keep)


def same_set(A, B, tol=1e-8):
    A, B = distinct(A), distinct(B)
    if len(A) != len(B):
        return False
    d = np.abs(A[:, None, :] - B[None, :, :]).max(-1)
    scale = 1 + max(np.abs(A).max(), np.abs(B).max())
    return bool(np.all(d.min(1) <= tol * scale) and np.all(d.min(0) <= tol * scale))


def basic_points(G, w):
    B = rg.polyhedral_bound(G, w)
    return np.asarray(B.points)[np.asarray(B.valid)]


# ---------------------------------------------------------------------------- Examples 1, 5, 6


def test_example1_geometry_and_kernel():
    c, _ = example1_grasp()
    G = np.asarray(rg.grasp_matrix(c))
    k = np.array([1.0, 1.0, -1.0, 1.0])
    np.testing.assert_allclose(G @ k, 0.0, atol=1e-14)
    E = np.asarray(rg.null_space(G))
    assert E.shape == (4, 1)
    np.testing.assert_allclose(abs(E[:, 0] @ k) / np.linalg.norm(k), 1.0, rtol=1e-12)
    # contact points on the ellipse, normals are the ellipse's inward normals
    p, n = np.asarray(c.points), np.asarray(c.normals)
    np.testing.assert_allclose(p[:, 0] ** 2 / 4 + p[:, 1] ** 2, 1.0, rtol=1e-14)
    grad = np.stack([p[:, 0] / 4, p[:, 1]], axis=1)
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    np.testing.assert_allclose(n, -grad, atol=1e-14)
    # chord at 45 deg to t_i and n_i
    chord = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    for t_i, n_i in zip(np.asarray(c.tangents), n):
        np.testing.assert_allclose([abs(chord @ t_i), abs(chord @ n_i)], [1 / S2, 1 / S2])


def _example1_cases():
    _, rho = example1_grasp()
    f, tau = 2.0, 0.7
    # (name, w, paper's -G^+ w, half-length c of the nu-interval [-c, c] along (1,1,-1,1))
    c1, c6 = f / (2 * S2), tau / (2 * S2 * rho)
    return [
        ("ex1 push", np.array([f, 0.0, 0.0]), c1 * np.array([-1, 1, 1, 1.0]), c1),
        ("ex5 pull", np.array([-f, 0.0, 0.0]), c1 * np.array([1, -1, -1, -1.0]), c1),
        ("ex6 torque", np.array([0.0, 0.0, tau]), c6 * np.array([-1, 1, -1, -1.0]), c6),
    ]


@pytest.mark.parametrize("case", _example1_cases(), ids=lambda c: c[0])
def test_examples_1_5_6_segment(case):
    _, w, x0_paper, half = case
    c, _ = example1_grasp()
    G = np.asarray(rg.grasp_matrix(c))
    np.testing.assert_allclose(np.asarray(rg.particular_solution(G, w)), x0_paper, atol=1e-14)
    k = np.array([1.0, 1.0, -1.0, 1.0])
    ends = np.stack([x0_paper - half * k, x0_paper + half * k])  # the paper's segment P
    # engine route: the valid basic solutions are exactly the two endpoints
    assert same_set(basic_points(G, w), ends)
    # Appendix C route: one piece (a segment), the same two vertices
    P = rg.bound_pieces(G, w)
    assert len(P) == 1 and P[0].dim == 1
    assert same_set(P.vertices, ends)
    # the endpoints lie on two coordinate hyperplanes at once, so other occupied closed
    # quadrants touch P there: 0-dimensional faces, reported apart
    assert len(P.faces) >= 2 and all(p.dim == 0 for p in P.faces)
    assert same_set(np.concatenate([p.vertices for p in P.faces]), ends)
    # its sign vector: the interior signs of the paper's segment
    mid = x0_paper
    if np.all(mid != 0):
        np.testing.assert_array_equal(P[0].Z, np.sign(mid))


def test_example1_endpoints_explicit():
    """Example 1: P runs from (-f/sqrt2, 0, f/sqrt2, 0) to (0, f/sqrt2, 0, f/sqrt2)."""
    c, _ = example1_grasp()
    f = 3.0
    G = np.asarray(rg.grasp_matrix(c))
    P = rg.bound_pieces(G, np.array([f, 0.0, 0.0]))
    want = np.array([[-f / S2, 0, f / S2, 0], [0, f / S2, 0, f / S2]])
    assert same_set(P.vertices, want)
    # Delta f^n >= 0 along the whole segment: no contact breaks whatever the preload
    assert np.all(P.vertices[:, [1, 3]] >= -1e-12)


# --------------------------------------------------------------------------------- Example 2


def test_example2_vertical_force_segment():
    c = example2_grasp()
    G = np.asarray(rg.grasp_matrix(c))
    f = 1.5
    w = np.array([0.0, -f, 0.0])  # downward force at the centre
    np.testing.assert_allclose(
        np.asarray(rg.particular_solution(G, w)), f / 2 * np.array([0, 1, 0, -1.0]), atol=1e-14
    )
    E = np.asarray(rg.null_space(G))[:, 0]
    np.testing.assert_allclose(abs(E @ np.array([0, 1, 0, 1.0])) / S2, 1.0, rtol=1e-12)
    # endpoints (Df1n, Df2n) = (0, -f) and (f, 0), tangential parts zero
    want = np.array([[0, 0, 0, -f], [0, f, 0, 0.0]])
    assert same_set(basic_points(G, w), want)
    P = rg.bound_pieces(G, w)
    assert same_set(P.vertices, want)
    # U meets only the quadrant (Df1n, Df2n) = (+, -); the tangential signs are free (U lies in
    # Df^t = 0), so the quadrants met all hold copies of one segment, and one piece remains
    assert len(P) == 1 and P[0].dim == 1
    assert P[0].Z[1] == 1 and P[0].Z[3] == -1
    assert all(p.Z[1] == 1 and p.Z[3] == -1 for p in P.faces)


def test_example2_horizontal_force_single_point():
    c = example2_grasp()
    G = np.asarray(rg.grasp_matrix(c))
    f = 1.5
    w = np.array([f, 0.0, 0.0])
    x0 = f / 2 * np.array([-1, 0, 1, 0.0])
    np.testing.assert_allclose(np.asarray(rg.particular_solution(G, w)), x0, atol=1e-14)
    assert same_set(basic_points(G, w), x0[None])
    P = rg.bound_pieces(G, w)
    assert len(P) == 1 and P[0].dim == 0  # U only touches the boundary of V
    assert P.met.sum() >= 2  # it touches several closed quadrants, all at the same point
    assert same_set(P.vertices, x0[None])


def test_example2_quadrants_parallel_normals():
    """Antiparallel normal columns: one great circle; Z_n2 = -Z_n1 in every occupied quadrant,
    and the three distinct planes are in general position: 8 cells."""
    G = np.asarray(rg.grasp_matrix(example2_grasp()))
    Q = rg.occupied_quadrants(G)
    assert len(Q) == 8
    assert np.all(Q[:, 1] == -Q[:, 3])
    # brute force: signs of G^T q over many random q
    q = np.random.default_rng(5).normal(size=(20000, 3))
    Zs = np.unique(np.sign(q @ G).astype(np.int8), axis=0)
    assert {tuple(z) for z in Zs} == {tuple(z) for z in Q}


# --------------------------------------------------------------------------------- Example 3


TAU, RHO = 1.0, 1.0
# The paper's six quadrants K1..K6 with the spurious 7th sign of the OCR'd K1, K2, K6 removed
# (the inequalities printed for K1 fix its six signs).
PAPER_K = np.array(
    [
        [-1, 1, -1, -1, -1, -1],
        [-1, -1, -1, 1, -1, -1],
        [-1, -1, -1, -1, -1, 1],
        [-1, -1, -1, 1, -1, 1],
        [-1, 1, -1, -1, -1, 1],
        [-1, 1, -1, 1, -1, -1],
    ]
)
PAPER_E = np.array(
    [[0, -1, 1], [0, S3, S3], [1, 0, -1], [S3, 0, S3], [-1, 1, 0], [S3, S3, 0]], dtype=float
)


@pytest.fixture(scope="module")
def ex3():
    G = np.asarray(rg.grasp_matrix(example3_grasp(RHO)))
    w = np.array([0.0, 0.0, TAU])
    return G, w, rg.bound_pieces(G, w)


def test_example3_kernel_and_particular(ex3):
    G, w, _ = ex3
    np.testing.assert_allclose(G @ PAPER_E, 0.0, atol=1e-14)
    np.testing.assert_allclose(
        np.asarray(rg.particular_solution(G, w)),
        -TAU / (3 * RHO) * np.array([1, 0, 1, 0, 1, 0.0]),
        atol=1e-14,
    )


def test_example3_counts(ex3):
    G, w, P = ex3
    assert len(rg.occupied_quadrants(G)) == 24  # of 64; the generic count would be 32
    assert len(P) == 6 and int(P.met.sum()) == 6
    assert {tuple(p.Z) for p in P} == {tuple(z) for z in PAPER_K}
    assert len(P.vertices) == 16
    assert len(P.ask_mismatch) == 0
    np.testing.assert_allclose(np.abs(P.vertices).max(), 2 / S3 * TAU / RHO, rtol=1e-12)
    # and the number the paper prints for it, independently of the closed form above
    np.testing.assert_allclose(np.abs(P.vertices).max() * RHO / TAU, 1.1547, atol=1e-4)


def test_example3_why_16_not_18(ex3):
    G, w, P = ex3
    # 4 of the C(6,3) = 20 coordinate triples are singular: independent determinants
    dets = np.array([np.linalg.det(G[:, list(S)]) for S in itertools.combinations(range(6), 3)])
    singular = np.abs(dets) < 1e-12
    assert singular.sum() == 4
    B = rg.polyhedral_bound(G, w)
    np.testing.assert_array_equal(np.asarray(B.dropped), singular)
    # the three normal lines are concurrent (all through the centre): {n1, n2, n3} is singular
    S_all = list(itertools.combinations(range(6), 3))
    assert singular[S_all.index((1, 3, 5))]
    # the 16 non-singular supports give 16 distinct basic solutions = the vertices of P
    assert len(distinct(basic_points(G, w))) == 16
    assert same_set(basic_points(G, w), P.vertices)
    # each of the 6 pieces has 6 vertices, and -G^+ w is a vertex of all six
    x0 = np.asarray(rg.particular_solution(G, w))
    for p in P:
        assert len(p.vertices) == 6 and p.dim == 3
        assert np.abs(p.vertices - x0).max(axis=1).min() < 1e-12
    # 6 x 6 = 36 vertex incidences over 16 distinct points; x0 alone accounts for 6 of them,
    # so counting "vertices per piece" (or per quadrant) cannot give 18
    allv = np.concatenate([p.vertices for p in P])
    assert len(allv) == 36 and len(distinct(allv)) == 16
    counts = [sum(np.abs(p.vertices - v).max(1).min() < 1e-12 for p in P) for v in distinct(allv)]
    assert sum(counts) == 36 and max(counts) == 6 and min(counts) >= 1


def test_example3_printed_K1_inequalities(ex3):
    """The paper's six inequalities for P cap K1 (in its own E basis) describe our K1 piece."""
    G, w, P = ex3
    c = TAU / (3 * RHO)
    x0p = -c * np.array([1, 0, 1, 0, 1, 0.0])
    Z = PAPER_K[0]
    # brute-force vertices of {nu : Z_j (E_p nu + x0)_j >= 0} in the paper's coordinates
    verts = []
    for T in itertools.combinations(range(6), 3):
        A = PAPER_E[list(T)]
        if abs(np.linalg.det(A)) < 1e-12:
            continue
        nu = np.linalg.solve(A, -x0p[list(T)])
        if np.all(Z * (PAPER_E @ nu + x0p) >= -1e-12):
            verts.append(PAPER_E @ nu + x0p)
    ours = next(p for p in P if tuple(p.Z) == tuple(Z))
    assert same_set(np.array(verts), ours.vertices)
    # our A_nu, b_nu mean Z_j (E nu + x0)_j >= 0 for the listed facets
    nu = np.random.default_rng(0).normal(size=(5, 3))
    lhs = nu @ ours.A_nu.T + ours.b_nu
    full = Z * (nu @ P.E.T + P.x0)
    np.testing.assert_allclose(lhs, full[:, ours.facets], atol=1e-14)


def test_example3_perturbed_kappa(ex3):
    """Finite kappa: moving one contact by 1e-6 leaves the kappa = 100 bound unchanged and makes the
    kappa = inf bound explode (a near-singular support, the near-concurrent normals)."""
    G, w, _ = ex3
    Gp = np.asarray(rg.grasp_matrix(example3_grasp(RHO, shift=1e-6)))
    m100 = np.abs(np.asarray(rg.polyhedral_bound(G, w, stiffness_ratio=100.0).points)).max()
    m100p = np.abs(np.asarray(rg.polyhedral_bound(Gp, w, stiffness_ratio=100.0).points)).max()
    assert abs(m100p - m100) <= 1e-4 * m100
    assert m100 <= 2 / S3 * TAU / RHO + 1e-12  # corner solutions lie in P
    Bp = rg.polyhedral_bound(Gp, w)
    # The shift moves contact 1 along its own tangent line: the normal lines are no longer
    # concurrent, so {n1, n2, n3} is kept (its Hadamard ratio is no longer ~0), while the two
    # singular triples that use t1 but not n1 stay singular (the t1 line is unchanged).
    S_all = [tuple(S) for S in rg.support_indices(6, 3)]
    dropped = {S for S, d in zip(S_all, np.asarray(Bp.dropped)) if d}
    assert dropped == {(0, 2, 5), (0, 3, 4)}
    assert np.abs(np.asarray(Bp.points)).max() > 1e4 * TAU / RHO
    # and the analysis route sees the same explosion
    Pp = rg.bound_pieces(Gp, w)
    assert np.abs(Pp.vertices).max() > 1e4 * TAU / RHO
    assert same_set(Pp.vertices, basic_points(Gp, w), tol=1e-6)
