"""The `jaxgrasp` command line: synthesize, validate, show, hands, objects."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Any

import numpy as np

__all__ = ["main"]

DEFAULT_HAND = "allegro"
DEFAULT_OBJECT = "bottle"


def _add_synthesize(sub: Any) -> None:
    from .synthesis import SynthesisConfig

    d = SynthesisConfig()
    p = sub.add_parser(
        "synthesize",
        help="synthesize grasps of an object with a hand",
        description=(
            "Optimize a batch of candidate grasps (wrist pose + joints + contacts) with the "
            "log-barrier force-closure energy, check them exactly, validate them in physics "
            "and write the ones that hold."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--hand", default=DEFAULT_HAND,
                   help="built-in hand name, 'menagerie:<robot>/<entry>', or an MJCF path")
    p.add_argument("--object", nargs="+", default=[DEFAULT_OBJECT],
                   help="built-in object name, primitive ('sphere:0.035', 'box:0.03,0.04,0.05', "
                        "'cylinder:0.03,0.06'), or a mesh file (OBJ/STL/PLY/GLB). Several "
                        "objects, or a folder of meshes, run one after another in one "
                        "process, which compiles once for all of them; --out is then a "
                        "folder with one <object>.npz each, and --resume skips the objects "
                        "whose file is already there")
    p.add_argument("--scale", type=float, default=1.0, help="object scale (e.g. 0.001 for mm meshes)")
    p.add_argument("--num", type=int, default=96, help="number of candidates to optimize")
    p.add_argument("--seed", type=int, default=0, help="random seed (a run repeats exactly on the same machine and versions; "
                        "the optimization is chaotic, so another CPU's floating-point "
                        "rounding gives other grasps)")
    p.add_argument("--steps", type=int, default=d.steps, help="optimizer steps per candidate")
    p.add_argument("--polish-steps", type=int, default=d.polish_steps,
                   help="steps after the search that push penetration out at fixed contacts")
    p.add_argument("--pad-cos", type=float, default=d.pad_cos,
                   help="cosine of the finger-pad cone of the contact candidates; 0.2 "
                        "(78 degrees) lets contacts sit on the links' edges: it held more "
                        "Menagerie Shadow grasps than 0.5 (60 degrees; 54.8 -> 60.6%% of "
                        "1,024, Allegro 73.9 -> 74.6%%; experiments/ablation_pad_cos.py)")
    p.add_argument("--contact-clearance", type=float, default=d.contact_clearance,
                   help="keep only contact candidates that a sphere of this radius "
                        "(m) can touch without meeting the rest of their link: drops "
                        "points in recesses and beside primitives that stick out "
                        "further, which cannot reach the object before their neighbour "
                        "penetrates (experiments/ablation_clearance.py); default 0.02, "
                        "0: keep all")
    p.add_argument("--hold", type=float, default=d.polish_weights.hold,
                   help="polish weight of the force the contacts need to hold the "
                        "validation's push through the centre of mass (N per N; "
                        "jaxgrasp.metrics.need_to_hold). With 3 the status-ok grasps "
                        "held more often in physics (68 -> 80%% over 5 Allegro/Shadow/"
                        "LEAP rows, experiments/ablation_hold.py) but a quarter fewer "
                        "were status ok, so as many candidates held (65.0 -> 65.9%%), "
                        "at 6-60%% more synthesis time; 0 (default): off")
    p.add_argument("--batch-size", type=int, default=d.batch_size,
                   help="candidates per compiled chunk (bounds memory)")
    p.add_argument("--contacts", type=int, default=None,
                   help="number of contacts K, each drawn from all the hand's contact "
                   "candidates (distinct); omitted: one contact per finger (the default held "
                   "more grasps in physics: Menagerie Allegro + mustard, 128, 50%% vs 30%% "
                   "at K=6)")
    p.add_argument("--palm-contact", action="store_true",
                   help="one more contact on the palm (power grasps). Held about as many "
                        "grasps in physics (66 -> 67%% pooled over 5 Allegro/Shadow rows, "
                        "experiments/ablation_palm.py) with a third fewer status-ok grasps")
    p.add_argument("--init-roll", choices=["width", "uniform"], default=d.init_roll,
                   help="roll of the initial wrist poses about the approach: 'width' turns "
                        "the hand's grip axis (thumb against fingers, jaw against jaw) "
                        "across the object's narrowest width there, jittered; 'uniform' "
                        "draws it uniformly (experiments/ablation_init_roll.py)")
    p.add_argument("--mu", type=float, default=d.mu, help="friction coefficient for the metric")
    p.add_argument("--collision", choices=["hull", "coacd", "mesh"], default="hull",
                   help="object shape a mesh is optimized against and validated with: "
                        "its convex hull (how MuJoCo collides a mesh), a CoACD "
                        "decomposition (DexGraspBench's collision; needs pip install "
                        "coacd), or the raw mesh (validated as its hull). On five "
                        "non-convex meshes, judged with CoACD pieces, hull-optimized "
                        "grasps held more (Allegro 69.4%%, Shadow 58.1%%) than "
                        "coacd-optimized ones (63.1%%, 45.9%%; "
                        "experiments/ablation_collision.py); judge hull grasps with "
                        "the pieces by `jaxgrasp validate FILE --collision coacd`")
    p.add_argument("--hand-mesh", choices=["bounding", "hull"], default=d.hand_mesh,
                   help="how the hand's mesh links are optimized: their bounding box/"
                        "capsule/sphere, or a 32-plane polytope around their convex hull "
                        "(closer to what MuJoCo collides; held 60.0 -> 65.0%% of 320 Shadow "
                        "grasps, as many LEAP grasps, at 1.5-2.5x the synthesis time; "
                        "experiments/ablation_clearance.py)")
    p.add_argument("--allow-open", action="store_true",
                   help="accept a mesh that is not watertight after repair. Implied with "
                        "--collision hull (the default), where the object is its convex "
                        "hull and the raw mesh's inside/outside does not matter")
    p.add_argument("--out", default=None,
                   help="output .npz (JSON sidecar beside it); default grasps.npz, or the "
                        "folder grasps/ for several objects")
    p.add_argument("--validate", choices=["auto", "mujoco", "mjx", "none"], default="auto",
                   help="physics validation backend (auto: MJX on an accelerator, MuJoCo C on CPU)")
    _add_timestep(p)
    p.add_argument("--settle-exit", action="store_true",
                   help="C validation: pass a direction once the grasp has come to rest "
                        "(0.4 s below 1 cm/s, under half the limits) instead of running "
                        "the full 2 s; faster, not DexGraspBench's exact protocol")
    p.add_argument("--squeeze", choices=["servo", "plan"], default="servo",
                   help="squeeze targets: 'plan' = the planned internal force through the "
                        "servo gains (J^T f / kp); 'servo' adds the joint motion the hand's "
                        "servos need to reach the contacts, measured by rolling out the "
                        "approach in MuJoCo, and puts the internal force where the links "
                        "touch there (jaxgrasp.validate.servo_squeeze)")
    p.add_argument("--keep-all", action="store_true",
                   help="write every candidate with its labels, not only those that pass")
    p.add_argument("--picture", default=None,
                   help="PNG of the best grasps (default: <out>.png, beside each grasp "
                        "file; 'none' to skip)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run: finished chunks are kept in "
                        "<out>.partial.npz while it runs and are loaded instead of recomputed")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _cmd_synthesize(args: argparse.Namespace) -> int:
    from .synthesis import SynthesisConfig

    if _bad_timestep(args, "synthesize"):
        return 2
    overrides = {
        k: v for k, v in dict(num=args.num, seed=args.seed, steps=args.steps,
                              polish_steps=args.polish_steps,
                              batch_size=args.batch_size, n_contacts=args.contacts,
                              mu=args.mu, pad_cos=args.pad_cos,
                              contact_clearance=args.contact_clearance).items()
        if v is not None
    }
    overrides["palm_contact"] = args.palm_contact
    overrides["object_collision"] = None if args.collision == "mesh" else args.collision
    overrides["hand_mesh"] = args.hand_mesh
    overrides["init_roll"] = args.init_roll
    if args.hold < 0 or not np.isfinite(args.hold):
        print(f"error: --hold must be a finite weight >= 0, got {args.hold}", file=sys.stderr)
        return 2
    if args.hold != SynthesisConfig().polish_weights.hold:
        overrides["polish_weights"] = dataclasses.replace(SynthesisConfig().polish_weights,
                                                          hold=args.hold)
    try:
        config = SynthesisConfig(**overrides)
    except ValueError as e:  # name the option, not the config field
        msg = str(e)
        for field_name, flag in (("num", "--num"), ("seed", "--seed"), ("steps", "--steps"),
                                 ("polish_steps", "--polish-steps"), ("mu", "--mu"),
                                 ("batch_size", "--batch-size"), ("n_contacts", "--contacts"),
                                 ("pad_cos", "--pad-cos"),
                                 ("contact_clearance", "--contact-clearance")):
            msg = msg.replace(f"SynthesisConfig.{field_name} ", f"{flag} ")
        msg = msg.replace("None (one contact per finger)", "omitted (one contact per finger)")
        print(f"jaxgrasp synthesize: error: {msg}", file=sys.stderr)
        return 2
    problem = _servo_problem(args)
    if problem:
        print(f"jaxgrasp synthesize: error: {problem}", file=sys.stderr)
        return 2
    specs, several = _object_specs(args.object)
    if not several:
        args.out = args.out or "grasps.npz"
        _synthesize_one(args, config, specs[0], args.out, args.picture)
        return 0
    return _synthesize_many(args, config, specs)


def _servo_problem(args: argparse.Namespace) -> str | None:
    """Why the servo squeeze or the physics validation cannot run this hand (checked
    before synthesis, so that no run is lost to it), or None."""
    from .hand import SERVO_KINDS, load_hand

    if args.squeeze != "servo" and args.validate == "none":
        return None
    hand = load_hand(args.hand)
    bad = [a.name for a in hand.actuators if a.kind not in SERVO_KINDS]
    if not hand.actuators:
        why = f"hand {args.hand!r} has no actuators"
    elif bad:
        why = (f"hand {args.hand!r}: actuators {bad} have no position feedback "
               "(motors, velocity servos, plugins other than mujoco.pid)")
    else:
        return None
    return (f"{why}, so its joints cannot be held at a target in physics; give it "
            "position actuators, or synthesize without physics with --squeeze plan "
            "--validate none")


def _object_specs(given: list[str]) -> tuple[list[str], bool]:
    """The ``--object`` values with folders expanded to their mesh files (sorted); and
    whether this is a run over several objects (more than one, or a folder)."""
    from .geometry import _mesh

    specs, folder = [], False
    for spec in given:
        if os.path.isdir(spec):
            folder = True
            found = sorted(os.path.join(spec, f) for f in os.listdir(spec)
                           if os.path.splitext(f)[1].lower() in _mesh.MESH_EXTENSIONS
                           and os.path.isfile(os.path.join(spec, f)))
            if not found:
                raise ValueError(
                    f"--object {spec}: the folder holds no mesh files "
                    f"({', '.join(sorted(_mesh.MESH_EXTENSIONS))})")
            specs += found
        else:
            specs.append(spec)
    return specs, folder or len(specs) > 1


def _object_stem(spec: str) -> str:
    """File name (without extension) of an object's grasps in a many-object run."""
    from .geometry import _mesh

    if os.path.isfile(spec) or os.path.splitext(spec)[1].lower() in _mesh.MESH_EXTENSIONS:
        return os.path.splitext(os.path.basename(spec))[0]
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in spec)


