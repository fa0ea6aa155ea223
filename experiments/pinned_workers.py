"""Would two single-core synthesis processes beat one process on two cores? (not a test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/pinned_workers.py [--num 128]

XLA's CPU backend splits each large loop across the machine's threads; on a small VM that
split can cost more than it gains at mid sizes (experiments/xla_cpu_facts.py). This
measures the alternative a user could run today: the same synthesis work (``--num``
Allegro candidates on the soup can, chunks of ``--num / 2``) either in one process on all
cores, or as two processes pinned with ``taskset`` to one core each, each doing one
chunk. The persistent compilation cache is warmed first, so compile time is excluded in
both. Prints a table and writes experiments/results/pinned_workers.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
OBJ = os.path.join(HERE, "..", "..", "shared", "objects", "ycb_005_tomato_soup_can.obj")
HAND = "menagerie:wonik_allegro/right_hand"


def child(num: int, batch: int, seed: int, steps: int) -> None:
    from jaxgrasp.synthesis import SynthesisConfig, synthesize

    cfg = SynthesisConfig(num=num, batch_size=batch, steps=steps, seed=seed)
    t0 = time.perf_counter()
    r = synthesize(HAND, OBJ, cfg, progress=False)
    print(json.dumps(dict(seconds=time.perf_counter() - t0,
                          ok=int((r["status"] == 0).sum()), n=int(len(r["status"])))))


def _run(args: list[str], pin: str | None = None) -> subprocess.Popen:
    cmd = [sys.executable, __file__, "--child", *args]
    if pin is not None:
        cmd = ["taskset", "-c", pin, *cmd]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)


def _result(p: subprocess.Popen) -> dict:
    out, _ = p.communicate()
    if p.returncode:
        raise RuntimeError(f"child failed ({p.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=128)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(*map(int, a.child))
        return
    if not shutil.which("taskset") or (os.cpu_count() or 1) < 2:
        sys.exit("needs taskset and at least 2 cores")
    half = a.num // 2
    # Warm the compilation cache for the chunk shape (both layouts compile the same shape).
    _result(_run([str(half), str(half), "99", str(a.steps)]))
    t0 = time.perf_counter()
    one = _result(_run([str(2 * half), str(half), "0", str(a.steps)]))
    wall_one = time.perf_counter() - t0
    t0 = time.perf_counter()
    procs = [_run([str(half), str(half), str(k), str(a.steps)], pin=str(k)) for k in (0, 1)]
    two = [_result(p) for p in procs]
    wall_two = time.perf_counter() - t0
    rows = [
        dict(layout="1 process, all cores", candidates=one["n"], wall_s=wall_one,
             ok=one["ok"], candidates_per_min=60 * one["n"] / wall_one),
        dict(layout="2 processes, 1 core each", candidates=sum(r["n"] for r in two),
             wall_s=wall_two, ok=sum(r["ok"] for r in two),
             candidates_per_min=60 * sum(r["n"] for r in two) / wall_two),
    ]
    print(f"{'layout':<28}{'candidates':>11}{'wall s':>9}{'ok':>6}{'cand/min':>10}")
    for r in rows:
        print(f"{r['layout']:<28}{r['candidates']:>11}{r['wall_s']:>9.1f}{r['ok']:>6}"
              f"{r['candidates_per_min']:>10.1f}")
    ratio = rows[1]["candidates_per_min"] / rows[0]["candidates_per_min"]
    print(f"two pinned processes / one process: {ratio:.2f}x")
    out = os.path.join(HERE, "results", "pinned_workers.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(dict(rows=rows, ratio=ratio, steps=a.steps, load_avg=os.getloadavg()),
                  f, indent=2)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
