"""Robust preloads: the paper's Examples 4-6, scipy HiGHS, the Appendix-C pieces, witnesses."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

import reference  # tests/reference.py: float64 numpy + HiGHS, no library internals
import robustgrasp as rg

S2 = 1 / np.sqrt(2)


def two_finger(mu):
    """The paper's two-finger ellipse grasp (Examples 1, 4-6): the chord x1 x2 makes 45 degrees
    with t_i and n_i, ker G = nu (1, 1, -1, 1); the normals meet at the origin, rho1 = sqrt 2."""
    p = np.array([[1.0, -1.0], [1.0, 1.0]])
    n = np.array([[-S2, S2], [-S2, -S2]])
    return rg.Contacts.planar(p, n, mu=mu)


D_KER = jnp.array([1.0, 1.0, -1.0, 1.0])


def test_two_finger_kernel_is_the_papers():
    E = np.asarray(rg.null_space(rg.grasp_matrix(two_finger(2.0))))[:, 0]
    np.testing.assert_allclose(np.abs(E / E[0]), [1, 1, 1, 1])
    np.testing.assert_allclose(E / E[0], [1, 1, -1, 1])


# ----------------------------------------------------------------------------- Example 4
def test_example4_breakage_needs_twice_the_printed_preload():
    rho0, rho1, f = 0.5, np.sqrt(2), 1.0
    c = two_finger(100.0)  # friction is not the binding constraint here
    w = jnp.array([0.0, -f, rho0 * f])  # downward force at the centre (-rho0, 0)
    x0 = rg.particular_solution(rg.grasp_matrix(c), w)
    beta = S2 + 0.5 * rho0 / rho1
    paper = 0.5 * rho0 / rho1 * f * np.array([-1, 0, -1, 0]) + beta * f * np.array([0, 1, 0, -1])
    np.testing.assert_allclose(x0, paper, atol=1e-12)  # the paper's -G^+ w
    W = rg.WrenchSet.point(w)
    m, M = rg.force_bounds(c, W)
    assert float(m.min()) == pytest.approx(-2 * beta * f)  # erratum: -2 beta, not -beta
    printed = rg.certify(c, beta * f * np.asarray(D_KER), W)
    assert not printed.robust and printed.worst_contact == 1
    assert printed.witness_force[c.normal_index[1]] < 0  # contact 2 breaks
    # the no-break preload (sqrt 2 + rho0 / rho1) f = 2 beta f keeps every normal force >= 0 ...
    G = rg.grasp_matrix(c)
    pts = np.asarray(rg.polyhedral_bound(G, w).points)
    fn = 2 * beta * f * np.asarray(D_KER)[c.normal_index] + pts[:, c.normal_index]
    assert fn.min() == pytest.approx(0.0, abs=1e-12)
    # ... but at that preload the contact carries tangential force with no normal force left, so
    # the full friction-cone robust scale along ker G is strictly larger
    lam = float(rg.min_preload(c, W, direction=D_KER).value)
    assert lam > 2 * beta * f
    assert rg.certify(c, lam * 1.0001 * np.asarray(D_KER), W).robust
    assert not rg.certify(c, lam * 0.999 * np.asarray(D_KER), W).robust


# ----------------------------------------------------------------------------- Example 5
@pytest.mark.parametrize("mu", [1.5, 2.0, 3.0, 5.0])
def test_example5_exact_minimum_and_formulas(mu):
    f = 1.0
    c = two_finger(mu)
    W = rg.WrenchSet.point([-f, 0.0, 0.0])  # pulls the ellipse away from the fingers
    exact = f * S2 * mu / (mu - 1)
    res = rg.min_preload(c, W, objective="max")
    assert int(res.status) == rg.PreloadStatus.OPTIMAL
    assert float(res.value) == pytest.approx(exact, rel=1e-12)
    # the paper's final rule max{1, 1/(mu-1)} sqrt2 f is sufficient but not minimal
    paper = max(1.0, 1.0 / (mu - 1)) * np.sqrt(2) * f
    assert paper >= exact - 1e-12
    assert rg.certify(c, paper * np.asarray(D_KER), W).robust
    # corrected formula (18) is sufficient; the printed one is not when mu > 1 binds breakage
    lam = float(rg.lemma51_preload(c, W, D_KER))
    assert lam >= exact - 1e-12 and rg.certify(c, lam * 1.0001 * np.asarray(D_KER), W).robust
    lam_printed = float(rg.lemma51_preload(c, W, D_KER, printed=True))
    if mu >= 3.0:
        assert lam_printed < exact
        assert not rg.certify(c, lam_printed * np.asarray(D_KER), W).robust


# ----------------------------------------------------------------------------- Example 6
def test_example6_uses_tau0_plus_dtau_and_its_rule_is_insufficient():
    tau0, dtau, rho, mu = 1.0, 0.5, 1.0, 2.0
    c = two_finger(mu)  # contacts at height -+rho about the centre = the origin
    W = rg.WrenchSet.box([0, 0, tau0 - dtau], [0, 0, tau0 + dtau])
    x0 = rg.particular_solution(rg.grasp_matrix(c), jnp.array([0.0, 0.0, tau0]))
    np.testing.assert_allclose(x0, tau0 / (2 * np.sqrt(2) * rho) * np.array([-1, 1, -1, -1]))
    m, M = rg.force_bounds(c, W)
    tmax = tau0 + dtau  # erratum: the paper writes tau0 - dtau
    np.testing.assert_allclose(m, [0.0, -tmax / (np.sqrt(2) * rho)], atol=1e-12)
    np.testing.assert_allclose(M, [tmax / (np.sqrt(2) * rho)] * 2, atol=1e-12)
    # the paper's final rule f^n >= max{M/2, (1 - s) m} with its tau0 - dtau numbers
    s = 1 / mu
    Mp, mp = (tau0 - dtau) / (np.sqrt(2) * rho), -(tau0 - dtau) / (np.sqrt(2) * rho)
    lam_paper = max(0.5 * Mp, (1 - s) * mp)
    cert = rg.certify(c, lam_paper * np.asarray(D_KER), W)
    assert not cert.robust and cert.witness_sigma is not None
    res = rg.min_preload(c, W, direction=D_KER)
    assert rg.certify(c, float(res.value) * 1.0001 * np.asarray(D_KER), W).robust
    assert float(res.value) > lam_paper


# ----------------------------------------------------------------------------- HiGHS reference
def random_grasp(rng, k, mu=0.8):
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    p = np.stack([np.cos(ang), 0.6 * np.sin(ang)], 1)
    n = -p / np.linalg.norm(p, axis=1, keepdims=True) + 0.25 * rng.normal(size=(k, 2))
    return rg.Contacts.planar(p, n, mu=mu)


def reference_points(c, W_vertices, kappa=math.inf):
    """G-bar (r, D) from cross products and the bound points (P, D) at W's vertices, from the
    independent float64 reference (``tests/reference.py``); no near-singular support allowed."""
    prob = reference.Problem(reference.Grasp.from_contacts(c),
                             reference.Wrenches(vertices=np.asarray(W_vertices, float)),
                             kappa=kappa)
    assert not prob.maps.ambiguous.any(), "a near-singular support: the reference is ambiguous"
    return prob.G, prob.points()


def highs_min_preload(c, W_vertices, kappa, objective, include_unloaded=True):
    """Independent LP: constraints written point by point from the reference's bound points."""
    G, pts = reference_points(c, W_vertices, kappa)
    if include_unloaded:
        pts = np.vstack([pts, np.zeros(G.shape[1])])
    mu = np.asarray(c.mu)
    D, k = G.shape[1], c.k
    rows, rhs = [], []
    for i in range(k):
        t, n = 2 * i, 2 * i + 1
        for sgn in (1, -1):  # sgn (f^t + b^t) <= mu (f^n + b^n)
            r = np.zeros(D)
            r[t], r[n] = sgn, -mu[i]
            rows.append(np.tile(r, (len(pts), 1)))
            rhs.append(mu[i] * pts[:, n] - sgn * pts[:, t])
    A_ub, b_ub = np.vstack(rows), np.concatenate(rhs)
    nvar = D + (objective == "max")
    if objective == "sum":
        cost = np.zeros(D)
        cost[1::2] = 1
    else:
        cost = np.zeros(nvar)
        cost[-1] = 1
        extra = np.zeros((k, nvar))
        for i in range(k):
            extra[i, 2 * i + 1], extra[i, -1] = 1, -1
        A_ub = np.vstack([np.hstack([A_ub, np.zeros((len(A_ub), 1))]), extra])
        b_ub = np.concatenate([b_ub, np.zeros(k)])
    A_eq = np.hstack([G, np.zeros((3, nvar - D))])
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(3),
                  bounds=[(None, None)] * nvar, method="highs")
    return res


