"""Mesh objects as their convex hull or as a CoACD convex decomposition: what synthesis
optimizes against, and what physics collides (issue 5; not a test).

    pip install coacd   # or: pip install ".[coacd]"
    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_collision.py \
        [--num 64] [--seeds 1] [--collisions hull coacd] [--pairs allegro:mug ...]

DexGraspBench collides the object as a convex decomposition (CoACD pieces); MuJoCo
collides one mesh geom through its hull, which is jaxgrasp's default
(``SynthesisConfig.object_collision``, ``--collision``). For a non-convex object the two
differ: the hull fills the mug's handle, the torus's hole and the recesses of the
``random_*`` unions. For every hand/object pair, seed and arm: synthesize ``--num``
candidates against the arm's shape (`geometry.collision_object`: SDF and surface samples
of the union of the pieces), apply the CLI's servo squeeze in that scene and validate on
C MuJoCo with the same shape ("held raw"), then validate the same squeezed grasps once
more with the object as CoACD pieces ("held raw with coacd": the verdict of an
evaluator that collides the object as DexGraspBench does). Status ok, held among status
ok and synthesis time (with compilation and, the first time, the decomposition) as in
the other ablations. The default pairs are the shared meshes that are not convex.
Prints a table and writes experiments/results/ablation_object_collision.json.

Measured (64 candidates, seed 1, defaults otherwise, 2 cores): held raw, status ok in
brackets. "hull" is jaxgrasp's default, so its rows are those of
``held_raw_table.py --also-collision coacd`` (identical settings; runs repeat exactly on
one machine, and the coacd arm's Allegro mug row matched a ``jaxgrasp synthesize
--collision coacd`` run grasp for grasp).

| row | hull, hull physics | hull, judged with CoACD pieces | coacd (its own physics) |
|---|---|---|---|
| Allegro mug | 82.8% (58) | 78.1% | 45.3% (30) |
| Allegro torus | 82.8% (60) | 59.4% | 62.5% (54) |
| Allegro duck | 93.8% (63) | 89.1% | 76.6% (61) |
| Allegro random_000 | 57.8% (56) | 43.8% | 54.7% (46) |
| Allegro mustard | 81.2% (60) | 76.6% | 76.6% (53) |
| **Allegro pooled** | 79.7% | **69.4%** | 63.1% |
| Shadow mug | 67.2% (47) | 70.3% | 14.1% (15) |
| Shadow torus | 43.8% (37) | 34.4% | 42.2% (32) |
| Shadow duck | 82.8% (47) | 75.0% | 62.5% (40) |
| Shadow random_000 | 53.1% (33) | 48.4% | 57.8% (45) |
| Shadow mustard | 60.9% (49) | 62.5% | 53.1% (40) |
| **Shadow pooled** | 61.6% | **58.1%** | 45.9% |

Under DexGraspBench's collision the hull-optimized grasps hold more than the ones
optimized against the pieces (the optimizer reaches status ok less often on the concave
union: the mug 58 -> 30 and 47 -> 15), so the hull stays the default; the hull's own
verdicts overstate them on these meshes by 10.3 (Allegro) and 3.5 (Shadow) points.
CoACD itself took 5-8 s per mesh here (cached by content afterwards); the coacd rows'
synthesis times (39-167 s per 64 after compiling) were measured while other jobs ran
and are not compared with the hull's.
"""

from __future__ import annotations

import argparse
import os

from _rows import HERE, run_grid

PAIRS = [f"{h}:{o}" for h in ("allegro", "shadow")
         for o in ("mug", "torus", "duck", "random_000", "mustard")]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--collisions", nargs="*", default=["hull", "coacd"], dest="arms")
    ap.add_argument("--pairs", nargs="*", default=PAIRS)
    ap.add_argument("--out", default=os.path.join(HERE, "results",
                                                  "ablation_object_collision.json"))
    a = ap.parse_args()
    run_grid(a.pairs, a.seeds, "collision", a.arms, a.num,
             lambda v: dict(object_collision=v), a.out, also_collision="coacd")


if __name__ == "__main__":
    main()
