"""`robot new` on what public models do: torque motors (driven through a PD law), geoms only in
a collision group, contact margins, unnamed parts, legs rooted at the torso's origin, a model
file called scene.xml. The model is tests/robots/antlike/scene.xml (after Gymnasium's Ant)."""

import re
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from cpgjax import progress
from cpgjax.bringup import check
from cpgjax.bringup.infer import infer_spec
from cpgjax.bringup.specfile import new_spec_text
from cpgjax.cli import app
from cpgjax.physics.engine import import_mjx
from cpgjax.physics.robot import load_robot

ANT = Path(__file__).parent / "robots" / "antlike" / "scene.xml"


@pytest.fixture(scope="module")
def ant(tmp_path_factory):
    """robot new's spec of the Ant-like model, written beside a copy of it: (path, spec)."""
    tmp = tmp_path_factory.mktemp("antlike")
    (tmp / "scene.xml").write_text(ANT.read_text())
    res = infer_spec(tmp / "scene.xml", "trot")
    path = tmp / "robot.toml"
    path.write_text(new_spec_text(res.spec, res.lines))
    return path, tomllib.loads(path.read_text())


def test_the_ant_is_inferred_with_its_legs_in_place(ant):
    path, spec = ant
    assert spec["name"] == "antlike"  # <mujoco model=...>, not the file's stem "scene"
    assert spec["forward_axis"] == [1.0, 0.0, 0.0]
    # legs rooted at the torso origin are placed by their hips: hip_1 front left ... hip_4
    cells = {j["joint"]: j["cell"] for j in spec["joints"]}
    assert cells == {f"{k}_{n}": n for n in range(1, 5) for k in ("hip", "ankle")}
    # unnamed actuators and feet in the one index form, which loads
    assert [j["actuator"] for j in spec["joints"]] == [f"#{a}" for a in range(8)]
    assert all(re.fullmatch(r"#\d+", f["geom"]) for f in spec["feet"])
    r = load_robot(path)
    assert r.target_names == tuple(f"#{a}" for a in range(8))
    assert [len(f.geoms) for f in r.feet] == [1, 1, 1, 1]


def test_motors_get_pd_gains_by_the_documented_rule(ant):
    from cpgjax.bringup.infer import PD_DEFLECTION_RAD

    _, spec = ant
    m = mujoco.MjModel.from_xml_path(str(ANT))
    weight = m.body_subtreemass[1] * 9.81
    for j in spec["joints"]:
        assert j["kp"] > 0 and j["kd"] > 0
        # kp of the weight shared by 4 legs at a leg's length (0.25-0.35 m) per 0.05 rad
        assert weight * 0.2 / (4 * PD_DEFLECTION_RAD) < j["kp"] <= weight * 0.4 / (4 * 0.05)
        assert j["offset"] == 0.0  # the keyframe's joint angle, not its ctrl (a torque)


def _servo_twin(tmp: Path, spec: dict) -> Path:
    """The Ant-like model with each motor written as the position servo of its PD law, and
    its spec without kp and kd."""
    xml = ANT.read_text()
    gains = {j["joint"]: (j["kp"], j["kd"]) for j in spec["joints"]}

    def servo(match):
        kp, kd = gains[match[1]]
        return f'<position joint="{match[1]}" kp="{kp}" kv="{kd}" forcerange="-8 8"/>'

    xml = re.sub(r'<motor joint="(\w+)" gear="8" ctrlrange="-1 1"/>', servo, xml)
    assert xml.count("<position") == 8
    (tmp / "twin.xml").write_text(xml)
    text = (tmp / "robot.toml").read_text().replace('mjcf = "scene.xml"', 'mjcf = "twin.xml"')
    text = re.sub(r"^k[pd] = .*\n", "", text, flags=re.M)
    (tmp / "twin.toml").write_text(text)
    return tmp / "twin.toml"


