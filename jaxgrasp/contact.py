"""Contact models, contact frames and friction cones (theory.md section 2.1.1, 2.2.4).

Conventions (theory.md, binding): a wrench is ``F = (f, tau)``, force first; the contact
frame ``C_i`` has its origin at the contact point and its z axis along the *inward*
surface normal (pointing into the object), x/y tangent.

A contact model is a name (a static Python string):

============== === ==========================================================
model           m   friction set ``FC_ci`` (contact-frame coordinates)
============== === ==========================================================
frictionless    1   ``f_z >= 0``
point_friction  3   ``sqrt(f_x^2 + f_y^2) <= mu f_z`` (Coulomb)
soft_finger     4   Coulomb on ``(f_x, f_y, f_z)`` and ``|tau_z| <= gamma f_z``
============== === ==========================================================

The contact force coordinates are ``f = (f_z,)``, ``(f_x, f_y, f_z)`` and
``(f_x, f_y, f_z, tau_z)``; ``wrench_basis(model) @ f`` is the contact wrench in ``C_i``.

Everything here is JAX, batched over leading axes, differentiable and NaN-free.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

__all__ = [
    "CONTACT_MODELS",
    "contact_dim",
    "wrench_basis",
    "contact_frames",
    "in_friction_cone",
    "friction_lmi",
    "friction_cone_eigenvalues",
    "linearized_cone",
]

#: Contact model name -> number of force coordinates m.
CONTACT_MODELS: dict[str, int] = {
    "frictionless": 1,
    "point_friction": 3,
    "soft_finger": 4,
}


def contact_dim(model: str) -> int:
    """Number of contact force coordinates ``m`` of a contact model (1, 3 or 4)."""
    try:
        return CONTACT_MODELS[model]
    except KeyError:
        raise ValueError(
            f"unknown contact model {model!r}; expected one of {sorted(CONTACT_MODELS)}"
        ) from None


def wrench_basis(model: str, dtype=None) -> jnp.ndarray:
    """Wrench basis ``B_ci`` (6, m) in contact-frame coordinates, wrench order (f, tau).

    frictionless: ``e_3`` (normal force); point_friction: ``[[I_3], [0]]``;
    soft_finger: ``[[I_3, 0], [0, e_3]]`` (adds the torsion about the normal).
    """
    m = contact_dim(model)
    B = np.zeros((6, m))
    if model == "frictionless":
        B[2, 0] = 1.0
    else:
        B[:3, :3] = np.eye(3)
        if model == "soft_finger":
            B[5, 3] = 1.0
    return jnp.asarray(B, dtype=dtype)


# --------------------------------------------------------------------------------------
# Contact frames
# --------------------------------------------------------------------------------------
#
# A tangent frame that is a smooth function of the normal over the whole sphere does not
# exist (hairy-ball theorem), so any construction has a singular direction. We use the
# branch-free construction of Frisvad (2012, "Building an orthonormal basis from a 3D unit
# vector without normalization"): for a unit n with n_z != -1,
#     a = 1 / (1 + n_z),
#     x = (1 - a n_x^2, -a n_x n_y, -n_x),   y = (-a n_x n_y, 1 - a n_y^2, -n_y),
# which is analytic everywhere except at n = -e_z. Two refinements:
#   * Frisvad loses accuracy near the pole because 1 + n_z cancels. For n_z < 0 we use the
#     algebraically identical a = (1 - n_z) / (n_x^2 + n_y^2), which keeps full relative
#     precision (Duff et al. 2017 instead switch on sign(n_z), which makes the frame jump
#     across the whole plane n_z = 0; rejected for that reason).
#   * The singular direction would be -e_z in the frame the normals are given in, which
#     is the inward normal of every contact on the top face of an axis-aligned object.
#     We therefore rotate the normals by a fixed generic rotation first, so that the
#     singular (pole) direction is the unusual unit vector ``FRAME_POLE`` below.
# At the pole itself (within a disc of radius eps of it) we return the limit of the
# construction along one fixed approach, so the frames stay finite and orthonormal.

_POLE_UNNORMALIZED = np.array([-3.0, -5.0, -8.0])


def _rotation_taking(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix R (NumPy, float64) with R a = b for unit a, b (a != -b)."""
    v = np.cross(a, b)
    c = float(a @ b)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


