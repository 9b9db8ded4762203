"""Certified screening of a search batch (robustgrasp._screen), against independent references.

References: sorting the exact values (the elites a full scoring keeps); the preload LP over a
subset of the stiffness corners and over all of them rebuilt here in numpy (corner maps
-Sigma G^T (G Sigma G^T)^{-1}, the inscribed 8-facet pyramid, the box support) and solved by
scipy HiGHS.
"""

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

import robustgrasp as rg
from robustgrasp import _screen
from robustgrasp import _synthesis as S
from test_soa_spatial import W6, np_gbar, np_pyramid

CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def test_screened_scores_keep_the_elites_of_full_scoring():
    """Synthetic lower bounds (exact value times a factor in [0.6, 1], some unknown, the
    infeasible ones proven): the screened elites, their order and values are those of sorting
    every exact value, fewer than all candidates are evaluated, and every candidate left out
    is worse than the n_elite-th best."""
    rng = np.random.default_rng(3)
    B, n_elite, chunk = 200, 7, 16
    exact = rng.uniform(1.0, 10.0, B)
    exact[rng.choice(B, 30, replace=False)] = np.inf
    exact[5] = exact[17] = np.sort(exact)[n_elite - 1]  # a tie at the elite boundary
    lb = exact * rng.uniform(0.6, 1.0, B)
    lb[rng.choice(B, 5, replace=False)] = -np.inf  # the bound says nothing
    lb[np.isinf(exact) & (rng.uniform(size=B) < 0.5)] = np.inf  # proven infeasible
    ex, lbj = jnp.asarray(exact), jnp.asarray(lb)

    def block(idx, bounds, aux):
        return ex[idx], jnp.isfinite(ex[idx]), lbj[idx], idx[0] + 1

    def f():
        return _screen.screen_loop(B, n_elite, chunk, block, lambda e: e, jnp.int32(0),
                                   ex.dtype)

    val, ok, n, lbo, aux = (np.asarray(x) for x in jax.jit(f)())
    assert int(aux) == 1  # the pilot's aux is kept
    # the returned bounds: the exact value where evaluated (the pilot, the first block, always
    # is), the given bound elsewhere
    assert np.all((lbo == lb) | (lbo == exact))
    np.testing.assert_array_equal(lbo[:chunk], exact[:chunk])
    np.testing.assert_array_equal(lbo[np.isfinite(val)], exact[np.isfinite(val)])
    ref = np.argsort(exact, kind="stable")[:n_elite]
    got = np.argsort(val, kind="stable")[:n_elite]
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(val[got], exact[ref])
    assert n_elite <= n < B
    kth = np.sort(exact)[n_elite - 1]
    assert np.all(exact[~np.isfinite(val)] >= kth)
    assert np.all(ok[np.isfinite(val)]) and not np.any(ok[lb == np.inf])


def _np_corner_offsets(G, mu, kappa, pats, facets=8):
    """Pyramid offsets max over the corner patterns (bit d: sigma_d = kappa) of h_W, numpy."""
    D = G.shape[1]
    C = np_pyramid(mu, facets, False)
    lo, hi = np.min(W6.vertices, axis=0), np.max(W6.vertices, axis=0)
    c, r = (lo + hi) / 2, (hi - lo) / 2
    best = np.full(len(C), -np.inf)
    for n in pats:
        s = np.where((int(n) >> np.arange(D)) & 1, kappa, 1.0)
        A = -(s[:, None] * G.T) @ np.linalg.inv(G @ (s[:, None] * G.T))  # (D, 6)
        dirs = -C @ A  # (L, 6): -A^T C_l^T
        best = np.maximum(best, dirs @ c + np.abs(dirs) @ r)
    return C, np.maximum(best, 0.0)


def _np_lp(G, C, c, k):
    """min max_i f_i^n s.t. G f = 0, C f >= c (HiGHS): the value or +inf."""
    D = G.shape[1]
    rows = [np.concatenate([r, [0.0]]) for r in C]
    rhs = list(c)
    for i in range(k):
        r = np.zeros(D + 1)
        r[3 * i + 2], r[D] = -1.0, 1.0
        rows.append(r)
        rhs.append(0.0)
    cost = np.zeros(D + 1)
    cost[D] = 1.0
    res = linprog(cost, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.concatenate([G, np.zeros((6, 1))], 1), b_eq=np.zeros(6),
                  bounds=[(None, None)] * (D + 1), method="highs")
    return res.fun if res.status == 0 else math.inf


