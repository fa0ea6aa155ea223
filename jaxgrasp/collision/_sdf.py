"""Signed distances to the hand's collision primitives, and self-penetration.

`hand_sdf` is the exact signed distance to the union of the primitives: the minimum over
primitives of each primitive's exact SDF (negative inside). Mesh hulls enter as their
bounding polytopes (`HandGeometry.hull_normal`), whose SDF (max over planes) is exact
inside and a lower bound outside. A hard minimum is kept on
purpose: a smooth minimum (log-sum-exp with temperature tau) underestimates the distance
by up to tau log N everywhere, i.e. it would report phantom penetration near every joint
where primitives meet, while the hard minimum's gradient is the (finite) gradient of the
nearest primitive, which is what a penetration term needs.

Gradients are finite everywhere: every norm goes through a double-where safe norm
(zero gradient at exactly zero, e.g. a point on a capsule's axis or at a sphere's
centre), the segment-segment closed form guards its divisions the same way (parallel
segments, zero-length segments), and the box SDF uses only abs/max/min.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._distance import _safe_norm, _segment_distance
from ._geometry import HandGeometry

__all__ = ["hand_sdf", "primitive_sdf", "self_distances", "self_penetration"]


# --------------------------------------------------------------------------------------
# Primitive SDFs in primitive-local coordinates, (..., 3) -> (...)
# --------------------------------------------------------------------------------------


def _bcast(a: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Explicit broadcast of a trailing-aligned array (rank promotion is an error)."""
    a = jnp.asarray(a)
    return jnp.broadcast_to(a.reshape((1,) * (len(shape) - a.ndim) + a.shape), shape)


def _sdf_capsule_local(x: jax.Array, radius: jax.Array, half: jax.Array) -> jax.Array:
    radius, half = _bcast(radius, x.shape[:-1]), _bcast(half, x.shape[:-1])
    z = jnp.clip(x[..., 2], -half, half)
    d = jnp.stack([x[..., 0], x[..., 1], x[..., 2] - z], axis=-1)
    return _safe_norm(d) - radius


def _sdf_box_local(x: jax.Array, half: jax.Array) -> jax.Array:
    q = jnp.abs(x) - _bcast(half, x.shape)
    outside = _safe_norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.maximum(jnp.maximum(q[..., 0], q[..., 1]), q[..., 2]), 0.0)
    return outside + inside


def _sdf_sphere_local(x: jax.Array, radius: jax.Array) -> jax.Array:
    return _safe_norm(x) - _bcast(radius, x.shape[:-1])


def primitive_sdf(kind: str, size: Any, x_local: Any) -> jax.Array:
    """Exact SDF of one primitive in its own frame: ``"capsule"`` (radius, half-length
    along z), ``"box"`` (half-sizes), ``"sphere"`` (radius,). x_local: (..., 3)."""
    x = jnp.asarray(x_local)
    size = jnp.asarray(size, x.dtype)
    if kind == "capsule":
        return _sdf_capsule_local(x, size[0], size[1])
    if kind == "box":
        return _sdf_box_local(x, size)
    if kind == "sphere":
        return _sdf_sphere_local(x, size.reshape(-1)[0])
    raise ValueError(f"unknown primitive {kind!r}; one of capsule, box, sphere")


# --------------------------------------------------------------------------------------
# Batched evaluation
# --------------------------------------------------------------------------------------


_MAX_STATIC_RUNS = 48


def _index_runs(idx: list[int]) -> list[tuple[int, int, int]]:
    """Static index list as runs (start, length, step) with step 1 (a slice) or 0 (one
    entry repeated)."""
    runs: list[tuple[int, int, int]] = []
    for i in idx:
        if runs:
            start, n, step = runs[-1]
            if n == 1 and i in (start, start + 1):
                runs[-1] = (start, 2, i - start)
                continue
            if i == start + n * step:
                runs[-1] = (start, n + 1, step)
                continue
        runs.append((i, 1, 1))
    return runs


