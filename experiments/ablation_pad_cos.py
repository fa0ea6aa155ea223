"""Width of the finger-pad cone of the contact candidates: do candidates that reach
round the sides of the medial and distal links turn more candidates status ok and hold
more grasps? (issues 4 and 5; not a test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_pad_cos.py \
        [--num 64] [--seeds 1] [--pads 0.5 0.2] [--pairs allegro:mustard ...]

`jaxgrasp.collision.contact_candidates` puts a link's surface point on the pad where
its outward normal is within arccos(``pad_cos``) of the direction the closing motion
moves it (0.5: 60 degrees; 0.2: 78 degrees), then thins the pad to 12 points per link.
Why it matters: the Shadow and LEAP grasps that end "contact far" mostly touch the
object with a link's edge or side while the nearest pad candidate is 2-5 mm off, so
`nearest_contacts` cannot move the contact to where the link touches. For every pair,
seed and cone: `SynthesisConfig` defaults otherwise, the CLI's servo squeeze, C
validation of every candidate; status ok, held raw, held among status ok, synthesis
time, diversity. Default pairs: the Menagerie Allegro and Shadow hands on the 11 shared
meshes (issue 5's table). Writes experiments/results/ablation_pad_cos.json.
"""

from __future__ import annotations

from _rows import OBJS, ablation_main

if __name__ == "__main__":
    ablation_main("pad", "pad_cos", [0.5, 0.2], float,
                  pairs=[f"{h}:{o}" for h in ("allegro", "shadow") for o in OBJS])
