"""How jaxgrasp reads a hand's actuators: which are servos, their stiffness, their
controls in physics. MuJoCo itself is the oracle (settled postures under known
loads)."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from jaxgrasp.cli import main as cli_main
from jaxgrasp.hand import load_hand, servo_stiffness
from jaxgrasp.validate._protocol import joint_targets_to_ctrl
from jaxgrasp.validate._scene import build_scene

# One finger per actuator kind: a <position> servo, a rescaled <general> servo (0..255
# like the Robotiq 2F-85's and the Franka hand's), a mujoco.pid plugin (the Shadow
# DEX-EE's), a motor.
HAND = """
<mujoco>
  <compiler angle="radian"/>
  <extension>
    <plugin plugin="mujoco.pid">
      <instance name="pid_c">
        <config key="kp" value="2.5"/>
        <config key="ki" value="3.0"/>
        <config key="kd" value="0.02"/>
        <config key="imax" value="0.2"/>
        <config key="slewmax" value="3.14159"/>
      </instance>
    </plugin>
  </extension>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.04 0.02 0.01"/>
      {fingers}
    </body>
  </worldbody>
  <actuator>
    <position name="a_pos" joint="j_a" kp="2" ctrlrange="0 1.5"/>
    <general name="b_gen" joint="j_b" ctrlrange="0 255" gainprm="0.0117647"
             biastype="affine" biasprm="0 -2 -0.1"/>
    <plugin name="c_pid" joint="j_c" plugin="mujoco.pid" instance="pid_c"
            ctrlrange="0 1.5" actdim="2"/>
    {motor}
  </actuator>
