"""Margins of robust grasps against independent references written here.

References: grasp matrices from cross products and basic solutions / stiffness corners by plain
numpy enumeration (this file), scipy HiGHS LPs on lambda W, mu and s, brute-force bisections with
that independent robustness check, and finite differences of the placement derivative.
"""

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog

import robustgrasp as rg
from robustgrasp import shapes

W_BOX = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
ELLIPSE = shapes.Ellipse(0.05, 0.025)
#: a generic 3-contact placement on the ellipse (no concurrent or parallel lines of action)
PARAMS = np.array([0.07, 0.41, 0.74])


# ---------------------------------------------------------------- independent reference
def ref_G(points, normals):
    """Planar G-bar (3, 2k) with columns (t, n) per contact, t = (n_y, -n_x)."""
    cols = []
    for p, n in zip(points, normals):
        n = n / np.linalg.norm(n)
        t = np.array([n[1], -n[0]])
        for d in (t, n):
            cols.append([d[0], d[1], p[0] * d[1] - p[1] * d[0]])
    return np.array(cols).T


def ref_G_spatial(points, frames):
    cols = []
    for p, F in zip(points, frames):
        for d in (F[:, 0], F[:, 1], F[:, 2]):
            cols.append(np.concatenate([d, np.cross(p, d)]))
    return np.array(cols).T


def ref_points(G, V, kappa=math.inf):
    """All bound points (P, D): basic solutions (kappa = inf) or the 2^D - 1 stiffness corners."""
    r, D = G.shape
    out = []
    if math.isinf(kappa):
        for S in itertools.combinations(range(D), r):
            M = G[:, S]
            if abs(np.linalg.det(M)) < 1e-9 * np.prod(np.linalg.norm(M, axis=0)):
                continue
            for w in V:
                x = np.zeros(D)
                x[list(S)] = -np.linalg.solve(M, w)
                out.append(x)
    else:
        for bits in itertools.product((1.0, kappa), repeat=D):
            if all(b == kappa for b in bits):
                continue
            Sg = np.diag(bits)
            A = -Sg @ G.T @ np.linalg.inv(G @ Sg @ G.T)
            out.extend(A @ w for w in V)
    return np.array(out)


def planar_rows(mu, k):
    """Rows c . f >= 0 of the planar cones: f^n, mu f^n - f^t, mu f^n + f^t."""
    rows = []
    for i in range(k):
        for a, b in ((0.0, 1.0), (-1.0, mu[i]), (1.0, mu[i])):
            r = np.zeros(2 * k)
            r[2 * i], r[2 * i + 1] = a, b
            rows.append(r)
    return np.array(rows)


def ref_robust(f, pts, mu, tol=1e-9, spatial=False):
    """f + every point inside every (exact) cone, to tol times the load scale."""
    F = f[None] + pts
    scale = tol * max(np.max(np.abs(pts)), 1e-300)
    k = len(mu)
    for i in range(k):
        if spatial:
            ft, fn = F[:, 3 * i:3 * i + 2], F[:, 3 * i + 2]
            if np.any(mu[i] * fn - np.linalg.norm(ft, axis=1) < -scale) or np.any(fn < -scale):
                return False
        else:
            ft, fn = F[:, 2 * i], F[:, 2 * i + 1]
            if np.any(mu[i] * fn - np.abs(ft) < -scale) or np.any(fn < -scale):
                return False
    return True


def lp_load_capacity(f0, pts, C):
    """max lambda s.t. C (f0 + lambda b) >= 0 for every b (HiGHS); inf if unbounded."""
    A_ub = -(pts @ C.T).reshape(-1, 1)  # -lambda C b <= C f0
    b_ub = np.tile(C @ f0, len(pts))
    res = linprog([-1.0], A_ub=A_ub, b_ub=b_ub, bounds=[(0, 1e9)], method="highs")
    assert res.status == 0
    return math.inf if res.x[0] > 1e8 else float(res.x[0])


def design_grasp(params=PARAMS, mu=0.5):
    c = ELLIPSE.contacts(np.asarray(params), mu)
    return c, np.asarray(c.points, float), np.asarray(c.normals, float)


@pytest.fixture(scope="module")
def grasp():
    c, p, n = design_grasp()
    res = rg.min_preload(c, W_BOX)
    assert bool(res.feasible)
    return c, p, n, np.asarray(res.forces, float)


