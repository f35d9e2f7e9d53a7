"""The closed-loop comparison (experiments/rl_comparison.py, cpgjax/rl/compare.py): the arms
schema of comparison.json, its budget and targets, on a tiny study."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("brax")

from cpgjax.cli import app  # noqa: E402
from cpgjax.rl import compare as rc  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
KEYS = {"name", "distance_mean", "distance_ci", "hard_survived", "hard_cases", "physics_steps"}


def _suite(survived):
    return {
        "table": [],
        "hard_survived": sum(survived),
        "hard_cases": len(survived),
        "per_kind": {},
    }


def test_arm_entries_count_physics_steps_per_seed_and_the_targets():
    power = {
        "task": "gallop", "robot": "ghostdog", "learner": "power", "seeds": [0, 1],
        "distance_after": [2.0, 3.0], "physics_steps": 5_000_000,
    }  # fmt: skip
    ppo = {
        "kind": "rl", "task": "gallop", "robot": "ghostdog", "learner": "ppo",
        "seeds": [0, 1], "distance_after": [3.0, 4.0], "physics_steps": 9_999_360,
    }  # fmt: skip
    a = rc.arm_entry("power", power, _suite([True, False, True, True]), Path("p"))
    b = rc.arm_entry("ppo", ppo, _suite([True] * 4), Path("q"))
    assert KEYS <= set(a) and a["physics_steps"] == 2_500_000  # per seed: 5 M over 2 seeds
    assert b["physics_steps"] == 9_999_360  # a PPO run counts per seed already
    assert a["distance_mean"] == 2.5 and b["distance_mean"] == 3.5
    lo, hi = a["distance_ci"]
    assert lo < 2.5 < hi and hi - 2.5 == pytest.approx(2.5 - lo)
    # Student-t, 1 degree of freedom: 12.706 x the standard error (std 0.707 / sqrt 2)
    assert hi - lo == pytest.approx(
        2 * 12.706 * (np.std([2.0, 3.0], ddof=1) / np.sqrt(2)), rel=1e-3
    )
    robust = dict(ppo, distance_after=[3.0, 3.5])
    c = rc.arm_entry("ppo-robust", robust, _suite([True] * 9 + [False]), Path("r"))
    t = rc.targets({"power": a, "ppo": b, "ppo-robust": c})
    assert t["ppo_distance_vs_power"] == {
        "value": 1.4,
        "target": ">= 1 (PPO-CPG's mean distance >= PoWER's)",
        "met": True,
    }
    assert t["robust_hard_survival"]["value"] == 0.9 and t["robust_hard_survival"]["met"]
    assert t["robust_nominal_vs_ppo"]["value"] == pytest.approx(3.25 / 3.5)
    assert t["robust_nominal_vs_ppo"]["met"]
    # the budget: 4 x PoWER's physics steps in env steps of 4 substeps
    assert rc.ppo_env_steps(2_500_000, 4) == 2_500_000


def test_the_script_writes_the_arms_schema(tmp_path):
    """A tiny study: two episodic arms trained, a finished PPO run read back, two cases of
    the hard suite; comparison.json holds the arms with their counts and budgets."""
    out = tmp_path / "study"
    ppo_dir = out / "arms" / "rl-ppo"
    res = CliRunner().invoke(
        app,
        [
            "rl", "gallop", "--envs", "4", "--steps", "640", "--seconds", "0.5",
            "--unroll-length", "10", "--minibatches", "4", "--seeds", "2", "--backend",
            "native", "--no-video", "--no-checkpoints", "--out", str(ppo_dir),
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    cmd = [
        sys.executable, str(ROOT / "experiments" / "rl_comparison.py"), "--out", str(out),
        "--seeds", "2", "--trials", "2", "--episodic-seconds", "1", "--cases", "2",
        "--arms", "power,openes,ppo", "--label", "smoke",
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["label"] == "smoke" and doc["seeds"] == [0, 1]
    arms = {a["name"]: a for a in doc["arms"]}
    assert list(arms) == ["power", "openes", "ppo"]
    for name, a in arms.items():
        assert KEYS <= set(a), name
        assert a["hard_cases"] == 2 * 2 and 0 <= a["hard_survived"] <= 4
        assert a["hard_survived"] == sum(sum(r["survived"]) for r in a["hard_table"])
        assert len(a["distances"]) == 2 and a["distance_mean"] == pytest.approx(
            np.mean(a["distances"])
        )
    power = json.loads((out / "arms" / "gallop-power" / "results.json").read_text())
    assert arms["power"]["physics_steps"] == power["physics_steps"] / 2
    # an episodic arm's distance: its final gaits replayed for 10 s (they trained on 1 s)
    assert arms["power"]["distance_after_in_run"] == power["distance_after"]
    from cpgjax.physics.engine import Engine
    from cpgjax.physics.robot import load_robot

    with np.load(out / "arms" / "gallop-power" / "params.npz") as z:
        thetas = z["thetas"]
    eng = Engine(load_robot("ghostdog"), "native", seconds=10.0)
    np.testing.assert_allclose(arms["power"]["distances"], eng.rollout(thetas).distance, atol=1e-6)
    eng.close()
    ppo = json.loads((ppo_dir / "results.json").read_text())
    assert arms["ppo"]["physics_steps"] == ppo["physics_steps"]
    assert arms["ppo"]["distances"] == ppo["distance_after"]
    assert doc["targets"]["ppo_distance_vs_power"]["value"] == pytest.approx(
        arms["ppo"]["distance_mean"] / arms["power"]["distance_mean"]
    )
    assert (out / "comparison.md").is_file() and (out / "curves.png").is_file()
    assert "| ppo | gallop |" in (out / "comparison.md").read_text()
