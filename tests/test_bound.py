"""The bound engine: linearity in w, containment of stiffness solutions, gradients, dtypes, jit."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference  # tests/reference.py: float64 numpy + HiGHS, no library internals
import robustgrasp as rg


def example3(shift=0.0):
    ang = np.deg2rad([90.0, 210.0, 330.0])
    p = np.stack([np.cos(ang), np.sin(ang)], 1)
    n = -p.copy()
    p[0, 0] += shift
    return rg.Contacts.planar(p, n, mu=0.5)


def random_planar(rng, k):
    p = rng.normal(size=(k, 2))
    n = -p + 0.5 * rng.normal(size=(k, 2))
    return rg.Contacts.planar(p, n, mu=0.5)


def test_stiffness_solution_solves_equilibrium_and_is_linear(rng):
    G = rg.grasp_matrix(random_planar(rng, 3))
    sigma = 10 ** rng.uniform(-3, 3, size=6)
    w1, w2 = rng.normal(size=3), rng.normal(size=3)
    f1 = rg.stiffness_solution(G, w1, sigma)
    np.testing.assert_allclose(G @ f1, -w1, atol=1e-10)
    f12 = rg.stiffness_solution(G, 2 * w1 - 3 * w2, sigma)
    np.testing.assert_allclose(f12, 2 * f1 - 3 * rg.stiffness_solution(G, w2, sigma), atol=1e-10)
    # the stiffness form: it is in V, i.e. -Sigma G^T qdot for some qdot
    qdot = np.linalg.lstsq(-(sigma[:, None] * np.asarray(G).T), np.asarray(f1), rcond=None)[0]
    np.testing.assert_allclose(-(sigma[:, None] * np.asarray(G).T) @ qdot, f1, atol=1e-10)


@pytest.mark.parametrize("k", [3, 4, 5])
def test_no_linear_functional_exceeds_bound_max(rng, k):
    """Sampled stiffness solutions never exceed the bound's max along random directions."""
    G = rg.grasp_matrix(random_planar(rng, k))
    w = rng.normal(size=3)
    B = rg.polyhedral_bound(G, w)
    pts = np.asarray(B.points)[np.asarray(B.valid)]
    sig = 10 ** rng.uniform(-3, 3, size=(4000, 2 * k))
    F = np.asarray(rg.stiffness_solution(G, w, sig))
    L = rng.normal(size=(200, 2 * k))
    assert np.all((F @ L.T).max(0) <= (pts @ L.T).max(0) + 1e-9)


def test_bound_points_lie_in_P(rng):
    """Every valid point is in U_w and in the closure of V (a limit of stiffness solutions)."""
    G = rg.grasp_matrix(random_planar(rng, 3))
    w = rng.normal(size=3)
    B = rg.polyhedral_bound(G, w)
    S = B.supports
    for n in np.flatnonzero(np.asarray(B.valid))[:8]:
        b = np.asarray(B.points[n])
        np.testing.assert_allclose(G @ b, -w, atol=1e-10)
        sig = np.full(6, 1e-9)
        sig[S[n]] = 1.0
        np.testing.assert_allclose(rg.stiffness_solution(G, w, sig), b, atol=1e-6)


def test_spatial_bound_contains_stiffness_solutions(rng):
    p = rng.normal(size=(3, 3))
    c = rg.Contacts.spatial(p, -p + 0.3 * rng.normal(size=(3, 3)), mu=0.5)
    G = rg.grasp_matrix(c)
    w = rng.normal(size=6)
    B = rg.polyhedral_bound(G, w)
    assert B.points.shape == (84, 9)
    pts = np.asarray(B.points)[np.asarray(B.valid)]
    F = np.asarray(rg.stiffness_solution(G, w, 10 ** rng.uniform(-3, 3, size=(3000, 9))))
    L = rng.normal(size=(100, 9))
    assert np.all((F @ L.T).max(0) <= (pts @ L.T).max(0) + 1e-8)


