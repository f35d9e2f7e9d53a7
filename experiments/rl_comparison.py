"""PPO-CPG (a PPO policy modulating the CPG, CPG-RL) against PoWER and OpenES on the GhostDog
gallop, at equal physics steps and equal wall time, then under pushes, slopes and held-out
physics (cpgjax/rl/compare.py says what each arm and rule is). Writes
comparison.json, curves.png and the runs into --out; a finished part is read back, so a
stopped study continues where it was.

Run: python experiments/rl_comparison.py --out docs/results/rl [--seeds 5] [--trials 100]
     [--ppo-steps 2000000] [--eval-every 10] [--impulse 3] [--incline 5]
"""

import argparse
import time
from pathlib import Path

import numpy as np

from cpgjax.experiments.stats import interval_dict
from cpgjax.rl import compare as rc


def equal_points(points, physics_steps: float, wall_s: float):
    """The curve's points at (the last at or before) ``physics_steps`` and ``wall_s``."""
    by_steps = [p for p in points if p["physics_steps"] <= physics_steps] or points[:1]
    by_wall = [p for p in points if p["train_s"] <= wall_s] or points[:1]
    return by_steps[-1], by_wall[-1]


def plot(doc: dict, path: Path) -> None:
    from cpgjax.experiments.plots import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=120)
    for name, curve in doc["ppo"].items():
        pts = curve["points"]
        d = np.asarray([p["distance"] for p in pts])
        for ax, x in (
            (axes[0], [p["physics_steps"] / 1e6 for p in pts]),
            (axes[1], [p["train_s"] for p in pts]),
        ):
            ax.plot(x, d.mean(1), lw=2, label=name)
            ax.fill_between(x, d.min(1), d.max(1), alpha=0.2)
    for i, (name, ep) in enumerate(doc["episodic"].items()):
        m = ep["distance_after"]["mean"]
        for ax, x in ((axes[0], ep["physics_steps"] / 1e6), (axes[1], ep["trials_wall_s"])):
            ax.errorbar(
                [x],
                [m],
                yerr=[[m - ep["distance_after"]["lo"]], [ep["distance_after"]["hi"] - m]],
                fmt="s",
                color=f"C{i + 3}",
                capsize=4,
                label=f"{name} (100 trials)",
            )
    axes[0].set_xlabel("physics steps per seed (M)")
    axes[1].set_xlabel("training wall time of the batch of seeds (s)")
    for ax in axes:
        ax.set_ylabel("distance in 10 s (m)")
        ax.grid(alpha=0.3)
        ax.axhline(doc["distance_zero_action"], color="k", ls="--", lw=1, label="unlearned gait")
    axes[0].legend(fontsize=8)
    fig.suptitle("GhostDog gallop: PPO-CPG (deterministic policy) vs episodic learners")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def fmt(d: dict, digits: int = 2) -> str:
    """``mean [lo, hi]`` of an interval dict."""
    f = f"{{:.{digits}f}}"
    if d.get("lo") is None or d.get("hi") is None:  # one seed: no interval
        return f.format(d["mean"])
    return f"{f.format(d['mean'])} [{f.format(d['lo'])}, {f.format(d['hi'])}]"


