"""Validation in physics: scene, protocol verdicts on constructed grasps, both backends."""

from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from jaxgrasp.hand import HandSpecError
from jaxgrasp.io import GraspSet, load_grasps, save_grasps
from jaxgrasp.validate import (
    PROTOCOL,
    build_scene,
    grasps_by_closing,
    joint_targets_to_ctrl,
    summarize,
    validate_grasps,
)

CAN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "objects",
                   "ycb_005_tomato_soup_can.obj")
HAVE_CAN = os.path.isfile(CAN)
BOX = "box:0.02,0.02,0.02"
SPHERE = "sphere:0.02"
ID7 = np.array([0, 0, 0, 1, 0, 0, 0], np.float64)
# Tomato can lying along the world y axis (its own axis is z).
Q_CAN = np.array([np.cos(np.pi / 4), -np.sin(np.pi / 4), 0, 0])
ALLEGRO_OPEN = np.r_[np.zeros(12), 0.3, 0, 0, 0]
ALLEGRO_CLOSED = np.r_[[0, 1.6, 1.7, 1.6] * 3, 1.39, 1.16, 1.64, 1.7]


def jaw_grasps(pre, gr, sq, *, wrist=(0, 0, 0), obj=(0, 0, 0.07), spec=BOX) -> GraspSet:
    """Parallel-jaw grasps: pad centres sit at z = 0.07 in the gripper frame."""
    rows = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(x, np.float64)) for x in (pre, gr, sq))
    )
    wrist = np.atleast_2d(np.asarray(wrist, np.float64))
    n = len(rows[0])
    wrist = np.broadcast_to(wrist, (n, 3))
    w = np.c_[wrist, np.tile([1.0, 0, 0, 0], (n, 1))]
    q = [np.c_[w, r, r] for r in rows]
    return GraspSet(
        hand="parallel_jaw",
        joint_names=("left_slide", "right_slide"),
        obj_path=spec,
        obj_scale=1.0,
        obj_pose=np.r_[np.asarray(obj, np.float64), 1, 0, 0, 0],
        pregrasp_qpos=q[0],
        grasp_qpos=q[1],
        squeeze_qpos=q[2],
    )


# ----------------------------------------------------------------------------- scene


def test_scene_options_and_structure():
    s = build_scene("parallel_jaw", BOX)
    m = s.model
    assert m.opt.timestep == pytest.approx(0.004)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == pytest.approx(10.0)
    assert m.opt.noslip_iterations == 2
    assert np.all(m.opt.gravity == 0)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
    assert m.body_mass[s.obj_body] == pytest.approx(0.1)
    assert m.nmocap == 1 and m.neq >= 2  # the weld + the hand's own jaw coupling
    assert mujoco.mjtEq.mjEQ_WELD in set(m.eq_type.tolist())
    assert s.joint_names == ("left_slide", "right_slide")
    for g in np.r_[s.hand_geoms, s.obj_geoms]:
        assert m.geom_condim[g] == 4
        np.testing.assert_allclose(m.geom_friction[g], [0.6, 0.02, 1e-4])
        np.testing.assert_allclose(m.geom_solref[g], [0.005, 1.0])
        np.testing.assert_allclose(m.geom_solimp[g, :3], [0.5, 0.99, 1e-4])
    # The hand keeps its own filtering: pads never touch each other (contype 2 vs 1).
    assert set(m.geom_contype[s.hand_geoms].tolist()) == {2}


def test_mjx_scene_has_only_hand_object_pairs():
    s = build_scene("allegro", "sphere:0.03", for_mjx=True)
    m = s.model
    assert m.opt.noslip_iterations == 0
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    assert m.npair == len(s.hand_geoms) * len(s.obj_geoms)
    assert np.all(m.pair_dim == 4)
    np.testing.assert_allclose(m.pair_friction[0], [0.6, 0.6, 0.02, 1e-4, 1e-4])