@pytest.mark.parametrize("k", [3, 4])
@pytest.mark.parametrize("kappa", [math.inf, 10.0])
@pytest.mark.parametrize("objective", ["sum", "max"])
def test_min_preload_matches_highs(rng, k, kappa, objective):
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    agree = 0
    for _ in range(6):
        c = random_grasp(rng, k)
        res = rg.min_preload(c, W, stiffness_ratio=kappa, objective=objective)
        ref = highs_min_preload(c, W.vertices, kappa, objective)
        assert bool(res.feasible) == (ref.status == 0)
        if ref.status == 0:
            assert float(res.value) == pytest.approx(ref.fun, rel=1e-7, abs=1e-9)
            assert int(res.status) == rg.PreloadStatus.OPTIMAL
            agree += 1
        else:
            assert int(res.status) == rg.PreloadStatus.INFEASIBLE and np.isinf(res.value)
    assert agree >= 2


def test_min_preload_vs_lp_over_appendix_c_pieces(rng):
    """Constraints at every vertex of every Appendix-C piece, at each wrench vertex: same LP."""
    W = rg.WrenchSet.box([-1, -0.5, -0.2], [1, 0.5, 0.2])
    c = random_grasp(rng, 3, mu=1.0)
    G = np.asarray(rg.grasp_matrix(c))
    pts = np.vstack([rg.bound_pieces(G, w).vertices for w in np.asarray(W.vertices)])
    mu = np.asarray(c.mu)
    A_ub, b_ub = [], []
    for b in np.vstack([pts, np.zeros(6)]):
        for i in range(3):
            for sgn in (1, -1):
                r = np.zeros(6)
                r[2 * i], r[2 * i + 1] = sgn, -mu[i]
                A_ub.append(r)
                b_ub.append(mu[i] * b[2 * i + 1] - sgn * b[2 * i])
    cost = np.tile([0.0, 1.0], 3)
    ref = linprog(cost, A_ub=np.array(A_ub), b_ub=np.array(b_ub), A_eq=G, b_eq=np.zeros(3),
                  bounds=[(None, None)] * 6, method="highs")
    res = rg.min_preload(c, W, objective="sum")
    assert ref.status == 0
    assert float(res.value) == pytest.approx(ref.fun, rel=1e-7)


