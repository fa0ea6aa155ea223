"""Two facts about XLA's CPU backend that shaped jaxgrasp's kernels (not a test).

    python experiments/xla_cpu_facts.py

1. Transcendentals: ``jnp.sin``/``jnp.cos`` of a (16, 4096) float32 array against the
   polynomial `jaxgrasp.lie._numerics.sin_1mcos` (what the kinematics use) and ``jnp.exp``.
2. Intra-op threading: one elementwise op ``x * 2 + 1`` over arrays of 16k to 1M floats,
   in this process (all cores) and in a child pinned to one core with ``taskset -c 0``
   (where available): on a small VM, XLA's split of a loop across threads can cost more
   than it gains at mid sizes.

Prints two tables and writes experiments/results/xla_cpu_facts.json.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SIZES = (16_384, 65_536, 262_144, 1_048_576)


def _median_us(f, *args, n: int = 200) -> float:
    import jax

    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6)


def elementwise_times() -> dict[int, float]:
    import jax
    import jax.numpy as jnp

    f = jax.jit(lambda x: x * 2.0 + 1.0)
    return {n: _median_us(f, jnp.ones((n,), jnp.float32)) for n in SIZES}


def main() -> None:
    if "--child" in sys.argv:
        print(json.dumps(elementwise_times()))
        return
    import jax
    import jax.numpy as jnp

    from jaxgrasp.lie._numerics import sin_1mcos

    x = jnp.asarray(np.random.default_rng(0).uniform(-3, 3, (16, 4096)), jnp.float32)
    trig = {
        "jnp.sin": _median_us(jax.jit(jnp.sin), x),
        "jnp.sin + jnp.cos": _median_us(jax.jit(lambda x: (jnp.sin(x), jnp.cos(x))), x),
        "sin_1mcos (polynomial)": _median_us(jax.jit(sin_1mcos), x),
        "jnp.exp": _median_us(jax.jit(jnp.exp), x),
    }
    multi = elementwise_times()
    single = None
    if shutil.which("taskset"):
        out = subprocess.run(["taskset", "-c", "0", sys.executable, __file__, "--child"],
                             capture_output=True, text=True, check=True).stdout
        single = {int(k): v for k, v in json.loads(out.strip().splitlines()[-1]).items()}
    print(f"(1) (16, 4096) float32, {os.cpu_count()} cores, jax {jax.__version__}")
    for k, v in trig.items():
        print(f"  {k:<24}{v:9.1f} us")
    print("(2) x * 2 + 1, float32: all cores vs one core (taskset -c 0)")
    print(f"  {'floats':>10}{'all cores us':>14}{'one core us':>13}{'ratio':>8}")
    for n in SIZES:
        s = single[n] if single else float("nan")
        print(f"  {n:>10}{multi[n]:>14.1f}{s:>13.1f}{multi[n] / s:>8.2f}")
    out = os.path.join(HERE, "results", "xla_cpu_facts.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(dict(cpus=os.cpu_count(), jax=jax.__version__, trig_us=trig,
                       elementwise_all_cores_us=multi, elementwise_one_core_us=single,
                       load_avg=os.getloadavg()), f, indent=2)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