def test_mjx_substitutes_geoms_it_cannot_collide():
    # Shadow: cylinder phalanges vs a mesh object -> capsules; a cylinder object vs the
    # Allegro's boxes -> its prism hull.
    s = build_scene(
        "menagerie:shadow_hand/right_hand", "box:0.03,0.03,0.03", for_mjx=True
    )
    assert any("CYLINDER -> mjGEOM_CAPSULE" in x for x in s.substitutions)
    s = build_scene("allegro", "cylinder:0.03,0.05", for_mjx=True)
    assert any("prism" in x for x in s.substitutions)
    assert s.model.geom_type[s.obj_geoms[0]] == mujoco.mjtGeom.mjGEOM_MESH
    if HAVE_CAN:
        s = build_scene("menagerie:shadow_hand/right_hand", CAN, for_mjx=True)
        types = s.model.geom_type[s.hand_geoms]
        assert mujoco.mjtGeom.mjGEOM_CYLINDER not in set(types.tolist())
        assert any("CAPSULE" in x for x in s.substitutions)


def _hull_vertices(model, geoms):
    """Vertices of MuJoCo's convex hull (what MJX collides) of each mesh geom."""
    out = {}
    for g in geoms:
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mid = model.geom_dataid[g]
            out[model.mesh(mid).name] = int(model.mesh_graph[model.mesh_graphadr[mid]])
    return out


def test_mjx_scene_caps_the_hulls_of_hand_collision_meshes():
    """Menagerie Shadow's fingertip meshes have ~1,100-vertex hulls, which MJX compiled
    for more than 12 minutes; MJX scenes cap every hand collision hull at
    MJX_MAX_HULL_VERTICES (MuJoCo's maxhullvert), C scenes keep the full hulls."""
    from jaxgrasp.validate._scene import MJX_MAX_HULL_VERTICES as cap

    hand, obj = "menagerie:shadow_hand/right_hand", "sphere:0.03"
    c = build_scene(hand, obj)
    x = build_scene(hand, obj, for_mjx=True)
    full = _hull_vertices(c.model, c.hand_geoms)
    capped = _hull_vertices(x.model, x.hand_geoms)
    assert set(full) == set(capped) and len(full) >= 3
    assert max(full.values()) > 1000
    assert all(capped[n] == min(full[n], cap) for n in full), (full, capped)
    (note,) = [t for t in x.substitutions if "hand mesh hulls" in t]
    assert "f_distal_pst" in note and "th_distal_pst" in note
    assert not any("hand mesh hulls" in t for t in c.substitutions)
    # A hand whose collision geoms are all primitives is left alone.
    a = build_scene("allegro", obj, for_mjx=True)
    assert not any("hand mesh hulls" in t for t in a.substitutions)


@pytest.mark.skipif(not HAVE_CAN, reason="shared objects not available")
def test_c_scene_simplifies_the_object_hull_within_its_tolerance():
    """C scenes collide a mesh object through its hull simplified within
    ``hull_tolerance`` (recorded as a substitution); ``None`` keeps the whole hull."""
    from jaxgrasp.geometry import convex_pieces, load_object

    ((hv, _),) = convex_pieces(load_object(CAN, sdf_resolution=16, num_surface_points=16))
    full = build_scene("allegro", CAN, hull_tolerance=None)
    simple = build_scene("allegro", CAN)  # default tolerance
    g_full, g_simple = full.obj_geoms[0], simple.obj_geoms[0]
    n_full = full.model.mesh_vertnum[full.model.geom_dataid[g_full]]
    n_simple = simple.model.mesh_vertnum[simple.model.geom_dataid[g_simple]]
    assert n_full == len(hv) and n_simple < 0.5 * n_full
    assert any(f"{n_full} -> {n_simple}" in x for x in simple.substitutions)
    assert not any("hull vertices" in x for x in full.substitutions)
    # Every hull vertex lies within the tolerance of the simplified mesh MuJoCo collides.
    import trimesh

    m = simple.model
    mid = m.geom_dataid[g_simple]
    va, fa = m.mesh_vertadr[mid], m.mesh_faceadr[mid]
    V = m.mesh_vert[va: va + m.mesh_vertnum[mid]]
    F = m.mesh_face[fa: fa + m.mesh_facenum[mid]]
    # MuJoCo stores mesh vertices in the mesh's own frame: place them like the geom.
    R = m.geom_quat[g_simple]
    Rm = np.zeros(9)
    mujoco.mju_quat2Mat(Rm, R)
    Vw = V @ Rm.reshape(3, 3).T + m.geom_pos[g_simple]
    _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(Vw, F), hv)
    assert dist.max() <= 5e-4 + 1e-6


