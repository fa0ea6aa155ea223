"""Contact candidates that an object can reach: the clearance filter (issues 4 and 5;
not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_clearance.py \
        [--num 64] [--seeds 1] [--arms bounding:0 hull:0.01 ...] [--pairs leap:can ...]

Each arm is ``hand_mesh:contact_clearance`` (`SynthesisConfig` fields). With a
clearance r > 0 a candidate is kept only where a sphere of radius r touching it from
outside stays clear of the rest of its link (by 0.5 mm): a convex object of that
curvature can touch the point without first running into a neighbouring primitive.
For every pair, seed and arm: `SynthesisConfig` defaults otherwise, the CLI's servo
squeeze, C validation of every candidate. Writes
experiments/results/ablation_clearance.json.

Measured (64 candidates, seed 1; held raw, status ok in brackets; ``--pairs`` and
``--arms`` as in the columns, bnd = bounding):

    held raw % (ok)      bounding:0    bnd:0.02      hull:0   hull:0.01   hull:0.02
    LEAP    mustard       76.6 (43)   75.0 (52)                           79.7 (34)
            can           78.1 (44)   81.2 (53)   73.4 (28)   85.9 (42)   85.9 (46)
            random_000    45.3 (32)   50.0 (46)                           48.4 (43)
            cracker       42.2 (23)   39.1 (44)                           40.6 (38)
            mug           70.3 (44)   78.1 (49)   57.8 (24)   65.6 (38)   68.8 (42)
            pooled       62.5 (186)  64.7 (244)                          64.7 (203)
    Allegro mustard       75.0 (60)   81.2 (60)
            can           84.4 (56)   93.8 (59)
            random_000    65.6 (54)   57.8 (56)
            cracker       65.6 (57)   68.8 (59)
            mug           87.5 (59)   82.8 (58)
            pooled       75.6 (286)  76.9 (292)
    Shadow  mustard       62.5 (50)   60.9 (49)                           75.0 (54)
            can           82.8 (45)   85.9 (51)                           85.9 (50)
            random_000    46.9 (30)   53.1 (33)                           56.2 (42)
            cracker       45.3 (44)   32.8 (41)                           35.9 (48)
            mug           65.6 (46)   67.2 (47)                           71.9 (49)
            pooled       60.6 (215)  60.0 (221)                          65.0 (243)

The filter is what turns LEAP's status-ok grasps back on (hull on the can and the mug:
52 -> 88 of 128; bounding, five meshes: 186 -> 244 of 320); held raw moves within the
+-7-9 points per row that such runs scatter (the Shadow loses only 2 of 120 candidates,
so its rows change by the optimization's chaos alone). Synthesis per 64 after compiling:
Allegro 15-25 s either way, LEAP bounding 61-82 s, hull 100-116 s, Shadow bounding
25-48 s, hull 44-64 s. 0.02 is the default (`SynthesisConfig.contact_clearance`); the
hull stays opt-in.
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
    ap.add_argument("--out",
                    default=os.path.join(HERE, "results", "ablation_clearance.json"))
    a = ap.parse_args()
    run_grid(a.pairs, a.seeds, "arm", a.arms, a.num, _arm, a.out)
