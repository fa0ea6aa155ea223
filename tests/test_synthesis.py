"""Synthesis: energy terms, gradients, batching, determinism, outputs, CLI, bad input."""

import dataclasses
import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jaxgrasp as jg
from jaxgrasp import geometry, io
from jaxgrasp.cli import main as cli_main
from jaxgrasp.energy import TERMS, EnergyWeights, energy_terms, total_energy
from jaxgrasp.synthesis import (
    SynthesisConfig,
    build_problem,
    canonical_posture,
    initialize,
    synthesize,
)

CONFIG = SynthesisConfig(num=6, batch_size=6, steps=20, polish_steps=10, block=10, seed=3)


@pytest.fixture(scope="module")
def sphere():
    return geometry.load_object("sphere:0.035")


@pytest.fixture(scope="module")
def problem(sphere):
    return build_problem("allegro", sphere, CONFIG)


@pytest.fixture(scope="module")
def run(sphere):
    return synthesize("allegro", sphere, CONFIG, progress=False)


def test_problem_has_one_contact_slot_per_finger(problem):
    prob, info = problem
    assert prob.contact_slots.shape[0] == 4  # Allegro: four fingers
    assert np.all(np.asarray(prob.contact_counts) > 0)
    np.testing.assert_allclose(np.linalg.norm(info["approach"]), 1.0)
    q_c = canonical_posture(prob.hand)
    assert np.all(q_c >= np.asarray(prob.hand.joint_lower))
    assert np.all(q_c <= np.asarray(prob.hand.joint_upper))


def test_palm_contact_adds_a_slot_on_the_palm(sphere, problem):
    prob, info = build_problem("allegro", sphere, dataclasses.replace(CONFIG, palm_contact=True))
    slots, counts = np.asarray(prob.contact_slots), np.asarray(prob.contact_counts)
    assert slots.shape[0] == 5  # four fingers + the palm
    palm = [prob.hand.body_names[prob.cand_body[m]] for m in slots[4, :counts[4]]]
    assert counts[4] > 0 and set(palm) == {"palm"}
    for k in range(4):  # the finger slots are the default's
        fingers = {prob.hand.body_names[prob.cand_body[m]] for m in slots[k, :counts[k]]}
        assert "palm" not in fingers
    np.testing.assert_array_equal(slots[:4, :counts[:4].max()],
                                  np.asarray(problem[0].contact_slots)[:, :counts[:4].max()])
    st = initialize(prob, info, 4, CONFIG, seed=1)
    assert np.all(np.isin(np.asarray(st.contact_idx)[:, 4], slots[4, :counts[4]]))


def test_pad_cone_setting_reaches_the_candidates(sphere, problem):
    prob = build_problem("allegro", sphere, dataclasses.replace(CONFIG, pad_cos=0.5))[0]
    wide = build_problem("allegro", sphere, dataclasses.replace(CONFIG, pad_cos=0.2))[0]
    assert wide.cand_points.shape == prob.cand_points.shape  # 12 per link either way
    assert not np.allclose(np.asarray(wide.cand_normals), np.asarray(prob.cand_normals))


def test_least_width_across_a_box_and_its_batch():
    from jaxgrasp.synthesis import least_width_across

    half = np.array([0.035, 0.08, 0.105])
    corners = np.array(np.meshgrid(*[[-1, 1]] * 3, indexing="ij")).reshape(3, -1).T * half
    # Along x the hand closes over the 16 cm side; along y or z over the 7 cm one.
    np.testing.assert_allclose(least_width_across(corners, np.eye(3), n_angles=36),
                               [0.16, 0.07, 0.07], atol=1e-12)
    dirs = np.random.default_rng(0).normal(size=(5, 3))
    batch = least_width_across(corners, dirs)
    loop = [least_width_across(corners, d[None])[0] for d in dirs]
    np.testing.assert_allclose(batch, loop, rtol=0, atol=0)
    assert np.all(batch >= 0.07 - 1e-12) and np.all(batch <= np.linalg.norm(2 * half))
    with pytest.raises(ValueError, match="non-zero"):
        least_width_across(corners, np.zeros((1, 3)))


def test_init_pool_prefers_approaches_across_the_thin_side():
    """A flat box: uniform surface samples approach its broad faces (across the 16 cm
    side) about half the time; the width-weighted pool almost never."""
    box = geometry.load_object("box:0.035,0.08,0.105")
    counts = {}
    for pool in (1.0, 3.0):
        cfg = dataclasses.replace(CONFIG, init_pool=pool, init_cone_deg=0.0)
        prob, info = build_problem("allegro", box, cfg)
        a = initialize(prob, info, 64, cfg, seed=2)
        b = initialize(prob, info, 64, cfg, seed=2)
        np.testing.assert_array_equal(a.t, b.t)  # reproducible
        approach = np.einsum("bij,j->bi", np.asarray(a.R), info["approach"])
        counts[pool] = int(np.sum(np.abs(approach[:, 0]) > 0.9))  # along the thin x axis
    assert counts[1.0] >= 20, counts
    assert counts[3.0] <= 3, counts


def test_grip_axis_separates_opposed_slots():
    from jaxgrasp.synthesis import grip_axis

    a = np.array([0.0, 0.0, 1.0])
    jaws = np.array([[0.0, 0.04, 0.0], [0.0, -0.04, 0.01]])
    g = grip_axis(jaws, a)
    assert abs(abs(g[1]) - 1.0) < 1e-12 and abs(g @ a) < 1e-12
    # Three fingers in a row along y at x = +3 cm, a thumb at x = -5 cm: the axis is x
    # (thumb against fingers), not the row of fingers (y).
    hand = np.array([[0.03, -0.02, 0], [0.03, 0.0, 0], [0.03, 0.02, 0], [-0.05, 0.0, 0]])
    g = grip_axis(hand, a)
    assert abs(g[0]) > 0.99, g
    assert grip_axis(hand[:1], a) is None  # one slot: nothing to align
    assert grip_axis(np.zeros((3, 3)), a) is None  # all alike


def test_least_width_direction_of_a_box():
    from jaxgrasp.synthesis import least_width_across

    half = np.array([0.035, 0.08, 0.105])
    corners = np.array(np.meshgrid(*[[-1, 1]] * 3, indexing="ij")).reshape(3, -1).T * half
    w, u = least_width_across(corners, np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
                              return_direction=True)
    np.testing.assert_allclose(w, [0.07, 0.07], atol=1e-12)
    np.testing.assert_allclose(np.abs(u[:, 0]), [1.0, 1.0], atol=1e-12)  # across x


