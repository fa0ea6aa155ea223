"""The grasp file format: one `.npz` per run plus a small JSON sidecar.

Per grasp, the `.npz` holds the fields the DexGraspBench evaluator reads,

    obj_path (str), obj_scale (), obj_pose (7: position + wxyz quaternion),
    pregrasp_qpos, grasp_qpos, squeeze_qpos  (7 + n_joints: wrist position 3 +
                                              wrist wxyz quaternion 4 + joints in MJCF order),

stored as arrays with a leading grasp axis (`obj_path` as a string array), and jaxgrasp's
own fields under prefixed names: `hand` (the hand spec), `joint_names`, and any number of
per-grasp extras (energies `energy/<term>`, metric values, exact force closure and
epsilon, status, validation labels `valid/<field>` ...). The JSON sidecar (`<file>.json`)
carries versions, hand, object and settings, so a file says how it was made.

Both files are written atomically (temporary file in the same directory, then
`os.replace`): a crash never leaves a half-written grasp file.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._util import atomic_open

__all__ = ["GraspSet", "save_grasps", "load_grasps", "atomic_write_bytes", "split_qpos"]

FORMAT_VERSION = 1
_CORE = ("obj_path", "obj_scale", "obj_pose", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos")


@dataclass
class GraspSet:
    """A set of N grasps of one hand (NumPy side; what files hold).

    Attributes:
        hand: the hand spec (`load_hand` accepts it).
        joint_names: (n_joints,) the hand's joints in MJCF order.
        obj_path: (N,) object mesh paths or built-in object specs.
        obj_scale: (N,) object scales.
        obj_pose: (N, 7) object poses (position + wxyz quaternion) in the world.
        pregrasp_qpos, grasp_qpos, squeeze_qpos: (N, 7 + n_joints) wrist pose + joints.
        extras: per-grasp arrays with a leading N axis (energies, metrics, status ...).
        meta: JSON-serializable run information (versions, settings ...).
    """

    hand: str
    joint_names: tuple[str, ...]
    obj_path: np.ndarray
    obj_scale: np.ndarray
    obj_pose: np.ndarray
    pregrasp_qpos: np.ndarray
    grasp_qpos: np.ndarray
    squeeze_qpos: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n_j = len(self.joint_names)
        self.obj_pose = np.asarray(self.obj_pose, np.float64)
        N = self.obj_pose.shape[0] if self.obj_pose.ndim == 2 else None
        for name in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"):
            a = np.asarray(getattr(self, name), np.float64)
            if a.ndim != 2 or a.shape[1] != 7 + n_j:
                raise ValueError(
                    f"{name} must have shape (N, {7 + n_j}) (wrist pos 3 + wxyz 4 + "
                    f"{n_j} joints), got {a.shape}"
                )
            N = a.shape[0] if N is None else N
            if a.shape[0] != N:
                raise ValueError(f"{name} has {a.shape[0]} grasps, expected {N}")
            setattr(self, name, a)
        assert N is not None
        self.obj_pose = np.broadcast_to(self.obj_pose, (N, 7)).copy()
        self.obj_scale = np.broadcast_to(np.asarray(self.obj_scale, np.float64), (N,)).copy()
        self.obj_path = np.broadcast_to(np.asarray(self.obj_path, dtype=str), (N,)).copy()
        for k, v in self.extras.items():
            v = np.asarray(v)
            if v.shape[:1] != (N,):
                raise ValueError(f"extra field {k!r} must have a leading axis of {N}, got {v.shape}")
            self.extras[k] = v
        self.joint_names = tuple(self.joint_names)

    def __len__(self) -> int:
        return int(self.grasp_qpos.shape[0])

    def select(self, mask_or_index: Any) -> GraspSet:
        """The subset of grasps selected by a boolean mask or an index array."""
        idx = np.asarray(mask_or_index)
        pick = (lambda a: a[idx])
        return GraspSet(
            hand=self.hand, joint_names=self.joint_names, obj_path=pick(self.obj_path),
            obj_scale=pick(self.obj_scale), obj_pose=pick(self.obj_pose),
            pregrasp_qpos=pick(self.pregrasp_qpos), grasp_qpos=pick(self.grasp_qpos),
            squeeze_qpos=pick(self.squeeze_qpos),
            extras={k: pick(v) for k, v in self.extras.items()}, meta=dict(self.meta),
        )


def split_qpos(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(..., 7 + n) -> wrist position (..., 3), wrist wxyz (..., 4), joints (..., n)."""
    qpos = np.asarray(qpos)
    return qpos[..., :3], qpos[..., 3:7], qpos[..., 7:]


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write `data` to `path` atomically (temp file in the same directory + os.replace)."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def _sidecar(path: str) -> str:
    return path + ".json"


