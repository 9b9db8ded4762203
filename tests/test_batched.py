"""min_preload_batch: the batch-last preload LP against scipy HiGHS and the per-grasp engine."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

import reference  # tests/reference.py: float64 numpy + HiGHS, no library internals
import robustgrasp as rg

W_BOX = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])


def _planar_batch(rng, B, k, mu):
    """Contacts on an ellipse with perturbed normals (about a third cannot resist W_BOX)."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, (B, k)), axis=1)
    p = np.stack([0.05 * np.cos(ang), 0.03 * np.sin(ang)], -1)
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True) + 0.25 * rng.normal(size=(B, k, 2))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return p, n, jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=mu))(jnp.asarray(p),
                                                                        jnp.asarray(n))


def _reference_problem(p, n, mu, W, kappa=math.inf):
    return reference.Problem(reference.Grasp.from_contacts(rg.Contacts.planar(p, n, mu=mu)),
                             reference.Wrenches.from_wrenchset(W), kappa=kappa)


def highs_preload(p, n, mu, W, objective, kappa=math.inf):
    """Reference: the exact preload LP, written row by row here from the bound points of the
    independent float64 reference (``tests/reference.py``: cross-product G-bar, its own supports),
    solved by HiGHS."""
    prob = _reference_problem(p, n, mu, W, kappa)
    assert not prob.maps.ambiguous.any(), "a near-singular support: the reference is ambiguous"
    G, pts = prob.G, prob.points()
    k, D = len(p), G.shape[1]
    nv = D + (objective == "max")
    rows, rhs = [], []
    for i in range(k):  # coordinates (t_i, n_i); mu f^n -+ f^t >= max over bound points
        for sgn in (1.0, -1.0):
            row = np.zeros(nv)
            row[2 * i + 1], row[2 * i] = mu, -sgn
            rows.append(row)
            rhs.append(max(0.0, np.max(sgn * pts[:, 2 * i] - mu * pts[:, 2 * i + 1])))
        if objective == "max":
            row = np.zeros(nv)
            row[2 * i + 1], row[D] = -1.0, 1.0
            rows.append(row)
            rhs.append(0.0)
    cost = np.zeros(nv)
    if objective == "max":
        cost[D] = 1.0
    else:
        cost[1:D:2] = 1.0
    A_eq = np.concatenate([G, np.zeros((3, nv - D))], 1)
    res = linprog(cost, A_ub=-np.array(rows), b_ub=-np.array(rhs), A_eq=A_eq, b_eq=np.zeros(3),
                  bounds=[(None, None)] * nv, method="highs")
    return res.fun if res.status == 0 else math.inf


@pytest.mark.parametrize("objective,kappa", [("sum", math.inf), ("max", math.inf), ("sum", 10.0)])
def test_planar_matches_highs(rng, objective, kappa):
    p, n, C = _planar_batch(rng, 300, 3, 0.8)  # 300 > one block of 256: exercises the blocks
    res = rg.min_preload_batch(C, W_BOX, kappa, objective=objective)
    idx = np.arange(0, 300, 7)
    ref = np.array([highs_preload(p[i], n[i], 0.8, W_BOX, objective, kappa) for i in idx])
    val = np.asarray(res.value)[idx]
    fin = np.isfinite(ref)
    assert fin.sum() >= 10 and (~fin).sum() >= 3  # both outcomes exercised
    np.testing.assert_array_equal(np.isfinite(val), fin)
    np.testing.assert_array_equal(np.asarray(res.feasible)[idx], fin)
    np.testing.assert_allclose(val[fin], ref[fin], rtol=1e-8)
    # the returned preloads are internal forces that really resist W (independent check: the
    # reference's equilibrium residual and worst cone slack over its bound points x W)
    for i in idx[fin][:10]:
        prob = _reference_problem(p[i], n[i], 0.8, W_BOX, kappa)
        f = np.asarray(res.forces[i], float)
        chk = reference.worst_slack(prob, f)
        assert chk.residual < 1e-9
        assert chk.slack >= -reference.tolerance_newtons(prob, f), chk


def _reference_lp(contacts, W, objective):
    """The independent float64 reference LP (``tests/reference.py``) of one grasp, by HiGHS."""
    prob = reference.Problem(reference.Grasp.from_contacts(contacts),
                             reference.Wrenches.from_wrenchset(W))
    assert not prob.maps.ambiguous.any(), "a near-singular support: the reference is ambiguous"
    r = reference.preload_lp(prob, objective)
    assert r.status in ("optimal", "infeasible"), r
    return r.value if r.status == "optimal" else math.inf


