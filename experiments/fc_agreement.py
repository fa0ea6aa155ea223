"""Agreement and ranking study of the smooth force-closure metric (issue 3).

Draws balanced random contact sets (K = 3..6, mu in {0.3, 0.6, 1.0}) on a sphere, a box
and two meshes of ``shared/objects``, and compares

* the sign of :func:`jaxgrasp.force_closure_metric` with the exact SOCP test
  :func:`jaxgrasp.is_force_closure` (agreement, per cell and overall);
* on the force-closure cases, the Spearman rank correlation of the metric with the exact
  Ferrari-Canny epsilon (L1, 8-edge pyramids, torques about the object centre divided
  by the object radius), and the same for DexGraspNet's ``E_fc = |G n|^2`` (ranked as
  ``-E_fc``, lower is better). ``E_fc`` has no sign verdict; as its classification we
  report the best agreement any threshold ``E_fc < c`` reaches on this data (an oracle
  threshold: an upper bound for that baseline).

Sampling per (object, K, mu) cell: candidates from three strategies -- uniform random
surface points, near-antipodal constructions (a contact, a partner whose connecting
line lies within a random angle of both normals, the rest random) and clustered patches
(all contacts near one surface point: mostly not closure) -- are labelled by the exact
test and accepted by rejection until half of the cell is closure, half not.

Run: ``python experiments/fc_agreement.py [--n 20000] [--seed 0]``; prints tables and
writes ``experiments/results/fc_agreement.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OBJECTS_DIR = os.path.join(HERE, "..", "..", "shared", "objects")
KS = (3, 4, 5, 6)
MUS = (0.3, 0.6, 1.0)
STRATEGIES = ("random", "antipodal", "clustered")
STRATEGY_P = (0.5, 0.35, 0.15)


# --------------------------------------------------------------------------------------
# Objects as pools of surface points with inward normals
# --------------------------------------------------------------------------------------


def sphere_pool(rng, n=4000, radius=0.04):
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return radius * p, -p


def box_pool(rng, n=4000, half=(0.05, 0.03, 0.02)):
    h = np.asarray(half)
    areas = np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    sign = rng.choice([-1.0, 1.0], size=n)
    p = rng.uniform(-1.0, 1.0, size=(n, 3)) * h
    idx = np.arange(n)
    p[idx, axis] = sign * h[axis]
    normals = np.zeros((n, 3))
    normals[idx, axis] = -sign
    return p, normals


def mesh_pool(rng, filename, n=4000):
    import trimesh

    mesh = trimesh.load(os.path.join(OBJECTS_DIR, filename), force="mesh")
    seed = int(rng.integers(2**31))
    p, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(p), -np.asarray(mesh.face_normals[face])


def object_pools(rng, n=4000):
    pools = {
        "sphere": sphere_pool(rng, n),
        "box": box_pool(rng, n),
    }
    for name, fname in (("duck", "pb_duck.obj"), ("soup_can", "ycb_005_tomato_soup_can.obj")):
        if os.path.exists(os.path.join(OBJECTS_DIR, fname)):
            pools[name] = mesh_pool(rng, fname, n)
    return pools


def object_radius(pool):
    return float(np.max(np.linalg.norm(pool[0], axis=1)))


# --------------------------------------------------------------------------------------
# Candidate contact sets
# --------------------------------------------------------------------------------------


def candidate(rng, pool, K, strategy):
    P, N = pool
    M = len(P)
    if strategy == "random":
        idx = rng.choice(M, K, replace=False)
    elif strategy == "antipodal":
        i = int(rng.integers(M))
        d = P - P[i]
        dist = np.linalg.norm(d, axis=1)
        u = d / np.maximum(dist, 1e-12)[:, None]
        score = np.minimum(u @ N[i], -np.sum(u * N, axis=1))
        score[dist < 1e-9] = -2.0
        cos_max = np.cos(rng.uniform(0.0, 1.0))  # partner within ~0..57 deg of both normals
        ok = np.flatnonzero(score >= cos_max)
        j = int(rng.choice(ok)) if len(ok) else int(np.argmax(score))
        rest = rng.choice(np.setdiff1d(np.arange(M), [i, j]), K - 2, replace=False)
        idx = np.concatenate([[i, j], rest])
    else:  # clustered patch around one point
        i = int(rng.integers(M))
        dist = np.linalg.norm(P - P[i], axis=1)
        near = np.argsort(dist)[: max(K, int(rng.uniform(0.02, 0.25) * M))]
        idx = rng.choice(near, K, replace=False)
    return P[idx], N[idx]


def sample_balanced(rng, pool, K, mu, n, chunk=64):
    """n contact sets (n//2 closure, the rest not) on one object, with exact labels."""
    import jaxgrasp

    want = {True: n // 2, False: n - n // 2}
    got = {True: [], False: []}
    tries = 0
    while want[True] > len(got[True]) or want[False] > len(got[False]):
        strat = rng.choice(len(STRATEGIES), size=chunk, p=STRATEGY_P)
        sets = [candidate(rng, pool, K, STRATEGIES[s]) for s in strat]
        P = np.stack([s[0] for s in sets])
        N = np.stack([s[1] for s in sets])
        labels = np.asarray(jaxgrasp.is_force_closure(P, N, mu))
        tries += chunk
        for k in range(chunk):
            lab = bool(labels[k])
            if len(got[lab]) < want[lab]:
                got[lab].append((P[k], N[k], STRATEGIES[strat[k]]))
        if tries > 200 * n:
            raise RuntimeError(f"cannot balance K={K} mu={mu}: {len(got[True])} closure")
    items = [(p, q, s, True) for p, q, s in got[True]]
    items += [(p, q, s, False) for p, q, s in got[False]]
    P = np.stack([it[0] for it in items])
    N = np.stack([it[1] for it in items])
    strat = np.array([it[2] for it in items])
    label = np.array([it[3] for it in items])
    return P, N, strat, label, tries


# --------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------


def spearman(x, y):
    from scipy.stats import spearmanr

    if len(x) < 3:
        return float("nan")
    return float(spearmanr(x, y)[0])


def best_threshold_agreement(energy, label):
    """max over c of mean((energy < c) == label): the oracle-threshold baseline."""
    order = np.argsort(energy)
    lab = label[order]
    # predict closure for the first k (lowest energy), k = 0..n
    correct = np.concatenate([[np.sum(~lab)], np.sum(~lab) + np.cumsum(np.where(lab, 1, -1))])
    return float(correct.max() / len(label))


def run(n_total, seed, log=print):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxgrasp

    rng = np.random.default_rng(seed)
    pools = object_pools(rng)
    cells = [(o, K, mu) for o in pools for K in KS for mu in MUS]
    per_cell = n_total // len(cells)
    metric = jax.jit(lambda p, n, mu: jaxgrasp.force_closure_metric(p, n, mu))
    energy = jax.jit(jaxgrasp.dexgraspnet_fc_energy)
    rows, data = [], []
    t_sample = t_metric = t_eps = 0.0
    for obj, K, mu in cells:
        t0 = time.perf_counter()
        P, N, strat, label, tries = sample_balanced(rng, pools[obj], K, mu, per_cell)
        t1 = time.perf_counter()
        M = np.asarray(metric(P, N, np.full(len(P), mu)))
        E = np.asarray(energy(P, N))
        t2 = time.perf_counter()
        R = object_radius(pools[obj])
        eps = np.zeros(len(P))
        eps[label] = jaxgrasp.ferrari_canny(P[label], N[label], mu, norm="L1",
                                            num_edges=8, char_length=R)
        t3 = time.perf_counter()
        t_sample += t1 - t0
        t_metric += t2 - t1
        t_eps += t3 - t2
        agree = float(np.mean((M > 0) == label))
        rows.append(dict(object=obj, K=K, mu=mu, n=len(P), tries=tries,
                         closure=int(label.sum()), agreement=agree,
                         spearman_metric=spearman(M[label], eps[label]),
                         spearman_dexgraspnet=spearman(-E[label], eps[label])))
        data.append((obj, K, mu, M, E, eps, label, strat))
        log(f"{obj:9s} K={K} mu={mu:.1f}  n={len(P)}  agree={agree:.4f}  "
            f"rho={rows[-1]['spearman_metric']:.3f}  rho_dgn={rows[-1]['spearman_dexgraspnet']:.3f}")
    return rows, data, dict(sample_s=t_sample, metric_s=t_metric, eps_s=t_eps)


def summarize(rows, data):
    M = np.concatenate([d[3] for d in data])
    E = np.concatenate([d[4] for d in data])
    eps = np.concatenate([d[5] for d in data])
    lab = np.concatenate([d[6] for d in data])
    obj = np.concatenate([[d[0]] * len(d[3]) for d in data])
    K = np.concatenate([[d[1]] * len(d[3]) for d in data])
    strat = np.concatenate([d[7] for d in data])
    groups = {"all": np.ones(len(M), bool)}
    for o in dict.fromkeys(obj):
        groups[f"object={o}"] = obj == o
    for k in KS:
        groups[f"K={k}"] = K == k
    for s in STRATEGIES:
        groups[f"strategy={s}"] = strat == s
    table = []
    for name, g in groups.items():
        fc = g & lab
        table.append(dict(
            group=name, n=int(g.sum()), closure=int((g & lab).sum()),
            metric_agreement=float(np.mean((M[g] > 0) == lab[g])),
            metric_false_pos=int(np.sum((M[g] > 0) & ~lab[g])),
            metric_false_neg=int(np.sum((M[g] <= 0) & lab[g])),
            dexgraspnet_best_threshold_agreement=best_threshold_agreement(E[g], lab[g]),
            metric_spearman_eps=spearman(M[fc], eps[fc]),
            dexgraspnet_spearman_eps=spearman(-E[fc], eps[fc]),
        ))
    return table


def print_table(table):
    hdr = (f"{'group':20s} {'n':>6s} {'FC':>6s} {'agree':>7s} {'FP':>4s} {'FN':>4s} "
           f"{'E_fc thr*':>9s} {'rho(M,eps)':>10s} {'rho(-E,eps)':>11s}")
    print(hdr)
    print("-" * len(hdr))
    for r in table:
        print(f"{r['group']:20s} {r['n']:6d} {r['closure']:6d} {r['metric_agreement']:7.4f} "
              f"{r['metric_false_pos']:4d} {r['metric_false_neg']:4d} "
              f"{r['dexgraspnet_best_threshold_agreement']:9.4f} "
              f"{r['metric_spearman_eps']:10.3f} {r['dexgraspnet_spearman_eps']:11.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "fc_agreement.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows, data, timing = run(args.n, args.seed)
    table = summarize(rows, data)
    print()
    print_table(table)
    import jax

    meta = dict(
        n=args.n, seed=args.seed, wall_s=time.perf_counter() - t0, timing=timing,
        jax=jax.__version__, numpy=np.__version__, python=platform.python_version(),
        machine=platform.machine(), processor=platform.processor(),
        cpus=os.cpu_count(), devices=[str(d) for d in jax.devices()],
        metric="jaxgrasp.force_closure_metric defaults",
        eps="jaxgrasp.ferrari_canny L1, 8 edges, char_length = object radius, centre 0",
    )
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(dict(meta=meta, summary=table, cells=rows), fh, indent=1)
    print(f"\nwrote {args.out} ({meta['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
