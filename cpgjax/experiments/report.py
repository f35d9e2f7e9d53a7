"""Reports: ``report.md`` and ``report.html`` for ``cpgjax paper`` (every figure, a results
table, the paper beside us) and ``report.html`` for one ``cpgjax train`` run.

The HTML pages refer to the figures and videos by paths relative to the page, so a run
directory can be moved or served as it is; open ``report.html`` in any browser.
"""

from __future__ import annotations

import html
import platform
import re
from pathlib import Path

import numpy as np

from cpgjax.experiments.claims import EXPERIMENTS, PAPER
from cpgjax.experiments.stats import format_ci
from cpgjax.io import atomic_write_text


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else float("nan")


def _fmt(xs, f="{:.2f}"):
    return ", ".join(f.format(x) if x is not None else "-" for x in xs)


def _real_robot_rows(r: dict, n: int) -> list[str]:
    """The transfer test under perturbations closer to a real robot (each alone, then all)."""
    v = r.get("real_robot_variants")
    if not v:
        return []
    rows = [
        "",
        "Perturbations closer to a real robot, each applied to the training simulator alone, "
        "then together (servo gain = position-servo stiffness; delay at the 10 ms control rate):",
        "",
        "| perturbation | still crawl | distances (m) |",
        "|---|---|---|",
    ]
    rows += [f"| {k} | {x['n_crawl']} of {n} | {_fmt(x['distance'])} |" for k, x in v.items()]
    return rows


def _run_rows(label: str, res: dict) -> str:
    acc = res["accepted_updates"]
    line = (
        f"| {label} | {len(res['seeds'])} | {_fmt(acc, '{}')} | "
        f"{res['distance_before'][0]:.2f} | {_fmt(res['distance_after'])} | "
        f"{format_ci(res['distance_after'])} | "
    )
    sa, sb = res.get("spine_angle_after") or [], res.get("spine_angle_before") or []
    line += (
        f"{_fmt(sb[:1], '{:.3f}')} -> {_fmt(sa, '{:.3f}')} |" if sa and sa[0] is not None else "- |"
    )
    return line + f" {res['wall_s']:.0f} |"


def total_wall_s(summary: dict) -> float:
    """The paper run's wall time: the command's own (``_wall_s``: from the process's start,
    start-up and calibration included), else every experiment's own time plus its shared
    batches' (which may have overlapped)."""
    if summary.get("_wall_s") is not None:
        return float(summary["_wall_s"])
    own = sum(v["wall_s"] for k, v in summary.items() if not k.startswith("_"))
    return own + sum(b["wall_s"] for b in summary.get("_batches") or [])


def _batch_lines(batches: list[dict]) -> list[str]:
    """What trained together: one line per batch (the table's wall column is its batch's)."""
    if not batches:
        return []
    lines = [
        "Every run of one robot and learner trained in one batch; a row's wall time is its "
        "batch's training time:",
        "",
    ]
    for b in batches:
        lines.append(
            f"- {b['task']}, {b['learner']} ({b['backend']}): {b['runs']} runs, "
            f"{b['rollouts_per_trial']} rollouts per trial, {b['trials_run']} trials in "
            f"{b['train_wall_s']:.0f} s; parts: {', '.join(b['jobs'])}"
        )
        for p in b.get("placement") or []:
            measured = "" if p["measured_s"] is None else f", measured {p['measured_s']:.0f} s"
            if p.get("warp_reruns"):
                measured += f", run again {p['warp_reruns']}x after a MuJoCo Warp overflow"
            lines.append(
                f"  - runs {p['runs'][0]}-{p['runs'][1] - 1} on {p['device']} "
                f"({p['physics']}): predicted {p['predicted_s']:.0f} s{measured}"
            )
    return [*lines, ""]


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
        f"MuJoCo {mujoco.__version__}. Total wall time {total_wall_s(summary):.0f} s "
        "(the paper: 6-7 hours of Webots per experiment).",
        "",
        *_batch_lines(summary.get("_batches") or []),
        "| experiment | seeds | accepted updates | distance before (m) | distance after (m) | "
        "distance after: mean [95 % CI] (m) | spine angle (rad) | wall (s) |",
        "|---|---|---|---|---|---|---|---|",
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
    atomic_write_text(
        out / "report.html",
        _page("cpgjax: Li, Lowe & Ziemke (2014), section 3", _md_html(lines, out)),
    )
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
            *_real_robot_rows(r, n),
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
            "Stance and swing are measured per foot from its contact with the floor: a foot is "
            "in stance while the lowest point of its sphere is within 5 mm of the floor, read "
            "at every 16 ms control step over the episode's last seconds; the durations are the "
            "means of the complete stance and swing phases there (incomplete first and last "
            "phases dropped). Rear-right durations are in summary.json.",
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


