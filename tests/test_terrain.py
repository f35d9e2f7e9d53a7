"""Rough ground (``--terrain rough:H``, :mod:`cpgjax.physics.terrain`): the heightfield's
geometry, the gait on it, and native MuJoCo against MJX on it."""

import mujoco
import numpy as np
import pytest

from cpgjax.physics import terrain as T
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot


@pytest.fixture(scope="module")
def dog():
    return load_robot("ghostdog")


@pytest.fixture(scope="module")
def nao():
    return load_robot("nao")


@pytest.fixture(scope="module")
def rough(dog):
    return T.terrain_model(dog, "rough:0.03")


def test_parse_and_canonical_text():
    assert T.parse_terrain(None) == T.parse_terrain("flat") == T.Terrain()
    assert T.parse_terrain("rough:0.03") == T.Terrain("rough", 0.03, 0)
    assert T.parse_terrain(" Rough:0.030:7 ") == T.Terrain("rough", 0.03, 7)
    assert T.canonical("rough:0.030:0") == "rough:0.03"
    assert T.canonical("rough:0.05:2") == "rough:0.05:2"
    assert T.canonical("flat") == "flat"


@pytest.mark.parametrize(
    "text, said",
    [
        ("bumpy:0.03", "unknown kind 'bumpy'"),
        ("rough", "rough needs a height"),
        ("rough:3cm", "'3cm' is not a number"),
        ("rough:0", "must be in (0, 0.2] m"),
        ("rough:-0.01", "must be in (0, 0.2] m"),
        ("rough:3", "must be in (0, 0.2] m"),
        ("rough:nan", "must be in (0, 0.2] m"),
        ("rough:0.03:-1", "seed '-1' is not a non-negative integer"),
        ("rough:0.03:1.5", "seed '1.5'"),
        ("rough:0.03:1:2", "rough needs a height"),
        ("flat:0.03", "flat takes no height"),
    ],
)
def test_bad_terrain_is_one_line_naming_the_fix(text, said):
    with pytest.raises(ValueError) as exc:
        T.parse_terrain(text)
    msg = str(exc.value)
    assert said in msg and "\n" not in msg
    assert "HEIGHT in metres" in msg and "rough:0.03" in msg


def test_flat_is_the_robots_own_model(dog):
    assert T.terrain_model(dog, "flat") is dog.model
    assert T.terrain_model(dog, None) is dog.model


def test_heights_within_the_bound_and_level_under_the_start(dog, rough):
    h = np.asarray(rough.hfield_data) * rough.hfield_size[0][2]
    assert h.min() == 0.0 and h.max() == pytest.approx(0.03)
    assert rough.hfield_nrow[0] * rough.hfield_ncol[0] == h.size
    # the ground as MuJoCo's rays see it: on the field, bumps in [0, 3 cm] ...
    rng = np.random.default_rng(1)
    x = rng.uniform(1.0, 9.5, 200)
    y = rng.uniform(-2.9, 2.9, 200)
    z = T.ground_height(rough, x, y)
    assert np.all(z >= -1e-9) and np.all(z <= 0.03 + 1e-9)
    assert z.std() > 0.004  # rough, not flat
    # ... level under the robot's contacts at the start (the GhostDog's 4 feet), bumps
    # between them, and the floor beyond the field
    spots = T.footprint(dog, 0.03 + T.PAD_MARGIN)
    assert len(spots) == 4
    a = np.linspace(0, 2 * np.pi, 8)
    for x, y, r in spots:
        near = T.ground_height(rough, x + r * np.cos(a), y + r * np.sin(a))
        np.testing.assert_allclose(near, 0.0, atol=1e-9)
    x0, y0 = dog.qpos0[:2]
    assert T.ground_height(rough, [x0 + 0.5], [y0 + 0.5])[0] > 0.0
    np.testing.assert_allclose(T.ground_height(rough, [x0 + 11, x0 - 3], [0.0, 4.0]), 0.0)


