"""Smoke run of the main command on MuJoCo Menagerie hands and grippers beyond the
four in ../shared (not a test): does ``jaxgrasp synthesize`` load each one, synthesize,
squeeze and validate, and how many grasps hold?

    python experiments/menagerie_hands.py [--num 16] [--object PATH] [--hands R/E ...]

Each hand is loaded through the ``mujoco-menagerie`` package, which downloads it (or
reads ``MENAGERIE_ROOT``). Every hand runs in its own ``jaxgrasp synthesize`` process
(``--keep-all``, seed 1, the default object is the YCB soup can from ../shared/objects);
the table gives its summary rows, or the error it stopped with. Prints the table and
writes experiments/results/menagerie_hands.json.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.normpath(os.path.join(HERE, "..", "..", "shared"))
HANDS = [
    "shadow_dexee/shadow_dexee",  # mujoco.pid plugin servos
    "sharpa_wave/right_hand",  # 22 joint servos
    "tetheria_aero_hand_open/right_hand",  # spatial tendons against spring tendons
    "robotiq_2f85_v4/2f85",  # four-bar linkage, 0..255 control
    "franka_emika_panda/hand",  # two slides, a tendon and an equality
    "umi_gripper/umi_gripper",  # servoed floating base, spring-centred fingers
    "ufactory_xarm7/hand",
]
ROWS = ("candidates", "all of the above (status ok)", "hold in physics (mujoco)")


def run(hand: str, obj: str, num: int, tmp: str) -> dict:
    out = os.path.join(tmp, hand.replace("/", "_") + ".npz")
    cmd = [sys.executable, "-m", "jaxgrasp.cli", "synthesize", "--hand", f"menagerie:{hand}",
           "--object", obj, "--num", str(num), "--seed", "1", "--keep-all", "--quiet",
           "--out", out, "--picture", os.path.join(tmp, "x.png")]
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True)
    row = {"hand": hand, "rc": p.returncode, "seconds": round(time.time() - t0, 1)}
    for name in ROWS:
        m = re.search(rf"^{re.escape(name)}\s+(\d+)", p.stdout, re.M)
        row[name] = int(m.group(1)) if m else None
    if p.returncode:
        lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
        row["error"] = lines[-1] if lines else "(no message)"
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=16)
    ap.add_argument("--object", default=os.path.join(SHARED, "objects",
                                                     "ycb_005_tomato_soup_can.obj"))
    ap.add_argument("--hands", nargs="*", default=HANDS)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "menagerie_hands.json"))
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for h in a.hands:
            rows.append(run(h, a.object, a.num, tmp))
            r = rows[-1]
            print(f"{h:36} rc {r['rc']}  ok {r[ROWS[1]]}  held {r[ROWS[2]]} of "
                  f"{r[ROWS[0]]}  {r['seconds']:.0f} s  {r.get('error', '')}", flush=True)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out + ".tmp", "w") as f:
        json.dump({"rows": rows, "argv": sys.argv[1:],
                   "menagerie_root": os.environ.get("MENAGERIE_ROOT")}, f, indent=1)
    os.replace(a.out + ".tmp", a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
