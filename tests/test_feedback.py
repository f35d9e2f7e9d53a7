"""Contact feedback (touchdown phase resetting) and perturbations (docs/design.md §9).

MJX on a CPU compiles for 20-60 s, so every MJX episode here comes from one compiled, vmapped
call (the ``drop`` fixture): a 0.3 s GhostDog episode that starts 5 cm above the floor, over
three feedback gains, a lateral push during the fall and a tilted gravity.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from cpgjax.physics import engine as engine_mod
from cpgjax.physics import episode as ep
from cpgjax.physics import feedback as fbm
from cpgjax.physics import perturb
from cpgjax.physics.engine import Engine, resolve_backend
from cpgjax.physics.robot import load_robot
from cpgjax.training.config import ConfigError, TrainConfig

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
DROP = 0.05  # m above the keyframe
SECONDS = 0.3
PUSH_S = 0.048  # 3 control steps of 16 ms, all before the landing
IMPULSE = 2.0  # N s
INCLINE = math.radians(5.0)
GAINS = [0.0, 0.5, 1.0, 0.0, 0.0]
PUSHED, INCLINED = 3, 4  # cases of the drop batch


@pytest.fixture(scope="module")
def dog():
    return load_robot("ghostdog")


@pytest.fixture(scope="module")
def fb_engine(dog):
    return Engine(dog, "mjx", seconds=SECONDS, feedback="phase-reset")


def _raised_data(engine, height=DROP):
    d = engine.initial_data()
    d.qpos[2] += height
    mujoco.mj_forward(engine.model, d)
    return d


@pytest.fixture(scope="module")
def drop(fb_engine, dog):
    """Recorded trajectories (numpy, leading axis = case) of the dropped GhostDog, theta = 0:
    gains 0, 0.5, 1 on flat ground; gain 0 with a push; gain 0 on a 5 degree incline."""
    mjx = ep.import_mjx()
    spec, mjx_model, _ = fb_engine.episode_parts()
    data0 = mjx.put_data(fb_engine.model, _raised_data(fb_engine))
    left = perturb.lateral_impulse(1.0, dog.forward_axis)
    impulses = np.zeros((len(GAINS), 3), np.float32)
    impulses[PUSHED] = IMPULSE * left
    g = perturb.gravity_magnitude(dog.model)
    gravity = np.tile(np.asarray(dog.model.opt.gravity, np.float32), (len(GAINS), 1))
    gravity[INCLINED] = perturb.slope_gravity(INCLINE, 0.0, dog.forward_axis, g)
    theta = jnp.zeros((fb_engine.n_params,), jnp.float32)

    def one(gain, impulse, grav):
        s = spec._replace(
            feedback=spec.feedback._replace(gain=gain),
            push=perturb.Push(0.0, PUSH_S, impulse, dog.torso_body_id),
        )
        m = perturb.with_gravity(mjx_model, grav)
        return ep.mjx_episode(s, m, data0, theta, record=True)._replace(final=None)

    raw = jax.jit(jax.vmap(one))(jnp.asarray(GAINS, jnp.float32), impulses, gravity)
    return jax.tree_util.tree_map(np.asarray, raw.traj)


def _wrap(x):
    return np.pi - np.mod(np.pi - x, 2 * np.pi)


def _open_loop_phases(engine):
    weights = jnp.zeros((len(engine.robot.learned_rows), engine.n_basis), jnp.float32)
    _, phases = fbm._open_loop(
        engine.ctrl_params,
        engine.ctrl_state0,
        weights,
        engine.spec.dt,
        engine.n_steps,
        engine.spec.substeps,
    )
    return np.asarray(phases)


def _com_velocity(model, qpos, qvel, body):
    """Velocity (3,) of the centre of mass of ``body``'s subtree (native MuJoCo)."""
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, d)
    mujoco.mj_subtreeVel(model, d)
    return d.subtree_linvel[body].copy()


# ------------------------------------------------------------------ the touchdown detector