def _synthesize_many(args: argparse.Namespace, config, specs: list[str]) -> int:
    """Every object in turn, into ``<out>/<stem>.npz``. Objects of one kind reuse the
    compiled programs (`jaxgrasp.geometry.ObjectModel.jit_view`), so only the first pays
    for compiling. An object that cannot be used is reported and skipped; the exit
    status is then 1."""
    if args.picture not in (None, "none"):
        raise ValueError("--picture takes only 'none' with several objects (each object's "
                         "picture goes beside its grasp file)")
    out_dir = args.out or "grasps"
    if os.path.isfile(out_dir):
        raise ValueError(f"--out {out_dir}: with several objects --out is a folder, and "
                         "this is a file")
    stems: dict[str, str] = {}
    for spec in specs:
        stem = _object_stem(spec)
        if stem in stems:
            raise ValueError(f"objects {stems[stem]!r} and {spec!r} would both write "
                             f"{os.path.join(out_dir, stem)}.npz: rename one of them")
        stems[stem] = spec
    from .hand import load_hand

    load_hand(args.hand)  # a bad hand is one error up front, not one per object
    os.makedirs(out_dir, exist_ok=True)
    rows, failed = [], []
    t_all = time.time()
    spent: list[float] = []  # seconds of each object synthesized so far
    for i, (stem, spec) in enumerate(stems.items()):
        out = os.path.join(out_dir, stem + ".npz")
        eta = ""
        if len(spent) >= 2:  # the first object also compiled: estimate from the others
            left = len(stems) - i
            eta = (f" ({time.time() - t_all:.0f} s so far, about "
                   f"{left * sum(spent[1:]) / len(spent[1:]) / 60:.0f} min left)")
        print(f"[{i + 1}/{len(stems)}] {spec} -> {out}{eta}", file=sys.stderr, flush=True)
        if args.resume and os.path.exists(out):
            print("  already written: skipped (--resume)", file=sys.stderr)
            rows.append((stem, None))
            continue
        args.out = out  # what an interrupt's hint names
        try:
            rows.append((stem, _synthesize_one(args, config, spec, out, args.picture)))
            spent.append(rows[-1][1]["seconds"])
        except (ValueError, FileNotFoundError) as e:
            print(f"jaxgrasp synthesize: error: {spec}: {e}; skipped", file=sys.stderr)
            failed.append(spec)
            rows.append((stem, "error"))
    w = max(len("object"), *(len(r[0]) for r in rows)) + 2
    lines = ["", f"{'object':<{w}}{'candidates':>11}{'status ok':>10}{'hold':>6}"
                 f"{'written':>8}{'seconds':>9}", "-" * (w + 44)]
    for stem, r in rows:
        if not isinstance(r, dict):
            lines.append(f"{stem:<{w}}{'(skipped: already written)' if r is None else '(error)':>44}")
            continue
        hold = "-" if r["hold"] is None else str(r["hold"])
        lines.append(f"{stem:<{w}}{r['candidates']:>11}{r['status_ok']:>10}{hold:>6}"
                     f"{r['written']:>8}{r['seconds']:>9.1f}")
    lines.append("-" * (w + 44))
    lines.append(f"{len(rows) - len(failed)} of {len(rows)} objects done in "
                 f"{time.time() - t_all:.0f} s; grasp files in {out_dir}/, this table in "
                 f"{os.path.join(out_dir, 'summary.json')}")
    from .io import atomic_write_bytes

    summary = {"hand": args.hand, "seconds": time.time() - t_all, "objects": [
        {"object": stems[stem], "file": stem + ".npz",
         **(r if isinstance(r, dict) else {"skipped": "error" if r else "already written"})}
        for stem, r in rows]}
    atomic_write_bytes(os.path.join(out_dir, "summary.json"),
                       json.dumps(summary, indent=1).encode())
    print("\n".join(lines))
    if failed:
        print(f"jaxgrasp synthesize: {len(failed)} object(s) failed: {', '.join(failed)}",
              file=sys.stderr)
        return 1
    return 0


