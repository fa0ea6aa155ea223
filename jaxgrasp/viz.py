"""Pictures of grasps: MuJoCo's offscreen renderer, tiles in a PNG grid.

Rendering is headless: ``MUJOCO_GL`` defaults to ``egl`` (Mesa's software EGL works on
a plain CPU machine, Debian packages ``libegl1`` and ``libgl1-mesa-dri``); set it to
``osmesa`` before importing jaxgrasp to use OSMesa instead. The scene is the validation
scene (`jaxgrasp.validate.build_scene`), so what you see is what physics judged.
"""

from __future__ import annotations

import os
import struct
import zlib
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = ["render_grasps", "render_grasp_images", "write_png", "grid"]


def write_png(path: str, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image as PNG, atomically (no imaging dependency)."""
    from .io import atomic_write_bytes

    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) uint8, got {img.shape}")
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    atomic_write_bytes(path, png)


def grid(images: list[np.ndarray], cols: int | None = None, pad: int = 4) -> np.ndarray:
    """Tile equally sized (H, W, 3) images into one image, row-major, white padding."""
    if not images:
        raise ValueError("no images to tile")
    n = len(images)
    cols = cols or int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    h, w, _ = images[0].shape
    out = np.full((rows * h + (rows + 1) * pad, cols * w + (cols + 1) * pad, 3), 255, np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, cols)
        y, x = pad + r * (h + pad), pad + c * (w + pad)
        out[y: y + h, x: x + w] = img
    return out


def _best_first(gs: Any) -> np.ndarray:
    """Grasps that held in physics first, then by total energy (lowest first)."""
    n = len(gs)
    success = gs.extras.get("valid/success", np.zeros(n, bool)).astype(bool)
    energy = gs.extras.get("energy/total", np.zeros(n)).astype(float)
    return np.lexsort((energy, ~success))


def _check_size(size: Any) -> None:
    if not (isinstance(size, (int, np.integer)) and not isinstance(size, bool)
            and 16 <= size <= 4096):
        raise ValueError(f"image size must be an integer number of pixels in [16, 4096], "
                         f"got {size!r}")


def render_grasp_images(gs: Any, indices: Any, size: int = 320) -> list[np.ndarray]:
    """One (size, size, 3) image per grasp index, at the grasp configuration."""
    _check_size(size)
    import mujoco

    from .validate import build_scene, make_plan

    images = []
    scenes: dict[tuple[str, float], Any] = {}
    renderer = None
    for i in indices:
        key = (str(gs.obj_path[i]), float(gs.obj_scale[i]))
        if key not in scenes:
            scenes[key] = build_scene(gs.hand, key[0], key[1])
        scene = scenes[key]
        m = scene.model
        if renderer is None or renderer.model is not m:
            if renderer is not None:
                renderer.close()
            # MuJoCo's offscreen buffer is 640 x 480 unless the model asks for more.
            m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), size)
            m.vis.global_.offheight = max(int(m.vis.global_.offheight), size)
            renderer = mujoco.Renderer(m, size, size)
        d = mujoco.MjData(m)
        sl = slice(int(i), int(i) + 1)
        plan = make_plan(scene, gs.grasp_qpos[sl], gs.grasp_qpos[sl], gs.grasp_qpos[sl],
                         gs.obj_pose[sl])
        _reset(scene, plan, d)
        mujoco.mj_forward(m, d)
        cam = mujoco.MjvCamera()
        cam.lookat[:] = d.xpos[scene.obj_body]
        cam.distance = 0.45
        cam.azimuth = 135.0
        cam.elevation = -25.0
        renderer.update_scene(d, camera=cam)
        images.append(renderer.render().copy())
    if renderer is not None:
        renderer.close()
    return images


def _reset(scene: Any, plan: Any, d: Any) -> None:
    """The plan's initial state (here: the grasp configuration) in `d`."""
    import mujoco

    mujoco.mj_resetData(scene.model, d)
    d.qpos[:] = plan.qpos0[0]
    d.mocap_pos[scene.mocap_id] = plan.mocap_pos0[0]
    d.mocap_quat[scene.mocap_id] = plan.mocap_quat0[0]


def render_grasps(gs: Any, path: str, num: int = 9, size: int = 320) -> str:
    """Render the best `num` grasps of a `GraspSet` into a PNG grid at `path`."""
    if len(gs) == 0:
        raise ValueError("the grasp file holds no grasps to render")
    if not (isinstance(num, (int, np.integer)) and not isinstance(num, bool) and num >= 1):
        raise ValueError(f"the number of grasps to render must be an integer >= 1, got {num!r}")
    _check_size(size)
    order = _best_first(gs)[:num]
    write_png(path, grid(render_grasp_images(gs, order, size)))
    return path
