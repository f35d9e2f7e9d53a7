"""PPO-CPG against PoWER and OpenES, nominal and on the hard suite (issue 37): writes
comparison.json (its ``arms``), comparison.md and curves.png into --out, the runs into
--out/arms/ (cpgjax/rl/compare.py says what each arm and rule is). A finished run or suite
is read back, so a stopped study continues where it was; the episodic arms are usually
read back from earlier runs.

Run (the full comparison: 5 seeds, PPO on one GPU with MuJoCo Warp, the hard suite native):
    python experiments/rl_comparison.py --out docs/results/rl --backend mjx --mjx-impl warp
A smoke run (a few PPO iterations, 2 seeds, 3 cases; labelled so in comparison.json):
    python experiments/rl_comparison.py --out /tmp/rlcomp --seeds 2 --trials 2 \
        --ppo-steps 5120 --envs 4 --cases 3 --episodic-seconds 1 --label smoke
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from cpgjax.rl import compare as rc


def plot(doc: dict, out: Path, curves: dict) -> Path:
    """curves.png: each PPO arm's evaluated distance (mean and range over seeds) against its
    physics steps per seed, the episodic arms' final distance at theirs, one panel a task."""
    from cpgjax.experiments.plots import pyplot

    plt = pyplot()
    tasks = sorted({a["task"] for a in doc["arms"]}, key=lambda t: t != "gallop")
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4), dpi=120, squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for i, a in enumerate(x for x in doc["arms"] if x["task"] == task):
            if a["name"] in curves:
                x, d = curves[a["name"]]
                ax.plot(x / 1e6, np.nanmean(d, 1), "o-", lw=2, ms=3, color=f"C{i}", label=a["name"])
                ax.fill_between(x / 1e6, np.nanmin(d, 1), np.nanmax(d, 1), color=f"C{i}", alpha=0.2)
            else:
                m, (lo, hi) = a["distance_mean"], a["distance_ci"]
                err = [[m - lo], [hi - m]] if lo is not None else None
                ax.errorbar(
                    [a["physics_steps"] / 1e6], [m], yerr=err, fmt="s", capsize=4,
                    color=f"C{i}", label=a["name"],
                )  # fmt: skip
        ax.set_xlabel("physics steps per seed (M)")
        ax.set_ylabel("distance in 10 s, nominal (m)")
        ax.set_title(task)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"PPO-CPG vs episodic learners ({doc['label']})")
    fig.tight_layout()
    path = out / "curves.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def curve(results: dict):
    """A PPO run's evaluation curve: physics steps per seed (n,), distances (n, seeds); the
    first point is the zero action's (the start of ``--policy-init zero``)."""
    d = np.asarray(results["eval_distances"], float).T  # (iterations, seeds)
    rows = np.flatnonzero(np.isfinite(d).all(axis=1))
    per_it = results["steps_per_iteration"] * results["physics_steps"] / results["env_steps"]
    x = np.concatenate([[0.0], (rows + 1) * per_it])
    return x, np.concatenate([np.asarray(results["distance_before"], float)[None], d[rows]])


