"""Screws (Chasles): axis, pitch, magnitude <-> twists (theory.md 1.4, MLS 2.3).

A twist ``xi = (v, w)`` here is the full exponential coordinate of a motion (magnitude
included, theta = 1), so ``exp(hat6(xi))`` is the motion and its screw has magnitude
``|w|`` (rotations) or ``|v|`` (pure translations).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from . import _numerics as nx

_DEFAULT_DIRECTION = (0.0, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Screw:
    """A screw motion; a pytree of arrays with common batch shape ``batch``.

    Attributes:
      point: ``(*batch, 3)`` a point on the axis (for rotations the one closest to the
        origin, ``w x v / |w|^2``; for pure translations the origin).
      direction: ``(*batch, 3)`` unit direction of the axis.
      pitch: ``(*batch)`` translation per radian, ``h = w.v / |w|^2``; ``inf`` for a
      pure
        translation (``w = 0``), including the zero twist.
      magnitude: ``(*batch)`` rotation angle ``|w|``, or the translation distance
      ``|v|``
        when the pitch is infinite.
    """

    point: jax.Array
    direction: jax.Array
    pitch: jax.Array
    magnitude: jax.Array


jax.tree_util.register_dataclass(
    Screw,
    data_fields=["point", "direction", "pitch", "magnitude"],
    meta_fields=[],
)


def twist_to_screw(xi) -> Screw:
    """Screw of a twist ``xi = (v, w)`` ``(*batch, 6)`` (theory.md 1.4).

    ``w != 0``: axis through ``w x v / |w|^2`` along ``w / |w|``, pitch ``w.v / |w|^2``,
    magnitude ``|w|``. ``w = 0`` (pure translation): axis along ``v / |v|`` through the
    origin, pitch ``inf``, magnitude ``|v|``; for the zero twist the direction is
    ``(0, 0, 1)`` and the magnitude 0. The switch is exact (``|w|^2`` compared with the
    dtype's smallest normal number): a tiny but nonzero ``w`` is a rotation with a far
    axis and a large pitch, which is what the twist means. Derivatives are finite
    everywhere (zero for the constant ``inf`` pitch).
    """
    xi = nx.as_float(xi)
    v, w = xi[..., :3], xi[..., 3:]
    w2 = nx.sq_norm(w)
    rot = w2 > jnp.finfo(xi.dtype).tiny
    w2s = jnp.where(rot, w2, 1.0)
    point_rot = jnp.cross(w, v) / w2s[..., None]
    pitch_rot = jnp.sum(w * v, axis=-1) / w2s
    dir_rot = w / jnp.sqrt(w2s)[..., None]
    mag_rot = jnp.sqrt(w2s)
    dir_tr = nx.safe_normalize(v, _DEFAULT_DIRECTION)
    mag_tr = nx.safe_norm(v)
    return Screw(
        point=jnp.where(rot[..., None], point_rot, 0.0),
        direction=jnp.where(rot[..., None], dir_rot, dir_tr),
        pitch=jnp.where(rot, pitch_rot, jnp.inf),
        magnitude=jnp.where(rot, mag_rot, mag_tr),
    )


def screw_to_twist(screw: Screw):
    """Twist ``M (-w x q + h w, w)`` of a screw (``w`` the unit direction, ``q`` the
    point); ``M (w, 0)`` when the pitch is infinite. The direction is normalised first.

    Returns:
      ``(*batch, 6)``; the leading axes of the four fields broadcast.
    """
    q, d, h, m = nx.common_float(
        screw.point, screw.direction, screw.pitch, screw.magnitude
    )
    q, d, h, m = nx.broadcast_batch((q, 1), (d, 1), (h, 0), (m, 0))
    d = nx.safe_normalize(d, _DEFAULT_DIRECTION)
    translation = jnp.isinf(h)
    h_safe = jnp.where(translation, 0.0, h)
    v_rot = -jnp.cross(d, q) + h_safe[..., None] * d
    xi_rot = jnp.concatenate([v_rot, d], axis=-1)
    xi_tr = jnp.concatenate([d, jnp.zeros_like(d)], axis=-1)
    return m[..., None] * jnp.where(translation[..., None], xi_tr, xi_rot)
