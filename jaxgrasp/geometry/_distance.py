"""Exact signed distance from points to a closed triangle mesh, in NumPy (build time only).

Used to fill the SDF grid of mesh objects. trimesh's ``proximity.signed_distance`` is exact
but far too slow for a grid (measured on ycb_006_mustard_bottle, 16k faces, 2 cores:
``closest_point`` alone took 34 s for 32^3 points and ``contains`` another 167 s, so a
64^3 grid would take ~25 min). This module computes the same numbers in seconds:

* **Unsigned distance.** Candidate triangles come from a k-d tree over *anchors*: the
  centroids of an m x m barycentric subdivision of each triangle (m = 1 for small ones),
  so that every point of a triangle is within ``r`` (the largest anchor radius) of one of
  its anchors and ``d(p, t) >= |p - a| - r`` for each anchor ``a`` of ``t``. After the
  exact distance to the parents of the ``k`` nearest anchors is known, the answer is
  *certified* when the k-th anchor distance minus ``r`` is not below the best distance
  found; the remaining points query every anchor inside the ball ``best + r`` (which
  provably contains the closest
  triangle). The point-triangle distance is Ericson's closest-point routine (Real-Time
  Collision Detection, 5.1.5), vectorized, which also reports the feature (face, edge or
  vertex) the closest point lies on.
* **Sign.** The angle-weighted pseudo-normal of that feature (Baerentzen & Aanaes, "Signed
  distance computation using the angle weighted pseudonormal", IEEE TVCG 2005): for a
  closed, consistently wound manifold, ``sign(dot(p - q, n_feature))`` is the exact inside
  test. It costs nothing on top of the closest-point query (ray-casting ``contains`` is the
  slow part above).

Several closed components (e.g. a built-in mug = cup + handle) are combined by ``min`` of
their signed distances: exact outside the union, a valid (conservative) depth inside.
"""

from __future__ import annotations

import numpy as np

__all__ = ["signed_distance", "MeshDistance"]

_FACE, _EDGE, _VERTEX = 0, 1, 2


def _closest_on_triangles(p, a, b, c):
    """Closest points of ``p`` (..., 3) on triangles ``(a, b, c)`` (..., 3) each.

    Returns ``(q, kind, local)``: closest points, feature kind (_FACE/_EDGE/_VERTEX) and
    local feature index (vertex 0..2, or edge 0 = ab, 1 = bc, 2 = ca).
    """
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = np.einsum("...i,...i->...", ab, ap)
    d2 = np.einsum("...i,...i->...", ac, ap)
    bp = p - b
    d3 = np.einsum("...i,...i->...", ab, bp)
    d4 = np.einsum("...i,...i->...", ac, bp)
    cp = p - c
    d5 = np.einsum("...i,...i->...", ab, cp)
    d6 = np.einsum("...i,...i->...", ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    in_a = (d1 <= 0) & (d2 <= 0)
    in_b = (d3 >= 0) & (d4 <= d3)
    in_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    in_c = (d6 >= 0) & (d5 <= d6)
    in_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    in_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)

    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        inv = 1.0 / (va + vb + vc)
        v_in = vb * inv
        w_in = vc * inv
    # Barycentric weights (of b and c; a gets 1 - v - w) per region, in Ericson's order.
    conds = [in_a, in_b, in_ab, in_c, in_ac, in_bc]
    v = np.select(conds, [0.0, 1.0, t_ab, 0.0, 0.0, 1.0 - t_bc], v_in)
    w = np.select(conds, [0.0, 0.0, 0.0, 1.0, t_ac, t_bc], w_in)
    v = np.nan_to_num(v)
    w = np.nan_to_num(w)
    q = a + v[..., None] * ab + w[..., None] * ac
    kind = np.select(
        conds, [_VERTEX, _VERTEX, _EDGE, _VERTEX, _EDGE, _EDGE], _FACE
    ).astype(np.int8)
    local = np.select(conds, [0, 1, 0, 2, 2, 1], 0).astype(np.int8)
    return q, kind, local


