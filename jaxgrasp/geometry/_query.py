"""Queries on an ``ObjectModel``: signed distance and normals (JAX), samples, meshes,
convex pieces and OBJ export (NumPy)."""

from __future__ import annotations

import os
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .._util import atomic_open

from . import _builtin, _grid, _mesh, _primitives
from ._mesh import ObjectError
from ._object import (
    ObjectModel,
    _concat,
    _read_mesh_npz,
    _sample_components,
    builtin_sdf_fns,
    default_cache_dir,
)

__all__ = [
    "object_sdf",
    "object_sdf_and_normal",
    "sample_surface",
    "object_mesh",
    "export_mesh",
    "convex_pieces",
    "simplify_hull",
]


def _as_points(points):
    p = jnp.asarray(points)
    if not jnp.issubdtype(p.dtype, jnp.floating):
        p = p.astype(jnp.result_type(float))
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return p


def _unit(v, fallback):
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    zero = n2 <= 0
    n = jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2))
    fb = jnp.broadcast_to(jnp.asarray(fallback, dtype=v.dtype), v.shape)
    return jnp.where(zero, fb, v / n)


def object_sdf_and_normal(obj: ObjectModel, points):
    """Signed distance and outward unit normal at points in the object frame.

    Args:
        obj: the object.
        points: (..., 3) float points (float32 or float64; the result keeps the dtype).
    Returns:
        ``(sdf (...,), normal (..., 3))``. ``sdf`` is negative inside. ``normal`` is the
        normalized gradient of ``sdf`` (analytic for primitives, see ``_primitives`` for
        the tie rules at kinks; the Catmull-Rom gradient for meshes), a unit vector
        everywhere (``+z`` where the gradient vanishes). Differentiable in ``points``.
    """
    return _sdf_and_normal(obj.jit_view(), _as_points(points))


@jax.jit
def _sdf_and_normal(obj: ObjectModel, p):
    # jitted: one compile per (kind, grid shape, points shape, dtype); inlined when the
    # caller is itself jitted. Eager op-by-op dispatch of the ~60 small ops was 10x slower.
    batch = p.shape[:-1]
    p2 = p.reshape(-1, 3)
    dtype = p.dtype
    pose = obj.pose.astype(dtype)
    rot = pose[:3, :3]
    t = jnp.broadcast_to(pose[:3, 3], p2.shape)
    local = (p2 - t) @ rot  # R^T (p - t), row vectors
    if obj.kind == "mesh":
        d, g = _grid.grid_sdf_and_grad(
            obj.grid, obj.grid_origin, obj.grid_spacing, local
        )
        n = _unit(g, jnp.array([0.0, 0.0, 1.0], dtype=dtype))
    else:
        d, n = _primitives.primitive_sdf_and_normal(obj.kind, obj.params, local)
    n = n @ rot.T
    return d.reshape(batch), n.reshape(batch + (3,))


def object_sdf(obj: ObjectModel, points, interpolation: str = "cubic"):
    """Signed distance (...,) at points (..., 3) in the object frame; negative inside.

    Exact for primitives; for meshes the tricubic (Catmull-Rom) interpolation of exact
    grid samples (accuracy: see the package doc), or with ``interpolation="linear"``
    the trilinear one (8 taps: for sums over many penetration samples, see
    `_grid.grid_sdf_linear`). Outside the mesh grid: the distance to the grid box plus
    the value on its boundary.
    """
    if interpolation not in ("cubic", "linear"):
        raise ValueError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
    p = _as_points(points)
    if obj.kind != "mesh":
        return _sdf_and_normal(obj.jit_view(), p)[0]
    return _mesh_sdf(obj.jit_view(), p, interpolation == "linear")


@partial(jax.jit, static_argnums=2)
def _mesh_sdf(obj: ObjectModel, p, linear: bool):
    # The value alone (`_grid.grid_sdf`): its derivative reuses the analytic gradient
    # instead of differentiating the 64-tap interpolation.
    batch = p.shape[:-1]
    p2 = p.reshape(-1, 3)
    pose = obj.pose.astype(p.dtype)
    local = (p2 - jnp.broadcast_to(pose[:3, 3], p2.shape)) @ pose[:3, :3]
    fn = _grid.grid_sdf_linear if linear else _grid.grid_sdf
    d = fn(obj.grid, obj.grid_origin, obj.grid_spacing, local)
    return d.reshape(batch)


