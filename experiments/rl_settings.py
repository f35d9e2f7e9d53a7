"""PPO-CPG's settings, measured: run `cpgjax rl` once per setting and tabulate the results.

Each setting is one `cpgjax rl` command (native MuJoCo, 64 envs, no video, no checkpoints)
whose `--json` document is kept as docs/results/rl/settings/<name>.json, with the command, the
machine and the load averages before and after in runs.json; `--table` writes settings.md
from them. One run at a time: they share the machine's cores.

Run:  python experiments/rl_settings.py NAME -- ARGS...   (e.g. k4 -- --decision-steps 4)
      python experiments/rl_settings.py --table
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results" / "rl" / "settings"
BASE = ["rl", "gallop", "--envs", "64", "--backend", "native", "--no-video", "--no-checkpoints"]


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def run(name: str, args: list[str], scratch: Path) -> dict:
    """One setting: `cpgjax rl` with BASE + ``args``, its document kept under OUT."""
    from cpgjax.machine import machine_info

    OUT.mkdir(parents=True, exist_ok=True)
    argv = [*BASE, *args, "--out", str(scratch / name), "--json"]
    entry = {
        "name": name,
        "command": "cpgjax " + shlex.join([*BASE, *args]),
        "machine": machine_info(),
        "load_before": load(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "cpgjax", *argv], capture_output=True, text=True, check=False
    )
    entry.update(wall_s=time.perf_counter() - t0, load_after=load(), rc=proc.returncode)
    if proc.returncode != 0:
        raise SystemExit(f"{name}: cpgjax rl failed ({proc.returncode}): {proc.stderr[-400:]}")
    (OUT / f"{name}.json").write_text(proc.stdout)
    manifest = OUT / "runs.json"
    runs = json.loads(manifest.read_text()) if manifest.exists() else []
    runs = [r for r in runs if r["name"] != name] + [entry]
    manifest.write_text(json.dumps(runs, indent=1) + "\n")
    return entry


def row(entry: dict, doc: dict) -> str:
    after = ", ".join(f"{d:.2f}" for d in doc["distance_after"])
    last = ", ".join("-" if d is None else f"{d:.2f}" for d in doc["distance_last"])
    fell = sum(bool(f) for f in doc["fell_after"])
    cfg = doc["config"]
    return (
        f"| {entry['name']} | {cfg['decision_steps']} | {doc['discounting']:.3f} | "
        f"{cfg['markov']} | {cfg['shaping']} | {cfg['entropy_cost']:g} | "
        f"{doc['env_steps'] / 1e6:.2f} M | "
        f"{len(doc['seeds'])} | {doc['distance_before'][0]:.2f} | {after} | {last} | "
        f"{fell}/{len(doc['seeds'])} | {doc['kept_iteration']} | {doc['wall_s'] / 60:.1f} | "
        f"{entry['load_before'][0]:.1f}-{entry['load_after'][0]:.1f} |"
    )


def table() -> str:
    runs = json.loads((OUT / "runs.json").read_text())
    lines = [
        "| name | k | gamma | markov | shaping | entropy | control steps / seed | seeds "
        "| zero action (m) "
        "| kept policy (m) | last policy (m) | fell | kept after iteration | wall (min) "
        "| load (1 min) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for entry in runs:
        doc = json.loads((OUT / f"{entry['name']}.json").read_text())
        lines.append(row(entry, doc))
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("name", nargs="?")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.add_argument("--table", action="store_true", help="print the table of runs.json")
    p.add_argument("--scratch", type=Path, default=Path("/tmp/rl-settings"))
    a = p.parse_args(argv)
    if a.table:
        print(table())
        return
    if not a.name:
        p.error("give a NAME and the cpgjax rl arguments after --, or --table")
    args = a.args[1:] if a.args[:1] == ["--"] else a.args
    print(json.dumps(run(a.name, args, a.scratch), indent=1))


if __name__ == "__main__":
    main()
