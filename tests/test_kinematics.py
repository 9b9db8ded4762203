"""Contact kinematics (Dellaert's note, section 1) and Reuleaux's method.

References: the velocity of a material point written out by hand in numpy (v + omega x p),
brute-force sampling of twists, finite differences, the block-against-a-wall picture.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import robustgrasp as rg
from robustgrasp import kinematics as kin


def np_velocity(xi, p, group):
    """v_p written out by hand, no hat maps."""
    xi = np.atleast_1d(np.asarray(xi, float))
    if group == "SO2":
        return xi[0] * np.array([-p[1], p[0]])
    if group == "SO3":
        return np.cross(xi, p)
    if group == "SE2":
        return xi[:2] + xi[2] * np.array([-p[1], p[0]])
    return xi[:3] + np.cross(xi[3:], p)


def rand_contacts(rng, k, dim):
    p = rng.normal(size=(k, dim))
    n = rng.normal(size=(k, dim))
    if dim == 2:
        return rg.Contacts.planar(p, n, mu=0.5)
    return rg.Contacts.spatial(p, n, mu=0.5)


GROUP_DIM = {"SO2": 2, "SO3": 3, "SE2": 2, "SE3": 3}


@pytest.mark.parametrize("group", ["SO2", "SO3", "SE2", "SE3"])
def test_constraint_all_groups_vs_hand_formula(rng, group):
    c = rand_contacts(rng, 5, GROUP_DIM[group])
    A = np.asarray(kin.constraint_matrix(c, group))
    for _ in range(10):
        xi = rng.normal(size=kin.twist_dim(group))
        got = np.asarray(kin.contact_constraint(xi, c, group))
        p, n = np.asarray(c.points), np.asarray(c.normals)
        ref = np.array([np_velocity(xi, pi, group) @ ni for pi, ni in zip(p, n)])
        np.testing.assert_allclose(got, ref, atol=1e-12)
        np.testing.assert_allclose(A @ xi, ref, atol=1e-12)
    # the rows are Dellaert's (m, n) reordered to robustgrasp's (v, omega): the contact screws
    if group in ("SE2", "SE3"):
        np.testing.assert_allclose(A, np.asarray(rg.contact_screws(c)), atol=1e-14)
        m, _ = rg.plucker_lines(c)
        np.testing.assert_allclose(A[:, GROUP_DIM[group] :].squeeze(), np.asarray(m), atol=1e-14)


def test_so2_constraint_is_omega_times_moment():
    """Dellaert 1.1: omega m >= 0, m = p^perp . n; a normal through the origin gives m = 0."""
    c = rg.Contacts.planar([[1.0, 0.0], [0.0, 2.0]], [[0.0, 1.0], [0.0, -1.0]])
    np.testing.assert_allclose(kin.contact_constraint(0.5, c, "SO2"), [0.5, 0.0], atol=1e-15)
    assert kin.classify(0.5, c, "SO2").tolist() == [kin.BREAKING, kin.SLIDING_RIGHT]


@pytest.mark.parametrize("group", ["SO2", "SO3", "SE2", "SE3"])
def test_constraint_jit_vmap_and_gradients(rng, group):
    c = rand_contacts(rng, 4, GROUP_DIM[group])
    XI = jnp.asarray(rng.normal(size=(7, kin.twist_dim(group))))
    f = jax.jit(jax.vmap(lambda xi: kin.contact_constraint(xi, c, group)))
    A = np.asarray(kin.constraint_matrix(c, group))
    np.testing.assert_allclose(f(XI), XI @ A.T, atol=1e-12)
    # d/dxi is the constraint row; d/dpoints by finite differences (fwd + rev, 2nd order)
    xi = XI[0]
    jac = jax.jacobian(lambda x: kin.contact_constraint(x, c, group))(xi)
    np.testing.assert_allclose(jac, A, atol=1e-12)

    def g(points, normals):
        return kin.contact_constraint(xi, c.replace(points=points, normals=normals), group)

    check_grads(g, (c.points, c.normals), order=1, modes=("fwd", "rev"))


def test_classify_canonical_cases():
    """Breaking / penetrating / rolling / sliding left and right on hand-made planar twists."""
    # one contact at the origin with inward normal +y (object above the finger): t = (1, 0)
    c = rg.Contacts.planar([[0.0, 0.0], [2.0, 0.0]], [[0.0, 1.0], [0.0, 1.0]])
    cases = {
        (0.0, 1.0, 0.0): [kin.BREAKING, kin.BREAKING],  # lift
        (0.0, -1.0, 0.0): [kin.PENETRATING, kin.PENETRATING],
        (1.0, 0.0, 0.0): [kin.SLIDING_RIGHT, kin.SLIDING_RIGHT],  # along +t
        (-1.0, 0.0, 0.0): [kin.SLIDING_LEFT, kin.SLIDING_LEFT],
        (0.0, 0.0, 1.0): [kin.ROLLING, kin.BREAKING],  # rotate ccw about contact 0
        (0.0, 0.0, -1.0): [kin.ROLLING, kin.PENETRATING],
        (0.0, 2.0, -1.0): [kin.BREAKING, kin.ROLLING],  # IRC at contact 1: v = -w J c
    }
    for xi, want in cases.items():
        assert kin.classify(jnp.array(xi), c).tolist() == want, xi
    # spatial: sliding has no side; rotation about the normal at the contact point is rolling
    # in Dellaert's sense (v_p = 0)
    # (Contacts needs enough contacts for a full-rank grasp matrix: add a far-away second one)
    s = rg.Contacts.spatial([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0]], [[0.0, 0.0, 1.0], [0, 0, -1.0]])
    assert kin.classify(jnp.array([1.0, 0, 0, 0, 0, 0]), s).tolist()[0] == kin.SLIDING
    assert kin.classify(jnp.array([0, 0, 0, 0, 0, 1.0]), s).tolist()[0] == kin.ROLLING
    assert kin.classify(jnp.array([0, 0, 1.0, 0, 0, 0]), s).tolist() == [
        kin.BREAKING,
        kin.PENETRATING,
    ]
    assert kin.MODE_NAMES[kin.SLIDING_LEFT] == "sliding left"


def test_classify_vmap_vs_brute_force(rng):
    c = rand_contacts(rng, 5, 2)
    # twists that put some contact exactly on its line: rotation about random contact points
    # and translations along random tangents, plus generic ones
    xis = [rng.normal(size=3) for _ in range(20)]
    p, n, t = np.asarray(c.points), np.asarray(c.normals), np.asarray(c.tangents)
    for i in range(5):
        w = rng.normal()
        xis.append(np.array([w * p[i, 1], -w * p[i, 0], w]))  # IRC at p_i: rolling there
        xis.append(np.concatenate([rng.normal() * t[i], [0.0]]))  # slides at i
    X = jnp.asarray(np.array(xis))
    modes = np.asarray(jax.jit(jax.vmap(lambda x: kin.classify(x, c)))(X))
    for xi, mode in zip(np.array(xis), modes):
        for i in range(5):
            v = np_velocity(xi, p[i], "SE2")
            eps = 1e-8 * (np.linalg.norm(xi[:2]) + abs(xi[2]) * np.linalg.norm(p[i]))
            vn, vt = v @ n[i], v @ t[i]
            want = (
                kin.BREAKING
                if vn > eps
                else kin.PENETRATING
                if vn < -eps
                else kin.ROLLING
                if abs(vt) <= eps
                else kin.SLIDING_RIGHT
                if vt > 0
                else kin.SLIDING_LEFT
            )
            assert mode[i] == want
    assert (modes == kin.ROLLING).sum() >= 5 and (modes >= kin.SLIDING_LEFT).sum() >= 5


def test_twist_cone_membership_and_type(rng):
    """T = supp(W): a twist is in T iff every contact allows it (brute force on the rows)."""
    for dim in (2, 3):
        c = rand_contacts(rng, 4, dim)
        T = kin.twist_cone(c)
        A = np.asarray(kin.constraint_matrix(c))
        for xi in rng.normal(size=(100, A.shape[1])):
            vals = A @ xi
            if np.min(np.abs(vals)) < 1e-7:
                continue
            assert T.contains(xi) == bool(np.all(vals >= 0))
        assert T.equals(rg.contact_wrench_cone(c.replace(model="frictionless")).polar())
    # a block resting on a floor: two contacts -> a wedge of twists (x-translation is free
    # both ways); add a wall contact: a pointed solid cone; form closure: only the zero twist
    floor = rg.Contacts.planar([[0.0, 0.0], [2.0, 0.0]], [[0.0, 1.0], [0.0, 1.0]])
    assert kin.twist_cone(floor).kind.name == "wedge"
    wall = rg.Contacts.planar([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]], [[0, 1.0], [0, 1.0], [1.0, 0]])
    assert kin.twist_cone(wall).kind.name == "solid cone"
    box = rg.Contacts.planar(
        [[-1, 0.5], [1, -0.5], [0.3, -1], [-0.3, 1]], [[1, 0], [-1, 0], [0, 1], [0, -1]]
    )
    assert kin.twist_cone(box).kind.name == "origin"
    assert rg.form_closure(box).closed
    # rotation groups
    assert kin.twist_cone(floor, "SO2").kind.name in ("ray", "line", "origin")


# ----------------------------------------------------------------------------- Reuleaux
#: a block [0, 2] x [0, 1] on a floor (two corners) pushed against a wall at x = 0 (top corner)
BLOCK = dict(points=[[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]], normals=[[0, 1.0], [0, 1.0], [1.0, 0]])


def test_reuleaux_block_against_wall_brute_force():
    c = rg.Contacts.planar(BLOCK["points"], BLOCK["normals"])
    xs = np.linspace(-2, 4, 61)
    ys = np.linspace(-2, 3, 51)
    X, Y = np.meshgrid(xs, ys)
    C = np.stack([X.ravel(), Y.ravel()], -1)
    ccw, cw = jax.jit(jax.vmap(lambda q: kin.reuleaux(q, c)))(jnp.asarray(C))
    ccw, cw = np.asarray(ccw), np.asarray(cw)
    p, n = np.array(BLOCK["points"]), np.array(BLOCK["normals"])
    checked = 0
    for q, a, b in zip(C, ccw, cw):
        for sign, got in ((1.0, a), (-1.0, b)):
            # brute force: build the twist with IRC q, take every contact's point velocity
            xi = np.array([sign * q[1], -sign * q[0], sign])  # v = -omega J q
            vals = np.array([np_velocity(xi, pi, "SE2") @ ni for pi, ni in zip(p, n)])
            if np.min(np.abs(vals)) < 1e-9:
                continue  # on a contact line: both are at tolerance
            assert got == bool(np.all(vals >= 0)), (q, sign)
            checked += 1
    assert checked > 5000
    # the picture: + IRCs left of every directed contact line (x <= 0 and y >= 1),
    # - IRCs right of every line (x >= 2 and y <= 1)
    interior = (
        (np.abs(C[:, 0]) > 1e-9) & (np.abs(C[:, 0] - 2) > 1e-9) & (np.abs(C[:, 1] - 1) > 1e-9)
    )
    np.testing.assert_array_equal(ccw[interior], ((C[:, 0] < 0) & (C[:, 1] > 1))[interior])
    np.testing.assert_array_equal(cw[interior], ((C[:, 0] > 2) & (C[:, 1] < 1))[interior])
    # and the irc twist really has that centre: its velocity vanishes at q
    q = jnp.array([-1.0, 2.0])
    np.testing.assert_allclose(kin.point_velocity(kin.irc_twist(q, 1.0), q), 0.0, atol=1e-15)


def test_irc_constraint_matches_twist_and_gradients(rng):
    c = rand_contacts(rng, 4, 2)
    for _ in range(5):
        q = jnp.asarray(rng.normal(size=2))
        w = float(rng.normal())
        np.testing.assert_allclose(
            kin.irc_constraint(q, w, c), kin.contact_constraint(kin.irc_twist(q, w), c), atol=1e-12
        )
        check_grads(lambda q: kin.irc_constraint(q, w, c), (q,), order=1, modes=("fwd", "rev"))
    # batch over grid points
    Q = jnp.asarray(rng.normal(size=(6, 2)))
    out = jax.vmap(lambda q: kin.irc_constraint(q, 1.0, c))(Q)
    assert out.shape == (6, 4)


def test_plot_reuleaux(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robustgrasp.plot import plot_reuleaux, reuleaux_grid

    c = rg.Contacts.planar(BLOCK["points"], BLOCK["normals"])
    X, Y, lab = reuleaux_grid(c, (-2, 4), (-2, 3), 31)
    inside = (np.abs(X) > 1e-9) & (np.abs(X - 2) > 1e-9) & (np.abs(Y - 1) > 1e-9)
    want = np.where((X < 0) & (Y > 1), 1, np.where((X > 2) & (Y < 1), -1, 0))
    np.testing.assert_array_equal(lab[inside], want[inside])
    ax = plot_reuleaux(c, xlim=(-2, 4), ylim=(-2, 3), resolution=31)
    assert ax.get_xlim() == (-2, 4)
    ax.figure.savefig(tmp_path / "reuleaux.png")
    plt.close(ax.figure)


def test_bad_input():
    c = rg.Contacts.planar(BLOCK["points"], BLOCK["normals"])
    with pytest.raises(ValueError, match="group"):
        kin.contact_constraint(jnp.zeros(3), c, "SE3")
    with pytest.raises(ValueError, match="group"):
        kin.twist_dim("SL2")
    with pytest.raises(ValueError, match="xi"):
        kin.contact_constraint(jnp.zeros(6), c)
    with pytest.raises(ValueError, match="c:"):
        kin.irc_constraint(jnp.zeros((3, 2)), 1.0, c)
