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
at its defaults. It prints, per file, the grasp labels of each backend, the share of
grasp and per-direction labels that agree, and each run's time, and writes
experiments/results/agreement_real_hands.json.

MJX on a CPU costs about 1.5-2 min per grasp after a 1-1.5 min compile, so keep ``--n``
small.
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
PAIRS = (("C noslip 2", "MJX"), ("C noslip 0", "MJX"), ("C noslip 2", "C noslip 0"))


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
        for name, kw in ARMS:
            t0 = time.perf_counter()
            v = validate_grasps(g, **kw)
            times[name] = time.perf_counter() - t0
            labels[name] = v.extras
            held = v.extras["valid/success"].astype(int).tolist()
            dt = times[name]
            base = os.path.basename(f)
            print(f"{base}  {name:11s} {dt:7.1f} s  held {held}", flush=True)

        def per_arm(key, cast=float):
            return {k: np.asarray(labels[k][key]).astype(cast).tolist() for k in labels}

        row = dict(file=os.path.abspath(f), hand=gs.hand, object=str(gs.obj_path[0]),
                   indices=sel.tolist(), seconds=times,
                   success=per_arm("valid/success", bool),
                   displacement=per_arm("valid/displacement"),
                   rotation_deg=per_arm("valid/rotation_deg"))
        for x, y in PAIRS:
            lx, ly = labels[x], labels[y]
            row[f"{x} vs {y}"] = dict(
                grasps=float(np.mean(lx["valid/success"] == ly["valid/success"])),
                directions=float(np.mean(
                    lx["valid/direction_pass"] == ly["valid/direction_pass"])),
            )
        rows.append(row)

    print()
    heads = [f"{x} vs {y}" for x, y in PAIRS]
    print(f"{'file':28s} {'hand':36s} {'n':>3s}  " + "  ".join(heads))
    for r in rows:
        cells = "  ".join(
            f"{r[h]['grasps']:.2f} / {r[h]['directions']:.2f}".rjust(len(h))
            for h in heads
        )
        name = os.path.basename(r["file"])
        print(f"{name:28s} {r['hand']:36s} {len(r['indices']):3d}  {cells}")
    print("cells: grasp-label agreement / per-direction agreement")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    from jaxgrasp.io import atomic_write_bytes

    atomic_write_bytes(a.out, json.dumps(dict(rows=rows), indent=1).encode())
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
