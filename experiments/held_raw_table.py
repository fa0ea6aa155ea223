"""Held raw per hand and shared object at jaxgrasp's defaults (issue 5's success-rate
table; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/held_raw_table.py \
        [--num 64] [--seeds 1] [--hands allegro shadow] [--objects can mustard ...]

For every hand x object (default: the Menagerie Allegro and Shadow hands on all 11
meshes in ../shared/objects) and seed: `SynthesisConfig` defaults (``--num`` candidates),
the CLI's servo squeeze, C validation of every candidate (raw, before any filtering).
Prints one row per run, then a hand x object table of held raw and status ok and the
pooled rate per hand; writes experiments/results/held_raw_table.json.
"""

from __future__ import annotations

import argparse
import os

from _rows import HERE, OBJS, run_grid


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--hands", nargs="*", default=["allegro", "shadow"])
    ap.add_argument("--objects", nargs="*", default=list(OBJS))
    ap.add_argument("--also-timestep", type=float, default=None,
                    help="also squeeze and validate the same grasps at this timestep "
                         "(e.g. 0.002)")
    ap.add_argument("--also-collision", choices=["hull", "coacd"], default=None,
                    help="also validate the same squeezed grasps with the object "
                         "collided this way (coacd: DexGraspBench's convex "
                         "decomposition; needs pip install coacd)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "held_raw_table.json"))
    a = ap.parse_args()
    pairs = [f"{h}:{o}" for h in a.hands for o in a.objects]
    rows = run_grid(pairs, a.seeds, "arm", ["defaults"], a.num, lambda _: {}, a.out,
                    also_timestep=a.also_timestep, also_collision=a.also_collision)
    print(f"\n{'object':13}" + "".join(f" {h:>28}" for h in a.hands))
    for o in a.objects:
        cells = []
        for h in a.hands:
            sel = [r for r in rows if r["hand"] == h and r["object"] == o]
            n = sum(r["num"] for r in sel)
            held = sum(r["held_raw"] * r["num"] for r in sel) / n
            cell = f"{100 * held:6.1f}% ({sum(r['status_ok'] for r in sel):3d} ok)"
            if a.also_collision:
                alt = sum(r["held_raw_alt"] * r["num"] for r in sel) / n
                cell += f" {a.also_collision} {100 * alt:5.1f}%"
            cells.append(cell)
        print(f"{o:13}" + "".join(f" {c:>28}" for c in cells))
    for h in a.hands:
        sel = [r for r in rows if r["hand"] == h]
        n = sum(r["num"] for r in sel)
        print(f"pooled {h}: held raw {100 * sum(r['held_raw'] * r['num'] for r in sel) / n:.1f}% "
              f"of {n}, status ok {sum(r['status_ok'] for r in sel)}"
              + (f"; at {a.also_timestep:g} s "
                 f"{100 * sum(r['held_raw_fine'] * r['num'] for r in sel) / n:.1f}%"
                 if a.also_timestep else "")
              + (f"; with {a.also_collision} "
                 f"{100 * sum(r['held_raw_alt'] * r['num'] for r in sel) / n:.1f}%"
                 if a.also_collision else ""))


if __name__ == "__main__":
    main()
