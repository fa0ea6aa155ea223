"""Static surface samples on the hand's collision primitives (body frames).

Samples are drawn deterministically: a dense area-proportional pool on each primitive
(Fibonacci spheres for round parts, grids on flat faces and cylinder walls, seeded
area-weighted points on the triangles of a mesh's exact convex hull), points
inside another primitive of the same body removed (they cannot touch anything first),
then thinned by farthest-point sampling to the requested count.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._geometry import HandGeometry, _fibonacci_dirs

__all__ = ["SurfaceSamples", "CoreSamples", "hand_surface_points", "hand_core_points", "samples_world"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SurfaceSamples:
    """Points with outward normals on the hand's surface, in their bodies' frames.

    Attributes:
        points: (P, 3) body-frame points.
        normals: (P, 3) outward unit normals (body frame).
        body: (P,) static body index of each point.
    """

    points: jax.Array
    normals: jax.Array
    body: tuple[int, ...] = field(metadata=dict(static=True))

    def __len__(self) -> int:
        return len(self.body)


_fibonacci = _fibonacci_dirs  # n evenly spread unit vectors


def _grid(n: int, a: float, b: float) -> np.ndarray:
    """About n cell centres on [-a, a] x [-b, b], square-ish cells."""
    na = max(1, int(round(np.sqrt(n * a / max(b, 1e-12)))))
    nb = max(1, int(round(n / na)))
    u = (np.arange(na) + 0.5) / na * 2 * a - a
    v = (np.arange(nb) + 0.5) / nb * 2 * b - b
    U, V = np.meshgrid(u, v, indexing="ij")
    return np.stack([U.ravel(), V.ravel()], axis=-1)


def primitive_pool(kind: str, size: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """About n surface points and outward normals on a primitive, in its own frame."""
    if kind == "sphere":
        u = _fibonacci(max(n, 4))
        return size[0] * u, u
    if kind == "capsule":
        r, h = float(size[0]), float(size[1])
        a_side, a_caps = 4.0 * np.pi * r * h, 4.0 * np.pi * r * r
        n_caps = max(8, int(round(n * a_caps / (a_side + a_caps))))
        u = _fibonacci(n_caps)
        pts = r * u + np.where(u[:, 2:] >= 0, 1.0, -1.0) * np.array([0.0, 0.0, h])
        nrm = [u]
        out = [pts]
        if h > 0:
            g = _grid(max(n - n_caps, 4), np.pi * r, h)
            ang = g[:, 0] / r
            ring = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1)
            out.append(r * ring + np.stack([0 * ang, 0 * ang, g[:, 1]], axis=-1))
            nrm.append(ring)
        return np.concatenate(out), np.concatenate(nrm)
    if kind == "box":
        half = np.asarray(size, np.float64)
        areas = [half[(k + 1) % 3] * half[(k + 2) % 3] for k in range(3)]
        total = 2 * sum(areas)
        pts, nrm = [], []
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            g = _grid(max(1, int(round(n * areas[k] / total))), half[i], half[j])
            for s in (-1.0, 1.0):
                p = np.zeros((len(g), 3))
                p[:, i], p[:, j], p[:, k] = g[:, 0], g[:, 1], s * half[k]
                nn = np.zeros((len(g), 3))
                nn[:, k] = s
                pts.append(p)
                nrm.append(nn)
        return np.concatenate(pts), np.concatenate(nrm)
    if kind == "hull":
        return _hull_pool(size[2], n)
    raise ValueError(f"unknown primitive {kind!r}")


def _hull_pool(vert: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """About n points on the exact convex hull of ``vert`` (area-weighted over its
    triangles, seed 0) with the faces' outward normals."""
    from ._geometry import convex_hull_mesh

    hull = convex_hull_mesh(np.unique(np.asarray(vert, np.float64), axis=0))
    tri = np.asarray(hull.triangles)  # (T, 3, 3)
    area = np.asarray(hull.area_faces)
    rng = np.random.default_rng(0)
    face = rng.choice(len(tri), size=max(n, 4), p=area / area.sum())
    u, v = rng.random((2, len(face)))
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    t = tri[face]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts, np.asarray(hull.face_normals)[face]


def _hull_area(vert: np.ndarray) -> float:
    from ._geometry import convex_hull_mesh

    return float(convex_hull_mesh(np.unique(np.asarray(vert, np.float64), axis=0)).area)


def farthest_point_sampling(x: np.ndarray, k: int) -> np.ndarray:
    """Indices of k points of x (m, 3) spread by greedy farthest-point sampling, starting
    from the point farthest from the centroid (deterministic)."""
    m = len(x)
    if k >= m:
        return np.arange(m)
    idx = [int(np.argmax(np.linalg.norm(x - x.mean(0), axis=1)))]
    d = np.linalg.norm(x - x[idx[0]], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(x - x[i], axis=1))
    return np.array(idx)


