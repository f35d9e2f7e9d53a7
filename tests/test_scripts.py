"""The scripted experiment runs of experiments/ work: each runs at a tiny size (one trial,
0.2 s episodes, one seed per condition, native MuJoCo) as ``python experiments/NAME.py``
would run it, exits 0 and writes its artefacts; a bad size is refused with status 2.

The scripts run in this process (``runpy``, as ``__main__``), in the order a researcher runs
them: the transfer test reads the crawls the reshaping and posture scripts wrote. Sharing the
process shares the compiled programs between scripts of the same robot and batch shape.
"""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "experiments"
TINY = ["--backend", "native", "--trials", "1", "--seconds", "0.2", "--seeds", "1"]
QUIET = ["--no-video", "--quiet"]
CRAWL_DIRS = ("reshaping", "posture_x0_1.03", "posture_x0_1.08")


def run_script(name: str, *args: str) -> int:
    """Run ``experiments/<name>.py`` with ``args`` as its command line; its exit status."""
    argv, path = sys.argv, list(sys.path)
    sys.argv = [str(SCRIPTS / f"{name}.py"), *args]
    sys.path.insert(0, str(SCRIPTS))
    try:
        runpy.run_path(str(SCRIPTS / f"{name}.py"), run_name="__main__")
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv, sys.path[:] = argv, path
    return 0


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("scripts")


@pytest.fixture(scope="module")
def crawls(out) -> Path:
    """The reshaping and posture scripts' runs (the transfer script needs them)."""
    assert run_script("reshaping_test", "--out", str(out), *TINY, *QUIET) == 0
    assert run_script("posture_test", "--out", str(out), *TINY, *QUIET) == 0
    return out


def test_reshaping_script_writes_its_run(crawls):
    doc = json.loads((crawls / "reshaping.json").read_text())
    res = doc["results"]
    assert res["seeds"] == [0] and res["trials_run"] == 1 and res["backend"] == "native"
    assert res["episode_seconds"] == pytest.approx(0.2)
    # the script's result is the run directory's results.json
    on_disk = json.loads((crawls / "reshaping" / "results.json").read_text())
    assert on_disk["distance_after"] == res["distance_after"]
    with np.load(crawls / "reshaping" / "params.npz") as z:
        assert z["thetas"].shape == (1, res["n_params"])
    assert (crawls / "reshaping" / "returns.png").stat().st_size > 5000


def test_posture_script_writes_both_postures(crawls):
    doc = json.loads((crawls / "posture.json").read_text())
    assert set(doc["parts"]) == {"1.03", "1.08"}
    for x0, part in doc["parts"].items():
        assert part["results"]["seeds"] == [10]
        assert part["results"]["config"]["target_spine_angle"] == float(x0)
    shift = doc["centre_shift_1.03_minus_1.08"]
    assert len(shift) == 4 and all(np.isfinite(v) for v in shift.values())
    assert (crawls / "posture_limit_cycles.png").stat().st_size > 5000


def test_transfer_script_moves_the_crawls_it_finds(crawls, capsys):
    before = {d: (crawls / d / "params.npz").stat().st_mtime_ns for d in CRAWL_DIRS}
    assert run_script("transfer_test", "--out", str(crawls), "--seconds", "0.2") == 0
    assert "moving the reshaping and posture crawls found in" in capsys.readouterr().out
    assert {d: (crawls / d / "params.npz").stat().st_mtime_ns for d in CRAWL_DIRS} == before
    doc = json.loads((crawls / "transfer.json").read_text())
    assert [s["source"] for s in doc["sets"]] == list(CRAWL_DIRS)
    # in the training simulator each crawl goes as far as its run measured after learning
    after = [
        json.loads((crawls / d / "results.json").read_text())["distance_after"][0]
        for d in CRAWL_DIRS
    ]
    np.testing.assert_allclose(doc["training_simulator_distance"], after, rtol=1e-5, atol=1e-7)
    assert len(doc["real_robot_variants"]) == 9
    for v in (*doc["variants"].values(), *doc["real_robot_variants"].values()):
        assert len(v["distance"]) == 3 and v["n_crawl"] == sum(v["crawls"])


def test_transfer_script_trains_the_crawls_it_needs_at_its_size(tmp_path, capsys):
    """Issue 31.6: without the reshaping and posture runs in --out, the script trains them
    first, at the size it was given, then moves them."""
    assert run_script("transfer_test", "--out", str(tmp_path), *TINY, *QUIET) == 0
    assert "reshaping and posture crawls not in" in capsys.readouterr().out
    for d in CRAWL_DIRS:
        res = json.loads((tmp_path / d / "results.json").read_text())
        assert res["trials_run"] == 1 and res["episode_seconds"] == pytest.approx(0.2)
        assert len(res["seeds"]) == 1
    doc = json.loads((tmp_path / "transfer.json").read_text())
    assert [s["source"] for s in doc["sets"]] == list(CRAWL_DIRS)


def test_gallop_script_trains_both_learners(out):
    assert run_script("gallop_enac_vs_power", "--out", str(out), *TINY, *QUIET) == 0
    doc = json.loads((out / "gallop.json").read_text())
    assert set(doc) == {"enac", "power"}
    for learner, part in doc.items():
        assert part["results"]["learner"] == learner and part["results"]["seeds"] == [0]
        assert len(part["stance_swing_after"]) == 1
    assert (out / "gallop_returns.png").stat().st_size > 5000


def test_lr_sweep_script_covers_the_grid(out):
    assert run_script("enac_lr_sweep", "--out", str(out), *TINY, *QUIET) == 0
    doc = json.loads((out / "lr_sweep.json").read_text())
    assert set(doc) == {"natural", "paper"}
    for feature in doc.values():
        assert [s["lr"] for s in feature["summary"]] == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert (out / "lr_sweep_paper" / "sweep.json").is_file()


def test_run_all_writes_the_report(tmp_path):
    code = run_script("run_all", "--out", str(tmp_path), *TINY, *QUIET, "--only", "reshaping")
    assert code == 0
    text = (tmp_path / "report.md").read_text()
    assert "## reshaping" in text
    assert json.loads((tmp_path / "summary.json").read_text())["reshaping"]["wall_s"] > 0


@pytest.mark.parametrize(
    ("args", "says"),
    [(["--trials", "0"], "--trials"), (["--seeds", "0"], "seeds"), (["--backend", "gpu"], "gpu")],
)
def test_a_bad_size_is_refused_before_anything_runs(tmp_path, capsys, args, says):
    out = tmp_path / "out"
    assert run_script("reshaping_test", "--out", str(out), *args) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1
    assert not out.exists()
