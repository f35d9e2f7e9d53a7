"""Offscreen pictures of a robot: single frames, filmstrips and MP4 videos.

Uses ``mujoco.Renderer`` (OSMesa on a headless CPU machine, see :mod:`cpgjax`). States are
replayed from recorded ``qpos`` trajectories, so rendering never re-simulates. The robot's
MJCF should have a camera named ``track`` (a tracking camera on the torso); without one the
free camera looks at the torso.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from cpgjax.io import atomic_path


class RenderUnavailable(RuntimeError):
    """Offscreen rendering cannot start on this machine."""


def _renderer(model, height: int, width: int):
    import mujoco

    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # GL back-ends raise many types
        raise RenderUnavailable(
            f"offscreen rendering failed ({type(exc).__name__}: {exc}); install libosmesa6 "
            "(apt-get install libosmesa6) and set MUJOCO_GL=osmesa, or MUJOCO_GL=egl on a GPU"
        ) from None


def _camera(model, robot):
    import mujoco

    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
    if cam_id >= 0:
        return cam_id
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = robot.torso_body_id
    cam.distance = 1.2
    cam.elevation = -15
    cam.azimuth = 120
    return cam


def frames(robot, qpos: np.ndarray, *, every: int = 1, height=360, width=480) -> np.ndarray:
    """Render ``qpos[::every]`` (T, nq) into frames (n, height, width, 3) uint8."""
    import mujoco

    model = robot.model
    data = mujoco.MjData(model)
    renderer = _renderer(model, height, width)
    cam = _camera(model, robot)
    out = []
    try:
        for q in np.asarray(qpos)[::every]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            out.append(renderer.render().copy())
    finally:
        renderer.close()
    return np.stack(out)


def snapshot(robot, qpos: np.ndarray, path: str | Path, *, height=480, width=640) -> Path:
    """One PNG of the robot in state ``qpos`` (nq,)."""
    import imageio.v3 as iio

    img = frames(robot, np.asarray(qpos)[None], height=height, width=width)[0]
    path = Path(path)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, img, extension=".png")
    return path


def filmstrip(
    robot, rows: dict[str, np.ndarray], path: str | Path, *, n_frames=6, seconds=2.0
) -> Path:
    """A grid of frames, one row per labelled qpos trajectory (T, nq) at the control rate,
    evenly spaced over the last ``seconds`` of each trajectory."""
    from cpgjax.experiments import plots

    plt = plots._plt()
    steps = max(1, int(round(seconds / robot.control_dt)))
    fig, axes = plt.subplots(
        len(rows), n_frames, figsize=(2.4 * n_frames, 2.0 * len(rows)), dpi=110, squeeze=False
    )
    for r, (label, qpos) in enumerate(rows.items()):
        qpos = np.asarray(qpos)
        idx = np.linspace(max(0, len(qpos) - steps), len(qpos) - 1, n_frames).astype(int)
        imgs = frames(robot, qpos[idx], height=240, width=320)
        for c, (i, img) in enumerate(zip(idx, imgs, strict=True)):
            ax = axes[r][c]
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{label}, t={i * robot.control_dt:.2f}s", fontsize=7)
    fig.tight_layout()
    return plots._save(fig, path)


def video(robot, qpos: np.ndarray, path: str | Path, *, fps: int = 30, height=360, width=480):
    """MP4 of a qpos trajectory (T, nq) recorded at the control rate, in real time."""
    import imageio.v2 as imageio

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
