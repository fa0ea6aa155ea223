"""Collision primitives of a hand, extracted from its MJCF (the `HandGeometry` pytree).

Every collision geom of the hand (``contype | conaffinity != 0``, or named in an explicit
``<pair>``) becomes one capsule, box, sphere or convex polytope (a *hull*) fixed in the
frame of its body. Body frames
are those of `forward_kinematics` (MuJoCo's ``xpos``/``xmat``), so a geom's local pose is
``T_body^-1 T_geom`` at ``qpos0``.

Approximations (MuJoCo type -> jaxgrasp primitive):
    sphere, capsule, box: exact.
    cylinder (radius r, half-height h): h >= r -> capsule (r, h - r), whose caps reach
        the cylinder's end faces on the axis and lose the rims (at most r(1 - 1/sqrt 2)
        inside the rim edge); h < r (a disc) -> box (r, r, h), whose corners stick out
        by r(sqrt 2 - 1) in the disc plane. Both keep the length and the radius.
    mesh with ``mesh="hull"``: MuJoCo collides a mesh geom as the convex hull of
        its vertices. jaxgrasp bounds that hull by a polytope of `HULL_PLANES` support
        planes: the hull's largest faces (coplanar triangles merged), then evenly spread
        directions, each plane moved out to touch the hull. Signed distances (max over
        planes: exact inside the polytope, a lower bound outside), surface samples and
        contact candidates all use that one polytope, so that penetration and contact
        terms agree. Measured on the Shadow and LEAP fingertip meshes, the hull's surface
        lies 0.13-0.33 mm (mean; 0.9-1.5 mm p95) inside the polytope with 32 planes,
        against 1.0-1.5 mm (2.4-3.9 mm p95) inside the bounding box used before.
        (Candidates on the exact hull with the polytope for penetration put the two in
        conflict: measured on Shadow, 36% of the grasps left the dense object samples
        more than 1 mm inside the polytope.) Not the default: in physics it held more
        synthesized Shadow grasps (71% / 42% on the soup can / mustard bottle against
        67% / 34%) but fewer LEAP grasps (48% / 22% against 72% / 47%), with LEAP's
        contacts more often left > 2 mm off the object (experiments/bench_synthesis.py
        --hand-mesh hull bounding).
    ellipsoid, and mesh (default, ``mesh="bounding"``): the smallest-volume *bounding*
        primitive of its points among {oriented box, capsule along the longest axis,
        sphere}. Mesh vertices are stored by MuJoCo in the geom frame, which the
        compiler places at the mesh's inertia frame (principal axes), so the box is the
        vertices' axis-aligned bound in that frame (the same box as ``geom_aabb``).
        Bounding, so a mesh never penetrates an object without its primitive doing so;
        the price is padding (experiments/failure_modes.py measured the planned contacts
        on Shadow's mesh fingertips 2.6 mm mean / 4.8 mm p90 off the mesh MuJoCo collides).

Self-collision works on swept spheres (capsules) only: spheres and capsules as they are,
a hull as the capsules of its bounding primitive,
and a box with half-sizes a >= b >= c as ``round(b / c)`` (at least 1) parallel
capsules of radius c along its longest axis, spread over its middle axis (a single
capsule of a flat palm slab would bulge far out of its faces). The capsules end c short
of the box's end faces, so the box's edges are rounded with radius c.

Pairs for self-collision are static: geoms on different bodies, excluding bodies welded
together (no joint between them), parent-child pairs of welded groups (as MuJoCo's
``filterparent``, here including the group welded to the hand's root), pairs MuJoCo
filters by ``contype``/``conaffinity`` or by ``<exclude>``, and pairs that already
overlap at the reference configuration (design overlaps such as closed linkages; MoveIt's
"disable pairs in collision by default" rule). Explicit ``<pair>`` elements are kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._util import static_field as _static

from ..hand import HandModel, HandSpecError, hand_from_mujoco, resolve_hand_spec
from ._distance import _segment_distance

__all__ = ["HandGeometry", "hand_geometry"]




@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class HandGeometry:
    """Collision primitives of a hand, grouped by type, in their bodies' frames.

    Array leaves (Nc capsules, Nb boxes, Ns spheres, Nq self-collision capsules):
        capsule_T: (Nc, 4, 4) pose of each capsule in its body frame; the capsule's
            axis is its local z.
        capsule_size: (Nc, 2) radius, half-length of the axis segment.
        box_T: (Nb, 4, 4) box poses in body frames.
        box_size: (Nb, 3) half-sizes along the box's local x, y, z.
        sphere_center: (Ns, 3) centres in body frames.
        sphere_radius: (Ns,).
        self_a, self_b: (Nq, 3) end points of the self-collision capsules (body frames).
        self_radius: (Nq,).
        hull_T: (Nh, 4, 4) pose of each hull's frame (the mesh geom's) in its body frame.
        hull_normal, hull_offset: (Nh, F, 3), (Nh, F) the bounding polytope of each
            hull, ``{x : hull_normal @ x <= hull_offset}`` in the hull frame (unit
            outward normals).
        hull_vert: (Nh, V, 3) the vertices of that polytope (padded by repeating the
            last one), where surface samples and contact candidates are drawn.

    Static metadata:
        capsule_body, box_body, sphere_body, self_body: body index of each primitive
            (into ``hand.body_names``); ``hull_body`` likewise.
        capsule_geom, box_geom, sphere_geom, hull_geom, self_geom: the MuJoCo geom id it
            came from.
        self_pairs: (i, j) index pairs into the self-collision capsules, i < j.
        geom_ids, geom_kinds: every collision geom of the MJCF and what it became, e.g.
            ``"mesh->hull"``, ``"mesh->box"``, ``"cylinder->capsule"``, ``"box"``.
        geom_names: names of those geoms (``geom<id>`` when unnamed).
        body_names: the hand's body names (to check that a geometry fits a hand).
        body_loops: body index pairs joined by a connect/weld equality (closed
            linkages, e.g. the Robotiq 2F-85's couplers and followers).
        source: where the geometry came from.
    """

    capsule_T: jax.Array
    capsule_size: jax.Array
    box_T: jax.Array
    box_size: jax.Array
    sphere_center: jax.Array
    sphere_radius: jax.Array
    self_a: jax.Array
    self_b: jax.Array
    self_radius: jax.Array
    hull_T: jax.Array
    hull_normal: jax.Array
    hull_offset: jax.Array
    hull_vert: jax.Array
    capsule_body: tuple[int, ...] = _static()
    box_body: tuple[int, ...] = _static()
    sphere_body: tuple[int, ...] = _static()
    self_body: tuple[int, ...] = _static()
    capsule_geom: tuple[int, ...] = _static()
    box_geom: tuple[int, ...] = _static()
    sphere_geom: tuple[int, ...] = _static()
    self_geom: tuple[int, ...] = _static()
    self_pairs: tuple[tuple[int, int], ...] = _static()
    geom_ids: tuple[int, ...] = _static()
    geom_kinds: tuple[str, ...] = _static()
    geom_names: tuple[str, ...] = _static()
    body_names: tuple[str, ...] = _static()
    body_loops: tuple[tuple[int, int], ...] = _static(())
    hull_body: tuple[int, ...] = _static(())
    hull_geom: tuple[int, ...] = _static(())
    source: str = _static("")

    @property
    def n_primitives(self) -> int:
        return (len(self.capsule_body) + len(self.box_body) + len(self.sphere_body)
                + len(self.hull_body))

    @property
    def n_bodies(self) -> int:
        return len(self.body_names)

    def astype(self, dtype: Any) -> HandGeometry:
        """The same geometry with its float leaves cast to `dtype`."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    def summary(self) -> str:
        """One line per MuJoCo collision geom: id, name, body, what it became."""
        rows = []
        body_of = {}
        for kind in ("capsule", "box", "sphere", "hull"):
            for g, b in zip(getattr(self, f"{kind}_geom"), getattr(self, f"{kind}_body")):
                body_of[g] = b
        for g, name, kind in zip(self.geom_ids, self.geom_names, self.geom_kinds):
            rows.append(f"{g:4d} {name:28s} {self.body_names[body_of[g]]:24s} {kind}")
        return "\n".join(rows)

    def __repr__(self) -> str:
        return (
            f"HandGeometry(source={self.source!r}, capsules={len(self.capsule_body)}, "
            f"boxes={len(self.box_body)}, spheres={len(self.sphere_body)}, "
            f"hulls={len(self.hull_body)}, "
            f"self_capsules={len(self.self_body)}, self_pairs={len(self.self_pairs)})"
        )


# --------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------


# At most this many parallel capsules per box for self-collision: thin plates (Leap's
# 2 mm brackets, the gripper's 1 mm pads) would otherwise need up to 9 and multiply the
# pair count; with the cap, such plates are covered with gaps between the capsules.
_MAX_BOX_CAPSULES = 3


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _fit_points(v: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    """Smallest-volume bounding primitive of points v (k, 3) given in a principal frame.

    Returns (kind, T_geom_prim (4, 4), size): box (a, b, c) half-sizes, capsule
    (radius, half-length) along the T's z, sphere (radius,).
    """
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    half = np.maximum(half, 1e-9)
    options: list[tuple[float, str, np.ndarray, np.ndarray]] = []
    options.append((8.0 * float(np.prod(half)), "box", _pose(np.eye(3), centre), half))
    # Capsule along the longest extent, axis through the box centre.
    k = int(np.argmax(half))
    i, j = [a for a in range(3) if a != k]
    R = np.eye(3)[:, [i, j, k]]  # columns: new x, y, z (z = longest axis)
    if np.linalg.det(R) < 0:
        R[:, 0] = -R[:, 0]
    d = v - centre
    rho = np.hypot(d[:, i], d[:, j])
    r = float(rho.max())
    z = np.abs(d[:, k])
    hl = float(np.max(z - np.sqrt(np.maximum(r * r - rho * rho, 0.0))))
    hl = max(hl, 0.0)
    options.append((np.pi * r * r * (2.0 * hl + 4.0 / 3.0 * r), "capsule",
                    _pose(R, centre), np.array([r, hl])))
    rs = float(np.linalg.norm(d, axis=1).max())
    options.append((4.0 / 3.0 * np.pi * rs**3, "sphere", _pose(np.eye(3), centre),
                    np.array([rs])))
    _, kind, T, size = min(options, key=lambda o: o[0])
    return kind, T, size


HULL_PLANES = 32  # support planes of a mesh hull's bounding polytope
_HULL_FACE_SHARE = 0.5  # at most this share of them from the hull's own largest faces
_HULL_PLANE_SEPARATION = np.cos(np.radians(12.0))  # no two planes closer than 12 degrees


def _fibonacci_dirs(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def convex_hull_mesh(v: np.ndarray):
    """The convex hull of points v (k, 3) as a trimesh.Trimesh (what MuJoCo collides)."""
    import trimesh

    if len(v) < 4 or np.linalg.matrix_rank(v[1:] - v[0], tol=1e-9) < 3:
        raise ValueError(f"a mesh hull needs 4 points not in a plane, got {len(v)}")
    return trimesh.convex.convex_hull(np.asarray(v, np.float64))


def hull_planes(v: np.ndarray, n_planes: int = HULL_PLANES) -> tuple[np.ndarray, np.ndarray]:
    """Bounding polytope of points v (k, 3): (normals (F, 3), offsets (F,)) with
    ``normals @ x <= offsets`` for every x in the hull and F = n_planes.

    Planes: the hull's largest faces first (coplanar triangles merged, area-ordered, up to
    half of the planes), then Fibonacci directions, skipping any direction within 12
    degrees of a plane already taken; every plane is a support plane (its offset is the
    largest ``n . v``), so the polytope touches the hull on each of them.
    """
    if n_planes < 4:
        raise ValueError(f"n_planes must be at least 4 (a tetrahedron), got {n_planes}")
    hull = convex_hull_mesh(v)
    fn, fa = np.asarray(hull.face_normals), np.asarray(hull.area_faces)
    key, inv = np.unique(np.round(fn, 3), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    area = np.bincount(inv, fa, minlength=len(key))
    merged = np.zeros((len(key), 3))
    np.add.at(merged, inv, fn * fa[:, None])
    merged /= np.maximum(np.linalg.norm(merged, axis=1, keepdims=True), 1e-300)
    chosen: list[np.ndarray] = []

    def far(u: np.ndarray) -> bool:
        return all(float(u @ c) < _HULL_PLANE_SEPARATION for c in chosen)

    for k in np.argsort(-area, kind="stable"):
        if len(chosen) >= int(n_planes * _HULL_FACE_SHARE):
            break
        if far(merged[k]):
            chosen.append(merged[k])
    m = 4 * n_planes
    while len(chosen) < n_planes:
        for u in _fibonacci_dirs(m):
            if len(chosen) >= n_planes:
                break
            if far(u):
                chosen.append(u)
        m *= 2  # (only for large n_planes: the spacing rule left too few directions)
        if m > 64 * n_planes:
            chosen.extend([chosen[0]] * (n_planes - len(chosen)))  # repeats are harmless
    N = np.array(chosen[:n_planes])
    hv = np.asarray(hull.vertices)
    return N, (hv @ N.T).max(axis=0)


def polytope_vertices(N: np.ndarray, off: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Vertices (V, 3) of the bounded polytope ``{x : N x <= off}``; ``inside``: points
    whose mean lies strictly inside it (e.g. the vertices of the hull it bounds)."""
    from scipy.spatial import HalfspaceIntersection

    c = np.asarray(inside, np.float64).mean(axis=0)
    hs = HalfspaceIntersection(np.concatenate([N, -off[:, None]], axis=1), c)
    return np.unique(np.round(hs.intersections, 12), axis=0)


def _ellipsoid_points(abc: np.ndarray, n: int = 24) -> np.ndarray:
    u = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    w = np.linspace(0.0, np.pi, n)
    U, W = np.meshgrid(u, w)
    pts = np.stack([np.cos(U) * np.sin(W), np.sin(U) * np.sin(W), np.cos(W)], -1)
    return pts.reshape(-1, 3) * abc


def _box_to_capsules(T: np.ndarray, half: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Self-collision capsules (a, b, radius) covering a box (see the module docstring)."""
    order = np.argsort(half)[::-1]  # longest, middle, shortest
    la, lb, lc = half[order]
    ax, bx = T[:3, order[0]], T[:3, order[1]]
    centre = T[:3, 3]
    n = min(max(1, int(round(lb / lc))), _MAX_BOX_CAPSULES)
    offsets = np.linspace(-(lb - lc), lb - lc, n) if n > 1 else np.zeros(1)
    seg = max(la - lc, 0.0)
    out = []
    for o in offsets:
        c = centre + o * bx
        out.append((c - seg * ax, c + seg * ax, float(lc)))
    return out


# --------------------------------------------------------------------------------------
# Extraction
# --------------------------------------------------------------------------------------


def _mjmodel(spec_or_mjmodel: Any) -> tuple[Any, str]:
    import mujoco  # lazy

    if type(spec_or_mjmodel).__name__ == "MjModel":
        return spec_or_mjmodel, "MjModel"
    path = resolve_hand_spec(spec_or_mjmodel)
    try:
        return mujoco.MjModel.from_xml_path(path), os.fspath(spec_or_mjmodel)
    except ValueError as e:
        raise HandSpecError(f"MuJoCo could not compile {path!r}: {e}") from None


def hand_geometry(
    spec_or_mjmodel: Any,
    hand: HandModel | None = None,
    *,
    prune_samples: int = 256,
    prune_margin: float = 0.01,
    mesh: str = "bounding",
    hull_planes_per_mesh: int = HULL_PLANES,
) -> HandGeometry:
    """Collision primitives of a hand from its MJCF.

    Args:
        spec_or_mjmodel: a hand spec as for `load_hand` (built-in name,
            ``"menagerie:<robot>/<entry>"``, MJCF path) or a compiled ``mujoco.MjModel``.
        hand: the `HandModel` of the same MJCF (loaded from it when None); used to
            check that bodies match.
        prune_samples: self-collision pairs that stay farther apart than
            `prune_margin` in all of this many random postures (uniform within the
            joint limits, seed 0, plus the reference and mid-range postures) are
            dropped, as MoveIt's setup assistant drops "never in collision" pairs; 0
            keeps every pair the filters allow. Bounds the pair count for hands with
            many small geoms (Leap: 71 boxes).
        prune_margin: metres, see `prune_samples`.

    Returns:
        A float64 `HandGeometry` (``.astype(jnp.float32)`` for float32 work).

    Raises:
        HandSpecError: no collision geoms, geom types that cannot be approximated
            (plane, height field, SDF), or a `hand` from another MJCF.
    """
    import mujoco  # lazy

    if mesh not in ("hull", "bounding"):
        raise ValueError(f"mesh must be 'hull' or 'bounding', got {mesh!r}")
    m, source = _mjmodel(spec_or_mjmodel)
    if hand is None:
        hand = hand_from_mujoco(m, name=source, source=source)
    if m.nbody - 1 != hand.n_bodies:
        raise HandSpecError(
            f"{source}: the MJCF has {m.nbody - 1} bodies but the hand model has "
            f"{hand.n_bodies}; pass the HandModel loaded from the same MJCF"
        )
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    obj, gt = mujoco.mjtObj, mujoco.mjtGeom

    def name(kind: Any, i: int, prefix: str) -> str:
        s = mujoco.mj_id2name(m, kind, i)
        return s if s else f"{prefix}{i}"

    in_pair = {int(g) for g in np.asarray(m.pair_geom1).ravel()} | {
        int(g) for g in np.asarray(m.pair_geom2).ravel()
    }
    ids = [g for g in range(m.ngeom)
           if (int(m.geom_contype[g]) | int(m.geom_conaffinity[g])) != 0 or g in in_pair]
    ids = [g for g in ids if int(m.geom_bodyid[g]) > 0]  # world geoms are not the hand
    if not ids:
        raise HandSpecError(
            f"{source}: the MJCF has no collision geoms (every geom has contype = "
            "conaffinity = 0, i.e. is visual only). jaxgrasp needs the hand's collision "
            "geometry: give the collision geoms nonzero contype/conaffinity (e.g. "
            "contype=\"1\" conaffinity=\"1\") or add primitive collision geoms to the links."
        )

    prims: dict[str, list[tuple[int, int, np.ndarray, np.ndarray]]] = {
        "capsule": [], "box": [], "sphere": []}
    hulls: list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple]] = []
    kinds: list[str] = []
    for g in ids:
        b = int(m.geom_bodyid[g])
        t = int(m.geom_type[g])
        T_wb = _pose(d.xmat[b].reshape(3, 3), d.xpos[b])
        T_wg = _pose(d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g])
        T_bg = np.linalg.solve(T_wb, T_wg)
        size = np.array(m.geom_size[g], dtype=np.float64)
        if t == int(gt.mjGEOM_SPHERE):
            kind, T, sz = "sphere", np.eye(4), size[:1]
            label = "sphere"
        elif t == int(gt.mjGEOM_CAPSULE):
            kind, T, sz = "capsule", np.eye(4), size[:2]
            label = "capsule"
        elif t == int(gt.mjGEOM_BOX):
            kind, T, sz = "box", np.eye(4), size[:3]
            label = "box"
        elif t == int(gt.mjGEOM_CYLINDER):
            r, h = size[0], size[1]
            if h >= r:
                kind, T, sz = "capsule", np.eye(4), np.array([r, h - r])
            else:
                kind, T, sz = "box", np.eye(4), np.array([r, r, h])
            label = f"cylinder->{kind}"
        elif t in (int(gt.mjGEOM_ELLIPSOID), int(gt.mjGEOM_MESH)):
            if t == int(gt.mjGEOM_MESH):
                mid = int(m.geom_dataid[g])
                a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
                v = np.asarray(m.mesh_vert[a:a + n], dtype=np.float64)
                src = "mesh"
            else:
                v = _ellipsoid_points(size[:3])
                src = "ellipsoid"
            kind, T, sz = _fit_points(v)
            label = f"{src}->{kind}"
            if src == "mesh" and mesh == "hull":
                try:
                    N, off = hull_planes(v, hull_planes_per_mesh)
                    hv = polytope_vertices(N, off, np.asarray(convex_hull_mesh(v).vertices))
                except (ValueError, RuntimeError) as e:  # (Qhull errors are RuntimeErrors)
                    raise HandSpecError(
                        f"{source}: mesh geom {name(obj.mjOBJ_GEOM, g, 'geom')!r} on body "
                        f"{name(obj.mjOBJ_BODY, b, 'body')!r}: {e}; fix the mesh or pass "
                        "mesh='bounding'") from None
                # self-collision keeps the bounding primitive's capsules
                hulls.append((g, b - 1, T_bg, N, off, hv, (kind, T_bg @ T, sz)))
                kinds.append("mesh->hull")
                continue
        else:
            tname = {int(v): k for k, v in gt.__members__.items()}.get(t, str(t))
            raise HandSpecError(
                f"{source}: collision geom {name(obj.mjOBJ_GEOM, g, 'geom')!r} on body "
                f"{name(obj.mjOBJ_BODY, b, 'body')!r} has type {tname}, which jaxgrasp "
                "cannot turn into a capsule/box/sphere; make it visual only (contype=0 "
                "conaffinity=0) or replace it with a primitive or mesh geom"
            )
        prims[kind].append((g, b - 1, T_bg @ T, sz))
        kinds.append(label)

    def stack(kind: str, width: int) -> tuple[np.ndarray, np.ndarray, tuple, tuple]:
        rows = prims[kind]
        T = np.array([r[2] for r in rows]).reshape(len(rows), 4, 4)
        S = np.array([r[3] for r in rows]).reshape(len(rows), width)
        return T, S, tuple(r[1] for r in rows), tuple(r[0] for r in rows)

    cT, cS, cB, cG = stack("capsule", 2)
    bT, bS, bB, bG = stack("box", 3)
    sT, sS, sB, sG = stack("sphere", 1)

    # Self-collision capsules in body frames: every primitive, a hull as its bounding
    # primitive, in the same order as with mesh="bounding" (the same pairs).
    selfp = {k: list(v) for k, v in prims.items()}
    for g, b, _, _, _, _, (kind, T, sz) in hulls:
        selfp[kind].append((g, b, T, sz))
    for k in selfp:
        selfp[k].sort(key=lambda r: r[0])  # geom order
    qa, qb, qr, qbody, qgeom = [], [], [], [], []
    for g, b, T, sz in selfp["capsule"]:
        ax = T[:3, 2] * sz[1]
        qa.append(T[:3, 3] - ax)
        qb.append(T[:3, 3] + ax)
        qr.append(sz[0])
        qbody.append(b)
        qgeom.append(g)
    for g, b, T, sz in selfp["box"]:
        for a_, b_, r_ in _box_to_capsules(T, sz):
            qa.append(a_)
            qb.append(b_)
            qr.append(r_)
            qbody.append(b)
            qgeom.append(g)
    for g, b, T, sz in selfp["sphere"]:
        qa.append(T[:3, 3])
        qb.append(T[:3, 3])
        qr.append(sz[0])
        qbody.append(b)
        qgeom.append(g)
    qa_, qb_ = np.array(qa).reshape(-1, 3), np.array(qb).reshape(-1, 3)
    qr_ = np.array(qr, dtype=np.float64)

    pairs = _self_pairs(m, hand, qa_, qb_, qr_, tuple(qbody), tuple(qgeom))
    if prune_samples > 0 and pairs:
        pairs = _prune_pairs(m, hand, qa_, qb_, qr_, tuple(qbody), pairs, prune_samples,
                             prune_margin)

    loops = []
    for e in range(m.neq):
        if int(m.eq_type[e]) in (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)):
            b1, b2 = int(m.eq_obj1id[e]) - 1, int(m.eq_obj2id[e]) - 1
            if int(m.eq_objtype[e]) == int(obj.mjOBJ_BODY) and b1 >= 0 and b2 >= 0:
                loops.append((b1, b2))

    F = hull_planes_per_mesh
    V = max([len(h[5]) for h in hulls], default=1)
    hull_vert = np.zeros((len(hulls), V, 3))
    for k, h in enumerate(hulls):
        hull_vert[k] = h[5][np.minimum(np.arange(V), len(h[5]) - 1)]  # pad: repeat last
    return HandGeometry(
        hull_T=jnp.asarray(np.array([h[2] for h in hulls]).reshape(len(hulls), 4, 4)),
        hull_normal=jnp.asarray(np.array([h[3] for h in hulls]).reshape(len(hulls), F, 3)),
        hull_offset=jnp.asarray(np.array([h[4] for h in hulls]).reshape(len(hulls), F)),
        hull_vert=jnp.asarray(hull_vert),
        hull_body=tuple(h[1] for h in hulls),
        hull_geom=tuple(h[0] for h in hulls),
        capsule_T=jnp.asarray(cT),
        capsule_size=jnp.asarray(cS),
        box_T=jnp.asarray(bT),
        box_size=jnp.asarray(bS),
        sphere_center=jnp.asarray(sT[:, :3, 3]),
        sphere_radius=jnp.asarray(sS[:, 0]),
        self_a=jnp.asarray(qa_),
        self_b=jnp.asarray(qb_),
        self_radius=jnp.asarray(qr_),
        capsule_body=cB,
        box_body=bB,
        sphere_body=sB,
        self_body=tuple(qbody),
        capsule_geom=cG,
        box_geom=bG,
        sphere_geom=sG,
        self_geom=tuple(qgeom),
        self_pairs=pairs,
        geom_ids=tuple(ids),
        geom_kinds=tuple(kinds),
        geom_names=tuple(name(obj.mjOBJ_GEOM, g, "geom") for g in ids),
        body_names=hand.body_names,
        body_loops=tuple(loops),
        source=source,
    )


def _self_pairs(m: Any, hand: HandModel, qa: np.ndarray, qb: np.ndarray, qr: np.ndarray,
                qbody: tuple[int, ...], qgeom: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
    """Static self-collision pairs of capsules (see the module docstring for the rules)."""
    weld = [int(m.body_weldid[b + 1]) for b in range(hand.n_bodies)]  # MuJoCo ids
    parent_weld = [int(m.body_weldid[m.body_parentid[w]]) for w in range(m.nbody)]
    excluded = set()
    for sig in np.asarray(m.exclude_signature).ravel():
        b1, b2 = int(sig) >> 16, int(sig) & 0xFFFF
        excluded.add((min(b1, b2), max(b1, b2)))
    explicit = set()
    for g1, g2 in zip(np.asarray(m.pair_geom1).ravel(), np.asarray(m.pair_geom2).ravel()):
        explicit.add((min(int(g1), int(g2)), max(int(g1), int(g2))))
    # World poses at the reference configuration, for the initial-overlap rule.
    T0 = np.asarray(hand.T_root_body0)
    A = np.einsum("kij,kj->ki", T0[list(qbody), :3, :3], qa) + T0[list(qbody), :3, 3]
    B = np.einsum("kij,kj->ki", T0[list(qbody), :3, :3], qb) + T0[list(qbody), :3, 3]
    n = len(qbody)
    iu, ju = np.triu_indices(n, k=1)
    gap = _segment_distance(A[iu], B[iu], A[ju], B[ju], xp=np) - (qr[iu] + qr[ju])
    overlapping = {(qgeom[i], qgeom[j]) for i, j, g_ in zip(iu, ju, gap) if g_ < 0}
    pairs = []
    for i, j in zip(iu.tolist(), ju.tolist()):
        bi, bj = qbody[i], qbody[j]
        gi, gj = qgeom[i], qgeom[j]
        if (min(gi, gj), max(gi, gj)) in explicit:
            pairs.append((i, j))
            continue
        wi, wj = weld[bi], weld[bj]
        if wi == wj or parent_weld[wi] == wj or parent_weld[wj] == wi:
            continue
        if (min(bi + 1, bj + 1), max(bi + 1, bj + 1)) in excluded:
            continue
        ct = (int(m.geom_contype[gi]) & int(m.geom_conaffinity[gj])) | (
            int(m.geom_contype[gj]) & int(m.geom_conaffinity[gi]))
        if ct == 0:
            continue
        if (gi, gj) in overlapping:
            continue  # overlapping by design at the reference configuration
        pairs.append((i, j))
    return tuple(pairs)


def _prune_pairs(m: Any, hand: HandModel, qa: np.ndarray, qb: np.ndarray, qr: np.ndarray,
                 qbody: tuple[int, ...], pairs: tuple[tuple[int, int], ...],
                 n_samples: int, margin: float) -> tuple[tuple[int, int], ...]:
    """Drop pairs that never come within `margin` in sampled postures (MuJoCo FK: the
    same body frames as `forward_kinematics`, without a JAX compile at load time)."""
    import mujoco

    lo = np.asarray(hand.joint_lower)
    hi = np.asarray(hand.joint_upper)
    ref = np.asarray(hand.joint_ref)
    lo = np.where(np.isfinite(lo), lo, ref - np.pi)
    hi = np.where(np.isfinite(hi), hi, ref + np.pi)
    rng = np.random.default_rng(0)
    q = np.concatenate([ref[None], 0.5 * (lo + hi)[None],
                        lo + (hi - lo) * rng.random((n_samples, hand.n_joints))])
    d = mujoco.MjData(m)
    body = np.asarray(qbody) + 1
    T = np.zeros((len(q), len(body), 4, 4))
    for s in range(len(q)):
        d.qpos[:] = q[s]
        mujoco.mj_kinematics(m, d)
        T[s, :, :3, :3] = d.xmat[body].reshape(-1, 3, 3)
        T[s, :, :3, 3] = d.xpos[body]
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    A = np.einsum("sqij,qj->sqi", T[..., :3, :3], qa) + T[..., :3, 3]
    B = np.einsum("sqij,qj->sqi", T[..., :3, :3], qb) + T[..., :3, 3]
    closest = np.full(len(pairs), np.inf)
    for start in range(0, len(q), 32):
        sl = slice(start, start + 32)
        dist = _segment_distance(A[sl, i], B[sl, i], A[sl, j], B[sl, j], xp=np)
        closest = np.minimum(closest, (dist - (qr[i] + qr[j])).min(axis=0))
    return tuple(p for p, c in zip(pairs, closest) if c < margin)
