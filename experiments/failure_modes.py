"""Why synthesized grasps fail in physics: the stage at which the object is lost, and the
contact gaps the hand's servos and collision geometry leave at the grasp.

For each grasp file (written by ``jaxgrasp synthesize --keep-all``, so every candidate
carries its ``valid/*`` labels) the script replays the protocol's closing phase in C
MuJoCo (`jaxgrasp.validate`'s own scene and plan, noslip 2) and reports per hand/object:

* the stage of each failure: pre-grasp penetration (> 1 cm, the protocol's pre-filter),
  object lost during the approach (pre-grasp -> grasp) or during the squeeze (grasp ->
  squeeze), i.e. displaced > 5 mm or turned > 5 degrees when that segment ends, or lost
  only under the test forces;
* the object's speed at the end of the squeeze (a held object is at rest there);
* for the links that carry the synthesized contacts, the hand-object gap MuJoCo measures
  (``mj_geomDistance`` on the scene's real collision geoms) (a) kinematically at
  ``grasp_qpos`` -- what synthesis claims is < 2 mm -- split by the link's MuJoCo geom
  type (mesh links are optimized as their bounding primitive by default, or with
  ``hand_mesh="hull"`` as a polytope around their hull, `jaxgrasp.collision`), and (b)
  after the protocol's approach with the object moved out of reach, i.e. where the
  position servos really stop (lag and friction dead band);
* the largest joint tracking error at the end of that free approach;
* whether the squeezed state is an equilibrium at all: the closing phase with the object
  held in place, then released without any test force; with the planned contact links
  that do not touch then and the share of the normal force other links carry.

With ``--what-if`` it also re-validates every file after `jaxgrasp.validate.servo_squeeze`
(squeeze targets shifted by the joint step that closes those servo gaps) and prints the
held rates side by side; give it files written with ``--squeeze plan`` (``--synthesize``
does) to compare the two squeezes.

Usage:
    MENAGERIE_ROOT=../shared/menagerie python experiments/failure_modes.py FILE.npz [...]
    MENAGERIE_ROOT=../shared/menagerie python experiments/failure_modes.py --synthesize \
        [--num 128]   # synthesizes the bench_synthesis combinations first (--keep-all)

Prints a table and writes experiments/results/failure_modes.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
SHARED = os.path.normpath(os.path.join(REPO, "..", "shared"))
os.environ.setdefault("MENAGERIE_ROOT", os.path.join(SHARED, "menagerie"))

import numpy as np  # noqa: E402

COMBOS = [
    ("menagerie:wonik_allegro/right_hand", "ycb_005_tomato_soup_can"),
    ("menagerie:wonik_allegro/right_hand", "ycb_006_mustard_bottle"),
    ("menagerie:shadow_hand/right_hand", "ycb_005_tomato_soup_can"),
    ("menagerie:shadow_hand/right_hand", "ycb_006_mustard_bottle"),
]
LOST_DISP = 0.005  # m
LOST_ROT = 5.0  # degrees


def _link_gaps(m, d, bodies, body_geoms, obj_geoms):
    """Smallest MuJoCo distance (m) of each body's collision geoms to the object."""
    import mujoco

    out = []
    for b in bodies:
        best = np.inf
        for g in body_geoms.get(b, []):
            for o in obj_geoms:
                best = min(best, mujoco.mj_geomDistance(m, d, g, o, 0.05, None))
        out.append(best)
    return np.array(out)


def _with_contact_body(gs, problem):
    """Files written before ``contact_body`` existed: derive it from ``contact_idx``."""
    import dataclasses

    if "contact_body" in gs.extras:
        return gs
    cb = np.asarray(problem.cand_body, np.int64)[np.asarray(gs.extras["contact_idx"])]
    return dataclasses.replace(gs, extras={**gs.extras, "contact_body": cb})


def what_if(path: str) -> dict:
    """Held rates of the file's squeeze and of `jaxgrasp.validate.servo_squeeze` applied
    to it. A file written by the main command already has the servo squeeze (``meta``
    says so); it is compared with itself then."""
    from jaxgrasp import synthesis
    from jaxgrasp.io import load_grasps
    from jaxgrasp.validate import servo_squeeze, validate_grasps

    gs = load_grasps(path)
    if "servo_squeeze" in gs.meta:
        print(f"  note: {os.path.basename(path)} was written with the servo squeeze already")
    problem, _ = synthesis.build_problem(gs.hand, str(gs.obj_path[0]))
    ok = np.asarray(gs.extras["status"]) == 0
    t0 = time.perf_counter()
    g2 = servo_squeeze(_with_contact_body(gs, problem))
    t_comp = time.perf_counter() - t0
    s0 = np.asarray(gs.extras["valid/success"], bool)
    s1 = np.asarray(validate_grasps(g2, backend="mujoco").extras["valid/success"], bool)
    return {"file": os.path.abspath(path), "held": float(s0.mean()), "held_ok": float(s0[ok].mean()),
            "held_compensated": float(s1.mean()), "held_ok_compensated": float(s1[ok].mean()),
            "compensation_s": t_comp, "n": int(len(s0))}