def test_init_roll_turns_the_grip_axis_across_the_thin_side():
    """Approaching the flat box from its narrow sides, ``init_roll="width"`` turns the
    hand's grip axis onto the box's thin x axis (within the roll jitter); the uniform
    roll does not. The candidates' approach directions are unchanged."""
    box = geometry.load_object("box:0.035,0.08,0.105")
    R = {}
    for mode in ("uniform", "width"):
        cfg = dataclasses.replace(CONFIG, init_pool=3.0, init_cone_deg=0.0, init_roll=mode,
                                  init_roll_jitter_deg=20.0)
        prob, info = build_problem("allegro", box, cfg)
        R[mode] = np.asarray(initialize(prob, info, 32, cfg, seed=2).R)
    approach = {m: R[m] @ info["approach"] for m in R}
    np.testing.assert_allclose(approach["uniform"], approach["width"], atol=1e-9)
    g = {m: R[m] @ info["grip_axis"] for m in R}
    narrow = np.abs(approach["width"][:, 0]) < 0.1  # not onto the broad faces
    assert narrow.sum() >= 28
    assert np.all(np.abs(g["width"][narrow, 0]) >= np.cos(np.radians(20.0)) - 1e-9)
    assert np.mean(np.abs(g["uniform"][narrow, 0]) >= np.cos(np.radians(20.0))) < 0.6
    with pytest.raises(ValueError, match="init_roll"):
        dataclasses.replace(CONFIG, init_roll="random")
    for bad in (-1.0, 200.0, float("nan"), "30"):
        with pytest.raises(ValueError, match="init_roll_jitter_deg"):
            dataclasses.replace(CONFIG, init_roll_jitter_deg=bad)


def test_initialization_is_reproducible_and_faces_the_object(problem):
    prob, info = problem
    a = initialize(prob, info, 8, CONFIG, seed=1)
    b = initialize(prob, info, 8, CONFIG, seed=1)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.contact_idx, b.contact_idx)
    R = np.asarray(a.R)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    # The approach axis points toward the object centre (within the jitter cone + margin).
    approach_world = R @ info["approach"]
    centre_world = np.einsum("bij,j->bi", R, info["grasp_centre"]) + np.asarray(a.t)
    to_obj = -centre_world / np.linalg.norm(centre_world, axis=1, keepdims=True)
    assert np.all(np.sum(approach_world * to_obj, axis=1) > 0.3)
    # Every contact index belongs to its finger's slot.
    slots = np.asarray(prob.contact_slots)
    for k in range(slots.shape[0]):
        assert np.all(np.isin(np.asarray(a.contact_idx)[:, k], slots[k]))


def test_energy_batched_equals_loop(problem):
    prob, info = problem
    st = initialize(prob, info, 3, CONFIG, seed=2)
    T = st.T_world_root()
    batched = energy_terms(prob, T, st.q, st.contact_idx)
    for i in range(3):
        single = energy_terms(prob, T[i: i + 1], st.q[i: i + 1], st.contact_idx[i: i + 1])
        for k in TERMS + ("metric",):
            np.testing.assert_allclose(batched[k][i], single[k][0], rtol=1e-9, atol=1e-12, err_msg=k)



def test_switch_proposal_energy_equals_full_energy(problem):
    """The optimizer evaluates a contact switch from the contact terms alone, reusing the
    pose terms: that must equal the full energy at the proposed contacts."""
    from jaxgrasp.synthesis import _energy, _energy_switched

    prob, info = problem
    st = initialize(prob, info, 4, CONFIG, seed=5)
    weights = {k: jnp.asarray(getattr(CONFIG.weights, k)) for k in TERMS + ("fc_cap",)}
    w = jnp.zeros_like(st.t)
    E, terms = _energy(prob, CONFIG, weights, st.t, st.R, w, st.q, st.contact_idx)
    counts = np.asarray(prob.contact_counts)
    slots = np.asarray(prob.contact_slots)
    new_idx = jnp.asarray(slots[np.arange(slots.shape[0]), counts - 1][None].repeat(4, 0))
    assert not np.array_equal(new_idx, st.contact_idx)
    E_full, _ = _energy(prob, CONFIG, weights, st.t, st.R, w, st.q, new_idx)
    E_switched = _energy_switched(prob, CONFIG, weights, terms, st.t, st.R, w, st.q, new_idx)
    np.testing.assert_allclose(E_switched, E_full, rtol=1e-12, atol=1e-12)
    assert not np.allclose(E_full, E)

def test_energy_gradient_matches_finite_differences(problem):
    prob, info = problem
    st = initialize(prob, info, 2, CONFIG, seed=4)
    idx = st.contact_idx

    def f(t, q):
        T = jg.lie.make_transform(st.R, t)
        return jnp.sum(total_energy(energy_terms(prob, T, q, idx), CONFIG.weights))

    check_grads(f, (st.t, st.q), order=1, modes=("rev",), atol=1e-4, rtol=1e-3, eps=1e-6)
    g = jax.grad(f, argnums=(0, 1))(st.t, st.q)
    assert all(np.all(np.isfinite(x)) for x in g)


