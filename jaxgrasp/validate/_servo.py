"""Servo-aware squeeze targets: add the joint motion the hand's own servos need to reach
the contacts.

Synthesis plans the grasp kinematically: at ``grasp_qpos`` the contact links touch the
object. Position servos do not get there. Over the protocol's approach (pre-grasp ->
grasp in 0.4 s) they lag the moving target, and joint friction (Shadow: ``frictionloss``
0.01 Nm against gains of 0.5-1 Nm/rad, a dead band of ~1 degree per joint) stops them
short; a mesh link is also optimized as its bounding primitive (by default), a few
millimetres larger than the mesh MuJoCo collides. Measured with
``experiments/failure_modes.py``
(128 candidates per hand/object), the contact links stop 2.5 mm (Menagerie Allegro) and
4 mm (Shadow, p90 8 mm) short of the object after the approach. They then reach it
during the squeeze, one after the other, and the free 0.1 kg object is pushed away by
the first before the others arrive: that is where 60-75% of the failed grasps lose
the object.

`servo_squeeze` measures those gaps in the validation scene itself and moves the squeeze
target by the joint step that closes them. Per grasp, ``iters`` times: roll out the
protocol's approach in C MuJoCo with the object moved out of reach, take the joint
configuration the servos reach, measure each contact link's distance to the object there
(``mj_geomDistance`` on the scene's collision geoms), and step the approach target by the
least-squares joint motion that closes every gap along its normal (the pseudo-inverse of
the stacked normal rows of ``mj_jac`` at the closest points). The pre-grasp, the grasp
and the wrist are unchanged, so the penetration reported at the grasp keeps its meaning.

The squeeze's force is then put where the links really touch (``forces="measured"``, the
default). The planned contact points are candidates on the links, 3-4 mm (median; p90
7-11 mm) from where MuJoCo's collision geoms are nearest the object, with normals 3-6
degrees apart (median; p90 14-23), so the planned internal force is not internal there.
After the corrected approach, the links' closest points (``mj_geomDistance``) become the
contacts, and the squeeze is ``target + K_p^-1 J^T f`` with ``f`` the most robust internal
force on them (`jaxgrasp.analysis.internal_force`, the rule synthesis uses), with the
file's mean normal force. Where they admit no internal force (``servo/force_margin`` <= 0,
12% of the grasps measured below; they held 11% in physics against 75% for the rest),
the planned squeeze is kept, shifted as with ``forces="planned"``: ``squeeze_qpos +
(target - grasp_qpos)``. Measured with `experiments/squeeze_forces.py --synthesize` (1,344
grasps: Menagerie Allegro, Shadow, LEAP on the soup can and the mustard bottle, three
seeds), held raw planned -> measured: pooled 67.6 -> 69.6% (grasps held by only one of
the two: 31 planned, 57 measured; exact McNemar p = 0.007); Allegro 73.4 -> 76.6%,
Shadow 56.0 -> 54.9% (15 vs 11, within noise), LEAP 67.7 -> 70.8%. It costs one more
free approach per grasp (~12 ms).

An underactuated hand (`jaxgrasp.mechanism`: passive joints no servo drives) takes
these joint steps along its free-space motion, in its reduced coordinates.

It needs the contact links of each grasp (``contact_body``, written by
`jaxgrasp.synthesis.synthesize`'s output and the CLI).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ._protocol import make_plan
from ._scene import HAND_PREFIX, build_scene

__all__ = ["servo_squeeze"]

_OUT_OF_REACH = 10.0  # m the object is moved away for the free approach
_MAX_GAP = 0.02  # m: links farther than this after the approach are left alone


def _link_geoms(scene) -> dict[int, list[int]]:
    m = scene.model
    obj = set(scene.obj_geoms.tolist())
    out: dict[int, list[int]] = {}
    for g in range(m.ngeom):
        if g in obj or not (int(m.geom_contype[g]) | int(m.geom_conaffinity[g])):
            continue
        out.setdefault(int(m.geom_bodyid[g]), []).append(g)
    return out


def _body_ids(scene, hand_body_names) -> np.ndarray:
    import mujoco

    m = scene.model
    ids = []
    for i, name in enumerate(hand_body_names):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, HAND_PREFIX + name)
        ids.append(b if b >= 0 else int(scene.hand_bodies[i]))
    return np.asarray(ids, np.int64)


def _free_approach(scene, plan, d) -> None:
    """The protocol's approach segment in ``d`` with the object out of reach."""
    import mujoco

    from ._mujoco import _drive, _reset

    _reset(scene, plan, 0, d)
    a = scene.obj_qadr
    d.qpos[a:a + 3] += _OUT_OF_REACH
    mujoco.mj_forward(scene.model, d)
    _drive(scene, plan, 0, d, range(scene.protocol.n_waypoints))


