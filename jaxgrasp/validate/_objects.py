"""Temporary object adapter (until `jaxgrasp.geometry` lands): object spec -> physics shapes.

Handles primitive specs (``sphere:r``, ``box:hx,hy,hz``, ``cylinder:r,hh``,
``capsule:r,hh``) and mesh paths (one convex hull piece, via trimesh). Scale multiplies
every length.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

_PRIMITIVES = {"sphere": 1, "box": 3, "cylinder": 2, "capsule": 2}


@dataclass(frozen=True)
class PhysicsShape:
    kind: str  # "sphere" | "box" | "cylinder" | "capsule" | "mesh"
    params: tuple[float, ...]  # primitive size (MuJoCo geom size convention)
    pieces: tuple[tuple[np.ndarray, np.ndarray], ...]  # convex pieces (V, 3), (F, 3)


def object_shape(spec: str, scale: float = 1.0) -> PhysicsShape:
    spec = str(spec)
    head, sep, rest = spec.partition(":")
    if sep and head in _PRIMITIVES:
        try:
            vals = tuple(float(v) * scale for v in rest.split(","))
        except ValueError:
            raise ValueError(f"bad object spec {spec!r}: sizes must be numbers") from None
        if len(vals) != _PRIMITIVES[head] or min(vals) <= 0:
            raise ValueError(
                f"bad object spec {spec!r}: {head} takes {_PRIMITIVES[head]} positive sizes"
            )
        return PhysicsShape(head, vals, ())
    if not os.path.isfile(spec):
        raise FileNotFoundError(f"object mesh file not found: {spec!r}")
    import trimesh

    mesh = trimesh.load(spec, force="mesh")
    hull = mesh.convex_hull
    V = np.asarray(hull.vertices, np.float64) * scale
    F = np.asarray(hull.faces, np.int64)
    return PhysicsShape("mesh", (), ((V, F),))
