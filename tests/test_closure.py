"""Force / form closure, the closure margin, epsilon metric and task-wrench quality.

References: Mason's counts (4 planar, 7 spatial frictionless contacts), closed-form two-finger
margins, qhull on the contact wrenches (Mason's theorem (6)), brute-force Minkowski sums.
"""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.spatial

import robustgrasp as rg
from robustgrasp import _closure


def hull_origin_interior(V, tol=1e-9):
    try:
        h = scipy.spatial.ConvexHull(V)
    except scipy.spatial.QhullError:
        return False
    return bool(np.all(h.equations[:, -1] < -tol))


def rand_planar(rng, k, mu=0.5, model="point"):
    """k contacts on the unit circle-ish boundary with random inward-ish normals."""
    th = rng.uniform(0, 2 * np.pi, k)
    p = np.stack([np.cos(th), np.sin(th)], -1) * rng.uniform(0.5, 1.5, (k, 1))
    a = th + np.pi + rng.uniform(-0.8, 0.8, k)
    n = np.stack([np.cos(a), np.sin(a)], -1)
    return rg.Contacts.planar(p, n, mu=mu, model=model)


def cube_contacts(rng, k):
    face = rng.integers(0, 6, size=k)
    pts = rng.uniform(-0.8, 0.8, size=(k, 3))
    nrm = np.zeros((k, 3))
    for i, f in enumerate(face):
        ax, s = f // 2, 1 if f % 2 else -1
        pts[i, ax] = s
        nrm[i, ax] = -s
    return pts, nrm


def tilted_pair(alpha, mu, spatial=False, model="point", torsion=0.0):
    """Two contacts at (-1, 0) and (1, 0) whose normals make angle alpha with the line joining
    them (point-symmetric). The only equilibrium is a squeeze along that line; with unit mean
    normal force f_n = 1, f_t = tan(alpha), so the closure margin is 1 - tan(alpha) / mu."""
    n1 = [math.cos(alpha), math.sin(alpha)]
    n2 = [-math.cos(alpha), -math.sin(alpha)]
    if not spatial:
        return rg.Contacts.planar([[-1, 0], [1, 0]], [n1, n2], mu=mu, model=model)
    return rg.Contacts.spatial(
        [[-1, 0, 0], [1, 0, 0]], [n1 + [0], n2 + [0]], mu=mu, model=model, torsion=torsion
    )


# ----------------------------------------------------------------------------- force closure
def test_antipodal_planar_mu_positive_closed_mu_zero_not():
    for mu in (0.05, 0.3, 1.0):
        r = rg.force_closure(tilted_pair(0.0, mu))
        assert r.closed and r.rank == 3
        assert r.margin == pytest.approx(1.0, abs=1e-9)  # f = unit normal squeeze, f_t = 0
    r = rg.force_closure(tilted_pair(0.0, 0.0))
    assert not r.closed and r.rank == 1  # two frictionless lines of action: rank 1


@pytest.mark.parametrize("alpha,mu", [(0.2, 0.5), (0.4, 0.5), (0.6, 0.5), (0.3, 1.2)])
def test_two_finger_margin_closed_form(alpha, mu):
    """Nguyen's two-finger test: closure iff the joining line is inside both cones."""
    want = 1 - math.tan(alpha) / mu
    r = rg.force_closure(tilted_pair(alpha, mu))
    assert r.margin == pytest.approx(want, abs=1e-9)
    assert r.closed == (math.tan(alpha) < mu)
    if r.closed:  # the preload is an equilibrium strictly inside the cones (Lemma 5.1 premise)
        c = tilted_pair(alpha, mu)
        G = np.asarray(rg.grasp_matrix(c))
        assert np.linalg.norm(G @ r.preload) < 1e-9
        f = r.preload.reshape(2, 2)
        s = np.abs(f[:, 0]) / (mu * f[:, 1])
        assert np.all(s < 1) and np.allclose(f[:, 1], 1.0)


def test_soft_finger_pair_coulomb_bracket():
    """Two soft fingers close spatially; the Coulomb margin is bracketed around 1 - tan/mu."""
    alpha, mu = 0.3, 0.6
    want = 1 - math.tan(alpha) / mu
    c = tilted_pair(alpha, mu, spatial=True, model="soft", torsion=0.01)
    r = rg.force_closure(c, cone="coulomb")
    assert r.closed and r.status == "decided"
    assert r.margin <= want + 1e-9 <= r.margin_upper + 2e-9
    # the effective friction coefficient lies in [mu cos(pi/p), mu] (inscribed pyramid) and in
    # [mu, mu / cos(pi/p)] (circumscribed), so the bracket width is bounded accordingly
    p = int(r.cone.split("(")[1][:-1])
    cp = math.cos(math.pi / p)
    assert r.margin_upper - r.margin <= math.tan(alpha) / mu * (1 / cp - cp) + 1e-9
    # point contacts (no torsion): rotation about the joining line is free -> rank 5
    rp = rg.force_closure(tilted_pair(alpha, mu, spatial=True), cone="coulomb")
    assert not rp.closed and rp.rank == 5