def _check_batch(res, ref, rtol=1e-8):
    fin = np.isfinite(ref)
    np.testing.assert_array_equal(np.asarray(res.feasible), fin)
    S = rg.PreloadStatus
    np.testing.assert_array_equal(np.asarray(res.status),
                                  np.where(fin, int(S.OPTIMAL), int(S.INFEASIBLE)))
    np.testing.assert_allclose(np.asarray(res.value)[fin], ref[fin], rtol=rtol)
    return fin


def test_planar_k4_and_frictionless_match_highs(rng):
    # k = 4: the batch kernel's 56 ("sum") / 266 ("max") candidate bases, against HiGHS grasp by
    # grasp (cheaper than compiling the vmapped per-grasp engine, whose LP has 792 / 8008 bases)
    p, n, C = _planar_batch(rng, 64, 4, 0.4)
    one = [rg.Contacts.planar(p[i], n[i], mu=0.4) for i in range(64)]
    mine = rg.min_preload_batch(C, W_BOX, objective="sum")
    fin = _check_batch(mine, np.array([_reference_lp(c, W_BOX, "sum") for c in one]))
    assert fin.sum() >= 10 and (~fin).sum() >= 3
    mine = rg.min_preload_batch(C, W_BOX, objective="max")
    # the max LP written row by row in this file, and the reference module's
    ref = np.array([highs_preload(p[i], n[i], 0.4, W_BOX, "max") for i in range(64)])
    _check_batch(mine, ref)
    _check_batch(mine, np.array([_reference_lp(c, W_BOX, "max") for c in one]))
    # frictionless k = 5: m = 2, the cone rows are f^n >= offsets
    _, _, C5 = _planar_batch(rng, 32, 5, 0.0)
    C5 = C5.replace(model="frictionless")
    Wf = rg.WrenchSet.box([-0.1, -0.1, -0.001], [0.1, 0.1, 0.001])
    mine = rg.min_preload_batch(C5, Wf, objective="sum")
    ref = np.array([_reference_lp(jax.tree.map(lambda x, i=i: x[i], C5), Wf, "sum")
                    for i in range(32)])
    assert _check_batch(mine, ref).sum() >= 5


def test_spatial_pyramid_matches_highs(rng):
    B = 12
    u = rng.normal(size=(B, 4, 3))
    p = 0.04 * u / np.linalg.norm(u, axis=-1, keepdims=True)
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    C = jax.vmap(lambda a, b: rg.Contacts.spatial(a, b, mu=0.8))(jnp.asarray(p), jnp.asarray(n))
    W = rg.WrenchSet.box([-1, -1, -1, -0.01, -0.01, -0.01], [1, 1, 1, 0.01, 0.01, 0.01])
    mine = rg.min_preload_batch(C, W, cone="pyramid", facets=4, objective="sum")
    # the independent float64 reference LP by HiGHS, grasp by grasp (it replaces a vmapped
    # engine whose compile cost five times the whole reference)
    fin = np.asarray(mine.feasible)
    assert fin.sum() >= 3 and (~fin).sum() >= 1  # both outcomes exercised
    Wr = reference.Wrenches.from_wrenchset(W)
    for i in range(B):
        prob = reference.Problem(reference.Grasp.from_contacts(
            rg.Contacts.spatial(p[i], n[i], mu=0.8)), Wr, cone="pyramid", facets=4)
        assert not prob.maps.ambiguous.any(), "a near-singular support: the reference is ambiguous"
        ref = reference.preload_lp(prob, "sum")
        assert ref.status == ("optimal" if fin[i] else "infeasible"), (i, ref.status)
        assert int(mine.status[i]) == (rg.PreloadStatus.OPTIMAL if fin[i]
                                       else rg.PreloadStatus.INFEASIBLE)
        if fin[i]:
            assert abs(float(mine.value[i]) - ref.value) <= 1e-7 * ref.value, (i, ref.value)


