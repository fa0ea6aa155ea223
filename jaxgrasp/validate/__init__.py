"""Grasp validation in physics: the DexGraspBench protocol on MuJoCo C or MJX.

A grasp counts only if it holds in physics. For each grasp of a `GraspSet`:

1. Scene (`build_scene`): the hand MJCF attached under a free body welded to a mocap body
   carrying the wrist pose, joints driven by the hand's own actuators; the object a free
   body of 0.1 kg (primitive geoms, or convex-piece mesh geoms); gravity off; timestep
   0.004, implicitfast, elliptic cones, impratio 10; hand and object geoms condim 4,
   friction 0.6 / 0.02, solref (0.005, 1), solimp (0.5, 0.99, 0.0001).
2. Pre-filter: hand-object penetration at the pre-grasp deeper than 1 cm fails at once.
3. Closing: pre-grasp -> grasp in 10 waypoints x 10 steps, grasp -> squeeze the same
   (wrist by the mocap, joints by actuator controls solved from the joint targets).
4. Test, per world direction +x, -x, +y, -y, +z, -z: force 10 x mass x direction on the
   object for 10 checks x 50 steps (2 s); the direction passes if the object's
   displacement stays < 5 cm and its rotation < 15 degrees from its initial pose (its
   pose in the file) at every check. A grasp succeeds iff all six pass. A diverged
   simulation (NaN or object flung > 10 m) is a failure.

Labels are written as extras: ``valid/success`` (N,), ``valid/displacement`` (N, 6),
``valid/rotation_deg`` (N, 6) (max over the checks run; NaN where not run),
``valid/settled_s`` (N, 6) (test time at which a settle exit stopped; NaN otherwise),
``valid/direction_pass`` (N, 6), ``valid/pregrasp_penetration`` (N,),
``valid/penetration_depth`` (N,) (max hand-object depth at the grasp configuration),
``valid/contact_links`` (N,) (hand bodies touching the object after the squeeze),
``valid/diverged`` (N,), ``valid/status`` (N,) ("ok", "moved",
"pregrasp_penetration", "diverged").

`servo_squeeze` (used by ``jaxgrasp synthesize`` before validating) is not part of the
protocol: it rewrites a file's squeeze targets so that the hand's own position servos,
which stop short of the planned contacts, reach them (see its module).

Deviations from DexGraspBench (measured in experiments/bench_validation.py and tests):
- The closing phase, identical for the six directions, runs once per grasp and its
  state is copied into each test (bit-identical to re-running it; a test checks).
- Hand-object contact parameters are set on both hand and object geoms (C backend) or
  on explicit pairs (MJX), so MuJoCo's solref/solimp mixing yields exactly the override.
- MJX has no noslip solver: the MJX backend runs noslip_iterations = 0; the C backend
  defaults to DexGraspBench's 2 (``noslip_iterations=`` to change).
- MJX scenes keep only hand-object contacts (no hand-hand), and substitute geom types
  MJX cannot collide with the object (cylinder -> capsule, ellipsoid -> box; a cylinder
  object -> its 24-gon prism hull), listed in ``meta["validation"]["substitutions"]``.
- A test stops at the first check that exceeds a threshold (the verdict cannot change).
- A hand whose servos are not resolved at 4 ms runs at 2 ms (or 1 ms) with as many
  more steps, the same durations (`jaxgrasp.validate._scene.servo_timestep`: the hand
  alone closing at dt and dt / 4 must agree). Of the measured hands only the Robotiq
  2F-85 needs it (Menagerie v4 on the soup can: 0 of 16 grasps held at 4 ms, 13 at
  2 ms); the Allegro, Shadow and LEAP hands keep 4 ms. Listed in the substitutions.
- Opt-in (``protocol=PROTOCOL.at_timestep(0.002)``, CLI ``--timestep 0.002``): the
  whole protocol at a finer step, same durations. At 4 ms the Menagerie Allegro's
  verdicts are not converged (held raw over the 11 shared meshes, same grasps: 77.8%
  at 4 ms, 83.0% at 2 ms; on 256 of them 1 ms agrees with 2 ms to one grasp), while
  the Shadow hand's do not move (61.1%, 61.2%); the default stays DexGraspBench's
  4 ms so that numbers compare with BODex's.
- Actuators that are ``mujoco.pid`` plugins (the Shadow DEX-EE's) are servos too:
  their control is the target length, their integral starts empty at the reset.
- Opt-in (``settle_exit=True``, C backend, off by default): a direction also stops,
  passed, once the scene has been at rest for 0.4 s with the object under half the
  limits (``valid/settled_s`` says when). This one can change a verdict in principle;
  on 1,824 measured directions it changed none (experiments/bench_validation.py).
- Mesh objects collide through their convex hull by default, as synthesis optimized
  them (``convex_method=None`` follows the grasp file, `collision_method`);
  DexGraspBench collides a convex decomposition, which ``convex_method="coacd"`` builds
  with CoACD (the optional ``coacd`` package; CLI ``jaxgrasp validate --collision
  coacd``). On a convex object the two agree; a non-convex one's hull fills its
  concavities (the mug's handle, the torus's hole), where a grasp may rest on a surface
  the object does not have: the Menagerie Allegro's default grasps of five non-convex shared meshes held
  79.7% with the hull and 69.4% with CoACD pieces (experiments/ablation_collision.py).
  Synthesizing against the pieces instead held fewer still (63.1%).
- C backend: each convex piece is collided as the hull of a subset of its vertices
  within 0.5 mm of it (``build_scene(hull_tolerance=)``; ``None`` keeps all), listed in
  the substitutions. Scanned meshes carry hundreds of hull vertices on their rims and
  MuJoCo's convex collision cost grows with them (soup can 709 -> 132 vertices, ~20%
  faster); 95-98% of synthesized grasps keep their label, about as many as keep it
  when the object is shifted by 0.5 mm. MJX scenes keep at most 64 hull vertices
  (farthest-point subset), and cap the hulls of the hand's collision meshes at 64
  vertices too (MuJoCo's ``maxhullvert``; Menagerie Shadow's fingertip hulls have
  ~1,100, whose MJX program compiled for more than 12 minutes; 64 leave every full-hull
  vertex within 1.2 mm of the capped hull, 0.2 mm on average).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ._closing import grasps_by_closing
from ._protocol import (
    DIRECTION_NAMES,
    DIRECTIONS,
    PROTOCOL,
    Protocol,
    joint_targets_to_ctrl,
    make_plan,
)
from ._mujoco import SETTLE_SPEED, SETTLE_TIME
from ._scene import Scene, build_scene
from ._servo import servo_squeeze

__all__ = [
    "validate_grasps",
    "servo_squeeze",
    "build_scene",
    "Scene",
    "Protocol",
    "PROTOCOL",
    "DIRECTIONS",
    "DIRECTION_NAMES",
    "summarize",
    "grasps_by_closing",
    "joint_targets_to_ctrl",
    "trace_grasp",
    "collision_method",
    "SETTLE_SPEED",
    "SETTLE_TIME",
    "CheckpointMismatch",
    "MJX_CHUNK_CPU",
    "MJX_CHUNK_ACCELERATOR",
]

BACKENDS = ("mujoco", "mjx")
_CHUNK_C = 64  # C-backend grasps between checkpoints

#: MJX grasps per jitted chunk on a CPU. Measured on 2 cores (experiments/xla_linalg.py,
#: built-in Allegro on the YCB soup can): a chunk of 2 grasps ran 92 s per grasp (184 s),
#: one of 16 had not finished after 3,000 s (> 185 s per grasp): every environment of a
#: vmapped chunk runs as many solver iterations as the slowest one, and a CPU does not
#: amortize width. Small chunks also report progress every few minutes.
MJX_CHUNK_CPU = 2
#: MJX grasps per chunk on a GPU/TPU, where width is what the device is for.
MJX_CHUNK_ACCELERATOR = 16


def _default_mjx_chunk() -> int:
    import jax

    return MJX_CHUNK_CPU if jax.default_backend() == "cpu" else MJX_CHUNK_ACCELERATOR


class _Progress:
    """Calls ``progress(done, total)``; ``True`` draws a text bar on stderr."""

    def __init__(self, progress: Any, total: int) -> None:
        self.total, self.done, self.t0 = total, 0, time.perf_counter()
        if progress is True:
            progress = self._bar
        self.fn = progress or None

    def _bar(self, done: int, total: int) -> None:
        w = 30
        f = done / max(total, 1)
        rate = done / max(time.perf_counter() - self.t0, 1e-9)
        sys.stderr.write(
            f"\rvalidate [{'#' * int(w * f):<{w}}] {done}/{total} ({rate:.1f} grasps/s)"
        )
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def __call__(self, k: int) -> None:
        self.done += k
        if self.fn is not None:
            self.fn(self.done, self.total)


def validate_grasps(
    gs: Any,
    backend: str = "mujoco",
    workers: int | None = None,
    *,
    noslip_iterations: int | None = None,
    share_closing: bool = True,
    stop_at_first_failure: bool = False,
    settle_exit: bool = False,
    batch_size: int | None = None,
    progress: bool | Callable[[int, int], None] | None = None,
    protocol: Protocol = PROTOCOL,
    mjx_options: dict | None = None,
    convex_method: str | None = None,
    checkpoint: str | os.PathLike | None = None,
) -> Any:
    """Validate every grasp of a `GraspSet` in physics; return a copy with labels.

    Args:
        gs: a `jaxgrasp.io.GraspSet`.
        backend: ``"mujoco"`` (C MuJoCo, thread pool: the fast path on a CPU) or
            ``"mjx"`` (vmapped over grasps x directions, jit-compiled).
        workers: threads for the C backend (default: all cores).
        noslip_iterations: C backend noslip iterations (default 2, DexGraspBench's);
            MJX has none.
        share_closing: run the direction-independent closing phase once per grasp.
        stop_at_first_failure: C backend: skip the remaining directions of a failed
            grasp (their labels become NaN; the verdict is the same).
        settle_exit: C backend, opt-in deviation from DexGraspBench: a direction
            passes as soon as the scene has come to rest (all speeds below
            `SETTLE_SPEED` for `SETTLE_TIME`) with the object under half the
            displacement and rotation limits, instead of running the full 2 s. About
            1.5-2x faster; ``valid/settled_s`` records when each direction stopped.
        batch_size: MJX chunk size (grasps per jitted call; x 6 environments).
            Default `MJX_CHUNK_CPU` (2) on a CPU, `MJX_CHUNK_ACCELERATOR` (16) on a
            GPU/TPU: under vmap every environment runs the Newton iterations of the
            slowest, and a CPU gains nothing from wider batches (see `MJX_CHUNK_CPU`).
        progress: ``True`` for a text bar on stderr, or ``fn(done, total)``.
        protocol: protocol constants.
        mjx_options: MJX solver settings (see `jaxgrasp.validate._mjx.MJX_DEFAULTS`).
        convex_method: mesh collision pieces, ``"hull"`` or ``"coacd"`` (`build_scene`);
            default: as the file was last validated, else as its grasps were
            synthesized (`collision_method`).
        checkpoint: optional ``.npz`` path: labels are written there (atomically) after
            each chunk of grasps, and a later call on the same grasps with the same
            settings validates only the grasps not yet done. One from other grasps or
            settings raises `CheckpointMismatch`.

    Returns:
        A new `GraspSet` with ``valid/*`` extras and ``meta["validation"]``.

    Raises:
        ValueError: unknown backend, qpos of the wrong width for the hand.
        HandSpecError / FileNotFoundError: unknown hand, missing object file.
    """
    from ..io import GraspSet

    if not isinstance(gs, GraspSet):
        raise TypeError(f"validate_grasps takes a GraspSet, got {type(gs).__name__}")
    convex_method = collision_method(gs) if convex_method is None else convex_method
    if backend not in BACKENDS:
        raise ValueError(
            f"unknown validation backend {backend!r}; use one of {BACKENDS}"
        )
    if settle_exit and backend != "mujoco":
        raise ValueError(
            "settle_exit is an option of the C backend (backend='mujoco'); MJX runs "
            "every environment for the full test in one batch"
        )
    if batch_size is not None and (int(batch_size) != batch_size or batch_size < 1):
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    N = len(gs)
    for name in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos", "obj_pose"):
        rows = np.flatnonzero(~np.all(np.isfinite(getattr(gs, name)), axis=-1))
        if len(rows):  # name the grasps: make_plan sees chunks, not the file's indices
            shown = ", ".join(map(str, rows[:8])) + (" ..." if len(rows) > 8 else "")
            raise ValueError(
                f"{name} has non-finite values (NaN or inf) in {len(rows)} of {N} grasps "
                f"(indices {shown}); fix them or leave them out, e.g. gs.select(mask)"
            )
    out = dict(
        success=np.zeros(N, bool),
        displacement=np.full((N, 6), np.nan),
        rotation_deg=np.full((N, 6), np.nan),
        settled_s=np.full((N, 6), np.nan),
        direction_pass=np.zeros((N, 6), bool),
        pregrasp_penetration=np.zeros(N),
        penetration_depth=np.zeros(N),
        contact_links=np.zeros(N, np.int64),
        diverged=np.zeros(N, bool),
        status=np.full(N, "", dtype="<U24"),
    )
    done = run_key = None
    if checkpoint is not None:
        run_key = _run_key(gs, backend, noslip_iterations, share_closing,
                           stop_at_first_failure, settle_exit, protocol, mjx_options,
                           convex_method)
        done = _load_checkpoint(checkpoint, run_key, out)
    prog = _Progress(progress, N)
    t0 = time.perf_counter()
    groups: dict[tuple[str, float], list[int]] = {}
    for i, (path, scale) in enumerate(zip(gs.obj_path, gs.obj_scale)):
        groups.setdefault((str(path), float(scale)), []).append(i)
    subs: list[str] = []
    used = protocol  # the scenes' own (a hand may need a finer timestep)
    timings: dict[str, float] = {}
    for (path, scale), idx_list in groups.items():
        idx = np.asarray(idx_list)
        if done is not None and done[idx].all():  # finished before a resume
            prog(len(idx))
            continue
        scene = build_scene(
            gs.hand,
            path,
            scale,
            for_mjx=(backend == "mjx"),
            noslip_iterations=2 if noslip_iterations is None else noslip_iterations,
            protocol=protocol,
            convex_method=convex_method,
        )
        used = scene.protocol
        if (
            tuple(gs.joint_names) != scene.joint_names
            and len(gs.joint_names) != scene.n_joints
        ):
            raise ValueError(
                f"the grasp file has {len(gs.joint_names)} joints {gs.joint_names}, hand "
                f"{gs.hand!r} has {scene.n_joints} joints: {scene.joint_names}"
            )
        subs.extend(s for s in scene.substitutions if s not in subs)
        # Chunks: progress is checkpointed after each one (and MJX compiles one shape).
        if batch_size is None:
            batch_size = _default_mjx_chunk()
        step = _CHUNK_C if backend == "mujoco" else 4 * batch_size
        for lo in range(0, len(idx), step):
            cidx = idx[lo: lo + step]
            if done is not None and done[cidx].all():
                prog(len(cidx))
                continue
            plan = make_plan(
                scene,
                gs.pregrasp_qpos[cidx],
                gs.grasp_qpos[cidx],
                gs.squeeze_qpos[cidx],
                gs.obj_pose[cidx],
            )
            if backend == "mujoco":
                from ._mujoco import run_mujoco

                res = run_mujoco(
                    scene,
                    plan,
                    workers=workers,
                    share_closing=share_closing,
                    stop_at_first_failure=stop_at_first_failure,
                    settle_exit=settle_exit,
                    progress=prog,
                )
                labels = _stack(res)
            else:
                from ._mjx import run_mjx

                labels = run_mjx(
                    scene,
                    plan,
                    batch_size=batch_size,
                    progress=prog,
                    options=mjx_options,
                    timings=timings,
                )
            _verdict(labels, protocol)
            for k, v in labels.items():
                out[k][cidx] = v
            if done is not None:
                done[cidx] = True
                _save_checkpoint(checkpoint, run_key, done, out)
    elapsed = time.perf_counter() - t0
    extras = dict(gs.extras)
    extras.update({f"valid/{k}": v for k, v in out.items()})
    meta = dict(gs.meta)
    meta["validation"] = dict(
        backend=backend,
        protocol=used.asdict(),
        directions=list(DIRECTION_NAMES),
        noslip_iterations=(
            0
            if backend == "mjx"
            else (2 if noslip_iterations is None else noslip_iterations)
        ),
        share_closing=share_closing,
        settle_exit=bool(settle_exit and backend == "mujoco"),
        substitutions=subs,
        convex_method=convex_method,
        seconds=elapsed,
        grasps_per_second=N / max(elapsed, 1e-9),
        success_rate=float(out["success"].mean()) if N else 0.0,
        **({"mjx": {**timings}} if timings else {}),
    )
    return GraspSet(
        hand=gs.hand,
        joint_names=gs.joint_names,
        obj_path=gs.obj_path,
        obj_scale=gs.obj_scale,
        obj_pose=gs.obj_pose,
        pregrasp_qpos=gs.pregrasp_qpos,
        grasp_qpos=gs.grasp_qpos,
        squeeze_qpos=gs.squeeze_qpos,
        extras=extras,
        meta=meta,
    )


def collision_method(gs: Any) -> str:
    """How physics collides the object of a grasp file: as it was last validated, else
    as synthesis saw it.

    ``meta["validation"]["convex_method"]`` of a validated file (``jaxgrasp validate
    --collision coacd`` judges hull-optimized grasps with DexGraspBench's pieces), else
    ``meta["settings"]["object_collision"]`` of a file written by ``jaxgrasp
    synthesize`` (``"hull"`` or ``"coacd"``; the raw mesh, ``None``, is validated as its
    hull, which is how MuJoCo collides a mesh geom); ``"hull"`` for files without
    either.
    `validate_grasps`, `servo_squeeze`, `trace_grasp` and `jaxgrasp.viz` default to it.
    """
    meta = getattr(gs, "meta", None) or {}
    validated = (meta.get("validation") or {}).get("convex_method")
    settings = meta.get("settings") or {}
    method = validated or settings.get("object_collision") or "hull"
    if method not in ("hull", "coacd"):
        raise ValueError(
            f"the grasp file's meta names object_collision={method!r}; expected "
            "'hull' or 'coacd' (pass convex_method= to override)"
        )
    return method


class CheckpointMismatch(ValueError):
    """A validation checkpoint was written for other grasps or settings."""


def _run_key(gs, *settings) -> str:
    import hashlib
    import json

    h = hashlib.sha256()
    for a in (gs.pregrasp_qpos, gs.grasp_qpos, gs.squeeze_qpos, gs.obj_pose, gs.obj_scale):
        h.update(np.ascontiguousarray(np.asarray(a, np.float64)).tobytes())
    h.update(json.dumps([str(gs.hand), [str(p) for p in gs.obj_path],
                         [getattr(x, "asdict", lambda x=x: x)() for x in settings], 1],
                        sort_keys=True, default=str).encode())
    return h.hexdigest()


def _save_checkpoint(path, run_key: str, done: np.ndarray, out: dict) -> None:
    from .._util import atomic_open

    with atomic_open(os.fspath(path)) as fh:
        np.savez(fh, __key__=np.array(run_key), __done__=done,
                 **{f"label/{k}": v for k, v in out.items()})


def _load_checkpoint(path, run_key: str, out: dict) -> np.ndarray:
    """Fill ``out`` from the checkpoint at ``path``; the done mask (N,) (all False if none)."""
    N = len(out["success"])
    path = os.fspath(path)
    if not os.path.exists(path):
        return np.zeros(N, bool)
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["__key__"]) != run_key:
                raise CheckpointMismatch(
                    f"validation checkpoint {path!r} was written for other grasps or "
                    "settings; delete it to start over"
                )
            done = np.asarray(z["__done__"], bool)
            for k in out:
                out[k][done] = z[f"label/{k}"][done]
            return done.copy()
    except CheckpointMismatch:
        raise
    except Exception as e:
        raise ValueError(
            f"could not read validation checkpoint {path!r} ({type(e).__name__}: {e}); "
            "delete it to start over"
        ) from None


def _stack(res: list[dict]) -> dict[str, np.ndarray]:
    return dict(
        displacement=np.stack([r["disp"] for r in res]),
        rotation_deg=np.stack([r["rot"] for r in res]),
        settled_s=np.stack([r["settled_s"] for r in res]),
        pregrasp_penetration=np.array([r["pre_pen"] for r in res]),
        penetration_depth=np.array([r["pen"] for r in res]),
        contact_links=np.array([r["links"] for r in res], np.int64),
        diverged=np.array([r["diverged"] for r in res], bool),
        status=np.array([r["status"] for r in res], dtype="<U24"),
    )


def _verdict(labels: dict[str, np.ndarray], p: Protocol) -> None:
    with np.errstate(invalid="ignore"):
        ok = (labels["displacement"] < p.max_displacement) & (
            labels["rotation_deg"] < p.max_rotation_deg
        )
    ok &= ~labels["diverged"][:, None]
    ok &= (labels["pregrasp_penetration"] <= p.max_pregrasp_penetration)[:, None]
    labels["direction_pass"] = ok
    labels["success"] = ok.all(axis=1)


def summarize(gs: Any) -> dict[str, Any]:
    """Success rate and penetration statistics of a validated `GraspSet`."""
    e = gs.extras
    if "valid/success" not in e:
        raise ValueError("the grasp set has no validation labels (run validate_grasps)")
    s = e["valid/success"]
    pen = e["valid/penetration_depth"]
    status, counts = np.unique(e["valid/status"], return_counts=True)
    return dict(
        n=int(s.size),
        n_success=int(s.sum()),
        success_rate=float(s.mean()) if s.size else 0.0,
        penetration_mean_mm=float(pen.mean() * 1e3) if s.size else 0.0,
        penetration_max_mm=float(pen.max() * 1e3) if s.size else 0.0,
        direction_pass_rate=dict(
            zip(DIRECTION_NAMES, e["valid/direction_pass"].mean(axis=0).tolist())
        ),
        status=dict(zip(status.tolist(), counts.tolist())),
    )


def trace_grasp(
    gs: Any,
    i: int = 0,
    *,
    every: int = 10,
    noslip_iterations: int = 2,
    render: Callable[[Any], Any] | None = None,
    protocol: Protocol = PROTOCOL,
    convex_method: str | None = None,
) -> dict[str, Any]:
    """Run grasp ``i`` of ``gs`` through the six tests on C MuJoCo, recording the object.

    Returns ``t`` (K,), ``obj_pos`` (6, K, 3) object displacement from its initial
    position, ``rot_deg`` (6, K), ``closing_steps`` and the ``timestep`` they take (the
    protocol's 4 ms, or finer for a hand that needs it), ``frames`` (if ``render(d)``
    given: called with the MjData at each record), ``scene``.
    """
    from ._mujoco import trace_grasp as _trace

    convex_method = collision_method(gs) if convex_method is None else convex_method
    scene = build_scene(
        gs.hand,
        str(gs.obj_path[i]),
        float(gs.obj_scale[i]),
        noslip_iterations=noslip_iterations,
        protocol=protocol,
        convex_method=convex_method,
    )
    sl = slice(i, i + 1)
    plan = make_plan(
        scene,
        gs.pregrasp_qpos[sl],
        gs.grasp_qpos[sl],
        gs.squeeze_qpos[sl],
        gs.obj_pose[sl],
    )
    out = _trace(scene, plan, 0, every=every, render=render)
    out["scene"] = scene
    return out