def save_grasps(path: str, grasps: GraspSet) -> None:
    """Write `grasps` to `path` (.npz) and its JSON sidecar, both atomically."""
    import io as _io

    if not path.endswith(".npz"):
        raise ValueError(f"grasp files end in .npz, got {path!r}")
    arrays: dict[str, np.ndarray] = {name: getattr(grasps, name) for name in _CORE}
    arrays["hand"] = np.asarray(grasps.hand)
    arrays["joint_names"] = np.asarray(grasps.joint_names, dtype=str)
    arrays["format_version"] = np.asarray(FORMAT_VERSION)
    for k, v in grasps.extras.items():
        if k in arrays:
            raise ValueError(f"extra field {k!r} clashes with a core field")
        arrays[k] = v
    buf = _io.BytesIO()
    np.savez_compressed(buf, **arrays)
    meta = dict(grasps.meta)
    meta.setdefault("format_version", FORMAT_VERSION)
    meta.setdefault("hand", grasps.hand)
    meta.setdefault("num_grasps", len(grasps))
    meta.setdefault("fields", sorted(arrays))
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_bytes(_sidecar(path), json.dumps(meta, indent=2, default=_json_default).encode())


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def load_grasps(path: str) -> GraspSet:
    """Read a grasp file written by `save_grasps` (the sidecar is optional)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"grasp file not found: {path!r}")
    if not zipfile.is_zipfile(path):  # np.load would try it as a pickle or a .npy
        raise ValueError(
            f"{path!r} is not an .npz archive (a grasp file is one, as written by "
            "`jaxgrasp synthesize` or `jaxgrasp.io.save_grasps`); was it truncated or "
            "overwritten?"
        )
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as e:
        raise ValueError(f"{path!r} is not a readable .npz grasp file: {e}") from None
    with data:
        missing = [k for k in _CORE if k not in data.files]
        if missing:
            raise ValueError(f"{path!r} lacks the grasp fields {missing}; is it a jaxgrasp file?")
        arrays = {k: data[k] for k in data.files}
    meta: dict[str, Any] = {}
    if os.path.isfile(_sidecar(path)):
        try:
            with open(_sidecar(path)) as f:
                meta = json.load(f)
        except (OSError, ValueError) as e:
            raise ValueError(
                f"the sidecar {_sidecar(path)!r} of {path!r} is not readable JSON ({e}); "
                "delete it to load the grasps without their run information"
            ) from None
        if not isinstance(meta, dict):
            raise ValueError(f"the sidecar {_sidecar(path)!r} must hold a JSON object, "
                             f"got {type(meta).__name__}; delete it or rewrite it")
    hand = str(arrays.pop("hand")) if "hand" in arrays else str(meta.get("hand", ""))
    joint_names = tuple(str(s) for s in arrays.pop("joint_names", np.zeros(0, str)))
    if not joint_names:
        n_j = arrays["grasp_qpos"].shape[1] - 7
        joint_names = tuple(f"joint{j}" for j in range(n_j))
    arrays.pop("format_version", None)
    core = {k: arrays.pop(k) for k in _CORE}
    return GraspSet(hand=hand, joint_names=joint_names, **core, extras=arrays, meta=meta)
