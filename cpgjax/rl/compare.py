"""Closed loop against open loop: the arms of the comparison and their rules (issue 37,
docs/results/rl/README.md; the driver is ``experiments/rl_comparison.py``).

Every arm trains K seeds of one task and is scored the same way:

* ``distance``: each seed's final gait or policy in one 10 s episode from the keyframe on
  flat ground with the nominal physics, replayed with the suite (an episodic run's final
  weights through its engine; a PPO run's deterministic policy, which is its own
  ``distance_after``); mean over seeds with a 95 % Student-t interval
  (:func:`cpgjax.experiments.stats.interval_dict`);
* ``hard_survived`` / ``hard_cases``: the hard suite (:mod:`cpgjax.experiments.hard_suite`:
  pushes of 6 N s, 10 degree slopes, 3 cm bumps, physics variants, 10 s each), counted over
  seeds x cases: an open-loop gait through :func:`cpgjax.experiments.hard_suite.
  evaluate_open_loop`, a policy through :func:`cpgjax.rl.suite.evaluate_policies`, both on
  native MuJoCo with the same survival rule;
* ``physics_steps``: the physics steps one seed trained for (each rollout's or env's
  control steps x substeps).

The arms (names as in comparison.json):

==================  =========================================================================
``power``           ``cpgjax train gallop --learner power`` (the paper's learner), 100 trials
``openes``          ``cpgjax train gallop --learner openes`` (the arena's best)
``ppo``             ``cpgjax rl gallop`` with its defaults over the unlearned gait
``ppo-from-power``  the same over the best PoWER seed's gait (``--from``)
``ppo-robust``      the same as ``ppo`` trained with pushes, slopes, randomised physics and
                    rough ground (:data:`ROBUST`; on MuJoCo Warp without the rough ground,
                    :func:`robust_options`)
``crawl-power``     ``cpgjax train crawl --learner power`` (the NAO crawl)
``crawl-ppo``       ``cpgjax rl crawl`` with its defaults
==================  =========================================================================

A PPO arm gets at most ``budget`` (4) times PoWER's physics steps per seed on its task
(:func:`ppo_env_steps`), rounded down to whole PPO iterations.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from cpgjax.experiments.stats import interval_dict
from cpgjax.io import atomic_write_text, dumps_json

#: The robust arm's training options (:class:`cpgjax.rl.config.RLConfig` fields): the hard
#: suite's kinds at its strengths or below, on grounds and physics other than its cases'.
ROBUST = {
    "pushes": "6:2",
    "slopes": 10.0,
    "randomize": "mass=0.2,friction=0.6:1.2,gain=0.7:1.1",
    "terrain": "rough:0.03:7",
}


def robust_options(backend: str, mjx_impl: str | None) -> dict:
    """:data:`ROBUST` for a backend: on MuJoCo Warp without the rough ground, whose foot
    contacts it cannot observe (:class:`cpgjax.rl.env.CPGEnv`); the other options stay."""
    if backend == "mjx" and mjx_impl == "warp":
        return {k: v for k, v in ROBUST.items() if k != "terrain"}
    return dict(ROBUST)


#: PPO's physics steps per seed, at most this many times PoWER's (issue 37).
BUDGET = 4.0
ARMS = ("power", "openes", "ppo", "ppo-from-power", "ppo-robust", "crawl-power", "crawl-ppo")


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def arm_task(name: str) -> str:
    return "crawl" if name.startswith("crawl-") else "gallop"


def folder(out: Path, name: str) -> Path:
    """Where an arm's run lives: ``out/arms/gallop-power``, ``gallop-openes``,
    ``crawl-power`` for the episodic arms (``cpgjax train``'s folders), ``rl-<name>`` for
    the PPO arms."""
    if name in ("power", "openes"):
        return Path(out) / "arms" / f"gallop-{name}"
    if name == "crawl-power":
        return Path(out) / "arms" / name
    return Path(out) / "arms" / f"rl-{name}"


# --- the episodic arms ---------------------------------------------------------------------


def episodic_arm(
    task: str, learner: str, seeds, out: Path, trials: int, seconds: float | None = None
) -> dict:
    """``cpgjax train TASK --learner LEARNER`` (native, no video) into ``out``, or the run
    already there (its results.json)."""
    from cpgjax.experiments.runs import train_run
    from cpgjax.training.config import TrainConfig

    if (out / "results.json").exists():
        return json.loads((out / "results.json").read_text())
    cfg = TrainConfig(task=task, learner=learner, n_trials=trials, backend="native")
    if seconds is not None:
        cfg = cfg.replace(seconds=seconds)
    load = load_average()
    res = train_run(cfg, list(seeds), out, video=False, progress=False)
    res["load_before"] = load
    atomic_write_text(out / "results.json", dumps_json(res))
    return res


def physics_steps_per_seed(results: dict) -> float:
    """An episodic run's physics steps per seed (its results count all seeds')."""
    return float(results["physics_steps"]) / len(results["seeds"])


SUITE_KEYS = ("table", "nominal_distance", "hard_survived", "hard_cases", "per_kind")


def _whole(cases) -> bool:
    """Whether ``cases`` (None, or a prefix of the suite's list) is the whole suite."""
    from cpgjax.experiments.hard_suite import PHYSICS_VARIANTS, ROUGH_SEEDS

    return cases is None or len(cases) == 4 + 4 + len(ROUGH_SEEDS) + len(PHYSICS_VARIANTS)


def _suite_done(run_dir: Path, cases) -> dict | None:
    """The run's ``hard_suite.json`` if it holds exactly these cases (None: all of them)."""
    from cpgjax.experiments import hard_suite as hs

    path = Path(run_dir) / hs.SUITE_FILE
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    names = [c["name"] for c in doc.get("cases", [])]
    want = None if cases is None else [c.name for c in cases]
    full = want is None and _whole(names) and len(names) == len(doc.get("table", []))
    if (full or names == want) and doc.get("episode_seconds") == hs.EPISODE_SECONDS:
        return {k: doc[k] for k in SUITE_KEYS}
    return None


def episodic_suite(run_dir: Path, cases=None) -> dict:
    """The open-loop hard suite of an episodic run's gaits (every seed): the table, the
    nominal 10 s distances and the summary (:func:`cpgjax.experiments.hard_suite.
    summarize`). The whole suite is :func:`cpgjax.experiments.hard_suite.run_suite`'s (its
    ``hard_suite.json`` in the run, read back when there)."""
    from cpgjax.experiments import hard_suite as hs
    from cpgjax.experiments.runs import load_run
    from cpgjax.training.build import make_engine
    from cpgjax.training.config import TrainConfig

    cases = None if _whole(cases) else cases
    done = _suite_done(run_dir, cases)
    if done is not None:
        return done
    if cases is None:
        return {k: v for k, v in hs.run_suite(run_dir).items() if k in SUITE_KEYS}
    _, params = load_run(run_dir)
    cfg = TrainConfig.from_dict(json.loads(str(params["config"])))
    engine = make_engine(cfg.replace(backend="native", terrain=None, seconds=hs.EPISODE_SECONDS))
    try:
        thetas = np.asarray(params["thetas"], np.float32)
        cases = hs.hard_cases(engine.robot) if cases is None else cases
        table = hs.evaluate_open_loop(engine, thetas, cases)
        nominal = [float(d) for d in np.asarray(engine.rollout(thetas).distance)]
    finally:
        engine.close()
    return {"table": table, "nominal_distance": nominal, **hs.summarize(table)}


# --- the PPO arms --------------------------------------------------------------------------


def ppo_env_steps(power_physics_per_seed: float, n_substeps: int, budget: float = BUDGET):
    """Env (control) steps per seed of a PPO arm: ``budget`` x PoWER's physics steps."""
    return int(budget * power_physics_per_seed) // int(n_substeps)


def ppo_arm(config, seeds, out: Path, *, time_limit: float | None = None) -> dict:
    """``cpgjax rl`` of ``config`` (:func:`cpgjax.rl.run.rl_run`, no video, no checkpoints)
    into ``out``, or the finished run there. It trains into ``out.part`` (an unfinished one
    there is started again) and moves it to ``out`` when finished; another kind of folder at
    ``out`` is refused."""
    import shutil

    from cpgjax.rl.folder import KIND, kind_of
    from cpgjax.rl.run import rl_run

    out = Path(out)
    if kind_of(out) == KIND:
        return json.loads((out / "results.json").read_text())
    if out.exists():
        raise ValueError(f"{out} exists and holds no finished cpgjax rl run; move it away")
    part = out.with_name(out.name + ".part")
    if part.exists():
        shutil.rmtree(part)
    load = load_average()
    res = rl_run(
        config,
        list(seeds),
        part,
        progress=False,
        video=False,
        figures=True,
        checkpoints=False,
        time_limit=time_limit,
    )
    res["load_before"] = load
    atomic_write_text(part / "results.json", dumps_json(res))
    part.rename(out)
    return res


def ppo_suite(run_dir: Path, cases=None, nthread: int | None = None) -> dict:
    """The closed-loop hard suite of a PPO run's policies (:func:`cpgjax.rl.suite.run_suite`,
    written into the run as ``hard_suite.json``)."""
    from cpgjax.rl.suite import run_suite

    done = _suite_done(run_dir, None if _whole(cases) else cases)
    if done is not None:
        return done
    doc = run_suite(run_dir, nthread=nthread, cases=cases)
    return {k: doc[k] for k in SUITE_KEYS}


# --- comparison.json -------------------------------------------------------------------------


def arm_entry(name: str, results: dict, suite: dict, run_dir: Path, **extra) -> dict:
    """One element of comparison.json's ``arms``: the distances are the suite's nominal
    10 s replay (for a PPO run its ``distance_after``; for an episodic run its final gaits
    replayed with today's MuJoCo, whatever its own episode length and version)."""
    dist = [float(d) for d in suite.get("nominal_distance", results["distance_after"])]
    iv = interval_dict(dist)
    if results.get("kind") == "rl":
        steps = float(results["physics_steps"])  # per seed already
    else:
        steps = physics_steps_per_seed(results)
    return {
        "name": name,
        "task": results["task"],
        "robot": results["robot"],
        "learner": results["learner"],
        "distance_mean": iv["mean"],
        "distance_ci": [iv["lo"], iv["hi"]],
        "distances": dist,
        "distance_after_in_run": [float(d) for d in results["distance_after"]],
        "hard_survived": int(suite["hard_survived"]),
        "hard_cases": int(suite["hard_cases"]),
        "hard_per_kind": suite["per_kind"],
        "physics_steps": steps,
        "seeds": [int(s) for s in results["seeds"]],
        "backend": results.get("backend"),
        "wall_s": results.get("wall_s"),
        "folder": str(run_dir),
        **extra,
    }


def targets(arms: dict) -> dict:
    """The issue's comparison targets, each ``{"value", "target", "met"}`` (None where an
    arm is missing)."""

    def rate(a):
        return a["hard_survived"] / a["hard_cases"] if a and a["hard_cases"] else None

    def check(value, target, met):
        return {"value": value, "target": target, "met": None if value is None else bool(met)}

    ppo, power, openes = arms.get("ppo"), arms.get("power"), arms.get("openes")
    robust = arms.get("ppo-robust")
    out = {}
    if ppo and power:
        out["ppo_distance_vs_power"] = check(
            ppo["distance_mean"] / power["distance_mean"],
            ">= 1 (PPO-CPG's mean distance >= PoWER's)",
            ppo["distance_mean"] >= power["distance_mean"],
        )
    if robust:
        r = rate(robust)
        others = [rate(a) for a in (power, openes) if a]
        out["robust_hard_survival"] = check(
            r, ">= 0.9 and above PoWER's and OpenES's", r >= 0.9 and all(r > o for o in others)
        )
        if ppo:
            ratio = robust["distance_mean"] / ppo["distance_mean"]
            out["robust_nominal_vs_ppo"] = check(
                ratio, ">= 0.9 (nominal distance of ppo-robust / ppo)", ratio >= 0.9
            )
    crawl_ppo, crawl_power = arms.get("crawl-ppo"), arms.get("crawl-power")
    if crawl_ppo and crawl_power:
        out["crawl_ppo_vs_power"] = check(
            crawl_ppo["distance_mean"] / crawl_power["distance_mean"],
            ">= 1 (PPO-CPG's crawl distance >= PoWER's)",
            crawl_ppo["distance_mean"] >= crawl_power["distance_mean"],
        )
    return out


def save(out: Path, doc: dict) -> None:
    atomic_write_text(Path(out) / "comparison.json", dumps_json(doc))
