"""Squeeze from planned or from measured contacts (issue 5's raw success; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/squeeze_forces.py FILE.npz [...]
    MENAGERIE_ROOT=../shared/menagerie python experiments/squeeze_forces.py --synthesize \\
        [--seeds 1 2 3] [--num-allegro 128] [--num-other 64]

Each FILE is a grasp file written with ``jaxgrasp synthesize --squeeze plan --keep-all
--validate none`` (``--synthesize`` writes them: Menagerie Allegro and Shadow on the soup
can and the mustard bottle, LEAP on the soup can, per seed). Per file, the same grasps get
two squeezes from `jaxgrasp.validate.servo_squeeze`:

* ``planned``: the synthesis' internal force on its planned contact points, shifted by
  the servo correction (what the CLI did before 2026-12-14);
* ``measured``: the internal force on where MuJoCo's collision geoms of the contact links
  touch after the corrected approach (the new default).

Both are validated with the C backend (DexGraspBench protocol, noslip 2). The table gives
held raw per squeeze, the discordant pairs (held only with one squeeze), and the held rate
split by the sign of the measured internal-force margin. Writes
experiments/results/squeeze_forces.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.normpath(os.path.join(HERE, "..", "..", "shared"))
os.environ.setdefault("MENAGERIE_ROOT", os.path.join(SHARED, "menagerie"))

import numpy as np  # noqa: E402

COMBOS = [  # (hand, object, short name)
    ("menagerie:wonik_allegro/right_hand", "ycb_005_tomato_soup_can", "allegro"),
    ("menagerie:wonik_allegro/right_hand", "ycb_006_mustard_bottle", "allegro"),
    ("menagerie:shadow_hand/right_hand", "ycb_005_tomato_soup_can", "shadow"),
    ("menagerie:shadow_hand/right_hand", "ycb_006_mustard_bottle", "shadow"),
    ("menagerie:leap_hand/right_hand", "ycb_005_tomato_soup_can", "leap"),
]


def synthesize(seeds, n_allegro, n_other, workdir):
    files = []
    for seed in seeds:
        for hand, obj, short in COMBOS:
            out = os.path.join(workdir, f"s{seed}_{short}_{obj}.npz")
            files.append(out)
            if os.path.exists(out):
                continue
            n = n_allegro if short == "allegro" else n_other
            cmd = ["jaxgrasp", "synthesize", "--hand", hand,
                   "--object", os.path.join(SHARED, "objects", obj + ".obj"),
                   "--num", str(n), "--seed", str(seed), "--squeeze", "plan", "--keep-all",
                   "--validate", "none", "--picture", "none", "--quiet", "--out", out]
            print("+", " ".join(cmd), flush=True)
            subprocess.run(cmd, check=True)
    return files


def study(path):
    from jaxgrasp.io import load_grasps
    from jaxgrasp.validate import servo_squeeze, validate_grasps

    gs = load_grasps(path)
    held, t = {}, {}
    for forces in ("planned", "measured"):
        t0 = time.perf_counter()
        g = servo_squeeze(gs, forces=forces)
        t[f"servo_{forces}_s"] = time.perf_counter() - t0
        v = validate_grasps(g, backend="mujoco", progress=False)
        held[forces] = np.asarray(v.extras["valid/success"], bool)
        if forces == "measured":
            margin = np.asarray(g.extras["servo/force_margin"])
            used = np.asarray(g.extras["servo/measured"], bool)
    ok = np.asarray(gs.extras["status"]) == 0
    pos = margin > 0
    a, b = held["planned"], held["measured"]

    def rate(x, sel):
        return float(x[sel].mean()) if sel.any() else None

    return dict(
        file=path, hand=gs.hand, object=os.path.basename(str(gs.obj_path[0])), n=len(gs),
        n_ok=int(ok.sum()), held_planned=float(a.mean()), held_measured=float(b.mean()),
        only_planned=int((a & ~b).sum()), only_measured=int((b & ~a).sum()),
        measured_used=int(used.sum()), margin_pos=int(pos.sum()),
        held_planned_margin_pos=rate(a, pos), held_planned_margin_nonpos=rate(a, ~pos),
        **t,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="*")
    ap.add_argument("--synthesize", action="store_true")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--num-allegro", type=int, default=128)
    ap.add_argument("--num-other", type=int, default=64)
    ap.add_argument("--workdir", default=os.path.join(HERE, "results", "squeeze_forces"))
    ap.add_argument("--out", default=os.path.join(HERE, "results", "squeeze_forces.json"))
    a = ap.parse_args()
    files = list(a.files)
    if a.synthesize:
        os.makedirs(a.workdir, exist_ok=True)
        files += synthesize(a.seeds, a.num_allegro, a.num_other, a.workdir)
    if not files:
        ap.error("give grasp files or --synthesize")
    rows = []
    for f in files:
        rows.append(study(f))
        r = rows[-1]
        print(f"{os.path.basename(f)}: planned {r['held_planned']:.3f} -> measured "
              f"{r['held_measured']:.3f}", flush=True)

    def pct(x):
        return "-" if x is None else f"{100 * x:.0f}%"

    print("\n| hand | object | N | held raw, planned | held raw, measured | only planned | "
          "only measured | measured used | held (planned) if margin > 0 / <= 0 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['hand'].split(':')[-1]} | {r['object']} | {r['n']} | "
              f"{pct(r['held_planned'])} | {pct(r['held_measured'])} | {r['only_planned']} | "
              f"{r['only_measured']} | {r['measured_used']} | "
              f"{pct(r['held_planned_margin_pos'])} / {pct(r['held_planned_margin_nonpos'])} |")
    n = sum(r["n"] for r in rows)
    hp = sum(r["held_planned"] * r["n"] for r in rows) / n
    hm = sum(r["held_measured"] * r["n"] for r in rows) / n
    d_a = sum(r["only_planned"] for r in rows)
    d_b = sum(r["only_measured"] for r in rows)
    print(f"\npooled over {n} grasps: held raw planned {100 * hp:.1f}% -> measured "
          f"{100 * hm:.1f}%; discordant pairs {d_a} (planned only) vs {d_b} (measured only)")
    if d_a + d_b:
        from scipy.stats import binomtest

        p = binomtest(d_b, d_a + d_b, 0.5).pvalue
        print(f"exact McNemar test (two-sided): p = {p:.3g}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(dict(rows=rows, pooled=dict(n=n, held_planned=hp, held_measured=hm,
                                              only_planned=d_a, only_measured=d_b),
                       argv=sys.argv[1:]), fh, indent=1)
    os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
