"""Batch-last spatial preload kernels against independent references written here.

References: the bound points are enumerated by plain numpy in this file (every 6-column support
of G-bar, or every stiffness corner sigma in {1, kappa}^D, times every vertex of W), the preload
LP is solved by scipy HiGHS and the exact-cone SOCP by cvxpy + Clarabel.
"""

import dataclasses
import itertools
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

import robustgrasp as rg
from robustgrasp._soa_lp import solve_lp_soa
from robustgrasp._soa_spatial import spatial_preload_batch

W6 = rg.WrenchSet.box([-2.0, -2.0, -2.0, -0.05, -0.05, -0.05], [2.0, 2.0, 2.0, 0.05, 0.05, 0.05])
SING = 1e3 * np.finfo(np.float64).eps  # supports with |det| / prod ||g|| below this are singular


# ----------------------------------------------------------------------------- references
def np_frames(normals):
    """Right-handed frames (t1, t2, n): t1 from the world axis least aligned with n."""
    n = normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    ref = np.eye(3)[np.argmin(np.abs(n) + np.array([0.0, 1e-9, 2e-9]), axis=-1)]
    t1 = ref - np.sum(ref * n, -1, keepdims=True) * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return np.stack([t1, np.cross(n, t1), n], -1)


def np_gbar(p, F):
    cols = []
    for i in range(len(p)):
        for c in range(3):
            d = F[i][:, c]
            cols.append(np.concatenate([d, np.cross(p[i], d)]))
    return np.array(cols).T


def np_bound_maps(G, kappa):
    """Matrices A_n (D, 6): bound point n is A_n w (basic solutions or stiffness corners)."""
    D = G.shape[1]
    maps = []
    if math.isinf(kappa):
        for S in itertools.combinations(range(D), 6):
            GS = G[:, S]
            if abs(np.linalg.det(GS)) <= SING * np.prod(np.linalg.norm(GS, axis=0)):
                continue
            A = np.zeros((D, 6))
            A[list(S)] = -np.linalg.inv(GS)
            maps.append(A)
    else:
        for bits in itertools.product((1.0, kappa), repeat=D):
            s = np.array(bits)
            maps.append(-(s[:, None] * G.T) @ np.linalg.inv(G @ (s[:, None] * G.T)))
    return np.array(maps)


def np_pyramid(mu, p, normal_rows):
    k = len(mu)
    rows = []
    for i in range(k):
        for j in range(p):
            phi = 2 * math.pi * j / p
            r = np.zeros(3 * k)
            r[3 * i: 3 * i + 3] = [-math.cos(phi), -math.sin(phi), mu[i] * math.cos(math.pi / p)]
            rows.append(r)
        if normal_rows:
            r = np.zeros(3 * k)
            r[3 * i + 2] = 1.0
            rows.append(r)
    return np.array(rows)


def np_support(W, dirs):
    if W.is_polytope:
        return np.max(dirs @ np.asarray(W.vertices, float).T, axis=-1)
    c, L = np.asarray(W.center, float), np.asarray(W.shape, float)
    return dirs @ c + np.linalg.norm(dirs @ L, axis=-1)


def highs_preload(p, F, mu, W, kappa, objective, facets=8, include_unloaded=True):
    """The pyramid preload LP from the enumerated bound maps, by HiGHS: (value, status)."""
    k = len(p)
    D = 3 * k
    G = np_gbar(p, F)
    A = np_bound_maps(G, kappa)
    C = np_pyramid(mu, facets, bool(np.any(np.asarray(mu) <= 0)))
    dirs = -np.einsum("ndr,ld->nlr", A, C)  # -A_n^T C_l
    c = np.max(np_support(W, dirs), axis=0)
    if include_unloaded:
        c = np.maximum(c, 0.0)
    nv = D + (objective == "max")
    rows = [np.concatenate([r, np.zeros(nv - D)]) for r in C]
    rhs = list(c)
    cost = np.zeros(nv)
    if objective == "max":
        cost[D] = 1.0
        for i in range(k):
            r = np.zeros(nv)
            r[3 * i + 2], r[D] = -1.0, 1.0
            rows.append(r)
            rhs.append(0.0)
    else:
        cost[2:D:3] = 1.0
    res = linprog(cost, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.concatenate([G, np.zeros((6, nv - D))], 1), b_eq=np.zeros(6),
                  bounds=[(None, None)] * nv, method="highs")
    return (res.fun if res.status == 0 else math.inf), res.status