@pytest.mark.slow
def test_screened_search_scores_match_highs_on_all_corners():
    """Sphere k = 3, kappa = 10, 128 candidates, 4 elites: the screened scores' elites and
    values are those of the HiGHS LP over all 512 corners of every candidate, each lower bound
    is the HiGHS LP over the screening corners alone (<= the exact value), and every candidate
    left out is provably worse than the 4th best."""
    problem = rg.GraspProblem(rg.shapes.Sphere(0.04), 3, W6, mu=0.5, stiffness_ratio=10.0)
    obj, data = S._search_objective(problem, None)
    n_elite, B = 4, 128
    z = obj.sample(jax.random.PRNGKey(5), B, data)
    val, ok, n, lb, corners = (np.asarray(x) for x in
                               jax.jit(obj._screened, static_argnums=2)(z, data, n_elite))
    _, _, c = jax.vmap(lambda zi: S._final_jit(zi, data, obj))(z)
    P, F = np.asarray(c.points, float), np.asarray(c.frames, float)
    ex, lbr = np.empty(B), np.empty(B)
    for b in range(B):
        G = np_gbar(P[b], F[b])
        C, cf = _np_corner_offsets(G, np.full(3, 0.5), 10.0, range(512))
        ex[b] = _np_lp(G, C, cf, 3)
        C, cs = _np_corner_offsets(G, np.full(3, 0.5), 10.0, corners)
        lbr[b] = _np_lp(G, C, cs, 3)
    # returned bounds: the exact value where scored exactly (the pilot, the first block, and
    # the exact rounds), elsewhere the LP over the screening corners
    pilot = np.arange(B) < _screen.screen_sizes(n_elite, 9)[0]
    np.testing.assert_allclose(lb[pilot], ex[pilot], rtol=1e-7, atol=1e-9)
    scored = np.isfinite(val)
    np.testing.assert_allclose(val[scored], ex[scored], rtol=1e-7)
    rest = ~pilot & ~scored
    fin = rest & np.isfinite(lb) & np.isfinite(lbr)
    assert fin.sum() >= 10
    np.testing.assert_allclose(lb[fin], lbr[fin], rtol=1e-7, atol=1e-9)
    assert np.all(np.isinf(lbr[rest & (lb == np.inf)]))
    assert np.all(lbr <= ex * (1 + 1e-9) + 1e-12)
    assert np.all(np.isinf(ex[lb == np.inf]))  # a proof of infeasibility is right
    ref = np.argsort(ex, kind="stable")[:n_elite]
    got = np.argsort(val, kind="stable")[:n_elite]
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_allclose(val[got], ex[ref], rtol=1e-7)
    kth = ex[ref[-1]]
    assert np.all(ex[~np.isfinite(val)] >= kth)
    assert n < B and len(set(corners.tolist())) > 8


def test_planar_and_kappa_inf_objectives_are_not_screened():
    """Where the screen does not apply the hook is the plain score: the same program."""
    W3 = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    for problem in (rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.03), 3, W3, mu=0.5),
                    rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.03), 3, W3, mu=0.5,
                                    stiffness_ratio=10.0),
                    rg.GraspProblem(rg.shapes.Sphere(0.04), 3, W6, mu=0.5)):
        obj, data = S._search_objective(problem, None)
        z = obj.sample(jax.random.PRNGKey(0), 64, data)
        a = jax.make_jaxpr(lambda z: obj.score_elites(z, data, 4))(z)
        b = jax.make_jaxpr(lambda z: obj.score(z, data))(z)
        assert str(a) == str(b)


@pytest.mark.slow
def test_screened_cem_follows_the_trajectory_of_full_scoring():
    """A CEM run with screening equals the run that scores every candidate exactly: the same
    elites every iteration, hence the same best point, value and history (sphere k = 3,
    kappa = 10; CI: two iterations)."""
    problem = rg.GraspProblem(rg.shapes.Sphere(0.04), 3, W6, mu=0.5, stiffness_ratio=10.0)
    obj, data = S._search_objective(problem, None)
    full = dataclasses.replace(obj, screen=False)
    cem = rg.CEM(n_samples=256, n_iters=2 if CI else 4)
    key = S._prng_key(0)
    a, b = cem.run(obj, data, key), cem.run(full, data, key)
    np.testing.assert_array_equal(a.elites, b.elites)
    np.testing.assert_allclose(a.elite_values, b.elite_values, rtol=1e-12)
    assert a.value == pytest.approx(b.value, rel=1e-12)
    np.testing.assert_allclose(a.history["best"], b.history["best"], rtol=1e-12)