def test_hold_term_is_the_need_to_hold_the_push_and_off_unless_weighted(sphere, problem):
    from jaxgrasp.metrics import need_to_hold
    from jaxgrasp.synthesis import _block_settings, _energy, center_of_mass

    prob0, info = problem
    assert prob0.com is None  # not weighted: no centre of mass, the term is 0
    cfg = dataclasses.replace(
        CONFIG, polish_weights=dataclasses.replace(CONFIG.polish_weights, hold=3.0))
    prob, _ = build_problem("allegro", sphere, cfg)
    np.testing.assert_allclose(prob.com, center_of_mass(sphere), atol=1e-12)
    st = initialize(prob, info, 3, cfg, seed=2)
    T = st.T_world_root()
    terms = energy_terms(prob, T, st.q, st.contact_idx)
    assert np.all(np.asarray(energy_terms(prob0, T, st.q, st.contact_idx)["hold"]) == 0)
    # The term is the smooth max over the six pushes of the need at the contacts.
    T_b = jg.forward_kinematics(prob.hand, st.q, T)
    from jaxgrasp.energy import _points_world
    x = np.asarray(_points_world(T_b, prob.cand_body, prob.cand_points))
    x_c = np.take_along_axis(x, np.asarray(st.contact_idx)[..., None], axis=1)
    n_in = -x_c / np.linalg.norm(x_c, axis=-1, keepdims=True)  # sphere at the origin
    need = np.asarray(need_to_hold(x_c, n_in, prob.mu, prob.com))
    h = np.asarray(terms["hold"])
    assert np.all(h >= need.max(-1) - 1e-9) and np.all(h <= need.max(-1) + 0.5 * np.log(6))
    # Batched == loop, and a phase that does not weigh it does not evaluate it.
    for i in range(3):
        one = energy_terms(prob, T[i: i + 1], st.q[i: i + 1], st.contact_idx[i: i + 1])
        np.testing.assert_allclose(one["hold"][0], h[i], rtol=1e-9)
    weights = {k: jnp.asarray(getattr(cfg.polish_weights, k)) for k in TERMS + ("fc_cap",)}
    w = jnp.zeros_like(st.t)
    _, t_off = _energy(prob, _block_settings(cfg, hold=False), weights, st.t, st.R, w, st.q,
                       st.contact_idx)
    _, t_on = _energy(prob, _block_settings(cfg, hold=True), weights, st.t, st.R, w, st.q,
                      st.contact_idx)
    assert np.all(np.asarray(t_off["hold"]) == 0)
    np.testing.assert_allclose(t_on["hold"], h, rtol=1e-9)
    g = jax.grad(lambda q: jnp.sum(energy_terms(prob, T, q, st.contact_idx)["hold"]))(st.q)
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)


def test_center_of_mass_of_primitives_and_meshes(tmp_path):
    import trimesh

    from jaxgrasp.synthesis import center_of_mass

    np.testing.assert_allclose(center_of_mass(geometry.load_object("box:0.02,0.03,0.04")), 0)
    # An L-shaped mesh away from its frame's origin: the grid's inside centroid.
    a = trimesh.creation.box((0.06, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.04, 0.02))
    b.apply_translation((0.02, 0.03, 0.0))
    m = trimesh.util.concatenate([a, b])
    m = trimesh.boolean.union([a, b]) if trimesh.boolean.engines_available else m
    m.apply_translation((0.01, -0.02, 0.03))
    path = tmp_path / "ell.obj"
    m.export(path)
    obj = geometry.load_object(str(path), allow_open=True)
    ref = (a.volume * (np.array([0.0, 0, 0]) + [0.01, -0.02, 0.03])
           + b.volume * (np.array([0.02, 0.03, 0]) + [0.01, -0.02, 0.03])) / (a.volume + b.volume)
    np.testing.assert_allclose(center_of_mass(obj), ref, atol=float(obj.grid_spacing))


def test_run_outputs(run):
    n, nj = CONFIG.num, 16
    for k in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"):
        assert run[k].shape == (n, 7 + nj)
        np.testing.assert_allclose(np.linalg.norm(run[k][:, 3:7], axis=1), 1.0, atol=1e-9)
    assert run["status"].shape == (n,) and set(np.unique(run["status"])) <= set(range(5))
    assert run["energy_curve"].shape == (1, CONFIG.steps + CONFIG.polish_steps)
    # Energy goes down over the search.
    assert run["energy_curve"][0, CONFIG.steps - 1] < run["energy_curve"][0, 0]
    # Status agrees with the reported measurements.
    ok = run["status"] == 0
    assert np.all(run["fc_exact"][ok])
    assert np.all(run["max_penetration"][ok] <= CONFIG.max_penetration)
    assert np.all(run["max_contact_distance"][ok] <= CONFIG.max_contact_distance)
    for k in TERMS:
        assert np.all(np.isfinite(run[f"energy/{k}"])), k
    # The link of every contact, for physics-side tools (validate.servo_squeeze).
    bodies = np.asarray(run["problem"].cand_body)[run["contact_idx"]]
    np.testing.assert_array_equal(run["contact_body"], bodies)


