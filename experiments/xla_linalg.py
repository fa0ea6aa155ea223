"""LAPACK calls vs plain XLA for MJX's small batched factorizations, CPU (not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/xla_linalg.py [--quick]

Why: with jaxlib 0.10 the MJX validation program hung (see jaxgrasp/_xla_linalg.py).
Three parts, each arm in its own subprocess with a time limit, so that a hang is
recorded as one instead of stopping the study:

(a) factor + solve of a batch of SPD float32 matrices (cho_factor + cho_solve under
    vmap), n = 22 (MJX's Newton Hessian of Allegro + a free object) and 30, batch 96
    (one default MJX chunk: 16 grasps x 6 directions) and 384: jaxlib's LAPACK calls,
    XLA's own expansion of the ``cholesky`` op, and the column loop of
    `jaxgrasp._xla_linalg` (the default). Ratios are against LAPACK;
(b) one vmapped ``mjx.step`` of the Menagerie Allegro + YCB soup-can scene (the scene
    `jaxgrasp.validate` builds, Newton 30 / 20), 96 environments, LAPACK vs the loop;
(c) the full MJX validation (`validate_grasps(backend="mjx")` on --n grasps of the
    experiments/bench_validation.py set: the built-in Allegro closing on the soup can,
    one chunk), ``linalg="lapack"`` vs ``"xla"``, --repeats times each,
    with the labels compared. A run that gives no result within --timeout is recorded
    as hung.

Prints a table per part and writes experiments/results/xla_linalg.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CAN = os.path.join(HERE, "..", "..", "shared", "objects", "ycb_005_tomato_soup_can.obj")
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))


def _median_call(c, *args, repeats=20):
    import jax

    jax.block_until_ready(c(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(c(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def _lowering(arm: str):
    """Context in which to lower: 'lapack' (jaxlib's rules), 'xla-op', 'loop'."""
    import contextlib

    from jaxgrasp import _xla_linalg

    if arm == "loop":
        return _xla_linalg.plain_xla_linalg()
    if arm == "lapack":
        return contextlib.nullcontext()

    @contextlib.contextmanager
    def xla_op():  # both primitives on JAX's platform-independent (StableHLO) rules
        mlir, cpu, prims = _xla_linalg._table()
        saved = {p: cpu.pop(p) for p in prims.values()}
        _xla_linalg._clear_lowering_cache()
        try:
            yield
        finally:
            cpu.update(saved)
            _xla_linalg._clear_lowering_cache()

    return xla_op()


def child_factor(arm: str, n: int, batch: int) -> dict:
    import jax
    import jax.scipy.linalg as sl

    rng = np.random.default_rng(0)
    M = rng.normal(size=(batch, n, n))
    A = (M @ np.swapaxes(M, -1, -2) + n * np.eye(n)).astype(np.float32)
    b = rng.normal(size=(batch, n)).astype(np.float32)
    f = jax.vmap(lambda A, b: sl.cho_solve(sl.cho_factor(A), b))
    with _lowering(arm):
        c = jax.jit(f).lower(A, b).compile()
    x = np.asarray(c(A, b), np.float64)
    ref = np.linalg.solve(A.astype(np.float64), b.astype(np.float64)[..., None])[..., 0]
    return dict(ms=1e3 * _median_call(c, A, b), max_err=float(np.abs(x - ref).max()))


def child_step(arm: str, B: int) -> dict:
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

    from jaxgrasp.validate import build_scene

    m = build_scene("menagerie:wonik_allegro/right_hand", CAN, for_mjx=True).model
    m.opt.iterations, m.opt.ls_iterations = 30, 20
    m.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    with jax.numpy_rank_promotion("allow"):
        mx = mjx.put_model(m)
        d0 = mjx.make_data(mx)
        dB = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), d0)
        t0 = time.perf_counter()
        with _lowering(arm):
            c = jax.jit(jax.vmap(lambda d: mjx.step(mx, d))).lower(dB).compile()
        t_c = time.perf_counter() - t0
        ms = 1e3 * _median_call(c, dB, repeats=5)
    return dict(nv=int(m.nv), compile_s=t_c, ms=ms)


