"""Free-space motion of underactuated hands (`jaxgrasp.mechanism`).

Oracle: MuJoCo itself. The Robotiq 2F-85's passive joints (coupler, spring link,
follower; closed by ``connect`` equalities) settle where the simulated hand puts them at
a control value the sweep never used.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgrasp as jg
from jaxgrasp import mechanism as M

ROBOTIQ = "menagerie:robotiq_2f85/2f85"
needs_menagerie = pytest.mark.skipif(
    not os.environ.get("MENAGERIE_ROOT"), reason="needs MENAGERIE_ROOT"
)


@pytest.fixture(scope="module")
def robotiq():
    if not os.environ.get("MENAGERIE_ROOT"):
        pytest.skip("needs MENAGERIE_ROOT")
    hand = jg.load_hand(ROBOTIQ)
    return hand, M.free_motion(hand)


def _settle_in_mujoco(ctrl: float) -> np.ndarray:
    """The 2F-85 alone (gravity and contacts off) at rest under one control value."""
    import mujoco

    from jaxgrasp.hand import resolve_hand_spec

    m = mujoco.MjModel.from_xml_path(resolve_hand_spec(ROBOTIQ))
    m.opt.gravity[:] = 0
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    d = mujoco.MjData(m)
    d.ctrl[0] = ctrl
    for _ in range(1500):  # 3 s
        mujoco.mj_step(m, d)
    assert np.abs(d.qvel).max() < 1e-3
    return d.qpos.copy()  # the hand's joints are the whole qpos


def test_fully_actuated_hands_have_no_mechanism():
    """Every joint of these hands is servoed (directly, through Shadow's coupling
    tendons or a joint equality): no passive joints, no mechanism, identity."""
    specs = ["allegro", "parallel_jaw"]
    if os.environ.get("MENAGERIE_ROOT"):
        specs += ["menagerie:wonik_allegro/right_hand",
                  "menagerie:shadow_hand/right_hand", "menagerie:leap_hand/right_hand"]
    q = np.zeros((2, 3))
    for spec in specs:
        hand = jg.load_hand(spec)
        assert not M.passive_joints(hand).any(), spec
        assert M.free_motion(hand) is None, spec
    assert M.project(None, q) is q


@needs_menagerie
def test_robotiq_passive_joints_and_its_one_curve(robotiq):
    hand, mech = robotiq
    passive = M.passive_joints(hand)
    names = np.asarray(hand.joint_names)
    assert set(names[~passive]) == {"right_driver_joint", "left_driver_joint"}
    assert mech.actuators == ("fingers_actuator",)
    assert mech.groups == (tuple(range(8)),) and mech.free == ()
    # The tendon "split": half of each driver; the actuator's stiffness -biasprm[1].
    np.testing.assert_allclose(np.asarray(mech.coef[0])[~passive], [0.5, 0.5])
    np.testing.assert_allclose(np.asarray(mech.coef[0])[passive], 0.0)
    np.testing.assert_allclose(mech.stiffness, [100.0])
    s = np.asarray(mech.s_grid[0])
    assert np.all(np.diff(s) > 0) and s[0] < 0.01 and s[-1] > 0.79  # open .. closed


@needs_menagerie
@pytest.mark.parametrize("ctrl", [37.3, 121.9, 203.7])
def test_projection_matches_mujocos_settled_posture(robotiq, ctrl):
    """A posture with the drivers where MuJoCo settles them and the passive joints set
    anyhow is projected onto the posture MuJoCo settles at (to the curve's linear
    interpolation error), and its four-bar loops close."""
    from jaxgrasp.energy import coupling_residuals

    hand, mech = robotiq
    q_mj = _settle_in_mujoco(ctrl)
    passive = M.passive_joints(hand)
    rng = np.random.default_rng(0)
    q_any = np.where(passive, rng.uniform(hand.joint_lower, hand.joint_upper), q_mj)
    q = np.asarray(M.project(mech, jnp.asarray(q_any)))
    np.testing.assert_allclose(q, q_mj, atol=2e-3)
    c = np.asarray(mech.coef[0])
    np.testing.assert_allclose(c @ q, c @ q_any, atol=1e-12)  # the actuator length kept
    T = jg.forward_kinematics(hand, jnp.asarray(q))
    loops = np.asarray(coupling_residuals(hand, T, jnp.asarray(q)))
    before = np.asarray(coupling_residuals(hand, jg.forward_kinematics(
        hand, jnp.asarray(q_any)), jnp.asarray(q_any)))
    assert loops.max() < 5e-4 < before.max()


@needs_menagerie
def test_projection_batched_dtypes_gradients_and_reduced_coordinates(robotiq):
    hand, mech = robotiq
    rng = np.random.default_rng(1)
    q = rng.uniform(hand.joint_lower, hand.joint_upper, (5, hand.n_joints))
    p = np.asarray(M.project(mech, jnp.asarray(q)))
    for b in range(5):  # batched == loop
        np.testing.assert_allclose(p[b], M.project(mech, jnp.asarray(q[b])), atol=1e-15)
    # Idempotent.
    np.testing.assert_allclose(M.project(mech, jnp.asarray(p)), p, atol=1e-12)
    p32 = M.project(jax.tree_util.tree_map(lambda a: a.astype(jnp.float32), mech),
                    jnp.asarray(q, jnp.float32))
    assert p32.dtype == jnp.float32
    np.testing.assert_allclose(p32, p, atol=1e-5)
    # Reduced coordinates: expand(reduced(q)) is the projection; the tangent is the
    # Jacobian of expand and equals JAX's derivative of project along the actuator.
    z = M.reduced(mech, q)
    assert z.shape == (5, 1)
    np.testing.assert_allclose(M.expand(mech, z), p, atol=1e-12)
    for b in range(3):
        T = M.tangent(mech, p[b])
        h = 1e-7
        fd = (M.expand(mech, z[b] + h) - M.expand(mech, z[b] - h)) / (2 * h)
        np.testing.assert_allclose(T[:, 0], fd, atol=1e-6)
        J = np.asarray(jax.jacobian(lambda x: M.project(mech, x))(jnp.asarray(p[b])))
        np.testing.assert_allclose(J, np.outer(T[:, 0], np.asarray(mech.coef[0])),
                                   atol=1e-9)
        assert np.all(np.isfinite(J))
    # The servo stiffness along z is the actuator's.
    np.testing.assert_allclose(M.reduced_stiffness(mech, np.ones(8)), [100.0])


FINGER = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.02 0.02 0.01"/>
      <body name="proximal" pos="0 0 0.01">
        <joint name="j_prox" axis="1 0 0" range="0 1.5" damping="0.1" armature="0.001"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
        <body name="distal" pos="0 0 0.04">
          <joint name="j_dist" axis="1 0 0" range="0 1.5" damping="0.05"
                 armature="0.001"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="j_dist" joint2="j_prox" polycoef="0 0.8 0 0 0"/>
  </equality>
  <actuator>
    <position joint="j_prox" kp="5" ctrlrange="0 1.5"/>
  </actuator>
</mujoco>
"""