def _take_static(x: jax.Array, idx: Any, axis: int) -> jax.Array:
    """x[..., idx, ...] for static indices.

    As slices and broadcasts of runs of the index list (a gather's gradient is a
    scatter-add, several times slower than the slices' on the CPU). Beyond
    `_MAX_STATIC_RUNS` runs it is one gather: thousands of slices (a hand with 2,700
    self-collision pairs) made XLA compile for ten minutes.
    """
    idx = [int(i) for i in np.asarray(idx).reshape(-1)]
    axis = axis % x.ndim
    runs = _index_runs(idx)
    if len(runs) > _MAX_STATIC_RUNS:
        return jnp.take(x, np.asarray(idx, np.int32), axis=axis)
    parts = []
    for start, n, step in runs:
        if step == 1:
            parts.append(jax.lax.slice_in_dim(x, start, start + n, axis=axis))
        else:
            one = jax.lax.slice_in_dim(x, start, start + 1, axis=axis)
            parts.append(jnp.repeat(one, n, axis=axis) if n > 1 else one)
    if not parts:
        return jnp.take(x, np.zeros(0, np.int32), axis=axis)
    return parts[0] if len(parts) == 1 else jnp.concatenate(parts, axis=axis)


def _check_geometry(geom: HandGeometry, T: jax.Array) -> None:
    if not isinstance(geom, HandGeometry):
        raise TypeError(f"expected a HandGeometry, got {type(geom).__name__}")
    if T.ndim < 3 or T.shape[-3:] != (geom.n_bodies, 4, 4):
        raise ValueError(
            f"T_world_bodies must have shape (..., {geom.n_bodies}, 4, 4) (the output of "
            f"forward_kinematics for this hand), got {T.shape}"
        )


def hand_sdf(geom: HandGeometry, T_world_bodies: Any, points: Any) -> jax.Array:
    """Signed distance from world points to the union of the hand's collision primitives.

    Args:
        geom: the hand's `HandGeometry`.
        T_world_bodies: (..., n_bodies, 4, 4) body poses (`forward_kinematics`).
        points: (..., P, 3) world points (e.g. object surface samples, to measure
            object-into-hand penetration).

    Returns:
        (..., P) signed distance, negative inside the hand; the batch axes of the two
        arguments broadcast. Dtype follows `points`.
    """
    x = jnp.asarray(points)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(geom.box_size.dtype)
    T = jnp.asarray(T_world_bodies, x.dtype)
    _check_geometry(geom, T)
    if x.ndim < 2 or x.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., P, 3), got {x.shape}")
    g = geom if geom.box_size.dtype == x.dtype else geom.astype(x.dtype)
    batch = jnp.broadcast_shapes(T.shape[:-3], x.shape[:-2])
    T = jnp.broadcast_to(T, (*batch, *T.shape[-3:]))
    x = jnp.broadcast_to(x, (*batch, *x.shape[-2:]))
    # Every primitive as a rounded box (half-sizes h, radius r) in its own frame: a
    # capsule is (0, 0, half) with its radius, a sphere (0, 0, 0) with its radius, a box
    # its half-sizes with r = 0; the rounded-box SDF is exact for all three.
    Rts, hs, rs = [], [], []
    if g.capsule_body:
        Tc = jnp.einsum("...gij,gjk->...gik", _take_static(T, g.capsule_body, -3),
                        g.capsule_T)
        Rts.append(Tc[..., :3, :])
        zero = jnp.zeros_like(g.capsule_size[:, 1])
        hs.append(jnp.stack([zero, zero, g.capsule_size[:, 1]], axis=-1))
        rs.append(g.capsule_size[:, 0])
    if g.box_body:
        Tb = jnp.einsum("...gij,gjk->...gik", _take_static(T, g.box_body, -3),
                        g.box_T)
        Rts.append(Tb[..., :3, :])
        hs.append(g.box_size)
        rs.append(jnp.zeros_like(g.box_size[:, 0]))
    if g.sphere_body:
        Ts = _take_static(T, g.sphere_body, -3)
        c = jnp.einsum("...gij,gj->...gi", Ts[..., :3, :3], g.sphere_center) + Ts[..., :3, 3]
        Rts.append(jnp.concatenate([Ts[..., :3, :3], c[..., None]], axis=-1))
        hs.append(jnp.zeros((len(g.sphere_body), 3), x.dtype))
        rs.append(g.sphere_radius.reshape(-1))
    if not g.hull_body:
        Rt = jnp.concatenate(Rts, axis=-3)  # (..., G, 3, 4)
        return _union_sdf(Rt, x, jnp.concatenate(hs), jnp.concatenate(rs))
    # Mesh hulls join the same minimum (one pick of the nearest primitive's pose in the
    # derivative; a separate minimum over hulls cost a second one).
    Th = jnp.einsum("...gij,gjk->...gik", _take_static(T, g.hull_body, -3), g.hull_T)
    Rts.append(Th[..., :3, :])
    G = sum(a.shape[-3] for a in Rts[:-1])
    h = jnp.concatenate(hs) if hs else jnp.zeros((0, 3), x.dtype)
    r = jnp.concatenate(rs) if rs else jnp.zeros((0,), x.dtype)
    return _mixed_union_sdf(jnp.concatenate(Rts, axis=-3), x, h, r, g.hull_normal,
                            g.hull_offset)


