"""Every answer right or refused: regressions of silent wrong answers, each against a reference
written here (scipy HiGHS LPs and cvxpy + Clarabel SOCPs built from scratch, brute force, closed
forms), and the validation of bad input.

The references never use robustgrasp's bound maps: G-bar comes from cross products, basic
solutions from an SVD singularity test on every support, stiffness corners from the
pseudo-inverse of G Sigma^(1/2).
"""

import itertools
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

import robustgrasp as rg
from robustgrasp import cli
from robustgrasp._numerics import equilibrium_tol, load_rtol, lp_rtol

ANG = np.deg2rad([90.0, 210.0, 330.0])
TRI = np.stack([np.cos(ANG), np.sin(ANG)], 1)  # Example 3's triangle, normals -p
W3 = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
H6 = np.r_[[0.5] * 3, [0.05] * 3]
W6 = rg.WrenchSet.box(-H6, H6)
T4 = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
OK = int(rg.PreloadStatus.OPTIMAL)


# ============================================================================ references
def ref_gbar(points, normals, tangents=None):
    """G-bar from cross products: planar columns (t, n), t = (n_y, -n_x); spatial (t1, t2, n)."""
    P, N = np.asarray(points, float), np.asarray(normals, float)
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    cols = []
    for i, (p, n) in enumerate(zip(P, N)):
        if P.shape[1] == 2:
            for d in (np.array([n[1], -n[0]]), n):
                cols.append([d[0], d[1], p[0] * d[1] - p[1] * d[0]])
        else:
            t = np.asarray(tangents[i], float)
            t = t - (t @ n) * n
            t /= np.linalg.norm(t)
            for d in (t, np.cross(n, t), n):
                cols.append(np.r_[d, np.cross(p, d)])
    return np.array(cols, float).T


def ref_points(G, V, kappa=math.inf, length=1.0, rtol=1e-10):
    """Every bound point at every wrench of V (rows), as an (n, D) array.

    kappa = inf: b_S = -G_S^-1 w on every support whose nondimensional G_S (torque rows / length)
    has sigma_min / sigma_max > rtol. Finite kappa: -Sigma^(1/2) (G Sigma^(1/2))^+ w at the
    2^D - 1 corners Sigma in {1, kappa}^D except all-kappa.
    """
    r, D = G.shape
    T = np.r_[np.ones(2 if r == 3 else 3), np.full(1 if r == 3 else 3, 1.0 / length)]
    out = []
    if math.isinf(kappa):
        for S in itertools.combinations(range(D), r):
            M = G[:, S]
            sv = np.linalg.svd(T[:, None] * M, compute_uv=False)
            if sv[-1] <= rtol * sv[0]:
                continue
            X = -np.linalg.solve(M, V.T)
            b = np.zeros((V.shape[0], D))
            b[:, S] = X.T
            out.append(b)
    else:
        for bits in itertools.product((0, 1), repeat=D):
            if all(bits):
                continue
            sr = np.where(np.array(bits, bool), math.sqrt(kappa), 1.0)
            out.append(-(sr[:, None] * np.linalg.pinv(G * sr[None, :])) @ V.T)
            out[-1] = out[-1].T
    return np.vstack(out)


def highs_planar(G, pts, mu, objective="sum", unloaded=True):
    """min sum / max f^n s.t. G f = 0, mu (f^n + b^n) >= |f^t + b^t|, f^n + b^n >= 0 for all b."""
    D = G.shape[1]
    k = D // 2
    pts = np.vstack([pts, np.zeros(D)]) if unloaded else pts
    nv = D + (objective == "max")
    rows, rhs = [], []
    for i in range(k):
        t, n = 2 * i, 2 * i + 1
        for sgn in (1.0, -1.0):  # mu f^n - sgn f^t >= max_b (sgn b^t - mu b^n)
            row = np.zeros(nv)
            row[n], row[t] = mu[i], -sgn
            rows.append(row)
            rhs.append(np.max(sgn * pts[:, t] - mu[i] * pts[:, n]))
        row = np.zeros(nv)
        row[n] = 1.0
        rows.append(row)
        rhs.append(np.max(-pts[:, n]))
        if objective == "max":
            row = np.zeros(nv)
            row[n], row[D] = -1.0, 1.0
            rows.append(row)
            rhs.append(0.0)
    cost = np.zeros(nv)
    if objective == "max":
        cost[D] = 1.0
    else:
        cost[1:D:2] = 1.0
    res = linprog(cost, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.hstack([G, np.zeros((3, nv - D))]), b_eq=np.zeros(3),
                  bounds=[(None, None)] * nv, method="highs")
    return res.status, (res.fun if res.status == 0 else math.inf)


def _contact_hulls(pts, k):
    """Per contact, the extreme points of {b_i} and 0 (a convex constraint holds on a set iff it
    holds at its extreme points)."""
    out = []
    for i in range(k):
        Pi = np.vstack([pts[:, 3 * i:3 * i + 3], np.zeros(3)])
        Pi = np.unique(np.round(Pi, 12), axis=0)
        try:
            Pi = Pi[ConvexHull(Pi).vertices]
        except Exception:  # noqa: BLE001 -- flat point sets: keep them all
            pass
        out.append(Pi)
    return out


def clarabel_spatial(G, pts, mu, objective="sum"):
    """The SOCP with exact Coulomb cones, by cvxpy + Clarabel."""
    import cvxpy as cp

    D = G.shape[1]
    k = D // 3
    f = cp.Variable(D)
    cons = [G @ f == 0]
    for i, Pi in enumerate(_contact_hulls(pts, k)):
        ft = cp.hstack([f[3 * i], f[3 * i + 1]])
        for b in Pi:
            cons.append(cp.norm(ft + b[:2]) <= mu[i] * (f[3 * i + 2] + b[2]))
    fn = f[2::3]
    prob = cp.Problem(cp.Minimize(cp.sum(fn) if objective == "sum" else cp.max(fn)), cons)
    prob.solve(solver="CLARABEL")
    return prob.status, prob.value


