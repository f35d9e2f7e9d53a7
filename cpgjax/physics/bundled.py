"""Where the bundled robots are, their names, and which spec file a robot name or path means:
no MuJoCo or JAX, so ``cpgjax robot list`` starts, and a wrong name is refused, in a fraction
of a second."""

from __future__ import annotations

from pathlib import Path

#: Folder of the bundled robots, ``robots/<name>/robot.toml``: an installed wheel's copy
#: (package data ``cpgjax/robots/``) if there is one, else the checkout's top-level ``robots/``.
_PACKAGED_ROBOTS = Path(__file__).resolve().parents[1] / "robots"
_CHECKOUT_ROBOTS = Path(__file__).resolve().parents[2] / "robots"
ROBOTS_DIR = _PACKAGED_ROBOTS if _PACKAGED_ROBOTS.is_dir() else _CHECKOUT_ROBOTS
SPEC_FILE = "robot.toml"
#: The paper's tasks and the bundled robot that performs each.
TASK_ROBOTS = {"crawl": "nao", "gallop": "ghostdog"}


def list_robots() -> list[str]:
    """Names of the bundled robots (folders of ``robots/`` holding a ``robot.toml``)."""
    if not ROBOTS_DIR.is_dir():
        return []
    return sorted(p.name for p in ROBOTS_DIR.iterdir() if (p / SPEC_FILE).is_file())


def resolve_spec(name_or_path: str | Path) -> Path:
    """A robot name (folder of ``robots/``) or a path to a ``robot.toml`` (or its folder)."""
    p = Path(name_or_path).expanduser()
    looks_like_path = p.suffix == ".toml" or len(p.parts) > 1 or str(name_or_path).startswith(".")
    if looks_like_path or p.exists():
        if p.is_dir():
            p = p / SPEC_FILE
        if not p.is_file():
            raise FileNotFoundError(f"robot spec {p} does not exist")
        return p
    bundled = ROBOTS_DIR / str(name_or_path) / SPEC_FILE
    if bundled.is_file():
        return bundled
    raise ValueError(
        f"unknown robot {str(name_or_path)!r}; bundled robots: {', '.join(list_robots()) or '-'}"
        " (or give the path of a robot.toml)"
    )