def test_partial_blocks_and_polish(problem, traces_of):
    """A phase whose length is not a multiple of the block compiles once. The polish
    phase (no switching, penetration weighted up) leaves every contact assignment as
    the search left it (unless told to move contacts to the nearest
    candidates, `test_nearest_contacts`) and lowers the hand-into-object penetration."""
    from jaxgrasp.synthesis import optimize

    prob, info = problem
    # 23 search steps in blocks of 10: two full blocks and a partial one of 3 steps,
    # which must reuse the block's compilation (one new cache entry for this config, not
    # two) and equal the same 23 steps run as one block.
    cfg = dataclasses.replace(CONFIG, steps=23, polish_steps=0)
    st = initialize(prob, info, 6, cfg, seed=5)
    # The phase length (23) is a static part of the block's program and no other test
    # uses it, so this is its first trace in the worker. (Clearing the caches instead
    # made a later test that expects no compile fail by test order alone.)
    with traces_of("_run_block") as traces:
        searched, curve = optimize(prob, st, cfg, jax.random.key(0))
    assert len(traces) == 1
    assert curve.shape == (cfg.steps,) and np.all(np.isfinite(curve))
    one_block, curve1 = optimize(prob, st, dataclasses.replace(cfg, block=23), jax.random.key(0))
    np.testing.assert_allclose(curve, curve1, rtol=1e-10)
    np.testing.assert_array_equal(searched.contact_idx, one_block.contact_idx)
    np.testing.assert_allclose(searched.q, one_block.q, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(searched.t, one_block.t, rtol=1e-10, atol=1e-12)
    # Polish alone: a config with no search steps runs only the polish phase.
    only = dataclasses.replace(CONFIG, steps=0, polish_steps=20,
                               polish_nearest_contacts=False)
    polished, curve2 = optimize(prob, searched, only, jax.random.key(1))
    assert curve2.shape == (20,)
    np.testing.assert_array_equal(polished.contact_idx, searched.contact_idx)

    def pen(s):
        t = energy_terms(prob, s.T_world_root(), s.q, s.contact_idx)
        return float(jnp.sum(t["pen_hand"] + t["pen_object"]))

    assert pen(polished) < pen(searched)


def test_pregrasp_opens_and_squeeze_closes(run):
    """Pre-grasp fingers move away from the object, squeeze into it (along the normals)."""
    prob = run["problem"]
    x = run["contact_points"]
    n_in = run["contact_normals"]
    idx = run["contact_idx"]
    bodies = tuple(int(prob.cand_body[i]) for i in idx[0])
    local = np.asarray(prob.cand_points)[idx[0]]
    T = np.asarray(jg.lie.make_transform(
        jg.lie.quat_to_matrix(jnp.asarray(run["grasp_qpos"][0, 3:7])), jnp.asarray(run["grasp_qpos"][0, :3])))

    def contacts(q):
        _, xw, _ = jg.fk_and_jacobians(prob.hand, q, bodies, local, T)
        return np.asarray(xw)

    x0 = contacts(run["grasp_qpos"][0, 7:])
    np.testing.assert_allclose(x0, x[0], atol=1e-9)
    d_pre = np.sum((contacts(run["pregrasp_qpos"][0, 7:]) - x0) * n_in[0], axis=-1)
    d_sq = np.sum((contacts(run["squeeze_qpos"][0, 7:]) - x0) * n_in[0], axis=-1)
    assert np.mean(d_pre) < 0 < np.mean(d_sq)


def test_pregrasp_is_moved_out_of_the_object(run):
    """A pre-grasp that penetrates the object moves out of it (wrist along the
    penetration's steepest descent, or a smaller finger opening); the others are kept."""
    from jaxgrasp.synthesis import _hand_object_penetration, _pregrasp_retreat

    prob = run["problem"]
    g = run["grasp_qpos"]
    R = np.asarray(jg.lie.quat_to_matrix(jnp.asarray(g[:, 3:7])))
    T = np.tile(np.eye(4), (len(g), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, g[:, :3]
    q, q_pre = g[:, 7:], run["pregrasp_qpos"][:, 7:]
    # Rows 0-2: the whole hand pushed toward the sphere's centre until it is 4-12 mm in.
    c = np.asarray(prob.obj.pose)[:3, 3]
    toward = (c - T[:, :3, 3]) / np.linalg.norm(c - T[:, :3, 3], axis=-1, keepdims=True)
    view = prob.jit_view()

    def deepest(t, qq):
        Tq = T.copy()
        Tq[:, :3, 3] = t
        return np.asarray(_hand_object_penetration(
            view, jg.forward_kinematics(prob.hand, jnp.asarray(qq), jnp.asarray(Tq))))

    push_in = np.zeros(len(g))
    for step in np.arange(1, 41) * 0.002:
        d = deepest(T[:, :3, 3] + step * toward, q_pre)
        push_in = np.where((push_in == 0) & (d > 0.004), step, push_in)
    assert np.all(push_in[:3] > 0)
    push_in[3:] = 0.0
    T_in = T.copy()
    T_in[:, :3, 3] += push_in[:, None] * toward

    def pen_at(t, qq):
        Tq = T_in.copy()
        Tq[:, :3, 3] = t
        Tb = jg.forward_kinematics(prob.hand, jnp.asarray(qq), jnp.asarray(Tq))
        hb = np.asarray(Tb)[:, np.asarray(prob.hand_point_body)]
        hx = np.einsum("bmij,mj->bmi", hb[..., :3, :3], np.asarray(prob.hand_points)) + hb[..., :3, 3]
        analytic = np.max(0.035 - np.linalg.norm(hx - c, axis=-1), axis=-1)  # sphere r = 35 mm
        return np.asarray(_hand_object_penetration(view, Tb)), analytic

    pen0, analytic0 = pen_at(T_in[:, :3, 3], q_pre)
    tol = CONFIG.max_penetration
    assert np.all(pen0[:3] > 3 * tol)
    t_new, q_new, pen, retreat = _pregrasp_retreat(prob, T_in, q, q_pre, CONFIG)
    got, analytic = pen_at(t_new, q_new)
    np.testing.assert_allclose(pen, got, atol=1e-9)  # reports what it returns
    assert np.all(analytic <= pen + 1e-9)  # the hand's surface samples are outside the sphere
    moved = pen0 > tol
    assert np.all(pen[moved] <= tol) and np.all(retreat[moved] > 0)
    np.testing.assert_allclose(np.linalg.norm(t_new - T_in[:, :3, 3], axis=-1), retreat, atol=1e-12)
    # Pre-grasps within the tolerance are left exactly as they were.
    np.testing.assert_array_equal(t_new[~moved], T_in[~moved, :3, 3])
    np.testing.assert_array_equal(q_new[~moved], q_pre[~moved])
    # The synthesis output carries the measurement; a wrist moves only where it retreated.
    assert run["pregrasp_penetration"].shape == run["pregrasp_retreat"].shape == (len(g),)
    still = run["pregrasp_retreat"] == 0
    np.testing.assert_array_equal(run["pregrasp_qpos"][still, :7], g[still, :7])


def test_final_penetration_check_does_not_depend_on_the_optimizer_cores(sphere, run):
    """The reported depth (status "penetration", the pre-grasp retreat) is measured at
    cores `CHECK_CORE_SPACING` apart whatever the optimizer's ``core_spacing``: a coarser
    optimizer sampling cannot loosen it; a finer one is used as it is."""
    from dataclasses import replace

    from jaxgrasp.collision import hand_core_points
    from jaxgrasp.synthesis import CHECK_CORE_SPACING, _hand_object_penetration

    coarse, _ = build_problem("allegro", sphere, replace(CONFIG, core_spacing=0.03))
    dense = hand_core_points(coarse.geom, CHECK_CORE_SPACING)
    assert len(coarse.core_body) < len(dense) == len(coarse.check_cores)
    fine, _ = build_problem("allegro", sphere, replace(CONFIG, core_spacing=0.004))
    assert fine.check_cores is not None and fine.check_cores.body == fine.core_body
    assert len(fine.core_body) > len(dense)
    # The run's grasps pushed 2-10 mm toward the sphere's centre.
    g = run["grasp_qpos"]
    T = np.tile(np.eye(4), (len(g), 1, 1))
    T[:, :3, :3] = np.asarray(jg.lie.quat_to_matrix(jnp.asarray(g[:, 3:7])))
    c = np.asarray(coarse.obj.pose)[:3, 3]
    toward = (c - g[:, :3]) / np.linalg.norm(c - g[:, :3], axis=-1, keepdims=True)
    T[:, :3, 3] = g[:, :3] + np.linspace(0.002, 0.01, len(g))[:, None] * toward
    Tb = jg.forward_kinematics(coarse.hand, jnp.asarray(g[:, 7:]), jnp.asarray(T))

    def depth(prob):
        return np.asarray(_hand_object_penetration(prob.jit_view(), Tb))

    as_dense = replace(coarse, core_points=dense.points, core_radius=dense.radius,
                       core_body=dense.body, check_cores=None)
    np.testing.assert_allclose(depth(coarse), depth(as_dense), atol=1e-7)
    # Measured at the optimizer's own 3 cm cores, the same poses would report less.
    loose = depth(replace(coarse, check_cores=None))
    assert np.all(loose <= depth(coarse) + 1e-9) and np.any(loose < depth(coarse) - 5e-4)


def test_deterministic_and_no_recompile(sphere, run, traces_of):
    with traces_of("_run_block") as blocks, traces_of("_final_terms") as finals:
        again = synthesize("allegro", sphere, CONFIG, progress=False)
    assert not blocks and not finals  # same hand, object, shapes: no compile
    for k in ("grasp_qpos", "pregrasp_qpos", "status"):
        np.testing.assert_array_equal(again[k], run[k])
    # Another seed, other search weights and another candidate count in the same batch
    # shape are new values, not new programs: the blocks compile once per (hand,
    # object, shapes), and the final terms once per weights.
    other = dataclasses.replace(
        CONFIG, seed=CONFIG.seed + 1, num=2 * CONFIG.batch_size,
        weights=dataclasses.replace(CONFIG.weights, fc=2 * CONFIG.weights.fc),
    )
    with traces_of("_run_block") as blocks, traces_of("_final_terms") as finals:
        res = synthesize("allegro", sphere, dataclasses.replace(other, weights=CONFIG.weights),
                         progress=False)
    assert not blocks and not finals
    assert len(res["grasp_qpos"]) == other.num
    assert not np.array_equal(res["grasp_qpos"][: CONFIG.num], run["grasp_qpos"])
    with traces_of("_run_block") as blocks:
        synthesize("allegro", sphere, other, progress=False)
    assert not blocks
    # Another object of the same kind and array shapes (here a larger sphere; likewise
    # any mesh at the same SDF resolution) is new data, not a new program: its name and
    # source are stripped at the jit boundary (`GraspProblem.jit_view`). Before, each
    # object compiled its own blocks (~40 s on 2 cores) and a process that synthesized
    # for a dozen objects ran out of memory mappings inside LLVM.
    larger = geometry.load_object("sphere:0.04")
    with traces_of("_run_block") as blocks, traces_of("_final_terms") as finals:
        res = synthesize("allegro", larger, CONFIG, progress=False)
    assert not blocks and not finals
    assert not np.array_equal(res["grasp_qpos"], run["grasp_qpos"])


def test_cli_writes_a_grasp_file(tmp_path, capsys):
    out = tmp_path / "g.npz"
    rc = cli_main(["synthesize", "--hand", "allegro", "--object", "sphere:0.035", "--num", "6",
                   "--steps", "20", "--polish-steps", "10", "--seed", "3", "--batch-size", "6",
                   "--out", str(out),
                   "--validate", "none", "--keep-all", "--picture", "none", "--quiet"])
    assert rc == 0
    gs = io.load_grasps(str(out))
    assert len(gs) == 6 and gs.hand == "allegro"
    assert "energy/total" in gs.extras and "status" in gs.extras
    # The default servo squeeze ran: its per-grasp gap and run record are in the file.
    assert gs.extras["contact_body"].shape == gs.extras["contact_idx"].shape
    assert gs.extras["servo/gap"].shape == (6,) and "servo_squeeze" in gs.meta
    assert gs.meta["servo_squeeze"]["forces"] == "measured"
    out_text = capsys.readouterr().out
    assert "exact force closure" in out_text
    n_measured = int(gs.extras["servo/measured"].sum())
    assert re.search(rf"squeeze on measured contacts\s+{n_measured}\b", out_text), out_text
    assert not os.path.exists(str(out) + ".partial.npz")  # the checkpoint goes on success
    assert gs.meta["resumed_chunks"] == []


def test_cli_synthesizes_several_objects_in_one_process(tmp_path, capsys, traces_of):
    """``--object A B C``: one file per object in the --out folder, one compilation for
    all of them (three spheres: before `GraspProblem.jit_view` each compiled its own
    blocks), an unusable object reported and skipped (exit 1) without losing the
    others, and ``--resume`` skipping the objects already written."""
    out = tmp_path / "many"
    argv = ["synthesize", "--hand", "allegro", "--num", "6", "--steps", "20",
            "--polish-steps", "10", "--seed", "3", "--batch-size", "6", "--out", str(out),
            "--validate", "none", "--keep-all", "--picture", "none", "--quiet"]
    with traces_of("_run_block") as blocks:
        rc = cli_main([*argv, "--object", "sphere:0.035", "sphere:0.04",
                       str(tmp_path / "no.obj"), "sphere:0.045"])
    assert rc == 1
    assert len(blocks) <= 1  # one program for the three spheres
    captured = capsys.readouterr()
    assert "no.obj" in captured.err and "skipped" in captured.err
    assert "Traceback" not in captured.err
    assert "3 of 4 objects done" in captured.out
    assert "min left" in captured.err  # the fourth object's line has an estimate
    files = sorted(os.listdir(out))
    assert files == sorted([f"sphere_0.0{r}.npz{j}" for r in ("35", "4", "45")
                            for j in ("", ".json")] + ["summary.json"]), files
    with open(out / "summary.json") as f:
        summary = json.load(f)
    assert [o.get("skipped") for o in summary["objects"]] == [None, None, "error", None]
    assert summary["objects"][1]["object"] == "sphere:0.04"
    assert summary["objects"][1]["written"] == summary["objects"][1]["candidates"] == 6
    first = io.load_grasps(str(out / "sphere_0.035.npz"))
    again = io.load_grasps(str(out / "sphere_0.045.npz"))
    assert len(first) == len(again) == 6
    assert not np.array_equal(first.grasp_qpos, again.grasp_qpos)
    mtime = os.path.getmtime(out / "sphere_0.035.npz")
    rc = cli_main([*argv, "--resume", "--object", "sphere:0.035", "sphere:0.045"])
    assert rc == 0 and os.path.getmtime(out / "sphere_0.035.npz") == mtime
    assert capsys.readouterr().err.count("already written") == 2


def test_cli_object_lists_and_folders(tmp_path, capsys):
    from jaxgrasp.cli import _object_specs

    folder = tmp_path / "meshes"
    folder.mkdir()
    for name in ("b.obj", "a.STL", "notes.txt"):
        (folder / name).write_text("")
    assert _object_specs(["sphere:0.03"]) == (["sphere:0.03"], False)
    assert _object_specs([str(folder)]) == (
        [str(folder / "a.STL"), str(folder / "b.obj")], True)
    (tmp_path / "empty").mkdir()
    base = ["synthesize", "--num", "2", "--steps", "2", "--validate", "none", "--quiet"]
    for extra, message in [
        (["--object", str(tmp_path / "empty")], "holds no mesh files"),
        (["--object", str(folder / "b.obj"), str(tmp_path / "b.obj")], "would both write"),
        (["--object", "sphere:0.03", "box", "--picture", "p.png"], "--picture takes only"),
        (["--object", "sphere:0.03", "box", "--hand", "no_such_hand"], "unknown hand"),
    ]:
        assert cli_main([*base, *extra, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--hand", "no_such_hand"], "unknown hand 'no_such_hand'"),
        (["--object", "no_such_object"], "no_such_object"),
        (["--object", "sphere:-1"], "sphere"),
        (["--hold", "-1"], "--hold must be a finite weight >= 0"),
        (["--hold", "nan"], "--hold must be a finite weight >= 0"),
        # Each of these was a ZeroDivisionError, a NumPy message or a silent run before
        # SynthesisConfig checked its fields.
        (["--num", "0"], "--num must be an integer >= 1, got 0"),
        (["--num", "-3"], "--num must be an integer >= 1, got -3"),
        (["--batch-size", "0"], "--batch-size must be an integer >= 1"),
        (["--steps", "-1"], "--steps must be an integer >= 0"),
        (["--mu", "-0.5"], "--mu must be a finite number > 0"),
        (["--mu", "nan"], "--mu must be a finite number > 0"),
        (["--contact-clearance", "-0.01"],
         "--contact-clearance must be a finite number >= 0"),
        (["--contacts", "0"], "--contacts must be omitted (one contact per finger) or an "
                              "integer >= 1"),
    ],
)
def test_cli_bad_input_is_a_clear_error(argv, message, tmp_path, capsys):
    rc = cli_main(["synthesize", "--num", "2", "--steps", "2", *argv, "--validate", "none",
                   "--out", str(tmp_path / "x.npz"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not os.path.exists(tmp_path / "x.npz")


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(object_collision="hul"), "object_collision must be 'hull', 'coacd' or None"),
        (dict(hand_mesh="box"), "hand_mesh must be 'bounding' or 'hull'"),
        (dict(contact_model="point"), "contact_model must be None, 'frictionless'"),
        (dict(num=4.0), "num must be an integer >= 1"),
        (dict(init_distance=(0.02, 0.0)), "init_distance must be a finite"),
        (dict(switch_prob=1.5), "switch_prob must be a probability"),
        (dict(pad_cos=1.0), r"pad_cos must be a cosine in \(-1, 1\)"),
        (dict(contact_clearance=-0.01),
         "contact_clearance must be a finite number >= 0"),
        (dict(squeeze_force=0.0), "squeeze_force must be a finite number > 0"),
        (dict(weights=EnergyWeights(fc=float("nan"))), r"weights must be finite .* fc=nan"),
    ],
)
def test_config_rejects_bad_settings(kw, message):
    with pytest.raises(ValueError, match=message):
        SynthesisConfig(**kw)


def test_cli_accepts_an_open_mesh_where_only_its_hull_is_used(tmp_path, capsys):
    """An open scan (here a cup without its top ring) is refused where its inside/outside
    is used (``--collision mesh``) with the flag that accepts it named, and accepted with
    a note under ``--collision hull`` (the default), as is the validation scene."""
    import argparse

    import trimesh

    from jaxgrasp.cli import _load_object
    from jaxgrasp.validate import build_scene

    cup = trimesh.creation.annulus(r_min=0.03, r_max=0.035, height=0.09, sections=24)
    top = np.all(cup.vertices[cup.faces][:, :, 2] > 0.0449, axis=1)
    path = str(tmp_path / "open_cup.obj")
    trimesh.Trimesh(cup.vertices, cup.faces[~top], process=False).export(path)
    args = lambda **kw: argparse.Namespace(  # noqa: E731
        **{"scale": 1.0, "allow_open": False, "collision": "hull", **kw})
    with pytest.raises(geometry.ObjectError, match="--allow-open"):
        _load_object(args(collision="mesh"), path)
    assert capsys.readouterr().err == ""
    obj = _load_object(args(), path)
    assert "not watertight" in capsys.readouterr().err
    assert obj.kind == "mesh"
    assert _load_object(args(collision="mesh", allow_open=True), path).kind == "mesh"
    assert capsys.readouterr().err == ""
    assert build_scene("parallel_jaw", path).model.nbody > 2


def test_closed_loop_hands_are_flagged():
    """Loops the energy cannot enforce (welds) get a warning that says synthesis leaves
    them open; open trees, joint equalities and body connects (enforced by the
    ``couplings`` term, e.g. the Robotiq 2F-85's four-bar linkages) do not."""
    import warnings

    from jaxgrasp.hand import Coupling
    from jaxgrasp.synthesis import ClosedLoopWarning, _warn_closed_loops

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _warn_closed_loops(jg.load_hand("allegro"))
        _warn_closed_loops(jg.load_hand("parallel_jaw"))
        if os.environ.get("MENAGERIE_ROOT"):
            _warn_closed_loops(jg.load_hand("menagerie:robotiq_2f85/2f85"))
    welded = dataclasses.replace(jg.load_hand("allegro"),
                                 couplings=(Coupling("palm_weld", "weld", (), ()),))
    with pytest.warns(ClosedLoopWarning, match=r"closed kinematic loops \(palm_weld\)"):
        _warn_closed_loops(welded)


def test_coupling_residuals_and_their_energy():
    """Equalities MuJoCo enforces in physics: zero at the MJCF's reference posture,
    positive when broken, and a smooth energy (second derivatives checked)."""
    from jaxgrasp.energy import _coupling_sq, coupling_residuals

    def parts(hand):
        def energy(q):
            sq = _coupling_sq(hand, jg.forward_kinematics(hand, q), q, None)
            return jnp.sum(jnp.sqrt(sq + 1e-6) - 1e-3)
        return lambda q: coupling_residuals(hand, jg.forward_kinematics(hand, q), q), energy

    hands = [jg.load_hand("parallel_jaw")]
    if os.environ.get("MENAGERIE_ROOT"):
        hands.append(jg.load_hand("menagerie:robotiq_2f85/2f85"))
    rng = np.random.default_rng(0)
    for hand in hands:
        res, energy = parts(hand)
        ref = jnp.asarray(hand.joint_ref)
        r0 = np.asarray(res(ref))
        assert r0.shape == (sum(c.kind in ("equality", "connect") for c in hand.couplings),)
        np.testing.assert_allclose(r0, 0.0, atol=1e-9)
        q = jnp.asarray(rng.uniform(hand.joint_lower, hand.joint_upper, (4, hand.n_joints)))
        r = np.asarray(res(q))
        assert r.shape == (4, r0.shape[0]) and (r.max(axis=0) > 1e-3).all()
        np.testing.assert_allclose(r[2], res(q[2]), atol=1e-15)  # batched == single
        for x in (ref, q[0]):
            check_grads(energy, (x,), order=2, modes=["rev"], eps=1e-6, atol=1e-5, rtol=1e-5)
    # Open trees have none.
    allegro = jg.load_hand("allegro")
    assert res_shape(allegro) == (0,)


def res_shape(hand):
    from jaxgrasp.energy import coupling_residuals

    q = jnp.asarray(hand.joint_ref)
    return coupling_residuals(hand, jg.forward_kinematics(hand, q), q).shape


def test_approach_points_from_the_hand_into_the_grasp_region(sphere):
    """For every hand the initial approach direction points from the hand's first body
    toward the grasp centre (the Robotiq 2F-85's link normals summed to -z)."""
    specs = ["allegro", "parallel_jaw"]
    if os.environ.get("MENAGERIE_ROOT"):
        specs.append("menagerie:robotiq_2f85/2f85")
    for spec in specs:
        problem, info = build_problem(spec, sphere, CONFIG)
        T = np.asarray(jg.forward_kinematics(problem.hand, info["q_canonical"]))
        assert np.dot(info["approach"], info["grasp_centre"] - T[0, :3, 3]) > 0, spec


def test_nearest_contacts(problem):
    """Every contact moves to the candidate of its own finger slot nearest the object
    surface; checked against forward kinematics and the SDF candidate by candidate."""
    from jaxgrasp.energy import _points_world
    from jaxgrasp.synthesis import nearest_contacts

    prob, info = problem
    st = initialize(prob, info, 5, CONFIG, seed=3)
    out = nearest_contacts(prob, st)
    Tb = jg.forward_kinematics(prob.hand, st.q, st.T_world_root())
    x = _points_world(Tb, prob.cand_body, prob.cand_points)
    d = np.abs(np.asarray(geometry.object_sdf(prob.obj, x)))  # (B, M)
    slots, counts = np.asarray(prob.contact_slots), np.asarray(prob.contact_counts)
    idx = np.asarray(out.contact_idx)
    for b in range(idx.shape[0]):
        for k in range(idx.shape[1]):
            members = slots[k, : counts[k]]
            assert idx[b, k] in members
            assert d[b, idx[b, k]] == d[b, members].min()
    # The pose is untouched, and a second call changes nothing.
    np.testing.assert_array_equal(out.q, st.q)
    np.testing.assert_array_equal(nearest_contacts(prob, out).contact_idx, idx)


def test_contacts_from_all_candidates_stay_distinct(sphere):
    """``n_contacts=K`` draws every contact from all candidates. Initialization, contact
    switching and the polish's nearest-candidate move must keep the K contacts on K
    distinct candidates: before, the nearest move put all of them on the one candidate
    nearest the surface and no grasp was in force closure."""
    from jaxgrasp.energy import _points_world
    from jaxgrasp.synthesis import nearest_contacts, optimize

    cfg = dataclasses.replace(CONFIG, n_contacts=6, steps=10, polish_steps=0,
                              switch_prob=1.0, temperature=1e6, temperature_final=1e6)
    prob, info = build_problem("allegro", sphere, cfg)
    assert prob.contact_slots.shape[0] == 6
    assert len(prob.cand_finger) == prob.cand_points.shape[0]

    def distinct(idx):
        return all(len(set(r)) == len(r) for r in np.asarray(idx).tolist())

    st = initialize(prob, info, 64, cfg, seed=2)
    assert distinct(st.contact_idx)
    # Nearest move: same finger as before, not taken by an earlier contact, nearest.
    out = nearest_contacts(prob, st)
    assert distinct(out.contact_idx)
    finger = np.asarray(prob.cand_finger)
    Tb = jg.forward_kinematics(prob.hand, st.q, st.T_world_root())
    d = np.abs(np.asarray(geometry.object_sdf(
        prob.obj, _points_world(Tb, prob.cand_body, prob.cand_points))))
    before, after = np.asarray(st.contact_idx), np.asarray(out.contact_idx)
    for b in range(after.shape[0]):
        taken: set[int] = set()
        for k in range(after.shape[1]):
            allowed = [c for c in range(len(finger))
                       if finger[c] == finger[before[b, k]] and c not in taken]
            assert after[b, k] in allowed
            assert d[b, after[b, k]] == d[b, allowed].min()
            taken.add(int(after[b, k]))
    # Switching: every contact proposes a new candidate every step and (at this
    # temperature) nearly every proposal is accepted, except those that duplicate one.
    small = initialize(prob, info, 6, cfg, seed=4)
    searched, _ = optimize(prob, small, cfg, jax.random.key(0))
    assert distinct(searched.contact_idx)
    assert np.mean(np.asarray(searched.contact_idx) != np.asarray(small.contact_idx)) > 0.5


def test_build_problem_takes_an_object_spec_and_rejects_other_types(problem):
    p2, _ = build_problem("allegro", "sphere:0.035", CONFIG)
    np.testing.assert_array_equal(np.asarray(p2.object_points), np.asarray(problem[0].object_points))
    with pytest.raises(TypeError, match="ObjectModel"):
        build_problem("allegro", 0.035, CONFIG)


def test_interrupted_run_resumes_from_its_checkpoint(sphere, run, tmp_path, monkeypatch):
    import dataclasses

    import jaxgrasp.synthesis as syn

    cfg = dataclasses.replace(CONFIG, num=12)  # two chunks of the compiled batch size
    ck = tmp_path / "run.partial.npz"
    real = syn.finalize
    calls = []

    def dies_in_second_chunk(*a, **k):
        if calls:
            raise KeyboardInterrupt
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(syn, "finalize", dies_in_second_chunk)
    with pytest.raises(KeyboardInterrupt):
        synthesize("allegro", sphere, cfg, progress=False, checkpoint=ck)
    with np.load(ck) as z:
        assert z["__chunks__"].tolist() == [0]
    counted = []
    monkeypatch.setattr(syn, "finalize", lambda *a, **k: counted.append(1) or real(*a, **k))
    res = synthesize("allegro", sphere, cfg, progress=False, checkpoint=ck)
    assert len(counted) == 1 and res["info"]["resumed_chunks"] == [0]
    monkeypatch.setattr(syn, "finalize", real)
    fresh = synthesize("allegro", sphere, cfg, progress=False)
    for k in ("grasp_qpos", "squeeze_qpos", "status", "energy/total", "energy_curve"):
        np.testing.assert_array_equal(res[k], fresh[k])
    np.testing.assert_array_equal(res["grasp_qpos"][:6], run["grasp_qpos"])  # chunk 0
    with pytest.raises(syn.CheckpointMismatch, match="another hand, object or settings"):
        synthesize("allegro", sphere, dataclasses.replace(cfg, seed=4), progress=False,
                   checkpoint=ck)
    ck.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="could not read synthesis checkpoint"):
        synthesize("allegro", sphere, cfg, progress=False, checkpoint=ck)


def test_cli_interrupt_points_to_resume(tmp_path, capsys, monkeypatch):
    import jaxgrasp.synthesis as syn

    out = tmp_path / "g.npz"
    (tmp_path / "g.npz.partial.npz").write_bytes(b"")

    def interrupted(*a, checkpoint=None, **k):
        open(checkpoint, "wb").close()  # as if a chunk had been kept
        raise KeyboardInterrupt

    monkeypatch.setattr(syn, "synthesize", interrupted)
    rc = cli_main(["synthesize", "--num", "2", "--validate", "none", "--out", str(out),
                   "--quiet", "--resume"])
    assert rc == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "--resume" in err and "g.npz.partial.npz" in err
    assert "Traceback" not in err


FLOATING_JAW = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <joint name="x" type="slide" axis="1 0 0" range="-1 1"/>
      <joint name="y" type="slide" axis="0 1 0" range="-1 1"/>
      <joint name="z" type="slide" axis="0 0 1" range="-1 1"/>
      <joint name="rx" axis="1 0 0" range="-3 3"/>
      <joint name="ry" axis="0 1 0" range="-3 3"/>
      <joint name="rz" axis="0 0 1" range="-3 3"/>
      <geom type="box" size="0.04 0.01 0.01"/>
      <body name="left" pos="-0.03 0 0.03">
        <joint name="l" type="slide" axis="1 0 0" range="0 0.025"/>
        <geom type="box" size="0.005 0.01 0.02"/>
      </body>
      <body name="right" pos="0.03 0 0.03">
        <joint name="r" type="slide" axis="-1 0 0" range="0 0.025"/>
        <geom type="box" size="0.005 0.01 0.02"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="x" kp="100"/><position joint="y" kp="100"/>
    <position joint="z" kp="100"/><position joint="rx" kp="10"/>
    <position joint="ry" kp="10"/><position joint="rz" kp="10"/>
    <position joint="l" kp="100" ctrlrange="0 0.025"/>
    <position joint="r" kp="100" ctrlrange="0 0.025"/>
  </actuator>
</mujoco>
"""


def test_joints_that_move_the_whole_hand_are_held_at_their_reference(tmp_path, sphere,
                                                                     problem):
    """A hand MJCF with servoed floating-base joints (slides and hinges above every
    collision geom, like Menagerie's UMI gripper): they move all geoms rigidly (MuJoCo:
    the geoms' poses relative to the base do not change), so synthesis holds them at
    their reference and optimizes only the fingers; hands without such joints keep
    their limits."""
    import mujoco

    from jaxgrasp.collision import hand_geometry
    from jaxgrasp.synthesis import whole_hand_joints

    path = str(tmp_path / "floating_jaw.xml")
    with open(path, "w") as f:
        f.write(FLOATING_JAW)
    hand = jg.load_hand(path)
    base = whole_hand_joints(hand, hand_geometry(path, hand))
    assert [hand.joint_names[j] for j in base] == ["x", "y", "z", "rx", "ry", "rz"]
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)

    def relative_geom_poses(qpos):
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        R0, p0 = d.xmat[1].reshape(3, 3), d.xpos[1]
        return np.concatenate([(R0.T @ (d.geom_xpos - p0).T).T.ravel(),
                               np.einsum("ji,gjk->gik", R0,
                                         d.geom_xmat.reshape(-1, 3, 3)).ravel()])

    q = np.array([0, 0, 0, 0, 0, 0, 0.01, 0.02])
    moved = q.copy()
    moved[list(base)] = [0.3, -0.2, 0.1, 0.5, -0.4, 1.0]
    np.testing.assert_allclose(relative_geom_poses(moved), relative_geom_poses(q),
                               atol=1e-9)

    prob, info = build_problem(path, sphere, CONFIG)
    lo, hi = np.asarray(prob.hand.joint_lower), np.asarray(prob.hand.joint_upper)
    np.testing.assert_array_equal(lo[list(base)], 0.0)
    np.testing.assert_array_equal(hi[list(base)], 0.0)
    np.testing.assert_array_equal(lo[6:], [0, 0])
    np.testing.assert_array_equal(hi[6:], [0.025, 0.025])
    st = initialize(prob, info, 8, CONFIG, seed=1)
    np.testing.assert_array_equal(np.asarray(st.q)[:, list(base)], 0.0)
    allegro = jg.load_hand("allegro")
    assert whole_hand_joints(allegro, problem[0].geom) == ()
    np.testing.assert_array_equal(problem[0].hand.joint_lower, allegro.joint_lower)
