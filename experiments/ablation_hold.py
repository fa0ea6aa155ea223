"""The force a grasp needs to hold the protocol's push: does it predict success in
physics, and does weighing it in the synthesis energy raise the hold rate? (issue 5;
not a test)

    MENAGERIE_ROOT=../shared/menagerie python experiments/ablation_hold.py \
        [--num 64] [--seed 1] [--pairs allegro:mustard shadow:mustard allegro:random_000] \
        [--weights 0/0 0/3 0/10 3/3]

DexGraspBench pushes the object through its centre of mass with 1 N per 0.1 kg along
+-x, +-y, +-z. The least total normal force with which the contacts balance that push
(theory 2.2.4, minimum contact forces, torque about the centre of mass) is large when
the contacts sit far from the centre of mass or their cones barely span a direction.

For every hand/object pair and every ``search/polish`` weight of the energy's ``hold``
term (`jaxgrasp.metrics.need_to_hold`, smooth max over the six pushes): synthesize
``--num`` candidates (`SynthesisConfig` defaults otherwise), apply the CLI's servo
squeeze, validate on C MuJoCo, and report status ok, held raw, held among status ok,
synthesis time and the median need. On the unweighted run (``0/0``) it also reports the
held rate of the status-ok grasps by quartile of: the exact need (worst push;
`jaxgrasp.analysis.min_contact_forces`, exact cones), the smooth proxy the energy uses,
the force-closure metric and the Ferrari-Canny epsilon. Prints tables and writes
experiments/results/ablation_hold.json.

Re-measured on the defaults of stop 35 (`--weights 0/0 0/3 --pairs allegro:mustard
shadow:mustard leap:mustard allegro:cracker shadow:cracker`, 64 candidates, seed 1),
held raw 0/0 -> 0/3 (status ok; held among status ok):

    allegro mustard 79.7 -> 84.4% (56 -> 55; 85.7 -> 89.1%)
    shadow  mustard 64.1 -> 64.1% (45 -> 36; 64.4 -> 75.0%)
    leap    mustard 79.7 -> 79.7% (36 -> 27; 83.3 -> 88.9%)
    allegro cracker 68.8 -> 65.6% (59 -> 47; 71.2 -> 78.7%)
    shadow  cracker 32.8 -> 35.9% (44 -> 16; 34.1 -> 50.0%)
    pooled          65.0 -> 65.9% (240 -> 181; 68.3 -> 80.1%)

The term makes the status-ok grasps hold more often but lets fewer reach status ok;
raw, it holds as many, at 6-60% more synthesis time (compilation included).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np

from _rows import HANDS, HERE, OBJECTS, OBJS, synthesize_and_validate  # noqa: E402

DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])


def run(hand: str, obj_path: str, num: int, seed: int, w_search: float, w_polish: float):
    from jaxgrasp.synthesis import SynthesisConfig

    d = SynthesisConfig()
    return synthesize_and_validate(
        hand, obj_path, num, seed, weights=dataclasses.replace(d.weights, hold=w_search),
        polish_weights=dataclasses.replace(d.polish_weights, hold=w_polish))


def need_exact(points, normals, mu, com):
    """(N,) worst-push least total normal force (exact cones, Clarabel), N per N."""
    from jaxgrasp import analysis

    out = np.empty(len(points))
    for i in range(len(points)):
        costs = [analysis.min_contact_forces(points[i], normals[i], mu, np.r_[dd, 0, 0, 0],
                                             center=com)[1] for dd in DIRS]
        out[i] = max(float(c) for c in costs)
    return out


def quartile_held(score, held):
    """Held rate per quartile of ``score`` (ascending: Q1 lowest)."""
    qs = np.quantile(score, [0.25, 0.5, 0.75])
    b = np.digitize(score, qs)
    return [float(held[b == k].mean()) if (b == k).any() else None for k in range(4)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pairs", nargs="*", default=["allegro:mustard", "shadow:mustard",
                                                   "allegro:random_000"])
    ap.add_argument("--weights", nargs="*", default=["0/0", "0/3", "0/10", "3/3"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ablation_hold.json"))
    a = ap.parse_args()

    import jax.numpy as jnp

    from jaxgrasp import geometry
    from jaxgrasp.metrics import need_to_hold
    from jaxgrasp.synthesis import center_of_mass

    rows, pred = [], []
    for pair in a.pairs:
        hk, ok_ = pair.split(":")
        hand, obj_path = HANDS[hk], os.path.join(OBJECTS, OBJS[ok_])
        com = center_of_mass(geometry.collision_object(
            geometry.load_object(obj_path, allow_open=True), "hull"))
        for wspec in a.weights:
            ws, wp = (float(x) for x in wspec.split("/"))
            r, gs, t_syn = run(hand, obj_path, a.num, a.seed, ws, wp)
            held = gs.extras["valid/success"].astype(bool)
            ok = r["status"] == 0
            x, n = r["contact_points"], r["contact_normals"]
            proxy = np.asarray(need_to_hold(jnp.asarray(x), jnp.asarray(n), 0.6,
                                               jnp.asarray(com, x.dtype))).max(-1)
            row = dict(hand=hk, object=ok_, w_search=ws, w_polish=wp, num=a.num, seed=a.seed,
                       status_ok=int(ok.sum()), held_raw=float(held.mean()),
                       held_ok=float(held[ok].mean()) if ok.any() else None,
                       need_proxy_median=float(np.median(proxy)), synthesis_s=t_syn)
            rows.append(row)
            print(f"{hk:8}{ok_:12}{wspec:>7}  ok {row['status_ok']:3d}  held raw "
                  f"{100 * row['held_raw']:5.1f}%  held|ok {100 * (row['held_ok'] or 0):5.1f}%  "
                  f"need med {row['need_proxy_median']:5.2f}  synth {t_syn:5.0f} s", flush=True)
            if ws == 0 and wp == 0 and ok.sum() >= 8:
                exact = need_exact(x[ok], n[ok], 0.6, com)
                h = held[ok]
                scores = {"need (exact), low first": exact, "need (proxy), low first": proxy[ok],
                          "FC metric, high first": -r["metric"][ok],
                          "Ferrari-Canny eps, high first": -r["epsilon_l1"][ok]}
                pr = dict(hand=hk, object=ok_, n_ok=int(ok.sum()),
                          quartiles={k: quartile_held(np.where(np.isfinite(v), v, 1e9), h)
                                     for k, v in scores.items()},
                          spearman_proxy_exact=float(_spearman(proxy[ok], exact)))
                pred.append(pr)
    print("\nHeld rate of status-ok grasps by quartile (Q1 = best by the score):")
    print(f"{'hand':8}{'object':12}{'score':32}{'Q1':>7}{'Q2':>7}{'Q3':>7}{'Q4':>7}")
    for pr in pred:
        for k, q in pr["quartiles"].items():
            print(f"{pr['hand']:8}{pr['object']:12}{k:32}"
                  + "".join(f"{100 * v:7.0f}" if v is not None else f"{'-':>7}" for v in q))
        print(f"{'':20}proxy vs exact need, Spearman {pr['spearman_proxy_exact']:.3f}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out + ".tmp", "w") as f:
        json.dump(dict(argv=vars(a), rows=rows, prediction=pred), f, indent=1)
    os.replace(a.out + ".tmp", a.out)
    print(f"wrote {a.out}")


def _spearman(a, b):
    fin = np.isfinite(a) & np.isfinite(b)
    ra = np.argsort(np.argsort(a[fin]))
    rb = np.argsort(np.argsort(b[fin]))
    return np.corrcoef(ra, rb)[0, 1]


if __name__ == "__main__":
    main()
