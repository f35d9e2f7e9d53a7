"""A researcher's own robot: `robot new` + `robot fit` on models cpgjax has never seen.

The models (tests/robots/, not bundled) are written as users bring theirs: MuJoCo's default
collision bitmasks everywhere (links may collide with each other), keyframes that are not at
rest. ``quad12`` is a 12-DoF quadruped of commercial proportions (abduction, hip and knee
servos); ``sprawler`` a four-legged robot with yaw and lift hips and passive spring knees that
sinks under its own weight; ``hexapod`` a six-legged walker. The fits run with a reduced budget
(the CLI's defaults are larger) so that the suite stays fast on 2 cores.
"""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from cpgjax.bringup import check
from cpgjax.bringup import fit as F
from cpgjax.bringup.infer import infer_spec
from cpgjax.bringup.specfile import fitted_spec_text, new_spec_text
from cpgjax.control.gaits import get_gait
from cpgjax.physics import contacts
from cpgjax.physics.engine import Engine, import_mjx
from cpgjax.physics.episode import contacts_per_world
from cpgjax.physics.robot import load_robot

MODELS = Path(__file__).parent / "robots"
#: The fits' budget here (the CLI default is 16 x 25 episodes of 4 s).
SMALL = F.FitSettings(seconds=3.0, population=12, generations=12, robust=2)


def _new(tmp: Path, model: str, gait: str) -> Path:
    res = infer_spec(MODELS / model / f"{model}.xml", gait, out_dir=tmp)
    path = tmp / "robot.toml"
    path.write_text(new_spec_text(res.spec, res.lines))
    return path


def _fit(path: Path, settings=SMALL):
    res = F.fit_robot(load_robot(path), settings)
    assert res.ok, res.reason
    text = fitted_spec_text(
        path.read_text(),
        F.values_table(res.robot, res.values),
        start=res.start,
        comment=["test"],
    )
    path.write_text(text)
    return res


def _new_and_fit(tmp_path_factory, model: str, gait: str):
    """robot new and robot fit, written into a robot.toml: (path, the unfitted robot, fit)."""
    path = _new(tmp_path_factory.mktemp(model), model, gait)
    raw = load_robot(path)
    return path, raw, _fit(path)


@pytest.fixture(scope="module")
def quad(tmp_path_factory):
    return _new_and_fit(tmp_path_factory, "quad12", "trot")


@pytest.fixture(scope="module")
def sprawler(tmp_path_factory):
    return _new_and_fit(tmp_path_factory, "sprawler", "trot")


# --- robot new --------------------------------------------------------------------------------


def test_new_infers_the_quadrupeds_legs_cells_and_mirrors(quad):
    _, raw, _ = quad
    assert raw.torso_body_id == mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    assert raw.gait.name == "trot" and raw.contacts == "floor"
    # cells by the legs' place: 1 left front, 2 right front, 3 left rear, 4 right rear
    cells = dict(zip(raw.joint_names, raw.joint_cell, strict=True))
    assert [cells[f"{leg}_thigh_joint"] for leg in ("FL", "FR", "RL", "RR")] == [0, 1, 2, 3]
    # proximal to distal within each leg: abduction, hip, knee
    assert raw.joint_names[:3] == ("FL_hip_joint", "FL_thigh_joint", "FL_calf_joint")
    # mirrored legs share a row per joint role; 2 places x 3 roles
    assert raw.learned_rows == (
        "front_roll",
        "front_pitch",
        "front_pitch2",
        "rear_roll",
        "rear_pitch",
        "rear_pitch2",
    )
    scale = dict(zip(raw.joint_names, raw.scale, strict=True))
    # the abduction axis lies along the body: mirrored motion flips its sign; the hip's
    # axis lies across it: the same sign swings both legs forward
    assert np.sign(scale["FL_hip_joint"]) == -np.sign(scale["FR_hip_joint"])
    assert np.sign(scale["FL_thigh_joint"]) == np.sign(scale["FR_thigh_joint"])
    # offsets from the keyframe ctrl
    off = dict(zip(raw.joint_names, raw.offset, strict=True))
    assert off["RR_thigh_joint"] == pytest.approx(0.9) and off["RR_calf_joint"] == pytest.approx(
        -1.8
    )
    assert [f.name for f in raw.feet] == ["FL", "FR", "RL", "RR"]
    assert raw.control_dt == pytest.approx(0.01) and raw.n_substeps == 5