def test_a_joint_equality_follower_moves_with_its_leaders_servo(tmp_path):
    """A distal joint that follows the proximal one (``q_d = 0.8 q_p``) with no servo
    of its own joins the proximal servo's curve: projected onto ``0.8 q_p``, moved by
    ``(1, 0.8)`` per unit of the servo's length, stiffness the servo's kp."""
    path = tmp_path / "finger.xml"
    path.write_text(FINGER)
    hand = jg.load_hand(str(path))
    assert not M.passive_joints(hand).any()
    np.testing.assert_array_equal(M.unservoed_joints(hand), [False, True])
    mech = M.free_motion(hand)
    assert mech.groups == ((0, 1),) and mech.free == ()
    np.testing.assert_allclose(mech.stiffness, [5.0])
    q = np.array([[0.7, 0.1], [1.2, 1.4]])
    np.testing.assert_allclose(M.project(mech, jnp.asarray(q)),
                               np.stack([q[:, 0], 0.8 * q[:, 0]], -1), atol=2e-3)
    p = np.asarray(M.project(mech, jnp.asarray(q[0])))
    np.testing.assert_allclose(M.tangent(mech, p), [[1.0], [0.8]], atol=5e-3)
    np.testing.assert_allclose(M.expand(mech, M.reduced(mech, p) + 0.1),
                               [0.8, 0.64], atol=2e-3)


@needs_menagerie
def test_passive_joints_without_a_model_warn(robotiq):
    hand, _ = robotiq
    bare = dataclasses.replace(hand, source="arrays")
    with pytest.warns(UserWarning, match="joints without a servo"):
        assert M.free_motion(bare) is None


@needs_menagerie
def test_synthesis_keeps_the_robotiq_on_its_curve(tmp_path):
    """Grasp, pre-grasp and squeeze postures lie on the free-space curve; the pre-grasp
    opens and the squeeze closes the actuator; the servo squeeze keeps them there."""
    from jaxgrasp import validate
    from jaxgrasp.io import GraspSet
    from jaxgrasp.synthesis import SynthesisConfig, synthesize

    cfg = SynthesisConfig(num=4, batch_size=4, steps=10, polish_steps=5, block=5,
                          seed=2)
    res = synthesize(ROBOTIQ, "sphere:0.03", cfg, progress=False)
    mech = res["problem"].mechanism
    assert mech is not None
    c = np.asarray(mech.coef[0])
    s = {}
    for k in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"):
        q = res[k][:, 7:]
        assert np.all(np.isfinite(q))
        np.testing.assert_allclose(M.project(mech, jnp.asarray(q)), q, atol=1e-9)
        s[k] = q @ c
    assert np.all(s["pregrasp_qpos"] <= s["grasp_qpos"] + 1e-12)
    assert np.any(s["pregrasp_qpos"] < s["grasp_qpos"] - 1e-3)
    assert np.all(s["squeeze_qpos"] > s["grasp_qpos"])
    gs = GraspSet(
        hand=ROBOTIQ, joint_names=res["problem"].hand.joint_names,
        obj_path=np.array(["sphere:0.03"] * 4), obj_scale=np.ones(4),
        obj_pose=np.tile([0, 0, 0, 1.0, 0, 0, 0], (4, 1)),
        pregrasp_qpos=res["pregrasp_qpos"], grasp_qpos=res["grasp_qpos"],
        squeeze_qpos=res["squeeze_qpos"], extras={"contact_body": res["contact_body"]},
    )
    sq = validate.servo_squeeze(gs).squeeze_qpos[:, 7:]
    np.testing.assert_allclose(M.project(mech, jnp.asarray(sq)), sq, atol=1e-9)
