"""MJX backend: the protocol vmapped over grasps x directions, jit-compiled, chunked.

One jitted program per (scene, chunk size) runs, for a chunk of B grasps:

    6 B environments (grasp x direction), each a scan over 70 segments of 10 steps:
    20 closing segments (pre-grasp -> grasp -> squeeze waypoints, no force), then 50
    test segments with the direction's force, recording the object pose at each of
    the 10 checks (every 5 segments) and the contacts at the end of the closing.

Chunks are padded to the fixed size, so a run compiles once. Kinematic parts of the
protocol (pre-grasp penetration filter, penetration at the grasp) run on C MuJoCo with the
same scene model; pre-grasps that fail the filter are not simulated.

CPU tuning (`MJX_DEFAULTS`), chosen by agreement with the C backend (tests and
experiments/bench_validation.py): contacts only between hand collision geoms and the
object (explicit pairs, see `_scene`); Newton solver capped at 30 iterations and 20
line-search iterations. On the 50-grasp agreement set of tests/test_validate.py,
4 / 4 matched C MuJoCo's labels on 62% of the grasps (the unconverged solver lets
squeezed grasps slip: one parallel-jaw grasp moved 3.8 m in MJX and 1.5 mm in C) and
30 / 20 on 100%, at 2.8x the run time (28 s vs 10 s for 50 grasps, chunks of 10;
under vmap every environment runs as many iterations as the slowest one). CG at
30 / 20 agreed on 62% and ran 3x longer (48 s vs 15.5 s); CG at 100 / 50 agreed on 100%
at 14x. On a mesh hand the solver is the cost: one vmapped ``mjx.step`` of the
Menagerie Allegro + soup-can scene (21 pairs, 76 contacts, 326 constraint rows) took
201-205 ms for 6 environments, ``mjx.collision`` 9-11 ms of it, and the cost per
environment stays flat with the batch (48 environments: 31-44 ms each, two runs), so
larger chunks do not amortize it on a CPU (experiments/mjx_cost.py).
Chunks default to 2 grasps on a CPU and 16 on an accelerator (`validate_grasps`,
`MJX_CHUNK_CPU`): on 2 cores one chunk of 45 grasps (270 environments) ran far slower
than five chunks of 10, and one of 16 more than twice as long per grasp as one of 2:
under vmap every environment runs the solver iterations of the slowest.
One `mjx.step` call site: the closing phase runs in each of the 6 direction
environments (+31% env-steps vs sharing it, one compiled step instead of two).

Linear algebra (``linalg="xla"``, the default): MJX's Cholesky factorizations (the
Newton solver's Hessian, the mass matrix) and triangular solves are lowered as plain
XLA (`jaxgrasp._xla_linalg`). With jaxlib 0.10's batched LAPACK calls the 16-grasp
chunk of the Allegro + soup-can program hung 4 runs out of 4 (every XLA thread waiting
inside ``lapack_spotrf_ffi``); the 2-grasp chunk did not. The swap costs nothing
measurable: one vmapped ``mjx.step`` of the Menagerie Allegro + soup can, 96
environments, 4.64 s with LAPACK, 4.66 s plain (experiments/xla_linalg.py).
"""

from __future__ import annotations

import contextlib
import resource
import time
from typing import Any

import numpy as np

from .._xla_linalg import plain_xla_linalg
from ._mujoco import contact_report
from ._protocol import DIRECTIONS, Plan, rotation_deg
from ._scene import DIVERGED_DISTANCE, Scene

__all__ = ["run_mjx", "MJX_DEFAULTS"]

#: ``linalg``: "xla" lowers MJX's Cholesky factorizations and triangular solves as plain
#: XLA loops (`jaxgrasp._xla_linalg`); "lapack" keeps jaxlib's batched LAPACK calls,
#: which can deadlock the CPU thread pool with jaxlib 0.10 (measured; kept for that
#: comparison in experiments/xla_linalg.py).
MJX_DEFAULTS = dict(iterations=30, ls_iterations=20, solver="newton", linalg="xla")
_CHOICES = dict(solver=("newton", "cg"), linalg=("xla", "lapack"))


def _check_options(options: dict) -> dict:
    unknown = sorted(set(options) - set(MJX_DEFAULTS))
    if unknown:
        raise ValueError(
            f"unknown MJX option(s) {unknown}; the options are {sorted(MJX_DEFAULTS)}"
        )
    out = {**MJX_DEFAULTS, **options}
    for k, allowed in _CHOICES.items():
        if out[k] not in allowed:
            raise ValueError(f"MJX option {k}={out[k]!r}: use one of {allowed}")
    return out

_CACHE: dict[Any, Any] = {}


def _mjx():
    from .._util import import_mjx

    return import_mjx()


