"""How the status-ok share grows along the optimizer's schedule (issue 4; not a test).

    MENAGERIE_ROOT=../shared/menagerie python experiments/ok_along_schedule.py \
        [--hand menagerie:wonik_allegro/right_hand] [--object ycb_005_tomato_soup_can] \
        [--num 128] [--seed 1] [--every 50]

Runs `jaxgrasp.synthesis`'s search and polish phases block by block (the same compiled
blocks `optimize` runs, default settings) and every ``--every`` steps finalizes a copy of
the state (contacts moved to the touching candidates first, as the polish does) to count
status ok, exact force closure and each failure status. Shows where the schedule's steps
buy status-ok grasps: what a shorter schedule would keep for issue 4's grasps per minute.
Prints a table; writes experiments/results/ok_along_schedule.json.
"""

from __future__ import annotations

import argparse
import json
import os
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.normpath(os.path.join(HERE, "..", "..", "shared"))
os.environ.setdefault("MENAGERIE_ROOT", os.path.join(SHARED, "menagerie"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

from jaxgrasp import synthesis as S  # noqa: E402
from jaxgrasp.io import atomic_write_bytes  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hand", default="menagerie:wonik_allegro/right_hand")
    ap.add_argument("--object", default="ycb_005_tomato_soup_can")
    ap.add_argument("--num", type=int, default=128)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every", type=int, default=50, help="steps between counts (multiple of 25)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "ok_along_schedule.json"))
    a = ap.parse_args()
    path = os.path.join(SHARED, "objects", a.object + ".obj")
    obj = path if os.path.isfile(path) else a.object
    cfg = S.SynthesisConfig(num=a.num, batch_size=a.num, seed=a.seed)
    problem, info = S.build_problem(a.hand, obj, cfg)
    state = S.initialize(problem, info, a.num, cfg, seed=a.seed)
    key = jax.random.key(a.seed)
    view = problem.jit_view()
    opt = optax.scale_by_adam()
    rows, done, t0 = [], 0, time.time()
    print(f"{'step':>5} {'phase':>7} {'ok':>5} {'fc':>5} {'not_fc':>6} {'pen':>5} {'far':>5}")
    for p_i, phase in enumerate(S._phases(cfg)):
        traced = S._traced_phase(phase)
        opt_state = opt.init({"t": state.t, "w": jnp.zeros_like(state.t), "q": state.q})
        k = 0
        while k < phase["steps"]:
            n = min(cfg.block, phase["steps"] - k)
            if phase.get("nearest"):
                state = S._nearest_contacts(view, state)
            state, opt_state, key, _ = S._run_block(
                view, state, opt_state, key, jnp.asarray(k), jnp.asarray(n), traced,
                S._block_settings(cfg, hold=phase["weights"].hold > 0))
            k += n
            done += n
            if done % a.every == 0:
                r = S.finalize(problem, S._nearest_contacts(view, state), cfg)
                c = np.bincount(r["status"], minlength=5)
                row = dict(step=done, phase=("search", "polish")[p_i], ok=int(c[0]),
                           fc=int(r["fc_exact"].sum()), not_fc=int(c[1]), pen=int(c[2]),
                           far=int(c[3]))
                rows.append(row)
                print(f"{done:5d} {row['phase']:>7} {row['ok']:5d} {row['fc']:5d} "
                      f"{row['not_fc']:6d} {row['pen']:5d} {row['far']:5d}", flush=True)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    atomic_write_bytes(a.out, json.dumps(dict(
        hand=a.hand, object=a.object, num=a.num, seed=a.seed, rows=rows,
        seconds=time.time() - t0), indent=1).encode())
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
