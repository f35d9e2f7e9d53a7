"""Where the bundled robots are, and their names: no MuJoCo or JAX, so ``cpgjax robot list``
starts in a fraction of a second."""

from __future__ import annotations

from pathlib import Path

#: Folder of the bundled robots, ``robots/<name>/robot.toml``: an installed wheel's copy
#: (package data ``cpgjax/robots/``) if there is one, else the checkout's top-level ``robots/``.
_PACKAGED_ROBOTS = Path(__file__).resolve().parents[1] / "robots"
_CHECKOUT_ROBOTS = Path(__file__).resolve().parents[2] / "robots"
ROBOTS_DIR = _PACKAGED_ROBOTS if _PACKAGED_ROBOTS.is_dir() else _CHECKOUT_ROBOTS
SPEC_FILE = "robot.toml"


def list_robots() -> list[str]:
    """Names of the bundled robots (folders of ``robots/`` holding a ``robot.toml``)."""
    if not ROBOTS_DIR.is_dir():
        return []
    return sorted(p.name for p in ROBOTS_DIR.iterdir() if (p / SPEC_FILE).is_file())