def _primitives(geom: HandGeometry) -> list[tuple[str, int, np.ndarray, Any]]:
    """(kind, body, T_body_prim, size) of every primitive, in capsule, box, sphere, hull
    order; a hull's size is (normals (F, 3), offsets (F,), vertices (V, 3))."""
    out = []
    cT, cS = np.asarray(geom.capsule_T, np.float64), np.asarray(geom.capsule_size, np.float64)
    bT, bS = np.asarray(geom.box_T, np.float64), np.asarray(geom.box_size, np.float64)
    sC = np.asarray(geom.sphere_center, np.float64)
    sR = np.asarray(geom.sphere_radius, np.float64)
    for k, b in enumerate(geom.capsule_body):
        out.append(("capsule", b, cT[k], cS[k]))
    for k, b in enumerate(geom.box_body):
        out.append(("box", b, bT[k], bS[k]))
    for k, b in enumerate(geom.sphere_body):
        T = np.eye(4)
        T[:3, 3] = sC[k]
        out.append(("sphere", b, T, sR[k].reshape(1)))
    hT, hN = np.asarray(geom.hull_T, np.float64), np.asarray(geom.hull_normal, np.float64)
    hO, hV = np.asarray(geom.hull_offset, np.float64), np.asarray(geom.hull_vert, np.float64)
    for k, b in enumerate(geom.hull_body):
        out.append(("hull", b, hT[k], (hN[k], hO[k], hV[k])))
    return out


def body_sdf_np(geom: HandGeometry, body: int, x: np.ndarray, skip: int = -1,
                prims: list | None = None) -> np.ndarray:
    """SDF (m,) of body-frame points x (m, 3) to the union of `body`'s primitives (numpy
    result; primitive number `skip` in `_primitives` order left out)."""
    d = np.full(len(x), np.inf)
    prims = _primitives(geom) if prims is None else prims
    for k, (kind, b, T, size) in enumerate(prims):
        if b != body or k == skip:
            continue
        xl = (x - T[:3, 3]) @ T[:3, :3]
        d = np.minimum(d, _primitive_sdf_np(kind, size, xl))
    return d


def _primitive_sdf_np(kind: str, size: np.ndarray, x: np.ndarray) -> np.ndarray:
    """NumPy twin of `primitive_sdf` (static sampling must not compile JAX per call;
    tests check the two agree)."""
    if kind == "sphere":
        return np.linalg.norm(x, axis=-1) - size[0]
    if kind == "hull":
        return (x @ size[0].T - size[1]).max(axis=-1)
    if kind == "capsule":
        z = np.clip(x[..., 2], -size[1], size[1])
        return np.linalg.norm(x - z[..., None] * np.array([0.0, 0.0, 1.0]), axis=-1) - size[0]
    q = np.abs(x) - size
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def body_pools(geom: HandGeometry, n_pool: int) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """Per primitive: (primitive number, body, points (m, 3), normals (m, 3)) in body
    frames, without points inside another primitive of the same body."""
    out = []
    prims = _primitives(geom)
    for k, (kind, b, T, size) in enumerate(prims):
        p, nrm = primitive_pool(kind, size, n_pool)
        p = p @ T[:3, :3].T + T[:3, 3]
        nrm = nrm @ T[:3, :3].T
        keep = body_sdf_np(geom, b, p, skip=k, prims=prims) >= -1e-9
        out.append((k, b, p[keep], nrm[keep]))
    return out


def hand_surface_points(
    geom: HandGeometry, n_per_geom: int = 32, *, pool: int = 400
) -> SurfaceSamples:
    """Static samples on every collision primitive's surface, in body frames.

    For hand-into-object penetration: evaluate the object's SDF at
    `samples_world(samples, T_world_bodies)`.

    Args:
        geom: the hand's `HandGeometry`.
        n_per_geom: samples per primitive (fewer where most of a primitive lies inside
            another primitive of its body).
        pool: size of the dense pool each primitive's samples are thinned from.

    Returns:
        `SurfaceSamples` (float64; cast with ``jnp.asarray(..., dtype)`` if needed).
    """
    if n_per_geom < 1:
        raise ValueError(f"n_per_geom must be at least 1, got {n_per_geom}")
    pts, nrm, body = [], [], []
    for _, b, p, n in body_pools(geom, max(pool, 4 * n_per_geom)):
        if len(p) == 0:
            continue
        idx = farthest_point_sampling(p, n_per_geom)
        pts.append(p[idx])
        nrm.append(n[idx])
        body.extend([b] * len(idx))
    return SurfaceSamples(points=jnp.asarray(np.concatenate(pts)),
                          normals=jnp.asarray(np.concatenate(nrm)), body=tuple(body))


