"""The shape the optimizer gives a hand's mesh links: their bounding primitive (box,
capsule or sphere; the default) or a 32-plane polytope around their convex hull
(issues 4 and 5; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_hand_mesh.py \
        [--num 64] [--seeds 1] [--shapes bounding hull] [--pairs shadow:mustard ...]

Why it matters: MuJoCo collides the real mesh. The Menagerie Shadow's distal mesh links
end 2.9 mm (mean) off the object at ``grasp_qpos`` when optimized as their bounding
boxes (`experiments/failure_modes.py`, Shadow + cracker box), and most of its failures
lose the object during the squeeze. The hull is tighter (0.1-0.3 mm) but its SDF costs
more. For every pair, seed and shape: `SynthesisConfig` defaults otherwise, the CLI's
servo squeeze, C validation of every candidate; status ok, held raw, held among status
ok, synthesis time, diversity. Default pairs: the Menagerie Shadow and LEAP hands (mesh
fingertips) on five shared meshes. Writes experiments/results/ablation_hand_mesh.json.

Measured (64 candidates, seed 1; held raw bounding -> hull, status ok in brackets;
measured twice, when this script was written and again later, with the same numbers):

    Shadow  mustard 59.4 -> 76.6% (47 -> 54)   LEAP  mustard 73.4 -> 71.9% (48 -> 39)
            can     82.8 -> 89.1% (45 -> 52)         can     79.7 -> 75.0% (46 -> 25)
            random0 51.6 -> 57.8% (31 -> 38)         random0 43.8 -> 50.0% (29 -> 31)
            cracker 35.9 -> 34.4% (44 -> 49)         cracker 37.5 -> 43.8% (26 -> 21)
            mug     70.3 -> 75.0% (42 -> 55)         mug     79.7 -> 59.4% (40 -> 25)
            pooled  60.0 -> 66.6% (209 -> 248)       pooled  62.8 -> 60.0% (189 -> 141)

Synthesis per 64 candidates after compiling: Shadow 32-34 s -> 58-69 s, LEAP 69-73 s ->
94-100 s. `experiments/whatif_physics.py` puts the bounding boxes into physics instead
(Shadow + mustard: 38 -> 48 held of the same 64), which is the gain the hull recovers on
the Shadow; on LEAP the hull's contacts more often end > 2 mm off the object (status ok
189 -> 141). Those rows are from before the clearance filter on contact candidates
(`SynthesisConfig.contact_clearance`, now 0.02): with it, LEAP holds as many with the
hull as with boxes (64.7% of 320 both) and the Shadow 60.0 -> 65.0%
(`experiments/ablation_clearance.py`). Not the default: twice the synthesis time for a
pooled gain within noise.
"""

from __future__ import annotations

from _rows import ablation_main

if __name__ == "__main__":
    ablation_main("shape", "hand_mesh", ["bounding", "hull"], str,
                  pairs=[f"{h}:{o}" for h in ("shadow", "leap")
                         for o in ("mustard", "can", "random_000", "cracker", "mug")])
