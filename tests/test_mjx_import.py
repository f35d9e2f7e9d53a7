"""cpgjax's one import of ``mujoco.mjx`` (:func:`cpgjax.physics.episode.import_mjx`): on a
machine without warp-lang, mujoco-mjx's "Failed to import warp: No module named 'warp'" lines
do not appear; any other line it prints (a warp that is installed but fails) still does."""

from __future__ import annotations

import subprocess
import sys

from cpgjax.physics.episode import mjx_import_notes

# What mujoco-mjx 3.17 prints at import without warp-lang (one line each for warp and the
# mujoco_warp it bundles), and what it prints for a warp that is there but broken.
ABSENT = (
    "Failed to import warp: No module named 'warp'\n"
    "Failed to import mujoco_warp: No module named 'warp'\n"
)
BROKEN = "Failed to import warp: libcuda.so.1: cannot open shared object file\n"


def test_only_the_absent_warp_lines_are_dropped():
    assert mjx_import_notes(ABSENT, warp_installed=False) == ""
    assert mjx_import_notes(ABSENT + BROKEN, warp_installed=False) == BROKEN
    assert mjx_import_notes(ABSENT, warp_installed=True) == ABSENT  # then it is news
    assert mjx_import_notes("other note\n", warp_installed=False) == "other note\n"


# warp-lang made absent for one process: every import of it fails as an uninstalled one does
_WITHOUT_WARP = """
import importlib.abc, sys

class NoWarp(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "warp" or name.startswith("warp."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, NoWarp())
from cpgjax.physics.episode import import_mjx

mjx = import_mjx()
print("put_model" in dir(mjx))
"""


def test_an_mjx_import_without_warp_prints_no_warp_lines():
    proc = subprocess.run(
        [sys.executable, "-c", _WITHOUT_WARP], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True"]
    assert "Failed to import" not in proc.stdout + proc.stderr, proc.stderr