def test_touchdown_needs_min_air_steps_off_the_ground():
    contact = np.array([1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 1], bool)[:, None]
    air = fbm.initial_air(contact[0], 3)
    touches = []
    for c in contact:
        t, air = fbm.touchdown(air, c, 3)
        touches.append(bool(t[0]))
    # 2 steps off (a bounce) and the first step of contact do not count; 3 and 4 steps do
    assert np.flatnonzero(touches).tolist() == [8, 14]
    # a foot that starts in the air registers its first contact
    air = fbm.initial_air(np.array([False]), 3)
    assert bool(fbm.touchdown(air, np.array([True]), 3)[0][0])


def test_foot_contacts_need_an_active_contact_with_the_ground():
    foot = np.array([-1, 0, 1, -1])  # geom 0 floor, 1 and 2 feet, 3 a knee
    ground = np.array([True, False, False, False])
    geom = np.array([[0, 1], [2, 0], [0, 3], [1, 2]])
    dist = np.array([-1e-3, 2e-3, -1e-3, -1e-3])
    margin = np.zeros(4)
    # foot 0 touches the floor; foot 1 is 2 mm above it; a knee contact and a foot-foot
    # contact are no foot's ground contact
    assert fbm.foot_contacts(foot, ground, 2, geom, dist, margin).tolist() == [True, False]
    dist[1] = -1e-4
    assert fbm.foot_contacts(foot, ground, 2, geom, dist, margin).tolist() == [True, True]


def test_a_drop_registers_one_touchdown_per_foot_on_both_detectors(drop, fb_engine, dog):
    contact, touch = drop["contact"][0], drop["touchdown"][0]
    assert not contact[0].any(), "the feet start in the air"
    land = contact.argmax(axis=0)
    fall = math.sqrt(2 * DROP / 9.81) / dog.control_dt  # control steps of free fall
    assert (land >= 0.6 * fall).all() and (land <= 1.2 * fall + 1).all(), (land, fall)
    assert (touch.sum(axis=0) == 1).all(), touch.astype(int).T
    assert (touch.argmax(axis=0) == land).all()
    # native MuJoCo, same controls, same detector: the same landing step (+-1)
    m, d = fb_engine.model, _raised_data(fb_engine)
    ctrl, _ = fb_engine.controls(np.zeros((1, fb_engine.n_params), np.float32))
    fb = fb_engine.spec.feedback
    air = fbm.initial_air(
        fbm.foot_contacts(fb.foot_of_geom, fb.ground_geom, 4, *fbm.native_contact_list(d)),
        fb.min_air_steps,
    )
    native_touch = []
    for t in range(fb_engine.n_steps):
        d.ctrl[:] = ctrl[0, t]
        mujoco.mj_step(m, d, nstep=dog.n_substeps)
        c = fbm.foot_contacts(fb.foot_of_geom, fb.ground_geom, 4, *fbm.native_contact_list(d))
        td, air = fbm.touchdown(air, c, fb.min_air_steps)
        native_touch.append(td)
    native_touch = np.asarray(native_touch)
    assert (native_touch.sum(axis=0) == 1).all()
    assert np.abs(native_touch.argmax(axis=0) - land).max() <= 1


# ------------------------------------------------------------------ the phase reset


def test_phase_reset_pulls_the_phase_toward_phase_reset_at_touchdown(drop, fb_engine):
    fb = fb_engine.spec.feedback
    ref, pr = fb.ref_cell, fb.phase_reset
    for case, gain in ((1, 0.5), (2, 1.0)):
        before, after = drop["phase"][case], drop["phase_after_feedback"][case]
        touch = drop["touchdown"][case]
        quiet = ~touch.any(axis=1)
        assert quiet.sum() >= 10 and np.array_equal(before[quiet], after[quiet])
        for t, k in zip(*np.nonzero(touch), strict=True):
            err_before = _wrap(pr[k] - before[t, ref[k]])
            err_after = _wrap(pr[k] - after[t, ref[k]])
            assert abs(err_before) > 0.5, "the set phase is far from the phase at landing"
            assert err_after == pytest.approx((1 - gain) * err_before, abs=1e-5)
    # the reset changes what the legs do afterwards
    assert np.abs(drop["targets"][2] - drop["targets"][0]).max() > 1e-2


