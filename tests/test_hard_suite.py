"""The hard suite (:mod:`cpgjax.experiments.hard_suite`): its cases, the push on native
MuJoCo against MJX's, and the open-loop evaluation on short episodes."""

import json
import math

import numpy as np
import pytest

from cpgjax.experiments import hard_suite as H
from cpgjax.physics import perturb
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot


@pytest.fixture(scope="module")
def dog():
    return load_robot("ghostdog")


@pytest.fixture(scope="module")
def cases(dog):
    return H.hard_cases(dog)


def test_the_cases(dog, cases):
    kinds = [c.kind for c in cases]
    assert [kinds.count(k) for k in H.KINDS] == [4, 4, 3, 6]
    assert len({c.name for c in cases}) == len(cases)
    pushes = [c.push for c in cases if c.kind == "push"]
    # 6 N s sideways (the GhostDog walks along +x: left is +y), both sides, two phases half
    # a 1.7 Hz cycle apart
    for p in pushes:
        np.testing.assert_allclose(np.abs(p.impulse), [0.0, 6.0, 0.0], atol=1e-12)
        assert p.duration == 0.1
    assert sorted(np.sign(p.impulse[1]) for p in pushes) == [-1, -1, 1, 1]
    assert sorted({p.time for p in pushes}) == pytest.approx([3.0, 3.0 + 0.5 / 1.7])
    slopes = [c for c in cases if c.kind == "slope"]
    assert all(c.incline == pytest.approx(math.radians(10)) for c in slopes)
    assert sorted(c.incline_heading for c in slopes) == pytest.approx(
        [-math.pi / 2, 0, math.pi / 2, math.pi]
    )
    assert [c.terrain for c in cases if c.kind == "rough"] == [
        "rough:0.03",
        "rough:0.03:1",
        "rough:0.03:2",
    ]
    # plain data: a closed-loop evaluator reads the same records
    again = json.loads(json.dumps([c.to_dict() for c in cases]))
    assert again[0]["push"]["impulse"][1] == 6.0 and again[-1]["physics"] == {"gain": 0.7}
    assert H.hard_cases(dog) == cases


def test_case_models(dog, cases):
    by = {c.name: c for c in cases}
    uphill = H.case_model(dog, by["slope 10 deg uphill"])
    g = np.asarray(uphill.opt.gravity)
    assert math.degrees(math.atan2(-g[0], -g[2])) == pytest.approx(10.0)
    heavy = H.case_model(dog, by["mass x1.2, friction x0.6"])
    np.testing.assert_allclose(heavy.body_mass[1:], 1.2 * dog.model.body_mass[1:], rtol=1e-6)
    np.testing.assert_allclose(
        heavy.geom_friction[:, 0], 0.6 * dog.model.geom_friction[:, 0], rtol=1e-6
    )
    rough = H.case_model(dog, by["rough 3 cm, ground 1"])
    assert rough.nhfield == 1 and rough.ngeom == dog.model.ngeom + 1
    assert H.case_model(dog, by["push left 6 N s at 3.00 s"]) is dog.model


