"""Test-process hygiene shared by ``conftest.py`` and the differential suite.

Every loaded XLA:CPU executable holds memory maps, and a process may hold at most
``vm.max_map_count`` (65530 by default) of them; past that XLA segfaults while compiling. A long
pytest process compiles thousands of programs, so the jit caches are dropped once the count passes
a limit (the maps fall back to ~10^3; later tests recompile what they use).
"""

from __future__ import annotations

import jax


def memory_maps() -> int | None:
    """The number of memory maps this process holds (None where /proc is unavailable)."""
    try:
        with open("/proc/self/maps") as fh:
            return sum(1 for _ in fh)
    except OSError:  # not Linux
        return None


def release_compiled_programs(limit: int) -> bool:
    """Clear JAX's jit caches if this process holds more than ``limit`` memory maps."""
    n = memory_maps()
    if n is not None and n > limit:
        jax.clear_caches()
        return True
    return False
