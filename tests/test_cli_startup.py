"""The command line starts without JAX, MuJoCo or matplotlib: `cpgjax --help`, `robot list`
and `gait --help` need none of them, so they start in a fraction of a second."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("jax", "mujoco", "matplotlib", "mujoco.mjx", "orbax", "optax", "ray")


def _modules_after(code: str) -> set[str]:
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    return set(json.loads(proc.stdout.splitlines()[-1]))


def test_importing_the_cli_imports_no_jax_mujoco_or_matplotlib():
    loaded = _modules_after("import cpgjax.cli")
    assert "cpgjax.cli" in loaded
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


@pytest.mark.parametrize(
    "argv",
    [["--help"], ["robot", "list"], ["robot", "list", "--json"], ["gait", "--help"]],
    ids=" ".join,
)
def test_light_commands_run_without_jax(argv):
    code = (
        "import sys\n"
        "from cpgjax.cli import main\n"
        f"sys.argv = ['cpgjax', *{argv!r}]\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as exc:\n"
        "    assert exc.code in (0, None), exc.code\n"
    )
    loaded = _modules_after(code)
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_robot_list_names_the_bundled_robots():
    proc = subprocess.run(
        [sys.executable, "-m", "cpgjax", "robot", "list", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert {"nao", "ghostdog"} <= set(json.loads(proc.stdout)["robots"])


def test_compilation_cache_settings_reach_jax_without_importing_it(tmp_path):
    code = (
        "import os, sys, cpgjax\n"
        f"path = cpgjax.enable_compilation_cache({str(tmp_path)!r}, 2.5)\n"
        "assert 'jax' not in sys.modules\n"
        "import jax\n"
        "print(jax.config.jax_compilation_cache_dir, "
        "jax.config.jax_persistent_cache_min_compile_time_secs)\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("JAX_")}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(tmp_path), "2.5"]


_BAD_VALUE = """
import json, sys, time
from cpgjax.cli import main
sys.argv = ['cpgjax', *ARGV]
code = None
try:
    main()
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "cpu_s": time.process_time(), "modules": sorted(sys.modules)}))
"""


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["train", "gallop", "--sigma", "-0.1"], "--sigma must be a finite number > 0"),
        (["train", "gallop", "--learner", "power", "--lr", "0.3"], "no hyperparameter --lr"),
        (["train", "crawl", "--rollouts", "1"], "--rollouts must be an integer >= 2"),
        (["train", "gallop", "--randomize", "mass=2:1"], "--randomize: 'mass=2:1'"),
        (["train", "gallop", "--feedback", "reset"], "unknown --feedback 'reset'"),
        (["train", "gallop", "--terrain", "rough:3cm"], "--terrain 'rough:3cm': the height"),
        (["eval", "runs/none", "--terrain", "hills"], "--terrain 'hills': unknown kind"),
        (["transfer", "runs/none", "--terrain", "rough:0"], "--terrain 'rough:0': the height"),
        (["eval", "runs/none", "--suite", "easy"], "unknown --suite 'easy'; use hard"),
        (["sweep", "gallop", "--grid", "lr=0.1,-1"], "--grid lr=-1: lr must be"),
        (["demo", "--learner", "sgd"], "unknown --learner 'sgd'"),
        (["paper", "--seconds", "0"], "--seconds must be a finite number > 0"),
        (["arena", "gallop", "--learners", "power,openes", "--rollouts", "9"], "even --rollouts"),
        (["width", "gallop", "--sigma", "0"], "--sigma must be a finite number > 0"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else "",
)
def test_a_bad_value_is_refused_without_jax_or_mujoco(argv, says, tmp_path):
    """Issue 31.3: a range or choice check needs neither JAX nor MuJoCo, so a bad value gets
    its one line and exit status 2 at once (the issue's bound: within 1 s; it was 4.6-6 s when
    validation built the learner). Measured here by what the command imported, which is what
    the time was (importing JAX alone takes seconds), and by CPU seconds, which a loaded
    machine does not inflate as it does wall time; nothing is written."""
    code = _BAD_VALUE.replace("ARGV", repr(argv))
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    report = json.loads(proc.stdout.splitlines()[-1])
    assert report["code"] == 2, proc.stderr
    (line,) = proc.stderr.splitlines()
    assert line.startswith("error: ") and says in line, line
    loaded = set(report["modules"])
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    assert report["cpu_s"] < 1.0, report["cpu_s"]
    assert list(tmp_path.iterdir()) == []
