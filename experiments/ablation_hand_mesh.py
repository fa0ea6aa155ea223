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
"""

from __future__ import annotations

from _rows import ablation_main

if __name__ == "__main__":
    ablation_main("shape", "hand_mesh", ["bounding", "hull"], str,
                  pairs=[f"{h}:{o}" for h in ("shadow", "leap")
                         for o in ("mustard", "can", "random_000", "cracker", "mug")])
