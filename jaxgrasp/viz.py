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

__all__ = ["render_grasps", "render_grasp_images", "render_rollout", "write_video", "choose_view",
           "visible_fraction", "write_png", "grid"]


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


_VIEWS = ("auto", "fixed")
_FIXED_VIEW = (135.0, -25.0)  # azimuth, elevation (degrees)
_CAM_DISTANCE = 0.45  # m
_SIDE = (70.0, 115.0)  # degrees off the object -> hand direction that `choose_view` keeps
_NEAR = 0.1  # m: hand bodies this close to the object give that direction


def _object_points(m: Any, d: Any, scene: Any, n: int = 48) -> np.ndarray:
    """Up to ``n`` world points on the object's collision geoms (mesh vertices; the
    centre and six points around it for primitives), for the visibility rays."""
    pts = []
    for g in scene.obj_geoms:
        R, x = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
        mid = int(m.geom_dataid[g])
        if int(m.geom_type[g]) == 7 and mid >= 0:  # mjGEOM_MESH
            a, k = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            local = np.asarray(m.mesh_vert[a: a + k], float)
        else:
            r = 0.5 * float(m.geom_rbound[g])  # inside any primitive the bound encloses
            local = np.concatenate([np.zeros((1, 3)), r * np.eye(3), -r * np.eye(3)])
        pts.append(local @ R.T + x)
    P = np.concatenate(pts) if pts else np.asarray(d.xpos[scene.obj_body])[None]
    if len(P) > n:
        P = P[np.linspace(0, len(P) - 1, n).astype(int)]
    return P


def _cam_dir(az: float, el: float) -> np.ndarray:
    """Unit vector from the look-at point to a MuJoCo free camera at (azimuth,
    elevation) degrees."""
    az, el = np.radians(az), np.radians(el)
    return -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def visible_fraction(m: Any, d: Any, scene: Any, view: tuple[float, float]) -> float:
    """Share of the rays from points on the object to a camera at ``view`` (azimuth,
    elevation in degrees, `_CAM_DISTANCE` from the object) that no hand geom blocks."""
    import mujoco

    c = np.asarray(d.xpos[scene.obj_body], float)
    cam = c + _CAM_DISTANCE * _cam_dir(*view)
    geomid = np.zeros(1, np.int32)
    free = 0
    P = _object_points(m, d, scene)
    for p in P:
        v = cam - p
        L = float(np.linalg.norm(v))
        hit = mujoco.mj_ray(m, d, p, v / L, None, 1, scene.obj_body, geomid)
        free += hit < 0 or hit > L
    return free / len(P)


def choose_view(m: Any, d: Any, scene: Any) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of a free camera on the object that sees the
    grasp from the side, with the object least hidden by the hand.

    Candidates are 12 azimuths x 4 elevations. Kept: views 70-115 degrees off the
    direction from the object to the mean of the hand's bodies within 10 cm of it
    (side-on: the fingers and the object both in view, neither behind the palm nor
    hiding the hand behind the object). Score:
    `visible_fraction`, ties broken towards the fixed default view. Cheap: about 2k
    ``mj_ray`` calls per grasp, against about 0.1 s per 64-pixel render."""
    c = np.asarray(d.xpos[scene.obj_body], float)
    x = np.asarray(d.xpos[scene.hand_bodies], float).reshape(-1, 3)
    near = np.linalg.norm(x - c, axis=1) < _NEAR
    a = (x[near] if near.any() else x).mean(0) - c if len(x) else np.zeros(3)
    a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-9 else np.zeros(3)
    u0 = _cam_dir(*_FIXED_VIEW)
    lo, hi = np.cos(np.radians(_SIDE[1])), np.cos(np.radians(_SIDE[0]))
    best, best_score = _FIXED_VIEW, -np.inf
    for az in np.arange(0.0, 360.0, 30.0):
        for el in (-60.0, -35.0, -10.0, 15.0):
            u = _cam_dir(az, el)
            if np.any(a) and not lo <= float(u @ a) <= hi:
                continue
            score = visible_fraction(m, d, scene, (az, el)) + 1e-3 * float(u @ u0)
            if score > best_score:
                best, best_score = (float(az), float(el)), score
    return best


def _grasp_camera(scene: Any, gs: Any, i: int, d: Any, view: str) -> Any:
    """Put grasp ``i`` of ``gs`` (its grasp configuration) into ``d`` and return the
    free camera on the object for ``view`` ("auto": `choose_view`; "fixed")."""
    import mujoco

    from .validate import make_plan

    m = scene.model
    sl = slice(int(i), int(i) + 1)
    plan = make_plan(scene, gs.grasp_qpos[sl], gs.grasp_qpos[sl], gs.grasp_qpos[sl],
                     gs.obj_pose[sl])
    _reset(scene, plan, d)
    mujoco.mj_forward(m, d)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = d.xpos[scene.obj_body]
    cam.distance = _CAM_DISTANCE
    cam.azimuth, cam.elevation = choose_view(m, d, scene) if view == "auto" else _FIXED_VIEW
    return cam


def _fit_offscreen(m: Any, size: int) -> None:
    """MuJoCo's offscreen buffer is 640 x 480 unless the model asks for more."""
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), size)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), size)


