"""`cpgjax paper` machinery at toy size: every experiment runs end to end and the report
carries our numbers beside the paper's statements."""

import json

import numpy as np
import pytest

from cpgjax.experiments import claims, paper
from cpgjax.experiments import transfer as T
from cpgjax.physics import randomize
from cpgjax.physics.robot import load_robot


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    path = paper.run_paper(
        out, backend="native", trials=1, seconds=0.3, progress=False, video=False
    )
    return out, path.read_text(), json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_every_experiment_reports(report):
    out, text, summary = report
    for name in claims.EXPERIMENTS:
        assert f"## {name}" in text
        assert claims.PAPER[name] in text
        assert summary[name]["wall_s"] > 0
    assert (out / "gallop_returns.png").stat().st_size > 5000
    assert (out / "posture_limit_cycles.png").stat().st_size > 5000
    t = summary["transfer"]["result"]
    assert len(t["sets"]) == 7  # 3 reshaping + 2 x 2 posture runs
    assert set(t["variants"]) == {
        "as learned",
        "CPG frequency x2",
        "frequency x2, pitch amplitude 70 %",
    }
    sweep = summary["lr_sweep"]["result"]
    assert [s["lr"] for s in sweep["natural"]["summary"]] == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert "| paper | 0.5 | 5 |" in text


@pytest.mark.slow
def test_each_robot_and_learner_trains_as_one_batch(report, tmp_path):
    out, text, summary = report
    batches = {(b["task"], b["learner"]): b for b in summary["_batches"]}
    # 3 reshaping + 2 x 2 posture crawls; the gallop's 3 eNAC runs are the paper sweep's
    # alpha = 0.1 runs (same seeds and settings), so 3 + 2 x 25 - 3 = 50; PoWER alone
    assert {k: b["runs"] for k, b in batches.items()} == {
        ("crawl", "enac"): 7,
        ("gallop", "enac"): 50,
        ("gallop", "power"): 3,
    }
    assert batches[("crawl", "enac")]["rollouts_per_trial"] == 70
    # every run's TensorBoard stream, written as it trained: out/tb/<batch>/<run>, one a run
    from cpgjax.experiments import tblog

    for b in batches.values():
        runs = sorted(p for p in (out / "tb" / b["name"]).iterdir())
        assert len(runs) == b["runs"]
        assert all([s for s, _ in tblog.events(r)] == [1] for r in runs)
    crawl = {p.name for p in (out / "tb" / batches[("crawl", "enac")]["name"]).iterdir()}
    assert "enac_x01.05_seed0" in crawl and "enac_x01.08_seed11" in crawl
    assert "Every run of one robot and learner trained in one batch" in text
    shared = json.loads((out / "gallop_enac" / "results.json").read_text())
    assert shared["batch"]["name"] == batches[("gallop", "enac")]["name"]
    sweep = summary["lr_sweep"]["result"]["paper"]["runs"]
    same = [r for r in sweep if r["lr"] == 0.1 and r["seed"] in (0, 1, 2)]
    gallop = summary["gallop"]["result"]["enac"]["results"]
    assert [r["final_return"] for r in same] == [r[-1] for r in gallop["returns"]]
    # trained each part alone instead, the crawls come out the same
    alone = paper.run_paper(
        tmp_path,
        backend="native",
        trials=1,
        seconds=0.3,
        progress=False,
        video=False,
        joint=False,
        only=["reshaping", "posture"],
    )
    alone = json.loads((alone.parent / "summary.json").read_text())
    assert alone["_batches"] == []
    for a, b in (
        (alone["reshaping"]["result"]["results"], summary["reshaping"]["result"]["results"]),
        *(
            (
                alone["posture"]["result"]["parts"][x]["results"],
                summary["posture"]["result"]["parts"][x]["results"],
            )
            for x in ("1.03", "1.08")
        ),
    ):
        assert a["accepted_updates"] == b["accepted_updates"]
        assert a["initial_return"] == pytest.approx(b["initial_return"], rel=1e-6)
        np.testing.assert_allclose(a["distance_after"], b["distance_after"], rtol=1e-4, atol=1e-6)


def test_transfer_simulator_and_factors_change_the_physics():
    import mujoco  # after cpgjax, which picks the headless GL that the report's pictures need

    robot = load_robot("nao")
    p = T.other_simulator(robot)
    assert p.model.opt.timestep == pytest.approx(robot.model.opt.timestep / 2)
    assert p.n_substeps == 2 * robot.n_substeps
    assert p.model.opt.solver == mujoco.mjtSolver.mjSOL_CG and p.model.opt.iterations == 50
    # the other simulator's masses and friction are physics factors, applied per rollout
    f = randomize.fixed(robot.model.nbody, **T.OTHER_SIMULATOR_FACTORS)
    m = randomize.apply_native(p.model, randomize.take(f, 0))
    np.testing.assert_allclose(m.body_mass, 1.1 * robot.model.body_mass, rtol=1e-6)
    np.testing.assert_allclose(m.geom_friction[:, 0], 0.8 * 0.9, rtol=1e-6)
    # "friction 0.5" of the real-robot perturbations is the absolute sliding friction
    s = T.friction_scale(robot.model, 0.5)
    m = randomize.apply_native(robot.model, randomize.take(randomize.fixed(17, friction=s), 0))
    np.testing.assert_allclose(m.geom_friction[:, 0], 0.5, rtol=1e-6)
    # the original model is untouched
    assert robot.model.opt.timestep == pytest.approx(0.005)
    assert robot.model.body_mass[1] == p.model.body_mass[1]


def test_stance_swing_of_a_scripted_hop():
    robot = load_robot("ghostdog")
    q = np.tile(robot.qpos0, (100, 1))
    q[20:30, 2] += 0.2  # airborne for 10 control steps between two stances
    q[60:75, 2] += 0.2
    gait = paper.stance_swing(robot, q)
    dt = robot.control_dt
    assert gait["foot_rl"]["swing_s"] == pytest.approx(12.5 * dt)
    assert gait["foot_rl"]["stance_s"] == pytest.approx(30 * dt)


def test_unknown_experiment_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown experiment"):
        paper.run_paper(tmp_path, only=["canter"])


def test_clear_caches_drops_the_papers_engines():
    import cpgjax

    paper._ENGINES["probe"] = object()
    cpgjax.clear_caches()
    assert paper._ENGINES == {}
