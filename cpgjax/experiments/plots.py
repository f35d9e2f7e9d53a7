"""Figures of the paper's kind: reward curves (Figs. 6/12), limit cycles (Figs. 7/8/11) and
filmstrips of learned gaits.

The one matplotlib set-up of cpgjax: :func:`pyplot` selects the headless Agg backend and
returns ``matplotlib.pyplot``; :func:`save_png` writes a figure atomically and closes it,
:func:`png_bytes` renders one to PNG bytes. Every figure of cpgjax goes through them. The
plotting functions here write a PNG atomically and return its path.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cpgjax.io import atomic_path
from cpgjax.physics import render


def pyplot():
    """``matplotlib.pyplot`` on the headless Agg backend."""
    import matplotlib  # seconds to import; only figure writers need it

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` atomically, close it and return the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    pyplot().close(fig)
    return path


def png_bytes(fig) -> bytes:
    """``fig`` as PNG bytes (closed afterwards), for a caller that writes several files at once."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    pyplot().close(fig)
    return buf.getvalue()


def plot_returns(
    curves: dict[str, np.ndarray],
    path: str | Path,
    *,
    title: str = "learning curves",
    ylabel: str = "mean return of the trial's rollouts",
    baseline: float | None = None,
) -> Path:
    """Mean and min-max band over runs of trial-by-trial returns.

    ``curves`` maps a label (e.g. ``"eNAC"``) to an array (n_trials, n_runs); runs that
    stopped early may be padded with NaN. ``baseline``, if given, is the return of the
    unperturbed initial parameters (the results table's "return before"), drawn as a dashed
    line: the trial curves average noisy rollouts, so their first point lies near it, not on it.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for i, (label, arr) in enumerate(curves.items()):
        arr = np.asarray(arr, float)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.size == 0:
            continue
        n = arr.shape[1]
        trials = np.arange(1, arr.shape[0] + 1)
        color = f"C{i}"
        for r in range(n):
            ax.plot(
                trials,
                arr[:, r],
                color=color,
                alpha=0.3,
                lw=0.8,
                label=f"{label}, each seed" if r == 0 and n > 1 else None,
            )
        if n > 1:
            ax.fill_between(
                trials,
                np.nanmin(arr, axis=1),
                np.nanmax(arr, axis=1),
                color=color,
                alpha=0.15,
                lw=0,
                label=f"{label}, min-max over {n} seeds",
            )
        mean = np.nanmean(arr, axis=1)
        ax.plot(
            trials, mean, color=color, lw=2, label=f"{label}, mean of {n} seeds" if n > 1 else label
        )
    if baseline is not None and np.isfinite(baseline):
        ax.axhline(
            baseline,
            color="0.3",
            ls="--",
            lw=1.2,
            label=f"before learning, no exploration noise ({baseline:.3f})",
        )
    from matplotlib.ticker import MaxNLocator  # matplotlib is imported by pyplot() above

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


def plot_limit_cycles(
    before: dict,
    after: Sequence[dict],
    joint_names: Sequence[str],
    path: str | Path,
    *,
    after_labels: Sequence[str] | None = None,
    last_seconds_steps: int | None = None,
    title: str = "limit cycles before and after learning",
) -> Path:
    """DMP output y against dy/dt of each learned joint, before (blue) vs after learning.

    ``before`` and each entry of ``after`` hold ``y`` and ``y_dot`` arrays (T, J) of one
    rollout; ``joint_names`` label the J columns to draw. Only the last
    ``last_seconds_steps`` steps are drawn (the settled cycle).
    """
    plt = pyplot()
    n = len(joint_names)
    cols = min(n, 2)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.0 * rows), dpi=110, squeeze=False)
    k = last_seconds_steps
    labels = (
        list(after_labels) if after_labels else [f"after, run {i + 1}" for i in range(len(after))]
    )
    for j, name in enumerate(joint_names):
        ax = axes[j // cols][j % cols]
        yb, vb = np.asarray(before["y"])[-k:, j], np.asarray(before["y_dot"])[-k:, j]
        ax.plot(yb, vb, color="tab:blue", lw=2, label="before learning")
        for i, run in enumerate(after):
            ya, va = np.asarray(run["y"])[-k:, j], np.asarray(run["y_dot"])[-k:, j]
            style = ["-", "--", ":", "-."][i % 4]
            ax.plot(ya, va, ls=style, lw=1.4, color=f"C{(i + 3) % 10}", label=labels[i])
        ax.set_title(name)
        ax.set_xlabel("y (DMP output)")
        ax.set_ylabel("dy/dt (1/s)")
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7, loc="best")
    for j in range(n, rows * cols):
        axes[j // cols][j % cols].axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    return save_png(fig, path)


def plot_progress(
    times: np.ndarray, rows: dict[str, np.ndarray], path: str | Path, *, title: str
) -> Path:
    """Forward torso position against time, one line per labelled rollout."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.8), dpi=120)
    for i, (label, x) in enumerate(rows.items()):
        ax.plot(
            times,
            x,
            lw=2 if i == 0 else 1.4,
            color="tab:blue" if i == 0 else f"C{i + 2}",
            label=label,
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("forward position of the torso (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


def plot_bars(values: dict[str, float], path: str | Path, *, title: str, ylabel: str) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    ax.bar(list(values), list(values.values()), color="tab:orange")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save_png(fig, path)


def filmstrip(robot, rows: dict[str, np.ndarray], path: str | Path, *, n_frames=6) -> Path:
    """Before/after at a glance: one row per labelled qpos trajectory (T, nq) at the control
    rate, each a fixed-camera chronophotograph (:func:`cpgjax.physics.render.strobe`) of
    ``n_frames`` poses over the whole episode with distance marks on the floor; every row has
    the same camera."""
    plt = pyplot()
    fwd = np.asarray(robot.forward_axis, float)
    fwd = fwd / np.linalg.norm(fwd)
    x0 = float(np.asarray(robot.qpos0[:3]) @ fwd)
    imgs, _ = render.strobe(robot, list(rows.values()), n_poses=n_frames)
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 2.75 * len(rows)), dpi=110, squeeze=False)
    for ax, img, (label, qpos) in zip(axes[:, 0], imgs, rows.items(), strict=True):
        qpos = np.asarray(qpos)
        dist = float(qpos[-1, :3] @ fwd) - x0
        secs = (len(qpos) - 1) * robot.control_dt
        ax.imshow(img)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(
            f"{label}: {dist:+.2f} m in {secs:.1f} s ({n_frames} poses, the last one solid)",
            fontsize=9,
        )
    fig.tight_layout()
    return save_png(fig, path)
