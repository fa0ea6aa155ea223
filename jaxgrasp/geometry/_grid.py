"""Grid signed distance of mesh objects: build (NumPy), on-disk cache, JAX interpolation.

Interpolation: tricubic **Catmull-Rom** (the cardinal cubic spline with tangents from
central differences, applied per axis over the 4x4x4 nearby samples).

* It interpolates the samples (the grid values are exact distances, see ``_distance``), is
  exact for linear fields (a distance field is linear along each normal, so the error comes
  only from curvature and from the kinks of the medial set) and its error is O(h^3).
* Its gradient is continuous (C1), so normals and optimizer steps change smoothly between
  cells. Rejected: trilinear, whose gradient is piecewise constant and jumps at every cell
  face (normals visibly snap; gradient descent chatters); prefiltered cubic B-splines (C2),
  whose global prefilter spreads ringing from every kink of the field (edges, medial set)
  over many cells, and which need a second coefficient grid.
* Cost: 64 gathers per query, shared by the value and the analytic gradient.

Taps outside the grid replicate the edge samples. A point outside the grid box gets the
interpolated value at its projection onto the box plus its distance to the box: finite,
continuous, an upper bound of the true distance, with a gradient that points away from
the box (so descent moves the point towards the object).

Grid layout: a cube of ``R^3`` samples ``grid[i, j, k]`` at ``origin + spacing * (i, j, k)``
covering the mesh's bounding box plus ``max(10% of its largest extent, 1 cm) + 2 cells`` on
every side.
"""

from __future__ import annotations

import hashlib
import os

import jax.numpy as jnp
import numpy as np

from .._util import atomic_open

__all__ = [
    "GRID_VERSION",
    "grid_layout",
    "build_grid",
    "cached_grid",
    "grid_sdf_and_grad",
    "atomic_write_npz",
]

# Bumped whenever the grid contents for the same (mesh, scale, resolution) would change.
GRID_VERSION = 1
# Exact (certified) distances within this band of the surface plus 3.5 cells: the taps
# of any query within 1 cm of the surface (farther samples: see ``_distance``).
_BAND = 0.01

# Counters a test may poke at (cache hits vs builds).
STATS = {"builds": 0, "hits": 0}


def grid_layout(vmin, vmax, resolution: int):
    """``(origin (3,), spacing)`` of the cubic grid around the box ``[vmin, vmax]``."""
    r = int(resolution)
    if r < 8:
        raise ValueError(f"sdf_resolution must be at least 8, got {resolution}")
    vmin = np.asarray(vmin, dtype=np.float64)
    vmax = np.asarray(vmax, dtype=np.float64)
    ext = float((vmax - vmin).max())
    pad = max(0.1 * ext, 0.01)
    side = (ext + 2 * pad) * (r - 1) / (r - 5)  # pad + 2 cells on each side
    spacing = side / (r - 1)
    origin = 0.5 * (vmin + vmax) - 0.5 * side
    return origin, spacing


def build_grid(components, resolution: int, sdf_fns=None):
    """Exact signed-distance samples of the union of closed meshes ``components``.

    ``sdf_fns`` (optional, one per component): ``f(points, band=...) -> (P,)`` exact
    signed distances to use instead of the mesh distance (built-in revolved parts).

    Returns:
        ``(grid (R, R, R), origin (3,), spacing)`` NumPy float64.
    """
    from ._distance import MeshDistance

    allv = np.concatenate([np.asarray(v) for v, _ in components], axis=0)
    origin, spacing = grid_layout(allv.min(0), allv.max(0), resolution)
    r = int(resolution)
    ax = np.arange(r) * spacing
    pts = (
        np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        + origin
    )
    band = _BAND + 3.5 * spacing
    if sdf_fns is None:
        # anchors of about one cell: measured fastest (pb_mug 64^3: 24 s vs 40 s with the
        # median triangle size; mustard bottle 15 s vs 29 s)
        sdf_fns = [
            MeshDistance(v, f, anchor_radius=spacing).signed_distance
            for v, f in components
        ]
    grid = None
    for fn in sdf_fns:
        d = fn(pts, band=band)
        grid = d if grid is None else np.minimum(grid, d)
    STATS["builds"] += 1
    return grid.reshape(r, r, r), origin, spacing


def atomic_write_npz(path: str, **arrays) -> None:
    """``np.savez`` to ``path`` atomically (temporary file in the same folder, then
    ``os.replace``), so a concurrent reader never sees a partial file."""
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)