def test_finite_ratio_corners_dominate_box_samples(rng):
    G = rg.grasp_matrix(random_planar(rng, 3))
    w = rng.normal(size=3)
    for kappa in (3.0, 100.0):
        B = rg.polyhedral_bound(G, w, stiffness_ratio=kappa)
        assert B.points.shape == (63, 6) and bool(B.valid.all())
        F = np.asarray(rg.stiffness_solution(G, w, rng.uniform(1, kappa, size=(5000, 6))))
        L = rng.normal(size=(100, 6))
        assert np.all((F @ L.T).max(0) <= (np.asarray(B.points) @ L.T).max(0) + 1e-10)
    Binf = rg.polyhedral_bound(G, w)
    ref = np.abs(Binf.points).max()
    gaps = [
        ref - np.abs(rg.polyhedral_bound(G, w, stiffness_ratio=kap).points).max()
        for kap in (1e2, 1e4, 1e6, 1e8)
    ]
    assert all(g >= -1e-9 for g in gaps)  # corners stay inside the kappa = inf bound
    assert all(a > b for a, b in zip(gaps, gaps[1:]))  # and approach it as kappa grows
    assert gaps[-1] < 1e-4 * ref


def test_example3_drops_exactly_the_four_singular_supports():
    B = rg.polyhedral_bound(rg.grasp_matrix(example3()), jnp.array([0.0, 0.0, 1.0]))
    dropped = [tuple(s) for s in np.asarray(B.supports)[np.asarray(B.dropped)]]
    # triples of coordinates whose lines of action are concurrent: three normals (through the
    # centre) and the three tangents (x, at each contact, through the same point at infinity?)
    assert len(dropped) == 4
    assert (1, 3, 5) in dropped  # the three normals meet at the centre
    assert float(np.abs(B.points).max()) == pytest.approx(2 / np.sqrt(3), rel=1e-12)


def test_example3_shift_kappa_continuity():
    w = jnp.array([0.0, 0.0, 1.0])
    ref = np.abs(rg.polyhedral_bound(rg.grasp_matrix(example3()), w, 100.0).points).max()
    sh = np.abs(rg.polyhedral_bound(rg.grasp_matrix(example3(1e-6)), w, 100.0).points).max()
    assert sh == pytest.approx(ref, rel=1e-4)
    big = np.abs(rg.polyhedral_bound(rg.grasp_matrix(example3(1e-6)), w).points).max()
    assert big > 1e4  # a near-singular support is kept: the kappa = inf bound explodes


def test_gradient_of_bound_extreme_vs_finite_differences(rng, fd_grad):
    c = random_planar(rng, 3)
    w = jnp.asarray(rng.normal(size=3))
    d = jnp.asarray(rng.normal(size=6))
    n = c.normals

    def f(p):
        G = rg.grasp_matrix(rg.Contacts.planar(p, n, mu=0.5))
        return jnp.max(rg.polyhedral_bound(G, w).points @ d)

    p = c.points
    g = jax.grad(f)(p)
    np.testing.assert_allclose(g, fd_grad(f, p), rtol=1e-5, atol=1e-6)
    # and w.r.t. normals, for finite kappa
    def fn(nn):
        G = rg.grasp_matrix(rg.Contacts.planar(p, nn, mu=0.5))
        return jnp.max(rg.polyhedral_bound(G, w, 10.0).points @ d)

    gn = jax.grad(fn)(n)
    np.testing.assert_allclose(gn, fd_grad(fn, n), rtol=1e-5, atol=1e-6)