def _closest(scene, dk, bodies, link_geoms, hdof):
    """The contact links' closest approach to the object in the kinematic state dk.

    Returns (gaps (k,), object points (k, 3), inward normals (k, 3) (hand -> object),
    point Jacobians (k, 3, n) of the hand points over the hand's joints) for the links
    within `_MAX_GAP`.
    """
    import mujoco

    m = scene.model
    obj = scene.obj_geoms.tolist()
    gaps, pts, nrm, jac = [], [], [], []
    for b in bodies:
        best, fr_best = np.inf, None
        for g in link_geoms.get(int(b), []):
            for o in obj:
                fr = np.zeros(6)
                dist = mujoco.mj_geomDistance(m, dk, g, o, 2 * _MAX_GAP, fr)
                if dist < best:
                    best, fr_best = dist, fr.copy()
        if fr_best is None or not np.isfinite(best) or best >= _MAX_GAP:
            continue  # (mj_geomDistance returns its distmax for anything farther)
        n = fr_best[3:] - fr_best[:3]  # hand point -> object point
        nn = np.linalg.norm(n)
        if nn < 1e-12:
            continue
        n = n / nn if best > 0 else -n / nn  # penetrating: fromto points the other way
        jp = np.zeros((3, m.nv))
        mujoco.mj_jac(m, dk, jp, None, fr_best[:3], int(b))
        gaps.append(best)
        pts.append(fr_best[3:])
        nrm.append(n)
        jac.append(jp[:, hdof])
    k, n_dof = len(gaps), len(hdof)
    return (np.asarray(gaps), np.asarray(pts).reshape(k, 3), np.asarray(nrm).reshape(k, 3),
            np.asarray(jac).reshape(k, 3, n_dof))


def _along_curves(mech, kz, q):
    """tau (n,) -> the joint offset at which an underactuated hand's servos apply tau
    from q, moving along its free-space curves (`jaxgrasp.mechanism`)."""
    from .. import mechanism as _mech

    T = _mech.tangent(mech, q)

    def to_dq(tau):
        return _mech.expand(mech, _mech.reduced(mech, q) + T.T @ tau / kz) - q

    return to_dq


def _measured_squeeze(x, n_in, J, kp, mu, force, torsion, to_dq=None):
    """Joint offset (n,) at which the servos apply the most robust internal force on the
    measured contacts (x, n_in (k, 3), hand-point Jacobians J (k, 3, n)) with a mean
    normal force of ``force``, and that force's cone margin t* (-inf: none exists).
    The rule of `jaxgrasp.synthesis` (soft-finger contacts below 3 contacts), applied to
    where MuJoCo's collision geometry touches instead of the planned contact points."""
    from .. import analysis, contact

    k = len(x)
    if k < 2:
        return None, -np.inf
    model = "soft_finger" if k < 3 else "point_friction"
    gamma = torsion if model == "soft_finger" else None
    f, t = analysis.internal_force(x[None], n_in[None], mu, model=model, gamma=gamma)
    t = float(t[0])
    if not (np.isfinite(t) and t > 0 and np.all(np.isfinite(f))):
        return None, t if np.isfinite(t) else -np.inf
    import jax
    import jax.numpy as jnp

    with jax.enable_x64(True):  # contact frames (z along n_in), as synthesis builds them
        R = np.asarray(contact.contact_rotations(jnp.asarray(n_in, jnp.float64)))
    fw = np.einsum("kij,kj->ki", R, f[0][:, :3]) * (k * force)  # world forces on the object
    tau = np.einsum("kin,ki->n", J, fw)
    return (tau / kp if to_dq is None else to_dq(tau)), t