# ---------------------------------------------------------------- load capacity
@pytest.mark.parametrize("scale", [1.0, 1.7, 3.0])
def test_load_capacity_matches_highs_lp(grasp, scale):
    c, p, n, f0 = grasp
    G = ref_G(p, n)
    pts = ref_points(G, np.asarray(W_BOX.vertices, float))
    C = planar_rows([0.5] * 3, 3)
    want = lp_load_capacity(scale * f0, pts, C)
    m = rg.margins(c, scale * f0, W_BOX)
    assert m.load_capacity == pytest.approx(want, rel=1e-7)
    assert m.load_capacity == pytest.approx(scale, rel=1e-6)  # homogeneity: lambda*(s f0) = s
    assert m.robust
    # just below holds, just above fails (independent check at lambda W)
    assert ref_robust(scale * f0, pts * m.load_capacity * (1 - 1e-6), [0.5] * 3)
    assert not ref_robust(scale * f0, pts * m.load_capacity * (1 + 1e-4), [0.5] * 3)


def test_load_capacity_finite_kappa(grasp):
    c, p, n, _ = grasp
    f0 = 1.3 * np.asarray(rg.min_preload(c, W_BOX, stiffness_ratio=10.0).forces)
    G = ref_G(p, n)
    pts = ref_points(G, np.asarray(W_BOX.vertices, float), 10.0)
    want = lp_load_capacity(f0, pts, planar_rows([0.5] * 3, 3))
    m = rg.margins(c, f0, W_BOX, stiffness_ratio=10.0)
    assert m.load_capacity == pytest.approx(want, rel=1e-7)


def sphere_grasp():
    sph = shapes.Sphere(0.04)
    u = np.array([[0.0, 0.3], [0.33, 0.55], [0.66, 0.7]])
    c = sph.contacts(u, 0.6)
    W = rg.WrenchSet.box([-1, -1, -1, -0.02, -0.02, -0.02], [1, 1, 1, 0.02, 0.02, 0.02])
    return sph, u, c, W


def test_spatial_exact_cone_capacity_by_bisection():
    """Exact Coulomb cones: the closed-form (quadratic-root) lambda* against a bisection on the
    independent exact-cone check."""
    _, _, c, W = sphere_grasp()
    res = rg.min_preload(c, W, cone="exact")
    f0 = 1.2 * np.asarray(res.forces, float)
    G = ref_G_spatial(np.asarray(c.points, float), np.asarray(c.frames, float))
    pts = ref_points(G, np.asarray(W.vertices, float))
    mu = [0.6] * 3
    lo, hi = 0.0, 100.0
    assert ref_robust(f0, pts * lo, mu, spatial=True)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ref_robust(f0, pts * mid, mu, tol=0, spatial=True) else (lo, mid)
    m = rg.margins(c, f0, W, cone="exact")
    assert m.load_capacity == pytest.approx(lo, rel=1e-8)
    # the pyramid is inscribed: its capacity is smaller
    mp = rg.margins(c, f0, W, cone="pyramid", facets=8)
    assert m.load_capacity == pytest.approx(1.2, rel=1e-6)  # f0 was 1.2x the exact minimum
    assert mp.load_capacity < m.load_capacity


# ---------------------------------------------------------------- friction margin
def test_friction_margin_is_the_smallest_mu(grasp):
    c, p, n, f0 = grasp
    f = 1.5 * f0
    m = rg.margins(c, f, W_BOX)
    pts = ref_points(ref_G(p, n), np.asarray(W_BOX.vertices, float))
    # bisection per contact on the independent check, other contacts frictionless-safe (big mu)
    for i in range(3):
        lo, hi = 0.0, 0.5
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            mu = [10.0] * 3
            mu[i] = mid
            lo, hi = (lo, mid) if ref_robust(f, pts, mu, tol=0) else (mid, hi)
        assert m.friction[i] == pytest.approx(hi, rel=1e-8)
    assert m.friction_common == pytest.approx(max(m.friction))
    assert m.friction_factor == pytest.approx(0.5 / max(m.friction))
    # the common mu': robust at it, not below
    assert ref_robust(f, pts, [m.friction_common * (1 + 1e-9)] * 3)
    assert not ref_robust(f, pts, [m.friction_common * (1 - 1e-5)] * 3)


# ---------------------------------------------------------------- preload band
def lp_band(f0, pts, C):
    """[min s, max s] with C (s f0 + b) >= 0 for every b (HiGHS)."""
    A_ub = -np.tile((C @ f0)[None], (len(pts), 1)).reshape(-1, 1)
    b_ub = (pts @ C.T).reshape(-1)
    out = []
    for sign in (1.0, -1.0):
        res = linprog([sign], A_ub=A_ub, b_ub=b_ub, bounds=[(0, 1e9)], method="highs")
        assert res.status == 0
        out.append(res.x[0])
    return out[0], (math.inf if out[1] > 1e8 else out[1])


