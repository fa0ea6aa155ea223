"""What the ablation scripts share: one row = synthesize, the CLI's servo squeeze, C
validation; pooled summaries; the atomic JSON write. (A helper, not an experiment.)"""

from __future__ import annotations

import json
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OBJECTS = os.path.join(HERE, "..", "..", "shared", "objects")
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))
HANDS = {"allegro": "menagerie:wonik_allegro/right_hand",
         "shadow": "menagerie:shadow_hand/right_hand",
         "leap": "menagerie:leap_hand/right_hand",
         "robotiq": "menagerie:robotiq_2f85/2f85",
         # The mirrored Menagerie hands: no setting was ever measured on them, so they
         # stand in for an unseen hand.
         "allegro_left": "menagerie:wonik_allegro/left_hand",
         "shadow_left": "menagerie:shadow_hand/left_hand",
         "leap_left": "menagerie:leap_hand/left_hand"}
OBJS = {"mustard": "ycb_006_mustard_bottle.obj", "can": "ycb_005_tomato_soup_can.obj",
        "random_000": "pb_random_000.obj", "cracker": "ycb_003_cracker_box.obj",
        "mug": "pb_mug.obj", "duck": "pb_duck.obj", "sphere": "pb_sphere_6cm.obj",
        "random_001": "pb_random_001.obj", "torus": "pb_torus.obj",
        "toy_cylinder": "pb_toy_cylinder.obj", "toy_prism": "pb_toy_prism.obj"}


