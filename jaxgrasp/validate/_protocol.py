"""The validation protocol: constants, per-grasp control plans, verdicts (backend-free).

Both backends run exactly the plan built here (`make_plan`) and judge with the same
thresholds (`Protocol`), so they differ only in the physics engine.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

__all__ = [
    "Protocol",
    "PROTOCOL",
    "DIRECTIONS",
    "make_plan",
    "joint_targets_to_ctrl",
    "rotation_deg",
    "Plan",
]

# World directions of the test force, in this order everywhere (labels' last axis).
DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64
)
DIRECTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class Protocol:
    """DexGraspBench protocol constants (SI units)."""

    timestep: float = 0.004
    impratio: float = 10.0
    n_waypoints: int = 10  # per segment (pre-grasp -> grasp, grasp -> squeeze)
    steps_per_waypoint: int = 10  # 10 x 10 x 0.004 s = 0.4 s per segment
    n_checks: int = 10
    steps_per_check: int = 50  # 10 x 50 x 0.004 s = 2 s of test force
    force_per_mass: float = 10.0  # |F| = 10 * mass (N), along each direction
    max_displacement: float = 0.05  # m
    max_rotation_deg: float = 15.0
    max_pregrasp_penetration: float = 0.01  # m; deeper pre-grasps fail at once

    @property
    def closing_steps(self) -> int:
        return 2 * self.n_waypoints * self.steps_per_waypoint

    @property
    def test_steps(self) -> int:
        return self.n_checks * self.steps_per_check

    def asdict(self) -> dict:
        return asdict(self)

    def at_timestep(self, timestep: float) -> "Protocol":
        """The same protocol (same durations) at ``timestep``: the protocol's own
        divided by a whole number (2 ms: twice the steps per waypoint and check)."""
        k = int(round(self.timestep / timestep)) if timestep > 0 else 0
        if k < 1 or not math.isclose(self.timestep / k, timestep, rel_tol=1e-9):
            raise ValueError(
                f"timestep must be {self.timestep:g} s divided by a whole number (e.g. "
                f"{self.timestep / 2:g}, {self.timestep / 4:g}), got {timestep!r}")
        return replace(self, timestep=self.timestep / k,
                       steps_per_waypoint=self.steps_per_waypoint * k,
                       steps_per_check=self.steps_per_check * k)


PROTOCOL = Protocol()


@dataclass
class Plan:
    """What one batch of B grasps does, precomputed (W = 2 * n_waypoints).

    qpos0: (B, nq) reset state (hand root at the pre-grasp wrist, pre-grasp joints,
    object at its pose); ctrl0: (B, nu); mocap_pos0 (B, 3), mocap_quat0 (B, 4);
    ctrl: (B, W, nu), mocap_pos: (B, W, 3), mocap_quat: (B, W, 4) waypoints;
    obj_pos0 (B, 3), obj_quat0 (B, 4): the initial object pose the test compares with;
    grasp_qpos: (B, nq) the grasp state (for the penetration report).
    """

    qpos0: np.ndarray
    ctrl0: np.ndarray
    mocap_pos0: np.ndarray
    mocap_quat0: np.ndarray
    ctrl: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    obj_pos0: np.ndarray
    obj_quat0: np.ndarray
    grasp_qpos: np.ndarray


def _normalize(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("a wrist or object quaternion has zero norm")
    return q / n


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(B, 4), (B, 4), (T,) -> (B, T, 4) spherical interpolation along the short arc."""
    q0, q1 = _normalize(q0), _normalize(q1)
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)[:, None, :]  # (B, 1, 1)
    t = t[None, :, None]
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-8
    s_safe = np.where(small, 1.0, s)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / s_safe)
    w1 = np.where(small, t, np.sin(t * theta) / s_safe)
    return _normalize(w0 * q0[:, None, :] + w1 * q1[:, None, :])


