"""Contact candidates on finger pads and tips, generated from the collision geometry.

How the fingers and their closing side are found (nothing is per hand):

1. Bodies welded together (no joint between them) form one link. Links with collision
   geometry form a tree; its leaves are the fingers' distal links, and their deepest
   common ancestor is the palm. Leaves joined by a connect/weld equality (a closed
   linkage such as the Robotiq 2F-85's coupler and follower) are one finger, whose
   distal link is the leaf that reaches farther from the palm.
2. Each finger's tip point is the surface point of its distal link farthest from the
   finger's base (the origin of its first link), at the reference configuration.
3. At the mid-range posture (middle of every joint range; the reference value for
   unlimited joints) the grasp centre c is the mean of the tip points. The closing
   motion is the joint velocity that moves every tip straight towards c through its
   finger's own joints, ``q_dot = -sum_f J_f^T (x_f - c)`` (J_f restricted to joints
   not shared with other fingers). This fixes the sign of every joint without knowing
   the hand: the Allegro's flexion is +q, the parallel jaw closes with -q.
4. A surface point of the distal or medial link is on the pad (closing side) when its
   outward normal makes less than 78 degrees with the velocity the closing motion gives
   it (n . v / |v| >= pad_cos = 0.2: a wide cone, so that pads reach round the links'
   edges, where flexed fingers often touch), faces the palm (n . (p_palm - x) > 0 at
   the mid-range posture, p_palm the centroid of the palm's surface samples; without
   this, fingers whose motion towards c includes abduction, such as the little finger,
   get pads on their sides) and faces the centroid of the palm's inner face (the palm
   points of step 5; without this, a wide cone puts pads on the outer faces of links
   that stand beside the palm, such as the Robotiq 2F-85's spring links). It is on the
   tip cap when its normal makes less than 60 degrees with the distal link's direction
   towards the tip point.
5. Optional palm candidates: palm surface points whose normal makes less than 45 degrees
   with the direction from p_palm to c (at the mid-range posture).
6. With ``clearance`` r > 0, a pad or tip point is kept only where an object can touch
   it: a sphere of radius r touching the point from outside (centre p + r n) must stay
   clear of the rest of the point's link, to within 0.5 mm. Where links are unions of
   primitives (LEAP's boxes around a mesh tip, the Allegro's tip sphere on its distal
   box) many surface points sit in a recess or beside a primitive that sticks out
   further; a contact there cannot reach the object before its neighbour penetrates,
   and the optimizer ends in a stand-off between the contact and penetration terms. A
   link none of whose points passes keeps them all.

Pad, tip and palm points are thinned to `n_per_link` per link by farthest-point
sampling. Normals are outward (out of the hand), in body frames.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..hand import HandModel
from ..kinematics import forward_kinematics
from ._geometry import HandGeometry
from ._samples import _primitives, body_pools, body_sdf_np, farthest_point_sampling

__all__ = [
    "ContactCandidates",
    "contact_candidates",
    "contact_candidates_from_arrays",
    "load_contact_candidates",
    "save_contact_candidates",
]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ContactCandidates:
    """Candidate contact points with outward normals, in their bodies' frames.

    Attributes:
        points: (M, 3) body-frame points.
        normals: (M, 3) outward unit normals (body frame).
        body: (M,) static body index of each point (into ``hand.body_names``).
        finger: (M,) static index into `finger_names` (-1 for palm candidates).
        kind: (M,) static ``"pad"``, ``"tip"``, ``"palm"`` or ``"user"``.
        finger_names: one name per finger (the name of its distal link's body).
        body_names: the hand's body names.
    """

    points: jax.Array
    normals: jax.Array
    body: tuple[int, ...] = field(metadata=dict(static=True))
    finger: tuple[int, ...] = field(metadata=dict(static=True))
    kind: tuple[str, ...] = field(metadata=dict(static=True))
    finger_names: tuple[str, ...] = field(metadata=dict(static=True))
    body_names: tuple[str, ...] = field(metadata=dict(static=True))

    def __len__(self) -> int:
        return len(self.body)

    @property
    def link_names(self) -> tuple[str, ...]:
        """Body name of each candidate."""
        return tuple(self.body_names[b] for b in self.body)


# --------------------------------------------------------------------------------------
# Finger structure
# --------------------------------------------------------------------------------------


def _link_of(hand: HandModel) -> list[int]:
    """Weld root (link id) of every body; -1 for bodies welded to the hand's root."""
    link = []
    for b in range(hand.n_bodies):
        if hand.body_joints[b]:
            link.append(b)
        else:
            p = hand.body_parent[b]
            link.append(-1 if p < 0 else link[p])
    return link


def _link_parent(hand: HandModel, link: list[int], root: int) -> int:
    if root < 0:
        return -2  # above the root link
    p = hand.body_parent[root]
    return -1 if p < 0 else link[p]


def _ancestors(hand: HandModel, link: list[int], lk: int) -> list[int]:
    out = [lk]
    while lk >= 0:
        lk = _link_parent(hand, link, lk)
        out.append(lk)
    return out  # ends with -1 (the root link)


@dataclass
class _Finger:
    name: str
    links: list[int]  # link ids from the palm (exclusive) to the distal link
    joints: list[int]
    tip_body: int
    tip_point: np.ndarray  # body frame of tip_body


def _structure(geom: HandGeometry, hand: HandModel, pools: list) -> tuple[int, list[_Finger]]:
    link = _link_of(hand)
    bodies_with_geom = sorted({b for _, b, p, _ in pools if len(p)})
    links_with_geom = sorted({link[b] for b in bodies_with_geom})
    anc = {lk: _ancestors(hand, link, lk) for lk in links_with_geom}
    inner = {a for lk in links_with_geom for a in anc[lk][1:]}
    leaves = [lk for lk in links_with_geom if lk not in inner]
    if len(leaves) == 1 and leaves[0] == -1:
        raise ValueError(
            f"{geom.source}: only the hand's root link has collision geometry, so there "
            "are no fingers to put contact candidates on; pass candidates explicitly "
            "with contact_candidates_from_arrays"
        )
    common = set(anc[leaves[0]])
    for lk in leaves[1:]:
        common &= set(anc[lk])
    palm = max(common, key=lambda a: -anc[leaves[0]].index(a))  # deepest common
    if len(leaves) == 1:  # a single finger: its palm is the root link
        palm = -1

    T0 = np.asarray(hand.T_root_body0)

    def world(b: int, x: np.ndarray) -> np.ndarray:
        return x @ T0[b, :3, :3].T + T0[b, :3, 3]

    pts_of_link: dict[int, list[tuple[int, np.ndarray]]] = {}
    for _, b, p, _ in pools:
        if len(p):
            pts_of_link.setdefault(link[b], []).append((b, p))

    def tip_of(leaf: int, base: np.ndarray) -> tuple[int, np.ndarray, float]:
        best = (-1, np.zeros(3), -1.0)
        for b, p in pts_of_link[leaf]:
            d = np.linalg.norm(world(b, p) - base, axis=1)
            k = int(np.argmax(d))
            if d[k] > best[2]:
                best = (b, p[k], float(d[k]))
        return best

    def chain(leaf: int) -> list[int]:
        a = anc[leaf]
        return a[: a.index(palm)][::-1]

    # Closed linkages: merge leaves joined by an equality.
    group = {lk: lk for lk in leaves}
    for b1, b2 in geom.body_loops:
        l1, l2 = link[b1], link[b2]
        hits = [lk for lk in leaves if l1 in anc[lk] or l2 in anc[lk]]
        if len(hits) == 2:
            g1, g2 = group[hits[0]], group[hits[1]]
            for k in group:
                if group[k] == g2:
                    group[k] = g1
    fingers = []
    for g in sorted(set(group.values()), key=lambda x: leaves.index(x)):
        members = [lk for lk in leaves if group[lk] == g]
        best = None
        for lk in members:
            links = chain(lk)
            b, x, reach = tip_of(lk, T0[links[0], :3, 3])
            if best is None or reach > best[0]:
                best = (reach, lk, links, b, x)
        _, lk, links, b, x = best
        palm_joints = set(hand.body_chain[palm]) if palm >= 0 else set()
        joints = sorted(set(hand.body_chain[b]) - palm_joints)
        fingers.append(_Finger(hand.body_names[b], links, joints, b, x))
    return palm, fingers


# --------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------


def contact_candidates(
    geom: HandGeometry,
    hand: HandModel,
    n_per_link: int = 12,
    *,
    include_palm: bool = False,
    links_per_finger: int = 2,
    pad_cos: float = 0.2,
    tip_cos: float = 0.5,
    palm_cos: float = 0.7,
    pool: int = 400,
    clearance: float = 0.0,
) -> ContactCandidates:
    """Contact candidates on the pads and tips of each finger's distal links.

    Args:
        geom, hand: the hand's collision geometry and kinematic model (same MJCF).
        n_per_link: candidates per link (fewer if the link's pad/tip area is small).
        include_palm: also put `n_per_link` candidates on the palm's inner face.
        links_per_finger: how many links from the tip: 2 = distal and medial.
        pad_cos, tip_cos, palm_cos: cosines of the selection cones (module docstring).
        pool: dense samples per primitive that candidates are chosen from.
        clearance: radius (m) of the sphere that must be able to touch a candidate
            without meeting the rest of its link (step 6 above); 0 keeps every point.

    Returns:
        `ContactCandidates` in body frames, float64.
    """
    if geom.body_names != hand.body_names:
        raise ValueError("geom and hand come from different MJCFs (body names differ)")
    if n_per_link < 1:
        raise ValueError(f"n_per_link must be at least 1, got {n_per_link}")
    pools = body_pools(geom, pool)
    palm, fingers = _structure(geom, hand, pools)
    link = _link_of(hand)

    lo = np.asarray(hand.joint_lower)
    hi = np.asarray(hand.joint_upper)
    ref = np.asarray(hand.joint_ref)
    q_mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), ref)
    # All kinematics here by central differences of one jitted FK over a batch of
    # postures (q_mid, q_mid +- h e_j): one compile per hand instead of a Jacobian
    # trace per finger and surface point.
    n, h = hand.n_joints, 1e-3
    fk = jax.jit(forward_kinematics)
    E = np.eye(n) * h
    Q = np.concatenate([q_mid[None], q_mid + E, q_mid - E])
    T_all = np.asarray(fk(hand, jnp.asarray(Q, hand.joint_twists.dtype)), np.float64)
    T_mid, T_p, T_m = T_all[0], T_all[1:n + 1], T_all[n + 1:]

    def world(b: int, x: np.ndarray) -> np.ndarray:
        return x @ T_mid[b, :3, :3].T + T_mid[b, :3, 3]

    def moved(T: np.ndarray, b: int, x: np.ndarray) -> np.ndarray:
        return x @ np.swapaxes(T[..., b, :3, :3], -1, -2) + T[..., b, None, :3, 3]

    tips = np.array([world(f.tip_body, f.tip_point[None])[0] for f in fingers])
    centre = tips.mean(axis=0)
    q_dot = np.zeros(n)
    for f, x in zip(fingers, tips):
        p = f.tip_point[None]
        J = (moved(T_p, f.tip_body, p) - moved(T_m, f.tip_body, p))[:, 0] / (2 * h)  # (n, 3)
        mask = np.zeros(n)
        mask[f.joints] = 1.0
        q_dot -= mask * (J @ (x - centre))

    # Velocity of every body under the closing motion (the same FK batch, reused).
    step = h / max(float(np.abs(q_dot).max()), 1e-300)
    Q2 = np.broadcast_to(q_mid, Q.shape).copy()
    Q2[0], Q2[1] = q_mid + step * q_dot, q_mid - step * q_dot
    T2 = np.asarray(fk(hand, jnp.asarray(Q2, hand.joint_twists.dtype)), np.float64)
    T_plus, T_minus = T2[0], T2[1]

    def velocity(b: int, x: np.ndarray) -> np.ndarray:
        xp = x @ T_plus[b, :3, :3].T + T_plus[b, :3, 3]
        xm = x @ T_minus[b, :3, :3].T + T_minus[b, :3, 3]
        return (xp - xm) / (2 * step)

    palm_bodies = sorted({b for _, b, p, _ in pools if link[b] == palm and len(p)})
    if palm_bodies:
        palm_centre = np.concatenate(
            [world(b, p) for _, b, p, _ in pools if b in palm_bodies]).mean(axis=0)
    else:  # no palm geometry: the fingers' common base
        palm_centre = np.mean([T_mid[f.links[0], :3, 3] for f in fingers], axis=0)

    # The palm's inner face (step 5): palm surface points whose normal is within
    # arccos(palm_cos) of the direction from the palm's centroid to the grasp centre.
    # Its centroid orients the pads; its points are the optional palm candidates.
    u = centre - palm_centre
    u /= max(np.linalg.norm(u), 1e-12)
    palm_inner = {}
    for b in palm_bodies:
        P = np.concatenate([p for _, bb, p, _ in pools if bb == b])
        N = np.concatenate([n for _, bb, _, n in pools if bb == b])
        sel = (N @ T_mid[b, :3, :3].T) @ u >= palm_cos
        if sel.any():
            palm_inner[b] = (P[sel], N[sel])
    inner_centre = (np.concatenate([world(b, P) for b, (P, _) in palm_inner.items()]).mean(axis=0)
                    if palm_inner else palm_centre)

    T0 = np.asarray(hand.T_root_body0)
    pts, nrm, body, finger, kind = [], [], [], [], []
    prims = _primitives(geom)

    def _clear(b: int, P: np.ndarray, N: np.ndarray) -> np.ndarray:
        # Step 6: a sphere of radius `clearance` touching each point from outside
        # overlaps no primitive of the point's link by more than 0.5 mm.
        C = world(b, P + clearance * N)
        d = np.full(len(P), np.inf)
        for bb in {bb for _, bb, _, _ in pools if link[bb] == link[b]}:
            xl = (C - T_mid[bb, :3, 3]) @ T_mid[bb, :3, :3]
            d = np.minimum(d, body_sdf_np(geom, bb, xl, prims=prims))
        return d >= clearance - 5e-4

    def add(b: int, p: np.ndarray, n: np.ndarray, f: int, k: list[str]) -> None:
        idx = farthest_point_sampling(p, n_per_link)
        pts.append(p[idx])
        nrm.append(n[idx])
        body.extend([b] * len(idx))
        finger.extend([f] * len(idx))
        kind.extend(k[i] for i in idx)

    for fi, f in enumerate(fingers):
        distal = f.links[-1]
        # Tip direction in world (reference posture), from the distal link's origin.
        t_world = (T0[f.tip_body, :3, :3] @ f.tip_point + T0[f.tip_body, :3, 3]
                   - (T0[distal, :3, 3] if distal >= 0 else np.zeros(3)))
        for lk in f.links[-links_per_finger:]:
            for b in sorted({b for _, b, p, _ in pools if link[b] == lk and len(p)}):
                P = np.concatenate([p for _, bb, p, _ in pools if bb == b])
                N = np.concatenate([n for _, bb, _, n in pools if bb == b])
                nw = N @ T_mid[b, :3, :3].T
                v = velocity(b, P)
                vn = np.linalg.norm(v, axis=1)
                pad = (nw * v).sum(1) >= pad_cos * np.maximum(vn, 1e-12)
                pad &= vn > 1e-12
                # ... and faces the palm (drops sideways-moving surfaces of fingers whose
                # closing motion includes abduction towards the grasp centre).
                pad &= (nw * (palm_centre - world(b, P))).sum(1) > 0
                # ... and faces the palm's inner face: with a wide cone the outer faces
                # of links beside the palm (the Robotiq 2F-85's spring links) still
                # face the palm's centroid but look away from where the object sits.
                pad &= (nw * (inner_centre - world(b, P))).sum(1) > 0
                tip = np.zeros(len(P), bool)
                if lk == distal:
                    # Tip direction expressed in body b's frame at the reference posture.
                    t_b = T0[b, :3, :3].T @ t_world
                    t_b /= max(np.linalg.norm(t_b), 1e-12)
                    tip = N @ t_b >= tip_cos
                sel = pad | tip
                if clearance > 0:
                    clear = _clear(b, P, N)
                    if (sel & clear).any():
                        sel &= clear
                if sel.any():
                    labels = ["tip" if tip[i] else "pad" for i in np.flatnonzero(sel)]
                    add(b, P[sel], N[sel], fi, labels)
    if include_palm:
        for b, (P, N) in palm_inner.items():
            add(b, P, N, -1, ["palm"] * len(P))
    if not pts:
        raise ValueError(
            f"{geom.source}: no surface of the fingers' distal links faces the closing "
            "direction; pass candidates with contact_candidates_from_arrays"
        )
    return ContactCandidates(
        points=jnp.asarray(np.concatenate(pts)),
        normals=jnp.asarray(np.concatenate(nrm)),
        body=tuple(body),
        finger=tuple(finger),
        kind=tuple(kind),
        finger_names=tuple(f.name for f in fingers),
        body_names=hand.body_names,
    )


