"""The built-in hand MJCFs (package data) compile, simulate stably and suit MJX."""

import importlib.util
import os

import mujoco
import numpy as np
import pytest

# Located without importing jaxgrasp (its import is not what this file tests).
_spec = importlib.util.find_spec("jaxgrasp")
assert _spec is not None and _spec.submodule_search_locations, "jaxgrasp not found"
HANDS_DIR = os.path.join(_spec.submodule_search_locations[0], "assets", "hands")

# name -> (file, joints, sites that must exist)
HANDS = {
    "allegro": (
        "allegro.xml",
        16,
        ("ff_tip", "mf_tip", "rf_tip", "th_tip", "palm_center"),
    ),
    "parallel_jaw": ("parallel_jaw.xml", 2, ("left_pad", "right_pad", "palm_center")),
}

# Joint-limit slack after 100 steps of servoing to mid-range (MuJoCo limits are soft).
LIMIT_SLACK = 1e-3
# Built-in vs Menagerie Allegro: same kinematic numbers, so equal up to rounding.
MENAGERIE_POSE_TOL = 1e-12


def _path(name: str) -> str:
    return os.path.join(HANDS_DIR, HANDS[name][0])


def _scene_with_objects(name: str) -> mujoco.MjModel:
    """The hand plus a free sphere, box and capsule (default contype/conaffinity 1)."""
    spec = mujoco.MjSpec.from_file(_path(name))
    shapes = (
        (mujoco.mjtGeom.mjGEOM_SPHERE, [0.03, 0, 0]),
        (mujoco.mjtGeom.mjGEOM_BOX, [0.02, 0.02, 0.02]),
        (mujoco.mjtGeom.mjGEOM_CAPSULE, [0.015, 0.03, 0]),
    )
    for i, (gtype, size) in enumerate(shapes):
        body = spec.worldbody.add_body(name=f"object{i}", pos=[0.05 * i, 0, 0.15])
        body.add_freejoint()
        body.add_geom(type=gtype, size=size, mass=0.05)
    return spec.compile()


@pytest.mark.parametrize("name", sorted(HANDS))
def test_compiles_from_path_and_string(name):
    m = mujoco.MjModel.from_xml_path(_path(name))
    with open(_path(name)) as f:
        m2 = mujoco.MjModel.from_xml_string(f.read())
    _, n_joints, sites = HANDS[name]
    for model in (m, m2):
        assert model.njnt == n_joints, "joint count"
        assert model.nu == n_joints, "one actuator per joint"
        assert model.nmesh == 0, "built-in hands use primitives only"
        for site in sites:
            assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0, site
        assert {int(t) for t in model.jnt_type} <= {
            int(mujoco.mjtJoint.mjJNT_HINGE),
            int(mujoco.mjtJoint.mjJNT_SLIDE),
        }, "hinge and slide joints only"
        assert np.all(model.jnt_limited), "every joint limited"
        # Position servos: the control range is the joint range.
        np.testing.assert_array_equal(
            model.actuator_ctrlrange, model.jnt_range[model.actuator_trnid[:, 0]]
        )
        assert np.all(model.body_mass[1:] > 0), "explicit masses"


@pytest.mark.parametrize("name", sorted(HANDS))
def test_mid_range_servo_is_stable(name):
    m = mujoco.MjModel.from_xml_path(_path(name))
    d = mujoco.MjData(m)
    lo, hi = m.jnt_range.T
    d.ctrl[:] = 0.5 * (m.actuator_ctrlrange[:, 0] + m.actuator_ctrlrange[:, 1])
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)), "NaN state"
    assert np.all(d.qpos >= lo - LIMIT_SLACK), f"qpos below range: {d.qpos - lo}"
    assert np.all(d.qpos <= hi + LIMIT_SLACK), f"qpos above range: {hi - d.qpos}"
    assert d.ncon == 0, "hand in free space should have no self-contacts"


def test_parallel_jaw_coupling_holds():
    m = mujoco.MjModel.from_xml_path(_path("parallel_jaw"))
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT, "joint equality"
    d = mujoco.MjData(m)
    d.ctrl[:] = 0.03
    for _ in range(300):
        mujoco.mj_step(m, d)
    left, right = d.qpos
    assert abs(left - right) < 1e-4, "jaws move together"
    assert abs(left - 0.03) < 2e-3, "servo reaches target"
    # Fully closed, the pad sites meet at the palm's mid-plane, normals opposed.
    d.qpos[:] = 0.0
    mujoco.mj_kinematics(m, d)
    left_pad, right_pad = (d.site(s) for s in ("left_pad", "right_pad"))
    np.testing.assert_allclose(left_pad.xpos, right_pad.xpos, atol=1e-12)
    nl, nr = left_pad.xmat.reshape(3, 3)[:, 2], right_pad.xmat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(nl, -nr, atol=1e-12)


