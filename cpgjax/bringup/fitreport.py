"""The report of ``cpgjax robot fit``: ``fit.json`` (settings, the search's history, the fitted
values per joint, the verification episode), ``fit.md`` (the same as tables) and ``fit.png``
(the search's objective per generation; the fitted gait's forward progress, torso height and
tilt over the spec's episode; one leg's joint targets over two cycles)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from cpgjax.bringup.fit import FitResult, FitSettings, roles_of
from cpgjax.experiments.plots import pyplot, save_png
from cpgjax.io import atomic_write_text, dumps_json


def fit_summary_line(res: FitResult) -> str:
    """One line on what the fitted unlearned gait does (the comment written in robot.toml)."""
    b = res.baseline
    rb = res.robust
    frictions = rb.get("frictions") or [1.0]
    at = (
        f" at floor friction x {', '.join(f'{f:g}' for f in frictions)}"
        if frictions != [1.0]
        else ""
    )
    robust = (
        f"; {rb['episodes'] - rb['fell']}/{rb['episodes']} episodes with random weights "
        f"(sigma {rb['sigma']:g}){at} stand"
        if rb["episodes"]
        else ""
    )
    return (
        f"{time.strftime('%Y-%m-%d')}: unlearned {res.robot.gait.name} over "
        f"{b.seconds:g} s: {b.distance_m:+.2f} m forward, {b.lateral_m:.2f} m sideways, max "
        f"tilt {b.max_tilt_rad:.2f} rad, {'fell' if b.fell else 'no fall'}{robust} (CMA-ES, "
        f"{res.episodes} episodes, {res.wall_s:.0f} s)"
    )


def report_dict(res: FitResult, settings: FitSettings, spec_path: Path | None) -> dict:
    robot = res.robot
    return {
        "robot": robot.name,
        "spec": None if spec_path is None else str(spec_path),
        "ok": res.ok,
        "reason": res.reason,
        "settings": dataclasses.asdict(settings),
        "stand_search": res.stand_search,
        "settled": {k: v for k, v in res.settled.items() if k not in ("qpos", "act")},
        "start_written": res.start is not None,
        "roles": [
            {
                "name": r.name,
                "joints": [robot.joint_names[j] for j in r.joints],
                "mirror": list(r.mirror),
            }
            for r in roles_of(robot)
        ],
        "joints": [
            {
                "joint": name,
                "offset": float(res.values.offset[j]),
                "scale": float(res.values.scale[j]),
                "phase": float(res.values.phase[j]),
            }
            for j, name in enumerate(robot.joint_names)
        ],
        "history": [g._asdict() for g in res.history],
        "chosen_candidate": res.best,
        "baseline": res.baseline.summary(),
        "robust": res.robust,
        "episodes": res.episodes,
        "physics_steps": res.physics_steps,
        "wall_s": res.wall_s,
        "summary": fit_summary_line(res),
    }


def _markdown(doc: dict) -> str:
    b = doc["baseline"]
    lines = [
        f"# robot fit: {doc['robot']}",
        "",
        doc["summary"],
        "",
        "| joint | offset (rad) | scale (rad) | phase (rad) |",
        "|---|---:|---:|---:|",
    ]
    for j in doc["joints"]:
        lines.append(
            f"| {j['joint']} | {j['offset']:+.3f} | {j['scale']:+.3f} | {j['phase']:+.2f} |"
        )
    lines += [
        "",
        "| figure of the unlearned gait | value |",
        "|---|---:|",
        f"| episode (s) | {b['baseline_seconds']:g} |",
        f"| forward distance (m) | {b['baseline_distance_m']:+.3f} |",
        f"| lateral drift (m) | {b['baseline_lateral_m']:.3f} |",
        f"| lowest torso height (m) | {b['baseline_min_torso_height_m']:.3f} |",
        f"| max tilt (rad) | {b['baseline_max_tilt_rad']:.3f} |",
        f"| fell | {b['baseline_fell']} |",
        f"| settled from the keyframe: sink (m) | {doc['settled']['sink_m']:.4f} |",
        f"| [start] written (keyframe not at rest) | {doc['start_written']} |",
        f"| keyframe posture refitted to stand | {doc['stand_search']} |",
        f"| search: episodes / physics steps / wall (s) | {doc['episodes']} / "
        f"{doc['physics_steps']:,} / {doc['wall_s']:.1f} |",
        "",
    ]
    return "\n".join(lines)


def _figure(res: FitResult, path: Path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    for stage, color in (("stand", "tab:gray"), ("gait", "tab:blue")):
        gens = [g for g in res.history if g.stage == stage]
        if not gens:
            continue
        x = np.arange(len(gens)) + (
            0 if stage == "stand" else sum(g.stage == "stand" for g in res.history)
        )
        ax.plot(x, [g.best for g in gens], color=color, label=f"{stage}: best")
        ax.plot(x, [g.mean for g in gens], color=color, ls="--", alpha=0.6, label=f"{stage}: mean")
    ax.set_xlabel("CMA-ES generation")
    ax.set_ylabel("objective")
    ax.set_title("search")
    ax.legend(fontsize=8)
    b = res.baseline
    robot = res.robot
    fwd = np.asarray(robot.forward_axis, float)
    ax = axes[1]
    prog = (b.qpos[:, :3] - b.qpos[0, :3]) @ fwd
    ax.plot(b.time, prog, label="forward (m)")
    ax.plot(b.time, b.torso_height, label="torso height (m)")
    ax.plot(b.time, b.tilt, label="tilt (rad)", alpha=0.7)
    ax.set_xlabel("time (s)")
    ax.set_title(f"unlearned {robot.gait.name}: {b.distance_m:+.2f} m in {b.seconds:g} s")
    ax.legend(fontsize=8)
    ax = axes[2]
    cell0 = [j for j, c in enumerate(robot.joint_cell) if c == 0]
    period = 1.0 / robot.ascending_freq
    n = int(round(2 * period / robot.control_dt))
    t = b.time[1:][-n:]
    for j in cell0:
        ax.plot(t, b.targets[-n:, j], label=robot.joint_names[j])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint target (rad)")
    ax.set_title("cell 1's joints, last two cycles")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


def write_fit_report(
    res: FitResult, settings: FitSettings, out_dir: str | Path, spec_path: Path | None = None
) -> dict:
    """Write fit.json, fit.md and fit.png into ``out_dir``; return the report dict."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = report_dict(res, settings, spec_path)
    doc["figure"] = str(_figure(res, out / "fit.png"))
    atomic_write_text(out / "fit.json", dumps_json(doc))
    atomic_write_text(out / "fit.md", _markdown(doc))
    doc["report_dir"] = str(out)
    return doc