# --------------------------------------------------------------------------- NumPy side


def _pose_np(obj: ObjectModel):
    t = np.asarray(obj.pose, dtype=np.float64)
    return t[:3, :3], t[:3, 3]


def _mesh_components(obj: ObjectModel):
    """Closed components (scaled shape frame) of a mesh object."""
    if obj.source.startswith("builtin:"):
        comps, _ = _builtin.builtin_mesh(obj.source.split(":", 1)[1])
        return [(v * obj.scale, f) for v, f in comps]
    return [_local_mesh(obj)]


def _local_mesh(obj: ObjectModel):
    if obj.mesh_path is None:
        raise ObjectError(f"{obj.name!r} is a primitive: it has no stored mesh")
    if not os.path.exists(obj.mesh_path):
        raise ObjectError(
            f"the processed mesh of {obj.name!r} ({obj.mesh_path}) is gone from the cache; "
            "load the object again with load_object"
        )
    return _read_mesh_npz(obj.mesh_path)


def sample_surface(obj: ObjectModel, n: int, seed: int = 0):
    """``n`` surface points and outward unit normals, (n, 3) NumPy each, object frame.

    Area-weighted uniform: analytic for primitives, over the triangles for meshes (for
    built-ins made of overlapping parts, points inside another part are redrawn).
    Reproducible given ``seed``.
    """
    rng = np.random.default_rng(seed)
    if obj.kind == "mesh" and obj.source.startswith("builtin:"):
        name = obj.source.split(":", 1)[1]
        fns = builtin_sdf_fns(name, obj.scale)
        pts, nrm = _sample_components(_mesh_components(obj), int(n), rng, fns)
    elif obj.kind == "mesh":
        pts, nrm = _sample_components(_mesh_components(obj), int(n), rng)
    else:
        pts, nrm = _primitives.primitive_sample_surface(
            obj.kind, np.asarray(obj.params), int(n), rng
        )
    rot, t = _pose_np(obj)
    return pts @ rot.T + t, nrm @ rot.T


def object_mesh(obj: ObjectModel):
    """Triangle mesh ``(vertices (V, 3) float64, faces (F, 3) int64)``, object frame.

    Meshes: the processed (validated, repaired, scaled) mesh. Primitives: a tessellation
    (icosphere, 48-section cylinder / capsule) for display and initialization.
    """
    if obj.kind == "mesh":
        v, f = _local_mesh(obj)
    else:
        v, f = _primitives.primitive_mesh(obj.kind, np.asarray(obj.params))
    rot, t = _pose_np(obj)
    return v @ rot.T + t, np.array(f, dtype=np.int64)


def export_mesh(obj: ObjectModel, path: str) -> str:
    """Write ``object_mesh(obj)`` as a Wavefront OBJ (metres, object frame), atomically.

    Returns the absolute path written.
    """
    v, f = object_mesh(obj)
    path = os.path.abspath(os.fspath(path))
    with atomic_open(path, "w") as fh:
        fh.write(f"# jaxgrasp object {obj.name} ({obj.source}), metres\n")
        np.savetxt(fh, v, fmt="v %.9g %.9g %.9g")
        np.savetxt(fh, f + 1, fmt="f %d %d %d")
    return path


