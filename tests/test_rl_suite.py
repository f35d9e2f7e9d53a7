"""The hard suite for closed-loop policies (:mod:`cpgjax.rl.suite`): the same cases as the
open-loop suite, and ``cpgjax eval RUN --suite hard`` on a ``cpgjax rl`` run."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("brax")

from cpgjax.cli import app  # noqa: E402
from cpgjax.experiments import hard_suite as H  # noqa: E402
from cpgjax.physics.engine import Engine  # noqa: E402
from cpgjax.physics.robot import load_robot  # noqa: E402
from cpgjax.rl import suite as S  # noqa: E402
from cpgjax.rl.env import EnvConfig  # noqa: E402


@pytest.fixture(scope="module")
def dog():
    return load_robot("ghostdog")


def test_the_zero_action_in_the_closed_loop_suite_is_the_open_loop_suite(dog):
    """The zero action is the open-loop gait (module cpgjax.rl.env): through the closed-loop
    suite every case gives the open-loop suite's outcome and distance (4 s episodes; the
    pushes at 3 s and 3.25 s land inside)."""
    rng = np.random.default_rng(0)
    eng = Engine(dog, "native", seconds=4.0)
    thetas = (0.3 * rng.standard_normal((2, eng.n_params))).astype(np.float32)
    open_loop = H.evaluate_open_loop(eng, thetas, H.hard_cases(dog))
    nominal = np.asarray(eng.rollout(thetas).distance)
    eng_open = eng
    cfg = EnvConfig(backend="native", contacts=False)
    rows = []
    for k in range(2):
        got = S.evaluate_policies(
            dog,
            cfg,
            thetas[k],
            lambda p: lambda obs, key: jnp.zeros((2 * 4,), jnp.float32) * p,
            jnp.zeros((1,)),
            seconds=4.0,
        )
        rows.append(got)
        np.testing.assert_allclose(got["nominal_distance"], nominal[k], atol=2e-3)
    assert [r["case"] for r in rows[0]["table"]] == [r["case"] for r in open_loop]
    for i, ref in enumerate(open_loop):
        dist = [rows[k]["table"][i]["distance"][0] for k in range(2)]
        surv = [rows[k]["table"][i]["survived"][0] for k in range(2)]
        assert surv == ref["survived"], ref["case"]
        np.testing.assert_allclose(dist, ref["distance"], atol=2e-2, err_msg=ref["case"])
    # the cases act: a slope and weak servos move the gait off its nominal distance, and
    # each push moves the torso toward its side as in the open-loop replay
    by = {r["case"]: r for r in rows[0]["table"]}
    for name in ("slope 10 deg uphill", "gain x0.7"):
        assert abs(by[name]["distance"][0] - rows[0]["nominal_distance"][0]) > 0.02, name
    calm_y = rows[0]["nominal_final"][0][1]
    for case in H.hard_cases(dog)[:4]:
        sign = np.sign(case.push.impulse[1])
        y = by[case.name]["final"][0][1]
        # 6 N s on 11.3 kg: 0.53 m/s sideways, in the 0.75-1 s left after the push
        assert sign * (y - calm_y) > 0.02, case.name
        ref = H.rollout_case(eng_open, thetas[:1], case).final[0]
        np.testing.assert_allclose(by[case.name]["final"][0], ref, atol=5e-3)
    eng_open.close()


def test_eval_suite_hard_on_an_rl_run(tmp_path, dog):
    out = tmp_path / "run"
    res = CliRunner().invoke(
        app,
        [
            "rl", "gallop", "--envs", "4", "--steps", "640", "--seconds", "0.5",
            "--unroll-length", "10", "--minibatches", "4", "--seeds", "2", "--backend",
            "native", "--no-video", "--no-figures", "--no-checkpoints", "--out", str(out),
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(app, ["eval", str(out), "--suite", "hard", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / H.SUITE_FILE).read_text())
    assert doc["closed_loop"] and doc["seeds"] == [0, 1]
    assert doc["hard_cases"] == 17 * 2 and len(doc["table"]) == 17
    assert doc["hard_survived"] == sum(sum(r["survived"]) for r in doc["table"])
    assert doc["cases"] == json.loads(json.dumps([c.to_dict() for c in H.hard_cases(dog)]))
    results = json.loads((out / "results.json").read_text())
    # the nominal column is each policy's own 10 s evaluation episode
    np.testing.assert_allclose(doc["nominal_distance"], results["distance_after"], atol=1e-5)
