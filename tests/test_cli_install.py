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
        # nothing installs warp-lang (the only mention is the removal of a MuJoCo 3.x set)
        installs = [line for line in plan.splitlines() if "pip install" in line]
        assert installs and not any("warp" in line for line in installs), plan


def test_make_test_installs_the_warp_cluster_and_rl_extras():
    plan = _plan("test")
    assert "pip install -e '.[dev,warp,cluster,rl]'" in plan, plan
    assert "pytest" in plan


def test_the_pins_are_one_mujoco_release_and_warp_lang_1_20_1():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"]
    pins = {d.split("==")[0]: d.split("==")[1] for d in deps if d.startswith("mujoco")}
    assert pins == {"mujoco": "4.2.0", "mujoco-mjx": "4.2.0"}, pins
    # MJX imports its bundled MuJoCo Warp; the extra is warp-lang alone, on the patch release
    # of MJX's own pin (pyproject.toml says why)
    assert project["optional-dependencies"]["warp"] == ["warp-lang==1.20.1"]
    from importlib.metadata import version

    assert version("mujoco") == version("mujoco-mjx") == pins["mujoco"]
    assert not any("warp" in d for d in project["dependencies"])
    assert any(d.startswith("tensorboardX") for d in project["dependencies"])
