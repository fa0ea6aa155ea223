"""Synthesis for many objects in one process: per-object time, compiled programs, memory
mappings and resident memory, with the objects' metadata stripped at the jit boundary
(`jaxgrasp.geometry.ObjectModel.jit_view`, the library's behaviour) against the same run
with it kept (the behaviour before: every object compiled its own programs). Not a test.

    MENAGERIE_ROOT=../shared/menagerie python experiments/many_objects.py \
        [--hand menagerie:wonik_allegro/right_hand] [--num 16] [--objects 4] \
        [--arms shared per_object]

Each arm runs in its own subprocess (so neither inherits the other's compiled programs
or mappings), with JAX's persistent compilation cache off. Per object it records the
seconds of `jaxgrasp.synthesis.synthesize`, the number of `_run_block` programs
compiled so far, the process's memory mappings (``/proc/self/maps`` lines; Linux
refuses new ones past ``vm.max_map_count``, 65,530 by default, which is where a long
per-object run died inside LLVM) and its resident memory. Prints a table and the
per_object/shared ratio of the time after the first object, and writes
experiments/results/many_objects.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from _rows import OBJECTS, OBJS, write_json  # noqa: E402  (sets MENAGERIE_ROOT)


def _maps() -> int:
    with open("/proc/self/maps") as f:
        return sum(1 for _ in f)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def run_arm(arm: str, hand: str, objects: list[str], num: int) -> list[dict]:
    """One process's worth: synthesize for every object in turn (called in a child)."""
    from jaxgrasp import geometry, synthesis

    if arm == "per_object":  # the peer: objects enter jax.jit with all their metadata
        geometry.ObjectModel.jit_view = lambda self: self
    config = synthesis.SynthesisConfig(num=num, batch_size=num, seed=1)
    rows = []
    for name in objects:
        obj = geometry.load_object(os.path.join(OBJECTS, OBJS[name]))
        t = time.perf_counter()
        res = synthesis.synthesize(hand, obj, config, progress=False)
        rows.append({"arm": arm, "object": name, "seconds": time.perf_counter() - t,
                     "programs": synthesis._run_block._cache_size(), "maps": _maps(),
                     "rss_mb": _rss_mb(), "status_ok": int((res["status"] == 0).sum())})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hand", default="menagerie:wonik_allegro/right_hand")
    ap.add_argument("--num", type=int, default=16)
    ap.add_argument("--objects", type=int, default=4, help="how many of the shared meshes")
    ap.add_argument("--arms", nargs="+", default=["shared", "per_object"],
                    choices=["shared", "per_object"])
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "many_objects.json"))
    a = ap.parse_args()
    objects = list(OBJS)[: a.objects]
    if a.child:
        run_arm(a.child, a.hand, objects, a.num)
        return 0
    env = dict(os.environ, JAXGRASP_NO_COMPILE_CACHE="1")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    rows = []
    for arm in a.arms:
        print(f"{arm}: {a.hand}, {len(objects)} objects x {a.num} candidates", flush=True)
        out = subprocess.run([sys.executable, __file__, "--child", arm, "--hand", a.hand,
                              "--num", str(a.num), "--objects", str(a.objects)],
                             env=env, capture_output=True, text=True)
        if out.returncode != 0:
            print(out.stderr[-3000:], file=sys.stderr)
            return out.returncode
        rows += [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    print(f"\n{'arm':11} {'object':12} {'seconds':>8} {'programs':>9} {'maps':>7} "
          f"{'RSS MB':>7} {'ok':>4}")
    for r in rows:
        print(f"{r['arm']:11} {r['object']:12} {r['seconds']:8.1f} {r['programs']:9d} "
              f"{r['maps']:7d} {r['rss_mb']:7.0f} {r['status_ok']:4d}")
    later = {arm: sum(r["seconds"] for r in rows if r["arm"] == arm and r["object"] != objects[0])
             for arm in a.arms}
    summary = {}
    if len(a.arms) == 2 and later["shared"] > 0:
        summary["later_objects_seconds"] = later
        summary["ratio_per_object_over_shared"] = later["per_object"] / later["shared"]
        maps = {arm: [r["maps"] for r in rows if r["arm"] == arm] for arm in a.arms}
        summary["maps_growth_per_object"] = {
            arm: (m[-1] - m[0]) / max(len(m) - 1, 1) for arm, m in maps.items()}
        print(f"\nobjects after the first: per_object {later['per_object']:.0f} s, shared "
              f"{later['shared']:.0f} s ({summary['ratio_per_object_over_shared']:.1f}x); "
              "memory mappings per object: "
              + ", ".join(f"{k} {v:+.0f}" for k, v in summary["maps_growth_per_object"].items()))
    write_json(a.out, {"hand": a.hand, "num": a.num, "objects": objects, "rows": rows,
                       **summary})
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
