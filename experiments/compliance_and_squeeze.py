"""Two explanations of why status-ok grasps fail the push test, checked on labelled
files (issue 5; not a test):

    jaxgrasp synthesize --hand menagerie:wonik_allegro/right_hand \
        --object ../shared/objects/ycb_006_mustard_bottle.obj --num 128 --seed 1 \
        --squeeze plan --validate none --keep-all --out allegro_mustard.npz
    MENAGERIE_ROOT=../shared/menagerie python experiments/compliance_and_squeeze.py \
        allegro_mustard.npz [more files] [--forces 1.5 3 4.5]

1. Servo compliance. Under a push the object turns as far as the position servos give:
   with the synthesized contacts held fixed on their links, the object's compliance is
   ``(G K_c G^T)^-1`` with ``K_c = (J K_q^-1 J^T + c0 I)^-1`` (``K_q`` the servo
   stiffness, `jaxgrasp.hand.servo_stiffness`; ``c0`` a contact compliance, m/N). The
   script reports the predicted rotation per newton of force through the centre of
   mass, its Spearman correlation with the rotation measured in validation, with
   failure, and the held rate of the status-ok grasps by quartile of it (least
   compliant first).
2. The squeeze force. Each grasp gets the CLI's servo squeeze
   (`jaxgrasp.validate.servo_squeeze`, from the file's planned squeeze) at each of
   ``--forces`` (mean normal newtons) and is validated on C MuJoCo; "any" is the held
   rate if every grasp could pick the force that holds it (an oracle, not a method).
   The labels at 3 N (the default) are the ones part 1 is scored against.

Prints a table per file and writes experiments/results/compliance_and_squeeze.json.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))


def _hat(v):
    x, y, z = v
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0.0]])


def predicted_rotation_deg(gs, c0: float) -> np.ndarray:
    """(N,) rotation (degrees) per newton pushed through the centre of mass."""
    import jax
    import jax.numpy as jnp
    import trimesh
    from scipy.spatial.transform import Rotation

    from jaxgrasp import load_hand
    from jaxgrasp.hand import servo_stiffness
    from jaxgrasp.kinematics import point_jacobians_at

    hand = load_hand(gs.hand)
    kq = servo_stiffness(hand)
    mesh = trimesh.load(str(gs.obj_path[0]), force="mesh")
    pose = gs.obj_pose[0]
    R_obj = Rotation.from_quat(pose[[4, 5, 6, 3]]).as_matrix()
    com = R_obj @ (mesh.center_mass * float(gs.obj_scale[0])) + pose[:3]
    qp = gs.grasp_qpos
    T = np.tile(np.eye(4), (len(qp), 1, 1))
    T[:, :3, 3] = qp[:, :3]
    T[:, :3, :3] = Rotation.from_quat(qp[:, [4, 5, 6, 3]]).as_matrix()
    x = gs.extras["contact_points"]
    with jax.enable_x64(True):
        J = np.asarray(point_jacobians_at(hand, jnp.asarray(qp[:, 7:]),
                                          jnp.asarray(gs.extras["contact_body"]),
                                          jnp.asarray(x), jnp.asarray(T)))
    out = np.empty(len(qp))
    for i in range(len(qp)):
        Jp = J[i, :, :3, :].reshape(-1, hand.n_joints)  # (3K, n)
        Kc = np.linalg.inv(Jp @ (Jp.T / kq[:, None]) + c0 * np.eye(len(Jp)))
        G = np.concatenate([np.vstack([np.eye(3), _hat(p - com)]) for p in x[i]], 1)
        C = np.linalg.inv(G @ Kc @ G.T + 1e-9 * np.eye(6))
        out[i] = np.degrees(np.linalg.norm(C[3:, :3], 2))
    return out


def quartiles(score, held):
    o = np.argsort(score)
    return [round(100 * float(held[q].mean()), 1) for q in np.array_split(o, 4)]


def main() -> None:
    from scipy.stats import spearmanr

    from jaxgrasp import io, validate

    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+", help="keep-all grasp files with a planned squeeze")
    ap.add_argument("--forces", type=float, nargs="*", default=[1.5, 3.0, 4.5])
    ap.add_argument("--c0", type=float, nargs="*", default=[1e-4, 1e-3, 4e-3])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "compliance_and_squeeze.json"))
    a = ap.parse_args()
    rows = []
    for f in a.files:
        gs = io.load_grasps(f)
        if "contact_body" not in gs.extras or "servo/gap" in gs.extras:
            raise SystemExit(f"{f}: needs a planned squeeze and contact_body (jaxgrasp "
                             "synthesize --squeeze plan --validate none --keep-all)")
        labels, rots = {}, {}
        for F in a.forces:
            v = validate.validate_grasps(validate.servo_squeeze(gs, squeeze_force=F),
                                         progress=False)
            labels[F] = np.asarray(v.extras["valid/success"], bool)
            rots[F] = np.nanmax(v.extras["valid/rotation_deg"], axis=1)
        F0 = min(a.forces, key=lambda F: abs(F - 3.0))
        ok = np.asarray(gs.extras["status"]) == 0
        held, rot = labels[F0], rots[F0]
        anyf = np.logical_or.reduce(list(labels.values()))
        row = dict(file=os.path.basename(f), n=len(gs), status_ok=int(ok.sum()),
                   held_ok=int(held[ok].sum()), compliance=[],
                   squeeze={**{str(F): float(labels[F].mean()) for F in a.forces},
                            "any": float(anyf.mean())})
        print(f"\n{row['file']}: {len(gs)} grasps, {ok.sum()} status ok, "
              f"{held[ok].sum()} of them held at {F0:g} N")
        print("  held raw by squeeze force: " + ", ".join(
            f"{F:g} N {100 * labels[F].mean():.1f}%" for F in a.forces)
            + f"; best per grasp (oracle) {100 * anyf.mean():.1f}%")
        print(f"  {'c0 (m/N)':>9} {'median deg/N':>12} {'rho(rot)':>9} {'rho(fail)':>10} "
              "held by quartile (least compliant first)")
        for c0 in a.c0:
            p = predicted_rotation_deg(gs, c0)[ok]
            r1 = float(spearmanr(p, rot[ok])[0])
            r2 = float(spearmanr(p, ~held[ok])[0])
            qs = quartiles(p, held[ok])
            row["compliance"].append(dict(c0=c0, median_deg=float(np.median(p)),
                                          rho_rotation=r1, rho_fail=r2, quartiles=qs))
            print(f"  {c0:9.0e} {np.median(p):12.2f} {r1:9.2f} {r2:10.2f} {qs}")
        rows.append(row)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(rows, fh, indent=1)
    os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
