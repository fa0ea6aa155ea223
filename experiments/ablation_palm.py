"""A contact on the palm: do power grasps that press the object against the palm hold
more often in physics? (issue 5; not a test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_palm.py \
        [--num 64] [--seeds 1] [--pairs allegro:mustard shadow:mustard allegro:can ...]

Failed status-ok grasps mostly let the object turn about its centre of mass under the
protocol's 1 N push (stop 21's diagnosis); a palm contact gives the hand a support that
no servo can give way on. For every hand/object pair and seed: synthesize ``--num``
candidates with `SynthesisConfig` defaults and with ``palm_contact=True`` (one more
contact slot among the palm's inner-face candidates), apply the CLI's servo squeeze,
validate on C MuJoCo, and report status ok, held raw (all candidates), held among status
ok, median links in contact at the grasp and synthesis time (with compilation). Prints
a table and writes experiments/results/ablation_palm.json.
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
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))
HANDS = {"allegro": "menagerie:wonik_allegro/right_hand",
         "shadow": "menagerie:shadow_hand/right_hand",
         "leap": "menagerie:leap_hand/right_hand"}
OBJS = {"mustard": "ycb_006_mustard_bottle.obj", "can": "ycb_005_tomato_soup_can.obj",
        "random_000": "pb_random_000.obj", "cracker": "ycb_003_cracker_box.obj",
        "mug": "pb_mug.obj", "duck": "pb_duck.obj", "sphere": "pb_sphere_6cm.obj"}


def run(hand: str, obj_path: str, num: int, seed: int, palm: bool, **overrides) -> dict:
    """Synthesize, servo-squeeze and validate one row; ``overrides``: more
    `SynthesisConfig` fields (experiments/ablation_init_pool.py uses this)."""
    from jaxgrasp import geometry, io, validate
    from jaxgrasp.synthesis import SynthesisConfig, synthesize

    cfg = SynthesisConfig(num=num, seed=seed, batch_size=min(num, 128), palm_contact=palm,
                          **overrides)
    obj = geometry.load_object(obj_path, allow_open=True)
    t0 = time.perf_counter()
    r = synthesize(hand, obj, cfg, progress=False)
    t_syn = time.perf_counter() - t0
    extras = {k: v for k, v in r.items() if isinstance(v, np.ndarray) and v.shape[:1] == (num,)
              and k not in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")}
    gs = io.GraspSet(hand=hand, joint_names=r["problem"].hand.joint_names, obj_path=obj_path,
                     obj_scale=1.0, obj_pose=[0, 0, 0, 1, 0, 0, 0],
                     pregrasp_qpos=r["pregrasp_qpos"], grasp_qpos=r["grasp_qpos"],
                     squeeze_qpos=r["squeeze_qpos"], extras=extras,
                     meta={"settings": r["info"]["config"]})
    gs = validate.validate_grasps(validate.servo_squeeze(gs), backend="mujoco", progress=False)
    ok = np.asarray(gs.extras["status"]) == 0
    held = np.asarray(gs.extras["valid/success"], bool)
    return dict(status_ok=int(ok.sum()), held_raw=float(held.mean()),
                held_ok=float(held[ok].mean()) if ok.any() else float("nan"),
                links=float(np.median(gs.extras["valid/contact_links"])),
                synth_s=t_syn)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--pairs", nargs="*", default=["allegro:mustard", "shadow:mustard",
                                                   "allegro:can", "shadow:can",
                                                   "allegro:random_000"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_palm.json"))
    a = ap.parse_args()
    rows = []
    print(f"{'hand':8} {'object':11} {'seed':>4} {'palm':>5} {'ok':>4} {'held raw':>9} "
          f"{'held|ok':>8} {'links':>5} {'synth s':>8}", flush=True)
    for pair in a.pairs:
        h, o = pair.split(":")
        for seed in a.seeds:
            for palm in (False, True):
                r = run(HANDS[h], os.path.join(OBJECTS, OBJS[o]), a.num, seed, palm)
                r.update(hand=h, object=o, seed=seed, palm=palm, num=a.num)
                rows.append(r)
                print(f"{h:8} {o:11} {seed:4} {str(palm):>5} {r['status_ok']:4} "
                      f"{100 * r['held_raw']:8.1f}% {100 * r['held_ok']:7.1f}% "
                      f"{r['links']:5.0f} {r['synth_s']:8.0f}", flush=True)
    for palm in (False, True):
        sel = [r for r in rows if r["palm"] == palm]
        n = sum(r["num"] for r in sel)
        held = sum(r["held_raw"] * r["num"] for r in sel) / n
        print(f"pooled palm={palm}: status ok {sum(r['status_ok'] for r in sel)} of {n}, "
              f"held raw {100 * held:.1f}%")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(rows, f, indent=1)
    os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
