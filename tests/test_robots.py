"""Robots: every spec in robots/ loads, holds its keyframe and steps in MuJoCo and MJX, MJX
agrees with C, the unlearned gait stays up for an episode, and bad specs fail clearly.

MJX on a CPU runs ~2-7 k steps/s after a ~10-20 s compilation, so each robot's MJX chunk
(N_MJX physics steps, controls given per step) is compiled once in a module-scoped fixture
and reused for the hold and the gait comparisons.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from cpgjax.bringup.check import baseline_rollout, import_mjx
from cpgjax.physics import robot as robot_mod
from cpgjax.physics.robot import ROBOTS_DIR, list_robots, load_robot, spine_angle, torso_pose

ROBOTS = list_robots()
N_MJX = 100  # physics steps per MJX comparison
#: Max |qpos_mjx - qpos_c| after N_MJX steps (MJX in float32; measured <= 5e-6 at 200 steps).
MJX_QPOS_TOL = 1e-4
#: The unlearned gait's torso must stay above this height for the whole episode (m); the
#: keyframe heights are 0.165 (nao) and 0.272 (ghostdog), measured minima 0.156 and 0.227.
MIN_TORSO_HEIGHT = {"nao": 0.13, "ghostdog": 0.19}
#: The NAO keyframe's spine-line angle at rest (measured 1.029 rad) and the unlearned gait's
#: mean (measured 1.056): the gait's mean lies between the posture targets x0 = 1.03 and 1.08,
#: within reach of the reward's angle term (sigma 0.02; robots/nao/robot.toml).
NAO_KEYFRAME_SPINE = 1.03
NAO_GAIT_SPINE = 1.055


def test_bundled_robots_present():
    assert {"nao", "ghostdog"} <= set(ROBOTS)


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ROBOTS}


@pytest.fixture(scope="module")
def mjx_runs(robots):
    """Per robot: a compiled MJX scan of N_MJX steps, fed one ctrl row per physics step."""
    mjx = import_mjx()
    out = {}
    for name, r in robots.items():
        m = r.model
        mx = mjx.put_model(m)
        dx0 = mjx.put_data(m, r.make_data())

        def chunk(dx, ctrl, mx=mx):
            def body(dx, u):
                dx = mjx.step(mx, dx.replace(ctrl=u))
                return dx, dx.qpos

            return jax.lax.scan(body, dx, ctrl)

        out[name] = (jax.jit(chunk), dx0)
    return out


@pytest.fixture(scope="module")
def baselines(robots):
    return {name: baseline_rollout(r, seconds=10.0) for name, r in robots.items()}


def _c_run(r, ctrl_rows, contacts=False):
    m = r.model
    d = r.make_data()
    qs, ncon = [], []
    for u in ctrl_rows:
        d.ctrl[:] = u
        mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
        ncon.append(d.ncon)
    return (np.asarray(qs), np.asarray(ncon)) if contacts else np.asarray(qs)


def _hold_rows(r, n=N_MJX):
    return np.broadcast_to(r.ctrl0, (n, r.model.nu))


def _gait_rows(r, rollout, n=N_MJX):
    """The first n physics-step ctrl rows of a recorded (control-rate) rollout."""
    return np.repeat(rollout.ctrl, r.n_substeps, axis=0)[:n]


# --- loading -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_loads_consistently(robots, name):
    r = robots[name]
    m = r.model
    assert r.name == name
    assert r.qpos0.shape == (m.nq,) and r.qvel0.shape == (m.nv,) and r.ctrl0.shape == (m.nu,)
    assert r.act0.shape == (m.na,)
    # torso = free-joint root: qpos[0:7]
    assert m.body_parentid[r.torso_body_id] == 0
    assert m.jnt_type[m.body_jntadr[r.torso_body_id]] == mujoco.mjtJoint.mjJNT_FREE
    assert m.jnt_qposadr[m.body_jntadr[r.torso_body_id]] == 0
    assert r.n_substeps * m.opt.timestep == pytest.approx(r.control_dt)
    # controller map: J + F targets, each a distinct actuator
    params = r.controller_params()
    n_targets = len(r.joint_names) + len(r.follower_names)
    assert r.ctrl_index.shape == (n_targets,) and len(set(r.ctrl_index.tolist())) == n_targets
    assert (
        r.n_params()
        == len(r.learned_rows) * 50
        == int(np.asarray(params.weight_row).max() + 1) * int(params.dmp.centers.shape[0])
    )
    np.testing.assert_allclose(r.initial_phases(), r.gait.target_phases())
    assert r.n_steps() == round(r.episode_seconds / r.control_dt)
    # the targets at y = 0 are the keyframe ctrl (the episode starts at rest)
    ctrl = r.ctrl_from_targets(np.concatenate([r.offset, r.follower_offset]))
    np.testing.assert_allclose(ctrl, r.ctrl0, atol=1e-6)
    with pytest.raises(ValueError, match="read-only"):
        r.qpos0[0] = 1.0


def test_bundled_maps():
    nao = load_robot("nao")
    assert nao.gait.name == "crawl8" and nao.reward_kind == "crawl"
    assert nao.learned_rows == ("shoulder_pitch", "shoulder_roll", "hip_pitch", "hip_roll")
    assert nao.n_params() == 200 and nao.target_spine_angle == 1.05
    assert set(nao.follower_names) == {"LElbowRoll", "RElbowRoll"}
    assert nao.ascending_freq == nao.descending_freq == 1.0
    dog = load_robot(ROBOTS_DIR / "ghostdog" / "robot.toml")  # by path
    assert dog.gait.name == "gallop" and dog.reward_kind == "gallop"
    assert dog.learned_rows == ("front_hip", "rear_hip") and dog.ascending_freq == 1.7
    assert dog.n_substeps == 4 and dog.spine_axis is None


# --- holding the keyframe: C and MJX -------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_keyframe_holds_in_c(robots, name):
    r = robots[name]
    d = r.make_data()
    z0 = d.qpos[2]
    mujoco.mj_step(r.model, d, nstep=int(round(2.0 / r.model.opt.timestep)))
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert abs(d.qpos[2] - z0) < 0.005
    assert np.abs(d.qvel).max() < 0.05  # at rest


@pytest.mark.parametrize("name", ROBOTS)
def test_mjx_hold_matches_c(robots, mjx_runs, name):
    r = robots[name]
    run, dx0 = mjx_runs[name]
    rows = _hold_rows(r)
    _, q_mjx = run(dx0, jnp.asarray(rows, dx0.qpos.dtype))
    q_mjx = np.asarray(q_mjx, np.float64)
    assert np.isfinite(q_mjx).all()
    q_c = _c_run(r, rows)
    err = np.abs(q_mjx[-1] - q_c[-1]).max()
    assert err < MJX_QPOS_TOL, f"{name}: MJX vs C qpos error {err:.2e} after {N_MJX} steps"


@pytest.mark.parametrize("name", ROBOTS)
def test_mjx_gait_matches_c(robots, mjx_runs, baselines, name):
    """Same, under the unlearned gait's changing controls (exercises the actuators), up to the
    first change of C's contact set: where a contact just closes or opens, float32 rounding
    decides the step it happens in, and from there the trajectories part by millimetres
    (robots/README.md, "MJX vs C"): the NAO's contacts change at steps 46 and 66, and at the
    second, with XLA's CPU code at optimisation level 0, MJX lets go a step apart from C."""
    r = robots[name]
    run, dx0 = mjx_runs[name]
    rows = _gait_rows(r, baselines[name])
    _, q_mjx = run(dx0, jnp.asarray(rows, dx0.qpos.dtype))
    q_c, ncon = _c_run(r, rows, contacts=True)
    changed = np.flatnonzero(ncon != ncon[0])
    n = int(changed[0]) if changed.size else len(rows)
    assert n >= 40, f"{name}: the contact set changes after {n} steps already"
    err = np.abs(np.asarray(q_mjx, np.float64)[: n - 1] - q_c[: n - 1]).max()
    assert err < MJX_QPOS_TOL, f"{name}: MJX vs C qpos error {err:.2e} under the gait"


