"""Servo-aware squeeze (`jaxgrasp.validate.servo_squeeze`): the squeeze target gains the
joint motion that makes the hand's servos actually reach the contacts."""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgrasp import analysis, contact
from jaxgrasp.hand import load_hand, servo_stiffness
from jaxgrasp.io import GraspSet
from jaxgrasp.validate import build_scene, grasps_by_closing, make_plan, servo_squeeze
from jaxgrasp.validate._mujoco import _drive, _reset

CAN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "objects",
                   "ycb_005_tomato_soup_can.obj")
HAVE_CAN = os.path.isfile(CAN)
ID7 = np.array([0, 0, 0, 1, 0, 0, 0], np.float64)
Q_CAN = np.array([np.cos(np.pi / 4), -np.sin(np.pi / 4), 0, 0])
ALLEGRO_OPEN = np.r_[np.zeros(12), 0.3, 0, 0, 0]
ALLEGRO_CLOSED = np.r_[[0, 1.6, 1.7, 1.6] * 3, 1.39, 1.16, 1.64, 1.7]


def _touching_bodies(scene, qpos) -> list[int]:
    """Hand body indices (load_hand order) in contact with the object at ``qpos``."""
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    obj = set(scene.obj_geoms.tolist())
    names = load_hand(scene.hand).body_names
    out = set()
    for g1, g2 in d.contact.geom[: d.ncon].tolist():
        if (g1 in obj) != (g2 in obj):
            b = m.body(int(m.geom_bodyid[g2 if g1 in obj else g1])).name
            out.add(names.index(b[len("hand/"):]))
    return sorted(out)


def _free_state(scene, gs, i, joints_target):
    """Independent measurement: roll out the protocol's approach towards
    ``joints_target`` with the object far away; return the kinematic state with the
    joints where the servos stopped and the wrist and the object placed as in the file."""
    m = scene.model
    d, dk = mujoco.MjData(m), mujoco.MjData(m)
    tgt = gs.grasp_qpos[[i]].copy()
    tgt[0, 7:] = joints_target
    plan = make_plan(scene, gs.pregrasp_qpos[[i]], tgt, gs.squeeze_qpos[[i]], gs.obj_pose[[i]])
    _reset(scene, plan, 0, d)
    d.qpos[scene.obj_qadr:scene.obj_qadr + 3] += 5.0
    mujoco.mj_forward(m, d)
    _drive(scene, plan, 0, d, range(scene.protocol.n_waypoints))  # the protocol's approach
    dk.qpos[:] = make_plan(scene, gs.pregrasp_qpos[[i]], gs.grasp_qpos[[i]],
                           gs.squeeze_qpos[[i]], gs.obj_pose[[i]]).grasp_qpos[0]
    dk.qpos[scene.hand_qadr] = d.qpos[scene.hand_qadr]
    mujoco.mj_forward(m, dk)
    return dk


def _body_geoms(scene, b) -> list[int]:
    m = scene.model
    bid = m.body("hand/" + load_hand(scene.hand).body_names[b]).id
    return [g for g in scene.hand_geoms.tolist() if m.geom_bodyid[g] == bid]


def _free_gaps(scene, gs, i, joints_target, bodies) -> np.ndarray:
    """The MuJoCo distance of each body's collision geoms to the object in `_free_state`."""
    m = scene.model
    dk = _free_state(scene, gs, i, joints_target)
    return np.array([min(mujoco.mj_geomDistance(m, dk, g, o, 0.05, None)
                         for g in _body_geoms(scene, b) for o in scene.obj_geoms.tolist())
                     for b in bodies])