def _hull_distances(Rt: jax.Array, x: jax.Array, N: jax.Array, off: jax.Array):
    """Polytope SDF (max over planes) of every hull at every point, and the plane that
    attains it: ((..., P, H), (..., P, H) int32).

    The planes are moved to the world ((..., F, 3) normals and offsets, small), then
    evaluated one plane at a time on (..., P) arrays with a running maximum, which XLA
    fuses into one pass over the points. Measured on the Shadow hand's energy +
    gradient at batch 1024 (6 hulls): 661 ms, against 613 ms with its meshes as
    bounding boxes and 864 ms with one (..., P, F) contraction per hull and the hulls'
    own minimum and derivative pick beside the boxes'.
    """
    vals, args = [], []
    xs = [x[..., i] for i in range(3)]  # (..., P) each
    for h in range(N.shape[0]):
        R, t = Rt[..., h, :, :3], Rt[..., h, :, 3]  # (..., 3, 3), (..., 3)
        n_w = jnp.einsum("...ij,fj->...fi", R, N[h])  # (..., F, 3)
        o_w = off[h] + jnp.einsum("...fi,...i->...f", n_w, t)  # (..., F)
        best = arg = None
        for f in range(N.shape[1]):
            s_f = (xs[0] * n_w[..., None, f, 0] + xs[1] * n_w[..., None, f, 1]
                   + xs[2] * n_w[..., None, f, 2] - o_w[..., None, f])
            if best is None:
                best, arg = s_f, jnp.zeros(s_f.shape, jnp.int32)
            else:
                arg = jnp.where(s_f > best, jnp.int32(f), arg)
                best = jnp.maximum(best, s_f)
        vals.append(best)
        args.append(arg)
    return jnp.stack(vals, axis=-1), jnp.stack(args, axis=-1)


@jax.custom_jvp
def _mixed_union_sdf(Rt: jax.Array, x: jax.Array, h: jax.Array, r: jax.Array, N: jax.Array,
                     off: jax.Array) -> jax.Array:
    """min over G rounded boxes and H hull polytopes at points x (..., P, 3).

    Rt (..., G + H, 3, 4): the boxes' poses, then the hulls'; h (G, 3), r (G,) the
    boxes' sizes; N (H, F, 3), off (H, F) the polytopes ``N_f . R^T (x - t) <= off_f``.
    A polytope's SDF (max over its planes) is exact inside, a lower bound outside.
    Derivative: that of the nearest primitive alone, for a hull its attaining plane
    (custom JVP, as `_union_sdf`).
    """
    G = h.shape[0]
    d_b = _union_distances(Rt[..., :G, :, :], x, h, r)
    d_h, _ = _hull_distances(Rt[..., G:, :, :], x, N, off)
    return jnp.minimum(jnp.min(d_b, axis=-1, initial=jnp.inf), jnp.min(d_h, axis=-1))


@_mixed_union_sdf.defjvp
def _mixed_union_sdf_jvp(primals, tangents):
    Rt, x, h, r, N, off = primals
    dRt, dx, dh, dr, dN, doff = tangents
    G, H, F = h.shape[0], N.shape[0], N.shape[1]
    d_b = _union_distances(Rt[..., :G, :, :], x, h, r)
    d_h, arg = _hull_distances(Rt[..., G:, :, :], x, N, off)
    d_min, sel = _nearest(jnp.concatenate([d_b, d_h], axis=-1))  # over G + H
    Rt_s = _pick(Rt, sel)
    dRt_s = _pick(dRt, sel)
    R_s, t_s = Rt_s[..., :3], Rt_s[..., 3]
    dR_s, dt_s = dRt_s[..., :3], dRt_s[..., 3]
    rel = x - t_s
    xl = _rt_apply(R_s, rel)  # R^T (x - t)
    dxl = _rt_apply(dR_s, rel) + _rt_apply(R_s, dx - dt_s)
    # Box branch (where a hull won, box 0's sizes stand in: that value is discarded).
    if G:
        bsel = jnp.minimum(sel, G - 1)
        h_s, r_s, dh_s, dr_s = h[bsel], r[bsel], dh[bsel], dr[bsel]
    else:
        h_s = dh_s = jnp.zeros((*sel.shape, 3), x.dtype)
        r_s = dr_s = jnp.zeros(sel.shape, x.dtype)
    _, tan_b = jax.jvp(_rounded_box_local, (xl, h_s, r_s), (dxl, dh_s, dr_s))
    # Hull branch: the attaining plane of the selected hull (index 0 where a box won).
    is_hull = sel >= G
    hsel = jnp.clip(sel - G, 0, H - 1)
    flat = hsel * F + jnp.take_along_axis(arg, hsel[..., None], axis=-1)[..., 0]
    n_l = jnp.take(N.reshape(H * F, 3), flat, axis=0)  # (..., P, 3) hull-frame normal
    dn_l = jnp.take(dN.reshape(H * F, 3), flat, axis=0)
    doff_l = jnp.take(doff.reshape(H * F), flat, axis=0)
    tan_h = jnp.sum(n_l * dxl, -1) + jnp.sum(dn_l * xl, -1) - doff_l
    return d_min, jnp.where(is_hull, tan_h, tan_b)


