"""MuJoCo C backend: the protocol on `mj_step`, a thread pool over MjData.

`mj_step` releases the GIL, so threads scale like processes; each worker owns its
MjData. The closing phase (pre-grasp -> grasp -> squeeze) applies no test force and is
the same for all six directions: it runs once per grasp and its final state is copied
(`mj_copyData`, which includes the solver warm start) into each direction's test, which
is bit-identical to re-running it (tests/test_validate.py checks).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ._protocol import DIRECTIONS, Plan, rotation_deg
from ._scene import DIVERGED_DISTANCE, Scene

__all__ = ["run_mujoco", "contact_report", "trace_grasp", "SETTLE_SPEED", "SETTLE_TIME"]

# Settle exit (opt-in, not part of DexGraspBench): a direction passes early once every
# velocity of the scene (object, hand root, joints) has stayed below SETTLE_SPEED (m/s or
# rad/s) for SETTLE_TIME seconds while the object's largest displacement and rotation so
# far are below half the protocol's limits. Under a constant test force and fixed
# targets the grasp then sits in a quasi-static equilibrium: crawling at the threshold
# speed for the rest of the 2 s would still move the object only ~1.6 cm.
# experiments/bench_validation.py measures the label agreement with the full protocol.
SETTLE_SPEED = 0.01
SETTLE_TIME = 0.4
_SETTLE_CHUNK = 10  # steps between velocity samples


def contact_report(scene: Scene, d) -> tuple[float, int]:
    """(max hand-object penetration depth >= 0, number of hand bodies touching the object)
    from the contacts in ``d`` (after mj_forward / mj_step)."""
    m = scene.model
    obj = set(scene.obj_geoms.tolist())
    depth = 0.0
    bodies = set()
    for (g1, g2), dist in zip(
        d.contact.geom[: d.ncon].tolist(), d.contact.dist[: d.ncon].tolist()
    ):
        if (g1 in obj) == (g2 in obj):
            continue
        depth = max(depth, -dist)
        if dist <= 1e-4:
            hg = g2 if g1 in obj else g1
            bodies.add(int(m.geom_bodyid[hg]))
    return depth, len(bodies)


def _reset(scene: Scene, plan: Plan, i: int, d) -> None:
    import mujoco

    m = scene.model
    mujoco.mj_resetData(m, d)
    d.qpos[:] = plan.qpos0[i]
    d.mocap_pos[scene.mocap_id] = plan.mocap_pos0[i]
    d.mocap_quat[scene.mocap_id] = plan.mocap_quat0[i]
    d.ctrl[:] = plan.ctrl0[i]
    # Filtered actuators start settled; a plugin's activation (a PID's integral and
    # slew state) keeps the reset MuJoCo gave it.
    for a in np.flatnonzero((m.actuator_actadr >= 0) & (m.actuator_plugin < 0)):
        d.act[m.actuator_actadr[a]] = plan.ctrl0[i, a]
    mujoco.mj_forward(m, d)


def _diverged(scene: Scene, d, pos0: np.ndarray) -> bool:
    q = d.qpos
    if not np.all(np.isfinite(q)) or not np.all(np.isfinite(d.qvel)):
        return True
    return bool(
        np.linalg.norm(q[scene.obj_qadr : scene.obj_qadr + 3] - pos0)
        > DIVERGED_DISTANCE
    )


def _drive(scene: Scene, plan: Plan, i: int, d, waypoints) -> None:
    """Step ``d`` through the given closing waypoints of grasp ``i`` (wrist by the mocap,
    joints by the actuator controls), ``steps_per_waypoint`` steps each."""
    import mujoco

    m = scene.model
    spw = scene.protocol.steps_per_waypoint
    for k in waypoints:
        d.mocap_pos[scene.mocap_id] = plan.mocap_pos[i, k]
        d.mocap_quat[scene.mocap_id] = plan.mocap_quat[i, k]
        d.ctrl[:] = plan.ctrl[i, k]
        mujoco.mj_step(m, d, nstep=spw)


def _close(scene: Scene, plan: Plan, i: int, d) -> bool:
    """Reset and run the closing phase in ``d``; False if it diverged."""
    _reset(scene, plan, i, d)
    _drive(scene, plan, i, d, range(plan.ctrl.shape[1]))
    return not _diverged(scene, d, plan.obj_pos0[i])


def _test(
    scene: Scene,
    plan: Plan,
    i: int,
    d,
    direction: np.ndarray,
    early_exit: bool,
    settle_exit: bool = False,
):
    """Apply the test force in ``d`` (closed state); -> (disp, rot, diverged, t_exit).

    Displacement and rotation are the maxima over the protocol's check points.
    ``t_exit`` is the test time (s) at which a settled direction stopped, else NaN.
    """
    import mujoco

    m = scene.model
    p = scene.protocol
    mass = float(m.body_subtreemass[scene.obj_body])
    d.xfrc_applied[:] = 0.0
    d.xfrc_applied[scene.obj_body, :3] = p.force_per_mass * mass * direction
    a = scene.obj_qadr
    disp = rot = 0.0
    chunk = _SETTLE_CHUNK if p.steps_per_check % _SETTLE_CHUNK == 0 else p.steps_per_check
    need = int(np.ceil(SETTLE_TIME / m.opt.timestep))
    quiet = 0  # steps since the scene last moved faster than SETTLE_SPEED (sampled)
    for c in range(p.n_checks):
        if settle_exit:
            for _ in range(p.steps_per_check // chunk):
                mujoco.mj_step(m, d, nstep=chunk)
                fast = not np.all(np.abs(d.qvel) < SETTLE_SPEED)  # NaN counts as fast
                quiet = 0 if fast else quiet + chunk
        else:
            mujoco.mj_step(m, d, nstep=p.steps_per_check)
        if _diverged(scene, d, plan.obj_pos0[i]):
            return np.inf, np.inf, True, np.nan
        disp = max(disp, float(np.linalg.norm(d.qpos[a : a + 3] - plan.obj_pos0[i])))
        rot = max(rot, float(rotation_deg(plan.obj_quat0[i], d.qpos[a + 3 : a + 7])))
        if early_exit and (disp >= p.max_displacement or rot >= p.max_rotation_deg):
            break
        if (
            settle_exit
            and c + 1 < p.n_checks
            and quiet >= need
            and disp < 0.5 * p.max_displacement
            and rot < 0.5 * p.max_rotation_deg
        ):
            return disp, rot, False, (c + 1) * p.steps_per_check * m.opt.timestep
    return disp, rot, False, np.nan


def run_one(
    scene: Scene,
    plan: Plan,
    i: int,
    d,
    d_test,
    *,
    share_closing: bool = True,
    early_exit: bool = True,
    stop_at_first_failure: bool = False,
    settle_exit: bool = False,
) -> dict:
    """Validate grasp ``i`` of ``plan`` with two scratch MjData; returns its labels."""
    import mujoco

    m = scene.model
    p = scene.protocol
    out = dict(
        disp=np.full(6, np.nan),
        rot=np.full(6, np.nan),
        settled_s=np.full(6, np.nan),
        diverged=False,
        pre_pen=0.0,
        pen=0.0,
        links=0,
        status="ok",
    )
    # Penetration at the grasp (kinematic: contacts of the grasp configuration).
    d_test.qpos[:] = plan.grasp_qpos[i]
    mujoco.mj_forward(m, d_test)
    out["pen"], _ = contact_report(scene, d_test)
    _reset(scene, plan, i, d)
    out["pre_pen"], _ = contact_report(scene, d)
    if out["pre_pen"] > p.max_pregrasp_penetration:
        out["status"] = "pregrasp_penetration"
        return out
    if not _close(scene, plan, i, d):
        out["diverged"], out["status"] = True, "diverged"
        return out
    _, out["links"] = contact_report(scene, d)
    for k, direction in enumerate(DIRECTIONS):
        if share_closing:
            mujoco.mj_copyData(d_test, m, d)
        elif not _close(scene, plan, i, d_test):
            out["diverged"], out["status"] = True, "diverged"
            return out
        disp, rot, div, t_exit = _test(
            scene, plan, i, d_test, direction, early_exit, settle_exit
        )
        out["disp"][k], out["rot"][k], out["settled_s"][k] = disp, rot, t_exit
        if div:
            out["diverged"], out["status"] = True, "diverged"
            return out
        if disp >= p.max_displacement or rot >= p.max_rotation_deg:
            out["status"] = "moved"
            if stop_at_first_failure:
                return out
    return out


def run_mujoco(
    scene: Scene,
    plan: Plan,
    *,
    workers: int | None = None,
    share_closing: bool = True,
    early_exit: bool = True,
    stop_at_first_failure: bool = False,
    settle_exit: bool = False,
    progress=None,
) -> list[dict]:
    """Run the protocol for every grasp of ``plan`` on ``workers`` threads."""
    import mujoco

    B = plan.qpos0.shape[0]
    workers = max(1, min(workers or os.cpu_count() or 1, B))
    results: list[dict | None] = [None] * B
    lock = threading.Lock()
    counter = iter(range(B))

    def work() -> None:
        d, d_test = mujoco.MjData(scene.model), mujoco.MjData(scene.model)
        while True:
            with lock:
                i = next(counter, None)
            if i is None:
                return
            results[i] = run_one(
                scene,
                plan,
                i,
                d,
                d_test,
                share_closing=share_closing,
                early_exit=early_exit,
                stop_at_first_failure=stop_at_first_failure,
                settle_exit=settle_exit,
            )
            if progress is not None:
                progress(1)

    if workers == 1:
        work()
    else:
        with ThreadPoolExecutor(workers) as ex:
            futs = [ex.submit(work) for _ in range(workers)]
            for f in futs:
                f.result()
    return results  # type: ignore[return-value]


def trace_grasp(
    scene: Scene, plan: Plan, i: int, *, every: int = 10, render=None
) -> dict:
    """Re-run grasp ``i`` on C MuJoCo and record the object every ``every`` steps.

    Returns ``t`` (K,) seconds from the reset, ``obj_pos`` (6, K, 3), ``rot_deg`` (6, K)
    (one row per direction; the closing phase is shared), ``closing_steps``, and
    ``frames`` (6, list of images) when ``render(d)`` is given (called at each record).
    """
    import mujoco

    m = scene.model
    p = scene.protocol
    d, dt_ = mujoco.MjData(m), mujoco.MjData(m)
    if not (isinstance(every, (int, np.integer)) and every >= 1):
        raise ValueError(f"every must be a positive number of steps, got {every!r}")
    rec_pos, rec_rot, frames = [], [], []

    def record(dd, out_p, out_r, out_f):
        a = scene.obj_qadr
        out_p.append(dd.qpos[a : a + 3] - plan.obj_pos0[i])
        out_r.append(float(rotation_deg(plan.obj_quat0[i], dd.qpos[a + 3 : a + 7])))
        if render is not None:
            out_f.append(render(dd))

    def run(dd, n_steps, done, out_p, out_r, out_f):
        """Step dd n_steps, recording whenever the global step count hits a multiple of
        ``every`` (any ``every``: segments need not be multiples of it)."""
        left = n_steps
        while left:
            k = min(left, every - done % every)
            mujoco.mj_step(m, dd, nstep=k)
            done, left = done + k, left - k
            if done % every == 0:
                record(dd, out_p, out_r, out_f)
        return done

    _reset(scene, plan, i, d)
    cp, cr, cf = [], [], []
    record(d, cp, cr, cf)
    done = 0
    for k in range(plan.ctrl.shape[1]):
        d.mocap_pos[scene.mocap_id] = plan.mocap_pos[i, k]
        d.mocap_quat[scene.mocap_id] = plan.mocap_quat[i, k]
        d.ctrl[:] = plan.ctrl[i, k]
        done = run(d, p.steps_per_waypoint, done, cp, cr, cf)
    mass = float(m.body_subtreemass[scene.obj_body])
    for direction in DIRECTIONS:
        mujoco.mj_copyData(dt_, m, d)
        dt_.xfrc_applied[scene.obj_body, :3] = p.force_per_mass * mass * direction
        tp, tr, tf = list(cp), list(cr), list(cf)
        run(dt_, p.test_steps, done, tp, tr, tf)
        rec_pos.append(tp)
        rec_rot.append(tr)
        frames.append(tf)
    K = len(rec_pos[0])
    return dict(
        t=np.arange(K) * every * m.opt.timestep,
        obj_pos=np.array(rec_pos),
        rot_deg=np.array(rec_rot),
        closing_steps=p.closing_steps,
        timestep=float(m.opt.timestep),
        frames=frames if render is not None else None,
    )
