"""Which change to the physics would make the same grasps hold (issue 5; not a test).

Every arm re-validates the same labelled grasps in C MuJoCo (the protocol, noslip 2)
after one change to the validation scene, and counts the grasps held, gained and lost
against the unchanged scene. The changes are diagnoses, not options: the protocol fixes
the physics, so an arm that rescues many grasps names what synthesis gets wrong.

* ``full_actuation``: every actuator on a fixed tendon (the Menagerie Shadow's coupled
  distal joints J1 + J2) replaced by one position servo per joint of the tendon, same
  gain, targets from the same squeeze: is the underactuated split of a coupled finger
  what loses the object?
* ``kp4``: every servo four times as stiff (gain and bias): is it their compliance?
* ``force4``: every actuator force limit four times as wide: do the servos saturate?
* ``mu1``: hand-object sliding friction 1.0 instead of the protocol's 0.6: do the
  contacts slip?
* ``mu1_close`` / ``mu1_test``: friction 1.0 only while the hand closes (pre-grasp ->
  grasp -> squeeze), or only under the six test forces: where do they slip?
* ``heavy_close``: the object 100 times as heavy while the hand closes (its mass back
  for the test): would the grasps hold if the closing did not push the object?
* ``primitives``: each mesh collision geom of the hand replaced by the primitive the
  optimizer used for it (`jaxgrasp.collision.hand_geometry`, ``mesh="bounding"``): how
  much does the mismatch between the optimized and the simulated shape cost?

Usage:
    MENAGERIE_ROOT=../shared/menagerie python experiments/whatif_physics.py FILE.npz ...
    MENAGERIE_ROOT=../shared/menagerie python experiments/whatif_physics.py \
        --synthesize [--pairs shadow:mustard ...] [--num 64] [--seed 1]

Files must carry ``valid/*`` labels (``jaxgrasp synthesize --keep-all``). Prints a table
and writes experiments/results/whatif_physics.json.

Measured (``--synthesize``, the defaults, 64 candidates per pair, seed 1; held of 64,
+gained -lost against the unchanged scene):

  pair          base full_act kp4      force4 mu1    mu1_close mu1_test heavy   prims
  shadow mustard  38 38 +1-1  38 +5-5  38     45 +7  37 +0-1   41 +3    40 +2   48 +11-1
  shadow cracker  23 23 +2-2  29 +9-3  23     35 +12 24 +2-1   32 +9    22 +1-2 27 +8-4
  leap mustard    47 -        unstable 47     58 +11 45 +1-3   52 +5    50 +5-2 51 +4
  allegro mustard 54 -        unstable 54     59 +5  51 +0-3   57 +3    52 -2   -

(``-``: the hand has no fixed-tendon servo / no mesh collision geom; ``unstable``: 4x
stiffer servos diverge at the protocol's 4 ms.) What it says:

* The grasps are lost by sliding: friction 1.0 rescues 5-12 grasps of 64 on every
  hand and loses none. Most of that comes from friction under the test forces
  (``mu1_test``); friction while closing alone changes nothing. A closed state that
  fails has fewer links touching the object and less normal force on it (measured on
  the Shadow / Allegro mustard rows: 3 vs 5 and 3.5 vs 4 links, 7.4 vs 12.9 N and 7.8 vs
  13.1 N; the object moved 12 mm during the squeeze against 2-4 mm for held grasps).
* Not the closing pushing the object away: with the object 100x as heavy while the
  hand closes (``heavy``), as many grasps fail. The object's drift during the squeeze
  is a symptom: the closed state is not a grasp that holds at mu 0.6.
* Not the Shadow's underactuated distal joints (one servo per joint: the same 38 and
  23), not force limits, and not servo stiffness (where it runs, as many gained as
  lost).
* The Shadow's mesh fingertips, optimized as their bounding boxes, cost grasps where
  the object is small enough to be held at the tips (mustard +11 with the boxes in
  physics); LEAP +4. `--hand-mesh hull` is the optimizer-side answer to that
  (`experiments/ablation_hand_mesh.py`).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from _rows import HANDS, OBJECTS, OBJS, synthesize_and_validate, write_json

HERE = os.path.dirname(os.path.abspath(__file__))
ARMS = ("full_actuation", "kp4", "force4", "mu1", "mu1_close", "mu1_test",
        "heavy_close", "primitives")
PAIRS = ["shadow:mustard", "shadow:cracker", "leap:mustard", "allegro:mustard"]


def _fully_actuated(hand: str, tmp: str) -> str | None:
    """An MJCF of ``hand`` with each fixed-tendon servo split into joint servos."""
    import mujoco

    from jaxgrasp.hand import resolve_hand_spec

    src = resolve_hand_spec(hand)
    spec = mujoco.MjSpec.from_file(src)
    spec.meshdir = os.path.join(os.path.dirname(src), spec.meshdir or "")
    model = spec.compile()
    changed = False
    for a in list(spec.actuators):
        if a.trntype != mujoco.mjtTrn.mjTRN_TENDON:
            continue
        t = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, a.target)
        adr, num = int(model.tendon_adr[t]), int(model.tendon_num[t])
        joint = mujoco.mjtWrap.mjWRAP_JOINT
        if any(model.wrap_type[adr + k] != joint for k in range(num)):
            continue  # spatial tendon: no per-joint equivalent
        kp, fr, lim = float(a.gainprm[0]), np.array(a.forcerange), a.forcelimited
        name = a.name
        spec.delete(a)
        for k in range(num):
            j = int(model.wrap_objid[adr + k])
            coef = float(model.wrap_prm[adr + k])
            n = spec.add_actuator(name=f"{name}_{k}", target=model.joint(j).name,
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
            n.set_to_position(kp=kp * coef**2)
            n.ctrllimited = True
            n.ctrlrange = model.jnt_range[j]
            n.forcelimited = lim
            n.forcerange = fr
        changed = True
    if not changed:
        return None
    spec.compile()
    path = os.path.join(tmp, "fully_actuated.xml")
    with open(path, "w") as f:
        f.write(spec.to_xml())
    return path


def _use_primitives(scene, hand: str) -> int:
    """Swap the scene's hand mesh geoms for the optimizer's primitives; -> count."""
    import mujoco

    from jaxgrasp.collision import hand_geometry
    from jaxgrasp.hand import resolve_hand_spec

    m = scene.model
    m0 = mujoco.MjModel.from_xml_path(resolve_hand_spec(hand))
    hg = hand_geometry(hand)
    body = mujoco.mjtObj.mjOBJ_BODY
    n = 0
    for gid, kind in zip(hg.geom_ids, hg.geom_kinds):
        if not kind.startswith("mesh->"):
            continue
        b0 = int(m0.geom_bodyid[gid])
        k = [g for g in range(m0.ngeom) if m0.geom_bodyid[g] == b0].index(gid)
        bname = mujoco.mj_id2name(m0, body, b0)
        (b,) = [b for b in range(m.nbody)
                if (mujoco.mj_id2name(m, body, b) or "").endswith(bname)]
        g = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b][k]
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
        if kind == "mesh->box":
            i = list(hg.box_geom).index(gid)
            T, size = np.asarray(hg.box_T[i]), np.asarray(hg.box_size[i])
            m.geom_type[g], m.geom_size[g] = mujoco.mjtGeom.mjGEOM_BOX, size
            m.geom_rbound[g] = np.linalg.norm(size)
            m.geom_aabb[g] = np.r_[0, 0, 0, size]
        elif kind == "mesh->capsule":
            i = list(hg.capsule_geom).index(gid)
            T = np.asarray(hg.capsule_T[i])
            r, h = np.asarray(hg.capsule_size[i])
            m.geom_type[g], m.geom_size[g] = mujoco.mjtGeom.mjGEOM_CAPSULE, [r, h, 0]
            m.geom_rbound[g], m.geom_aabb[g] = r + h, np.r_[0, 0, 0, r, r, r + h]
        elif kind == "mesh->sphere":
            i = list(hg.sphere_geom).index(gid)
            T = np.eye(4)
            T[:3, 3] = np.asarray(hg.sphere_center[i])
            r = float(hg.sphere_radius[i])
            m.geom_type[g], m.geom_size[g] = mujoco.mjtGeom.mjGEOM_SPHERE, [r, 0, 0]
            m.geom_rbound[g], m.geom_aabb[g] = r, np.r_[0, 0, 0, r, r, r]
        else:
            raise ValueError(f"no primitive for {kind}")
        # The primitive is posed in the body frame; the geom frame is the body's now.
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3]).reshape(-1))
        m.geom_pos[g], m.geom_quat[g], m.geom_dataid[g] = T[:3, 3], quat, -1
        n += 1
    return n


def _held(scene, plan, close_mu=None, test_mu=None, close_mass=1.0) -> np.ndarray:
    """The protocol on one thread, friction optionally switched between the phases, and
    the object ``close_mass`` times as heavy while the hand closes."""
    import mujoco

    from jaxgrasp.validate._mujoco import (DIRECTIONS, _close, _reset, _test,
                                           contact_report)

    m, p = scene.model, scene.protocol
    g = np.r_[scene.obj_geoms, scene.hand_geoms]
    f0 = m.geom_friction[:, 0].copy()
    b = scene.obj_body
    mass0, inertia0 = m.body_mass[b].copy(), m.body_inertia[b].copy()
    d, dt = mujoco.MjData(m), mujoco.MjData(m)
    B = plan.qpos0.shape[0]
    ok = np.zeros(B, bool)
    try:
        for i in range(B):
            m.geom_friction[g, 0] = f0[g] if close_mu is None else close_mu
            m.body_mass[b] = mass0 * close_mass
            m.body_inertia[b] = inertia0 * close_mass
            _reset(scene, plan, i, d)
            if contact_report(scene, d)[0] > p.max_pregrasp_penetration:
                continue
            if not _close(scene, plan, i, d):
                continue
            m.geom_friction[g, 0] = f0[g] if test_mu is None else test_mu
            m.body_mass[b], m.body_inertia[b] = mass0, inertia0
            good = True
            for direction in DIRECTIONS:
                mujoco.mj_copyData(dt, m, d)
                disp, rot, div, _ = _test(scene, plan, i, dt, direction, True)
                if div or disp >= p.max_displacement or rot >= p.max_rotation_deg:
                    good = False
                    break
            ok[i] = good
    finally:
        m.geom_friction[:, 0] = f0
        m.body_mass[b], m.body_inertia[b] = mass0, inertia0
    return ok


def _closed_state(scene, plan) -> np.ndarray:
    """(B, 3) after the closing phase: hand links touching the object, their summed
    normal force (N) and the object's displacement since the reset (mm)."""
    import mujoco

    from jaxgrasp.validate._mujoco import _close

    m = scene.model
    d = mujoco.MjData(m)
    obj = set(np.asarray(scene.obj_geoms).tolist())
    f6 = np.zeros(6)
    out = np.full((plan.qpos0.shape[0], 3), np.nan)
    a = scene.obj_qadr
    for i in range(len(out)):
        if not _close(scene, plan, i, d):
            continue
        links, fn = set(), 0.0
        for c in range(d.ncon):
            con = d.contact[c]
            if (con.geom1 in obj) == (con.geom2 in obj):
                continue
            mujoco.mj_contactForce(m, d, c, f6)
            fn += max(f6[0], 0.0)
            links.add(int(m.geom_bodyid[con.geom2 if con.geom1 in obj else con.geom1]))
        moved = np.linalg.norm(d.qpos[a: a + 3] - plan.obj_pos0[i]) * 1e3
        out[i] = len(links), fn, moved
    return out


