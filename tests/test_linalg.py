"""The small-matrix kit against numpy.linalg (LAPACK), and its singular-matrix behaviour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import _linalg as la


def _mats(n, B=7, seed=0):
    rng = np.random.default_rng(seed + n)
    return rng.normal(size=(B, n, n)) * rng.uniform(0.1, 10, size=(B, 1, n))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_lead_det_inv_match_lapack(n):
    M = _mats(n)
    np.testing.assert_allclose(np.asarray(la.det_lead(jnp.asarray(M))), np.linalg.det(M),
                               rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(np.asarray(la.inv_lead(jnp.asarray(M))), np.linalg.inv(M),
                               rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_last_layout_matches_lapack(n):
    M = _mats(n)
    b = np.random.default_rng(1).normal(size=(7, n))
    ML = jnp.asarray(np.moveaxis(M, 0, -1))  # (n, n, B)
    inv, ok, had = la.safe_inverse_last(ML)
    assert np.all(np.asarray(ok))
    np.testing.assert_allclose(np.moveaxis(np.asarray(inv), -1, 0), np.linalg.inv(M),
                               rtol=1e-9, atol=1e-10)
    x, ok2 = la.safe_solve_last(ML, jnp.asarray(b.T))
    np.testing.assert_allclose(np.asarray(x).T, np.linalg.solve(M, b[..., None])[..., 0],
                               rtol=1e-9, atol=1e-10)
    # Hadamard ratio, both layouts, against its definition with numpy
    ref = np.abs(np.linalg.det(M)) / np.prod(np.linalg.norm(M, axis=-2), axis=-1)
    np.testing.assert_allclose(np.asarray(la.hadamard_ratio(jnp.asarray(M))), ref, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(had), ref, rtol=1e-10)


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_hadamard_is_scale_free(n):
    M = _mats(n)
    s = np.array([1e-6, 1e6, 3.0, 1e3, 1e-3])[:n]
    a = np.asarray(la.hadamard_ratio(jnp.asarray(M)))
    b = np.asarray(la.hadamard_ratio(jnp.asarray(M * s[None, None, :])))
    np.testing.assert_allclose(a, b, rtol=1e-10)


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_singular_is_zero_with_finite_gradients(n):
    rng = np.random.default_rng(3)
    M = rng.normal(size=(2, n, n))
    M[1, :, -1] = M[1, :, 0]  # exactly singular
    b = rng.normal(size=(2, n))
    x, ok = la.safe_solve_lead(jnp.asarray(M), jnp.asarray(b))
    assert ok.tolist() == [True, False]
    np.testing.assert_allclose(np.asarray(x[0]), np.linalg.solve(M[0], b[0]), rtol=1e-10)
    assert np.all(np.asarray(x[1]) == 0)
    g = jax.grad(lambda A: jnp.sum(la.safe_solve_lead(A, jnp.asarray(b))[0]))(jnp.asarray(M))
    assert np.all(np.isfinite(np.asarray(g)))
    ML = jnp.asarray(np.moveaxis(M, 0, -1))
    g2 = jax.grad(lambda A: jnp.sum(la.safe_inverse_last(A)[0]))(ML)
    assert np.all(np.isfinite(np.asarray(g2)))
    inv, ok, _ = la.safe_inverse_last(ML)
    assert np.asarray(ok).tolist() == [True, False]
    assert np.all(np.asarray(inv[..., 1]) == 0)


def test_esum_is_einsum():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(3, 4, 5)), rng.normal(size=(4, 2, 5))
    np.testing.assert_allclose(np.asarray(la.esum("ijb,jqb->iqb", jnp.asarray(x),
                                                  jnp.asarray(y))),
                               np.einsum("ijb,jqb->iqb", x, y), rtol=1e-12)


def test_empty_matrices():
    """An LP without variables (spatial k = 2: D = r = 6, ker G-bar = {0}) has 0 x 0 bases; the
    kit used to fall through to its 4 x 4 formula (IndexError, found by the differential run)."""
    from robustgrasp import _linalg as la

    E = jnp.zeros((5, 0, 0))
    np.testing.assert_array_equal(np.asarray(la.det_lead(E)), np.ones(5))  # numpy: det of 0x0 = 1
    assert la.inv_lead(E).shape == (5, 0, 0)
    np.testing.assert_array_equal(np.asarray(la.hadamard_ratio(E)), np.ones(5))
    P = np.array([[1.0, 0, 0], [-1, 0, 0]])
    r = rg.min_preload(rg.Contacts.spatial(P, -P, mu=0.8), rg.WrenchSet.ellipsoid(
        np.zeros(6), np.diag([0.1, 0.1, 0.1, 1e-3, 1e-3, 1e-3])), cone="pyramid", facets=4,
        stiffness_ratio=10.0)
    assert int(r.status) == rg.PreloadStatus.RANK_DEFICIENT  # no torsion about the finger axis