def _rounded_box_local(xl: jax.Array, h: jax.Array, r: jax.Array) -> jax.Array:
    """Exact SDF of a box of half-sizes h (..., 3) rounded by r (...): (..., 3) -> (...)."""
    q = jnp.abs(xl) - h
    outside = _safe_norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.maximum(jnp.maximum(q[..., 0], q[..., 1]), q[..., 2]), 0.0)
    return outside + inside - r


def _rt_apply(R: jax.Array, v: jax.Array) -> jax.Array:
    """R^T v for (..., 3, 3), (..., 3) as multiply-adds (no batched 3x3 dots)."""
    return jnp.stack([v[..., 0] * R[..., 0, i] + v[..., 1] * R[..., 1, i]
                      + v[..., 2] * R[..., 2, i] for i in range(3)], axis=-1)


def _union_distances(Rt: jax.Array, x: jax.Array, h: jax.Array, r: jax.Array) -> jax.Array:
    """Rounded-box SDF of every primitive at every point: (..., P, G).

    Written per coordinate on (..., P, G) arrays, so that no (..., P, G, 3) array of
    local coordinates is formed: XLA fuses the poses and points into the distances in
    one loop. Stacking the local coordinates on a trailing axis of 3 first was the
    largest kernel of the synthesis energy (Allegro, batch 256: a 25 MB array, ~16 ms of
    ~120 ms per energy + gradient call). (A running minimum over G in Python instead,
    with no (..., P, G) array at all, was 1.6x slower: XLA did not fuse the chain well.)
    """
    shape = (*x.shape[:-1], Rt.shape[-3])
    R = Rt[..., None, :, :, :3]  # (..., 1, G, 3, 3)
    t = Rt[..., None, :, :, 3]  # (..., 1, G, 3)
    rel = [x[..., :, None, i] - t[..., i] for i in range(3)]  # (..., P, G) each
    q = [
        jnp.abs(rel[0] * R[..., 0, i] + rel[1] * R[..., 1, i] + rel[2] * R[..., 2, i])
        - _bcast(h[:, i], shape)
        for i in range(3)
    ]
    outside = jnp.sqrt(sum(jnp.square(jnp.maximum(qi, 0.0)) for qi in q))
    inside = jnp.minimum(jnp.maximum(jnp.maximum(q[0], q[1]), q[2]), 0.0)
    return outside + inside - _bcast(r, shape)


def _nearest(d: jax.Array) -> tuple[jax.Array, jax.Array]:
    """min over the last axis and the first index attaining it (``jnp.argmin``'s), as
    two plain min-reductions: XLA's CPU argmin (one value-and-index reduction) took 3x
    the time of the minimum (Allegro, batch 1024 x 384 points x 21 primitives: 64 ms
    against 21 ms). A NaN row selects the last index (in range)."""
    d_min = jnp.min(d, axis=-1)
    n = d.shape[-1]
    iota = jax.lax.broadcasted_iota(jnp.int32, d.shape, d.ndim - 1)
    first = jnp.min(jnp.where(d == d_min[..., None], iota, n - 1), axis=-1)
    return d_min, first