def test_singular_and_unresistible_grasps_have_their_status():
    # a good three-finger grasp; three contacts at one point (every force passes through it: no
    # torque, G-bar has rank 2); three fingers pushing from one side (no force along -x)
    p = np.array([[[0.05, 0.0], [-0.025, 0.043], [-0.025, -0.043]],
                  [[0.05, 0.0], [0.05, 0.0], [0.05, 0.0]],
                  [[-0.05, 0.02], [-0.05, 0.0], [-0.05, -0.02]]])
    n = np.array([[[-1.0, 0.0], [0.5, -0.866], [0.5, 0.866]],
                  [[-1.0, 0.0], [-0.8, 0.6], [-0.8, -0.6]],
                  [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]])
    C = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.5, check_rank=False))(
        jnp.asarray(p), jnp.asarray(n))
    res = rg.min_preload_batch(C, W_BOX, objective="sum")
    ref = [rg.min_preload(rg.Contacts.planar(p[i], n[i], mu=0.5, check_rank=False), W_BOX,
        objective="sum")
           for i in range(3)]
    S = rg.PreloadStatus
    assert [int(s) for s in res.status] == [S.OPTIMAL, S.RANK_DEFICIENT, S.INFEASIBLE]
    assert [int(s) for s in res.status] == [int(r.status) for r in ref]
    assert np.asarray(res.feasible).tolist() == [True, False, False]
    assert np.all(np.isinf(np.asarray(res.value)[1:]))
    assert np.all(np.isnan(np.asarray(res.forces)[1:]))


def test_float32_agrees_with_float64(rng, float32):
    p, n, _ = _planar_batch(rng, 200, 3, 0.8)
    C32 = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.8))(
        jnp.asarray(p, jnp.float32), jnp.asarray(n, jnp.float32))
    r32 = rg.min_preload_batch(C32, W_BOX, objective="max")
    assert r32.value.dtype == jnp.float32
    ref = np.array([highs_preload(p[i], n[i], 0.8, W_BOX, "max") for i in range(0, 200, 10)])
    v = np.asarray(r32.value)[::10]
    fin = np.isfinite(ref) & np.isfinite(v)
    assert fin.sum() >= 8 and np.mean(np.isfinite(v) == np.isfinite(ref)) >= 0.9
    np.testing.assert_allclose(v[fin], ref[fin], rtol=1e-3)


# ------------------------------------------------------------------ finite kappa is data
def _cache_sizes():
    from robustgrasp import _batched, _robust

    return _batched._min_preload_batch_jit._cache_size(), _robust._min_preload_jit._cache_size()


@pytest.mark.parametrize("method", ["vertex", "ipm"])
def test_finite_kappa_is_data_not_a_compile(rng, method):
    """A second finite stiffness ratio reuses the compiled program (the value is traced data),
    and both values match HiGHS on the independent reference bound at that kappa."""
    B = 24 if method == "vertex" else 8
    p, n, C = _planar_batch(rng, B, 3, 0.8)
    sizes = []
    for kappa in (7.0, 23.0):
        res = rg.min_preload_batch(C, W_BOX, kappa, objective="max", method=method)
        sizes.append(_cache_sizes())
        ref = np.array([highs_preload(p[i], n[i], 0.8, W_BOX, "max", kappa) for i in range(B)])
        v = np.asarray(res.value)
        fin = np.isfinite(ref)
        assert fin.sum() >= 3
        np.testing.assert_array_equal(np.isfinite(v), fin)
        np.testing.assert_allclose(v[fin], ref[fin], rtol=1e-7)
    assert sizes[1] == sizes[0]  # no new compilation for the second finite kappa
    # kappa = inf is another program (other bound maps), and still the paper's bound
    res = rg.min_preload_batch(C, W_BOX, math.inf, objective="max", method=method)
    ref = np.array([highs_preload(p[i], n[i], 0.8, W_BOX, "max") for i in range(B)])
    fin = np.isfinite(ref)
    np.testing.assert_allclose(np.asarray(res.value)[fin], ref[fin], rtol=1e-7)


def test_gradient_in_kappa_matches_highs_differences(rng):
    """Not a public feature (stiffness_ratio is validated as a concrete number), but the traced
    kappa must not give NaN: jax.grad of the value in kappa through the batch program, against
    central differences of the HiGHS reference."""
    from robustgrasp._batched import _make_config, _min_preload_batch_jit

    p, n, C = _planar_batch(rng, 12, 3, 0.8)
    cfg = _make_config(C, 3, "point", 10.0, "max", "pyramid", 8, True, 0.8, "vertex")
    vals = np.asarray(rg.min_preload_batch(C, W_BOX, 10.0, objective="max").value)
    b = int(np.flatnonzero(np.isfinite(vals))[0])

    def value(kappa):
        return _min_preload_batch_jit(C, W_BOX, kappa, cfg).value[b]

    g = float(jax.grad(value)(jnp.asarray(10.0)))
    h = 1e-4
    fd = (highs_preload(p[b], n[b], 0.8, W_BOX, "max", 10.0 + h)
          - highs_preload(p[b], n[b], 0.8, W_BOX, "max", 10.0 - h)) / (2 * h)
    assert math.isfinite(g)
    assert abs(g - fd) <= 1e-4 * (abs(fd) + 1e-3 * abs(vals[b])), (g, fd)