</mujoco>
"""
FINGER = """
      <body name="{n}" pos="{x} 0 0.01">
        <joint name="j_{n}" axis="1 0 0" range="0 1.5" damping="0.05" armature="0.001"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" mass="0.02"/>
      </body>"""


def _hand_xml(with_motor: bool) -> str:
    names = ["a", "b", "c"] + (["d"] if with_motor else [])
    fingers = "".join(FINGER.format(n=n, x=-0.03 + 0.02 * i)
                      for i, n in enumerate(names))
    motor = '<motor name="d_motor" joint="j_d" ctrlrange="-1 1"/>' if with_motor else ""
    return HAND.format(fingers=fingers, motor=motor)


@pytest.fixture(scope="module")
def hand_paths(tmp_path_factory):
    d = tmp_path_factory.mktemp("actuators")
    servo, motor = d / "servos.xml", d / "with_motor.xml"
    servo.write_text(_hand_xml(False))
    motor.write_text(_hand_xml(True))
    return str(servo), str(motor)


def test_actuator_kinds_and_stiffness(hand_paths):
    hand = load_hand(hand_paths[1])
    kinds = {a.name: (a.kind, a.kp) for a in hand.actuators}
    assert kinds == {"a_pos": ("position", 2.0), "b_gen": ("position", 2.0),
                     "c_pid": ("pid", 2.5), "d_motor": ("other", 0.0)}
    np.testing.assert_allclose(servo_stiffness(hand), [2.0, 2.0, 2.5, 1.0])
    # A compiled model alone does not name its plugins: the PID is then not a servo.
    m = mujoco.MjModel.from_xml_path(hand_paths[1])
    assert [a.kind for a in load_hand(m).actuators] == ["position", "position", "other",
                                                        "other"]


@pytest.mark.parametrize("finger", [0, 1])
def test_servo_stiffness_is_what_mujoco_settles_to(hand_paths, finger):
    """Under a joint torque tau, a servo held at ctrl(q0) settles at q0 + tau / kp."""
    hand = load_hand(hand_paths[0])
    m = mujoco.MjModel.from_xml_path(hand_paths[0])
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    q0, tau = 0.7, 0.1
    scene = build_scene(hand_paths[0], "sphere:0.02")
    ctrl = joint_targets_to_ctrl(scene, np.full((1, 3), q0))[0]
    d.qpos[:] = q0
    d.ctrl[:] = ctrl
    d.qfrc_applied[finger] = tau
    for _ in range(3000):
        mujoco.mj_step(m, d)
    kp = servo_stiffness(hand)[finger]
    np.testing.assert_allclose(d.qpos[finger], q0 + tau / kp, atol=2e-3)


def test_pid_servo_tracks_its_joint_target_in_the_validation_scene(hand_paths):
    """The PID's control is its target length: the scene's finger goes there (the
    integral removes the offset a load leaves) and starts with a zero integral."""
    from jaxgrasp.validate._protocol import make_plan
    from jaxgrasp.validate._mujoco import _reset

    scene = build_scene(hand_paths[0], "sphere:0.02")
    m = scene.model
    assert scene.pid.tolist() == [False, False, True]
    q_pre, q_target = np.full(3, 0.2), np.full(3, 0.9)
    ctrl = joint_targets_to_ctrl(scene, q_target[None])[0]
    assert ctrl[2] == pytest.approx(0.9)
    far = np.array([1.0, 0, 0, 1, 0, 0, 0])  # wrist 1 m from the object: no contact
    qp = lambda q: np.concatenate([far, q])[None]  # noqa: E731
    plan = make_plan(scene, qp(q_pre), qp(q_target), qp(q_target),
                     np.array([[0, 0, 0, 1, 0, 0, 0.0]]))
    d = mujoco.MjData(m)
    _reset(scene, plan, 0, d)
    pid_act = m.actuator_actadr[2]
    assert d.act[pid_act] == 0.0  # the integral starts empty
    d.ctrl[:] = ctrl
    for _ in range(int(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qpos[scene.hand_qadr], q_target, atol=0.02)


def test_synthesize_refuses_a_hand_without_servos_before_synthesis(hand_paths, capsys):
    rc = cli_main(["synthesize", "--hand", hand_paths[1], "--object", "sphere:0.03",
                   "--num", "2", "--quiet", "--out", "/nonexistent/x.npz"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "d_motor" in err and "--validate none" in err


@pytest.mark.skipif(not os.environ.get("MENAGERIE_ROOT"), reason="needs MENAGERIE_ROOT")
def test_validation_timestep_is_refined_only_where_the_servos_need_it():
    """At 4 ms the Robotiq 2F-85's tendon servo chatters against its force limit while
    the hand closes (against 1 ms: the force differs by its whole limit); the scene
    then runs at 2 ms with twice the steps. The Allegro hands keep the protocol's 4 ms.
    """
    from jaxgrasp.hand import resolve_hand_spec
    from jaxgrasp.validate import _scene as S

    robotiq = resolve_hand_spec("menagerie:robotiq_2f85/2f85")
    allegro = resolve_hand_spec("menagerie:wonik_allegro/right_hand")
    assert S.servo_timestep(resolve_hand_spec("allegro"), 0.004) == 0.004
    assert S.servo_timestep(allegro, 0.004) == 0.004
    assert S.servo_timestep(robotiq, 0.004) == 0.002
    m = mujoco.MjModel.from_xml_path(robotiq)
    ref, _ = S._free_close(m, 0.001)
    coarse, _ = S._free_close(m, 0.004)
    fine, _ = S._free_close(m, 0.002)
    limit = float(np.abs(m.actuator_forcerange).max())
    assert np.abs(coarse - ref).max() > 0.5 * limit
    assert np.abs(fine - ref).max() < 0.05 * limit

    scene = build_scene("menagerie:robotiq_2f85/2f85", "sphere:0.02")
    p = scene.protocol
    assert scene.model.opt.timestep == p.timestep == 0.002
    assert p.steps_per_waypoint * p.timestep == pytest.approx(0.04)
    assert p.steps_per_check * p.timestep == pytest.approx(0.2)
    assert any(s.startswith("timestep 0.004 -> 0.002") for s in scene.substitutions)
    assert build_scene("allegro", "sphere:0.02").protocol.timestep == 0.004


SPATIAL = """
<mujoco>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.02 0.02 0.01"/>
      <site name="s0" pos="0 0.01 0.01"/>
      <body name="finger" pos="0 0 0.01">
        <joint name="j" axis="1 0 0" range="0 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
        <site name="s1" pos="0 0.01 0.03"/>
      </body>
    </body>
  </worldbody>
  <tendon><spatial name="flexor"><site site="s0"/><site site="s1"/></spatial></tendon>
  <actuator>
    <position name="pull" tendon="flexor" kp="100" ctrlrange="0.01 0.05"/>
  </actuator>
</mujoco>
"""


def test_a_spatial_tendon_actuator_is_refused_with_what_to_do(tmp_path):
    from jaxgrasp.hand import HandSpecError

    path = tmp_path / "spatial.xml"
    path.write_text(SPATIAL)
    with pytest.raises(HandSpecError, match="'pull' pulls the spatial tendon 'flexor'"
                       ".*position actuators"):
        load_hand(str(path))


def test_pid_hands_validate_on_c_mujoco(hand_paths, monkeypatch):
    """MJX runs no plugins: a PID hand's MJX scene is refused with what to use, and
    the CLI's automatic backend picks C MuJoCo for it even on an accelerator."""
    import jax

    from jaxgrasp.cli import _choose_backend

    with pytest.raises(ValueError, match="mujoco.pid plugin.*backend='mujoco'"):
        build_scene(hand_paths[0], "sphere:0.02", for_mjx=True)
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert _choose_backend("auto", load_hand(hand_paths[0])) == "mujoco"
    assert _choose_backend("auto", load_hand("parallel_jaw")) == "mjx"
    assert _choose_backend("mjx", load_hand(hand_paths[0])) == "mjx"  # as asked
