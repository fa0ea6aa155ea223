"""SO(3)/SE(3) toolkit (theory.md section 1): rotations, quaternions, Euler angles,
twists, screws, adjoints, velocities and wrenches, as pure batched ``jax.numpy``
functions.

Conventions (theory.md, binding): twist ``(v, w)`` and wrench ``(f, tau)`` linear part
first; quaternions ``(w, x, y, z)``; ``Ad_T = [[R, hat(p) R], [0, R]]``; transforms are
4x4 homogeneous matrices ``(*batch, 4, 4)``. Every function takes leading batch axes
(broadcast numpy-style between arguments), keeps the float dtype of its inputs, works
under ``jit``/``vmap`` and has finite derivatives wherever the map it computes is
differentiable (one-sided derivatives are documented where it is not, e.g. logs at
angle pi).
"""

from ._euler import axis_angle_to_matrix as axis_angle_to_matrix
from ._euler import euler_zyz_to_matrix as euler_zyz_to_matrix
from ._euler import matrix_to_axis_angle as matrix_to_axis_angle
from ._euler import matrix_to_euler_zyz as matrix_to_euler_zyz
from ._euler import matrix_to_rpy as matrix_to_rpy
from ._euler import rpy_to_matrix as rpy_to_matrix
from ._numerics import safe_norm as safe_norm
from ._quaternion import quat_canonical as quat_canonical
from ._quaternion import quat_conjugate as quat_conjugate
from ._quaternion import quat_exp as quat_exp
from ._quaternion import quat_from_matrix as quat_from_matrix
from ._quaternion import quat_inverse as quat_inverse
from ._quaternion import quat_log as quat_log
from ._quaternion import quat_mul as quat_mul
from ._quaternion import quat_normalize as quat_normalize
from ._quaternion import quat_slerp as quat_slerp
from ._quaternion import quat_to_matrix as quat_to_matrix
from ._screw import Screw as Screw
from ._screw import screw_to_twist as screw_to_twist
from ._screw import twist_to_screw as twist_to_screw
from ._se3 import adjoint as adjoint
from ._se3 import adjoint_inverse as adjoint_inverse
from ._se3 import body_velocity as body_velocity
from ._se3 import compose_body_velocity as compose_body_velocity
from ._se3 import compose_spatial_velocity as compose_spatial_velocity
from ._se3 import hat6 as hat6
from ._se3 import make_transform as make_transform
from ._se3 import prismatic_twist as prismatic_twist
from ._se3 import revolute_twist as revolute_twist
from ._se3 import se3_apply as se3_apply
from ._se3 import se3_compose as se3_compose
from ._se3 import se3_exp as se3_exp
from ._se3 import se3_inverse as se3_inverse
from ._se3 import se3_log as se3_log
from ._se3 import spatial_velocity as spatial_velocity
from ._se3 import vee6 as vee6
from ._so3 import hat as hat
from ._so3 import rodrigues as rodrigues
from ._so3 import so3_apply as so3_apply
from ._so3 import so3_compose as so3_compose
from ._so3 import so3_exp as so3_exp
from ._so3 import so3_inverse as so3_inverse
from ._so3 import so3_left_jacobian as so3_left_jacobian
from ._so3 import so3_left_jacobian_inverse as so3_left_jacobian_inverse
from ._so3 import so3_log as so3_log
from ._so3 import vee as vee
from ._wrench import power as power
from ._wrench import reciprocal_complement as reciprocal_complement
from ._wrench import wrench_transform as wrench_transform

__all__ = [
    "Screw",
    "adjoint",
    "adjoint_inverse",
    "axis_angle_to_matrix",
    "body_velocity",
    "compose_body_velocity",
    "compose_spatial_velocity",
    "euler_zyz_to_matrix",
    "hat",
    "hat6",
    "make_transform",
    "matrix_to_axis_angle",
    "matrix_to_euler_zyz",
    "matrix_to_rpy",
    "power",
    "prismatic_twist",
    "quat_canonical",
    "quat_conjugate",
    "quat_exp",
    "quat_from_matrix",
    "quat_inverse",
    "quat_log",
    "quat_mul",
    "quat_normalize",
    "quat_slerp",
    "quat_to_matrix",
    "reciprocal_complement",
    "revolute_twist",
    "rodrigues",
    "rpy_to_matrix",
    "safe_norm",
    "screw_to_twist",
    "se3_apply",
    "se3_compose",
    "se3_exp",
    "se3_inverse",
    "se3_log",
    "so3_apply",
    "so3_compose",
    "so3_exp",
    "so3_inverse",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "so3_log",
    "spatial_velocity",
    "twist_to_screw",
    "vee",
    "vee6",
]