def rotation_deg(q0: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Angle (degrees) of the rotation between unit quaternions q0 and q (any batch)."""
    dot = np.abs(np.sum(q0 * q, axis=-1)) / (
        np.linalg.norm(q0, axis=-1) * np.linalg.norm(q, axis=-1)
    )
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def joint_targets_to_ctrl(scene, joints: np.ndarray) -> np.ndarray:
    """Actuator controls that hold the hand at joint targets: (K, n) -> (K, nu).

    Each actuator's length at the target comes from MuJoCo's own transmission (joint gear,
    fixed-tendon coefficients, ...); its force law ``gain * ctrl + bias(length) = 0``
    (velocity 0) is solved for ctrl, then clipped to the control range. For a position
    servo (bias = -kp * length, gain = kp) this is ctrl = length; for the Robotiq
    2F-85's 0..255 actuator (gain 0.3137 vs bias -100 * length) it is
    length * 100 / 0.3137; a ``mujoco.pid`` plugin (``scene.pid``) tracks its control:
    ctrl = length.
    Actuators without a position-dependent bias (motors) cannot hold a target: error.
    """
    import mujoco

    m = scene.model
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 2 or joints.shape[1] != scene.n_joints:
        raise ValueError(
            f"joint targets must be (K, {scene.n_joints}), got {joints.shape}"
        )
    d = mujoco.MjData(m)
    out = np.zeros((joints.shape[0], m.nu))
    gain0, gain1 = m.actuator_gainprm[:, 0], m.actuator_gainprm[:, 1]
    b0, b1 = m.actuator_biasprm[:, 0], m.actuator_biasprm[:, 1]
    pid = scene.pid if scene.pid is not None else np.zeros(m.nu, bool)
    no_feedback = (np.abs(b1) < 1e-12) & ~pid
    if np.any(no_feedback):
        bad = [
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
            for a in np.flatnonzero(no_feedback)
        ]
        raise ValueError(
            f"actuators {bad} have no position feedback (not servos): "
            "validation needs actuators that hold a joint target"
        )
    for k, q in enumerate(joints):
        d.qpos[:] = m.qpos0
        d.qpos[scene.hand_qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        mujoco.mj_transmission(m, d)
        L = d.actuator_length
        affine = m.actuator_gaintype == mujoco.mjtGain.mjGAIN_AFFINE
        g = np.where(affine, gain0 + gain1 * L, gain0)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[k] = np.where(pid, L, -(b0 + b1 * L) / g)
    lim = m.actuator_ctrllimited.astype(bool)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    out = np.where(lim, np.clip(out, lo, hi), out)
    return out


def make_plan(
    scene,
    pregrasp: np.ndarray,
    grasp: np.ndarray,
    squeeze: np.ndarray,
    obj_pose: np.ndarray,
) -> Plan:
    """Precompute reset states and waypoints for B grasps (qpos rows are 7 + n wide)."""
    p = scene.protocol
    n = scene.n_joints
    m = scene.model
    arrays = [np.asarray(a, np.float64) for a in (pregrasp, grasp, squeeze)]
    for name, a in zip(("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"), arrays):
        if a.ndim != 2 or a.shape[1] != 7 + n:
            raise ValueError(
                f"{name} must be (B, {7 + n}) for hand {scene.hand!r} "
                f"({n} joints), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} has non-finite values")
    pre, gr, sq = arrays
    B = pre.shape[0]
    obj_pose = np.broadcast_to(np.asarray(obj_pose, np.float64), (B, 7))
    W = p.n_waypoints
    t = (
        np.arange(1, W + 1) / W
    )  # waypoint i reaches i/W of the segment; the last = target

    def seg(a, b):
        pos = a[:, None, :3] + t[None, :, None] * (b[:, None, :3] - a[:, None, :3])
        quat = slerp(a[:, 3:7], b[:, 3:7], t)
        jnt = a[:, None, 7:] + t[None, :, None] * (b[:, None, 7:] - a[:, None, 7:])
        return pos, quat, jnt

    p1, q1, j1 = seg(pre, gr)
    p2, q2, j2 = seg(gr, sq)
    mpos = np.concatenate([p1, p2], axis=1)
    mquat = np.concatenate([q1, q2], axis=1)
    jnt = np.concatenate([j1, j2], axis=1)
    ctrl_all = joint_targets_to_ctrl(
        scene, np.concatenate([pre[:, 7:], jnt.reshape(-1, n)])
    )
    ctrl0, ctrl = ctrl_all[:B], ctrl_all[B:].reshape(B, 2 * W, m.nu)

    def state(q):
        s = np.tile(m.qpos0, (B, 1))
        s[:, scene.root_qadr : scene.root_qadr + 3] = q[:, :3]
        s[:, scene.root_qadr + 3 : scene.root_qadr + 7] = _normalize(q[:, 3:7])
        s[:, scene.hand_qadr] = q[:, 7:]
        s[:, scene.obj_qadr : scene.obj_qadr + 3] = obj_pose[:, :3]
        s[:, scene.obj_qadr + 3 : scene.obj_qadr + 7] = _normalize(obj_pose[:, 3:7])
        return s

    return Plan(
        qpos0=state(pre),
        ctrl0=ctrl0,
        mocap_pos0=pre[:, :3].copy(),
        mocap_quat0=_normalize(pre[:, 3:7]),
        ctrl=ctrl,
        mocap_pos=mpos,
        mocap_quat=mquat,
        obj_pos0=obj_pose[:, :3].copy(),
        obj_quat0=_normalize(obj_pose[:, 3:7]),
        grasp_qpos=state(gr),
    )