def test_new_leaves_passive_knees_passive(sprawler):
    _, raw, _ = sprawler
    assert len(raw.joint_names) == 8  # yaw and lift per leg
    assert not any("knee" in n for n in raw.joint_names)
    assert raw.learned_rows == ("front_yaw", "front_roll", "rear_yaw", "rear_roll")


def test_new_assigns_six_legs_to_the_tripods_cells(tmp_path):
    path = _new(tmp_path, "hexapod", "tripod")
    r = load_robot(path)
    cells = dict(zip(r.joint_names, r.joint_cell, strict=True))
    legs = ("lf", "rf", "lm", "rm", "lr", "rr")
    assert [cells[f"swing_{leg}"] for leg in legs] == [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose(r.initial_phases(), get_gait("tripod").target_phases())
    with pytest.raises(ValueError, match="has 6 legs but gait 'trot' has 4 cells; gaits for 6"):
        infer_spec(MODELS / "hexapod" / "hexapod.xml", "trot", out_dir=tmp_path)


def _variant(tmp_path: Path, edit) -> Path:
    spec = mujoco.MjSpec.from_file(str(MODELS / "quad12" / "quad12.xml"))
    edit(spec)
    path = tmp_path / "variant.xml"
    path.write_text(spec.to_xml())
    return path


def _as_velocity_servos(spec):
    for a in spec.actuators:
        a.set_to_velocity(kv=1.0)


@pytest.mark.parametrize(
    "edit, match",
    [
        (_as_velocity_servos, "are neither position servos nor plain torque motors"),
        (lambda s: s.delete(s.geom("ground")), "has no floor the robot can touch"),
        (lambda s: s.delete(s.keys[0]), "has no keyframe: add one"),
    ],
)
def test_new_refuses_a_model_it_cannot_drive_in_one_line(tmp_path, edit, match):
    with pytest.raises(ValueError, match=match) as exc:
        infer_spec(_variant(tmp_path, edit), "trot", out_dir=tmp_path)
    assert "\n" not in str(exc.value)


def test_new_cli_writes_nothing_over_an_existing_spec(tmp_path):
    path = _new(tmp_path, "quad12", "trot")
    before = path.read_text()
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "cpgjax",
            "robot",
            "new",
            str(MODELS / "quad12" / "quad12.xml"),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "exists; pass --force" in out.stderr and path.read_text() == before


# --- floor-only contacts ----------------------------------------------------------------------


def test_floor_contacts_drop_every_robot_robot_pair(quad):
    path, raw, _ = quad
    model = mujoco.MjModel.from_xml_path(str(raw.mjcf_path))
    before = contacts.contact_pairs(model, raw.torso_body_id)
    after = contacts.contact_pairs(raw.model, raw.torso_body_id)
    assert before["robot_robot_pairs"] > 100  # capsules of the links may meet
    assert after["robot_robot_pairs"] == 0
    # every robot-floor pair the model had is kept, none added
    assert after["robot_world_pairs"] == before["robot_world_pairs"]
    assert raw.contact_info["robot_world_pairs_added"] == 0
    # the user's file is untouched
    assert 'contype="0"' not in raw.mjcf_path.read_text()


def test_mjx_agrees_with_c_under_floor_only_contacts(quad):
    """MJX and C MuJoCo on the fitted quadruped's gait controls, from its settled start, up to
    C's first change of contact set (where float32 decides the step a foot lifts)."""
    path, _, _ = quad
    r = load_robot(path)
    mjx = import_mjx()
    mx = mjx.put_model(r.model)
    dx = mjx.put_data(r.model, r.make_data())
    n = 100
    base = check.baseline_rollout(r, seconds=n * r.timestep * 2)
    rows = np.repeat(base.ctrl, r.n_substeps, axis=0)[:n]

    def run(dx, ctrl):
        return jax.lax.scan(lambda d, u: (mjx.step(mx, d.replace(ctrl=u)),) * 2, dx, ctrl)

    _, traj = jax.jit(run)(dx, jnp.asarray(rows, dx.qpos.dtype))
    q_mjx = np.asarray(traj.qpos, np.float64)
    assert contacts_per_world(dx) < 60
    d = r.make_data()
    q_c, ncon = [], []
    for u in rows:
        d.ctrl[:] = u
        mujoco.mj_step(r.model, d)
        q_c.append(d.qpos.copy())
        ncon.append(d.ncon)
    changed = np.flatnonzero(np.asarray(ncon) != ncon[0])
    k = int(changed[0]) if changed.size else n
    assert k >= 20
    assert np.abs(q_mjx[: k - 1] - np.asarray(q_c)[: k - 1]).max() < 1e-4


# --- robot fit --------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["quad", "sprawler"])
def test_fitted_unlearned_gait_stands_and_goes_forward(which, request):
    path, raw, res = request.getfixturevalue(which)
    r = load_robot(path)  # the spec as written
    base = check.baseline_rollout(r, seconds=r.episode_seconds)
    assert not base.fell and base.nan_free
    assert base.distance_m >= 0.2
    # the written spec is the verified robot: the same values, start and episode
    np.testing.assert_array_equal(r.scale, res.robot.scale)
    np.testing.assert_array_equal(r.joint_phase, res.robot.joint_phase)
    np.testing.assert_array_equal(r.qpos0, res.robot.qpos0)
    assert base.distance_m == res.baseline.distance_m
    # robot check passes: the hold drifts within the limit from the settled start
    result = check.check_robot(r, seconds=2.0, mjx=False, gait=False)
    ok, reasons = check.verdict(result)
    assert ok, reasons
    # the unfitted spec did not go as far
    assert base.distance_m > check.baseline_rollout(raw, seconds=r.episode_seconds).distance_m


def test_sprawler_keyframe_is_replaced_by_its_settled_pose(sprawler):
    path, raw, res = sprawler
    spec = tomllib.loads(path.read_text())
    assert spec["start"]["from_keyframe"] == "stand" and len(spec["start"]["qpos"]) == raw.model.nq
    r = load_robot(path)
    assert r.settled and r.qpos0[2] < raw.model.key_qpos[0, 2] - 0.01  # it sank on its knees
    # the MJCF's keyframe is left as it was
    assert mujoco.MjModel.from_xml_path(str(r.mjcf_path)).key_qpos[0, 2] == pytest.approx(0.104)
    # unfitted, it drifts past robot check's limit from the keyframe
    ok, reasons = check.verdict(check.check_robot(raw, seconds=2.0, mjx=False))
    assert not ok and "torso height drifts" in reasons[0]


def test_fit_roles_and_phase_identity(quad):
    """The fit's phase superposition is the controller's own phase lead: targets built from
    the two base outputs equal the controller's, for a random candidate."""
    path, _, res = quad
    r = load_robot(path)
    n = 150
    y0, y90 = F.base_outputs(r, n)
    rng = np.random.default_rng(1)
    j = len(r.joint_names)
    v = F.Values(np.asarray(r.offset)[None], rng.normal(0, 0.3, (1, j)), rng.uniform(-3, 3, (1, j)))
    built = F.targets(r, y0, y90, v)[0]
    eng = Engine(
        F.fitted_robot(r, F.Values(v.offset[0], v.scale[0], v.phase[0])),
        "native",
        seconds=n * r.control_dt,
    )
    _, out = eng.controls(np.zeros((1, eng.n_params), np.float32))
    np.testing.assert_allclose(built, np.asarray(out.targets[0]), atol=2e-5)
    roles = F.roles_of(r)
    assert [ro.name for ro in roles] == list(r.learned_rows)
    assert all(len(ro.joints) == 2 for ro in roles)


# --- learning on it ---------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["quad", "sprawler"])
def test_twenty_power_trials_go_farther_and_do_not_fall(which, request, tmp_path):
    from cpgjax.experiments.runs import train_run
    from cpgjax.training.config import TrainConfig

    path, _, _ = request.getfixturevalue(which)
    cfg = TrainConfig(task=str(path), learner="power", n_trials=20, backend="native", seconds=4.0)
    res = train_run(cfg, [0], tmp_path / "run", video=False, checkpoints=False, progress=False)
    assert res["fell_before"] == [False] and res["fell_after"] == [False]
    assert res["distance_after"][0] > res["distance_before"][0]
    assert res["warnings"] == []
    assert (tmp_path / "run" / res["figures"]["snapshots"]).is_file()
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    assert saved["fall_rule"].startswith("the torso below 0.5")


def test_train_warns_or_refuses_an_unfitted_robot(tmp_path):
    """The sprawler as robot new writes it (before robot fit): its keyframe is not at rest."""
    (tmp_path / "raw").mkdir()
    spec = _new(tmp_path / "raw", "sprawler", "trot")
    cmd = [sys.executable, "-m", "cpgjax", "train", str(spec), "--learner", "power"]
    cmd += ["--trials", "1", "--seconds", "1", "--backend", "native"]
    cmd += ["--no-video", "--no-figures", "--no-checkpoints"]
    out = subprocess.run(
        [*cmd, "--strict", "--out", str(tmp_path / "a")], capture_output=True, text=True
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "--strict: robot sprawler: its held start posture moves the torso" in out.stderr
    assert not (tmp_path / "a").exists()
    out = subprocess.run([*cmd, "--out", str(tmp_path / "b")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "warning: robot sprawler: its held start posture" in out.stderr
    assert json.loads((tmp_path / "b" / "results.json").read_text())["warnings"]


def test_hexapod_pictures(tmp_path):
    """Snapshots of a model whose MJCF keeps MuJoCo's default 640 x 480 offscreen buffer."""
    from cpgjax.experiments import plots

    r = load_robot(_new(tmp_path, "hexapod", "tripod"))
    assert r.model.vis.global_.offwidth == 640
    base = check.baseline_rollout(r, seconds=1.0)
    path = plots.filmstrip(r, {"unlearned": base.qpos}, tmp_path / "snapshots.png")
    assert path.is_file() and path.stat().st_size > 10_000


def test_robot_check_warns_of_robot_robot_pairs(quad, tmp_path):
    path, _, _ = quad
    model_contacts = tmp_path / "robot.toml"
    text = path.read_text().replace('contacts = "floor"', 'contacts = "model"')
    model_contacts.write_text(text.replace('mjcf = "', f'mjcf = "{path.parent}/'))
    r = load_robot(model_contacts)
    assert r.contacts == "model"
    warnings = check.warnings_of(check.check_robot(r, seconds=0.5, mjx=False))
    assert len(warnings) == 1 and "robot-robot collision pairs remain" in warnings[0]
    assert 'set contacts = "floor"' in warnings[0]
    assert check.warnings_of(check.check_robot(load_robot(path), seconds=0.5, mjx=False)) == []


def test_fit_refits_a_keyframe_posture_that_does_not_stand(tmp_path):
    """quad12 with its knees folded to the stop in the keyframe ctrl collapses (torso at 43 %
    of its keyframe height); the stand search shifts the offsets until it stands."""
    xml = (MODELS / "quad12" / "quad12.xml").read_text()
    home = 'ctrl="' + " ".join(["0 0.9 -1.8"] * 4) + '"'
    folded = xml.replace(home, 'ctrl="' + " ".join(["0 0.9 -2.8"] * 4) + '"')
    assert folded != xml
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "quad12.xml").write_text(folded)
    res = infer_spec(tmp_path / "m" / "quad12.xml", "trot", out_dir=tmp_path)
    (tmp_path / "robot.toml").write_text(new_spec_text(res.spec, []))
    r = load_robot(tmp_path / "robot.toml")
    assert F.settle(r, 1.5)["fell"]
    small = F.FitSettings(seconds=1.0, population=8, generations=6, robust=0)
    out = F.fit_robot(r, small)
    assert out.stand_search
    assert not out.settled["fell"] and out.settled["height_ratio"] > F.STAND_FRACTION
    knee = r.joint_names.index("FL_calf_joint")
    assert out.values.offset[knee] > r.offset[knee] + 0.1  # the knees unfolded


def test_fit_that_finds_no_gait_says_why_and_writes_nothing(quad, tmp_path):
    path, _, _ = quad
    spec = tmp_path / "robot.toml"
    spec.write_text(path.read_text().replace('mjcf = "', f'mjcf = "{path.parent}/'))
    before = spec.read_text()
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "cpgjax",
            "robot",
            "fit",
            str(spec),
            "--generations",
            "1",
            "--population",
            "4",
            "--seconds",
            "1",
            "--robust",
            "0",
            "--max-scale",
            "0.001",
            "--max-offset",
            "0",
            "--report",
            str(tmp_path / "fit"),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1].startswith("error: the best gait found does not go")
    assert spec.read_text() == before
    doc = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert doc["ok"] is False and (tmp_path / "fit" / "fit.png").is_file()


def test_a_picture_that_cannot_be_made_is_one_terminal_line(tmp_path, monkeypatch):
    import io

    from cpgjax import progress
    from cpgjax.experiments.runs import train_run
    from cpgjax.training.config import TrainConfig

    def no_gl(*args, **kwargs):
        raise mujoco.FatalError("gladLoadGL error")

    spec = _new(tmp_path, "hexapod", "tripod")
    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    stream = io.StringIO()
    progress.enable(stream)
    try:
        cfg = TrainConfig(
            task=str(spec), learner="power", n_trials=1, backend="native", seconds=0.5
        )
        res = train_run(cfg, [0], tmp_path / "run", video=False, checkpoints=False, progress=False)
    finally:
        progress.disable()
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("warning:")]
    assert lines == [f"warning: no snapshots.png or video.mp4: {res['figures']['render_error']}"]
    assert "FatalError: gladLoadGL error" in lines[0] and "MUJOCO_GL=egl" in lines[0]


@pytest.mark.parametrize("name, gait", [("ghostdog", "gallop"), ("nao", "crawl")])
def test_new_finds_the_bundled_robots_legs_as_their_specs_have_them(name, gait, tmp_path):
    """robot new on the bundled MJCFs puts every leg where the hand-written spec does: the
    GhostDog's four hips (knees passive, the spine held) and the crawling NAO's shoulders and
    hips on cells 1-4, with the same forward axis."""
    bundled = load_robot(name)
    res = infer_spec(bundled.mjcf_path, gait, out_dir=tmp_path)
    cell = {j["joint"]: j["cell"] - 1 for j in res.spec["joints"]}
    for joint, c in zip(bundled.joint_names, bundled.joint_cell, strict=True):
        if name == "nao" and "Pitch" not in joint:
            continue  # the bundled crawl8 clocks the rolls by roll cells 5-8
        assert cell[joint] == c, joint
    np.testing.assert_allclose(res.spec["forward_axis"], bundled.forward_axis, atol=1e-6)
    if name == "ghostdog":
        assert sorted(cell) == sorted(bundled.joint_names)  # the hips, nothing else
        assert res.spec["contacts"] == "floor"
        assert any("held at their keyframe ctrl" in line and "spine" in line for line in res.lines)