def cached_grid(
    mesh_hash: str, components, resolution: int, cache_dir: str, sdf_fns=None
):
    """The grid of ``build_grid``, read from / written to ``cache_dir``.

    The cache key hashes ``mesh_hash`` (which covers the mesh bytes, scale and processing
    version), the resolution and ``GRID_VERSION``.
    """
    key = hashlib.sha256(
        f"grid-v{GRID_VERSION}|{mesh_hash}|{int(resolution)}".encode()
    ).hexdigest()[:24]
    path = os.path.join(cache_dir, f"sdf-{key}.npz")
    if os.path.exists(path):
        try:
            with np.load(path) as z:
                grid, origin, spacing = z["grid"], z["origin"], float(z["spacing"])
            if grid.shape == (resolution,) * 3 and np.all(np.isfinite(grid)):
                STATS["hits"] += 1
                return grid, origin, spacing, path
        except (OSError, ValueError, KeyError):
            pass  # unreadable or partial cache entry: rebuild it
    grid, origin, spacing = build_grid(components, resolution, sdf_fns)
    atomic_write_npz(path, grid=grid, origin=origin, spacing=np.float64(spacing))
    return grid, origin, spacing, path


# ----------------------------------------------------------------------- JAX query side


def _catmull_rom(t):
    """Weights (..., 4) and their derivatives in ``t`` for taps ``i-1, i, i+1, i+2``."""
    t2 = t * t
    t3 = t2 * t
    w = jnp.stack(
        [
            0.5 * (-t3 + 2 * t2 - t),
            0.5 * (3 * t3 - 5 * t2 + 2),
            0.5 * (-3 * t3 + 4 * t2 + t),
            0.5 * (t3 - t2),
        ],
        axis=-1,
    )
    dw = jnp.stack(
        [
            0.5 * (-3 * t2 + 4 * t - 1),
            0.5 * (9 * t2 - 10 * t),
            0.5 * (-9 * t2 + 8 * t + 1),
            0.5 * (3 * t2 - 2 * t),
        ],
        axis=-1,
    )
    return w, dw


def grid_sdf_and_grad(grid, origin, spacing, p):
    """Interpolated signed distance (...,) and its gradient (..., 3) at points (..., 3).

    The grid is cast to the dtype of ``p``. Differentiable (any order) in ``p``; the
    gradient returned equals ``jax.grad`` of the value.
    """
    dtype = p.dtype
    g = jnp.asarray(grid).astype(dtype)
    o = jnp.asarray(origin).astype(dtype)
    h = jnp.asarray(spacing).astype(dtype)
    shape = g.shape
    nmax = jnp.broadcast_to(jnp.asarray([n - 1 for n in shape], dtype=dtype), p.shape)
    o = jnp.broadcast_to(o, p.shape)
    hi = o + nmax * h
    q = jnp.clip(p, o, hi)
    u = (q - o) / h
    i = jnp.clip(jnp.floor(u), jnp.zeros_like(u), nmax - 1.0)
    t = u - i
    w, dw = _catmull_rom(t)  # (..., 3, 4)
    offs = jnp.broadcast_to(jnp.arange(-1, 3, dtype=jnp.int32), p.shape + (4,))
    taps = i.astype(jnp.int32)[..., None] + offs
    top = jnp.broadcast_to(nmax.astype(jnp.int32)[..., None], taps.shape)
    taps = jnp.clip(taps, jnp.zeros_like(taps), top)
    tx, ty, tz = taps[..., 0, :], taps[..., 1, :], taps[..., 2, :]
    flat = (tx[..., :, None, None] * shape[1] + ty[..., None, :, None]) * shape[2]
    flat = flat + tz[..., None, None, :]
    vals = g.reshape(-1)[flat]  # (..., 4, 4, 4)
    wx, wy, wz = w[..., 0, :], w[..., 1, :], w[..., 2, :]
    dx, dy, dz = dw[..., 0, :], dw[..., 1, :], dw[..., 2, :]
    val = jnp.einsum("...i,...j,...k,...ijk->...", wx, wy, wz, vals)
    grad_in = (
        jnp.stack(
            [
                jnp.einsum("...i,...j,...k,...ijk->...", dx, wy, wz, vals),
                jnp.einsum("...i,...j,...k,...ijk->...", wx, dy, wz, vals),
                jnp.einsum("...i,...j,...k,...ijk->...", wx, wy, dz, vals),
            ],
            axis=-1,
        )
        / h
    )
    # Outside the box: value at the projection + distance to the box.
    e = p - q
    e2 = jnp.sum(e * e, axis=-1)
    out = e2 > 0
    dist = jnp.sqrt(jnp.where(out, e2, jnp.ones_like(e2)))
    dist = jnp.where(out, dist, jnp.zeros_like(e2))
    clamped = (p < o) | (p > hi)
    grad = jnp.where(clamped, jnp.zeros_like(grad_in), grad_in)
    grad = grad + e / jnp.where(out, dist, jnp.ones_like(dist))[..., None]
    return val + dist, grad
