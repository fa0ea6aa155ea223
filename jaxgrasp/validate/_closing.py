"""Reference grasps by closing fingers until contact (for tests, benchmarks, notebooks).

Not a grasp synthesizer: given a wrist pose, an object pose and open / closed joint
vectors, each finger (the joints on the path to one leaf body, joints shared by several
fingers stay open) closes from open towards closed until one of its collision geoms
touches the object, checked kinematically in the validation scene. The grasp is that
first-contact configuration; the pre-grasp and the squeeze are ``back`` before and
``squeeze`` beyond it along the same path (BODex's squeeze = 2 q_grasp - q_pregrasp
when ``back == squeeze``).
"""

from __future__ import annotations

import numpy as np

from ._scene import build_scene

__all__ = ["grasps_by_closing"]


def _finger_branches(scene) -> list[np.ndarray]:
    """Joint indices (MJCF order) of each finger: the path root -> leaf body."""
    m = scene.model
    body_joints: dict[int, list[int]] = {}
    adr_to_j = {int(a): k for k, a in enumerate(scene.hand_qadr)}
    for j in range(m.njnt):
        if int(m.jnt_qposadr[j]) in adr_to_j:
            body_joints.setdefault(int(m.jnt_bodyid[j]), []).append(
                adr_to_j[int(m.jnt_qposadr[j])]
            )
    hb = set(scene.hand_bodies.tolist())
    parents = {b: int(m.body_parentid[b]) for b in hb}
    leaves = [b for b in hb if b not in parents.values()]
    paths = []
    for leaf in leaves:
        js, b = [], leaf
        while b in hb:
            js.extend(body_joints.get(b, []))
            b = parents[b]
        if js:
            paths.append(set(js))
    count: dict[int, int] = {}
    for p in paths:
        for j in p:
            count[j] = count.get(j, 0) + 1
    out = []
    for p in paths:
        own = sorted(j for j in p if count[j] == 1)
        if own and own not in [list(o) for o in out]:
            out.append(np.array(own))
    return out


def grasps_by_closing(
    hand: str,
    obj: str,
    obj_pose,
    wrist,
    q_open,
    q_closed,
    *,
    obj_scale: float = 1.0,
    back: float = 0.15,
    squeeze: float = 0.15,
    n_steps: int = 60,
):
    """Grasps (a `GraspSet`) made by closing each finger until it touches the object.

    Args:
        hand, obj, obj_scale: as for `build_scene`.
        obj_pose: (B, 7) or (7,) object poses; wrist: (B, 7) or (7,) wrist poses.
        q_open, q_closed: (n,) or (B, n) joint vectors the fingers move between.
        back, squeeze: pre-grasp / squeeze offsets as fractions of the open->closed path.
        n_steps: resolution of the contact search along the path.
    """
    import mujoco

    from ..io import GraspSet

    scene = build_scene(hand, obj, obj_scale)
    m = scene.model
    n = scene.n_joints
    obj_pose = np.atleast_2d(np.asarray(obj_pose, np.float64))
    wrist = np.atleast_2d(np.asarray(wrist, np.float64))
    B = max(len(obj_pose), len(wrist), np.atleast_2d(q_open).shape[0])
    obj_pose, wrist = np.broadcast_to(obj_pose, (B, 7)), np.broadcast_to(wrist, (B, 7))
    qo = np.broadcast_to(np.asarray(q_open, np.float64), (B, n))
    qc = np.broadcast_to(np.asarray(q_closed, np.float64), (B, n))
    branches = _finger_branches(scene)
    obj_geoms = set(scene.obj_geoms.tolist())
    geom_branch = {}
    for bi, js in enumerate(branches):
        bodies = {
            int(m.jnt_bodyid[j])
            for j in range(m.njnt)
            if int(m.jnt_qposadr[j]) in set(scene.hand_qadr[js].tolist())
        }
        for g in scene.hand_geoms:
            b = int(m.geom_bodyid[g])
            while b > 0 and b not in bodies:
                b = int(m.body_parentid[b])
            if b in bodies:
                geom_branch[int(g)] = bi
    d = mujoco.MjData(m)
    s_grid = np.linspace(0.0, 1.0, n_steps + 1)
    pre, gr, sq = (np.zeros((B, 7 + n)) for _ in range(3))
    for i in range(B):
        s_stop = np.ones(len(branches))
        stopped = np.zeros(len(branches), bool)
        for s in s_grid:
            q = qo[i].copy()
            for bi, js in enumerate(branches):
                sb = s_stop[bi] if stopped[bi] else s
                q[js] = qo[i, js] + sb * (qc[i, js] - qo[i, js])
            d.qpos[:] = m.qpos0
            d.qpos[scene.root_qadr : scene.root_qadr + 7] = wrist[i]
            d.qpos[scene.hand_qadr] = q
            d.qpos[scene.obj_qadr : scene.obj_qadr + 7] = obj_pose[i]
            mujoco.mj_forward(m, d)
            for (g1, g2), dist in zip(
                d.contact.geom[: d.ncon].tolist(), d.contact.dist[: d.ncon].tolist()
            ):
                hg = g2 if g1 in obj_geoms else g1 if g2 in obj_geoms else None
                if hg is not None and dist < 0 and hg in geom_branch:
                    bi = geom_branch[hg]
                    if not stopped[bi]:
                        stopped[bi], s_stop[bi] = True, s
            if stopped.all():
                break

        def at(offset: float):
            q = qo[i].copy()
            for bi, js in enumerate(branches):
                sb = np.clip(s_stop[bi] + offset, 0.0, 1.0 + squeeze)
                q[js] = qo[i, js] + sb * (qc[i, js] - qo[i, js])
            return np.r_[wrist[i], q]

        pre[i], gr[i], sq[i] = at(-back), at(0.0), at(squeeze)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    jid = [
        j
        for j in range(m.njnt)
        if int(m.jnt_qposadr[j]) in set(scene.hand_qadr.tolist())
    ]
    jid.sort(key=lambda j: int(m.jnt_qposadr[j]))
    lim = m.jnt_limited[jid].astype(bool)
    for a in (pre, gr, sq):
        a[:, 7:] = np.where(lim, np.clip(a[:, 7:], lo[jid], hi[jid]), a[:, 7:])
    return GraspSet(
        hand=hand,
        joint_names=scene.joint_names,
        obj_path=obj,
        obj_scale=obj_scale,
        obj_pose=obj_pose,
        pregrasp_qpos=pre,
        grasp_qpos=gr,
        squeeze_qpos=sq,
    )
