"""Contacts: the n_contacts name, and the static "some mu may be zero" flag under jit / vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg

P2 = np.array([[1.0, 0.0], [-0.5, 0.75 ** 0.5], [-0.5, -(0.75 ** 0.5)]])
P3 = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])


def test_n_contacts_and_its_alias_k():
    c = rg.Contacts.planar(P2, -P2, mu=0.5)
    assert c.n_contacts == c.k == 3
    s = rg.Contacts.spatial(P3, -P3, mu=0.5)
    assert s.n_contacts == s.k == 4
    batch = jax.vmap(lambda p: rg.Contacts.planar(p, -p, mu=0.5))(jnp.stack([P2, 2 * P2]))
    assert batch.n_contacts == 3  # the contact axis, not the batch axis


@pytest.mark.parametrize("mu", [0.5, [0.5, 0.2, 1.0], [0.5, 0.0, 1.0], 0.0, [1e-300, 1, 1]])
def test_flag_from_concrete_mu(mu):
    want = bool(np.any(np.broadcast_to(np.asarray(mu, float), (3,)) <= 0))  # the rule, by hand
    assert rg.Contacts.planar(P2, -P2, mu=mu).mu_may_be_zero is want
    mu4 = np.broadcast_to(np.asarray(mu, float), (3,)).tolist() + [0.5]
    assert rg.Contacts.spatial(P3, -P3, mu=mu4).mu_may_be_zero is want


def test_flag_under_jit_and_vmap():
    # a mu given as a number inside the trace is concrete: the flag is exact
    got = []
    jax.vmap(lambda p: got.append(rg.Contacts.planar(p, -p, mu=0.5).mu_may_be_zero) or p)(
        jnp.stack([P2, P2]))
    jax.jit(lambda p: got.append(rg.Contacts.planar(p, -p, mu=0.0).mu_may_be_zero) or p)(P2)
    # a traced mu may be zero, unless the caller promises otherwise
    jax.vmap(lambda m: got.append(rg.Contacts.planar(P2, -P2, mu=m).mu_may_be_zero) or m)(
        jnp.array([0.5, 0.7]))
    jax.vmap(lambda m: got.append(
        rg.Contacts.planar(P2, -P2, mu=m, mu_may_be_zero=False).mu_may_be_zero) or m)(
        jnp.array([0.5, 0.7]))
    assert got == [False, True, True, False]


def test_flag_is_static_through_jit_boundaries():
    # the flag is pytree metadata: a jitted function sees it as a Python bool (and retraces when
    # it changes), while mu itself becomes a tracer
    traces = []

    @jax.jit
    def rows(c):
        traces.append(c.mu_may_be_zero)
        return jnp.zeros((3 if c.mu_may_be_zero else 2) * c.n_contacts)

    assert rows(rg.Contacts.planar(P2, -P2, mu=0.5)).shape == (6,)
    assert rows(rg.Contacts.planar(P2, -P2, mu=0.9)).shape == (6,)  # same trace, cached
    assert rows(rg.Contacts.planar(P2, -P2, mu=[0.5, 0.0, 0.5])).shape == (9,)
    assert traces == [False, True]
    leaves, tree = jax.tree_util.tree_flatten(rg.Contacts.planar(P2, -P2, mu=0.0))
    assert jax.tree_util.tree_unflatten(tree, leaves).mu_may_be_zero is True


def test_replace_recomputes_the_flag():
    c = rg.Contacts.planar(P2, -P2, mu=0.5)
    assert c.replace(mu=np.zeros(3)).mu_may_be_zero is True
    assert c.replace(mu=np.zeros(3)).replace(mu=np.full(3, 0.3)).mu_may_be_zero is False
    assert c.replace(points=2 * c.points).mu_may_be_zero is False
    assert c.replace(mu=np.full(3, 0.3), mu_may_be_zero=True).mu_may_be_zero is True


def test_bad_flags_are_refused():
    with pytest.raises(ValueError, match="mu_may_be_zero"):
        rg.Contacts.planar(P2, -P2, mu=[0.5, 0.0, 0.5], mu_may_be_zero=False)
    with pytest.raises(ValueError, match="mu_may_be_zero"):
        rg.Contacts.planar(P2, -P2, mu=0.5, mu_may_be_zero="no")
    with pytest.raises(ValueError, match="mu_may_be_zero"):
        rg.Contacts.planar(P2, -P2, mu=0.5).replace(mu_may_be_zero=1)


def test_public_annotations_resolve_with_shapes():
    # the annotations are jaxtyping types that resolve at run time (documentation tools and type
    # checkers read them); their shape strings name the paper's dimensions
    import typing

    from robustgrasp import _closure, _pieces, cones

    hints = typing.get_type_hints(rg.Contacts.planar)
    assert "k d" in str(hints["points"]) and "k" in str(hints["mu"])
    assert "*b k d d" in str(typing.get_type_hints(rg.Contacts)["frames"])
    assert "r r" in str(typing.get_type_hints(rg.WrenchSet.ellipsoid)["matrix"])
    assert "*b r" in str(typing.get_type_hints(rg.WrenchSet.support)["directions"])
    assert "m n" in str(typing.get_type_hints(cones.pos)["vectors"])
    assert "Q D" in str(typing.get_type_hints(_pieces.occupied_quadrants)["return"])
    assert "m r" in str(typing.get_type_hints(_closure.task_wrench_quality)["wrenches"])
