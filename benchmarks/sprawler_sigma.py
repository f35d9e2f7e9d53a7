"""Why the sprawler learns little: its distance after 20 PoWER trials against PoWER's sigma.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/sprawler_sigma.py \\
        --spec docs/results/own_robot/sprawler/robot.toml --out docs/results/own_robot/sprawler

Per sigma, ``cpgjax train SPEC --learner power --trials 20 --seeds 2 --sigma S`` (native, 10 s
episodes); writes ``sigma_sweep.json`` (distances before and after per seed, wall time, load) and
``sigma_sweep.png`` (distance after 20 trials against sigma, one mark per seed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _train(spec: str, sigma: float, trials: int, seeds: int, extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        args = [sys.executable, "-m", "cpgjax", "train", spec, "--learner", "power"]
        args += ["--trials", str(trials), "--seeds", str(seeds), "--sigma", str(sigma)]
        args += ["--backend", "native", "--no-video", "--out", str(out), *extra]
        t0 = time.perf_counter()
        proc = subprocess.run(args, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"train failed for sigma {sigma}: {proc.stderr.strip()[-400:]}")
        res = json.loads((out / "results.json").read_text())
    return {
        "sigma": sigma,
        "before": res["distance_before"],
        "after": res["distance_after"],
        "fell_after": res["fell_after"],
        "wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--sigmas", default="0.05,0.1,0.2,0.3,0.5,0.8,1.2")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--tag", default="sigma_sweep", help="file stem of the JSON and the figure")
    ap.add_argument("--extra", default="", help="more train flags, space separated")
    ap.add_argument("--append", action="store_true", help="add to the rows already in the JSON")
    a = ap.parse_args()
    old = a.out / f"{a.tag}.json"
    rows = json.loads(old.read_text())["rows"] if a.append and old.is_file() else []
    for s in (float(x) for x in a.sigmas.split(",")):
        rows.append(_train(a.spec, s, a.trials, a.seeds, a.extra.split()))
        r = rows[-1]
        print(f"sigma {s}: {r['before'][0]:.2f} -> {', '.join(f'{d:.2f}' for d in r['after'])} m")
    doc = {
        "spec": a.spec,
        "trials": a.trials,
        "extra": a.extra,
        "rows": rows,
        "loadavg": Path("/proc/loadavg").read_text().split()[:3],
        "cores": os.cpu_count(),
    }
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / f"{a.tag}.json").write_text(json.dumps(doc, indent=1))
    fig, ax = plt.subplots(figsize=(5, 3.2))
    rows.sort(key=lambda r: r["sigma"])
    base = rows[0]["before"][0]
    for r in rows:
        ax.scatter([r["sigma"]] * len(r["after"]), r["after"], color="C0", s=18)
    ax.axhline(base, color="gray", ls="--", label=f"unlearned {base:.2f} m")
    ax.axhline(1.3 * base, color="C3", ls=":", label="+30 %")
    ax.set_xscale("log")
    ax.set_xlabel("PoWER sigma (exploration std of the DMP weights)")
    ax.set_ylabel(f"distance after {a.trials} trials (m)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out / f"{a.tag}.png", dpi=120)


if __name__ == "__main__":
    main()