def test_deterministic_per_seed(dog, rough):
    again = T.terrain_model(dog, "rough:0.03:0")
    other = T.terrain_model(dog, "rough:0.03:1")
    np.testing.assert_array_equal(again.hfield_data, rough.hfield_data)
    assert np.mean(np.asarray(other.hfield_data) != np.asarray(rough.hfield_data)) > 0.9


def test_robot_ids_and_contacts_carry_over(dog, rough):
    base = dog.model
    assert rough.nbody == base.nbody + 1 and rough.ngeom == base.ngeom + 1
    for g in range(base.ngeom):
        assert mujoco.mj_id2name(rough, mujoco.mjtObj.mjOBJ_GEOM, g) == mujoco.mj_id2name(
            base, mujoco.mjtObj.mjOBJ_GEOM, g
        )
    np.testing.assert_array_equal(rough.geom_contype[: base.ngeom], base.geom_contype)
    np.testing.assert_array_equal(rough.geom_conaffinity[: base.ngeom], base.geom_conaffinity)
    hf = base.ngeom
    assert rough.geom_type[hf] == mujoco.mjtGeom.mjGEOM_HFIELD
    np.testing.assert_array_equal(rough.geom_friction[hf], base.geom_friction[0])
    assert rough.body_mass[-1] == 0.0 and rough.opt.timestep == base.opt.timestep


def _distances(robot, spec, seconds=None):
    eng = Engine(robot, "native", seconds=seconds, model=T.terrain_model(robot, spec), nthread=1)
    try:
        res = eng.rollout(np.zeros((1, eng.n_params), np.float32), record=True)
    finally:
        eng.close()
    from cpgjax.physics.falls import fallen

    return float(res.distance[0]), bool(fallen(robot, res.trajectories["qpos"])[0])


def test_the_gait_on_rough_ground_differs_from_flat(dog, nao):
    """The unlearned gaits, 10 s on native MuJoCo: the NAO's crawl goes less than 3/4 as far
    on 3 cm bumps (flat 0.38 m; grounds of seeds 0-2: 0.19-0.24 m); the GhostDog's gallop,
    whose feet bounce, goes a different distance (flat 0.92 m; seeds 1, 2: 1.08, 1.21 m).
    None falls."""
    flat, fell = _distances(nao, "flat")
    assert flat > 0.3 and not fell
    rough = [_distances(nao, f"rough:0.03:{s}") for s in range(3)]
    assert all(not f for _, f in rough)
    assert max(d for d, _ in rough) < 0.75 * flat
    flat, _ = _distances(dog, "flat")
    for s in (1, 2):
        d, fell = _distances(dog, f"rough:0.03:{s}")
        assert abs(d - flat) > 0.1 and not fell


@pytest.fixture(scope="module")
def short(dog, rough):
    """0.75 s episodes of the unlearned and three random gaits on flat and rough ground: the
    feet leave the level ground under the start and land on bumps."""
    n = Engine(dog, "native", seconds=0.1).n_params
    th = np.zeros((4, n), np.float32)
    th[1:] = np.random.default_rng(0).normal(0, 0.5, (3, n))
    out = {"thetas": th}
    for name, model in (("flat", dog.model), ("rough", rough)):
        eng = Engine(dog, "native", seconds=SHORT, model=model)
        out[name] = eng.rollout(th)
        eng.close()
    return out


SHORT = 0.75


def _agree(res, short, worst):
    """MJX's distances near C MuJoCo's on the rough ground, and far nearer than the ground's
    own effect (rough against flat: measured 4-19 mm)."""
    gap = np.abs(np.asarray(res.distance) - np.asarray(short["rough"].distance))
    moved = np.abs(np.asarray(short["rough"].distance) - np.asarray(short["flat"].distance))
    assert moved.mean() > 0.008
    assert gap.max() < worst and gap.mean() < 0.4 * moved.mean(), (gap, moved)