def hull_vertices(P):
    """The extreme points of conv(P) (3-D; every distinct point when qhull refuses a flat set).

    f + b lies in a convex cone for every b in P iff it does for every b in conv(P), i.e. for
    its vertices: the SOCP keeps only those (it is the same problem, with far fewer cones).
    """
    from scipy.spatial import ConvexHull, QhullError

    P = np.unique(P, axis=0)
    if len(P) <= 8:
        return P
    try:
        return P[ConvexHull(P).vertices]
    except QhullError:
        return P


def clarabel_exact(p, F, mu, W, kappa, objective):
    """The exact Coulomb-cone SOCP over every bound point, by cvxpy + Clarabel."""
    import cvxpy as cp

    k = len(p)
    G = np_gbar(p, F)
    A = np_bound_maps(G, kappa)
    pts = np.einsum("ndr,jr->njd", A, np.asarray(W.vertices, float)).reshape(-1, 3 * k)
    f = cp.Variable(3 * k)
    cons = [G @ f == 0]
    for i in range(k):
        X = f[3 * i: 3 * i + 3][None, :] + hull_vertices(pts[:, 3 * i: 3 * i + 3])
        cons.append(cp.norm(X[:, :2], axis=1) <= mu[i] * X[:, 2])
        cons.append(cp.norm(f[3 * i: 3 * i + 2]) <= mu[i] * f[3 * i + 2])
    obj = cp.max(f[2::3]) if objective == "max" else cp.sum(f[2::3])
    prob = cp.Problem(cp.Minimize(obj), cons)
    # tight tolerances: at Clarabel's defaults (1e-8) a k = 4 grasp came out 1.8e-5 above the
    # optimum (its point then had slack 4e-4 N to spare)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return prob.value if prob.status == "optimal" else math.inf