# ----------------------------------------------------------------------------- 1.01 / 0.99
def test_above_optimum_holds_under_dense_sampling_below_has_witness(rng):
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    for _ in range(20):
        c = random_grasp(rng, 3, mu=0.9)
        res = rg.min_preload(c, W, objective="sum")
        if bool(res.feasible):
            break
    assert bool(res.feasible)
    f0 = np.asarray(res.forces)
    G = rg.grasp_matrix(c)
    # dense sampling of W (vertices and interior) and sigma log-uniform over 6 decades
    ws = np.vstack([np.asarray(W.vertices), np.asarray(W.sample(jax.random.PRNGKey(1), 200))])
    sig = 10 ** rng.uniform(-3, 3, size=(len(ws), 50, 6))
    F = np.asarray(rg.stiffness_solution(G, ws[:, None, :], sig)).reshape(-1, 6)
    mu = np.asarray(c.mu)

    def worst(f):
        ff = f + F
        return np.min(mu * ff[:, 1::2] - np.abs(ff[:, 0::2]))

    assert worst(1.01 * f0) >= 0
    cert = rg.certify(c, 0.99 * f0, W)
    assert not cert.robust
    ff = 0.99 * f0 + np.asarray(rg.stiffness_solution(G, cert.witness_w, cert.witness_sigma))
    i = cert.worst_contact
    assert mu[i] * ff[2 * i + 1] - abs(ff[2 * i]) < 0  # the witness leaves the cone
    assert rg.certify(c, 1.01 * f0, W).robust
    assert float(rg.robust_margin(c, 1.01 * f0, W)) > 0 > float(rg.robust_margin(c, 0.99 * f0, W))


def test_smooth_margin_is_a_lower_bound_with_gradients(rng):
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    c = random_grasp(rng, 3, mu=1.2)
    f0 = 1.2 * rg.min_preload(c, W, objective="sum").forces
    exact = rg.robust_margin(c, f0, W)
    for T in (0.1, 0.01, 0.001):
        sm = rg.smooth_robust_margin(c, f0, W, temperature=T)
        assert float(sm) <= float(exact) + 1e-12
    assert float(exact - rg.smooth_robust_margin(c, f0, W, temperature=1e-4)) < 1e-3
    g = jax.grad(lambda p: rg.smooth_robust_margin(c.replace(points=p), f0, W))(c.points)
    assert np.all(np.isfinite(g))