def highs_pyramid(G, pts, mu, facets=8, objective="sum"):
    """The LP with the inscribed pyramid: facet normals at 2 pi j / p,
    cos(phi) f_t1 + sin(phi) f_t2 <= mu cos(pi / p) f_n."""
    D = G.shape[1]
    k = D // 3
    pts = np.vstack([pts, np.zeros(D)])
    nv = D + (objective == "max")
    rows, rhs = [], []
    cp_ = math.cos(math.pi / facets)
    for i in range(k):
        for j in range(facets):
            ph = 2 * math.pi * j / facets
            row = np.zeros(nv)
            row[3 * i], row[3 * i + 1], row[3 * i + 2] = -math.cos(ph), -math.sin(ph), mu[i] * cp_
            rows.append(row)
            rhs.append(np.max(-(pts[:, :D] @ row[:D])))
        if objective == "max":
            row = np.zeros(nv)
            row[3 * i + 2], row[D] = -1.0, 1.0
            rows.append(row)
            rhs.append(0.0)
    cost = np.zeros(nv)
    if objective == "max":
        cost[D] = 1
    else:
        cost[2:D:3] = 1
    res = linprog(cost, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.hstack([G, np.zeros((6, nv - D))]), b_eq=np.zeros(6),
                  bounds=[(None, None)] * nv, method="highs")
    return res.status, (res.fun if res.status == 0 else math.inf)


def ref_violation(f, pts, mu, dim):
    """Largest distance [N] of f + b (b in pts, and f itself) outside its Coulomb cone."""
    c = 2 if dim == 2 else 3
    F = np.vstack([f + pts, f])
    worst = -np.inf
    for i, m in enumerate(mu):
        ft = F[:, c * i:c * i + c - 1]
        fn = F[:, c * i + c - 1]
        g = (np.linalg.norm(ft, axis=1) - m * fn) / math.hypot(1.0, m)
        worst = max(worst, float(np.max(np.maximum(g, -fn))))
    return worst


def planar(p, n, mu):
    return rg.Contacts.planar(p, n, mu=mu)


def random_planar(rng, k, mu=(0.3, 1.5)):
    p = rng.normal(size=(k, 2))
    n = -p + 0.5 * rng.normal(size=(k, 2))
    return p, n, rng.uniform(*mu, size=k)


# ============================================================================ 1: huge preloads
def test_ipm_mu_zero_contact_is_refused_not_certified_at_1e27():
    """Item 1: an interior-point LP (8008 bases) with a mu = 0 contact reported 5.6e27 N feasible
    and certify passed it: its tolerance was relative to the preload."""
    p = [[.4, -.7], [-.7, -.1], [-.3, -.7], [0, -.6]]
    n = [[-.4, .1], [1, 0], [.5, -.1], [1.4, .5]]
    mu = [1.4, 1.5, 1.2, 0]
    c = planar(p, n, mu)
    G = ref_gbar(p, n)
    status, _ = highs_planar(G, ref_points(G, np.asarray(W3.vertices)), mu, "max")
    assert status == 2  # HiGHS: infeasible
    r = rg.min_preload(c, W3, objective="max")
    assert not bool(r.feasible) and np.isinf(float(r.value))
    assert int(r.status) in (rg.PreloadStatus.INFEASIBLE, rg.PreloadStatus.TOO_LARGE)
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), c)
    rb = rg.min_preload_batch(batch, W3, objective="max")
    assert not np.any(np.asarray(rb.feasible))
    # the certificate of a huge preload at a mu = 0 contact: the slip is ~1 N, not 1e-12 of it
    t = planar(TRI, -TRI, [0.5, 0.5, 0.0])
    cert = rg.certify(t, 1e12 * np.array([0, 1, 0, 1, 0, 1.0]), W3)
    assert not cert.robust
    assert cert.tol_newton < 1e-6  # N, from the load, not from the 1e12 N preload


def test_certificate_tolerance_is_newtons_from_the_load_not_the_preload():
    c = planar(TRI, -TRI, 0.5)
    f = np.asarray(rg.min_preload(c, W3, objective="sum").forces)
    G = ref_gbar(TRI, -TRI)
    pts = ref_points(G, np.asarray(W3.vertices), length=1.0)
    load = np.abs(pts).max()
    c1, c2 = rg.certify(c, f, W3), rg.certify(c, 1e4 * f, W3)
    assert c1.robust and c2.robust
    assert c1.tol_newton == pytest.approx(load_rtol(np.float64) * load, rel=1e-12)
    assert c2.tol_newton == c1.tol_newton and c1.load_scale == pytest.approx(load, rel=1e-12)
    assert float(rg.min_preload(c, W3, objective="sum").tol_newton) == pytest.approx(
        lp_rtol(np.float64) * load, rel=1e-12)
    assert rg.certify(c, 1e12 * f, W3).too_large  # round-off 4 eps |f| exceeds the tolerance


# ============================================================================ 2, 3: finite kappa
def test_finite_kappa_planar_two_fingers_uses_a_support_as_null_basis():
    """Item 2: the null basis indexed supports with an argmax over stiffness corners."""
    p, n = [[1.0001, 0], [-1, 0]], [[-1, 0], [1, 0]]
    G = ref_gbar(p, n)
    _, ref = highs_planar(G, ref_points(G, np.asarray(W3.vertices), 10.0), [0.5, 0.5])
    assert ref == pytest.approx(4.21826, rel=1e-5)
    r = rg.min_preload(planar(p, n, 0.5), W3, stiffness_ratio=10.0, objective="sum")
    assert int(r.status) == OK and float(r.value) == pytest.approx(ref, rel=1e-7)


