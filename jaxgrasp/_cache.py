"""Where jaxgrasp keeps files between runs, and JAX's persistent compilation cache.

XLA compiles slowly on a CPU: the main command spends about half of its first run
compiling the energy, the optimizer blocks and the finalization. JAX can store compiled
programs on disk and load them in a later process; `enable_compilation_cache` turns
that on (the command line does so by default), so a second run with the same hand,
object and batch shape starts computing at once.
"""

from __future__ import annotations

import os
import warnings

__all__ = ["cache_root", "enable_compilation_cache"]


def cache_root() -> str:
    """``$JAXGRASP_CACHE`` if set, else ``~/.cache/jaxgrasp``."""
    return os.environ.get("JAXGRASP_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "jaxgrasp"
    )


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Persist every compiled XLA program under ``path`` (default
    ``<cache_root()>/xla``) so that later processes load it instead of compiling.

    Measured on 2 cores, the main command (96 candidates): synthesis 65-77 s in a fresh
    process, 28 s in the next one (the results are identical; the cache holds ~2.5 MB).

    A cache directory the user already chose (``JAX_COMPILATION_CACHE_DIR`` or
    ``jax.config``) is kept as it is. ``JAXGRASP_NO_COMPILE_CACHE=1`` turns this off.
    JAX trusts what it loads from the cache: keep the directory private to the user.

    Returns:
        The directory in use, or None when caching is off or the directory cannot be
        created (a warning says why; compilation then simply is not cached).
    """
    if os.environ.get("JAXGRASP_NO_COMPILE_CACHE"):
        return None
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return str(current)
    path = path or os.path.join(cache_root(), "xla")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        warnings.warn(f"jaxgrasp: no compilation cache ({e}); set JAXGRASP_CACHE to a "
                      "writable directory to keep compiled programs between runs",
                      stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    # Cache everything: most of the main command's programs compile in under a second
    # each (JAX's default threshold), but there are ~250 of them.
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    if "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES" not in os.environ:
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    # Programs compiled before this call left JAX's cache state decided; start over.
    from jax.experimental.compilation_cache import compilation_cache as _cc

    _cc.reset_cache()
    return path
