"""The wheel ships the bundled robots.

``robots/`` stays at the top of the repo; pyproject.toml maps it onto the package
``cpgjax.robots`` so that a wheel carries ``cpgjax/robots/<name>/{robot.toml,*.xml}`` and
:data:`cpgjax.physics.robot.ROBOTS_DIR` points there once installed. The slow test builds the
wheel from a copy of the sources, installs it into an empty folder (not editable) and loads
both robots from a working directory outside the checkout, with the installed copy first on
the path and no ``.pth`` processing (``python -S``), so the checkout cannot leak in.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_packages_list_names_every_code_folder():
    """pyproject lists packages by hand (find cannot see cpgjax.robots): none may be missing."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    code = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "cpgjax").rglob("*.py")
        if "__pycache__" not in p.parts
    }
    assert code - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
    assert conf["package-dir"]["cpgjax.robots"] == "robots"
    assert "cpgjax.robots" in listed


def test_every_robot_folder_is_a_listed_package_with_its_data():
    """Python could import robots/<name> as a namespace package, so setuptools warns ("is
    absent from the packages configuration") unless it is listed; its files ship as its
    package data."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {p.name for p in (ROOT / "robots").iterdir() if p.is_dir() and p.name.isidentifier()}
    assert folders >= {"ghostdog", "nao"}
    robots = {p.removeprefix("cpgjax.robots.") for p in conf["packages"] if p.count(".") == 2}
    assert robots == folders
    for name in folders:
        assert {"robot.toml", "*.xml"} <= set(conf["package-data"][f"cpgjax.robots.{name}"])


def test_checkout_uses_top_level_robots():
    from cpgjax.physics.robot import ROBOTS_DIR, list_robots

    assert ROBOTS_DIR == ROOT / "robots"
    assert {"ghostdog", "nao"} <= set(list_robots())


_LOAD_BOTH = """
import sys
import cpgjax
from cpgjax.physics.robot import ROBOTS_DIR, list_robots, load_robot
target = sys.argv[1]
assert cpgjax.__file__.startswith(target), cpgjax.__file__
assert str(ROBOTS_DIR).startswith(target), ROBOTS_DIR
names = list_robots()
assert {"ghostdog", "nao"} <= set(names), names
for name in ("ghostdog", "nao"):
    r = load_robot(name)
    print(name, r.model.nq, r.model.nu)
print("ok", ROBOTS_DIR)
"""


@pytest.mark.slow
def test_installed_wheel_loads_both_robots(tmp_path):
    # Build from a copy: an in-tree build leaves build/ behind, whose stale files a later
    # build would pack.
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("cpgjax", "robots"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    dist, target, cwd = tmp_path / "dist", tmp_path / "site", tmp_path / "elsewhere"
    cwd.mkdir()

    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    # No build isolation: the venv's setuptools (a dev dependency) builds it, so the test
    # needs no package index.
    built = subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert built.returncode == 0, built.stdout + built.stderr
    # setuptools' configuration warnings reach pip's output as BuildBackendWarning
    assert "BuildBackendWarning" not in built.stderr, built.stderr
    (wheel,) = dist.glob("cpgjax-*.whl")
    inst = subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert inst.returncode == 0, inst.stdout + inst.stderr
    for rel in ("ghostdog/robot.toml", "ghostdog/ghostdog.xml", "nao/robot.toml", "nao/nao.xml"):
        assert (target / "cpgjax" / "robots" / rel).is_file(), rel

    deps = sysconfig.get_paths()["purelib"]
    run = subprocess.run(
        [sys.executable, "-S", "-c", _LOAD_BOTH, str(target)],
        cwd=cwd,
        env={"PYTHONPATH": f"{target}:{deps}", "PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "ok" in run.stdout