def test_gain_zero_phases_equal_the_open_loop_cpg_exactly(drop, fb_engine):
    open_loop = _open_loop_phases(fb_engine)
    assert drop["touchdown"][0].any()
    assert np.array_equal(drop["phase"][0], open_loop)
    assert np.array_equal(drop["phase_after_feedback"][0], open_loop)


def test_reset_phase_rule():
    fb = fbm.FeedbackSpec(
        foot_of_geom=np.zeros(1, np.int32),
        ground_geom=np.zeros(1, bool),
        ref_cell=np.array([0, 1], np.int32),
        cell_mask=np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),  # foot 0 moves cells 0 and 2
        phase_reset=np.array([0.5, 1.0]),
        gain=1.0,
        min_air_steps=1,
    )
    phase = jnp.asarray([100.0, 3.0, 101.0], jnp.float32)  # unwrapped, far past 2 pi
    out = np.asarray(fbm.reset_phase(phase, jnp.asarray([True, False]), fb))
    assert _wrap(out[0] - 0.5) == pytest.approx(0.0, abs=1e-5)
    assert abs(out[0] - 100.0) <= np.pi + 1e-5, "the shortest way round"
    assert out[2] - out[0] == pytest.approx(1.0, abs=1e-5), "the foot's cells move together"
    assert out[1] == 3.0, "a foot without touchdown is not reset"
    half = np.asarray(fbm.reset_phase(phase, jnp.asarray([True, True]), fb._replace(gain=0.5)))
    assert _wrap(half[1] - 1.0) == pytest.approx(0.5 * _wrap(3.0 - 1.0), abs=1e-5)
    zero = fbm.reset_phase(phase, jnp.asarray([True, True]), fb._replace(gain=0.0))
    assert np.array_equal(np.asarray(zero), np.asarray(phase))


@pytest.mark.parametrize("name", ["ghostdog", "nao"])
def test_measured_phase_reset_is_a_locked_touchdown_phase(name, dog):
    robot = dog if name == "ghostdog" else load_robot(name)
    params = robot.controller_params()
    spec, info = fbm.build(robot, params, robot.controller_init(params), gain=1.0, n_basis=50)
    assert [f["phase_reset_from"] for f in info["feet"]] == ["measured"] * 4
    # a random phase at touchdown would give R ~ 1/sqrt(n) ~ 0.3; the detector finds the gait
    assert all(f["measured_spread_R"] > 0.7 for f in info["feet"]), info
    assert all(f["touchdowns_measured"] >= fbm.MIN_TOUCHDOWNS for f in info["feet"])
    assert np.all((spec.phase_reset >= 0) & (spec.phase_reset < 2 * np.pi))


def _dog_copy(tmp_path, edit):
    d = tmp_path / "dog"
    d.mkdir()
    shutil.copy(ROBOTS / "ghostdog" / "ghostdog.xml", d / "ghostdog.xml")
    (d / "robot.toml").write_text(edit((ROBOTS / "ghostdog" / "robot.toml").read_text()))
    return d / "robot.toml"


def test_a_spec_phase_reset_is_used_as_given(tmp_path):
    spec = _dog_copy(tmp_path, lambda s: s.replace("cells = [", "phase_reset = 1.25\ncells = ["))
    robot = load_robot(spec)
    params = robot.controller_params()
    fb, info = fbm.build(robot, params, robot.controller_init(params), gain=0.3, n_basis=50)
    assert fb.phase_reset.tolist() == [1.25] * 4
    assert [f["phase_reset_from"] for f in info["feet"]] == ["spec"] * 4
    assert fb.gain == 0.3 and fb.min_air_steps == 10  # 0.15 s of 16 ms steps


def test_feedback_without_feet_is_refused(tmp_path):
    spec = _dog_copy(tmp_path, lambda s: s[: s.index("# Feet for contact feedback")])
    robot = load_robot(spec)
    assert robot.feet == ()
    with pytest.raises(ValueError, match=r"robot 'ghostdog' has none: add \[\[feet\]\]"):
        Engine(robot, "mjx", seconds=0.05, feedback="phase-reset")