@pytest.mark.parametrize("cone", ["exact", "pyramid"])
def test_spatial_finite_kappa_is_feasible_and_never_harder_than_kappa_inf(cone):
    """Item 3: spatial finite kappa was always INFEASIBLE or RANK_DEFICIENT."""
    g = rg.Contacts.spatial(T4, -T4, mu=0.5)
    G = ref_gbar(T4, -T4, np.asarray(g.frames[:, :, 0]))
    pts = ref_points(G, np.asarray(W6.vertices), 10.0)
    mu = [0.5] * 4
    if cone == "exact":
        status, ref = clarabel_spatial(G, pts, mu)
        assert status == "optimal"
        rtol = 1e-6
    else:
        status, ref = highs_pyramid(G, pts, mu)
        assert status == 0
        rtol = 1e-7
    r10 = rg.min_preload(g, W6, stiffness_ratio=10.0, cone=cone, objective="sum")
    rinf = rg.min_preload(g, W6, cone=cone, objective="sum")
    assert int(r10.status) == OK == int(rinf.status)
    assert float(r10.value) == pytest.approx(ref, rel=rtol)
    assert float(r10.value) <= float(rinf.value)
    # the kappa = inf optimum holds for kappa = 10 (finite-kappa bound points lie in P_w)
    assert rg.certify(g, np.asarray(rinf.forces), W6, stiffness_ratio=10.0).robust
    assert rg.certify(g, np.asarray(r10.forces), W6, stiffness_ratio=10.0).robust


# ============================================================================ 4: interior point
def test_vmapped_engine_with_traced_mu_matches_highs_planar_k4_max():
    """min_preload under jax.vmap with mu a batched (traced) array keeps the f^n >= 0 rows and
    solves the larger LP (planar k = 4, max): before its rows were scaled, this path's interior
    point called feasible grasps infeasible (2 of 64). Each grasp against HiGHS."""
    rng = np.random.default_rng(4)
    draws = [random_planar(rng, 4) for _ in range(16)]
    P, N, MU = (jnp.asarray(np.stack(x)) for x in zip(*draws))
    r = jax.vmap(lambda p, n, m: rg.min_preload(rg.Contacts.planar(p, n, mu=m), W3,
                                                objective="max"))(P, N, MU)
    feasible, value = np.asarray(r.feasible), np.asarray(r.value)
    for i, (p, n, mu) in enumerate(draws):
        G = ref_gbar(p, n)
        status, want = highs_planar(G, ref_points(G, np.asarray(W3.vertices)), mu, "max")
        assert feasible[i] == (status == 0), (i, status, value[i])
        if status == 0:
            assert value[i] == pytest.approx(want, rel=1e-7), i
    assert 0 < feasible.sum() < len(draws)  # both outcomes are checked


def test_interior_point_solves_degenerate_feasible_planar_k5():
    """Item 4: qpax's Cholesky broke down (NaN) on a degenerate k = 5 max-objective LP."""
    p = [[-.9, -.4], [-.4, .4], [-.1, -.9], [1, .8], [.8, -.5]]
    n = [[1.1, .3], [.7, .9], [.5, .9], [-2.2, -.5], [-2.2, -.5]]
    mu = [1.8, .5, 1.5, .2, 1]
    W = rg.WrenchSet.box([-1, -.3, -.6], [.5, .9, .1])
    G = ref_gbar(p, n)
    status, ref = highs_planar(G, ref_points(G, np.asarray(W.vertices)), mu, "max")
    assert status == 0 and ref == pytest.approx(350.039, rel=1e-5)
    c = planar(p, n, mu)
    for method in ("auto", "ipm", "vertex"):
        r = rg.min_preload(c, W, objective="max", method=method)
        assert int(r.status) == OK, method
        assert float(r.value) == pytest.approx(ref, rel=1e-7)
        assert rg.certify(c, np.asarray(r.forces), W).robust
    rb = rg.min_preload_batch(jax.tree.map(lambda x: x[None], c), W, objective="max")
    assert float(rb.value[0]) == pytest.approx(ref, rel=1e-7)


# ============================================================================ 5: exact cones
def test_exact_cones_converge_match_clarabel_and_certify(rng):
    """Item 5a/5c: 12 cutting-plane rounds ended NOT_CONVERGED; the forces failed certify."""
    Wb = rg.WrenchSet.box(-H6, H6)
    done = 0
    for _ in range(6):
        p = rng.normal(size=(4, 3))
        n = -p + 0.4 * rng.normal(size=(4, 3))
        mu = rng.uniform(0.5, 1.2, size=4)
        g = rg.Contacts.spatial(p, n, mu=mu)
        G = ref_gbar(p, n, np.asarray(g.frames[:, :, 0]))
        status, ref = clarabel_spatial(G, ref_points(G, np.asarray(Wb.vertices),
                                                     length=np.abs(p).max()), mu)
        r = rg.min_preload(g, Wb, objective="sum")
        if status != "optimal":
            assert not bool(r.feasible)
            continue
        assert int(r.status) == OK, r.reason
        assert float(r.value) == pytest.approx(ref, rel=1e-6)
        cert = rg.certify(g, np.asarray(r.forces), Wb)
        assert cert.robust, cert.message
        done += 1
    assert done >= 2


def test_repeated_contact_exact_cone_matches_clarabel():
    """Item 5b: a repeated contact was INFEASIBLE with exact cones (the pyramid was feasible)."""
    P = np.array([T4[0], T4[1], T4[2], T4[0]])
    tg = np.array([[1.0, 0, 0]] * 4)
    g = rg.Contacts.spatial(P, -P, mu=0.5, tangents=tg)
    G = ref_gbar(P, -P, tg)
    pts = ref_points(G, np.asarray(W6.vertices))
    status, ref = clarabel_spatial(G, pts, [0.5] * 4)
    assert status == "optimal"
    r = rg.min_preload(g, W6, objective="sum")
    assert int(r.status) == OK and float(r.value) == pytest.approx(ref, rel=1e-6)
    assert rg.certify(g, np.asarray(r.forces), W6).robust
    rp = rg.min_preload(g, W6, cone="pyramid", objective="sum")
    assert float(rp.value) >= float(r.value)  # the inscribed pyramid is conservative


