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
* Cost: one 4x4x4 block gather per query, shared by the value and the analytic
  gradient; `grid_sdf` (value only) differentiates through that analytic gradient.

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

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from .._util import atomic_open

__all__ = [
    "GRID_VERSION",
    "grid_layout",
    "build_grid",
    "cached_grid",
    "grid_sdf_and_grad",
    "grid_sdf",
    "grid_sdf_linear",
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


def _setup(grid, origin, spacing, p):
    """Taps and weights of the tricubic query at points p (..., 3)."""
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
    # Taps i-1 .. i+2 per axis, edge samples replicated: one 4x4x4 block per point from
    # the grid padded by one edge sample per side (block gathers: 1.7x faster than 64
    # scalar gathers and no (..., 4, 4, 4) index array).
    gp = jnp.pad(g, 1, mode="edge")
    start = i.astype(jnp.int32).reshape(-1, 3)
    blocks = jax.vmap(lambda s: jax.lax.dynamic_slice(gp, (s[0], s[1], s[2]), (4, 4, 4)))(start)
    vals = blocks.reshape(p.shape[:-1] + (4, 4, 4))
    return vals, w, dw, h, o, hi, q


def _contract(vals, w, dw, h, with_grad: bool):
    """Separable contraction of the (..., 4, 4, 4) taps: value and in-box gradient.

    z first, then y, then x (~200 multiply-adds per point rather than four full
    64-term products); the partial sums are shared by the value and the gradient.
    Written as explicit multiply-adds over the tap axes: einsums over these length-4
    axes lower to batched 4x4 dots on the CPU, 3x slower than the fused elementwise form.
    """
    def dot4(a, b):  # (..., 4), (..., 4) -> (...)
        return sum_(a[..., k] * b[..., k] for k in range(4))

    wx, wy, wz = w[..., 0, :], w[..., 1, :], w[..., 2, :]
    Cz = [[dot4(vals[..., i, j, :], wz) for j in range(4)] for i in range(4)]
    A = [sum_(Cz[i][j] * wy[..., j] for j in range(4)) for i in range(4)]
    val = sum_(A[i] * wx[..., i] for i in range(4))
    if not with_grad:
        return val, None
    dx, dy, dz = dw[..., 0, :], dw[..., 1, :], dw[..., 2, :]
    gx = sum_(A[i] * dx[..., i] for i in range(4))
    gy = sum_(wx[..., i] * sum_(Cz[i][j] * dy[..., j] for j in range(4)) for i in range(4))
    gz = sum_(wx[..., i] * sum_(dot4(vals[..., i, j, :], dz) * wy[..., j] for j in range(4))
              for i in range(4))
    return val, jnp.stack([gx, gy, gz], axis=-1) / h


def sum_(terms):
    """Left-to-right sum of an iterable of arrays (explicit adds, no reduction op)."""
    it = iter(terms)
    out = next(it)
    for t in it:
        out = out + t
    return out


def _box_distance(p, q):
    """Distance (...,) from p to its projection q onto the grid box (0 inside, with a
    finite zero gradient there), the offset p - q and the outside mask."""
    e = p - q
    e2 = jnp.sum(e * e, axis=-1)
    out = e2 > 0
    dist = jnp.where(out, jnp.sqrt(jnp.where(out, e2, jnp.ones_like(e2))), jnp.zeros_like(e2))
    return dist, e, out


def _outside(p, q, o, hi, val, grad_in):
    """Outside the box: value at the projection + distance to the box."""
    dist, e, out = _box_distance(p, q)
    clamped = (p < o) | (p > hi)
    grad = jnp.where(clamped, jnp.zeros_like(grad_in), grad_in)
    grad = grad + e / jnp.where(out, dist, jnp.ones_like(dist))[..., None]
    return val + dist, grad


def grid_sdf_and_grad(grid, origin, spacing, p):
    """Interpolated signed distance (...,) and its gradient (..., 3) at points (..., 3).

    The grid is cast to the dtype of ``p``. Differentiable (any order) in ``p``; the
    gradient returned equals ``jax.grad`` of the value.
    """
    vals, w, dw, h, o, hi, q = _setup(grid, origin, spacing, p)
    val, grad_in = _contract(vals, w, dw, h, True)
    return _outside(p, q, o, hi, val, grad_in)


@jax.custom_jvp
def grid_sdf(grid, origin, spacing, p):
    """The value of `grid_sdf_and_grad` alone, with a cheap derivative.

    Its JVP in ``p`` is ``grad . dp`` with the analytic gradient, computed in the same
    pass as the value from the same 64 taps. Autodiff of the value instead keeps the 64
    taps of every point for the backward pass (the penetration terms' 1,700 points per
    candidate made that the largest cost of the synthesis energy). Higher orders
    differentiate the analytic gradient, so they stay exact.
    """
    vals, w, dw, h, o, hi, q = _setup(grid, origin, spacing, p)
    val, _ = _contract(vals, w, dw, h, False)
    return val + _box_distance(p, q)[0]


def _grid_sdf_jvp(primals, tangents):
    grid, origin, spacing, p = primals
    dgrid, dorigin, dspacing, dp = tangents
    if not isinstance(dgrid, SymbolicZero) or not isinstance(dspacing, SymbolicZero):
        # Derivatives in the grid samples or the spacing: the plain autodiff path.
        def plain(*a):
            return grid_sdf_and_grad(*a)[0]

        zeros = [jnp.zeros_like(x) if isinstance(t, SymbolicZero) else t
                 for x, t in zip(primals, tangents)]
        return jax.jvp(plain, primals, tuple(zeros))
    val, grad = grid_sdf_and_grad(grid, origin, spacing, p)
    tan = jnp.zeros_like(val)
    if not isinstance(dp, SymbolicZero):
        tan = tan + jnp.sum(grad * dp, axis=-1)
    if not isinstance(dorigin, SymbolicZero):  # the query depends on p - origin only
        tan = tan - jnp.sum(grad * jnp.broadcast_to(dorigin, grad.shape), axis=-1)
    return val, tan


grid_sdf.defjvp(_grid_sdf_jvp, symbolic_zeros=True)


def grid_sdf_linear(grid, origin, spacing, p):
    """Trilinear interpolation of the grid (...,) at points (..., 3); same box rule.

    8 taps instead of 64 (18x faster with its gradient on the CPU), C0 with a piecewise
    constant gradient, and within O(h^2 curvature) of the tricubic value (0.03 mm on
    the soup can at h = 2 mm). For sums over many penetration samples, where an
    occasional gradient jump averages out; contacts and normals use the tricubic query.
    """
    dtype = p.dtype
    g = jnp.asarray(grid).astype(dtype)
    o = jnp.broadcast_to(jnp.asarray(origin).astype(dtype), p.shape)
    h = jnp.asarray(spacing).astype(dtype)
    nmax = jnp.broadcast_to(jnp.asarray([n - 1 for n in g.shape], dtype=dtype), p.shape)
    q = jnp.clip(p, o, o + nmax * h)
    u = (q - o) / h
    i = jnp.clip(jnp.floor(u), jnp.zeros_like(u), nmax - 1.0)
    t = u - i
    start = i.astype(jnp.int32).reshape(-1, 3)
    v = jax.vmap(lambda s: jax.lax.dynamic_slice(g, (s[0], s[1], s[2]), (2, 2, 2)))(start)
    v = v.reshape(p.shape[:-1] + (2, 2, 2))
    tx, ty, tz = t[..., 0], t[..., 1], t[..., 2]

    def lerp(a, b, s):
        return a + s * (b - a)

    cx = [lerp(lerp(v[..., a, 0, 0], v[..., a, 0, 1], tz),
               lerp(v[..., a, 1, 0], v[..., a, 1, 1], tz), ty) for a in (0, 1)]
    val = lerp(cx[0], cx[1], tx)
    return val + _box_distance(p, q)[0]
