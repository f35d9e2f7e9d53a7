"""``report.md`` for ``cpgjax paper``: every figure, a results table, the paper beside us."""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

from cpgjax.experiments.paper import EXPERIMENTS, PAPER
from cpgjax.io import atomic_write_text


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else float("nan")


def _fmt(xs, f="{:.2f}"):
    return ", ".join(f.format(x) if x is not None else "-" for x in xs)


def _run_rows(label: str, res: dict) -> str:
    acc = res["accepted_updates"]
    line = (
        f"| {label} | {len(res['seeds'])} | {_fmt(acc, '{}')} | "
        f"{res['distance_before'][0]:.2f} | {_fmt(res['distance_after'])} | "
    )
    sa, sb = res.get("spine_angle_after") or [], res.get("spine_angle_before") or []
    line += (
        f"{_fmt(sb[:1], '{:.3f}')} -> {_fmt(sa, '{:.3f}')} |" if sa and sa[0] is not None else "- |"
    )
    return line + f" {res['wall_s']:.0f} |"


def write_report(out: Path, summary: dict) -> Path:
    import jax
    import mujoco

    s = summary.get("_settings", {})
    lines = [
        "# cpgjax: the experiments of Li, Lowe & Ziemke (2014), section 3",
        "",
        f"Backend `{s.get('backend')}`, {s.get('trials')} trials budget per run, episodes of "
        f"{s.get('seconds') or 10} s. Machine: {platform.machine()}, "
        f"JAX devices {[d.platform for d in jax.devices()]}, JAX {jax.__version__}, "
        f"MuJoCo {mujoco.__version__}. Total wall time "
        f"{sum(v['wall_s'] for k, v in summary.items() if not k.startswith('_')):.0f} s "
        "(the paper: 6-7 hours of Webots per experiment).",
        "",
        "| experiment | seeds | accepted updates | distance before (m) | distance after (m) | "
        "spine angle (rad) | wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = []
    if "reshaping" in summary:
        rows.append(_run_rows("reshaping, x0 = 1.05", summary["reshaping"]["result"]["results"]))
    if "posture" in summary:
        for x0, p in summary["posture"]["result"]["parts"].items():
            rows.append(_run_rows(f"posture, x0 = {x0}", p["results"]))
    if "gallop" in summary:
        for k, p in summary["gallop"]["result"].items():
            rows.append(_run_rows(f"gallop, {k}", p["results"]))
    lines += rows + [""]

    for name in EXPERIMENTS:
        if name not in summary:
            continue
        r = summary[name]["result"]
        lines += [f"## {name}", "", f"**Paper:** {PAPER[name]}", ""]
        lines += _section(name, r)
        lines.append("")
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def _section(name: str, r: dict) -> list[str]:
    if name == "reshaping":
        res = r["results"]
        return [
            f"**Ours:** {len(res['seeds'])} runs; accepted updates "
            f"{_fmt(res['accepted_updates'], '{}')}; "
            f"distance {res['distance_before'][0]:.2f} m before -> {_fmt(res['distance_after'])} m "
            f"after; mean spine angle after {_fmt(res['spine_angle_after'], '{:.3f}')} rad "
            "(target 1.05).",
            "",
            "![returns](reshaping/returns.png)",
            "![limit cycles](reshaping/limit_cycles.png)",
            "![snapshots](reshaping/snapshots.png)",
        ]
    if name == "posture":
        shift = r["centre_shift_1.03_minus_1.08"]
        rows = ["| joint | centre shift x0=1.03 minus x0=1.08 (DMP units) |", "|---|---|"]
        rows += [f"| {k} | {v:+.3f} |" for k, v in shift.items()]
        angles = {
            x0: _fmt(p["results"]["spine_angle_after"], "{:.3f}") for x0, p in r["parts"].items()
        }
        return [
            "**Ours:** mean spine angles after learning: "
            + "; ".join(f"x0 = {k}: {v}" for k, v in angles.items())
            + ". Limit-cycle centres (mean of y over the last 2 s):",
            "",
            *rows,
            "",
            "![posture limit cycles](posture_limit_cycles.png)",
        ]
    if name == "transfer":
        v = r["variants"]
        n = len(r["sets"])
        rows = ["| variant | still crawl | distances (m) |", "|---|---|---|"]
        rows += [f"| {k} | {x['n_crawl']} of {n} | {_fmt(x['distance'])} |" for k, x in v.items()]
        return [
            f"**Ours:** perturbed simulator: {r['perturbation']}. 'Still crawls' = forward "
            "> 0.1 m and spine angle within 0.25 rad of the run's x0. Distances in the training "
            f"simulator: {_fmt(r['training_simulator_distance'])} m.",
            "",
            *rows,
        ]
    if name == "gallop":
        out = []
        for k, p in r.items():
            res = p["results"]
            ss = p["stance_swing_after"]
            rear = [
                f"{g['foot_rl']['stance_s']:.2f}/{g['foot_rl']['swing_s']:.2f}" for g in ss if g
            ]
            b = p["stance_swing_before"]
            out.append(
                f"- **{k}**: accepted {_fmt(res['accepted_updates'], '{}')}; distance "
                f"{res['distance_before'][0]:.2f} -> {_fmt(res['distance_after'])} m in the "
                f"episode; rear-left stance/swing (s) before "
                f"{b['foot_rl']['stance_s']:.2f}/{b['foot_rl']['swing_s']:.2f}, after "
                f"{', '.join(rear)}"
                if b
                else f"- **{k}**: accepted {_fmt(res['accepted_updates'], '{}')}"
            )
        return [
            "**Ours:**",
            *out,
            "",
            "![gallop returns](gallop_returns.png)",
            "![eNAC limit cycles](gallop_enac/limit_cycles.png)",
            "![PoWER limit cycles](gallop_power/limit_cycles.png)",
            "![PoWER snapshots](gallop_power/snapshots.png)",
        ]
    if name == "lr_sweep":
        rows = [
            "| feature | alpha | runs | failure rate | mean accepted | mean final return |",
            "|---|---|---|---|---|---|",
        ]
        for feat, t in r.items():
            for srow in t["summary"]:
                rows.append(
                    f"| {feat} | {srow['lr']:g} | {srow['runs']} | "
                    f"{100 * srow['failure_rate']:.0f} % | {srow['mean_accepted']:.1f} | "
                    f"{srow['mean_final_return']:.3f} |"
                )
        return ["**Ours:** failure = fewer than 20 accepted updates.", "", *rows]
    return []