# ============================================================================ 6: large kappa
@pytest.mark.parametrize("kappa", [1e6, 1e7, 1e8])
def test_large_kappa_is_not_rank_deficient(kappa):
    """Item 6: kappa >= 1e7 was RANK_DEFICIENT on every full-rank grasp (a Hadamard test on
    G Sigma G^T, whose ratio falls like 1 / kappa^2)."""
    c = planar(TRI, -TRI, 0.5)
    G = ref_gbar(TRI, -TRI)
    _, ref = highs_planar(G, ref_points(G, np.asarray(W3.vertices), kappa), [0.5] * 3)
    r = rg.min_preload(c, W3, stiffness_ratio=kappa, objective="sum")
    assert int(r.status) == OK
    assert float(r.value) == pytest.approx(ref, rel=1e-6)
    assert float(r.value) <= float(rg.min_preload(c, W3, objective="sum").value) * (1 + 1e-9)
    rb = rg.min_preload_batch(jax.tree.map(lambda x: x[None], c), W3, stiffness_ratio=kappa,
        objective="sum")
    assert float(rb.value[0]) == pytest.approx(ref, rel=1e-6)
    assert rg.certify(c, np.asarray(r.forces), W3, stiffness_ratio=kappa).robust


def test_cli_bound_large_kappa(tmp_path, capsys):
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"points": TRI.tolist(), "normals": (-TRI).tolist(), "mu": 0.5,
                                "wrench_vertices": np.asarray(W3.vertices).tolist()}))
    assert cli.main(["bound", str(path), "--kappa", "1e7"]) == 0
    out = capsys.readouterr().out
    assert "rank deficient" not in out and "[optimal" in out


# ============================================================================ 7: units
def test_answers_do_not_depend_on_the_length_unit(rng):
    """Item 7: the singular-support test compared raw G-bar entries (torque rows in N m): a 5 cm
    disc or micrometre units turned exactly singular supports into huge vertices."""
    grasps = [(0.05 * TRI, -0.05 * TRI, [0.5] * 3)]  # normals -p, in the unit of p
    for _ in range(5):
        p, n, mu = random_planar(rng, 3, (0.5, 1.2))
        grasps.append((0.05 * p, 0.05 * n, mu))
    checked = 0
    for p, n, mu in grasps:
        G = ref_gbar(p, n)
        Vm = np.asarray(W3.vertices) * np.r_[1, 1, 0.05]  # torques in N m for a 5 cm grasp
        status, ref = highs_planar(G, ref_points(G, Vm, length=np.abs(p).max()), mu)
        vals = []
        for s in (1.0, 1e3, 1e6):  # m, mm, um; normals as a user computes them, in the unit
            Ws = rg.WrenchSet.from_vertices(Vm * np.r_[1, 1, s])
            cs = planar(s * np.asarray(p), s * np.asarray(n), mu)
            r = rg.min_preload(cs, Ws, objective="sum")
            vals.append(float(r.value))
            if status == 0:
                assert int(r.status) == OK
                assert rg.certify(cs, np.asarray(r.forces), Ws).robust
        if status == 0:
            np.testing.assert_allclose(vals, ref, rtol=1e-7)
            checked += 1
        else:
            assert np.all(np.isinf(vals))
    assert checked >= 3


def test_float32_input_in_x64_uses_the_input_precision():
    """Item 7: float32 arrays in x64 mode turned tri's exactly singular supports (8.85 N) into
    huge vertices (6.5e8 N)."""
    p32 = TRI.astype(np.float32)
    c = rg.Contacts.planar(p32, -p32, mu=0.5)
    assert c.precision == "float32" and c.points.dtype == jnp.float64
    G = ref_gbar(TRI, -TRI)
    _, ref = highs_planar(G, ref_points(G, np.asarray(W3.vertices)), [0.5] * 3)
    r = rg.min_preload(c, W3, objective="sum")
    assert float(r.value) == pytest.approx(ref, rel=1e-5)
    cert = rg.certify(c, np.asarray(r.forces), W3)
    assert cert.robust and cert.conditional and cert.singular_tol > 1e-7


# ============================================================================ 8: equilibrium
def test_robust_margin_and_is_robust_check_equilibrium():
    c = planar(TRI, -TRI, 0.5)
    f0 = np.asarray(rg.min_preload(c, W3, objective="sum").forces)
    bad = f0 + np.array([0, 100, 0, 100, 0, 0.0])  # pushes the object: not an equilibrium
    assert not bool(rg.is_robust(c, bad, W3))
    assert float(rg.robust_margin(c, bad, W3)) == -math.inf
    assert float(rg.smooth_robust_margin(c, bad, W3)) == -math.inf
    assert not rg.certify(c, bad, W3).robust
    assert bool(rg.is_robust(c, 1.01 * f0, W3))


def test_certify_reports_projection_and_refuses_large_residual():
    c = planar(TRI, -TRI, 0.5)
    f0 = 1.01 * np.asarray(rg.min_preload(c, W3, objective="sum").forces)
    G = ref_gbar(TRI, -TRI)
    e = np.linalg.lstsq(G, np.array([0.0, 0.0, 1.0]), rcond=None)[0]  # G e = (0, 0, 1)
    e /= np.linalg.norm(e)
    small = rg.certify(c, f0 + 1e-10 * np.linalg.norm(f0) * e, W3)
    assert small.robust and small.projection > 0 and "projected" in small.message
    assert np.abs(G @ small.preload).max() < 1e-9
    big = rg.certify(c, f0 + 1e-5 * np.linalg.norm(f0) * e, W3)
    assert not big.robust and big.equilibrium_residual > equilibrium_tol(np.float64)
    assert "equilibrium" in big.message


