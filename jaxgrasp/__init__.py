"""jaxgrasp: batched, differentiable dexterous grasp synthesis in JAX.

The public API is re-exported here from small private-by-convention modules. Importing
jaxgrasp imports JAX and NumPy only: MuJoCo, MJX and trimesh load lazily where used.
"""

import os as _os
from importlib import metadata as _metadata


def _default_xla_flags() -> None:
    """Turn off XLA:CPU's YNNPACK fusions unless the user chose otherwise.

    jaxlib 0.10.2's YNN fusion (slinky) is known to hang or crash on broadcast-multiply-
    reduce graphs (jax-ml/jax#39257); here it also hung the MJX validation test
    intermittently, and disabling it made the synthesis energy gradient 1.8x and the
    kinematics ~1.5x faster. Takes effect if set before JAX creates its CPU backend
    (importing jaxgrasp before the first JAX computation); set JAXGRASP_KEEP_XLA_FLAGS=1
    to leave XLA_FLAGS alone.
    """
    if _os.environ.get("JAXGRASP_KEEP_XLA_FLAGS"):
        return
    flags = _os.environ.get("XLA_FLAGS", "")
    if "ynn_fusion_type" not in flags:
        _os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_experimental_ynn_fusion_type=").strip()


_default_xla_flags()

try:
    __version__ = _metadata.version("jaxgrasp")
except _metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+local"

from . import lie as lie
from ._cache import enable_compilation_cache as enable_compilation_cache

# --- hands and kinematics (hand.py, kinematics.py, ik.py, dh.py) ---
from .hand import HandModel as HandModel
from .hand import load_hand as load_hand
from .hand import builtin_hands as builtin_hands
from .kinematics import forward_kinematics as forward_kinematics
from .kinematics import point_jacobian as point_jacobian
from .kinematics import spatial_jacobian as spatial_jacobian
from .kinematics import body_jacobian as body_jacobian
from .kinematics import joint_torques as joint_torques
from .kinematics import site_poses as site_poses
from .kinematics import contact_jacobians as contact_jacobians
from .kinematics import fk_and_jacobians as fk_and_jacobians
from .kinematics import fk_and_jacobians_batch_minor as fk_and_jacobians_batch_minor
from .ik import IKResult as IKResult
from .ik import solve_ik as solve_ik
from .dh import dh_forward as dh_forward
from .dh import hand_from_dh as hand_from_dh

# --- grasp theory (contact.py, grasp.py, analysis.py) ---
from .contact import CONTACT_MODELS as CONTACT_MODELS
from .contact import contact_dim as contact_dim
from .contact import wrench_basis as wrench_basis
from .contact import contact_frames as contact_frames
from .contact import in_friction_cone as in_friction_cone
from .contact import friction_lmi as friction_lmi
from .contact import friction_cone_eigenvalues as friction_cone_eigenvalues
from .contact import linearized_cone as linearized_cone
from .grasp import grasp_matrix as grasp_matrix
from .grasp import grasp_matrix_from_frames as grasp_matrix_from_frames
from .grasp import contact_forces_to_wrench as contact_forces_to_wrench
from .grasp import hand_jacobian as hand_jacobian
from .grasp import hand_jacobian_from_point_jacobians as hand_jacobian_from_point_jacobians
from . import analysis as analysis
from .analysis import is_force_closure as is_force_closure
from .analysis import internal_force_margin as internal_force_margin
from .analysis import is_form_closure as is_form_closure
from .analysis import ferrari_canny as ferrari_canny

# --- smooth force-closure metric (metrics.py) ---
from .metrics import force_closure_metric as force_closure_metric
from .metrics import smooth_internal_margin as smooth_internal_margin
from .metrics import onto_quality as onto_quality
from .metrics import dexgraspnet_fc_energy as dexgraspnet_fc_energy

# --- heavier subpackages, imported on first use (MuJoCo, trimesh load lazily) ---
_LAZY = ("geometry", "collision", "energy", "synthesis", "io", "validate", "viz", "cli", "ik", "dh")


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'jaxgrasp' has no attribute {name!r}")
