"""Progress lines: the command line turns them on, long stretches without a progress bar
(rendering, robot check, calibration) print one, counted work at most one every few
seconds; the library stays quiet unless asked."""

from __future__ import annotations

import io

import pytest

from cpgjax import progress


@pytest.fixture
def lines():
    buf = io.StringIO()
    progress.enable(buf)
    yield lambda: buf.getvalue().splitlines()
    progress.disable()


def test_quiet_unless_enabled(capsys):
    progress.disable()
    progress.note("not shown")
    progress.Counter("frames", 3).tick()
    assert capsys.readouterr() == ("", "")


def test_counter_prints_the_first_the_last_and_throttles_between(lines):
    c = progress.Counter("rendering frames", 5, every_s=3600.0)
    for _ in range(5):
        c.tick()
    assert lines() == ["rendering frames: 1/5", "rendering frames: 5/5"]
    c = progress.Counter("n", 3, every_s=0.0)
    for _ in range(3):
        c.tick()
    assert lines()[2:] == ["n: 1/3", "n: 2/3", "n: 3/3"]


def test_calibration_says_what_it_times(tmp_path, monkeypatch):
    from cpgjax.physics import calibrate

    monkeypatch.setenv("CPGJAX_CACHE", str(tmp_path))
    heard = []
    args = ("key", ["native", "mjx"], [16, 512], lambda name, batch: 1e-6 * batch)
    calibrate.calibrated_models(*args, progress=heard.append)
    assert heard == [
        "calibrating native at 16 rollouts per batch",
        "calibrating native at 512 rollouts per batch",
        "calibrating mjx at 16 rollouts per batch",
        "calibrating mjx at 512 rollouts per batch",
    ]
    calibrate.calibrated_models(*args, progress=heard.append)  # cached: nothing to say
    assert len(heard) == 4


def test_the_command_line_enables_progress(monkeypatch):
    import cpgjax.cli as cli

    monkeypatch.setattr(cli, "app", lambda: None)
    monkeypatch.setenv("CPGJAX_NO_COMPILATION_CACHE", "1")
    progress.disable()
    cli.main()
    try:
        assert progress._stream is not None
    finally:
        progress.disable()


def test_robot_check_says_each_step(lines):
    from cpgjax.bringup.check import check_robot

    result = check_robot("ghostdog", seconds=0.2, compare_steps=10, mjx=False)
    assert result["nan_free"]
    assert lines() == ["robot check: holding the keyframe 0.2 s in C MuJoCo"]