@pytest.mark.parametrize(
    "edit, match",
    [
        (('geom = "foot_fl"', 'geom = "paw"'), r"geom 'paw' is not in ghostdog\.xml; geoms: "),
        (("cells = [2]", "cells = [1]"), r"cell 1 is already reset by \[\[feet\]\] 'foot_fl'"),
        (("cells = [4]", "cells = [5]"), r"cell 5 is out of range: gait 'gallop' has cells 1..4"),
        (('geom = "foot_fl"', 'geom = "foot_fl"\nbody = "tibia_fl"'), "exactly one of"),
        (('geom = "foot_fl"', 'geom = "femur_fl"'), "no collidable geom"),
    ],
)
def test_bad_feet_are_refused(tmp_path, edit, match):
    spec = _dog_copy(tmp_path, lambda s: s.replace(*edit, 1))
    with pytest.raises(ValueError, match=match):
        load_robot(spec)


# ------------------------------------------------------------------ backends


def test_native_refuses_feedback_and_pushes(dog, fb_engine):
    with pytest.raises(ValueError, match="only valid for open-loop controllers"):
        Engine(dog, "native", feedback="phase-reset")
    with pytest.raises(ValueError, match="a push is applied inside the MJX step"):
        Engine(dog, "native", perturbation=perturb.Perturbation(push_impulse=1.0))
    with pytest.raises(ValueError, match="only valid for open-loop controllers"):
        fb_engine.twin("native")
    with pytest.raises(ValueError, match="unknown feedback 'reflex'; use one of phase-reset"):
        Engine(dog, "mjx", feedback="reflex")
    with pytest.raises(ValueError, match=r"feedback gain must be in \(0, 1\]"):
        Engine(dog, "mjx", feedback="phase-reset", feedback_gain=1.5)


def test_auto_picks_mjx_for_feedback(dog, monkeypatch):
    monkeypatch.setattr(engine_mod, "accelerator_available", lambda: False)
    assert resolve_backend("auto", dog, 10) == "native"
    assert resolve_backend("auto", dog, 10, needs_mjx="a feedback controller") == "mjx"
    e = Engine(dog, "auto", seconds=0.05, feedback="phase-reset")
    assert e.backend == "mjx" and "feedback" in e.auto_decision["reason"]
    assert not e.open_loop and e.feedback_info["gain"] == 1.0
    pushed = Engine(dog, "auto", seconds=0.05, perturbation=perturb.Perturbation(push_impulse=1))
    assert pushed.backend == "mjx" and pushed.feedback is None
    assert Engine(dog, "auto", seconds=0.05).backend == "native"


def test_feedback_off_keeps_the_open_loop_episode(dog, monkeypatch):
    e = Engine(dog, "mjx", seconds=0.05)
    assert e.spec.feedback is None and e.spec.push is None and e.open_loop
    assert e.model is dog.model, "no perturbation: the robot's own model"

    def refuse(*a, **k):
        raise AssertionError("the open-loop episode went through the perturbed step")

    monkeypatch.setattr(ep, "_perturbed_episode", refuse)
    spec, m, d0 = e.episode_parts()
    out = jax.eval_shape(lambda th: ep.mjx_episode(spec, m, d0, th), jnp.zeros(e.n_params))
    assert out.diverged.shape == ()


# ------------------------------------------------------------------ perturbations


def test_push_changes_the_velocity_by_impulse_over_mass(drop, dog):
    end = round(PUSH_S / dog.control_dt) - 1  # last control step of the push, in the air
    assert not drop["contact"][PUSHED][: end + 1].any()
    root = dog.torso_body_id
    mass = float(dog.model.body_subtreemass[root])
    left = perturb.lateral_impulse(1.0, dog.forward_axis)
    com = [
        _com_velocity(dog.model, drop["qpos"][c][end], drop["qvel"][c][end], root)
        for c in (0, PUSHED)
    ]
    dv = com[1] - com[0]
    assert dv @ left == pytest.approx(IMPULSE / mass, rel=2e-3)
    assert abs(dv[2]) < 1e-3 * IMPULSE / mass
    root_dv = (drop["qvel"][PUSHED][end, :3] - drop["qvel"][0][end, :3]) @ left
    assert root_dv == pytest.approx(IMPULSE / mass, rel=0.3)


