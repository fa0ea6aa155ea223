"""The persistent compilation cache: a second process loads what the first compiled.

Each check runs in a fresh interpreter: JAX's cache settings are process-global, and the
test session has its own cache directory (conftest.py).
"""

import os
import subprocess
import sys

# Compile one program; report the cache directory in use and whether JAX took the
# executable from the persistent cache (its compile-time monitoring events say so).
_PROBE = r"""
import os, sys, json
import jax, jax.numpy as jnp
from jax._src import monitoring
hits = []
monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name.endswith("/cache_hits") else None)
import jaxgrasp
used = jaxgrasp.enable_compilation_cache(sys.argv[1] if len(sys.argv) > 1 else None)
f = jax.jit(lambda x: jnp.sin(x) * 3.0 + jnp.cos(x) ** 2)
f(jnp.arange(7.0)).block_until_ready()
print(json.dumps({"dir": used, "hit": bool(hits)}))
"""


def _probe(env_extra: dict, *args: str) -> dict:
    import json

    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE",
                                "JAXGRASP_NO_COMPILE_CACHE"))}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_process_loads_the_compiled_program(tmp_path):
    cache = tmp_path / "xla"
    first = _probe({}, str(cache))
    assert first == {"dir": str(cache), "hit": False}
    entries = os.listdir(cache)
    assert entries, "nothing was written to the cache"
    second = _probe({}, str(cache))
    assert second == {"dir": str(cache), "hit": True}
    assert sorted(os.listdir(cache)) == sorted(entries)  # loaded, not compiled again


def test_default_location_and_user_choices(tmp_path):
    # Default: under $JAXGRASP_CACHE (which the SDF grid cache shares).
    r = _probe({"JAXGRASP_CACHE": str(tmp_path / "root")})
    assert r["dir"] == str(tmp_path / "root" / "xla")
    assert os.listdir(tmp_path / "root" / "xla")
    # A directory the user gave JAX is kept.
    mine = tmp_path / "mine"
    r = _probe({"JAX_COMPILATION_CACHE_DIR": str(mine),
                "JAXGRASP_CACHE": str(tmp_path / "unused")})
    assert r["dir"] == str(mine) and not (tmp_path / "unused").exists()
    # Off on request: nothing written.
    r = _probe({"JAXGRASP_NO_COMPILE_CACHE": "1",
                "JAXGRASP_CACHE": str(tmp_path / "off")})
    assert r == {"dir": None, "hit": False} and not (tmp_path / "off").exists()