def test_preload_band_lower_end(grasp):
    c, p, n, f0 = grasp
    pts = ref_points(ref_G(p, n), np.asarray(W_BOX.vertices, float))
    m = rg.margins(c, 2.5 * f0, W_BOX)
    lo, hi = lp_band(2.5 * f0, pts, planar_rows([0.5] * 3, 3))
    assert m.preload_band[0] == pytest.approx(lo, rel=1e-7)
    assert m.preload_band[0] == pytest.approx(1 / 2.5, rel=1e-6)
    assert math.isinf(m.preload_band[1]) and math.isinf(hi)


def test_too_much_preload_breaks_when_torque_dominates():
    """A persistent torque (W excludes w = 0) and bounded stiffnesses (kappa = 3: every corner
    solution loads every contact): a preload whose tangential part leaves a cone on its own is
    held inside by the torque response, so scaling it up breaks the contact. The band is finite
    on both ends (HiGHS reference) and s just outside either end fails the independent check."""
    c, p, n = design_grasp()
    kappa = 3.0
    W = rg.WrenchSet.box([0.0, 0.0, 0.05], [0.0, 0.0, 0.06])  # a drilling torque, no force
    G = ref_G(p, n)
    pts = ref_points(G, np.asarray(W.vertices, float), kappa)
    C = planar_rows([0.5] * 3, 3)
    off = np.max(-(pts @ C.T), axis=0)
    # the robust preload (HiGHS, sum of normals <= 100 N) that violates row 1 alone the most
    A_ub = np.vstack([-C, [[0, 1, 0, 1, 0, 1.0]]])
    r = linprog(C[1], A_ub=A_ub, b_ub=np.r_[-off, 100.0], A_eq=G, b_eq=np.zeros(3),
                bounds=[(None, None)] * 6, method="highs")
    assert r.status == 0 and r.fun < 0
    f_in = 3.0 * np.asarray(rg.min_preload(c, W, stiffness_ratio=kappa).forces, float)
    a, b = C[1] @ r.x, C[1] @ f_in
    t = (-a / 2) / (b - a)
    f0 = (1 - t) * r.x + t * f_in  # robust (convex combination), still outside cone 0 alone
    assert C[1] @ f0 < 0
    lo, hi = lp_band(f0, pts, C)
    m = rg.margins(c, f0, W, include_unloaded=False, stiffness_ratio=kappa)
    assert math.isfinite(m.preload_band[1]) and m.preload_band[0] < 1 < m.preload_band[1]
    assert m.preload_band[0] == pytest.approx(lo, rel=1e-7)
    assert m.preload_band[1] == pytest.approx(hi, rel=1e-7)
    s_lo, s_hi = m.preload_band
    assert ref_robust(0.5 * (s_lo + s_hi) * f0, pts, [0.5] * 3)
    assert not ref_robust(s_hi * 1.01 * f0, pts, [0.5] * 3)
    assert not ref_robust(s_lo * 0.99 * f0, pts, [0.5] * 3)
    # too much load breaks it too, and so does too little: the load range is [lo, hi] around 1
    assert m.load_lower > 0 and m.load_lower < 1 < m.load_capacity
    # with the preload alone required, this f0 is not robust
    assert not rg.margins(c, f0, W, include_unloaded=True, stiffness_ratio=kappa).robust


# ---------------------------------------------------------------- stiffness ratio
def test_stiffness_ratio_max_by_brute_force(grasp):
    """A preload made at kappa = 10 certifies up to some kappa' (not inf): the reported kappa'
    holds in the independent corner enumeration and 1.01 kappa' fails."""
    c, p, n, _ = grasp
    f0 = np.asarray(rg.min_preload(c, W_BOX, stiffness_ratio=10.0).forces, float) * 1.05
    G = ref_G(p, n)
    V = np.asarray(W_BOX.vertices, float)
    mu = [0.5] * 3
    assert not ref_robust(f0, ref_points(G, V), mu)  # fails at kappa = inf
    m = rg.margins(c, f0, W_BOX, stiffness_ratio=10.0)
    k = m.stiffness_ratio_max
    assert 10.0 < k < 1e8
    assert ref_robust(f0, ref_points(G, V, k * (1 - 1e-3)), mu, tol=1e-8)
    assert not ref_robust(f0, ref_points(G, V, k * 1.01), mu, tol=1e-8)