def render_grasp_images(gs: Any, indices: Any, size: int = 320,
                        view: str = "auto") -> list[np.ndarray]:
    """One (size, size, 3) image per grasp index, at the grasp configuration.

    ``view="auto"``: each grasp seen from the side that hides the object least
    (`choose_view`); ``"fixed"``: the same camera for every grasp (azimuth 135,
    elevation -25 degrees)."""
    _check_size(size)
    if view not in _VIEWS:
        raise ValueError(f"view must be one of {_VIEWS}, got {view!r}")
    import mujoco

    from .validate import build_scene, collision_method

    method = collision_method(gs)  # the object physics judged: as synthesis saw it
    images = []
    scenes: dict[tuple[str, float], Any] = {}
    renderer = None
    for i in indices:
        key = (str(gs.obj_path[i]), float(gs.obj_scale[i]))
        if key not in scenes:
            scenes[key] = build_scene(gs.hand, key[0], key[1], convex_method=method)
        scene = scenes[key]
        m = scene.model
        if renderer is None or renderer.model is not m:
            if renderer is not None:
                renderer.close()
            _fit_offscreen(m, size)
            renderer = mujoco.Renderer(m, size, size)
        d = mujoco.MjData(m)
        cam = _grasp_camera(scene, gs, i, d, view)
        renderer.update_scene(d, camera=cam, scene_option=_scene_option(scene))
        images.append(renderer.render().copy())
    if renderer is not None:
        renderer.close()
    return images


def _scene_option(scene: Any) -> Any:
    """MuJoCo's default visible geom groups (0-2), plus the groups of the hand's
    collision geoms where some link has a collision geom but nothing visible (Menagerie
    puts collision geoms in group 3; an MJCF without visual meshes would otherwise
    render without those links)."""
    import mujoco

    m = scene.model
    opt = mujoco.MjvOption()
    shown = set(np.flatnonzero(np.asarray(opt.geomgroup)).tolist())
    visible_bodies = {int(m.geom_bodyid[g]) for g in range(m.ngeom)
                      if int(m.geom_group[g]) in shown and m.geom_rgba[g, 3] > 0}
    hidden = [g for g in scene.hand_geoms
              if int(m.geom_bodyid[g]) not in visible_bodies]
    for g in hidden:
        opt.geomgroup[min(int(m.geom_group[g]), 5)] = 1
    return opt


def _reset(scene: Any, plan: Any, d: Any) -> None:
    """The plan's initial state (here: the grasp configuration) in `d`."""
    import mujoco

    mujoco.mj_resetData(scene.model, d)
    d.qpos[:] = plan.qpos0[0]
    d.mocap_pos[scene.mocap_id] = plan.mocap_pos0[0]
    d.mocap_quat[scene.mocap_id] = plan.mocap_quat0[0]


def render_grasps(gs: Any, path: str, num: int = 9, size: int = 320, view: str = "auto") -> str:
    """Render the best `num` grasps of a `GraspSet` into a PNG grid at `path` (``view``:
    see `render_grasp_images`)."""
    if len(gs) == 0:
        raise ValueError("the grasp file holds no grasps to render")
    if not (isinstance(num, (int, np.integer)) and not isinstance(num, bool) and num >= 1):
        raise ValueError(f"the number of grasps to render must be an integer >= 1, got {num!r}")
    _check_size(size)
    order = _best_first(gs)[:num]
    write_png(path, grid(render_grasp_images(gs, order, size, view)))
    return path


