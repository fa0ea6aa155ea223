"""Pictures: PNG writer, tiling, and a real offscreen render of a grasp scene."""

import os
import struct
import warnings
import zlib

import numpy as np
import pytest

from jaxgrasp import io
from jaxgrasp.viz import (_FIXED_VIEW, _SIDE, _cam_dir, _reset, choose_view, grid, render_grasps,
                          visible_fraction, write_png)


def _read_png(path):
    with open(path, "rb") as f:
        data = f.read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    idat = data[data.index(b"IDAT") + 4: data.index(b"IEND") - 8]
    raw = zlib.decompress(idat)
    rows = np.frombuffer(raw, np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(rows[:, 0] == 0)  # filter type "none"
    return rows[:, 1:].reshape(h, w, 3)


def test_png_round_trip_and_grid(tmp_path):
    a = np.random.default_rng(0).integers(0, 255, (5, 7, 3), dtype=np.uint8)
    g = grid([a, a, a], cols=2, pad=1)
    assert g.shape == (2 * 5 + 3, 2 * 7 + 3, 3)
    path = str(tmp_path / "x.png")
    write_png(path, g)
    np.testing.assert_array_equal(_read_png(path), g)
    with pytest.raises(ValueError):
        write_png(path, np.zeros((3, 3)))


@pytest.mark.slow
def test_render_a_grasp(tmp_path):
    q = np.zeros((1, 9))
    q[0, 3] = 1.0  # identity wrist; both jaws at 0
    gs = io.GraspSet(hand="parallel_jaw", joint_names=("left_slide", "right_slide"),
                     obj_path="box:0.02,0.02,0.02", obj_scale=1.0,
                     obj_pose=np.array([0, 0, 0.06, 1, 0, 0, 0.0]),
                     pregrasp_qpos=q, grasp_qpos=q, squeeze_qpos=q)
    path = str(tmp_path / "g.png")
    try:
        render_grasps(gs, path, num=1, size=64)
    except Exception as e:  # no GL at all on this machine: say so, don't hide it
        if "gl" in str(e).lower() or "egl" in str(e).lower():
            pytest.skip(f"no offscreen OpenGL here ({e}); MUJOCO_GL={os.environ.get('MUJOCO_GL')}")
        raise
    img = _read_png(path)
    assert img.shape[0] >= 64 and img.std() > 1.0  # not a blank frame
    # Larger than MuJoCo's default 640-pixel offscreen buffer (was MuJoCo's error).
    render_grasps(gs, path, num=1, size=700)
    assert _read_png(path).shape[0] >= 700
    # The auto view shows the box the fixed view hides behind the palm: more of the
    # box's orange in the picture.
    hidden = _jaw_behind_fixed_camera()
    orange = {}
    for view in ("fixed", "auto"):
        render_grasps(hidden, path, num=1, size=96, view=view)
        img = _read_png(path).astype(int)
        orange[view] = int(((img[..., 0] > img[..., 2] + 60) & (img[..., 0] > 100)).sum())
    assert orange["auto"] > 4 * orange["fixed"] + 20, orange
    with pytest.raises(ValueError, match="view must be one of"):
        render_grasps(gs, path, num=1, size=64, view="top")
    for kw, msg in ((dict(num=0), "integer >= 1"), (dict(num=-2), "integer >= 1"),
                    (dict(size=0), r"in \[16, 4096\]"), (dict(size=32.5), "integer")):
        with pytest.raises(ValueError, match=msg):
            render_grasps(gs, path, **{"num": 1, "size": 64, **kw})


def _jaw_behind_fixed_camera():
    """The parallel jaw closed on a box, turned so that the back of its palm faces the
    fixed default camera: from there the box is hidden."""
    from scipy.spatial.transform import Rotation

    z = -_cam_dir(*_FIXED_VIEW)  # the jaw's approach axis points away from that camera
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], 1)
    q = np.zeros((1, 9))
    q[0, 3:7] = Rotation.from_matrix(R).as_quat()[[3, 0, 1, 2]]
    return io.GraspSet(hand="parallel_jaw", joint_names=("left_slide", "right_slide"),
                       obj_path="box:0.02,0.02,0.02", obj_scale=1.0,
                       obj_pose=np.concatenate([0.06 * z, [1.0, 0, 0, 0]])[None],
                       pregrasp_qpos=q, grasp_qpos=q, squeeze_qpos=q)


def test_auto_view_sees_the_object_the_fixed_view_cannot():
    import mujoco

    from jaxgrasp.validate import build_scene, make_plan

    gs = _jaw_behind_fixed_camera()
    scene = build_scene(gs.hand, gs.obj_path[0], 1.0)
    m, d = scene.model, mujoco.MjData(scene.model)
    q = gs.grasp_qpos
    _reset(scene, make_plan(scene, q, q, q, gs.obj_pose), d)
    mujoco.mj_forward(m, d)
    assert visible_fraction(m, d, scene, _FIXED_VIEW) < 0.1  # the palm hides the box
    view = choose_view(m, d, scene)
    assert visible_fraction(m, d, scene, view) > 0.5
    # Side-on: never from behind the hand, nor hiding it behind the object.
    c = d.xpos[scene.obj_body]
    a = d.xpos[scene.hand_bodies].mean(0) - c  # all within 10 cm of the box here
    cos = float(_cam_dir(*view) @ a / np.linalg.norm(a))
    assert np.cos(np.radians(_SIDE[1])) - 1e-9 <= cos <= np.cos(np.radians(_SIDE[0])) + 1e-9


