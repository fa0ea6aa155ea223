"""Validation throughput: MuJoCo C vs MJX on a CPU, side by side (issue 5).

    python experiments/bench_validation.py [--n 48] [--n-mjx 4] [--workers 2] [--quick]

Measures, for the built-in Allegro hand on a shared YCB mesh (tomato soup can), grasps
made by closing the fingers until contact at a grid of object poses (a mix of successes
and failures):

- C backend: validated grasps/s on ``--workers`` threads with noslip_iterations 2
  (DexGraspBench) and 0, and whether the verdicts change; with noslip 2, also the
  opt-in early exits (``settle_exit``, and DexGraspBench's own stop at the first failed
  direction) and their label agreement with the full protocol, on the grid grasps and
  on any grasp files given with ``--files`` (e.g. ``jaxgrasp synthesize ... --validate
  none --keep-all`` outputs);
- MJX backend: compile time and peak RSS (each in a fresh subprocess, so that the
  numbers are its own), validated grasps/s after compilation, label agreement with C;
- with ``--solver-options``: the C backend under MuJoCo solver settings the protocol leaves
  at their defaults (Jacobian sparse/dense, solver tolerance, warm start), grasps/s and
  label agreement with the defaults (a study: jaxgrasp keeps the defaults);
- MJX compile time / peak memory for the built-in Allegro, the Menagerie Allegro and the
  Menagerie Shadow hand (cylinders substituted by capsules) on the same mesh.

Prints a table and writes experiments/results/bench_validation.json. Timings depend on
what else runs on the machine: the load average is recorded next to them.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

CAN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "objects",
                   "ycb_005_tomato_soup_can.obj")
HERE = os.path.dirname(os.path.abspath(__file__))
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):  # the local Menagerie copy (no download)
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))
Q_CAN = np.array([np.cos(np.pi / 4), -np.sin(np.pi / 4), 0, 0])
OPEN = np.r_[np.zeros(12), 0.3, 0, 0, 0]
CLOSED = np.r_[[0, 1.6, 1.7, 1.6] * 3, 1.39, 1.16, 1.64, 1.7]


def allegro_grasps(n: int, obj: str = CAN):
    from jaxgrasp.validate import grasps_by_closing

    grid = list(
        itertools.product(
            np.linspace(-0.05, 0.0, 6),
            np.linspace(-0.02, 0.03, 4),
            np.linspace(0.046, 0.058, 3),
        )
    )
    rng = np.random.default_rng(0)
    sel = rng.permutation(len(grid))[:n]
    poses = np.array([np.r_[grid[i], Q_CAN] for i in sel])
    return grasps_by_closing(
        "allegro", obj, poses, np.r_[0, 0, 0, 1, 0, 0, 0], OPEN, CLOSED
    )


def _mjx_child(hand: str, n: int, obj: str) -> None:
    """Subprocess: compile (and, for n > 0, run) the MJX backend; print JSON."""
    from jaxgrasp.validate import validate_grasps

    if hand == "allegro":
        gs = allegro_grasps(max(n, 1), obj)
    else:
        from jaxgrasp.io import GraspSet
        from jaxgrasp.validate import build_scene

        sc = build_scene(hand, obj)
        z = np.zeros((1, 7 + sc.n_joints))
        z[:, 2] = -0.5  # far from the object: compile time is what is measured
        z[:, 3] = 1.0
        gs = GraspSet(
            hand=hand,
            joint_names=sc.joint_names,
            obj_path=obj,
            obj_scale=1.0,
            obj_pose=np.r_[0, 0, 0, 1, 0, 0, 0],
            pregrasp_qpos=z,
            grasp_qpos=z,
            squeeze_qpos=z,
        )
    t0 = time.perf_counter()
    # n > 0: the default chunk (validate.MJX_CHUNK_CPU on a CPU); n = 0: one grasp,
    # compile time and memory only.
    v = validate_grasps(gs, backend="mjx", batch_size=None if n > 0 else 1)
    wall = time.perf_counter() - t0
    info = dict(v.meta["validation"]["mjx"])
    info.update(
        wall_s=wall,
        n=len(gs),
        substitutions=v.meta["validation"]["substitutions"],
        peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        success=v.extras["valid/success"].tolist(),
    )
    print("JSON" + json.dumps(info, default=str))


def _run_child(args: list[str], timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        r = subprocess.run(
            [sys.executable, __file__, *args],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return dict(error=f"timed out after {timeout:.0f} s")
    for line in r.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    return dict(error=(r.stderr or r.stdout)[-500:], wall_s=time.perf_counter() - t0)


def solver_study(gs, workers: int) -> list[dict]:
    """C backend, noslip 2: MuJoCo solver settings the protocol leaves at their defaults,
    each against the default run (grasps/s, share of identical labels). Not adopted by
    jaxgrasp: measured to see what the exact protocol's speed depends on."""
    import mujoco

    from jaxgrasp.validate import build_scene
    from jaxgrasp.validate._mujoco import run_mujoco
    from jaxgrasp.validate._protocol import make_plan

    scene = build_scene(gs.hand, str(gs.obj_path[0]), float(gs.obj_scale[0]))
    plan = make_plan(scene, gs.pregrasp_qpos, gs.grasp_qpos, gs.squeeze_qpos, gs.obj_pose)
    opt = scene.model.opt
    default = dict(jacobian=int(opt.jacobian), tolerance=float(opt.tolerance),
                   disableflags=int(opt.disableflags))
    variants = [
        ("defaults", {}),
        ("jacobian sparse", dict(jacobian=int(mujoco.mjtJacobian.mjJAC_SPARSE))),
        ("jacobian dense", dict(jacobian=int(mujoco.mjtJacobian.mjJAC_DENSE))),
        ("tolerance 1e-6", dict(tolerance=1e-6)),
        ("tolerance 1e-10", dict(tolerance=1e-10)),
        ("no warm start", dict(disableflags=default["disableflags"]
                               | int(mujoco.mjtDisableBit.mjDSBL_WARMSTART))),
        ("defaults again", {}),
    ]
    rows, ref = [], None
    for name, kw in variants:
        for k, v in {**default, **kw}.items():
            setattr(opt, k, v)
        t0 = time.perf_counter()
        status = np.array([r["status"] for r in run_mujoco(scene, plan, workers=workers)])
        dt = time.perf_counter() - t0
        ref = status if ref is None else ref
        rows.append(dict(variant=name, n=len(status), seconds=dt,
                         grasps_per_s=len(status) / dt,
                         success_rate=float(np.mean(status == "ok")),
                         label_agreement=float(np.mean(status == ref))))
    for k, v in default.items():
        setattr(opt, k, v)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=48, help="grasps for the C backend")
    ap.add_argument("--n-mjx", type=int, default=4,
                    help="grasps for MJX (default chunks; ~90 s per grasp on 2 cores)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="skip the Menagerie compiles")
    ap.add_argument("--skip-mjx", action="store_true", help="C backend only")
    ap.add_argument("--files", nargs="*", default=[],
                    help="grasp .npz files for the settle-exit agreement rows")
    ap.add_argument("--solver-options", action="store_true",
                    help="also time MuJoCo solver settings against the defaults (C backend)")
    ap.add_argument(
        "--child", nargs=3, metavar=("HAND", "N", "OBJ"), help=argparse.SUPPRESS
    )
    a = ap.parse_args()
    if a.child:
        _mjx_child(a.child[0], int(a.child[1]), a.child[2])
        return

    import mujoco

    from jaxgrasp.validate import validate_grasps

    res: dict = dict(
        machine=dict(
            platform=platform.platform(),
            cpus=os.cpu_count(),
            load_avg_start=os.getloadavg(),
            mujoco=mujoco.__version__,
        ),
        object=CAN,
        hand="allegro",
    )
    gs = allegro_grasps(a.n)
    rows = []
    labels = {}
    for ns in (2, 0):
        validate_grasps(
            gs.select(np.arange(2)), workers=a.workers, noslip_iterations=ns
        )
        t0 = time.perf_counter()
        v = validate_grasps(gs, workers=a.workers, noslip_iterations=ns)
        dt = time.perf_counter() - t0
        labels[ns] = v.extras["valid/success"]
        rows.append(
            dict(
                backend=f"mujoco C, noslip {ns}",
                n=len(gs),
                seconds=dt,
                grasps_per_s=len(gs) / dt,
                success_rate=float(labels[ns].mean()),
            )
        )
    res["noslip_0_vs_2_label_agreement"] = float(np.mean(labels[0] == labels[2]))

    from jaxgrasp.io import load_grasps

    exits = []
    variants = [
        ("full protocol", {}),
        ("settle exit", dict(settle_exit=True)),
        ("stop at 1st failure", dict(stop_at_first_failure=True)),
        ("both exits", dict(settle_exit=True, stop_at_first_failure=True)),
    ]
    for name, g in [("grid (bench set)", gs)] + [
        (os.path.basename(f), load_grasps(f)) for f in a.files
    ]:
        ref = None
        for vname, kw in variants:
            t0 = time.perf_counter()
            v = validate_grasps(g, workers=a.workers, **kw)
            dt = time.perf_counter() - t0
            e = v.extras
            if ref is None:
                ref = e
            both = ~np.isnan(e["valid/displacement"]) & ~np.isnan(ref["valid/displacement"])
            exits.append(
                dict(
                    grasps=name,
                    hand=g.hand,
                    variant=vname,
                    n=len(g),
                    seconds=dt,
                    grasps_per_s=len(g) / dt,
                    success_rate=float(e["valid/success"].mean()),
                    grasp_agreement=float(np.mean(e["valid/success"] == ref["valid/success"])),
                    direction_agreement=float(np.mean(
                        e["valid/direction_pass"][both] == ref["valid/direction_pass"][both]
                    )),
                    directions_compared=int(both.sum()),
                    settled=int(np.isfinite(e["valid/settled_s"]).sum()),
                )
            )
    res["early_exits"] = exits
    res["solver_options"] = solver_study(gs, a.workers) if a.solver_options else []

    mj = (dict(error="skipped (--skip-mjx)") if a.skip_mjx else
          _run_child(["--child", "allegro", str(a.n_mjx), CAN], timeout=1500))
    if "error" not in mj:
        c_sub = labels[2][: a.n_mjx]
        agree = float(np.mean(np.asarray(mj["success"]) == c_sub))
        rows.append(
            dict(
                backend="mjx (CPU)",
                n=a.n_mjx,
                seconds=mj["run_s"],
                grasps_per_s=a.n_mjx / mj["run_s"],
                success_rate=float(np.mean(mj["success"])),
                compile_s=mj["compile_s"],
                peak_rss_gb=mj["peak_rss_gb"],
                agreement_with_c=agree,
            )
        )
        res["mjx_over_c_ratio"] = (a.n_mjx / mj["run_s"]) / rows[0]["grasps_per_s"]
    else:
        rows.append(dict(backend="mjx (CPU)", error=mj["error"]))
    res["throughput"] = rows

    compiles = []
    hands = ["menagerie:wonik_allegro/right_hand", "menagerie:shadow_hand/right_hand"]
    for hand in [] if a.quick or a.skip_mjx else hands:
        r = _run_child(["--child", hand, "0", CAN], timeout=600)
        compiles.append(
            dict(
                hand=hand,
                **{
                    k: r.get(k)
                    for k in ("compile_s", "peak_rss_gb", "substitutions", "error")
                },
            )
        )
    if "error" not in mj:
        compiles.insert(
            0,
            dict(
                hand="allegro (built-in)",
                compile_s=mj["compile_s"],
                peak_rss_gb=mj["peak_rss_gb"],
                substitutions=[],
            ),
        )
    res["mjx_compile"] = compiles
    res["machine"]["load_avg_end"] = os.getloadavg()

    print(
        f"\nValidation on {os.cpu_count()} cores, Allegro + {os.path.basename(CAN)} "
        f"(load avg {res['machine']['load_avg_start'][0]:.1f} at start)"
    )
    print(
        f"{'backend':<22}{'grasps':>7}{'s':>9}{'grasps/s':>10}{'success':>9}"
        f"{'compile s':>11}{'RSS GB':>8}{'agree C':>9}"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['backend']:<22} error: {r['error'][:200]}")
            continue
        print(
            f"{r['backend']:<22}{r['n']:>7}{r['seconds']:>9.2f}{r['grasps_per_s']:>10.2f}"
            f"{r['success_rate']:>9.2f}{r.get('compile_s', float('nan')):>11.1f}"
            f"{r.get('peak_rss_gb', float('nan')):>8.2f}"
            f"{r.get('agreement_with_c', float('nan')):>9.2f}"
        )
    print(f"noslip 0 vs 2 label agreement: {res['noslip_0_vs_2_label_agreement']:.3f}")
    if "mjx_over_c_ratio" in res:
        print(f"MJX / C throughput ratio: {res['mjx_over_c_ratio']:.3f}")
    print(f"\nEarly exits (C, noslip 2, {a.workers} threads), agreement with the full protocol")
    print(f"{'grasps':<34}{'variant':<21}{'n':>4}{'grasps/s':>10}{'success':>9}"
          f"{'agree':>7}{'dir agree':>10}{'dirs':>6}{'settled':>8}")
    for r in res["early_exits"]:
        print(f"{r['grasps'][:33]:<34}{r['variant']:<21}{r['n']:>4}{r['grasps_per_s']:>10.2f}"
              f"{r['success_rate']:>9.2f}{r['grasp_agreement']:>7.3f}"
              f"{r['direction_agreement']:>10.4f}{r['directions_compared']:>6}{r['settled']:>8}")
    if res["solver_options"]:
        print(f"\nMuJoCo solver settings (C, noslip 2, {a.workers} threads; not adopted)")
        print(f"{'variant':<20}{'n':>4}{'grasps/s':>10}{'success':>9}{'same labels':>13}")
        for r in res["solver_options"]:
            print(f"{r['variant']:<20}{r['n']:>4}{r['grasps_per_s']:>10.2f}"
                  f"{r['success_rate']:>9.2f}{r['label_agreement']:>13.3f}")
    for c in compiles:
        print(
            f"MJX compile {c['hand']:<38} {c.get('compile_s') or float('nan'):7.1f} s  "
            f"{c.get('peak_rss_gb') or float('nan'):5.2f} GB  {c.get('error') or ''}"
            f"{'  substitutions: ' + str(len(c['substitutions'])) if c.get('substitutions') else ''}"
        )
    out = os.path.join(HERE, "results", "bench_validation.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(res, f, indent=2, default=str)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