def test_gradients_finite_at_singular_supports():
    c = example3()
    w = jnp.array([0.0, 0.0, 1.0])

    def f(p):
        G = rg.grasp_matrix(rg.Contacts.planar(p, c.normals, mu=0.5))
        return jnp.sum(jnp.abs(rg.polyhedral_bound(G, w).points))

    g = jax.grad(f)(c.points)
    assert np.all(np.isfinite(g))
    # a rank-deficient grasp (all normals concurrent, frictionless): eagerly a clear error;
    # under jit (no value checks) no valid support and no NaN
    cf = rg.Contacts.planar(c.points, c.normals, model="frictionless")
    with pytest.raises(ValueError, match="rank deficient"):
        rg.polyhedral_bound(rg.grasp_matrix(cf), w)
    B = jax.jit(lambda G: rg.polyhedral_bound(G, w))(rg.grasp_matrix(cf))
    assert bool(B.rank_deficient)
    gf = jax.jit(jax.grad(
        lambda p: jnp.sum(
            rg.polyhedral_bound(
                rg.grasp_matrix(rg.Contacts.planar(p, c.normals, model="frictionless")), w
            ).points
        )
    ))(c.points)
    assert np.all(np.isfinite(gf))


def test_batched_wrenches_and_vmap_over_grasps(rng):
    P = jnp.asarray(rng.normal(size=(6, 3, 2)))
    W = jnp.asarray(rng.normal(size=(4, 2, 3)))

    def one(p):
        return rg.polyhedral_bound(rg.grasp_matrix(rg.Contacts.planar(p, -p, mu=0.5)), W).points

    out = jax.jit(jax.vmap(one))(P)
    assert out.shape == (6, 4, 2, 20, 6)
    G = np.asarray(rg.grasp_matrix(rg.Contacts.planar(P[2], -P[2], mu=0.5)))
    B = rg.polyhedral_bound(G, W[1, 0])
    np.testing.assert_allclose(out[2, 1, 0], B.points, atol=1e-12)
    # the same maps in a plain numpy loop (the benchmark's baseline)
    S = rg.support_indices(6, 3)
    for n, s in enumerate(S[:5]):
        if B.valid[n]:
            x = -np.linalg.solve(G[:, s], np.asarray(W[1, 0]))
            np.testing.assert_allclose(np.asarray(B.points[n])[s], x, atol=1e-10)


def test_float32_engine_agrees_with_float64(rng, float32):
    p = rng.normal(size=(3, 2))
    n = -p + 0.4 * rng.normal(size=(3, 2))
    c32 = rg.Contacts.planar(p, n, mu=0.5)
    assert c32.points.dtype == jnp.float32
    B = rg.polyhedral_bound(rg.grasp_matrix(c32), jnp.ones(3, jnp.float32))
    assert B.points.dtype == jnp.float32
    prob = reference.Problem(reference.Grasp.from_contacts(c32),
                             reference.Wrenches(vertices=np.ones((1, 3))))
    ref = np.abs(prob.points()).max()  # float64, from the independent reference
    assert float(np.abs(B.points).max()) == pytest.approx(ref, rel=1e-3)


def test_no_recompilation_on_second_call(rng):
    f = jax.jit(lambda G, w: rg.polyhedral_bound(G, w).points)
    G = rg.grasp_matrix(random_planar(rng, 3))
    f(G, jnp.ones(3)).block_until_ready()
    n0 = f._cache_size()
    f(G * 2.0, jnp.zeros(3)).block_until_ready()
    assert f._cache_size() == n0 == 1


def test_bad_bound_input():
    G = rg.grasp_matrix(example3())
    with pytest.raises(ValueError, match="w"):
        rg.polyhedral_bound(G, jnp.ones(4))
    with pytest.raises(ValueError, match="Gbar"):
        rg.polyhedral_bound(jnp.ones((3, 2)), jnp.ones(3))
    with pytest.raises(ValueError, match="stiffness_ratio"):
        rg.polyhedral_bound(G, jnp.ones(3), stiffness_ratio=0.5)
    with pytest.raises(ValueError, match="sigma"):
        rg.stiffness_solution(G, jnp.ones(3), jnp.ones(5))
    assert math.isinf(rg.polyhedral_bound(G, jnp.ones(3)).stiffness_ratio)