class MeshDistance:
    """Signed distance queries against one closed triangle mesh (NumPy, CPU).

    Args:
        vertices: (V, 3) float array.
        faces: (F, 3) int array, consistently wound with outward normals.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, anchor_radius=None):
        from scipy.spatial import cKDTree

        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        self.v, self.f = v, f
        tri = v[f]  # (F, 3, 3)
        self.tri = tri
        cen = tri.mean(axis=1)
        r_t = np.sqrt(((tri - cen[:, None]) ** 2).sum(-1)).max(axis=1)
        # Anchors: centroids of an m x m barycentric subdivision of each triangle, so
        # that every point of triangle t is within r_t / m of one of its anchors.
        if anchor_radius is None:
            diag = float(np.linalg.norm(v.max(0) - v.min(0)))
            anchor_radius = min(float(np.median(r_t)), 0.02 * diag)
        m = np.maximum(1, np.ceil(r_t / max(anchor_radius, 1e-12))).astype(np.int64)
        m = np.minimum(m, 64)
        anchors, parents, radii = [cen[m == 1]], [np.nonzero(m == 1)[0]], [r_t[m == 1]]
        for mi in np.unique(m[m > 1]):
            ids = np.nonzero(m == mi)[0]
            bary = _sub_centroids(int(mi))  # (mi^2, 3)
            anchors.append(np.einsum("sk,tkd->tsd", bary, tri[ids]).reshape(-1, 3))
            parents.append(np.repeat(ids, len(bary)))
            radii.append(np.repeat(r_t[ids] / mi, len(bary)))
        self.parent = np.concatenate(parents)
        self.radius = float(np.concatenate(radii).max())
        self.tree = cKDTree(np.concatenate(anchors))
        self.n_anchors = len(self.parent)

        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area2 = np.linalg.norm(cross, axis=-1)
        fn = cross / np.maximum(area2, 1e-300)[:, None]
        self.face_normals = fn

        # Edge pseudo-normals: sum of the normals of the faces sharing the edge.
        e = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1)  # (F, 3, 2)
        e_sorted = np.sort(e.reshape(-1, 2), axis=1)
        _, inverse = np.unique(e_sorted, axis=0, return_inverse=True)
        self.face_edges = inverse.reshape(-1, 3)
        edge_n = np.zeros((int(inverse.max()) + 1, 3))
        np.add.at(edge_n, inverse.reshape(-1), np.repeat(fn, 3, axis=0))
        self.edge_normals = edge_n

        # Vertex pseudo-normals: face normals weighted by the incident angle.
        vert_n = np.zeros_like(v)
        for i in range(3):
            e1 = tri[:, (i + 1) % 3] - tri[:, i]
            e2 = tri[:, (i + 2) % 3] - tri[:, i]
            cosang = np.einsum("ij,ij->i", e1, e2) / np.maximum(
                np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300
            )
            ang = np.arccos(np.clip(cosang, -1.0, 1.0))
            np.add.at(vert_n, f[:, i], fn * ang[:, None])
        self.vertex_normals = vert_n

    def _exact(self, p: np.ndarray, cand: np.ndarray):
        """Distance, signed distance to candidate triangles ``cand`` (P, K) of ``p`` (P, 3)."""
        tri = self.tri[cand]  # (P, K, 3, 3)
        pp = np.broadcast_to(p[:, None, :], tri.shape[:-2] + (3,))
        q, kind, local = _closest_on_triangles(
            pp, tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
        )
        dist = np.linalg.norm(pp - q, axis=-1)
        best = np.argmin(dist, axis=1)
        rows = np.arange(p.shape[0])
        t = cand[rows, best]
        k = kind[rows, best]
        loc = local[rows, best].astype(np.int64)
        n = self.face_normals[t]
        edge_id = self.face_edges[t, loc]
        n = np.where((k == _EDGE)[:, None], self.edge_normals[edge_id], n)
        vert_id = self.f[t, loc]
        n = np.where((k == _VERTEX)[:, None], self.vertex_normals[vert_id], n)
        d = dist[rows, best]
        s = np.einsum("ij,ij->i", p - q[rows, best], n)
        return d, np.where(s < 0, -d, d)

    def signed_distance(
        self,
        points: np.ndarray,
        band: float = np.inf,
        k: int = 16,
        k_refine: int = 128,
        chunk: int = 8192,
    ) -> np.ndarray:
        """Signed distance (negative inside) of ``points`` (P, 3) -> (P,).

        Exact (certified, see the module doc) for every point within ``band`` of the
        surface. Farther points get the exact distance to the best of their ``k`` nearest
        triangles by centroid: an upper bound, not certified. Measured against brute
        force on 300 random 64^3 grid samples of each of the 11 shared meshes: equal on
        10, within 3.7e-5 m on pb_random_001.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        na = self.n_anchors
        out = np.empty(pts.shape[0])
        for s in range(0, pts.shape[0], chunk):
            p = pts[s : s + chunk]
            out[s : s + chunk] = self._chunk(p, band, min(k, na), min(k_refine, na))
        return out.reshape(np.shape(points)[:-1])

    def _chunk(self, p, band, k, k_refine):
        na = self.n_anchors
        cd, ci = self.tree.query(p, k=k, workers=-1)
        cd, ci = cd.reshape(p.shape[0], k), ci.reshape(p.shape[0], k)
        d, sd = self._exact(p, self.parent[ci])
        if k == na:
            return sd
        todo = np.nonzero((cd[:, -1] - self.radius < d) & (d <= band))[0]
        if todo.size and k_refine > k:
            cd2, ci2 = self.tree.query(p[todo], k=k_refine, workers=-1)
            cd2 = cd2.reshape(todo.size, k_refine)
            d2, sd2 = self._exact(
                p[todo], self.parent[ci2.reshape(todo.size, k_refine)]
            )
            sd[todo], d[todo] = sd2, d2
            if k_refine == na:
                return sd
            todo = todo[cd2[:, -1] - self.radius < d2]
        if todo.size:
            # Ball queries (provably containing the closest triangle), batched by the
            # number of distinct parent triangles (padded to powers of two).
            balls = self.tree.query_ball_point(
                p[todo], d[todo] + self.radius, return_sorted=False, workers=-1
            )
            cands = [np.unique(self.parent[np.asarray(b, np.int64)]) for b in balls]
            sizes = np.array([max(len(c), 1) for c in cands])
            width = 2 ** np.ceil(np.log2(sizes)).astype(np.int64)
            for w in np.unique(width):
                sel = np.nonzero(width == w)[0]
                mat = np.empty((sel.size, int(w)), dtype=np.int64)
                for row, i in enumerate(sel):
                    c = cands[i] if len(cands[i]) else np.zeros(1, np.int64)
                    mat[row, : len(c)] = c
                    mat[row, len(c) :] = c[0]
                for s0 in range(0, sel.size, max(1, 65536 // int(w))):
                    blk = sel[s0 : s0 + max(1, 65536 // int(w))]
                    rows = slice(s0, s0 + blk.size)
                    _, sd_b = self._exact(p[todo[blk]], mat[rows])
                    sd[todo[blk]] = sd_b
        return sd


def _sub_centroids(m: int) -> np.ndarray:
    """Barycentric centroids (m^2, 3) of the m x m subdivision of a triangle."""
    out = []
    for i in range(m):
        for j in range(m - i):
            out.append([(i + 1 / 3), (j + 1 / 3), m - i - j - 2 / 3])  # upright
            if i + j < m - 1:
                out.append([(i + 2 / 3), (j + 2 / 3), m - i - j - 4 / 3])  # inverted
    return np.asarray(out) / m


def signed_distance(components, points: np.ndarray) -> np.ndarray:
    """Signed distance of ``points`` (..., 3) to the union of closed meshes.

    Args:
        components: sequence of ``(vertices, faces)`` closed meshes (or ``MeshDistance``).
        points: (..., 3).
    Returns:
        (...,) minimum over components of the exact signed distance.
    """
    out = None
    for comp in components:
        md = comp if isinstance(comp, MeshDistance) else MeshDistance(*comp)
        d = md.signed_distance(points)
        out = d if out is None else np.minimum(out, d)
    return out
