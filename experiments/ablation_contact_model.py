"""The contact model the synthesis plans with: point contacts with friction (the default
for three or more contacts) or soft fingers (issue 5; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_contact_model.py \
        [--num 64] [--seeds 1] [--models point_friction soft_finger] [--pairs ...]

Why it matters: the validation protocol collides with condim 4, i.e. every contact
also resists torsion about its normal up to 0.02 m x its normal force, while the
metric plans point contacts, which cannot. `experiments/whatif_physics.py` found the
grasps lost by sliding under the test forces; planning with the torsion that physics
has might rank other grasps best. For every pair, seed and model: `SynthesisConfig`
defaults otherwise (``contact_model``; the soft-finger metric uses the protocol's
torsional coefficient), the CLI's servo squeeze, C validation of every candidate.
Writes experiments/results/ablation_contact_model.json.

Measured (64 candidates, seed 1; held raw point_friction -> soft_finger, status ok in
brackets):

    allegro mustard 79.7 -> 79.7% (56 -> 58)   allegro cracker 68.8 -> 54.7% (59 -> 57)
    shadow  mustard 64.1 -> 60.9% (45 -> 43)   shadow  cracker 32.8 -> 46.9% (44 -> 43)
    leap    mustard 79.7 -> 75.0% (36 -> 40)   pooled  65.0 -> 63.4% (240 -> 241)

No gain pooled; only the cracker-box rows move by more than one row's noise (+-7-9
points at 64 candidates), by 14 points, one each way. Diversity the same. Point
contacts stay the default for three or more contacts.
"""

from __future__ import annotations

from _rows import ablation_main

if __name__ == "__main__":
    ablation_main("model", "contact_model", ["point_friction", "soft_finger"], str,
                  pairs=["allegro:mustard", "shadow:mustard", "leap:mustard",
                         "allegro:cracker", "shadow:cracker"])
