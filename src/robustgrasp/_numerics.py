"""Tolerances and safe operations, one place for every dtype-dependent number.

Every tolerance in robustgrasp comes from :func:`singular_tol` or :func:`feas_tol` (the habit of
jaxlie's ``get_epsilon``): a reader can find and change them here, and a certificate can report the
exact value it used.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "singular_tol", "feas_tol", "safe_norm", "is_traced", "default_float", "soa_jit",
    "soa_compiler_options",
]


def default_float():
    """The floating dtype JAX uses now (float32 unless ``jax_enable_x64``)."""
    return jnp.zeros(()).dtype


def singular_tol(dtype) -> float:
    """Threshold on the *Hadamard ratio* |det A| / prod_j ||a_j|| of a support matrix.

    The ratio is scale-free and lies in [0, 1]; it is ~1 for well-conditioned supports and tiny
    for supports singular in exact arithmetic (concurrent lines of action). A support below this
    threshold is treated as singular (DESIGN.md F6) and reported in ``Bound.dropped``.

    float64: 1e3 eps = 2.2e-13. Exactly singular supports compute at <= 1e-17 (Example 3,
    planar) and <= 6e-18 (spatial k = 3), while a contact moved by 1e-6 must still register as a
    genuine (huge) vertex (Example 3, F5).

    float32: 10 eps = 1.2e-6. Exactly singular supports compute at <= 1e-8 (measured as above),
    and genuine near-singular supports of real grasps reach ~2e-5 (a spatial k = 3 grasp with
    coplanar contacts): a larger threshold (1e3 eps = 1.2e-4 was tried) drops those, and a
    float32 search then *exploits* the hidden vertices — optimistic, which F6 forbids.
    """
    eps = float(np.finfo(np.dtype(dtype)).eps)
    return (1e3 if np.dtype(dtype) == np.float64 else 10.0) * eps


def feas_tol(dtype) -> float:
    """Relative slack tolerance for friction-cone checks: sqrt(eps) (3.5e-4 f32, 1.5e-8 f64)."""
    return float(np.sqrt(np.finfo(np.dtype(dtype)).eps))


def safe_norm(x, axis=-1, keepdims=False):
    """Euclidean norm whose gradient at 0 is 0, not NaN (double-where, as optax.safe_norm)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=True)
    pos = sq > 0
    n = jnp.sqrt(jnp.where(pos, sq, 1.0))
    n = jnp.where(pos, n, 0.0)
    return n if keepdims else jnp.squeeze(n, axis=axis)


def is_traced(*xs) -> bool:
    """True if any argument is a JAX tracer (value checks are then skipped; shapes are not)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


# XLA:CPU (jaxlib >= 0.10) hands reductions to YNNPACK ("__ynn_fusion"). For the batch-last
# (structure-of-arrays) kernels of synthesis, whose reductions run over small *major* axes, that
# inserts a transpose around every reduce and ran 3-4x slower than XLA's own loop emitter
# (benchmarks/bench_synthesis.py: 4e4 -> 1.6e5 candidates/s). The option below turns the YNNPACK
# fusions off for those executables only; nothing else in the process is touched.
_SOA_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.cache
def soa_compiler_options() -> dict | None:
    """XLA compiler options for the batch-last kernels, or None where they do not apply.

    Probed once per process by compiling a trivial function: a jaxlib that does not know the
    option (older, or a future rename) or a non-CPU backend gets None, i.e. default compilation.
    """
    if jax.default_backend() != "cpu":
        return None
    try:
        jax.jit(lambda x: x + 1, compiler_options=_SOA_OPTIONS).lower(np.float32(0)).compile()
    except Exception:  # noqa: BLE001 -- any refusal means: compile with the defaults
        return None
    return dict(_SOA_OPTIONS)


def soa_jit(fun=None, **jit_kwargs):
    """``jax.jit`` with :func:`soa_compiler_options`, built at the first call.

    The probe needs a JAX backend, which must not start at import (a user may still set
    ``jax_enable_x64`` or the device count), hence the lazy construction. The wrapper exposes
    ``_cache_size()`` like a jitted function.
    """
    if fun is None:
        return functools.partial(soa_jit, **jit_kwargs)
    cell: list = []

    def jitted():
        if not cell:
            cell.append(jax.jit(fun, compiler_options=soa_compiler_options(), **jit_kwargs))
        return cell[0]

    @functools.wraps(fun)
    def call(*args, **kwargs):
        return jitted()(*args, **kwargs)

    call._cache_size = lambda: jitted()._cache_size()
    call.lower = lambda *a, **k: jitted().lower(*a, **k)
    return call