# ----------------------------------------------------------------------------- ellipsoids
def test_ellipsoid_wrench_set_exact_via_support_function(rng):
    c = random_grasp(rng, 3, mu=1.0)
    Wel = rg.WrenchSet.ellipsoid([0.2, 0.0, 0.0], np.diag([1.0, 0.5, 0.05]) ** 2)
    res = rg.min_preload(c, Wel, objective="sum")
    # polytopes inscribed in / circumscribing the ellipsoid bracket the exact value: points U
    # on the unit sphere span a polytope containing the ball of radius rho (its nearest facet,
    # qhull), so conv(U / rho) contains the ball and maps onto a polytope containing W
    from scipy.spatial import ConvexHull

    U = rng.normal(size=(4000, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    rho = float(np.min(-ConvexHull(U).equations[:, -1]))
    assert 0.99 < rho < 1.0
    L = np.asarray(Wel.shape)
    inner = rg.WrenchSet.from_vertices(np.asarray(Wel.center) + U @ L.T)
    outer = rg.WrenchSet.from_vertices(np.asarray(Wel.center) + (U / rho) @ L.T)
    lo = float(rg.min_preload(c, inner, objective="sum").value)
    hi = float(rg.min_preload(c, outer, objective="sum").value)
    assert lo <= float(res.value) + 1e-9 * lo
    assert float(res.value) <= hi + 1e-9 * hi
    assert hi <= lo * 1.02  # the bracket is tight, so the comparison means something
    assert rg.certify(c, np.asarray(res.forces) * 1.0001, Wel).robust
    assert not rg.certify(c, np.asarray(res.forces) * 0.99, Wel).robust


# ----------------------------------------------------------------------------- spatial
def spatial_grasp(rng, k=3, mu=0.8):
    p = rng.normal(size=(k, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    n = -p + 0.2 * rng.normal(size=(k, 3))
    return rg.Contacts.spatial(p, n, mu=mu)


def test_spatial_socp_between_circumscribed_and_inscribed_pyramids(rng):
    ang = np.deg2rad([0.0, 120.0, 240.0])
    p = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    c = rg.Contacts.spatial(p, -p + 0.1 * rng.normal(size=(3, 3)), mu=0.8)
    W = rg.WrenchSet.box([-0.3] * 3 + [-0.05] * 3, [0.3] * 3 + [0.05] * 3)
    soc = rg.min_preload(c, W, cone="exact", objective="sum")
    assert int(soc.status) == rg.PreloadStatus.OPTIMAL, soc.reason
    vals = [float(rg.min_preload(c, W, cone="pyramid", facets=p,
        objective="sum").value) for p in (4, 8, 16, 32)]
    assert all(v >= float(soc.value) - 1e-6 for v in vals)  # the pyramid is never less safe
    assert all(a >= b - 1e-9 for a, b in zip(vals[1:], vals[2:]))
    assert vals[-1] <= float(soc.value) * 1.02  # and it converges to the SOCP
    # the SOCP preload is certified with the exact Coulomb cone (to the cut tolerance)
    cert = rg.certify(c, np.asarray(soc.forces) * (1 + 1e-5), W)
    assert cert.robust, cert.message
    # circumscribed pyramid (an outer approximation, independent HiGHS LP) is a lower bound
    G, pts = reference_points(c, W.vertices)
    pts = np.vstack([pts, np.zeros(9)])
    rows, rhs = [], []
    for i in range(3):
        for phi in np.linspace(0, 2 * np.pi, 64, endpoint=False):
            r = np.zeros(9)
            r[3 * i], r[3 * i + 1], r[3 * i + 2] = np.cos(phi), np.sin(phi), -0.8
            rows.append(np.tile(r, (len(pts), 1)))
            rhs.append(-(pts @ r))
    cost = np.zeros(9)
    cost[2::3] = 1
    ref = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), A_eq=G, b_eq=np.zeros(6),
                  bounds=[(None, None)] * 9, method="highs")
    assert ref.status == 0 and ref.fun <= float(soc.value) + 1e-7
    assert float(soc.value) <= 1.01 * ref.fun  # the 64-facet relaxation is already tight


# ----------------------------------------------------------------------------- gradients, batch
def test_min_preload_gradient_vs_finite_differences(rng, fd_grad):
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    c = random_grasp(rng, 3, mu=1.0)
    while not bool(rg.min_preload(c, W, objective="sum").feasible):
        c = random_grasp(rng, 3, mu=1.0)

    def f(p):
        return rg.min_preload(rg.Contacts.planar(p, c.normals, mu=1.0), W, objective="sum").value

    g = jax.grad(f)(c.points)
    np.testing.assert_allclose(g, fd_grad(f, c.points), rtol=1e-4, atol=1e-6)


def test_vmap_over_grasps_matches_loop(rng):
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    cs = [random_grasp(rng, 3) for _ in range(8)]
    P = jnp.stack([c.points for c in cs])
    N = jnp.stack([c.normals for c in cs])
    f = jax.jit(jax.vmap(lambda p, n: rg.min_preload(rg.Contacts.planar(p, n, mu=0.8), W,
        objective="sum").value))
    vals = f(P, N)
    for c, v in zip(cs, vals):
        assert float(v) == pytest.approx(float(rg.min_preload(c, W,
            objective="sum").value), rel=1e-10)


def test_float32_preload_certified_in_float64(rng, float32):
    """A float32 preload offered as feasible certifies in float64 once scaled by its own
    ``safety_factor`` (the raw float32 optimum sits on the robust set's boundary in float32
    arithmetic), and is still close to minimal. Every grasp here is feasible by an independent
    float64 HiGHS LP, so the test cannot pass by reporting infeasible."""
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    checked = 0
    while checked < 5:
        c = random_grasp(rng, 3, mu=1.0)
        prob = reference.Problem(reference.Grasp.from_contacts(c),
                                 reference.Wrenches.from_wrenchset(W))
        sol = reference.preload_lp(prob)
        if sol.status != "optimal":
            continue
        ref = sol.value
        checked += 1
        res = rg.min_preload(c, W, objective="sum")
        assert res.forces.dtype == jnp.float32
        assert bool(res.feasible), res.reason
        raw = np.asarray(res.forces, np.float64)
        assert rg.certify(c, float(res.safety_factor) * raw, W).robust
        assert float(res.value) <= ref * 1.01  # the float32 optimum, not another answer
        assert 1.0 <= float(res.safety_factor) < 1.5  # a round-off factor (up to ~0.4 documented)
        assert not rg.certify(c, raw * 0.98, W).robust


# ----------------------------------------------------------------------------- degenerate, errors
def test_mu_zero_with_tangential_load_is_infeasible():
    c = two_finger(0.0)
    W = rg.WrenchSet.box([-1, -1, 0], [1, 1, 0])
    res = rg.min_preload(c, W, objective="sum")
    assert not bool(res.feasible)
    assert int(res.status) == rg.PreloadStatus.INFEASIBLE
    assert np.isinf(float(res.value)) and np.all(np.isnan(res.forces))
    assert "infeasible" in res.reason


def test_frictionless_form_closure_grasp_min_preload(rng):
    # 4 frictionless contacts on a square, torques +-0.5: (1,1,1,1) in ker G, form closure
    p = np.array([[1, 0.5], [-1, -0.5], [-0.5, -1], [0.5, 1.0]])
    n = np.array([[-1, 0], [1, 0], [0, 1], [0, -1.0]])
    c = rg.Contacts.planar(p, n, model="frictionless")
    W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
    res = rg.min_preload(c, W, objective="sum")
    assert bool(res.feasible)
    assert rg.certify(c, np.asarray(res.forces) * 1.0001, W).robust
    ref = highs_frictionless(c, W)
    assert float(res.value) == pytest.approx(ref, rel=1e-7)


def highs_frictionless(c, W):
    G, pts = reference_points(c, W.vertices)
    lb = np.maximum(np.max(-pts, axis=0), 0)
    res = linprog(np.ones(c.k), A_eq=G, b_eq=np.zeros(3), bounds=[(l, None) for l in lb],
                  method="highs")
    return res.fun


def test_bad_input_errors():
    c = two_finger(2.0)
    with pytest.raises(ValueError, match="wrenches"):
        rg.min_preload(c, rg.WrenchSet.point(np.zeros(6)), objective="sum")
    with pytest.raises(ValueError, match="empty"):
        rg.WrenchSet.from_halfspaces(np.vstack([np.eye(3), -np.eye(3)]), np.r_[[1, 1, 1], [-2] * 3])
    with pytest.raises(ValueError, match="unbounded"):
        rg.WrenchSet.from_halfspaces(np.eye(3), np.ones(3))
    with pytest.raises(ValueError, match="direction"):
        rg.lemma51_preload(c, rg.WrenchSet.point([1.0, 0, 0]), jnp.array([1.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="mu"):
        rg.Contacts.planar(np.ones((2, 2)), np.ones((2, 2)), mu=-1.0)
    with pytest.raises(ValueError, match="objective"):
        rg.min_preload(c, rg.WrenchSet.point([1.0, 0, 0]), objective="median")
    with pytest.raises(ValueError, match="preload"):
        rg.certify(c, np.ones(3), rg.WrenchSet.point([1.0, 0, 0]))
    with pytest.raises(ValueError, match="lower"):
        rg.WrenchSet.box([1, 0, 0], [0, 0, 0])


def test_wrench_set_constructions():
    B = rg.WrenchSet.box([-1, 0, -2], [1, 0, 2])
    assert B.vertices.shape == (4, 3)  # the degenerate axis adds no vertices
    A = np.vstack([np.eye(3), -np.eye(3)])
    H = rg.WrenchSet.from_halfspaces(A, np.r_[[1, 0, 2], [1, 0, 2]])
    assert {tuple(v) for v in np.asarray(H.vertices)} == {tuple(v) for v in np.asarray(B.vertices)}
    g = rg.WrenchSet.force_at([0.0, -9.81], [0.1, 0.0])
    np.testing.assert_allclose(g.vertices[0], [0, -9.81, -0.981])
    S = B + g
    np.testing.assert_allclose(S.vertices, B.vertices + g.vertices[0][None, :])
    np.testing.assert_allclose((2.0 * B).vertices, 2 * B.vertices)
    E = rg.WrenchSet.ellipsoid(np.zeros(3), np.diag([4.0, 1.0, 0.25]))
    assert float(E.support(jnp.array([1.0, 0.0, 0.0]))) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="vertices"):
        E.require_vertices()


def test_traced_mu_keeps_normal_rows_and_gradient_in_mu_matches_fd(rng):
    """mu as a traced value (gradients w.r.t. friction): same value, and d value / d mu vs FD."""
    W = rg.WrenchSet.box([-1, -1, -0.3], [1, 1, 0.3])
    c = random_grasp(rng, 3, mu=1.0)
    while not bool(rg.min_preload(c, W, objective="sum").feasible):
        c = random_grasp(rng, 3, mu=1.0)

    def f(mu):
        return rg.min_preload(rg.Contacts.planar(c.points, c.normals, mu=mu), W,
            objective="sum").value

    v_traced = jax.jit(f)(jnp.asarray(1.0))
    assert float(v_traced) == pytest.approx(float(rg.min_preload(c, W,
        objective="sum").value), rel=1e-10)
    g = jax.grad(f)(jnp.asarray(1.0))
    eps = 1e-6
    fd = (f(1.0 + eps) - f(1.0 - eps)) / (2 * eps)
    assert float(g) == pytest.approx(float(fd), rel=1e-4)
    assert float(g) < 0  # more friction never needs more preload


def test_float32_does_not_drop_genuinely_near_singular_supports():
    """Regression: coplanar spatial contacts have supports with Hadamard ratio ~2e-5. A
    float32 tolerance of 1.2e-4 dropped them and reported 2056 N where float64 needs 3186 N."""
    rng = np.random.default_rng(0)
    ang = np.deg2rad([0.0, 120.0, 240.0])
    p = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    n = -p + 0.1 * rng.normal(size=(3, 3))
    W = rg.WrenchSet.box([-0.3] * 3 + [-0.05] * 3, [0.3] * 3 + [0.05] * 3)
    ref = float(rg.min_preload(rg.Contacts.spatial(p, n, mu=0.8), W, cone="pyramid",
        objective="sum").value)
    jax.config.update("jax_enable_x64", False)
    try:
        c32 = rg.Contacts.spatial(p, n, mu=0.8)
        W32 = rg.WrenchSet.box([-0.3] * 3 + [-0.05] * 3, [0.3] * 3 + [0.05] * 3)
        v32 = float(rg.min_preload(c32, W32, cone="pyramid", objective="sum").value)
    finally:
        jax.config.update("jax_enable_x64", True)
    assert v32 == pytest.approx(ref, rel=1e-3)
