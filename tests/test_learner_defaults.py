"""A robot's own learner defaults (robot.toml ``[learner]``) and why sprawlers need a larger sigma.

PoWER perturbs each of a joint's N = 50 DMP weights independently by sigma; the forcing is a
local average of them (paper Eq. 3), so only about sigma sqrt(4/N) of that noise lands on the
gait's fundamental, the one harmonic the DMP passes at unit gain (docs/design.md).
"""

import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax.bringup import fit as F
from cpgjax.bringup.specfile import fitted_spec_text
from cpgjax.control import dmp
from cpgjax.physics.robot import load_robot
from cpgjax.training.config import TrainConfig, robot_learner_defaults

SPRAWLER = Path(__file__).parent / "robots" / "sprawler" / "sprawler.xml"
FITTED = Path(__file__).parents[1] / "docs" / "results" / "own_robot" / "sprawler" / "robot.toml"


def _spec(tmp_path: Path, learner: str) -> Path:
    text = FITTED.read_text()
    text = text.replace(
        'mjcf = "../../../../tests/robots/sprawler/sprawler.xml"', f'mjcf = "{SPRAWLER}"'
    )
    # the fitted spec's own [learner] table (robot fit's) gives way to the case's
    text = text.split("\n[learner]")[0]
    path = tmp_path / "robot.toml"
    path.write_text(text + learner)
    return path


def test_the_robots_sigma_sits_between_the_command_line_and_the_learner(tmp_path):
    path = _spec(tmp_path, "\n[learner]\nsigma = 0.45\n")
    assert robot_learner_defaults(str(path)) == {"sigma": 0.45}
    assert TrainConfig(task=str(path), learner="power").resolved().sigma == 0.45
    assert TrainConfig(task=str(path), learner="power", sigma=0.2).resolved().sigma == 0.2
    assert TrainConfig(task="gallop", learner="power").resolved().sigma == 0.1
    load_robot(path)  # the table is part of the spec


@pytest.mark.parametrize(
    "table, message",
    [("sigma = -0.1", r"\[learner\].sigma must be positive"), ("lr = 0.1", "unknown field")],
)
def test_a_bad_learner_table_is_refused(tmp_path, table, message):
    with pytest.raises(ValueError, match=message):
        load_robot(_spec(tmp_path, f"\n[learner]\n{table}\n"))


def _fundamental_rms(sigma: float, params) -> float:
    """rms amplitude of the first harmonic of the forcing (per unit p_i) under weight noise."""
    n = int(params.centers.shape[0])
    phase = jnp.linspace(0.0, 2 * jnp.pi, 1000, endpoint=False)
    v = sigma * jax.random.normal(jax.random.key(0), (4000, n))
    f = v @ dmp.basis(phase, params).T
    a = 2 * jnp.mean(f * jnp.sin(phase), axis=1)
    b = 2 * jnp.mean(f * jnp.cos(phase), axis=1)
    return float(jnp.sqrt(jnp.mean(a**2 + b**2)))


def test_robot_fits_sigma_moves_the_fundamental_by_the_stated_fraction(tmp_path):
    sigma = F.learner_sigma()
    assert sigma == pytest.approx(F.FUNDAMENTAL_EXPLORATION * np.sqrt(50 / 4), abs=0.005)
    rms = _fundamental_rms(sigma, dmp.make_params())
    np.testing.assert_allclose(rms, F.FUNDAMENTAL_EXPLORATION, rtol=0.05)
    # what robot fit writes is what train then uses
    path = _spec(tmp_path, "")
    text = path.read_text()
    start = tomllib.loads(text)["start"]
    path.write_text(fitted_spec_text(text, {}, start=start, learner={"sigma": sigma}))
    assert TrainConfig(task=str(path), learner="power").resolved().sigma == sigma


def test_weight_noise_reaches_the_fundamental_at_sigma_sqrt_4_over_n():
    params = dmp.make_params()
    n = int(params.centers.shape[0])
    phase = jnp.linspace(0.0, 2 * jnp.pi, 1000, endpoint=False)
    v = jax.random.normal(jax.random.key(0), (4000, n))
    f = v @ dmp.basis(phase, params).T  # the forcing per unit p_i
    a = 2 * jnp.mean(f * jnp.sin(phase), axis=1)
    b = 2 * jnp.mean(f * jnp.cos(phase), axis=1)
    rms = float(jnp.sqrt(jnp.mean(a**2 + b**2)))
    # 0.28 for N = 50: sigma 0.1 moves the unlearned unit amplitude by about 3 %
    np.testing.assert_allclose(rms, np.sqrt(4 / n), rtol=0.05)
