"""The one cone-row builder: rows against formulas written here, and every consumer gets them."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import _certify, _closure, _problem, _robust
from robustgrasp._friction import cone_edges, cone_rows, local_rows

T4 = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / np.sqrt(3)
MU = [0.5, 0.8, 1.3, 0.0]


def _planar():
    a = np.deg2rad([90, 210, 330, 45])
    p = np.stack([np.cos(a), np.sin(a)], 1)
    return rg.Contacts.planar(p, -p, mu=MU)


def _spatial(model="point"):
    if model == "frictionless":
        P = np.concatenate([T4, -0.5 * T4, [[0.3, 0.1, 0.2]]])
        return rg.Contacts.spatial(P, -P, model="frictionless")
    if model == "soft":
        return rg.Contacts.spatial(T4, -T4, mu=MU, model="soft", torsion=[0.1, 0.2, 0.3, 0.4])
    return rg.Contacts.spatial(T4, -T4, mu=MU, model=model)


def _hand_rows(contacts, facets, include_normal, cone="pyramid"):
    """The rows written out from the formulas, one contact at a time (independent loops)."""
    D = contacts.n_coords
    c = len(contacts.coords)
    out = []
    mu = np.asarray(contacts.mu, float)
    gam = np.asarray(contacts.torsion, float)
    for i in range(contacts.k):
        base = i * c

        def row(**entries):
            r = np.zeros(D)
            for name, v in entries.items():
                r[base + contacts.coords.index(name)] = v
            out.append(r)

        if contacts.model == "frictionless":
            row(n=1.0)
            continue
        if contacts.dim == 2:
            row(t=-1.0, n=mu[i])  # -f_t + mu f_n >= 0
            row(t=1.0, n=mu[i])
        elif cone == "pyramid":
            for j in range(facets):
                phi = 2 * np.pi * j / facets
                # cos(phi) f_t1 + sin(phi) f_t2 <= mu cos(pi/p) f_n
                row(t1=-np.cos(phi), t2=-np.sin(phi), n=mu[i] * np.cos(np.pi / facets))
        if contacts.model == "soft":
            row(tau=-1.0, n=gam[i])
            row(tau=1.0, n=gam[i])
        if include_normal or (contacts.dim == 3 and cone == "exact"):
            row(n=1.0)
    return np.array(out)


CASES = [
    ("planar", _planar),
    ("planar-frictionless", lambda: rg.Contacts.planar(
        [[1.0, 0.1], [-1, 0.3], [0.2, 1], [0.1, -1]], [[-1.0, 0], [1, 0], [0, -1], [0.3, 1]],
        model="frictionless")),
    ("spatial", _spatial),
    ("soft", lambda: _spatial("soft")),
    ("spatial-frictionless", lambda: _spatial("frictionless")),
]


@pytest.mark.parametrize("name,make", CASES)
@pytest.mark.parametrize("facets,normal,cone", [(3, False, "pyramid"), (8, True, "pyramid"),
                                                (8, False, "exact")])
def test_rows_match_hand_formula(name, make, facets, normal, cone):
    c = make()
    ref = _hand_rows(c, facets, normal, cone)
    Cn, own = cone_rows(c, cone, facets, normal, xp=np)
    Cj, own_j = cone_rows(c, cone, facets, normal)
    np.testing.assert_allclose(Cn, ref, rtol=0, atol=1e-15)
    # the jnp and numpy forms come from one definition: bit-identical in float64
    np.testing.assert_array_equal(np.asarray(Cj), Cn)
    np.testing.assert_array_equal(own, own_j)
    # each row touches only its owner's coordinates
    c_len = len(c.coords)
    for r, i in zip(Cn, own):
        nz = np.flatnonzero(r)
        assert np.all(nz // c_len == i)


def test_pyramid_is_inscribed_and_edges_on_facets():
    """Facet rows vanish on the two adjacent edges, and edges lie on the Coulomb cone."""
    c = _spatial()
    p = 8
    E = cone_edges(c, p)  # (k, p, 3)
    H = local_rows(3, "point", np.asarray(c.mu, float), cone="pyramid", facets=p, xp=np)
    for i in range(c.k):
        mu = MU[i]
        # edges on the Coulomb cone: ||f_t|| = mu f_n
        np.testing.assert_allclose(np.linalg.norm(E[i, :, :2], axis=1), mu, atol=1e-15)
        vals = H[i] @ E[i].T  # (facets, edges) >= 0, zero on edges j-1 and j of facet j
        assert np.all(vals >= -1e-15)
        for j in range(p):
            np.testing.assert_allclose(vals[j, [j - 1, j]], 0.0, atol=1e-14)
        # the pyramid's points on the unit circle of directions are inside the Coulomb cone:
        # max over directions of the pyramid's tangential reach = mu
        th = np.linspace(0, 2 * np.pi, 721)
        dirs = np.stack([np.cos(th), np.sin(th)], 1)
        # reach along d: min over facets of mu cos(pi/p) / (cos(phi - th)) where positive
        phi = 2 * np.pi * np.arange(p) / p
        cosd = np.cos(phi[None] - th[:, None])
        reach = np.min(np.where(cosd > 0, mu * np.cos(np.pi / p) / np.where(cosd > 0, cosd, 1),
                                np.inf), axis=1)
        assert np.all(reach <= mu * (1 + 1e-12))
        del dirs


def test_outer_pyramid_contains_coulomb():
    mu = np.array([0.7])
    H = local_rows(3, "point", mu, cone="pyramid", facets=5, outer=True, xp=np)[0]
    th = np.linspace(0, 2 * np.pi, 101)
    pts = np.stack([0.7 * np.cos(th), 0.7 * np.sin(th), np.ones_like(th)], 1)
    assert np.all(H @ pts.T >= -1e-14)


@pytest.mark.parametrize("name,make", CASES)
def test_every_consumer_gets_the_same_rows(name, make):
    c = make()
    ref = _hand_rows(c, 8, True)
    # the preload engine (jnp)
    C_r, _ = _robust._cone_rows(c, "pyramid", 8, True)
    np.testing.assert_allclose(np.asarray(C_r), ref, atol=1e-15)
    # robust_constraints exposes them
    box = rg.WrenchSet.box(-0.1 * np.ones(c.wrench_dim), 0.1 * np.ones(c.wrench_dim))
    C_rc, _, _ = rg.robust_constraints(c, box, cone="pyramid")
    nrm = _robust._needs_normal_rows(c)
    np.testing.assert_allclose(np.asarray(C_rc), _hand_rows(c, 8, nrm), atol=1e-15)
    # the HiGHS LP data: the same rows, scaled to unit norm
    W = rg.WrenchSet.box(-0.1 * np.ones(c.wrench_dim), 0.1 * np.ones(c.wrench_dim))
    data = _problem.highs_lp(c, W, _problem.PreloadProblem(cone="pyramid"), True)
    if data is not None:
        u = ref / np.linalg.norm(ref, axis=1, keepdims=True)
        np.testing.assert_allclose(data["C"], u, atol=1e-15)
    # the closure LP: per contact the same rows in local coordinates, normal row first
    if True:
        rows = _closure._cone_rows(c, 8, False)
        cl = len(c.coords)
        for i, H in enumerate(rows):
            mine = ref[np.repeat(np.arange(c.k), len(ref) // c.k) == i][:, i * cl:(i + 1) * cl]
            assert H.shape == mine.shape
            # same set of rows (the closure puts the normal row first)
            np.testing.assert_allclose(H[1:], mine[:-1], atol=1e-15)
            np.testing.assert_allclose(H[0], mine[-1], atol=1e-15)
    # the certificate's pyramid slack (numpy form) = min over the hand rows, unit-normalised
    rng = np.random.default_rng(0)
    F = rng.normal(size=(5, c.n_coords))
    S = _certify._pyramid_slack(c, F, 8, unit=False)
    own = np.repeat(np.arange(c.k), len(ref) // c.k)
    for i in range(c.k):
        np.testing.assert_allclose(S[:, i], np.min(F @ ref[own == i].T, axis=1), atol=1e-14)


def test_batched_kernel_rows_are_the_engine_rows():
    a = np.deg2rad([90, 210, 330])
    p = np.stack([np.cos(a), np.sin(a)], 1)
    cs = jax.vmap(lambda q: rg.Contacts.planar(q, -q, mu=0.5))(jnp.stack([p, 1.5 * p]))
    Cb, _ = jax.vmap(lambda c: cone_rows(c, "pyramid", 8, False))(cs)
    one = rg.Contacts.planar(p, -p, mu=0.5)
    np.testing.assert_array_equal(np.asarray(Cb[0]), np.asarray(_robust._cone_rows(
        one, "pyramid", 8, False)[0]))


def test_edges_soft_and_planar():
    c = _spatial("soft")
    E = cone_edges(c, 6)
    assert E.shape == (4, 12, 4)
    g = np.broadcast_to(np.array([0.1, 0.2, 0.3, 0.4])[:, None], (4, 6))
    np.testing.assert_allclose(E[:, :6, 3], g)
    np.testing.assert_allclose(E[:, 6:, 3], -g)
    th = 2 * math.pi * (np.arange(6) + 0.5) / 6
    np.testing.assert_allclose(E[1, :6, 0], 0.8 * np.cos(th), atol=1e-15)
    E2 = cone_edges(_planar())
    np.testing.assert_allclose(E2[:, :, 0], np.stack([-np.array(MU), np.array(MU)], 1))


def test_bad_arguments():
    with pytest.raises(ValueError, match="facets"):
        cone_rows(_spatial(), "pyramid", 2, xp=np)
    with pytest.raises(ValueError, match="normal"):
        local_rows(2, "point", np.ones(2), normal="middle", xp=np)
    with pytest.raises(ValueError, match="cone"):
        local_rows(3, "point", np.ones(2), cone="coulomb", xp=np)