def test_joint_targets_to_ctrl_uses_each_actuators_force_law():
    s = build_scene("parallel_jaw", BOX)
    np.testing.assert_allclose(
        joint_targets_to_ctrl(s, np.array([[0.01, 0.01]])), [[0.01, 0.01]]
    )
    # Robotiq 2F-85: one 0..255 actuator on a tendon, gain 0.3137 vs bias -100 * length.
    s = build_scene("menagerie:robotiq_2f85/2f85", BOX)
    m = s.model
    q = np.zeros((1, s.n_joints))
    for name in ("right_driver_joint", "left_driver_joint"):
        q[0, s.joint_names.index(name)] = 0.4
    ctrl = joint_targets_to_ctrl(s, q)
    assert 0 < ctrl[0, 0] < 255
    d = mujoco.MjData(m)
    d.qpos[s.hand_qadr] = q[0]
    d.ctrl[:] = ctrl[0]
    mujoco.mj_forward(m, d)
    assert (
        abs(d.actuator_force[0]) < 1e-6
    )  # the force law balances at the target length
    assert ctrl[0, 0] > 0.4 * 100  # a naive ctrl = angle would barely close the gripper


# ------------------------------------------------------------------------ verdicts


def test_caged_box_passes_and_open_or_far_grasps_fail():
    gs = GraspSet(**{**jaw_grasps(0.035, 0.02, 0.01).__dict__})
    far = jaw_grasps(0.035, 0.02, 0.01, wrist=(0, 0, -0.5))
    loose = jaw_grasps(0.035, 0.03, 0.03)
    both = GraspSet(
        hand=gs.hand,
        joint_names=gs.joint_names,
        obj_path=BOX,
        obj_scale=1.0,
        obj_pose=np.r_[0, 0, 0.07, 1, 0, 0, 0],
        pregrasp_qpos=np.r_[gs.pregrasp_qpos, far.pregrasp_qpos, loose.pregrasp_qpos],
        grasp_qpos=np.r_[gs.grasp_qpos, far.grasp_qpos, loose.grasp_qpos],
        squeeze_qpos=np.r_[gs.squeeze_qpos, far.squeeze_qpos, loose.squeeze_qpos],
    )
    v = validate_grasps(both, workers=2)
    e = v.extras
    assert e["valid/success"].tolist() == [True, False, False]
    assert e["valid/displacement"].shape == (3, 6) and e[
        "valid/rotation_deg"
    ].shape == (3, 6)
    assert np.all(e["valid/displacement"][0] < 0.01)
    assert e["valid/contact_links"][0] == 2 and e["valid/contact_links"][1] == 0
    assert np.all(
        e["valid/displacement"][1] >= PROTOCOL.max_displacement
    )  # nothing holds it
    assert e["valid/status"].tolist() == ["ok", "moved", "moved"]
    assert v.meta["validation"]["backend"] == "mujoco"


def test_object_inside_the_hand_fails_at_once():
    # Box centred in the palm block: deep pre-grasp penetration.
    v = validate_grasps(jaw_grasps(0.035, 0.02, 0.01, obj=(0, 0, 0.02)))
    e = v.extras
    assert not e["valid/success"][0]
    assert e["valid/status"][0] == "pregrasp_penetration"
    assert e["valid/pregrasp_penetration"][0] > PROTOCOL.max_pregrasp_penetration
    assert np.all(np.isnan(e["valid/displacement"][0]))  # never simulated