def analyse(path: str) -> dict:
    import mujoco

    from jaxgrasp import synthesis
    from jaxgrasp.io import load_grasps
    from jaxgrasp.validate import build_scene, make_plan
    from jaxgrasp.validate._mujoco import _drive, _reset, _test
    from jaxgrasp.validate._protocol import rotation_deg

    gs = load_grasps(path)
    if "valid/success" not in gs.extras:
        raise SystemExit(f"{path}: no valid/* labels; write it with --keep-all and validation on")
    obj_path, scale = str(gs.obj_path[0]), float(gs.obj_scale[0])
    problem, _ = synthesis.build_problem(gs.hand, obj_path)
    hand = problem.hand
    scene = build_scene(gs.hand, obj_path, scale, noslip_iterations=2)
    m = scene.model
    d, dk = mujoco.MjData(m), mujoco.MjData(m)
    obj_geoms = scene.obj_geoms.tolist()
    body_geoms: dict[int, list[int]] = {}
    for g in range(m.ngeom):
        if g in obj_geoms or not (m.geom_contype[g] | m.geom_conaffinity[g]):
            continue
        body_geoms.setdefault(int(m.geom_bodyid[g]), []).append(g)
    mesh_body = {b: any(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH for g in gs_)
                 for b, gs_ in body_geoms.items()}
    prefix = m.body(int(scene.hand_bodies[0])).name[: -len(hand.body_names[0])]
    N = len(gs.obj_path)
    plan = make_plan(scene, gs.pregrasp_qpos, gs.grasp_qpos, gs.squeeze_qpos, gs.obj_pose)
    a, ha = scene.obj_qadr, np.asarray(scene.hand_qadr)
    odof = int(m.jnt_dofadr[m.body_jntadr[scene.obj_body]])
    success = np.asarray(gs.extras["valid/success"], bool)
    vstatus = np.asarray(gs.extras["valid/status"]).astype(str)
    ok = np.asarray(gs.extras["status"]) == 0
    stage = np.full(N, "", dtype="<U10")
    speed = np.zeros(N)
    kin_gap, dyn_gap, is_mesh, jerr = [], [], [], np.zeros(N)
    zero_hold, missing, other_share = np.zeros(N, bool), np.zeros(N), np.zeros(N)
    obj_set = set(obj_geoms)
    t0 = time.perf_counter()
    for i in range(N):
        bodies = sorted({m.body(prefix + hand.body_names[problem.cand_body[c]]).id
                         for c in gs.extras["contact_idx"][i]})
        dk.qpos[:] = plan.grasp_qpos[i]
        mujoco.mj_forward(m, dk)
        kin_gap.append(_link_gaps(m, dk, bodies, body_geoms, obj_geoms))
        is_mesh.append(np.array([mesh_body.get(b, False) for b in bodies]))
        # Closing phase with the object in place: where is it lost?
        _reset(scene, plan, i, d)
        lost = None
        W = plan.ctrl.shape[1]
        for segment, waypoints in (("approach", range(W // 2)), ("squeeze", range(W // 2, W))):
            _drive(scene, plan, i, d, waypoints)
            disp = np.linalg.norm(d.qpos[a:a + 3] - plan.obj_pos0[i])
            rot = float(rotation_deg(plan.obj_quat0[i], d.qpos[a + 3:a + 7]))
            if lost is None and (not np.isfinite(disp) or disp > LOST_DISP or rot > LOST_ROT):
                lost = segment
        speed[i] = np.linalg.norm(d.qvel[odof:odof + 3])
        if success[i]:
            stage[i] = "held"
        elif vstatus[i] == "pregrasp_penetration":
            stage[i] = "pre-pen"
        else:
            stage[i] = lost or "test"
        # Free approach (object out of reach): where do the servos stop?
        _reset(scene, plan, i, d)
        d.qpos[a:a + 3] += 10.0
        mujoco.mj_forward(m, d)
        _drive(scene, plan, i, d, range(W // 2))
        jerr[i] = np.max(np.abs(d.qpos[ha] - plan.grasp_qpos[i][ha]))
        dk.qpos[:] = plan.grasp_qpos[i]
        dk.qpos[ha] = d.qpos[ha]
        mujoco.mj_forward(m, dk)
        dyn_gap.append(_link_gaps(m, dk, bodies, body_geoms, obj_geoms))
        # Is the squeezed state an equilibrium? Closing with the object held in place
        # (pose and velocity reset every step), then released with NO test force.
        _reset(scene, plan, i, d)
        pose0 = d.qpos[a:a + 7].copy()
        for k in range(W):
            d.mocap_pos[scene.mocap_id] = plan.mocap_pos[i, k]
            d.mocap_quat[scene.mocap_id] = plan.mocap_quat[i, k]
            d.ctrl[:] = plan.ctrl[i, k]
            for _ in range(scene.protocol.steps_per_waypoint):
                mujoco.mj_step(m, d)
                d.qpos[a:a + 7] = pose0
                d.qvel[odof:odof + 6] = 0.0
        mujoco.mj_forward(m, d)
        f_plan = f_other = 0.0
        touching = set()
        for c in range(d.ncon):
            g1, g2 = (int(x) for x in d.contact.geom[c])
            if (g1 in obj_set) == (g2 in obj_set):
                continue
            f6 = np.zeros(6)
            mujoco.mj_contactForce(m, d, c, f6)
            b = int(m.geom_bodyid[g2 if g1 in obj_set else g1])
            touching.add(b)
            if b in bodies:
                f_plan += f6[0]
            else:
                f_other += f6[0]
        other_share[i] = f_other / max(f_plan + f_other, 1e-12)
        missing[i] = len(set(bodies) - touching)
        disp, rot, div, _ = _test(scene, plan, i, d, np.zeros(3), True)
        zero_hold[i] = (not div and disp < scene.protocol.max_displacement
                        and rot < scene.protocol.max_rotation_deg)
    kin, dyn, mesh = (np.concatenate(x) for x in (kin_gap, dyn_gap, is_mesh))
    okk = np.concatenate([np.full(len(g), ok[i]) for i, g in enumerate(kin_gap)])

    def st(x):
        x = x[np.isfinite(x)]
        if not len(x):
            return {"n": 0}
        return {"n": int(len(x)), "mean_mm": float(x.mean() * 1e3),
                "p90_mm": float(np.percentile(x, 90) * 1e3), "max_mm": float(x.max() * 1e3)}

    stages = ("held", "pre-pen", "approach", "squeeze", "test")
    res = {
        "file": os.path.abspath(path), "hand": gs.hand, "object": os.path.basename(obj_path),
        "n": N, "n_ok": int(ok.sum()),
        "stage_all": {s: int((stage == s).sum()) for s in stages},
        "stage_ok": {s: int((stage[ok] == s).sum()) for s in stages},
        "speed_end_of_squeeze_cm_s": {
            "held_median": float(np.median(speed[success]) * 100) if success.any() else None,
            "failed_median": float(np.median(speed[~success]) * 100) if (~success).any() else None},
        "gap_kinematic_ok": {"primitive": st(kin[okk & ~mesh]), "mesh": st(kin[okk & mesh])},
        "gap_after_free_approach_ok": st(dyn[okk]),
        "joint_error_deg_median": float(np.degrees(np.median(jerr))),
        "joint_error_deg_p90": float(np.degrees(np.percentile(jerr, 90))),
        "frozen_closing": {
            "zero_force_hold": float(zero_hold.mean()),
            "zero_force_hold_among_failed": float(zero_hold[~success].mean()) if (~success).any() else None,
            "planned_links_not_touching_mean": float(missing.mean()),
            "force_share_unplanned_links_mean": float(other_share.mean()),
        },
        "seconds": time.perf_counter() - t0,
    }
    return res


def table(rows: list[dict]) -> str:
    def f(x, k="mean_mm"):
        return "-" if not x.get("n") else f"{x[k]:.1f}"

    lines = []
    hdr = (f"{'hand':8s} {'object':24s} {'N':>4s} {'held':>5s} {'pre-pen':>7s} {'approach':>8s} "
           f"{'squeeze':>7s} {'test':>5s} | {'ok':>4s} {'held':>5s} {'squeeze':>7s} {'test':>5s} | "
           f"{'v held':>6s} {'v fail':>6s} | {'gap prim':>8s} {'gap mesh':>8s} {'p90 mesh':>8s} "
           f"{'gap servo':>9s} {'p90':>5s} | {'jerr°':>5s} | {'0-F hold':>8s} {'miss':>4s} {'other':>5s}")
    lines.append(hdr)
    lines.append("-" * len(hdr))
    for r in rows:
        sa, so = r["stage_all"], r["stage_ok"]
        v = r["speed_end_of_squeeze_cm_s"]
        g, gd = r["gap_kinematic_ok"], r["gap_after_free_approach_ok"]
        hand = r["hand"].split(":")[-1].split("/")[0].replace("wonik_", "").replace("_hand", "")
        lines.append(
            f"{hand:8s} {r['object'][:24]:24s} {r['n']:4d} {sa['held']:5d} {sa['pre-pen']:7d} "
            f"{sa['approach']:8d} {sa['squeeze']:7d} {sa['test']:5d} | {r['n_ok']:4d} "
            f"{so['held']:5d} {so['squeeze']:7d} {so['test']:5d} | "
            f"{v['held_median'] if v['held_median'] is not None else float('nan'):6.1f} "
            f"{v['failed_median'] if v['failed_median'] is not None else float('nan'):6.1f} | "
            f"{f(g['primitive']):>8s} {f(g['mesh']):>8s} {f(g['mesh'], 'p90_mm'):>8s} "
            f"{f(gd):>9s} {f(gd, 'p90_mm'):>5s} | {r['joint_error_deg_median']:5.1f} | "
            f"{r['frozen_closing']['zero_force_hold']:8.0%} "
            f"{r['frozen_closing']['planned_links_not_touching_mean']:4.1f} "
            f"{r['frozen_closing']['force_share_unplanned_links_mean']:5.0%}")
    lines.append("-" * len(hdr))
    lines.append(
        "stages: where a failed grasp lost the object (> 5 mm or > 5 deg at the end of the "
        "approach / squeeze segment, else under the test force); pre-pen: pre-grasp "
        "penetration > 1 cm. ok: synthesis status ok (exact FC, pen < 1 mm, contact "
        "distance < 2 mm). v: object speed (cm/s) at the end of the squeeze, medians. "
        "gap prim / mesh: MuJoCo distance (mm, mean) of the contact links to the object at "
        "grasp_qpos, for links whose collision geoms are primitives / meshes (ok grasps). "
        "gap servo: the same after the protocol's approach with the object out of reach "
        "(where the servos stop). jerr: median of the largest joint tracking error there. "
        "0-F hold: closing with the object held in place, then released with no test force: "
        "share that stays put (< 5 cm, < 15 deg for 2 s), i.e. the squeezed state is an "
        "equilibrium; miss: planned contact links not touching then (mean); other: share "
        "of the normal force carried by links that are not contact links.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", help="grasp files written with --keep-all")
    ap.add_argument("--synthesize", action="store_true",
                    help="synthesize the bench_synthesis combinations first")
    ap.add_argument("--num", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default=os.path.join(HERE, "results", "failure_modes"))
    ap.add_argument("--out", default=os.path.join(HERE, "results", "failure_modes.json"))
    ap.add_argument("--what-if", action="store_true",
                    help="also re-validate after the servo-aware squeeze (see "
                         "jaxgrasp.validate.servo_squeeze) and compare the held rates")
    args = ap.parse_args(argv)
    files = list(args.files)
    if args.synthesize:
        os.makedirs(args.workdir, exist_ok=True)
        for hand, obj in COMBOS:
            out = os.path.join(args.workdir, f"{hand.split(':')[1].split('/')[0]}_{obj}.npz")
            cmd = ["jaxgrasp", "synthesize", "--hand", hand,
                   "--object", os.path.join(SHARED, "objects", obj + ".obj"),
                   "--num", str(args.num), "--seed", str(args.seed), "--keep-all",
                   "--out", out, "--picture", "none", "--quiet", "--squeeze", "plan"]
            print("$", " ".join(cmd), flush=True)
            subprocess.run(cmd, check=True)
            files.append(out)
    if not files:
        ap.error("give grasp files or --synthesize")
    rows = []
    for f in files:
        r = analyse(f)
        print(f"  {os.path.basename(f)}: {r['seconds']:.0f} s", flush=True)
        rows.append(r)
    print()
    print(table(rows))
    whatif = []
    if args.what_if:
        print("\nwhat-if: the file's squeeze vs jaxgrasp.validate.servo_squeeze of it (grasp, "
              "pre-grasp unchanged); comp = servo squeeze")
        print(f"{'file':40s} {'N':>4s} {'held':>6s} {'held|ok':>7s} {'comp':>6s} {'comp|ok':>7s} {'s':>5s}")
        for f in files:
            w = what_if(f)
            whatif.append(w)
            print(f"{os.path.basename(f)[:40]:40s} {w['n']:4d} {w['held']:6.1%} {w['held_ok']:7.1%} "
                  f"{w['held_compensated']:6.1%} {w['held_ok_compensated']:7.1%} "
                  f"{w['compensation_s']:5.1f}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out + ".tmp", "w") as fh:
        json.dump({"rows": rows, "what_if": whatif, "argv": sys.argv[1:]}, fh, indent=1)
    os.replace(args.out + ".tmp", args.out)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
