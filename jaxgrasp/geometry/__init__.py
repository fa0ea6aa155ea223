"""Objects to grasp: loading, validation, signed distances, samples, physics pieces.

The ``geometry`` floor imports nothing of jaxgrasp but ``jaxgrasp.lie``, and never MuJoCo;
trimesh is imported lazily inside the loaders, so ``import jaxgrasp`` stays light.

* ``load_object(spec, ...)`` -> ``ObjectModel`` (a pytree; pass it into ``jax.jit``).
* ``object_sdf`` / ``object_sdf_and_normal``: differentiable JAX queries, analytic for
  primitives, tricubic Catmull-Rom interpolation of an exact SDF grid for meshes.
* ``sample_surface``, ``object_mesh``, ``export_mesh``, ``convex_pieces``: NumPy side.
* ``builtin_objects()``: objects that need no file (primitives, a bottle, a mug).

Frames, grid layout, interpolation and the tie rules at kinks are documented in
``_object``, ``_grid`` and ``_primitives``.
"""

from ._mesh import ObjectError as ObjectError
from ._object import ObjectModel as ObjectModel
from ._object import builtin_objects as builtin_objects
from ._object import default_cache_dir as default_cache_dir
from ._object import load_object as load_object
from ._query import convex_pieces as convex_pieces
from ._query import export_mesh as export_mesh
from ._query import object_mesh as object_mesh
from ._query import object_sdf as object_sdf
from ._query import object_sdf_and_normal as object_sdf_and_normal
from ._query import sample_surface as sample_surface

__all__ = [
    "ObjectError",
    "ObjectModel",
    "builtin_objects",
    "convex_pieces",
    "default_cache_dir",
    "export_mesh",
    "load_object",
    "object_mesh",
    "object_sdf",
    "object_sdf_and_normal",
    "sample_surface",
]
