"""Test configuration: float64 by default (certificates are float64), rank promotion raises.

Tests that exercise float32 say so explicitly with the ``float32`` fixture.
"""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from _process import release_compiled_programs  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    """Drop JAX's jit caches between tests past 30000 memory maps (see ``tests/_process.py``)."""
    yield
    release_compiled_programs(30000)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture
def fd_grad():
    """Central finite differences of a scalar function of one array: fd_grad(f, x, eps)."""

    def grad(f, x, eps=1e-6):
        x = np.asarray(x, np.float64)
        out = np.zeros_like(x)
        for idx in np.ndindex(*x.shape):
            e = np.zeros_like(x)
            e[idx] = eps
            out[idx] = (float(f(x + e)) - float(f(x - e))) / (2 * eps)
        return out

    return grad


@pytest.fixture
def float32():
    """Run a test with x64 disabled (JAX's default float32)."""
    jax.config.update("jax_enable_x64", False)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", True)