def _build(scene: Scene, B: int, options: dict):
    """The jitted chunk program for ``scene`` and chunk size ``B`` (cached)."""
    key = (
        scene.hand,
        scene.obj,
        scene.obj_scale,
        scene.info.get("convex_method"),
        scene.protocol,
        B,
        tuple(sorted(options.items())),
    )
    if key in _CACHE:
        return _CACHE[key]
    import jax
    import jax.numpy as jnp
    import mujoco

    mjx = _mjx()
    m = scene.model
    m.opt.iterations = int(options["iterations"])
    m.opt.ls_iterations = int(options["ls_iterations"])
    m.opt.solver = {
        "newton": mujoco.mjtSolver.mjSOL_NEWTON,
        "cg": mujoco.mjtSolver.mjSOL_CG,
    }[options["solver"]]
    with jax.numpy_rank_promotion("allow"):
        mx = mjx.put_model(m)
        d0 = mjx.make_data(mx)
    p = scene.protocol
    g, S, close_end, check_ends = _segments(p)
    mocap, ob, qa = scene.mocap_id, scene.obj_body, scene.obj_qadr

    def env(qpos0, ctrl, mpos, mquat, force):
        # One call site of mjx.step (compile time is roughly linear in call sites):
        # a scan over S segments of g steps with per-segment controls and force.
        d = d0.replace(
            qpos=qpos0,
            ctrl=ctrl[0],
            mocap_pos=d0.mocap_pos.at[mocap].set(mpos[0]),
            mocap_quat=d0.mocap_quat.at[mocap].set(mquat[0]),
        )
        con = d._impl.contact
        carry0 = (d, con.geom, con.dist)

        def seg(carry, x):
            d, cg, cd = carry
            k, c, pp, qq, f = x
            d = d.replace(
                ctrl=c,
                mocap_pos=d.mocap_pos.at[mocap].set(pp),
                mocap_quat=d.mocap_quat.at[mocap].set(qq),
                xfrc_applied=d.xfrc_applied.at[ob, :3].set(f),
            )
            d = jax.lax.fori_loop(0, g, lambda _, dd: mjx.step(mx, dd), d)
            con = d._impl.contact
            at_close = k == close_end
            cg = jnp.where(at_close, con.geom, cg)
            cd = jnp.where(at_close, con.dist, cd)
            return (d, cg, cd), d.qpos[qa : qa + 7]

        xs = (jnp.arange(S), ctrl[1:], mpos[1:], mquat[1:], force)
        (d, cg, cd), poses = jax.lax.scan(seg, carry0, xs)
        return poses[check_ends], poses[close_end], cg, cd

    program = jax.vmap(env)
    fn = jax.jit(program)
    dt = jnp.zeros(()).dtype
    E = 6 * B
    args = [
        jax.ShapeDtypeStruct(s, dt)
        for s in ((E, m.nq), (E, S + 1, m.nu), (E, S + 1, 3), (E, S + 1, 4), (E, S, 3))
    ]
    t0 = time.perf_counter()
    # MJX relies on implicit rank promotion; allow it whatever the caller configured.
    # Its Cholesky factorizations and triangular solves are lowered as plain XLA: the
    # batched LAPACK calls of jaxlib 0.10 can deadlock the CPU thread pool (see
    # jaxgrasp/_xla_linalg.py; measured: this program hung 3/3 on Allegro + a mesh).
    xla = options["linalg"] == "xla"
    linalg = plain_xla_linalg() if xla else contextlib.nullcontext()
    with jax.numpy_rank_promotion("allow"), linalg:
        compiled = fn.lower(*args).compile()
    info = dict(
        compile_s=time.perf_counter() - t0,
        peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    )
    _CACHE[key] = (compiled, info)
    return compiled, info


def _segments(p):
    """Segment length g (steps), count S, closing end index, check end indices."""
    import math

    g = math.gcd(p.steps_per_waypoint, p.steps_per_check)
    n_close = 2 * p.n_waypoints * p.steps_per_waypoint // g
    per_check = p.steps_per_check // g
    S = n_close + p.n_checks * per_check
    check_ends = n_close + per_check * np.arange(1, p.n_checks + 1) - 1
    return g, S, n_close - 1, check_ends


def _schedule(scene: Scene, plan: Plan, idx: np.ndarray):
    """Per-environment inputs for grasps ``idx`` x 6 directions (row 0 = reset)."""
    p = scene.protocol
    g, S, close_end, _ = _segments(p)
    rep = p.steps_per_waypoint // g
    n_close = close_end + 1
    mass = float(scene.model.body_subtreemass[scene.obj_body])

    def sched(x0, wps):  # (k, d), (k, W, d) -> (k, S + 1, d): hold the last waypoint
        w = np.repeat(wps, rep, axis=1)
        tail = np.repeat(w[:, -1:], S - n_close, axis=1)
        return np.concatenate([x0[:, None], w, tail], axis=1)

    ctrl = sched(plan.ctrl0[idx], plan.ctrl[idx])
    mpos = sched(plan.mocap_pos0[idx], plan.mocap_pos[idx])
    mquat = sched(plan.mocap_quat0[idx], plan.mocap_quat[idx])
    force = np.zeros((len(idx), 6, S, 3))
    force[:, :, n_close:] = (p.force_per_mass * mass * DIRECTIONS)[None, :, None, :]
    r6 = lambda a: np.repeat(a, 6, axis=0)  # noqa: E731
    return (r6(plan.qpos0[idx]), r6(ctrl), r6(mpos), r6(mquat), force.reshape(-1, S, 3))