@pytest.mark.skipif(not HAVE_CAN, reason="shared objects not available")
def test_allegro_power_grasp_passes_and_a_single_finger_fails():
    pose = np.r_[-0.025, 0, 0.046, Q_CAN]
    good = grasps_by_closing("allegro", CAN, pose, ID7, ALLEGRO_OPEN, ALLEGRO_CLOSED)
    closed_ff = ALLEGRO_OPEN.copy()
    closed_ff[:4] = ALLEGRO_CLOSED[:4]  # only the index finger closes
    one = grasps_by_closing(
        "allegro", CAN, np.r_[0.0, 0.03, 0.06, Q_CAN], ID7, ALLEGRO_OPEN, closed_ff
    )
    assert one.extras == {}
    gs = GraspSet(
        hand="allegro",
        joint_names=good.joint_names,
        obj_path=CAN,
        obj_scale=1.0,
        obj_pose=np.r_[good.obj_pose, one.obj_pose],
        pregrasp_qpos=np.r_[good.pregrasp_qpos, one.pregrasp_qpos],
        grasp_qpos=np.r_[good.grasp_qpos, one.grasp_qpos],
        squeeze_qpos=np.r_[good.squeeze_qpos, one.squeeze_qpos],
    )
    v = validate_grasps(gs, workers=2)
    e = v.extras
    assert e["valid/success"].tolist() == [True, False], e["valid/displacement"]
    assert e["valid/contact_links"][0] >= 3
    assert e["valid/contact_links"][1] <= 2
    assert e["valid/penetration_depth"][0] < 0.005


def test_shared_closing_phase_is_bit_identical_to_rerunning_it():
    from jaxgrasp.validate._mujoco import run_one
    from jaxgrasp.validate._protocol import make_plan

    gs = jaw_grasps([0.035, 0.035], [0.02, 0.025], [0.01, 0.02])
    s = build_scene("parallel_jaw", BOX)
    plan = make_plan(s, gs.pregrasp_qpos, gs.grasp_qpos, gs.squeeze_qpos, gs.obj_pose)
    for i in range(2):
        d1, d2 = mujoco.MjData(s.model), mujoco.MjData(s.model)
        a = run_one(s, plan, i, d1, d2, share_closing=True, early_exit=False)
        b = run_one(s, plan, i, d1, d2, share_closing=False, early_exit=False)
        np.testing.assert_array_equal(a["disp"], b["disp"])
        np.testing.assert_array_equal(a["rot"], b["rot"])