def servo_squeeze(
    gs: Any,
    *,
    iters: int = 2,
    convex_method: str | None = None,
    noslip_iterations: int = 2,
    forces: str = "measured",
    mu: float | None = None,
    squeeze_force: float | None = None,
    protocol: Any = None,
) -> Any:
    """Return a copy of a `GraspSet` whose squeeze targets include the servo gap.

    Args:
        gs: a `jaxgrasp.io.GraspSet` with a ``contact_body`` extra (N, K): the hand body
            index (into ``load_hand(gs.hand).body_names``) of every contact.
        iters: rollout + correction rounds per grasp (2 closes the measured gaps to
            ~0.3 mm mean; each costs one 100-step approach).
        convex_method, noslip_iterations: as for `validate_grasps` (the scene; by
            default the collision shape the grasps were synthesized against).
        forces: where the squeeze's force comes from. ``"measured"`` (default): after
            the corrected approach, the contact links' closest points to the object in
            MuJoCo (``mj_geomDistance``) are the contacts; the squeeze is the corrected
            target plus ``K_p^-1 J^T f`` of the most robust internal force on them
            (`jaxgrasp.analysis.internal_force`, mean normal force ``squeeze_force``);
            where they admit none (margin <= 0, fewer than 2 links near) the planned
            squeeze is kept, shifted as with ``"planned"``. ``"planned"``: the file's
            squeeze (planned contacts) shifted by the servo correction.
        mu, squeeze_force: friction and mean normal force (N) of the measured squeeze
            (default: the file's synthesis settings, else 0.6 and 3.0).
        protocol: the validation's `Protocol` (default DexGraspBench's), whose
            approach is rolled out.

    Returns:
        A new `GraspSet`: ``squeeze_qpos`` changed (clipped to the joint limits),
        ``servo/gap`` (N,) the mean gap of the contact links after the uncorrected
        approach (m; NaN where none was within 2 cm), ``servo/force_margin`` (N,) the
        internal-force cone margin t* on the measured contacts (-inf: none exists; NaN:
        not measured), ``servo/measured`` (N,) whether the measured squeeze was used,
        stale ``valid/*`` labels dropped, and ``meta["servo_squeeze"]``. Grasps with
        non-finite poses are left as they are (gap NaN).
    """
    import mujoco

    from ..hand import load_hand
    from ..io import GraspSet

    if not isinstance(gs, GraspSet):
        raise TypeError(f"servo_squeeze takes a GraspSet, got {type(gs).__name__}")
    if "contact_body" not in gs.extras:
        raise ValueError(
            "servo_squeeze needs the contact links of each grasp: the grasp file has no "
            "'contact_body' field (files from jaxgrasp synthesize carry it; for other "
            "grasps pass extras={'contact_body': (N, K) hand body indices})"
        )
    if iters < 1:
        raise ValueError(f"iters must be >= 1, got {iters}")
    if forces not in ("measured", "planned"):
        raise ValueError(f"forces must be 'measured' or 'planned', got {forces!r}")
    settings = gs.meta.get("settings") or {}
    mu = float(settings.get("mu", 0.6) if mu is None else mu)
    squeeze_force = float(settings.get("squeeze_force", 3.0) if squeeze_force is None
                          else squeeze_force)
    if not (mu > 0 and squeeze_force > 0):
        raise ValueError(f"mu and squeeze_force must be positive, got {mu}, {squeeze_force}")
    hand = load_hand(gs.hand)
    # An underactuated hand moves along its free-space curves (`jaxgrasp.mechanism`):
    # joint steps are taken in its reduced coordinates z, dq = T dz.
    from .. import mechanism as _mech

    mech = _mech.free_motion(hand)
    contact_body = np.asarray(gs.extras["contact_body"])
    N = len(gs)
    if contact_body.ndim != 2 or contact_body.shape[0] != N:
        raise ValueError(f"contact_body must be (N={N}, K), got {contact_body.shape}")
    if contact_body.size and (contact_body.min() < 0 or contact_body.max() >= hand.n_bodies):
        raise ValueError(
            f"contact_body holds body indices outside 0..{hand.n_bodies - 1} of hand {gs.hand!r}"
        )
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    sq = gs.squeeze_qpos.copy()
    gap0 = np.full(N, np.nan)
    margin = np.full(N, np.nan)
    measured = np.zeros(N, bool)
    from ..hand import servo_stiffness
    from ..synthesis import _TORSION

    kp = servo_stiffness(hand)
    kz = _mech.reduced_stiffness(mech, kp) if mech is not None else None

    def step(q, dz):  # q (n,) on the curves, moved by dz along them
        return _mech.expand(mech, _mech.reduced(mech, q) + dz)
    t0 = time.perf_counter()
    groups: dict[tuple[str, float], list[int]] = {}
    for i, (path, scale) in enumerate(zip(gs.obj_path, gs.obj_scale)):
        groups.setdefault((str(path), float(scale)), []).append(i)
    if convex_method is None:
        from . import collision_method

        convex_method = collision_method(gs)
    for (path, scale), idx in groups.items():
        scene = build_scene(gs.hand, path, scale, noslip_iterations=noslip_iterations,
                            convex_method=convex_method,
                            **({} if protocol is None else {"protocol": protocol}))
        m = scene.model
        d, dk = mujoco.MjData(m), mujoco.MjData(m)
        link_geoms = _link_geoms(scene)
        body_ids = _body_ids(scene, hand.body_names)
        hdof = np.asarray(scene.hand_dadr)
        ha = np.asarray(scene.hand_qadr)
        for i in idx:
            rows = (gs.pregrasp_qpos[i], gs.grasp_qpos[i], sq[i], gs.obj_pose[i])
            if not all(np.all(np.isfinite(r)) for r in rows):
                continue  # a non-finite candidate (synthesis status 4) keeps its squeeze
            bodies = np.unique(body_ids[contact_body[i]])
            rows_i = [i]
            ref = make_plan(scene, gs.pregrasp_qpos[rows_i], gs.grasp_qpos[rows_i],
                            sq[rows_i], gs.obj_pose[rows_i])
            target = gs.grasp_qpos[i].copy()
            # iters corrections; the measured squeeze looks once more, after the last.
            for it in range(iters + (forces == "measured")):
                plan = ref if it == 0 else make_plan(
                    scene, gs.pregrasp_qpos[rows_i], target[None], sq[rows_i],
                    gs.obj_pose[rows_i])
                _free_approach(scene, plan, d)
                dk.qpos[:] = ref.grasp_qpos[0]  # wrist and object as planned
                dk.qpos[ha] = d.qpos[ha]  # joints where the servos stopped
                mujoco.mj_forward(m, dk)
                gaps, x, n_in, J = _closest(scene, dk, bodies, link_geoms, hdof)
                if it == 0 and len(gaps):
                    gap0[i] = float(gaps.mean())
                if not np.all(np.isfinite(d.qpos[ha])):
                    break
                if it == iters:  # forces == "measured": at the corrected approach
                    to_dq = (None if mech is None
                             else _along_curves(mech, kz, target[7:].copy()))
                    dq_f, margin[i] = _measured_squeeze(x, n_in, J, kp, mu, squeeze_force,
                                                        _TORSION, to_dq)
                    if dq_f is not None:
                        measured[i] = True
                        sq[i, 7:] = np.clip(target[7:] + dq_f, lo, hi)
                    break
                if not len(gaps):
                    break
                A = np.einsum("ki,kin->kn", n_in, J)  # normal rows
                if mech is None:
                    dq = np.linalg.pinv(A, rcond=1e-3) @ gaps
                    target[7:] = np.clip(target[7:] + dq, lo, hi)
                else:
                    Tz = _mech.tangent(mech, target[7:])
                    dz = np.linalg.pinv(A @ Tz, rcond=1e-3) @ gaps
                    target[7:] = np.clip(step(target[7:], dz), lo, hi)
            if not measured[i]:
                if mech is None:
                    sq[i, 7:] = np.clip(sq[i, 7:] + (target[7:] - gs.grasp_qpos[i, 7:]),
                                        lo, hi)
                else:
                    dz = _mech.reduced(mech, target[7:] - gs.grasp_qpos[i, 7:])
                    sq[i, 7:] = np.clip(step(sq[i, 7:], dz), lo, hi)
    extras = {k: v for k, v in gs.extras.items() if not k.startswith("valid/")}
    extras["servo/gap"] = gap0
    extras["servo/force_margin"] = margin
    extras["servo/measured"] = measured
    meta = dict(gs.meta)
    meta["servo_squeeze"] = {
        "iters": int(iters),
        "forces": forces,
        "mu": mu,
        "squeeze_force": squeeze_force,
        "measured": int(measured.sum()),
        "mean_gap_before_m": float(np.nanmean(gap0)) if np.isfinite(gap0).any() else None,
        "seconds": time.perf_counter() - t0,
    }
    meta.pop("validation", None)
    return dataclasses.replace(gs, squeeze_qpos=sq, extras=extras, meta=meta)
