"""C MuJoCo vs MJX labels on synthesized grasps of real hands (issue 5; not a test).

    MENAGERIE_ROOT=../shared/menagerie jaxgrasp synthesize \\
        --hand menagerie:shadow_hand/right_hand \\
        --object ../shared/objects/ycb_006_mustard_bottle.obj \\
        --num 64 --seed 1 --keep-all --out shadow_mustard.npz
    MENAGERIE_ROOT=../shared/menagerie python experiments/agreement_real_hands.py \\
        shadow_mustard.npz [more.npz ...] [--n 6]

The suite's agreement test (``tests/test_validate.py``) runs 50 parallel-jaw grasps on
a sphere, where MJX is fast enough for CI. This script checks that the agreement carries
to the hands users bring: from each file (written with ``--keep-all``, so every grasp
carries its C labels) it takes ``--n`` status-ok grasps, half that held in C and half
that failed (the first ones in file order), and validates them again with the C backend
at noslip_iterations 2 (DexGraspBench) and 0 (what MJX can do), and with the MJX backend
at its defaults. As a sensitivity check it also runs the C backend (noslip 0) with two
of MuJoCo's collision flags turned off, ``multiccd`` (several contacts per convex pair,
on by default) and ``nativeccd``: if C's own verdicts move when only the contact
generation changes, a disagreement with MJX (which generates contacts its own way) is a
property of those grasps, not a bug of either backend. It prints, per file, the grasp
labels of each arm and its time, then the share of grasp and per-direction labels that
agree for each pair of arms, and writes experiments/results/agreement_real_hands.json.

MJX on a CPU costs minutes per grasp (Menagerie Allegro on the cracker box: 6 grasps in
31 min, next to another MJX run), so keep ``--n`` small; ``--skip-mjx`` runs the C arms
only (seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))

import numpy as np  # noqa: E402

ARMS = (
    ("C noslip 2", dict(noslip_iterations=2)),
    ("C noslip 0", dict(noslip_iterations=0)),
    ("MJX", dict(backend="mjx")),
)
C_FLAGS = (("C no multiccd", "mjDSBL_MULTICCD"), ("C no nativeccd", "mjDSBL_NATIVECCD"))
PAIRS = (
    ("C noslip 2", "MJX"),
    ("C noslip 0", "MJX"),
    ("C noslip 2", "C noslip 0"),
    ("C noslip 0", "C no multiccd"),
    ("C noslip 0", "C no nativeccd"),
    ("C no multiccd", "MJX"),
)


def _c_with_flag(g, flag: str) -> dict:
    """C backend (noslip 0) labels of ``g`` with one MuJoCo disable flag set."""
    import mujoco

    from jaxgrasp.validate import PROTOCOL, make_plan
    from jaxgrasp.validate import _stack, _verdict
    from jaxgrasp.validate._mujoco import run_mujoco
    from jaxgrasp.validate._scene import build_scene

    scene = build_scene(g.hand, str(g.obj_path[0]), float(g.obj_scale[0]),
                        noslip_iterations=0)
    scene.model.opt.disableflags |= int(getattr(mujoco.mjtDisableBit, flag))
    plan = make_plan(scene, g.pregrasp_qpos, g.grasp_qpos, g.squeeze_qpos, g.obj_pose)
    labels = _stack(run_mujoco(scene, plan))
    _verdict(labels, PROTOCOL)
    return {f"valid/{k}": v for k, v in labels.items()}


def _mixed(gs, n: int) -> np.ndarray:
    """Up to n status-ok grasps: half held, half failed by the file's own labels."""
    e = gs.extras
    if "valid/success" not in e:
        sys.exit("the file has no valid/* labels: synthesize it with --keep-all")
    held = e["valid/success"].astype(bool)
    ok = e["status"] == 0 if "status" in e else np.ones(len(gs), bool)
    hi = np.flatnonzero(ok & held)[: n // 2]
    lo = np.flatnonzero(ok & ~held)[: n - len(hi)]
    return np.sort(np.r_[hi, lo]).astype(int)


def main() -> None:
    from jaxgrasp.io import load_grasps
    from jaxgrasp.validate import validate_grasps

    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    ap.add_argument("--n", type=int, default=6, help="grasps per file (half held in C)")
    ap.add_argument("--skip-mjx", action="store_true", help="the C arms only")
    ap.add_argument(
        "--out", default=os.path.join(HERE, "results", "agreement_real_hands.json")
    )
    a = ap.parse_args()
    rows = []
    for f in a.files:
        gs = load_grasps(f)
        sel = _mixed(gs, a.n)
        g = gs.select(sel)
        labels, times = {}, {}
        arms = [(name, lambda kw=kw: validate_grasps(g, **kw).extras)
                for name, kw in ARMS if not (a.skip_mjx and name == "MJX")]
        arms += [(name, lambda flag=flag: _c_with_flag(g, flag))
                 for name, flag in C_FLAGS]
        for name, run in arms:
            t0 = time.perf_counter()
            labels[name] = run()
            times[name] = time.perf_counter() - t0
            held = labels[name]["valid/success"].astype(int).tolist()
            dt = times[name]
            base = os.path.basename(f)
            print(f"{base}  {name:14s} {dt:7.1f} s  held {held}", flush=True)

        def per_arm(key, cast=float):
            return {k: np.asarray(labels[k][key]).astype(cast).tolist() for k in labels}

        row = dict(file=os.path.abspath(f), hand=gs.hand, object=str(gs.obj_path[0]),
                   indices=sel.tolist(), seconds=times,
                   success=per_arm("valid/success", bool),
                   displacement=per_arm("valid/displacement"),
                   rotation_deg=per_arm("valid/rotation_deg"))
        for x, y in PAIRS:
            if x not in labels or y not in labels:
                continue
            lx, ly = labels[x], labels[y]
            row[f"{x} vs {y}"] = dict(
                grasps=float(np.mean(lx["valid/success"] == ly["valid/success"])),
                directions=float(np.mean(
                    lx["valid/direction_pass"] == ly["valid/direction_pass"])),
            )
        rows.append(row)

    print()
    print("agreement: grasp labels / per-direction labels")
    for r in rows:
        n = len(r["indices"])
        print(f"{os.path.basename(r['file'])} ({r['hand']}, {n} grasps)")
        for x, y in PAIRS:
            c = r.get(f"{x} vs {y}")
            if c:
                pair = f"{x} vs {y}"
                print(f"  {pair:32s} {c['grasps']:.2f} / {c['directions']:.2f}")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    from jaxgrasp.io import atomic_write_bytes

    atomic_write_bytes(a.out, json.dumps(dict(rows=rows), indent=1).encode())
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