def _hull(v):
    from scipy.spatial import ConvexHull

    hull = ConvexHull(v)
    used = hull.vertices
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    faces = remap[hull.simplices]
    verts = v[used]
    tri = verts[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", nrm, tri[:, 0] - verts.mean(0)) < 0
    faces[flip] = faces[flip][:, ::-1]
    return verts.copy(), faces.astype(np.int64)


_SIMPLIFIED: dict = {}  # (vertex bytes hash, tol) -> (V, F): scenes are rebuilt often


def _hull_distances(p, V, F):
    """Exact distances (n,) of points ``p`` (n, 3) on or outside the convex polytope with
    outward-wound triangles ``V[F]`` to its surface. The closest point of an outside
    point lies on a triangle whose plane it sees, so only those pairs are measured."""
    from ._distance import _closest_on_triangles

    tri = V[F]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    plane = p @ nrm.T - np.einsum("fi,fi->f", nrm, tri[:, 0])  # (n, F)
    i, f = np.nonzero(plane > 0.0)
    q, _, _ = _closest_on_triangles(p[i], tri[f, 0], tri[f, 1], tri[f, 2])
    best = np.full(len(p), np.inf)
    np.minimum.at(best, i, np.linalg.norm(q - p[i], axis=1))
    return np.where(np.isfinite(best), best, 0.0)  # inf: on the surface (no plane seen)


def simplify_hull(vertices, tol: float):
    """The convex hull of a subset of ``vertices`` that lies within ``tol`` of their hull.

    Greedy refinement: start from 8 far-apart vertices, then repeatedly add the vertices
    farthest from the current hull (several per round, kept apart) until every input
    vertex is within ``tol`` (exact point-to-triangle distance). The result lies inside
    the input's hull, so surfaces move inwards by at most ``tol``.

    Why: MuJoCo's convex collision cost grows with the hull's vertex count (measured on
    the YCB soup can, C validation of 128 synthesized Allegro grasps: 709 hull vertices
    7.8 grasps/s, 132 within 0.5 mm 9.3 grasps/s, 98% of the labels unchanged), and
    scanned meshes carry hundreds of hull vertices on their rims that change the shape
    by far less than a millimetre. Input too degenerate for a hull of the seed points
    (Qhull refuses it) is returned as its own full hull.

    Args:
        vertices: (n, 3) points (typically a convex hull's vertices).
        tol: largest allowed distance (same unit as the points), > 0.
    Returns:
        ``(V, F)``: hull vertices (m, 3) and outward-wound triangles (k, 3).
    """
    V = np.asarray(vertices, np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) < 4 or not np.all(np.isfinite(V)):
        raise ValueError(
            f"simplify_hull: vertices must be finite (n >= 4, 3) points, got shape "
            f"{V.shape}" + ("" if np.all(np.isfinite(V)) else " with non-finite values")
        )
    if not tol > 0:
        raise ValueError(f"simplify_hull: tol must be > 0, got {tol!r}")
    key = (_mesh.mesh_hash(V.tobytes()), float(tol))
    if key not in _SIMPLIFIED:
        _SIMPLIFIED[key] = _simplify(V, tol)
    return tuple(a.copy() for a in _SIMPLIFIED[key])


def farthest_point_indices(V: np.ndarray, k: int) -> list[int]:
    """Indices of ``k`` of the points ``V`` (n, 3) by farthest-point sampling, starting
    from the point farthest from their mean (deterministic)."""
    idx = [int(np.argmax(np.linalg.norm(V - V.mean(0), axis=1)))]
    far = np.linalg.norm(V - V[idx[0]], axis=1)
    for _ in range(min(k, len(V)) - 1):
        idx.append(int(np.argmax(far)))
        far = np.minimum(far, np.linalg.norm(V - V[idx[-1]], axis=1))
    return idx


def _simplify(V, tol):
    from scipy.spatial import QhullError

    if len(V) <= 8:
        return _hull(V)
    try:
        idx = farthest_point_indices(V, 8)
        while True:
            res = _hull(V[idx])
            d = _hull_distances(V, *res)
            if d.max() <= tol or len(idx) >= len(V):
                return res
            per_round = max(1, len(idx) // 8)
            new: list[int] = []
            for j in np.argsort(-d):
                if d[j] <= tol or len(new) >= per_round:
                    break
                # Keep the round's points apart: one far vertex pulls its neighbours in.
                if all(np.linalg.norm(V[j] - V[k]) > d[j] + 4 * tol for k in new):
                    new.append(int(j))
            idx += new
    except QhullError:
        return _hull(V)


def convex_pieces(
    obj: ObjectModel,
    method: str = "hull",
    *,
    cache_dir: str | None = None,
    threshold: float = 0.05,
):
    """Convex pieces ``[(vertices (V, 3), faces (F, 3))]`` for physics, object frame.

    Args:
        method: ``"hull"`` (default): the convex hull, which is how MuJoCo collides a
            mesh geom anyway; built-in meshes always return their exact procedural
            pieces (see ``_builtin``). ``"coacd"``: approximate convex decomposition
            with CoACD (the optional ``coacd`` package), cached by mesh hash. Measured
            (coacd 1.0.14, threshold 0.05, 2 shared cores): pb_mug 6.3 s -> 21 pieces,
            ycb_006_mustard_bottle 8.1 s -> 4 pieces; a cached call takes ~1 ms.
        cache_dir: cache for CoACD results (default ``default_cache_dir()``).
        threshold: CoACD concavity threshold.
    Returns:
        An empty list for primitives (physics uses MuJoCo's own primitive geoms with
        ``params`` and ``pose``), else a list of closed convex meshes.
    """
    if method not in ("hull", "coacd"):
        raise ObjectError(
            f"convex_pieces method must be 'hull' or 'coacd', got {method!r}"
        )
    if obj.kind != "mesh":
        return []
    rot, t = _pose_np(obj)
    if obj.source.startswith("builtin:"):
        pieces = _builtin.builtin_pieces(obj.source.split(":", 1)[1])
        return [((v * obj.scale) @ rot.T + t, f) for v, f in pieces]
    v, f = _local_mesh(obj)
    if method == "hull":
        pieces = [_hull(np.asarray(v))]
    else:
        pieces = _coacd_pieces(obj, v, f, cache_dir, threshold)
    return [(pv @ rot.T + t, pf) for pv, pf in pieces]


def _coacd_pieces(obj, v, f, cache_dir, threshold):
    try:
        import coacd
    except ImportError:
        raise ObjectError(
            "method='coacd' needs the optional CoACD package: pip install coacd "
            "(or use method='hull')"
        ) from None
    cache = os.path.abspath(os.path.expanduser(cache_dir or default_cache_dir()))
    # Keyed by the processed mesh itself, not by how it was loaded: synthesis and the
    # validation scene load the same file with different options (``allow_open``,
    # grid size), and must share one decomposition instead of running CoACD twice.
    v, f = np.ascontiguousarray(v, np.float64), np.ascontiguousarray(f, np.int64)
    key = _mesh.mesh_hash("coacd", v.tobytes(), f.tobytes(), float(threshold))
    path = os.path.join(cache, f"coacd-{key}.npz")
    if os.path.exists(path):
        with np.load(path) as z:
            nv, nf = z["nv"], z["nf"]
            allv, allf = z["vertices"], z["faces"]
        out, ov, of = [], 0, 0
        for a, b in zip(nv, nf):
            out.append((allv[ov : ov + a], allf[of : of + b]))
            ov, of = ov + a, of + b
        return out
    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(v), np.asarray(f)), threshold=threshold
    )
    pieces = [
        (np.asarray(pv, np.float64), np.asarray(pf, np.int64)) for pv, pf in parts
    ]
    allv, allf = _concat(pieces)
    allf = np.concatenate([pf for _, pf in pieces])
    _grid.atomic_write_npz(
        path,
        vertices=allv,
        faces=allf,
        nv=np.array([len(pv) for pv, _ in pieces]),
        nf=np.array([len(pf) for _, pf in pieces]),
    )
    return pieces


