"""jaxgrasp: batched, differentiable dexterous grasp synthesis in JAX.

The public API is re-exported here from small private-by-convention modules. Importing
jaxgrasp imports JAX and NumPy only: MuJoCo, MJX and trimesh load lazily where used.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("jaxgrasp")
except _metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+local"

from . import lie as lie

# --- hands and kinematics (hand.py, kinematics.py, ik.py, dh.py) ---
from .hand import HandModel as HandModel
from .hand import load_hand as load_hand
from .hand import builtin_hands as builtin_hands
from .kinematics import forward_kinematics as forward_kinematics
from .kinematics import point_jacobian as point_jacobian
from .kinematics import spatial_jacobian as spatial_jacobian
from .kinematics import body_jacobian as body_jacobian
from .kinematics import joint_torques as joint_torques

# --- grasp theory (contact.py, grasp.py, analysis.py) ---

# --- smooth force-closure metric (metrics.py) ---