def test_a_motor_driven_model_walks_as_its_position_servo_twin(ant):
    path, spec = ant
    motor, twin = load_robot(path), load_robot(_servo_twin(path.parent, spec))
    a = check.baseline_rollout(motor, seconds=2.0)
    b = check.baseline_rollout(twin, seconds=2.0)
    assert np.abs(a.qpos - b.qpos).max() < 1e-12
    assert abs(a.distance_m) > 1e-3  # the gait moves the robot: a real comparison
    # the torque stays within the motor's: gear 8 x ctrlrange 1
    assert np.allclose(motor.model.actuator_forcerange, [[-8.0, 8.0]] * 8)


def test_mjx_steps_the_motors_pd_law_as_c_does(ant):
    """In the air (no gravity, no contact: the PD law and the legs' dynamics alone), MJX and
    C MuJoCo follow the same gait targets through the motors' PD law."""
    path, _ = ant
    r = load_robot(path)
    r.model.opt.gravity[:] = 0.0  # this test's own copy of the loaded model
    d = r.make_data()
    d.qpos[2] = 1.0
    mujoco.mj_forward(r.model, d)
    mjx = import_mjx()
    mx = mjx.put_model(r.model)
    dx = mjx.put_data(r.model, d)
    base = check.baseline_rollout(r, seconds=0.8)
    rows = np.repeat(base.ctrl, r.n_substeps, axis=0)[:120]

    def run(dx, ctrl):
        return jax.lax.scan(lambda d, u: (mjx.step(mx, d.replace(ctrl=u)),) * 2, dx, ctrl)

    _, traj = jax.jit(run)(dx, jnp.asarray(rows, dx.qpos.dtype))
    q_c = []
    for u in rows:
        d.ctrl[:] = u
        mujoco.mj_step(r.model, d)
        q_c.append(d.qpos.copy())
        assert d.ncon == 0
    q_c = np.asarray(q_c)
    assert np.abs(np.asarray(traj.qpos, np.float64) - q_c).max() < 1e-5
    # the PD law acts: the joints follow their targets, which swing by 0.1 rad
    assert np.ptp(q_c[:, 7:], axis=0).min() > 0.02


def test_gains_on_a_servo_or_none_on_a_motor_are_refused(ant, tmp_path):
    path, _ = ant
    (tmp_path / "scene.xml").write_text(ANT.read_text())
    text = path.read_text()
    (tmp_path / "robot.toml").write_text(re.sub(r"^kp = .*\n", "", text, count=1, flags=re.M))
    with pytest.raises(ValueError, match="is a torque motor: give kp"):
        load_robot(tmp_path / "robot.toml")
    twin = _servo_twin(path.parent, tomllib.loads(text))
    (twin.parent / "bad.toml").write_text(
        twin.read_text().replace("offset =", "kp = 5.0\noffset =", 1)
    )
    with pytest.raises(ValueError, match="kp and kd apply to a torque motor"):
        load_robot(twin.parent / "bad.toml")


def test_no_body_on_the_floor_lists_no_empty_names(tmp_path):
    xml = ANT.read_text().replace("<option timestep", '<option gravity="0 0 0" timestep')
    xml = xml.replace('qpos="0 0 0.29 1', 'qpos="0 0 1.0 1')
    (tmp_path / "scene.xml").write_text(xml)
    with pytest.raises(ValueError) as exc:
        infer_spec(tmp_path / "scene.xml", "trot")
    msg = str(exc.value)
    assert "no bodies reach the floor" in msg and "()" not in msg


