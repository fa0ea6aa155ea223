"""Synthesis throughput, yield and diversity on a CPU (issue 4, "Measured targets").

    python experiments/bench_synthesis.py                      # default run (~10 min, 2 cores)
    python experiments/bench_synthesis.py --batches 1024 --num 32 --steps 50 \\
        --objects ycb_005_tomato_soup_can --hands allegro     # a quick look

Two measurements, printed as a table and written to experiments/results/bench_synthesis.json
(with versions, CPU and load average: timings depend on what else runs on the machine):

(a) Energy + gradient throughput. For the Menagerie Allegro hand on a shared mesh, the
    whole energy of `jaxgrasp.energy` (with the optimizer's reduced barrier solve,
    ``SynthesisConfig.metric_options``) and its gradient with respect to the wrist
    translation, the wrist rotation (tangent vector, as the optimizer sees it) and the
    joints: ``jax.jit(jax.value_and_grad(sum of total_energy))``. Compile time
    (``.lower(...).compile()``) apart; then the median of ``--repeats`` calls, in
    candidates per second, at each of ``--batches``.

(b) End to end. `jaxgrasp.synthesis` (build, initialize, optimize, finalize, as
    `synthesize` does, with per-block timing) for each hand x object, then physics
    validation (`jaxgrasp.validate.validate_grasps`, MuJoCo C backend) of the grasps with
    status ok. Reported: grasps per minute with status ok (exact force closure,
    penetration < 1 mm, contact distance < 2 mm), wall time with and without the one-time
    costs (problem build + the first block's compile), and physics-validated grasps per
    minute (synthesis + validation time). Each hand first runs one untimed warm-up row
    (its first object, no validation) that compiles everything; every object of a kind
    shares those programs (`jaxgrasp.geometry.ObjectModel.jit_view`), so the timed rows
    are steady state (``--no-warmup`` times the first row cold). Diversity over the
    status-ok grasps:

    * joint-angle entropy as in DexGraspNet: per joint, the entropy (bits) of a histogram
      of the joint angle with ``--entropy-bins`` bins over the joint's range, mean over
      joints (the maximum is log2(bins); with few grasps it is biased low);
    * the explained-variance ratio of the first principal component of
      [wrist translation (m), wrist rotation as an axis-angle vector (rad), joints (rad)]
      (raw, centred, not standardized) as in DexGraspBench (lower = more diverse).

    The target of issue 4 is >= 1000 status-ok grasps per minute per object on 2 cores.

(c) With ``--seeds 0 1 2 ...``: every row of (b) once per seed, and per arm the mean +-
    standard deviation over seeds and the pooled held raw with its binomial standard
    error. The optimization is chaotic (a 1e-8 change of the kinematics moved held raw by
    4-7 points per 256-candidate row), so an A/B needs several seeds to mean anything.

Not a test. Nothing here is tuned per hand or object: every run uses SynthesisConfig's
defaults except --num / --steps / --batch-size.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
SHARED = os.path.normpath(os.path.join(REPO, "..", "shared"))
os.environ.setdefault("MENAGERIE_ROOT", os.path.join(SHARED, "menagerie"))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

HANDS = {
    "allegro": "menagerie:wonik_allegro/right_hand",
    "shadow": "menagerie:shadow_hand/right_hand",
    "leap": "menagerie:leap_hand/right_hand",
}
DEFAULT_OBJECTS = ["ycb_005_tomato_soup_can", "ycb_006_mustard_bottle"]
TARGET_PER_MIN = 1000


def _object_path(name: str) -> str:
    """A shared object by name (without .obj), or a path / built-in spec as given."""
    p = os.path.join(SHARED, "objects", name + ".obj")
    return p if os.path.isfile(p) else name


def _hand_spec(name: str) -> str:
    return HANDS.get(name, name)


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("jaxgrasp", "jax", "jaxlib", "optax", "mujoco", "numpy", "trimesh"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def _cpu() -> dict:
    model = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {"model": model, "cpu_count": os.cpu_count(), "usable_cores": affinity,
            "machine": platform.machine(), "system": platform.system()}


def _load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


# ---------------------------------------------------------------------------------------
# (a) energy + gradient throughput
# ---------------------------------------------------------------------------------------


def bench_energy_grad(hand: str, obj_spec: str, batches: list[int], repeats: int,
                      hand_mesh: str = "bounding") -> list[dict]:
    import jax
    import jax.numpy as jnp

    from jaxgrasp import geometry, lie, synthesis
    from jaxgrasp.energy import energy_terms, total_energy

    config = synthesis.SynthesisConfig(hand_mesh=hand_mesh)
    obj = geometry.load_object(obj_spec)
    problem, info = synthesis.build_problem(_hand_spec(hand), obj, config)
    weights = config.weights

    def loss(t, w, q, problem, R, idx):
        T = lie.make_transform(R @ lie.so3_exp(w), t)
        terms = energy_terms(problem, T, q, idx, fc_cap=weights.fc_cap,
                             metric_options=config.metric_options)
        return jnp.sum(total_energy(terms, weights))

    fn = jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))
    rows = []
    for B in batches:
        state = synthesis.initialize(problem, info, B, config, seed=0)
        args = (state.t, jnp.zeros_like(state.t), state.q, problem, state.R, state.contact_idx)
        t0 = time.perf_counter()
        compiled = fn.lower(*args).compile()
        t_compile = time.perf_counter() - t0
        jax.block_until_ready(compiled(*args))  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        rows.append({"hand": hand, "hand_mesh": hand_mesh, "object": os.path.basename(obj_spec), "batch": B,
                     "compile_s": t_compile, "call_s_median": med, "call_s_all": times,
                     "candidates_per_s": B / med, "load_avg": _load()})
        print(f"  energy+grad B={B}: compile {t_compile:.1f} s, call {med * 1e3:.0f} ms "
              f"-> {B / med:,.0f} candidates/s", flush=True)
    return rows


# ---------------------------------------------------------------------------------------
# (b) end to end
# ---------------------------------------------------------------------------------------


def joint_entropy(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, bins: int) -> float:
    """DexGraspNet-style: mean over joints of the histogram entropy (bits) over the range."""
    if len(q) < 2:
        return float("nan")
    hs = []
    for j in range(q.shape[1]):
        lo, hi = float(lower[j]), float(upper[j])
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
            lo, hi = float(q[:, j].min()), float(q[:, j].max()) + 1e-9
        counts, _ = np.histogram(np.clip(q[:, j], lo, hi), bins=bins, range=(lo, hi))
        p = counts[counts > 0] / counts.sum()
        hs.append(float(-(p * np.log2(p)).sum()))
    return float(np.mean(hs))


def _axis_angle(wxyz: np.ndarray) -> np.ndarray:
    q = wxyz / np.linalg.norm(wxyz, axis=-1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)  # w >= 0: angle in [0, pi]
    v = q[:, 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2 * np.arctan2(s, q[:, 0])
    axis = np.where(s[:, None] > 1e-12, v / np.maximum(s, 1e-12)[:, None], 0.0)
    return axis * angle[:, None]


def pca_first_ratio(qpos: np.ndarray) -> float:
    """DexGraspBench-style: explained-variance ratio of PC1 of [t, axis-angle, joints]."""
    if len(qpos) < 2:
        return float("nan")
    X = np.concatenate([qpos[:, :3], _axis_angle(qpos[:, 3:7]), qpos[:, 7:]], axis=-1)
    X = X - X.mean(axis=0)
    s = np.linalg.svd(X, compute_uv=False)
    var = s**2
    return float(var[0] / var.sum()) if var.sum() > 0 else float("nan")


def bench_end_to_end(hand: str, obj_spec: str, num: int, steps: int, batch_size: int | None,
                     bins: int, validate: bool, workers: int, squeeze: str = "servo",
                     hand_mesh: str = "bounding", polish_steps: int | None = None,
                     polish_fc: float | None = None, search_fc: float | None = None,
                     seed: int = 0, mu: float | None = None, warmup: bool = False) -> dict:
    import jax

    from jaxgrasp import geometry, io, synthesis

    overrides = {"num": num, "steps": steps, "hand_mesh": hand_mesh, "seed": seed}
    if polish_steps is not None:
        overrides["polish_steps"] = polish_steps
    if polish_fc is not None:
        base = synthesis.SynthesisConfig().polish_weights
        overrides["polish_weights"] = dataclasses.replace(base, fc=polish_fc)
    if search_fc is not None:
        overrides["weights"] = dataclasses.replace(synthesis.SynthesisConfig().weights, fc=search_fc)
    if mu is not None:  # the synthesis' friction (metric, exact checks, squeeze); physics keeps 0.6
        overrides["mu"] = mu
    if batch_size:
        overrides["batch_size"] = batch_size
    config = synthesis.SynthesisConfig(**overrides)
    spec = _hand_spec(hand)
    t_start = time.perf_counter()
    obj = geometry.load_object(obj_spec)
    problem, info = synthesis.build_problem(spec, obj, config)
    t_build = time.perf_counter() - t_start

    # As `synthesize` does (same seeds, chunking), timing each compiled block.
    B = min(config.batch_size, config.num)
    if warmup:
        # The pre-grasp repair compiles its gradient only once some pre-grasp penetrates;
        # compile it here so that it never lands in a timed row.
        dt = problem.hand.joint_twists.dtype
        jax.block_until_ready(synthesis._penetration_and_push(
            problem.jit_view(), jax.numpy.tile(jax.numpy.eye(4, dtype=dt), (B, 1, 1)),
            jax.numpy.zeros((B, problem.hand.n_joints), dt)))
    n_chunks = math.ceil(config.num / B)
    results, block_times, first_block = [], [], None
    t_opt = t_fin = 0.0
    for c in range(n_chunks):
        state = synthesis.initialize(problem, info, B, config, seed=config.seed * 100003 + c)
        key = jax.random.key(config.seed * 100003 + c)
        marks = [time.perf_counter()]

        def mark(done, energy, marks=marks):
            marks.append(time.perf_counter())

        state, _ = synthesis.optimize(problem, state, config, key, progress=mark)
        dts = np.diff(marks)
        if first_block is None:
            first_block = float(dts[0])
            block_times += list(dts[1:])
        else:
            block_times += list(dts)
        t_opt += marks[-1] - marks[0]
        t1 = time.perf_counter()
        results.append(synthesis.finalize(problem, state, config))
        t_fin += time.perf_counter() - t1
    res = {k: np.concatenate([r[k] for r in results])[: config.num] for k in results[0]}
    wall = time.perf_counter() - t_start
    steady_block = float(np.median(block_times)) if block_times else first_block
    compile_est = max(first_block - steady_block, 0.0)
    wall_steady = wall - t_build - compile_est

    status = res["status"]
    ok = status == 0
    n_ok = int(ok.sum())
    hand_model = problem.hand
    lower, upper = np.asarray(hand_model.joint_lower), np.asarray(hand_model.joint_upper)
    q_ok = res["grasp_qpos"][ok]
    row = {
        "hand": hand, "hand_spec": spec, "object": os.path.basename(obj_spec),
        "hand_mesh": hand_mesh, "seed": seed, "num": num, "steps": steps, "polish_steps": config.polish_steps, "batch_size": B, "n_joints": hand_model.n_joints,
        "n_contacts": int(problem.contact_slots.shape[0]),
        "fc_exact": int(res["fc_exact"].sum()),
        "pen_lt_1mm": int((res["max_penetration"] < config.max_penetration).sum()),
        "dist_lt_2mm": int((res["max_contact_distance"] < config.max_contact_distance).sum()),
        "status_ok": n_ok,
        "status_counts": {name: int((status == i).sum()) for i, name in enumerate(synthesis.STATUS)},
        "build_s": t_build, "compile_est_s": compile_est, "optimize_s": t_opt,
        "finalize_s": t_fin, "wall_s": wall, "wall_steady_s": wall_steady,
        "ok_per_min": 60 * n_ok / wall, "ok_per_min_steady": 60 * n_ok / wall_steady,
        "candidates_per_min_steady": 60 * num / wall_steady,
        "joint_entropy_bits": joint_entropy(q_ok[:, 7:], lower, upper, bins),
        "joint_entropy_max_bits": math.log2(bins),
        "pca1_ratio": pca_first_ratio(q_ok),
        "energy_total_median": float(np.median(res["energy/total"])),
        "load_avg": _load(),
    }
    row["valid"] = None
    if validate:
        from jaxgrasp.validate import servo_squeeze, validate_grasps

        extras = {k: v for k, v in res.items() if isinstance(v, np.ndarray)
                  and v.shape[:1] == (num,) and not k.endswith("_qpos")}
        gs = io.GraspSet(hand=spec, joint_names=hand_model.joint_names,
                         obj_path=os.path.abspath(obj_spec) if os.path.isfile(obj_spec) else obj_spec,
                         obj_scale=1.0, obj_pose=[0, 0, 0, 1, 0, 0, 0],
                         pregrasp_qpos=res["pregrasp_qpos"], grasp_qpos=res["grasp_qpos"],
                         squeeze_qpos=res["squeeze_qpos"], extras=extras)
        # Every raw candidate is validated (issue 5's success rate "before filtering");
        # the per-minute rates count only status-ok grasps that also hold.
        # The main command's pipeline: servo-aware squeeze (unless --squeeze plan), then
        # validation; its time counts with the validation's.
        if squeeze == "both":  # A/B in the same run: the planned squeeze first
            vp = validate_grasps(gs, backend="mujoco", workers=workers, progress=False)
            held_p = vp.extras["valid/success"].astype(bool)
            row.update(raw_success_rate_plan=float(held_p.mean()),
                       success_rate_status_ok_plan=float(held_p[ok].mean()) if n_ok else float("nan"))
        t1 = time.perf_counter()
        if squeeze in ("servo", "both"):
            gs = servo_squeeze(gs)
        v = validate_grasps(gs, backend="mujoco", workers=workers, progress=False)
        t_val = time.perf_counter() - t1
        held = v.extras["valid/success"].astype(bool)
        n_valid = int((held & ok).sum())
        pen_ok = v.extras["valid/penetration_depth"] < 1e-3
        row.update(valid=n_valid, validate_s=t_val, raw_success_rate=float(held.mean()),
                   raw_success_rate_pen_lt_1mm=float((held & pen_ok).mean()),
                   success_rate_status_ok=float(held[ok].mean()) if n_ok else float("nan"),
                   valid_per_min=60 * n_valid / (wall + t_val),
                   valid_per_min_steady=60 * n_valid / (wall_steady + t_val))
    return row


# ---------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------


def _fmt(x, spec=".0f"):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return format(x, spec)


def _hand_label(r: dict) -> str:
    mesh = r.get("hand_mesh", "bounding")
    return r["hand"] if mesh == "bounding" else f"{r['hand']}/{mesh}"


def table(thr: list[dict], e2e: list[dict]) -> str:
    lines = []
    if thr:
        lines += ["(a) energy + gradient, jit(value_and_grad(sum total_energy)) over (t, w, q)",
                  f"{'hand':<9}{'object':<28}{'batch':>6}{'compile s':>11}{'call ms':>9}{'cand/s':>10}",
                  "-" * 73]
        for r in thr:
            lines.append(f"{_hand_label(r):<9}{r['object'][:27]:<28}{r['batch']:>6}"
                         f"{r['compile_s']:>11.1f}{1e3 * r['call_s_median']:>9.0f}"
                         f"{r['candidates_per_s']:>10,.0f}")
        lines.append("")
    if e2e:
        lines += [
            "(b) end to end: ok = exact FC & penetration < 1 mm & contact distance < 2 mm; "
            "valid = holds in MuJoCo",
            f"{'hand':<13}{'object':<26}{'fc s/p':>16}{'seed':>5}{'N':>5}{'steps':>8}{'FC':>5}{'ok':>5}{'valid':>6}"
            f"{'wall s':>8}{'1-time s':>9}{'ok/min':>8}{'ok/min*':>8}{'valid/min*':>11}"
            f"{'H bits':>7}{'PCA1':>6}{'held raw':>9}{'<1mm':>6}{'held|ok':>8}{'plan raw':>9}{'plan|ok':>8}",
            "-" * 184,
        ]
        for r in e2e:
            lines.append(
                f"{_hand_label(r):<13}{r['object'].replace('.obj', '')[:25]:<26}"
                f"{_arm_label(r.get('polish_fc'), r.get('search_fc'), r.get('mu')):>16}{r.get('seed', 0):>5}{r['num']:>5}{str(r['steps']) + '+' + str(r.get('polish_steps', 0)):>8}"
                f"{r['fc_exact']:>5}{r['status_ok']:>5}{_fmt(r['valid'], 'd'):>6}"
                f"{r['wall_s']:>8.0f}{r['build_s'] + r['compile_est_s']:>9.0f}"
                f"{r['ok_per_min']:>8.1f}{r['ok_per_min_steady']:>8.1f}"
                f"{_fmt(r.get('valid_per_min_steady'), '.1f'):>11}"
                f"{_fmt(r['joint_entropy_bits'], '.2f'):>7}{_fmt(r['pca1_ratio'], '.2f'):>6}"
                f"{_fmt(r.get('raw_success_rate'), '.0%'):>9}"
                f"{_fmt(r.get('raw_success_rate_pen_lt_1mm'), '.0%'):>6}"
                f"{_fmt(r.get('success_rate_status_ok'), '.0%'):>8}"
                f"{_fmt(r.get('raw_success_rate_plan'), '.0%'):>9}"
                f"{_fmt(r.get('success_rate_status_ok_plan'), '.0%'):>8}")
        lines += [
            "-" * 184,
            "held raw: share of all candidates (before any filtering) that hold in MuJoCo "
            "(issue 5's success rate); <1mm: held and MuJoCo's penetration at the grasp "
            "< 1 mm; held|ok: share of the ok ones. plan raw / plan|ok (--squeeze both): the same "
            "with the planned squeeze (J^T f / kp) instead of the servo-aware one, same run.",
            "hand/hull (--hand-mesh): mesh links optimized as a polytope around their convex "
            "hull instead of their bounding box/capsule/sphere (the default).",
            "* steady state: without the one-time costs (problem build + first-block compile;",
            "  with the default warm-up run per hand nothing compiles in the timed rows);",
            "  valid/min includes the validation time. H: mean joint-angle entropy over the ok",
            f"  grasps ({e2e[0]['joint_entropy_max_bits']:.2f} bits max); PCA1: explained-variance "
            "ratio of PC1 of [t, axis-angle, q] (lower = more diverse).",
            f"Target: >= {TARGET_PER_MIN} ok grasps/min per object on 2 cores. Best steady "
            f"ok/min here: {max(r['ok_per_min_steady'] for r in e2e):.1f} "
            f"({max(r['ok_per_min_steady'] for r in e2e) / TARGET_PER_MIN:.1%} of the target).",
        ]
        lines += seed_summary(e2e)
    return "\n".join(lines)


def _arm(r: dict) -> tuple:
    return (_hand_label(r), r["object"].replace(".obj", ""), r["num"], r.get("polish_fc"),
            r.get("search_fc"), r.get("mu"))


def _arm_label(pfc, sfc, mu) -> str:
    """The arm's settings that differ from the config (fc search/polish, mu), '-' = default."""
    s = f"{_fmt(sfc, 'g')}/{_fmt(pfc, 'g')}"
    return s if mu is None else f"{s} mu{mu:g}"