@pytest.mark.parametrize("k", [2, 3, 4])
def test_planar_force_closure_matches_hull_of_wrench_edges(rng, k):
    """force_closure <=> 0 in int conv(contact wrench edges) (Mason (6)); qhull reference."""
    seen = set()
    for _ in range(25):
        mu = float(rng.uniform(0.0, 0.8))
        c = rand_planar(rng, k, mu)
        r = rg.force_closure(c)
        W = _closure.contact_wrench_edges(c, length_scale=1.0).reshape(-1, 3)
        ref = hull_origin_interior(W)
        if abs(r.margin) < 1e-6:  # boundary cases: both tests at tolerance
            continue
        assert r.closed == ref
        assert rg.contact_wrench_cone(c).is_whole_space == ref
        seen.add(ref)
    assert seen == {True, False} or k == 2


def test_spatial_pyramid_closure_matches_hull(rng):
    seen = set()
    for _ in range(15):
        p, n = cube_contacts(rng, 3)
        c = rg.Contacts.spatial(p, n, mu=float(rng.uniform(0.2, 0.8)))
        r = rg.force_closure(c, n_facets=6)
        W = _closure.contact_wrench_edges(c, n_facets=6).reshape(-1, 6)
        if abs(r.margin) < 1e-6:
            continue
        assert r.closed == hull_origin_interior(W)
        # inscribed pyramid is conservative: Coulomb closes whenever the pyramid does
        rc = rg.force_closure(c, cone="coulomb")
        assert rc.margin_upper >= r.margin - 1e-9
        if r.closed:
            assert rc.closed
        seen.add(r.closed)
    assert seen == {True, False}


# ----------------------------------------------------------------------------- form closure
def test_frictionless_planar_three_never_four_well_placed_yes(rng):
    for _ in range(50):
        c = rand_planar(rng, 3, model="frictionless")
        assert not rg.form_closure(c).closed
        assert not rg.force_closure(c).closed
        assert not hull_origin_interior(np.asarray(rg.contact_screws(c)))
    # a well-placed four: screws (1, 0, -.5), (-1, 0, -.5), (0, 1, .3), (0, -1, .3) vanish with
    # weights (1, 1, 5/3, 5/3) > 0 and have rank 3
    c = rg.Contacts.planar(
        [[-1, 0.5], [1, -0.5], [0.3, -1], [-0.3, 1]],
        [[1, 0], [-1, 0], [0, 1], [0, -1]],
        model="frictionless",
    )
    r = rg.form_closure(c)
    assert r.closed and r.margin > 0.1
    assert hull_origin_interior(np.asarray(rg.contact_screws(c)))
    # the same four with all torques of one sign are not closed
    bad = rg.Contacts.planar(
        [[-1, 0.5], [1, -0.5], [0.5, 1], [-0.5, -1]],
        [[1, 0], [-1, 0], [0, -1], [0, 1]],
        model="frictionless",
    )
    assert not rg.form_closure(bad).closed
    # random fours agree with qhull
    for _ in range(30):
        c = rand_planar(rng, 4, model="frictionless")
        r = rg.form_closure(c)
        if abs(r.margin) > 1e-6:
            assert r.closed == hull_origin_interior(np.asarray(rg.contact_screws(c)))


#: seven frictionless contacts on the cube [-1, 1]^3 found by random search, checked by qhull
GOOD_SEVEN_POINTS = [
    [0.44, 0.69, -1.0],
    [-0.58, -1.0, 0.28],
    [-0.13, -1.0, -0.53],
    [0.4, -0.67, 1.0],
    [-0.39, 1.0, -0.23],
    [1.0, -0.21, -0.28],
    [-1.0, -0.29, 0.31],
]
GOOD_SEVEN_NORMALS = [
    [0, 0, 1],
    [0, 1, 0],
    [0, 1, 0],
    [0, 0, -1],
    [0, -1, 0],
    [-1, 0, 0],
    [1, 0, 0],
]


def test_frictionless_spatial_six_never_seven_yes(rng):
    for _ in range(30):
        p, n = cube_contacts(rng, 6)
        c = rg.Contacts.spatial(p, n, model="frictionless")
        assert not rg.form_closure(c).closed
    c = rg.Contacts.spatial(GOOD_SEVEN_POINTS, GOOD_SEVEN_NORMALS, model="frictionless")
    assert hull_origin_interior(np.asarray(rg.contact_screws(c)))
    r = rg.form_closure(c)
    assert r.closed and r.rank == 6 and r.margin > 1e-3
    # dropping any one contact breaks it (six never suffice)
    for i in range(7):
        keep = [j for j in range(7) if j != i]
        c6 = rg.Contacts.spatial(
            np.array(GOOD_SEVEN_POINTS)[keep],
            np.array(GOOD_SEVEN_NORMALS)[keep],
            model="frictionless",
        )
        assert not rg.form_closure(c6).closed