def run_mjx(
    scene: Scene,
    plan: Plan,
    *,
    batch_size: int = 256,
    progress=None,
    options: dict | None = None,
    timings: dict | None = None,
) -> dict:
    """Run the protocol for all grasps of ``plan`` on MJX; returns stacked labels."""
    import mujoco

    options = _check_options(options or {})
    p = scene.protocol
    m = scene.model
    N = plan.qpos0.shape[0]
    out = dict(
        displacement=np.full((N, 6), np.nan),
        rotation_deg=np.full((N, 6), np.nan),
        pregrasp_penetration=np.zeros(N),
        penetration_depth=np.zeros(N),
        contact_links=np.zeros(N, np.int64),
        diverged=np.zeros(N, bool),
        status=np.full(N, "ok", dtype="<U24"),
    )
    d = mujoco.MjData(m)
    for i in range(N):  # kinematic checks on C MuJoCo (same scene model)
        d.qpos[:] = plan.grasp_qpos[i]
        mujoco.mj_forward(m, d)
        out["penetration_depth"][i] = contact_report(scene, d)[0]
        d.qpos[:] = plan.qpos0[i]
        mujoco.mj_forward(m, d)
        out["pregrasp_penetration"][i] = contact_report(scene, d)[0]
    run = np.flatnonzero(out["pregrasp_penetration"] <= p.max_pregrasp_penetration)
    out["status"][out["pregrasp_penetration"] > p.max_pregrasp_penetration] = (
        "pregrasp_penetration"
    )
    if progress is not None and N - len(run):
        progress(N - len(run))
    if len(run) == 0:
        return out
    B = min(batch_size, len(run))
    fn, info = _build(scene, B, options)
    t_run = 0.0
    obj_geoms = set(scene.obj_geoms.tolist())
    for start in range(0, len(run), B):
        idx = run[start : start + B]
        pad = np.r_[idx, np.full(B - len(idx), idx[-1])]
        t0 = time.perf_counter()
        poses, closed, cgeom, cdist = (
            np.asarray(x) for x in fn(*_schedule(scene, plan, pad))
        )
        t_run += time.perf_counter() - t0
        k = len(idx)
        poses = poses.reshape(B, 6, p.n_checks, 7)[:k]
        closed = closed.reshape(B, 6, 7)[:k]
        cgeom = cgeom.reshape((B, 6) + cgeom.shape[1:])[:k, 0]
        cdist = cdist.reshape((B, 6) + cdist.shape[1:])[:k, 0]
        pos0 = plan.obj_pos0[idx][:, None, None, :]
        quat0 = plan.obj_quat0[idx][:, None, None, :]
        disp_c = np.linalg.norm(poses[..., :3] - pos0, axis=-1)  # (k, 6, n_checks)
        rot_c = rotation_deg(quat0, poses[..., 3:7])
        bad = ~np.isfinite(poses).all(axis=-1) | (disp_c > DIVERGED_DISTANCE)
        # The C backend stops a test at its first failing check: report the same
        # running maximum up to and including that check.
        fail = (disp_c >= p.max_displacement) | (rot_c >= p.max_rotation_deg) | bad
        first = np.where(fail.any(-1), fail.argmax(-1), p.n_checks - 1)
        upto = np.arange(p.n_checks)[None, None, :] <= first[..., None]
        with np.errstate(invalid="ignore"):
            disp = np.where(upto, np.nan_to_num(disp_c, nan=np.inf), -np.inf).max(-1)
            rot = np.where(upto, np.nan_to_num(rot_c, nan=np.inf), -np.inf).max(-1)
        div = (bad & upto).any(-1).any(-1) | ~np.isfinite(closed).all(-1).all(-1)
        out["displacement"][idx], out["rotation_deg"][idx] = disp, rot
        out["diverged"][idx] = div
        ok = (disp < p.max_displacement) & (rot < p.max_rotation_deg)
        out["status"][idx] = np.where(
            div, "diverged", np.where(ok.all(-1), "ok", "moved")
        )
        for j, i in enumerate(idx):
            touching = set()
            for (g1, g2), dist in zip(cgeom[j].tolist(), cdist[j].tolist()):
                if dist <= 1e-4 and ((g1 in obj_geoms) != (g2 in obj_geoms)):
                    hg = g2 if g1 in obj_geoms else g1
                    touching.add(int(m.geom_bodyid[hg]))
            out["contact_links"][i] = len(touching)
        if progress is not None:
            progress(k)
    if timings is not None:
        timings.update(info)
        timings["run_s"] = timings.get("run_s", 0.0) + t_run
        timings["chunk"] = B
        timings["options"] = options
    return out