def test_trace_runs_the_closing_whatever_the_record_interval():
    # A caged box that holds and a loose one that is lost: the trace must replay the
    # protocol (closing included) at any record interval, not only at divisors of the
    # waypoint segment (every=25 > 10 steps per waypoint once skipped the closing).
    from jaxgrasp.validate import trace_grasp

    both = jaw_grasps([0.035, 0.035], [0.02, 0.03], [0.01, 0.03])
    v = validate_grasps(both, workers=1)
    assert v.extras["valid/success"].tolist() == [True, False]
    spw, cs = PROTOCOL.steps_per_waypoint, PROTOCOL.closing_steps
    for i in range(2):
        tr = {e: trace_grasp(both, i, every=e) for e in (1, 25)}
        a, b = tr[1], tr[25]
        assert a["obj_pos"].shape[1] == PROTOCOL.closing_steps + PROTOCOL.test_steps + 1
        np.testing.assert_array_equal(a["obj_pos"][:, ::25], b["obj_pos"])
        np.testing.assert_array_equal(a["rot_deg"][:, ::25], b["rot_deg"])
        np.testing.assert_allclose(b["t"][1], 25 * PROTOCOL.timestep)
        assert b["timestep"] == PROTOCOL.timestep
        # Same physics as the validator: its per-direction maxima over the check points.
        checks = cs + np.arange(1, PROTOCOL.n_checks + 1) * PROTOCOL.steps_per_check
        disp = np.linalg.norm(a["obj_pos"][:, checks], axis=-1).max(axis=1)
        rot = a["rot_deg"][:, checks].max(axis=1)
        passed = v.extras["valid/direction_pass"][i].astype(bool)
        assert passed.all() == (i == 0)
        # Directions that pass ran all their checks in the validator: the same maxima.
        np.testing.assert_allclose(disp[passed], v.extras["valid/displacement"][i][passed],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(rot[passed], v.extras["valid/rotation_deg"][i][passed],
                                   rtol=0, atol=1e-9)
        # The others stopped at their first failing check (early exit).
        lost = (disp >= PROTOCOL.max_displacement) | (rot >= PROTOCOL.max_rotation_deg)
        np.testing.assert_array_equal(lost, ~passed)
    assert spw % 25  # the interval that used to skip the closing


def test_settle_exit_stops_resting_grasps_early_and_keeps_the_verdicts():
    from jaxgrasp.validate import SETTLE_TIME

    # Caged (holds), loose (slides out), far (nothing touches).
    gs = jaw_grasps([0.035] * 3, [0.02, 0.03, 0.02], [0.01, 0.03, 0.01])
    far = jaw_grasps(0.035, 0.02, 0.01, wrist=(0, 0, -0.5))
    gs = GraspSet(**{**gs.__dict__,
                     "pregrasp_qpos": np.r_[gs.pregrasp_qpos[:2], far.pregrasp_qpos],
                     "grasp_qpos": np.r_[gs.grasp_qpos[:2], far.grasp_qpos],
                     "squeeze_qpos": np.r_[gs.squeeze_qpos[:2], far.squeeze_qpos]})
    full = validate_grasps(gs, workers=2).extras
    fast = validate_grasps(gs, workers=2, settle_exit=True)
    e = fast.extras
    assert full["valid/success"].tolist() == [True, False, False]
    np.testing.assert_array_equal(e["valid/success"], full["valid/success"])
    np.testing.assert_array_equal(e["valid/direction_pass"], full["valid/direction_pass"])
    assert np.all(np.isnan(full["valid/settled_s"]))
    # The caged box is at rest: every direction stops early, after at least SETTLE_TIME.
    t = e["valid/settled_s"][0]
    assert np.all(np.isfinite(t)), t
    assert np.all(t >= SETTLE_TIME - 1e-9) and np.all(t < PROTOCOL.test_steps * PROTOCOL.timestep)
    # Failing directions never settle (the object is on its way out).
    assert np.all(np.isnan(e["valid/settled_s"][1:][~e["valid/direction_pass"][1:]]))
    # Its displacement up to the exit is what the full run saw by then: small.
    assert np.all(e["valid/displacement"][0] < 0.5 * PROTOCOL.max_displacement)
    assert fast.meta["validation"]["settle_exit"] is True
    with pytest.raises(ValueError, match="C backend"):
        validate_grasps(gs, backend="mjx", settle_exit=True)


def test_progress_labels_roundtrip_and_summary(tmp_path):
    gs = jaw_grasps([0.035] * 3, [0.02, 0.02, 0.03], [0.01, 0.012, 0.03])
    seen = []
    v = validate_grasps(
        gs, workers=2, progress=lambda done, total: seen.append((done, total))
    )
    assert seen[-1] == (3, 3) and [d for d, _ in seen] == [1, 2, 3]
    path = str(tmp_path / "g.npz")
    save_grasps(path, v)
    back = load_grasps(path)
    np.testing.assert_array_equal(
        back.extras["valid/success"], v.extras["valid/success"]
    )
    assert back.meta["validation"]["protocol"]["max_displacement"] == 0.05
    s = summarize(v)
    assert s["n"] == 3 and s["n_success"] == 2 and "penetration_max_mm" in s


def test_bad_inputs_give_clear_errors():
    gs = jaw_grasps(0.035, 0.02, 0.01)
    with pytest.raises(ValueError, match="backend"):
        validate_grasps(gs, backend="bullet")
    bad = GraspSet(
        hand="no_such_hand",
        joint_names=gs.joint_names,
        obj_path=BOX,
        obj_scale=1.0,
        obj_pose=gs.obj_pose,
        pregrasp_qpos=gs.pregrasp_qpos,
        grasp_qpos=gs.grasp_qpos,
        squeeze_qpos=gs.squeeze_qpos,
    )
    with pytest.raises(HandSpecError, match="unknown hand"):
        validate_grasps(bad)
    missing = GraspSet(**{**gs.__dict__, "obj_path": np.array(["/nope/mesh.obj"])})
    with pytest.raises((FileNotFoundError, ValueError), match="mesh.obj"):
        validate_grasps(missing)
    wide = GraspSet(**{**bad.__dict__, "hand": "allegro"})
    with pytest.raises(ValueError, match="16 joints"):
        validate_grasps(wide)
    three = jaw_grasps(np.full(3, 0.035), np.full(3, 0.02), np.full(3, 0.01))
    three.grasp_qpos[2, 7] = np.nan
    with pytest.raises(ValueError, match=r"grasp_qpos has non-finite values .* in 1 of 3 "
                                         r"grasps \(indices 2\)"):
        validate_grasps(three)


# ------------------------------------------------------------------ C vs MJX agreement


def agreement_set(n: int = 50) -> GraspSet:
    """Perturbations of a good parallel-jaw grasp of a 2 cm sphere: object offsets up to
    2.5 cm, widths and squeezes; a mix of holds and drops. (A sphere, not a box: MJX's
    box-box collision runs 8x slower than sphere-box on a CPU, 1.8k vs 14.7k env-steps/s.)"""
    rng = np.random.default_rng(5)
    off = rng.uniform(-1, 1, (n, 3)) * np.array([0.014, 0.008, 0.025])
    yaw = rng.uniform(-0.6, 0.6, n)
    gr = rng.uniform(0.019, 0.026, n)
    sq = gr - rng.uniform(-0.002, 0.012, n)
    gs = jaw_grasps(np.full(n, 0.038), gr, np.clip(sq, 0.0, 0.04), spec=SPHERE)
    gs.obj_pose[:, :3] = np.array([0, 0, 0.07]) + off
    gs.obj_pose[:, 3:] = np.c_[
        np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)
    ]
    return gs