def test_push_force_delivers_the_impulse_exactly():
    dt = 0.016
    for t0, dur in ((0.0, 0.048), (0.0371, 0.1), (1.005, 0.003)):
        push = perturb.Push(t0, dur, np.array([0.0, 2.0, 0.0]), body=1)
        total = sum(perturb.push_force(push, k, dt) * dt for k in range(200))
        assert total == pytest.approx([0.0, 2.0, 0.0], abs=1e-9)
        frc = perturb.xfrc(3, push, perturb.push_force(push, int(t0 / dt), dt))
        assert frc.shape == (3, 6) and not frc[[0, 2]].any() and not frc[1, 3:].any()


def test_incline_tilts_gravity(dog, drop):
    flat = Engine(dog, "native", seconds=0.05)
    assert flat.model is dog.model
    e = Engine(dog, "native", seconds=0.05, perturbation=perturb.Perturbation(incline=INCLINE))
    g = np.asarray(e.model.opt.gravity)
    assert g == pytest.approx(9.81 * np.array([-math.sin(INCLINE), 0, -math.cos(INCLINE)]))
    assert np.asarray(dog.model.opt.gravity) == pytest.approx([0, 0, -9.81]), "robot untouched"
    side = perturb.slope_gravity(INCLINE, math.pi / 2, dog.forward_axis)
    assert side == pytest.approx(9.81 * np.array([0, -math.sin(INCLINE), -math.cos(INCLINE)]))
    # MJX with a traced gravity: in the air, the centre of mass accelerates along g
    end = 3
    assert not drop["contact"][INCLINED][: end + 1].any()
    root = dog.torso_body_id
    com = [
        _com_velocity(dog.model, drop["qpos"][c][end], drop["qvel"][c][end], root)
        for c in (0, INCLINED)
    ]
    t = (end + 1) * dog.control_dt
    assert com[1] - com[0] == pytest.approx((g - [0, 0, -9.81]) * t, abs=1e-4)


def test_bad_perturbations_are_refused(dog):
    with pytest.raises(ValueError, match="push_duration must be > 0"):
        Engine(dog, "mjx", perturbation=perturb.Perturbation(push_impulse=1, push_duration=0))
    with pytest.raises(ValueError, match="incline must be within"):
        Engine(dog, "native", perturbation=perturb.Perturbation(incline=2.0))


# ------------------------------------------------------------------ the run setting


def test_train_config_validates_feedback():
    def refused(**kw):
        with pytest.raises(ConfigError) as exc:
            TrainConfig(**kw).validate()
        return exc.value.cli_message()

    assert refused(feedback="reflex") == "unknown --feedback 'reflex'; use one of phase-reset"
    for gain in (0.0, -0.5, 1.5, math.nan):
        msg = refused(feedback="phase-reset", feedback_gain=gain)
        assert msg.startswith("--feedback-gain must be in (0, 1]")
    assert "only with --feedback" in refused(feedback_gain=0.5)
    assert refused(feedback="phase-reset", backend="native").startswith(
        "--feedback needs the MJX backend"
    )
    cfg = TrainConfig(feedback="phase-reset").resolved()
    assert cfg.feedback_gain == 1.0
    assert TrainConfig().resolved().feedback_gain is None


# ------------------------------------------------------------------ the study's trials


