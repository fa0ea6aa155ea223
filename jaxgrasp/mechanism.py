"""Free-space motion of underactuated hands: where passive joints sit, touching nothing.

Most hands drive every joint with a position servo (directly, through a coupling tendon
or a joint equality), so any joint vector inside the limits is one the servos can hold.
An underactuated hand has *passive* joints that no actuator drives: the Robotiq 2F-85's
four-bar linkage (one tendon actuator on the two drivers; the coupler, spring link and
follower joints are closed by ``connect`` equalities, a weak spring and joint limits).
MuJoCo puts such joints where springs, limits and loop constraints balance, and a grasp
posture that sets them freely is one the hand cannot take: measured on the 2F-85 and
the soup can, the synthesized postures had the fingers elsewhere than where physics
closed them (0 of 32 grasps held, 0 links in contact after the squeeze).

`free_motion` measures that motion in MuJoCo itself. Each actuator's control is swept
slowly over its range with gravity and contacts off, the others held at the reference
posture, and the settled joint vector is recorded against the actuator's length
``s = coef @ q`` (linear in the joints for joint and fixed-tendon transmissions). The
joints each sweep moves form that actuator's group; groups must be disjoint (the motion
is then a product of one-parameter curves). `project` maps any joint vector onto those
curves: the group's joints become the recorded posture at its own ``s``, interpolated
linearly (so ``coef @ project(q) == coef @ q`` inside the swept range), the other joints
are left as they are.

A joint that follows a servoed one through a joint equality, without a servo of its
own (``q_f = poly(q_leader)``: a coupled distal joint), is not passive, but it is not
servoed either: a joint-by-joint squeeze would move it by ``tau / 1`` and leave the
leader's servo short of the torque the follower's link needs. The leader's sweep moves
it, so it joins the leader's group like a passive joint (`unservoed_joints`). A hand
whose every joint has a servo of its own has no mechanism (None), and every function
here is then the identity: nothing changes for fully actuated hands.

Reduced coordinates ``z`` (numpy, for the per-grasp linear algebra of pre-grasps and
squeezes) are the joints outside every group followed by one ``s`` per group;
`tangent` is ``dq/dz`` and `reduced_stiffness` the servo stiffness along ``z``.
"""

from __future__ import annotations

import copy
import functools
import warnings
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Mechanism",
    "passive_joints",
    "unservoed_joints",
    "free_motion",
    "project",
    "reduced",
    "expand",
    "tangent",
    "reduced_stiffness",
]

_N_SAMPLES = 41  # control values per sweep
_SETTLE_STEPS = (25, 1000)  # min / max physics steps per control value
_SETTLE_QVEL = 1e-4  # rad/s (m/s): settled


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Mechanism:
    """One-parameter free-space curves of a hand's actuator groups.

    Array leaves (G groups, N samples, n joints):
        coef: (G, n) actuator length per unit joint motion: ``s_g = coef[g] @ q``.
        s_grid: (G, N) increasing actuator lengths of the samples.
        q_grid: (G, N, n) settled joint vectors at those lengths (only the group's
            joints are used).
        stiffness: (G,) the actuator's position stiffness along ``s`` (``-biasprm[1]``,
            force per unit length).
    Static:
        groups: joint indices each group sets; actuators: the actuator names.
    """

    coef: jax.Array
    s_grid: jax.Array
    q_grid: jax.Array
    stiffness: jax.Array
    groups: tuple[tuple[int, ...], ...] = field(metadata=dict(static=True))
    actuators: tuple[str, ...] = field(metadata=dict(static=True))

    @property
    def n_joints(self) -> int:
        return int(self.coef.shape[-1])

    @property
    def free(self) -> tuple[int, ...]:
        """Joints outside every group (left as they are by `project`)."""
        taken = {j for g in self.groups for j in g}
        return tuple(j for j in range(self.n_joints) if j not in taken)


def _actuator_coefficients(m, d, hand_qadr: np.ndarray) -> np.ndarray:
    """(nu, n) d(actuator length)/d(hand joint), exact for joint and fixed-tendon
    transmissions (which are linear)."""
    import mujoco

    def lengths(qpos):
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        mujoco.mj_transmission(m, d)
        return d.actuator_length.copy()

    L0 = lengths(m.qpos0)
    out = np.zeros((m.nu, len(hand_qadr)))
    for j, a in enumerate(hand_qadr):
        qp = m.qpos0.copy()
        qp[a] += 1.0
        out[:, j] = lengths(qp) - L0
    out[np.abs(out) < 1e-12] = 0.0
    return out


def passive_joints(hand) -> np.ndarray:
    """(n,) bool: joints that no actuator drives, directly, through a coupling tendon,
    or through a joint equality with a driven joint."""
    driven = ~unservoed_joints(hand)
    eqs = [c.joints for c in hand.couplings
           if c.kind == "equality" and len(c.joints) == 2]
    changed = True
    while changed:
        changed = False
        for j1, j2 in eqs:
            if driven[j1] != driven[j2]:
                driven[j1] = driven[j2] = True
                changed = True
    return ~driven


