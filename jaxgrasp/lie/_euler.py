"""Euler angles (ZYZ, roll-pitch-yaw) and axis-angle (theory.md 1.2).

Angles are stacked in the last axis, ``(*batch, 3)``, in the order of the function name:

- ``euler_zyz``: ``(a, b, c)`` with ``R = Rz(a) Ry(b) Rz(c)`` (rotations about the
  moving, i.e. intrinsic, axes; SciPy ``Rotation.from_euler("ZYZ", [a, b, c])``).
- ``rpy``: ``(roll, pitch, yaw)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (rotations
  about the fixed axes x, then y, then z; SciPy ``from_euler("xyz", [roll, pitch,
  yaw])``).

Conditioning near the singularity: for ZYZ the entries ``(R02, R12) = sin b (cos a, sin
a)`` fix ``a`` to ``eps / sin b``, which is what they need; but ``c`` from the other
small entries would spoil ``a + c``, on which the large entries depend. So the half sum
``a + c`` is read from the large block (``R00 + R11 = (1 + cos b) cos(a + c)``, ...),
or for ``b`` near pi the half difference ``a - c`` (``R11 - R00 = (1 - cos b) cos(a -
c)``), and ``c`` follows from it. The returned angles then reproduce R to a few ulps
for every ``b`` (measured: ~1e-16 in float64 at ``b = 1e-9``, where the textbook
``c = atan2(R21, -R20)`` gives 1e-9). RPY likewise.

Singularities (gimbal lock), with a dtype-keyed threshold on ``sin b`` / ``cos pitch``:
all of the rotation about the merged axis goes into the *first* stacked angle and the
*last* is set to 0:

- ZYZ, ``b = 0``: ``R = Rz(a + c)`` -> ``(a + c, 0, 0)``; ``b = pi``:
  ``R = Rz(a - c) Ry(pi)`` -> ``(a - c, pi, 0)``.
- RPY, ``pitch = +pi/2``: ``R`` depends on ``roll - yaw`` -> ``(roll - yaw, pi/2, 0)``;
  ``pitch = -pi/2``: on ``roll + yaw`` -> ``(roll + yaw, -pi/2, 0)``.

Returned ranges: ZYZ ``a, c`` in ``(-pi, pi]``, ``b`` in ``[0, pi]``; RPY roll and yaw
in ``(-pi, pi]``, pitch in ``[-pi/2, pi/2]``.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _numerics as nx
from . import _so3

_DEFAULT_AXIS = (0.0, 0.0, 1.0)


def _rot(axis: int, t):
    """Rotation about coordinate axis 0, 1 or 2: ``(*batch) -> (*batch, 3, 3)``."""
    c, s = jnp.cos(t), jnp.sin(t)
    o, i = jnp.zeros_like(t), jnp.ones_like(t)
    if axis == 0:
        rows = [[i, o, o], [o, c, -s], [o, s, c]]
    elif axis == 1:
        rows = [[c, o, s], [o, i, o], [-s, o, c]]
    else:
        rows = [[c, -s, o], [s, c, o], [o, o, i]]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _stacked(first, second, third):
    if second is None and third is None:
        angles = nx.as_float(first)
    else:
        first, second, third = nx.common_float(first, second, third)
        first, second, third = nx.broadcast_batch((first, 0), (second, 0), (third, 0))
        angles = jnp.stack([first, second, third], axis=-1)
    return angles[..., 0], angles[..., 1], angles[..., 2]


def euler_zyz_to_matrix(a, b=None, c=None):
    """``R = Rz(a) Ry(b) Rz(c)``.

    Call as ``euler_zyz_to_matrix(angles)`` with ``angles (*batch, 3) = (a, b, c)``, or
    as ``euler_zyz_to_matrix(a, b, c)`` with three ``(*batch)`` arrays.

    Returns:
      ``(*batch, 3, 3)``.
    """
    a, b, c = _stacked(a, b, c)
    return _rot(2, a) @ _rot(1, b) @ _rot(2, c)


def matrix_to_euler_zyz(R):
    """ZYZ Euler angles ``(a, b, c)`` ``(*batch, 3)`` of ``R = Rz(a) Ry(b) Rz(c)``.

    See the module docstring for ranges and the singular case (``b = 0`` or ``pi``:
    ``c = 0`` and ``a`` carries the whole rotation about z).
    """
    R = nx.as_float(R)
    m = lambda i, j: R[..., i, j]  # noqa: E731
    sb = nx.safe_norm(jnp.stack([m(0, 2), m(1, 2)], axis=-1))
    b = jnp.arctan2(sb, m(2, 2))
    # (R00 + R11, R10 - R01) = (1 + cos b) (cos, sin)(a + c),
    # (R11 - R00, -(R10 + R01)) = (1 - cos b) (cos, sin)(a - c).
    s = nx.safe_atan2(m(1, 0) - m(0, 1), m(0, 0) + m(1, 1))
    d = nx.safe_atan2(-(m(1, 0) + m(0, 1)), m(1, 1) - m(0, 0))
    a = nx.safe_atan2(m(1, 2), m(0, 2))  # sin b (cos a, sin a) = (R02, R12)
    c = _wrap(jnp.where(m(2, 2) >= 0, s - a, a - d))
    singular = sb < nx.euler_singular(R.dtype)
    a = jnp.where(singular, jnp.where(m(2, 2) >= 0, s, d), a)
    c = jnp.where(singular, 0.0, c)
    return jnp.stack([a, b, c], axis=-1)


def rpy_to_matrix(roll, pitch=None, yaw=None):
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes x, y, z).

    Call as ``rpy_to_matrix(angles)`` with ``angles (*batch, 3) = (roll, pitch, yaw)``,
    or as ``rpy_to_matrix(roll, pitch, yaw)`` with three ``(*batch)`` arrays.
    """
    r, p, y = _stacked(roll, pitch, yaw)
    return _rot(2, y) @ _rot(1, p) @ _rot(0, r)


