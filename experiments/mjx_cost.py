"""Where MJX's validation time goes on a CPU, and whether another solver would do (not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/mjx_cost.py [--batches 6 48]

Two parts, for the MJX scene that `jaxgrasp.validate` builds (explicit hand-object pairs):

- cost of one vmapped ``mjx.step`` for the Menagerie Allegro + the YCB soup can, with the
  default solver settings (`MJX_DEFAULTS`: Newton, 30 iterations / 20 line-search) and
  cheaper ones, against ``mjx.collision`` alone, at each ``--batches`` size. The state
  is MJX's initial one (hand at its reference posture, overlapping the object), so the
  solver works hard: this bounds the cost per step from above;
- label agreement with the C backend on the 50-grasp agreement set of
  ``tests/test_validate.py`` (a parallel jaw on a sphere) for each solver setting, and
  MJX's run time there: a cheaper step is only worth it if the labels stay the same.

Prints two tables and writes experiments/results/mjx_cost.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CAN = os.path.join(HERE, "..", "..", "shared", "objects", "ycb_005_tomato_soup_can.obj")
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))
HAND = "menagerie:wonik_allegro/right_hand"
SOLVERS = [("newton", 30, 20), ("newton", 5, 5), ("newton", 1, 1), ("cg", 30, 20), ("cg", 100, 50)]


def _timed(fn, arg, repeats: int = 5):
    import jax

    t0 = time.perf_counter()
    c = fn.lower(arg).compile()
    t_compile = time.perf_counter() - t0
    out = jax.block_until_ready(c(arg))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(c(arg))
        ts.append(time.perf_counter() - t0)
    return t_compile, float(np.median(ts)), out


def step_cost(batches: list[int]) -> tuple[dict, list[dict]]:
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

    from jaxgrasp.validate import build_scene

    sc = build_scene(HAND, CAN, for_mjx=True)
    m = sc.model
    rows, scene = [], dict(hand=HAND, pairs=int(m.npair), nv=int(m.nv))
    for solver, it, ls in SOLVERS[:4]:
        m.opt.iterations, m.opt.ls_iterations = it, ls
        m.opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON,
                        "cg": mujoco.mjtSolver.mjSOL_CG}[solver]
        with jax.numpy_rank_promotion("allow"):
            mx = mjx.put_model(m)
            d0 = mjx.make_data(mx)
            for B in batches if (solver, it) == ("newton", 30) else batches[:1]:
                dB = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), d0)
                what = [("step", lambda d: mjx.step(mx, d))]
                if (solver, it) == ("newton", 30):
                    what.append(("collision only", lambda d: mjx.collision(mx, mjx.kinematics(mx, d))))
                for name, f in what:
                    t_c, t, d1 = _timed(jax.jit(jax.vmap(f)), dB)
                    if name == "step" and "contacts" not in scene:
                        scene.update(contacts=int(d1._impl.contact.dist.shape[-1]),
                                     constraint_rows=int(d1._impl.efc_J.shape[-2]))
                    rows.append(dict(solver=f"{solver} {it}/{ls}", what=name, envs=B,
                                     compile_s=t_c, call_ms=1e3 * t, per_env_ms=1e3 * t / B))
                    print(f"  {solver} {it}/{ls} {name:15s} B={B:4d}: {1e3 * t:8.1f} ms "
                          f"({1e3 * t / B:.2f} ms per env)", flush=True)
    return scene, rows


def agreement() -> list[dict]:
    sys.path.insert(0, os.path.join(HERE, "..", "tests"))
    from test_validate import agreement_set

    from jaxgrasp.validate import validate_grasps

    gs = agreement_set(50)
    sc = validate_grasps(gs, backend="mujoco", workers=2, progress=False).extras["valid/success"]
    rows = []
    for solver, it, ls in [SOLVERS[0], SOLVERS[3], SOLVERS[4]]:
        opts = dict(solver=solver, iterations=it, ls_iterations=ls)
        x = validate_grasps(gs, backend="mjx", batch_size=10, mjx_options=opts, progress=False)
        sx = x.extras["valid/success"]
        mj = x.meta["validation"]["mjx"]
        rows.append(dict(solver=f"{solver} {it}/{ls}", n=len(sx),
                         agreement=float(np.mean(sx == sc)), c_success=float(sc.mean()),
                         mjx_success=float(sx.mean()), compile_s=mj["compile_s"],
                         run_s=mj["run_s"], disagree=np.flatnonzero(sx != sc).tolist()))
        print(f"  {solver} {it}/{ls}: agreement {rows[-1]['agreement']:.2f}, "
              f"run {mj['run_s']:.1f} s", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, nargs="+", default=[6, 48],
                    help="environments per vmapped step (6 = one grasp's directions)")
    ap.add_argument("--skip-agreement", action="store_true")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "mjx_cost.json"))
    a = ap.parse_args()
    print("(a) one vmapped mjx.step, Menagerie Allegro + soup can", flush=True)
    scene, cost = step_cost(a.batches)
    agree = [] if a.skip_agreement else (print("(b) agreement with C, 50 grasps", flush=True)
                                         or agreement())
    print(f"\n(a) MJX step cost on {os.cpu_count()} cores: {scene}")
    print(f"{'solver':14s}{'what':16s}{'envs':>6s}{'ms':>10s}{'ms/env':>9s}")
    for r in cost:
        print(f"{r['solver']:14s}{r['what']:16s}{r['envs']:>6d}{r['call_ms']:>10.1f}"
              f"{r['per_env_ms']:>9.2f}")
    if agree:
        print("\n(b) labels vs C MuJoCo, 50-grasp agreement set (parallel jaw + sphere)")
        print(f"{'solver':14s}{'agree':>7s}{'run s':>8s}{'compile s':>11s}")
        for r in agree:
            print(f"{r['solver']:14s}{r['agreement']:>7.2f}{r['run_s']:>8.1f}"
                  f"{r['compile_s']:>11.1f}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(dict(scene=scene, step_cost=cost, agreement=agree), f, indent=1)
    os.replace(tmp, a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
