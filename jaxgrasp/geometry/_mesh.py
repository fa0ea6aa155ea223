"""Mesh files: reading (trimesh, lazily), validation, repair, hashing, surface sampling.

Every failure raises ``ObjectError`` with what is wrong and how to fix it. The checks, in
order: the file exists and has a mesh extension; it parses to at least one triangle;
every vertex is finite; after scaling, the bounding-box diagonal is between 5 mm and 2 m
(a 100 m "object" is almost surely in millimetres); after repair (merge duplicate
vertices, drop degenerate and duplicate faces, fill holes, make winding consistent and
normals outward) the mesh is watertight (or ``allow_open=True``); it encloses a volume.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

__all__ = [
    "ObjectError",
    "MESH_EXTENSIONS",
    "MESH_VERSION",
    "read_mesh_file",
    "process_mesh",
    "mesh_hash",
    "sample_mesh_surface",
    "mesh_volume",
]

MESH_EXTENSIONS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
# Bumped whenever processing the same file could give a different mesh.
MESH_VERSION = 1

MAX_DIAGONAL = 2.0  # m
MIN_DIAGONAL = 0.005  # m


class ObjectError(ValueError):
    """An object specification or mesh that jaxgrasp cannot use, with how to fix it."""


def mesh_hash(*parts) -> str:
    """Hex content hash of byte strings / reprs (mesh bytes, scale, options, version)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part if isinstance(part, bytes) else repr(part).encode())
        h.update(b"|")
    return h.hexdigest()[:24]


def read_mesh_file(path: str):
    """Raw ``(vertices (V, 3), faces (F, 3))`` of a mesh file; scenes are flattened with
    their node transforms applied."""
    import trimesh

    ext = os.path.splitext(path)[1].lower()
    if ext not in MESH_EXTENSIONS:
        raise ObjectError(
            f"{path!r}: unsupported mesh format {ext!r}; use one of "
            f"{', '.join(MESH_EXTENSIONS)} (convert it, e.g. in Blender or with trimesh)"
        )
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise ObjectError(
            f"{path!r} could not be read as a {ext} mesh ({type(exc).__name__}: {exc}); "
            "check that it opens in a mesh viewer, or re-export it as OBJ or STL"
        ) from exc
    v = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if v.size == 0 or f.size == 0:
        what = "is empty" if os.path.getsize(path) == 0 else "contains no triangles"
        raise ObjectError(
            f"{path!r} {what}: no mesh could be read from it. Check that it is a valid "
            f"{ext} file with faces (a point cloud or a file of lines is not a mesh), or "
            "re-export it as OBJ or STL"
        )
    return v, f


def mesh_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Signed enclosed volume (divergence theorem); positive for outward normals."""
    tri = v[f]
    return float(
        np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    )


def process_mesh(v, f, *, scale: float, allow_open: bool, what: str):
    """Validate, scale and repair a raw mesh.

    Returns:
        ``(vertices, faces, info)``: float64 (V, 3), int64 (F, 3) with outward normals and
        ``info`` a dict of what repair did (``merged``, ``filled_holes``, ``flipped``,
        ``watertight``).
    """
    import trimesh

    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    bad = ~np.all(np.isfinite(v), axis=1)
    if bad.any():
        raise ObjectError(
            f"{what}: {int(bad.sum())} of {len(v)} vertices are NaN or infinite "
            f"(first at index {int(np.argmax(bad))}); fix or remove them in the source "
            "mesh and re-export it"
        )
    if f.min() < 0 or f.max() >= len(v):
        raise ObjectError(
            f"{what}: faces index vertices that do not exist; re-export it"
        )
    if not (np.isfinite(scale) and scale > 0):
        raise ObjectError(f"{what}: scale must be a positive number, got {scale!r}")
    v = v * float(scale)
    used = v[np.unique(f)]
    diag = float(np.linalg.norm(used.max(0) - used.min(0)))
    if diag > MAX_DIAGONAL:
        hint = (
            "it looks like millimetres: pass scale=0.001 (--scale 0.001 on the command line)"
            if diag * 1e-3 <= MAX_DIAGONAL
            else "pass a scale that brings it to metres"
        )
        raise ObjectError(
            f"{what}: bounding-box diagonal is {diag:.4g} m after scale={scale:g}, larger "
            f"than {MAX_DIAGONAL} m for a graspable object; jaxgrasp works in metres and {hint}"
        )
    if diag < MIN_DIAGONAL:
        raise ObjectError(
            f"{what}: bounding-box diagonal is {diag:.3g} m after scale={scale:g}, smaller "
            f"than {MIN_DIAGONAL * 1e3:g} mm: too small to grasp. jaxgrasp works in metres; "
            "pass a larger scale (e.g. scale=1000 if the file is in km, or check the units)"
        )

    mesh = trimesh.Trimesh(
        v, f, process=True, validate=False
    )  # merges duplicate vertices
    info = {"merged": len(v) - len(mesh.vertices)}
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    info["filled_holes"] = False
    # trimesh divides by the volume (centre of mass) while repairing: a flat mesh would
    # emit numpy RuntimeWarnings here; it is rejected below with a clear message instead.
    with np.errstate(divide="ignore", invalid="ignore"):
        if not mesh.is_watertight:
            trimesh.repair.fill_holes(mesh)
            info["filled_holes"] = True
        trimesh.repair.fix_normals(mesh, multibody=True)
    info["watertight"] = bool(mesh.is_watertight)
    if not mesh.is_watertight and not allow_open:
        n_open = int(
            np.sum(
                np.bincount(mesh.edges_unique_inverse, minlength=len(mesh.edges_unique))
                != 2
            )
        )
        raise ObjectError(
            f"{what}: the mesh is not watertight ({n_open} edges do not have exactly two "
            "faces, still after merging vertices and filling holes), so inside and outside "
            "are undefined. Close it in a mesh editor (e.g. Blender: Mesh > Clean Up > Fill "
            "Holes, or a remesh / voxel remesh), or pass allow_open=True (--allow-open on the "
            "command line; implied there with --collision hull) to use it anyway "
            "(then the sign of the distance is unreliable near holes)"
        )
    vv = np.asarray(mesh.vertices, dtype=np.float64)
    ff = np.asarray(mesh.faces, dtype=np.int64)
    vol = mesh_volume(vv, ff)
    info["flipped"] = False
    if mesh.is_watertight and vol < 0:
        ff = ff[:, ::-1].copy()
        vol = -vol
        info["flipped"] = True
    if mesh.is_watertight and vol <= 1e-6 * diag**3:
        raise ObjectError(
            f"{what}: the mesh encloses no volume ({vol:.3g} m^3 for a {diag:.3g} m "
            "bounding-box diagonal): it is flat or degenerate. Give it thickness (e.g. "
            "Blender's Solidify modifier) or use a primitive such as 'box:hx,hy,hz'"
        )
    return vv, ff, info


def sample_mesh_surface(v, f, n: int, rng: np.random.Generator):
    """Area-weighted uniform points (n, 3) on a triangle mesh and their face normals."""
    tri = np.asarray(v, dtype=np.float64)[np.asarray(f)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    idx = rng.choice(len(tri), size=n, p=area / area.sum())
    r1 = np.sqrt(rng.uniform(size=n))
    r2 = rng.uniform(size=n)
    t = tri[idx]
    pts = (
        (1 - r1)[:, None] * t[:, 0]
        + (r1 * (1 - r2))[:, None] * t[:, 1]
        + (r1 * r2)[:, None] * t[:, 2]
    )
    nrm = cross[idx] / area[idx, None]
    return pts, nrm