def _synthesize_one(args: argparse.Namespace, config, spec: str, out: str,
                    picture: str | None) -> dict[str, Any]:
    """Synthesize, squeeze, validate and write the grasps of one object; prints its
    table and returns its counts."""
    from . import io
    from .synthesis import synthesize

    t0 = time.time()
    obj = _load_object(args, spec)
    partial = out + ".partial.npz"
    if os.path.exists(partial) and not args.resume:
        print(f"note: starting over; {partial} holds an interrupted run "
              "(--resume continues it)", file=sys.stderr)
        os.unlink(partial)
    res = synthesize(args.hand, obj, config, progress=not args.quiet, checkpoint=partial)
    t_synth = time.time() - t0
    n = config.num
    status = res["status"]
    extras = {k: v for k, v in res.items() if isinstance(v, np.ndarray) and v.shape[:1] == (n,)
              and k not in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")}
    hand = res["problem"].hand
    grasps = io.GraspSet(
        hand=args.hand, joint_names=hand.joint_names,
        obj_path=_object_path_for_file(spec),
        obj_scale=args.scale, obj_pose=[0, 0, 0, 1, 0, 0, 0],
        pregrasp_qpos=res["pregrasp_qpos"], grasp_qpos=res["grasp_qpos"],
        squeeze_qpos=res["squeeze_qpos"], extras=extras,
        meta={"command": "synthesize", "hand": args.hand, "object": spec,
              "settings": res["info"]["config"], "versions": _versions(),
              "synthesis_seconds": t_synth,
              "resumed_chunks": res["info"]["resumed_chunks"]},
    )
    t_servo = 0.0
    if args.squeeze == "servo":
        from . import validate

        t1 = time.time()
        grasps = validate.servo_squeeze(
            grasps, protocol=_protocol(args),
            convex_method="hull" if args.collision == "mesh" else args.collision)
        t_servo = time.time() - t1
    rows = [
        ("candidates", n),
        ("exact force closure", int(res["fc_exact"].sum())),
        (f"penetration < {config.max_penetration * 1e3:.0f} mm", int((res["max_penetration"] < config.max_penetration).sum())),
        (f"contact distance < {config.max_contact_distance * 1e3:.0f} mm",
         int((res["max_contact_distance"] < config.max_contact_distance).sum())),
        ("all of the above (status ok)", int((status == 0).sum())),
    ]
    if "servo/measured" in grasps.extras:  # where the squeeze's force sits on MuJoCo's contacts
        rows.append(("squeeze on measured contacts", int(grasps.extras["servo/measured"].sum())))
    t_val = 0.0
    backend = _choose_backend(args.validate, hand)
    _note_mjx_on_cpu(backend)
    if backend is not None:
        from . import validate

        t1 = time.time()
        vpartial = out + ".valid.partial.npz"
        if os.path.exists(vpartial) and not args.resume:
            os.unlink(vpartial)
        grasps = validate.validate_grasps(
            grasps, backend=backend, progress=not args.quiet, checkpoint=vpartial,
            settle_exit=args.settle_exit and backend == "mujoco",
            convex_method="hull" if args.collision == "mesh" else args.collision,
            protocol=_protocol(args))
        t_val = time.time() - t1
        ok = grasps.extras["valid/success"].astype(bool)
        rows.append((f"hold in physics ({backend})", int(ok.sum())))
        if not args.keep_all:
            grasps = grasps.select(ok)
    elif not args.keep_all:
        grasps = grasps.select(status == 0)
    rows.append(("written", len(grasps)))
    io.save_grasps(out, grasps)
    for f in (partial, out + ".valid.partial.npz"):
        if os.path.exists(f):
            os.unlink(f)
    print(_table(rows, [("synthesis", t_synth), ("servo squeeze", t_servo),
                        ("validation", t_val)]))
    print(f"wrote {out} ({len(grasps)} grasps) and {out}.json")
    picture = picture or (os.path.splitext(out)[0] + ".png")
    if picture != "none" and len(grasps):
        try:
            from . import viz

            viz.render_grasps(grasps, picture)
            print(f"wrote {picture}")
        except Exception as e:  # rendering is a convenience: never lose the grasps for it
            print(f"could not render {picture}: {e}", file=sys.stderr)
    return {"candidates": n, "status_ok": int((status == 0).sum()),
            "hold": int(ok.sum()) if backend is not None else None,
            "written": len(grasps), "seconds": time.time() - t0}


def _object_path_for_file(spec: str) -> str:
    """Mesh files are stored by absolute path; built-in names and primitive specs as
    given (`jaxgrasp.geometry.load_object` and the validation scene accept both)."""
    return os.path.abspath(spec) if os.path.isfile(spec) else spec


def _load_object(args: argparse.Namespace, spec: str):
    """The synthesis object. An open (non-watertight) mesh is accepted with
    ``--allow-open``, or with ``--collision hull``, where only its convex hull is used."""
    from . import geometry

    try:
        return geometry.load_object(spec, scale=args.scale, allow_open=args.allow_open)
    except geometry.ObjectError as e:
        if "not watertight" not in str(e) or args.collision != "hull":
            raise
    print(f"note: {spec!r} is not watertight; using it anyway, since with "
          "--collision hull the grasps are optimized and validated against its convex hull",
          file=sys.stderr)
    return geometry.load_object(spec, scale=args.scale, allow_open=True)


def _choose_backend(choice: str, hand: Any = None) -> str | None:
    """``--validate``'s backend: ``auto`` is MJX on an accelerator, C MuJoCo on a CPU or
    for a hand with ``mujoco.pid`` plugin actuators (MJX runs no plugins)."""
    if choice == "none":
        return None
    if choice != "auto":
        return choice
    import jax

    if hand is not None and any(a.kind == "pid" for a in hand.actuators):
        return "mujoco"
    return "mjx" if jax.default_backend() in ("gpu", "tpu") else "mujoco"


def _note_mjx_on_cpu(backend: str | None) -> None:
    """MJX on a CPU is correct but far slower than the C backend: say so up front."""
    if backend != "mjx":
        return
    import jax

    if jax.default_backend() == "cpu":
        print("note: --backend mjx on a CPU is slow: on 2 cores a Menagerie Allegro "
              "grasp takes ~80 s in MJX against ~0.1 s with --backend mujoco "
              "(experiments/bench_validation.py); MJX pays off on an accelerator",
              file=sys.stderr)


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for pkg in ("jaxgrasp", "jax", "jaxlib", "mujoco", "mujoco-mjx", "optax", "numpy", "trimesh"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def _table(rows: list[tuple[str, Any]], timing: list[tuple[str, float]]) -> str:
    w = max(len(r[0]) for r in rows) + 2
    lines = ["", f"{'':{w}}grasps", "-" * (w + 8)]
    lines += [f"{name:<{w}}{value:>6}" for name, value in rows]
    lines += ["-" * (w + 8)]
    lines += [f"{name + ' time':<{w}}{sec:6.1f}s" for name, sec in timing]
    return "\n".join(lines)


def _add_timestep(p: Any) -> None:
    p.add_argument("--timestep", type=float, default=0.004,
                   help="physics timestep (s) of the validation: DexGraspBench's "
                        "0.004, or 0.004 divided by a whole number, with as many more "
                        "steps (same durations). Grasp verdicts of the Menagerie "
                        "Allegro hand are not converged at 0.004 (at 0.002 and 0.001, "
                        "which agree, more hold; see the README); a hand whose servos "
                        "are not resolved at the chosen step gets a finer one")


def _bad_timestep(args: argparse.Namespace, command: str) -> bool:
    try:
        _protocol(args)
    except ValueError as e:
        print(f"jaxgrasp {command}: error: --{e}", file=sys.stderr)
        return True
    return False


def _protocol(args: argparse.Namespace) -> Any:
    from .validate import PROTOCOL

    return PROTOCOL.at_timestep(args.timestep)


def _add_validate(sub: Any) -> None:
    p = sub.add_parser("validate", help="close and shake grasps from a file in physics",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("file", nargs="+",
                   help="grasp .npz file(s), or folders of them (e.g. the --out folder of a "
                        "many-object synthesize), validated one after another")
    p.add_argument("--backend", choices=["mujoco", "mjx"], default="mujoco")
    p.add_argument("--out", default=None,
                   help="output file (default: overwrite FILE with labels); with several "
                        "files a folder, each written under its own name")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted validation from <out>.partial.npz "
                        "(labels are kept there every 64 grasps while it runs)")
    _add_timestep(p)
    p.add_argument("--settle-exit", action="store_true",
                   help="C backend: pass a direction once the grasp has come to rest "
                        "(0.4 s below 1 cm/s, under half the limits) instead of running "
                        "the full 2 s; faster, not DexGraspBench's exact protocol")
    p.add_argument("--collision", choices=["auto", "hull", "coacd"], default="auto",
                   help="how physics collides a mesh object: auto = as the file was "
                        "last validated, else as it was synthesized (its hull by "
                        "default); or its convex hull; or a CoACD decomposition "
                        "(DexGraspBench's; needs pip install coacd). The hull fills "
                        "concavities: the same Allegro grasps of five non-convex "
                        "meshes held 79.7%% with the hull, 69.4%% with CoACD pieces "
                        "(experiments/ablation_collision.py)")
    p.add_argument("--quiet", action="store_true")


def _cmd_validate(args: argparse.Namespace) -> int:
    if _bad_timestep(args, "validate"):
        return 2
    if args.settle_exit and args.backend != "mujoco":
        print("error: --settle-exit needs --backend mujoco", file=sys.stderr)
        return 2
    files, several = [], False
    for f in args.file:
        if os.path.isdir(f):
            several = True
            found = sorted(os.path.join(f, n) for n in os.listdir(f)
                           if n.endswith(".npz") and not n.endswith(".partial.npz"))
            if not found:
                raise ValueError(f"{f}: the folder holds no grasp files (.npz)")
            files += found
        else:
            files.append(f)
    if not several and len(files) == 1:
        return _validate_one(args, files[0], args.out or files[0])
    if args.out and os.path.isfile(args.out):
        raise ValueError(f"--out {args.out}: with several files --out is a folder, and this "
                         "is a file")
    names = [os.path.basename(f) for f in files]
    if args.out and len(set(names)) < len(names):
        raise ValueError("two of the files have the same name and would both be written to "
                         f"--out {args.out}: validate them in place or separately")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    failed, t0 = [], time.time()
    for i, f in enumerate(files):
        out = os.path.join(args.out, os.path.basename(f)) if args.out else f
        print(f"[{i + 1}/{len(files)}] {f} -> {out}", file=sys.stderr, flush=True)
        args.out_current = out
        if args.resume and _has_labels(out):
            print("  already validated: skipped (--resume)", file=sys.stderr)
            continue
        try:
            _validate_one(args, f, out)
        except (ValueError, FileNotFoundError, KeyError) as e:
            print(f"jaxgrasp validate: error: {f}: {e}; skipped", file=sys.stderr)
            failed.append(f)
    print(f"{len(files) - len(failed)} of {len(files)} files validated in "
          f"{time.time() - t0:.0f} s")
    if failed:
        print(f"jaxgrasp validate: {len(failed)} file(s) failed: {', '.join(failed)}",
              file=sys.stderr)
        return 1
    return 0


def _has_labels(path: str) -> bool:
    from . import io

    try:
        return os.path.exists(path) and "valid/success" in io.load_grasps(path).extras
    except (ValueError, OSError):
        return False


def _validate_one(args: argparse.Namespace, file: str, out: str) -> int:
    """Validate one grasp file into ``out``; prints its table."""
    from . import io, validate

    grasps = io.load_grasps(file)
    t0 = time.time()
    # By default with the collision shape the grasps were synthesized against.
    method = (validate.collision_method(grasps) if args.collision == "auto"
              else args.collision)
    partial = out + ".partial.npz"
    if os.path.exists(partial) and not args.resume:
        print(f"note: starting over; {partial} holds an interrupted validation "
              "(--resume continues it)", file=sys.stderr)
        os.unlink(partial)
    _note_mjx_on_cpu(args.backend)
    grasps = validate.validate_grasps(grasps, backend=args.backend, progress=not args.quiet,
                                      convex_method=method, settle_exit=args.settle_exit,
                                      checkpoint=partial, protocol=_protocol(args))
    ok = grasps.extras["valid/success"].astype(bool)
    io.save_grasps(out, grasps)
    if os.path.exists(partial):
        os.unlink(partial)
    pen = grasps.extras.get("valid/penetration_depth")
    rows = [("grasps", len(grasps)), ("hold in physics", int(ok.sum()))]
    print(_table(rows, [("validation", time.time() - t0)]))
    if pen is not None and len(pen):
        print(f"success rate {ok.mean():.1%}; penetration at grasp: median "
              f"{1e3 * float(np.median(pen)):.2f} mm, max {1e3 * float(max(pen)):.2f} mm")
    print(f"wrote {out}")
    return 0


def _add_show(sub: Any) -> None:
    p = sub.add_parser("show", help="render the best grasps of a file to a PNG grid",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("file")
    p.add_argument("--out", default=None, help="PNG path (default: FILE with .png)")
    p.add_argument("--num", type=int, default=9, help="how many grasps (best first)")
    p.add_argument("--size", type=int, default=320, help="tile size in pixels")
    p.add_argument("--view", choices=("auto", "fixed"), default="auto",
                   help="auto: each grasp from the side where the hand hides the object "
                        "least; fixed: one camera for all (azimuth 135, elevation -25)")
    p.add_argument("--rollout", type=int, default=None, metavar="I",
                   help="instead of the grid: grasp I of the file (0-based, file order) "
                        "through the validation protocol in C MuJoCo, as a strip of six "
                        "frames (pre-grasp, grasp, squeezed, 0.5 / 1 / 2 s into the test)")
    p.add_argument("--direction", default=None, choices=("+x", "-x", "+y", "-y", "+z", "-z"),
                   help="with --rollout: the test direction shown (default: the one the "
                        "object moved farthest in)")
    p.add_argument("--video", default=None, metavar="PATH",
                   help="with --rollout: also write the whole rollout (closing and test, "
                        "25 frames per simulated second) as .gif (Pillow) or .mp4 "
                        "(imageio + imageio-ffmpeg: pip install \"jaxgrasp[video]\")")


def _cmd_show(args: argparse.Namespace) -> int:
    from . import io, viz

    grasps = io.load_grasps(args.file)
    if args.rollout is None:
        if args.video is not None or args.direction is not None:
            raise SystemExit("jaxgrasp show: --video and --direction need --rollout I "
                             "(the grasp to roll out)")
        out = args.out or os.path.splitext(args.file)[0] + ".png"
        viz.render_grasps(grasps, out, num=args.num, size=args.size, view=args.view)
        print(f"wrote {out}")
        return 0
    out = args.out or f"{os.path.splitext(args.file)[0]}_rollout{args.rollout}.png"
    try:
        r = viz.render_rollout(grasps, args.rollout, out, direction=args.direction,
                               size=args.size, video=args.video, view=args.view)
    except (ValueError, ImportError, RuntimeError) as e:
        raise SystemExit(f"jaxgrasp show: {e}") from None
    when = ", ".join(f"{t:.2f} s" for t in r["times"])
    moved = r["displacement"]
    moved = f"{1e3 * moved:.1f} mm" if moved < 1.0 else f"{moved:.2f} m (out of the hand)"
    print(f"grasp {args.rollout}, test {r['direction']}: the object moved {moved} and turned "
          f"{r['rotation_deg']:.1f} deg from its start")
    print(f"wrote {out} (frames at {when}: pre-grasp, grasp, squeezed, test 0.5 / 1 / 2 s)")
    if args.video:
        print(f"wrote {args.video}")
    return 0


def _add_list(sub: Any) -> None:
    sub.add_parser("hands", help="list built-in hands")
    sub.add_parser("objects", help="list built-in objects")


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (before mujoco loads)
    parser = argparse.ArgumentParser(
        prog="jaxgrasp",
        description="Batched dexterous grasp synthesis and validation on a CPU.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_synthesize(sub)
    _add_validate(sub)
    _add_show(sub)
    _add_list(sub)
    for name in ("synthesize", "validate", "show"):
        sub.choices[name].add_argument(
            "--no-compile-cache", dest="compile_cache", action="store_false",
            default=argparse.SUPPRESS,
            help="do not keep compiled programs on disk (by default they are kept under "
                 "$JAXGRASP_CACHE/xla, ~/.cache/jaxgrasp/xla, and a second run with the "
                 "same shapes skips compiling; JAXGRASP_NO_COMPILE_CACHE=1 also turns it "
                 "off)")
    args = parser.parse_args(argv)
    if args.command in ("synthesize", "validate", "show") and getattr(
        args, "compile_cache", True
    ):
        from ._cache import enable_compilation_cache

        enable_compilation_cache()
    try:
        if args.command == "synthesize":
            return _cmd_synthesize(args)
        if args.command == "validate":
            return _cmd_validate(args)
        if args.command == "show":
            return _cmd_show(args)
        if args.command == "hands":
            from .hand import builtin_hands

            print(json.dumps(builtin_hands(), indent=2))
            return 0
        if args.command == "objects":
            from .geometry import builtin_objects

            print(json.dumps(builtin_objects(), indent=2))
            return 0
    except (ValueError, FileNotFoundError, KeyError) as e:
        # Bad input: say what to fix, without a traceback from deep inside a library.
        print(f"jaxgrasp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        out = getattr(args, "out_current", None) or getattr(args, "out", None) or (
            getattr(args, "file", None) or [None])[0]
        kept = [f for f in (f"{out}.partial.npz", f"{out}.valid.partial.npz")
                if out and os.path.exists(f)]
        hint = (f"; finished work is kept in {', '.join(kept)}: rerun the same command "
                "with --resume to continue") if kept else ""
        print(f"jaxgrasp {args.command}: interrupted{hint}", file=sys.stderr)
        return 130
    return 1


def entry() -> int:
    """The ``jaxgrasp`` command. ``synthesize`` and ``validate`` first re-execute the
    process once with glibc malloc settings that stop XLA's buffers from being faulted
    in page by page on every call (`jaxgrasp._malloc`: ~16% faster energy + gradient,
    measured; ``JAXGRASP_MALLOC_TUNING=0`` turns it off)."""
    if len(sys.argv) > 1 and sys.argv[1] in ("synthesize", "validate"):
        from ._malloc import reexec_with_tunables

        reexec_with_tunables()
    return main()


if __name__ == "__main__":
    sys.exit(entry())
