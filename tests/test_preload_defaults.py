"""One set of defaults: objective="max", cone="exact" in every preload entry point."""

import inspect

import numpy as np
import pytest
from scipy.optimize import linprog

import robustgrasp as rg

W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])


def test_signature_defaults():
    for f in (rg.min_preload, rg.min_preload_batch):
        sig = inspect.signature(f)
        assert sig.parameters["objective"].default == "max"
        assert sig.parameters["cone"].default == "exact"
    for f in (rg.robust_margin, rg.smooth_robust_margin, rg.robust_constraints):
        assert inspect.signature(f).parameters["cone"].default == "exact"
    assert inspect.signature(rg.required_preload).parameters["objective"].default == "max"


def _highs_max(contacts, W):
    """min t s.t. G f = 0, f + A_n w_j in the planar cones for all maps n, vertices j; f_n <= t.

    Independent: the bound points by brute force over the supports with numpy.linalg."""
    import itertools

    G = np.asarray(rg.grasp_matrix(contacts), float)
    r, D = G.shape
    mu = np.asarray(contacts.mu, float)
    V = np.asarray(W.vertices, float)
    pts = []
    for S in itertools.combinations(range(D), r):
        GS = G[:, S]
        if abs(np.linalg.det(GS)) < 1e-12:
            continue
        for w in V:
            b = np.zeros(D)
            b[list(S)] = -np.linalg.solve(GS, w)
            pts.append(b)
    pts.append(np.zeros(D))  # the preload alone (include_unloaded)
    pts = np.array(pts)
    k = contacts.k
    A_ub, b_ub = [], []
    for b in pts:
        for i in range(k):
            for s in (-1.0, 1.0):  # s f_t - mu f_n <= 0 at f + b
                row = np.zeros(D + 1)
                row[2 * i], row[2 * i + 1] = s, -mu[i]
                A_ub.append(row)
                b_ub.append(-(s * b[2 * i] - mu[i] * b[2 * i + 1]))
    for i in range(k):
        row = np.zeros(D + 1)
        row[2 * i + 1], row[D] = 1.0, -1.0
        A_ub.append(row)
        b_ub.append(0.0)
    c = np.zeros(D + 1)
    c[D] = 1.0
    res = linprog(c, A_ub=np.array(A_ub), b_ub=np.array(b_ub),
                  A_eq=np.hstack([G, np.zeros((r, 1))]), b_eq=np.zeros(r),
                  bounds=[(None, None)] * (D + 1), method="highs")
    assert res.status == 0
    return res.fun


@pytest.mark.parametrize("params", [[0.0, 1 / 3, 2 / 3], [0.05, 0.4, 0.71]])
def test_min_preload_and_required_preload_agree_by_default(params):
    shape = rg.shapes.Ellipse(0.05, 0.04)
    mu = 0.5
    c = shape.contacts(np.asarray(params), mu)
    a = float(rg.min_preload(c, W).value)
    b = float(rg.required_preload(np.asarray(params), shape, W, mu))
    assert a == pytest.approx(b, rel=1e-9)
    assert a == pytest.approx(_highs_max(c, W), rel=1e-6)
    # and the batch alias, by default, gives the same number
    import jax

    cs = jax.tree.map(lambda x: np.asarray(x)[None], c)
    assert float(rg.min_preload_batch(cs, W).value[0]) == pytest.approx(a, rel=1e-9)


def test_robust_constraints_exact_is_planar_only():
    T = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / np.sqrt(3)
    c = rg.Contacts.spatial(T, -T, mu=0.5)
    W6 = rg.WrenchSet.box(-0.1 * np.ones(6), 0.1 * np.ones(6))
    with pytest.raises(ValueError, match="cone"):
        rg.robust_constraints(c, W6)
    C, b, _ = rg.robust_constraints(c, W6, cone="pyramid", facets=4)
    assert C.shape == (4 * 4, 12)