def test_finite_kappa_is_data_float32(rng, float32):
    """float32 at two finite kappas: one compilation, values near HiGHS, feasibility and
    statuses as float64's (the float32 map-error logic reads the traced kappa)."""
    p, n, _ = _planar_batch(rng, 40, 3, 0.8)
    C32 = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.8))(
        jnp.asarray(p, jnp.float32), jnp.asarray(n, jnp.float32))
    sizes = []
    for kappa in (5.0, 40.0):
        r32 = rg.min_preload_batch(C32, W_BOX, kappa, objective="max")
        sizes.append(_cache_sizes()[0])
        assert r32.value.dtype == jnp.float32
        ref = np.array([highs_preload(p[i], n[i], 0.8, W_BOX, "max", kappa) for i in range(40)])
        v = np.asarray(r32.value)
        fin = np.isfinite(ref)
        assert fin.sum() >= 8
        np.testing.assert_array_equal(np.isfinite(v), fin)
        S = rg.PreloadStatus
        np.testing.assert_array_equal(np.asarray(r32.status),
                                      np.where(fin, S.OPTIMAL, S.INFEASIBLE))
        np.testing.assert_allclose(v[fin], ref[fin], rtol=1e-3)
        sf = np.asarray(r32.safety_factor)[fin]
        assert np.all(np.isfinite(sf)) and np.all(sf >= 1.0) and np.all(sf < 1.1)
    assert sizes[1] == sizes[0]


def test_bad_input():
    p = jnp.array([[0.05, 0.0], [-0.025, 0.043], [-0.025, -0.043]])
    n = -p / jnp.linalg.norm(p, axis=-1, keepdims=True)
    one = rg.Contacts.planar(p, n, mu=0.5)
    batch = jax.vmap(lambda a, b: rg.Contacts.planar(a, b, mu=0.5))(p[None], n[None])
    with pytest.raises(ValueError, match="contacts: expected one leading batch axis"):
        rg.min_preload_batch(one, W_BOX, objective="sum")
    with pytest.raises(ValueError, match="contacts"):
        rg.min_preload_batch(p, W_BOX, objective="sum")
    with pytest.raises(ValueError, match="wrenches"):
        rg.min_preload_batch(batch, rg.WrenchSet.box(-np.ones(6), np.ones(6)), objective="sum")
    with pytest.raises(ValueError, match="objective"):
        rg.min_preload_batch(batch, W_BOX, objective="mean")
    with pytest.raises(ValueError, match="stiffness_ratio"):
        rg.min_preload_batch(batch, W_BOX, 0.5, objective="sum")
    for bad in (float("nan"), 0.99, "ten"):  # validated as a number before kappa becomes data
        with pytest.raises(ValueError, match="stiffness_ratio"):
            rg.min_preload_batch(batch, W_BOX, bad, objective="sum")
    with pytest.raises(ValueError, match="stiffness_ratio"):  # a traced kappa is not a number
        jax.jit(lambda kap: rg.min_preload_batch(batch, W_BOX, kap, objective="sum").value)(10.0)
    sp = jnp.array([[0.04, 0, 0], [-0.04, 0, 0], [0, 0.04, 0], [0, 0, 0.04]])
    pt = jax.vmap(lambda a: rg.Contacts.spatial(a, -a / 0.04, mu=0.5))(sp[None])
    with pytest.raises(ValueError, match="cone: .*polyhedral"):
        rg.min_preload_batch(pt, rg.WrenchSet.box(-np.ones(6), np.ones(6)), cone="exact",
                             method="vertex", objective="sum")
    soft = jax.vmap(lambda a: rg.Contacts.spatial(a, -a / 0.04, mu=0.5, model="soft",
                                                  torsion=0.01))(sp[None])
    # soft fingers: solved one grasp at a time (no batch-last kernel), the answer of the HiGHS
    # reference LP (pyramid and torsion rows; cheaper than compiling the one-grasp engine too)
    Wb = rg.WrenchSet.box(-np.ones(6), np.ones(6))
    rs = rg.min_preload_batch(soft, Wb, cone="pyramid", objective="sum")
    prob = reference.Problem(reference.Grasp.from_contacts(jax.tree.map(lambda x: x[0], soft)),
                             reference.Wrenches.from_wrenchset(Wb), cone="pyramid", facets=8)
    assert not prob.maps.ambiguous.any()
    r1 = reference.preload_lp(prob, "sum")
    assert r1.status == "optimal" and int(rs.status[0]) == rg.PreloadStatus.OPTIMAL
    assert abs(float(rs.value[0]) - r1.value) <= 1e-7 * r1.value
