"""Built-in objects, made procedurally (no data files, no download).

Primitives by name use their default sizes (``_primitives.PRIMITIVE_DEFAULTS``). The
household meshes are built here in NumPy, in metres, centred at their bounding-box centre,
each as a list of closed, outward-wound *components* whose union is the object, together
with an exact (or stated) convex decomposition for physics:

* ``bottle``: a solid of revolution (48 sections) of a 10 cm bottle profile. Its convex
  pieces are the slabs between consecutive profile rings, each a frustum of a regular
  polygon: exactly the mesh.
* ``mug``: a cup (revolved wall with a floor, 7.5 cm diameter, 9 cm tall, 4 mm wall) and a
  D-shaped handle (elliptic tube swept along a half ellipse whose flat end caps sit inside
  the wall). The components overlap where the handle enters the wall; the SDF grid is
  the minimum of the components' exact signed distances (exact outside the union) and
  surface samples are rejected where they lie inside the other component. Convex pieces:
  the floor slab (exact), 16 wall sectors of 3 mesh sections each (the hull of a sector
  replaces its concave inner arc by a chord: at most 0.7 mm into the cavity) and 12
  handle segments (hulls of 3 consecutive tube sections).
"""

from __future__ import annotations

import functools

import numpy as np

from ._distance import MeshDistance
from ._primitives import PRIMITIVE_DEFAULTS

__all__ = ["BUILTIN_OBJECTS", "builtin_mesh", "builtin_pieces", "BUILTIN_VERSION"]

BUILTIN_VERSION = 1
_SECTIONS = 48

BUILTIN_OBJECTS: dict[str, str] = {
    "sphere": "sphere, radius 3.5 cm (analytic)",
    "box": "box, 5 x 7 x 10 cm (analytic)",
    "cylinder": "cylinder along z, radius 3 cm, height 12 cm (analytic)",
    "capsule": "capsule along z, radius 2 cm, segment 8 cm (12 cm tall, analytic)",
    "bottle": "bottle, 6 cm diameter, 10 cm tall, with neck and cap (mesh, revolved)",
    "mug": "mug, 7.5 cm diameter, 9 cm tall, with a D handle (10 cm across; mesh)",
}
assert set(PRIMITIVE_DEFAULTS) <= set(BUILTIN_OBJECTS)