# ============================================================================ 9: bound input
def test_polyhedral_bound_refuses_nan_and_rank_deficient():
    G = ref_gbar(TRI, -TRI)
    Gn = G.copy()
    Gn[0, 0] = np.nan
    with pytest.raises(ValueError, match="Gbar"):
        rg.polyhedral_bound(Gn, np.zeros(3))
    with pytest.raises(ValueError, match="w"):
        rg.polyhedral_bound(G, np.array([np.nan, 0, 0]))
    c3 = planar(np.zeros((3, 2)), [[1, 0], [0, 1], [-1, -1]], 0.5)  # one point: rank 2
    with pytest.raises(ValueError, match="rank deficient"):
        rg.polyhedral_bound(rg.grasp_matrix(c3), np.array([1.0, 0, 0]))
    B = jax.jit(lambda g: rg.polyhedral_bound(g, jnp.array([1.0, 0, 0])))(rg.grasp_matrix(c3))
    assert bool(B.rank_deficient) and not np.any(np.asarray(B.valid))
    assert int(rg.min_preload(c3, W3, objective="sum").status) == rg.PreloadStatus.RANK_DEFICIENT


# ============================================================================ 10: epsilon metric
def _eps_l1(points, normals, mu, L):
    """Ferrari-Canny Q_1 from scratch: conv{0, (f, tau / L)} over the two edges of each cone."""
    W = [np.zeros(3)]
    for p, n in zip(points, normals):
        n = n / np.linalg.norm(n)
        t = np.array([n[1], -n[0]])
        for s in (1, -1):
            f = n + s * mu * t
            W.append([f[0], f[1], (p[0] * f[1] - p[1] * f[0]) / L])
    h = ConvexHull(np.array(W))
    return float(np.min(-h.equations[:, -1]))


def test_planar_epsilon_length_scale_divides_only_the_torque():
    """Item 10: planar length_scale divided f_y by L as well."""
    c = planar(TRI, -TRI, 0.5)
    ref = _eps_l1(TRI, -TRI, 0.5, 0.25)
    assert rg.epsilon_metric(c, "l1", length_scale=0.25) == pytest.approx(ref, rel=1e-10)
    same = rg.epsilon_metric(planar(TRI / 0.25, -TRI, 0.5), "l1")
    assert same == pytest.approx(ref, rel=1e-10)


# ============================================================================ 11: overflow
def test_huge_normals_and_friction_do_not_overflow():
    """Item 11: normals longer than 1e154 normalised to zero; mu = 1e10 gave NOT_CONVERGED and
    1e200 INFEASIBLE; cones.pos of huge vectors was the origin."""
    c = planar(TRI, -TRI, 0.5)
    v = float(rg.min_preload(c, W3, objective="sum").value)
    assert float(rg.min_preload(planar(TRI, -1e160 * TRI, 0.5), W3,
        objective="sum").value) == pytest.approx(v)
    assert float(rg.min_preload(planar(TRI, -1e-160 * TRI, 0.5), W3,
        objective="sum").value) == pytest.approx(v)
    assert rg.cones.pos([[1e160, 0], [0, 1e160]]).kind.name == "sector"
    G = ref_gbar(TRI, -TRI)
    pts = np.vstack([ref_points(G, np.asarray(W3.vertices)), np.zeros(6)])
    for mu in (1e10, 1e200):
        # reference with every row divided by mu: (f^n + b^n) -+ (f^t + b^t) / mu >= 0
        rows, rhs = [], []
        for i in range(3):
            for sgn in (1.0, -1.0):
                row = np.zeros(6)
                row[2 * i + 1], row[2 * i] = 1.0, -sgn / mu
                rows.append(row)
                rhs.append(np.max(-(pts @ row)))
        ref = linprog(np.tile([0.0, 1.0], 3), A_ub=-np.array(rows), b_ub=-np.array(rhs),
                      A_eq=G, b_eq=np.zeros(3), bounds=[(None, None)] * 6, method="highs")
        r = rg.min_preload(planar(TRI, -TRI, mu), W3, objective="sum")
        assert int(r.status) == OK
        assert float(r.value) == pytest.approx(ref.fun, rel=1e-7)


# ============================================================================ 12: jumps
def test_gradient_search_rejects_steps_that_jump():
    """Item 12: at kappa = inf the value jumps by orders of magnitude at degenerate placements;
    the safeguarded Adam treats a step whose value exceeds 10x the start's best as a rejection
    (back to the best point, moments cleared, step halved)."""
    from robustgrasp import _search, shapes
    from robustgrasp import _synthesis as S

    disc = shapes.Ellipse(0.05, 0.03)
    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    obj, data = S._search_objective(rg.GraspProblem(disc, 3, W, mu=0.5), None)
    z = jnp.array([[0.1, 0.45, 0.75]])
    v, ok = _search._score_jit(z, data, obj)
    assert bool(ok[0])
    best_v = v / 100  # every step now "jumps" by > 10x against this best
    state = (z, z, best_v, _search._adam().init(z), jnp.ones(1))
    lr = jnp.asarray([0.003, 3e-5, rg.Adam().jump])
    (z1, _, bv1, _, lrs), _, _ = _search._adam_chunk(state, jnp.asarray(0), jnp.asarray(3), lr,
                                                     data, obj, 3)
    np.testing.assert_allclose(np.asarray(lrs), [0.125])  # three rejections
    np.testing.assert_allclose(np.asarray(z1), np.asarray(z))  # back at the best point
    assert float(bv1[0]) == float(best_v[0])
    assert rg.Adam().jump == 10.0