def _numpy_basic_solutions(G, w):
    """Independent reference: every support's -G_S^{-1} w by numpy's LU solve, and the
    nondimensional Hadamard ratio of each support (torque row over the largest moment arm)."""
    G = np.asarray(G, np.float64)
    r, D = G.shape
    f = np.linalg.norm(G[:2], axis=0)
    arm = np.where(f > 0, np.abs(G[2]) / np.where(f > 0, f, 1.0), 0.0)
    L = arm.max() if arm.max() > 0 else 1.0
    Gh = G * np.array([1.0, 1.0, 1.0 / L])[:, None]
    sols, had = [], []
    for S in itertools.combinations(range(D), r):
        M = Gh[:, S]
        had.append(abs(np.linalg.det(M)) / np.prod(np.linalg.norm(M, axis=0)))
        x = np.zeros((len(w), D))
        if had[-1] > 1e-13:
            x[:, S] = -np.linalg.solve(G[:, S], w.T).T
        sols.append(x)
    return np.stack(sols, 1), np.array(had)


def test_planar_bound_on_the_user_path_matches_numpy_solves(rng):
    """jit(vmap(Contacts -> G-bar -> bound)): every valid point is numpy's basic solution (to
    round-off times the support's conditioning), the valid set is numpy's, and invalid slots
    repeat the first valid support's points; Example 3 (concurrent lines) drops its singular
    supports, and a 1e-6 shift of it brings them back as huge vertices."""
    W = np.array([[a, b, 0.1 * c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    ang = np.deg2rad([90.0, 210.0, 330.0])
    pe = np.stack([np.cos(ang), np.sin(ang)], 1)
    p = rng.normal(size=(40, 3, 2))
    n = -p + 0.5 * rng.normal(size=p.shape)
    p[0], n[0] = pe, -pe
    p[1], n[1] = pe, -pe
    p[1, 0, 0] += 1e-6
    f = jax.jit(jax.vmap(lambda p, n: rg.polyhedral_bound(
        rg.grasp_matrix(rg.Contacts.planar(p, n, mu=0.5)), jnp.asarray(W))))
    B = f(jnp.asarray(p), jnp.asarray(n))
    for g in range(len(p)):
        # G-bar by hand from the frame rule t = (n_y, -n_x): columns (t, p x t), (n, p x n)
        nn = n[g] / np.linalg.norm(n[g], axis=1, keepdims=True)
        t = np.stack([nn[:, 1], -nn[:, 0]], 1)
        cols = [[d[0], d[1], p[g, i, 0] * d[1] - p[g, i, 1] * d[0]]
                for i in range(3) for d in (t[i], nn[i])]
        G = np.array(cols).T
        c = rg.Contacts.planar(p[g], n[g], mu=0.5)
        np.testing.assert_allclose(np.asarray(rg.grasp_matrix(c)), G, rtol=0, atol=1e-14)
        ref, had = _numpy_basic_solutions(G, W)
        valid = np.asarray(B.valid[g, 0])
        assert np.array_equal(valid, had > rg.singular_tol(np.float64)), g
        pts = np.asarray(B.points[g])  # (8, N, D)
        scale = np.abs(ref).max()
        for s in np.flatnonzero(valid):
            np.testing.assert_allclose(pts[:, s], ref[:, s], rtol=0, atol=1e-14 * scale / had[s])
        first = np.flatnonzero(valid)[0]
        for s in np.flatnonzero(~valid):
            np.testing.assert_array_equal(pts[:, s], pts[:, first])
    assert int((~np.asarray(B.valid[0, 0])).sum()) == 4  # Example 3: concurrent supports
    assert int((~np.asarray(B.valid[1, 0])).sum()) == 2  # the shift frees two of them
    assert float(np.abs(B.points[1]).max()) > 1e5