def unservoed_joints(hand) -> np.ndarray:
    """(n,) bool: joints no actuator's transmission moves (directly or through a
    coupling tendon): the passive joints and the joint-equality followers."""
    servoed = np.zeros(hand.n_joints, bool)
    for a in hand.actuators:
        if a.transmission == "joint":
            servoed[a.target] = True
        else:
            servoed[list(hand.couplings[a.target].joints)] = True
    return ~servoed


def _mj_model(hand, model=None):
    import mujoco

    if model is not None:
        return model
    from .hand import resolve_hand_spec

    return mujoco.MjModel.from_xml_path(resolve_hand_spec(hand.source))


def free_motion(hand, model: Any = None) -> Mechanism | None:
    """The free-space motion of ``hand``'s joints without a servo of their own
    (`Mechanism`), or None.

    None for a hand whose joints all have one (`unservoed_joints`), and, with a warning,
    where the motion cannot be measured or is not a product of one-parameter curves
    (the MJCF is unavailable, an actuator has no position feedback or no control range,
    two actuators move the same joints). ``model``: the hand's ``mujoco.MjModel`` where
    ``hand.source`` is not a loadable spec. Cached per hand source.
    """
    if not unservoed_joints(hand).any():
        return None
    if model is None and hand.source in ("arrays", "MjModel"):
        warnings.warn(
            f"hand {hand.name!r} has joints without a servo but no MJCF to measure "
            "their free motion from: synthesis sets them freely (pass the MjModel to "
            "jaxgrasp.mechanism.free_motion)", UserWarning, stacklevel=2)
        return None
    if model is None:
        return _free_motion_cached(hand.source, tuple(hand.joint_names))
    return _measure(hand, model)


@functools.lru_cache(maxsize=16)
def _free_motion_cached(source: str, joint_names: tuple[str, ...]) -> Mechanism | None:
    from .hand import load_hand

    hand = load_hand(source)
    return _measure(hand, _mj_model(hand))


def _measure(hand, model) -> Mechanism | None:
    import mujoco

    m = copy.copy(model)  # MjModel's copy is deep
    m.opt.gravity[:] = 0.0
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    d = mujoco.MjData(m)
    adr = []
    for name in hand.joint_names:
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            return _give_up(hand, f"joint {name!r} is not in its MJCF")
        adr.append(int(m.jnt_qposadr[j]))
    adr = np.asarray(adr)
    passive = passive_joints(hand)
    unservoed = unservoed_joints(hand)
    coef = _actuator_coefficients(m, d, adr)
    lo_j, hi_j = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    # Every actuator held where it puts the reference posture.
    b0, b1 = m.actuator_biasprm[:, 0], m.actuator_biasprm[:, 1]
    gain = m.actuator_gainprm[:, 0]
    if np.any(np.abs(b1) < 1e-12) or np.any(np.abs(gain) < 1e-12):
        return _give_up(hand, "an actuator has no position feedback")
    mujoco.mj_resetData(m, d)
    mujoco.mj_forward(m, d)
    hold = -(b0 + b1 * d.actuator_length) / gain
    groups, s_rows, q_rows, acts, stiff, coefs = [], [], [], [], [], []
    for a in range(m.nu):
        if not m.actuator_ctrllimited[a]:
            return _give_up(hand, f"actuator {a} has no control range to sweep")
        ctrls = np.linspace(*m.actuator_ctrlrange[a], _N_SAMPLES)
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = hold
        qs = []
        for c in ctrls:
            d.ctrl[a] = c
            for k in range(_SETTLE_STEPS[1]):
                mujoco.mj_step(m, d)
                if k >= _SETTLE_STEPS[0] and np.max(np.abs(d.qvel)) < _SETTLE_QVEL:
                    break
            qs.append(d.qpos[adr].copy())
        qs = np.clip(np.asarray(qs), lo_j, hi_j)
        moved = np.ptp(qs, axis=0) > 1e-6
        if not (moved & unservoed).any():
            continue  # moves only servoed joints: they stay free
        s = qs @ coef[a]
        order = np.argsort(s, kind="stable")
        s, qs = s[order], qs[order]
        keep = np.concatenate([[True], np.diff(s) > 1e-9])
        if keep.sum() < 2:
            continue
        groups.append(tuple(int(j) for j in np.flatnonzero(moved)))
        s_rows.append(s[keep])
        q_rows.append(qs[keep])
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        acts.append(name or f"actuator{a}")
        stiff.append(-float(b1[a]))
        coefs.append(coef[a])
    if not groups:
        return _give_up(hand, "no actuator moves its unservoed joints")
    flat = [j for g in groups for j in g]
    if len(flat) != len(set(flat)):
        return _give_up(hand, "two actuators move the same joints")
    # Passive joints no sweep moves (the 2F-85's couplers, held at a limit by the
    # spring) are constant along every curve: the first group sets them too.
    still = [j for j in np.flatnonzero(passive) if j not in flat]
    groups[0] = tuple(sorted(groups[0] + tuple(int(j) for j in still)))
    N = max(len(s) for s in s_rows)
    # Pad each curve to N samples by repeating its last one beyond its end (flat there).
    s_grid = np.stack([np.concatenate([s, s[-1] + 1.0 + np.arange(N - len(s))])
                       for s in s_rows])
    q_grid = np.stack([np.concatenate([q, np.repeat(q[-1:], N - len(q), 0)])
                       for q in q_rows])
    dt = hand.joint_twists.dtype
    return Mechanism(jnp.asarray(np.stack(coefs), dt), jnp.asarray(s_grid, dt),
                     jnp.asarray(q_grid, dt), jnp.asarray(stiff, dt), tuple(groups),
                     tuple(acts))