def synthesize_and_validate(hand: str, obj_path: str, num: int, seed: int,
                            also_timestep: float | None = None,
                            also_collision: str | None = None, **overrides):
    """`SynthesisConfig(num, seed, batch_size=min(num, 128), **overrides)`, then the CLI's
    servo squeeze and C validation. Returns (synthesis result, labelled GraspSet,
    synthesis seconds with compilation). With ``also_timestep`` the same grasps are
    squeezed and validated again at that timestep, and ``gs.extras["fine/success"]``
    holds those labels. With ``also_collision`` (``"hull"`` or ``"coacd"``) the same
    squeezed grasps are validated again with the object collided that way
    (``gs.extras["alt/success"]``): the verdict of an evaluator that collides the object
    otherwise, e.g. DexGraspBench's convex decomposition."""
    from jaxgrasp import geometry, io, validate
    from jaxgrasp.synthesis import SynthesisConfig, synthesize

    cfg = SynthesisConfig(num=num, seed=seed, batch_size=min(num, 128), **overrides)
    obj = geometry.load_object(obj_path, allow_open=True)
    t0 = time.perf_counter()
    r = synthesize(hand, obj, cfg, progress=False)
    t_syn = time.perf_counter() - t0
    extras = {k: v for k, v in r.items() if isinstance(v, np.ndarray) and v.shape[:1] == (num,)
              and k not in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")}
    gs = io.GraspSet(hand=hand, joint_names=r["problem"].hand.joint_names, obj_path=obj_path,
                     obj_scale=1.0, obj_pose=[0, 0, 0, 1, 0, 0, 0],
                     pregrasp_qpos=r["pregrasp_qpos"], grasp_qpos=r["grasp_qpos"],
                     squeeze_qpos=r["squeeze_qpos"], extras=extras,
                     meta={"settings": r["info"]["config"]})
    raw = gs
    # Physics collides the object as synthesis saw it (the CLI's rule).
    cm = cfg.object_collision or "hull"
    squeezed = validate.servo_squeeze(raw, convex_method=cm)
    gs = validate.validate_grasps(squeezed, backend="mujoco", progress=False,
                                  convex_method=cm)
    if also_collision is not None:
        alt = validate.validate_grasps(squeezed, backend="mujoco", progress=False,
                                       convex_method=also_collision)
        gs.extras["alt/success"] = alt.extras["valid/success"]
    if also_timestep is not None:
        p = validate.PROTOCOL.at_timestep(also_timestep)
        fine = validate.validate_grasps(
            validate.servo_squeeze(raw, protocol=p, convex_method=cm),
            backend="mujoco", progress=False, protocol=p, convex_method=cm)
        gs.extras["fine/success"] = fine.extras["valid/success"]
    return r, gs, t_syn


def summary(gs, t_syn: float, hand=None) -> dict:
    """Status ok, held raw, held among status ok, median links in contact, time; with
    ``hand`` (a HandModel) also the diversity of the status-ok grasps as bench_synthesis
    reports it (PCA1 explained-variance ratio, joint-angle entropy with 10 bins)."""
    ok = np.asarray(gs.extras["status"]) == 0
    held = np.asarray(gs.extras["valid/success"], bool)
    out = dict(status_ok=int(ok.sum()), held_raw=float(held.mean()),
               held_ok=float(held[ok].mean()) if ok.any() else float("nan"),
               links=float(np.median(gs.extras["valid/contact_links"])), synth_s=t_syn)
    if "fine/success" in gs.extras:
        out["held_raw_fine"] = float(np.asarray(gs.extras["fine/success"], bool).mean())
    if "alt/success" in gs.extras:
        out["held_raw_alt"] = float(np.asarray(gs.extras["alt/success"], bool).mean())
    if hand is not None:
        from bench_synthesis import joint_entropy, pca_first_ratio

        qpos = np.asarray(gs.grasp_qpos)[ok]
        out["pca1"] = pca_first_ratio(qpos)
        out["entropy_bits"] = joint_entropy(qpos[:, 7:], np.asarray(hand.joint_lower),
                                            np.asarray(hand.joint_upper), 10)
    return out


def print_pooled(rows: list[dict], key: str) -> None:
    """Status ok and held raw pooled over the rows of each value of ``key``."""
    for value in dict.fromkeys(r[key] for r in rows):
        sel = [r for r in rows if r[key] == value]
        n = sum(r["num"] for r in sel)
        held = sum(r["held_raw"] * r["num"] for r in sel) / n
        div = ""
        if all("pca1" in r for r in sel):
            div = (f", mean PCA1 {np.nanmean([r['pca1'] for r in sel]):.3f}, mean entropy "
                   f"{np.nanmean([r['entropy_bits'] for r in sel]):.2f} bits")
        if all("held_raw_alt" in r for r in sel):
            alt = sum(r["held_raw_alt"] * r["num"] for r in sel) / n
            div += f", held raw with the other collision {100 * alt:.1f}%"
        print(f"pooled {key}={value}: status ok {sum(r['status_ok'] for r in sel)} of {n}, "
              f"held raw {100 * held:.1f}%{div}")


def run_grid(pairs, seeds, key: str, arms, num: int, overrides, out: str,
             also_timestep: float | None = None,
             also_collision: str | None = None) -> list[dict]:
    """Every hand:object pair x seed x arm (``overrides(arm)``: `SynthesisConfig`
    fields): one row each, printed as it finishes; then the pooled summary per arm and
    the rows written to ``out``. ``also_timestep``: see `synthesize_and_validate`."""
    rows = []
    print(f"{'hand':12} {'object':11} {'seed':>4} {key:>5} {'ok':>4} {'held raw':>9} "
          f"{'held|ok':>8} {'links':>5} {'synth s':>8} {'PCA1':>5} {'H bits':>6}", flush=True)
    for pair in pairs:
        h, o = pair.split(":")
        for seed in seeds:
            for arm in arms:
                res, gs, t_syn = synthesize_and_validate(
                    HANDS[h], os.path.join(OBJECTS, OBJS[o]), num, seed,
                    also_timestep=also_timestep, also_collision=also_collision,
                    **overrides(arm))
                r = summary(gs, t_syn, res["problem"].hand)
                r.update(hand=h, object=o, seed=seed, num=num, **{key: arm})
                rows.append(r)
                print(f"{h:12} {o:11} {seed:4} {str(arm):>5} {r['status_ok']:4} "
                      f"{100 * r['held_raw']:8.1f}% {100 * r['held_ok']:7.1f}% "
                      f"{r['links']:5.0f} {r['synth_s']:8.0f} {r['pca1']:5.2f} "
                      f"{r['entropy_bits']:6.2f}"
                      + (f"  held raw at {also_timestep:g} s "
                         f"{100 * r['held_raw_fine']:5.1f}%" if also_timestep else "")
                      + (f"  held raw with {also_collision} "
                         f"{100 * r['held_raw_alt']:5.1f}%" if also_collision else ""),
                      flush=True)
    print_pooled(rows, key)
    write_json(out, rows)
    return rows


PAIRS = ["allegro:cracker", "shadow:cracker", "allegro:mustard", "shadow:mustard",
         "allegro:can", "shadow:can", "allegro:random_000"]


def ablation_main(key: str, field: str, arms: list, arm_type=str, pairs=PAIRS) -> None:
    """The command line of a one-setting ablation: ``--num``, ``--seeds``, ``--{key}s``
    (the arms: values of `SynthesisConfig` field ``field``), ``--pairs``, ``--out``
    (default results/ablation_<field>.json); then `run_grid`."""
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument(f"--{key}s", type=arm_type, nargs="*", default=list(arms), dest="arms")
    ap.add_argument("--pairs", nargs="*", default=list(pairs))
    ap.add_argument("--out", default=os.path.join(HERE, "results", f"ablation_{field}.json"))
    a = ap.parse_args()
    run_grid(a.pairs, a.seeds, key, a.arms, a.num, lambda v: {field: v}, a.out)


def write_json(path: str, data) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, path)
