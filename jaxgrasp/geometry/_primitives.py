"""Analytic signed distances, normals, surface samples and meshes of the primitives.

All functions work in the primitive's own frame: centred at the origin, axis ``z`` for the
cylinder and the capsule. Sizes (``params``):

===========  ===================================  =========================
kind         params                               default (built-in)
===========  ===================================  =========================
sphere       (radius,)                            (0.035,)
box          (hx, hy, hz) half-extents            (0.025, 0.035, 0.05)
cylinder     (radius, half-height along z)        (0.03, 0.06)
capsule      (radius, half-length of the segment) (0.02, 0.04)
===========  ===================================  =========================

Smoothness. The sphere and capsule distances are smooth except on their medial set (the
centre, the capsule's segment). The box and the cylinder distances are exact and therefore
have kinks: their gradient is discontinuous on the medial planes inside and across the
surface at edges and rims (the outside distance to an edge is smooth; its gradient turns by
90 degrees where the surface does). Everywhere, including on those sets, the value and its
``jax.grad`` are finite, and the normal returned by ``primitive_normal`` is a unit vector:
the gradient where it exists, otherwise a one-sided gradient picked by a fixed tie rule
(``sign(0) = +1``, the first largest axis, the ``+x`` radial direction on an axis, ``+z`` at
a sphere's centre).

Rejected: smoothed (rounded) boxes. They would make the gradient continuous but change the
geometry that the physics check sees, and a grasp optimizer does not need second-order
smoothness at an edge to move a contact off it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..lie import safe_norm

__all__ = [
    "PRIMITIVE_DEFAULTS",
    "PRIMITIVE_NPARAMS",
    "primitive_sdf",
    "primitive_sdf_and_normal",
    "primitive_sample_surface",
    "primitive_mesh",
]

PRIMITIVE_DEFAULTS: dict[str, tuple[float, ...]] = {
    "sphere": (0.035,),
    "box": (0.025, 0.035, 0.05),
    "cylinder": (0.03, 0.06),
    "capsule": (0.02, 0.04),
}
PRIMITIVE_NPARAMS = {"sphere": 1, "box": 3, "cylinder": 2, "capsule": 2}


def _sgn(x):
    """``sign(x)`` with ``sign(0) = +1`` (so that ``x * _sgn(x) = |x|`` has derivative 1)."""
    return jnp.where(x >= 0, jnp.ones_like(x), -jnp.ones_like(x))


def _unit(v, fallback):
    """``v / |v|`` along the last axis, ``fallback`` where ``v == 0`` (double where)."""
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    zero = n2 <= 0
    n = jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2))
    fb = jnp.broadcast_to(jnp.asarray(fallback, dtype=v.dtype), v.shape)
    return jnp.where(zero, fb, v / n)


def _box(p, b):
    b = jnp.broadcast_to(b, p.shape)
    s = _sgn(p)
    q = p * s - b
    o = jnp.maximum(q, 0.0)
    qmax = jnp.max(q, axis=-1)
    d = safe_norm(o) + jnp.minimum(qmax, 0.0)
    # normal: outside the direction from the closest surface point, inside the face axis
    j = jnp.argmax(q, axis=-1)
    inside_n = jnp.eye(3, dtype=p.dtype)[j] * s
    n = jnp.where(qmax[..., None] > 0, _unit(o * s, inside_n), inside_n)
    return d, n


def _cylinder(p, r, h):
    xy = p[..., :2]
    rho = safe_norm(xy)
    sz = _sgn(p[..., 2])
    dr = rho - r
    dz = p[..., 2] * sz - h
    o = jnp.stack([jnp.maximum(dr, 0.0), jnp.maximum(dz, 0.0)], axis=-1)
    d = safe_norm(o) + jnp.minimum(jnp.maximum(dr, dz), 0.0)
    zero = jnp.zeros_like(rho)
    e_r = _unit(xy, jnp.array([1.0, 0.0], dtype=p.dtype))
    radial = jnp.concatenate([e_r, zero[..., None]], axis=-1)
    axial = jnp.stack([zero, zero, sz], axis=-1)
    inside_n = jnp.where((dr > dz)[..., None], radial, axial)
    out = radial * o[..., 0:1] + axial * o[..., 1:2]
    n = jnp.where((jnp.maximum(dr, dz) > 0)[..., None], _unit(out, inside_n), inside_n)
    return d, n


def _capsule(p, r, h):
    cz = jnp.clip(p[..., 2], -h, h)
    v = p - jnp.stack([jnp.zeros_like(cz), jnp.zeros_like(cz), cz], axis=-1)
    d = safe_norm(v) - r
    n = _unit(v, jnp.array([1.0, 0.0, 0.0], dtype=p.dtype))
    return d, n


def _sphere(p, r):
    d = safe_norm(p) - r
    n = _unit(p, jnp.array([0.0, 0.0, 1.0], dtype=p.dtype))
    return d, n


def primitive_sdf_and_normal(kind: str, params, p):
    """Signed distance (..., ) and outward unit normal (..., 3) of points ``p`` (..., 3).

    ``params`` is cast to the dtype of ``p``; see the module doc for sizes and tie rules.
    """
    params = jnp.asarray(params).astype(p.dtype)
    if kind == "sphere":
        return _sphere(p, params[0])
    if kind == "box":
        return _box(p, params)
    if kind == "cylinder":
        return _cylinder(p, params[0], params[1])
    if kind == "capsule":
        return _capsule(p, params[0], params[1])
    raise ValueError(f"not a primitive kind: {kind!r}")


def primitive_sdf(kind: str, params, p):
    """Signed distance (...,) of points ``p`` (..., 3); negative inside."""
    return primitive_sdf_and_normal(kind, params, p)[0]


# ---------------------------------------------------------------- NumPy side (load time)


def _disk(rng, n, r):
    rad = r * np.sqrt(rng.uniform(size=n))
    ang = rng.uniform(0.0, 2 * np.pi, size=n)
    return rad * np.cos(ang), rad * np.sin(ang)


def primitive_sample_surface(kind: str, params, n: int, rng: np.random.Generator):
    """Uniform (area-weighted) points (n, 3) and outward normals (n, 3) on the surface."""
    params = np.asarray(params, dtype=np.float64)
    if kind == "sphere":
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return params[0] * u, u
    if kind == "box":
        b = params
        areas = np.array([b[1] * b[2], b[0] * b[2], b[0] * b[1]] * 2)
        face = rng.choice(6, size=n, p=areas / areas.sum())
        axis, side = face % 3, np.where(face < 3, 1.0, -1.0)
        pts = rng.uniform(-1.0, 1.0, size=(n, 3)) * b
        pts[np.arange(n), axis] = side * b[axis]
        nrm = np.zeros((n, 3))
        nrm[np.arange(n), axis] = side
        return pts, nrm
    r, h = params
    if kind == "cylinder":
        areas = np.array([2 * np.pi * r * 2 * h, np.pi * r * r, np.pi * r * r])
    elif kind == "capsule":
        areas = np.array([2 * np.pi * r * 2 * h, 2 * np.pi * r * r, 2 * np.pi * r * r])
    else:
        raise ValueError(f"not a primitive kind: {kind!r}")
    part = rng.choice(3, size=n, p=areas / areas.sum())
    pts = np.zeros((n, 3))
    nrm = np.zeros((n, 3))
    side = part == 0
    ang = rng.uniform(0.0, 2 * np.pi, size=n)
    c, s = np.cos(ang), np.sin(ang)
    z = rng.uniform(-h, h, size=n)
    pts[side] = np.stack([r * c, r * s, z], axis=1)[side]
    nrm[side] = np.stack([c, s, np.zeros(n)], axis=1)[side]
    for idx, sgn in ((1, 1.0), (2, -1.0)):
        m = part == idx
        if kind == "cylinder":
            x, y = _disk(rng, n, r)
            pts[m] = np.stack([x, y, np.full(n, sgn * h)], axis=1)[m]
            nrm[m] = np.array([0.0, 0.0, sgn])
        else:  # hemisphere cap: uniform direction with sign(z) = sgn
            u = rng.normal(size=(n, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            u[:, 2] = sgn * np.abs(u[:, 2])
            pts[m] = (r * u + np.array([0.0, 0.0, sgn * h]))[m]
            nrm[m] = u[m]
    return pts, nrm


def primitive_mesh(kind: str, params, sections: int = 48):
    """A watertight triangle mesh ``(vertices (V, 3), faces (F, 3))`` of the primitive.

    For display, initialization hulls and export only: the SDF stays analytic.
    """
    import trimesh

    params = np.asarray(params, dtype=np.float64)
    if kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=params[0])
    elif kind == "box":
        m = trimesh.creation.box(extents=2 * params)
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(
            radius=params[0], height=2 * params[1], sections=sections
        )
    elif kind == "capsule":
        m = trimesh.creation.capsule(
            height=2 * params[1], radius=params[0], count=[sections, sections]
        )
    else:
        raise ValueError(f"not a primitive kind: {kind!r}")
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