def test_allegro_frames_and_sites():
    """Palm normal is +z of the MJCF world; flexion moves fingertips towards it."""
    m = mujoco.MjModel.from_xml_path(_path("allegro"))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    palm_n = d.site("palm_center").xmat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(palm_n, [0, 0, 1], atol=1e-6)
    for tip in ("ff_tip", "mf_tip", "rf_tip"):
        # Site z = outward pad normal, which at q = 0 is the palm normal too.
        n = d.site(tip).xmat.reshape(3, 3)[:, 2]
        np.testing.assert_allclose(n, [0, 0, 1], atol=1e-6, err_msg=tip)
        # Tip site sits on the tip capsule surface.
        geom = d.geom(tip)
        r = m.geom(tip).size[0]
        axis = geom.xmat.reshape(3, 3)[:, 2]
        rel = d.site(tip).xpos - geom.xpos
        radial = rel - axis * (rel @ axis)
        np.testing.assert_allclose(np.linalg.norm(radial), r, atol=1e-9, err_msg=tip)
    z0 = d.site("mf_tip").xpos[2]
    d.qpos[m.joint("mfj1").qposadr[0]] = 1.0
    mujoco.mj_kinematics(m, d)
    assert d.site("mf_tip").xpos[2] > z0 + 0.03, "flexion closes towards +z"


def test_allegro_matches_menagerie_kinematics(rng):
    root = os.environ.get("MENAGERIE_ROOT")
    path = os.path.join(root or "", "wonik_allegro", "right_hand.xml")
    if not os.path.isfile(path):
        pytest.skip("MENAGERIE_ROOT with wonik_allegro not available")
    ours = mujoco.MjModel.from_xml_path(_path("allegro"))
    ref = mujoco.MjModel.from_xml_path(path)
    names = [ours.body(i).name for i in range(ours.nbody)]
    assert names == [ref.body(i).name for i in range(ref.nbody)], "body order"
    assert [ours.joint(i).name for i in range(ours.njnt)] == [
        ref.joint(i).name for i in range(ref.njnt)
    ], "joint order"
    np.testing.assert_array_equal(ours.jnt_range, ref.jnt_range)
    d, dr = mujoco.MjData(ours), mujoco.MjData(ref)
    # Our *_tip bodies sit at the fingertip centre; Menagerie's at the distal joint.
    jointed = [i for i, n in enumerate(names) if not n.endswith("_tip")]
    for _ in range(20):
        q = rng.uniform(ours.jnt_range[:, 0], ours.jnt_range[:, 1])
        d.qpos[:] = dr.qpos[:] = q
        mujoco.mj_kinematics(ours, d)
        mujoco.mj_kinematics(ref, dr)
        np.testing.assert_allclose(
            d.xpos[jointed], dr.xpos[jointed], atol=MENAGERIE_POSE_TOL, err_msg="xpos"
        )
        np.testing.assert_allclose(
            d.xmat[jointed], dr.xmat[jointed], atol=MENAGERIE_POSE_TOL, err_msg="xmat"
        )


@pytest.mark.parametrize("name", sorted(HANDS))
def test_mjx_accepts_hand_and_object_scene(name):
    from mujoco import mjx
    from mujoco.mjx._src import collision_driver

    m = _scene_with_objects(name)
    mjx.put_model(m)
    pairs = list(collision_driver.geom_pairs(m))
    hand_geoms = {i for i in range(m.ngeom) if m.geom_bodyid[i] < m.nbody - 3}
    assert any(g1 in hand_geoms or g2 in hand_geoms for g1, g2, _ in pairs), (
        "hand must collide with objects"
    )
    for g1, g2, _ in pairs:
        t1, t2 = m.geom_type[g1], m.geom_type[g2]
        assert collision_driver.has_collision_fn(t1, t2), (
            f"MJX has no collision function for {m.geom(g1).name}/{m.geom(g2).name}"
        )
        # Hand geoms touch each other only fingertip to fingertip.
        if g1 in hand_geoms and g2 in hand_geoms:
            assert m.geom(g1).name.endswith("_tip"), m.geom(g1).name
            assert m.geom(g2).name.endswith("_tip"), m.geom(g2).name