@pytest.mark.slow
def test_mujoco_and_mjx_agree_on_50_grasps():
    gs = agreement_set(50)
    c = validate_grasps(gs, backend="mujoco", workers=2)
    x = validate_grasps(gs, backend="mjx", batch_size=10)
    sc, sx = c.extras["valid/success"], x.extras["valid/success"]
    assert 0.2 < sc.mean() < 0.8, sc.mean()  # a mixed set
    agree = float(np.mean(sc == sx))
    # Measured: 50/50 equal with MJX_DEFAULTS (Newton 30 / line search 20); 31/50 with
    # 4 / 4, where MJX's unconverged solver lets squeezed grasps slip. Disagreements
    # that remain would be grasps on a threshold (moved ~5 cm or turned ~15 degrees in
    # one backend, just under in the other: float32 MJX, no noslip in MJX).
    dis = np.flatnonzero(sc != sx)
    near = [
        float(np.nanmax(np.abs(c.extras["valid/displacement"][i] - 0.05))) for i in dis
    ]
    assert agree >= 0.95, (agree, dis, near)
    assert x.meta["validation"]["mjx"]["compile_s"] > 0
    np.testing.assert_array_equal(
        c.extras["valid/status"] == "pregrasp_penetration",
        x.extras["valid/status"] == "pregrasp_penetration",
    )
    # The program's Cholesky factorizations and triangular solves are plain XLA, not
    # jaxlib's batched LAPACK calls that deadlocked a mesh-hand run (jaxgrasp/_xla_linalg).
    from jaxgrasp._xla_linalg import lapack_calls
    from jaxgrasp.validate import _mjx

    assert x.meta["validation"]["mjx"]["options"]["linalg"] == "xla"
    (compiled, _), = [v for k, v in _mjx._CACHE.items() if k[-2] == 10]
    assert lapack_calls(compiled.as_text()) == []


def test_mjx_options_are_checked():
    gs = jaw_grasps([0.035], [0.02], [0.01])
    with pytest.raises(ValueError, match="unknown MJX option.*'iteration'"):
        validate_grasps(gs, backend="mjx", mjx_options=dict(iteration=5))
    with pytest.raises(ValueError, match="linalg='cuda'.*'xla', 'lapack'"):
        validate_grasps(gs, backend="mjx", mjx_options=dict(linalg="cuda"))
    with pytest.raises(ValueError, match="batch_size must be a positive integer"):
        validate_grasps(gs, backend="mjx", batch_size=0)


