"""JAX's persistent compilation cache, as the CLI and sweep workers use it.

A new process compiles every kernel again (a cold synthesis spends ~6 s in XLA); with the cache
on, a second run loads them from disk. It is a process-wide JAX setting, so the library turns it
on only in processes it owns (the ``robustgrasp`` command, :mod:`robustgrasp.sweep` workers);
call ``robustgrasp.enable_persistent_cache()`` yourself in a script or notebook (a cold
synthesis then drops from ~9 s to the time of loading its kernels).
"""

from __future__ import annotations

import os

__all__ = ["default_cache_dir", "enable_persistent_cache"]


def default_cache_dir() -> str:
    """``$ROBUSTGRASP_JAX_CACHE``, default ``~/.cache/robustgrasp/jax``."""
    return os.environ.get("ROBUSTGRASP_JAX_CACHE",
                          os.path.join(os.path.expanduser("~"), ".cache", "robustgrasp", "jax"))


def enable_persistent_cache(cache_dir: str | None = None) -> str | None:
    """Store every compiled executable in ``cache_dir`` (default :func:`default_cache_dir`).

    Later processes that compile the same functions (same shapes, dtypes and JAX version) load
    them from disk instead: the first design of a fresh process then skips most of its
    compilation. It sets JAX's ``jax_compilation_cache_dir`` and caches every executable,
    however fast it compiled.

    Args:
        cache_dir: a directory (created if missing); None: :func:`default_cache_dir`.

    Returns:
        The directory, or None if it cannot be created (then JAX compiles as usual).

    Examples:
        >>> import tempfile
        >>> names = ["jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
        ...          "jax_persistent_cache_min_entry_size_bytes"]
        >>> old = {n: getattr(jax.config, n) for n in names}
        >>> d = tempfile.mkdtemp()
        >>> rg.enable_persistent_cache(d) == d, jax.config.jax_compilation_cache_dir == d
        (True, True)
        >>> from jax.experimental.compilation_cache import compilation_cache
        >>> for n, v in old.items():                     # undo, for this example
        ...     jax.config.update(n, v)
        >>> compilation_cache.reset_cache()              # (JAX keeps an opened cache otherwise)
    """
    import jax

    path = default_cache_dir() if cache_dir is None else cache_dir
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    except (OSError, AttributeError):  # read-only home, or a jax without these options
        return None
    return path
