"""Every command line of README.md's "Command line" section runs, in the order written, from an
empty working directory, at a tiny size: each line is the README's, with the flags of
:data:`TINY` appended for its command (one trial, 0.2 s episodes, two rollouts, small
pictures). Where a line cannot run as written here, :data:`STAND_INS` says what replaces
what, and why. A line that exits non-zero fails the test with its output.

The lines run in one process through typer's runner, so JAX and MuJoCo load once."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow

#: Flags appended to a command (matched by its first words) so that it runs in seconds.
#: Click keeps the last value of an option given twice, so ``--seeds 3`` becomes 1.
_TRAIN = ["--trials", "1", "--seconds", "0.2", "--rollouts", "2", "--seeds", "1"]
TINY = {
    "train": [*_TRAIN, "--no-video", "--no-figures"],
    "sweep": ["--trials", "1", "--seconds", "0.2", "--rollouts", "2", "--seeds", "1"],
    "paper": ["--trials", "1", "--seconds", "0.2", "--no-video", "--seeds-per-condition", "1"],
    "arena": ["--seeds", "1", "--trials", "1", "--seconds", "0.2", "--rollouts", "2"],
    "width": [
        *("--seeds", "1", "--trials", "1", "--seconds", "0.2", "--budget", "2000"),
        *("--cosine-samples", "2", "--reference-rollouts", "20"),
    ],
    # native only: bench's MJX legs compile for minutes on a CPU (tests/test_bench.py has them)
    "bench": [
        *("--robot", "ghostdog", "--backend", "native", "--batch", "2"),
        *("--seconds", "0.1", "--repeats", "1"),
    ],
    "robot check": ["--seconds", "0.2", "--compare-steps", "8", "--mjx-budget", "5"],
    "robot render": ["--width", "64", "--height", "48", "--seconds", "0.2"],
    "robot fit": [
        *("--generations", "3", "--population", "6", "--seconds", "2", "--robust", "1"),
        *("--report", "path/to/fit"),
    ],
}

#: What stands in for a part of a line that cannot run as written here, and why.
STAND_INS = {
    # the README's placeholder for a user's model: a test model of tests/robots/
    "path/to/model.xml": "path/to/model.xml",
    # runs/demo is made by `make demo`, not by a line of this section: compare the crawl run
    "runs/demo": "runs/crawl-103",
}


def command_lines() -> list[str]:
    """The README section's command lines, continuation lines joined, comments dropped."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Command line\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    block = block.replace("\\\n", " ")
    lines = []
    for line in block.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            lines.append(words)
    return lines


def _tiny(words: list[str]) -> list[str]:
    assert words[0] == "cpgjax", words
    argv = [STAND_INS.get(w, w) for w in words[1:]]
    key = " ".join(argv[:2]) if argv[0] == "robot" else argv[0]
    return argv + TINY.get(key, [])


def test_the_section_has_the_lines_this_test_knows():
    lines = command_lines()
    assert len(lines) >= 20
    heads = {" ".join(w[1:3]) if w[1] == "robot" else w[1] for w in lines}
    assert {"train", "robot new", "robot fit", "eval", "runs", "paper"} <= heads


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """The lines' shared working directory, with the README's placeholder model in place."""
    tmp = tmp_path_factory.mktemp("readme")
    model = tmp / "path" / "to" / "model.xml"
    model.parent.mkdir(parents=True)
    shutil.copy(ROOT / "tests" / "robots" / "quad12" / "quad12.xml", model)
    return tmp


LINES = command_lines()


# The feedback line compiles MJX episodes for minutes on a loaded 2-core CPU.
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("words", LINES, ids=[" ".join(w[1:4]) for w in LINES])
def test_readme_command_line_runs(words, workdir, monkeypatch):
    """One line, in the README's order (a later line may use an earlier one's run)."""
    from cpgjax.cli import app

    monkeypatch.chdir(workdir)
    argv = _tiny(words)
    result = CliRunner().invoke(app, argv, prog_name="cpgjax")
    output = (result.output or "")[-3000:] + (
        f"\n{result.exception!r}" if result.exit_code not in (0, 2) else ""
    )
    assert result.exit_code == 0, f"cpgjax {shlex.join(argv)} exited {result.exit_code}:\n{output}"
    if argv[:2] == ["robot", "new"]:
        assert (workdir / "path" / "to" / "robot.toml").is_file()
    if argv[0] == "train" and "--out" not in argv:
        assert any(workdir.glob("runs/*/results.json"))