def _pick(Rt: jax.Array, sel: jax.Array) -> jax.Array:
    """The poses (..., G, 3, 4) at the indices sel (..., P): (..., P, 3, 4), by a gather
    along G (its transpose a scatter-add). Measured in the object-into-hand gradient
    (batch 1024, 384 points, 21 primitives), with `_nearest`: 68 ms against 137 ms for
    the one-hot products this replaced (173 ms with argmin)."""
    flat = Rt.reshape(*Rt.shape[:-2], 12)
    out = jnp.take_along_axis(flat, sel[..., None], axis=-2)
    return out.reshape(*sel.shape, 3, 4)


@jax.custom_jvp
def _union_sdf(Rt: jax.Array, x: jax.Array, h: jax.Array, r: jax.Array) -> jax.Array:
    """min over G primitives (poses Rt (..., G, 3, 4), sizes h (G, 3), r (G,)) of the
    rounded-box SDF at points x (..., P, 3): (..., P).

    Its derivative is that of the nearest primitive alone (custom JVP, `_nearest` and
    `_pick`): autodiff of the minimum carried a (..., P, G) mask and every primitive's
    local gradient through the backward pass, the largest cost of the synthesis energy
    after the object SDF.
    """
    return jnp.min(_union_distances(Rt, x, h, r), axis=-1)


@_union_sdf.defjvp
def _union_sdf_jvp(primals, tangents):
    Rt, x, h, r = primals
    dRt, dx, dh, dr = tangents
    d_min, sel = _nearest(_union_distances(Rt, x, h, r))
    Rt_s = _pick(Rt, sel)
    dRt_s = _pick(dRt, sel)
    R_s, t_s = Rt_s[..., :3], Rt_s[..., 3]
    dR_s, dt_s = dRt_s[..., :3], dRt_s[..., 3]
    rel = x - t_s
    xl_s = _rt_apply(R_s, rel)  # R^T (x - t)
    dxl_s = _rt_apply(dR_s, rel) + _rt_apply(R_s, dx - dt_s)
    val, tan = jax.jvp(_rounded_box_local, (xl_s, h[sel], r[sel]),
                       (dxl_s, dh[sel], dr[sel]))
    return d_min, tan


def _self_world(geom: HandGeometry, T: jax.Array) -> tuple[jax.Array, jax.Array]:
    Tq = _take_static(T, geom.self_body, -3)  # (..., Nq, 4, 4)
    R, t = Tq[..., :3, :3], Tq[..., :3, 3]
    A = jnp.einsum("...qij,qj->...qi", R, geom.self_a) + t
    B = jnp.einsum("...qij,qj->...qi", R, geom.self_b) + t
    # (einsum outputs and t share rank: no implicit rank promotion)
    return A, B


def self_distances(geom: HandGeometry, T_world_bodies: Any) -> jax.Array:
    """Signed distance of every self-collision pair, (..., n_pairs), in `geom.self_pairs`
    order: segment distance minus both radii (negative = penetration depth)."""
    T = jnp.asarray(T_world_bodies)
    if not jnp.issubdtype(T.dtype, jnp.floating):
        T = T.astype(geom.self_a.dtype)
    _check_geometry(geom, T)
    g = geom if geom.self_a.dtype == T.dtype else geom.astype(T.dtype)
    if not g.self_pairs:
        return jnp.zeros((*T.shape[:-3], 0), T.dtype)
    A, B = _self_world(g, T)
    i = np.array([p[0] for p in g.self_pairs])
    j = np.array([p[1] for p in g.self_pairs])
    dist = _segment_distance(_take_static(A, i, -2), _take_static(B, i, -2),
                             _take_static(A, j, -2), _take_static(B, j, -2))
    return dist - _bcast(g.self_radius[i] + g.self_radius[j], dist.shape)


def self_penetration(
    geom: HandGeometry, T_world_bodies: Any, *, smoothing: float = 1e-4
) -> jax.Array:
    """Total self-penetration depth of the hand, (...,).

    Sum over the static pairs of ``huber(max(-distance, 0))``: for depth p <= 0 zero, for
    0 < p < smoothing ``p^2 / (2 smoothing)``, beyond ``p - smoothing / 2`` (C1, so the
    gradient does not jump when a pair starts touching; ``smoothing=0`` gives the plain
    depth sum). Units: metres.
    """
    d = self_distances(geom, T_world_bodies)
    p = jnp.maximum(-d, 0.0)
    if smoothing > 0:
        s = jnp.asarray(smoothing, d.dtype)
        p = jnp.where(p < s, p * p / (2 * s), p - s / 2)
    return p.sum(-1)
