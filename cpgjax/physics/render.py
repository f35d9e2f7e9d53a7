"""Offscreen pictures of a robot: single frames, chronophotographs and MP4 videos.

Uses ``mujoco.Renderer`` (OSMesa on a headless CPU machine, see :mod:`cpgjax`). States are
replayed from recorded ``qpos`` trajectories, so rendering never re-simulates. The robot's
MJCF should have a camera named ``track`` (a tracking camera on the torso); without one the
free camera looks at the torso. The labelled filmstrip figure built from :func:`strobe` is
:func:`cpgjax.experiments.plots.filmstrip` (figures belong to the experiments layer).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import mujoco
import numpy as np

from cpgjax import progress
from cpgjax.io import atomic_path


class RenderUnavailable(RuntimeError):
    """Offscreen rendering cannot start on this machine."""


def fit_framebuffer(model, height: int, width: int) -> None:
    """Grow ``model``'s offscreen framebuffer (MJCF ``<visual><global offwidth offheight>``,
    640 x 480 unless a model sets it) to hold a ``width`` x ``height`` image. It only sizes
    the renderer's buffer, so any model renders pictures of any size."""
    g = model.vis.global_
    g.offwidth = max(int(g.offwidth), int(width))
    g.offheight = max(int(g.offheight), int(height))


def _gl_hint() -> str:
    """How to get an offscreen GL context for the MUJOCO_GL in effect."""
    import ctypes.util

    gl = os.environ.get("MUJOCO_GL") or "glfw"
    if gl == "osmesa" and not ctypes.util.find_library("OSMesa"):
        return "libOSMesa is missing: apt-get install libosmesa6 (or MUJOCO_GL=egl on a GPU)"
    if gl == "egl" and not ctypes.util.find_library("EGL"):
        return "libEGL is missing: apt-get install libegl1 (or MUJOCO_GL=osmesa on a CPU)"
    if gl == "disabled":
        return "MUJOCO_GL=disabled turns rendering off: unset it, or set osmesa (CPU) / egl (GPU)"
    return f"MUJOCO_GL={gl}: on a machine without a display use MUJOCO_GL=osmesa or egl"


def _renderer(model, height: int, width: int):
    fit_framebuffer(model, height, width)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # GL back-ends raise many types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RenderUnavailable(
            f"offscreen rendering failed ({type(exc).__name__}: {first}); {_gl_hint()}"
        ) from None


def _robot_geoms(model, robot) -> np.ndarray:
    """Ids of the robot's geoms (the free-joint root's subtree)."""
    root = np.asarray(model.body_rootid)[np.asarray(model.geom_bodyid)]
    return np.flatnonzero(root == robot.torso_body_id)


def scene_option(model, robot) -> mujoco.MjvOption:
    """What to draw: MuJoCo's default geom groups (0-2) where a robot geom is drawn in them;
    else, as for models whose geoms are all collision geoms in a hidden group (3-5, often
    after their visual meshes are removed), every group that holds a visible geom."""
    opt = mujoco.MjvOption()
    mine = _robot_geoms(model, robot)
    shown = [g for g in mine if opt.geomgroup[model.geom_group[g]] and model.geom_rgba[g, 3] > 0]
    if not shown:
        groups = {int(model.geom_group[g]) for g in range(model.ngeom) if model.geom_rgba[g, 3] > 0}
        for k in groups:
            if 0 <= k < len(opt.geomgroup):
                opt.geomgroup[k] = 1
    return opt


def robot_reach(model, robot, qpos=None) -> float:
    """The robot's size (m): the largest distance of a point of its geoms from the torso at
    ``qpos`` (default the start state). ``model.stat.extent`` is the whole scene's, floor
    planes included, so a small robot on a large floor would be framed as a speck."""
    data = mujoco.MjData(model)
    data.qpos[:] = robot.qpos0 if qpos is None else qpos
    mujoco.mj_kinematics(model, data)
    mine = _robot_geoms(model, robot)
    if not len(mine):
        return float(model.stat.extent)
    centre = data.xpos[robot.torso_body_id]
    dist = np.linalg.norm(data.geom_xpos[mine] - centre, axis=1) + model.geom_rbound[mine]
    return float(max(dist.max(), 0.05))