# --------------------------------------------------------------------------------------
# User-supplied candidates
# --------------------------------------------------------------------------------------


def contact_candidates_from_arrays(
    hand: HandModel,
    bodies: Any,
    points: Any,
    normals: Any,
    *,
    fingers: Any = None,
) -> ContactCandidates:
    """Candidates given by the user.

    Args:
        hand: the hand the candidates belong to.
        bodies: M body names or indices.
        points: (M, 3) points in their bodies' frames.
        normals: (M, 3) outward normals (normalised here; zero normals are an error).
        fingers: optional M finger labels (strings); default: the body names.
    """
    idx = tuple(hand.body_index(b) for b in bodies)
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    M = len(idx)
    if P.shape != (M, 3) or N.shape != (M, 3):
        raise ValueError(
            f"points and normals must have shape ({M}, 3) for {M} bodies, got "
            f"{P.shape} and {N.shape}"
        )
    if not (np.isfinite(P).all() and np.isfinite(N).all()):
        raise ValueError("candidate points and normals must be finite")
    nn = np.linalg.norm(N, axis=1)
    if (nn < 1e-12).any():
        raise ValueError(f"candidate normals {np.flatnonzero(nn < 1e-12).tolist()} are zero")
    labels = [hand.body_names[b] for b in idx] if fingers is None else [str(f) for f in fingers]
    if len(labels) != M:
        raise ValueError(f"fingers must have {M} labels, got {len(labels)}")
    names = tuple(dict.fromkeys(labels))
    return ContactCandidates(
        points=jnp.asarray(P),
        normals=jnp.asarray(N / nn[:, None]),
        body=idx,
        finger=tuple(names.index(f) for f in labels),
        kind=("user",) * M,
        finger_names=names,
        body_names=hand.body_names,
    )