@pytest.mark.slow
def test_mjx_chunks_are_small_on_a_cpu_and_padding_keeps_the_labels():
    """Default chunk: 2 grasps on a CPU; 3 grasps run as two chunks (the second padded)
    and get C MuJoCo's labels."""
    import jax

    from jaxgrasp.validate import MJX_CHUNK_ACCELERATOR, MJX_CHUNK_CPU

    gs = agreement_set(50).select(np.arange(3))
    x = validate_grasps(gs, backend="mjx")
    want = MJX_CHUNK_CPU if jax.default_backend() == "cpu" else MJX_CHUNK_ACCELERATOR
    assert x.meta["validation"]["mjx"]["chunk"] == min(want, 3)
    c = validate_grasps(gs, backend="mujoco", workers=1)
    np.testing.assert_array_equal(x.extras["valid/success"], c.extras["valid/success"])


def test_interrupted_validation_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    import jaxgrasp.validate as V
    from jaxgrasp.validate import _mujoco

    monkeypatch.setattr(V, "_CHUNK_C", 2)
    gs = jaw_grasps([0.035] * 5, [0.02, 0.03, 0.02, 0.025, 0.03], [0.01, 0.03, 0.012, 0.02, 0.03])
    ref = validate_grasps(gs, workers=1).extras
    ck = tmp_path / "v.partial.npz"
    real = _mujoco.run_one
    calls = []

    def dies_on_third(*a, **k):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(_mujoco, "run_one", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        validate_grasps(gs, workers=1, checkpoint=ck)
    with np.load(ck) as z:
        assert z["__done__"].tolist() == [True, True, False, False, False]
    counted = []
    monkeypatch.setattr(_mujoco, "run_one", lambda *a, **k: counted.append(1) or real(*a, **k))
    e = validate_grasps(gs, workers=1, checkpoint=ck).extras
    assert len(counted) == 3  # only the grasps not yet done
    for k in ("valid/success", "valid/displacement", "valid/status", "valid/contact_links"):
        np.testing.assert_array_equal(e[k], ref[k])
    with pytest.raises(V.CheckpointMismatch, match="other grasps or settings"):
        validate_grasps(gs, workers=1, checkpoint=ck, noslip_iterations=0)
    ck.write_bytes(b"junk")
    with pytest.raises(ValueError, match="could not read validation checkpoint"):
        validate_grasps(gs, workers=1, checkpoint=ck)


def test_cli_notes_that_mjx_on_a_cpu_is_slow(capsys):
    import jax

    from jaxgrasp.cli import _note_mjx_on_cpu

    _note_mjx_on_cpu("mujoco")
    _note_mjx_on_cpu(None)
    assert capsys.readouterr().err == ""
    _note_mjx_on_cpu("mjx")
    err = capsys.readouterr().err
    assert ("--backend mujoco" in err) == (jax.default_backend() == "cpu")


def test_scene_options_are_the_protocols_whatever_the_hand_sets(capfd):
    """Menagerie's MJX Shadow sets solver iterations 1 / line search 4 (LEAP impratio
    100): the scene runs MuJoCo's defaults and the protocol's options, and attaching the
    hand does not make MuJoCo warn about the conflict."""
    path = os.path.join(os.environ["MENAGERIE_ROOT"], "shadow_hand", "mjx", "right_hand.xml")
    assert mujoco.MjModel.from_xml_path(path).opt.iterations == 1
    capfd.readouterr()
    m = build_scene(path, "sphere:0.03").model
    assert (m.opt.iterations, m.opt.ls_iterations) == (100, 50)
    assert (m.opt.timestep, m.opt.impratio) == (0.004, 10.0)
    assert "conflict" not in "".join(capfd.readouterr())


def test_cli_validates_files_and_folders(tmp_path, capsys):
    """``jaxgrasp validate`` labels a file in place; several files or a folder go one
    after another (into an --out folder under their own names), a broken file among
    them is reported and skipped (exit 1), and ``--resume`` skips files already
    labelled."""
    from jaxgrasp.cli import main as cli_main

    src = tmp_path / "src"
    src.mkdir()
    # The caged box holds; the same grasp with the jaws wide open does not.
    save_grasps(str(src / "caged.npz"), jaw_grasps(0.035, 0.02, 0.01))
    save_grasps(str(src / "open.npz"), jaw_grasps(0.035, 0.035, 0.035))
    assert cli_main(["validate", str(src / "caged.npz"), "--quiet"]) == 0
    assert load_grasps(str(src / "caged.npz")).extras["valid/success"].tolist() == [True]
    assert "success rate 100.0%" in capsys.readouterr().out

    out = tmp_path / "labelled"
    (src / "broken.npz").write_bytes(b"not a grasp file")
    rc = cli_main(["validate", str(src), "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 1 and "broken.npz" in captured.err and "Traceback" not in captured.err
    assert "2 of 3 files validated" in captured.out
    assert sorted(os.listdir(out)) == ["caged.npz", "caged.npz.json", "open.npz",
                                       "open.npz.json"]
    assert load_grasps(str(out / "open.npz")).extras["valid/success"].tolist() == [False]
    os.unlink(src / "broken.npz")
    mtime = os.path.getmtime(out / "open.npz")
    assert cli_main(["validate", str(src), "--out", str(out), "--resume", "--quiet"]) == 0
    assert capsys.readouterr().err.count("already validated") == 2
    assert os.path.getmtime(out / "open.npz") == mtime
    assert cli_main(["validate", str(src / "caged.npz"), str(src / "open.npz"), "--out",
                     str(out / "caged.npz"), "--quiet"]) == 2
    assert "--out is a folder" in capsys.readouterr().err


def test_a_finer_timestep_keeps_the_protocols_durations(tmp_path, capsys):
    """``--timestep`` divides DexGraspBench's 4 ms by a whole number and multiplies the
    steps (same 0.4 s segments, 2 s test); the file records what ran; other values are
    refused before any work."""
    from jaxgrasp.cli import main as cli_main

    p = PROTOCOL.at_timestep(0.001)
    assert (p.timestep, p.steps_per_waypoint, p.steps_per_check) == (0.001, 40, 200)
    assert p.closing_steps * p.timestep == pytest.approx(0.8)
    assert p.test_steps * p.timestep == pytest.approx(2.0)
    assert PROTOCOL.at_timestep(0.004) == PROTOCOL
    for bad in (0.003, 0.0, -0.002, 0.008):
        with pytest.raises(ValueError, match="divided by a whole number"):
            PROTOCOL.at_timestep(bad)
    f = str(tmp_path / "caged.npz")
    save_grasps(f, jaw_grasps(0.035, 0.02, 0.01))
    assert cli_main(["validate", f, "--timestep", "0.002", "--quiet"]) == 0
    v = load_grasps(f)
    assert v.extras["valid/success"].tolist() == [True]
    assert v.meta["validation"]["protocol"]["timestep"] == 0.002
    assert v.meta["validation"]["protocol"]["steps_per_check"] == 100
    assert cli_main(["validate", f, "--timestep", "0.003", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--timestep must be 0.004 s divided by a whole number" in err


def test_mjx_is_imported_without_the_warp_lines():
    """mujoco.mjx prints "Failed to import warp: ..." to stdout when the optional Warp
    backend is missing; jaxgrasp's import hides exactly those lines, keeps the rest."""
    probe = (
        "import sys\n"
        "print('before')\n"
        "from jaxgrasp._util import import_mjx\n"
        "mjx = import_mjx()\n"
        "assert mjx is sys.modules['mujoco.mjx'] and hasattr(mjx, 'put_model')\n"
        "assert import_mjx() is mjx\n"
        "print('after')\n"
    )
    raw = subprocess.run([sys.executable, "-c", "from mujoco import mjx"],
                         capture_output=True, text=True, check=True)
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True)
    # Where Warp is not installed (as here) the plain import prints the lines, so this
    # fails without the filter; where it is, it checks that nothing else is lost.
    assert out.stdout.splitlines() == ["before", "after"], (out.stdout, raw.stdout)