def _check_video(path: str, fps: float) -> str:
    """The video's extension, after checking what `write_video` can be given (before
    any physics runs for it)."""
    if not (isinstance(fps, (int, float, np.number)) and not isinstance(fps, bool)
            and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if not ext:
        raise ValueError(f"say the video format by the file's extension (.gif or .mp4), got {path!r}")
    return ext


def write_video(path: str, frames: list[np.ndarray], fps: float = 25.0) -> str:
    """Write (H, W, 3) uint8 frames as a video, atomically: ``.gif`` with Pillow (which
    merges repeated frames into longer ones), ``.mp4`` and the other formats of
    imageio's ffmpeg plugin with imageio. Both are optional (``pip install
    "jaxgrasp[video]"``); a missing one is a clear error, not a traceback."""
    import tempfile

    from .io import atomic_write_bytes

    if len(frames) == 0:
        raise ValueError("no frames to write")
    ext = _check_video(path, fps)
    frames = [np.ascontiguousarray(f, np.uint8) for f in frames]
    fd, tmp = tempfile.mkstemp(suffix=ext)
    os.close(fd)
    try:
        if ext == ".gif":
            try:
                from PIL import Image
            except ImportError as e:
                raise ImportError('writing a .gif needs Pillow: pip install "jaxgrasp[video]"') from e
            imgs = [Image.fromarray(f) for f in frames]
            imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:],
                         duration=int(round(1000.0 / fps)), loop=0)
        else:
            try:
                import imageio.v2 as imageio
            except ImportError as e:
                raise ImportError(f'writing {ext} needs imageio and imageio-ffmpeg: pip install '
                                  f'"jaxgrasp[video]" (or write a .gif, which needs Pillow only)') from e
            try:
                imageio.mimwrite(tmp, frames, fps=float(fps))
            except Exception as e:  # no ffmpeg backend, or a format it cannot write
                raise RuntimeError(f"imageio could not write {ext} ({type(e).__name__}: {e}); "
                                   f"for .mp4 install imageio-ffmpeg, or write a .gif") from e
        with open(tmp, "rb") as f:
            atomic_write_bytes(path, f.read())
    finally:
        os.unlink(tmp)
    return path


def render_rollout(gs: Any, index: int, path: str, *, direction: str | None = None,
                   size: int = 240, video: str | None = None, fps: float = 25.0,
                   view: str = "auto") -> dict[str, Any]:
    """Grasp ``index`` of a `GraspSet` through the validation protocol (C MuJoCo,
    `jaxgrasp.validate.trace_grasp`), rendered.

    Writes to ``path`` a PNG strip of six frames: the reset (pre-grasp), the grasp (end
    of the first closing segment), the squeeze (end of the closing), then 0.5, 1 and 2 s
    into the test along ``direction`` (one of ``"+x" ... "-z"``; default: the direction
    the object moved farthest in, so a failing grasp shows how it fails). With
    ``video``, every recorded frame of that direction's rollout (closing, then the test;
    one per 10 steps, 40 ms of simulated time) goes to a video (`write_video`). The
    camera stays where `choose_view` puts it at the grasp (or the fixed view), looking
    at the object's start, so its motion shows.

    Returns the frame times (s), the direction shown, and its final displacement (m)
    and rotation (deg)."""
    _check_size(size)
    if view not in _VIEWS:
        raise ValueError(f"view must be one of {_VIEWS}, got {view!r}")
    n = len(gs)
    if not (isinstance(index, (int, np.integer)) and not isinstance(index, bool) and 0 <= index < n):
        raise ValueError(f"grasp index must be an integer in [0, {n}), got {index!r}")
    import mujoco

    from .validate import DIRECTION_NAMES, build_scene, collision_method, make_plan
    from .validate._mujoco import trace_grasp

    if direction is not None and direction not in DIRECTION_NAMES:
        raise ValueError(f"direction must be one of {DIRECTION_NAMES}, got {direction!r}")
    if video is not None:
        _check_video(video, fps)
    i = int(index)
    scene = build_scene(gs.hand, str(gs.obj_path[i]), float(gs.obj_scale[i]),
                        convex_method=collision_method(gs))
    m = scene.model
    sl = slice(i, i + 1)
    _fit_offscreen(m, size)
    d = mujoco.MjData(m)
    cam = _grasp_camera(scene, gs, i, d, view)
    plan = make_plan(scene, gs.pregrasp_qpos[sl], gs.grasp_qpos[sl], gs.squeeze_qpos[sl],
                     gs.obj_pose[sl])
    every = 10
    # Record states, not pictures: only the frames shown are rendered (a software-GL
    # render of a mesh hand takes ~0.1 s; the trace records 6 x 71 states).
    tr = trace_grasp(scene, plan, 0, every=every,
                     render=lambda dd: (dd.qpos.copy(), dd.mocap_pos.copy(), dd.mocap_quat.copy()))
    disp = np.linalg.norm(tr["obj_pos"], axis=-1)  # (6, K)
    k = (int(np.argmax(disp[:, -1])) if direction is None else DIRECTION_NAMES.index(direction))
    t = tr["t"]
    close = int(tr["closing_steps"]) // every
    picks = [0, close // 2, close] + [int(np.argmin(np.abs(t - (t[close] + s))))
                                      for s in (0.5, 1.0, 2.0)]
    states = tr["frames"][k]
    renderer = mujoco.Renderer(m, size, size)
    try:
        def render(j: int) -> np.ndarray:
            d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = states[j]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera=cam, scene_option=_scene_option(scene))
            return renderer.render().copy()

        write_png(path, grid([render(j) for j in picks], cols=len(picks)))
        if video is not None:
            write_video(video, [render(j) for j in range(len(states))], fps)
    finally:
        renderer.close()
    return dict(direction=DIRECTION_NAMES[k], times=[float(t[j]) for j in picks],
                displacement=float(disp[k, -1]), rotation_deg=float(tr["rot_deg"][k, -1]))
