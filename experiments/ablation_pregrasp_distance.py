"""How far the pre-grasp opens the fingers (``pregrasp_distance``, issue 5; not a test).

The protocol drives pre-grasp -> grasp in 0.4 s whatever the distance, so the opening
sets how fast the position servos chase their targets, and a servo lags a moving target
by about its speed times its time constant: the contact links end the approach short
of the object (2.5-4 mm at 1.5 cm, `jaxgrasp.validate._servo`) and reach it one after
the other during the squeeze. The optimized grasps do not depend on this setting (the
pre-grasp is computed after the optimization), so the arms compare the same grasps.

    MENAGERIE_ROOT=../shared/menagerie python \
        experiments/ablation_pregrasp_distance.py [--num 64] [--seeds 1] \
        [--distances 0.015 0.0075 0.004] [--pairs shadow:mustard ...]

Writes experiments/results/ablation_pregrasp_distance.json.

Measured (64 candidates, seed 1, same grasps in every arm), held raw at 15 / 7.5 / 4 mm:
Menagerie Shadow + mustard bottle 59.4 / 59.4 / 57.8%, Allegro + mustard bottle 84.4 /
81.2 / 79.7%. A slower approach does not hold more, so servo lag is not why the links
reach the object one after the other; the default stays 15 mm.
"""

from __future__ import annotations

from _rows import ablation_main

if __name__ == "__main__":
    ablation_main("distance", "pregrasp_distance", [0.015, 0.0075, 0.004], float,
                  pairs=["shadow:mustard", "allegro:mustard", "shadow:cracker",
                         "leap:mustard"])