def _revolve(profile, sections: int = _SECTIONS):
    """Closed solid of revolution about z of an (r, z) polyline from axis to axis.

    ``profile`` (n, 2): first and last points on the axis (r = 0), the others r > 0,
    ordered so that the solid lies to the left when walking it in (r, z) (counterclockwise
    around the solid's cross-section): then the faces point outward.

    Returns ``(vertices, faces, rings)`` with ``rings[i]`` the (sections, 3) vertex ring of
    interior profile point ``i``.
    """
    prof = np.asarray(profile, dtype=np.float64)
    assert prof[0, 0] == 0 and prof[-1, 0] == 0 and np.all(prof[1:-1, 0] > 0)
    ang = 2 * np.pi * np.arange(sections) / sections
    c, s = np.cos(ang), np.sin(ang)
    rings = [
        np.stack([r * c, r * s, np.full(sections, z)], axis=1) for r, z in prof[1:-1]
    ]
    nr = len(rings)
    verts = np.concatenate(
        [[[0.0, 0.0, prof[0, 1]]], np.concatenate(rings), [[0.0, 0.0, prof[-1, 1]]]]
    )
    top = len(verts) - 1
    j = np.arange(sections)
    jn = (j + 1) % sections
    faces = []
    faces.append(np.stack([np.zeros(sections, int), 1 + jn, 1 + j], axis=1))
    for i in range(nr - 1):
        a = 1 + i * sections + j
        b = 1 + i * sections + jn
        a2 = a + sections
        b2 = b + sections
        faces.append(np.stack([a, b, b2], axis=1))
        faces.append(np.stack([a, b2, a2], axis=1))
    last = 1 + (nr - 1) * sections
    faces.append(np.stack([np.full(sections, top), last + j, last + jn], axis=1))
    faces = np.concatenate(faces).astype(np.int64)
    # Orientation: make the enclosed volume positive (outward normals).
    tri = verts[faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    if vol < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces, rings


def _bottle():
    z = [
        0.0,
        0.0,
        0.002,
        0.006,
        0.058,
        0.066,
        0.074,
        0.080,
        0.084,
        0.089,
        0.090,
        0.100,
        0.100,
    ]
    r = [
        0.0,
        0.027,
        0.0295,
        0.030,
        0.030,
        0.0285,
        0.024,
        0.017,
        0.0125,
        0.0125,
        0.0135,
        0.0135,
        0.0,
    ]
    prof = np.stack([r, np.asarray(z) - 0.05], axis=1)
    v, f, rings = _revolve(prof)
    pieces = [np.concatenate([rings[i], rings[i + 1]]) for i in range(len(rings) - 1)]
    return [(v, f)], pieces, [functools.partial(revolved_sdf, prof)]


# Mug dimensions (m).
_R, _H, _T, _TB = 0.0375, 0.09, 0.004, 0.006
_HA, _HB, _HN, _HY = 0.022, 0.028, 0.0045, 0.007  # handle arc semi-axes, tube semi-axes
_HANDLE_RINGS, _HANDLE_SEC = 25, 24


def _handle():
    xc, zc = _R - _T / 2, _H / 2
    phi = np.linspace(0.0, np.pi, _HANDLE_RINGS)
    psi = 2 * np.pi * np.arange(_HANDLE_SEC) / _HANDLE_SEC
    rings = []
    for p in phi:
        cen = np.array([xc + _HA * np.sin(p), 0.0, zc + _HB * np.cos(p)])
        nrm = np.array([_HB * np.sin(p), 0.0, _HA * np.cos(p)])
        nrm /= np.linalg.norm(nrm)
        ring = (
            cen
            + (_HN * np.cos(psi))[:, None] * nrm
            + (_HY * np.sin(psi))[:, None] * np.array([0.0, 1.0, 0.0])
        )
        rings.append(ring)
    k = _HANDLE_SEC
    verts = np.concatenate(
        [np.concatenate(rings), [rings[0].mean(0)], [rings[-1].mean(0)]]
    )
    c0, c1 = len(verts) - 2, len(verts) - 1
    j = np.arange(k)
    jn = (j + 1) % k
    faces = [np.stack([np.full(k, c0), jn, j], axis=1)]
    for i in range(_HANDLE_RINGS - 1):
        a, b = i * k + j, i * k + jn
        faces += [np.stack([a, b, b + k], axis=1), np.stack([a, b + k, a + k], axis=1)]
    last = (_HANDLE_RINGS - 1) * k
    faces.append(np.stack([np.full(k, c1), last + j, last + jn], axis=1))
    faces = np.concatenate(faces).astype(np.int64)
    tri = verts[faces]
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() < 0:
        faces = faces[:, ::-1].copy()
    pieces = [np.concatenate(rings[i : i + 3]) for i in range(0, _HANDLE_RINGS - 1, 2)]
    return (verts, faces), pieces


def _mug():
    r_in = _R - _T
    prof = np.array(
        [
            [0.0, 0.0],
            [_R - 0.003, 0.0],
            [_R, 0.003],
            [_R, _H],
            [r_in, _H],
            [r_in, _TB],
            [0.0, _TB],
        ]
    )
    cup_v, cup_f, rings = _revolve(prof)
    handle, handle_pieces = _handle()
    floor = np.concatenate([rings[0], rings[1], rings[1] * [1, 1, 0] + [0, 0, _TB]])
    pieces = [floor]
    outer, inner = rings[2], rings[3]  # at z = H
    step = 3
    for s in range(0, _SECTIONS, step):
        idx = np.arange(s, s + step + 1) % _SECTIONS
        top = np.concatenate([outer[idx], inner[idx]])
        bot = top * [1, 1, 0] + [0, 0, _TB]
        pieces.append(np.concatenate([top, bot]))
    pieces += handle_pieces
    comps = [(cup_v, cup_f), handle]
    allv = np.concatenate([cup_v, handle[0]])
    shift = -0.5 * (allv.min(0) + allv.max(0))
    comps = [(v + shift, f) for v, f in comps]
    pieces = [p + shift for p in pieces]
    handle_md = MeshDistance(*comps[1])

    def cup_sdf(points, band=np.inf):
        return revolved_sdf(prof, np.asarray(points) - shift)

    return comps, pieces, [cup_sdf, handle_md.signed_distance]


def revolved_sdf(profile, points, band=np.inf):
    """Exact signed distance (P,) of points (P, 3) to the smooth solid of revolution
    about z of an axis-to-axis ``(r, z)`` profile (see ``_revolve``).

    The closest surface point of ``p`` lies in the meridian half-plane through ``p``, so
    this is the 2D distance from ``(|p_xy|, p_z)`` to the profile polyline (the axis
    segment that closes it is not surface), negative inside the closed polygon.
    ``band`` is accepted for interface compatibility (always exact).
    """
    prof = np.asarray(profile, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    q = np.stack([np.linalg.norm(pts[:, :2], axis=1), pts[:, 2]], axis=1)  # (P, 2)
    a, b = prof[:-1], prof[1:]  # segments of the polyline
    ab = b - a
    t = np.clip(
        np.einsum("psd,sd->ps", q[:, None, :] - a[None], ab)
        / np.einsum("sd,sd->s", ab, ab),
        0.0,
        1.0,
    )
    closest = a[None] + t[..., None] * ab[None]
    dist = np.sqrt(((q[:, None, :] - closest) ** 2).sum(-1)).min(axis=1)
    # even-odd point in polygon over the closed polygon (polyline + axis segment)
    poly = np.concatenate([prof, prof[:1]])
    pa, pb = poly[:-1], poly[1:]
    y = q[:, 1:2]
    crosses = (pa[None, :, 1] > y) != (pb[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = pa[None, :, 0] + (y - pa[None, :, 1]) * (
            pb[None, :, 0] - pa[None, :, 0]
        ) / (pb[None, :, 1] - pa[None, :, 1])
    inside = (np.sum(crosses & (q[:, 0:1] < xint), axis=1) % 2) == 1
    return np.where(inside, -dist, dist).reshape(np.shape(points)[:-1])


_BUILDERS = {"bottle": _bottle, "mug": _mug}


@functools.cache
def _build(name: str):
    return _BUILDERS[name]()


def builtin_mesh(name: str):
    """``(components, convex_piece_points)`` of a built-in mesh object (object frame).

    ``components``: list of closed ``(vertices, faces)``; ``convex_piece_points``: list of
    (k, 3) point sets whose convex hulls are the physics pieces.
    """
    comps, pieces, _ = _build(name)
    return comps, pieces


def builtin_sdf(name: str):
    """Signed-distance functions ``f(points (P, 3)) -> (P,)``, one per component.

    Revolved parts use the exact distance to the *smooth* solid of revolution (the
    48-section mesh deviates from it by at most r (1 - cos(pi/48)) = 0.07 mm at r = 3.75
    cm); other parts the exact distance to their mesh.
    """
    return _build(name)[2]


def builtin_pieces(name: str):
    """Convex pieces ``[(vertices, faces)]`` (hulls) of a built-in mesh object."""
    from scipy.spatial import ConvexHull

    out = []
    for pts in builtin_mesh(name)[1]:
        hull = ConvexHull(pts)
        faces = _outward(pts, hull.simplices, pts[hull.vertices].mean(0))
        used = np.unique(faces)
        remap = np.full(len(pts), -1)
        remap[used] = np.arange(len(used))
        out.append((pts[used].copy(), remap[faces]))
    return out


def _outward(pts, simplices, centre):
    tri = pts[simplices]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", n, tri[:, 0] - centre) < 0
    s = simplices.copy()
    s[flip] = s[flip][:, ::-1]
    return s.astype(np.int64)


def mesh_kinds():
    """Names of the built-in objects that are meshes (not analytic primitives)."""
    return tuple(_BUILDERS)