def test_nao_keyframe_spine_angle(robots):
    nao = robots["nao"]
    assert abs(nao.spine_angle(nao.qpos0) - NAO_KEYFRAME_SPINE) < 0.02
    d = nao.make_data()
    mujoco.mj_step(nao.model, d, nstep=400)  # 2 s hold
    assert abs(nao.spine_angle(d.qpos) - NAO_KEYFRAME_SPINE) < 0.02


# --- the unlearned gait --------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_baseline_gait_stays_up(robots, baselines, name):
    r, b = robots[name], baselines[name]
    assert b.qpos.shape == (r.n_steps(10.0) + 1, r.model.nq)
    assert b.targets.shape == (r.n_steps(10.0), r.n_targets)
    assert b.nan_free and not b.fell
    floor = MIN_TORSO_HEIGHT.get(name, 0.5 * r.qpos0[2])
    assert b.min_torso_height_m > floor
    assert b.max_tilt_rad < 1.0  # no flip, no roll-over


def test_bundled_baselines_move_forward(baselines):
    """Measured: nao +0.38 m, ghostdog +0.92 m in 10 s (robust to random learned weights)."""
    assert baselines["nao"].distance_m > 0.1
    assert baselines["ghostdog"].distance_m > 0.1
    assert abs(baselines["nao"].mean_spine_angle_rad - NAO_GAIT_SPINE) < 0.02


