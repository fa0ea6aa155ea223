"""The grasp energy: force closure + contact distance + penetration + limits.

One candidate grasp is a wrist pose ``T_world_root`` (the pose of the hand MJCF's world
frame; the object sits at the world origin in its own frame), a joint vector ``q`` and a
choice of K contact candidates (points with outward normals on the finger links). Its
energy is the weighted sum of

* ``fc``: ``-force_closure_metric`` of the chosen contacts, with the object's inward
  normals at those points (the metric is positive for force closure, so low is good);
  clipped above at ``fc_cap`` so that a grasp that already closes is not pushed to
  ever larger margins at the expense of the other terms;
* ``distance``: sum of |signed distance| of the chosen contacts to the object surface;
* ``pen_hand``: depth of hand surface samples inside the object (sum of relu(-sdf)),
  plus the penetration depth of the primitives' swept-sphere cores
  (sum of relu(radius - sdf) at the core points);
* ``pen_object``: depth of object surface samples inside the hand primitives;
* ``self``: self-penetration of non-adjacent hand links;
* ``limits``: joint-limit violation (zero after projection; reported for honesty);
* ``couplings``: how far the posture breaks the MJCF's equality constraints, which
  MuJoCo enforces in physics: closed loops (``connect``, metres between the two anchor
  points, e.g. the Robotiq 2F-85's four-bar linkages) and joint equalities (joint units
  times 5 cm); `coupling_residuals`;
* ``table``: hand points below an optional table plane ``z = table_height``;
* ``hold`` (off by default): the contact force the grasp needs to hold the validation's
  push through the object's centre of mass, worst of the six directions
  (`jaxgrasp.metrics.need_to_hold`, smooth max), N per N; evaluated only where weighted
  and the problem carries the centre of mass (`GraspProblem.com`), else 0.

All terms are per candidate; `energy_terms` returns each, so users see why a grasp
scored as it did. Pure JAX: no MuJoCo, no trimesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import jax
import jax.numpy as jnp

from . import collision as _collision
from . import geometry as _geometry
from .hand import HandModel
from .kinematics import forward_kinematics
from .metrics import force_closure_metric, need_to_hold

__all__ = [
    "EnergyWeights", "GraspProblem", "energy_terms", "contact_terms", "total_energy", "coupling_residuals",
    "TERMS",
]

TERMS = ("fc", "distance", "pen_hand", "pen_object", "self", "limits", "table", "couplings",
         "hold")


@dataclass(frozen=True)
class EnergyWeights:
    """Weights of the energy terms (documented defaults; none is tuned per hand/object).

    The scales: distances are in metres, so a contact 1 cm off the surface costs
    ``distance * 0.01``; the force-closure metric is dimensionless, O(0.1) for good
    grasps. Distance is weighted above penetration per point, so contacts settle on the
    surface or slightly (about 1 mm) into it rather than short of it; penetration is
    summed over many core and surface points, so a link pushed in costs more than one
    contact pulled short.
    """

    # Grasp quality decides what holds once contacts converge (held share by
    # Ferrari-Canny epsilon on allegro + mustard: 13% below 0.003, 89% above 0.01).
    # 10 -> 100 -> 1000 held 23% -> 36% -> 69% there (soup can: 66% -> 67% -> 86%), at
    # the price of ~1.8 mm median penetration (pen weights 1000: 50% / 73%, ~0.6 mm),
    # which the synthesis' polish phase then pushes out at fixed contacts (~0.7 mm).
    fc: float = 1000.0
    # Contacts pulled onto the surface harder than penetration pushes back: in physics a
    # grasp whose contacts stop mm short is bumped out of the hand as the fingers arrive
    # one by one (allegro + soup can, 64 candidates: distance 100 -> 1000 raised the hold
    # rate from 45% to 66%).
    distance: float = 1000.0
    pen_hand: float = 300.0
    pen_object: float = 300.0
    # Fingers pressed into each other spring apart when physics starts and can knock the
    # object away (Shadow + mustard: 10% of such grasps held, 41% of the others). Self
    # 100 -> 3000 (here and in the polish): grasps with > 1 mm self-penetration at the
    # grasp in MuJoCo 31% -> 8%; held raw within noise over 4 hand x object pairs
    # (Shadow + mustard 28-31% -> 33-41%, the other three -1 to -5 points of 64).
    self: float = 3000.0
    limits: float = 100.0
    table: float = 100.0
    # A broken loop is closed again by MuJoCo at the start of validation, which moves
    # the fingers off the object (Robotiq 2F-85: 0 of 32 held without this term).
    couplings: float = 3000.0
    # Force the contacts need to hold the validation's push through the centre of mass
    # (`jaxgrasp.metrics.need_to_hold`, worst of the six directions, N per N). Polish
    # weight 3 against 0 (`experiments/ablation_hold.py`, 64 candidates per row, seven
    # rows: Menagerie Allegro on the soup can, the mustard bottle (two seeds) and a random
    # shape, Shadow on the can and the mustard bottle (two seeds)): held raw 64.3 ->
    # 68.3% pooled, 6 of 7 rows up (Allegro + mustard 65.6 -> 73.4 and 68.8 -> 78.1%,
    # Shadow + can 76.6 -> 84.4%) but Shadow + mustard seed 2 45.3 -> 39.1%; status ok
    # 351 -> 290 (that row 42 -> 20: contacts held off the surface), synthesis time
    # +15-40%. Search weight 3 as well was worse (Allegro + mustard 64.1%). Re-measured
    # on later defaults (five Allegro/Shadow/LEAP rows on the mustard bottle and the
    # cracker box): held raw 65.0 -> 65.9%, status ok 240 -> 181, held among status ok
    # 68.3 -> 80.1%, synthesis +6-60%: it trades status-ok grasps for ones that hold.
    # Opt-in (``jaxgrasp synthesize --hold 3``), not a default.
    hold: float = 0.0
    fc_cap: float = 0.05

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in TERMS}


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GraspProblem:
    """Everything the energy needs that does not change during optimization.

    Attributes:
        hand: the kinematic model.
        geom: the hand's collision primitives (`jaxgrasp.collision.HandGeometry`).
        obj: the object (`jaxgrasp.geometry.ObjectModel`), in the world frame.
        cand_points, cand_normals: (M, 3) contact candidates in their bodies' frames
            (outward normals).
        hand_points: (P, 3) hand surface samples in their bodies' frames.
        core_points, core_radius: (C, 3), (C,) swept-sphere cores of the hand's
            primitives (`jaxgrasp.collision.CoreSamples`): penetration depth into the
            object is ``relu(radius - sdf(point))`` wherever the object touches.
        pen_margin: () clearance the hand-into-object term asks for: depths are
            measured as if the hand were inflated by it (a grasp pressed exactly onto the
            surface in the optimizer's geometry is pressed into it in physics).
        object_points: (S, 3) object surface samples (world = object frame).
        mu: friction coefficient used by the metric.
        contact_slots, contact_counts: contact k chooses among
            ``contact_slots[k, :contact_counts[k]]`` (its finger's candidates).
        table_height: z of an optional table plane (``-inf`` for none).
        cand_body, hand_point_body, core_body: static body index per candidate /
            sample / core point.
        contact_model: metric contact model (static).
        cand_finger: static finger index per candidate (``-2 - body`` for candidates
            off the fingers, e.g. on the palm): what `jaxgrasp.synthesis.nearest_contacts`
            keeps each contact on (empty: one finger for all).
    """

    hand: HandModel
    geom: Any
    obj: Any
    cand_points: jax.Array
    cand_normals: jax.Array
    hand_points: jax.Array
    object_points: jax.Array
    core_points: jax.Array
    core_radius: jax.Array
    pen_margin: jax.Array
    mu: jax.Array
    table_height: jax.Array
    contact_slots: jax.Array  # (K, W) candidate indices each contact may take
    contact_counts: jax.Array  # (K,) how many of each row are distinct
    cand_body: tuple[int, ...] = field(metadata=dict(static=True))
    hand_point_body: tuple[int, ...] = field(metadata=dict(static=True))
    core_body: tuple[int, ...] = field(metadata=dict(static=True))
    contact_model: str = field(default="point_friction", metadata=dict(static=True))
    cand_finger: tuple[int, ...] = field(default=(), metadata=dict(static=True))
    com: jax.Array | None = None  # (3,) object centre of mass, for the ``hold`` term
    # Free-space curves of the hand's joints without a servo of their own (passive
    # joints, joint-equality followers: `jaxgrasp.mechanism.Mechanism`; None when every
    # joint has one): synthesis keeps its postures on them.
    mechanism: Any = None
    # The cores the final penetration check measures at (`jaxgrasp.collision.CoreSamples`;
    # None: ``core_points``): denser than the optimizer's, so that a coarser optimizer
    # sampling cannot loosen the reported depths and the "ok" status.
    check_cores: Any = None

    def jit_view(self) -> "GraspProblem":
        """This problem with the object's file metadata stripped (`ObjectModel.jit_view`):
        what to pass into ``jax.jit``, so that objects of one kind and array shapes (all
        meshes at one SDF resolution) share one compilation per hand and batch."""
        return replace(self, obj=self.obj.jit_view())


def _runs(bodies: tuple[int, ...]) -> list[tuple[int, int, int]]:
    """Maximal runs (start, stop, body) of equal consecutive body indices (static)."""
    runs, start = [], 0
    for i in range(1, len(bodies) + 1):
        if i == len(bodies) or bodies[i] != bodies[start]:
            runs.append((start, i, bodies[start]))
            start = i
    return runs


def _points_world(T_bodies: jax.Array, bodies: tuple[int, ...], local: jax.Array) -> jax.Array:
    """World coordinates of per-body local points: (..., nb, 4, 4), (M, 3) -> (..., M, 3).

    Static slices per run of points on the same body rather than a gather: the gradient
    of a gather is a scatter-add, which made the energy's backward pass 5x its forward
    pass on the CPU.
    """
    parts = []
    for a, b, body in _runs(bodies):
        T = T_bodies[..., body, :, :]  # (..., 4, 4)
        parts.append(jnp.einsum("...ij,mj->...mi", T[..., :3, :3], local[a:b])
                     + T[..., None, :3, 3])
    return jnp.concatenate(parts, axis=-2)


_JOINT_LEVER = 0.05  # m per joint unit: joint-equality residuals on the metre scale


def _coupling_sq(hand: HandModel, T_bodies: jax.Array, q: jax.Array,
                 T_world_root: jax.Array | None) -> jax.Array:
    """Squared violation of each enforceable equality, (..., n_eq) (smooth in q)."""
    ref = hand.joint_ref
    out = []
    for c in hand.couplings:
        if c.kind == "connect" and c.bodies:
            pts = []
            for b, a in zip(c.bodies, (c.anchors[:3], c.anchors[3:])):
                a = jnp.asarray(a, T_bodies.dtype)
                if b >= 0:
                    T = T_bodies[..., b, :, :]
                elif T_world_root is not None:
                    T = jnp.asarray(T_world_root, T_bodies.dtype)
                else:
                    T = jnp.broadcast_to(jnp.eye(4, dtype=T_bodies.dtype),
                                         T_bodies.shape[:-3] + (4, 4))
                pts.append(jnp.einsum("...ij,j->...i", T[..., :3, :3], a) + T[..., :3, 3])
            d = pts[0] - pts[1]
            out.append(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)
        elif c.kind == "equality" and c.joints:
            j1 = c.joints[0]
            x = q[..., c.joints[1]] - ref[c.joints[1]] if len(c.joints) > 1 else 0.0
            poly = sum(k * x**i for i, k in enumerate(c.coef) if k != 0.0)
            lever = _JOINT_LEVER if hand.joint_types[j1] == "hinge" else 1.0
            out.append(((q[..., j1] - ref[j1] - poly) * lever) ** 2)
    if not out:
        return jnp.zeros(q.shape[:-1] + (0,), q.dtype)
    return jnp.stack(out, axis=-1)


def coupling_residuals(
    hand: HandModel, T_bodies: jax.Array, q: jax.Array, T_world_root: jax.Array | None = None
) -> jax.Array:
    """Violation of each enforceable equality of the hand, (..., n_eq), >= 0, metres.

    ``connect`` loops: distance between the loop's anchor in its first body and in its
    second. Joint equalities ``q1 - q1_ref = poly(q2 - q2_ref)`` (MuJoCo's convention):
    |residual| in joint units, times 5 cm for hinges. No columns for a hand without them.
    The energy's ``couplings`` term is their pseudo-Huber sum (smooth at zero, linear
    beyond 1 mm).

    Args:
        T_bodies: (..., nb, 4, 4) `forward_kinematics` of ``q``.
        q: (..., n_joints).
        T_world_root: (..., 4, 4) wrist pose, for loops anchored to the MJCF world.
    """
    sq = _coupling_sq(hand, T_bodies, q, T_world_root)
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


_COUPLING_SMOOTHING = 1e-3  # m
_HOLD_SOFTMAX = 0.5  # N per N: temperature of the smooth max over the six pushes


def contact_terms(
    problem: GraspProblem,
    T_bodies: jax.Array,
    contact_idx: jax.Array,
    fc_cap: float = EnergyWeights.fc_cap,
    metric_options: tuple[tuple[str, Any], ...] = (),
    hold: bool = True,
) -> dict[str, jax.Array]:
    """The terms of `energy_terms` that depend on the contact assignment.

    ``"fc"``, ``"distance"``, ``"metric"`` and ``"contact_sdf"`` for body poses
    ``T_bodies`` (B, n_bodies, 4, 4) (`forward_kinematics`) and ``contact_idx`` (B, K).
    Every other term depends on the pose alone, so a contact switch at a fixed pose
    (the optimizer's proposals) needs only these.
    """
    # Contacts: world points of the chosen candidates, object normals there.
    cand_x = _points_world(T_bodies, problem.cand_body, problem.cand_points)  # (B, M, 3)
    # Selection as a one-hot product (its gradient is a product too, not a scatter).
    onehot = jax.nn.one_hot(contact_idx, cand_x.shape[-2], dtype=cand_x.dtype)  # (B, K, M)
    x_c = jnp.einsum("bkm,bmi->bki", onehot, cand_x)  # (B, K, 3)
    sdf_c, n_out = _geometry.object_sdf_and_normal(problem.obj, x_c)
    gamma = 0.02 if problem.contact_model == "soft_finger" else None
    metric = force_closure_metric(x_c, -n_out, problem.mu, model=problem.contact_model,
                                  gamma=gamma, **dict(metric_options))
    if hold and problem.com is not None and problem.contact_model == "point_friction":
        need = need_to_hold(x_c, -n_out, problem.mu, problem.com)  # (B, 6)
        t_ = jnp.asarray(_HOLD_SOFTMAX, need.dtype)
        hold = t_ * jax.nn.logsumexp(need / t_, axis=-1)
    else:
        hold = jnp.zeros_like(metric)
    return {
        "hold": hold,
        "fc": -jnp.minimum(metric, fc_cap),
        "distance": jnp.sum(jnp.abs(sdf_c), axis=-1),
        "metric": metric,
        "contact_sdf": sdf_c,
    }


def energy_terms(
    problem: GraspProblem,
    T_world_root: jax.Array,
    q: jax.Array,
    contact_idx: jax.Array,
    fc_cap: float = EnergyWeights.fc_cap,
    metric_options: tuple[tuple[str, Any], ...] = (),
    hold: bool = True,
) -> dict[str, jax.Array]:
    """All energy terms of a batch of candidates.

    Args:
        problem: the `GraspProblem`.
        fc_cap: the force-closure term is ``-min(metric, fc_cap)``.
        metric_options: extra keyword arguments of `force_closure_metric` as a tuple of
            pairs (hashable, so it can be static under jit), e.g. fewer barrier stages.
        T_world_root: (B, 4, 4) wrist poses.
        q: (B, n_joints).
        contact_idx: (B, K) int indices into the contact candidates.

    Returns:
        dict term -> (B,) values, plus ``"metric"`` (the force-closure metric itself) and
        ``"contact_sdf"`` (B, K) for reporting.
    """
    hand = problem.hand
    T_bodies = forward_kinematics(hand, q, T_world_root)  # (B, nb, 4, 4)
    contacts = contact_terms(problem, T_bodies, contact_idx, fc_cap, metric_options, hold)

    # Hand into object.
    hx = _points_world(T_bodies, problem.hand_point_body, problem.hand_points)  # (B, P, 3)
    # Trilinear for the ~1,700 penetration samples per candidate: 8 taps instead of 64
    # (the tricubic query was over half the energy's cost); contacts stay tricubic.
    sdf_h = _geometry.object_sdf(problem.obj, hx, interpolation="linear")
    cx = _points_world(T_bodies, problem.core_body, problem.core_points)  # (B, C, 3)
    sdf_core = _geometry.object_sdf(problem.obj, cx, interpolation="linear")
    depth_core = problem.core_radius[None] - sdf_core
    e_pen_h = (jnp.sum(jax.nn.relu(problem.pen_margin - sdf_h), axis=-1)
               + jnp.sum(jax.nn.relu(depth_core + problem.pen_margin), axis=-1))

    # Object into hand.
    B = q.shape[0]
    ox = jnp.broadcast_to(problem.object_points, (B, *problem.object_points.shape))
    d_o = _collision.hand_sdf(problem.geom, T_bodies, ox)  # (B, S)
    e_pen_o = jnp.sum(jax.nn.relu(-d_o), axis=-1)

    e_self = _collision.self_penetration(problem.geom, T_bodies)
    e_lim = jnp.sum(jax.nn.relu(q - hand.joint_upper[None]) + jax.nn.relu(hand.joint_lower[None] - q),
                    axis=-1)
    e_table = jnp.sum(jax.nn.relu(problem.table_height - hx[..., 2]), axis=-1)
    s_c = jnp.asarray(_COUPLING_SMOOTHING, q.dtype)
    e_couple = jnp.sum(jnp.sqrt(_coupling_sq(hand, T_bodies, q, T_world_root) + s_c * s_c) - s_c,
                       axis=-1)
    return {
        "fc": contacts["fc"],
        "distance": contacts["distance"],
        "pen_hand": e_pen_h,
        "pen_object": e_pen_o,
        "self": e_self,
        "limits": e_lim,
        "table": e_table,
        "couplings": e_couple,
        "hold": contacts["hold"],
        "metric": contacts["metric"],
        "contact_sdf": contacts["contact_sdf"],
    }


def total_energy(terms: dict[str, jax.Array], weights: EnergyWeights) -> jax.Array:
    """Weighted sum over `TERMS`, (B,)."""
    return sum(getattr(weights, k) * terms[k] for k in TERMS)