def test_push_xfrc_delivers_the_impulse_on_the_root_body(dog, cases):
    """What a closed-loop evaluator adds to ``xfrc_applied``: 6 N s on the torso, over the
    0.1 s window (here not aligned with the 16 ms control steps), nothing elsewhere."""
    dt, nbody = dog.control_dt, dog.model.nbody
    for case in (c for c in cases if c.kind == "push"):
        frc = H.push_xfrc(case.push, 500, dt, nbody, dog.torso_body_id)
        np.testing.assert_allclose(frc.sum(axis=(0, 1))[:3] * dt, case.push.impulse, atol=1e-9)
        on = np.flatnonzero(np.abs(frc).sum(axis=(1, 2)) > 0)
        assert on[0] == int(case.push.time // dt) and len(on) in (7, 8)
        others = np.delete(frc, dog.torso_body_id, axis=1)
        assert not others.any() and not frc[..., 3:].any()
    assert not H.push_xfrc(None, 5, dt, nbody, 1).any()


def test_the_native_push_is_mjxs_push(dog):
    """A 6 N s push at 0.3 s of a 1 s episode: the torso lands where MJX's episode, which
    pushes inside its fused step, puts it (the two backends agree to 1e-5 m on flat
    ground), and far from where the unpushed gait goes."""
    seconds, t = 1.0, 0.3
    native = Engine(dog, "native", seconds=seconds)
    thetas = np.zeros((2, native.n_params), np.float32)
    thetas[1] = np.random.default_rng(0).normal(0, 0.5, native.n_params)
    j = perturb.lateral_impulse(H.PUSH_IMPULSE, dog.forward_axis)
    case = H.Case("push", "push", push=H.CasePush(t, 0.1, tuple(j)))
    pushed = H.rollout_case(native, thetas, case)
    calm = H.rollout_case(native, thetas, H.Case("calm", "push"))
    native.close()
    mjx = Engine(
        dog,
        "mjx",
        seconds=seconds,
        mjx_impl="jax",
        perturbation=perturb.Perturbation(H.PUSH_IMPULSE, t, 0.1),
    )
    res = mjx.rollout(thetas, record=True)
    final = np.asarray(res.trajectories["qpos"])[:, -1, :3]
    np.testing.assert_allclose(pushed.final, final, atol=1e-5)  # measured 8e-8 m
    np.testing.assert_allclose(pushed.distance, res.distance, atol=1e-5)
    # 6 N s on 11.3 kg: 0.53 m/s sideways, left (+y); measured 0.08-0.13 m by the end
    assert np.all(pushed.final[:, 1] - calm.final[:, 1] > 0.05)


@pytest.fixture(scope="module")
def short_suite(dog):
    """The unlearned gait in every case, 4 s episodes (the pushes at 3 s land inside)."""
    eng = Engine(dog, "native", seconds=4.0)
    th = np.zeros((1, eng.n_params), np.float32)
    table = H.evaluate_open_loop(eng, th, H.hard_cases(dog))
    nominal = eng.rollout(th)
    eng.close()
    return table, nominal


def test_evaluate_open_loop_on_short_episodes(short_suite):
    table, nominal = short_suite
    by = {r["case"]: r for r in table}
    assert len(table) == 17 and all(len(r["distance"]) == 1 for r in table)
    # uphill the unlearned gallop slides back and falls; downhill it goes on
    assert by["slope 10 deg uphill"]["distance"][0] < 0.0
    assert by["slope 10 deg downhill"]["survived"] == [True]
    # the weak servos shorten the stride; bumps and pushes change the distance
    assert by["gain x0.7"]["distance"][0] < 0.6 * float(nominal.distance[0])
    for name in ("rough 3 cm, ground 1", "push left 6 N s at 3.00 s"):
        assert abs(by[name]["distance"][0] - float(nominal.distance[0])) > 0.01, name
    s = H.summarize(table)
    assert s["hard_cases"] == 17
    assert s["hard_survived"] == sum(r["survived"][0] for r in table)
    assert sum(v["cases"] for v in s["per_kind"].values()) == 17


def test_evaluate_open_loop_refuses_what_it_cannot_replay(dog):
    mjx = Engine(dog, "mjx", seconds=0.1, mjx_impl="jax")
    with pytest.raises(ValueError, match="native engine"):
        H.evaluate_open_loop(mjx, np.zeros((1, mjx.n_params)), [])
    from cpgjax.physics.terrain import terrain_model

    other = Engine(dog, "native", seconds=0.1, model=terrain_model(dog, "rough:0.03"))
    with pytest.raises(ValueError, match="robot's own model"):
        H.evaluate_open_loop(other, np.zeros((1, other.n_params)), [])
    other.close()


def test_eval_suite_hard_on_a_trained_run(dog, tmp_path):
    from typer.testing import CliRunner

    from cpgjax.cli import app

    def cli(*argv):
        return CliRunner().invoke(app, list(argv))

    out = tmp_path / "run"
    cheap = ["--seconds", "1", "--trials", "2", "--rollouts", "2", "--backend", "native"]
    res = cli(
        "train",
        "gallop",
        "--learner",
        "power",
        *cheap,
        "--no-figures",
        "--no-video",
        "--out",
        str(out),
    )
    assert res.exit_code == 0, res.output
    res = cli("eval", str(out), "--suite", "hard", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads((out / H.SUITE_FILE).read_text())
    assert doc["hard_cases"] == 17 and len(doc["table"]) == 17
    assert doc["hard_survived"] == sum(r["survived"][0] for r in doc["table"])
    assert doc["cases"] == json.loads(json.dumps([c.to_dict() for c in H.hard_cases(dog)]))
    # the nominal column is the learned gait's own 10 s episode
    with np.load(out / "params.npz") as z:
        thetas = z["thetas"]
    eng = Engine(dog, "native", seconds=10.0)
    np.testing.assert_allclose(doc["nominal_distance"], eng.rollout(thetas).distance, atol=1e-6)
    eng.close()
    res = cli("eval", str(out), "--suite", "hard", "--terrain", "rough:0.03")
    assert res.exit_code == 2 and "drop --terrain" in res.stderr
