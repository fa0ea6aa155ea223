"""Approaches across the object's thin side: does weighting the initial wrist poses by
the width the hand must close over raise the hold rate? (issue 5; not a test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_init_pool.py \
        [--num 64] [--seeds 1 2] [--pools 1 2] [--pairs allegro:cracker shadow:cracker ...]

`jaxgrasp.synthesis.initialize` draws ``init_pool`` x num surface samples and keeps num,
each weighted exp(-w / init_width_scale), w the object's least width across the
approach (`jaxgrasp.synthesis.least_width_across`); ``init_pool=1`` keeps every sample
(uniform on the surface). On the cracker box, Allegro grasps that approached a broad
face (closing over its 16 cm side) held 17% against 39-50% from the narrow sides (64
candidates, seed 1). For every pair, seed and pool: synthesize with `SynthesisConfig`
defaults otherwise, apply the CLI's servo squeeze, validate on C MuJoCo; report status
ok, held raw, held among status ok and synthesis time. Prints a table and writes
experiments/results/ablation_init_pool.json.
"""

from __future__ import annotations

from _rows import ablation_main

if __name__ == "__main__":
    ablation_main("pool", "init_pool", [1.0, 2.0], float)
