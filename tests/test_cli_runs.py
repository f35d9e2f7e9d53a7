"""`cpgjax runs [DIR]` and `cpgjax runs compare A B` read past runs from their results.json;
an interrupted `train` says what was saved and leaves no folder that blocks a rerun; the
help texts say what a new user needs."""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from cpgjax.cli import app


def _results(**kw) -> dict:
    res = {
        "task": "gallop",
        "robot": "ghostdog",
        "learner": "power",
        "backend": "native",
        "seeds": [0, 1],
        "n_rollouts": 10,
        "trials_run": 100,
        "accepted_updates": [60, 70],
        "distance_before": [0.9, 0.9],
        "distance_after": [2.0, 3.0],
        "wall_s": 52.0,
        "steps_per_s": 1.4e5,
        "finished_at": "2026-01-02T03:04:05",
    }
    res.update(kw)
    return res


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "runs"
    for name, kw in {
        "demo": {},
        "crawl-enac": {"task": "crawl", "learner": "enac", "seeds": [0], "distance_after": [0.5],
                       "finished_at": "2026-01-01T00:00:00"},
        "paper/gallop_power": {"trials_run": 94, "finished_at": "2026-01-03T00:00:00"},
    }.items():  # fmt: skip
        d = root / name
        d.mkdir(parents=True)
        (d / "results.json").write_text(json.dumps(_results(**kw)))
    (root / "paper" / "sweep").mkdir()
    (root / "paper" / "sweep" / "results.json").write_text('{"not": "a run"}')
    (root / "broken").mkdir()
    (root / "broken" / "results.json").write_text("{")
    return root