def test_a_failing_robot_new_leaves_no_robot_toml(tmp_path, monkeypatch):
    (tmp_path / "scene.xml").write_text(ANT.read_text())
    out = tmp_path / "new" / "folder"
    runner = CliRunner()

    def broken(path):
        raise ValueError(f"{path}: broken on purpose")

    import cpgjax.physics.robot as robot_module

    monkeypatch.setattr(robot_module, "load_robot", broken)
    res = runner.invoke(app, ["robot", "new", str(tmp_path / "scene.xml"), "--out", str(out)])
    assert res.exit_code == 2
    assert "broken on purpose" in res.output and str(out / "robot.toml") in res.output
    assert not (tmp_path / "new").exists()  # the folders it made are gone too
    # over an existing spec with --force: the old one stays as it was
    (tmp_path / "robot.toml").write_text("old")
    res = runner.invoke(app, ["robot", "new", str(tmp_path / "scene.xml"), "--force"])
    assert res.exit_code == 2
    assert (tmp_path / "robot.toml").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.toml", "scene.xml"]


# --- pictures -------------------------------------------------------------------------------


def _robot_pixels(img) -> float:
    """Share of pixels of the robot's colour (rgba 0.8 0.6 0.4) against the grey floor."""
    img = img.astype(int)
    return float(((img[..., 0] > img[..., 2] + 40) & (img[..., 1] > img[..., 2] + 15)).mean())


def test_pictures_show_a_robot_made_of_collision_geoms_in_group_3(ant):
    from cpgjax.physics import render

    path, _ = ant
    r = load_robot(path)
    assert not mujoco.MjvOption().geomgroup[3]  # MuJoCo's default hides group 3
    assert render.scene_option(r.model, r).geomgroup[3]
    img = render.frames(r, np.asarray(r.qpos0)[None], height=96, width=128)[0]
    assert _robot_pixels(img) > 0.03
    # snapshots are framed on the robot's path and size, not the scene's
    base = check.baseline_rollout(r, seconds=1.0)
    reach = render.robot_reach(r.model, r)
    assert 0.3 < reach < 0.8  # the torso's half-length and a leg, not the floor's size
    imgs, (lo, hi) = render.strobe(r, [base.qpos], n_poses=3, height=80, width=320)
    x = base.qpos[:, 0]
    assert lo <= x.min() - reach and hi >= x.max() + reach  # the robot whole at both ends
    assert hi - lo <= max(4 * reach, np.ptp(x) + 3 * reach) + 1e-9  # not the floor's size
    assert _robot_pixels(imgs[0]) > 0.01


def test_a_picture_without_the_robot_says_so(ant, capsys):
    from cpgjax.physics import render

    path, _ = ant
    r = load_robot(path)
    r.model.geom_rgba[render._robot_geoms(r.model, r), 3] = 0.0  # every robot geom invisible
    progress.enable()
    try:
        render.frames(r, np.asarray(r.qpos0)[None], height=48, width=64)
    finally:
        progress.disable()
    lines = [x for x in capsys.readouterr().err.splitlines() if "warning" in x]
    assert lines == [
        "warning: rendering: none of robot antlike's geoms is drawn (all transparent or in no "
        "geom group); the picture shows the floor only"
    ]


# --- names ----------------------------------------------------------------------------------


def test_a_run_is_named_after_its_robot_and_a_collision_names_the_remedy(ant, tmp_path):
    from types import SimpleNamespace

    from cpgjax.cli.train import run_name
    from cpgjax.experiments.runs import check_run_dir

    path, _ = ant
    assert run_name(str(path)) == run_name(str(path.parent)) == "antlike"
    assert run_name("gallop") == "gallop"
    (tmp_path / "results.json").write_text('{"task": "other/robot.toml", "learner": "power"}')
    cfg = SimpleNamespace(task=str(path), learner="power")
    with pytest.raises(ValueError, match="pass --out another folder") as exc:
        check_run_dir(tmp_path, cfg, [0], resume=False)
    assert "--resume continues only the run it holds" in str(exc.value)
    cfg = SimpleNamespace(task="other/robot.toml", learner="power")
    with pytest.raises(ValueError, match="pass --resume to continue it, or --out"):
        check_run_dir(tmp_path, cfg, [0], resume=False)


