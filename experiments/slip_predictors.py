"""Which per-grasp quantity ranks the grasps that slip in physics (issue 5; not a test).

`experiments/whatif_physics.py` found that synthesized grasps are lost by sliding under
the protocol's test forces. This script asks how well quantities known before physics
rank that: the AUC of each for "fails" over labelled grasp files (0.5 = no better than
chance; 1 = every failure ranked above every held grasp).

* ``compliance``: the contact forces under each of the six 1 N test pushes from a
  linear servo-compliance model at the planned contacts: preload = the squeeze's most
  robust internal force (`jaxgrasp.analysis.internal_force`, 3 N mean normal force, as
  synthesis plans it); push response ``df = -K_c G^T (G K_c G^T)^-1 w`` with contact
  stiffness ``K_c = (J K_q^-1 J^T)^-1`` (hand Jacobian at the contacts, diagonal servo
  stiffness `jaxgrasp.hand.servo_stiffness`, stiff contacts). Score: the worst friction
  use ``|f_t| / (mu f_n)`` over contacts and pushes (10 where a contact lets go).
* ``preload``: the same friction use of the preload alone.
* ``object_mm_per_N``: the largest object translation per newton of push in that model.
* ``margin``: minus the internal force's cone margin ``t*`` at the planned contacts.
* the file's own fields: ``epsilon_l1``, ``metric`` (both negated), and
  ``servo/force_margin`` (negated; the same margin at the contacts MuJoCo measures after
  the approach, `jaxgrasp.validate.servo_squeeze`).

    MENAGERIE_ROOT=../shared/menagerie python experiments/slip_predictors.py F.npz ...

Files must carry ``valid/*`` labels and ``contact_*`` fields (``jaxgrasp synthesize
--keep-all``). Writes experiments/results/slip_predictors.json.

Measured on the files of ``whatif_physics.py --synthesize`` (defaults, 64 each, seed 1)
and a Menagerie Allegro + cracker box file of the previous stop (64, defaults):

    file              compliance preload margin eps_l1 metric servo/force_margin
    shadow mustard    0.76       0.75    0.71   0.72   0.70   0.77
    shadow cracker    0.67       0.73    0.73   0.72   0.73   0.76
    leap mustard      0.64       0.50    0.49   0.48   0.46   0.60
    allegro mustard   0.78       0.83    0.79   0.70   0.77   0.88
    allegro cracker   0.76       0.62    0.62   0.65   0.65   0.66

The compliance model ranks slips about as well as the margin measured in MuJoCo (mean
AUC 0.72 vs 0.73) and better than the planned quality where that fails (LEAP); none is
sharp enough to be a substitute for physics.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from _rows import write_json

HERE = os.path.dirname(os.path.abspath(__file__))
MU = 0.6  # the protocol's sliding friction
SQUEEZE_N = 3.0  # mean normal force of the planned squeeze (SynthesisConfig default)
LET_GO = 10.0  # friction use reported for a contact whose normal force is <= 0


def auc(fail: np.ndarray, held: np.ndarray) -> float:
    """P(score of a failed grasp > score of a held one), ties half."""
    a, b = fail[np.isfinite(fail)], held[np.isfinite(held)]
    if not len(a) or not len(b):
        return float("nan")
    gt, eq = a[:, None] > b[None, :], a[:, None] == b[None, :]
    return float(np.mean(gt) + 0.5 * np.mean(eq))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def scores(path: str) -> dict:
    import jax
    import jax.numpy as jnp

    from jaxgrasp import contact, geometry, lie, load_hand
    from jaxgrasp.analysis import internal_force
    from jaxgrasp.hand import servo_stiffness
    from jaxgrasp.io import load_grasps
    from jaxgrasp.kinematics import point_jacobians_at
    from jaxgrasp.synthesis import center_of_mass

    gs = load_grasps(path)
    e = gs.extras
    ok = np.asarray(e["valid/success"], bool)
    hand = load_hand(gs.hand)
    x = np.asarray(e["contact_points"], np.float64)
    n = np.asarray(e["contact_normals"], np.float64)
    bodies = np.asarray(e["contact_body"])
    q = np.asarray(gs.grasp_qpos[:, 7:], np.float64)
    B, K, _ = x.shape
    with jax.enable_x64(True):
        quat = jnp.asarray(gs.grasp_qpos[:, 3:7], jnp.float64)
        R = np.asarray(lie.quat_to_matrix(quat))
        T = np.tile(np.eye(4), (B, 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, gs.grasp_qpos[:, :3]
        J = np.asarray(jax.jit(lambda *a: point_jacobians_at(hand, *a))(
            jnp.asarray(q), jnp.asarray(bodies), jnp.asarray(x), jnp.asarray(T)))
        Rc = np.asarray(contact.contact_rotations(jnp.asarray(n)))
    kp = servo_stiffness(hand)
    com = center_of_mass(geometry.load_object(str(gs.obj_path[0]), allow_open=True))
    f, t = internal_force(x, n, MU, model="point_friction")
    f0 = np.einsum("bkij,bkj->bki", Rc, f[..., :3]) * (K * SQUEEZE_N)
    f0 = np.where(np.isfinite(f0), f0, SQUEEZE_N * n)
    pushes = np.vstack([np.eye(3), -np.eye(3)])

    def use(fk, nk):
        fn = np.einsum("ki,ki->k", fk, nk)
        ft = np.linalg.norm(fk - fn[:, None] * nk, axis=1)
        return np.where(fn > 1e-9, ft / (MU * np.maximum(fn, 1e-9)), LET_GO)

    comp, pre, mm = np.zeros(B), np.zeros(B), np.zeros(B)
    for b in range(B):
        Jl = J[b, :, :3, :].reshape(3 * K, -1)
        Kc = np.linalg.inv(Jl @ np.diag(1.0 / kp) @ Jl.T + 1e-5 * np.eye(3 * K))
        G = np.vstack([np.hstack([np.eye(3)] * K),
                       np.hstack([_skew(x[b, k] - com) for k in range(K)])])
        M = G @ Kc @ G.T
        for d in pushes:
            u = np.linalg.solve(M, np.r_[d, np.zeros(3)])
            df = -(Kc @ G.T @ u).reshape(K, 3)
            comp[b] = max(comp[b], use(f0[b] + df, n[b]).max())
            mm[b] = max(mm[b], 1e3 * np.linalg.norm(u[:3]))
        pre[b] = use(f0[b], n[b]).max()
    cols = {"compliance": comp, "preload": pre, "object_mm_per_N": mm, "margin": -t}
    for k in ("epsilon_l1", "metric", "servo/force_margin"):
        if k in e:
            cols[k] = -np.asarray(e[k], np.float64)
    return dict(file=path, hand=gs.hand, object=os.path.basename(str(gs.obj_path[0])),
                n=B, held=int(ok.sum()),
                auc={k: auc(v[~ok], v[ok]) for k, v in cols.items()})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+")
    a = ap.parse_args(argv)
    rows = [scores(f) for f in a.files]
    keys = list(dict.fromkeys(k for r in rows for k in r["auc"]))
    print(f"{'file':<34}{'held':>9}" + "".join(f"{k[:18]:>19}" for k in keys))
    for r in rows:
        name = f"{r['hand'].split(':')[-1][:16]} {r['object'][:16]}"
        print(f"{name:<34}{r['held']:>4}/{r['n']:<4}"
              + "".join(f"{r['auc'].get(k, float('nan')):>19.2f}" for k in keys))
    write_json(os.path.join(HERE, "results", "slip_predictors.json"), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
