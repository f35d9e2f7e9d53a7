"""A robot of one's own, timed: ``cpgjax robot new`` + ``robot fit`` (the CLI's defaults) on the
test models of ``tests/robots/``, and MJX on the CPU for the 12-DoF quadruped with the model's
own contacts (its links' capsules collide with each other) against floor-only contacts.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/own_robot.py \\
        --out benchmarks/results/own_robot_cpu.json

One JSON document: per model, the wall time of new and of fit, the fit's episodes and physics
steps, the fitted unlearned gait (10 s: distance, fall); per contact mode, MJX's contacts per
world, compile time and steps/s over the hold of ``robot check``, and the machine.

``--docs DIR`` also keeps, per model, the written robot.toml (its header: what robot new
inferred), the fit report and a PoWER run of ``--trials`` trials (3 seeds, 10 s episodes,
native) in ``DIR/<model>/`` (docs/results/own_robot/; drop their checkpoints/ and tb/).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "tests" / "robots"
RUNS = (("quad12", "trot"), ("sprawler", "trot"), ("hexapod", "tripod"))


def _cli(*args) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "cpgjax", *args], capture_output=True, text=True, check=False
    )
    return time.perf_counter() - t0, out


def new_and_fit(tmp: Path, model: str, gait: str) -> dict:
    folder = tmp / model
    new_s, out = _cli(
        "robot", "new", str(MODELS / model / f"{model}.xml"), "--gait", gait, "--out", str(folder)
    )
    if out.returncode:
        return {"model": model, "error": out.stderr.strip()}
    fit_s, out = _cli("robot", "fit", str(folder / "robot.toml"), "--json")
    if out.returncode not in (0, 1):
        return {"model": model, "error": out.stderr.strip()}
    doc = json.loads(out.stdout)
    return {
        "model": model,
        "gait": gait,
        "new_wall_s": new_s,
        "fit_wall_s": fit_s,
        "new_plus_fit_wall_s": new_s + fit_s,
        "fit_ok": doc["ok"],
        "fit_search_s": doc["wall_s"],
        "fit_episodes": doc["episodes"],
        "fit_physics_steps": doc["physics_steps"],
        "unlearned_10s": doc["baseline"],
        "robust": doc["robust"],
        "spec": str(folder / "robot.toml"),
    }


def learn(folder: Path, trials: int) -> dict:
    """PoWER on the fitted spec: 3 seeds x ``trials`` trials, 10 s episodes, native."""
    wall, out = _cli(
        "train",
        str(folder / "robot.toml"),
        "--learner",
        "power",
        "--seeds",
        "3",
        "--trials",
        str(trials),
        "--backend",
        "native",
        "--no-video",
        "--out",
        str(folder / f"power{trials}"),
        "--json",
    )
    if out.returncode:
        return {"error": out.stderr.strip()}
    res = json.loads(out.stdout)
    return {
        "wall_s": wall,
        "trials": trials,
        "distance_before": res["distance_before"][0],
        "distance_after": res["distance_after"],
        "fell_before": res["fell_before"][0],
        "fell_after": res["fell_after"],
        "steps_per_s": res["steps_per_s"],
    }


def mjx_contacts(spec: Path, mode: str, budget_s: float) -> dict:
    """robot check's MJX figures with ``contacts = mode``."""
    from cpgjax.bringup.check import check_robot
    from cpgjax.physics.robot import load_robot

    text = spec.read_text().replace('contacts = "floor"', f'contacts = "{mode}"')
    variant = spec.parent / f"robot_{mode}.toml"
    variant.write_text(text)
    try:
        r = load_robot(variant)
    finally:
        variant.unlink()
    t0 = time.perf_counter()
    res = check_robot(r, seconds=1.0, compare_steps=100, mjx=True, mjx_budget_s=budget_s)
    return {
        "contacts": mode,
        "robot_robot_pairs": res["contacts"]["robot_robot_pairs"],
        "robot_world_pairs": res["contacts"]["robot_world_pairs"],
        "mjx_contacts_per_world": res["mjx_contacts"],
        "mjx_compile_s": res["mjx_compile_s"],
        "mjx_steps_per_s": res["mjx_steps_per_s"],
        "mjx_vs_c_max_qpos_err": res["mjx_vs_c_max_qpos_err"],
        "check_wall_s": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--mjx-budget", type=float, default=120.0)
    ap.add_argument("--docs", type=Path, help="keep specs, reports and PoWER runs here")
    ap.add_argument("--trials", type=int, default=20, help="PoWER trials of the --docs runs")
    args = ap.parse_args()
    doc = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.processor() or ''}",
        "load_before": os.getloadavg(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "robots": [],
        "mjx": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        base = args.docs if args.docs is not None else Path(tmp)
        for model, gait in RUNS:
            doc["robots"].append(new_and_fit(base, model, gait))
            print(json.dumps(doc["robots"][-1])[:300], flush=True)
        if args.docs is not None:
            for row in doc["robots"]:
                if row.get("fit_ok"):
                    row["power"] = learn(base / row["model"], args.trials)
                    print(json.dumps(row["power"]), flush=True)
        spec = base / "quad12" / "robot.toml"
        for mode in ("floor", "model"):
            doc["mjx"].append(mjx_contacts(spec, mode, args.mjx_budget))
            print(json.dumps(doc["mjx"][-1]), flush=True)
    doc["load_after"] = os.getloadavg()
    args.out.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