# --- MJX against C --------------------------------------------------------------------------


def test_mjx_drifting_from_c_is_a_warning_naming_rk4(tmp_path):
    from cpgjax.bringup.check import MJX_C_TOLERANCE, warnings_of

    xml = ANT.read_text().replace('integrator="implicitfast"', 'integrator="RK4"')
    (tmp_path / "scene.xml").write_text(xml)
    res = infer_spec(tmp_path / "scene.xml", "trot")
    assert len(res.warnings) == 1 and 'integrator="implicitfast"' in res.warnings[0]
    out = CliRunner().invoke(app, ["robot", "new", str(tmp_path / "scene.xml"), "--strict"])
    assert out.exit_code == 2 and "--strict: MJX and C MuJoCo are likely to drift" in out.output
    assert not (tmp_path / "robot.toml").exists()
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    result = {"mjx_vs_c_max_qpos_err": 1e-7, "mjx_vs_c_gait_max_qpos_err": 0.01}
    result["mjx_vs_c_steps"] = 200
    (line,) = warnings_of(result, m)
    assert "drift 0.01 apart" in line and "RK4" in line and f"{MJX_C_TOLERANCE:g}" in line
    result["mjx_vs_c_gait_max_qpos_err"] = 1e-6
    assert warnings_of(result, m) == []


# --- the whole way in -------------------------------------------------------------------------


def test_the_ant_goes_new_fit_check_train_with_no_edits(tmp_path, monkeypatch):
    """new -> fit -> check -> train on the unedited model and the files robot new wrote, at a
    small budget (the full-size run is in robots/README.md)."""
    import json

    import imageio.v3 as iio

    monkeypatch.chdir(tmp_path)
    (tmp_path / "antlike").mkdir()
    (tmp_path / "antlike" / "scene.xml").write_text(ANT.read_text())
    runner = CliRunner()
    steps = [
        ["robot", "new", "antlike/scene.xml"],
        ["robot", "fit", "antlike/robot.toml", "--generations", "6", "--population", "8"],
        ["robot", "check", "antlike/robot.toml", "--gait", "--no-mjx", "--seconds", "1"],
        [
            *("train", "antlike/robot.toml", "--learner", "power", "--trials", "3"),
            *("--rollouts", "4", "--seconds", "3", "--no-video"),
        ],
    ]
    steps[1] += ["--seconds", "2", "--robust", "2"]
    for argv in steps:
        res = runner.invoke(app, argv)
        assert res.exit_code == 0, f"{argv}: {res.output[-2000:]}"
    out = tmp_path / "runs" / "antlike-power"  # named after the robot, not "scene"
    results = json.loads((out / "results.json").read_text())
    assert results["robot"] == "antlike"
    assert results["fell_before"] == [False] and results["fell_after"] == [False]
    assert results["distance_before"][0] > 0.3
    assert _robot_pixels(iio.imread(out / "snapshots.png")[..., :3]) > 0.005


def test_robot_check_strict_fails_on_the_drift_warning(ant, monkeypatch):
    """The drift warning of a check (its figures faked here: the MJX run is tested above)
    fails `robot check --strict` and passes without it."""
    import cpgjax.bringup.check as check_module

    path, _ = ant
    fake = {"robot": "antlike", "nan_free": True, "torso_height_m": 0.29, "seconds": 1.0}
    fake |= {"mjx_vs_c_max_qpos_err": 1e-7, "mjx_vs_c_gait_max_qpos_err": 0.02}
    fake |= {"mjx_vs_c_steps": 200, "contacts": {}}
    monkeypatch.setattr(check_module, "check_robot", lambda *a, **k: dict(fake))
    runner = CliRunner()
    res = runner.invoke(app, ["robot", "check", str(path), "--json"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["robot", "check", str(path), "--json", "--strict"])
    assert res.exit_code == 1 and "--strict: MJX and C MuJoCo drift 0.02 apart" in res.output
