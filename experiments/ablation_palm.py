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

from _rows import HERE, run_grid


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--pairs", nargs="*", default=["allegro:mustard", "shadow:mustard",
                                                   "allegro:can", "shadow:can",
                                                   "allegro:random_000"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_palm.json"))
    a = ap.parse_args()
    run_grid(a.pairs, a.seeds, "palm", (False, True), a.num,
             lambda palm: dict(palm_contact=palm), a.out)

if __name__ == "__main__":
    main()
