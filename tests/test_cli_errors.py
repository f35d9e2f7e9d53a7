"""Usage errors of the command line (a bad value, an unknown flag or command, a missing
argument) print one `error: ...` line with a pointer to --help and exit with status 2, as
the project's own input errors do. None of these cases reaches JAX."""

from __future__ import annotations

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from cpgjax.cli import app

CASES = {
    "bad type": (["train", "crawl", "--trials", "abc"], "'--trials'", "cpgjax train --help"),
    "unknown flag": (["train", "crawl", "--no-such-flag"], "--no-such-flag", "cpgjax train --help"),
    "missing argument": (["train"], "missing argument 'task'", "cpgjax train --help"),
    "unknown command": (["trian"], "no such command 'trian'", "cpgjax --help"),
    "sub-app flag": (["robot", "list", "--bogus"], "--bogus", "cpgjax robot list --help"),
    "bad float": (["gait", "crawl", "--seconds", "x"], "'--seconds'", "cpgjax gait --help"),
    "missing 2nd": (["runs", "compare", "a"], "missing argument 'b'", "cpgjax runs compare --help"),
}


@pytest.mark.parametrize("case", CASES, ids=str)
def test_usage_errors_are_one_line_with_exit_status_2(case):
    argv, names, hint = CASES[case]
    result = CliRunner().invoke(app, argv, prog_name="cpgjax")
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ") and names in lines[0], lines[0]
    assert f"see `{hint}`" in lines[0], lines[0]


def test_project_errors_keep_the_same_form():
    result = CliRunner().invoke(app, ["runs", "/no/such/dir"], prog_name="cpgjax")
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "error: /no/such/dir does not exist; give the folder that holds your runs"
    ]


def test_console_script_prints_the_line_on_stderr():
    proc = subprocess.run(
        [sys.executable, "-m", "cpgjax", "train", "crawl", "--trials", "abc"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: invalid value")
    assert "Traceback" not in proc.stderr and "╭" not in proc.stderr


def test_help_is_still_shown_with_status_0():
    result = CliRunner().invoke(app, ["train", "--help"], prog_name="cpgjax")
    assert result.exit_code == 0 and "--trials" in result.output