def samples_world(samples: Any, T_world_bodies: Any) -> tuple[jax.Array, jax.Array]:
    """World points and normals of body-frame samples (`SurfaceSamples` or
    `ContactCandidates`): ((..., M, 3), (..., M, 3)) for T_world_bodies (..., nb, 4, 4)."""
    T = jnp.asarray(T_world_bodies)
    if T.ndim < 3 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T_world_bodies must have shape (..., n_bodies, 4, 4), got {T.shape}")
    if samples.body and max(samples.body) >= T.shape[-3]:
        raise ValueError(
            f"samples refer to body {max(samples.body)} but T_world_bodies has "
            f"{T.shape[-3]} bodies: use the forward kinematics of the same hand"
        )
    Tm = T[..., np.asarray(samples.body, dtype=np.int64), :, :]  # (..., M, 4, 4)
    R, t = Tm[..., :3, :3], Tm[..., :3, 3]
    p = jnp.asarray(samples.points, T.dtype)
    n = jnp.asarray(samples.normals, T.dtype)
    return (jnp.einsum("...mij,mj->...mi", R, p) + t, jnp.einsum("...mij,mj->...mi", R, n))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CoreSamples:
    """Swept-sphere cores of the hand's primitives: points with a radius each, in their
    bodies' frames. The primitive is (approximately) the union of the balls
    ``ball(points[i], radius[i])``, so its penetration depth into an object with signed
    distance ``sdf`` is ``max_i relu(radius[i] - sdf(points[i]))``.

    Exact for capsules (points along the axis) and spheres (the centre); a mesh hull is
    points on its surface (about ``spacing`` apart) and its vertices, at radius 0; a box of
    half-sizes ``h`` is the rounded box of its core ``h - r`` (``r = min(h)``), i.e. exact
    on the middle of its faces, short of the box by up to ``r (sqrt 2 - 1)`` at edges,
    so points on the box's 12 edges (radius 0) are included too.

    Attributes:
        points: (C, 3) body-frame core points.
        radius: (C,) ball radius of each point.
        body: (C,) static body index of each point.
    """

    points: jax.Array
    radius: jax.Array
    body: tuple[int, ...] = field(metadata=dict(static=True))

    def __len__(self) -> int:
        return len(self.body)


def _axis(half: float, spacing: float) -> np.ndarray:
    if half <= 1e-9:
        return np.zeros(1)
    return np.linspace(-half, half, max(2, int(np.ceil(2 * half / spacing)) + 1))


def hand_core_points(geom: HandGeometry, spacing: float = 0.006) -> CoreSamples:
    """Core points (see `CoreSamples`) of every primitive, at most ``spacing`` apart.

    Penetration measured at surface samples misses a link pressed between two samples
    (an optimizer finds such gaps: 3-5 mm deep in physics with 12 samples per link);
    measured at the cores, a flat or convex object face is seen wherever it is.
    """
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    pts, rad, body = [], [], []
    for kind, b, T, size in _primitives(geom):
        if kind == "sphere":
            local, r = np.zeros((1, 3)), float(size[0])
        elif kind == "capsule":
            r = float(size[0])
            z = _axis(float(size[1]), spacing)
            local = np.stack([0 * z, 0 * z, z], -1)
        elif kind == "hull":
            # Surface points (radius 0) about `spacing` apart, plus the hull's vertices
            # (its corners, where a flat object face touches first).
            r = 0.0
            area = _hull_area(size[2])
            k = int(np.clip(np.ceil(area / spacing**2), 8, 256))
            pool, _ = _hull_pool(size[2], 8 * k)
            surf = pool[farthest_point_sampling(pool, k)]
            vert = np.unique(np.asarray(size[2]), axis=0)
            if len(vert) > k // 2:
                vert = vert[farthest_point_sampling(vert, k // 2)]
            local = np.concatenate([surf, vert])
        else:
            half = np.asarray(size, np.float64)
            r = float(half.min())
            core = half - r
            g = np.meshgrid(*[_axis(float(c), spacing) for c in core], indexing="ij")
            local = np.stack([x.ravel() for x in g], -1)
            # The 12 edges (radius 0): where the rounded core falls short of the box.
            edges = []
            for k in range(3):
                i, j = (k + 1) % 3, (k + 2) % 3
                t = _axis(float(half[k]), spacing)
                for si in (-1.0, 1.0):
                    for sj in (-1.0, 1.0):
                        e = np.zeros((len(t), 3))
                        e[:, k], e[:, i], e[:, j] = t, si * half[i], sj * half[j]
                        edges.append(e)
            edges = np.unique(np.round(np.concatenate(edges), 12), axis=0)
            pts.append(edges @ T[:3, :3].T + T[:3, 3])
            rad.append(np.zeros(len(edges)))
            body.extend([b] * len(edges))
        pts.append(local @ T[:3, :3].T + T[:3, 3])
        rad.append(np.full(len(local), r))
        body.extend([b] * len(local))
    if not pts:
        return CoreSamples(points=jnp.zeros((0, 3)), radius=jnp.zeros((0,)), body=())
    order = np.argsort(np.asarray(body), kind="stable")  # runs of equal bodies
    P, Rr = np.concatenate(pts)[order], np.concatenate(rad)[order]
    return CoreSamples(points=jnp.asarray(P), radius=jnp.asarray(Rr),
                       body=tuple(int(body[i]) for i in order))
