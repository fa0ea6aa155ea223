"""Pre-grasp repair A/B (`jaxgrasp.synthesis._pregrasp_retreat`) on the same grasps.

    jaxgrasp synthesize --hand menagerie:shadow_hand/right_hand --object ../shared/objects \
        --num 64 --seed 1 --out /tmp/sh_all --validate none --keep-all --quiet
    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_pregrasp.py /tmp/sh_all [out.json]

For every grasp file in the folder (written by the current code, so with the repair), the
pre-grasp without it is rebuilt from the file's grasp (fingers opened along the contact
normals, wrist at the grasp: `_pregrasp_and_squeeze`); both versions get the CLI's servo
squeeze and C validation. Prints per file: held before (b) / after (a), grasps held by
only one of them, pre-grasps changed, pre-grasps over 1 mm in MuJoCo's hull before/after.
Not a test.
"""
import dataclasses
import argparse
import glob
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
os.environ.setdefault("MENAGERIE_ROOT", os.path.join(HERE, "..", "..", "shared", "menagerie"))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxgrasp import lie  # noqa: E402
from jaxgrasp import synthesis as S  # noqa: E402
from jaxgrasp import validate as V  # noqa: E402
from jaxgrasp.io import load_grasps  # noqa: E402
from jaxgrasp.io import atomic_write_bytes  # noqa: E402


def compare(path: str) -> dict:
    """Held before / after the repair for one grasp file (see the module docstring)."""
    gs = load_grasps(path)
    cfg = S.SynthesisConfig()
    problem, _ = S.build_problem(gs.hand, str(gs.obj_path[0]), cfg)
    g = gs.grasp_qpos
    dtype = problem.hand.joint_twists.dtype
    state = S.GraspBatch(
        jnp.asarray(g[:, :3], dtype), lie.quat_to_matrix(jnp.asarray(g[:, 3:7], dtype)),
        jnp.asarray(g[:, 7:], dtype), jnp.asarray(gs.extras["contact_idx"], jnp.int32))
    q_pre0, _ = S._pregrasp_and_squeeze(problem, state, gs.extras["contact_points"],
                                        gs.extras["contact_normals"], cfg)
    pre0 = np.concatenate([g[:, :7], q_pre0], -1)  # fingers opened, wrist at the grasp
    before = dataclasses.replace(gs, pregrasp_qpos=pre0)
    vb = V.validate_grasps(V.servo_squeeze(before), progress=False)
    va = V.validate_grasps(V.servo_squeeze(gs), progress=False)
    ob, oa = (v.extras["valid/success"].astype(bool) for v in (vb, va))
    pb, pa = (v.extras["valid/pregrasp_penetration"] for v in (vb, va))
    return dict(file=os.path.basename(path), n=len(gs), held_before=int(ob.sum()),
                held_after=int(oa.sum()), only_before=int((ob & ~oa).sum()),
                only_after=int((~ob & oa).sum()),
                changed=int((np.abs(pre0 - gs.pregrasp_qpos).max(1) > 1e-4).sum()),
                mj_pre_over_1mm_before=int((pb > 1e-3).sum()),
                mj_pre_over_1mm_after=int((pa > 1e-3).sum()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", help="grasp files written by jaxgrasp synthesize --keep-all")
    ap.add_argument("out", nargs="?", default=os.path.join(HERE, "results", "ablation_pregrasp.json"))
    a = ap.parse_args()
    rows = []
    for f in sorted(glob.glob(os.path.join(a.folder, "*.npz"))):
        rows.append(compare(f))
        print(rows[-1], flush=True)
    total = {k: sum(r[k] for r in rows) for k in rows[0] if k != "file"} if rows else {}
    print("total", total)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    atomic_write_bytes(a.out, json.dumps(dict(rows=rows, total=total), indent=1).encode())
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