def matrix_to_rpy(R):
    """``(roll, pitch, yaw)`` ``(*batch, 3)`` of ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    See the module docstring for ranges and the singular case (``pitch = +-pi/2``:
    ``yaw = 0`` and ``roll`` carries the whole rotation about the merged axis).
    """
    R = nx.as_float(R)
    m = lambda i, j: R[..., i, j]  # noqa: E731
    cp = nx.safe_norm(jnp.stack([m(0, 0), m(1, 0)], axis=-1))
    pitch = jnp.arctan2(-m(2, 0), cp)
    # (R02 + R11, R01 - R12) = (1 + sin p) (cos, sin)(roll - yaw),
    # (R11 - R02, -(R01 + R12)) = (1 - sin p) (cos, sin)(roll + yaw).
    d = nx.safe_atan2(m(0, 1) - m(1, 2), m(0, 2) + m(1, 1))
    s = nx.safe_atan2(-(m(0, 1) + m(1, 2)), m(1, 1) - m(0, 2))
    roll = nx.safe_atan2(m(2, 1), m(2, 2))  # cos p (sin r, cos r) = (R21, R22)
    up = -m(2, 0) >= 0
    yaw = _wrap(jnp.where(up, roll - d, s - roll))
    singular = cp < nx.euler_singular(R.dtype)
    roll = jnp.where(singular, jnp.where(up, d, s), roll)
    yaw = jnp.where(singular, 0.0, yaw)
    return jnp.stack([roll, pitch, yaw], axis=-1)


def _wrap(x):
    """Wrap an angle in ``(-3 pi, 3 pi]`` into ``(-pi, pi]``."""
    return jnp.where(
        x > jnp.pi, x - 2 * jnp.pi, jnp.where(x <= -jnp.pi, x + 2 * jnp.pi, x)
    )


def axis_angle_to_matrix(axis, angle):
    """Rotation by ``angle`` about ``axis`` (normalised here; a zero axis gives I).

    Args:
      axis: ``(*batch, 3)``.
      angle: ``(*batch)``; leading axes broadcast.

    Returns:
      ``(*batch, 3, 3)``.
    """
    axis, angle = nx.common_float(axis, angle)
    axis, angle = nx.broadcast_batch((axis, 1), (angle, 0))
    n = nx.safe_normalize(axis, (0.0, 0.0, 0.0))
    return _so3.so3_exp(n * angle[..., None])


def matrix_to_axis_angle(R):
    """``(axis, angle)`` of R: unit ``axis (*batch, 3)``, ``angle (*batch)`` in [0, pi].

    At angle 0 the axis is defined as ``(0, 0, 1)``; at angle pi it is one of the two
    opposite valid axes (see ``so3_log``).
    """
    w = _so3.so3_log(R)
    return nx.safe_normalize(w, _DEFAULT_AXIS), nx.safe_norm(w)