def _jaw_rollouts():
    """Two parallel-jaw grasps on a box (notebook 04): squeezed past contact (holds) and
    left open at the squeeze (nothing grips the box)."""
    row = lambda q: np.c_[np.tile([0, 0, 0, 1, 0, 0, 0.0], (2, 1)), q, q]  # noqa: E731
    return io.GraspSet(hand="parallel_jaw", joint_names=("left_slide", "right_slide"),
                       obj_path="box:0.02,0.02,0.02", obj_scale=1.0,
                       obj_pose=np.tile([0, 0, 0.07, 1, 0, 0, 0.0], (2, 1)),
                       pregrasp_qpos=row(np.full(2, 0.035)), grasp_qpos=row(np.full(2, 0.02)),
                       squeeze_qpos=row(np.array([0.01, 0.035])))


@pytest.mark.slow
def test_render_rollout_strip_and_video(tmp_path):
    from jaxgrasp.validate import validate_grasps
    from jaxgrasp.viz import render_rollout

    gs = _jaw_rollouts()
    held = validate_grasps(gs).extras["valid/success"]
    assert held.tolist() == [True, False]
    path, gif = str(tmp_path / "r.png"), str(tmp_path / "r.gif")
    try:
        r = render_rollout(gs, 0, path, size=48, direction="+z")
    except Exception as e:
        if "gl" in str(e).lower():
            pytest.skip(f"no offscreen OpenGL here ({e})")
        raise
    img = _read_png(path)
    assert img.shape[:2] == (48 + 2 * 4, 6 * 48 + 7 * 4) and img.std() > 1.0
    assert r["direction"] == "+z" and r["displacement"] < 0.05  # it held
    np.testing.assert_allclose(r["times"], [0.0, 0.4, 0.8, 1.28, 1.8, 2.8], atol=1e-9)
    # The open squeeze loses the box; by default the strip shows the direction it left in.
    r = render_rollout(gs, 1, path, size=48)
    assert r["displacement"] > 0.05
    PIL = pytest.importorskip("PIL.Image")
    render_rollout(gs, 1, path, size=32, video=gif, direction=r["direction"])
    with PIL.open(gif) as v:  # Pillow merges repeated frames into longer ones
        ms = 0
        for f in range(v.n_frames):
            v.seek(f)
            ms += v.info["duration"]
    assert 2 <= v.n_frames <= 71 and ms == 71 * 40  # the reset + 20 closing + 50 test records
    # .mp4 goes through imageio + imageio-ffmpeg, optional: written, or a clear error.
    mp4 = str(tmp_path / "r.mp4")
    try:
        with warnings.catch_warnings():  # imageio-ffmpeg forks ffmpeg; JAX warns on fork
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            render_rollout(gs, 1, path, size=32, video=mp4)
        assert os.path.getsize(mp4) > 0
    except (ImportError, RuntimeError) as e:
        assert "imageio" in str(e) and not os.path.exists(mp4)
    for kw, msg in ((dict(index=2), r"integer in \[0, 2\)"), (dict(index=True), "integer"),
                    (dict(direction="up"), "direction must be one of"),
                    (dict(view="top"), "view must be one of"),
                    (dict(video=str(tmp_path / "noext")), "extension"),
                    (dict(video=gif, fps=0), "fps must be a positive")):
        with pytest.raises(ValueError, match=msg):
            render_rollout(gs, **{"index": 0, "path": path, "size": 32, **kw})


def test_show_options_need_a_rollout(tmp_path, capsys):
    from jaxgrasp.cli import main

    path = str(tmp_path / "g.npz")
    io.save_grasps(path, _jaw_rollouts())
    with pytest.raises(SystemExit, match="need --rollout"):
        main(["show", path, "--video", str(tmp_path / "v.gif")])
    with pytest.raises(SystemExit, match=r"integer in \[0, 2\)"):
        main(["show", path, "--rollout", "5"])


COLLISION_ONLY = """
<mujoco>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.03 0.03 0.01" group="3"/>
      <body name="finger" pos="0 0 0.01">
        <joint name="j" axis="1 0 0" range="0 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" group="3"/>
      </body>
    </body>
  </worldbody>
  <actuator><position joint="j" kp="1" ctrlrange="0 1.5"/></actuator>
</mujoco>
"""


def test_links_without_visual_geoms_are_drawn_by_their_collision_geoms(tmp_path):
    from jaxgrasp.validate import build_scene
    from jaxgrasp.viz import _scene_option

    path = tmp_path / "collision_only.xml"
    path.write_text(COLLISION_ONLY)
    assert list(_scene_option(build_scene(str(path), "sphere:0.02")).geomgroup) == \
        [1, 1, 1, 1, 0, 0]
    # Hands with visual geoms on every link keep MuJoCo's default groups.
    for hand in ("parallel_jaw", "menagerie:wonik_allegro/right_hand"):
        if hand.startswith("menagerie") and not os.environ.get("MENAGERIE_ROOT"):
            continue
        opt = _scene_option(build_scene(hand, "sphere:0.02"))
        assert list(opt.geomgroup) == [1, 1, 1, 0, 0, 0], hand