def markdown(doc: dict) -> str:
    """comparison.md: the tables of comparison.json."""
    lines = [
        "| arm | physics steps / seed | training wall (s, batch of seeds) | distance (m) |",
        "|---|---:|---:|---:|",
    ]
    for name, ep in doc["episodic"].items():
        lines.append(
            f"| {name} (100 trials x H = 10) | {ep['physics_steps'] / 1e6:.2f} M | "
            f"{ep['trials_wall_s']:.0f} | {fmt(ep['distance_after'])} |"
        )
    for name, c in doc["ppo"].items():
        for ep_name, at in c["at_episodic_budgets"].items():
            for which, label in (("equal_physics_steps", "steps"), ("equal_wall_time", "wall")):
                p = at[which]["point"]
                lines.append(
                    f"| {name}, at {ep_name}'s {label} | {p['physics_steps'] / 1e6:.2f} M "
                    f"| {p['train_s']:.0f} | {fmt(at[which]['distance'])} |"
                )
        p = c["points"][-1]
        lines.append(
            f"| {name}, final | {p['physics_steps'] / 1e6:.2f} M | {p['train_s']:.0f} | "
            f"{fmt(c['final_distance'])} |"
        )
    rob = doc.get("robustness")
    if rob:
        lines += [
            "",
            "| arm | nominal | pushes | slopes | physics variants | transfer success |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for name, s in rob["summary"].items():
            cells = []
            for kind in ("nominal", "push", "incline", "physics"):
                e = s.get(kind)
                cells.append(f"{e['survived']}/{e['trials']}" if e else "-")
            ts = s.get("physics", {}).get("transfer_success")
            cells.append(fmt(ts) if ts else "-")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--trials", type=int, default=100, help="episodic trial budget")
    p.add_argument("--seconds", type=float, default=None, help="episodic episode length")
    p.add_argument("--ppo-steps", type=int, default=2_000_000, help="env steps per seed")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--eval-every", type=int, default=10, help="PPO iterations between evals")
    p.add_argument(
        "--from-steps",
        type=int,
        default=None,
        help="env steps per seed of PPO on PoWER's gait (default: PoWER's physics steps)",
    )
    p.add_argument("--policy-init", default="brax", help="brax (cpgjax rl's default) or zero")
    p.add_argument("--tag", default="", help="suffix of the PPO arms' run folders")
    p.add_argument("--impulse", type=float, default=3.0)
    p.add_argument("--incline", type=float, default=5.0)
    p.add_argument("--conditions", type=int, default=None, help="only the first N (a smoke test)")
    p.add_argument("--report", action="store_true", help="only write comparison.md again")
    a = p.parse_args()
    from cpgjax.machine import machine_info
    from cpgjax.rl.ppo import RLConfig

    out = a.out
    if a.report:
        import json

        (out / "comparison.md").write_text(
            markdown(json.loads((out / "comparison.json").read_text()))
        )
        return 0
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(a.seeds))
    doc = {
        "machine": machine_info(),
        "seeds": seeds,
        "started": time.strftime("%FT%T"),
        "episodic": {},
        "ppo": {},
    }
    thetas = {}
    for learner in rc.EPISODIC:
        print(f"{learner}: {a.trials} trials x {a.seeds} seeds", flush=True)
        res = rc.episodic_arm(
            learner, seeds, out / "arms" / f"gallop-{learner}", a.trials, a.seconds
        )
        thetas[learner] = np.load(out / "arms" / f"gallop-{learner}" / "params.npz")["thetas"]
        doc["episodic"][learner] = {
            "distance_after": interval_dict(res["distance_after"]),
            "distances": res["distance_after"],
            "physics_steps": res["physics_steps"] / len(seeds),
            "trials_wall_s": res["trials_wall_s"],
            "wall_s": res["wall_s"],
            "load_before": res.get("load_before"),
        }
        doc["distance_zero_action"] = res["distance_before"][0]
        print(f"  {doc['episodic'][learner]['distance_after']}", flush=True)
    rc.save(out, doc)

    base = RLConfig(
        task="gallop",
        backend="native",
        n_envs=a.envs,
        total_steps=a.ppo_steps,
        policy_init=a.policy_init,
    )
    print(f"PPO-CPG: {a.ppo_steps:,} env steps x {a.seeds} seeds", flush=True)
    curve = rc.ppo_arm(base, seeds, out / "arms" / f"gallop-ppo{a.tag}", eval_every=a.eval_every)
    doc["ppo"]["PPO-CPG"] = curve
    power = doc["episodic"]["power"]
    from_steps = a.from_steps or int(power["physics_steps"] // 4)
    best = int(np.argmax(power["distances"]))
    theta_power = thetas["power"][best]
    cfg_from = base.replace(total_steps=from_steps, from_run=str(out / "arms" / "gallop-power"))
    print(f"PPO-CPG on PoWER's gait (seed {best}): {from_steps:,} env steps", flush=True)
    doc["ppo"]["PPO-CPG on PoWER's gait"] = rc.ppo_arm(
        cfg_from.replace(from_run=None),
        seeds,
        out / "arms" / f"gallop-ppo-from-power{a.tag}",
        eval_every=a.eval_every,
        theta=theta_power,
    )
    doc["ppo"]["PPO-CPG on PoWER's gait"]["from"] = {"run": "arms/gallop-power", "seed": best}
    for c in doc["ppo"].values():
        at = {}
        for ep_name, ep in doc["episodic"].items():
            ps, pw = equal_points(c["points"], ep["physics_steps"], ep["trials_wall_s"])
            at[ep_name] = {
                "equal_physics_steps": {"point": ps, "distance": interval_dict(ps["distance"])},
                "equal_wall_time": {"point": pw, "distance": interval_dict(pw["distance"])},
            }
        c["at_episodic_budgets"] = at
        c["final_distance"] = interval_dict(c["points"][-1]["distance"])
    rc.save(out, doc)
    plot(doc, out / "curves.png")

    print("robustness", flush=True)
    from cpgjax.training.build import robot_for_task

    robot = robot_for_task("gallop")
    parts, params = rc.load_policies(base, seeds, out / "arms" / f"gallop-ppo{a.tag}")
    parts_f, params_f = rc.load_policies(
        base, seeds, out / "arms" / f"gallop-ppo-from-power{a.tag}", theta=theta_power
    )
    arms = {
        "unlearned gait": {"thetas": np.zeros((1, thetas["power"].shape[1]), np.float32)},
        "PoWER": {"thetas": thetas["power"]},
        "OpenES": {"thetas": thetas["openes"]},
        "PPO-CPG": {"parts": parts, "params": params},
        "PPO-CPG on PoWER's gait": {"parts": parts_f, "params": params_f, "theta": theta_power},
    }
    conds = rc.conditions(a.impulse, a.incline, robot)[: a.conditions]
    t0 = time.perf_counter()
    table = rc.robustness(arms, base, conds)
    doc["robustness"] = {
        "conditions": conds,
        "table": table,
        "summary": rc.summarize_robustness(table),
        "wall_s": time.perf_counter() - t0,
        "rules": {
            "survived_tilt_rad": rc.SURVIVAL_TILT,
            "survived_height": rc.SURVIVAL_HEIGHT,
            "transfer_success": ">= 0.5 x the seed's nominal distance and survived",
        },
    }
    doc["finished"] = time.strftime("%FT%T")
    rc.save(out, doc)
    (out / "comparison.md").write_text(markdown(doc))
    for name, s in doc["robustness"]["summary"].items():
        print(name, {k: (v["survived"], v["trials"]) for k, v in s.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