def _check_drawn(scn, model, robot, what: str) -> None:
    """One warning line when the scene holds none of the robot's geoms."""
    mine = set(_robot_geoms(model, robot).tolist())
    drawn = any(
        scn.geoms[i].objtype == mujoco.mjtObj.mjOBJ_GEOM and scn.geoms[i].objid in mine
        for i in range(scn.ngeom)
    )
    if not drawn:
        progress.warn(
            f"{what}: none of robot {robot.name}'s geoms is drawn (all transparent or in no "
            "geom group); the picture shows the floor only"
        )


def _camera(model, robot):
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
    if cam_id >= 0:
        return cam_id
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = robot.torso_body_id
    cam.distance = 3.5 * robot_reach(model, robot)  # the robot fills about half the frame
    cam.elevation = -15
    cam.azimuth = 120
    return cam


def frames(robot, qpos: np.ndarray, *, every: int = 1, height=360, width=480) -> np.ndarray:
    """Render ``qpos[::every]`` (T, nq) into frames (n, height, width, 3) uint8."""
    model = robot.model
    data = mujoco.MjData(model)
    renderer = _renderer(model, height, width)
    cam = _camera(model, robot)
    opt = scene_option(model, robot)
    out = []
    rows = np.asarray(qpos)[::every]
    counter = progress.Counter("rendering frames", len(rows))
    try:
        for k, q in enumerate(rows):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam, scene_option=opt)
            if k == 0:
                _check_drawn(renderer.scene, model, robot, "rendering")
            out.append(renderer.render().copy())
            counter.tick()
    finally:
        renderer.close()
    return np.stack(out)


def snapshot(robot, qpos: np.ndarray, path: str | Path, *, height=480, width=640) -> Path:
    """One PNG of the robot in state ``qpos`` (nq,)."""
    import imageio.v3 as iio  # ~0.3 s to import; only needed to write a picture

    img = frames(robot, np.asarray(qpos)[None], height=height, width=width)[0]
    path = Path(path)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, img, extension=".png")
    return path


