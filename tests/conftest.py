"""Strict test configuration (after optimistix): x64 on, rank promotion raises.

float32 paths are still exercised: tests pass explicit float32 arrays and check that
results keep their dtype.
"""

import contextlib
import gc
import os

# Before JAX creates its backend: the same XLA:CPU default as `import jaxgrasp` sets.
if "ynn_fusion_type" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_cpu_experimental_ynn_fusion_type="
    ).strip()

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# Persistent compilation cache: JAX compiles slowly on the 2-core CI machine.
jax.config.update(
    "jax_compilation_cache_dir",
    os.path.join(os.path.expanduser("~"), ".cache", "jaxgrasp-tests-jax"),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def menagerie_root() -> str | None:
    root = os.environ.get("MENAGERIE_ROOT")
    if root and os.path.isdir(root):
        return root
    here = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "menagerie")
    return here if os.path.isdir(here) else None


@pytest.fixture(scope="session", autouse=True)
def _menagerie_env():
    root = menagerie_root()
    if root is not None:
        os.environ["MENAGERIE_ROOT"] = os.path.abspath(root)
    yield


def _memory_mappings() -> int | None:
    """This process's memory mappings (lines of ``/proc/self/maps``; None off Linux)."""
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return None


# XLA:CPU maps each compiled kernel's code, constants and data separately: one
# `synthesize` call on new shapes adds ~6,500 mappings, and the executables stay mapped
# while JAX's caches hold them. Linux refuses new mappings past ``vm.max_map_count``
# (65,530 by default), and the next compilation kills the process. One xdist worker of
# a full run reached 58,700 here, and in the project's CI a worker died of a fatal
# signal inside test_synthesis. One module alone adds up to ~29,000 (test_synthesis,
# test_metrics), so past 10,000 at a module's end the compiled programs go: a full
# run's workers then peaked at 41,700 and 20,000. (With 0, clearing after every
# module, the whole suite passes too, peaking at 32,000.)
_CLEAR_ABOVE = int(os.environ.get("JAXGRASP_TESTS_CLEAR_MAPS_ABOVE", "10000"))


@pytest.fixture(scope="module", autouse=True)
def _bounded_memory_mappings():
    """After each test module: past `_CLEAR_ABOVE` mappings, clear JAX's caches.

    Only between modules, so that no test's "compiles once" assertion sees it: module
    fixtures that warmed a cache are torn down first and set up again, warming it
    again, wherever xdist sends a module's tests to a worker twice. Later modules
    recompile what they need, mostly from the persistent compilation cache."""
    yield
    n = _memory_mappings()
    if n is not None and n > _CLEAR_ABOVE:
        jax.clear_caches()
        gc.collect()


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def key():
    return jax.random.key(0)


_TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def _traces_of(name: str):
    """Yield a list that collects one entry per jit trace of a function called ``name``
    inside the block: jit traces a function once per new argument signature, so this
    counts the programs it builds. (Counting ``f._cache_size()`` instead failed in CI
    with a size of 0 right after a call: that is the C++ dispatch cache, an
    implementation detail that can drop entries.)"""
    hits: list[float] = []

    def listener(event, duration, **kwargs):
        if event == _TRACE_EVENT and kwargs.get("fun_name") == name:
            hits.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield hits
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


@pytest.fixture
def traces_of():
    """``with traces_of("_run_block") as t: ...; assert len(t) == 1``."""
    return _traces_of