def test_mjx_agrees_with_native_on_rough_ground(dog, rough, short):
    """MJX-JAX collides each robot geom with the heightfield in up to 4 contacts, C MuJoCo in
    up to 50: measured 0.5-6.3 mm apart after 0.75 s (mean 2.2 mm)."""
    from cpgjax.physics.episode import contacts_per_world

    eng = Engine(dog, "mjx", seconds=SHORT, model=rough, mjx_impl="jax")
    _agree(eng.rollout(short["thetas"]), short, worst=0.01)
    # 11 floor pairs (20 contacts) + 11 heightfield pairs of 4
    _, _, d0 = eng.episode_parts(4)
    assert contacts_per_world(d0) == 20 + 11 * 4


def test_warp_agrees_with_native_on_rough_ground(dog, rough, short):
    """MuJoCo Warp (on the CPU here): measured 0.7-6.7 mm apart after 0.75 s (mean 3.6 mm)."""
    pytest.importorskip("warp")
    pytest.importorskip("mujoco.mjx.third_party.mujoco_warp")
    eng = Engine(dog, "mjx", seconds=SHORT, model=rough, mjx_impl="warp")
    _agree(eng.rollout(short["thetas"]), short, worst=0.01)


# --- the command line ------------------------------------------------------------------------

CHEAP = ["--seconds", "1", "--trials", "2", "--rollouts", "2", "--backend", "native"]
CHEAP += ["--no-figures", "--no-video", "--learner", "power", "--json"]


def _cli(*argv):
    from typer.testing import CliRunner

    from cpgjax.cli import app

    return CliRunner().invoke(app, list(argv))


@pytest.fixture(scope="module")
def rough_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rough") / "run"
    res = _cli("train", "crawl", *CHEAP, "--terrain", "rough:0.030:1", "--out", str(out))
    assert res.exit_code == 0, res.output
    import json

    return out, json.loads((out / "results.json").read_text())


def test_train_records_the_terrain_and_eval_replays_on_it(rough_run):
    import json

    out, results = rough_run
    assert results["terrain"] == "rough:0.03:1"
    assert results["config"]["terrain"] == "rough:0.03:1"
    after = results["distance_after"]
    res = _cli("eval", str(out), "--json")
    assert res.exit_code == 0, res.output
    replay = json.loads((out / "results.json").read_text())
    assert replay["eval"]["terrain"] == "rough:0.03:1"
    np.testing.assert_allclose(replay["distance_after"], after, atol=1e-9)
    # the same gait on the flat floor goes another distance
    res = _cli("eval", str(out), "--terrain", "flat", "--json")
    assert res.exit_code == 0, res.output
    flat = json.loads((out / "results.json").read_text())
    assert flat["eval"]["terrain"] == "flat"
    assert abs(flat["distance_after"][0] - after[0]) > 1e-4


def test_resume_on_other_ground_is_refused(rough_run):
    out, _ = rough_run
    res = _cli("train", "crawl", *CHEAP, "--terrain", "rough:0.03", "--out", str(out), "--resume")
    assert res.exit_code == 2
    (line,) = res.stderr.strip().splitlines()
    assert "another run" in line and "--terrain" in line, line


def test_transfer_runs_its_grid_on_the_ground_asked_for(rough_run, tmp_path):
    import json

    out, results = rough_run
    grid = ["--grid", "friction=0.6,1"]
    own = _cli("transfer", str(out), *grid, "--out", str(tmp_path / "own"), "--json")
    assert own.exit_code == 0, own.output
    flat = _cli(
        "transfer", str(out), *grid, "--terrain", "flat", "--out", str(tmp_path / "f"), "--json"
    )
    assert flat.exit_code == 0, flat.output
    a = json.loads((tmp_path / "own" / "transfer.json").read_text())
    b = json.loads((tmp_path / "f" / "transfer.json").read_text())
    assert a["terrain"] == "rough:0.03:1" and b["terrain"] == "flat"
    np.testing.assert_allclose(a["nominal"]["distance"], results["distance_after"], atol=1e-9)
    assert abs(a["nominal"]["distance"][0] - b["nominal"]["distance"][0]) > 1e-4
