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