# --- HTML ------------------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em;
       color: #222; line-height: 1.45; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: right; }
th { background: #eef1f5; }
td:first-child, th:first-child { text-align: left; }
figure { margin: 1.2em 0; }
figure img, video { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.9em; }
code { background: #f3f3f3; padding: 0 0.2em; }
.note { color: #a33; }
"""


def _page(title: str, body: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"{body}\n</body>\n</html>\n"
    )


def _figure(src: str, caption: str) -> str:
    return (
        f'<figure><img src="{html.escape(src)}" alt="{html.escape(caption)}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _video(src: str, caption: str) -> str:
    return (
        f'<figure><video controls loop muted playsinline preload="metadata">'
        f'<source src="{html.escape(src)}" type="video/mp4"></video>'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _inline(text: str) -> str:
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def _md_html(lines: list[str], out: Path) -> str:
    """The small markdown subset of :func:`write_report` (headings, paragraphs, bullet lists,
    tables, images) as HTML; after a run's snapshots its video, where the run has one."""
    parts: list[str] = []
    table: list[list[str]] = []
    items: list[str] = []

    def flush():
        if table:
            parts.append(_table(table[0], table[1:]))
            table.clear()
        if items:
            parts.append("<ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>")
            items.clear()

    for line in lines:
        img = re.fullmatch(r"!\[(.*)\]\((.+)\)", line.strip())
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r"-+", c) for c in cells):
                table.append(cells)
            continue
        if line.startswith("- "):
            items.append(_inline(line[2:]))
            continue
        flush()
        if not line.strip():
            continue
        if line.startswith("## "):
            parts.append(f"<h2>{_inline(line[3:])}</h2>")
        elif line.startswith("# "):
            parts.append(f"<h1>{_inline(line[2:])}</h1>")
        elif img:
            alt, src = img.groups()
            parts.append(_figure(src, alt))
            folder = Path(src).parent
            if Path(src).name == "snapshots.png" and (out / folder / "video.mp4").is_file():
                parts.append(_video((folder / "video.mp4").as_posix(), f"{alt}: video"))
        else:
            parts.append(f"<p>{_inline(line)}</p>")
    flush()
    return "\n".join(parts)


_CAPTIONS = {
    "returns": "Mean return of each trial's rollouts, per seed and over seeds; dashed: the "
    "return of the initial parameters without exploration noise",
    "progress": "Forward position of the torso, before and after learning",
    "limit_cycles": "Limit cycles (y against dy/dt) of the learned joints, before and after",
    "snapshots": "Before and after learning, seen by one fixed camera: poses over the whole "
    "episode, distance marks on the floor",
}


def contrast_text(rgba) -> str:
    """``"black"`` or ``"white"``: the text colour that reads better on a cell of colour
    ``rgba`` (sRGB in 0..1): white where the cell's relative luminance (WCAG 2) is below
    0.179, the luminance at which both give the same contrast ratio."""
    c = np.asarray(rgba, float)[:3]
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return "white" if float(linear @ (0.2126, 0.7152, 0.0722)) < 0.179 else "black"


def timing_line(results: dict) -> str:
    """How long training took and its physics steps/s (as defined in
    :mod:`cpgjax.experiments.runs`), in one sentence."""
    rate = results.get("steps_per_s")
    if "trials_wall_s" not in results:  # a results.json from before that definition
        return f"{results['physics_steps']:,} physics steps in {results['wall_s']:.1f} s"
    if rate is None:
        return f"trained {results['wall_s']:.1f} s; no trial ran (resumed after the last one)"
    return (
        f"trained {results['wall_s']:.1f} s: {results['trials_physics_steps']:,} physics steps "
        f"in {results['trials_wall_s']:.1f} s of trials ({rate / 1e3:.0f}k steps/s)"
    )


def write_run_html(out: Path, results: dict) -> Path:
    """``report.html`` of one training run: settings, the per-seed table, figures, video."""
    out = Path(out)
    has_spine = any(a is not None for a in results.get("spine_angle_after") or [])
    header = ["seed", "accepted updates", "trials", "return before", "return after"]
    header += ["distance before (m)", "distance after (m)"]
    has_fell = "fell_after" in results
    header += ["fell before", "fell after"] if has_fell else []
    header += ["spine angle before (rad)", "spine angle after (rad)"] if has_spine else []
    freq = results.get("frequency") or {}
    learned_freq = bool(freq.get("learned"))
    header += ["omega1 learned (Hz)", "omega2 learned (Hz)"] if learned_freq else []
    rows = []
    for i, seed in enumerate(results["seeds"]):
        row = [
            str(seed),
            str(results["accepted_updates"][i]),
            str(len(results["returns"][i])),
            f"{results['return_before']:.3f}",
            f"{results['return_after'][i]:.3f}",
            f"{results['distance_before'][i]:.2f}",
            f"{results['distance_after'][i]:.2f}",
        ]
        if has_fell:
            row += ["yes" if results[k][i] else "no" for k in ("fell_before", "fell_after")]
        if has_spine:
            sb, sa = results["spine_angle_before"][i], results["spine_angle_after"][i]
            row += [_fmt([sb], "{:.3f}"), _fmt([sa], "{:.3f}")]
        if learned_freq:
            row += [f"{freq['ascending_hz'][i]:.3f}", f"{freq['descending_hz'][i]:.3f}"]
        rows.append(row)
    learner = {"enac": "eNAC", "power": "PoWER"}.get(results["learner"], results["learner"])
    title = f"{results['robot']}: {learner} under Cacla"
    figs = results.get("figures") or {}
    body = [
        f"<h1>{html.escape(title)}</h1>",
        "<p>"
        + html.escape(
            f"Task {results['task']}, {len(results['seeds'])} seed(s), {results['n_params']} "
            f"learned parameters, episodes of {results['episode_seconds']:g} s, "
            f"{results['trials_run']} trials. Trained on the {results['backend']} backend, "
            f"evaluated on {results.get('evaluated_on', 'native')} MuJoCo; "
            f"{timing_line(results)} on {platform.machine()}."
        )
        + "</p>",
        _table(header, rows),
        "<p>Return before: the initial parameters without exploration noise; return after: "
        "each seed's learned parameters, likewise. Distances are the torso's forward "
        "displacement over one episode."
        + (f" Fell: {html.escape(results['fall_rule'])}." if has_fell else "")
        + "</p>",
    ]
    for w in results.get("warnings") or []:
        body.append(f'<p class="note">Warning: {html.escape(w)}</p>')
    if learned_freq:
        gait = freq["gait_hz"]
        body.append(
            "<p>"
            + html.escape(
                f"CPG frequencies learned with the weights: omega1 (ascending) and omega2 "
                f"(descending) started at the gait's {gait[0]:g} / {gait[1]:g} Hz and were "
                f"bounded to {freq['range_hz'][0][0]:g}-{freq['range_hz'][0][1]:g} / "
                f"{freq['range_hz'][1][0]:g}-{freq['range_hz'][1][1]:g} Hz."
            )
            + "</p>"
        )
    for key in ("returns", "progress", "limit_cycles", "snapshots"):
        if key in figs and (out / figs[key]).is_file():
            body.append(_figure(figs[key], _CAPTIONS[key]))
    if "video" in figs and (out / figs["video"]).is_file():
        best = int(np.argmax(results["distance_after"]))
        body.append(_video(figs["video"], f"The learned gait of seed {results['seeds'][best]}"))
    if "render_error" in figs:
        body.append(f'<p class="note">No pictures: {html.escape(figs["render_error"])}</p>')
    path = out / "report.html"
    atomic_write_text(path, _page(title, "\n".join(body)))
    return path