def _side_camera(model, fwd: np.ndarray, x_lo: float, x_hi: float, aspect: float, z: float):
    """A fixed free camera beside the track, forward pointing right, seeing x_lo..x_hi."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    elevation = -28.0
    cam.elevation = elevation
    cam.azimuth = float(np.degrees(np.arctan2(fwd[0], -fwd[1])))
    mid = 0.5 * (x_lo + x_hi)
    cam.lookat[:] = [fwd[0] * mid, fwd[1] * mid, z]
    half_fov_x = np.arctan(aspect * np.tan(np.radians(model.vis.global_.fovy) / 2))
    cam.distance = 0.5 * (x_hi - x_lo) / np.tan(half_fov_x) / np.cos(np.radians(elevation))
    return cam


def _mark_step(span: float) -> float:
    for step in (0.1, 0.25, 0.5, 1.0, 2.0, 5.0):
        if span / step <= 8:
            return step
    return 10.0


def _add_floor_marks(scn, fwd: np.ndarray, x0: float, x_lo: float, x_hi: float, step: float):
    """Stripes across the floor every ``step`` metres of forward distance from x0, labelled."""
    side = np.array([-fwd[1], fwd[0], 0.0])
    rot = np.column_stack([fwd, side, [0.0, 0.0, 1.0]]).reshape(-1)
    k0, k1 = int(np.ceil((x_lo - x0) / step)), int(np.floor((x_hi - x0) / step))
    for k in range(k0, k1 + 1):
        if scn.ngeom >= scn.maxgeom:
            break
        d = k * step
        pos = (x0 + d) * fwd + [0.0, 0.0, 0.0015]
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(
            g,
            mujoco.mjtGeom.mjGEOM_BOX,
            np.array([0.006 if k else 0.012, 0.45, 0.001]),
            pos,
            rot,
            np.array([0.05, 0.05, 0.05, 1.0] if k else [0.1, 0.5, 0.1, 1.0], np.float32),
        )
        g.label = f"{d:g} m"
        g.category = mujoco.mjtCatBit.mjCAT_DECOR
        scn.ngeom += 1


def strobe(robot, qpos_rows, *, n_poses=6, height=320, width=1280, span=None) -> np.ndarray:
    """One fixed-camera chronophotograph per trajectory (T, nq): ``n_poses`` poses evenly
    spaced over the whole episode, earlier ones translucent, over distance marks on the floor.
    All rows share one camera, so equal distances look equal. Returns (rows, h, w, 3) uint8
    and the (x_lo, x_hi) forward span seen."""
    model = robot.model
    fwd = np.asarray(robot.forward_axis, float)
    fwd = fwd / np.linalg.norm(fwd)
    x0 = float(np.asarray(robot.qpos0[:3]) @ fwd)
    xs = np.concatenate([np.asarray(q)[:, :3] @ fwd for q in qpos_rows])
    side = np.array([-fwd[1], fwd[0], 0.0])
    ys = np.concatenate([np.asarray(q)[:, :3] @ side for q in qpos_rows])
    reach = robot_reach(model, robot)  # the robot's size: keep it whole at both ends
    if span is None:
        # a robot that drifts sideways comes nearer the camera and looks larger: pad by that
        pad = 1.5 * reach + float(np.ptp(ys))
        span = (min(xs.min(), x0) - pad, max(xs.max(), x0) + pad)
    x_lo, x_hi = span
    if x_hi - x_lo < 4 * reach:  # short trips: keep the robot small enough to see it whole
        pad = 0.5 * (4 * reach - (x_hi - x_lo))
        x_lo, x_hi = x_lo - pad, x_hi + pad
    z = float(np.asarray(robot.qpos0)[2]) * 0.8
    cam = _side_camera(model, fwd, x_lo, x_hi, width / height, z)
    cam.lookat[:] += side * 0.5 * (ys.min() + ys.max())  # the middle of the path's width
    step = _mark_step(x_hi - x_lo)
    data = mujoco.MjData(model)
    renderer = _renderer(model, height, width)
    opt = scene_option(model, robot)
    pert = mujoco.MjvPerturb()
    out = []
    try:
        for qpos in qpos_rows:
            qpos = np.asarray(qpos)
            idx = np.linspace(0, len(qpos) - 1, n_poses).astype(int)
            scn = renderer.scene
            for n, i in enumerate(idx):
                data.qpos[:] = qpos[i]
                mujoco.mj_forward(model, data)
                if n == 0:
                    renderer.update_scene(data, camera=cam, scene_option=opt)
                    if not out:
                        _check_drawn(scn, model, robot, "snapshots")
                    first = 0
                else:
                    first = scn.ngeom
                    mujoco.mjv_addGeoms(model, data, opt, pert, mujoco.mjtCatBit.mjCAT_DYNAMIC, scn)
                alpha = 1.0 if n == len(idx) - 1 else 0.2 + 0.3 * n / max(1, len(idx) - 1)
                for g in range(first, scn.ngeom):
                    if scn.geoms[g].category == mujoco.mjtCatBit.mjCAT_DYNAMIC:
                        scn.geoms[g].rgba[3] = alpha
            _add_floor_marks(scn, fwd, x0, x_lo, x_hi, step)
            # The sun's shadow map covers the robot's last pose only: its edge would speckle.
            scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            out.append(renderer.render().copy())
            progress.note(f"rendering snapshots: row {len(out)}/{len(qpos_rows)}")
    finally:
        renderer.close()
    return np.stack(out), (x_lo, x_hi)


def video(robot, qpos: np.ndarray, path: str | Path, *, fps: int = 30, height=360, width=480):
    """MP4 of a qpos trajectory (T, nq) recorded at the control rate, in real time."""
    import imageio.v2 as imageio  # ~0.3 s to import; only needed to write a video

    every = max(1, int(round(1.0 / (fps * robot.control_dt))))
    imgs = frames(robot, qpos, every=every, height=height, width=width)
    fps_real = 1.0 / (every * robot.control_dt)
    path = Path(path)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        # imageio-ffmpeg forks an encoder process; JAX warns about fork() in a threaded process
        # but the child only execs ffmpeg.
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        writer = imageio.get_writer(
            tmp, format="FFMPEG", fps=fps_real, codec="libx264", quality=7, macro_block_size=8
        )
        try:
            for img in imgs:
                writer.append_data(img)
        finally:
            writer.close()
    return path