def test_stiffness_ratio_inf_is_stated(grasp):
    c, _, _, f0 = grasp
    m = rg.margins(c, f0, W_BOX, stiffness_ratio=10.0)
    assert math.isinf(m.stiffness_ratio_max)
    assert "arbitrary stiffnesses" in m.stiffness_note


# ---------------------------------------------------------------- placement
def ref_capacity_at(params, f0, mu=0.5, W=W_BOX, kappa=math.inf):
    """lambda* of f0 projected onto the equilibria of the grasp at params (independent)."""
    cc = ELLIPSE.contacts(np.asarray(params, float), mu)
    pts_, nrm = np.asarray(cc.points, float), np.asarray(cc.normals, float)
    G = ref_G(pts_, nrm)
    f = f0 - np.linalg.pinv(G) @ (G @ f0)
    pts = ref_points(G, np.asarray(W.vertices, float), kappa)
    return lp_load_capacity(f, pts, planar_rows([mu] * 3, 3))


def test_placement_worst_and_first_order_vs_finite_differences(grasp):
    c, p, n, f0 = grasp
    f = 1.6 * f0
    delta = 2e-4
    m = rg.margins(c, f, W_BOX, shape=ELLIPSE, params=PARAMS, placement_tolerance=delta,
                   placement_samples=16)
    per = float(ELLIPSE.perimeter)
    # the sampled worst: zero offset and the 2^3 sign corners, then uniform draws
    offs = rg._margins.unit_offsets(3, 2, 16, 0)
    assert np.all(offs[0] == 0) and {tuple(r) for r in offs[1:9]} == set(
        itertools.product((-1.0, 1.0), repeat=3))
    worst = min(ref_capacity_at(PARAMS + o * delta / per, f) for o in offs)
    assert m.placement_worst == pytest.approx(worst, rel=1e-6)
    assert m.placement_holds == (worst >= 1)
    # first-order estimate from one-sided finite differences of lambda* along the corners of
    # the offset box (lambda* is a minimum of smooth ends -- several tie at a minimal preload --
    # so its directional derivative is concave in the direction and worst at a corner)
    h = 1e-7
    lam = ref_capacity_at(PARAMS, f)
    assert lam == pytest.approx(1.6, rel=1e-6)
    slopes = [(ref_capacity_at(PARAMS + np.array(u) * h / per, f) - lam) / h
              for u in itertools.product((-1.0, 1.0), repeat=3)]
    want = (lam - 1) / -min(slopes)
    assert m.placement_first_order == pytest.approx(want, rel=1e-3)
    # the sampled tolerance: all samples hold at it, some fails 1 % above
    dm = m.placement_max
    assert min(ref_capacity_at(PARAMS + o * dm * (1 - 1e-3) / per, f) for o in offs) >= 1 - 1e-9
    assert min(ref_capacity_at(PARAMS + o * dm * 1.01 / per, f) for o in offs) < 1


def test_finite_kappa_is_data_not_a_compile(grasp):
    """margins at a second finite kappa reuse the compiled bound / path / placement programs
    (kappa is traced data); load capacity and the sampled placement worst case match HiGHS on
    the independent corner enumeration at each kappa."""
    from robustgrasp import _margins as M

    c, p, n, _ = grasp
    G = ref_G(p, n)
    offs = M.unit_offsets(3, 2, 4, 0)
    per = float(ELLIPSE.perimeter)
    delta = 2e-4
    sizes = []
    for kappa in (4.0, 20.0):
        f0 = 1.3 * np.asarray(rg.min_preload(c, W_BOX, stiffness_ratio=kappa).forces, float)
        pts = ref_points(G, np.asarray(W_BOX.vertices, float), kappa)
        want = lp_load_capacity(f0, pts, planar_rows([0.5] * 3, 3))
        m = rg.margins(c, f0, W_BOX, stiffness_ratio=kappa, shape=ELLIPSE, params=PARAMS,
                       placement_tolerance=delta, placement_samples=4)
        assert m.load_capacity == pytest.approx(want, rel=1e-7)
        worst = min(ref_capacity_at(PARAMS + o * delta / per, f0, kappa=kappa) for o in offs)
        assert m.placement_worst == pytest.approx(worst, rel=1e-6)
        assert m.placement_first_order is not None and m.placement_first_order > 0
        sizes.append((M._exact_jit._cache_size(), M._placement_capacity._cache_size(),
                      M._capacity_jac._cache_size()))
    assert sizes[1] == sizes[0]