@pytest.fixture(scope="module")
def power_grasp():
    if not HAVE_CAN:
        pytest.skip("shared objects not available")
    pose = np.r_[-0.025, 0, 0.046, Q_CAN]
    gs = grasps_by_closing("allegro", CAN, pose, ID7, ALLEGRO_OPEN, ALLEGRO_CLOSED)
    scene = build_scene("allegro", CAN)
    plan = make_plan(scene, gs.pregrasp_qpos, gs.grasp_qpos, gs.squeeze_qpos, gs.obj_pose)
    bodies = _touching_bodies(scene, plan.grasp_qpos[0])
    assert len(bodies) >= 3
    gs = dataclasses.replace(gs, extras={"contact_body": np.array([bodies]),
                                         "valid/success": np.array([True])})
    return gs, scene, bodies


def test_servo_squeeze_closes_the_gap_the_servos_leave(power_grasp):
    gs, scene, bodies = power_grasp
    out = servo_squeeze(gs, forces="planned")
    # Only the squeeze's joints move; the file's grasp and pre-grasp keep their meaning.
    np.testing.assert_array_equal(out.pregrasp_qpos, gs.pregrasp_qpos)
    np.testing.assert_array_equal(out.grasp_qpos, gs.grasp_qpos)
    np.testing.assert_array_equal(out.squeeze_qpos[:, :7], gs.squeeze_qpos[:, :7])
    assert "valid/success" not in out.extras  # the labels belonged to the old squeeze
    assert out.meta["servo_squeeze"]["iters"] == 2
    hand = load_hand("allegro")
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    assert np.all(out.squeeze_qpos[:, 7:] >= lo - 1e-12)
    assert np.all(out.squeeze_qpos[:, 7:] <= hi + 1e-12)
    # Independently measured: the servos stop short of the planned contacts ...
    before = _free_gaps(scene, gs, 0, gs.grasp_qpos[0, 7:], bodies)
    assert np.abs(before).mean() > 1e-3, before
    assert out.extras["servo/gap"][0] == pytest.approx(before.mean(), rel=1e-6)
    # ... and the joint offset added to the squeeze makes them reach the contacts.
    dq = out.squeeze_qpos[0, 7:] - gs.squeeze_qpos[0, 7:]
    after = _free_gaps(scene, gs, 0, np.clip(gs.grasp_qpos[0, 7:] + dq, lo, hi), bodies)
    assert np.abs(after).mean() < 0.25 * np.abs(before).mean(), (before, after)
    assert np.abs(after).max() < 1e-3, after


def test_servo_squeeze_bad_input_says_what_to_fix(power_grasp):
    gs, _, _ = power_grasp
    with pytest.raises(TypeError, match="GraspSet"):
        servo_squeeze({"grasp_qpos": gs.grasp_qpos})
    with pytest.raises(ValueError, match="contact_body"):
        servo_squeeze(dataclasses.replace(gs, extras={}))
    with pytest.raises(ValueError, match="outside"):
        servo_squeeze(dataclasses.replace(gs, extras={"contact_body": np.array([[0, 99]])}))
    with pytest.raises(ValueError, match=r"\(N=1, K\)"):
        servo_squeeze(dataclasses.replace(gs, extras={"contact_body": np.array([3])}))
    with pytest.raises(ValueError, match="iters"):
        servo_squeeze(gs, iters=0)
    with pytest.raises(ValueError, match="'measured' or 'planned'"):
        servo_squeeze(gs, forces="plan")
    with pytest.raises(ValueError, match="positive"):
        servo_squeeze(gs, squeeze_force=0.0)