def test_perturbation_trial_plan(dog):
    from cpgjax.experiments import perturbation as P

    e = Engine(dog, "native", seconds=10.0)
    kw = dict(trials=6, impulse=3.0, push_duration=0.1, incline_deg=5.0)
    plan = P.trial_plan(e, seed=0, **kw)
    kinds = np.asarray(plan["kind"])
    assert kinds.tolist() == ["nominal"] + ["push"] * 6 + ["incline"] * 6
    push, slope = kinds == "push", kinds == "incline"
    period = 1 / 1.7
    t = plan["push_time"][push]
    assert (t >= P.PUSH_SETTLE_S).all() and (t < P.PUSH_SETTLE_S + period).all()
    assert len(set(np.round(t, 6))) == 6, "random phases"
    left = perturb.lateral_impulse(1.0, dog.forward_axis)
    assert (plan["impulse"][push] @ left).tolist() == [3.0, -3.0] * 3
    assert not plan["impulse"][~push].any()
    g = plan["gravity"]
    tilt = np.degrees(np.arccos(-g[:, 2] / np.linalg.norm(g, axis=1)))
    assert tilt[slope] == pytest.approx([5.0] * 6) and tilt[~slope] == pytest.approx(0.0, abs=1e-6)
    headings = np.arctan2(-g[slope, 1], -g[slope, 0])
    assert np.sort(np.mod(headings, 2 * np.pi)) == pytest.approx(2 * np.pi * np.arange(6) / 6)
    again = P.trial_plan(e, seed=0, **kw)
    assert np.array_equal(again["push_time"], plan["push_time"]), "a paired plan per seed"
    assert not np.array_equal(P.trial_plan(e, seed=1, **kw)["push_time"], plan["push_time"])
    with pytest.raises(ValueError, match="end before the pushes"):
        P.trial_plan(Engine(dog, "native", seconds=2.0), seed=0, **kw)

    res = {
        "survived": np.array([[1, 1, 0, 1, 1], [1, 0, 0, 1, 0]], bool),
        "distance": np.array([[1.0, 2.0, 9.0, 3.0, 4.0], [1.0, 9.0, 9.0, 5.0, 9.0]]),
    }
    small = {"kind": ["nominal", "push", "push", "incline", "incline"]}
    s = P.summarize(small, res)
    assert s["push"]["survival_rate"] == pytest.approx(0.25)  # seeds: 1/2 and 0/2
    assert (s["push"]["survived"], s["push"]["of"]) == (1, 4)
    assert s["incline"]["survival_rate"] == pytest.approx(0.75)
    assert s["incline"]["mean_distance_survivors_m"] == pytest.approx(4.0)  # 3, 4, 5


# ------------------------------------------------------------------ transfer of a feedback run


def test_transfer_evaluates_a_feedback_run_on_mjx_with_its_reset(tmp_path, fb_engine, dog):
    """A run trained with phase resetting is evaluated under the same closed-loop controller
    on MJX (the native backend cannot run it): the nominal cell equals the nominal rollout, a
    lighter robot differs, and a native engine is refused."""
    import json

    from cpgjax.experiments import transfer as T
    from cpgjax.experiments.runs import write_results
    from cpgjax.training.trainer import Trainer

    run = tmp_path / "run"
    cfg = TrainConfig(task="gallop", learner="power", n_trials=1, backend="mjx")
    cfg = cfg.replace(seconds=SECONDS, feedback="phase-reset")
    # the host loop: one trial needs no on-device program (a second MJX compilation)
    result = Trainer(cfg, fb_engine, on_device=False).run(seeds=[0])
    write_results(result, fb_engine, run, figures=False, video=False)
    doc = T.run_transfer(run, "mass=0.7,1", engine=fb_engine)
    assert doc["evaluated_on"] == "mjx" and doc["feedback"] == "phase-reset"
    assert doc["feedback_gain"] == fbm.DEFAULT_GAIN
    dist = np.asarray(doc["distance"])  # mass x seeds
    assert dist.shape == (2, 1)
    np.testing.assert_array_equal(dist[1], doc["nominal"]["distance"])
    assert not np.allclose(dist[0], doc["nominal"]["distance"])
    assert json.loads((run / "transfer.json").read_text())["evaluated_on"] == "mjx"
    with pytest.raises(ValueError, match="must be a mjx engine .* contact feedback"):
        T.run_transfer(
            run, "mass=1", out=tmp_path / "o", engine=Engine(dog, "native", seconds=SECONDS)
        )
    assert not (tmp_path / "o").exists()