# ---------------------------------------------------------------- synthesis with margins
@pytest.fixture(scope="module")
def designs():
    kw = dict(mu=0.5, search=rg.CEM(n_samples=256, n_iters=4), seed=0)
    plain = rg.synthesize(ELLIPSE, 3, W_BOX, **kw)
    spec = rg.MarginSpec(load_factor=1.5, friction_factor=1.25, placement_tolerance=1e-3,
                         check_samples=64)
    marg = rg.synthesize(ELLIPSE, 3, W_BOX, margins=spec, **kw)
    return plain, marg, spec


def test_synthesis_meets_margins(designs):
    plain, d, spec = designs
    assert d.certified and d.margins is not None
    assert d.wrenches is W_BOX and np.allclose(d.mu, 0.5)  # the user's problem, not the scaled
    f0 = np.asarray(d.preload, float)
    p = np.asarray(d.contacts.points, float)
    n = np.asarray(d.contacts.normals, float)
    pts = ref_points(ref_G(p, n), np.asarray(W_BOX.vertices, float))
    # load x1.5 with mu / 1.25 at once (both factors designed together)
    assert ref_robust(f0, 1.5 * pts, [0.4] * 3, tol=1e-8)
    assert d.margins.load_capacity >= 1.5 * (1 - 1e-6)
    assert d.margins.friction_factor >= 1.25 * (1 - 1e-6)
    # fresh random offsets within 1 mm (not the design's samples): all hold
    rng = np.random.default_rng(123)
    per = float(ELLIPSE.perimeter)
    caps = [ref_capacity_at(d.params + rng.uniform(-1, 1, 3) * 1e-3 / per, f0)
            for _ in range(24)]
    assert min(caps) >= 1.0
    assert d.margins.placement_holds
    # the plain design fails at some offset within 1 mm, and costs less preload
    fp = np.asarray(plain.preload, float)
    worst_plain = min(ref_capacity_at(plain.params + o * 1e-3 / per, fp)
                      for o in rg._margins.unit_offsets(3, 2, 16, 5))
    assert worst_plain < 1.0
    assert float(plain.value) < float(d.value)
    assert "margins" in d.to_dict() and d.to_dict()["margins"]["load_capacity"] >= 1.5 - 1e-6
    print(d.margins)  # the table renders


def test_margin_spec_validation():
    with pytest.raises(ValueError, match="load_factor"):
        rg.MarginSpec(load_factor=0.5)
    with pytest.raises(ValueError, match="placement_tolerance"):
        rg.MarginSpec(placement_tolerance=-1.0)
    with pytest.raises(ValueError, match="unknown key"):
        rg.MarginSpec.coerce(dict(load=2.0))
    assert rg.MarginSpec.coerce(True) == rg.MarginSpec.recommended()
    assert rg.MarginSpec.coerce(None) is None


def test_bad_inputs_raise(grasp):
    c, _, _, f0 = grasp
    with pytest.raises(ValueError, match="preload"):
        rg.margins(c, f0[:3], W_BOX)
    with pytest.raises(ValueError, match="preload"):
        rg.margins(c, np.full(6, np.nan), W_BOX)
    with pytest.raises(ValueError, match="polytope"):
        rg.margins(c, f0, rg.WrenchSet.ellipsoid(np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match="shape, params"):
        rg.margins(c, f0, W_BOX, shape=ELLIPSE)
    with pytest.raises(ValueError, match="placement_tolerance"):
        rg.margins(c, f0, W_BOX, placement_tolerance=1e-3)
    with pytest.raises(ValueError, match="cone"):
        rg.margins(c, f0, W_BOX, cone="round")
    with pytest.raises(ValueError, match="stiffness_ratio"):
        rg.margins(c, f0, W_BOX, stiffness_ratio=0.5)


def test_not_robust_preload_reports_it(grasp):
    c, _, _, f0 = grasp
    m = rg.margins(c, 0.5 * f0, W_BOX)
    assert not m.robust
    assert m.load_capacity == pytest.approx(0.5, rel=1e-6)
    assert "NOT robust" in m.table()


def test_cli_synthesize_prints_margins(tmp_path, capsys):
    import json

    from robustgrasp.cli import main

    js = tmp_path / "d.json"
    code = main(["synthesize", "--shape", "ellipse", "--dims", "0.05", "0.025", "-k", "3",
                 "--search", "cem", "--samples", "256", "--iters", "3",
                 "--load-factor", "1.3", "--no-progress", "--json", str(js)])
    out = capsys.readouterr().out
    assert code == 0
    assert "| load capacity lambda* |" in out and "placement tolerance" in out
    d = json.loads(js.read_text())
    assert d["margins"]["load_capacity"] >= 1.3 * (1 - 1e-6)