# ============================================================================ pyramid convention
def test_one_pyramid_convention_for_closure_lp_and_certificate():
    """Facet normals at 2 pi j / p, edges on the Coulomb cone at 2 pi (j + 1/2) / p."""
    from robustgrasp import _closure, _robust

    mu, p = 0.7, 8
    g = rg.Contacts.spatial(T4[:3], -T4[:3], mu=mu)
    E = _closure.friction_edges(g, p)[0]  # (p, 3) edges of contact 0, f_n = 1
    th = 2 * np.pi * (np.arange(p) + 0.5) / p
    np.testing.assert_allclose(E, np.stack([mu * np.cos(th), mu * np.sin(th), np.ones(p)], 1),
                               atol=1e-12)
    C, owner = _robust._cone_rows(g, "pyramid", p, False)
    rows = np.asarray(C)[owner == 0][:, :3]
    ph = 2 * np.pi * np.arange(p) / p
    want = np.stack([-np.cos(ph), -np.sin(ph), np.full(p, mu * math.cos(math.pi / p))], 1)
    np.testing.assert_allclose(rows, want, atol=1e-12)
    # each edge lies on two facets (rows j and j + 1), inside the others
    vals = E @ rows.T
    assert np.all(vals >= -1e-12) and np.all(np.sum(np.abs(vals) < 1e-12, axis=1) == 2)
    H = _closure._cone_rows(g, p, outer=False)[0][1:]  # closure's facets (first row is f^n)
    np.testing.assert_allclose(H / np.linalg.norm(H, axis=1, keepdims=True),
                               want / np.linalg.norm(want, axis=1, keepdims=True), atol=1e-12)


# ============================================================================ 5c and the fast paths
def test_every_path_returns_forces_that_certify_at_default_tolerance(rng):
    done = 0
    for _ in range(12):
        p, n, mu = random_planar(rng, 4)
        c = planar(p, n, mu)
        G = ref_gbar(p, n)
        status, ref = highs_planar(G, ref_points(G, np.asarray(W3.vertices)), mu, "max")
        res = [rg.min_preload(c, W3, objective="max", method=m) for m in ("vertex", "ipm")]
        res.append(jax.tree.map(lambda x: x[0], rg.min_preload_batch(
            jax.tree.map(lambda x: x[None], c), W3, objective="max")))
        for r in res:
            assert bool(r.feasible) == (status == 0)
            if status == 0:
                assert float(r.value) == pytest.approx(ref, rel=1e-7)
                f = np.asarray(r.forces)
                assert rg.certify(c, f, W3).robust
                assert not rg.certify(c, 0.999 * f, W3).robust  # and tight
        done += status == 0
    assert done >= 3


def test_float32_preload_with_its_safety_factor_certifies_in_float64(float32, rng):
    """A float32 optimum sits on the robust set's boundary in float32; safety_factor * forces
    holds in float64 (checked here with the reference bound points, not certify)."""
    n_ok = 0
    for _ in range(8):
        p, n, mu = random_planar(rng, 3, (0.6, 1.2))
        c = rg.Contacts.planar(p, n, mu=mu)
        W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
        r = rg.min_preload(c, W, objective="sum")
        if not bool(r.feasible):
            continue
        s = float(r.safety_factor)
        assert 1.0 <= s < 1.01
        P = np.asarray(c.points, np.float64)
        N = np.asarray(c.normals, np.float64)
        G = ref_gbar(P, N)
        pts = ref_points(G, np.array(W.vertices, np.float64), length=np.abs(P).max(), rtol=1e-7)
        f = s * np.asarray(r.forces, np.float64)
        f = f - np.linalg.lstsq(G, G @ f, rcond=None)[0]  # the float32 equilibrium round-off
        assert ref_violation(f, pts, np.asarray(c.mu, np.float64), 2) <= 1e-8 * np.abs(pts).max()
        n_ok += 1
    assert n_ok >= 3


@pytest.mark.parametrize("x64_arrays", [True, False])
def test_float32_near_singular_support_is_unresolved_not_optimal(x64_arrays):
    """float32 drops supports with Hadamard ratio up to 10 eps_32 = 1.2e-6 as singular; Example
    3's triangle with a contact moved 5e-7 has two genuine supports at ~2e-7 and 4e-7 (float64
    keeps them: 5.08e6 N, reference below). float32 used to answer a few newtons as OPTIMAL, which
    its float64 certificate rejects; now it is UNRESOLVED (no number). Moved 1e-5 the supports
    are resolvable at float32 and the answer certifies; exactly singular (not moved) it stays
    OPTIMAL (its singular supports compute below eps_32)."""
    def grasp(d, dtype):
        p = TRI.copy()
        p[0, 0] += d
        return rg.Contacts.planar(p.astype(dtype), (-TRI).astype(dtype), mu=0.5)

    def reference_value(d):  # HiGHS on every support of the float64 grasp (min sum f^n)
        p = TRI.copy()
        p[0, 0] += d
        G = ref_gbar(p, -TRI)
        pts = ref_points(G, np.array(W3.vertices, np.float64), rtol=1e-12)
        return highs_planar(G, pts, np.full(3, 0.5))[1]

    prev = jax.config.jax_enable_x64
    try:
        if not x64_arrays:
            jax.config.update("jax_enable_x64", False)
        W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])  # W3 in this session's precision
        near = rg.min_preload(grasp(5e-7, np.float32), W, objective="sum")
        far = rg.min_preload(grasp(1e-5, np.float32), W, objective="sum")
        exact = rg.min_preload(grasp(0.0, np.float32), W, objective="sum")
        P = np.stack([TRI, TRI]).astype(np.float64)
        P[:, 0, 0] += [5e-7, 1e-5]
        batch = rg.min_preload(jax.vmap(lambda q: rg.Contacts.planar(
            q, (-TRI).astype(np.float32), mu=0.5))(P.astype(np.float32)), W, objective="sum")
    finally:
        jax.config.update("jax_enable_x64", prev)
    assert int(near.status) == rg.PreloadStatus.UNRESOLVED and not bool(near.feasible)
    assert "float32" in near.reason and math.isinf(float(near.value))
    assert [int(s) for s in batch.status] == [rg.PreloadStatus.UNRESOLVED, rg.PreloadStatus.OPTIMAL]
    assert reference_value(5e-7) > 1e6  # what the float32 answer would have missed
    assert int(far.status) == rg.PreloadStatus.OPTIMAL
    assert float(far.value) == pytest.approx(reference_value(1e-5), rel=2e-2)
    # safety_factor * forces holds in float64 once the float32 equilibrium round-off is removed
    p = TRI.copy()
    p[0, 0] += 1e-5
    G = ref_gbar(p.astype(np.float32), (-TRI).astype(np.float32))
    # float32-rounded geometry: the exactly singular supports compute at ~1e-8, within float32's
    # resolution of singular (dropped, as the library does); the genuine ones at ~4e-6 are kept
    pts = ref_points(G, np.array(W3.vertices, np.float64), rtol=1e-7)
    f = float(far.safety_factor) * np.asarray(far.forces, np.float64)
    f = f - np.linalg.lstsq(G, G @ f, rcond=None)[0]
    assert ref_violation(f, pts, np.full(3, 0.5), 2) <= 1e-8 * np.abs(pts).max()
    assert int(exact.status) == rg.PreloadStatus.OPTIMAL
    assert float(exact.value) == pytest.approx(reference_value(0.0), rel=1e-4)


