"""Paired ablation of `SynthesisConfig.polish_nearest_contacts` (issue 4).

Runs synthesis twice per (hand, object) with the same seed, the polish moving each
contact to its finger's candidate nearest the surface or keeping the search's
assignment, validates every candidate in C MuJoCo (the DexGraspBench protocol) and
reports how many pass the analytic checks (status ok: exact force closure, penetration
< 1 mm, contact distance < 2 mm) and how many hold in physics.

    python experiments/ablation_polish_contacts.py [--num 64] [--hands allegro shadow]
        [--objects ycb_005_tomato_soup_can ycb_006_mustard_bottle]

Prints a table and writes experiments/results/ablation_polish_contacts.json. The two
arms start from identical candidates; the difference in "ok" is the effect, the
difference in "held" is within noise at n = 64 (binomial s.e. ~6 points).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OBJECTS = os.path.join(HERE, "..", "..", "shared", "objects")
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):  # the local Menagerie copy (no download)
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))
HANDS = {"allegro": "menagerie:wonik_allegro/right_hand",
         "shadow": "menagerie:shadow_hand/right_hand"}


def run(hand: str, obj_name: str, num: int, nearest: bool, seed: int) -> dict:
    from jaxgrasp import geometry, io, validate
    from jaxgrasp.synthesis import SynthesisConfig, synthesize

    path = os.path.abspath(os.path.join(OBJECTS, obj_name + ".obj"))
    obj = geometry.load_object(path)
    cfg = SynthesisConfig(num=num, batch_size=num, seed=seed,
                          polish_nearest_contacts=nearest)
    t0 = time.perf_counter()
    res = synthesize(HANDS.get(hand, hand), obj, cfg, progress=False)
    t_syn = time.perf_counter() - t0
    h = res["problem"].hand
    gs = io.GraspSet(hand=HANDS.get(hand, hand), joint_names=h.joint_names, obj_path=path,
                     obj_scale=1.0, obj_pose=[0, 0, 0, 1, 0, 0, 0],
                     pregrasp_qpos=res["pregrasp_qpos"], grasp_qpos=res["grasp_qpos"],
                     squeeze_qpos=res["squeeze_qpos"])
    v = validate.validate_grasps(gs, backend="mujoco")
    held = v.extras["valid/success"].astype(bool)
    ok = res["status"] == 0
    return dict(hand=hand, object=obj_name, nearest=nearest, num=num, seed=seed,
                ok=int(ok.sum()), held=int(held.sum()), held_and_ok=int((held & ok).sum()),
                contact_far=int((res["status"] == 3).sum()),
                median_contact_distance_mm=float(1e3 * np.median(res["max_contact_distance"])),
                median_penetration_mm=float(1e3 * np.median(res["max_penetration"])),
                synthesis_s=t_syn)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hands", nargs="+", default=["allegro", "shadow"])
    ap.add_argument("--objects", nargs="+",
                    default=["ycb_005_tomato_soup_can", "ycb_006_mustard_bottle"])
    ap.add_argument("--out", default=os.path.join(HERE, "results",
                                                  "ablation_polish_contacts.json"))
    a = ap.parse_args()
    rows = []
    for hand in a.hands:
        for obj in a.objects:
            for nearest in (False, True):
                r = run(hand, obj, a.num, nearest, a.seed)
                rows.append(r)
                print(f"{hand} {obj} nearest={nearest}: ok {r['ok']}/{r['num']}, "
                      f"held {r['held']}/{r['num']}", flush=True)
    head = (f"{'hand':8s} {'object':26s} {'polish contacts':>16s} {'ok':>4s} {'far':>4s} "
            f"{'held':>5s} {'held&ok':>8s} {'dist mm':>8s} {'pen mm':>7s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['hand']:8s} {r['object']:26s} "
                     f"{'nearest' if r['nearest'] else 'as searched':>16s} {r['ok']:4d} "
                     f"{r['contact_far']:4d} {r['held']:5d} {r['held_and_ok']:8d} "
                     f"{r['median_contact_distance_mm']:8.2f} {r['median_penetration_mm']:7.2f}")
    table = "\n".join(lines)
    print()
    print(table)
    print(f"(n = {a.num} candidates each; far: status contact_far; dist, pen: medians)")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(dict(rows=rows, table=table, args=vars(a)), f, indent=1)
    os.replace(tmp, a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