def child_validate(arm: str, n: int) -> dict:
    sys.path.insert(0, HERE)
    from bench_validation import allegro_grasps

    from jaxgrasp.validate import validate_grasps

    gs = allegro_grasps(n, CAN)
    t0 = time.perf_counter()
    v = validate_grasps(
        gs, backend="mjx", batch_size=n, mjx_options=dict(linalg=arm), progress=False
    )
    info = v.meta["validation"]["mjx"]
    return dict(
        wall_s=time.perf_counter() - t0,
        compile_s=info["compile_s"],
        run_s=info["run_s"],
        success=v.extras["valid/success"].tolist(),
    )


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) used so far by process ``pid`` (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _spawn(args: list[str], timeout: float, stall: float = 90.0) -> dict:
    """Run a child; a child that uses no CPU for ``stall`` seconds is recorded as hung
    (a deadlock parks every thread), one that runs past ``timeout`` as too slow."""
    t0 = time.perf_counter()
    p = subprocess.Popen(
        [sys.executable, __file__, "--child", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    last_cpu, last_t, error = 0.0, t0, None
    while p.poll() is None:
        time.sleep(5)
        now = time.perf_counter()
        try:
            cpu = _cpu_s(p.pid)
        except OSError:
            continue
        if cpu > last_cpu + 1.0:
            last_cpu, last_t = cpu, now
        elif now - last_t > stall:
            error = f"hung: no CPU used for {stall:.0f} s after {now - t0:.0f} s"
        if now - t0 > timeout:
            error = f"no result after {timeout:.0f} s (still running)"
        if error:
            p.kill()
            p.communicate()
            return dict(error=error, wall_s=now - t0, cpu_s=last_cpu)
    out, err = p.communicate()
    for line in out.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    return dict(error=(err or out)[-400:], wall_s=time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="part (a) only")
    ap.add_argument("--repeats", type=int, default=1, help="runs per arm in (c)")
    ap.add_argument("--n", type=int, default=16, help="grasps in (c), one chunk")
    ap.add_argument("--timeout", type=float, default=3000, help="seconds per (c) run")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "xla_linalg.json"))
    a = ap.parse_args()
    if a.child:
        kind, arm, *rest = a.child
        fn = dict(factor=child_factor, step=child_step, validate=child_validate)[kind]
        print("JSON" + json.dumps(fn(arm, *map(int, rest))))
        return

    import jax

    res = dict(cpus=os.cpu_count(), jax=jax.__version__)
    res.update(factor=[], step=[], validate=[])
    print(f"(a) cho_factor + cho_solve, float32, vmapped ({os.cpu_count()} cores)")
    for n in (22, 30):
        for batch in (96, 384):
            row = dict(n=n, batch=batch)
            for arm in ("lapack", "xla-op", "loop"):
                r = _spawn(["factor", arm, str(n), str(batch)], timeout=300)
                row[arm] = r.get("ms", float("nan"))
                row[f"{arm}_err"] = r.get("max_err", r.get("error"))
            res["factor"].append(row)
            print(f"  n={n} batch={batch}: " + ", ".join(
                f"{arm} {row[arm]:.2f} ms" for arm in ("lapack", "xla-op", "loop")
            ), flush=True)
    if not a.quick:
        print("(b) one vmapped mjx.step, Menagerie Allegro + soup can, 96 environments")
        for arm in ("lapack", "loop"):
            r = _spawn(["step", arm, "96"], timeout=900)
            res["step"].append(dict(arm=arm, **r))
            print(f"  {arm}: {r}", flush=True)
        print(f"(c) MJX validation, {a.n} grasps (one chunk), Allegro + soup can")
        for arm in ("lapack", "xla"):
            for i in range(a.repeats):
                r = _spawn(["validate", arm, str(a.n)], timeout=a.timeout)
                res["validate"].append(dict(arm=arm, run=i, **r))
                print(f"  {arm} #{i}: " + (r.get("error") or (
                    f"compile {r['compile_s']:.0f} s, run {r['run_s']:.0f} s, "
                    f"held {sum(r['success'])}/{a.n}")), flush=True)

    print("\n(a) ms per call (ratio to LAPACK)")
    print(f"{'n':>4s}{'batch':>7s}{'lapack':>9s}{'xla op':>16s}{'loop':>16s}")
    for r in res["factor"]:
        lap = r["lapack"]
        print(f"{r['n']:>4d}{r['batch']:>7d}{lap:>9.2f}"
              f"{r['xla-op']:>9.2f} ({r['xla-op'] / lap:4.1f}x)"
              f"{r['loop']:>9.2f} ({r['loop'] / lap:4.1f}x)")
    if res["step"]:
        print("\n(b) one vmapped mjx.step, 96 environments")
        for r in res["step"]:
            print(f"  {r['arm']:7s} " + (r.get("error") or
                  f"{r['ms']:.0f} ms, compile {r['compile_s']:.0f} s"))
        ok = [r for r in res["step"] if "ms" in r]
        if len(ok) == 2:
            res["step_loop_over_lapack"] = ok[1]["ms"] / ok[0]["ms"]
            print(f"  loop / lapack: {res['step_loop_over_lapack']:.2f}")
    if res["validate"]:
        print(f"\n(c) MJX validation, {a.n} grasps")
        for r in res["validate"]:
            print(f"  {r['arm']:7s} #{r['run']}: " + (r.get("error") or
                  f"compile {r['compile_s']:.0f} s, run {r['run_s']:.0f} s"))
        labels = {r["arm"]: r["success"] for r in res["validate"] if "success" in r}
        if len(labels) == 2:
            res["labels_equal"] = labels["lapack"] == labels["xla"]
            print(f"  labels equal: {res['labels_equal']}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(res, f, indent=1)
    os.replace(tmp, a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