def save_contact_candidates(cands: ContactCandidates, path: str | os.PathLike) -> None:
    """Write candidates as JSON: ``{"bodies": [...], "points": [[x, y, z], ...],
    "normals": [...], "fingers": [...]}`` (body names, body-frame coordinates)."""
    data = {
        "bodies": list(cands.link_names),
        "points": np.asarray(cands.points).tolist(),
        "normals": np.asarray(cands.normals).tolist(),
        "fingers": [cands.finger_names[f] if f >= 0 else "palm" for f in cands.finger],
    }
    with open(path, "w") as fh:
        json.dump(data, fh, indent=1)


def load_contact_candidates(path: str | os.PathLike, hand: HandModel) -> ContactCandidates:
    """Read candidates from the JSON format of `save_contact_candidates` (``fingers``
    optional)."""
    try:
        with open(path) as fh:
            data = json.load(fh)
    except json.JSONDecodeError as e:
        raise ValueError(f"{os.fspath(path)!r} is not valid JSON: {e}") from None
    missing = [k for k in ("bodies", "points", "normals") if k not in data]
    if not isinstance(data, dict) or missing:
        raise ValueError(
            f"{os.fspath(path)!r}: a candidates file is a JSON object with keys 'bodies' "
            f"(body names), 'points' and 'normals' (lists of [x, y, z] in body frames); "
            f"missing {missing}"
        )
    return contact_candidates_from_arrays(hand, data["bodies"], data["points"],
                                          data["normals"], fingers=data.get("fingers"))