def test_baseline_targets_follow_the_spec(robots, baselines):
    nao, b = robots["nao"], baselines["nao"]
    t = b.targets[300:]  # steady state
    k = nao.joint_names.index("LShoulderPitch")
    amp = (t[:, k].max() - t[:, k].min()) / 2
    assert amp == pytest.approx(abs(nao.scale[k]), rel=0.05)  # unit DMP amplitude
    # the right shoulder pitch plays the same shape half a period later (anti-phase cell)
    half = int(round(0.5 / nao.control_dt))
    kr = nao.joint_names.index("RShoulderPitch")
    np.testing.assert_allclose(t[half:, kr], t[:-half, k], atol=0.01)


# --- helpers -------------------------------------------------------------------------------


def test_spine_angle_numpy_and_jax_agree():
    rng = np.random.default_rng(0)
    q = rng.standard_normal((5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    axis = np.array([0.0, 0.0, 1.0])
    a_np = spine_angle(q, axis)
    a_jx = jax.jit(spine_angle)(jnp.asarray(q), jnp.asarray(axis))
    np.testing.assert_allclose(a_np, np.asarray(a_jx), atol=1e-5)
    # reference: MuJoCo's rotation
    for qi, ai in zip(q, a_np, strict=True):
        v = np.zeros(3)
        mujoco.mju_rotVecQuat(v, axis, qi)
        assert ai == pytest.approx(math.acos(np.clip(v[2], -1, 1)), abs=1e-9)
    # pitching the torso by theta about y tilts a z spine by theta
    th = 1.08
    assert spine_angle(np.array([math.cos(th / 2), 0, math.sin(th / 2), 0]), axis) == (
        pytest.approx(th)
    )
    pos, quat = torso_pose(np.arange(10.0))
    np.testing.assert_array_equal(pos, [0, 1, 2])
    np.testing.assert_array_equal(quat, [3, 4, 5, 6])


def test_ctrl_from_targets_numpy_and_jax(robots):
    r = robots["nao"]
    t = np.arange(r.n_targets, dtype=np.float64)[None].repeat(3, 0) * 0.01
    c_np = r.ctrl_from_targets(t)
    c_jx = np.asarray(r.ctrl_from_targets(jnp.asarray(t, jnp.float32)))
    np.testing.assert_allclose(c_np, c_jx, atol=1e-6)
    np.testing.assert_allclose(c_np[:, r.ctrl_index], t)
    held = np.setdiff1d(np.arange(r.model.nu), r.ctrl_index)
    np.testing.assert_allclose(c_np[:, held], np.broadcast_to(r.ctrl0[held], (3, len(held))))


# --- bad specs fail clearly ----------------------------------------------------------------

NAO_SPEC = (ROBOTS_DIR / "nao" / "robot.toml").read_text()
NAO_XML = str((ROBOTS_DIR / "nao" / "nao.xml").resolve())


def _write_spec(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "robot.toml"
    p.write_text(text.replace('mjcf = "nao.xml"', f'mjcf = "{NAO_XML}"'))
    return p


def test_malformed_toml_names_file_and_line(tmp_path):
    line = NAO_SPEC.splitlines().index(next(x for x in NAO_SPEC.splitlines() if "keyframe" in x))
    p = _write_spec(tmp_path, NAO_SPEC.replace('keyframe = "crawl"', "keyframe = crawl ="))
    with pytest.raises(ValueError, match=rf"robot\.toml: malformed TOML: .*line {line + 1}") as exc:
        load_robot(p)
    assert "\n" not in str(exc.value)


def test_missing_joint_lists_the_model_joints(tmp_path):
    p = _write_spec(tmp_path, NAO_SPEC.replace('joint = "LHipRoll"', 'joint = "LHipRol"'))
    with pytest.raises(ValueError) as exc:
        load_robot(p)
    msg = str(exc.value)
    assert "'LHipRol'" in msg and "joints:" in msg and "LHipRoll" in msg and "RKneePitch" in msg
    assert str(p) in msg and "\n" not in msg


@pytest.mark.parametrize(
    "old, new, match",
    [
        ('actuator = "LHipRoll"', 'actuator = "LHipRoll_motor"', "actuators: LShoulderPitch"),
        ('actuator = "LHipRoll"', 'actuator = "RHipRoll"', "already used|drives 'RHipRoll'"),
        ('keyframe = "crawl"', 'keyframe = "sit"', "keyframes: crawl"),
        ('torso_body = "torso"', 'torso_body = "head"', "not the free-joint root"),
        ('torso_body = "torso"', 'torso_body = "chassis"', "bodies: torso"),
        ("control_dt = 0.01 ", "control_dt = 0.012 ", "not a whole multiple of the MJCF timestep"),
        ('name = "crawl8"', 'name = "canter"', "gaits: bound, crawl, crawl8"),
        ("cell = 8", "cell = 9", "cell 9 is out of range: gait 'crawl8' has cells 1..8"),
        ('kind = "crawl"', 'kind = "swim"', "kinds: crawl, gallop"),
        ('leader = "LShoulderPitch"', 'leader = "LElbowRoll"', "not a joint of \\[\\[joints\\]\\]"),
        ("episode_seconds = 10", "episode_second = 10", "unknown field.*episode_second"),
        ("offset = -0.6", "offset = -3.0", "outside actuator 'LHipPitch' ctrlrange"),
    ],
)
def test_bad_spec_fields(tmp_path, old, new, match):
    assert old in NAO_SPEC, old
    p = _write_spec(tmp_path, NAO_SPEC.replace(old, new, 1))
    with pytest.raises(ValueError, match=match) as exc:
        load_robot(p)
    assert "\n" not in str(exc.value)


def test_malformed_mjcf_gives_mujoco_message(tmp_path):
    xml = tmp_path / "bad.xml"
    xml.write_text(Path(NAO_XML).read_text().replace("<worldbody>", "<worldbody><bogus/>", 1))
    p = tmp_path / "robot.toml"
    p.write_text(NAO_SPEC.replace('mjcf = "nao.xml"', f'mjcf = "{xml}"'))
    with pytest.raises(ValueError, match="MuJoCo cannot load .*bad.xml: .*bogus") as exc:
        load_robot(p)
    assert "\n" not in str(exc.value)


def test_unknown_robot_lists_bundled():
    with pytest.raises(ValueError, match="unknown robot 'quadrotor'; bundled robots: .*nao"):
        load_robot("quadrotor")
    with pytest.raises(FileNotFoundError):
        load_robot("no/such/robot.toml")
    assert robot_mod.resolve_spec("nao") == ROBOTS_DIR / "nao" / "robot.toml"


def test_user_spec_without_followers_or_learning(tmp_path):
    """A minimal user spec: two unlearned joints, no followers, defaults elsewhere."""
    text = f"""
name = "mini"
mjcf = "{NAO_XML}"
keyframe = "crawl"
torso_body = "torso"
control_dt = 0.005

[gait]
name = "crawl"

[reward]
kind = "gallop"

[[joints]]
joint = "LHipPitch"
actuator = "LHipPitch"
cell = 3
offset = -1.08
scale = 0.1

[[joints]]
joint = "RHipPitch"
actuator = "RHipPitch"
cell = 4
offset = -1.08
scale = 0.1
"""
    p = tmp_path / "robot.toml"
    p.write_text(text)
    r = load_robot(p)
    assert r.learned_rows == () and r.n_params() == 0 and r.n_substeps == 1
    assert r.episode_seconds == 10.0 and r.ascending_freq == r.descending_freq == 1.0
    np.testing.assert_array_equal(r.forward_axis, [1, 0, 0])
    b = baseline_rollout(r, seconds=1.0)
    assert b.nan_free and b.targets.shape == (200, 2)


# --- command line --------------------------------------------------------------------------


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "cpgjax", "robot", *args], capture_output=True, text=True
    )


def test_cli_check_unknown_robot_is_one_line_exit_2():
    out = _cli("check", "quadrotor", "--json")
    assert out.returncode == 2
    assert out.stderr.strip().startswith("error: unknown robot 'quadrotor'")
    assert len(out.stderr.strip().splitlines()) == 1


def test_cli_list():
    out = _cli("list", "--json")
    assert out.returncode == 0, out.stderr
    assert {"nao", "ghostdog"} <= set(json.loads(out.stdout)["robots"])


@pytest.mark.slow
def test_cli_check_ghostdog_json():
    out = _cli("check", "ghostdog", "--json", "--gait")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)  # stdout is exactly one JSON document
    keys = {
        "robot",
        "nan_free",
        "torso_height_drift_m",
        "spine_angle_rad",
        "mjx_vs_c_max_qpos_err",
        "contacts",
        "dof",
        "native_steps_per_s",
        "baseline_distance_m",
    }
    assert keys <= data.keys()
    assert data["robot"] == "ghostdog" and data["nan_free"] and data["ok"]
    assert data["mjx_full_span"] and data["mjx_vs_c_max_qpos_err"] < MJX_QPOS_TOL
    assert data["torso_height_drift_m"] < 0.01 and data["dof"] == 15


@pytest.mark.slow
def test_cli_render_writes_pngs(tmp_path):
    out = _cli("render", "ghostdog", "--out", str(tmp_path), "--width", "160", "--height", "120")
    # No skip: `make setup` installs OSMesa, and tests/test_train.py needs rendering too.
    assert out.returncode == 0, out.stderr
    import imageio.v3 as iio

    for tag in ("keyframe", "gait"):
        img = iio.imread(tmp_path / f"ghostdog_{tag}.png")
        assert img.shape == (120, 160, 3) and img.std() > 5  # not a blank frame
