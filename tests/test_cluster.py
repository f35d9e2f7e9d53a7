"""Jobs on a Ray cluster (cpgjax.experiments.cluster), on a local 2-CPU cluster started here:
a sweep gives the same sweep.json as on one machine, bit for bit on native; a worker killed
by its pid mid-task is retried from the batch's checkpoint and the artefacts equal an
undisturbed run; a batch that fails for good ends the job in one line, the other batches'
checkpoints are kept and --resume continues."""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time

import pytest
from typer.testing import CliRunner

ray = pytest.importorskip(
    "ray", reason="the cluster extra is not installed: pip install 'cpgjax[cluster]'"
)

from cpgjax.cli import app  # noqa: E402
from cpgjax.experiments.sweeps import run_sweep  # noqa: E402
from cpgjax.training.config import TrainConfig  # noqa: E402

CFG = TrainConfig(task="gallop", learner="power", n_trials=3, seconds=0.2, backend="native")
SEEDS = [0, 1]
# 8 grid points x 2 seeds, two batches (one per H)
GRID = [
    {"rollouts": h, "sigma": s, "beta": b} for h in (4, 6) for s in (0.1, 0.2) for b in (0.4, 0.5)
]
CLI_GRID = ["--grid", "rollouts=4,6", "--grid", "sigma=0.1,0.2", "--grid", "beta=0.4,0.5"]
CLI = ["--learner", "power", "--seeds", "2", "--trials", "3", "--seconds", "0.2"]
CLI += ["--backend", "native", "--json"]
SAME = ("runs", "returns", "thetas", "summary", "batches", "trials")


@pytest.fixture(scope="module")
def local_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def one_machine(tmp_path_factory):
    out = tmp_path_factory.mktemp("one") / "sweep"
    return run_sweep(CFG, GRID, SEEDS, out, progress=False, checkpoints=False)


def test_a_sweep_on_the_cluster_equals_the_one_machine_sweep(local_cluster, one_machine, tmp_path):
    out = tmp_path / "sweep"
    table = run_sweep(CFG, GRID, SEEDS, out, progress=False, cluster="local")
    for key in SAME:
        assert table[key] == one_machine[key], key
    assert json.loads((out / "sweep.json").read_text())["runs"] == one_machine["runs"]
    plan = table["placement"]
    assert [(r["batch"], r["runs"], r["attempts"]) for r in plan] == [
        ("H4", [0, 8], 1),
        ("H6", [0, 8], 1),
    ]
    assert all(":" in r["node"] and r["measured_s"] > 0 for r in plan)


def test_a_killed_worker_is_retried_from_its_checkpoint(local_cluster, tmp_path):
    cfg = CFG.replace(n_trials=14, checkpoint_every=1)
    grid = [{"rollouts": 4, "sigma": s} for s in (0.1, 0.2)]
    undisturbed = run_sweep(cfg, grid, SEEDS, tmp_path / "a", progress=False, checkpoints=False)
    out = tmp_path / "b"
    bdir = out / "batches" / "H4"
    got = {}
    job = threading.Thread(
        target=lambda: got.update(
            table=run_sweep(cfg, grid, SEEDS, out, progress=False, cluster="local")
        )
    )
    job.start()
    t_end = time.monotonic() + 90
    while not (bdir / "checkpoints" / "steps" / "2").is_dir():  # trial 2 saved
        assert time.monotonic() < t_end and job.is_alive(), "the task never reached trial 2"
        time.sleep(0.05)
    first = json.loads((bdir / "task.json").read_text())
    os.kill(first["pid"], signal.SIGKILL)
    job.join(180)
    assert not job.is_alive()
    table = got["table"]
    retried = json.loads((bdir / "task.json").read_text())
    assert retried["attempt"] == 2 and retried["pid"] != first["pid"]
    assert retried["start_trial"] >= 2  # resumed from the checkpoint, not from trial 0
    assert table["placement"][0]["attempts"] == 2
    for key in SAME:
        assert table[key] == undisturbed[key], key


def test_a_batch_that_keeps_failing_ends_the_job_in_one_line_and_resume_continues(
    local_cluster, one_machine, tmp_path
):
    out = tmp_path / "sweep"
    broken = out / "batches" / "H4" / "checkpoints"
    broken.mkdir(parents=True)
    (broken / "run.json").write_text("{")  # unreadable: the task fails on every try
    args = ["sweep", "gallop", *CLI_GRID, *CLI, "--out", str(out), "--cluster", "local"]
    res = CliRunner().invoke(app, [*args, "--resume"])
    assert res.exit_code == 1, res.output
    lines = res.stderr.strip().splitlines()  # the plan's lines, then the error's one line
    assert [ln for ln in lines if not ln.startswith("sweep: batch ")] == lines[-1:], res.stderr
    assert lines[-1].startswith("error: batch H4 failed on the cluster: ValueError")
    assert "unreadable" in lines[-1] and "--resume" in lines[-1]
    assert not (out / "sweep.json").exists()
    kept = out / "batches" / "H6"
    assert (kept / "checkpoints" / "steps" / "3").is_dir()  # the other batch finished
    shutil.rmtree(out / "batches" / "H4")
    res = CliRunner().invoke(app, [*args, "--resume"])
    assert res.exit_code == 0, res.output
    table = json.loads((out / "sweep.json").read_text())
    for key in SAME:
        assert table[key] == one_machine[key], key
    assert json.loads((kept / "task.json").read_text())["start_trial"] == 3  # not retrained
