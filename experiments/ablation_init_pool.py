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

import argparse
import os

from _rows import (HANDS, HERE, OBJECTS, OBJS, print_pooled, summary,
                   synthesize_and_validate, write_json)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--pools", type=float, nargs="*", default=[1.0, 2.0])
    ap.add_argument("--pairs", nargs="*", default=[
        "allegro:cracker", "shadow:cracker", "allegro:mustard", "shadow:mustard",
        "allegro:can", "shadow:can", "allegro:random_000"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_init_pool.json"))
    a = ap.parse_args()
    rows = []
    print(f"{'hand':8} {'object':11} {'seed':>4} {'pool':>5} {'ok':>4} {'held raw':>9} "
          f"{'held|ok':>8} {'synth s':>8}", flush=True)
    for pair in a.pairs:
        h, o = pair.split(":")
        for seed in a.seeds:
            for pool in a.pools:
                _, gs, t_syn = synthesize_and_validate(
                    HANDS[h], os.path.join(OBJECTS, OBJS[o]), a.num, seed, init_pool=pool)
                r = summary(gs, t_syn)
                r.update(hand=h, object=o, seed=seed, pool=pool, num=a.num)
                rows.append(r)
                print(f"{h:8} {o:11} {seed:4} {pool:5g} {r['status_ok']:4} "
                      f"{100 * r['held_raw']:8.1f}% {100 * r['held_ok']:7.1f}% "
                      f"{r['synth_s']:8.0f}", flush=True)
    print_pooled(rows, "pool")
    write_json(a.out, rows)


if __name__ == "__main__":
    main()
