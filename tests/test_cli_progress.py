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


def test_calibration_says_what_it_times(lines, tmp_path, monkeypatch):
    from cpgjax.physics import calibrate

    monkeypatch.setenv("CPGJAX_CACHE", str(tmp_path))

    class Robot:
        name = "ghostdog"

    def fake_measure(robot, backend):
        progress.note(f"  timing {backend}")  # what calibrate.measure prints per batch
        return [(16, 1e-5), (512, 2e-5)]

    calibrate.calibrated_models(Robot(), measure_fn=fake_measure)
    assert lines()[0].startswith("calibrating backend auto for ghostdog")
    assert lines()[1:] == ["  timing native", "  timing mjx"]
    calibrate.calibrated_models(Robot(), measure_fn=fake_measure)  # cached: silent
    assert len(lines()) == 3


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
    from cpgjax.physics.check import check_robot

    result = check_robot("ghostdog", seconds=0.2, compare_steps=10, mjx=False)
    assert result["nan_free"]
    assert lines() == ["robot check: holding the keyframe 0.2 s in C MuJoCo"]
