"""Benchmark: force_closure_metric + its gradient on a batch of grasps (issue 3).

For K = 4 and 5 contacts on a sphere: compile time (``jax.jit(f).lower(...).compile()``)
apart from run time (best of ``--repeat`` ``block_until_ready`` runs) of the metric
value and of value + gradient w.r.t. points and normals for ``--batch`` grasps, and the
exact SOCP test (``jaxgrasp.is_force_closure``, Clarabel, one grasp at a time) on
``--exact`` grasps, timed in the same run; the ratio is per grasp.

Run: ``python experiments/bench_metric.py [--batch 4096]``; prints a table and writes
``experiments/results/bench_metric.json`` with versions and hardware.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--exact", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "bench_metric.json"))
    args = ap.parse_args()

    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxgrasp

    dtype = np.float32 if args.float32 else np.float64
    rng = np.random.default_rng(0)
    rows = []
    for K in (4, 5):
        p = rng.normal(size=(args.batch, K, 3))
        p /= np.linalg.norm(p, axis=-1, keepdims=True)
        p = (0.04 * p).astype(dtype)
        n = (-p / 0.04).astype(dtype)
        mu = np.full(args.batch, 0.5, dtype)
        P, N, MU = jnp.asarray(p), jnp.asarray(n), jnp.asarray(mu)

        def value(P, N, MU):
            return jaxgrasp.force_closure_metric(P, N, MU)

        def value_and_grad(P, N, MU):
            return jax.value_and_grad(lambda a, b: jnp.sum(value(a, b, MU)),
                                      argnums=(0, 1))(P, N)

        row = dict(K=K, batch=args.batch)
        for name, fun in (("value", value), ("value_and_grad", value_and_grad)):
            t0 = time.perf_counter()
            compiled = jax.jit(fun).lower(P, N, MU).compile()
            row[f"{name}_compile_s"] = time.perf_counter() - t0
            jax.block_until_ready(compiled(P, N, MU))  # warm-up
            best = np.inf
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(P, N, MU))
                best = min(best, time.perf_counter() - t0)
            row[f"{name}_run_s"] = best
            row[f"{name}_grasps_per_s"] = args.batch / best
            print(f"K={K} {name}: compile {row[f'{name}_compile_s']:.1f} s, "
                  f"run {best:.3f} s", flush=True)
        t0 = time.perf_counter()
        jaxgrasp.is_force_closure(p[: args.exact].astype(float),
                                  n[: args.exact].astype(float), 0.5)
        t_exact = (time.perf_counter() - t0) / args.exact
        row["exact_s_per_grasp"] = t_exact
        row["exact_grasps_per_s"] = 1.0 / t_exact
        row["speedup_value_and_grad_vs_exact"] = row["value_and_grad_grasps_per_s"] * t_exact
        rows.append(row)

    hdr = (f"{'K':>2s} {'batch':>6s} {'compile v':>9s} {'compile v+g':>11s} "
           f"{'v grasps/s':>11s} {'v+g grasps/s':>12s} {'exact grasps/s':>14s} "
           f"{'v+g / exact':>11s}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['K']:2d} {r['batch']:6d} {r['value_compile_s']:8.1f}s "
              f"{r['value_and_grad_compile_s']:10.1f}s {r['value_grasps_per_s']:11.0f} "
              f"{r['value_and_grad_grasps_per_s']:12.0f} {r['exact_grasps_per_s']:14.0f} "
              f"{r['speedup_value_and_grad_vs_exact']:10.1f}x")
    import clarabel
    import scipy

    meta = dict(
        dtype=np.dtype(dtype).name, jax=jax.__version__, jaxlib=jax.lib.__version__
        if hasattr(jax.lib, "__version__") else None, numpy=np.__version__,
        scipy=scipy.__version__, clarabel=clarabel.__version__,
        python=platform.python_version(), platform=platform.platform(),
        processor=platform.processor(), cpus=os.cpu_count(),
        devices=[str(d) for d in jax.devices()], backend=jax.default_backend(),
    )
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(dict(meta=meta, rows=rows), fh, indent=1)
    print(f"\nwrote {args.out}; {meta['backend']} {meta['devices']}, {meta['cpus']} cpus")


if __name__ == "__main__":
    main()
