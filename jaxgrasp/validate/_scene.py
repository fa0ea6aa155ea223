"""Physics scenes for validation: a floating hand welded to a mocap wrist, and a free object.

The scene follows the DexGraspBench evaluator (see the package docstring for the
protocol and the deviations):

    world
    ├── wrist_mocap (mocap body: carries the wrist pose)
    ├── hand_root   (free joint, welded to wrist_mocap with mjEQ_WELD)
    │   └── frame at the origin  <-  the hand MJCF's worldbody, attached (prefix "hand/")
    └── object      (free joint, mass 0.1 kg, primitive or convex-piece mesh geoms)

The hand keeps its own joints, position actuators, tendons, equalities and its own
contype/conaffinity filtering for hand-hand contacts. The hand-object contact parameters
are the DexGraspBench override (condim 4, friction 0.6 / 0.02, solref (0.005, 1),
solimp (0.5, 0.99, 0.0001)), set on hand and object geoms alike so that MuJoCo's
parameter mixing returns exactly the override.

For the MJX backend (``for_mjx=True``) every geom's contype/conaffinity is cleared and
each (hand collision geom, object geom) pair becomes an explicit ``<pair>`` with the same
parameters: no hand-hand contacts, no broadphase over pairs that cannot matter. Geom types
MJX cannot collide with the object are substituted (see `_MJX_SUBSTITUTE`), and the
convex hulls of the hand's collision meshes are capped at `MJX_MAX_HULL_VERTICES`, like
the object's pieces (recorded in ``substitutions``).
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field

import numpy as np

from ..hand import pid_actuators
from ._protocol import PROTOCOL, Protocol

__all__ = ["Scene", "build_scene"]

OBJECT_MASS = 0.1
HAND_PREFIX = "hand/"
CONTACT_FRICTION = (
    0.6,
    0.6,
    0.02,
    1e-4,
    1e-4,
)  # sliding, sliding, torsional, rolling x2
CONTACT_CONDIM = 4
HAND_SOLREF = (0.005, 1.0)
HAND_SOLIMP = (0.5, 0.99, 0.0001, 0.5, 2.0)
# A blown-up state (NaN, or the object or hand flung this far) ends a test as failed.
DIVERGED_DISTANCE = 10.0


@dataclass
class Scene:
    """A compiled validation scene and the indices the backends need.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        hand: the hand spec it was built from.
        obj: the object spec (mesh path or primitive spec) and `obj_scale`.
        joint_names: hand joints in MJCF order (the order of qpos in grasp files).
        hand_qadr, hand_dadr: (n,) qpos / dof addresses of the hand joints.
        root_qadr, root_dadr: address of the hand root's free joint (7 qpos, 6 dofs).
        obj_qadr, obj_dadr: address of the object's free joint.
        obj_body, mocap_id: object body id, wrist mocap index.
        hand_geoms, obj_geoms: collision geom ids of the hand and of the object.
        hand_bodies: body ids of the attached hand (for "links in contact").
        substitutions: human-readable list of what the scene changed from the hand,
            the object and the protocol: MJX geom substitutions, simplified or
            reduced object hulls, a finer timestep (`servo_timestep`).
        for_mjx: whether contacts are explicit hand-object pairs.
        pid: (nu,) bool, actuators that are ``mujoco.pid`` plugins (their control is
            the target actuator length).
    """

    model: object
    hand: str
    obj: str
    obj_scale: float
    joint_names: tuple[str, ...]
    hand_qadr: np.ndarray
    hand_dadr: np.ndarray
    root_qadr: int
    root_dadr: int
    obj_qadr: int
    obj_dadr: int
    obj_body: int
    mocap_id: int
    hand_geoms: np.ndarray
    obj_geoms: np.ndarray
    hand_bodies: np.ndarray
    protocol: Protocol = PROTOCOL
    substitutions: tuple[str, ...] = ()
    for_mjx: bool = False
    info: dict = field(default_factory=dict)
    pid: np.ndarray | None = None

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


def _mj():
    import mujoco

    return mujoco


def _is_collision_geom(g) -> bool:
    return (int(g.contype) | int(g.conaffinity)) != 0


def _mjx_supported(t1: int, t2: int) -> bool:
    from .._util import import_mjx

    import_mjx()  # quietly, before the submodule import below runs mjx's __init__
    from mujoco.mjx._src import collision_driver  # the table put_model checks against

    a, b = sorted((int(t1), int(t2)))
    return bool(collision_driver.has_collision_fn(a, b))


MJX_MAX_HULL_VERTICES = 64
# C backend: each convex piece of a mesh object is replaced by the hull of a subset of
# its vertices within this distance (m) of it (`jaxgrasp.geometry.simplify_hull`): the
# collision cost grows with hull vertices and scanned meshes carry hundreds on their rims.
HULL_TOLERANCE = 5e-4


def _farthest_points(V: np.ndarray, k: int) -> np.ndarray:
    """k of the points V (n, 3) by farthest-point sampling (deterministic)."""
    from ..geometry._query import farthest_point_indices

    return V[farthest_point_indices(V, k)]


def _cylinder_mesh(radius: float, half_height: float, n: int = 24):
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    V = np.concatenate(
        [np.c_[ring, np.full(n, -half_height)], np.c_[ring, np.full(n, half_height)]]
    )
    return V


_TIMESTEP_FORCE_TOL = 0.2  # of an actuator's force scale
_TIMESTEP_JOINT_TOL = 0.05  # rad (m)
_MIN_TIMESTEP = 0.001  # s


@functools.lru_cache(maxsize=32)
def servo_timestep(path: str, timestep: float) -> float:
    """The protocol's ``timestep``, or a half of it, or a quarter..., down to 1 ms: the
    largest at which the hand's servos behave as they do at a quarter of it.

    DexGraspBench runs every hand at 4 ms. Some hands' actuators are not resolved
    there: the Robotiq 2F-85's tendon servo has a velocity term (``biasprm[2]`` -10)
    and a force limit of 5, and at 4 ms its linkage's velocity chatters, so the servo
    sits at its force limit in the opening direction while it closes (measured on the
    Menagerie 2F-85 v4 and 16 soup-can grasps: 0 held at 4 ms, 13 at 2 ms, 13 at 1 ms).
    The check: the hand alone (gravity and contacts off) closes every actuator over
    its control range in 0.4 s and holds for 0.4 s, at ``dt`` and at ``dt / 4``; while
    an actuator's force in the hold differs by more than `_TIMESTEP_FORCE_TOL` of its
    force scale (force limit, else gain x control span) or a joint by more than
    `_TIMESTEP_JOINT_TOL`, ``dt`` is halved. Measured: the Menagerie Allegro, Shadow and
    LEAP hands keep 4 ms (forces within 0.3% of scale, joints within 0.01 rad); both
    2F-85 versions get 2 ms (at 4 ms their force differs by 104% of scale, at 2 ms by
    under 0.1%). Cached per (MJCF path, timestep).
    """
    mujoco = _mj()

    model = mujoco.MjModel.from_xml_path(path)
    if model.nu == 0:
        return timestep
    dt = timestep
    while dt / 2 >= _MIN_TIMESTEP * (1 - 1e-9):
        f_dt, q_dt = _free_close(model, dt)
        f_ref, q_ref = _free_close(model, dt / 4)
        scale = _force_scale(model)
        bad_force = np.abs(f_dt - f_ref).max(axis=0) > _TIMESTEP_FORCE_TOL * scale
        if not bad_force.any() and np.abs(q_dt - q_ref).max() <= _TIMESTEP_JOINT_TOL:
            break
        dt /= 2
    return dt


def _force_scale(model) -> np.ndarray:
    span = np.where(model.actuator_ctrllimited.astype(bool),
                    np.diff(model.actuator_ctrlrange, axis=1)[:, 0], 1.0)
    scale = np.abs(model.actuator_gainprm[:, 0]) * span
    lim = model.actuator_forcelimited.astype(bool)
    limit = np.abs(model.actuator_forcerange).max(axis=1)
    scale = np.where(lim, np.minimum(scale, limit), scale)
    return np.maximum(scale, 1e-9)


def _free_close(model, dt: float, close_s: float = 0.4, hold_s: float = 0.4):
    """Actuator forces and qpos (samples every 20 ms of the hold) of the hand alone
    closing every limited actuator from 10% to 90% of its control range."""
    mujoco = _mj()

    m = copy.copy(model)  # MjModel's copy is deep
    default = mujoco.MjModel.from_xml_string("<mujoco/>").opt
    for name in ("iterations", "ls_iterations", "tolerance", "ls_tolerance", "solver",
                 "jacobian", "enableflags"):  # the scene's solver, not the hand's own
        setattr(m.opt, name, getattr(default, name))
    m.opt.timestep = dt
    m.opt.gravity[:] = 0.0
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m.opt.noslip_iterations = 0
    m.opt.disableflags = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    d = mujoco.MjData(m)
    lim = m.actuator_ctrllimited.astype(bool)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    n_close, n_hold = int(round(close_s / dt)), int(round(hold_s / dt))
    every = max(1, int(round(0.02 / dt)))
    forces, qpos = [], []
    for k in range(n_close + n_hold):
        t = min(1.0, (k + 1) / n_close)
        d.ctrl[:] = np.where(lim, lo + (0.1 + 0.8 * t) * (hi - lo), 0.0)
        mujoco.mj_step(m, d)
        if k >= n_close and (k + 1 - n_close) % every == 0:
            forces.append(d.actuator_force.copy())
            qpos.append(d.qpos.copy())
    return np.array(forces), np.array(qpos)


def build_scene(
    hand: str,
    obj: str,
    obj_scale: float = 1.0,
    *,
    for_mjx: bool = False,
    noslip_iterations: int = 2,
    protocol: Protocol = PROTOCOL,
    convex_method: str = "hull",
    hull_tolerance: float | None = HULL_TOLERANCE,
) -> Scene:
    """Build the validation scene for one hand and one object.

    Args:
        hand: hand spec (built-in name, ``menagerie:<robot>/<entry>`` or MJCF path).
        obj: object spec (``sphere:r``, ``box:hx,hy,hz``, ``cylinder:r,hh``,
            ``capsule:r,hh``) or a mesh path; its pose is set per grasp at reset.
        obj_scale: scale applied to the object.
        for_mjx: explicit hand-object contact pairs only, MJX geom substitutions.
        noslip_iterations: MuJoCo C noslip solver iterations (DexGraspBench: 2).
        protocol: protocol constants (timestep is taken from it).
        convex_method: how a mesh object becomes convex collision pieces
            (`jaxgrasp.geometry.convex_pieces`): ``"hull"`` (one piece, how MuJoCo
            collides a single mesh geom anyway) or ``"coacd"`` (approximate convex
            decomposition, as DexGraspBench; needs the optional ``coacd`` package).
        hull_tolerance: C scenes (not ``for_mjx``): simplify each convex piece to the
            hull of a subset of its vertices within this distance (m), so that the
            object's surfaces move inwards by at most that much; ``None`` keeps every
            hull vertex. Measured (YCB soup can, 128 synthesized Allegro grasps): 709 ->
            ~150 vertices at 0.5 mm, C validation ~20% faster, 95-98% the same labels.

    Returns:
        A `Scene` (compiled model + indices).

    Raises:
        HandSpecError / FileNotFoundError / ValueError with the offending input.
    """
    mujoco = _mj()
    from ..hand import HandSpecError, resolve_hand_spec

    path = resolve_hand_spec(hand)
    from ..geometry import convex_pieces, load_object

    # A small SDF grid: physics needs only the mesh and its convex pieces, so an open
    # mesh is fine here (its inside/outside is never used).
    shape = load_object(obj, scale=obj_scale, sdf_resolution=16, num_surface_points=16,
                        allow_open=True)
    try:
        hand_spec = mujoco.MjSpec.from_file(path)
    except ValueError as e:
        raise HandSpecError(f"MuJoCo could not read hand MJCF {path!r}: {e}") from None
    for k in list(hand_spec.keys):  # keyframes are sized for the hand alone
        hand_spec.delete(k)
    for i, g in enumerate(hand_spec.geoms):  # contact pairs need names
        if not g.name:
            g.name = f"geom{i}"
    capped_meshes = set()
    if for_mjx:
        # MJX's convex collision cost (compile and run) grows with hull size, as for the
        # object below: Menagerie Shadow's fingertip meshes have hulls of ~1,100
        # vertices. Cap every hand collision mesh's hull with MuJoCo's own qhull limit.
        meshes = {m.name: m for m in hand_spec.meshes}
        for g in hand_spec.geoms:
            if g.type != mujoco.mjtGeom.mjGEOM_MESH or not _is_collision_geom(g):
                continue
            mesh = meshes.get(g.meshname)
            if mesh is not None and not 0 < mesh.maxhullvert <= MJX_MAX_HULL_VERTICES:
                mesh.maxhullvert = MJX_MAX_HULL_VERTICES
                capped_meshes.add(HAND_PREFIX + mesh.name)
    if any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in hand_spec.joints):
        raise HandSpecError(f"{path!r}: the hand MJCF already has a free joint")

    substitutions: list[str] = []
    dt = servo_timestep(path, protocol.timestep)
    if dt < protocol.timestep:
        k = int(round(protocol.timestep / dt))
        substitutions.append(
            f"timestep {protocol.timestep:g} -> {dt:g} s, {k}x the steps (same "
            f"durations): at {protocol.timestep:g} s the hand's servos do not settle "
            "where they do at a quarter of it (`servo_timestep`)")
        protocol = protocol.at_timestep(dt)

    spec = mujoco.MjSpec()
    spec.modelname = "jaxgrasp_validation"
    opt = spec.option
    opt.timestep = protocol.timestep
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = protocol.impratio
    opt.gravity = [0.0, 0.0, 0.0]
    opt.noslip_iterations = 0 if for_mjx else int(noslip_iterations)
    # A diverged run must stay diverged (and be judged a failure), not snap back.
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)

    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]  # for offscreen strips
    spec.visual.headlight.diffuse = [0.7, 0.7, 0.7]
    world = spec.worldbody
    mocap = world.add_body(name="wrist_mocap", mocap=True)
    root = world.add_body(name="hand_root")
    root.add_freejoint(name="hand_root")
    root.mass = 1e-3
    root.inertia = [1e-7, 1e-7, 1e-7]
    root.explicitinertial = True
    frame = root.add_frame()
    # The protocol's options rule the scene; aligning every option of the hand's own
    # (LEAP sets impratio 100, Menagerie's MJX Shadow iterations 1) keeps MuJoCo's
    # attach from warning that it kept the parent's.
    for name in dir(opt):
        if not name.startswith("_"):
            try:
                setattr(hand_spec.option, name, getattr(opt, name))
            except (AttributeError, TypeError):  # read-only or not settable: harmless
                pass
    spec.attach(hand_spec, prefix=HAND_PREFIX, frame=frame)
    weld = spec.add_equality(
        name="wrist_weld",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="wrist_mocap",
        name2="hand_root",
    )
    weld.data[:] = 0.0
    weld.data[6] = 1.0  # relpose quaternion (identity): root pose = mocap pose
    weld.data[10] = 1.0  # torquescale
    del mocap

    body = world.add_body(name="object")
    body.add_freejoint(name="object")
    obj_geom_names: list[str] = []
    gt = mujoco.mjtGeom
    obj_kind = shape.kind
    obj_params = tuple(float(x) for x in np.asarray(shape.params).ravel())
    pieces = (
        list(convex_pieces(shape, method=convex_method)) if obj_kind == "mesh" else []
    )
    T_shape = np.asarray(
        shape.pose, np.float64
    )  # primitives: geom pose in the object frame

    hand_geoms = [g for g in spec.geoms if g.name.startswith(HAND_PREFIX)]
    hand_coll = [g for g in hand_geoms if _is_collision_geom(g)]
    if for_mjx:
        obj_type = {
            "sphere": gt.mjGEOM_SPHERE,
            "box": gt.mjGEOM_BOX,
            "cylinder": gt.mjGEOM_CYLINDER,
            "capsule": gt.mjGEOM_CAPSULE,
            "mesh": gt.mjGEOM_MESH,
        }[obj_kind]
        if obj_kind == "cylinder" and not all(
            _mjx_supported(g.type, obj_type) for g in hand_coll
        ):
            # MJX collides cylinders with spheres and capsules only: use the prism hull.
            r, hh = obj_params
            substitutions.append(
                f"object cylinder -> 24-gon prism mesh (r={r:g}, hh={hh:g})"
            )
            V = _cylinder_mesh(r, hh) @ T_shape[:3, :3].T + T_shape[:3, 3]
            obj_kind, pieces = "mesh", [(V, None)]
            obj_type = gt.mjGEOM_MESH
        for g in hand_coll:
            if _mjx_supported(g.type, obj_type):
                continue
            old = gt(g.type).name
            new = _MJX_SUBSTITUTE.get(int(g.type))
            if new is None or not _mjx_supported(new, obj_type):
                raise NotImplementedError(
                    f"MJX cannot collide hand geom {g.name!r} ({old}) with a {obj_kind} "
                    "object and jaxgrasp has no substitute for it"
                )
            g.type = new
            substitutions.append(f"{g.name or 'unnamed geom'}: {old} -> {gt(new).name}")

    if obj_kind == "mesh" and for_mjx:
        # MJX's convex collision cost (compile and run) grows with hull size: keep at
        # most MJX_MAX_HULL_VERTICES per piece (farthest-point subset, re-hulled by MuJoCo).
        reduced = [(_farthest_points(np.asarray(V, np.float64), MJX_MAX_HULL_VERTICES), None)
                   if len(V) > MJX_MAX_HULL_VERTICES else (V, F) for V, F in pieces]
        if any(F is None for _, F in reduced):
            substitutions.append(
                f"object mesh pieces reduced to <= {MJX_MAX_HULL_VERTICES} hull vertices")
        pieces = reduced
    if obj_kind == "mesh" and not for_mjx and hull_tolerance is not None:
        from ..geometry import simplify_hull

        n_before = sum(len(V) for V, _ in pieces)
        pieces = [simplify_hull(V, hull_tolerance) for V, _ in pieces]
        n_after = sum(len(V) for V, _ in pieces)
        if n_after < n_before:
            substitutions.append(
                f"object hull vertices {n_before} -> {n_after} "
                f"(within {hull_tolerance * 1e3:g} mm)"
            )
    if obj_kind == "mesh":
        for i, (V, F) in enumerate(pieces):
            mname = f"object_piece{i}"
            mesh = spec.add_mesh(name=mname)
            mesh.uservert = np.asarray(V, np.float64).ravel().tolist()
            if F is not None:
                mesh.userface = np.asarray(F, np.int64).ravel().tolist()
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            body.add_geom(name=f"object/{i}", type=gt.mjGEOM_MESH, meshname=mname)
            obj_geom_names.append(f"object/{i}")
    else:
        size = list(obj_params) + [0.0] * (3 - len(obj_params))
        t = {
            "sphere": gt.mjGEOM_SPHERE,
            "box": gt.mjGEOM_BOX,
            "cylinder": gt.mjGEOM_CYLINDER,
            "capsule": gt.mjGEOM_CAPSULE,
        }[obj_kind]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, T_shape[:3, :3].ravel())
        body.add_geom(
            name="object/0",
            type=t,
            size=size,
            pos=T_shape[:3, 3].tolist(),
            quat=quat.tolist(),
        )
        obj_geom_names.append("object/0")

    obj_geoms_spec = [g for g in spec.geoms if g.name in obj_geom_names]
    for g in hand_coll + obj_geoms_spec:
        g.condim = CONTACT_CONDIM
        g.friction = (
            list(CONTACT_FRICTION[1:4]) if len(g.friction) == 3 else CONTACT_FRICTION
        )
        g.solref = list(HAND_SOLREF)
        g.solimp = list(HAND_SOLIMP)
        g.margin = 0.0
        g.gap = 0.0
    for g in obj_geoms_spec:
        g.density = 1000.0
        g.contype = 0 if for_mjx else 0x7FFFFFFF
        g.conaffinity = 0 if for_mjx else 0x7FFFFFFF
        g.rgba = [0.8, 0.5, 0.2, 1.0]
    if for_mjx:
        for g in hand_geoms:
            g.contype = 0
            g.conaffinity = 0
        for hg in hand_coll:
            for og in obj_geoms_spec:
                p = spec.add_pair(geomname1=hg.name, geomname2=og.name)
                p.condim = CONTACT_CONDIM
                p.friction = list(CONTACT_FRICTION)
                p.solref = list(HAND_SOLREF)
                p.solimp = list(HAND_SOLIMP)
                p.margin = 0.0
                p.gap = 0.0

    try:
        model = spec.compile()
    except ValueError as e:
        raise ValueError(
            f"could not compile the validation scene for {hand!r} + {obj!r}: {e}"
        ) from None
    if for_mjx:
        big = sorted(
            n for n in capped_meshes
            if model.mesh_vertnum[model.mesh(n).id] > MJX_MAX_HULL_VERTICES
        )
        if big:
            substitutions.append(
                f"hand mesh hulls capped at {MJX_MAX_HULL_VERTICES} vertices: "
                + ", ".join(n.removeprefix(HAND_PREFIX) for n in big)
            )
    return _index(
        model,
        spec,
        hand=str(hand),
        obj=str(obj),
        obj_scale=float(obj_scale),
        hand_coll=[g.name for g in hand_coll],
        obj_geom_names=obj_geom_names,
        substitutions=tuple(substitutions),
        for_mjx=for_mjx,
        protocol=protocol,
        convex_method=convex_method,
    )


# Geom types MJX cannot collide with meshes / boxes, and the general substitute:
# cylinder -> capsule of the same radius and axis segment (the caps add one radius at
# each end; cylinders on hands are phalanx shafts, where the cap lies inside the next
# link), ellipsoid -> box of the same half-axes (encloses the ellipsoid).
_MJX_SUBSTITUTE = {5: 3, 4: 6}  # mjGEOM_CYLINDER -> CAPSULE, mjGEOM_ELLIPSOID -> BOX


def _index(
    model,
    spec,
    *,
    hand,
    obj,
    obj_scale,
    hand_coll,
    obj_geom_names,
    substitutions,
    for_mjx,
    protocol,
    convex_method,
) -> Scene:
    mujoco = _mj()
    obj_t = mujoco.mjtObj
    # Object mass: 0.1 kg whatever its size, inertia scaled with it (shape kept).
    ob = mujoco.mj_name2id(model, obj_t.mjOBJ_BODY, "object")
    ratio = OBJECT_MASS / float(model.body_mass[ob])
    model.body_mass[ob] = OBJECT_MASS
    model.body_inertia[ob] *= ratio
    d = mujoco.MjData(model)
    mujoco.mj_setConst(model, d)

    root_body = mujoco.mj_name2id(model, obj_t.mjOBJ_BODY, "hand_root")
    joints = [
        j for j in range(model.njnt) if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE
    ]
    joints.sort(key=lambda j: int(model.jnt_qposadr[j]))
    names = tuple(
        mujoco.mj_id2name(model, obj_t.mjOBJ_JOINT, j)[len(HAND_PREFIX) :]
        for j in joints
    )
    hand_bodies = [
        b
        for b in range(model.nbody)
        if b != root_body and _is_descendant(model, b, root_body)
    ]
    jr = mujoco.mj_name2id(model, obj_t.mjOBJ_JOINT, "hand_root")
    jo = mujoco.mj_name2id(model, obj_t.mjOBJ_JOINT, "object")
    gid = lambda n: mujoco.mj_name2id(model, obj_t.mjOBJ_GEOM, n)  # noqa: E731
    pid_names = pid_actuators(spec)
    pid = np.array([model.actuator(a).name in pid_names for a in range(model.nu)], bool)
    if for_mjx and pid.any():
        raise ValueError(
            f"{hand!r} drives its joints with mujoco.pid plugin actuators, which MJX "
            "does not run: validate with backend='mujoco'"
        )
    return Scene(
        model=model,
        hand=hand,
        obj=obj,
        obj_scale=obj_scale,
        joint_names=names,
        hand_qadr=np.array([model.jnt_qposadr[j] for j in joints], np.int64),
        hand_dadr=np.array([model.jnt_dofadr[j] for j in joints], np.int64),
        root_qadr=int(model.jnt_qposadr[jr]),
        root_dadr=int(model.jnt_dofadr[jr]),
        obj_qadr=int(model.jnt_qposadr[jo]),
        obj_dadr=int(model.jnt_dofadr[jo]),
        obj_body=ob,
        mocap_id=int(
            model.body_mocapid[
                mujoco.mj_name2id(model, obj_t.mjOBJ_BODY, "wrist_mocap")
            ]
        ),
        hand_geoms=np.array([gid(n) for n in hand_coll], np.int64),
        obj_geoms=np.array([gid(n) for n in obj_geom_names], np.int64),
        hand_bodies=np.array(hand_bodies, np.int64),
        protocol=protocol,
        substitutions=substitutions,
        for_mjx=for_mjx,
        info=dict(convex_method=convex_method),
        pid=pid,
    )


def _is_descendant(model, b: int, anc: int) -> bool:
    while b > 0:
        if b == anc:
            return True
        b = int(model.body_parentid[b])
    return False