#: The inward normal direction at which ``contact_frames`` is singular (a generic unit
#: vector, chosen so that no axis-aligned or symmetric normal comes near it).
FRAME_POLE: np.ndarray = _POLE_UNNORMALIZED / np.linalg.norm(_POLE_UNNORMALIZED)
# _Q_POLE maps FRAME_POLE to -e_z; tangents are built for Q n and rotated back by Q^T.
_Q_POLE: np.ndarray = _rotation_taking(FRAME_POLE, np.array([0.0, 0.0, -1.0]))

#: Zero-length normals (|n| <= eps of the dtype) are replaced by this axis.
FALLBACK_NORMAL: np.ndarray = np.array([0.0, 0.0, 1.0])


def _eps(dtype) -> float:
    return float(jnp.finfo(dtype).eps)


def _float_dtype(*xs):
    dtype = jnp.result_type(*xs)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return dtype


def _safe_normalize(v: jnp.ndarray, fallback: np.ndarray) -> jnp.ndarray:
    """v / |v| along the last axis; ``fallback`` where |v| <= eps (double-where safe)."""
    eps = _eps(v.dtype)
    sq = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = sq > eps * eps
    safe_sq = jnp.where(ok, sq, 1.0)
    unit = v / jnp.sqrt(safe_sq)
    return jnp.where(
        ok, unit, jnp.broadcast_to(jnp.asarray(fallback, v.dtype), v.shape)
    )