def test_form_closure_ignores_friction():
    c = tilted_pair(0.0, 0.8)
    assert rg.force_closure(c).closed and not rg.form_closure(c).closed


def test_bad_input():
    c = tilted_pair(0.0, 0.5)
    with pytest.raises(ValueError, match="cone"):
        rg.force_closure(c, cone="ellipse")
    with pytest.raises(ValueError, match="facets"):
        rg.force_closure(tilted_pair(0.0, 0.5, spatial=True, model="soft"), n_facets=2)
    with pytest.raises(ValueError, match="contacts"):
        rg.force_closure(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="norm"):
        rg.epsilon_metric(c, norm="l2")
    with pytest.raises(ValueError, match="wrenches"):
        rg.task_wrench_quality(c, np.zeros((2, 6)))
    with pytest.raises(ValueError, match="length_scale"):
        rg.epsilon_metric(c, length_scale=0.0)
    # a 6-D L-inf Minkowski sum too large for qhull is refused up front (41^3 points)
    s3 = rg.Contacts.spatial(
        [[-1, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [-1, 0, 0], [0, -1, 0]], mu=0.5
    )
    with pytest.raises(ValueError, match="Minkowski"):
        rg.epsilon_metric(s3, "linf", n_facets=40)


# ----------------------------------------------------------------------------- quality
def brute_force_hull(contacts, norm, n_facets=8, length_scale=1.0):
    """The Ferrari-Canny wrench set built naively (all sums / the whole union), qhull'ed."""
    E = _closure.contact_wrench_edges(contacts, n_facets, length_scale)
    r = E.shape[-1]
    if norm == "l1":
        pts = np.vstack([np.zeros((1, r)), E.reshape(-1, r)])
    else:
        opts = [np.vstack([np.zeros((1, r)), e]) for e in E]
        pts = np.array([sum(c) for c in itertools.product(*opts)])
    return scipy.spatial.ConvexHull(pts)


@pytest.mark.parametrize("norm", ["linf", "l1"])
def test_epsilon_metric_vs_convex_hull(rng, norm):
    done = 0
    for _ in range(30):
        c = rand_planar(rng, 3, float(rng.uniform(0.2, 0.8)))
        if not rg.force_closure(c).closed:
            assert rg.epsilon_metric(c, norm) == pytest.approx(0.0, abs=1e-9)
            continue
        for ell in (1.0, 0.5):
            eps = rg.epsilon_metric(c, norm, length_scale=ell)
            h = brute_force_hull(c, norm, length_scale=ell)
            assert eps == pytest.approx(np.min(-h.equations[:, -1]), rel=1e-9, abs=1e-12)
            # the support function's minimum over unit directions is the inradius: sampled
            # (no qhull), it never goes below eps (the eps-ball is inside the wrench set)
            E = _closure.contact_wrench_edges(c, length_scale=ell)

            def support(u, E=E):
                u = np.atleast_2d(u)
                u = u / np.linalg.norm(u, axis=1, keepdims=True)
                proj = np.einsum("kmr,ur->ukm", E, u)
                if norm == "linf":
                    return np.maximum(proj.max(-1), 0).sum(-1)
                return np.maximum(proj.reshape(len(u), -1).max(-1), 0)

            U = rng.normal(size=(20000, 3))
            h_u = support(U)
            # (angular spacing of 20000 samples ~ 0.025 rad: a loose upper check)
            assert eps - 1e-12 <= np.min(h_u) <= eps + 0.1 * np.abs(E).sum((0, 1)).max()
        done += 1
    assert done >= 5


def test_epsilon_metric_l1_antipodal_closed_form():
    """Antipodal pair at (+-1, 0): the L1 wrench set is the tetrahedron conv{(+-1, +-mu, +-mu),
    xyz < 0} (plus the origin inside), i.e. a regular tetrahedron scaled by (1, mu, mu): every
    facet is at distance mu / sqrt(mu^2 + 2)."""
    for mu in (0.2, 0.5, 1.0):
        eps = rg.epsilon_metric(tilted_pair(0.0, mu), "l1")
        assert eps == pytest.approx(mu / math.sqrt(mu**2 + 2), rel=1e-12)


def test_epsilon_metric_spatial_vs_convex_hull(rng):
    c = rg.Contacts.spatial(
        [[-1, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [-1, 0, 0], [0, -1, 0]], mu=0.5
    )
    for norm in ("linf", "l1"):
        eps = rg.epsilon_metric(c, norm, n_facets=5)
        h = brute_force_hull(c, norm, n_facets=5)
        assert eps > 0
        assert eps == pytest.approx(np.min(-h.equations[:, -1]), rel=1e-9)


def test_task_wrench_quality_vs_ray_shooting(rng):
    """t* = distance along -w to the boundary of the L-inf wrench set (brute-force hull)."""
    done = 0
    for _ in range(20):
        c = rand_planar(rng, 3, float(rng.uniform(0.3, 0.8)))
        if not rg.force_closure(c).closed:
            continue
        h = brute_force_hull(c, "linf")
        A, b = h.equations[:, :-1], h.equations[:, -1]
        W = rng.normal(size=(4, 3))
        t = rg.task_wrench_quality(c, W)
        ref = []
        for w in W:
            s = A @ (-w)
            ref.append(np.min(-b[s > 0] / s[s > 0]))
        assert t == pytest.approx(min(ref), rel=1e-7)
        # an origin-centred ball of radius eps fits: t* |w| >= eps
        eps = rg.epsilon_metric(c)
        assert t * np.max(np.linalg.norm(W, axis=1)) >= eps - 1e-9
        done += 1
    assert done >= 3
    # l1 is never better than linf (the force budget is smaller)
    c = tilted_pair(0.1, 0.6)
    W = np.eye(3)
    assert rg.task_wrench_quality(c, W, norm="l1") <= rg.task_wrench_quality(c, W) + 1e-12


def test_task_wrench_quality_two_finger_closed_form():
    """Antipodal squeeze at (+-1, 0), mu: resisting a pure y force F needs tangential forces
    F/2 each, so f_n >= F / (2 mu) <= 1: t* = 2 mu for W = {(0, 1, 0)}; an x force is resisted
    by one normal force: t* = 1."""
    mu = 0.4
    c = tilted_pair(0.0, mu)
    assert rg.task_wrench_quality(c, [[0.0, 1.0, 0.0]]) == pytest.approx(2 * mu)
    assert rg.task_wrench_quality(c, [[1.0, 0.0, 0.0]]) == pytest.approx(1.0)
    assert rg.task_wrench_quality(c, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) == pytest.approx(2 * mu)


def test_contact_screws_jit_vmap_grad(rng):
    """contact_screws is jit/vmap-able and its Jacobian wrt the points matches finite diffs."""
    cs = [rand_planar(rng, 4) for _ in range(3)]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *cs)
    out = jax.jit(jax.vmap(rg.contact_screws))(batch)
    for i, c in enumerate(cs):
        p, n = np.asarray(c.points), np.asarray(c.normals)
        ref = np.concatenate([n, (p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0])[:, None]], 1)
        np.testing.assert_allclose(out[i], ref, atol=1e-12)

    def torque_sum(points):
        return jnp.sum(rg.contact_screws(cs[0].replace(points=points))[:, 2] ** 2)

    from jax.test_util import check_grads

    check_grads(torque_sum, (cs[0].points,), order=2, modes=("fwd", "rev"))


