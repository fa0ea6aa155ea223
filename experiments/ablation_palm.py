"""A contact on the palm: do power grasps that press the object against the palm hold
more often in physics? (issue 5; not a test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_palm.py \
        [--num 64] [--seeds 1] [--pairs allegro:mustard shadow:mustard allegro:can ...]

Failed status-ok grasps mostly let the object turn about its centre of mass under the
protocol's 1 N push (stop 21's diagnosis); a palm contact gives the hand a support that
no servo can give way on. For every hand/object pair and seed: synthesize ``--num``
candidates with `SynthesisConfig` defaults and with ``palm_contact=True`` (one more
contact slot among the palm's inner-face candidates), apply the CLI's servo squeeze,
validate on C MuJoCo, and report status ok, held raw (all candidates), held among status
ok, median links in contact at the grasp and synthesis time (with compilation). Prints
a table and writes experiments/results/ablation_palm.json.
"""

from __future__ import annotations

import argparse
import os

from _rows import (HANDS, HERE, OBJECTS, OBJS, print_pooled, summary,
                   synthesize_and_validate, write_json)


def run(hand: str, obj_path: str, num: int, seed: int, palm: bool, **overrides) -> dict:
    _, gs, t_syn = synthesize_and_validate(hand, obj_path, num, seed, palm_contact=palm,
                                           **overrides)
    return summary(gs, t_syn)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--pairs", nargs="*", default=["allegro:mustard", "shadow:mustard",
                                                   "allegro:can", "shadow:can",
                                                   "allegro:random_000"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_palm.json"))
    a = ap.parse_args()
    rows = []
    print(f"{'hand':8} {'object':11} {'seed':>4} {'palm':>5} {'ok':>4} {'held raw':>9} "
          f"{'held|ok':>8} {'links':>5} {'synth s':>8}", flush=True)
    for pair in a.pairs:
        h, o = pair.split(":")
        for seed in a.seeds:
            for palm in (False, True):
                r = run(HANDS[h], os.path.join(OBJECTS, OBJS[o]), a.num, seed, palm)
                r.update(hand=h, object=o, seed=seed, palm=palm, num=a.num)
                rows.append(r)
                print(f"{h:8} {o:11} {seed:4} {str(palm):>5} {r['status_ok']:4} "
                      f"{100 * r['held_raw']:8.1f}% {100 * r['held_ok']:7.1f}% "
                      f"{r['links']:5.0f} {r['synth_s']:8.0f}", flush=True)
    print_pooled(rows, "palm")
    write_json(a.out, rows)


if __name__ == "__main__":
    main()