# ============================================================================ batch edge cases
def test_min_preload_batch_empty_jit_and_grad(fd_grad):
    batch = jax.vmap(lambda p: planar(p, -p, 0.8))(jnp.asarray(TRI[None] * 0.05))
    empty = jax.tree.map(lambda x: x[:0], batch)
    r0 = rg.min_preload_batch(empty, W3, objective="sum")
    assert r0.value.shape == (0,) and r0.forces.shape == (0, 6)
    W = rg.WrenchSet.box([-1, -1, -0.01], [1, 1, 0.01])
    n = -TRI + 0.2 * np.array([[1.0, 0], [0, 1], [-1, 0]])

    def total(P):
        c = jax.vmap(lambda p: planar(p, n, 0.8))(P)
        return jnp.sum(rg.min_preload_batch(c, W, objective="max").value)

    P = jnp.asarray(0.05 * np.stack([TRI, TRI * 1.1]))
    eager = float(total(P))
    assert np.isfinite(eager)
    assert float(jax.jit(total)(P)) == pytest.approx(eager, rel=1e-12)
    g = jax.grad(total)(P)
    np.testing.assert_allclose(g, fd_grad(total, P, eps=1e-7), rtol=1e-4, atol=1e-6)


# ============================================================================ from_halfspaces
def _brute_vertices(A, b):
    r = A.shape[1]
    out = []
    for S in itertools.combinations(range(len(A)), r):
        M = A[list(S)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        x = np.linalg.solve(M, b[list(S)])
        if np.all(A @ x <= b + 1e-9):
            out.append(x)
    return np.unique(np.round(np.array(out), 9), axis=0)


@pytest.mark.parametrize("r,n", [(3, 12), (6, 13)])
def test_from_halfspaces_matches_brute_force(rng, r, n):
    A = rng.normal(size=(n, r))
    A = np.vstack([A, np.eye(r), -np.eye(r)])  # bounded
    b = np.ones(len(A))
    V = np.asarray(rg.WrenchSet.from_halfspaces(A, b).vertices)
    ref = _brute_vertices(A, b)
    assert V.shape == ref.shape
    np.testing.assert_allclose(np.unique(np.round(V, 9), axis=0), ref, atol=1e-8)


def test_from_halfspaces_lower_dimensional_and_too_large(rng):
    A = np.vstack([np.eye(3), -np.eye(3)])
    H = rg.WrenchSet.from_halfspaces(A, np.r_[[1, 0, 2], [1, 0, 2]])  # f_y = 0
    assert {tuple(v) for v in np.asarray(H.vertices)} == {
        (sx, 0.0, st) for sx in (-1.0, 1.0) for st in (-2.0, 2.0)}
    P = rg.WrenchSet.from_halfspaces(A, np.zeros(6))
    np.testing.assert_allclose(P.vertices, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="too large"):
        rg.WrenchSet.from_halfspaces(rng.normal(size=(400, 6)), np.ones(400))


# ============================================================================ validation
SPATIAL = rg.Contacts.spatial(np.eye(3), -np.eye(3), mu=0.5)
C3 = planar(TRI, -TRI, 0.5)
F0 = np.array([0.0, 10, 0, 10, 0, 10])
BATCH = jax.vmap(lambda p: planar(p, -p, 0.5))(jnp.stack([jnp.asarray(TRI)] * 2))
ELL = rg.shapes.Ellipse(0.05, 0.025)
BAD = [
    ("stiffness_ratio", lambda: rg.certify(C3, F0, W3, stiffness_ratio=-math.inf)),
    ("stiffness_ratio", lambda: rg.certify(C3, F0, W3, stiffness_ratio=0.5)),
    ("stiffness_ratio", lambda: rg.certify(C3, F0, W3, stiffness_ratio=math.nan)),
    ("stiffness_ratio", lambda: rg.certify(C3, F0, W3, stiffness_ratio=0)),
    ("stiffness_ratio", lambda: rg.min_preload(C3, W3, stiffness_ratio="x", objective="sum")),
    ("s", lambda: W3.scale(math.nan)),
    ("s", lambda: W3.scale(math.inf)),
    ("w0", lambda: W3.translate([math.nan, 0, 0])),
    ("w0", lambda: W3.translate([5.0])),
    ("params", lambda: rg.required_preload(np.array([np.nan, .2, .5]), ELL, W3, 0.5)),
    ("preload", lambda: rg.robust_margin(C3, F0 * np.nan, W3)),
    ("cut_rounds", lambda: rg.min_preload(SPATIAL, W6, cut_rounds=-1, objective="sum")),
    ("include_unloaded", lambda: rg.min_preload(C3, W3, include_unloaded="no", objective="sum")),
    ("include_unloaded", lambda: rg.min_preload_batch(BATCH, W3, include_unloaded="no",
        objective="sum")),
    ("contacts", lambda: rg.grasp_matrix(np.ones((3, 2)))),
    ("tol", lambda: rg.force_closure(C3, tol=-1)),
    ("tol", lambda: rg.force_closure(C3, tol=math.nan)),
    ("seed", lambda: rg.synthesize(ELL, 3, W3, seed="a")),
    ("lr", lambda: rg.synthesize(ELL, 3, W3, search=rg.Adam(lr=math.nan))),
    ("elite_fraction", lambda: rg.synthesize(ELL, 3, W3, search=rg.CEM(elite_fraction=-1))),
    ("points", lambda: rg.Contacts.planar("abc", -TRI)),
    ("mu", lambda: rg.Contacts.planar(TRI, -TRI, mu="a")),
    ("w", lambda: rg.polyhedral_bound(rg.grasp_matrix(C3), "w")),
    ("tol", lambda: rg.polyhedral_bound(rg.grasp_matrix(C3), np.ones(3), tol="a")),
    ("direction", lambda: rg.min_preload(C3, W3, direction="d")),
    ("vertices", lambda: rg.WrenchSet.from_vertices("abc")),
    ("wrenches", lambda: rg.task_wrench_quality(C3, "abc")),
    ("Gbar", lambda: rg.bound_pieces("G", np.ones(3))),
    ("edges", lambda: rg.cones.pos("abc")),
    ("mu", lambda: rg.synthesize(ELL, 3, W3, mu="x")),
    ("regions", lambda: rg.synthesize(ELL, 3, W3, constraints=rg.Constraints(regions="x"))),
    ("directions", lambda: W3.support(np.ones(5))),
    ("n", lambda: W3.sample(jax.random.PRNGKey(0), -1)),
    ("contacts", lambda: rg.contact_wrench_cone("c")),
    ("contacts", lambda: rg.kinematics.constraint_matrix("c")),
    ("Gbar", lambda: rg.null_space("x")),
    ("w", lambda: rg.particular_solution(rg.grasp_matrix(C3), np.ones(5))),
    ("forces", lambda: rg.equilibrium_residual(rg.grasp_matrix(C3), np.ones(5))),
    ("w", lambda: rg.WrenchSet.point("x")),
    ("temperature", lambda: rg.smooth_robust_margin(C3, F0, W3, temperature=-1)),
    ("tol", lambda: rg.is_robust(C3, F0, W3, tol="a")),
]


@pytest.mark.parametrize("name,call", BAD, ids=[f"{n}-{i}" for i, (n, _) in enumerate(BAD)])
def test_bad_input_is_a_value_error_naming_the_argument(name, call):
    with pytest.raises(ValueError, match=rf"^{name}: "):
        call()


def test_sim_verify_n_stiffness_is_validated():
    pytest.importorskip("mujoco")
    c = planar(0.05 * TRI, -TRI, 0.8)
    f0 = 1.01 * np.asarray(rg.min_preload(c, W3, stiffness_ratio=10.0, objective="sum").forces)
    design = (c, f0, rg.shapes.Ellipse(0.05, 0.05))
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="^n_stiffness: "):
            rg.sim.verify(design, W3, n_stiffness=bad)