def seed_summary(e2e: list[dict]) -> list[str]:
    """Per arm (hand, object, N, fc weights) over its seeds: mean +- sample standard
    deviation of held raw, status ok and steady ok/min, and the pooled held raw with its
    binomial standard error. Empty unless some arm ran with several seeds."""
    arms: dict[tuple, list[dict]] = {}
    for r in e2e:
        arms.setdefault(_arm(r), []).append(r)
    if all(len(v) < 2 for v in arms.values()):
        return []

    def ms(x, spec):
        x = np.asarray([np.nan if v is None else v for v in x], float)
        sd = np.std(x, ddof=1) if len(x) > 1 else np.nan
        return f"{format(np.mean(x), spec)} +- {format(sd, spec)}"

    out = ["", "(c) over seeds: mean +- standard deviation of the per-seed rows; pooled: "
           "all candidates of the arm, +- one binomial standard error",
           f"{'hand':<13}{'object':<26}{'N':>5}{'fc s/p':>16}{'seeds':>6}{'held raw':>18}"
           f"{'pooled held':>18}{'status ok':>16}{'ok/min*':>16}", "-" * 130]
    for (hand, obj, n, pfc, sfc, mu), rows in arms.items():
        held = [r.get("raw_success_rate") for r in rows]
        if any(h is None for h in held):
            pooled = "-"
        else:
            k, tot = sum(h * r["num"] for h, r in zip(held, rows)), sum(r["num"] for r in rows)
            p_ = k / tot
            pooled = f"{p_:.1%} +- {np.sqrt(p_ * (1 - p_) / tot):.1%}"
        out.append(
            f"{hand:<13}{obj[:25]:<26}{n:>5}{_arm_label(pfc, sfc, mu):>16}"
            f"{len(rows):>6}{ms([100 * h if h is not None else None for h in held], '.1f'):>18}"
            f"{pooled:>18}{ms([r['status_ok'] for r in rows], '.1f'):>16}"
            f"{ms([r['ok_per_min_steady'] for r in rows], '.1f'):>16}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--hands", nargs="+", default=["allegro", "shadow"],
                   help="'allegro' / 'shadow' (Menagerie) or any load_hand spec")
    p.add_argument("--objects", nargs="+", default=DEFAULT_OBJECTS,
                   help="shared object names (without .obj), mesh paths or built-in specs")
    p.add_argument("--all-objects", action="store_true", help="every mesh in shared/objects")
    p.add_argument("--num", type=int, default=128, help="candidates per hand x object")
    p.add_argument("--steps", type=int, default=300, help="optimizer steps (search phase)")
    p.add_argument("--polish-steps", type=int, default=None, help="polish steps (default: config)")
    p.add_argument("--search-fc", type=float, nargs="+", default=[None],
                   help="force-closure weights of the search to compare in the same run (default: config)")
    p.add_argument("--polish-fc", type=float, nargs="+", default=[None],
                   help="force-closure weights of the polish to compare in the same run (default: config)")
    p.add_argument("--mu", type=float, nargs="+", default=[None],
                   help="friction coefficients of the synthesis (metric, exact checks, squeeze) "
                        "to compare in the same run; physics validates at the protocol's 0.6 "
                        "(default: config)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0],
                   help="synthesis seeds: several give independent samples of every row and a "
                        "mean +- standard deviation per arm (the optimization is chaotic: held "
                        "raw moves by ~5 points at N = 256 between samples)")
    p.add_argument("--batch-size", type=int, default=None, help="candidates per chunk (default: config)")
    p.add_argument("--batches", type=int, nargs="*", default=[1024, 4096],
                   help="batch sizes of the energy+gradient throughput (none: skip)")
    p.add_argument("--throughput-hand", default="allegro")
    p.add_argument("--throughput-object", default="ycb_005_tomato_soup_can")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per batch (median)")
    p.add_argument("--entropy-bins", type=int, default=10)
    p.add_argument("--no-validate", action="store_true", help="skip physics validation")
    p.add_argument("--workers", type=int, default=2, help="validation threads")
    p.add_argument("--squeeze", choices=["servo", "plan", "both"], default="servo",
                   help="squeeze targets as `jaxgrasp synthesize --squeeze`; 'both' also "
                        "validates the planned squeeze in the same run (held raw, plan)")
    p.add_argument("--hand-mesh", nargs="+", choices=["hull", "bounding"], default=["bounding"],
                   help="how mesh links are optimized (SynthesisConfig.hand_mesh); several: "
                        "A/B in the same run, interleaved per hand and object")
    p.add_argument("--skip-end-to-end", action="store_true")
    p.add_argument("--no-warmup", dest="warmup", action="store_false",
                   help="time the first row of each hand cold (compiling) instead of "
                        "after an untimed warm-up run")
    p.add_argument("--out", default=os.path.join(HERE, "results", "bench_synthesis.json"))
    args = p.parse_args(argv)
    if argv is None:
        # As the jaxgrasp command does: glibc malloc settings that stop XLA's buffers
        # being faulted in on every call (jaxgrasp/_malloc.py; JAXGRASP_MALLOC_TUNING=0
        # measures without them).
        from jaxgrasp._malloc import reexec_with_tunables

        reexec_with_tunables()
    print(f"GLIBC_TUNABLES={os.environ.get('GLIBC_TUNABLES', '')!r}", flush=True)

    objects = args.objects
    if args.all_objects:
        d = os.path.join(SHARED, "objects")
        objects = sorted(f[:-4] for f in os.listdir(d) if f.endswith(".obj"))
    meta = {"command": " ".join([os.path.basename(sys.argv[0])] + (argv if argv is not None else sys.argv[1:])),
            "versions": _versions(), "cpu": _cpu(), "load_avg_start": _load(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S"), "target_ok_per_min": TARGET_PER_MIN,
            "glibc_tunables": os.environ.get("GLIBC_TUNABLES", "")}
    import jax

    meta["jax_backend"] = jax.default_backend()
    thr, e2e = [], []
    t0 = time.perf_counter()
    if args.batches:
        print(f"(a) energy+gradient: {args.throughput_hand} on {args.throughput_object}", flush=True)
        thr = []
        for mesh in args.hand_mesh:
            thr += bench_energy_grad(args.throughput_hand, _object_path(args.throughput_object),
                                     args.batches, args.repeats, mesh)
    meta["warmup"] = []
    if not args.skip_end_to_end:
        for hand in args.hands:
            warm = set()
            for name in objects:
                for seed, mesh, pfc, sfc, mu in [(e, m, f, g, u) for e in args.seeds
                                                 for m in args.hand_mesh for f in args.polish_fc
                                                 for g in args.search_fc for u in args.mu]:
                    if args.warmup and (mesh, pfc, sfc, mu) not in warm:
                        # Compile everything once (all objects of a kind share the compiled
                        # programs): the timed rows are then steady state, where the old
                        # estimate (first block minus a median block) missed the polish
                        # phase's and the finalization's compiles.
                        warm.add((mesh, pfc, sfc, mu))
                        print(f"(b) warm-up: {hand} x {name} (compiles; not a row)", flush=True)
                        w = bench_end_to_end(hand, _object_path(name), args.num, args.steps,
                                             args.batch_size, args.entropy_bins, False,
                                             args.workers, args.squeeze, mesh,
                                             args.polish_steps, pfc, sfc, seed, mu, warmup=True)
                        meta["warmup"].append({"hand": hand, "object": name,
                                               "wall_s": w["wall_s"], "build_s": w["build_s"]})
                    print(f"(b) {hand} ({mesh} mesh links, fc search {sfc} / polish {pfc}, mu {mu}, "
                          f"seed {seed}) x {name}: {args.num} candidates x {args.steps} steps",
                          flush=True)
                    r = bench_end_to_end(hand, _object_path(name), args.num, args.steps,
                                         args.batch_size, args.entropy_bins, not args.no_validate,
                                         args.workers, args.squeeze, mesh, args.polish_steps, pfc,
                                         sfc, seed, mu)
                    r["polish_fc"], r["search_fc"], r["mu"] = pfc, sfc, mu
                    print(f"  ok {r['status_ok']}/{r['num']}, valid {r['valid']}, "
                          f"held raw {r.get('raw_success_rate')}, wall {r['wall_s']:.0f} s", flush=True)
                    e2e.append(r)
    meta["total_s"] = time.perf_counter() - t0
    meta["load_avg_end"] = _load()
    text = table(thr, e2e)
    print()
    print(text)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "energy_grad": thr, "end_to_end": e2e, "table": text}, f,
                  indent=2, default=float)
    print(f"\nwrote {args.out} ({meta['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