def test_runs_lists_every_run_oldest_first(tree):
    res = CliRunner().invoke(app, ["runs", str(tree), "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert [r["run"] for r in rows] == ["crawl-enac", "demo", "paper/gallop_power"]
    demo = rows[1]
    assert (demo["task"], demo["learner"], demo["backend"], demo["n_seeds"]) == (
        "gallop",
        "power",
        "native",
        2,
    )
    assert demo["final_distance_m"] == pytest.approx(2.5) and demo["best_distance_m"] == 3.0
    assert demo["trials_run"] == 100 and demo["wall_s"] == 52.0
    assert demo["date"] == "2026-01-02 03:04"


def test_runs_table_has_the_columns(tree):
    res = CliRunner().invoke(app, ["runs", "list", str(tree)], terminal_width=200)
    assert res.exit_code == 0, res.output
    for col in ("task", "learner", "backend", "seeds", "trials", "final distance", "wall", "date"):
        assert col in res.output
    line = next(ln for ln in res.output.splitlines() if "crawl-enac" in ln)
    assert re.search(r"crawl .* enac .* native .* 1 .* 100 .* 0\.50 .* 52\.0 .* 2026-01-01", line)


def test_runs_lists_what_it_left_out_and_why(tree):
    """Issue 31.4: a corrupt results.json, a run interrupted after a checkpoint or before its
    first, and an interrupted job of several batches are named under the table, each with
    what to do; a finished job's batch checkpoints are not."""
    for name, trials in (("crashed", [10, 14]), ("early", [])):
        steps = tree / name / "checkpoints" / "steps"
        steps.mkdir(parents=True)
        (tree / name / "checkpoints" / "run.json").write_text("{}")
        for t in trials:
            (steps / str(t)).mkdir()
    for job, done in (("sweep-a", False), ("sweep-b", True)):
        for b in ("H10", "H20"):
            (tree / job / "batches" / b / "checkpoints").mkdir(parents=True)
            (tree / job / "batches" / b / "checkpoints" / "run.json").write_text("{}")
        if done:
            (tree / job / "sweep.json").write_text("{}")
    res = CliRunner().invoke(app, ["runs", str(tree)], terminal_width=200)
    assert res.exit_code == 0, res.output
    below = res.output[res.output.index("not listed (5):") :].splitlines()[1:]
    assert [ln.split(":")[0].strip() for ln in below] == [
        "broken",
        "crashed",
        "early",
        "paper/sweep",
        "sweep-a",
    ]
    reason = {ln.split(":")[0].strip(): ln.split(":", 1)[1] for ln in below}
    assert reason["broken"].startswith(" corrupt: results.json cannot be read")
    assert "corrupt: results.json has no 'learner'" in reason["paper/sweep"]
    assert reason["crashed"] == " interrupted at trial 14 (checkpoint kept): --resume to continue"
    assert (
        "before its first checkpoint" in reason["early"] and "without --resume" in reason["early"]
    )
    assert "interrupted job" in reason["sweep-a"] and "--resume" in reason["sweep-a"]
    piped = CliRunner().invoke(app, ["runs", str(tree), "--json"])
    assert len(json.loads(piped.stdout)) == 3  # stdout: the runs; what was left out: stderr
    assert "not listed: crashed: interrupted at trial 14" in piped.stderr


def test_wall_times_share_one_format_and_a_custom_robot_shows_by_name(tmp_path):
    root = tmp_path / "runs"
    for name, kw in {
        "short": {"wall_s": 25.31},
        "long": {"wall_s": 129, "task": "/home/me/dogs/rex/robot.toml", "robot": "rex"},
    }.items():
        (root / name).mkdir(parents=True)
        (root / name / "results.json").write_text(json.dumps(_results(**kw)))
    res = CliRunner().invoke(app, ["runs", str(root)], terminal_width=200)
    lines = {
        ln.split()[1]: ln
        for ln in res.output.splitlines()
        if ln.split()[1:2] in (["short"], ["long"])
    }
    assert " 25.3 " in lines["short"]
    assert " 129.0 " in lines["long"]
    assert " rex " in lines["long"] and "robot.toml" not in res.output


def test_runs_compare_side_by_side(tree):
    res = CliRunner().invoke(
        app, ["runs", "compare", str(tree / "demo"), str(tree / "crawl-enac"), "--json"]
    )
    assert res.exit_code == 0, res.output
    pair = json.loads(res.output)
    assert pair["a"]["learner"] == "power" and pair["b"]["learner"] == "enac"
    assert pair["b"]["final_distance_m"] == 0.5
    table = CliRunner().invoke(
        app, ["runs", "compare", str(tree / "demo"), str(tree / "crawl-enac")], terminal_width=200
    )
    row = next(ln for ln in table.output.splitlines() if "final distance, mean" in ln)
    assert "2.50" in row and "0.50" in row


def test_runs_compare_refuses_a_folder_without_a_run(tree):
    res = CliRunner().invoke(app, ["runs", "compare", str(tree / "demo"), str(tree / "paper")])
    assert res.exit_code == 2
    want = f"error: {tree / 'paper'} holds no finished training run (no readable results.json)"
    assert res.output.strip() == want


def test_interrupt_before_the_first_checkpoint_leaves_nothing(tmp_path, monkeypatch):
    from cpgjax.experiments import runs

    out = tmp_path / "ctrlc"

    def interrupted_start(config, seeds, out, **kw):
        (out / "checkpoints").mkdir(parents=True)  # what the checkpointer makes first
        (out / "checkpoints" / "run.json").write_text("{}")
        (out / "tb" / "enac_seed0").mkdir(parents=True)  # trial 1's scalars, then a 2nd Ctrl-C
        (out / "tb" / "enac_seed0" / "events.out.tfevents.1").write_bytes(b"")
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "train_run", interrupted_start)
    argv = ["train", "gallop", "--trials", "2", "--backend", "native", "--out", str(out)]
    res = CliRunner().invoke(app, argv)
    assert res.exit_code == 130
    assert "nothing is saved" in res.output and "without --resume" in res.output
    assert "--resume --out" not in res.output
    assert not out.exists()  # the same command can be run again


def test_interrupt_after_a_checkpoint_says_how_to_resume(tmp_path):
    from cpgjax.experiments.runs import after_interrupt

    out = tmp_path / "run"
    (out / "checkpoints" / "steps" / "10").mkdir(parents=True)
    (out / "checkpoints" / "steps" / "20.orbax-checkpoint-tmp").mkdir()  # unfinished
    msg = after_interrupt(out, created=True)
    assert "checkpoint of trial 10" in msg and f"--resume --out {out}" in msg
    assert out.exists()


def test_an_existing_folder_is_kept_and_freed_on_interrupt(tmp_path):
    from cpgjax.experiments.runs import after_interrupt, check_run_dir

    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "run.json").write_text("{}")
    assert "nothing is saved" in after_interrupt(tmp_path, created=False)
    assert tmp_path.is_dir() and not (tmp_path / "checkpoints").exists()
    check_run_dir(tmp_path, None, [0], resume=False)  # a rerun is accepted


def _help(*argv) -> str:
    res = CliRunner().invoke(app, [*argv, "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    return " ".join(re.sub("[│╭╮╰╯─]", " ", res.output).split())  # rich's boxes, unwrapped


def test_help_texts():
    assert "pip install 'cpgjax[warp]'" in _help("train")
    assert "physics steps simulated in the training trials divided by the wall time" in _help(
        "train"
    )
    demo = _help("demo")
    for flag, words in (
        ("--seeds", "number of seeds"),
        ("--learner", "power (default)"),
        ("--backend", "auto (native MuJoCo on a CPU"),
    ):
        assert re.search(re.escape(flag) + r".{0,40}" + re.escape(words), demo), flag
    assert re.search(r"--json .{0,30}print the updated results\.json", _help("eval"))


def test_a_signal_during_start_up_is_not_lost():
    import os
    import signal
    import sys

    from cpgjax.experiments import interrupts

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    old_hook = sys.unraisablehook
    try:
        interrupts.catch_early_signals()
        interrupts.raise_if_interrupted()  # nothing caught yet
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pthread_sigmask(signal.SIG_BLOCK, [])  # let the handler run
        # as if the KeyboardInterrupt had been dropped inside a gc callback:
        with pytest.raises(KeyboardInterrupt):
            interrupts.raise_if_interrupted()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sys.unraisablehook = old_hook
        interrupts._pending = 0
