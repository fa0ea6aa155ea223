"""Hand collision geometry: primitives from the MJCF, signed distances, self-collision,
surface samples and contact candidates (issue 4, "Hand geometry").

MuJoCo is imported lazily, only by the extraction (`hand_geometry`, `contact_candidates`
need a compiled MJCF); the SDFs are pure JAX.
"""

from ._geometry import HandGeometry as HandGeometry
from ._geometry import hand_geometry as hand_geometry
from ._sdf import hand_sdf as hand_sdf
from ._sdf import primitive_sdf as primitive_sdf
from ._sdf import self_distances as self_distances
from ._sdf import self_penetration as self_penetration

__all__ = [
    "HandGeometry",
    "hand_geometry",
    "hand_sdf",
    "primitive_sdf",
    "self_distances",
    "self_penetration",
]
