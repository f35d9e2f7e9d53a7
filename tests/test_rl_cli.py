"""What a user of `cpgjax rl` meets before any training: refusals in one line, before JAX
loads; brax missing; the help text; --resume into another kind of run; --json's stdout."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from cpgjax.cli import app
from cpgjax.cli import rl as rl_cli


def _one_error_line(res) -> str:
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def test_a_bad_value_is_refused_before_jax_loads():
    """`rl --envs 0` answers from the settings' own checks: JAX, MuJoCo and brax are never
    imported (tests/test_cli_startup.py's rule for the light commands)."""
    code = (
        "import sys, json\n"
        "from cpgjax.cli import main\n"
        "sys.argv = ['cpgjax', 'rl', 'gallop', '--envs', '0', '--out', '/nonexistent/x']\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as exc:\n"
        "    print(json.dumps([exc.code, sorted(m for m in ('jax', 'mujoco', 'brax') "
        "if m in sys.modules)]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    code_, heavy = json.loads(proc.stdout.splitlines()[-1])
    assert code_ == 2 and heavy == [], (code_, heavy)
    assert proc.stderr.strip() == "error: --envs must be an integer >= 1, got 0"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--decision-steps", "0"], "--decision-steps must be an integer >= 1"),
        (["--keep", "first"], "--keep must be one of best, last"),
        (["--discount", "1.0"], "--discount must be in (0, 1)"),
        (["--policy-init", "random"], "--policy-init must be one of zero, brax"),
        (["--reset-noise", "yaw=0.3"], "--reset-noise: unknown key 'yaw'"),
        (["--reset-noise", "joints=-1"], "needs a number >= 0"),
    ],
    ids=["decision-steps", "keep", "discount", "policy-init", "noise-key", "noise-value"],
)
def test_bad_new_settings_are_one_line(tmp_path, argv, message):
    out = tmp_path / "run"
    line = _one_error_line(CliRunner().invoke(app, ["rl", "gallop", "--out", str(out), *argv]))
    assert message in line, line
    assert not out.exists()


def test_without_brax_it_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "brax", None)  # import brax fails, find_spec finds none
    assert not rl_cli._has_brax()
    res = CliRunner().invoke(app, ["rl", "gallop", "--out", str(tmp_path / "run")])
    line = _one_error_line(res)
    assert "needs brax" in line and "pip install 'cpgjax[rl]'" in line, line


def test_help_shows_the_feet_table_intact():
    res = CliRunner().invoke(app, ["rl", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "[[feet]]" in res.output, res.output


def test_resume_into_another_kind_of_run_names_its_kind(tmp_path):
    run = tmp_path / "episodic"
    run.mkdir()
    (run / "results.json").write_text(json.dumps({"learner": "power", "seeds": [0]}))
    line = _one_error_line(CliRunner().invoke(app, ["rl", "gallop", "--out", str(run), "--resume"]))
    assert "holds a `cpgjax train` run" in line, line
    (run / "results.json").write_text(json.dumps({"kind": "arena"}))
    line = _one_error_line(CliRunner().invoke(app, ["rl", "gallop", "--out", str(run), "--resume"]))
    assert "holds a `cpgjax arena` run" in line, line
    (run / "results.json").unlink()
    (run / "notes.txt").write_text("x")
    line = _one_error_line(CliRunner().invoke(app, ["rl", "gallop", "--out", str(run), "--resume"]))
    assert "holds no cpgjax rl checkpoint (it holds notes.txt)" in line, line


def test_json_keeps_stdout_to_the_document(tmp_path):
    """Whatever the run prints (MuJoCo Warp's banner is one such: Python's print and C's
    write to fd 1 alike) goes to stderr under --json; stdout is the JSON document alone."""
    code = (
        "import sys\n"
        "import cpgjax.rl.run as m\n"
        "import os\n"
        "def fake(cfg, seeds, out, **kw):\n"
        "    print('Warp 1.20.1 initialized: a banner')\n"
        "    os.write(1, b'a line from C\\n')\n"
        "    return {'kind': 'rl', 'seeds': seeds}\n"
        "m.rl_run = fake\n"
        "from cpgjax.cli import main\n"
        f"sys.argv = ['cpgjax', 'rl', 'gallop', '--backend', 'native', '--json', '--out', "
        f"{str(tmp_path / 'run')!r}]\n"
        "main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == {"kind": "rl", "seeds": [0]}
    assert "Warp 1.20.1 initialized" in proc.stderr and "a line from C" in proc.stderr


def test_an_earlier_runs_config_reads_as_it_ran():
    """A results.json written before decisions existed (docs/results/rl/cli-300k) reads back
    as one decision per control step, the observation without the controller's state, the
    last policy kept, brax's start: the networks its policy/ folder holds."""
    from pathlib import Path

    from cpgjax.rl.config import RLConfig

    doc = Path(__file__).resolve().parents[1] / "docs/results/rl/cli-300k/results.json"
    cfg = RLConfig.from_dict(json.loads(doc.read_text())["config"]).validate()
    assert (cfg.decision_steps, cfg.markov, cfg.keep, cfg.policy_init) == (1, False, "last", "brax")
    assert cfg.discounting == 0.97 and cfg.reward_scaling == 1.0
    assert RLConfig.from_dict(RLConfig().to_dict()) == RLConfig()
