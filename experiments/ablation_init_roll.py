"""Roll of the initial wrist poses: does turning the hand's grip axis across the object's
narrowest width raise the hold rate, and what does it cost in diversity? (issue 5; not a
test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_init_roll.py \
        [--num 64] [--seeds 1 2] [--rolls uniform width] [--pairs allegro:cracker ...]

`jaxgrasp.synthesis.initialize` aligns the hand's approach direction with a (jittered)
inward surface normal; the roll about it was uniform. With ``init_roll="width"`` the
hand's grip axis (`jaxgrasp.synthesis.grip_axis`: the in-plane direction that best
separates its contact slots into two opposed groups, thumb against fingers) is turned
onto the object's least-width direction across the approach (`least_width_across`),
either way round, jittered by +-``init_roll_jitter_deg``. For every pair, seed and
setting: synthesize with `SynthesisConfig` defaults otherwise, apply the CLI's servo
squeeze, validate on C MuJoCo; report status ok, held raw, held among status ok,
synthesis time and the diversity of the status-ok grasps (PCA1 explained-variance
ratio, joint-angle entropy). Prints a table and writes
experiments/results/ablation_init_roll.json.
"""

from __future__ import annotations

from _rows import ablation_main

if __name__ == "__main__":
    ablation_main("roll", "init_roll", ["uniform", "width"], str)