def _give_up(hand, why: str) -> None:
    names = ", ".join(np.asarray(hand.joint_names)[unservoed_joints(hand)])
    warnings.warn(
        f"hand {hand.name!r} has joints without a servo ({names}) but their motion was "
        f"not measured ({why}): synthesis sets them freely, "
        "and physics may close the hand elsewhere", UserWarning, stacklevel=3)
    return None


def _interp(mech: Mechanism, g: int, s):
    """Group g's posture at lengths s (...): (..., n), and the curve's slope there."""
    xp, fp = mech.s_grid[g], mech.q_grid[g]
    N = xp.shape[0]
    i = jnp.clip(jnp.searchsorted(xp, s, side="right") - 1, 0, N - 2)
    x0, x1 = xp[i], xp[i + 1]
    w = jnp.clip((s - x0) / (x1 - x0), 0.0, 1.0)
    f0, f1 = fp[i], fp[i + 1]
    inside = ((s >= xp[0]) & (s <= xp[-1]))[..., None]
    slope = jnp.where(inside, (f1 - f0) / (x1 - x0)[..., None], 0.0)
    return f0 + w[..., None] * (f1 - f0), slope


def project(mech: Mechanism | None, q: jax.Array) -> jax.Array:
    """(..., n) -> (..., n): each group's joints on its free-space curve at its own
    actuator length; other joints unchanged. Identity for ``mech=None``."""
    if mech is None:
        return q
    q = jnp.asarray(q)
    for g, joints in enumerate(mech.groups):
        s = q @ mech.coef[g].astype(q.dtype)
        qg, _ = _interp(mech, g, s)
        idx = jnp.asarray(joints)
        q = q.at[..., idx].set(qg[..., idx].astype(q.dtype))
    return q


def reduced(mech: Mechanism, q: np.ndarray) -> np.ndarray:
    """(..., n) -> (..., r) reduced coordinates: free joints, then group lengths."""
    q = np.asarray(q)
    c = np.asarray(mech.coef)
    return np.concatenate([q[..., list(mech.free)], q @ c.T], -1)


def expand(mech: Mechanism, z: np.ndarray) -> np.ndarray:
    """(..., r) -> (..., n), the inverse of `reduced` on the curves."""
    z = np.asarray(z, np.float64)
    nf = len(mech.free)
    q = np.zeros(z.shape[:-1] + (mech.n_joints,))
    q[..., list(mech.free)] = z[..., :nf]
    with jax.enable_x64(True):
        for g, joints in enumerate(mech.groups):
            qg, _ = _interp(_np64(mech), g, jnp.asarray(z[..., nf + g]))
            q[..., list(joints)] = np.asarray(qg)[..., list(joints)]
    return q


def _np64(mech):
    return jax.tree_util.tree_map(
        lambda a: jnp.asarray(np.asarray(a), jnp.float64), mech)


def tangent(mech: Mechanism, q: np.ndarray) -> np.ndarray:
    """(n,) -> (n, r): dq/dz at q (on the curves; the slope of the segment q lies on, 0
    beyond the swept range)."""
    q = np.asarray(q, np.float64)
    nf = len(mech.free)
    T = np.zeros((mech.n_joints, nf + len(mech.groups)))
    T[list(mech.free), np.arange(nf)] = 1.0
    with jax.enable_x64(True):
        m64 = _np64(mech)
        for g, joints in enumerate(mech.groups):
            s = float(q @ np.asarray(mech.coef[g], np.float64))
            _, slope = _interp(m64, g, jnp.asarray(s))
            T[list(joints), nf + g] = np.asarray(slope)[list(joints)]
    return T


def reduced_stiffness(mech: Mechanism, kp: np.ndarray) -> np.ndarray:
    """(n,) joint servo stiffness -> (r,): the free joints' own, then each group's
    actuator's."""
    return np.concatenate([np.asarray(kp)[list(mech.free)], np.asarray(mech.stiffness)])
