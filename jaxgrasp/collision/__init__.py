"""Hand collision geometry: primitives from the MJCF, signed distances, self-collision,
surface samples and contact candidates (issue 4, "Hand geometry").

MuJoCo is imported lazily, only by the extraction (`hand_geometry`, `contact_candidates`
need a compiled MJCF); the SDFs are pure JAX.
"""

from ._candidates import ContactCandidates as ContactCandidates
from ._candidates import contact_candidates as contact_candidates
from ._candidates import (
    contact_candidates_from_arrays as contact_candidates_from_arrays,
)
from ._candidates import load_contact_candidates as load_contact_candidates
from ._candidates import save_contact_candidates as save_contact_candidates
from ._geometry import HandGeometry as HandGeometry
from ._geometry import hand_geometry as hand_geometry
from ._samples import CoreSamples as CoreSamples
from ._samples import SurfaceSamples as SurfaceSamples
from ._samples import hand_core_points as hand_core_points
from ._samples import hand_surface_points as hand_surface_points
from ._samples import samples_world as candidates_world
from ._samples import samples_world as samples_world
from ._sdf import hand_sdf as hand_sdf
from ._sdf import primitive_sdf as primitive_sdf
from ._sdf import self_distances as self_distances
from ._sdf import self_penetration as self_penetration

__all__ = [
    "ContactCandidates",
    "HandGeometry",
    "CoreSamples",
    "SurfaceSamples",
    "candidates_world",
    "contact_candidates",
    "contact_candidates_from_arrays",
    "hand_core_points",
    "hand_surface_points",
    "load_contact_candidates",
    "samples_world",
    "save_contact_candidates",
    "hand_geometry",
    "hand_sdf",
    "primitive_sdf",
    "self_distances",
    "self_penetration",
]