def _frisvad_tangents(n: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Tangents (x, y) of the unit vector n with singular direction -e_z (see above)."""
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    eps = _eps(n.dtype)
    rho2 = nx * nx + ny * ny
    upper = nz >= 0.0
    pole = jnp.logical_and(jnp.logical_not(upper), rho2 <= eps * eps)
    den_upper = jnp.where(upper, 1.0 + nz, 1.0)
    den_lower = jnp.where(jnp.logical_or(upper, pole), 1.0, rho2)
    a = jnp.where(upper, 1.0 / den_upper, (1.0 - nz) / den_lower)
    x = jnp.stack([1.0 - a * nx * nx, -a * nx * ny, -nx], axis=-1)
    y = jnp.stack([-a * nx * ny, 1.0 - a * ny * ny, -ny], axis=-1)
    # Limit of the construction at the pole approached along n_y = 0 (x -> -e_x).
    x_pole = jnp.broadcast_to(jnp.asarray([-1.0, 0.0, 0.0], n.dtype), n.shape)
    y_pole = jnp.broadcast_to(jnp.asarray([0.0, 1.0, 0.0], n.dtype), n.shape)
    x = jnp.where(pole[..., None], x_pole, x)
    y = jnp.where(pole[..., None], y_pole, y)
    return x, y


def contact_rotations(normals: jnp.ndarray) -> jnp.ndarray:
    """Rotations ``R_obj_contact`` (..., 3, 3) whose columns are (x, y, z) of each frame.

    See :func:`contact_frames`; this is its rotation part (points are not needed).
    """
    normals = jnp.asarray(normals)
    dtype = _float_dtype(normals)
    normals = normals.astype(dtype)
    z = _safe_normalize(normals, FALLBACK_NORMAL)
    Q = jnp.asarray(_Q_POLE, dtype)
    # Rotate into the frame where the pole is -e_z: n' = Q n (row-vector form n Q^T).
    zq = jnp.einsum("ij,...j->...i", Q, z)
    xq, yq = _frisvad_tangents(zq)
    x = jnp.einsum("ji,...j->...i", Q, xq)  # Q^T x'
    y = jnp.einsum("ji,...j->...i", Q, yq)
    return jnp.stack([x, y, z], axis=-1)


def contact_frames(points: jnp.ndarray, normals: jnp.ndarray) -> jnp.ndarray:
    """Contact frames ``T_obj_contact`` (..., K, 4, 4) from points and inward normals.

    The z axis is the normalized normal (normals point INTO the object, theory.md); the
    tangents x, y complete a right-handed orthonormal frame by a deterministic
    construction that is analytic in the normal everywhere except at the single
    direction ``FRAME_POLE`` (a generic unit vector; no continuous choice over the whole
    sphere exists). At the pole the frame is the limit along one fixed approach.

    Degenerate input: a normal of length <= eps (dtype machine epsilon) is replaced by
    ``FALLBACK_NORMAL`` (+z); the result and its gradients stay finite (the gradient with
    respect to such a normal is zero).

    Args:
      points: (..., K, 3) contact points (any leading batch axes; K may be absent).
      normals: (..., K, 3) inward normals, need not be unit length.

    Returns:
      (..., K, 4, 4) homogeneous transforms mapping contact-frame coordinates to object
      (or whatever frame points/normals are given in) coordinates.
    """
    points = jnp.asarray(points)
    normals = jnp.asarray(normals)
    dtype = _float_dtype(points, normals)
    shape = jnp.broadcast_shapes(points.shape, normals.shape)
    points = jnp.broadcast_to(points.astype(dtype), shape)
    normals = jnp.broadcast_to(normals.astype(dtype), shape)
    R = contact_rotations(normals)
    top = jnp.concatenate([R, points[..., :, None]], axis=-1)  # (..., 3, 4)
    bottom = jnp.broadcast_to(
        jnp.asarray([0.0, 0.0, 0.0, 1.0], dtype), shape[:-1] + (1, 4)
    )
    return jnp.concatenate([top, bottom], axis=-2)


# --------------------------------------------------------------------------------------
# Friction sets
# --------------------------------------------------------------------------------------


def _coefficient(c, shape, dtype, name: str) -> jnp.ndarray:
    if c is None:
        raise ValueError(f"{name} is required for this contact model")
    return jnp.broadcast_to(jnp.asarray(c, dtype), shape)


def _check_force(f: jnp.ndarray, model: str) -> jnp.ndarray:
    m = contact_dim(model)
    f = jnp.asarray(f)
    if f.shape[-1:] != (m,):
        raise ValueError(f"{model} forces need a last axis of size {m}, got {f.shape}")
    return f.astype(_float_dtype(f))


def in_friction_cone(f, mu, model: str, gamma=None) -> jnp.ndarray:
    """Whether contact forces lie in the (exact, closed) friction set ``FC_ci``.

    Args:
      f: (..., m) contact-frame force coordinates of ``model``.
      mu: Coulomb coefficient, scalar or broadcastable to ``f[..., 0]`` (ignored for
        frictionless).
      model: contact model name.
      gamma: torsional coefficient for soft_finger (``|tau_z| <= gamma f_z``).

    Returns:
      bool (...). The boundary counts as inside (no tolerance).
    """
    f = _check_force(f, model)
    batch = f.shape[:-1]
    if model == "frictionless":
        return f[..., 0] >= 0.0
    mu = _coefficient(mu, batch, f.dtype, "mu")
    fz = f[..., 2]
    ft2 = f[..., 0] ** 2 + f[..., 1] ** 2
    ok = jnp.logical_and(fz >= 0.0, ft2 <= (mu * fz) ** 2)
    if model == "soft_finger":
        gamma = _coefficient(gamma, batch, f.dtype, "gamma")
        ok = jnp.logical_and(ok, jnp.abs(f[..., 3]) <= gamma * fz)
    return ok


def friction_lmi(f, mu, model: str, gamma=None) -> jnp.ndarray:
    """The per-contact LMI block ``P_i(f)`` of theory.md section 2.2.4.

    ``P_i(f)`` is affine in f, and ``P_i(f) >= 0`` (PSD) exactly on ``FC_ci``, ``> 0``
    exactly on its interior:

    - frictionless: ``[[f_z]]`` (1 x 1);
    - point_friction: ``[[mu f_z + f_x, f_y], [f_y, mu f_z - f_x]]`` (2 x 2), eigenvalues
      ``mu f_z +- |f_t|``;
    - soft_finger: block-diag of the 2 x 2 block and ``diag(gamma f_z + tau_z,
      gamma f_z - tau_z)`` (4 x 4).

    Stacking the blocks of all contacts block-diagonally gives ``P(f)``; its
    ``log det`` is the sum of the blocks' (see :func:`friction_cone_eigenvalues`).

    Args:
      f: (..., m) contact force coordinates; mu, gamma as in :func:`in_friction_cone`.

    Returns:
      (..., b, b) with b = 1, 2, 4.
    """
    f = _check_force(f, model)
    batch = f.shape[:-1]
    if model == "frictionless":
        return f[..., None]
    mu = _coefficient(mu, batch, f.dtype, "mu")
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    a = mu * fz
    block = jnp.stack(
        [jnp.stack([a + fx, fy], axis=-1), jnp.stack([fy, a - fx], axis=-1)], axis=-2
    )
    if model == "point_friction":
        return block
    gamma = _coefficient(gamma, batch, f.dtype, "gamma")
    tz = f[..., 3]
    zero = jnp.zeros_like(fz)
    g = gamma * fz
    rows = [
        [block[..., 0, 0], block[..., 0, 1], zero, zero],
        [block[..., 1, 0], block[..., 1, 1], zero, zero],
        [zero, zero, g + tz, zero],
        [zero, zero, zero, g - tz],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def friction_cone_eigenvalues(f, mu, model: str, gamma=None) -> jnp.ndarray:
    """Closed-form eigenvalues of :func:`friction_lmi` (..., b), ascending per block.

    point_friction: ``(mu f_z - |f_t|, mu f_z + |f_t|)``; soft_finger appends
    ``(gamma f_z - |tau_z|, gamma f_z + |tau_z|)``; frictionless: ``(f_z,)``. ``|f_t|``
    uses a safe norm, so values and gradients are finite at ``f_t = 0`` (where the
    eigenvalues are not differentiable; the gradient of the safe norm is taken as 0
    there). For a smooth log-barrier prefer the product form
    ``log det = log(mu^2 f_z^2 - |f_t|^2) (+ log(gamma^2 f_z^2 - tau_z^2))``.
    """
    f = _check_force(f, model)
    batch = f.shape[:-1]
    if model == "frictionless":
        return f
    mu = _coefficient(mu, batch, f.dtype, "mu")
    ft2 = f[..., 0] ** 2 + f[..., 1] ** 2
    nz = ft2 > 0.0
    ft = jnp.where(nz, jnp.sqrt(jnp.where(nz, ft2, 1.0)), 0.0)
    a = mu * f[..., 2]
    eig = [a - ft, a + ft]
    if model == "soft_finger":
        gamma = _coefficient(gamma, batch, f.dtype, "gamma")
        g = gamma * f[..., 2]
        tz = jnp.abs(f[..., 3])
        eig += [g - tz, g + tz]
    return jnp.stack(eig, axis=-1)


def linearized_cone(mu, num_edges: int, model: str, gamma=None) -> jnp.ndarray:
    """Edge generators of the friction pyramid, for LP-based tools (m, k).

    The pyramid is *inscribed* in the true cone (edges on the cone surface), so anything
    the pyramid certifies holds for the true cone (conservative). Each edge has unit
    normal force, so a nonnegative combination of edges with weights summing to 1 has
    ``f_z = 1``:

    - frictionless: ``[[1]]`` (k = 1);
    - point_friction: ``(mu cos t_j, mu sin t_j, 1)``, ``t_j = 2 pi j / num_edges``
      (k = num_edges);
    - soft_finger: ``(mu cos t_j, mu sin t_j, 1, s gamma)`` for s = +1, -1
      (k = 2 num_edges; the product of the pyramid and the torsion interval).

    Args:
      mu: scalar (or (...) batched) friction coefficient.
      num_edges: number of pyramid edges (>= 3 for a pointed pyramid), static.
      model: contact model name.
      gamma: torsion coefficient, required for soft_finger.

    Returns:
      (..., m, k).
    """
    m = contact_dim(model)
    mu = jnp.asarray(mu)
    dtype = _float_dtype(mu)
    mu = mu.astype(dtype)
    batch = mu.shape
    if model == "frictionless":
        return jnp.ones(batch + (1, 1), dtype)
    if num_edges < 3:
        raise ValueError(f"num_edges must be >= 3, got {num_edges}")
    t = 2.0 * math.pi * np.arange(num_edges) / num_edges
    cs = jnp.asarray(np.stack([np.cos(t), np.sin(t)]), dtype)  # (2, k)
    tang = mu[..., None, None] * jnp.broadcast_to(cs, batch + cs.shape)  # (..., 2, k)
    ones = jnp.ones(batch + (1, num_edges), dtype)
    edges = jnp.concatenate([tang, ones], axis=-2)  # (..., 3, k)
    if model == "point_friction":
        return edges
    gamma = _coefficient(gamma, batch, dtype, "gamma")
    tz = gamma[..., None, None] * jnp.ones(batch + (1, num_edges), dtype)
    plus = jnp.concatenate([edges, tz], axis=-2)
    minus = jnp.concatenate([edges, -tz], axis=-2)
    out = jnp.concatenate([plus, minus], axis=-1)
    assert out.shape == batch + (m, 2 * num_edges)
    return out