def test_contacts_in_vmap_check_what_is_concrete():
    with pytest.raises(ValueError, match="^mu: "):
        jax.vmap(lambda p: rg.Contacts.planar(p, -p, mu=-1.0))(jnp.stack([jnp.asarray(TRI)] * 2))
    # traced NaN geometry cannot be checked; the solver never certifies a number for it
    bad = jax.vmap(lambda p: rg.Contacts.planar(p, -p, mu=0.5))(jnp.full((1, 3, 2), jnp.nan))
    r = jax.vmap(lambda c: rg.min_preload(c, W3, objective="sum"))(bad)
    assert not bool(r.feasible[0]) and int(r.status[0]) != OK


@pytest.mark.parametrize("content,what", [
    ("3", "grasp file"), ("null", "grasp file"), ("{bad json", "grasp file"),
    ('{"points": [1, 2], "normals": [1, 2], "wrench_vertices": [[0, 0, 0]]}', "points"),
    ('{"points": [], "normals": [], "wrench_vertices": [[0, 0, 0]]}', "points"),
    ('{"points": null, "normals": [], "wrench_vertices": [[0, 0, 0]]}', "points"),
])
def test_cli_malformed_grasp_files_exit_2(tmp_path, capsys, content, what):
    path = tmp_path / "g.json"
    path.write_text(content)
    assert cli.main(["bound", str(path)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and what in err and "Traceback" not in err


def test_cli_missing_files_exit_2(tmp_path, capsys):
    assert cli.main(["bound", str(tmp_path / "missing.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
    args = ["synthesize", "--vertices", str(tmp_path / "missing.txt"), "--no-progress"]
    assert cli.main(args) == 2
    assert "--vertices" in capsys.readouterr().err
    vp = tmp_path / "v.json"
    vp.write_text("null")
    assert cli.main(["synthesize", "--vertices", str(vp), "--no-progress"]) == 2
    assert "--vertices" in capsys.readouterr().err
