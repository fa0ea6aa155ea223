"""Schedule length: search steps + polish steps, held raw and status-ok grasps per
synthesis second (issues 4 and 5; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_schedule.py \
        [--num 64] [--seeds 1] [--schedules 300+300 300+150 200+150 150+150] \
        [--pairs allegro:cracker ...]

Each arm ``S+P`` sets `SynthesisConfig.steps` = S and ``polish_steps`` = P (defaults
otherwise); every row is synthesized, squeezed by the CLI's servo squeeze and validated
on C MuJoCo (`_rows.run_grid`). Issue 4 counts status-ok grasps per minute, issue 5 the
held share of the raw candidates: a shorter schedule buys the first only if it keeps
the second. Prints a table and writes experiments/results/ablation_schedule.json.

Measured with 6 mm penetration cores (the default then; 64 candidates on each of the 11
shared meshes, seed 1; the 300+300 rows of
Shadow and LEAP are the README's held-raw table, same settings; synthesis seconds of
the Allegro arms, run alone, without the first row's compilation):

    hand     schedule  status ok  held raw  synth s (10 rows)  status ok / min
    allegro  300+300   646 / 704   80.8%     177                198
    allegro  300+150   614         82.1%     139                241
    allegro  250+100   582         80.1%
    allegro  200+150   621         81.4%     113                297
    allegro  200+100   580         80.3%
    allegro  150+150   601         76.7%      90                359
    shadow   300+300   470         59.8%
    shadow   300+150   382         58.5%
    shadow   200+150   392         54.1%
    leap     300+300   535         67.9%
    leap     200+150   409         66.1%

The Allegro would keep its hold rate at 200+150 and make 1.5x the status-ok grasps per
minute; the Shadow and LEAP hands lose 19-24% of their status-ok grasps with half the
polish (their contacts are still being pulled onto the surface), and the Shadow 5.7
points of held raw with 2/3 of the search. The default stays 300+300 for every hand.
"""

from __future__ import annotations

import argparse
import os

from _rows import HERE, OBJS, run_grid


def schedule(arm: str) -> dict:
    s, p = arm.split("+")
    return {"steps": int(s), "polish_steps": int(p)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--schedules", nargs="*",
                    default=["300+300", "300+150", "200+150", "150+150"])
    ap.add_argument("--pairs", nargs="*", default=[f"allegro:{o}" for o in OBJS])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_schedule.json"))
    a = ap.parse_args()
    rows = run_grid(a.pairs, a.seeds, "sched", a.schedules, a.num, schedule, a.out)
    for arm in a.schedules:
        sel = [r for r in rows if r["sched"] == arm]
        ok = sum(r["status_ok"] for r in sel)
        t = sum(r["synth_s"] for r in sel)
        print(f"{arm}: status ok {ok} in {t:.0f} s of synthesis (with compilation): "
              f"{60 * ok / t:.1f} per minute")
