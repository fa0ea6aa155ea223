"""What each energy term costs in the synthesis' energy + gradient (issue 4; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/energy_cost.py [--batch 1024]

For the Menagerie Allegro on the YCB soup can (the bench_synthesis throughput case),
``jit(value_and_grad)`` with respect to the wrist translation, rotation and joints, of:
the whole energy as the optimizer evaluates it (``SynthesisConfig.metric_options``, the
shortened barrier schedule), and each part on its own: FK, the contact terms (force
closure metric + contact SDF), hand into object, object into hand, self-penetration; and
the contact terms with the metric's full default schedule, for comparison. Median of
``--repeats`` calls after compilation; each part's share of the whole is the ratio in the
table. The parts overlap in FK, so their sum exceeds the whole slightly.

Prints a table and writes experiments/results/energy_cost.json.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OBJ = os.path.join(HERE, "..", "..", "shared", "objects", "ycb_005_tomato_soup_can.obj")
_MENAGERIE = os.path.join(HERE, "..", "..", "shared", "menagerie")
if os.path.isdir(_MENAGERIE):
    os.environ.setdefault("MENAGERIE_ROOT", os.path.abspath(_MENAGERIE))
HAND = "menagerie:wonik_allegro/right_hand"
PARTS = ["whole energy", "FK", "contact terms", "contact terms, full metric schedule",
         "hand into object", "object into hand", "self-penetration"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "energy_cost.json"))
    a = ap.parse_args()

    import jax
    import jax.numpy as jnp

    from jaxgrasp import collision, geometry, lie, synthesis
    from jaxgrasp import energy as E
    from jaxgrasp.kinematics import forward_kinematics

    config = synthesis.SynthesisConfig()
    obj = geometry.load_object(OBJ)
    problem, info = synthesis.build_problem(HAND, obj, config)
    B = a.batch
    state = synthesis.initialize(problem, info, B, config, seed=0)
    mo = config.metric_options

    def part(name):
        def f(t, w, q, R, idx):
            T = lie.make_transform(R @ lie.so3_exp(w), t)
            if name == "whole energy":
                terms = E.energy_terms(problem, T, q, idx, metric_options=mo)
                return jnp.sum(E.total_energy(terms, config.weights))
            Tb = forward_kinematics(problem.hand, q, T)
            if name == "FK":
                return jnp.sum(Tb[..., :3, 3] ** 2)
            if name == "contact terms":
                return jnp.sum(E.contact_terms(problem, Tb, idx, metric_options=mo)["fc"])
            if name == "contact terms, full metric schedule":
                return jnp.sum(E.contact_terms(problem, Tb, idx)["fc"])
            if name == "hand into object":
                hx = E._points_world(Tb, problem.hand_point_body, problem.hand_points)
                cx = E._points_world(Tb, problem.core_body, problem.core_points)
                sdf = lambda x: geometry.object_sdf(problem.obj, x, interpolation="linear")  # noqa: E731
                return jnp.sum(jax.nn.relu(-sdf(hx))) + jnp.sum(jax.nn.relu(-sdf(cx)))
            if name == "object into hand":
                ox = jnp.broadcast_to(problem.object_points, (B, *problem.object_points.shape))
                return jnp.sum(jax.nn.relu(-collision.hand_sdf(problem.geom, Tb, ox)))
            if name == "self-penetration":
                return jnp.sum(collision.self_penetration(problem.geom, Tb))
            raise ValueError(name)
        return f

    args = (state.t, jnp.zeros_like(state.t), state.q, state.R, state.contact_idx)
    rows = []
    for name in PARTS:
        fn = jax.jit(jax.value_and_grad(part(name), argnums=(0, 1, 2)))
        t0 = time.perf_counter()
        c = fn.lower(*args).compile()
        t_compile = time.perf_counter() - t0
        jax.block_until_ready(c(*args))
        ts = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(c(*args))
            ts.append(time.perf_counter() - t0)
        rows.append(dict(part=name, batch=B, compile_s=t_compile, call_ms=1e3 * float(np.median(ts))))
        print(f"  {name:38s} {rows[-1]['call_ms']:8.1f} ms", flush=True)
    whole = rows[0]["call_ms"]
    sizes = dict(hand_points=int(problem.hand_points.shape[0]),
                 core_points=int(problem.core_points.shape[0]),
                 object_points=int(problem.object_points.shape[0]),
                 contact_candidates=int(problem.cand_points.shape[0]),
                 metric_options=[list(x) for x in mo])
    print(f"\nEnergy + gradient, {HAND} + {os.path.basename(OBJ)}, batch {B}, "
          f"{os.cpu_count()} cores; {sizes}")
    print(f"{'part':40s}{'ms':>9s}{'/ whole':>9s}{'cand/s':>10s}")
    for r in rows:
        r["ratio_to_whole"] = r["call_ms"] / whole
        print(f"{r['part']:40s}{r['call_ms']:>9.1f}{r['ratio_to_whole']:>9.2f}"
              f"{1e3 * B / r['call_ms']:>10,.0f}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    tmp = a.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(dict(hand=HAND, object=os.path.basename(OBJ), sizes=sizes, rows=rows), f,
                  indent=1)
    os.replace(tmp, a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