def whatif(path: str, arms=ARMS) -> dict:
    from jaxgrasp.io import load_grasps
    from jaxgrasp.validate import build_scene, make_plan

    gs = load_grasps(path)
    if "valid/success" not in gs.extras:
        raise SystemExit(f"{path}: no valid/* labels; write it with --keep-all")
    obj, scale = str(gs.obj_path[0]), float(gs.obj_scale[0])
    if len(set(map(str, gs.obj_path))) > 1:
        raise SystemExit(f"{path}: one object per file, please")

    def scene(hand=gs.hand):
        return build_scene(hand, obj, scale, noslip_iterations=2)

    def plan_for(sc):
        return make_plan(sc, gs.pregrasp_qpos, gs.grasp_qpos, gs.squeeze_qpos,
                         gs.obj_pose)

    t0 = time.perf_counter()
    sc = scene()
    base = _held(sc, plan_for(sc))
    row = dict(file=path, hand=gs.hand, object=os.path.basename(obj), n=len(base),
               held={"base": int(base.sum())}, gained={}, lost={}, notes={})
    closed = _closed_state(sc, plan_for(sc))
    row["closed_state_median"] = {
        label: dict(zip(("links", "normal_force_N", "object_moved_mm"),
                        np.nanmedian(closed[sel], axis=0).tolist()))
        for label, sel in (("held", base), ("failed", ~base)) if sel.any()}
    with tempfile.TemporaryDirectory() as tmp:
        for arm in arms:
            close_mu = test_mu = None
            close_mass = 1.0
            sc = scene()
            if arm == "full_actuation":
                xml = _fully_actuated(gs.hand, tmp)
                if xml is None:
                    row["notes"][arm] = "no fixed-tendon servo"
                    continue
                sc = scene(xml)
            elif arm == "kp4":
                sc.model.actuator_gainprm[:, 0] *= 4
                sc.model.actuator_biasprm[:, 1] *= 4
            elif arm == "force4":
                sc.model.actuator_forcerange[:] *= 4
            elif arm == "mu1":
                close_mu = test_mu = 1.0
            elif arm == "mu1_close":
                close_mu = 1.0
            elif arm == "mu1_test":
                test_mu = 1.0
            elif arm == "heavy_close":
                close_mass = 100.0
            elif arm == "primitives":
                n = _use_primitives(sc, gs.hand)
                if n == 0:
                    row["notes"][arm] = "no mesh collision geoms"
                    continue
                row["notes"][arm] = f"{n} mesh geoms replaced"
            ok = _held(sc, plan_for(sc), close_mu, test_mu, close_mass)
            row["held"][arm] = int(ok.sum())
            row["gained"][arm] = int((ok & ~base).sum())
            row["lost"][arm] = int((base & ~ok).sum())
    row["file_held"] = int(np.asarray(gs.extras["valid/success"], bool).sum())
    row["seconds"] = time.perf_counter() - t0
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*")
    ap.add_argument("--synthesize", action="store_true",
                    help="synthesize --pairs first (defaults, --keep-all, labelled)")
    ap.add_argument("--pairs", nargs="+", default=PAIRS,
                    help="hand:object (with --synthesize)")
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--arms", nargs="+", default=list(ARMS), choices=ARMS)
    args = ap.parse_args(argv)
    files = list(args.files)
    if args.synthesize:
        from jaxgrasp import io

        out_dir = tempfile.mkdtemp(prefix="whatif_")
        for pair in args.pairs:
            h, o = pair.split(":")
            _, gs, t = synthesize_and_validate(HANDS[h], os.path.join(OBJECTS, OBJS[o]),
                                               args.num, args.seed)
            f = os.path.join(out_dir, f"{h}_{o}.npz")
            io.save_grasps(f, gs)
            print(f"{pair}: synthesized {args.num} in {t:.0f} s -> {f}", flush=True)
            files.append(f)
    if not files:
        ap.error("give labelled grasp files or --synthesize")
    rows = []
    head = f"{'hand':<34}{'object':<28}{'n':>4}{'base':>6}" + "".join(
        f"{a:>16}" for a in args.arms)
    print(head)
    for f in files:
        r = whatif(f, args.arms)
        rows.append(r)
        cells = "".join(
            f"{r['held'][a]:>7} +{r['gained'][a]:>2} -{r['lost'][a]:>2} "
            if a in r["held"] else f"{'-':>16}" for a in args.arms)
        print(f"{r['hand'][:33]:<34}{r['object'][:27]:<28}{r['n']:>4}"
              f"{r['held']['base']:>6}{cells}", flush=True)
    print("closed state (median, held | failed): links touching, normal force N, "
          "object moved mm")
    for r in rows:
        c = r["closed_state_median"]
        cells = " | ".join(
            "{links:.1f} {normal_force_N:5.1f} {object_moved_mm:5.1f}".format(**c[k])
            if k in c else "-" for k in ("held", "failed"))
        print(f"  {r['hand'][:33]:<34}{r['object'][:27]:<28}{cells}")
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    write_json(os.path.join(HERE, "results", "whatif_physics.json"),
               dict(rows=rows, argv=sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
