"""Pre-grasp repair A/B (`jaxgrasp.synthesis._pregrasp_retreat`) on the same grasps.

    jaxgrasp synthesize --hand menagerie:shadow_hand/right_hand --object ../shared/objects \
        --num 64 --seed 1 --out /tmp/sh_all --validate none --keep-all --quiet
    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_pregrasp.py /tmp/sh_all out.json

For every grasp file in the folder (written by the current code, so with the repair), the
pre-grasp without it is rebuilt from the file's grasp (fingers opened along the contact
normals, wrist at the grasp: `_pregrasp_and_squeeze`); both versions get the CLI's servo
squeeze and C validation. Prints per file: held before (b) / after (a), grasps held by
only one of them, pre-grasps changed, pre-grasps over 1 mm in MuJoCo's hull before/after.
Not a test.
"""
import os, sys, glob, dataclasses, json, numpy as np
os.environ.setdefault("MENAGERIE_ROOT", "/work/shared/menagerie")
import jax.numpy as jnp
from jaxgrasp.io import load_grasps
from jaxgrasp import validate as V, synthesis as S, lie
tot = dict(n=0, b=0, a=0, only_b=0, only_a=0, changed=0, mjpre_b=0, mjpre_a=0)
rows = []
for f in sorted(glob.glob(sys.argv[1] + "/*.npz")):
    gs = load_grasps(f)
    cfg = S.SynthesisConfig()
    problem, info = S.build_problem(gs.hand, str(gs.obj_path[0]), cfg)
    g = gs.grasp_qpos
    dtype = problem.hand.joint_twists.dtype
    R = lie.quat_to_matrix(jnp.asarray(g[:, 3:7], dtype))
    state = S.GraspBatch(jnp.asarray(g[:, :3], dtype), R, jnp.asarray(g[:, 7:], dtype), jnp.asarray(gs.extras["contact_idx"], jnp.int32))
    q_pre0, _ = S._pregrasp_and_squeeze(problem, state, gs.extras["contact_points"], gs.extras["contact_normals"], cfg)
    pre0 = np.concatenate([g[:, :7], q_pre0], -1)
    before = dataclasses.replace(gs, pregrasp_qpos=pre0)
    changed = np.abs(pre0 - gs.pregrasp_qpos).max(1) > 1e-4
    vb = V.validate_grasps(V.servo_squeeze(before), progress=False)
    va = V.validate_grasps(V.servo_squeeze(gs), progress=False)
    ob, oa = vb.extras["valid/success"].astype(bool), va.extras["valid/success"].astype(bool)
    pb, pa = vb.extras["valid/pregrasp_penetration"], va.extras["valid/pregrasp_penetration"]
    r = dict(file=os.path.basename(f), n=len(gs), b=int(ob.sum()), a=int(oa.sum()), only_b=int((ob & ~oa).sum()), only_a=int((~ob & oa).sum()),
             changed=int(changed.sum()), mjpre_b=int((pb > 1e-3).sum()), mjpre_a=int((pa > 1e-3).sum()))
    rows.append(r); print(r, flush=True)
    for k in tot: tot[k] += r[k]
print("TOTAL", tot)
json.dump(dict(rows=rows, total=tot), open(sys.argv[2], "w"), indent=1)
