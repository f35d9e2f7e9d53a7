"""Install weight: a plain `make setup` (and `make demo`) installs no MuJoCo Warp; `make test`
installs the `warp` extra so the suite still tests that path. Checked with `make -n` (the
commands make would run), nothing is installed."""

from __future__ import annotations

import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


def _plan(target: str) -> str:
    proc = subprocess.run(
        ["make", "-n", "-B", "--no-print-directory", target],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_default_setup_and_demo_install_no_warp():
    for target in ("setup", "demo"):
        plan = _plan(target)
        assert "pip install -e '.[dev]'" in plan, plan  # no -q: pip's progress shows
        assert "warp" not in plan, plan


def test_make_test_installs_the_warp_cluster_and_rl_extras():
    plan = _plan("test")
    assert "pip install -e '.[dev,warp,cluster,rl]'" in plan, plan
    assert "pytest" in plan


def test_the_warp_extra_is_mjx_own_warp_extra():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    # MJX imports its bundled MuJoCo Warp on the warp-lang it pins, not the standalone package
    assert project["optional-dependencies"]["warp"] == ["mujoco-mjx[warp]==3.17.0"]
    assert "mujoco-mjx==3.17.0" in project["dependencies"]
    assert not any("warp" in d for d in project["dependencies"])
    assert any(d.startswith("tensorboardX") for d in project["dependencies"])