# ----------------------------------------------------------------------------- vocabulary
def test_exact_cone_and_facets_spellings():
    """cone="exact" is the exact Coulomb bracket (its older spelling "coulomb" gives the same
    answer); facets= is the pyramid size (n_facets= an older alias). The spatial tilted pair's
    exact margin is 1 - tan(alpha) / mu (the closed form above): the bracket must contain it."""
    alpha, mu = 0.3, 0.5
    c = tilted_pair(alpha, mu, spatial=True, model="soft", torsion=0.1)
    exact = 1 - math.tan(alpha) / mu
    r = rg.force_closure(c, cone="exact")
    old = rg.force_closure(c, cone="coulomb")
    assert r.cone.startswith("exact(") and r.status == "decided" and r.closed
    assert r.margin - 1e-9 <= exact <= r.margin_upper + 1e-9
    assert (old.margin, old.margin_upper, old.cone) == (r.margin, r.margin_upper, r.cone)
    a = rg.force_closure(c, facets=5)
    b = rg.force_closure(c, n_facets=5)
    assert a.cone == b.cone == "pyramid(5)" and a.margin == b.margin < exact
    assert rg.epsilon_metric(c, "l1", facets=5) == rg.epsilon_metric(c, "l1", n_facets=5)
    edges = rg.contact_wrench_cone(c, facets=5).vectors
    assert edges.shape[0] == 2 * 2 * 5  # 2 contacts, 5 pyramid edges, +- torsion each
    with pytest.raises(ValueError, match="facets: given twice"):
        rg.force_closure(c, facets=5, n_facets=6)
    with pytest.raises(ValueError, match="cone: expected 'exact' or 'pyramid'"):
        rg.force_closure(c, cone="soc")
    with pytest.raises(ValueError, match="facets"):
        rg.force_closure(c, facets=True)