def test_measured_squeeze_is_an_internal_force_where_the_links_touch(power_grasp):
    """The default squeeze: the servos' joint offset from the corrected approach target
    applies an internal force (zero net wrench, mean normal force 3 N) at the points
    where MuJoCo's geoms of the contact links are nearest the object after that
    approach, measured here independently."""
    gs, scene, bodies = power_grasp
    planned = servo_squeeze(gs, forces="planned")
    out = servo_squeeze(gs)
    assert out.meta["servo_squeeze"]["forces"] == "measured"
    assert out.extras["servo/measured"].tolist() == [True]
    np.testing.assert_array_equal(out.grasp_qpos, gs.grasp_qpos)
    np.testing.assert_array_equal(out.extras["servo/gap"], planned.extras["servo/gap"])
    hand = load_hand("allegro")
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    # Both squeezes share the corrected approach target (unclipped here).
    target = planned.squeeze_qpos[0, 7:] - gs.squeeze_qpos[0, 7:] + gs.grasp_qpos[0, 7:]
    assert np.all((target > lo) & (target < hi))
    m = scene.model
    dk = _free_state(scene, gs, 0, target)
    x, n, J = [], [], []
    for b in bodies:
        best = (np.inf, None)
        for g in _body_geoms(scene, b):
            for o in scene.obj_geoms.tolist():
                fr = np.zeros(6)
                dist = mujoco.mj_geomDistance(m, dk, g, o, 0.05, fr)
                if dist < best[0]:
                    best = (dist, fr)
        dist, fr = best
        assert abs(dist) < 2e-3  # every contact link touches after the corrected approach
        v = (fr[3:] - fr[:3]) * np.sign(dist)
        jp = np.zeros((3, m.nv))
        mujoco.mj_jac(m, dk, jp, None, fr[:3], m.body("hand/" + hand.body_names[b]).id)
        x.append(fr[3:])
        n.append(v / np.linalg.norm(v))
        J.append(jp[:, scene.hand_dadr])
    x, n, J = np.array(x), np.array(n), np.array(J)
    f, t = analysis.internal_force(x[None], n[None], 0.6)
    assert t[0] > 0 and out.extras["servo/force_margin"][0] == pytest.approx(t[0], rel=1e-6)
    with jax.enable_x64(True):
        R = np.asarray(contact.contact_rotations(jnp.asarray(n)))
    fw = np.einsum("kij,kj->ki", R, f[0]) * (3.0 * len(x))  # world forces on the object
    assert np.einsum("ki,ki->k", fw, n).mean() == pytest.approx(3.0)
    np.testing.assert_allclose(fw.sum(0), 0, atol=1e-6)
    np.testing.assert_allclose(np.cross(x - x.mean(0), fw).sum(0), 0, atol=1e-7)
    tau = np.einsum("kin,ki->n", J, fw)
    np.testing.assert_allclose(out.squeeze_qpos[0, 7:],
                               np.clip(target + tau / servo_stiffness(hand), lo, hi), atol=1e-6)


def test_servo_squeeze_batched_equals_one_by_one(power_grasp):
    gs, _, bodies = power_grasp
    two = GraspSet(
        hand=gs.hand, joint_names=gs.joint_names, obj_path=gs.obj_path[[0, 0]],
        obj_scale=gs.obj_scale[[0, 0]],
        obj_pose=np.r_[gs.obj_pose, gs.obj_pose + np.r_[0.002, 0, 0, 0, 0, 0, 0]],
        pregrasp_qpos=gs.pregrasp_qpos[[0, 0]], grasp_qpos=gs.grasp_qpos[[0, 0]],
        squeeze_qpos=gs.squeeze_qpos[[0, 0]],
        extras={"contact_body": np.array([bodies, bodies])},
    )
    both = servo_squeeze(two)
    # A non-finite candidate (synthesis status 4) passes through untouched.
    bad = dataclasses.replace(two, squeeze_qpos=np.where(np.arange(2)[:, None] == 1, np.nan,
                                                         two.squeeze_qpos))
    out = servo_squeeze(bad)
    np.testing.assert_array_equal(out.squeeze_qpos[0], both.squeeze_qpos[0])
    assert np.all(np.isnan(out.squeeze_qpos[1])) and np.isnan(out.extras["servo/gap"][1])
    for i in range(2):
        one = servo_squeeze(two.select(np.arange(2) == i))
        np.testing.assert_array_equal(both.squeeze_qpos[i], one.squeeze_qpos[0])
    assert not np.array_equal(both.squeeze_qpos[0], both.squeeze_qpos[1])