def collision_object(
    obj: ObjectModel, method: str = "hull", *, cache_dir: str | None = None
) -> ObjectModel:
    """The object as physics collides it: the union of its `convex_pieces`.

    MuJoCo collides a mesh geom through its convex hull (and DexGraspBench an object
    through its convex decomposition), so a grasp optimized against the raw mesh can sink
    into the hull (measured on the YCB soup can: the hull lies up to 6.5 mm outside the
    mesh at the rims; grasps with 0 mm penetration on the mesh had 2-5 mm in physics).
    Synthesizing against this model makes "no penetration" hold in the validation scene
    built with the same ``method``.

    Primitives and built-in meshes (whose pieces are their exact parts) are returned as
    they are. The result keeps ``source``, ``scale`` and pose, so validation loads the
    same file; its SDF grid and surface samples are those of the pieces (cached).
    """
    if obj.kind != "mesh" or obj.source.startswith("builtin:"):
        return obj
    from ._object import _load_mesh_model, default_cache_dir
    from . import _mesh

    v, f = _local_mesh(obj)
    pieces = [_hull(np.asarray(v))] if method == "hull" else None
    if pieces is None:
        if method != "coacd":
            raise ObjectError(
                f"collision_object method must be 'hull' or 'coacd', got {method!r}"
            )
        pieces = _coacd_pieces(obj, v, f, cache_dir, 0.05)
    cache = os.path.abspath(os.path.expanduser(cache_dir or default_cache_dir()))
    h = _mesh.mesh_hash("collision", method, obj.mesh_hash)
    return _load_mesh_model(
        obj.name,
        obj.source,
        obj.scale,
        [(np.asarray(pv, np.float64), np.asarray(pf, np.int64)) for pv, pf in pieces],
        h,
        np.asarray(obj.pose, np.float64),
        int(obj.sdf_resolution or 64),
        cache,
        len(obj.surface_points),
    )
