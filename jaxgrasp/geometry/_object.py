"""``ObjectModel`` and its loader, queries and exports.

Frames. The *object frame* is the mesh's (or primitive's) own frame after ``scale``, moved
by the optional ``pose`` given at load: a point ``x`` of the scaled mesh is at
``R x + t`` in the object frame, ``(R, t) = pose``. Primitives are centred at the origin
of their own frame, axis ``z`` for cylinder and capsule. The pose is stored as the leaf
``pose`` (4x4, ``T_object_shape``) and applied at query time, so it never invalidates the
SDF cache. Everything returned (distances, normals, samples, meshes, convex pieces) is in
the object frame. The object's pose in a *scene* (DexGraspBench's ``obj_pose``) is a
separate, later transform.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from . import _builtin, _grid, _mesh, _primitives
from ._mesh import ObjectError

__all__ = [
    "ObjectModel",
    "ObjectError",
    "load_object",
    "builtin_objects",
    "default_cache_dir",
]

DEFAULT_NUM_SURFACE = 2048
_PRIMITIVES = tuple(_primitives.PRIMITIVE_DEFAULTS)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ObjectModel:
    """A graspable rigid object: signed distance, surface samples, physics handles.

    Array leaves:
        params: primitive sizes (sphere ``(r,)``, box ``(hx, hy, hz)``, cylinder and
            capsule ``(r, half_height)``); for meshes the half-extents (3,) of the mesh's
            bounding box in its own (scaled) frame.
        pose: (4, 4) ``T_object_shape``, the load-time pose (identity by default).
        grid: (R, R, R) signed-distance samples in the shape frame (meshes; else None).
        grid_origin: (3,) position of ``grid[0, 0, 0]`` (meshes; else None).
        grid_spacing: () sample spacing in metres (meshes; else None).
        surface_points: (N, 3) surface samples in the object frame (N = 2048 by default,
            seed 0: reproducible).
        surface_normals: (N, 3) outward unit normals at ``surface_points``.

    Static metadata (hashable): ``kind`` ("sphere", "box", "cylinder", "capsule",
    "mesh"), ``name``, ``source`` (file path, primitive spec or ``"builtin:NAME"``),
    ``scale``, ``mesh_hash`` (content hash of mesh bytes, scale and processing version;
    "" for primitives), ``mesh_path`` (the processed mesh in the cache, ``.npz`` with
    ``vertices``/``faces`` in the scaled shape frame; None for primitives),
    ``sdf_resolution``.
    """

    params: jax.Array
    pose: jax.Array
    grid: jax.Array | None
    grid_origin: jax.Array | None
    grid_spacing: jax.Array | None
    surface_points: jax.Array
    surface_normals: jax.Array
    kind: str = field(metadata=dict(static=True))
    name: str = field(metadata=dict(static=True))
    source: str = field(metadata=dict(static=True))
    scale: float = field(metadata=dict(static=True), default=1.0)
    mesh_hash: str = field(metadata=dict(static=True), default="")
    mesh_path: str | None = field(metadata=dict(static=True), default=None)
    sdf_resolution: int | None = field(metadata=dict(static=True), default=None)

    @property
    def is_primitive(self) -> bool:
        return self.kind != "mesh"

    def jit_view(self) -> "ObjectModel":
        """This object with only the static metadata that traced code reads (``kind``).

        Static metadata is part of a pytree's structure, so two meshes that differ only
        in name, file or hash would each compile their own copy of every jitted function
        they enter (about a minute per object on 2 cores, and each compiled copy stays
        mapped for the life of the process). The view's arrays are the same; pass it,
        not the object, across ``jax.jit`` boundaries, and use the object itself for
        anything that reads its files (`object_mesh`, physics).
        """
        return replace(self, name="", source="", scale=1.0, mesh_hash="", mesh_path=None,
                       sdf_resolution=None)


def default_cache_dir() -> str:
    """``$JAXGRASP_CACHE/sdf`` if set, else ``~/.cache/jaxgrasp/sdf``."""
    from .._cache import cache_root

    return os.path.join(cache_root(), "sdf")


def builtin_objects() -> dict[str, str]:
    """Names of the built-in objects (usable as ``load_object(name)``) -> description."""
    return dict(_builtin.BUILTIN_OBJECTS)


# ------------------------------------------------------------------------------ loading


def _parse_pose(pose) -> np.ndarray:
    if pose is None:
        return np.eye(4)
    a = np.asarray(pose, dtype=np.float64)
    if a.shape == (7,):
        if not np.all(np.isfinite(a)) or np.linalg.norm(a[3:]) < 1e-9:
            raise ObjectError(
                f"pose {pose!r}: expected 7 finite numbers (x, y, z, qw, qx, qy, qz) with "
                "a nonzero quaternion"
            )
        w, x, y, z = a[3:] / np.linalg.norm(a[3:])
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = rot, a[:3]
        return t
    if a.shape == (4, 4):
        rot = a[:3, :3]
        ok = (
            np.all(np.isfinite(a))
            and np.allclose(a[3], [0, 0, 0, 1])
            and np.allclose(rot.T @ rot, np.eye(3), atol=1e-6)
            and np.linalg.det(rot) > 0
        )
        if not ok:
            raise ObjectError(
                "pose: a 4x4 pose must be a rigid transform (orthonormal rotation with "
                "det +1, last row 0 0 0 1); scale the object with scale=, not the pose"
            )
        return a.copy()
    raise ObjectError(
        f"pose must be 7 numbers (x, y, z, qw, qx, qy, qz) or a 4x4 matrix, got shape "
        f"{a.shape}"
    )


def _known_names() -> str:
    return ", ".join(sorted(_builtin.BUILTIN_OBJECTS))


def _parse_primitive(spec: str, scale: float):
    kind, _, rest = spec.partition(":")
    kind = kind.strip().lower()
    nparam = _primitives.PRIMITIVE_NPARAMS[kind]
    usage = {
        "sphere": "'sphere:RADIUS'",
        "box": "'box:HX,HY,HZ' (half-extents) or 'box:H' (a cube)",
        "cylinder": "'cylinder:RADIUS,HALF_HEIGHT'",
        "capsule": "'capsule:RADIUS,HALF_LENGTH'",
    }[kind]
    if rest.strip():
        try:
            vals = [float(x) for x in rest.split(",")]
        except ValueError:
            raise ObjectError(
                f"{spec!r}: sizes must be numbers in metres, e.g. {usage}"
            ) from None
        if kind == "box" and len(vals) == 1:
            vals = vals * 3
        if len(vals) != nparam:
            raise ObjectError(f"{spec!r}: {kind} takes {nparam} size(s): {usage}")
    else:
        vals = list(_primitives.PRIMITIVE_DEFAULTS[kind])
    p = np.asarray(vals, dtype=np.float64)
    if not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise ObjectError(
            f"{spec!r}: sizes must be positive finite metres, e.g. {usage}"
        )
    if not (np.isfinite(scale) and scale > 0):
        raise ObjectError(f"{spec!r}: scale must be a positive number, got {scale!r}")
    p = p * float(scale)
    if kind == "sphere":
        half = p[[0, 0, 0]]
    elif kind == "box":
        half = p
    else:  # cylinder, capsule: (r, r, half-height [+ r for the capsule's caps])
        half = np.array([p[0], p[0], p[1] + (p[0] if kind == "capsule" else 0.0)])
    diag = 2 * float(np.linalg.norm(half))
    if diag > _mesh.MAX_DIAGONAL:
        raise ObjectError(
            f"{spec!r}: {diag:.3g} m across (after scale={scale:g}): sizes are in metres "
            "(did you give millimetres? 'sphere:0.035' is a 7 cm ball)"
        )
    if diag < _mesh.MIN_DIAGONAL:
        raise ObjectError(
            f"{spec!r}: {diag * 1e3:.3g} mm across (after scale={scale:g}): too small to "
            "grasp; sizes are in metres ('sphere:0.035' is a 7 cm ball)"
        )
    return kind, p


def _looks_like_path(spec: str) -> bool:
    return (
        os.sep in spec
        or "/" in spec
        or os.path.splitext(spec)[1].lower() in _mesh.MESH_EXTENSIONS
    )


def load_object(
    spec,
    *,
    scale: float = 1.0,
    pose=None,
    sdf_resolution: int = 64,
    cache_dir: str | None = None,
    allow_open: bool = False,
    num_surface_points: int = DEFAULT_NUM_SURFACE,
) -> ObjectModel:
    """Load an object: a primitive spec, a built-in name or a mesh file.

    Args:
        spec: ``"sphere"``, ``"sphere:0.035"`` (radius), ``"box:0.03,0.04,0.05"``
            (half-extents), ``"cylinder:0.03,0.06"`` (radius, half-height along z),
            ``"capsule:0.02,0.04"`` (radius, half-length of the segment), a built-in name
            (``builtin_objects()``), or a path to an OBJ / STL / PLY / OFF / GLB / GLTF
            file (scenes are flattened). Sizes in metres.
        scale: uniform scale applied first (e.g. 0.001 for a mesh in millimetres).
        pose: optional load-time pose, 7 numbers ``(x, y, z, qw, qx, qy, qz)`` or 4x4.
        sdf_resolution: samples per axis of the mesh SDF grid (ignored for primitives).
        cache_dir: where processed meshes and SDF grids are cached
            (default ``default_cache_dir()``).
        allow_open: accept a mesh that stays open after repair (sign unreliable).
        num_surface_points: number of surface samples stored in the model.

    Raises:
        ObjectError: with what is wrong and how to fix it.
    """
    spec_s = os.fspath(spec) if isinstance(spec, os.PathLike) else spec
    if not isinstance(spec_s, str) or not spec_s.strip():
        raise ObjectError(
            f"object spec must be a non-empty string or path, got {spec!r}; known "
            f"built-in names: {_known_names()}"
        )
    spec_s = spec_s.strip()
    t_pose = _parse_pose(pose)
    cache = os.path.abspath(os.path.expanduser(cache_dir or default_cache_dir()))
    rng_seed = 0
    head = spec_s.partition(":")[0].strip().lower()

    if not os.path.isfile(spec_s) and head in _PRIMITIVES:
        kind, params = _parse_primitive(spec_s, float(scale))
        pts, nrm = _primitives.primitive_sample_surface(
            kind, params, num_surface_points, np.random.default_rng(rng_seed)
        )
        name = kind if ":" not in spec_s else spec_s
        return _make(kind, name, spec_s, scale, params, t_pose, None, pts, nrm)

    if not os.path.isfile(spec_s) and spec_s.lower() in _builtin.mesh_kinds():
        name = spec_s.lower()
        comps, _ = _builtin.builtin_mesh(name)
        v, f = _concat(comps)
        if not (np.isfinite(scale) and scale > 0):
            raise ObjectError(
                f"{spec_s!r}: scale must be a positive number, got {scale!r}"
            )
        comps = [(cv * float(scale), cf) for cv, cf in comps]
        v = v * float(scale)
        h = _mesh.mesh_hash(
            "builtin", name, _builtin.BUILTIN_VERSION, v.tobytes(), f.tobytes()
        )
        return _load_mesh_model(
            name,
            f"builtin:{name}",
            scale,
            comps,
            h,
            t_pose,
            sdf_resolution,
            cache,
            num_surface_points,
            builtin_sdf_fns(name, float(scale)),
        )

    if os.path.isdir(spec_s):
        raise ObjectError(f"{spec_s!r} is a folder; pass the mesh file inside it")
    if not os.path.isfile(spec_s):
        if _looks_like_path(spec_s):
            raise ObjectError(
                f"mesh file {spec_s!r} not found (looked in {os.path.abspath(spec_s)!r}); "
                "check the path, or use a built-in object: " + _known_names()
            )
        raise ObjectError(
            f"unknown object {spec_s!r}: not a file and not a built-in. Known built-in "
            f"names: {_known_names()}; primitives also take sizes in metres, e.g. "
            "'sphere:0.035' or 'box:0.03,0.04,0.05'; or pass a mesh file path"
        )
    path = os.path.abspath(spec_s)
    with open(path, "rb") as fh:
        data = fh.read()
    h = _mesh.mesh_hash(
        "file", _mesh.MESH_VERSION, data, float(scale), bool(allow_open)
    )
    mesh_path = os.path.join(cache, f"mesh-{h}.npz")
    comps = None
    if os.path.exists(mesh_path):
        try:
            comps = [_read_mesh_npz(mesh_path)]
        except (OSError, ValueError, KeyError):
            comps = None
    if comps is None:
        raw_v, raw_f = _mesh.read_mesh_file(path)
        v, f, _ = _mesh.process_mesh(
            raw_v, raw_f, scale=float(scale), allow_open=allow_open, what=repr(spec_s)
        )
        comps = [(v, f)]
    name = os.path.splitext(os.path.basename(path))[0]
    return _load_mesh_model(
        name, path, scale, comps, h, t_pose, sdf_resolution, cache, num_surface_points
    )


def _concat(comps):
    vs, fs, off = [], [], 0
    for v, f in comps:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


@functools.lru_cache(maxsize=32)
def _read_mesh_npz_cached(path: str, mtime: float):
    with np.load(path) as z:
        v, f = np.asarray(z["vertices"], np.float64), np.asarray(z["faces"], np.int64)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def _read_mesh_npz(path: str):
    return _read_mesh_npz_cached(path, os.path.getmtime(path))


def builtin_sdf_fns(name: str, scale: float):
    """The exact per-component distance functions of a built-in, scaled."""

    def scaled(fn):
        return lambda p, band=np.inf: (
            scale * fn(np.asarray(p) / scale, band=band / scale)
        )

    return [scaled(fn) for fn in _builtin.builtin_sdf(name)]


def _load_mesh_model(
    name, source, scale, comps, h, t_pose, res, cache, n_surf, fns=None
):
    mesh_path = os.path.join(cache, f"mesh-{h}.npz")
    v, f = _concat(comps)
    if not os.path.exists(mesh_path):
        # A built-in's components are kept apart (with offsets) so samples can be filtered.
        sizes = np.array([len(c[1]) for c in comps], dtype=np.int64)
        _grid.atomic_write_npz(mesh_path, vertices=v, faces=f, component_faces=sizes)
    grid, origin, spacing, _ = _grid.cached_grid(h, comps, int(res), cache, fns)
    pts, nrm = _sample_components(comps, n_surf, np.random.default_rng(0), fns)
    params = 0.5 * (v.max(0) - v.min(0))
    return _make(
        "mesh",
        name,
        source,
        scale,
        params,
        t_pose,
        (grid, origin, spacing),
        pts,
        nrm,
        h,
        mesh_path,
        int(res),
    )


def _sample_components(comps, n, rng, fns=None):
    """Area-weighted samples of the union's surface (samples of one component that lie
    inside another are rejected and redrawn)."""
    if len(comps) == 1:
        return _mesh.sample_mesh_surface(comps[0][0], comps[0][1], n, rng)
    from ._distance import MeshDistance

    v, f = _concat(comps)
    if fns is None:
        fns = [MeshDistance(cv, cf).signed_distance for cv, cf in comps]
    pts_all, nrm_all = [], []
    have = 0
    while have < n:
        m = 2 * (n - have) + 16
        p, nr = _mesh.sample_mesh_surface(v, f, m, rng)
        # a point on one component's surface is on the union's surface unless it is
        # strictly inside another component (it is at distance ~0 from its own)
        keep = np.ones(m, dtype=bool)
        for fn in fns:
            keep &= fn(p) > -1e-9
        pts_all.append(p[keep])
        nrm_all.append(nr[keep])
        have += int(keep.sum())
    return np.concatenate(pts_all)[:n], np.concatenate(nrm_all)[:n]


def _make(
    kind,
    name,
    source,
    scale,
    params,
    t_pose,
    grid,
    pts,
    nrm,
    h="",
    mesh_path=None,
    res=None,
):
    rot, t = t_pose[:3, :3], t_pose[:3, 3]
    pts_o = pts @ rot.T + t
    nrm_o = nrm @ rot.T
    nrm_o = nrm_o / np.linalg.norm(nrm_o, axis=1, keepdims=True)
    g = o = s = None
    if grid is not None:
        g, o, s = (jnp.asarray(grid[0]), jnp.asarray(grid[1]), jnp.asarray(grid[2]))
    return ObjectModel(
        params=jnp.asarray(params),
        pose=jnp.asarray(t_pose),
        grid=g,
        grid_origin=o,
        grid_spacing=s,
        surface_points=jnp.asarray(pts_o),
        surface_normals=jnp.asarray(nrm_o),
        kind=kind,
        name=name,
        source=source,
        scale=float(scale),
        mesh_hash=h,
        mesh_path=mesh_path,
        sdf_resolution=res,
    )
