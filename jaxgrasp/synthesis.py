"""Batched grasp synthesis: initialize on the object, descend the energy with optax.

The data path (docs/architecture.md): a hand and an object become a `GraspProblem`;
`initialize` places a batch of candidates around the object; `optimize` runs a jitted
block of optax steps at a time (one compile per hand, object and batch shape) with annealed
contact switching; `finalize` computes exact force closure, Ferrari-Canny epsilon,
pre-grasp and squeeze configurations, and statuses; `synthesize` chunks and assembles a
`jaxgrasp.io.GraspSet`.

Choices (documented defaults; nothing is tuned per hand or per object):

* Wrist rotation is updated in the tangent space: the optimizer sees a rotation vector
  ``w`` (reset to zero each step) and the rotation is retracted ``R <- R exp(w)`` with
  `jaxgrasp.lie.so3_exp`; translation and joints are plain Euclidean parameters. Adam
  with per-group learning rates (metres and radians differ) and an exponential decay.
* Initial wrist poses face the surface at samples weighted toward approaches across the
  object's thin side (``init_pool``, `least_width_across`): the hand must span what it
  closes over; each is rolled so that the hand's grip axis lies across that least width
  (``init_roll``, `grip_axis`).
* Joint limits by projection (`optax.projections.projection_box`). Joints without a
  servo of their own (an underactuated hand's passive joints, e.g. the Robotiq 2F-85's
  linkage; joint-equality followers) are projected onto the free-space motion MuJoCo
  gives them (`jaxgrasp.mechanism`), in the energy (so gradients reach the actuated
  joints through it) and after every step; pre-grasp and squeeze move along it too.
* Two phases in one compiled block: the search (``steps``, contact switching, the main
  weights), then a polish (``polish_steps`` without switching, a fresh Adam at smaller
  steps, penetration weighted 10x up, force closure kept), because the force-closure
  weight that makes grasps hold also presses links ~2 mm into the object.
  Before each polish block every contact moves to its finger's candidate nearest the
  surface, where the link actually touches (`nearest_contacts`).
* Contact assignment: each of the K contacts indexes one of M candidates on the finger
  links; every step each contact proposes a random new candidate with probability
  ``switch_prob`` and the proposal is accepted by the Metropolis rule at a temperature
  that decays geometrically to ``temperature_final`` (simulated annealing, as
  DexGraspNet).
* Pre-grasp: fingers opened so that every contact moves ``pregrasp_distance`` back along
  the object normal (least-squares joint step through the contact Jacobian); where that
  leaves the hand more than ``max_penetration`` in the object, the wrist backs out along
  the penetration's steepest descent, or the fingers open less (`_pregrasp_retreat`). Squeeze:
  the joint offset at which the hand's position servos apply the most robust internal
  force (`jaxgrasp.analysis.internal_force`: zero net wrench on the object) with a mean
  normal force of ``squeeze_force`` newtons, ``dq = K_p^-1 J^T f`` (per-joint gains from
  the hand's actuators); plain normal forces where no internal force exists. The CLI then
  adds the joint motion the servos need to reach the contacts and recomputes the force on
  where MuJoCo's geoms of the contact links touch (`jaxgrasp.validate.servo_squeeze`,
  which reads the ``contact_body`` output).
* Physics-consistent geometry: a mesh object is optimized against the shape the
  validation collides with (``object_collision``, its hull by default), and penetration
  is measured at the hand primitives' cores and edges (`jaxgrasp.collision.CoreSamples`);
  the reported ``max_penetration`` also checks all of the object's stored samples.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import collision as _collision
from . import geometry as _geometry
from . import lie
from .energy import (
    TERMS,
    EnergyWeights,
    GraspProblem,
    _points_world,
    contact_terms,
    energy_terms,
    total_energy,
)
from . import mechanism as _mechanism
from .hand import HandModel, load_hand, servo_stiffness
from .kinematics import forward_kinematics, point_jacobians_at

__all__ = [
    "SynthesisConfig",
    "GraspBatch",
    "build_problem",
    "initialize",
    "optimize",
    "finalize",
    "CheckpointMismatch",
    "synthesize",
    "ClosedLoopWarning",
]


@dataclass(frozen=True)
class SynthesisConfig:
    """Settings of a synthesis run (all have documented defaults)."""

    num: int = 256  # grasps asked for (candidates optimized)
    seed: int = 0
    steps: int = 300  # optimizer steps per candidate
    batch_size: int = 256  # candidates per compiled chunk (bounds memory)
    block: int = 25  # steps per compiled block (progress granularity)
    # Contacts: one per finger by default (each contact switches among its finger's
    # candidates); an int K instead draws K distinct contacts from all candidates.
    # Measured, Menagerie Allegro + mustard, 128 candidates, seed 0: per finger held 50%
    # in physics (status ok 92), K = 6 held 30% (status ok 50).
    n_contacts: int | None = None
    # One more contact on the palm's inner face (its own slot among the palm's
    # candidates; with ``n_contacts=K`` they join the shared pool): power grasps that
    # press the object against the palm. Off by default: `experiments/ablation_palm.py`
    # (64 candidates, seed 1, servo squeeze, C validation), held raw off -> on: Menagerie
    # Allegro + mustard 65.6 -> 75.0%, + soup can 90.6 -> 79.7%, + random_000 62.5 ->
    # 59.4%; Shadow + mustard 45.3 -> 45.3%, + soup can 65.6 -> 76.6%; pooled 65.9 ->
    # 67.2% (within the +-4-7 points per row of such runs) while status ok fell 248 ->
    # 165 of 320 (the palm often ends > 2 mm off the surface).
    palm_contact: bool = False
    # Contact candidates: a point of a distal or medial link is on the pad where its
    # normal is within arccos(pad_cos) of the direction the closing motion moves it
    # (`jaxgrasp.collision.contact_candidates`; 12 per link either way). 0.2 (78 deg)
    # rather than 0.5 (60): Shadow and LEAP grasps that end "contact far" touch with a
    # link's edge while its nearest pad candidate sits 2-5 mm off, and the wider pad
    # reaches those edges. `experiments/ablation_pad_cos.py` (64 per row, servo squeeze,
    # C validation), held raw 0.5 -> 0.2: Menagerie Shadow 54.8 -> 60.6% of 1,024 (seed
    # 1 on the 11 shared meshes 55.4 -> 61.1%, seed 2 on five 53.4 -> 59.4%;
    # two-proportion z = 2.7), Menagerie Allegro 73.9 -> 74.6% (seed 1 77.8 -> 77.8%,
    # status ok 615 -> 600; seed 2 65.3 -> 67.5%, ok 266 -> 275), LEAP + mustard 70.3
    # -> 73.4% (ok 35 -> 48), Robotiq 2F-85 + can / mustard 4.7 -> 3.9% (6 -> 5 of 128,
    # ok 35 -> 109). The candidates also face the palm's inner face, which keeps the
    # wide cone off the outer faces of the 2F-85's spring links.
    pad_cos: float = 0.2
    # Candidates an object can reach: a sphere of this radius (m) touching a candidate
    # from outside must clear the rest of its link (`contact_candidates`, step 6). 0.02
    # drops 1/3 of the Allegro's and LEAP's unfiltered candidates (1/2 of LEAP's with
    # hand_mesh "hull"; in recesses of their unions of primitives, or beside a
    # primitive that sticks out further), 1-2 of the Shadow's 120. `experiments/ablation_clearance.py`, five meshes (mustard,
    # can, random_000, cracker box, mug) x 64 candidates, seed 1, 0 -> 0.02: held raw
    # LEAP 62.5 -> 64.7% (status ok 186 -> 244 of 320), Allegro 75.6 -> 76.9% (286 ->
    # 292), Shadow 60.6 -> 60.0% (215 -> 221; its 2 candidates only re-seed the chaos);
    # pooled 66.3 -> 67.2% of 960 (within noise), status ok 687 -> 757 (+10%).
    contact_clearance: float = 0.02
    mu: float = 0.6  # friction used by the metric (the validation protocol's 0.6)
    # None: point contacts with friction, or soft fingers when there are < 3 contacts
    # (two point contacts can never resist a torque about the line between them).
    # Soft fingers for every hand, as the protocol's condim 4 collides, held no more
    # (65.0 -> 63.4% raw over five Allegro/Shadow/LEAP rows of 64,
    # experiments/ablation_contact_model.py).
    contact_model: str | None = None
    # Adam's step scales (metres / radians per step). Halving them left most candidates
    # with contacts mm off the surface after 300 steps (allegro + soup can: 20% vs 27%
    # status ok, 36% vs 45% held in physics).
    lr_translation: float = 4e-3
    lr_rotation: float = 4e-2
    lr_joints: float = 6e-2
    lr_decay: float = 0.1  # learning rate at the last step / at the first
    switch_prob: float = 0.1
    temperature: float = 0.5
    temperature_final: float = 1e-3
    init_distance: tuple[float, float] = (0.0, 0.02)  # grasp centre off the surface (m)
    # Approach jitter around the surface normal. `experiments/ablation_init_cone.py`,
    # Menagerie Allegro on the 11 shared meshes, 64 candidates each, seed 1, 12 -> 25
    # degrees: held raw 78.4 -> 78.4% pooled (per row -8 to +8 points), status ok 604 ->
    # 625 of 704, PCA1 ratio 0.339 -> 0.319: no effect on holding, so the wider cone.
    init_cone_deg: float = 25.0
    # Approaches across the object's thin side: ``init_pool`` x num surface samples are
    # drawn and num kept, each with weight exp(-w / init_width_scale) (Gumbel top-k), w
    # the object's least width across the approach (over in-plane directions; the hand
    # must span it). 1: every sample kept (uniform on the surface, as DexGraspNet).
    # Uniform samples put half the Allegro approaches to the cracker box on its broad
    # faces (closing over 16 cm): 17% of those held against 39-50% from its narrow
    # sides. `experiments/ablation_init_pool.py`, 64 candidates per row, pool 1 -> 2, held
    # raw: cracker box Allegro 31.2 -> 48.4% / 26.6 -> 40.6% (seeds 1 / 2), Shadow 12.5 ->
    # 40.6% / 17.2 -> 15.6%; mustard Allegro 65.6 -> 68.8% / 68.8 -> 56.2%, Shadow 45.3 ->
    # 51.6% / 45.3 -> 51.6%; seed 1: soup can Allegro 90.6 -> 81.2%, Shadow 65.6 ->
    # 79.7%, random_000 62.5 -> 60.9%. Pooled over the 11 rows 48.3 -> 54.1%; the box
    # rows 21.9 -> 36.3%, the other 7 63.4 -> 64.3% (a cylinder's widths are all alike,
    # so there the pool only re-draws: +-7-9 points is that noise).
    init_pool: float = 2.0
    init_width_scale: float = 0.01  # m
    # Roll about the approach: "width" turns the hand's grip axis (the in-plane direction
    # that best separates its contact slots into two opposed groups, thumb against
    # fingers, jaw against jaw; `grip_axis`) onto the object's least-width direction
    # across the approach, either way round, jittered by +-init_roll_jitter_deg, so the
    # hand closes over the span it was sent to; "uniform": any roll (DexGraspNet).
    # `experiments/ablation_init_roll.py`, rows of 64, uniform -> width, held raw pooled:
    # the 11 Allegro/Shadow rows above 57.7 -> 58.9% (status ok 501 -> 552), four LEAP
    # rows (mustard, cracker box, can, random_000) 55.5 -> 64.1% (status ok 153 -> 136),
    # all 15 rows 57.1 -> 60.3% (654 -> 688); per-row changes -9 to +23 points (noise at
    # 64 is +-7-9). Diversity of the status-ok grasps, mean over the 10 rows measured
    # both ways: PCA1 ratio 0.294 -> 0.308, joint entropy 2.63 -> 2.57 bits.
    init_roll: str = "width"
    init_roll_jitter_deg: float = 30.0
    init_joint_jitter: float = 0.15  # rad
    n_hand_points_per_geom: int = 12
    # Core points of the hand primitives (capsule axes, box cores and edges), at most this
    # far apart: the optimizer measures penetration there (see
    # `jaxgrasp.collision.CoreSamples`); the final check and the status always at
    # <= `CHECK_CORE_SPACING`. 9 mm rather than 6: a third fewer points (Menagerie
    # Allegro 1,427 -> 977, Shadow 1,579 -> 1,026, LEAP 4,530 -> 3,019), and as many
    # grasps hold: `experiments/held_raw_table.py` (11 meshes x 64, seed 1), 6 -> 9 mm,
    # held raw Allegro 80.8 -> 82.8%, Shadow 59.8 -> 60.5%, LEAP 67.9 -> 67.9%; status
    # ok (both at the 6 mm check) 646 -> 598, 470 -> 442, 535 -> 501 of 704. Status-ok
    # grasps per minute (`bench_synthesis.py`, Allegro, 256 on the soup can / mustard
    # bottle): 192 / 209 -> 257 / 263 (wall 76 / 69 -> 55 / 54 s).
    core_spacing: float = 0.009
    # Clearance asked of the hand in the penetration terms (negative: depth tolerated).
    # 0: a clearance also keeps each contact's own link off the surface (1 mm held
    # fewer grasps in physics).
    penetration_margin: float = 0.0
    # Mesh objects are optimized against the shape physics collides with: "hull" (how
    # MuJoCo collides a mesh geom; the validation default) or "coacd" (convex
    # decomposition, as DexGraspBench collides objects; needs the coacd package); None:
    # the raw mesh. Measured (experiments/ablation_collision.py, five non-convex shared
    # meshes x 64, all judged with CoACD pieces): hull-optimized grasps held 69.4%
    # (Allegro) and 58.1% (Shadow), coacd-optimized ones 63.1% and 45.9%.
    object_collision: str | None = "hull"
    # Mesh links of the hand: "bounding" (the smallest bounding box/capsule/sphere) or
    # "hull" (a polytope around their convex hull, as MuJoCo collides them; see
    # `jaxgrasp.collision.hand_geometry`). Measured by
    # `experiments/ablation_hand_mesh.py` (5 meshes x 64 candidates, held raw): hull
    # helps the Shadow (60.0 -> 66.6%) but not LEAP (62.8 -> 60.0%, status ok 189 ->
    # 141) and costs 1.4-2x the time. With the clearance filter below (its
    # ablation_clearance.py rows, bounding -> hull): Shadow 60.0 -> 65.0% (status ok
    # 221 -> 243 of 320), LEAP 64.7 -> 64.7% (244 -> 203), synthesis 1.5-2.5x as
    # long; pooled 62.3 -> 64.8% of 640, within noise for twice the time: not a default.
    hand_mesh: str = "bounding"
    n_object_points: int = 384  # object-into-hand samples (192 let more pre-grasps penetrate)
    table_height: float | None = None
    # The search weighs grasp quality 3x the energy's default (fc 3000): physics success
    # follows grasp quality. Measured with `bench_synthesis.py --search-fc 1000 3000
    # --seeds 1 2` (128 candidates x 2 seeds per arm, mean held raw, 1000 -> 3000):
    # Menagerie Allegro soup can 78.9 -> 83.6%, mustard 49.6 -> 60.2%; Shadow 73.4 ->
    # 73.0%, 43.8 -> 49.6%; pooled 61.4 -> 66.6% (one standard error of the difference
    # ~2 points); status ok about unchanged (Allegro -3%, Shadow +4%).
    weights: EnergyWeights = field(default_factory=lambda: EnergyWeights(fc=3000.0))
    # The inner barrier solve during optimization: fewer path-following stages than the
    # metric's default (14 ms vs 29 ms per 256 float32 grasps, value only; the sign
    # agrees with the full solve on ~98% of random grasps). Final values use the full
    # solve.
    metric_options: tuple[tuple[str, Any], ...] = (
        ("n_stages", 6), ("steps_per_stage", 2), ("n_final", 4))
    # Polish: after ``steps``, ``polish_steps`` more (no contact switching, fresh Adam at
    # ``polish_lr_scale`` x the step scales) with ``polish_weights``: penetration pushed
    # out harder once the grasp is found. Menagerie allegro + soup can, 64 candidates:
    # held in MuJoCo 78% -> 78%, held with penetration < 1 mm 14% -> 58%, status ok
    # 16% -> 56% (MuJoCo's median penetration 1.80 -> 0.68 mm). Force closure stays at
    # 1000 (the search's weight when this was measured; the search now uses 3000 and
    # was measured with this polish): relaxed to 100 it let grasp quality drain, and
    # physics success
    # follows quality (allegro + mustard: 8% held in the lowest Ferrari-Canny quartile,
    # 91% in the highest). Held raw, polish fc 100 -> 1000, servo squeeze: allegro soup
    # can 79.7 -> 83.2%, mustard 48.8 -> 57.0% (256 each); shadow 64.1 -> 62.5%, 44.5 ->
    # 41.4% (128); leap 67.2 -> 67.2%, 45.3 -> 45.3% (64); pooled 60.3 -> 62.9%. Within
    # noise: the same allegro rows after a change of FK numerics at the 1e-8 level (the
    # optimization is chaotic) held 79.3% / 50.4% at fc 1000, i.e. +-4-7 points per row.
    # 300 steps, not 100: at 100 the polish had not finished pulling the contacts onto
    # the surface (Shadow: median largest contact distance 2.3 mm, 38% status ok).
    # Menagerie Allegro and Shadow on the soup can and the mustard bottle, seeds 1 (64
    # each) and 2 (128 each), 100 -> 300: status ok 430 -> 604 of 768, held raw 68.0 ->
    # 70.3% (7 of the 8 rows up), synthesis time +30%, status-ok grasps per synthesis
    # second +10%. 200 search + 200 polish (same time as 300 + 100) made status ok +30%
    # but held 64.5% against 70.3% on seed 2: the search's length feeds grasp quality.
    polish_steps: int = 300
    polish_weights: EnergyWeights = field(default_factory=lambda: EnergyWeights(
        fc=1000.0, distance=3000.0, pen_hand=3000.0, pen_object=3000.0, self=3000.0))
    polish_lr_scale: float = 0.3
    # Polish at the touching points: before each polish block every contact moves to the
    # candidate of its finger nearest the surface (`nearest_contacts`), so the metric is
    # evaluated where the hand touches, not at a candidate millimetres off it (the
    # search often ends with a link touching and its chosen candidate 2-5 mm away).
    # 64 candidates, off -> on: status ok, Menagerie Allegro + soup can 50% -> 78%,
    # + mustard 41% -> 78%, Shadow + soup can 39% -> 55%; held in MuJoCo 83 -> 86%,
    # 42 -> 45%, 69 -> 64% (unchanged within noise).
    polish_nearest_contacts: bool = True
    pregrasp_distance: float = 0.015
    # N per contact: 1 N and 8 N held fewer grasps in physics; with the measured-contact
    # servo squeeze, 2 / 3 / 4 N held 68.2 / 69.6 / 67.5% of 1,344 Allegro, Shadow and
    # LEAP grasps (experiments/squeeze_forces.py files, same grasps).
    squeeze_force: float = 3.0
    # Acceptance thresholds for the summary and the "ok" status.
    max_penetration: float = 1e-3
    max_contact_distance: float = 2e-3

    def __post_init__(self) -> None:
        """Reject settings that would fail deep inside JAX or run silently wrong."""

        def bad(name: str, want: str) -> ValueError:
            return ValueError(f"SynthesisConfig.{name} must be {want}, got "
                              f"{getattr(self, name)!r}")

        def is_int(v: Any) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        for name, lo in (("num", 1), ("batch_size", 1), ("block", 1), ("steps", 0),
                         ("polish_steps", 0), ("n_hand_points_per_geom", 1),
                         ("n_object_points", 1)):
            if not (is_int(getattr(self, name)) and getattr(self, name) >= lo):
                raise bad(name, f"an integer >= {lo}")
        if self.n_contacts is not None and not (is_int(self.n_contacts) and self.n_contacts >= 1):
            raise bad("n_contacts", "None (one contact per finger) or an integer >= 1")
        if not isinstance(self.palm_contact, (bool, np.bool_)):
            raise bad("palm_contact", "True or False")
        if not is_int(self.seed):
            raise bad("seed", "an integer")
        positive = ("mu", "init_width_scale", "lr_translation", "lr_rotation", "lr_joints", "lr_decay",
                    "temperature", "temperature_final", "core_spacing", "polish_lr_scale",
                    "squeeze_force", "max_penetration", "max_contact_distance")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer))
                    and np.isfinite(v) and v > 0):
                raise bad(name, "a finite number > 0")
        for name in ("init_cone_deg", "init_joint_jitter", "pregrasp_distance",
                     "init_roll_jitter_deg", "contact_clearance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer))
                    and np.isfinite(v) and v >= 0):
                raise bad(name, "a finite number >= 0")
        if self.init_roll not in ("uniform", "width"):
            raise bad("init_roll", '"uniform" or "width"')
        if self.init_roll_jitter_deg > 180:
            raise bad("init_roll_jitter_deg", "a number of degrees in [0, 180]")
        if not (np.isfinite(self.init_pool) and self.init_pool >= 1.0):
            raise bad("init_pool", "a finite number >= 1 (1: no preference)")
        if not (0.0 <= self.switch_prob <= 1.0):
            raise bad("switch_prob", "a probability in [0, 1]")
        if not (isinstance(self.pad_cos, (int, float, np.floating, np.integer))
                and -1.0 < self.pad_cos < 1.0):
            raise bad("pad_cos", "a cosine in (-1, 1) (0.2: a 78-degree cone)")
        if not np.isfinite(self.penetration_margin):
            raise bad("penetration_margin", "finite")
        d = tuple(self.init_distance)
        if len(d) != 2 or not all(np.isfinite(d)) or d[0] > d[1]:
            raise bad("init_distance", "a finite (low, high) pair with low <= high (m)")
        if self.object_collision not in (None, "hull", "coacd"):
            raise bad("object_collision", "'hull', 'coacd' or None (the raw mesh)")
        if self.hand_mesh not in ("bounding", "hull"):
            raise bad("hand_mesh", "'bounding' or 'hull'")
        if self.contact_model not in (None, "frictionless", "point_friction", "soft_finger"):
            raise bad("contact_model",
                      "None, 'frictionless', 'point_friction' or 'soft_finger'")
        if self.table_height is not None and not np.isfinite(self.table_height):
            raise bad("table_height", "None or a finite height (m)")
        for name in ("weights", "polish_weights"):
            w = getattr(self, name)
            if not isinstance(w, EnergyWeights):
                raise bad(name, "an EnergyWeights")
            vals = dataclasses.asdict(w)
            badk = [k for k, v in vals.items() if not (np.isfinite(v) and v >= 0)]
            if badk:
                raise ValueError(f"SynthesisConfig.{name}: weights must be finite and >= 0, "
                                 f"got {', '.join(f'{k}={vals[k]!r}' for k in badk)}")


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GraspBatch:
    """A batch of candidates being optimized (batch axis leading).

    Attributes:
        t: (B, 3) wrist translation; R: (B, 3, 3) wrist rotation (T_world_root).
        q: (B, n_joints); contact_idx: (B, K) int32 candidate indices.
    """

    t: jax.Array
    R: jax.Array
    q: jax.Array
    contact_idx: jax.Array

    def T_world_root(self) -> jax.Array:
        return lie.make_transform(self.R, self.t)


# ---------------------------------------------------------------------------------------
# Problem set-up
# ---------------------------------------------------------------------------------------


def build_problem(
    hand_spec: Any, obj: Any, config: SynthesisConfig = SynthesisConfig()
) -> tuple[GraspProblem, dict[str, Any]]:
    """Load hand geometry and contact candidates and sample the object: a `GraspProblem`.

    Args:
        hand_spec: anything `load_hand` accepts.
        obj: an `ObjectModel` (`jaxgrasp.geometry.load_object`), or a spec string
            that `load_object` accepts (mesh path, ``sphere:r``, a built-in name).

    Returns:
        (problem, info): info holds the canonical posture and the hand's approach frame.
    """
    if isinstance(obj, (str, os.PathLike)):
        obj = _geometry.load_object(os.fspath(obj))
    elif not isinstance(obj, _geometry.ObjectModel):
        raise TypeError(
            f"obj must be an ObjectModel (jaxgrasp.geometry.load_object) or an object "
            f"spec string, got {type(obj).__name__}"
        )
    hand = hand_spec if isinstance(hand_spec, HandModel) else load_hand(hand_spec)
    if config.object_collision is not None:
        obj = _geometry.collision_object(obj, config.object_collision)
    geom = _collision.hand_geometry(hand_spec if isinstance(hand_spec, str) else hand.source, hand,
                                    mesh=config.hand_mesh)
    frozen = whole_hand_joints(hand, geom)
    if frozen:  # they only repeat the wrist pose: hold them at their reference
        idx = np.asarray(frozen)
        q0 = np.clip(np.asarray(hand.joint_ref)[idx], np.asarray(hand.joint_lower)[idx],
                     np.asarray(hand.joint_upper)[idx])
        hand = dataclasses.replace(
            hand, joint_lower=jnp.asarray(hand.joint_lower).at[idx].set(q0),
            joint_upper=jnp.asarray(hand.joint_upper).at[idx].set(q0))
    cands = _collision.contact_candidates(geom, hand, include_palm=config.palm_contact,
                                          pad_cos=config.pad_cos,
                                          clearance=config.contact_clearance)
    hs = _collision.hand_surface_points(geom, config.n_hand_points_per_geom)
    cores = _collision.hand_core_points(geom, config.core_spacing)
    check_cores = (cores if config.core_spacing <= CHECK_CORE_SPACING
                   else _collision.hand_core_points(geom, CHECK_CORE_SPACING))
    op, _ = _geometry.sample_surface(obj, config.n_object_points, seed=config.seed)
    K = config.n_contacts
    fingers = sorted({f for f in cands.finger if f >= 0})
    if K is None:
        groups = [[m for m, f in enumerate(cands.finger) if f == g] for g in fingers]
        if config.palm_contact:
            groups.append([m for m, f in enumerate(cands.finger) if f == -1])
    else:
        groups = [list(range(len(cands.body)))] * int(K)
    if not groups or any(not g for g in groups):
        raise ValueError("the hand has no contact candidates to choose contacts from")
    width = max(len(g) for g in groups)
    # (K, width) candidate indices per contact slot, padded by repetition.
    slots = np.array([[g[i % len(g)] for i in range(width)] for g in groups], np.int32)
    counts = np.array([len(g) for g in groups], np.int32)
    model = config.contact_model or ("soft_finger" if len(groups) < 3 else "point_friction")
    problem = GraspProblem(
        hand=hand,
        geom=geom,
        obj=obj,
        cand_points=jnp.asarray(cands.points),
        cand_normals=jnp.asarray(cands.normals),
        hand_points=jnp.asarray(hs.points),
        object_points=jnp.asarray(op),
        core_points=jnp.asarray(cores.points),
        core_radius=jnp.asarray(cores.radius),
        pen_margin=jnp.asarray(config.penetration_margin),
        mu=jnp.asarray(config.mu),
        table_height=jnp.asarray(-jnp.inf if config.table_height is None else config.table_height),
        cand_body=tuple(int(b) for b in cands.body),
        hand_point_body=tuple(int(b) for b in hs.body),
        core_body=cores.body,
        contact_model=model,
        contact_slots=jnp.asarray(slots),
        contact_counts=jnp.asarray(counts),
        cand_finger=tuple(int(f) if f >= 0 else -2 - int(b) for f, b in zip(cands.finger, cands.body)),
        com=(jnp.asarray(center_of_mass(obj)) if max(config.weights.hold, config.polish_weights.hold) > 0
             else None),
        mechanism=_mechanism.free_motion(hand),
        check_cores=check_cores,
    )
    return problem, approach_frame(problem)


def whole_hand_joints(hand: HandModel, geom: Any) -> tuple[int, ...]:
    """Joints that move every collision geom of the hand at once: those of the bodies
    that are ancestors (or the body) of all of them, e.g. the six servoed slide and
    hinge joints some MJCFs give a floating hand (Menagerie's UMI gripper). They move
    the whole hand rigidly, which the wrist pose already does, so `build_problem` holds
    them at their reference (the grasp files still carry them, at that value). A hand
    whose root body carries collision geoms (a forearm, a palm) has none."""
    bodies = (set(geom.capsule_body) | set(geom.box_body) | set(geom.sphere_body)
              | set(geom.hull_body))
    if not bodies:
        return ()
    common = None
    for b in bodies:
        chain = set()
        while b >= 0:
            chain.add(b)
            b = hand.body_parent[b]
        common = chain if common is None else common & chain
    return tuple(j for j, b in enumerate(hand.joint_body) if b in common)


def center_of_mass(obj) -> np.ndarray:
    """(3,) centre of mass of a uniform-density object in its frame.

    Primitives: their centre. Meshes: the centroid of the signed-distance grid's inside
    samples (within a grid spacing of the exact one).
    """
    pose = np.asarray(obj.pose, np.float64)
    if obj.grid is None:
        return pose[:3, 3].copy()
    g = np.asarray(obj.grid)
    inside = np.argwhere(g < 0)
    if not len(inside):
        raise ValueError(f"object {obj.name!r}: its distance grid has no inside samples")
    c = np.asarray(obj.grid_origin) + inside.mean(axis=0) * float(obj.grid_spacing)
    return pose[:3, :3] @ c + pose[:3, 3]


def canonical_posture(hand: HandModel) -> np.ndarray:
    """Zero (clipped into range), bent 30% toward the larger side of asymmetric ranges.

    Finger flexion ranges are asymmetric (e.g. Allegro's -0.2..1.6), abduction ranges
    symmetric: this gives a slightly closed, unspread hand for any MJCF hand.
    """
    lo = np.asarray(hand.joint_lower)
    hi = np.asarray(hand.joint_upper)
    lo_f = np.where(np.isfinite(lo), lo, -np.pi)
    hi_f = np.where(np.isfinite(hi), hi, np.pi)
    c0 = np.clip(0.0, lo_f, hi_f)
    return np.clip(c0 + 0.3 * ((hi_f - c0) - (c0 - lo_f)) / 2, lo_f, hi_f)


def approach_frame(problem: GraspProblem) -> dict[str, Any]:
    """The hand's grasp centre and approach direction in its root frame.

    At the canonical posture: grasp centre = centroid of the contact candidates; approach
    direction = the normalized sum of their outward normals (pads of a closing hand face
    the grasp region, so their sum points from the palm into it), or the direction from
    the first body to the centre where that sum points back toward the hand.
    """
    hand = problem.hand
    q_c = canonical_posture(hand)
    T = np.asarray(forward_kinematics(hand, q_c))
    idx = np.asarray(problem.cand_body)
    R = T[idx, :3, :3]
    x = np.einsum("mij,mj->mi", R, np.asarray(problem.cand_points)) + T[idx, :3, 3]
    n = np.einsum("mij,mj->mi", R, np.asarray(problem.cand_normals))
    centre = x.mean(axis=0)
    a = n.sum(axis=0)
    root_to_centre = centre - T[0, :3, 3]
    if np.linalg.norm(a) < 1e-6 * len(n) or np.dot(a, root_to_centre) < 0:
        # The normals cancel (two opposed pads) and the rest is dominated by faces that
        # look back toward the hand (the Robotiq 2F-85's links: their sum pointed -z,
        # away from its fingers): approach along the hand's root -> grasp centre instead.
        a = root_to_centre
    a = a / np.linalg.norm(a)
    slots, counts = np.asarray(problem.contact_slots), np.asarray(problem.contact_counts)
    slot_x = np.stack([x[slots[k, :counts[k]]].mean(axis=0) for k in range(len(counts))])
    return {"q_canonical": q_c, "grasp_centre": centre, "approach": a,
            "grip_axis": grip_axis(slot_x, a)}


def grip_axis(slot_points: np.ndarray, approach: np.ndarray, n_angles: int = 180) -> np.ndarray | None:
    """The unit direction u perpendicular to ``approach`` along which the contact slots
    (their centroids, (K, 3)) split into two groups with the widest gap between them:
    the thumb against the fingers of a hand, jaw against jaw. None for fewer than two
    slots or where all project alike (no opposition to align)."""
    a = np.asarray(approach, np.float64)
    X = np.asarray(slot_points, np.float64)
    if len(X) < 2:
        return None
    e1 = _any_perpendicular(a)
    e2 = np.cross(a, e1)
    th = np.linspace(0.0, np.pi, n_angles, endpoint=False)
    U = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2  # (A, 3)
    proj = np.sort(X @ U.T, axis=0)  # (K, A)
    gap = np.diff(proj, axis=0).max(axis=0)
    best = int(np.argmax(gap))
    if gap[best] < 1e-6:
        return None
    return U[best]


# ---------------------------------------------------------------------------------------
# Initialization
# ---------------------------------------------------------------------------------------


def _rotation_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations (B, 3, 3) taking unit a (3,) onto unit b (B, 3) (the shortest arc)."""
    v = np.cross(a[None], b)
    c = b @ a
    s = np.linalg.norm(v, axis=-1)
    axis = np.where(s[:, None] > 1e-9, v / np.maximum(s, 1e-12)[:, None],
                    _any_perpendicular(a)[None])
    angle = np.arctan2(s, c)
    return np.asarray(lie.so3_exp(jnp.asarray(axis * angle[:, None])))


def _any_perpendicular(a: np.ndarray) -> np.ndarray:
    e = np.eye(3)[np.argmin(np.abs(a))]
    p = np.cross(a, e)
    return p / np.linalg.norm(p)


def least_width_across(
    points: np.ndarray, directions: np.ndarray, n_angles: int = 36, *, return_direction: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """(B,) least width of a point set across each direction: over ``n_angles`` unit
    vectors u perpendicular to direction b, the least ``max(points @ u) - min(points @ u)``
    (the narrowest span a hand approaching along b must close over).

    Args:
        points: (P, 3) object surface samples.
        directions: (B, 3) approach directions (need not be unit).
        return_direction: also return the (B, 3) unit u of least width (sign arbitrary).
    """
    d = np.asarray(directions, np.float64)
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    if d.ndim != 2 or d.shape[-1] != 3 or not np.all(np.isfinite(norm) & (norm > 0)):
        raise ValueError(f"directions must be (B, 3), finite and non-zero, got shape {d.shape}")
    d = d / norm
    helper = np.where(np.abs(d[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(d, e1)
    th = np.linspace(0.0, np.pi, n_angles, endpoint=False)
    U = np.cos(th)[None, :, None] * e1[:, None] + np.sin(th)[None, :, None] * e2[:, None]
    P = np.asarray(points, np.float64)
    out = np.empty(len(d))
    arg = np.empty(len(d), np.int64)
    for s in range(0, len(d), 256):  # (256, A, P) at a time: bounded memory
        proj = np.einsum("pi,bai->bap", P, U[s: s + 256])
        span = proj.max(-1) - proj.min(-1)
        out[s: s + 256] = span.min(-1)
        arg[s: s + 256] = span.argmin(-1)
    if return_direction:
        return out, U[np.arange(len(d)), arg]
    return out


def initialize(
    problem: GraspProblem, info: dict[str, Any], num: int, config: SynthesisConfig, seed: int
) -> GraspBatch:
    """Candidates around the object, palm toward its surface, reproducible from `seed`.

    A surface sample s with outward normal n is drawn per candidate; the hand's approach
    direction is aligned with -n jittered inside a cone of ``init_cone_deg``, rolled
    about it (``init_roll``: grip axis across the least width, or uniform), and the
    grasp centre placed at s + d n, d uniform in
    ``init_distance``. Joints: the canonical posture plus uniform jitter, clipped.
    """
    rng = np.random.default_rng(seed)
    obj_pts = np.asarray(problem.object_points)
    n_pool = max(num, int(math.ceil(num * config.init_pool)))
    pts, normals = _geometry.sample_surface(problem.obj, n_pool, seed=seed + 7919)
    pts, normals = np.asarray(pts), np.asarray(normals)
    if n_pool > num:
        w = least_width_across(obj_pts, normals)
        key = rng.gumbel(size=n_pool) - w / config.init_width_scale
        keep = np.sort(np.argsort(-key, kind="stable")[:num])
        pts, normals = pts[keep], normals[keep]
    # Approach direction: -n jittered uniformly within a cone.
    cone = math.radians(config.init_cone_deg)
    cos_t = rng.uniform(math.cos(cone), 1.0, num)
    phi = rng.uniform(0, 2 * math.pi, num)
    sin_t = np.sqrt(1 - cos_t**2)
    base = _rotation_aligning(np.array([0.0, 0.0, 1.0]), -normals)
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], -1)
    d_world = np.einsum("bij,bj->bi", base, local)
    R_align = _rotation_aligning(info["approach"], d_world)
    roll = rng.uniform(-math.pi, math.pi, num)
    g = info.get("grip_axis")
    if config.init_roll == "width" and g is not None:
        # Turn the grip axis onto the least-width direction u across the approach; the
        # uniform draw above supplies which way round (its sign) and the jitter (its
        # magnitude), so the random stream after it is the same for both settings.
        _, u = least_width_across(obj_pts, d_world, return_direction=True)
        g_w = np.einsum("bij,j->bi", R_align, g)  # perpendicular to d_world
        align = np.arctan2(np.einsum("bi,bi->b", d_world, np.cross(g_w, u)),
                           np.einsum("bi,bi->b", g_w, u))
        jitter = (2 * np.abs(roll) / math.pi - 1) * math.radians(config.init_roll_jitter_deg)
        roll = align + np.where(roll >= 0, 0.0, math.pi) + jitter
    R_roll = np.asarray(lie.so3_exp(jnp.asarray(d_world * roll[:, None])))
    R = np.einsum("bij,bjk->bik", R_roll, R_align)
    dist = rng.uniform(*config.init_distance, num)
    centre_world = pts + dist[:, None] * normals
    t = centre_world - np.einsum("bij,j->bi", R, info["grasp_centre"])
    hand = problem.hand
    q = info["q_canonical"][None] + rng.uniform(-1, 1, (num, hand.n_joints)) * config.init_joint_jitter
    q = np.clip(q, np.asarray(hand.joint_lower), np.asarray(hand.joint_upper))
    if problem.mechanism is not None:  # an underactuated hand's passive joints
        with jax.enable_x64(True):
            q = np.asarray(_mechanism.project(problem.mechanism, jnp.asarray(q)))
    slots = np.asarray(problem.contact_slots)
    counts = np.asarray(problem.contact_counts)
    pick = (rng.random((num, len(counts))) * counts[None]).astype(np.int32)
    idx = slots[np.arange(len(counts))[None], pick]
    # Distinct contacts per grasp where slots share candidates (``n_contacts=K``; with one
    # slot per finger this never draws again, so the default's stream is unchanged).
    for b in np.flatnonzero([len(set(r)) < len(r) for r in idx]):
        seen: set[int] = set()
        for k in range(len(counts)):
            if idx[b, k] in seen:
                free = [c for c in slots[k, :counts[k]] if c not in seen]
                if free:
                    idx[b, k] = free[rng.integers(len(free))]
            seen.add(int(idx[b, k]))
    del obj_pts
    dtype = problem.hand.joint_twists.dtype
    return GraspBatch(
        t=jnp.asarray(t, dtype), R=jnp.asarray(R, dtype), q=jnp.asarray(q, dtype),
        contact_idx=jnp.asarray(idx, jnp.int32),
    )


# ---------------------------------------------------------------------------------------
# Optimization
# ---------------------------------------------------------------------------------------


def _phases(config: SynthesisConfig) -> list[dict[str, Any]]:
    """The optimization phases: the search (annealed contact switching), then the polish.

    Each phase's settings are traced values of one compiled block (`_run_block`): weights,
    Adam step scales with their exponential decay over the phase, switching probability.
    """
    base = np.asarray([config.lr_translation, config.lr_rotation, config.lr_joints])
    phases = [dict(steps=config.steps, weights=config.weights, lr=base,
                   switch_prob=config.switch_prob)]
    if config.polish_steps > 0:
        phases.append(dict(steps=config.polish_steps, weights=config.polish_weights,
                           lr=base * config.polish_lr_scale, switch_prob=0.0,
                           nearest=config.polish_nearest_contacts))
    return phases


def _traced_phase(phase: dict[str, Any]) -> dict[str, Any]:
    w = phase["weights"]
    return dict(
        weights={k: jnp.asarray(float(getattr(w, k))) for k in (*TERMS, "fc_cap")},
        lr=jnp.asarray(phase["lr"]),
        n=jnp.asarray(float(max(phase["steps"], 1))),
        switch_prob=jnp.asarray(float(phase["switch_prob"])),
    )


def _energy(problem, config, weights, t, R, w, q, idx):
    """Total energy (B,) and terms; ``weights`` a dict of (traced) weight values."""
    T = lie.make_transform(R @ lie.so3_exp(w), t)
    terms = energy_terms(problem, T, q, idx, fc_cap=weights["fc_cap"],
                         metric_options=config.metric_options, hold=getattr(config, "hold", True))
    W = EnergyWeights(**{k: weights[k].astype(t.dtype) for k in TERMS})
    return total_energy(terms, W), terms


def _energy_switched(problem, config, weights, terms, t, R, w, q, idx):
    """`_energy` at the same pose with other contacts: only the contact terms change,
    the pose terms (penetration, self, limits, ...) are taken from ``terms``."""
    T = lie.make_transform(R @ lie.so3_exp(w), t)
    T_bodies = forward_kinematics(problem.hand, q, T)
    new = contact_terms(problem, T_bodies, idx, fc_cap=weights["fc_cap"],
                        metric_options=config.metric_options, hold=getattr(config, "hold", True))
    W = EnergyWeights(**{k: weights[k].astype(t.dtype) for k in TERMS})
    return total_energy({**terms, **new}, W)


@dataclass(frozen=True)
class _BlockSettings:
    """The settings a compiled block reads (its static argument). Only these: a static
    `SynthesisConfig` would compile again for every seed, candidate count or weight
    (weights are traced in the phase), and keep every such program in memory (a
    16-run seed x weight study ran a 24 GB machine out of memory)."""

    block: int
    steps: int
    temperature: float
    temperature_final: float
    lr_decay: float
    metric_options: tuple
    hold: bool = False  # the phase weighs the hold term: evaluate it (else it is 0)


def _block_settings(config: SynthesisConfig, hold: bool = False) -> _BlockSettings:
    return _BlockSettings(config.block, config.steps, config.temperature,
                          config.temperature_final, config.lr_decay, config.metric_options,
                          bool(hold))


@partial(jax.jit, static_argnames=("config",))
def _run_block(problem, state: GraspBatch, opt_state, key, step0, n_active, phase,
               config: _BlockSettings):
    """``n_active`` (traced, <= ``config.block``) optimizer steps of a phase (`_phases`),
    one compiled function for all blocks. ``config``: `_block_settings` of the run.

    The scan always has ``config.block`` iterations; those past ``n_active`` leave the
    carry as it is (a `lax.cond`, so they cost nothing but the branch). A phase whose
    length is not a multiple of the block (``--steps 60``: blocks of 25, 25, 10) thus
    reuses the one compilation instead of compiling a scan per distinct length (about
    20 s each on 2 cores, measured: 60 + 30 steps took longer than 150 + 50).

    Adam (`optax.scale_by_adam`) on (translation, rotation vector, joints), scaled per
    group by its step scale times ``lr_decay ** (step / phase steps)``; contact switching
    where the phase's ``switch_prob`` > 0 (skipped entirely otherwise).
    """
    opt = optax.scale_by_adam()
    lower = problem.hand.joint_lower
    upper = problem.hand.joint_upper
    decay = (config.temperature_final / config.temperature) ** (1.0 / max(config.steps, 1))
    weights = phase["weights"]

    def loss(params, R, idx):
        # An underactuated hand's passive joints follow their free-space curves
        # (`jaxgrasp.mechanism`; the identity for other hands): the gradient reaches
        # the actuated joints through them.
        q = _mechanism.project(problem.mechanism, params["q"])
        E, terms = _energy(problem, config, weights, params["t"], R, params["w"], q,
                           idx)
        return jnp.sum(E), (E, terms)

    def switch(E, terms, state, w, key, kk):
        k1, k2, k3 = jax.random.split(key, 3)
        temp = config.temperature * decay ** (step0 + kk)
        propose = jax.random.uniform(k1, state.contact_idx.shape) < phase["switch_prob"]
        counts = problem.contact_counts[None].astype(jnp.float32)
        pick = (jax.random.uniform(k2, state.contact_idx.shape) * counts).astype(jnp.int32)
        pick = jnp.minimum(pick, problem.contact_counts[None] - 1)
        slots = jnp.broadcast_to(problem.contact_slots[None],
                                 (pick.shape[0], *problem.contact_slots.shape))
        proposal = jnp.take_along_axis(slots, pick[..., None], axis=-1)[..., 0]
        new_idx = jnp.where(propose, proposal, state.contact_idx)
        # Same pose: only the contact terms are evaluated again (about half the cost of
        # a full energy evaluation, each step of a switching phase).
        E_new = _energy_switched(problem, config, weights, terms, state.t, state.R, w,
                                 state.q, new_idx)
        # Two contacts on one candidate: rejected (possible where slots share candidates,
        # ``n_contacts=K``; the metric's barrier does not stop it on its own).
        K = new_idx.shape[-1]
        same = (new_idx[:, :, None] == new_idx[:, None, :]) & ~jnp.eye(K, dtype=bool)[None]
        E_new = jnp.where(jnp.any(same, axis=(1, 2)), jnp.inf, E_new)
        accept = jax.random.uniform(k3, E.shape) < jnp.exp(jnp.minimum((E - E_new) / temp, 0.0))
        idx = jnp.where(accept[:, None], new_idx, state.contact_idx)
        return idx, jnp.minimum(E, E_new)

    def step(carry, kk):
        state, opt_state, key = carry
        key, ks = jax.random.split(key)
        params = {"t": state.t, "w": jnp.zeros_like(state.t), "q": state.q}
        (_, (E, terms)), grads = jax.value_and_grad(loss, has_aux=True)(
            params, state.R, state.contact_idx)
        # Annealed contact switching at the current pose (not in a polish phase).
        idx, E_best = jax.lax.cond(
            phase["switch_prob"] > 0,
            lambda: switch(E, terms, state, params["w"], ks, kk),
            lambda: (state.contact_idx, E),
        )
        # Gradient step, retraction, projection.
        grads = jax.tree_util.tree_map(lambda g: jnp.where(jnp.isfinite(g), g, 0.0), grads)
        updates, opt_state = opt.update(grads, opt_state, params)
        scale = phase["lr"] * config.lr_decay ** ((step0 + kk) / phase["n"])
        params = {name: params[name] - scale[i].astype(params[name].dtype) * updates[name]
                  for i, name in enumerate(("t", "w", "q"))}
        R = state.R @ lie.so3_exp(params["w"])
        q = optax.projections.projection_box(params["q"], lower[None], upper[None])
        q = _mechanism.project(problem.mechanism, q)
        return (GraspBatch(params["t"], R, q, idx), opt_state, key), jnp.mean(E_best)

    def maybe_step(carry, kk):
        def skip(c, _):
            return c, jnp.full((), jnp.nan, c[0].t.dtype)

        return jax.lax.cond(kk < n_active, step, skip, carry, kk)

    (state, opt_state, key), energies = jax.lax.scan(
        maybe_step, (state, opt_state, key), jnp.arange(config.block)
    )
    return state, opt_state, key, energies


def nearest_contacts(problem: GraspProblem, state: GraspBatch) -> GraspBatch:
    """Each contact reassigned to the candidate nearest the object surface (smallest
    |signed distance|) at the current pose, among those of its slot on the same finger
    as its current candidate (palm candidates: the same link) that no earlier contact of
    the grasp has taken.

    With one contact per finger (the default) that is the nearest candidate of the
    finger. With contacts drawn from all candidates (``n_contacts=K``) the finger rule
    and the exclusion keep the contacts where the search spread them: without them all
    K moved to the one candidate nearest the surface, and no grasp was in force closure.
    """
    return _nearest_contacts(problem.jit_view(), state)


@jax.jit
def _nearest_contacts(problem: GraspProblem, state: GraspBatch) -> GraspBatch:
    T_bodies = forward_kinematics(problem.hand, state.q, state.T_world_root())
    cand_x = _points_world(T_bodies, problem.cand_body, problem.cand_points)  # (B, M, 3)
    d = jnp.abs(_geometry.object_sdf(problem.obj, cand_x))  # (B, M)
    B, M = d.shape
    slots = problem.contact_slots  # (K, L), padded past contact_counts
    valid = jnp.arange(slots.shape[1])[None, :] < problem.contact_counts[:, None]
    finger = jnp.asarray(problem.cand_finger or (0,) * M, jnp.int32)  # (M,)
    current = state.contact_idx
    rows = jnp.arange(B)
    taken = jnp.zeros((B, M), bool)
    picks = []
    for k in range(slots.shape[0]):
        sl = slots[k]  # (L,)
        ok = (valid[k][None] & (finger[sl][None] == finger[current[:, k]][:, None])
              & ~taken[:, sl])  # (B, L)
        dk = jnp.where(ok, jnp.take(d, sl, axis=1), jnp.inf)
        new = jnp.where(jnp.any(ok, -1), sl[jnp.argmin(dk, axis=-1)], current[:, k])
        taken = taken.at[rows, new].set(True)
        picks.append(new)
    idx = jnp.stack(picks, -1)
    return GraspBatch(state.t, state.R, state.q, idx.astype(state.contact_idx.dtype))


def optimize(
    problem: GraspProblem,
    state: GraspBatch,
    config: SynthesisConfig,
    key: jax.Array,
    progress: Callable[[int, float], None] | None = None,
) -> tuple[GraspBatch, np.ndarray]:
    """Run the ``config.steps`` search steps, then the ``config.polish_steps`` polish
    steps, in compiled blocks; returns the state and the mean energy of every step (each
    phase's own weights)."""
    opt = optax.scale_by_adam()
    curve = []
    done = 0
    problem = problem.jit_view()
    for phase in _phases(config):
        traced = _traced_phase(phase)
        opt_state = opt.init({"t": state.t, "w": jnp.zeros_like(state.t), "q": state.q})
        k = 0
        while k < phase["steps"]:
            n = min(config.block, phase["steps"] - k)
            if phase.get("nearest"):
                state = _nearest_contacts(problem, state)
            state, opt_state, key, energies = _run_block(
                problem, state, opt_state, key, jnp.asarray(k), jnp.asarray(n), traced,
                _block_settings(config, hold=phase["weights"].hold > 0),
            )
            curve.append(np.asarray(energies)[:n])
            k += n
            done += n
            if progress is not None:
                progress(done, float(curve[-1][-1]))
    return state, np.concatenate(curve)


# ---------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------

# Torsional friction coefficient (metres) of soft-finger contacts: the validation
# protocol's torsional friction 0.02 (MuJoCo's condim 4 torsion is a length).
_TORSION = 0.02

STATUS = ("ok", "not_force_closure", "penetration", "contact_far", "nonfinite")


# Spacing (m) of the core points the final penetration check measures at, whatever the
# optimizer's `SynthesisConfig.core_spacing` (finer spacings are used as they are).
CHECK_CORE_SPACING = 0.006


def _hand_object_penetration(problem, T_bodies, squared: bool = False):
    """(B,) deepest hand-object penetration (m, >= 0) at body poses ``T_bodies``: the
    hand's surface and core samples (``problem.check_cores``) in the object's SDF, and
    all of the object's stored surface samples (2048 by default, not only the
    optimizer's subset: the optimizer can hide links between the points it sees) in the
    hand's primitives. ``squared``: also the sum of squared depths over all samples (B,)
    (smooth, for its gradient)."""
    B = T_bodies.shape[0]
    hb = jnp.take(T_bodies, jnp.asarray(problem.hand_point_body, jnp.int32), axis=1)
    hx = jnp.einsum("bmij,mj->bmi", hb[..., :3, :3], problem.hand_points) + hb[..., :3, 3]
    d_h = jax.nn.relu(-_geometry.object_sdf(problem.obj, hx))
    c = problem.check_cores
    if c is None:
        body, points = problem.core_body, problem.core_points
        radius = problem.core_radius
    else:
        body, points, radius = c.body, c.points, c.radius
    cx = _points_world(T_bodies, body, points)
    d_c = jax.nn.relu(radius[None] - _geometry.object_sdf(problem.obj, cx))
    dense = problem.obj.surface_points
    d_o = jax.nn.relu(-_collision.hand_sdf(problem.geom, T_bodies,
                                           jnp.broadcast_to(dense, (B, *dense.shape))))
    deepest = jnp.maximum(jnp.maximum(jnp.max(d_h, axis=-1), jnp.max(d_c, axis=-1, initial=0.0)),
                          jnp.max(d_o, axis=-1))
    if not squared:
        return deepest
    return deepest, sum(jnp.sum(d * d, axis=-1) for d in (d_h, d_c, d_o))


@partial(jax.jit, static_argnames=("weights",))
def _final_terms(problem, state: GraspBatch, weights: EnergyWeights):
    T = state.T_world_root()
    terms = energy_terms(problem, T, state.q, state.contact_idx, fc_cap=weights.fc_cap)
    terms["total"] = total_energy(terms, weights)
    T_bodies = forward_kinematics(problem.hand, state.q, T)
    idx = state.contact_idx
    bodies = jnp.asarray(problem.cand_body, jnp.int32)[idx]  # (B, K)
    Tb = jnp.take_along_axis(T_bodies, bodies[..., None, None], axis=1)  # (B, K, 4, 4)
    local = problem.cand_points[idx]  # (B, K, 3)
    x = jnp.einsum("bkij,bkj->bki", Tb[..., :3, :3], local) + Tb[..., :3, 3]
    _, n_out = _geometry.object_sdf_and_normal(problem.obj, x)
    return terms, x, -n_out, _hand_object_penetration(problem, T_bodies)


@jax.jit
def _penetration_at(problem, T_world_root, q):
    """(B,) `_hand_object_penetration` at wrist poses (B, 4, 4) and joints (B, n)."""
    return _hand_object_penetration(problem, forward_kinematics(problem.hand, q, T_world_root))


@jax.jit
def _penetration_and_push(problem, T_world_root, q):
    """At wrist poses (B, 4, 4) and joints (B, n): `_hand_object_penetration` (B,) and the
    unit world direction (B, 3) in which translating the whole hand reduces the summed
    squared penetration fastest (zero where nothing penetrates)."""
    def energy(dt):
        T = T_world_root.at[:, :3, 3].add(dt)
        deepest, sq = _hand_object_penetration(
            problem, forward_kinematics(problem.hand, q, T), squared=True)
        return jnp.sum(sq), deepest

    g, deepest = jax.grad(energy, has_aux=True)(jnp.zeros_like(T_world_root[:, :3, 3]))
    n = jnp.linalg.norm(g, axis=-1, keepdims=True)
    push = jnp.where(n > 0, -g / jnp.where(n > 0, n, 1.0), 0.0)
    return deepest, push


def _squeeze_forces(problem, x, n_in, config) -> np.ndarray:
    """(B, K, 3) world contact forces of the squeeze: the most robust internal force
    (`analysis.internal_force`: zero net wrench, deepest in the friction cones) scaled to
    a mean normal force of ``config.squeeze_force``; plain normal forces where the
    contacts admit no internal force.

    Pressing every contact along its normal with the same force leaves a net force on
    the object wherever the normals do not cancel: measured, the free 0.1 kg object was
    pushed out of the hand during the squeeze in most failed validations.
    """
    from . import analysis, contact

    model = problem.contact_model
    gamma = _TORSION if model == "soft_finger" else None
    f, t = analysis.internal_force(x, n_in, config.mu, model=model, gamma=gamma)
    K = x.shape[1]
    with jax.enable_x64(True):
        R = np.asarray(contact.contact_rotations(jnp.asarray(n_in, jnp.float64)))  # (B, K, 3, 3)
    m = f.shape[-1]
    f3 = f[..., :3] if m >= 3 else np.concatenate([np.zeros(f.shape[:-1] + (2,)), f], -1)
    fw = np.einsum("bkij,bkj->bki", R, f3) * (K * config.squeeze_force)
    plain = config.squeeze_force * np.asarray(n_in)
    ok = np.isfinite(t) & (t > 0) & np.all(np.isfinite(fw), axis=(-1, -2))
    return np.where(ok[:, None, None], fw, plain)


_jit_point_jacobians_at = jax.jit(point_jacobians_at)


def _pregrasp_and_squeeze(problem, state, x, n_in, config):
    hand = problem.hand
    bodies = np.asarray(problem.cand_body)[np.asarray(state.contact_idx)]  # (B, K)
    B, K = bodies.shape
    q = np.asarray(state.q)
    T = np.asarray(state.T_world_root())
    q_pre = np.empty_like(q)
    q_sq = np.empty_like(q)
    kp = servo_stiffness(hand)
    lower, upper = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    f_sq = _squeeze_forces(problem, np.asarray(x, np.float64), np.asarray(n_in, np.float64), config)
    # One batched call (bodies are data): a per-grasp contact_jacobians with static
    # bodies re-traced for every new contact assignment (3 s per 64 grasps).
    J_all = np.asarray(_jit_point_jacobians_at(hand, q, bodies, np.asarray(x, q.dtype), T))
    mech = problem.mechanism
    if mech is not None:  # underactuated: move along the free-space curves
        kz = _mechanism.reduced_stiffness(mech, kp)
    for b in range(B):  # small per-grasp linear algebra
        Jl = J_all[b, :, :3, :]  # (K, 3, n)
        A = np.einsum("ki,kin->kn", n_in[b], Jl)  # normal rows: d(normal motion)/dq
        tau = np.einsum("kin,ki->n", Jl, f_sq[b])
        open_rows = -config.pregrasp_distance * np.ones(K)
        if mech is None:
            q_pre[b] = np.clip(q[b] + np.linalg.pinv(A) @ open_rows, lower, upper)
            q_sq[b] = np.clip(q[b] + tau / kp, lower, upper)
        else:
            # The same rules in the reduced coordinates z (free joints, actuator
            # lengths): dq = T dz, generalized forces T^T tau, servo stiffness along z.
            Tz = _mechanism.tangent(mech, q[b])
            z = _mechanism.reduced(mech, q[b])
            dz_open = np.linalg.pinv(A @ Tz) @ open_rows
            q_pre[b] = np.clip(_mechanism.expand(mech, z + dz_open), lower, upper)
            q_sq[b] = np.clip(_mechanism.expand(mech, z + (Tz.T @ tau) / kz),
                              lower, upper)
    return q_pre, q_sq


# Pre-grasp repair (`_pregrasp_retreat`): wrist moves tried (m) and, if none clears the
# object, the fraction of the finger opening kept.
_RETREATS = (0.0025, 0.005, 0.01, 0.02, 0.04)
_OPENINGS = (1.0, 0.5, 0.25, 0.0)


def _pregrasp_retreat(problem, T, q, q_pre, config):
    """Move the pre-grasp out of the object where opening the fingers left it inside.

    Opening the fingers along the contact normals can swing other links (a proximal
    phalanx, the thumb's base) into the object, and the palm may touch it already at
    the grasp. A pre-grasp that starts inside the object kicks the free object away as
    physics resolves the overlap: measured on Menagerie Shadow, 128 grasps each, 3 (mustard
    bottle) and 8 (soup can) pre-grasps penetrated MuJoCo's hull by 0.5-12 mm, and 1 of
    those 11 held. With this repair, Menagerie Shadow on the 11 shared meshes (64 grasps
    each, seed 1, same grasps both ways): 31 of 704 pre-grasps changed, pre-grasps over
    1 mm in MuJoCo 28 -> 4, held raw 383 -> 392 (9 gained, none lost; exact McNemar p =
    0.004). Where the pre-grasp penetrates by more than ``config.max_penetration``,
    the wrist is translated along the direction that reduces the summed squared
    penetration fastest (`_penetration_and_push`), by the smallest of `_RETREATS` that
    clears it; where none does at the full opening, the opening is scaled down by
    `_OPENINGS` (a finger wrapped round the object opens into it). The least
    penetrating pre-grasp tried is kept where nothing clears.

    Args:
        T: (B, 4, 4) grasp wrist poses; q, q_pre: (B, n) grasp and pre-grasp joints.

    Returns:
        (pre-grasp wrist translations (B, 3), joints (B, n), penetration (B,) m,
        retreat (B,) m).
    """
    dtype = problem.hand.joint_twists.dtype
    view = problem.jit_view()
    B = T.shape[0]

    def measure(shift, qq, push=False):
        # The forward query alone unless the direction is needed: the gradient's program
        # is compiled only for runs where some pre-grasp penetrates.
        Td = T.copy()
        Td[:, :3, 3] = T[:, :3, 3] + shift
        args = (view, jnp.asarray(Td, dtype), jnp.asarray(qq, dtype))
        if not push:
            return np.asarray(_penetration_at(*args), np.float64)
        pen, d = _penetration_and_push(*args)
        return np.asarray(pen, np.float64), np.asarray(d, np.float64)

    tol = config.max_penetration
    best_q, best_shift = q_pre.copy(), np.zeros((B, 3))
    best_pen = measure(best_shift, best_q)

    def consider(shift, qs, pen):
        nonlocal best_q, best_shift, best_pen
        # Only pre-grasps still above tol change: the first (least) move that clears one
        # is kept; until then, the least penetrating.
        take = (best_pen > tol) & (pen < best_pen)
        best_pen = np.where(take, pen, best_pen)
        best_q = np.where(take[:, None], qs, best_q)
        best_shift = np.where(take[:, None], shift, best_shift)

    for s in _OPENINGS:
        bad = best_pen > tol
        if not bad.any():
            break
        qs = q + s * (q_pre - q)
        if problem.mechanism is not None:  # back onto the free-space curves
            qs = _mechanism.expand(problem.mechanism,
                                   _mechanism.reduced(problem.mechanism, qs))
        qs = np.where(bad[:, None], qs, best_q)
        pen, push = measure(np.zeros((B, 3)), qs, push=True)
        consider(np.zeros((B, 3)), qs, pen)
        for r in _RETREATS:
            if not (best_pen > tol).any():
                break
            consider(r * push, qs, measure(r * push, qs))
    return (T[:, :3, 3] + best_shift, best_q, best_pen,
            np.linalg.norm(best_shift, axis=-1))


def finalize(problem: GraspProblem, state: GraspBatch, config: SynthesisConfig) -> dict[str, np.ndarray]:
    """Exact checks, statuses, pre-grasp/grasp/squeeze qpos for a batch (NumPy out)."""
    from . import analysis

    terms, x, n_in, pen = jax.device_get(_final_terms(problem.jit_view(), state, config.weights))
    x, n_in = np.asarray(x), np.asarray(n_in)
    model = problem.contact_model
    gamma = _TORSION if model == "soft_finger" else None
    fc = analysis.is_force_closure(x, n_in, config.mu, model=model, gamma=gamma)
    eps = analysis.ferrari_canny(x, n_in, config.mu, norm="L1", model=model, gamma=gamma)
    dist = np.max(np.abs(terms["contact_sdf"]), axis=-1)
    q_pre, q_sq = _pregrasp_and_squeeze(problem, state, x, n_in, config)
    T = np.asarray(state.T_world_root())
    wrist = np.concatenate([T[:, :3, 3], np.asarray(lie.quat_from_matrix(jnp.asarray(T[:, :3, :3])))], -1)
    t_pre, q_pre, pen_pre, retreat = _pregrasp_retreat(problem, T, np.asarray(state.q), q_pre, config)
    wrist_pre = np.concatenate([t_pre, wrist[:, 3:]], -1)
    q = np.asarray(state.q)
    finite = np.isfinite(terms["total"]) & np.all(np.isfinite(q), -1) & np.all(np.isfinite(wrist), -1)
    status = np.where(
        ~finite, 4,
        np.where(pen > config.max_penetration, 2,
                 np.where(dist > config.max_contact_distance, 3, np.where(~fc, 1, 0))),
    ).astype(np.int8)
    out = {
        "pregrasp_qpos": np.concatenate([wrist_pre, q_pre], -1),
        "grasp_qpos": np.concatenate([wrist, q], -1),
        "squeeze_qpos": np.concatenate([wrist, q_sq], -1),
        "status": status,
        "fc_exact": fc,
        "epsilon_l1": eps,
        "max_penetration": pen,
        "pregrasp_penetration": pen_pre,
        "pregrasp_retreat": retreat,
        "max_contact_distance": dist,
        "metric": np.asarray(terms["metric"]),
        "contact_points": x,
        "contact_normals": n_in,
        "contact_idx": np.asarray(state.contact_idx),
        # The hand body of every contact (into hand.body_names): what physics-side tools
        # (`jaxgrasp.validate.servo_squeeze`) need to find the contact links.
        "contact_body": np.asarray(problem.cand_body, np.int64)[np.asarray(state.contact_idx)],
    }
    for k in TERMS + ("total",):
        out[f"energy/{k}"] = np.asarray(terms[k])
    return out


# ---------------------------------------------------------------------------------------
# The whole run
# ---------------------------------------------------------------------------------------


class _Progress:
    """A dependency-free progress line (stderr), with the live mean energy."""

    def __init__(self, total: int, label: str, stream=sys.stderr, enabled: bool = True):
        self.total, self.label, self.stream, self.enabled = total, label, stream, enabled
        self.t0 = time.time()

    def __call__(self, done: int, energy: float) -> None:
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        bar = "#" * int(30 * frac)
        el = time.time() - self.t0
        eta = el / frac - el if frac > 0 else float("nan")
        self.stream.write(
            f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  E={energy:9.4f}  "
            f"{el:6.1f}s elapsed, ~{eta:5.1f}s left"
        )
        if done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def synthesize(
    hand_spec: Any,
    obj: Any,
    config: SynthesisConfig = SynthesisConfig(),
    *,
    progress: bool = True,
    checkpoint: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Synthesize ``config.num`` grasps; returns per-grasp arrays and run information.

    Candidates are optimized in chunks of ``config.batch_size`` (the last chunk padded, so
    every chunk has the same compiled shape). Deterministic given ``config.seed``: chunk
    ``c`` depends only on the seed and ``c``.

    Args:
        checkpoint: optional ``.npz`` path. After each chunk the finished chunks are
            written there (atomically); a later call with the same hand, object and
            config loads them and computes only the missing chunks, with results
            identical to an uninterrupted run. A checkpoint from other settings is an
            error (`CheckpointMismatch`), never silently mixed in.
    """
    problem, info = build_problem(hand_spec, obj, config)
    _warn_closed_loops(problem.hand)
    B = min(config.batch_size, config.num)
    n_chunks = math.ceil(config.num / B)
    run_key = _run_key(hand_spec, problem, config)
    done: dict[int, tuple[dict[str, np.ndarray], np.ndarray]] = {}
    if checkpoint is not None:
        done = _load_checkpoint(checkpoint, run_key, n_chunks)
        if done and progress:
            sys.stderr.write(
                f"resuming: {len(done)} of {n_chunks} chunks loaded from {os.fspath(checkpoint)}\n"
            )
    resumed = sorted(done)
    results: list[dict[str, np.ndarray]] = []
    curves = []
    t_start = time.time()
    for c in range(n_chunks):
        if c in done:
            results.append(done[c][0])
            curves.append(done[c][1])
            continue
        state = initialize(problem, info, B, config, seed=config.seed * 100003 + c)
        key = jax.random.key(config.seed * 100003 + c)
        bar = _Progress(config.steps + config.polish_steps, f"chunk {c + 1}/{n_chunks}", enabled=progress)
        state, curve = optimize(problem, state, config, key, progress=bar)
        results.append(finalize(problem, state, config))
        curves.append(np.asarray(curve))
        done[c] = (results[-1], curves[-1])
        if checkpoint is not None:
            _save_checkpoint(checkpoint, run_key, done)
    out = {k: np.concatenate([r[k] for r in results])[: config.num] for k in results[0]}
    if "contact_body" not in out:  # chunks from a checkpoint written before it existed
        out["contact_body"] = np.asarray(problem.cand_body, np.int64)[out["contact_idx"]]
    out["energy_curve"] = np.stack(curves)
    out["info"] = {
        "seconds": time.time() - t_start,
        "approach": info["approach"].tolist(),
        "grasp_centre": info["grasp_centre"].tolist(),
        "config": _config_dict(config),
        "resumed_chunks": resumed,
    }
    out["problem"] = problem
    return out


class CheckpointMismatch(ValueError):
    """A synthesis checkpoint was written by a run with other settings."""


def _run_key(hand_spec: Any, problem: GraspProblem, config: SynthesisConfig) -> str:
    """Content key of a run: hand, object and every setting (JSON, hashed)."""
    import hashlib
    import json

    o = problem.obj
    hand = hand_spec if isinstance(hand_spec, str) else problem.hand.source
    ident = {
        "hand": str(hand),
        "joints": list(problem.hand.joint_names),
        "object": [o.kind, o.source, o.scale, o.mesh_hash,
                   np.asarray(o.params).round(12).tolist(), np.asarray(o.pose).round(12).tolist()],
        "config": _config_dict(config),
        "format": 2,  # 2: pre-grasps retreat out of the object (_pregrasp_retreat)
    }
    blob = json.dumps(ident, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()


def _save_checkpoint(path, run_key: str, done: dict) -> None:
    from ._util import atomic_open

    arrays: dict[str, np.ndarray] = {"__key__": np.array(run_key),
                                     "__chunks__": np.array(sorted(done), np.int64)}
    for c, (res, curve) in done.items():
        for k, v in res.items():
            arrays[f"c{c}/{k}"] = np.asarray(v)
        arrays[f"c{c}/__curve__"] = np.asarray(curve)
    with atomic_open(os.fspath(path)) as fh:
        np.savez(fh, **arrays)


def _load_checkpoint(path, run_key: str, n_chunks: int) -> dict:
    path = os.fspath(path)
    if not os.path.exists(path):
        return {}
    try:
        with np.load(path, allow_pickle=False) as z:
            key = str(z["__key__"])
            chunks = [int(c) for c in z["__chunks__"]]
            if key != run_key:
                raise CheckpointMismatch(
                    f"checkpoint {path!r} was written by a run with another hand, object "
                    "or settings; delete it to start over, or rerun with the settings "
                    "that wrote it"
                )
            done = {}
            for c in chunks:
                if c >= n_chunks:
                    continue
                pre = f"c{c}/"
                res = {k[len(pre):]: z[k] for k in z.files
                       if k.startswith(pre) and k != pre + "__curve__"}
                done[c] = (res, z[pre + "__curve__"])
            return done
    except CheckpointMismatch:
        raise
    except Exception as e:  # truncated or foreign file
        raise ValueError(
            f"could not read synthesis checkpoint {path!r} ({type(e).__name__}: {e}); "
            "delete it to start over"
        ) from None


class ClosedLoopWarning(UserWarning):
    """The hand has closed kinematic loops that synthesis does not enforce."""


def _warn_closed_loops(hand: HandModel) -> None:
    """Warn when the hand's MJCF closes kinematic loops the energy cannot enforce.

    Body-to-body ``connect`` loops are enforced by the energy's ``couplings`` term;
    ``weld`` loops (and connects to sites) are not, so a synthesized posture may break
    them and MuJoCo closes them again when the grasp is validated, which moves the
    fingers off the object. Measured without the term: the Menagerie Robotiq 2F-85
    (``connect`` four-bar linkages) held 0 of 32 candidates on the soup can.
    """
    loops = [c.name for c in hand.couplings
             if c.kind == "weld" or (c.kind == "connect" and not c.bodies)]
    if loops:
        warnings.warn(
            f"hand {hand.name!r} has closed kinematic loops ({', '.join(loops)}) that "
            "synthesis does not enforce: its postures may break them, MuJoCo closes "
            "them again in validation, and few grasps will hold. For a two-finger "
            "gripper without loops use the built-in 'parallel_jaw'.",
            ClosedLoopWarning,
            stacklevel=3,
        )


def _config_dict(config: SynthesisConfig) -> dict[str, Any]:
    d = dataclasses.asdict(config)
    return d