def markdown(doc: dict) -> str:
    """comparison.md: the arms and the targets of comparison.json."""

    def ci(a):
        lo, hi = a["distance_ci"]
        return f"{a['distance_mean']:.2f}" + (f" [{lo:.2f}, {hi:.2f}]" if lo is not None else "")

    lines = [
        f"Comparison ({doc['label']}): {len(doc['seeds'])} seeds, {doc['machine_line']}.",
        "",
        "| arm | task | distance (m), mean [95 %] | hard suite survived | physics steps / seed |"
        " pushes | slopes | rough | physics |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for a in doc["arms"]:
        kinds = [a["hard_per_kind"].get(k) for k in ("push", "slope", "rough", "physics")]
        cells = [f"{k['survived']}/{k['cases']}" if k else "-" for k in kinds]
        lines.append(
            f"| {a['name']} | {a['task']} | {ci(a)} | {a['hard_survived']}/{a['hard_cases']} | "
            f"{a['physics_steps'] / 1e6:.2f} M | " + " | ".join(cells) + " |"
        )
    lines += ["", "| target | value | met |", "|---|---:|---|"]
    for name, t in doc["targets"].items():
        v = "-" if t["value"] is None else f"{t['value']:.3f}"
        lines.append(f"| {name}: {t['target']} | {v} | {t['met']} |")
    return "\n".join(lines) + "\n"


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--trials", type=int, default=100, help="episodic trial budget")
    p.add_argument("--episodic-seconds", type=float, default=None, help="episodic episodes (s)")
    p.add_argument("--backend", default="native", choices=("native", "mjx"), help="PPO arms")
    p.add_argument("--mjx-impl", default=None, choices=("jax", "warp"), help="with mjx")
    p.add_argument("--envs", type=int, default=64, help="PPO envs per seed (cpgjax rl's)")
    p.add_argument(
        "--budget", type=float, default=rc.BUDGET, help="PPO physics steps x PoWER's, per seed"
    )
    p.add_argument(
        "--ppo-steps", type=int, default=None, help="PPO env steps per seed instead (a cut)"
    )
    p.add_argument("--time-limit", type=float, default=None, help="s of training per PPO arm")
    p.add_argument("--arms", default=",".join(rc.ARMS), help="comma-separated, run in this order")
    p.add_argument("--cases", type=int, default=None, help="only the first N hard-suite cases")
    p.add_argument("--nthread", type=int, default=None, help="native threads of the suite")
    p.add_argument("--label", default="full", help="the scale, as comparison.json names it")
    p.add_argument(
        "--report", action="store_true", help="only write comparison.md and curves.png again"
    )
    a = p.parse_args()
    unknown = sorted(set(a.arms.split(",")) - set(rc.ARMS))
    if unknown:
        p.error(f"unknown arms {unknown}; known: {', '.join(rc.ARMS)}")
    if a.mjx_impl and a.backend != "mjx":
        p.error("--mjx-impl needs --backend mjx")
    if a.ppo_steps is None and not a.report:  # a PPO arm's budget is its task's PoWER arm's
        arms = a.arms.split(",")
        for i, arm in enumerate(arms):
            need = {"ppo": "power", "ppo-robust": "power", "ppo-from-power": "power"}.get(
                arm, "crawl-power" if arm == "crawl-ppo" else None
            )
            if need and need not in arms[:i]:
                p.error(f"--arms: {arm} takes its budget from {need}; list {need} before it")
    return a


def main() -> int:
    a = parse()
    out = a.out
    if a.report:  # comparison.md and curves.png again, from comparison.json and the arms
        doc = json.loads((out / "comparison.json").read_text())
        (out / "comparison.md").write_text(markdown(doc))
        curves = {}
        for arm in doc["arms"]:
            res = json.loads((Path(arm["folder"]) / "results.json").read_text())
            if res.get("kind") == "rl":
                curves[arm["name"]] = curve(res)
        plot(doc, out, curves)
        return 0
    from cpgjax.experiments import hard_suite as hs
    from cpgjax.machine import machine_info
    from cpgjax.rl.config import RLConfig
    from cpgjax.rl.folder import KIND, kind_of
    from cpgjax.training.build import robot_for_task

    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(a.seeds))
    wanted = list(dict.fromkeys(a.arms.split(",")))  # in the order asked
    machine = machine_info()
    doc = {
        "label": a.label,
        "machine": machine,
        "machine_line": f"{machine['machine']}; PPO on {a.backend}"
        + (f" ({a.mjx_impl})" if a.mjx_impl else "")
        + ", hard suite on native MuJoCo",
        "command": " ".join(["python", *sys.argv]),
        "seeds": seeds,
        "started": time.strftime("%FT%T"),
        "load_before": rc.load_average(),
        "rules": {
            "distance": "each seed's final gait or deterministic policy, one 10 s episode on "
            "flat ground with nominal physics; mean over seeds, 95 % Student-t interval",
            "hard_suite": "17 cases of cpgjax.experiments.hard_suite, 10 s each, native MuJoCo; "
            "survived counted over seeds x cases; " + hs.SURVIVAL_RULE,
            "budget": f"PPO physics steps per seed at most {a.budget:g} x PoWER's on its task",
        },
        "arms": [],
    }
    results, suites, curves = {}, {}, {}
    robust = rc.robust_options(a.backend, a.mjx_impl)
    doc["rules"]["robust_options"] = robust

    def cases_for(task):
        c = hs.hard_cases(robot_for_task(task))
        return c[: a.cases] if a.cases else c

    def episodic(name, task, learner):
        run = rc.folder(out, name)
        print(f"{name}: {a.trials} trials x {a.seeds} seeds -> {run}", flush=True)
        results[name] = rc.episodic_arm(task, learner, seeds, run, a.trials, a.episodic_seconds)
        print(f"{name}: hard suite", flush=True)
        suites[name] = rc.episodic_suite(run, cases_for(task))

    def ppo(name, task, **options):
        run = rc.folder(out, name)
        if kind_of(run) == KIND:  # a finished arm: read back, whatever its settings
            print(f"{name}: read back from {run}", flush=True)
            results[name] = json.loads((run / "results.json").read_text())
        else:
            train_ppo(name, task, run, **options)
        print(f"{name}: hard suite", flush=True)
        suites[name] = rc.ppo_suite(run, cases_for(task), a.nthread)
        curves[name] = curve(results[name])

    def train_ppo(name, task, run, **options):
        power = results.get("power" if task == "gallop" else "crawl-power")
        robot = robot_for_task(task)
        if a.ppo_steps:
            steps = a.ppo_steps
        elif power is not None:
            steps = rc.ppo_env_steps(rc.physics_steps_per_seed(power), robot.n_substeps, a.budget)
        else:
            raise SystemExit(f"{name} needs the PoWER arm of {task} for its budget, or --ppo-steps")
        cfg = RLConfig(
            task=task,
            backend=a.backend,
            mjx_impl=a.mjx_impl,
            n_envs=a.envs,
            total_steps=steps,
            **options,
        ).validate()
        print(f"{name}: {steps:,} env steps x {a.seeds} seeds on {a.backend} -> {run}", flush=True)
        results[name] = rc.ppo_arm(cfg, seeds, run, time_limit=a.time_limit)

    for name in wanted:
        t0 = time.perf_counter()
        if name in ("power", "openes"):
            episodic(name, "gallop", name)
        elif name == "crawl-power":
            episodic(name, "crawl", "power")
        elif name == "ppo":
            ppo(name, "gallop")
        elif name == "ppo-from-power":
            ppo(name, "gallop", from_run=str(rc.folder(out, "power")))
        elif name == "ppo-robust":
            ppo(name, "gallop", **robust)
        elif name == "crawl-ppo":
            ppo(name, "crawl")
        r, s = results[name], suites[name]
        extra = {"options": robust} if name == "ppo-robust" else {}
        extra["hard_table"] = s["table"]
        extra["arm_wall_s"] = time.perf_counter() - t0
        doc["arms"].append(rc.arm_entry(name, r, s, rc.folder(out, name), **extra))
        e = doc["arms"][-1]
        print(
            f"  {name}: {e['distance_mean']:.2f} m, hard suite {e['hard_survived']}/"
            f"{e['hard_cases']}, {e['physics_steps'] / 1e6:.2f} M physics steps/seed",
            flush=True,
        )
        doc["targets"] = rc.targets({x["name"]: x for x in doc["arms"]})
        rc.save(out, doc)
    by = {x["name"]: x for x in doc["arms"]}
    doc["targets"] = rc.targets(by)
    if "ppo" in by and "ppo-robust" in by:
        doc["robust_nominal_vs_ppo"] = (
            by["ppo-robust"]["distance_mean"] / by["ppo"]["distance_mean"]
        )
    doc["wall_s"] = time.perf_counter() - t_start
    doc["finished"] = time.strftime("%FT%T")
    doc["load_after"] = rc.load_average()
    rc.save(out, doc)
    (out / "comparison.md").write_text(markdown(doc))
    plot(doc, out, curves)
    print(markdown(doc), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
