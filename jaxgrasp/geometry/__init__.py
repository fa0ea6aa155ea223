"""Objects to grasp: loading, validation, signed distances, samples, physics pieces.

The ``geometry`` floor imports nothing of jaxgrasp but ``jaxgrasp.lie``, and never MuJoCo;
trimesh is imported lazily inside the loaders, so ``import jaxgrasp`` stays light.

* ``load_object(spec, ...)`` -> ``ObjectModel`` (a pytree; pass it into ``jax.jit``).
* ``object_sdf`` / ``object_sdf_and_normal``: differentiable JAX queries, analytic for
  primitives, tricubic Catmull-Rom interpolation of an exact SDF grid for meshes.
* ``sample_surface``, ``object_mesh``, ``export_mesh``, ``convex_pieces``,
  ``simplify_hull``: NumPy side.
* ``builtin_objects()``: objects that need no file (primitives, a bottle, a mug).

Frames, grid layout, interpolation and the tie rules at kinks are documented in
``_object``, ``_grid`` and ``_primitives``.

Mesh SDF accuracy (grid vs trimesh's exact ``signed_distance`` at 1500 random points
within 1 cm of the surface; trimesh itself is off by up to 3e-5 m inside, where the
grid samples equal brute force):

======================  =====  =======  =========  =========  ==========
mesh                    R      h (mm)   mean (mm)  p99 (mm)   max (mm)
======================  =====  =======  =========  =========  ==========
ycb_006_mustard_bottle  64     3.89     0.036      0.35       0.90
pb_duck                 64     1.74     0.019      0.16       0.38
pb_mug                  64     2.47     0.053      0.38       0.78
ycb_005_tomato_soup_can 64     2.07     0.041      0.32       0.68
pb_torus                64     2.44     0.028      0.19       0.26
pb_toy_prism            64     2.40     0.014      0.21       0.58
ycb_006_mustard_bottle  32     8.50     0.16       1.2        2.2
pb_duck                 32     3.81     0.069      0.70       1.7
======================  =====  =======  =========  =========  ==========

So: mean error ~0.02 h, worst ~0.4 h (at creases and thin parts). Features thinner than
about two cells (the built-in mug's 4 mm wall at 64^3 has h = 2 mm) are resolved
coarsely: raise ``sdf_resolution`` for such objects. Grid build (once, then cached):
ycb_006_mustard_bottle (16k faces) at 64^3 takes ~15 s on 2 shared cores (trimesh's
``signed_distance`` would take ~25 min), the built-in bottle 1 s, the mug 9 s.
"""

from ._mesh import ObjectError as ObjectError
from ._object import ObjectModel as ObjectModel
from ._object import builtin_objects as builtin_objects
from ._object import default_cache_dir as default_cache_dir
from ._object import load_object as load_object
from ._query import collision_object as collision_object
from ._query import convex_pieces as convex_pieces
from ._query import simplify_hull as simplify_hull
from ._query import export_mesh as export_mesh
from ._query import object_mesh as object_mesh
from ._query import object_sdf as object_sdf
from ._query import object_sdf_and_normal as object_sdf_and_normal
from ._query import sample_surface as sample_surface

__all__ = [
    "ObjectError",
    "ObjectModel",
    "builtin_objects",
    "collision_object",
    "convex_pieces",
    "simplify_hull",
    "default_cache_dir",
    "export_mesh",
    "load_object",
    "object_mesh",
    "object_sdf",
    "object_sdf_and_normal",
    "sample_surface",
]