def grasps(rng, B, k, radius=(0.04, 0.03, 0.02), spread=0.15):
    """Contacts on an ellipsoid-like surface with perturbed inward normals."""
    d = rng.normal(size=(B, k, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    p = d * np.asarray(radius)
    n = -d + spread * rng.normal(size=(B, k, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return p, n, np_frames(n)


def check_against_highs(p, F, mu, W, kappa, objective, res, rtol=1e-7):
    for b in range(len(p)):
        ref, st = highs_preload(p[b], F[b], mu[b], W, kappa, objective)
        got = float(res.value[b])
        if math.isinf(ref):
            assert int(res.status[b]) == rg.PreloadStatus.INFEASIBLE, (b, ref, got)
            assert not bool(res.feasible[b])
        else:
            assert int(res.status[b]) == rg.PreloadStatus.OPTIMAL, (b, ref, got)
            assert abs(got - ref) <= rtol * max(1.0, abs(ref)), (b, ref, got)


# ----------------------------------------------------------------------------- the LP solver
def test_lp_solver_matches_highs(rng):
    B, L, m = 96, 30, 6
    A = rng.normal(size=(B, L, m))
    xf = rng.normal(size=(B, m))
    b = np.einsum("blm,bm->bl", A, xf) - rng.uniform(0, 1, (B, L))
    y = rng.uniform(0, 1, (B, L)) * (rng.uniform(size=(B, L)) < 0.3)
    c = np.einsum("blm,bl->bm", A, y) + 1e-3 * rng.normal(size=(B, m))
    # the first 12 are infeasible: a_0 x >= 1 and -a_0 x >= 0
    A[:12, 1] = -A[:12, 0]
    b[:12, 0], b[:12, 1] = 1.0, 0.0
    sol = jax.jit(solve_lp_soa)(jnp.asarray(c.T), jnp.asarray(np.moveaxis(A, 0, -1)),
                                jnp.asarray(b.T))
    for i in range(B):
        r = linprog(c[i], A_ub=-A[i], b_ub=-b[i], bounds=[(None, None)] * m, method="highs")
        if r.status == 2:
            assert int(sol.status[i]) == 1 and np.isinf(float(sol.value[i]))
        elif r.status == 0:
            assert int(sol.status[i]) == 0, i
            np.testing.assert_allclose(float(sol.value[i]), r.fun, rtol=1e-9, atol=1e-9)
            x = np.asarray(sol.x[:, i])
            assert np.all(A[i] @ x >= b[i] - 1e-8 * (1 + np.abs(b[i])))
        else:  # unbounded: not certified optimal
            assert int(sol.status[i]) != 0


# ----------------------------------------------------------------------------- pyramid LP
@pytest.mark.parametrize("k,kappa,objective", [(3, math.inf, "max"), (3, 10.0, "sum"),
                                               (4, math.inf, "sum")])
def test_pyramid_matches_highs(rng, k, kappa, objective):
    B = 6
    p, n, F = grasps(rng, B, k)
    mu = np.full((B, k), 0.8)
    res = spatial_preload_batch(p, n, F, mu, W6, kappa, objective)
    assert np.sum(np.asarray(res.status) == 0) >= 2  # the batch is not all infeasible
    check_against_highs(p, F, mu, W6, kappa, objective, res)
    # forces: an equilibrium satisfying every robust row
    for b in np.flatnonzero(np.asarray(res.feasible)):
        f = np.asarray(res.forces[b])
        G = np_gbar(p[b], F[b])
        assert np.linalg.norm(G @ f) <= 1e-8 * (1 + np.linalg.norm(f))
        assert np.isclose(np.max(f[2::3]) if objective == "max" else np.sum(f[2::3]),
                          float(res.value[b]))


@pytest.mark.parametrize("kind", ["polytope", "ellipsoid"])
def test_other_wrench_sets(rng, kind):
    B, k = 5, 3
    p, n, F = grasps(rng, B, k)
    mu = np.full((B, k), 0.6)
    if kind == "polytope":
        W = rg.WrenchSet.from_vertices(rng.uniform(-1, 1, (7, 6)) * np.array([1, 1, 1, .02, .02,
                                                                              .02]))
    else:
        M = np.diag([1.0, 1.0, 1.0, 4e-4, 4e-4, 4e-4])
        W = rg.WrenchSet.ellipsoid(np.array([0, 0, -0.5, 0, 0, 0]), M)
    res = spatial_preload_batch(p, n, F, mu, W, math.inf, "sum")
    check_against_highs(p, F, mu, W, math.inf, "sum", res)


def test_degenerate_cases(rng):
    """mu = 0 contacts, infeasible grasps, repeated contacts, near-singular supports, kappa=1e6."""
    k = 4
    p, n, F = grasps(rng, 6, k)
    mu = np.full((6, k), 0.5)
    mu[0, 1] = 0.0  # a frictionless-like point contact: its tangential bound forces cannot be held
    p[1] = p[1, :1] * np.ones((k, 1)) + 1e-3 * rng.normal(size=(k, 3))  # clustered: infeasible
    p[2, 3], n[2, 3] = p[2, 2], n[2, 2]  # two identical contacts: singular supports
    F[2] = np_frames(n[2])
    # a symmetric grasp (contacts on the axes) moved by 1e-7: near-singular supports
    p[3] = np.array([[0.04, 0, 0], [-0.04, 0, 0], [0, 0.03, 0], [0, -0.03, 1e-7]])
    n[3] = -p[3] / np.linalg.norm(p[3], axis=-1, keepdims=True)
    F[3] = np_frames(n[3])
    res = spatial_preload_batch(p, n, F, mu, W6, math.inf, "max")
    check_against_highs(p, F, mu, W6, math.inf, "max", res, rtol=1e-6)
    assert int(res.status[1]) == rg.PreloadStatus.INFEASIBLE
    assert np.isinf(float(res.value[1])) and np.all(np.isnan(np.asarray(res.forces[1])))
    # kappa = 1e6 is close to (and never above) kappa = inf
    p3, n3, F3 = grasps(rng, 3, 3)
    mu3 = np.full((3, 3), 0.5)
    big = spatial_preload_batch(p3, n3, F3, mu3, W6, 1e6, "sum")
    check_against_highs(p3, F3, mu3, W6, 1e6, "sum", big, rtol=1e-6)


def test_float32(rng, float32):
    k = 3
    p, n, F = grasps(rng, 6, k)
    mu = np.full((6, k), 0.8)
    res = spatial_preload_batch(p.astype(np.float32), n.astype(np.float32),
                                F.astype(np.float32), mu, W6, 10.0, "max")
    assert res.value.dtype == jnp.float32
    n_ok = 0
    for b in range(6):
        ref, _ = highs_preload(p[b], F[b], mu[b], W6, 10.0, "max")
        if math.isinf(ref):
            assert int(res.status[b]) != 0
            continue
        if int(res.status[b]) == 0:
            n_ok += 1
            assert abs(float(res.value[b]) - ref) <= 2e-3 * ref
    assert n_ok >= 2
    # kappa = inf is float64-only: float32 blocks were OPTIMAL and far below the float64 optimum
    with pytest.raises(ValueError, match="^points: the kappa = inf kernel needs float64"):
        spatial_preload_batch(p.astype(np.float32), n.astype(np.float32), F.astype(np.float32),
                              mu, W6, math.inf, "max")


# ----------------------------------------------------------------------------- exact cones
def check_exact(p, n, F, mu, kappa, res, pyr, rtol):
    """Each optimal grasp: value within rtol of Clarabel's SOCP, the returned preload certified by
    rg.certify (float64, every bound point against the exact cones) and value <= (1 + gap) x the
    last LP's lower bound; infeasible grasps infeasible for Clarabel too."""
    n_ok = 0
    for b in range(len(p)):
        ref = clarabel_exact(p[b], F[b], mu[b], W6, kappa, "max")
        if math.isinf(ref):
            assert int(res.status[b]) == rg.PreloadStatus.INFEASIBLE, (b, float(res.value[b]))
            continue
        assert int(res.status[b]) == rg.PreloadStatus.OPTIMAL, (b, ref)
        n_ok += 1
        got = float(res.value[b])
        # ours is feasible and within (1 + gap) of a lower bound; Clarabel's own accuracy is
        # ~1e-8 relative (worse on grasps that need a preload >> the load)
        assert float(res.gap[b]) <= 1e-6
        assert abs(got - ref) <= rtol * ref, (b, ref, got)
        C = rg.Contacts.spatial(jnp.asarray(p[b]), jnp.asarray(n[b]), mu=jnp.asarray(mu[b]))
        cert = rg.certify(C, np.asarray(res.forces[b]), W6, kappa)
        assert cert.robust, cert.message
        # the inscribed pyramid is conservative
        if bool(pyr.feasible[b]):
            assert float(pyr.value[b]) >= got * (1 - 1e-6)
    return n_ok


@pytest.mark.slow
def test_exact_cones_match_clarabel(rng):
    k = 3
    B = 4 if os.environ.get("CI") else 6
    p, n, F = grasps(rng, B, k, spread=0.1)
    mu = np.full((B, k), 1.0)
    res = spatial_preload_batch(p, n, F, mu, W6, math.inf, "max", cone="exact")
    pyr = spatial_preload_batch(p, n, F, mu, W6, math.inf, "max", cone="pyramid")
    assert check_exact(p, n, F, mu, math.inf, res, pyr, 2e-6) >= 1
    with pytest.raises(ValueError, match="not differentiable"):
        jax.grad(lambda x: spatial_preload_batch(x, None, F, mu, W6, math.inf, "max",
                                                 cone="exact").value[0])(jnp.asarray(p))


@pytest.mark.slow
@pytest.mark.parametrize("k,kappa", [(4, math.inf), (3, 10.0)])
def test_exact_cones_more_match_clarabel(rng, k, kappa):
    """k = 4 (the benchmark's case: screened checks, cuts over the screened maps) and a finite
    kappa (every stiffness corner; k = 3 keeps Clarabel's 3 x 512 x 64 cones tractable)."""
    B = (2 if os.environ.get("CI") else 3) if k == 4 else 8
    p, n, F = grasps(rng, B, k, spread=0.1)
    mu = np.full((B, k), 0.8 if k == 4 else 1.0)
    pyr = spatial_preload_batch(p, n, F, mu, W6, kappa, "max", cone="pyramid")
    if k == 3:  # two grasps the inscribed pyramid holds, one it does not
        ok = np.asarray(pyr.feasible)
        keep = list(np.flatnonzero(ok)[:2]) + list(np.flatnonzero(~ok)[:1])
        assert len(keep) == 3
        p, n, F, mu = p[keep], n[keep], F[keep], mu[keep]
        # the kernel solves each grasp (batch column) on its own: the subset's pyramid results
        # are the batch's, without compiling the pyramid kernel a second time for 3 grasps
        pyr = dataclasses.replace(pyr, feasible=pyr.feasible[np.asarray(keep)],
                                  value=pyr.value[np.asarray(keep)])
    res = spatial_preload_batch(p, n, F, mu, W6, kappa, "max", cone="exact")
    n_ok = check_exact(p, n, F, mu, kappa, res, pyr, 1e-5)
    assert n_ok >= 1
    if k == 4:
        # kappa = inf runs as a work queue; with one slot (block=1) every grasp after the first
        # takes the slot its predecessor freed: the same answers as just checked against
        # Clarabel (within both certified gaps), each preload certified robust
        q = spatial_preload_batch(p, n, F, mu, W6, kappa, "max", cone="exact", block=1)
        np.testing.assert_array_equal(np.asarray(q.status), np.asarray(res.status))
        ok = np.asarray(res.feasible)
        np.testing.assert_allclose(np.asarray(q.value)[ok], np.asarray(res.value)[ok], rtol=2e-6)
        for b in np.flatnonzero(ok):
            C = rg.Contacts.spatial(jnp.asarray(p[b]), jnp.asarray(n[b]), mu=jnp.asarray(mu[b]))
            assert rg.certify(C, np.asarray(q.forces[b]), W6, kappa).robust
    if k == 3:  # the grasp the pyramid does not hold is infeasible for the exact cones too
        assert n_ok < len(p)


# ----------------------------------------------------------------------------- gradients
@pytest.mark.parametrize("kappa", [math.inf, pytest.param(10.0, marks=pytest.mark.slow)])
def test_gradient_matches_finite_differences(rng, kappa):
    """d value / d points at a nondegenerate optimal vertex vs central differences."""
    k = 3
    p, n, F = grasps(rng, 12, k, spread=0.1)
    mu = np.full((1, k), 0.8)
    # the first grasp HiGHS finds feasible (choosing it with the kernel would compile a 12-grasp
    # program besides the one-grasp programs differentiated below)
    ref = [highs_preload(p[i], F[i], mu[0], W6, kappa, "sum")[0] for i in range(len(p))]
    assert np.any(np.isfinite(ref))
    b = int(np.flatnonzero(np.isfinite(ref))[0])

    def value(x):
        pts = jnp.reshape(x, (1, k, 3))
        return spatial_preload_batch(pts, None, jnp.asarray(F[b:b + 1]), mu, W6, kappa,
                                     "sum").value[0]

    # one compiled program gives the value and the gradient, the differences below reuse it
    vg = jax.jit(jax.value_and_grad(value))
    x0 = p[b].reshape(-1)
    v0, g = vg(jnp.asarray(x0))
    v0, g = float(v0), np.asarray(g)
    assert abs(v0 - ref[b]) <= 1e-7 * ref[b]
    assert np.all(np.isfinite(g))
    # kappa = inf is steep in the geometry (1 / det of near-singular supports): a small step and
    # a tolerance for the central difference's truncation error
    h = 1e-7
    for j in range(len(x0)):
        e = np.zeros_like(x0)
        e[j] = h
        fd = (float(vg(jnp.asarray(x0 + e))[0]) - float(vg(jnp.asarray(x0 - e))[0])) / (2 * h)
        assert abs(g[j] - fd) <= 1e-3 * (abs(fd) + v0 / 0.04), (j, g[j], fd)


# ----------------------------------------------------------------------------- bad input
def test_bad_input_raises(rng):
    p, n, F = grasps(rng, 2, 3)
    with pytest.raises(ValueError, match="wrenches"):
        spatial_preload_batch(p, n, F, 0.5, None)
    with pytest.raises(ValueError, match="wrenches"):
        spatial_preload_batch(p, n, F, 0.5, rg.WrenchSet.box([-1, -1, -1], [1, 1, 1]))
    with pytest.raises(ValueError, match="points"):
        spatial_preload_batch(p[0], n[0], F[0], 0.5, W6)
    with pytest.raises(ValueError, match="mu"):
        spatial_preload_batch(p, n, F, -0.1, W6)
    with pytest.raises(ValueError, match="frames"):
        spatial_preload_batch(p, n, F[..., ::-1], 0.5, W6)
    with pytest.raises(ValueError, match="objective"):
        spatial_preload_batch(p, n, F, 0.5, W6, objective="min")
    with pytest.raises(ValueError, match="stiffness_ratio"):
        spatial_preload_batch(p, n, F, 0.5, W6, stiffness_ratio=0.5)
    with pytest.raises(ValueError, match="cone"):
        spatial_preload_batch(p, n, F, 0.5, W6, cone="round")
    with pytest.raises(ValueError, match="ellipsoid"):
        spatial_preload_batch(p, n, F, 0.5, rg.WrenchSet.ellipsoid(np.zeros(6), np.eye(6)),
                              cone="exact")


def test_row_offsets_match_enumeration(rng):
    """The robust offsets themselves: c_l = max over bound points of -C_l b (numpy, here)."""
    from robustgrasp._soa_spatial import spatial_row_offsets

    k = 3
    p, n, F = grasps(rng, 4, k)
    mu = np.full((4, k), 0.7)
    c, ok = spatial_row_offsets(p, F, mu, W6, math.inf)
    assert np.all(np.asarray(ok))
    V = np.asarray(W6.vertices, float)
    for b in range(4):
        A = np_bound_maps(np_gbar(p[b], F[b]), math.inf)
        pts = np.einsum("ndr,jr->njd", A, V).reshape(-1, 3 * k)
        C = np_pyramid(mu[b], 8, False)
        ref = np.maximum(np.max(-pts @ C.T, axis=0), 0.0)
        np.testing.assert_allclose(np.asarray(c[b]), ref, rtol=1e-9, atol=1e-9 * ref.max())


# ----------------------------------------------------------------------------- kappa is data
def test_finite_kappa_is_data_not_a_compile(rng):
    """A second finite stiffness ratio reuses every compiled spatial program (the kernel, its
    row offsets, min_preload_batch's spatial path): kappa is traced data, only whether it is
    finite is static. Both values match HiGHS / the enumeration written here."""
    from robustgrasp import _batched
    from robustgrasp._soa_spatial import _batch_jit, _offsets_jit, spatial_row_offsets

    k, B = 3, 8
    p, n, F = grasps(rng, B, k, spread=0.05)
    mu = np.full((B, k), 1.0)
    C = jax.vmap(lambda a, b: rg.Contacts.spatial(a, b, mu=1.0))(jnp.asarray(p), jnp.asarray(n))
    Fc = np.asarray(C.frames, float)  # the same frame rule as np_frames
    V = np.asarray(W6.vertices, float)
    sizes = []
    for kappa in (6.0, 60.0):
        # (max_rounds as min_preload_batch sets it: the same compiled kernel for both calls)
        res = spatial_preload_batch(p, n, F, mu, W6, kappa, "sum", max_rounds=24)
        assert np.sum(np.asarray(res.status) == 0) >= 2
        check_against_highs(p, F, mu, W6, kappa, "sum", res)
        mb = rg.min_preload_batch(C, W6, kappa, objective="sum", cone="pyramid")  # the kernel
        check_against_highs(p, Fc, mu, W6, kappa, "sum", mb)
        c, ok = spatial_row_offsets(p, F, mu, W6, kappa)
        assert np.all(np.asarray(ok))
        for b in range(2):
            A = np_bound_maps(np_gbar(p[b], F[b]), kappa)
            pts = np.einsum("ndr,jr->njd", A, V).reshape(-1, 3 * k)
            ref = np.maximum(np.max(-pts @ np_pyramid(mu[b], 8, False).T, axis=0), 0.0)
            np.testing.assert_allclose(np.asarray(c[b]), ref, rtol=1e-9, atol=1e-9 * ref.max())
        sizes.append((_batch_jit._cache_size(), _offsets_jit._cache_size(),
                      _batched._min_preload_batch_jit._cache_size()))
    assert sizes[1] == sizes[0]


# ----------------------------------------------------------------------------- rank test
@pytest.mark.parametrize("kappa", [10.0, 1e6, 1e9])
def test_rank_flag_matches_svd(rng, kappa):
    """RANK_DEFICIENT at finite kappa iff G-bar is rank deficient by a float64 SVD of its
    row-normalised rows, for any kappa and in metres or millimetres."""
    k = 3
    p, n, F = grasps(rng, 6, k)
    # three collinear contacts: no torque about their line (rank 5); the same moved off the
    # line by 1e-3 and 1e-5 of the size (full rank, ill-conditioned)
    line = np.array([[0.04, 0.0, 0.0], [-0.04, 0.0, 0.0], [0.01, 0.0, 0.0]])
    for b, off in ((0, 0.0), (1, 1e-3), (2, 1e-5)):
        p[b] = line + off * 0.04 * np.array([[0, 1.0, 0], [0, 0, 0], [0, 0, 1.0]])
        n[b] = np.array([[-1.0, 0.1, 0.2], [1.0, 0.2, -0.1], [0.1, 1.0, 0.3]])
        n[b] /= np.linalg.norm(n[b], axis=-1, keepdims=True)
        F[b] = np_frames(n[b])
    mu = np.full((6, k), 0.8)

    def svd_rank(pp, FF):
        G = np_gbar(pp, FF)
        nr = np.linalg.norm(G, axis=1, keepdims=True)  # a zero row (no torque about x) stays 0
        s = np.linalg.svd(G / np.where(nr > 0, nr, 1.0), compute_uv=False)
        return int(np.sum(s > 1e-10 * s[0]))

    for unit in (1.0, 1000.0):
        res = spatial_preload_batch(p * unit, n, F, mu, W6, kappa, "sum")
        for b in range(6):
            deficient = svd_rank(p[b] * unit, F[b]) < 6
            assert deficient == (b == 0)
            assert (int(res.status[b]) == 3) == deficient, (b, unit, int(res.status[b]))
