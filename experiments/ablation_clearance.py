"""Contact candidates that an object can reach: the clearance filter (issues 4 and 5;
not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_clearance.py \
        [--num 64] [--seeds 1] [--arms bounding:0 hull:0 hull:0.01] [--pairs leap:can ...]

Each arm is ``hand_mesh:contact_clearance`` (`SynthesisConfig` fields). With a
clearance r > 0 a candidate is kept only where a sphere of radius r touching it from
outside stays clear of the rest of its link (by 0.5 mm): a convex object of that
curvature can touch the point without first running into a neighbouring primitive.
For every pair, seed and arm: `SynthesisConfig` defaults otherwise, the CLI's servo
squeeze, C validation of every candidate. Writes
experiments/results/ablation_clearance.json.
"""

from __future__ import annotations

import argparse
import os

from _rows import HERE, run_grid


def _arm(v: str) -> dict:
    mesh, r = v.split(":")
    return {"hand_mesh": mesh, "contact_clearance": float(r)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--arms", nargs="*", default=["bounding:0", "hull:0", "hull:0.01"])
    ap.add_argument("--pairs", nargs="*", default=["leap:can", "leap:mug"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_clearance.json"))
    a = ap.parse_args()
    run_grid(a.pairs, a.seeds, "arm", a.arms, a.num, _arm, a.out)
