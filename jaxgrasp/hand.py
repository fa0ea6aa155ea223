"""Hand models: MJCF / Menagerie / built-in hands into a `HandModel` pytree.

A `HandModel` holds what product-of-exponentials kinematics needs (theory.md §1.5):
the spatial twist of every hinge and slide joint at the model's reference configuration,
the reference pose of every body and site, the kinematic tree, joint limits, actuators and
joint couplings. Everything is expressed in the hand MJCF's own world frame (the frame whose
pose in a scene is the "wrist pose", see theory.md conventions).

Topology (names, parents, which joints move which body) is static pytree metadata; the
numbers are array leaves, so a `HandModel` can be passed into `jax.jit` as an argument.

MuJoCo is imported lazily, inside the loaders only.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._util import static_field as _static

__all__ = [
    "Actuator",
    "Coupling",
    "HandModel",
    "HandSpecError",
    "builtin_hands",
    "load_hand",
    "hand_from_mujoco",
    "servo_stiffness",
    "pid_actuators",
    "SERVO_KINDS",
]

_ASSET_DIR = os.path.join(os.path.dirname(__file__), "assets", "hands")


def _has_joints_below(m: Any, body: int, skip: int) -> bool:
    """Whether any joint other than ``skip`` sits on ``body`` or a descendant of it."""
    for jj in range(m.njnt):
        if jj == skip:
            continue
        b = int(m.jnt_bodyid[jj])
        while b > 0 and b != body:
            b = int(m.body_parentid[b])
        if b == body:
            return True
    return False


class HandSpecError(ValueError):
    """A hand specification or MJCF that jaxgrasp cannot turn into a `HandModel`."""


@dataclass(frozen=True)
class Actuator:
    """One actuator of the hand (static metadata).

    Attributes:
        name: actuator name (or ``actuator<i>``).
        transmission: ``"joint"`` or ``"tendon"``.
        target: index into ``hand.joint_names`` (joint) or ``hand.couplings`` (tendon).
        gear: transmission gear (first component).
        kp: position stiffness (force per unit actuator length) of a servo, 0
            otherwise: ``-biasprm[1]`` of an affine-bias actuator, the ``kp`` of a
            ``mujoco.pid`` plugin.
        ctrl_range: (lo, hi), or (-inf, inf) when unlimited.
        kind: ``"position"`` when MuJoCo's bias falls with the actuator length
            (``biasprm[1] < 0``: a position servo, ``<position>`` or a rescaled
            ``<general>`` such as the Robotiq 2F-85's 0..255 one), ``"pid"`` for a
            ``mujoco.pid`` plugin (its control is the target length), else
            ``"other"`` (motors, velocity servos, other plugins).
    """

    name: str
    transmission: str
    target: int
    gear: float
    kp: float
    ctrl_range: tuple[float, float]
    kind: str


@dataclass(frozen=True)
class Coupling:
    """A joint coupling (static metadata).

    ``kind == "tendon"``: a fixed tendon with length ``sum_i coef_i q[joints[i]]`` (e.g.
    Shadow's coupled distal joints, actuated through the tendon).
    ``kind == "equality"``: a joint equality ``q[joints[0]] = poly(q[joints[1]])`` with
    polynomial coefficients ``coef`` (MuJoCo ``polycoef``, 5 terms); with a single joint,
    ``q[joints[0]] = coef[0]``.
    ``kind in ("connect", "weld")``: a closed kinematic loop between bodies (no joints
    listed). Kinematics here treats the tree as open; MuJoCo enforces the loop in physics.
    For ``connect``, ``bodies = (b1, b2)`` (indices into ``hand.body_names``, -1 for the
    MJCF world) and ``anchors`` the point in b1's frame followed by the same point in
    b2's frame (MuJoCo ``eq_data[:6]``): the loop is closed where the two coincide
    (`jaxgrasp.energy.coupling_residuals`).
    """

    name: str
    kind: str
    joints: tuple[int, ...]
    coef: tuple[float, ...]
    bodies: tuple[int, ...] = ()
    anchors: tuple[float, ...] = ()




@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class HandModel:
    """Kinematic model of a hand (or any tree of hinge and slide joints).

    Shapes (n = number of joints, nb = number of bodies without the world, ns = sites):

    Array leaves:
        joint_twists: (n, 6) spatial twist ``(v, w)`` of each joint at the reference
            configuration, in the MJCF world frame; unit ``w`` for hinges, unit ``v`` and
            ``w = 0`` for slides.
        joint_anchors: (n, 3) a point on each joint's axis at the reference configuration
            (the MJCF joint position); zero for slides.
        joint_ref: (n,) joint values of the reference configuration (MuJoCo ``qpos0``).
        joint_lower, joint_upper: (n,) limits (radians / metres), ``-inf``/``inf`` when
            the joint is unlimited.
        T_root_body0: (nb, 4, 4) pose of each body at the reference configuration.
        T_root_site0: (ns, 4, 4) pose of each site at the reference configuration.

    Static metadata:
        name, source: a label and where the model came from (a path or spec string).
        joint_names: hinge/slide joints in MuJoCo qpos order.
        joint_types: ``"hinge"`` or ``"slide"`` per joint.
        joint_body: index of the body each joint moves.
        body_names: bodies in MuJoCo body order, world excluded.
        body_parent: parent body index, -1 for children of the world.
        body_joints: for each body, its own joints (in application order).
        body_chain: for each body, all joints that move it (ancestors' and its own), in
            order from the root.
        site_names, site_body: sites and the body each is attached to.
        actuators: `Actuator` per MJCF actuator.
        couplings: `Coupling` per fixed tendon / joint equality.
    """

    joint_twists: jax.Array
    joint_anchors: jax.Array
    joint_ref: jax.Array
    joint_lower: jax.Array
    joint_upper: jax.Array
    T_root_body0: jax.Array
    T_root_site0: jax.Array
    name: str = _static()
    source: str = _static()
    joint_names: tuple[str, ...] = _static()
    joint_types: tuple[str, ...] = _static()
    joint_body: tuple[int, ...] = _static()
    body_names: tuple[str, ...] = _static()
    body_parent: tuple[int, ...] = _static()
    body_joints: tuple[tuple[int, ...], ...] = _static()
    body_chain: tuple[tuple[int, ...], ...] = _static()
    site_names: tuple[str, ...] = _static(())
    site_body: tuple[int, ...] = _static(())
    actuators: tuple[Actuator, ...] = _static(())
    couplings: tuple[Coupling, ...] = _static(())

    # ---- sizes and lookups (pure Python, static) ----
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_bodies(self) -> int:
        return len(self.body_names)

    def body_index(self, body: int | str) -> int:
        """Index of a body given its name or index (raises with the known names)."""
        return _lookup(body, self.body_names, "body")

    def site_index(self, site: int | str) -> int:
        return _lookup(site, self.site_names, "site")

    def joint_index(self, joint: int | str) -> int:
        return _lookup(joint, self.joint_names, "joint")

    def astype(self, dtype: Any) -> HandModel:
        """The same model with its float leaves cast to `dtype` (e.g. jnp.float32)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    def __repr__(self) -> str:  # keep it short: the arrays are long
        return (
            f"HandModel(name={self.name!r}, n_joints={self.n_joints}, "
            f"n_bodies={self.n_bodies}, n_sites={len(self.site_names)}, "
            f"actuators={len(self.actuators)}, couplings={len(self.couplings)})"
        )


SERVO_KINDS = ("position", "pid")  # actuators that hold a joint target


def pid_actuators(spec: Any) -> dict[str, dict[str, float]]:
    """``{actuator name: {"kp": ..., "ki": ..., ...}}`` for the actuators of a
    ``mujoco.MjSpec`` that are ``mujoco.pid`` plugin instances (the compiled model does
    not say which plugin an actuator runs)."""
    configs = {p.name: p.config for p in spec.plugins if p.plugin_name == "mujoco.pid"}
    out: dict[str, dict[str, float]] = {}
    for a in spec.actuators:
        inst = a.plugin.name if a.plugin.active else ""
        if a.plugin.plugin_name == "mujoco.pid" and inst in configs:
            out[a.name] = {k: float(v) for k, v in configs[inst].items() if v}
    return out


def servo_stiffness(hand: HandModel) -> np.ndarray:
    """(n_joints,) position-servo stiffness each joint sees, N m/rad (1 where no position
    actuator acts): ``kp gear^2`` of a joint actuator, ``kp (gear c_j)^2`` of a coupling
    (tendon) actuator on each joint it moves, summed. The diagonal of the servos' joint
    stiffness ``K_p``: joint offset ``dq = K_p^-1 tau`` makes the servos apply ``tau``.
    """
    kp = np.zeros(hand.n_joints)
    for a in hand.actuators:
        if a.kind not in SERVO_KINDS:
            continue
        if a.transmission == "joint":
            kp[a.target] += a.kp * a.gear**2
        else:
            c = hand.couplings[a.target]
            for j, coef in zip(c.joints, c.coef):
                kp[j] += a.kp * (a.gear * coef) ** 2
    return np.where(kp > 0, kp, 1.0)


def _lookup(item: int | str, names: tuple[str, ...], what: str) -> int:
    if isinstance(item, (int, np.integer)) and not isinstance(item, bool):
        i = int(item)
        if not -len(names) <= i < len(names):
            raise IndexError(f"{what} index {i} out of range: the hand has {len(names)}")
        return i % len(names)
    if isinstance(item, str):
        try:
            return names.index(item)
        except ValueError:
            raise KeyError(
                f"unknown {what} {item!r}; known {what}s: {', '.join(names)}"
            ) from None
    raise TypeError(f"{what} must be a name or an index, got {type(item).__name__}")


def make_hand(
    *,
    joint_twists: Any,
    joint_anchors: Any,
    joint_types: tuple[str, ...],
    joint_body: tuple[int, ...],
    body_parent: tuple[int, ...],
    T_root_body0: Any,
    joint_lower: Any = None,
    joint_upper: Any = None,
    joint_ref: Any = None,
    joint_names: tuple[str, ...] | None = None,
    body_names: tuple[str, ...] | None = None,
    T_root_site0: Any = None,
    site_names: tuple[str, ...] = (),
    site_body: tuple[int, ...] = (),
    actuators: tuple[Actuator, ...] = (),
    couplings: tuple[Coupling, ...] = (),
    name: str = "hand",
    source: str = "arrays",
) -> HandModel:
    """Build a `HandModel` from arrays (used by the MJCF loader and by `dh`).

    Bodies must be in topological order (each parent before its children), joints in
    order of their bodies, as MuJoCo orders them.
    """
    nb = len(body_parent)
    n = len(joint_types)
    for b, p in enumerate(body_parent):
        if not -1 <= p < b:
            raise HandSpecError(
                f"body {b} has parent {p}: bodies must come after their parents"
            )
    if len(joint_body) != n:
        raise HandSpecError("joint_body must have one entry per joint")
    if any(t not in ("hinge", "slide") for t in joint_types):
        raise HandSpecError(f"joint types must be 'hinge' or 'slide', got {joint_types}")
    if list(joint_body) != sorted(joint_body):
        raise HandSpecError("joints must be ordered by their bodies (MuJoCo order)")
    body_joints = tuple(tuple(j for j in range(n) if joint_body[j] == b) for b in range(nb))
    chain: list[tuple[int, ...]] = []
    for b in range(nb):
        parent = body_parent[b]
        chain.append((chain[parent] if parent >= 0 else ()) + body_joints[b])
    f64 = np.float64
    twists = np.asarray(joint_twists, f64).reshape(n, 6)
    lower = np.full(n, -np.inf) if joint_lower is None else np.asarray(joint_lower, f64)
    upper = np.full(n, np.inf) if joint_upper is None else np.asarray(joint_upper, f64)
    T_sites = np.zeros((0, 4, 4)) if T_root_site0 is None else np.asarray(T_root_site0, f64)
    return HandModel(
        joint_twists=jnp.asarray(twists),
        joint_anchors=jnp.asarray(np.asarray(joint_anchors, f64).reshape(n, 3)),
        joint_ref=jnp.asarray(np.zeros(n) if joint_ref is None else np.asarray(joint_ref, f64)),
        joint_lower=jnp.asarray(lower.reshape(n)),
        joint_upper=jnp.asarray(upper.reshape(n)),
        T_root_body0=jnp.asarray(np.asarray(T_root_body0, f64).reshape(nb, 4, 4)),
        T_root_site0=jnp.asarray(T_sites.reshape(len(site_names), 4, 4)),
        name=name,
        source=source,
        joint_names=tuple(joint_names or (f"joint{j}" for j in range(n))),
        joint_types=tuple(joint_types),
        joint_body=tuple(int(b) for b in joint_body),
        body_names=tuple(body_names or (f"body{b}" for b in range(nb))),
        body_parent=tuple(int(p) for p in body_parent),
        body_joints=body_joints,
        body_chain=tuple(chain),
        site_names=tuple(site_names),
        site_body=tuple(int(b) for b in site_body),
        actuators=tuple(actuators),
        couplings=tuple(couplings),
    )


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------


def builtin_hands() -> dict[str, str]:
    """Built-in hands shipped with the package: name -> MJCF path."""
    if not os.path.isdir(_ASSET_DIR):
        return {}
    return {
        os.path.splitext(f)[0]: os.path.join(_ASSET_DIR, f)
        for f in sorted(os.listdir(_ASSET_DIR))
        if f.endswith(".xml")
    }


def resolve_hand_spec(spec: str) -> str:
    """The MJCF path a hand spec refers to (built-in name, ``menagerie:...`` or a path)."""
    if not isinstance(spec, (str, os.PathLike)):
        raise TypeError(f"hand spec must be a string or path, got {type(spec).__name__}")
    spec = os.fspath(spec)
    builtins = builtin_hands()
    if spec in builtins:
        return builtins[spec]
    if spec.startswith("menagerie:"):
        return _menagerie_xml(spec[len("menagerie:"):])
    if spec.endswith(".xml") or os.sep in spec or os.path.exists(spec):
        if not os.path.isfile(spec):
            raise FileNotFoundError(f"hand MJCF file not found: {spec!r}")
        return spec
    raise HandSpecError(
        f"unknown hand {spec!r}. Use a built-in name ({', '.join(builtins) or 'none'}), "
        "'menagerie:<robot>/<entry>' (e.g. 'menagerie:wonik_allegro/right_hand'), "
        "or a path to an MJCF .xml file."
    )


def _menagerie_xml(rest: str) -> str:
    robot, _, entry = rest.partition("/")
    if not robot:
        raise HandSpecError(
            "menagerie spec needs a robot name: 'menagerie:<robot>/<entry>', "
            "e.g. 'menagerie:wonik_allegro/right_hand'"
        )
    import mujoco_menagerie as mm  # lazy: network/registry only when asked for

    try:
        robot_meta = mm.get(robot)
    except Exception as e:  # the registry raises its own KeyError-like errors
        raise HandSpecError(f"unknown Menagerie robot {robot!r}: {e}") from None
    entries = tuple(robot_meta.entry_names)
    if not entry:
        raise HandSpecError(
            f"menagerie spec needs an entry point: 'menagerie:{robot}/<entry>', "
            f"one of: {', '.join(entries)}"
        )
    if entry not in entries:
        raise HandSpecError(
            f"Menagerie robot {robot!r} has no entry {entry!r}; entries: {', '.join(entries)}"
        )
    try:
        return str(robot_meta.xml(entry))
    except (getattr(mm, "MenagerieError", OSError), OSError) as e:  # e.g. DownloadError
        raise HandSpecError(
            f"could not fetch Menagerie robot {robot!r}: {e}. The mujoco-menagerie "
            "package downloads models on first use; connect to the internet once, or "
            "point MENAGERIE_ROOT at a local Menagerie checkout "
            "(e.g. MENAGERIE_ROOT=../shared/menagerie)."
        ) from None


def load_hand(spec: Any, *, name: str | None = None) -> HandModel:
    """Load a hand.

    Args:
        spec: one of
            - a built-in name (see `builtin_hands()`), e.g. ``"allegro"``;
            - ``"menagerie:<robot>/<entry>"``, loaded through the ``mujoco-menagerie``
              package (``MENAGERIE_ROOT`` points it at a local copy), e.g.
              ``"menagerie:wonik_allegro/right_hand"``;
            - a path to an MJCF file;
            - a ``mujoco.MjModel``.
        name: optional label for the model.

    Returns:
        A `HandModel` in float64 (use ``.astype(jnp.float32)`` for float32 work).

    Raises:
        HandSpecError: unknown names, or an MJCF with free/ball joints or no joints.
    """
    if type(spec).__name__ == "MjModel":
        return hand_from_mujoco(spec, name=name or "mjmodel", source="MjModel")
    path = resolve_hand_spec(spec)
    import mujoco  # lazy

    try:
        model = mujoco.MjModel.from_xml_path(path)
    except ValueError as e:
        raise HandSpecError(f"MuJoCo could not compile {path!r}: {e}") from None
    pid = pid_actuators(mujoco.MjSpec.from_file(path)) if model.nplugin else {}
    label = name or (os.fspath(spec) if not os.path.exists(os.fspath(spec)) else
                     os.path.splitext(os.path.basename(path))[0])
    return hand_from_mujoco(model, name=label, source=os.fspath(spec), pid=pid)


def hand_from_mujoco(model: Any, *, name: str = "hand", source: str = "MjModel",
                     pid: dict[str, dict[str, float]] | None = None) -> HandModel:
    """Extract a `HandModel` from a compiled ``mujoco.MjModel``.

    Runs ``mj_kinematics`` at ``qpos0``: joint axes and anchors in the world frame give
    the joint twists, body and site poses give the reference poses. ``pid``: the
    model's ``mujoco.pid`` plugin actuators (`pid_actuators` of its spec; a compiled
    model alone does not name its plugins, so without it they count as ``"other"``).
    """
    import mujoco

    m = model
    obj = mujoco.mjtObj
    jt = mujoco.mjtJoint

    def nm(kind: Any, i: int, prefix: str) -> str:
        s = mujoco.mj_id2name(m, kind, i)
        return s if s else f"{prefix}{i}"

    if m.njnt == 0:
        raise HandSpecError(
            f"{source}: the MJCF has no joints; a hand needs hinge or slide joints"
        )
    for j in range(m.njnt):
        t = int(m.jnt_type[j])
        if t in (int(jt.mjJNT_FREE), int(jt.mjJNT_BALL)):
            kind = "free" if t == int(jt.mjJNT_FREE) else "ball"
            b = int(m.jnt_bodyid[j])
            if kind == "free" and not _has_joints_below(m, b, j):
                fix = ("It is a body of its own (a scene's object?): pass the hand's own "
                       "MJCF, not a scene that includes it (e.g. Menagerie's "
                       "'right_hand', not 'scene_right').")
            else:
                fix = ("Load the hand MJCF without the free-floating base (jaxgrasp "
                       "supplies the wrist pose)." if kind == "free" else
                       "Replace it by hinges, or weld it in the MJCF.")
            raise HandSpecError(
                f"{source}: joint {nm(obj.mjOBJ_JOINT, j, 'joint')!r} (body "
                f"{nm(obj.mjOBJ_BODY, b, 'body')!r}) is a {kind} joint; "
                f"jaxgrasp hands have hinge and slide joints only. {fix}"
            )
    if m.nmocap:
        raise HandSpecError(f"{source}: mocap bodies are not supported in a hand model")
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)

    nb = m.nbody - 1
    body_parent = tuple(int(m.body_parentid[b]) - 1 for b in range(1, m.nbody))
    T_body = np.zeros((nb, 4, 4))
    for b in range(1, m.nbody):
        T_body[b - 1, :3, :3] = d.xmat[b].reshape(3, 3)
        T_body[b - 1, :3, 3] = d.xpos[b]
        T_body[b - 1, 3, 3] = 1.0
    T_site = np.zeros((m.nsite, 4, 4))
    for s in range(m.nsite):
        T_site[s, :3, :3] = d.site_xmat[s].reshape(3, 3)
        T_site[s, :3, 3] = d.site_xpos[s]
        T_site[s, 3, 3] = 1.0

    # Joints in qpos order (MuJoCo orders joints by body, then by declaration).
    order = sorted(range(m.njnt), key=lambda j: int(m.jnt_qposadr[j]))
    twists, anchors, types, jbody, lower, upper, ref, names = [], [], [], [], [], [], [], []
    for j in order:
        w = np.array(d.xaxis[j], dtype=np.float64)
        w /= np.linalg.norm(w)
        a = np.array(d.xanchor[j], dtype=np.float64)
        if int(m.jnt_type[j]) == int(jt.mjJNT_HINGE):
            twists.append(np.concatenate([-np.cross(w, a), w]))
            anchors.append(a)
            types.append("hinge")
        else:
            twists.append(np.concatenate([w, np.zeros(3)]))
            anchors.append(np.zeros(3))
            types.append("slide")
        jbody.append(int(m.jnt_bodyid[j]) - 1)
        if m.jnt_limited[j]:
            lower.append(float(m.jnt_range[j, 0]))
            upper.append(float(m.jnt_range[j, 1]))
        else:
            lower.append(-np.inf)
            upper.append(np.inf)
        ref.append(float(m.qpos0[m.jnt_qposadr[j]]))
        names.append(nm(obj.mjOBJ_JOINT, j, "joint"))
    mj_to_joint = {j: k for k, j in enumerate(order)}

    couplings: list[Coupling] = []
    tendon_to_coupling: dict[int, int] = {}
    for t in range(m.ntendon):
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        wtypes = [int(m.wrap_type[adr + i]) for i in range(num)]
        if any(w != mujoco.mjtWrap.mjWRAP_JOINT for w in wtypes):
            continue  # spatial tendons are not joint couplings
        joints = tuple(mj_to_joint[int(m.wrap_objid[adr + i])] for i in range(num))
        coef = tuple(float(m.wrap_prm[adr + i]) for i in range(num))
        tendon_to_coupling[t] = len(couplings)
        couplings.append(Coupling(nm(obj.mjOBJ_TENDON, t, "tendon"), "tendon", joints, coef))
    for e in range(m.neq):
        name_e = nm(obj.mjOBJ_EQUALITY, e, "equality")
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT:
            j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            joints = (mj_to_joint[j1],) + ((mj_to_joint[j2],) if j2 >= 0 else ())
            coefs = tuple(float(c) for c in m.eq_data[e, :5])
            couplings.append(Coupling(name_e, "equality", joints, coefs))
        elif int(m.eq_type[e]) in (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)):
            # Closed kinematic loops (e.g. the Robotiq 2F-85's four-bar linkage). PoE
            # kinematics treats the tree as open; the loop is recorded so that users and
            # the physics scene see it, and MuJoCo enforces it in simulation.
            kind = "connect" if int(m.eq_type[e]) == int(mujoco.mjtEq.mjEQ_CONNECT) else "weld"
            loop_bodies: tuple[int, ...] = ()
            loop_anchors: tuple[float, ...] = ()
            if kind == "connect" and int(m.eq_objtype[e]) == int(obj.mjOBJ_BODY):
                loop_bodies = (int(m.eq_obj1id[e]) - 1, int(m.eq_obj2id[e]) - 1)
                loop_anchors = tuple(float(x) for x in m.eq_data[e, :6])
            couplings.append(Coupling(name_e, kind, (), (), loop_bodies, loop_anchors))

    actuators: list[Actuator] = []
    trn = mujoco.mjtTrn
    for a in range(m.nu):
        ttype, tid = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
        if ttype == trn.mjTRN_JOINT:
            transmission, target = "joint", mj_to_joint[tid]
        elif ttype == trn.mjTRN_TENDON and tid in tendon_to_coupling:
            transmission, target = "tendon", tendon_to_coupling[tid]
        elif ttype == trn.mjTRN_TENDON:
            raise HandSpecError(
                f"{source}: actuator {nm(obj.mjOBJ_ACTUATOR, a, 'actuator')!r} pulls "
                f"the spatial tendon {nm(obj.mjOBJ_TENDON, tid, 'tendon')!r}, whose "
                "length is not linear in the joints (a tendon-driven hand, e.g. the "
                "Tetheria Aero Hand): jaxgrasp models joint and fixed-tendon "
                "transmissions only. Use a variant of the MJCF whose actuators drive "
                "the joints (position actuators, or fixed tendons over the joints)"
            )
        else:
            raise HandSpecError(
                f"{source}: actuator {nm(obj.mjOBJ_ACTUATOR, a, 'actuator')!r} uses a "
                "transmission jaxgrasp does not model (only joints and fixed tendons)"
            )
        a_name = nm(obj.mjOBJ_ACTUATOR, a, "actuator")
        cfg = (pid or {}).get(a_name)
        if int(m.actuator_plugin[a]) >= 0:
            kind = "pid" if cfg is not None and cfg.get("kp", 0.0) > 0 else "other"
            kp = cfg["kp"] if kind == "pid" else 0.0
        else:
            b1 = float(m.actuator_biasprm[a, 1])
            affine = int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
            kind = "position" if affine and b1 < 0 else "other"
            kp = -b1 if kind == "position" else 0.0
        lo, hi = (m.actuator_ctrlrange[a] if m.actuator_ctrllimited[a] else (-np.inf, np.inf))
        actuators.append(
            Actuator(a_name, transmission, target, float(m.actuator_gear[a, 0]), kp,
                     (float(lo), float(hi)), kind)
        )
    return make_hand(
        joint_twists=np.array(twists),
        joint_anchors=np.array(anchors),
        joint_types=tuple(types),
        joint_body=tuple(jbody),
        body_parent=body_parent,
        T_root_body0=T_body,
        joint_lower=np.array(lower),
        joint_upper=np.array(upper),
        joint_ref=np.array(ref),
        joint_names=tuple(names),
        body_names=tuple(nm(obj.mjOBJ_BODY, b, "body") for b in range(1, m.nbody)),
        T_root_site0=T_site,
        site_names=tuple(nm(obj.mjOBJ_SITE, s, "site") for s in range(m.nsite)),
        site_body=tuple(int(m.site_bodyid[s]) - 1 for s in range(m.nsite)),
        actuators=tuple(actuators),
        couplings=tuple(couplings),
        name=name,
        source=source,
    )
